"""A stream with no fault under way and none due passes the layer without its faults visited:
the same values, events, ground truth and history as a layer that visits them at every value."""

from __future__ import annotations

import numpy as np

import faults.layer
from common.streams import ENCODERS, IR
from test_models import DT, layer

SPECS = (
    {"fault": "stuck", "stream": IR.name, "targets": {"k_of": [0, 1, 2, 3, 4, 5], "k": [1, 2]},
     "schedule": {"rate_per_s": 3, "duration_s": [0.05, 0.3]}},
    {"fault": "spike", "stream": IR.name, "indices": [2], "start_s": 2.0, "end_s": 6.0,
     "schedule": {"rate_per_s": 2}, "params": {"magnitude": 100}},
    {"fault": "delay", "stream": IR.name, "indices": [4], "start_s": 3.0, "end_s": 3.5, "params": {"samples": 3}},
    {"fault": "noise", "stream": ENCODERS.name, "start_s": 1.0, "end_s": 1.4, "params": {"std": 5.0}},
    {"fault": "dropout", "stream": ENCODERS.name, "schedule": {"rate_per_s": 0.5, "duration_s": 0.1}},
)


def _trace(lay, values):
    out = []
    for i, v in enumerate(values):
        for stream, value in ((IR.name, v), (ENCODERS.name, v[:2] * 10)):
            observed, events = lay.apply(stream, i * DT, value)
            failed, kind = lay.last_truth(stream)
            out.append((observed.tobytes(), [e.as_dict() for e in events], failed.tobytes(), kind.tobytes()))
    return out


def test_the_quiet_path_gives_what_visiting_every_fault_gives(monkeypatch):
    values = np.random.default_rng(5).uniform(0, 1000, size=(200, 8)).round()
    quiet = layer(*SPECS, seed=4)
    skipped = []
    original = faults.layer.FaultLayer.apply

    def counting(self, stream, t_ns, value):
        skipped.append(t_ns < self._quiet_until.get(stream, -1))
        return original(self, stream, t_ns, value)

    monkeypatch.setattr(faults.layer.FaultLayer, "apply", counting)
    fast = _trace(quiet, values)
    monkeypatch.setattr(faults.layer, "_quiet_until", lambda faults_of_stream: -1)
    every = _trace(layer(*SPECS, seed=4), values)
    assert fast == every
    assert 0.2 < np.mean(skipped) < 0.9, "some values pass quietly, others meet a fault"
    assert sum(len(e) for _, e, _, _ in fast) >= 10, "faults start and end"
