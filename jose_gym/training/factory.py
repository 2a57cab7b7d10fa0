"""Build the envs and agents of ``jose train``: JoSEPi and the paper's baselines, same settings.

Every algorithm trains on the raw muscle env of a task (``JoSE-<task>-Muscles-v0``) through
the same stack, so that the comparison differs only in the action representation:

| algo | env wrapper | agent |
|---|---|---|
| ``josepi`` | ``PhysicsStateObservation`` | :class:`~jose_gym.agents.JoSEPi` |
| ``sac`` | none | Stable-Baselines3 ``SAC`` on the muscles |
| ``sar`` | ``SARActionWrapper`` (:mod:`jose_gym.baselines.synergy_wrappers`) | ``SAC`` |
| ``sdsar`` | ``SDSARActionWrapper`` (same module) | ``SAC`` |

then :class:`~jose_gym.training.episodes.FiniteSteps` (a non-finite step ends the episode
and is counted), :class:`~jose_gym.training.episodes.EpisodeStatistics`,
:class:`~jose_gym.training.episodes.ReplayableEpisodes`, a ``DummyVecEnv`` and ``VecNormalize``
(running mean and std of the observation, clipped at 10, no reward normalisation: Table I).
Agent defaults are the paper's Table I (:data:`SAC_DEFAULTS`); with one env, one gradient
step per env step.

Example:
    >>> env = make_vec_env("MuscleFinger", "sac", seed=0)
    >>> agent = build_agent("sac", env, seed=0, learning_starts=10, batch_size=8,
    ...                     policy_kwargs={"net_arch": [16]})
    >>> agent.gamma, agent.tau, env.venv.envs[0].spec.id
    (0.98, 0.02, 'JoSE-MuscleFinger-Muscles-v0')
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
from stable_baselines3 import SAC
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from jose_gym.agents import OBSERVATION_KEY, JoSEPi, PhysicsStateObservation
from jose_gym.baselines.sar import SARSynergies
from jose_gym.baselines.sdsar_synergies import SDSARSynergies
from jose_gym.baselines.synergy_wrappers import SARActionWrapper, SDSARActionWrapper
from jose_gym.envs.registration import task_names
from jose_gym.training.episodes import EpisodeStatistics, FiniteSteps, ReplayableEpisodes

__all__ = [
    "ALGORITHMS",
    "SAC_DEFAULTS",
    "UnknownTaskError",
    "build_agent",
    "default_rank",
    "make_env",
    "make_vec_env",
    "resolve_task",
]

ALGORITHMS = ("josepi", "sac", "sar", "sdsar")
"""Algorithms ``jose train`` knows."""

SAC_DEFAULTS: Mapping[str, Any] = {
    "learning_rate": 3e-4,
    "buffer_size": 300_000,
    "learning_starts": 3000,
    "batch_size": 256,
    "tau": 0.02,
    "gamma": 0.98,
    "train_freq": 1,
    "gradient_steps": 1,
    "ent_coef": "auto",
}
"""Paper Table I, shared by every agent (networks [400, 300] come from :func:`build_agent`)."""

NET_ARCH = [400, 300]
OBS_CLIP = 10.0


class UnknownTaskError(ValueError):
    """A task name that is not registered; the message lists what exists."""


def _register() -> None:
    import myosuite  # noqa: F401  (registers MyoSuite's own ids)

    import jose_gym  # noqa: F401  (registers the JoSE ids)


def resolve_task(task: str) -> str:
    """The raw muscle env id of a task: a name, a latent id, a raw id or any registered id.

    ``"PenTwirl"``, ``"JoSE-PenTwirl-v0"`` and ``"JoSE-PenTwirl-Muscles-v0"`` all give
    ``"JoSE-PenTwirl-Muscles-v0"``; another registered Gymnasium id is returned unchanged.

    Raises:
        UnknownTaskError: If nothing of that name is registered; lists the JoSE tasks and
            close matches.

    Example:
        >>> resolve_task("JoSE-PenTwirl-v0")
        'JoSE-PenTwirl-Muscles-v0'
    """
    _register()
    names = task_names()
    if task in names:
        return f"JoSE-{task}-Muscles-v0"
    spec = gym.registry.get(task)
    if spec is not None:
        raw = spec.kwargs.get("raw_id")
        return raw if isinstance(raw, str) else task
    close = difflib.get_close_matches(task, [*names, *gym.registry], n=5, cutoff=0.6)
    hint = f" (did you mean {', '.join(close)}?)" if close else ""
    raise UnknownTaskError(
        f"unknown task {task!r}{hint}; JoSE tasks: {', '.join(names)}, or any registered "
        "Gymnasium id of a muscle-driven MuJoCo env"
    )


def default_rank(task: str) -> int:
    """JoSEPi's manifold dimension for a task: its latent id's rank, else the paper's 15.

    Example:
        >>> default_rank("PenTwirl"), default_rank("MuscleFinger")
        (15, 3)
    """
    raw = resolve_task(task)
    for spec in gym.registry.values():
        if spec.kwargs.get("raw_id") == raw and "rank" in spec.kwargs:
            return int(spec.kwargs["rank"])
    return 15


def _check_algo(algo: str) -> None:
    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}; use one of {', '.join(ALGORITHMS)}")


def make_env(
    task: str, algo: str, *, synergies: SARSynergies | SDSARSynergies | None = None
) -> gym.Env:
    """One env of ``algo`` on ``task`` (module table), with episode bookkeeping.

    Args:
        task: Task name or id (:func:`resolve_task`).
        algo: One of :data:`ALGORITHMS`.
        synergies: The fitted synergies of ``sar`` / ``sdsar``.

    Raises:
        ValueError: Unknown algorithm, or synergies missing or of the wrong kind.
    """
    _check_algo(algo)
    env = gym.make(resolve_task(task))
    if algo == "josepi":
        env = PhysicsStateObservation(env)
    elif algo in ("sar", "sdsar"):
        kind = SARSynergies if algo == "sar" else SDSARSynergies
        if not isinstance(synergies, kind):
            raise ValueError(
                f"algo {algo!r} needs {kind.__name__} synergies from a play phase, got "
                f"{type(synergies).__name__}; fit them with jose_gym.training.fit_synergies"
            )
        wrapper = SARActionWrapper if algo == "sar" else SDSARActionWrapper
        env = wrapper(env, synergies)
    return ReplayableEpisodes(EpisodeStatistics(FiniteSteps(env)))


def make_vec_env(
    task: str,
    algo: str,
    seed: int,
    *,
    synergies: SARSynergies | SDSARSynergies | None = None,
    n_envs: int = 1,
) -> VecNormalize:
    """``n_envs`` envs of :func:`make_env`, seeded from ``seed``, with observation normalisation.

    Returns:
        A ``VecNormalize`` (observations only, clip 10) over a ``DummyVecEnv``.
    """
    venv = DummyVecEnv([lambda: make_env(task, algo, synergies=synergies)] * n_envs)
    venv.seed(seed)
    keys = [OBSERVATION_KEY] if algo == "josepi" else None
    return VecNormalize(
        venv,
        norm_obs=True,
        norm_reward=False,
        clip_obs=OBS_CLIP,
        gamma=float(SAC_DEFAULTS["gamma"]),
        norm_obs_keys=keys,
    )


def build_agent(algo: str, env: VecNormalize, *, seed: int, **overrides: Any) -> SAC:
    """The agent of ``algo`` with Table I settings; ``overrides`` replace any of them.

    Args:
        algo: One of :data:`ALGORITHMS`.
        env: From :func:`make_vec_env` with the same ``algo``.
        seed: Seed of the agent (networks, sampling).
        **overrides: Agent kwargs (``learning_starts``, ``policy_kwargs``, JoSEPi's ``rank``,
            ``dynamics_learning_rate``, ``dynamics`` ...).

    Returns:
        A :class:`~jose_gym.agents.JoSEPi` for ``"josepi"``, else a ``SAC``.
    """
    _check_algo(algo)
    kwargs = {**SAC_DEFAULTS, "policy_kwargs": {"net_arch": list(NET_ARCH)}, **overrides}
    if algo == "josepi":
        return JoSEPi(env, seed=seed, **kwargs)
    josepi_only = sorted(set(overrides) - set(SAC.__init__.__code__.co_varnames))
    if josepi_only:
        raise ValueError(f"options {josepi_only} apply to josepi only, not to {algo!r}")
    return SAC("MlpPolicy", env, seed=seed, **kwargs)
