"""The logs of a run: the CSVs checked and cut back when it resumes, and the agent's logger.

A checkpoint records the size and SHA-256 of ``evaluations.csv`` and ``episodes.csv``
(:mod:`jose_gym.experiments.run_directory`); a resume checks the CSVs against the record
(:func:`checked_logs`), then cuts them back to it (:func:`cut_back_logs`): the rows logged
after the checkpoint go, and a line a kill cut short. A checkpoint of an older jose_gym has
no record: its rows of later steps are dropped (:func:`truncate_rows`).

Example:
    >>> import tempfile
    >>> path = Path(tempfile.mkdtemp()) / "episodes.csv"
    >>> _ = path.write_text("timesteps,return\\n100,1.0\\n200,2.0\\n250,2.")
    >>> truncate_rows(path, 100)  # a resume from step 100: the later rows and a cut line go
    >>> path.read_text().splitlines()
    ['timesteps,return', '100,1.0']
"""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

from stable_baselines3.common.logger import CSVOutputFormat, KVWriter, Logger

from jose_gym.atomic import atomic_write_text
from jose_gym.experiments import checkpoint as ckpt
from jose_gym.experiments.run_directory import (
    EPISODES_FILE,
    EVALUATIONS_FILE,
    LOGS_DIR,
    RunDirectoryError,
    check_logs,
    csv_text,
    cut_logs,
    progress_file_name,
)
from jose_gym.experiments.run_spec import RunError

__all__ = ["checked_logs", "cut_back_logs", "make_logger", "truncate_rows"]


def truncate_rows(path: Path, timesteps: int) -> None:
    """Drop rows logged after the checkpoint a run resumes from, and a last line cut short
    by the kill; the file is rewritten with the line ends of
    :func:`~jose_gym.experiments.run_directory.append_row`.

    Raises:
        RunError: If a row is damaged (names the file and line).
    """
    if not path.exists():
        return
    try:
        with open(path, newline="") as file:
            rows = list(csv.reader(file))
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        raise RunError(f"cannot read {path}: {error}; the file is damaged") from error
    if not rows:
        return
    header, kept = rows[0], [rows[0]]
    for number, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            if number == len(rows) or not any(row):
                continue  # the line being written when the run was killed, or a blank one
            raise RunError(
                f"{path}, line {number}: {len(row)} fields where the header has "
                f"{len(header)}; the file is damaged: repair or delete the line"
            )
        try:
            step = int(float(row[0]))
        except ValueError:
            raise RunError(
                f"{path}, line {number}: the timesteps column holds {row[0]!r}, not a number; "
                "the file is damaged: repair or delete the line"
            ) from None
        if step <= timesteps:
            kept.append(row)
    text = csv_text(kept)
    atomic_write_text(path, text)


def checked_logs(run_dir: Path, folder: Path) -> dict[str, Any] | None:
    """The checkpoint's records of the CSVs, once the CSVs are checked against them
    (:func:`~jose_gym.experiments.run_directory.check_logs`); ``None``: a checkpoint of an
    older jose_gym, without records.

    Raises:
        RunError: If a CSV is missing, shorter, or differs from the checkpoint's record.
    """
    try:
        records = ckpt.checkpoint_logs(folder)
        if records is not None:
            timesteps = json.loads((folder / ckpt.MANIFEST_FILE).read_text()).get("timesteps")
            check_logs(run_dir, records, timesteps=timesteps)
    except (ckpt.CheckpointError, RunDirectoryError) as error:
        raise RunError(str(error)) from error
    return records


def cut_back_logs(run_dir: Path, records: dict[str, Any] | None, timesteps: int) -> None:
    """Cut the CSVs back to the checkpoint: to the bytes it recorded, or (a checkpoint of an
    older jose_gym) by dropping the rows of later steps."""
    if records is None:
        for name in (EPISODES_FILE, EVALUATIONS_FILE):
            truncate_rows(run_dir / name, timesteps)
    else:
        cut_logs(run_dir, records)


def make_logger(run_dir: Path, timesteps: int) -> Logger:
    """Stable-Baselines3's logger of a run (re)started at ``timesteps``: a CSV of its own in
    ``logs/`` (:func:`~jose_gym.experiments.run_directory.progress_file_name`) and TensorBoard,
    when it is installed."""
    folder = run_dir / LOGS_DIR
    folder.mkdir(parents=True, exist_ok=True)
    name = progress_file_name(timesteps)
    formats: list[KVWriter] = [CSVOutputFormat(str(folder / name))]
    try:
        from stable_baselines3.common.logger import TensorBoardOutputFormat

        formats.append(TensorBoardOutputFormat(str(folder / "tensorboard")))
    except ImportError:  # tensorboard not installed: CSV only
        pass
    return Logger(folder=str(folder), output_formats=formats)
