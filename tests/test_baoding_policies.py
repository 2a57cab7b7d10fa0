"""benchmarks/baoding_policies.py: the targets' path is the env's own, and the turn is measured
round the right centre."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import jose_gym  # noqa: F401  (registers the ids)


@pytest.fixture(scope="module")
def policies(benchmark_script):
    return benchmark_script("baoding_policies")


def test_the_target_path_is_where_the_env_puts_its_targets(policies):
    env = gym.make("JoSE-Baoding-Muscles-v0")
    try:
        env.reset(seed=0)
        baoding = env.unwrapped
        path = policies.target_path(baoding)
        sites = [baoding.target1_sid, baoding.target2_sid]
        rng = np.random.default_rng(0)
        for t in range(12):
            env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
            np.testing.assert_allclose(baoding.model.site_pos[sites], path[t], atol=1e-12)
    finally:
        env.close()
    assert path.shape == (policies.HORIZON, 2, 3)


def _episode(balls_follow: float, steps: int = 50) -> dict[str, np.ndarray]:
    """Targets half a turn apart on a circle of radius 0.03 round (0.01, -0.07); the balls
    turn ``balls_follow`` times as fast, starting on them."""
    centre = np.array([0.01, -0.07])
    t = np.arange(steps) * 0.05
    targets = np.stack([t, t + np.pi], axis=1)  # (steps, 2)
    balls = balls_follow * targets + (1 - balls_follow) * targets[:1]

    def on_circle(angle):
        return np.stack(
            [0.03 * np.cos(angle) + centre[0], 0.03 * np.sin(angle) + centre[1], 0 * angle], -1
        )

    return {
        "balls": on_circle(balls),
        "targets": on_circle(targets),
        "solved": np.arange(steps) < 10,
        "held": np.isin(np.arange(200), [4, 5, 6]),  # a still hand: solved on steps 5-7
        "centre": centre,
        "fell": np.bool_(True),
    }


@pytest.mark.parametrize("follow", [1.0, 0.0, -0.5])
def test_the_turn_and_the_tracking_of_balls_that_follow_stay_or_turn_back(policies, follow):
    found = policies.behaviour(_episode(follow))
    assert found["target_turn"] == pytest.approx(49 * 0.05)
    assert found["ball_turn"] == pytest.approx(follow * 49 * 0.05, abs=1e-12)
    assert found["tracking"] == pytest.approx(follow, abs=1e-12)
    assert (found["solved_steps"], found["last_solved"], found["steps"]) == (10, 10, 50)
    assert (found["hold_solved_steps"], found["hold_window"]) == (3, [5, 7])


def test_the_angle_unwraps_past_a_whole_turn(policies):
    angle = np.linspace(0, 3 * np.pi, 40)
    planar = np.stack([np.cos(angle) + 2.0, np.sin(angle) - 1.0], axis=1)
    np.testing.assert_allclose(policies.unwrapped_angle(planar, np.array([2.0, -1.0])), angle)
