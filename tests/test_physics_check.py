"""The physics check (jose_gym.check) and ``jose check``: measures against independent
references, the check's own invariants, and the verb on a registered id and a custom env."""

from __future__ import annotations

import contextlib
import io
import json

import gymnasium as gym
import numpy as np
import pytest
import torch

import jose_gym  # noqa: F401  (registers the JoSE ids)
from jose_gym.body.finite_difference import finite_difference_input_matrix
from jose_gym.body.mujoco_access import BodyLayout, find_mujoco
from jose_gym.check import (
    ROWS,
    check_manifold,
    measures,
    restore_state,
    visit_policy_states,
    visit_states,
)
from jose_gym.cli import main
from jose_gym.dynamics import ControlAffineDynamics, save_dynamics
from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
from jose_gym.math.grassmann import frechet_mean
from jose_gym.pretrained import pretrained_path
from jose_gym.wrappers import find_jose_wrapper

FINGER = "JoSE-MuscleFinger-v0"
CUSTOM = "jose_gym.envs.muscle_finger:MuscleFingerReachEnv"
SMALL = ["--states", "3", "--ls-samples", "24", "--reach-samples", "16", "--no-progress"]


def _orthonormal(rng: np.random.Generator, m: int, k: int) -> np.ndarray:
    return np.linalg.qr(rng.standard_normal((m, k)))[0]


# --------------------------------------------------------------------------- the measures


def test_affine_input_matrix_recovers_a_known_linear_body():
    rng = np.random.default_rng(0)
    g, f = rng.standard_normal((3, 7)), rng.standard_normal(3)
    units = measures.play_like_commands(rng, 50, 7)
    assert np.allclose(measures.affine_input_matrix(units, f + units @ g.T), g, atol=1e-12)


def test_next_targets_equal_the_velocities_an_env_step_reaches():
    env = MuscleFingerReachEnv()
    layout = BodyLayout.from_env(env)
    visited = visit_states(env, layout, 3, stride=4, seed=11)
    units = measures.play_like_commands(np.random.default_rng(1), 4, layout.action_dim)
    restore_state(env, visited, 1)
    predicted = measures.next_targets(env, layout, units)
    for row, unit in zip(predicted, units, strict=True):
        restore_state(env, visited, 1)
        env.step((0.5 + 0.5 * unit).astype(np.float32))  # [0, 1] bounds: a = 0.5 + 0.5 u
        assert np.array_equal(row, find_mujoco(env)[1].qvel[list(layout.dof_ids)])


def test_least_squares_reference_near_the_centre_is_the_finite_difference_slope():
    env = MuscleFingerReachEnv()
    layout = BodyLayout.from_env(env)
    visited = visit_states(env, layout, 2, stride=5)
    restore_state(env, visited, 1)
    units = np.random.default_rng(0).uniform(-1e-3, 1e-3, (30, layout.action_dim))
    fitted = measures.least_squares_reference(env, layout, units)
    slope = finite_difference_input_matrix(env, layout)
    assert np.allclose(fitted, slope, rtol=2e-2, atol=1e-3 * np.abs(slope).max())


def test_distance_is_zero_on_the_oracles_span_and_one_on_an_orthogonal_one():
    rng = np.random.default_rng(2)
    g = rng.standard_normal((4, 5, 12))
    oracle = measures.top_subspaces(g, 4)
    rotated = oracle @ np.stack([_orthonormal(rng, 4, 4) for _ in range(4)])  # same spans
    assert np.allclose(measures.subspace_distance(rotated, oracle), 0.0, atol=1e-7)
    complement = np.stack([np.linalg.svd(o @ o.T)[0][:, 4:8] for o in oracle])  # span ⊥ oracle
    assert np.allclose(measures.subspace_distance(complement, oracle), 1.0, atol=1e-12)


def test_energy_is_one_for_the_whole_space_and_the_row_space_and_zero_off_it():
    rng = np.random.default_rng(3)
    g = rng.standard_normal((3, 4, 9))  # rank 4 of 9
    whole = np.broadcast_to(np.eye(9), (3, 9, 9)).copy()
    assert np.allclose(measures.energy_kept(g, whole), 1.0)
    row_space = measures.top_subspaces(g, 4)
    assert np.allclose(measures.energy_kept(g, row_space), 1.0)
    null = np.stack([np.linalg.svd(x)[2][4:7].T for x in g])
    assert np.allclose(measures.energy_kept(g, null), 0.0, atol=1e-12)


def test_leave_one_out_static_is_not_fitted_on_its_own_state():
    lines = [np.array([[np.cos(a)], [np.sin(a)]]) for a in np.radians([0.0, 0.0, 60.0])]
    spans = np.stack(lines)  # three lines in the plane, the last one apart
    static = measures.leave_one_out_static(spans)
    assert measures.subspace_distance(static[2:], spans[:1])[0] < 1e-7  # the others' mean: 0°
    for s in range(3):
        others = frechet_mean(torch.as_tensor(np.delete(spans, s, axis=0))).numpy()
        assert measures.subspace_distance(static[s : s + 1], others[None])[0] < 1e-7
    in_sample = frechet_mean(torch.as_tensor(spans)).numpy()[None]  # leans towards 60°
    own = measures.subspace_distance(static[2:], spans[2:])[0]
    assert measures.subspace_distance(in_sample, spans[2:])[0] < own - 0.05


def test_other_state_distance_is_the_mean_over_every_other_state():
    rng = np.random.default_rng(4)
    bases = np.stack([_orthonormal(rng, 7, 2) for _ in range(5)])
    oracle = np.stack([_orthonormal(rng, 7, 2) for _ in range(5)])
    expected = [
        np.mean([measures.subspace_distance(bases[t : t + 1], oracle[s : s + 1])[0]
                 for t in range(5) if t != s])
        for s in range(5)
    ]  # fmt: skip
    assert np.allclose(measures.other_state_distance(bases, oracle), expected)
    assert not np.any(measures.other_state_index(5) == np.arange(5))


def test_reach_is_half_the_logdet_of_the_floored_covariance():
    targets = np.random.default_rng(5).standard_normal((40, 3)) * [1.0, 0.1, 0.01]
    floor = 1e-2
    expected = 0.5 * np.linalg.slogdet(np.cov(targets.T) + floor * np.eye(3))[1]
    got = measures.reach_nats(measures.velocity_spectrum(targets), floor)
    assert got == pytest.approx(expected, rel=1e-12)


# --------------------------------------------------------------------------- the check


@pytest.fixture(scope="module")
def finger_check():
    env = gym.make(FINGER, pretrained=True)
    return env, check_manifold(env, states=4, ls_samples=30, reach_samples=24, seed=3)


def test_the_check_scores_the_oracle_exactly_and_the_random_subspace_at_zero(finger_check):
    _, check = finger_check
    assert np.allclose(check.distance["oracle"], 0.0, atol=1e-7)
    assert np.allclose(check.energy["oracle"], 1.0)  # k = 3 = DoFs: the whole row space
    assert np.allclose(check.reach_normalised("random"), 0.0)
    assert np.allclose(check.reach_normalised("oracle"), 1.0)
    assert check.distance["random"].mean() > 0.4
    assert np.all((check.energy["manifold"] > 0) & (check.energy["manifold"] <= 1 + 1e-12))
    static = check.subspaces["static"]
    assert np.all(measures.subspace_distance(static, check.subspaces["oracle"]) > 1e-3)


def test_the_check_measures_the_wrappers_own_manifold(finger_check):
    env, check = finger_check
    wrapper = find_jose_wrapper(env)
    restore_state(wrapper.env, check.states, 2)
    assert np.allclose(check.subspaces["manifold"][2], wrapper.precoder(), atol=1e-6)
    assert check.settings["latent_scale"] == wrapper.manifold.action_map.latent_scale


def test_the_check_is_reproducible_and_its_reports_are_complete(finger_check, tmp_path):
    env, check = finger_check
    again = check_manifold(env, states=4, ls_samples=30, reach_samples=24, seed=3)
    for row in check.distance:
        assert np.array_equal(check.distance[row], again.distance[row])
        assert np.array_equal(check.energy[row], again.energy[row])
    assert np.array_equal(check.spectra["manifold"], again.spectra["manifold"])
    payload = json.loads(check.to_json())
    assert set(payload["summary"]) == set(payload["rows"])
    assert len(payload["per_state"]["manifold"]["reach"]) == 4
    text = check.markdown()
    assert "| the manifold (its basis at each state) |" in text and "Manifold − static" in text
    assert check.plot(tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"


def test_policy_states_are_the_states_a_rollout_of_the_policy_passes_through():
    env = gym.make(FINGER, pretrained=True)
    raw = env.unwrapped.raw_env
    layout = BodyLayout.from_env(raw)
    rng = np.random.default_rng(4)
    latents = rng.uniform(-1, 1, (500, 3)).astype(np.float32)
    steps = iter(range(10**6))

    def act(obs):  # an open-loop policy, replayed below by hand
        return latents[next(steps)]

    visited = visit_policy_states(env, act, layout, episodes=2, stride=7, seed=5)
    assert visited.episode.tolist() == [0] * 14 + [1] * 14  # steps 7 ... 98 of 100
    assert visited.step.tolist() == list(range(7, 99, 7)) * 2
    expected, t = [], 0
    for episode in range(2):
        env.reset(seed=5 + episode)
        for step in range(100):
            if step and step % 7 == 0:
                expected.append(find_mujoco(raw)[1].qpos.copy())
            env.step(latents[t])
            t += 1
    assert np.array_equal(visited.physics[:, :3], np.stack(expected))
    restore_state(raw, visited, 20)
    assert np.array_equal(find_mujoco(raw)[1].qpos, expected[20])


def test_the_check_at_given_states_equals_the_check_at_the_same_states_of_play(finger_check):
    env, check = finger_check
    layout = BodyLayout.from_env(env.unwrapped.raw_env)
    states = visit_states(env.unwrapped.raw_env, layout, 4, stride=6, seed=1000, horizon=100)
    again = check_manifold(env, visited=states, ls_samples=30, reach_samples=24, seed=3)
    assert np.array_equal(again.states.physics, check.states.physics)
    for row in check.distance:
        assert np.array_equal(check.distance[row], again.distance[row], equal_nan=True)
    assert np.array_equal(check.spectra["static"], again.spectra["static"])
    assert "given states (1 episode(s) given by the caller)" in again.markdown()


def test_a_static_basis_is_scored_like_the_manifold_frozen_there(finger_check):
    env, check = finger_check
    frozen = check.subspaces["manifold"][1]  # the manifold's own basis at state 1
    again = check_manifold(
        env,
        visited=check.states,
        static_bases={"frozen": frozen},
        ls_samples=30,
        reach_samples=24,
        seed=3,
    )
    assert list(again.rows)[-1] == "frozen" and "frozen" in again.summary()
    assert again.distance["frozen"][1] == pytest.approx(again.distance["manifold"][1], abs=1e-9)
    assert again.energy["frozen"][1] == pytest.approx(again.energy["manifold"][1], abs=1e-9)
    assert np.allclose(again.spectra["frozen"][1], again.spectra["manifold"][1], rtol=1e-9)
    assert not np.allclose(again.spectra["frozen"][0], again.spectra["manifold"][0], rtol=1e-3)
    assert "| static: frozen (given) |" in again.markdown()
    assert set(json.loads(again.to_json())["summary"]) == set(ROWS) | {"frozen"}
    # the manifold against a given basis, paired over states: the per-state differences' mean
    assert again.given_bases() == ("frozen",)
    versus = again.versus_static("frozen")
    rows = again.per_state()
    gap = rows["manifold"]["reach_normalised"] - rows["frozen"]["reach_normalised"]
    assert versus["reach_normalised"][0] == pytest.approx(float(np.mean(gap)), abs=1e-12)
    assert versus != again.versus_static()  # not the leave-one-out static row's
    assert "Manifold − frozen (given), paired over states" in again.markdown()
    assert json.loads(again.to_json())["manifold_minus_given"]["frozen"]["distance"][0] == (
        pytest.approx(versus["distance"][0])
    )
    with pytest.raises(ValueError, match="no static row 'oracle'"):
        again.versus_static("oracle")


def test_given_states_and_static_bases_are_checked():
    finger = gym.make(FINGER, pretrained=True)
    layout = BodyLayout.from_env(finger.unwrapped.raw_env)
    states = visit_states(finger.unwrapped.raw_env, layout, 3, stride=5)
    small = {"ls_samples": 30, "reach_samples": 8}
    with pytest.raises(ValueError, match="not both"):
        check_manifold(finger, states=3, visited=states, **small)
    with pytest.raises(ValueError, match=r"pass an \[7, 3\] basis"):
        check_manifold(finger, visited=states, static_bases={"x": np.eye(7)[:, :2]}, **small)
    with pytest.raises(ValueError, match="non-finite"):
        check_manifold(finger, visited=states, static_bases={"x": np.full((7, 3), np.nan)}, **small)
    with pytest.raises(ValueError, match="rename it"):
        check_manifold(finger, visited=states, static_bases={"static": np.eye(7)[:, :3]}, **small)
    pen = gym.make("JoSE-PenTwirl-Muscles-v0")
    pen_states = visit_states(pen, BodyLayout.from_env(pen), 3, stride=3)
    with pytest.raises(ValueError, match="record them on this env"):
        check_manifold(finger, visited=pen_states, **small)
    with pytest.raises(ValueError, match="smaller stride"):
        visit_policy_states(finger, lambda obs: np.zeros(3, np.float32), layout, stride=500)


def test_check_errors_say_what_to_do():
    finger = gym.make(FINGER, pretrained=True)
    with pytest.raises(ValueError, match=r"states must be an int >= 3"):
        check_manifold(finger, states=2, ls_samples=30, reach_samples=8)
    with pytest.raises(ValueError, match="more commands"):
        check_manifold(finger, states=3, ls_samples=7, reach_samples=8)
    with pytest.raises(ValueError, match="another body"):
        check_manifold(gym.make("JoSE-PenTwirl-Muscles-v0"), finger, states=3)
    with pytest.raises(TypeError, match="MuJoCo env"):
        check_manifold(gym.make("CartPole-v1"), finger, states=3)
    with pytest.raises(TypeError, match="needs a manifold"):
        check_manifold(MuscleFingerReachEnv(), states=3)


# --------------------------------------------------------------------------- jose check


def _jose(*argv: str) -> tuple[int, str]:
    with contextlib.redirect_stdout(io.StringIO()) as out:
        code = main(["check", *argv])
    return code, out.getvalue()


@pytest.mark.parametrize("source", [(), ("--pretrained",)], ids=["default", "--pretrained"])
def test_jose_check_on_a_registered_id_with_its_shipped_manifold(tmp_path, source):
    """The shipped manifold is the default; ``--pretrained`` (the old way to ask) still works."""
    code, text = _jose(FINGER, *source, *SMALL, "--out", str(tmp_path))
    assert code == 0
    assert "| per-state oracle (top-k row space of the LS reference) | 0.000 ± 0.000 |" in text
    payload = json.loads((tmp_path / "check.json").read_text())
    assert payload["rank"] == 3 and payload["settings"]["states"] == 3
    assert payload["context"]["checkpoint"].endswith("musclefinger_rank3.pt")
    assert (tmp_path / "check.png").stat().st_size > 0
    assert (tmp_path / "check.md").read_text().startswith("# Physics check")


def test_jose_check_on_a_custom_env_class_and_checkpoint(tmp_path):
    torch.manual_seed(0)
    model = ControlAffineDynamics(13, 3, 7, rank=2, hidden_sizes=(16,), dropout=(0.1,))
    path = save_dynamics(model, tmp_path / "finger.pt")
    code, text = _jose("--env", CUSTOM, "--dynamics", str(path), *SMALL, "--out", str(tmp_path))
    assert code == 0
    assert "MuscleFingerReachEnv, finger.pt" in text
    payload = json.loads((tmp_path / "check.json").read_text())
    assert payload["rank"] == 2 and payload["context"]["env"] == "MuscleFingerReachEnv"


def test_jose_check_at_a_trained_runs_states(tmp_path):
    """``--states-of RUN``: the check runs at the states of the run's deterministic episode, one
    every ``--stride`` steps, not at play's; the report and check.json say so."""
    run = tmp_path / "sac-s0"
    train = [
        "train", FINGER, "--algo", "sac", "--steps", "150", "--learning-starts", "100",
        "--batch-size", "16", "--hidden", "16", "--eval-freq", "0", "--no-progress",
        "--out", str(run),
    ]  # fmt: skip
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(train) == 0
    small = ["--ls-samples", "24", "--reach-samples", "16", "--no-progress"]
    code, text = _jose(
        FINGER, "--states-of", str(run), "--stride", "25", *small, "--out", str(tmp_path / "at")
    )
    assert code == 0, text
    assert "given states (1 episode(s) given by the caller)" in text
    at = json.loads((tmp_path / "at" / "check.json").read_text())
    assert at["context"]["states_of"] == str(run)
    assert at["states"]["step"] == [25, 50, 75]  # it truncates at step 100, not kept
    code, _ = _jose(
        FINGER, "--states-of", str(run), "--stride", "25", "--episodes", "2", *small,
        "--out", str(tmp_path / "two"),
    )  # fmt: skip
    two = json.loads((tmp_path / "two" / "check.json").read_text())
    assert code == 0 and two["states"]["step"] == [25, 50, 75] * 2
    assert two["states"]["episode"] == [0, 0, 0, 1, 1, 1]
    code, _ = _jose(
        FINGER, "--stride", "25", "--states", "4", *small, "--out", str(tmp_path / "play")
    )
    play = json.loads((tmp_path / "play" / "check.json").read_text())
    assert code == 0 and play["context"]["states_of"] is None
    assert at["per_state"]["manifold"]["distance"] != play["per_state"]["manifold"]["distance"]


def test_a_shipped_manifolds_static_subspaces_join_its_check_at_their_rank(tmp_path):
    from jose_gym.cli.check import _shipped_static_bases

    keyturn = pretrained_path("keyturn_rank15")
    bases = _shipped_static_bases(keyturn, 15)
    assert set(bases) == {"frechet", "pca"} and all(b.shape == (39, 15) for b in bases.values())
    assert _shipped_static_bases(keyturn, 9) == {}  # another rank: none fits
    assert _shipped_static_bases(pretrained_path("musclefinger_rank3"), 3) == {}  # none ships
    copy = tmp_path / "keyturn_rank15.pt"
    copy.write_bytes(keyturn.read_bytes())
    assert _shipped_static_bases(copy, 15) == {}  # a user's file of the same name is not shipped


def test_jose_check_refuses_bad_command_lines_with_a_reason(tmp_path, capsys):
    full = ControlAffineDynamics(13, 3, 7, rank=None, hidden_sizes=(8,), dropout=(0.1,))
    full_path = save_dynamics(full, tmp_path / "full.pt")
    cases = [
        ((FINGER, "--env", CUSTOM, "--pretrained"), "not both"),
        (("--pretrained",), "give a TASK"),
        (("CartPole-v1",), "no pretrained manifold ships"),
        (("--env", CUSTOM, "--pretrained"), "--pretrained needs a registered TASK"),
        (("--env", "no_such_module:Env", "--dynamics", str(full_path)), "cannot import"),
        (("--env", CUSTOM, "--dynamics", str(full_path)), "--rank K"),
        ((FINGER, "--dynamics", str(pretrained_path("pentwirl_rank15"))), "--dynamics"),
        ((FINGER, "--pretrained", "--states", "2"), ">= 3"),
        (("--env", CUSTOM, "--dynamics", str(full_path), "--states-of", "r"), "give its TASK"),
        ((FINGER, "--states-of", str(tmp_path / "no-run")), "--states-of"),
        ((FINGER, "--states-of", str(tmp_path / "no-run"), "--states", "5"), "drop --states"),
        ((FINGER, "--episodes", "2"), "--states-of RUN"),
    ]
    for argv, message in cases:
        code, _ = _jose(*argv, "--no-progress", "--out", str(tmp_path / "out"))
        error = capsys.readouterr().err
        assert code == 2, argv
        assert message in error, (argv, error)
