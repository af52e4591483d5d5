"""The five UCI learning problems, and the families of staged episodes that label them.

A *family* is one skill phase staged in the twin with its own scenarios: ``approach`` (LP1, the
approach to a grasp), ``transfer`` (the motion of a held part along a path: LP2, LP3 and part of
LP5) and ``place`` (the approach to an ungrasp position: LP4 and the rest of LP5). One episode
of a family carries a label for every problem it serves (a transfer collision on the part from
the left is ``left_col`` in LP2, ``moved`` or another outcome in LP3 by where the part ended, and
``collision_in_part`` in LP5), so a generated file's ``.npz`` records them all beside the
episode's id.

A family module exposes ``FAMILY``, a :class:`Family`; :data:`FAMILIES` names them lazily, so
importing this module loads no physics.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

from common.registry import Registry
from predictor.datasets import LP_CLASSES

__all__ = ["FAMILIES", "FAMILY_PROBLEMS", "PROBLEMS", "Family", "Problem", "Staged"]


@dataclass(frozen=True)
class Problem:
    """One UCI learning problem: its number, title, file name and classes (as the file spells them)."""

    number: int
    title: str
    file: str
    classes: tuple[str, ...]


PROBLEMS: dict[int, Problem] = {
    n: Problem(n, title, f"lp{n}.data", LP_CLASSES[f"lp{n}.data"])
    for n, title in (
        (1, "failures in approach to grasp position"),
        (2, "failures in transfer of a part"),
        (3, "position of part after a transfer failure"),
        (4, "failures in approach to ungrasp position"),
        (5, "failures in motion with part"),
    )
}
"""The five problems by number."""


@dataclass(frozen=True)
class Staged:
    """One staged episode's outcome.

    Attributes:
        window: (15, 6) int64 counts Fx Fy Fz Tx Ty Tz, from the detection rule's start (or the
            phase's end for a normal episode).
        labels: problem number -> class name, for every problem the episode serves.
        scenario: the family's scenario name.
        params: the scenario's drawn parameters (``attempt`` says which draw was kept).
        detected: whether the detection rule fired.
        ticks: physics steps of the episode.
    """

    window: np.ndarray
    labels: Mapping[int, str]
    scenario: str
    params: dict[str, float]
    detected: bool
    ticks: int


@dataclass(frozen=True)
class Family:
    """A family of staged episodes.

    Attributes:
        name: the family's name (``transfer``, ``place``).
        problems: the problems its episodes label.
        scenarios: its scenario names.
        mix: problem -> default scenario counts of that problem's file (the real file's class
            proportions, as far as scenarios set them).
        run: ``run(scenario, rng)`` draws the scenario's parameters and a world seed from
            ``rng`` and stages episodes until one gives the scenario's outcome (a bounded
            number of draws); a module-level function, so that worker processes can run it.
    """

    name: str
    problems: tuple[int, ...]
    scenarios: tuple[str, ...]
    mix: Mapping[int, Mapping[str, int]]
    run: Callable[[str, np.random.Generator], Staged]


FAMILIES: Registry[Family] = Registry("episode family")
"""Families by name, each imported on first use."""
FAMILIES.declare("transfer", "missions.family_transfer:FAMILY")
FAMILIES.declare("place", "missions.family_place:FAMILY")
FAMILY_PROBLEMS: dict[str, tuple[int, ...]] = {"transfer": (2, 3, 5), "place": (4, 5)}
"""The problems each declared family serves, known without importing it (a generator of problem
N can then say which family it misses)."""
