"""Loop subdivision of a textured triangle mesh (Loop 1987).

The paper refines its ~40k-triangle scan by Loop subdivision to 0.5-1 M
vertices (PAPER.md §2). trimesh's ``subdivide_loop`` and libigl's ``loop``
subdivide positions only, and on a uv-split mesh they would treat every uv
seam as a boundary (a crease in the surface). Here the geometry is subdivided
on the *welded* mesh (seams invisible), and the uvs on the split mesh:

* positions: Loop's rules (Loop 1987, §3; Warren's boundary rules)
    - edge point, interior edge ``(a, b)`` with opposite vertices ``c, d``:
      ``3/8 (a + b) + 1/8 (c + d)``; crease / boundary edge: ``1/2 (a + b)``;
    - vertex point, interior vertex of valence ``n``:
      ``(1 - n beta) v + beta sum(neighbours)``,
      ``beta = (5/8 - (3/8 + 1/4 cos(2 pi / n))^2) / n`` (Loop 1987, the default)
      or Warren's simplification ``beta = 3 / (8 n)`` (``3/16`` for ``n = 3``),
      the choice of libigl's ``igl.loop``, with ``vertex_weights="warren"``;
      crease / boundary vertex (exactly two crease edges): ``3/4 v + 1/8 (b0 + b1)``;
      a corner (one or more than two crease edges) stays put.
  A crease edge is a boundary edge or a non-manifold edge (not 2 faces).
* uvs, ``uv_rule="linear"`` (default): old vertices keep their uv, edge points
  take the mid-point, so each child triangle's uvs are the linear split of its
  parent's (the texture layout does not move, total uv area is preserved);
  ``uv_rule="loop"``: the same Loop rules applied to the uvs on the split
  mesh, where each seam is a boundary (seam uvs stay on the seam's uv curve).

Vertex order: the ``V`` old vertices keep their indices, then one vertex per
unique edge of the split mesh; ``V' = V + E`` and ``F' = 4 F``.
"""

from __future__ import annotations

import numpy as np

from faceskin.errors import InputError
from faceskin.geometry.topology import check_mesh, unique_edges, weld
from faceskin.model.mesh import TriMesh

__all__ = ["loop_subdivide", "subdivide_to"]

_UV_RULES = ("linear", "loop")
_VERTEX_WEIGHTS = ("loop", "warren")


def loop_subdivide(
    mesh: TriMesh, *, iterations: int = 1, uv_rule: str = "linear", vertex_weights: str = "loop"
) -> TriMesh:
    """Loop-subdivide a mesh ``iterations`` times, carrying its uvs.

    Parameters
    ----------
    mesh : TriMesh
        Geometry in mm, uvs optional (split at seams, glTF convention).
    iterations : int, optional
        Number of 1-to-4 splits, default 1.
    uv_rule : {"linear", "loop"}, optional
        How uvs of the new vertices are computed (module docstring).
    vertex_weights : {"loop", "warren"}, optional
        The vertex-point weight ``beta(n)`` (module docstring).

    Returns
    -------
    TriMesh
        ``4**iterations`` times as many triangles.

    Examples
    --------
    >>> import trimesh
    >>> s = trimesh.creation.icosphere(subdivisions=1)
    >>> m = loop_subdivide(TriMesh(s.vertices, s.faces))
    >>> m.n_vertices, m.n_faces
    (162, 320)
    """
    check_mesh(mesh, what="Loop subdivision")
    iterations = int(iterations)
    if iterations < 0:
        raise InputError(f"iterations must be >= 0, got {iterations}")
    if uv_rule not in _UV_RULES:
        raise InputError(f"uv_rule must be one of {_UV_RULES}, got {uv_rule!r}")
    if vertex_weights not in _VERTEX_WEIGHTS:
        raise InputError(f"vertex_weights must be one of {_VERTEX_WEIGHTS}, got {vertex_weights!r}")
    if mesh.uvs is not None:
        check_mesh(mesh, need_uvs=True, what="Loop subdivision")
    out = mesh
    for _ in range(iterations):
        out = _loop_once(out, uv_rule, vertex_weights)
    return out


def subdivide_to(
    mesh: TriMesh,
    n_vertices: int,
    *,
    uv_rule: str = "linear",
    vertex_weights: str = "loop",
    max_iterations: int = 10,
) -> TriMesh:
    """Loop-subdivide until the mesh has at least ``n_vertices`` vertices.

    Parameters
    ----------
    mesh : TriMesh
    n_vertices : int
        Target vertex count (the paper: 0.5-1 M).
    uv_rule : {"linear", "loop"}, optional
    vertex_weights : {"loop", "warren"}, optional
        See :func:`loop_subdivide`.
    max_iterations : int, optional
        Give up (InputError) if the target needs more splits than this (each
        split multiplies the vertex count by about 4).

    Returns
    -------
    TriMesh
        The first subdivision level with ``n_vertices`` or more vertices (the
        input itself if it already has enough).
    """
    check_mesh(mesh, what="Loop subdivision")
    n_vertices = int(n_vertices)
    if n_vertices < 0:
        raise InputError(f"n_vertices must be >= 0, got {n_vertices}")
    out = mesh
    for _ in range(int(max_iterations)):
        if out.n_vertices >= n_vertices:
            return out
        out = loop_subdivide(out, uv_rule=uv_rule, vertex_weights=vertex_weights)
    if out.n_vertices >= n_vertices:
        return out
    raise InputError(
        f"{n_vertices} vertices need more than max_iterations={max_iterations} Loop subdivisions "
        f"of mesh '{mesh.name}' ({mesh.n_vertices} vertices)"
    )


def _loop_once(mesh: TriMesh, uv_rule: str, vertex_weights: str) -> TriMesh:
    faces = mesh.faces
    n_v = mesh.n_vertices
    # split-mesh edges: one new vertex each
    edges, he = unique_edges(faces, n_v)
    # geometry on the welded mesh (seams are interior edges there)
    welded, w = weld(mesh)
    wv, we = _loop_rules(welded.vertices, welded.faces, vertex_weights)
    vertices = np.empty((n_v + edges.shape[0], 3))
    vertices[:n_v] = wv[w]
    # each split edge's welded edge
    w_edges, _ = unique_edges(welded.faces, welded.n_vertices)
    a, b = np.minimum(w[edges[:, 0]], w[edges[:, 1]]), np.maximum(w[edges[:, 0]], w[edges[:, 1]])
    key = w_edges[:, 0] * welded.n_vertices + w_edges[:, 1]
    pos = np.searchsorted(key, a * welded.n_vertices + b)
    vertices[n_v:] = we[pos]

    uvs = None
    if mesh.uvs is not None:
        if uv_rule == "linear":
            uv_v = mesh.uvs
            uv_e = 0.5 * (mesh.uvs[edges[:, 0]] + mesh.uvs[edges[:, 1]])
        else:
            uv_v, uv_e = _loop_rules(mesh.uvs, faces, vertex_weights)
        uvs = np.concatenate([uv_v, uv_e])

    # 1-to-4 split; corner k's edge to corner k+1 is he[:, k]
    e01, e12, e20 = (he[:, k] + n_v for k in range(3))
    v0, v1, v2 = faces[:, 0], faces[:, 1], faces[:, 2]
    new_faces = np.concatenate(
        [
            np.stack([v0, e01, e20], axis=1),
            np.stack([v1, e12, e01], axis=1),
            np.stack([v2, e20, e12], axis=1),
            np.stack([e01, e12, e20], axis=1),
        ]
    )
    return TriMesh(vertices, new_faces, uvs, name=mesh.name)


def _loop_rules(x: np.ndarray, faces: np.ndarray, vertex_weights: str) -> tuple[np.ndarray, np.ndarray]:
    """Loop's vertex and edge points of attribute ``x`` (V, C) on the connectivity ``faces``.

    Returns ``(vertex_points (V, C), edge_points (E, C))`` with edges in the order of
    :func:`unique_edges`.
    """
    n_v = x.shape[0]
    edges, he = unique_edges(faces, n_v)
    n_e = edges.shape[0]
    c = x.shape[1]
    # faces per edge, and the sum of the vertices opposite each edge
    n_faces_e = np.bincount(he.ravel(), minlength=n_e)
    opposite = np.roll(faces, -2, axis=1)  # corner k+2 is opposite the edge (k, k+1)
    opp_sum = np.zeros((n_e, c))
    for k in range(c):
        opp_sum[:, k] = np.bincount(he.ravel(), weights=x[opposite.ravel(), k], minlength=n_e)
    xa, xb = x[edges[:, 0]], x[edges[:, 1]]
    interior_e = n_faces_e == 2
    edge_points = np.where(interior_e[:, None], 0.375 * (xa + xb) + 0.125 * opp_sum, 0.5 * (xa + xb))

    # vertex points: valence and neighbour sums over all edges, and over crease edges only
    ends = edges.ravel()
    other = edges[:, ::-1].ravel()
    valence = np.bincount(ends, minlength=n_v)
    crease_e = np.repeat(~interior_e, 2)
    n_crease = np.bincount(ends, weights=crease_e, minlength=n_v).astype(np.int64)
    nb_sum = np.zeros((n_v, c))
    crease_sum = np.zeros((n_v, c))
    for k in range(c):
        nb_sum[:, k] = np.bincount(ends, weights=x[other, k], minlength=n_v)
        crease_sum[:, k] = np.bincount(ends, weights=x[other, k] * crease_e, minlength=n_v)
    n = np.maximum(valence, 1).astype(np.float64)
    if vertex_weights == "loop":
        beta = (0.625 - (0.375 + 0.25 * np.cos(2.0 * np.pi / n)) ** 2) / n  # Loop 1987
    else:
        beta = np.where(n == 3, 3.0 / 16.0, 3.0 / (8.0 * n))  # Warren 1995
    interior_pts = (1.0 - n * beta)[:, None] * x + beta[:, None] * nb_sum
    crease_pts = 0.75 * x + 0.125 * crease_sum
    vertex_points = np.where(
        (n_crease == 0)[:, None] & (valence > 0)[:, None],
        interior_pts,
        np.where((n_crease == 2)[:, None], crease_pts, x),
    )
    return vertex_points, edge_points
