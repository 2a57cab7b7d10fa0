"""Tests of jose_gym.analysis and ``jose analyze``: the maths against independent references,
the contact label on a hand-made MuJoCo body, and every subcommand end to end (tiny sizes)."""

from __future__ import annotations

import contextlib
import io
import json
import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch
from gymnasium import spaces

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.analysis import collect_rollouts
from jose_gym.analysis.calibration import calibration_numbers
from jose_gym.analysis.checkpoints import analysis_rank, resolve_checkpoint, shipped_checkpoint
from jose_gym.analysis.contact import contact_table
from jose_gym.analysis.contacts import contact_switches, fingertip_bodies, fingertip_contacts
from jose_gym.analysis.episode import analyze_episode, frechet_summary, subspace_path
from jose_gym.analysis.predictive import manifold_bases, predictive_stats, subspace_uncertainty
from jose_gym.analysis.report import json_ready
from jose_gym.analysis.stats import bootstrap_pearson, group_summary, pearson_r, welch_test
from jose_gym.analysis.training import (
    analyze_training,
    find_snapshots,
)
from jose_gym.body.mujoco_access import BodyLayout
from jose_gym.cli import main
from jose_gym.dynamics import ControlAffineDynamics, save_dynamics
from jose_gym.experiments.run_directory import DYNAMICS_SNAPSHOTS_DIR, dynamics_snapshot_name

FINGER = "JoSE-MuscleFinger-Muscles-v0"
FINGER_SIZES = {"state_dim": 13, "target_dim": 3, "action_dim": 7}

# ----------------------------------------------------------------------------- statistics


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pearson_r_matches_numpy_corrcoef(seed):
    rng = np.random.default_rng(seed)
    x = rng.lognormal(size=300)
    y = 0.3 * x + rng.normal(size=300)
    assert pearson_r(x, y) == pytest.approx(np.corrcoef(x, y)[0, 1], abs=1e-12)


def test_pearson_r_recovers_a_planted_correlation_and_the_ci_covers_it():
    rng = np.random.default_rng(0)
    rho, n = 0.6, 20_000
    x, noise = rng.normal(size=(2, n))
    y = rho * x + math.sqrt(1 - rho**2) * noise
    ci = bootstrap_pearson(x, y, n_boot=300, seed=1)
    assert ci["r"] == pytest.approx(rho, abs=0.02)
    assert ci["low"] < rho < ci["high"]
    # the width is about 2 * 1.96 * (1 - rho^2) / sqrt(n) for a bivariate normal
    assert ci["high"] - ci["low"] == pytest.approx(2 * 1.96 * (1 - rho**2) / math.sqrt(n), rel=0.3)


def test_episode_bootstrap_is_wider_when_episodes_share_offsets():
    rng = np.random.default_rng(3)
    groups = np.repeat(np.arange(20), 50)
    shared = rng.normal(size=20)[groups]  # one offset per episode, in both x and y
    x = shared + 0.3 * rng.normal(size=groups.size)
    y = shared + 0.3 * rng.normal(size=groups.size)
    pairs = bootstrap_pearson(x, y, n_boot=300, seed=0)
    episodes = bootstrap_pearson(x, y, groups=groups, n_boot=300, seed=0)
    assert episodes["r"] == pairs["r"]
    assert episodes["high"] - episodes["low"] > 2 * (pairs["high"] - pairs["low"])


def test_episode_bootstrap_of_one_episode_gives_no_interval():
    # one cluster: every resample is the sample itself; [r, r] would claim certainty
    rng = np.random.default_rng(4)
    x = rng.normal(size=200)
    y = x + rng.normal(size=200)
    one = bootstrap_pearson(x, y, groups=np.zeros(200), n_boot=50, seed=0)
    assert one["r"] == pytest.approx(pearson_r(x, y))
    assert math.isnan(one["low"]) and math.isnan(one["high"])
    two = bootstrap_pearson(x, y, groups=np.arange(200) // 100, n_boot=50, seed=0)
    assert two["low"] < two["high"]
    numbers = calibration_numbers(x**2, y**2, x**2, np.zeros(200), n_boot=20)
    assert json_ready(numbers["pearson_episodes"])["low"] is None  # null in the JSON
    assert math.isfinite(numbers["pearson"]["low"])  # the transitions' interval stays


def test_group_summary_and_welch_against_closed_forms():
    rng = np.random.default_rng(0)
    a, b = rng.normal(1.0, 2.0, 40), rng.normal(0.0, 1.0, 60)
    summary = group_summary(a)
    assert summary["sem"] == pytest.approx(np.std(a, ddof=1) / math.sqrt(40))
    assert summary["count"] == 40 and summary["median"] == pytest.approx(np.median(a))
    welch = welch_test(a, b)
    se = math.sqrt(a.var(ddof=1) / 40 + b.var(ddof=1) / 60)
    assert welch["se"] == pytest.approx(se) and welch["t"] == pytest.approx(
        (a.mean() - b.mean()) / se
    )
    assert math.isnan(group_summary([])["mean"]) and group_summary([])["count"] == 0


def test_contact_table_groups_by_the_label():
    errors = np.array([1.0, 2.0, 3.0, 10.0, 20.0])
    switch = np.array([False, False, False, True, True])
    table = contact_table(errors, switch)
    assert table["groups"]["switch"]["mean"] == 15.0 and table["groups"]["switch"]["count"] == 2
    assert table["groups"]["no_switch"]["mean"] == 2.0
    assert table["groups"]["no_switch"]["std"] == pytest.approx(1.0)
    assert table["switch_fraction"] == pytest.approx(0.4)
    assert table["difference"]["difference"] == pytest.approx(13.0)


def test_calibration_numbers_correlate_u_and_its_epistemic_part_with_the_error():
    rng = np.random.default_rng(0)
    u = rng.lognormal(size=500)
    e = u * rng.lognormal(sigma=0.3, size=500)
    epistemic = rng.lognormal(size=500)  # unrelated to the error
    numbers = calibration_numbers(u, e, epistemic, np.arange(500) // 25, n_boot=100)
    assert numbers["pearson"]["r"] == pytest.approx(np.corrcoef(u, e)[0, 1], abs=1e-12)
    assert numbers["pearson_episodes"]["r"] == numbers["pearson"]["r"]
    r_epistemic = numbers["pearson_epistemic"]["r"]
    assert r_epistemic == pytest.approx(np.corrcoef(epistemic, e)[0, 1], abs=1e-12)
    assert abs(r_epistemic) < 0.15 < numbers["pearson"]["r"]
    assert numbers["spearman"] == pytest.approx(
        np.corrcoef(np.argsort(np.argsort(u)), np.argsort(np.argsort(e)))[0, 1], abs=1e-12
    )
    assert numbers["episodes"] == 20 and numbers["n"] == 500


def test_json_ready_makes_strict_json():
    value = json_ready({"a": np.float32(np.nan), "b": np.arange(2), "c": (np.bool_(True),)})
    assert json.loads(json.dumps(value, allow_nan=False)) == {"a": None, "b": [0, 1], "c": [True]}


# ----------------------------------------------------------------------------- Grassmannian


def _planted_pair(angles, m, seed=0):
    """Two k-subspaces of R^m with the given principal angles."""
    q = np.linalg.qr(np.random.default_rng(seed).normal(size=(m, m)))[0]
    k = len(angles)
    a = q[:, :k]
    b = np.cos(angles) * q[:, :k] + np.sin(angles) * q[:, k : 2 * k]
    return a, b


def test_frechet_variance_is_zero_for_identical_subspaces():
    a, _ = _planted_pair([0.2, 0.5], 6)
    rotated = a @ np.array([[0.6, -0.8], [0.8, 0.6]])  # another basis of the same subspace
    summary = frechet_summary(np.stack([a, rotated, a]))
    assert summary["variance"] == pytest.approx(0.0, abs=1e-12)
    assert np.trace(summary["mean"].T @ a @ a.T @ summary["mean"]) == pytest.approx(2.0)


def test_frechet_variance_of_a_planted_pair_is_the_sum_of_half_angle_sines():
    angles = np.array([0.3, 1.1])
    a, b = _planted_pair(angles, 5)
    summary = frechet_summary(np.stack([a, b]))
    assert summary["variance"] == pytest.approx(np.sum(np.sin(angles / 2) ** 2), abs=1e-12)
    assert summary["normalized_spread"] == pytest.approx(
        math.sqrt(np.sum(np.sin(angles / 2) ** 2)) / math.sqrt(2)
    )
    # the mean bisects each principal pair: equally far from both
    path = subspace_path(np.stack([a, b]), np.array([0]))
    assert path["to_mean"][0] == pytest.approx(path["to_mean"][1], abs=1e-12)
    assert path["step_distances"][0] == pytest.approx(
        math.sqrt(np.sum(np.sin(angles) ** 2) / 2), abs=1e-12
    )
    assert path["participation"].sum() == pytest.approx(2.0)


# ----------------------------------------------------------------------------- contacts

_BALL_XML = """
<mujoco>
  <option timestep="0.01" gravity="0 0 0"/>
  <worldbody>
    <geom name="floor" type="plane" size="1 1 0.1"/>
    <body name="ball" pos="0 0 0">
      <joint name="height" type="slide" axis="0 0 1" range="-1 2"/>
      <geom name="ball" type="sphere" size="0.05"/>
      <site name="IFtip" pos="0 0 0.05"/>
    </body>
    <body name="box" pos="0.5 0 0.045">
      <joint name="box" type="slide" axis="1 0 0"/>
      <geom type="box" size="0.05 0.05 0.05"/>
    </body>
  </worldbody>
  <actuator><motor joint="height" ctrlrange="-1 1"/></actuator>
</mujoco>
"""
RADIUS = 0.05


class _KinematicBall(gym.Env):
    """A ball whose height follows a schedule step by step (the commands are ignored); some
    steps blow up (NaN velocity), as MuJoCo divergence does. A box rests on the floor."""

    def __init__(self, heights, blow_ups=()):
        self.model = mujoco.MjModel.from_xml_string(_BALL_XML)
        self.data = mujoco.MjData(self.model)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (4,), np.float64)
        self.heights, self.blow_ups, self.t = list(heights), set(blow_ups), 0

    def _obs(self):
        return np.concatenate([self.data.qpos, self.data.qvel])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.data.qpos[0], self.data.qvel[0] = 0.3, 0.0
        mujoco.mj_forward(self.model, self.data)
        return self._obs(), {}

    def step(self, action):
        self.data.qpos[0] = self.heights[self.t]
        self.data.qvel[0] = np.nan if self.t in self.blow_ups else 0.1 * self.t
        self.t += 1
        mujoco.mj_forward(self.model, self.data)
        return self._obs(), 0.0, False, False, {}


def test_fingertip_rule_finds_the_body_of_a_tip_site_and_only_it():
    model = mujoco.MjModel.from_xml_string(_BALL_XML)
    tips = fingertip_bodies(model)
    assert [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(b)) for b in tips] == ["ball"]
    data = mujoco.MjData(model)
    for height, touching in ((0.3, False), (0.049, True), (0.051, False), (-0.01, True)):
        data.qpos[0] = height
        assert fingertip_contacts(model, data, tips).tolist() == [touching]
    # the box always touches the floor, but it is no fingertip
    both = fingertip_bodies(model, ["ball", "box"])
    data.qpos[0] = 0.3
    assert fingertip_contacts(model, data, both).tolist() == [False, True]
    with pytest.raises(ValueError, match="not a body of this model; pick among"):
        fingertip_bodies(model, ["distph9"])


def test_myohand_fingertips_are_the_five_distal_phalanges():
    env = gym.make("JoSE-PenTwirl-Muscles-v0")
    model = env.unwrapped.model
    names = [
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(b)) for b in fingertip_bodies(model)
    ]
    assert sorted(names) == ["distal_thumb", "distph2", "distph3", "distph4", "distph5"]
    env.close()


def test_contact_switch_label_on_a_ball_with_known_contacts():
    heights = [0.2, 0.04, 0.03, 0.2, 0.2, 0.01, 0.02, 0.3, 0.01, 0.2]
    blow_ups = {7}  # step 7 is dropped; the env is reset to 0.3 (out of contact)
    env = _KinematicBall(heights, blow_ups)
    layout = BodyLayout.from_env(env, actuators="all")
    rollouts = collect_rollouts(env, steps=len(heights) - 1, layout=layout, seed=0)
    # the expected transitions, by hand: (height before, height after) of each kept step
    expected, before = [], 0.3
    for t, after in enumerate(heights):
        if t in blow_ups:
            before = 0.3
            continue
        expected.append((before, after))
        before = after
    assert len(rollouts) == len(expected) and rollouts.dropped == 1
    assert rollouts.fingertips == ("ball",)
    np.testing.assert_allclose(rollouts.states[:, 0], [b for b, _ in expected], atol=1e-7)
    np.testing.assert_allclose(rollouts.next_states[:, 0], [a for _, a in expected], atol=1e-7)
    touching_before = [b < RADIUS for b, _ in expected]
    touching_after = [a < RADIUS for _, a in expected]
    assert rollouts.contacts_before[:, 0].tolist() == touching_before
    assert rollouts.contacts_after[:, 0].tolist() == touching_after
    switch = [x != y for x, y in zip(touching_before, touching_after, strict=True)]
    assert rollouts.contact_switch.tolist() == switch
    assert switch == [False, True, False, True, False, True, False, True, True]
    assert rollouts.episodes.tolist() == [0] * 7 + [1] * 2  # the drop started episode 1
    assert rollouts.steps.tolist() == [0, 1, 2, 3, 4, 5, 6, 0, 1]
    np.testing.assert_allclose(
        rollouts.targets[:, 0], [0.1 * t for t in (0, 1, 2, 3, 4, 5, 6, 8, 9)], rtol=1e-6
    )
    assert rollouts.consecutive_pairs().tolist() == [0, 1, 2, 3, 4, 5, 7]


def test_contact_switches_needs_matching_shapes():
    with pytest.raises(ValueError, match=r"\[N, n_tips\]"):
        contact_switches(np.zeros((3, 2), bool), np.zeros((3, 1), bool))


# ----------------------------------------------------------------------------- the model


def _model(rank=2, dropout=0.2, seed=0, **sizes):
    torch.manual_seed(seed)
    sizes = sizes or FINGER_SIZES
    return ControlAffineDynamics(**sizes, rank=rank, hidden_sizes=(16,), dropout=(dropout,))


def test_predictive_stats_match_a_direct_computation():
    model = _model(rank=None)
    rng = np.random.default_rng(0)
    s = rng.normal(size=(20, 13)).astype(np.float32)
    a = rng.uniform(-1, 1, (20, 7)).astype(np.float32)
    y = rng.normal(size=(20, 3)).astype(np.float32)
    stats = predictive_stats(model, s, a, y, n_samples=30, seed=5, batch_size=8)
    torch.manual_seed(5)  # the same masks, drawn batch by batch
    means, noise = [], []
    with torch.no_grad():
        for start in range(0, 20, 8):
            p = model.sample_params(torch.from_numpy(s[start : start + 8]), 30)
            g, f = p.input_matrix.numpy(), p.drift.numpy()
            means.append(f + np.einsum("kbnm,bm->kbn", g, a[start : start + 8]))
            noise.append(p.noise_var.numpy())
    mu, var = np.concatenate(means, axis=1), np.concatenate(noise, axis=1)
    np.testing.assert_allclose(stats.error, ((mu.mean(0) - y) ** 2).mean(-1), rtol=1e-4)
    np.testing.assert_allclose(stats.epistemic, mu.var(0).mean(-1), rtol=1e-3, atol=1e-9)
    np.testing.assert_allclose(stats.aleatoric, var.mean(axis=(0, 2)), rtol=1e-5)
    np.testing.assert_allclose(stats.uncertainty, stats.epistemic + stats.aleatoric)
    # u is the paper's formula: the mixture's variance, as ControlAffineDynamics.predict gives
    torch.manual_seed(5)
    with torch.no_grad():
        parts = [
            model.predict(
                torch.from_numpy(s[i : i + 8]), torch.from_numpy(a[i : i + 8]), n_samples=30
            )[1]
            for i in range(0, 20, 8)
        ]
    np.testing.assert_allclose(stats.uncertainty, torch.cat(parts).mean(-1).numpy(), rtol=1e-4)


def test_without_dropout_uncertainty_is_zero_and_the_error_deterministic():
    model = _model(rank=2, dropout=0.0)
    rng = np.random.default_rng(1)
    s, a, y = rng.normal(size=(10, 13)), rng.uniform(-1, 1, (10, 7)), rng.normal(size=(10, 3))
    s, a, y = (x.astype(np.float32) for x in (s, a, y))
    stats = predictive_stats(model, s, a, y, n_samples=5)
    assert np.abs(stats.epistemic).max() < 1e-12
    np.testing.assert_allclose(stats.uncertainty, stats.aleatoric)
    with torch.no_grad():
        mean, _ = model.predict(torch.from_numpy(s), torch.from_numpy(a), n_samples=None)
    np.testing.assert_allclose(stats.error, ((mean.numpy() - y) ** 2).mean(-1), rtol=1e-5)
    assert np.abs(subspace_uncertainty(model, s, n_samples=5)).max() < 1e-10
    spread = subspace_uncertainty(_model(rank=2, dropout=0.5), s, n_samples=10)
    assert (spread > 1e-4).all() and (spread <= 2.0).all()  # min(k, m - k) = 2


def test_manifold_bases_are_orthonormal_and_span_the_model_manifold():
    states = np.random.default_rng(0).normal(size=(6, 13)).astype(np.float32)
    for model, rank in ((_model(rank=2), None), (_model(rank=None), 2)):
        theta = manifold_bases(model, states, rank=rank)
        assert theta.shape == (6, 7, 2)
        np.testing.assert_allclose(
            theta.transpose(0, 2, 1) @ theta, np.repeat(np.eye(2)[None], 6, 0), atol=1e-6
        )
        with torch.no_grad():
            ref = model.precoder(torch.from_numpy(states), rank=rank).double().numpy()
        ref_q = np.linalg.qr(ref)[0]
        np.testing.assert_allclose(
            theta @ theta.transpose(0, 2, 1), ref_q @ ref_q.transpose(0, 2, 1), atol=1e-5
        )
    with pytest.raises(ValueError, match="needs its rank"):
        manifold_bases(_model(rank=None), states)


@pytest.fixture(scope="module")
def finger_rollouts():
    env = gym.make(FINGER)
    rollouts = collect_rollouts(env, episodes=2, seed=3)
    env.close()
    return rollouts


def test_finger_rollouts_are_whole_seeded_episodes(finger_rollouts):
    assert len(finger_rollouts) == 200 and finger_rollouts.n_episodes == 2
    assert finger_rollouts.muscles[3] == "fdp" and finger_rollouts.dofs == ("mcp", "pip", "dip")
    assert np.abs(finger_rollouts.actions).max() <= 1.0
    # sequential: each next state is the following row's state within an episode
    pairs = finger_rollouts.consecutive_pairs()
    assert pairs.size == 198
    np.testing.assert_array_equal(
        finger_rollouts.next_states[pairs], finger_rollouts.states[pairs + 1]
    )
    env = gym.make(FINGER)
    again = collect_rollouts(env, episodes=2, seed=3)
    np.testing.assert_array_equal(again.states, finger_rollouts.states)


def test_latent_rollouts_send_commands_on_the_manifold(finger_rollouts):
    model = _model(rank=2)
    env = gym.make(FINGER)
    rollouts = collect_rollouts(env, steps=50, policy="latent", dynamics=model, seed=0)
    assert len(rollouts) == 50 and rollouts.policy == "latent"
    # a = tanh-squashed theta z in unit coordinates: inside the box, not constant
    assert np.abs(rollouts.actions).max() <= 1.0 and rollouts.actions.std(axis=0).min() > 0
    with pytest.raises(ValueError, match="dynamics=MODEL"):
        collect_rollouts(env, steps=5, policy="latent")
    with pytest.raises(ValueError, match="one"):
        collect_rollouts(env, steps=5, episodes=1)


def test_movement_is_zero_for_a_state_independent_model(finger_rollouts):
    constant = _model(rank=None)
    with torch.no_grad():
        constant.linears[0].weight.zero_()  # the hidden layer, hence G, ignores the state
    report = analyze_episode(constant, finger_rollouts, rank=2)
    assert report.numbers["movement"]["mean"] == pytest.approx(0.0, abs=1e-12)
    assert report.numbers["frechet_variance"] == pytest.approx(0.0, abs=1e-10)
    moving = analyze_episode(_model(rank=None), finger_rollouts, rank=2)
    assert moving.numbers["movement"]["mean"] > 1e-3
    assert moving.numbers["movement"]["count"] == 198
    loadings = np.asarray(moving.numbers["loadings"])
    assert loadings.shape == (7, 2)
    assert sum(moving.numbers["participation"].values()) == pytest.approx(2.0)


# ----------------------------------------------------------------------------- snapshots


def test_find_snapshots_orders_steps_and_names_misnamed_files(tmp_path):
    model = _model()
    folder = tmp_path / "run" / DYNAMICS_SNAPSHOTS_DIR
    for step in (2000, 0, 1000):
        save_dynamics(model, folder / dynamics_snapshot_name(step))
    (folder / ".step_000003000.pt.abc.tmp").write_bytes(b"")  # an atomic-write temporary
    found = find_snapshots(tmp_path / "run")
    assert [s for s, _ in found] == [0, 1000, 2000]
    assert found == find_snapshots(folder)
    (folder / "step_12.pt").write_bytes(b"")
    with pytest.raises(ValueError, match="9 digits zero-padded"):
        find_snapshots(folder)
    with pytest.raises(ValueError, match="no dynamics snapshot"):
        find_snapshots(tmp_path)
    with pytest.raises(ValueError, match="neither a run directory"):
        find_snapshots(tmp_path / "missing")


def test_training_uncertainties_vanish_without_dropout(tmp_path, finger_rollouts):
    run = tmp_path / "run"
    save_dynamics(_model(dropout=0.5), run / DYNAMICS_SNAPSHOTS_DIR / dynamics_snapshot_name(0))
    save_dynamics(_model(dropout=0.0), run / DYNAMICS_SNAPSHOTS_DIR / dynamics_snapshot_name(500))
    report = analyze_training([run], finger_rollouts.first_episodes(1), n_samples=8)
    first, last = report.numbers["runs"][0]["points"]
    assert (first["step"], last["step"]) == (0, 500)
    assert first["epistemic"]["mean"] > 1e-4 and first["subspace"]["mean"] > 1e-4
    assert last["epistemic"]["mean"] < 1e-12 and last["subspace"]["mean"] < 1e-10
    assert last["predictive"]["mean"] > 0  # u keeps the predicted noise


# ----------------------------------------------------------------------------- checkpoints


def test_resolve_checkpoint_by_task_name_and_path(tmp_path):
    assert resolve_checkpoint(None, "JoSE-Baoding-v0").name == "baoding_rank15.pt"
    assert resolve_checkpoint("keyturn_rank15", "KeyTurn").name == "keyturn_rank15.pt"
    path = save_dynamics(_model(), tmp_path / "m.pt")
    assert resolve_checkpoint(path, "MuscleFinger") == path
    assert shipped_checkpoint("MuscleFinger") == "musclefinger_rank3"
    assert shipped_checkpoint("AdroitPen") is None  # the Adroit hand ships none
    with pytest.raises(ValueError, match="no pretrained manifold ships"):
        resolve_checkpoint(None, "AdroitPen")
    with pytest.raises(ValueError, match="no such file, and no shipped checkpoint"):
        resolve_checkpoint("pentwirl", "PenTwirl")
    assert analysis_rank(_model(rank=None), None, 3) == 3
    with pytest.raises(ValueError, match="drop --rank"):
        analysis_rank(_model(rank=2), 3, 3)


# ----------------------------------------------------------------------------- the CLI


@pytest.fixture(scope="module")
def finger_checkpoint(tmp_path_factory):
    folder = tmp_path_factory.mktemp("analyze")
    path = save_dynamics(
        _model(rank=None),
        folder / "finger.pt",
        metadata={"task": FINGER, "seed": 0, "play_noise": "pink"},
    )
    run = folder / "run"
    for step, dropout in ((0, 0.5), (100, 0.2)):
        save_dynamics(
            _model(rank=2, dropout=dropout),
            run / DYNAMICS_SNAPSHOTS_DIR / dynamics_snapshot_name(step),
            metadata={"task": FINGER},
        )
    return path, run


def _analyze(args):
    with (
        contextlib.redirect_stdout(io.StringIO()) as out,
        contextlib.redirect_stderr(io.StringIO()) as err,
    ):
        code = main(["analyze", *args, "--no-progress"])
    return code, out.getvalue(), err.getvalue()


@pytest.mark.parametrize(
    "name, extra",
    [
        ("contact", ["--steps", "120", "--samples", "6"]),
        ("calibration", ["--steps", "120", "--samples", "6", "--bootstrap", "50"]),
        ("episode", ["--rollouts", "2", "--rank", "2"]),
        ("training", ["--steps", "60", "--samples", "4"]),
    ],
)
def test_every_subcommand_writes_png_md_and_json(
    name, extra, finger_checkpoint, tmp_path, one_torch_thread
):
    checkpoint, run = finger_checkpoint
    source = ["--runs", str(run)] if name == "training" else ["--dynamics", str(checkpoint)]
    out = tmp_path / name
    code, text, err = _analyze([name, "MuscleFinger", *source, *extra, "--out", str(out)])
    assert code == 0, err
    assert f"jose analyze {name} on {FINGER}" in text
    assert (out / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
    numbers = json.loads((out / f"{name}.json").read_text())
    markdown = (out / f"{name}.md").read_text()
    assert numbers["analysis"] == name and numbers["context"]["task"] == FINGER
    assert numbers["context"]["command"].startswith(f"jose analyze {name} MuscleFinger")
    assert "|---|" in markdown and "seed 1000" in markdown
    if name == "contact":
        groups = numbers["groups"]
        assert groups["switch"]["count"] + groups["no_switch"]["count"] == 120
        assert groups["switch"]["count"] == 0  # the finger's geoms never collide
        assert groups["no_switch"]["mean"] > 0
    elif name == "calibration":
        assert -1 <= numbers["pearson"]["r"] <= 1 and numbers["n"] == 120
        assert (
            numbers["pearson_episodes"]["low"]
            <= numbers["pearson"]["r"]
            <= numbers["pearson_episodes"]["high"]
        )
    elif name == "episode":
        assert numbers["movement"]["count"] == 198 and numbers["rank"] == 2
        assert len(numbers["frechet_mean"]) == 7 and numbers["muscles"][0] == "flexor_mcp"
    else:
        steps = [p["step"] for p in numbers["runs"][0]["points"]]
        assert steps == [0, 100]


def test_analyze_usage_errors_exit_2(finger_checkpoint, tmp_path):
    checkpoint, _ = finger_checkpoint
    code, _, err = _analyze(["contact", "AdroitPen", "--out", str(tmp_path)])
    assert code == 2 and 'pass actuators="all"' in err  # servos, no muscles, no manifold
    code, _, err = _analyze(
        ["contact", "PenTwirl", "--dynamics", str(checkpoint), "--out", str(tmp_path)]
    )
    assert code == 2 and "--dynamics" in err  # another body's checkpoint
    code, _, err = _analyze(
        ["training", "MuscleFinger", "--runs", str(tmp_path), "--out", str(tmp_path)]
    )
    assert code == 2 and "no dynamics snapshot" in err
    code, _, err = _analyze(
        [
            "episode",
            "MuscleFinger",
            "--dynamics",
            str(checkpoint),
            "--rank",
            "9",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 2 and "--rank 9" in err


@pytest.mark.parametrize("key", ["seed", "play_seed"])
def test_replaying_the_training_play_warns(key, finger_checkpoint, tmp_path):
    # jose pretrain records "seed", the shipped MyoHand checkpoints "play_seed" (was: read as
    # None, so "checkpoint play seed: None" and no warning)
    checkpoint, _ = finger_checkpoint
    if key == "play_seed":
        checkpoint = save_dynamics(
            _model(rank=None),
            tmp_path / "shipped.pt",
            metadata={"task": FINGER, "play_seed": 0, "play_noise": "pink"},
        )
    code, _, err = _analyze(
        [
            "contact",
            "MuscleFinger",
            "--dynamics",
            str(checkpoint),
            "--seed",
            "0",
            "--steps",
            "20",
            "--samples",
            "3",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 0 and "training states" in err
    context = json.loads((tmp_path / "contact.json").read_text())["context"]
    assert "warning" in context and context["checkpoint play seed"] == 0


# ----------------------------------------------------------------------------- trained runs

RUN_TINY = {"learning_starts": 100, "batch_size": 16, "policy_kwargs": {"net_arch": [16]}}


@pytest.fixture(scope="module")
def finger_runs(tmp_path_factory):
    """Tiny jose train runs on the finger: SAC on the shipped manifold (the latent id, 200
    steps) and SAC on the raw muscles (100 steps)."""
    from jose_gym.experiments.run import RunSpec, start_run

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    folder = tmp_path_factory.mktemp("runs")
    runs = {}
    for kind, task, steps in (("latent", "JoSE-MuscleFinger-v0", 200), ("raw", FINGER, 100)):
        spec = RunSpec(
            task,
            "sac",
            seed=0,
            total_timesteps=steps,
            eval_freq=0,
            eval_episodes=1,
            checkpoint_freq=steps,
            agent_kwargs=RUN_TINY,
        )
        runs[kind] = start_run(folder / kind, spec, progress=False)
    torch.set_num_threads(threads)
    return runs


def _sent_commands(run_dir, steps, seed):
    """Step the run's evaluation env with its agent by hand: the muscle commands it received
    (unit coordinates), the physics state after each reset, and the episode of each step."""
    from jose_gym.body.finite_difference import actuator_env
    from jose_gym.body.mujoco_access import find_mujoco, physics_state
    from jose_gym.experiments.run import load_trained

    agent, spec, vec_env = load_trained(run_dir)
    env = vec_env.venv.envs[0]
    raw = actuator_env(env)  # the latent finger's unwrapped is the latent task
    space = raw.action_space
    low, high = space.low.astype(np.float64), space.high.astype(np.float64)
    layout = BodyLayout.from_env(raw)
    latent = spec.env_id == "JoSE-MuscleFinger-v0"
    obs, _ = env.reset(seed=seed)
    starts, sent, episodes, episode = [], [], [], 0
    starts.append(physics_state(*find_mujoco(env), layout.actuator_ids).astype(np.float32))
    for _ in range(steps):
        action, _ = agent.predict(vec_env.normalize_obs(obs), deterministic=True)
        obs, _, terminated, truncated, info = env.step(action)
        muscles = info["jose"]["muscle_action"] if latent else action
        sent.append((np.asarray(muscles, np.float64) - (low + high) / 2) / ((high - low) / 2))
        episodes.append(episode)
        if terminated or truncated:
            obs, _ = env.reset()
            episode += 1
            starts.append(physics_state(*find_mujoco(env), layout.actuator_ids).astype(np.float32))
    vec_env.close()
    return np.asarray(sent, np.float32), np.stack(starts), np.asarray(episodes)


@pytest.mark.parametrize("kind", ["latent", "raw"])
def test_run_rollouts_record_the_muscle_commands_the_env_received(
    kind, finger_runs, one_torch_thread
):
    from jose_gym.analysis.rollouts import _Recorder
    from jose_gym.analysis.trained import _action_map, collect_run_rollouts, load_run_policy

    with load_run_policy(finger_runs[kind], "MuscleFinger") as policy:
        rollouts = collect_run_rollouts(policy, steps=120, seed=5)
        again = collect_run_rollouts(policy, steps=120, seed=5)
        torch.manual_seed(0)
        state = torch.get_rng_state()
        sampled = collect_run_rollouts(policy, steps=120, seed=5, stochastic=True)
        assert torch.equal(torch.get_rng_state(), state)  # the caller's random state is kept
        sampled_again = collect_run_rollouts(policy, steps=120, seed=5, stochastic=True)
        top = policy.env.venv.envs[0]
        mapper = _action_map(top)
        assert (mapper is not None) == (kind == "latent")
        assert mapper is None or not isinstance(mapper.env, _Recorder)  # taken out again
        agent_dim = policy.agent.action_space.shape
    assert agent_dim == ((3,) if kind == "latent" else (7,))  # the latents or the muscles
    sent, starts, episodes = _sent_commands(finger_runs[kind], 120, seed=5)
    assert rollouts.policy == "run" and rollouts.actions.shape == (120, 7)
    np.testing.assert_allclose(rollouts.actions, sent, rtol=0, atol=1e-6)
    assert np.abs(rollouts.actions).max() <= 1.0 and rollouts.actions.std(axis=0).max() > 0
    np.testing.assert_array_equal(rollouts.episodes, episodes)  # 100 steps, then 20
    np.testing.assert_array_equal(rollouts.states[rollouts.steps == 0], starts)
    pairs = rollouts.consecutive_pairs()
    np.testing.assert_array_equal(rollouts.next_states[pairs], rollouts.states[pairs + 1])
    for name in ("states", "actions", "targets", "contacts_after"):  # deterministic
        np.testing.assert_array_equal(getattr(again, name), getattr(rollouts, name))
    np.testing.assert_array_equal(sampled.actions, sampled_again.actions)  # seeded
    assert not np.array_equal(sampled.actions, rollouts.actions)


@pytest.mark.parametrize("kind", ["latent", "raw"])
def test_run_policy_visits_the_states_of_its_deterministic_episodes(kind, finger_runs):
    """visit_states is visit_policy_states with the agent acting on its normalised observation
    by hand, and reports every action it takes, in the agent's units, before the step."""
    from jose_gym.analysis.trained import load_run_policy
    from jose_gym.body.finite_difference import actuator_env
    from jose_gym.check import visit_policy_states

    with load_run_policy(finger_runs[kind], "MuscleFinger") as policy:
        reported: list[np.ndarray] = []
        visited = policy.visit_states(stride=30, episodes=2, on_action=reported.append)
        env = policy.eval_env
        by_hand: list[np.ndarray] = []

        def act(obs):
            action, _ = policy.agent.predict(policy.env.normalize_obs(obs), deterministic=True)
            by_hand.append(action)
            return action

        layout = BodyLayout.from_env(actuator_env(env))
        expected = visit_policy_states(env, act, layout, episodes=2, stride=30)
    np.testing.assert_array_equal(visited.physics, expected.physics)
    np.testing.assert_array_equal(visited.episode, expected.episode)
    assert visited.episode.tolist() == [0, 0, 0, 1, 1, 1]  # two 100-step episodes
    assert len(reported) == len(by_hand) == 200
    np.testing.assert_array_equal(np.array(reported), np.array(by_hand))
    assert reported[0].shape == ((3,) if kind == "latent" else (7,))


def test_a_run_of_another_body_is_refused(finger_runs, tmp_path):
    from jose_gym.analysis.trained import load_run_policy

    with pytest.raises(ValueError, match=r"trained on JoSE-MuscleFinger-v0.*PenTwirl-Muscles"):
        load_run_policy(finger_runs["latent"], "PenTwirl")
    run, out = str(finger_runs["latent"]), str(tmp_path / "out")
    code, _, err = _analyze(["contact", "PenTwirl", "--policy", "run", "--run", run, "--out", out])
    assert code == 2 and "JoSE-MuscleFinger-v0" in err and "JoSE-PenTwirl-Muscles-v0" in err
    code, _, err = _analyze(["contact", "MuscleFinger", "--policy", "run", "--out", out])
    assert code == 2 and "--policy run needs --run" in err
    code, _, err = _analyze(["episode", "MuscleFinger", "--run", run, "--out", out])
    assert code == 2 and "--run applies to --policy run" in err
    code, _, err = _analyze(["calibration", "MuscleFinger", "--stochastic", "--out", out])
    assert code == 2 and "--stochastic applies to --policy run" in err
    code, _, err = _analyze(
        ["contact", "MuscleFinger", "--policy", "run", "--run", str(tmp_path), "--out", out]
    )
    assert code == 2 and "not a run directory" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "name, extra",
    [
        ("contact", ["--steps", "120", "--samples", "4"]),
        ("calibration", ["--steps", "120", "--samples", "4", "--bootstrap", "30"]),
        ("episode", ["--rollouts", "2"]),
    ],
)
def test_analyses_of_a_trained_policy_write_png_md_and_json(
    name, extra, finger_runs, tmp_path, one_torch_thread
):
    out = tmp_path / name
    run = str(finger_runs["latent"])
    code, text, err = _analyze(
        [name, "MuscleFinger", "--policy", "run", "--run", run, *extra, "--out", str(out)]
    )
    assert code == 0, err
    assert f"jose analyze {name} on {FINGER}" in text
    assert (out / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
    numbers = json.loads((out / f"{name}.json").read_text())
    context = numbers["context"]
    assert context["run"] == run and context["checkpoint"].endswith("musclefinger_rank3.pt")
    assert context["trained policy"].startswith("sac on JoSE-MuscleFinger-v0 (seed 0) after 200")
    assert context["trained policy"].endswith("deterministic")
    assert "run policy, seed 1000" in context["rollouts"]
    assert "sac policy" in (out / f"{name}.md").read_text()
    if name == "contact":
        assert numbers["groups"]["no_switch"]["count"] == 120
    elif name == "calibration":
        assert numbers["n"] == 120
    else:
        assert numbers["movement"]["count"] == 198 and numbers["rank"] == 3


@pytest.mark.parametrize("name", ["contact", "calibration"])
def test_copies_of_one_trained_episode_are_analysed_once(
    name, finger_runs, finger_rollouts, tmp_path, monkeypatch, one_torch_thread
):
    # a deterministic policy on a fixed-start task (KeyTurnFixed) repeats one episode: its
    # copies are not independent transitions, so the CLI keeps one (was: all 3, Welch's t
    # sqrt(3) too large and the episode bootstrap's interval [r, r])
    import dataclasses

    from jose_gym.analysis import trained
    from jose_gym.analysis.rollouts import _PER_TRANSITION

    one = dataclasses.replace(finger_rollouts.first_episodes(1), policy="run")
    copies = {n: np.concatenate([getattr(one, n)] * 3) for n in _PER_TRANSITION}
    copies["episodes"] = np.repeat(np.arange(3), len(one))
    copies["steps"] = np.tile(one.steps, 3)
    repeated = dataclasses.replace(one, **copies)
    monkeypatch.setattr(trained, "collect_run_rollouts", lambda *args, **kwargs: repeated)
    out = tmp_path / name
    run = str(finger_runs["latent"])
    size = ["--rollouts", "3", "--samples", "4"]
    code, text, err = _analyze(
        [name, "MuscleFinger", "--policy", "run", "--run", run, *size, "--out", str(out)]
    )
    assert code == 0, err
    assert "the 3 episodes are one episode repeated" in err
    assert f"analysed once ({len(one)} transitions)" in err
    numbers = json.loads((out / f"{name}.json").read_text())
    assert f"{len(one)} transitions in 1 episodes" in numbers["context"]["rollouts"]
    if name == "contact":
        groups = numbers["groups"]
        assert groups["switch"]["count"] + groups["no_switch"]["count"] == len(one)
    else:
        assert numbers["n"] == len(one) and numbers["episodes"] == 1
        assert numbers["pearson_episodes"]["low"] is None
        assert "[nan" not in text and "n/a (episodes resampled)" in text
        markdown = (out / f"{name}.md").read_text()
        assert "n/a (one episode: nothing to resample)" in markdown


def test_repeats_one_episode_finds_copies_of_an_episode(finger_rollouts):
    import dataclasses

    from jose_gym.analysis.rollouts import _PER_TRANSITION
    from jose_gym.analysis.trained import repeats_one_episode

    one = finger_rollouts.first_episodes(1)

    def joined(*parts):
        fields = {
            name: np.concatenate([getattr(p, name) for p in parts]) for name in _PER_TRANSITION
        }
        fields["episodes"] = np.concatenate([np.full(len(p), i) for i, p in enumerate(parts)])
        return dataclasses.replace(one, **fields)

    start = dataclasses.replace(one, **{n: getattr(one, n)[:30] for n in _PER_TRANSITION})
    assert repeats_one_episode(joined(one, one)) and repeats_one_episode(joined(one, one, start))
    assert not repeats_one_episode(one) and not repeats_one_episode(joined(one, start))
    assert not repeats_one_episode(finger_rollouts)  # random play: two different episodes
