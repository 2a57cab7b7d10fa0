"""``jose check``: is a manifold right on the simulator? The physics check, from the shell.

``jose check TASK`` checks the manifold that ships for a registered task (a name such as
``MuscleFinger`` or any id :func:`~jose_gym.envs.registration.resolve_task` knows), the one its
latent id acts on by default (``--pretrained`` says the same, as before);
``--dynamics PATH`` checks a checkpoint of ``jose pretrain`` (or a shipped name), and ``--run
RUN`` the manifold a ``jose train --learn-manifold`` run fine-tuned online, as its latest
checkpoint holds it (on the run's task, from the checkpoint it started on). ``--states-of
RUN`` checks at the states of a trained run's deterministic episode (one every ``--stride``
steps; ``--episodes N`` visits N, each from its own reset, for a task whose starts vary)
instead of pink-noise play's: where the agent goes, which is where the state dependence
has to pay. When the checked manifold is a shipped one with static subspaces beside it (the
Fréchet mean and play PCA, at its rank), they are scored as rows of their own. ``--env
module:Class`` checks a custom env instead, a class made without arguments (``jose_gym.envs.
muscle_finger:MuscleFingerReachEnv``), with ``--dynamics PATH``. The manifold is the one
:class:`~jose_gym.JoSEActionWrapper` acts on with that checkpoint (frozen, deterministic, the
task's actuators and rank unless ``--rank``); :func:`jose_gym.check.check_manifold` measures
it at held-out states against the simulator's own input matrix, prints the table and writes
``check.json``, ``check.md`` and ``check.png`` into ``--out`` (default ``checks/<env>``).

Example:
    From a shell: ``jose check MuscleFinger --states 10``, or for your own env
    ``jose check --env mypackage.arm:ArmEnv --dynamics arm.dynamics.pt --rank 8``; at a
    trained agent's states ``jose check KeyTurnFixed --states-of runs/keyturn/jose-s0
    --stride 10``.
    A task and ``--env`` together are a usage error (exit code 2):

    >>> from jose_gym.cli import main
    >>> main(["check", "MuscleFinger", "--env", "a:B", "--pretrained"])
    2
"""

from __future__ import annotations

import argparse
import importlib
import inspect
import shlex
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from jose_gym.cli._common import UsageError, positive_float, positive_int, thread_count

__all__ = ["DEFAULT_OUT", "add_parser", "load_env_class", "run"]

DEFAULT_OUT = Path("checks")
"""Where ``jose check`` writes without ``--out``: ``checks/<env id or class name>``."""

PLAY_STATES = 20
"""Held-out states of pink-noise play a check measures at unless ``--states`` says."""


def add_parser(commands: argparse._SubParsersAction) -> None:
    """Add ``jose check`` to the ``jose`` subcommands."""
    parser = commands.add_parser(
        "check",
        help="check a manifold against the simulator: distance, energy, reach at held-out states",
        description=(
            "The physics check of a manifold (jose_gym.check): at held-out states of pink-noise "
            "rollouts, the simulator's least-squares input matrix against the manifold the "
            "wrapper acts on (distance, energy kept, reach through its map), beside the best "
            "static subspace, a random one and the manifold frozen at another state. Prints "
            "the table; writes check.json, check.md and check.png into --out."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "task", nargs="?", default=None, metavar="TASK", help="a task name or id, e.g. MuscleFinger"
    )
    parser.add_argument(
        "--env",
        default=None,
        metavar="MODULE:CLASS",
        help="a custom MuJoCo env class made without arguments, instead of TASK",
    )
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--pretrained",
        action="store_true",
        help="TASK only: the manifold that ships for it (the default without --dynamics; "
        "kept for older command lines)",
    )
    source.add_argument(
        "--dynamics",
        default=None,
        metavar="PATH",
        help="checkpoint path (jose pretrain) or shipped name",
    )
    source.add_argument(
        "--run",
        dest="run_dir",  # args.run is the subcommand's function
        type=Path,
        default=None,
        metavar="RUN",
        help="a jose train --learn-manifold run directory: the manifold it fine-tuned, at its "
        "latest checkpoint (TASK is the run's)",
    )
    parser.add_argument(
        "--rank",
        type=positive_int,
        default=None,
        help="manifold rank k of a full-rank model; unset: a JoSE task's, else the "
        "checkpoint's manifold_rank",
    )
    parser.add_argument(
        "--states",
        type=positive_int,
        default=None,
        help=f"held-out states of pink-noise play (>= 3; default {PLAY_STATES})",
    )
    parser.add_argument(
        "--states-of",
        type=Path,
        default=None,
        metavar="RUN",
        help="check at the states of a jose train run's deterministic episode, one every "
        "--stride steps, instead of --states of pink-noise play (TASK must be the run's body)",
    )
    parser.add_argument(
        "--episodes",
        type=positive_int,
        default=None,
        help="with --states-of: episodes of the run to visit, each from its own reset "
        "(default 1; on a fixed-start task all are the same episode)",
    )
    parser.add_argument(
        "--ls-samples", type=positive_int, default=1500, help="commands per least-squares fit"
    )
    parser.add_argument(
        "--reach-samples", type=positive_int, default=256, help="latents per state for the reach"
    )
    parser.add_argument(
        "--reach-floor",
        type=positive_float,
        default=1e-2,
        help="added to the reached velocities' covariance, (rad/s)^2",
    )
    parser.add_argument("--stride", type=positive_int, default=6, help="steps between states")
    parser.add_argument("--seed", type=int, default=0, help="seed of commands, latents, random")
    parser.add_argument(
        "--rollout-seed", type=int, default=1000, help="seed of the first rollout (play used 0)"
    )
    parser.add_argument("--out", type=Path, default=None, help="output folder; unset: checks/<env>")
    parser.add_argument("--threads", type=thread_count, default=1, help="torch threads")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(run=run)


def load_env_class(text: str) -> Any:
    """The env made by ``module:Class`` (or ``module:function``), called without arguments.

    Raises:
        UsageError: If the text is not ``module:Class``, the module or name is missing, or
            the call fails.

    Example:
        >>> type(load_env_class("jose_gym.envs.muscle_finger:MuscleFingerReachEnv")).__name__
        'MuscleFingerReachEnv'
    """
    module_name, _, name = text.partition(":")
    if not module_name or not name:
        raise UsageError(
            f"--env {text}: give MODULE:CLASS, e.g. jose_gym.envs.muscle_finger:"
            "MuscleFingerReachEnv"
        )
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise UsageError(f"--env {text}: cannot import {module_name} ({error})") from error
    factory = getattr(module, name, None)
    if not callable(factory):
        raise UsageError(f"--env {text}: {module_name} has no class or function {name}")
    try:
        return factory()
    except Exception as error:  # the user's constructor: report whatever it raised
        raise UsageError(
            f"--env {text}: {name}() failed ({type(error).__name__}: {error}); jose check "
            "makes the env without arguments, so give a class or function that needs none"
        ) from error


def _load_model(path: Path, layout: Any, task: tuple[str, ...] | None) -> Any:
    from jose_gym.dynamics import DynamicsCheckpointError, load_dynamics

    try:
        return load_dynamics(
            path,
            state_dim=layout.state_dim,
            target_dim=layout.target_dim,
            action_dim=layout.action_dim,
            task=task,
        )
    except DynamicsCheckpointError as error:
        raise UsageError(f"--dynamics: {error}") from error


def _wrapper_settings(settings: dict[str, Any]) -> dict[str, Any]:
    """The latent id's own wrapper settings (actuators, dofs, manifold fields) of ``settings``."""
    from jose_gym.manifold import ManifoldConfig
    from jose_gym.wrappers.action import JoSEActionWrapper

    accepted = set(inspect.signature(JoSEActionWrapper).parameters) - {"env", "settings"}
    accepted |= set(ManifoldConfig.names())
    return {name: value for name, value in settings.items() if name in accepted}


def _registered(args: argparse.Namespace) -> tuple[Any, Path, dict[str, Any], str, int | None]:
    """(raw env, checkpoint, wrapper settings, label, default rank) of ``jose check TASK``."""
    import gymnasium

    from jose_gym.analysis.checkpoints import resolve_checkpoint
    from jose_gym.envs.registration import (
        UnknownTaskError,
        default_rank,
        raw_env_id,
        resolve_task,
        split_latent_id,
        task_names,
    )

    try:
        raw = resolve_task(args.task)
    except UnknownTaskError as error:
        raise UsageError(str(error)) from error
    try:
        path = resolve_checkpoint(args.dynamics, args.task)
    except ValueError as error:
        raise UsageError(str(error)) from error
    settings = _wrapper_settings(dict(split_latent_id(raw)[1]))
    try:
        env = gymnasium.make(raw)
    except (ValueError, TypeError) as error:
        raise UsageError(f"{raw}: {' '.join(str(error).split())}") from error
    jose_task = raw in {raw_env_id(name) for name in task_names()}
    # a JoSE task's own rank; another registered id (MyoSuite's) has none of its own
    return env, path, settings, raw, default_rank(raw) if jose_task else None


def _custom(args: argparse.Namespace) -> tuple[Any, Path, dict[str, Any], str, int | None]:
    """(env, checkpoint, wrapper settings, label, default rank) of ``jose check --env``."""
    from jose_gym.analysis.checkpoints import resolve_checkpoint

    if args.pretrained:
        raise UsageError(
            "--pretrained needs a registered TASK (a manifold ships only for those); for --env "
            "give --dynamics PATH (jose pretrain on your env's play writes one)"
        )
    if args.dynamics is None:
        raise UsageError(
            "--env needs --dynamics PATH, the checkpoint to check (jose pretrain writes one)"
        )
    try:
        path = resolve_checkpoint(args.dynamics, args.env)
    except ValueError as error:
        raise UsageError(str(error)) from error
    env = load_env_class(args.env)
    return env, path, {}, type(getattr(env, "unwrapped", env)).__name__, None


def _from_run(args: argparse.Namespace) -> tuple[argparse.Namespace, dict[str, torch.Tensor]]:
    """``jose check --run RUN``: the arguments of a check of the run's task from the checkpoint
    its manifold started on (and at its rank), and the weights it fine-tuned them to."""
    from jose_gym.envs.registration import UnknownTaskError, resolve_task
    from jose_gym.experiments.run import RunError, trained_manifold

    if args.env is not None:
        raise UsageError("--run checks a run of a registered task: drop --env")
    try:
        spec, weights = trained_manifold(args.run_dir)
    except RunError as error:
        raise UsageError(f"--run: {error}") from error
    if args.task is not None:
        try:
            same = resolve_task(args.task) == resolve_task(spec.env_id)
        except UnknownTaskError as error:
            raise UsageError(str(error)) from error
        if not same:
            raise UsageError(
                f"--run {args.run_dir} trained on {spec.env_id}, not {args.task}: drop TASK (the "
                "run's is used) or give the run's"
            )
    rank = spec.manifold.get("rank")
    changes = {"task": spec.env_id, "dynamics": spec.manifold.get("dynamics")}
    if args.rank is None and rank == "auto":
        raise UsageError(
            f"--run {args.run_dir} chose its rank from the manifold's spectrum (rank auto): "
            "give --rank K, the k it acted at"
        )
    if args.rank is None and isinstance(rank, int):
        changes["rank"] = rank
    return argparse.Namespace(**{**vars(args), **changes}), weights


def _manifold_rank(model: Any, rank: int | None, default: int | None) -> int:
    """The rank the wrapper acts at: a low-rank model's own; for a full-rank one ``--rank``,
    else ``default`` (a JoSE task's), else the checkpoint's ``manifold_rank``."""
    from jose_gym.analysis.checkpoints import analysis_rank

    if default is None:
        recorded = (getattr(model, "checkpoint_metadata", None) or {}).get("manifold_rank")
        default = recorded if isinstance(recorded, int) and not isinstance(recorded, bool) else None
    if model.rank is None and rank is None and default is None:
        raise UsageError(
            "the checkpoint is a full-rank model and records no manifold_rank: give --rank K, "
            "the manifold's dimension"
        )
    try:
        chosen = analysis_rank(model, rank, 1 if default is None else default)
    except ValueError as error:
        raise UsageError(str(error)) from error
    return model.rank if chosen is None else chosen


def _policy_states(run_dir: Path, task: str, stride: int, episodes: int) -> Any:
    """The states of ``run_dir``'s deterministic episodes, one every ``stride`` steps."""
    from jose_gym.analysis.trained import load_run_policy
    from jose_gym.experiments.run import RunError

    try:
        policy = load_run_policy(run_dir, task, device="cpu")
    except (ValueError, RunError) as error:
        raise UsageError(f"--states-of {run_dir}: {' '.join(str(error).split())}") from error
    with policy:
        try:
            return policy.visit_states(stride=stride, episodes=episodes)
        except ValueError as error:
            raise UsageError(f"--states-of {run_dir}: {error}") from error


def _shipped_static_bases(path: Path, k: int) -> dict[str, Any]:
    """The static subspaces shipped beside ``path`` if it is a shipped manifold, at rank ``k``."""
    from jose_gym.pretrained import STATIC_SUBSPACES, available, load_static_basis, pretrained_path

    name = path.stem
    if name not in available() or pretrained_path(name).resolve() != path.resolve():
        return {}
    bases = {}
    for kind in STATIC_SUBSPACES:
        try:
            basis = load_static_basis(name, kind)
        except ValueError:  # none ships for this manifold
            continue
        if basis.shape[1] == k:
            bases[kind] = basis
    return bases


def run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """Run ``jose check``; returns the exit code."""
    import json

    from jose_gym import __version__
    from jose_gym.atomic import atomic_write_text
    from jose_gym.body.mujoco_access import BodyLayout
    from jose_gym.check import check_manifold
    from jose_gym.envs.registration import same_body_ids
    from jose_gym.wrappers.action import JoSEActionWrapper

    if args.task is not None and args.env is not None:
        raise UsageError("give TASK or --env MODULE:CLASS, not both")
    weights = None
    if args.run_dir is not None:
        args, weights = _from_run(args)
    if args.task is None and args.env is None:
        raise UsageError("give a TASK (a registered task, e.g. MuscleFinger) or --env MODULE:CLASS")
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {args.out} is a file; give a folder")
    torch.set_num_threads(args.threads)
    if args.states_of is not None and args.task is None:
        raise UsageError("--states-of checks a run of a registered task: give its TASK")
    if args.episodes is not None and args.states_of is None:
        raise UsageError("--episodes counts a run's episodes: give the run with --states-of RUN")
    if args.states_of is not None and args.states is not None:
        raise UsageError(
            "--states counts states of play; with --states-of the run's episode gives them, one "
            "every --stride steps: drop --states and set --stride"
        )
    env, path, settings, label, default = (_registered if args.task else _custom)(args)
    try:
        try:
            layout = BodyLayout.from_env(env, actuators=settings.get("actuators", "muscles"))
        except (TypeError, ValueError) as error:
            raise UsageError(f"{label}: {error}") from error
        model = _load_model(path, layout, same_body_ids(label) if args.task else None)
        checked = path.name
        if weights is not None:
            try:
                model.load_state_dict(weights)
            except RuntimeError as error:  # a run started from another checkpoint's shapes
                raise UsageError(
                    f"--run {args.run_dir}: its manifold does not fit {path} ({error}); the run "
                    "started from another checkpoint than its run.json names"
                ) from error
            checked = f"{path.name} as fine-tuned by the run {args.run_dir}"
        rank = _manifold_rank(model, args.rank, default)
        settings.update(rank=rank, learn=False, thompson="off")
        visited = None
        if args.states_of is not None:  # last: a bad checkpoint or rank is refused before it
            visited = _policy_states(args.states_of, args.task, args.stride, args.episodes or 1)
        try:
            wrapper = JoSEActionWrapper(env, dynamics=model, **settings)
            check = check_manifold(
                wrapper,
                states=None if visited is not None else args.states or PLAY_STATES,
                visited=visited,
                static_bases=_shipped_static_bases(path, wrapper.action_space.shape[0]) or None,
                stride=args.stride,
                ls_samples=args.ls_samples,
                reach_samples=args.reach_samples,
                reach_floor=args.reach_floor,
                seed=args.seed,
                rollout_seed=args.rollout_seed,
                progress=not args.no_progress,
                label=f"{label}, {checked}",
            )
        except (TypeError, ValueError) as error:
            raise UsageError(" ".join(str(error).split())) from error
    finally:
        env.close()
    out = DEFAULT_OUT / label if args.out is None else args.out
    context = {
        "env": label,
        "checkpoint": str(path),
        "run": None if args.run_dir is None else str(args.run_dir),
        "states_of": None if args.states_of is None else str(args.states_of),
        "command": shlex.join(["jose", *argv]),
        "jose_gym": __version__,
    }
    text = check.markdown()
    payload = json.loads(check.to_json())
    encoded = json.dumps({"context": context, **payload}, indent=1, allow_nan=False) + "\n"
    try:
        paths = {
            "json": atomic_write_text(out / "check.json", encoded),
            "md": atomic_write_text(out / "check.md", text),
            "png": check.plot(out / "check.png"),
        }
    except OSError as error:
        raise UsageError(f"cannot write --out {out}: {error.strerror or error}") from error
    print(text, end="")
    print()
    for kind, written in paths.items():
        print(f"  {kind}: {written}")
    return 0
