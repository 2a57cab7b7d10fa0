"""A MyoSuite basic hand task where learning shows within a 2-core CPU budget.

The paper's tasks show no solved step for SAC within the 10-20k env steps a 2-core machine
affords (``benchmarks/RESULTS.md``); MyoSuite's ``myoHandReachRandom-v0`` does show learning
there (its return rises between 10k and 20k steps), so jose_gym registers it as ``HandReach``
for learning comparisons at small scale. The env is MyoSuite's, unchanged apart from a Python-bool
``info["solved"]``.
"""

from __future__ import annotations

from typing import Any

from gymnasium.utils import EzPickle
from myosuite.envs.myo.tasks.basic.arm.reach import ReachEnvV0

from jose_gym.envs.myohand import _SolvedFlagMixin

__all__ = [
    "HAND_REACH_FIXED_TARGETS",
    "HAND_REACH_RANGES",
    "JoSEHandReachEnv",
    "JoSEHandReachFixedEnv",
]

HAND_REACH_RANGES: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "THtip_r": ((-0.185, -0.577, 1.455), (-0.125, -0.517, 1.535)),
    "IFtip_r": ((-0.191, -0.567, 1.445), (-0.111, -0.527, 1.465)),
    "MFtip_r": ((-0.186, -0.567, 1.437), (-0.106, -0.527, 1.457)),
    "RFtip_r": ((-0.188, -0.563, 1.435), (-0.108, -0.523, 1.455)),
    "LFtip_r": ((-0.188, -0.548, 1.424), (-0.108, -0.508, 1.444)),
}
"""Fingertip target boxes (low, high) of ``myoHandReachRandom-v0`` in MyoSuite 3.0.0 (m, world)."""

HAND_REACH_FIXED_TARGETS: dict[str, tuple[float, float, float]] = {
    "THtip_r": (-0.165, -0.537, 1.495),
    "IFtip_r": (-0.151, -0.547, 1.455),
    "MFtip_r": (-0.146, -0.547, 1.447),
    "RFtip_r": (-0.148, -0.543, 1.445),
    "LFtip_r": (-0.148, -0.528, 1.434),
}
"""Fingertip targets of ``myoHandReachFixed-v0`` in MyoSuite 3.0.0 (m, world): one point each."""


class JoSEHandReachEnv(_SolvedFlagMixin, ReachEnvV0):
    """HandReach: move the five fingertips to random targets (``myoHandReachRandom-v0``).

    ## Description

    MyoSuite 3.0.0 ``ReachEnvV0`` with the settings of ``myoHandReachRandom-v0``: the 39-muscle
    MyoHand must bring each fingertip to a target drawn per episode in a box around a
    half-closed hand pose. One step is 10 MuJoCo steps of 2 ms; 100 steps per episode.

    ## Spaces

    Action: ``Box(-1, 1, (39,))`` muscle commands (MyoSuite applies ``sigmoid(5 (a - 0.5))``).
    Observation: ``Box(-inf, inf, (115,))``: ``qpos`` (23), ``qvel`` x step length (23),
    fingertip positions (15), reach errors (15), muscle activations (39).

    ## Rewards and success

    MyoSuite's ``reach`` (minus the summed fingertip distance), ``bonus`` and ``penalty``
    (far from the targets: ``far_th`` 0.075 m) with weights 1, 4, 50. ``info["solved"]`` is
    ``True`` when every fingertip is within MyoSuite's 0.0125 m·(number of tips) of its target.

    Args:
        model_recipe: MyoSuite model recipe (``"hand_pose"``, the model of the base id).
        target_reach_range: Target boxes per fingertip site.
        far_th: Distance beyond which the episode terminates with the penalty.
        seed: Seed of the env's random generator.
        **kwargs: Further ``ReachEnvV0`` arguments.

    Example:
        >>> env = JoSEHandReachEnv()
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape, type(info["solved"]).__name__
        ((115,), 'bool')
    """

    def __init__(
        self,
        *,
        model_recipe: str = "hand_pose",
        target_reach_range: dict[str, Any] | None = None,
        far_th: float = 0.075,
        seed: int | None = None,
        **kwargs: Any,
    ) -> None:
        ranges = HAND_REACH_RANGES if target_reach_range is None else target_reach_range
        super().__init__(
            seed=seed,
            model_recipe=model_recipe,
            target_reach_range=ranges,
            far_th=far_th,
            normalize_act=True,
            **kwargs,
        )
        EzPickle.__init__(
            self,
            model_recipe=model_recipe,
            target_reach_range=target_reach_range,
            far_th=far_th,
            seed=seed,
            **kwargs,
        )


class JoSEHandReachFixedEnv(JoSEHandReachEnv):
    """HandReachFixed: the five fingertips to fixed targets (``myoHandReachFixed-v0``).

    As :class:`JoSEHandReachEnv` with MyoSuite 3.0.0's ``myoHandReachFixed-v0`` settings: every
    episode has the same targets (:data:`HAND_REACH_FIXED_TARGETS`) and terminates with the
    penalty beyond ``far_th`` 0.044 m. It is the task where SAC on the JoSE latent action
    beats the raw muscles within 25k env steps on a 2-core CPU (``benchmarks/RESULTS.md``,
    "The learning proof at CPU scale"); the body, and so the shipped manifold, is HandReach's.

    Args:
        far_th: Distance beyond which the episode terminates with the penalty.
        **kwargs: Further :class:`JoSEHandReachEnv` arguments.

    Example:
        >>> env = JoSEHandReachFixedEnv()
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape
        (115,)
    """

    def __init__(self, *, far_th: float = 0.044, **kwargs: Any) -> None:
        targets = {site: (point, point) for site, point in HAND_REACH_FIXED_TARGETS.items()}
        kwargs.setdefault("target_reach_range", targets)
        super().__init__(far_th=far_th, **kwargs)
