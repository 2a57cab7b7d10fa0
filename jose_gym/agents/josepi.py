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

The manifold's default and checks (:mod:`jose_gym.agents.josepi_config`), the actor
(:mod:`jose_gym.agents.manifold_actor`) and the policy (:mod:`jose_gym.agents.josepi_policy`)
are modules of their own; this one is the algorithm, and re-exports them. Import all of them
from :mod:`jose_gym.agents`.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import contextmanager
from functools import partial
from typing import Any, ClassVar

import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import DictReplayBufferSamples, GymEnv, Schedule
from torch import Tensor, nn
from torch.nn import functional as F

import jose_gym.manifold
from jose_gym.agents.josepi_config import FROM_MANIFOLD, JOSEPI_MANIFOLD, josepi_manifold
from jose_gym.agents.josepi_policy import JoSEPiPolicy
from jose_gym.agents.manifold_actor import ManifoldActor
from jose_gym.agents.observation import STATE_KEY, VELOCITY_KEY
from jose_gym.dynamics import (
    TABLE_II,
    ControlAffineDynamics,
    load_dynamics,
    nll_forward,
    nll_step,
    precoder_of,
    resolve_device,
)
from jose_gym.manifold import precoder_is_healthy
from jose_gym.math.action_density import DEFAULT_JITTER

__all__ = ["JOSEPI_MANIFOLD", "JoSEPi", "JoSEPiPolicy", "ManifoldActor", "josepi_manifold"]

_LR_SCHEDULES = ("linear", "constant")


def _checked_static_precoder(basis: str | os.PathLike[str] | np.ndarray) -> np.ndarray:
    """A static precoder (an array or a ``.npy`` path) as float32 ``(m, k)``, or a clear error."""
    if isinstance(basis, (str, os.PathLike)):
        try:
            basis = np.load(basis, allow_pickle=False)
        except (OSError, ValueError) as error:
            raise ValueError(
                f"static_precoder {os.fspath(basis)!r}: not a readable .npy array ({error}); "
                "benchmarks/josepi_static_precoder.py writes one"
            ) from error
    array = np.asarray(basis, dtype=np.float64)
    if array.ndim != 2 or not 1 <= array.shape[1] <= array.shape[0]:
        raise ValueError(
            f"static_precoder must be an (m, k) basis with 1 <= k <= m, got shape {array.shape}"
        )
    norms = np.linalg.norm(array, axis=0)
    if not np.isfinite(array).all() or not np.allclose(norms, 1.0, atol=1e-4):
        raise ValueError(
            "static_precoder's columns must be finite and of unit norm, as the precoders' are "
            f"(column norms {np.round(norms, 4).tolist()}): divide each by its norm"
        )
    if not precoder_is_healthy(array):
        raise ValueError(
            "static_precoder's columns are linearly dependent (its Gram matrix is singular): "
            "the manifold would lose a dimension; drop the dependent columns"
        )
    return array.astype(np.float32)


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
        static_precoder: The static control: one ``(m, k)`` basis (an array, or a ``.npy``
            file of one) to act on at every state instead of the model's ``theta(s)``, its
            columns of unit norm and linearly independent. Everything else about the agent
            stays (its critic on the muscles, the density on the manifold, the gain), so a
            learner on it differs from JoSEPi with ``thompson=False`` by the state dependence
            alone (a fixed basis has no dropout to sample);
            ``benchmarks/josepi_static_precoder.py`` makes the one nearest a model's
            precoders. The model is then not read, so ``learn_dynamics`` must be ``False``.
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
        dropout_masks: How the dynamics model draws its MC dropout masks
            (:class:`~jose_gym.dynamics.ControlAffineDynamics`'s ``mask_sampler``):
            ``"uniform"`` (the default; one float uniform per unit) or ``"bits"`` (a few
            random bits per unit: one bit at the paper's rate 0.5). **Opt-in, not bitwise:**
            the same Bernoulli masks in distribution, exactly, but another random stream, so
            another run; rates must be multiples of 1/256. It saved about 0.6 ms of CPU
            time of a 60 ms PenTwirl step on one thread (two mask draws; measured on a loaded
            machine; ``benchmarks/agent_throughput.py --candidate bits`` compares).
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
        static_precoder: str | os.PathLike[str] | np.ndarray | None = None,
        overlap_dynamics: bool = False,
        fused_adam: bool = True,
        dropout_masks: str = "uniform",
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
            "mask_sampler": dropout_masks,
        }
        if dynamics is not None:
            pretrained = load_dynamics(dynamics)
            architecture = ("rank", "hidden_sizes", "dropout", "clip", "min_std")
            dynamics_kwargs = {key: pretrained.config[key] for key in architecture}
            dynamics_kwargs["mask_sampler"] = dropout_masks
            self.manifold = self.manifold.replace(
                **{key: dynamics_kwargs[key] for key in ("rank", "hidden_sizes", "dropout")}
            )
        if static_precoder is not None:
            static_precoder = _checked_static_precoder(static_precoder)
            if self.manifold.learn:
                raise ValueError(
                    "a static precoder does not read the dynamics model, so there is nothing "
                    "to train: pass learn_dynamics=False (jose train --freeze-dynamics)"
                )
        policy_kwargs = dict(policy_kwargs or {})
        policy_kwargs.setdefault("dynamics_kwargs", dynamics_kwargs)
        policy_kwargs.setdefault("static_precoder", static_precoder)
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

    def _manifold_samples(
        self, batch: DictReplayBufferSamples
    ) -> tuple[tuple[Tensor, Tensor], tuple[Tensor, Tensor]]:
        """``theta(s)`` and ``theta(s')`` of a batch, and the dynamics update started.

        The dynamics training pass at ``s`` gives ``theta(s)`` (its MC dropout sample); a
        second pass without gradient gives ``theta(s')``; both see the parameters before this
        round's update, whose backward pass and Adam step then run while SAC updates
        (in a worker thread with ``overlap_dynamics``; the values are the same either way:
        every random draw and the normaliser update happen here, in order). Each comes with
        its float64 copy (:meth:`ManifoldActor.guard_wide`).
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
        next_theta = actor.guard_wide(actor._raw_precoder(next_obs, stochastic=actor.thompson))
        if isinstance(forward, Future):
            forward = forward.result()
        if forward is None or forward.params is None:
            theta = actor.guard_wide(actor._raw_precoder(obs, stochastic=actor.thompson))
            return theta, next_theta
        theta = actor.guard_wide(precoder_of(forward.params).to(actor.mu.weight.dtype))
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

            actions_pi, log_prob = self.actor.action_log_prob(obs, *theta)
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
                next_actions, next_log_prob = self.actor.action_log_prob(next_obs, *next_theta)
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
