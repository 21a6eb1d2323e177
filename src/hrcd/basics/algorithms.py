"""The learning algorithms hrcd trains, in one table (torch-free, so plots and the command
line can use it without loading the learner).

    name      agent                     mixer   learns from
    qmix      recurrent (DRQN)          QMixer  a replay, with target networks
    vdn       recurrent                 sum     a replay, with target networks
    iql       recurrent                 none    a replay, with target networks
    dqn       feed-forward              none    a replay, all actions (the paper's baseline;
                                                invalid = no-op + penalty)
    pqn-qmix  recurrent, LayerNorm      QMixer  each round as it comes (online Q(λ), PQN)
    pqn-vdn   recurrent, LayerNorm      sum     each round as it comes

All but dqn act and bootstrap on the available actions only. An online algorithm comes with
its own defaults for the settings it reads differently (:attr:`Algorithm.defaults`): a
user's ``--set`` and a recipe's fields go over them.

The learner builds each part from these fields (:func:`hrcd.learn.learner.build_agent`,
:func:`~hrcd.learn.learner.build_mixer`); nothing else branches on an algorithm's name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

__all__ = ["ALGORITHMS", "ALGOS", "PQN_DEFAULTS", "Algorithm", "algorithm"]


@dataclass(frozen=True)
class Algorithm:
    name: str
    label: str
    """How reports name it (the paper's names)."""
    recurrent: bool
    """Recurrent agents (LSTM/GRU over the episode) or feed-forward ones."""
    mixer: Literal["qmix", "vdn"] | None
    """How the agents' Q-values combine into Q_tot: QMixer, a sum, or not at all."""
    masked: bool
    """Default for acting and bootstrapping on available actions only."""
    color: str
    """Matplotlib colour in every plot."""
    online: bool = False
    """Learns from each round of episodes once, as it is collected (no replay, no target
    network: :mod:`hrcd.learn.online`), its agents with LayerNorm."""
    defaults: tuple[tuple[str, Any], ...] = ()
    """TrainConfig fields this algorithm starts from instead of TrainConfig's defaults."""


PQN_DEFAULTS: tuple[tuple[str, Any], ...] = (
    ("rnn", "gru"),
    ("num_envs", 128),  # a round: episodes collected in parallel, learned from once
    ("batch_size", 32),  # episodes per minibatch
    ("updates_per_iteration", 2),  # passes over each round
    ("td_lambda", 0.65),
    ("budget_factor", 3.0),  # more episodes, and a longer ε anneal: each costs less
)
"""The online algorithms' starting settings (docs/learning.md says why each)."""

ALGORITHMS: dict[str, Algorithm] = {
    a.name: a
    for a in (
        Algorithm("qmix", "QMIX-HRC", True, "qmix", True, "tab:blue"),
        Algorithm("dqn", "DQN", False, None, False, "tab:orange"),
        Algorithm("vdn", "VDN", True, "vdn", True, "tab:green"),
        Algorithm("iql", "IQL", True, None, True, "tab:purple"),
        Algorithm("pqn-qmix", "PQN-QMIX", True, "qmix", True, "tab:red", True, PQN_DEFAULTS),
        Algorithm("pqn-vdn", "PQN-VDN", True, "vdn", True, "tab:brown", True, PQN_DEFAULTS),
    )
}
ALGOS: tuple[str, ...] = ("qmix", "vdn", "iql", "dqn", "pqn-qmix", "pqn-vdn")
"""The names in the order the command line lists them."""


def algorithm(name: str) -> Algorithm:
    """The algorithm called ``name``; ValueError naming the choices otherwise."""
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise ValueError(
            f"unknown algorithm '{name}' (expected one of {', '.join(ALGOS)})"
        ) from None
