"""hrcd: human-robot collaborative disassembly planning for retired EV batteries.

    import hrcd
    product = hrcd.load_product("examples/ms372p5s_module.yaml")
    plan = hrcd.solve(product)              # exact optimum (OR-Tools CP-SAT)

docs/api.md documents the public API. The grid world (``make_env``, ``env_optimum``) and the
learner (``train``) load on first use, so that reading and solving products imports
neither PettingZoo nor torch.
"""

from typing import TYPE_CHECKING, Any

from hrcd.basics.version import __version__ as __version__
from hrcd.planning.midstate import DisassemblyState, StateError, load_state
from hrcd.planning.model import SolverError
from hrcd.planning.plan import Plan, ScheduledTask, ScheduleError, make_plan
from hrcd.planning.retime import manual_plan, retime
from hrcd.planning.solve import solve
from hrcd.product import ROLES, Product, ProductError, RoleSpec, Task, load_product, parse_product
from hrcd.product.generate import generate

__all__ = [
    "ROLES",
    "DisassemblyState",
    "Plan",
    "Product",
    "ProductError",
    "RoleSpec",
    "ScheduleError",
    "ScheduledTask",
    "SolverError",
    "StateError",
    "Task",
    "env_optimum",
    "generate",
    "load_product",
    "load_state",
    "make_env",
    "make_plan",
    "manual_plan",
    "parse_product",
    "retime",
    "solve",
    "train",
]

if TYPE_CHECKING:
    from hrcd.env import env_optimum, make_env
    from hrcd.learn import train


def __getattr__(name: str) -> Any:
    if name in ("make_env", "env_optimum"):
        import hrcd.env

        return getattr(hrcd.env, name)
    if name == "train":
        from hrcd.learn import train

        return train
    raise AttributeError(f"module 'hrcd' has no attribute '{name}'")
