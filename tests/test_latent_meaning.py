"""``benchmarks/latent_meaning.py``: the joint-meaning figures and the joint-aligned rotation,
against direct definitions and a brute-force search over rotations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import special_ortho_group


@pytest.fixture(scope="module")
def script(benchmark_script):
    return benchmark_script("latent_meaning")


def test_one_map_at_every_state_keeps_its_meaning_and_a_flipped_latent_does_not(script):
    rng = np.random.default_rng(0)
    same = np.repeat(rng.normal(size=(1, 5, 3)), 4, 0)
    figures = script.meaning(same)
    assert figures["cosine"][0] == pytest.approx(1.0) and figures["change"][0] == pytest.approx(0)
    flipped = same.copy()
    flipped[1::2, :, 0] *= -1  # latent 0 pushes the other way at every second state
    # 6 pairs, 4 of them across a flip: latent 0's cosine is -1 there, the others' stay 1
    assert script.meaning(flipped)["cosine"][0] == pytest.approx((2 * 1 + 4 * (1 / 3)) / 6)


def test_meaning_is_the_mean_over_state_pairs_of_the_per_latent_cosine(script):
    effects = np.random.default_rng(1).normal(size=(4, 6, 2))
    cosines, changes = [], []
    for a in range(4):
        for b in range(a + 1, 4):
            x, y = effects[a], effects[b]
            cos = [
                x[:, j] @ y[:, j] / np.linalg.norm(x[:, j]) / np.linalg.norm(y[:, j])
                for j in (0, 1)
            ]
            cosines.append(np.mean(cos))
            changes.append(np.linalg.norm(x - y) / (0.5 * (np.linalg.norm(x) + np.linalg.norm(y))))
    figures = script.meaning(effects)
    assert figures["cosine"][0] == pytest.approx(np.mean(cosines))
    assert figures["change"][0] == pytest.approx(np.mean(changes))


def test_the_joint_aligned_basis_keeps_the_span_and_beats_every_tried_rotation(script):
    rng = np.random.default_rng(2)
    m, n, k = 7, 5, 3
    spans = np.linalg.qr(rng.normal(size=(2, m, k)))[0]
    gains = rng.normal(size=(2, n, m))
    reference = rng.normal(size=(n, k))
    turned = script.joint_aligned(spans, gains, reference)
    for s in range(2):
        assert np.allclose(turned[s].T @ turned[s], np.eye(k), atol=1e-10)  # orthonormal
        projector = spans[s] @ spans[s].T
        assert np.allclose(projector @ turned[s], turned[s], atol=1e-10)  # the same span
        best = np.linalg.norm(gains[s] @ turned[s] - reference)
        tried = [
            np.linalg.norm(gains[s] @ spans[s] @ rotation - reference)
            for rotation in special_ortho_group.rvs(k, size=2000, random_state=3)
        ]
        assert best <= min(tried) + 1e-9
