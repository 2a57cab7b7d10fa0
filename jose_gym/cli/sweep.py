"""``jose sweep``: tasks x algorithms x overrides x seeds of ``jose train`` runs on Ray.

Every trial is a ``jose train`` run directory ``ROOT/<task>/<algo>[-<override>...]-s<seed>``;
running the same command again skips the finished trials, resumes the started ones and
retries none that finished, so it completes an interrupted sweep. At the end the finished
trials are aggregated into ``ROOT/summary.md`` (and ``.csv``, ``.json``: IQM with 95 %
stratified-bootstrap CIs and mean ± s.e.m. of the final evaluations, per cell) and
``ROOT/learning_curves.png``. :mod:`jose_gym.experiments.sweep` explains the matrix, the
names, the retries and the cluster set-up.

Example:
    From a shell: ``jose sweep MuscleFinger --algos sac josepi --seeds 0 1 2 --steps 5000
    --override rank=2,3 --common "--learning-starts 1000" --root runs/finger --jobs 2`` runs
    2 x 2 x 3 = 12 trials (the rank override applies to JoSEPi; SAC ignores it), two at a
    time on a local Ray; ``--address auto`` runs them on the Ray cluster of this node instead
    (``--root`` then on a filesystem every node shares). ``--dry-run`` lists the trials and
    what each run directory holds; ``--aggregate-only`` writes the table and figure of what
    has finished.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import io
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from jose_gym.cli._common import JoseArgumentParser, UsageError, positive_float, positive_int
from jose_gym.experiments.algorithms import ALGORITHMS

if TYPE_CHECKING:
    from jose_gym.experiments.sweep import Trial

__all__ = ["add_parser", "run", "validate_trials"]


def add_parser(commands: argparse._SubParsersAction) -> None:
    """Add ``jose sweep`` to the ``jose`` subcommands."""
    from jose_gym.experiments.sweep import DEFAULT_REPS

    parser = commands.add_parser(
        "sweep",
        help="run tasks x algorithms x overrides x seeds of jose train on Ray, then aggregate",
        description=(
            "Run every trial of tasks x algorithms x overrides x seeds as a jose train run "
            "directory ROOT/<task>/<algo>[-<override>...]-s<seed>, on a local Ray (--jobs "
            "trials at once) or a Ray cluster (--address). A trial whose worker dies is "
            "retried from its last checkpoint; rerunning the command skips finished trials "
            "and resumes started ones. Then the finished trials are aggregated into "
            "ROOT/summary.md, .csv, .json (IQM with 95% stratified-bootstrap CI, rliable, and "
            "mean ± s.e.m. of the final evaluations) and ROOT/learning_curves.png. On a "
            "cluster ROOT must be a shared filesystem path, the same on every node."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("tasks", metavar="TASK", nargs="+", help="task names or ids")
    parser.add_argument(
        "--algos",
        nargs="+",
        choices=list(ALGORITHMS),
        default=["josepi"],
        metavar="ALGO",
        help=f"algorithms: {', '.join(ALGORITHMS)}",
    )
    parser.add_argument(
        "--seeds", nargs="+", type=int, default=[0], metavar="SEED", help="seeds of every cell"
    )
    parser.add_argument("--steps", type=positive_int, default=20_000, help="env steps per trial")
    parser.add_argument(
        "--override",
        action="append",
        default=argparse.SUPPRESS,
        metavar="SPEC",
        dest="overrides",
        help="an override axis: OPTION=V1,V2,... (e.g. rank=9,12,15: one override per value, "
        "named rank9 ...), or a named set of jose train options NAME:OPTIONS (e.g. "
        "'wide:--hidden 256,256'; all named ones form one axis; 'NAME:' alone is the "
        "baseline); repeat for more axes",
    )
    parser.add_argument(
        "--common",
        action="append",
        default=argparse.SUPPRESS,
        metavar="OPTIONS",
        help='jose train options for every trial, as one string (e.g. "--learning-starts '
        '1000 --batch-size 64"; a single flag: --common=--freeze-dynamics)',
    )
    unset = argparse.SUPPRESS  # not passed: jose train's own default
    parser.add_argument(
        "--eval-freq",
        type=int,
        default=unset,
        help="env steps between evaluations (unset: jose train's)",
    )
    parser.add_argument(
        "--eval-episodes", type=positive_int, default=unset, help="(unset: jose train's)"
    )
    parser.add_argument(
        "--checkpoint-freq",
        type=positive_int,
        default=unset,
        help="env steps between checkpoints, at most what a retried trial loses (unset: jose "
        "train's)",
    )
    parser.add_argument("--root", type=Path, default=Path("runs/sweep"), help="the sweep's folder")
    parser.add_argument(
        "--jobs",
        type=positive_int,
        default=unset,
        help="local: trials at once (default: the CPU count); cluster: most trials in flight",
    )
    parser.add_argument(
        "--address",
        default=unset,
        help="a Ray cluster: auto (this node's cluster) or ray://HEAD:10001 (default: start "
        "a local Ray)",
    )
    parser.add_argument(
        "--retries",
        type=int,
        default=3,
        help="retries of a trial whose worker died or whose jose train crashed",
    )
    parser.add_argument(
        "--cpus-per-trial",
        type=positive_float,
        default=1.0,
        help="CPUs Ray reserves for a trial (about N for --common='--n-envs N')",
    )
    parser.add_argument(
        "--reps", type=positive_int, default=DEFAULT_REPS, help="bootstrap resamples"
    )
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="list the trials and what each run directory holds; run nothing",
    )
    parser.add_argument(
        "--aggregate-only", action="store_true", help="only aggregate what has finished"
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.set_defaults(run=run)


def validate_trials(trials: Sequence[Trial]) -> None:
    """Check every trial's ``jose train`` command before anything runs: the task is known,
    the algorithm and every option exist and parse, as ``jose train`` parses them.

    Args:
        trials: The sweep's trials (:func:`~jose_gym.experiments.sweep.expand_matrix`).

    Raises:
        SweepError: One line naming the first bad task, algorithm or option (with the
            nearest valid name where there is one) and the trial it is in.

    Example:
        >>> from jose_gym.experiments.sweep import expand_matrix
        >>> validate_trials(expand_matrix(["MuscleFinger"], ["sac"], [0], steps=900))
        >>> typo = expand_matrix(["MuscleFingr"], ["sac"], [0], steps=900)
        >>> validate_trials(typo)  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        jose_gym.experiments.sweep.matrix.SweepError: unknown task 'MuscleFingr'...
    """
    from jose_gym.cli import train as train_cli
    from jose_gym.envs.registration import UnknownTaskError, resolve_task
    from jose_gym.experiments.sweep import SweepError

    parser = JoseArgumentParser(prog="jose")
    commands = parser.add_subparsers(dest="command", required=True)
    train_cli.add_parser(commands)
    for task in dict.fromkeys(trial.task for trial in trials):
        try:
            resolve_task(task)
        except UnknownTaskError as error:
            raise SweepError(" ".join(str(error).split())) from None
    seen: set[tuple[str, ...]] = set()
    for trial in trials:
        key = (trial.task, trial.algo, *trial.options)
        if key in seen:
            continue
        seen.add(key)
        stderr = io.StringIO()
        try:
            with contextlib.redirect_stderr(stderr):
                parser.parse_args(trial.argv("RUN"))
        except SystemExit:
            lines = [line for line in stderr.getvalue().splitlines() if line.strip()]
            why = lines[-1] if lines else "its options do not parse"
            raise SweepError(f"trial {trial.name}: {why}") from None


def _trials(args: argparse.Namespace) -> list:
    from jose_gym.experiments.sweep import (
        expand_matrix,
        parse_options,
        parse_overrides,
    )

    common: list[str] = []
    for option, value in (
        ("--eval-freq", getattr(args, "eval_freq", None)),
        ("--eval-episodes", getattr(args, "eval_episodes", None)),
        ("--checkpoint-freq", getattr(args, "checkpoint_freq", None)),
    ):
        if value is not None:
            common += [option, str(value)]
    for text in getattr(args, "common", []):
        common += parse_options(text)
    trials = expand_matrix(
        args.tasks,
        args.algos,
        args.seeds,
        steps=args.steps,
        axes=parse_overrides(getattr(args, "overrides", [])),
        options=common,
    )
    validate_trials(trials)
    return trials


def run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """Run ``jose sweep``; returns the exit code (1 when a trial failed)."""
    from jose_gym.experiments.sweep import (
        SweepError,
        aggregate_sweep,
        kept_summary_message,
        run_sweep,
        trial_status,
    )

    if args.retries < 0:
        raise UsageError(f"--retries must be >= 0, got {args.retries}")
    try:
        trials = _trials(args)
    except SweepError as error:
        raise UsageError(str(error)) from error
    root = args.root.resolve()
    if args.dry_run:
        for trial in trials:
            try:
                status = trial_status(root / trial.name, trial)
            except SweepError as error:
                status = f"error: {error}"
            print(f"{trial.name}  [{status}]  jose {shlex.join(trial.argv(root / trial.name))}")
        print(f"{len(trials)} trials in {root}")
        return 0
    code = 0
    if not args.aggregate_only:
        if importlib.util.find_spec("ray") is None:
            raise UsageError(
                "jose sweep runs its trials on Ray, which is not installed: pip install "
                "'jose_gym[sweep]' (or pip install --no-deps -r requirements/sweep.txt)"
            )
        try:
            report = run_sweep(
                trials,
                root,
                address=getattr(args, "address", None),
                jobs=getattr(args, "jobs", None),
                retries=args.retries,
                cpus_per_trial=args.cpus_per_trial,
                progress=not args.no_progress,
            )
        except SweepError as error:
            raise UsageError(str(error)) from error
        counts = {status: 0 for status in ("finished", "skipped", "failed", "interrupted")}
        for outcome in report.outcomes:
            counts[outcome.status] += 1
        left = f", {counts['interrupted']} not done" if report.interrupted else ""
        print(
            f"{len(trials)} trials: {counts['finished']} trained now, {counts['skipped']} "
            f"finished before, {counts['failed']} failed{left}; {report.retries} retries; "
            f"{report.seconds / 60:.1f} min"
        )
        for outcome in report.failed:
            print(f"failed: {outcome.name}: {outcome.message}", file=sys.stderr)
        if report.interrupted:
            print("interrupted: run the same command again to continue", file=sys.stderr)
            return 130
        code = 0 if report.complete else 1
    try:
        summary = aggregate_sweep(root, trials, reps=args.reps, replace=args.aggregate_only)
    except SweepError as error:
        print(f"jose sweep: {error}", file=sys.stderr)
        return code or 1
    print(summary.markdown)
    if summary.kept:
        print(kept_summary_message(root, summary.kept, "jose sweep"))
    else:
        print("written: " + ", ".join(str(path) for path in summary.paths))
    return code
