"""faceskin.rig: the virtual dome's layout and rig checks.

* :mod:`~faceskin.rig.dome` -- geodesic LED layout, camera placement, :func:`make_dome`.
* :mod:`~faceskin.rig.validate` -- :func:`check_rig` (typed errors for bad rigs and scenes).

The calibration types themselves (Camera, Light, Rig) live in
:mod:`faceskin.model.calibration`.
"""

from faceskin.rig.dome import (
    DEFAULT_LED_RADIUS_MM,
    dome_cameras,
    geodesic_lights,
    geodesic_sphere,
    look_at,
    make_dome,
)
from faceskin.rig.validate import check_rig

__all__ = [
    "DEFAULT_LED_RADIUS_MM",
    "check_rig",
    "dome_cameras",
    "geodesic_lights",
    "geodesic_sphere",
    "look_at",
    "make_dome",
]
