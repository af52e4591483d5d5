"""A numpy view of an :class:`~predictor.models.MLP` as a function of one flat parameter vector.

The trainers work on ``w``, the flat vector ``parameters_to_vector(model.parameters())``
(``[W1, b1, W2, b2, ...]``, each ``W`` (out, in) row-major), because second-order methods
(Levenberg–Marquardt, Bayesian regularisation, BFGS) need Jacobians and linear algebra on it,
and because for nets of a few hundred weights numpy is several times faster than torch's
per-call overhead. Performance is MATLAB's ``mse``: the mean of the squared errors over all
N x K output entries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.special
import torch
from torch.nn.utils import parameters_to_vector, vector_to_parameters

from predictor.models import MLP

__all__ = ["FlatMLP", "MSEObjective", "get_flat", "set_flat"]


def get_flat(model: torch.nn.Module) -> np.ndarray:
    """The model's parameters as one float64 numpy vector (a copy)."""
    return parameters_to_vector(model.parameters()).detach().to(torch.float64).numpy().copy()


def set_flat(model: torch.nn.Module, w: np.ndarray) -> None:
    """Write the flat vector ``w`` back into the model's parameters."""
    first = next(model.parameters())
    with torch.no_grad():
        vector_to_parameters(torch.as_tensor(w, dtype=first.dtype), model.parameters())


_sigmoid = scipy.special.expit  # the logistic function, overflow-free


@dataclass(frozen=True)
class FlatMLP:
    """Layer sizes ``(n_in, h1, ..., n_out)`` and the output activation of an MLP."""

    sizes: tuple[int, ...]
    output: str = "linear"

    @classmethod
    def of(cls, model: MLP) -> FlatMLP:
        return cls(tuple(model.sizes), model.output)

    @property
    def n_params(self) -> int:
        return sum((a + 1) * b for a, b in zip(self.sizes, self.sizes[1:]))

    def unpack(self, w: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Views ``[(W1 (h1, n_in), b1 (h1,)), ...]`` into ``w``."""
        out, i = [], 0
        for a, b in zip(self.sizes, self.sizes[1:]):
            W = w[i : i + a * b].reshape(b, a)
            i += a * b
            out.append((W, w[i : i + b]))
            i += b
        return out

    def activations(self, w: np.ndarray, X: np.ndarray) -> list[np.ndarray]:
        """Layer outputs ``[X, a1, ..., y]``; X is (N, n_in), y is (N, n_out)."""
        acts = [X]
        layers = self.unpack(w)
        for j, (W, b) in enumerate(layers):
            z = acts[-1] @ W.T
            z += b
            if j < len(layers) - 1 or self.output == "sigmoid":
                _sigmoid(z, out=z)
            acts.append(z)
        return acts

    def predict(self, w: np.ndarray, X: np.ndarray) -> np.ndarray:
        """(N, n_in) -> (N, n_out)."""
        return self.activations(w, X)[-1]

    def gradient(self, w: np.ndarray, X: np.ndarray, T: np.ndarray) -> tuple[float, np.ndarray]:
        """MSE over all N x K entries and its gradient with respect to ``w`` (backpropagation)."""
        acts = self.activations(w, X)
        layers = self.unpack(w)
        err = acts[-1] - T
        mse = float(np.mean(err**2))
        delta = (2.0 / err.size) * err
        if self.output == "sigmoid":
            delta = delta * acts[-1] * (1.0 - acts[-1])
        grads: list[np.ndarray] = []
        ones = np.ones(len(X))
        for j in range(len(layers) - 1, -1, -1):
            W, _ = layers[j]
            grads.append(ones @ delta)
            grads.append((delta.T @ acts[j]).ravel())
            if j > 0:
                delta = (delta @ W) * acts[j] * (1.0 - acts[j])
        return mse, np.concatenate(grads[::-1])

    def jacobian(self, w: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Outputs y (N, K) and their Jacobian (N*K, P), row n*K + k holding d y[n, k] / d w.

        The Jacobian is returned as the transpose of a C-ordered (P, N*K) array, the layout
        in which its blocks are written contiguously and ``J.T @ J`` is one BLAS call.
        """
        acts = self.activations(w, X)
        layers = self.unpack(w)
        n, k = acts[-1].shape
        JT = np.empty((self.n_params, n, k))
        # G[j, n, k] = d y[n, k] / d z_j of the current layer, from the output backwards
        G = np.broadcast_to(np.eye(k)[:, None, :], (k, n, k)).copy()
        if self.output == "sigmoid":
            G *= (acts[-1] * (1.0 - acts[-1])).T[:, :, None]
        end = self.n_params
        for j in range(len(layers) - 1, -1, -1):
            W, _ = layers[j]
            n_out, n_in = W.shape
            JT[end - n_out : end] = G  # bias block
            end -= n_out
            weights = JT[end - n_out * n_in : end].reshape(n_out, n_in, n, k)
            np.multiply(G[:, None, :, :], acts[j].T[None, :, :, None], out=weights)
            end -= n_out * n_in
            if j > 0:
                slope = (acts[j] * (1.0 - acts[j])).T[:, :, None]
                G = (W.T @ G.reshape(n_out, n * k)).reshape(n_in, n, k) * slope
        return acts[-1], JT.reshape(self.n_params, n * k).T


@dataclass(frozen=True)
class MSEObjective:
    """The training MSE of an MLP on fixed data, as a function of the flat vector ``w``.

    Attributes:
        net: the MLP's shape.
        X: (N, n_in) scaled inputs.
        T: (N, K) targets.
    """

    net: FlatMLP
    X: np.ndarray
    T: np.ndarray

    def value(self, w: np.ndarray) -> float:
        return float(np.mean((self.net.predict(w, self.X) - self.T) ** 2))

    def value_and_grad(self, w: np.ndarray) -> tuple[float, np.ndarray]:
        return self.net.gradient(w, self.X, self.T)
