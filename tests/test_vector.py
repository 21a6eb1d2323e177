"""The vectorized env equals the single env, step by step (same seeds, failures on)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hrcd import generate, load_product
from hrcd.env import VecEnv, make_env
from hrcd.env.features import VIEW_FEATURES
from hrcd.env.options import EnvOptions
from hrcd.env.vector import Backend
from hrcd.product import Product
from hrcd.product.generate import with_team

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
CASES = [
    load_product(EXAMPLES / "ms372p5s_module.yaml"),
    generate(8, "layered", 11, fail_prob=0.35),
    generate(9, "dag", 12, fail_prob=0.35),
    generate(5, "dag", 13, fail_prob=0.6, single_role_share=0.4),
    generate(7, "dag", 14, fail_prob=0.4, fail_screwless=True, max_verify=3),
]


BACKENDS = ["numpy", "numba"]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("product", CASES, ids=lambda p: p.name)
def test_vector_equals_single(product: Product, backend: Backend) -> None:
    B, steps, seed = 6, 700, 100
    vec = VecEnv(
        product,
        B,
        EnvOptions(agent_id=True, last_action=True, max_steps=60),
        seed=seed,
        backend=backend,
    )
    singles = [
        make_env(product, seed=seed + i, agent_id=True, last_action=True, max_steps=60)
        for i in range(B)
    ]
    v_obs, v_state, v_avail = vec.reset()
    s_obs = [env.reset()[0] for env in singles]
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(steps):
        for i, env in enumerate(singles):
            for j, a in enumerate(env.possible_agents):
                assert np.array_equal(s_obs[i][a]["observation"], v_obs[i, j])
                assert np.array_equal(s_obs[i][a]["action_mask"].astype(bool), v_avail[i, j])
            assert np.array_equal(env.state(), v_state[i])
        # mostly legal actions, some illegal ones to exercise the penalty path
        legal = np.array(
            [[rng.choice(np.flatnonzero(v_avail[i, j])) for j in range(2)] for i in range(B)]
        )
        actions = np.where(rng.random((B, 2)) < 0.1, rng.integers(0, 4, (B, 2)), legal)
        out = vec.step(actions)
        for i, env in enumerate(singles):
            obs, rew, term, trunc, _ = env.step(
                {"human": int(actions[i, 0]), "robot": int(actions[i, 1])}
            )
            assert rew["human"] == pytest.approx(out.reward[i], abs=0)
            assert term["human"] == out.terminated[i] and trunc["human"] == out.truncated[i]
            if term["human"] or trunc["human"]:
                episodes += 1
                assert np.array_equal(obs["human"]["observation"], out.final_obs[i, 0])
                assert np.array_equal(env.state(), out.final_state[i])
                obs, _ = env.reset()  # the vectorized env auto-resets
            s_obs[i] = obs
        v_obs, v_state, v_avail = out.obs, out.state, out.avail
    assert episodes >= 2 * B


COMPILED_CASES = [
    *CASES,
    load_product(EXAMPLES / "pack_top_cover.yaml"),
    generate(12, "dag", 3, fail_prob=0.3),
    generate(23, "layered", 4, fail_prob=0.2),
    generate(40, "dag", 5, fail_prob=0.1, single_role_share=0.3),
    generate(30, "layered", 7, fail_prob=0.3, fail_screwless=True, max_verify=2),
    generate(150, "dag", 6, fail_prob=0.05),  # NumPy sums 128+ terms in halves
    # teams: tools and changes, zones, several humans and robots
    load_product(EXAMPLES / "ms372p5s_team.yaml"),
    load_product(EXAMPLES / "pack_cell.yaml"),
    with_team(generate(9, "dag", 31, fail_prob=0.4, max_verify=2), 2, 2, seed=1),
    with_team(generate(15, "dag", 33, fail_prob=0.4, max_verify=2), 2, 1, seed=3),
    with_team(generate(21, "layered", 35, fail_prob=0.3), 2, 3, seed=5),
]


@pytest.mark.parametrize("product", COMPILED_CASES, ids=lambda p: p.name)
def test_compiled_equals_numpy(product: Product) -> None:
    """The compiled kernels and the NumPy core, side by side over long random runs with
    failures on: identical obs, state, masks, rewards, dones and shaping potentials, for
    the pair and for teams, and the same retimed J of each finished episode's plan."""
    B, steps = 32, 400 if len(product.tasks) < 100 else 120
    options = EnvOptions(agent_id=True, last_action=True, max_steps=80)
    kw = {"seed": 7, "lag_weight": 1.0, "walk_weight": 0.5, "retime": True}
    ref = VecEnv(product, B, options, backend="numpy", **kw)  # type: ignore[arg-type]
    fast = VecEnv(product, B, options, backend="numba", **kw)  # type: ignore[arg-type]
    a, b = ref.reset(), fast.reset()
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x, y)
    rng = np.random.default_rng(1)
    avail, dones = a[2], 0
    for _ in range(steps):
        legal = np.argmax(rng.random(avail.shape) * avail, axis=-1)
        A = avail.shape[1]
        actions = np.where(rng.random((B, A)) < 0.05, rng.integers(0, 4, (B, A)), legal)
        r, f = ref.step(actions), fast.step(actions)
        for name in r.__dataclass_fields__:
            assert np.array_equal(getattr(r, name), getattr(f, name), equal_nan=True), name
        assert np.array_equal(ref.core.S, fast.core.S)
        avail, dones = r.avail, dones + int((r.terminated | r.truncated).sum())
    assert dones >= B  # episodes ended (and auto-reset) along the way


def test_compiled_sums_follow_numpys_order() -> None:
    """The potential's cost sum in NumPy's own pairwise order, for every length up to 300
    and a few long ones (NumPy splits runs above 128 in halves)."""
    from hrcd.env.kernels import compile_kernels

    pairwise = compile_kernels()["_pairwise_sum"]
    rng = np.random.default_rng(0)
    for n in [*range(1, 301), 511, 1000, 4099]:
        x = rng.random(n) * 100
        assert pairwise(x, n) == x.reshape(1, -1).sum(axis=1)[0], n


def test_walk_term_charges_each_task_not_started_half_the_grid() -> None:
    """Φ's walk term: walk_weight × time_cost × (height + width) / 2 per pending or faulty
    task, nothing for tasks in progress or done."""
    product = load_product(EXAMPLES / "ms372p5s_module.yaml")
    vec = VecEnv(product, 4, seed=3, lag_weight=0.0, backend="numpy")
    _, _, avail = vec.reset()
    rng = np.random.default_rng(0)
    core = vec.core
    for _ in range(30):
        avail = vec.step(np.argmax(rng.random(avail.shape) * avail, axis=-1)).avail
        left = ((core.status == 0) | (core.status == 2)).sum(axis=1)
        walk = product.time_cost * (core.layout.height + core.layout.width) / 2
        diff = core.potential(0.0, 0.75) - core.potential(0.0, 0.0)
        assert np.allclose(diff, -0.75 * walk * left)
    assert left.min() < len(product.tasks)  # some tasks were started along the way


@pytest.mark.parametrize("identity", ["agent_id", "capabilities"])
@pytest.mark.parametrize(
    "product",
    [CASES[0], COMPILED_CASES[7], COMPILED_CASES[8], COMPILED_CASES[11], COMPILED_CASES[13]],
    ids=lambda p: p.name,
)
def test_compiled_equals_numpy_with_the_task_view(product: Product, identity: str) -> None:
    """The same with each viewed block's features in the observation, and the agents told
    apart by an id or by what they are."""
    B = 16
    options = EnvOptions(max_steps=60, last_action=True, task_view=True, **{identity: True})
    ref = VecEnv(product, B, options, seed=3, backend="numpy")
    fast = VecEnv(product, B, options, seed=3, backend="numba")
    a, b = ref.reset(), fast.reset()
    assert np.array_equal(a[0], b[0])
    rng, avail = np.random.default_rng(2), a[2]
    for _ in range(200):
        actions = np.argmax(rng.random(avail.shape) * avail, axis=-1)
        r, f = ref.step(actions), fast.step(actions)
        assert np.array_equal(r.obs, f.obs) and np.array_equal(r.final_obs, f.final_obs)
        avail = r.avail


def test_the_task_view_shows_each_viewed_block_as_that_agent_sees_it() -> None:
    """Checked cell by cell against the layout and the product's own numbers: the paper's
    part of the observation is unchanged, and each block's features are its cost and
    duration for this agent's role, then the other's, over the product's largest."""
    product = CASES[1]
    plain = VecEnv(product, 4, EnvOptions(agent_id=True, last_action=True), seed=5, backend="numpy")
    viewed = VecEnv(
        product,
        4,
        EnvOptions(agent_id=True, last_action=True, task_view=True),
        seed=5,
        backend="numpy",
    )
    p_obs, _, avail = plain.reset()
    v_obs = viewed.reset()[0]
    rng = np.random.default_rng(0)
    core, lay = viewed.core, viewed.core.layout
    specs = [s for t in product.tasks for s in (t.human, t.robot) if s is not None]
    top_cost, top_dur = max(s.cost for s in specs), max(s.duration for s in specs)
    checked = 0
    for _ in range(40):
        assert np.array_equal(v_obs[..., : plain.obs_size], p_obs)
        extra = v_obs[..., plain.obs_size :].reshape(4, 2, 9, len(VIEW_FEATURES))
        for b in range(4):
            for a, (mine, theirs) in enumerate((("human", "robot"), ("robot", "human"))):
                r0, c0 = core.row[b, a], core.col[b, a]
                for v, (dr, dc) in enumerate((i, j) for i in (-1, 0, 1) for j in (-1, 0, 1)):
                    r, c = r0 + dr, c0 + dc
                    inside = 0 <= r < lay.height and 0 <= c < lay.width
                    k = int(lay.cell_task[r, c]) if inside else -1
                    if k < 0:
                        assert not extra[b, a, v].any()
                        continue
                    t, checked = product.tasks[k], checked + 1
                    me, other = t.spec(mine), t.spec(theirs)
                    want = [
                        me.cost / top_cost if me else 0.0,
                        me.duration / top_dur if me else 0.0,
                        other.cost / top_cost if other else 0.0,
                        other.duration / top_dur if other else 0.0,
                        float(me is not None),
                        float(other is not None),
                    ]
                    assert extra[b, a, v, :6] == pytest.approx(want, abs=1e-6)
        actions = np.argmax(rng.random(avail.shape) * avail, axis=-1)
        p_out, v_out = plain.step(actions), viewed.step(actions)
        p_obs, avail, v_obs = p_out.obs, p_out.avail, v_out.obs
    assert checked > 0
