"""Tests of the ``jose`` command line (jose_gym.cli): ``jose pretrain`` end to end, errors."""

from __future__ import annotations

import contextlib
import io
import math
import re

import gymnasium as gym
import numpy as np
import pytest
import torch
from scipy import stats

from jose_gym.cli import baseline_nll, main, whitened_spectrum
from jose_gym.dynamics import ControlAffineDynamics, load_dynamics

PEN_TASK = "myoHandPenTwirlRandom-v0"
TINY = ["--play-steps", "300", "--train-steps", "50", "--hidden", "64,64", "--no-progress"]


@pytest.fixture(scope="module")
def pen_run(tmp_path_factory):
    """One tiny ``jose pretrain`` run on PenTwirl: (exit code, stdout, checkpoint path)."""
    out = tmp_path_factory.mktemp("cli") / "pen.pt"
    with contextlib.redirect_stdout(io.StringIO()) as text:
        code = main(["pretrain", PEN_TASK, *TINY, "--seed", "3", "--out", str(out)])
    return code, text.getvalue(), out


def _printed(text: str, label: str) -> tuple[float, float]:
    match = re.search(rf"{re.escape(label)}\s+(-?[\d.]+)\s+(-?[\d.]+)", text)
    assert match, f"no row {label!r} in:\n{text}"
    return float(match.group(1)), float(match.group(2))


def test_pretrain_end_to_end(pen_run):
    code, text, out = pen_run
    assert code == 0
    assert "held-out NLL" in text and "baseline" in text and "manifold spectrum" in text
    assert str(out.resolve()) in text
    model = load_dynamics(out, state_dim=97, target_dim=23, action_dim=39)
    assert model.rank == 15 and model.hidden_sizes == (64, 64) and model.dropout == (0.5, 0.5)
    meta = model.checkpoint_metadata
    assert meta["task"] == PEN_TASK and meta["dof_ids"] == list(range(23))
    assert meta["dof_names"][0] == "pro_sup" and meta["play_steps"] == 300
    assert meta["held_out_transitions"] == 30 and meta["train_steps"] == 50
    assert meta["command"].startswith("jose pretrain myoHandPenTwirlRandom-v0 --play-steps 300")
    # the printed table matches the stored numbers, per transition and per target dim
    for label, key in (
        ("model, dropout off", "held_out_nll"),
        ("baseline: Gaussian of train targets", "baseline_nll"),
    ):
        per_transition, per_dim = _printed(text, label)
        assert per_transition == pytest.approx(meta[key], abs=1e-3)
        assert per_dim == pytest.approx(meta[key] / 23, abs=1e-3)
    spectrum = np.array(meta["spectrum"])
    assert spectrum.shape == (23,) and spectrum[0] == pytest.approx(1.0)
    assert (np.diff(spectrum) <= 1e-9).all() and (spectrum[15:] < 1e-3).all()  # rank 15
    printed = [
        float(v)
        for line in text.splitlines()
        if line.startswith("  s/s1")
        for v in line.split()[1:]
    ]
    np.testing.assert_allclose(printed, spectrum, atol=5e-4)


def test_pretrain_is_deterministic(pen_run, tmp_path, capsys):
    _, _, first = pen_run
    out = tmp_path / "again.pt"
    assert main(["pretrain", PEN_TASK, *TINY, "--seed", "3", "--out", str(out)]) == 0
    capsys.readouterr()
    a, b = load_dynamics(first), load_dynamics(out)
    assert a.checkpoint_metadata["held_out_nll"] == b.checkpoint_metadata["held_out_nll"]
    for key, value in a.state_dict().items():
        torch.testing.assert_close(value, b.state_dict()[key], rtol=0, atol=0)


def test_unknown_task_lists_close_matches(capsys):
    assert main(["pretrain", "myoHandPenTwirl-v0"]) == 2
    err = capsys.readouterr().err
    assert "unknown task 'myoHandPenTwirl-v0'" in err
    assert "myoHandPenTwirlRandom-v0" in err and "myoHandPenTwirlFixed-v0" in err


def test_unknown_task_without_close_match(capsys):
    assert main(["pretrain", "zzzz-qqqq-v9"]) == 2
    assert "registered ids is close" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--play-steps", "-5"], "--play-steps: must be a positive integer"),
        (["--train-steps", "0"], "--train-steps: must be a positive integer"),
        (["--lr=-1e-3"], "--lr: must be a positive number"),
        (["--lr", "0"], "--lr: must be a positive number"),
        (["--held-out", "1.5"], "--held-out: must lie in (0, 1)"),
        (["--dropout", "1"], "--dropout: must lie in [0, 1)"),
        (["--hidden", "64,x"], "comma-separated layer widths"),
        (["--noise", "brown"], "invalid choice"),
        (["--play-steps", "5"], "leaves no transition"),
        (["--rank", "40"], "--rank 40 exceeds min(DoFs=23, actuators=39) = 23"),
    ],
)
def test_bad_arguments_exit_2_with_a_clear_message(extra, message, capsys):
    assert main(["pretrain", PEN_TASK, *extra]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv",
    [
        ["pretrain", "MuscleFinger"],
        ["train", "MuscleFinger", "--algo", "sac"],
        ["eval", "runs/none"],
        ["video", "MuscleFinger"],
        ["check", "MuscleFinger", "--pretrained"],
        ["analyze", "contact", "MuscleFinger"],
    ],
    ids=lambda argv: argv[0],
)
def test_more_threads_than_cores_exit_2_before_torch_sees_them(argv, capsys):
    """``torch.set_num_threads(100000)`` segfaulted the process; every verb refuses it."""
    assert main([*argv, "--threads", "100000"]) == 2
    assert "--threads: must be at most" in capsys.readouterr().err


def test_non_muscle_and_non_mujoco_envs(capsys):
    assert main(["pretrain", "InvertedPendulum-v5", "--play-steps", "20"]) == 2
    assert "--actuators all" in capsys.readouterr().err
    assert main(["pretrain", "CartPole-v1", "--play-steps", "20"]) == 2
    assert "no MuJoCo model and data" in capsys.readouterr().err


def test_help_exits_0(capsys):
    assert main(["pretrain", "--help"]) == 0
    assert "1e-5" in capsys.readouterr().out  # the help explains the learning-rate default
    assert main([]) == 2


def test_baseline_nll_matches_scipy():
    rng = np.random.default_rng(0)
    train = rng.normal([1.0, -2.0, 0.0], [0.5, 2.0, 1.0], size=(400, 3))
    held = rng.normal(size=(50, 3))
    mean, std = train.mean(axis=0), train.std(axis=0)
    expected = -stats.norm.logpdf(held, mean, std).sum(axis=1).mean()
    assert baseline_nll(train, held) == pytest.approx(expected, rel=1e-12)


def test_whitened_spectrum_matches_numpy_svd():
    torch.manual_seed(0)
    model = ControlAffineDynamics(5, 4, 6, rank=None, hidden_sizes=(16,), dropout=(0.3,))
    states = torch.randn(7, 5)
    params = model(states, stochastic=False)
    g = (params.input_matrix / params.noise_std[..., None]).detach().double().numpy()
    values = np.linalg.svd(g, compute_uv=False)
    expected = (values / values[:, :1]).mean(axis=0)
    np.testing.assert_allclose(whitened_spectrum(model, states, batch_size=3), expected, rtol=1e-4)


def test_default_learning_rate_learns_quickly(tmp_path, capsys):
    """Default network and lr: a short run on PenTwirl already clearly beats the baseline."""
    out = tmp_path / "pen.pt"
    args = ["pretrain", PEN_TASK, "--play-steps", "2000", "--train-steps", "400"]
    assert main([*args, "--no-progress", "--out", str(out)]) == 0
    capsys.readouterr()
    meta = load_dynamics(out).checkpoint_metadata
    assert meta["held_out_nll"] < meta["baseline_nll"] - 5.0
    assert meta["held_out_nll_mc_dropout"] < meta["baseline_nll"] - 5.0


def test_motor_driven_body_full_rank(tmp_path, capsys):
    out = tmp_path / "pendulum.pt"
    args = ["pretrain", "InvertedPendulum-v5", "--actuators", "all", "--rank", "full"]
    args += ["--play-steps", "300", "--train-steps", "20", "--hidden", "32"]
    assert main([*args, "--no-progress", "--out", str(out)]) == 0
    assert "1 actuators (all) -> 1 DoFs" in capsys.readouterr().out
    model = load_dynamics(out, state_dim=4, target_dim=1, action_dim=1)
    assert model.rank is None and model.hidden_sizes == (32,)
    assert math.isfinite(model.checkpoint_metadata["held_out_nll"])


def test_branched_full_rank_pretrain_serves_a_top_k_latent_env(tmp_path, capsys):
    out = tmp_path / "pen_full.pt"
    args = ["pretrain", PEN_TASK, *TINY, "--rank", "full", "--branches", "4", "--out", str(out)]
    assert main(args) == 0
    assert "300 transitions (pink noise, 4 per state" in capsys.readouterr().out
    model = load_dynamics(out, state_dim=97, target_dim=23, action_dim=39)
    meta = model.checkpoint_metadata
    assert model.rank is None and meta["play_branches"] == 4
    assert meta["held_out_transitions"] % 4 == 0  # whole states held out
    env = gym.make("JoSE-PenTwirl-v0", dynamics=str(out), learn=False, thompson="off")
    assert env.action_space.shape == (15,)  # the id's rank: the top-15 row space of G(s)
    env.reset(seed=0)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert np.isfinite(info["jose"]["muscle_action"]).all() and info["jose"]["fallbacks"] == 0


# --------------------------------------------------------------------------- the parser


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["train", "MuscleFinger", "--stpes", "3000"],
            "jose train: error: unrecognized argument '--stpes' (did you mean '--steps'?)",
        ),
        (  # a prefix is no longer taken for the whole name
            ["train", "MuscleFinger", "--step", "3000"],
            "jose train: error: unrecognized argument '--step' (did you mean '--steps'?)",
        ),
        (
            ["train", "MuscleFinger", "--checkpoint-frq=500"],
            "unrecognized argument '--checkpoint-frq' (did you mean '--checkpoint-freq'?)",
        ),
        (
            ["eval", "RUN", "--episods", "3"],
            "jose eval: error: unrecognized argument '--episods' (did you mean '--episodes'?)",
        ),
        (
            ["plot", "RUN", "--titel", "x"],
            "jose plot: error: unrecognized argument '--titel' (did you mean '--title'?)",
        ),
        (
            ["pretrain", PEN_TASK, "--trian-steps", "5"],
            "jose pretrain: error: unrecognized argument '--trian-steps' (did you mean "
            "'--train-steps'?)",
        ),
        (
            ["play", "MuscleFinger", "--out", "p.npz", "--stpes", "5"],
            "jose play: error: unrecognized argument '--stpes' (did you mean '--steps'?)",
        ),
        (["trian", "MuscleFinger"], "jose: error: argument COMMAND: invalid choice: 'trian' "),
        (["trian", "MuscleFinger"], "(did you mean 'train'?)"),
        (
            ["train", "MuscleFinger", "--algo", "sacc"],
            "jose train: error: argument --algo: invalid choice: 'sacc' (did you mean 'sac'?)",
        ),
        (["analyze", "contakt", "PenTwirl"], "invalid choice: 'contakt' (did you mean 'contact'?)"),
        (
            ["train", "MuscleFinger", "--stpes=3", "--sed", "1"],
            "unrecognized arguments '--stpes' (did you mean '--steps'?), '--sed' (did you mean "
            "'--seed'?)",
        ),
        (
            ["train", "MuscleFinger", "surplus"],
            "jose train: error: unrecognized argument 'surplus' (this command takes no more "
            "values)",
        ),
        (  # the typo, not the required --out it left missing
            ["video", "MuscleFinger", "--outt", "x.gif"],
            "jose video: error: unrecognized argument '--outt' (did you mean '--out'?)",
        ),
        (
            ["analyze", "contact", "PenTwirl", "--ot", "x", "--stpes", "5"],
            "jose analyze contact: error: unrecognized arguments '--ot' (did you mean '--out'?)",
        ),
        (  # still reported when nothing is misspelt
            ["video", "MuscleFinger"],
            "jose video: error: the following arguments are required: --out",
        ),
    ],
)
def test_a_misspelt_option_verb_or_choice_names_the_nearest_and_exits_2(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert "Traceback" not in err


def test_every_verb_parser_takes_whole_option_names_only():
    from jose_gym.cli import build_parser
    from jose_gym.cli._common import JoseArgumentParser

    parser = build_parser()
    verbs = parser._subparsers._group_actions[0].choices
    assert {"play", "pretrain", "train", "eval", "plot", "analyze"} <= set(verbs)
    for name, verb in verbs.items():
        assert isinstance(verb, JoseArgumentParser) and not verb.allow_abbrev, name
    assert not parser.allow_abbrev
