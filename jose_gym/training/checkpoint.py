"""Checkpoints of a training run that resume it exactly, written atomically.

A checkpoint is a folder ``checkpoint/`` in the run directory:

| file | content |
|---|---|
| ``agent.zip`` | the Stable-Baselines3 save of the agent (networks, optimisers, counters) |
| ``vecnormalize.pkl`` | the observation normaliser's running statistics |
| ``replay.npz`` | the filled part of the replay buffer (PPO: its rollout buffer) |
| ``state.pkl`` | random states, episode snapshots, run bookkeeping (below) |

``state.pkl`` holds the RNG states (torch, numpy, python, the agent's action space), each
env's episode snapshot (:class:`~jose_gym.training.episodes.ReplayableEpisodes`) and the
run's counters.

It is written into a temporary folder beside it, then swapped in by two renames, so a crash
leaves either the previous checkpoint or the new one (``checkpoint.old/`` is picked up if the
crash fell between the renames).
"""

from __future__ import annotations

import os
import pickle
import random
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.buffers import BaseBuffer
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

__all__ = [
    "CHECKPOINT_DIR",
    "CheckpointError",
    "agent_buffer",
    "capture_rng",
    "checkpoint_path",
    "load_replay",
    "read_state",
    "restore_rng",
    "save_checkpoint",
    "save_replay",
]

CHECKPOINT_DIR = "checkpoint"
_OLD = "checkpoint.old"
AGENT_FILE = "agent.zip"
NORMALIZER_FILE = "vecnormalize.pkl"
REPLAY_FILE = "replay.npz"
STATE_FILE = "state.pkl"


class CheckpointError(RuntimeError):
    """A missing or unreadable checkpoint."""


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


def save_replay(buffer: BaseBuffer, path: Path) -> None:
    """Write the filled rows of a (dict) replay buffer and its position to ``path`` (npz)."""
    filled = buffer.buffer_size if buffer.full else buffer.pos
    arrays = {name: value[:filled] for name, value in _buffer_arrays(buffer).items()}
    with open(path, "wb") as file:
        np.savez(file, __pos=np.array(buffer.pos), __full=np.array(buffer.full), **arrays)


def load_replay(buffer: BaseBuffer, path: Path) -> None:
    """Fill a fresh buffer of the same layout from :func:`save_replay`'s file."""
    with np.load(path) as data:
        own = _buffer_arrays(buffer)
        for name, target in own.items():
            if name not in data:
                raise CheckpointError(f"{path} lacks replay array {name!r}")
            rows = data[name]
            if rows.shape[1:] != target.shape[1:] or rows.shape[0] > target.shape[0]:
                raise CheckpointError(
                    f"{path}: replay array {name!r} has shape {rows.shape}, the buffer "
                    f"{target.shape}; resume with the run's own settings"
                )
            target[: rows.shape[0]] = rows
        buffer.pos = int(data["__pos"])
        buffer.full = bool(data["__full"])


def _fsync_tree(folder: Path) -> None:
    for item in folder.iterdir():
        with open(item, "rb") as file:
            os.fsync(file.fileno())


def save_checkpoint(run_dir: Path, agent: BaseAlgorithm, state: dict[str, Any]) -> Path:
    """Write the agent, its normaliser, its replay buffer and ``state`` atomically.

    Args:
        run_dir: The run directory.
        agent: The agent (its env must be a ``VecNormalize``).
        state: Picklable bookkeeping (RNG states, episode snapshots, counters).

    Returns:
        The checkpoint folder.
    """
    run_dir = Path(run_dir)
    final, old = run_dir / CHECKPOINT_DIR, run_dir / _OLD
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
        _fsync_tree(staging)
        os.chmod(staging, 0o755)
        if old.exists():
            shutil.rmtree(old)
        if final.exists():
            os.replace(final, old)
        os.replace(staging, final)
        if old.exists():
            shutil.rmtree(old)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return final


def checkpoint_path(run_dir: Path) -> Path:
    """The run's checkpoint folder (or the previous one, if a swap was interrupted).

    Raises:
        CheckpointError: If the run has no complete checkpoint.
    """
    for name in (CHECKPOINT_DIR, _OLD):
        folder = Path(run_dir) / name
        if all((folder / f).is_file() for f in (AGENT_FILE, NORMALIZER_FILE, STATE_FILE)):
            return folder
    raise CheckpointError(
        f"{run_dir} has no complete checkpoint (expected {CHECKPOINT_DIR}/ with {AGENT_FILE}, "
        f"{NORMALIZER_FILE}, {STATE_FILE}); the run stopped before its first checkpoint: start "
        "it again"
    )


def read_state(folder: Path) -> dict[str, Any]:
    """The ``state.pkl`` of a checkpoint folder."""
    try:
        with open(folder / STATE_FILE, "rb") as file:
            return pickle.load(file)
    except (OSError, pickle.UnpicklingError, EOFError) as error:
        raise CheckpointError(f"cannot read {folder / STATE_FILE}: {error}") from error
