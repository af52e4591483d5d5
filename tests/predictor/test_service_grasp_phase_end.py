"""An approach phase that opens no window closes one at its end: its last 15 masked samples,
classified as any approach window, the verdict marked ``"onset": False``; none for an approach
whose window opened, none without a shared phase."""

from __future__ import annotations

import numpy as np

from common.devices import LP_RULE
from common.streams import GRASP_EVENTS, PHASE_EVENTS, WRENCH
from predictor.service.grasp_monitor import GraspMonitor
from predictor.service.settings import ServiceSettings
from test_service_wrench import FT_NS, REST, drive, healthy, service

APPROACH = {"phase": "approach", "problems": [1]}
IDLE = {"phase": "idle", "problems": []}
PUSH = np.array([0.0, 0.0, 40.0, 0.0, 0.0, 0.0])  # beyond the monitor's 20 counts of force


class Recording:
    """A window classifier that keeps every window it reads and calls each one its class
    ``obstruction`` (a class no missing verdict reads as)."""

    classes = ("normal", "collision", "fr_collision", "obstruction")

    def __init__(self) -> None:
        self.read: list[np.ndarray] = []

    def predict_proba(self, windows):
        self.read += list(np.asarray(windows))
        return np.tile([0.1, 0.1, 0.1, 0.7], (len(windows), 1))


def _monitor() -> tuple[GraspMonitor, Recording]:
    monitor = GraspMonitor(WRENCH, ServiceSettings())
    classifier = Recording()
    monitor.set_classifier(classifier)
    return monitor, classifier


def _quiet(n: int, seed: int = 3) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [np.round(REST + 0.5 * rng.standard_normal(6)) for _ in range(n)]


def _feed(monitor: GraspMonitor, start: int, samples) -> None:
    for k, v in enumerate(samples):
        monitor.observe((start + k) * FT_NS, np.asarray(v, dtype=float), monitor.nothing)


def test_a_normal_approach_gets_one_verdict_with_a_class_at_the_phases_end():
    """Through the service, behind the wrench watcher: a quiet approach, its phase shared."""
    svc = service()
    classifier = Recording()
    svc.set_classifier(classifier)
    svc.plan(PHASE_EVENTS, 0, APPROACH)
    drive(svc, 40, healthy(np.random.default_rng(5)))
    assert svc.take_events() == []  # no onset, the phase not over
    end = 41 * FT_NS
    svc.plan(PHASE_EVENTS, end, IDLE)
    events = svc.take_events()
    assert len(events) == 1
    data = events[0].data
    assert events[0].kind == "grasp_verdict" and events[0].t_ns == end
    assert data["onset"] is False and data["phase"] == "approach" and data["samples"] == LP_RULE.window
    assert data["class"] == "obstruction" and data["probabilities"]["obstruction"] == 0.7
    assert data["window_start_ns"] == (40 - LP_RULE.window + 1) * FT_NS
    assert len(classifier.read) == 1


def test_the_window_is_the_last_15_masked_samples_of_the_phase():
    monitor, classifier = _monitor()
    _feed(monitor, 0, _quiet(5))
    monitor.share(PHASE_EVENTS, 5 * FT_NS, APPROACH)
    samples = _quiet(30, seed=4)
    _feed(monitor, 6, samples)
    monitor.share(PHASE_EVENTS, 36 * FT_NS, IDLE)
    [event] = monitor.take_events()
    np.testing.assert_array_equal(classifier.read[0], np.array(samples[-LP_RULE.window:]))
    assert event.data["window_start_ns"] == (36 - LP_RULE.window) * FT_NS


def test_an_approach_whose_window_opened_gets_no_second_verdict():
    monitor, _ = _monitor()
    monitor.share(PHASE_EVENTS, 0, APPROACH)
    _feed(monitor, 1, _quiet(5) + [REST + PUSH] * 15 + _quiet(20))
    monitor.share(PHASE_EVENTS, 41 * FT_NS, IDLE)
    events = monitor.take_events()
    assert len(events) == 1
    assert "onset" not in events[0].data and events[0].data["window_start_ns"] == 6 * FT_NS


def test_without_a_shared_phase_no_window_closes_at_an_end():
    """Neither a motion from rest (the joint commands) nor a new episode (a reset) ends an
    approach: only a shared phase does."""
    monitor, classifier = _monitor()
    ready = np.zeros(8)
    for k in range(30):
        monitor.command(k * FT_NS, ready)
    _feed(monitor, 0, _quiet(30))
    monitor.command(30 * FT_NS, ready + 0.1)
    monitor.reset_history()
    _feed(monitor, 31, _quiet(30))
    assert monitor.take_events() == [] and classifier.read == []


def test_only_an_approach_closes_a_window_and_only_with_a_full_tail():
    monitor, _ = _monitor()
    monitor.share(PHASE_EVENTS, 0, {"phase": "transfer", "problems": [2, 3, 5]})
    _feed(monitor, 1, _quiet(30))
    monitor.share(PHASE_EVENTS, 31 * FT_NS, APPROACH)
    _feed(monitor, 32, _quiet(LP_RULE.window - 1))
    monitor.share(PHASE_EVENTS, 50 * FT_NS, IDLE)
    assert monitor.take_events() == []


def test_an_outcome_told_before_the_phase_ends_is_paired_with_its_phase_end_verdict():
    """The cell reports an approach's outcome, then its phase changes (as a campaign does): the
    outcome waits for the verdict the phase's end closes."""
    monitor, _ = _monitor()
    monitor.share(PHASE_EVENTS, 0, APPROACH)
    _feed(monitor, 1, _quiet(30))
    monitor.feedback(GRASP_EVENTS, 31 * FT_NS, {"label": "normal", "start_ns": 0})
    monitor.share(PHASE_EVENTS, 31 * FT_NS, IDLE)
    monitor.take_events()
    assert monitor.outcomes == [("obstruction", "normal")]
