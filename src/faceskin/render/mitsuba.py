"""Export a faceskin scene to Mitsuba 3 (an independent renderer, for comparison and for users).

Mitsuba 3 is an optional dependency (``pip install mitsuba``; the test extra).
The conversion is exact for the parts both renderers share:

* cameras: an OpenCV pinhole (x right, y down, z forward) with square pixels
  and a centred principal point becomes a Mitsuba ``perspective`` sensor
  whose local frame is the OpenCV frame with x and y negated (Mitsuba: x
  left, y up, z forward), ``fov`` along x from ``fx``;
* point lights: Mitsuba ``point`` emitters with the same radiant intensity;
* meshes: written as PLY (mm, vertex normals included so shading normals
  agree).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from faceskin.errors import FaceskinError, InputError
from faceskin.model.calibration import Camera, Light
from faceskin.model.mesh import TriMesh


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


def write_ply_for_mitsuba(path: str | os.PathLike, mesh: TriMesh, normals: np.ndarray) -> Path:
    """Binary PLY with positions and the given vertex normals (what Mitsuba's ``ply`` shape reads)."""
    path = Path(path)
    v = np.ascontiguousarray(mesh.vertices, dtype="<f4")
    n = np.ascontiguousarray(normals, dtype="<f4")
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {mesh.n_vertices}\nproperty float x\nproperty float y\nproperty float z\n"
        "property float nx\nproperty float ny\nproperty float nz\n"
        f"element face {mesh.n_faces}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    verts = np.concatenate([v, n], axis=1).astype("<f4")
    faces = np.empty(mesh.n_faces, dtype=[("n", "u1"), ("i", "<i4", (3,))])
    faces["n"] = 3
    faces["i"] = mesh.faces
    with open(path, "wb") as fh:
        fh.write(header.encode("ascii"))
        fh.write(verts.tobytes())
        fh.write(faces.tobytes())
    return path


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
