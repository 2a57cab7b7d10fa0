"""Checkpoint round trips and every bad-file case of load_dynamics."""

from __future__ import annotations

import os

import pytest
import torch

from jose_gym.dynamics import (
    FORMAT_TAG,
    FORMAT_VERSION,
    ControlAffineDynamics,
    DynamicsCheckpointError,
    DynamicsTrainer,
    load_dynamics,
    save_dynamics,
)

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
