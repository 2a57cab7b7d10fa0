"""Atomic file writes: a crash never leaves a half-written checkpoint, table or figure behind."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

__all__ = ["atomic_savefig", "atomic_write", "atomic_write_text"]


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


def atomic_savefig(figure: Any, path: str | os.PathLike[str], *, dpi: int = 150) -> Path:
    """Save a matplotlib figure to ``path`` atomically, as :func:`atomic_write` does.

    The format is the path's suffix (``.png``, ``.pdf``, ``.svg``). The figure is left open:
    one built as ``matplotlib.figure.Figure(...)`` (as every figure in jose_gym is) holds no
    pyplot state and is freed with its last reference, so there is nothing to close.

    Args:
        figure: A :class:`matplotlib.figure.Figure`.
        path: Destination file; its suffix names the format.
        dpi: Resolution of raster formats.

    Returns:
        The destination path.

    Raises:
        ValueError: If ``path`` has no suffix to name the format.

    Example:
        >>> import tempfile
        >>> from matplotlib.figure import Figure
        >>> figure = Figure(figsize=(2, 2))
        >>> _ = figure.subplots().plot([0, 1], [1, 0])
        >>> target = atomic_savefig(figure, Path(tempfile.mkdtemp()) / "line.png", dpi=50)
        >>> target.read_bytes()[:4]
        b'\\x89PNG'
    """
    path = Path(path)
    if not path.suffix:
        raise ValueError(f"{path} has no suffix to name the figure's format: add .png or .pdf")
    fmt = path.suffix[1:].lower()
    return atomic_write(path, lambda file: figure.savefig(file, format=fmt, dpi=dpi))
