"""The format of a run directory, owned here: its names, its columns, how rows are written and read.

``jose train`` (:mod:`jose_gym.experiments.run`) writes a run directory and
:mod:`jose_gym.experiments.results`, ``jose plot`` and ``jose evaluate`` read it; both sides take
every name and column from this module, so a change to the format is a change here. The
checkpoint folder's own files are :mod:`~jose_gym.experiments.checkpoint`'s.

| entry | what | written |
|---|---|---|
| ``run.json`` | the run's settings (task, algo, seed, budget, ...) | at the start, atomically |
| ``evaluations.csv`` | one row per periodic deterministic evaluation | appended |
| ``episodes.csv`` | one row per finished training episode | appended |
| ``checkpoint/`` | the latest checkpoint (``checkpoint.old/`` during a swap) | each checkpoint |
| ``dynamics_snapshots/`` | JoSEPi's model, ``step_<9 digits>.pt`` | per checkpoint (frozen: once) |
| ``logs/`` | Stable-Baselines3's progress CSVs | by its logger |
| ``learning_curves.png`` | the run's curves | at the end |
| ``synergies.npz`` | SAR / SD-SAR synergies fitted on the play phase | at the start, atomically |

CSV lines end in ``\\n`` whatever the platform, so a resumed run's files are byte-identical to
an uninterrupted run's.

Each checkpoint's manifest records, for each of :data:`LOG_FILES`, how many bytes it held when
the checkpoint was written and their SHA-256 (:func:`log_records`): rows are only ever
appended, so a file that is shorter, differs in those bytes or is gone was truncated, edited
or replaced by another run's (:func:`check_logs` names it), and a resume cuts each file back to
those bytes (:func:`cut_logs`). ``jose plot`` checks them too (:func:`verify_logs`).

Example:
    >>> import tempfile
    >>> run = Path(tempfile.mkdtemp())
    >>> append_row(run / EPISODES_FILE, EPISODE_COLUMNS,
    ...            {"timesteps": 50, "return": 1.5, "solved": False, "length": 50, "unstable": 0})
    >>> steps, returns, solved, length = read_csv(run / EPISODES_FILE, READ_EPISODE_COLUMNS)
    >>> steps.tolist(), returns.tolist(), solved.tolist()
    ([50], [1.5], [0.0])
    >>> dynamics_snapshot_path(run, 1500).name
    'step_000001500.pt'
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jose_gym.atomic import atomic_write, atomic_write_text

__all__ = [
    "CHECKPOINT_DIR",
    "DYNAMICS_SNAPSHOTS_DIR",
    "EPISODES_FILE",
    "EPISODE_COLUMNS",
    "EVALUATIONS_FILE",
    "EVALUATION_COLUMNS",
    "KEPT_WITHOUT_CHECKPOINT",
    "LEGACY_SYNERGIES_FILE",
    "LOGS_DIR",
    "LOG_FILES",
    "MANIFEST_FILE",
    "OLD_CHECKPOINT_DIR",
    "PLOT_FILE",
    "READ_EPISODE_COLUMNS",
    "RUN_FILE",
    "SYNERGIES_FILE",
    "RunDirectoryError",
    "append_row",
    "check_logs",
    "csv_text",
    "cut_logs",
    "dynamics_snapshot_name",
    "dynamics_snapshot_path",
    "dynamics_snapshot_step",
    "dynamics_snapshots",
    "is_run_directory",
    "kept_without_checkpoint",
    "log_records",
    "progress_file_name",
    "read_csv",
    "run_directories_below",
    "verify_logs",
    "write_json",
]

RUN_FILE = "run.json"
EVALUATIONS_FILE = "evaluations.csv"
EPISODES_FILE = "episodes.csv"
PLOT_FILE = "learning_curves.png"
SYNERGIES_FILE = "synergies.npz"
"""The run's synergies, written by :func:`jose_gym.baselines.save_synergies` (no pickle)."""
LEGACY_SYNERGIES_FILE = "synergies.pkl"
"""The pickled synergies of runs of an older jose_gym: refused unread, with how to convert
them (:func:`jose_gym.baselines.convert_legacy_synergies`)."""
LOGS_DIR = "logs"
CHECKPOINT_DIR = "checkpoint"
OLD_CHECKPOINT_DIR = "checkpoint.old"
MANIFEST_FILE = "manifest.json"
"""A checkpoint's list of its files and their hashes, inside the checkpoint folder."""
DYNAMICS_SNAPSHOTS_DIR = "dynamics_snapshots"

EVALUATION_COLUMNS = (
    "timesteps",
    "return_mean",
    "return_sem",
    "solved_mean",
    "solved_sem",
    "episodes",
)
"""Columns of ``evaluations.csv``, in the order they are written."""

READ_EPISODE_COLUMNS = ("timesteps", "return", "solved", "length")
"""Columns of ``episodes.csv`` a reader needs (files of older runs have only these)."""

EPISODE_COLUMNS = (*READ_EPISODE_COLUMNS, "unstable")
"""Columns of ``episodes.csv``, in the order they are written (``unstable``: MuJoCo
instabilities in the episode)."""

LOG_FILES = (EVALUATIONS_FILE, EPISODES_FILE)
"""The appended CSVs whose state at each checkpoint its manifest records (module docs)."""

_INTEGER_COLUMNS = frozenset({"timesteps", "episodes", "length", "unstable"})
_CSV_LINE_END = "\n"
_SNAPSHOT_DIGITS = 9


class RunDirectoryError(ValueError):
    """A run directory is missing, has no ``run.json``, or holds a malformed file."""


def progress_file_name(timesteps: int) -> str:
    """The name, under ``logs/``, of the progress CSV of a run (re)started at ``timesteps``."""
    return "progress.csv" if timesteps == 0 else f"progress-resumed-at-{timesteps}.csv"


def dynamics_snapshot_name(timesteps: int) -> str:
    """The file name of the dynamics snapshot at env step ``timesteps``.

    Raises:
        ValueError: For a step that is not an int in ``[0, 1e9)`` (9 digits).
    """
    if isinstance(timesteps, bool) or not isinstance(timesteps, int):
        raise ValueError(f"a snapshot step must be an int in [0, 1e9), got {timesteps!r}")
    if not 0 <= timesteps < 10**_SNAPSHOT_DIGITS:
        raise ValueError(f"a snapshot step must be an int in [0, 1e9), got {timesteps!r}")
    return f"step_{timesteps:0{_SNAPSHOT_DIGITS}d}.pt"


def dynamics_snapshot_step(name: str) -> int | None:
    """The env step a snapshot file name records (``None``: not a snapshot's name)."""
    digits = name.removeprefix("step_").removesuffix(".pt")
    well_formed = name.startswith("step_") and name.endswith(".pt")
    if well_formed and len(digits) == _SNAPSHOT_DIGITS and digits.isdigit():
        return int(digits)
    return None


def dynamics_snapshot_path(run_dir: str | Path, timesteps: int) -> Path:
    """Where the dynamics model at env step ``timesteps`` is kept."""
    return Path(run_dir) / DYNAMICS_SNAPSHOTS_DIR / dynamics_snapshot_name(timesteps)


def dynamics_snapshots(run_dir: str | Path) -> list[tuple[int, Path]]:
    """The dynamics snapshots of a run, ``(env step, path)`` in order of steps."""
    folder = Path(run_dir) / DYNAMICS_SNAPSHOTS_DIR
    found = []
    for path in folder.glob("step_*.pt") if folder.is_dir() else []:
        step = dynamics_snapshot_step(path.name)
        if step is not None:
            found.append((step, path))
    return sorted(found)


def is_run_directory(path: str | Path) -> bool:
    """Whether ``path`` holds a ``run.json``."""
    return (Path(path) / RUN_FILE).is_file()


KEPT_WITHOUT_CHECKPOINT = (
    "holds a finished run's results without its checkpoint (checkpoint/ is not committed, so "
    "a clone has none)"
)
"""What the messages say of a run :func:`kept_without_checkpoint` finds, after its path."""


def kept_without_checkpoint(path: str | Path) -> bool:
    """Whether ``path`` holds a finished run's results without its checkpoint folder.

    ``checkpoint/`` is git-ignored, so a clone (or a copy of the results) has the run's
    ``run.json``, evaluations and curves but no agent. Such a run is finished, not one that
    stopped before its first checkpoint: its curves are drawn and its evaluations reach its
    last step. Starting it again would replace those results.

    Example:
        >>> import tempfile
        >>> run = Path(tempfile.mkdtemp())
        >>> write_json(run / RUN_FILE, {"total_timesteps": 100})
        >>> kept_without_checkpoint(run)  # no evaluation yet: stopped before its first checkpoint
        False
        >>> last = dict.fromkeys(EVALUATION_COLUMNS, 100)  # an evaluation at step 100
        >>> append_row(run / EVALUATIONS_FILE, EVALUATION_COLUMNS, last)
        >>> (run / PLOT_FILE).touch()
        >>> kept_without_checkpoint(run)
        True
    """
    path = Path(path)
    if not (path / PLOT_FILE).is_file() or not (path / RUN_FILE).is_file():
        return False
    if any((path / name).exists() for name in (CHECKPOINT_DIR, OLD_CHECKPOINT_DIR)):
        return False
    try:
        total = json.loads((path / RUN_FILE).read_text()).get("total_timesteps")
        steps = read_csv(path / EVALUATIONS_FILE, EVALUATION_COLUMNS[:1])[0]
    except (OSError, ValueError, AttributeError):
        return False
    return isinstance(total, int) and len(steps) > 0 and int(steps.max()) >= total


def run_directories_below(folder: str | Path) -> list[Path]:
    """Every run directory under ``folder`` (itself included), sorted by path."""
    return sorted(meta.parent for meta in Path(folder).rglob(RUN_FILE) if meta.is_file())


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``run.json`` (or any JSON of the run) atomically, indented."""
    atomic_write_text(path, json.dumps(data, indent=2))


def append_row(path: Path, columns: Sequence[str], row: dict[str, Any]) -> None:
    """Append one row (its ``columns``, in order) to a CSV, with the header if it is new."""
    new = not path.exists()
    with open(path, "a", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=columns, lineterminator=_CSV_LINE_END)
        if new:
            writer.writeheader()
        writer.writerow({key: row[key] for key in columns})
        file.flush()


def csv_text(rows: Sequence[Sequence[str]]) -> str:
    """Rows as CSV text with the line ends of :func:`append_row` (for a file rewritten whole)."""
    text = io.StringIO()
    csv.writer(text, lineterminator=_CSV_LINE_END).writerows(rows)
    return text.getvalue()


def read_csv(path: Path, columns: Sequence[str]) -> list[np.ndarray]:
    """Columns of a CSV with a header, as arrays; a missing or empty file gives empty arrays.

    Integer columns (steps, counts) come as int64, the rest as float64 (``True``/``False`` as
    1/0). A last line without its newline that does not parse is taken as still being written
    and is skipped, so a live run can be read.

    Raises:
        RunDirectoryError: The file is not text, misses a column, or a row does not parse
            (the message names file, line and column).
    """
    try:
        text = path.read_text() if path.is_file() else ""
        rows = list(csv.reader(io.StringIO(text)))
    except (UnicodeDecodeError, csv.Error) as error:
        raise RunDirectoryError(f"{path} is not a readable CSV file: {error}") from None
    rows = [row for row in rows if any(cell.strip() for cell in row)]
    if not rows:
        return [np.zeros(0, np.int64 if c in _INTEGER_COLUMNS else np.float64) for c in columns]
    header = [cell.strip() for cell in rows[0]]
    missing = [column for column in columns if column not in header]
    if missing:
        raise RunDirectoryError(
            f"{path} misses column {', '.join(map(repr, missing))} (its header is "
            f"{','.join(header)!r}; expected {','.join(columns)})"
        )
    index = [header.index(column) for column in columns]
    parsed = []
    for number, row in enumerate(rows[1:], start=2):
        try:
            if len(row) != len(header):
                raise ValueError(f"{len(row)} fields where the header has {len(header)}")
            parsed.append(
                [_number(row[i], column) for i, column in zip(index, columns, strict=True)]
            )
        except ValueError as error:
            if number == len(rows) and not text.endswith("\n"):
                break  # the writer is still appending this line
            raise RunDirectoryError(f"{path}, line {number}: {error}") from None
    table = np.array(parsed, np.float64).reshape(len(parsed), len(columns))
    return [
        np.rint(table[:, i]).astype(np.int64) if column in _INTEGER_COLUMNS else table[:, i]
        for i, column in enumerate(columns)
    ]


def _number(cell: str, column: str) -> float:
    cell = cell.strip()
    if cell.lower() in ("true", "false"):
        return float(cell.lower() == "true")
    try:
        return float(cell)
    except ValueError:
        raise ValueError(f"column {column!r} holds {cell!r}, not a number") from None


# --------------------------------------------------------------------------- logs at a checkpoint


def _prefix_digest(path: Path, size: int) -> str:
    """SHA-256 of the first ``size`` bytes of ``path``."""
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        left = size
        while left > 0:
            block = file.read(min(left, 1 << 20))
            if not block:
                break
            digest.update(block)
            left -= len(block)
    return digest.hexdigest()


def log_records(run_dir: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """The size and SHA-256 of each of :data:`LOG_FILES` now (a missing file: 0 bytes), for a
    checkpoint's manifest.

    Example:
        >>> import tempfile
        >>> log_records(tempfile.mkdtemp())["episodes.csv"]["bytes"]
        0
    """
    records = {}
    for name in LOG_FILES:
        path = Path(run_dir) / name
        size = path.stat().st_size if path.is_file() else 0
        digest = _prefix_digest(path, size) if size else hashlib.sha256().hexdigest()
        records[name] = {"bytes": size, "sha256": digest}
    return records


def check_logs(run_dir: str | os.PathLike[str], records: Any, *, timesteps: Any = None) -> None:
    """Check that each file of ``records`` (:func:`log_records` of a checkpoint) still begins
    with the bytes it held then.

    Args:
        run_dir: The run directory.
        records: The manifest's records; anything else is a damaged manifest.
        timesteps: The checkpoint's step, for the message.

    Raises:
        RunDirectoryError: Naming the first file that is missing, shorter, or differs in those
            bytes (edited, damaged, or another run's), or records that are malformed.
    """
    at = f"the checkpoint at step {timesteps}" if timesteps is not None else "the checkpoint"
    if not isinstance(records, dict):
        raise RunDirectoryError(f"{at} records its CSV files malformed; the manifest is damaged")
    for name, record in records.items():
        path = Path(run_dir) / str(name)
        size = record.get("bytes") if isinstance(record, dict) else None
        digest = record.get("sha256") if isinstance(record, dict) else None
        if isinstance(size, bool) or not isinstance(size, int) or not isinstance(digest, str):
            raise RunDirectoryError(f"{at} records {name} malformed; the manifest is damaged")
        if size == 0:
            continue
        fix = "restore the file, or delete the run directory and train the run again"
        if not path.is_file():
            raise RunDirectoryError(
                f"{path} is missing, but {at} recorded {size} bytes of it (deleted or moved); {fix}"
            )
        held = path.stat().st_size
        if held < size:
            raise RunDirectoryError(
                f"{path} holds {held} bytes, fewer than the {size} {at} recorded: it was "
                f"truncated or emptied; {fix}"
            )
        if _prefix_digest(path, size) != digest:
            raise RunDirectoryError(
                f"{path} differs from what {at} recorded (the SHA-256 of its first {size} "
                f"bytes): it was edited, damaged or replaced by another run's file; {fix}"
            )


def cut_logs(run_dir: str | os.PathLike[str], records: dict[str, dict[str, Any]]) -> None:
    """Cut each file of ``records`` (checked by :func:`check_logs`) back to the bytes it held
    at the checkpoint, atomically: the rows logged after it, and a line a kill cut short, go.
    A file the checkpoint saw empty or absent is removed (its next row writes the header)."""
    for name, record in records.items():
        path = Path(run_dir) / name
        size = int(record["bytes"])
        if size == 0:
            path.unlink(missing_ok=True)
        elif path.stat().st_size != size:
            with open(path, "rb") as file:
                head = file.read(size)
            atomic_write(path, lambda f, data=head: f.write(data))


def verify_logs(run_dir: str | os.PathLike[str]) -> None:
    """:func:`check_logs` against the records of the run's latest checkpoint, if it has one
    with records (a run before its first checkpoint, or of an older jose_gym, passes; a
    damaged manifest is left to the checkpoint's readers, which name it).

    Raises:
        RunDirectoryError: As :func:`check_logs`.
    """
    for folder in (CHECKPOINT_DIR, OLD_CHECKPOINT_DIR):
        path = Path(run_dir) / folder / MANIFEST_FILE
        if not path.is_file():
            continue
        try:
            manifest = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, ValueError):
            return
        if isinstance(manifest, dict) and "logs" in manifest:
            check_logs(run_dir, manifest["logs"], timesteps=manifest.get("timesteps"))
        return
