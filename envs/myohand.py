"""The JoSE paper's MyoHand tasks on the raw 39-d muscle action, built on MyoSuite 3.0.0.

Each class subclasses the MyoSuite 3.0.0 env of its task and changes only what the paper
(appendix F-A) changes; everything else (model, observation, physics) is MyoSuite's:

| class | MyoSuite 3.0.0 id it builds on | changes |
|---|---|---|
| ``JoSEBaodingEnv`` | ``myoChallengeBaodingP1-v1`` | ``alive`` term, Lattice weights |
| ``JoSEDieReorientEnv`` | ``myoChallengeDieReorientP2-v0`` | Lattice goals, terms, weights |
| ``JoSEPenTwirlEnv`` | ``myoHandPenTwirlRandom-v0`` | none |
| ``JoSEKeyTurnEnv`` | ``myoHandKeyTurnRandom-v0`` | none |
| ``JoSEReorient8Env`` | ``myoHandReorient8-v0`` | ``reward_type="sparse"`` option |
| ``JoSEReorient100Env`` | ``myoHandReorient100-v0`` | ``reward_type="sparse"`` option |
| ``JoSEReorientIDEnv`` | ``myoHandReorientID-v0`` | ``reward_type="sparse"`` option |
| ``JoSEReorientOODEnv`` | ``myoHandReorientOOD-v0`` | ``reward_type="sparse"`` option |

Every env also guarantees ``info["solved"]`` is a Python ``bool`` after every ``step`` and
``reset`` (MyoSuite 3.0.0 returns ``int`` on PenTwirl and ``numpy.bool`` on the Reorient
family, and puts nothing in the reset info): it is the source of the fraction-solved metric.

All tasks share the action: ``Box(-1, 1, (39,), float32)``, one command per muscle in MuJoCo
actuator order ``ECRL, ECRB, ECU, FCR, FCU, PL, PT, PQ, FDS5, FDS4, FDS3, FDS2, FDP5, FDP4,
FDP3, FDP2, EDC5, EDC4, EDC3, EDC2, EDM, EIP, EPL, EPB, FPL, APL, OP, RI2, LU_RB2, UI_UB2,
RI3, LU_RB3, UI_UB3, RI4, LU_RB4, UI_UB4, RI5, LU_RB5, UI_UB5`` (with an ``_r`` suffix on the
Reorient family's model). MyoSuite maps a command ``a`` to the muscle excitation
``ctrl = 1 / (1 + exp(-5 (a - 0.5)))``, so excitations span about ``[0.0006, 0.92]``. In every
model the first 23 ``qpos`` / ``qvel`` entries are the 23 hand joints (``pro_sup, deviation,
flexion, cmc_abduction, cmc_flexion, mp_flexion, ip_flexion``, then ``mcpN_flexion,
mcpN_abduction, pmN_flexion, mdN_flexion`` for N = 2..5). ``env.unwrapped.model`` and
``env.unwrapped.data`` are the MuJoCo objects (``mj_model`` / ``mj_data`` are deprecated aliases).

The ids are registered by :func:`jose_gym.envs.registration.register_jose_envs`, whose entry
points name the classes here. Each task is defined in a module of its own
(:mod:`~jose_gym.envs.myohand_baoding`, :mod:`~jose_gym.envs.myohand_die_reorient`,
:mod:`~jose_gym.envs.myohand_pen_twirl`, :mod:`~jose_gym.envs.myohand_key_turn`, and the
Reorient family's :mod:`~jose_gym.envs.myohand_reorient`), on the helpers of
:mod:`~jose_gym.envs.myohand_common`; import them from here.

Example:
    >>> import gymnasium as gym
    >>> import jose_gym  # registers the ids
    >>> env = gym.make("JoSE-PenTwirl-Muscles-v0")
    >>> isinstance(env.unwrapped, JoSEPenTwirlEnv), env.action_space.shape
    (True, (39,))
    >>> env.close()
"""

from jose_gym.envs.myohand_baoding import BAODING_REWARD_WEIGHTS, JoSEBaodingEnv
from jose_gym.envs.myohand_common import _SolvedFlagMixin  # noqa: F401  (myohand_basic's)
from jose_gym.envs.myohand_die_reorient import DIE_REORIENT_REWARD_WEIGHTS, JoSEDieReorientEnv
from jose_gym.envs.myohand_key_turn import JoSEKeyTurnEnv
from jose_gym.envs.myohand_pen_twirl import (  # noqa: F401  (_PenTwirlMixin: myohand_fixed's)
    JoSEPenTwirlEnv,
    _PenTwirlMixin,
)
from jose_gym.envs.myohand_reorient import (
    REORIENT_REWARD_WEIGHTS,
    JoSEReorient8Env,
    JoSEReorient100Env,
    JoSEReorientIDEnv,
    JoSEReorientOODEnv,
)

__all__ = [
    "BAODING_REWARD_WEIGHTS",
    "DIE_REORIENT_REWARD_WEIGHTS",
    "REORIENT_REWARD_WEIGHTS",
    "JoSEBaodingEnv",
    "JoSEDieReorientEnv",
    "JoSEKeyTurnEnv",
    "JoSEPenTwirlEnv",
    "JoSEReorient8Env",
    "JoSEReorient100Env",
    "JoSEReorientIDEnv",
    "JoSEReorientOODEnv",
]
