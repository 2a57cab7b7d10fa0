"""Checkpoints of a training run that resume it exactly, written atomically and checksummed.

A checkpoint is a folder ``checkpoint/`` in the run directory:

| file | content |
|---|---|
| ``agent.zip`` | the Stable-Baselines3 save of the agent (networks, optimisers, counters) |
| ``vecnormalize.pkl`` | the observation normaliser's running statistics |
| ``replay.npz`` | the filled part of the replay buffer (PPO: its rollout buffer) |
| ``state.pkl`` | random states, episode snapshots, run bookkeeping (below) |
| ``manifold.pt`` | only with an online manifold (``--learn-manifold``): its whole state |
| | (:mod:`~jose_gym.experiments.online_manifold`) |
| ``manifest.json`` | the run's id and the SHA-256 of every file above (and of the run's |
| | ``synergies.npz``, for SAR / SD-SAR), the size and SHA-256 of the run's CSVs then |
| | (:func:`~jose_gym.experiments.run_directory.log_records`), and its own, written last |

``state.pkl`` holds the RNG states (torch, numpy, python, the agent's action space), each
env's episode snapshot (:class:`~jose_gym.experiments.episodes.ReplayableEpisodes`) and the
run's counters.

It is written into a temporary folder ``.checkpoint-*.tmp`` beside it, then swapped in by
renames, so a crash leaves either the previous checkpoint or the new one: the previous one
is moved to ``checkpoint.old/`` (picked up if the crash fell between the renames), the new
one renamed into place, and only then is ``checkpoint.old/`` removed (renamed into a
temporary folder first, so a kill while it is being deleted leaves no half-deleted checkpoint
folder). Temporary folders that a killed process left behind are removed by the next save (and
by a resume).

Before a checkpoint is read, :func:`verify_checkpoint` compares each file it needs with the
manifest, so a truncated, bit-flipped or swapped file is named before anything unpickles it
(checkpoints written before the manifest existed are read without this check).
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import random
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import BaseBuffer
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

from jose_gym.experiments.run_directory import (
    CHECKPOINT_DIR,
    LOG_FILES,
    MANIFEST_FILE,
    OLD_CHECKPOINT_DIR,
    log_records,
)

__all__ = [
    "CheckpointError",
    "NoCheckpointError",
    "agent_buffer",
    "capture_rng",
    "checkpoint_logs",
    "checkpoint_path",
    "has_checkpoint",
    "load_replay",
    "read_state",
    "reading",
    "remove_staging",
    "restore_rng",
    "save_checkpoint",
    "save_replay",
    "verify_checkpoint",
]

AGENT_FILE = "agent.zip"
NORMALIZER_FILE = "vecnormalize.pkl"
REPLAY_FILE = "replay.npz"
STATE_FILE = "state.pkl"
MANIFOLD_FILE = "manifold.pt"
"""A latent run's online manifold (:mod:`~jose_gym.experiments.online_manifold`), written only
for one that fine-tunes it; such a run reads it beside :data:`LOAD_FILES` or
:data:`RESUME_FILES`."""
LOAD_FILES = (AGENT_FILE, NORMALIZER_FILE, STATE_FILE)
"""The files an evaluation reads; a resume reads :data:`RESUME_FILES`."""
RESUME_FILES = (*LOAD_FILES, REPLAY_FILE)
STAGING_GLOB = ".checkpoint-*.tmp"
_MANIFEST_FORMAT = "jose_gym.run-checkpoint"
_START_AGAIN = "to start the run over, delete {folder} and run the same jose train command again"


class CheckpointError(RuntimeError):
    """A missing, incomplete, damaged or unreadable checkpoint; the message names the file."""


class NoCheckpointError(CheckpointError):
    """A run directory without any checkpoint folder: the run stopped before its first."""


def _one_line(error: BaseException, limit: int = 300) -> str:
    """``Type: message`` of an exception on one line, at most ``limit`` characters."""
    text = " ".join(f"{type(error).__name__}: {error}".split())
    return text if len(text) <= limit else text[: limit - 1] + "…"


@contextmanager
def reading(path: Path, what: str) -> Iterator[None]:
    """Turn any error raised while reading ``path`` into a :class:`CheckpointError` naming it.

    Loading a checkpoint file runs Stable-Baselines3's, numpy's or pickle's readers, which
    raise many types on a damaged file (``AssertionError``, ``UnpicklingError``,
    ``BadZipFile``, ``EOFError``, ``KeyError`` ...); the message gives the file, the problem
    and the way out.

    Args:
        path: The file being read.
        what: What it holds, for the message (``"the agent"``).
    """
    try:
        yield
    except CheckpointError:
        raise
    except Exception as error:
        folder = path.parent
        raise CheckpointError(
            f"cannot read {what} from {path}: {_one_line(error)}; the file is damaged or "
            f"belongs to another run (restore it, or {_START_AGAIN.format(folder=folder)})"
        ) from error


def agent_buffer(agent: BaseAlgorithm) -> BaseBuffer:
    """The buffer a checkpoint keeps: the replay buffer, or an on-policy agent's rollout."""
    return agent.replay_buffer if isinstance(agent, OffPolicyAlgorithm) else agent.rollout_buffer


def capture_rng(agent: BaseAlgorithm) -> dict[str, Any]:
    """The random states a run consumes: torch (CPU and CUDA), numpy, python, action space."""
    state = {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),  # noqa: NPY002  (Stable-Baselines3 samples with it)
        "python": random.getstate(),
        "action_space": agent.action_space.np_random.bit_generator.state,
    }
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def restore_rng(agent: BaseAlgorithm, state: dict[str, Any]) -> None:
    """Put back the random states of :func:`capture_rng`."""
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])  # noqa: NPY002
    random.setstate(state["python"])
    agent.action_space.np_random.bit_generator.state = state["action_space"]
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _buffer_arrays(buffer: BaseBuffer) -> dict[str, np.ndarray]:
    arrays = {}
    for name, value in vars(buffer).items():
        if isinstance(value, np.ndarray):
            arrays[name] = value
        elif isinstance(value, dict) and all(isinstance(v, np.ndarray) for v in value.values()):
            arrays.update({f"{name}/{key}": v for key, v in value.items()})
    return arrays


def _flattened_shape(shape: tuple[int, ...]) -> tuple[int, ...]:
    """The shape ``BaseBuffer.swap_and_flatten`` gives an array of ``shape``."""
    shape = (*shape, 1) if len(shape) < 3 else shape
    return (shape[0] * shape[1], *shape[2:])


def _set_array(buffer: BaseBuffer, name: str, value: np.ndarray) -> None:
    """Replace the array ``name`` of :func:`_buffer_arrays` (``"observations/key"``: a dict's)."""
    attribute, _, key = name.partition("/")
    if key:
        getattr(buffer, attribute)[key] = value
    else:
        setattr(buffer, attribute, value)


def save_replay(buffer: BaseBuffer, path: Path) -> None:
    """Write the filled rows of a (dict) replay buffer and its position to ``path`` (npz).

    A rollout buffer that PPO has trained on holds most of its arrays flattened
    (``generator_ready``: Stable-Baselines3's ``get`` swaps and flattens them, as a run's last
    checkpoint sees them): they are written whole, and flagged, so that :func:`load_replay`
    restores them so.
    """
    ready = bool(getattr(buffer, "generator_ready", False))
    filled = buffer.buffer_size if buffer.full else buffer.pos
    arrays = {
        name: value if ready else value[:filled] for name, value in _buffer_arrays(buffer).items()
    }
    with open(path, "wb") as file:
        np.savez(
            file,
            __pos=np.array(buffer.pos),
            __full=np.array(buffer.full),
            __generator_ready=np.array(ready),
            **arrays,
        )


def load_replay(buffer: BaseBuffer, path: Path) -> None:
    """Fill a fresh buffer of the same layout from :func:`save_replay`'s file.

    Raises:
        CheckpointError: If the file is missing, unreadable or of another layout.
    """
    if not path.is_file():
        raise CheckpointError(
            f"{path} is missing: the checkpoint has no replay buffer to resume from (restore "
            f"the file, or {_START_AGAIN.format(folder=path.parent)})"
        )
    with reading(path, "the replay buffer"), np.load(path) as data:
        flattened = "__generator_ready" in data.files and bool(data["__generator_ready"])
        own = _buffer_arrays(buffer)
        for name, target in own.items():
            if name not in data:
                raise CheckpointError(f"{path} lacks replay array {name!r}")
            rows = data[name]
            if flattened and rows.shape == _flattened_shape(target.shape) != target.shape:
                _set_array(buffer, name, rows.astype(target.dtype))  # one get() flattened
                continue
            if rows.shape[1:] != target.shape[1:] or rows.shape[0] > target.shape[0]:
                raise CheckpointError(
                    f"{path}: replay array {name!r} has shape {rows.shape}, the buffer "
                    f"{target.shape}; resume with the run's own settings"
                )
            target[: rows.shape[0]] = rows
        buffer.pos = int(data["__pos"])
        buffer.full = bool(data["__full"])
        if flattened:
            buffer.generator_ready = True


def _fsync_tree(folder: Path) -> None:
    for item in folder.iterdir():
        with open(item, "rb") as file:
            os.fsync(file.fileno())


def _fsync_dir(folder: Path) -> None:
    """Make the renames inside ``folder`` durable (where the platform allows it)."""
    try:
        handle = os.open(folder, os.O_RDONLY)
    except OSError:  # e.g. Windows: directories cannot be opened
        return
    try:
        os.fsync(handle)
    except OSError:
        pass
    finally:
        os.close(handle)


def _durable_log_records(run_dir: Path) -> dict[str, Any]:
    """:func:`~jose_gym.experiments.run_directory.log_records`, after the CSVs are fsynced: the
    bytes a checkpoint records must survive a power cut, as the checkpoint does."""
    for name in LOG_FILES:
        path = run_dir / name
        if path.is_file():
            with open(path, "ab") as file:  # writable: Windows fsyncs only those
                os.fsync(file.fileno())
    return log_records(run_dir)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def remove_staging(run_dir: Path) -> list[Path]:
    """Remove the temporary ``.checkpoint-*.tmp`` folders a killed save left in ``run_dir``.

    Only one process may write a run at a time, so any such folder is stale.

    Returns:
        The folders removed.
    """
    stale = sorted(Path(run_dir).glob(STAGING_GLOB))
    for path in stale:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
    return stale


def _set_aside(run_dir: Path, folder: Path) -> Path:
    """Move a checkpoint folder into a new staging folder (one rename) and return the latter:
    deleting that takes many steps, and a kill among them must leave a staging folder (the
    next save or resume removes it), never a half-deleted ``checkpoint.old/``."""
    aside = Path(tempfile.mkdtemp(dir=run_dir, prefix=".checkpoint-", suffix=".tmp"))
    os.replace(folder, aside / folder.name)
    return aside


def _swap_in(run_dir: Path, staging: Path) -> Path:
    """Rename ``staging`` to ``checkpoint/``, never deleting a checkpoint before its successor
    is in place (module docs)."""
    final, old = run_dir / CHECKPOINT_DIR, run_dir / OLD_CHECKPOINT_DIR
    leftovers = []
    if final.exists():
        if old.exists():  # an interrupted swap's leftover: checkpoint/ is the newer one
            leftovers.append(_set_aside(run_dir, old))
        os.replace(final, old)
    os.replace(staging, final)
    _fsync_dir(run_dir)
    if old.exists():
        leftovers.append(_set_aside(run_dir, old))
    for folder in leftovers:
        shutil.rmtree(folder)
    return final


def save_checkpoint(
    run_dir: Path,
    agent: BaseAlgorithm,
    state: dict[str, Any],
    *,
    run_id: str | None = None,
    run_files: Iterable[str] = (),
    extra_files: Mapping[str, Callable[[BinaryIO], None]] | None = None,
) -> Path:
    """Write the agent, its normaliser, its replay buffer, ``state`` and a manifest atomically.

    Args:
        run_dir: The run directory.
        agent: The agent (its env must be a ``VecNormalize``).
        state: Picklable bookkeeping (RNG states, episode snapshots, counters).
        run_id: The run's id (``run.json``), recorded in the manifest.
        run_files: Files of ``run_dir`` the checkpoint depends on (``synergies.npz``), whose
            SHA-256 the manifest records as well.
        extra_files: More files of the checkpoint, by name, each written by its function
            into the open file (:data:`MANIFOLD_FILE`); the manifest lists them with the rest.

    Returns:
        The checkpoint folder.
    """
    run_dir = Path(run_dir)
    remove_staging(run_dir)
    staging = Path(tempfile.mkdtemp(dir=run_dir, prefix=".checkpoint-", suffix=".tmp"))
    try:
        agent.save(staging / AGENT_FILE, exclude=["replay_buffer", "rollout_buffer"])
        normalizer = agent.get_vec_normalize_env()
        if not isinstance(normalizer, VecNormalize):
            raise TypeError("save_checkpoint needs an agent trained on a VecNormalize env")
        normalizer.save(staging / NORMALIZER_FILE)
        save_replay(agent_buffer(agent), staging / REPLAY_FILE)
        with open(staging / STATE_FILE, "wb") as file:
            pickle.dump(state, file)
        extra_files = dict(extra_files or {})
        for name, write in extra_files.items():
            with open(staging / name, "wb") as file:
                write(file)
        manifest = {
            "format": _MANIFEST_FORMAT,
            "version": 1,
            "run_id": run_id,
            "timesteps": int(agent.num_timesteps),
            "files": {name: _sha256(staging / name) for name in (*RESUME_FILES, *extra_files)},
            "run_files": {name: _sha256(run_dir / name) for name in run_files},
            "logs": _durable_log_records(run_dir),
        }
        manifest["sha256"] = _manifest_digest(manifest)
        (staging / MANIFEST_FILE).write_text(json.dumps(manifest, indent=2))
        _fsync_tree(staging)
        os.chmod(staging, 0o755)
        return _swap_in(run_dir, staging)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def has_checkpoint(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a checkpoint folder (complete or not)."""
    return any((Path(run_dir) / name).exists() for name in (CHECKPOINT_DIR, OLD_CHECKPOINT_DIR))


def checkpoint_path(run_dir: Path, files: Iterable[str] = LOAD_FILES) -> Path:
    """The run's checkpoint folder (or the previous one, if a swap was interrupted).

    Args:
        run_dir: The run directory.
        files: The files the caller needs (default :data:`LOAD_FILES`).

    Raises:
        NoCheckpointError: If the run has no checkpoint folder at all.
        CheckpointError: If no folder holds every file of ``files``; names the missing one.
    """
    files = tuple(files)
    folders = [Path(run_dir) / name for name in (CHECKPOINT_DIR, OLD_CHECKPOINT_DIR)]
    for folder in folders:
        if all((folder / f).is_file() for f in files):
            return folder
    for folder in folders:
        if folder.is_dir():
            missing = next(f for f in files if not (folder / f).is_file())
            raise CheckpointError(
                f"{folder / missing} is missing: the checkpoint in {folder} is incomplete "
                f"(deleted or moved); restore the file, or {_START_AGAIN.format(folder=folder)}"
            )
    raise NoCheckpointError(
        f"{run_dir} has no checkpoint (expected {CHECKPOINT_DIR}/ with {', '.join(files)}): "
        "the run stopped before its first checkpoint, so there is nothing to resume"
    )


def _manifest_digest(manifest: Mapping[str, Any]) -> str:
    """SHA-256 of a manifest's entries (all but its own ``sha256``), as canonical JSON."""
    body = {key: value for key, value in manifest.items() if key != "sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()


def _read_manifest(folder: Path) -> dict[str, Any] | None:
    path = folder / MANIFEST_FILE
    if not path.exists():
        return None  # a checkpoint written before manifests existed
    with reading(path, "the checkpoint manifest"):
        manifest = json.loads(path.read_text())
        if not isinstance(manifest, dict) or manifest.get("format") != _MANIFEST_FORMAT:
            raise ValueError("not a jose_gym checkpoint manifest")
        if manifest.get("sha256") != _manifest_digest(manifest):
            raise ValueError("its own SHA-256 does not match its entries (the file was changed)")
        if not isinstance(manifest.get("files"), dict):
            raise ValueError("it lists no files")
    return manifest


def verify_checkpoint(
    folder: Path, files: Iterable[str], *, run_id: str | None = None, run_files: Iterable[str] = ()
) -> None:
    """Compare ``files`` of a checkpoint folder (and ``run_files`` of its run directory) with
    the SHA-256 its manifest recorded, and the manifest's run id with ``run_id``.

    A checkpoint without a manifest passes unchecked when ``run_id`` is ``None`` (a run
    written by an older jose_gym, whose ``run.json`` has no id); otherwise the manifest must
    be there.

    Raises:
        CheckpointError: Naming the first file that differs, or the manifest if it is damaged
            or belongs to another run.
    """
    folder = Path(folder)
    manifest = _read_manifest(folder)
    if manifest is None:
        if run_id is None:
            return
        raise CheckpointError(
            f"{folder / MANIFEST_FILE} is missing: the checkpoint's files cannot be checked "
            f"(deleted or moved); restore it, or {_START_AGAIN.format(folder=folder)}"
        )
    recorded_id = manifest.get("run_id")
    if run_id is not None and recorded_id is not None and recorded_id != run_id:
        raise CheckpointError(
            f"{folder / MANIFEST_FILE} belongs to run {recorded_id}, but run.json to run "
            f"{run_id}: run.json or the checkpoint was replaced by another run's; put back "
            "this run's own files"
        )
    checks = [(folder / name, manifest["files"].get(name)) for name in files]
    run_digests = manifest.get("run_files") or {}
    checks += [(folder.parent / name, run_digests.get(name)) for name in run_files]
    for path, digest in checks:
        if digest is None:
            continue  # not recorded
        if not path.is_file():
            raise CheckpointError(
                f"{path} is missing (the checkpoint's manifest lists it); restore the file, or "
                f"{_START_AGAIN.format(folder=folder)}"
            )
        if _sha256(path) != digest:
            raise CheckpointError(
                f"{path} is damaged: its SHA-256 differs from the one recorded when the "
                "checkpoint was written (truncated, overwritten, or replaced by another run's "
                f"file); restore it, or {_START_AGAIN.format(folder=folder)}"
            )


def checkpoint_logs(folder: Path) -> dict[str, Any] | None:
    """The CSV records (:func:`~jose_gym.experiments.run_directory.log_records`) of a
    checkpoint's manifest, read and its own SHA-256 checked; ``None`` for a checkpoint without
    them (no manifest, or one of an older jose_gym).

    Raises:
        CheckpointError: If the manifest is damaged.
    """
    manifest = _read_manifest(Path(folder))
    if manifest is None or "logs" not in manifest:
        return None
    return manifest["logs"]


_STATE_KEYS: Mapping[str, type | tuple[type, ...]] = {
    "timesteps": int,
    "pending_train": bool,
    "rng": dict,
    "episodes": list,
}


def read_state(folder: Path, required: Mapping[str, Any] = _STATE_KEYS) -> dict[str, Any]:
    """The ``state.pkl`` of a checkpoint folder, with its ``required`` keys' types checked.

    Raises:
        CheckpointError: If the file is unreadable or lacks a key; names the file.
    """
    path = folder / STATE_FILE
    with reading(path, "the run state"), open(path, "rb") as file:
        state = pickle.load(file)
    if not isinstance(state, dict):
        raise CheckpointError(
            f"{path} holds a {type(state).__name__}, not a run state; the file is damaged "
            f"(restore it, or {_START_AGAIN.format(folder=folder)})"
        )
    for key, kind in required.items():
        value = state.get(key)
        if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
            raise CheckpointError(
                f"{path} lacks a valid {key!r} entry (found {type(value).__name__}); the file "
                f"is damaged (restore it, or {_START_AGAIN.format(folder=folder)})"
            )
    return state
