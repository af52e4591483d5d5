"""The side of the wrench watcher (:mod:`predictor.service.wrench`) that faces the grasp monitor:
the watcher hands its masked wrench to a :class:`~predictor.service.grasp_monitor.GraspMonitor`,
which opens, collects and classifies the grasp windows on it, and passes the monitor's
classifiers, phase, feedback, events and report through."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Optional

from common.events import Event
from common.streams import GRASP_EVENTS, Stream
from predictor.service.grasp_monitor import GraspMonitor
from predictor.service.protocol import Watcher
from predictor.service.settings import ServiceSettings

__all__ = ["MonitorFront"]


class MonitorFront(Watcher):
    """A watcher in front of a grasp monitor (:attr:`monitor`) on the same stream: the windows,
    verdicts and grasp figures are the monitor's."""

    feedback_topics = (GRASP_EVENTS,)
    classifies_windows = True
    plan_topics = GraspMonitor.plan_topics
    problems = GraspMonitor.problems

    def __init__(self, stream: Stream, settings: ServiceSettings) -> None:
        super().__init__(stream, settings)
        self.monitor = GraspMonitor(stream, settings)

    @property
    def classifier(self):
        return self.monitor.classifier

    def set_classifier(self, classifier: Any, problem: int = 1) -> None:
        self.monitor.set_classifier(classifier, problem)

    def share(self, topic: str, t_ns: int, data: Any) -> None:
        """The arm's skill phase, for the monitor (the problems its windows are classified for)."""
        self.monitor.share(topic, t_ns, data)

    @property
    def outcomes(self) -> list[tuple[Optional[str], str]]:
        return self.monitor.outcomes

    @property
    def pairing(self):
        """The monitor's pairing of verdicts with staged outcomes, per problem."""
        return self.monitor.pairing

    @property
    def classifiers(self):
        """The monitor's classifier of each problem."""
        return self.monitor.classifiers

    def trigger(self, t_ns: int) -> None:
        self.monitor.trigger(t_ns)

    def feedback(self, topic: str, t_ns: int, data: Mapping[str, Any]) -> None:
        self.monitor.feedback(topic, t_ns, data)

    def take_events(self) -> list[Event]:
        return self.monitor.take_events()

    def report(self) -> dict[str, Any]:
        return self.monitor.report()
