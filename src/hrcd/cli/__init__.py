"""The ``hrcd`` command line: a thin layer over the Python API. Each module of this package
holds one group of commands; importing them registers the commands, in the order
``hrcd --help`` lists them.

Bad input never ends in a traceback: domain errors print one line on stderr and exit 2.
"""

from __future__ import annotations

import inspect
import sys

import typer

from hrcd.basics.limits import TooLargeError
from hrcd.cli import authoring, credentials, demo, evidence, learning, planning, station, world
from hrcd.cli.app import UserError, app, fail
from hrcd.planning.midstate import StateError
from hrcd.planning.model import SolverError
from hrcd.planning.plan import ScheduleError
from hrcd.product import ProductError
from hrcd.report.html import ReportError
from hrcd.runs import RunError
from hrcd.station.errors import StationError

__all__ = ["app", "main"]

# the command modules register themselves on import; this keeps them imported (and ordered)
COMMAND_GROUPS = (planning, authoring, station, credentials, world, learning, evidence, demo)


def _reflow(doc: str) -> str:
    """A docstring with each paragraph on one line: the help printer keeps a paragraph's
    single line breaks, which would break its sentences where the source wraps them."""
    return "\n\n".join(" ".join(p.split()) for p in inspect.cleandoc(doc).split("\n\n"))


for _command in app.registered_commands:
    if _command.help is None and _command.callback is not None and _command.callback.__doc__:
        _command.help = _reflow(_command.callback.__doc__)


def main() -> None:
    try:
        code = app(standalone_mode=False)
    except typer.Abort:  # Ctrl-C
        fail("interrupted")
    except typer.TyperException as exc:  # click's usage errors, as typer re-exports them
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError" and ctx is not None:
            typer.echo(ctx.get_help())  # plain `hrcd`: the help, as the user asked for
            sys.exit(0)
        # a bad option value or command: one line, not click's usage box
        where = f"hrcd {ctx.info_name}: " if ctx is not None and ctx.parent is not None else ""
        text = exc.format_message() if hasattr(exc, "format_message") else str(exc)
        fail(f"{where}{text}".replace("\n", " "))
    except (
        ProductError,
        ScheduleError,
        SolverError,
        UserError,
        ReportError,
        RunError,
        TooLargeError,
        StateError,
        StationError,
    ) as exc:
        fail(str(exc))
    except OSError as exc:
        fail(str(exc))
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
