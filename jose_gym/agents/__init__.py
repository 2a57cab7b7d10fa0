"""Agents that learn on muscle-driven bodies: JoSEPi and what it needs from the env.

:class:`JoSEPi` is Stable-Baselines3's SAC with a policy on the JoSE manifold
(:class:`JoSEPiPolicy`, :class:`ManifoldActor`); :class:`PhysicsStateObservation` gives it the
physics state and joint velocities through the observation, and
:class:`ObservationKeyExtractor` keeps them out of the networks' input. Its manifold is a
:class:`jose_gym.manifold.ManifoldConfig`, as for the wrappers (:data:`JOSEPI_MANIFOLD`, the
paper's, by default).
"""

from jose_gym.agents.josepi import JoSEPi
from jose_gym.agents.josepi_config import FROM_MANIFOLD, JOSEPI_MANIFOLD, josepi_manifold
from jose_gym.agents.josepi_policy import JoSEPiPolicy
from jose_gym.agents.manifold_actor import ManifoldActor
from jose_gym.agents.observation import (
    OBSERVATION_KEY,
    STATE_KEY,
    VELOCITY_KEY,
    ObservationKeyExtractor,
    PhysicsStateObservation,
)

__all__ = [
    "FROM_MANIFOLD",
    "JOSEPI_MANIFOLD",
    "OBSERVATION_KEY",
    "STATE_KEY",
    "VELOCITY_KEY",
    "JoSEPi",
    "JoSEPiPolicy",
    "ManifoldActor",
    "ObservationKeyExtractor",
    "PhysicsStateObservation",
    "josepi_manifold",
]
