"""Each fault kind on a plain array: its effect on the targeted elements only, and its ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from common.streams import IR, WHEEL_CMD
from faults import FAULTS, FaultLayer, FaultSpec
from faults.registry import fault_kinds

DT = 50_000_000
"""Sample period of the plain arrays (ns)."""


def layer(*specs: dict, seed: int = 0) -> FaultLayer:
    seeds = np.random.SeedSequence(seed)
    return FaultLayer([FaultSpec(**s) for s in specs], lambda name: np.random.default_rng(seeds.spawn(1)[0]), DT)


def run(lay: FaultLayer, stream: str, values: np.ndarray):
    """Every row of ``values`` through the layer at t = row * DT: observed rows, failed masks, kinds."""
    out, failed, kinds = [], [], []
    for i, v in enumerate(values):
        obs, _ = lay.apply(stream, i * DT, v)
        f, k = lay.last_truth(stream)
        out.append(obs), failed.append(f.copy()), kinds.append(k.copy())
    return np.array(out), np.array(failed), np.array(kinds)


IR_ROWS = np.tile(np.array([100.0, 200, 300, 400, 500, 600, 70, 60]), (6, 1)) + np.arange(6)[:, None] * 10
CMD_ROWS = np.tile(np.array([10.0, -20.0]), (6, 1)) + np.arange(6)[:, None]


def check_truth(failed, kinds, name, rows, index):
    """Failed exactly at ``index`` of ``rows``, with kind ``name``; healthy elsewhere."""
    expect = np.zeros_like(failed)
    rows = np.arange(len(failed))[rows]
    expect[np.ix_(rows, index)] = True
    assert np.array_equal(failed, expect)
    assert np.array_equal(kinds, np.where(expect, fault_kinds().index(name), 0))


def test_every_kind_is_registered_with_its_parameters():
    assert set(FAULTS) == {"bias", "stuck", "dead", "covered", "replace", "spike", "drift", "noise", "dropout",
                           "gain", "sign_flip", "delay"}
    assert fault_kinds()[0] == "none"


def test_bias_adds_the_offset_and_clips_at_the_range():
    obs, failed, kinds = run(layer({"fault": "bias", "stream": IR.name, "indices": [1, 5], "params": {"offset": 450}}),
                             IR.name, IR_ROWS)
    assert np.array_equal(obs[:, 1], IR_ROWS[:, 1] + 450)
    assert np.all(obs[:, 5] == 1023), "600 + 450 saturates at the device's 1023"
    assert np.array_equal(np.delete(obs, [1, 5], axis=1), np.delete(IR_ROWS, [1, 5], axis=1))
    check_truth(failed, kinds, "bias", slice(None), [1, 5])


def test_stuck_holds_the_last_healthy_value_or_the_given_one():
    spec = {"fault": "stuck", "stream": IR.name, "indices": [2], "start_s": 2 * DT * 1e-9, "end_s": 4 * DT * 1e-9}
    obs, failed, kinds = run(layer(spec), IR.name, IR_ROWS)
    assert obs[:, 2].tolist() == [300, 310, 310, 310, 340, 350], "stuck at the sample before it began"
    check_truth(failed, kinds, "stuck", [2, 3], [2])
    obs, _, _ = run(layer({**spec, "params": {"value": 999}}), IR.name, IR_ROWS)
    assert obs[:, 2].tolist() == [300, 310, 999, 999, 340, 350]


def test_dead_reads_zero_or_the_floor():
    obs, failed, kinds = run(layer({"fault": "dead", "stream": WHEEL_CMD.name, "indices": [0]}), WHEEL_CMD.name, CMD_ROWS)
    assert np.all(obs[:, 0] == 0) and np.array_equal(obs[:, 1], CMD_ROWS[:, 1])
    check_truth(failed, kinds, "dead", slice(None), [0])
    obs, _, _ = run(layer({"fault": "dead", "stream": WHEEL_CMD.name, "params": {"reads": "floor"}}), WHEEL_CMD.name, CMD_ROWS)
    assert np.all(obs == -127)


def test_covered_saturates_white_and_blinds_black():
    obs, failed, kinds = run(layer({"fault": "covered", "stream": IR.name, "indices": [0, 1]}), IR.name, IR_ROWS)
    assert np.all((obs[:, :2] >= 1005) & (obs[:, :2] <= 1023)) and np.all(obs == np.rint(obs))
    check_truth(failed, kinds, "covered", slice(None), [0, 1])
    obs, _, _ = run(layer({"fault": "covered", "stream": IR.name, "indices": [3, 4], "params": {"cover": "black"}}),
                    IR.name, IR_ROWS)
    assert np.all((obs[:, 3:5] >= 40) & (obs[:, 3:5] <= 90)), "a black cap reads the ambient 50-80 (plus noise)"
    with pytest.raises(ValueError, match="covered applies to the IR ring"):
        FaultSpec(fault="covered", stream=WHEEL_CMD.name)


def test_replace_draws_whole_counts_in_the_device_range():
    rows = np.tile(IR_ROWS[0], (200, 1))
    obs, failed, kinds = run(layer({"fault": "replace", "stream": IR.name, "indices": [6]}), IR.name, rows)
    assert np.all((obs[:, 6] >= 0) & (obs[:, 6] <= 1023)) and np.all(obs[:, 6] == np.rint(obs[:, 6]))
    assert obs[:, 6].std() > 200, "spread over the range, not near the truth"
    check_truth(failed, kinds, "replace", slice(None), [6])
    held, _, _ = run(layer({"fault": "replace", "stream": IR.name, "indices": [6],
                            "params": {"hold": True, "low": 500, "high": 600}}), IR.name, rows)
    assert len(set(held[:, 6])) == 1 and 500 <= held[0, 6] <= 600


def test_spike_is_plus_or_minus_the_magnitude():
    rows = np.tile(IR_ROWS[0], (100, 1))
    obs, failed, kinds = run(layer({"fault": "spike", "stream": IR.name, "indices": [3], "params": {"magnitude": 250}}),
                             IR.name, rows)
    assert set(obs[:, 3] - rows[:, 3]) == {-250.0, 250.0}
    check_truth(failed, kinds, "spike", slice(None), [3])


def test_drift_ramps_from_zero_or_walks():
    spec = {"fault": "drift", "stream": WHEEL_CMD.name, "indices": [1], "start_s": DT * 1e-9, "params": {"rate_per_s": 20}}
    obs, failed, kinds = run(layer(spec), WHEEL_CMD.name, CMD_ROWS)
    assert (obs[:, 1] - CMD_ROWS[:, 1]).tolist() == pytest.approx([0, 0, 1, 2, 3, 4])
    check_truth(failed, kinds, "drift", slice(1, None), [1])
    walk = {**spec, "params": {"mode": "random_walk", "std_per_sqrt_s": 5.0}}
    obs, _, _ = run(layer(walk), WHEEL_CMD.name, np.zeros((400, 2)))
    steps = np.diff(obs[1:, 1])
    assert steps.std() == pytest.approx(5.0 * np.sqrt(DT * 1e-9), rel=0.15)


def test_noise_burst_has_its_standard_deviation():
    obs, failed, kinds = run(layer({"fault": "noise", "stream": WHEEL_CMD.name, "params": {"std": 2.0}}),
                             WHEEL_CMD.name, np.zeros((2000, 2)))
    assert obs.std() == pytest.approx(2.0, rel=0.05) and abs(obs.mean()) < 0.1
    check_truth(failed, kinds, "noise", slice(None), [0, 1])


def test_dropout_is_nan():
    obs, failed, kinds = run(layer({"fault": "dropout", "stream": IR.name, "indices": [7]}), IR.name, IR_ROWS)
    assert np.all(np.isnan(obs[:, 7])) and np.all(np.isfinite(obs[:, :7]))
    check_truth(failed, kinds, "dropout", slice(None), [7])


def test_gain_scales_and_sign_flip_negates():
    obs, failed, kinds = run(layer({"fault": "gain", "stream": WHEEL_CMD.name, "params": {"factor": 1.5}}),
                             WHEEL_CMD.name, CMD_ROWS)
    assert np.allclose(obs, CMD_ROWS * 1.5)
    check_truth(failed, kinds, "gain", slice(None), [0, 1])
    obs, failed, kinds = run(layer({"fault": "sign_flip", "stream": WHEEL_CMD.name, "indices": [1]}),
                             WHEEL_CMD.name, CMD_ROWS)
    assert np.array_equal(obs[:, 1], -CMD_ROWS[:, 1]) and np.array_equal(obs[:, 0], CMD_ROWS[:, 0])
    check_truth(failed, kinds, "sign_flip", slice(None), [1])
    with pytest.raises(ValueError, match="sign_flip needs a signed stream"):
        FaultSpec(fault="sign_flip", stream=IR.name)


def test_delay_gives_the_value_of_k_samples_ago():
    spec = {"fault": "delay", "stream": WHEEL_CMD.name, "indices": [0], "start_s": 3 * DT * 1e-9,
            "params": {"samples": 2}}
    obs, failed, kinds = run(layer(spec), WHEEL_CMD.name, CMD_ROWS)
    assert obs[:, 0].tolist() == [10, 11, 12, 11, 12, 13]
    check_truth(failed, kinds, "delay", slice(3, None), [0])


KINDS = {
    "bias": {"offset": 40}, "stuck": {}, "dead": {}, "covered": {}, "replace": {}, "spike": {"magnitude": 50},
    "drift": {"rate_per_s": 100}, "noise": {"std": 5}, "dropout": {}, "gain": {"factor": 0.5}, "delay": {"samples": 3},
}


@pytest.mark.parametrize("name", sorted(KINDS))
def test_failed_is_where_observed_differs_except_where_a_kind_can_leave_a_value_unchanged(name):
    """On noisy IR-like values, every changed value is failed; a failed value equal to the truth
    only from a kind that declares it can happen."""
    rng = np.random.default_rng(1)
    rows = np.rint(rng.uniform(0, 1023, (300, 8)))
    rows[:, 0] = 1023.0  # a saturated sensor: many kinds cannot move it
    lay = layer({"fault": name, "stream": IR.name, "targets": {"k_of": [0, 1, 2, 3, 4, 5], "k": [1, 3]},
                 "schedule": {"rate_per_s": 4, "duration_s": [0, 0.3]}, "params": KINDS[name]})
    obs, failed, kinds = run(lay, IR.name, rows)
    changed = ~((obs == rows) | (np.isnan(obs) & np.isnan(rows)))
    assert failed.any()
    assert not (changed & ~failed).any(), "a changed value not recorded as failed"
    unchanged_failed = (failed & ~changed).any()
    assert not unchanged_failed or FaultSpec(fault=name, stream=IR.name, params=KINDS[name]).model().may_leave_unchanged
    assert set(np.unique(kinds[failed])) == {fault_kinds().index(name)}
    assert not failed[:, 6:].any(), "only the k_of elements fail"
