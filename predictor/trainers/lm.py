"""Levenberg–Marquardt (MATLAB ``trainlm``) and Bayesian regularisation (``trainbr``).

Both build the Jacobian J (N*K, P) of the network outputs analytically (:meth:`FlatMLP.jacobian`),
form the Gauss–Newton matrix ``J'J`` and take damped Newton steps

    dX = (J'J + mu I)^-1 J'e                     (LM, on the sum of squared errors)
    dX = (beta J'J + (mu + alpha) I)^-1 (beta J'e - alpha X)    (BR, on F = beta E_D + alpha E_W)

with ``e = T - y`` flattened, ``E_D = e'e``, ``E_W = X'X``. A step is accepted when it lowers
the performance, and then mu is multiplied by ``mu_dec``; otherwise mu is multiplied by ``mu_inc``
and the step recomputed; training stops when mu exceeds ``mu_max``. BR re-estimates the
hyperparameters after each accepted step as Foresee & Hagan (1997) following MacKay (1992):

    gamma = P - alpha tr((beta J'J + alpha I)^-1)    (effective number of parameters)
    alpha = gamma / (2 E_W),   beta = (n - gamma) / (2 E_D)

where P is the number of parameters and n = N*K the number of errors (the ``2 alpha tr(H^-1)``
of the paper, with ``H = 2 beta J'J + 2 alpha I``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from predictor.trainers.base import StopRule
from predictor.trainers.flat import FlatMLP
from predictor.trainers.rules import RuleOutcome, check_stop

__all__ = ["BROptions", "LMOptions", "bayesian_regularisation", "levenberg_marquardt", "trace_inverse"]


@dataclass(frozen=True)
class LMOptions:
    """``trainlm`` parameters (MATLAB defaults)."""

    mu: float = 1e-3
    mu_dec: float = 0.1
    mu_inc: float = 10.0
    mu_max: float = 1e10
    min_grad: float = 1e-7


@dataclass(frozen=True)
class BROptions:
    """``trainbr`` parameters (MATLAB defaults)."""

    mu: float = 5e-3
    mu_dec: float = 0.1
    mu_inc: float = 10.0
    mu_max: float = 1e10
    min_grad: float = 1e-7


_MU_MIN = 1e-20


def _solve_spd(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """A^-1 b for a symmetric positive definite A (Cholesky), least squares if that fails."""
    try:
        return scipy.linalg.cho_solve(scipy.linalg.cho_factor(A, check_finite=False), b, check_finite=False)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(A, b, rcond=None)[0]


def trace_inverse(A: np.ndarray) -> float:
    """tr(A^-1) for a symmetric positive definite A: the squared Frobenius norm of L^-1, A = L L'."""
    try:
        L = scipy.linalg.cholesky(A, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return float(np.sum(1.0 / np.linalg.eigvalsh(A)))
    L_inv = scipy.linalg.solve_triangular(L, np.eye(len(A)), lower=True, check_finite=False)
    return float(np.sum(L_inv**2))


def levenberg_marquardt(
    net: FlatMLP, w: np.ndarray, X: np.ndarray, T: np.ndarray, stop: StopRule, opts: LMOptions = LMOptions()
) -> tuple[np.ndarray, RuleOutcome]:
    """Train the flat MLP ``w`` on (X (N, n_in), T (N, K)) by Levenberg–Marquardt; MSE history."""
    w = w.copy()
    n_err = T.size
    eye = np.eye(len(w))
    mu = opts.mu
    y, J = net.jacobian(w, X)
    e = (T - y).ravel()
    perf = float(e @ e) / n_err
    history = [perf]
    epoch = 0
    while True:
        je = J.T @ e
        jj = J.T @ J
        reason = check_stop(perf, 2.0 * float(np.linalg.norm(je)) / n_err, epoch, stop, opts.min_grad)
        if reason is not None:
            break
        while mu <= opts.mu_max:
            w2 = w + _solve_spd(jj + mu * eye, je)
            e2 = (T - net.predict(w2, X)).ravel()
            perf2 = float(e2 @ e2) / n_err
            if perf2 < perf and np.all(np.isfinite(w2)):
                w, perf = w2, perf2
                mu = max(mu * opts.mu_dec, _MU_MIN)
                break
            mu *= opts.mu_inc
        epoch += 1
        history.append(perf)
        if mu > opts.mu_max:
            reason = "mu_max"
            break
        y, J = net.jacobian(w, X)
        e = (T - y).ravel()
    return w, RuleOutcome(epoch, reason, history, {"mu": mu})


def bayesian_regularisation(
    net: FlatMLP, w: np.ndarray, X: np.ndarray, T: np.ndarray, stop: StopRule, opts: BROptions = BROptions()
) -> tuple[np.ndarray, RuleOutcome]:
    """Train by LM on ``F = beta E_D + alpha E_W`` with MacKay's evidence updates (``trainbr``).

    The history and the goal are the data MSE ``E_D / n``; ``extra`` holds the final gamma,
    alpha, beta and mu.
    """
    w = w.copy()
    n_err = T.size
    n_par = len(w)
    eye = np.eye(n_par)
    mu = opts.mu
    y, J = net.jacobian(w, X)
    e = (T - y).ravel()
    ssE, ssX = float(e @ e), float(w @ w)
    gamma = float(n_par)
    beta = (n_err - gamma) / (2.0 * ssE) if ssE > 0 else 1.0
    if beta <= 0:
        beta = 1.0
    alpha = gamma / (2.0 * ssX) if ssX > 0 else 1.0
    perf = beta * ssE + alpha * ssX
    history = [ssE / n_err]
    epoch = 0
    while True:
        je = J.T @ e
        jj = J.T @ J
        grad_F = 2.0 * (alpha * w - beta * je)
        reason = check_stop(ssE / n_err, float(np.linalg.norm(grad_F)), epoch, stop, opts.min_grad)
        if reason is not None:
            break
        while mu <= opts.mu_max:
            w2 = w + _solve_spd(beta * jj + (mu + alpha) * eye, beta * je - alpha * w)
            e2 = (T - net.predict(w2, X)).ravel()
            ssE2, ssX2 = float(e2 @ e2), float(w2 @ w2)
            perf2 = beta * ssE2 + alpha * ssX2
            if perf2 < perf and np.all(np.isfinite(w2)):
                w, ssE, ssX, perf = w2, ssE2, ssX2, perf2
                mu = max(mu * opts.mu_dec, _MU_MIN)
                break
            mu *= opts.mu_inc
        epoch += 1
        history.append(ssE / n_err)
        if mu > opts.mu_max:
            reason = "mu_max"
            break
        gamma = n_par - alpha * trace_inverse(beta * jj + alpha * eye)
        alpha = gamma / (2.0 * ssX) if ssX > 0 else 1.0
        beta = (n_err - gamma) / (2.0 * ssE) if ssE > 0 else 1.0
        perf = beta * ssE + alpha * ssX
        y, J = net.jacobian(w, X)
        e = (T - y).ravel()
    return w, RuleOutcome(epoch, reason, history, {"gamma": gamma, "alpha": alpha, "beta": beta, "mu": mu})
