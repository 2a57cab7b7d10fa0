"""``jose analyze NAME TASK``: analyses of a dynamics model on seeded rollouts (paper app. G).

Each subcommand collects rollouts of TASK's raw muscle env (pink-noise muscle play by default,
seeded, sized by ``--steps`` or ``--rollouts``), runs one analysis of
:mod:`jose_gym.analysis` and writes ``NAME.png``, ``NAME.md`` and ``NAME.json`` into ``--out``:

| subcommand | what it writes |
|---|---|
| ``contact`` | prediction error by fingertip contact switch (Table IV) |
| ``calibration`` | Pearson r of MC-dropout uncertainty and error, bootstrap CIs (Table V) |
| ``episode`` | the manifold along episodes: movement, muscle loadings, Fréchet mean, variance |
| ``training`` | uncertainties at a run's ``dynamics_snapshots/step_*.pt`` (Fig. 7) |

``--dynamics`` takes a checkpoint path or a shipped name (``pentwirl_rank15``); without it the
task's shipped checkpoint is analysed (the one ``pretrained=True`` acts on). The rollout seed
(default 1000) differs from the shipped models' play seed (0), so the states are held out.

``--policy run --run RUN`` (``contact``, ``calibration``, ``episode``) rolls out a trained
``jose train`` run instead, as the paper did: its agent acts with its deterministic policy, as
``jose eval`` runs it, on the run's own task, which must have TASK's body, and the rollouts
record the muscle commands the env received (:mod:`jose_gym.analysis.trained`). On a
fixed-start task the deterministic policy repeats one episode: it is analysed once (copies
would count as independent transitions and overstate every test and interval; a warning says
so); ``--stochastic`` samples its actions instead.

Example:
    From a shell: ``jose analyze calibration PenTwirl --steps 5000 --out analysis/pen``, or
    on a trained agent's rollouts: ``jose analyze contact KeyTurnFixed --policy run --run
    benchmarks/runs/manipulation/keyturn_fixed/jose-s0 --out analysis/keyturn``.
    An unknown task is a usage error (exit code 2):

    >>> from jose_gym.cli import main
    >>> main(["analyze", "contact", "NoSuchTask", "--out", "unused"])
    2
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium
import torch

from jose_gym import __version__
from jose_gym.cli._common import UsageError, non_negative_int, positive_int, thread_count

__all__ = ["ANALYSES", "add_parser", "run"]

ANALYSES: dict[str, str] = {
    "contact": "prediction error split by a fingertip contact switch (paper Table IV)",
    "calibration": "Pearson r of MC-dropout uncertainty and prediction error (paper Table V)",
    "episode": "the manifold along episodes: movement, muscle loadings, Fréchet mean/variance",
    "training": "predictive and subspace uncertainty over a run's dynamics snapshots (Fig. 7)",
}
"""The subcommands of ``jose analyze`` and what each measures."""

_DEFAULT_SIZE = {"contact": 5000, "calibration": 5000, "episode": None, "training": 1000}
_DEFAULT_EPISODES = 5
_ROLLOUT_SEED = 1000
_RANDOM_POLICIES = ("pink", "uniform", "latent")
_RUN_POLICY = "run"
_SEED_LIMIT = 2**64  # NumPy, Gymnasium and torch.manual_seed all take the seeds below


def _seed(text: str) -> int:
    """A random seed for ``--seed`` and ``--mc-seed``: an integer in [0, 2**64)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a seed (an integer), got {text!r}") from None
    if not 0 <= value < _SEED_LIMIT:
        raise argparse.ArgumentTypeError(f"a seed lies in [0, 2**64 - 1], got {value}")
    return value


def _mc_samples(text: str) -> int:
    """``--samples``: MC-dropout samples, at least two (a variance needs two)."""
    value = positive_int(text)
    if value < 2:
        raise argparse.ArgumentTypeError(f"must be at least 2 (a variance needs two), got {value}")
    return value


def add_parser(commands: argparse._SubParsersAction) -> None:
    """Add ``jose analyze`` and its subcommands to the ``jose`` subcommands."""
    analyze = commands.add_parser(
        "analyze",
        help="analyse a dynamics model on rollouts: contact, calibration, episode, training",
        description=(
            "Analyses of a dynamics model on seeded rollouts of a task (paper appendix G); "
            "each writes NAME.png, NAME.md and NAME.json into --out."
        ),
    )
    subcommands = analyze.add_subparsers(dest="analysis", required=True, metavar="NAME")
    for name, summary in ANALYSES.items():
        parser = subcommands.add_parser(
            name,
            help=summary,
            description=f"jose analyze {name}: {summary}.",
            formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        )
        parser.add_argument("task", metavar="TASK", help="task name or id, e.g. PenTwirl")
        if name == "training":
            parser.add_argument(
                "--runs",
                type=Path,
                nargs="+",
                required=True,
                metavar="RUN",
                help="run directories holding dynamics_snapshots/step_XXXXXXXXX.pt (or those "
                "folders); several runs give mean ± s.e.m. over runs",
            )
        else:
            parser.add_argument(
                "--dynamics",
                default=None,
                help="checkpoint path or shipped name (e.g. pentwirl_rank15); default: the "
                "task's shipped checkpoint",
            )
        size = parser.add_mutually_exclusive_group()
        default_steps = _DEFAULT_SIZE[name]
        size.add_argument(
            "--steps",
            type=positive_int,
            default=None,
            help=f"rollout transitions (default {default_steps or 'unset: --rollouts'})",
        )
        size.add_argument(
            "--rollouts",
            type=positive_int,
            default=None,
            help="whole rollout episodes instead of --steps"
            + (f" (default {_DEFAULT_EPISODES})" if default_steps is None else ""),
        )
        if name == "training":
            parser.add_argument(
                "--policy",
                choices=_RANDOM_POLICIES,
                default="pink",
                help="rollout commands: pink-noise or uniform muscle play, or pink noise on the "
                "model's latent action (the last snapshot's)",
            )
        else:
            _add_policy_options(parser)
        parser.add_argument("--seed", type=_seed, default=_ROLLOUT_SEED, help="rollout seed")
        parser.add_argument(
            "--samples", type=_mc_samples, default=50, help="MC-dropout samples per transition"
        )
        parser.add_argument("--mc-seed", type=_seed, default=0, help="seed of the dropout masks")
        parser.add_argument(
            "--rank",
            type=positive_int,
            default=None,
            help="manifold rank of a full-rank model (default: the task's latent rank)",
        )
        parser.add_argument(
            "--fingertips",
            default=None,
            help="comma-separated fingertip body names (default: bodies with a *tip site)",
        )
        if name == "calibration":
            parser.add_argument(
                "--bootstrap", type=positive_int, default=1000, help="bootstrap resamples"
            )
        if name == "episode":
            parser.add_argument(
                "--episode",
                type=non_negative_int,
                default=0,
                help="episode drawn in the line plots",
            )
        parser.add_argument("--out", type=Path, required=True, help="output folder")
        parser.add_argument("--threads", type=thread_count, default=1, help="torch threads")
        parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")
        parser.set_defaults(run=run)


def _add_policy_options(parser: argparse.ArgumentParser) -> None:
    """``--policy`` (with ``run``), ``--run``, ``--stochastic`` and ``--device``."""
    parser.add_argument(
        "--policy",
        choices=(*_RANDOM_POLICIES, _RUN_POLICY),
        default="pink",
        help="rollout commands: pink-noise or uniform muscle play, pink noise on the model's "
        "latent action, or run: the deterministic policy of the trained agent of --run",
    )
    parser.add_argument(
        "--run",
        dest="run_dir",  # args.run is the subcommand's function
        type=Path,
        default=None,
        metavar="RUN",
        help="--policy run: a jose train run directory; its latest checkpoint's agent acts (as "
        "jose eval runs it) on the run's own task, which must have TASK's body. Its episodes "
        "are seeded from --seed; on a fixed-start task (e.g. KeyTurnFixed) the deterministic "
        "policy repeats one episode, so --rollouts N gives N copies of it, analysed once, "
        "unless --stochastic",
    )
    parser.add_argument(
        "--stochastic",
        action="store_true",
        help="--policy run: sample the agent's actions (seeded by --seed) instead of acting "
        "with its deterministic policy",
    )
    parser.add_argument(
        "--device", default="auto", help="--policy run: torch device of the run's agent"
    )


def _check_policy_options(args: argparse.Namespace) -> None:
    """``--run``, ``--stochastic`` and ``--device`` go with ``--policy run``, and it needs
    ``--run``."""
    if args.policy == _RUN_POLICY and args.run_dir is None:
        raise UsageError("--policy run needs --run RUN, a jose train run directory")
    given = {
        "--run": args.run_dir is not None,
        "--stochastic": args.stochastic,
        "--device": args.device != "auto",
    }
    option = next((option for option, on in given.items() if on), None)
    if args.policy != _RUN_POLICY and option is not None:
        raise UsageError(f"{option} applies to --policy run, not to --policy {args.policy}")


def _check_out(out: Path) -> None:
    """``--out`` is a folder or can be made one: neither it nor a folder above it is a file."""
    for folder in (out, *out.parents):
        if folder.is_dir():
            return
        if folder.exists():
            what = f"--out {out}" if folder == out else f"--out {out}: {folder}"
            raise UsageError(f"{what} is a file, not a folder; give a folder")


def _load(path: Path, raw: str, layout: Any):
    from jose_gym.dynamics import DynamicsCheckpointError, load_dynamics
    from jose_gym.envs.registration import same_body_ids

    try:
        return load_dynamics(
            path,
            state_dim=layout.state_dim,
            target_dim=layout.target_dim,
            action_dim=layout.action_dim,
            task=same_body_ids(raw),
        )
    except DynamicsCheckpointError as error:
        raise UsageError(f"--dynamics: {error}") from error


def _play_seed(metadata: dict) -> Any:
    """The checkpoint's play seed: ``jose pretrain`` records ``seed``, the shipped MyoHand
    checkpoints (``benchmarks/manifold_physics.py``) ``play_seed``."""
    return metadata.get("seed", metadata.get("play_seed"))


def _held_out_note(metadata: dict, seed: int, policy: str) -> str | None:
    if _play_seed(metadata) == seed and metadata.get("play_noise") == policy:
        return (
            f"the rollouts replay the model's own play (seed {seed}, {policy} noise): its "
            "training states; pass another --seed for held-out transitions"
        )
    return None


def run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """Run ``jose analyze NAME``; returns the exit code."""
    from jose_gym import analysis
    from jose_gym.analysis import trained
    from jose_gym.analysis.checkpoints import analysis_rank, resolve_checkpoint
    from jose_gym.analysis.training import find_snapshots
    from jose_gym.body.mujoco_access import BodyLayout
    from jose_gym.dynamics import resolve_device
    from jose_gym.envs.registration import UnknownTaskError, resolve_task, same_body_ids
    from jose_gym.experiments.factory import default_rank

    try:
        raw = resolve_task(args.task)
    except UnknownTaskError as error:
        raise UsageError(str(error)) from error
    _check_out(args.out)
    from_run = args.analysis != "training" and args.policy == _RUN_POLICY
    if args.analysis != "training":
        _check_policy_options(args)
    if from_run:
        try:
            trained.check_run_body(args.run_dir, raw)  # run.json only: before anything is built
        except ValueError as error:
            raise UsageError(f"--run: {error}") from error
        try:  # else loading the agent fails, and the message blames the run's files
            resolve_device(args.device)
        except ValueError as error:
            raise UsageError(f"--device: {error}") from error
    torch.set_num_threads(args.threads)
    progress = not args.no_progress
    name = args.analysis
    steps, episodes = args.steps, args.rollouts
    if steps is None and episodes is None:
        steps = _DEFAULT_SIZE[name]
        episodes = _DEFAULT_EPISODES if steps is None else None
    fingertips = None if args.fingertips is None else [n for n in args.fingertips.split(",") if n]

    env = gymnasium.make(raw)
    try:
        try:
            layout = BodyLayout.from_env(env)
        except (TypeError, ValueError) as error:
            raise UsageError(f"{raw}: {error}") from error
        if name == "training":
            try:
                snapshots = [find_snapshots(run_dir) for run_dir in args.runs]
            except ValueError as error:
                raise UsageError(f"--runs: {error}") from error
            path = snapshots[0][-1][1]  # the last snapshot: its manifold drives "latent"
        else:
            try:
                path = resolve_checkpoint(args.dynamics, args.task)
            except ValueError as error:
                raise UsageError(str(error)) from error
        model = _load(path, raw, layout)
        try:
            rank = analysis_rank(model, args.rank, default_rank(raw))
        except ValueError as error:
            raise UsageError(str(error)) from error
        metadata = getattr(model, "checkpoint_metadata", {}) or {}
        note = _held_out_note(metadata, args.seed, args.policy) if name != "training" else None
        if note:
            print(f"jose analyze {name}: warning: {note}", file=sys.stderr)
        if from_run:
            rollouts, acting = _run_rollouts(args, raw, steps, episodes, layout, fingertips)
        else:
            try:
                rollouts = analysis.collect_rollouts(
                    env,
                    steps=steps,
                    episodes=episodes,
                    policy=args.policy,
                    seed=args.seed,
                    dynamics=model,
                    rank=rank,
                    layout=layout,
                    fingertips=fingertips,
                    progress=progress,
                )
            except ValueError as error:
                raise UsageError(f"{raw}: {error}") from error
    finally:
        env.close()
    if from_run and not args.stochastic and trained.repeats_one_episode(rollouts):
        copies = rollouts.n_episodes
        rollouts = rollouts.first_episodes(1)  # copies would overstate every test and interval
        note = (
            f"the {copies} episodes are one episode repeated (the deterministic policy on a "
            f"task that starts alike each time), so it is analysed once ({len(rollouts)} "
            "transitions): pass --stochastic for different episodes"
        )
        print(f"jose analyze {name}: warning: {note}", file=sys.stderr)

    title_task = raw.removeprefix("JoSE-").removesuffix("-Muscles-v0")
    if from_run:
        title_task += f" ({acting.spec.label} policy)"
    try:
        if name == "contact":
            report = analysis.analyze_contact(
                model,
                rollouts,
                n_samples=args.samples,
                seed=args.mc_seed,
                progress=progress,
                title=f"{title_task}: prediction error by contact switch",
            )
        elif name == "calibration":
            report = analysis.analyze_calibration(
                model,
                rollouts,
                n_samples=args.samples,
                n_boot=args.bootstrap,
                seed=args.mc_seed,
                progress=progress,
                title=f"{title_task}: MC-dropout uncertainty against prediction error",
            )
        elif name == "episode":
            report = analysis.analyze_episode(
                model,
                rollouts,
                rank=rank,
                episode=args.episode,
                title=f"{title_task}: the manifold along episodes",
            )
        else:
            report = analysis.analyze_training(
                args.runs,
                rollouts,
                task=same_body_ids(raw),
                rank=rank,
                n_samples=args.samples,
                seed=args.mc_seed,
                progress=progress,
                title=f"{title_task}: epistemic uncertainty over training",
            )
    except ValueError as error:
        raise UsageError(str(error)) from error

    context: dict[str, Any] = {"task": raw}
    if name == "training":
        context["runs"] = [str(r) for r in args.runs]
    else:
        context["checkpoint"] = str(path)
        context["checkpoint task"] = metadata.get("task")
        context["checkpoint play seed"] = _play_seed(metadata)
    context["manifold rank"] = rank if rank is not None else model.rank
    described = rollouts.describe()
    context["rollouts"] = (
        f"{described['transitions']} transitions in {described['episodes']} episodes, "
        f"{described['policy']} policy, seed {described['seed']}, {described['dropped']} dropped"
    )
    if from_run:
        context["run"] = str(args.run_dir)
        mode = "stochastic" if args.stochastic else "deterministic"
        context["trained policy"] = f"{acting.description}, {mode}"
    context["fingertips"] = described["fingertips"]
    context["MC-dropout samples"] = args.samples
    if note:
        context["warning"] = note
    context["command"] = shlex.join(["jose", *argv])
    context["jose_gym"] = __version__
    paths = analysis.write_report(report, args.out, context)
    print(f"jose analyze {name} on {raw}: {_headline(name, report.numbers)}")
    for kind, written in paths.items():
        print(f"  {kind}: {written}")
    return 0


def _run_rollouts(
    args: argparse.Namespace,
    raw: str,
    steps: int | None,
    episodes: int | None,
    layout: Any,
    fingertips: list[str] | None,
) -> tuple[Any, Any]:
    """Rollouts of ``--run``'s agent (:mod:`jose_gym.analysis.trained`) and the policy that
    acted (closed)."""
    from jose_gym.analysis import trained

    try:
        acting = trained.load_run_policy(args.run_dir, raw, device=args.device)
    except ValueError as error:
        raise UsageError(f"--run: {error}") from error
    with acting:
        try:
            rollouts = trained.collect_run_rollouts(
                acting,
                steps=steps,
                episodes=episodes,
                seed=args.seed,
                stochastic=args.stochastic,
                layout=layout,
                fingertips=fingertips,
                progress=not args.no_progress,
            )
        except ValueError as error:
            raise UsageError(f"{acting.spec.env_id}: {error}") from error
    return rollouts, acting


def _headline(name: str, numbers: dict[str, Any]) -> str:
    from jose_gym.analysis.report import format_interval, format_number, mean_sem

    if name == "contact":
        g = numbers["groups"]
        return (
            f"e = {mean_sem(g['switch']['mean'], g['switch']['sem'])} with a switch "
            f"({g['switch']['count']}), {mean_sem(g['no_switch']['mean'], g['no_switch']['sem'])} "
            f"without ({g['no_switch']['count']})"
        )
    if name == "calibration":
        p = numbers["pearson_episodes"]
        ci = format_interval(p["low"], p["high"])
        return f"Pearson r = {p['r']:.3f} {ci} (episodes resampled)"
    if name == "episode":
        mv = numbers["movement"]
        return (
            f"step-to-step movement {mean_sem(mv['mean'], mv['sem'])}, Fréchet variance "
            f"{format_number(numbers['frechet_variance'])}"
        )
    first, last = numbers["runs"][0]["points"][0], numbers["runs"][0]["points"][-1]
    return (
        f"u {format_number(first['predictive']['mean'])} -> "
        f"{format_number(last['predictive']['mean'])}, subspace "
        f"{format_number(first['subspace']['mean'])} -> {format_number(last['subspace']['mean'])}"
        f" (steps {first['step']} -> {last['step']})"
    )
