"""Where evaluation reaches into the predictor service's internals (a watcher's attributes),
spelled once: when the service offers these as methods of its own, only this module changes."""

from __future__ import annotations

from typing import Any

from common.streams import IR, WRENCH
from predictor.service import PredictorService

__all__ = ["grasp_classifier", "reset_ir_history", "set_grasp_classifier"]


def grasp_classifier(service: PredictorService) -> Any:
    """The window classifier of the service's grasp monitor (None when it has none)."""
    return service.watcher(WRENCH.name).classifier


def set_grasp_classifier(service: PredictorService, classifier: Any) -> PredictorService:
    """Give the service's grasp monitor ``classifier`` (``classes`` and ``predict_proba`` of
    (n, 15, 6) windows); returns the service."""
    service.watcher(WRENCH.name).classifier = classifier
    return service


def reset_ir_history(service: PredictorService) -> None:
    """Forget the IR watcher's recent readings (a new episode of a replayed dataset), keeping
    what it learned and the service's other state."""
    service.watcher(IR.name).reset_history()
