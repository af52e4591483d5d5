"""Whole-window grasp classifiers: one prediction per 15×6 force/torque window.

The dissertation classifies each 6-value sample on its own; these models see the whole window
of an instance (15 samples × Fx Fy Fz Tx Ty Tz, raw sensor counts) and give one class for it.

Models (registered by name, see :data:`WINDOW_MODELS`):

* ``features_mlp`` — engineered per-channel statistics (:func:`window_features`) standardised
  with the training set's mean and std, then a sigmoid MLP (``predictor.models.MLP``) trained
  with cross-entropy; the logits of a few independently initialised copies are averaged.
* ``cnn`` — a small 1-D convolutional network over time on signed-log, standardised channels,
  global mean and max pooling, one linear layer.
* ``gru`` — a one-layer GRU over the same inputs; the mean and max over time of its outputs and
  its last hidden state feed one linear layer.
* ``features_forest`` — a random forest (scikit-learn) on the same engineered features, its
  trees copied into plain arrays and walked with numpy.
* ``features_extra_trees`` — the same with extremely randomised trees (scikit-learn's
  ``ExtraTreesClassifier``).
* ``ensemble`` (:class:`EnsembleClassifier`) — the mean of the class probabilities of several of
  the models above; by default ``features_mlp`` and ``features_forest``.
* ``minirocket`` / ``multirocket`` (:class:`RocketClassifier`) — the MiniRocket and MultiRocket
  random-convolution transforms (:mod:`predictor.rocket`, published defaults) followed by a ridge
  classifier whose penalty is chosen by leave-one-out over ten values, as published.
* ``sample_mlp`` — the dissertation's per-sample MLP (6 inputs scaled to [-1, 1] by min/max,
  sigmoid hidden layers [10, 8, 5, 4]), trained on every sample; a window's class is the mean of
  its 15 samples' probabilities. It is the per-sample classifier of the fast path.

All training is full-batch on CPU, deterministic for a given seed (torch's generator is seeded
from ``numpy.random.SeedSequence(seed)`` for each member; no global seed is relied on).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import ClassVar

import numpy as np
import torch
from sklearn.ensemble import ExtraTreesClassifier, RandomForestClassifier
from sklearn.linear_model import RidgeClassifierCV
from torch import nn

from predictor.datasets import CHANNELS, WINDOW
from predictor.models import MLP
from predictor.rocket import RocketParameters, fit_rocket, rocket_transform

__all__ = [
    "FEATURE_NAMES",
    "WINDOW_MODELS",
    "CNNClassifier",
    "EnsembleClassifier",
    "FeatureExtraTreesClassifier",
    "FeatureForestClassifier",
    "FeatureMLPClassifier",
    "GRUClassifier",
    "MiniRocketClassifier",
    "MultiRocketClassifier",
    "RocketClassifier",
    "SampleMLPClassifier",
    "TrainSettings",
    "WindowClassifier",
    "build",
    "register_window_model",
    "signed_log",
    "window_features",
]


# --------------------------------------------------------------------------------------------
# Features


def signed_log(x: np.ndarray) -> np.ndarray:
    """sign(x)·log(1 + |x|): compresses raw counts (from ~1 to ~1500) to a similar scale."""
    return np.sign(x) * np.log1p(np.abs(x))


_STATS = ("mean", "std", "min", "max", "first", "last", "slope", "rms")
_SHAPE = ("peak_at", "last_vs_peak", "last_minus_first", "late_minus_early")

FEATURE_NAMES: tuple[str, ...] = tuple(f"{s}_{c}" for s in _STATS for c in CHANNELS) + tuple(
    f"{s}_{m}" for m in ("force", "torque") for s in _SHAPE
)
"""Column names of :func:`window_features`, in order (56 columns for 6 channels)."""


def window_features(windows: np.ndarray) -> np.ndarray:
    """Engineered features of whole windows.

    Args:
        windows: (n, T, 6) raw counts, channels Fx Fy Fz Tx Ty Tz, T samples 21 ms apart.

    Returns:
        (n, 56) float64, columns :data:`FEATURE_NAMES`:

        * per channel, the signed log (:func:`signed_log`) of: mean, std, min, max, first and
          last sample, least-squares slope (counts per sample) and root mean square. These
          summarise the level, spread, extent and trend of each channel (the forest baseline
          uses mean, std, min, max only).
        * for the force magnitude |F| = ‖(Fx, Fy, Fz)‖ and torque magnitude |T|, four shape
          numbers in [-1, 1]: where the peak is (0 first sample .. 1 last), last sample relative
          to the peak ((last − peak)/peak), (last − first)/peak, and (mean of the last third −
          mean of the first third)/peak. They tell a load that keeps growing to the end of the
          window (the arm keeps pushing: a front collision) from one that jumps and settles or
          decays (the arm is stopped: an obstruction), whatever its size.
    """
    x = np.asarray(windows, dtype=np.float64)
    if x.ndim != 3 or x.shape[2] != len(CHANNELS) or x.shape[1] < 3:
        raise ValueError(f"windows must be (n, T>=3, 6), got {x.shape}")
    t = np.arange(x.shape[1], dtype=np.float64)
    t -= t.mean()
    slope = np.einsum("ntc,t->nc", x, t) / np.dot(t, t)
    stats = [x.mean(1), x.std(1), x.min(1), x.max(1), x[:, 0], x[:, -1], slope, np.sqrt((x**2).mean(1))]
    per_channel = signed_log(np.concatenate(stats, axis=1))
    third = max(1, x.shape[1] // 3)
    shape = []
    for magnitude in (np.linalg.norm(x[:, :, :3], axis=2), np.linalg.norm(x[:, :, 3:], axis=2)):
        peak = magnitude.max(1) + 1.0  # +1 count keeps an all-zero window finite
        shape += [
            magnitude.argmax(1) / (x.shape[1] - 1),
            (magnitude[:, -1] - peak) / peak,
            (magnitude[:, -1] - magnitude[:, 0]) / peak,
            (magnitude[:, -third:].mean(1) - magnitude[:, :third].mean(1)) / peak,
        ]
    return np.concatenate([per_channel, np.stack(shape, axis=1)], axis=1)


def sequence_inputs(windows: np.ndarray) -> np.ndarray:
    """(n, T, 6) raw counts -> (n, T, 6) signed-log counts, the CNN/GRU input before scaling."""
    return signed_log(np.asarray(windows, dtype=np.float64))


# --------------------------------------------------------------------------------------------
# Settings and the registry


@dataclass(frozen=True)
class TrainSettings:
    """Hyper-parameters, fixed a priori (not tuned on any test fold).

    Attributes:
        epochs: full-batch Adam steps.
        lr: Adam learning rate.
        weight_decay: L2 penalty on all parameters (Adam's weight_decay).
        hidden: hidden-layer sizes (MLPs) or channels/units (CNN, GRU).
        members: independently initialised copies whose logits are averaged.
    """

    epochs: int = 300
    lr: float = 0.01
    weight_decay: float = 1e-3
    hidden: tuple[int, ...] = (32,)
    members: int = 1

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.lr <= 0 or self.weight_decay < 0 or self.members < 1:
            raise ValueError(f"invalid settings: {self}")
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ValueError(f"hidden sizes must be positive, got {self.hidden}")


WINDOW_MODELS: dict[str, type[WindowClassifier]] = {}
"""Window classifier kinds by name (filled by :func:`register_window_model`)."""


def register_window_model(name: str) -> Callable[[type[WindowClassifier]], type[WindowClassifier]]:
    """Class decorator: make a :class:`WindowClassifier` subclass buildable by ``name``."""

    def decorate(cls: type[WindowClassifier]) -> type[WindowClassifier]:
        if name in WINDOW_MODELS:
            raise ValueError(f"window model {name!r} registered twice")
        cls.kind = name
        WINDOW_MODELS[name] = cls
        return cls

    return decorate


def build(kind: str, settings: TrainSettings | None = None, seed: int = 0) -> WindowClassifier:
    """A fresh, untrained classifier of the registered ``kind``."""
    if kind not in WINDOW_MODELS:
        raise ValueError(f"unknown model kind {kind!r}; choose one of {', '.join(sorted(WINDOW_MODELS))}")
    cls = WINDOW_MODELS[kind]
    return cls(settings if settings is not None else cls.default_settings, seed=seed)


def _torch_generator(seed: int, member: int) -> torch.Generator:
    entropy = np.random.SeedSequence([seed, member]).generate_state(1, dtype=np.uint64)[0]
    return torch.Generator().manual_seed(int(entropy) & 0x7FFF_FFFF_FFFF_FFFF)


def _reinit(module: nn.Module, gen: torch.Generator) -> None:
    """Re-draw every parameter from ``gen``, uniform in ±1/sqrt(n).

    n is a weight's fan-in (inputs × kernel size: ``p[0].numel()`` for a (out, in, ...) weight)
    and a bias's own length. Drawing from an explicit generator makes training depend on the
    seed alone, not on torch's global generator or on how many models were built before.
    """
    with torch.no_grad():
        for p in module.parameters():
            fan_in = p[0].numel() if p.ndim >= 2 else p.shape[0]
            bound = 1.0 / np.sqrt(fan_in)
            p.copy_(torch.rand(p.shape, generator=gen, dtype=p.dtype) * 2 * bound - bound)


def _fit_adam(net: nn.Module, x: torch.Tensor, y: torch.Tensor, settings: TrainSettings) -> nn.Module:
    """Full-batch Adam on the cross-entropy of ``net(x)`` (logits) against class indices ``y``."""
    opt = torch.optim.Adam(net.parameters(), lr=settings.lr, weight_decay=settings.weight_decay)
    loss_fn = nn.CrossEntropyLoss()
    net.train()
    for _ in range(settings.epochs):
        opt.zero_grad()
        loss = loss_fn(net(x), y)
        loss.backward()
        opt.step()
    net.eval()
    return net


class WindowClassifier(ABC):
    """A classifier of whole windows. Subclasses hold torch modules and input scaling.

    Life cycle: ``fit(windows, y, classes)`` then ``predict_proba(windows)``; ``state()`` gives
    plain arrays and JSON-able metadata for :mod:`predictor.modelio`; ``from_state`` rebuilds.
    """

    kind: ClassVar[str] = ""
    default_settings: ClassVar[TrainSettings] = TrainSettings()

    def __init__(self, settings: TrainSettings, seed: int = 0) -> None:
        self.settings = settings
        self.seed = seed
        self.classes: tuple[str, ...] = ()
        self.nets: list[nn.Module] = []
        self.scale: dict[str, np.ndarray] = {}

    # -- the part each kind defines
    @abstractmethod
    def _inputs(self, windows: np.ndarray) -> np.ndarray:
        """Raw windows (n, T, 6) -> unscaled model inputs."""

    @abstractmethod
    def _fit_scale(self, inputs: np.ndarray) -> dict[str, np.ndarray]:
        """Scaling statistics from training inputs."""

    @abstractmethod
    def _apply_scale(self, inputs: np.ndarray) -> np.ndarray:
        """Scaled inputs, ready for the network."""

    @abstractmethod
    def _make_net(self, n_in: int, n_out: int) -> nn.Module:
        """A fresh network (logits out)."""

    def _dtype(self) -> torch.dtype:
        return torch.float32

    # -- shared behaviour
    @property
    def n_in(self) -> int:
        return int(self.scale["mean"].shape[-1])

    def _take_labels(self, windows: np.ndarray, y: np.ndarray, classes: Sequence[str]) -> np.ndarray:
        """Record ``classes`` and return ``y`` (n,) as int64 indices into them, one per window."""
        y = np.asarray(y, dtype=np.int64)
        self.classes = tuple(classes)
        if len(y) != len(windows) or y.min() < 0 or y.max() >= len(self.classes):
            raise ValueError("labels must be indices into classes, one per window")
        return y

    def fit(self, windows: np.ndarray, y: np.ndarray, classes: Sequence[str]) -> WindowClassifier:
        """Train on (n, T, 6) windows with integer labels ``y`` (n,) indexing ``classes``."""
        y = self._take_labels(windows, y, classes)
        inputs = self._inputs(windows)
        self.scale = self._fit_scale(inputs)
        x = torch.as_tensor(self._apply_scale(inputs), dtype=self._dtype())
        target = torch.as_tensor(y)
        self.nets = []
        for member in range(self.settings.members):
            net = self._make_net(self.n_in, len(self.classes)).to(self._dtype())
            _reinit(net, _torch_generator(self.seed, member))
            self.nets.append(_fit_adam(net, x, target, self.settings))
        return self

    def _net_proba(self, x: torch.Tensor) -> torch.Tensor:
        """Softmax of the members' mean logits (a normalised geometric mean of their probabilities)."""
        with torch.no_grad():
            return torch.softmax(torch.stack([net(x) for net in self.nets]).mean(0), dim=-1)

    def predict_proba(self, windows: np.ndarray) -> np.ndarray:
        """(n, T, 6) raw counts -> (n, n_classes) class probabilities (float64)."""
        if not self.nets:
            raise RuntimeError(f"{self.kind} classifier is not trained")
        x = torch.as_tensor(self._apply_scale(self._inputs(windows)), dtype=self._dtype())
        return self._net_proba(x).double().numpy()

    def predict(self, windows: np.ndarray) -> np.ndarray:
        """(n, T, 6) -> (n,) class indices into :attr:`classes`."""
        return self.predict_proba(windows).argmax(axis=1)

    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        """(arrays, metadata): every tensor as a named numpy array, and JSON-able metadata."""
        arrays = {f"scale.{k}": np.asarray(v) for k, v in self.scale.items()}
        for i, net in enumerate(self.nets):
            for name, tensor in net.state_dict().items():
                arrays[f"net{i}.{name}"] = tensor.detach().cpu().numpy()
        return arrays, self._meta()

    def feature_definition(self) -> dict:
        """What the network's inputs are, for the metadata."""
        return {}

    def _meta(self) -> dict:
        """The JSON-able metadata every kind writes beside its arrays."""
        return {
            "kind": self.kind,
            "classes": list(self.classes),
            "settings": {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self.settings).items()},
            "seed": self.seed,
            "n_in": self.n_in,
            "window": WINDOW,
            "channels": list(CHANNELS),
            "features": self.feature_definition(),
        }

    @classmethod
    def _untrained_from(cls, meta: dict) -> WindowClassifier:
        """A classifier with the settings, seed and classes of ``meta`` and no trained arrays yet."""
        settings_raw = dict(meta["settings"])
        settings_raw["hidden"] = tuple(int(h) for h in settings_raw["hidden"])
        model = cls(TrainSettings(**settings_raw), seed=int(meta["seed"]))
        model.classes = tuple(str(c) for c in meta["classes"])
        return model

    @classmethod
    def from_state(cls, arrays: dict[str, np.ndarray], meta: dict) -> WindowClassifier:
        """Rebuild a trained classifier from :meth:`state` output. Raises KeyError/ValueError on mismatch."""
        model = cls._untrained_from(meta)
        model.scale = {k[len("scale.") :]: v for k, v in arrays.items() if k.startswith("scale.")}
        n_in = int(meta["n_in"])
        for key in ("mean", "std"):
            value = arrays[f"scale.{key}"]
            if value.shape != (n_in,) or not np.all(np.isfinite(value)):
                raise ValueError(f"array scale.{key} must hold {n_in} finite values, got shape {value.shape}")
        for i in range(model.settings.members):
            net = model._make_net(n_in, len(model.classes)).to(model._dtype())
            prefix = f"net{i}."
            wanted = net.state_dict()
            loaded = {}
            for name, tensor in wanted.items():
                value = arrays[prefix + name]
                if tuple(value.shape) != tuple(tensor.shape):
                    raise ValueError(f"array {prefix + name} has shape {value.shape}, expected {tuple(tensor.shape)}")
                if not np.all(np.isfinite(value)):
                    raise ValueError(f"array {prefix + name} holds non-finite values")
                loaded[name] = torch.as_tensor(value, dtype=tensor.dtype)
            net.load_state_dict(loaded)
            net.eval()
            model.nets.append(net)
        return model


class _Standardise:
    """Mixin: z-score with training mean and std over all but the last axis."""

    def _fit_scale(self, inputs: np.ndarray) -> dict[str, np.ndarray]:
        axes = tuple(range(inputs.ndim - 1))
        std = inputs.std(axis=axes)
        return {"mean": inputs.mean(axis=axes), "std": np.where(std > 1e-9, std, 1.0)}

    def _apply_scale(self, inputs: np.ndarray) -> np.ndarray:
        return (inputs - self.scale["mean"]) / self.scale["std"]


@register_window_model("features_mlp")
class FeatureMLPClassifier(_Standardise, WindowClassifier):
    """Engineered window features (:func:`window_features`) → standardise → sigmoid MLP."""

    default_settings = TrainSettings(epochs=150, lr=0.01, weight_decay=1e-2, hidden=(16,), members=3)

    def _dtype(self) -> torch.dtype:
        return torch.float64

    def _inputs(self, windows: np.ndarray) -> np.ndarray:
        return window_features(windows)

    def _make_net(self, n_in: int, n_out: int) -> nn.Module:
        return MLP(n_in, list(self.settings.hidden), n_out, dtype=torch.float64)

    def feature_definition(self) -> dict:
        return {"function": "predictor.window.window_features", "names": list(FEATURE_NAMES)}


class _ConvNet(nn.Module):
    """(B, T, 6) → Conv1d(k=3) → ReLU → Conv1d(k=3) → ReLU → [mean, max] over time → Linear."""

    def __init__(self, n_in: int, channels: int, n_out: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv1d(n_in, channels, kernel_size=3, padding=1)
        self.conv2 = nn.Conv1d(channels, channels, kernel_size=3, padding=1)
        self.head = nn.Linear(2 * channels, n_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = torch.relu(self.conv1(x.transpose(1, 2)))
        h = torch.relu(self.conv2(h))
        return self.head(torch.cat([h.mean(dim=2), h.amax(dim=2)], dim=1))


class _SequenceClassifier(_Standardise, WindowClassifier):
    """A network over time on signed-log channels standardised per channel (:func:`sequence_inputs`)."""

    def _inputs(self, windows: np.ndarray) -> np.ndarray:
        return sequence_inputs(windows)

    def feature_definition(self) -> dict:
        return {"function": "predictor.window.sequence_inputs", "names": list(CHANNELS)}


@register_window_model("cnn")
class CNNClassifier(_SequenceClassifier):
    """Small 1-D CNN over time on signed-log channels standardised per channel."""

    default_settings = TrainSettings(epochs=300, lr=0.01, weight_decay=1e-3, hidden=(16,), members=1)

    def _make_net(self, n_in: int, n_out: int) -> nn.Module:
        return _ConvNet(n_in, self.settings.hidden[0], n_out)


class _GRUNet(nn.Module):
    """(B, T, 6) → GRU(hidden) → [mean, max over time of the outputs, last hidden state] → Linear."""

    def __init__(self, n_in: int, hidden: int, n_out: int) -> None:
        super().__init__()
        self.gru = nn.GRU(n_in, hidden, batch_first=True)
        self.head = nn.Linear(3 * hidden, n_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out, h = self.gru(x)
        return self.head(torch.cat([out.mean(dim=1), out.amax(dim=1), h[-1]], dim=1))


@register_window_model("gru")
class GRUClassifier(_SequenceClassifier):
    """One-layer GRU over time on signed-log channels standardised per channel."""

    default_settings = TrainSettings(epochs=200, lr=0.01, weight_decay=1e-2, hidden=(16,), members=1)

    def _make_net(self, n_in: int, n_out: int) -> nn.Module:
        return _GRUNet(n_in, self.settings.hidden[0], n_out)


@register_window_model("sample_mlp")
class SampleMLPClassifier(WindowClassifier):
    """The dissertation's per-sample MLP: 6 values scaled to [-1, 1] by training min/max.

    Trained on every sample of every training window (each labelled with its window's class);
    a window's probabilities are the mean of its samples' softmax outputs.
    """

    default_settings = TrainSettings(epochs=300, lr=0.01, weight_decay=0.0, hidden=(10, 8, 5, 4), members=1)

    def _dtype(self) -> torch.dtype:
        return torch.float64

    def _inputs(self, windows: np.ndarray) -> np.ndarray:
        return np.asarray(windows, dtype=np.float64)

    def _fit_scale(self, inputs: np.ndarray) -> dict[str, np.ndarray]:
        flat = inputs.reshape(-1, inputs.shape[-1])
        low, high = flat.min(0), flat.max(0)
        span = np.where(high > low, high - low, 1.0)
        # Stored as an affine map x*gain + offset (named mean/std like the others: y = (x-mean)/std).
        return {"mean": (high + low) / 2.0, "std": span / 2.0}

    def _apply_scale(self, inputs: np.ndarray) -> np.ndarray:
        return (inputs - self.scale["mean"]) / self.scale["std"]

    def _make_net(self, n_in: int, n_out: int) -> nn.Module:
        return MLP(n_in, list(self.settings.hidden), n_out, dtype=torch.float64)

    def fit(self, windows: np.ndarray, y: np.ndarray, classes: Sequence[str]) -> WindowClassifier:
        windows = np.asarray(windows)
        y = self._take_labels(windows, y, classes)
        inputs = self._inputs(windows)
        self.scale = self._fit_scale(inputs)
        x = torch.as_tensor(self._apply_scale(inputs).reshape(-1, inputs.shape[-1]))
        target = torch.as_tensor(np.repeat(y, windows.shape[1]))
        self.nets = []
        for member in range(self.settings.members):
            net = self._make_net(inputs.shape[-1], len(self.classes))
            _reinit(net, _torch_generator(self.seed, member))
            self.nets.append(_fit_adam(net, x, target, self.settings))
        return self

    def predict_sample_proba(self, samples: np.ndarray) -> np.ndarray:
        """(n, 6) raw counts -> (n, n_classes) per-sample probabilities."""
        x = torch.as_tensor(self._apply_scale(np.asarray(samples, dtype=np.float64)))
        return self._net_proba(x).numpy()

    def predict_proba(self, windows: np.ndarray) -> np.ndarray:
        windows = np.asarray(windows, dtype=np.float64)
        n, t, c = windows.shape
        return self.predict_sample_proba(windows.reshape(n * t, c)).reshape(n, t, -1).mean(axis=1)

    def feature_definition(self) -> dict:
        return {"function": "min/max scaling of one sample to [-1, 1]", "names": list(CHANNELS)}


class _WithoutNetwork:
    """For kinds that fit their own arrays: no input scaling and no torch network."""

    def _fit_scale(self, inputs: np.ndarray) -> dict[str, np.ndarray]:
        return {}

    def _apply_scale(self, inputs: np.ndarray) -> np.ndarray:
        return inputs

    def _make_net(self, n_in: int, n_out: int) -> nn.Module:
        raise NotImplementedError(f"{type(self).__name__} has no torch network")


@register_window_model("features_forest")
class FeatureForestClassifier(_WithoutNetwork, WindowClassifier):
    """A random forest on :func:`window_features`, its trees kept as plain arrays.

    Trained with scikit-learn's ``RandomForestClassifier(n_estimators=hidden[0],
    random_state=seed)``; the fitted trees are copied into flat arrays (split feature,
    threshold, children, leaf class fractions) and predicted with numpy, so a saved forest is
    plain arrays like every other model. ``settings.hidden[0]`` is the number of trees;
    the other settings are unused.
    """

    default_settings = TrainSettings(epochs=1, lr=1.0, weight_decay=0.0, hidden=(200,), members=1)
    trees: ClassVar[type] = RandomForestClassifier
    """The scikit-learn tree ensemble trained (its default settings apart from the tree count)."""

    def _inputs(self, windows: np.ndarray) -> np.ndarray:
        return window_features(windows)

    @property
    def n_in(self) -> int:
        return len(FEATURE_NAMES)

    def fit(self, windows: np.ndarray, y: np.ndarray, classes: Sequence[str]) -> WindowClassifier:
        y = self._take_labels(windows, y, classes)
        forest = self.trees(n_estimators=self.settings.hidden[0], random_state=self.seed, n_jobs=1)
        forest.fit(self._inputs(windows), y)
        k = len(self.classes)
        parts: dict[str, list[np.ndarray]] = {"feature": [], "threshold": [], "left": [], "right": [], "value": []}
        roots, offset = [], 0
        for tree in forest.estimators_:
            t = tree.tree_
            leaf = t.children_left < 0
            value = np.zeros((t.node_count, k))
            value[:, forest.classes_] = t.value[:, 0, :]
            value /= np.maximum(value.sum(axis=1, keepdims=True), 1e-300)
            parts["feature"].append(np.where(leaf, 0, t.feature).astype(np.int64))
            parts["threshold"].append(np.where(leaf, 0.0, t.threshold))
            parts["left"].append(np.where(leaf, np.arange(t.node_count), t.children_left) + offset)
            parts["right"].append(np.where(leaf, np.arange(t.node_count), t.children_right) + offset)
            parts["value"].append(value)
            roots.append(offset)
            offset += t.node_count
        self.scale = {name: np.concatenate(chunks) for name, chunks in parts.items()}
        self.scale["roots"] = np.array(roots, dtype=np.int64)
        self.nets = []
        return self

    def predict_proba(self, windows: np.ndarray) -> np.ndarray:
        if "roots" not in self.scale:
            raise RuntimeError(f"{self.kind} classifier is not trained")
        # scikit-learn compares float32 features with float64 thresholds; do the same.
        x = self._inputs(windows).astype(np.float32).astype(np.float64)
        f, thr, left, right = (self.scale[k] for k in ("feature", "threshold", "left", "right"))
        node = np.broadcast_to(self.scale["roots"], (len(x), len(self.scale["roots"]))).copy()
        rows = np.arange(len(x))[:, None]
        while True:
            nxt = np.where(x[rows, f[node]] <= thr[node], left[node], right[node])
            if np.array_equal(nxt, node):  # every walk sits on a leaf (leaves point to themselves)
                break
            node = nxt
        return self.scale["value"][node].mean(axis=1)

    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        arrays = {f"scale.{k}": v for k, v in self.scale.items()}
        return arrays, self._meta()

    @classmethod
    def from_state(cls, arrays: dict[str, np.ndarray], meta: dict) -> WindowClassifier:
        model = cls._untrained_from(meta)
        names = ("feature", "threshold", "left", "right", "value", "roots")
        model.scale = {k: arrays[f"scale.{k}"] for k in names}
        n_nodes = len(model.scale["feature"])
        if any(len(model.scale[k]) != n_nodes for k in ("threshold", "left", "right", "value")):
            raise ValueError("tree arrays differ in length")
        if model.scale["value"].shape[1:] != (len(model.classes),):
            raise ValueError(f"leaf values have shape {model.scale['value'].shape}, expected (nodes, {len(model.classes)})")
        for k in ("left", "right", "roots"):
            if model.scale[k].size and (model.scale[k].min() < 0 or model.scale[k].max() >= n_nodes):
                raise ValueError(f"tree array {k!r} points outside the {n_nodes} nodes")
        if model.scale["feature"].size and (model.scale["feature"].min() < 0 or model.scale["feature"].max() >= model.n_in):
            raise ValueError("tree split features outside the feature range")
        return model

    def feature_definition(self) -> dict:
        return {"function": "predictor.window.window_features", "names": list(FEATURE_NAMES)}


@register_window_model("features_extra_trees")
class FeatureExtraTreesClassifier(FeatureForestClassifier):
    """Extremely randomised trees (scikit-learn's ``ExtraTreesClassifier``: random split thresholds,
    no bootstrap) on :func:`window_features`, kept and walked as plain arrays like ``features_forest``."""

    trees = ExtraTreesClassifier


RIDGE_ALPHAS = np.logspace(-3, 3, 10)
"""Ridge penalties tried by leave-one-out in :class:`RocketClassifier` (the published choice)."""

_ROCKET_ARRAYS = ("dilations", "features_per_dilation", "channel_counts", "channel_indices", "biases")


class RocketClassifier(_WithoutNetwork, WindowClassifier):
    """A random-convolution transform (:mod:`predictor.rocket`) → divide by std → ridge classifier.

    As in the published MiniRocket/MultiRocket classifiers: every feature is divided by its
    training standard deviation (no centring; the ridge fits an intercept) and scikit-learn's
    ``RidgeClassifierCV(alphas=logspace(-3, 3, 10))`` picks its penalty by efficient
    leave-one-out on the training set. ``settings.hidden[0]`` is the transform's feature budget
    (10 000 for MiniRocket, 50 000 for MultiRocket); the other settings are unused. The
    transform's random draws come from ``numpy.random.default_rng(seed)``.

    Probabilities are the softmax of the ridge decision values (one per class, about +1 for the
    class and -1 for the others on the training set): they rank classes, they are not
    calibrated. A class absent from a training set gets a zero weight row and intercept -1.
    """

    representations: ClassVar[tuple[str, ...]] = ("raw",)
    poolings: ClassVar[int] = 1

    def _inputs(self, windows: np.ndarray) -> np.ndarray:
        x = np.asarray(windows, dtype=np.float64)
        if x.ndim != 3 or x.shape[2] != len(CHANNELS):
            raise ValueError(f"windows must be (n, T, 6), got {x.shape}")
        return x


    @staticmethod
    def _represent(x: np.ndarray, representation: str) -> np.ndarray:
        """(n, T, 6) -> the series a transform sees: itself, or its first difference (n, T-1, 6)."""
        return x if representation == "raw" else np.diff(x, axis=1)

    def _pairs_per_representation(self) -> int:
        return self.settings.hidden[0] // (len(self.representations) * self.poolings)

    def transform(self, windows: np.ndarray) -> np.ndarray:
        """(n, T, 6) raw counts -> (n, n_features) rocket features (before the std scaling)."""
        if not self.params:
            raise RuntimeError(f"{self.kind} classifier is not trained")
        x = self._inputs(windows)
        return np.concatenate(
            [rocket_transform(self._represent(x, r), p) for r, p in zip(self.representations, self.params)], axis=1
        )

    @property
    def n_in(self) -> int:
        return len(CHANNELS)

    def fit(self, windows: np.ndarray, y: np.ndarray, classes: Sequence[str]) -> WindowClassifier:
        y = self._take_labels(windows, y, classes)
        x = self._inputs(windows)
        rng = np.random.default_rng(self.seed)
        self.params = [
            fit_rocket(self._represent(x, r), rng, n_features=self._pairs_per_representation(), poolings=self.poolings)
            for r in self.representations
        ]
        features = self.transform(x)
        std = features.std(axis=0)
        std = np.where(std > 1e-12, std, 1.0)
        ridge = RidgeClassifierCV(alphas=RIDGE_ALPHAS).fit(features / std, y)
        k = len(self.classes)
        coef = np.zeros((k, features.shape[1]))
        intercept = np.full(k, -1.0)
        if len(ridge.classes_) == 2:  # scikit-learn keeps one row: positive means classes_[1]
            row, bias = np.ravel(ridge.coef_), float(np.ravel(ridge.intercept_)[0])
            coef[ridge.classes_] = np.stack([-row, row])
            intercept[ridge.classes_] = [-bias, bias]
        else:
            coef[ridge.classes_] = ridge.coef_
            intercept[ridge.classes_] = ridge.intercept_
        self.scale = {"std": std, "coef": coef, "intercept": intercept, "alpha": np.array([ridge.alpha_])}
        self.nets = []
        return self

    def decision_function(self, windows: np.ndarray) -> np.ndarray:
        """(n, T, 6) -> (n, n_classes) ridge decision values."""
        return (self.transform(windows) / self.scale["std"]) @ self.scale["coef"].T + self.scale["intercept"]

    def predict_proba(self, windows: np.ndarray) -> np.ndarray:
        d = self.decision_function(windows)
        e = np.exp(d - d.max(axis=1, keepdims=True))
        return e / e.sum(axis=1, keepdims=True)

    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        arrays = {f"scale.{k}": v for k, v in self.scale.items()}
        for i, p in enumerate(self.params):
            for name in _ROCKET_ARRAYS:
                arrays[f"rocket{i}.{name}"] = getattr(p, name)
        return arrays, self._meta()

    @classmethod
    def from_state(cls, arrays: dict[str, np.ndarray], meta: dict) -> WindowClassifier:
        model = cls._untrained_from(meta)
        model.params = []
        for i in range(len(cls.representations)):
            raw = {name: arrays[f"rocket{i}.{name}"] for name in _ROCKET_ARRAYS}
            for name in _ROCKET_ARRAYS[:-1]:
                if raw[name].dtype.kind not in "iu":
                    raise ValueError(f"array rocket{i}.{name} must hold integers, got {raw[name].dtype}")
                raw[name] = raw[name].astype(np.int64)
            params = RocketParameters(**raw, poolings=cls.poolings)
            try:
                params.check(len(CHANNELS))
            except ValueError as exc:
                raise ValueError(f"rocket{i}: {exc}") from None
            model.params.append(params)
        model.scale = {k: arrays[f"scale.{k}"] for k in ("std", "coef", "intercept", "alpha")}
        n_features = sum(p.n_features for p in model.params)
        expected = {"std": (n_features,), "coef": (len(model.classes), n_features), "intercept": (len(model.classes),)}
        for key, shape in expected.items():
            value = model.scale[key]
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ValueError(f"array scale.{key} must hold {shape} finite values, got shape {value.shape}")
        if np.any(model.scale["std"] <= 0):
            raise ValueError("array scale.std must be positive")
        return model

    def __init__(self, settings: TrainSettings, seed: int = 0) -> None:
        super().__init__(settings, seed)
        self.params: list[RocketParameters] = []

    def feature_definition(self) -> dict:
        return {
            "function": "predictor.rocket.rocket_transform",
            "representations": list(self.representations),
            "poolings": self.poolings,
        }


@register_window_model("minirocket")
class MiniRocketClassifier(RocketClassifier):
    """MiniRocket (Dempster et al. 2021) on the raw counts, PPV pooling, 10 000 features."""

    default_settings = TrainSettings(epochs=1, lr=1.0, weight_decay=0.0, hidden=(10_000,), members=1)


@register_window_model("multirocket")
class MultiRocketClassifier(RocketClassifier):
    """MultiRocket (Tan et al. 2022): raw counts and their first difference, 4 poolings, 50 000 features."""

    default_settings = TrainSettings(epochs=1, lr=1.0, weight_decay=0.0, hidden=(50_000,), members=1)
    representations = ("raw", "diff")
    poolings = 4


@dataclass
class EnsembleClassifier:
    """Mean of the class probabilities of several trained window classifiers (same classes)."""

    members: list[WindowClassifier] = field(default_factory=list)
    kind: ClassVar[str] = "ensemble"

    @classmethod
    def of(cls, kinds: Sequence[str] = ("features_mlp", "features_forest"), seed: int = 0) -> EnsembleClassifier:
        """Untrained members of the given kinds, each with its default settings."""
        return cls([build(k, seed=seed) for k in kinds])

    @property
    def classes(self) -> tuple[str, ...]:
        return self.members[0].classes

    def fit(self, windows: np.ndarray, y: np.ndarray, classes: Sequence[str]) -> EnsembleClassifier:
        for member in self.members:
            member.fit(windows, y, classes)
        return self

    def predict_proba(self, windows: np.ndarray) -> np.ndarray:
        return np.mean([m.predict_proba(windows) for m in self.members], axis=0)

    def predict(self, windows: np.ndarray) -> np.ndarray:
        return self.predict_proba(windows).argmax(axis=1)


ENSEMBLES: dict[str, tuple[str, ...]] = {
    "ensemble": ("features_mlp", "features_forest"),
    "rocket_forest": ("features_forest", "multirocket"),
    "rocket_extra_trees": ("features_extra_trees", "multirocket"),
}
"""Named mean-of-probabilities ensembles: name -> member kinds (see docs/window_models.md)."""
