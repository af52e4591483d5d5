"""The registered trainers of the dissertation's study, by name.

========  ===========================================================  =================
name      method                                                       model
========  ===========================================================  =================
lm        Levenberg–Marquardt (``trainlm``)                            MLP
br        Bayesian regularisation (``trainbr``, Foresee & Hagan)       MLP
rp        resilient backpropagation (``trainrp``; torch Rprop)         MLP
scg       scaled conjugate gradient (``trainscg``, Møller)             MLP
bfg       BFGS quasi-Newton (``trainbfg``; scipy BFGS)                 MLP
gdx       gradient descent, momentum, adaptive rate (``traingdx``)    MLP
bpnet     per-sample backpropagation as the BPnet tool                 MLP, sigmoid out
elman     ``traingdx`` on the full backprop-through-time gradient      Elman
========  ===========================================================  =================

All full-batch MLP trainers minimise the training MSE (BR: ``beta E_D + alpha E_W``) and stop
by a :class:`~predictor.trainers.base.StopRule`; the model is updated in place.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.special import expit

from predictor.models import MLP, Elman
from predictor.trainers import lm as _lm
from predictor.trainers import rules
from predictor.trainers.base import SequenceData, StopRule, TrainData, TrainResult, register_trainer
from predictor.trainers.flat import FlatMLP, MSEObjective, get_flat, set_flat
from predictor.trainers.rules import RuleOutcome, check_stop

__all__ = ["BPnetOptions", "ElmanObjective"]


def _require(model: torch.nn.Module, kind: type, data: object, data_kind: type, name: str) -> None:
    if not isinstance(model, kind):
        raise TypeError(f"trainer {name!r} trains a {kind.__name__}, got {type(model).__name__}")
    if not isinstance(data, data_kind):
        raise TypeError(f"trainer {name!r} takes {data_kind.__name__}, got {type(data).__name__}")


def _result(name: str, out: RuleOutcome) -> TrainResult:
    return TrainResult(name, out.iterations, out.stop, np.asarray(out.history, dtype=np.float64), out.extra)


def _run_flat(name: str, model: MLP, data: TrainData, rule) -> TrainResult:
    _require(model, MLP, data, TrainData, name)
    w, out = rule(FlatMLP.of(model), get_flat(model), data.X, data.T)
    set_flat(model, w)
    return _result(name, out)


@register_trainer("lm")
def train_lm(model: MLP, data: TrainData, stop: StopRule, rng: np.random.Generator) -> TrainResult:
    """Levenberg–Marquardt, MATLAB ``trainlm`` defaults (mu 1e-3, x0.1 / x10, mu_max 1e10)."""
    return _run_flat("lm", model, data, lambda net, w, X, T: _lm.levenberg_marquardt(net, w, X, T, stop))


@register_trainer("br")
def train_br(model: MLP, data: TrainData, stop: StopRule, rng: np.random.Generator) -> TrainResult:
    """Bayesian regularisation, MATLAB ``trainbr`` (LM with evidence updates of alpha, beta, gamma)."""
    return _run_flat("br", model, data, lambda net, w, X, T: _lm.bayesian_regularisation(net, w, X, T, stop))



@register_trainer("rp")
def train_rp(model: MLP, data: TrainData, stop: StopRule, rng: np.random.Generator) -> TrainResult:
    """Resilient backpropagation (``trainrp`` defaults) with ``torch.optim.Rprop``."""
    return _run_flat("rp", model, data, lambda net, w, X, T: rules.rprop(MSEObjective(net, X, T), w, stop))


@register_trainer("scg")
def train_scg(model: MLP, data: TrainData, stop: StopRule, rng: np.random.Generator) -> TrainResult:
    """Møller's scaled conjugate gradient (``trainscg``)."""
    return _run_flat("scg", model, data, lambda net, w, X, T: rules.scg(MSEObjective(net, X, T), w, stop))


@register_trainer("bfg")
def train_bfg(model: MLP, data: TrainData, stop: StopRule, rng: np.random.Generator) -> TrainResult:
    """BFGS quasi-Newton with scipy's implementation."""
    return _run_flat("bfg", model, data, lambda net, w, X, T: rules.bfgs(MSEObjective(net, X, T), w, stop))


@register_trainer("gdx")
def train_gdx(model: MLP, data: TrainData, stop: StopRule, rng: np.random.Generator) -> TrainResult:
    """Gradient descent with momentum and adaptive learning rate (``traingdx`` defaults)."""
    return _run_flat("gdx", model, data, lambda net, w, X, T: rules.gdx(MSEObjective(net, X, T), w, stop))


@dataclass(frozen=True)
class BPnetOptions:
    """The BPnet tool's settings: learning rate and momentum of per-sample backpropagation."""

    lr: float = 0.2
    momentum: float = 0.5


@register_trainer("bpnet")
def train_bpnet(model: MLP, data: TrainData, stop: StopRule, rng: np.random.Generator, opts: BPnetOptions = BPnetOptions()) -> TrainResult:
    """Plain per-sample backpropagation with momentum, as the BPnet tool (sigmoid output units).

    One iteration is one pass over the training samples in a random order (from ``rng``); each
    sample updates the weights by ``dW = -lr dE/dW + momentum dW_prev`` with ``E = 1/2 |t - y|^2``.
    ``stop.goal`` is read as the training MAE (mean absolute error over all outputs).
    """
    _require(model, MLP, data, TrainData, "bpnet")
    if model.output != "sigmoid":
        raise ValueError("the BPnet trainer expects an MLP with output='sigmoid'")
    net = FlatMLP.of(model)
    w = get_flat(model)
    layers = [(W.copy(), b.copy()) for W, b in net.unpack(w)]
    steps = [(np.zeros_like(W), np.zeros_like(b)) for W, b in layers]

    def mae() -> float:
        a = data.X
        for W, b in layers:
            a = expit(a @ W.T + b)
        return float(np.mean(np.abs(a - data.T)))

    perf = mae()
    history = [perf]
    epoch = 0
    while (reason := check_stop(perf, np.inf, epoch, stop, 0.0)) is None:
        for i in rng.permutation(len(data.X)):
            acts = [data.X[i]]
            for W, b in layers:
                acts.append(expit(W @ acts[-1] + b))
            delta = (acts[-1] - data.T[i]) * acts[-1] * (1.0 - acts[-1])
            for j in range(len(layers) - 1, -1, -1):
                W, b = layers[j]
                dW, db = steps[j]
                back = (W.T @ delta) * acts[j] * (1.0 - acts[j]) if j > 0 else None
                dW *= opts.momentum
                dW -= opts.lr * np.outer(delta, acts[j])
                db *= opts.momentum
                db -= opts.lr * delta
                W += dW
                b += db
                delta = back
        perf = mae()
        epoch += 1
        history.append(perf)
    set_flat(model, np.concatenate([np.concatenate([W.ravel(), b]) for W, b in layers]))
    return _result("bpnet", RuleOutcome(epoch, reason, history))


class ElmanObjective:
    """Masked MSE of an Elman network on sequences, as a function of its flat parameter vector.

    The mean runs over the K outputs of every (sequence, step) whose mask is set; the gradient is
    the exact backpropagation-through-time gradient (torch autograd).
    """

    def __init__(self, model: Elman, data: SequenceData) -> None:
        keep = data.mask.any(axis=1)  # sequences without a training target add nothing
        self.model = model
        self.X = torch.as_tensor(data.X[keep], dtype=torch.float64)
        self.T = torch.as_tensor(data.T[keep], dtype=torch.float64)
        self.mask = torch.as_tensor(data.mask[keep], dtype=torch.float64)[..., None]
        self.count = float(self.mask.sum()) * data.T.shape[2]

    def _loss(self) -> torch.Tensor:
        return (((self.model(self.X) - self.T) ** 2) * self.mask).sum() / self.count

    def value(self, w: np.ndarray) -> float:
        set_flat(self.model, w)
        with torch.no_grad():
            return float(self._loss())

    def value_and_grad(self, w: np.ndarray) -> tuple[float, np.ndarray]:
        set_flat(self.model, w)
        params = list(self.model.parameters())
        loss = self._loss()
        grads = torch.autograd.grad(loss, params)
        return float(loss.detach()), torch.cat([g.reshape(-1) for g in grads]).numpy().copy()


@register_trainer("elman")
def train_elman(model: Elman, data: SequenceData, stop: StopRule, rng: np.random.Generator) -> TrainResult:
    """An Elman network trained as MATLAB's ``newelm`` does by default: ``traingdx``.

    Unlike the toolbox's original Elman training (which truncated the gradient at the context
    layer), the gradient here is exact backpropagation through time over each sequence.
    """
    _require(model, Elman, data, SequenceData, "elman")
    w, out = rules.gdx(ElmanObjective(model, data), get_flat(model), stop)
    set_flat(model, w)
    return _result("elman", out)
