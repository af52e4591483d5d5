"""The default service model: the IR detector's warm start, fitted from twin data only, the same
model for every run.

Every mission with the predictor service starts from it unless it names another model (or
``model: null``, a cold start), so a user fits nothing and the service does not spend the first
part of a run flagging healthy readings while its classifier has not yet trained. The recipe
(:data:`RECIPE`) generates the IR dataset (``celltwin dataset ir``) at a fixed seed and runs the
bundled missions with IR faults at seeds of their own (the raw readings, before the masker, and
their ground truth), then fits the IR watcher on both (:func:`predictor.service.fit.fit_ir`) and
calibrates its threshold on further runs at other seeds (:func:`calibrate`). The
dataset is the same bytes for any number of workers, each mission run is a function of its seed,
and the fit is seeded, so the arrays are the same too, which the file's digest shows. The file
shipped with the package, :data:`predictor.bundled.DEFAULT_SERVICE_MODEL`, is what ``celltwin
service-model`` wrote on earlier code: rebuilt on later code the recipe's model found fewer of
the no-map path's failed values (docs/service.md, "The no-map path's floor"), so the shipped
file was kept, and the command's file differs from it. It holds the IR watcher's learned arrays only: a mission that loads it
keeps its own streams and every setting of its own and of the code
(:func:`predictor.service.store.load_service`).

None of its seeds is one that a bench or a test reports (``bench/ir_detect.py``: 1-6 held out,
101-106 tuning, 17 the default mission; ``bench/service.py``: dataset seeds 1-3, mission seeds
21-73 and 101-108).

It lives in ``missions`` because it drives the twin; the predictor only reads the file.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import typer

from common.streams import IR
from missions.datasets_agv import generate_ir
from missions.evaluation import evaluate, with_changes
from missions.files import bundled
from missions.parallel import run_tasks
from missions.runner import load_mission
from predictor.service import PredictorService, save_service
from predictor.service.fit import fit_ir
from predictor.service.ir_features import certain

__all__ = ["RECIPE", "ServiceRecipe", "build_service_model", "register"]


@dataclass(frozen=True)
class ServiceRecipe:
    """How the default service model is made."""

    episodes: int = 240
    """Episodes of the IR dataset (``celltwin dataset ir``)."""
    dataset_seed: int = 11
    """Its seed."""
    missions: tuple[str, ...] = ("obstacle_detection", "service_drift", "service_ir", "shift")
    """Bundled missions whose raw IR readings are added (every one with IR faults and the service)."""
    mission_seeds: tuple[int, ...] = (201, 202, 203, 204, 205, 206, 207, 208)
    """Each mission's seeds for the fit. On the tuning seeds of ``bench/ir_detect.py`` without the
    map, 8 seeds each against 3: 87.9% recall at 0.94% false alarms against 81.1% at 1.10% (the
    fitted classifier kept, before the threshold's calibration)."""
    calibration_seeds: tuple[int, ...] = (211, 212, 213, 214)
    """Each mission's seeds whose runs set the threshold (:func:`calibrate`)."""
    false_alarm: float = 0.004
    """False alarms per clean value the threshold is calibrated for on the calibration runs: below
    the service's budget (0.5%), chosen on the tuning seeds of ``bench/ir_detect.py`` without the
    map, where a threshold calibrated at 0.5% let 0.67% of the clean values through (86.8%
    recall) and one at 0.79 about 0.5% (85.9%)."""
    fit_seed: int = 0
    """The service's seed for the fit (the classifier's initial weights and batches)."""
    passes: int = 2
    """Replays of the readings (:func:`~predictor.service.fit.fit_ir`)."""
    final_steps: int = 1500
    """Adam steps of the final training (:func:`~predictor.service.fit.fit_ir`)."""

    def as_json(self) -> dict:
        d = asdict(self)
        return {**d, "missions": list(self.missions), "mission_seeds": list(self.mission_seeds),
                "calibration_seeds": list(self.calibration_seeds)}


RECIPE = ServiceRecipe()
"""The recipe of the shipped default model."""


def mission_readings(task: tuple[str, int]) -> dict[str, np.ndarray]:
    """The IR ring's observed readings (before any masking) and ground truth of bundled mission
    ``task[0]`` at seed ``task[1]``, run as the mission says but from a cold start (the model being
    built is not there yet; a mission's dropouts on the wheel commands need a masker)."""
    name, seed = task
    m = load_mission(bundled(name))
    m = with_changes(m, seed, **{"predictor.params": {**m.predictor.params, "model": None}})
    a = evaluate(m, mode="mask", arrays=True)["arrays"][IR.name]
    return {"observed": a["observed"], "failed": a["failed"]}


def runs_of(recipe: ServiceRecipe, seeds: tuple[int, ...], workers: int = 1) -> list[dict[str, np.ndarray]]:
    """Every recipe mission's readings at each of ``seeds`` (:func:`mission_readings`), in order."""
    return run_tasks(mission_readings, [(name, seed) for name in recipe.missions for seed in seeds], workers=workers)


def training_data(recipe: ServiceRecipe = RECIPE, workers: int = 1,
                  progress: Callable[[int], None] | None = None) -> dict[str, np.ndarray]:
    """The recipe's readings: ``observed`` (n, 8) counts, ``failed`` (n, 8), ``episode`` (n,)."""
    data = generate_ir(recipe.episodes, recipe.dataset_seed, workers=workers, progress=progress)
    runs = runs_of(recipe, recipe.mission_seeds, workers)
    observed, failed, episode = [data["observed"]], [data["failed"]], [data["episode"].astype(np.int64)]
    first = int(data["episode"].max()) + 1
    for i, r in enumerate(runs):
        observed.append(r["observed"])
        failed.append(r["failed"])
        episode.append(np.full(len(r["observed"]), first + i, dtype=np.int64))
    return {"observed": np.concatenate(observed).astype(float), "failed": np.concatenate(failed).astype(bool),
            "episode": np.concatenate(episode)}


def calibrate(service, runs: list[dict[str, np.ndarray]], false_alarm: float, passes: int = 3) -> float:
    """Set the IR classifier's threshold for ``false_alarm`` per clean value on ``runs`` replayed
    through ``service`` as a mission with the model runs them (observe, then learn; learning steps
    leave a loaded classifier alone): the quantile of the clean values' scores, where the classifier
    decides (not the readings :func:`~predictor.service.ir_features.certain` fails). The flags feed
    the next readings' features, so the replay runs ``passes`` times, each at the last threshold.
    The threshold set on the classifier's own training rows let 0.94% of the tuning runs' clean
    values through; returns the new one."""
    watcher = service.watcher(IR.name)
    learner = watcher.learner
    learner.loaded = True
    period = round(IR.period_ms * 1e6)
    for _ in range(passes):
        scores = []
        for r in runs:
            watcher.reset_history()
            for k, (z, failed) in enumerate(zip(r["observed"], r["failed"])):
                service.observe(IR.name, k * period, z)
                x = watcher.last_x
                if x is not None:
                    scores.append(learner.net.proba(x)[~failed & ~certain(x) & np.isfinite(z)])
                service.learn(IR.name, k * period, failed)
        learner.false_alarm = false_alarm
        learner.set_threshold(np.concatenate(scores))
    watcher.reset_history()
    return learner.threshold


def build_service_model(out: str | os.PathLike, recipe: ServiceRecipe = RECIPE, workers: int = 1,
                        progress: Callable[[int], None] | None = None) -> Path:
    """Make the recipe's readings, fit the IR watcher on them, save the model to ``out``."""
    data = training_data(recipe, workers, progress)
    service = PredictorService({"streams": [IR.name], "seed": recipe.fit_seed})
    fit = fit_ir(service, data["observed"], data["failed"], data["episode"], passes=recipe.passes,
                 final_steps=recipe.final_steps)
    threshold = calibrate(service, runs_of(recipe, recipe.calibration_seeds, workers), recipe.false_alarm)
    extra = {"training_data": "twin IR only", "recipe": recipe.as_json(), "readings": int(len(data["observed"])),
             "failed_values": int(data["failed"].sum()), "fitted_threshold": fit["threshold"], "threshold": threshold}
    return save_service(service, out, extra=extra)


def register(app: typer.Typer) -> None:
    """Add ``celltwin service-model`` to ``app``."""

    @app.command("service-model")
    def service_model(
        out: Path = typer.Option(..., "--out", help="Service model file to write (the shipped one: "
                                 "predictor/bundled/service_ir_twin.npz)."),
        workers: int = typer.Option(1, "--workers", min=1, help="Processes for the twin runs (same file for any number)."),
    ) -> None:
        """Build the default service model's recipe (the IR warm start) from twin data at its seeds.

        The shipped file was built by this recipe on earlier code and kept (docs/service.md); on
        this code the file differs from it."""
        path = build_service_model(out, workers=workers)
        typer.echo(f"wrote {path}")
