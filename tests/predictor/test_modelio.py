"""Window classifiers in model files: round trips, and a clear ModelFormatError for every kind of bad file."""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
import pytest
import torch

from _window_data import CLASSES, separable_windows
from predictor import modelfile, modelio
from predictor.modelio import FORMAT, ModelFormatError, data_sha256, load_model, read_metadata, save_model
from predictor.window import EnsembleClassifier, NetSettings, TreeSettings, build

torch.set_num_threads(1)

SETTINGS = {
    "features_mlp": NetSettings(epochs=20, lr=0.02, weight_decay=1e-3, hidden=(8, 4), copies=2),
    "cnn": NetSettings(epochs=10, lr=0.02, weight_decay=1e-3, hidden=(4,), copies=2),
    "gru": NetSettings(epochs=10, lr=0.02, weight_decay=1e-3, hidden=(4,), copies=1),
    "sample_mlp": NetSettings(epochs=10, lr=0.02, weight_decay=0.0, hidden=(5, 3), copies=1),
    "features_forest": TreeSettings(n_trees=10),
}


@pytest.fixture(scope="module")
def data():
    return separable_windows(6, seed=11)


@pytest.fixture(scope="module")
def trained(data):
    x, y = data
    return {kind: build(kind, s, seed=2).fit(x, y, CLASSES) for kind, s in SETTINGS.items()}


@pytest.fixture()
def saved(tmp_path, trained, data):
    x, _ = data
    labels = [CLASSES[i] for i in data[1]]
    return save_model(tmp_path / "model.npz", trained["features_mlp"], data_hash=data_sha256(x, labels))


@pytest.mark.parametrize("kind", sorted(SETTINGS))
def test_round_trip_gives_the_same_predictions(tmp_path, trained, data, kind):
    x, _ = data
    path = save_model(tmp_path / f"{kind}.model", trained[kind])
    assert path == tmp_path / f"{kind}.model"  # the exact name, no suffix added
    loaded = load_model(path)
    assert loaded.kind == kind and loaded.classes == CLASSES
    np.testing.assert_array_equal(loaded.predict_proba(x), trained[kind].predict_proba(x))


def test_ensemble_round_trip(tmp_path, trained, data):
    x, _ = data
    ensemble = EnsembleClassifier.from_members([trained["features_mlp"], trained["features_forest"]])
    loaded = load_model(save_model(tmp_path / "e.npz", ensemble))
    assert isinstance(loaded, EnsembleClassifier)
    assert [m.kind for m in loaded.members] == ["features_mlp", "features_forest"]
    np.testing.assert_array_equal(loaded.predict_proba(x), ensemble.predict_proba(x))


def test_metadata_records_kind_classes_scaling_features_and_data_hash(saved, data):
    x, y = data
    meta = read_metadata(saved)
    assert meta["format"] == FORMAT == "celltwin-model" and meta["format_version"] == modelio.FORMAT_VERSION
    assert meta["kind"] == "window_classifier" and meta["package_version"] and len(meta["digest"]) == 64
    content = meta["content"]
    assert content["kind"] == "features_mlp" and content["classes"] == list(CLASSES)
    assert content["settings"]["hidden"] == [8, 4] and content["n_in"] == 56
    assert content["features"]["function"] == "predictor.window.window_features"
    assert len(content["features"]["names"]) == 56
    assert content["data_sha256"] == data_sha256(x, [CLASSES[i] for i in y])
    with np.load(saved, allow_pickle=False) as archive:
        assert "input_center" in archive.files and "input_scale" in archive.files


def test_data_hash_depends_on_values_and_labels(data):
    x, y = data
    labels = [CLASSES[i] for i in y]
    changed = x.copy()
    changed[0, 0, 0] += 1
    assert data_sha256(x, labels) != data_sha256(changed, labels)
    assert data_sha256(x, labels) != data_sha256(x, labels[::-1])


def test_missing_file(tmp_path):
    with pytest.raises(ModelFormatError, match=r"nope\.npz: no such model file"):
        load_model(tmp_path / "nope.npz")


@pytest.mark.parametrize("keep", [0, 10, 100, 0.5])
def test_truncated_file(tmp_path, saved, keep):
    blob = saved.read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(blob[: int(len(blob) * keep) if isinstance(keep, float) else keep])
    with pytest.raises(ModelFormatError, match=r"cut\.npz: .*(truncated|corrupted)"):
        load_model(cut)


@pytest.mark.parametrize("where", [0.3, 0.6, 0.9])
def test_flipped_bytes(tmp_path, saved, where):
    blob = bytearray(saved.read_bytes())
    i = int(len(blob) * where)
    blob[i : i + 4] = bytes(b ^ 0xFF for b in blob[i : i + 4])
    bad = tmp_path / "flipped.npz"
    bad.write_bytes(bytes(blob))
    with pytest.raises(ModelFormatError, match=r"flipped\.npz: "):
        load_model(bad)


def _rewrite(path, arrays: dict, meta: dict | None, rehash: bool = True):
    """Write an archive with the given arrays and metadata (checksum recomputed unless told not to)."""
    if meta is not None:
        if rehash:
            meta = dict(meta, digest=modelfile.digest(arrays, meta))
        arrays = dict(arrays, __meta__=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8))
    buffer = io.BytesIO()
    np.savez(buffer, allow_pickle=False, **arrays)
    path.write_bytes(buffer.getvalue())
    return path


def _contents(path):
    with np.load(path, allow_pickle=False) as archive:
        arrays = {k: archive[k] for k in archive.files}
    meta = json.loads(arrays.pop("__meta__").tobytes())
    return arrays, meta


def test_missing_metadata(tmp_path, saved):
    arrays, _ = _contents(saved)
    with pytest.raises(ModelFormatError, match=r"bare\.npz: missing metadata"):
        load_model(_rewrite(tmp_path / "bare.npz", arrays, None))


def test_metadata_not_json(tmp_path, saved):
    arrays, _ = _contents(saved)
    arrays["__meta__"] = np.frombuffer(b"{not json", dtype=np.uint8)
    with pytest.raises(ModelFormatError, match="not valid JSON"):
        load_model(_rewrite(tmp_path / "m.npz", arrays, None))


def test_wrong_kind_of_file(tmp_path, saved):
    arrays, meta = _contents(saved)
    with pytest.raises(ModelFormatError, match="wrong kind of file: format is 'some-other-format'"):
        load_model(_rewrite(tmp_path / "m.npz", arrays, dict(meta, format="some-other-format")))


def test_unknown_model_kind(tmp_path, saved):
    arrays, meta = _contents(saved)
    meta["content"]["kind"] = "svm"
    with pytest.raises(ModelFormatError, match="unknown model kind 'svm'"):
        load_model(_rewrite(tmp_path / "m.npz", arrays, meta))


def test_unsupported_version(tmp_path, saved):
    arrays, meta = _contents(saved)
    with pytest.raises(ModelFormatError, match="format_version 99 is not supported"):
        load_model(_rewrite(tmp_path / "m.npz", arrays, dict(meta, format_version=99)))


def test_malformed_settings(tmp_path, saved):
    arrays, meta = _contents(saved)
    meta["content"]["settings"]["colour"] = "blue"
    with pytest.raises(ModelFormatError, match="malformed settings"):
        load_model(_rewrite(tmp_path / "m.npz", arrays, meta))


def test_ensemble_member_errors_name_the_member(tmp_path, trained):
    path = save_model(tmp_path / "e.npz", EnsembleClassifier.from_members([trained["features_mlp"], trained["cnn"]]))
    arrays, meta = _contents(path)
    meta["content"]["members"][1]["kind"] = "svm"
    with pytest.raises(ModelFormatError, match=r"e2\.npz: member 1: unknown model kind 'svm'"):
        load_model(_rewrite(tmp_path / "e2.npz", arrays, meta))


def test_untrained_model_is_not_saved(tmp_path):
    with pytest.raises(ValueError, match="untrained features_mlp"):
        save_model(tmp_path / "m.npz", build("features_mlp"))


def test_missing_metadata_key(tmp_path, saved):
    arrays, meta = _contents(saved)
    del meta["content"]["classes"]
    with pytest.raises(ModelFormatError, match="lacks the key 'classes'"):
        load_model(_rewrite(tmp_path / "m.npz", arrays, meta))


def test_modified_weights_fail_the_checksum(tmp_path, saved):
    arrays, meta = _contents(saved)
    arrays["net0.layers.0.weight"] = arrays["net0.layers.0.weight"] + 1e-3
    with pytest.raises(ModelFormatError, match="checksum mismatch"):
        load_model(_rewrite(tmp_path / "m.npz", arrays, meta, rehash=False))


def test_missing_and_misshapen_arrays(tmp_path, saved):
    arrays, meta = _contents(saved)
    fewer = {k: v for k, v in arrays.items() if k != "net1.layers.1.bias"}
    with pytest.raises(ModelFormatError, match="missing array 'net1.layers.1.bias' for a features_mlp model"):
        load_model(_rewrite(tmp_path / "m.npz", fewer, meta))
    more = dict(arrays, **{"net2.layers.0.bias": arrays["net0.layers.0.bias"]})
    with pytest.raises(ModelFormatError, match="unexpected arrays for a features_mlp model: net2.layers.0.bias"):
        load_model(_rewrite(tmp_path / "m1.npz", more, meta))
    arrays["net0.layers.0.weight"] = arrays["net0.layers.0.weight"][:, :3]
    with pytest.raises(ModelFormatError, match=r"array 'net0.layers.0.weight' has shape \(8, 3\), expected \(8, 56\)"):
        load_model(_rewrite(tmp_path / "m2.npz", arrays, meta))


def test_non_finite_weights_and_scaling(tmp_path, saved):
    arrays, meta = _contents(saved)
    nan_weights = dict(arrays)
    nan_weights["net0.layers.0.bias"] = np.full_like(arrays["net0.layers.0.bias"], np.nan)
    with pytest.raises(ModelFormatError, match="'net0.layers.0.bias' must hold finite floats"):
        load_model(_rewrite(tmp_path / "m.npz", nan_weights, meta))
    short_scale = dict(arrays)
    short_scale["input_scale"] = arrays["input_scale"][:10]
    with pytest.raises(ModelFormatError, match=r"array 'input_scale' has shape \(10,\), expected \(56,\)"):
        load_model(_rewrite(tmp_path / "m2.npz", short_scale, meta))
    zero_scale = dict(arrays)
    zero_scale["input_scale"] = np.zeros_like(arrays["input_scale"])
    with pytest.raises(ModelFormatError, match="'input_scale' must be positive"):
        load_model(_rewrite(tmp_path / "m3.npz", zero_scale, meta))


def test_forest_pointing_outside_its_nodes(tmp_path, trained):
    path = save_model(tmp_path / "f.npz", trained["features_forest"])
    arrays, meta = _contents(path)
    arrays["node_left"] = arrays["node_left"] + 10**6
    with pytest.raises(ModelFormatError, match="points outside"):
        load_model(_rewrite(tmp_path / "f2.npz", arrays, meta))


class _Trap:
    """Unpickling this sets a flag: loading a model must never do it."""

    fired = False

    def __reduce__(self):
        return (_fire, ())


def _fire():
    _Trap.fired = True
    return None


def test_never_unpickles(tmp_path, saved):
    arrays, meta = _contents(saved)
    buffer = io.BytesIO()
    evil = np.empty(1, dtype=object)
    evil[0] = _Trap()
    np.savez(buffer, allow_pickle=True, evil=evil, **arrays, __meta__=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8))
    path = tmp_path / "evil.npz"
    path.write_bytes(buffer.getvalue())
    with pytest.raises(ModelFormatError, match="evil.npz"):
        load_model(path)
    assert not _Trap.fired


def test_a_plain_zip_and_a_bare_npy_are_refused(tmp_path):
    plain = tmp_path / "plain.npz"
    with zipfile.ZipFile(plain, "w") as z:
        z.writestr("hello.txt", "hi")
    with pytest.raises(ModelFormatError, match="plain.npz"):
        load_model(plain)
    bare = tmp_path / "bare.npy"
    np.save(bare, np.zeros(3))
    with pytest.raises(ModelFormatError, match="bare.npy: not a model archive"):
        load_model(bare)


def test_ensemble_arrays_and_members_must_agree(tmp_path, trained):
    path = save_model(tmp_path / "e.npz", EnsembleClassifier.from_members([trained["features_mlp"], trained["features_forest"]]))
    arrays, meta = _contents(path)
    with pytest.raises(ModelFormatError, match="arrays outside every member of an ensemble: m2/extra"):
        load_model(_rewrite(tmp_path / "e1.npz", dict(arrays, **{"m2/extra": np.zeros(1)}), meta))
    renamed = json.loads(json.dumps(meta))
    renamed["content"]["members"][1]["classes"] = ["a", "b", "c"]
    with pytest.raises(ModelFormatError, match="member 1: a features_forest model of classes"):
        load_model(_rewrite(tmp_path / "e2.npz", arrays, renamed))
    swapped = json.loads(json.dumps(meta))
    swapped["content"]["settings"]["members"] = ["features_forest", "features_mlp"]
    with pytest.raises(ModelFormatError, match="member 0: a features_mlp model .* expected a features_forest model"):
        load_model(_rewrite(tmp_path / "e3.npz", arrays, swapped))
