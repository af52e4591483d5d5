"""The predictor service: flags and masks failed values of every stream, classifies grasps and
learns online; the Twin's masker ``service`` and, through :mod:`predictor.service.endpoint`, a
local endpoint for a controller in another process. See docs/service.md.

Importing this package registers the masker ``service`` (:data:`predictor.maskers.MASKERS`).
It imports neither pybullet, nor ``cell``, nor torch (a grasp classifier loads torch when it
is read from a file or trained).
"""

from __future__ import annotations

from typing import Any

from predictor.maskers import register_masker
from predictor.service.core import PredictorService, ServiceSettings
from predictor.service.store import ServiceModelError, load_service, save_service, with_grasp_classifier
from predictor.service.verdict import ServiceError, Verdict

__all__ = ["PredictorService", "ServiceError", "ServiceModelError", "ServiceSettings", "Verdict", "load_service",
           "save_service", "service_masker", "with_grasp_classifier"]


@register_masker("service")
def service_masker(params: dict[str, Any]) -> PredictorService:
    """The masker of a mission's ``predictor: {masker: service, params: {...}}``: a warm start
    from ``params.model`` (the shipped default model unless the mission names another), a cold
    start with ``model: null``; grasps classified by the classifier that
    ``params.grasp_model`` names (the shipped twin-trained forest by default) where the model file
    holds none."""
    settings = ServiceSettings.model_validate(params or {})
    service = load_service(settings.model, settings) if settings.model is not None else PredictorService(settings)
    return with_grasp_classifier(service)
