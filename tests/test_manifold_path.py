"""One manifold path: the wrappers (numpy) and JoSEPi (torch) share its definitions.

The head layout, the precoder guard (test and fallback basis), the latent map
``tanh(latent_scale * theta z)`` and the physics-state capture each have one definition;
these tests hold the numpy and torch views of each to each other.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

import jose_gym  # noqa: F401
from jose_gym.agents import JoSEPi, PhysicsStateObservation
from jose_gym.body.mujoco_access import STATE_KEY, VELOCITY_KEY
from jose_gym.dynamics import ControlAffineDynamics, HeadLayout
from jose_gym.dynamics.snapshot import PrecoderSnapshot
from jose_gym.manifold import (
    RANK_COLLAPSE_TOL,
    LatentActionMap,
    PrecoderGuard,
    fallback_basis,
    healthy_precoders,
    precoder_is_healthy,
    precoders_are_healthy,
)
from jose_gym.math.action_density import manifold_pre_activation
from jose_gym.math.precoding import aligned_top_subspace
from jose_gym.wrappers.vector import make_jose_vector_env


@pytest.mark.parametrize("rank", [None, 1, 3])
def test_head_layout_partitions_the_head(rank):
    layout = HeadLayout.of(target_dim=4, action_dim=6, rank=rank)
    parts = [layout.drift, layout.left, layout.right, layout.gain, layout.noise]
    covered = np.concatenate([np.arange(p.start, p.stop) for p in parts if p is not None])
    np.testing.assert_array_equal(covered, np.arange(layout.size))
    model = ControlAffineDynamics(5, 4, 6, rank=rank, hidden_sizes=(8,), dropout=(0.0,))
    assert model.head.out_features == layout.size


@pytest.mark.parametrize("rank", [None, 2])
def test_snapshot_and_model_read_the_same_head_rows(rank):
    torch.manual_seed(0)
    model = ControlAffineDynamics(5, 4, 6, rank=rank, hidden_sizes=(16,), dropout=(0.2,))
    states = torch.randn(7, 5)
    expected = model.precoder(states).detach().numpy()
    np.testing.assert_allclose(
        PrecoderSnapshot.from_model(model)(states.numpy()), expected, atol=1e-5
    )


def test_full_rank_top_k_manifold_is_one_definition_in_torch_and_numpy():
    torch.manual_seed(1)
    model = ControlAffineDynamics(5, 4, 6, rank=None, hidden_sizes=(16,), dropout=(0.2,))
    model.update_normalizer(torch.randn(50, 5))
    states = torch.randn(7, 5)
    expected = model.precoder(states, rank=2).detach().double()
    # the torch view: the aligned top-2 row space of the deterministic G at each state
    g = model(states, stochastic=False).input_matrix.detach().double()
    reference = model.reference_subspace(2)
    np.testing.assert_allclose(
        expected.numpy(), aligned_top_subspace(g, 2, reference).numpy(), atol=1e-5
    )
    snapshot = PrecoderSnapshot.from_model(model, rank=2)
    assert snapshot.latent_dim == 2
    np.testing.assert_allclose(snapshot(states.numpy()), expected.numpy(), atol=1e-4)
    # the vector path's batched eigensolves give the one-state path's manifold
    one_by_one = np.concatenate([snapshot(state[None]) for state in states.numpy()])
    np.testing.assert_allclose(snapshot(states.numpy()), one_by_one, atol=2e-6)
    # MC-dropout samples: the same masks give the same manifold in both views
    masks = model.draw_masks(7)
    sampled = model.precoder(states, stochastic=True)  # draws its own masks: just finite
    assert torch.isfinite(sampled).all()
    params = model(states, masks=masks)
    theta = aligned_top_subspace(params.input_matrix.detach().double(), 2, reference).numpy()
    numpy_masks = [None if mk is None else mk.numpy() for mk in masks]
    np.testing.assert_allclose(snapshot(states.numpy(), numpy_masks), theta, atol=1e-4)
    with pytest.raises(ValueError, match="full-rank model"):
        PrecoderSnapshot.from_model(ControlAffineDynamics(5, 4, 6, rank=2), rank=2)


def test_wrapper_on_a_full_rank_checkpoint_acts_on_its_top_k_manifold(tmp_path):
    from test_wrapper import SMALL, EchoFinger

    from jose_gym import JoSEActionWrapper
    from jose_gym.dynamics import save_dynamics

    raw = EchoFinger()
    torch.manual_seed(0)
    model = ControlAffineDynamics(13, 3, 7, rank=None, **SMALL)
    path = tmp_path / "full.pt"
    save_dynamics(model, path)
    env = JoSEActionWrapper(raw, rank=2, dynamics=path, learn=False, thompson="off")
    assert env.action_space.shape == (2,)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([0.4, -0.7], np.float32))
    assert raw.action_space.contains(info["jose"]["muscle_action"])
    with pytest.raises(ValueError, match="rank=4 must be at most 3"):
        JoSEActionWrapper(EchoFinger(), rank=4, dynamics=path, learn=False)


def _unit_columns(theta: np.ndarray) -> np.ndarray:
    return theta / np.linalg.norm(theta, axis=-2, keepdims=True)


def test_torch_and_numpy_guards_agree_entry_by_entry():
    rng = np.random.default_rng(0)
    m, k = 9, 4
    batch = [_unit_columns(rng.normal(size=(m, k))) for _ in range(20)]
    for residual in (1e-1, 1e-2, 30 * RANK_COLLAPSE_TOL, RANK_COLLAPSE_TOL / 30, 0.0):
        theta = _unit_columns(rng.normal(size=(m, k)))
        other = rng.normal(size=m)
        other -= theta[:, 0] * (theta[:, 0] @ other)
        other /= np.linalg.norm(other)
        # last column at squared distance `residual` from the first's span
        theta[:, -1] = np.sqrt(1 - residual) * theta[:, 0] + np.sqrt(residual) * other
        batch.append(theta)
    for bad in (np.nan, np.inf):
        theta = _unit_columns(rng.normal(size=(m, k)))
        theta[2, 1] = bad
        batch.append(theta)
    stacked = np.stack(batch).astype(np.float32)
    numpy_view = [precoder_is_healthy(theta) for theta in stacked]
    torch_view = healthy_precoders(torch.from_numpy(stacked)).tolist()
    assert torch_view == numpy_view
    assert precoders_are_healthy(stacked.copy()).tolist() == numpy_view  # the vector path's
    assert numpy_view.count(False) == 4  # the two collapsed and the two non-finite


def test_josepi_falls_back_to_the_wrappers_basis():
    env = PhysicsStateObservation(gym.make("JoSE-MuscleFinger-Muscles-v0"))
    agent = JoSEPi(
        env,
        rank=2,
        policy_kwargs={"net_arch": [8], "fallback_seed": 5},
        dynamics_hidden_sizes=(8,),
        dynamics_dropout=(0.0,),
        learning_starts=10,
    )
    guard = PrecoderGuard(1, action_dim=7, latent_dim=2, seed=5)
    bad = np.full((1, 7, 2), np.nan, np.float32)
    np.testing.assert_array_equal(agent.policy.fallback_basis.numpy(), guard(bad)[0])
    np.testing.assert_array_equal(agent.policy.fallback_basis.numpy(), fallback_basis(7, 2, 5))
    theta = torch.full((3, 7, 2), float("nan"))
    theta[1] = 1 / 7**0.5  # finite but of rank 1: collapsed
    theta[2] = torch.eye(7)[:, :2]  # healthy
    guarded = agent.actor.guard(theta)
    assert torch.equal(guarded[:2], agent.policy.fallback_basis.expand(2, 7, 2))
    assert torch.equal(guarded[2], theta[2])
    assert int(agent.policy.precoder_fallbacks) == 2


@settings(max_examples=30, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    scale=st.floats(0.1, 5.0),
    k=st.integers(1, 4),
)
def test_one_latent_map_in_numpy_and_torch(seed, scale, k):
    """The wrappers' ``LatentActionMap`` and JoSEPi's pre-activation define one map."""
    rng = np.random.default_rng(seed)
    m = 7
    theta = _unit_columns(rng.normal(size=(3, m, k))).astype(np.float32)
    z = rng.uniform(-1, 1, (3, k)).astype(np.float32)
    amap = LatentActionMap(
        -np.ones(m), np.ones(m), actuator_ids=range(m), latent_dim=k, latent_scale=scale
    )
    _, unit = amap.to_inner(z, theta.copy())
    torch_unit = torch.tanh(
        manifold_pre_activation(torch.from_numpy(z), scale * torch.from_numpy(theta))
    )
    np.testing.assert_allclose(unit, torch_unit.numpy(), atol=2e-6)


def test_josepi_acts_through_its_latent_scale():
    env = PhysicsStateObservation(gym.make("JoSE-MuscleFinger-Muscles-v0"))
    kwargs = dict(
        rank=2,
        policy_kwargs={"net_arch": [8]},
        dynamics_hidden_sizes=(8,),
        dynamics_dropout=(0.0,),
        learning_starts=10,
        seed=0,
    )
    obs, _ = env.reset(seed=0)
    actions = {}
    for scale in (1.0, 2.0):
        agent = JoSEPi(env, latent_scale=scale, **kwargs)
        batch = {key: torch.as_tensor(value)[None] for key, value in obs.items()}
        mean, _ = agent.actor.latent_distribution(batch)
        theta = agent.actor.precoder(batch, stochastic=False)
        expected = torch.tanh(manifold_pre_activation(mean, scale * theta))
        actions[scale] = agent.actor(batch, deterministic=True)
        torch.testing.assert_close(actions[scale], expected)
    assert not torch.allclose(actions[1.0], actions[2.0])


def test_one_physics_state_capture_for_observation_and_info():
    obs_env = PhysicsStateObservation(gym.make("JoSE-MuscleFinger-Muscles-v0"))
    vec = make_jose_vector_env(
        "JoSE-MuscleFinger-Muscles-v0",
        1,
        pretrained=False,
        rank=2,
        hidden_sizes=(8,),
        dropout=(0.0,),
        learn=False,
    )
    obs, _ = obs_env.reset(seed=3)
    _, info = vec.env.reset(seed=3)
    for key in (STATE_KEY, VELOCITY_KEY):
        np.testing.assert_array_equal(obs[key], info[key][0])
    action = np.full(7, 0.3, np.float32)
    obs, *_ = obs_env.step(action)
    _, _, _, _, info = vec.env.step(action[None])
    for key in (STATE_KEY, VELOCITY_KEY):
        np.testing.assert_array_equal(obs[key], info[key][0])
    vec.close()


def test_a_batched_pass_runs_on_one_blas_thread_and_gives_the_limit_back():
    from threadpoolctl import threadpool_info

    from jose_gym.dynamics.snapshot import one_blas_thread

    def blas_threads():
        return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]

    before = blas_threads()
    with one_blas_thread():
        assert set(blas_threads()) <= {1}
    assert blas_threads() == before
    with pytest.raises(RuntimeError), one_blas_thread():
        raise RuntimeError("the limit is given back on an error too")
    assert blas_threads() == before
