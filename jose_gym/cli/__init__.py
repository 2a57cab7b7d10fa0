"""The ``jose`` command: pretrain a manifold, train agents, evaluate and compare them.

| command | what it does |
|---|---|
| ``jose play TASK`` | record muscle play (transitions for the dynamics model, SAR, SD-SAR) |
| ``jose pretrain TASK`` | fit the control-affine dynamics on play and save a checkpoint |
| ``jose train TASK --algo A`` | train JoSEPi, SAC, SAR or SD-SAR into a run directory |
| ``jose sweep TASK... --algos A...`` | a matrix of ``jose train`` runs on Ray, aggregated |
| ``jose eval RUN`` | fraction solved of a run's deterministic policy |
| ``jose plot RUN...`` | learning curves (mean ± s.e.m. over seeds) as PNG, and a table |
| ``jose compare RUN... --reference L`` | IQM with CIs, probability of improvement, profiles |
| ``jose analyze NAME TASK`` | analyses of a dynamics model on rollouts (paper appendix G) |
| ``jose check TASK`` or ``--env M:C`` | a manifold against the simulator at held-out states |
| ``jose video RUN`` or ``TASK`` | episodes of a run or of random latents as MP4 or GIF |

Example:
    >>> main(["train", "NoSuchTask", "--algo", "sac"])
    2
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from jose_gym.cli import (
    analyze,
    check,
    compare,
    evaluate,
    play,
    plot,
    pretrain,
    sweep,
    train,
    video,
)
from jose_gym.cli._common import JoseArgumentParser, UsageError
from jose_gym.dynamics.fit_report import baseline_nll, whitened_spectrum

__all__ = ["baseline_nll", "build_parser", "main", "whitened_spectrum"]


def build_parser() -> argparse.ArgumentParser:
    """The ``jose`` argument parser with every subcommand (each a
    :class:`~jose_gym.cli._common.JoseArgumentParser`: whole option names, errors naming the
    nearest valid option, verb or choice)."""
    parser = JoseArgumentParser(
        prog="jose", description="Joint-Space Empowerment (JoSE) tools for MuJoCo bodies."
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in (play, pretrain, train, sweep, evaluate, plot, compare, analyze, check, video):
        module.add_parser(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``jose`` command line; returns the exit code.

    Args:
        argv: Arguments without the program name; ``None`` reads ``sys.argv[1:]``.

    Returns:
        0 on success, 2 for a bad command line (unknown task, algorithm or run directory, bad
        option value) or a file it names that cannot be used (a run directory's or a
        checkpoint's file missing, damaged or another run's: one line on stderr names it),
        130 when interrupted.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:  # argparse exits on --help (0) and on errors (2)
        return int(exit_.code or 0)
    try:
        return args.run(args, argv)
    except UsageError as error:
        print(f"jose {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"jose {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
