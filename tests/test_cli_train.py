"""``jose play / train / eval / plot`` end to end in a temporary folder, resume included."""

from __future__ import annotations

import contextlib
import io

import pytest

from jose_gym.cli import main
from jose_gym.play import PlayData
from jose_gym.training import run as run_module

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


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


def test_train_eval_plot_and_an_interrupted_run_resumed(tmp_path, monkeypatch):
    code, out, _ = run_cli(*TRAIN, "--out", str(tmp_path / "runs" / "a"))
    assert code == 0, out
    assert "final evaluation at 300 steps: fraction solved" in out

    original = run_module._Session.on_rollout_end

    def interrupt(self, timesteps):
        original(self, timesteps)
        if timesteps == 250:
            raise KeyboardInterrupt

    monkeypatch.setattr(run_module._Session, "on_rollout_end", interrupt)
    code, _, err = run_cli(*TRAIN, "--out", str(tmp_path / "runs" / "b"))
    assert code == 130 and "jose train --resume --out" in err
    monkeypatch.setattr(run_module._Session, "on_rollout_end", original)
    code, out, _ = run_cli("train", "--resume", "--out", str(tmp_path / "runs" / "b"))
    assert code == 0 and "resuming josepi" in out
    a, b = tmp_path / "runs" / "a", tmp_path / "runs" / "b"
    assert (a / "evaluations.csv").read_text() == (b / "evaluations.csv").read_text()
    assert (a / "episodes.csv").read_text() == (b / "episodes.csv").read_text()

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
        "--steps", "200", "--out", str(tmp_path / "run"), "--no-progress",
    )  # fmt: skip
    assert code == 0, out
    from jose_gym.agents import JoSEPi

    agent = JoSEPi.load(tmp_path / "run" / "checkpoint" / "agent.zip")
    assert agent.dynamics_updates == 0 and agent.latent_dim == 3
