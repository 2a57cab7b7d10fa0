"""benchmarks/thompson_spread.py: the distances it reports, against known geometry."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(scope="module")
def spread_module(benchmark_script):
    return benchmark_script("thompson_spread")


def test_orthogonal_lines_are_as_far_apart_as_spans_get(spread_module):
    a = torch.tensor([[[1.0], [0.0]]], dtype=torch.float64)
    b = torch.tensor([[[0.0], [2.0]]], dtype=torch.float64)
    found = spread_module.distances(a, b)
    assert found["span"] == pytest.approx(1.0)
    assert found["basis"] == pytest.approx(5**0.5 / 2)  # ||(1, -2)|| / ||(0, 2)||
    same = spread_module.distances(b * 3, b)  # the same span, a longer basis
    assert same["span"] == pytest.approx(0.0, abs=1e-7) and same["basis"] == pytest.approx(2.0)


class _Model:
    """theta(s) = a rotation of a fixed basis by the state's angle; draws add a small turn."""

    def __init__(self, jitter: float) -> None:
        self.jitter = jitter

    def precoder(self, states, stochastic=False):
        angle = states[:, 0] + (self.jitter * torch.randn(len(states)) if stochastic else 0.0)
        return torch.stack([torch.cos(angle), torch.sin(angle), torch.zeros_like(angle)], -1)[
            ..., None
        ]


def test_draws_without_noise_do_not_move_the_precoder_and_noise_does(spread_module):
    states = torch.linspace(0.0, 1.5, 64, dtype=torch.float64)[:, None]
    static = torch.tensor([[1.0], [0.0], [0.0]], dtype=torch.float64)
    exact = spread_module.spread(_Model(0.0), states, static, draws=3, seed=0)
    assert exact["draw"]["span"] == pytest.approx(0.0, abs=1e-7)
    assert exact["draw_pair"]["basis"] == pytest.approx(0.0)
    noisy = spread_module.spread(_Model(0.3), states, static, draws=3, seed=0)
    assert 0.1 < noisy["draw"]["span"] < noisy["draw_pair"]["span"] + 0.1
    # the static basis is theta at angle 0: its distance grows with the mean angle
    assert exact["static"]["span"] == pytest.approx(
        float(torch.sin(states[:, 0]).abs().mean()), rel=1e-6
    )
    assert exact["state"]["span"] > 0.2  # other states turn the line by up to 1.5 rad
