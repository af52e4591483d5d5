"""The post-mortem report on a run with recurring faults and missing values: one row and one bar
per fault occurrence (each start with its own end), no NaN in any figure, and the counts in the
words ``run``, ``logs info`` and ``logs report`` share."""

import re

import numpy as np
import pytest

from common.events import Event
from common.streams import GRASP_EVENTS, PREDICTOR_EVENTS, WRENCH
from logs.mcap_sink import McapSink
from logs.reader import open_log, pair_faults
from logs.report import write_report
from logs.sink import RunInfo
from missions.runner import run_mission
from missions.schema import Mission

RECURRING = {
    "name": "recurring",
    "seed": 3,
    "max_duration_s": 2.5,
    "arm": {"parts": ["block1"], "robot": {"ft": {"period_ms": 20.833333}}},
    "agv": {"sequence": "m_shaped"},
    "faults": [
        # several occurrences of one spec: each must keep its own start and end
        {"fault": "bias", "stream": "agv/ir", "indices": [2], "start_s": 0.1,
         "schedule": {"rate_per_s": 4.0, "duration_s": 0.1}, "params": {"offset": 300}},
        # a dropout on the wrench: NaN values that the figures must skip and count
        {"fault": "dropout", "stream": "arm/wrench", "start_s": 0.5, "end_s": 1.0},
        # still open when the run ends
        {"fault": "stuck", "stream": "agv/wheel_cmd", "indices": [0], "start_s": 2.0},
    ],
}


@pytest.fixture(scope="module")
def recurring(tmp_path_factory):
    path = tmp_path_factory.mktemp("report") / "recurring.mcap"
    mission = Mission.model_validate({**RECURRING, "log": {"sink": "mcap", "path": str(path)}})
    summary = run_mission(mission)
    report = write_report(open_log(path), path.parent / "rep")
    return path, summary, report


def _fault_rows(md: str) -> list[list[str]]:
    rows = [line.strip("|").split("|") for line in md.splitlines() if line.startswith("| ") and ":" in line]
    return [[c.strip() for c in row] for row in rows if len(row) == 7 and re.match(r"\w+:", row[0].strip())]


def test_one_row_per_occurrence_paired_with_its_own_end(recurring):
    path, summary, report = recurring
    md = (report.out / "report.md").read_text()
    rows = _fault_rows(md)
    occurrences = sum(summary.faults.values())
    assert len(rows) == occurrences, "one table row per fault occurrence, as many as the run summary counts"
    bias = [r for r in rows if r[2] == "bias"]
    assert len(bias) >= 2, "the test needs a recurring fault"
    assert [int(r[1]) for r in bias] == list(range(1, len(bias) + 1))
    for r in rows:
        start, end = float(r[5]), float(r[6].split()[0])
        assert start <= end, r
    ends = [float(r[6]) for r in bias if "open" not in r[6]]
    starts = [float(r[5]) for r in bias]
    assert all(e < s for e, s in zip(ends, starts[1:])), "an occurrence ends before the next one starts"
    keys = [(r[3], float(r[5])) for r in rows]
    assert keys == sorted(keys), "sorted by stream, then time"
    stuck = [r for r in rows if r[2] == "stuck"]
    assert len(stuck) == 1 and "open at the end" in stuck[0][6] and float(stuck[0][6].split()[0]) == pytest.approx(2.5)


def test_occurrence_count_equals_the_run_summary(recurring, celltwin):
    path, summary, report = recurring
    n = sum(summary.faults.values())
    line = next(m for m in report.lines() if m.startswith("faults"))
    assert f"{n} occurrences of 3 fault specs, 1 open at the end" in line
    info = celltwin("logs", "info", path)
    assert info.returncode == 0, info.stderr
    assert f"faults       {n} occurrences of 3 fault specs, 1 open at the end" in info.stdout
    assert f"records      {summary.records} values and events" in info.stdout
    assert f"the {summary.records} records and" in info.stdout


def test_the_figures_skip_missing_values_and_count_them(recurring):
    path, summary, report = recurring
    md = (report.out / "report.md").read_text()
    text = "\n".join([md, *report.lines()])
    assert "nan" not in text.lower().replace("(nan,", ""), "no NaN printed as a figure"
    _, wrench = open_log(path).stream(WRENCH.topic("observed"))
    missing = int(np.isnan(wrench).sum())
    assert missing > 0, "the test needs a dropout on the wrench"
    wrench_line = next(m for m in report.lines() if m.startswith("wrench"))
    assert f"{missing} values missing" in wrench_line
    assert re.search(r"peak \|F\| component \d+ counts", wrench_line)


def test_pairing_without_occurrence_numbers_and_an_end_without_its_start():
    def ev(t, kind, source="bias:agv/ir:0", **data):
        return Event("faults/events", t, kind, source, {"fault": "bias", "stream": "agv/ir", **data})

    events = [ev(5, "fault_end"), ev(10, "fault_start"), ev(20, "fault_end"), ev(30, "fault_start"),
              ev(40, "fault_end"), ev(50, "fault_start")]
    spans = [(o.start_ns, o.end_ns, o.open) for o in pair_faults(events, 99)]
    assert spans == [(10, 20, False), (30, 40, False), (50, 99, True)]


def _verdict_log(path):
    sink = McapSink(path)
    sink.open(RunInfo("verdicts", 1, 1_000_000))
    dt = 21_000_000
    for i in range(60):
        sink.write(WRENCH.topic("observed"), i * dt, np.full(6, float(i)))
    for k, (label, verdict) in enumerate([("normal", "normal"), ("collision", "obstruction"), ("normal", None)]):
        start, end = k * 20 * dt, (k * 20 + 15) * dt
        if verdict is not None:
            sink.event(Event(PREDICTOR_EVENTS, end, "grasp_verdict", "predictor/service",
                             {"class": verdict, "window_start_ns": start + dt}))
        sink.event(Event(GRASP_EVENTS, end, "window", "campaign", {"label": label, "start_ns": start, "end_ns": end}))
    sink.close("completed")


def test_grasp_windows_show_the_service_verdict_beside_the_label(tmp_path):
    _verdict_log(tmp_path / "v.mcap")
    report = write_report(open_log(tmp_path / "v.mcap"), tmp_path / "rep")
    md = (report.out / "report.md").read_text()
    assert "| 1 | 0.315 | normal | normal |" in md
    assert "| 2 | 0.735 | collision | obstruction |" in md
    assert "| 3 | 1.155 | normal | normal (no onset) |" in md
    assert "agrees with the staged label on 2 of 3 windows" in next(m for m in report.lines() if m.startswith("grasps"))


def test_the_wrench_title_names_grasp_events_only_where_the_log_has_them(small_run, tmp_path, monkeypatch):
    titles = []
    import matplotlib.figure

    original = matplotlib.figure.Figure.suptitle
    monkeypatch.setattr(matplotlib.figure.Figure, "suptitle",
                        lambda self, t, **kw: (titles.append(t), original(self, t, **kw))[1])
    write_report(open_log(small_run.path), tmp_path / "rep")
    wrench = [t for t in titles if t.startswith("arm/wrench")]
    assert wrench and "grasp events" not in wrench[0]


def test_run_counts_in_the_words_of_logs_info(tmp_path, celltwin):
    import yaml

    (tmp_path / "recurring.yaml").write_text(yaml.safe_dump(RECURRING))
    ran = celltwin("run", tmp_path / "recurring.yaml", "--log", tmp_path / "r.mcap")
    assert ran.returncode == 0, ran.stderr
    info = open_log(tmp_path / "r.mcap").info()
    n = info.fault_occurrences
    records = int(info.metadata["result"]["records"])
    assert f"faults       {n} occurrences of 3 fault specs (by kind: bias " in ran.stdout
    assert f"records      {records} values and events" in ran.stdout
    assert f"{info.messages} messages (the {records} records and {info.messages - records} of frame poses" in ran.stdout


def test_an_arm_only_cell_has_no_agv_section(tmp_path):
    path = tmp_path / "arm.mcap"
    run_mission(Mission.model_validate({"name": "arm_only", "seed": 2, "max_duration_s": 0.3,
                                        "arm": {"parts": ["block1"]},
                                        "log": {"sink": "mcap", "path": str(path)}}))
    log = open_log(path)
    assert log.poses()[1] and "agv" not in log.poses()[1], "the log has frames, none of them the AGV's"
    report = write_report(log, tmp_path / "rep")
    assert "Wrist force/torque" in report.sections
    assert not any(s.startswith("AGV") for s in report.sections)
    assert "AGV" not in (tmp_path / "rep" / "report.md").read_text()
