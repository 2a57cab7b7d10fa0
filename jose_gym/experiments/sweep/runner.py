"""Run a sweep on Ray: submit a task per trial not finished yet, follow them, report.

:func:`run_sweep` checks every trial's run directory, connects to Ray
(:mod:`~jose_gym.experiments.sweep.ray_connection`), submits one task per trial to run
(:mod:`~jose_gym.experiments.sweep.trial_task`), shows a progress bar and a line for every
finish, failure and retry, and returns a :class:`SweepReport`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from jose_gym.experiments.sweep.matrix import SweepError, Trial
from jose_gym.experiments.sweep.ray_connection import _start_ray
from jose_gym.experiments.sweep.status import FINISHED, trial_status
from jose_gym.experiments.sweep.trial_task import (
    TrialOutcome,
    _Reporter,
    _run_trial,
    _TrialCrashed,
)

__all__ = ["SweepReport", "run_sweep"]

_WAIT_S = 0.5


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
    """Run every trial not finished yet, one Ray task each (see
    :mod:`jose_gym.experiments.sweep`), and wait for them.

    Args:
        trials: The trials (:func:`expand_matrix`), checked first with
            :func:`jose_gym.cli.sweep.validate_trials` by the ``jose sweep`` command.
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
