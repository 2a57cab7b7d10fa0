"""The sweep's matrix: overrides, trials and their names, checked before anything runs.

An :class:`Override` is a named set of ``jose train`` options; overrides come in axes
(:func:`parse_overrides`, :func:`override_axis`) and :func:`expand_matrix` takes one override
of every axis for each task, algorithm and seed. Every :class:`Trial` knows its run directory
below the sweep's root (:func:`trial_name`) and its ``jose train`` command
(:meth:`Trial.argv`); :func:`jose_gym.cli.sweep.validate_trials` parses those commands as
``jose train`` would.

Example:
    >>> axes = parse_overrides(["rank=2,3"])
    >>> trials = expand_matrix(["MuscleFinger"], ["josepi"], [0], steps=900, axes=axes)
    >>> [trial.name for trial in trials]
    ['MuscleFinger/josepi-rank2-s0', 'MuscleFinger/josepi-rank3-s0']
"""

from __future__ import annotations

import itertools
import os
import re
import shlex
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = [
    "Override",
    "SweepError",
    "Trial",
    "expand_matrix",
    "override_axis",
    "parse_options",
    "parse_overrides",
    "trial_name",
]

_SWEEP_OPTIONS = {
    "--out": "the sweep names every run directory (ROOT/<task>/<label>-s<seed>)",
    "--resume": "the sweep resumes started trials itself",
    "--seed": "give seeds with --seeds",
    "--algo": "give algorithms with --algos",
    "--steps": "give the budget with --steps",
    "--label": "the sweep labels each trial by its algorithm and overrides",
    "--no-progress": "the sweep always passes it",
}
"""``jose train`` options the sweep sets itself, which overrides may not: option -> why."""

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]*")
_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]+")


class SweepError(ValueError):
    """A sweep that cannot run as given (bad matrix, option or run directory); one line."""


@dataclass(frozen=True)
class Override:
    """A named set of ``jose train`` options, one value of an override axis.

    Attributes:
        name: Its part of the trial names and labels (``rank9``; letters, digits, ``._+-``).
        options: ``jose train`` arguments (``("--rank", "9")``); empty: the baseline.
    """

    name: str
    options: tuple[str, ...] = ()


@dataclass(frozen=True)
class Trial:
    """One run of the sweep: a ``jose train`` run directory ``ROOT/name``.

    Attributes:
        name: The run directory below the sweep's root (:func:`trial_name`).
        task: Task name or id, as ``jose train`` takes it.
        algo: The algorithm.
        seed: The seed.
        steps: Env steps of training.
        label: The run's legend label, its cell in the table: algorithm and overrides.
        options: Further ``jose train`` arguments, in order (shared ones, then the
            overrides').
    """

    name: str
    task: str
    algo: str
    seed: int
    steps: int
    label: str
    options: tuple[str, ...] = ()

    def argv(self, run_dir: str | os.PathLike[str]) -> list[str]:
        """The ``jose`` arguments that start this trial in ``run_dir``."""
        return [
            "train",
            self.task,
            "--algo",
            self.algo,
            "--steps",
            str(self.steps),
            "--seed",
            str(self.seed),
            "--out",
            str(run_dir),
            "--label",
            self.label,
            "--no-progress",
            *self.options,
        ]


def parse_options(text: str) -> tuple[str, ...]:
    """``jose train`` arguments written as one string, split as a shell would.

    Example:
        >>> parse_options("--hidden 64,64 --freeze-dynamics")
        ('--hidden', '64,64', '--freeze-dynamics')
    """
    try:
        return tuple(shlex.split(text))
    except ValueError as error:
        raise SweepError(f"cannot split {text!r} into options: {error}") from None


def _check_name(name: str, what: str) -> str:
    if not _NAME.fullmatch(name):
        raise SweepError(
            f"{what} {name!r} is not a usable name: use letters, digits and . _ + - "
            "(starting with a letter or digit)"
        )
    return name


def override_axis(option: str, values: Sequence[str]) -> tuple[Override, ...]:
    """An axis over one ``jose train`` option, one override per value, each named by the
    option and its value (characters other than letters, digits and ``._+-`` become ``_``).

    Example:
        >>> [(o.name, o.options) for o in override_axis("rank", ["9", "12"])]
        [('rank9', ('--rank', '9')), ('rank12', ('--rank', '12'))]
    """
    option = option.lstrip("-")
    _check_name(option, "option")
    if not values or any(value == "" for value in values):
        raise SweepError(f"override axis {option!r} needs values: {option}=V1,V2,...")
    return tuple(
        Override(_UNSAFE.sub("_", f"{option}{value}"), (f"--{option}", value)) for value in values
    )


def parse_overrides(texts: Sequence[str]) -> list[tuple[Override, ...]]:
    """The override axes of ``jose sweep --override`` arguments.

    ``OPTION=V1,V2,...`` is an axis over one option (:func:`override_axis`); ``NAME:OPTIONS``
    is one named override with any ``jose train`` options, written as on a command line
    (``NAME:`` alone: no options, the baseline), and all named overrides together form one
    axis, placed where the first of them is. A text whose part before the first ``=`` holds
    a ``:`` is a named one.

    Example:
        >>> axes = parse_overrides(["base:", "wide:--hidden 256,256", "lr=1e-3,3e-4"])
        >>> [[o.name for o in axis] for axis in axes]
        [['base', 'wide'], ['lr1e-3', 'lr3e-4']]
    """
    axes: list[tuple[Override, ...] | list[Override]] = []
    named: list[Override] | None = None
    for text in texts:
        head = text.split("=", 1)[0]
        if ":" in head:
            name, _, options = text.partition(":")
            override = Override(_check_name(name, "override"), parse_options(options))
            if named is None:
                named = []
                axes.append(named)
            named.append(override)
        elif "=" in text:
            option, _, values = text.partition("=")
            axes.append(override_axis(option, values.split(",")))
        else:
            raise SweepError(
                f"override {text!r}: write OPTION=V1,V2 (an axis, e.g. rank=9,12,15) or "
                "NAME:OPTIONS (a named set, e.g. 'wide:--hidden 256,256')"
            )
    return [tuple(axis) for axis in axes]


def trial_name(task: str, label: str, seed: int) -> str:
    """The run directory of a trial below the sweep's root: ``<task>/<label>-s<seed>``
    (characters of the task other than letters, digits and ``._+-`` become ``_``).

    Example:
        >>> trial_name("JoSE-PenTwirl-v0", "josepi-rank9", 2)
        'JoSE-PenTwirl-v0/josepi-rank9-s2'
    """
    return f"{_UNSAFE.sub('_', task)}/{label}-s{seed}"


def expand_matrix(
    tasks: Sequence[str],
    algos: Sequence[str],
    seeds: Sequence[int],
    *,
    steps: int,
    axes: Sequence[Sequence[Override]] = (),
    options: Sequence[str] = (),
) -> list[Trial]:
    """Every trial of tasks x algorithms x (one override of each axis) x seeds.

    Seed-major: every cell gets its first seed before any gets its second, so an early look
    at a running sweep sees every cell.

    Args:
        tasks: Task names or ids.
        algos: Algorithms.
        seeds: Seeds.
        steps: Env steps of every trial.
        axes: Override axes (:func:`parse_overrides`).
        options: ``jose train`` options of every trial (before the overrides' own).

    Raises:
        SweepError: An empty list, a repeated entry, an override setting an option the sweep
            sets itself (``--seed``, ``--out`` ...), or two trials of the same name.
    """
    for what, values in (("tasks", tasks), ("algorithms", algos), ("seeds", seeds)):
        if not values:
            raise SweepError(f"a sweep needs at least one of its {what}")
        repeated = sorted({str(v) for v in values if list(values).count(v) > 1})
        if repeated:
            raise SweepError(f"{what} given twice: {', '.join(repeated)}")
    for axis in axes:
        if not axis:
            raise SweepError("an override axis needs at least one override")
        for override in axis:
            _check_sweep_options(override.options, f"override {override.name!r}")
    _check_sweep_options(options, "the shared options")
    trials = []
    for seed in seeds:
        for task in tasks:
            for algo in algos:
                for combination in itertools.product(*axes):
                    label = "-".join([algo, *(override.name for override in combination)])
                    extra = [token for override in combination for token in override.options]
                    trials.append(
                        Trial(
                            name=trial_name(task, label, int(seed)),
                            task=task,
                            algo=algo,
                            seed=int(seed),
                            steps=int(steps),
                            label=label,
                            options=(*options, *extra),
                        )
                    )
    names = [trial.name for trial in trials]
    twice = sorted({name for name in names if names.count(name) > 1})
    if twice:
        raise SweepError(f"two trials would share a run directory: {', '.join(twice[:3])}")
    return trials


def _check_sweep_options(options: Sequence[str], where: str) -> None:
    for token in options:
        name = token.split("=", 1)[0]
        if name in _SWEEP_OPTIONS:
            raise SweepError(f"{where} sets {name}: {_SWEEP_OPTIONS[name]}")
