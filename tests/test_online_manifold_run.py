"""``jose train`` on a latent id with its manifold fine-tuned online (``--learn-manifold``).

The wrapper's online model (weights, normaliser, Adam, transitions, generator, counters) is
checkpointed with the run and a resume continues it bit for bit; evaluation acts on it as it
stood, frozen; a run on a frozen manifold writes what it wrote before.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import shutil

import pytest
import torch
from stable_baselines3 import SAC

import jose_gym  # noqa: F401
from jose_gym.cli import main
from jose_gym.experiments import session
from jose_gym.experiments.checkpoint import MANIFOLD_FILE
from jose_gym.experiments.online_manifold import read_states
from jose_gym.experiments.run import (
    RunError,
    RunSpec,
    load_trained,
    resume_run,
    start_run,
    trained_manifold,
)
from jose_gym.pretrained import pretrained_path

pytestmark = pytest.mark.usefixtures("one_torch_thread")

LATENT = "JoSE-MuscleFinger-v0"  # 100-step episodes
SAC_TINY = {"learning_starts": 50, "batch_size": 16, "policy_kwargs": {"net_arch": [16]}}
ONLINE = {
    "pretrained": True,
    "learn": True,
    "learning_starts": 40,
    "train_every": 7,  # a round at step 203: the model changes in the episode cut at 210
    "gradient_steps": 2,
    "batch_size": 16,
    "buffer_size": 150,  # wraps around before the end: the ring's position is state too
}
CHECKPOINT_FILES = {"agent.zip", "vecnormalize.pkl", "replay.npz", "state.pkl", "manifest.json"}


def _spec(manifold=ONLINE, **overrides):
    settings = dict(
        seed=1,
        total_timesteps=300,
        eval_freq=140,
        eval_episodes=1,
        checkpoint_freq=70,  # at 70, 140, 210, 280 and 300: mid-episode
        agent_kwargs=SAC_TINY,
        manifold=dict(manifold),
    )
    return RunSpec(LATENT, "sac", **{**settings, **overrides})


def _assert_same(a, b, where="state"):
    """Equal nested states: tensors bit for bit (and dtype), numbers (NaN equal to NaN)."""
    if isinstance(a, torch.Tensor):
        assert isinstance(b, torch.Tensor) and a.dtype == b.dtype, where
        assert torch.equal(a, b), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), where
        for key in a:
            _assert_same(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for index, (x, y) in enumerate(zip(a, b, strict=True)):
            _assert_same(x, y, f"{where}[{index}]")
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), where
    else:
        assert a == b, where


def _wrapper_state(agent):
    return agent.get_env().venv.call_each("manifold_state")[0]


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The online run, from start to end without a stop (on one torch thread, as the
    tests: a module fixture is set up before theirs)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return start_run(tmp_path_factory.mktemp("online") / "a", _spec(), progress=False)
    finally:
        torch.set_num_threads(threads)


def test_a_resumed_online_run_continues_its_manifold_bit_for_bit(
    tmp_path, monkeypatch, uninterrupted
):
    class Crash(Exception):
        pass

    original = session.TrainingSession.on_rollout_end

    def crash_after_checkpoint(self, timesteps):
        original(self, timesteps)
        if timesteps == 210:  # the checkpoint at 210: 10 steps into the third episode
            raise Crash

    monkeypatch.setattr(session.TrainingSession, "on_rollout_end", crash_after_checkpoint)
    with pytest.raises(Crash):
        start_run(tmp_path / "b", _spec(), progress=False)
    monkeypatch.setattr(session.TrainingSession, "on_rollout_end", original)
    saved = read_states(tmp_path / "b" / "checkpoint" / MANIFOLD_FILE, 1)[0]
    assert saved["learner"]["updates"] > 0 and len(saved["episode_actions"]) == 10
    assert saved["learner"]["buffer"]["size"] == 150  # full: it wrapped around

    restored = {}
    learn = session.TrainingSession.learn

    def capture_then_learn(self):
        restored.update(_wrapper_state(self.agent))
        learn(self)

    monkeypatch.setattr(session.TrainingSession, "learn", capture_then_learn)
    resumed = resume_run(tmp_path / "b", progress=False)
    _assert_same(saved, restored)  # the wrapper after the resume is the one saved, bitwise

    for name in ("episodes.csv", "evaluations.csv"):
        assert (uninterrupted / name).read_text() == (resumed / name).read_text(), name
    end_a = read_states(uninterrupted / "checkpoint" / MANIFOLD_FILE, 1)[0]
    end_b = read_states(resumed / "checkpoint" / MANIFOLD_FILE, 1)[0]
    _assert_same(end_a, end_b)  # weights, Adam, transitions, generator, counters at the end
    a = SAC.load(uninterrupted / "checkpoint" / "agent.zip").policy.state_dict()
    b = SAC.load(resumed / "checkpoint" / "agent.zip").policy.state_dict()
    assert all(torch.equal(a[key], b[key]) for key in a)


def test_evaluation_acts_on_the_fine_tuned_manifold_frozen(uninterrupted):
    meta = json.loads((uninterrupted / "run.json").read_text())
    assert meta["manifold"]["learning"] == "online"
    assert meta["manifold"]["source"] == "shipped"
    assert meta["manifold"]["online_settings"]["train_every"] == 7
    saved = read_states(uninterrupted / "checkpoint" / MANIFOLD_FILE, 1)[0]["learner"]["model"]
    _, _, env = load_trained(uninterrupted, device="cpu")
    try:
        wrapper = env.venv.envs[0]
        assert wrapper.get_wrapper_attr("config").learn is False  # frozen while evaluating
        _assert_same(saved, wrapper.get_wrapper_attr("manifold_weights")())
        shipped = torch.load(pretrained_path("musclefinger_rank3"), weights_only=True)
        differs = [
            not torch.equal(saved[k], v) for k, v in shipped["state_dict"].items() if k in saved
        ]
        assert any(differs)  # it was fine-tuned, and evaluation acts on that
    finally:
        env.close()


def test_a_checkpoint_without_its_manifold_names_the_file(tmp_path, uninterrupted):
    copy = tmp_path / "copy"
    shutil.copytree(uninterrupted, copy)
    (copy / "checkpoint" / MANIFOLD_FILE).unlink()
    with pytest.raises(RunError, match=MANIFOLD_FILE):
        load_trained(copy, device="cpu")


def test_a_run_on_a_frozen_manifold_is_unchanged(tmp_path):
    run_dir = start_run(
        tmp_path / "frozen",
        _spec({"pretrained": True}, total_timesteps=60, eval_freq=0, checkpoint_freq=60),
        progress=False,
    )
    assert {p.name for p in (run_dir / "checkpoint").iterdir()} == CHECKPOINT_FILES
    meta = json.loads((run_dir / "run.json").read_text())
    assert meta["spec"]["manifold"] == {"pretrained": True}
    assert meta["manifold"]["learning"] == "frozen" and "online_settings" not in meta["manifold"]
    _, _, env = load_trained(run_dir, device="cpu")
    try:
        with pytest.raises(ValueError, match="frozen"):
            env.venv.envs[0].get_wrapper_attr("manifold_state")()
    finally:
        env.close()


CHECK_SMALL = ("--states", "3", "--ls-samples", "24", "--reach-samples", "16", "--no-progress")


def _check_metrics(folder):
    """A ``jose check`` result without what names the source (context, label) or timing."""
    payload = json.loads((folder / "check.json").read_text())
    return {k: v for k, v in payload.items() if k not in {"context", "label", "seconds"}}


def test_jose_check_run_measures_the_fine_tuned_manifold(tmp_path, uninterrupted):
    """``jose check --run`` checks the run's manifold as fine-tuned: the same figures as a
    check of a checkpoint written from the evaluation env's lent weights, not the shipped's."""
    spec, weights = trained_manifold(uninterrupted)
    assert spec.env_id == LATENT
    saved = read_states(uninterrupted / "checkpoint" / MANIFOLD_FILE, 1)[0]["learner"]["model"]
    _assert_same(saved, weights)

    _, _, env = load_trained(uninterrupted, device="cpu")
    try:  # the independent path: the evaluation env's manifold, saved as a checkpoint
        fine_tuned = tmp_path / "fine_tuned.pt"
        env.venv.envs[0].get_wrapper_attr("save_dynamics")(fine_tuned)
    finally:
        env.close()
    runs = {
        "run": ("--run", str(uninterrupted)),
        "saved": (LATENT, "--dynamics", str(fine_tuned)),
        "shipped": (LATENT,),
    }
    for name, source in runs.items():
        code, _, err = _cli("check", *source, *CHECK_SMALL, "--out", str(tmp_path / name))
        assert code == 0, err
    assert (
        f"as fine-tuned by the run {uninterrupted}" in (tmp_path / "run" / "check.md").read_text()
    )
    context = json.loads((tmp_path / "run" / "check.json").read_text())["context"]
    assert context["run"] == str(uninterrupted)
    assert context["checkpoint"].endswith("musclefinger_rank3.pt")  # where it started
    assert _check_metrics(tmp_path / "run") == _check_metrics(tmp_path / "saved")
    assert _check_metrics(tmp_path / "run") != _check_metrics(tmp_path / "shipped")


def test_jose_check_run_refusals_name_the_fix(tmp_path, uninterrupted):
    frozen = tmp_path / "frozen"
    frozen.mkdir()
    meta = json.loads((uninterrupted / "run.json").read_text())
    meta["spec"]["manifold"] = {"pretrained": True}
    (frozen / "run.json").write_text(json.dumps(meta))
    with pytest.raises(RunError, match="did not learn its manifold online"):
        trained_manifold(frozen)
    auto = tmp_path / "auto"
    shutil.copytree(uninterrupted, auto)
    meta = json.loads((auto / "run.json").read_text())
    meta["spec"]["manifold"]["rank"] = "auto"
    (auto / "run.json").write_text(json.dumps(meta))
    cases = [
        (("--run", str(frozen)), "check a frozen one's checkpoint with jose check TASK"),
        (("--run", str(auto)), "(rank auto): give --rank K"),
        (("JoSE-PenTwirl-v0", "--run", str(uninterrupted)), "drop TASK"),
        (("--run", str(tmp_path / "nowhere")), "--run"),
        (("--run", str(uninterrupted), "--dynamics", "x.pt"), "not allowed with argument"),
    ]
    for argv, message in cases:
        code, _, err = _cli("check", *argv, *CHECK_SMALL, "--out", str(tmp_path / "out"))
        assert code == 2, argv
        assert message in err, (argv, err)


def _cli(*argv):
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


def test_jose_train_learn_manifold_then_eval(tmp_path):
    out = tmp_path / "ft"
    code, stdout, _ = _cli(
        "train", LATENT, "--algo", "sac", "--learn-manifold", "--manifold-train-every", "20",
        "--manifold-learning-starts", "20", "--manifold-batch-size", "16",
        "--manifold-gradient-steps", "1", "--manifold-lr", "1e-4", "--steps", "60",
        "--hidden", "16", "--learning-starts", "30", "--batch-size", "16", "--eval-freq", "0",
        "--eval-episodes", "1", "--checkpoint-freq", "30", "--out", str(out), "--no-progress",
    )  # fmt: skip
    assert code == 0, stdout
    spec = json.loads((out / "run.json").read_text())["spec"]
    assert spec["manifold"] == {
        "pretrained": True,
        "learn": True,
        "train_every": 20,
        "learning_starts": 20,
        "batch_size": 16,
        "gradient_steps": 1,
        "lr": 1e-4,
    }
    assert (out / "checkpoint" / MANIFOLD_FILE).is_file()
    code, stdout, _ = _cli("eval", str(out), "--episodes", "1")
    assert code == 0 and "fine-tuned online" in stdout and "as it stood at step 60" in stdout


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--manifold-lr", "1e-4"], "add --learn-manifold"),
        (["--learn-manifold", "--subspace", "frechet"], "drop --learn-manifold"),
        (["--learn-manifold", "--n-envs", "2"], "drop --n-envs"),
        (["--learn-manifold", "--algo", "josepi"], "--freeze-dynamics"),
    ],
)
def test_refused_combinations_name_the_fix(tmp_path, options, message):
    task = "JoSE-KeyTurnFixed-v0" if "frechet" in options else LATENT
    argv = ["train", task, "--algo", "sac", "--steps", "60", "--out", str(tmp_path / "r")]
    code, _, err = _cli(*argv, *options)  # a later --algo wins
    assert code == 2 and message in err, err
    assert not (tmp_path / "r").exists()


def test_run_spec_refuses_what_it_cannot_checkpoint():
    with pytest.raises(RunError, match="add learn=True"):
        RunSpec(LATENT, "sac", manifold={"pretrained": True, "lr": 1e-4})
    with pytest.raises(RunError, match="from scratch"):
        RunSpec(LATENT, "sac", manifold={"pretrained": False, "learn": True})
    assert RunSpec(LATENT, "sac", manifold={"learn": True}).manifold == {
        "learn": True,
        "pretrained": True,
    }


def test_a_sweep_configuration_passes_learn_manifold_through_jose_train(benchmark_script):
    from jose_gym.cli.sweep import validate_trials
    from jose_gym.experiments.sweep import Trial

    comparison = benchmark_script("learning_comparison")
    label, algo, task, extra = comparison._parse_config(
        "jose-ft=sac:learn-manifold,manifold-lr=1e-4"
    )
    assert (label, algo, task) == ("jose-ft", "sac", None)
    assert extra == ["--learn-manifold", "--manifold-lr", "1e-4"]
    trial = Trial(
        name="jose-ft-s0", task="JoSE-KeyTurnFixed-v0", algo=algo, seed=0, steps=1000,
        label=label, options=tuple(extra),
    )  # fmt: skip
    validate_trials([trial])
