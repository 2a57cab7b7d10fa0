"""Atomic file writes: a crash never leaves a half-written checkpoint or data file behind."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

__all__ = ["atomic_write", "atomic_write_text"]


def atomic_write(path: str | os.PathLike[str], write: Callable[[BinaryIO], None]) -> Path:
    """Write a file through ``write(file)`` into a temporary file beside it, then rename.

    The temporary file lives in the destination folder (created if missing), is flushed and
    fsynced, made readable by others (mode 0644, as a shipped checkpoint must be), and
    ``os.replace``-d over ``path``; on any error it is removed and the old file is untouched.

    Args:
        path: Destination file.
        write: Called once with the open binary file.

    Returns:
        The destination path.

    Example:
        >>> import tempfile
        >>> target = Path(tempfile.mkdtemp()) / "x.bin"
        >>> atomic_write(target, lambda f: f.write(b"ok")).read_bytes()
        b'ok'
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "wb") as file:
            write(file)
            file.flush()
            os.fsync(file.fileno())
        os.chmod(temporary, 0o644)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: str | os.PathLike[str], text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically, as :func:`atomic_write` does.

    Example:
        >>> import tempfile
        >>> target = Path(tempfile.mkdtemp()) / "table.md"
        >>> atomic_write_text(target, "| a | b |").read_text()
        '| a | b |'
    """
    data = text.encode("utf-8")
    return atomic_write(path, lambda file: file.write(data))
