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

Each choice is made once: :func:`env_recipe` turns a task and an algorithm entry into an
:class:`EnvRecipe` (the id to build, its keyword arguments, the wrapper, the normalised keys),
and :func:`agent_settings` an entry and a run's overrides into the agent's whole settings;
:func:`make_env_from`, :func:`make_vec_env_from` and :func:`build_agent_from` build from them
without looking anything up again (:mod:`jose_gym.experiments.plan` holds a run's).
:func:`make_env`, :func:`make_vec_env` and :func:`build_agent` are the same steps from names.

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
from dataclasses import dataclass, field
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
from jose_gym.experiments.algorithms import ALGORITHMS, NET_ARCH, ActionKind, Algorithm, algorithm
from jose_gym.experiments.episodes import EpisodeStatistics, FiniteSteps, ReplayableEpisodes
from jose_gym.experiments.parallel import make_sub_envs
from jose_gym.manifold import ManifoldConfig

__all__ = [
    "ALGORITHMS",
    "SAC_DEFAULTS",
    "EnvRecipe",
    "UnknownTaskError",
    "agent_settings",
    "build_agent",
    "build_agent_from",
    "default_rank",
    "env_recipe",
    "latent_task",
    "make_env",
    "make_env_from",
    "make_vec_env",
    "make_vec_env_from",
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
    return _latent_id(task, algorithm(algo))


def _latent_id(task: str, entry: Algorithm) -> str | None:
    """:func:`latent_task` for a registry entry."""
    if entry.actions != "task":
        return None
    resolve_task(task)  # registers the ids, and names an unknown task
    raw, _ = split_latent_id(task)
    return task if raw != task else None


def run_env_id(task: str, algo: str) -> str:
    """The id of the env ``algo`` trains on for ``task``: latent (:func:`latent_task`) or raw."""
    return latent_task(task, algo) or resolve_task(task)


@dataclass(frozen=True)
class EnvRecipe:
    """What every env of ``algo`` on ``task`` is built from (module table), chosen once.

    Made by :func:`env_recipe`; :func:`make_env_from` builds an env of it, in this process or
    in a worker (it pickles).

    Attributes:
        task: The task as given (a name or id); building an env registers its ids first.
        algo: The algorithm's name.
        env_id: The id built: the latent id, or the raw muscle env's.
        make_kwargs: Keyword arguments of ``gym.make`` (a latent env's manifold settings; empty
            for a raw id). Read, never changed.
        actions: What the agent acts in
            (:attr:`~jose_gym.experiments.algorithms.Algorithm.actions`): ``"josepi"``
            observes the physics state, ``"sar"`` / ``"sdsar"`` act on synergies.
        actuators: The actuators JoSEPi's physics-state observation covers (``None``
            otherwise).
        norm_obs_keys: The observation keys ``VecNormalize`` normalises (``None``: all).
    """

    task: str
    algo: str
    env_id: str
    make_kwargs: Mapping[str, Any] = field(default_factory=dict)
    actions: ActionKind = "task"
    actuators: str | None = None
    norm_obs_keys: tuple[str, ...] | None = None


def env_recipe(task: str, entry: Algorithm, manifold: Mapping[str, Any] | None = None) -> EnvRecipe:
    """The :class:`EnvRecipe` of ``entry`` on ``task``.

    Args:
        task: Task name or id (:func:`resolve_task`).
        entry: The algorithm's registry entry (:func:`~jose_gym.experiments.algorithms.algorithm`).
        manifold: Keyword arguments of a latent env (:func:`latent_task`), e.g.
            ``{"pretrained": True}``; ignored for any other env.

    Raises:
        UnknownTaskError: For an unknown task.

    Example:
        >>> recipe = env_recipe("MuscleFinger", algorithm("josepi"))
        >>> recipe.env_id, recipe.actuators, recipe.norm_obs_keys
        ('JoSE-MuscleFinger-Muscles-v0', 'muscles', ('observation',))
    """
    latent = _latent_id(task, entry)
    if latent is not None:
        env_id, make_kwargs = latent, dict(manifold or {})
    else:
        env_id, make_kwargs = resolve_task(task), {}
    josepi = entry.actions == "josepi"
    return EnvRecipe(
        task=task,
        algo=entry.name,
        env_id=env_id,
        make_kwargs=make_kwargs,
        actions=entry.actions,
        actuators=task_actuators(task) if josepi else None,
        norm_obs_keys=(OBSERVATION_KEY,) if josepi else None,
    )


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
    return make_env_from(env_recipe(task, algorithm(algo), manifold), synergies=synergies)


def make_env_from(
    recipe: EnvRecipe, *, synergies: SARSynergies | SDSARSynergies | None = None
) -> gym.Env:
    """One env of ``recipe`` (:func:`make_env`), with episode bookkeeping.

    Raises:
        ValueError: Synergies missing or of the wrong kind for ``sar`` / ``sdsar``.
    """
    resolve_task(recipe.task)  # registers the ids in this process (a worker's first env)
    env = gym.make(recipe.env_id, **dict(recipe.make_kwargs))
    kind = recipe.actions
    if kind == "josepi":
        env = PhysicsStateObservation(env, actuators=recipe.actuators)
    elif kind in ("sar", "sdsar"):
        expected = SARSynergies if kind == "sar" else SDSARSynergies
        if not isinstance(synergies, expected):
            raise ValueError(
                f"algo {recipe.algo!r} needs {expected.__name__} synergies from a play phase, "
                f"got {type(synergies).__name__}; fit them on play data with "
                f"{expected.__name__}.fit (jose_gym.baselines)"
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
    recipe = env_recipe(task, algorithm(algo), manifold)
    return make_vec_env_from(recipe, seed, synergies=synergies, n_envs=n_envs, processes=processes)


def make_vec_env_from(
    recipe: EnvRecipe,
    seed: int,
    *,
    synergies: SARSynergies | SDSARSynergies | None = None,
    n_envs: int = 1,
    processes: bool | None = None,
) -> VecNormalize:
    """``n_envs`` envs of ``recipe``, seeded and normalised as in :func:`make_vec_env`."""
    if n_envs < 1:
        raise ValueError(f"n_envs must be >= 1, got {n_envs}")
    one_env = functools.partial(make_env_from, recipe, synergies=synergies)
    if processes is None:
        processes = n_envs > 1
    if processes:
        one_env().close()
    venv = make_sub_envs([one_env] * n_envs, processes=processes)
    venv.seed(seed)
    return VecNormalize(
        venv,
        norm_obs=True,
        norm_reward=False,
        clip_obs=OBS_CLIP,
        gamma=float(SAC_DEFAULTS["gamma"]),  # unused: rewards are not normalised
        norm_obs_keys=None if recipe.norm_obs_keys is None else list(recipe.norm_obs_keys),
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
    _check_options(entry, overrides)
    settings = agent_settings(entry, overrides, n_envs=env.num_envs)
    return build_agent_from(entry, env, seed=seed, settings=settings)


def agent_settings(
    entry: Algorithm, overrides: Mapping[str, Any], *, n_envs: int
) -> dict[str, Any]:
    """The whole settings of ``entry``'s agent on ``n_envs`` sub-envs: its registry defaults,
    Table I's ``gradient_steps`` for the round (:func:`build_agent`), the networks
    :data:`~jose_gym.experiments.algorithms.NET_ARCH`, then ``overrides`` (a ``policy_kwargs``
    given is merged over the registry's). Nothing is checked or built: the values are those a
    run spec holds (a JoSEPi ``manifold`` stays its JSON form).

    Example:
        >>> settings = agent_settings(algorithm("sac"), {"train_freq": 4}, n_envs=2)
        >>> settings["gradient_steps"], settings["policy_kwargs"]
        (8, {'net_arch': [400, 300]})
    """
    defaults = dict(entry.defaults)
    policy_defaults = dict(defaults.pop("policy_kwargs", {}))  # lattice's noise settings
    if entry.off_policy and "gradient_steps" not in overrides:
        defaults["gradient_steps"] = _table_i_gradient_steps(
            defaults, overrides.get("train_freq", defaults["train_freq"]), n_envs
        )
    settings = {**defaults, "policy_kwargs": {"net_arch": list(NET_ARCH)}, **overrides}
    settings["policy_kwargs"] = {**policy_defaults, **settings["policy_kwargs"]}
    return settings


def build_agent_from(
    entry: Algorithm,
    env: VecNormalize,
    *,
    seed: int,
    settings: Mapping[str, Any],
    device: str | None = None,
) -> BaseAlgorithm:
    """The agent of ``entry`` with ``settings`` (:func:`agent_settings`) on ``env``.

    Args:
        entry: The algorithm's registry entry.
        env: From :func:`make_vec_env_from` with the same entry's recipe.
        seed: Seed of the agent (networks, sampling).
        settings: Its whole settings; a JoSEPi ``manifold`` in its JSON form becomes a
            :class:`~jose_gym.manifold.ManifoldConfig`.
        device: Torch device (``None``: the agent class's default).

    Raises:
        ValueError: For an option the algorithm does not take (it names the algorithm).
    """
    _check_options(entry, settings)
    kwargs = dict(settings)
    if isinstance(kwargs.get("manifold"), Mapping):  # a run spec's JSON form
        kwargs["manifold"] = ManifoldConfig.from_kwargs(kwargs["manifold"])
    if device is not None:
        kwargs["device"] = device
    return entry.agent_class(policy=entry.policy, env=env, seed=seed, **kwargs)


def _check_options(entry: Algorithm, options: Mapping[str, Any]) -> None:
    """Refuse options ``entry``'s agent does not take, naming the algorithms that do."""
    foreign = sorted(set(options) - entry.settings())
    if foreign:
        owners = [a.name for a in ALGORITHMS.values() if set(foreign) <= a.settings()]
        where = f" ({', '.join(owners)} only)" if owners else ""
        raise ValueError(f"options {foreign} do not apply to {entry.name!r}{where}")
