"""Running many independent episodes: in this process, in worker processes, or on a Ray cluster.

Every task is a plain, picklable value (an episode's index, seed and parameters) and ``fn`` a
module-level function of one task that builds its own world (one pybullet client per process)
and returns plain arrays. Results come back in task order, whatever the backend or the number
of workers, so a generated dataset is the same bytes for any of them; only speed changes.

- ``workers=1``: in this process, no pool.
- ``workers=N``: a pool of N processes, tasks handed out in chunks. Workers are forked where
  the platform can (:data:`START_METHOD`): a task builds its own world, so nothing of the
  parent's physics is used in a worker, and a fork starts in milliseconds where a spawned
  interpreter takes about a second to import the cell (88 LP1 instances on 2 workers: parallel
  efficiency 0.91 forked, 0.75 spawned, the same bytes).
- Ctrl-C (SIGINT, to this process or to the whole process group as a terminal sends it) stops a
  local pool promptly: no chunk starts after it, the chunks under way are interrupted (their
  ``KeyboardInterrupt`` closes what they opened, a run's log as ``interrupted``), and every chunk
  that finished before is still handed to ``done`` before the interrupt goes on to the caller.
  A worker takes the signal only while it runs a chunk: between chunks it notes it and starts no
  further one (an idle worker interrupted in its queue's read would break the pool).
- ``backend="ray"``: one Ray task per chunk on the cluster that ``ray.init(address)`` joins
  (``address=None`` starts a local one). Ray is an optional extra, ``celltwin[ray]``.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
from concurrent.futures import ProcessPoolExecutor, as_completed, wait
from contextlib import contextmanager
from typing import Callable, Iterator, Sequence, TypeVar

from common.errors import UserError

__all__ = ["BACKENDS", "run_tasks"]

T = TypeVar("T")
R = TypeVar("R")

BACKENDS = ("local", "ray")

START_METHOD = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
"""How local workers start: forked where the platform has it (Linux), else spawned."""


def _chunks(n: int, size: int) -> list[range]:
    return [range(i, min(n, i + size)) for i in range(0, n, size)]


class _WorkerState:
    """What a local worker process knows of Ctrl-C: whether it came (``stopped``), whether a
    chunk is running now (``busy``), the one time it raises ``KeyboardInterrupt``, and whether
    that is still to do (``owed``: the signal came inside a finaliser, which would swallow it)."""

    stopped = False
    busy = False
    owed = False


def _worker_start() -> None:
    """A local worker's initializer: SIGINT goes to :func:`_on_interrupt`, then is let through
    (the pool starts its workers with it held, :func:`_sigint_held`)."""
    signal.signal(signal.SIGINT, _on_interrupt)
    sys.unraisablehook = _unraisable
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def _on_interrupt(signum, frame) -> None:
    first = not _WorkerState.stopped  # a second SIGINT (the terminal's and the pool's) changes nothing
    _WorkerState.stopped = True
    if not _WorkerState.busy or not (first or _WorkerState.owed):
        return
    if _in_finaliser(frame):  # Python would print the interrupt as "ignored" and go on with the chunk
        _WorkerState.owed = True
        os.kill(os.getpid(), signal.SIGINT)  # again, at the first instruction past the finaliser
        return
    _WorkerState.owed = False
    raise KeyboardInterrupt


def _unraisable(report) -> None:
    """Python's report of an error in a finaliser, except once Ctrl-C came: then it is an object
    the interrupt left half-built (a pybullet client stopped in its ``__init__`` fails in its
    ``__del__``), and the user is told of the interrupt alone."""
    if not _WorkerState.stopped:
        sys.__unraisablehook__(report)


def _in_finaliser(frame) -> bool:
    while frame is not None:
        if frame.f_code.co_name == "__del__":
            return True
        frame = frame.f_back
    return False


def _run_chunk(fn: Callable[[T], R], tasks: Sequence[T]) -> list[R]:
    """``[fn(task) for task in tasks]``; in a local worker interrupted by Ctrl-C, not started
    (``KeyboardInterrupt``, which the pool counts as not finished)."""
    out = []
    for task in tasks:
        if _WorkerState.stopped:
            raise KeyboardInterrupt
        _WorkerState.busy = True
        try:
            out.append(fn(task))
        finally:
            _WorkerState.busy = False
    return out


@contextmanager
def _sigint_held() -> Iterator[None]:
    """SIGINT held (blocked) in this thread for the body, then let through: a worker forked or
    spawned in the body starts with it held until its initializer handles it."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def run_tasks(
    fn: Callable[[T], R],
    tasks: Sequence[T],
    workers: int = 1,
    backend: str = "local",
    progress: Callable[[int], None] | None = None,
    chunk: int | None = None,
    address: str | None = None,
    done: Callable[[int, R], None] | None = None,
) -> list[R]:
    """``[fn(task) for task in tasks]``, spread over ``workers`` processes or a Ray cluster.

    Args:
        fn: a module-level function (it is pickled by name).
        tasks: picklable task descriptions.
        workers: processes (local) or concurrent Ray tasks; 1 runs here.
        backend: ``local`` or ``ray``.
        progress: called with the number of tasks finished since its last call.
        chunk: tasks per job handed to a worker (default: about 4 jobs per worker).
        address: the Ray cluster to join (``ray.init(address=...)``); None starts a local one.
        done: called with (task index, result) as each result comes back (in the order they
            finish, before ``progress``), for a caller that keeps what finished if it is stopped.
    """
    if backend not in BACKENDS:
        raise UserError(f"--backend: {backend!r} is not one of {', '.join(BACKENDS)}")
    if workers < 1:
        raise UserError(f"--workers: must be at least 1, got {workers}")
    n = len(tasks)
    size = chunk or max(1, -(-n // (4 * workers)))
    groups = _chunks(n, size)
    results: list[list[R] | None] = [None] * len(groups)
    if backend == "ray":
        return _run_ray(fn, tasks, groups, workers, progress, address, done)
    if workers == 1:
        out = []
        for i, task in enumerate(tasks):
            out.append(fn(task))
            if done is not None:
                done(i, out[-1])
            if progress is not None:
                progress(1)
        return out
    context = multiprocessing.get_context(START_METHOD)
    pool = None
    futures: dict = {}
    try:
        with _sigint_held():
            pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_worker_start)
            futures = {pool.submit(_run_chunk, fn, [tasks[i] for i in g]): k for k, g in enumerate(groups)}
        for future in as_completed(futures):
            k = futures.pop(future)
            results[k] = future.result()
            _finished(groups[k], results[k], done, progress)
    except BaseException:  # Ctrl-C or a task's error: start no further chunk, stop those under way
        if pool is not None:
            with _sigint_ignored():  # a second SIGINT (`timeout -s INT` sends two) must not cut the stop short
                _stop(pool, futures, groups, done, progress)
                pool.shutdown(wait=True, cancel_futures=True)
            pool = None
        raise
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
    return [r for group in results for r in group]


STOP_GRACE_S = 30.0
"""How long a stopped pool waits for the chunks under way to end (a run closes its log within a
tick of SIGINT) before it kills their workers."""


@contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored in this process for the body (in the main thread, where handlers are set)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _stop(pool: ProcessPoolExecutor, pending: dict, groups: list[range], done, progress) -> None:
    """Stop a pool whose caller is leaving: the chunks no worker took are cancelled, the workers
    get SIGINT (the chunks under way stop; a worker that had it already ignores it), and every
    chunk that finished meanwhile is handed to ``done``. A worker still busy after
    :data:`STOP_GRACE_S` is killed."""
    for future in pending:
        future.cancel()
    workers = list(getattr(pool, "_processes", None) or {})  # concurrent.futures names its processes nowhere else
    _signal(workers, signal.SIGINT)
    if wait(pending, timeout=STOP_GRACE_S).not_done:
        _signal(workers, signal.SIGKILL)
    for future, k in pending.items():
        if future.done() and not future.cancelled() and future.exception() is None:
            _finished(groups[k], future.result(), done, progress)


def _signal(pids: list[int], signum: int) -> None:
    for pid in pids:
        try:
            os.kill(pid, signum)
        except OSError:  # gone already
            pass


def _finished(group: range, results: list, done, progress) -> None:
    if done is not None:
        for i, r in zip(group, results):
            done(i, r)
    if progress is not None:
        progress(len(group))


def _run_ray(fn, tasks, groups, workers, progress, address, done):
    try:
        import ray  # deferred: an optional extra (celltwin[ray]), 79 MB, only for this backend
    except ImportError:
        raise UserError("--backend ray needs Ray: pip install 'celltwin[ray]'") from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, num_cpus=None if address else workers, include_dashboard=False,
                 log_to_driver=False, configure_logging=False)
    try:
        remote = ray.remote(_run_chunk)
        pending = {remote.remote(fn, [tasks[i] for i in g]): k for k, g in enumerate(groups)}
        results: list = [None] * len(groups)
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                k = pending.pop(ref)
                results[k] = ray.get(ref)
                _finished(groups[k], results[k], done, progress)
        return [r for group in results for r in group]
    finally:
        if started:
            ray.shutdown()
