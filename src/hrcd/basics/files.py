"""Files written whole or not at all.

Every writer in hrcd goes through :func:`atomic_path`: the data goes to a temporary file in
the target's directory, which is renamed over the target only once it is complete (a rename
within one directory is atomic on POSIX). A reader never sees half a file, and a failure or
a kill leaves the old file (or none) behind.
"""

from __future__ import annotations

import csv
import fcntl
import io
import os
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path

__all__ = [
    "LockedError",
    "append_csv_row",
    "atomic_path",
    "hold_lock",
    "read_bounded",
    "write_atomic",
]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary path beside ``path`` that replaces it when the block ends without error.

    The temporary name keeps the suffix, so writers that choose the format by it (matplotlib)
    work. On an error the temporary file is removed and ``path`` is left as it was. The file
    gets the permissions a plain ``open`` would give it (``mkstemp`` alone makes it 0600).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        tmp.chmod(0o666 & ~_umask())
        tmp.replace(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def read_bounded(path: Path, limit: int, what: str) -> bytes:
    """A file's bytes, refusing one larger than ``limit`` without reading it all (/dev/zero
    is a file too). Raises ValueError with one line naming the file; ``what`` says what the
    file should have been ("a product file")."""
    try:
        with path.open("rb") as f:
            raw = f.read(limit + 1)
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(raw) > limit:
        size = f"{limit // 2**20} MiB" if limit >= 2**20 else f"{limit} bytes"
        raise ValueError(f"{path}: larger than {size} (not {what})")
    return raw


def write_atomic(path: Path, data: str | bytes) -> None:
    """Write ``data`` (text as UTF-8) to ``path`` atomically."""
    with atomic_path(path) as tmp:
        if isinstance(data, str):
            tmp.write_text(data, encoding="utf-8")
        else:
            tmp.write_bytes(data)


def append_csv_row(path: Path, fields: Sequence[str], row: Mapping[str, object]) -> None:
    """One row appended to a CSV file, the header first when the file is new: a run's
    per-evaluation tables grow this way, so a run that is cut keeps every earlier row."""
    new = not path.exists()
    with path.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(fields))
        if new:
            w.writeheader()
        w.writerow(row)


def write_csv_rows(path: Path, fields: Sequence[str], rows: Sequence[Mapping[str, object]]) -> None:
    """A CSV file of ``rows`` written whole and atomically (a resumed run's table, cut back
    to its checkpoint)."""
    out = io.StringIO()
    w = csv.DictWriter(out, fieldnames=list(fields), extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    write_atomic(path, out.getvalue())


class LockedError(RuntimeError):
    """Another process holds the lock; ``owner`` is its pid as it wrote it."""

    def __init__(self, owner: str) -> None:
        super().__init__(owner)
        self.owner = owner


@contextmanager
def hold_lock(path: Path) -> Iterator[None]:
    """Hold ``path`` (a lock file, created) for this process: a second process gets a
    :class:`LockedError` with the first one's pid at once. The lock goes with the process,
    even on ``kill -9``."""
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        owner = os.read(fd, 32).decode("ascii", "replace").strip() or "?"
        os.close(fd)
        raise LockedError(owner) from None
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield
    finally:
        os.close(fd)  # closing releases the lock
