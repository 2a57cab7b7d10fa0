"""What acts in a video: seeded random actions, or a trained agent's policy.

A :class:`~jose_gym.rendering.Policy` maps an observation to the action the env steps with and
to the values the overlay shows (:func:`~jose_gym.rendering.draw_overlay`):
:func:`~jose_gym.rendering.random_policy` samples the env's action space (random latents on a
latent env), :func:`~jose_gym.rendering.agent_policy` runs a Stable-Baselines3 agent's
deterministic policy and shows a manifold agent's latent mean.

Example:
    >>> import gymnasium as gym, jose_gym
    >>> policy = random_policy(gym.make("JoSE-MuscleFinger-v0"), seed=0)
    >>> policy.label, policy.size == policy.act(None)[1].size
    ('latent z', True)
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["Policy", "agent_policy", "random_policy"]


@dataclass(frozen=True)
class Policy:
    """What acts in a video: ``act(obs) -> (action, shown)``, and how to show ``shown``.

    Attributes:
        act: Maps the env's observation to the action it steps with and the values the
            overlay's bar chart shows (the latent action).
        size: Number of shown values (the reset frame, before any action, shows zeros).
        label: The shown values' name in the overlay (``"latent z"``, ``"action"``).
        limit: Value of a full bar.
    """

    act: Callable[[Any], tuple[np.ndarray, np.ndarray]]
    size: int
    label: str = "latent z"
    limit: float = 1.0


def _action_limit(space: Any) -> float:
    low, high = getattr(space, "low", None), getattr(space, "high", None)
    if low is None or high is None:
        return 1.0
    bound = float(np.max(np.abs(np.concatenate([np.ravel(low), np.ravel(high)]))))
    return bound if math.isfinite(bound) and bound > 0 else 1.0


def _flat_size(space: Any) -> int:
    shape = getattr(space, "shape", None) or ()
    return int(np.prod(shape)) if shape else 1


def random_policy(env: Any, seed: int | None = None, *, label: str = "latent z") -> Policy:
    """Uniform random actions from the env's action space, seeded: random latents on a
    latent env (``label`` names them in the overlay).

    Example:
        >>> import gymnasium as gym, jose_gym
        >>> policy = random_policy(gym.make("JoSE-MuscleFinger-Muscles-v0"), seed=0, label="action")
        >>> action, shown = policy.act(None)
        >>> action.shape, policy.size, policy.label, policy.limit
        ((7,), 7, 'action', 1.0)
    """
    space = env.action_space
    space.seed(seed)

    def act(obs: Any) -> tuple[np.ndarray, np.ndarray]:
        action = np.asarray(space.sample())
        return action, action

    return Policy(act, _flat_size(space), label, _action_limit(space))


def agent_policy(agent: Any, normalize: Any | None = None, *, label: str | None = None) -> Policy:
    """A Stable-Baselines3 agent's deterministic policy (as ``jose eval`` runs it).

    A manifold agent (JoSEPi) shows its latent mean ``z`` (a full bar is 3: the latent is
    Gaussian, unbounded); any other agent shows the action it sends (on a latent env, that
    is the latent).

    Args:
        agent: The agent (:func:`jose_gym.experiments.run.load_trained`).
        normalize: The run's ``VecNormalize``, whose fixed statistics normalise the raw
            env's observations as the agent saw them; ``None`` for none.
        label: The shown values' name (default ``"latent z"`` for a manifold agent, else
            ``"action"``).
    """
    import torch

    actor = getattr(agent, "actor", None)
    latent = hasattr(actor, "latent_distribution")

    def act(obs: Any) -> tuple[np.ndarray, np.ndarray]:
        seen = normalize.normalize_obs(obs) if normalize is not None else obs
        action, _ = agent.predict(seen, deterministic=True)
        if not latent:
            return action, action
        with torch.no_grad():
            tensor, _ = agent.policy.obs_to_tensor(seen)
            mean, _ = actor.latent_distribution(tensor)
        return action, mean.reshape(-1).cpu().numpy()

    if latent:
        return Policy(act, int(actor.latent_dim), label or "latent z", 3.0)
    space = agent.action_space
    return Policy(act, _flat_size(space), label or "action", _action_limit(space))
