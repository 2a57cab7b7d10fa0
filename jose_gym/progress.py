"""Progress bars that redraw on a terminal and print plain lines everywhere else.

tqdm redraws its bar with carriage returns several times a second. Written to a file or a
pipe (a sweep trial's log, CI, ``jose train ... 2>&1 | tee``), every redraw stays in the file:
one benchmark's subprocess log grew to hundreds of kilobytes of a single bar. As pip does,
:func:`progress_bar` keeps tqdm's bar on a terminal, and elsewhere writes the same status as a
plain line at most every :data:`PLAIN_INTERVAL` seconds, and once at the end.

Example:
    >>> import io
    >>> log = io.StringIO()
    >>> with progress_bar(total=3, desc="play", file=log) as bar:
    ...     bar.update(3)
    >>> lines = log.getvalue().splitlines()
    >>> lines[-1].startswith("play: 3/3 ["), "\\r" in log.getvalue()
    (True, False)
"""

from __future__ import annotations

import sys
from typing import IO, Any

from tqdm import tqdm

__all__ = ["PLAIN_FORMAT", "PLAIN_INTERVAL", "progress_bar"]

PLAIN_INTERVAL = 30.0
"""Seconds between two plain progress lines when the output is not a terminal."""

PLAIN_FORMAT = "{desc}: {n_fmt}/{total_fmt} [{elapsed}<{remaining}, {rate_fmt}{postfix}]"
"""A plain line's status: tqdm's counts, times and postfix, without the drawn bar."""


class _PlainLines:
    """A stream for tqdm that turns its redraws into whole lines, each status once."""

    def __init__(self, stream: IO[str]) -> None:
        self._stream = stream
        self._last = ""

    def write(self, text: str) -> int:
        line = text.replace("\r", "").rstrip()
        if line and line != self._last:
            self._stream.write(line + "\n")
            self._last = line
        return len(text)

    def flush(self) -> None:
        self._stream.flush()


def _is_terminal(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def progress_bar(*args: Any, file: IO[str] | None = None, **kwargs: Any) -> tqdm:
    """A ``tqdm`` bar on ``file`` (default ``sys.stderr``): redrawn on a terminal, plain lines
    (:data:`PLAIN_INTERVAL` apart unless ``mininterval`` is given) anywhere else.

    Args:
        *args: ``tqdm``'s positional arguments (an iterable).
        file: Where to write.
        **kwargs: ``tqdm``'s keyword arguments (``total``, ``desc``, ``disable``, ...).
    """
    stream = sys.stderr if file is None else file
    if not _is_terminal(stream):
        kwargs.setdefault("mininterval", PLAIN_INTERVAL)
        kwargs.setdefault("bar_format", PLAIN_FORMAT)
        stream = _PlainLines(stream)
    return tqdm(*args, file=stream, **kwargs)
