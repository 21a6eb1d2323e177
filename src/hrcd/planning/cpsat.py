"""What the CP-SAT models (the joint model, a level's allocation) share: integer scaling of
costs, the solver's settings and a solve that answers by a deadline."""

from __future__ import annotations

import threading

from ortools.sat.python import cp_model

from hrcd.basics.limits import usable_cores

__all__ = ["cp_solver", "integer_scale", "solve_answering_by"]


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


class _FirstAfter(cp_model.CpSolverSolutionCallback):
    """Stops the search at the first solution found once the deadline has passed."""

    def __init__(self, deadline: threading.Event) -> None:
        super().__init__()
        self.deadline = deadline
        self.found = threading.Event()

    def on_solution_callback(self) -> None:
        self.found.set()
        if self.deadline.is_set():
            self.stop_search()


def solve_answering_by(
    solver: cp_model.CpSolver, model: cp_model.CpModel, seconds: float | None
) -> int:
    """``solver.solve(model)``, stopped ``seconds`` after it began with its best solution so
    far, or at its first one after that if it had none yet (the time limit still ends it).
    The result is then FEASIBLE where it was not proven; None: solve to the end."""
    if seconds is None:
        return int(solver.solve(model))
    deadline = threading.Event()
    callback = _FirstAfter(deadline)

    def due() -> None:
        deadline.set()
        if callback.found.is_set():
            solver.stop_search()

    timer = threading.Timer(seconds, due)
    timer.daemon = True
    timer.start()
    try:
        return int(solver.solve(model, callback))
    finally:
        timer.cancel()
