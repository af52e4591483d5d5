"""Model files of format_version 1, read as version 2.

Version 1 gave every kind the network settings ``epochs, lr, weight_decay, hidden, members``
(``hidden[0]`` the tree count of a tree kind, the feature budget of a rocket kind, the other
values unused) and kept every non-network array under ``scale.``: input scaling, tree nodes and
ridge weights alike. A single model's arrays sat under ``m0/``, an ensemble's member i under
``m<i>/``, and an ensemble's metadata had no settings or seed.

:func:`upgrade` maps such a file's arrays and metadata onto version 2 (the layout that
:meth:`predictor.window.WindowClassifier.state` writes); the numbers are untouched. Only the
kinds version 1 knew are mapped; any other kind is left for the loader to report as unknown.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

__all__ = ["upgrade"]


def _net_settings(s: Mapping) -> dict:
    names = {"hidden": "hidden", "epochs": "epochs", "lr": "lr", "weight_decay": "weight_decay", "copies": "members"}
    return {new: s[old] for new, old in names.items()}


def _tree_settings(s: Mapping) -> dict:
    return {"n_trees": s["hidden"][0]}


def _rocket_settings(s: Mapping) -> dict:
    return {"n_features": s["hidden"][0]}


_NET_ARRAYS = {"scale.mean": "input_center", "scale.std": "input_scale"}
_TREE_ARRAYS = {
    "scale.feature": "node_feature",
    "scale.threshold": "node_threshold",
    "scale.left": "node_left",
    "scale.right": "node_right",
    "scale.value": "node_value",
    "scale.roots": "tree_roots",
}
_ROCKET_ARRAYS = {
    "scale.std": "feature_std",
    "scale.coef": "ridge_coef",
    "scale.intercept": "ridge_intercept",
    "scale.alpha": "ridge_alpha",
}

_KINDS: dict[str, tuple[Callable[[Mapping], dict], dict[str, str]]] = {
    "features_mlp": (_net_settings, _NET_ARRAYS),
    "cnn": (_net_settings, _NET_ARRAYS),
    "gru": (_net_settings, _NET_ARRAYS),
    "sample_mlp": (_net_settings, _NET_ARRAYS),
    "features_forest": (_tree_settings, _TREE_ARRAYS),
    "features_extra_trees": (_tree_settings, _TREE_ARRAYS),
    "minirocket": (_rocket_settings, _ROCKET_ARRAYS),
    "multirocket": (_rocket_settings, _ROCKET_ARRAYS),
}
"""Every kind of version 1: how its settings and array names map onto version 2."""


class UpgradeError(ValueError):
    """Version 1 metadata too malformed to map; the message says what."""


def _member(arrays: Mapping[str, np.ndarray], meta: Mapping, prefix: str, out_prefix: str) -> tuple[dict, dict]:
    """(arrays, metadata) of one version-1 model whose arrays sit under ``prefix``, in version 2."""
    own = {name[len(prefix) :]: value for name, value in arrays.items() if name.startswith(prefix)}
    kind = meta.get("kind")
    if kind not in _KINDS:
        return {out_prefix + n: v for n, v in own.items()}, dict(meta)
    settings_of, names = _KINDS[kind]
    try:
        settings = settings_of(meta["settings"])
    except (KeyError, IndexError, TypeError) as exc:
        raise UpgradeError(f"malformed settings in the version 1 metadata of a {kind} model: {exc!r}") from None
    return {out_prefix + names.get(n, n): v for n, v in own.items()}, {**meta, "settings": settings}


def upgrade(arrays: Mapping[str, np.ndarray], meta: Mapping) -> tuple[dict[str, np.ndarray], dict]:
    """Version-1 (arrays, metadata) -> version-2 (arrays, metadata); UpgradeError when unmappable."""
    base = {k: v for k, v in meta.items() if k != "members"}
    if meta.get("kind") != "ensemble":
        return _member(arrays, meta, "m0/", "")
    members = meta.get("members")
    if not isinstance(members, list) or not members or not all(isinstance(m, Mapping) for m in members):
        raise UpgradeError("an ensemble's metadata must list its members' metadata")
    out_arrays: dict[str, np.ndarray] = {}
    out_members = []
    for i, member in enumerate(members):
        member_arrays, member_meta = _member(arrays, member, f"m{i}/", f"m{i}/")
        out_arrays.update(member_arrays)
        out_members.append(member_meta)
    settings = {"members": [m.get("kind") for m in members]}
    return out_arrays, {**base, "settings": settings, "seed": members[0].get("seed", 0), "members": out_members}
