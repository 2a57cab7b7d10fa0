"""What the MyoHand task modules share: MyoSuite's model paths, reward weights, ``solved``.

The task classes (:mod:`jose_gym.envs.myohand` lists them) import these helpers; none of them
is public API. They check the reward weights a Lattice task takes (``_checked_weights``),
split off the weights MyoSuite applies itself (``_myosuite_weighted_keys``), recompute the
reward from its terms (``_weighted_sum``), and make ``info["solved"]`` a Python ``bool`` after
every ``step`` and ``reset`` (``_SolvedFlagMixin``).
"""

from __future__ import annotations

from collections.abc import Mapping
from importlib.resources import files
from typing import Any

import numpy as np

from jose_gym.envs.keywords import StrictKeywordsMixin

__all__: list[str] = []

# Terms the Lattice tasks add to MyoSuite's reward dicts (MyoSuite cannot weight them itself).
_ADDED_TERMS = frozenset({"alive", "pos_dist_diff", "rot_dist_diff"})


def _myosuite_hand_asset(filename: str) -> str:
    """Path of a MyoSuite 3.0 hand task model (the file MyoSuite's own registration uses)."""
    return str(files("myosuite.envs.myo") / "assets" / "hand" / filename)


def _checked_weights(
    weights: Mapping[str, float], available: frozenset[str], owner: str
) -> dict[str, float]:
    """Validate reward weights against the terms a task computes.

    Args:
        weights: Weight per reward term.
        available: Names of the terms the task computes.
        owner: Class name for the error message.

    Returns:
        A plain ``dict`` of float weights.

    Raises:
        TypeError: If ``weights`` is not a mapping or a weight is not a real number.
        ValueError: If a key names no reward term of the task.
    """
    if not isinstance(weights, Mapping):
        raise TypeError(
            f"{owner}: reward_weights must be a mapping {{term: weight}}, "
            f"got {type(weights).__name__}"
        )
    unknown = sorted(set(weights) - available)
    if unknown:
        raise ValueError(
            f"{owner}: reward_weights names unknown reward terms {unknown}; "
            f"use a subset of {sorted(available)}"
        )
    checked = {}
    for key, weight in weights.items():
        if isinstance(weight, bool) or not isinstance(weight, (int, float, np.floating)):
            raise TypeError(
                f"{owner}: reward weight of {key!r} must be a real number, "
                f"got {type(weight).__name__}"
            )
        checked[key] = float(weight)
    return checked


def _myosuite_weighted_keys(weights: Mapping[str, float]) -> dict[str, float]:
    """The weights of MyoSuite's own terms, its ``weighted_reward_keys`` (added terms left out).

    MyoSuite weights only the terms it computes; the Lattice tasks recompute the reward from
    all of ``weights`` (``_weighted_sum``).
    """
    return {key: weight for key, weight in weights.items() if key not in _ADDED_TERMS}


def _weighted_sum(terms: Mapping[str, Any], weights: Mapping[str, float]) -> float:
    """``sum_k weights[k] * terms[k]`` as a float (bool terms count as 0 / 1)."""
    return float(sum(w * float(np.asarray(terms[k]).item()) for k, w in weights.items()))


class _SolvedFlagMixin(StrictKeywordsMixin):
    """Make ``solved`` a Python ``bool`` in the reward dict and put it in the reset info too."""

    def get_reward_dict(self, obs_dict: dict[str, np.ndarray]) -> dict[str, Any]:
        rwd_dict = super().get_reward_dict(obs_dict)
        rwd_dict["solved"] = bool(np.asarray(rwd_dict["solved"]).item())
        return rwd_dict

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = super().reset(seed=seed, options=options)
        reset_rwd = self.get_reward_dict(self.get_obs_dict(self._accessor))
        info["solved"] = reset_rwd["solved"]
        return obs, info
