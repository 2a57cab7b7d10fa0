"""Learning the dynamics model while acting: replay memory, training cadence, snapshot.

:class:`OnlineDynamics` owns a :class:`~jose_gym.dynamics.ControlAffineDynamics`, a
:class:`~jose_gym.dynamics.TransitionBuffer` of the transitions ``(s, u, y')`` seen so far
(``u`` in unit action coordinates, see :mod:`jose_gym.manifold.action_map`) and a
:class:`~jose_gym.dynamics.DynamicsTrainer`. Every ``train_every`` recorded transitions, once
``learning_starts`` are stored, it runs ``gradient_steps`` updates and refreshes the numpy
:class:`~jose_gym.dynamics.snapshot.PrecoderSnapshot` that acting reads.

The default cadence, 10 updates every 500 transitions, is deliberately far below the paper's
one update per env step: one update at batch 256 costs about ten MyoHand steps on a CPU, so
the paper's cadence inside ``env.step`` would make a plain ``gymnasium.make`` user ten times
slower (:class:`~jose_gym.manifold.config.ManifoldConfig` gives each default's reason). JoSEPi
(which trains its SAC networks at that cadence anyway) trains the model at the paper's cadence
itself; see ``benchmarks/RESULTS.md`` for the measured cost of each setting.

Example:
    >>> import numpy as np
    >>> from jose_gym.dynamics import ControlAffineDynamics
    >>> from jose_gym.manifold.config import ManifoldConfig
    >>> model = ControlAffineDynamics(4, 2, 5, rank=2, hidden_sizes=(16,), dropout=(0.1,))
    >>> config = ManifoldConfig(train_every=10, gradient_steps=2, learning_starts=20,
    ...                         batch_size=8, seed=0)
    >>> online = OnlineDynamics(model, config)
    >>> rng = np.random.default_rng(0)
    >>> for _ in range(30):
    ...     _ = online.record(rng.normal(size=4), rng.uniform(-1, 1, 5), rng.normal(size=2))
    >>> online.updates
    4
"""

from __future__ import annotations

import math

import numpy as np
import torch

from jose_gym.dynamics import (
    ControlAffineDynamics,
    DynamicsTrainer,
    TransitionBuffer,
    autograd_enabled,
)
from jose_gym.dynamics.snapshot import PrecoderSnapshot
from jose_gym.manifold.config import ManifoldConfig

__all__ = ["OnlineDynamics"]


class OnlineDynamics:
    """A dynamics model that trains on the transitions it is shown, at a fixed cadence.

    Its torch work (the replay memory, the updates) runs with autograd on whatever context
    the caller steps in (:func:`~jose_gym.dynamics.autograd_enabled`): an RL library that
    collects inside ``torch.no_grad()`` or ``torch.inference_mode()`` still gets a model that
    learns, and gets its own context back.

    Args:
        model: The model to train in place (new or pretrained).
        config: Its settings (default: :class:`ManifoldConfig`'s): ``learn`` (``False``
            freezes the model: transitions are neither stored nor trained on),
            ``buffer_size`` (oldest transitions are overwritten), ``learning_starts``,
            ``train_every`` (recorded transitions between rounds), ``gradient_steps``,
            ``batch_size``, ``lr`` (constant) and ``seed`` (of the batch sampling).
    """

    def __init__(self, model: ControlAffineDynamics, config: ManifoldConfig | None = None) -> None:
        config = ManifoldConfig() if config is None else config
        self.model = model
        self.learn = config.learn
        self.learning_starts = config.learning_starts
        self.train_every = config.train_every
        self.gradient_steps = config.gradient_steps
        with autograd_enabled():  # not inference tensors, which no later update may write
            self.buffer = TransitionBuffer(
                config.buffer_size, model.state_dim, model.action_dim, model.target_dim
            )
        self.trainer = DynamicsTrainer(model, lr=config.lr, batch_size=config.batch_size)
        self.generator = torch.Generator()
        self.seed(config.seed)
        self.updates = 0
        self.dropped = 0
        self.last_loss = math.nan
        self._since_training = 0
        # A full-rank model's manifold is its top-`rank` row space (rank None: all targets).
        self.manifold_rank = config.rank if model.rank is None else None
        self.snapshot = PrecoderSnapshot.from_model(model, self.manifold_rank)

    def seed(self, seed: int | None) -> None:
        """Reseed the batch sampling (``None``: from fresh OS entropy).

        Any non-negative int is a seed, as for Gymnasium's ``reset(seed=...)``; those past
        torch's 64 bits are hashed into them (:class:`numpy.random.SeedSequence`).
        """
        if seed is None:
            self.generator.seed()
            return
        seed = int(seed)
        if seed >= 2**63:
            seed = int(np.random.SeedSequence(seed).generate_state(1, np.uint64)[0] >> 1)
        self.generator.manual_seed(seed)

    def record(self, state: np.ndarray, unit_action: np.ndarray, target: np.ndarray) -> bool:
        """Store one transition and train if the cadence says so.

        A transition with a non-finite entry (an unstable simulation) is dropped and counted
        in :attr:`dropped`.

        Returns:
            Whether a training round ran (and the snapshot changed).
        """
        if not self.learn:
            return False
        if not (np.isfinite(state).all() and np.isfinite(target).all()):
            self.dropped += 1
            return False
        with autograd_enabled():
            self.buffer.add(state[None], unit_action[None], target[None])
        self._since_training += 1
        if (
            len(self.buffer) < max(self.learning_starts, 1)
            or self._since_training < self.train_every
        ):
            return False
        self._since_training = 0
        return self.train(self.gradient_steps)

    def train(self, n_steps: int) -> bool:
        """Run ``n_steps`` updates now and refresh the snapshot; ``False`` if nothing ran."""
        if n_steps == 0 or len(self.buffer) == 0:
            return False
        # Training dropout masks come from torch's global RNG: draw them from a stream seeded
        # by this learner's generator, leaving the global state as it was.
        stream_seed = int(torch.randint(2**62, (1,), generator=self.generator))
        with torch.random.fork_rng(devices=[]), autograd_enabled():
            torch.manual_seed(stream_seed)
            losses = self.trainer.fit(self.buffer, n_steps, generator=self.generator)
        finite = [loss for loss in losses if math.isfinite(loss)]
        self.last_loss = float(np.mean(finite)) if finite else math.nan
        self.updates = self.trainer.num_updates
        self.refresh()
        return True

    def refresh(self) -> None:
        """Copy the model's current weights into the numpy snapshot that acting reads.

        Training rounds do this themselves; call it after changing the model by hand.
        """
        self.snapshot = PrecoderSnapshot.from_model(self.model, self.manifold_rank)

    def diagnostics(self) -> dict[str, float | int | None]:
        """Model loss (mean NLL of the last round in nats, ``None`` before any finite one),
        updates, skipped updates, stored and dropped transitions."""
        return {
            "model_loss": None if math.isnan(self.last_loss) else self.last_loss,
            "updates": self.updates,
            "skipped_updates": self.trainer.skipped_steps,
            "transitions": len(self.buffer),
            "dropped_transitions": self.dropped,
        }
