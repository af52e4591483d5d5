"""Inference without torch on the hot path: trained classifiers exported to numpy forward passes.

Two exported paths:

* :class:`FastSampleMLP` — the per-sample classifier (``sample_mlp``): one 6-value F/T sample
  (raw counts) → class.
* :class:`FastWindowMLP` — the whole-window classifier (``features_mlp``): one 15×6 window (raw
  counts) → engineered features computed in about twenty numpy calls → class.

How the forward pass is made cheap (each numpy call on arrays this small costs 1–2 µs, so the
number of calls is what matters):

* the input scaling is folded into the first layer;
* each logistic sigmoid is rewritten ``σ(z) = (1 + tanh(z/2)) / 2``, the halving and the affine
  part folded into the weights, so a hidden layer is ``tanh(x @ W)``;
* biases ride on a constant unit: the input carries a trailing 1, and every hidden layer has one
  extra unit whose pre-activation is 40, so ``tanh`` keeps it at exactly 1.0 for the next layer;
* several copies of a network (averaged in logit space) are stacked into one wider network:
  first-layer weights side by side, deeper layers block-diagonal, and the output layer sums the
  copies' logits (divided by their number) in the same ``dot``.

Each hidden layer is then one ``dot`` and one in-place ``tanh``. The numpy result equals the
torch forward to ~1e-12 (float64). The objects keep scratch buffers: one instance per thread.
"""

from __future__ import annotations

import numpy as np
from torch import nn

from predictor.datasets import CHANNELS, WINDOW
from predictor.models import MLP
from predictor.window import FEATURE_NAMES, FeatureMLPClassifier, SampleMLPClassifier, WindowClassifier

__all__ = ["FastSampleMLP", "FastWindowMLP", "export", "fast_feature_layout", "stack_mlps", "window_features_fast"]

_ONE = 40.0
"""Pre-activation of the constant unit: tanh(40) == 1.0 exactly in float64."""


def _block_diag(blocks: list[np.ndarray]) -> np.ndarray:
    out = np.zeros((sum(b.shape[0] for b in blocks), sum(b.shape[1] for b in blocks)))
    r = c = 0
    for block in blocks:
        out[r : r + block.shape[0], c : c + block.shape[1]] = block
        r, c = r + block.shape[0], c + block.shape[1]
    return out


def _mlp_weights(net: nn.Module) -> list[tuple[np.ndarray, np.ndarray]]:
    """[(W (in, out), b (out,))] of a ``predictor.models.MLP`` with linear output."""
    if not isinstance(net, MLP) or net.output != "linear":
        raise TypeError(f"expected a predictor.models.MLP with linear output, got {type(net).__name__}")
    return [(layer.weight.detach().double().numpy().T.copy(), layer.bias.detach().double().numpy().copy()) for layer in net.layers]


def stack_mlps(
    nets: list[nn.Module], mean: np.ndarray, std: np.ndarray, order: np.ndarray | None = None
) -> list[np.ndarray]:
    """Augmented weight matrices of the copies' stacked MLPs, input scaling ``(x - mean)/std`` folded in.

    Returns one (n_in + 1, n_out + 1) matrix per hidden layer (input's last entry is the constant
    1; output's last unit is the constant again after tanh) and one (n_in + 1, k) output matrix
    giving the copies' mean logits. The hidden matrices compute ``u = tanh(z/2)`` with
    ``σ(z) = (1 + u)/2``. ``order`` (optional) permutes the inputs: input ``j`` of the exported
    pass is the nets' input ``order[j]``; ``mean`` and ``std`` are then given in the exported order.
    """
    per_member = [_mlp_weights(net) for net in nets]
    depth = len(per_member[0])
    if any(len(m) != depth for m in per_member):
        raise ValueError("copies must have the same depth")
    matrices = []
    for i in range(depth):
        ws, bs = [m[i][0] for m in per_member], [m[i][1] for m in per_member]
        last = i == depth - 1
        if last:
            w = np.concatenate(ws, axis=0) / len(ws)  # sums the copies' logits, divided by their number
            b = np.mean(bs, axis=0)
        else:
            w = np.concatenate(ws, axis=1) if i == 0 else _block_diag(ws)
            b = np.concatenate(bs)
        if i == 0:
            if order is not None:
                w = w[order]
            w_eff, b_eff = w / std[:, None], b - (mean / std) @ w
        else:  # the previous layer passed u with h = (1 + u)/2
            w_eff, b_eff = w / 2.0, b + 0.5 * w.sum(axis=0)
        if last:
            matrices.append(np.ascontiguousarray(np.vstack([w_eff, b_eff])))
        else:
            w_eff, b_eff = w_eff / 2.0, b_eff / 2.0
            aug = np.zeros((w_eff.shape[0] + 1, w_eff.shape[1] + 1))
            aug[:-1, :-1] = w_eff
            aug[-1, :-1] = b_eff
            aug[-1, -1] = _ONE
            matrices.append(aug)
    return matrices


class _Forward:
    """Preallocated forward pass through :func:`stack_mlps` matrices."""

    def __init__(self, matrices: list[np.ndarray]) -> None:
        self.hidden = matrices[:-1]
        self.out = matrices[-1]
        self.pairs = tuple((m, np.empty(m.shape[1])) for m in self.hidden)  # (weights, scratch output)
        self.x = np.empty(matrices[0].shape[0])
        self.x[-1] = 1.0

    def logits(self, x_aug: np.ndarray, _dot=np.dot, _tanh=np.tanh) -> np.ndarray:
        """(n_in + 1,) input ending in 1.0 -> (k,) mean logits (a fresh array)."""
        for w, buf in self.pairs:
            x_aug = _tanh(_dot(x_aug, w, out=buf), out=buf)
        return _dot(x_aug, self.out)

    def logits_batch(self, x: np.ndarray) -> np.ndarray:
        """(n, n_in) -> (n, k), for checks and batch use."""
        h = np.concatenate([x, np.ones((len(x), 1))], axis=1)
        for w in self.hidden:
            h = np.tanh(h @ w)
        return h @ self.out


def _softmax(z: np.ndarray) -> np.ndarray:
    z = np.exp(z - z.max(axis=-1, keepdims=True))
    return z / z.sum(axis=-1, keepdims=True)


class FastSampleMLP:
    """Numpy forward pass of a trained ``sample_mlp``: raw 6-value samples → classes."""

    def __init__(self, model: SampleMLPClassifier) -> None:
        self.classes = model.classes
        self.forward = _Forward(stack_mlps(model.nets, model.input_center, model.input_scale))
        self._hot = (self.forward.x, self.forward.pairs, self.forward.out)

    def predict_one(self, sample: np.ndarray) -> int:
        """Class index of one (6,) sample of raw counts: the hot path (no call but numpy's)."""
        x, pairs, out = self._hot
        x[:-1] = sample
        for w, buf in pairs:
            x = np.tanh(np.dot(x, w, out=buf), out=buf)
        return int(np.dot(x, out).argmax())

    def predict_proba(self, samples: np.ndarray) -> np.ndarray:
        """(n, 6) raw counts -> (n, k) probabilities."""
        return _softmax(self.forward.logits_batch(np.asarray(samples, dtype=np.float64)))

    def predict_window(self, window: np.ndarray) -> int:
        """Class index of one (T, 6) window: the mean of its samples' probabilities, as the model does."""
        return int(self.predict_proba(window).mean(axis=0).argmax())


def _feature_plan(t: int) -> np.ndarray:
    """(7, T) weights of linear statistics over time.

    Rows: mean, first, last, slope (least squares, per sample), last, last − first, and
    mean of the last third − mean of the first third.
    """
    idx = np.arange(t, dtype=np.float64)
    centred = idx - idx.mean()
    third = max(1, t // 3)
    rows = np.zeros((7, t))
    rows[0] = 1.0 / t
    rows[1, 0] = 1.0
    rows[2, -1] = 1.0
    rows[3] = centred / np.dot(centred, centred)
    rows[4, -1] = 1.0
    rows[5, -1], rows[5, 0] = 1.0, -1.0
    rows[6, :third] = -1.0 / third
    rows[6, -third:] = 1.0 / third
    return rows


_GROUP = np.repeat(np.eye(2), 3, axis=0)
"""(6, 2): sums Fx², Fy², Fz² and Tx², Ty², Tz² into |F|², |T|²."""

_SHAPE_NAMES = ("peak_at", "last_vs_peak", "last_minus_first", "late_minus_early")


def _fast_names() -> list[str]:
    """Feature names in the order :func:`window_features_fast` produces them."""
    per = lambda stat: [f"{stat}_{c}" for c in CHANNELS]  # noqa: E731
    names = per("mean") + per("std") + per("rms") + per("min") + per("max") + per("first") + per("last") + per("slope")
    names += [f"peak_at_{m}" for m in ("force", "torque")]
    names += [f"{s}_{m}" for s in _SHAPE_NAMES[1:] for m in ("force", "torque")]
    return names


def fast_feature_layout(t: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """How :func:`window_features_fast` relates to :func:`predictor.window.window_features`.

    Returns (order, gain, offset), each (56,): fast feature ``j`` equals
    ``(window_features[order[j]] - offset[j]) / gain[j]``. The fast path reorders the columns
    and leaves out two affine steps (dividing the peak index by T − 1, subtracting 1 from
    last/peak) that the exported first layer absorbs.
    """
    names = list(FEATURE_NAMES)
    fast_names = _fast_names()
    order = np.array([names.index(n) for n in fast_names])
    gain = np.ones(56)
    offset = np.zeros(56)
    for j, n in enumerate(fast_names):
        if n.startswith("peak_at_"):
            gain[j] = 1.0 / (t - 1)
        elif n.startswith("last_vs_peak_"):
            offset[j] = -1.0
    return order, gain, offset


def window_features_fast(window: np.ndarray, plan: np.ndarray) -> np.ndarray:
    """Features of ONE (T, 6) window of raw counts in few numpy calls, followed by a 1.0.

    Returns (57,): the 56 features of :func:`predictor.window.window_features` in the order
    and affine form of :func:`fast_feature_layout`, then the constant 1.0 of the forward pass.
    ``plan`` is ``_feature_plan(T)``.
    """
    sq = window * window
    mag = np.sqrt(np.dot(sq, _GROUP))  # (T, 2): |F|, |T|
    cols = np.concatenate((window, sq, mag), axis=1)  # (T, 14)
    ordered = np.sort(cols, axis=0)  # first row: minima, last row: maxima
    # Every linear statistic of every column, the minima and maxima, and a 1.0, gathered at once
    # into [48 stats, 2 peak positions, 6 shape numerators, 1.0, 2 peaks]; see _GATHER.
    x = np.concatenate((np.dot(plan, cols).ravel(), ordered[0], ordered[-1], _UNIT)).take(_GATHER)
    x[48:50] = mag.argmax(axis=0)
    peak = x[57:]
    peak += 1.0  # +1 count keeps an all-zero window finite
    shape = x[50:56].reshape(3, 2)  # last, last - first, late - early of |F|, |T|
    shape /= peak
    np.subtract(x[6:12], np.square(x[:6]), out=x[6:12])  # mean square - mean² = variance
    stats = x[:48]
    magnitude = np.abs(stats)
    np.sqrt(magnitude[6:18], out=magnitude[6:18])  # variance, mean square -> std, rms
    np.log1p(magnitude, out=magnitude)
    np.copysign(magnitude, stats, out=stats)  # a variance rounded below zero gives -log1p(sqrt|v|) ~ -1e-6
    x = x[:57]
    return x


_UNIT = np.ones(1)


def _gather_index() -> np.ndarray:
    """Where each entry of the fast feature vector comes from in the gathered source.

    Source: ``[(plan @ cols).ravel() (7 × 14), column minima (14), column maxima (14), 1.0]``
    with cols = [x (6) | x² (6) | |F|, |T| (2)]; plan rows as :func:`_feature_plan`.
    """
    c = np.arange(6)
    lin = lambda row, col: row * 14 + col  # noqa: E731
    minima, maxima, unit = 98, 112, 126
    return np.concatenate([
        lin(0, c), lin(0, 6 + c), lin(0, 6 + c),  # mean; mean square (-> std, then rms)
        minima + c, maxima + c, lin(1, c), lin(2, c), lin(3, c),  # min, max, first, last, slope
        [unit, unit],  # peak positions, written after the gather
        [lin(4, 12), lin(4, 13), lin(5, 12), lin(5, 13), lin(6, 12), lin(6, 13)],  # shape numerators
        [unit],
        [maxima + 12, maxima + 13],  # peaks of |F|, |T|
    ])


_GATHER = _gather_index()


class FastWindowMLP:
    """Numpy forward pass of a trained ``features_mlp``: one raw (T, 6) window → class."""

    def __init__(self, model: FeatureMLPClassifier, window: int = WINDOW) -> None:
        self.classes = model.classes
        self.plan = _feature_plan(window)
        order, gain, offset = fast_feature_layout(window)
        mean = (model.input_center[order] - offset) / gain
        std = model.input_scale[order] / gain
        self.forward = _Forward(stack_mlps(model.nets, mean, std, order=order))

    def predict_one(self, window: np.ndarray) -> int:
        """Class index of one (T, 6) float64 window of raw counts: the hot path."""
        x = window_features_fast(window, self.plan)
        for w, buf in self.forward.pairs:
            x = np.tanh(np.dot(x, w, out=buf), out=buf)
        return int(np.dot(x, self.forward.out).argmax())

    def predict_proba(self, windows: np.ndarray) -> np.ndarray:
        """(n, T, 6) raw counts -> (n, k) probabilities, one window at a time."""
        windows = np.asarray(windows, dtype=np.float64)
        return np.stack([_softmax(self.forward.logits(window_features_fast(w, self.plan))) for w in windows])


def export(model: WindowClassifier) -> FastSampleMLP | FastWindowMLP:
    """The numpy forward pass of a trained ``sample_mlp`` or ``features_mlp``."""
    if isinstance(model, SampleMLPClassifier):
        return FastSampleMLP(model)
    if isinstance(model, FeatureMLPClassifier):
        return FastWindowMLP(model, window=15)
    raise TypeError(f"no numpy forward pass for model kind {getattr(model, 'kind', type(model).__name__)!r}")
