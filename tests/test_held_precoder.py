"""The held precoder (``precoder_every``): exact by default, refreshed every N steps when asked.

With ``precoder_every=1`` acting must be bitwise what it was before the setting existed (the
reference here is that code, :func:`legacy_act`); with ``N > 1`` an env's precoder is computed
at steps 0, N, 2N, ... of each of its episodes and held, untouched, in between.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import SyncVectorEnv
from gymnasium.wrappers import TimeLimit

import jose_gym  # noqa: F401  (registers the ids)
import jose_gym.manifold.latent_manifold as latent_manifold
from jose_gym import JoSEActionWrapper
from jose_gym.dynamics.snapshot import PrecoderSnapshot
from jose_gym.envs.muscle_finger import MuscleFingerReachEnv
from jose_gym.manifold import LatentManifold, ManifoldConfig, PrecoderGuard, apply_basis
from jose_gym.wrappers.vector import (
    JoSEVectorActionWrapper,
    PhysicsStateInfo,
    make_jose_vector_env,
)

SMALL = {"hidden_sizes": (32, 32), "dropout": (0.3, 0.3)}
FINGER = "JoSE-MuscleFinger-Muscles-v0"
ONLINE = {"learning_starts": 30, "train_every": 25, "gradient_steps": 2, "batch_size": 16}


def legacy_act(manifold: LatentManifold):
    """``LatentManifold.act`` as it was before ``precoder_every`` (the code, verbatim)."""

    def draw_masks():
        if manifold.thompson == "off":
            return None
        if manifold.thompson == "step" or manifold._masks is None:
            manifold._masks = manifold.online.snapshot.sample_masks(manifold.batch, manifold._rng)
        return manifold._masks

    def precoders(states):
        masks = draw_masks()
        snapshot = manifold.online.snapshot
        theta = manifold.guard(snapshot(states, masks))
        return theta if snapshot.orthonormal else apply_basis(theta, manifold.config.basis)

    return lambda latents, states: manifold.action_map.to_inner(latents, precoders(states))


def jose_info(info: dict) -> list:
    return [info["jose"][key] for key in sorted(info["jose"])]


def assert_runs_equal(first: list, second: list) -> None:
    assert len(first) == len(second)
    for a, b in zip(first, second, strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def single_run(env: gym.Env, steps: int, seed: int) -> list:
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        z = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(z)
        out.append([obs, reward, terminated, truncated, *jose_info(info)])
        if terminated or truncated:
            env.reset()
    return out


def vector_run(envs: JoSEVectorActionWrapper, steps: int, seed: int) -> list:
    envs.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        z = rng.uniform(-1, 1, envs.action_space.shape).astype(np.float32)
        obs, reward, terminated, truncated, info = envs.step(z)
        out.append([obs, reward, terminated, truncated, *jose_info(info)])
    envs.close()
    return out


# --------------------------------------------------------------------------- the default


def test_the_default_is_exact_and_recorded():
    assert ManifoldConfig().precoder_every == 1
    env = JoSEActionWrapper(MuscleFingerReachEnv(), rank=2, learn=False, thompson="off", **SMALL)
    env.reset(seed=0)
    for _ in range(6):
        expected = env.precoder()  # theta at the state the step acts at
        env.step(env.action_space.sample())
        np.testing.assert_array_equal(env.manifold.acting_precoders[0], expected)
        assert env.manifold.precoder_age.tolist() == [0]
    made = gym.make("JoSE-MuscleFinger-v0", pretrained=False, **SMALL)
    assert made.get_wrapper_attr("config").precoder_every == 1


@pytest.mark.parametrize(
    "settings",
    [
        {"thompson": "step", **ONLINE},  # Thompson samples every step, online rounds
        {"thompson": "episode", "learn": False},
        {"thompson": "off", "learn": False, "basis": "rows"},
    ],
    ids=["step-online", "episode", "off-rows"],
)
def test_precoder_every_1_is_bitwise_the_code_before_the_setting(settings):
    def make(legacy: bool) -> JoSEActionWrapper:
        env = JoSEActionWrapper(
            TimeLimit(MuscleFingerReachEnv(), 40), rank=2, seed=0, **SMALL, **settings
        )
        if legacy:
            env.manifold.act = legacy_act(env.manifold)
        return env

    now, before = make(legacy=False), make(legacy=True)
    assert now.config.precoder_every == 1
    run = single_run(now, 130, seed=3)
    assert_runs_equal(run, single_run(before, 130, seed=3))
    if settings.get("learn", True):
        assert now.manifold.online.updates > 0


def test_precoder_every_1_is_bitwise_the_code_before_the_setting_vectorised():
    def make(legacy: bool) -> JoSEVectorActionWrapper:
        envs = make_jose_vector_env(FINGER, 3, pretrained=False, rank=2, seed=0, **SMALL, **ONLINE)
        if legacy:
            envs.manifold.act = legacy_act(envs.manifold)
        return envs

    run = vector_run(make(legacy=False), 120, seed=5)  # one autoreset per sub-env (100 steps)
    assert_runs_equal(run, vector_run(make(legacy=True), 120, seed=5))


def test_pretrained_pentwirl_takes_the_setting_through_gymnasium_make():
    env = gym.make("JoSE-PenTwirl-v0", pretrained=True, precoder_every=4)
    assert env.get_wrapper_attr("config").precoder_every == 4
    env.reset(seed=0)
    manifold = env.get_wrapper_attr("manifold")
    ages = []
    for _ in range(6):
        env.step(env.action_space.sample())
        ages.append(int(manifold.precoder_age[0]))
    assert ages == [0, 1, 2, 3, 0, 1]
    with pytest.raises(TypeError, match=r"'precoder_evry' .*did you mean 'precoder_every'"):
        gym.make("JoSE-PenTwirl-v0", precoder_evry=4)


# --------------------------------------------------------------------------- one env, held


def test_the_precoder_changes_only_every_n_steps_and_resets_with_the_episode():
    env = JoSEActionWrapper(
        MuscleFingerReachEnv(), rank=2, learn=False, thompson="off", precoder_every=4, **SMALL
    )
    manifold = env.manifold
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    held = None
    for t in range(14):
        if t == 10:  # a reset in the middle of a hold: a fresh precoder at the next step
            env.reset(seed=1)
        fresh = env.precoder()  # theta at the state this step acts at
        z = rng.uniform(-1, 1, 2).astype(np.float32)
        _, _, _, _, info = env.step(z)
        acted = manifold.acting_precoders[0].copy()
        age = t % 4 if t < 10 else (t - 10) % 4
        assert manifold.precoder_age.tolist() == [age], t
        if age == 0:
            np.testing.assert_array_equal(acted, fresh)
            assert held is None or not np.array_equal(acted, held), t
        else:
            np.testing.assert_array_equal(acted, held)
            assert not np.allclose(acted, fresh, atol=1e-4), t  # the state has moved on
        held = acted
        # Only the map on a held step, through the precoders as the wrapper holds them: a
        # C-ordered copy of that column-major array takes another matmul kernel, whose last
        # bit differs on some CPUs (one float32 ulp on an AMD EPYC).
        expected = manifold.action_map.to_inner(z[None], manifold.acting_precoders)[0][0]
        np.testing.assert_array_equal(info["jose"]["muscle_action"], expected)


class _Counts:
    def __init__(self, monkeypatch):
        self.calls = {"network": 0, "masks": 0, "guard": 0, "basis": 0}
        for owner, name, key in (
            (PrecoderSnapshot, "__call__", "network"),
            (PrecoderSnapshot, "sample_masks", "masks"),
            (PrecoderGuard, "__call__", "guard"),
            (latent_manifold, "apply_basis", "basis"),
        ):
            monkeypatch.setattr(owner, name, self._counted(getattr(owner, name), key))

    def _counted(self, function, key):
        def counted(*args, **kwargs):
            self.calls[key] += 1
            return function(*args, **kwargs)

        return counted


def test_a_held_step_does_no_precoder_work_and_a_refresh_is_a_fresh_sample(monkeypatch):
    counts = _Counts(monkeypatch)
    env = JoSEActionWrapper(
        MuscleFingerReachEnv(), rank=2, learn=False, thompson="step", precoder_every=4, **SMALL
    )
    env.reset(seed=0)
    precoders = []
    for _ in range(12):
        env.step(env.action_space.sample())
        precoders.append(env.manifold.acting_precoders[0].copy())
    # steps 0, 4 and 8 only: one pass, one dropout sample, one guard and one basis each
    assert counts.calls == {"network": 3, "masks": 3, "guard": 3, "basis": 3}
    for t in range(12):
        same = np.array_equal(precoders[t], precoders[t - 1]) if t else False
        assert same == (t % 4 != 0), t
    exact = JoSEActionWrapper(MuscleFingerReachEnv(), rank=2, learn=False, **SMALL)
    exact.reset(seed=0)
    for _ in range(4):
        exact.step(exact.action_space.sample())
    assert counts.calls["network"] == 3 + 4  # the default: every step


def test_online_learning_keeps_the_schedule():
    env = JoSEActionWrapper(
        TimeLimit(MuscleFingerReachEnv(), 37), rank=2, seed=0, precoder_every=4, **SMALL, **ONLINE
    )
    env.reset(seed=0)
    ages, start = [], 0
    for t in range(120):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        ages.append(int(env.manifold.precoder_age[0]))
        assert ages[-1] == (t - start) % 4, t  # training rounds do not move the refreshes
        assert np.isfinite(info["jose"]["muscle_action"]).all()
        if terminated or truncated:
            env.reset()
            start = t + 1
    assert env.manifold.online.updates > 0


# --------------------------------------------------------------------------- the vector path


def staggered_vector_env(lengths, **settings) -> JoSEVectorActionWrapper:
    """Sub-envs that truncate after the given numbers of steps, so that they reset apart."""
    makers = [(lambda n=n: PhysicsStateInfo(TimeLimit(MuscleFingerReachEnv(), n))) for n in lengths]
    return JoSEVectorActionWrapper(SyncVectorEnv(makers), rank=2, **SMALL, **settings)


def test_the_vector_path_holds_per_sub_env_and_refreshes_those_that_reset(monkeypatch):
    every = 4
    envs = staggered_vector_env(
        (6, 9, 50), learn=False, thompson="off", precoder_every=every, seed=0
    )
    manifold = envs.manifold
    envs.reset(seed=0)
    counts = _Counts(monkeypatch)
    uses = np.full(3, every)  # the schedule, modelled: acts served since each refresh
    previous = None
    partial = 0
    for t in range(30):
        fresh = envs.precoder()  # every sub-env's theta at the state this step acts at
        before = counts.calls["network"]
        resetting = envs._autoreset_next.copy()  # these sub-envs reset during this step
        envs.step(envs.action_space.sample())
        due = uses >= every
        uses[due] = 0
        acted = manifold.acting_precoders.copy()
        assert manifold.precoder_age.tolist() == uses.tolist(), t
        for i in range(3):
            if due[i]:
                np.testing.assert_allclose(acted[i], fresh[i], atol=1e-5)
            else:
                np.testing.assert_array_equal(acted[i], previous[i])
        # one pass over the due sub-envs only (precoder() above made one more), none if none
        assert counts.calls["network"] - before == int(due.any()), t
        partial += int(due.any() and not due.all())
        uses += 1
        uses[resetting] = every  # a fresh precoder at the next step of a reset sub-env
        previous = acted
    assert partial > 0  # the sub-envs fell out of step, so some passes were partial
    envs.close()


def test_the_vector_path_keeps_learning_and_sampling_when_held():
    envs = staggered_vector_env((7, 11, 40), thompson="step", precoder_every=3, seed=0, **ONLINE)
    envs.reset(seed=0)
    for _ in range(60):
        _, _, _, _, info = envs.step(envs.action_space.sample())
        assert np.isfinite(info["jose"]["muscle_action"]).all()
    assert info["jose"]["updates"] > 0 and info["jose"]["fallbacks"] == 0
    envs.close()


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize("bad", [0, -1, 2.5, True, "4", None])
def test_bad_values_are_named(bad):
    message = r"precoder_every must be an int >= 1, got "
    with pytest.raises(ValueError, match=message):
        ManifoldConfig(precoder_every=bad)
    with pytest.raises(ValueError, match=message):
        gym.make("JoSE-MuscleFinger-v0", pretrained=False, precoder_every=bad, **SMALL)
    with pytest.raises(ValueError, match=message):
        make_jose_vector_env(FINGER, 2, pretrained=False, rank=2, precoder_every=bad, **SMALL)


def test_numpy_ints_are_taken_and_the_setting_round_trips():
    config = ManifoldConfig(precoder_every=np.int64(8))
    assert config.precoder_every == 8 and type(config.precoder_every) is int
    assert ManifoldConfig.from_kwargs(config.as_kwargs()) == config
    assert config.replace(precoder_every=2).precoder_every == 2
    env = gym.make("JoSE-MuscleFinger-v0", pretrained=False, precoder_every=8, **SMALL)
    again = gym.make(env.spec)  # the recorded constructor arguments rebuild it
    assert again.get_wrapper_attr("config").precoder_every == 8
    again.reset(seed=0)
    for _ in range(9):
        again.step(again.action_space.sample())
    assert again.get_wrapper_attr("manifold").precoder_age.tolist() == [0]  # step 8: refreshed
