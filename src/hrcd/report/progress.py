"""The one progress display of hrcd's long commands (training, comparisons): a rich bar per
named task with a status text, shown only on a terminal."""

from __future__ import annotations

from types import TracebackType

from rich.console import Console
from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeElapsedColumn

__all__ = ["ProgressDisplay"]


class ProgressDisplay:
    """``with ProgressDisplay(console, "episodes") as bars: bars.add("qmix", 4000)`` …"""

    def __init__(self, console: Console | None, unit: str) -> None:
        self._progress = Progress(
            TextColumn("[bold]{task.description:<5}"),
            BarColumn(),
            TextColumn("{task.completed}/{task.total} " + unit),
            TextColumn("{task.fields[status]}"),
            TimeElapsedColumn(),
            console=console,
            disable=console is None or not console.is_terminal,
        )
        self._tasks: dict[str, TaskID] = {}
        self._console = console

    def __enter__(self) -> ProgressDisplay:
        self._progress.__enter__()
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._progress.__exit__(kind, exc, tb)

    def add(self, name: str, total: int, completed: int = 0) -> None:
        self._tasks[name] = self._progress.add_task(
            name, total=total, completed=completed, status=""
        )

    def update(
        self, name: str, *, completed: int | None = None, advance: int = 0, status: str = ""
    ) -> None:
        self._progress.update(
            self._tasks[name], completed=completed, advance=advance, status=status
        )

    def note(self, text: str) -> None:
        """A line above the bars (printed whether or not the console is a terminal)."""
        if self._console is not None:
            self._progress.console.print(text, highlight=False)
