"""Machine instructions per healthy wrench observe, counted by valgrind's callgrind on calls
recorded by ``bench/observe_times.py --record``: a count that the machine's load does not move,
so two versions of the code can be compared on a shared machine.

Protocol (printed with the figure): the recorded calls of the run named by ``--run`` (default the
first) are made again to a fresh service of its mission, twice, in one process under callgrind.
The first pass picks the ``arm/wrench`` observes the float path's one pass accepts
(``WrenchLearner.judge_and_learn`` gives a verdict) with the grasp monitor armed, no window open
and none closed by the call: the common path, where the p50 lies. The second pass, on a fresh
service, counts the instructions of those observes alone (callgrind collects inside
``sys.call_tracing``, which wraps each of them). ``--code DIR`` counts another checkout's code.
The Python and numpy builds are the machine's: compare counts taken on the same machine.
``--json FILE`` writes the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def inner(code: Path, record: Path, run: int) -> None:
    """Inside callgrind: the two passes (see the module's docstring); prints the observes counted."""
    sys.path[:0] = [str(code), str(code / "bench")]
    from observe_times import _twin, replay_call  # the checkout's own bench module: its missions and services
    from predictor.service.wrench_learner import WrenchLearner

    name, seed, calls = pickle.loads(record.read_bytes())[run]
    accepted = [False]
    judge = WrenchLearner.judge_and_learn

    def watched(self, *args):
        out = judge(self, *args)
        accepted[0] = out is not None
        return out

    def replay(pick=None):
        service, picked = _twin(name, seed, None)[2], []
        monitor = service.watcher("arm/wrench").monitor
        for i, (kind, stream, t_ns, data) in enumerate(calls):
            if kind == "mask" and stream == "arm/wrench":
                if pick is not None:
                    if i in pick:
                        sys.call_tracing(service.observe, (stream, t_ns, data))
                    else:
                        service.observe(stream, t_ns, data)
                    continue
                accepted[0] = False
                before = (monitor.collecting is None, monitor.verdicts, monitor.baseline is not None)
                service.observe(stream, t_ns, data)
                if accepted[0] and before == (True, monitor.verdicts, True) and monitor.collecting is None:
                    picked.append(i)
            elif kind == "mask" and stream in service.streams:
                service.observe(stream, t_ns, data)
            else:
                replay_call(service, kind, stream, t_ns, data, service.take_events)
        return picked

    WrenchLearner.judge_and_learn = watched
    picked = set(replay())
    WrenchLearner.judge_and_learn = judge
    replay(picked)
    print(f"counted: {len(picked)} {name}:{seed}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--replay", required=True, help="calls kept by bench/observe_times.py --record")
    ap.add_argument("--run", type=int, default=0, help="which recorded run (0: the first)")
    ap.add_argument("--code", default=str(ROOT), help="another checkout of the project (default: this one)")
    ap.add_argument("--json")
    ap.add_argument("--inner", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    code, record = Path(args.code).resolve(), Path(args.replay).resolve()
    if args.inner:
        inner(code, record, args.run)
        return
    if not record.is_file():
        raise SystemExit(f"error: --replay: no file {record}")
    load = os.getloadavg()
    cmd = ["valgrind", "--tool=callgrind", "--collect-atstart=no", "--toggle-collect=sys_call_tracing*",
           "--callgrind-out-file=/dev/null", sys.executable, __file__, "--inner", "--replay", str(record),
           "--run", str(args.run), "--code", str(code)]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    except FileNotFoundError:
        raise SystemExit("error: valgrind is not installed (apt-get install valgrind)") from None
    counted = re.search(r"counted: (\d+) (\S+)", done.stdout)
    collected = re.search(r"Collected : (\d+)", done.stderr)
    if done.returncode or counted is None or collected is None:
        raise SystemExit(f"error: the run under callgrind failed:\n{done.stdout[-2000:]}{done.stderr[-2000:]}")
    n, ir = int(counted.group(1)), int(collected.group(1))
    protocol = (f"run {counted.group(2)} of {record.name}, replayed under callgrind; the {n} healthy arm/wrench "
                f"observes (accepted by the one pass, monitor armed, no window open); code {code}; "
                f"load {load[0]:.2f} on {os.cpu_count()} cores")
    print(f"protocol: {protocol}")
    print(f"instructions per healthy wrench observe: {ir // n}")
    if args.json:
        Path(args.json).write_text(json.dumps({"instructions_per_observe": ir // n, "observes": n,
                                               "instructions": ir, "protocol": protocol}, indent=1))


if __name__ == "__main__":
    main()
