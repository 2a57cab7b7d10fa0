"""Is a manifold right on the simulator? The physics check of a JoSE manifold, on any body.

:func:`check_manifold` takes an env and the manifold a :class:`~jose_gym.JoSEActionWrapper`
acts on, visits held-out states of the raw env, measures the simulator's own input matrix at
each and returns a :class:`PhysicsCheck`: distance of the manifold to the per-state oracle,
energy of the input matrix it keeps and reach through the wrapper's map, beside the best
static subspace, a random one and the manifold frozen at another state (``.markdown()``,
``.to_json()``, ``.plot(path)``). ``jose check`` runs it from the shell
(:mod:`jose_gym.cli.check`); ``benchmarks/manifold_physics.py`` uses the same measures for its
experiment matrix on the MyoHand bodies.

| module | what it holds |
|---|---|
| :mod:`~jose_gym.check.measures` | the per-state reference, distance, energy and reach |
| :mod:`~jose_gym.check.states` | states of pink-noise (or policy) rollouts, recorded and restored |
| :mod:`~jose_gym.check.physics_check` | :func:`check_manifold` and :class:`PhysicsCheck` |

Example:
    >>> import gymnasium as gym, jose_gym
    >>> check = check_manifold(
    ...     gym.make("JoSE-MuscleFinger-v0", pretrained=True),
    ...     states=3, ls_samples=16, reach_samples=16,
    ... )
    >>> check.rank, sorted(check.summary()) == sorted(ROWS)
    (3, True)
"""

from jose_gym.check.physics_check import REACHED, ROWS, PhysicsCheck, check_manifold
from jose_gym.check.states import (
    VisitedStates,
    restore_state,
    visit_policy_states,
    visit_states,
)

__all__ = [
    "REACHED",
    "ROWS",
    "PhysicsCheck",
    "VisitedStates",
    "check_manifold",
    "restore_state",
    "visit_policy_states",
    "visit_states",
]
