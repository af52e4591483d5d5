"""The service's grasp verdicts: LP windows replayed sample by sample through ``observe``, the
twin's staged grasp episodes run again with the service as the Twin's masker, and a campaign
mission's own approaches."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from common.streams import GRASP_EVENTS, JOINT_CMD, PREDICTOR_EVENTS, WRENCH
from missions.datasets_lp1 import plan_tasks, run_instance
from missions.evaluation.loop import StageRecorder, evaluate, with_changes
from missions.schema import Mission
from predictor.datasets import LPDataset
from predictor.service import PredictorService
from predictor.service.fit import fit_grasp

__all__ = ["KeepingClassifier", "grasp_campaign", "grasp_cv", "grasp_loop", "grasp_replay"]


def grasp_replay(service: PredictorService, windows: np.ndarray) -> list[str | None]:
    """The service's verdict on each (15, 6) window of counts: its window triggered at the
    first sample (the onset as the file's robot chose it), then every sample observed."""
    period = round(WRENCH.period_ms * 1e6)
    out = []
    for k, w in enumerate(windows):
        t0 = k * 100 * period
        service.trigger_window(t0)
        for j, sample in enumerate(w):
            service.observe(WRENCH.name, t0 + j * period, sample)
        (event,) = service.take_events()
        out.append(event.data["class"])
    return out


def grasp_cv(data: LPDataset, repeats: int) -> tuple[list[str], list[str]]:
    """``RepeatedStratifiedKFold(5, repeats, random_state=0)`` over an LP file: per fold, the
    service's grasp classifier fitted on the training windows (seeded by the fold's index) and
    every test window replayed (:func:`grasp_replay`). The true and the predicted classes."""
    from sklearn.model_selection import RepeatedStratifiedKFold

    true, pred = [], []
    splitter = RepeatedStratifiedKFold(n_splits=5, n_repeats=repeats, random_state=0)
    for fold, (tr, te) in enumerate(splitter.split(data.windows, data.y)):
        svc = PredictorService({"streams": [WRENCH.name]})
        fit_grasp(svc, data.windows[tr], data.y[tr], data.classes, seed=fold)
        pred += grasp_replay(svc, data.windows[te])
        true += [data.classes[i] for i in data.y[te]]
    return true, pred


class KeepingClassifier:
    """A window classifier, keeping each window it is given (in ``windows``)."""

    def __init__(self, classifier) -> None:
        self.classifier, self.classes, self.windows = classifier, classifier.classes, []

    def predict_proba(self, windows):
        self.windows.extend(windows)
        return self.classifier.predict_proba(windows)


def grasp_loop(classifier, instances: int, seed: int) -> dict[str, Any]:
    """The twin's staged grasp episodes (``celltwin dataset lp1``'s tasks for ``seed``) run again
    with the service, holding ``classifier``, as the Twin's masker: its own onset detection,
    window and verdict per episode ("normal" when no onset fired), against the staged class.
    ``agree``: per episode, whether the service's onset matched the robot's monitor: no window
    where the robot saw no failure, else the very window the robot recorded (the same samples:
    the same onset)."""
    kept: list[KeepingClassifier] = []
    recorders: list[StageRecorder] = []

    def masker() -> PredictorService:
        kept.append(KeepingClassifier(classifier))
        service = PredictorService({"streams": [WRENCH.name, JOINT_CMD.name]})
        service.set_classifier(kept[-1])
        return service

    def sink() -> StageRecorder:
        recorders.append(StageRecorder(()))
        return recorders[-1]

    true, pred, agree = [], [], []
    for task in plan_tasks(instances, seed):
        instance = run_instance(task, masker=masker, sink=sink)  # the last ones made are the kept draw's
        windows, recorder = kept[-1].windows, recorders[-1]
        events = [e for e in recorder.events if e.topic == PREDICTOR_EVENTS]
        fired = bool(events)
        agree.append(np.array_equal(windows[0], instance.window) if instance.detected else not fired)
        true.append(instance.label)
        pred.append(events[0].data["class"] if fired else "normal")
    return {"true": true, "pred": pred, "agree": agree, "onset_agreement": float(np.mean(agree))}


def grasp_campaign(mission: Mission, classifier, seeds: Sequence[int], approaches: int,
                   mix: dict[str, int] | None = None) -> dict[str, Any]:
    """A grasp campaign ``mission`` (``approaches`` staged outcomes in ``mix``, one after another
    in one world) at each seed, with the service, holding ``classifier``, as the Twin's masker
    and learning on: its verdicts as the service itself pairs them with each approach's staged
    outcome (its prequential record), "normal" where no onset fired. A campaign does not draw
    again when a staged failure does not happen (the box misses the hand, the object breaks
    between two readings): ``matched`` marks the approaches whose outcome the robot's own
    detection rule confirmed (a failure detected, a normal approach not). RuntimeError when a
    seed's campaign did not run every approach."""
    true, pred, matched, verdicts = [], [], [], 0
    for seed in seeds:
        changes: dict[str, Any] = {"campaign.approaches": approaches, "max_duration_s": 3.0 * approaches}
        if mix is not None:
            changes["campaign.mix"] = dict(mix)
        m = with_changes(mission, seed, **changes)
        service = PredictorService()
        service.set_classifier(classifier)
        staged = StageRecorder(())
        result = evaluate(m, mode="mask", service=service, sink=staged)
        if result["grasp"]["staged"] != approaches or len(service.outcomes) != approaches:
            raise RuntimeError(f"{mission.name} seed {seed}: {result['grasp']['staged']} of {approaches} approaches ran")
        verdicts += result["grasp"]["verdicts"]
        for predicted, outcome in service.outcomes:
            true.append(outcome)
            pred.append(predicted or "normal")
        matched += [bool(e.data["detected"]) == (e.data["label"] != "normal")
                    for e in staged.events if e.topic == GRASP_EVENTS]
    return {"true": true, "pred": pred, "matched": matched, "verdicts": verdicts, "seeds": list(seeds)}
