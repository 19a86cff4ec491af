"""Export a faceskin scene to Mitsuba 3 (an independent renderer, for comparison and for users).

Mitsuba 3 is an optional dependency (``pip install mitsuba``; the test extra).
The conversion is exact for the parts both renderers share:

* cameras: an OpenCV pinhole (x right, y down, z forward) with square pixels
  and a centred principal point becomes a Mitsuba ``perspective`` sensor
  whose local frame is the OpenCV frame with x and y negated (Mitsuba: x
  left, y up, z forward), ``fov`` along x from ``fx``;
* point lights: Mitsuba ``point`` emitters with the same radiant intensity;
* meshes: the scene refers to a PLY file (mm, vertex normals included so
  shading normals agree) that :func:`faceskin.io.mesh.write_scene_ply` writes.
"""

from __future__ import annotations

import numpy as np

from faceskin.errors import FaceskinError, InputError
from faceskin.model.calibration import Camera, Light
from faceskin.model.fresnel import ETA_SKIN


class MitsubaUnavailable(FaceskinError):
    """Mitsuba 3 is not installed (it is an optional dependency)."""


def load_mitsuba(variant: str | None = None):
    """Import Mitsuba and set a CPU variant (default ``scalar_rgb``; keeps one already set).

    ``llvm_ad_rgb`` is faster but its JIT needs an LLVM that can lower every
    intrinsic Dr.Jit emits: with Debian 12's LLVM 15, BSDFs that clamp with
    ``fmaximum`` (e.g. ``roughconductor``) abort the process, so faceskin's
    tests use ``scalar_rgb`` and only the benchmark uses ``llvm_ad_rgb`` (on a
    diffuse scene).
    """
    try:
        import mitsuba as mi
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise MitsubaUnavailable(f"Mitsuba 3 is not installed ({exc}); pip install mitsuba") from None
    if variant is None and mi.variant() is not None:
        return mi  # keep the variant the caller chose
    variants = [variant] if variant else ["scalar_rgb", "llvm_ad_rgb"]
    for v in variants:
        try:
            mi.set_variant(v)
            return mi
        except (ImportError, AttributeError, RuntimeError):
            continue
    raise MitsubaUnavailable(f"none of the Mitsuba variants {variants} can be loaded")


def camera_dict(camera: Camera, *, spp: int = 16, rfilter: str = "box") -> dict:
    """Mitsuba ``perspective`` sensor dict of an OpenCV camera."""
    mi = load_mitsuba()
    k = camera.K
    if abs(k[0, 0] - k[1, 1]) > 1e-9 * k[0, 0] or abs(k[0, 1]) > 1e-12:
        raise InputError(f"{camera.name}: Mitsuba export needs square pixels and no skew")
    if abs(k[0, 2] - camera.width / 2) > 1e-6 or abs(k[1, 2] - camera.height / 2) > 1e-6:
        raise InputError(f"{camera.name}: Mitsuba export needs the principal point at the image centre")
    fov_x = np.degrees(2.0 * np.arctan(camera.width / (2.0 * k[0, 0])))
    world_from_cam = camera.world_from_camera() @ np.diag([-1.0, -1.0, 1.0, 1.0])
    return {
        "type": "perspective",
        "fov": float(fov_x),
        "fov_axis": "x",
        "near_clip": 1.0,
        "far_clip": 1e5,
        "to_world": mi.ScalarTransform4f(world_from_cam.tolist()),
        "film": {"type": "hdrfilm", "width": camera.width, "height": camera.height,
                 "rfilter": {"type": rfilter}, "pixel_format": "rgb"},
        "sampler": {"type": "stratified", "sample_count": int(spp), "jitter": True},
    }


def scene_dict(ply_path, camera: Camera, lights: list[Light], bsdf: dict, *, spp: int = 16) -> dict:
    """A Mitsuba scene: one mesh with ``bsdf``, point lights, direct illumination only."""
    scene = {
        "type": "scene",
        "integrator": {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0},
        "sensor": camera_dict(camera, spp=spp),
        "face": {"type": "ply", "filename": str(ply_path), "bsdf": bsdf, "face_normals": False},
    }
    for i, light in enumerate(lights):
        scene[f"light{i}"] = {"type": "point", "position": [float(x) for x in light.position],
                              "intensity": {"type": "rgb", "value": [float(x) for x in light.intensity]}}
    return scene


def render_mitsuba(scene: dict, *, seed: int = 0) -> np.ndarray:
    """Render a scene dict; returns (H, W, 3) float32 linear radiance."""
    mi = load_mitsuba()
    sc = mi.load_dict(scene)
    img = mi.render(sc, seed=seed)
    return np.array(img, dtype=np.float32)[..., :3]


# ----------------------------------------------------------------------------
# a thick slab of homogeneous medium under a smooth dielectric boundary
# (ground truth for the dipole: tests/render/test_dipole_vs_volpath.py,
# benchmarks/dipole_vs_volpath.py)
# ----------------------------------------------------------------------------
from dataclasses import dataclass  # noqa: E402  (this section was appended to the module)

SLAB_WIDTH_MM = 200.0
"""Default lateral size of the slab of :func:`slab_scene_dict` (mm): ~100 diffusion lengths of skin."""

SLAB_DEPTH_MM = 100.0
"""Default thickness of the slab of :func:`slab_scene_dict` (mm)."""

PLATE_HEIGHT_MM = 0.01
"""Default height of the emitting plate above the slab (mm): above Mitsuba's float32 ray offset
(``~9e-5 (1 + |p|)`` mm) out to ``|p| ~ 100`` mm, small against the hole radii (>= 0.1 mm)."""

_VIEW_DISTANCE_MM = 50.0
_PLATE_RADIUS_MM = 1000.0
_PLATE_SEGMENTS = 512
_WEIGHT_FLOOR = 1e-6  # path weight below which volpath may stop (max_depth default)
_MAX_DEPTH_CAP = 200_000



@dataclass(frozen=True)
class SlabRadiance:
    """Radiance measured by :func:`render_slab_radiance`, per unit emitter radiance, per RGB channel.

    Attributes
    ----------
    batches : (n_batches, 3) ndarray, float64
        Mean radiance of each independent batch of ``spp / n_batches`` paths
        (batch ``b`` uses Mitsuba seed ``seed * n_batches + b``).  The medium
        is grey, so the channels differ only by the emitters: all equal under
        the environment, one plate ring each otherwise (:func:`slab_scene_dict`);
        the channels of one batch come from the same paths.
    max_depth : int
        The volpath path-length limit used.
    """

    batches: np.ndarray
    max_depth: int

    @property
    def mean(self) -> np.ndarray:
        """(3,) mean over the batches (radiance / emitter radiance, dimensionless)."""
        return np.mean(self.batches, axis=0)

    @property
    def stderr(self) -> np.ndarray:
        """(3,) standard error of :attr:`mean` from the batch scatter."""
        return np.std(self.batches, axis=0, ddof=1) / np.sqrt(self.batches.shape[0])


def _check_slab_medium(sigma_s_prime, sigma_a) -> tuple[float, float]:
    try:
        s, a = float(sigma_s_prime), float(sigma_a)
    except (TypeError, ValueError):
        raise InputError(
            f"sigma_s_prime and sigma_a must be scalars (one grey channel), got {sigma_s_prime!r}, {sigma_a!r}"
        ) from None
    if not (np.isfinite(s) and np.isfinite(a)) or s < 0.0 or a < 0.0 or s + a <= 0.0:
        raise InputError(f"sigma_s_prime = {s!r}, sigma_a = {a!r} mm^-1: need finite values >= 0, not both 0")
    return s, a


def default_max_depth(albedo: float) -> int:
    """Volpath path-length limit at which a path's weight ``albedo^n`` falls below 1e-6.

    Russian roulette is disabled in :func:`slab_scene_dict` (Mitsuba's
    survival probability ``min(throughput, 0.95)`` lets the weights of the
    long paths of a high-albedo medium grow like ``(albedo / 0.95)^n``); paths
    are cut at ``n = ln(1e-6) / ln(albedo)`` (+16 for boundary events)
    instead, a bias below 1e-6 of the signal, capped at 200,000.

    Parameters
    ----------
    albedo : float
        Single-scattering albedo ``sigma_s / sigma_t`` in [0, 1].

    Returns
    -------
    max_depth : int
    """
    a = float(albedo)
    if not 0.0 <= a <= 1.0:
        raise InputError(f"albedo must lie in [0, 1], got {albedo!r}")
    if a <= 0.0:
        return 16
    if a >= 1.0:
        return _MAX_DEPTH_CAP
    return int(min(np.ceil(np.log(_WEIGHT_FLOOR) / np.log(a)) + 16, _MAX_DEPTH_CAP))


def _ring_mesh(mi, r_in: float, r_out: float, height: float, n: int, channel: int):
    """Emitting ring ``r_in <= r <= r_out`` at ``z = height`` facing -z, black, radiance 1 in ``channel``.

    An in-memory ``mi.Mesh``.  Polygon radii are scaled by
    ``sqrt(2 pi / (n sin(2 pi / n)))`` so that each polygon has the area of
    its circle; neighbouring rings share their boundary vertices exactly.
    """
    phi = 2.0 * np.pi * np.arange(n) / n
    k = np.sqrt(2.0 * np.pi / (n * np.sin(2.0 * np.pi / n)))  # equal-area polygon
    ring = np.stack([np.cos(phi), np.sin(phi), np.zeros(n)], axis=1)
    v = np.concatenate([ring * (r_in * k), ring * (r_out * k)])
    v[:, 2] = height
    i = np.arange(n)
    j = (i + 1) % n
    # clockwise seen from +z: the face normals point down (-z), towards the slab
    f = np.concatenate([np.stack([i, n + j, n + i], axis=1), np.stack([i, j, n + j], axis=1)])
    rgb = [0.0, 0.0, 0.0]
    rgb[channel] = 1.0
    props = mi.Properties()
    props["emitter"] = mi.load_dict({"type": "area", "radiance": {"type": "rgb", "value": rgb}})
    props["bsdf"] = mi.load_dict({"type": "diffuse", "reflectance": {"type": "rgb", "value": [0.0, 0.0, 0.0]}})
    mesh = mi.Mesh(f"ring{channel}", vertex_count=2 * n, face_count=2 * n, props=props)
    params = mi.traverse(mesh)
    params["vertex_positions"] = np.ascontiguousarray(v, dtype=np.float32).ravel()
    params["faces"] = np.ascontiguousarray(f, dtype=np.uint32).ravel()
    params.update()
    return mesh


def slab_scene_dict(
    sigma_s_prime,
    sigma_a,
    *,
    eta: float = ETA_SKIN,
    theta_o_deg: float = 0.0,
    ring_radii_mm=None,
    plate_height_mm: float = PLATE_HEIGHT_MM,
    max_depth: int | None = None,
    width_mm: float = SLAB_WIDTH_MM,
    depth_mm: float = SLAB_DEPTH_MM,
) -> dict:
    """Mitsuba scene: a thick slab of homogeneous medium seen by a radiancemeter (volpath).

    The slab is a box ``width_mm x width_mm x depth_mm`` whose top face is the
    plane ``z = 0`` (the view point is its centre, the origin), bounded by a
    smooth ``dielectric`` (``int_ior = eta``, ``ext_ior = 1``) and filled with
    a ``homogeneous`` medium with ``sigma_t = sigma_s' + sigma_a``,
    ``albedo = sigma_s' / sigma_t`` and the isotropic phase function (so
    ``sigma_s = sigma_s'``, ``g = 0``).  ``volpath`` runs without Russian
    roulette up to ``max_depth`` (default :func:`default_max_depth`).  A
    ``radiancemeter`` looks at the origin from ``theta_o_deg`` off the normal
    (in the x-z plane).

    Illumination:

    * ``ring_radii_mm=None``: a ``constant`` environment of radiance 1
      (uniform diffuse light).  The radiance seen is ``Fr(eta, cos theta_o)``
      (the boundary's mirror image of the environment) plus the diffuse part,
      which by reciprocity equals the slab's directional-hemispherical
      diffuse albedo for light arriving from ``theta_o``.
    * ``ring_radii_mm=(r_0, ..., r_{m-1})`` (1 to 3 increasing radii): a
      black environment and a plate of black, Lambertian emitting rings at
      height ``plate_height_mm`` facing the slab, ring ``k`` covering
      ``r_k <= r < r_{k+1}`` around the view point (the last one out to
      1000 mm) with unit radiance in RGB channel ``k`` only.  Light reflected
      by the boundary leaves through the hole ``r < r_0`` unseen.  By
      reciprocity, channel ``k`` of the radiance seen is the fraction of a
      narrow beam arriving at the origin from ``theta_o`` that leaves the
      slab between ``r_k`` and ``r_{k+1}`` (for ``plate_height_mm << r_0``).

    Parameters
    ----------
    sigma_s_prime, sigma_a : float, mm^-1
        Reduced scattering and absorption coefficients of one grey channel
        (finite, >= 0, not both 0).  One channel per scene: Mitsuba's RGB
        volpath samples distances in one channel and weights the others by
        transmittance ratios, whose variance explodes over hundreds of
        scattering events.
    eta : float, keyword-only
        Relative index of refraction of the medium (finite, > 0, != 1).
    theta_o_deg : float, keyword-only
        View angle from the normal, degrees in [0, 89].
    ring_radii_mm : sequence of float or None, keyword-only
        See above; ``r_0`` must exceed ``plate_height_mm tan(theta_o)`` so that
        the view ray passes through the hole.
    plate_height_mm : float, keyword-only
        Height of the plate above the slab (> 0), default
        :data:`PLATE_HEIGHT_MM`.
    max_depth : int, keyword-only
        Path-length limit (interactions, boundary events included, >= 1).
    width_mm, depth_mm : float, keyword-only
        Slab size (> 0), default :data:`SLAB_WIDTH_MM` x :data:`SLAB_DEPTH_MM`.

    Returns
    -------
    scene : dict
        For ``mi.load_dict`` (the rings are in-memory ``mi.Mesh`` objects).

    Raises
    ------
    InputError
        Bad coefficients, angles, radii or sizes.
    """
    mi = load_mitsuba()
    s, a = _check_slab_medium(sigma_s_prime, sigma_a)
    eta_f, theta, w, d = float(eta), float(theta_o_deg), float(width_mm), float(depth_mm)
    if not np.isfinite(eta_f) or eta_f <= 0.0 or eta_f == 1.0:
        raise InputError(f"eta must be finite, > 0 and != 1, got {eta!r}")
    if not 0.0 <= theta <= 89.0:
        raise InputError(f"theta_o_deg must lie in [0, 89] degrees, got {theta_o_deg!r}")
    if not (np.isfinite(w) and np.isfinite(d)) or w <= 0.0 or d <= 0.0:
        raise InputError(f"width_mm and depth_mm must be finite and > 0, got {width_mm!r}, {depth_mm!r}")
    sigma_t = s + a
    albedo = s / sigma_t
    depth_limit = default_max_depth(albedo) if max_depth is None else int(max_depth)
    if depth_limit < 1:
        raise InputError(f"max_depth must be >= 1, got {max_depth!r}")
    direction = np.array([-np.sin(np.radians(theta)), 0.0, -np.cos(np.radians(theta))])
    origin = -_VIEW_DISTANCE_MM * direction
    transform = mi.ScalarTransform4f
    scene = {
        "type": "scene",
        "integrator": {"type": "volpath", "max_depth": depth_limit, "rr_depth": depth_limit + 1},
        "sensor": {
            "type": "radiancemeter",
            "origin": [float(x) for x in origin],
            "direction": [float(x) for x in direction],
            "film": {"type": "hdrfilm", "width": 1, "height": 1, "rfilter": {"type": "box"},
                     "pixel_format": "rgb"},
            "sampler": {"type": "independent", "sample_count": 1},
        },
        "slab": {
            "type": "cube",
            "to_world": transform().translate([0.0, 0.0, -d / 2.0]) @ transform().scale([w / 2.0, w / 2.0, d / 2.0]),
            "bsdf": {"type": "dielectric", "int_ior": eta_f, "ext_ior": 1.0},
            "interior": {"type": "homogeneous", "sigma_t": sigma_t, "albedo": albedo,
                         "sample_emitters": False},  # emitter samples cannot cross a smooth dielectric
        },
    }
    if ring_radii_mm is None:
        scene["environment"] = {"type": "constant", "radiance": {"type": "rgb", "value": [1.0, 1.0, 1.0]}}
        return scene
    try:
        radii = np.asarray(ring_radii_mm, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"ring_radii_mm must be 1 to 3 radii in mm, got {ring_radii_mm!r}") from None
    h = float(plate_height_mm)
    if not (np.isfinite(h) and h > 0.0):
        raise InputError(f"plate_height_mm must be finite and > 0, got {plate_height_mm!r}")
    if not 1 <= radii.size <= 3 or not np.all(np.isfinite(radii)) or np.any(np.diff(radii) <= 0.0):
        raise InputError(f"ring_radii_mm must be 1 to 3 finite, strictly increasing radii, got {ring_radii_mm!r}")
    if radii[0] <= h * np.tan(np.radians(theta)) or radii[-1] >= _PLATE_RADIUS_MM:
        raise InputError(
            f"ring_radii_mm = {ring_radii_mm!r}: need plate_height_mm tan(theta_o) = "
            f"{h * np.tan(np.radians(theta)):.3g} mm < r_0 (the view ray must pass through the hole) "
            f"and r < {_PLATE_RADIUS_MM:g} mm"
        )
    edges = np.append(radii, _PLATE_RADIUS_MM)
    for k in range(radii.size):
        scene[f"ring{k}"] = _ring_mesh(mi, float(edges[k]), float(edges[k + 1]), h, _PLATE_SEGMENTS, k)
    return scene


def render_slab_radiance(
    sigma_s_prime,
    sigma_a,
    *,
    spp: int = 65536,
    n_batches: int = 8,
    seed: int = 0,
    **scene_options,
) -> SlabRadiance:
    """Render :func:`slab_scene_dict` and return the radiance seen per unit emitter radiance.

    Parameters
    ----------
    sigma_s_prime, sigma_a : float, mm^-1
        One grey channel's coefficients (see :func:`slab_scene_dict`).
    spp : int, keyword-only
        Paths in all (>= n_batches), split evenly into ``n_batches`` renders.
    n_batches : int, keyword-only
        Independent batches (>= 2), for the standard error.
    seed : int, keyword-only
        Batch ``b`` renders with Mitsuba seed ``seed * n_batches + b`` (>= 0).
    **scene_options
        Keyword options of :func:`slab_scene_dict` (``eta``, ``theta_o_deg``,
        ``ring_radii_mm``, ...).

    Returns
    -------
    SlabRadiance
        Per-batch, per-channel means.

    Raises
    ------
    InputError
        Bad options (and those of :func:`slab_scene_dict`).

    Notes
    -----
    Scalar variants draw one random stream per render, so two scenes that
    differ outside the slab do not see the same paths: compare quantities of
    one render (the ring channels) for correlated differences.
    """
    mi = load_mitsuba()
    n_b, n_spp, sd = int(n_batches), int(spp), int(seed)
    if n_b < 2 or n_spp < n_b or sd < 0:
        raise InputError(
            f"need n_batches >= 2, spp >= n_batches and seed >= 0; got {n_batches!r}, {spp!r}, {seed!r}"
        )
    desc = slab_scene_dict(sigma_s_prime, sigma_a, **scene_options)
    depth_limit = int(desc["integrator"]["max_depth"])
    scene = mi.load_dict(desc)
    per_batch = n_spp // n_b
    batches = np.empty((n_b, 3))
    for b in range(n_b):
        img = np.array(mi.render(scene, seed=sd * n_b + b, spp=per_batch), dtype=np.float64)
        batches[b] = img.reshape(-1, img.shape[-1])[:, :3].mean(axis=0)
    return SlabRadiance(batches=batches, max_depth=depth_limit)
