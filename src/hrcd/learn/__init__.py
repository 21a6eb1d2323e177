"""Learning: QMIX-HRC and its baselines (VDN, IQL, DQN) in one trainer."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from hrcd.learn.config import ALGOS, TrainConfig
from hrcd.learn.trainer import Trainer, TrainResult
from hrcd.product import Product

__all__ = ["ALGOS", "TrainConfig", "TrainResult", "Trainer", "train"]


def train(
    product: Product,
    algo: str = "qmix",
    seed: int = 0,
    episodes: int | None = None,
    seconds: float | None = None,
    out: str | Path | None = None,
    **overrides: Any,
) -> TrainResult:
    """Train ``algo`` on ``product``; ``out`` gets the run directory files (see the README)."""
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {', '.join(ALGOS)}, got '{algo}'")
    cfg = replace(TrainConfig(), algo=algo, seed=seed, seconds=seconds, **overrides)
    if episodes is not None:
        cfg = replace(cfg, episodes=episodes)
    run_dir = Path(out) if out is not None else None
    if run_dir is not None:
        run_dir.mkdir(parents=True, exist_ok=True)
    return Trainer(product, cfg, run_dir).run()
