"""An arm on grasp approaches shares its skill phase, so the predictor service's grasp monitor
opens windows where the robot's failure-detection rule watches (the approaches) and not on the
arm's own load in its fast moves between them."""

from __future__ import annotations

from common.streams import PHASE_EVENTS, PREDICTOR_EVENTS
from logs.reader import open_log
from missions.evaluation import with_changes
from missions.files import mission_path
from missions.runner import load_mission, run_mission


def test_grasp_windows_open_only_in_the_arms_approaches(tmp_path):
    path = tmp_path / "service_wrench.mcap"
    mission = with_changes(load_mission(mission_path("service_wrench")), **{"log.sink": "mcap", "log.path": str(path)})
    summary = run_mission(mission)
    log = open_log(path)
    phases = [(e.t_ns, e.data["phase"]) for e in log.events(PHASE_EVENTS)]
    assert [name for _, name in phases] == ["idle", "approach"] * summary.units["arm"]["approaches"] + ["idle"]
    spans = [(t, phases[i + 1][0]) for i, (t, name) in enumerate(phases) if name == "approach"]
    verdicts = [e for e in log.events(PREDICTOR_EVENTS) if e.kind == "grasp_verdict"]
    outside = [v.data["window_start_ns"] for v in verdicts
               if not any(lo <= v.data["window_start_ns"] < hi for lo, hi in spans)]
    assert outside == []
    assert summary.grasps["verdicts"] == len(verdicts)
