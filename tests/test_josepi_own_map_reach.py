"""``benchmarks/josepi_own_map_reach.py``: reach and saturation through ``tanh(B z)``, against
the env stepped by hand and against the two ends of the squash."""

from __future__ import annotations

import numpy as np
import pytest

from jose_gym.body.mujoco_access import BodyLayout, find_mujoco
from jose_gym.check import measures, restore_state, visit_states
from jose_gym.envs.muscle_finger import MuscleFingerReachEnv


@pytest.fixture(scope="module")
def script(benchmark_script):
    return benchmark_script("josepi_own_map_reach")


@pytest.fixture(scope="module")
def finger():
    env = MuscleFingerReachEnv()
    layout = BodyLayout.from_env(env)
    return env, layout, visit_states(env, layout, 3, stride=4, seed=11)


def test_reach_is_the_spread_of_the_velocities_the_env_reaches_through_the_map(script, finger):
    env, layout, visited = finger
    rng = np.random.default_rng(0)
    bases = {"b": rng.normal(size=(len(visited), layout.action_dim, 3))}
    figures = script.own_map_figures(env, layout, visited, bases, samples=40, seed=5)
    for index in range(len(visited)):
        latents = measures.latent_generator(5, index).standard_normal((40, 3))
        reached = []
        for unit in np.tanh(latents @ bases["b"][index].T):
            restore_state(env, visited, index)
            env.step((0.5 + 0.5 * unit).astype(np.float32))  # [0, 1] bounds: a = 0.5 + 0.5 u
            reached.append(find_mujoco(env)[1].qvel[list(layout.dof_ids)].copy())
        spread = np.cov(np.asarray(reached).T)
        spread += measures.DEFAULT_REACH_FLOOR * np.eye(len(spread))
        expected = 0.5 * np.linalg.slogdet(spread)[1]
        assert figures["b"]["reach"][index] == pytest.approx(expected, rel=1e-9)


def test_a_zero_basis_reaches_only_the_floor_and_a_huge_one_saturates(script, finger):
    env, layout, visited = finger
    shape = (len(visited), layout.action_dim, 2)
    huge = 1e3 * np.random.default_rng(1).normal(size=shape)
    figures = script.own_map_figures(
        env, layout, visited, {"zero": np.zeros(shape), "huge": huge}, samples=32, seed=0
    )
    floor = float(measures.reach_nats(np.zeros(len(layout.dof_ids))))
    assert figures["zero"]["reach"] == pytest.approx([floor] * len(visited))
    assert figures["zero"]["saturated"] == [0.0] * len(visited)
    assert min(figures["huge"]["saturated"]) > 0.99
    assert min(figures["huge"]["reach"]) > floor + 1.0


def test_random_bases_have_unit_columns_and_differ_from_state_to_state(script):
    bases = script.random_unit_columns((3, 6, 4), np.random.default_rng(0))
    assert np.allclose(np.linalg.norm(bases, axis=1), 1.0)
    assert not np.allclose(bases[0], bases[1])


def test_the_orthonormal_screen_keeps_each_span_and_has_zero_volume(script):
    bases = script.random_unit_columns((3, 6, 4), np.random.default_rng(1))
    turned = script.orthonormal(bases)
    for basis, screen in zip(bases, turned, strict=True):
        assert np.allclose(screen.T @ screen, np.eye(4), atol=1e-12)
        assert np.allclose(screen @ screen.T @ basis, basis, atol=1e-12)  # the same span
        assert np.linalg.slogdet(script.gram(screen))[1] == pytest.approx(0.0, abs=1e-12)
        assert np.linalg.slogdet(script.gram(basis))[1] < 0  # unit columns not orthogonal


def test_the_summary_pairs_each_row_with_theta_and_scales_it_from_random_to_theta(script):
    def record(run, static):
        reach = dict.fromkeys(script.ROWS, -11.0) | {"theta": -10.0, "random": -14.0}
        reach["static"] = static
        figures = {
            row: {"reach": [value] * 2, "saturated": [0.0] * 2, "volume": [-1.0] * 2}
            for row, value in reach.items()
        }
        return {"run": run, "states": 2, "figures": figures}

    text = script.summary([record("a-s0", -12.0), record("a-s1", -13.0)], "cmd")
    # static: reach - theta's -2 and -3; on the random-to-theta scale 0.5 and 0.25
    assert "| `static` | 0.000 ± 0.000 | -1.00 ± 0.00 | -2.500 ± 0.500 | 0.38 ± 0.12 |" in text
    assert "| `theta-other` | 0.000 ± 0.000 | -1.00 ± 0.00 | -1.000 ± 0.000 | 0.75 ± 0.00 |" in text
