"""A trained policy on its own: the agents' weights and the config that built them, in one
small file that plans products it was not trained on.

Only a policy that sees the blocks' features (``TrainConfig.obs = "features"`` or
``"capabilities"``) can: the paper's observation says where a task is, not what it costs or
takes, so its policy is bound to the product it was trained on; and only one that sees what
each agent is (``"capabilities"``) plans for a team of another size than its own. Planning
a product solves it once (J* for the gap, and the step limit the run's config derives from
the optimal makespan), then rolls the greedy policy out in the deterministic grid world.

The file (``policy.pt``, read with ``torch.load(weights_only=True)``) holds
``format = "hrcd-policy"``, ``version``, ``config`` (a TrainConfig as a dict), ``agent``
(the shared agent network's weights) and ``mixer`` (the mixer's, for fine-tuning; empty
where the algorithm has none).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

import torch

from hrcd.basics.files import atomic_path
from hrcd.env.core import ACTIONS, Core
from hrcd.learn.acting import PLAN_TEMPERATURE, GreedyRollout, greedy_rollout, q_temperature
from hrcd.learn.config import ARCHITECTURE, RETURN_DEFINITION, TrainConfig, obs_options
from hrcd.learn.learner import Agent, build_agent
from hrcd.learn.setup import TrainSetup, planning_config, solve_setup
from hrcd.product import Product
from hrcd.runs import RunError
from hrcd.runs.rundir import POLICY_FILE

__all__ = [
    "FINE_TUNE_EPSILON",
    "GENERALISTS",
    "POLICY_FILE",
    "REWARD_SCALE",
    "Policy",
    "fine_tune_config",
    "generalist_path",
    "input_size",
    "load_policy_file",
    "load_weights",
    "save_policy",
]

FORMAT, VERSION = "hrcd-policy", 1
FINE_TUNE_EPSILON = 0.2
"""ε at the start of a run that starts from a policy's weights (``--init``); measured on the
paper module against 1 in docs/generalization.md."""
REWARD_SCALE = 100.0
"""A run on many products scales each one's rewards × REWARD_SCALE / J*: its optimal
episode returns about −100 whatever the product's costs."""


def input_size(agent: Mapping[str, torch.Tensor]) -> int:
    """The input size of an agent network's weights (its first layer's): what the policy
    was trained to read, which depends on the observation options and, with PyMARL's agent
    id or a team's fields, on the team it was trained with."""
    first = next((w for w in agent.values() if w.dim() == 2), None)
    if first is None:
        raise ValueError("no weight matrix")
    return int(first.shape[1])


@dataclass
class Policy:
    config: TrainConfig
    agent: Agent
    mixer: dict[str, torch.Tensor]
    source: Path
    reward_scale: float | None = REWARD_SCALE
    """Its rewards were × reward_scale / J* in training (a run on many products, which every
    policy file comes from); None: the env's own rewards (a run on one product)."""

    def plan(
        self,
        product: Product,
        samples: int = 1,
        temperature: float = PLAN_TEMPERATURE,
        seed: int = 0,
        setup: TrainSetup | None = None,
    ) -> tuple[TrainSetup, GreedyRollout]:
        """The policy's plan of ``product``, with no training: its setup (J*, step limit) and
        the rollout (whose plan is None where no rollout finishes).

        With ``samples`` > 1, the best of the greedy rollout and ``samples`` − 1 sampled at
        ``temperature`` (a share of J*, see :data:`~hrcd.learn.acting.PLAN_TEMPERATURE`).
        ``setup`` is the product's known setup (a run's own product); without it the
        product is solved, and it must be one this policy can see (``obs="features"``).
        """
        if setup is None:
            if not self.config.task_view:
                raise RunError(
                    f"{self.source}: trained with the paper's observation (obs=paper), which "
                    "shows where each task is but not what it costs: it cannot plan another "
                    "product; train with --set obs=features"
                )
            self._check_team(product)
            setup, _ = solve_setup(product, planning_config(self.config))
        rollout = greedy_rollout(
            product,
            self.agent,
            torch.device("cpu"),
            setup.step_limit,
            options=obs_options(self.config),
            samples=samples,
            temperature=q_temperature(temperature, setup.optimum, self.reward_scale),
            seed=seed,
        )
        return setup, rollout

    def _check_team(self, product: Product) -> None:
        """Refuse (RunError) a product whose team this policy's agents cannot read: one
        trained with agent ids (``obs="features"``) reads teams of its own size only."""
        need = Core(product, 1, obs_options(self.config)).obs_size
        have = input_size(self.agent.state_dict())
        if need != have:
            raise RunError(
                f"{self.source}: its agents read {have} numbers, and {product.source}'s "
                f"team of {len(product.team)} gives them {need}: trained with "
                f"obs={self.config.obs}, it plans teams like its own only; a policy trained "
                "with --set obs=capabilities plans any team"
            )


def fine_tune_config(base: TrainConfig, policy: Policy) -> TrainConfig:
    """``base`` set up to fine-tune ``policy``: its architecture (observation, mixer, sizes),
    the return its Q-values estimate (shaping, time-out charge, reward scale), and
    exploration that starts at :data:`FINE_TUNE_EPSILON` instead of 1 (a policy that
    already plans the product would be thrown away by a thousand random episodes)."""
    taken = {k: getattr(policy.config, k) for k in ARCHITECTURE + RETURN_DEFINITION}
    return replace(base, epsilon_start=FINE_TUNE_EPSILON, reward_scale=policy.reward_scale, **taken)


def save_policy(
    path: Path, config: TrainConfig, agent: Agent, mixer: torch.nn.Module | None
) -> None:
    """Write the weights-only policy file (atomically)."""
    state = {
        "format": FORMAT,
        "version": VERSION,
        "config": config.to_dict(),
        "agent": agent.state_dict(),
        "mixer": mixer.state_dict() if mixer is not None else {},
    }
    with atomic_path(path) as tmp:
        torch.save(state, tmp)


def load_weights(path: Path, what: str) -> Any:
    """``torch.load`` with ``weights_only`` (a file never executes code), every way a file
    can be damaged or foreign a one-line RunError naming it as ``what``."""
    try:
        with warnings.catch_warnings():
            # torch warns on stderr about an unexpected pickle protocol before it refuses the
            # file; the refusal below says what the user needs to know
            warnings.simplefilter("ignore")
            return torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a damaged file: torch's unpickler raises all kinds
        if isinstance(exc, FileNotFoundError):
            raise RunError(f"{path}: no such {what}") from None
        if isinstance(exc, OSError) and exc.errno is not None:
            raise RunError(f"{path}: cannot read: {exc.strerror}") from None
        # never pass on torch's advice to load with weights_only=False: that runs the file
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if "weights_only" in reason or "Weights only" in reason:
            reason = "it holds objects other than tensors and plain data"
        raise RunError(f"{path}: not a readable {what} ({reason})") from None


def load_policy_file(path: Path) -> Policy:
    """The policy in ``path``; a damaged or foreign file is a RunError naming it."""
    state = load_weights(path, "policy file")
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise RunError(f"{path}: not an hrcd policy file (no format: {FORMAT})")
    if state.get("version") != VERSION:
        raise RunError(f"{path}: policy file version {state.get('version')}, expected {VERSION}")
    try:
        config = TrainConfig.from_dict(dict(state["config"]))
        agent = build_agent(config, input_size(state["agent"]), len(ACTIONS))
        agent.load_state_dict(state["agent"])
        agent.eval()
        mixer = dict(state["mixer"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise RunError(f"{path}: the policy file is damaged ({exc})") from None
    return Policy(config, agent, mixer, path)


GENERALISTS = {"generalist": "generalist.pt", "team-generalist": "team_generalist.pt"}
"""The pretrained policies shipped with the package, by the names ``--init`` takes: the
pair's generalist (agent ids), and the one across team compositions (capabilities)."""


def generalist_path(team: bool = False) -> Path:
    """A pretrained generalist shipped with the package: the pair's, or with ``team`` the
    one trained across team compositions (which reads any team)."""
    name = GENERALISTS["team-generalist" if team else "generalist"]
    return Path(str(resources.files("hrcd.learn") / "data" / name))


def policy_path(name: Path | str) -> Path:
    """A policy to start from or plan with, by the names ``--init`` takes: ``generalist``
    or ``team-generalist`` (the shipped ones), a run directory (its policy.pt), or a
    policy file."""
    if str(name) in GENERALISTS:
        return generalist_path(team=str(name) == "team-generalist")
    path = Path(name)
    if path.is_dir() and (path / POLICY_FILE).is_file():
        return path / POLICY_FILE
    return path
