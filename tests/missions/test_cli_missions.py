"""celltwin missions list / show: the bundled library, and a mission with its defaults filled in."""

import yaml

from missions.cli_logs import with_log
from missions.files import bundled
from missions.runner import load_mission
from missions.schema import Mission

def test_list_and_show(celltwin):
    out = celltwin("missions", "list")
    assert out.returncode == 0, out.stderr
    names = {line.lstrip("* ").split()[0] for line in out.stdout.splitlines()}
    assert {"default", "m_shaped", "labyrinth", "waypoints"} <= names
    assert "AGV on the M-shaped increment sequence" in out.stdout
    out = celltwin("missions", "show", "m_shaped")
    assert out.returncode == 0, out.stderr
    shown = yaml.safe_load(out.stdout)
    assert Mission.model_validate(shown) == with_log(load_mission(bundled("m_shaped")), None, False)
    # the defaults are spelled out: what the file leaves out is there
    assert shown["world"]["physics"]["rate_hz"] == 240 and "solver_iterations" in shown["world"]["physics"]
    assert shown["agv"]["ir"]["period_ms"] and shown["arm"] is None


def test_show_unknown_mission_is_one_line_exit_2(celltwin):
    done = celltwin("missions", "show", "zigzag")
    err = done.stderr
    assert done.returncode == 2 and "Traceback" not in err
    assert err.strip().startswith("error: no bundled mission 'zigzag'; bundled missions: ")


def test_list_marks_the_default(celltwin):
    out = celltwin("missions", "list").stdout.splitlines()
    assert [line.split()[1] for line in out[:-1] if line.startswith("* ")] == ["shift"]
    assert out[-1] == "* the default: what `celltwin run` runs when given no mission"


def test_show_keeps_numeric_lists_inline_and_loads_back(celltwin):
    out = celltwin("missions", "show", "shift")
    assert out.returncode == 0, out.stderr
    assert "    home: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]" in out.stdout
    assert not any(line.strip().startswith("- ") and line.strip()[2:].replace(".", "").lstrip("-").isdigit()
                   for line in out.stdout.splitlines()), "no number alone on a line"
    assert Mission.model_validate(yaml.safe_load(out.stdout)) == with_log(load_mission(bundled("shift")), None, False)


def test_show_gives_the_log_a_run_of_the_mission_writes(celltwin):
    shown = yaml.safe_load(celltwin("missions", "show", "shift").stdout)
    assert shown["log"] == {"sink": "mcap", "path": "runs/shift-17.mcap"}
    assert with_log(Mission.model_validate(shown), None, False).log == with_log(load_mission(bundled("shift")), None, False).log
