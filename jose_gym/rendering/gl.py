"""The OpenGL context a renderer draws into, offscreen, and what to do when there is none.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` once, when it is first imported, and
``import jose_gym`` imports it, so setting the variable later changes nothing in MuJoCo.
:func:`open_gl_context` therefore opens the context itself: with the backend ``MUJOCO_GL`` names
(``egl``, ``osmesa``, ``glfw``; :func:`~jose_gym.rendering.gl_backend`), and with EGL when it is
unset, as ``MUJOCO_GL=egl`` would (falling back to GLFW only where ``DISPLAY`` is set). It never
sets the variable; MuJoCo's EGL module sets ``PYOPENGL_PLATFORM=egl`` if that is unset. A
context that cannot be opened raises :class:`~jose_gym.rendering.RenderingError` with what to
install or set (:func:`rendering_advice`). On a machine without a GPU EGL renders in software
(Mesa's llvmpipe): about 0.15 s for a 320 x 240 MyoHand frame on two cores, so shadows and
reflections, three times dearer, are off unless asked for.

Example:
    >>> advice = rendering_advice("osmesa", ImportError("no libOSMesa"))
    >>> "ImportError: no libOSMesa" in advice and "MUJOCO_GL=egl" in advice
    True
"""

from __future__ import annotations

import importlib
import os
import warnings
from typing import Any

__all__ = ["RenderingError", "gl_backend", "open_gl_context", "rendering_advice"]


class RenderingError(RuntimeError):
    """No OpenGL context for offscreen rendering; the message says what to install or set."""


_DISABLED = ("disable", "disabled", "off", "false", "0")


def gl_backend() -> str:
    """The OpenGL backend a :class:`~jose_gym.rendering.FrameRenderer` opens: ``MUJOCO_GL``'s
    value, else ``egl``.

    Example:
        >>> import os
        >>> gl_backend() == (os.environ.get("MUJOCO_GL", "").strip().lower() or "egl")
        True
    """
    return os.environ.get("MUJOCO_GL", "").strip().lower() or "egl"


def rendering_advice(backend: str, error: BaseException) -> str:
    """The message of a :class:`~jose_gym.rendering.RenderingError`: the cause, and the fix.

    Args:
        backend: The backend that failed (:func:`~jose_gym.rendering.gl_backend`).
        error: What opening it raised; its type and text (on one line) name the cause.

    Example:
        >>> rendering_advice("egl", RuntimeError("no display")).split(":")[0]
        'cannot open a headless OpenGL context with EGL (RuntimeError'
    """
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


def open_gl_context(width: int, height: int) -> Any:
    """An OpenGL context for offscreen rendering, with the backend of
    :func:`~jose_gym.rendering.gl_backend`.

    Where ``MUJOCO_GL`` is unset and EGL fails, GLFW is tried if ``DISPLAY`` is set.

    Args:
        width: Width in pixels of the context's default framebuffer.
        height: Its height.

    Returns:
        MuJoCo's ``GLContext`` of the backend (``make_current()``, ``free()``).

    Raises:
        RenderingError: ``MUJOCO_GL`` turns rendering off, or no context could
            be opened (:func:`rendering_advice` says what to install or set).
    """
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
        raise RenderingError(rendering_advice(backend, error)) from error
