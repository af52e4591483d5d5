"""Every run says how the service did: the run summary's detection figures, the same figures from
the log alone (``logs report``), a service that flags nothing, mode off, the digest untouched."""

import json
import sys

import numpy as np
import pytest

from common.streams import ENCODERS, IR, JOINT_CMD, WHEEL_CMD, WRENCH
from logs.reader import open_log
from logs.report import log_detection, write_report
from logs.sink import DigestSink
from missions.cli import main
from missions.evaluation import with_changes
from missions.files import mission_path
from missions.runner import NO_PREDICTOR, build_twin, load_mission, run_info, run_mission
from missions.schema import Mission
from predictor.service.protocol import WATCHERS, Watcher, register_watcher

SECONDS = 3.0
"""The bundled shift run this long: faults on the IR ring, the wheel commands, the encoders and the wrench."""


WRENCH_DROPOUT = {"fault": "dropout", "stream": WRENCH.name, "start_s": 2.4, "end_s": 2.7}
"""A wrench fault today's wrench watcher (the grasp monitor) flags: missing values."""


def _shift(**changes) -> Mission:
    shift = load_mission(mission_path("shift"))
    faults = [f.model_dump() for f in shift.faults] + [WRENCH_DROPOUT]
    return with_changes(shift, **{"max_duration_s": SECONDS, "faults": faults, **changes})


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    path = tmp_path_factory.mktemp("detection") / "shift.mcap"
    summary = run_mission(_shift(**{"log.sink": "mcap", "log.path": str(path)}))
    return summary, path


def test_summary_and_report_agree(logged, tmp_path):
    summary, path = logged
    for stream in (IR.name, WHEEL_CMD.name, WRENCH.name):  # faults on each, some found
        d = summary.detection[stream]
        assert d["detectable"] > 0 and d["flagged"] > 0 and d["occurrences"] > 0, stream
    figures = log_detection(open_log(path))
    assert figures == {"watch": summary.watch, "detection": summary.detection, "grasps": summary.grasps,
                       "grasps_by_problem": summary.grasps_by_problem}
    report = write_report(open_log(path), tmp_path)
    assert json.loads((tmp_path / "detection.json").read_text()) == json.loads(json.dumps(figures))
    assert "Detection: flags against the fault events" in report.sections
    assert (tmp_path / "detection.png").exists()
    summary_lines = [line for line in summary.lines() if line.startswith(("detection", "verdicts"))]
    assert summary_lines and [line for line in report.metrics if line.startswith(("detection", "verdicts"))] == summary_lines


@pytest.mark.parametrize("arm", [True, False])
def test_a_run_without_faults_and_its_report_say_the_same(arm, tmp_path):
    # the default mission with the service on and no faults: every value is clean, so the summary
    # gives each watched stream's false alarms (and, with an arm, the verdicts line), and the
    # report of its log the same lines
    mission = with_changes(load_mission(mission_path("default")), **{"max_duration_s": 1.0, "predictor.masker": "service",
                                                                      "log.sink": "mcap", "log.path": str(tmp_path / "d.mcap")})
    if not arm:  # the same run without an arm: the AGV's streams alone, no verdicts
        mission = with_changes(mission, arm=None)
    summary = run_mission(mission)
    said = [line for line in summary.lines() if line.startswith(("detection", "verdicts"))]
    report = write_report(open_log(tmp_path / "d.mcap"), tmp_path / "rep")
    assert [line for line in report.metrics if line.startswith(("detection", "verdicts"))] == said
    streams = [WRENCH.name, JOINT_CMD.name] if arm else []
    streams += [IR.name, ENCODERS.name, WHEEL_CMD.name]
    assert list(summary.detection) == streams and summary.watch == ""
    for stream, d in summary.detection.items():
        assert d["detectable"] == d["flagged"] == 0 and d["clean"] > 0, stream
    assert [line for line in said if line.startswith("verdicts")] == (
        ["verdicts     0 grasp verdicts (no window opened); no staged outcomes to judge them by"] if arm else [])


@pytest.mark.parametrize("arm", [True, False])
def test_a_passthrough_run_without_faults_and_its_report_say_the_same_one_line(arm, tmp_path):
    mission = with_changes(load_mission(mission_path("default")), **{"max_duration_s": 1.0, "log.sink": "mcap",
                                                                      "log.path": str(tmp_path / "d.mcap")})
    if not arm:
        mission = with_changes(mission, arm=None)
    summary = run_mission(mission)
    said = [line for line in summary.lines() if line.startswith(("detection", "verdicts"))]
    report = write_report(open_log(tmp_path / "d.mcap"), tmp_path / "rep")
    assert [line for line in report.metrics if line.startswith(("detection", "verdicts"))] == said
    assert said == ["detection    no predictor watches these streams (predictor: passthrough)"]
    figures = json.loads((tmp_path / "rep" / "detection.json").read_text())
    assert figures["watch"] == summary.watch and figures["grasps"] == summary.grasps == {}


def test_summary_shape(logged):
    summary, _ = logged
    keys = {"detectable", "flagged", "recall", "clean", "false_alarms", "false_alarm", "median_ms_to_detect",
            "occurrences", "missed_occurrences", "per_kind"}
    for stream, d in summary.detection.items():
        assert set(d) == keys, stream
        for kind, k in d["per_kind"].items():
            assert set(k) == {"detectable", "flagged", "recall"}
    assert {"verdicts", "judged", "accuracy", "confusion"} <= set(summary.grasps)
    line = next(line for line in summary.lines() if line.startswith(f"detection {IR.name}"))
    assert "recall" in line and "false alarms" in line and "clean" in line


def test_the_extra_sink_leaves_the_digest(logged):
    summary, _ = logged
    digest = DigestSink()
    twin = build_twin(_shift(), sink=digest)
    try:
        twin.run_episode(run_info(_shift(), twin.world.dt_ns), summary.ticks)
    finally:
        twin.world.close()
    assert digest.hexdigest() == summary.digest


@pytest.fixture
def blind_watcher():
    """A registered watcher that flags nothing and expects the value it gets (and takes, unused,
    the expected readings a localised AGV shares)."""

    @register_watcher("test_blind")
    class Blind(Watcher):
        def expect(self, t_ns, expected, std):
            pass

        def observe(self, t_ns, v, invalid):
            return self.nothing, np.nan_to_num(v), np.zeros(len(v))

    yield "test_blind"
    WATCHERS.remove("test_blind")


def test_a_blind_watcher_drops_the_recall_the_summary_prints(logged, blind_watcher):
    summary, _ = logged
    blind = run_mission(_shift(**{"predictor.params": {"watchers": {IR.name: blind_watcher}}}))
    seen, missed = summary.detection[IR.name], blind.detection[IR.name]
    assert seen["recall"] > 0.9 and missed["detectable"] > 0
    assert missed["recall"] == 0.0 and missed["flagged"] == 0 and missed["missed_occurrences"] == missed["occurrences"]
    line = next(line for line in blind.lines() if line.startswith(f"detection {IR.name}"))
    assert "recall 0.0% of" in line
    assert blind.detection[WHEEL_CMD.name]["recall"] == summary.detection[WHEEL_CMD.name]["recall"]


SMALL = {
    "name": "small", "seed": 5, "max_duration_s": 2.0, "agv": {"sequence": "m_shaped"},
    "faults": [{"fault": "bias", "stream": "agv/ir", "indices": [2], "start_s": 0.5, "end_s": 1.5,
                "params": {"offset": 300}}],
}


def test_mode_off_prints_no_detection_figures(tmp_path):
    path = tmp_path / "off.mcap"
    summary = run_mission(Mission.model_validate({**SMALL, "predictor": {"mode": "off"},
                                                  "log": {"sink": "mcap", "path": str(path)}}))
    assert summary.detection == {} and summary.grasps == {} and summary.watch == "not watched"
    lines = summary.lines()
    assert "detection    not watched (predictor mode off)" in lines
    assert not [line for line in lines if line.startswith("detection agv/")]
    assert log_detection(open_log(path)) == {"watch": "not watched", "detection": {}, "grasps": {}}


@pytest.mark.parametrize("predictor", [{}, {"mode": "flag"}, {"masker": "passthrough", "mode": "mask"}])
def test_a_passthrough_masker_gets_one_line_not_zero_figures(predictor, tmp_path):
    path = tmp_path / "passthrough.mcap"
    summary = run_mission(Mission.model_validate({**SMALL, "predictor": predictor,
                                                  "log": {"sink": "mcap", "path": str(path)}}))
    assert summary.detection == {} and summary.watch == NO_PREDICTOR
    lines = summary.lines()
    assert "detection    no predictor watches these streams (predictor: passthrough)" in lines
    assert not [line for line in lines if line.startswith("detection agv/") or "recall" in line]
    # the report of its log says the same
    assert log_detection(open_log(path)) == {"watch": NO_PREDICTOR, "detection": {}, "grasps": {}}


def test_run_json(tmp_path, capsys, monkeypatch):
    out = tmp_path / "summary.json"
    small = tmp_path / "small.yaml"
    small.write_text(json.dumps({**SMALL, "predictor": {"mode": "flag", "masker": "service"}}))
    monkeypatch.setattr(sys, "argv", ["celltwin", "run", str(small), "--no-log", "--json", str(out)])
    try:
        main()
    except SystemExit as exc:
        assert exc.code in (0, None)
    data = json.loads(out.read_text())
    assert data["mission"] == "small" and data["detection"][IR.name]["detectable"] > 0
    assert set(data) >= {"digest", "records", "faults", "detection", "grasps", "real_time_factor"}
    assert "detection agv/ir" in capsys.readouterr().out
