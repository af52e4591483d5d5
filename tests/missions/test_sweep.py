"""celltwin sweep: seeds and overrides parsed, the grid planned, the aggregate from constructed
rows (pooled counts, per-seed spreads), a failed run as a row, and the same table for one and two
workers and on a local Ray instance; the AGV datasets' Ray backend, the same bytes as local."""

import importlib.util
import json
import math
import re

import numpy as np
import pytest

from common.errors import UserError
from missions import sweep as sw
from missions import sweep_table as table
from missions.files import bundled
from missions.runner import load_mission

HAS_RAY = importlib.util.find_spec("ray") is not None
SHORT = ("--set", "max_duration_s=0.5")
"""Short runs of the bundled shift: half a second of its cell (120 ticks), every slot in place."""


@pytest.mark.parametrize("text, seeds", [("1..4", [1, 2, 3, 4]), ("1,5,9", [1, 5, 9]), (" 3 , 0..1 ", [3, 0, 1]),
                                         ("7..7", [7])])
def test_seeds_are_a_range_a_list_or_both(text, seeds):
    assert sw.parse_seeds(text) == seeds


@pytest.mark.parametrize("text, message", [
    ("", "--seeds: none given; give A..B (both included) or A,B,C"),
    ("5..1", "--seeds: 5..1 runs backwards; give the lower seed first (1..5)"),
    ("1..x", "--seeds: '1..x' is not a seed, a range A..B or a list A,B,C of whole numbers"),
    ("1,,2", "--seeds: '' is not a seed"),
    ("1.5", "--seeds: '1.5' is not a seed"),
    ("-1", "--seeds: -1 is outside 0..2**63-1"),
    ("1..3,2", "--seeds: seed 2 is given twice"),
])
def test_a_bad_seed_list_says_what_is_wrong(text, message):
    with pytest.raises(UserError) as err:
        sw.parse_seeds(text)
    assert str(err.value).startswith(message)


def test_overrides_make_a_grid_of_typed_values_in_task_order(tmp_path):
    assert sw.parse_sets(["predictor.mode=off,flag", "predictor.learn=yes,false"]) == [
        ("predictor.mode", ["off", "flag"]), ("predictor.learn", ["yes", False])], "YAML 1.1's words stay words"
    sets = sw.parse_sets(["predictor.mode=flag,mask", "arm.parts=[block1],[block1, block2]", "max_duration_s=2"])
    assert sets == [("predictor.mode", ["flag", "mask"]), ("arm.parts", [["block1"], ["block1", "block2"]]),
                    ("max_duration_s", [2])]
    shift = load_mission(bundled("shift"))
    tasks = sw.plan([(shift, "shift.yaml")], [3, 4], sets, tmp_path, no_log=False)
    assert len(tasks) == 2 * 2 * 1 * 2
    assert [t.index for t in tasks] == list(range(8))
    assert [(t.mission.predictor.mode, t.mission.arm.parts, t.mission.seed) for t in tasks[:4]] == [
        ("flag", ("block1",), 3), ("flag", ("block1",), 4), ("flag", ("block1", "block2"), 3),
        ("flag", ("block1", "block2"), 4)]
    assert {t.mission.predictor.mode for t in tasks[4:]} == {"mask"}
    assert all(t.mission.max_duration_s == 2 for t in tasks)
    assert tasks[0].log == "logs/shift-3-predictor.mode=flag+arm.parts=_block1_+max_duration_s=2.mcap"
    assert tasks[0].mission.log.path == str(tmp_path / tasks[0].log)
    assert sw.plan([(shift, "s")], [1], [], tmp_path, no_log=True)[0].mission.log.sink == "none"


@pytest.mark.parametrize("item, message", [
    ("predictor.mode", "--set predictor.mode: give KEY=VALUE or KEY=V1,V2"),
    ("seed=3", "--set seed=3: seed is the sweep's own"),
    ("predictor.mode=often", "--set predictor.mode=often: shift.yaml: predictor.mode:"),
    ("predictor.mod=flag", "--set predictor.mod=flag: shift.yaml: predictor.mod: unknown key; did you mean 'mode'?"),
    ("agv.start.x=1", "--set agv.start.x=1: shift.yaml: agv.start is not a section of the mission"),
])
def test_a_bad_override_is_a_located_error_before_anything_runs(item, message, tmp_path):
    with pytest.raises(UserError) as err:
        sw.plan([(load_mission(bundled("shift")), "shift.yaml")], [1], sw.parse_sets([item]), tmp_path, False)
    assert str(err.value).startswith(message), str(err.value)


def _row(index, seed, detection=None, grasps=None, error=None, end_mm=None):
    return {"index": index, "mission": "m", "point": "", "seed": seed, "mode": "mask", "log": None,
            "status": "error" if error else "completed", "error": error, "detection": detection or {},
            "grasps": grasps or {}, "end_error_mm": end_mm, "path_rms_mm": None, "digest": "0" * 64}


def _stream(detectable, flagged, clean, false_alarms, ms, occurrences, missed, per_kind):
    return {"detectable": detectable, "flagged": flagged, "recall": flagged / detectable, "clean": clean,
            "false_alarms": false_alarms, "false_alarm": false_alarms / clean, "median_ms_to_detect": ms,
            "occurrences": occurrences, "missed_occurrences": missed,
            "per_kind": {k: {"detectable": d, "flagged": f, "recall": f / d} for k, (d, f) in per_kind.items()}}


ROWS = [
    _row(0, 1, {"agv/ir": _stream(10, 9, 100, 1, 40.0, 4, 1, {"stuck": (10, 9)})},
         {"verdicts": 2, "judged": 2, "accuracy": 0.5, "confusion": {}}, end_mm=2.0),
    _row(1, 2, {"agv/ir": _stream(90, 45, 900, 0, 80.0, 6, 3, {"stuck": (40, 20), "dead": (50, 25)})},
         {"verdicts": 4, "judged": 4, "accuracy": 1.0, "confusion": {}}, end_mm=4.0),
    _row(2, 3, error="m seed 3: RuntimeError: boom"),
]


def test_the_aggregate_pools_counts_and_spreads_the_seeds():
    [g] = table.aggregate(ROWS)["groups"]
    assert (g["runs"], g["completed"], g["failed"], g["failed_seeds"]) == (3, 2, 1, [3])
    ir = g["streams"]["agv/ir"]
    assert ir["recall"] == 54 / 100  # pooled: not the mean of 0.9 and 0.5
    assert ir["recall_per_seed"]["mean"] == pytest.approx(0.7)
    assert ir["recall_per_seed"]["worst"] == [[2, 0.5], [1, 0.9]]
    assert ir["recall_per_seed"]["ci"] == [0.0, 1.0], "t interval 0.7 ± 2.54, cut to a rate's range"
    assert ir["false_alarm"] == 1 / 1000
    assert ir["false_alarm_per_seed"]["worst"][0] == [1, 0.01]
    assert ir["occurrence_recall"] == 1 - 4 / 10
    ttd = ir["ms_to_detect_per_seed"]
    half = 12.7062047 * math.sqrt(2 * 20.0**2) / math.sqrt(2)  # t(0.975, 1) · s / √n
    assert ttd["mean"] == 60.0 and ttd["ci"] == pytest.approx([0.0, 60.0 + half]), "no time below 0"
    assert ir["per_kind"]["stuck"]["recall"] == 29 / 50
    assert ir["per_kind"]["dead"] == {"detectable": 50, "flagged": 25, "recall": 0.5,
                                      "recall_per_seed": {"n": 1, "mean": 0.5, "ci": None, "worst": [[2, 0.5]]}}
    assert g["grasps"]["accuracy"] == 5 / 6 and g["grasps"]["correct"] == 5
    assert g["end_error_mm"]["worst"] == [[2, 4.0], [1, 2.0]]
    lines = table.headline(table.aggregate(ROWS))
    assert "m agv/ir recall: 0.540 pooled (54 of 100 detectable values)" in lines[1]
    assert lines[0] == "m: 3 runs, 2 completed, 0 stopped at max_duration_s, 1 failed (seeds 3)"


def test_the_table_files_hold_every_row_and_no_wall_time(tmp_path):
    info = {"missions": ["m"], "sources": ["m"], "seeds_text": "1..3", "seeds": [1, 2, 3], "set": [], "planned": 3,
            "log": False, "interrupted": False}
    rows = [{**r, "wall_time_s": 1.0 + r["index"]} for r in reversed(ROWS)]
    table.write_table(tmp_path, info, rows)
    doc = json.loads((tmp_path / "sweep.json").read_text())
    assert [r["seed"] for r in doc["runs"]] == [1, 2, 3]
    for name in table.TABLE_FILES:
        assert "wall_time" not in (tmp_path / name).read_text()
    assert (tmp_path / "wall_times.csv").read_text().splitlines()[1] == "0,m,,1,1.0"
    runs = (tmp_path / "runs.csv").read_text().splitlines()
    assert "agv/ir.recall" in runs[0] and "agv/ir.dead.recall" in runs[0] and len(runs) == 4
    assert "m,,mask,agv/ir,all,recall,0.54,54,100,2," in (tmp_path / "aggregate.csv").read_text()
    assert "| 2 | m |  | 3 | error: m seed 3: RuntimeError: boom |" in (tmp_path / "sweep.md").read_text()
    assert table.plot_spread(tmp_path / "spread.png", rows).stat().st_size > 0


DROP_FIRST = "[{fault: dropout, stream: agv/wheel_cmd, end_s: 0.1}]"
"""A fault that fails a run, not its set-up: the AGV's first wheel command missing, nothing to
hold, and no masker to replace it (mode off)."""


def test_a_failed_run_is_a_row_with_its_error_the_others_complete_and_the_sweep_exits_1(tmp_path, celltwin):
    done = celltwin("sweep", "shift", "--seeds", "1,2", *SHORT, "--set", "predictor.mode=off",
                    "--set", f"faults=[],{DROP_FIRST}",
                    "--out", tmp_path)
    assert done.returncode == 1, done.stderr
    doc = json.loads((tmp_path / "sweep.json").read_text())
    ok, bad = doc["runs"][:2], doc["runs"][2:]
    assert [r["status"] for r in ok] == ["stopped", "stopped"] and all(r["error"] is None for r in ok)
    assert all((tmp_path / r["log"]).is_file() for r in ok)
    assert [r["status"] for r in bad] == ["error", "error"]
    assert bad[0]["error"].startswith('shift seed 1 [max_duration_s=0.5 predictor.mode=off faults=[{"fault":"dropout",')
    assert "agv/wheel_cmd at t = 0.000 s" in bad[0]["error"] and "Traceback" not in bad[0]["error"]
    assert "4 runs (1 mission, 2 seeds, 2 grid points)" in done.stdout and "2 ran without an error, 2 failed" in done.stdout
    assert f"failed: {bad[1]['error']}" in done.stdout


def test_a_value_that_fails_the_set_up_is_an_error_before_anything_runs(tmp_path, celltwin):
    out = tmp_path / "sweep"
    done = celltwin("sweep", "shift", "--seeds", "1", "--set", "arm.parts=[block1],[nowhere]", "--out", out, "--no-log")
    assert done.returncode == 2 and not out.exists(), done.stdout
    assert done.stderr.startswith('error: --set arm.parts=["nowhere"]: ') and done.stderr.count("\n") == 1
    assert "shift.yaml: arm.parts.0: no part 'nowhere' in the layout" in done.stderr


def test_an_absurd_number_of_runs_is_an_error_before_any_seed_is_expanded(tmp_path):
    with pytest.raises(UserError, match=rf"--seeds: 1..100000000 is 100,000,000 seeds, more than a sweep runs "
                                        rf"\(at most {sw.MAX_RUNS:,} runs\)"):
        sw.parse_seeds("1..100000000")
    assert len(sw.parse_seeds(f"1..{sw.MAX_RUNS}")) == sw.MAX_RUNS
    shift = load_mission(bundled("shift"))
    grid = sw.parse_sets(["predictor.mode=off,flag"])
    with pytest.raises(UserError, match=r"sweep: 1 mission × 2 grid points × 60,000 seeds is 120,000 runs"):
        sw.plan([(shift, "s")], list(range(60_000)), grid, tmp_path, no_log=True)


def test_a_row_holds_plain_numbers_whatever_the_summary_holds():
    row = sw._plain({"detection": {"agv/ir": {"flagged": np.int64(3), "recall": np.float64(0.5),
                                               "per_kind": {"stuck": {"detectable": np.int32(2)}}}},
                     "pose": np.array([1.0, 2.0]), "pair": (1, 2)})
    assert json.dumps(row) == ('{"detection": {"agv/ir": {"flagged": 3, "recall": 0.5, "per_kind": {"stuck": '
                               '{"detectable": 2}}}}, "pose": [1.0, 2.0], "pair": [1, 2]}')
    assert type(row["detection"]["agv/ir"]["recall"]) is float and table._cell(np.float64(0.25)) == "0.25"


def test_an_error_in_the_code_is_told_with_its_place_and_no_traceback(monkeypatch, tmp_path):
    def broken(spec, source=None):
        raise RuntimeError("boom")

    monkeypatch.setattr(sw, "run_mission", broken)
    [task] = sw.plan([(load_mission(bundled("shift")), "shift.yaml")], [5], [], tmp_path, no_log=True)
    row = sw.run_task(task)
    assert row["status"] == "error"
    assert row["error"].startswith("shift seed 5: RuntimeError: boom (at ")
    assert re.search(r"test_sweep\.py:\d+ in broken\)$", row["error"]) and "Traceback" not in row["error"]


def _table(tmp_path, celltwin, name, *args):
    out = tmp_path / name
    done = celltwin("sweep", "shift", "--seeds", "1..3", *SHORT, "--no-log", "--out", out, *args)
    assert done.returncode == 0, done.stderr
    return {f: (out / f).read_bytes() for f in table.TABLE_FILES}, done


@pytest.fixture(scope="module")
def ray_instance():
    if not HAS_RAY:
        pytest.skip("ray is not installed (pip install 'celltwin[ray]')")
    import ray

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


def test_the_table_is_the_same_bytes_for_one_and_two_workers_and_on_ray(tmp_path, celltwin, ray_instance):
    one, done = _table(tmp_path, celltwin, "one", "--workers", "1")
    two, _ = _table(tmp_path, celltwin, "two", "--workers", "2")
    on_ray, _ = _table(tmp_path, celltwin, "ray", "--workers", "2", "--backend", "ray")
    assert one == two == on_ray
    runs = json.loads(one["sweep.json"])["runs"]
    assert len({r["digest"] for r in runs}) == 3  # three seeds, three runs
    assert "shift [max_duration_s=0.5]: 3 runs, 0 completed, 3 stopped at max_duration_s, 0 failed" in done.stdout


def test_the_ir_dataset_is_the_same_bytes_on_ray(tmp_path, celltwin, ray_instance):
    for name, args in (("local.npz", ()), ("ray.npz", ("--workers", "2", "--backend", "ray"))):
        done = celltwin("dataset", "ir", "--episodes", "3", "--seed", "5", "--out", tmp_path / name, *args)
        assert done.returncode == 0, done.stderr
    assert (tmp_path / "local.npz").read_bytes() == (tmp_path / "ray.npz").read_bytes()
    assert int(np.load(tmp_path / "ray.npz")["episodes"]) == 3
