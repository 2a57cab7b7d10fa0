"""The manifold JoSEPi acts on: its default and the check of the settings JoSEPi can honour.

JoSEPi reads its manifold as the wrappers do, from a :class:`jose_gym.manifold.ManifoldConfig`:
:data:`JOSEPI_MANIFOLD` is its default, the paper's, and
:func:`~jose_gym.agents.josepi_manifold` applies JoSEPi's keywords to a config
(:data:`~jose_gym.agents.FROM_MANIFOLD` marks a keyword left to it) and refuses what an agent
that trains its model on SAC's replay buffer cannot do. Import them from :mod:`jose_gym.agents`.
"""

from __future__ import annotations

from typing import Any

from jose_gym.dynamics import TABLE_II
from jose_gym.manifold import ManifoldConfig

__all__ = ["FROM_MANIFOLD", "JOSEPI_MANIFOLD", "josepi_manifold"]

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
