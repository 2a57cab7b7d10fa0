"""``jose compare``: one or more reference variants against the others, over finished runs.

The statistics of :func:`~jose_gym.experiments.comparison.compare_runs` (rliable's IQM with
95 % stratified-bootstrap CIs of the final and area-under-curve return and fraction solved, each
reference's probability of improvement over every other label, performance profiles), on run
directories grouped by label, wherever they were trained: ``jose train``, ``jose sweep`` or
``benchmarks/learning_comparison.py``. A run that has not reached its planned steps is left
out, and named, so a folder with runs still going compares what has finished.

``--per-run`` prints one row per finished run instead (its four scores and the step it first
solved) and writes nothing: what may be read of an experiment whose test waits for its last
seeds.

Example:
    ``jose compare benchmarks/runs/manipulation/keyturn_fixed --reference josepi-det
    --labels josepi-det josepi-static raw``; ``jose compare
    benchmarks/runs/manipulation/keyturn_fixed --labels josepi-det --per-run``
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from jose_gym.cli._common import UsageError, load_checked_runs, positive_int

__all__ = ["add_parser", "run"]


def add_parser(commands: argparse._SubParsersAction) -> None:
    """Add ``jose compare`` to the ``jose`` subcommands."""
    parser = commands.add_parser(
        "compare",
        help="compare runs by label: IQM with CIs, probability of improvement, profiles",
        description=(
            "Read run directories (or folders holding them), keep the finished runs, group "
            "them by label, and write comparison.md / .json / .png: each label's IQM with its "
            "95 % stratified-bootstrap CI (final and area-under-curve return and fraction "
            "solved) and each reference's probability of improvement over every other label."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "runs", metavar="RUN", nargs="+", type=Path, help="run directories or folders holding them"
    )
    parser.add_argument(
        "--reference",
        nargs="+",
        default=(),
        metavar="LABEL",
        help="the labels whose probability of improvement over each other label is reported "
        "(required unless --per-run)",
    )
    parser.add_argument(
        "--per-run",
        action="store_true",
        help="print each finished run's scores and first solved step; no statistics, no files",
    )
    parser.add_argument(
        "--labels", nargs="+", default=None, metavar="LABEL", help="compare only these labels"
    )
    parser.add_argument(
        "--seeds", nargs="+", type=int, default=None, metavar="SEED", help="only these seeds"
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("."),
        help="folder for comparison.md / .json / .png; the current folder by default, so that a "
        "comparison of part of a folder's runs does not replace the folder's own",
    )
    parser.add_argument("--reps", type=positive_int, default=10_000, help="bootstrap resamples")
    parser.add_argument("--seed", type=int, default=0, help="seed of every bootstrap")
    parser.add_argument("--title", default=None)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """Run ``jose compare``; returns the exit code."""
    from jose_gym.experiments.comparison import compare_runs, per_run_markdown

    if not args.reference and not args.per_run:
        raise UsageError(
            "give --reference LABEL [LABEL ...] (the variants to test), or --per-run for the "
            "per-run table"
        )
    runs = load_checked_runs(args.runs)
    wanted = set(args.labels or ()) | set(args.reference)
    if args.labels is not None:
        missing = sorted(wanted - {r.label for r in runs})
        if missing:
            raise UsageError(
                f"no run is labelled {', '.join(map(repr, missing))}; labels found: "
                f"{', '.join(sorted({r.label for r in runs}))}"
            )
        runs = [r for r in runs if r.label in wanted]
    if args.seeds is not None:
        runs = [r for r in runs if r.seed in set(args.seeds)]
    finished = [r for r in runs if r.evaluated_to_its_end]
    unfinished = [r for r in runs if not r.evaluated_to_its_end]
    if unfinished:
        runs_word = "run" if len(unfinished) == 1 else "runs"
        print(f"left out {len(unfinished)} unfinished {runs_word} (steps evaluated / planned):")
        for r in unfinished:
            last = int(r.evaluations.timesteps.max()) if len(r.evaluations.timesteps) else 0
            print(f"  {r.path}: {last} / {r.total_timesteps}")
    order = {label: i for i, label in enumerate(args.labels or ())}
    finished.sort(key=lambda r: (order.get(r.label, len(order)), r.label, r.seed))
    if args.per_run:
        print(per_run_markdown(finished), end="")
        return 0
    try:
        comparison = compare_runs(
            finished,
            args.out,
            references=args.reference,
            reps=args.reps,
            seed=args.seed,
            title=args.title,
        )
    except ValueError as error:
        raise UsageError(str(error)) from error
    print(comparison.markdown)
    print("wrote " + ", ".join(str(path) for path in comparison.paths))
    return 0
