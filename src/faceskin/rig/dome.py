"""The virtual face-scanning dome: 150 LEDs on a geodesic dome and 16 cameras (PAPER.md §2).

The paper's dome (Weyrich et al. 2006, Figure 4) surrounds the front of the
seated subject: LEDs on a geodesic sphere over the front hemisphere and below
the chin, 16 cameras spread over the front. This module builds that layout in
the world frame of ARCHITECTURE.md (mm, +y up, the face looks towards +z,
head centre at the origin) as a :class:`~faceskin.model.calibration.Rig`.

Lights (:func:`geodesic_lights`)
    Vertices of a class-I geodesic sphere of frequency ``nu`` (the
    icosahedron's faces split into ``nu^2`` triangles, projected onto the
    sphere: ``10 nu^2 + 2`` vertices). A vertex of direction ``d`` is scored
    by ``s = d . a``, ``a`` the dome axis: +z tilted down by ``axis_tilt_deg``
    so that the part of the dome beyond the front hemisphere lies below the
    chin. ``nu`` is the smallest frequency with at least ``n`` vertices within
    ``max_angle_deg`` of ``a``; the ``n`` highest scores are kept (ties broken
    by vertex order, deterministic). Each LED is an isotropic point light
    aimed at the head centre, with radiant intensity ``I = E0 r^2`` so that
    its irradiance at the head centre (normal incidence) is ``E0`` (default 1),
    and a disk radius ``led_radius_mm`` (default 15 mm, ~0.9 degrees seen
    from the head at 1 m) used by the basis' disk filter.

Cameras (:func:`dome_cameras`)
    Rings at elevations ``elevations_deg`` (default 35, 0 and -30 degrees: one
    ring from below), cameras of a ring spread evenly in azimuth over
    ``[-max_azimuth_deg, max_azimuth_deg]`` (default 70). Each looks at the
    head centre with world +y up in the image (OpenCV: image y down), the
    principal point at the image centre, and a focal length making a face of
    ``face_height_mm`` fill ``fill`` of the image height at the camera's distance.
"""

from __future__ import annotations

import numpy as np

from faceskin.errors import InputError
from faceskin.model.calibration import Camera, Light, Rig

__all__ = ["dome_cameras", "geodesic_lights", "geodesic_sphere", "look_at", "make_dome"]

DEFAULT_LED_RADIUS_MM = 15.0
"""Radius of an LED's emitting disk (mm)."""


def geodesic_sphere(frequency: int) -> np.ndarray:
    """Unit vertices of a class-I geodesic sphere.

    Parameters
    ----------
    frequency : int
        Number of segments each icosahedron edge is divided into (>= 1).

    Returns
    -------
    (10 frequency^2 + 2, 3) float64 ndarray
        Unit vectors in a deterministic order (lexicographic after rounding).
    """
    nu = int(frequency)
    if nu < 1:
        raise InputError(f"frequency must be >= 1, got {frequency}")
    phi = 0.5 * (1.0 + np.sqrt(5.0))
    ico = np.array(
        [[-1, phi, 0], [1, phi, 0], [-1, -phi, 0], [1, -phi, 0], [0, -1, phi], [0, 1, phi],
         [0, -1, -phi], [0, 1, -phi], [phi, 0, -1], [phi, 0, 1], [-phi, 0, -1], [-phi, 0, 1]],
        dtype=np.float64,
    )  # fmt: skip
    faces = np.array(
        [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
         [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
         [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]]
    )  # fmt: skip
    i, j = np.meshgrid(np.arange(nu + 1), np.arange(nu + 1), indexing="ij")
    keep = (i + j) <= nu
    bi, bj = (i[keep] / nu)[:, None], (j[keep] / nu)[:, None]
    a, b, c = ico[faces[:, 0]], ico[faces[:, 1]], ico[faces[:, 2]]
    pts = a[:, None] + bi[None] * (b - a)[:, None] + bj[None] * (c - a)[:, None]
    pts = pts.reshape(-1, 3)
    pts /= np.linalg.norm(pts, axis=1, keepdims=True)
    _, first = np.unique(np.round(pts, 9), axis=0, return_index=True)
    out = pts[np.sort(first)]
    assert out.shape[0] == 10 * nu * nu + 2
    return out


def geodesic_lights(
    n: int = 150,
    radius_mm: float = 1000.0,
    *,
    irradiance: float = 1.0,
    color: tuple[float, float, float] = (1.0, 1.0, 1.0),
    led_radius_mm: float = DEFAULT_LED_RADIUS_MM,
    axis_tilt_deg: float = 15.0,
    max_angle_deg: float = 105.0,
    center: np.ndarray | None = None,
) -> list[Light]:
    """LEDs on the front of a geodesic dome (module docstring).

    Parameters
    ----------
    n : int, optional
        Number of lights (paper: 150).
    radius_mm : float, optional
        Dome radius (distance from the head centre), default 1000 mm.
    irradiance : float, optional
        Irradiance ``E0`` each light delivers at the head centre at normal
        incidence; intensity ``I = E0 * radius_mm^2 * color``. Default 1.
    color : (3,) float, optional
        Relative RGB of the LEDs, default white.
    led_radius_mm : float, optional
        Emitter disk radius, default 15 mm.
    axis_tilt_deg : float, optional
        Downward tilt of the dome axis from +z (towards -y), default 15.
    max_angle_deg : float, optional
        Largest angle from the axis a light may have, default 105 (the front
        hemisphere plus a band below the chin).
    center : (3,) array_like, optional
        Head centre, default the origin.

    Returns
    -------
    list of Light
        Named ``light000`` ... in decreasing order of front-ness.
    """
    n = int(n)
    radius = float(radius_mm)
    if n < 1:
        raise InputError(f"n must be >= 1, got {n}")
    if not (radius > 0 and np.isfinite(radius)):
        raise InputError(f"radius_mm must be positive, got {radius_mm}")
    if not 0.0 < max_angle_deg <= 180.0:
        raise InputError(f"max_angle_deg must lie in (0, 180], got {max_angle_deg}")
    if not (irradiance > 0 and np.isfinite(irradiance)):
        raise InputError(f"irradiance must be positive, got {irradiance}")
    rgb = np.asarray(color, dtype=np.float64).reshape(3)
    if not (np.isfinite(rgb).all() and (rgb >= 0).all()):
        raise InputError(f"color must be three non-negative numbers, got {color}")
    c = np.zeros(3) if center is None else np.asarray(center, dtype=np.float64).reshape(3)
    tilt = np.radians(axis_tilt_deg)
    axis = np.array([0.0, -np.sin(tilt), np.cos(tilt)])
    cos_max = np.cos(np.radians(max_angle_deg))
    for nu in range(1, 200):
        d = geodesic_sphere(nu)
        score = np.round(d @ axis, 12)  # rounding: ties broken by vertex order on every platform
        if np.count_nonzero(score >= cos_max - 1e-12) >= n:
            break
    else:  # pragma: no cover - n would have to exceed ~10^5
        raise InputError(f"cannot place {n} lights within {max_angle_deg} degrees of the dome axis")
    order = np.lexsort((np.arange(d.shape[0]), -score))[:n]
    intensity = float(irradiance) * radius**2 * rgb
    return [
        Light(position=c + radius * d[k], intensity=intensity, radius=float(led_radius_mm), name=f"light{i:03d}")
        for i, k in enumerate(order)
    ]


def look_at(center: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 1.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera ``(R, t)`` of an OpenCV camera at ``center`` looking at ``target``.

    Camera z points at the target, camera y is world ``up`` projected and
    negated (image y down), camera x = y cross z (right-handed).

    Returns
    -------
    R : (3, 3) float64, rows are the camera axes in world coordinates
    t : (3,) float64, mm, ``-R @ center``
    """
    c = np.asarray(center, dtype=np.float64).reshape(3)
    z = np.asarray(target, dtype=np.float64).reshape(3) - c
    if not np.linalg.norm(z) > 0:
        raise InputError("camera centre and target coincide")
    z /= np.linalg.norm(z)
    u = np.asarray(up, dtype=np.float64).reshape(3)
    y = -(u - (u @ z) * z)
    if not np.linalg.norm(y) > 1e-12:
        raise InputError("the up vector is parallel to the viewing direction")
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    rot = np.stack([x, y, z])
    return rot, -rot @ c


def dome_cameras(
    n: int = 16,
    distance_mm: float = 900.0,
    *,
    width: int = 512,
    height: int = 512,
    fov_deg: float | None = None,
    face_height_mm: float = 200.0,
    fill: float = 0.8,
    elevations_deg: tuple[float, ...] = (35.0, 0.0, -30.0),
    max_azimuth_deg: float = 70.0,
    center: np.ndarray | None = None,
) -> list[Camera]:
    """Cameras over the front of the dome, all aimed at the head centre.

    Parameters
    ----------
    n : int, optional
        Number of cameras (paper: 16), split over the rings as evenly as
        possible, the middle rings first (16 -> 5, 6, 5).
    distance_mm : float, optional
        Distance of every camera from the head centre, default 900 mm.
    width, height : int, optional
        Image size in pixels, default 512 x 512.
    fov_deg : float, optional
        Vertical field of view; if given it sets the focal length and
        ``face_height_mm`` / ``fill`` are ignored.
    face_height_mm : float, optional
        Height of the face (chin to hairline), default 200 mm.
    fill : float, optional
        Fraction of the image height the face covers at ``distance_mm``, default 0.8.
    elevations_deg : tuple of float, optional
        Ring elevations (positive: above the eyes), default (35, 0, -30).
    max_azimuth_deg : float, optional
        Azimuth range of each ring, default +-70 degrees (0 = straight ahead).
    center : (3,) array_like, optional
        Head centre, default the origin.

    Returns
    -------
    list of Camera
        Named ``cam00`` ..., ring by ring (top first), left to right (-x to +x).
    """
    n = int(n)
    if n < 1:
        raise InputError(f"n must be >= 1, got {n}")
    width, height = int(width), int(height)
    if width < 1 or height < 1:
        raise InputError(f"image size must be positive, got {width} x {height}")
    dist = float(distance_mm)
    if not (dist > 0 and np.isfinite(dist)):
        raise InputError(f"distance_mm must be positive, got {distance_mm}")
    if fov_deg is not None:
        if not 0.0 < fov_deg < 180.0:
            raise InputError(f"fov_deg must lie in (0, 180), got {fov_deg}")
        focal = 0.5 * height / np.tan(0.5 * np.radians(fov_deg))
    else:
        if not (face_height_mm > 0 and 0 < fill <= 1):
            raise InputError(f"need face_height_mm > 0 and fill in (0, 1], got {face_height_mm}, {fill}")
        focal = fill * height * dist / float(face_height_mm)
    k_mat = np.array([[focal, 0.0, 0.5 * width], [0.0, focal, 0.5 * height], [0.0, 0.0, 1.0]])
    c = np.zeros(3) if center is None else np.asarray(center, dtype=np.float64).reshape(3)
    rings = _ring_counts(n, len(elevations_deg))
    cams: list[Camera] = []
    for elev, count in zip(elevations_deg, rings, strict=True):
        if count == 0:
            continue
        az = np.zeros(1) if count == 1 else np.linspace(-max_azimuth_deg, max_azimuth_deg, count)
        for a in np.radians(az):
            e = np.radians(elev)
            pos = c + dist * np.array([np.cos(e) * np.sin(a), np.sin(e), np.cos(e) * np.cos(a)])
            rot, t = look_at(pos, c)
            cams.append(Camera(K=k_mat.copy(), R=rot, t=t, width=width, height=height, name=f"cam{len(cams):02d}"))
    return cams


def make_dome(
    n_lights: int = 150,
    n_cameras: int = 16,
    image_size: int = 512,
    *,
    light_radius_mm: float = 1000.0,
    camera_distance_mm: float = 900.0,
    head_radius_mm: float = 150.0,
    exposures: tuple[float, ...] = (1.0, 1.0 / 16.0),
    full_well: float = 1.0,
    led_radius_mm: float = DEFAULT_LED_RADIUS_MM,
    irradiance: float = 1.0,
) -> Rig:
    """The virtual dome as a :class:`Rig` (head centre at the origin).

    Parameters
    ----------
    n_lights, n_cameras : int, optional
        Paper: 150 and 16.
    image_size : int, optional
        Square images of this many pixels per side (paper: ~1 MP).
    light_radius_mm, camera_distance_mm : float, optional
        Dome radius (1000 mm) and camera distance (900 mm).
    head_radius_mm : float, optional
        Radius of the sphere the head fits in (150 mm); lights must lie outside.
    exposures : tuple of float, optional
        Relative exposure times of the HDR bracket, default (1, 1/16).
    full_well : float, optional
        Saturation level of a pixel at exposure 1 in irradiance-1 radiance
        units: with ``irradiance = 1`` a white Lambertian surface has radiance
        ``1/pi``, so the long exposure saturates on highlights above 1 and the
        short one above 16. Default 1.
    led_radius_mm, irradiance : float, optional
        See :func:`geodesic_lights`.
    """
    if image_size < 1:
        raise InputError(f"image_size must be positive, got {image_size}")
    exps = [float(e) for e in exposures]
    if not exps or not all(e > 0 and np.isfinite(e) for e in exps):
        raise InputError(f"exposures must be positive numbers, got {exposures}")
    if not full_well > 0:
        raise InputError(f"full_well must be positive, got {full_well}")
    if not 0 < head_radius_mm < min(light_radius_mm, camera_distance_mm):
        raise InputError(
            f"head_radius_mm ({head_radius_mm}) must be positive and smaller than the light radius "
            f"({light_radius_mm}) and the camera distance ({camera_distance_mm})"
        )
    lights = geodesic_lights(n_lights, light_radius_mm, irradiance=irradiance, led_radius_mm=led_radius_mm)
    cameras = dome_cameras(n_cameras, camera_distance_mm, width=image_size, height=image_size)
    return Rig(
        cameras=cameras,
        lights=lights,
        exposures=exps,
        full_well=float(full_well),
        head_center=np.zeros(3),
        head_radius=float(head_radius_mm),
        metadata={
            "source": "faceskin.rig.dome.make_dome",
            "units": "mm",
            "light_radius_mm": float(light_radius_mm),
            "camera_distance_mm": float(camera_distance_mm),
            "irradiance_at_center": float(irradiance),
        },
    )


def _ring_counts(n: int, n_rings: int) -> list[int]:
    """Split n cameras over rings, the remainder going to the middle rings first."""
    if n_rings < 1:
        raise InputError("elevations_deg must name at least one ring")
    counts = [n // n_rings] * n_rings
    middle_first = sorted(range(n_rings), key=lambda r: (abs(r - (n_rings - 1) / 2.0), r))
    for r in middle_first[: n % n_rings]:
        counts[r] += 1
    return counts
