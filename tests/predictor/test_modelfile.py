"""The one model-file format, for every kind: older layouts still load and give the same answers,
every bad file is a located error of its own class, and a write replaces a file atomically."""

from __future__ import annotations

import io
import json
import os
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

import _legacy_models
from _window_data import separable_windows
from common.streams import IR, WHEEL_CMD, WRENCH
from predictor import modelfile
from predictor.datasets import write_lp
from predictor.modelfile import (
    ModelFileCorrupted,
    ModelFileError,
    ModelFileMissing,
    NotAModelFile,
    UnsupportedModelVersion,
    WrongModelKind,
)
from predictor.modelio import ModelFormatError, load_model, save_model
from predictor.service import PredictorService, ServiceModelError, load_service, save_service
from predictor.window import TreeSettings, build

from test_service import run_ir

torch.set_num_threads(1)

LP_CLASSES = ("normal", "collision", "obstruction")


def _grasp_windows() -> tuple[np.ndarray, np.ndarray]:
    """The windows the service fixture's grasp classifier was fitted on (see _legacy_models)."""
    y = np.repeat(np.arange(3), 6)
    return np.random.default_rng(32).normal(0, 5, (18, 15, 6)) + (y * 150.0)[:, None, None], y


@pytest.fixture(scope="module")
def classifier():
    x, y = separable_windows(4, seed=5)
    return build("features_forest", TreeSettings(n_trees=3), seed=1).fit(x, y, LP_CLASSES)


@pytest.fixture()
def window_file(tmp_path, classifier):
    return save_model(tmp_path / "grasp.model", classifier)


@pytest.fixture()
def service_file(tmp_path):
    service = PredictorService({"streams": [IR.name, WHEEL_CMD.name, WRENCH.name]})
    windows, y = _grasp_windows()
    service.set_classifier(build("features_forest", TreeSettings(n_trees=2)).fit(windows, y, LP_CLASSES))
    return save_service(service, tmp_path / "service.model")


def _load(kind: str):
    return {"window": load_model, "service": load_service}[kind]


# --- the files of the layouts before this format ---------------------------------------------


def test_a_window_classifier_of_the_earlier_layout_loads_and_predicts_as_written(tmp_path):
    path = _legacy_models.write(_legacy_models.WINDOW_V2, tmp_path / "old.model")
    file = modelfile.read(path)
    assert (file.format, file.format_version, file.kind) == ("celltwin-window-model", 2, "window_classifier")
    model = load_model(path)
    assert [m.kind for m in model.members] == ["features_mlp", "features_extra_trees", "minirocket"]
    x = separable_windows(3, seed=41)[0]
    np.testing.assert_allclose(model.predict_proba(x), file.extra["expected_proba"], rtol=0, atol=1e-12)
    # saved again it is a file of the one format, with the same answers
    again = save_model(tmp_path / "new.model", model)
    assert (modelfile.read(again).format, modelfile.read(again).format_version) == ("celltwin-model", 1)
    np.testing.assert_array_equal(load_model(again).predict_proba(x), model.predict_proba(x))


def test_a_service_model_of_the_earlier_layout_loads_and_flags_and_classifies_as_written(tmp_path):
    path = _legacy_models.write(_legacy_models.SERVICE_V1, tmp_path / "old.model")
    file = modelfile.read(path)
    assert (file.format, file.format_version, file.kind) == ("celltwin-service-model", 1, "service")
    extra = file.extra
    observed = np.array(extra["ir_observed"], dtype=float)
    # the flags as written: without the no-map tests the IR watcher has gained since (the learned
    # floor and surroundings, the classifier set aside at the floor and on the first readings,
    # the holds of a sensor failed at the previous reading)
    service = load_service(path, {"ir_ambient_gate": None, "ir_clear_gate": None, "ir_floor_veto": None,
                                  "ir_settle": 0, "ir_hold_gate": None})
    assert service.streams == (IR.name, WHEEL_CMD.name, WRENCH.name)
    assert service.watcher(WHEEL_CMD.name).gate == extra["wheel_gate"]
    expected_flags = np.array(extra["expected_ir_flags"], dtype=bool)
    assert expected_flags.any() and np.array_equal(run_ir(service, observed), expected_flags)
    windows, _ = _grasp_windows()
    np.testing.assert_allclose(service.watcher(WRENCH.name).classifier.predict_proba(windows),
                               extra["expected_grasp_proba"], rtol=0, atol=1e-12)
    # saved again it is a file of the one format, with the same state and the same answers
    again = save_service(service, tmp_path / "new.model")
    assert modelfile.read(again).format == "celltwin-model"
    arrays = modelfile.read(again).arrays
    assert sorted(arrays) == sorted(file.arrays)
    for name, value in file.arrays.items():
        np.testing.assert_array_equal(arrays[name], value, err_msg=name)
    assert np.array_equal(run_ir(load_service(again), observed), expected_flags)


def test_a_version_this_code_does_not_read_says_how_to_refit(tmp_path, window_file, service_file):
    for path, command in ((window_file, "celltwin train --data"), (service_file, "celltwin service fit")):
        file = modelfile.read(path)
        meta = dict(file.meta, format_version=7)
        later = _rewrite(tmp_path / f"later-{path.name}", file.arrays, meta)
        with pytest.raises(UnsupportedModelVersion, match=rf"later-{path.name}: celltwin-model format_version 7 "
                                                          rf"is not supported \(this version reads celltwin-model 1.*"
                                                          rf"refit it: {command}"):
            _load("window" if path == window_file else "service")(later)
    old = _legacy_models.write(_legacy_models.WINDOW_V2, tmp_path / "old.model")
    file = modelfile.read(old)
    older = _rewrite(tmp_path / "older.model", file.arrays, dict(file.meta, format_version=0), legacy=True)
    with pytest.raises(UnsupportedModelVersion, match=r"older.model: celltwin-window-model format_version 0 is not "
                                                      r"supported .*refit it: celltwin train --data LP_FILE"):
        load_model(older)


# --- bad files: one located message each --------------------------------------------------------


def _rewrite(path: Path, arrays: dict, meta: dict, rehash: bool = True, legacy: bool = False) -> Path:
    """An archive of ``arrays`` and ``meta`` (its digest recomputed unless told not to)."""
    if rehash:
        meta = (dict(meta, arrays_sha256=modelfile.LEGACY_FORMATS[meta["format"]].checksum(arrays)) if legacy
                else dict(meta, digest=modelfile.digest(arrays, meta)))
    buffer = io.BytesIO()
    np.savez_compressed(buffer, __meta__=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), **arrays)
    path.write_bytes(buffer.getvalue())
    return path


def _flip_in_entry(path: Path, entry: str, out: Path) -> Path:
    """``path`` with one byte of ``entry``'s stored (compressed) data inverted, written to ``out``."""
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:
        info = z.getinfo(entry)
    name_len = int.from_bytes(raw[info.header_offset + 26:info.header_offset + 28], "little")
    extra_len = int.from_bytes(raw[info.header_offset + 28:info.header_offset + 30], "little")
    raw[info.header_offset + 30 + name_len + extra_len + info.compress_size // 2] ^= 0xFF
    out.write_bytes(bytes(raw))
    return out


@pytest.mark.parametrize("kind, entry", [("window", "node_threshold.npy"), ("window", "__meta__.npy"),
                                         ("service", "agv/ir.ring_coef.npy"), ("service", "__meta__.npy")])
def test_a_corrupted_byte_is_a_located_error(tmp_path, window_file, service_file, kind, entry):
    path = window_file if kind == "window" else service_file
    noun = "window classifier" if kind == "window" else "service model"
    bad = _flip_in_entry(path, entry, tmp_path / "flipped.model")
    with pytest.raises(ModelFileCorrupted, match=rf"flipped.model: not a readable {noun} archive: corrupted "
                                                 rf"\(entry '{entry}': .*\); refit it: "):
        _load(kind)(bad)


@pytest.mark.parametrize("kind", ["window", "service"])
@pytest.mark.parametrize("keep", [0, 2, 30, 0.5, 0.97])
def test_a_truncated_file_is_a_located_error(tmp_path, window_file, service_file, kind, keep):
    path = window_file if kind == "window" else service_file
    noun = "window classifier" if kind == "window" else "service model"
    blob = path.read_bytes()
    cut = tmp_path / "cut.model"
    cut.write_bytes(blob[: int(len(blob) * keep) if isinstance(keep, float) else keep])
    with pytest.raises(ModelFileCorrupted, match=rf"cut.model: not a readable {noun} archive: .*truncated.*; refit it: "):
        _load(kind)(cut)


def test_the_digest_covers_the_metadata_and_the_kind(tmp_path, window_file, service_file):
    file = modelfile.read(window_file)
    renamed = json.loads(json.dumps(file.meta))
    renamed["content"]["classes"] = ["normal", "obstruction", "collision"]  # arrays untouched
    with pytest.raises(ModelFileCorrupted, match=r"renamed.model: checksum mismatch: the arrays or the metadata"):
        load_model(_rewrite(tmp_path / "renamed.model", file.arrays, renamed, rehash=False))
    service = modelfile.read(service_file)
    relabelled = dict(service.meta, kind="window_classifier")  # a service file passed off as a classifier
    with pytest.raises(ModelFileCorrupted, match=r"relabelled.model: checksum mismatch"):
        modelfile.read(_rewrite(tmp_path / "relabelled.model", service.arrays, relabelled, rehash=False))
    # name, dtype, shape and bytes of each array all count
    a = {"w": np.arange(6, dtype=np.float64)}
    meta = {"kind": "service"}
    base = modelfile.digest(a, meta)
    assert modelfile.digest({"v": a["w"]}, meta) != base
    assert modelfile.digest({"w": a["w"].reshape(2, 3)}, meta) != base
    assert modelfile.digest({"w": a["w"].view(np.int64)}, meta) != base
    assert modelfile.digest({"w": a["w"] + 1}, meta) != base
    assert modelfile.digest(a, {"kind": "window_classifier"}) != base
    assert modelfile.digest(a, dict(meta, digest="anything")) == base


def test_a_service_file_where_a_classifier_is_expected_and_the_reverse(tmp_path, window_file, service_file):
    with pytest.raises(WrongModelKind, match=r"service.model: wrong kind of model file: a service model \(written by "
                                             r"`celltwin service fit`\), expected a window classifier \(written by "
                                             r"`celltwin train`\)"):
        load_model(service_file)
    with pytest.raises(WrongModelKind, match=r"grasp.model: wrong kind of model file: a window classifier \(written by "
                                             r"`celltwin train`\), expected a service model"):
        load_service(window_file)
    # files of the earlier layouts too
    old_service = _legacy_models.write(_legacy_models.SERVICE_V1, tmp_path / "old-service.model")
    with pytest.raises(WrongModelKind, match=r"old-service.model: wrong kind of model file: a service model"):
        load_model(old_service)
    old_window = _legacy_models.write(_legacy_models.WINDOW_V2, tmp_path / "old-window.model")
    with pytest.raises(WrongModelKind, match=r"old-window.model: wrong kind of model file: a window classifier"):
        load_service(old_window)


def test_celltwin_predict_given_a_service_model_is_one_located_line_and_exit_2(tmp_path, service_file, celltwin):
    x, y = separable_windows(2, seed=3)
    lp = write_lp(tmp_path / "grasps.data", x, [LP_CLASSES[i] for i in y])
    code, out, err = celltwin("predict", "--model", service_file, "--data", lp)
    assert code == 2 and "Traceback" not in err
    assert err.strip() == (f"error: {service_file}: wrong kind of model file: a service model (written by "
                           f"`celltwin service fit`), expected a window classifier (written by `celltwin train`)")


def test_each_problem_has_its_class_and_all_are_the_model_file_error(tmp_path, window_file):
    assert ModelFormatError is ModelFileError and ServiceModelError is ModelFileError
    with pytest.raises(ModelFileMissing, match=r"nope.model: no such model file"):
        load_model(tmp_path / "nope.model")
    (tmp_path / "text.model").write_text("kind: window_classifier\n")
    with pytest.raises(NotAModelFile, match=r"text.model: not a model archive \(not a zip file"):
        load_service(tmp_path / "text.model")
    np.savez(tmp_path / "plain.npz", x=np.zeros(3))
    with pytest.raises(NotAModelFile, match=r"plain.npz: missing metadata"):
        load_model(tmp_path / "plain.npz")
    file = modelfile.read(window_file)
    with pytest.raises(WrongModelKind, match=r"other.model: wrong kind of file: format is 'other', expected 'celltwin-model'"):
        load_model(_rewrite(tmp_path / "other.model", file.arrays, dict(file.meta, format="other")))


# --- atomic writes -------------------------------------------------------------------------------


def _left_in(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_a_write_that_fails_part_way_leaves_the_previous_file(tmp_path):
    path = modelfile.write(tmp_path / "m.model", "service", {"a": np.arange(3.0)}, {"streams": []})
    before = path.read_bytes()
    unsaveable = {"a": np.arange(4.0), "b": np.zeros((1000, 100)), "z": np.array([object()], dtype=object)}
    with pytest.raises(ValueError, match="allow_pickle=False"):  # np.save refuses the object array, last in order
        modelfile.write(path, "service", unsaveable, {"streams": []})
    assert path.read_bytes() == before and _left_in(tmp_path) == ["m.model"]
    np.testing.assert_array_equal(modelfile.read(path).arrays["a"], np.arange(3.0))


@pytest.mark.parametrize("failing", ["fsync", "replace"])
def test_a_failure_while_writing_either_kind_leaves_the_previous_file(tmp_path, monkeypatch, classifier, failing):
    window = save_model(tmp_path / "grasp.model", classifier)
    service = save_service(PredictorService({"streams": [IR.name]}), tmp_path / "service.model")
    before = {p: p.read_bytes() for p in (window, service)}

    def fail(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(modelfile.os, failing, fail)
    other = build("features_forest", TreeSettings(n_trees=1), seed=9).fit(*separable_windows(2, seed=6), LP_CLASSES)
    with pytest.raises(OSError, match="No space left"):
        save_model(window, other)
    with pytest.raises(OSError, match="No space left"):
        save_service(PredictorService({"streams": [IR.name, WHEEL_CMD.name]}), service)
    monkeypatch.undo()
    assert {p: p.read_bytes() for p in before} == before
    assert _left_in(tmp_path) == ["grasp.model", "service.model"]
    assert load_model(window).settings == classifier.settings and load_service(service).streams == (IR.name,)


def test_a_write_keeps_the_usual_permissions_and_makes_folders(tmp_path):
    path = modelfile.write(tmp_path / "a" / "b" / "m.model", "service", {}, {"streams": []})
    umask = os.umask(0)
    os.umask(umask)
    assert path.is_file() and (path.stat().st_mode & 0o777) == 0o666 & ~umask
