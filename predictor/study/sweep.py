"""The sweep of the dissertation's study: every (split, repeat, method, architecture) cell.

One *run* trains one network from its own seeds and scores it on its test set. Runs are
independent (each re-derives the corruption, split and initial weights from the study seed with
``numpy.random.SeedSequence(seed, spawn_key=...)``), so they can be executed in any order or in
parallel and still give the same numbers.

Protocol of one repeat r, for each split kind:

1. corrupt the raw inputs (a rate drawn uniformly from [0, 3%], :func:`~predictor.study.data.corrupt`),
   the same corruption for both split kinds of repeat r;
2. split 70/30 (by sample, or by instance stratified by class);
3. scale to [-1, 1] with the min/max of the training rows;
4. per method and architecture: initialise (Nguyen–Widrow; the same weights for every method),
   train with the method's stopping rule, score the test set: MSE, MAE, prediction rate
   (argmax of the outputs), and for the instance split the per-instance rate by majority vote.

BPnet uses 64 samples of its own (45 drawn from the training side, 19 from the test side),
sigmoid outputs and an MAE goal. The Elman network sees each instance as a sequence of its 15
samples; its loss and score cover only the training (test) positions.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from joblib import Parallel, delayed
from tqdm.auto import tqdm

from predictor.datasets import LPDataset
from predictor.models import MLP, Elman, init_elman, init_mlp
from predictor.study import dissertation as ref
from predictor.study.data import (
    CORRUPTION_MAX,
    MinMaxScaler,
    Samples,
    Split,
    corrupt,
    majority_vote,
    one_hot,
    split_by_instance,
    split_by_sample,
)
from predictor.trainers import SequenceData, StopRule, TrainData, train

__all__ = ["Run", "StudyConfig", "StudyResult", "arch_name", "iter_runs", "run_one", "run_study"]

SPLIT_KINDS = ("sample", "instance")

# spawn keys: (purpose, repeat, ...) so that no two purposes share a stream
_CORRUPTION, _SPLIT, _INIT, _TRAIN, _BPNET = 1, 2, 3, 4, 5


def arch_name(hidden: tuple[int, ...]) -> str:
    """``(10, 8, 5, 4)`` -> ``"10-8-5-4"``."""
    return "-".join(str(h) for h in hidden)


@dataclass(frozen=True)
class StudyConfig:
    """What the sweep runs.

    Attributes:
        repeats: repeats R of every cell.
        seed: study seed; every random draw derives from it.
        architectures: hidden-layer lists of the MLP methods.
        algorithms: the full-batch MLP trainers (registry names).
        repeats_by_method: fewer repeats for named methods (e.g. {"lm": 3}); the rest use ``repeats``.
        splits: split kinds, from ("sample", "instance").
        test_fraction: the test share of each split (0.3).
        goal: training MSE goal of the MLP trainers and of the Elman network.
        max_iter: iteration limit of every trainer (MATLAB epochs; BPnet passes).
        bpnet: run the BPnet-style trainer over ``architectures``.
        bpnet_samples: samples BPnet uses in all (split 70/30 like the rest).
        bpnet_goal: BPnet's training MAE goal.
        elman_architectures: hidden sizes of the Elman network (single layer); () to skip.
    """

    repeats: int = 10
    seed: int = 2015
    architectures: tuple[tuple[int, ...], ...] = ref.ARCHITECTURES
    algorithms: tuple[str, ...] = ref.ALGORITHMS
    repeats_by_method: dict[str, int] = field(default_factory=dict)
    splits: tuple[str, ...] = SPLIT_KINDS
    test_fraction: float = 0.3
    goal: float = 0.01
    max_iter: int = 1000
    bpnet: bool = True
    bpnet_samples: int = 64
    bpnet_goal: float = 0.01
    elman_architectures: tuple[tuple[int, ...], ...] = ref.ELMAN_ARCHITECTURES

    def __post_init__(self) -> None:
        if self.repeats < 1:
            raise ValueError(f"repeats must be >= 1, got {self.repeats}")
        unknown = set(self.splits) - set(SPLIT_KINDS)
        if unknown:
            raise ValueError(f"unknown split kinds {sorted(unknown)}; known: {SPLIT_KINDS}")
        if not 0 < self.test_fraction < 1:
            raise ValueError(f"test_fraction must be in (0, 1), got {self.test_fraction}")
        if any(len(h) != 1 for h in self.elman_architectures):
            raise ValueError("Elman architectures have one hidden layer each")

    def repeats_of(self, method: str) -> int:
        return min(self.repeats, self.repeats_by_method.get(method, self.repeats))

    def methods(self) -> list[tuple[str, tuple[tuple[int, ...], ...]]]:
        """(method, architectures) pairs in report order."""
        out = [(a, self.architectures) for a in self.algorithms]
        if self.bpnet:
            out.append(("bpnet", self.architectures))
        if self.elman_architectures:
            out.append(("elman", self.elman_architectures))
        return out


@dataclass(frozen=True)
class Run:
    """One cell of the sweep to train and score."""

    split: str
    repeat: int
    method: str
    hidden: tuple[int, ...]


def iter_runs(config: StudyConfig) -> Iterator[Run]:
    """Every run of the study: the methods with the most repeats first, repeat by repeat within
    each group, so that a sweep cut short leaves whole repeats behind."""
    methods = config.methods()
    for n_repeats in sorted({config.repeats_of(m) for m, _ in methods}, reverse=True):
        group = [(m, archs) for m, archs in methods if config.repeats_of(m) == n_repeats]
        for repeat in range(n_repeats):
            for method, archs in group:
                for split in config.splits:
                    for hidden in archs:
                        yield Run(split, repeat, method, hidden)


def _rng(config: StudyConfig, *key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(config.seed, spawn_key=key))


@dataclass(frozen=True)
class _Prepared:
    split: Split
    X: np.ndarray  # (N, 6) corrupted, scaled with the training rows' min/max
    T: np.ndarray  # (N, K) one-hot
    corruption_rate: float


def _prepare(samples: Samples, config: StudyConfig, run: Run) -> _Prepared:
    rng = _rng(config, _CORRUPTION, run.repeat)
    rate = float(rng.uniform(0.0, CORRUPTION_MAX))
    X, _ = corrupt(samples.X, rate, rng)
    split_rng = _rng(config, _SPLIT, run.repeat, SPLIT_KINDS.index(run.split))
    if run.split == "sample":
        split = split_by_sample(len(X), config.test_fraction, split_rng)
    else:
        split = split_by_instance(samples, config.test_fraction, split_rng)
    scaler = MinMaxScaler.fit(X[split.train])
    return _Prepared(split, scaler.transform(X), one_hot(samples.y, len(samples.classes)), rate)


def _scores(out: np.ndarray, T: np.ndarray, y: np.ndarray) -> dict[str, float]:
    pred = out.argmax(axis=1)
    return {
        "test_mse": float(np.mean((out - T) ** 2)),
        "test_mae": float(np.mean(np.abs(out - T))),
        "rate": 100.0 * float(np.mean(pred == y)),
    }


def run_one(samples: Samples, config: StudyConfig, run: Run) -> dict[str, object]:
    """Train and score one cell; a flat record (one CSV row).

    A run whose training breaks down numerically (a non-finite performance, a singular system)
    is recorded with ``stop = "error: ..."`` and NaN scores rather than ending the sweep.
    """
    try:
        return _run_one(samples, config, run)
    except (FloatingPointError, np.linalg.LinAlgError) as exc:
        nan = float("nan")
        return {"split": run.split, "repeat": run.repeat, "method": run.method, "arch": arch_name(run.hidden),
                "n_params": 0, "corruption_rate": nan, "test_mse": nan, "test_mae": nan, "rate": nan,
                "train_perf": nan, "iterations": 0, "stop": f"error: {exc}", "n_train": 0, "n_test": 0,
                "rate_instance": nan, "seconds": nan}


def _run_one(samples: Samples, config: StudyConfig, run: Run) -> dict[str, object]:
    torch.set_num_threads(1)
    prep = _prepare(samples, config, run)
    split = prep.split
    n_out = len(samples.classes)
    init_rng = _rng(config, _INIT, run.repeat, SPLIT_KINDS.index(run.split), *run.hidden)
    train_rng = _rng(config, _TRAIN, run.repeat, SPLIT_KINDS.index(run.split), *run.hidden)
    start = time.perf_counter()
    if run.method == "elman":
        record = _run_elman(samples, config, run, prep, init_rng, train_rng)
    else:
        if run.method == "bpnet":
            pick = _rng(config, _BPNET, run.repeat, SPLIT_KINDS.index(run.split))
            n_train = int(round((1 - config.test_fraction) * config.bpnet_samples))
            train_rows = np.sort(pick.choice(split.train, size=n_train, replace=False))
            test_rows = np.sort(pick.choice(split.test, size=config.bpnet_samples - n_train, replace=False))
            model = init_mlp(MLP(6, run.hidden, n_out, output="sigmoid"), init_rng)
            stop = StopRule(goal=config.bpnet_goal, max_iter=config.max_iter)
        else:
            train_rows, test_rows = split.train, split.test
            model = init_mlp(MLP(6, run.hidden, n_out), init_rng)
            stop = StopRule(goal=config.goal, max_iter=config.max_iter)
        result = train(run.method, model, TrainData(prep.X[train_rows], prep.T[train_rows]), stop, train_rng)
        with torch.no_grad():
            out = model(torch.as_tensor(prep.X[test_rows])).numpy()
        record = {**_scores(out, prep.T[test_rows], samples.y[test_rows]), "train_perf": result.final,
                  "iterations": result.iterations, "stop": result.stop, "n_train": len(train_rows),
                  "n_test": len(test_rows)}
        record["rate_instance"] = _instance_rate(out, samples, test_rows) if run.split == "instance" else float("nan")
        record["n_params"] = sum(p.numel() for p in model.parameters())
    n_params = int(record.pop("n_params"))
    return {
        "split": run.split, "repeat": run.repeat, "method": run.method, "arch": arch_name(run.hidden),
        "n_params": n_params, "corruption_rate": prep.corruption_rate, **record,
        "seconds": time.perf_counter() - start,
    }


def _instance_rate(out: np.ndarray, samples: Samples, rows: np.ndarray) -> float:
    groups, vote = majority_vote(out.argmax(axis=1), out, samples.instance[rows])
    return 100.0 * float(np.mean(vote == samples.instance_labels[groups]))


def _run_elman(samples, config, run, prep: _Prepared, init_rng, train_rng) -> dict[str, object]:
    n, t = samples.n_instances, samples.window
    X = prep.X.reshape(n, t, -1)
    T = prep.T.reshape(n, t, -1)
    is_train = np.zeros(n * t, dtype=bool)
    is_train[prep.split.train] = True
    model = init_elman(Elman(6, run.hidden[0], len(samples.classes)), init_rng)
    result = train("elman", model, SequenceData(X, T, is_train.reshape(n, t)), StopRule(config.goal, config.max_iter), train_rng)
    with torch.no_grad():
        out = model(torch.as_tensor(X)).numpy().reshape(n * t, -1)
    rows = prep.split.test
    record = {**_scores(out[rows], prep.T[rows], samples.y[rows]), "train_perf": result.final,
              "iterations": result.iterations, "stop": result.stop, "n_train": len(prep.split.train),
              "n_test": len(rows), "n_params": sum(p.numel() for p in model.parameters())}
    record["rate_instance"] = _instance_rate(out[rows], samples, rows) if run.split == "instance" else float("nan")
    return record


@dataclass(frozen=True)
class StudyResult:
    """All run records and the sweep's wall time.

    Attributes:
        wall_seconds: wall time of the sweep (s); with a resumed journal, this invocation's
            time plus the journalled runs' own times.
        resumed: runs taken from the journal instead of being trained again.
    """

    config: StudyConfig
    records: list[dict[str, object]]
    wall_seconds: float
    source: str
    jobs: int
    resumed: int = 0


def _key(run: Run) -> tuple[str, int, str, str]:
    return (run.split, run.repeat, run.method, arch_name(run.hidden))


def _read_journal(path: Path) -> dict[tuple[str, int, str, str], dict[str, object]]:
    done = {}
    for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            done[(rec["split"], int(rec["repeat"]), rec["method"], rec["arch"])] = rec
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{path}:{lineno}: not a run record: {exc}") from None
    return done


def run_study(
    data: LPDataset,
    config: StudyConfig = StudyConfig(),
    jobs: int = 1,
    progress: bool = True,
    journal: Path | None = None,
) -> StudyResult:
    """Run every cell of the study on ``data``; ``jobs`` > 1 runs cells in parallel processes.

    With a ``journal`` (a JSON-lines file), each finished run is appended to it, and runs already
    in it are not trained again: an interrupted sweep resumes where it stopped. The journal must
    come from the same configuration and data (the caller's responsibility).
    """
    samples = Samples.of(data)
    planned = list(iter_runs(config))
    done = _read_journal(journal) if journal is not None and journal.is_file() else {}
    todo = [r for r in planned if _key(r) not in done]
    start = time.perf_counter()
    # on a terminal only (disable=None), and wiped when done, as every command's progress is
    bar = tqdm(total=len(todo), desc="reproduce", unit="run", leave=False, disable=None if progress else True)
    fresh: list[dict[str, object]] = []
    sink = journal.open("a", encoding="utf-8") if journal is not None else None
    try:
        if jobs <= 1:
            work: Iterator[dict[str, object]] = (run_one(samples, config, r) for r in todo)
        else:
            work = Parallel(n_jobs=jobs, return_as="generator_unordered")(delayed(run_one)(samples, config, r) for r in todo)
        for record in work:
            fresh.append(record)
            if sink is not None:
                sink.write(json.dumps(record) + "\n")
                sink.flush()
            bar.update()
    finally:
        bar.close()
        if sink is not None:
            sink.close()
    by_key = {**{k: done[k] for k in map(_key, planned) if k in done},
              **{(r["split"], r["repeat"], r["method"], r["arch"]): r for r in fresh}}
    records = [by_key[_key(r)] for r in planned]
    resumed = len(planned) - len(todo)
    earlier = float(np.nansum([float(by_key[_key(r)]["seconds"]) for r in planned if _key(r) in done]))
    return StudyResult(config, records, time.perf_counter() - start + earlier, data.source, jobs, resumed)
