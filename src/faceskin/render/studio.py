"""Lighting set-ups for pictures: a photographer's three-light studio and HDR environments.

The dome's LEDs light one point at a time, for measurement; a portrait is lit
the way a photographer lights one (e.g. Hunter, Biver & Fuqua, *Light:
Science and Magic*, the "three-point" portrait set-up):

* a **key** light, large and soft, above and to one side of the camera (45 deg
  round, 30-35 deg up): the face's shape, and the oily highlight of the
  forehead and nose, which faces it half-way to the camera;
* a **fill**, on the camera's other side near eye height, about a quarter of
  the key's irradiance: it opens the key's shadows without a second shadow;
* a **rim** (kicker), behind the head on the key's opposite side: a bright
  edge along the cheek and jaw that separates the face from the background,
  seen through the skin's grazing reflection and forward scattering.

Each is a disk light (``Light.radius``: soft shadows, the renderer's
``disk_samples``); intensities are given as the irradiance at the head
centre (``I = E d^2``).

Environments (:func:`read_environment`, :data:`ENVIRONMENTS`): lat-long HDR
radiance maps, median-cut into directional samples by the renderer
(:func:`faceskin.render.lights.environment_samples`); two CC0 maps of Poly
Haven ship with faceskin (``render/data``, their licence there): an indoor
studio of softboxes and a sunlit courtyard.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from faceskin.errors import FileFormatError, InputError
from faceskin.model.calibration import Light

__all__ = ["ENVIRONMENTS", "environment_path", "read_environment", "studio_lights"]

_DATA = Path(__file__).resolve().parent / "data"
ENVIRONMENTS = {"studio": _DATA / "studio.exr", "courtyard": _DATA / "courtyard.exr"}
"""The environment maps that ship with faceskin (CC0, Poly Haven; ``render/data/LICENSE-environments.txt``)."""

NEGATIVE_TOLERANCE = 1e-2
"""Negative radiance a lossy EXR (DWA, B44) may hold from its compression's ringing, relative to the map's
mean, that :func:`read_environment` clamps to 0; anything more negative is refused as a broken map."""


def environment_path(name: str | os.PathLike) -> Path:
    """A shipped environment's file by name (``"studio"``, ``"courtyard"``), or ``name`` itself as a path."""
    if isinstance(name, str) and name in ENVIRONMENTS:
        return ENVIRONMENTS[name]
    return Path(name)


def read_environment(name: str | os.PathLike, *, rotate_deg: float = 0.0) -> np.ndarray:
    """An (H, W, 3) float64 lat-long radiance map read from an EXR (a shipped name or a path).

    ``rotate_deg`` turns the environment about the vertical (+y) axis (a
    whole number of columns: the map's azimuth ``phi`` grows by it). Small
    negative values from lossy compression (at most :data:`NEGATIVE_TOLERANCE`
    of the map's mean) are clamped to 0; NaN, Inf or larger negative values
    are a :class:`~faceskin.errors.FileFormatError` naming the file.
    """
    from faceskin.io.exr import read_rgb

    path = environment_path(name)
    env = read_rgb(path).astype(np.float64)
    if env.ndim != 3 or env.shape[0] < 2 or env.shape[1] != 2 * env.shape[0]:
        raise FileFormatError(path, f"an environment map must be a lat-long image twice as wide as high, "
                              f"got {env.shape[1]} x {env.shape[0]}")
    if not np.isfinite(env).all():
        raise FileFormatError(path, "the environment map holds NaN or Inf radiance")
    mean = float(env.mean())
    if not mean > 0:
        raise FileFormatError(path, f"the environment map is black (mean radiance {mean})")
    if env.min() < -NEGATIVE_TOLERANCE * mean:
        raise FileFormatError(path, f"the environment map holds negative radiance ({env.min():.3g}, mean "
                              f"{mean:.3g}): not compression ringing")
    env = np.maximum(env, 0.0)
    rot = float(rotate_deg)
    if not np.isfinite(rot):
        raise InputError(f"rotate_deg must be finite, got {rotate_deg!r}")
    shift = int(round(rot / 360.0 * env.shape[1]))
    return np.roll(env, shift, axis=1) if shift % env.shape[1] else env


def _at(direction_deg: tuple[float, float], distance: float) -> np.ndarray:
    """A point ``distance`` mm from the head centre, ``azimuth`` deg round from +z towards +x, ``elevation`` up."""
    az, el = np.radians(direction_deg[0]), np.radians(direction_deg[1])
    return distance * np.array([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)])


def studio_lights(*, key: float = 1.0, fill: float = 0.25, rim: float = 1.2, distance: float = 900.0,
                  radius: float = 120.0, camera_side: float = 1.0) -> list[Light]:
    """The three-light portrait set-up of the module docstring, around a head at the origin facing +z.

    ``key``, ``fill``, ``rim``: irradiance at the head centre of each (facing it); ``distance`` (mm) of
    every light from the head centre; ``radius`` (mm) of the key's and fill's disks (a 24 cm softbox at
    0.9 m; the rim is a smaller strip, half of it); ``camera_side`` +1 puts the key at the subject's right
    (the viewer's left), -1 mirrors the set-up.
    """
    for name, v in (("key", key), ("fill", fill), ("rim", rim)):
        if not (np.isfinite(v) and v >= 0):
            raise InputError(f"the {name} light's irradiance must be finite and >= 0, got {v!r}")
    if not (np.isfinite(distance) and distance > 0 and np.isfinite(radius) and 0 <= radius < distance):
        raise InputError(f"need 0 <= radius < distance, got radius {radius!r}, distance {distance!r}")
    s = 1.0 if camera_side >= 0 else -1.0
    d2 = float(distance) ** 2
    setup = (("key", (-45.0 * s, 32.0), key, radius), ("fill", (50.0 * s, 5.0), fill, radius),
             ("rim", (140.0 * s, 25.0), rim, 0.5 * radius))
    return [Light(position=_at(direction, distance), intensity=np.full(3, e * d2), radius=r, name=name)
            for name, direction, e, r in setup]
