"""Round trips through `celltwin serve` at 1, 16 and 64 clients, against `observe` in this process.

The server is the command a user runs (`celltwin serve --socket`, a process of its own, a cold
start unless ``--model``). The clients are this process: one selector loop holding every
connection, each with at most one request outstanding, all connected at once before the first
request. Each client observes ``agv/ir`` readings (8 IR counts, 0..1023: a floor per sensor, an
obstacle passing, the device's noise; a sequence of its own), at 50 ms of ``t_ns`` apart:

* at 20 Hz: each client sends a reading every 50 ms of wall time, at a phase of its own (drawn
  uniformly in the period: controllers on clocks of their own);
* as fast as it can: each client sends its next reading as soon as it has the reply.

Each connection's first request makes its session (a copy of the template service): those are
sent at once and timed apart (``session start``), and the readings start once every client has
its session. The baseline is ``PredictorService.observe`` called in this process
on the same readings (the same kind of service: cold, or the same model), one call per timing,
half of the calls before the runs and half after (the machine's load changes meanwhile).

Beside it, the transport's floor: the same clients at 20 Hz against a Python process that answers
every line at once without a service (what the machine's scheduler and the sockets cost alone).

Prints the protocol (clients, readings each, repeats, the load average), then each headline
figure on its own line with its ratio to the baseline's same percentile, and the error count
(replies not ok, refused or dropped connections, requests unanswered at the time limit).
Targets: p99 at 16 clients ≤ 1 ms, and no error. The figures depend on the machine and its
load (a shared machine: the load average is printed before and after).
"""

from __future__ import annotations

import argparse
import gc
import heapq
import json
import os
import selectors
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from common.streams import IR  # noqa: E402
from predictor.service import PredictorService, load_service  # noqa: E402

PERIOD_NS = round(IR.period_ms * 1_000_000)
RATE_HZ = 20.0
TARGET_P99_16_MS = 1.0
CLIENTS = (1, 16, 64)


def ir_readings(n: int, seed: int) -> np.ndarray:
    """(n, 8) IR counts, integers 0..1023: a floor per sensor, an obstacle passing, noise."""
    rng = np.random.default_rng(seed)
    floor = rng.uniform(50, 80, 8)
    bump = 600 * np.exp(-0.5 * ((np.arange(n) - n / 2) / max(n / 6, 1)) ** 2)
    z = floor + np.outer(bump, rng.uniform(0, 1, 8))
    return np.clip(np.round(z + rng.normal(0, 1, z.shape) * (3 + 0.02 * z)), 0, 1023).astype(int)


def lines_of(z: np.ndarray) -> list[bytes]:
    return [json.dumps({"op": "observe", "stream": IR.name, "t_ns": k * PERIOD_NS, "values": row.tolist()}).encode()
            + b"\n" for k, row in enumerate(z)]


def baseline(model: Path | None, readings: int, sequences: int) -> np.ndarray:
    """Latencies (µs) of ``observe`` in this process on ``sequences`` clients' readings, one after another."""
    out = []
    gc.disable()
    try:
        for c in range(sequences):
            service = PredictorService() if model is None else load_service(model)
            z = ir_readings(readings, seed=1000 + c).astype(float)
            for k, row in enumerate(z):
                t0 = time.perf_counter_ns()
                service.observe(IR.name, k * PERIOD_NS, row)
                out.append((time.perf_counter_ns() - t0) / 1e3)
    finally:
        gc.enable()
    return np.array(out)


class Client:
    __slots__ = ("sock", "lines", "k", "sent_at", "buf", "due", "done")

    def __init__(self, sock: socket.socket, lines: list[bytes]) -> None:
        self.sock, self.lines, self.k, self.sent_at, self.buf, self.due, self.done = sock, lines, 0, None, b"", 0.0, False


def run(path: Path, n_clients: int, readings: int, rate_hz: float | None, seed: int, limit_s: float) -> dict:
    """One run: ``n_clients`` connections, ``readings`` observes each after the session start."""
    rng = np.random.default_rng(seed)
    errors = {"refused": 0, "not_ok": 0, "dropped": 0, "unanswered": 0}
    clients: list[Client] = []
    for c in range(n_clients):  # every connect before any request: connecting at once
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        try:
            sock.connect(str(path))
        except OSError:
            errors["refused"] += 1
            sock.close()
            continue
        sock.setblocking(False)
        clients.append(Client(sock, lines_of(ir_readings(readings + 1, seed=1000 + c))))
    sel = selectors.DefaultSelector()
    for client in clients:
        sel.register(client.sock, selectors.EVENT_READ, client)
    starts, rtts = [], []
    deadline = time.monotonic() + limit_s
    period = None if rate_hz is None else 1.0 / rate_hz

    def send(client: Client) -> None:
        client.sent_at = time.perf_counter_ns()
        client.sock.sendall(client.lines[client.k])  # one short line: the socket buffer takes it

    for client in clients:  # the session starts, all at once
        send(client)
    for client in clients:  # every session made before the readings start
        client.sock.setblocking(True)
        client.sock.settimeout(limit_s)
        try:
            while b"\n" not in client.buf:
                data = client.sock.recv(1 << 16)
                if not data:
                    raise OSError("closed")
                client.buf += data
        except OSError:
            errors["dropped"] += 1
            client.done = True
            sel.unregister(client.sock)
            continue
        starts.append((time.perf_counter_ns() - client.sent_at) / 1e3)
        line, client.buf = client.buf.split(b"\n", 1)
        if not json.loads(line).get("ok"):
            errors["not_ok"] += 1
        client.k = 1
        client.sock.setblocking(False)
    phase_start = time.perf_counter()
    waiting = []  # (due time, index) of clients idle until their next reading
    for i, client in enumerate(clients):
        if client.done:
            continue
        if period is None:
            send(client)
        else:  # each client's readings start at a phase of its own
            client.due = phase_start + rng.uniform(0, period)
            heapq.heappush(waiting, (client.due, i))
    live = sum(not c.done for c in clients)
    gc.disable()
    try:
        while live and time.monotonic() < deadline:
            now = time.perf_counter()
            while waiting and waiting[0][0] <= now:
                _, i = heapq.heappop(waiting)
                send(clients[i])
            timeout = None if not waiting else max(0.0, waiting[0][0] - time.perf_counter())
            timeout = min(0.2 if timeout is None else timeout, max(0.0, deadline - time.monotonic()))
            for key, _ in sel.select(timeout):
                client: Client = key.data
                try:
                    data = client.sock.recv(1 << 16)
                except BlockingIOError:
                    continue
                except OSError:
                    data = b""
                t = time.perf_counter_ns()
                if not data:
                    errors["dropped"] += 1
                    sel.unregister(client.sock)
                    client.done, live = True, live - 1
                    continue
                client.buf += data
                while b"\n" in client.buf and not client.done:
                    line, client.buf = client.buf.split(b"\n", 1)
                    if not json.loads(line).get("ok"):
                        errors["not_ok"] += 1
                    rtts.append((t - client.sent_at) / 1e3)
                    client.k += 1
                    if client.k > readings:
                        client.done, live = True, live - 1
                        sel.unregister(client.sock)
                    elif period is None:
                        send(client)
                    else:
                        client.due += period
                        heapq.heappush(waiting, (client.due, clients.index(client)))
    finally:
        gc.enable()
    elapsed = time.perf_counter() - phase_start
    errors["unanswered"] = sum(readings + 1 - c.k for c in clients if not c.done)
    for client in clients:
        client.sock.close()
    sel.close()
    return {"rtt_us": rtts, "start_us": starts, "errors": errors, "elapsed_s": elapsed}


def pct(x, q: float) -> float:
    return float(np.percentile(np.asarray(x), q)) if len(x) else float("nan")


def start_server(sock: Path, model: Path | None) -> subprocess.Popen:
    cmd = [sys.executable, "-c", "from missions.cli import main; main()", "serve", "--socket", str(sock)]
    if model is not None:
        cmd += ["--model", str(model)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stderr=subprocess.PIPE, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    deadline = time.monotonic() + 60
    while True:
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise SystemExit(f"celltwin serve did not start: {proc.stderr.read().decode()}")
        try:
            with socket.socket(socket.AF_UNIX) as probe:
                probe.connect(str(sock))
            return proc
        except OSError:
            time.sleep(0.05)


ECHO = """
import selectors, socket, sys
listener = socket.socket(socket.AF_UNIX)
listener.bind(sys.argv[1])
listener.listen(1024)
listener.setblocking(False)
sel = selectors.DefaultSelector()
sel.register(listener, selectors.EVENT_READ)
buffers = {}
while True:
    for key, _ in sel.select():
        if key.fileobj is listener:
            conn, _ = listener.accept()
            conn.setblocking(False)
            sel.register(conn, selectors.EVENT_READ)
            buffers[conn] = b""
            continue
        conn = key.fileobj
        data = conn.recv(1 << 16)
        if not data:
            sel.unregister(conn)
            conn.close()
            continue
        buffers[conn] += data
        n = buffers[conn].count(b"\\n")
        if n:
            buffers[conn] = buffers[conn].rsplit(b"\\n", 1)[1]
            conn.sendall(b'{"ok": true}\\n' * n)
"""
"""The transport's floor: a Python process that answers every line at once, without a service."""


def start_echo(sock: Path) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-c", ECHO, str(sock)])
    deadline = time.monotonic() + 10
    while not sock.exists():
        if proc.poll() is not None or time.monotonic() > deadline:
            raise SystemExit("the echo server did not start")
        time.sleep(0.02)
    return proc


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", type=Path, default=None, help="Service model to serve (default: a cold start).")
    parser.add_argument("--readings", type=int, default=100, help="Readings per client at 20 Hz (each run 5 s at 100).")
    parser.add_argument("--fast-readings", type=int, default=400, help="Readings per client as fast as it can.")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--baseline-readings", type=int, default=2000)
    parser.add_argument("--limit", type=float, default=60.0, help="Seconds a run may take at most.")
    parser.add_argument("--json", type=Path, default=None, help="Also write the figures to this JSON file.")
    args = parser.parse_args()

    load_before = os.getloadavg()
    base_before = baseline(args.model, args.baseline_readings // 4, 2)
    figures: dict = {}
    with tempfile.TemporaryDirectory() as folder:
        sock = Path(folder) / "bench.sock"
        proc = start_server(sock, args.model)
        try:
            for mode, rate, readings in (("20hz", RATE_HZ, args.readings), ("fast", None, args.fast_readings)):
                for n in CLIENTS:
                    runs = [run(sock, n, readings, rate, seed=r, limit_s=args.limit) for r in range(args.repeats)]
                    rtt = [x for r in runs for x in r["rtt_us"]]
                    start = [x for r in runs for x in r["start_us"]]
                    errors = {k: sum(r["errors"][k] for r in runs) for k in runs[0]["errors"]}
                    figures.setdefault(mode, {})[str(n)] = {
                        "requests": len(rtt), "p50_ms": pct(rtt, 50) / 1e3, "p99_ms": pct(rtt, 99) / 1e3,
                        "max_ms": max(rtt) / 1e3 if rtt else None,
                        "p99_ms_per_repeat": [pct(r["rtt_us"], 99) / 1e3 for r in runs],
                        "requests_per_s": len(rtt) / sum(r["elapsed_s"] for r in runs),
                        "session_start_p50_ms": pct(start, 50) / 1e3, "session_start_max_ms": max(start) / 1e3 if start else None,
                        "errors": errors}
        finally:
            proc.terminate()
            proc.wait(timeout=10)
            server_err = proc.stderr.read().decode()
        echo = start_echo(Path(folder) / "echo.sock")
        try:
            for n in CLIENTS:
                runs = [run(Path(folder) / "echo.sock", n, args.readings, RATE_HZ, seed=r, limit_s=args.limit)
                        for r in range(args.repeats)]
                rtt = [x for r in runs for x in r["rtt_us"]]
                figures.setdefault("floor_20hz", {})[str(n)] = {"requests": len(rtt), "p50_ms": pct(rtt, 50) / 1e3,
                                                               "p99_ms": pct(rtt, 99) / 1e3}
        finally:
            echo.terminate()
            echo.wait(timeout=10)
    base = np.concatenate([base_before, baseline(args.model, args.baseline_readings // 4, 2)])
    base_p50, base_p99 = pct(base, 50), pct(base, 99)
    load_after = os.getloadavg()

    protocol = {"clients": list(CLIENTS), "readings_each_20hz": args.readings, "readings_each_fast": args.fast_readings,
                "repeats": args.repeats, "stream": IR.name, "rate_hz": RATE_HZ, "model": str(args.model) if args.model else None,
                "baseline_calls": len(base), "loadavg_before": list(load_before), "loadavg_after": list(load_after),
                "cpus": os.cpu_count()}
    print(f"protocol: {len(CLIENTS)} client counts {list(CLIENTS)}, {args.readings} readings each at 20 Hz and "
          f"{args.fast_readings} as fast as they can, {args.repeats} repeats, agv/ir (8 counts), "
          f"{'model ' + str(args.model) if args.model else 'cold start'}; {os.cpu_count()} CPUs, "
          f"load average {load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f} before, "
          f"{load_after[0]:.2f} {load_after[1]:.2f} {load_after[2]:.2f} after")
    print(f"baseline observe in process ({len(base)} calls, half before the runs, half after): p50 {base_p50 / 1e3:.3f} ms, "
          f"p99 {base_p99 / 1e3:.3f} ms")
    total_errors = 0
    headline = {}
    for mode, label in (("20hz", "at 20 Hz"), ("fast", "as fast as they can")):
        for n in CLIENTS:
            f = figures[mode][str(n)]
            for q, b in (("p50", base_p50), ("p99", base_p99)):
                value = f[f"{q}_ms"]
                key = f"{q} {n} clients {label}"
                headline[key] = {"ms": value, "ratio_to_baseline": value * 1e3 / b}
                print(f"{key}: {value:.3f} ms (x{value * 1e3 / b:.1f} the in-process {q})")
            print(f"  {f['requests']} requests, {f['requests_per_s']:.0f}/s, max {f['max_ms']:.3f} ms, "
                  f"session start p50 {f['session_start_p50_ms']:.3f} ms max {f['session_start_max_ms']:.3f} ms, "
                  f"errors {f['errors']}")
            total_errors += sum(f["errors"].values())
    for n in CLIENTS:
        f = figures["floor_20hz"][str(n)]
        print(f"floor (a Python echo server, no service) {n} clients at 20 Hz: p50 {f['p50_ms']:.3f} ms, p99 {f['p99_ms']:.3f} ms")
    p99_16 = figures["20hz"]["16"]["p99_ms"]
    print(f"target: p99 16 clients at 20 Hz {p99_16:.3f} ms <= {TARGET_P99_16_MS} ms: "
          f"{'met' if p99_16 <= TARGET_P99_16_MS else 'NOT met'}")
    print(f"errors: {total_errors}")
    if "Traceback" in server_err:
        print("the server printed a traceback:\n" + server_err)
    if args.json is not None:
        args.json.write_text(json.dumps({"protocol": protocol, "baseline": {"p50_ms": base_p50 / 1e3, "p99_ms": base_p99 / 1e3},
                                         "headline": headline, "errors": total_errors, "details": figures}, indent=2) + "\n")


if __name__ == "__main__":
    main()
