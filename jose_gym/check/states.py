"""Held-out states of a body: pink-noise rollouts of its raw env, recorded to be returned to.

:func:`visit_states` rolls the raw env out under pink muscle noise (seed ``seed + episode``,
the play of a shipped model used seed 0, so ``seed=1000`` gives states it never saw) and keeps
one state every ``stride`` steps until each episode ends (terminates, truncates or runs out of
``horizon``); each kept state is both the physics state ``s`` the dynamics model reads and
MuJoCo's full integration state (:data:`jose_gym.body.finite_difference.STATE_SPEC`), which
:func:`restore_state` writes back into the env so that measures at that state
(:mod:`jose_gym.check.measures`) are exact, in any order and as often as needed.
:func:`visit_policy_states` keeps the same record along the episodes of a policy instead (a
trained agent acting on a latent env, say), to check a manifold where an agent goes rather
than where play goes.

Example:
    >>> from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
    >>> env = MuscleFingerReachEnv()
    >>> layout = BodyLayout.from_env(env)
    >>> visited = visit_states(env, layout, 3, stride=5)
    >>> visited.physics.shape, visited.step.tolist()
    ((3, 13), [5, 10, 15])
    >>> restore_state(env, visited, 1)
    >>> bool(np.allclose(find_mujoco(env)[1].qpos, visited.physics[1, :3]))
    True
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from jose_gym.body.finite_difference import STATE_SPEC, actuator_env
from jose_gym.body.mujoco_access import BodyLayout, find_mujoco, physics_state
from jose_gym.body.play import DEFAULT_HORIZON, PINK_STD, colored_noise

__all__ = ["STATE_SEED", "VisitedStates", "restore_state", "visit_policy_states", "visit_states"]

STATE_SEED = 1000
"""Seed of the first rollout (``seed + episode`` for the others): not play's 0."""

_MAX_EPISODES_PER_STATE = 50  # rollouts that end this early cannot give the states


@dataclass(frozen=True, eq=False)
class VisitedStates:
    """States visited by pink-noise rollouts, in visiting order.

    Attributes:
        physics: Float64 ``[S, state_dim]`` physics states ``concat(qpos, qvel, act)``.
        mujoco: Float64 ``[S, mj_stateSize]`` MuJoCo integration states.
        episode: Int64 ``[S]`` the rollout of each state (from 0).
        step: Int64 ``[S]`` the step of each state in its rollout.
    """

    physics: np.ndarray
    mujoco: np.ndarray
    episode: np.ndarray
    step: np.ndarray

    def __len__(self) -> int:
        return int(self.physics.shape[0])


def _horizon(env: Any, horizon: int | None) -> int:
    if horizon is not None:
        return int(horizon)
    spec = getattr(env, "spec", None)
    steps = getattr(spec, "max_episode_steps", None)
    return int(steps) if steps else DEFAULT_HORIZON


def visit_states(
    env: Any,
    layout: BodyLayout,
    n_states: int,
    *,
    stride: int = 6,
    seed: int = STATE_SEED,
    per_episode: int = 0,
    horizon: int | None = None,
) -> VisitedStates:
    """Roll ``env`` out under pink muscle noise and keep one state every ``stride`` steps.

    Each rollout resets with seed ``seed + episode`` and draws its noise
    (:func:`~jose_gym.body.play.colored_noise`, std ``PINK_STD`` of the unit range, clipped)
    from a generator of the same seed; the layout's actuators get it, the others the middle
    of their bounds. States at steps ``stride, 2 stride, ...`` are kept (at most
    ``per_episode`` per rollout when it is positive) until ``n_states`` are. Deterministic for
    an env whose seeded reset is.

    Args:
        env: A (wrapped) MuJoCo env on the muscle action (not a latent env).
        layout: Its actuators and DoFs.
        n_states: States to keep.
        stride: Steps between two kept states.
        seed: Seed of the first rollout.
        per_episode: At most this many states per rollout (0: no cap).
        horizon: Steps per rollout at most; default the env's ``max_episode_steps``, else
            :data:`~jose_gym.body.play.DEFAULT_HORIZON`.

    Returns:
        The states. The env is left where the last rollout stopped.

    Raises:
        ValueError: On a bad size, or if rollouts end too early to give ``n_states`` states
            (a smaller ``stride`` helps).
    """
    if n_states < 1 or stride < 1 or per_episode < 0:
        raise ValueError(
            f"need n_states >= 1, stride >= 1 and per_episode >= 0, got {n_states}, {stride}, "
            f"{per_episode}"
        )
    length = _horizon(env, horizon)
    space = env.action_space
    low, high = np.asarray(space.low, np.float64), np.asarray(space.high, np.float64)
    centre, half = (low + high) / 2.0, (high - low) / 2.0
    ids = list(layout.actuator_ids)
    physics, states, episodes, steps = [], [], [], []
    episode = 0
    while len(physics) < n_states:
        if episode >= _MAX_EPISODES_PER_STATE * n_states:
            raise ValueError(
                f"{episode} rollouts gave only {len(physics)} of {n_states} states one every "
                f"{stride} steps: the episodes end too early; pass a smaller stride"
            )
        rng = np.random.default_rng(seed + episode)
        env.reset(seed=seed + episode)
        noise = np.clip(PINK_STD * colored_noise(length, layout.action_dim, rng), -1.0, 1.0)
        taken = 0
        for t in range(length):
            if per_episode and taken >= per_episode:
                break
            if t and t % stride == 0 and len(physics) < n_states:
                _record(env, layout, physics, states)
                episodes.append(episode)
                steps.append(t)
                taken += 1
            action = centre.copy()
            action[ids] = centre[ids] + half[ids] * noise[t]
            _, _, terminated, truncated, _ = env.step(action.astype(space.dtype))
            if terminated or truncated:
                break
        episode += 1
    return _visited(physics, states, episodes, steps)


def visit_policy_states(
    env: Any,
    act: Callable[[Any], Any],
    layout: BodyLayout,
    *,
    episodes: int = 1,
    stride: int = 6,
    seed: int = STATE_SEED,
    horizon: int | None = None,
) -> VisitedStates:
    """Roll ``env`` out with a policy and keep one state every ``stride`` steps of each episode.

    The same record as :func:`visit_states` (physics state and MuJoCo integration state of
    the env below any action map, :func:`~jose_gym.body.finite_difference.actuator_env`), so
    that :func:`~jose_gym.check.check_manifold` can measure a manifold where an agent goes:
    a trained policy's grasp, say, rather than the spread of pink-noise play.

    Args:
        env: The env the policy acts on (a latent env, or a raw one), reset with seed
            ``seed + episode``.
        act: ``act(observation) -> action`` for ``env`` (e.g. a trained agent's
            deterministic action).
        layout: The body's actuators and DoFs (:class:`~jose_gym.body.mujoco_access.BodyLayout`
            of the raw env).
        episodes: Episodes to roll out; each runs until it terminates, truncates or reaches
            ``horizon`` steps.
        stride: Steps between two kept states (states at steps ``stride, 2 stride, ...``).
        seed: Seed of the first episode's reset.
        horizon: Steps per episode at most; default the env's ``max_episode_steps``, else
            :data:`~jose_gym.body.play.DEFAULT_HORIZON`.

    Returns:
        The states, in visiting order. The env is left where the last episode stopped.

    Raises:
        ValueError: On a bad size, or if no episode lasts ``stride`` steps.

    Example:
        >>> import gymnasium as gym, jose_gym
        >>> env = gym.make("JoSE-MuscleFinger-v0", pretrained=True)
        >>> layout = BodyLayout.from_env(env.unwrapped.raw_env)
        >>> hold = lambda obs: np.zeros(3, np.float32)  # a policy: the latent origin
        >>> visited = visit_policy_states(env, hold, layout, episodes=2, stride=40)
        >>> visited.episode.tolist(), visited.step.tolist()
        ([0, 0, 1, 1], [40, 80, 40, 80])
    """
    if episodes < 1 or stride < 1:
        raise ValueError(f"need episodes >= 1 and stride >= 1, got {episodes} and {stride}")
    length = _horizon(env, horizon)
    raw = actuator_env(env)
    physics: list[np.ndarray] = []
    states: list[np.ndarray] = []
    kept_episodes: list[int] = []
    steps: list[int] = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        for t in range(length):
            if t and t % stride == 0:
                _record(raw, layout, physics, states)
                kept_episodes.append(episode)
                steps.append(t)
            obs, _, terminated, truncated, _ = env.step(act(obs))
            if terminated or truncated:
                break
    if not physics:
        raise ValueError(
            f"no episode of the policy lasted {stride} steps, so no state was kept: pass a "
            "smaller stride"
        )
    return _visited(physics, states, kept_episodes, steps)


def _record(
    env: Any, layout: BodyLayout, physics: list[np.ndarray], states: list[np.ndarray]
) -> None:
    """Append the env's physics state and MuJoCo integration state to the lists."""
    model, data = find_mujoco(env)
    physics.append(physics_state(model, data, layout.actuator_ids))
    saved = np.empty(mujoco.mj_stateSize(model, STATE_SPEC))
    mujoco.mj_getState(model, data, saved, STATE_SPEC)
    states.append(saved)


def _visited(
    physics: list[np.ndarray], states: list[np.ndarray], episodes: list[int], steps: list[int]
) -> VisitedStates:
    return VisitedStates(
        np.stack(physics),
        np.stack(states),
        np.asarray(episodes, np.int64),
        np.asarray(steps, np.int64),
    )


def restore_state(env: Any, visited: VisitedStates, index: int) -> None:
    """Write state ``index`` of ``visited`` back into the env's ``MjData`` (exactly: every
    quantity ``mj_step`` reads), to measure there; the env's Python-side state (episode
    counters, goals) is not touched."""
    model, data = find_mujoco(env)
    mujoco.mj_setState(model, data, visited.mujoco[index], STATE_SPEC)
