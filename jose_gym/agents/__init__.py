"""Agents that learn on muscle-driven bodies: JoSEPi and what it needs from the env.

:class:`JoSEPi` is Stable-Baselines3's SAC with a policy on the JoSE manifold
(:class:`JoSEPiPolicy`, :class:`ManifoldActor`); :class:`PhysicsStateObservation` gives it the
physics state and joint velocities through the observation, and
:class:`ObservationKeyExtractor` keeps them out of the networks' input.
"""

from jose_gym.agents.josepi import JoSEPi, JoSEPiPolicy, ManifoldActor
from jose_gym.agents.observation import (
    OBSERVATION_KEY,
    STATE_KEY,
    VELOCITY_KEY,
    ObservationKeyExtractor,
    PhysicsStateObservation,
)

__all__ = [
    "OBSERVATION_KEY",
    "STATE_KEY",
    "VELOCITY_KEY",
    "JoSEPi",
    "JoSEPiPolicy",
    "ManifoldActor",
    "ObservationKeyExtractor",
    "PhysicsStateObservation",
]
