"""Environments shipped with jose_gym, importable as ``jose_gym.envs``.

Importing registers the JoSE ids with Gymnasium (see :mod:`jose_gym.envs.registration`):
``JoSE-<task>-v0`` on the latent manifold action and ``JoSE-<task>-Muscles-v0`` on the raw
muscle action, for the paper's MyoHand tasks, jose_gym's own ``MuscleFinger``, MyoSuite's
``HandReach`` (a task that shows learning on a small CPU budget), its fixed-start manipulation
tasks (:mod:`jose_gym.envs.myohand_fixed`), KeyTurnFixed after a tendon transfer
(``ReafKeyTurnFixed``) and, where gymnasium-robotics is installed, its Adroit hand tasks on
their position actuators (:mod:`jose_gym.envs.adroit`).
"""

from jose_gym.envs.registration import (
    CONDITION_TASKS,
    CUSTOM_TASKS,
    FIXED_MANIPULATION_TASKS,
    MYOHAND_TASKS,
    SMALL_BUDGET_TASKS,
    latent_env_id,
    raw_env_id,
    register_jose_envs,
)

__all__ = [
    "CONDITION_TASKS",
    "CUSTOM_TASKS",
    "FIXED_MANIPULATION_TASKS",
    "MYOHAND_TASKS",
    "SMALL_BUDGET_TASKS",
    "latent_env_id",
    "raw_env_id",
    "register_jose_envs",
]

register_jose_envs()
