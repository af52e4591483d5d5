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
- ``backend="ray"``: one Ray task per chunk on the cluster that ``ray.init(address)`` joins
  (``address=None`` starts a local one). Ray is an optional extra, ``celltwin[ray]``.
"""

from __future__ import annotations

import multiprocessing
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Sequence, TypeVar

from common.errors import UserError

__all__ = ["BACKENDS", "run_tasks"]

T = TypeVar("T")
R = TypeVar("R")

BACKENDS = ("local", "ray")

START_METHOD = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
"""How local workers start: forked where the platform has it (Linux), else spawned."""


def _chunks(n: int, size: int) -> list[range]:
    return [range(i, min(n, i + size)) for i in range(0, n, size)]


def _run_chunk(fn: Callable[[T], R], tasks: Sequence[T]) -> list[R]:
    return [fn(task) for task in tasks]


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
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = {pool.submit(_run_chunk, fn, [tasks[i] for i in g]): k for k, g in enumerate(groups)}
        try:
            for future in as_completed(futures):
                k = futures[future]
                results[k] = future.result()
                _finished(groups[k], results[k], done, progress)
        except BaseException:  # Ctrl-C or a task's error: start no further chunk
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return [r for group in results for r in group]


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
