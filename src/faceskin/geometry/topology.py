"""Mesh connectivity helpers: welding uv-split vertices, edges, sub-meshes, components.

A :class:`~faceskin.model.mesh.TriMesh` with uvs is split at uv seams: a 3D
point on a seam appears as several vertices with the same position and
different uvs. Geometry operations that must not see the seams
(subdivision, the disk-topology test of a parameterisation) work on the
*welded* mesh, where vertices with bit-identical positions are merged.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components as _cc

from faceskin.errors import GeometryError, InputError
from faceskin.model.mesh import TriMesh

__all__ = [
    "check_mesh",
    "connected_components",
    "largest_component",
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
    _, first, inverse = np.unique(mesh.vertices, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    # renumber so welded vertices keep the order of their first original occurrence
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    index = rank[inverse]
    vertices = mesh.vertices[first[order]]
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
    here the average runs over the welded mesh and is copied back to every copy.
    """
    welded, index = weld(mesh)
    return welded.vertex_normals()[index]
