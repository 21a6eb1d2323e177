"""The learning algorithms hrcd trains, in one table (torch-free, so plots and the command
line can use it without loading the learner).

    name   agent            mixer    acts / targets on
    qmix   recurrent (DRQN) QMixer   available actions
    vdn    recurrent        sum      available actions
    iql    recurrent        none     available actions
    dqn    feed-forward     none     all actions (the paper's baseline; invalid = no-op + penalty)

The learner builds each part from these fields (:func:`hrcd.learn.learner.build_agent`,
:func:`~hrcd.learn.learner.build_mixer`); nothing else branches on an algorithm's name.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

__all__ = ["ALGORITHMS", "ALGOS", "Algorithm", "algorithm"]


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


ALGORITHMS: dict[str, Algorithm] = {
    a.name: a
    for a in (
        Algorithm("qmix", "QMIX-HRC", True, "qmix", True, "tab:blue"),
        Algorithm("dqn", "DQN", False, None, False, "tab:orange"),
        Algorithm("vdn", "VDN", True, "vdn", True, "tab:green"),
        Algorithm("iql", "IQL", True, None, True, "tab:purple"),
    )
}
ALGOS: tuple[str, ...] = ("qmix", "vdn", "iql", "dqn")
"""The names in the order the command line lists them."""


def algorithm(name: str) -> Algorithm:
    """The algorithm called ``name``; ValueError naming the choices otherwise."""
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise ValueError(
            f"unknown algorithm '{name}' (expected one of {', '.join(ALGOS)})"
        ) from None
