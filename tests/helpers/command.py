"""The command line run in the test's own process: ``hrcd(*args)`` gives what
``subprocess.run(["hrcd", *args], capture_output=True, text=True)`` would (exit status,
stdout, stderr) without starting Python and importing torch and OR-Tools again for every
call, which cost the suite minutes. ``tests/test_cli.py`` keeps running the installed entry
point in subprocesses.

Warnings reach stderr as they would from the interpreter (its default filters, printed),
not pytest's record of them: a warning a library prints before a refusal breaks the
one-line rule for the user, and the tests should see it."""

from __future__ import annotations

import contextlib
import io
import subprocess
import sys
import warnings
from typing import TextIO

from hrcd.cli import main


def _show(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: TextIO | None = None,
    line: str | None = None,
) -> None:
    sys.stderr.write(warnings.formatwarning(message, category, filename, lineno, line))


def hrcd(*args: str) -> subprocess.CompletedProcess[str]:
    out, err = io.StringIO(), io.StringIO()
    argv = sys.argv
    sys.argv = ["hrcd", *args]
    try:
        with (
            contextlib.redirect_stdout(out),
            contextlib.redirect_stderr(err),
            warnings.catch_warnings(),
        ):
            warnings.resetwarnings()  # the interpreter's defaults, not pytest's
            for quiet in (
                DeprecationWarning,
                PendingDeprecationWarning,
                ImportWarning,
                ResourceWarning,
            ):
                warnings.simplefilter("ignore", quiet)
            warnings.showwarning = _show
            try:
                main()
                code = 0
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        sys.argv = argv
    return subprocess.CompletedProcess(["hrcd", *args], code, out.getvalue(), err.getvalue())
