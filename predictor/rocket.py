"""MiniRocket and MultiRocket random-convolution transforms for multivariate windows, in numpy.

MiniRocket (Dempster, Schmidt & Webb, "MiniRocket: a very fast (almost) deterministic transform
for time series classification", KDD 2021) convolves a series with 84 fixed kernels of length 9
(weights -1 everywhere except 2 at three of the nine positions: every choice of 3 positions out
of 9), at a set of dilations, and summarises each convolution output by its proportion of values
above a bias (PPV). The biases are quantiles of the convolution output of one randomly chosen
training example. For multivariate input each (dilation, kernel) pair sums its convolution over a
random subset of the channels. Everything here follows the published multivariate algorithm and
its defaults (10 000 features, at most 32 dilations per kernel, quantiles from the low-discrepancy
sequence i·φ mod 1, padding on every other (dilation, kernel) pair) with one change: random draws
come from an explicit ``numpy.random.Generator`` instead of numpy's global state.

For a 15-sample window the rules give one dilation (1), 119 biases per kernel and 84 · 119 = 9996
features; the padded convolution has 15 outputs, the unpadded one 15 - 8 = 7.

MultiRocket (Tan, Dempster, Bergmeir & Webb, "MultiRocket: multiple pooling operators and
transformations for fast and effective time series classification", DMKD 2022) applies the same
kernels to the series and to its first difference, each with its own channel subsets and biases,
and keeps four numbers per (kernel, bias): PPV, the mean of the positive values of (output -
bias) (MPV), the mean index of the positive values (MIPV, -1 when there are none) and the longest
run of consecutive positive values (LSPV), the latter two as fractions of the output length.
Default 50 000 features: 6250 (kernel, bias) pairs per representation × 4 pooling operators × 2
representations (6216 for a 15-sample window: 84 kernels × 74 biases).

Input layout everywhere: (n, T, C) windows (T time samples, C channels), as in
:mod:`predictor.datasets`; the convolution runs along T.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np

__all__ = [
    "KERNEL_INDICES",
    "KERNEL_LENGTH",
    "RocketParameters",
    "fit_rocket",
    "rocket_transform",
]

KERNEL_LENGTH = 9
"""Length of every MiniRocket kernel (samples, before dilation)."""

KERNEL_INDICES = np.array(list(combinations(range(KERNEL_LENGTH), 3)), dtype=np.int64)
"""(84, 3): the positions that carry weight 2 in each kernel; the other six carry -1."""

POOLINGS = ("ppv", "mpv", "mipv", "lspv")
"""MultiRocket's pooling operators, in feature order; MiniRocket uses ``ppv`` alone."""


@dataclass(frozen=True)
class RocketParameters:
    """A fitted transform for one input representation (the raw series or its difference).

    Attributes:
        dilations: (D,) int64 dilations, in samples.
        features_per_dilation: (D,) int64 biases per kernel at each dilation.
        channel_counts: (D·84,) int64 channels summed by each (dilation, kernel) pair, in order.
        channel_indices: (sum(channel_counts),) int64 the channels of each pair, concatenated.
        biases: (84·sum(features_per_dilation),) float64, in feature order.
        poolings: how many of :data:`POOLINGS` each (kernel, bias) pair yields (1 or 4).
    """

    dilations: np.ndarray
    features_per_dilation: np.ndarray
    channel_counts: np.ndarray
    channel_indices: np.ndarray
    biases: np.ndarray
    poolings: int = 1

    @property
    def n_features(self) -> int:
        return int(self.biases.size) * self.poolings

    def check(self, n_channels: int) -> None:
        """Raise ValueError when the arrays do not describe a transform of ``n_channels`` channels."""
        n_kernels = len(KERNEL_INDICES)
        d = self.dilations
        if d.ndim != 1 or d.size == 0 or d.min() < 1 or self.features_per_dilation.shape != d.shape:
            raise ValueError("dilations and features_per_dilation must be equal-length, positive 1-D arrays")
        if self.features_per_dilation.min() < 1:
            raise ValueError("features_per_dilation must be positive")
        if self.channel_counts.shape != (d.size * n_kernels,) or self.channel_counts.min() < 1:
            raise ValueError(f"channel_counts must hold {d.size * n_kernels} positive counts")
        if self.channel_indices.shape != (int(self.channel_counts.sum()),):
            raise ValueError("channel_indices length differs from the sum of channel_counts")
        if self.channel_indices.min() < 0 or self.channel_indices.max() >= n_channels:
            raise ValueError(f"channel_indices outside 0..{n_channels - 1}")
        if self.biases.shape != (n_kernels * int(self.features_per_dilation.sum()),):
            raise ValueError("biases length differs from 84 × sum(features_per_dilation)")
        if not np.all(np.isfinite(self.biases)):
            raise ValueError("biases hold non-finite values")
        if self.poolings not in (1, len(POOLINGS)):
            raise ValueError(f"poolings must be 1 or {len(POOLINGS)}, got {self.poolings}")


def _fit_dilations(length: int, n_features: int, max_dilations_per_kernel: int) -> tuple[np.ndarray, np.ndarray]:
    """The published rule: dilations spread exponentially up to (length-1)/(9-1), biases shared out."""
    n_kernels = len(KERNEL_INDICES)
    per_kernel = max(1, n_features // n_kernels)
    true_max = min(per_kernel, max_dilations_per_kernel)
    multiplier = per_kernel / true_max
    max_exponent = np.log2(max(1.0, (length - 1) / (KERNEL_LENGTH - 1)))
    dilations, counts = np.unique(
        np.logspace(0, max_exponent, true_max, base=2).astype(np.int64), return_counts=True
    )
    per_dilation = (counts * multiplier).astype(np.int64)
    remainder = per_kernel - int(per_dilation.sum())
    i = 0
    while remainder > 0:
        per_dilation[i] += 1
        remainder -= 1
        i = (i + 1) % len(per_dilation)
    return dilations, per_dilation


def _quantiles(n: int) -> np.ndarray:
    """(n,) the low-discrepancy sequence (i·φ) mod 1, i = 1..n, φ the golden ratio."""
    return (np.arange(1, n + 1) * ((np.sqrt(5.0) + 1.0) / 2.0)) % 1.0


def _shifted(x: np.ndarray, dilation: int) -> np.ndarray:
    """(9, n, C, T): x (n, C, T) shifted by (j - 4)·dilation for j = 0..8, zero outside the window."""
    n, c, t = x.shape
    pad = (KERNEL_LENGTH // 2) * dilation
    padded = np.zeros((n, c, t + 2 * pad))
    padded[:, :, pad : pad + t] = x
    return np.stack([padded[:, :, j * dilation : j * dilation + t] for j in range(KERNEL_LENGTH)])


def _convolutions(x: np.ndarray, params: RocketParameters):
    """Yield (pair index, dilation, kernel index, (n, C, T) per-channel outputs) for every (dilation, kernel).

    x is (n, C, T). A kernel's output is -Σ_j x_j + 3·(x_a + x_b + x_c), j over its nine taps and
    a, b, c its three weight-2 taps: the same as weights -1 and 2.
    """
    pair = 0
    for dilation in params.dilations:
        shifted = _shifted(x, int(dilation))
        total = shifted.sum(axis=0)
        for k, (a, b, c) in enumerate(KERNEL_INDICES):
            yield pair, int(dilation), k, 3.0 * (shifted[a] + shifted[b] + shifted[c]) - total
            pair += 1


def fit_rocket(
    windows: np.ndarray,
    rng: np.random.Generator,
    n_features: int = 10_000,
    max_dilations_per_kernel: int = 32,
    poolings: int = 1,
) -> RocketParameters:
    """Fit a MiniRocket transform (``poolings=1``) or one MultiRocket representation (``poolings=4``).

    Args:
        windows: (n, T, C) training windows, T >= 9.
        rng: source of the channel subsets and of the example each bias set is drawn from.
        n_features: (kernel, bias) pairs to aim for (rounded down to a multiple of 84).
        max_dilations_per_kernel: cap on distinct dilations.
        poolings: 1 (PPV only) or 4 (PPV, MPV, MIPV, LSPV); stored for :func:`rocket_transform`.
    """
    x = np.asarray(windows, dtype=np.float64).transpose(0, 2, 1)
    n, n_channels, length = x.shape
    if length < KERNEL_LENGTH:
        raise ValueError(f"windows must have at least {KERNEL_LENGTH} samples, got {length}")
    if n < 1:
        raise ValueError("need at least one training window")
    dilations, per_dilation = _fit_dilations(length, n_features, max_dilations_per_kernel)
    n_pairs = len(dilations) * len(KERNEL_INDICES)
    max_exponent = np.log2(min(n_channels, KERNEL_LENGTH) + 1)
    counts = (2.0 ** rng.uniform(0.0, max_exponent, n_pairs)).astype(np.int64)
    counts = np.clip(counts, 1, n_channels)
    indices = np.concatenate([rng.choice(n_channels, size=int(m), replace=False) for m in counts]).astype(np.int64)
    quantiles = _quantiles(len(KERNEL_INDICES) * int(per_dilation.sum()))
    starts = np.concatenate([[0], np.cumsum(counts)])
    biases, offset = [], 0
    # Bias sets: quantiles of one random training example's (padded) output, per (dilation, kernel).
    examples = rng.integers(0, n, size=n_pairs)
    params = RocketParameters(dilations, per_dilation, counts, indices, np.zeros(0), poolings)
    dilation_of_pair = np.repeat(np.arange(len(dilations)), len(KERNEL_INDICES))
    for pair, _, _, out in _convolutions(x, params):
        m = per_dilation[dilation_of_pair[pair]]
        channels = indices[starts[pair] : starts[pair + 1]]
        output = out[examples[pair], channels].sum(axis=0)
        biases.append(np.quantile(output, quantiles[offset : offset + m]))
        offset += m
    return RocketParameters(dilations, per_dilation, counts, indices, np.concatenate(biases), poolings)


def _pool(output: np.ndarray, biases: np.ndarray, poolings: int) -> np.ndarray:
    """(n, L) outputs, (m,) biases -> (n, m·poolings) features, grouped by pooling operator."""
    z = output[:, None, :] - biases[None, :, None]  # (n, m, L)
    positive = z > 0
    count = positive.sum(axis=2)
    length = output.shape[1]
    ppv = count / length
    if poolings == 1:
        return ppv
    has = count > 0
    mpv = np.where(has, (z * positive).sum(axis=2) / np.maximum(count, 1), 0.0)
    index = np.arange(length)
    mipv = np.where(has, (positive * index).sum(axis=2) / np.maximum(count, 1) / length, -1.0)
    run = np.zeros(positive.shape[:2])
    longest = np.zeros(positive.shape[:2])
    for i in range(length):
        run = np.where(positive[:, :, i], run + 1, 0.0)
        longest = np.maximum(longest, run)
    return np.concatenate([ppv, mpv, mipv, longest / length], axis=1)


def rocket_transform(windows: np.ndarray, params: RocketParameters) -> np.ndarray:
    """(n, T, C) windows -> (n, params.n_features) float64 features.

    Pair p (dilation index i, kernel k) pools its full padded output when (i + k) is even and
    its unpadded part (dropping 4·dilation samples at each end) when odd, as published.
    Features are ordered by pair, then pooling operator, then bias.
    """
    x = np.asarray(windows, dtype=np.float64).transpose(0, 2, 1)
    params.check(x.shape[1])
    starts = np.concatenate([[0], np.cumsum(params.channel_counts)])
    n_kernels = len(KERNEL_INDICES)
    out_features, offset = [], 0
    for pair, dilation, k, out in _convolutions(x, params):
        d_index = pair // n_kernels
        m = int(params.features_per_dilation[d_index])
        channels = params.channel_indices[starts[pair] : starts[pair + 1]]
        output = out[:, channels].sum(axis=1)  # (n, T)
        pad = (KERNEL_LENGTH // 2) * dilation
        if (d_index + k) % 2 == 1 and output.shape[1] > 2 * pad:
            output = output[:, pad:-pad]
        out_features.append(_pool(output, params.biases[offset : offset + m], params.poolings))
        offset += m
    return np.concatenate(out_features, axis=1)
