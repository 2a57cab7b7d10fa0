"""Latent actions on the manifold to inner env actions, and to the model's unit coordinates.

The dynamics model and the precoder work in *unit* action coordinates: the layout's actuator
commands rescaled from the inner action bounds to ``[-1, 1]`` (for MyoSuite, whose actions are
already in ``[-1, 1]``, the two coincide). A latent ``z`` in ``[-1, 1]^k`` maps to

``u = tanh(latent_scale * theta(s) z)``  (unit action, the squashed map JoSEPi uses),

and ``u`` to the inner action by the affine map of the bounds. ``latent_scale`` defaults to
``sqrt(3 m / k)``: for ``z`` uniform in the box and unit-norm precoder columns, the
pre-activations then have unit root-mean-square, so the manifold reaches strong but not
saturated muscle patterns. Actuators outside the layout are held at the middle of their bounds.

Example:
    >>> import numpy as np
    >>> amap = LatentActionMap(np.zeros(3), np.ones(3), actuator_ids=[0, 1, 2], latent_dim=1)
    >>> theta = np.array([[1.0], [0.0], [-1.0]], dtype=np.float32)
    >>> inner, unit = amap.to_inner(np.zeros(1, np.float32), theta)
    >>> inner.tolist()
    [0.5, 0.5, 0.5]
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["LatentActionMap", "box_action", "default_latent_scale"]


def box_action(
    action: object,
    shape: tuple[int, ...],
    *,
    what: str = "the action",
    layout: str = "",
    integers: bool = True,
) -> np.ndarray:
    """Validate an action for a ``[-1, 1]`` Box; returns it clipped to the box, in float64.

    Entries outside the box are clipped, before any cast (a float64 ``1e300`` is a saturated
    command, not an infinite one), as Gymnasium's ``ClipAction`` and Stable-Baselines3 treat
    Box bounds; the JoSE wrappers and the synergy baselines all validate this way.

    Args:
        action: The action.
        shape: Its expected shape.
        what: What the action is, for the messages (e.g. ``"the latent action"``).
        layout: What its entries are, after the shape in the message (e.g. ``"(the manifold
            rank 15)"``).
        integers: Accept integer arrays too (else floats only).

    Raises:
        TypeError: If it is not a real array.
        ValueError: On a wrong shape or a NaN/inf entry.

    Example:
        >>> box_action([2.0, -0.5], (2,)).tolist()
        [1.0, -0.5]
    """
    x = np.asarray(action)
    # dtype kinds: "f" is np.floating, "i" and "u" np.integer (bool is "b"); read per step,
    # where np.issubdtype took a third of the wrappers' own time
    if not (x.dtype.kind == "f" or (integers and x.dtype.kind in "iu")):
        kind = "real" if integers else "float"
        raise TypeError(f"{what} must be a {kind} array of shape {shape}, got dtype {x.dtype}")
    if x.shape != shape:
        described = f"{shape} {layout}" if layout else f"{shape}"
        raise ValueError(f"{what} must have shape {described}, got {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError(f"{what} has NaN or inf entries: {x}")
    return np.clip(x.astype(np.float64), -1.0, 1.0)


def default_latent_scale(action_dim: int, latent_dim: int) -> float:
    """The gain ``sqrt(3 m / k)`` that ``latent_scale=None`` stands for (module docs).

    Example:
        >>> default_latent_scale(39, 15) == (3 * 39 / 15) ** 0.5
        True
    """
    return math.sqrt(3.0 * action_dim / latent_dim)


class LatentActionMap:
    """The affine and squashing maps between latent, unit and inner actions.

    Args:
        low: Lower bounds of the inner action space.
        high: Upper bounds of the inner action space.
        actuator_ids: Indices of the inner action that the manifold drives (the layout's).
        latent_dim: Size ``k`` of the latent action.
        latent_scale: Gain before the ``tanh``; ``None`` gives ``sqrt(3 m / k)``.
        dtype: Dtype of the inner actions returned.
    """

    def __init__(
        self,
        low: np.ndarray,
        high: np.ndarray,
        *,
        actuator_ids: Sequence[int],
        latent_dim: int,
        latent_scale: float | None = None,
        dtype: np.dtype | type = np.float32,
    ) -> None:
        low, high = np.asarray(low, np.float64), np.asarray(high, np.float64)
        if not (np.isfinite(low).all() and np.isfinite(high).all() and (high > low).all()):
            raise ValueError(
                "the inner action space needs finite bounds with high > low; a JoSE manifold "
                "is squashed into the bounds of the actuators"
            )
        self.actuator_ids = np.asarray(actuator_ids, dtype=np.int64)
        self.action_dim = int(self.actuator_ids.size)
        self.latent_dim = int(latent_dim)
        if latent_scale is None:
            latent_scale = default_latent_scale(self.action_dim, self.latent_dim)
        if not latent_scale > 0:
            raise ValueError(f"latent_scale must be positive, got {latent_scale}")
        self.latent_scale = float(latent_scale)
        self.dtype = np.dtype(dtype)
        self._centre = (low + high) / 2.0
        self._half = (high - low) / 2.0
        self._idle = self._centre.astype(self.dtype)
        self._drives_all = np.array_equal(self.actuator_ids, np.arange(low.size))
        self._centre_cast = self._centre.astype(np.float32)
        self._half_cast = self._half.astype(np.float32)

    def to_inner(self, latent: np.ndarray, precoder: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Map latents ``(..., k)`` through precoders ``(..., m, k)``.

        Returns:
            ``(inner, unit)``: the inner actions ``(..., inner_dim)`` in the inner dtype, and
            the unit actions ``(..., m)`` of the layout's actuators (float32, model units).
        """
        if latent.ndim == 1:
            pre = precoder @ latent
        else:
            pre = (precoder @ latent[..., None])[..., 0]
        pre *= np.float32(self.latent_scale)
        unit = np.tanh(pre, dtype=np.float32)
        if self._drives_all:
            inner = self._centre_cast + self._half_cast * unit
            return inner.astype(self.dtype, copy=False), unit
        inner = np.broadcast_to(self._idle, (*unit.shape[:-1], self._idle.size)).copy()
        ids = self.actuator_ids
        inner[..., ids] = (self._centre[ids] + self._half[ids] * unit).astype(self.dtype)
        return inner, unit
