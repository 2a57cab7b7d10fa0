"""A run's plan: its :class:`~jose_gym.experiments.run_spec.RunSpec` resolved once into what
builds it.

A spec holds names: a task, an algorithm, the agent settings a person changed. Building a run
from names means looking each one up: the algorithm's registry entry, whether the task is a
latent id or a raw one, which wrapper the algorithm needs, the agent's defaults. Done where
each piece is built, the same lookups ran again for the training envs, the evaluation env, the
agent and the restore of a checkpoint, each in a slightly different place. :func:`resolve_plan`
does them once, before anything is built, and a :class:`RunPlan` holds their answers, so that
:func:`~jose_gym.experiments.run.start_run`, :func:`~jose_gym.experiments.run.resume_run` and
:func:`~jose_gym.experiments.run.load_trained` (and the training session) build every env and
agent of a run from the same answers:

- :attr:`~RunPlan.algorithm`: the registry entry (:mod:`jose_gym.experiments.algorithms`):
  agent class, policy, what it acts in;
- :attr:`~RunPlan.env`: the env factory's :class:`~jose_gym.experiments.factory.EnvRecipe`:
  the latent id with its frozen manifold (``--dynamics``, ``--subspace``, ``--rank``) or the
  raw id, the SAR / SD-SAR synergy wrapper or JoSEPi's physics-state env, the observation keys
  normalised; :attr:`~RunPlan.n_envs` of them train, one (in this process) evaluates
  (:meth:`~RunPlan.eval_vec_env`: with a manifold fine-tuned online, frozen, on lent weights);
- :attr:`~RunPlan.agent_kwargs`: the agent's whole settings, defaults applied: Table I's, the
  networks, the replay buffer cut to the run's budget, the gradient steps of a round on
  ``n_envs`` envs;
- :attr:`~RunPlan.eval_seed`: the first seed of the evaluation episodes, apart from the
  training ones.

Nothing is built or checked against the body while resolving; the checks that need an env or
an agent (a manifold's checkpoint, an option the agent does not take) come when that is built,
with their own messages (:class:`~jose_gym.experiments.run_spec.RunError`).

Example:
    >>> plan = resolve_plan(RunSpec("MuscleFinger", "sac", total_timesteps=300))
    >>> plan.env_id, plan.agent_kwargs["buffer_size"], plan.agent_kwargs["gradient_steps"]
    ('JoSE-MuscleFinger-Muscles-v0', 300, 1)
    >>> agent = plan.build_agent(plan.vec_env())  # one env, in this process
    >>> agent.gamma, agent.buffer_size
    (0.98, 300)
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import functools
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import gymnasium as gym
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from jose_gym.baselines.sar import SARSynergies
from jose_gym.baselines.sdsar_synergies import SDSARSynergies
from jose_gym.dynamics import DynamicsCheckpointError
from jose_gym.experiments.algorithms import Algorithm, algorithm
from jose_gym.experiments.checkpoint import MANIFOLD_FILE
from jose_gym.experiments.factory import (
    EnvRecipe,
    agent_settings,
    build_agent_from,
    env_recipe,
    make_env_from,
    make_vec_env_from,
)
from jose_gym.experiments.online_manifold import frozen_settings, learns_online
from jose_gym.experiments.parallel import SubEnvError, make_sub_envs
from jose_gym.experiments.run_directory import SYNERGIES_FILE
from jose_gym.experiments.run_spec import RunError, RunSpec

__all__ = ["EVALUATION_SEED_OFFSET", "RunPlan", "resolve_plan"]

EVALUATION_SEED_OFFSET = 1_000_003
"""Evaluation episodes are seeded ``seed + offset``: disjoint from the training episodes."""

Synergies = SARSynergies | SDSARSynergies


@dataclass(frozen=True)
class RunPlan:
    """A :class:`~jose_gym.experiments.run_spec.RunSpec` resolved (module docs); made by
    :func:`resolve_plan`, read, never changed.

    Attributes:
        spec: The spec it was resolved from (what ``run.json`` records).
        algorithm: The algorithm's registry entry.
        env: What every env of the run is built from.
        agent_kwargs: The agent's whole settings (a JoSEPi ``manifold`` in its JSON form).
        eval_seed: Seed of the first evaluation episode.
    """

    spec: RunSpec
    algorithm: Algorithm
    env: EnvRecipe
    agent_kwargs: Mapping[str, Any]
    eval_seed: int

    @property
    def env_id(self) -> str:
        """The id of the env the run trains on: the latent id, or the raw muscle env's."""
        return self.env.env_id

    @property
    def n_envs(self) -> int:
        """Sub-envs of training."""
        return self.spec.n_envs

    @property
    def synergy_kind(self) -> Literal["sar", "sdsar"] | None:
        """``"sar"`` or ``"sdsar"`` for a run that acts on synergies fitted on play, else
        ``None``."""
        kind = self.algorithm.actions
        return kind if kind in ("sar", "sdsar") else None

    @property
    def run_files(self) -> list[str]:
        """Files of the run directory that its checkpoints depend on (and checksum)."""
        return [SYNERGIES_FILE] if self.synergy_kind is not None else []

    @property
    def learns_manifold(self) -> bool:
        """Whether the latent env fine-tunes its manifold online (``learn=True``): its state
        is then checkpointed (:mod:`~jose_gym.experiments.online_manifold`)."""
        return learns_online(self.env.make_kwargs)

    @property
    def manifold_files(self) -> tuple[str, ...]:
        """Checkpoint files beside the agent's that the run reads: ``manifold.pt`` for an
        online manifold."""
        return (MANIFOLD_FILE,) if self.learns_manifold else ()

    def eval_vec_env(self, synergies: Synergies | None = None) -> VecNormalize:
        """The one evaluation env: :meth:`vec_env`'s, with an online manifold frozen (it acts
        on the weights lent to it: :func:`~jose_gym.experiments.online_manifold.lend`).

        Raises:
            RunError: As :meth:`vec_env`.
        """
        recipe = self.env
        if self.learns_manifold:
            recipe = dataclasses.replace(recipe, make_kwargs=frozen_settings(recipe.make_kwargs))
        with _building(self.env_id):
            return make_vec_env_from(recipe, self.spec.seed, synergies=synergies)

    def env_factory(self, synergies: Synergies | None = None) -> Callable[[], gym.Env]:
        """A function that builds one env of the run (it pickles, for a worker process)."""
        return functools.partial(make_env_from, self.env, synergies=synergies)

    def vec_env(self, synergies: Synergies | None = None, *, n_envs: int = 1) -> VecNormalize:
        """The run's envs, seeded and normalised: ``n_envs`` sub-envs (the training env), or the
        one evaluation env.

        Raises:
            RunError: If they cannot be built (a manifold's checkpoint names its file).
        """
        with _building(self.env_id):
            return make_vec_env_from(self.env, self.spec.seed, synergies=synergies, n_envs=n_envs)

    def sub_envs(self, synergies: Synergies | None, *, n_envs: int) -> VecEnv:
        """``n_envs`` bare sub-envs (no normaliser, not seeded), for a checkpoint's normaliser
        and episode snapshots to go on; with more than one, one env is first built here, so
        that bad settings raise with their own message.

        Raises:
            RunError: If they cannot be built (a manifold's checkpoint names its file).
        """
        factory = self.env_factory(synergies)
        with _building(self.env_id):
            if n_envs > 1:
                factory().close()
            return make_sub_envs([factory] * n_envs)

    def build_agent(self, env: VecNormalize) -> BaseAlgorithm:
        """A new agent of the run on ``env`` (its training envs), seeded with the run's seed.

        Raises:
            ValueError: For an option the algorithm does not take (it names the algorithm).
        """
        return build_agent_from(
            self.algorithm,
            env,
            seed=self.spec.seed,
            settings=copy.deepcopy(dict(self.agent_kwargs)),  # the agent may change its own
            device=self.spec.device,
        )

    def load_agent(
        self, path: Path, env: VecNormalize, *, device: str, force_reset: bool
    ) -> BaseAlgorithm:
        """The agent saved at ``path``, on ``env`` (Stable-Baselines3's ``load``)."""
        return self.algorithm.agent_class.load(
            path, env=env, device=device, force_reset=force_reset
        )


def resolve_plan(spec: RunSpec) -> RunPlan:
    """The :class:`RunPlan` of ``spec``: each lookup of the run done once (module docs).

    Raises:
        RunError: If the agent settings hold a replay buffer size that is not a number.
        UnknownTaskError: For an unknown task
            (:class:`~jose_gym.envs.registration.UnknownTaskError`).
    """
    entry = algorithm(spec.algo)
    recipe = env_recipe(spec.task, entry, spec.manifold)
    overrides = dict(spec.agent_kwargs)
    if entry.off_policy:  # no bigger than the run needs
        size = overrides.get("buffer_size", entry.defaults["buffer_size"])
        try:
            overrides["buffer_size"] = min(int(size), spec.total_timesteps)
        except (TypeError, ValueError) as error:
            raise RunError(f"cannot build {spec.algo} on {recipe.env_id}: {error}") from error
    return RunPlan(
        spec=spec,
        algorithm=entry,
        env=recipe,
        agent_kwargs=agent_settings(entry, overrides, n_envs=spec.n_envs),
        eval_seed=spec.seed + EVALUATION_SEED_OFFSET,
    )


@contextlib.contextmanager
def _building(env_id: str) -> Iterator[None]:
    """Turn the errors of building a run's envs into a :class:`RunError` naming the env."""
    try:
        yield
    except DynamicsCheckpointError as error:  # the manifold's checkpoint: it names the file
        raise RunError(str(error)) from error
    except (ValueError, TypeError, SubEnvError) as error:
        raise RunError(f"cannot build the envs of {env_id}: {error}") from error
