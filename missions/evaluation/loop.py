"""The predictor service in the loop of a mission, scored per stream from the Twin's own records.

:func:`evaluate` runs a mission with the service as its masker and computes what the service
did: a sink (:class:`StageRecorder`) keeps every stage of each scored stream (:data:`SCORED`: all five), a
tap on the fault layer (:class:`TruthTap`) keeps the per-value ground truth of each value
(``FaultLayer.last_truth``, which never reaches the service unless the mission's ``learn`` is
on), and a probe keeps the robot's true position for the RMS distance from the model path.
:func:`score_stream` is the per-stream scoring on plain arrays; :func:`pool` adds the counts of
several runs' scores.
"""

from __future__ import annotations

import math
import time
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from cell.probes import Probe
from cell.twin import Twin
from common.events import Event
from common.streams import (CATALOGUE, ENCODERS, GRASP_EVENTS, IR, JOINT_CMD, PHASE_EVENTS, PREDICTOR_EVENTS, STAGES,
                            WHEEL_CMD, WRENCH, stream as catalogue_stream)
from faults.registry import fault_kinds
from logs.detection import noise_and_span
from logs.sink import RunInfo, Sink, TeeSink
from missions.runner import build_twin, run_info, with_changes
from missions.schema import Mission
from predictor.datasets import LP1_CLASSES
from predictor.maskers import FlagOnly
from predictor.service import PredictorService
from predictor.service.scoring import against_world, confusion, detectable, detection, path_rms, side_accuracy
from robots.trajectories import SEQUENCES, unicycle_poses

__all__ = ["SCORED", "MapExpectation", "NoiseFree", "StageRecorder", "TimedMasker", "TruthTap", "detectable_values", "evaluate",
           "model_path", "pool", "score_stream", "service_of", "with_changes"]

SCORED: dict[str, str] = {IR.name: "ir", WHEEL_CMD.name: "wheel", WRENCH.name: "wrench", ENCODERS.name: "encoders",
                          JOINT_CMD.name: "joint"}
"""The streams :func:`evaluate` scores: name -> key of its figures. The noise of a healthy value
and the span of the valid range come from :func:`logs.detection.noise_and_span`, as the run
summary's do; what differs is the truth: here the fault layer's per-value ``last_truth`` (a value
is failed where a fault changed it), there every value of an occurrence's span on its targets."""


class TruthTap:
    """The fault layer, with the ground truth of every value it passed kept aside (for figures)."""

    def __init__(self, layer, streams: Sequence[str]) -> None:
        self.layer, self.streams = layer, set(streams)
        self.truth: dict[str, list[tuple[int, np.ndarray, np.ndarray]]] = {s: [] for s in streams}

    def apply(self, stream, t_ns, value):
        out = self.layer.apply(stream, t_ns, value)
        if stream in self.streams:
            failed, kind = self.layer.last_truth(stream)
            self.truth[stream].append((t_ns, failed.copy(), kind.copy()))
        return out

    def last_truth(self, stream):
        return self.layer.last_truth(stream)

    def counts(self):
        return self.layer.counts()


class StageRecorder:
    """A sink keeping the stages of some streams and the predictor's, grasp and skill-phase events."""

    def __init__(self, streams: Sequence[str]) -> None:
        self.values: dict[str, list[np.ndarray]] = {}
        self.times: dict[str, list[int]] = {}
        self.topics = {catalogue_stream(s).topic(stage) for s in streams for stage in STAGES}
        self.events: list[Event] = []

    def open(self, run: RunInfo) -> None:
        pass

    def write(self, topic: str, t_ns: int, value: np.ndarray) -> None:
        if topic in self.topics:
            self.values.setdefault(topic, []).append(np.array(value, copy=True))
            self.times.setdefault(topic, []).append(t_ns)

    def event(self, event: Event) -> None:
        if event.topic in (PREDICTOR_EVENTS, GRASP_EVENTS, PHASE_EVENTS):
            self.events.append(event)

    def close(self, status: str) -> None:
        pass

    def stage(self, stream: str, stage: str) -> np.ndarray:
        return np.array(self.values.get(f"{stream}/{stage}", []))


class TimedMasker:
    """The service as a masker, timing each ``observe`` of its streams (ns, per stream, appended
    to ``times``): for a registered stream the service's ``mask`` is its ``observe``'s masked
    value and flags, and the time is that of the ``observe`` alone (the service's cost, not
    this wrapper's); every other call goes to the service. ``masker``: the service."""

    def __init__(self, service: PredictorService, times: dict[str, list[int]]) -> None:
        self.masker, self.times, self.streams = service, times, frozenset(service.streams)
        self._observe = service.observe

    def mask(self, stream: str, t_ns: int, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if stream not in self.streams:
            return self.masker.mask(stream, t_ns, value)
        clock = time.perf_counter_ns
        t0 = clock()
        v = self._observe(stream, t_ns, value)
        self.times.setdefault(stream, []).append(clock() - t0)
        return v.masked, v.failed

    def take_events(self):
        return self.masker.take_events()

    def plan(self, stream, t_ns, desired) -> None:
        self.masker.plan(stream, t_ns, desired)

    def expect(self, stream, t_ns, expected, std) -> None:
        self.masker.expect(stream, t_ns, expected, std)

    def feedback(self, topic, t_ns, truth) -> None:
        self.masker.feedback(topic, t_ns, truth)


class MapExpectation:
    """A hook giving the service the IR reading the twin predicts from the robot's pose and the
    map (the ring's noise-free mean counts), just before the step after which the ring is read.

    The pose is the simulator's own, one physics step before the reading: the bound that a
    localisation good to a fraction of a millimetre would give (see docs/service.md).
    """

    def __init__(self, service: PredictorService, std: float = 0.0) -> None:
        self.service, self.std = service, std

    def before_step(self, twin: Twin) -> None:
        agv = next(u for u in twin.units if u.name == "agv")
        steps = next(slot.steps for slot in agv.sensors if slot.sensor.stream == IR.name)
        nxt = twin.world.tick + 1
        if nxt % steps == 0:
            self.service.expect(IR.name, nxt * twin.world.dt_ns, agv.ir.mean_counts(), self.std)

    def after_step(self, twin: Twin) -> None:
        pass


class NoiseFree:
    """A hook keeping the IR ring's noise-free reading at the simulator's pose after every IR
    reading (the same step's pose): the reference for recall against the expected reading
    rather than against one noisy healthy sample."""

    def __init__(self, agv) -> None:
        self.agv = agv
        self.steps = next(slot.steps for slot in agv.sensors if slot.sensor.stream == IR.name)
        self.values: list[np.ndarray] = []

    def before_step(self, twin: Twin) -> None:
        pass

    def after_step(self, twin: Twin) -> None:
        if twin.world.tick % self.steps == 0:
            self.values.append(self.agv.ir.mean_counts())


def service_of(masker) -> PredictorService | None:
    """The predictor service behind a masker and the wrappers around it (``mode: flag``'s
    :class:`predictor.maskers.FlagOnly`, a :class:`TimedMasker`), or None."""
    while not isinstance(masker, PredictorService) and hasattr(masker, "masker"):
        masker = masker.masker
    return masker if isinstance(masker, PredictorService) else None


def model_path(agv, rows_per_row: int = 40) -> np.ndarray:
    """The kinematic model's path of an AGV unit on its sequence, densely sampled ((m, 2) m)."""
    spec = agv.spec
    rows = np.asarray(SEQUENCES[spec.sequence].rows, dtype=float)
    dense = np.repeat(rows / rows_per_row, rows_per_row, axis=0)
    return unicycle_poses(dense, spec.robot.axle_width, spec.start)[:, :2]


def score_stream(stream: str, true: np.ndarray, observed: np.ndarray, flags: np.ndarray, failed: np.ndarray,
                 kind: np.ndarray) -> dict[str, Any]:
    """The detection figures of one scored stream (:data:`SCORED`), one row per value: recall on
    the detectable failed values (error above ``min(3 noise, 2% of the span)``), precision, false
    alarms per clean value and per reading, the undetectable ones apart, and per fault kind
    (``kind``: indices into :func:`faults.registry.fault_kinds`)."""
    return detection(flags, failed, detectable_values(stream, true, observed, failed), kind, fault_kinds())


def detectable_values(stream: str, true: np.ndarray, observed: np.ndarray, failed: np.ndarray) -> np.ndarray:
    """The failed values of a scored stream (:data:`SCORED`) whose error exceeds ``min(3 noise,
    2% of the span)``: those a detector can be asked to find."""
    noise, span = noise_and_span(stream, true)
    return detectable(true, observed, failed, noise, span)


def evaluate(mission: Mission, mode: Optional[str] = None, map_expectation: bool = False,
             service: PredictorService | None = None, source: str | None = None, arrays: bool = False,
             sink: Sink | None = None, times: dict[str, list[int]] | None = None) -> dict[str, Any]:
    """Run ``mission`` (``mode`` overrides its ``predictor.mode``) and return its figures: detection
    on each scored stream (:data:`SCORED`), obstacle side, RMS distance from the model path, grasp verdicts. With
    ``arrays``, also the stages and ground truth of each scored stream under
    ``arrays[stream]`` (``true``, ``observed``, ``masked``, ``flags``, ``failed``, ``fault``: one
    row per value; in mode off the flags are the pass-through's; for the IR ring of an AGV also
    ``world``, its noise-free reading), a dataset of the run.

    ``service``: the masker in modes flag and mask (default: the mission's own); ``sink``: a
    further sink given every record and event; ``times``: where to append, per
    stream, the time (ns) of each ``observe`` of the service in the loop (``service`` or the
    mission's own; :class:`TimedMasker`)."""
    if mode is not None:
        mission = with_changes(mission, **{"predictor.mode": mode})
    streams = tuple(SCORED)
    recorder = StageRecorder(streams)
    twin = build_twin(mission, sink=recorder if sink is None else TeeSink(recorder, sink), source=source)
    if mission.predictor.mode != "off" and (service is not None or times is not None):
        own = service if service is not None else service_of(twin.masker)  # the mission's own service
        if own is not None:
            masker = own if times is None else TimedMasker(own, times)
            twin.masker = FlagOnly(masker) if mission.predictor.mode == "flag" else masker
    svc = service_of(twin.masker)
    tap = TruthTap(twin.faults, streams)
    twin.faults = tap
    world = twin.world
    agv = next((u for u in twin.units if u.name == "agv"), None)
    hooks = []
    probe = noise_free = None
    if agv is not None:
        probe = Probe(lambda t: agv.robot.pose()[:2].copy(), every=max(1, round(0.05 / world.dt_s)))
        hooks.append(probe)
        if map_expectation and svc is not None:
            hooks.insert(0, MapExpectation(svc))
        noise_free = NoiseFree(agv)
        hooks.append(noise_free)
    twin.hooks = (*twin.hooks, *hooks)
    try:
        start = time.perf_counter()
        ticks = twin.run_episode(run_info(mission, world.dt_ns), math.ceil(mission.max_duration_s / world.dt_s))
        wall = time.perf_counter() - start
        out: dict[str, Any] = {"mission": mission.name, "seed": mission.seed, "mode": mission.predictor.mode,
                               "ticks": ticks, "wall_s": wall, "status": twin.status}
        for name, key in SCORED.items():
            true = recorder.stage(name, "true")
            if not len(true):
                continue
            observed, masked, flags = (recorder.stage(name, s) for s in ("observed", "masked", "flags"))
            failed = np.array([f for _, f, _ in tap.truth[name]])
            kind = np.array([k for _, _, k in tap.truth[name]])
            if mission.predictor.mode == "off":
                flags = np.zeros_like(failed)
            out[key] = score_stream(name, true, observed, flags, failed, kind)
            if arrays:
                out.setdefault("arrays", {})[name] = {"true": true, "observed": observed, "masked": masked,
                                                      "flags": flags, "failed": failed, "fault": kind}
            if key == "ir" and noise_free is not None:
                # the misses against the noise-free reading (the scene without the sensor's noise)
                mean = np.array(noise_free.values)[: len(true)]
                found = detectable_values(name, true, observed, failed)
                split = out[key]["world"] = against_world(flags, found, failed, observed, true, mean)
                out[key]["noise_free_detectable"] = split["noise_free_detectable"]
                out[key]["noise_free_recall"] = split["noise_free_recall"]
                if arrays:
                    out["arrays"][name]["world"] = mean
            if key == "ir":
                out["side_masked"] = side_accuracy(true, masked, failed)
                out["side_observed"] = side_accuracy(true, observed, failed)
        if agv is not None and "localisation_error_m" in (summary := agv.summary()):
            out["localisation_error_mm"] = {k: 1e3 * v for k, v in summary["localisation_error_m"].items()}
            out["dead_reckoning_error_mm"] = {k: 1e3 * v for k, v in summary["dead_reckoning_error_m"].items()}
        if probe is not None and agv.spec.sequence is not None:
            out["rms_m"] = path_rms(np.array(probe.values), model_path(agv))
        verdicts = [e for e in recorder.events if e.topic == PREDICTOR_EVENTS and e.kind == "grasp_verdict"]
        staged = [e for e in recorder.events if e.topic == GRASP_EVENTS]
        out["grasp"] = {"verdicts": len(verdicts), "staged": len(staged)}
        if svc is not None:
            out["prequential"] = svc.report()
            monitor = bool(staged) and WRENCH.name in svc.streams
            if monitor and svc.classifier is None:
                out["grasp"]["unclassified"] = True
            elif monitor and svc.outcomes:  # the service's own pairing of verdicts with outcomes
                pred = [p or "normal" for p, _ in svc.outcomes]
                true = [t for _, t in svc.outcomes]
                classes = [*LP1_CLASSES, *sorted(set(true + pred) - set(LP1_CLASSES))]
                out["grasp"].update({"accuracy": float(np.mean([t == p for t, p in zip(true, pred)])),
                                     "judged": len(true), "classes": classes,
                                     "confusion": confusion(true, pred, classes)})
        return out
    finally:
        world.close()


def pool(results: Sequence[Mapping[str, Any]], key: str) -> dict[str, Any]:
    """The detection figures of several :func:`evaluate` results pooled under ``key`` (``ir``,
    ``wheel``, ...: :data:`SCORED`): recall and false alarms from the summed counts, per fault kind, the noise-free
    recall, and the summed :func:`predictor.service.scoring.against_world` counts."""
    size = next(CATALOGUE[name].size for name, k in SCORED.items() if k == key)
    tot = {"detectable": 0, "hit": 0, "clean": 0, "false": 0, "readings": 0, "false_readings": 0}
    per: dict[str, list[int]] = {}
    for r in results:
        d = r[key]
        tot["detectable"] += d["detectable"]
        tot["hit"] += round((d["recall"] or 0) * d["detectable"])
        clean = d["values"] - d["failed"]
        tot["clean"] += clean
        tot["false"] += round((d["false_alarm"] or 0) * clean)
        n_read = d["values"] // size
        tot["readings"] += n_read
        tot["false_readings"] += round((d["false_alarm_per_reading"] or 0) * n_read)
        if d.get("noise_free_detectable"):
            tot["nf_detectable"] = tot.get("nf_detectable", 0) + d["noise_free_detectable"]
            tot["nf_hit"] = tot.get("nf_hit", 0) + round(d["noise_free_recall"] * d["noise_free_detectable"])
        if "world" in d:
            w, pooled = d["world"], tot.setdefault("world", {"near_world": 0, "near_world_flagged": 0,
                                                              "far_detectable": 0, "far_hits": 0, "oracle_hits": 0,
                                                              "oracle_gates": []})
            for k in ("near_world", "near_world_flagged", "far_detectable", "far_hits", "oracle_hits"):
                pooled[k] += w[k]
            pooled["oracle_gates"].append(w["oracle_gate"])
        for kind, f in d.get("per_fault", {}).items():
            acc = per.setdefault(kind, [0, 0])
            acc[0] += round((f["recall"] or 0) * f["detectable"])
            acc[1] += f["detectable"]
    return {"recall": tot["hit"] / tot["detectable"] if tot["detectable"] else None, "detectable": tot["detectable"],
            "false_alarm": tot["false"] / tot["clean"] if tot["clean"] else None,
            "false_alarm_per_reading": tot["false_readings"] / tot["readings"] if tot["readings"] else None,
            "noise_free_recall": tot["nf_hit"] / tot["nf_detectable"] if tot.get("nf_detectable") else None,
            "noise_free_detectable": tot.get("nf_detectable", 0),
            "per_fault": {k: {"recall": h / n if n else None, "detectable": n} for k, (h, n) in per.items()},
            **({"world": _world(tot["world"], tot["detectable"])} if "world" in tot else {})}


def _world(pooled: dict, detectable: int) -> dict:
    """Pooled :func:`predictor.service.scoring.against_world` counts."""
    return {"near_world": pooled["near_world"], "near_world_flagged": pooled["near_world_flagged"],
            "far_detectable": pooled["far_detectable"],
            "recall_far": pooled["far_hits"] / pooled["far_detectable"] if pooled["far_detectable"] else None,
            "oracle_recall": pooled["oracle_hits"] / detectable if detectable else None,
            "oracle_gate": [min(pooled["oracle_gates"]), max(pooled["oracle_gates"])]}
