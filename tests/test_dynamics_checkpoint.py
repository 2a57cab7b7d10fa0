"""Checkpoint round trips and every bad-file case of load_dynamics."""

from __future__ import annotations

import hashlib
import os
import re

import gymnasium as gym
import pytest
import torch

import jose_gym  # noqa: F401  (registers the ids)
from jose_gym.dynamics import (
    FORMAT_TAG,
    FORMAT_VERSION,
    MAX_ABS_STATISTIC,
    MAX_ABS_WEIGHT,
    ControlAffineDynamics,
    DynamicsCheckpointError,
    DynamicsTrainer,
    load_dynamics,
    payload_checksum,
    save_dynamics,
)
from jose_gym.envs.registration import default_rank, same_body_ids
from jose_gym.pretrained import available, pretrained_path

S, N, M = 4, 3, 6


@pytest.fixture
def trained() -> ControlAffineDynamics:
    torch.manual_seed(0)
    model = ControlAffineDynamics(S, N, M, rank=2, hidden_sizes=(16, 8), dropout=(0.3, 0.2))
    trainer = DynamicsTrainer(model, lr=1e-2, batch_size=32)
    for _ in range(3):
        trainer.step(torch.randn(32, S) * 4 + 2, torch.rand(32, M), torch.randn(32, N))
    assert model.normalizer.count.item() == 96
    return model


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("rank", [2, None])
def test_round_trip_identical_outputs(tmp_path, dtype, rank):
    torch.manual_seed(1)
    model = ControlAffineDynamics(S, N, M, rank=rank, hidden_sizes=(16,), dropout=(0.4,))
    model.update_normalizer(torch.randn(50, S, dtype=torch.float64) * 3 - 1)
    model = model.to(dtype)
    path = save_dynamics(
        model, tmp_path / "sub" / "dyn.pt", metadata={"env": "X-v0", "steps": [1, 2]}
    )
    assert path.is_file() and not list(path.parent.glob("*.tmp"))
    loaded = load_dynamics(path, state_dim=S, target_dim=N, action_dim=M)
    assert loaded.config == model.config and loaded.dtype == dtype
    assert loaded.checkpoint_metadata == {"env": "X-v0", "steps": [1, 2]}
    for key, value in model.state_dict().items():
        assert torch.equal(loaded.state_dict()[key], value), key
    assert loaded.normalizer.mean.dtype == torch.float64
    states = torch.randn(9, S, dtype=dtype)
    actions = torch.rand(9, M, dtype=dtype)
    with torch.no_grad():
        for x, y in zip(
            model(states, stochastic=False), loaded(states, stochastic=False), strict=True
        ):
            assert (x is None and y is None) or torch.equal(x, y)
        torch.manual_seed(42)
        sampled = model.sample_params(states, 5)
        mean, var = model.predict(states, actions, n_samples=7)
        torch.manual_seed(42)
        sampled_loaded = loaded.sample_params(states, 5)
        mean_l, var_l = loaded.predict(states, actions, n_samples=7)
    assert torch.equal(sampled.input_matrix, sampled_loaded.input_matrix)
    assert torch.equal(mean, mean_l) and torch.equal(var, var_l)


def test_trained_model_round_trip_and_overwrite(tmp_path, trained):
    path = tmp_path / "dyn.pt"
    save_dynamics(trained, path)
    first = path.read_bytes()
    save_dynamics(trained, path, metadata={"again": True})  # atomic overwrite
    loaded = load_dynamics(path)
    assert path.read_bytes() != first and loaded.checkpoint_metadata == {"again": True}
    assert loaded.normalizer.count.item() == 96
    s = torch.randn(5, S) * 4 + 2
    with torch.no_grad():
        torch.testing.assert_close(loaded.precoder(s), trained.precoder(s), rtol=0, atol=0)
    assert sorted(os.listdir(tmp_path)) == ["dyn.pt"]


def test_missing_file(tmp_path):
    with pytest.raises(DynamicsCheckpointError, match="does not exist"):
        load_dynamics(tmp_path / "nope.pt")


def test_not_a_torch_file(tmp_path):
    path = tmp_path / "text.pt"
    path.write_text("hello, I am not a checkpoint")
    with pytest.raises(
        DynamicsCheckpointError, match="corrupted, truncated or not written by torch"
    ):
        load_dynamics(path)


def test_truncated_file(tmp_path, trained):
    path = save_dynamics(trained, tmp_path / "dyn.pt")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DynamicsCheckpointError, match=r"cannot read .* corrupted, truncated"):
        load_dynamics(path)


def test_corrupted_bytes(tmp_path, trained):
    path = save_dynamics(trained, tmp_path / "dyn.pt")
    data = bytearray(path.read_bytes())
    data[:64] = b"\x00" * 64
    path.write_bytes(bytes(data))
    with pytest.raises(DynamicsCheckpointError, match="cannot read"):
        load_dynamics(path)


def test_wrong_format_tag(tmp_path, trained):
    path = tmp_path / "other.pt"
    torch.save({"format": "someone.else", "version": 1}, path)
    with pytest.raises(
        DynamicsCheckpointError,
        match=r"wrong format tag: expected 'jose_gym\.dynamics', found 'someone\.else'",
    ):
        load_dynamics(path)
    torch.save(trained.state_dict(), path)  # a bare state dict has no tag either
    with pytest.raises(DynamicsCheckpointError, match=r"wrong format tag.*found None"):
        load_dynamics(path)
    torch.save(torch.zeros(3), path)
    with pytest.raises(DynamicsCheckpointError, match="found a Tensor"):
        load_dynamics(path)


def test_unknown_version(tmp_path, trained):
    path = save_dynamics(trained, tmp_path / "dyn.pt")
    payload = torch.load(path, weights_only=True)
    payload["version"] = FORMAT_VERSION + 1
    torch.save(payload, path)
    with pytest.raises(DynamicsCheckpointError, match=r"unknown format version 2.*reads version 1"):
        load_dynamics(path)
    assert payload["format"] == FORMAT_TAG


def test_size_mismatch_names_expected_and_found(tmp_path, trained):
    path = save_dynamics(trained, tmp_path / "dyn.pt")
    with pytest.raises(DynamicsCheckpointError, match="state_dim: expected 5, found 4") as err:
        load_dynamics(path, state_dim=S + 1)
    assert "train a new model" in str(err.value)
    with pytest.raises(
        DynamicsCheckpointError,
        match="target_dim: expected 23, found 3; action_dim: expected 39, found 6",
    ):
        load_dynamics(path, state_dim=S, target_dim=23, action_dim=39)
    assert load_dynamics(path, state_dim=S, target_dim=N, action_dim=M).config == trained.config


def test_pickled_objects_are_refused(tmp_path, trained):
    path = tmp_path / "pickled.pt"
    torch.save({"format": FORMAT_TAG, "model": trained}, path)  # a whole module: needs pickle
    with pytest.raises(DynamicsCheckpointError, match="cannot read"):
        load_dynamics(path)


def test_bad_metadata_is_refused_before_writing(tmp_path, trained):
    with pytest.raises(TypeError, match=r"metadata\['x'\] holds a object"):
        save_dynamics(trained, tmp_path / "dyn.pt", metadata={"x": object()})
    assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------- integrity (issue 12)


def _resave(path, payload) -> None:
    """Write ``payload`` as it is, like an older jose_gym or an edited file would."""
    torch.save(payload, path)


def test_a_checksum_is_recorded_and_a_flipped_byte_is_refused(tmp_path, trained):
    path = save_dynamics(trained, tmp_path / "dyn.pt")
    payload = torch.load(path, weights_only=True)
    assert len(payload["checksum"]["sha256"]) == 64
    weights = trained.head.weight.detach().numpy().tobytes()
    data = bytearray(path.read_bytes())
    where = data.find(weights)
    assert where > 0  # the raw float32 bytes of head.weight, stored uncompressed
    data[where + 5] ^= 0x01  # one bit of one weight: torch.load reads it without a word
    path.write_bytes(bytes(data))
    with pytest.raises(DynamicsCheckpointError, match=r"dyn\.pt is damaged: the SHA-256"):
        load_dynamics(path)


def test_an_edited_payload_with_a_stale_checksum_is_refused(tmp_path, trained):
    path = save_dynamics(trained, tmp_path / "dyn.pt", metadata={"task": "X-v0"})
    payload = torch.load(path, weights_only=True)
    payload["metadata"]["task"] = "Y-v0"
    _resave(path, payload)
    with pytest.raises(DynamicsCheckpointError, match="is damaged"):
        load_dynamics(path)


@pytest.mark.parametrize(
    ("value", "message"),
    [(float("nan"), "non-finite"), (float("inf"), "non-finite"), (1e20, "beyond the bound")],
)
@pytest.mark.parametrize("checksum", ["none", "valid"])
def test_non_finite_or_absurd_weights_are_refused(tmp_path, trained, value, message, checksum):
    """With no checksum (an older file) and with a matching one (a model that diverged)."""
    path = save_dynamics(trained, tmp_path / "bad.pt")
    payload = torch.load(path, weights_only=True)
    payload["state_dict"]["linears.0.weight"][0, 0] = value
    del payload["checksum"]
    if checksum == "valid":
        keys = ("config", "dtype", "metadata", "state_dict")
        payload["checksum"] = {"sha256": payload_checksum(*(payload[k] for k in keys))}
    _resave(path, payload)
    with pytest.raises(DynamicsCheckpointError, match=rf"bad\.pt.*linears\.0\.weight.*{message}"):
        load_dynamics(path)


def test_a_diverged_model_is_not_saved(tmp_path, trained):
    with torch.no_grad():
        trained.head.bias[0] = float("nan")
    with pytest.raises(DynamicsCheckpointError, match=r"refusing to save.*head\.bias.*non-finite"):
        save_dynamics(trained, tmp_path / "nan.pt")
    assert not list(tmp_path.iterdir())


def test_the_bounds_leave_long_runs_and_large_states_alone(tmp_path, trained):
    trained.normalizer.count.fill_(5e7)  # fifty million transitions: beyond the weight bound
    trained.normalizer.var.fill_(1e9)
    with torch.no_grad():
        trained.head.weight[0, 0] = MAX_ABS_WEIGHT  # at the bound, not past it
    loaded = load_dynamics(save_dynamics(trained, tmp_path / "long.pt"))
    assert loaded.normalizer.count.item() == 5e7
    assert MAX_ABS_STATISTIC > 1e9 and MAX_ABS_WEIGHT == 1e6


def test_a_checkpoint_without_a_checksum_still_loads(tmp_path, trained):
    path = save_dynamics(trained, tmp_path / "old.pt")
    payload = torch.load(path, weights_only=True)
    del payload["checksum"]
    _resave(path, payload)
    assert load_dynamics(path).config == trained.config


@pytest.mark.parametrize("name", available())
def test_the_shipped_checkpoints_load_unchanged(name):
    path = pretrained_path(name)
    before = hashlib.sha256(path.read_bytes()).hexdigest()
    model = load_dynamics(path, task=same_body_ids(model_task(path)))
    manifold_rank = model.rank or model.checkpoint_metadata["manifold_rank"]  # full rank: top-k
    assert manifold_rank == default_rank(model_task(path))  # 15 on the MyoHand, 3 on the finger
    assert hashlib.sha256(path.read_bytes()).hexdigest() == before


def model_task(path) -> str:
    return torch.load(path, weights_only=True)["metadata"]["task"]


def test_weights_that_do_not_fit_their_config_name_the_file_and_the_shapes(tmp_path, trained):
    path = save_dynamics(trained, tmp_path / "dyn.pt")
    payload = torch.load(path, weights_only=True)
    payload["state_dict"]["head.weight"] = torch.zeros(3, 8)
    del payload["checksum"]
    _resave(path, payload)
    expected = tuple(trained.head.weight.shape)
    with pytest.raises(
        DynamicsCheckpointError,
        match=rf"dyn\.pt holds weights that do not fit its own config \(state_dim=4, "
        rf"target_dim=3, action_dim=6.*head\.weight: expected shape {re.escape(str(expected))}, "
        r"found \(3, 8\)",
    ):
        load_dynamics(path)


def test_a_checkpoint_of_another_task_is_refused_when_the_task_is_known(tmp_path, trained):
    path = save_dynamics(
        trained, tmp_path / "pen.pt", metadata={"task": "JoSE-PenTwirl-Muscles-v0"}
    )
    with pytest.raises(
        DynamicsCheckpointError,
        match=r"pen\.pt was trained on task 'JoSE-PenTwirl-Muscles-v0' .*not on "
        r"'JoSE-KeyTurn-Muscles-v0'.*jose pretrain JoSE-KeyTurn-Muscles-v0",
    ):
        load_dynamics(path, task="JoSE-KeyTurn-Muscles-v0")
    assert load_dynamics(path, task=same_body_ids("JoSE-PenTwirl-v0")).rank == 2
    assert load_dynamics(path).rank == 2  # no task given: a transfer on purpose
    untagged = save_dynamics(trained, tmp_path / "untagged.pt")  # e.g. a wrapper's save
    assert load_dynamics(untagged, task="JoSE-KeyTurn-Muscles-v0").rank == 2


def test_the_reorient_family_shares_one_body_and_checkpoint():
    ids = same_body_ids("JoSE-Reorient8-v0")
    assert ids[0] == "JoSE-Reorient8-Muscles-v0" and "JoSE-Reorient100-Muscles-v0" in ids
    assert "JoSE-PenTwirl-Muscles-v0" not in ids
    assert same_body_ids("myoHandPenTwirlRandom-v0")[1] == "JoSE-PenTwirl-Muscles-v0"


def test_a_latent_env_refuses_a_checkpoint_of_another_task(tmp_path):
    finger = ControlAffineDynamics(13, 3, 7, rank=3, hidden_sizes=(16,), dropout=(0.1,))
    other = save_dynamics(finger, tmp_path / "o.pt", metadata={"task": "JoSE-KeyTurn-Muscles-v0"})
    with pytest.raises(DynamicsCheckpointError, match=r"o\.pt was trained on task 'JoSE-KeyTurn"):
        gym.make("JoSE-MuscleFinger-v0", dynamics=str(other), learn=False)
    own = save_dynamics(
        finger, tmp_path / "f.pt", metadata={"task": "JoSE-MuscleFinger-Muscles-v0"}
    )
    env = gym.make("JoSE-MuscleFinger-v0", dynamics=str(own), learn=False)
    assert env.action_space.shape == (3,)
    env.close()
