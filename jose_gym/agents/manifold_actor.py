"""JoSEPi's actor: a Gaussian over the latent ``z``, pushed onto the manifold, ``tanh(theta(s) z)``.

:class:`~jose_gym.agents.ManifoldActor` samples ``z``, maps it through the guarded precoder
``theta(s)`` of the policy's dynamics model and gives the actions' log-density on the manifold;
:class:`~jose_gym.agents.JoSEPiPolicy` builds it. Import it from :mod:`jose_gym.agents`.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from torch import Tensor, nn

from jose_gym.agents.observation import STATE_KEY
from jose_gym.dynamics import ControlAffineDynamics
from jose_gym.manifold import healthy_precoders
from jose_gym.math.action_density import (
    DEFAULT_JITTER,
    manifold_pre_activation,
    squashed_manifold_log_prob,
)

__all__ = ["ManifoldActor"]

LOG_STD_BOUNDS = (-20.0, 2.0)
"""Clamp of the latent Gaussian's log standard deviation (Stable-Baselines3's SAC values)."""

_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)


class ManifoldActor(BasePolicy):
    """Gaussian over the latent ``z``, pushed onto the manifold: ``a = tanh(theta(s) z)``.

    Built by :meth:`JoSEPiPolicy.make_actor`. The dynamics model belongs to the policy (it is
    not a parameter of the actor, whose optimiser must not train it); the actor holds a plain
    reference. A precoder that is not finite or has collapsed in rank at some state (a diverged
    model) is replaced by the policy's fixed random orthonormal basis at that state and
    counted: the test and the basis of the wrappers' guard
    (:func:`jose_gym.manifold.guard.healthy_precoders`,
    :func:`~jose_gym.manifold.guard.fallback_basis`).
    Actions are ``tanh(latent_scale * theta(s) z)``, the wrappers' map; the paper's (and the
    default) gain is 1, since the latent Gaussian learns its own scale.

    Args:
        observation_space: The ``Dict`` observation space of
            :class:`~jose_gym.agents.PhysicsStateObservation`.
        action_space: The muscle action space (``m`` entries).
        net_arch: Hidden layers of the latent Gaussian's MLP.
        features_extractor: Extractor of the network input (the ``"observation"`` entry).
        features_dim: Its output size.
        dynamics: The policy's dynamics model.
        fallback: ``(m, k)`` basis used where the precoder is not finite.
        fallback_counter: One-element long tensor counting the replaced precoders.
        static_basis: An ``(m, k)`` basis acted on at every state in place of the dynamics
            model's ``theta(s)`` (the static control), or ``None``.
        activation_fn: Activation of the MLP.
        normalize_images: Unused (no images); kept for Stable-Baselines3.
        thompson: Sample the precoder by MC dropout when not deterministic.
        jitter: Jitter of the Gram matrix in the log-density.
        latent_scale: Gain of the latent before the squash.
    """

    def __init__(
        self,
        observation_space: spaces.Dict,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: BaseFeaturesExtractor,
        features_dim: int,
        dynamics: ControlAffineDynamics,
        fallback: Tensor,
        fallback_counter: Tensor,
        static_basis: Tensor | None = None,
        activation_fn: type[nn.Module] = nn.ReLU,
        normalize_images: bool = True,
        thompson: bool = True,
        jitter: float = DEFAULT_JITTER,
        latent_scale: float = 1.0,
    ) -> None:
        if not latent_scale > 0:
            raise ValueError(f"latent_scale must be positive, got {latent_scale!r}")
        super().__init__(
            observation_space,
            action_space,
            features_extractor=features_extractor,
            normalize_images=normalize_images,
            squash_output=True,
        )
        # Plain attributes, not submodules: the actor's optimiser must not see the dynamics.
        object.__setattr__(self, "_dynamics", dynamics)
        object.__setattr__(self, "_fallback", fallback)
        object.__setattr__(self, "_fallback_counter", fallback_counter)
        object.__setattr__(self, "_static", static_basis)
        self.net_arch = net_arch
        self.features_dim = features_dim
        self.activation_fn = activation_fn
        self.thompson = thompson
        self.jitter = jitter
        self.latent_scale = float(latent_scale)
        self.latent_dim = int(fallback.shape[-1])
        self.latent_pi = nn.Sequential(*create_mlp(features_dim, -1, net_arch, activation_fn))
        last = net_arch[-1] if net_arch else features_dim
        self.mu = nn.Linear(last, self.latent_dim)
        self.log_std = nn.Linear(last, self.latent_dim)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            net_arch=self.net_arch,
            features_dim=self.features_dim,
            activation_fn=self.activation_fn,
            thompson=self.thompson,
            jitter=self.jitter,
            latent_scale=self.latent_scale,
        )
        return data

    def latent_distribution(self, obs: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """Mean and log standard deviation of ``z`` (each ``(B, k)``)."""
        features = self.extract_features(obs, self.features_extractor)
        hidden = self.latent_pi(features)
        log_std = self.log_std(hidden).clamp(*LOG_STD_BOUNDS)
        return self.mu(hidden), log_std

    def precoder(self, obs: dict[str, Tensor], *, stochastic: bool) -> Tensor:
        """Guarded ``theta(s)`` at the observations' physics states, ``(B, m, k)``, no gradient.

        With a fixed precoder (the static control) it is that basis at every state.

        Args:
            obs: Observation batch with a ``"physics_state"`` entry.
            stochastic: One MC dropout sample per state (else the deterministic network).
        """
        return self.guard(self._raw_precoder(obs, stochastic=stochastic))

    def _raw_precoder(self, obs: dict[str, Tensor], *, stochastic: bool) -> Tensor:
        if self._static is not None:  # the static control: one basis for every state
            batch_shape = obs[STATE_KEY].shape[:-1]
            return self._static.to(self.mu.weight.dtype).expand(*batch_shape, *self._static.shape)
        dynamics = self._dynamics
        states = obs[STATE_KEY].to(dynamics.dtype)
        with torch.no_grad():
            theta = dynamics.precoder(states, stochastic=stochastic)
        return theta.to(self.mu.weight.dtype)

    def guard(self, theta: Tensor) -> Tensor:
        """Replace the unhealthy precoders of a batch ``(B, m, k)`` by the fallback; count them."""
        return self.guard_wide(theta)[0]

    def guard_wide(self, theta: Tensor) -> tuple[Tensor, Tensor]:
        """:meth:`guard`, and the guarded precoders in float64 for the log-density.

        The guard's test forms its Gram matrices in float64 and the log-density its own; each
        cast ``theta`` to float64 (a ``(256, 39, 15)`` copy, twice a gradient step at
        PenTwirl's sizes). Both casts are of the same tensor, so the guard's serves the
        log-density too (:meth:`action_log_prob`'s ``precoder64``): the same values.

        Returns:
            ``(theta, theta64)``: the guarded batch, and the same values in float64.
        """
        wide = theta.detach().to(torch.float64)
        healthy = healthy_precoders(wide)  # its own float64 cast is then a no-op
        if bool(healthy.all()):
            return theta, wide
        self._fallback_counter += (~healthy).sum()
        fallback = self._fallback.to(theta)
        guarded = torch.where(healthy[..., None, None], theta, fallback)
        return guarded, torch.where(healthy[..., None, None], wide, fallback.to(wide))

    def forward(self, obs: dict[str, Tensor], deterministic: bool = False) -> Tensor:
        """Muscle actions in ``(-1, 1)^m``; deterministic: latent mean, dropout-free manifold."""
        mean, log_std = self.latent_distribution(obs)
        z = mean if deterministic else mean + log_std.exp() * torch.randn_like(mean)
        theta = self.precoder(obs, stochastic=self.thompson and not deterministic)
        return torch.tanh(manifold_pre_activation(z, self.latent_scale * theta))

    def action_log_prob(
        self,
        obs: dict[str, Tensor],
        precoder: Tensor | None = None,
        precoder64: Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:
        """Reparameterised muscle actions and their log-density on the manifold, ``(B,)``.

        Args:
            obs: Observation batch.
            precoder: ``theta(s)`` of the batch if already computed; else it is sampled here.
            precoder64: ``precoder`` in float64 (:meth:`guard_wide`), which the log-density
                then need not cast again; used where it gives the same values (no gradient
                to ``precoder``, gain 1), else ignored.
        """
        mean, log_std = self.latent_distribution(obs)
        std = log_std.exp()
        noise = torch.randn_like(mean)
        z = mean + std * noise
        log_prob_z = (-0.5 * noise.square() - log_std - _HALF_LOG_2PI).sum(-1)
        if precoder is None:
            precoder, precoder64 = self.guard_wide(
                self._raw_precoder(obs, stochastic=self.thompson)
            )
        theta = self.latent_scale * precoder  # the Jacobian of the map includes the gain
        pre_activation = manifold_pre_activation(z, theta)
        exact = precoder64 is not None and self.latent_scale == 1.0 and not theta.requires_grad
        density_theta = precoder64 if exact else theta  # 1.0 * x is x: the same float64 values
        log_prob = squashed_manifold_log_prob(
            log_prob_z, density_theta, pre_activation, self.jitter
        )
        return torch.tanh(pre_activation), log_prob

    def _predict(self, observation: dict[str, Tensor], deterministic: bool = False) -> Tensor:
        return self(observation, deterministic)
