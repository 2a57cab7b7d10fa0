"""Record whole episodes to a video file, with an optional overlay.

:func:`~jose_gym.rendering.record_video` runs episodes with a :class:`~jose_gym.rendering.Policy`,
renders every frame, the reset frame of each episode included, with a
:class:`~jose_gym.rendering.FrameRenderer`, draws the overlay where asked
(:func:`~jose_gym.rendering.draw_overlay`) and writes the frames with a
:class:`~jose_gym.rendering.writers.VideoWriter`; it returns a
:class:`~jose_gym.rendering.VideoSummary`.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from jose_gym.rendering.camera import CameraView
from jose_gym.rendering.frames import FrameRenderer
from jose_gym.rendering.overlay import draw_overlay
from jose_gym.rendering.policies import Policy
from jose_gym.rendering.writers import VideoWriter, default_fps, video_format

__all__ = ["VideoSummary", "record_video"]


@dataclass(frozen=True)
class VideoSummary:
    """What :func:`record_video` wrote.

    Attributes:
        path: The video file.
        frames: Frames written (per episode: the reset frame and one per step).
        width: Frame width.
        height: Frame height.
        fps: Frame rate.
        returns: Each episode's return.
        solved: Each episode's fraction solved (solved steps / episode length, the paper's
            metric; the length is the env's maximum, or ``max_steps`` where smaller).
    """

    path: Path
    frames: int
    width: int
    height: int
    fps: float
    returns: tuple[float, ...]
    solved: tuple[float, ...]


def _horizon(env: Any, max_steps: int | None) -> int:
    spec_steps = getattr(getattr(env, "spec", None), "max_episode_steps", None)
    steps = [n for n in (spec_steps, max_steps) if n is not None]
    if not steps:
        raise ValueError("the env has no episode length (spec.max_episode_steps): give max_steps")
    return int(min(steps))


def _check(fmt: str, episodes: int, max_steps: int | None, width: int, height: int) -> None:
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if max_steps is not None and max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    if fmt == "mp4" and (width % 2 or height % 2):
        raise ValueError(
            f"an MP4 (H.264, yuv420p) needs an even width and height, got {width}x{height}"
        )


def record_video(
    env: Any,
    policy: Policy,
    path: str | os.PathLike[str],
    *,
    episodes: int = 1,
    seed: int | None = 0,
    max_steps: int | None = None,
    fps: float | None = None,
    width: int = 480,
    height: int = 360,
    camera: CameraView | str | None = None,
    overlay: bool = False,
    shadows: bool = False,
    progress: bool = False,
) -> VideoSummary:
    """Run episodes with ``policy`` and write their frames to an MP4 or GIF.

    The first episode is reset with ``seed``, the later ones without: the env's own sequence,
    seeded as a whole (:class:`~jose_gym.experiments.episodes.ReplayableEpisodes` seeds each
    from ``(seed, index)``, as ``jose eval`` does). The file appears only when every frame
    is written (a temporary file beside it is renamed over it). A GIF keeps one frame of a
    run of identical frames (Pillow merges them and adds up their durations).

    Args:
        env: A Gymnasium env over a MuJoCo model; ``info["solved"]`` is counted where present.
        policy: What acts (:func:`random_policy`, :func:`agent_policy`).
        path: Output file, ``.mp4`` or ``.gif`` (:func:`video_format`); its folder must exist.
        episodes: Number of episodes.
        seed: Seed of the first reset.
        max_steps: Steps per episode at most (default: the env's episode length).
        fps: Frame rate (default :func:`default_fps`).
        width: Frame width; even for MP4 (H.264 in yuv420p).
        height: Frame height; even for MP4.
        camera: :class:`FrameRenderer`'s ``camera`` (default: :func:`default_camera`).
        overlay: Draw the shown values (the latent) as bars, the episode, the step, the
            running fraction solved (solved steps so far / episode length) and a flag that is
            green while the step solves the task (:func:`draw_overlay`).
        shadows: :class:`FrameRenderer`'s ``shadows``.
        progress: Show a tqdm progress bar of the frames.

    Returns:
        The summary.

    Raises:
        ValueError: A bad suffix, size, count or camera.
        RenderingError: No OpenGL context (:func:`gl_backend`).

    Example:
        >>> import tempfile, gymnasium as gym, jose_gym
        >>> from jose_gym.rendering import random_policy
        >>> env = gym.make("JoSE-MuscleFinger-Muscles-v0")
        >>> out = Path(tempfile.mkdtemp()) / "finger.gif"
        >>> summary = record_video(env, random_policy(env, seed=0), out, max_steps=3,
        ...                        width=64, height=48, overlay=True)
        >>> summary.frames, out.is_file()
        (4, True)
    """
    from jose_gym.progress import progress_bar

    path = Path(path)
    fmt = video_format(path)
    _check(fmt, episodes, max_steps, width, height)
    fps = default_fps(env) if fps is None else float(fps)
    if not (fps > 0 and math.isfinite(fps)):
        raise ValueError(f"fps must be positive, got {fps}")
    horizon = _horizon(env, max_steps)
    returns: list[float] = []
    solved_fractions: list[float] = []
    with FrameRenderer(env, width=width, height=height, camera=camera, shadows=shadows) as view:
        writer = VideoWriter(path, fps)
        bar = progress_bar(
            total=episodes * (horizon + 1), desc="video", unit="frame", disable=not progress
        )
        kept = False

        def emit(episode: int, step: int, solved: int, shown: np.ndarray, now: Any) -> None:
            frame = view.render()
            if overlay:
                text = [
                    f"EP {episode + 1}/{episodes}  T {step}/{horizon}",
                    f"SOLVED {solved / horizon:.2f}",
                    f"{policy.label} ({shown.size})",
                ]
                flag = None if now is None else bool(now)
                frame = draw_overlay(frame, shown, text=text, limit=policy.limit, flag=flag)
            writer.append(frame)
            bar.update()

        try:
            for episode in range(episodes):
                obs, info = env.reset(seed=seed if episode == 0 else None)
                view.aim()
                total, solved, step = 0.0, 0, 0
                emit(episode, step, solved, np.zeros(policy.size), info.get("solved"))
                while step < horizon:
                    action, shown = policy.act(obs)
                    obs, reward, terminated, truncated, info = env.step(action)
                    step += 1
                    total += float(reward)
                    solved += int(bool(info.get("solved", False)))
                    shown = np.asarray(shown, dtype=np.float64).ravel()
                    emit(episode, step, solved, shown, info.get("solved"))
                    if terminated or truncated:
                        break
                if step < horizon:  # ended early: fewer frames than the bar expected
                    bar.total -= horizon - step
                    bar.refresh()
                returns.append(total)
                solved_fractions.append(solved / horizon)
            kept = True
        finally:
            bar.close()
            writer.close(keep=kept)
    return VideoSummary(
        path, writer.frames, width, height, fps, tuple(returns), tuple(solved_fractions)
    )
