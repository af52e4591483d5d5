"""A key given twice in a mission file (or a ``--set`` value) is an error naming the file, the key
and both lines, exit status 2; YAML itself would keep the last one silently."""

from __future__ import annotations

import pytest

from common.errors import ConfigError, UserError
from missions.files import load_yaml
from missions.runner import load_mission
from missions.sweep import parse_sets

BASE = "name: d\nseed: 1\nmax_duration_s: 1\nagv:\n  sequence: m_shaped\n"


@pytest.mark.parametrize("extra, message", [
    ("seed: 2\n", "line 6: key 'seed' given twice (first at line 2)"),
    ("  sequence: labyrinth\n", "line 6: key 'sequence' given twice (first at line 5)"),
])
def test_a_key_given_twice_is_an_error_naming_the_file_the_key_and_its_lines(tmp_path, extra, message):
    path = tmp_path / "d.yaml"
    path.write_text(BASE + extra)
    with pytest.raises(ConfigError) as err:
        load_mission(path)
    assert str(err.value) == f"{path}: {message}"


def test_a_key_given_once_and_merged_keys_overridden_load(tmp_path):
    path = tmp_path / "d.yaml"
    path.write_text(BASE)
    assert load_mission(path).agv.sequence == "m_shaped"
    path.write_text("base: &b {a: 1, b: 2}\nother:\n  <<: *b\n  a: 3\n")
    assert load_yaml(path.read_text())["other"] == {"a": 3, "b": 2}


def test_run_refuses_the_file_with_exit_status_2(tmp_path, celltwin):
    path = tmp_path / "d.yaml"
    path.write_text(BASE + "seed: 2\n")
    done = celltwin("run", path, "--no-log")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr == f"error: {path}: line 6: key 'seed' given twice (first at line 2)\n"


def test_a_set_value_with_a_key_given_twice_is_refused():
    with pytest.raises(UserError) as err:
        parse_sets(["world={a: 1, a: 2}"])
    assert str(err.value) == "--set world={a: 1, a: 2}: '{a: 1, a: 2}' is not a value: key 'a' given twice (first at line 1)"
