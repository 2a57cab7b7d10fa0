"""Learning comparison: JoSEPi against its baselines, several seeds, one task, one budget.

A thin caller of ``jose sweep`` (:mod:`jose_gym.experiments.sweep`): it turns each
configuration and seed into a sweep trial, run on a local Ray ``--jobs`` at a time (or on a
cluster with ``--address``) into ``--root/<label>-s<seed>`` (this script's layout, which
``benchmarks/runs/`` keeps; ``jose sweep`` itself names them ``<task>/<label>-s<seed>``). A
finished run is skipped, an interrupted one resumed (``jose train --resume``) and a worker
that dies is retried from the run's last checkpoint, so the script can be rerun until the
matrix is complete. Then it writes ``--root/learning_curves.png`` (mean ± s.e.m. over seeds)
and ``--root/summary.md`` / ``.csv`` / ``.json`` (IQM with 95 % stratified-bootstrap CIs and
mean ± s.e.m. of the final evaluations) and prints the table; with ``--reference LABEL ...``
also ``--root/comparison.md`` / ``.json`` / ``.png`` (:mod:`jose_gym.experiments.comparison`:
final and area-under-curve scores, each reference's probability of improvement over each
other configuration, performance profiles). A run of part of the matrix (one new seed, say)
keeps a summary that also covers runs it was not given, and says so; ``--aggregate-only``
runs nothing and rewrites the summary for the cells and seeds it is given (``jose compare
ROOT --reference LABEL`` reads the same comparison off whatever has finished, without the
sweep's configurations). It needs the sweep's
requirements (``make test`` installs them; ``pip install --no-deps -r
requirements/sweep.txt``).

Configurations are ``label=algo[@TASK][:option=value,...]`` with ``jose train`` options, e.g.
``josepi-lr1e-3=josepi:dynamics-lr=1e-3`` (a product of algorithms and overrides is
``jose sweep``'s own command line); ``@TASK`` trains that configuration on another id than
``--task``, e.g. the raw twin of a latent id: ``raw=sac@JoSE-KeyTurnFixed-Muscles-v0``.

Small scale (2 cores; the figures in RESULTS.md):
    ``python benchmarks/learning_comparison.py --task HandReach --steps 20000 --seeds 0 1 2
    --configs sac=sac josepi=josepi --jobs 2 --root benchmarks/runs/handreach``

Paper scale (a 20-core machine; Reorient8, 1M steps, 5 seeds):
    ``python benchmarks/learning_comparison.py --task Reorient8 --steps 1000000
    --seeds 0 1 2 3 4 --configs sac=sac josepi=josepi sar=sar sdsar=sdsar --jobs 20
    --eval-freq 20000 --root runs/reorient8``
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path


def _parse_config(text: str) -> tuple[str, str, str | None, list[str]]:
    label, _, rest = text.partition("=")
    algo_task, _, options = rest.partition(":")
    algo, _, task = algo_task.partition("@")
    if not label or not algo:
        raise argparse.ArgumentTypeError(
            f"expected label=algo[@TASK][:opt=value,...], got {text!r}"
        )
    extra: list[str] = []
    for option in filter(None, options.split(",")):
        name, _, value = option.partition("=")
        extra += [f"--{name}"] + ([value] if value else [])
    return label, algo, task or None, extra


def trials(args: argparse.Namespace) -> list:
    """The sweep's trials: every (configuration, seed), seed-major, named ``<label>-s<seed>``."""
    from jose_gym.experiments.sweep import Trial

    common = ["--eval-freq", str(args.eval_freq), "--eval-episodes", str(args.eval_episodes)]
    common += ["--checkpoint-freq", str(args.eval_freq), *shlex.split(args.train_options)]
    return [
        Trial(
            name=f"{label}-s{seed}",
            task=task or args.task,
            algo=algo,
            seed=seed,
            steps=args.steps,
            label=label,
            options=(*common, *extra),
        )
        for seed in args.seeds  # seed-major: every configuration gets its first seed early
        for label, algo, task, extra in args.configs
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--task", default="HandReach")
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument(
        "--configs", type=_parse_config, nargs="+", default=[_parse_config("sac=sac")]
    )
    parser.add_argument("--eval-freq", type=int, default=2_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument(
        "--train-options",
        default="",
        help='jose train options of every configuration, e.g. "--hidden 256,256 --train-freq 4"',
    )
    parser.add_argument(
        "--reference",
        nargs="+",
        default=None,
        help="configuration labels: each one's probability of improvement over each other "
        "one (final and area-under-curve return and solved), into --root/comparison.*",
    )
    parser.add_argument(
        "--aggregate-only", action="store_true", help="aggregate the finished runs, run nothing"
    )
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--address", default=None, help="a Ray cluster (default: local)")
    parser.add_argument("--root", type=Path, default=Path("benchmarks/runs/handreach"))
    args = parser.parse_args(argv)

    from jose_gym.experiments.sweep import (
        SweepError,
        aggregate_sweep,
        kept_summary_message,
        run_sweep,
        validate_trials,
    )

    todo = trials(args)
    try:
        validate_trials(todo)
    except SweepError as error:
        parser.error(str(error))
    complete = True
    if not args.aggregate_only:
        complete = run_sweep(todo, args.root, address=args.address, jobs=args.jobs).complete
    title = f"{args.task}, {args.steps} steps"
    try:
        summary = aggregate_sweep(args.root, todo, title=title, replace=args.aggregate_only)
    except SweepError as error:
        print(error, file=sys.stderr)
        return 1
    print(summary.markdown)
    if summary.kept:  # so is the comparison of the whole matrix
        print(kept_summary_message(args.root, summary.kept, "this script"))
        return 0 if complete else 1
    print(f"plot: {args.root / 'learning_curves.png'}")
    if args.reference is not None:
        from jose_gym.experiments.comparison import compare_runs
        from jose_gym.experiments.results import load_run

        records = [
            load_run(args.root / row["name"]) for cell in summary.rows for row in cell["runs"]
        ]
        comparison = compare_runs(records, args.root, references=args.reference, title=title)
        print(comparison.markdown)
        print(f"plot: {args.root / 'comparison.png'}")
    return 0 if complete else 1


if __name__ == "__main__":
    sys.exit(main())
