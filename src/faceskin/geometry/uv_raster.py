"""Rasterising a mesh's uv triangles into a texture: the triangle and barycentrics behind each texel.

One rasteriser for everything that maps texels to the surface: the texel
surfels (:func:`faceskin.geometry.surfels.surfels_from_texture`) and the
texture-space diffusion's stretch map
(:func:`faceskin.render.diffusion.stretch_map`), so that a texel's surfel
and its stretch come from the same triangle.

Texel convention (ARCHITECTURE.md, glTF): texel ``(row, col)`` covers
``u in [col, col + 1) / size``, ``v in [row, row + 1) / size``; its centre is
``((col + 0.5) / size, (row + 0.5) / size)``; row 0 is the top (v = 0).

A texel belongs to the triangle whose uv image contains its centre, decided
with edge functions ``w_k`` (twice the signed area opposite corner ``k``).
A centre exactly on an edge belongs to one triangle only: the one that
traverses the edge with ``dy > 0`` (or ``dy == 0, dx > 0``) once the
triangle is positively oriented (a top-left-like rule, Pineda 1988); a
shared edge is traversed in opposite directions by its two triangles and
evaluated from the same endpoint by both, so their edge functions are exact
negatives and no centre is lost or claimed twice by rounding.  Where uv
triangles overlap, the first in face order keeps the texel.

References
----------
.. [1] J. Pineda, "A Parallel Algorithm for Polygon Rasterization",
   SIGGRAPH 1988 (edge functions).
"""

from __future__ import annotations

import numba
import numpy as np

from faceskin.errors import InputError
from faceskin.geometry.topology import check_mesh
from faceskin.model.mesh import TriMesh

__all__ = ["check_texture_size", "rasterize_uv", "uv_jacobians"]


def uv_jacobians(mesh: TriMesh, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Each triangle's Jacobian ``dP/d(u, v)`` of its uv-to-surface map, in mm per texel of a ``size`` map.

    ``J = E D^-1`` with ``E = [P1 - P0, P2 - P0]`` (3, 2) and ``D = [t1 - t0,
    t2 - t0]`` (2, 2) the uv edges, divided by ``size``: column 0 is ``T_u``,
    column 1 ``T_v``. Returns ``(jac (F, 3, 2), ok (F,))``; a triangle whose uv
    area is (numerically) zero, ``|det D| <= 1e-18``, has ``ok`` False and a
    zero Jacobian.
    """
    tri = mesh.vertices[mesh.faces]
    t_uv = mesh.uvs[mesh.faces]
    e = np.stack([tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]], axis=2)  # (F, 3, 2)
    duv = np.stack([t_uv[:, 1] - t_uv[:, 0], t_uv[:, 2] - t_uv[:, 0]], axis=2)  # (F, 2, 2)
    det = duv[:, 0, 0] * duv[:, 1, 1] - duv[:, 0, 1] * duv[:, 1, 0]
    ok = np.abs(det) > 1e-18
    inv = np.zeros_like(duv)
    inv[ok, 0, 0] = duv[ok, 1, 1] / det[ok]
    inv[ok, 1, 1] = duv[ok, 0, 0] / det[ok]
    inv[ok, 0, 1] = -duv[ok, 0, 1] / det[ok]
    inv[ok, 1, 0] = -duv[ok, 1, 0] / det[ok]
    return np.einsum("fij,fjk->fik", e, inv) / size, ok


def check_texture_size(size) -> int:
    """``size`` as an int >= 1 (a texture's side in texels); InputError otherwise."""
    if isinstance(size, bool) or int(size) != size or int(size) < 1:
        raise InputError(f"texture size must be a positive integer, got {size!r}")
    return int(size)


def rasterize_uv(mesh: TriMesh, size: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Rasterise the mesh's triangles into a ``size x size`` uv map.

    A texel belongs to the triangle whose uv image contains the texel centre
    (edges shared by two triangles go to exactly one of them: a top-left-like
    tie rule, module docstring). Where uv triangles overlap, the first in face
    order keeps the texel.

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

    Examples
    --------
    The two triangles of a square: every texel once, the centres on the
    shared diagonal included.

    >>> sq = TriMesh(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float),
    ...              np.array([[0, 1, 2], [0, 2, 3]]), np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float))
    >>> face, bary, n_overlap = rasterize_uv(sq, 4)
    >>> int((face >= 0).sum()), n_overlap
    (16, 0)
    """
    check_mesh(mesh, need_uvs=True, what="rasterize_uv")
    size = check_texture_size(size)
    face = np.full((size, size), -1, dtype=np.int64)
    bary = np.full((size, size, 2), np.nan)
    px = np.ascontiguousarray(mesh.uvs * size)  # (u, v) -> (x = col, y = row) in texel units
    n_overlap = _rasterize_kernel(px, mesh.faces, face, bary)
    return face, bary, int(n_overlap)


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
