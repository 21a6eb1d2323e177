"""Where evaluation rows go (EPyMARL's logger): metrics.csv, TensorBoard, the progress bar
or any callback, behind one interface. The training loop writes every row to each sink."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Protocol

from rich.console import Console

from hrcd.basics.files import append_csv_row
from hrcd.basics.numbers import fmt_num
from hrcd.report.progress import ProgressDisplay
from hrcd.runs import METRICS, RunDir

__all__ = ["CSVSink", "CallbackSink", "ProgressSink", "RowsSink", "Sink", "TensorBoardSink"]


class Sink(Protocol):
    def write(self, row: Mapping[str, float]) -> None: ...

    def close(self) -> None: ...


class CSVSink:
    """Appends each row to the run directory's metrics.csv."""

    def __init__(self, run: RunDir) -> None:
        self.run = run

    def write(self, row: Mapping[str, float]) -> None:
        self.run.append_metrics(row)

    def close(self) -> None:
        pass


class RowsSink:
    """Appends each row to a CSV file of its own columns (a run on many products'
    zero_shot.csv)."""

    def __init__(self, path: Path, columns: tuple[str, ...]) -> None:
        self.path, self.columns = path, columns

    def write(self, row: Mapping[str, float]) -> None:
        append_csv_row(self.path, self.columns, row)

    def close(self) -> None:
        pass


class TensorBoardSink:
    """Every column of each row as a TensorBoard scalar (the ``tensorboard`` extra)."""

    def __init__(self, log_dir: Path) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # torch's writer needs the tensorboard package
            raise RuntimeError(
                "tensorboard logging needs the extra: pip install -e '.[tensorboard]'"
            ) from None
        self.writer: Any = SummaryWriter(log_dir=str(log_dir))

    def write(self, row: Mapping[str, float]) -> None:
        for key in METRICS[1:]:
            self.writer.add_scalar(key, row[key], int(row["episode"]))

    def close(self) -> None:
        self.writer.close()


class ProgressSink:
    """A progress bar of episodes with the latest and best greedy plan J (on a terminal)."""

    def __init__(
        self, console: Console | None, name: str, total: int, done: int, optimum: float
    ) -> None:
        self.display = ProgressDisplay(console, "episodes").__enter__()
        self.name, self.optimum, self.best = name, optimum, math.inf
        self.display.add(name, total, done)

    def write(self, row: Mapping[str, float]) -> None:
        j = row["plan_objective"]
        if not math.isnan(j):
            self.best = min(self.best, j)
        self.display.update(
            self.name,
            completed=int(row["episode"]),
            status=f"plan J {j:.6g}  best {self.best:.6g}  J* {fmt_num(self.optimum)}  "
            f"gap {row['gap']:.1%}",
        )

    def close(self) -> None:
        self.display.__exit__(None, None, None)


class CallbackSink:
    """Calls ``fn(row)``: for a caller that follows the run (a comparison's progress)."""

    def __init__(self, fn: Callable[[Mapping[str, float]], None]) -> None:
        self.fn = fn

    def write(self, row: Mapping[str, float]) -> None:
        self.fn(row)

    def close(self) -> None:
        pass
