"""JoSEPi's policy: SAC's critics, and an actor on the manifold of the dynamics model it owns.

:class:`~jose_gym.agents.JoSEPiPolicy` holds the dynamics model (saved and loaded with the
policy), the fallback basis and the count of replaced precoders, and builds its
:class:`~jose_gym.agents.ManifoldActor` on them. :class:`~jose_gym.agents.JoSEPi` takes it by
name (``"JoSEPiPolicy"``); import it from :mod:`jose_gym.agents`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.sac.policies import SACPolicy
from torch import Tensor, nn

from jose_gym.agents.manifold_actor import ManifoldActor
from jose_gym.agents.observation import (
    STATE_KEY,
    VELOCITY_KEY,
    ObservationKeyExtractor,
)
from jose_gym.dynamics import TABLE_II, ControlAffineDynamics
from jose_gym.manifold import default_latent_scale, fallback_basis
from jose_gym.math.action_density import DEFAULT_JITTER

__all__ = ["JoSEPiPolicy"]

_SDE_KEYS = ("use_sde", "log_std_init", "use_expln", "clip_mean")
"""SAC actor kwargs of gSDE, which the manifold actor does not take."""


class JoSEPiPolicy(SACPolicy):
    """SAC policy with a :class:`ManifoldActor` and the dynamics model that defines its manifold.

    Args:
        observation_space: ``Dict`` space of :class:`~jose_gym.agents.PhysicsStateObservation`.
        action_space: Muscle action space.
        lr_schedule: Learning-rate schedule of actor and critic.
        net_arch: Hidden layers of actor and critic (paper Table I: ``[400, 300]``).
        activation_fn: Activation of actor and critic.
        dynamics_kwargs: :class:`~jose_gym.dynamics.ControlAffineDynamics` kwargs besides the
            sizes (``rank``, ``hidden_sizes``, ``dropout``; paper: 15, (400, 300), (0.5, 0.5)).
        thompson: MC-dropout sampling of the precoder when not deterministic.
        jitter: Gram-matrix jitter of the log-density (official MyoHand value 1e-6).
        latent_scale: Gain of the latent before the squash (paper: 1; ``None``: the wrappers'
            ``sqrt(3 m / k)``, :func:`jose_gym.manifold.default_latent_scale`).
        fallback_seed: Seed of the fixed random basis used where a precoder is not finite.
        static_precoder: An ``(m, k)`` basis to act on at every state instead of ``theta(s)``
            (:class:`~jose_gym.agents.JoSEPi`'s ``static_precoder``, checked there); ``None``:
            the dynamics model's precoder.
        features_extractor_class: Defaults to :class:`ObservationKeyExtractor`.
        features_extractor_kwargs: Its kwargs.
        normalize_images: Kept for Stable-Baselines3.
        optimizer_class: Optimiser of actor and critic.
        optimizer_kwargs: Its kwargs.
        n_critics: Number of Q networks.
        share_features_extractor: Share the extractor between actor and critic.
        use_sde: Must be ``False`` (Stable-Baselines3 passes it).
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        *,
        dynamics_kwargs: dict[str, Any] | None = None,
        thompson: bool = True,
        jitter: float = DEFAULT_JITTER,
        latent_scale: float | None = 1.0,
        fallback_seed: int = 0,
        static_precoder: np.ndarray | None = None,
        features_extractor_class: type[BaseFeaturesExtractor] = ObservationKeyExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        normalize_images: bool = True,
        optimizer_class: type[torch.optim.Optimizer] = torch.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        n_critics: int = 2,
        share_features_extractor: bool = False,
        use_sde: bool = False,
    ) -> None:
        if use_sde:
            raise ValueError("JoSEPi explores by its latent Gaussian and MC dropout; use_sde=False")
        if not isinstance(observation_space, spaces.Dict) or not {STATE_KEY, VELOCITY_KEY} <= set(
            observation_space.spaces
        ):
            raise ValueError(
                "JoSEPiPolicy needs the Dict observation of PhysicsStateObservation (keys "
                f"'observation', {STATE_KEY!r}, {VELOCITY_KEY!r}), got {observation_space}; wrap "
                "the env: PhysicsStateObservation(env)."
            )
        self.dynamics_kwargs = {
            "rank": TABLE_II.rank,
            "hidden_sizes": TABLE_II.hidden_sizes,
            "dropout": TABLE_II.dropout,
            **(dynamics_kwargs or {}),
        }
        self.thompson = thompson
        self.jitter = jitter
        self.latent_scale = latent_scale
        self.fallback_seed = fallback_seed
        self.static_precoder = None if static_precoder is None else np.asarray(static_precoder)
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=[400, 300] if net_arch is None else net_arch,
            activation_fn=activation_fn,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            n_critics=n_critics,
            share_features_extractor=share_features_extractor,
        )

    @property
    def latent_dim(self) -> int:
        """Dimension ``k`` of the latent action (the manifold)."""
        return int(self.fallback_basis.shape[-1])

    def _build(self, lr_schedule: Schedule) -> None:
        self.dynamics = ControlAffineDynamics(
            state_dim=int(self.observation_space[STATE_KEY].shape[0]),
            target_dim=int(self.observation_space[VELOCITY_KEY].shape[0]),
            action_dim=int(np.prod(self.action_space.shape)),
            **self.dynamics_kwargs,
        )
        k = self.dynamics.target_dim if self.dynamics.rank is None else self.dynamics.rank
        static = None
        if self.static_precoder is not None:
            static = torch.as_tensor(self.static_precoder, dtype=torch.float32)
            if static.shape[0] != self.dynamics.action_dim:
                raise ValueError(
                    f"the static precoder has {static.shape[0]} rows but this env has "
                    f"{self.dynamics.action_dim} muscles: make it on the same body"
                )
            k = int(static.shape[-1])
        self.static_basis: Tensor | None  # the static precoder as a buffer (None: theta(s))
        self.register_buffer("static_basis", static)
        self.actor_latent_scale = (
            default_latent_scale(self.dynamics.action_dim, k)
            if self.latent_scale is None
            else float(self.latent_scale)
        )
        basis = fallback_basis(self.dynamics.action_dim, k, self.fallback_seed)
        self.register_buffer("fallback_basis", torch.from_numpy(basis))
        self.register_buffer("precoder_fallbacks", torch.zeros((), dtype=torch.long))
        super()._build(lr_schedule)

    def _apply(self, fn: Any, recurse: bool = True) -> JoSEPiPolicy:
        # The actor holds the fallback basis and counter as plain references (they are the
        # policy's buffers, not its own): a move to another device or dtype replaces those
        # buffers, so point the actor at the new ones (else it would count fallbacks in a
        # stale CPU tensor, and fail to add a CUDA count to it).
        super()._apply(fn, recurse)
        actor = self._modules.get("actor")
        if isinstance(actor, ManifoldActor):
            object.__setattr__(actor, "_fallback", self.fallback_basis)
            object.__setattr__(actor, "_fallback_counter", self.precoder_fallbacks)
            object.__setattr__(actor, "_static", self.static_basis)
        return self

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> ManifoldActor:
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        for unused in _SDE_KEYS:
            actor_kwargs.pop(unused, None)
        return ManifoldActor(
            dynamics=self.dynamics,
            fallback=self.fallback_basis,
            fallback_counter=self.precoder_fallbacks,
            static_basis=self.static_basis,
            thompson=self.thompson,
            jitter=self.jitter,
            latent_scale=self.actor_latent_scale,
            **actor_kwargs,
        ).to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        for unused in _SDE_KEYS:
            data.pop(unused, None)
        data.update(
            dynamics_kwargs=self.dynamics_kwargs,
            thompson=self.thompson,
            jitter=self.jitter,
            latent_scale=self.latent_scale,
            fallback_seed=self.fallback_seed,
            static_precoder=self.static_precoder,
        )
        return data
