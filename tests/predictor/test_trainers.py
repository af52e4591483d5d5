"""The eight trainers: each lowers the loss on a small separable problem; references where they exist."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from sklearn.linear_model import BayesianRidge

from predictor.models import MLP, Elman, init_elman, init_mlp
from predictor.trainers import TRAINERS, SequenceData, StopRule, TrainData, get_flat, train
from predictor.trainers import rules
from predictor.trainers.flat import FlatMLP
from predictor.trainers.lm import bayesian_regularisation, trace_inverse


@pytest.fixture(autouse=True)
def _one_thread():
    """Small problems: torch's thread pool only adds overhead (and contends on a shared machine)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def _blobs(n_per_class: int = 15, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Four well-separated classes in 6 dimensions, inputs within [-1, 1]."""
    rng = np.random.default_rng(seed)
    centres = np.array([[0.6, 0.6, 0, 0, 0, 0], [-0.6, 0.6, 0, 0, 0, 0], [0.6, -0.6, 0, 0, 0, 0], [-0.6, -0.6, 0, 0, 0, 0]])
    y = np.repeat(np.arange(4), n_per_class)
    X = centres[y] + 0.1 * rng.standard_normal((len(y), 6))
    return X, np.eye(4)[y], y


def _accuracy(model: torch.nn.Module, X: np.ndarray, y: np.ndarray) -> float:
    with torch.no_grad():
        return float(np.mean(model(torch.as_tensor(X)).numpy().argmax(axis=1) == y))


def test_registry_holds_the_eight_trainers() -> None:
    assert set(TRAINERS) == {"lm", "br", "rp", "scg", "bfg", "gdx", "bpnet", "elman"}
    with pytest.raises(KeyError, match="known: bfg, bpnet, br"):
        train("nope", MLP(6, [2], 4), TrainData(*_blobs()[:2]))


@pytest.mark.parametrize("name", ["lm", "br", "rp", "scg", "bfg", "gdx"])
def test_full_batch_trainer_lowers_the_loss_and_separates(name: str) -> None:
    X, T, y = _blobs()
    model = init_mlp(MLP(6, [4], 4), np.random.default_rng(1))
    result = train(name, model, TrainData(X, T), StopRule(goal=0.0, max_iter=300))
    assert result.history[-1] < 0.5 * result.history[0]
    if name in ("lm", "scg", "bfg"):  # these accept only steps that lower the performance
        assert np.all(np.diff(result.history) <= 1e-12)
    assert np.isclose(result.final, np.mean((model(torch.as_tensor(X)).detach().numpy() - T) ** 2)) or name == "br"
    if name != "gdx":  # gdx at lr 0.01 is slow by design; it only has to make progress
        assert _accuracy(model, X, y) == 1.0


def test_trainers_stop_at_the_goal() -> None:
    X, T, _ = _blobs()
    for name in ("lm", "scg", "bfg"):
        model = init_mlp(MLP(6, [4], 4), np.random.default_rng(1))
        result = train(name, model, TrainData(X, T), StopRule(goal=0.05, max_iter=1000))
        assert result.stop == "goal" and result.final <= 0.05 and result.iterations < 1000


def test_bpnet_reaches_its_mae_goal() -> None:
    X, T, y = _blobs()
    model = init_mlp(MLP(6, [4], 4, output="sigmoid"), np.random.default_rng(2))
    result = train("bpnet", model, TrainData(X, T), StopRule(goal=0.05, max_iter=1000), np.random.default_rng(3))
    assert result.stop == "goal" and result.final <= 0.05
    assert _accuracy(model, X, y) == 1.0
    with pytest.raises(ValueError, match="sigmoid"):
        train("bpnet", MLP(6, [4], 4), TrainData(X, T))


def test_elman_lowers_the_loss_on_sequences() -> None:
    rng = np.random.default_rng(4)
    labels = np.repeat([0, 1], 6)
    X = np.where(labels[:, None, None] == 0, -0.5, 0.5) + 0.1 * rng.standard_normal((12, 5, 6))
    T = np.broadcast_to(np.eye(2)[labels][:, None, :], (12, 5, 2)).copy()
    mask = np.ones((12, 5), dtype=bool)
    model = init_elman(Elman(6, 3, 2), np.random.default_rng(5))
    result = train("elman", model, SequenceData(X, T, mask), StopRule(goal=0.0, max_iter=120))
    assert result.history[-1] < 0.5 * result.history[0]
    with pytest.raises(TypeError, match="Elman"):
        train("elman", MLP(6, [2], 2), SequenceData(X, T, mask))


def test_elman_gradient_matches_finite_differences() -> None:
    from predictor.trainers.registered import ElmanObjective

    rng = np.random.default_rng(6)
    X, T = rng.uniform(-1, 1, (3, 4, 2)), rng.uniform(0, 1, (3, 4, 2))
    mask = rng.uniform(size=(3, 4)) < 0.7
    model = init_elman(Elman(2, 3, 2), np.random.default_rng(7))
    obj = ElmanObjective(model, SequenceData(X, T, mask))
    w = get_flat(model)
    _, g = obj.value_and_grad(w)
    eps = 1e-6
    fd = np.array([(obj.value(w + eps * e) - obj.value(w - eps * e)) / (2 * eps) for e in np.eye(len(w))])
    np.testing.assert_allclose(g, fd, atol=1e-8)


def test_mlp_gradient_and_jacobian_match_finite_differences() -> None:
    rng = np.random.default_rng(8)
    X, T = rng.uniform(-1, 1, (7, 6)), rng.uniform(0, 1, (7, 4))
    for output in ("linear", "sigmoid"):
        net = FlatMLP((6, 3, 2, 4), output)
        w = rng.uniform(-1, 1, net.n_params)
        eps = 1e-6
        _, g = net.gradient(w, X, T)
        fd = np.array([(np.mean((net.predict(w + eps * e, X) - T) ** 2) - np.mean((net.predict(w - eps * e, X) - T) ** 2)) / (2 * eps)
                       for e in np.eye(len(w))])
        np.testing.assert_allclose(g, fd, atol=1e-8)
        _, J = net.jacobian(w, X)
        fdJ = np.stack([(net.predict(w + eps * e, X) - net.predict(w - eps * e, X)).ravel() / (2 * eps) for e in np.eye(len(w))], axis=1)
        np.testing.assert_allclose(J, fdJ, atol=1e-8)


def _linear_problem(n: int = 40, seed: int = 9) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (n, 3))
    T = X @ np.array([[1.0, -2.0], [0.5, 0.0], [-1.0, 1.5]]) + np.array([0.3, -0.2]) + 0.1 * rng.standard_normal((n, 2))
    return X, T


def test_lm_matches_the_least_squares_solution_on_a_linear_model() -> None:
    X, T = _linear_problem()
    model = init_mlp(MLP(3, [], 2), np.random.default_rng(10))
    result = train("lm", model, TrainData(X, T), StopRule(goal=0.0, max_iter=50))
    A = np.column_stack([X, np.ones(len(X))])
    coef = np.linalg.lstsq(A, T, rcond=None)[0]  # (4, 2): weights then bias
    layer = model.layers[0]
    np.testing.assert_allclose(layer.weight.detach().numpy(), coef[:3].T, atol=1e-8)
    np.testing.assert_allclose(layer.bias.detach().numpy(), coef[3], atol=1e-8)
    assert result.final == pytest.approx(np.mean((A @ coef - T) ** 2), rel=1e-10)


def test_br_gamma_matches_the_evidence_fixed_point_of_bayesian_ridge() -> None:
    """On a linear model BR's alpha, beta, gamma are MacKay's evidence estimates (ridge evidence):
    sklearn's BayesianRidge with flat hyperpriors finds the same fixed point (its lambda/alpha is
    BR's alpha/beta), and gamma = sum_i l_i / (l_i + alpha/beta) over the eigenvalues of J'J."""
    X, T = _linear_problem(n=60)
    t = T[:, :1]
    net = FlatMLP((3, 1))
    w0 = np.random.default_rng(11).uniform(-1, 1, net.n_params)
    w, out = bayesian_regularisation(net, w0, X, t, StopRule(goal=0.0, max_iter=500, min_grad=0.0))
    alpha, beta, gamma = out.extra["alpha"], out.extra["beta"], out.extra["gamma"]

    A = np.column_stack([X, np.ones(len(X))])  # the bias is a weight like the others, penalised too
    eig = np.linalg.eigvalsh(A.T @ A)
    assert gamma == pytest.approx(np.sum(eig / (eig + alpha / beta)), rel=1e-6)

    ridge = BayesianRidge(fit_intercept=False, alpha_1=0.0, alpha_2=0.0, lambda_1=0.0, lambda_2=0.0, tol=1e-12, max_iter=10_000)
    ridge.fit(A, t[:, 0])
    assert alpha / beta == pytest.approx(ridge.lambda_ / ridge.alpha_, rel=1e-4)
    np.testing.assert_allclose(w, ridge.coef_, rtol=1e-5)
    ridge_gamma = np.sum(ridge.alpha_ * eig / (ridge.lambda_ + ridge.alpha_ * eig))
    assert gamma == pytest.approx(ridge_gamma, rel=1e-4)


def test_trace_inverse() -> None:
    rng = np.random.default_rng(12)
    M = rng.standard_normal((6, 6))
    A = M @ M.T + 0.1 * np.eye(6)
    assert trace_inverse(A) == pytest.approx(np.trace(np.linalg.inv(A)), rel=1e-10)


class _Quadratic:
    """0.5 (w - c)' H (w - c), H symmetric positive definite."""

    def __init__(self, dim: int, seed: int) -> None:
        rng = np.random.default_rng(seed)
        M = rng.standard_normal((dim, dim))
        self.H = M @ M.T + dim * np.eye(dim)
        self.c = rng.standard_normal(dim)

    def value(self, w: np.ndarray) -> float:
        d = w - self.c
        return float(0.5 * d @ self.H @ d)

    def value_and_grad(self, w: np.ndarray) -> tuple[float, np.ndarray]:
        return self.value(w), self.H @ (w - self.c)


def test_scg_minimises_a_quadratic_in_about_dim_steps() -> None:
    """On a quadratic, SCG is conjugate gradient: exact minimum in ~dim iterations."""
    q = _Quadratic(5, seed=13)
    w, out = rules.scg(q, np.zeros(5), StopRule(goal=1e-20, max_iter=20, min_grad=0.0))
    np.testing.assert_allclose(w, q.c, atol=1e-6)
    assert out.iterations <= 10


def test_bfgs_finds_the_rosenbrock_minimum() -> None:
    class Rosenbrock:
        def value(self, w):
            return float((1 - w[0]) ** 2 + 100 * (w[1] - w[0] ** 2) ** 2)

        def value_and_grad(self, w):
            g = np.array([-2 * (1 - w[0]) - 400 * w[0] * (w[1] - w[0] ** 2), 200 * (w[1] - w[0] ** 2)])
            return self.value(w), g

    w, out = rules.bfgs(Rosenbrock(), np.array([-1.2, 1.0]), StopRule(goal=0.0, max_iter=1000))
    np.testing.assert_allclose(w, [1.0, 1.0], atol=1e-4)
    assert out.history[-1] < 1e-8


def test_rprop_first_step_is_delta0_against_the_gradient_sign() -> None:
    q = _Quadratic(4, seed=14)
    w0 = np.zeros(4)
    _, g = q.value_and_grad(w0)
    w1, _ = rules.rprop(q, w0, StopRule(goal=0.0, max_iter=1, min_grad=0.0))
    np.testing.assert_allclose(w1 - w0, -0.07 * np.sign(g))


def test_gdx_adapts_its_learning_rate() -> None:
    q = _Quadratic(3, seed=15)
    w, out = rules.gdx(q, np.ones(3) * 5, StopRule(goal=0.0, max_iter=200, min_grad=0.0), rules.GDXOptions(lr=1e-3))
    assert out.history[-1] < 1e-3 * out.history[0]
    assert out.extra["lr"] != 1e-3  # grew while steps improved, shrank after overshoots


def test_bad_training_data_is_rejected() -> None:
    X, T, _ = _blobs()
    X = X.copy()
    X[0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        TrainData(X, T)
    with pytest.raises(ValueError, match=r"\(N, n_in\)"):
        TrainData(X[:, :, None], T)
