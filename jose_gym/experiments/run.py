"""A training run on disk: start, log, evaluate, checkpoint, resume exactly, load for evaluation.

A run directory is written in the format of :mod:`jose_gym.experiments.run_directory` (its
names, columns and line ends): ``run.json`` holds the :class:`RunSpec`, the command and, for a
latent id, what the manifold was (``"manifold"``: shipped or given, frozen or fine-tuned online
with its settings), and how many numbers the policy chose a step (``"policy_action_dim"``,
:func:`policy_action_dim`: the ``k`` of ``rank="auto"``, JoSEPi's latents); JoSEPi runs also
keep their dynamics model at every checkpoint in ``dynamics_snapshots/``, and a latent env's
online manifold (``--learn-manifold``) is part of each checkpoint
(:mod:`~jose_gym.experiments.online_manifold`).

Checkpoints are taken at the end of a rollout (the first at or past every
``checkpoint_freq`` env steps, and at the end); :func:`resume_run` rebuilds the envs from
their episode snapshots, reloads the agent, its replay (or, for PPO, rollout) buffer,
normaliser and random states, runs the training round that was due, and continues: the
resumed run is the uninterrupted one, step for step (the CSVs too, byte for byte: every line
ends in ``\n``). Evaluations likewise come at the first rollout end at or past each multiple
of ``eval_freq``.

A run of ``n_envs`` sub-envs (``jose train --n-envs N``) steps them in worker processes
(:mod:`jose_gym.experiments.parallel`); every count is one of env steps over all of them
(``total_timesteps``, which ``n_envs`` must divide, the frequencies and the ``timesteps``
columns: an episode row holds the env steps of the run when it ended, and sub-envs that end an
episode on the same vector step log one row each, in sub-env order). Its checkpoints hold one
episode snapshot per sub-env (each has its own episode stream, seeded from the run's seed and
its index), the replay buffer of all of them, and the normaliser of their shared
observation statistics; a resume rebuilds every sub-env in its worker, in parallel, and goes
on as the uninterrupted run would. ``run.json`` records ``n_envs`` and a resume takes the
run's own: another count is refused (:func:`resume_run`), as the buffer, the normaliser and
the episode streams are laid out for it. Evaluations run on one env in the main process, as
with one env, so that they see the same episodes for any ``n_envs``.

``run.json`` records a random run id that each checkpoint's manifest repeats, and each
checkpoint records the run's settings, so a run file swapped with another run's, edited, or
damaged is named before anything is loaded (:class:`RunError`). The manifest also records the
size and SHA-256 of ``evaluations.csv`` and ``episodes.csv`` at the checkpoint: a resume
names a CSV that is gone, shorter, or differs in those bytes, and cuts each back to them (the
rows logged after the checkpoint, and a line a kill cut short, go). A run killed before its first
checkpoint cannot be resumed (there is nothing to resume from); :func:`start_run` into the
same directory starts it again, replacing its files (only while it holds no checkpoint
folder).

The work is split by job: :mod:`~jose_gym.experiments.run_spec` (:class:`RunSpec` and
``run.json``), :mod:`~jose_gym.experiments.plan` (the spec resolved once into the algorithm,
the env recipe and the agent's settings that every env and agent of the run is built from),
:mod:`~jose_gym.experiments.session` (the training session: logs, evaluations, checkpoints),
:mod:`~jose_gym.experiments.resume` (a checkpoint verified and restored),
:mod:`~jose_gym.experiments.run_logs` (the CSVs cut back on resume) and
:mod:`~jose_gym.experiments.run_synergies` (SAR / SD-SAR's synergies); this module starts,
resumes and loads runs from them.

Example:
    >>> import tempfile
    >>> spec = RunSpec("MuscleFinger", "sac", seed=0, total_timesteps=300, eval_freq=150,
    ...                eval_episodes=1, checkpoint_freq=150,
    ...                agent_kwargs={"learning_starts": 100, "batch_size": 32,
    ...                              "policy_kwargs": {"net_arch": [32]}})
    >>> run_dir = start_run(Path(tempfile.mkdtemp()) / "run", spec, progress=False)
    >>> sorted(p.name for p in run_dir.iterdir())  # doctest: +NORMALIZE_WHITESPACE
    ['checkpoint', 'episodes.csv', 'evaluations.csv', 'learning_curves.png', 'logs',
     'run.json']
"""

from __future__ import annotations

import math
import os
import shlex
import shutil
import time
import uuid
from collections.abc import Sequence
from pathlib import Path

import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecNormalize, sync_envs_normalization

from jose_gym.baselines.synergy_wrappers import save_synergies
from jose_gym.experiments import checkpoint as ckpt
from jose_gym.experiments import online_manifold
from jose_gym.experiments.evaluation import evaluate  # noqa: F401
from jose_gym.experiments.online_manifold import manifold_record
from jose_gym.experiments.plan import EVALUATION_SEED_OFFSET, RunPlan, resolve_plan  # noqa: F401
from jose_gym.experiments.resume import (
    open_checkpoint,
    restore,
    restore_normalizer_returns,
    train_due,
)
from jose_gym.experiments.run_directory import (
    DYNAMICS_SNAPSHOTS_DIR,
    EPISODES_FILE,
    EVALUATIONS_FILE,
    KEPT_WITHOUT_CHECKPOINT,
    LEGACY_SYNERGIES_FILE,
    LOGS_DIR,
    PLOT_FILE,
    RUN_FILE,
    SYNERGIES_FILE,
    kept_without_checkpoint,
    write_json,
)
from jose_gym.experiments.run_logs import checked_logs, cut_back_logs, make_logger
from jose_gym.experiments.run_logs import truncate_rows as _truncate_rows  # noqa: F401
from jose_gym.experiments.run_spec import RunError, RunSpec, read_run, read_spec
from jose_gym.experiments.run_synergies import fit_synergies
from jose_gym.experiments.session import SessionCallback as _RunCallback  # noqa: F401
from jose_gym.experiments.session import TrainingSession
from jose_gym.experiments.session import TrainingSession as _Session  # noqa: F401

# The imports marked noqa keep what was importable from here before the split: jose eval and
# jose video take EVALUATION_SEED_OFFSET, benchmarks and tests patch _Session and _RunCallback.
__all__ = [
    "FALLBACK_WARNING_SHARE",
    "RunError",
    "RunSpec",
    "fallback_warning",
    "load_trained",
    "policy_action_dim",
    "read_spec",
    "resume_run",
    "start_run",
    "stopped_before_checkpoint",
    "trained_manifold",
]

FALLBACK_WARNING_SHARE = 0.1
"""Share of JoSEPi's policy steps on the precoder's fallback basis above which
:func:`fallback_warning` speaks. A healthy manifold falls back (almost) never; past one step in
ten the policy acts on a fixed random basis for a large part of the run, so the run does not
measure JoSE (a non-finite, collapsed or diverged dynamics model)."""
_RUN_ENTRIES = frozenset(
    {RUN_FILE, EPISODES_FILE, EVALUATIONS_FILE, PLOT_FILE, SYNERGIES_FILE, LEGACY_SYNERGIES_FILE}
)
_RUN_FOLDERS = frozenset({LOGS_DIR, DYNAMICS_SNAPSHOTS_DIR})


def stopped_before_checkpoint(run_dir: str | os.PathLike[str]) -> bool:
    """Whether ``run_dir`` holds a run that has no checkpoint folder yet (killed before its
    first, or still running): :func:`start_run` there starts it again, replacing it. A
    finished run kept without its checkpoint
    (:func:`~jose_gym.experiments.run_directory.kept_without_checkpoint`) is not one."""
    run_dir = Path(run_dir)
    return (
        (run_dir / RUN_FILE).is_file()
        and not ckpt.has_checkpoint(run_dir)
        and not kept_without_checkpoint(run_dir)
    )


def _is_run_entry(path: Path) -> bool:
    """Whether ``path`` is a file a run writes (or a temporary file of one)."""
    name = path.name
    if path.is_dir() and not path.is_symlink():
        return name in _RUN_FOLDERS or path.match(ckpt.STAGING_GLOB)
    return name in _RUN_ENTRIES or (name.startswith(".") and name.endswith(".tmp"))


def _check_new_run_dir(run_dir: Path) -> list[Path]:
    """Check that a run may start in ``run_dir``; returns the files to clear first: those of
    a run that stopped before its first checkpoint (module docs), else nothing."""
    if not run_dir.exists():
        return []
    if not run_dir.is_dir():
        raise RunError(f"{run_dir} is a file, not a folder; choose another --out")
    entries = sorted(run_dir.iterdir())
    if not (run_dir / RUN_FILE).exists():
        # a run killed while its run.json was being written leaves only that temporary file
        half_written = [path for path in entries if path.match(f".{RUN_FILE}.*.tmp")]
        if len(half_written) < len(entries):
            raise RunError(f"{run_dir} exists and is not empty; choose another --out")
        return half_written
    if ckpt.has_checkpoint(run_dir):
        raise RunError(
            f"{run_dir} already holds a run; continue it with --resume, or choose another --out"
        )
    if kept_without_checkpoint(run_dir):
        raise RunError(
            f"{run_dir} {KEPT_WITHOUT_CHECKPOINT}; starting again would replace them: choose "
            "another --out"
        )
    foreign = [path.name for path in entries if not _is_run_entry(path)]
    if foreign:
        raise RunError(
            f"{run_dir} holds a run that stopped before its first checkpoint, and other files "
            f"({', '.join(foreign[:5])}); starting again would replace the run: move those "
            "files away, or choose another --out"
        )
    return entries


def _clear(paths: Sequence[Path]) -> None:
    for path in paths:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)


def start_run(
    run_dir: str | os.PathLike[str],
    spec: RunSpec,
    *,
    progress: bool = True,
    command: Sequence[str] | None = None,
) -> Path:
    """Train a new run into ``run_dir`` (module docs) and return the directory.

    A run directory holding a run that stopped before its first checkpoint (no
    ``checkpoint/`` folder) is started again: its files are replaced, once the agent is built.
    Do not point a second process at a run that is still running.

    Raises:
        RunError: If ``run_dir`` already holds a run with a checkpoint, or other files, or
            the agent cannot be built on the task (e.g. a manifold rank above the body's);
            nothing is written (or removed) then.
    """
    run_dir = Path(run_dir)
    stale = _check_new_run_dir(run_dir)
    plan = resolve_plan(spec)
    synergies = None
    try:
        if plan.synergy_kind is not None:
            synergies = fit_synergies(plan, progress=progress)
        env = plan.vec_env(synergies, n_envs=plan.n_envs)
        try:
            agent = plan.build_agent(env)
        except BaseException:
            env.close()
            raise
    except RunError:
        raise
    except (ValueError, TypeError) as error:  # bad settings for this body: nothing written
        raise RunError(f"cannot build {spec.algo} on {plan.env_id}: {error}") from error
    _clear(stale)
    run_dir.mkdir(parents=True, exist_ok=True)
    run_id = uuid.uuid4().hex
    meta = {
        "task": spec.task,
        "env_id": plan.env_id,
        "algo": spec.algo,
        "seed": spec.seed,
        "total_timesteps": spec.total_timesteps,
        "n_envs": spec.n_envs,
        "label": spec.label,
        "manifold": manifold_record(plan.env_id, spec.manifold),
        "policy_action_dim": policy_action_dim(agent),
        "run_id": run_id,
        "spec": spec.to_json(),
        "command": shlex.join(command) if command else None,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    write_json(run_dir / RUN_FILE, meta)
    if synergies is not None:
        save_synergies(synergies, run_dir / SYNERGIES_FILE)
    agent.set_logger(make_logger(run_dir, 0))
    TrainingSession(run_dir, plan, agent, synergies, progress, run_id=run_id).learn()
    return run_dir


def policy_action_dim(agent: BaseAlgorithm) -> int:
    """How many numbers the agent's policy chooses a step: the latents of a latent id (the
    ``k`` that ``rank="auto"`` chose, say) or of JoSEPi's manifold, SAR's synergy weights, or
    the muscles of a raw id. ``run.json`` records it as ``policy_action_dim``."""
    latent = getattr(agent, "latent_dim", None)  # JoSEPi samples latents, sends muscles
    return int(latent) if latent is not None else math.prod(agent.action_space.shape)


def resume_run(
    run_dir: str | os.PathLike[str],
    *,
    progress: bool = True,
    device: str | None = None,
    n_envs: int | None = None,
) -> Path:
    """Continue a run from its checkpoint, exactly where the uninterrupted run would be.

    Every file it reads is checked first (:func:`~jose_gym.experiments.checkpoint.verify_checkpoint`
    and the settings recorded in the checkpoint); temporary folders of a killed save are
    removed.

    Args:
        run_dir: The run directory.
        progress: Show a progress bar.
        device: Torch device (default: the run's).
        n_envs: The number of sub-envs the caller expects; ``None``: the run's own (the only
            one a run resumes with).

    Raises:
        RunError: If ``run_dir`` is not a run directory, has no checkpoint yet (the message
            gives the command that starts it again), or a file of it is missing, damaged or
            another run's (the message names the file), or ``n_envs`` is not the run's.
    """
    run_dir = Path(run_dir)
    spec, meta = read_run(run_dir)
    if n_envs is not None and n_envs != spec.n_envs:
        raise RunError(
            f"{run_dir} was trained with {spec.n_envs} env(s) (--n-envs {spec.n_envs}) and "
            f"resumes only with them, not with {n_envs}: its replay buffer, observation "
            "normaliser and episode snapshots are laid out for its own count, and another "
            "would not continue the same run; drop --n-envs, or start a new run with "
            f"--n-envs {n_envs}"
        )
    plan = resolve_plan(spec)
    try:
        files = (*ckpt.RESUME_FILES, *plan.manifold_files)
        folder, synergies = open_checkpoint(
            run_dir, plan, meta, files, "there is nothing to resume"
        )
        logs = checked_logs(run_dir, folder)
        agent, state = restore(folder, plan, synergies, device=device or spec.device, exact=True)
        ckpt.load_replay(ckpt.agent_buffer(agent), folder / ckpt.REPLAY_FILE)
    except ckpt.CheckpointError as error:
        raise RunError(str(error)) from error
    timesteps = int(state["timesteps"])
    cut_back_logs(run_dir, logs, timesteps)
    ckpt.remove_staging(run_dir)
    agent.set_logger(make_logger(run_dir, timesteps))
    fallbacks = state.get("precoder_fallbacks") or {}
    session = TrainingSession(
        run_dir,
        plan,
        agent,
        synergies,
        progress,
        run_id=meta.get("run_id"),
        acting_fallbacks=int(fallbacks.get("acting", 0)),
    )
    session.round_steps = state.get("round_steps")  # recorded again if no rollout is left
    try:
        restore_normalizer_returns(agent, state, folder)
    except BaseException:
        session.close()
        raise
    ckpt.restore_rng(agent, state["rng"])
    try:
        session.snapshot_if_missing()  # a kill between the checkpoint and its snapshot
        if state["pending_train"]:
            train_due(agent, state.get("round_steps"))
    except BaseException:
        session.close()
        raise
    session.learn()
    return run_dir


def load_trained(
    run_dir: str | os.PathLike[str], *, device: str = "auto"
) -> tuple[BaseAlgorithm, RunSpec, VecNormalize]:
    """The agent of a run's latest checkpoint, its spec and an evaluation env.

    Only the files an evaluation needs are read (and checked first): not the replay buffer.
    A latent env whose manifold the run fine-tuned online acts on the checkpoint's, frozen.

    Raises:
        RunError: If ``run_dir`` is not a run directory, has no checkpoint, or a file it needs
            is missing, damaged or another run's (the message names the file).
    """
    run_dir = Path(run_dir)
    spec, meta = read_run(run_dir)
    plan = resolve_plan(spec)
    try:
        files = (*ckpt.LOAD_FILES, *plan.manifold_files)
        folder, synergies = open_checkpoint(
            run_dir, plan, meta, files, "there is no agent to evaluate yet"
        )
        agent, _ = restore(folder, plan, synergies, device=device, exact=False)
        manifolds = None
        if plan.learns_manifold:
            manifolds = online_manifold.read_states(folder / ckpt.MANIFOLD_FILE, spec.n_envs)
    except ckpt.CheckpointError as error:
        raise RunError(str(error)) from error
    eval_env = plan.eval_vec_env(synergies)
    sync_envs_normalization(agent.get_env(), eval_env)
    if manifolds is not None:  # the manifold as it stood at the checkpoint, frozen
        online_manifold.lend_saved(manifolds, eval_env.venv)
    return agent, spec, eval_env


def trained_manifold(run_dir: str | os.PathLike[str]) -> tuple[RunSpec, dict[str, torch.Tensor]]:
    """The manifold a ``jose train --learn-manifold`` run fine-tuned, as its latest checkpoint
    holds it: the spec and the dynamics model's weights and normaliser (the first sub-env's,
    those :func:`load_trained` lends its evaluation env), without loading the agent.

    ``jose check --run`` measures it on the simulator.

    Raises:
        RunError: If ``run_dir`` is not a run directory, its manifold was not learned online
            (a frozen one is its checkpoint's: check that instead), it has no checkpoint, or
            the checkpoint's ``manifold.pt`` is missing, damaged or another run's.
    """
    run_dir = Path(run_dir)
    spec, meta = read_run(run_dir)
    plan = resolve_plan(spec)
    if not plan.learns_manifold:
        record = manifold_record(plan.env_id, spec.manifold)
        acts_on = "no manifold" if record is None else record["summary"]
        raise RunError(
            f"{run_dir} did not learn its manifold online (it acts on {acts_on}): only a run "
            "of jose train --learn-manifold has a manifold of its own; check a frozen one's "
            "checkpoint with jose check TASK [--dynamics PATH]"
        )
    try:
        files = (ckpt.MANIFOLD_FILE,)
        folder, _ = open_checkpoint(run_dir, plan, meta, files, "no manifold was saved yet")
        states = online_manifold.read_states(folder / ckpt.MANIFOLD_FILE, spec.n_envs)
    except ckpt.CheckpointError as error:
        raise RunError(str(error)) from error
    return spec, online_manifold.saved_weights(states)


def fallback_warning(run_dir: str | os.PathLike[str]) -> str | None:
    """A warning if JoSEPi acted on its fallback basis in more than
    :data:`FALLBACK_WARNING_SHARE` of its policy steps, read from the run's last checkpoint.

    The share counts the steps the policy acted (after ``learning_starts``) on a precoder that
    the guard replaced by the fixed random basis, since a non-finite or rank-collapsed
    manifold gives no JoSE action; the training batches' replacements (logged as
    ``train/precoder_fallbacks``) are left out.

    Returns:
        The warning, or ``None`` (a healthy run, another algorithm, or no checkpoint).
    """
    try:
        state = ckpt.read_state(ckpt.checkpoint_path(Path(run_dir)))
    except ckpt.CheckpointError:
        return None
    counts = state.get("precoder_fallbacks")
    if not isinstance(counts, dict):
        return None
    acting, steps = int(counts.get("acting", 0)), int(counts.get("policy_steps", 0))
    if steps <= 0 or acting <= FALLBACK_WARNING_SHARE * steps:
        return None
    return (
        f"WARNING: JoSEPi acted on its fixed random fallback basis, not on a learned manifold, "
        f"in {acting} of its {steps} policy steps ({acting / steps:.0%}): its dynamics model "
        "gave non-finite or rank-collapsed precoders (see train/precoder_fallbacks in "
        f"{Path(run_dir) / 'logs'}), so this run does not measure JoSE. Check the --dynamics "
        "checkpoint, or train again with a lower --dynamics-lr"
    )
