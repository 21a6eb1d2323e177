"""The machine's share an hrcd command takes: memory, cores, and how torch's threads wait.

Training and rendering estimate what they will allocate from the product before they
allocate it, and refuse with a :class:`TooLargeError` (one line: what it would need, the
limit, what to lower) rather than let the machine run out of memory. The limit is half the
machine's physical memory, or ``HRCD_MEMORY_GIB`` where that is set.
"""

from __future__ import annotations

import os

__all__ = [
    "MAX_EPISODES",
    "MAX_JOBS",
    "MAX_SAMPLES",
    "MAX_SECONDS",
    "MAX_SEED",
    "MAX_SEEDS",
    "PLAN_SAMPLES",
    "SPIN_COUNT",
    "TooLargeError",
    "format_bytes",
    "memory_limit",
    "usable_cores",
]

# The ranges of settings and command-line options that are not product fields (those are in
# hrcd.product): checked before anything is allocated or written.
MAX_SEED = 2**32 - 1
"""NumPy's and torch's seeds are 32-bit."""
MAX_EPISODES = 10_000_000
"""Budgets, intervals and schedules in episodes (the shipped generalist trained 80,000)."""
MAX_SECONDS = 10_000_000.0
"""Wall-clock budgets and time limits: about four months."""
MAX_SAMPLES = 4096
"""Rollouts a plan is read from at most (``plan_samples``, ``hrcd plan --samples``); the
memory check bounds them further by the product."""

PLAN_SAMPLES = 64
"""Rollouts ``hrcd plan --product`` reads a plan from: the greedy one and 63 sampled (a
policy planning a product it never saw stalls or errs where it is nearly indifferent, and a
near-greedy sample steps past that; docs/generalization.md)."""
MAX_SEEDS = 1000
"""Seeds per algorithm of one comparison."""
MAX_JOBS = 256
"""Processes or trials at once."""

SPIN_COUNT = "1000"
"""``GOMP_SPINCOUNT`` for torch's OpenMP threads unless the environment sets it: how long an
idle thread spins before it sleeps. libgomp's own default (300,000) makes a training run
with more threads than free cores crawl: beside a second run each took a seventh of its
speed or less. Set here because every ``import hrcd...`` loads this module before any hrcd
module imports torch, and libgomp reads it once, when torch loads; measured in
``benchmarks/train.py threads``."""

os.environ.setdefault("GOMP_SPINCOUNT", SPIN_COUNT)


class TooLargeError(ValueError):
    """A product or setting would need more memory than the limit (one line for the user)."""


def usable_cores() -> int:
    """The cores this process may run on: its CPU affinity (``taskset``, a container's
    cpuset), which ``os.cpu_count`` ignores, where the platform tells it."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return os.cpu_count() or 1


def memory_limit() -> int:
    """Bytes one command may plan to allocate."""
    override = os.environ.get("HRCD_MEMORY_GIB")
    if override:
        try:
            return int(float(override) * 2**30)
        except ValueError:
            raise TooLargeError(f"HRCD_MEMORY_GIB={override!r}: expected a number of GiB") from None
    try:
        physical = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # no sysconf here: assume a small machine
        physical = 8 * 2**30
    return physical // 2


def format_bytes(n: float) -> str:
    for unit, size in (("GiB", 2**30), ("MiB", 2**20), ("kiB", 2**10)):
        if n >= size:
            return f"{n / size:.1f} {unit}"
    return f"{n:.0f} B"
