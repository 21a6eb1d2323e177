"""Exhaustive checks over every reachable state of small products: no deadlock, ever."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hrcd import generate, solve
from hrcd.env import env_optimum, make_env
from hrcd.env.core import DONE, Core
from hrcd.env.optimum import joint_actions
from hrcd.env.options import EnvOptions
from hrcd.product import Product
from hrcd.product.generate import with_team


def reachable(product: Product, fail_at: np.ndarray) -> tuple[dict[bytes, list[bytes]], set[bytes]]:  # type: ignore[type-arg]
    """The graph of all states reachable under every allowed joint action (``fail_at``: per
    robot and task, the unit each robot fails on)."""
    batch = 32
    root = Core(product, 1, EnvOptions(deterministic=False))
    joint = joint_actions(root.n_agents)
    J = len(joint)
    core = Core(product, batch * J, EnvOptions(deterministic=False, max_steps=10**9))
    root.reset(np.array([0]), [np.random.default_rng(0)])
    root.fail_at[0] = fail_at.reshape(root.fail_at.shape[1:])
    kw = core.key_width
    start = root.S[0].copy()
    rows = {start[:kw].tobytes(): start}
    edges: dict[bytes, list[bytes]] = {}
    terminal: set[bytes] = set()
    frontier = [start[:kw].tobytes()]
    actions = np.tile(joint, (batch, 1))
    while frontier:
        chunk, frontier = frontier[:batch], frontier[batch:]
        for i in range(batch):
            core.S[i * J : (i + 1) * J] = rows[chunk[min(i, len(chunk) - 1)]]
        core.S[:, -1] = 0
        mask = core.avail_actions()
        valid = np.take_along_axis(mask, actions[..., None], axis=-1)[..., 0].all(axis=1)
        out = core.step(actions)
        for i, key in enumerate(chunk):
            succ = edges.setdefault(key, [])
            for s in range(i * J, (i + 1) * J):
                if not valid[s]:
                    continue
                ck = core.S[s, :kw].tobytes()
                succ.append(ck)
                if ck not in rows:
                    rows[ck] = core.S[s].copy()
                    if out.terminated[s]:
                        terminal.add(ck)
                        edges[ck] = []
                    else:
                        frontier.append(ck)
    return edges, terminal


def small_products() -> list[Product]:
    out = []
    for seed in range(12):
        mode = "layered" if seed % 2 else "dag"
        out.append(
            generate(
                3 + seed % 3,
                mode,
                300 + seed,
                fail_prob=0.5,
                fail_screwless=seed % 3 == 0,
                max_verify=seed % 2,
                max_duration=2,
                single_role_share=0.4,
            )
        )
    return out


def small_team_products() -> list[Product]:
    """Teams of 3 on 3-task products and of 4 on a 2-task one: failures, tools, a tool
    change, zones."""
    out = []
    for seed in range(3):
        base = generate(
            3 - seed // 2,
            "layered" if seed % 2 else "dag",
            700 + seed,
            fail_prob=0.5,
            max_duration=2,
            single_role_share=0.3,
        )
        humans, robots = ((1, 2), (2, 1), (2, 2))[seed]
        out.append(with_team(base, humans, robots, seed=seed, tool_change=1, zones=1))
    return out


@pytest.mark.parametrize(
    "product", small_products() + small_team_products(), ids=lambda p: p.source
)
def test_no_reachable_deadlock(product: Product) -> None:
    """From every reachable state, for every way the robots' attempts can fail (each screw;
    a task without screws as a whole), the episode can still finish (every state reaches a
    terminal state). Robots draw one number per screw (hrcd.env.core), so robots with one
    failure probability fail on the same screw: one choice per task covers them all. In a
    team the choices are the first screw and never (a later screw only changes how much is
    left), for time."""
    robots = [a for a in product.team if a.kind == "robot"]
    fails = [
        [(s := product.spec_of(t, r)) is not None and s.fail_prob > 0 for t in product.tasks]
        for r in robots
    ]
    choices = [
        ([0, t.units] if not product.is_pair else range(t.units + 1))
        if any(f[k] for f in fails)
        else [t.units]
        for k, t in enumerate(product.tasks)
    ]
    total = 0
    for chosen in itertools.product(*choices):
        units = [t.units for t in product.tasks]
        fail_at = np.array([[c if f[k] else units[k] for k, c in enumerate(chosen)] for f in fails])
        edges, terminal = reachable(product, fail_at)
        assert terminal, "no terminal state reachable"
        reverse: dict[bytes, list[bytes]] = {}
        for a, bs in edges.items():
            for b in bs:
                reverse.setdefault(b, []).append(a)
        alive, todo = set(terminal), list(terminal)
        while todo:
            for a in reverse.get(todo.pop(), []):
                if a not in alive:
                    alive.add(a)
                    todo.append(a)
        stuck = set(edges) - alive
        assert not stuck, f"{len(stuck)} of {len(edges)} reachable states cannot finish"
        total += len(edges)
    assert total > 20  # the search did explore


@pytest.mark.parametrize("seed", range(8))
def test_env_optimum_is_exact_and_replays(seed: int) -> None:
    p = generate(4 + seed % 3, "layered" if seed % 2 else "dag", 500 + seed, max_duration=3)
    best = env_optimum(p)
    dijkstra = env_optimum(p, heuristic=False)
    assert best.best_return == pytest.approx(dijkstra.best_return)
    assert best.best_return <= -solve(p).objective + 1e-9
    # the episode's plan is no better than J*, and walking only added to it
    assert -solve(p).objective + 1e-9 >= -best.plan.objective >= best.best_return - 1e-9
    env = make_env(p, deterministic=True)
    env.reset()
    ret = 0.0
    for h, r in best.actions:
        _, rew, term, _, _ = env.step({"human": h, "robot": r})
        ret += rew["human"]
    assert term["human"] and ret == pytest.approx(best.best_return)
    assert (env.core.status == DONE).all()


def test_env_optimum_of_the_paper_module(paper_path) -> None:  # type: ignore[no-untyped-def]
    from hrcd import load_product

    p = load_product(paper_path)
    best = env_optimum(p)
    assert best.best_return <= -solve(p).objective
    assert best.seconds < 5
