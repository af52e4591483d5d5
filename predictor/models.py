"""Neural-network models of the dissertation's study: a multilayer perceptron and an Elman network.

Both are plain ``torch.nn.Module`` s with a simple, documented parameter layout, so that a trainer
(or an exported numpy forward pass) can read and write their weights as one flat vector with
``torch.nn.utils.parameters_to_vector`` / ``vector_to_parameters``.

Initialisation follows MATLAB's ``initnw`` (Nguyen–Widrow) for sigmoid layers and ``rands``
(uniform in [-1, 1]) for linear output layers, drawn from an explicit ``numpy.random.Generator``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import nn

__all__ = ["Elman", "MLP", "init_mlp", "init_elman", "nguyen_widrow"]


class MLP(nn.Module):
    """Multilayer perceptron: logistic-sigmoid hidden layers, linear (or sigmoid) output.

    Layout: ``self.layers`` is an ``nn.ModuleList`` of ``nn.Linear``; ``layers[i]`` maps the
    output of hidden layer i-1 (or the input) to layer i; the last one is the output layer.
    ``parameters_to_vector(model.parameters())`` is therefore ``[W1, b1, W2, b2, ...]`` with each
    ``W`` of shape (out, in) in row-major order. ``hidden=[]`` gives a linear model.

    Args:
        n_in: input features (6 for the F/T channels Fx..Tz, scaled to [-1, 1]).
        hidden: units per hidden layer, e.g. ``[10, 8, 5, 4]``.
        n_out: outputs (4 classes for LP1).
        output: "linear" (the dissertation's MATLAB nets) or "sigmoid" (the BPnet tool).
        dtype: parameter dtype (float64 by default: the second-order trainers need it).
    """

    def __init__(
        self, n_in: int, hidden: Sequence[int], n_out: int, output: str = "linear", dtype: torch.dtype = torch.float64
    ) -> None:
        super().__init__()
        if output not in ("linear", "sigmoid"):
            raise ValueError(f"output must be 'linear' or 'sigmoid', got {output!r}")
        if n_in < 1 or n_out < 1 or any(h < 1 for h in hidden):
            raise ValueError(f"layer sizes must be positive: n_in={n_in}, hidden={list(hidden)}, n_out={n_out}")
        self.sizes: tuple[int, ...] = (n_in, *hidden, n_out)
        self.hidden: tuple[int, ...] = tuple(hidden)
        self.output = output
        self.layers = nn.ModuleList(nn.Linear(a, b, dtype=dtype) for a, b in zip(self.sizes, self.sizes[1:]))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, n_in) -> (N, n_out)."""
        for layer in self.layers[:-1]:
            x = torch.sigmoid(layer(x))
        x = self.layers[-1](x)
        return torch.sigmoid(x) if self.output == "sigmoid" else x


class Elman(nn.Module):
    """Elman recurrent network (MATLAB ``newelm``/``elmannet``): one sigmoid hidden layer whose
    previous output is fed back through a context layer with a one-step delay; linear output.

    ``h_t = sigmoid(input(x_t) + context(h_{t-1}))``, ``y_t = out(h_t)``, ``h_0 = 0``.
    Layout: ``input`` (nn.Linear n_in->hidden, with bias), ``context`` (nn.Linear hidden->hidden,
    no bias), ``out`` (nn.Linear hidden->n_out).
    """

    def __init__(self, n_in: int, hidden: int, n_out: int) -> None:
        super().__init__()
        if min(n_in, hidden, n_out) < 1:
            raise ValueError(f"layer sizes must be positive: {n_in}, {hidden}, {n_out}")
        self.sizes = (n_in, hidden, n_out)
        self.input = nn.Linear(n_in, hidden, dtype=torch.float64)
        self.context = nn.Linear(hidden, hidden, bias=False, dtype=torch.float64)
        self.out = nn.Linear(hidden, n_out, dtype=torch.float64)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, T, n_in) sequences -> (B, T, n_out) outputs, context reset to zero at t=0."""
        drive = self.input(x)
        h = torch.zeros(x.shape[0], self.sizes[1], dtype=x.dtype)
        states = []
        for t in range(x.shape[1]):
            h = torch.sigmoid(drive[:, t] + self.context(h))
            states.append(h)
        return self.out(torch.stack(states, dim=1))


# The input interval over which a logistic sigmoid is "active" (MATLAB logsig.m: [-4, 4]).
_LOGSIG_ACTIVE = 4.0


def nguyen_widrow(n_units: int, in_low: np.ndarray, in_high: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Nguyen–Widrow weights for one logistic layer, as MATLAB ``initnw``.

    Weights (n_units, n_in) and biases (n_units,) place each unit's active region
    ([-4, 4] of net input) across the given input ranges.
    """
    n_in = len(in_low)
    magnitude = 0.7 * n_units ** (1.0 / n_in)
    w = rng.uniform(-1.0, 1.0, size=(n_units, n_in))
    w = magnitude * w / np.linalg.norm(w, axis=1, keepdims=True)
    b = magnitude * np.linspace(-1.0, 1.0, n_units) * np.sign(w[:, 0]) if n_units > 1 else rng.uniform(-1, 1, 1) * magnitude
    # Map from the canonical input range [-1, 1] to [in_low, in_high], and from the canonical
    # active range [-1, 1] to the sigmoid's [-4, 4].
    half = (in_high - in_low) / 2.0
    centre = (in_high + in_low) / 2.0
    w_scaled = w / half
    b_scaled = b - w_scaled @ centre
    return _LOGSIG_ACTIVE * w_scaled, _LOGSIG_ACTIVE * b_scaled


def _set(linear: nn.Linear, w: np.ndarray, b: np.ndarray | None) -> None:
    with torch.no_grad():
        linear.weight.copy_(torch.as_tensor(w, dtype=linear.weight.dtype))
        if b is not None:
            linear.bias.copy_(torch.as_tensor(b, dtype=linear.bias.dtype))


def init_mlp(model: MLP, rng: np.random.Generator) -> MLP:
    """Initialise ``model`` in place as MATLAB does (inputs assumed scaled to [-1, 1]).

    Sigmoid layers: Nguyen–Widrow; a linear output layer: uniform in [-1, 1].
    """
    low, high = -np.ones(model.sizes[0]), np.ones(model.sizes[0])
    for i, layer in enumerate(model.layers):
        is_output = i == len(model.layers) - 1
        if is_output and model.output == "linear":
            _set(layer, rng.uniform(-1, 1, layer.weight.shape), rng.uniform(-1, 1, layer.bias.shape))
        else:
            w, b = nguyen_widrow(layer.out_features, low, high, rng)
            _set(layer, w, b)
        low, high = np.zeros(layer.out_features), np.ones(layer.out_features)
    return model


def init_elman(model: Elman, rng: np.random.Generator) -> Elman:
    """Initialise ``model`` in place: Nguyen–Widrow over [inputs in [-1, 1], context in [0, 1]]."""
    n_in, n_hidden, _ = model.sizes
    low = np.concatenate([-np.ones(n_in), np.zeros(n_hidden)])
    high = np.ones(n_in + n_hidden)
    w, b = nguyen_widrow(n_hidden, low, high, rng)
    _set(model.input, w[:, :n_in], b)
    _set(model.context, w[:, n_in:], None)
    _set(model.out, rng.uniform(-1, 1, model.out.weight.shape), rng.uniform(-1, 1, model.out.bias.shape))
    return model
