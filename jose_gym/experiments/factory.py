"""Build the envs and agents of ``jose train``: JoSEPi, standard agents and the baselines.

Every algorithm (:mod:`jose_gym.experiments.algorithms`) trains through the same stack, so that a
comparison differs only in the action representation:

| ``algo`` and task | env |
|---|---|
| ``sac``, ``lattice``, ``td3``, ``ppo`` on a latent id | ``JoSE-<task>-v0``, frozen manifold |
| ``sac``, ``lattice``, ``td3``, ``ppo`` on a raw id or name | raw ``JoSE-<task>-Muscles-v0`` |
| ``josepi`` | ``PhysicsStateObservation`` over the raw muscles |
| ``sar`` / ``sdsar`` | ``SARActionWrapper`` / ``SDSARActionWrapper`` (:mod:`jose_gym.baselines`) |

then :class:`~jose_gym.experiments.episodes.FiniteSteps` (a non-finite step ends the episode
and is counted), :class:`~jose_gym.experiments.episodes.EpisodeStatistics`,
:class:`~jose_gym.experiments.episodes.ReplayableEpisodes`; ``n_envs`` of these stacks side by
side (:mod:`jose_gym.experiments.parallel`: in this process for one, one worker process each for
more) and ``VecNormalize`` over them (running mean and std of the observation over every
sub-env's steps, clipped at 10, no reward normalisation: Table I).

With ``n_envs`` envs an off-policy agent counts ``train_freq`` in vector steps, as
Stable-Baselines3 does (a round is ``train_freq x n_envs`` env steps), and
:func:`build_agent` sets an unset ``gradient_steps`` to ``train_freq x n_envs``, so that every
``n_envs`` and ``train_freq`` keeps Table I's update-to-data ratio (one gradient step per env
step; the paper's 20 envs x 20 steps is ``n_envs=20, train_freq=20``: 400 a round); a
``gradient_steps`` given is taken as it is, per round (:mod:`jose_gym.experiments.algorithms`).

Example:
    >>> env = make_vec_env("MuscleFinger", "sac", seed=0)
    >>> agent = build_agent("sac", env, seed=0, learning_starts=10, batch_size=8,
    ...                     policy_kwargs={"net_arch": [16]})
    >>> agent.gamma, agent.tau, env.venv.envs[0].spec.id
    (0.98, 0.02, 'JoSE-MuscleFinger-Muscles-v0')
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecNormalize

from jose_gym.agents import OBSERVATION_KEY, PhysicsStateObservation
from jose_gym.baselines.sar import SARSynergies
from jose_gym.baselines.sdsar_synergies import SDSARSynergies
from jose_gym.baselines.synergy_wrappers import SARActionWrapper, SDSARActionWrapper
from jose_gym.envs.registration import (
    UnknownTaskError,
    default_rank,
    resolve_task,
    split_latent_id,
    task_actuators,
)
from jose_gym.experiments.algorithms import ALGORITHMS, NET_ARCH, algorithm
from jose_gym.experiments.episodes import EpisodeStatistics, FiniteSteps, ReplayableEpisodes
from jose_gym.experiments.parallel import make_sub_envs
from jose_gym.manifold import ManifoldConfig

__all__ = [
    "ALGORITHMS",
    "SAC_DEFAULTS",
    "UnknownTaskError",
    "build_agent",
    "default_rank",
    "latent_task",
    "make_env",
    "make_vec_env",
    "resolve_task",
    "run_env_id",
    "task_actuators",
]

SAC_DEFAULTS: Mapping[str, Any] = ALGORITHMS["sac"].defaults
"""SAC's settings: paper Table I (:data:`jose_gym.experiments.algorithms.TABLE_I`)."""

OBS_CLIP = 10.0


def latent_task(task: str, algo: str) -> str | None:
    """The latent id ``algo`` trains on for ``task``, or ``None`` when it acts otherwise.

    Only algorithms that act in the task's own action (``sac``, ``lattice``, ``td3``, ``ppo``)
    and only latent ids (``JoSE-<task>-v0``) train on a latent env.

    Example:
        >>> latent_task("JoSE-PenTwirl-v0", "ppo"), latent_task("JoSE-PenTwirl-v0", "josepi")
        ('JoSE-PenTwirl-v0', None)
        >>> latent_task("PenTwirl", "ppo") is None
        True
    """
    if algorithm(algo).actions != "task":
        return None
    resolve_task(task)  # registers the ids, and names an unknown task
    raw, _ = split_latent_id(task)
    return task if raw != task else None


def run_env_id(task: str, algo: str) -> str:
    """The id of the env ``algo`` trains on for ``task``: latent (:func:`latent_task`) or raw."""
    return latent_task(task, algo) or resolve_task(task)


def make_env(
    task: str,
    algo: str,
    *,
    synergies: SARSynergies | SDSARSynergies | None = None,
    manifold: Mapping[str, Any] | None = None,
) -> gym.Env:
    """One env of ``algo`` on ``task`` (module table), with episode bookkeeping.

    Args:
        task: Task name or id (:func:`resolve_task`).
        algo: A name of :data:`ALGORITHMS`.
        synergies: The fitted synergies of ``sar`` / ``sdsar``.
        manifold: Keyword arguments of a latent env (:func:`latent_task`), e.g.
            ``{"pretrained": True}``.

    Raises:
        ValueError: Unknown algorithm, or synergies missing or of the wrong kind.
    """
    kind = algorithm(algo).actions
    latent = latent_task(task, algo)
    if latent is not None:
        env = gym.make(latent, **dict(manifold or {}))
    else:
        env = gym.make(resolve_task(task))
    if kind == "josepi":
        env = PhysicsStateObservation(env, actuators=task_actuators(task))
    elif kind in ("sar", "sdsar"):
        expected = SARSynergies if kind == "sar" else SDSARSynergies
        if not isinstance(synergies, expected):
            raise ValueError(
                f"algo {algo!r} needs {expected.__name__} synergies from a play phase, got "
                f"{type(synergies).__name__}; fit them with jose_gym.experiments.fit_synergies"
            )
        wrapper = SARActionWrapper if kind == "sar" else SDSARActionWrapper
        env = wrapper(env, synergies)
    return ReplayableEpisodes(EpisodeStatistics(FiniteSteps(env)))


def make_vec_env(
    task: str,
    algo: str,
    seed: int,
    *,
    synergies: SARSynergies | SDSARSynergies | None = None,
    manifold: Mapping[str, Any] | None = None,
    n_envs: int = 1,
    processes: bool | None = None,
) -> VecNormalize:
    """``n_envs`` envs of :func:`make_env`, seeded from ``seed``, with observation normalisation.

    Sub-env ``i`` numbers its episodes from
    :func:`~jose_gym.experiments.parallel.sub_env_seed` ``(seed, i)`` (``seed`` for the first).

    Args:
        task: As for :func:`make_env`.
        algo: As for :func:`make_env`.
        seed: The run's seed.
        synergies: As for :func:`make_env`.
        manifold: As for :func:`make_env`.
        n_envs: Number of sub-envs.
        processes: Step them in worker processes; default: when ``n_envs > 1``. With
            processes, one env is first built here, so that bad settings raise here, with
            their own type and message.

    Returns:
        A ``VecNormalize`` (observations only, clip 10) over the sub-envs
        (:func:`~jose_gym.experiments.parallel.make_sub_envs`).
    """
    if n_envs < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs}")
    one_env = functools.partial(make_env, task, algo, synergies=synergies, manifold=manifold)
    if processes is None:
        processes = n_envs > 1
    if processes:
        one_env().close()
    venv = make_sub_envs([one_env] * n_envs, processes=processes)
    venv.seed(seed)
    keys = [OBSERVATION_KEY] if algorithm(algo).actions == "josepi" else None
    return VecNormalize(
        venv,
        norm_obs=True,
        norm_reward=False,
        clip_obs=OBS_CLIP,
        gamma=float(SAC_DEFAULTS["gamma"]),  # unused: rewards are not normalised
        norm_obs_keys=keys,
    )


def _table_i_gradient_steps(defaults: Mapping[str, Any], train_freq: Any, n_envs: int) -> int:
    """Gradient steps a round that keep the default update-to-data ratio for a ``train_freq``
    of vector steps on ``n_envs`` envs (a ``train_freq`` in episodes keeps the default)."""
    ratio = int(defaults["gradient_steps"]) / int(defaults["train_freq"])
    if isinstance(train_freq, bool) or not isinstance(train_freq, int):
        return int(defaults["gradient_steps"]) * n_envs  # (n, "episode"): no env-step count
    return max(1, round(ratio * train_freq * n_envs))


def build_agent(algo: str, env: VecNormalize, *, seed: int, **overrides: Any) -> BaseAlgorithm:
    """The agent of ``algo`` with its registry defaults; ``overrides`` replace any of them.

    Args:
        algo: A name of :data:`ALGORITHMS`.
        env: From :func:`make_vec_env` with the same ``algo``.
        seed: Seed of the agent (networks, sampling).
        **overrides: Agent kwargs (``learning_starts``, ``policy_kwargs``, JoSEPi's ``rank``,
            ``dynamics_learning_rate``, ``dynamics`` ...).

    An off-policy agent whose ``overrides`` leave ``gradient_steps`` unset keeps its
    default's ratio of gradient steps to env steps (Table I's one per env step) for any
    ``train_freq`` and ``n`` sub-envs: ``train_freq x n`` a round (module docs); given, they
    are taken as they are. A registry ``policy_kwargs`` default
    (``lattice``'s noise settings) is merged under the ``policy_kwargs`` given.

    Returns:
        The agent, of the registry's class for ``algo``.

    Raises:
        ValueError: For an option the algorithm does not take (it names the algorithm).
    """
    entry = algorithm(algo)
    foreign = sorted(set(overrides) - entry.settings())
    if foreign:
        owners = [a.name for a in ALGORITHMS.values() if set(foreign) <= a.settings()]
        where = f" ({', '.join(owners)} only)" if owners else ""
        raise ValueError(f"options {foreign} do not apply to {algo!r}{where}")
    defaults = dict(entry.defaults)
    policy_defaults = dict(defaults.pop("policy_kwargs", {}))  # lattice's noise settings
    if entry.off_policy and "gradient_steps" not in overrides:
        defaults["gradient_steps"] = _table_i_gradient_steps(
            defaults, overrides.get("train_freq", defaults["train_freq"]), env.num_envs
        )
    kwargs = {**defaults, "policy_kwargs": {"net_arch": list(NET_ARCH)}, **overrides}
    kwargs["policy_kwargs"] = {**policy_defaults, **kwargs["policy_kwargs"]}
    if isinstance(kwargs.get("manifold"), Mapping):  # a run spec's JSON form
        kwargs["manifold"] = ManifoldConfig.from_kwargs(kwargs["manifold"])
    return entry.agent_class(policy=entry.policy, env=env, seed=seed, **kwargs)
