"""One error style for the whole command line: typer's own parameter and usage errors read like
the errors the commands raise themselves: ``error: WHERE: WHAT``, one line, exit status 2, no
box, no traceback."""

import pytest


def _one_error(done) -> str:
    assert done.returncode == 2, (done.stdout, done.stderr)
    err = done.stderr
    assert "Traceback" not in err and "╭" not in err and "Usage:" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


def test_a_bound_checked_by_typer_reads_like_one_checked_by_hand(tmp_path, celltwin):
    by_hand = _one_error(celltwin("dataset", "ir", "--episodes", "-5", "--out", tmp_path / "ir.npz"))
    by_typer = _one_error(celltwin("dataset", "lp1", "--instances", "-5", "--out", tmp_path / "lp1.data"))
    assert by_hand == "error: --episodes: must be at least 1, got -5"
    assert by_typer == "error: --instances: must be at least 1, got -5"


@pytest.mark.parametrize("args, expected", [
    (("run", "--seed", "x"), "error: --seed: 'x' is not a whole number"),
    (("reproduce", "--repeats", "0"), "error: --repeats: must be at least 1, got 0"),
    (("run", "--lg", "x.mcap"), "error: celltwin run: no such option: --lg; did you mean --gui, --log or --no-log? "
                                "(see `celltwin run --help`)"),
    (("logs", "inf"), "error: celltwin logs: no such command 'inf'; did you mean 'info'? (see `celltwin logs --help`)"),
    (("dataset", "lp1"), "error: --out: required, not given (see `celltwin dataset lp1 --help`)"),
    (("run", "--speed", "2"), "error: --speed: only with --gui (a headless run is never paced)"),
    (("run", "--no-hold"), "error: --no-hold: only with --gui (a headless run has no window to keep open)"),
    (("run", "m_shaped", "--log", "x.mcap", "--no-log"), "error: --log x.mcap and --no-log: give one of them"),
    (("run", "--no-log", "--json", "/dev/null/x.json"),
     "error: --json: cannot write /dev/null/x.json: /dev/null is a file, not a folder"),
])
def test_usage_errors(args, expected, celltwin):
    assert _one_error(celltwin(*args)) == expected


def test_an_unknown_mission_key_suggests_the_known_one(tmp_path, celltwin):
    (tmp_path / "typo.yaml").write_text("name: t\nagv:\n  sequnce: m_shaped\npredictor: {maskr: service}\n")
    done = celltwin("run", tmp_path / "typo.yaml", "--no-log")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert f"{tmp_path / 'typo.yaml'}: agv.sequnce: unknown key; did you mean 'sequence'?" in done.stderr
    assert "predictor.maskr: unknown key; did you mean 'masker'?" in done.stderr


def test_the_console_script_uses_the_same_form(tmp_path):
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", "from missions.cli import main; main()", "dataset", "lp1",
                           "--instances", "-5", "--out", str(tmp_path / "x.data")], capture_output=True, text=True)
    assert done.returncode == 2 and done.stderr.strip() == "error: --instances: must be at least 1, got -5"


@pytest.mark.parametrize("display, why", [(None, "DISPLAY is not set"), (":97", "no X server answers on DISPLAY=:97")])
def test_gui_without_a_display_is_a_located_error_naming_the_headless_way(display, why, monkeypatch, celltwin):
    if display is None:
        monkeypatch.delenv("DISPLAY", raising=False)
    else:
        monkeypatch.setenv("DISPLAY", display)
    import missions.cli_logs

    monkeypatch.setattr(missions.cli_logs.sys, "platform", "linux")
    line = _one_error(celltwin("run", "m_shaped", "--gui", "--no-log"))
    assert line.startswith(f"error: --gui: no display for pybullet's window: {why}")
    assert "leave out --gui to run headless" in line


def _commands():
    import typer.main

    from missions.cli import app

    def walk(command, path):
        subs = getattr(command, "commands", None)
        if subs:
            for name, sub in subs.items():
                yield from walk(sub, (*path, name))
        else:
            yield path, command

    return list(walk(typer.main.get_command(app), ()))


def test_every_flag_is_shown_as_a_flag_in_help(celltwin):
    commands = _commands()
    assert len(commands) > 20
    for path, command in commands:
        flags = [o for p in command.params if getattr(p, "is_flag", False) for o in p.opts]
        done = celltwin(*path, "--help")
        assert done.returncode == 0, (path, done.stderr)
        for flag in [*flags, "--help"]:
            line = next(line.strip() for line in done.stdout.splitlines() if line.strip().startswith(flag + " "))
            assert not line[len(flag):].lstrip().startswith("<"), (path, line)  # no value shown after it


def _mission(tmp_path, faults) -> str:
    import json

    path = tmp_path / "m.yaml"
    path.write_text(json.dumps({"name": "m", "max_duration_s": 0.2, "agv": {"sequence": "m_shaped"}, "faults": faults}))
    return path


def test_a_fault_entry_error_names_its_key_and_the_key_it_resembles(tmp_path, celltwin):
    path = _mission(tmp_path, [{"fault": "bias", "stream": "agv/ir", "indices": [9], "params": {"offset": 3}},
                               {"fault": "spike", "stream": "agv/ir", "params": {"magnitud": 3}}])
    done = celltwin("run", path, "--no-log")
    assert done.returncode == 2
    assert f"error: {path}: faults.0.indices: [9] outside 0..7 of agv/ir" in done.stderr.splitlines()
    assert f"{path}: faults.1.params.magnitud: unknown key; did you mean 'magnitude'?" in done.stderr.splitlines()


def test_a_dropout_that_reaches_an_actuator_names_the_mission_file_and_the_fault_entry(tmp_path, celltwin):
    path = _mission(tmp_path, [{"fault": "bias", "stream": "agv/ir", "params": {"offset": 3}},
                               {"fault": "dropout", "stream": "agv/wheel_cmd", "end_s": 0.1}])
    line = _one_error(celltwin("run", path, "--no-log"))
    assert line.startswith(f"error: {path}: faults.1 (dropout on agv/wheel_cmd): agv/wheel_cmd at t = 0.000 s: "
                           "a missing value (NaN) reached the agv's actuators"), line


def test_a_seed_out_of_range_is_said_once_in_the_command_lines_words(celltwin):
    assert _one_error(celltwin("run", "--seed", "-1", "--no-log")) == "error: --seed: must be at least 0, got -1"
