"""The service's grasp verdicts: LP windows replayed sample by sample through ``observe`` (of any
UCI problem, under the phase that serves it), the twin's staged grasp episodes run again with the
service as the Twin's masker, and a campaign mission's own approaches."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from common.streams import GRASP_EVENTS, JOINT_CMD, PHASE_EVENTS, PREDICTOR_EVENTS, WRENCH
from missions.datasets_lp1 import plan_tasks, run_instance
from missions.evaluation.loop import StageRecorder, evaluate, with_changes
from missions.schema import Mission
from predictor.datasets import LPDataset
from predictor.maskers import MASKERS
from predictor.service import PredictorService
from predictor.service.fit import fit_grasp
from predictor.service.grasp_problems import no_failure

__all__ = ["REPLAY_PHASES", "grasp_campaign", "grasp_cv", "grasp_loop", "grasp_replay", "lp_campaign",
           "lp_replay"]

REPLAY_PHASES = {1: "approach", 2: "transfer", 3: "transfer", 4: "place", 5: "place"}
"""The phase :func:`lp_replay` shares for each problem's file (LP5's windows are of both the
transfer and the place; the phase shared names problem 5 alone either way)."""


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


def lp_replay(service: PredictorService, windows: np.ndarray, problem: int) -> list[str | None]:
    """The service's problem-``problem`` verdict on each (15, 6) window of counts of that
    problem's file: the phase that serves it shared (naming that problem alone), then each window
    replayed as :func:`grasp_replay` does."""
    service.plan(PHASE_EVENTS, 0, {"phase": REPLAY_PHASES[problem], "problems": [problem]})
    period = round(WRENCH.period_ms * 1e6)
    out = []
    for k, w in enumerate(windows):
        t0 = (k + 1) * 100 * period
        service.trigger_window(t0)
        for j, sample in enumerate(w):
            service.observe(WRENCH.name, t0 + j * period, sample)
        (event,) = service.take_events()
        (verdict,) = [v for v in event.data["verdicts"] if v["problem"] == problem]
        out.append(verdict["class"])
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


def opened_window(recorder: StageRecorder, event, samples: int) -> np.ndarray:
    """The masked wrench samples of the window a verdict ``event`` closed ((samples, 6)): those
    from its ``window_start_ns`` on, as the service passed them on (not the classifier's input,
    which the grasp monitor may have repaired)."""
    topic = WRENCH.topic("masked")
    start = recorder.times[topic].index(event.data["window_start_ns"])
    return np.array(recorder.values[topic][start:start + samples])


def grasp_loop(classifier, instances: int, seed: int) -> dict[str, Any]:
    """The twin's staged grasp episodes (``celltwin dataset lp1``'s tasks for ``seed``) run again
    with the service, holding ``classifier``, as the Twin's masker: its own onset detection,
    window and verdict per episode ("normal" when no onset fired), against the staged class.
    ``agree``: per episode, whether the service's onset matched the robot's monitor: no window
    where the robot saw no failure, else the very window the robot recorded (the same samples
    passed on from the same onset)."""
    recorders: list[StageRecorder] = []

    def masker() -> PredictorService:
        service = PredictorService({"streams": [WRENCH.name, JOINT_CMD.name]})
        service.set_classifier(classifier)
        return service

    def sink() -> StageRecorder:
        recorders.append(StageRecorder((WRENCH.name,)))
        return recorders[-1]

    true, pred, agree = [], [], []
    for task in plan_tasks(instances, seed):
        instance = run_instance(task, masker=masker, sink=sink)  # the last one made is the kept draw's
        recorder = recorders[-1]
        events = [e for e in recorder.events if e.topic == PREDICTOR_EVENTS]
        fired = bool(events)
        if instance.detected:
            agree.append(fired and np.array_equal(opened_window(recorder, events[0], len(instance.window)),
                                                  instance.window))
        else:
            agree.append(not fired)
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


def lp_campaign(mission: Mission, seeds: Sequence[int]) -> dict[str, Any]:
    """A campaign ``mission`` whose outcomes are labelled per problem (``transfer_campaign``) at
    each seed, with the service the mission names (its default classifiers unless its params name
    others) as the Twin's masker, the arm's phase shared: per problem, the service's verdicts as it
    pairs them with the staged outcomes, an outcome whose phase opened no window read as the
    problem's no-failure class. ``true``/``pred`` per problem, ``windows`` (whether a verdict was
    paired), and each seed's report entries."""
    true: dict[int, list[str]] = {}
    pred: dict[int, list[str]] = {}
    windows: dict[int, list[bool]] = {}
    reports = {}
    for seed in seeds:
        m = with_changes(mission, seed)
        service = MASKERS["service"](dict(m.predictor.params))
        evaluate(m, mode="mask", service=service)
        pairing = service.watcher(WRENCH.name).pairing
        for problem, pairs in sorted(pairing.by_problem.items()):
            for (p, t), matched in zip(pairs, pairing.matched[problem]):
                true.setdefault(problem, []).append(t)
                pred.setdefault(problem, []).append(p if matched else no_failure(problem))
                windows.setdefault(problem, []).append(matched)
        reports[seed] = service.report()
    return {"true": true, "pred": pred, "windows": windows, "seeds": list(seeds), "reports": reports}
