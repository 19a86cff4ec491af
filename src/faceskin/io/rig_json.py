"""``rig.json``: the calibration of a capture rig (cameras, lights, exposures).

The manifest of a capture bundle (:mod:`faceskin.io.capture_bundle`)::

    {
      "format": "faceskin.rig",
      "schema_version": 1,
      "units": "mm",
      "cameras": [{"name": "cam00", "K": [[fx, s, cx], [0, fy, cy], [0, 0, 1]],
                   "R": [[...], [...], [...]], "t": [tx, ty, tz],
                   "width": W, "height": H}, ...],
      "lights": [{"name": "light000", "position": [x, y, z],
                  "intensity": [r, g, b], "radius": rho}, ...],
      "exposures": [1.0, 0.0625],
      "full_well": 4.0,              (null = no saturation level: +inf)
      "head_center": [x, y, z],
      "head_radius": r,
      "metadata": {...}
    }

Cameras follow OpenCV (``x_cam = R x_world + t``; ARCHITECTURE.md
"Conventions"); every length is in mm. Numbers are written with ``repr``
precision, so float64 values round-trip exactly. Keys other than these are
ignored on read (the capture bundle keeps its own metadata under ``capture``).

Validation (read and write; :class:`~faceskin.errors.CalibrationError` naming
the file, :class:`~faceskin.errors.SchemaVersionError` for another version):
missing keys, non-numbers, non-finite numbers; ``R`` not a rotation
(``max |R R^T - I| > 1e-6`` or ``|det R - 1| > 1e-6``); ``K`` not upper
triangular with positive focal lengths and ``K[2, 2] = 1``; non-positive
image size; a light or a camera centre inside the head sphere
(``|p - head_center| <= head_radius``); negative intensities or radii;
non-positive exposures or full well; no camera or no light.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from faceskin.errors import CalibrationError
from faceskin.io.manifest import ManifestFields, check_schema, dumps_json, read_json, write_json
from faceskin.model.calibration import Camera, Light, Rig

__all__ = ["RIG_SCHEMA_VERSION", "read_rig", "write_rig", "rig_to_dict", "rig_from_dict", "validate_rig"]

RIG_SCHEMA_VERSION = 1
RIG_FORMAT = "faceskin.rig"
ROTATION_TOL = 1e-6  # max |R R^T - I| and |det R - 1|

# Physical plausibility of a rig (mm): finite values far outside these are typos or corrupt files, and they
# do not fail loudly downstream (the fit runs and fits nothing useful). Each bound leaves orders of margin.
MAX_RIG_DISTANCE_MM = 1e5
"""Cameras, lights and translations within 100 m of the head: a dome is a few metres across, a studio tens."""
FOCAL_PER_WIDTH = (0.05, 1e4)
"""fx / width and fy / height: a field of view between about 169 degrees (a fisheye) and 0.006 degrees."""
MAX_IMAGE_SIDE = 1 << 16
"""Pixels per image side: the largest sensors are about 15,000 pixels wide."""
MAX_LIGHT_INTENSITY = 1e20
"""Radiant intensity of a light: one giving irradiance 1 at 1 m is 1e6; beyond 1e20 float32 images overflow."""
MIN_FULL_WELL_PER_INTENSITY = 1e-30
"""full_well (the saturation radiance) relative to the brightest light's irradiance at the head (I / d^2): a
full well 30 orders below what the lights deliver saturates every pixel, leaving nothing to fit."""
_K_TOL = 1e-9  # relative tolerance for the zero / unit entries of K


def validate_rig(rig: Rig, *, path: str | os.PathLike = "rig.json") -> None:
    """Check a Rig's geometry; raise CalibrationError(path, problem) on the first fault.

    Parameters
    ----------
    rig : Rig
    path : str or os.PathLike
        The rig.json the rig comes from (or will be written to), for messages.
    """
    path = Path(path)

    def fail(problem):
        raise CalibrationError(path, problem)

    if not isinstance(rig, Rig):
        fail(f"need a Rig, got {type(rig).__name__}")
    hc = np.asarray(rig.head_center, dtype=np.float64)
    hr = float(rig.head_radius)
    if hc.shape != (3,) or not np.isfinite(hc).all():
        fail(f"head_center must be 3 finite numbers (mm), got {hc.tolist()}")
    if not np.isfinite(hr) or hr < 0:
        fail(f"head_radius must be finite and >= 0 (mm), got {hr}")
    if not rig.cameras:
        fail("the rig has no cameras")
    if not rig.lights:
        fail("the rig has no lights")
    for i, cam in enumerate(rig.cameras):
        where = f"camera {i} ({cam.name!r})"
        K, R, t = cam.K, cam.R, cam.t
        for label, a in (("K", K), ("R", R), ("t", t)):
            if not np.isfinite(a).all():
                fail(f"{where}: {label} has non-finite values")
        scale = max(abs(K[0, 0]), abs(K[1, 1]), 1.0)
        if max(abs(K[1, 0]), abs(K[2, 0]), abs(K[2, 1])) > _K_TOL * scale:
            fail(f"{where}: K is not upper triangular: {K.tolist()}")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            fail(f"{where}: K must have positive focal lengths, got fx={K[0, 0]}, fy={K[1, 1]}")
        if abs(K[2, 2] - 1.0) > _K_TOL:
            fail(f"{where}: K[2, 2] must be 1, got {K[2, 2]}")
        if float(np.abs(R).max()) > 2.0:  # before R R^T, which overflows for entries near 1e308
            fail(f"{where}: R is not orthonormal (entries up to {float(np.abs(R).max()):.6g}; a rotation's lie in +-1)")
        ortho = float(np.abs(R @ R.T - np.eye(3)).max())
        if ortho > ROTATION_TOL:
            fail(f"{where}: R is not orthonormal (max |R R^T - I| = {ortho:.3g} > {ROTATION_TOL:g})")
        det = float(np.linalg.det(R))
        if abs(det - 1.0) > ROTATION_TOL:
            fail(f"{where}: R is not a proper rotation (det R = {det:.9g}, must be +1)")
        if cam.width <= 0 or cam.height <= 0:
            fail(f"{where}: image size must be positive, got {cam.width}x{cam.height}")
        if max(cam.width, cam.height) > MAX_IMAGE_SIDE:
            fail(f"{where}: image size {cam.width}x{cam.height} is beyond any camera (<= {MAX_IMAGE_SIDE} pixels a side)")
        ratios = (K[0, 0] / cam.width, K[1, 1] / cam.height)
        if not all(FOCAL_PER_WIDTH[0] <= r <= FOCAL_PER_WIDTH[1] for r in ratios):
            fail(f"{where}: focal lengths fx={K[0, 0]:.6g}, fy={K[1, 1]:.6g} pixels for a {cam.width}x{cam.height} image "
                 f"are not a camera's (fx / width must lie in [{FOCAL_PER_WIDTH[0]:g}, {FOCAL_PER_WIDTH[1]:g}])")
        for label, v in (("t", t), ("centre", cam.center - hc)):
            if float(np.abs(v).max()) > MAX_RIG_DISTANCE_MM:
                fail(f"{where}: {label} {np.asarray(v).tolist()} mm is more than {MAX_RIG_DISTANCE_MM:g} mm "
                     f"from the head (a dome is metres across)")
        d = float(np.linalg.norm(cam.center - hc))
        if d <= hr:
            fail(f"{where}: centre is inside the head sphere (|c - head_center| = {d:.6g} mm <= head_radius {hr:g} mm)")
    for j, light in enumerate(rig.lights):
        where = f"light {j} ({light.name!r})"
        if not np.isfinite(light.position).all():
            fail(f"{where}: position has non-finite values")
        if not np.isfinite(light.intensity).all() or (light.intensity < 0).any():
            fail(f"{where}: intensity must be finite and >= 0, got {light.intensity.tolist()}")
        if not np.isfinite(light.radius) or light.radius < 0:
            fail(f"{where}: radius must be finite and >= 0 (mm), got {light.radius}")
        if float(np.abs(light.position - hc).max()) > MAX_RIG_DISTANCE_MM:
            fail(f"{where}: position {light.position.tolist()} mm is more than {MAX_RIG_DISTANCE_MM:g} mm from the head")
        if light.radius > MAX_RIG_DISTANCE_MM:
            fail(f"{where}: radius {light.radius:g} mm is beyond a dome's size ({MAX_RIG_DISTANCE_MM:g} mm)")
        if float(light.intensity.max()) > MAX_LIGHT_INTENSITY:
            fail(f"{where}: intensity {light.intensity.tolist()} is beyond any light (<= {MAX_LIGHT_INTENSITY:g})")
        d = float(np.linalg.norm(light.position - hc))
        if d <= hr:
            fail(f"{where}: inside the head sphere (|p - head_center| = {d:.6g} mm <= head_radius {hr:g} mm)")
    exposures = np.asarray(rig.exposures, dtype=np.float64).ravel()
    if exposures.size == 0 or not np.isfinite(exposures).all() or (exposures <= 0).any():
        fail(f"exposures must be a non-empty list of finite numbers > 0, got {exposures.tolist()}")
    fw = float(rig.full_well)
    if np.isnan(fw) or fw <= 0 or fw == -np.inf:
        fail(f"full_well must be > 0 (or +inf), got {fw}")
    brightest = max(float(lt.intensity.max()) / max(float(np.linalg.norm(lt.position - hc)), 1.0) ** 2
                    for lt in rig.lights)
    if brightest > 0 and fw < MIN_FULL_WELL_PER_INTENSITY * brightest:
        fail(f"full_well {fw:g} is {MIN_FULL_WELL_PER_INTENSITY:g} times below the lights' irradiance at the head "
             f"({brightest:.3g}): every pixel would be saturated")
    if not isinstance(rig.metadata, dict):
        fail(f"metadata must be a dict, got {type(rig.metadata).__name__}")


def rig_to_dict(rig: Rig) -> dict:
    """The JSON object of ``rig`` (module docstring); no validation."""
    fw = float(rig.full_well)
    return {
        "format": RIG_FORMAT,
        "schema_version": RIG_SCHEMA_VERSION,
        "units": "mm",
        "cameras": [
            {
                "name": str(c.name),
                "K": c.K.tolist(),
                "R": c.R.tolist(),
                "t": c.t.tolist(),
                "width": int(c.width),
                "height": int(c.height),
            }
            for c in rig.cameras
        ],
        "lights": [
            {
                "name": str(lt.name),
                "position": lt.position.tolist(),
                "intensity": lt.intensity.tolist(),
                "radius": float(lt.radius),
            }
            for lt in rig.lights
        ],
        "exposures": [float(e) for e in np.asarray(rig.exposures, dtype=np.float64).ravel()],
        "full_well": None if fw == np.inf else fw,
        "head_center": np.asarray(rig.head_center, dtype=np.float64).tolist(),
        "head_radius": float(rig.head_radius),
        "metadata": rig.metadata,
    }


def rig_from_dict(d: dict, *, path: str | os.PathLike = "rig.json") -> Rig:
    """Build and validate a Rig from its JSON object.

    Raises
    ------
    SchemaVersionError
        Another schema version.
    CalibrationError
        Anything else (missing keys, bad numbers, geometry; see module docstring).
    """
    f = ManifestFields(path, CalibrationError)
    check_schema(f, d, fmt=RIG_FORMAT, version=RIG_SCHEMA_VERSION)
    cameras = []
    for i, c in enumerate(f.items(d, "cameras")):
        w = f"cameras[{i}]."
        cameras.append(
            Camera(
                K=f.array(c, "K", w, shape=(3, 3)),
                R=f.array(c, "R", w, shape=(3, 3)),
                t=f.array(c, "t", w, shape=(3,)),
                width=f.integer(c, "width", w),
                height=f.integer(c, "height", w),
                name=f.string(c, "name", w),
            )
        )
    lights = []
    for j, lt in enumerate(f.items(d, "lights")):
        w = f"lights[{j}]."
        lights.append(
            Light(
                position=f.array(lt, "position", w, shape=(3,)),
                intensity=f.array(lt, "intensity", w, shape=(3,)),
                radius=f.number(lt, "radius", w),
                name=f.string(lt, "name", w),
            )
        )
    full_well = f.number(d, "full_well", allow_null=True)
    rig = Rig(
        cameras=cameras,
        lights=lights,
        exposures=[float(e) for e in f.array(d, "exposures", shape=(-1,))],
        full_well=float("inf") if full_well is None else full_well,
        head_center=f.array(d, "head_center", shape=(3,)),
        head_radius=f.number(d, "head_radius"),
        metadata=f.mapping(d, "metadata", default={}),
    )
    validate_rig(rig, path=path)
    return rig


def read_rig(path: str | os.PathLike) -> Rig:
    """Read and validate a ``rig.json`` (module docstring).

    Raises
    ------
    MissingFileError, SchemaVersionError, CalibrationError
    """
    d = read_json(path, error=CalibrationError)
    return rig_from_dict(d, path=path)


def rig_json_text(rig: Rig, *, path: str | os.PathLike = "rig.json", extra: dict | None = None) -> str:
    """Validate ``rig`` and return the text of its rig.json (``extra`` keys are added at the top level)."""
    validate_rig(rig, path=path)
    d = rig_to_dict(rig)
    if extra:
        d.update(extra)
    return dumps_json(d, path=path)


def write_rig(path: str | os.PathLike, rig: Rig) -> None:
    """Validate ``rig`` and write it as ``rig.json``, atomically.

    Raises
    ------
    CalibrationError
        The rig fails :func:`validate_rig`.
    InputError
        ``metadata`` is not JSON-serialisable.
    """
    validate_rig(rig, path=path)
    write_json(path, rig_to_dict(rig))
