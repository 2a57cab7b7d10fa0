"""MC dropout masks from random bits (``mask_sampler="bits"``, JoSEPi's ``dropout_masks``).

Opt-in, not bitwise: the same Bernoulli masks in distribution, from another random stream.
The tests check the distribution (values, keep rate within binomial error, independence of
units), the refusal of rates no 8 bits can draw, and that JoSEPi carries the setting to its
model and through save and load.
"""

from __future__ import annotations

import math

import pytest
import torch

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.agents import JoSEPi
from jose_gym.dynamics import ControlAffineDynamics
from jose_gym.dynamics.network import _bit_mask, _mask_bits

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.mark.parametrize(("p", "bits"), [(0.0, 0), (0.5, 1), (0.25, 2), (0.75, 2), (0.0625, 4)])
def test_the_fewest_bits_that_draw_the_rate_exactly(p, bits):
    assert _mask_bits(p) == bits


@pytest.mark.parametrize("p", [0.5, 0.25, 0.0625, 3 / 256])
def test_bit_masks_are_bernoulli_with_the_rate(p):
    torch.manual_seed(0)
    mask = _bit_mask(400, 512, p, torch.empty(0))
    assert mask.shape == (400, 512) and mask.dtype == torch.float32
    assert set(mask.unique().tolist()) <= {0.0, torch.ones(()).div_(1.0 - p).item()}
    kept = (mask > 0).double()
    n = kept.numel()
    assert abs(float(kept.mean()) - (1 - p)) < 5 * math.sqrt(p * (1 - p) / n)
    # neighbouring units come from neighbouring bits of one draw: uncorrelated all the same
    pairs = kept.view(-1)[: n - n % 2].view(-1, 2)
    correlation = torch.corrcoef(pairs.T)[0, 1]
    assert abs(float(correlation)) < 5 / math.sqrt(n / 2)


def test_bits_refuse_rates_eight_bits_cannot_draw():
    with pytest.raises(ValueError, match="multiples of 1/256"):
        ControlAffineDynamics(
            4, 3, 5, rank=2, hidden_sizes=(8,), dropout=(0.1,), mask_sampler="bits"
        )
    with pytest.raises(ValueError, match="mask_sampler must be one of"):
        ControlAffineDynamics(
            4, 3, 5, rank=2, hidden_sizes=(8,), dropout=(0.5,), mask_sampler="bernoulli"
        )


def test_bit_masks_drive_the_model_and_sample_params():
    torch.manual_seed(0)
    model = ControlAffineDynamics(
        4, 3, 5, rank=2, hidden_sizes=(16, 8), dropout=(0.5, 0.0), mask_sampler="bits"
    )
    assert "mask_sampler" not in model.config  # a sampling choice, not the architecture
    masks = model.draw_masks(6)
    assert masks[1] is None and masks[0].shape == (6, 16)
    states = torch.randn(6, 4)
    assert not torch.equal(model.precoder(states, stochastic=True), model.precoder(states))
    assert model.sample_params(states, 3).drift.shape == (3, 6, 3)


def test_josepi_carries_dropout_masks_to_its_model_and_through_save_and_load(
    tmp_path, finger_josepi
):
    agent = finger_josepi(dropout_masks="bits")
    env = agent.get_env()
    assert agent.policy.dynamics.mask_sampler == "bits"
    agent.learn(80)
    assert agent.dynamics_updates > 0
    agent.save(tmp_path / "agent.zip")
    loaded = JoSEPi.load(tmp_path / "agent.zip", env=env)
    assert loaded.policy.dynamics.mask_sampler == "bits"
    default = JoSEPi(env, rank=2, seed=0, policy_kwargs={"net_arch": [32, 32]})
    assert default.policy.dynamics.mask_sampler == "uniform"
