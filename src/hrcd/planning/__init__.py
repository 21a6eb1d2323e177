"""Plans and the exact optimum, for the paper's pair and for any team (the pair is the
default team).

- :mod:`~hrcd.planning.plan`: plans, J, the gap to J*, the plan checker;
- :mod:`~hrcd.planning.retime`: the earliest-start schedule of given task orders;
- :mod:`~hrcd.planning.midstate`: the mid-disassembly state and the takeover rule;
- :mod:`~hrcd.planning.cpsat`: what the CP-SAT models share;
- :mod:`~hrcd.planning.model`: the joint CP-SAT model (agents, tools, zones, states,
  known failures);
- :mod:`~hrcd.planning.levels`: the exact decomposition of a layered product;
- :mod:`~hrcd.planning.solve`: which of them plans a product;
- :mod:`~hrcd.planning.teamsizes`: the optimum for several team sizes (``--compare-teams``).
"""

from hrcd.planning.midstate import DisassemblyState, StateError, load_state
from hrcd.planning.model import SolverError
from hrcd.planning.plan import Plan, ScheduledTask, ScheduleError, ToolChange, make_plan
from hrcd.planning.retime import manual_plan, retime, retime_sequence
from hrcd.planning.solve import MACHINE_FREE_WORKERS, solve, solve_knowing_failures

__all__ = [
    "MACHINE_FREE_WORKERS",
    "DisassemblyState",
    "Plan",
    "ScheduleError",
    "ScheduledTask",
    "SolverError",
    "StateError",
    "ToolChange",
    "load_state",
    "make_plan",
    "manual_plan",
    "retime",
    "retime_sequence",
    "solve",
    "solve_knowing_failures",
]
