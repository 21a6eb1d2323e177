"""Run and comparison directories: their files, read and written in one place, and the
convergence metrics computed from them (torch-free: plan and report commands read them)."""

from hrcd.runs.comparison import ComparisonData, read_comparison, run_dir, write_comparison_meta
from hrcd.runs.convergence import RunSummary, converged_episode, summarize_run, table7
from hrcd.runs.rundir import METRICS, Rollout, RunDir, RunError

__all__ = [
    "METRICS",
    "ComparisonData",
    "Rollout",
    "RunDir",
    "RunError",
    "RunSummary",
    "converged_episode",
    "read_comparison",
    "run_dir",
    "summarize_run",
    "table7",
    "write_comparison_meta",
]
