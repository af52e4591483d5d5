"""The report's AGV end is the run's: the log holds the poses of the step the run finished at,
so the report's distance from the desired end is the figure `celltwin run` prints."""

import numpy as np

from logs.reader import open_log
from logs.report import write_report
from missions.runner import run_mission
from missions.schema import Mission

SHORT = {"name": "short", "seed": 3, "max_duration_s": 20,
         "agv": {"start": [-0.15, -1.35, 0.0], "sequence": None, "waypoints": [[0.0, -1.35]]}}


def test_the_report_ends_the_agv_path_where_the_run_ended_it(tmp_path):
    path = tmp_path / "short.mcap"
    summary = run_mission(Mission.model_validate({**SHORT, "log": {"sink": "mcap", "path": str(path)}}))
    assert summary.status == "completed"
    log = open_log(path)
    t, frames, poses = log.poses()
    assert t[-1] == log.info().end_ns, "the last poses are those of the step the run finished at"
    agv = summary.units["agv"]
    assert np.allclose(poses[-1, frames.index("agv"), :2], agv["end_pose"][:2], rtol=0, atol=1e-9)
    report = write_report(log, tmp_path / "rep")
    [line] = [m for m in report.metrics if m.startswith("agv path")]
    assert f"end {agv['position_error_m'] * 1e3:.2f} mm from the desired end" in line
    assert "may not have finished" not in line


def test_the_report_of_a_run_stopped_at_its_time_limit_says_so(tmp_path):
    path = tmp_path / "stopped.mcap"
    summary = run_mission(Mission.model_validate({**SHORT, "max_duration_s": 0.5, "log": {"sink": "mcap", "path": str(path)}}))
    assert summary.status == "stopped"
    [line] = [m for m in write_report(open_log(path), tmp_path / "rep").metrics if m.startswith("agv path")]
    assert line.endswith("(the run stopped at its time limit: the AGV may not have finished its path)")
