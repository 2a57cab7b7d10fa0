"""The paper's dynamics-model settings (Table II), defined once.

Every default of the dynamics model, of JoSEPi's dynamics learning, of the wrappers' new
models and of the ``jose`` command line reads these values.

Example:
    >>> TABLE_II.rank, TABLE_II.hidden_sizes, TABLE_II.learning_rate
    (15, (400, 300), 1e-05)
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["TABLE_II", "DynamicsSettings"]


@dataclass(frozen=True)
class DynamicsSettings:
    """Settings of a dynamics model and of its training.

    Attributes:
        rank: Rank ``k`` of ``G = L R``: the manifold's dimension. 15 for MyoHand, which is
            also where the measured input matrix's normalised singular values drop under 0.02.
        hidden_sizes: Hidden layers of the MLP, each Linear -> LayerNorm -> ReLU -> dropout.
        dropout: MC-dropout rate after each hidden layer.
        learning_rate: Adam's learning rate while learned alongside the policy (about a
            million updates at the paper's scale).
        lr_schedule: ``"linear"``: decayed to 0 over the run (simultaneous learning).
    """

    rank: int
    hidden_sizes: tuple[int, ...]
    dropout: tuple[float, ...]
    learning_rate: float
    lr_schedule: str


TABLE_II = DynamicsSettings(
    rank=15, hidden_sizes=(400, 300), dropout=(0.5, 0.5), learning_rate=1e-5, lr_schedule="linear"
)
"""Paper Table II."""
