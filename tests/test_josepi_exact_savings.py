"""The exact savings of issue 20 §4 give the values of the code they replace, bitwise.

Each saving is checked against a reference written the way the code was before it (the
reference is the old computation, spelled out here): the dropout masks drawn in one call per
pass against one call per layer, the head split by ``torch.split`` against slices (values and
gradients), and the guard's float64 precoders reused by the log-density against the
log-density's own cast.
"""

from __future__ import annotations

import pytest
import torch
from torch.nn import functional as F

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.dynamics import ControlAffineDynamics, DynamicsParams, gaussian_nll

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def model(rank: int | None = 3, dropout=(0.5, 0.3)) -> ControlAffineDynamics:
    torch.manual_seed(0)
    net = ControlAffineDynamics(7, 6, 10, rank=rank, hidden_sizes=(32, 24), dropout=dropout)
    net.update_normalizer(torch.randn(100, 7, dtype=torch.float64))
    return net


def per_layer_masks(net: ControlAffineDynamics, passes: int, rows: int) -> list[torch.Tensor]:
    """The masks as drawn before: one ``torch.rand`` call per pass and layer."""
    drawn: list[list[torch.Tensor]] = [[] for _ in net.dropout]
    for _ in range(passes):
        for i, (p, h) in enumerate(zip(net.dropout, net.hidden_sizes, strict=True)):
            if p > 0:
                drawn[i].append((torch.rand(rows, h) >= p).float() / (1 - p))
    return [torch.cat(ms) for ms in drawn if ms]


@pytest.mark.parametrize("passes", [1, 3])
@pytest.mark.parametrize("dropout", [(0.5, 0.3), (0.0, 0.5), (0.5, 0.0)])
def test_masks_drawn_in_one_call_equal_one_call_per_layer(passes, dropout):
    net = model(dropout=dropout)
    torch.manual_seed(11)
    masks = net._masks(passes, 33, net.head.weight)
    after = torch.rand(3)  # the generator is left where the old draws left it
    torch.manual_seed(11)
    reference = per_layer_masks(net, passes, 33)
    assert torch.equal(after, torch.rand(3))
    drawn = [m for m in masks if m is not None]
    assert [m is None for m in masks] == [p == 0 for p in dropout]
    assert len(drawn) == len(reference)
    for mask, expected in zip(drawn, reference, strict=True):
        assert torch.equal(mask, expected)


def sliced_params(net: ControlAffineDynamics, states: torch.Tensor, masks) -> DynamicsParams:
    """The channel parameters as computed before: the head sliced by its layout."""
    out = net.head(net._hidden(states, masks))
    layout, n, m, k = net.head_layout, net.target_dim, net.action_dim, net.rank
    noise_std = F.softplus(out[:, layout.noise]) + net.min_std
    if k is None:
        return DynamicsParams(
            out[:, layout.drift], out[:, layout.gain].reshape(-1, n, m), noise_std
        )
    left = out[:, layout.left].reshape(-1, n, k)
    right = out[:, layout.right].reshape(-1, k, m)
    return DynamicsParams(out[:, layout.drift], left @ right, noise_std, left, right)


@pytest.mark.parametrize("rank", [3, None])
def test_head_split_equals_slices_in_value_and_gradient(rank):
    net = model(rank)
    states, actions, targets = torch.randn(40, 7), torch.rand(40, 10) * 2 - 1, torch.randn(40, 6)
    masks = net.draw_masks(40)
    grads = []
    for params in (net(states, masks=masks), sliced_params(net, states, masks)):
        net.zero_grad()
        gaussian_nll(params, actions, targets).backward()
        grads.append([p.grad.clone() for p in net.parameters()])
        values = [t for t in params if t is not None]
        grads[-1].extend(t.detach() for t in values)
    for new, old in zip(*grads, strict=True):
        assert torch.equal(new, old)


def test_guard_wide_and_the_shared_float64_precoder_give_the_old_log_density(finger_josepi):
    agent = finger_josepi()
    agent.learn(80)
    obs = agent.replay_buffer.sample(16).observations
    actor = agent.actor
    raw = actor._raw_precoder(obs, stochastic=True)
    raw[3] = float("nan")  # one unhealthy precoder: the fallback in both copies
    theta, wide = actor.guard_wide(raw)
    assert wide.dtype == torch.float64
    assert torch.equal(wide, theta.double())
    assert torch.equal(actor.guard(raw), theta)
    torch.manual_seed(5)
    shared = actor.action_log_prob(obs, theta, wide)
    torch.manual_seed(5)
    own_cast = actor.action_log_prob(obs, theta)
    for new, old in zip(shared, own_cast, strict=True):
        assert torch.equal(new, old)
    actor.latent_scale = 2.0  # the float64 copy is not the scaled precoder's: not used
    torch.manual_seed(5)
    scaled = actor.action_log_prob(obs, theta, wide)
    torch.manual_seed(5)
    for new, old in zip(scaled, actor.action_log_prob(obs, theta), strict=True):
        assert torch.equal(new, old)
