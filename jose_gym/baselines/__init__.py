"""The paper's baselines on the action side (appendix F-C): SAR and SD-SAR synergies.

SAR fits ICAPCA synergies (:class:`SARSynergies`) to play-phase muscle activations; SD-SAR
learns a state-dependent orthonormal decoder (:class:`SDSARSynergies`). Their action wrappers
(:class:`SARActionWrapper`, :class:`SDSARActionWrapper`) give an env the action
``[synergy action, direct muscle action]`` blended 0.66 / 0.34, on which plain SAC trains;
``jose train --algo sar|sdsar`` (:mod:`jose_gym.training`) fits them on a play phase and does so.
"""

from jose_gym.baselines.sar import SYNERGY_WEIGHT, SARSynergies, top_episodes
from jose_gym.baselines.sdsar import (
    StateDependentDecoder,
    fit_state_dependent_decoder,
    modified_gram_schmidt,
    reconstruction_loss,
)
from jose_gym.baselines.sdsar_synergies import SDSARSynergies
from jose_gym.baselines.synergy_wrappers import (
    SARActionWrapper,
    SDSARActionWrapper,
    load_synergies,
    save_synergies,
)

__all__ = [
    "SYNERGY_WEIGHT",
    "SARActionWrapper",
    "SARSynergies",
    "SDSARActionWrapper",
    "SDSARSynergies",
    "StateDependentDecoder",
    "fit_state_dependent_decoder",
    "load_synergies",
    "modified_gram_schmidt",
    "reconstruction_loss",
    "save_synergies",
    "top_episodes",
]
