"""celltwin logs export --lp N: a log's windows labelled for one UCI problem, in the LP format."""

import numpy as np
import pytest

from common.events import Event
from common.streams import GRASP_EVENTS, WRENCH
from logs.export import export_lp, problems_in
from logs.mcap_sink import McapSink
from logs.reader import LogError, open_log
from logs.sink import RunInfo
from predictor.datasets import read_lp

STAGED = [
    ("approach", {"1": "obstruction"}),
    ("transfer", {"2": "left_col", "3": "moved", "5": "collision_in_part"}),
    ("place", {"4": "obstruction", "5": "bottom_obstruction"}),
    ("transfer", {"2": "normal", "3": "ok", "5": "normal"}),
    ("place", None),  # an episode without a window
]


def _campaign_log(path):
    """A log of a campaign's window events as the transfer campaign writes them; their windows."""
    rng = np.random.default_rng(8)
    sink = McapSink(path)
    sink.open(RunInfo("campaign", 2, 1_000_000))
    windows = []
    for k, (family, labels) in enumerate(STAGED):
        window = None if labels is None else np.rint(rng.normal(0, 60, (15, 6))).astype(np.int64)
        data = {"labels": labels or {"4": "normal", "5": "normal"}, "family": family, "scenario": "x", "episode": k,
                "detected": True, "window": window, "start_ns": k * 10**9, "params": {}}
        if family == "approach":
            data["label"] = labels["1"]
        sink.event(Event(GRASP_EVENTS, k * 10**9 + 5 * 10**8, "window", "transfer_campaign", data))
        windows.append(window)
    sink.close("completed")
    return windows


@pytest.fixture
def campaign_log(tmp_path):
    path = tmp_path / "c.mcap"
    return path, _campaign_log(path)


def test_each_problem_round_trips_through_the_lp_format(campaign_log, tmp_path):
    path, windows = campaign_log
    log = open_log(path)
    for problem in range(1, 6):
        wanted = [(labels[str(problem)], w) for (_, labels), w in zip(STAGED, windows)
                  if labels is not None and str(problem) in labels]
        n, counts = export_lp(log, tmp_path / f"lp{problem}.data", problem)
        data = read_lp(tmp_path / f"lp{problem}.data")
        assert n == len(wanted) and data.labels == tuple(label for label, _ in wanted)
        assert np.array_equal(data.windows, np.stack([w for _, w in wanted]))
        assert sum(counts.values()) == n
    assert problems_in(log) == [1, 2, 3, 4, 5]


def test_lp_1_is_the_grasp_export(campaign_log, tmp_path, celltwin):
    path, _ = campaign_log
    assert celltwin("logs", "export", path, "--lp1", tmp_path / "a.data").returncode == 0
    out = celltwin("logs", "export", path, "--lp", "1", "--out", tmp_path / "b.data")
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "a.data").read_bytes() == (tmp_path / "b.data").read_bytes()


def test_the_command_says_what_it_wrote(campaign_log, tmp_path, celltwin):
    path, _ = campaign_log
    out = celltwin("logs", "export", path, "--lp", "5", "--out", tmp_path / "lp5.data")
    assert out.returncode == 0, out.stderr
    assert "exported 3 windows of problem 5 (bottom_obstruction 1, collision_in_part 1, normal 1)" in out.stdout


def test_a_log_without_the_problem_says_which_it_has(tmp_path, celltwin):
    path = tmp_path / "lp1only.mcap"
    sink = McapSink(path)
    sink.open(RunInfo("grasps", 1, 1_000_000))
    for k, label in enumerate(("normal", "collision")):
        sink.event(Event(GRASP_EVENTS, k * 10**9, "window", "campaign",
                         {"label": label, "labels": {"1": label}, "window": np.zeros((15, 6), dtype=np.int64)}))
    sink.close("completed")
    with pytest.raises(LogError, match=r"lp1only\.mcap: no windows of problem 4 to export; it has windows of problem 1$"):
        export_lp(open_log(path), tmp_path / "x.data", 4)
    out = celltwin("logs", "export", path, "--lp", "4", "--out", tmp_path / "x.data")
    assert out.returncode == 2 and "no windows of problem 4" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "x.data").exists()


@pytest.mark.parametrize("args, message", [
    (["--lp", "6", "--out", "x.data"], "error: --lp: the UCI problems are 1 to 5, got 6"),
    (["--lp", "2"], "error: --out: --lp 2: give the file to write with --out FILE"),
    ([], "error: --lp: give --lp1 FILE, or --lp N with --out FILE"),
    (["--lp1", "a.data", "--lp", "2", "--out", "b.data"], "error: --lp1: give --lp1 FILE, or --lp N with --out FILE, not both"),
])
def test_bad_options_are_located_errors(campaign_log, tmp_path, celltwin, args, message):
    path, _ = campaign_log
    out = celltwin("logs", "export", path, *args, cwd=tmp_path)
    assert out.returncode == 2 and message in out.stderr, out.stderr


def test_the_report_gives_every_problem_s_verdicts_after_the_wrench_in_the_run_summary_s_order(tmp_path):
    from logs.report import write_report
    from missions.files import bundled
    from missions.runner import load_mission, mission_yaml

    path = tmp_path / "c.mcap"
    sink = McapSink(path)
    sink.open(RunInfo("transfer_campaign", 11, 1_000_000, mission_yaml(load_mission(bundled("transfer_campaign")))))
    for k in range(60):
        sink.write(WRENCH.topic("observed"), k * 10**8, np.zeros(6))
    for k, (family, labels) in enumerate(STAGED[:3]):
        data = {"labels": labels, "family": family, "episode": k, "window": np.zeros((15, 6)), "start_ns": k * 10**9}
        if family == "approach":
            data["label"] = labels["1"]
        sink.event(Event(GRASP_EVENTS, k * 10**9 + 5 * 10**8, "window", "transfer_campaign", data))
    sink.close("completed")
    metrics = write_report(open_log(path), tmp_path / "rep").metrics
    heads = [m[:13].strip() for m in metrics if m.startswith(("wrench", "verdicts"))]  # the 13-column label
    assert heads == ["wrench", "verdicts", "verdicts LP2", "verdicts LP3", "verdicts LP4", "verdicts LP5"]
