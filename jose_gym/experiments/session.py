"""One process's share of a training run: the training session and its callback.

A :class:`TrainingSession` drives ``agent.learn`` for the steps left and, through
:class:`SessionCallback`, logs every finished episode to ``episodes.csv``, evaluates on its
own env at the first rollout end at or past each multiple of ``eval_freq`` (and at the end),
checkpoints at the first at or past each ``checkpoint_freq`` (and at the end), keeps JoSEPi's
dynamics model at every checkpoint (and a latent env's online manifold in the checkpoint
itself, lent to the evaluation env before each evaluation:
:mod:`~jose_gym.experiments.online_manifold`) and shows the progress
(:mod:`jose_gym.experiments.run`).
"""

from __future__ import annotations

import functools
import sys
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import sync_envs_normalization
from tqdm import tqdm

from jose_gym.agents import JoSEPi
from jose_gym.baselines.sar import SARSynergies
from jose_gym.baselines.sdsar_synergies import SDSARSynergies
from jose_gym.dynamics import DynamicsCheckpointError, save_dynamics
from jose_gym.experiments import checkpoint as ckpt
from jose_gym.experiments import online_manifold
from jose_gym.experiments.evaluation import EvaluationResult, evaluate
from jose_gym.experiments.factory import resolve_task
from jose_gym.experiments.parallel import SubEnvError
from jose_gym.experiments.plan import RunPlan
from jose_gym.experiments.run_directory import (
    EPISODE_COLUMNS,
    EPISODES_FILE,
    EVALUATION_COLUMNS,
    EVALUATIONS_FILE,
    PLOT_FILE,
    append_row,
    dynamics_snapshot_path,
    dynamics_snapshots,
)
from jose_gym.experiments.run_spec import RunError
from jose_gym.progress import progress_bar

__all__ = ["SessionCallback", "TrainingSession"]


class SessionCallback(BaseCallback):
    """Stable-Baselines3's hooks into a :class:`TrainingSession`: every finished episode, and
    the start and end of every rollout."""

    def __init__(self, session: TrainingSession) -> None:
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


class TrainingSession:
    """One process's share of a run: logging, evaluation, checkpoints, progress.

    It also counts JoSEPi's acting steps on the precoder's fallback basis (the policy's
    ``precoder_fallbacks`` counter between a rollout's start and end: acting only, not the
    training batches), kept in the checkpoint state for
    :func:`~jose_gym.experiments.run.fallback_warning`.

    Args:
        run_dir: The run directory.
        plan: The run's plan.
        agent: The agent, with its training envs and logger.
        synergies: SAR / SD-SAR's synergies (for the evaluation env), else ``None``.
        progress: Show a progress bar.
        run_id: The run's id (``run.json``), repeated in every checkpoint.
        acting_fallbacks: JoSEPi's acting steps on the fallback basis so far (a resume's).
    """

    def __init__(
        self,
        run_dir: Path,
        plan: RunPlan,
        agent: BaseAlgorithm,
        synergies: SARSynergies | SDSARSynergies | None,
        progress: bool,
        *,
        run_id: str | None = None,
        acting_fallbacks: int = 0,
    ) -> None:
        spec = plan.spec
        self.run_dir, self.plan, self.spec = run_dir, plan, spec
        self.agent, self.run_id = agent, run_id
        self.eval_env = plan.eval_vec_env(synergies)  # the same stack, one env, own episodes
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
            desc=f"{spec.label} {plan.env_id} seed {spec.seed}",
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
        if self.plan.learns_manifold:  # the manifold as it stands, frozen for the evaluation
            online_manifold.lend(self.agent.get_env().venv, self.eval_env.venv)
        result = evaluate(
            self.agent,
            self.eval_env,
            self.spec.eval_episodes,
            seed=self.plan.eval_seed,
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
        extra = {}
        if self.plan.learns_manifold:
            extra[ckpt.MANIFOLD_FILE] = functools.partial(online_manifold.write_states, venv)
        ckpt.save_checkpoint(
            self.run_dir,
            self.agent,
            state,
            run_id=self.run_id,
            run_files=self.plan.run_files,
            extra_files=extra,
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
        them); a diverged model is reported and skipped, never the run's end. A frozen model
        is kept once: the same weights at every checkpoint cost 1.8 MB each (34 MB a 100k-step
        run) and tell the analysis nothing new."""
        if not isinstance(self.agent, JoSEPi):
            return
        if not self.agent.learn_dynamics and dynamics_snapshots(self.run_dir):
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
                    callback=SessionCallback(self),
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
