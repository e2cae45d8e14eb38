"""Files a user asked for: checked before any work, written whole or not at all.

A file is written to a temporary file in the same directory and renamed into place
(`os.replace` is atomic on POSIX and Windows), so an interrupted write leaves the old file or
the new one, never a truncated one.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import jax
import numpy as np


def check_writable(path, what: str = "output") -> Path:
    """Raises a one-line `ValueError` unless `path` can be written as a file: it is not a
    directory, and its directory exists and takes new files or can be created.

    Nothing is left behind: a directory that does not exist yet is not created.

    **Arguments:**

    - `path`: the file to be written.
    - `what`: how the error names it (e.g. "--out").

    **Returns:** `path` as a `Path`.
    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{what} {path}: is a directory, not a file")
    parent = path.parent
    while not parent.exists():
        if parent == parent.parent:
            break
        parent = parent.parent
    if not parent.is_dir():
        raise ValueError(f"{what} {path}: {parent} is not a directory")
    try:
        fd, probe = tempfile.mkstemp(dir=parent, prefix=".dockhomotopy-probe-")
    except OSError as e:
        raise ValueError(f"{what} {path}: cannot write in {parent} ({e.strerror})") from None
    os.close(fd)
    os.remove(probe)
    if path.exists() and not os.access(path, os.W_OK):
        raise ValueError(f"{what} {path}: the file exists and is not writable")
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _publish(tmp: str, path: Path):
    # mkstemp makes the file private (0600); the output gets the mode a new file would get
    # (or the mode of the file it replaces).
    mode = path.stat().st_mode & 0o777 if path.exists() else 0o666 & ~_umask()
    os.chmod(tmp, mode)
    os.replace(tmp, path)


def _write_atomically(path, mode: str, write, **open_kwargs) -> Path:
    # `write(file_object)` on a temporary file next to `path`, synced, then renamed into
    # place; the temporary file is removed if anything fails.
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode, **open_kwargs) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        _publish(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    return path


def write_text(path, text: str) -> Path:
    """Writes `text` to `path` atomically (creating its directory if needed).

    **Returns:** `path` as a `Path`.
    """
    return _write_atomically(path, "w", lambda f: f.write(text), newline="")


def write_bytes(path, write) -> Path:
    """Calls `write(file_object)` on a binary temporary file next to `path`, then renames it
    into place (for writers such as `Figure.savefig` that want a file object).

    **Returns:** `path` as a `Path`.
    """
    return _write_atomically(path, "wb", write)


def _plain(x):
    # NumPy scalars and arrays, and JAX arrays, as the numbers and lists JSON knows.
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, (np.ndarray, jax.Array)):
        return np.asarray(x).tolist()
    raise TypeError(f"not JSON serialisable: {type(x)}")


def json_text(payload: Any) -> str:
    """`payload` as indented JSON text, with NumPy and JAX scalars and arrays as plain
    numbers and lists: the one encoder of every JSON output (reports, sweeps, benchmarks).

    **Arguments:**

    - `payload`: dicts, lists, strings, numbers, None, NumPy or JAX values.

    **Returns:** the JSON text. Raises `TypeError` for anything else.
    """
    return json.dumps(payload, indent=2, default=_plain)
