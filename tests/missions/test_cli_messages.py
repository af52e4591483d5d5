"""What the command line says about its inputs: the one real-data rule, a file of the wrong
type, `reproduce`'s default folder."""

import numpy as np


def test_train_and_predict_follow_the_one_data_rule(tmp_path, monkeypatch, celltwin):
    from predictor.datasets import write_lp

    x = np.random.default_rng(3).integers(-50, 50, size=(6, 15, 6)).astype(float)
    lp = write_lp(tmp_path / "fixture.data", x, ["normal", "collision", "obstruction"] * 2)
    assert celltwin("train", "--data", lp, "--out", tmp_path / "g.model", "--model", "features_forest").returncode == 0
    monkeypatch.delenv("CELLTWIN_UCI_DATA", raising=False)
    for args in (("train", "--out", tmp_path / "h.model"), ("predict", "--model", tmp_path / "g.model")):
        done = celltwin(*args)
        assert done.returncode == 2 and "Traceback" not in done.stderr
        err = done.stderr
        assert err.startswith("error: no LP data file given: pass --data FILE, or set $CELLTWIN_UCI_DATA")
        assert 'UCI "Robot Execution Failures" dataset' in err and "celltwin dataset lp1" in err
    monkeypatch.setenv("CELLTWIN_UCI_DATA", str(tmp_path))
    done = celltwin("train", "--out", tmp_path / "g.model")
    assert done.returncode == 2
    assert f"{tmp_path / 'lp1.data'}: no such data file ($CELLTWIN_UCI_DATA names {tmp_path})" in done.stderr


def test_a_file_of_another_type_says_what_was_expected(tmp_path, celltwin):
    np.savez_compressed(tmp_path / "ir5.npz", observed=np.arange(1000.0))
    done = celltwin("train", "--data", tmp_path / "ir5.npz", "--out", tmp_path / "g.model")
    assert done.returncode == 2
    assert f"{tmp_path / 'ir5.npz'}:1: not UTF-8 text" in done.stderr
    assert "expected a UCI LP text file" in done.stderr


def test_reproduce_does_not_default_to_the_tracked_report():
    import inspect

    from missions.cli import reproduce

    default = inspect.signature(reproduce).parameters["out"].default.default
    assert not str(default).startswith("docs"), default



def _study_config(monkeypatch, celltwin, tmp_path, *args):
    """The StudyConfig ``celltwin reproduce ARGS`` hands the study, and what it prints (the study not run)."""
    from predictor import study
    from predictor.study.report import ReportPaths

    seen = []

    def fake(data, out, config, **kwargs):
        seen.append(config)
        return None, ReportPaths(out / "report.md", out / "runs.csv", out / "summary.csv", out / "rates.png",
                                 ("best cell, random split: BR [8 4] 62.63 ± 0.00 %",))

    monkeypatch.setattr(study, "reproduce", fake)
    monkeypatch.setattr("missions.cli.resolve_data_path", lambda *a, **k: tmp_path / "lp1.data")
    done = celltwin("reproduce", "--out", tmp_path / "out", *args)
    assert done.returncode == 0, done.stderr
    return seen[0], done.stdout


def test_reproduce_arch_trains_those_architectures_and_no_other(monkeypatch, celltwin, tmp_path):
    config, _ = _study_config(monkeypatch, celltwin, tmp_path, "--arch", "10-8-5-4")
    assert config.architectures == ((10, 8, 5, 4),) and config.elman_architectures == ()
    config, _ = _study_config(monkeypatch, celltwin, tmp_path, "--arch", "10-8-5-4", "--arch", "10")
    assert config.architectures == ((10, 8, 5, 4), (10,)) and config.elman_architectures == ((10,),)


def test_reproduce_with_one_repeat_says_its_figures_have_no_spread(monkeypatch, celltwin, tmp_path):
    note = "one repeat: its figures have no spread, so none is shown (the spread is over repeats; give --repeats 2 or more)"
    _, one = _study_config(monkeypatch, celltwin, tmp_path, "--repeats", "1")
    _, two = _study_config(monkeypatch, celltwin, tmp_path, "--repeats", "2")
    assert note in one.splitlines() and note not in two
