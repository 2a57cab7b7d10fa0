"""Argument types, the argument parser, errors and the checked loading of runs shared by the
``jose`` subcommands."""

from __future__ import annotations

import argparse
import contextlib
import copy
import difflib
import math
import os
import sys
from collections.abc import Iterator, Sequence
from typing import TYPE_CHECKING, Any, NoReturn

if TYPE_CHECKING:
    from jose_gym.experiments.results import RunRecord

__all__ = [
    "JoseArgumentParser",
    "UsageError",
    "add_play_shaping",
    "fraction",
    "hidden_sizes",
    "load_checked_runs",
    "positive_float",
    "positive_int",
    "rank",
    "rank_or_task",
    "thread_count",
]


class UsageError(Exception):
    """A bad command line detected after parsing; reported with exit code 2."""


class _LenientError(Exception):
    """An argparse error met in :meth:`JoseArgumentParser.parse_args`' first pass."""


_HINT_CUTOFF = 0.6


def _nearest(word: str, candidates: Sequence[str]) -> str:
    """`` (did you mean 'X'?)`` for the candidate nearest ``word``, or nothing."""
    close = difflib.get_close_matches(word, list(candidates), n=1, cutoff=_HINT_CUTOFF)
    return f" (did you mean {close[0]!r}?)" if close else ""


class JoseArgumentParser(argparse.ArgumentParser):
    """The ``jose`` argument parser: whole option names only, and errors that name the nearest
    valid one.

    argparse takes a unique prefix of an option (``--step`` for ``--steps``), so a prefix
    that a later option makes ambiguous would break a working command line; this parser takes
    whole names only (``allow_abbrev=False``). An unknown option, verb or choice value is an
    error (exit code 2) of the verb that got it, naming the nearest valid one:
    ``jose train: error: unrecognized argument '--stpes' (did you mean '--steps'?)``. The
    verbs' parsers are of this class too (``add_subparsers`` makes them of the parent's class).

    Example:
        >>> parser = JoseArgumentParser(prog="jose train")
        >>> _ = parser.add_argument("--steps", type=int)
        >>> parser.unrecognized(["--stpes", "300"])
        "unrecognized argument '--stpes' (did you mean '--steps'?)"
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    _lenient = False  # set during parse_args' first pass (below)

    def parse_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: argparse.Namespace | None = None
    ) -> argparse.Namespace:
        """Parse ``args``; an unrecognized one exits (2) with an error of the verb it was
        given to (:meth:`unrecognized`).

        A first pass ignores missing required options, so that a typo is the error reported
        even when it made a required option look missing (``--outt`` for ``--out``: argparse
        would report ``--out`` missing, and leave the typo unsaid).
        """
        args = sys.argv[1:] if args is None else list(args)
        extras = parsed = None
        with self._lenient_pass():
            try:
                parsed, extras = self.parse_known_args(args, copy.copy(namespace))
            except _LenientError:  # another error: the strict pass reports it
                pass
        if not extras:
            parsed, extras = self.parse_known_args(args, namespace)
        if extras:
            verb = self._verb_parser(parsed)
            verb.error(verb.unrecognized(extras))
        return parsed

    def _parsers(self) -> Iterator[JoseArgumentParser]:
        """This parser and every verb's below it."""
        yield self
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction):
                for parser in dict.fromkeys(action.choices.values()):
                    if isinstance(parser, JoseArgumentParser):
                        yield from parser._parsers()

    @contextlib.contextmanager
    def _lenient_pass(self) -> Iterator[None]:
        parsers = list(self._parsers())
        required = [a for p in parsers for a in p._actions if a.required and a.option_strings]
        for parser in parsers:
            parser._lenient = True
        for action in required:
            action.required = False
        try:
            yield
        finally:
            for action in required:
                action.required = True
            for parser in parsers:
                parser._lenient = False

    def error(self, message: str) -> NoReturn:
        """argparse's error (usage, message, exit 2); in the lenient pass, only raised."""
        if self._lenient:
            raise _LenientError(message)
        super().error(message)

    def _verb_parser(self, namespace: argparse.Namespace) -> JoseArgumentParser:
        """The (sub)parser of the innermost verb the command line chose."""
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction):
                chosen = getattr(namespace, action.dest, None) if action.dest else None
                parser = action.choices.get(chosen) if isinstance(chosen, str) else None
                if isinstance(parser, JoseArgumentParser):
                    return parser._verb_parser(namespace)
        return self

    def option_names(self) -> list[str]:
        """Every option string of this parser (``--steps``, ``-h`` ...)."""
        return sorted(self._option_string_actions)

    def unrecognized(self, extras: Sequence[str]) -> str:
        """The message for ``extras``, the arguments no action took: each unknown option (or,
        when there is none, each extra value) with the nearest option of this parser."""
        options = [extra for extra in extras if extra.startswith("-") and len(extra) > 1]
        named = [
            f"{name!r}{_nearest(name, self.option_names())}"
            for name in dict.fromkeys(option.split("=", 1)[0] for option in options)
        ]
        tail = ""
        if not named:
            named, tail = [repr(extra) for extra in extras], " (this command takes no more values)"
        return f"unrecognized argument{'s' if len(named) > 1 else ''} {', '.join(named)}{tail}"

    def _check_value(self, action: argparse.Action, value: Any) -> None:
        """argparse's choice check, with the nearest valid choice in the message."""
        choices = action.choices
        if choices is not None and value not in choices:
            names = [str(choice) for choice in choices]
            raise argparse.ArgumentError(
                action,
                f"invalid choice: {value!r}{_nearest(str(value), names)} (choose from "
                f"{', '.join(map(repr, names))})",
            )


def _int_at_least(text: str, low: int, what: str) -> int:
    """``text`` as an integer ``>= low``; ``what`` names the kind in the errors."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"must be {what}, got {value}")
    return value


def positive_int(text: str) -> int:
    return _int_at_least(text, 1, "a positive integer")


def non_negative_int(text: str) -> int:
    """An index such as ``--episode``: 0, 1, 2 ..."""
    return _int_at_least(text, 0, "an integer >= 0")


def thread_count(text: str) -> int:
    """``--threads``: 1 to this machine's CPU cores (``torch.set_num_threads(100000)``
    crashed the process with a segfault in torch's thread pool, in every verb that had the
    option)."""
    value = positive_int(text)
    cores = os.cpu_count() or 1
    if value > cores:
        raise argparse.ArgumentTypeError(
            f"must be at most {cores}, the CPU cores of this machine, got {value}"
        )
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
    """A rank, ``"full"`` (``None``), ``"task"`` (the task's own default) or ``"auto"`` (the
    latent env's ``rank="auto"``: ``k`` chosen from the manifold's own spectrum)."""
    lowered = text.lower()
    return lowered if lowered in ("task", "auto") else rank(text)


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


def load_checked_runs(paths: Sequence[os.PathLike[str]]) -> list[RunRecord]:
    """The runs under ``paths`` (:func:`~jose_gym.experiments.results.find_runs`), each CSV
    checked against what its last checkpoint recorded (``jose plot`` and ``jose compare``).

    Raises:
        UsageError: A path holds no run, or a run's logs were cut or replaced (it names which).
    """
    from jose_gym.experiments.results import find_runs
    from jose_gym.experiments.run_directory import RunDirectoryError, verify_logs

    try:
        runs = find_runs(paths)
        for record in runs:  # each CSV as its last checkpoint recorded it, and appended to
            verify_logs(record.path)
    except RunDirectoryError as error:
        raise UsageError(str(error)) from error
    return runs
