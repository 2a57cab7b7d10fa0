"""``jose plot``: learning curves of runs (mean ± s.e.m. over seeds) as PNG, and a table."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from jose_gym.cli._common import UsageError, load_checked_runs

__all__ = ["add_parser", "run"]


def add_parser(commands: argparse._SubParsersAction) -> None:
    """Add ``jose plot`` to the ``jose`` subcommands."""
    parser = commands.add_parser(
        "plot",
        help="plot learning curves of runs, mean ± s.e.m. over seeds, as PNG",
        description=(
            "Read run directories (or folders holding them), group the runs by label, and "
            "plot fraction solved and return against env steps (mean ± s.e.m. over seeds); "
            "print the final-evaluation table."
        ),
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("runs", metavar="RUN", nargs="+", type=Path, help="run directories")
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="PNG path (default: RUN/learning_curves.png for one run, else learning_curves.png)",
    )
    parser.add_argument("--title", default=None)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace, argv: Sequence[str]) -> int:
    """Run ``jose plot``; returns the exit code."""
    from jose_gym.experiments.plotting import plot_learning_curves
    from jose_gym.experiments.results import format_summary_table
    from jose_gym.experiments.run_directory import PLOT_FILE, is_run_directory

    runs = load_checked_runs(args.runs)
    single = len(args.runs) == 1 and is_run_directory(args.runs[0])
    out = args.out or (args.runs[0] / PLOT_FILE if single else Path(PLOT_FILE))
    try:
        path = plot_learning_curves(runs, out, title=args.title)
    except ValueError as error:
        raise UsageError(str(error)) from error
    print(format_summary_table(runs))
    print(f"\nplot: {path}")
    return 0
