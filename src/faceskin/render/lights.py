"""Light sources of the renderer: point lights, disk (area) lights, environment maps.

Every emitter is reduced to samples of one of two kinds, which is all the
shading code knows about:

* :class:`PointSamples` — positions (mm) with radiant intensity ``I`` (RGB);
  irradiance at a point ``x`` with normal ``n``:  ``E = I cos(theta) / d^2``.
* :class:`DirectionalSamples` — directions (unit, towards the light) with the
  irradiance ``E_perp`` they deliver to a surface facing them; at a surface
  ``E = E_perp cos(theta)``.

A dome LED with a radius (``Light.radius``) is a disk light facing the head
centre; :func:`disk_samples` splits it into stratified points (soft shadows).
An environment map (lat-long, RGB radiance) is split by the median-cut
algorithm (Debevec 2005) into regions of equal power, each becoming one
directional sample at its power centroid.

Environment map convention: row 0 is the zenith (+y), the last row the nadir;
column ``c`` of a ``W``-wide map has azimuth ``phi = 2 pi (c + 0.5) / W``
measured from +z towards +x, i.e. direction
``(sin(theta) sin(phi), cos(theta), sin(theta) cos(phi))``; the map's centre
column (``phi = pi``) is therefore the -z direction, behind the face.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from faceskin.errors import InputError
from faceskin.model.calibration import Light
from faceskin.model.color import REC709_LUMINANCE


@dataclass(eq=False)
class PointSamples:
    """Point emitters: ``positions`` (S, 3) mm, ``intensity`` (S, 3) RGB radiant intensity."""

    positions: np.ndarray
    intensity: np.ndarray


@dataclass(eq=False)
class DirectionalSamples:
    """Distant emitters: ``directions`` (S, 3) unit, towards the light; ``irradiance`` (S, 3) at normal incidence."""

    directions: np.ndarray
    irradiance: np.ndarray


def point_samples(lights: list[Light] | Light) -> PointSamples:
    """The dome's LEDs as ideal point emitters (their radius ignored)."""
    lights = [lights] if isinstance(lights, Light) else list(lights)
    if not lights:
        raise InputError("no lights given")
    return PointSamples(np.stack([l.position for l in lights]), np.stack([l.intensity for l in lights]))


def disk_samples(light: Light, n: int = 16, *, facing: np.ndarray | None = None) -> PointSamples:
    """Split a disk light of radius ``light.radius`` into ``n`` stratified point samples.

    The disk faces ``facing`` (default: the origin, i.e. the head centre). Each
    sample carries ``I / n``; a Lambertian disk's intensity falls off with the
    cosine towards the receiver, which at dome distances (1 m vs. a 15 mm disk)
    is < 0.1 % across the face and is neglected.

    Parameters
    ----------
    light : Light
    n : int
        Number of samples on a golden-angle (Vogel) spiral: equal area per sample, deterministic.
    """
    if light.radius <= 0.0 or n <= 1:
        return point_samples(light)
    facing = np.zeros(3) if facing is None else np.asarray(facing, dtype=np.float64)
    axis = facing - light.position
    axis /= np.linalg.norm(axis)
    t1 = np.cross(axis, [0.0, 1.0, 0.0] if abs(axis[1]) < 0.9 else [1.0, 0.0, 0.0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(axis, t1)
    k = np.arange(n) + 0.5
    r = light.radius * np.sqrt(k / n)
    phi = k * np.pi * (3.0 - np.sqrt(5.0))
    pos = light.position + r[:, None] * (np.cos(phi)[:, None] * t1 + np.sin(phi)[:, None] * t2)
    return PointSamples(pos, np.broadcast_to(light.intensity / n, (n, 3)).copy())


def envmap_directions(height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Directions (H, W, 3) of the texel centres of a lat-long map and their solid angles (H, W) in sr."""
    theta = (np.arange(height) + 0.5) / height * np.pi
    phi = (np.arange(width) + 0.5) / width * 2.0 * np.pi
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    d = np.stack(np.broadcast_arrays(st * np.sin(phi)[None], ct, st * np.cos(phi)[None]), axis=-1)
    d_omega = (2.0 * np.pi / width) * (np.cos(np.arange(height) / height * np.pi) - np.cos((np.arange(height) + 1) / height * np.pi))
    return d, np.broadcast_to(d_omega[:, None], (height, width)).copy()


def environment_samples(envmap: np.ndarray, n: int = 64) -> DirectionalSamples:
    """Median-cut an environment map into ``n`` directional samples of about equal power.

    Parameters
    ----------
    envmap : (H, W, 3) array_like
        Lat-long radiance map (module docstring for the orientation).
    n : int
        Number of samples; a power of two gives regions of exactly equal power splits.

    Returns
    -------
    DirectionalSamples
        The irradiance of each sample is the sum of ``L dω`` over its region, so
        the total over samples equals the map's integral ``∫ L dω`` (tested).

    References
    ----------
    .. [1] P. Debevec, "A Median Cut Algorithm for Light Probe Sampling", SIGGRAPH 2005 poster.
    """
    env = np.asarray(envmap, dtype=np.float64)
    if env.ndim != 3 or env.shape[2] != 3 or env.shape[0] < 2 or env.shape[1] < 2:
        raise InputError(f"environment map must be (H, W, 3) lat-long, got {env.shape}")
    if not np.all(np.isfinite(env)) or np.any(env < 0):
        raise InputError("environment map has negative, NaN or Inf radiance")
    h, w, _ = env.shape
    dirs, d_omega = envmap_directions(h, w)
    power = env * d_omega[..., None]  # L dω per texel, RGB
    lum = power @ np.array(REC709_LUMINANCE)
    regions = [(0, h, 0, w)]
    while len(regions) < n:
        # split the region of largest power first (ties: larger area)
        regions.sort(key=lambda r: -lum[r[0]:r[1], r[2]:r[3]].sum())
        for idx, (r0, r1, c0, c1) in enumerate(regions):
            if (r1 - r0) > 1 or (c1 - c0) > 1:
                break
        else:
            break
        r0, r1, c0, c1 = regions.pop(idx)
        mid_theta = np.sin((r0 + r1) / 2.0 / h * np.pi)
        height_len = (r1 - r0) / h * np.pi
        width_len = (c1 - c0) / w * 2.0 * np.pi * max(mid_theta, 1e-3)
        block = lum[r0:r1, c0:c1]
        if (width_len >= height_len and c1 - c0 > 1) or r1 - r0 == 1:
            cum = np.cumsum(block.sum(axis=0))
            cut = c0 + 1 + int(np.clip(np.searchsorted(cum, cum[-1] / 2.0), 0, c1 - c0 - 2))
            regions += [(r0, r1, c0, cut), (r0, r1, cut, c1)]
        else:
            cum = np.cumsum(block.sum(axis=1))
            cut = r0 + 1 + int(np.clip(np.searchsorted(cum, cum[-1] / 2.0), 0, r1 - r0 - 2))
            regions += [(r0, cut, c0, c1), (cut, r1, c0, c1)]
    out_d, out_e = [], []
    for r0, r1, c0, c1 in regions:
        p = power[r0:r1, c0:c1].reshape(-1, 3)
        wgt = lum[r0:r1, c0:c1].reshape(-1)
        d = dirs[r0:r1, c0:c1].reshape(-1, 3)
        if wgt.sum() <= 0:
            continue
        c = (d * wgt[:, None]).sum(axis=0)
        c /= np.linalg.norm(c)
        out_d.append(c)
        out_e.append(p.sum(axis=0))
    if not out_d:
        raise InputError("environment map is black")
    return DirectionalSamples(np.array(out_d), np.array(out_e))
