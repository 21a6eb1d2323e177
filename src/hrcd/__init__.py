"""hrcd: human-robot collaborative disassembly planning for retired EV batteries.

    import hrcd
    product = hrcd.load_product("examples/ms372p5s_module.yaml")
    plan = hrcd.solve(product)              # exact optimum (OR-Tools CP-SAT)

README.md documents the public API.
"""

from typing import TYPE_CHECKING, Any

from hrcd.env import env_optimum, make_env
from hrcd.generate import generate
from hrcd.product import ROLES, Product, ProductError, RoleSpec, Task, load_product, parse_product
from hrcd.schedule import Plan, ScheduledTask, ScheduleError, make_plan, manual_plan, retime
from hrcd.solver import SolverError, solve

__all__ = [
    "ROLES",
    "Plan",
    "Product",
    "ProductError",
    "RoleSpec",
    "ScheduleError",
    "ScheduledTask",
    "SolverError",
    "Task",
    "env_optimum",
    "generate",
    "load_product",
    "make_env",
    "make_plan",
    "manual_plan",
    "parse_product",
    "retime",
    "solve",
    "train",
]
__version__ = "0.1.0"

if TYPE_CHECKING:
    from hrcd.learn import TrainResult


def train(
    product: Product,
    algo: str = "qmix",
    seed: int = 0,
    episodes: int | None = None,
    seconds: float | None = None,
    **kwargs: Any,
) -> "TrainResult":
    """Train ``algo`` on ``product`` (see :func:`hrcd.learn.train`); torch loads on first use."""
    from hrcd.learn import train as _train

    return _train(product, algo, seed, episodes, seconds, **kwargs)
