"""SAR and SD-SAR action wrappers: the blend map, bounds, checkers, fitting, persistence, SAC."""

from __future__ import annotations

import json
import pickle
import shutil
import warnings
import zipfile

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env
from stable_baselines3 import SAC

import jose_gym  # noqa: F401  (registers the envs)
from jose_gym.baselines import synergy_wrappers
from jose_gym.baselines.sar import SYNERGY_WEIGHT, SARSynergies
from jose_gym.baselines.sdsar import modified_gram_schmidt
from jose_gym.baselines.sdsar_synergies import SDSARSynergies
from jose_gym.baselines.synergy_wrappers import (
    SYNERGIES_FORMAT,
    SYNERGIES_FORMAT_VERSION,
    LegacySynergiesError,
    SARActionWrapper,
    SDSARActionWrapper,
    SynergiesFileError,
    convert_legacy_synergies,
    load_synergies,
    save_synergies,
)
from jose_gym.body.mujoco_access import BodyLayout, LayoutReader, find_mujoco, physics_state
from jose_gym.math.grassmann import normalized_chordal_distance

FINGER = "JoSE-MuscleFinger-Muscles-v0"
LOW = np.array([-2.0, -1.0, 0.0, 0.5, -3.0, 10.0])
HIGH = np.array([2.0, 0.0, 1.0, 4.5, -1.0, 11.0])


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """The test machine is shared: small networks run faster on one thread."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


class EchoBoxEnv(gym.Env):
    """A MuJoCo-free env with uneven float64 action bounds that records every action."""

    def __init__(self, low=LOW, high=HIGH):
        self.action_space = spaces.Box(np.asarray(low), np.asarray(high), dtype=np.float64)
        self.observation_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.received: list[np.ndarray] = []
        self._t = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t = 0
        return self.np_random.uniform(-1, 1, 2).astype(np.float32), {}

    def step(self, action):
        self.received.append(np.array(action, copy=True))
        self._t += 1
        return np.zeros(2, np.float32), 0.0, False, self._t >= 5, {}


class Echo(gym.Wrapper):
    """Records the actions that reach the wrapped env."""

    def __init__(self, env):
        super().__init__(env)
        self.received: list[np.ndarray] = []

    def step(self, action):
        self.received.append(np.array(action, copy=True))
        return self.env.step(action)


def low_rank_unit_actions(n=1500, muscles=6, synergies=2, seed=0):
    rng = np.random.default_rng(seed)
    mixing = rng.normal(size=(synergies, muscles)) / np.sqrt(synergies)
    acts = 0.4 * rng.laplace(size=(n, synergies)) @ mixing
    return np.clip(acts + 0.01 * rng.normal(size=(n, muscles)), -1, 1)


@pytest.fixture(scope="module")
def sar6():
    return SARSynergies.fit(low_rank_unit_actions(), n_synergies=2, seed=0)


@pytest.fixture(scope="module")
def sar7():
    return SARSynergies.fit(low_rank_unit_actions(muscles=7, synergies=3), n_synergies=3)


@pytest.fixture(scope="module")
def finger_play():
    """States and unit actions of 600 random steps on the finger (the play-phase data)."""
    env = gym.make(FINGER)
    env.reset(seed=0)
    reader = LayoutReader(env, BodyLayout.from_env(env))
    rng = np.random.default_rng(0)
    states, units = [], []
    for _ in range(600):
        unit = rng.uniform(-1, 1, 7)
        states.append(reader.state())
        units.append(unit)
        *_, terminated, truncated, _ = env.step((0.5 + 0.5 * unit).astype(np.float32))
        if terminated or truncated:
            env.reset()
            reader.attach()
    return np.array(states), np.array(units)


@pytest.fixture(scope="module")
def sdsar7(finger_play):
    states, units = finger_play
    return SDSARSynergies.fit(states, units, 3, n_steps=100, hidden_sizes=(32, 32), lr=3e-3)


def test_sar_map_is_the_clipped_blend_in_the_env_bounds(sar6):
    env = SARActionWrapper(EchoBoxEnv(), sar6)
    assert env.action_space == spaces.Box(-1.0, 1.0, (8,), np.float32)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(5):
        x = rng.uniform(-1, 1, 8).astype(np.float32)
        env.step(x)
        w, a = x[:2].astype(np.float64), x[2:].astype(np.float64)
        unit = np.clip(SYNERGY_WEIGHT * sar6.decode(w) + (1 - SYNERGY_WEIGHT) * a, -1, 1)
        sent = env.unwrapped.received[-1]
        assert sent.dtype == np.float64
        np.testing.assert_allclose(sent, LOW + (unit + 1) / 2 * (HIGH - LOW), atol=1e-12)


def test_sdsar_map_is_the_blend_at_the_current_state(sdsar7):
    echo = Echo(gym.make(FINGER))
    env = SDSARActionWrapper(echo, sdsar7)
    assert env.action_space == spaces.Box(-1.0, 1.0, (10,), np.float32)
    env.reset(seed=3)
    model, data = find_mujoco(echo)
    rng = np.random.default_rng(2)
    for _ in range(8):
        state = physics_state(model, data).astype(np.float32)  # all 7 actuators are muscles
        np.testing.assert_array_equal(env.state(), state)
        x = rng.uniform(-1, 1, 10).astype(np.float32)
        with torch.no_grad():
            basis = sdsar7.decoder(torch.from_numpy(state)).double().numpy()
        code = sdsar7.scale * x[:3].astype(np.float64)
        decoded = np.clip(sdsar7.center + basis @ code, -1, 1)
        unit = np.clip(SYNERGY_WEIGHT * decoded + (1 - SYNERGY_WEIGHT) * x[3:], -1, 1)
        env.step(x)
        sent = echo.received[-1]
        assert sent.dtype == np.float32
        np.testing.assert_allclose(sent, 0.5 + 0.5 * unit, atol=1e-5)  # finger takes [0, 1]


def test_outputs_stay_in_bounds_for_extreme_inputs(sar6, sdsar7):
    sar_env = SARActionWrapper(EchoBoxEnv(), sar6)
    sd_env = SDSARActionWrapper(gym.make(FINGER), sdsar7)
    sd_env.reset(seed=0)
    rng = np.random.default_rng(3)
    for env in (sar_env, sd_env):
        size = env.action_space.shape[0]
        corners = rng.choice([-1.0, 1.0], size=(50, size))
        huge = rng.choice([-1e6, 1e6], size=(10, size))
        for x in [*corners, *huge, np.ones(size), -np.ones(size)]:
            sent = env.action(x.astype(np.float32))
            assert env.env.action_space.contains(sent), sent
    # the clip matters: unclipped, the blend of some corners leaves [-1, 1]
    corners = rng.choice([-1.0, 1.0], size=(50, 8))
    w, a = corners[:, :2], corners[:, 2:]
    assert np.abs(SYNERGY_WEIGHT * sar6.decode(w) + (1 - SYNERGY_WEIGHT) * a).max() > 1
    # beyond the box the input is clipped: a huge action acts like the corner it points to
    x = np.array([1e6, -1e6, 5, -5, 3, -3, 2, -2], np.float32)
    np.testing.assert_array_equal(sar_env.action(x), sar_env.action(np.clip(x, -1, 1)))


def test_check_env_passes_on_both_wrapped_envs(sar6, sar7, sdsar7):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # check_env's notes on wrapped envs and float64 obs
        check_env(SARActionWrapper(EchoBoxEnv(), sar6), skip_render_check=True)
        check_env(SARActionWrapper(gym.make(FINGER), sar7), skip_render_check=True)
        check_env(SDSARActionWrapper(gym.make(FINGER), sdsar7), skip_render_check=True)


def test_fit_recovers_a_state_dependent_subspace():
    """Activations near a 2-d subspace of R^6 that rotates with the state, around a mean."""
    gen = torch.Generator().manual_seed(1)
    n = 2000
    states = torch.rand(n, 2, generator=gen) * 2 - 1
    a, b = torch.randn(6, 2, generator=gen), torch.randn(6, 2, generator=gen)
    true = modified_gram_schmidt(a + states[:, :1].unsqueeze(-1) * b)  # (n, 6, 2)
    coeffs = 0.2 * torch.randn(n, 2, 1, generator=gen)
    mean = torch.linspace(-0.3, 0.3, 6)
    acts = mean + (true @ coeffs).squeeze(-1) + 0.005 * torch.randn(n, 6, generator=gen)
    states_np, acts_np, true = states.numpy(), acts.numpy(), true.double()

    rng_before = torch.get_rng_state()
    kwargs = {"n_steps": 800, "hidden_sizes": (32, 32), "lr": 3e-3, "seed": 0}
    fitted = SDSARSynergies.fit(states_np, acts_np, 2, **kwargs)
    assert torch.equal(torch.get_rng_state(), rng_before)  # the global RNG is untouched
    untrained = SDSARSynergies.fit(states_np, acts_np, 2, **{**kwargs, "n_steps": 0})

    def distance(synergies):
        basis = torch.as_tensor(synergies.basis(states_np[:300])).double()
        return float(normalized_chordal_distance(basis, true[:300]).mean())

    assert distance(fitted) < 0.05 < 0.5 < distance(untrained)
    np.testing.assert_allclose(fitted.center, acts_np.mean(0), atol=1e-6)

    # the scale maps the fitting data's coordinates into [-1, 1], touching the ends
    basis = fitted.basis(states_np).astype(np.float64)
    codes = (np.swapaxes(basis, -1, -2) @ (acts_np - fitted.center)[..., None])[..., 0]
    w = codes / fitted.scale
    assert np.abs(w).max(0) == pytest.approx(np.ones(2), abs=1e-5)
    residual = np.square(fitted.decode(states_np, w) - acts_np).sum(-1).mean()
    assert residual < 0.01 * np.square(acts_np - acts_np.mean(0)).sum(-1).mean()

    short = {**kwargs, "n_steps": 20}  # seeded: reproducible
    first, second = (SDSARSynergies.fit(states_np, acts_np, 2, **short) for _ in range(2))
    np.testing.assert_array_equal(first.decode(states_np, w), second.decode(states_np, w))


def test_save_load_round_trip_is_bitwise_identical(tmp_path, sar6, sdsar7, finger_play):
    rng = np.random.default_rng(4)
    sar = load_synergies(save_synergies(sar6, tmp_path / "sar.npz"), kind="sar")
    assert isinstance(sar, SARSynergies) and sar is not sar6
    w2, direct6 = rng.uniform(-1, 1, (200, 2)), rng.uniform(-1, 1, (200, 6))
    acts = rng.uniform(-1, 1, (200, 6))
    np.testing.assert_array_equal(sar.decode(w2), sar6.decode(w2))
    np.testing.assert_array_equal(sar.decode(w2[0]), sar6.decode(w2[0]))
    np.testing.assert_array_equal(sar.encode(acts), sar6.encode(acts))
    np.testing.assert_array_equal(sar.blend(w2, direct6), sar6.blend(w2, direct6))

    sd = load_synergies(save_synergies(sdsar7, tmp_path / "sub" / "sdsar.npz"), kind="sdsar")
    assert isinstance(sd, SDSARSynergies) and not sd.decoder.training
    random_states = rng.normal(size=(200, sdsar7.state_dim)) * finger_play[0].std(0)
    for states in (finger_play[0][:200], random_states):
        w3, direct7 = rng.uniform(-1, 1, (200, 3)), rng.uniform(-1, 1, (200, 7))
        np.testing.assert_array_equal(sd.basis(states), sdsar7.basis(states))
        np.testing.assert_array_equal(sd.decode(states, w3), sdsar7.decode(states, w3))
        np.testing.assert_array_equal(
            sd.blend(states, w3, direct7), sdsar7.blend(states, w3, direct7)
        )
    np.testing.assert_array_equal(sd.scale, sdsar7.scale)
    np.testing.assert_array_equal(sd.center, sdsar7.center)

    # a path works in place of the object and is what the constructor args record
    env = SARActionWrapper(EchoBoxEnv(), tmp_path / "sar.npz")
    assert env._saved_kwargs["synergies"] == str(tmp_path / "sar.npz")
    reference = SARActionWrapper(EchoBoxEnv(), sar6)
    for x in rng.uniform(-1.2, 1.2, (50, 8)).astype(np.float32):
        np.testing.assert_array_equal(env.action(x), reference.action(x))
    made = SDSARActionWrapper(gym.make(FINGER), save_synergies(sdsar7, tmp_path / "sd.npz"))
    rebuilt = gym.make(made.spec)  # the spec records the path, so the env can be rebuilt
    assert isinstance(rebuilt, SDSARActionWrapper)
    made.reset(seed=0)
    rebuilt.reset(seed=0)
    for x in rng.uniform(-1, 1, (20, 10)).astype(np.float32):
        np.testing.assert_array_equal(rebuilt.action(x), made.action(x))


def test_synergies_files_are_arrays_and_json_without_pickle(tmp_path, sar6, sdsar7):
    for synergies, kind in ((sar6, "sar"), (sdsar7, "sdsar")):
        path = save_synergies(synergies, tmp_path / f"{kind}.npz")
        assert [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")] == []
        with zipfile.ZipFile(path) as archive:
            assert all(name.endswith(".npy") for name in archive.namelist())
        with np.load(path, allow_pickle=False) as archive:  # an object array would raise here
            arrays = {name: archive[name] for name in archive.files}
        assert all(array.dtype.kind in "fiu" for n, array in arrays.items() if n != "metadata")
        metadata = json.loads(str(arrays["metadata"][()]))
        assert metadata["format"] == SYNERGIES_FORMAT == "jose_gym.synergies"
        assert metadata["version"] == SYNERGIES_FORMAT_VERSION
        assert metadata["kind"] == kind
        assert metadata["n_synergies"] == synergies.n_synergies
        listed = {
            name: (entry["dtype"], tuple(entry["shape"]))
            for name, entry in metadata["arrays"].items()
        }
        assert listed == {n: (a.dtype.str, a.shape) for n, a in arrays.items() if n != "metadata"}
    assert metadata["state_dim"] == sdsar7.state_dim
    assert metadata["settings"] == {"hidden_sizes": [32, 32], "dtype": "float32"}


class _Armed:
    """Unpickling this creates ``marker``: what a malicious synergies file could do."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return open, (self.marker, "w")


def test_a_pickle_is_refused_without_being_unpickled(tmp_path):
    proof = tmp_path / "proof"
    pickle.loads(pickle.dumps(_Armed(proof))).close()  # the payload is armed
    assert proof.exists()
    marker = tmp_path / "marker"
    run = tmp_path / "run"
    run.mkdir()
    files = {
        "synergies.pkl": pickle.dumps(_Armed(marker), pickle.HIGHEST_PROTOCOL),
        "text.pkl": pickle.dumps(_Armed(marker), protocol=0),
        "named_like_new.npz": pickle.dumps(_Armed(marker), protocol=2),
    }
    for name, data in files.items():
        (run / name).write_bytes(data)
        with pytest.raises(LegacySynergiesError, match=rf"{name}.*unpickling.*runs") as error:
            load_synergies(run / name)
        assert "convert_legacy_synergies(" in str(error.value)
        assert "trust=True" in str(error.value)
        with pytest.raises(LegacySynergiesError):
            SARActionWrapper(EchoBoxEnv(), run / name)
    # a missing synergies.npz beside a legacy synergies.pkl (an older run directory)
    with pytest.raises(LegacySynergiesError, match=r"synergies\.pkl.*writes .*synergies\.npz"):
        load_synergies(run / "synergies.npz")
    with pytest.raises(ValueError, match="trust=True"):
        convert_legacy_synergies(run / "synergies.pkl")
    assert not marker.exists()
    assert not (run / "synergies.npz").exists()


def test_convert_legacy_synergies_rewrites_a_trusted_pickle(tmp_path, sar6, sdsar7, finger_play):
    for synergies, name in ((sar6, "sar"), (sdsar7, "sdsar")):
        legacy = tmp_path / f"{name}.pkl"
        legacy.write_bytes(pickle.dumps(synergies, pickle.HIGHEST_PROTOCOL))  # the old format
        path = convert_legacy_synergies(legacy, trust=True)
        assert path == tmp_path / f"{name}.npz"
        back = load_synergies(path, kind=name)
        w = np.random.default_rng(1).uniform(-1, 1, (30, synergies.n_synergies))
        if name == "sar":
            np.testing.assert_array_equal(back.decode(w), synergies.decode(w))
        else:
            states = finger_play[0][:30]
            np.testing.assert_array_equal(back.decode(states, w), synergies.decode(states, w))
    out = convert_legacy_synergies(tmp_path / "sar.pkl", True, out=tmp_path / "x" / "s.npz")
    assert load_synergies(out).n_synergies == 2
    with pytest.raises(ValueError, match=r"\.npz archive, not a legacy pickle"):
        convert_legacy_synergies(tmp_path / "sar.npz", trust=True)
    with pytest.raises(ValueError, match="out must differ"):
        convert_legacy_synergies(tmp_path / "sar.pkl", trust=True, out=tmp_path / "sar.pkl")
    (tmp_path / "dict.pkl").write_bytes(pickle.dumps({"pca": 1}))
    with pytest.raises(SynergiesFileError, match=r"dict\.pkl holds a dict"):
        convert_legacy_synergies(tmp_path / "dict.pkl", trust=True)
    assert not (tmp_path / "dict.npz").exists()
    with pytest.raises(SynergiesFileError, match="no legacy synergies file"):
        convert_legacy_synergies(tmp_path / "nope.pkl", trust=True)


def _rewrite(path, change):
    """Rewrite a synergies file with ``change(metadata, arrays)`` applied, checksum renewed."""
    with np.load(path, allow_pickle=False) as archive:
        arrays = {name: archive[name] for name in archive.files}
    metadata = json.loads(str(arrays.pop("metadata")[()]))
    change(metadata, arrays)
    metadata["sha256"] = synergy_wrappers._checksum(metadata, arrays)
    np.savez(path, **arrays, metadata=np.array(json.dumps(metadata)))


def test_bad_files_raise_clear_errors(tmp_path, sar6, sdsar7):
    good = save_synergies(sar6, tmp_path / "good.npz")
    sd_path = save_synergies(sdsar7, tmp_path / "sd.npz")
    with pytest.raises(SynergiesFileError, match=r"no synergies file at .*nope\.npz"):
        load_synergies(tmp_path / "nope.npz")
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not an archive")
    with pytest.raises(SynergiesFileError, match=r"garbage\.npz: it is not a \.npz archive"):
        load_synergies(garbage)

    def damaged(name, data):
        (tmp_path / name).write_bytes(data)
        with pytest.raises(SynergiesFileError, match=rf"{name}") as error:
            load_synergies(tmp_path / name)
        assert not isinstance(error.value, LegacySynergiesError)

    data = good.read_bytes()
    damaged("empty.npz", b"")
    damaged("truncated.npz", data[: len(data) // 2])
    with np.load(good, allow_pickle=False) as archive:
        text = str(archive["metadata"][()])
        inside = [
            data.index(archive["pca.mean_"].tobytes()) + 17,  # an array's bytes
            data.index(text.encode("utf-32-le")) + 401,  # the metadata's JSON
        ]
    for where in inside:
        flipped = bytearray(data)
        flipped[where] ^= 0x01
        damaged("flipped.npz", bytes(flipped))

    # arrays edited: the checksum names the file
    with np.load(good, allow_pickle=False) as archive:
        arrays = {name: archive[name] for name in archive.files}
    arrays["pca.mean_"] = arrays["pca.mean_"] + 1e-12
    np.savez(tmp_path / "edited.npz", **arrays)
    with pytest.raises(SynergiesFileError, match=r"edited\.npz is damaged: the SHA-256"):
        load_synergies(tmp_path / "edited.npz")

    # another .npz (a PlayData file), another format tag, an unknown kind, a newer version
    np.savez(tmp_path / "play.npz", states=np.zeros((2, 3)))
    with pytest.raises(SynergiesFileError, match=r"play\.npz is a \.npz archive without"):
        load_synergies(tmp_path / "play.npz")
    cases = {
        "tag": (lambda m, a: m.update(format="jose_gym.dynamics"), "wrong format tag"),
        "kind": (lambda m, a: m.update(kind="lattice"), "its kind is 'lattice'"),
        "newer": (lambda m, a: m.update(version=2), r"version 2, newer .*upgrade jose_gym"),
        "shape": (lambda m, a: a.update({"pca.mean_": np.zeros(5)}), r"pca\.mean_ should"),
        "missing": (lambda m, a: a.pop("scaler.scale_"), r"scaler\.scale_ should"),
        "method": (
            lambda m, a: m["attributes"]["pca"].update(transform=1),
            r"pca\.transform, which is no fitted attribute",
        ),
        "decoder": (lambda m, a: m["settings"].update(hidden_sizes=[16]), "decoder weights"),
        "nan": (lambda m, a: a["center"].fill(np.nan), "NaN or inf"),
    }
    for name, (change, message) in cases.items():
        path = tmp_path / f"{name}.npz"
        shutil.copyfile(sd_path if name in ("decoder", "nan") else good, path)
        _rewrite(path, change)
        with pytest.raises(SynergiesFileError, match=rf"{name}\.npz.*{message}"):
            load_synergies(path)

    # the other kind than the caller needs
    with pytest.raises(SynergiesFileError, match=r"sd\.npz holds sdsar synergies, not sar"):
        load_synergies(sd_path, kind="sar")
    with pytest.raises(SynergiesFileError, match=r"good\.npz holds sar synergies, not sdsar"):
        SDSARActionWrapper(gym.make(FINGER), good)
    with pytest.raises(ValueError, match="kind must be one of"):
        load_synergies(good, kind="pca")

    # nothing is written for what cannot be saved
    with pytest.raises(TypeError, match="SARSynergies or SDSARSynergies"):
        save_synergies({"pca": 1}, tmp_path / "x.npz")
    broken = SDSARSynergies(sdsar7.decoder, sdsar7.center, np.full(3, np.inf))
    with pytest.raises(ValueError, match=r"refusing to save .*scale holds NaN or inf"):
        save_synergies(broken, tmp_path / "x.npz")
    assert not (tmp_path / "x.npz").exists()


def test_bad_envs_synergies_and_actions_raise_clear_errors(sar6, sar7, sdsar7):
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        SARActionWrapper(EchoBoxEnv(low=-np.ones(7), high=np.ones(7)), sar6)
    with pytest.raises(ValueError, match="finite"):
        SARActionWrapper(EchoBoxEnv(low=np.full(6, -np.inf), high=np.ones(6)), sar6)
    with pytest.raises(ValueError, match="Box action space"):
        SARActionWrapper(gym.make("CartPole-v1"), sar6)
    with pytest.raises(TypeError, match="needs SARSynergies"):
        SARActionWrapper(gym.make(FINGER), sdsar7)
    with pytest.raises(TypeError, match="needs SDSARSynergies"):
        SDSARActionWrapper(gym.make(FINGER), sar7)
    with pytest.raises(TypeError, match="no MuJoCo model"):
        SDSARActionWrapper(EchoBoxEnv(low=-np.ones(7), high=np.ones(7)), sdsar7)
    rng = np.random.default_rng(0)
    wrong_state = SDSARSynergies.fit(
        rng.normal(size=(50, 5)), rng.uniform(-1, 1, (50, 7)), 2, n_steps=1, hidden_sizes=(8,)
    )
    with pytest.raises(ValueError, match="decoder reads 5"):
        SDSARActionWrapper(gym.make(FINGER), wrong_state)

    env = SARActionWrapper(EchoBoxEnv(), sar6)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(8,\) \(2 synergy entries, then 6 direct"):
        env.step(np.zeros(7, np.float32))
    with pytest.raises(ValueError, match="NaN or inf"):
        env.step(np.full(8, np.nan, np.float32))
    with pytest.raises(TypeError, match="real array"):
        env.step(np.array(["a"] * 8))
    assert env.unwrapped.received == []  # nothing bad reached the env


def test_fit_and_decode_reject_bad_data(sdsar7):
    rng = np.random.default_rng(0)
    states, acts = rng.normal(size=(30, 4)), rng.uniform(-1, 1, (30, 6))
    with pytest.raises(ValueError, match="one row per sample"):
        SDSARSynergies.fit(states[:10], acts, 2)
    with pytest.raises(ValueError, match=r"n_synergies must be in \[1, muscles=6\]"):
        SDSARSynergies.fit(states, acts, 7)
    with pytest.raises(ValueError, match="NaN or inf"):
        SDSARSynergies.fit(np.full_like(states, np.nan), acts, 2)
    with pytest.raises(ValueError, match="2-d array"):
        SDSARSynergies.fit(states[0], acts, 2)
    with pytest.raises(ValueError, match="same batch shape"):
        sdsar7.decode(np.zeros((2, 13)), np.zeros(3))
    with pytest.raises(ValueError, match=r"states must have shape \(13,\)"):
        sdsar7.decode(np.zeros(12), np.zeros(3))


@pytest.mark.parametrize("algo", ["sar", "sdsar"])
def test_sac_learns_on_the_wrapped_finger(algo, sar7, sdsar7):
    echo = Echo(gym.make(FINGER))
    env = SARActionWrapper(echo, sar7) if algo == "sar" else SDSARActionWrapper(echo, sdsar7)
    model = SAC(
        "MlpPolicy",
        env,
        learning_starts=100,
        batch_size=64,
        policy_kwargs={"net_arch": [32, 32]},
        seed=0,
        device="cpu",
    )
    model.learn(300)
    assert len(echo.received) == 300
    sent = np.array(echo.received)
    assert np.isfinite(sent).all() and sent.min() >= 0 and sent.max() <= 1
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert action.shape == (10,) and np.isfinite(action).all()
    assert env.env.action_space.contains(env.action(action))
