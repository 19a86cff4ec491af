"""Surfels: the point samples of the face surface (PAPER.md §2).

The paper stores its subdivided scan as an unstructured list of surfels; each
carries a position, a normal, the area it stands for and its texture
coordinate. Two ways to make them:

* :func:`surfels_from_mesh` -- one surfel per vertex (the paper's choice after
  Loop subdivision);
* :func:`surfels_from_texture` -- one surfel per texel of a ``size x size`` uv
  map that a triangle covers. The returned texel indices are the map between
  surface samples and textures used by the renderer and the fitter
  (``texture[row, col] = value_of_surfel``).

Texel convention (ARCHITECTURE.md, glTF): texel ``(row, col)`` covers
``u in [col, col + 1) / size``, ``v in [row, row + 1) / size``; its centre is
``((col + 0.5) / size, (row + 0.5) / size)``; row 0 is the top (v = 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numba
import numpy as np

from faceskin.errors import GeometryError, InputError
from faceskin.geometry.raycast import interpolate
from faceskin.geometry.topology import check_mesh, smooth_vertex_normals
from faceskin.model.mesh import TriMesh

__all__ = ["Surfels", "rasterize_uv", "surfels_from_mesh", "surfels_from_texture"]

_AREA_RULES = ("barycentric", "voronoi")


@dataclass(eq=False)
class Surfels:
    """An unstructured list of oriented surface samples.

    Attributes
    ----------
    position : (N, 3) float64 ndarray, mm
    normal : (N, 3) float64 ndarray, unit, outward
    area : (N,) float64 ndarray, mm^2
        Surface area each surfel stands for; the areas sum to the sampled area.
    uv : (N, 2) float64 ndarray
        Texture coordinate (glTF convention); NaN when the mesh has no uvs.
    face : (N,) int64 ndarray
        Source triangle of the mesh the surfel lies on.
    bary : (N, 2) float64 ndarray
        Position within ``face`` as Embree barycentrics ``(u, v)`` (weights
        ``1 - u - v, u, v`` of the triangle's corners 0, 1, 2), so per-vertex
        data can be interpolated with :func:`faceskin.geometry.raycast.interpolate`.
    """

    position: np.ndarray
    normal: np.ndarray
    area: np.ndarray
    uv: np.ndarray
    face: np.ndarray
    bary: np.ndarray

    def __len__(self) -> int:
        return int(self.position.shape[0])

    def subset(self, index: np.ndarray) -> Surfels:
        """The surfels selected by ``index`` (a bool mask or integer indices)."""
        return Surfels(
            position=self.position[index],
            normal=self.normal[index],
            area=self.area[index],
            uv=self.uv[index],
            face=self.face[index],
            bary=self.bary[index],
        )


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


def rasterize_uv(mesh: TriMesh, size: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Rasterise the mesh's triangles into a ``size x size`` uv map.

    A texel belongs to the triangle whose uv image contains the texel centre
    (edges shared by two triangles go to exactly one of them: a top-left-like
    tie rule). Where uv triangles overlap, the first in face order keeps the texel.

    Parameters
    ----------
    mesh : TriMesh
        With uvs (glTF convention); uvs outside [0, 1] are clipped away.
    size : int
        Texture resolution.

    Returns
    -------
    face : (size, size) int64 ndarray
        Triangle covering each texel, -1 where none.
    bary : (size, size, 2) float64 ndarray
        Embree barycentrics ``(u, v)`` of the texel centre in that triangle (NaN where none).
    n_overlap : int
        Texel centres claimed by more than one triangle (0 for a bijective uv map).
    """
    check_mesh(mesh, need_uvs=True, what="rasterize_uv")
    size = _check_size(size)
    face = np.full((size, size), -1, dtype=np.int64)
    bary = np.full((size, size, 2), np.nan)
    px = np.ascontiguousarray(mesh.uvs * size)  # (u, v) -> (x = col, y = row) in texel units
    n_overlap = _rasterize_kernel(px, mesh.faces, face, bary)
    return face, bary, int(n_overlap)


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
    size = _check_size(size)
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


def _check_size(size) -> int:
    if isinstance(size, bool) or int(size) != size or int(size) < 1:
        raise InputError(f"texture size must be a positive integer, got {size!r}")
    return int(size)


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


@numba.njit(cache=True)
def _owns(w: float, ex: float, ey: float) -> bool:  # pragma: no cover - numba kernel
    """Tie rule: a centre on an edge belongs to the triangle that traverses it with (ey > 0) or (ey == 0, ex > 0).

    The neighbour traverses the shared edge in the opposite direction, so exactly one of the two owns it.
    """
    if w > 0.0:
        return True
    if w < 0.0:
        return False
    return ey > 0.0 or (ey == 0.0 and ex > 0.0)


@numba.njit(cache=True)
def _edge(xa: float, ya: float, xb: float, yb: float, x: float, y: float) -> float:  # pragma: no cover
    """Edge function of a -> b at (x, y), evaluated from the lexicographically smaller endpoint.

    A shared edge is traversed in opposite directions by its two triangles;
    evaluating it the same way for both makes their values exact negatives, so
    no texel centre is lost or claimed twice by rounding.
    """
    if xa > xb or (xa == xb and ya > yb):
        return -((xa - xb) * (y - yb) - (ya - yb) * (x - xb))
    return (xb - xa) * (y - ya) - (yb - ya) * (x - xa)


@numba.njit(cache=True)
def _rasterize_kernel(px, faces, face_img, bary_img):  # pragma: no cover - numba kernel
    """Scan-convert uv triangles (texel units) with edge functions; first triangle wins a texel."""
    size = face_img.shape[0]
    n_overlap = 0
    for f in range(faces.shape[0]):
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        x0, y0 = px[i0, 0], px[i0, 1]
        x1, y1 = px[i1, 0], px[i1, 1]
        x2, y2 = px[i2, 0], px[i2, 1]
        area2 = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if area2 == 0.0:
            continue
        swap = area2 < 0.0
        if swap:  # make the triangle positively oriented; remember to swap barycentrics back
            x1, y1, x2, y2 = x2, y2, x1, y1
            area2 = -area2
        c_lo = max(int(np.ceil(min(x0, x1, x2) - 0.5)), 0)
        c_hi = min(int(np.floor(max(x0, x1, x2) - 0.5)), size - 1)
        r_lo = max(int(np.ceil(min(y0, y1, y2) - 0.5)), 0)
        r_hi = min(int(np.floor(max(y0, y1, y2) - 0.5)), size - 1)
        for r in range(r_lo, r_hi + 1):
            py = r + 0.5
            for c in range(c_lo, c_hi + 1):
                qx = c + 0.5
                # edge functions: w_k is twice the signed area opposite corner k
                w0 = _edge(x1, y1, x2, y2, qx, py)
                w1 = _edge(x2, y2, x0, y0, qx, py)
                w2 = _edge(x0, y0, x1, y1, qx, py)
                if not (_owns(w0, x2 - x1, y2 - y1) and _owns(w1, x0 - x2, y0 - y2) and _owns(w2, x1 - x0, y1 - y0)):
                    continue
                if face_img[r, c] >= 0:
                    n_overlap += 1
                    continue
                l1 = w1 / area2
                l2 = w2 / area2
                face_img[r, c] = f
                if swap:
                    bary_img[r, c, 0] = l2
                    bary_img[r, c, 1] = l1
                else:
                    bary_img[r, c, 0] = l1
                    bary_img[r, c, 1] = l2
    return n_overlap
