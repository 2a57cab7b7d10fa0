"""Render episodes of a MuJoCo env to MP4 or GIF, headless, with an optional overlay.

:class:`FrameRenderer` draws RGB frames of any env whose MuJoCo model and data
:func:`~jose_gym.body.mujoco_access.find_mujoco` finds, from one camera, offscreen.
:func:`record_video` runs whole episodes with a :class:`Policy` (seeded random latents,
:func:`random_policy`, or a trained agent's deterministic policy, :func:`agent_policy`) and
writes every frame, the reset frame of each episode included, to ``.mp4`` (H.264, through
imageio-ffmpeg) or ``.gif`` (Pillow: one palette, no dithering), chosen by the file's
suffix. ``jose video`` (:mod:`jose_gym.cli.video`) runs it from the shell.

Headless rendering. MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` once, when it is first
imported, and ``import jose_gym`` imports it, so setting the variable later changes nothing in
MuJoCo. The renderer therefore opens its OpenGL context itself: with the backend
``MUJOCO_GL`` names (``egl``, ``osmesa``, ``glfw``), and with EGL when it is unset, as
``MUJOCO_GL=egl`` would (falling back to GLFW only where ``DISPLAY`` is set). It never sets
the variable; MuJoCo's EGL module sets ``PYOPENGL_PLATFORM=egl`` if that is unset. A context
that cannot be opened raises :class:`RenderingError` with what to install or set. On a
machine without a GPU EGL renders in software (Mesa's llvmpipe): about 0.15 s for a
320 x 240 MyoHand frame on two cores, so shadows and reflections, three times dearer, are
off unless asked for.

Cameras. :data:`DEFAULT_CAMERAS` holds, per task, the camera a video starts from, chosen by
looking at rendered frames so that it shows the hand and what it handles. MyoSuite's scenes
have named cameras, but its default free camera frames the room from afar, its
``front_view``/``side_view`` the table, and its ``hand_*`` cameras look along the arm or
straight down from 0.5 m, where PenTwirl's 7.5 cm marker sphere (site ``eps_ball``) hides
the palm. Each default is a free camera aimed, at every episode's reset, at the mean
position of a few bodies (palm ``thirdmc``, the object, the target), from above the
fingertips (the MyoHand lies palm up along -y):

| task | looks at | distance, azimuth, elevation | why |
|---|---|---|---|
| PenTwirl | palm, pen, target pen | 0.35 m, 30°, -20° | low: from above, a table top hides it |
| Baoding | palm, both balls | 0.35 m, 70°, -40° | the balls lie on the palm |
| DieReorient | palm, die, target die | 0.45 m, 70°, -40° | the target die beside the hand |
| KeyTurn | palm, key | 0.35 m, 60°, -25° | the palm faces the key: lower |
| Reorient8 (family) | palm, object, target | 0.45 m, 90°, -45° | the target is 20 cm above |
| HandReach (Fixed) | palm, middle fingertip | 0.35 m, 70°, -35° | the fingertip targets |
| MuscleFinger | its three phalanges | 0.2 m, 90°, -10° | it moves in the x-z plane |
| AdroitPen | palm, pen, target pen | 0.6 m, -45°, -30° | from the thumb's side |
| AdroitDoor | palm, latch | 0.8 m, 45°, -30° | the handle faces the hand |
| AdroitHammer | palm, hammer, nail | 0.7 m, -45°, -30° | hammer and nail board |
| AdroitRelocate | palm, ball | 0.6 m, -45°, -35° | the ball on the table |

PenTwirl and the Reorient family hide site group 1 (the marker sphere, a success sphere);
the Reorient and HandReach scenes have no lights, so their views raise the headlight. (The
Adroit envs' own ``default_camera_config`` looks at the model's centre, under the table.)
Any other task starts from its env's own free-camera settings (Gymnasium's
``default_camera_config``), else MuJoCo's default free camera.

Example:
    >>> frame = draw_overlay(np.zeros((48, 64, 3), np.uint8), [0.5, -1.0, 0.0],
    ...                      text=["EP 1/1 T 0/9"], flag=True)
    >>> x0, y0, x1, y1 = overlay_box(64, 48, 3)
    >>> bool(frame[y0:y1, x0:x1].any()), bool(frame[y1:].any())
    (True, False)
    >>> default_camera("JoSE-MuscleFinger-v0").distance
    0.2
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import os
import tempfile
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import mujoco
import numpy as np

from jose_gym.body.mujoco_access import find_mujoco

__all__ = [
    "DEFAULT_CAMERAS",
    "DEFAULT_MAX_FPS",
    "GIF_MAX_FPS",
    "VIDEO_SUFFIXES",
    "CameraView",
    "FrameRenderer",
    "Policy",
    "RenderingError",
    "VideoSummary",
    "agent_policy",
    "default_camera",
    "default_fps",
    "draw_overlay",
    "gl_backend",
    "overlay_box",
    "parse_camera",
    "random_policy",
    "record_video",
    "video_format",
]

VIDEO_SUFFIXES: Mapping[str, str] = MappingProxyType({".mp4": "mp4", ".gif": "gif"})
"""File suffix -> format written."""

GIF_MAX_FPS = 50
"""Frame rate above which browsers slow a GIF down (frame delays under 20 ms play as 100 ms)."""

DEFAULT_MAX_FPS = 30
"""Highest default frame rate: an env that steps faster plays in slow motion (PenTwirl's
50 steps of 10 ms last 1.7 s, not 0.5 s)."""


class RenderingError(RuntimeError):
    """No OpenGL context for offscreen rendering; the message says what to install or set."""


@dataclass(frozen=True)
class CameraView:
    """Where a video's camera is: a camera of the model, or a free camera aimed at bodies.

    Attributes:
        camera: Name of a camera in the model; then only ``hide_site_groups`` and
            ``headlight`` of the other fields apply.
        lookat: Bodies whose mean position the free camera looks at, taken at each episode's
            reset (``()``: the env's default camera settings, else the model's centre).
        distance: Metres from the camera to the look-at point (``None``: the default's).
        azimuth: Degrees about the vertical axis (``None``: the default's).
        elevation: Degrees above (positive) or below the horizontal (``None``: the default's).
        hide_site_groups: Site groups not drawn (MuJoCo draws groups 0 to 2).
        headlight: ``(ambient, diffuse)`` intensity of the headlight (a visual setting of the
            model, set when the renderer opens it), for scenes without lights of their own;
            ``None`` keeps the model's.

    Example:
        >>> CameraView(lookat=("palm",), distance=0.3).azimuth is None
        True
    """

    camera: str | None = None
    lookat: tuple[str, ...] = ()
    distance: float | None = None
    azimuth: float | None = None
    elevation: float | None = None
    hide_site_groups: tuple[int, ...] = ()
    headlight: tuple[float, float] | None = None


_LIT = (0.4, 0.6)  # the headlight of the Reorient and HandReach scenes, which have no lights


def _myohand(
    *lookat: str,
    distance: float,
    azimuth: float = 70.0,
    elevation: float = -40.0,
    hide: tuple[int, ...] = (),
    headlight: tuple[float, float] | None = None,
) -> CameraView:
    return CameraView(None, lookat, distance, azimuth, elevation, hide, headlight)


_REORIENT_VIEW = _myohand(
    "thirdmc_r",
    "Object",
    "target",
    distance=0.45,
    azimuth=90.0,
    elevation=-45.0,
    hide=(1,),
    headlight=_LIT,
)

DEFAULT_CAMERAS: Mapping[str, CameraView] = MappingProxyType(
    {
        "PenTwirl": _myohand(
            "thirdmc", "Object", "target", distance=0.35, azimuth=30.0, elevation=-20.0, hide=(1,)
        ),
        "Baoding": _myohand("thirdmc", "ball1", "ball2", distance=0.35),
        "DieReorient": _myohand("thirdmc", "Object", "target", distance=0.45),
        "KeyTurn": _myohand("thirdmc", "key", distance=0.35, azimuth=60.0, elevation=-25.0),
        "Reorient8": _REORIENT_VIEW,  # and the rest of the family: one body
        "HandReach": _myohand(
            "thirdmc_r", "distph3_r", distance=0.35, elevation=-35.0, headlight=_LIT
        ),
        "MuscleFinger": CameraView(None, ("proximal", "middle", "distal"), 0.2, 90.0, -10.0),
        "AdroitPen": CameraView(None, ("palm", "Object", "target"), 0.6, -45.0, -30.0),
        "AdroitDoor": CameraView(None, ("palm", "latch"), 0.8, 45.0, -30.0),
        "AdroitHammer": CameraView(None, ("palm", "Object", "nail"), 0.7, -45.0, -30.0),
        "AdroitRelocate": CameraView(None, ("palm", "Object"), 0.6, -45.0, -35.0),
    }
)
"""Task name -> the camera a video of it starts from (module docs: the table says why); a
task on the same body as a listed one (its shipped manifold's: the Reorient family,
HandReachFixed) takes that one's view."""


def default_camera(env_id: str) -> CameraView:
    """The camera a video of ``env_id`` starts from (:data:`DEFAULT_CAMERAS`).

    Args:
        env_id: A JoSE task's raw or latent id, or the MyoSuite id it is built on.

    Returns:
        The view of the task, else of the first task on its body
        (:func:`~jose_gym.envs.registration.same_body_ids`) that has one; ``CameraView()``
        (the env's own free camera) for any other id.

    Example:
        >>> default_camera("JoSE-PenTwirl-v0").lookat
        ('thirdmc', 'Object', 'target')
        >>> default_camera("JoSE-ReorientOOD-v0") == default_camera("JoSE-Reorient8-v0")
        True
        >>> default_camera("CartPole-v1") == CameraView()
        True
    """
    from jose_gym.envs.registration import same_body_ids

    for candidate in same_body_ids(env_id):
        name = candidate.removeprefix("JoSE-").removesuffix("-Muscles-v0")
        if candidate.startswith("JoSE-") and name in DEFAULT_CAMERAS:
            return DEFAULT_CAMERAS[name]
    return CameraView()


def parse_camera(text: str, base: CameraView) -> CameraView:
    """A ``--camera`` value: ``default``, ``free``, ``AZIMUTH,ELEVATION,DISTANCE`` or a name.

    Args:
        text: ``"default"`` (``base``), ``"free"`` (the env's own free camera),
            ``"AZ,EL,DIST"`` (``base``'s look-at point from these angles in degrees and this
            distance in metres) or the name of a camera in the model.
        base: The task's default view (:func:`default_camera`).

    Raises:
        ValueError: A malformed ``AZ,EL,DIST`` (a model camera's name is checked when the
            renderer opens the model).

    Example:
        >>> parse_camera("30,-20,0.5", CameraView(lookat=("palm",))).azimuth
        30.0
        >>> parse_camera("hand_top", CameraView()).camera
        'hand_top'
    """
    if text == "default":
        return base
    if text == "free":
        return CameraView(hide_site_groups=base.hide_site_groups, headlight=base.headlight)
    if "," in text:
        parts = text.split(",")
        try:
            azimuth, elevation, distance = (float(part) for part in parts)
        except ValueError:
            raise ValueError(
                f"expected AZIMUTH,ELEVATION,DISTANCE (degrees, degrees, metres), got {text!r}"
            ) from None
        if not (distance > 0 and math.isfinite(azimuth) and math.isfinite(elevation)):
            raise ValueError(f"expected finite angles and a positive distance, got {text!r}")
        return dataclasses.replace(
            base, camera=None, azimuth=azimuth, elevation=elevation, distance=distance
        )
    return CameraView(camera=text, hide_site_groups=base.hide_site_groups, headlight=base.headlight)


# ---------------------------------------------------------------------------------------------
# OpenGL context

_DISABLED = ("disable", "disabled", "off", "false", "0")


def gl_backend() -> str:
    """The OpenGL backend a :class:`FrameRenderer` opens: ``MUJOCO_GL``'s value, else ``egl``.

    Example:
        >>> import os
        >>> gl_backend() == (os.environ.get("MUJOCO_GL", "").strip().lower() or "egl")
        True
    """
    return os.environ.get("MUJOCO_GL", "").strip().lower() or "egl"


def _advice(backend: str, error: BaseException) -> str:
    cause = " ".join(f"{type(error).__name__}: {error}".split())
    if backend == "osmesa":
        return (
            f"cannot open an OSMesa OpenGL context ({cause}): install OSMesa (e.g. apt-get "
            "install libosmesa6), or set MUJOCO_GL=egl for headless rendering with EGL"
        )
    if backend == "egl":
        return (
            f"cannot open a headless OpenGL context with EGL ({cause}): install EGL (e.g. "
            "apt-get install libegl1) and set MUJOCO_GL=egl, or set MUJOCO_GL=osmesa for "
            "software rendering"
        )
    return (
        f"cannot open an OpenGL context with MUJOCO_GL={backend} ({cause}): without a display, "
        "set MUJOCO_GL=egl for headless rendering (or MUJOCO_GL=osmesa)"
    )


def _open_context(backend: str, width: int, height: int) -> Any:
    module = {"egl": "mujoco.egl", "osmesa": "mujoco.osmesa"}.get(backend, "mujoco.glfw")
    return importlib.import_module(module).GLContext(width, height)


def _gl_context(width: int, height: int) -> Any:
    """An OpenGL context for offscreen rendering (module docs: which backend)."""
    backend = gl_backend()
    if backend in _DISABLED:
        raise RenderingError(
            f"MUJOCO_GL={backend} turns MuJoCo's rendering off; set MUJOCO_GL=egl for headless "
            "rendering"
        )
    try:
        with warnings.catch_warnings():  # GLFW warns, then fails later: the error says it all
            warnings.simplefilter("ignore")
            return _open_context(backend, width, height)
    except Exception as error:  # ImportError, RuntimeError, GLFW's and PyOpenGL's own errors
        if "MUJOCO_GL" not in os.environ and os.environ.get("DISPLAY"):
            try:
                return _open_context("glfw", width, height)
            except Exception:  # the EGL error is the one to report
                pass
        raise RenderingError(_advice(backend, error)) from error


# ---------------------------------------------------------------------------------------------
# Frames


class FrameRenderer:
    """RGB frames of an env's MuJoCo scene from one camera, rendered offscreen.

    The model's offscreen buffer is enlarged to ``width x height`` where it is smaller, and
    its headlight set where the view says so (visual settings: the physics is untouched).

    Args:
        env: A Gymnasium env (any wrappers) over a MuJoCo model (:func:`find_mujoco`).
        width: Frame width in pixels.
        height: Frame height in pixels.
        camera: A :class:`CameraView`, a model camera's name, or ``None`` (the env's
            :func:`default_camera`).
        shadows: Draw shadows and reflections (MuJoCo's default look; three times slower
            where EGL renders in software).

    Raises:
        ValueError: A bad size, a camera the model lacks, or a look-at body it lacks (both
            listed).
        RenderingError: No OpenGL context could be opened (:func:`gl_backend`).

    Example:
        >>> import gymnasium as gym, jose_gym
        >>> env = gym.make("JoSE-MuscleFinger-Muscles-v0")
        >>> _ = env.reset(seed=0)
        >>> with FrameRenderer(env, width=64, height=48) as renderer:
        ...     renderer.render().shape
        (48, 64, 3)
    """

    def __init__(
        self,
        env: Any,
        *,
        width: int = 480,
        height: int = 360,
        camera: CameraView | str | None = None,
        shadows: bool = False,
    ) -> None:
        if width < 1 or height < 1:
            raise ValueError(f"frame size must be positive, got {width}x{height}")
        if isinstance(camera, str):
            camera = CameraView(camera=camera)
        elif camera is None:
            spec = getattr(env, "spec", None)
            camera = default_camera(spec.id) if spec is not None else CameraView()
        self.model, self.data = find_mujoco(env)
        self.width, self.height, self.view, self.shadows = int(width), int(height), camera, shadows
        self._env_camera = _env_camera_config(env)
        self._lookat_ids = self._body_ids(camera.lookat)
        self._camera = self._make_camera(camera)
        self._option = mujoco.MjvOption()
        for group in camera.hide_site_groups:
            self._option.sitegroup[group] = 0
        self._perturb = mujoco.MjvPerturb()
        if camera.headlight is not None:
            self.model.vis.headlight.ambient[:] = camera.headlight[0]
            self.model.vis.headlight.diffuse[:] = camera.headlight[1]
        visual = self.model.vis.global_
        visual.offwidth = max(int(visual.offwidth), self.width)
        visual.offheight = max(int(visual.offheight), self.height)
        self._context = _gl_context(self.width, self.height)
        self._mjr: Any = None
        try:
            try:  # GLFW without a display "opens" a context: MuJoCo finds no OpenGL here
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    self._context.make_current()
                self._scene = mujoco.MjvScene(self.model, maxgeom=10000)
                self._mjr = mujoco.MjrContext(self.model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
                mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._mjr)
            except Exception as error:
                raise RenderingError(_advice(gl_backend(), error)) from error
            if self._mjr.offWidth < self.width or self._mjr.offHeight < self.height:
                raise ValueError(
                    f"frame size {self.width}x{self.height} exceeds the OpenGL offscreen "
                    f"buffer {self._mjr.offWidth}x{self._mjr.offHeight}"
                )
        except BaseException:
            self.close()
            raise
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self.aim()

    def _body_ids(self, names: Sequence[str]) -> list[int]:
        ids = [mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name) for name in names]
        missing = [name for name, i in zip(names, ids, strict=True) if i < 0]
        if missing:
            bodies = [self.model.body(i).name for i in range(self.model.nbody)]
            raise ValueError(f"the model has no body {missing}; its bodies: {bodies}")
        return ids

    def _make_camera(self, view: CameraView) -> mujoco.MjvCamera:
        camera = mujoco.MjvCamera()
        if view.camera is not None:
            index = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, view.camera)
            if index < 0:
                names = [self.model.camera(i).name for i in range(self.model.ncam)]
                listing = ", ".join(names) if names else "none"
                raise ValueError(
                    f"the model has no camera {view.camera!r} (its cameras: {listing}; or "
                    "default, free, AZIMUTH,ELEVATION,DISTANCE)"
                )
            camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
            camera.fixedcamid = index
            return camera
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        mujoco.mjv_defaultFreeCamera(self.model, camera)
        if not view.lookat:  # the env's own settings (Gymnasium's default_camera_config)
            for key, value in self._env_camera.items():
                if key == "lookat":
                    camera.lookat[:] = np.asarray(value, dtype=np.float64)
                elif key in ("distance", "azimuth", "elevation"):
                    setattr(camera, key, float(value))
        for key in ("distance", "azimuth", "elevation"):
            value = getattr(view, key)
            if value is not None:
                setattr(camera, key, float(value))
        return camera

    def aim(self) -> None:
        """Point the free camera at its look-at bodies where they are now (call after reset)."""
        if self._lookat_ids and self.view.camera is None:
            self._camera.lookat[:] = self.data.xpos[self._lookat_ids].mean(axis=0)

    def render(self) -> np.ndarray:
        """The current frame, ``(height, width, 3)`` ``uint8``."""
        if self._mjr is None:
            raise RuntimeError("render called after close")
        self._context.make_current()
        mujoco.mjv_updateScene(
            self.model,
            self.data,
            self._option,
            self._perturb,
            self._camera,
            mujoco.mjtCatBit.mjCAT_ALL.value,
            self._scene,
        )
        if not self.shadows:
            self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        mujoco.mjr_render(self._rect, self._scene, self._mjr)
        frame = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(frame, None, self._rect, self._mjr)
        return np.ascontiguousarray(frame[::-1])

    def close(self) -> None:
        """Free the OpenGL resources (idempotent)."""
        context = getattr(self, "_context", None)
        if context is None:
            return
        if self._mjr is not None:
            context.make_current()
            self._mjr.free()
            self._mjr = None
        context.free()
        self._context = None

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _env_camera_config(env: Any) -> dict[str, Any]:
    """Gymnasium ``MujocoEnv``'s ``default_camera_config`` (e.g. the Adroit hand's), or ``{}``."""
    renderer = getattr(getattr(env, "unwrapped", env), "mujoco_renderer", None)
    config = getattr(renderer, "default_cam_config", None)
    return dict(config) if isinstance(config, Mapping) else {}


# ---------------------------------------------------------------------------------------------
# Overlay: a bitmap font of 3 x 5 pixels, a bar chart of the latent, a status flag

_GLYPHS: Mapping[str, str] = MappingProxyType(
    {
        "0": "111101101101111", "1": "010110010010111", "2": "110001010100111",
        "3": "111001111001111", "4": "101101111001001", "5": "111100111001111",
        "6": "111100111101111", "7": "111001001010010", "8": "111101111101111",
        "9": "111101111001111", "A": "010101111101101", "B": "110101110101110",
        "C": "011100100100011", "D": "110101101101110", "E": "111100110100111",
        "F": "111100110100100", "G": "011100101101011", "H": "101101111101101",
        "I": "111010010010111", "J": "001001001101010", "K": "101101110101101",
        "L": "100100100100111", "M": "101111111101101", "N": "110101101101101",
        "O": "010101101101010", "P": "110101110100100", "Q": "010101101110011",
        "R": "110101110101101", "S": "011100010001110", "T": "111010010010010",
        "U": "101101101101111", "V": "101101101101010", "W": "101101111111101",
        "X": "101101010101101", "Y": "101101010010010", "Z": "111001010100111",
        ".": "000000000000010", "/": "001001010100100", ":": "000010000010000",
        "-": "000000111000000", "+": "000010111010000", "=": "000111000111000",
        "%": "101001010100101", "(": "010100100100010", ")": "010001001001010",
        ",": "000000000010100", " ": "000000000000000",
    }
)  # fmt: skip
_TEXT_CHARS = 20  # the panel is as wide as this many characters (or the bars)
_TEXT_LINES = 3
_WHITE = np.array([235, 235, 235], np.uint8)
_GREY = np.array([110, 110, 110], np.uint8)
_GREEN = np.array([60, 210, 90], np.uint8)
_POSITIVE = np.array([255, 165, 50], np.uint8)
_NEGATIVE = np.array([70, 160, 255], np.uint8)


@dataclass(frozen=True)
class _Layout:
    """Where the overlay's parts go: panel coordinates, the panel at ``box`` in the frame."""

    scale: int  # pixels per font pixel
    size: tuple[int, int]  # the whole panel's (height, width), before clipping to the frame
    box: tuple[int, int, int, int]  # x0, y0, x1, y1 in the frame, clipped
    pad: int
    line: int  # line pitch
    slot: int  # horizontal pitch of the bars
    bars_top: int
    bars_height: int


def _layout(width: int, height: int, k: int) -> _Layout:
    scale = max(1, round(min(width, height) / 180))
    pad, line = 2 * scale, 7 * scale
    text_width = _TEXT_CHARS * 4 * scale - scale
    slot = max(1, min(6 * scale, text_width // max(k, 1)))
    bars_top, bars_height = pad + _TEXT_LINES * line, 16 * scale
    size = (bars_top + bars_height + pad, max(text_width, slot * k) + 2 * pad)
    margin = scale if min(width, height) >= 64 else 0
    box = (margin, margin, min(width, margin + size[1]), min(height, margin + size[0]))
    return _Layout(scale, size, box, pad, line, slot, bars_top, bars_height)


def overlay_box(width: int, height: int, k: int) -> tuple[int, int, int, int]:
    """The region ``(x0, y0, x1, y1)`` (exclusive ends) that :func:`draw_overlay` changes.

    Args:
        width: Frame width.
        height: Frame height.
        k: Number of values in the bar chart.

    Example:
        >>> overlay_box(480, 360, 15)
        (2, 2, 168, 84)
    """
    return _layout(width, height, k).box


def _draw_text(canvas: np.ndarray, x: int, y: int, text: str, scale: int) -> int:
    """Draw ``text`` (upper-cased; unknown characters blank) at ``(x, y)``; returns the end x."""
    for char in text.upper():
        bits = _GLYPHS.get(char, _GLYPHS[" "])
        for index, bit in enumerate(bits):
            if bit == "1":
                top, left = y + (index // 3) * scale, x + (index % 3) * scale
                canvas[top : top + scale, left : left + scale] = _WHITE
        x += 4 * scale
    return x


def draw_overlay(
    frame: np.ndarray,
    values: Sequence[float] | np.ndarray,
    *,
    text: Sequence[str] = (),
    limit: float = 1.0,
    flag: bool | None = None,
) -> np.ndarray:
    """Draw a panel in the frame's top-left corner: text lines, a flag and a bar chart.

    The panel darkens the frame under it; each value is a bar up (orange, positive) or down
    (blue, negative) from a grey zero line, full height at ``limit`` (clipped beyond). Only
    :func:`overlay_box` changes.

    Args:
        frame: RGB frame ``(H, W, 3)`` ``uint8``; not modified.
        values: The ``k`` values of the bar chart (e.g. the latent action).
        text: Up to three lines (a 3 x 5 pixel font: digits, letters shown upper case,
            ``./:-+=%(),`` and spaces).
        limit: Value of a full bar.
        flag: A square after the second line: green when true, grey when false, none when
            ``None`` (e.g. whether this step solves the task).

    Returns:
        A new frame.

    Example:
        >>> out = draw_overlay(np.full((60, 80, 3), 200, np.uint8), [1.0, -0.5])
        >>> int(out[0, 0, 0]), int(out[59, 79, 0])
        (70, 200)
    """
    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 frame, got {frame.shape} {frame.dtype}")
    if not limit > 0:
        raise ValueError(f"limit must be positive, got {limit}")
    values = np.nan_to_num(np.asarray(values, dtype=np.float64).ravel(), nan=0.0)
    layout = _layout(frame.shape[1], frame.shape[0], values.size)
    x0, y0, x1, y1 = layout.box
    s, pad = layout.scale, layout.pad
    canvas = np.zeros((*layout.size, 3), np.uint8)
    under = frame[y0:y1, x0:x1].astype(np.uint16)
    canvas[: y1 - y0, : x1 - x0] = (under * 35 // 100).astype(np.uint8)
    flag_left = pad
    for index, line in enumerate(list(text)[:_TEXT_LINES]):
        end = _draw_text(canvas, pad, pad + index * layout.line, line, s)
        if index == 1:
            flag_left = end + s
    if flag is not None:
        top = pad + layout.line
        canvas[top : top + 5 * s, flag_left : flag_left + 5 * s] = _GREEN if flag else _GREY
    half = layout.bars_height // 2
    middle = layout.bars_top + half
    canvas[middle, pad : pad + layout.slot * values.size] = _GREY
    bar = max(1, layout.slot - max(1, layout.slot // 4)) if layout.slot > 1 else 1
    for index, value in enumerate(np.clip(values / limit, -1.0, 1.0)):
        size, left = round(float(abs(value)) * half), pad + index * layout.slot
        if value > 0:
            canvas[middle - size : middle, left : left + bar] = _POSITIVE
        elif value < 0:
            canvas[middle + 1 : middle + 1 + size, left : left + bar] = _NEGATIVE
    out = frame.copy()
    out[y0:y1, x0:x1] = canvas[: y1 - y0, : x1 - x0]
    return out


# ---------------------------------------------------------------------------------------------
# Policies


@dataclass(frozen=True)
class Policy:
    """What acts in a video: ``act(obs) -> (action, shown)``, and how to show ``shown``.

    Attributes:
        act: Maps the env's observation to the action it steps with and the values the
            overlay's bar chart shows (the latent action).
        size: Number of shown values (the reset frame, before any action, shows zeros).
        label: The shown values' name in the overlay (``"latent z"``, ``"action"``).
        limit: Value of a full bar.
    """

    act: Callable[[Any], tuple[np.ndarray, np.ndarray]]
    size: int
    label: str = "latent z"
    limit: float = 1.0


def _action_limit(space: Any) -> float:
    low, high = getattr(space, "low", None), getattr(space, "high", None)
    if low is None or high is None:
        return 1.0
    bound = float(np.max(np.abs(np.concatenate([np.ravel(low), np.ravel(high)]))))
    return bound if math.isfinite(bound) and bound > 0 else 1.0


def _flat_size(space: Any) -> int:
    shape = getattr(space, "shape", None) or ()
    return int(np.prod(shape)) if shape else 1


def random_policy(env: Any, seed: int | None = None, *, label: str = "latent z") -> Policy:
    """Uniform random actions from the env's action space, seeded: random latents on a
    latent env (``label`` names them in the overlay).

    Example:
        >>> import gymnasium as gym, jose_gym
        >>> policy = random_policy(gym.make("JoSE-MuscleFinger-Muscles-v0"), seed=0, label="action")
        >>> action, shown = policy.act(None)
        >>> action.shape, policy.size, policy.label, policy.limit
        ((7,), 7, 'action', 1.0)
    """
    space = env.action_space
    space.seed(seed)

    def act(obs: Any) -> tuple[np.ndarray, np.ndarray]:
        action = np.asarray(space.sample())
        return action, action

    return Policy(act, _flat_size(space), label, _action_limit(space))


def agent_policy(agent: Any, normalize: Any | None = None, *, label: str | None = None) -> Policy:
    """A Stable-Baselines3 agent's deterministic policy (as ``jose eval`` runs it).

    A manifold agent (JoSEPi) shows its latent mean ``z`` (a full bar is 3: the latent is
    Gaussian, unbounded); any other agent shows the action it sends (on a latent env, that
    is the latent).

    Args:
        agent: The agent (:func:`jose_gym.experiments.run.load_trained`).
        normalize: The run's ``VecNormalize``, whose fixed statistics normalise the raw
            env's observations as the agent saw them; ``None`` for none.
        label: The shown values' name (default ``"latent z"`` for a manifold agent, else
            ``"action"``).
    """
    import torch

    actor = getattr(agent, "actor", None)
    latent = hasattr(actor, "latent_distribution")

    def act(obs: Any) -> tuple[np.ndarray, np.ndarray]:
        seen = normalize.normalize_obs(obs) if normalize is not None else obs
        action, _ = agent.predict(seen, deterministic=True)
        if not latent:
            return action, action
        with torch.no_grad():
            tensor, _ = agent.policy.obs_to_tensor(seen)
            mean, _ = actor.latent_distribution(tensor)
        return action, mean.reshape(-1).cpu().numpy()

    if latent:
        return Policy(act, int(actor.latent_dim), label or "latent z", 3.0)
    space = agent.action_space
    return Policy(act, _flat_size(space), label or "action", _action_limit(space))


# ---------------------------------------------------------------------------------------------
# Writing


def video_format(path: str | os.PathLike[str]) -> str:
    """``"mp4"`` or ``"gif"``, from the suffix (case-insensitive).

    Raises:
        ValueError: Another suffix.

    Example:
        >>> video_format("runs/pen.GIF")
        'gif'
    """
    suffix = Path(path).suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"{Path(path)} must end in .mp4 or .gif (the format), not {suffix!r}")
    return VIDEO_SUFFIXES[suffix]


def default_fps(env: Any) -> float:
    """The env's real-time frame rate (one frame per step, ``1 / dt``), at most
    :data:`DEFAULT_MAX_FPS` (slow motion beyond); that where the env has no ``dt``.

    Example:
        >>> import gymnasium as gym, jose_gym
        >>> default_fps(gym.make("JoSE-MuscleFinger-Muscles-v0"))  # dt = 20 ms: 50 fps
        30.0
    """
    dt = getattr(getattr(env, "unwrapped", env), "dt", None)
    fps = 1.0 / float(dt) if isinstance(dt, int | float) and dt > 0 else float(DEFAULT_MAX_FPS)
    return min(fps, float(DEFAULT_MAX_FPS))


class _GifFrames:
    """GIF frames on one palette, the first frame's colours and the overlay's, without
    dithering: a static camera's background keeps its palette indices from frame to frame,
    so each frame stores only what changed (a third of the size of per-frame dithered
    palettes for a MyoHand video)."""

    def __init__(self, path: Path, fps: float) -> None:
        self.path = path
        self.duration = max(10, round(1000.0 / fps / 10) * 10)  # GIF delays are centiseconds
        self.images: list[Any] = []
        self.palette: Any = None

    def append_data(self, frame: np.ndarray) -> None:
        from PIL import Image

        if self.palette is None:  # the first frame's 251 colours, then the overlay's 5
            overlay = [_WHITE, _GREY, _GREEN, _POSITIVE, _NEGATIVE]
            first = Image.fromarray(np.ascontiguousarray(frame), "RGB")
            palette = first.quantize(colors=256 - len(overlay), dither=Image.Dither.NONE)
            entries = palette.getpalette()[: 3 * (256 - len(overlay))]
            entries += [0] * (3 * (256 - len(overlay)) - len(entries))
            palette.putpalette(entries + [int(c) for colour in overlay for c in colour])
            self.palette = palette
        image = Image.fromarray(np.ascontiguousarray(frame), "RGB")
        self.images.append(image.quantize(palette=self.palette, dither=Image.Dither.NONE))

    def close(self) -> None:
        if self.images:
            first, *rest = self.images
            first.save(
                self.path, format="GIF", save_all=True, append_images=rest,
                duration=self.duration, loop=0,
            )  # fmt: skip


class _VideoWriter:
    """Frames into a temporary file beside ``path``, renamed over it when closed cleanly."""

    def __init__(self, path: Path, fps: float) -> None:
        self.fmt = video_format(path)
        self.path = path
        handle, temporary = tempfile.mkstemp(
            dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix.lower()
        )
        os.close(handle)
        self.temporary = Path(temporary)
        self.frames = 0
        try:
            if self.fmt == "mp4":
                import imageio.v2 as imageio

                self._writer = imageio.get_writer(
                    self.temporary,
                    format="FFMPEG",
                    mode="I",
                    fps=fps,
                    codec="libx264",
                    pixelformat="yuv420p",
                    macro_block_size=1,
                    quality=8,
                    ffmpeg_log_level="error",
                )
            else:
                self._writer = _GifFrames(self.temporary, fps)
        except BaseException:
            self.temporary.unlink(missing_ok=True)
            raise

    def append(self, frame: np.ndarray) -> None:
        self._writer.append_data(frame)
        self.frames += 1

    def close(self, keep: bool) -> None:
        try:
            self._writer.close()
            if keep:
                os.chmod(self.temporary, 0o644)
                os.replace(self.temporary, self.path)
        finally:
            self.temporary.unlink(missing_ok=True)


@dataclass(frozen=True)
class VideoSummary:
    """What :func:`record_video` wrote.

    Attributes:
        path: The video file.
        frames: Frames written (per episode: the reset frame and one per step).
        width: Frame width.
        height: Frame height.
        fps: Frame rate.
        returns: Each episode's return.
        solved: Each episode's fraction solved (solved steps / episode length, the paper's
            metric; the length is the env's maximum, or ``max_steps`` where smaller).
    """

    path: Path
    frames: int
    width: int
    height: int
    fps: float
    returns: tuple[float, ...]
    solved: tuple[float, ...]


def _horizon(env: Any, max_steps: int | None) -> int:
    spec_steps = getattr(getattr(env, "spec", None), "max_episode_steps", None)
    steps = [n for n in (spec_steps, max_steps) if n is not None]
    if not steps:
        raise ValueError("the env has no episode length (spec.max_episode_steps): give max_steps")
    return int(min(steps))


def _check(fmt: str, episodes: int, max_steps: int | None, width: int, height: int) -> None:
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    if max_steps is not None and max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    if fmt == "mp4" and (width % 2 or height % 2):
        raise ValueError(
            f"an MP4 (H.264, yuv420p) needs an even width and height, got {width}x{height}"
        )


def record_video(
    env: Any,
    policy: Policy,
    path: str | os.PathLike[str],
    *,
    episodes: int = 1,
    seed: int | None = 0,
    max_steps: int | None = None,
    fps: float | None = None,
    width: int = 480,
    height: int = 360,
    camera: CameraView | str | None = None,
    overlay: bool = False,
    shadows: bool = False,
    progress: bool = False,
) -> VideoSummary:
    """Run episodes with ``policy`` and write their frames to an MP4 or GIF.

    The first episode is reset with ``seed``, the later ones without: the env's own sequence,
    seeded as a whole (:class:`~jose_gym.experiments.episodes.ReplayableEpisodes` seeds each
    from ``(seed, index)``, as ``jose eval`` does). The file appears only when every frame
    is written (a temporary file beside it is renamed over it). A GIF keeps one frame of a
    run of identical frames (Pillow merges them and adds up their durations).

    Args:
        env: A Gymnasium env over a MuJoCo model; ``info["solved"]`` is counted where present.
        policy: What acts (:func:`random_policy`, :func:`agent_policy`).
        path: Output file, ``.mp4`` or ``.gif`` (:func:`video_format`); its folder must exist.
        episodes: Number of episodes.
        seed: Seed of the first reset.
        max_steps: Steps per episode at most (default: the env's episode length).
        fps: Frame rate (default :func:`default_fps`).
        width: Frame width; even for MP4 (H.264 in yuv420p).
        height: Frame height; even for MP4.
        camera: :class:`FrameRenderer`'s ``camera`` (default: :func:`default_camera`).
        overlay: Draw the shown values (the latent) as bars, the episode, the step, the
            running fraction solved (solved steps so far / episode length) and a flag that is
            green while the step solves the task (:func:`draw_overlay`).
        shadows: :class:`FrameRenderer`'s ``shadows``.
        progress: Show a tqdm progress bar of the frames.

    Returns:
        The summary.

    Raises:
        ValueError: A bad suffix, size, count or camera.
        RenderingError: No OpenGL context (:func:`gl_backend`).

    Example:
        >>> import tempfile, gymnasium as gym, jose_gym
        >>> env = gym.make("JoSE-MuscleFinger-Muscles-v0")
        >>> out = Path(tempfile.mkdtemp()) / "finger.gif"
        >>> summary = record_video(env, random_policy(env, seed=0), out, max_steps=3,
        ...                        width=64, height=48, overlay=True)
        >>> summary.frames, out.is_file()
        (4, True)
    """
    from jose_gym.progress import progress_bar

    path = Path(path)
    fmt = video_format(path)
    _check(fmt, episodes, max_steps, width, height)
    fps = default_fps(env) if fps is None else float(fps)
    if not (fps > 0 and math.isfinite(fps)):
        raise ValueError(f"fps must be positive, got {fps}")
    horizon = _horizon(env, max_steps)
    returns: list[float] = []
    solved_fractions: list[float] = []
    with FrameRenderer(env, width=width, height=height, camera=camera, shadows=shadows) as view:
        writer = _VideoWriter(path, fps)
        bar = progress_bar(
            total=episodes * (horizon + 1), desc="video", unit="frame", disable=not progress
        )
        kept = False

        def emit(episode: int, step: int, solved: int, shown: np.ndarray, now: Any) -> None:
            frame = view.render()
            if overlay:
                text = [
                    f"EP {episode + 1}/{episodes}  T {step}/{horizon}",
                    f"SOLVED {solved / horizon:.2f}",
                    f"{policy.label} ({shown.size})",
                ]
                flag = None if now is None else bool(now)
                frame = draw_overlay(frame, shown, text=text, limit=policy.limit, flag=flag)
            writer.append(frame)
            bar.update()

        try:
            for episode in range(episodes):
                obs, info = env.reset(seed=seed if episode == 0 else None)
                view.aim()
                total, solved, step = 0.0, 0, 0
                emit(episode, step, solved, np.zeros(policy.size), info.get("solved"))
                while step < horizon:
                    action, shown = policy.act(obs)
                    obs, reward, terminated, truncated, info = env.step(action)
                    step += 1
                    total += float(reward)
                    solved += int(bool(info.get("solved", False)))
                    shown = np.asarray(shown, dtype=np.float64).ravel()
                    emit(episode, step, solved, shown, info.get("solved"))
                    if terminated or truncated:
                        break
                if step < horizon:  # ended early: fewer frames than the bar expected
                    bar.total -= horizon - step
                    bar.refresh()
                returns.append(total)
                solved_fractions.append(solved / horizon)
            kept = True
        finally:
            bar.close()
            writer.close(keep=kept)
    return VideoSummary(
        path, writer.frames, width, height, fps, tuple(returns), tuple(solved_fractions)
    )
