"""A run's checkpoint read back: verified, its envs rebuilt and its agent loaded.

:func:`open_checkpoint` finds the checkpoint folder and checks every file the caller will
read (:func:`~jose_gym.experiments.checkpoint.verify_checkpoint`); :func:`restore` compares
the settings it was written with to ``run.json``'s, rebuilds the envs (for a resume: the run's
``n_envs`` sub-envs, each from its episode snapshot, and a manifold fine-tuned online from its
``manifold.pt``; for an evaluation: one env) and loads the normaliser and the agent. A resume
then puts back the normaliser's running returns (:func:`restore_normalizer_returns`) and runs
the training round that was due when the checkpoint was taken (:func:`train_due`), so that it
goes on as the uninterrupted run (:func:`~jose_gym.experiments.run.resume_run`).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

from jose_gym.baselines.sar import SARSynergies
from jose_gym.baselines.sdsar_synergies import SDSARSynergies
from jose_gym.experiments import checkpoint as ckpt
from jose_gym.experiments import online_manifold
from jose_gym.experiments.plan import RunPlan
from jose_gym.experiments.run_directory import (
    KEPT_WITHOUT_CHECKPOINT,
    RUN_FILE,
    kept_without_checkpoint,
)
from jose_gym.experiments.run_spec import RunError, RunSpec
from jose_gym.experiments.run_synergies import saved_synergies

__all__ = ["open_checkpoint", "restore", "restore_normalizer_returns", "train_due"]


def _checkpoint_folder(run_dir: Path, meta: dict[str, Any], files: Sequence[str], why: str) -> Path:
    """The checkpoint folder holding ``files``; a run without one gets a message saying how
    to start it again (its recorded command), and a finished run kept without it (a clone's)
    one saying where its results are and how to train it again beside them."""
    try:
        return ckpt.checkpoint_path(run_dir, files)
    except ckpt.NoCheckpointError as error:
        command = meta.get("command")
        again = f": {command}" if isinstance(command, str) and command else ""
        if kept_without_checkpoint(run_dir):
            raise RunError(
                f"{run_dir} {KEPT_WITHOUT_CHECKPOINT}; {why}. Its evaluations and curves are "
                "there to read; to get its agent, train it again into another --out with its "
                f"command{again}"
            ) from error
        raise RunError(
            f"{error}; {why}. Start it again with the same command, which replaces it{again}"
        ) from error


def _check_recorded_spec(folder: Path, spec: RunSpec, state: dict[str, Any]) -> None:
    """Compare ``run.json``'s settings with those the checkpoint was written with."""
    recorded = state.get("spec")
    if not isinstance(recorded, dict):
        return  # a checkpoint from before the settings were recorded
    own = json.loads(json.dumps(spec.to_json()))
    theirs = json.loads(json.dumps(recorded))
    differ = [k for k in own if k in theirs and k != "label" and own[k] != theirs[k]]
    if differ:
        details = "; ".join(
            f"{k}: {own[k]!r} in {RUN_FILE}, {theirs[k]!r} in the checkpoint" for k in differ[:3]
        )
        raise RunError(
            f"{folder.parent / RUN_FILE} does not match the settings recorded in "
            f"{folder / ckpt.STATE_FILE} ({details}): one of them was edited or replaced by "
            "another run's file; put back the run's own files"
        )


def restore(
    folder: Path,
    plan: RunPlan,
    synergies: SARSynergies | SDSARSynergies | None,
    *,
    device: str,
    exact: bool,
) -> tuple[BaseAlgorithm, dict[str, Any]]:
    """Rebuild the envs and load the agent of a (verified) checkpoint folder.

    ``exact`` (a resume): the run's ``n_envs`` sub-envs, each rebuilt from its snapshot;
    otherwise (an evaluation) one env in this process.

    Raises:
        CheckpointError: If a file of the checkpoint is damaged or another run's (the message
            names it).
        RunError: If the settings differ from those it was written with, or the envs cannot
            be built.
    """
    spec = plan.spec
    state = ckpt.read_state(folder)
    _check_recorded_spec(folder, spec, state)
    if not state["episodes"]:
        raise ckpt.CheckpointError(f"{folder / ckpt.STATE_FILE} records no env; it is damaged")
    if exact and len(state["episodes"]) != spec.n_envs:
        raise ckpt.CheckpointError(
            f"{folder / ckpt.STATE_FILE} holds {len(state['episodes'])} episode snapshots but "
            f"the run has n_envs {spec.n_envs}: the file is damaged or another run's; restore "
            "the run's own files"
        )

    venv = plan.sub_envs(synergies, n_envs=spec.n_envs if exact else 1)
    try:
        with ckpt.reading(folder / ckpt.NORMALIZER_FILE, "the observation normaliser"):
            env = VecNormalize.load(str(folder / ckpt.NORMALIZER_FILE), venv)
        with ckpt.reading(folder / ckpt.AGENT_FILE, f"the {spec.algo} agent"):
            agent = plan.load_agent(
                folder / ckpt.AGENT_FILE, env, device=device, force_reset=not exact
            )
        if agent.num_timesteps != state["timesteps"]:
            raise ckpt.CheckpointError(
                f"{folder / ckpt.AGENT_FILE} is at {agent.num_timesteps} steps but "
                f"{folder / ckpt.STATE_FILE} at {state['timesteps']}: the checkpoint mixes "
                "files of different saves or runs; restore its own files"
            )
        if exact:
            manifolds = None
            if plan.learns_manifold:  # an online manifold: its episode and state (module docs)
                manifolds = online_manifold.read_states(folder / ckpt.MANIFOLD_FILE, spec.n_envs)
            with ckpt.reading(folder / ckpt.STATE_FILE, "the episode snapshots"):
                online_manifold.restore_episodes(venv, state["episodes"], manifolds)
    except BaseException:
        venv.close()
        raise
    return agent, state


def open_checkpoint(
    run_dir: Path, plan: RunPlan, meta: dict[str, Any], files: Sequence[str], why: str
) -> tuple[Path, SARSynergies | SDSARSynergies | None]:
    """The verified checkpoint folder holding ``files`` and the run's synergies.

    Args:
        run_dir: The run directory.
        plan: The run's plan.
        meta: Its ``run.json``.
        files: The checkpoint files the caller reads
            (:data:`~jose_gym.experiments.checkpoint.RESUME_FILES` or ``LOAD_FILES``).
        why: What a run without a checkpoint cannot give (for the message).

    Raises:
        CheckpointError: If a file is missing, damaged or another run's.
        RunError: If there is no checkpoint (the message gives the command that starts the
            run again), or the synergies cannot be read.
    """
    folder = _checkpoint_folder(run_dir, meta, files, why)
    ckpt.verify_checkpoint(folder, files, run_id=meta.get("run_id"), run_files=plan.run_files)
    return folder, saved_synergies(run_dir, plan)


def restore_normalizer_returns(agent: BaseAlgorithm, state: dict[str, Any], folder: Path) -> None:
    """Put back VecNormalize's running discounted returns (a checkpoint of an older jose_gym
    has none: they stay at 0, as its resume always did)."""
    returns = state.get("normalizer_returns")
    normalizer = agent.get_vec_normalize_env()
    if returns is None or normalizer is None:
        return
    returns = np.asarray(returns)
    if returns.shape != normalizer.returns.shape:
        raise RunError(
            f"{folder / ckpt.STATE_FILE} holds normaliser returns of shape {returns.shape}, the "
            f"run's {normalizer.returns.shape}: the file is damaged or another run's; restore "
            "the run's own files"
        )
    normalizer.returns = returns.astype(normalizer.returns.dtype, copy=True)


def train_due(agent: BaseAlgorithm, round_steps: int | None) -> None:
    """The training round that followed the checkpoint's rollout in the uninterrupted run.

    ``round_steps``: the env steps of that rollout, which ``gradient_steps=-1`` (as many
    gradient steps as env steps collected) trains on; a checkpoint without them (older)
    takes ``train_freq`` vector steps.
    """
    if isinstance(agent, OnPolicyAlgorithm):  # PPO: progress, then the rollout's update
        agent._update_current_progress_remaining(agent.num_timesteps, agent._total_timesteps)
        agent.train()
    elif agent.num_timesteps > agent.learning_starts:
        steps = agent.gradient_steps
        if steps < 0:
            steps = round_steps or agent.train_freq.frequency * agent.n_envs
        if steps > 0:
            agent.train(batch_size=agent.batch_size, gradient_steps=steps)
