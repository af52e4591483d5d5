"""One rule for every output path of the command line: a missing folder on the way is created
when the command writes there, and a path that cannot be written is an error naming the option
before any work starts."""

import json

import pytest

import missions.cli_agv
from common.errors import UserError
from common.outputs import check_output, make_output, output_for

TINY = {"name": "tiny", "seed": 3, "max_duration_s": 0.2, "agv": {"sequence": "m_shaped"}}


def test_a_missing_folder_is_made_only_when_the_output_is_written(tmp_path):
    target = tmp_path / "a" / "b" / "x.npz"
    assert check_output(target, "--out") == target and not (tmp_path / "a").exists()
    assert make_output(target, "--out") == target and target.parent.is_dir() and not target.exists()
    assert make_output(tmp_path / "r" / "s", "--out", folder=True).is_dir()


def test_a_command_that_fails_after_making_its_folders_takes_them_back(tmp_path):
    (tmp_path / "kept").mkdir()
    target = tmp_path / "kept" / "a" / "b" / "x.lp"
    with pytest.raises(UserError, match="nothing"):
        with output_for(target, "--lp1") as path:
            assert path.parent.is_dir()
            raise UserError("nothing to export")
    assert list((tmp_path / "kept").iterdir()) == []
    with output_for(target, "--lp1") as path:
        path.write_text("windows")
    assert target.read_text() == "windows"


@pytest.mark.parametrize("given, folder, message", [
    ("file/x.npz", False, "--out: cannot write {t}/file/x.npz: {t}/file is a file, not a folder"),
    ("file/deep/x.npz", False, "--out: cannot write {t}/file/deep/x.npz: {t}/file is a file, not a folder"),
    ("dir", False, "--out: {t}/dir is a folder; give the path of a file to write"),
    ("file", True, "--out: {t}/file is a file, not a folder"),
])
def test_a_path_that_cannot_be_written_is_a_located_error(given, folder, message, tmp_path):
    (tmp_path / "file").write_text("")
    (tmp_path / "dir").mkdir()
    with pytest.raises(UserError) as err:
        make_output(tmp_path / given, "--out", folder)
    assert str(err.value) == message.format(t=tmp_path)


def test_dataset_ir_checks_its_output_before_generating(tmp_path, celltwin, monkeypatch):
    (tmp_path / "file").write_text("")
    called = []
    monkeypatch.setattr(missions.cli_agv, "generate_ir", lambda *a, **k: called.append(a))
    done = celltwin("dataset", "ir", "--episodes", "1", "--out", tmp_path / "file" / "x.npz")
    assert done.returncode == 2 and not called, done.stderr
    assert done.stderr.strip() == f"error: --out: cannot write {tmp_path / 'file' / 'x.npz'}: {tmp_path / 'file'} is a file, not a folder"


def test_every_command_makes_the_missing_folders_of_its_output(tmp_path, celltwin):
    mission = tmp_path / "tiny.yaml"
    mission.write_text(json.dumps(TINY))
    log, summary = tmp_path / "logs" / "t.mcap", tmp_path / "json" / "deep" / "s.json"
    done = celltwin("run", mission, "--log", log, "--json", summary)
    assert done.returncode == 0 and log.is_file() and json.loads(summary.read_text())["mission"] == "tiny", done.stderr
    good = tmp_path / "recovered" / "t.mcap"
    done = celltwin("logs", "recover", log, good)
    assert done.returncode == 0 and good.is_file(), done.stderr
    ir = tmp_path / "data" / "ir.npz"
    done = celltwin("dataset", "ir", "--episodes", "1", "--out", ir)
    assert done.returncode == 0 and ir.is_file(), done.stderr


def test_service_fit_without_a_dataset_says_what_it_needs_and_writes_nothing(tmp_path, celltwin):
    done = celltwin("service", "fit", "--out", tmp_path / "s.model")
    assert done.returncode == 2 and not (tmp_path / "s.model").exists()
    assert done.stderr.strip() == ("error: service fit: nothing to fit; give at least one dataset: --ir ir.npz "
                                   "(`celltwin dataset ir`), --wheel wheel.npz (`celltwin dataset wheel`) or --lp1 "
                                   "FILE (UCI LP windows, real or twin)")
