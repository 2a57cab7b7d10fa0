"""What a trial's run directory holds, read from its files alone, and the lock on a trial.

:func:`trial_status` tells a sweep what to do with a trial: start it (:data:`NEW`), start it
over (:data:`RESTART`), continue it with ``jose train --resume`` (:data:`RESUME`) or skip it
(:data:`FINISHED`); a run directory holding a run of other settings is an error. The lock
(``.<name>.lock`` beside the run directory) keeps two processes from training one trial.

Example:
    >>> import tempfile
    >>> from pathlib import Path
    >>> from jose_gym.experiments.sweep.matrix import expand_matrix
    >>> trial = expand_matrix(["MuscleFinger"], ["sac"], [0], steps=300)[0]
    >>> trial_status(Path(tempfile.mkdtemp()) / trial.name, trial)
    'new'
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shlex
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, Literal

from jose_gym.experiments.run_directory import (
    CHECKPOINT_DIR,
    MANIFEST_FILE,
    OLD_CHECKPOINT_DIR,
    PLOT_FILE,
    RUN_FILE,
    kept_without_checkpoint,
)
from jose_gym.experiments.sweep.matrix import SweepError, Trial

__all__ = ["FINISHED", "NEW", "RESTART", "RESUME", "trial_status"]

NEW, RESTART, RESUME, FINISHED = "new", "restart", "resume", "finished"
"""What a trial's run directory holds (:func:`trial_status`): nothing yet; a run that stopped
before its first checkpoint (started again, replaced); a run to continue with ``--resume``;
a finished run (skipped)."""
Status = Literal["new", "restart", "resume", "finished"]

_NOT_COMPARED = frozenset({"--out", "--no-progress", "--threads", "--resume"})
"""Options that do not change a run (left out when a run directory's command is compared)."""

_LOCK_POLL_S = 0.5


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
            raise _other_settings(
                run_dir,
                f"{', '.join(only_theirs) or '-'} where this sweep gives "
                f"{', '.join(only_ours) or '-'}",
            )
        return
    recorded = (meta.get("task"), meta.get("algo"), meta.get("seed"), meta.get("total_timesteps"))
    if recorded != (trial.task, trial.algo, trial.seed, trial.steps):
        raise _other_settings(run_dir, f"task, algo, seed, steps {recorded}")


def _other_settings(run_dir: Path, difference: str) -> SweepError:
    """The error of a run directory holding another run: what differs, and the way out."""
    return SweepError(
        f"{run_dir} holds a run of other settings ({difference}): use another --root, "
        "or delete that run directory to train it again"
    )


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
        return FINISHED if kept_without_checkpoint(run_dir) else RESTART
    manifest = run_dir / CHECKPOINT_DIR / MANIFEST_FILE
    if drawn and manifest.is_file():
        try:
            steps = json.loads(manifest.read_text()).get("timesteps", -1)
        except (OSError, ValueError, AttributeError):
            steps = -1
        if isinstance(steps, int) and steps >= total:
            return FINISHED
    return RESUME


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
