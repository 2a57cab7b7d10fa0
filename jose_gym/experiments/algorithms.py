"""The algorithms ``jose train`` knows, in one registry: a new algorithm is one entry here.

Each :class:`Algorithm` names its Stable-Baselines3 class and policy, the action the agent
acts in, and its defaults:

| name | agent | acts in |
|---|---|---|
| ``josepi`` | :class:`~jose_gym.agents.JoSEPi` (SAC on its own learned manifold) | the muscles |
| ``sac`` | Stable-Baselines3 ``SAC`` | the task's action (below) |
| ``td3`` | Stable-Baselines3 ``TD3`` | the task's action |
| ``ppo`` | Stable-Baselines3 ``PPO`` | the task's action |
| ``sar`` | ``SAC`` on SAR synergies + muscles (paper appendix F-C) | synergies |
| ``sdsar`` | ``SAC`` on state-dependent SD-SAR synergies | synergies |
| ``lattice`` | ``SAC`` + :class:`~jose_gym.baselines.LatticeSACPolicy` | the task's action |

"The task's action" is the latent manifold for a latent id (``JoSE-PenTwirl-v0``: the
agent acts in the JoSE latent space and is saved that way) and the raw muscles for a raw id or
a bare name (``JoSE-PenTwirl-Muscles-v0``, ``PenTwirl``).

The off-policy defaults are the paper's Table I (:data:`TABLE_I`); PPO keeps
Stable-Baselines3's own defaults but Table I's discount, so that every algorithm optimises the
same return. ``lattice`` adds Lattice's own settings to Table I's (:data:`LATTICE`): gSDE's
machinery (``use_sde=True``) with a new perturbation matrix every
:data:`~jose_gym.baselines.LATTICE_SDE_SAMPLE_FREQ` = 8 steps (the Lattice README's SAC example),
and the policy settings of the authors' SAC scripts
(:data:`~jose_gym.baselines.LATTICE_POLICY_DEFAULTS`: ``log_std_init=0``,
``std_clip=(1e-3, 10)``, ``use_expln``, ``clip_mean=2``, ``alpha=1``, ``std_reg=0``; sources in
:mod:`jose_gym.baselines.lattice`), in ``policy_kwargs`` under the run's ``net_arch``.
Stable-Baselines3's SAC also draws new matrices at the start of every round, so the noise
stays one matrix for ``min(8, train_freq)`` steps: Table I's ``train_freq=1`` draws at every
step, ``--train-freq 8 --gradient-steps 8`` (Lattice's own SAC cadence, the same update
ratio) keeps it for 8.

With ``N`` sub-envs (``jose train --n-envs N``) every count of env steps stays one of env
steps over all sub-envs (``--steps``, ``learning_starts``, ``buffer_size``, the evaluation and
checkpoint frequencies), but Stable-Baselines3 counts ``train_freq`` in *vector* steps, each
one step of every sub-env:

| setting | one env | ``N`` envs |
|---|---|---|
| a round (``train_freq=f``) | ``f`` env steps | ``f`` vector steps = ``f x N`` env steps |
| ``gradient_steps`` unset | ``f`` a round (Table I's ratio) | ``f x N`` a round (the same ratio) |
| ``gradient_steps=g`` given | ``g`` a round | ``g`` a round, as given |
| PPO's ``n_steps`` | a rollout of ``n_steps`` | ``n_steps`` per sub-env: ``n_steps x N`` |

so an unset ``gradient_steps`` keeps Table I's update-to-data ratio (one gradient step per env
step) for any ``train_freq`` and ``N``. The paper's cadence of 20 envs and 20 steps per round
is ``--n-envs 20 --train-freq 20``: rounds of 400 env steps with 400 gradient steps; plain
``--n-envs 20`` has the same ratio in rounds of 20 env steps (one vector step, 20 gradient
steps). An off-policy run ends at the first round end at or past
its budget, PPO at the first rollout end, as with one env.

Example:
    >>> algorithm("ppo").off_policy, algorithm("sac").defaults["tau"]
    (False, 0.02)
    >>> algorithm("sacc")
    Traceback (most recent call last):
    ...
    ValueError: unknown algorithm 'sacc' (did you mean 'sac'?); use one of josepi, sac, td3, ...
"""

from __future__ import annotations

import difflib
import inspect
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Literal

from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy

from jose_gym.agents import JoSEPi
from jose_gym.baselines.lattice import (
    LATTICE_POLICY_DEFAULTS,
    LATTICE_SDE_SAMPLE_FREQ,
    LatticeSACPolicy,
)

__all__ = [
    "ALGORITHMS",
    "LATTICE",
    "NET_ARCH",
    "TABLE_I",
    "ActionKind",
    "Algorithm",
    "algorithm",
]

ActionKind = Literal["task", "josepi", "sar", "sdsar"]

TABLE_I: Mapping[str, Any] = MappingProxyType(
    {
        "learning_rate": 3e-4,
        "buffer_size": 300_000,
        "learning_starts": 3000,
        "batch_size": 256,
        "tau": 0.02,
        "gamma": 0.98,
        "train_freq": 1,
        "gradient_steps": 1,
    }
)
"""Paper Table I: the off-policy settings shared by every agent (with one env, one gradient
step per env step; networks :data:`NET_ARCH`). With ``N`` envs ``train_freq`` counts vector
steps and the unset ``gradient_steps`` becomes ``train_freq x N`` (module docs)."""

NET_ARCH = (400, 300)
"""Hidden layers of actor and critic (Table I)."""


@dataclass(frozen=True)
class Algorithm:
    """One algorithm of ``jose train``.

    Attributes:
        name: Its ``--algo`` name.
        agent_class: The Stable-Baselines3 class (``load`` restores it).
        policy: The policy passed to it: a name its class knows (``"MlpPolicy"``) or a
            policy class (:class:`~jose_gym.baselines.LatticeSACPolicy`).
        actions: What the agent acts in (module table): ``"task"`` (the task id's own
            action: latent or raw), ``"josepi"`` (muscles, observing the physics state),
            ``"sar"`` or ``"sdsar"`` (synergy actions fitted on a play phase).
        defaults: Its default settings (overridden by the run's; a ``policy_kwargs`` entry is
            merged under the run's ``policy_kwargs``).
        summary: One line for ``--help``.
    """

    name: str
    agent_class: type[BaseAlgorithm]
    policy: str | type[BasePolicy]
    actions: ActionKind
    defaults: Mapping[str, Any]
    summary: str

    @property
    def off_policy(self) -> bool:
        """Whether it learns from a replay buffer (else from rollouts, like PPO)."""
        return issubclass(self.agent_class, OffPolicyAlgorithm)

    def settings(self) -> frozenset[str]:
        """The keyword arguments its agent class accepts."""
        names: set[str] = set()
        for klass in self.agent_class.__mro__:
            init = vars(klass).get("__init__")
            if init is not None:
                names |= set(inspect.signature(init).parameters) - {"self", "kwargs", "args"}
        return frozenset(names)


def _with_table_i(*drop: str, **extra: Any) -> Mapping[str, Any]:
    return MappingProxyType({**{k: v for k, v in TABLE_I.items() if k not in drop}, **extra})


_SAC = _with_table_i(ent_coef="auto")

LATTICE: Mapping[str, Any] = _with_table_i(
    ent_coef="auto",
    use_sde=True,
    sde_sample_freq=LATTICE_SDE_SAMPLE_FREQ,
    policy_kwargs=LATTICE_POLICY_DEFAULTS,
)
"""``lattice``'s defaults: Table I, ``ent_coef="auto"`` as every SAC agent here, and
Lattice-SAC's noise settings (module docs; sources in :mod:`jose_gym.baselines.lattice`)."""

ALGORITHMS: Mapping[str, Algorithm] = MappingProxyType(
    {
        a.name: a
        for a in (
            Algorithm("josepi", JoSEPi, "JoSEPiPolicy", "josepi", _SAC, "SAC on the JoSE manifold"),
            Algorithm("sac", SAC, "MlpPolicy", "task", _SAC, "SAC on the task's action"),
            Algorithm("td3", TD3, "MlpPolicy", "task", _with_table_i(), "TD3 on the task's action"),
            Algorithm(
                "ppo",
                PPO,
                "MlpPolicy",
                "task",
                MappingProxyType({"gamma": TABLE_I["gamma"]}),
                "PPO on the task's action",
            ),
            Algorithm("sar", SAC, "MlpPolicy", "sar", _SAC, "SAC on SAR synergies"),
            Algorithm("sdsar", SAC, "MlpPolicy", "sdsar", _SAC, "SAC on SD-SAR synergies"),
            Algorithm(
                "lattice",
                SAC,
                LatticeSACPolicy,
                "task",
                LATTICE,
                "Lattice-SAC (latent, time-correlated noise) on the task's action",
            ),
        )
    }
)
"""Every algorithm, by name, in ``--help`` order."""


def algorithm(name: str) -> Algorithm:
    """The registry entry of ``name``.

    Raises:
        ValueError: For an unknown name; the message names the nearest and lists them all.
    """
    found = ALGORITHMS.get(name)
    if found is not None:
        return found
    close = difflib.get_close_matches(name, list(ALGORITHMS), n=1, cutoff=0.5)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise ValueError(f"unknown algorithm {name!r}{hint}; use one of {', '.join(ALGORITHMS)}")
