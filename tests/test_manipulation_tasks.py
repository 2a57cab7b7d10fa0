"""The fixed-start manipulation tasks and the static controls of the learning comparison."""

from __future__ import annotations

import json
import warnings
from typing import Any

import gymnasium as gym
import myosuite  # noqa: F401  (MyoSuite's own ids, the reference)
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env

import jose_gym  # noqa: F401
from jose_gym.baselines.static_subspace import StaticSubspaceActionWrapper, check_orthonormal_basis
from jose_gym.body.mujoco_access import find_mujoco
from jose_gym.body.play import collect_play_data
from jose_gym.cli import main
from jose_gym.dynamics import load_dynamics
from jose_gym.envs.registration import (
    CONDITION_TASKS,
    FIXED_MANIPULATION_TASKS,
    pretrained_name,
    same_body_ids,
)
from jose_gym.math.grassmann import frechet_mean, normalized_chordal_distance, orthonormal_basis
from jose_gym.pretrained import (
    STATIC_SUBSPACES,
    load_static_basis,
    pretrained_path,
    static_basis_path,
)

FIXED = [task.name for task in FIXED_MANIPULATION_TASKS]
MANIFOLDS = sorted({task.pretrained for task in FIXED_MANIPULATION_TASKS})
WITH_STATIC_BASES = sorted(  # every manifold a static basis ships beside, not only the fixed tasks'
    path.name.removesuffix("_frechet.npy")
    for path in static_basis_path("keyturn_rank15", "frechet").parent.glob("*_frechet.npy")
)
BODIES = {  # task: its manifold, the raw id that manifold was played on, the body's state size
    "KeyTurnFixed": ("keyturn_rank15", "JoSE-KeyTurn-Muscles-v0", 87),
    "PenTwirlFixed": ("pentwirl_rank15", "JoSE-PenTwirl-Muscles-v0", 97),
    "ObjHoldFixed": ("objhold_rank15", "JoSE-ObjHoldFixed-Muscles-v0", 98),
}


@pytest.mark.parametrize(
    "task", FIXED_MANIPULATION_TASKS + CONDITION_TASKS, ids=lambda task: task.name
)
def test_a_fixed_task_is_myosuites_id_step_for_step(task):
    ours = gym.make(f"JoSE-{task.name}-Muscles-v0")
    theirs = gym.make(task.base_id)
    assert ours.spec.max_episode_steps == theirs.spec.max_episode_steps
    for setting in ("goal_th", "key_init_range", "frame_skip"):  # what the task is
        if hasattr(theirs.unwrapped, setting):
            assert np.all(
                np.asarray(getattr(ours.unwrapped, setting))
                == np.asarray(getattr(theirs.unwrapped, setting))
            ), setting
    obs, info = ours.reset(seed=3)
    reference, _ = theirs.reset(seed=3)
    np.testing.assert_array_equal(obs, reference)
    assert isinstance(info["solved"], bool)
    actions = np.random.default_rng(0).uniform(-1, 1, (20, 39)).astype(np.float32)
    for action in actions:
        obs, reward, terminated, _, info = ours.step(action)
        reference, reference_reward, reference_terminated, _, _ = theirs.step(action)
        np.testing.assert_array_equal(obs, reference)
        assert reward == reference_reward and terminated == reference_terminated
        assert isinstance(info["solved"], bool)
        if terminated:
            break


def test_the_tendon_transfer_task_silences_epl_and_acts_on_the_healthy_manifold():
    """ReafKeyTurnFixed: EPL's own command does nothing, EIP's moves the body as EPL's did on
    the healthy KeyTurnFixed; the latent id acts on KeyTurn's shipped manifold, frozen."""
    transferred = gym.make("JoSE-ReafKeyTurnFixed-Muscles-v0")
    healthy = gym.make("JoSE-KeyTurnFixed-Muscles-v0")
    model, _ = find_mujoco(transferred)
    epl, eip = model.actuator("EPL").id, model.actuator("EIP").id
    base = np.random.default_rng(1).uniform(-1, 1, 39).astype(np.float32)

    def after(env, changes):
        env.reset(seed=0)
        action = base.copy()
        for index, value in changes.items():
            action[index] = value
        return env.step(action)[0]

    np.testing.assert_array_equal(after(transferred, {epl: 1.0}), after(transferred, {epl: -1.0}))
    assert not np.array_equal(after(healthy, {epl: 1.0}), after(healthy, {epl: -1.0}))
    moved = after(transferred, {eip: 0.7, epl: -1.0})
    # healthy EIP at its lowest command keeps an excitation of 5.5e-4, not the transfer's 0
    np.testing.assert_allclose(moved, after(healthy, {epl: 0.7, eip: -1.0}), rtol=0, atol=1e-3)
    assert np.abs(moved - after(healthy, {eip: 0.7, epl: -1.0})).max() > 1e-2
    assert pretrained_name("JoSE-ReafKeyTurnFixed-v0") == "keyturn_rank15"
    assert "JoSE-KeyTurnFixed-Muscles-v0" in same_body_ids("JoSE-ReafKeyTurnFixed-v0")
    latent = gym.make("JoSE-ReafKeyTurnFixed-v0")
    assert latent.get_wrapper_attr("config").learn is False
    assert latent.unwrapped.raw_env.unwrapped.ctrl_stages == ("reroute",)


@pytest.mark.parametrize("name", FIXED)
def test_a_fixed_tasks_latent_id_passes_check_env(name):
    env = gym.make(f"JoSE-{name}-v0")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # MyoSuite's unbounded observations
        check_env(env, skip_render_check=True)


@pytest.mark.parametrize("name", FIXED)
def test_a_fixed_task_resets_the_same_whatever_the_seed(name):
    env = gym.make(f"JoSE-{name}-Muscles-v0")
    first = [env.reset(seed=seed)[0] for seed in (0, 1, 2)]
    np.testing.assert_array_equal(first[0], first[1])
    np.testing.assert_array_equal(first[0], first[2])


def test_every_fixed_task_has_its_body_listed_here():
    assert sorted(BODIES) == sorted(FIXED)


@pytest.mark.parametrize("name", FIXED)
def test_a_fixed_task_acts_on_its_bodys_shipped_manifold(name):
    manifold, played_on, state_size = BODIES[name]
    assert pretrained_name(f"JoSE-{name}-v0") == manifold
    assert played_on in same_body_ids(f"JoSE-{name}-v0")
    env = gym.make(f"JoSE-{name}-v0")  # the default: the shipped manifold, frozen
    config = env.get_wrapper_attr("config")
    assert (config.learn, config.thompson) == (False, "off")
    dynamics = env.get_wrapper_attr("dynamics")
    assert dynamics.checkpoint_metadata["task"] == played_on
    assert dynamics.checkpoint_metadata["command"].startswith(f"jose pretrain {played_on} ")
    assert dynamics.config["state_dim"] == state_size
    assert env.action_space.shape == (15,)
    env.reset(seed=0)
    for z in np.random.default_rng(0).uniform(-1, 1, (5, 15)).astype(np.float32):
        _, reward, terminated, _, info = env.step(z)
        assert np.isfinite(reward) and isinstance(info["solved"], bool)
        assert np.isfinite(info["jose"]["muscle_action"]).all()
        if terminated:
            break
    assert info["jose"]["fallbacks"] == 0


def test_objhold_is_a_body_of_its_own():
    """No other task shares its checkpoint, and another body's is refused."""
    own = ("JoSE-ObjHoldFixed-Muscles-v0", "JoSE-ObjHoldFixed-v0", "myoHandObjHoldFixed-v0")
    assert same_body_ids("JoSE-ObjHoldFixed-v0") == own
    with pytest.raises(ValueError, match="JoSE-PenTwirl-Muscles-v0"):
        gym.make("JoSE-ObjHoldFixed-v0", dynamics=str(pretrained_path("pentwirl_rank15")))


def test_every_fixed_task_has_its_static_bases():
    assert set(MANIFOLDS) <= set(WITH_STATIC_BASES)


@pytest.mark.parametrize("name", WITH_STATIC_BASES)
@pytest.mark.parametrize("kind", STATIC_SUBSPACES)
def test_shipped_static_bases_are_orthonormal_and_recorded(name, kind):
    basis = load_static_basis(name, kind)
    assert check_orthonormal_basis(basis, 39).shape == (39, 15)
    record = json.loads(static_basis_path(name, kind).with_suffix(".json").read_text())
    assert (record["manifold"], record["kind"], record["k"]) == (name, kind, 15)
    played_on = load_dynamics(pretrained_path(name)).checkpoint_metadata["task"]
    assert record["task"] == played_on  # the manifold's own body
    assert record["command"].startswith("python benchmarks/ship_static_bases.py --manifold ")
    assert name in record["command"].split()


@pytest.mark.parametrize("name", FIXED)
def test_a_fixed_task_acts_on_its_bodys_static_subspaces(name):
    for kind in STATIC_SUBSPACES:
        env = gym.make(f"JoSE-{name}-v0", subspace=kind)
        assert env.action_space.shape == (15,)
        env.reset(seed=0)
        _, reward, _, _, info = env.step(np.zeros(15, np.float32))
        assert np.isfinite(reward) and isinstance(info["solved"], bool)


def _manifold_spans(task: str, n_states: int = 60) -> torch.Tensor:
    """The shipped manifold's deterministic theta(s) at states of pink play of another seed
    than the one the Fréchet mean was taken over, spread over 3000 transitions."""
    env = gym.make(f"JoSE-{task}-v0", pretrained=True)
    play = collect_play_data(gym.make(f"JoSE-{task}-Muscles-v0"), 3000, seed=11)
    rows = np.linspace(0, len(play) - 1, n_states).astype(int)
    spans = env.get_wrapper_attr("manifold").online.snapshot(play.states[rows], None)
    return torch.as_tensor(spans, dtype=torch.float64)


def _mean_distance(spans: torch.Tensor, basis: Any) -> float:
    fixed = torch.as_tensor(basis, dtype=torch.float64)[None].expand_as(spans)
    return float(normalized_chordal_distance(spans, fixed).mean())


def test_the_frechet_basis_is_the_static_subspace_nearest_the_manifold():
    """On held-out play states, against independent candidates: the Fréchet mean of those
    very states (the minimiser it estimates; the objective is flat in some directions, so
    the two means need not be near each other, only nearly as good), the play's PCA, random
    subspaces and the manifold frozen at single states."""
    spans = _manifold_spans("KeyTurnFixed")
    shipped = load_static_basis("keyturn_rank15", "frechet")
    frechet = _mean_distance(spans, shipped)
    own_mean = frechet_mean(spans)
    assert _mean_distance(spans, own_mean) <= frechet < _mean_distance(spans, own_mean) + 0.02
    assert frechet < _mean_distance(spans, load_static_basis("keyturn_rank15", "pca")) - 0.1
    generator = torch.Generator().manual_seed(0)
    for _ in range(5):
        random = orthonormal_basis(torch.randn(39, 15, generator=generator, dtype=torch.float64))
        assert frechet < _mean_distance(spans, random)
    single = [_mean_distance(spans, spans[index]) for index in range(0, len(spans), 6)]
    assert frechet < min(single)


def test_subspace_env_acts_through_the_static_wrapper_on_the_shipped_basis():
    env = gym.make("JoSE-KeyTurnFixed-v0", subspace="frechet")
    assert env.spec.max_episode_steps == 200
    wrapper = env.env
    while not isinstance(wrapper, StaticSubspaceActionWrapper):
        wrapper = wrapper.env
    basis = load_static_basis("keyturn_rank15", "frechet").astype(np.float64)
    z = np.random.default_rng(1).uniform(-1, 1, 15).astype(np.float32)
    expected = np.tanh(np.sqrt(3 * 39 / 15) * basis @ z)  # MyoSuite's bounds are [-1, 1]
    np.testing.assert_allclose(wrapper.action(z), expected, atol=1e-5)
    env.reset(seed=0)
    _, _, _, _, info = env.step(z)
    assert isinstance(info["solved"], bool)


def test_subspace_bad_inputs_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="unknown subspace 'frechett'"):
        gym.make("JoSE-KeyTurnFixed-v0", subspace="frechett")
    with pytest.raises(ValueError, match="no pretrained manifold, and so no frechet subspace"):
        gym.make("JoSE-AdroitPen-v0", subspace="frechet")
    with pytest.raises(ValueError, match="has k = 15, not rank=9"):
        gym.make("JoSE-KeyTurnFixed-v0", subspace="pca", rank=9)
    with pytest.raises(TypeError, match="drop dynamics="):
        gym.make("JoSE-KeyTurnFixed-v0", subspace="pca", dynamics=str(tmp_path / "x.pt"))
    with pytest.raises(TypeError, match="goal_tth"):
        gym.make("JoSE-KeyTurnFixed-v0", subspace="pca", goal_tth=1.0)
    with pytest.raises(ValueError, match=r"benchmarks/ship_static_bases\.py"):
        static_basis_path("diereorient_rank15", "frechet")


def test_jose_train_subspace_refuses_a_raw_id_and_a_dynamics(capsys, tmp_path):
    assert (
        main(
            [
                "train",
                "JoSE-KeyTurnFixed-Muscles-v0",
                "--algo",
                "sac",
                "--subspace",
                "pca",
                "--out",
                str(tmp_path / "a"),
            ]
        )
        == 2
    )
    assert "--subspace and --learn-manifold apply to" in capsys.readouterr().err
    checkpoint = tmp_path / "m.pt"
    checkpoint.write_bytes(b"")
    assert (
        main(
            [
                "train",
                "JoSE-KeyTurnFixed-v0",
                "--algo",
                "sac",
                "--subspace",
                "pca",
                "--dynamics",
                str(checkpoint),
                "--out",
                str(tmp_path / "b"),
            ]
        )
        == 2
    )
    assert "acts on a shipped basis: drop --dynamics" in capsys.readouterr().err
