"""The overlay a video can carry: text, a status flag and a bar chart of the latent action.

:func:`~jose_gym.rendering.draw_overlay` draws a panel into a frame's top-left corner, in a
bitmap font of 3 x 5 pixels scaled with the frame; :func:`~jose_gym.rendering.overlay_box` says
which region it changes. The panel uses the few colours of :data:`OVERLAY_COLOURS`, which a
GIF's palette keeps exact (:class:`~jose_gym.rendering.writers.GifWriter`).

Example:
    >>> frame = draw_overlay(np.zeros((48, 64, 3), np.uint8), [0.5, -1.0, 0.0],
    ...                      text=["EP 1/1 T 0/9"], flag=True)
    >>> x0, y0, x1, y1 = overlay_box(64, 48, 3)
    >>> bool(frame[y0:y1, x0:x1].any()), bool(frame[y1:].any())
    (True, False)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

__all__ = ["OVERLAY_COLOURS", "draw_overlay", "overlay_box"]

_GLYPHS: Mapping[str, str] = MappingProxyType(
    {
        "0": "111101101101111", "1": "010110010010111", "2": "110001010100111",
        "3": "111001111001111", "4": "101101111001001", "5": "111100111001111",
        "6": "111100111101111", "7": "111001001010010", "8": "111101111101111",
        "9": "111101111001111", "A": "010101111101101", "B": "110101110101110",
        "C": "011100100100011", "D": "110101101101110", "E": "111100110100111",
        "F": "111100110100100", "G": "011100101101011", "H": "101101111101101",
        "I": "111010010010111", "J": "001001001101010", "K": "101101110101101",
        "L": "100100100100111", "M": "101111111101101", "N": "110101101101101",
        "O": "010101101101010", "P": "110101110100100", "Q": "010101101110011",
        "R": "110101110101101", "S": "011100010001110", "T": "111010010010010",
        "U": "101101101101111", "V": "101101101101010", "W": "101101111111101",
        "X": "101101010101101", "Y": "101101010010010", "Z": "111001010100111",
        ".": "000000000000010", "/": "001001010100100", ":": "000010000010000",
        "-": "000000111000000", "+": "000010111010000", "=": "000111000111000",
        "%": "101001010100101", "(": "010100100100010", ")": "010001001001010",
        ",": "000000000010100", " ": "000000000000000",
    }
)  # fmt: skip
_TEXT_CHARS = 20  # the panel is as wide as this many characters (or the bars)
_TEXT_LINES = 3
_WHITE = np.array([235, 235, 235], np.uint8)
_GREY = np.array([110, 110, 110], np.uint8)
_GREEN = np.array([60, 210, 90], np.uint8)
_POSITIVE = np.array([255, 165, 50], np.uint8)
_NEGATIVE = np.array([70, 160, 255], np.uint8)

OVERLAY_COLOURS: tuple[tuple[int, int, int], ...] = tuple(
    (int(r), int(g), int(b)) for r, g, b in (_WHITE, _GREY, _GREEN, _POSITIVE, _NEGATIVE)
)
"""The RGB colours :func:`~jose_gym.rendering.draw_overlay` draws with (text, zero line, solved
flag, bars up, bars down), besides the darkened frame under its panel."""


@dataclass(frozen=True)
class _Layout:
    """Where the overlay's parts go: panel coordinates, the panel at ``box`` in the frame."""

    scale: int  # pixels per font pixel
    size: tuple[int, int]  # the whole panel's (height, width), before clipping to the frame
    box: tuple[int, int, int, int]  # x0, y0, x1, y1 in the frame, clipped
    pad: int
    line: int  # line pitch
    slot: int  # horizontal pitch of the bars
    bars_top: int
    bars_height: int


def _layout(width: int, height: int, k: int) -> _Layout:
    scale = max(1, round(min(width, height) / 180))
    pad, line = 2 * scale, 7 * scale
    text_width = _TEXT_CHARS * 4 * scale - scale
    slot = max(1, min(6 * scale, text_width // max(k, 1)))
    bars_top, bars_height = pad + _TEXT_LINES * line, 16 * scale
    size = (bars_top + bars_height + pad, max(text_width, slot * k) + 2 * pad)
    margin = scale if min(width, height) >= 64 else 0
    box = (margin, margin, min(width, margin + size[1]), min(height, margin + size[0]))
    return _Layout(scale, size, box, pad, line, slot, bars_top, bars_height)


def overlay_box(width: int, height: int, k: int) -> tuple[int, int, int, int]:
    """The region ``(x0, y0, x1, y1)`` (exclusive ends) that :func:`draw_overlay` changes.

    Args:
        width: Frame width.
        height: Frame height.
        k: Number of values in the bar chart.

    Example:
        >>> overlay_box(480, 360, 15)
        (2, 2, 168, 84)
    """
    return _layout(width, height, k).box


def _draw_text(canvas: np.ndarray, x: int, y: int, text: str, scale: int) -> int:
    """Draw ``text`` (upper-cased; unknown characters blank) at ``(x, y)``; returns the end x."""
    for char in text.upper():
        bits = _GLYPHS.get(char, _GLYPHS[" "])
        for index, bit in enumerate(bits):
            if bit == "1":
                top, left = y + (index // 3) * scale, x + (index % 3) * scale
                canvas[top : top + scale, left : left + scale] = _WHITE
        x += 4 * scale
    return x


def draw_overlay(
    frame: np.ndarray,
    values: Sequence[float] | np.ndarray,
    *,
    text: Sequence[str] = (),
    limit: float = 1.0,
    flag: bool | None = None,
) -> np.ndarray:
    """Draw a panel in the frame's top-left corner: text lines, a flag and a bar chart.

    The panel darkens the frame under it; each value is a bar up (orange, positive) or down
    (blue, negative) from a grey zero line, full height at ``limit`` (clipped beyond). Only
    :func:`overlay_box` changes.

    Args:
        frame: RGB frame ``(H, W, 3)`` ``uint8``; not modified.
        values: The ``k`` values of the bar chart (e.g. the latent action).
        text: Up to three lines (a 3 x 5 pixel font: digits, letters shown upper case,
            ``./:-+=%(),`` and spaces).
        limit: Value of a full bar.
        flag: A square after the second line: green when true, grey when false, none when
            ``None`` (e.g. whether this step solves the task).

    Returns:
        A new frame.

    Example:
        >>> out = draw_overlay(np.full((60, 80, 3), 200, np.uint8), [1.0, -0.5])
        >>> int(out[0, 0, 0]), int(out[59, 79, 0])
        (70, 200)
    """
    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 frame, got {frame.shape} {frame.dtype}")
    if not limit > 0:
        raise ValueError(f"limit must be positive, got {limit}")
    values = np.nan_to_num(np.asarray(values, dtype=np.float64).ravel(), nan=0.0)
    layout = _layout(frame.shape[1], frame.shape[0], values.size)
    x0, y0, x1, y1 = layout.box
    s, pad = layout.scale, layout.pad
    canvas = np.zeros((*layout.size, 3), np.uint8)
    under = frame[y0:y1, x0:x1].astype(np.uint16)
    canvas[: y1 - y0, : x1 - x0] = (under * 35 // 100).astype(np.uint8)
    flag_left = pad
    for index, line in enumerate(list(text)[:_TEXT_LINES]):
        end = _draw_text(canvas, pad, pad + index * layout.line, line, s)
        if index == 1:
            flag_left = end + s
    if flag is not None:
        top = pad + layout.line
        canvas[top : top + 5 * s, flag_left : flag_left + 5 * s] = _GREEN if flag else _GREY
    half = layout.bars_height // 2
    middle = layout.bars_top + half
    canvas[middle, pad : pad + layout.slot * values.size] = _GREY
    bar = max(1, layout.slot - max(1, layout.slot // 4)) if layout.slot > 1 else 1
    for index, value in enumerate(np.clip(values / limit, -1.0, 1.0)):
        size, left = round(float(abs(value)) * half), pad + index * layout.slot
        if value > 0:
            canvas[middle - size : middle, left : left + bar] = _POSITIVE
        elif value < 0:
            canvas[middle + 1 : middle + 1 + size, left : left + bar] = _NEGATIVE
    out = frame.copy()
    out[y0:y1, x0:x1] = canvas[: y1 - y0, : x1 - x0]
    return out
