"""Mission files: bundled missions run headless; bad missions give errors naming file and key."""

import subprocess
import sys
from pathlib import Path

import pytest

from cell.seeds import Seeds
from common.errors import ConfigError
from missions.files import BUNDLED, bundled
from missions.runner import SERVICE_COMPONENT, build_twin, load_mission, run_mission
from missions.schema import Mission

CELLTWIN = [sys.executable, "-c", "from missions.cli import main; main()"]


@pytest.mark.parametrize("name", sorted(p.stem for p in BUNDLED.glob("*.yaml")))
def test_bundled_missions_run_to_completion(name):
    summary = run_mission(load_mission(bundled(name)))
    assert summary.completed, summary.lines()
    assert summary.ticks > 0 and summary.sim_time_s > 0
    if "arm" in summary.units:
        arm = summary.units["arm"]
        assert arm["approaches"] == arm["grasps_made"] > 0
    if "agv" in summary.units:
        agv = summary.units["agv"]
        # the simulated robot ends where the kinematic model says, within a few millimetres
        assert agv["position_error_m"] < 0.005
        assert abs(agv["yaw_error_rad"]) < 0.02
        assert agv["finished"] and not any("not finished" in line for line in summary.lines())


def test_an_agv_stopped_at_the_time_limit_says_its_difference_is_from_the_paths_end():
    summary = run_mission(Mission.model_validate({"name": "short", "seed": 1, "max_duration_s": 1.0,
                                                  "agv": {"sequence": "m_shaped"}, "log": {"sink": "none"}}))
    assert summary.status == "stopped" and not summary.units["agv"]["finished"]
    line = next(line for line in summary.lines() if line.startswith("difference"))
    assert line.endswith("(the path not finished: from the path's end)")


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "mission.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("agv: {sequnce: m_shaped}\n", "agv.sequnce: unknown key"),
        ("world: {physics: {rate_hz: -5}}\nagv: {}\n", "world.physics.rate_hz"),
        ("agv:\n  start: [1, 2\n", "mission.yaml:3:1: not valid YAML"),
        ("- a list\n", "a mission is a mapping"),
        ("agv: {sequence: zigzag}\n", "'zigzag' is not one of"),
        ("agv: {waypoints: [[0, 0]]}\n", "exactly one of sequence and waypoints"),
        ("arm: {parts: []}\n", "arm.parts"),
        ("agv: {tracker: {speed_mps: 0.9}}\n", "tracker.speed_mps: 0.9 m/s is outside robot.speed_range_mps"),
    ],
)
def test_malformed_mission_named(tmp_path, text, message):
    with pytest.raises(ConfigError, match=None) as info:
        load_mission(_write(tmp_path, text))
    assert message in str(info.value)
    assert str(tmp_path / "mission.yaml") in str(info.value) or "mission.yaml" in str(info.value)


def test_world_dependent_errors_name_the_key(tmp_path):
    mission = load_mission(_write(tmp_path, "arm: {parts: [block1], robot: {ft: {period_ms: 21}}}\n"))  # at 240 Hz
    with pytest.raises(ConfigError, match=r"arm\.robot\.ft\.period_ms: 21\.0 ms is not a whole multiple"):
        build_twin(mission)
    mission = load_mission(_write(tmp_path, "arm: {parts: [nothing]}\n"))
    with pytest.raises(ConfigError, match=r"arm\.parts\.0: no part 'nothing'"):
        build_twin(mission)


def test_21ms_wrench_period_at_1khz_is_accepted(tmp_path):
    mission = load_mission(_write(tmp_path, "world: {physics: {rate_hz: 1000}}\narm: {parts: [block1]}\n"))
    twin = build_twin(mission)
    try:
        assert twin.units[0].sensors[0].steps == 21
    finally:
        twin.world.close()


def test_the_service_draws_its_seed_from_the_missions_unless_its_params_set_one():
    """Like every component's generator, the service's seed depends on the mission's seed and
    its name alone; a seed in the mission's params wins."""
    def seed_of(seed: int, params: dict | None = None, mode: str = "mask") -> int:
        mission = Mission.model_validate({"seed": seed, "agv": {},
                                          "predictor": {"masker": "service", "mode": mode, "params": params or {}}})
        twin = build_twin(mission)
        try:
            service = twin.masker.masker if mode == "flag" else twin.masker
            return service.settings.seed
        finally:
            twin.world.close()

    derived = int(Seeds(3).generator(SERVICE_COMPONENT).integers(2**63))
    assert seed_of(3) == seed_of(3, mode="flag") == derived != seed_of(4)
    assert seed_of(3, {"seed": 5}) == 5 and seed_of(4, {"seed": 0}) == 0


def test_cli_run_prints_summary(tmp_path):
    path = _write(tmp_path, "name: quick\nagv: {sequence: m_shaped}\n")
    done = subprocess.run([*CELLTWIN, "run", str(path)], capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    for field in ("mission      quick", "ticks", "real-time", "agv end", "model end", "digest"):
        assert field in done.stdout
    assert (tmp_path / "runs" / "quick-0.mcap").stat().st_size > 0, "a run writes a log by default"


def test_cli_bad_mission_exits_2_without_traceback(tmp_path, celltwin):
    path = _write(tmp_path, "agv: {sequnce: m_shaped}\n")
    done = celltwin("run", path)
    assert done.returncode == 2
    assert "agv.sequnce: unknown key" in done.stderr
    assert "Traceback" not in done.stderr


def test_cli_runs_a_bundled_mission_by_name_and_names_the_ones_it_has(tmp_path, celltwin):
    done = celltwin("run", "labyrinth", "--no-log", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "mission      labyrinth" in done.stdout
    done = celltwin("run", "labyrint", "--no-log")
    assert done.returncode == 2 and "no bundled mission 'labyrint'" in done.stderr and "labyrinth" in done.stderr


def test_an_unquoted_off_is_the_mode_off(tmp_path):
    # YAML 1.1 reads off as false; the mode's own word must still mean the mode
    assert load_mission(_write(tmp_path, "predictor: {mode: off}\n")).predictor.mode == "off"
    with pytest.raises(ConfigError, match=r"predictor\.mode: Input should be 'off', 'flag' or 'mask' \(got True\)"):
        load_mission(_write(tmp_path, "predictor: {mode: on}\n"))


def test_the_service_settings_errors_name_their_keys(tmp_path):
    path = _write(tmp_path, "agv: {sequence: m_shaped}\npredictor: {masker: service, params: "
                            "{flase_alarm: 0.01, wheel_gate: -1}}\n")
    with pytest.raises(ConfigError) as info:
        build_twin(load_mission(path), source=str(path))
    assert str(info.value).split("\n") == [
        f"{path}: predictor.params.wheel_gate: Input should be greater than 0 (got -1)",
        f"{path}: predictor.params.flase_alarm: unknown key; did you mean 'false_alarm'?"]


def test_the_model_end_heading_is_within_a_turn_in_the_summary_and_its_json():
    # the model path's heading sums its turns (service_drift's square: 990 deg, waypoints' 270):
    # the unit's summary, which --json writes, gives it as a heading, as the printed line does
    import math
    from missions.runner import RunSummary
    for name, heading in (("service_drift", -90.0), ("waypoints", -90.0)):
        twin = build_twin(load_mission(bundled(name)))
        try:
            agv = next(u for u in twin.units if u.name == "agv").summary()
        finally:
            twin.world.close()
        assert math.degrees(agv["model_end_pose"][2]) == pytest.approx(heading), name
        lines = RunSummary("m", 3, 1, 0.1, 0.1, "completed", units={"agv": agv}).lines()
        assert any(line.startswith("model end") and line.endswith(f"yaw {heading:+.2f} deg") for line in lines)
