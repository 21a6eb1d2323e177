"""Why a trained policy stands beside a task it could start: one run, then its greedy rollout.

    OMP_NUM_THREADS=1 python benchmarks/stall.py [--tasks 12] [--mode dag] [--product-seed 9]
                                                 [--seed 1] [--set FIELD=VALUE ...]

Trains ``hrcd.generate(tasks, mode, product_seed)`` with the default config (pure RL; or
``--set`` overrides) and walks the last policy's greedy rollout in the deterministic env. At
the first step where an agent stands (STAY, not busy) although one of its moves would start a
task, it prints the agent's utilities and the mixer's Q_tot for each of its available
actions, and, for standing and for each move that starts a task, what the policy's own
continuation does after that one step (greedy from there): its cost, whether it finishes,
and its discounted shaped return with the learner's bootstrap at the cut (Q_tot of the greedy
joint action there) — the quantity Q_tot estimates. One standing step's shaped reward is
−time_cost + (γ − 1)·Φ. docs/learning.md ("Why a policy stalls") has the measurements.
"""

from __future__ import annotations

import argparse
import copy
import time
from typing import Any

import numpy as np
import torch

from hrcd import generate
from hrcd.env.core import ACTIONS, STAY, Core
from hrcd.env.options import EnvOptions
from hrcd.learn import TrainConfig, Trainer
from hrcd.learn.config import parse_overrides
from hrcd.learn.setup import solve_setup


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tasks", type=int, default=12)
    ap.add_argument("--mode", choices=("dag", "layered"), default="dag")
    ap.add_argument("--product-seed", type=int, default=9)
    ap.add_argument("--seed", type=int, default=1, help="the training seed")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    args = ap.parse_args()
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


if __name__ == "__main__":
    main()
