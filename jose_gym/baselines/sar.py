"""SAR's synergies (paper, appendix F-C1): PCA, then ICA, of play-phase muscle activations.

SAR (synergistic action representation) takes the muscle activations of the best play-phase
episodes, extracts ``n_synergies`` components with PCA followed by FastICA (the ICAPCA of motor
neuroscience), and scales the synergy coordinates to ``[-1, 1]`` with a min-max scaler. The SAR
policy then outputs a synergy action ``w`` (``n_synergies``) and a direct muscle action ``a``,
blended as ``0.66 * decode(w) + 0.34 * a``.

Example:
    >>> import numpy as np
    >>> rng = np.random.default_rng(0)
    >>> acts = rng.laplace(size=(500, 3)) @ rng.normal(size=(3, 8))
    >>> sar = SARSynergies.fit(acts, n_synergies=3, seed=0)
    >>> sar.decode(np.zeros(3)).shape, sar.blend(np.zeros(3), np.zeros(8)).shape
    ((8,), (8,))
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.decomposition import PCA, FastICA
from sklearn.preprocessing import MinMaxScaler

__all__ = ["SYNERGY_WEIGHT", "SARSynergies", "top_episodes"]

SYNERGY_WEIGHT = 0.66
"""Weight of the synergy action in the SAR blend (the direct action gets ``1 - 0.66``)."""


def top_episodes(returns: np.ndarray, fraction: float = 0.2) -> np.ndarray:
    """Indices of the highest-return episodes (paper: the top 20 %), at least one.

    Example:
        >>> top_episodes(np.array([1.0, 5.0, 3.0, 4.0, 2.0]), 0.4).tolist()
        [1, 3]
    """
    if not 0 < fraction <= 1:
        raise ValueError(f"fraction must be in (0, 1], got {fraction}")
    count = max(1, round(fraction * len(returns)))
    return np.sort(np.argsort(returns)[::-1][:count])


@dataclass(frozen=True, eq=False)
class SARSynergies:
    """The fitted ICAPCA synergies and the scaler of their coordinates.

    Attributes:
        pca: Fitted ``sklearn`` PCA.
        ica: Fitted ``sklearn`` FastICA on the PCA scores.
        scaler: Min-max scaler of the ICA sources to ``[-1, 1]``.
    """

    pca: PCA
    ica: FastICA
    scaler: MinMaxScaler

    @classmethod
    def fit(cls, activations: np.ndarray, n_synergies: int = 20, seed: int = 0) -> SARSynergies:
        """Fit PCA(n) -> FastICA(n) -> MinMax([-1, 1]) to ``activations`` ``(N, muscles)``."""
        activations = np.asarray(activations, np.float64)
        if activations.ndim != 2 or not 1 <= n_synergies <= activations.shape[1]:
            raise ValueError(
                f"need activations (N, muscles) and 1 <= n_synergies <= muscles, got "
                f"{activations.shape} and {n_synergies}"
            )
        pca = PCA(n_components=n_synergies, random_state=seed).fit(activations)
        scores = pca.transform(activations)
        ica = FastICA(
            n_components=n_synergies, random_state=seed, whiten="unit-variance", max_iter=1000
        ).fit(scores)
        scaler = MinMaxScaler(feature_range=(-1, 1)).fit(ica.transform(scores))
        return cls(pca, ica, scaler)

    @property
    def n_synergies(self) -> int:
        """Number of synergies."""
        return int(self.pca.n_components_)

    def encode(self, activations: np.ndarray) -> np.ndarray:
        """Synergy coordinates in ``[-1, 1]`` (on the fitting data) of activations."""
        x = np.atleast_2d(np.asarray(activations, np.float64))
        out = self.scaler.transform(self.ica.transform(self.pca.transform(x)))
        return out if np.ndim(activations) > 1 else out[0]

    def decode(self, synergy_action: np.ndarray) -> np.ndarray:
        """Muscle activations of a synergy action ``(..., n_synergies)``."""
        w = np.atleast_2d(np.asarray(synergy_action, np.float64))
        out = self.pca.inverse_transform(
            self.ica.inverse_transform(self.scaler.inverse_transform(w))
        )
        return out if np.ndim(synergy_action) > 1 else out[0]

    def blend(self, synergy_action: np.ndarray, direct_action: np.ndarray) -> np.ndarray:
        """SAR's action: ``0.66 * decode(synergy_action) + 0.34 * direct_action``."""
        return SYNERGY_WEIGHT * self.decode(synergy_action) + (1 - SYNERGY_WEIGHT) * np.asarray(
            direct_action, np.float64
        )
