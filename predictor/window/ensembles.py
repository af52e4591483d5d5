"""Ensembles of window classifiers, the named ensembles, and building a classifier by name.

An ensemble is itself a window classifier (kind ``ensemble``): its probabilities are the mean of
its members' class probabilities (members trained on the same windows, same classes). Its state
holds each member's arrays under ``m<i>/`` and each member's metadata in ``members``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import ClassVar

import numpy as np
from pydantic import Field, ValidationError

from common.config import Strict
from common.errors import format_validation_error
from predictor.window.base import (
    WINDOW_MODELS,
    StateError,
    WindowClassifier,
    WindowModel,
    build,
    from_state,
    register_window_model,
)

__all__ = ["ENSEMBLES", "EnsembleClassifier", "EnsembleSettings", "build_named", "model_names"]


class EnsembleSettings(Strict):
    """What an ensemble is made of."""

    members: tuple[str, ...] = Field(default=("features_mlp", "features_forest"), min_length=1)
    """Kinds of the members, each built with its default settings and the ensemble's seed."""


@register_window_model("ensemble")
class EnsembleClassifier(WindowModel):
    """Mean of the class probabilities of several window classifiers.

    ``EnsembleClassifier(settings, seed)`` builds untrained members of the kinds
    ``settings.members``; :meth:`from_members` takes classifiers already built (their own
    settings, trained or not).

    Attributes:
        members: the member classifiers, in order.
    """

    settings_type = EnsembleSettings
    default_settings: ClassVar[EnsembleSettings] = EnsembleSettings()

    def __init__(
        self,
        settings: EnsembleSettings | None = None,
        seed: int = 0,
        members: Sequence[WindowClassifier] | None = None,
    ) -> None:
        super().__init__(settings, seed)
        if members is None:
            members = [build(kind, seed=self.seed) for kind in self.settings.members]
        elif tuple(m.kind for m in members) != self.settings.members:
            kinds = [m.kind for m in members]
            raise ValueError(f"members of kinds {kinds} differ from the settings {list(self.settings.members)}")
        self.members: list[WindowClassifier] = list(members)
        trained = {m.classes for m in self.members}
        self.classes = trained.pop() if len(trained) == 1 else ()

    @classmethod
    def from_members(cls, members: Sequence[WindowClassifier], seed: int = 0) -> EnsembleClassifier:
        """An ensemble of the given classifiers (``seed`` is recorded, the members keep theirs)."""
        return cls(EnsembleSettings(members=tuple(m.kind for m in members)), seed=seed, members=members)

    def fit(self, windows: np.ndarray, y: np.ndarray, classes: Sequence[str]) -> EnsembleClassifier:
        for member in self.members:
            member.fit(windows, y, classes)
        self.classes = tuple(classes)
        return self

    def predict_proba(self, windows: np.ndarray) -> np.ndarray:
        return np.mean([m.predict_proba(windows) for m in self.members], axis=0)

    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        arrays: dict[str, np.ndarray] = {}
        member_meta = []
        for i, member in enumerate(self.members):
            member_arrays, meta = member.state()
            member_meta.append(meta)
            arrays.update({f"m{i}/{name}": value for name, value in member_arrays.items()})
        meta = {
            "kind": self.kind,
            "classes": list(self.classes),
            "settings": self.settings.model_dump(mode="json"),
            "seed": self.seed,
            "members": member_meta,
        }
        return arrays, meta

    @classmethod
    def from_state(cls, arrays: Mapping[str, np.ndarray], meta: Mapping) -> EnsembleClassifier:
        try:
            settings = EnsembleSettings.model_validate(meta["settings"])
            seed, classes = int(meta["seed"]), tuple(str(c) for c in meta["classes"])
        except ValidationError as exc:
            problems = format_validation_error(exc, "settings").replace("\n", "; ")
            raise StateError(f"malformed settings in the metadata of an ensemble: {problems}") from None
        except (KeyError, TypeError, ValueError) as exc:
            raise StateError(f"malformed metadata of an ensemble: {exc!r}") from None
        member_meta = meta.get("members")
        if not isinstance(member_meta, list) or not all(isinstance(m, Mapping) for m in member_meta):
            raise StateError("an ensemble's metadata must list its members' metadata")
        if len(member_meta) != len(settings.members):
            raise StateError(f"an ensemble of {len(settings.members)} members lists {len(member_meta)}")
        members = []
        for i, m_meta in enumerate(member_meta):
            prefix = f"m{i}/"
            own = {name[len(prefix) :]: value for name, value in arrays.items() if name.startswith(prefix)}
            try:
                member = from_state(own, m_meta)
            except StateError as exc:
                raise StateError(f"member {i}: {exc}") from None
            if member.kind != settings.members[i] or member.classes != classes:
                raise StateError(
                    f"member {i}: a {member.kind} model of classes {list(member.classes)}, "
                    f"expected a {settings.members[i]} model of classes {list(classes)}"
                )
            members.append(member)
        stray = sorted(n for n in arrays if not any(n.startswith(f"m{i}/") for i in range(len(members))))
        if stray:
            raise StateError(f"arrays outside every member of an ensemble: {', '.join(stray)}")
        return cls(settings, seed=seed, members=members)


ENSEMBLES: dict[str, tuple[str, ...]] = {
    "ensemble": EnsembleSettings().members,
    "rocket_forest": ("features_forest", "multirocket"),
    "rocket_extra_trees": ("features_extra_trees", "multirocket"),
}
"""Named mean-of-probabilities ensembles: name -> member kinds (see docs/window_models.md)."""


def build_named(name: str, seed: int = 0) -> WindowClassifier:
    """A fresh classifier by a name of :func:`model_names`: a named ensemble, or a registered
    kind with its default settings."""
    if name in ENSEMBLES:
        return EnsembleClassifier(EnsembleSettings(members=ENSEMBLES[name]), seed=seed)
    return build(name, seed=seed)


def model_names() -> tuple[str, ...]:
    """Every name :func:`build_named` takes: the registered kinds (sorted), then the named ensembles."""
    return tuple(dict.fromkeys([*sorted(WINDOW_MODELS), *ENSEMBLES]))
