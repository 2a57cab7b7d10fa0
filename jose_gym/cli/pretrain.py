"""``jose pretrain``: the play phase of the decoupled setting and the dynamics fit.

``jose pretrain TASK`` learns the control-affine dynamics of a MuJoCo body from play: it
drives the muscles of a Gymnasium env with coloured noise, fits
:class:`~jose_gym.dynamics.ControlAffineDynamics` by maximum likelihood, reports the held-out
likelihood against a baseline and the singular spectrum of the learned channel, and saves a
checkpoint that :func:`~jose_gym.dynamics.load_dynamics` reads.

Example:
    From a shell: ``jose pretrain JoSE-PenTwirl-Muscles-v0 --out pen.pt`` (any registered id
    of a MuJoCo env works, e.g. ``myoHandPenTwirlRandom-v0``; a latent JoSE id such as
    ``JoSE-PenTwirl-v0`` is mapped to its raw muscle id). From Python (an unknown id is a usage
    error, exit code 2, with close matches printed to stderr):
    ``--device`` (default ``"auto"``: CUDA if present, as for ``jose train``) runs the fit on a
    GPU; a device this machine lacks is a usage error before play starts, and the checkpoint
    is written from CPU tensors, so it loads on any machine.

    >>> from jose_gym.cli import main
    >>> main(["pretrain", "myoHandPenTwirl-v0"])
    2
"""

from __future__ import annotations

import argparse
import shlex
import textwrap
import time
from collections.abc import Sequence
from pathlib import Path

import gymnasium
import numpy as np
import torch

from jose_gym import __version__
from jose_gym.body.mujoco_access import BodyLayout, dof_names, find_mujoco, muscle_actuators
from jose_gym.body.play import PlayData, collect_play_data
from jose_gym.cli._common import (
    UsageError,
    add_play_shaping,
    fraction,
    hidden_sizes,
    positive_float,
    positive_int,
    rank,
    thread_count,
)
from jose_gym.dynamics import TABLE_II, evaluate_nll, resolve_device, save_dynamics
from jose_gym.dynamics.fit_report import baseline_nll, whitened_spectrum
from jose_gym.dynamics.pretraining import pretrain_dynamics
from jose_gym.envs.registration import (
    UnknownTaskError,
    resolve_task,
    task_actuators,
    task_names,
)

__all__ = ["add_parser", "run"]

# Defaults of `jose pretrain`, measured on myoHandPenTwirlRandom-v0 (2-core CPU, 1 thread):
# 20k pink-noise play steps take ~25 s and 5000 updates at lr 3e-3 ~100 s, reaching a held-out
# NLL well below the Gaussian baseline (paper lr 1e-5 is meant for ~1M iterations x 20 steps).
DEFAULT_PLAY_STEPS = 20_000
DEFAULT_TRAIN_STEPS = 5_000
DEFAULT_LR = 3e-3
MC_SAMPLES = 20


def add_parser(commands: argparse._SubParsersAction) -> None:
    """Add ``jose pretrain`` to the ``jose`` subcommands."""
    pretrain = commands.add_parser(
        "pretrain",
        help="learn a body's control-affine dynamics from play and save a checkpoint",
        description=(
            "Drive the muscles of a MuJoCo Gymnasium env with random commands (play), fit the "
            "control-affine Gaussian dynamics p(y'|s,a) = N(f(s) + G(s) a, Q(s)) of the next "
            "joint velocities, print the held-out NLL against a baseline and the singular "
            "spectrum of the whitened input matrix, and save the model."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    pretrain.add_argument(
        "task",
        metavar="TASK",
        help=(
            "a registered Gymnasium id, e.g. JoSE-PenTwirl-Muscles-v0 or "
            "myoHandPenTwirlRandom-v0; a latent id (JoSE-PenTwirl-v0) means its raw muscle env"
        ),
    )
    pretrain.add_argument(
        "--play-steps", type=positive_int, default=DEFAULT_PLAY_STEPS, help="play transitions"
    )
    pretrain.add_argument(
        "--noise", choices=("pink", "uniform"), default="pink", help="play command noise"
    )
    add_play_shaping(pretrain)
    pretrain.add_argument(
        "--play",
        type=Path,
        default=None,
        help=(
            "fit on a jose play file instead of collecting play (--play-steps, --noise, "
            "--branches, --max-speed unused)"
        ),
    )
    pretrain.add_argument(
        "--actuators",
        choices=("muscles", "all"),
        default=None,
        help='actuators to explore and model (default: the task\'s: "all" for the Adroit '
        'ids, else "muscles")',
    )
    pretrain.add_argument(
        "--train-steps", type=positive_int, default=DEFAULT_TRAIN_STEPS, help="Adam updates"
    )
    pretrain.add_argument(
        "--rank",
        type=rank,
        default=TABLE_II.rank,
        help='rank k of G = L R, at most min(#DoFs, #actuators); "full" for a full-rank G',
    )
    pretrain.add_argument(
        "--lr",
        type=positive_float,
        default=DEFAULT_LR,
        help=(
            "Adam learning rate. The paper's 1e-5 is meant for ~1M iterations; this default "
            "learns in the default number of steps (measured on PenTwirl)"
        ),
    )
    pretrain.add_argument(
        "--lr-schedule",
        choices=("constant", "linear"),
        default="constant",
        help='learning-rate schedule ("linear" decays it to 0 over --train-steps)',
    )
    pretrain.add_argument("--batch-size", type=positive_int, default=256, help="batch size")
    pretrain.add_argument(
        "--hidden",
        type=hidden_sizes,
        default=TABLE_II.hidden_sizes,
        help="hidden layer widths, e.g. 400,300",
    )
    pretrain.add_argument(
        "--dropout",
        type=fraction(low_closed=True),
        default=TABLE_II.dropout[0],
        help="MC dropout rate per layer",
    )
    pretrain.add_argument(
        "--held-out",
        type=fraction(low_closed=False),
        default=0.1,
        help="fraction of the play transitions held out for evaluation",
    )
    pretrain.add_argument("--seed", type=int, default=0, help="seed of play, split and training")
    pretrain.add_argument(
        "--out", type=Path, default=None, help="checkpoint path (default: TASK.dynamics.pt)"
    )
    pretrain.add_argument(
        "--threads",
        type=thread_count,
        default=1,
        help="torch threads (more gain little at these sizes and slow down a lot on busy cores)",
    )
    pretrain.add_argument(
        "--device",
        default="auto",
        help=(
            'torch device of the fit: "auto" (CUDA if present), "cpu", "cuda" or "cuda:N"; '
            "play, evaluation and the saved checkpoint stay on the CPU, which loads anywhere"
        ),
    )
    pretrain.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    pretrain.set_defaults(run=run)


# -------------------------------------------------------------------------- pretrain


def _load_play(path: Path, layout: BodyLayout) -> PlayData:
    play = PlayData.load(path)
    sizes = (play.states.shape[1], play.actions.shape[1], play.targets.shape[1])
    expected = (layout.state_dim, layout.action_dim, layout.target_dim)
    if sizes != expected:
        raise UsageError(
            f"--play {path} holds (state, action, target) sizes {sizes} but this body needs "
            f"{expected}; record it on the same task with jose play"
        )
    return play


def _print_spectrum(spectrum: np.ndarray, per_row: int = 12) -> None:
    for start in range(0, spectrum.size, per_row):
        chunk = spectrum[start : start + per_row]
        index = range(start + 1, start + 1 + chunk.size)
        print("  i    " + "".join(f"{i:>7d}" for i in index))
        print("  s/s1 " + "".join(f"{v:>7.3f}" for v in chunk))


def run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """Run ``jose pretrain``; returns the exit code."""
    try:
        task = resolve_task(args.task)
    except UnknownTaskError as error:
        raise UsageError(str(error)) from error
    if task != args.task and args.task not in task_names():
        print(f"{args.task} is a latent JoSE id: playing on its raw muscle env {task}")
    n_play = args.play_steps
    if args.play is not None:
        if not args.play.is_file():
            raise UsageError(f"--play {args.play}: no such file (record one with jose play)")
        n_play = len(PlayData.load(args.play))
    n_held = round(args.held_out * n_play)
    if not 0 < n_held < n_play:
        raise UsageError(
            f"--held-out {args.held_out} of {n_play} play transitions leaves no transition "
            "to train on or to evaluate; collect more play steps or change the fraction"
        )
    try:
        device = resolve_device(args.device)  # before play: a missing GPU is no late surprise
    except (TypeError, ValueError) as error:
        raise UsageError(f"--device: {error}") from error
    torch.set_num_threads(args.threads)
    args.actuators = args.actuators or task_actuators(task)
    progress = not args.no_progress

    env = gymnasium.make(task)
    try:
        try:
            model_mj, _ = find_mujoco(env)
            if args.actuators == "muscles" and muscle_actuators(model_mj).size == 0:
                raise UsageError(
                    f"{task} has no muscle actuators; for a motor- or tendon-driven body "
                    "pass --actuators all"
                )
            layout = BodyLayout.from_env(env, actuators=args.actuators)
        except (TypeError, ValueError) as error:
            raise UsageError(f"{task}: {error}") from error
        max_rank = min(layout.target_dim, layout.action_dim)
        if args.rank is not None and args.rank > max_rank:
            raise UsageError(
                f"--rank {args.rank} exceeds min(DoFs={layout.target_dim}, "
                f"actuators={layout.action_dim}) = {max_rank}; pick a rank <= {max_rank} or "
                '"full"'
            )
        names = dof_names(model_mj, layout.dof_ids)
        print(
            f"{task}: {layout.action_dim} actuators ({args.actuators}) -> "
            f"{layout.target_dim} DoFs, state (qpos, qvel, act) of size {layout.state_dim}"
        )
        print(textwrap.fill("DoFs: " + ", ".join(names), width=100, subsequent_indent="  "))
        start = time.perf_counter()
        if args.play is not None:
            play = _load_play(args.play, layout)
        else:
            play = collect_play_data(
                env,
                args.play_steps,
                layout=layout,
                noise=args.noise,
                seed=args.seed,
                branches=args.branches,
                max_speed=args.max_speed,
                progress=progress,
            )
        play_seconds = time.perf_counter() - start
    finally:
        env.close()
    branched = f", {args.branches} per state" if args.play is None and args.branches > 1 else ""
    print(
        f"play: {len(play)} transitions "
        f"({args.play or args.noise + ' noise'}{branched}, {play.dropped} unstable dropped) "
        f"in {play_seconds:.1f} s"
    )
    train, held_out = play.split(args.held_out, seed=args.seed)

    fit = pretrain_dynamics(
        train.states,
        train.actions,
        train.targets,
        rank=args.rank,
        hidden_sizes=args.hidden,
        dropout=(args.dropout,) * len(args.hidden),
        lr=args.lr,
        lr_schedule=args.lr_schedule,
        updates=args.train_steps,
        batch_size=args.batch_size,
        seed=args.seed,
        progress=progress,
        device=device,
    )
    model, losses, train_seconds = fit.model, fit.losses, fit.seconds  # the model is on the CPU
    tail = losses[-min(100, len(losses)) :]
    print(
        f"train: {args.train_steps} steps (lr {args.lr:g} {args.lr_schedule}, "
        f"batch {args.batch_size}, rank {'full' if args.rank is None else args.rank}) "
        f"on {device} in {train_seconds:.1f} s, "
        f"training NLL {np.mean(tail):.2f} (dropout on, mean of the last {len(tail)} steps)"
    )
    if fit.skipped_steps:
        print(f"train: {fit.skipped_steps} non-finite steps skipped")

    held = tuple(torch.as_tensor(x) for x in (held_out.states, held_out.actions, held_out.targets))
    nll = evaluate_nll(model, *held)
    nll_mc = evaluate_nll(model, *held, n_samples=MC_SAMPLES, batch_size=256)
    nll_base = baseline_nll(train.targets, held_out.targets)
    n = layout.target_dim
    print(f"\nheld-out NLL, {len(held_out)} transitions (nats)   per transition   per target dim")
    rows = (
        ("model, dropout off", nll),
        (f"model, MC dropout ({MC_SAMPLES} samples)", nll_mc),
        ("baseline: Gaussian of train targets", nll_base),
    )
    for label, value in rows:
        print(f"  {label:<40s}{value:>13.3f}{value / n:>17.3f}")

    spectrum = whitened_spectrum(model, held[0])
    print(
        f"\nmanifold spectrum: mean s_i/s_1 of whitened G = G / noise_std over {len(held_out)} "
        "held-out states (dropout off)"
    )
    _print_spectrum(spectrum)

    out = args.out or Path(f"{args.task.replace(':', '_').replace('/', '_')}.dynamics.pt")
    metadata = {
        "task": task,
        "requested_task": args.task,
        "actuators": args.actuators,
        "actuator_ids": list(layout.actuator_ids),
        "dof_ids": list(layout.dof_ids),
        "dof_names": names,
        "state": "concat(qpos, qvel, act of the actuators)",
        "play_steps": len(play),
        "play_noise": args.noise if args.play is None else None,
        "play_branches": args.branches if args.play is None else None,
        "play_max_speed": args.max_speed if args.play is None else None,
        "play_file": None if args.play is None else str(args.play),
        "play_dropped": play.dropped,
        "train_steps": args.train_steps,
        "lr": args.lr,
        "lr_schedule": args.lr_schedule,
        "batch_size": args.batch_size,
        "seed": args.seed,
        "held_out_transitions": len(held_out),
        "held_out_nll": nll,
        "held_out_nll_mc_dropout": nll_mc,
        "baseline_nll": nll_base,
        "spectrum": spectrum.tolist(),
        "command": shlex.join(["jose", *argv]),
        "train_seconds": train_seconds,
        "play_seconds": play_seconds,
        "jose_gym_version": __version__,
    }
    path = save_dynamics(model, out, metadata=metadata)
    print(f"\nsaved dynamics checkpoint to {path.resolve()}")
    return 0
