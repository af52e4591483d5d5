"""Warm starts: `celltwin service fit` from dataset files, and a grasp classifier kept in the model file."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from common.streams import ENCODERS, IR, WHEEL_CMD, WRENCH
from missions.cli import app
from predictor.maskers import MASKERS
from predictor.service import PredictorService, ServiceError, load_service, save_service
from predictor.service.fit import fit_grasp, fit_wheel, read_dataset

from test_service import smooth_command, synthetic_ir


def test_fit_command_from_ir_and_wheel_files_and_bad_files(tmp_path):
    rng = np.random.default_rng(21)
    true, observed, failed = synthetic_ir(600, rng)
    np.savez(tmp_path / "ir.npz", observed=observed, failed=failed, true=true, episode=np.repeat([0, 1], 300))
    cmd = smooth_command(800, rng)
    np.savez(tmp_path / "wheel.npz", observed=cmd, desired=cmd, failed=np.zeros(cmd.shape, dtype=bool))
    out = tmp_path / "service.model"
    result = CliRunner().invoke(app, ["service", "fit", "--ir", str(tmp_path / "ir.npz"), "--wheel",
                                      str(tmp_path / "wheel.npz"), "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "model:" in result.output and out.exists()
    service = MASKERS["service"]({"model": str(out)})
    assert service.watcher(IR.name).learner.net.trained
    assert service.watcher(WHEEL_CMD.name).gate >= 1.0
    np.savez(tmp_path / "bad.npz", observed=observed[:, :5], failed=failed)
    with pytest.raises(ServiceError, match=r"bad.npz: observed: expected shape \(n, 8\)"):
        read_dataset(tmp_path / "bad.npz", ("observed", "failed"), IR.size)
    with pytest.raises(ServiceError, match="missing array 'failed'"):
        np.savez(tmp_path / "half.npz", observed=observed)
        read_dataset(tmp_path / "half.npz", ("observed", "failed"), IR.size)


def test_a_grasp_classifier_survives_save_and_load(tmp_path):
    rng = np.random.default_rng(22)
    y = np.repeat(np.arange(3), 12)
    windows = rng.normal(0, 5, (36, 15, 6)) + (y * 150.0)[:, None, None]
    service = PredictorService({"streams": [WRENCH.name]})
    fit_grasp(service, windows, y, ("normal", "collision", "obstruction"), kind="features_forest")
    again = load_service(save_service(service, tmp_path / "grasp.model"))
    a = service.classifier.predict_proba(windows)
    b = again.classifier.predict_proba(windows)
    assert np.allclose(a, b) and (a.argmax(axis=1) == y).mean() > 0.9


def test_the_fitted_wheel_gate_is_kept_in_the_model_and_left_alone_when_the_encoders_are_watched(tmp_path):
    rng = np.random.default_rng(23)
    cmd = smooth_command(800, rng)
    alone = PredictorService({"streams": [WHEEL_CMD.name]})
    fitted = fit_wheel(alone, cmd, np.zeros(cmd.shape, dtype=bool))["gate"]
    assert fitted != alone.settings.command_gate
    assert load_service(save_service(alone, tmp_path / "wheel.model")).watcher(WHEEL_CMD.name).gate == fitted
    both = PredictorService({"streams": [ENCODERS.name, WHEEL_CMD.name]})
    result = fit_wheel(both, cmd, np.zeros(cmd.shape, dtype=bool))
    assert result["fitted"].startswith("no:") and both.watcher(WHEEL_CMD.name).gate == both.settings.wheel_gate


def test_a_missions_wheel_gate_is_not_overridden_by_the_model_file(tmp_path):
    """Only a fitted gate is kept in the file: a gate given in the settings of a loaded service wins."""
    path = save_service(PredictorService({"streams": [ENCODERS.name, WHEEL_CMD.name]}), tmp_path / "both.model")
    assert load_service(path, {"wheel_gate": 4.5}).watcher(WHEEL_CMD.name).gate == 4.5


def test_fit_prints_one_line_per_part_and_warns_about_an_input_it_did_not_use(tmp_path, celltwin):
    import re

    from predictor.datasets import write_lp

    rng = np.random.default_rng(24)
    true, observed, failed = synthetic_ir(300, rng)
    np.savez(tmp_path / "ir.npz", observed=observed, failed=failed, episode=np.repeat([0, 1], 150))
    np.savez(tmp_path / "few.npz", observed=observed[:30], failed=failed[:30])
    cmd = smooth_command(800, rng)
    np.savez(tmp_path / "wheel.npz", observed=cmd, desired=cmd, failed=np.zeros(cmd.shape, dtype=bool))
    y = np.repeat(np.arange(4), 6)
    windows = rng.normal(0, 5, (24, 15, 6)) + (y * 150.0)[:, None, None]
    labels = [("normal", "collision", "fr_collision", "obstruction")[i] for i in y]
    lp = write_lp(tmp_path / "grasp.data", windows, labels)

    done = celltwin("service", "fit", "--ir", tmp_path / "ir.npz", "--wheel", tmp_path / "wheel.npz", "--lp1", lp,
                    "--grasp-model", "features_forest", "--out", tmp_path / "all.model")
    assert done.returncode == 0, done.stderr
    ir_line, wheel_line, grasp_line, model_line = done.stdout.splitlines()
    assert "{" not in done.stdout  # no raw dicts
    assert re.fullmatch(r"ir: detector trained on \d+ sensor values \(\d+ failed\) of 300 readings in 2 episodes, "
                        r"2 passes; threshold 0\.\d{3}: recall \d+\.\d\d%, false alarms \d+\.\d\d% per clean value "
                        r"\(on those values\)", ir_line), ir_line
    gate = PredictorService().settings.wheel_gate  # the default service watches the encoders too
    assert wheel_line == f"wheel: not fitted (800 commands; the gate stays {gate:.2f} deviations)"
    assert grasp_line == ("grasp: features_forest on 24 windows (normal, collision, fr_collision, obstruction); "
                          "training-set accuracy 100.00%")
    assert model_line == f"model: {tmp_path / 'all.model'}"
    assert done.stderr.strip().splitlines() == [
        "warning: --wheel: not used: the service watches the encoders too, so the fallback gates the command plus "
        "the counts term, which this dataset does not hold"]

    alone = save_service(PredictorService({"streams": [WHEEL_CMD.name]}), tmp_path / "alone.model")
    done = celltwin("service", "fit", "--from", alone, "--wheel", tmp_path / "wheel.npz", "--out", tmp_path / "w.model")
    assert done.returncode == 0 and "warning" not in done.stderr, done.stderr
    assert re.fullmatch(r"wheel: gate \d+\.\d\d deviations, set for 0\.10% false alarms on \d+ clean values of 800 "
                        r"commands", done.stdout.splitlines()[0]), done.stdout

    done = celltwin("service", "fit", "--ir", tmp_path / "few.npz", "--out", tmp_path / "few.model")
    assert done.returncode == 0
    assert done.stdout.splitlines()[0].startswith("ir: not fitted (30 readings; the IR rules decide")
    assert re.fullmatch(r"warning: --ir: not used: \d+ sensor values with features, \d+ of them failed; the "
                        r"classifier needs at least 400, with at least 20 failed and one clean", done.stderr.strip())
