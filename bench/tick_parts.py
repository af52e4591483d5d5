"""Where the full job's tick goes: the time of each part of ``celltwin run``, per tick.

Protocol (one process): the mission's job (``tick.job_times``: what ``celltwin run`` does for N
ticks, its MCAP log in a temporary folder) runs once first, without the timers (the cold job, as
``celltwin run`` always is: every cache a process fills once is filled there; the arm's meshes
for the log come converted from the cache on disk as the environment has it, and
``bench/tick_cold.py`` compares a filled and an empty one), then ``--repeats`` times with every
part's methods timed and ``--repeats`` times without, interleaved. A part's time is its own (exclusive):
a timed call inside another (the pose probe writing to the sink) is counted to the inner part.
The parts:

- the physics step (``World.step``), what bare stepping of the same motion costs too;
- each sensor's healthy reading (``sample``), each unit's planning, actuation, observation and
  expectation (``plan``, ``apply``, ``observe``, ``expect``) and the unit's own hooks;
- the fault layer (``apply``, ``last_truth``);
- the predictor service, per call and stream (``mask``, ``plan``, ``expect``, ``feedback``,
  ``take_events``);
- the sinks: the run digest, the stage recorder of the detection figures, the MCAP log, and
  the pose probe's reading of the world;
- the rest: the Twin's own ordering of the phases, the tee that hands each record to the sinks,
  less the timers' own cost (the timed calls times the cost of one, measured on a no-op method
  after each timed job; printed apart).

Printed: the job's wall time per tick, warm (the median of the untimed repeats) and cold, then
each part in µs per tick (the median over the timed repeats), largest first.

``--clock cpu`` times the job and every part in the process's CPU time instead of wall time: on
a shared machine wall time moves with everyone else's work, CPU time much less.

    python bench/tick_parts.py [--mission shift] [--ticks 3000] [--repeats 3] [--clock wall|cpu] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from cell.poses import PoseProbe
from cell.world import World
from logs.mcap_sink import McapSink
from logs.sink import DigestSink, StageSink
from missions.files import mission_path
from missions.runner import build_twin, load_mission
from tick import job_times


class Parts:
    """Exclusive wall time per labelled part, by wrapping methods on their classes (undone by
    :meth:`restore`)."""

    def __init__(self, clock=time.perf_counter) -> None:
        self.clock = clock
        self.seconds: dict[str, float] = defaultdict(float)
        self.calls: dict[str, int] = defaultdict(int)
        self._inner: list[float] = []
        self._undo: list[tuple[type, str, object]] = []

    def wrap(self, cls: type, method: str, label: str, by_stream: bool = False) -> None:
        """Time ``cls.method`` under ``label`` (with the call's stream appended when ``by_stream``)."""
        if any(c is cls and m == method for c, m, _ in self._undo):
            return
        original = cls.__dict__.get(method)
        fn = getattr(cls, method)
        seconds, calls, inner, clock = self.seconds, self.calls, self._inner, self.clock

        def timed(*args, **kwargs):
            start = clock()
            inner.append(0.0)
            try:
                return fn(*args, **kwargs)
            finally:
                spent = clock() - start
                within = inner.pop()
                name = f"{label} {args[1]}" if by_stream and len(args) > 1 and isinstance(args[1], str) else label
                seconds[name] += spent - within
                calls[name] += 1
                if inner:
                    inner[-1] += spent

        self._undo.append((cls, method, original))
        setattr(cls, method, timed)

    def restore(self) -> None:
        for cls, method, original in reversed(self._undo):
            if original is None:
                delattr(cls, method)
            else:
                setattr(cls, method, original)
        self._undo.clear()

    def overhead_s(self, calls: int = 100_000) -> float:
        """Seconds one timed call costs over a plain one (a no-op method timed and not)."""

        class Probe:
            def noop(self, stream):
                return None

        probe, clock = Probe(), self.clock
        start = clock()
        for _ in range(calls):
            probe.noop("s")
        plain = clock() - start
        self.wrap(Probe, "noop", "calibration")
        start = clock()
        for _ in range(calls):
            probe.noop("s")
        timed = clock() - start
        self._undo = [u for u in self._undo if u[0] is not Probe]
        self.seconds.pop("calibration", None)
        self.calls.pop("calibration", None)
        return max(0.0, (timed - plain) / calls)

    def reset(self) -> None:
        self.seconds.clear()
        self.calls.clear()


def instrument(parts: Parts, mission) -> None:
    """Wrap the methods of every part of ``mission``'s job (classes found in a twin built for it)."""
    twin = build_twin(mission)
    try:
        parts.wrap(World, "step", "physics step")
        for unit in twin.units:
            for method in ("plan", "apply", "observe", "expect"):
                if hasattr(type(unit), method):
                    parts.wrap(type(unit), method, f"{unit.name} {method}")
            for slot in unit.sensors:
                parts.wrap(type(slot.sensor), "sample", f"sensor {slot.sensor.stream}")
            for hook in unit.hooks:
                for method in ("before_step", "after_step"):
                    parts.wrap(type(hook), method, f"{unit.name} hooks")
        for method in ("apply", "last_truth"):
            parts.wrap(type(twin.faults), method, "fault layer")
        for method in ("mask", "plan", "expect", "feedback"):
            parts.wrap(type(twin.masker), method, f"service {method}", by_stream=True)
        parts.wrap(type(twin.masker), "take_events", "service take_events")
    finally:
        twin.world.close()
    for cls, label in ((DigestSink, "run digest"), (StageSink, "stage recorder"), (McapSink, "MCAP log")):
        for method in ("open", "write", "event", "close"):
            parts.wrap(cls, method, label)
    for method in ("before_step", "after_step"):
        parts.wrap(PoseProbe, method, "pose probe (reading the world)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mission", default="shift", help="bundled mission name or a mission file")
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                        help="time the job and its parts in wall time or in the process's CPU time")
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args()
    mission = load_mission(mission_path(args.mission))
    folder = tempfile.mkdtemp(prefix="celltwin-tick-parts-")
    n = args.ticks
    which = 0 if args.clock == "wall" else 1

    def job_run(mission, n, folder) -> float:
        return job_times(mission, n, folder)[which]

    cold_s = job_run(mission, n, folder)
    parts = Parts(time.perf_counter if args.clock == "wall" else time.process_time)
    plain_s, timed_s, runs, calls, overhead = [], [], [], [], []
    for _ in range(args.repeats):
        plain_s.append(job_run(mission, n, folder))
        instrument(parts, mission)
        parts.reset()
        try:
            timed_s.append(job_run(mission, n, folder))
        finally:
            parts.restore()
        runs.append(dict(parts.seconds))
        calls.append(sum(parts.calls.values()))
        overhead.append(parts.overhead_s())
    plain, timed = statistics.median(plain_s), statistics.median(timed_s)
    labels = sorted({k for r in runs for k in r}, key=lambda k: -statistics.median(r.get(k, 0.0) for r in runs))
    per_tick = {k: statistics.median(r.get(k, 0.0) for r in runs) / n * 1e6 for k in labels}
    timers = statistics.median(c * o for c, o in zip(calls, overhead)) / n * 1e6
    rest = timed / n * 1e6 - sum(per_tick.values()) - timers
    load = os.getloadavg()[0]
    print(f"mission {mission.name}, {n} ticks, median of {args.repeats}, load average {load:.2f} "
          f"on {os.cpu_count()} cores, {args.clock} time")
    print(f"the full job: {plain / n * 1e6:.1f} µs per tick warm, {cold_s / n * 1e6:.1f} µs per tick as the first "
          f"job of its process (cold); with the timers {timed / n * 1e6:.1f} µs per tick")
    for k in labels:
        print(f"  {k:<40}{per_tick[k]:8.1f} µs per tick")
    print(f"  {'the rest (the Twin, the tee)':<40}{rest:8.1f} µs per tick")
    print(f"  {'(the timers themselves, not counted)':<40}{timers:8.1f} µs per tick")
    outside = sum(v for k, v in per_tick.items() if k.startswith(("run digest", "stage recorder", "MCAP log", "pose probe",
                                                                  "fault layer"))) + rest
    print(f"physics step: {per_tick.get('physics step', 0.0):.1f} us per tick")
    print(f"log, digest, faults and the Twin: {outside:.1f} us per tick")
    if args.json:
        args.json.write_text(json.dumps({"us_per_tick": per_tick, "rest_us_per_tick": rest, "job_us_per_tick": plain / n * 1e6,
                                         "cold_job_us_per_tick": cold_s / n * 1e6, "timers_us_per_tick": timers,
                                         "ticks": n, "repeats": args.repeats, "mission": mission.name,
                                         "load_average": load, "clock": args.clock}, indent=2) + "\n")


if __name__ == "__main__":
    main()
