"""Frames into a video file: the format from the suffix, the frame rate, MP4 and GIF writers.

:func:`~jose_gym.rendering.video_format` reads the format from a path's suffix
(:data:`~jose_gym.rendering.VIDEO_SUFFIXES`), :func:`~jose_gym.rendering.default_fps` an env's
real-time frame rate. :class:`VideoWriter` writes ``.mp4`` (H.264, through imageio-ffmpeg) or
``.gif`` (:class:`GifWriter`: Pillow, one palette, no dithering) into a temporary file that
replaces the target only when every frame is in.

Example:
    >>> import tempfile
    >>> writer = VideoWriter(Path(tempfile.mkdtemp()) / "grey.gif", fps=10)
    >>> writer.append(np.full((8, 8, 3), 128, np.uint8))
    >>> writer.close(keep=True)
    >>> writer.frames, writer.path.is_file(), writer.temporary.exists()
    (1, True, False)
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from jose_gym.rendering.overlay import OVERLAY_COLOURS

__all__ = [
    "DEFAULT_MAX_FPS",
    "GIF_MAX_FPS",
    "VIDEO_SUFFIXES",
    "GifWriter",
    "VideoWriter",
    "default_fps",
    "video_format",
]

VIDEO_SUFFIXES: Mapping[str, str] = MappingProxyType({".mp4": "mp4", ".gif": "gif"})
"""File suffix -> format written."""

GIF_MAX_FPS = 50
"""Frame rate above which browsers slow a GIF down (frame delays under 20 ms play as 100 ms)."""

DEFAULT_MAX_FPS = 30
"""Highest default frame rate: an env that steps faster plays in slow motion (PenTwirl's
50 steps of 10 ms last 1.7 s, not 0.5 s)."""


def video_format(path: str | os.PathLike[str]) -> str:
    """``"mp4"`` or ``"gif"``, from the suffix (case-insensitive).

    Raises:
        ValueError: Another suffix.

    Example:
        >>> video_format("runs/pen.GIF")
        'gif'
    """
    suffix = Path(path).suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"{Path(path)} must end in .mp4 or .gif (the format), not {suffix!r}")
    return VIDEO_SUFFIXES[suffix]


def default_fps(env: Any) -> float:
    """The env's real-time frame rate (one frame per step, ``1 / dt``), at most
    :data:`DEFAULT_MAX_FPS` (slow motion beyond); that where the env has no ``dt``.

    Example:
        >>> import gymnasium as gym, jose_gym
        >>> default_fps(gym.make("JoSE-MuscleFinger-Muscles-v0"))  # dt = 20 ms: 50 fps
        30.0
    """
    dt = getattr(getattr(env, "unwrapped", env), "dt", None)
    fps = 1.0 / float(dt) if isinstance(dt, int | float) and dt > 0 else float(DEFAULT_MAX_FPS)
    return min(fps, float(DEFAULT_MAX_FPS))


class GifWriter:
    """GIF frames on one palette, the first frame's colours and the overlay's, without
    dithering: a static camera's background keeps its palette indices from frame to frame,
    so each frame stores only what changed (a third of the size of per-frame dithered
    palettes for a MyoHand video).

    Frames are kept in memory and written when closed (imageio's writer interface:
    ``append_data``, ``close``).

    Args:
        path: The GIF file.
        fps: Frame rate; GIF frame delays are whole centiseconds, at least 10 ms.
    """

    def __init__(self, path: Path, fps: float) -> None:
        self.path = path
        self.duration = max(10, round(1000.0 / fps / 10) * 10)  # GIF delays are centiseconds
        self.images: list[Any] = []
        self.palette: Any = None

    def append_data(self, frame: np.ndarray) -> None:
        """Add an RGB frame ``(H, W, 3)`` ``uint8``; the first one fixes the palette."""
        from PIL import Image

        if self.palette is None:  # the first frame's 251 colours, then the overlay's 5
            own = 256 - len(OVERLAY_COLOURS)
            first = Image.fromarray(np.ascontiguousarray(frame), "RGB")
            palette = first.quantize(colors=own, dither=Image.Dither.NONE)
            entries = palette.getpalette()[: 3 * own]
            entries += [0] * (3 * own - len(entries))
            palette.putpalette(entries + [c for colour in OVERLAY_COLOURS for c in colour])
            self.palette = palette
        image = Image.fromarray(np.ascontiguousarray(frame), "RGB")
        self.images.append(image.quantize(palette=self.palette, dither=Image.Dither.NONE))

    def close(self) -> None:
        """Write the GIF (nothing when no frame came)."""
        if self.images:
            first, *rest = self.images
            first.save(
                self.path, format="GIF", save_all=True, append_images=rest,
                duration=self.duration, loop=0,
            )  # fmt: skip


class VideoWriter:
    """Frames into a temporary file beside ``path``, renamed over it when closed cleanly.

    Args:
        path: The video file, ``.mp4`` (H.264 in yuv420p: even width and height) or ``.gif``
            (:class:`GifWriter`); its folder must exist.
        fps: Frame rate.

    Raises:
        ValueError: Another suffix (:func:`~jose_gym.rendering.video_format`).
    """

    def __init__(self, path: Path, fps: float) -> None:
        self.fmt = video_format(path)
        self.path = path
        handle, temporary = tempfile.mkstemp(
            dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix.lower()
        )
        os.close(handle)
        self.temporary = Path(temporary)
        self.frames = 0
        try:
            if self.fmt == "mp4":
                import imageio.v2 as imageio

                self._writer = imageio.get_writer(
                    self.temporary,
                    format="FFMPEG",
                    mode="I",
                    fps=fps,
                    codec="libx264",
                    pixelformat="yuv420p",
                    macro_block_size=1,
                    quality=8,
                    ffmpeg_log_level="error",
                )
            else:
                self._writer = GifWriter(self.temporary, fps)
        except BaseException:
            self.temporary.unlink(missing_ok=True)
            raise

    def append(self, frame: np.ndarray) -> None:
        """Write an RGB frame ``(H, W, 3)`` ``uint8``; every frame has the first's size."""
        self._writer.append_data(frame)
        self.frames += 1

    def close(self, keep: bool) -> None:
        """Finish the file: renamed over ``path`` if ``keep``, else deleted (an error midway)."""
        try:
            self._writer.close()
            if keep:
                os.chmod(self.temporary, 0o644)
                os.replace(self.temporary, self.path)
        finally:
            self.temporary.unlink(missing_ok=True)
