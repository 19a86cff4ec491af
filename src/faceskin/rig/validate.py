"""Consistency checks of a :class:`~faceskin.model.calibration.Rig` against the head.

:func:`check_rig` raises

* :class:`~faceskin.errors.CalibrationError` for a calibration that cannot be
  right whatever the scene: a rotation that is not orthonormal with
  determinant +1, bad intrinsics (non-positive focal length, a last row other
  than ``(0, 0, 1)``), non-finite numbers, a non-positive image size, a light
  inside the head sphere, negative intensities, bad exposures. The error's
  path is the ``path`` argument (the ``rig.json`` it came from) or
  ``"<in-memory rig>"``.
* :class:`~faceskin.errors.GeometryError` for a scene the capture cannot use:

  - a camera that sees no face: no mesh vertex projects inside its image in
    front of it (without a mesh: the head centre is not in front of the
    camera inside its image);
  - a light behind the head: it illuminates no front-facing face point.
    Front-facing face points are the mesh vertices in front of the head
    centre (``p_z > c_z``) whose normal is within 60 degrees of the face's
    direction +z (``n_z >= FRONT_COS = 0.5``); a light at ``l`` illuminates
    a point ``p`` with normal ``n`` when ``n . (l - p) > 0`` (occlusion
    ignored). Without a mesh the face is the cap ``n_z >= 0.5`` of the sphere
    ``(head_center, head_radius)``, lit unless ``max_{n in cap} n . (l - c) <= head_radius``.
"""

from __future__ import annotations

import os

import numpy as np

from faceskin.errors import CalibrationError, GeometryError
from faceskin.geometry.topology import check_mesh, smooth_vertex_normals
from faceskin.model.calibration import Camera, Rig
from faceskin.model.mesh import TriMesh

__all__ = ["FRONT_COS", "check_rig"]

FRONT_COS = 0.5
"""Cosine of the largest angle between a front-facing normal and +z (60 degrees)."""

ORTHONORMAL_TOL = 1e-6
"""Largest allowed entry of ``|R R^T - I|`` and ``|det R - 1|``."""


def check_rig(rig: Rig, mesh: TriMesh | None = None, *, path: str | os.PathLike | None = None) -> None:
    """Raise a typed error if the rig is inconsistent or cannot capture the face.

    Parameters
    ----------
    rig : Rig
    mesh : TriMesh, optional
        The head (mm, world frame). Without it the head is the sphere
        ``rig.head_center``, ``rig.head_radius``.
    path : str or os.PathLike, optional
        File the rig was read from, named in CalibrationError messages.

    Raises
    ------
    CalibrationError, GeometryError
        See the module docstring; the message names the camera or light.
    """
    where = os.fspath(path) if path is not None else "<in-memory rig>"
    if not isinstance(rig, Rig):
        raise CalibrationError(where, f"expected a Rig, got {type(rig).__name__}")
    if not rig.cameras:
        raise CalibrationError(where, "the rig has no cameras")
    if not rig.lights:
        raise CalibrationError(where, "the rig has no lights")
    exps = np.asarray(rig.exposures, dtype=np.float64)
    if exps.size == 0 or not (np.isfinite(exps).all() and (exps > 0).all()):
        raise CalibrationError(where, f"exposures must be positive numbers, got {list(rig.exposures)}")
    if not (rig.full_well > 0):
        raise CalibrationError(where, f"full_well must be positive, got {rig.full_well}")
    center = np.asarray(rig.head_center, dtype=np.float64).reshape(3)
    radius = float(rig.head_radius)
    if not (np.isfinite(center).all() and np.isfinite(radius) and radius >= 0):
        raise CalibrationError(where, f"head_center {center} / head_radius {radius} must be finite, radius >= 0")
    for cam in rig.cameras:
        _check_camera(cam, where)
    for light in rig.lights:
        pos, inten = light.position, light.intensity
        if not (np.isfinite(pos).all() and np.isfinite(inten).all() and np.isfinite(light.radius)):
            raise CalibrationError(where, f"{light.name}: non-finite position, intensity or radius")
        if (inten < 0).any() or light.radius < 0:
            raise CalibrationError(where, f"{light.name}: negative intensity {inten} or radius {light.radius}")
        dist = float(np.linalg.norm(pos - center))
        if dist <= radius:
            raise CalibrationError(
                where, f"{light.name} at {pos} mm is inside the head sphere ({dist:.1f} mm <= {radius:.1f} mm)"
            )

    if mesh is not None:
        check_mesh(mesh, what="check_rig")
        points = mesh.vertices
        normals = smooth_vertex_normals(mesh)
    else:
        points = normals = None

    for cam in rig.cameras:
        if not _sees_face(cam, points, center):
            target = f"any of the {points.shape[0]} mesh vertices" if points is not None else "the head centre"
            raise GeometryError(f"{cam.name} sees no face: {target} projects inside its {cam.width}x{cam.height} image in front of it")
    for light in rig.lights:
        if not _lights_face(light.position, points, normals, center, radius):
            raise GeometryError(
                f"{light.name} at {np.round(light.position, 1)} mm is behind the head: it illuminates no front-facing face point"
            )


def _check_camera(cam: Camera, where: str) -> None:
    for name, a in (("K", cam.K), ("R", cam.R), ("t", cam.t)):
        if not np.isfinite(a).all():
            raise CalibrationError(where, f"{cam.name}: {name} has non-finite entries")
    err = np.abs(cam.R @ cam.R.T - np.eye(3)).max()
    det = float(np.linalg.det(cam.R))
    if err > ORTHONORMAL_TOL or abs(det - 1.0) > ORTHONORMAL_TOL:
        raise CalibrationError(
            where, f"{cam.name}: R is not a rotation (max |R R^T - I| = {err:.2e}, det R = {det:.6f})"
        )
    k = cam.K
    if not (k[0, 0] > 0 and k[1, 1] > 0) or np.abs(k[2] - [0.0, 0.0, 1.0]).max() > 1e-12 or k[1, 0] != 0.0:
        raise CalibrationError(where, f"{cam.name}: K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
    if cam.width < 1 or cam.height < 1:
        raise CalibrationError(where, f"{cam.name}: image size {cam.width}x{cam.height} must be positive")


def _sees_face(cam: Camera, points: np.ndarray | None, center: np.ndarray) -> bool:
    pts = center[None] if points is None else points
    xy, z = cam.project(pts)
    inside = (z > 0) & (xy[:, 0] >= 0) & (xy[:, 0] < cam.width) & (xy[:, 1] >= 0) & (xy[:, 1] < cam.height)
    return bool(inside.any())


def _lights_face(light: np.ndarray, points, normals, center: np.ndarray, radius: float) -> bool:
    if points is None:
        d = light - center
        norm, rho = float(np.linalg.norm(d)), float(np.hypot(d[0], d[1]))
        if d[2] >= FRONT_COS * norm:  # d itself lies in the cap: the best normal is d / |d|
            best = norm
        else:  # the best normal is on the cap's rim, towards d
            best = np.sqrt(1.0 - FRONT_COS**2) * rho + FRONT_COS * d[2]
        return bool(best > radius)
    front = (normals[:, 2] >= FRONT_COS) & (points[:, 2] > center[2])
    lit = np.einsum("ij,ij->i", normals[front], light[None] - points[front]) > 0
    return bool(lit.any())
