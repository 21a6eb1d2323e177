"""Independent runs as Ray tasks: ``hrcd compare --engine ray`` (``pip install -e '.[ray]'``).

The same contract as :func:`hrcd.experiments.parallel.run_parallel`: ``[fn(job) for job in
jobs]`` in job order, at most ``n_jobs`` at a time, each task one Ray CPU with its torch
threads set as a local worker's would be (so a seed gives the same rows under either
engine). Without ``address`` a local Ray is started for the call and stopped after it;
``address="auto"`` (or ``ray://...``, ``HOST:PORT``) joins a running cluster and leaves it
running. Progress events (:func:`hrcd.experiments.parallel.report_event`) are not forwarded:
the parent sees each run when it finishes. On an error, Ctrl-C or SIGTERM every task still
running is cancelled before the call returns.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

from hrcd.basics.limits import usable_cores
from hrcd.experiments.parallel import sigterm_stops, threads_per_job

__all__ = ["available", "ray_session", "run_on_ray"]

J = TypeVar("J")
R = TypeVar("R")


def available() -> bool:
    import importlib.util

    return importlib.util.find_spec("ray") is not None


def _task(fn: Callable[[Any], Any], job: Any, threads: int) -> Any:
    import torch

    torch.set_num_threads(threads)
    return fn(job)


@contextmanager
def ray_session(address: str | None) -> Iterator[None]:
    """Ray for one command: the cluster at ``address``, or without one a local Ray of our own
    (``"local"``: even where ``ray start`` left one running on this machine), shut down
    afterwards. A Ray already initialised in this process is used as it is and left up."""
    import ray

    started_here = not ray.is_initialized()
    if started_here:
        ray.init(
            address=address or "local",
            num_cpus=None if address else usable_cores(),
            # Ray starts its workers at nice 15, so a local run's tasks get almost no CPU
            # beside any other busy process (docs/sweeps.md has the measurement); the local
            # pool's processes run at 0, and so do these. A cluster keeps the niceness its
            # nodes were started with.
            _system_config=None if address else {"worker_niceness": 0},
            include_dashboard=False,
            log_to_driver=False,
            configure_logging=False,
        )
    try:
        yield
    finally:
        if started_here:
            ray.shutdown()


def run_on_ray(
    fn: Callable[[J], R],
    jobs: Sequence[J],
    n_jobs: int,
    *,
    address: str | None = None,
    on_done: Callable[[J, R], None] | None = None,
) -> list[R]:
    import ray

    with ray_session(address):
        n = max(1, min(n_jobs, len(jobs)))
        threads = threads_per_job(n)
        remote = ray.remote(num_cpus=1, max_retries=0)(_task)
        results: dict[int, R] = {}
        pending: dict[Any, int] = {}
        todo = list(enumerate(jobs))
        try:
            with sigterm_stops():
                while todo or pending:
                    while todo and len(pending) < n:
                        i, job = todo.pop(0)
                        pending[remote.remote(fn, job, threads)] = i
                    ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
                    for ref in ready:
                        i = pending.pop(ref)
                        results[i] = ray.get(ref)  # a task's exception surfaces here
                        if on_done is not None:
                            on_done(jobs[i], results[i])
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
    return [results[i] for i in range(len(jobs))]
