"""Bad mission input never escapes as anything but a located ConfigError.

A seeded fuzz over the bundled default mission, every default filled in: each case deletes,
renames or sets one key to a wrong value (a string, a non-finite or absurd number, a list, a
mapping). Loading it either works or raises ConfigError naming the file; a mission that loads
is built and ticked briefly, which either works or raises ConfigError naming the file.
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
import yaml

from cell.robot_units import AgvUnit
from common.errors import ConfigError
from missions.files import bundled
from missions.runner import build_twin, load_mission, mission_yaml

WRONG = ("text", float("nan"), float("inf"), -1e308, 1e308, [], {}, -1, 0)


def _leaves(node, path=()):
    if isinstance(node, dict):
        for key, value in node.items():
            yield from _leaves(value, (*path, key))
    elif isinstance(node, list) and node and all(isinstance(v, (dict, list)) for v in node):
        for i, value in enumerate(node):
            yield from _leaves(value, (*path, i))
    else:
        yield path


def _mutations(count: int, seed: int = 0):
    base = yaml.safe_load(mission_yaml(load_mission(bundled("default"))))
    leaves = sorted(_leaves(base), key=str)
    rng = np.random.default_rng(seed)
    for _ in range(count):
        path = leaves[rng.integers(len(leaves))]
        how = ("delete", "rename", "set")[rng.integers(3)]
        value = WRONG[rng.integers(len(WRONG))]
        data = yaml.safe_load(mission_yaml(load_mission(bundled("default"))))
        parent = data
        for key in path[:-1]:
            parent = parent[key]
        last = path[-1]
        if how == "delete" and isinstance(parent, dict):
            del parent[last]
        elif how == "rename" and isinstance(parent, dict):
            parent[f"{last}x"] = parent.pop(last)
        else:
            parent[last] = value
        yield f"{how} {'.'.join(map(str, path))} ({value!r})", data


CASES = list(_mutations(int(__import__("os").environ.get("FUZZ_N", 60)), int(__import__("os").environ.get("FUZZ_SEED", 0))))


@pytest.mark.parametrize(("case", "data"), CASES, ids=[c for c, _ in CASES])
def test_a_broken_mission_is_a_located_error_or_runs(tmp_path, case, data):
    path = tmp_path / "mission.yaml"
    # YAML spells non-finite floats .nan / .inf; safe_dump writes them so
    path.write_text(yaml.safe_dump(data))
    try:
        mission = load_mission(path)
    except ConfigError as exc:
        assert str(path) in str(exc)
        return
    try:
        twin = build_twin(mission, source=str(path))
    except ConfigError as exc:
        assert str(path) in str(exc)
        return
    try:
        for _ in range(30):
            twin.tick()
    finally:
        twin.world.close()


def test_every_number_in_a_mission_must_be_finite(tmp_path):
    path = tmp_path / "mission.yaml"
    path.write_text("agv: {start: [0.0, -1.2, .nan]}\n")
    with pytest.raises(ConfigError, match=r"agv\.start\.2: Input should be a finite number"):
        load_mission(path)
    path.write_text("world: {physics: {gravity: .inf}}\nagv: {}\n")
    with pytest.raises(ConfigError, match=r"world\.physics\.gravity"):
        load_mission(path)


@pytest.mark.parametrize("start", ["[5, 5, 0]", "[1e308, -1.2, 0]", "[0.58, -1.2, 0]"])
def test_an_agv_start_outside_the_arena_is_named(tmp_path, start):
    path = tmp_path / "mission.yaml"
    path.write_text(f"agv: {{start: {start}}}\n")
    with pytest.raises(ConfigError, match=r"mission\.yaml: agv\.start: .* is not inside the arena"):
        load_mission(path)


def test_an_agv_start_just_inside_the_arena_runs(tmp_path):
    path = tmp_path / "mission.yaml"
    path.write_text("agv: {start: [0.56, -1.2, 0]}\n")  # 5 mm from the east wall's inner face
    twin = build_twin(load_mission(path))
    try:
        (unit,) = twin.units
        assert isinstance(unit, AgvUnit) and math.isclose(unit.robot.pose()[0], 0.56)
    finally:
        twin.world.close()


def test_world_dependent_errors_name_the_file_and_key(tmp_path):
    path = tmp_path / "mission.yaml"
    path.write_text("arm: {parts: [nothing], robot: {ft: {period_ms: 20.833333}}}\n")
    with pytest.raises(ConfigError, match=r"mission\.yaml: arm\.parts\.0: no part 'nothing'"):
        build_twin(load_mission(path), source=str(path))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("agv: {}\nfaults: [{fault: nope, stream: agv/ir}]\n", "faults.0.fault: fault 'nope' is not available"),
        ("agv: {}\nfaults: [{fault: bias, stream: agv/nose, params: {offset: 1}}]\n", "faults.0.stream: stream 'agv/nose'"),
        ("agv: {}\nfaults: [{fault: bias, stream: agv/ir, indices: [9], params: {offset: 1}}]\n", "indices: [9] outside"),
        ("agv: {}\nfaults: [{fault: bias, stream: agv/ir, params: {offest: 1}}]\n", "params.offest: unknown key"),
        ("agv: {}\nfaults: [{fault: bias, stream: agv/ir, start_s: 2, end_s: 1, params: {offset: 1}}]\n", "end_s"),
        ("agv: {}\npredictor: {masker: oracle}\n", "predictor.masker: masker 'oracle' is not available"),
        ("agv: {}\npredictor: {mode: sometimes}\n", "predictor.mode"),
        ("agv: {}\nlog: {sink: tape}\n", "log.sink: sink 'tape' is not available"),
    ],
)
def test_mission_sections_name_what_is_not_available(tmp_path, text, message):
    path = tmp_path / "mission.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_mission(path)
    assert message in str(info.value) and "mission.yaml" in str(info.value)


@pytest.mark.parametrize("args", [["--seed", "-1"], ["--seed", str(2**64)]])
def test_cli_seed_override_is_validated(args, celltwin):
    done = celltwin("run", *args)
    assert done.returncode == 2, done.stderr
    assert "--seed" in done.stderr and "Traceback" not in done.stderr


def test_cli_internal_errors_are_not_reported_as_input_errors(tmp_path):
    """A bug (here: a masker that fails on its first value) is an internal error, exit 1 with its
    traceback, not a configuration message."""
    script = (
        "import sys\n"
        "from predictor import maskers\n"
        "class Broken(maskers.PassThrough):\n"
        "    def mask(self, stream, t_ns, value):\n"
        "        raise ZeroDivisionError('a bug')\n"
        "maskers.register_masker('broken')(Broken)\n"
        "from missions.cli import main\n"
        "sys.argv = ['celltwin', 'run', sys.argv[1]]\n"
        "main()\n"
    )
    path = tmp_path / "mission.yaml"
    path.write_text("agv: {}\npredictor: {masker: broken}\n")
    done = subprocess.run([sys.executable, "-c", script, str(path)], capture_output=True, text=True, timeout=120,
                          cwd=tmp_path)
    assert done.returncode == 1, done.stderr
    assert "internal error" in done.stderr and "ZeroDivisionError: a bug" in done.stderr
