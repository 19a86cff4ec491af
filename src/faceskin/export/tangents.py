"""Per-vertex tangents from uv derivatives and the tangent-space normal map of an object-space one.

faceskin stores fine-scale normals in object space (ARCHITECTURE.md); glTF,
Blender, Mitsuba and pbrt read tangent-space normal maps. The frame is glTF's
(glTF 2.0 §3.7.2.1, "TANGENT"; the MikkTSpace convention):

* per-vertex normal ``N`` (area-weighted), tangent ``T`` along ``+dp/du``,
  bitangent ``B = w (N x T)`` with ``w = +-1`` (``TANGENT.w``) so that ``B``
  points along ``-dp/dv`` in glTF's v-down uvs (the image's "up", the
  OpenGL-style ``+Y`` green channel that all four targets read);
* per triangle (Lengyel 2001), with uv edges ``(du1, dv1)``, ``(du2, dv2)``
  and position edges ``e1``, ``e2``:

      dp/du = ( dv2 e1 - dv1 e2) / (du1 dv2 - du2 dv1)
      dp/dv = (-du2 e1 + du1 e2) / (du1 dv2 - du2 dv1),

  accumulated at the corners weighted by the triangle's area, then
  Gram-Schmidt orthogonalised against ``N``: ``T = normalize(t - N (N.t))``.
  This is MikkTSpace's basic construction (Mikkelsen 2008) without its
  splitting of vertices at tangent-frame discontinuities.

A viewer reconstructs the shading normal per fragment from the interpolated,
normalised ``N_i`` and ``T_i``:

    n = normalize(M n_t),   M = [T_i, w (N_i x T_i), N_i]    (columns)

so the tangent-space texel is ``n_t = normalize(M^-1 n_obj)`` with ``M`` built
from the vertex frames interpolated at the texel centre (the triangle and
barycentrics of :func:`faceskin.geometry.uv_raster.rasterize_uv`); the round
trip is exact up to the 8-bit quantisation of the PNG. Texels no triangle
covers are filled by push-pull so that filtering across uv seams stays sane.

References
----------
.. [1] E. Lengyel, "Computing Tangent Space Basis Vectors for an Arbitrary
   Mesh", Terathon Software, 2001.
.. [2] M. Mikkelsen, "Simulation of Wrinkled Surfaces Revisited", MSc thesis,
   University of Copenhagen, 2008 (MikkTSpace).
.. [3] The Khronos Group, glTF 2.0 Specification, §3.7.2.1 and §3.9.3 (normalTexture).
"""

from __future__ import annotations

import numpy as np

from faceskin.errors import InputError
from faceskin.geometry.pushpull import fill_holes
from faceskin.geometry.uv_raster import rasterize_uv
from faceskin.model.mesh import TriMesh

__all__ = ["object_from_tangent_normals", "tangent_frames_at_texels", "tangent_space_normal_map", "vertex_tangents"]


def _unit(v: np.ndarray, fallback=(0.0, 0.0, 1.0)) -> np.ndarray:
    length = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(length > 1e-12, v / np.where(length > 1e-12, length, 1.0), np.asarray(fallback, float))


def vertex_tangents(mesh: TriMesh, normals=None) -> np.ndarray:
    """Per-vertex glTF tangents ``(x, y, z, w)`` from the uv derivatives (module docstring).

    Parameters
    ----------
    mesh : TriMesh
        With uvs (glTF convention, v down).
    normals : (V, 3) array_like, optional
        Unit vertex normals the tangents are made orthogonal to; default
        :meth:`TriMesh.vertex_normals`.

    Returns
    -------
    (V, 4) float64 ndarray
        ``xyz`` unit and orthogonal to the normal, ``w = +-1``. Vertices of
        degenerate uv triangles only get an arbitrary tangent orthogonal to
        their normal (``w = 1``).

    Examples
    --------
    A unit square facing +z, uv (0, 0) at its top-left corner: the tangent is
    +x (increasing u) and ``w N x T = +y`` points up the image.

    >>> quad = TriMesh(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float),
    ...                np.array([[0, 1, 2], [0, 2, 3]]), np.array([[0, 1], [1, 1], [1, 0], [0, 0]], float))
    >>> vertex_tangents(quad)[0].tolist()
    [1.0, 0.0, 0.0, 1.0]
    """
    if mesh.uvs is None:
        raise InputError(f"{mesh.name}: the mesh has no uvs, so it has no tangent frames")
    n = _unit(np.asarray(mesh.vertex_normals() if normals is None else normals, float))
    f = mesh.faces
    p, uv = mesh.vertices[f], mesh.uvs[f]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d1, d2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    ok = np.abs(det) > 1e-20
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)[:, None]
    dpdu = (d2[:, 1:2] * e1 - d1[:, 1:2] * e2) * inv
    dpdv = (-d2[:, 0:1] * e1 + d1[:, 0:1] * e2) * inv
    # weight by area: |det| * |dp/du| scales with area / uv area; use the unit derivatives times the area
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)[:, None]
    tu = _unit(dpdu) * area * ok[:, None]
    tv = _unit(dpdv) * area * ok[:, None]
    t_acc = np.zeros_like(mesh.vertices)
    b_acc = np.zeros_like(mesh.vertices)
    for k in range(3):
        np.add.at(t_acc, f[:, k], tu)
        np.add.at(b_acc, f[:, k], tv)
    t = t_acc - n * np.sum(n * t_acc, axis=1, keepdims=True)
    # fallback tangent for vertices without uv derivatives: any vector orthogonal to n
    other = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    fallback = np.cross(n, other)
    bad = np.linalg.norm(t, axis=1) < 1e-9 * np.maximum(np.linalg.norm(t_acc, axis=1), 1e-30)
    bad |= np.linalg.norm(t_acc, axis=1) == 0
    t = np.where(bad[:, None], fallback, t)
    t = _unit(t)
    # B = w (N x T) must point along -dp/dv (glTF's v runs down the image)
    w = np.where(np.sum(np.cross(n, t) * -b_acc, axis=1) < 0.0, -1.0, 1.0)
    return np.concatenate([t, w[:, None]], axis=1)


def tangent_frames_at_texels(mesh: TriMesh, size: int, normals=None, tangents=None):
    """The per-fragment frame ``M = [T_i, w (N_i x T_i), N_i]`` a viewer builds, at every texel centre.

    Parameters
    ----------
    mesh : TriMesh
    size : int
        Texture size.
    normals : (V, 3) array_like, optional
        Default :meth:`TriMesh.vertex_normals`.
    tangents : (V, 4) array_like, optional
        Default :func:`vertex_tangents`.

    Returns
    -------
    frames : (size, size, 3, 3) float64 ndarray
        Columns ``T, B, N`` (NaN where no triangle covers the texel).
    covered : (size, size) bool ndarray
    """
    n = _unit(np.asarray(mesh.vertex_normals() if normals is None else normals, float))
    tg = np.asarray(vertex_tangents(mesh, n) if tangents is None else tangents, float)
    face, bary, _ = rasterize_uv(mesh, size)
    covered = face >= 0
    fi = face[covered]
    b1, b2 = bary[covered, 0:1], bary[covered, 1:2]
    b0 = 1.0 - b1 - b2
    corners = mesh.faces[fi]

    def interp(a):
        return b0 * a[corners[:, 0]] + b1 * a[corners[:, 1]] + b2 * a[corners[:, 2]]

    ni = _unit(interp(n))
    ti = _unit(interp(tg[:, :3]), fallback=(1.0, 0.0, 0.0))
    w = np.where(interp(tg[:, 3:4]) < 0.0, -1.0, 1.0)  # w is constant per triangle for a consistent uv chart
    bi = w * np.cross(ni, ti)
    frames = np.full((size, size, 3, 3), np.nan)
    frames[covered] = np.stack([ti, bi, ni], axis=2)
    return frames, covered


def tangent_space_normal_map(mesh: TriMesh, normal_map, normals=None, tangents=None) -> np.ndarray:
    """Object-space normal map -> tangent-space normal map in the frames of :func:`tangent_frames_at_texels`.

    Parameters
    ----------
    mesh : TriMesh
    normal_map : (S, S, 3) array_like
        Unit object-space normals (the model's ``normal`` map).
    normals, tangents : optional
        Vertex frames (defaults as in :func:`tangent_frames_at_texels`).

    Returns
    -------
    (S, S, 3) float64 ndarray
        Unit tangent-space normals with ``z > 0`` (clamped to ``z >= 0.01``
        where the map leans past the interpolated tangent plane), push-pull
        filled outside the uv charts. Encode as ``(n_t + 1) / 2``.
    """
    nm = np.asarray(normal_map, float)
    if nm.ndim != 3 or nm.shape[2] != 3 or nm.shape[0] != nm.shape[1]:
        raise InputError(f"normal map must be (S, S, 3), got {nm.shape}")
    frames, covered = tangent_frames_at_texels(mesh, nm.shape[0], normals, tangents)
    nt = np.zeros(nm.shape)
    m = frames[covered]
    ok = np.abs(np.linalg.det(m)) > 1e-9
    local = np.zeros((m.shape[0], 3))
    local[:, 2] = 1.0
    local[ok] = np.linalg.solve(m[ok], _unit(nm[covered][ok])[..., None])[..., 0]
    local = _unit(local)
    local[:, 2] = np.maximum(local[:, 2], 0.01)
    nt[covered] = _unit(local)
    if covered.any() and not covered.all():
        nt = fill_holes(nt, covered)
    elif not covered.any():
        nt[..., 2] = 1.0
    return _unit(nt)


def object_from_tangent_normals(frames, tangent_normals) -> np.ndarray:
    """What a viewer computes: ``normalize(M n_t)`` per texel (the inverse of :func:`tangent_space_normal_map`).

    Parameters
    ----------
    frames : (..., 3, 3) array_like
        Columns ``T, B, N`` (:func:`tangent_frames_at_texels`).
    tangent_normals : (..., 3) array_like
        Tangent-space normals (decoded ``2 c - 1``; renormalised here).

    Returns
    -------
    (..., 3) float64 ndarray, unit
    """
    m = np.asarray(frames, float)
    nt = _unit(np.asarray(tangent_normals, float))
    return _unit(np.einsum("...ij,...j->...i", m, nt))
