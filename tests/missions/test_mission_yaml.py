"""The mission text a run records is PyYAML's Python emitter's, whichever emitter writes it."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from missions.files import bundled
from missions.runner import load_mission, mission_yaml, with_changes

BUNDLED = ("default", "shift", "service_ir", "grasp_campaign", "transfer_campaign", "labyrinth")


def _python_text(mission) -> str:
    return yaml.safe_dump(mission.model_dump(mode="json"), sort_keys=False)


@pytest.mark.parametrize("name", BUNDLED)
def test_a_bundled_mission_text_is_the_python_emitters(name):
    mission = load_mission(bundled(name))
    assert mission_yaml(mission) == _python_text(mission)


def test_long_descriptions_of_printable_text_fold_as_the_python_emitter_folds_them():
    rng = np.random.default_rng(4)
    letters = list("abcdefghij klmnop qrstuv wxyz 0123 ,.:'\"#-&*!|>%@`{}[]?=~\\")
    base = load_mission(bundled("default"))
    for _ in range(40):
        text = "".join(rng.choice(letters, size=int(rng.integers(60, 400))))
        mission = with_changes(base, description=text)
        assert mission_yaml(mission) == _python_text(mission)


def test_a_description_to_escape_keeps_the_python_emitters_folding():
    # a long double-quoted line: libyaml breaks it at another place than PyYAML's emitter
    text = "YFWT.\ncSn% u2'S5gU?+p|,5v-H ]\xfcGF?lA+7G2lXK8JuD\u20acH6 F5GBoFB~KnBR\"Y,5>pR\u20acf uIa8`H\u20acV=h./*Jk"
    mission = with_changes(load_mission(bundled("default")), description=text)
    assert mission_yaml(mission) == _python_text(mission)
    assert yaml.safe_load(mission_yaml(mission))["description"] == text
