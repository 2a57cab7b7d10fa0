"""RGB frames of an env's MuJoCo scene from one camera, offscreen.

:class:`~jose_gym.rendering.FrameRenderer` finds the env's model and data with
:func:`~jose_gym.body.mujoco_access.find_mujoco` (through any wrappers), opens the view a
:class:`~jose_gym.rendering.CameraView` describes (by default the task's,
:func:`~jose_gym.rendering.default_camera`; a view without look-at bodies takes the
env's own ``default_camera_config``) and draws into an OpenGL context of
:mod:`jose_gym.rendering.gl`. It changes visual settings only (the offscreen buffer's size,
the headlight), never the physics.

Example:
    >>> import gymnasium as gym, jose_gym
    >>> env = gym.make("JoSE-MuscleFinger-Muscles-v0")
    >>> _ = env.reset(seed=0)
    >>> with FrameRenderer(env, width=32, height=24, camera=CameraView()) as renderer:
    ...     renderer.render().dtype
    dtype('uint8')
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import mujoco
import numpy as np

from jose_gym.body.mujoco_access import find_mujoco
from jose_gym.rendering.camera import CameraView, default_camera
from jose_gym.rendering.gl import RenderingError, gl_backend, open_gl_context, rendering_advice

__all__ = ["FrameRenderer"]


class FrameRenderer:
    """RGB frames of an env's MuJoCo scene from one camera, rendered offscreen.

    The model's offscreen buffer is enlarged to ``width x height`` where it is smaller, and
    its headlight set where the view says so (visual settings: the physics is untouched).

    Args:
        env: A Gymnasium env (any wrappers) over a MuJoCo model
            (:func:`~jose_gym.body.mujoco_access.find_mujoco`).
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
        self._context = open_gl_context(self.width, self.height)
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
                raise RenderingError(rendering_advice(gl_backend(), error)) from error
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
