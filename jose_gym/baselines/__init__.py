"""The baselines on the action side: SAR and SD-SAR synergies (appendix F-C), a static subspace.

SAR fits ICAPCA synergies (:class:`SARSynergies`) to play-phase muscle activations; SD-SAR
learns a state-dependent orthonormal decoder (:class:`SDSARSynergies`). Their action wrappers
(:class:`SARActionWrapper`, :class:`SDSARActionWrapper`) give an env the action
``[synergy action, direct muscle action]`` blended 0.66 / 0.34, on which plain SAC trains;
``jose train --algo sar|sdsar`` (:mod:`jose_gym.experiments`) fits them on a play phase and does so.
:func:`save_synergies` / :func:`load_synergies` store them as arrays and JSON, without pickle.
:class:`StaticSubspaceActionWrapper` sends a latent through one fixed subspace by the JoSE
wrapper's own map (the control for "does the manifold's state dependence help?").
:class:`LatticeSACPolicy` is Lattice-SAC (:mod:`jose_gym.baselines.lattice`): SAC whose noise
perturbs the actor's last hidden layer as well as its action, with matrices drawn gSDE-style
every few steps (``jose train --algo lattice``).
"""

from jose_gym.baselines.lattice import (
    LATTICE_POLICY_DEFAULTS,
    LATTICE_SDE_SAMPLE_FREQ,
    LatticeActor,
    LatticeNoiseDistribution,
    LatticeSACPolicy,
)
from jose_gym.baselines.sar import SYNERGY_WEIGHT, SARSynergies, top_episodes
from jose_gym.baselines.sdsar import (
    StateDependentDecoder,
    fit_state_dependent_decoder,
    modified_gram_schmidt,
    reconstruction_loss,
)
from jose_gym.baselines.sdsar_synergies import SDSARSynergies
from jose_gym.baselines.static_subspace import (
    StaticSubspaceActionWrapper,
    mean_subspace_basis,
    pca_basis,
)
from jose_gym.baselines.synergy_wrappers import (
    SYNERGIES_FORMAT,
    SYNERGIES_FORMAT_VERSION,
    SYNERGY_KINDS,
    LegacySynergiesError,
    SARActionWrapper,
    SDSARActionWrapper,
    SynergiesFileError,
    convert_legacy_synergies,
    load_synergies,
    save_synergies,
)

__all__ = [
    "LATTICE_POLICY_DEFAULTS",
    "LATTICE_SDE_SAMPLE_FREQ",
    "SYNERGIES_FORMAT",
    "SYNERGIES_FORMAT_VERSION",
    "SYNERGY_KINDS",
    "SYNERGY_WEIGHT",
    "LatticeActor",
    "LatticeNoiseDistribution",
    "LatticeSACPolicy",
    "LegacySynergiesError",
    "SARActionWrapper",
    "SARSynergies",
    "SDSARActionWrapper",
    "SDSARSynergies",
    "StateDependentDecoder",
    "StaticSubspaceActionWrapper",
    "SynergiesFileError",
    "convert_legacy_synergies",
    "fit_state_dependent_decoder",
    "load_synergies",
    "mean_subspace_basis",
    "modified_gram_schmidt",
    "pca_basis",
    "reconstruction_loss",
    "save_synergies",
    "top_episodes",
]
