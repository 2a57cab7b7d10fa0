"""Tests of jose_gym.pretrained and of the shipped PenTwirl checkpoint.

The checkpoint is checked against the simulator itself: at a few states a pink-noise rollout
visits (seeded apart from the checkpoint's play data), its deterministic manifold must lie
much closer to the top-15 row space of the finite-difference input matrix than a random
15-subspace does (benchmarks/manifold_vs_finite_difference.py measures this on 40 states).
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
import torch

import jose_gym  # noqa: F401  (registers the JoSE ids)
from jose_gym.body.finite_difference import (
    finite_difference_input_matrix,
    least_squares_input_matrix,
    top_row_space,
)
from jose_gym.body.mujoco_access import BodyLayout, find_mujoco, physics_state
from jose_gym.body.play import PINK_STD, colored_noise
from jose_gym.dynamics import load_dynamics
from jose_gym.math.grassmann import normalized_chordal_distance, orthonormal_basis
from jose_gym.pretrained import available, pretrained_path

PEN = "JoSE-PenTwirl-Muscles-v0"
NAME = "pentwirl_rank15"
# Mean normalised chordal distance of the manifold (the top-15 row space of the full-rank G)
# to the true top-15 row space, measured on 20 held-out states (benchmarks/RESULTS.md): 0.316
# to the least-squares (LS) reference, against 0.456 for the best static subspace and 0.78 for
# a random one. On the five states here the shipped checkpoint scores 0.38 (LS) and 0.67 to the
# finite-difference (FD) reference at the command issued; the earlier rank-15 checkpoint scored
# 0.46 and 0.66, and one trained on 2k play steps 0.60 and 0.72: both fail the LS bar.
LS_BAR = 0.44
FD_BAR = 0.70


@pytest.fixture(scope="module")
def pen_layout():
    env = gym.make(PEN)
    layout = BodyLayout.from_env(env)
    env.close()
    return layout


@pytest.fixture(scope="module")
def model():
    return load_dynamics(pretrained_path(NAME))


def test_available_lists_the_shipped_checkpoint():
    names = available()
    assert NAME in names and list(names) == sorted(names)
    path = pretrained_path(NAME)
    assert path.is_file() and path.suffix == ".pt" and path.is_absolute()


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("pentwirl", "did you mean 'pentwirl_rank15'"),
        ("pentwirl_rank15.pt", "did you mean 'pentwirl_rank15'"),
        ("zzz", "available: "),
        ("", "no pretrained checkpoint named ''"),
    ],
)
def test_unknown_names_are_value_errors_that_list_the_names(name, message):
    with pytest.raises(ValueError, match="no pretrained checkpoint named") as error:
        pretrained_path(name)
    assert message in str(error.value) and NAME in str(error.value)


def test_non_string_name_is_a_type_error():
    with pytest.raises(TypeError, match="name must be a str"):
        pretrained_path(15)


def test_checkpoint_fits_the_task_layout_and_records_its_provenance(model, pen_layout):
    loaded = load_dynamics(
        pretrained_path(NAME),
        state_dim=pen_layout.state_dim,
        target_dim=pen_layout.target_dim,
        action_dim=pen_layout.action_dim,
    )
    # a full-rank G from branched play; the manifold is its top-15 row space
    assert loaded.rank is None and loaded.hidden_sizes == (400, 300)
    assert loaded.dropout == (0.1, 0.1)
    meta = model.checkpoint_metadata
    assert meta["task"] == PEN and meta["manifold_rank"] == 15 and meta["play_branches"] == 8
    assert meta["command"].startswith(f"jose pretrain {PEN} ")
    assert "--branches 8 --rank full" in meta["command"]
    assert meta["dof_ids"] == list(pen_layout.dof_ids)
    assert meta["actuator_ids"] == list(pen_layout.actuator_ids)
    assert math.isfinite(meta["held_out_nll"]) and math.isfinite(meta["baseline_nll"])
    assert meta["held_out_nll"] < meta["baseline_nll"] - 20.0  # far better than the baseline


def _visited(layout, n_states, seed):
    """States along a pink-noise rollout (one every 9 steps) and two references there.

    Returns ``(states, FD spans, LS spans)``: the top-15 row spaces of the finite-difference
    input matrix at the command issued there and of the least-squares fit over 400 commands
    drawn like the play data.
    """
    env = gym.make(PEN)
    env.reset(seed=seed)
    model, data = find_mujoco(env)
    rng = np.random.default_rng(seed)
    noise = np.clip(PINK_STD * colored_noise(50, 39, rng), -1.0, 1.0)
    states, fd, ls = [], [], []
    for t in range(9 * n_states + 1):  # one episode (50 steps) holds five states
        if t and t % 9 == 0:
            base = np.clip(noise[t], -0.99, 0.99)
            states.append(physics_state(model, data, layout.actuator_ids))
            fd.append(
                top_row_space(finite_difference_input_matrix(env, layout, base_action=base), 15)
            )
            units = np.clip(PINK_STD * rng.standard_normal((400, 39)), -1.0, 1.0)
            ls.append(top_row_space(least_squares_input_matrix(env, units, layout), 15))
        env.step(noise[t].astype(np.float32))
    env.close()
    return tuple(torch.as_tensor(np.stack(x)) for x in (states, fd, ls))


@torch.no_grad()
def test_manifold_is_close_to_the_true_row_space(model, pen_layout):
    states, fd, ls = _visited(pen_layout, 5, seed=4242)
    manifold = model.precoder(states.to(model.dtype), rank=15).double()
    generator = torch.Generator().manual_seed(0)
    random = orthonormal_basis(torch.randn(5, 39, 15, generator=generator, dtype=torch.float64))
    for reference, bar in ((ls, LS_BAR), (fd, FD_BAR)):
        chance = normalized_chordal_distance(random, reference)
        learned = normalized_chordal_distance(manifold, reference)
        assert float(chance.mean()) > 0.74  # the sqrt(1 - 15/39) = 0.78 of a random subspace
        assert float(learned.mean()) < bar, learned
        assert float(learned.max()) < float(chance.min()), (learned, chance)


def test_pretrain_accepts_jose_ids_and_maps_latent_ids_to_raw(tmp_path, capsys):
    """The shipped file was made by `jose pretrain JoSE-...-Muscles-v0`; a latent id works too."""
    from jose_gym.cli import main

    out = tmp_path / "latent.pt"
    tiny = ["--play-steps", "200", "--train-steps", "5", "--hidden", "16", "--no-progress"]
    assert main(["pretrain", "JoSE-PenTwirl-v0", *tiny, "--out", str(out)]) == 0
    assert "latent JoSE id: playing on its raw muscle env JoSE-PenTwirl-Muscles-v0" in (
        capsys.readouterr().out
    )
    meta = load_dynamics(out, state_dim=97, target_dim=23, action_dim=39).checkpoint_metadata
    assert meta["task"] == PEN and meta["requested_task"] == "JoSE-PenTwirl-v0"
    assert meta["lr_schedule"] == "constant" and meta["train_seconds"] > 0
    assert main(["pretrain", "JoSE-PenTwril-v0", *tiny]) == 2
    assert "did you mean: JoSE-PenTwirl-v0" in capsys.readouterr().err


def _pretrained_tasks():
    from jose_gym.envs.registration import (
        CONDITION_TASKS,
        CUSTOM_TASKS,
        FIXED_MANIPULATION_TASKS,
        MYOHAND_TASKS,
        SMALL_BUDGET_TASKS,
    )

    fixed = FIXED_MANIPULATION_TASKS + CONDITION_TASKS
    return MYOHAND_TASKS + SMALL_BUDGET_TASKS + fixed + CUSTOM_TASKS


@pytest.mark.parametrize("task", _pretrained_tasks(), ids=lambda task: task.name)
def test_every_myohand_task_ships_a_manifold_that_pretrained_true_acts_on(task):
    assert task.pretrained in available(), f"{task.name}: {task.pretrained}.pt does not ship"
    env = gym.make(f"JoSE-{task.name}-v0", pretrained=True)
    config = env.get_wrapper_attr("config")
    assert (config.learn, config.thompson) == (False, "off")  # frozen, deterministic
    metadata = env.get_wrapper_attr("dynamics").checkpoint_metadata
    assert metadata["command"].startswith("jose pretrain")
    env.reset(seed=0)
    for _ in range(5):
        _, _, _, _, info = env.step(env.action_space.sample())
        assert np.isfinite(info["jose"]["muscle_action"]).all()
    assert info["jose"]["fallbacks"] == 0


def test_pretrained_conflicts_and_absence_are_clear_errors(tmp_path):
    with pytest.raises(TypeError, match="pretrained=True or dynamics=PATH, not both"):
        gym.make("JoSE-PenTwirl-v0", pretrained=True, dynamics=str(tmp_path / "x.pt"))
    with pytest.raises(ValueError, match="no pretrained manifold ships for"):
        gym.make("JoSE-AdroitPen-v0", pretrained=True)
