"""Why learning runs do what they do, measured: how often ε's random exploration finishes
an episode (``exploration``), why a trained policy stands beside a task it could start
(``stall``), and how the solver's plans walk through the grid world (``walk``).

    python benchmarks/diagnose.py exploration|stall|walk [options]

A part must be named.

``exploration`` — how often ε's random exploration finishes an episode, by step limit and
random action rule.

    python benchmarks/diagnose.py exploration [--sizes 10,12,20] [--modes dag,layered]
                                              [--products 5] [--limits 1,2,4]
                                              [--episodes 200] [--seed 0]

For each generated product (size, mode, product seed 0..P-1) it plays ``--episodes`` episodes
at ε = 1 (every action random, as in the first training episodes) in the vectorized env with
the run's default step limit × each factor of ``--limits``, and prints the share that finish
every task: with the random action uniform over the available ones (PyMARL's ε-greedy, the
default) and with ``explore_moves`` (standing only where no move is available). An agent
that never sees a finished episode never learns what finishing is worth (docs/results.md,
"Why pure RL does not finish a 20-task product").

``stall`` — why a trained policy stands beside a task it could start: one run, then its
greedy rollout.

    OMP_NUM_THREADS=1 python benchmarks/diagnose.py stall [--tasks 12] [--mode dag]
                                                          [--product-seed 9] [--seed 1]
                                                          [--set FIELD=VALUE ...]

Trains ``hrcd.generate(tasks, mode, product_seed)`` with the default config (pure RL; or
``--set`` overrides) and walks the last policy's greedy rollout in the deterministic env. At
the first step where an agent stands (STAY, not busy) although one of its moves would start a
task, it prints the agent's utilities and the mixer's Q_tot for each of its available
actions, and, for standing and for each move that starts a task, what the policy's own
continuation does after that one step (greedy from there): its cost, whether it finishes,
and its discounted shaped return with the learner's bootstrap at the cut (Q_tot of the greedy
joint action there) — the quantity Q_tot estimates. One standing step's shaped reward is
−time_cost + (γ − 1)·Φ. docs/learning.md ("Why a policy stalls") has the measurements.

``walk`` — the solver's plans walked through the grid world: how many can be, and at what
J.

    python benchmarks/diagnose.py walk [--sizes 8,12,20,30,40] [--products 5] [--each]
                                       [--optimum] [--expansions 2000000]

For each size and mode, ``--products`` generated products (seeds 0..), two walks side by
side: ``hrcd.env.walk.walk_plan`` of CP-SAT's optimal plan's task orders, and
``hrcd.env.walk.demonstration_walk`` (the better of that walk and the walk of the solver's
best plan in level order), which is what ``TrainConfig.demonstrations`` puts in the replay.
Prints, for each, how many walked to the end and the median and worst gap of the walked
plan's J to J* (a block can bar the way to the plan's next task, and the grid world has no
move up, so the walk may reorder or hand a task over), and the median of the walk's episode
cost (−return: J plus the walking and waiting the grid world charges) above J*: what a
policy that walks an optimal plan this way pays in the env's own return. ``--each`` also
prints every product's J*, and each walk's J and episode cost.

``--optimum`` adds a third column: the grid world's own cheapest episode (``hrcd.env_optimum``,
exact A* over the env's dynamics, at most ``--expansions`` states a product; "walked" counts
the products it proved within that) and the J of its retimed plan. That episode is the best a
learner of the env's return can do, so its plan's gap to J* is the ceiling on what pure RL
reaches by the greedy policy alone.
"""

from __future__ import annotations

import argparse
import copy
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from hrcd import env_optimum, generate
from hrcd.env.core import ACTIONS, N_ACTIONS, STAY, Core
from hrcd.env.options import EnvOptions
from hrcd.env.vector import VecEnv
from hrcd.env.walk import Walk, WalkError, demonstration_walk, walk_plan
from hrcd.learn import TrainConfig, Trainer
from hrcd.learn.acting import select_actions
from hrcd.learn.config import parse_overrides
from hrcd.learn.setup import solve_setup
from hrcd.planning.plan import Plan
from hrcd.planning.solve import solve
from hrcd.product import Product


# ---------------------------------------------------------------------- exploration
def finished_share(vec: VecEnv, moves: bool, seed: int) -> float:
    """The share of ``vec``'s episodes (one per env) that random actions finish."""
    rng = np.random.default_rng(seed)
    _, _, avail = vec.reset()
    q = torch.zeros(vec.num_envs, vec.core.n_agents, N_ACTIONS)
    finished = np.zeros(vec.num_envs, dtype=bool)
    ended = np.zeros(vec.num_envs, dtype=bool)
    for _ in range(vec.core.max_steps):
        out = vec.step(select_actions(q, avail, 1.0, rng, masked=True, moves=moves))
        finished |= out.terminated & ~ended
        ended |= out.terminated | out.truncated
        avail = out.avail
        if ended.all():
            break
    return float(finished.mean())


def exploration_main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(
        prog="diagnose.py exploration",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--sizes", default="10,12,20")
    ap.add_argument("--modes", default="dag,layered")
    ap.add_argument("--products", type=int, default=5)
    ap.add_argument("--limits", default="1,2,4", help="factors of the default step limit")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    factors = [float(x) for x in args.limits.split(",")]
    print(
        f"{args.episodes} episodes at ε = 1 per product; share finished (median over "
        f"{args.products} products, min–max), uniform random / explore_moves"
    )
    head = " | ".join(f"limit × {f:g}" for f in factors)
    print(f"| tasks | mode | default limit (median) | {head} |")
    print("|---|---|---|" + "---|" * len(factors))
    for n in (int(x) for x in args.sizes.split(",")):
        for mode in args.modes.split(","):
            limits: list[int] = []
            cells: dict[float, dict[bool, list[float]]] = {
                f: {False: [], True: []} for f in factors
            }
            for pseed in range(args.products):
                product = generate(n, mode, pseed)
                setup, _ = solve_setup(product, TrainConfig())
                limits.append(setup.step_limit)
                for f in factors:
                    steps = max(1, round(f * setup.step_limit))
                    vec = VecEnv(
                        product, args.episodes, EnvOptions(max_steps=steps), seed=args.seed
                    )
                    for moves in (False, True):
                        cells[f][moves].append(finished_share(vec, moves, args.seed))
            row = " | ".join(
                " / ".join(_spread(cells[f][moves]) for moves in (False, True)) for f in factors
            )
            print(f"| {n} | {mode} | {statistics.median(limits):g} | {row} |", flush=True)


def _spread(shares: list[float]) -> str:
    return f"{statistics.median(shares):.0%} ({min(shares):.0%}–{max(shares):.0%})"


# ---------------------------------------------------------------------- stall
def stall_main(argv: list[str]) -> None:
    """``diagnose.py stall``."""
    ap = argparse.ArgumentParser(
        prog="diagnose.py stall",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--tasks", type=int, default=12)
    ap.add_argument("--mode", choices=("dag", "layered"), default="dag")
    ap.add_argument("--product-seed", type=int, default=9)
    ap.add_argument("--seed", type=int, default=1, help="the training seed")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    args = ap.parse_args(argv)
    product = generate(args.tasks, args.mode, args.product_seed)
    cfg = TrainConfig(seed=args.seed, **parse_overrides(args.set))
    setup, _ = solve_setup(product, cfg)
    t0 = time.perf_counter()
    trainer = Trainer(product, cfg, setup)
    result = trainer.run()
    last = result.last_plan
    print(
        f"{product.name}: {trainer.episode} episodes in {time.perf_counter() - t0:.0f} s; "
        f"J* {setup.optimum:g}; the run's plan: "
        + ("none" if result.plan is None else f"gap {result.gap:.2%}")
        + f"; the last policy's: {'none' if last is None else f'J {last.objective:g}'}; "
        f"step limit {setup.step_limit}; γ {setup.gamma:.5f}"
    )
    agent, mixer = trainer.agent, trainer.learner.mixer
    lag = cfg.shaping_lag if cfg.shaping else 0.0
    walk = cfg.shaping_walk if cfg.shaping else 0.0
    gamma = setup.gamma

    def q_tot(core: Core, qv: np.ndarray, joint: np.ndarray) -> float:
        chosen = torch.tensor([[qv[0, joint[0]], qv[1, joint[1]]]], dtype=torch.float32)
        if mixer is None:
            return float(chosen.sum())
        state = torch.from_numpy(core.global_state()).float()
        return float(mixer(chosen, state).reshape(-1)[0])

    def utilities(core: Core, hidden: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, Any]:
        ok = core.startable()
        avail = core.avail_actions(ok)
        q, hidden = agent(torch.from_numpy(core.observe(ok)).view(2, -1), hidden)
        qv = np.where(avail[0], q.view(2, -1).numpy(), -np.inf)
        return ok, avail, qv, hidden

    def continuation(core: Core, hidden: Any, first: np.ndarray) -> tuple[float, bool, float]:
        """``first``, then greedy: cost, finished, discounted shaped return (bootstrapped)."""
        cost, ret, disc = 0.0, 0.0, 1.0
        phi = float(core.potential(lag, walk)[0])
        joint: np.ndarray | None = first
        with torch.no_grad():
            while True:
                ok, avail, qv, hidden = utilities(core, hidden)
                if joint is None:
                    joint = qv.argmax(-1)
                out = core.step(joint[None, :], ok, avail)
                joint = None
                r = float(out.reward[0])
                cost -= r
                done = bool(out.terminated[0])
                after = float(core.potential(lag, walk)[0])  # the core does not reset itself
                ret += disc * (r + gamma * after - phi)
                disc, phi = disc * gamma, after
                if done:
                    return cost, True, ret
                if out.truncated[0]:
                    _, _, qn, _ = utilities(core, hidden)
                    return cost, False, ret + disc * q_tot(core, qn, qn.argmax(-1))

    core = Core(
        product,
        1,
        EnvOptions(
            deterministic=True,
            max_steps=setup.step_limit,
            agent_id=True,
            last_action=True,
            task_view=cfg.obs == "features",
        ),
    )
    core.reset(np.arange(1), [np.random.default_rng(0)])
    hidden = agent.init_hidden(2, trainer.learner.device)
    spent = 0.0
    with torch.no_grad():
        for t in range(setup.step_limit):
            ok, avail, qv, after_hidden = utilities(core, hidden)
            a = qv.argmax(-1)
            for k in range(2):
                if a[k] != STAY or core.busy[0, k] > 0:
                    continue
                starters = []
                for m in range(len(ACTIONS)):
                    if m == STAY or not avail[0, k, m]:
                        continue
                    trial, joint = copy.deepcopy(core), a.copy()
                    joint[k] = m
                    trial.step(joint[None, :], ok, avail)
                    if trial.busy[0, k] > 0:
                        starters.append(m)
                if not starters:
                    continue
                who = ("human", "robot")[k]
                print(f"step {t}: the {who} at row {core.row[0, k]}, col {core.col[0, k]} stands")
                for m in range(len(ACTIONS)):
                    if avail[0, k, m]:
                        joint = a.copy()
                        joint[k] = m
                        print(
                            f"  {ACTIONS[m]:>5}: utility {qv[k, m]:8.3f}, Q_tot "
                            f"{q_tot(core, qv, joint):8.3f}"
                            + ("  (starts a task)" if m in starters else "")
                        )
                phi = float(core.potential(lag, walk)[0])
                standing = -product.time_cost + (gamma - 1) * phi
                print(
                    f"  one standing step's shaped reward: {standing:.3f} (time cost "
                    f"{product.time_cost:g}, Φ {phi:.1f})"
                )
                for m in [STAY, *starters]:
                    joint = a.copy()
                    joint[k] = m
                    cost, done, ret = continuation(
                        copy.deepcopy(core), copy.deepcopy(hidden), joint
                    )
                    print(
                        f"  {ACTIONS[m]:>5}, then greedy: cost {spent + cost:.1f}, "
                        f"{'finishes' if done else 'never finishes'}, shaped return {ret:.3f}"
                    )
                return
            out = core.step(a[None, :], ok, avail)
            spent -= float(out.reward[0])
            hidden = after_hidden
            if out.terminated[0] or out.truncated[0]:
                state = "finished" if out.terminated[0] else "was cut"
                print(f"the greedy rollout {state} at step {t} (cost {spent:.1f}): no stall")
                return


# ---------------------------------------------------------------------- walk
WALKS: dict[str, Callable[[Product, Plan], Walk]] = {
    "optimal plan": lambda product, best: walk_plan(product, best.agent_orders()),
    "demonstration": demonstration_walk,
}
OPTIMUM = "env optimum"
TITLES = {"optimal plan": "the optimal plan walked", "demonstration": "the demonstration"}


def _env_best(expansions: int) -> Callable[[Product, Plan], Walk]:
    def best(product: Product, _: Plan) -> Walk:
        try:
            found = env_optimum(product, batch=256, max_expansions=expansions)
        except RuntimeError as exc:  # more states than the cap: not proved, not counted
            raise WalkError(str(exc)) from None
        return Walk(found.actions, -found.best_return, found.plan)

    return best


def _cells(gaps: list[float], costs: list[float], products: int) -> str:
    at = sum(g < 1e-9 for g in gaps)
    med = f"{statistics.median(gaps):.2%}" if gaps else "—"
    worst = f"{max(gaps):.2%}" if gaps else "—"
    cost = f"{statistics.median(costs):.2%}" if costs else "—"
    return f"{f'{len(gaps)}/{products}':>7} {f'{at}/{len(gaps)}':>6} {med:>8} {worst:>7} {cost:>9}"


def walk_main(argv: list[str]) -> None:
    """``diagnose.py walk``."""
    ap = argparse.ArgumentParser(
        prog="diagnose.py walk",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("--sizes", default="8,12,20,30,40")
    ap.add_argument("--products", type=int, default=5)
    ap.add_argument("--each", action="store_true", help="a line per product too")
    ap.add_argument("--optimum", action="store_true", help="the env's own best episode too")
    ap.add_argument("--expansions", type=int, default=2_000_000, help="the search's cap")
    args = ap.parse_args(argv)
    walks = dict(WALKS)
    if args.optimum:
        walks[OPTIMUM] = _env_best(args.expansions)
    head = f"{'walked':>7} {'at J*':>6} {'gap med':>8} {'worst':>7} {'cost med':>9}"
    titles = [TITLES.get(name, name) for name in walks]
    print(f"{'':14} " + " | ".join(f"{t:<41}" for t in titles).rstrip())
    print(f"{'tasks':>5} {'mode':<8} " + " | ".join([head] * len(walks)))
    for n in (int(x) for x in args.sizes.split(",")):
        for mode in ("layered", "dag"):
            gaps: dict[str, list[float]] = {name: [] for name in walks}
            costs: dict[str, list[float]] = {name: [] for name in walks}
            for seed in range(args.products):
                product = generate(n, mode, seed)
                best = solve(product)
                for name, walk in walks.items():
                    try:
                        walked = walk(product, best)
                    except WalkError:
                        continue
                    j = walked.plan.objective
                    gaps[name].append(max(0.0, (j - best.objective) / best.objective))
                    costs[name].append(walked.cost / best.objective - 1)
                    if args.each:
                        print(
                            f"      {product.name}: J* {best.objective:g}, {name}: "
                            f"J {j:g}, episode cost {walked.cost:g}"
                        )
            cells = " | ".join(_cells(gaps[k], costs[k], args.products) for k in walks)
            print(f"{n:>5} {mode:<8} {cells}")


PARTS = {
    "exploration": exploration_main,
    "stall": stall_main,
    "walk": walk_main,
}


def main() -> None:
    argv = sys.argv[1:]
    if not argv or argv[0] not in PARTS:
        raise SystemExit(f"usage: diagnose.py {'|'.join(PARTS)} [options] (--help after a part)")
    PARTS[argv[0]](argv[1:])


if __name__ == "__main__":
    main()
