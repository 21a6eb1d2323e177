"""``hrcd calibrate DB PRODUCT``: the product's durations and failure probabilities as the
recorded packs of a station file measured them.

Every event of every pack is replayed through the station's state machine, so each job is
known with its agent, start and end:

- a job that ended ``done`` and was not a takeover gives one realized duration of its
  (task, agent): end − start, less the tool change that came first. The estimate is the
  median of them (rounded to a whole step), with their count.
- a robot's attempt gives per-screw evidence: ``done`` is ``units`` successes, a ``fail``
  at screw ``k`` is ``k`` successes and one failure. With the file's ``fail_prob`` p as the
  prior mean and ``prior_units`` as its weight, the posterior is Beta(a, b) with a = p n +
  failures and b = (1 − p) n + successes (each of p n and (1 − p) n at least 0.5, so that a
  prior of 0 or 1 still learns); the estimate is its mean, with its 90 % interval. A task
  the file says never fails and that never failed keeps 0: no evidence says otherwise.

A (task, agent) without observations keeps the file's numbers. The calibrated product
writes each number where the file would: the kind's spec when the team has one agent of
that kind (the pair), else that agent's ``by`` entry.
"""

from __future__ import annotations

import dataclasses
import statistics
from collections.abc import Sequence
from dataclasses import dataclass

from hrcd.product import Product, Task
from hrcd.station.ledger import Ledger, LedgerError
from hrcd.station.machine import Job, Machine

__all__ = ["DEFAULT_PRIOR_UNITS", "Calibration", "Estimate", "calibrate"]

DEFAULT_PRIOR_UNITS = 20.0
"""The prior's weight in screws: a file's fail_prob counts as 20 observed screws."""


@dataclass(frozen=True)
class Estimate:
    """What the packs say about one (task, agent)."""

    task: str
    agent: str
    duration: int | None
    """Median realized duration in steps (None: never done by it, not a takeover)."""
    durations: int
    """How many realized durations the median is of."""
    fail_prob: float | None = None
    """Posterior mean per screw (robots; None: never attempted)."""
    interval: tuple[float, float] | None = None
    """The posterior's 90 % interval."""
    attempts: int = 0
    screws: int = 0
    """Screws tried (successes and failures)."""
    failures: int = 0


@dataclass(frozen=True)
class Calibration:
    packs: int
    estimates: tuple[Estimate, ...]
    product: Product
    """The calibrated product."""
    changes: tuple[str, ...]
    """Each changed field, in words: ``task.agent.field: old -> new (why)``."""


def calibrate(
    ledger: Ledger, product: Product, prior_units: float = DEFAULT_PRIOR_UNITS
) -> Calibration:
    """Estimates from every finished and unfinished pack of ``ledger`` (whose product must
    be ``product``'s tasks and team), and the product with them."""
    stored = ledger.product()
    if stored is None:
        raise LedgerError(f"{ledger.path}: an empty station file (no product)")
    if [t.id for t in stored.tasks] != [t.id for t in product.tasks] or [
        a.id for a in stored.team
    ] != [a.id for a in product.team]:
        raise LedgerError(
            f"{ledger.path}: its packs are of '{stored.name}', whose tasks or team differ "
            f"from {product.source}'s"
        )
    durations: dict[tuple[str, str], list[int]] = {}
    tries: dict[tuple[str, str], list[int]] = {}  # attempts, screws, failures
    packs = ledger.packs()
    for pack in packs:
        machine = Machine(stored)
        running: dict[str, Job] = {}
        for rec in ledger.replay(machine, pack):
            ev = rec.event
            job = running.get(ev.who)
            running = dict(machine.active)
            if job is None or ev.event not in ("done", "fail"):
                continue
            key = (ev.task, ev.who)
            if ev.event == "done" and not job.takeover:
                durations.setdefault(key, []).append(ev.time - job.start - job.setup)
            if job.role == "robot":
                seen = tries.setdefault(key, [0, 0, 0])
                seen[0] += 1
                if ev.event == "done":
                    seen[1] += stored.task(ev.task).units
                else:
                    seen[1] += (ev.screw or 0) + 1
                    seen[2] += 1
    estimates = []
    for t in product.tasks:
        for agent in product.team:
            spec = product.spec_of(t, agent)
            if spec is None:
                continue
            key = (t.id, agent.id)
            realized = durations.get(key, [])
            est = Estimate(
                t.id,
                agent.id,
                round(statistics.median(realized)) if realized else None,
                len(realized),
            )
            if agent.kind == "robot" and key in tries and (tries[key][2] or spec.fail_prob):
                attempts, screws, failures = tries[key]
                a = max(0.5, spec.fail_prob * prior_units) + failures
                b = max(0.5, (1 - spec.fail_prob) * prior_units) + screws - failures
                est = dataclasses.replace(
                    est,
                    fail_prob=a / (a + b),
                    interval=_beta_interval(a, b),
                    attempts=attempts,
                    screws=screws,
                    failures=failures,
                )
            if est.durations or est.attempts:
                estimates.append(est)
    calibrated, changes = _apply(product, estimates, prior_units)
    return Calibration(len(packs), tuple(estimates), calibrated, tuple(changes))


def _beta_interval(a: float, b: float) -> tuple[float, float]:
    from scipy.stats import beta

    lo, hi = beta.ppf([0.05, 0.95], a, b)
    return float(lo), float(hi)


def _apply(
    product: Product, estimates: Sequence[Estimate], prior_units: float
) -> tuple[Product, list[str]]:
    """The product with the estimates written where the file keeps them, and the changes."""
    by_task: dict[str, list[Estimate]] = {}
    for e in estimates:
        by_task.setdefault(e.task, []).append(e)
    kinds = {a.id: a.kind for a in product.team}
    alone = {kind for kind in ("human", "robot") if sum(k == kind for k in kinds.values()) == 1}
    changes: list[str] = []
    tasks: list[Task] = []
    for t in product.tasks:
        new = t
        for e in by_task.get(t.id, []):
            kind = kinds[e.agent]
            agent = product.agent(e.agent)
            old = product.spec_of(new, agent)
            assert old is not None
            spec = old
            if e.duration is not None and e.duration >= 1 and e.duration != old.duration:
                spec = dataclasses.replace(spec, duration=e.duration)
                changes.append(
                    f"{t.id}.{e.agent}.duration: {old.duration} -> {e.duration} "
                    f"(median of {e.durations} realized)"
                )
            if e.fail_prob is not None and e.interval is not None:
                p = round(e.fail_prob, 4)
                if p != old.fail_prob:
                    lo, hi = e.interval
                    spec = dataclasses.replace(spec, fail_prob=p)
                    changes.append(
                        f"{t.id}.{e.agent}.fail_prob: {old.fail_prob:g} -> {p:g} (posterior "
                        f"mean, 90 % interval {lo:.4f}-{hi:.4f}, {e.failures} failures in "
                        f"{e.screws} screws of {e.attempts} attempts, prior weight "
                        f"{prior_units:g} screws)"
                    )
            if spec is old:
                continue
            if kind in alone and kind == "human":
                new = dataclasses.replace(new, human=spec)
            elif kind in alone:
                new = dataclasses.replace(new, robot=spec)
            else:
                by = dict(new.by)
                by[e.agent] = spec
                new = dataclasses.replace(new, by=tuple(by.items()))
        tasks.append(new)
    return dataclasses.replace(product, tasks=tuple(tasks)), changes
