"""Independent runs in parallel processes: ``hrcd compare``, the benchmarks, later sweeps.

Workers are spawned (fresh interpreters: each has its own torch, no forked threads) and
share the machine's cores out as torch threads; one job at a time runs in the calling
process instead, with the torch threads a lone worker would have (a worker of its own would
only import torch again, seconds per call). A job reports progress with
:func:`report_event`; the parent passes each event to ``on_event``. If the parent is told
to stop (Ctrl-C, or SIGTERM, which reaches only the parent) or a job fails, every worker is
terminated before the call returns: nothing keeps running.
"""

from __future__ import annotations

import multiprocessing
import queue
import signal
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from multiprocessing.pool import AsyncResult
from types import FrameType
from typing import Any, TypeVar

from hrcd.basics.limits import usable_cores

__all__ = ["report_event", "run_parallel", "sigterm_stops", "threads_per_job"]

J = TypeVar("J")
R = TypeVar("R")

_report: Callable[[object], None] | None = None  # where report_event puts an event


def threads_per_job(n_jobs: int) -> int:
    """Torch threads per job when ``n_jobs`` run at once on this machine's cores."""
    return max(1, usable_cores() // n_jobs)


def _init_worker(threads: int, events: Any) -> None:
    global _report
    import torch

    torch.set_num_threads(threads)
    _report = events.put
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides; it terminates us


def report_event(event: object) -> None:
    """From inside a job: hand ``event`` to the parent's ``on_event`` (no-op elsewhere)."""
    if _report is not None:
        _report(event)


@contextmanager
def sigterm_stops() -> Iterator[None]:
    """Turn SIGTERM into SystemExit in the main thread, so the cleanup below runs."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def stop(signum: int, frame: FrameType | None) -> None:
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, stop)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_parallel(
    fn: Callable[[J], R],
    jobs: Sequence[J],
    n_jobs: int,
    *,
    on_event: Callable[[Any], None] | None = None,
    on_done: Callable[[J, R], None] | None = None,
) -> list[R]:
    """``[fn(job) for job in jobs]``, ``n_jobs`` at a time in worker processes (one at a
    time: in this process).

    ``fn`` must be a module-level function (it is sent to the workers by reference). The
    results come back in job order; the first job to fail stops all and raises its error.
    """
    n = max(1, min(n_jobs, len(jobs)))
    if n == 1:
        return _run_here(fn, jobs, on_event, on_done)
    ctx = multiprocessing.get_context("spawn")
    events = ctx.Queue()
    pool = ctx.Pool(n, initializer=_init_worker, initargs=(threads_per_job(n), events))
    results: dict[int, R] = {}
    try:
        with sigterm_stops():
            pending: dict[int, AsyncResult[R]] = {
                i: pool.apply_async(fn, (job,)) for i, job in enumerate(jobs)
            }
            while pending:
                try:
                    event = events.get(timeout=0.2)
                    if on_event is not None:
                        on_event(event)
                except queue.Empty:
                    pass
                for i in [i for i, r in pending.items() if r.ready()]:
                    results[i] = pending.pop(i).get()  # a job's exception surfaces here
                    if on_done is not None:
                        on_done(jobs[i], results[i])
        pool.close()
    finally:
        pool.terminate()  # no-op for workers that already exited; kills the rest
        pool.join()
        events.close()
    return [results[i] for i in range(len(jobs))]


def _run_here(
    fn: Callable[[J], R],
    jobs: Sequence[J],
    on_event: Callable[[Any], None] | None,
    on_done: Callable[[J, R], None] | None,
) -> list[R]:
    """The jobs one after another in this process, as a single worker would run them."""
    global _report
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(threads_per_job(1))
    _report = on_event  # report_event drops events where there is no on_event
    results = []
    try:
        with sigterm_stops():
            for job in jobs:
                results.append(fn(job))
                if on_done is not None:
                    on_done(job, results[-1])
    finally:
        _report = None
        torch.set_num_threads(threads)
    return results
