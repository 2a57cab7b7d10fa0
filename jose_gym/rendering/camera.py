"""Where a video's camera looks, and the view each task starts from.

:data:`~jose_gym.rendering.DEFAULT_CAMERAS` holds, per task, the camera a video starts from (a
:class:`~jose_gym.rendering.CameraView`), chosen by looking at rendered frames so that it shows
the hand and what it handles. MyoSuite's scenes have named cameras, but its default free camera
frames the room from afar, its ``front_view``/``side_view`` the table, and its ``hand_*``
cameras look along the arm or straight down from 0.5 m, where PenTwirl's 7.5 cm marker sphere
(site ``eps_ball``) hides the palm. Each default is a free camera aimed, at every episode's
reset, at the mean position of a few bodies (palm ``thirdmc``, the object, the target), from
above the fingertips (the MyoHand lies palm up along -y):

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
:func:`~jose_gym.rendering.parse_camera` reads ``jose video --camera``; a
:class:`~jose_gym.rendering.FrameRenderer` opens the view.

Example:
    >>> default_camera("JoSE-MuscleFinger-v0").distance
    0.2
    >>> parse_camera("free", default_camera("JoSE-PenTwirl-v0")).hide_site_groups
    (1,)
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

__all__ = ["DEFAULT_CAMERAS", "CameraView", "default_camera", "parse_camera"]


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
