"""The JoSE manifold: how ``theta(s)`` turns latent actions into muscle commands.

Where the manifold is configured (:mod:`~jose_gym.manifold.config`), guarded
(:mod:`~jose_gym.manifold.guard`), given the basis latents weight (:mod:`~jose_gym.manifold.basis`),
mapped from latents to commands (:mod:`~jose_gym.manifold.action_map`), learned while acting
(:mod:`~jose_gym.manifold.online`) and put together for a batch of envs of one body
(:mod:`~jose_gym.manifold.latent_manifold`). The wrappers (:class:`jose_gym.JoSEActionWrapper`,
:mod:`jose_gym.wrappers.vector`) act through it; JoSEPi (:mod:`jose_gym.agents`) uses its guard and
map in torch. The precoder itself is the dynamics model's (:meth:`ControlAffineDynamics.precoder
<jose_gym.dynamics.ControlAffineDynamics.precoder>`, numpy view
:class:`~jose_gym.dynamics.snapshot.PrecoderSnapshot`).
"""

from jose_gym.manifold.action_map import LatentActionMap, box_action, default_latent_scale
from jose_gym.manifold.basis import BASES, Basis, apply_basis
from jose_gym.manifold.config import THOMPSON_MODES, ManifoldConfig, ThompsonMode
from jose_gym.manifold.guard import (
    RANK_COLLAPSE_TOL,
    PrecoderGuard,
    fallback_basis,
    healthy_precoders,
    precoder_is_healthy,
    precoders_are_healthy,
)
from jose_gym.manifold.latent_manifold import (
    DynamicsSource,
    LatentManifold,
    build_dynamics_model,
    recorded_dynamics,
)
from jose_gym.manifold.online import OnlineDynamics

__all__ = [
    "BASES",
    "RANK_COLLAPSE_TOL",
    "THOMPSON_MODES",
    "Basis",
    "DynamicsSource",
    "LatentActionMap",
    "LatentManifold",
    "ManifoldConfig",
    "OnlineDynamics",
    "PrecoderGuard",
    "ThompsonMode",
    "apply_basis",
    "box_action",
    "build_dynamics_model",
    "default_latent_scale",
    "fallback_basis",
    "healthy_precoders",
    "precoder_is_healthy",
    "precoders_are_healthy",
    "recorded_dynamics",
]
