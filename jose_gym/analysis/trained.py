"""Rollouts of a trained ``jose train`` run's policy for the analyses (paper appendix G).

The paper measured its analyses on rollouts of trained agents. :func:`collect_run_rollouts`
records the :class:`~jose_gym.analysis.rollouts.Rollouts` that
:func:`~jose_gym.analysis.rollouts.collect_rollouts` records for random play, with a run's
agent acting instead. :func:`load_run_policy` loads the run as ``jose eval`` and ``jose video``
do (:func:`jose_gym.experiments.run.load_trained`: the latest checkpoint's agent, its
``VecNormalize`` observation statistics, one evaluation env of the run's own env stack), after
:func:`check_run_body` has checked that the run's task has the analysed task's body
(:func:`~jose_gym.envs.registration.same_body_ids`); the rollouts run on the run's own task.

What is recorded is what the muscles got: the recorder sits directly under the run's action
map, the outermost ``gymnasium.ActionWrapper`` of its env (the
:class:`~jose_gym.JoSEActionWrapper` of a latent id, SAR's synergies, a static subspace), so
``actions`` hold the muscle command that map sent, in the unit coordinates of the other
policies (as ``"latent"`` records it). An agent without one (SAC, TD3, PPO on a raw id; JoSEPi,
whose manifold is part of its policy) sends the muscle command itself.

Seeds. ``seed`` seeds the first episode and each later one from it and the episode's index,
as in training (:class:`~jose_gym.experiments.episodes.ReplayableEpisodes`). The agent acts
with its deterministic policy, as ``jose eval`` does (the latent mean; JoSEPi's dropout-free
manifold), so on a fixed-start task (``KeyTurnFixed``) every episode is the same one
(:func:`repeats_one_episode`); ``stochastic=True`` samples the policy's actions instead
(torch seeded with ``seed``; the caller's random state is kept).

Example:
    >>> import tempfile
    >>> from pathlib import Path
    >>> from jose_gym.experiments.run import RunSpec, start_run
    >>> tiny = {"learning_starts": 50, "batch_size": 16, "policy_kwargs": {"net_arch": [16]}}
    >>> spec = RunSpec("JoSE-MuscleFinger-v0", "sac", total_timesteps=100, eval_freq=0,
    ...                eval_episodes=1, checkpoint_freq=100, agent_kwargs=tiny)
    >>> run_dir = start_run(Path(tempfile.mkdtemp()) / "run", spec, progress=False)
    >>> with load_run_policy(run_dir, "MuscleFinger") as policy:
    ...     rollouts = collect_run_rollouts(policy, steps=30, seed=1)
    >>> rollouts.policy, rollouts.actions.shape  # the 7 muscles the 3 latents drove
    ('run', (30, 7))
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
import torch

from jose_gym.analysis.contacts import ContactReader
from jose_gym.analysis.rollouts import (
    Rollouts,
    _assemble,
    _drive,
    _Recorder,
    _rollout_steps,
)
from jose_gym.body.mujoco_access import BodyLayout

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.vec_env import VecNormalize

    import jose_gym.check  # one name of VisitedStates for the docs' cross-reference
    from jose_gym.experiments.run import RunSpec

__all__ = [
    "TRAINED_POLICY",
    "RunPolicy",
    "check_run_body",
    "collect_run_rollouts",
    "load_run_policy",
    "repeats_one_episode",
]

TRAINED_POLICY = "run"
"""The ``policy`` of :class:`~jose_gym.analysis.rollouts.Rollouts` a run's agent made."""


@dataclass(frozen=True)
class RunPolicy:
    """A run's agent, loaded to act, with its evaluation env (a context manager: closes it).

    Attributes:
        agent: The Stable-Baselines3 agent of the run's latest checkpoint.
        spec: The run's :class:`~jose_gym.experiments.run.RunSpec`.
        env: The run's evaluation env: a ``VecNormalize`` holding the checkpoint's observation
            statistics (fixed) over one env of the run's env stack, in this process.
        run_dir: The run directory.
    """

    agent: BaseAlgorithm
    spec: RunSpec
    env: VecNormalize
    run_dir: Path

    @property
    def eval_env(self) -> gym.Env:
        """The one env under :attr:`env`'s ``VecNormalize``, in this process: the run's env
        stack, from its action map down to the physics."""
        return self.env.venv.envs[0]

    @property
    def description(self) -> str:
        """What acts: ``"sac on JoSE-KeyTurnFixed-v0 (seed 0) after 100000 steps"``."""
        spec = self.spec
        return (
            f"{spec.label} on {spec.env_id} (seed {spec.seed}) after "
            f"{self.agent.num_timesteps} steps"
        )

    def visit_states(
        self,
        *,
        stride: int,
        episodes: int = 1,
        on_action: Callable[[np.ndarray], None] | None = None,
    ) -> jose_gym.check.VisitedStates:
        """The states of the agent's deterministic episodes, one every ``stride`` steps.

        :func:`jose_gym.check.visit_policy_states` on :attr:`eval_env`, the agent acting as
        ``jose eval`` acts, so that :func:`jose_gym.check.check_manifold` can measure a
        manifold where the trained agent goes.

        Args:
            stride: Steps between two kept states.
            episodes: Episodes to roll out (each reset with its own seed; on a fixed-start
                task all of them are the same episode).
            on_action: Called with each action (the agent's units) before the env steps
                with it, e.g. to record latents or the muscle command in force.

        Returns:
            The visited states.

        Raises:
            ValueError: On a bad size, or if no episode lasts ``stride`` steps.
        """
        from jose_gym.body.finite_difference import actuator_env
        from jose_gym.check import visit_policy_states

        act = _actor(self, stochastic=False)

        def step(obs: Any) -> Any:
            action = act(obs, False)
            if on_action is not None:
                on_action(action)
            return action

        env = self.eval_env
        layout = BodyLayout.from_env(actuator_env(env))
        return visit_policy_states(env, step, layout, episodes=episodes, stride=stride)

    def close(self) -> None:
        """Close the evaluation env."""
        self.env.close()

    def __enter__(self) -> RunPolicy:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def check_run_body(run_dir: str | os.PathLike[str], task: str) -> RunSpec:
    """The run's spec, if its task has ``task``'s body; reads only ``run.json``.

    Args:
        run_dir: A ``jose train`` run directory.
        task: The analysed task (a name or id).

    Returns:
        The run's :class:`~jose_gym.experiments.run.RunSpec`.

    Raises:
        ValueError: If ``run_dir`` is not a run directory
            (:class:`~jose_gym.experiments.run.RunError`), or its task is of another body;
            the message names both tasks.

    Example:
        >>> check_run_body("/no/such/run", "MuscleFinger")  # doctest: +ELLIPSIS
        Traceback (most recent call last):
        jose_gym.experiments.run.RunError: /no/such/run is not a run directory (no run.json)...
    """
    from jose_gym.envs.registration import resolve_task, same_body_ids
    from jose_gym.experiments.run import read_spec

    spec = read_spec(run_dir)
    raw, run_raw = resolve_task(task), resolve_task(spec.task)
    if run_raw not in same_body_ids(raw):
        raise ValueError(
            f"the run {run_dir} was trained on {spec.env_id}, whose body is not that of the "
            f"analysed task {raw}: its states and muscle commands do not fit {raw}'s dynamics "
            f"model; analyse {run_raw} with it, or pick a run of {raw}'s body"
        )
    return spec


def load_run_policy(
    run_dir: str | os.PathLike[str], task: str | None = None, *, device: str = "auto"
) -> RunPolicy:
    """A run's agent and evaluation env (:func:`jose_gym.experiments.run.load_trained`).

    Args:
        run_dir: A ``jose train`` run directory.
        task: The analysed task: the run must have its body (:func:`check_run_body`);
            ``None``: no check.
        device: Torch device of the agent.

    Returns:
        The policy; close it (or use it in a ``with`` block) when done.

    Raises:
        ValueError: As :func:`check_run_body`; or
            :class:`~jose_gym.experiments.run.RunError` for a run without a checkpoint or
            with a missing, damaged or foreign file (the message names it).
    """
    from jose_gym.experiments.run import load_trained

    if task is not None:
        check_run_body(run_dir, task)
    agent, spec, env = load_trained(run_dir, device=device)
    return RunPolicy(agent, spec, env, Path(run_dir))


def _action_map(env: gym.Env) -> gym.ActionWrapper | None:
    """The outermost action wrapper of ``env``'s chain: what turns the agent's action into
    the muscle command (``None``: the agent sends muscle commands)."""
    layer = env
    while isinstance(layer, gym.Wrapper):
        if isinstance(layer, gym.ActionWrapper):
            return layer
        layer = layer.env
    return None


def _actor(policy: RunPolicy, stochastic: bool) -> Callable[[Any, bool], Any]:
    """``act(obs, fresh)``: the agent's action for an observation of the raw env."""
    from jose_gym.rendering import agent_policy

    if not stochastic:
        deterministic = agent_policy(policy.agent, policy.env).act  # as jose eval acts

        def act(obs: Any, fresh: bool) -> Any:
            return deterministic(obs)[0]

        return act

    def sample(obs: Any, fresh: bool) -> Any:
        action, _ = policy.agent.predict(policy.env.normalize_obs(obs), deterministic=False)
        return action

    return sample


def collect_run_rollouts(
    policy: RunPolicy,
    *,
    steps: int | None = None,
    episodes: int | None = None,
    seed: int = 0,
    stochastic: bool = False,
    layout: BodyLayout | None = None,
    fingertips: Sequence[str] | None = None,
    progress: bool = False,
) -> Rollouts:
    """Rollouts of a run's agent on its own env: ``steps`` transitions or ``episodes``.

    Args:
        policy: From :func:`load_run_policy`.
        steps: Number of transitions; or give ``episodes``.
        episodes: Number of whole episodes.
        seed: Seeds the first episode (and the later ones from it), and the sampling of a
            ``stochastic`` policy.
        stochastic: Sample the policy's actions; default: its deterministic action.
        layout: Actuators and DoFs (default: the muscles of the run's env).
        fingertips: Fingertip body names (default: the rule of
            :mod:`jose_gym.analysis.contacts`).
        progress: Show a progress bar.

    Returns:
        The rollouts, ``policy`` :data:`TRAINED_POLICY`: the muscle commands the env received,
        in unit coordinates (module docs).

    Raises:
        ValueError: Neither or both of ``steps`` and ``episodes``, a non-positive size, or an
            unstable simulation.
    """
    top = policy.eval_env
    n_steps = _rollout_steps(top, steps, episodes)
    mapper = _action_map(top)
    muscles = top if mapper is None else mapper.env
    layout = BodyLayout.from_env(muscles) if layout is None else layout
    recorder = _Recorder(muscles, layout, ContactReader(fingertips))
    act = _actor(policy, stochastic)
    device = policy.agent.device
    devices = [device.index or 0] if device.type == "cuda" else []
    if mapper is not None:
        mapper.env = recorder  # spliced in under the action map, taken out below
    try:
        with torch.random.fork_rng(devices=devices):
            torch.manual_seed(seed)
            kept, dropped = _drive(
                recorder if mapper is None else top,
                recorder,
                n_steps,
                act,
                seed=seed,
                desc="run rollouts",
                progress=progress,
            )
    finally:
        if mapper is not None:
            mapper.env = muscles
    return _assemble(
        recorder,
        kept,
        dropped,
        action_space=muscles.action_space,
        layout=layout,
        policy=TRAINED_POLICY,
        seed=seed,
        episodes=episodes,
    )


def repeats_one_episode(rollouts: Rollouts) -> bool:
    """Whether the rollouts' episodes are all one episode repeated (their states).

    A last episode cut short by a ``steps`` size counts if it is the start of the first; at
    least two whole episodes are needed.

    Example:
        >>> import gymnasium as gym, jose_gym
        >>> from jose_gym.analysis import collect_rollouts
        >>> rollouts = collect_rollouts(gym.make("JoSE-MuscleFinger-Muscles-v0"), episodes=2)
        >>> repeats_one_episode(rollouts)  # random play
        False
    """
    ids = np.unique(rollouts.episodes)
    first = rollouts.states[rollouts.episodes == ids[0]] if ids.size else rollouts.states
    others = [rollouts.states[rollouts.episodes == other] for other in ids[1:]]
    if not any(len(other) == len(first) for other in others):
        return False
    return all(
        len(other) <= len(first) and np.array_equal(first[: len(other)], other) for other in others
    )
