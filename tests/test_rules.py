"""Exhaustive checks over every reachable state of small products: no deadlock, ever."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from hrcd import generate, solve
from hrcd.env import env_optimum, make_env
from hrcd.env.core import DONE, Core
from hrcd.env.optimum import JOINT
from hrcd.product import Product


def reachable(product: Product, fail_at: np.ndarray) -> tuple[dict[bytes, list[bytes]], set[bytes]]:  # type: ignore[type-arg]
    """The graph of all states reachable under every allowed joint action."""
    batch = 32
    core = Core(product, batch * 16, deterministic=False, max_steps=10**9)
    root = Core(product, 1, deterministic=False)
    root.reset(np.array([0]), [np.random.default_rng(0)])
    root.fail_at[0] = fail_at
    kw = core.key_width
    start = root.S[0].copy()
    rows = {start[:kw].tobytes(): start}
    edges: dict[bytes, list[bytes]] = {}
    terminal: set[bytes] = set()
    frontier = [start[:kw].tobytes()]
    actions = np.tile(JOINT, (batch, 1))
    while frontier:
        chunk, frontier = frontier[:batch], frontier[batch:]
        for i in range(batch):
            core.S[i * 16 : (i + 1) * 16] = rows[chunk[min(i, len(chunk) - 1)]]
        core.S[:, -1] = 0
        mask = core.avail_actions()
        slots = np.arange(len(actions))
        valid = mask[slots, 0, actions[:, 0]] & mask[slots, 1, actions[:, 1]]
        out = core.step(actions)
        for i, key in enumerate(chunk):
            succ = edges.setdefault(key, [])
            for s in range(i * 16, (i + 1) * 16):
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


@pytest.mark.parametrize("product", small_products(), ids=lambda p: p.name)
def test_no_reachable_deadlock(product: Product) -> None:
    """From every reachable state, for every way the robot's attempts can fail (each screw;
    a task without screws as a whole), the episode can still finish (every state reaches a
    terminal state)."""
    choices = [range(t.units + 1) if t.may_fail else [t.units] for t in product.tasks]
    total = 0
    for fail_at in itertools.product(*choices):
        edges, terminal = reachable(product, np.array(fail_at))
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
