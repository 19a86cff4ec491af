"""The mesh and view shared by the scene-file exports (Mitsuba 3, pbrt-v4, Blender): PLY with uvs, the view's numbers.

* :func:`write_ply_with_uvs`: binary little-endian PLY with ``x y z``,
  ``nx ny nz`` (the vertex normals the glTF export uses, so that shading
  normals agree) and ``u v``, in mm. Mitsuba 3 reads faceskin's v-down uvs as
  they are (its bitmap textures put v = 0 at the top row, checked by
  ``benchmarks/validate_exports.py``); pbrt-v4's image textures look up
  ``1 - v`` (OpenGL convention), so its copy is written with ``flip_v``.
* :func:`camera_fov_deg`: the horizontal field of view of an OpenCV pinhole
  (square pixels, centred principal point), as ``faceskin.render.mitsuba``
  converts it for its own comparison scenes.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from faceskin.errors import InputError
from faceskin.io.mesh import write_scene_ply
from faceskin.model.calibration import Camera
from faceskin.model.mesh import TriMesh

__all__ = ["camera_fov_deg", "write_ply_with_uvs"]


def write_ply_with_uvs(path: str | os.PathLike, mesh: TriMesh, normals, *, flip_v: bool = False) -> Path:
    """Binary PLY: positions (mm), unit vertex normals, uvs (``1 - v`` when ``flip_v``), triangles."""
    if mesh.uvs is None:
        raise InputError(f"{mesh.name}: the mesh has no uvs")
    uv = np.array(mesh.uvs, dtype=np.float64)
    if flip_v:
        uv[:, 1] = 1.0 - uv[:, 1]
    return write_scene_ply(path, mesh, normals, uvs=uv)


def camera_fov_deg(camera: Camera) -> float:
    """Horizontal field of view (degrees) of a camera with square pixels, no skew and a centred principal point."""
    k = camera.K
    if abs(k[0, 0] - k[1, 1]) > 1e-9 * k[0, 0] or abs(k[0, 1]) > 1e-12:
        raise InputError(f"{camera.name}: scene export needs square pixels and no skew")
    if abs(k[0, 2] - camera.width / 2) > 1e-6 or abs(k[1, 2] - camera.height / 2) > 1e-6:
        raise InputError(f"{camera.name}: scene export needs the principal point at the image centre")
    return float(np.degrees(2.0 * np.arctan(camera.width / (2.0 * k[0, 0]))))
