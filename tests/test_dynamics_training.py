"""NLL, held-out evaluation, trainer (schedule, skipping, progress) and the transition buffer."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch.distributions import Normal

from jose_gym.dynamics import (
    ControlAffineDynamics,
    DynamicsParams,
    DynamicsTrainer,
    TransitionBuffer,
    evaluate_nll,
    gaussian_nll,
    transition_nll,
)


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """The test machine is shared: small networks run faster on one thread."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


S, N, M, K = 4, 3, 5, 2


def random_params(batch: int, gen: torch.Generator) -> DynamicsParams:
    f64 = torch.float64
    left = torch.randn(batch, N, K, generator=gen, dtype=f64)
    right = torch.randn(batch, K, M, generator=gen, dtype=f64)
    std = torch.rand(batch, N, generator=gen, dtype=f64) + 0.1
    drift = torch.randn(batch, N, generator=gen, dtype=f64)
    return DynamicsParams(drift, left @ right, std, left, right)


def test_gaussian_nll_matches_torch_normal():
    gen = torch.Generator().manual_seed(0)
    p = random_params(50, gen)
    a = torch.rand(50, M, generator=gen, dtype=torch.float64) * 2 - 1
    y = torch.randn(50, N, generator=gen, dtype=torch.float64)
    mean = p.drift + torch.einsum("bnm,bm->bn", p.input_matrix, a)
    ref = -Normal(mean, p.noise_std).log_prob(y).sum(-1)
    torch.testing.assert_close(transition_nll(p, a, y), ref)
    torch.testing.assert_close(gaussian_nll(p, a, y), ref.mean())
    assert gaussian_nll(p, a, y).ndim == 0


def test_gaussian_nll_rejects_wrong_widths():
    p = random_params(2, torch.Generator().manual_seed(0))
    with pytest.raises(ValueError, match="targets must have last dimension 3"):
        gaussian_nll(p, torch.zeros(2, M, dtype=torch.float64), torch.zeros(2, N + 1))
    with pytest.raises(ValueError, match="actions must have last dimension 5"):
        gaussian_nll(p, torch.zeros(2, M + 1), torch.zeros(2, N, dtype=torch.float64))


def make_model(dropout=(0.2, 0.2), dtype=torch.float64) -> ControlAffineDynamics:
    torch.manual_seed(0)
    return ControlAffineDynamics(S, N, M, rank=K, hidden_sizes=(16, 16), dropout=dropout).to(dtype)


def test_evaluate_nll_deterministic_and_mixture():
    model = make_model()
    gen = torch.Generator().manual_seed(1)
    s = torch.randn(37, S, generator=gen, dtype=torch.float64)
    a = torch.rand(37, M, generator=gen, dtype=torch.float64)
    y = torch.randn(37, N, generator=gen, dtype=torch.float64)
    with torch.no_grad():
        det_ref = float(transition_nll(model(s, stochastic=False), a, y).mean())
    assert math.isclose(evaluate_nll(model, s, a, y, batch_size=10), det_ref, rel_tol=1e-12)
    # mixture: -log(1/K sum_k N(y; mu_k, sigma_k)), checked against an explicit loop
    torch.manual_seed(5)
    got = evaluate_nll(model, s, a, y, n_samples=8, batch_size=100)
    torch.manual_seed(5)
    with torch.no_grad():
        dens = [torch.exp(-transition_nll(model(s, stochastic=True), a, y)) for _ in range(8)]
    ref = float(-torch.log(torch.stack(dens).mean(0)).mean())
    assert math.isclose(got, ref, rel_tol=1e-10)
    # float32 inputs are cast to the model dtype
    assert math.isclose(evaluate_nll(model, s.float(), a.float(), y.float()), det_ref, rel_tol=1e-5)


def test_linear_schedule_decays_to_zero_and_constant_stays():
    model = make_model(dtype=torch.float32)
    trainer = DynamicsTrainer(model, lr=1e-3, lr_schedule="linear", total_steps=10, batch_size=8)
    buf = TransitionBuffer(64, S, M, N)
    buf.add(torch.randn(64, S), torch.rand(64, M), torch.randn(64, N))
    lrs = []
    gen = torch.Generator().manual_seed(0)
    for _ in range(12):
        lrs.append(trainer.lr)
        trainer.step(*buf.sample(8, gen))
    np.testing.assert_allclose(lrs[:11], [1e-3 * (1 - i / 10) for i in range(11)], atol=1e-12)
    assert trainer.lr == 0.0 and lrs[10] == 0.0 and lrs[11] == 0.0
    const = DynamicsTrainer(make_model(dtype=torch.float32), lr=2e-4)
    const.fit(buf, 5, generator=gen)
    assert const.lr == pytest.approx(2e-4)
    with pytest.raises(ValueError, match="total_steps"):
        DynamicsTrainer(model, lr_schedule="linear")
    with pytest.raises(ValueError, match="lr_schedule must be one of"):
        DynamicsTrainer(model, lr_schedule="cosine", total_steps=3)


def test_non_finite_batch_is_skipped_and_counted():
    model = make_model()
    trainer = DynamicsTrainer(model, lr=1e-2, lr_schedule="linear", total_steps=100)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    s, a, y = torch.randn(8, S), torch.rand(8, M), torch.randn(8, N)
    y_bad = y.clone()
    y_bad[3, 1] = math.nan
    loss = trainer.step(s, a, y_bad)
    assert math.isnan(loss)
    s_bad = s.clone()
    s_bad[0, 0] = math.nan
    trainer.step(s_bad, a, y)
    a_bad = a.clone()
    a_bad[2, 2] = math.inf
    trainer.step(s, a_bad, y)
    assert trainer.skipped_steps == 3 and trainer.num_updates == 0
    assert model.normalizer.count.item() == 0  # skipped batches leave the model untouched
    for k, v in model.state_dict().items():
        torch.testing.assert_close(v, before[k], rtol=0, atol=0, msg=k)
    assert trainer.lr == pytest.approx(1e-2)  # schedule did not advance
    model32 = make_model(dtype=torch.float32)
    trainer32 = DynamicsTrainer(model32, lr=1e-2)
    weight = model32.head.weight.detach().clone()
    overflow = trainer32.step(s, a, torch.full((8, N), 1e30))  # finite batch, loss overflows
    assert math.isinf(overflow) and trainer32.skipped_steps == 1
    assert torch.equal(model32.head.weight, weight)
    assert math.isfinite(trainer.step(s, a, y))
    assert trainer.skipped_steps == 3 and trainer.num_updates == 1
    assert not torch.equal(model.head.weight, before["head.weight"])


def test_fit_reduces_nll_and_updates_normalizer(capsys):
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(0)
    model = ControlAffineDynamics(S, N, M, rank=K, hidden_sizes=(32,), dropout=(0.0,))
    g_true = torch.randn(N, M)
    s = torch.randn(2000, S) * 5 + 3
    a = torch.rand(2000, M) * 2 - 1
    y = a @ g_true.T + 0.05 * torch.randn(2000, N)
    buf = TransitionBuffer(2000, S, M, N)
    buf.add(s, a, y)
    trainer = DynamicsTrainer(model, lr=3e-3, batch_size=128, max_grad_norm=10.0)
    losses = trainer.fit(buf, 300, progress=True, generator=gen)
    assert len(losses) == 300
    assert np.mean(losses[-20:]) < np.mean(losses[:20]) - 2.0
    assert model.normalizer.count.item() == 300 * 128
    np.testing.assert_allclose(model.normalizer.mean.numpy(), s.double().mean(0).numpy(), atol=0.3)
    assert "dynamics" in capsys.readouterr().err  # the tqdm bar


def test_buffer_ring_overwrites_oldest_and_samples_uniformly():
    buf = TransitionBuffer(5, state_dim=1, action_dim=2, target_dim=1)
    assert len(buf) == 0
    with pytest.raises(ValueError, match="empty"):
        buf.sample(1)
    buf.add(np.arange(3.0)[:, None], np.zeros((3, 2)), np.arange(3.0)[:, None])
    buf.add(torch.arange(3.0, 7.0)[:, None], torch.zeros(4, 2), torch.arange(3.0, 7.0)[:, None])
    assert len(buf) == 5
    s, a, y = buf.contents()
    assert sorted(s[:, 0].tolist()) == [2.0, 3.0, 4.0, 5.0, 6.0]
    assert s.dtype == torch.float32 and a.dtype == torch.float32
    torch.testing.assert_close(s, y)
    buf.add(np.array([7.0]), np.zeros(2), np.array([7.0]))  # one unbatched transition
    assert sorted(buf.contents()[0][:, 0].tolist()) == [3.0, 4.0, 5.0, 6.0, 7.0]
    buf.add(np.arange(10.0, 22.0)[:, None], np.zeros((12, 2)), np.zeros((12, 1)))  # > capacity
    assert sorted(buf.contents()[0][:, 0].tolist()) == [17.0, 18.0, 19.0, 20.0, 21.0]
    s1, _, _ = buf.sample(20000, torch.Generator().manual_seed(3))
    s2, _, _ = buf.sample(20000, torch.Generator().manual_seed(3))
    torch.testing.assert_close(s1, s2)
    counts = np.bincount(s1[:, 0].int().numpy() - 17, minlength=5)
    assert counts.sum() == 20000 and np.all(np.abs(counts - 4000) < 250)  # ~4 sigma


def test_buffer_rejects_bad_input():
    buf = TransitionBuffer(5, state_dim=2, action_dim=2, target_dim=1)
    with pytest.raises(ValueError, match=r"states must have shape \[batch, 2\]"):
        buf.add(np.zeros((3, 3)), np.zeros((3, 2)), np.zeros((3, 1)))
    with pytest.raises(ValueError, match="same batch size"):
        buf.add(np.zeros((3, 2)), np.zeros((2, 2)), np.zeros((3, 1)))
    with pytest.raises(ValueError, match="non-finite"):
        buf.add(np.zeros((1, 2)), np.zeros((1, 2)), np.array([[np.nan]]))
    with pytest.raises(TypeError, match="numpy array or torch tensor"):
        buf.add("x", np.zeros((1, 2)), np.zeros((1, 1)))
    with pytest.raises(ValueError, match="capacity must be a positive int"):
        TransitionBuffer(0, 1, 1, 1)
