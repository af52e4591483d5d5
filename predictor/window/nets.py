"""Window classifiers that are torch networks: ``features_mlp``, ``cnn``, ``gru``, ``sample_mlp``.

Each is: inputs computed from the raw windows → affine scaling ``(x - input_center) / input_scale``
fitted on the training set → a few independently initialised copies of a network whose logits are
averaged. Training is full-batch Adam on the cross-entropy, on CPU, deterministic for a given
seed: every copy's parameters are drawn from a torch generator seeded from
``numpy.random.SeedSequence([seed, copy])`` (no global seed is relied on).

State arrays: ``input_center`` and ``input_scale`` (n_in,), and ``net<i>.<parameter>`` for copy i
(torch ``state_dict`` names, e.g. ``net0.layers.0.weight``).
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Mapping, Sequence
from typing import ClassVar

import numpy as np
import torch
from pydantic import Field, NonNegativeFloat, PositiveFloat, PositiveInt
from torch import nn

from common.config import Strict
from predictor.datasets import CHANNELS
from predictor.models import MLP
from predictor.window.base import StateArrays, StateError, WindowModel, register_window_model
from predictor.window.features import FEATURE_NAMES, check_windows, sequence_inputs, window_features

__all__ = ["CNNClassifier", "FeatureMLPClassifier", "GRUClassifier", "NetClassifier", "NetSettings", "SampleMLPClassifier"]


class NetSettings(Strict):
    """Hyper-parameters of a network kind, fixed a priori (not tuned on any test fold)."""

    hidden: tuple[PositiveInt, ...] = Field(default=(32,), min_length=1)
    """Hidden-layer sizes (MLPs), or the one channel count (CNN) or unit count (GRU)."""
    epochs: PositiveInt = 300
    """Full-batch Adam steps."""
    lr: PositiveFloat = 0.01
    """Adam learning rate."""
    weight_decay: NonNegativeFloat = 1e-3
    """L2 penalty on all parameters (Adam's ``weight_decay``)."""
    copies: PositiveInt = 1
    """Independently initialised copies of the network whose logits are averaged."""


def _torch_generator(seed: int, copy: int) -> torch.Generator:
    entropy = np.random.SeedSequence([seed, copy]).generate_state(1, dtype=np.uint64)[0]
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


def _fit_adam(net: nn.Module, x: torch.Tensor, y: torch.Tensor, settings: NetSettings) -> nn.Module:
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


class NetClassifier(WindowModel):
    """Scaled inputs → copies of a torch network (logits out), their mean logits → softmax.

    Subclasses define :meth:`inputs`, :meth:`make_net` and :meth:`feature_definition`, and may
    change the scaling (:meth:`fit_scaling`) and what one training example is
    (:meth:`training_set`).

    Attributes:
        nets: the trained copies, in eval mode.
        input_center, input_scale: (n_in,) the scaling, fitted on the training inputs.
    """

    settings_type = NetSettings
    default_settings: ClassVar[NetSettings] = NetSettings()
    dtype: ClassVar[torch.dtype] = torch.float32
    """Parameter and input dtype of the network."""

    def __init__(self, settings: NetSettings | None = None, seed: int = 0) -> None:
        super().__init__(settings, seed)
        self.nets: list[nn.Module] = []
        self.input_center = np.zeros(0)
        self.input_scale = np.zeros(0)

    @abstractmethod
    def inputs(self, windows: np.ndarray) -> np.ndarray:
        """(n, T, 6) raw counts -> unscaled float64 inputs whose last axis has n_in entries."""

    @abstractmethod
    def make_net(self, n_in: int, n_out: int) -> nn.Module:
        """A fresh network: (batch, ..., n_in) scaled inputs -> (batch, n_out) logits."""

    @abstractmethod
    def feature_definition(self) -> dict:
        """What the inputs are, for the metadata."""

    def fit_scaling(self, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(center, scale), each (n_in,): the mean and std over all but the last axis (std floored to 1)."""
        axes = tuple(range(inputs.ndim - 1))
        std = inputs.std(axis=axes)
        return inputs.mean(axis=axes), np.where(std > 1e-9, std, 1.0)

    def scaled(self, inputs: np.ndarray) -> np.ndarray:
        """``(inputs - input_center) / input_scale``."""
        return (inputs - self.input_center) / self.input_scale

    def training_set(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The network's training examples from scaled inputs (n, ..., n_in) and labels (n,): one per window."""
        return x, y

    @property
    def n_in(self) -> int:
        """Size of the last input axis."""
        return int(self.input_center.shape[-1])

    def fit(self, windows: np.ndarray, y: np.ndarray, classes: Sequence[str]) -> NetClassifier:
        y = self._take_labels(windows, y, classes)
        inputs = self.inputs(windows)
        self.input_center, self.input_scale = self.fit_scaling(inputs)
        x, y = self.training_set(self.scaled(inputs), y)
        x, target = torch.as_tensor(x, dtype=self.dtype), torch.as_tensor(y)
        self.nets = []
        for copy in range(self.settings.copies):
            net = self.make_net(self.n_in, len(self.classes)).to(self.dtype)
            _reinit(net, _torch_generator(self.seed, copy))
            self.nets.append(_fit_adam(net, x, target, self.settings))
        return self

    def net_proba(self, x: np.ndarray) -> np.ndarray:
        """Scaled inputs (batch, ..., n_in) -> (batch, k) float64 softmax of the copies' mean logits
        (a normalised geometric mean of their probabilities)."""
        self._check_trained()
        with torch.no_grad():
            x = torch.as_tensor(x, dtype=self.dtype)
            logits = torch.stack([net(x) for net in self.nets]).mean(0)
            return torch.softmax(logits, dim=-1).double().numpy()

    def _check_trained(self) -> None:
        if not self.nets:
            raise RuntimeError(f"{self.kind} classifier is not trained")

    def predict_proba(self, windows: np.ndarray) -> np.ndarray:
        self._check_trained()
        return self.net_proba(self.scaled(self.inputs(windows)))

    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        self._check_trained()
        arrays = {"input_center": np.asarray(self.input_center), "input_scale": np.asarray(self.input_scale)}
        for i, net in enumerate(self.nets):
            for name, tensor in net.state_dict().items():
                arrays[f"net{i}.{name}"] = tensor.detach().cpu().numpy()
        return arrays, self._meta(self.n_in, self.feature_definition())

    @classmethod
    def from_state(cls, arrays: Mapping[str, np.ndarray], meta: Mapping) -> NetClassifier:
        model = cls._untrained_from(meta)
        try:
            n_in = int(meta["n_in"])
        except (KeyError, TypeError, ValueError):
            raise StateError(f"metadata of a {cls.kind} model lacks a valid n_in") from None
        named = StateArrays(arrays, cls.kind)
        model.input_center = named.take("input_center", (n_in,))
        model.input_scale = named.take("input_scale", (n_in,))
        if np.any(model.input_scale <= 0):
            raise StateError("array 'input_scale' must be positive")
        for i in range(model.settings.copies):
            net = model.make_net(n_in, len(model.classes)).to(cls.dtype)
            loaded = {}
            for name, tensor in net.state_dict().items():
                value = named.take(f"net{i}.{name}", tuple(tensor.shape))
                loaded[name] = torch.as_tensor(value, dtype=tensor.dtype)
            net.load_state_dict(loaded)
            net.eval()
            model.nets.append(net)
        named.done()
        return model


@register_window_model("features_mlp")
class FeatureMLPClassifier(NetClassifier):
    """Engineered window features (:func:`window_features`, n_in = 56) → standardise → sigmoid MLP."""

    default_settings = NetSettings(epochs=150, lr=0.01, weight_decay=1e-2, hidden=(16,), copies=3)
    dtype = torch.float64

    def inputs(self, windows: np.ndarray) -> np.ndarray:
        return window_features(windows)

    def make_net(self, n_in: int, n_out: int) -> nn.Module:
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


class _GRUNet(nn.Module):
    """(B, T, 6) → GRU(hidden) → [mean, max over time of the outputs, last hidden state] → Linear."""

    def __init__(self, n_in: int, hidden: int, n_out: int) -> None:
        super().__init__()
        self.gru = nn.GRU(n_in, hidden, batch_first=True)
        self.head = nn.Linear(3 * hidden, n_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out, h = self.gru(x)
        return self.head(torch.cat([out.mean(dim=1), out.amax(dim=1), h[-1]], dim=1))


class _SequenceClassifier(NetClassifier):
    """A network over time on signed-log channels (:func:`sequence_inputs`, n_in = 6) standardised
    per channel; ``settings.hidden`` is its one width."""

    def __init__(self, settings: NetSettings | None = None, seed: int = 0) -> None:
        super().__init__(settings, seed)
        if len(self.settings.hidden) != 1:
            raise ValueError(f"{self.kind} takes one hidden size, got {list(self.settings.hidden)}")

    def inputs(self, windows: np.ndarray) -> np.ndarray:
        return sequence_inputs(windows)

    def feature_definition(self) -> dict:
        return {"function": "predictor.window.sequence_inputs", "names": list(CHANNELS)}


@register_window_model("cnn")
class CNNClassifier(_SequenceClassifier):
    """Small 1-D CNN over time (``hidden[0]`` channels) on signed-log channels standardised per channel."""

    default_settings = NetSettings(epochs=300, lr=0.01, weight_decay=1e-3, hidden=(16,), copies=1)

    def make_net(self, n_in: int, n_out: int) -> nn.Module:
        return _ConvNet(n_in, self.settings.hidden[0], n_out)


@register_window_model("gru")
class GRUClassifier(_SequenceClassifier):
    """One-layer GRU over time (``hidden[0]`` units) on signed-log channels standardised per channel."""

    default_settings = NetSettings(epochs=200, lr=0.01, weight_decay=1e-2, hidden=(16,), copies=1)

    def make_net(self, n_in: int, n_out: int) -> nn.Module:
        return _GRUNet(n_in, self.settings.hidden[0], n_out)


@register_window_model("sample_mlp")
class SampleMLPClassifier(NetClassifier):
    """The dissertation's per-sample MLP: one sample's 6 raw counts (n_in = 6) scaled to [-1, 1]
    by the training min and max, then a sigmoid MLP.

    Trained on every sample of every training window (each labelled with its window's class);
    a window's probabilities are the mean of its samples' probabilities.
    """

    default_settings = NetSettings(epochs=300, lr=0.01, weight_decay=0.0, hidden=(10, 8, 5, 4), copies=1)
    dtype = torch.float64

    def inputs(self, windows: np.ndarray) -> np.ndarray:
        return check_windows(windows)

    def fit_scaling(self, inputs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(center, scale): the mid-range and half-range of every channel over all training samples."""
        flat = inputs.reshape(-1, inputs.shape[-1])
        low, high = flat.min(0), flat.max(0)
        span = np.where(high > low, high - low, 1.0)
        return (high + low) / 2.0, span / 2.0

    def training_set(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every sample, (n·T, 6), each labelled with its window's class."""
        return x.reshape(-1, x.shape[-1]), np.repeat(y, x.shape[1])

    def make_net(self, n_in: int, n_out: int) -> nn.Module:
        return MLP(n_in, list(self.settings.hidden), n_out, dtype=torch.float64)

    def predict_sample_proba(self, samples: np.ndarray) -> np.ndarray:
        """(n, 6) raw counts -> (n, k) per-sample probabilities."""
        self._check_trained()
        return self.net_proba(self.scaled(np.asarray(samples, dtype=np.float64)))

    def predict_proba(self, windows: np.ndarray) -> np.ndarray:
        x = self.inputs(windows)
        n, t, c = x.shape
        return self.predict_sample_proba(x.reshape(n * t, c)).reshape(n, t, -1).mean(axis=1)

    def feature_definition(self) -> dict:
        return {"function": "min/max scaling of one sample to [-1, 1]", "names": list(CHANNELS)}
