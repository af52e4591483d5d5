"""Every stream's ``observe`` time in the mission loop, its wall time and its CPU time, beside a
filterpy step taken in the same loop; and a digest of every verdict, so that two versions of the
code can be shown to decide alike while one is timed against the other.

Protocol (printed with the figures):

* **Runs** (``--runs``, ``NAME:SEED,...``): by default the runs of ``bench/service.py``'s headline
  observe time, fewer of them: ``service_ir`` at seeds 21, 22 (``agv.localise: true``: the
  expected IR reading from the AGV's own localisation) and ``service_wheel`` at seeds 41, 42 (a
  cold service, as there), and the default mission ``shift`` at seed 17 (every stream: the arm's
  joint commands and wrench beside the AGV's); ``mode: mask``, learning on, each mission's own
  service otherwise (the shipped warm start; ``bench/service.py`` warm-starts its IR runs from a
  model it fits).
* **Time**: per ``observe`` of the service in the loop, the wall time (``perf_counter_ns``) and
  the CPU time of the thread (``thread_time_ns``: without the time the machine gave other
  processes, which on a shared machine is most of the wall time's tail); right after each, one
  filterpy ``KalmanFilter`` predict + update (one element, constant velocity) timed the same way:
  the baseline in the same process and the same loop (caches as cold as the observe's). Beside it
  the filterpy step back to back outside the loop (:func:`missions.evaluation.timing.filterpy_step_us`:
  warm caches). p50, p99 and the largest per stream, pooled over the runs; the headline pool is the
  localised IR and the wheel runs' calls, as ``bench/service.py``'s (every call where ``--runs``
  names none of them). The Twin's ``take_events`` calls (once per tick, after its sensors: where
  the grasp monitor classifies a window completed in the tick) are timed too, apart. The load
  average (``os.getloadavg``) before and after.
* **Digest**: the first 16 hex digits of a SHA-256 over every verdict (flags, masked, expected,
  score) and every event of every run, in order: equal digests, equal verdicts.

``--code DIR`` times the code of another checkout of the project (its packages imported instead
of this one's): run it for each version in turn, several rounds interleaved (the machine is
shared, and its speed moves from minute to minute). ``--record FILE`` keeps every call the Twin
made to the service (pickled); ``--replay FILE`` makes the same calls again, without the physics,
to the service each run's mission builds with the code timed, ``--rounds`` times: while the
verdicts are the same (the digest says so) the inputs are too, and the two versions' observe
times are compared on the very same calls with the caches as the service alone leaves them.
``--json FILE`` writes the figures and the protocol.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import math
import os
import pickle
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _code_root(argv: list[str]) -> Path:
    """The checkout named by ``--code`` (this one by default), read before anything is imported."""
    for i, a in enumerate(argv):
        if a == "--code" and i + 1 < len(argv):
            return Path(argv[i + 1]).resolve()
        if a.startswith("--code="):
            return Path(a.split("=", 1)[1]).resolve()
    return ROOT


CODE = _code_root(sys.argv)
sys.path.insert(0, str(CODE))

import numpy as np  # noqa: E402

from common.streams import IR  # noqa: E402
from missions.evaluation import with_changes  # noqa: E402
from missions.evaluation.loop import service_of  # noqa: E402
from missions.evaluation.timing import filterpy_step_us  # noqa: E402
from missions.files import bundled  # noqa: E402
from missions.runner import build_twin, load_mission, run_info  # noqa: E402
from predictor.service import PredictorService  # noqa: E402
from predictor.service.kalman import filterpy_twin  # noqa: E402

RUNS = (("service_ir", 21), ("service_ir", 22), ("service_wheel", 41), ("service_wheel", 42), ("shift", 17))
HEADLINE = ("service_ir", "service_wheel")
"""The missions whose calls make the headline pool (bench/service.py's localised IR and wheel runs)."""


class LoopTimer:
    """The service as the Twin's masker, each ``observe`` of its streams timed (wall and CPU ns)
    and followed by a filterpy predict + update timed the same way; every verdict hashed."""

    def __init__(self, service: PredictorService, digest, key: str, rows: list, calls: list | None = None,
                 takes: list | None = None) -> None:
        self.masker, self.digest, self.key, self.rows, self.calls = service, digest, key, rows, calls
        self.takes = [] if takes is None else takes
        """Per ``take_events`` call: (run, wall ns, CPU ns, events taken)."""
        self.streams = frozenset(service.streams)
        self.kf = filterpy_twin(IR.period_ms * 1e-3, 4e6, 25.0)
        self.z = np.array([[60.0]])

    def _keep(self, kind: str, stream, t_ns, data) -> None:
        if self.calls is not None:
            self.calls.append((kind, stream, t_ns, copy.deepcopy(data)))

    def mask(self, stream, t_ns, value):
        self._keep("mask", stream, t_ns, value)
        if stream not in self.streams:
            return self.masker.mask(stream, t_ns, value)
        wall, cpu = time.perf_counter_ns, time.thread_time_ns
        w0, c0 = wall(), cpu()
        v = self.masker.observe(stream, t_ns, value)
        w1, c1 = wall(), cpu()
        self.kf.predict()
        self.kf.update(self.z)
        w2, c2 = wall(), cpu()
        self.rows.append((self.key, stream, w1 - w0, c1 - c0, w2 - w1, c2 - c1))
        for a in (v.failed, v.masked, v.expected, v.score):
            a = np.ascontiguousarray(a)
            self.digest.update(a.dtype.str.encode() + a.tobytes())
        return v.masked, v.failed

    def take_events(self):
        self._keep("take_events", None, None, None)
        wall, cpu = time.perf_counter_ns, time.thread_time_ns
        w0, c0 = wall(), cpu()
        events = self.masker.take_events()
        self.takes.append((self.key, wall() - w0, cpu() - c0, len(events)))
        for e in events:
            self.digest.update(repr((e.topic, e.t_ns, e.kind, e.data)).encode())
        return events

    def plan(self, stream, t_ns, desired) -> None:
        self._keep("plan", stream, t_ns, desired)
        self.masker.plan(stream, t_ns, desired)

    def expect(self, stream, t_ns, expected, std) -> None:
        self._keep("expect", stream, t_ns, (expected, std))
        self.masker.expect(stream, t_ns, expected, std)

    def feedback(self, topic, t_ns, truth) -> None:
        self._keep("feedback", topic, t_ns, truth)
        self.masker.feedback(topic, t_ns, truth)


def _twin(name: str, seed: int, service: PredictorService | None):
    """The run's mission (mode mask; ``service_ir`` localised), its Twin and the service timed
    (``service``, or a cold one for ``service_wheel``, the mission's own otherwise)."""
    changes = {"log.sink": "none", "predictor.mode": "mask"}
    if name == "service_ir":
        changes["agv.localise"] = True
    mission = with_changes(load_mission(bundled(name)), seed, **changes)
    twin = build_twin(mission)
    if service is None:
        service = PredictorService() if name == "service_wheel" else service_of(twin.masker)
    return mission, twin, service


def run_once(name: str, seed: int, digest, rows: list, service: PredictorService | None = None,
             calls: list | None = None, takes: list | None = None) -> None:
    """One run of ``name`` at ``seed``, every observe timed into ``rows`` (and every call to the
    service kept in ``calls``, if given); ``service`` as in :func:`_twin`."""
    mission, twin, service = _twin(name, seed, service)
    twin.masker = LoopTimer(service, digest, f"{name}:{seed}", rows, calls, takes)
    twin.run_episode(run_info(mission, twin.world.dt_ns), math.ceil(mission.max_duration_s / twin.world.dt_s))


def replay_once(name: str, seed: int, calls: list, digest, rows: list, takes: list | None = None) -> None:
    """The calls of a recorded run made again to a fresh service of its mission, without the
    physics; each observe timed into ``rows`` (no filterpy step: its columns are 0)."""
    _, _, service = _twin(name, seed, None)
    timer = LoopTimer(service, digest, f"{name}:{seed}", [], takes=takes)
    streams, wall, cpu = timer.streams, time.perf_counter_ns, time.thread_time_ns
    for kind, stream, t_ns, data in calls:
        if kind == "mask" and stream in streams:
            w0, c0 = wall(), cpu()
            v = service.observe(stream, t_ns, data)
            w1, c1 = wall(), cpu()
            rows.append((timer.key, stream, w1 - w0, c1 - c0, 0, 0))
            for a in (v.failed, v.masked, v.expected, v.score):
                a = np.ascontiguousarray(a)
                digest.update(a.dtype.str.encode() + a.tobytes())
        else:
            replay_call(service, kind, stream, t_ns, data, timer.take_events)


def replay_call(service: PredictorService, kind: str, stream: str | None, t_ns: int, data, take_events) -> None:
    """A recorded call other than an observe made again: ``mask`` of a stream the service does
    not watch, ``take_events`` (through ``take_events()``), ``expect`` or any other masker call."""
    if kind == "mask":
        service.mask(stream, t_ns, data)
    elif kind == "take_events":
        take_events()
    elif kind == "expect":
        service.expect(stream, t_ns, *data)
    else:
        getattr(service, kind)(stream, t_ns, data)


def percentiles(values) -> list[float]:
    """p50 and p99 of times in ns, in us."""
    a = np.asarray(list(values), dtype=float)
    return [float(np.percentile(a, 50)) / 1e3, float(np.percentile(a, 99)) / 1e3]


def summary(rows: list, keep) -> dict:
    """Per-observe p50/p99 (us) of the rows ``keep`` selects: wall, CPU, and the filterpy step's."""
    picked = [r for r in rows if keep(r)]
    return {"calls": len(picked), "wall_us": percentiles(r[2] for r in picked), "cpu_us": percentiles(r[3] for r in picked),
            "wall_max_us": max(r[2] for r in picked) / 1e3, "cpu_max_us": max(r[3] for r in picked) / 1e3,
            "filterpy_wall_us": percentiles(r[4] for r in picked), "filterpy_cpu_us": percentiles(r[5] for r in picked)}


def taken(takes: list) -> dict:
    """The ``take_events`` calls' CPU times (us): all of them, and those that returned events
    (where the grasp monitor classifies the windows completed since the call before)."""
    if not takes:
        return {}
    with_events = [t[2] for t in takes if t[3]]
    return {"calls": len(takes), "cpu_us": percentiles(t[2] for t in takes), "with_events": len(with_events),
            "events_cpu_us": float(np.median(with_events)) / 1e3 if with_events else 0.0,
            "events_cpu_max_us": max(with_events) / 1e3 if with_events else 0.0}


def parse_runs(text: str) -> tuple[tuple[str, int], ...]:
    out = []
    for item in text.split(","):
        name, sep, seed = item.strip().partition(":")
        if not sep or not seed.strip().isdigit():
            raise SystemExit(f"error: --runs: expected NAME:SEED, got {item!r}")
        bundled(name)
        out.append((name, int(seed)))
    return tuple(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", help="NAME:SEED,... instead of the default runs")
    ap.add_argument("--code", help="another checkout of the project whose code is timed (default: this one)")
    ap.add_argument("--record", help="keep every call to the service of the runs in this file (pickled)")
    ap.add_argument("--replay", help="replay the calls --record kept, without the physics, instead of running")
    ap.add_argument("--rounds", type=int, default=1, help="times --replay makes every run's calls again")
    ap.add_argument("--json")
    args = ap.parse_args()
    load_before = os.getloadavg()
    digest, rows, takes = hashlib.sha256(), [], []
    if args.replay:
        recorded = pickle.loads(Path(args.replay).read_bytes())
        runs = tuple((name, seed) for name, seed, _ in recorded)
        for _ in range(args.rounds):
            digest = hashlib.sha256()  # every round's digest is the same: the last one is printed
            for name, seed, calls in recorded:
                replay_once(name, seed, calls, digest, rows, takes)
    else:
        runs = RUNS if args.runs is None else parse_runs(args.runs)
        recorded = []
        for name, seed in runs:
            calls = [] if args.record else None
            run_once(name, seed, digest, rows, calls=calls, takes=takes)
            recorded.append((name, seed, calls))
        if args.record:
            Path(args.record).write_bytes(pickle.dumps(recorded))
    warm = filterpy_step_us()
    load_after = os.getloadavg()
    pooled = "the IR and wheel runs"
    if not any(r[0].split(":")[0] in HEADLINE for r in rows):  # none of the runs is a headline one: pool them all
        pooled = "every run"
    headline = summary(rows, lambda r: pooled == "every run" or r[0].split(":")[0] in HEADLINE)
    streams = {s: summary(rows, lambda r, s=s: r[1] == s) for s in dict.fromkeys(r[1] for r in rows)}
    how = f"replayed without the physics from {args.replay}, {args.rounds} rounds" if args.replay else "in the loop"
    protocol = (f"runs {', '.join(f'{n}:{s}' for n, s in runs)} (mode mask, learning on), {how}; code {CODE}; "
                f"load {load_before[0]:.2f} before, {load_after[0]:.2f} after on {os.cpu_count()} cores")
    print(f"protocol: {protocol}")
    print(f"digest: {digest.hexdigest()[:16]}")
    h = headline
    base = h["filterpy_wall_us"][0] if not args.replay else warm  # replayed: no step in a loop
    loop = "" if args.replay else f"filterpy in the loop {h['filterpy_wall_us'][0]:.1f}, "
    print(f"observe p50: {h['wall_us'][0]:.1f} us (CPU {h['cpu_us'][0]:.1f}; {loop}filterpy back to back {warm:.1f})")
    print(f"observe p99: {h['wall_us'][1]:.1f} us (CPU {h['cpu_us'][1]:.1f})")
    print(f"observe p50 and p99 / filterpy's p50: {h['wall_us'][0] / base:.2f} and {h['wall_us'][1] / base:.2f}   (targets "
          f"1.05 and 5.3; the headline pool: {h['calls']} calls of {pooled})")
    for s, f in streams.items():
        print(f"  {s:<14} {f['calls']:6d} calls  wall p50 {f['wall_us'][0]:7.1f} p99 {f['wall_us'][1]:8.1f} us | CPU p50 "
              f"{f['cpu_us'][0]:7.1f} p99 {f['cpu_us'][1]:7.1f} us" + ("" if args.replay else
              f" | filterpy p50 {f['filterpy_wall_us'][0]:5.1f} us (wall p50 {f['wall_us'][0] / f['filterpy_wall_us'][0]:.2f}x,"
              f" p99 {f['wall_us'][1] / f['filterpy_wall_us'][0]:.2f}x it)") + f" | CPU max {f['cpu_max_us']:.0f} us")
    events = taken(takes)
    if events:
        print(f"  take_events    {events['calls']:6d} calls  CPU p50 {events['cpu_us'][0]:7.1f} p99 {events['cpu_us'][1]:8.1f} us;"
              f" the {events['with_events']} that returned events: CPU median {events['events_cpu_us']:.0f} us, max "
              f"{events['events_cpu_max_us']:.0f} us")
    if args.json:
        out = {"observe_p50_us": h["wall_us"][0], "observe_p99_us": h["wall_us"][1], "observe_cpu_us": h["cpu_us"],
               "filterpy_loop_us": h["filterpy_wall_us"], "filterpy_step_us": warm, "per_stream": streams,
               "take_events": events,
               "digest": digest.hexdigest()[:16], "protocol": protocol, "load_before": load_before, "load_after": load_after}
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
