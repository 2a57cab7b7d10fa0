"""One trial as a Ray task: lock it, run ``jose train`` in a subprocess, report how it ended.

``_run_trial`` skips, starts, restarts or resumes one run directory (as
:func:`~jose_gym.experiments.sweep.trial_status` says), with ``jose train`` in a
subprocess that dies with its Ray worker (``_CHILD``) and writes to ``<run>.log``. A
crash raises ``_TrialCrashed``, which Ray retries; a bad setting (exit code 2) is a
failed :class:`TrialOutcome`, not retried. The tasks tell the driver of their attempts, waits
and crashes through a ``_Reporter`` actor.
"""

from __future__ import annotations

import os
import shlex
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from jose_gym.experiments.sweep.matrix import SweepError, Trial
from jose_gym.experiments.sweep.status import FINISHED, RESUME, _trial_lock, trial_status

__all__ = ["TrialOutcome"]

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


class _TrialCrashed(RuntimeError):
    """``jose train`` crashed or was killed: the Ray task fails and Ray retries it."""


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
    ``jose train`` in a subprocess; raises ``_TrialCrashed`` (Ray retries it) when that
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
