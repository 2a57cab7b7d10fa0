"""Argument types and errors shared by the ``jose`` subcommands."""

from __future__ import annotations

import argparse
import math

__all__ = [
    "UsageError",
    "add_play_shaping",
    "fraction",
    "hidden_sizes",
    "positive_float",
    "positive_int",
    "rank",
    "rank_or_task",
]


class UsageError(Exception):
    """A bad command line detected after parsing; reported with exit code 2."""


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0 or not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text}")
    return value


def fraction(low_closed: bool):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not (0 <= value < 1 if low_closed else 0 < value < 1):
            interval = "[0, 1)" if low_closed else "(0, 1)"
            raise argparse.ArgumentTypeError(f"must lie in {interval}, got {text}")
        return value

    return parse


def rank(text: str) -> int | None:
    if text.lower() == "full":
        return None
    return positive_int(text)


def hidden_sizes(text: str) -> tuple[int, ...]:
    try:
        sizes = tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated layer widths such as 400,300, got {text!r}"
        ) from None
    if not sizes or min(sizes) < 1:
        raise argparse.ArgumentTypeError(f"layer widths must be positive integers, got {text!r}")
    return sizes


def rank_or_task(text: str) -> int | str | None:
    """A rank, ``"full"`` (``None``) or ``"task"`` (the task's own default)."""
    return "task" if text.lower() == "task" else rank(text)


def add_play_shaping(parser: argparse.ArgumentParser) -> None:
    """``--branches`` and ``--max-speed``: how play is collected (``collect_play_data``), the
    same for ``jose play`` and ``jose pretrain``."""
    parser.add_argument(
        "--branches",
        type=positive_int,
        default=1,
        help=(
            "transitions per visited play state: the rest are further commands simulated "
            "from that state, which separate G(s) from f(s) (collect_play_data)"
        ),
    )
    parser.add_argument(
        "--max-speed",
        type=positive_float,
        default=None,
        help=(
            "drop play transitions whose next DoF speed exceeds this (silent MuJoCo blow-ups; "
            "the Reorient bodies need it, e.g. 50 rad/s)"
        ),
    )
