"""JoSEPi: log-density on the manifold, acting, the dynamics update, pretrained manifolds."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.agents import STATE_KEY, JoSEPi, PhysicsStateObservation
from jose_gym.agents import josepi as josepi_module
from jose_gym.dynamics import ControlAffineDynamics, save_dynamics
from jose_gym.experiments.evaluation import evaluate
from jose_gym.experiments.factory import build_agent, make_vec_env

SMALL = {
    "learning_starts": 64,
    "batch_size": 32,
    "policy_kwargs": {"net_arch": [32, 32]},
    "dynamics_hidden_sizes": (32, 32),
    "dynamics_learning_rate": 1e-3,
}

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def finger_agent(**overrides) -> JoSEPi:
    env = DummyVecEnv([lambda: PhysicsStateObservation(gym.make("JoSE-MuscleFinger-Muscles-v0"))])
    kwargs = {"rank": 2, "seed": 0, **SMALL, **overrides}
    return JoSEPi(env, **kwargs)


def observation_batch(agent: JoSEPi, n: int = 8) -> dict[str, torch.Tensor]:
    agent.learn(agent.learning_starts + n)
    batch = agent.replay_buffer.sample(n)
    return batch.observations


def test_log_prob_equals_the_manifold_density_by_autograd_jacobian():
    agent = finger_agent()
    obs = observation_batch(agent)
    actor = agent.actor
    theta = actor.precoder(obs, stochastic=False).double()
    torch.manual_seed(3)
    actions, log_prob = actor.action_log_prob(obs, precoder=theta.float())
    mean, log_std = actor.latent_distribution(obs)
    torch.manual_seed(3)
    z = (mean + log_std.exp() * torch.randn_like(mean)).double().detach()
    log_pz = torch.distributions.Normal(mean.double(), log_std.exp().double()).log_prob(z).sum(-1)
    for i in range(z.shape[0]):
        basis = theta[i]
        jacobian = torch.autograd.functional.jacobian(lambda v, b=basis: torch.tanh(b @ v), z[i])
        reference = log_pz[i] - 0.5 * torch.logdet(jacobian.T @ jacobian)
        assert float(log_prob[i].detach()) == pytest.approx(float(reference), abs=2e-3)
        np.testing.assert_allclose(
            actions[i].detach().numpy(), torch.tanh(theta[i] @ z[i]).numpy(), atol=1e-5
        )


def test_actions_lie_on_the_manifold_and_the_deterministic_policy_is_repeatable():
    agent = finger_agent()
    obs = observation_batch(agent)
    actor = agent.actor
    actions = actor(obs, deterministic=True)
    assert torch.equal(actions, actor(obs, deterministic=True))
    theta = actor.precoder(obs, stochastic=False)
    pre = torch.atanh(actions.clamp(-1 + 1e-6, 1 - 1e-6))
    projection = theta @ torch.linalg.pinv(theta)
    residual = pre - (projection @ pre.unsqueeze(-1)).squeeze(-1)
    assert float(residual.abs().max()) < 1e-3 * max(1.0, float(pre.abs().max()))
    mean, _ = actor.latent_distribution(obs)
    np.testing.assert_allclose(
        actions.detach(), torch.tanh((theta @ mean.unsqueeze(-1)).squeeze(-1)).detach(), atol=1e-6
    )
    stochastic = actor(obs)  # Thompson sample of the manifold plus latent noise
    assert not torch.allclose(stochastic, actions)


def test_target_entropy_is_minus_k_and_the_actor_optimiser_leaves_the_dynamics_alone():
    agent = finger_agent(rank=3)
    assert agent.latent_dim == 3 and agent.target_entropy == -3.0
    actor_params = {id(p) for group in agent.actor.optimizer.param_groups for p in group["params"]}
    assert not actor_params & {id(p) for p in agent.policy.dynamics.parameters()}
    assert "dynamics.head.weight" in agent.policy.state_dict()


def test_dynamics_update_comes_first_and_its_lr_decays_linearly():
    agent = finger_agent()
    order = []
    forward = josepi_module.nll_forward
    critic_step = agent.critic.optimizer.step
    josepi_module.nll_forward = lambda *a, **k: (order.append("dynamics"), forward(*a, **k))[1]
    agent.critic.optimizer.step = lambda *a, **k: (order.append("critic"), critic_step(*a, **k))[1]
    before = [p.detach().clone() for p in agent.policy.dynamics.parameters()]
    try:
        agent.learn(200)
    finally:
        josepi_module.nll_forward = forward
    assert order[:2] == ["dynamics", "critic"] and order.count("dynamics") == order.count("critic")
    assert agent.dynamics_updates == order.count("dynamics") > 0
    after = list(agent.policy.dynamics.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))
    expected = SMALL["dynamics_learning_rate"] * agent._current_progress_remaining
    assert agent.dynamics_optimizer.param_groups[0]["lr"] == pytest.approx(expected, abs=1e-9)


def test_frozen_dynamics_stay_put_and_a_pretrained_model_is_loaded(tmp_path):
    model = ControlAffineDynamics(13, 3, 7, rank=2, hidden_sizes=(32, 32), dropout=(0.5, 0.5))
    torch.nn.init.normal_(model.head.weight)
    path = save_dynamics(model, tmp_path / "finger.pt")
    agent = finger_agent(dynamics=path, learn_dynamics=False)
    loaded = agent.policy.dynamics.state_dict()
    for key, value in model.state_dict().items():
        assert torch.equal(loaded[key], value.to(loaded[key].dtype)), key
    agent.learn(150)
    assert agent.dynamics_updates == 0
    assert torch.equal(agent.policy.dynamics.head.weight, model.head.weight)
    wrong = ControlAffineDynamics(12, 3, 7, rank=2, hidden_sizes=(32, 32), dropout=(0.5, 0.5))
    with pytest.raises(ValueError, match="sizes"):
        finger_agent(dynamics=save_dynamics(wrong, tmp_path / "wrong.pt"))


def test_save_and_load_keep_the_policy_and_the_dynamics_optimiser(tmp_path):
    agent = finger_agent()
    obs = observation_batch(agent, 4)
    agent.save(tmp_path / "agent.zip")
    loaded = JoSEPi.load(tmp_path / "agent.zip")
    assert torch.equal(loaded.actor(obs, deterministic=True), agent.actor(obs, deterministic=True))
    assert loaded.dynamics_optimizer.state_dict()["state"].keys() == (
        agent.dynamics_optimizer.state_dict()["state"].keys()
    )
    assert loaded.target_entropy == agent.target_entropy


def test_a_diverged_dynamics_model_falls_back_and_is_counted():
    agent = finger_agent()
    obs = observation_batch(agent, 4)
    with torch.no_grad():
        agent.policy.dynamics.head.weight.fill_(math.nan)
    actions = agent.actor(obs)
    assert torch.isfinite(actions).all()
    assert int(agent.policy.precoder_fallbacks) >= 4
    agent.learn(
        50, reset_num_timesteps=False
    )  # training on with a broken model neither crashes nor yields NaN actions
    assert agent.dynamics_skipped > 0
    action, _ = agent.predict(agent.env.reset())
    assert np.isfinite(action).all()


def test_observation_wrapper_rejects_envs_it_cannot_serve():
    with pytest.raises(TypeError, match="Box observation"):
        PhysicsStateObservation(PhysicsStateObservation(gym.make("JoSE-MuscleFinger-Muscles-v0")))
    with pytest.raises(ValueError, match="PhysicsStateObservation"):
        JoSEPi(DummyVecEnv([lambda: gym.make("JoSE-MuscleFinger-Muscles-v0")]), **SMALL)


def test_short_seeded_run_beats_the_random_policy():
    env = make_vec_env("MuscleFinger", "josepi", seed=0)
    agent = build_agent(
        "josepi",
        env,
        seed=0,
        rank=3,
        learning_starts=300,
        batch_size=64,
        policy_kwargs={"net_arch": [64, 64]},
        dynamics_hidden_sizes=(64, 64),
        dynamics_learning_rate=1e-3,
    )
    eval_env = make_vec_env("MuscleFinger", "josepi", seed=0)

    class RandomPolicy:
        rng = np.random.default_rng(0)

        def predict(self, obs, deterministic=True):
            return self.rng.uniform(-1, 1, (1, 7)).astype(np.float32), None

    random_result = evaluate(RandomPolicy(), eval_env, 5, seed=123)
    agent.learn(2000)
    from stable_baselines3.common.vec_env import sync_envs_normalization

    sync_envs_normalization(env, eval_env)
    trained = evaluate(agent, eval_env, 5, seed=123)
    gap = random_result.return_sem + trained.return_sem
    assert trained.return_mean > random_result.return_mean + gap, (trained, random_result)


@torch.no_grad()
def test_actor_precoder_equals_the_full_model_path():
    model = ControlAffineDynamics(13, 3, 7, rank=2, hidden_sizes=(16, 16))
    model.update_normalizer(torch.randn(50, 13))
    states = torch.randn(5, 13)
    fast = model.precoder(states)
    params = model(states, stochastic=False)
    np.testing.assert_allclose(fast, josepi_module.precoder_of(params), atol=1e-6)
    torch.manual_seed(0)
    sampled = model.precoder(states, stochastic=True)
    torch.manual_seed(0)
    np.testing.assert_allclose(
        sampled, josepi_module.precoder_of(model(states, stochastic=True)), atol=1e-6
    )
    assert STATE_KEY == "physics_state"


def test_overlapping_the_dynamics_update_changes_nothing_but_the_schedule():
    sequential = finger_agent().learn(250)  # each constructor seeds the global RNGs
    overlapped = finger_agent(overlap_dynamics=True).learn(250)
    a, b = sequential.policy.state_dict(), overlapped.policy.state_dict()
    assert all(torch.equal(a[key], b[key]) for key in a)
    assert sequential.dynamics_updates == overlapped.dynamics_updates > 0


def test_a_non_finite_sac_gradient_is_skipped_and_counted():
    agent = finger_agent()
    before = [p.detach().clone() for p in agent.actor.parameters()]
    poisoned = agent.actor.mu.weight.sum() * math.nan
    agent._guarded_step(agent.actor.optimizer, poisoned)
    assert agent.skipped_sac_updates == 1
    assert all(torch.equal(a, b) for a, b in zip(before, agent.actor.parameters(), strict=True))
    weight = agent.actor.mu.weight.detach().clone()
    agent._guarded_step(agent.actor.optimizer, agent.actor.mu.weight.square().sum())
    assert agent.skipped_sac_updates == 1 and not torch.equal(weight, agent.actor.mu.weight)


def test_a_manifold_config_builds_the_same_agent_as_its_keywords():
    """``JoSEPi(manifold=...)`` and the flat keywords are one configuration: the same run, to
    the bit; a keyword given beside a config replaces that one field."""
    from jose_gym.agents import JOSEPI_MANIFOLD

    config = JOSEPI_MANIFOLD.replace(rank=2, hidden_sizes=(32, 32), lr=1e-3, thompson="off")
    sac_only = {k: v for k, v in SMALL.items() if not k.startswith("dynamics_")}
    env = "JoSE-MuscleFinger-Muscles-v0"

    def trained(**kwargs) -> JoSEPi:  # built and trained in turn: SAC seeds torch's global RNG
        venv = DummyVecEnv([lambda: PhysicsStateObservation(gym.make(env))])
        agent = JoSEPi(venv, seed=0, **sac_only, **kwargs)
        agent.learn(agent.learning_starts + 40)
        assert agent.manifold == config
        return agent

    by_keywords = trained(
        rank=2, dynamics_hidden_sizes=(32, 32), dynamics_learning_rate=1e-3, thompson=False
    )
    by_config = trained(manifold=config)
    mixed = trained(manifold=config.replace(rank=3), rank=2)
    assert by_keywords.dynamics_updates > 0
    reference = by_keywords.policy.state_dict()
    for each in (by_config, mixed):
        state = each.policy.state_dict()
        assert reference.keys() == state.keys()
        assert all(torch.equal(reference[key], state[key]) for key in reference)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"rank": "auto"}, "cannot choose its rank"),
        ({"thompson": "episode"}, "every step or not at all"),
        ({"basis": "symmetric"}, "rows of R"),
        ({"seed": 3}, "own seed"),
        ({"batch_size": 64}, "SAC's replay buffer"),
        ({"precoder_every": 4}, "leave it at 1"),
    ],
)
def test_josepi_refuses_manifold_settings_it_cannot_honour(changes, message):
    from jose_gym.agents import FROM_MANIFOLD, JOSEPI_MANIFOLD

    with pytest.raises(ValueError, match=message):  # rank from the config, not finger_agent's 2
        finger_agent(manifold=JOSEPI_MANIFOLD.replace(**changes), rank=FROM_MANIFOLD)


def test_josepi_latent_scale_none_is_the_wrappers_box_rule():
    agent = finger_agent(latent_scale=None)
    m, k = agent.policy.dynamics.action_dim, agent.latent_dim
    assert agent.actor.latent_scale == pytest.approx(math.sqrt(3 * m / k))
    assert finger_agent().actor.latent_scale == 1.0


def test_a_pretrained_checkpoint_sets_the_agents_manifold_architecture(tmp_path):
    own = finger_agent().policy.dynamics.config
    sizes = {key: own[key] for key in ("state_dim", "target_dim", "action_dim")}
    model = ControlAffineDynamics(**sizes, rank=1, hidden_sizes=(16,), dropout=(0.2,))
    path = save_dynamics(model, tmp_path / "m.pt")
    agent = finger_agent(dynamics=path)
    assert (agent.manifold.rank, agent.manifold.hidden_sizes) == (1, (16,))
    assert agent.manifold.dropout == (0.2,)
