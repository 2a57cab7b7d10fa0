"""Render episodes of a MuJoCo env to MP4 or GIF, headless, with an optional overlay.

:class:`FrameRenderer` draws RGB frames of any env whose MuJoCo model and data
:func:`~jose_gym.body.mujoco_access.find_mujoco` finds, from one camera, offscreen.
:func:`record_video` runs whole episodes with a :class:`Policy` (seeded random latents,
:func:`random_policy`, or a trained agent's deterministic policy, :func:`agent_policy`) and
writes every frame, the reset frame of each episode included, to ``.mp4`` (H.264, through
imageio-ffmpeg) or ``.gif`` (Pillow: one palette, no dithering), chosen by the file's
suffix. ``jose video`` (:mod:`jose_gym.cli.video`) runs it from the shell.

| module | its job |
|---|---|
| :mod:`~jose_gym.rendering.camera` | each task's default view (why: its table), ``--camera`` |
| :mod:`~jose_gym.rendering.gl` | the offscreen OpenGL context; :class:`RenderingError` |
| :mod:`~jose_gym.rendering.frames` | :class:`FrameRenderer`: frames of an env's scene |
| :mod:`~jose_gym.rendering.overlay` | text, a solved flag and the latent as bars |
| :mod:`~jose_gym.rendering.policies` | :class:`Policy`: what acts, what the overlay shows |
| :mod:`~jose_gym.rendering.writers` | format, frame rate, the MP4 and GIF writers |
| :mod:`~jose_gym.rendering.record` | :func:`record_video`: whole episodes to a file |

The names below are imported from these modules; ``jose_gym.analysis.video``, where they
lived before, re-exports them.

Example:
    >>> import numpy as np
    >>> frame = draw_overlay(np.zeros((48, 64, 3), np.uint8), [0.5, -1.0, 0.0],
    ...                      text=["EP 1/1 T 0/9"], flag=True)
    >>> x0, y0, x1, y1 = overlay_box(64, 48, 3)
    >>> bool(frame[y0:y1, x0:x1].any()), bool(frame[y1:].any())
    (True, False)
    >>> default_camera("JoSE-MuscleFinger-v0").distance
    0.2
"""

from jose_gym.rendering.camera import DEFAULT_CAMERAS, CameraView, default_camera, parse_camera
from jose_gym.rendering.frames import FrameRenderer
from jose_gym.rendering.gl import RenderingError, gl_backend
from jose_gym.rendering.overlay import draw_overlay, overlay_box
from jose_gym.rendering.policies import Policy, agent_policy, random_policy
from jose_gym.rendering.record import VideoSummary, record_video
from jose_gym.rendering.writers import (
    DEFAULT_MAX_FPS,
    GIF_MAX_FPS,
    VIDEO_SUFFIXES,
    default_fps,
    video_format,
)

__all__ = [
    "DEFAULT_CAMERAS",
    "DEFAULT_MAX_FPS",
    "GIF_MAX_FPS",
    "VIDEO_SUFFIXES",
    "CameraView",
    "FrameRenderer",
    "Policy",
    "RenderingError",
    "VideoSummary",
    "agent_policy",
    "default_camera",
    "default_fps",
    "draw_overlay",
    "gl_backend",
    "overlay_box",
    "parse_camera",
    "random_policy",
    "record_video",
    "video_format",
]
