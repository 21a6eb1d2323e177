"""The vectorized env equals the single env, step by step (same seeds, failures on)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hrcd import generate, load_product
from hrcd.env import VecEnv, make_env
from hrcd.product import Product

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
CASES = [
    load_product(EXAMPLES / "ms372p5s_module.yaml"),
    generate(8, "layered", 11, fail_prob=0.35),
    generate(9, "dag", 12, fail_prob=0.35),
    generate(5, "dag", 13, fail_prob=0.6, single_role_share=0.4),
]


@pytest.mark.parametrize("product", CASES, ids=lambda p: p.name)
def test_vector_equals_single(product: Product) -> None:
    B, steps, seed = 6, 700, 100
    vec = VecEnv(product, B, seed=seed, agent_id=True, last_action=True, max_steps=60)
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
