"""Sweeps: a matrix of ``jose train`` runs on Ray, resumed after failures, then aggregated.

A sweep is tasks x algorithms x overrides x seeds. An :class:`Override` is a named set of
``jose train`` options; overrides come in axes (``rank=9,12,15`` is one axis of three), and
the matrix takes one override of every axis (:func:`expand_matrix`). Every :class:`Trial` is
an ordinary ``jose train`` run directory, ``ROOT/<task>/<algo>[-<override>...]-s<seed>``
(:func:`trial_name`): the name depends on the trial alone, so a sweep grown by a seed, an
algorithm or an override keeps the runs it already has. Running the same sweep again
completes it: a finished trial is skipped, a started one continues with ``jose train
--resume``, one killed before its first checkpoint starts again (``jose train`` replaces it),
and a run directory holding a run of other settings stops that trial with a message
(:func:`trial_status`).

Why Ray core tasks, not Ray Tune: a trial here is already a resumable, checkpointed,
self-describing run directory (:mod:`~jose_gym.experiments.run`), and ``jose train --resume``
continues it exactly, byte for byte. Tune would add its own trial folders, checkpoint
objects, result logging and syncing beside ours: two checkpoint formats for one run, and
Tune's resume beside ``jose train``'s (its search algorithms and schedulers are nothing a
grid of seeds needs; it would also pull in ``ray[tune]``'s pandas, pyarrow and tensorboardX
stack). With core tasks, Ray does only what it is good at here: it places one task per trial
on a free CPU anywhere in the cluster and retries a task whose worker died
(``max_retries``); the task runs ``jose train`` in a subprocess, so a retry resumes from the
run's last checkpoint, not from zero. The dependency is plain ``ray``.

How a trial runs (:func:`run_sweep`): one Ray task per trial (``num_cpus=cpus_per_trial``,
``max_retries=retries``, retried on worker death and on a ``jose train`` that crashed or was
killed; exit code 2, a bad setting, is not retried). The task takes a lock beside the run
directory (``.<name>.lock``, held by the ``jose train`` process too), so that a retry never
trains beside a previous attempt still alive, and the subprocess dies with its worker
(Linux: ``PR_SET_PDEATHSIG``). Its output goes to ``<run>.log`` beside the run directory,
each attempt headed by a line naming it. A progress bar shows trials done/total, failures
and retries; every finish, failure and retry gets a line.

Local or cluster: by default a local Ray with ``jobs`` CPUs runs ``jobs`` trials at once
(without its dashboard). ``address="auto"`` (on a node of a running cluster) or
``"ray://HEAD:10001"`` (Ray Client) runs the trials on a cluster instead; ``jobs`` then caps
the trials in flight. The tasks read and write the run directories themselves, so on a
cluster ``root`` must be a shared filesystem path (NFS and the like) mounted at the same path
on every node and on the machine that aggregates; every node needs the same jose_gym and
dependencies installed. Paths in the options (``--dynamics``, ``--play``) are read where the
trial runs: give absolute paths on that shared filesystem.

Results (:func:`aggregate_sweep`): the finished trials' final evaluations, per cell (the seeds
of one task and label), as IQM with 95 % stratified-bootstrap confidence intervals from
rliable (:mod:`~jose_gym.experiments.statistics`) beside mean ± s.e.m., in
``ROOT/summary.md``, ``summary.csv`` and ``summary.json``, and learning curves per cell in
``ROOT/learning_curves.png``.

Example:
    >>> axes = parse_overrides(["lr=3e-4,1e-3"])
    >>> trials = expand_matrix(["MuscleFinger"], ["sac"], [0, 1], steps=300, axes=axes)
    >>> [trial.name for trial in trials]  # doctest: +NORMALIZE_WHITESPACE
    ['MuscleFinger/sac-lr3e-4-s0', 'MuscleFinger/sac-lr1e-3-s0',
     'MuscleFinger/sac-lr3e-4-s1', 'MuscleFinger/sac-lr1e-3-s1']
    >>> trials[1].argv("runs/sweep/MuscleFinger/sac-lr1e-3-s0")  # doctest: +NORMALIZE_WHITESPACE
    ['train', 'MuscleFinger', '--algo', 'sac', '--steps', '300', '--seed', '0', '--out',
     'runs/sweep/MuscleFinger/sac-lr1e-3-s0', '--label', 'sac-lr1e-3', '--no-progress',
     '--lr', '1e-3']
    >>> import tempfile
    >>> trial_status(Path(tempfile.mkdtemp()) / trials[0].name, trials[0])
    'new'
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import itertools
import json
import logging
import math
import os
import re
import shlex
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TextIO

from jose_gym.atomic import atomic_write
from jose_gym.experiments.run_directory import (
    CHECKPOINT_DIR,
    EVALUATION_COLUMNS,
    EVALUATIONS_FILE,
    MANIFEST_FILE,
    OLD_CHECKPOINT_DIR,
    PLOT_FILE,
    RUN_FILE,
    csv_text,
    read_csv,
)

__all__ = [
    "CSV_COLUMNS",
    "DEFAULT_REPS",
    "FINISHED",
    "NEW",
    "RESTART",
    "RESUME",
    "SUMMARY_FILES",
    "Override",
    "SweepError",
    "SweepReport",
    "SweepSummary",
    "Trial",
    "TrialOutcome",
    "aggregate_sweep",
    "check_ray_address",
    "expand_matrix",
    "override_axis",
    "parse_options",
    "parse_overrides",
    "run_sweep",
    "trial_name",
    "trial_status",
    "validate_trials",
]

NEW, RESTART, RESUME, FINISHED = "new", "restart", "resume", "finished"
"""What a trial's run directory holds (:func:`trial_status`): nothing yet; a run that stopped
before its first checkpoint (started again, replaced); a run to continue with ``--resume``;
a finished run (skipped)."""
Status = Literal["new", "restart", "resume", "finished"]

SUMMARY_FILES = ("summary.md", "summary.csv", "summary.json", PLOT_FILE)
"""What :func:`aggregate_sweep` writes into the sweep's root."""
DEFAULT_REPS = 10_000
"""Bootstrap resamples of the confidence intervals."""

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
_NOT_COMPARED = frozenset({"--out", "--no-progress", "--threads", "--resume"})
"""Options that do not change a run (left out when a run directory's command is compared)."""
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]*")
_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]+")
_LOCK_POLL_S = 0.5
_WAIT_S = 0.5
_CHILD = (
    "import ctypes, os, sys\n"
    "if sys.platform.startswith('linux'):\n"
    "    ctypes.CDLL(None).prctl(1, 9)  # PR_SET_PDEATHSIG, SIGKILL: die with the Ray worker\n"
    "if os.getppid() != int(sys.argv[1]):\n"
    "    sys.exit(137)  # the worker died before that took effect\n"
    "from jose_gym.cli import main\n"
    "sys.exit(main(sys.argv[2:]))\n"
)
"""The trial's subprocess: ``python -c _CHILD WORKER_PID ARGV...`` runs ``jose ARGV``."""


class SweepError(ValueError):
    """A sweep that cannot run as given (bad matrix, option or run directory); one line."""


class _TrialCrashed(RuntimeError):
    """``jose train`` crashed or was killed: the Ray task fails and Ray retries it."""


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


@dataclass(frozen=True)
class TrialOutcome:
    """How a trial ended in :func:`run_sweep`.

    Attributes:
        name: The trial's name.
        status: ``"finished"`` (trained now), ``"skipped"`` (finished before),
            ``"failed"``, or ``"interrupted"`` (the sweep was, before it ended).
        attempts: Attempts this sweep made (Ray retries included).
        seconds: Wall time of the last attempt.
        message: Why it failed (one line), else empty.
        host: The node of the last attempt.
    """

    name: str
    status: Literal["finished", "skipped", "failed", "interrupted"]
    attempts: int = 1
    seconds: float = 0.0
    message: str = ""
    host: str = ""


@dataclass
class SweepReport:
    """What :func:`run_sweep` did.

    Attributes:
        outcomes: One per trial, in the order the trials were given.
        retries: Attempts beyond the first, over all trials.
        interrupted: The sweep was interrupted (Ctrl-C); rerun it to continue.
        seconds: Wall time of the sweep.
    """

    outcomes: list[TrialOutcome] = field(default_factory=list)
    retries: int = 0
    interrupted: bool = False
    seconds: float = 0.0

    @property
    def failed(self) -> list[TrialOutcome]:
        """The trials that failed."""
        return [outcome for outcome in self.outcomes if outcome.status == "failed"]

    @property
    def complete(self) -> bool:
        """Every trial finished (now or before)."""
        return not self.interrupted and len(self.failed) == 0


# --------------------------------------------------------------------------- the matrix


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


def validate_trials(trials: Sequence[Trial]) -> None:
    """Check every trial's ``jose train`` command before anything runs: the task is known,
    the algorithm and every option exist and parse.

    Raises:
        SweepError: One line naming the first bad task, algorithm or option (with the
            nearest valid name where there is one) and the trial it is in.
    """
    from jose_gym.cli import train as train_cli
    from jose_gym.cli._common import JoseArgumentParser
    from jose_gym.envs.registration import UnknownTaskError, resolve_task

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
        argv = tuple(trial.argv("RUN"))
        key = (trial.task, trial.algo, *trial.options)
        if key in seen:
            continue
        seen.add(key)
        stderr = io.StringIO()
        try:
            with contextlib.redirect_stderr(stderr):
                parser.parse_args(list(argv))
        except SystemExit:
            lines = [line for line in stderr.getvalue().splitlines() if line.strip()]
            why = lines[-1] if lines else "its options do not parse"
            raise SweepError(f"trial {trial.name}: {why}") from None


# --------------------------------------------------------------------------- run directories


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise SweepError(f"cannot read {path}: {error}") from None
    if not isinstance(data, dict):
        raise SweepError(f"{path} is not a JSON object; it is damaged")
    return data


def _settings(argv: Sequence[str]) -> list[tuple[str, ...]]:
    """A command's arguments as sorted groups (an option and its values), the positionals
    first; options that do not change a run are left out."""
    groups: list[list[str]] = [[]]
    for token in argv:
        if token.startswith("--"):
            name, equals, value = token.partition("=")
            groups.append([name, value] if equals else [name])
        else:
            groups[-1].append(token)
    head, rest = groups[0], groups[1:]
    kept = sorted(tuple(group) for group in rest if group[0] not in _NOT_COMPARED)
    return [tuple(head), *kept]


def _check_same_settings(run_dir: Path, meta: dict[str, Any], trial: Trial) -> None:
    """Stop a trial whose run directory holds a run of other settings."""
    command = meta.get("command")
    if isinstance(command, str) and command:
        theirs = _settings(shlex.split(command)[1:])
        ours = _settings(trial.argv(run_dir))
        if theirs != ours:
            only_theirs = [" ".join(g) for g in theirs if g not in ours]
            only_ours = [" ".join(g) for g in ours if g not in theirs]
            raise SweepError(
                f"{run_dir} holds a run of other settings ({', '.join(only_theirs) or '-'} "
                f"where this sweep gives {', '.join(only_ours) or '-'}): use another --root, "
                "or delete that run directory to train it again"
            )
        return
    recorded = (meta.get("task"), meta.get("algo"), meta.get("seed"), meta.get("total_timesteps"))
    if recorded != (trial.task, trial.algo, trial.seed, trial.steps):
        raise SweepError(
            f"{run_dir} holds a run of other settings (task, algo, seed, steps {recorded}); "
            "use another --root, or delete that run directory to train it again"
        )


def _last_evaluation_step(run_dir: Path) -> int:
    steps = read_csv(run_dir / EVALUATIONS_FILE, EVALUATION_COLUMNS[:1])[0]
    return int(steps.max()) if len(steps) else -1


def trial_status(run_dir: str | os.PathLike[str], trial: Trial | None = None) -> Status:
    """What a trial's run directory holds, from its files alone (no torch, nothing loaded).

    - ``"new"``: no ``run.json`` (``jose train`` starts it; a folder with other files makes
      it refuse, naming them);
    - ``"restart"``: a run without a checkpoint folder, one that stopped before its first
      checkpoint: the first command again starts it over, replacing it;
    - ``"resume"``: a run with a checkpoint that has not finished: ``jose train --resume``;
    - ``"finished"``: its checkpoint is at the run's last step and its learning curves are
      drawn (``jose train`` draws them after the final checkpoint); a run without a
      checkpoint folder counts as finished when its evaluations reach its last step and its
      curves are there (results kept without their checkpoints).

    Args:
        run_dir: The trial's run directory.
        trial: The trial; given, a run of other settings there (its recorded command, less
            ``--out`` and the progress and thread options, differs) is an error.

    Raises:
        SweepError: ``run.json`` is damaged, or holds a run of other settings than ``trial``.
    """
    run_dir = Path(run_dir)
    if not (run_dir / RUN_FILE).is_file():
        return NEW
    meta = _read_json(run_dir / RUN_FILE)
    if trial is not None:
        _check_same_settings(run_dir, meta, trial)
    total = meta.get("total_timesteps")
    total = int(total) if isinstance(total, int) else math.inf
    drawn = (run_dir / PLOT_FILE).is_file()
    folders = [run_dir / name for name in (CHECKPOINT_DIR, OLD_CHECKPOINT_DIR)]
    if not any(folder.exists() for folder in folders):
        try:
            done = drawn and _last_evaluation_step(run_dir) >= total
        except ValueError:
            done = False
        return FINISHED if done else RESTART
    manifest = run_dir / CHECKPOINT_DIR / MANIFEST_FILE
    if drawn and manifest.is_file():
        try:
            steps = json.loads(manifest.read_text()).get("timesteps", -1)
        except (OSError, ValueError, AttributeError):
            steps = -1
        if isinstance(steps, int) and steps >= total:
            return FINISHED
    return RESUME


# --------------------------------------------------------------------------- one trial (a Ray task)


@contextlib.contextmanager
def _trial_lock(run_dir: Path, on_wait: Callable[[str], None]) -> Iterator[int | None]:
    """An exclusive lock on the trial, ``.<name>.lock`` beside its run directory; yields its
    file descriptor (``None`` where there is no ``fcntl``). The ``jose train`` process
    inherits it, so the lock lasts as long as the last of them."""
    try:
        import fcntl
    except ImportError:  # Windows: no lock
        yield None
        return
    path = run_dir.parent / f".{run_dir.name}.lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        waiting = False
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if not waiting:
                    on_wait(f"waiting for another process training {run_dir} (lock {path})")
                    waiting = True
                time.sleep(_LOCK_POLL_S)
        yield fd
    finally:
        os.close(fd)


def _exit_text(code: int) -> str:
    if code < 0:
        try:
            return f"was killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with code {code}"


def _log_tail(path: Path, limit: int = 300) -> str:
    """The last line of a trial's log that says something (an error, usually)."""
    try:
        lines = [line.strip() for line in path.read_text(errors="replace").splitlines()]
    except OSError:
        return ""
    lines = [line for line in lines if line and not line.startswith("# attempt")]
    return lines[-1][:limit] if lines else ""


def _run_trial(trial: Trial, root: str, cwd: str, reporter: Any) -> TrialOutcome:
    """The Ray task of one trial: skip, start, restart or resume its run directory with
    ``jose train`` in a subprocess; raises :class:`_TrialCrashed` (Ray retries it) when that
    process crashed or was killed."""
    host = socket.gethostname()
    if reporter is not None:  # never ray.get here: a task blocked on it lends its CPU out
        reporter.start.remote(trial.name, host, os.getpid())

    def note(kind: str, text: str) -> None:
        if reporter is not None:
            reporter.note.remote(trial.name, kind, text)

    start = time.monotonic()
    run_dir = Path(root) / trial.name
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    log_path = run_dir.parent / f"{run_dir.name}.log"

    def outcome(status: Any, message: str = "") -> TrialOutcome:
        return TrialOutcome(trial.name, status, 1, time.monotonic() - start, message, host=host)

    with _trial_lock(run_dir, lambda text: note("wait", text)) as lock:
        try:
            status = trial_status(run_dir, trial)
        except SweepError as error:
            return outcome("failed", str(error))
        if status == FINISHED:
            return outcome("skipped")
        if status == RESUME:
            argv = ["train", "--resume", "--out", str(run_dir), "--no-progress"]
        else:
            argv = trial.argv(run_dir)
        workdir = cwd if Path(cwd).is_dir() else root
        with open(log_path, "a") as log:
            stamp = time.strftime("%Y-%m-%dT%H:%M:%S%z")
            log.write(f"# attempt on {host} at {stamp} ({status}): jose {shlex.join(argv)}\n")
            log.flush()
            process = subprocess.Popen(
                [sys.executable, "-c", _CHILD, str(os.getpid()), *argv],
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                cwd=workdir,
                pass_fds=() if lock is None else (lock,),
            )
            try:
                code = process.wait()
            finally:
                if process.poll() is None:  # this task was cancelled or interrupted
                    process.kill()
                    process.wait()
    if code == 0:
        return outcome("finished")
    tail = _log_tail(log_path)
    if code == 2:  # a bad setting or run directory: another attempt would fail the same way
        return outcome("failed", f"jose train exited with code 2: {tail}")
    message = f"jose train {_exit_text(code)} (log {log_path}: {tail})"
    note("crash", message)
    raise _TrialCrashed(f"{trial.name}: {message}")


class _Reporter:
    """A Ray actor the trials report to (attempts, waits, crashes); the driver drains it."""

    def __init__(self) -> None:
        self._attempts: dict[str, int] = {}
        self._events: list[dict[str, Any]] = []

    def start(self, name: str, host: str, pid: int) -> None:
        attempt = self._attempts.get(name, 0) + 1
        self._attempts[name] = attempt
        self._events.append(
            {"kind": "start", "name": name, "attempt": attempt, "host": host, "pid": pid}
        )

    def note(self, name: str, kind: str, text: str) -> None:
        self._events.append({"kind": kind, "name": name, "text": text})

    def drain(self) -> list[dict[str, Any]]:
        events, self._events = self._events, []
        return events


# --------------------------------------------------------------------------- the sweep


class _Display:
    """Progress of a sweep: a bar (trials done/total, failures, retries) and event lines."""

    def __init__(self, total: int, done: int, *, bar: bool, stream: TextIO) -> None:
        from jose_gym.progress import progress_bar

        self.stream = stream
        self.bar = progress_bar(
            total=total,
            initial=done,
            desc="sweep",
            unit="trial",
            disable=not bar,
            file=stream,
            dynamic_ncols=True,
        )
        self.failed = self.retries = self.running = 0
        self.show()

    def line(self, text: str) -> None:
        if self.bar.disable:
            print(text, file=self.stream, flush=True)
        else:
            self.bar.write(text, file=self.stream)

    def show(self) -> None:
        self.bar.set_postfix(
            {"running": self.running, "failed": self.failed, "retries": self.retries},
            refresh=True,
        )

    def close(self) -> None:
        self.bar.close()


def _error_line(error: BaseException) -> str:
    cause = getattr(error, "cause", None)
    text = str(cause if isinstance(cause, BaseException) else error)
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return lines[0][:400] if lines else type(error).__name__


RAY_CONNECT_TIMEOUT = 5.0
"""Seconds :func:`check_ray_address` waits for a cluster's port to answer."""


def check_ray_address(address: str, timeout: float = RAY_CONNECT_TIMEOUT) -> None:
    """Refuse a ``HOST:PORT`` or ``ray://HOST:PORT`` Ray address whose port does not answer.

    Why: ``ray.init`` on an unreachable address retries for minutes before it fails. ``auto``
    (a node of a running cluster finds it itself) and other forms are left to Ray.

    Raises:
        SweepError: The port refuses or does not answer within ``timeout`` seconds.

    Example:
        >>> check_ray_address("127.0.0.1:1")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        ...
        jose_gym.experiments.sweep.SweepError: no Ray cluster answers at 127.0.0.1:1 (...
    """
    match = re.fullmatch(r"(?:ray://)?\[?([^\]/]+?)\]?:(\d+)", address)
    if match is None:
        return
    host, port = match.group(1), int(match.group(2))
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except OSError as error:
        raise SweepError(
            f"no Ray cluster answers at {address} ({error.__class__.__name__}: {error}); start "
            "one there (ray start --head --port=6379; Ray Client listens on 10001), or give "
            "--address auto on a node of a running cluster, or leave --address out for a "
            "local Ray"
        ) from error


RAY_WORKER_NICENESS = "RAY_worker_niceness"
"""The setting a local Ray's raylet reads: the niceness it adds to every worker's (its own)."""


@contextlib.contextmanager
def _workers_at_driver_niceness() -> Iterator[None]:
    """Start a local Ray whose workers, and so the trials, run at the driver's niceness.

    Why: the raylet adds its ``worker_niceness`` (15 by default) to every worker process, so
    the trials of a local sweep ran at nice 15 to 19 and any other process on the machine (a
    test run, an editor's indexer) took their cores: two KeyTurn trials fell from about 85 to
    33 env steps/s beside one niced pytest. A cluster's raylets are started by ``ray start``,
    which reads the same variable: set ``RAY_worker_niceness=0`` there. An explicit
    ``RAY_worker_niceness`` in the environment is kept.
    """
    previous = os.environ.get(RAY_WORKER_NICENESS)
    if previous is None:
        os.environ[RAY_WORKER_NICENESS] = "0"  # an increment over the raylet's, the driver's
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop(RAY_WORKER_NICENESS, None)


def _start_ray(address: str | None, jobs: int | None) -> bool:
    """Connect to Ray (or start a local one); returns whether this call started it."""
    import ray

    if address is not None:  # first: also when this process already holds a Ray
        check_ray_address(address)
    if ray.is_initialized():
        return False
    if address is None:
        with _workers_at_driver_niceness():
            ray.init(
                num_cpus=jobs or os.cpu_count() or 1,
                include_dashboard=False,
                logging_level=logging.WARNING,
                log_to_driver=False,
            )
    else:
        ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
    return True


def run_sweep(
    trials: Sequence[Trial],
    root: str | os.PathLike[str],
    *,
    address: str | None = None,
    jobs: int | None = None,
    retries: int = 3,
    cpus_per_trial: float = 1.0,
    progress: bool = True,
    stream: TextIO | None = None,
) -> SweepReport:
    """Run every trial not finished yet, one Ray task each (module docs), and wait for them.

    Args:
        trials: The trials (:func:`expand_matrix`), checked first with
            :func:`validate_trials` by the ``jose sweep`` command.
        root: The sweep's folder; on a cluster, a shared filesystem path that every node
            mounts at the same path.
        address: ``None``: a local Ray with ``jobs`` CPUs (started here and shut down at the
            end); ``"auto"`` or ``"ray://HOST:10001"``: a running cluster. An already
            initialised Ray (``ray.init`` called before) is used as it is.
        jobs: Local: trials at once (default: the CPU count); on a cluster: the most trials
            in flight (default: as many as the cluster's CPUs take).
        retries: Ray retries of a trial whose worker died or whose ``jose train`` crashed;
            each resumes from the run's last checkpoint.
        cpus_per_trial: CPUs Ray reserves for each trial (``jose train --n-envs N`` uses
            about N).
        progress: Draw a progress bar (the event lines are written either way).
        stream: Where progress goes (default ``sys.stderr``).

    Returns:
        The :class:`SweepReport`; the run directories are under ``root``.

    Raises:
        SweepError: Ray cannot be started or reached at ``address``.
    """
    import ray

    stream = stream or sys.stderr
    began = time.monotonic()
    root = Path(root).resolve()
    root.mkdir(parents=True, exist_ok=True)
    trials = list(trials)
    report = SweepReport()
    outcomes: dict[str, TrialOutcome] = {}
    todo = []
    for trial in trials:
        try:
            status = trial_status(root / trial.name, trial)
        except SweepError as error:
            outcomes[trial.name] = TrialOutcome(trial.name, "failed", 0, message=str(error))
            continue
        if status == FINISHED:
            outcomes[trial.name] = TrialOutcome(trial.name, "skipped", 0)
        else:
            todo.append(trial)
    skipped = sum(outcome.status == "skipped" for outcome in outcomes.values())
    display = _Display(len(trials), len(outcomes), bar=progress, stream=stream)
    display.failed = len(outcomes) - skipped
    display.line(
        f"sweep of {len(trials)} trials in {root}: {skipped} finished before, {len(todo)} to run"
    )
    for outcome in outcomes.values():
        if outcome.status == "failed":
            display.line(f"FAILED {outcome.name}: {outcome.message}")
    started = False
    try:
        if todo:
            try:
                started = _start_ray(address, jobs)
            except Exception as error:  # no cluster there, a version mismatch, ...
                where = f" at {address}" if address else ""
                raise SweepError(
                    f"cannot start or reach Ray{where}: {_error_line(error)}"
                ) from None
            _drive(
                ray, todo, root, outcomes, report, display, address, jobs, retries, cpus_per_trial
            )
    except KeyboardInterrupt:
        report.interrupted = True
        display.line("interrupted: rerun the same command to continue the sweep")
    finally:
        display.close()
        if started:
            ray.shutdown()
    report.outcomes = [
        outcomes.get(trial.name, TrialOutcome(trial.name, "interrupted", 0)) for trial in trials
    ]
    report.seconds = time.monotonic() - began
    return report


def _drive(
    ray: Any,
    todo: list[Trial],
    root: Path,
    outcomes: dict[str, TrialOutcome],
    report: SweepReport,
    display: _Display,
    address: str | None,
    jobs: int | None,
    retries: int,
    cpus_per_trial: float,
) -> None:
    """Submit the trials, follow their events and collect their outcomes."""
    reporter = ray.remote(num_cpus=0)(_Reporter).remote()
    task = ray.remote(_run_trial).options(
        num_cpus=cpus_per_trial, max_retries=retries, retry_exceptions=[_TrialCrashed]
    )
    in_flight = jobs if address is not None else None
    queue = list(todo)
    pending: dict[Any, Trial] = {}
    attempts: dict[str, int] = {}
    crashes: dict[str, str] = {}
    total = len(outcomes) + len(todo)
    cwd = os.getcwd()
    try:
        while queue or pending:
            while queue and (in_flight is None or len(pending) < in_flight):
                trial = queue.pop(0)
                pending[task.remote(trial, str(root), cwd, reporter)] = trial
            ready, _ = ray.wait(list(pending), num_returns=1, timeout=_WAIT_S)
            for event in ray.get(reporter.drain.remote()):
                name = event["name"]
                if event["kind"] == "start":
                    attempts[name] = event["attempt"]
                    display.running += 1 if event["attempt"] == 1 else 0
                    if event["attempt"] > 1:
                        report.retries += 1
                        display.retries = report.retries
                        why = crashes.pop(name, "its worker process died")
                        display.line(
                            f"retry {event['attempt'] - 1} of {name} on {event['host']} "
                            f"(previous attempt: {why}): it continues from its last checkpoint"
                        )
                elif event["kind"] == "crash":
                    crashes[name] = event["text"]
                elif event["kind"] == "wait":
                    display.line(f"{name}: {event['text']}")
                display.show()
            for ref in ready:
                trial = pending.pop(ref)
                try:
                    outcome = ray.get(ref)
                except Exception as error:  # retries used up: the last error
                    outcome = TrialOutcome(
                        trial.name, "failed", attempts.get(trial.name, 1), 0.0, _error_line(error)
                    )
                outcome = dataclasses.replace(
                    outcome, attempts=max(outcome.attempts, attempts.get(trial.name, 1))
                )
                outcomes[trial.name] = outcome
                display.running = max(0, display.running - 1)
                if outcome.status == "failed":
                    display.failed += 1
                    display.line(f"FAILED {trial.name}: {outcome.message}")
                else:
                    what = "finished" if outcome.status == "finished" else "already finished"
                    tries = f", {outcome.attempts} attempts" if outcome.attempts > 1 else ""
                    display.line(
                        f"[{len(outcomes)}/{total}] {trial.name} {what} "
                        f"({outcome.seconds / 60:.1f} min on {outcome.host}{tries})"
                    )
                display.bar.update(1)
                display.show()
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        with contextlib.suppress(Exception):
            ray.kill(reporter)


# --------------------------------------------------------------------------- aggregation


@dataclass(frozen=True)
class SweepSummary:
    """The aggregated sweep (:func:`aggregate_sweep`).

    Attributes:
        rows: One per cell (task and label), in the trials' order: its seeds, steps, and per
            metric (``solved``, ``return``) the IQM, its 95 % CI and the mean ± s.e.m. over
            seeds of each run's final evaluation (``solved_iqm``, ``solved_ci_low``,
            ``solved_ci_high``, ``solved_mean``, ``solved_sem``, the same for ``return``),
            and ``runs``: ``[{"name", "seed", "solved", "return"}]``.
        backend: What computed the intervals
            (:func:`~jose_gym.experiments.statistics.interval_estimates`).
        missing: Trials without a finished run, left out.
        markdown: The table, as written to ``summary.md``.
        paths: The files written.
    """

    rows: list[dict[str, Any]]
    backend: str
    missing: list[str]
    markdown: str
    paths: list[Path]


CSV_COLUMNS = (
    "task",
    "cell",
    "seeds",
    "trials",
    "steps",
    *(
        f"{metric}_{stat}"
        for metric in ("solved", "return")
        for stat in ("iqm", "ci_low", "ci_high", "mean", "sem")
    ),
)
"""Columns of ``summary.csv``."""


def _finished_records(root: Path, trials: Sequence[Trial] | None) -> tuple[list[Any], list[str]]:
    from jose_gym.experiments.results import find_runs, load_run
    from jose_gym.experiments.run_directory import RunDirectoryError

    if trials is None:
        try:
            records = find_runs(root)
        except RunDirectoryError:
            return [], []
        done = [
            r
            for r in records
            if len(r.evaluations) and r.evaluations.timesteps.max() >= r.total_timesteps
        ]
        missing = [str(r.path.relative_to(root)) for r in records if r not in done]
        return done, missing
    records, missing = [], []
    for trial in trials:
        try:
            if trial_status(root / trial.name, trial) == FINISHED:
                records.append(load_run(root / trial.name))
                continue
        except (SweepError, RunDirectoryError):  # damaged or another run's: left out
            pass
        missing.append(trial.name)
    return records, missing


def _final(record: Any, metric: str) -> float:
    """A run's final evaluation: the last row at its largest step."""
    steps = record.evaluations.timesteps
    index = len(steps) - 1 - int(steps[::-1].argmax())
    return float(record.evaluations.metric(metric)[index])


def _format(value: float, digits: int) -> str:
    return "–" if not math.isfinite(value) else f"{value:.{digits}f}"


def aggregate_sweep(
    root: str | os.PathLike[str],
    trials: Sequence[Trial] | None = None,
    *,
    reps: int = DEFAULT_REPS,
    seed: int = 0,
    title: str | None = None,
) -> SweepSummary:
    """Aggregate the finished trials into ``ROOT/summary.{md,csv,json}`` and
    ``ROOT/learning_curves.png``.

    A cell is one label on one task; its scores are each seed's final evaluation (fraction
    solved, return). The table gives their IQM with the 95 % stratified-bootstrap CI
    (rliable, ``reps`` resamples, seeded ``seed`` for each cell, so that a cell's interval
    does not depend on the others) beside mean ± s.e.m. The figure has the
    learning curves of every cell (mean ± s.e.m. over seeds): one task's are
    :func:`~jose_gym.experiments.plotting.plot_learning_curves`'s two panels, several tasks
    get one row of those panels each.

    Args:
        root: The sweep's folder.
        trials: The sweep's trials (the others under ``root`` are left out); ``None``: every
            run directory under ``root`` whose evaluations reached its last step.
        reps: Bootstrap resamples.
        seed: Seed of the bootstrap.
        title: Figure title (default: the tasks).

    Raises:
        SweepError: No trial has finished yet.
    """
    from jose_gym.experiments.statistics import CONFIDENCE, interval_estimates, mean_sem

    root = Path(root).resolve()
    records, missing = _finished_records(root, trials)
    if not records:
        raise SweepError(f"no finished trial under {root} to aggregate yet")
    cells: dict[tuple[str, str], list[Any]] = {}
    for record in records:
        cells.setdefault((record.task, record.label), []).append(record)
    expected: dict[tuple[str, str], int] = {}
    for trial in trials or []:
        key = (trial.task, trial.label)
        expected[key] = expected.get(key, 0) + 1
    final = {
        metric: {key: [_final(r, metric) for r in runs] for key, runs in cells.items()}
        for metric in ("solved", "return")
    }
    estimates: dict[str, dict[tuple[str, str], tuple[float, float, float]]] = {}
    backend = ""
    for metric, scores in final.items():  # each cell on its own: its interval is the same
        estimates[metric] = {}  # whichever other cells the sweep has
        for key, values in scores.items():
            found, backend = interval_estimates({"cell": values}, reps=reps, seed=seed)
            estimates[metric][key] = found["cell"]
    rows = []
    for key, runs in cells.items():
        task, label = key
        row: dict[str, Any] = {
            "task": task,
            "cell": label,
            "seeds": len(runs),
            "trials": expected.get(key, len(runs)),
            "steps": int(min(int(r.evaluations.timesteps.max()) for r in runs)),
        }
        for metric in ("solved", "return"):
            point, low, high = estimates[metric][key]
            mean, sem = mean_sem(final[metric][key])
            row.update(
                {
                    f"{metric}_iqm": point,
                    f"{metric}_ci_low": low,
                    f"{metric}_ci_high": high,
                    f"{metric}_mean": mean,
                    f"{metric}_sem": sem,
                }
            )
        row["runs"] = [
            {
                "name": str(r.path.relative_to(root)),
                "seed": r.seed,
                "solved": solved,
                "return": value,
            }
            for r, solved, value in zip(
                runs, final["solved"][key], final["return"][key], strict=True
            )
        ]
        rows.append(row)
    markdown = _markdown(rows, missing, backend, reps, CONFIDENCE, root)
    paths = [
        atomic_write(root / SUMMARY_FILES[0], lambda f: f.write(markdown.encode())),
        atomic_write(root / SUMMARY_FILES[1], lambda f: f.write(_csv(rows).encode())),
    ]
    data = {
        "backend": backend,
        "reps": reps,
        "seed": seed,
        "confidence": CONFIDENCE,
        "score": "each run's final deterministic evaluation",
        "cells": rows,
        "missing": missing,
    }
    text = json.dumps(data, indent=2, allow_nan=True)
    paths.append(atomic_write(root / SUMMARY_FILES[2], lambda f: f.write(text.encode())))
    paths.append(_figure(records, root / SUMMARY_FILES[3], title))
    return SweepSummary(rows, backend, missing, markdown, paths)


def _markdown(
    rows: Sequence[Mapping[str, Any]],
    missing: Sequence[str],
    backend: str,
    reps: int,
    confidence: float,
    root: Path,
) -> str:
    header = (
        "| task | cell | seeds | steps | fraction solved: IQM [95% CI] | mean ± s.e.m. "
        "| return: IQM [95% CI] | mean ± s.e.m. |"
    )
    lines = [
        f"# Sweep {root.name}",
        "",
        f"Each run's final deterministic evaluation, over the seeds of each cell: IQM with "
        f"{confidence:.0%} stratified-bootstrap CI ({reps} resamples; {backend}), and "
        "mean ± s.e.m.",
        "",
        header,
        "| :-- | :-- | --: | --: | --: | --: | --: | --: |",
    ]
    for row in rows:
        cells = []
        for metric, digits in (("solved", 3), ("return", 2)):
            iqm_text = _format(row[f"{metric}_iqm"], digits)
            low, high = (
                _format(row[f"{metric}_ci_low"], digits),
                _format(row[f"{metric}_ci_high"], digits),
            )
            cells.append(f"{iqm_text} [{low}, {high}]")
            mean, sem = row[f"{metric}_mean"], row[f"{metric}_sem"]
            cells.append(f"{_format(mean, digits)} ± {_format(sem, digits)}")
        seeds = (
            str(row["seeds"])
            if row["seeds"] == row["trials"]
            else f"{row['seeds']} of {row['trials']}"
        )
        names = [str(row["task"]).replace("|", "\\|"), str(row["cell"]).replace("|", "\\|")]
        lines.append("| " + " | ".join([*names, seeds, str(row["steps"]), *cells]) + " |")
    if missing:
        lines += ["", f"Not finished, left out: {', '.join(missing)}."]
    return "\n".join(lines) + "\n"


def _csv(rows: Sequence[Mapping[str, Any]]) -> str:
    table = [list(CSV_COLUMNS)]
    table += [
        [repr(row[c]) if isinstance(row[c], float) else str(row[c]) for c in CSV_COLUMNS]
        for row in rows
    ]
    return csv_text(table)


def _figure(records: Sequence[Any], path: Path, title: str | None) -> Path:
    """Learning curves of every cell: :func:`plot_learning_curves` for one task, else one
    row of the same two panels per task."""
    from jose_gym.experiments.plotting import plot_learning_curves

    tasks = list(dict.fromkeys(record.task for record in records))
    if len(tasks) == 1:
        return plot_learning_curves(list(records), path, title=title)
    from matplotlib.figure import Figure
    from matplotlib.ticker import EngFormatter

    from jose_gym.experiments.results import group_by_label, learning_curve

    figure = Figure(figsize=(11.0, 3.6 * len(tasks)), layout="constrained")
    grid = figure.subplots(len(tasks), 2, squeeze=False)
    for axes, task in zip(grid, tasks, strict=True):
        groups = group_by_label(r for r in records if r.task == task)
        for index, (label, runs) in enumerate(groups.items()):
            for ax, metric in zip(axes, ("solved", "return"), strict=True):
                steps, mean, sem, n = learning_curve(runs, metric)
                ax.plot(steps, mean, color=f"C{index % 10}", label=f"{label} ({n} seeds)")
                ax.fill_between(
                    steps, mean - sem, mean + sem, color=f"C{index % 10}", alpha=0.2, linewidth=0
                )
        for ax, name in zip(
            axes, ("fraction solved (evaluation)", "return (evaluation)"), strict=True
        ):
            ax.set_title(task, fontsize="medium")
            ax.set_xlabel("environment steps")
            ax.set_ylabel(name)
            ax.xaxis.set_major_formatter(EngFormatter(sep=""))
            ax.grid(alpha=0.3)
        axes[0].set_ylim(-0.05, 1.05)
        axes[1].legend(loc="best", fontsize="small")
    figure.suptitle(title if title is not None else ", ".join(tasks))
    return atomic_write(path, lambda file: figure.savefig(file, format="png", dpi=150))
