"""Surfels: the point samples of the face surface (PAPER.md §2).

The paper stores its subdivided scan as an unstructured list of surfels; each
carries a position, a normal, the area it stands for and its texture
coordinate (:class:`faceskin.model.surfels.Surfels`). Two ways to make them:

* :func:`surfels_from_mesh` -- one surfel per vertex (the paper's choice after
  Loop subdivision);
* :func:`surfels_from_texture` -- one surfel per texel of a ``size x size`` uv
  map that a triangle covers (:func:`faceskin.geometry.uv_raster.rasterize_uv`).
  The returned texel indices are the map between surface samples and
  textures used by the renderer and the fitter
  (``texture[row, col] = value_of_surfel``).

Texel convention (ARCHITECTURE.md, glTF): texel ``(row, col)`` covers
``u in [col, col + 1) / size``, ``v in [row, row + 1) / size``; its centre is
``((col + 0.5) / size, (row + 0.5) / size)``; row 0 is the top (v = 0).
"""

from __future__ import annotations

import igl
import numpy as np

from faceskin.errors import GeometryError, InputError
from faceskin.geometry.raycast import interpolate
from faceskin.geometry.topology import check_mesh, smooth_vertex_normals
from faceskin.geometry.uv_raster import check_texture_size, rasterize_uv
from faceskin.model.mesh import TriMesh
from faceskin.model.surfels import Surfels

__all__ = ["surfels_from_mesh", "surfels_from_texture"]

_AREA_RULES = ("barycentric", "voronoi")


def surfels_from_mesh(mesh: TriMesh, *, area: str = "barycentric", normals: np.ndarray | None = None) -> Surfels:
    """One surfel per vertex.

    Parameters
    ----------
    mesh : TriMesh
        Geometry in mm (uvs optional). Unreferenced vertices get zero area.
    area : {"barycentric", "voronoi"}, optional
        ``"barycentric"``: a third of the area of every incident triangle;
        ``"voronoi"``: the mixed Voronoi area of Meyer et al. 2003 (libigl
        ``massmatrix``, Voronoi type). Both partition the surface, so the
        areas sum to the mesh area.
    normals : (V, 3) ndarray, optional
        Vertex normals; default: area weighted, continuous across uv seams.

    Returns
    -------
    Surfels
        ``len == mesh.n_vertices``; ``face`` is one triangle using the vertex
        (the first in face order; -1 for an unreferenced vertex).
    """
    check_mesh(mesh, what="surfels_from_mesh")
    if area not in _AREA_RULES:
        raise InputError(f"area must be one of {_AREA_RULES}, got {area!r}")
    normal = _vertex_normals(mesh, normals)
    n_v = mesh.n_vertices
    if area == "barycentric":
        a = np.bincount(mesh.faces.ravel(), weights=np.repeat(mesh.face_areas() / 3.0, 3), minlength=n_v)
    else:
        m = igl.massmatrix(mesh.vertices, mesh.faces, igl.MASSMATRIX_TYPE_VORONOI)
        a = np.asarray(m.diagonal(), dtype=np.float64)
    # source face: the first triangle using each vertex, and the vertex's corner in it
    flat = mesh.faces.ravel()
    order = np.argsort(flat, kind="stable")
    first = np.full(n_v, -1, dtype=np.int64)
    used, start = np.unique(flat[order], return_index=True)
    first[used] = order[start]
    face = np.where(first >= 0, first // 3, -1)
    corner = np.where(first >= 0, first % 3, 0)
    bary = np.zeros((n_v, 2))
    bary[corner == 1, 0] = 1.0
    bary[corner == 2, 1] = 1.0
    uv = np.full((n_v, 2), np.nan) if mesh.uvs is None else mesh.uvs.copy()
    return Surfels(position=mesh.vertices.copy(), normal=normal, area=a, uv=uv, face=face, bary=bary)


def surfels_from_texture(
    mesh: TriMesh, size: int, *, normals: np.ndarray | None = None
) -> tuple[Surfels, np.ndarray]:
    """One surfel per texel of a ``size x size`` uv map that the mesh covers.

    Parameters
    ----------
    mesh : TriMesh
        Geometry in mm with uvs (glTF convention).
    size : int
        Texture resolution (e.g. 1024; the paper: 2048).
    normals : (V, 3) ndarray, optional
        Vertex normals; default: area weighted, continuous across uv seams.

    Returns
    -------
    surfels : Surfels
        Position and normal by barycentric interpolation at the texel centre
        (the normal renormalised); ``uv`` is the texel centre; ``area`` is the
        3D area the texel covers, ``(A_3d / A_uv) / size^2`` of its triangle
        (the triangle's affine uv-to-surface map has constant Jacobian).
    texels : (N, 2) int64 ndarray
        ``(row, col)`` of each surfel's texel, in row-major order.

    Notes
    -----
    The areas sum to ``sum_f A_3d(f) * n_f / (A_uv(f) size^2)`` where ``n_f``
    is the number of texel centres inside triangle ``f``: the mesh area up to
    the rasterisation error of the chart boundaries (relative error of order
    ``perimeter_uv / (area_uv * size)``). Raises GeometryError if no texel is covered.
    """
    check_mesh(mesh, need_uvs=True, what="surfels_from_texture")
    size = check_texture_size(size)
    normal_v = _vertex_normals(mesh, normals)
    face_img, bary_img, _ = rasterize_uv(mesh, size)
    rows, cols = np.nonzero(face_img >= 0)
    if rows.size == 0:
        raise GeometryError(
            f"mesh '{mesh.name}': no texel centre of a {size}x{size} map lies inside a uv triangle "
            "(uvs outside [0, 1] or degenerate)"
        )
    face = face_img[rows, cols]
    bary = bary_img[rows, cols]
    position = interpolate(mesh.faces, face, bary, mesh.vertices)
    normal = interpolate(mesh.faces, face, bary, normal_v)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    uv = np.stack([(cols + 0.5) / size, (rows + 0.5) / size], axis=1)
    t_uv = mesh.uvs[mesh.faces]
    area_uv = 0.5 * np.abs(
        (t_uv[:, 1, 0] - t_uv[:, 0, 0]) * (t_uv[:, 2, 1] - t_uv[:, 0, 1])
        - (t_uv[:, 2, 0] - t_uv[:, 0, 0]) * (t_uv[:, 1, 1] - t_uv[:, 0, 1])
    )
    jac = mesh.face_areas()[face] / area_uv[face]  # mm^2 per unit uv area
    surfels = Surfels(position=position, normal=normal, area=jac / size**2, uv=uv, face=face, bary=bary)
    return surfels, np.stack([rows, cols], axis=1).astype(np.int64)


def _vertex_normals(mesh: TriMesh, normals) -> np.ndarray:
    if normals is None:
        return smooth_vertex_normals(mesh)
    n = np.asarray(normals, dtype=np.float64)
    if n.shape != (mesh.n_vertices, 3):
        raise InputError(f"normals must have shape ({mesh.n_vertices}, 3), got {n.shape}")
    length = np.linalg.norm(n, axis=1, keepdims=True)
    if not (length > 0).all():
        raise InputError("normals must be non-zero")
    return n / length
