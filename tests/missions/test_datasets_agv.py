"""The AGV datasets: arrays that agree with each other and with what each episode drew, the same
bytes for any number of workers, and the command line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from common.errors import UserError
from missions.datasets_agv import SIDES, generate_ir, generate_wheel, write_npz


@pytest.fixture(scope="module")
def ir():
    return generate_ir(12, seed=4)


@pytest.fixture(scope="module")
def wheel():
    return generate_wheel(6, seed=4)


def check_truth(a, true_key):
    """``failed`` exactly where observed differs from the truth, but for kinds that can leave a value unchanged."""
    true, observed, failed, fault = a[true_key], a["observed"], a["failed"], a["fault"]
    assert true.shape == observed.shape == failed.shape == fault.shape and failed.dtype == bool
    changed = ~((observed == true) | (np.isnan(observed) & np.isnan(true)))
    assert not (changed & ~failed).any(), "a changed value not marked failed"
    kinds = a["fault_kinds"].tolist()
    assert kinds[0] == "none" and np.array_equal(fault != 0, failed), "a kind exactly where failed"
    same = failed & ~changed
    assert set(np.unique(fault[same]).tolist()) <= {kinds.index(k) for k in a["unchanged_kinds"].tolist()}
    assert failed.any() and (~failed).any()


def test_ir_arrays_agree(ir):
    n = len(ir["t_ns"])
    assert ir["true"].shape == (n, 8) and ir["side"].shape == ir["distance"].shape == ir["episode"].shape == (n,)
    check_truth(ir, "true")
    assert not ir["failed"][:, 6:].any(), "only the six front sensors fail"
    assert ir["failed"].sum(axis=1).max() <= 3
    params = [json.loads(p) for p in ir["episode_params"].tolist()]
    assert len(params) == 12 == int(ir["episodes"])
    for e, p in enumerate(params):
        rows = ir["episode"] == e
        assert rows.sum() > 20 and np.all(np.diff(ir["t_ns"][rows]) > 0)
        assert set(ir["side"][rows].tolist()) == {SIDES.index(p["side"])}
        d = ir["distance"][rows]
        if p["side"] == "none":
            assert np.all(np.isnan(d))
        else:
            assert np.nanmin(d) == pytest.approx(p["gap_m"], abs=0.004), "the robot passes at the drawn gap"
            kinds = set(ir["fault"][rows][ir["failed"][rows]].tolist())
            assert kinds <= {ir["fault_kinds"].tolist().index(p["fault"].split("_")[0])}
    assert {p["side"] for p in params} == set(SIDES) and {p["near"] for p in params} == {True, False}


def test_ir_a_near_obstacle_is_seen_on_its_side(ir):
    params = [json.loads(p) for p in ir["episode_params"].tolist()]
    near = [e for e, p in enumerate(params) if p["side"] != "none" and p["near"]]
    assert near
    for e in near:
        true = ir["true"][ir["episode"] == e]
        left, right = true[:, :2].max(), true[:, 4:6].max()
        assert (left > right + 30) if params[e]["side"] == "left" else (right > left + 30), (params[e], left, right)


def test_wheel_arrays_agree(wheel):
    n = len(wheel["t_ns"])
    assert wheel["desired"].shape == (n, 2) and wheel["pose"].shape == (n, 3) and wheel["path"].shape == (n,)
    check_truth(wheel, "desired")
    params = [json.loads(p) for p in wheel["episode_params"].tolist()]
    for e, p in enumerate(params):
        rows = wheel["episode"] == e
        assert set(wheel["path"][rows].tolist()) == {wheel["path_names"].tolist().index(p["path"])}
        assert wheel["pose"][rows][0, :2] == pytest.approx(p["start"][:2], abs=1e-4)
        assert p["completed"] or p["path"] == "waypoints", "a sequence always ends; a faulted waypoint path may not"
    moved = np.hypot(*(wheel["pose"][-1, :2] - wheel["pose"][0, :2]))
    assert moved > 0.01


def test_same_seed_same_bytes_for_one_and_two_workers(tmp_path):
    one = write_npz(tmp_path / "one.npz", generate_ir(3, seed=9, workers=1)).read_bytes()
    two = write_npz(tmp_path / "two.npz", generate_ir(3, seed=9, workers=2)).read_bytes()
    assert one == two
    assert write_npz(tmp_path / "other.npz", generate_ir(3, seed=10)).read_bytes() != one


def test_the_cli_writes_both_files_and_refuses_bad_input(tmp_path, celltwin):
    out = tmp_path / "wheel.npz"
    done = celltwin("dataset", "wheel", "--episodes", "2", "--seed", "1", "--out", out)
    assert done.returncode == 0, done.stderr
    assert f"wrote {out}" in done.stdout
    with np.load(out) as data:
        assert list(data.keys())[:8] == ["desired", "observed", "failed", "fault", "path", "pose", "t_ns", "episode"]
        assert int(data["seed"]) == 1
    with pytest.raises(UserError, match="--episodes: must be at least 1"):
        generate_ir(0, seed=1)
    with pytest.raises(UserError, match="--out: cannot write"):
        write_npz(tmp_path / "missing" / "ir.npz", {"a": np.zeros(1)})
