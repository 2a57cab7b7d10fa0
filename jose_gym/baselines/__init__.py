"""The paper's baselines on the manifold side (appendix F-C): SAR's ICAPCA synergies and
SD-SAR's state-dependent decoder.

The agents that use them (SAC, SAR, SD-SAR, JoSEPi) and the ``jose train`` workflow are the
subject of a later issue; this package holds their building blocks, tested on their own.
"""

from jose_gym.baselines.sar import SYNERGY_WEIGHT, SARSynergies, top_episodes
from jose_gym.baselines.sdsar import (
    StateDependentDecoder,
    fit_state_dependent_decoder,
    modified_gram_schmidt,
    reconstruction_loss,
)

__all__ = [
    "SYNERGY_WEIGHT",
    "SARSynergies",
    "StateDependentDecoder",
    "fit_state_dependent_decoder",
    "modified_gram_schmidt",
    "reconstruction_loss",
    "top_episodes",
]
