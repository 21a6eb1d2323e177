"""The HRC grid world: one batched core, PettingZoo / PyMARL / vectorized faces, search, render."""

from hrcd.env.core import ACTIONS, Core
from hrcd.env.grid import HRCEnv, make_env
from hrcd.env.layout import Layout
from hrcd.env.optimum import EnvOptimum, env_optimum
from hrcd.env.options import EnvOptions
from hrcd.env.pymarl import PyMARLEnv
from hrcd.env.vector import VecEnv, VecStep

__all__ = [
    "ACTIONS",
    "Core",
    "EnvOptimum",
    "EnvOptions",
    "HRCEnv",
    "Layout",
    "PyMARLEnv",
    "VecEnv",
    "VecStep",
    "env_optimum",
    "make_env",
]
