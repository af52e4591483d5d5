"""`celltwin train` then `celltwin predict` on a small LP fixture; bad files exit 2 with a clear message."""

from __future__ import annotations

import re

import pytest
from typer.testing import CliRunner

from _window_data import separable_windows
from missions.cli import app
from predictor.datasets import write_lp

CLASSES = ("normal", "collision", "obstruction")
"""The fixture's three shapes under UCI class names, which the reader accepts by default."""


@pytest.fixture()
def lp_file(tmp_path):
    x, y = separable_windows(6, seed=31)
    return write_lp(tmp_path / "grasps.data", x, [CLASSES[i] for i in y])


def test_train_then_predict(tmp_path, lp_file):
    runner = CliRunner()
    model = tmp_path / "grasp.model"
    trained = runner.invoke(app, ["train", "--data", str(lp_file), "--out", str(model), "--model", "features_forest"])
    assert trained.exit_code == 0, trained.output
    assert "trained features_forest on 18 instances" in trained.output and model.is_file()
    predicted = runner.invoke(app, ["predict", "--model", str(model), "--data", str(lp_file)])
    assert predicted.exit_code == 0, predicted.output
    lines = predicted.output.strip().splitlines()
    assert len(lines) == 1 + 18 + 1  # header, one line per instance, accuracy
    assert lines[-1] == "accuracy: 100.00% (18/18)"
    assert all(line.split()[1] in CLASSES and line.split()[2] in CLASSES for line in lines[1:-1])


def test_predict_on_a_file_with_unknown_classes(tmp_path, lp_file):
    runner = CliRunner()
    model = tmp_path / "grasp.model"
    assert runner.invoke(app, ["train", "--data", str(lp_file), "--out", str(model), "--model", "features_forest"]).exit_code == 0
    x, _ = separable_windows(2, seed=32)
    other = write_lp(tmp_path / "other.data", x, ["normal"] * 3 + ["lost"] * 3)
    result = runner.invoke(app, ["predict", "--model", str(model), "--data", str(other)])
    assert result.exit_code == 0, result.output
    assert "excluded from accuracy: 3 instances of classes unknown to the model: lost" in result.output
    assert re.search(r"accuracy: [0-9.]+% \([0-3]/3\)", result.output)


def test_predict_refuses_another_problems_file_and_takes_its_own_from_a_folder(tmp_path, lp_file):
    runner = CliRunner()
    model = tmp_path / "grasp.model"  # LP1's (and LP4's) class names
    assert runner.invoke(app, ["train", "--data", str(lp_file), "--out", str(model), "--model", "features_forest"]).exit_code == 0
    x, y = separable_windows(2, seed=33)
    lp2 = ("normal", "front_col", "back_col")
    other = write_lp(tmp_path / "lp2.data", x, [lp2[i] for i in y])
    result = CliRunner().invoke(app, ["predict", "--model", str(model), "--data", str(other)])
    assert result.exit_code != 0 and "are those of lp2.data" in str(result.exception)
    # a folder: the file of the model's problem, not lp1.data
    folder = tmp_path / "uci"
    folder.mkdir()
    (folder / "lp1.data").write_bytes(other.read_bytes())
    (folder / "lp4.data").write_bytes(lp_file.read_bytes())
    fifth = ("normal", "bottom_collision", "collision_in_tool")
    lp5 = write_lp(folder / "lp5.data", x, [fifth[i] for i in y])
    lp5_model = tmp_path / "lp5.model"
    assert runner.invoke(app, ["train", "--data", str(lp5), "--out", str(lp5_model), "--model", "features_forest"]).exit_code == 0
    predicted = runner.invoke(app, ["predict", "--model", str(lp5_model), "--data", str(folder)])
    assert predicted.exit_code == 0, predicted.output
    assert predicted.output.strip().splitlines()[-1] == "accuracy: 100.00% (6/6)"


def test_unknown_model_kind_is_a_usage_error(tmp_path, lp_file):
    result = CliRunner().invoke(app, ["train", "--data", str(lp_file), "--out", str(tmp_path / "m"), "--model", "svm"])
    assert result.exit_code == 2
    assert "features_mlp" in result.output


def test_malformed_data_file_exits_2_naming_file_and_line(tmp_path, celltwin):
    bad = tmp_path / "bad.data"
    bad.write_text("normal\n\t1\t2\t3\t4\t5\t6\n\t1\t2\t3\t4\t5\n", encoding="utf-8")
    result = celltwin("train", "--data", bad, "--out", tmp_path / "m")
    assert result.returncode == 2
    assert f"{bad}:3: expected 6 values" in result.stderr
    assert "Traceback" not in result.stderr


def test_malformed_model_file_exits_2(tmp_path, lp_file, celltwin):
    junk = tmp_path / "junk.model"
    junk.write_bytes(b"PK\x03\x04 not really a zip")
    result = celltwin("predict", "--model", junk, "--data", lp_file)
    assert result.returncode == 2
    assert f"error: {junk}: " in result.stderr and "Traceback" not in result.stderr


def test_predict_on_a_malformed_data_file_exits_2_without_a_traceback(tmp_path, lp_file, celltwin):
    model = tmp_path / "grasp.model"
    assert CliRunner().invoke(app, ["train", "--data", str(lp_file), "--out", str(model), "--model", "features_forest"]).exit_code == 0
    bad = tmp_path / "bad.data"
    # a 40-digit count: once an OverflowError from numpy, now a located DatasetError
    bad.write_text("\n".join(["normal", *["\t1\t2\t3\t4\t5\t6"] * 14, "\t1\t2\t3\t4\t5\t" + "9" * 40]), encoding="utf-8")
    result = celltwin("predict", "--model", model, "--data", bad)
    assert result.returncode == 2, result.stderr
    assert f"error: {bad}:16: Tz value" in result.stderr and "out of range" in result.stderr
    assert "Traceback" not in result.stderr
