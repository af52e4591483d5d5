"""Update rules on a generic :class:`~predictor.trainers.base.Objective` of a flat vector ``w``.

Each rule follows the published algorithm and MATLAB's Neural Network Toolbox defaults:

- :func:`gdx`: ``traingdx``, batch gradient descent with momentum and adaptive learning rate.
- :func:`scg`: ``trainscg``, Møller's scaled conjugate gradient (Neural Networks 6, 1993).
- :func:`rprop`: ``trainrp``, resilient backpropagation, with ``torch.optim.Rprop`` doing the update.
- :func:`bfgs`: ``trainbfg``'s quasi-Newton method, with ``scipy.optimize.minimize(method="BFGS")``.

They return ``(w, RuleOutcome)``; the registry wrappers in :mod:`predictor.trainers.mlp` turn
that into a :class:`~predictor.trainers.base.TrainResult`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.optimize
import torch

from predictor.trainers.base import Objective, StopRule

__all__ = ["BFGSOptions", "GDXOptions", "RPOptions", "RuleOutcome", "SCGOptions", "bfgs", "check_stop", "gdx", "rprop", "scg"]


@dataclass
class RuleOutcome:
    iterations: int
    stop: str
    history: list[float]
    extra: dict[str, float] = field(default_factory=dict)


def check_stop(perf: float, grad_norm: float, epoch: int, stop: StopRule, min_grad: float) -> str | None:
    """The reason to stop before iteration ``epoch``, or None (MATLAB's order of checks)."""
    if not np.isfinite(perf):
        raise FloatingPointError(f"training performance became {perf} at iteration {epoch}")
    if perf <= stop.goal:
        return "goal"
    if epoch >= stop.max_iter:
        return "max_iter"
    if grad_norm < (stop.min_grad if stop.min_grad is not None else min_grad):
        return "min_grad"
    return None


@dataclass(frozen=True)
class GDXOptions:
    """``traingdx`` parameters (MATLAB defaults)."""

    lr: float = 0.01
    mc: float = 0.9
    lr_inc: float = 1.05
    lr_dec: float = 0.7
    max_perf_inc: float = 1.04
    min_grad: float = 1e-5


def gdx(obj: Objective, w: np.ndarray, stop: StopRule, opts: GDXOptions = GDXOptions()) -> tuple[np.ndarray, RuleOutcome]:
    """Gradient descent with momentum and an adaptive learning rate (MATLAB ``traingdx``).

    ``dX = mc*dX + (1-mc)*lr*(-g)``; a step that raises the performance by more than
    ``max_perf_inc`` is discarded, the rate multiplied by ``lr_dec`` and the momentum term
    reset to ``lr*(-g)``; a step that lowers it multiplies the rate by ``lr_inc``.
    """
    w = w.copy()
    perf, g = obj.value_and_grad(w)
    lr = opts.lr
    dX = lr * -g
    history = [perf]
    epoch = 0
    while (reason := check_stop(perf, float(np.linalg.norm(g)), epoch, stop, opts.min_grad)) is None:
        dX = opts.mc * dX + (1.0 - opts.mc) * lr * -g
        w2 = w + dX
        perf2, g2 = obj.value_and_grad(w2)
        if not np.isfinite(perf2) or perf2 / perf > opts.max_perf_inc:
            lr *= opts.lr_dec
            dX = lr * -g
        else:
            if perf2 < perf:
                lr *= opts.lr_inc
            w, perf, g = w2, perf2, g2
        epoch += 1
        history.append(perf)
    return w, RuleOutcome(epoch, reason, history, {"lr": lr})


@dataclass(frozen=True)
class SCGOptions:
    """``trainscg`` parameters (MATLAB defaults; Møller's sigma and lambda_1)."""

    sigma: float = 5.0e-5
    lambda_: float = 5.0e-7
    min_grad: float = 1e-6


def scg(obj: Objective, w: np.ndarray, stop: StopRule, opts: SCGOptions = SCGOptions()) -> tuple[np.ndarray, RuleOutcome]:
    """Møller's scaled conjugate gradient (1993), steps 1–9 of the paper, as ``trainscg``.

    The second-order information along the search direction p is a finite difference of
    gradients, ``s = (E'(w + sigma_k p) - E'(w)) / sigma_k``; lambda regulates the indefinite
    Hessian like a Levenberg–Marquardt damping, raised or lowered by the comparison parameter
    Delta; the direction restarts as steepest descent every P iterations.
    """
    w = w.copy()
    n_params = len(w)
    perf, g = obj.value_and_grad(w)
    r = -g
    p = r.copy()
    lam, lam_bar = opts.lambda_, 0.0
    success = True
    delta = 0.0
    history = [perf]
    epoch = 0
    while (reason := check_stop(perf, float(np.linalg.norm(r)), epoch, stop, opts.min_grad)) is None:
        p_sq = float(p @ p)
        if success:
            sigma_k = opts.sigma / np.sqrt(p_sq)
            _, g_sigma = obj.value_and_grad(w + sigma_k * p)
            s = (g_sigma - g) / sigma_k
            delta = float(p @ s)
        # step 3: scale
        delta += (lam - lam_bar) * p_sq
        # step 4: make the Hessian approximation positive definite
        if delta <= 0:
            lam_bar = 2.0 * (lam - delta / p_sq)
            delta = -delta + lam * p_sq
            lam = lam_bar
        # step 5: step size
        mu = float(p @ r)
        alpha = mu / delta
        # step 6: comparison parameter
        w_new = w + alpha * p
        perf_new, g_new = obj.value_and_grad(w_new)
        big_delta = 2.0 * delta * (perf - perf_new) / mu**2
        # step 7: accept or reject
        if big_delta >= 0:
            r_new = -g_new
            w, perf, g = w_new, perf_new, g_new
            lam_bar = 0.0
            success = True
            if (epoch + 1) % n_params == 0:
                p = r_new.copy()
            else:
                beta = (float(r_new @ r_new) - float(r_new @ r)) / mu
                p = r_new + beta * p
            r = r_new
            if big_delta >= 0.75:
                lam = 0.25 * lam
        else:
            lam_bar = lam
            success = False
        # step 8: raise the scale when the quadratic model was poor
        if big_delta < 0.25:
            lam = lam + delta * (1.0 - big_delta) / p_sq
        lam = min(lam, 1e100)
        epoch += 1
        history.append(perf)
    return w, RuleOutcome(epoch, reason, history, {"lambda": lam})


@dataclass(frozen=True)
class RPOptions:
    """``trainrp`` parameters (MATLAB defaults): initial step, factors, largest step."""

    delta0: float = 0.07
    delt_inc: float = 1.2
    delt_dec: float = 0.5
    deltamax: float = 50.0
    min_grad: float = 1e-5


def rprop(obj: Objective, w: np.ndarray, stop: StopRule, opts: RPOptions = RPOptions()) -> tuple[np.ndarray, RuleOutcome]:
    """Resilient backpropagation (Riedmiller & Braun 1993), full batch: ``torch.optim.Rprop``.

    Each weight moves by its own step against the sign of its gradient; the step grows by
    ``delt_inc`` while the sign holds and shrinks by ``delt_dec`` when it flips.
    """
    param = torch.tensor(w, dtype=torch.float64)
    optimiser = torch.optim.Rprop(
        [param], lr=opts.delta0, etas=(opts.delt_dec, opts.delt_inc), step_sizes=(1e-12, opts.deltamax)
    )
    perf, g = obj.value_and_grad(w)
    history = [perf]
    epoch = 0
    while (reason := check_stop(perf, float(np.linalg.norm(g)), epoch, stop, opts.min_grad)) is None:
        param.grad = torch.from_numpy(g)
        optimiser.step()
        perf, g = obj.value_and_grad(param.numpy())
        epoch += 1
        history.append(perf)
    return param.numpy().copy(), RuleOutcome(epoch, reason, history)


@dataclass(frozen=True)
class BFGSOptions:
    """BFGS parameters: ``min_grad`` as in ``trainbfg`` (scipy's ``gtol``, on the max-norm)."""

    min_grad: float = 1e-6


def bfgs(obj: Objective, w: np.ndarray, stop: StopRule, opts: BFGSOptions = BFGSOptions()) -> tuple[np.ndarray, RuleOutcome]:
    """BFGS quasi-Newton (``scipy.optimize.minimize``, Wolfe line search), stopped at the goal."""
    history = [obj.value(w)]
    if history[0] <= stop.goal or stop.max_iter == 0:
        return w.copy(), RuleOutcome(0, "goal" if history[0] <= stop.goal else "max_iter", history)
    best = {"w": w.copy()}

    def callback(intermediate_result: scipy.optimize.OptimizeResult) -> None:
        history.append(float(intermediate_result.fun))
        best["w"] = intermediate_result.x.copy()
        if intermediate_result.fun <= stop.goal:
            raise StopIteration

    gtol = stop.min_grad if stop.min_grad is not None else opts.min_grad
    result = scipy.optimize.minimize(
        obj.value_and_grad, w, jac=True, method="BFGS", callback=callback,
        options={"maxiter": stop.max_iter, "gtol": gtol},
    )
    iterations = len(history) - 1
    if history[-1] <= stop.goal:
        reason = "goal"
    elif iterations >= stop.max_iter:
        reason = "max_iter"
    elif result.status == 0:
        reason = "min_grad"
    else:
        reason = "no_progress"  # line search could not lower the performance (precision loss)
    w_final = result.x if np.isfinite(result.fun) and result.fun <= history[-1] else best["w"]
    return np.asarray(w_final, dtype=np.float64).copy(), RuleOutcome(iterations, reason, history)
