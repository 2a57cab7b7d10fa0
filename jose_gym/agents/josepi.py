"""JoSEPi: Soft Actor-Critic whose policy lives on the JoSE action manifold (paper, Alg. 1).

The policy is a Gaussian over a latent ``z`` (``k`` dimensions) pushed through the precoder
``theta(s)`` of a learned control-affine dynamics model and squashed, ``a = tanh(theta(s) z)``
(paper appendix E-A); its log-density on the manifold is
``log N(z) - 1/2 logdet(J^T J + jitter I)``, ``J = diag(1 - a^2) theta``
(:func:`jose_gym.math.action_density.squashed_manifold_log_prob`), and the entropy target is ``-k``.
The critic ``Q(s, a)`` sees the full muscle action, and the replay buffer stores muscle
actions, exactly as for plain SAC. MC dropout samples the precoder while acting and training
(Thompson sampling of the manifold); the deterministic policy (``predict(...,
deterministic=True)``) takes the latent mean and the dropout-free precoder.

The dynamics model is a submodule of the policy (saved and loaded with it) and trains on the
same replay buffer and batch, with the same cadence as SAC; each round starts with its update,
then the critic and the actor, at a learning rate that decays linearly to 0 over the run
(paper Table II). The round's manifold samples come from the training pass itself, before its
Adam step (one step at lr <= 1e-5 older than in a strictly sequential order, one forward pass
cheaper; :meth:`JoSEPi.train`). It can also start from a pretrained checkpoint (the decoupled
setting: ``dynamics="model.pt"``), frozen (``learn_dynamics=False``) or fine-tuned.

The env must be wrapped in :class:`jose_gym.agents.PhysicsStateObservation`, which puts the
physics state ``s`` and the next joint velocities ``y'`` in the observation, so that the replay
buffer carries what the precoder and the dynamics model need. Observation normalisation
(Table I) is Stable-Baselines3's ``VecNormalize`` on the ``"observation"`` key only.

Example:
    >>> import gymnasium as gym, jose_gym
    >>> from jose_gym.agents import JoSEPi, PhysicsStateObservation
    >>> env = PhysicsStateObservation(gym.make("JoSE-MuscleFinger-Muscles-v0"))
    >>> agent = JoSEPi(env, rank=2, learning_starts=50, batch_size=32, seed=0,
    ...                policy_kwargs={"net_arch": [32, 32]},
    ...                dynamics_hidden_sizes=(32, 32), dynamics_learning_rate=1e-3)
    >>> agent = agent.learn(120)
    >>> agent.latent_dim, agent.target_entropy, agent.dynamics_updates > 0
    (2, -2.0, True)
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from functools import partial
from typing import Any, ClassVar

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from stable_baselines3.common.type_aliases import DictReplayBufferSamples, GymEnv, Schedule
from stable_baselines3.sac.policies import SACPolicy
from torch import Tensor, nn
from torch.nn import functional as F

import jose_gym.manifold
from jose_gym.agents.observation import (
    STATE_KEY,
    VELOCITY_KEY,
    ObservationKeyExtractor,
)
from jose_gym.dynamics import (
    TABLE_II,
    ControlAffineDynamics,
    load_dynamics,
    nll_forward,
    nll_step,
    precoder_of,
    resolve_device,
)
from jose_gym.manifold import (
    ManifoldConfig,
    default_latent_scale,
    fallback_basis,
    healthy_precoders,
)
from jose_gym.math.action_density import (
    DEFAULT_JITTER,
    manifold_pre_activation,
    squashed_manifold_log_prob,
)

__all__ = ["JOSEPI_MANIFOLD", "JoSEPi", "JoSEPiPolicy", "ManifoldActor", "josepi_manifold"]

JOSEPI_MANIFOLD = ManifoldConfig(basis="rows", latent_scale=1.0, lr=TABLE_II.learning_rate)
"""JoSEPi's default manifold, the paper's: the :class:`~jose_gym.manifold.ManifoldConfig`
defaults (Table II's rank and network, Thompson sampling every step), except for three that an
agent learning alongside its model changes:

- ``basis="rows"``: the unit-norm rows of ``R(s)``, the paper's basis (the density on the
  manifold holds for any basis, and the paper's results are on this one);
- ``latent_scale=1.0``: the latent is Gaussian and learns its own scale, so no box rule applies;
- ``lr=1e-5`` (Table II, decayed linearly over the run): about a million updates at the
  paper's scale, one per SAC update, against the wrappers' thousands.

Its online-learning cadence (``buffer_size``, ``learning_starts``, ``train_every``,
``gradient_steps``, ``batch_size``) is not JoSEPi's: the model trains on SAC's own replay buffer
and rounds, so those stay at their defaults (:func:`josepi_manifold` refuses others). Nor is
its ``device``: the model lives on the agent's (``JoSEPi(..., device=...)``)."""

_ONLINE_CADENCE = ("buffer_size", "learning_starts", "train_every", "gradient_steps", "batch_size")


class _FromManifold:
    """Default of JoSEPi's manifold keywords: take the value from its ``manifold`` config."""

    def __repr__(self) -> str:
        return "<from manifold>"


FROM_MANIFOLD: Any = _FromManifold()


def josepi_manifold(base: ManifoldConfig | None = None, **changes: Any) -> ManifoldConfig:
    """The manifold JoSEPi acts on: ``base`` (default :data:`JOSEPI_MANIFOLD`) with ``changes``.

    Args:
        base: A manifold configuration.
        **changes: :class:`~jose_gym.manifold.ManifoldConfig` fields; ``thompson`` may also be
            a bool (``True``: ``"step"``, ``False``: ``"off"``). Values :data:`FROM_MANIFOLD`
            are left out.

    Raises:
        ValueError: For a setting JoSEPi cannot honour: ``rank="auto"``, ``thompson="episode"``,
            ``basis="symmetric"``, a seed (JoSEPi's ``seed`` seeds its model), or an
            online-learning cadence other than the default (it trains on SAC's buffer and
            rounds: set ``buffer_size``, ``batch_size`` ... on JoSEPi itself), or a device
            (the model lives on the agent's: ``JoSEPi(..., device=...)``), or a held
            precoder (``precoder_every`` other than 1).

    Example:
        >>> josepi_manifold(rank=3, thompson=False).thompson
        'off'
        >>> josepi_manifold(basis="symmetric")
        Traceback (most recent call last):
        ...
        ValueError: JoSEPi acts on the paper's basis, the rows of R(s): use basis='rows', not ...
    """
    changes = {name: value for name, value in changes.items() if value is not FROM_MANIFOLD}
    if isinstance(changes.get("thompson"), bool):
        changes["thompson"] = "step" if changes["thompson"] else "off"
    config = (base or JOSEPI_MANIFOLD).replace(**changes)
    if config.rank == "auto":
        raise ValueError(
            "JoSEPi builds its model before it has seen a state, so it cannot choose its rank: "
            "pass rank=k (jose_gym.dynamics.rank_choice.choose_rank picks one from a model)"
        )
    if config.thompson == "episode":
        raise ValueError(
            "JoSEPi samples its manifold every step or not at all: thompson='step' or 'off'"
        )
    if config.basis != "rows":
        raise ValueError(
            f"JoSEPi acts on the paper's basis, the rows of R(s): use basis='rows', not "
            f"{config.basis!r}"
        )
    if config.seed is not None:
        raise ValueError("JoSEPi seeds its model from its own seed=; leave the manifold's None")
    default = ManifoldConfig()
    if config.device != default.device:
        raise ValueError(
            f"JoSEPi's dynamics model lives on the agent's device, not the manifold's "
            f"(device={config.device!r}): pass device={config.device!r} to JoSEPi itself "
            f"(jose train --device), and leave the manifold's at {default.device!r}"
        )
    if config.precoder_every != 1:
        raise ValueError(
            f"JoSEPi's precoder is exact at every state, acting and in its update: "
            f"precoder_every={config.precoder_every} is the wrappers' opt-in approximation; "
            "leave it at 1"
        )
    changed = [name for name in _ONLINE_CADENCE if getattr(config, name) != getattr(default, name)]
    if changed:
        raise ValueError(
            f"JoSEPi trains its model on SAC's replay buffer and rounds, so the manifold's "
            f"{changed} do not apply: set buffer_size, batch_size, train_freq, gradient_steps "
            "or learning_starts on JoSEPi itself"
        )
    return config


LOG_STD_BOUNDS = (-20.0, 2.0)
"""Clamp of the latent Gaussian's log standard deviation (Stable-Baselines3's SAC values)."""

_LR_SCHEDULES = ("linear", "constant")
_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)
_SDE_KEYS = ("use_sde", "log_std_init", "use_expln", "clip_mean")
"""SAC actor kwargs of gSDE, which the manifold actor does not take."""


def _polyak_update(params: Iterable[Tensor], targets: Iterable[Tensor], tau: float) -> None:
    """Stable-Baselines3's ``polyak_update`` (``target = (1 - tau) target + tau param``), the
    same two operations on all tensors at once (``torch._foreach_*``) instead of a loop: the
    same values, bitwise (``tests/test_josepi_sac_parity.py``)."""
    params, targets = list(params), list(targets)
    if len(params) != len(targets):
        raise ValueError(f"{len(params)} parameters but {len(targets)} targets")
    if not targets:
        return
    with torch.no_grad():
        torch._foreach_mul_(targets, 1 - tau)
        torch._foreach_add_(targets, params, alpha=tau)


@contextmanager
def _without_weight_gradients(module: nn.Module) -> Iterator[None]:
    """A pass through ``module`` whose graph carries gradients to its inputs, not its weights.

    The actor's loss reads the critic at the actor's actions: its backward pass needs the
    critic's input gradients only. Stable-Baselines3's SAC also computes the critic's weight
    gradients there and throws them away (the critic's next ``zero_grad``), about 4 ms of a
    35 ms round at Table I's sizes; recorded without them, the run is bitwise the same
    (``tests/test_josepi_sac_parity.py``).
    """
    weights = [p for p in module.parameters() if p.requires_grad]
    for p in weights:
        p.requires_grad_(False)
    try:
        yield
    finally:
        for p in weights:
            p.requires_grad_(True)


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

        Args:
            obs: Observation batch with a ``"physics_state"`` entry.
            stochastic: One MC dropout sample per state (else the deterministic network).
        """
        dynamics = self._dynamics
        states = obs[STATE_KEY].to(dynamics.dtype)
        with torch.no_grad():
            theta = dynamics.precoder(states, stochastic=stochastic)
        return self.guard(theta.to(self.mu.weight.dtype))

    def guard(self, theta: Tensor) -> Tensor:
        """Replace the unhealthy precoders of a batch ``(B, m, k)`` by the fallback; count them."""
        healthy = healthy_precoders(theta)
        if bool(healthy.all()):
            return theta
        self._fallback_counter += (~healthy).sum()
        return torch.where(healthy[..., None, None], theta, self._fallback.to(theta))

    def forward(self, obs: dict[str, Tensor], deterministic: bool = False) -> Tensor:
        """Muscle actions in ``(-1, 1)^m``; deterministic: latent mean, dropout-free manifold."""
        mean, log_std = self.latent_distribution(obs)
        z = mean if deterministic else mean + log_std.exp() * torch.randn_like(mean)
        theta = self.precoder(obs, stochastic=self.thompson and not deterministic)
        return torch.tanh(manifold_pre_activation(z, self.latent_scale * theta))

    def action_log_prob(
        self, obs: dict[str, Tensor], precoder: Tensor | None = None
    ) -> tuple[Tensor, Tensor]:
        """Reparameterised muscle actions and their log-density on the manifold, ``(B,)``.

        Args:
            obs: Observation batch.
            precoder: ``theta(s)`` of the batch if already computed; else it is sampled here.
        """
        mean, log_std = self.latent_distribution(obs)
        std = log_std.exp()
        noise = torch.randn_like(mean)
        z = mean + std * noise
        log_prob_z = (-0.5 * noise.square() - log_std - _HALF_LOG_2PI).sum(-1)
        theta = self.precoder(obs, stochastic=self.thompson) if precoder is None else precoder
        theta = self.latent_scale * theta  # the Jacobian of the map includes the gain
        pre_activation = manifold_pre_activation(z, theta)
        log_prob = squashed_manifold_log_prob(log_prob_z, theta, pre_activation, self.jitter)
        return torch.tanh(pre_activation), log_prob

    def _predict(self, observation: dict[str, Tensor], deterministic: bool = False) -> Tensor:
        return self(observation, deterministic)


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
        return self

    def make_actor(self, features_extractor: BaseFeaturesExtractor | None = None) -> ManifoldActor:
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        for unused in _SDE_KEYS:
            actor_kwargs.pop(unused, None)
        return ManifoldActor(
            dynamics=self.dynamics,
            fallback=self.fallback_basis,
            fallback_counter=self.precoder_fallbacks,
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
        )
        return data


class JoSEPi(SAC):
    """Soft Actor-Critic on the JoSE manifold, learning the manifold as it goes (paper Alg. 1).

    Defaults are the paper's (Table I for SAC, Table II for the dynamics model). With one env,
    ``train_freq=1, gradient_steps=1`` is Table I's one gradient step per env step (the paper
    runs 20 envs and 20 gradient steps per round).

    Args:
        env: An env wrapped in :class:`~jose_gym.agents.PhysicsStateObservation` (or a VecEnv
            of them), usually normalised with ``VecNormalize(norm_obs_keys=["observation"])``.
        policy: ``"JoSEPiPolicy"`` (alias ``"MultiInputPolicy"``) or the class.
        learning_rate: Actor, critic and entropy-coefficient learning rate.
        buffer_size: Replay buffer size.
        learning_starts: Env steps of uniform random muscle actions before training.
        batch_size: Batch size of SAC and of the dynamics model.
        tau: Soft update coefficient.
        gamma: Discount factor.
        train_freq: Env steps between training rounds.
        gradient_steps: Gradient steps per round (SAC and dynamics each).
        ent_coef: Entropy coefficient, ``"auto"`` to learn it.
        target_entropy: ``"auto"`` = ``-k`` (the manifold dimension), or a number.
        manifold: The manifold and its model, as for the wrappers
            (:class:`~jose_gym.manifold.ManifoldConfig`); default :data:`JOSEPI_MANIFOLD`, the
            paper's. JoSEPi reads its ``rank``, ``hidden_sizes``, ``dropout``, ``lr``,
            ``learn``, ``thompson`` and ``latent_scale`` (:func:`josepi_manifold` says what it
            refuses). The keywords below, where given, replace one field each.
        rank: ``manifold.rank``: dimension ``k`` of a new dynamics model (``None``: full rank,
            one dimension per controlled DoF).
        dynamics_hidden_sizes: ``manifold.hidden_sizes``: hidden layers of a new model.
        dynamics_dropout: ``manifold.dropout``: its MC dropout rates.
        dynamics_learning_rate: ``manifold.lr``: initial Adam learning rate of the model.
        dynamics_lr_schedule: ``"linear"`` (to 0 at the end of ``learn``'s budget, the
            simultaneous setting) or ``"constant"``.
        dynamics: A checkpoint of :func:`jose_gym.dynamics.save_dynamics` to start from (the
            decoupled setting); its rank and architecture replace the three above. JoSEPi
            keeps the paper's precoder: a full-rank checkpoint (such as the shipped MyoHand
            manifolds, which the wrappers read as their top-15 row space) gives ``k = n``
            here, one latent per DoF; for the paper's ``k = 15`` pass a rank-15 checkpoint
            (``jose pretrain --rank 15``).
        learn_dynamics: ``manifold.learn``: train the dynamics model (``False`` freezes the
            manifold).
        thompson: ``manifold.thompson`` as a bool: MC-dropout sampling of the precoder when not
            deterministic (``True``: ``"step"``, ``False``: ``"off"``).
        jitter: Gram-matrix jitter of the log-density.
        latent_scale: ``manifold.latent_scale``: gain before the squash,
            ``a = tanh(latent_scale * theta(s) z)`` (paper: 1; ``None``: the wrappers'
            ``sqrt(3 m / k)``).
        overlap_dynamics: Run the dynamics backward pass and Adam step in a worker thread
            while SAC updates (same values; faster with a spare core, see :meth:`train`).
        fused_adam: Step the actor's, the critics' and the dynamics model's Adam with
            PyTorch's fused kernel (one pass over each parameter tensor) instead of its loop
            of elementwise operations: 2 ms (4 %) of a PenTwirl round on one CPU thread
            (``benchmarks/RESULTS.md``, "JoSEPi throughput"). The same update up to float32
            rounding, not bitwise: ``False`` gives the loop's, which Stable-Baselines3's SAC
            uses. Learning curves with and without it agree within seed noise (measured in
            the same section). Where ``policy_kwargs`` name their own optimiser or its
            kwargs, those are used.
        policy_kwargs: Further :class:`JoSEPiPolicy` kwargs (``net_arch`` ...).
        **kwargs: Further :class:`stable_baselines3.SAC` kwargs (``seed``, ``device``,
            ``verbose``, ``tensorboard_log``, ``replay_buffer_kwargs`` ...). ``device``
            (default ``"auto"``: CUDA if present) holds the policy, the critics, the dynamics
            model, its Adam state, the replay batches and the precoders; it is read by
            :func:`jose_gym.dynamics.resolve_device`, so a device this machine lacks is an
            error here (Stable-Baselines3 alone would fall back to the CPU without a word).
            Saved agents hold no device: :meth:`load` puts them on its ``device``.

    Attributes:
        dynamics_updates: Applied dynamics updates.
        dynamics_skipped: Dynamics updates skipped because of non-finite batches, losses or
            gradients.
        skipped_sac_updates: Entropy-coefficient, critic or actor steps skipped because their
            loss or a gradient was not finite.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "JoSEPiPolicy": JoSEPiPolicy,
        "MultiInputPolicy": JoSEPiPolicy,
    }
    policy: JoSEPiPolicy
    _dynamics_pool: ThreadPoolExecutor | None = None
    _pending_dynamics: Future | None = None

    def __init__(
        self,
        env: GymEnv | str,
        policy: str | type[JoSEPiPolicy] = "JoSEPiPolicy",
        learning_rate: float | Schedule = 3e-4,
        buffer_size: int = 300_000,
        learning_starts: int = 3000,
        batch_size: int = 256,
        tau: float = 0.02,
        gamma: float = 0.98,
        train_freq: int | tuple[int, str] = 1,
        gradient_steps: int = 1,
        ent_coef: str | float = "auto",
        target_entropy: str | float = "auto",
        *,
        manifold: jose_gym.manifold.ManifoldConfig | None = None,  # qualified for the docs
        rank: int | None = FROM_MANIFOLD,
        dynamics_hidden_sizes: Sequence[int] = FROM_MANIFOLD,
        dynamics_dropout: Sequence[float] = FROM_MANIFOLD,
        dynamics_learning_rate: float = FROM_MANIFOLD,
        dynamics_lr_schedule: str = TABLE_II.lr_schedule,
        dynamics: str | os.PathLike[str] | None = None,
        learn_dynamics: bool = FROM_MANIFOLD,
        thompson: bool = FROM_MANIFOLD,
        jitter: float = DEFAULT_JITTER,
        latent_scale: float | None = FROM_MANIFOLD,
        overlap_dynamics: bool = False,
        fused_adam: bool = True,
        policy_kwargs: dict[str, Any] | None = None,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        if dynamics_lr_schedule not in _LR_SCHEDULES:
            raise ValueError(
                f"dynamics_lr_schedule must be one of {_LR_SCHEDULES}, got {dynamics_lr_schedule!r}"
            )
        kwargs["device"] = resolve_device(kwargs.get("device", "auto"))  # SAC's default
        if dynamics_learning_rate is not FROM_MANIFOLD and not dynamics_learning_rate > 0:
            raise ValueError(
                f"dynamics_learning_rate must be positive, got {dynamics_learning_rate!r}"
            )
        self.manifold = josepi_manifold(
            manifold,
            rank=rank,
            hidden_sizes=dynamics_hidden_sizes,
            dropout=dynamics_dropout,
            lr=dynamics_learning_rate,
            learn=learn_dynamics,
            thompson=thompson,
            latent_scale=latent_scale,
        )
        pretrained = None
        dynamics_kwargs = {
            "rank": self.manifold.rank,
            "hidden_sizes": self.manifold.hidden_sizes,
            "dropout": self.manifold.dropout,
        }
        if dynamics is not None:
            pretrained = load_dynamics(dynamics)
            architecture = ("rank", "hidden_sizes", "dropout", "clip", "min_std")
            dynamics_kwargs = {key: pretrained.config[key] for key in architecture}
            self.manifold = self.manifold.replace(
                **{key: dynamics_kwargs[key] for key in ("rank", "hidden_sizes", "dropout")}
            )
        policy_kwargs = dict(policy_kwargs or {})
        policy_kwargs.setdefault("dynamics_kwargs", dynamics_kwargs)
        policy_kwargs.setdefault("thompson", self.manifold.thompson == "step")
        policy_kwargs.setdefault("jitter", jitter)
        policy_kwargs.setdefault("latent_scale", self.manifold.latent_scale)
        if (
            fused_adam
            and policy_kwargs.get("optimizer_class", torch.optim.Adam) is torch.optim.Adam
        ):
            policy_kwargs.setdefault("optimizer_kwargs", {"fused": True})
        self.fused_adam = fused_adam
        self.dynamics_learning_rate = float(self.manifold.lr)
        self.dynamics_lr_schedule = dynamics_lr_schedule
        self.learn_dynamics = self.manifold.learn
        self.overlap_dynamics = overlap_dynamics
        self.dynamics_path = None if dynamics is None else os.fspath(dynamics)
        self.dynamics_updates = 0
        self.dynamics_skipped = 0
        self.skipped_sac_updates = 0
        self._auto_target_entropy = target_entropy == "auto"
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            buffer_size=buffer_size,
            learning_starts=learning_starts,
            batch_size=batch_size,
            tau=tau,
            gamma=gamma,
            train_freq=train_freq,
            gradient_steps=gradient_steps,
            ent_coef=ent_coef,
            target_entropy=target_entropy,
            policy_kwargs=policy_kwargs,
            _init_setup_model=False,
            **kwargs,
        )
        if _init_setup_model:
            self._setup_model()
            if pretrained is not None:
                self._load_pretrained(pretrained)

    def _setup_model(self) -> None:
        super()._setup_model()
        if not isinstance(self.policy, JoSEPiPolicy):
            raise TypeError(f"JoSEPi needs a JoSEPiPolicy, got {type(self.policy).__name__}")
        if self._auto_target_entropy:  # SAC's "auto" is -m; on the manifold it is -k
            self.target_entropy = -float(self.policy.latent_dim)
        self.dynamics_optimizer = torch.optim.Adam(
            self.policy.dynamics.parameters(),
            lr=self.dynamics_learning_rate,
            **({"fused": True} if self.fused_adam else {}),
        )

    def _load_pretrained(self, pretrained: ControlAffineDynamics) -> None:
        own = self.policy.dynamics
        sizes = ("state_dim", "target_dim", "action_dim")
        if any(pretrained.config[key] != own.config[key] for key in sizes):
            found = {key: pretrained.config[key] for key in sizes}
            expected = {key: own.config[key] for key in sizes}
            raise ValueError(
                f"the dynamics checkpoint {self.dynamics_path} has sizes {found} but this env "
                f"needs {expected}; pretrain on the same body (jose pretrain TASK)."
            )
        own.load_state_dict(pretrained.to(own.dtype).state_dict())

    @property
    def latent_dim(self) -> int:
        """Dimension ``k`` of the policy's latent action."""
        return self.policy.latent_dim

    def _dynamics_lr(self) -> float:
        if self.dynamics_lr_schedule == "constant":
            return self.dynamics_learning_rate
        return self.dynamics_learning_rate * max(0.0, float(self._current_progress_remaining))

    def _finish_dynamics(self) -> None:
        """Collect the pending dynamics update (backward and Adam step) and count it."""
        if self._pending_dynamics is None:
            return
        update = self._pending_dynamics.result()
        self._pending_dynamics = None
        if update.applied:
            self.dynamics_updates += 1
            self._dynamics_losses.append(update.loss)
        else:
            self.dynamics_skipped += 1

    def _manifold_samples(self, batch: DictReplayBufferSamples) -> tuple[Tensor, Tensor]:
        """``theta(s)`` and ``theta(s')`` of a batch, and the dynamics update started.

        The dynamics training pass at ``s`` gives ``theta(s)`` (its MC dropout sample); a
        second pass without gradient gives ``theta(s')``; both see the parameters before this
        round's update, whose backward pass and Adam step then run while SAC updates
        (in a worker thread with ``overlap_dynamics``; the values are the same either way:
        every random draw and the normaliser update happen here, in order).
        """
        model, actor = self.policy.dynamics, self.actor
        obs, next_obs = batch.observations, batch.next_observations
        forward = None
        if self.learn_dynamics:
            states = obs[STATE_KEY].to(model.dtype)
            actions, targets = batch.actions, next_obs[VELOCITY_KEY]
            batch_finite = all(bool(torch.isfinite(t).all()) for t in (states, actions, targets))
            if batch_finite:
                model.update_normalizer(states)
                job = partial(
                    nll_forward,
                    model,
                    states,
                    actions,
                    targets,
                    masks=model.draw_masks(states.shape[0]),
                    update_normalizer=False,
                )
                forward = self._pool().submit(job) if self.overlap_dynamics else job()
            else:
                self.dynamics_skipped += 1
        next_theta = actor.precoder(next_obs, stochastic=actor.thompson)
        if isinstance(forward, Future):
            forward = forward.result()
        if forward is None or forward.params is None:
            return actor.precoder(obs, stochastic=actor.thompson), next_theta
        theta = actor.guard(precoder_of(forward.params).to(actor.mu.weight.dtype))
        step = partial(nll_step, model, self.dynamics_optimizer, forward)
        if self.overlap_dynamics:
            self._pending_dynamics = self._pool().submit(step)
        else:
            self._pending_dynamics = Future()
            self._pending_dynamics.set_result(step())
        return theta, next_theta

    def _guarded_step(self, optimizer: torch.optim.Optimizer, loss: Tensor) -> None:
        """``backward`` and ``step``, skipped (and counted) if the loss or a gradient is not finite.

        One non-finite gradient (a saturated squash, an overflowing critic) would otherwise
        turn every network to NaN for the rest of the run.
        """
        optimizer.zero_grad()
        loss.backward()
        grads = [p.grad for group in optimizer.param_groups for p in group["params"]]
        grads = [g for g in grads if g is not None]
        norm = torch.nn.utils.get_total_norm(grads) if grads else loss.detach()
        if bool(torch.isfinite(loss) & torch.isfinite(norm)):
            optimizer.step()
        else:
            optimizer.zero_grad()
            self.skipped_sac_updates += 1

    def _pool(self) -> ThreadPoolExecutor:
        if self._dynamics_pool is None:
            self._dynamics_pool = ThreadPoolExecutor(1, thread_name_prefix="jose-dynamics")
        return self._dynamics_pool

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        """``gradient_steps`` rounds: the dynamics update first, then SAC's critic and actor.

        SAC's update (Stable-Baselines3's, step for step) on the manifold policy, with one
        replay batch shared by the dynamics model and SAC, as the paper trains both on one
        buffer with one cadence. Each round starts the dynamics update and takes the
        manifold samples ``theta(s)``, ``theta(s')`` from the parameters before it (the
        training pass at ``s`` doubles as the actor's Thompson sample, which saves a forward
        pass); SAC's round thus sees the manifold one dynamics step (at lr <= 1e-5) older than
        in a strictly sequential order. With ``overlap_dynamics`` the dynamics backward pass
        and Adam step run in a worker thread during SAC's update.

        ``SAC.train`` has no hook for what differs here (it samples the batch, calls
        ``actor.action_log_prob(obs)`` without a precoder and steps its optimisers inside one
        loop), so its body is kept here, in step with the installed Stable-Baselines3
        (checked against 2.9.2): the TD target discounts by the batch's ``discounts``
        (n-step replay) when it has them, else by ``gamma``. Three things differ: the
        dynamics update and the shared manifold samples, optimiser steps skipped when their
        loss or a gradient is not finite (:meth:`_guarded_step`), and the extra log entries.
        ``tests/test_josepi_sac_parity.py`` fails when the copy drifts: with a frozen,
        dropout-free manifold one call of this method must equal ``SAC.train`` on the same
        agent and batch, and ``SAC.train``'s source must be the one last compared.
        """
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        dynamics_lr = self._dynamics_lr()
        for group in self.dynamics_optimizer.param_groups:
            group["lr"] = dynamics_lr
        self._dynamics_losses: list[float] = []
        ent_coef_losses, ent_coefs, actor_losses, critic_losses = [], [], [], []

        for gradient_step in range(gradient_steps):
            batch = self.replay_buffer.sample(batch_size, env=self._vec_normalize_env)
            obs, next_obs = batch.observations, batch.next_observations
            # n-step replay gives gamma ** n per sample (less where the episode ended), as in SAC
            discounts = getattr(batch, "discounts", None)
            discounts = self.gamma if discounts is None else discounts
            self._finish_dynamics()  # the previous round's Adam step, before reading the model
            theta, next_theta = self._manifold_samples(batch)

            actions_pi, log_prob = self.actor.action_log_prob(obs, precoder=theta)
            log_prob = log_prob.reshape(-1, 1)
            if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                ent_coef = torch.exp(self.log_ent_coef.detach())
                ent_coef_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach())
                ent_coef_loss = ent_coef_loss.mean()
                ent_coef_losses.append(ent_coef_loss.item())
                self._guarded_step(self.ent_coef_optimizer, ent_coef_loss)
            else:
                ent_coef = self.ent_coef_tensor
            ent_coefs.append(ent_coef.item())

            with torch.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(
                    next_obs, precoder=next_theta
                )
                next_q = torch.cat(self.critic_target(next_obs, next_actions), dim=1)
                next_q = next_q.min(dim=1, keepdim=True).values
                next_q = next_q - ent_coef * next_log_prob.reshape(-1, 1)
                target_q = batch.rewards + (1 - batch.dones) * discounts * next_q

            current_q = self.critic(obs, batch.actions)
            critic_loss = 0.5 * sum(F.mse_loss(q, target_q) for q in current_q)
            critic_losses.append(critic_loss.item())
            self._guarded_step(self.critic.optimizer, critic_loss)

            with _without_weight_gradients(self.critic):
                q_pi = torch.cat(self.critic(obs, actions_pi), dim=1)
            q_pi = q_pi.min(dim=1, keepdim=True).values
            actor_loss = (ent_coef * log_prob - q_pi).mean()
            actor_losses.append(actor_loss.item())
            self._guarded_step(self.actor.optimizer, actor_loss)

            if gradient_step % self.target_update_interval == 0:
                _polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                _polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)

        self._finish_dynamics()
        self._n_updates += gradient_steps
        record = self.logger.record
        record("train/n_updates", self._n_updates, exclude="tensorboard")
        record("train/ent_coef", float(np.mean(ent_coefs)))
        record("train/actor_loss", float(np.mean(actor_losses)))
        record("train/critic_loss", float(np.mean(critic_losses)))
        if ent_coef_losses:
            record("train/ent_coef_loss", float(np.mean(ent_coef_losses)))
        if self._dynamics_losses:
            record("train/dynamics_nll", float(np.mean(self._dynamics_losses)))
        record("train/dynamics_lr", dynamics_lr)
        record("train/dynamics_skipped", self.dynamics_skipped)
        record("train/precoder_fallbacks", int(self.policy.precoder_fallbacks))
        record("train/skipped_sac_updates", self.skipped_sac_updates)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "_dynamics_pool", "_pending_dynamics"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, saved_tensors = super()._get_torch_save_params()
        return [*state_dicts, "dynamics_optimizer"], saved_tensors
