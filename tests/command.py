"""The command line run in the test's own process: ``hrcd(*args)`` gives what
``subprocess.run(["hrcd", *args], capture_output=True, text=True)`` would (exit status,
stdout, stderr) without starting Python and importing torch and OR-Tools again for every
call, which cost the suite minutes. ``tests/test_cli.py`` keeps running the installed entry
point in subprocesses."""

from __future__ import annotations

import contextlib
import io
import subprocess
import sys

from hrcd.cli import main


def hrcd(*args: str) -> subprocess.CompletedProcess[str]:
    out, err = io.StringIO(), io.StringIO()
    argv = sys.argv
    sys.argv = ["hrcd", *args]
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                main()
                code = 0
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        sys.argv = argv
    return subprocess.CompletedProcess(["hrcd", *args], code, out.getvalue(), err.getvalue())
