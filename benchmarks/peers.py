"""hrcd's QMIX-HRC beside a peer library's QMIX and MAPPO, on the same grid world, in one run.

    python benchmarks/peers.py [--products FILE,FILE] [--seconds 240] [--seed 0] [--jobs 2]
                               [--only RUN,...]

(``--products``: the paper module and the team example, ``examples/ms372p5s_module.yaml``
and ``examples/ms372p5s_team.yaml``.)

The peer is BenchMARL (the ``peers`` extra: BenchMARL 1.5 on TorchRL), which drives hrcd's
PettingZoo ``ParallelEnv`` through TorchRL's ``PettingZooWrapper``: every agent in one group
(the mixer's), the global state (``return_state``), each agent's action mask, PyMARL's agent
id and last action in each observation as hrcd's agents have them, the deterministic env
(failures off) and hrcd's own step limit for the product. BenchMARL learns from the env's
reward as it is (but in the ``shaped`` rows); hrcd's QMIX-HRC adds its potential-based
shaping (which leaves the optimal policies as they are) and reads a team's plans from 64
rollouts (its default).

Rows, each one run of ``--seconds`` wall seconds on one torch thread (``--jobs`` runs at a
time):

- ``hrcd qmix`` / ``hrcd pqn-qmix``: ``hrcd.learn.train`` with its defaults (QMIX-HRC, and
  the online Q(λ) learner);
- ``benchmarl qmix`` / ``benchmarl mappo``: BenchMARL's own configuration files (its
  defaults: 6,000 frames per iteration, for QMIX 1,000 optimiser steps of 128 frames per
  iteration, ε 0.8 → 0.01 over a third of 3 M frames; MLP agents);
- ``... tuned``: the settings below, chosen to be fair to the peer on episodes of tens of
  steps and a CPU budget of minutes: iterations of 640 frames (10 envs); the learning rate
  and Adam ε of hrcd's QMIX (5e-4, 1e-5 for QMIX; 3e-4 for MAPPO); GRU agents (hrcd's are
  recurrent); for QMIX 16 optimiser steps of 32 episodes' worth of frames (2,048) per
  iteration, ε 1 → 0.05 over 100,000 frames (about hrcd's 2,000 episodes), hard target
  updates every 200 steps (PyMARL's), a 200,000-frame replay; for MAPPO 4 epochs of
  minibatches of 320 frames per iteration;
- ``... tuned shaped``: the tuned settings, learning from the reward hrcd's QMIX-HRC
  learns from (the env's reward plus γΦ(s') − Φ(s), its potential with the default
  ``shaping_lag``) with hrcd's γ for the product, so that the table tells the learner apart
  from the reward.

Each peer run is evaluated greedily after every iteration, and its episode's task orders
are retimed into a plan exactly as hrcd reads a plan from its policies
(:func:`hrcd.env.replay.replay`). Printed per run: frames (env steps) and seconds to the
first plan at J*, or "—" and the best gap reached in the budget.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import torch
from benchmarl.algorithms import MappoConfig, QmixConfig
from benchmarl.environments.common import TaskClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.experiment.callback import Callback
from benchmarl.models import GruConfig, MlpConfig
from torchrl.data import Composite
from torchrl.envs import EnvBase, PettingZooWrapper
from torchrl.envs.utils import MarlGroupMapType

from hrcd import load_product, solve
from hrcd.env.grid import HRCEnv
from hrcd.env.replay import replay
from hrcd.experiments.parallel import run_parallel
from hrcd.learn import TrainConfig, train
from hrcd.learn.config import obs_options
from hrcd.learn.training import solve_setup
from hrcd.planning.plan import at_optimum
from hrcd.planning.plan import gap as relative_gap
from hrcd.product import Product

ROOT = Path(__file__).resolve().parents[1]
PRODUCTS = "examples/ms372p5s_module.yaml,examples/ms372p5s_team.yaml"
RUNS = (
    "hrcd qmix",
    "hrcd pqn-qmix",
    "benchmarl qmix",
    "benchmarl qmix tuned",
    "benchmarl qmix tuned shaped",
    "benchmarl mappo",
    "benchmarl mappo tuned",
    "benchmarl mappo tuned shaped",
)
Job = tuple[str, str, int, float]


class _OutOfTimeError(Exception):
    """A peer run's wall budget is spent (raised from its callback to end the run)."""


class ShapedGridEnv(HRCEnv):
    """The grid world with the reward hrcd's QMIX-HRC learns from: r + γΦ(s') − Φ(s), Φ
    the env's shaping potential with ``lag_weight`` (the learner's ``shaping_lag``)."""

    def __init__(
        self, product: Product, options: Any, seed: int | None, gamma: float, lag_weight: float
    ) -> None:
        super().__init__(product, options, seed=seed)
        self.gamma, self.lag_weight = gamma, lag_weight
        self._phi = 0.0

    def _potential(self) -> float:
        return float(self.core.potential(self.lag_weight)[0])

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        out = super().reset(seed=seed, options=options)
        self._phi = self._potential()
        return out

    def step(self, actions: dict[str, int]) -> Any:
        obs, rewards, term, trunc, infos = super().step(actions)
        phi = self._potential()
        shaped = {a: r + self.gamma * phi - self._phi for a, r in rewards.items()}
        self._phi = phi
        return obs, shaped, term, trunc, infos


class GridTask(TaskClass):  # type: ignore[misc]
    """hrcd's grid world of the product file ``config["product"]``, its episodes cut at
    ``config["step_limit"]``, as a BenchMARL task (BenchMARL pickles a task: it holds the
    file's path, not the product). With ``config["gamma"]`` the rewards are hrcd's shaped
    ones (:class:`ShapedGridEnv`, with ``config["lag_weight"]``)."""

    def _product(self) -> Product:
        return load_product(self.config["product"])

    def get_env_fun(
        self, num_envs: int, continuous_actions: bool, seed: int | None, device: Any
    ) -> Any:
        product, limit = self._product(), self.config["step_limit"]
        gamma = self.config.get("gamma")

        def make() -> EnvBase:
            options = replace(obs_options(TrainConfig()), deterministic=True, max_steps=limit)
            env = (
                HRCEnv(product, options, seed=seed)
                if gamma is None
                else ShapedGridEnv(product, options, seed, gamma, self.config["lag_weight"])
            )
            return PettingZooWrapper(
                env=env,
                categorical_actions=True,
                return_state=True,
                group_map=MarlGroupMapType.ALL_IN_ONE_GROUP,
                seed=seed,
                device=device,
            )

        return make

    def supports_continuous_actions(self) -> bool:
        return False

    def supports_discrete_actions(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return int(self.config["step_limit"])

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return dict(env.group_map)

    def _only(self, env: EnvBase, key: str) -> Composite | None:
        spec = env.observation_spec.clone()
        for group in self.group_map(env):
            for k in list(spec[group].keys()):
                if k != key:
                    del spec[group][k]
            if spec[group].is_empty():
                del spec[group]
        if "state" in spec.keys():  # noqa: SIM118 (a Composite spec, not a dict)
            del spec["state"]
        return None if spec.is_empty() else spec

    def observation_spec(self, env: EnvBase) -> Composite:
        spec = self._only(env, "observation")
        assert spec is not None
        return spec

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return self._only(env, "action_mask")

    def info_spec(self, env: EnvBase) -> Composite | None:
        return None

    def state_spec(self, env: EnvBase) -> Composite | None:
        return Composite({"state": env.observation_spec["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec

    @staticmethod
    def env_name() -> str:
        return "hrcd"


class PlanProbe(Callback):  # type: ignore[misc]
    """Reads a plan off every greedy evaluation episode; ends the run at its first plan at
    J* or at the wall budget."""

    def __init__(self, product: Product, step_limit: int, seconds: float) -> None:
        super().__init__()
        self.product, self.limit, self.seconds = product, step_limit, seconds
        self.optimum = solve(product).objective
        self.t0 = time.perf_counter()
        self.frames: int | None = None
        self.at: float | None = None
        self.best, self.evals = math.inf, 0

    def on_setup(self) -> None:
        self.t0 = time.perf_counter()  # the budget counts from the built experiment

    def on_batch_collected(self, batch: Any) -> None:
        if self.evals and time.perf_counter() - self.t0 > self.seconds:
            raise _OutOfTimeError  # (after one evaluation at least)

    def on_evaluation_end(self, rollouts: list[Any]) -> None:
        self.evals += 1
        for td in rollouts:
            actions = td.get(("agents", "action"))
            joint = [tuple(int(x) for x in row) for row in actions.reshape(len(actions), -1)]
            plan = replay(self.product, joint, max_steps=self.limit).plan
            if plan is None:
                continue
            self.best = min(self.best, relative_gap(plan.objective, self.optimum))
            if self.frames is None and at_optimum(plan.objective, self.optimum):
                self.frames = int(self.experiment.total_frames)
                self.at = time.perf_counter() - self.t0
                raise _OutOfTimeError  # the first plan at J* is what this table measures


def _peer(
    path: Path, algo: str, tuned: bool, seed: int, seconds: float, shaped: bool = False
) -> dict[str, Any]:
    """One BenchMARL run: frames and seconds to the first greedy plan at J*, best gap. With
    ``shaped``, hrcd's shaped reward and its γ for the product (the learner told apart from
    the reward)."""
    product = load_product(path)
    config = ExperimentConfig.get_from_yaml()
    # evaluation runs only with a logger: csv files in a temporary folder
    config.loggers, config.create_json, config.render = ["csv"], False, False
    config.checkpoint_interval, config.checkpoint_at_end = 0, False
    config.evaluation_episodes = 1  # the env and the greedy policy are deterministic
    config.save_folder = tempfile.mkdtemp(prefix="hrcd-peers-")
    config.max_n_frames = 10**9  # the wall budget ends the run
    algorithm: Any = (QmixConfig if algo == "qmix" else MappoConfig).get_from_yaml()
    model: Any = MlpConfig.get_from_yaml()
    if tuned:
        model = GruConfig.get_from_yaml()
        config.off_policy_n_envs_per_worker = config.on_policy_n_envs_per_worker = 10
        config.off_policy_collected_frames_per_batch = 640
        config.on_policy_collected_frames_per_batch = 640
        if algo == "qmix":
            config.lr, config.adam_eps = 5e-4, 1e-5
            config.off_policy_n_optimizer_steps = 16
            config.off_policy_train_batch_size = 2048
            config.off_policy_memory_size = 200_000
            config.exploration_eps_init, config.exploration_eps_end = 1.0, 0.05
            config.exploration_anneal_frames = 100_000
            config.soft_target_update, config.hard_target_update_frequency = False, 200
        else:
            config.lr = 3e-4
            config.on_policy_n_minibatch_iters = 4
            config.on_policy_minibatch_size = 320
    per_batch = (
        config.off_policy_collected_frames_per_batch
        if algo == "qmix"
        else config.on_policy_collected_frames_per_batch
    )
    config.evaluation_interval = per_batch  # a greedy episode after every iteration
    setup = solve_setup(product, TrainConfig())[0]  # hrcd's step limit and γ for the product
    limit = setup.step_limit
    task: dict[str, Any] = {"product": str(path), "step_limit": limit}
    if shaped:
        task |= {"gamma": setup.gamma, "lag_weight": TrainConfig().shaping_lag}
        config.gamma = setup.gamma
    probe = PlanProbe(product, limit, seconds)
    experiment = Experiment(
        task=GridTask(product.name.replace(" ", "_"), task),
        algorithm_config=algorithm,
        model_config=model,
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=seed,
        config=config,
        callbacks=[probe],
    )
    with contextlib.suppress(_OutOfTimeError):
        experiment.run()
    return {
        "frames": probe.frames,
        "seconds": probe.at,
        "best": probe.best,
        "total_frames": int(experiment.total_frames),
        "evals": probe.evals,
    }


def _hrcd(product: Product, algo: str, seed: int, seconds: float) -> dict[str, Any]:
    r = train(product, algo, seed=seed, seconds=seconds)
    first = next((m for m in r.metrics if at_optimum(m["plan_objective"], r.optimum)), None)
    gaps = [m["gap"] for m in r.metrics if not math.isnan(m["gap"])]
    return {
        "frames": None if first is None else int(first["env_steps"]),
        "seconds": None if first is None else float(first["wall_seconds"]),
        "best": min(gaps, default=math.inf),
        "total_frames": int(r.metrics[-1]["env_steps"]) if r.metrics else 0,
        "evals": len(r.metrics),
    }


def _one(job: Job) -> dict[str, Any]:
    path, name, seed, seconds = job
    torch.manual_seed(seed)
    product = load_product(ROOT / path)
    library, algo, *rest = name.split()
    if library == "hrcd":
        out = _hrcd(product, algo, seed, seconds)
    else:
        out = _peer(ROOT / path, algo, "tuned" in rest, seed, seconds, "shaped" in rest)
    return {"product": product.name, "agents": len(product.team), "run": name, **out}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--products", default=PRODUCTS)
    ap.add_argument("--seconds", type=float, default=240.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", default=",".join(RUNS), help=f"runs, of: {', '.join(RUNS)}")
    args = ap.parse_args()
    runs = [r.strip() for r in args.only.split(",")]
    unknown = [r for r in runs if r not in RUNS]
    if unknown:
        raise SystemExit(f"--only: no run {unknown[0]!r}; choose from {', '.join(RUNS)}")
    jobs = [(p, r, args.seed, args.seconds) for p in args.products.split(",") for r in runs]
    print(
        f"seed {args.seed}, {args.seconds:g} s per run, {args.jobs} at a time, 1 torch thread each"
    )
    print(
        "| product | agents | run | frames to J* | seconds to J* | best gap | frames run ", end=""
    )
    print("| evaluations |")
    print("|---|---:|---|---:|---:|---:|---:|---:|")
    for row in run_parallel(_one, jobs, args.jobs):
        frames = "—" if row["frames"] is None else f"{row['frames']:,}"
        secs = "—" if row["seconds"] is None else f"{row['seconds']:.1f}"
        best = "no plan" if math.isinf(row["best"]) else f"{max(0.0, row['best']):.2%}"
        print(
            f"| {row['product']} | {row['agents']} | {row['run']} | {frames} | {secs} | {best} "
            f"| {row['total_frames']:,} | {row['evals']} |"
        )


if __name__ == "__main__":
    main()
