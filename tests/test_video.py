"""``jose video`` and :mod:`jose_gym.rendering`: frames, overlay, runs, bad inputs."""

from __future__ import annotations

import contextlib
import importlib
import io
import re

import gymnasium as gym
import imageio.v2 as imageio_v2
import imageio.v3 as imageio
import numpy as np
import pytest

from jose_gym import rendering
from jose_gym.analysis import video as old_video
from jose_gym.cli import main
from jose_gym.experiments.factory import resolve_task
from jose_gym.rendering import gl, overlay

pytestmark = pytest.mark.usefixtures("one_torch_thread")

resolve_task("MuscleFinger")  # imports MyoSuite: its notices on stderr now, not in a verb's
with contextlib.suppress(ImportError):  # and Gymnasium-Robotics, which an unknown task imports
    importlib.import_module("gymnasium_robotics")

SMALL = ["--width", "64", "--height", "48", "--no-progress"]


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


def test_gif_and_mp4_of_random_latents_decode_to_their_frames_and_size(tmp_path):
    gif, mp4 = tmp_path / "finger.gif", tmp_path / "deeper" / "finger.mp4"
    code, out, err = run_cli(
        "video", "JoSE-MuscleFinger-v0", "--episodes", "2", "--steps", "4", "--overlay",
        "--out", str(gif), *SMALL,
    )  # fmt: skip
    assert code == 0, err
    frames = imageio.imread(gif, index=None)
    assert frames.shape[:3] == (2 * (4 + 1), 48, 64)  # per episode: the reset frame, 4 steps
    assert "random latents (seed 0)" in out and "10 frames, 64x48 at 30 fps" in out
    assert "JoSE-MuscleFinger-v0, shipped manifold, random latents" in out  # the default

    code, out, err = run_cli(
        "video", "JoSE-MuscleFinger-v0", "--steps", "5", "--fps", "12", "--from-scratch",
        "--out", str(mp4), *SMALL,
    )  # fmt: skip
    assert code == 0, err
    assert "JoSE-MuscleFinger-v0, manifold learning online, random latents" in out
    frames = np.stack(imageio_v2.mimread(mp4, memtest=False))
    assert frames.shape == (5 + 1, 48, 64, 3)
    assert frames.std() > 1  # a picture, not a blank frame
    assert [p.name for p in mp4.parent.iterdir()] == ["finger.mp4"]  # no temporary file left


def test_the_overlay_changes_its_region_and_only_there():
    env = gym.make("JoSE-MuscleFinger-Muscles-v0")
    env.reset(seed=0)
    with rendering.FrameRenderer(env, width=96, height=72) as renderer:
        frame = renderer.render()
        again = renderer.render()
    assert np.array_equal(frame, again)  # rendering the same state twice gives the same frame
    frame[:] = np.maximum(frame, 40)  # no black: the panel's darkening shows everywhere in it
    drawn = rendering.draw_overlay(
        frame, [0.9, -0.4, 0.0], text=["EP 1/1  T 3/100", "SOLVED 0.50"], flag=True
    )
    x0, y0, x1, y1 = rendering.overlay_box(96, 72, 3)
    changed = np.any(drawn != frame, axis=2)
    assert changed[y0:y1, x0:x1].all()
    changed[y0:y1, x0:x1] = False
    assert not changed.any()
    assert (drawn[y0:y1, x0:x1] == overlay._GREEN).all(axis=2).any()  # the solved flag
    assert (drawn[y0:y1, x0:x1] == overlay._POSITIVE).all(axis=2).any()  # a bar up
    assert (drawn[y0:y1, x0:x1] == overlay._NEGATIVE).all(axis=2).any()  # a bar down


@pytest.fixture(scope="module")
def sac_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("runs") / "sac"
    code, _, err = run_cli(
        "train", "MuscleFinger", "--algo", "sac", "--steps", "150", "--learning-starts", "100",
        "--batch-size", "16", "--hidden", "16", "--eval-freq", "150", "--eval-episodes", "1",
        "--checkpoint-freq", "150", "--no-progress", "--out", str(run_dir),
    )  # fmt: skip
    assert code == 0, err
    return run_dir


def test_a_run_directory_renders_the_episodes_jose_eval_runs(sac_run, tmp_path):
    out = tmp_path / "run.gif"
    code, printed, err = run_cli(
        "video", str(sac_run), "--out", str(out), "--width", "32", "--height", "24",
        "--no-progress",
    )  # fmt: skip
    assert code == 0, err
    assert "sac on JoSE-MuscleFinger-Muscles-v0 (seed 0) after 150 steps" in printed
    assert imageio.imread(out, index=None).shape[1:3] == (24, 32)
    returned = re.search(r"return (-?[\d.]+)$", printed, re.M).group(1)
    code, evaluated, _ = run_cli("eval", str(sac_run), "--episodes", "1")
    assert code == 0 and f"return {returned} ±" in evaluated  # the same episode as jose eval


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["runs/no_such_run"], "is not a run directory"),
        (["NoSuchTask"], "NoSuchTask"),
        (["MuscleFinger", "--out", "{tmp}/a_file/x.gif"], "cannot write --out"),
        (["MuscleFinger", "--out", "{tmp}/x.avi"], "must end in .mp4 or .gif"),
        (["MuscleFinger", "--out", "{tmp}/x.mp4", "--width", "63"], "even --width"),
        (["JoSE-MuscleFinger-Muscles-v0", "--camera", "top"], "has no camera 'top'"),
        (["JoSE-MuscleFinger-Muscles-v0", "--camera", "1,2"], "AZIMUTH,ELEVATION,DISTANCE"),
        (["JoSE-MuscleFinger-Muscles-v0", "--pretrained"], "needs a latent task"),
        (["JoSE-AdroitPen-v0", "--pretrained"], "no pretrained manifold ships"),
        (["JoSE-MuscleFinger-Muscles-v0", "--from-scratch"], "needs a latent task"),
    ],
    ids=["bad-path", "unknown-task", "unwritable", "suffix", "odd-mp4", "camera", "angles",
         "pretrained-raw", "pretrained-none", "from-scratch-raw"],
)  # fmt: skip
def test_bad_inputs_are_one_line_usage_errors(tmp_path, argv, message):
    (tmp_path / "a_file").write_text("not a folder")
    argv = [arg.replace("{tmp}", str(tmp_path)) for arg in argv]
    if "--out" not in argv:
        argv += ["--out", str(tmp_path / "x.gif")]
    code, _, err = run_cli("video", *argv, "--no-progress")
    assert code == 2
    assert err.startswith("jose video: error: ") and err.count("\n") == 1, err
    assert message in err
    assert not list(tmp_path.glob("*.gif")) and not list(tmp_path.glob("*.mp4"))


def test_no_opengl_context_says_to_set_mujoco_gl_egl(tmp_path, monkeypatch):
    def no_egl(backend, width, height):
        raise RuntimeError("Cannot initialize a headless EGL display.")

    monkeypatch.setattr(gl, "_open_context", no_egl)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    out = tmp_path / "x.gif"
    code, _, err = run_cli("video", "JoSE-MuscleFinger-Muscles-v0", "--out", str(out), *SMALL)
    assert code == 2 and err.count("\n") == 1, err
    assert "EGL" in err and "MUJOCO_GL=egl" in err and not out.exists()


def test_cameras_come_from_one_table_and_parse():
    pen = rendering.DEFAULT_CAMERAS["PenTwirl"]
    assert rendering.default_camera("JoSE-PenTwirl-v0") is pen
    assert rendering.default_camera("myoHandPenTwirlRandom-v0") is pen
    assert rendering.default_camera("JoSE-ReorientOOD-Muscles-v0").lookat[0] == "thirdmc_r"
    base = rendering.default_camera("JoSE-MuscleFinger-v0")
    angled = rendering.parse_camera("45,-30,0.3", base)
    assert (angled.azimuth, angled.elevation, angled.distance, angled.lookat) == (
        45.0, -30.0, 0.3, base.lookat,
    )  # fmt: skip
    assert rendering.parse_camera("default", base) is base
    assert rendering.parse_camera("free", base).lookat == ()


def test_the_old_module_path_re_exports_every_public_name():
    assert old_video.__all__ == rendering.__all__
    moved = [n for n in rendering.__all__ if getattr(old_video, n) is not getattr(rendering, n)]
    assert not moved, f"jose_gym.analysis.video lost {moved}"
