"""A training run on disk: start, log, evaluate, checkpoint, resume exactly, load for evaluation.

A run directory is written in the format of :mod:`jose_gym.experiments.run_directory` (its
names, columns and line ends): ``run.json`` holds the :class:`RunSpec` and the command; JoSEPi
runs also keep their dynamics model at every checkpoint in ``dynamics_snapshots/``.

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

import csv
import dataclasses
import functools
import json
import numbers
import os
import shlex
import shutil
import sys
import time
import uuid
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import CSVOutputFormat, KVWriter, Logger
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.vec_env import VecNormalize, sync_envs_normalization
from tqdm import tqdm

from jose_gym.agents import JoSEPi
from jose_gym.atomic import atomic_write
from jose_gym.baselines.sar import SARSynergies
from jose_gym.baselines.sdsar_synergies import SDSARSynergies
from jose_gym.baselines.synergy_wrappers import load_synergies, save_synergies
from jose_gym.dynamics import DynamicsCheckpointError, save_dynamics
from jose_gym.experiments import checkpoint as ckpt
from jose_gym.experiments.algorithms import algorithm
from jose_gym.experiments.evaluation import EvaluationResult, evaluate
from jose_gym.experiments.factory import (
    build_agent,
    latent_task,
    make_env,
    make_vec_env,
    resolve_task,
    run_env_id,
)
from jose_gym.experiments.parallel import SubEnvError, make_sub_envs
from jose_gym.experiments.run_directory import (
    DYNAMICS_SNAPSHOTS_DIR,
    EPISODE_COLUMNS,
    EPISODES_FILE,
    EVALUATION_COLUMNS,
    EVALUATIONS_FILE,
    LEGACY_SYNERGIES_FILE,
    LOGS_DIR,
    PLOT_FILE,
    RUN_FILE,
    SYNERGIES_FILE,
    RunDirectoryError,
    append_row,
    check_logs,
    csv_text,
    cut_logs,
    dynamics_snapshot_path,
    progress_file_name,
    write_json,
)
from jose_gym.progress import progress_bar

__all__ = [
    "FALLBACK_WARNING_SHARE",
    "RunError",
    "RunSpec",
    "fallback_warning",
    "load_trained",
    "read_spec",
    "resume_run",
    "start_run",
    "stopped_before_checkpoint",
]

EVALUATION_SEED_OFFSET = 1_000_003
"""Evaluation episodes are seeded ``seed + offset``: disjoint from the training episodes."""
FALLBACK_WARNING_SHARE = 0.1
"""Share of JoSEPi's policy steps on the precoder's fallback basis above which
:func:`fallback_warning` speaks. A healthy manifold falls back (almost) never; past one step in
ten the policy acts on a fixed random basis for a large part of the run, so the run does not
measure JoSE (a non-finite, collapsed or diverged dynamics model)."""
_RUN_ENTRIES = frozenset(
    {RUN_FILE, EPISODES_FILE, EVALUATIONS_FILE, PLOT_FILE, SYNERGIES_FILE, LEGACY_SYNERGIES_FILE}
)
_RUN_FOLDERS = frozenset({LOGS_DIR, DYNAMICS_SNAPSHOTS_DIR})


class RunError(ValueError):
    """A run directory that cannot be started, resumed or loaded; the message says why."""


@dataclass
class RunSpec:
    """Everything that defines a run (written to ``run.json``).

    Attributes:
        task: Task name or id (:func:`~jose_gym.experiments.factory.resolve_task`).
        algo: A name of :data:`~jose_gym.experiments.algorithms.ALGORITHMS`.
        seed: Seed of the envs, the agent and the play phase.
        total_timesteps: Env steps of training.
        eval_freq: Env steps between deterministic evaluations (0: only at the end).
        eval_episodes: Episodes per evaluation.
        checkpoint_freq: Env steps between checkpoints (always one at the end).
        label: Legend label of the run (default: ``algo``).
        agent_kwargs: Overrides of the agent's settings (Table I defaults otherwise).
        play_steps: Play-phase transitions of SAR / SD-SAR (pink-noise muscle play).
        play_file: A ``jose play`` file to fit SAR / SD-SAR on instead of a new play phase.
        n_synergies: Synergies of SAR / SD-SAR (paper: 20).
        sdsar_steps: Decoder training steps of SD-SAR.
        device: Torch device (``"auto"``: CUDA when present).
        manifold: Keyword arguments of the latent env, for an algorithm that acts in a latent
            id's action (``{"pretrained": True}``, ``{"dynamics": PATH}``): the manifold is
            frozen (``learn=False``), since an online manifold's history cannot be replayed
            for an exact resume. Empty: the task's shipped manifold.
        n_envs: Sub-envs stepped in parallel, one worker process each when more than one
            (module docs); it must divide ``total_timesteps``. An off-policy agent counts
            ``train_freq`` in vector steps and takes ``train_freq x n_envs`` gradient steps
            a round by default (:mod:`jose_gym.experiments.algorithms`).
    """

    task: str
    algo: str
    seed: int = 0
    total_timesteps: int = 20_000
    eval_freq: int = 5_000
    eval_episodes: int = 10
    checkpoint_freq: int = 5_000
    label: str | None = None
    agent_kwargs: dict[str, Any] = field(default_factory=dict)
    play_steps: int = 20_000
    play_file: str | None = None
    n_synergies: int = 20
    sdsar_steps: int = 5_000
    device: str = "auto"
    manifold: dict[str, Any] = field(default_factory=dict)
    n_envs: int = 1

    def __post_init__(self) -> None:
        self._check_types()
        try:
            algorithm(self.algo)
        except ValueError as error:
            raise RunError(str(error)) from error
        self.manifold = self._frozen_manifold(dict(self.manifold))
        for name in ("total_timesteps", "eval_episodes", "checkpoint_freq", "n_envs"):
            if int(getattr(self, name)) < 1:
                raise RunError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.total_timesteps % self.n_envs:
            below = self.total_timesteps // self.n_envs * self.n_envs
            raise RunError(
                f"total_timesteps {self.total_timesteps} is not a multiple of n_envs "
                f"{self.n_envs}: each vector step takes one step in every one of the "
                f"{self.n_envs} envs; use {below or self.n_envs} or {below + self.n_envs}"
            )
        if self.eval_freq < 0:
            raise RunError(f"eval_freq must be >= 0, got {self.eval_freq}")
        self.label = self.label or self.algo

    def _check_types(self) -> None:
        """Refuse a field of the wrong type (e.g. an edited ``run.json``); ints may be numpy's."""
        if isinstance(self.play_file, os.PathLike):
            self.play_file = os.fspath(self.play_file)
        for item in dataclasses.fields(self):
            value = getattr(self, item.name)
            kind = _FIELD_TYPES[item.name]
            if kind is int:
                valid = isinstance(value, numbers.Integral) and not isinstance(value, bool)
                if valid:
                    setattr(self, item.name, int(value))
            else:
                valid = isinstance(value, kind)
            if not valid:
                names = " or ".join(
                    "None" if k is type(None) else k.__name__
                    for k in (kind if isinstance(kind, tuple) else (kind,))
                )
                raise RunError(f"{item.name} must be {names}, got {value!r}")

    def _frozen_manifold(self, manifold: dict[str, Any]) -> dict[str, Any]:
        if latent_task(self.task, self.algo) is None:
            if manifold:
                raise RunError(
                    f"manifold settings apply to an algorithm acting on a latent id (sac, td3, "
                    f"ppo on JoSE-<task>-v0), not to {self.algo} on {self.task}"
                )
            return manifold
        if manifold.get("learn", False):
            raise RunError(
                "jose train acts on a frozen manifold (an online one cannot resume exactly): "
                "drop learn=True, or train JoSEPi, which learns its manifold as it goes"
            )
        if not manifold.get("pretrained") and manifold.get("dynamics") is None:
            manifold["pretrained"] = True
        if manifold.get("dynamics") is not None:
            manifold["learn"] = False
        return manifold

    @property
    def env_id(self) -> str:
        """The id of the env the run trains on: the latent id, or the raw muscle env's."""
        return run_env_id(self.task, self.algo)

    def to_json(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> RunSpec:
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{key: value for key, value in data.items() if key in names})


_FIELD_TYPES: dict[str, type | tuple[type, ...]] = {
    "task": str,
    "algo": str,
    "seed": int,
    "total_timesteps": int,
    "eval_freq": int,
    "eval_episodes": int,
    "checkpoint_freq": int,
    "label": (str, type(None)),
    "agent_kwargs": dict,
    "play_steps": int,
    "play_file": (str, type(None)),
    "n_synergies": int,
    "sdsar_steps": int,
    "device": str,
    "manifold": dict,
    "n_envs": int,
}
"""The type of each :class:`RunSpec` field (checked on construction)."""


# --------------------------------------------------------------------------- files


def _read_run(run_dir: Path) -> tuple[RunSpec, dict[str, Any]]:
    """The :class:`RunSpec` and the whole ``run.json`` of a run directory."""
    path = Path(run_dir) / RUN_FILE
    if not path.is_file():
        parent = Path(run_dir).parent
        runs = (
            sorted(p.parent.name for p in parent.glob(f"*/{RUN_FILE}")) if parent.is_dir() else []
        )
        listing = f"runs in {parent}: {', '.join(runs)}" if runs else f"no runs in {parent}"
        raise RunError(f"{run_dir} is not a run directory (no {RUN_FILE}); {listing}")
    try:
        meta = json.loads(path.read_text())
        if not isinstance(meta, dict) or not isinstance(meta.get("spec"), dict):
            raise ValueError("expected a JSON object with a 'spec' object")
        if not isinstance(meta.get("run_id"), str | None):
            raise ValueError(f"'run_id' must be a string, got {meta['run_id']!r}")
        return RunSpec.from_json(meta["spec"]), meta
    except (ValueError, KeyError, TypeError, AttributeError, OSError) as error:
        cause = " ".join(str(error).split())
        raise RunError(
            f"{path} is not a valid run file: {cause}; it was damaged or edited: put back the "
            "run's own run.json"
        ) from error


def read_spec(run_dir: str | os.PathLike[str]) -> RunSpec:
    """The :class:`RunSpec` of a run directory.

    Raises:
        RunError: If ``run_dir`` is not a run directory (lists the runs beside it), or its
            ``run.json`` is damaged or holds settings of the wrong type.
    """
    return _read_run(Path(run_dir))[0]


def stopped_before_checkpoint(run_dir: str | os.PathLike[str]) -> bool:
    """Whether ``run_dir`` holds a run that has no checkpoint folder yet (killed before its
    first, or still running): :func:`start_run` there starts it again, replacing it."""
    run_dir = Path(run_dir)
    return (run_dir / RUN_FILE).is_file() and not ckpt.has_checkpoint(run_dir)


def _truncate_rows(path: Path, timesteps: int) -> None:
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
    atomic_write(path, lambda f: f.write(text.encode()))


def _checked_logs(run_dir: Path, folder: Path) -> dict[str, Any] | None:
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


def _cut_logs(run_dir: Path, records: dict[str, Any] | None, timesteps: int) -> None:
    """Cut the CSVs back to the checkpoint: to the bytes it recorded, or (a checkpoint of an
    older jose_gym) by dropping the rows of later steps."""
    if records is None:
        for name in (EPISODES_FILE, EVALUATIONS_FILE):
            _truncate_rows(run_dir / name, timesteps)
    else:
        cut_logs(run_dir, records)


def _make_logger(run_dir: Path, timesteps: int) -> Logger:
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


# --------------------------------------------------------------------------- synergies


def _fit_synergies(spec: RunSpec, progress: bool) -> SARSynergies | SDSARSynergies:
    import gymnasium as gym

    from jose_gym.body.play import PlayData, collect_play_data

    if spec.play_file is not None:
        play = PlayData.load(spec.play_file)
    else:
        env = gym.make(spec.env_id)
        try:
            play = collect_play_data(env, spec.play_steps, seed=spec.seed, progress=progress)
        finally:
            env.close()
    if spec.algo == "sar":
        return SARSynergies.fit(play.actions, n_synergies=spec.n_synergies, seed=spec.seed)
    return SDSARSynergies.fit(
        play.states,
        play.actions,
        n_synergies=spec.n_synergies,
        n_steps=spec.sdsar_steps,
        seed=spec.seed,
        progress=progress,
    )


def _saved_synergies(run_dir: Path, spec: RunSpec) -> SARSynergies | SDSARSynergies | None:
    """The run's synergies; a run of an older jose_gym, with only ``synergies.pkl``, gets the
    legacy file's refusal, which says how to convert it (then the run resumes)."""
    if spec.algo not in ("sar", "sdsar"):
        return None
    path = run_dir / SYNERGIES_FILE
    if not path.exists() and (run_dir / LEGACY_SYNERGIES_FILE).exists():
        path = run_dir / LEGACY_SYNERGIES_FILE
    try:
        return load_synergies(path, kind=spec.algo)
    except ValueError as error:
        raise RunError(str(error)) from error


# --------------------------------------------------------------------------- session


class _RunCallback(BaseCallback):
    def __init__(self, session: _Session) -> None:
        super().__init__()
        self.session = session

    def _on_step(self) -> bool:
        for info in self.locals["infos"]:
            episode = info.get("episode")
            if episode is not None:
                self.session.on_episode(self.num_timesteps, episode)
        return True

    def _on_rollout_start(self) -> None:
        self.session.on_rollout_start()

    def _on_rollout_end(self) -> None:
        self.session.on_rollout_end(self.num_timesteps)


def _run_files(spec: RunSpec) -> list[str]:
    """Files of the run directory that its checkpoints depend on (and checksum)."""
    return [SYNERGIES_FILE] if spec.algo in ("sar", "sdsar") else []


class _Session:
    """One process's share of a run: logging, evaluation, checkpoints, progress.

    It also counts JoSEPi's acting steps on the precoder's fallback basis (the policy's
    ``precoder_fallbacks`` counter between a rollout's start and end: acting only, not the
    training batches), kept in the checkpoint state for :func:`fallback_warning`.
    """

    def __init__(
        self,
        run_dir: Path,
        spec: RunSpec,
        agent: BaseAlgorithm,
        synergies,
        progress: bool,
        *,
        run_id: str | None = None,
        acting_fallbacks: int = 0,
    ) -> None:
        self.run_dir, self.spec, self.agent, self.run_id = run_dir, spec, agent, run_id
        self.eval_env = _vec_env(spec, synergies)  # the same stack, one env, its own episodes
        self.recent: deque[tuple[float, float]] = deque(maxlen=20)
        self.last_eval: EvaluationResult | None = None
        self.acting_fallbacks = acting_fallbacks
        self._fallbacks_at_start: int | None = None
        self._round_start = agent.num_timesteps
        self.round_steps: int | None = None  # env steps of the last rollout (a round)
        start = agent.num_timesteps
        self.bar = progress_bar(
            total=spec.total_timesteps,
            initial=start,
            desc=f"{spec.label} {spec.env_id} seed {spec.seed}",
            unit="step",
            disable=not progress,
            dynamic_ncols=True,
            file=sys.stderr,
        )
        self.shown = start
        self.unstable = 0
        self.next_eval = self._next(start, spec.eval_freq)
        self.next_checkpoint = self._next(start, spec.checkpoint_freq)

    @staticmethod
    def _next(timesteps: int, every: int) -> float:
        """The first multiple of ``every`` after ``timesteps`` (never, for 0)."""
        return (timesteps // every + 1) * every if every > 0 else float("inf")

    def _fallback_count(self) -> int | None:
        """JoSEPi's count of precoders replaced by the fallback basis (``None``: no such)."""
        counter = getattr(self.agent.policy, "precoder_fallbacks", None)
        return None if counter is None else int(counter)

    def on_episode(self, timesteps: int, episode: dict[str, Any]) -> None:
        row = {
            "timesteps": timesteps,
            "return": episode["r"],
            "solved": episode["solved"],
            "length": episode["l"],
            "unstable": episode.get("unstable", 0),
        }
        append_row(self.run_dir / EPISODES_FILE, EPISODE_COLUMNS, row)
        self.recent.append((float(episode["r"]), float(episode["solved"])))
        self.unstable += int(episode.get("unstable", 0))

    def on_rollout_start(self) -> None:
        self._fallbacks_at_start = self._fallback_count()
        self._round_start = self.agent.num_timesteps

    def on_rollout_end(self, timesteps: int) -> None:
        self.round_steps = timesteps - self._round_start
        count = self._fallback_count()
        if count is not None and self._fallbacks_at_start is not None:
            self.acting_fallbacks += count - self._fallbacks_at_start
        self._fallbacks_at_start = None
        if timesteps >= self.next_eval or timesteps >= self.total:
            self.evaluate(timesteps)
            self.next_eval = self._next(timesteps, self.spec.eval_freq)
        if timesteps >= self.next_checkpoint:
            self.checkpoint(pending_train=True)
            self.next_checkpoint = self._next(timesteps, self.spec.checkpoint_freq)
        self.show(timesteps)

    @property
    def total(self) -> int:
        return self.spec.total_timesteps

    def evaluate(self, timesteps: int) -> EvaluationResult:
        sync_envs_normalization(self.agent.get_env(), self.eval_env)
        result = evaluate(
            self.agent,
            self.eval_env,
            self.spec.eval_episodes,
            seed=self.spec.seed + EVALUATION_SEED_OFFSET,
        )
        row = {"timesteps": timesteps, **result.as_row()}
        append_row(self.run_dir / EVALUATIONS_FILE, EVALUATION_COLUMNS, row)
        self.agent.logger.record("eval/solved", result.solved_mean)
        self.agent.logger.record("eval/return", result.return_mean)
        self.last_eval = result
        return result

    def _fallback_state(self) -> dict[str, int] | None:
        if self._fallback_count() is None:
            return None
        policy_steps = self.agent.num_timesteps - int(getattr(self.agent, "learning_starts", 0))
        return {"acting": self.acting_fallbacks, "policy_steps": max(0, policy_steps)}

    def checkpoint(self, *, pending_train: bool) -> None:
        venv = self.agent.get_env().venv
        state = {
            "timesteps": self.agent.num_timesteps,
            "pending_train": pending_train,
            "rng": ckpt.capture_rng(self.agent),
            "episodes": venv.call_each("snapshot"),
            "spec": self.spec.to_json(),
            "precoder_fallbacks": self._fallback_state(),
            "round_steps": self.round_steps,
            # VecNormalize's running discounted return (its ret_rms statistics' input), which
            # its own save leaves out: a resume would restart it at 0 and drift from the run
            "normalizer_returns": self.agent.get_vec_normalize_env().returns.copy(),
        }
        ckpt.save_checkpoint(
            self.run_dir,
            self.agent,
            state,
            run_id=self.run_id,
            run_files=_run_files(self.spec),
        )
        self._snapshot_dynamics()

    def snapshot_if_missing(self) -> None:
        """Write JoSEPi's dynamics snapshot of the current step if it is not there: a run
        killed after a checkpoint's swap, before its snapshot, resumes from that checkpoint,
        whose model is the one the snapshot would have held."""
        if isinstance(self.agent, JoSEPi):
            if not dynamics_snapshot_path(self.run_dir, self.agent.num_timesteps).exists():
                self._snapshot_dynamics()

    def _snapshot_dynamics(self) -> None:
        """Keep JoSEPi's dynamics model at this checkpoint (``jose analyze training`` reads
        them); a diverged model is reported and skipped, never the run's end."""
        if not isinstance(self.agent, JoSEPi):
            return
        timesteps = self.agent.num_timesteps
        path = dynamics_snapshot_path(self.run_dir, timesteps)
        metadata = {
            "task": resolve_task(self.spec.task),  # the raw id, as jose pretrain records it
            "requested_task": self.spec.task,
            "timesteps": timesteps,
            "run_id": self.run_id,
        }
        try:
            save_dynamics(self.agent.policy.dynamics, path, metadata=metadata)
        except DynamicsCheckpointError as error:
            tqdm.write(f"no dynamics snapshot at step {timesteps}: {error}", file=sys.stderr)

    def show(self, timesteps: int) -> None:
        crossed = timesteps // 50 > self.shown // 50  # every 50 env steps, for any n_envs
        self.bar.update(timesteps - self.shown)
        self.shown = timesteps
        if self.recent and crossed:
            returns, solved = zip(*self.recent, strict=True)
            postfix = {"return": f"{np.mean(returns):.2f}", "solved": f"{np.mean(solved):.3f}"}
            if self.last_eval is not None:
                postfix["eval solved"] = f"{self.last_eval.solved_mean:.3f}"
            if self.unstable:
                postfix["unstable steps"] = self.unstable
            self.bar.set_postfix(postfix, refresh=False)

    def learn(self) -> None:
        remaining = self.total - self.agent.num_timesteps
        try:
            if remaining > 0:
                self.agent.learn(
                    remaining,
                    callback=_RunCallback(self),
                    reset_num_timesteps=False,
                    log_interval=10,
                )
            self.checkpoint(pending_train=False)
        except SubEnvError as error:
            kept = (
                f"the last checkpoint is kept: continue with jose train --resume --out "
                f"{self.run_dir}"
                if ckpt.has_checkpoint(self.run_dir)
                else "the run has no checkpoint yet: start it again"
            )
            raise RunError(f"{error}; {kept}") from error
        finally:
            self.close()
        _plot(self.run_dir)

    def close(self) -> None:
        """Close the progress bar and the envs (the worker processes of ``n_envs > 1``)."""
        self.bar.close()
        self.eval_env.close()
        self.agent.get_env().close()


def _plot(run_dir: Path) -> None:
    from jose_gym.experiments.plotting import plot_learning_curves
    from jose_gym.experiments.results import load_run

    try:
        plot_learning_curves([load_run(run_dir)], run_dir / PLOT_FILE)
    except ValueError:  # nothing to plot yet (no finished episode)
        pass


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
    synergies = None
    try:
        if spec.algo in ("sar", "sdsar"):
            synergies = _fit_synergies(spec, progress)
        env = _vec_env(spec, synergies, n_envs=spec.n_envs)
        kwargs = dict(spec.agent_kwargs)
        if algorithm(spec.algo).off_policy:  # no bigger than the run needs
            size = kwargs.get("buffer_size", algorithm(spec.algo).defaults["buffer_size"])
            kwargs["buffer_size"] = min(int(size), spec.total_timesteps)
        try:
            agent = build_agent(spec.algo, env, seed=spec.seed, device=spec.device, **kwargs)
        except BaseException:
            env.close()
            raise
    except RunError:
        raise
    except (ValueError, TypeError) as error:  # bad settings for this body: nothing written
        raise RunError(f"cannot build {spec.algo} on {spec.env_id}: {error}") from error
    _clear(stale)
    run_dir.mkdir(parents=True, exist_ok=True)
    run_id = uuid.uuid4().hex
    meta = {
        "task": spec.task,
        "env_id": spec.env_id,
        "algo": spec.algo,
        "seed": spec.seed,
        "total_timesteps": spec.total_timesteps,
        "n_envs": spec.n_envs,
        "label": spec.label,
        "run_id": run_id,
        "spec": spec.to_json(),
        "command": shlex.join(command) if command else None,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    write_json(run_dir / RUN_FILE, meta)
    if synergies is not None:
        save_synergies(synergies, run_dir / SYNERGIES_FILE)
    agent.set_logger(_make_logger(run_dir, 0))
    _Session(run_dir, spec, agent, synergies, progress, run_id=run_id).learn()
    return run_dir


def _vec_env(spec: RunSpec, synergies, *, n_envs: int = 1) -> VecNormalize:
    """The run's envs: ``n_envs`` sub-envs (the training env), or the one evaluation env."""
    try:
        return make_vec_env(
            spec.task,
            spec.algo,
            spec.seed,
            synergies=synergies,
            manifold=spec.manifold,
            n_envs=n_envs,
        )
    except DynamicsCheckpointError as error:  # the manifold's checkpoint: it names the file
        raise RunError(str(error)) from error
    except (ValueError, TypeError, SubEnvError) as error:
        raise RunError(f"cannot build the envs of {spec.env_id}: {error}") from error


def _checkpoint_folder(run_dir: Path, meta: dict[str, Any], files: Sequence[str], why: str):
    """The checkpoint folder holding ``files``; a run without one gets a message saying how
    to start it again (its recorded command)."""
    try:
        return ckpt.checkpoint_path(run_dir, files)
    except ckpt.NoCheckpointError as error:
        command = meta.get("command")
        again = f": {command}" if isinstance(command, str) and command else ""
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


def _restore(
    folder: Path, spec: RunSpec, synergies, *, device: str, exact: bool
) -> tuple[BaseAlgorithm, dict[str, Any]]:
    """Rebuild the envs and load the agent of a (verified) checkpoint folder.

    ``exact`` (a resume): the run's ``n_envs`` sub-envs, each rebuilt from its snapshot;
    otherwise (an evaluation) one env in this process.
    """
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

    factory = functools.partial(
        make_env, spec.task, spec.algo, synergies=synergies, manifold=spec.manifold
    )
    try:
        if exact and spec.n_envs > 1:
            factory().close()  # bad settings raise here, with their own message
        venv = make_sub_envs([factory] * (spec.n_envs if exact else 1))
    except DynamicsCheckpointError as error:
        raise RunError(str(error)) from error
    except (ValueError, TypeError, SubEnvError) as error:
        raise RunError(f"cannot build the envs of {spec.env_id}: {error}") from error
    try:
        with ckpt.reading(folder / ckpt.NORMALIZER_FILE, "the observation normaliser"):
            env = VecNormalize.load(str(folder / ckpt.NORMALIZER_FILE), venv)
        with ckpt.reading(folder / ckpt.AGENT_FILE, f"the {spec.algo} agent"):
            agent = algorithm(spec.algo).agent_class.load(
                folder / ckpt.AGENT_FILE, env=env, device=device, force_reset=not exact
            )
        if agent.num_timesteps != state["timesteps"]:
            raise ckpt.CheckpointError(
                f"{folder / ckpt.AGENT_FILE} is at {agent.num_timesteps} steps but "
                f"{folder / ckpt.STATE_FILE} at {state['timesteps']}: the checkpoint mixes "
                "files of different saves or runs; restore its own files"
            )
        if exact:
            with ckpt.reading(folder / ckpt.STATE_FILE, "the episode snapshots"):
                venv.call_each("restore", [(snapshot,) for snapshot in state["episodes"]])
    except BaseException:
        venv.close()
        raise
    return agent, state


def _open_checkpoint(
    run_dir: Path, spec: RunSpec, meta: dict[str, Any], files: Sequence[str], why: str
) -> tuple[Path, SARSynergies | SDSARSynergies | None]:
    """The verified checkpoint folder holding ``files`` and the run's synergies."""
    folder = _checkpoint_folder(run_dir, meta, files, why)
    ckpt.verify_checkpoint(folder, files, run_id=meta.get("run_id"), run_files=_run_files(spec))
    return folder, _saved_synergies(run_dir, spec)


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
    spec, meta = _read_run(run_dir)
    if n_envs is not None and n_envs != spec.n_envs:
        raise RunError(
            f"{run_dir} was trained with {spec.n_envs} env(s) (--n-envs {spec.n_envs}) and "
            f"resumes only with them, not with {n_envs}: its replay buffer, observation "
            "normaliser and episode snapshots are laid out for its own count, and another "
            "would not continue the same run; drop --n-envs, or start a new run with "
            f"--n-envs {n_envs}"
        )
    try:
        folder, synergies = _open_checkpoint(
            run_dir, spec, meta, ckpt.RESUME_FILES, "there is nothing to resume"
        )
        logs = _checked_logs(run_dir, folder)
        agent, state = _restore(folder, spec, synergies, device=device or spec.device, exact=True)
        ckpt.load_replay(ckpt.agent_buffer(agent), folder / ckpt.REPLAY_FILE)
    except ckpt.CheckpointError as error:
        raise RunError(str(error)) from error
    timesteps = int(state["timesteps"])
    _cut_logs(run_dir, logs, timesteps)
    ckpt.remove_staging(run_dir)
    agent.set_logger(_make_logger(run_dir, timesteps))
    fallbacks = state.get("precoder_fallbacks") or {}
    session = _Session(
        run_dir,
        spec,
        agent,
        synergies,
        progress,
        run_id=meta.get("run_id"),
        acting_fallbacks=int(fallbacks.get("acting", 0)),
    )
    session.round_steps = state.get("round_steps")  # recorded again if no rollout is left
    try:
        _restore_normalizer_returns(agent, state, folder)
    except BaseException:
        session.close()
        raise
    ckpt.restore_rng(agent, state["rng"])
    try:
        session.snapshot_if_missing()  # a kill between the checkpoint and its snapshot
        if state["pending_train"]:
            _train_due(agent, state.get("round_steps"))
    except BaseException:
        session.close()
        raise
    session.learn()
    return run_dir


def _restore_normalizer_returns(agent: BaseAlgorithm, state: dict[str, Any], folder: Path) -> None:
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


def _train_due(agent: BaseAlgorithm, round_steps: int | None) -> None:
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


def load_trained(
    run_dir: str | os.PathLike[str], *, device: str = "auto"
) -> tuple[BaseAlgorithm, RunSpec, VecNormalize]:
    """The agent of a run's latest checkpoint, its spec and an evaluation env.

    Only the files an evaluation needs are read (and checked first): not the replay buffer.

    Raises:
        RunError: If ``run_dir`` is not a run directory, has no checkpoint, or a file it needs
            is missing, damaged or another run's (the message names the file).
    """
    run_dir = Path(run_dir)
    spec, meta = _read_run(run_dir)
    try:
        folder, synergies = _open_checkpoint(
            run_dir, spec, meta, ckpt.LOAD_FILES, "there is no agent to evaluate yet"
        )
        agent, _ = _restore(folder, spec, synergies, device=device, exact=False)
    except ckpt.CheckpointError as error:
        raise RunError(str(error)) from error
    eval_env = _vec_env(spec, synergies)
    sync_envs_normalization(agent.get_env(), eval_env)
    return agent, spec, eval_env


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
