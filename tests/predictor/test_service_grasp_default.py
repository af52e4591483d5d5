"""Grasps are classified by default: the service masker loads the shipped twin-trained forest
wherever it watches the wrench, unless the mission names another classifier or none."""

from __future__ import annotations

import numpy as np
import pytest

from common.streams import IR, WRENCH
from predictor.maskers import MASKERS
from predictor.service import ServiceModelError


def _verdict(service):
    """The grasp verdict of one onset: rest, then a push that stays."""
    rest = np.array([-1.0, -1.0, 60.0, -3.0, -1.0, 0.0])
    t = 0
    for _ in range(5):
        service.observe(WRENCH.name, t, rest)
        t += 21_000_000
    for k in range(15):
        service.observe(WRENCH.name, t, rest + np.array([0.0, 0.0, -40.0 * (k + 1), 0.0, 0.0, 0.0]))
        t += 21_000_000
    (event,) = [e for e in service.take_events() if e.kind == "grasp_verdict"]
    return event.data


def test_the_service_masker_classifies_grasps_with_the_shipped_model():
    data = _verdict(MASKERS["service"]({}))
    assert data["class"] in data["probabilities"] and set(data["probabilities"]) == {
        "normal", "collision", "fr_collision", "obstruction"}
    assert sum(data["probabilities"].values()) == pytest.approx(1.0)


def test_no_grasp_model_reports_windows_without_a_class():
    assert _verdict(MASKERS["service"]({"grasp_model": None}))["class"] is None


def test_a_service_without_the_wrench_loads_no_classifier():
    service = MASKERS["service"]({"streams": [IR.name]})
    assert service.classifier is None and service.window_streams == ()


def test_a_grasp_model_that_cannot_be_read_is_a_located_error(tmp_path):
    bad = tmp_path / "grasp.model"
    bad.write_bytes(b"not a model")
    with pytest.raises(ServiceModelError, match=r"grasp_model: .*grasp\.model"):
        MASKERS["service"]({"grasp_model": str(bad)})
