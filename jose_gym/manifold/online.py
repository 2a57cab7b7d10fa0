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

On a GPU (``ManifoldConfig(device="cuda")``) the model, its Adam state and the replay memory
live there; the transitions of a round are gathered on the host and copied over in one
transfer before the round, and the snapshot is taken from a CPU copy of the weights, so
acting never waits on the device.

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

import copy
import math
from typing import Any

import numpy as np
import torch

from jose_gym.dynamics import (
    ControlAffineDynamics,
    DynamicsTrainer,
    TransitionBuffer,
    autograd_enabled,
    resolve_device,
)
from jose_gym.dynamics.snapshot import PrecoderSnapshot
from jose_gym.manifold.config import ManifoldConfig

__all__ = ["OnlineDynamics"]

_STAGED_ROWS = 1024  # host rows gathered before a copy to the replay memory, at the most


class OnlineDynamics:
    """A dynamics model that trains on the transitions it is shown, at a fixed cadence.

    Its torch work (the replay memory, the updates) runs with autograd on whatever context
    the caller steps in (:func:`~jose_gym.dynamics.autograd_enabled`): an RL library that
    collects inside ``torch.no_grad()`` or ``torch.inference_mode()`` still gets a model that
    learns, and gets its own context back.

    Args:
        model: The model to train in place (new or pretrained); it is moved to
            ``config.device``.
        config: Its settings (default: :class:`ManifoldConfig`'s): ``learn`` (``False``
            freezes the model: transitions are neither stored nor trained on),
            ``buffer_size`` (oldest transitions are overwritten), ``learning_starts``,
            ``train_every`` (recorded transitions between rounds), ``gradient_steps``,
            ``batch_size``, ``lr`` (constant), ``seed`` (of the batch sampling) and
            ``device`` (of the model, its Adam state and the replay memory).

    Attributes:
        device: The resolved ``config.device``.

    Raises:
        ValueError: If ``config.device`` is not on this machine (the message names the fix).
    """

    def __init__(self, model: ControlAffineDynamics, config: ManifoldConfig | None = None) -> None:
        config = ManifoldConfig() if config is None else config
        self.device = resolve_device(config.device)  # a missing GPU fails here, not in a round
        self.model = model
        self.learn = config.learn
        self.learning_starts = config.learning_starts
        self.train_every = config.train_every
        self.gradient_steps = config.gradient_steps
        with autograd_enabled():  # not inference tensors, which no later update may write
            # Off the CPU, the snapshot reads a CPU copy of the weights (numpy needs them there)
            self._host_model = None if self.device.type == "cpu" else copy.deepcopy(model).cpu()
            model.to(self.device)
            self.buffer = TransitionBuffer(
                config.buffer_size,
                model.state_dim,
                model.action_dim,
                model.target_dim,
                device=self.device,
            )
        self._staged: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.trainer = DynamicsTrainer(model, lr=config.lr, batch_size=config.batch_size)
        self.generator = torch.Generator()
        self.seed(config.seed)
        self.updates = 0
        self.dropped = 0
        self.last_loss = math.nan
        self._since_training = 0
        # A full-rank model's manifold is its top-`rank` row space (rank None: all targets).
        self.manifold_rank = config.rank if model.rank is None else None
        self.snapshot = PrecoderSnapshot.from_model(self._snapshot_source(), self.manifold_rank)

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
        row = tuple(np.array(x, dtype=np.float32) for x in (state, unit_action, target))
        buffer = self.buffer
        widths = (buffer.state_dim, buffer.action_dim, buffer.target_dim)
        if tuple(x.shape for x in row) != tuple((w,) for w in widths):
            raise ValueError(
                f"a transition needs a state, unit action and target of sizes {widths}, got "
                f"{tuple(x.shape for x in row)}"
            )
        self._staged.append(row)  # type: ignore[arg-type]
        if len(self._staged) >= _STAGED_ROWS:
            self.flush()
        self._since_training += 1
        if self.stored < max(self.learning_starts, 1) or self._since_training < self.train_every:
            return False
        self._since_training = 0
        return self.train(self.gradient_steps)

    @property
    def stored(self) -> int:
        """Transitions stored: in the replay memory, and gathered for its next copy."""
        return min(len(self.buffer) + len(self._staged), self.buffer.capacity)

    def flush(self) -> None:
        """Copy the gathered transitions into the replay memory (one transfer), in order.

        Training rounds do this themselves; call it before reading :attr:`buffer` directly.
        """
        if not self._staged:
            return
        states, actions, targets = (np.stack(column) for column in zip(*self._staged, strict=True))
        self._staged = []
        with autograd_enabled():
            self.buffer.add(states, actions, targets)

    def _snapshot_source(self) -> ControlAffineDynamics:
        """The model on the CPU: itself there, else its CPU copy brought up to date."""
        if self._host_model is None:
            return self.model
        with autograd_enabled():
            self._host_model.load_state_dict(self.model.state_dict())
        return self._host_model

    def _random_streams(self) -> list[int]:
        """The CUDA devices whose random state a round draws from (and must give back)."""
        return [self.device.index] if self.device.type == "cuda" else []

    def train(self, n_steps: int) -> bool:
        """Run ``n_steps`` updates now and refresh the snapshot; ``False`` if nothing ran."""
        self.flush()
        if n_steps == 0 or len(self.buffer) == 0:
            return False
        # Training dropout masks come from torch's global RNG (on the model's device): draw
        # them from a stream seeded by this learner's generator, leaving the global state (of
        # the CPU and of every CUDA device) as it was.
        stream_seed = int(torch.randint(2**62, (1,), generator=self.generator))
        with torch.random.fork_rng(devices=self._random_streams()), autograd_enabled():
            torch.random.default_generator.manual_seed(stream_seed)
            if self.device.type == "cuda":
                with torch.cuda.device(self.device):
                    torch.cuda.manual_seed(stream_seed)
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
        self.snapshot = PrecoderSnapshot.from_model(self._snapshot_source(), self.manifold_rank)

    def state_dict(self) -> dict[str, Any]:
        """Everything the learner's future depends on, as CPU copies: the model's weights and
        normaliser, the optimiser and schedule, the replay memory (and the rows gathered for
        it), the batch generator, the cadence and the counters.

        :meth:`load_state_dict` on a learner of the same settings gives it back, so that it
        trains on from there as this one would, bit for bit (on the same device and threads).
        Nothing here changes this learner. The values are tensors, numbers and dicts
        (``torch.load(weights_only=True)`` reads them).

        Example:
            >>> from jose_gym.dynamics import ControlAffineDynamics
            >>> config = ManifoldConfig(train_every=5, gradient_steps=1, learning_starts=5,
            ...                         batch_size=4, seed=0)
            >>> def learner():
            ...     model = ControlAffineDynamics(3, 1, 2, rank=1, hidden_sizes=(8,),
            ...                                   dropout=(0.1,))
            ...     return OnlineDynamics(model, config)
            >>> a, b, rng = learner(), learner(), np.random.default_rng(0)
            >>> rows = [(rng.normal(size=3), rng.uniform(-1, 1, 2), rng.normal(size=1))
            ...         for _ in range(12)]
            >>> for row in rows[:7]:
            ...     _ = a.record(*row)
            >>> b.load_state_dict(a.state_dict())
            >>> for row in rows[7:]:
            ...     _ = a.record(*row), b.record(*row)
            >>> a.updates, all(torch.equal(a.model.state_dict()[k], v)
            ...                for k, v in b.model.state_dict().items())
            (2, True)
        """
        staged = [np.stack(column) for column in zip(*self._staged, strict=True)]
        return {
            "model": {k: v.detach().cpu().clone() for k, v in self.model.state_dict().items()},
            "trainer": self.trainer.state_dict(),
            "buffer": self.buffer.state_dict(),
            "staged": [torch.from_numpy(column) for column in staged],
            "generator": self.generator.get_state(),
            "updates": self.updates,
            "dropped": self.dropped,
            "last_loss": self.last_loss,
            "since_training": self._since_training,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Put back a :meth:`state_dict` and act on its model (the snapshot is refreshed).

        Raises:
            ValueError: If it was taken from a learner of another model layout or replay
                memory size.
        """
        with autograd_enabled():
            try:
                self.model.load_state_dict(state["model"])
            except RuntimeError as error:
                raise ValueError(
                    f"the saved online model does not fit this one: {error}; load it into a "
                    "manifold of the same body, checkpoint and settings"
                ) from error
            self.trainer.load_state_dict(state["trainer"])
            self.buffer.load_state_dict(state["buffer"])
        staged = [column.numpy() for column in state["staged"]]
        self._staged = [tuple(row) for row in zip(*staged, strict=True)] if staged else []
        self.generator.set_state(state["generator"])
        self.updates = int(state["updates"])
        self.dropped = int(state["dropped"])
        self.last_loss = float(state["last_loss"])
        self._since_training = int(state["since_training"])
        self.refresh()

    def diagnostics(self) -> dict[str, float | int | None]:
        """Model loss (mean NLL of the last round in nats, ``None`` before any finite one),
        updates, skipped updates, stored and dropped transitions."""
        return {
            "model_loss": None if math.isnan(self.last_loss) else self.last_loss,
            "updates": self.updates,
            "skipped_updates": self.trainer.skipped_steps,
            "transitions": self.stored,
            "dropped_transitions": self.dropped,
        }
