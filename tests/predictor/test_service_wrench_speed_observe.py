"""The wrench observe's common path, made cheaper, gives what it gave: the learner's one pass
learns what :meth:`~predictor.service.wrench_learner.WrenchLearner.learn` learns of the same
residuals and gives the numpy path's expectation, residuals and scores to the bit (signed zeros
included); the service takes a float array as it comes and converts every other value as before,
and its verdict is the named tuple."""

from __future__ import annotations

import copy

import numpy as np

from common.devices import WRIST_FT
from common.streams import JOINT_CMD, WRENCH
from predictor.service import PredictorService
from predictor.service.settings import ServiceSettings
from predictor.service.verdict import Verdict
from predictor.service.wrench_learner import WrenchLearner

NOISE = np.array(WRIST_FT.noise_std_counts)
GATE = 4.5


def _learner(rng) -> WrenchLearner:
    """A learner some way into a run: offsets, shares, powers and a spread of its own."""
    learner = WrenchLearner(ServiceSettings(), (NOISE**2).tolist())
    for _ in range(int(rng.integers(0, 40))):
        learner.learn((rng.normal(0, 3, 6) * NOISE).tolist(), rng.normal(0, 20, 6).tolist())
    return learner


def _case(rng):
    """A model row, its inertial and payload rows, a payload mass, a servo error and a reading
    near the expectation (some channels right on it, one of them as -0.0 where it is 0.0)."""
    row, inertia, payload = rng.normal(0, 60, 6), rng.normal(0, 20, 6), rng.normal(0, 30, 6)
    if rng.random() < 0.3:  # nothing moving, nothing held: a channel's expectation can be 0.0
        row[0] = inertia[0] = payload[0] = 0.0
    mass = float(rng.choice([0.0, 0.0, 0.2]))
    dyn2 = float(rng.choice([0.0, 4.0]))
    return row, inertia, payload, mass, dyn2


def test_the_learners_one_pass_is_the_numpy_paths_arithmetic_and_learns_what_learn_learns():
    rng = np.random.default_rng(11)
    judged = zeros = 0
    for _ in range(1500):
        learner = _learner(rng)
        row, inertia, payload, mass, dyn2 = _case(rng)
        # the numpy path's expectation and scores (WrenchWatcher._expected, its accepted reading)
        e = row + (np.array(learner.gain) - 1.0) * inertia + mass * payload + np.array(learner.offset)
        sd = np.sqrt(np.array(learner.total) + dyn2)
        x = e + sd * rng.normal(0, 2.0, 6) * (rng.random(6) < 0.7)  # some channels read e exactly
        x[e == 0.0] = -0.0  # a reading of -0.0 where the expectation is 0.0: a residual of -0.0
        d = x - e
        r = np.abs(d) / sd
        gates = [GATE] * 6
        one_pass, alone = copy.deepcopy(learner), copy.deepcopy(learner)
        got = one_pass.judge_and_learn(x.tolist(), row.tolist(), inertia.tolist(), payload.tolist(), mass, dyn2,
                                       gates, GATE)
        if (r > GATE).any():
            assert got is None
            assert one_pass.offset == learner.offset and one_pass.learned == learner.learned
            continue
        judged += 1
        zeros += int((np.signbit(d) & (d == 0.0)).any())
        e_got, d_got, score_got = (np.array(a) for a in got)
        assert e_got.tobytes() == e.tobytes()
        assert d_got.tobytes() == d.tobytes()
        assert score_got.tobytes() == np.minimum(r / GATE, 1.0).tobytes()
        alone.learn(d.tolist(), inertia.tolist())
        for name in ("offset", "gain", "power", "scale", "spread", "total"):
            assert np.array(getattr(one_pass, name)).tobytes() == np.array(getattr(alone, name)).tobytes(), name
        assert one_pass.learned == alone.learned
        one_pass.undo()
        assert np.array(one_pass.offset).tobytes() == np.array(learner.offset).tobytes()
    assert judged > 500 and zeros >= 5  # both outcomes, and residuals of -0.0 among the judged


def _wrench_service() -> PredictorService:
    return PredictorService({"streams": [JOINT_CMD.name, WRENCH.name], "watchers": {WRENCH.name: "wrench"}})


def test_a_float_array_is_taken_as_it_comes_and_any_other_value_is_converted_to_one():
    rest = np.array([-1.0, -1.0, 60.0, -3.0, -1.0, 0.0])
    kinds = {"float64": lambda v: v.copy(), "list": lambda v: v.tolist(), "float32": lambda v: v.astype(np.float32),
             "big-endian": lambda v: v.astype(">f8"), "int": lambda v: v.astype(int)}
    runs = {}
    for kind, make in kinds.items():
        svc, verdicts = _wrench_service(), []
        rng = np.random.default_rng(2)
        for i in range(1, 40):
            v = np.round(rest + NOISE * rng.standard_normal(6)) + 0.0  # no -0.0: an int has none
            if i == 30:
                v[2] = 1e9  # out of range: failed and masked
            verdicts.append(svc.observe(WRENCH.name, i * 20_833_335, make(v)))
        runs[kind] = verdicts
    for kind, verdicts in runs.items():
        for got, want in zip(verdicts, runs["float64"]):
            assert type(got) is Verdict and got.stream == WRENCH.name
            assert got.masked.dtype.str == "<f8", kind  # the service's own float array, whatever came in
            for a, b in zip(got[2:], want[2:]):
                assert a.tobytes() == b.tobytes(), kind
    failed = runs["float64"][29]
    assert failed.failed[2] and np.isfinite(failed.masked).all()
    v = runs["list"][5]
    assert Verdict(*v).masked is v.masked and v._replace(stream="x").stream == "x" and v.as_dict()["t_ns"] == v.t_ns
