"""``jose video``: render episodes of a trained run or of a latent task to MP4 or GIF, headless.

``jose video RUN`` runs a ``jose train`` run's deterministic policy (loaded as ``jose eval``
loads it, on the same episodes for the same ``--seed``: by default the run's evaluation
seed); ``jose video TASK`` runs seeded random actions on a task's env: random latents on a
latent env (a task name such as ``PenTwirl`` means its latent id, ``JoSE-PenTwirl-v0``, which
acts on the manifold that ships for it, as ``gymnasium.make`` does; ``--from-scratch`` on a new
model learning online instead), random muscle commands on a raw id.
The format follows ``--out``'s suffix, ``.mp4`` or ``.gif``; ``--overlay`` draws the latent
action as bars, the step and the running fraction solved onto each frame. Rendering is
offscreen (:mod:`jose_gym.rendering`): EGL unless ``MUJOCO_GL`` names another backend,
and each task starts from a camera that shows the hand (``--camera`` changes it).

Example:
    From a shell: ``jose video JoSE-PenTwirl-v0 --overlay --out pen.gif``.
    An unknown task is a usage error (exit code 2):

    >>> from jose_gym.cli import main
    >>> main(["video", "NoSuchTask", "--out", "unused.gif"])
    2
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from jose_gym.cli._common import UsageError, positive_float, positive_int, thread_count

__all__ = ["add_parser", "run"]


def add_parser(commands: argparse._SubParsersAction) -> None:
    """Add ``jose video`` to the ``jose`` subcommands."""
    parser = commands.add_parser(
        "video",
        help="render episodes of a run (its deterministic policy) or a task (random latents)",
        description=(
            "Render episodes to MP4 or GIF (by the --out suffix), offscreen: RUN, a jose "
            "train run directory, acts with its deterministic policy as jose eval does; TASK, "
            "a task name or id, acts with seeded random latents (random muscle commands on a "
            "raw id). Headless with EGL unless MUJOCO_GL names another backend."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "target", metavar="RUN|TASK", help="a run directory, or a task name or id (PenTwirl)"
    )
    parser.add_argument("--out", type=Path, required=True, help="video file: .mp4 (H.264) or .gif")
    parser.add_argument("--episodes", type=positive_int, default=1, help="episodes to render")
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        help="seed of the episodes; unset: a run's evaluation seed (as jose eval), 0 for a "
        "task (it seeds the random latents too)",
    )
    parser.add_argument(
        "--steps",
        type=positive_int,
        default=None,
        help="steps per episode at most; unset: whole episodes",
    )
    parser.add_argument(
        "--fps",
        type=positive_float,
        default=None,
        help="frame rate; unset: real time (a frame per env step), at most 30 (slow motion "
        "for faster envs)",
    )
    parser.add_argument("--width", type=positive_int, default=480, help="frame width, pixels")
    parser.add_argument("--height", type=positive_int, default=360, help="frame height, pixels")
    parser.add_argument(
        "--camera",
        default="default",
        help="default (the task's view of the hand), free (the env's free camera), "
        "AZIMUTH,ELEVATION,DISTANCE (degrees, degrees, metres, at the default's look-at "
        "point) or a camera of the model by name (e.g. hand_top)",
    )
    parser.add_argument(
        "--overlay",
        action="store_true",
        help="draw the latent action as bars, the step and the running fraction solved",
    )
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--pretrained",
        action="store_true",
        help="TASK only: act on the manifold that ships for the task (pretrained=True); the "
        "default of a latent id, kept for older command lines",
    )
    source.add_argument(
        "--from-scratch",
        action="store_true",
        help="TASK only: act on a new manifold that learns online from scratch "
        "(pretrained=False), as the latent ids did before the shipped one became the default",
    )
    parser.add_argument(
        "--shadows",
        action="store_true",
        help="draw shadows and reflections (about 3x slower where EGL renders in software)",
    )
    parser.add_argument("--device", default="auto", help="RUN only: torch device of the agent")
    parser.add_argument("--threads", type=thread_count, default=1, help="torch threads")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(run=run)


def _check_out(out: Path, width: int, height: int) -> str:
    """The format of ``--out``, checked before anything is rendered: a folder that is there
    must take a file, else the nearest folder above it must be writable (it is made later)."""
    from jose_gym.rendering import video_format

    try:
        fmt = video_format(out)
    except ValueError as error:
        raise UsageError(f"--out {error}") from error
    if out.is_dir():
        raise UsageError(f"--out {out} is a folder; give a file ending in .mp4 or .gif")
    existing = next((folder for folder in out.absolute().parents if folder.exists()), None)
    if existing is not None and not existing.is_dir():
        raise UsageError(f"cannot write --out {out}: {existing} is a file, not a folder")
    try:
        if existing is not None and existing != out.absolute().parent:
            if not os.access(existing, os.W_OK | os.X_OK):
                raise PermissionError(13, f"{existing} is not writable")
        else:
            with tempfile.TemporaryFile(dir=out.parent):
                pass
    except OSError as error:
        reason = error.strerror or type(error).__name__
        raise UsageError(f"cannot write --out {out}: {reason}") from error
    if fmt == "mp4":
        if width % 2 or height % 2:
            raise UsageError(
                f"an MP4 (H.264, yuv420p) needs an even --width and --height, got {width}x{height}"
            )
        try:
            import imageio_ffmpeg  # noqa: F401  (imageio's MP4 writer)
        except ImportError:
            raise UsageError(
                "writing MP4 needs imageio-ffmpeg (pip install imageio-ffmpeg); or give a .gif "
                "--out"
            ) from None
    return fmt


def _looks_like_path(text: str) -> bool:
    return Path(text).exists() or "/" in text or text.startswith(".") or text.endswith(".json")


def _from_run(args: argparse.Namespace) -> tuple[Any, Any, str, int, Any]:
    """(env, policy, what, seed, closer) of ``jose video RUN``."""
    from jose_gym.envs.registration import is_latent_id
    from jose_gym.experiments.run import EVALUATION_SEED_OFFSET, RunError, load_trained
    from jose_gym.rendering import agent_policy

    if args.pretrained or args.from_scratch:
        flag = "--pretrained" if args.pretrained else "--from-scratch"
        raise UsageError(f"{flag} applies to a TASK; a run acts on its own manifold")
    try:
        agent, spec, vec_env = load_trained(args.target, device=args.device)
    except RunError as error:
        raise UsageError(str(error)) from error
    env = vec_env.venv.envs[0]  # the run's one evaluation env, in this process
    seed = spec.seed + EVALUATION_SEED_OFFSET if args.seed is None else args.seed
    latent = is_latent_id(spec.env_id)  # acting on a latent env
    what = (
        f"{spec.label} on {spec.env_id} (seed {spec.seed}) after {agent.num_timesteps} steps, "
        "deterministic policy"
    )
    policy = agent_policy(agent, vec_env, label="latent z" if latent else None)
    return env, policy, what, seed, vec_env


def _from_task(args: argparse.Namespace) -> tuple[Any, Any, str, int, Any]:
    """(env, policy, what, seed, closer) of ``jose video TASK``."""
    import gymnasium

    from jose_gym.envs.latent import uses_shipped_manifold
    from jose_gym.envs.registration import (
        UnknownTaskError,
        is_latent_id,
        latent_env_id,
        pretrained_name,
        resolve_task,
        task_names,
    )
    from jose_gym.rendering import random_policy

    try:
        resolve_task(args.target)
    except UnknownTaskError as error:
        raise UsageError(f"{error} (and {args.target} is no run directory)") from error
    env_id = latent_env_id(args.target) if args.target in task_names() else args.target
    latent = is_latent_id(env_id)
    if (args.pretrained or args.from_scratch) and not latent:
        flag = "--pretrained" if args.pretrained else "--from-scratch"
        raise UsageError(f"{flag} needs a latent task (JoSE-<task>-v0), not {env_id}")
    pretrained = True if args.pretrained else False if args.from_scratch else None
    try:
        env = gymnasium.make(env_id, **({} if pretrained is None else {"pretrained": pretrained}))
    except (ValueError, TypeError) as error:
        raise UsageError(f"{env_id}: {' '.join(str(error).split())}") from error
    seed = 0 if args.seed is None else args.seed
    policy = random_policy(env, seed, label="latent z" if latent else "action")
    kind = "random latents" if latent else "random actions"
    shipped = latent and uses_shipped_manifold(pretrained, pretrained_name(env_id), {})
    manifold = ", shipped manifold" if shipped else ", manifold learning online" if latent else ""
    return env, policy, f"{env_id}{manifold}, {kind} (seed {seed})", seed, env


def run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """Run ``jose video``; returns the exit code."""
    from jose_gym.rendering import (
        GIF_MAX_FPS,
        CameraView,
        RenderingError,
        default_camera,
        parse_camera,
        record_video,
    )

    fmt = _check_out(args.out, args.width, args.height)
    if fmt == "gif" and args.fps is not None and args.fps > GIF_MAX_FPS:
        print(
            f"jose video: warning: browsers play a GIF of more than {GIF_MAX_FPS} fps at 10 "
            "fps; give a lower --fps or an .mp4 --out",
            file=sys.stderr,
        )
    torch.set_num_threads(args.threads)
    is_run = _looks_like_path(args.target)
    env, policy, what, seed, closer = (_from_run if is_run else _from_task)(args)
    try:
        spec = getattr(env, "spec", None)
        base = default_camera(spec.id) if spec is not None else CameraView()
        try:
            camera = parse_camera(args.camera, base)
        except ValueError as error:
            raise UsageError(f"--camera: {error}") from error
        try:
            args.out.parent.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise UsageError(f"cannot write --out {args.out}: {error.strerror}") from error
        try:
            summary = record_video(
                env,
                policy,
                args.out,
                episodes=args.episodes,
                seed=seed,
                max_steps=args.steps,
                fps=args.fps,
                width=args.width,
                height=args.height,
                camera=camera,
                overlay=args.overlay,
                shadows=args.shadows,
                progress=not args.no_progress,
            )
        except RenderingError as error:
            raise UsageError(str(error)) from error
        except ValueError as error:
            raise UsageError(" ".join(str(error).split())) from error
    finally:
        closer.close()
    solved = ", ".join(f"{value:.3f}" for value in summary.solved)
    returns = ", ".join(f"{value:.2f}" for value in summary.returns)
    size = summary.path.stat().st_size / 1e6
    print(f"jose video: {what}")
    print(f"  per episode: fraction solved {solved}; return {returns}")
    print(
        f"  video: {summary.path} ({summary.frames} frames, {summary.width}x{summary.height} at "
        f"{summary.fps:g} fps, {size:.2f} MB)"
    )
    return 0
