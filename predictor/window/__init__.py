"""Whole-window grasp classifiers: one prediction per 15×6 force/torque window.

The dissertation classifies each 6-value sample on its own; these models see the whole window
of an instance (15 samples × Fx Fy Fz Tx Ty Tz, raw sensor counts) and give one class for it.
Every kind is a :class:`WindowClassifier` (``classes``, ``fit``, ``predict_proba``, ``predict``,
``state``, ``from_state``), registered by a stable name (:data:`WINDOW_MODELS`) with its own
settings model:

* :mod:`~predictor.window.nets` (:class:`NetSettings`: hidden, epochs, lr, weight_decay, copies)
  — ``features_mlp``: the 56 engineered features (:func:`window_features`), standardised, a
  sigmoid MLP; ``cnn`` and ``gru``: a 1-D CNN or a GRU over the signed-log channels;
  ``sample_mlp``: the dissertation's per-sample MLP, a window being the mean of its samples
  (the per-sample classifier of the fast path).
* :mod:`~predictor.window.trees` (:class:`TreeSettings`: n_trees, max_depth) —
  ``features_forest`` and ``features_extra_trees``: a random forest or extremely randomised
  trees (scikit-learn) on the same features, kept and walked as plain arrays.
* :mod:`~predictor.window.rockets` (:class:`RocketSettings`: n_features,
  max_dilations_per_kernel, ridge_alphas) — ``minirocket`` and ``multirocket``: the published
  random-convolution transforms (:mod:`predictor.rocket`) and a ridge classifier.
* :mod:`~predictor.window.ensembles` (:class:`EnsembleSettings`: members) — ``ensemble``: the
  mean of its members' probabilities; :data:`ENSEMBLES` names the ensembles ``celltwin train``
  offers (``rocket_extra_trees`` is the most accurate on LP1).

:func:`build` makes an untrained classifier of a kind, :func:`build_named` one of any name
``celltwin train`` takes, :func:`from_state` rebuilds a trained one from its arrays and metadata.
"""

from __future__ import annotations

import importlib

# Each name is imported from its module on first use (PEP 562): loading a tree model reads only
# numpy arrays, so a run that classifies grasps with the default forest never imports torch
# (the nets) or scikit-learn (fitting), which take seconds to load.
_HOME = {
    "predictor.window.base": ("WINDOW_MODELS", "StateArrays", "StateError", "WindowClassifier", "WindowModel",
                              "build", "from_state", "register_window_model"),
    "predictor.window.features": ("FEATURE_NAMES", "check_windows", "sequence_inputs", "signed_log",
                                  "window_features"),
    "predictor.window.nets": ("CNNClassifier", "FeatureMLPClassifier", "GRUClassifier", "NetClassifier",
                              "NetSettings", "SampleMLPClassifier"),
    "predictor.window.trees": ("FeatureExtraTreesClassifier", "FeatureForestClassifier", "TreeNodes",
                               "TreeSettings"),
    "predictor.window.rockets": ("RIDGE_ALPHAS", "MiniRocketClassifier", "MultiRocketClassifier", "RidgeReadout",
                                 "RocketClassifier", "RocketSettings"),
    "predictor.window.ensembles": ("ENSEMBLES", "EnsembleClassifier", "EnsembleSettings", "build_named",
                                   "model_names"),
}
_MODULE_OF = {name: module for module, names in _HOME.items() for name in names}

__all__ = [
    "ENSEMBLES",
    "FEATURE_NAMES",
    "RIDGE_ALPHAS",
    "WINDOW_MODELS",
    "CNNClassifier",
    "EnsembleClassifier",
    "EnsembleSettings",
    "FeatureExtraTreesClassifier",
    "FeatureForestClassifier",
    "FeatureMLPClassifier",
    "GRUClassifier",
    "MiniRocketClassifier",
    "MultiRocketClassifier",
    "NetClassifier",
    "NetSettings",
    "RidgeReadout",
    "RocketClassifier",
    "RocketSettings",
    "SampleMLPClassifier",
    "StateArrays",
    "StateError",
    "TreeNodes",
    "TreeSettings",
    "WindowClassifier",
    "WindowModel",
    "build",
    "build_named",
    "check_windows",
    "from_state",
    "model_names",
    "register_window_model",
    "sequence_inputs",
    "signed_log",
    "window_features",
]


def __getattr__(name: str):
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'predictor.window' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
