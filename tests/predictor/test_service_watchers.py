"""The watcher protocol: a watcher by registry name, the declared links between streams, the
IR features by name, and the defaults in one place."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from common.devices import IR_SATURATED_COUNTS, LP_RULE, WHEEL_FEEDBACK_GAIN
from common.streams import CATALOGUE, ENCODERS, IR, WHEEL_CMD, WRENCH, Stream
from predictor.service import PredictorService, ServiceError, ServiceSettings
from predictor.service.ir_features import CLIP, FEATURES, F, features, rules
from predictor.service.protocol import WATCHERS, Watcher, register_watcher

MS = 1_000_000
CMD_NS = round(WHEEL_CMD.period_ms * MS)

LEVEL = Stream(
    name="test/level",
    kind="sensor",
    shape=(2,),
    unit="mm",
    frame="tank",
    period_ms=10.0,
    low=(0.0, 0.0),
    high=(100.0, 100.0),
    channels=("a", "b"),
    description="a fake level sensor, for the tests",
    watcher="test_hold",
)


@pytest.fixture
def registry():
    """WATCHERS as it was after the test (a watcher registered in a test does not outlive it)."""
    before = set(WATCHERS)
    yield WATCHERS
    for name in set(WATCHERS) - before:
        WATCHERS.remove(name)


def define_hold_watcher():
    """The whole of a new watcher: a class registered by name (what a new module holds). It flags
    a value further than ``history_gate`` from the last healthy one, expects that one, and hears
    the encoder counts (``listens``), keeping the last masked counts it heard."""

    @register_watcher("test_hold")
    class HoldWatcher(Watcher):
        listens = (ENCODERS.name,)

        def __init__(self, stream, settings):
            super().__init__(stream, settings)
            self.gate = settings.history_gate
            self.heard: list[tuple[int, list[float]]] = []
            self.resets = 0
            self.reset_history()

        def reset_history(self):
            self.resets += 1
            self.last = None

        def connect(self, stream):
            return lambda t_ns, masked: self.heard.append((t_ns, masked.tolist()))

        def observe(self, t_ns, v, invalid):
            if self.last is None:
                self.last = np.where(invalid, 0.5 * (self.low + self.high), v)
                return invalid.copy(), self.last, invalid * 1.0
            failed = invalid | (np.abs(v - self.last) > self.gate)
            self.last = np.where(failed, self.last, v)
            return failed, self.last.copy(), failed * 1.0

    return HoldWatcher


def test_a_new_watcher_is_a_registered_class_the_service_builds_from_the_catalogue(registry, monkeypatch):
    hold = define_hold_watcher()
    monkeypatch.setitem(CATALOGUE, LEVEL.name, LEVEL)
    service = PredictorService({"streams": [LEVEL.name], "history_gate": 5.0})
    assert type(service.watcher(LEVEL.name)) is hold
    values = [[50.0, 40.0], [52.0, 41.0], [90.0, 42.0], [53.0, np.nan], [54.0, 43.0]]
    verdicts = [service.observe(LEVEL.name, k * 10 * MS, v) for k, v in enumerate(values)]
    assert [v.failed.tolist() for v in verdicts] == [[False, False], [False, False], [True, False], [False, True],
                                                     [False, False]]
    assert verdicts[2].masked.tolist() == [52.0, 42.0] and verdicts[3].masked.tolist() == [53.0, 42.0]
    service.reset_history()  # part of the protocol: the service calls it on every watcher
    assert service.watcher(LEVEL.name).resets == 2
    with pytest.raises(ServiceError, match="test/level: its detector takes no outside expectation"):
        service.expect(LEVEL.name, 0, [1.0, 2.0])
    with pytest.raises(ServiceError, match="test/level: its detector classifies no windows"):
        service.set_classifier(object(), stream=LEVEL.name)


def test_a_mission_may_choose_another_registered_watcher_for_a_stream(registry):
    hold = define_hold_watcher()
    service = PredictorService({"streams": [WHEEL_CMD.name], "watchers": {WHEEL_CMD.name: "test_hold"}})
    assert type(service.watcher(WHEEL_CMD.name)) is hold
    assert service.observe(WHEEL_CMD.name, CMD_NS, [100.0, 0.0]).failed.tolist() == [False, False]
    with pytest.raises(ServiceError, match=r"agv/wheel_cmd: watcher 'no_such' is not available \(watchers: .*ir"):
        PredictorService({"streams": [WHEEL_CMD.name], "watchers": {WHEEL_CMD.name: "no_such"}})


@pytest.mark.parametrize("order", ["listener first", "source first"])
def test_a_watcher_hears_the_masked_values_of_the_streams_it_listens_to(registry, monkeypatch, order):
    define_hold_watcher()
    monkeypatch.setitem(CATALOGUE, LEVEL.name, LEVEL)
    streams = [LEVEL.name, ENCODERS.name] if order == "listener first" else [ENCODERS.name, LEVEL.name]
    service = PredictorService({"streams": streams})
    counts = 20.0 * np.arange(12)[:, None] + np.array([0.0, 7.0])
    counts[6, 0] += 900.0  # a failed count: the listener hears what the encoders' verdict masked
    masked = [service.observe(ENCODERS.name, k * CMD_NS, c).masked.tolist() for k, c in enumerate(counts)]
    heard = service.watcher(LEVEL.name).heard
    assert heard == [(k * CMD_NS, m) for k, m in enumerate(masked)]
    assert heard[6][1] != counts[6].tolist()
    # a listener of a stream the service does not watch hears nothing, and nothing breaks
    alone = PredictorService({"streams": [LEVEL.name]})
    alone.observe(LEVEL.name, 0, [1.0, 1.0])
    assert alone.watcher(LEVEL.name).heard == []


def test_the_built_in_links_are_declared_by_the_watchers():
    service = PredictorService()
    wheel, grasp = service.watcher(WHEEL_CMD.name), service.watcher(WRENCH.name)
    assert wheel.listens == (ENCODERS.name,) and wheel.feedback_gain == WHEEL_FEEDBACK_GAIN
    assert grasp.classifies_windows and service.classifier is None
    # without the gain the wheel commands listen to nothing: the fallback gates the command alone
    open_loop = PredictorService({"streams": [ENCODERS.name, WHEEL_CMD.name], "wheel_feedback_gain": 0})
    assert open_loop.watcher(WHEEL_CMD.name).listens == () and open_loop.watcher(WHEEL_CMD.name).feedback_gain == 0
    # no watcher classifies windows: a classifier has nowhere to go
    with pytest.raises(ServiceError, match="no single registered stream classifies windows"):
        PredictorService({"streams": [IR.name]}).set_classifier(object())


def test_every_watcher_takes_only_the_stream_and_the_settings():
    """No watcher constructor repeats a default of the settings; those of a device come from it."""
    for name, cls in WATCHERS.items():
        params = list(inspect.signature(cls).parameters.values())
        assert [p.name for p in params] == ["stream", "settings"], name
        assert all(p.default is inspect.Parameter.empty for p in params), name
    s = ServiceSettings()
    assert (s.onset_counts, s.torque_counts) == (LP_RULE.force_counts, LP_RULE.torque_counts)
    assert s.wheel_feedback_gain == WHEEL_FEEDBACK_GAIN
    grasp = PredictorService({"streams": [WRENCH.name], "watchers": {WRENCH.name: "grasp"}}).watcher(WRENCH.name)
    assert (grasp.window_len, grasp.baseline_samples) == (LP_RULE.window, LP_RULE.baseline_samples)


def _history_after(readings):
    """An IR watcher's history after ``readings`` on the numpy path (no map)."""
    watcher = PredictorService({"streams": [IR.name]}).watcher(IR.name)
    for k, z in enumerate(readings):
        watcher.observe(k * 50 * MS, np.asarray(z, dtype=float), np.zeros(8, dtype=bool))
    return watcher


def test_the_ir_features_are_read_by_name():
    # the order is part of every model file (the classifier's input columns)
    assert FEATURES == ("counts", "previous", "previous_masked", "kalman_residual", "ring_residual", "repeat_run",
                        "saturated", "above_floor", "ring_mean", "median_residual", "step", "flagged_run", "spread",
                        "above_level", "rules")
    assert tuple(CLIP) == FEATURES[:-1] and [F[i] for i in range(len(FEATURES))] == list(range(len(FEATURES)))
    base = np.array([60.0, 70.0, 80.0, 90.0, 100.0, 110.0, 120.0, 130.0])
    watcher = _history_after([base, base + 1, base + 1])
    z = base + 1
    z[2], z[5] = IR_SATURATED_COUNTS + 3, 0.0
    h, learner = watcher.history, watcher.learner
    before = h.named()
    f, _ = features(z, h.arrays(), h.hist, h.raw, learner.floor, learner.ring_coef, learner.ring_std, watcher.dt,
                    watcher.inv_sqrt_s)
    assert all(np.array_equal(before[k], v) for k, v in h.named().items()), "features() changes no state"
    assert np.allclose(f[:, F.counts] * 1023.0, z) and np.allclose(f[:, F.previous] * 1023.0, base + 1)
    assert f[:, F.saturated].tolist() == [0, 0, 1, 0, 0, 0, 0, 0]
    # two equal readings before this one: a run of one repeat, plus this reading where it repeats
    assert np.allclose(f[:, F.repeat_run], np.where(z == base + 1, 0.2, 0.1))
    assert np.allclose(f[:, F.ring_mean] * 1023.0, (z.sum() - z) / 7)
    # the rules read the same names: a dead sensor (far below its floor) and a white cover fire
    score = rules(f.T.copy())
    assert score[5] == 1.0 and score[2] == 1.0 and np.array_equal(score, f[:, F.rules])
    # and they are the columns the classifier is shown
    watcher.observe(3 * 50 * MS, z, np.zeros(8, dtype=bool))
    assert np.array_equal(watcher.last_x, f)


def test_the_rules_fire_on_the_named_feature_alone():
    f = np.zeros((len(FEATURES), 8))
    f[F.previous_masked] = 0.5
    f[F.repeat_run, 0] = 0.4  # five equal readings: stuck
    f[F.above_floor, 1] = -0.2  # far below the floor: dead
    f[F.saturated, 2] = 1.0  # saturated without an approach (the masked previous reading far): a cover
    f[F.kalman_residual, 3], f[F.median_residual, 3] = 0.5, 0.6  # both history views disagree
    f[F.kalman_residual, 4] = 2.0  # one view only: not enough
    assert rules(f).tolist() == [1.0, 1.0, 1.0, 0.625, 0.0, 0.0, 0.0, 0.0]
