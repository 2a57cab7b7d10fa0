"""``jose train``: train JoSEPi or a baseline on a task into a run directory; ``--resume``.

Example:
    From a shell: ``jose train JoSE-PenTwirl-v0 --algo josepi --steps 20000 --seed 0 --out
    runs/pen-josepi-0``; after an interruption, ``jose train --resume --out
    runs/pen-josepi-0`` continues exactly where the last checkpoint left it. A run killed
    before its first checkpoint has nothing to resume: the same command as the first starts
    it again, replacing it.

``--learn-manifold`` (sac, lattice, td3, ppo on a latent id) fine-tunes the latent env's
manifold online while the agent learns, with the ``--manifold-*`` settings; its whole state is
part of every checkpoint and ``--resume`` continues it exactly
(:mod:`~jose_gym.experiments.online_manifold`).

``--n-envs N`` steps N envs, each in its own worker process (one env: in this process, as
before): ``--steps`` and the other step counts are env steps over all of them (``--steps``
must be a multiple of N), an off-policy ``--train-freq`` counts vector steps (one step of each
env) and an unset ``--gradient-steps`` becomes ``--train-freq`` x N a round, Table I's one
gradient step per env step; the paper's cadence is ``--n-envs 20 --train-freq 20``
(:mod:`jose_gym.experiments.algorithms`). ``--resume`` takes the run's own N and refuses
another.

A ``--dynamics`` checkpoint is read before anything runs: a damaged file, non-finite or
absurd weights, or metadata naming a task of another body
(:func:`~jose_gym.envs.registration.same_body_ids`) stop the command. At the end, a JoSEPi run
that acted on the precoder's fallback basis in more than a tenth of its policy steps gets a
warning (:func:`~jose_gym.experiments.run.fallback_warning`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from jose_gym.agents import josepi_manifold
from jose_gym.cli._common import (
    UsageError,
    hidden_sizes,
    non_negative_int,
    positive_float,
    positive_int,
    rank_or_task,
    thread_count,
)
from jose_gym.dynamics import (
    TABLE_II,
    DynamicsCheckpointError,
    load_dynamics,
    resolve_device,
)
from jose_gym.envs.latent import SUBSPACES
from jose_gym.envs.registration import is_latent_id, same_body_ids
from jose_gym.experiments.algorithms import ALGORITHMS, NET_ARCH, TABLE_I
from jose_gym.experiments.checkpoint import CheckpointError
from jose_gym.experiments.factory import UnknownTaskError, default_rank, latent_task, resolve_task
from jose_gym.experiments.run import (
    RunError,
    RunSpec,
    fallback_warning,
    read_spec,
    resume_run,
    start_run,
    stopped_before_checkpoint,
)
from jose_gym.experiments.run_directory import EVALUATIONS_FILE, PLOT_FILE
from jose_gym.experiments.run_spec import read_run
from jose_gym.manifold import ManifoldConfig

__all__ = ["add_parser", "run"]

_AGENT_OPTIONS: dict[str, tuple[str, Any, str]] = {
    "--learning-starts": ("learning_starts", int, "random steps (off-policy)"),
    "--batch-size": ("batch_size", positive_int, "batch size (PPO: its minibatch)"),
    "--buffer-size": ("buffer_size", positive_int, "replay buffer (off-policy)"),
    "--gradient-steps": (
        "gradient_steps",
        positive_int,
        "gradient steps a round (off-policy; unset: one per env step, --train-freq x N)",
    ),
    "--train-freq": (
        "train_freq",
        positive_int,
        "vector steps between rounds (off-policy; each is one env step with one env)",
    ),
    "--lr": ("learning_rate", positive_float, "learning rate"),
}
"""Agent settings every algorithm may take: option -> (agent kwarg, type, help)."""

_MANIFOLD_OPTIONS: dict[str, tuple[str, Any, str]] = {
    "--manifold-lr": ("lr", positive_float, "Adam learning rate of the online manifold"),
    "--manifold-train-every": ("train_every", positive_int, "env steps between its rounds"),
    "--manifold-gradient-steps": ("gradient_steps", non_negative_int, "updates a round"),
    "--manifold-batch-size": ("batch_size", positive_int, "its batch size"),
    "--manifold-buffer-size": ("buffer_size", positive_int, "transitions it keeps"),
    "--manifold-learning-starts": (
        "learning_starts",
        non_negative_int,
        "transitions stored before its first round",
    ),
}
"""Online learning of a latent env's manifold (``--learn-manifold``): option -> (setting of
:class:`~jose_gym.manifold.ManifoldConfig`, type, help); unset: its default."""


def add_parser(commands: argparse._SubParsersAction) -> None:
    """Add ``jose train`` to the ``jose`` subcommands."""
    parser = commands.add_parser(
        "train",
        help="train JoSEPi, SAC, TD3, PPO, SAR, SD-SAR or Lattice on a task (logs, checkpoints)",
        description=(
            "Train an agent on TASK with the paper's settings (Table I) and write a run "
            "directory: run.json, episodes.csv, evaluations.csv, logs/ (CSV, TensorBoard), "
            "checkpoint/ and learning_curves.png. sac, lattice, td3 and ppo act in the task "
            "id's own action: on a latent id (JoSE-PenTwirl-v0) the JoSE latent space of a frozen "
            "manifold (the task's shipped one, or --dynamics; --learn-manifold fine-tunes it "
            "online, checkpointed with the run), on a raw id or bare name the 39 muscles. "
            "josepi, sar and sdsar bring their own action. --resume continues an interrupted "
            "run exactly."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "task",
        metavar="TASK",
        nargs="?",
        help="task name or id: JoSE-PenTwirl-v0 (latent), JoSE-PenTwirl-Muscles-v0 or PenTwirl "
        "(muscles); omit it with --resume",
    )
    parser.add_argument(
        "--algo",
        choices=list(ALGORITHMS),
        default="josepi",
        help="; ".join(f"{a.name}: {a.summary}" for a in ALGORITHMS.values()),
    )
    parser.add_argument(
        "--steps", type=positive_int, default=20_000, help="env steps, over all --n-envs envs"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--n-envs",
        type=positive_int,
        default=argparse.SUPPRESS,
        metavar="N",
        help="envs stepped in parallel, one worker process each (default 1: in this process); "
        "--steps counts env steps over all of them and must be a multiple of N; an "
        "off-policy round is --train-freq vector steps (one step of each env) with one "
        "gradient step per env step unless --gradient-steps is given (the paper's cadence: "
        "--n-envs 20 --train-freq 20); --resume takes the run's own N",
    )
    parser.add_argument(
        "--out", type=Path, default=None, help="run directory (default runs/TASK-ALGO-sSEED)"
    )
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its last checkpoint (a run killed before its "
        "first has none: run the first command again, which replaces it)",
    )
    parser.add_argument("--label", default=None, help="legend label (default: the algorithm)")
    parser.add_argument("--eval-freq", type=int, default=5_000, help="env steps between evals")
    parser.add_argument(
        "--eval-episodes", type=positive_int, default=10, help="episodes per evaluation"
    )
    parser.add_argument(
        "--checkpoint-freq",
        type=positive_int,
        default=5_000,
        help="env steps between checkpoints (one is always written at the end)",
    )
    sac = parser.add_argument_group(
        "agent settings (unset: the algorithm's default; Table I for the off-policy ones)"
    )
    for option, (key, kind, what) in _AGENT_OPTIONS.items():
        sac.add_argument(
            option, type=kind, default=None, dest=key, help=f"{what}; Table I: {TABLE_I[key]}"
        )
    sac.add_argument("--hidden", type=hidden_sizes, default=NET_ARCH, help="actor and critic")
    latent = parser.add_argument_group("the latent env (sac, lattice, td3, ppo on a latent id)")
    latent.add_argument(
        "--pretrained",
        action="store_true",
        help="act on the task's shipped manifold (the default when no --dynamics is given)",
    )
    latent.add_argument(
        "--subspace",
        choices=SUBSPACES,
        default="state",
        help="state: the state-dependent manifold; frechet, pca: the static subspace shipped "
        "beside it (its Frechet mean over play states, the play's principal directions), "
        "through the same latent map",
    )
    latent.add_argument(
        "--learn-manifold",
        action="store_true",
        help="fine-tune the manifold (the shipped one, or --dynamics) online while the agent "
        "learns, as gymnasium.make(..., learn=True) does; its model, Adam state and "
        "transitions are saved with every checkpoint, --resume is exact, and evaluations act "
        "on it as it stands, frozen (one env: not with --n-envs)",
    )
    for option, (key, kind, what) in _MANIFOLD_OPTIONS.items():
        default = getattr(ManifoldConfig(), key)
        latent.add_argument(
            option,
            type=kind,
            default=argparse.SUPPRESS,  # unset: the manifold's default, named in the help
            dest=f"manifold_{key}",
            metavar="LR" if key == "lr" else "N",
            help=f"{what} (with --learn-manifold; default {default})",
        )
    jose = parser.add_argument_group("JoSEPi (paper Table II)")
    jose.add_argument(
        "--rank",
        type=rank_or_task,
        default="task",
        help='manifold dimension k, "full", or "task": 15 for MyoHand, the latent id\'s rank '
        "for jose_gym's own bodies (3 for MuscleFinger); also the latent env's k (sac, lattice, "
        'td3, ppo on a latent id: the top-k row space of a full-rank manifold; "auto": k from '
        "that manifold's spectrum)",
    )
    jose.add_argument("--dynamics-lr", type=positive_float, default=TABLE_II.learning_rate)
    jose.add_argument(
        "--dynamics-lr-schedule", choices=("linear", "constant"), default=TABLE_II.lr_schedule
    )
    jose.add_argument(
        "--dynamics-hidden", type=hidden_sizes, default=TABLE_II.hidden_sizes, help="dynamics MLP"
    )
    jose.add_argument(
        "--dynamics-dropout", type=float, default=TABLE_II.dropout[0], help="MC dropout rate"
    )
    jose.add_argument(
        "--dynamics",
        type=Path,
        default=None,
        help="a jose pretrain checkpoint: JoSEPi starts from it (the decoupled setting); a "
        "latent env acts on it, frozen",
    )
    jose.add_argument(
        "--freeze-dynamics", action="store_true", help="keep the manifold fixed (decoupled)"
    )
    jose.add_argument(
        "--static-precoder",
        type=Path,
        default=None,
        metavar="NPY",
        help="JoSEPi on one fixed (m, k) basis at every state instead of theta(s), the static "
        "control (with --freeze-dynamics; benchmarks/josepi_static_precoder.py makes one)",
    )
    jose.add_argument(
        "--no-thompson",
        action="store_true",
        help="deterministic manifold while acting (JoSEPi; a latent env given --dynamics)",
    )
    jose.add_argument(
        "--overlap-dynamics",
        action="store_true",
        help="run the dynamics backward pass and Adam step in a worker thread during SAC's "
        "update (same values; faster with a spare core)",
    )
    jose.add_argument(
        "--no-fused-adam",
        action="store_true",
        help="step Adam by PyTorch's loop of elementwise operations, as Stable-Baselines3 does, "
        "instead of its fused kernel (the same update up to float32 rounding; slower)",
    )
    synergy = parser.add_argument_group("SAR and SD-SAR (paper appendix F-C)")
    synergy.add_argument("--play-steps", type=positive_int, default=20_000)
    synergy.add_argument("--play", default=None, help="a jose play .npz to fit synergies on")
    synergy.add_argument("--synergies", type=positive_int, default=20, help="n synergies")
    synergy.add_argument("--sdsar-steps", type=positive_int, default=5_000)
    parser.add_argument("--device", default="auto", help='torch device ("auto": CUDA if present)')
    parser.add_argument(
        "--threads", type=thread_count, default=1, help="torch threads (1 is fastest on 2 cores)"
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(run=run)


def _agent_kwargs(args: argparse.Namespace) -> dict[str, Any]:
    kwargs: dict[str, Any] = {
        key: getattr(args, key)
        for key, _, _ in _AGENT_OPTIONS.values()
        if getattr(args, key) is not None
    }
    kwargs["policy_kwargs"] = {"net_arch": list(args.hidden)}
    if args.algo == "josepi":
        manifold = josepi_manifold(
            rank=default_rank(args.task) if args.rank == "task" else args.rank,
            lr=args.dynamics_lr,
            hidden_sizes=tuple(args.dynamics_hidden),
            dropout=(args.dynamics_dropout,) * len(args.dynamics_hidden),
            learn=not args.freeze_dynamics,
            thompson=not args.no_thompson,
        )
        kwargs.update(
            manifold=manifold.as_kwargs(),  # JSON in run.json; build_agent makes it a config
            dynamics_lr_schedule=args.dynamics_lr_schedule,
            overlap_dynamics=args.overlap_dynamics,
        )
        if args.no_fused_adam:  # only then: older run.json files have no such key
            kwargs["fused_adam"] = False
        if args.dynamics is not None:
            kwargs["dynamics"] = _checkpoint(args.dynamics, args.task)
        if args.static_precoder is not None:
            kwargs["static_precoder"] = _static_precoder(args)
    elif args.static_precoder is not None:
        raise UsageError(
            f"--static-precoder is JoSEPi's static control, not {args.algo}'s: a latent env "
            "acts on a static subspace by --subspace"
        )
    return kwargs


def _static_precoder(args: argparse.Namespace) -> str:
    """``--static-precoder``, checked (a readable basis; the model frozen) before the run."""
    path = args.static_precoder
    if not args.freeze_dynamics:
        raise UsageError(
            "--static-precoder acts on a fixed basis and never reads the dynamics model: add "
            "--freeze-dynamics"
        )
    if not path.is_file():
        raise UsageError(
            f"--static-precoder {path}: no such file (benchmarks/josepi_static_precoder.py "
            "writes one)"
        )
    return str(path)


def _checkpoint(path: Path, task: str) -> str:
    """``--dynamics``, read and checked (integrity, finite weights, the task's body) first."""
    if not path.is_file():
        raise UsageError(f"--dynamics {path}: no such file (jose pretrain writes one)")
    try:
        load_dynamics(path, task=same_body_ids(resolve_task(task)))
    except DynamicsCheckpointError as error:
        raise UsageError(f"--dynamics: {error}") from error
    return str(path)


def _online_settings(args: argparse.Namespace) -> dict[str, Any]:
    """``--learn-manifold`` and the ``--manifold-*`` settings given, as latent env settings."""
    given = {
        option: getattr(args, f"manifold_{key}")
        for option, (key, _, _) in _MANIFOLD_OPTIONS.items()
        if hasattr(args, f"manifold_{key}")
    }
    if given and not args.learn_manifold:
        raise UsageError(
            f"{', '.join(given)} set the manifold's online learning: add --learn-manifold, "
            "or drop them"
        )
    if not args.learn_manifold:
        return {}
    settings = {_MANIFOLD_OPTIONS[option][0]: value for option, value in given.items()}
    return {"learn": True, **settings}


def _manifold(args: argparse.Namespace) -> dict[str, Any]:
    """The latent env's settings of a run that acts on a latent id (else empty)."""
    online = _online_settings(args)
    if latent_task(args.task, args.algo) is None:
        if args.pretrained or args.subspace != "state" or online:
            raise UsageError(
                f"--pretrained, --subspace and --learn-manifold apply to sac, lattice, td3 or "
                f"ppo on a latent id (JoSE-<task>-v0), not to {args.algo} on {args.task}"
                + (
                    " (JoSEPi learns its manifold as it goes; --freeze-dynamics keeps it fixed)"
                    if args.algo == "josepi"
                    else ""
                )
            )
        return {}
    if args.pretrained and args.dynamics is not None:
        raise UsageError("give --pretrained or --dynamics PATH, not both")
    if args.subspace != "state":
        if args.dynamics is not None:
            raise UsageError(f"--subspace {args.subspace} acts on a shipped basis: drop --dynamics")
        if online:
            raise UsageError(
                f"--subspace {args.subspace} acts on a fixed basis, which has no model to "
                "fine-tune: drop --learn-manifold, or --subspace to fine-tune the manifold"
            )
        return {"pretrained": True, "subspace": args.subspace}
    manifold: dict[str, Any] = (
        {"pretrained": True}
        if args.dynamics is None
        else {"dynamics": _checkpoint(args.dynamics, args.task)}  # frozen
    )
    if args.rank != "task":  # else the latent id's own rank
        manifold["rank"] = args.rank
    if args.no_thompson and args.dynamics is not None:
        manifold["thompson"] = "off"
    return {**manifold, **online}


def _spec(args: argparse.Namespace) -> RunSpec:
    if args.task is None:
        raise UsageError("give a TASK (or --resume --out RUN to continue a run)")
    if args.rank == "auto" and args.algo == "josepi":
        raise UsageError(
            "--rank auto chooses k from a fitted manifold's spectrum, which JoSEPi learns as it "
            "goes: give it a number (or task), or use --rank auto with sac, lattice, td3 or ppo "
            "on a latent id"
        )
    if args.eval_freq < 0:
        raise UsageError(f"--eval-freq must be >= 0, got {args.eval_freq}")
    try:  # every algorithm: SB3 would turn a missing CUDA into the CPU without a word
        resolve_device(args.device)
    except ValueError as error:
        raise UsageError(f"--device: {error}") from error
    return RunSpec(
        task=args.task,
        algo=args.algo,
        seed=args.seed,
        total_timesteps=args.steps,
        eval_freq=args.eval_freq,
        eval_episodes=args.eval_episodes,
        checkpoint_freq=args.checkpoint_freq,
        label=args.label,
        agent_kwargs=_agent_kwargs(args),
        play_steps=args.play_steps,
        play_file=args.play,
        n_synergies=args.synergies,
        sdsar_steps=args.sdsar_steps,
        device=args.device,
        manifold=_manifold(args),
        n_envs=getattr(args, "n_envs", 1),
    )


def _report(run_dir: Path) -> None:
    from jose_gym.experiments.results import load_run

    record = load_run(run_dir)
    evaluations = record.evaluations
    if len(evaluations):
        print(
            f"final evaluation at {int(evaluations.timesteps[-1])} steps: fraction solved "
            f"{evaluations.solved_mean[-1]:.3f} ± {evaluations.solved_sem[-1]:.3f}, return "
            f"{evaluations.return_mean[-1]:.2f} ± {evaluations.return_sem[-1]:.2f} "
            f"({int(evaluations.episodes[-1])} episodes, deterministic policy)"
        )
    spec, meta = read_run(run_dir)
    dim = meta.get("policy_action_dim")  # none in runs from before it was recorded
    if dim is not None:
        print(f"the policy chose {dim} numbers a step: {_policy_action(spec)}")
    print(f"run directory: {run_dir}  (evaluations: {EVALUATIONS_FILE}, plot: {PLOT_FILE})")
    warning = fallback_warning(run_dir)
    if warning is not None:
        print(f"\n{warning}\n", file=sys.stderr)


def _policy_action(spec: RunSpec) -> str:
    """What the numbers a run's policy chose were."""
    if spec.algo == "josepi":
        return "latents of its manifold, sent as muscle commands"
    if spec.algo in ("sar", "sdsar"):
        return "synergy weights"
    if is_latent_id(spec.env_id):
        return "latents of the env's manifold"
    return "the env's actuator commands"


def _envs(spec: RunSpec) -> str:
    return f", {spec.n_envs} envs in worker processes" if spec.n_envs > 1 else ""


def _interrupted(out: Path | None) -> None:
    if out is not None and stopped_before_checkpoint(out):
        message = (
            "interrupted before the first checkpoint: there is nothing to resume; run the same "
            "command again to start over (it replaces the run)"
        )
    else:
        message = (
            f"interrupted; the last checkpoint is kept: jose train --resume --out {out or 'RUN'}"
        )
    print(f"\n{message}", file=sys.stderr)


def run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """Run ``jose train``; returns the exit code."""
    torch.set_num_threads(args.threads)
    progress = not args.no_progress
    out = args.out
    try:
        if args.resume:
            if args.out is None:
                raise UsageError("--resume needs --out RUN, the run directory to continue")
            spec = read_spec(args.out)
            n_envs = getattr(args, "n_envs", None)
            if n_envs in (None, spec.n_envs):  # else resume_run refuses, saying why
                print(
                    f"resuming {spec.label} on {spec.env_id} (seed {spec.seed}{_envs(spec)}) "
                    f"in {args.out}"
                )
            run_dir = resume_run(args.out, progress=progress, n_envs=n_envs)
        else:
            spec = _spec(args)
            default = Path("runs") / f"{spec.task.replace('/', '_')}-{spec.algo}-s{spec.seed}"
            out = args.out or default
            print(
                f"training {spec.algo} on {spec.env_id} for {spec.total_timesteps} steps "
                f"(seed {spec.seed}{_envs(spec)}) into {out}"
            )
            if stopped_before_checkpoint(out):
                print(f"{out} holds a run that stopped before its first checkpoint: replacing it")
            run_dir = start_run(out, spec, progress=progress, command=["jose", *argv])
    except (RunError, UnknownTaskError, CheckpointError) as error:
        raise UsageError(str(error)) from error
    except KeyboardInterrupt:
        _interrupted(out)
        return 130
    _report(run_dir)
    return 0
