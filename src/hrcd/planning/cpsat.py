"""What the CP-SAT models (the joint model, a level's allocation) share: integer scaling of
costs and the solver's settings."""

from __future__ import annotations

from ortools.sat.python import cp_model

from hrcd.basics.limits import usable_cores

__all__ = ["cp_solver", "integer_scale"]


def integer_scale(values: list[float]) -> int:
    """The smallest power of ten (at most 10^6) that makes every value integral: CP-SAT's
    objective needs integers, and costs such as 7.2 are not."""
    for k in range(7):
        f = 10**k
        if all(abs(v * f - round(v * f)) < 1e-6 for v in values):
            return int(f)
    return 1_000_000


def cp_solver(time_limit: float | None, workers: int | None, seed: int) -> cp_model.CpSolver:
    solver = cp_model.CpSolver()
    solver.parameters.num_workers = workers or min(8, usable_cores())
    solver.parameters.random_seed = seed
    # parallel workers racing to a solution pick among equally good plans by timing; a
    # product has many, and the plan found is what a training run walks and takes its
    # step limit from, so the workers take turns instead: the same plan every time
    solver.parameters.interleave_search = True
    # CP-SAT's own Ctrl-C handler would replace Python's for the rest of the process, so
    # a later Ctrl-C kills hrcd outright (no cleanup of worker processes or files)
    solver.parameters.catch_sigint_signal = False
    if time_limit is not None:
        solver.parameters.max_time_in_seconds = float(time_limit)
    return solver
