"""``jose play / train / eval / plot`` end to end in a temporary folder, resume included."""

from __future__ import annotations

import contextlib
import io
import json
import shutil

import gymnasium as gym
import numpy as np
import pytest
import torch

from jose_gym.body.play import PlayData
from jose_gym.cli import main
from jose_gym.dynamics import ControlAffineDynamics, save_dynamics
from jose_gym.experiments import run as run_module
from jose_gym.experiments import session as session_module
from jose_gym.experiments.factory import resolve_task

TRAIN = [
    "train",
    "MuscleFinger",
    "--algo",
    "josepi",
    "--steps",
    "300",
    "--learning-starts",
    "100",
    "--batch-size",
    "32",
    "--hidden",
    "32",
    "--dynamics-hidden",
    "32",
    "--dynamics-lr",
    "1e-3",
    "--eval-freq",
    "150",
    "--eval-episodes",
    "2",
    "--checkpoint-freq",
    "150",
    "--no-progress",
]

pytestmark = pytest.mark.usefixtures("one_torch_thread")

resolve_task("MuscleFinger")  # imports MyoSuite, Gymnasium-Robotics: their notices on stderr now


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


def test_train_eval_plot_and_an_interrupted_run_resumed(tmp_path, monkeypatch):
    code, out, err = run_cli(*TRAIN, "--out", str(tmp_path / "runs" / "a"))
    assert code == 0, out
    assert "final evaluation at 300 steps: fraction solved" in out
    assert "the policy chose 3 numbers a step: latents of its manifold" in out  # JoSEPi's k
    assert "WARNING" not in err  # a healthy manifold: no fallback warning

    original = session_module.TrainingSession.on_rollout_end

    def interrupt(self, timesteps):
        original(self, timesteps)
        if timesteps == 250:
            raise KeyboardInterrupt

    monkeypatch.setattr(session_module.TrainingSession, "on_rollout_end", interrupt)
    code, _, err = run_cli(*TRAIN, "--out", str(tmp_path / "runs" / "b"))
    assert code == 130 and "jose train --resume --out" in err
    monkeypatch.setattr(session_module.TrainingSession, "on_rollout_end", original)
    code, out, _ = run_cli("train", "--resume", "--out", str(tmp_path / "runs" / "b"))
    assert code == 0 and "resuming josepi" in out
    a, b = tmp_path / "runs" / "a", tmp_path / "runs" / "b"
    assert (a / "evaluations.csv").read_text() == (b / "evaluations.csv").read_text()
    assert (a / "episodes.csv").read_text() == (b / "episodes.csv").read_text()
    for name in ("evaluations.csv", "episodes.csv"):  # byte for byte: one line end, \n
        assert (a / name).read_bytes() == (b / name).read_bytes() and b"\r" not in (
            b / name
        ).read_bytes()

    code, out, _ = run_cli("eval", str(a), "--episodes", "3")
    assert code == 0 and "after 300 steps: fraction solved" in out and "over 3 episodes" in out

    code, out, _ = run_cli("plot", str(tmp_path / "runs"), "--out", str(tmp_path / "both.png"))
    assert code == 0 and "| josepi | 2 |" in out
    assert (tmp_path / "both.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (a / "learning_curves.png").is_file()
    assert (a / "logs" / "progress.csv").is_file() and (a / "logs" / "tensorboard").is_dir()


def test_play_writes_transitions(tmp_path):
    code, out, _ = run_cli(
        "play", "MuscleFinger", "--steps", "50", "--out", str(tmp_path / "p.npz"), "--no-progress"
    )
    assert code == 0 and "50 transitions" in out
    assert len(PlayData.load(tmp_path / "p.npz")) == 50
    branched = tmp_path / "b.npz"
    args = ["--steps", "40", "--branches", "4", "--max-speed", "1e4", "--no-progress"]
    code, _, _ = run_cli("play", "MuscleFinger", *args, "--out", str(branched))
    states = PlayData.load(branched).states
    assert code == 0 and np.array_equal(states[1:4], np.repeat(states[:1], 3, axis=0))


def test_bad_command_lines_are_clear_usage_errors(tmp_path):
    (tmp_path / "runs" / "one").mkdir(parents=True)
    (tmp_path / "runs" / "one" / "run.json").write_text("{}")
    code, _, err = run_cli("eval", str(tmp_path / "runs" / "nope"))
    assert code == 2 and "not a run directory" in err and "one" in err
    code, _, err = run_cli("train", "PenTwril", "--algo", "sac")
    assert code == 2 and "did you mean" in err and "PenTwirl" in err
    code, _, err = run_cli("train", "MuscleFinger", "--algo", "dqn")
    assert code == 2 and "invalid choice" in err and "josepi" in err
    code, _, err = run_cli("train", "--resume")
    assert code == 2 and "--out" in err
    code, _, err = run_cli("plot", str(tmp_path / "empty"))
    assert code == 2
    code, _, err = run_cli("train", "MuscleFinger", "--dynamics", str(tmp_path / "no.pt"))
    assert code == 2 and "no such file" in err


def test_decoupled_workflow_play_pretrain_train_frozen(tmp_path):
    play = str(tmp_path / "play.npz")
    assert run_cli("play", "MuscleFinger", "--steps", "400", "--out", play, "--no-progress")[0] == 0
    code, out, _ = run_cli(
        "pretrain", "MuscleFinger", "--play", play, "--train-steps", "30", "--rank", "3",
        "--hidden", "32", "--out", str(tmp_path / "finger.pt"), "--no-progress",
    )  # fmt: skip
    assert code == 0 and "play: 400 transitions" in out
    code, out, _ = run_cli(
        *TRAIN[:-1], "--dynamics", str(tmp_path / "finger.pt"), "--freeze-dynamics",
        "--steps", "200", "--checkpoint-freq", "50", "--out", str(tmp_path / "run"),
        "--no-progress",
    )  # fmt: skip
    assert code == 0, out
    from jose_gym.agents import JoSEPi
    from jose_gym.experiments.run_directory import dynamics_snapshots

    agent = JoSEPi.load(tmp_path / "run" / "checkpoint" / "agent.zip")
    assert agent.dynamics_updates == 0 and agent.latent_dim == 3
    # four checkpoints of one frozen model: its snapshot is written once, at the first
    assert [step for step, _ in dynamics_snapshots(tmp_path / "run")] == [50]


SAC = [
    "train", "MuscleFinger", "--algo", "sac", "--steps", "200", "--learning-starts", "100",
    "--batch-size", "32", "--hidden", "32", "--eval-freq", "0", "--eval-episodes", "1",
    "--no-progress",
]  # fmt: skip


def finger_checkpoint(path, *, value=None, zero_head=False, task=None):
    """A MuscleFinger-sized dynamics checkpoint (JoSEPi's 13 state entries, 3 DoFs, 7
    muscles), optionally with a weight set to ``value`` (written without save_dynamics'
    checks, as a diverged older run would have) or a zero input-matrix head."""
    torch.manual_seed(0)
    model = ControlAffineDynamics(13, 3, 7, rank=3, hidden_sizes=(32,), dropout=(0.5,))
    if zero_head:  # finite, but every precoder collapses: the guard's fallback basis acts
        with torch.no_grad():
            model.head.weight.zero_()
            model.head.bias.zero_()
    save_dynamics(model, path, metadata={} if task is None else {"task": task})
    if value is not None:
        payload = torch.load(path, weights_only=True)
        payload["state_dict"]["head.weight"][0, 0] = value
        del payload["checksum"]
        torch.save(payload, path)
    return str(path)


@pytest.mark.parametrize("value", [float("nan"), 1e20])
@pytest.mark.parametrize("algo", ["josepi", "latent sac"])
def test_a_non_finite_dynamics_checkpoint_stops_jose_train_before_it_runs(tmp_path, algo, value):
    bad = finger_checkpoint(tmp_path / "bad.pt", value=value)
    task, algo = ("JoSE-MuscleFinger-v0", "sac") if algo == "latent sac" else ("MuscleFinger", algo)
    out = tmp_path / "run"
    code, _, err = run_cli(
        "train", task, "--algo", algo, "--dynamics", bad, "--out", str(out), "--no-progress"
    )
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert "bad.pt holds unusable weights: head.weight" in err and not out.exists()


def test_a_dynamics_checkpoint_of_another_task_is_refused(tmp_path):
    pen = finger_checkpoint(tmp_path / "pen.pt", task="JoSE-PenTwirl-Muscles-v0")
    code, _, err = run_cli(*TRAIN, "--dynamics", pen, "--out", str(tmp_path / "run"))
    assert code == 2 and "pen.pt was trained on task 'JoSE-PenTwirl-Muscles-v0'" in err
    assert "not on 'JoSE-MuscleFinger-Muscles-v0'" in err


def test_a_run_mostly_on_the_fallback_basis_ends_with_a_loud_warning(tmp_path):
    """A finite but collapsed manifold loads (nothing is wrong with the file), trains to the
    end and exits 0 as before, but no longer silently: 100 of 100 policy steps fell back."""
    zero = finger_checkpoint(tmp_path / "zero.pt", zero_head=True)
    code, out, err = run_cli(
        *TRAIN[:-1], "--dynamics", zero, "--freeze-dynamics", "--steps", "200",
        "--out", str(tmp_path / "run"), "--no-progress",
    )  # fmt: skip
    assert code == 0, out
    assert "WARNING: JoSEPi acted on its fixed random fallback basis" in err
    assert "in 100 of its 100 policy steps (100%)" in err
    assert run_module.fallback_warning(tmp_path / "run") is not None


def test_a_run_killed_before_its_first_checkpoint_starts_again(tmp_path, monkeypatch):
    out = tmp_path / "run"
    command = [*SAC, "--checkpoint-freq", "1000", "--out", str(out)]
    original = session_module.TrainingSession.on_rollout_end

    def interrupt(self, timesteps):
        original(self, timesteps)
        if timesteps == 150:
            raise KeyboardInterrupt

    monkeypatch.setattr(session_module.TrainingSession, "on_rollout_end", interrupt)
    code, _, err = run_cli(*command)
    assert code == 130 and "before the first checkpoint: there is nothing to resume" in err
    monkeypatch.setattr(session_module.TrainingSession, "on_rollout_end", original)
    first = json.loads((out / "run.json").read_text())["run_id"]

    code, _, err = run_cli("train", "--resume", "--out", str(out))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "stopped before its first checkpoint" in err
    assert f"Start it again with the same command, which replaces it: jose {command[0]}" in err

    code, printed, _ = run_cli(*command)
    assert code == 0 and "stopped before its first checkpoint: replacing it" in printed
    assert json.loads((out / "run.json").read_text())["run_id"] != first
    steps = [int(line.split(",")[0]) for line in (out / "episodes.csv").read_text().split()[1:]]
    assert steps == [100, 200]  # the new run's episodes only, once each
    code, _, err = run_cli(*command)  # now it holds a checkpoint: never replaced
    assert code == 2 and "already holds a run; continue it with --resume" in err


def test_a_finished_run_kept_without_its_checkpoint_is_never_replaced(tmp_path):
    """A clone has a committed run's results but not its git-ignored ``checkpoint/``: the
    run is finished, not one that stopped before its first checkpoint, and neither ``jose
    train`` with its command nor the advice of ``jose eval`` may replace it."""
    out = tmp_path / "run"
    command = [*SAC, "--out", str(out)]
    code, stdout, stderr = run_cli(*command)
    assert code == 0, stdout + stderr
    shutil.rmtree(out / "checkpoint")
    kept = {path.name: path.read_bytes() for path in out.iterdir() if path.is_file()}

    code, _, err = run_cli(*command)
    assert code == 2 and "holds a finished run's results without its checkpoint" in err
    assert "choose another --out" in err
    code, _, err = run_cli("eval", str(out))
    assert code == 2 and "finished run's results without its checkpoint" in err
    assert "which replaces it" not in err and "into another --out with its command: jose" in err
    assert {path.name: path.read_bytes() for path in out.iterdir() if path.is_file()} == kept


def test_rank_sets_the_k_of_a_latent_env_on_a_full_rank_manifold(tmp_path):
    """``--rank`` reaches the latent env of sac on a latent id (the top-k row space of a
    full-rank manifold), as the rank sweep of Table VI needs; without it, the id's own k."""
    torch.manual_seed(0)
    model = ControlAffineDynamics(13, 3, 7, rank=None, hidden_sizes=(32,), dropout=(0.1,))
    model.normalizer.update(torch.randn(64, 13))  # rank="auto" samples its states from these
    full = tmp_path / "full.pt"
    save_dynamics(model, full)
    shapes = {}
    for rank in ("2", "task", "auto"):
        out = tmp_path / f"rank-{rank}"
        code, out_text, err = run_cli(
            "train", "JoSE-MuscleFinger-v0", "--algo", "sac", "--dynamics", str(full),
            "--rank", rank, "--steps", "100", "--learning-starts", "50", "--batch-size", "16",
            "--hidden", "16", "--eval-freq", "0", "--out", str(out), "--no-progress",
        )  # fmt: skip
        assert code == 0, err
        meta = json.loads((out / "run.json").read_text())
        agent = run_module.load_trained(out)[0]
        shapes[rank] = (meta["spec"]["manifold"].get("rank"), agent.action_space.shape)
        assert (meta["policy_action_dim"],) == agent.action_space.shape  # the k auto chose
        chose = f"the policy chose {agent.action_space.shape[0]} numbers a step: latents"
        assert chose in out_text
    auto = gym.make("JoSE-MuscleFinger-v0", dynamics=str(full), rank="auto")
    assert shapes == {
        "2": (2, (2,)),
        "task": (None, (3,)),
        "auto": ("auto", auto.action_space.shape),  # k from the model's spectrum, as gym.make
    }


def test_rank_auto_is_refused_for_josepi_with_the_fix(tmp_path):
    out = tmp_path / "run"
    code, _, err = run_cli(
        "train", "MuscleFinger", "--algo", "josepi", "--rank", "auto", "--out", str(out)
    )
    assert code == 2 and "--rank auto chooses k" in err and "give it a number" in err
    assert not out.exists()


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error of a machine without CUDA")
@pytest.mark.parametrize("algo", ["sac", "ppo"])
def test_a_missing_cuda_device_is_a_usage_error_for_every_algorithm(tmp_path, algo):
    out = tmp_path / "run"
    code, _, err = run_cli(
        "train", "MuscleFinger", "--algo", algo, "--device", "cuda", "--out", str(out)
    )
    assert code == 2 and "--device: device 'cuda' was asked for" in err and not out.exists()


@pytest.mark.parametrize(
    ("task", "algo", "what"),
    [
        ("JoSE-KeyTurnFixed-Muscles-v0", "josepi", "latents of its manifold"),
        ("JoSE-KeyTurnFixed-Muscles-v0", "sar", "synergy weights"),
        ("JoSE-KeyTurnFixed-v0", "sac", "latents of the env's manifold"),
        ("JoSE-KeyTurnFixed-Muscles-v0", "sac", "the env's actuator commands"),
    ],
)
def test_the_report_names_what_the_policy_chose(task, algo, what):
    from jose_gym.cli.train import _policy_action
    from jose_gym.experiments.run import RunSpec

    assert _policy_action(RunSpec(task, algo)).startswith(what)
