"""Mesh connectivity helpers: welding uv-split vertices, edges, sub-meshes, components.

A :class:`~faceskin.model.mesh.TriMesh` with uvs is split at uv seams: a 3D
point on a seam appears as several vertices with the same position and
different uvs. Geometry operations that must not see the seams
(subdivision, the disk-topology test of a parameterisation) work on the
*welded* mesh, where vertices with bit-identical positions are merged.
"""

from __future__ import annotations

import numba
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components as _cc

from faceskin.errors import GeometryError, InputError
from faceskin.model.mesh import TriMesh

__all__ = [
    "check_mesh",
    "connected_components",
    "largest_component",
    "mesh_normals",
    "position_groups",
    "smooth_vertex_normals",
    "submesh",
    "unique_edges",
    "weld",
]


def check_mesh(mesh: TriMesh, *, need_uvs: bool = False, what: str = "this operation") -> None:
    """Raise a :class:`GeometryError` if ``mesh`` cannot be used.

    Checks: a TriMesh, (F, 3) faces indexing existing vertices, finite
    coordinates, and uvs of shape (V, 2) when ``need_uvs``.
    """
    if not isinstance(mesh, TriMesh):
        raise InputError(f"{what} needs a TriMesh, got {type(mesh).__name__}")
    name = f"mesh '{mesh.name}'"
    if mesh.vertices.ndim != 2 or mesh.vertices.shape[1] != 3:
        raise GeometryError(f"{name}: vertices must have shape (V, 3), got {mesh.vertices.shape}")
    if mesh.faces.ndim != 2 or mesh.faces.shape[1] != 3:
        raise GeometryError(f"{name}: faces must have shape (F, 3), got {mesh.faces.shape}")
    if mesh.n_faces == 0:
        raise GeometryError(f"{name} has no triangles; {what} needs some")
    if mesh.faces.min() < 0 or mesh.faces.max() >= mesh.n_vertices:
        raise GeometryError(f"{name} has face indices outside [0, {mesh.n_vertices - 1}]")
    if not np.isfinite(mesh.vertices).all():
        raise GeometryError(f"{name} has NaN or infinite vertex coordinates")
    if need_uvs:
        if mesh.uvs is None:
            raise GeometryError(f"{name} has no uvs; {what} needs per-vertex uvs")
        if mesh.uvs.shape != (mesh.n_vertices, 2):
            raise GeometryError(f"{name}: uvs must have shape ({mesh.n_vertices}, 2), got {mesh.uvs.shape}")
        if not np.isfinite(mesh.uvs).all():
            raise GeometryError(f"{name} has NaN or infinite uvs")


def weld(mesh: TriMesh) -> tuple[TriMesh, np.ndarray]:
    """Merge vertices with bit-identical positions (undo the uv-seam split).

    Parameters
    ----------
    mesh : TriMesh

    Returns
    -------
    welded : TriMesh
        Same triangles on the merged vertices, without uvs (they are ambiguous on seams).
        Vertices appear in order of first use by the original vertex list.
    index : (V,) int64 ndarray
        ``welded.vertices[index[i]] == mesh.vertices[i]``.
    """
    index, first = position_groups(mesh.vertices)
    vertices = mesh.vertices[first]
    return TriMesh(vertices, index[mesh.faces], None, name=mesh.name), index


def unique_edges(faces: np.ndarray, n_vertices: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Undirected edges of a triangle list.

    Parameters
    ----------
    faces : (F, 3) int ndarray
    n_vertices : int, optional
        Number of vertices (default ``faces.max() + 1``).

    Returns
    -------
    edges : (E, 2) int64 ndarray
        Sorted pairs ``(a, b)``, ``a <= b``, in lexicographic order.
    halfedge_edge : (F, 3) int64 ndarray
        ``halfedge_edge[f, k]`` is the edge from corner ``k`` to corner ``(k + 1) % 3`` of face ``f``.
    """
    faces = np.asarray(faces, dtype=np.int64)
    n = int(faces.max()) + 1 if n_vertices is None else int(n_vertices)
    a = faces
    b = np.roll(faces, -1, axis=1)
    lo, hi = np.minimum(a, b).ravel(), np.maximum(a, b).ravel()
    key = lo * n + hi
    ukey, inverse = np.unique(key, return_inverse=True)
    edges = np.stack([ukey // n, ukey % n], axis=1)
    return edges, inverse.reshape(faces.shape)


def connected_components(faces: np.ndarray) -> tuple[int, np.ndarray]:
    """Edge-connected components of the triangles.

    Returns
    -------
    n : int
        Number of components.
    label : (F,) int64 ndarray
        Component of each face.
    """
    faces = np.asarray(faces, dtype=np.int64)
    _, he = unique_edges(faces)
    n_f = faces.shape[0]
    # face-edge incidence; faces sharing an edge are adjacent
    inc = sp.csr_matrix((np.ones(he.size), (np.repeat(np.arange(n_f), 3), he.ravel())), shape=(n_f, he.max() + 1))
    n, label = _cc(inc @ inc.T, directed=False)
    return int(n), label.astype(np.int64)


def submesh(mesh: TriMesh, faces: np.ndarray) -> TriMesh:
    """The triangles ``faces`` (a bool mask or indices) on their own vertices (uvs kept)."""
    sel = np.asarray(faces)
    f = mesh.faces[sel]
    used, inverse = np.unique(f, return_inverse=True)
    uvs = None if mesh.uvs is None else mesh.uvs[used]
    return TriMesh(mesh.vertices[used], inverse.reshape(f.shape), uvs, name=mesh.name)


def largest_component(mesh: TriMesh) -> TriMesh:
    """The edge-connected component with the most triangles (ties: the first), as a sub-mesh.

    Components are found on the welded mesh, so uv seams do not cut the surface apart.
    """
    welded, _ = weld(mesh)
    _, label = connected_components(welded.faces)
    return submesh(mesh, label == np.bincount(label).argmax())


def smooth_vertex_normals(mesh: TriMesh) -> np.ndarray:
    """(V, 3) area-weighted unit vertex normals, continuous across uv seams.

    ``TriMesh.vertex_normals`` averages only the triangles that use each
    (split) vertex, so the two copies of a seam vertex get different normals;
    here the average runs over the welded mesh (vertices with bit-identical
    positions share one sum) and is copied back to every copy.
    """
    return mesh_normals(mesh)[1]


def mesh_normals(mesh: TriMesh) -> tuple[np.ndarray, np.ndarray]:
    """Unit triangle normals and :func:`smooth_vertex_normals` in one pass.

    Returns
    -------
    face_normals : (F, 3) float64 ndarray
        As ``TriMesh.face_normals`` (right-hand rule; zero for a degenerate triangle).
    vertex_normals : (V, 3) float64 ndarray
        Sum of the adjacent triangles' ``(p1 - p0) x (p2 - p0)`` (twice the
        area times the normal) over every vertex at the same position,
        normalised (zero where the sum is zero).
    """
    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    group, first = position_groups(v)  # the welded mesh's vertices
    face_n = np.empty((mesh.n_faces, 3))
    vertex_n = np.empty_like(v)
    _normals_kernel(v, np.ascontiguousarray(mesh.faces, dtype=np.int64), group, first.size, face_n, vertex_n)
    return face_n, vertex_n


def position_groups(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Group vertices with bit-identical positions (the welding of :func:`weld`).

    Parameters
    ----------
    vertices : (V, 3) float64 ndarray

    Returns
    -------
    group : (V,) int64 ndarray
        Group of each vertex, numbered in order of first occurrence.
    first : (G,) int64 ndarray
        The first vertex of each group (``group[first] == arange(G)``).
    """
    bits = np.ascontiguousarray(vertices, dtype=np.float64).view(np.int64).reshape(-1, 3)
    group = np.empty(bits.shape[0], dtype=np.int64)
    first = np.empty(bits.shape[0], dtype=np.int64)
    n = _group_kernel(bits, group, first)
    return group, first[:n].copy()


@numba.njit(cache=True, nogil=True)
def _group_kernel(bits, group, first):  # pragma: no cover - numba kernel
    """Open-addressing hash of the three 64-bit patterns of each position; returns the number of groups."""
    n = bits.shape[0]
    size = 1
    while size < 2 * n:
        size *= 2
    table = np.full(size, -1, dtype=np.int64)  # slot -> group
    n_groups = 0
    for i in range(n):
        a, b, c = bits[i, 0], bits[i, 1], bits[i, 2]
        h = (a * 0x9E3779B97F4A7C15) ^ (b * 0xC2B2AE3D27D4EB4F) ^ (c * 0x165667B19E3779F9)
        h ^= h >> 29
        slot = h & (size - 1)
        while True:
            g = table[slot]
            if g < 0:
                table[slot] = n_groups
                first[n_groups] = i
                group[i] = n_groups
                n_groups += 1
                break
            j = first[g]
            if bits[j, 0] == a and bits[j, 1] == b and bits[j, 2] == c:
                group[i] = g
                break
            slot = (slot + 1) & (size - 1)
    return n_groups


@numba.njit(cache=True, nogil=True)
def _normals_kernel(v, faces, group, n_groups, face_n, vertex_n):  # pragma: no cover - numba kernel
    """Triangle normals, then the area-weighted sums per position group (corner 0, 1, 2 in turn), normalised."""
    n_faces = faces.shape[0]
    cross = np.empty((n_faces, 3))
    for f in range(n_faces):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        e1x, e1y, e1z = v[b, 0] - v[a, 0], v[b, 1] - v[a, 1], v[b, 2] - v[a, 2]
        e2x, e2y, e2z = v[c, 0] - v[a, 0], v[c, 1] - v[a, 1], v[c, 2] - v[a, 2]
        cx = e1y * e2z - e1z * e2y
        cy = e1z * e2x - e1x * e2z
        cz = e1x * e2y - e1y * e2x
        cross[f, 0], cross[f, 1], cross[f, 2] = cx, cy, cz
        length = np.sqrt(cx * cx + cy * cy + cz * cz)
        inv = 1.0 / length if length > 0.0 else 1.0
        face_n[f, 0], face_n[f, 1], face_n[f, 2] = cx * inv, cy * inv, cz * inv
    acc = np.zeros((n_groups, 3))
    for k in range(3):
        for f in range(n_faces):
            g = group[faces[f, k]]
            acc[g, 0] += cross[f, 0]
            acc[g, 1] += cross[f, 1]
            acc[g, 2] += cross[f, 2]
    for i in range(v.shape[0]):
        g = group[i]
        x, y, z = acc[g, 0], acc[g, 1], acc[g, 2]
        length = np.sqrt(x * x + y * y + z * z)
        inv = 1.0 / length if length > 0.0 else 1.0
        vertex_n[i, 0], vertex_n[i, 1], vertex_n[i, 2] = x * inv, y * inv, z * inv
