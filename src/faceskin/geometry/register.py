"""Registration of one surface onto another by feature points: similarity, thin-plate warp, closest points, map transfer.

The paper brings every face into one uv space by 20 feature points and RBF
interpolation (Weyrich et al. 2006 §10, PAPER.md §7). This module holds the
parts that need no particular face model; :mod:`faceskin.synth.ict_register`
uses them with the ICT Face Model Light as the template.

1. :func:`similarity_transform`: the least-squares similarity
   ``y ~ s R x + t`` between two point sets (Umeyama 1991): ``R = U diag(1, 1,
   det(U V^T)) V^T`` from the SVD ``U S V^T`` of the cross-covariance
   ``Sigma = (1/n) sum (y - ybar)(x - xbar)^T``, ``s = trace(diag(...) S) /
   var(x)``, ``t = ybar - s R xbar``.
2. :class:`LandmarkWarp`: a thin-plate spline displacement field
   ``d(x) = sum_i a_i phi(|x - x_i|) + A x + b`` with ``phi(r) = r^2 log r``
   (scipy's ``RBFInterpolator``, ``kernel="thin_plate_spline"``, ``degree=1``:
   the affine term), fitted to the displacements ``y_i - x_i`` of the feature
   points; ``smoothing`` > 0 lets it miss them in exchange for a smoother
   field (Bookstein 1989). ``warp(x) = x + d(x)``.
3. :func:`closest_points`: the closest point of each query point on a mesh
   (libigl's AABB tree, ``igl.point_mesh_squared_distance``), with its
   triangle, Embree-style barycentrics ``(u, v)`` (point ``= (1-u-v) p0 + u p1
   + v p2``) and distance.
4. :func:`texel_correspondence` / :func:`resample_map`: for every texel of a
   target mesh's uv atlas, its 3D point on the target (the triangle and
   barycentrics of :func:`faceskin.geometry.uv_raster.rasterize_uv`), the
   closest point on the source surface, the source uv there; a source map is
   then read there by bilinear lookup. Texels whose closest point is farther
   than ``max_distance_mm`` or whose source normal disagrees with the
   target's by more than ``max_angle_deg`` are outside the chart (the template
   covers more than the scan: the back of the head, the inside of the lips);
   they are filled by push-pull as every faceskin map is outside its charts
   (:func:`faceskin.geometry.pushpull.fill_holes`).

References
----------
.. [1] S. Umeyama, "Least-squares estimation of transformation parameters
   between two point patterns", IEEE PAMI 13(4), 1991.
.. [2] F. L. Bookstein, "Principal warps: thin-plate splines and the
   decomposition of deformations", IEEE PAMI 11(6), 1989.
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np
from scipy.interpolate import RBFInterpolator

from faceskin.errors import GeometryError, InputError
from faceskin.geometry.pushpull import fill_holes
from faceskin.geometry.topology import check_mesh
from faceskin.geometry.uv_raster import rasterize_uv
from faceskin.model.mesh import TriMesh
from faceskin.model.texture import sample_bilinear

__all__ = ["LandmarkWarp", "SurfacePoints", "TexelCorrespondence", "closest_points", "resample_map",
           "similarity_transform", "texel_correspondence"]


def _points(x, name: str, n: int | None = None) -> np.ndarray:
    p = np.asarray(x, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or (n is not None and p.shape[0] != n):
        raise InputError(f"{name} must have shape ({'N' if n is None else n}, 3), got {p.shape}")
    if not np.isfinite(p).all():
        raise InputError(f"{name} has NaN or infinite values")
    return p


def similarity_transform(src, dst, *, weights=None, with_scale: bool = True) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares ``(s, R, t)`` with ``dst ~ s R src + t`` (Umeyama 1991; module docstring, step 1).

    Parameters
    ----------
    src, dst : (N, 3) array_like, N >= 3 points not all on one line
    weights : (N,) array_like, optional
        Non-negative weight of each pair (the means, covariances and variance
        become weighted ones); default all 1.
    with_scale : bool
        False: a rigid motion (``s = 1``).

    Returns
    -------
    s : float, R : (3, 3) rotation (det +1), t : (3,)

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> x = rng.standard_normal((10, 3))
    >>> c, s_ = np.cos(0.3), np.sin(0.3)
    >>> r = np.array([[c, -s_, 0], [s_, c, 0], [0, 0, 1]])
    >>> s, R, t = similarity_transform(x, 2.0 * x @ r.T + [1, 2, 3])
    >>> round(s, 6), bool(np.allclose(R, r)), np.round(t, 6).tolist()
    (2.0, True, [1.0, 2.0, 3.0])
    """
    x = _points(src, "src")
    y = _points(dst, "dst", x.shape[0])
    w = np.ones(x.shape[0]) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape != (x.shape[0],) or not (np.isfinite(w).all() and (w >= 0).all()):
        raise InputError(f"weights must be {x.shape[0]} finite values >= 0")
    if np.count_nonzero(w) < 3:
        raise InputError(f"a similarity needs at least 3 point pairs of weight > 0, got {np.count_nonzero(w)}")
    w = w / w.sum()
    xm, ym = w @ x, w @ y
    xc, yc = x - xm, y - ym
    var_x = float(w @ (xc ** 2).sum(axis=1))
    if var_x <= 0:
        raise InputError("src points coincide: no similarity is defined")
    u, sv, vt = np.linalg.svd((yc * w[:, None]).T @ xc)
    d = np.ones(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        d[2] = -1.0
    rot = u @ np.diag(d) @ vt
    s = float((sv * d).sum() / var_x) if with_scale else 1.0
    return s, rot, ym - s * rot @ xm


class LandmarkWarp:
    """Thin-plate spline warp ``x -> x + d(x)`` taking ``src`` feature points to ``dst`` (module docstring, step 2).

    Parameters
    ----------
    src, dst : (N, 3) array_like, mm
        Corresponding feature points (N >= 5: the affine term has 4 unknowns per axis).
    smoothing : float
        scipy's ``RBFInterpolator`` smoothing (0: exact at the points).
    """

    def __init__(self, src, dst, *, smoothing: float = 0.0):
        x = _points(src, "src")
        y = _points(dst, "dst", x.shape[0])
        if x.shape[0] < 5:
            raise InputError(f"a thin-plate warp in 3D needs at least 5 feature points, got {x.shape[0]}")
        if not np.isfinite(smoothing) or smoothing < 0:
            raise InputError(f"smoothing must be finite and >= 0, got {smoothing!r}")
        self.src, self.dst, self.smoothing = x, y, float(smoothing)
        try:
            self._rbf = RBFInterpolator(x, y - x, kernel="thin_plate_spline", smoothing=self.smoothing, degree=1)
        except (ValueError, np.linalg.LinAlgError) as exc:  # coplanar or repeated points
            raise InputError(f"the feature points do not define a thin-plate warp: {exc}") from None

    def __call__(self, points) -> np.ndarray:
        """(M, 3) warped points."""
        p = _points(points, "points")
        return p + self._rbf(p)

    def residuals(self) -> np.ndarray:
        """(N,) distance, mm, between each warped ``src`` point and its ``dst`` (0 without smoothing)."""
        return np.linalg.norm(self(self.src) - self.dst, axis=1)


@dataclass(eq=False)
class SurfacePoints:
    """Closest points on a mesh (:func:`closest_points`).

    Attributes
    ----------
    position : (N, 3) float64, mm
    face : (N,) int64, the triangle
    bary : (N, 2) float64, Embree barycentrics ``(u, v)`` in that triangle
    distance : (N,) float64, mm, from the query point
    """

    position: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    distance: np.ndarray

    def interpolate(self, mesh: TriMesh, per_vertex) -> np.ndarray:
        """(N, C) barycentric interpolation of a per-vertex attribute (uvs, normals) of ``mesh`` at the points."""
        a = np.asarray(per_vertex, dtype=np.float64)
        corners = a[mesh.faces[self.face]]  # (N, 3, C)
        u, v = self.bary[:, :1], self.bary[:, 1:]
        return (1.0 - u - v) * corners[:, 0] + u * corners[:, 1] + v * corners[:, 2]


def closest_points(mesh: TriMesh, points) -> SurfacePoints:
    """The closest point on ``mesh`` of each of ``points`` (module docstring, step 3).

    Examples
    --------
    >>> sq = TriMesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float), np.array([[0, 1, 2]]))
    >>> c = closest_points(sq, [[0.25, 0.25, 2.0]])
    >>> c.position.round(6).tolist(), c.distance.round(6).tolist(), c.bary.round(6).tolist()
    ([[0.25, 0.25, 0.0]], [2.0], [[0.25, 0.25]])
    """
    check_mesh(mesh, what="closest_points")
    p = _points(points, "points")
    if mesh.n_faces == 0:
        raise GeometryError(f"mesh '{mesh.name}' has no triangles")
    if p.shape[0] == 0:
        return SurfacePoints(np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros(0))
    sq, face, pos = igl.point_mesh_squared_distance(p, mesh.vertices, mesh.faces)
    face = np.asarray(face, dtype=np.int64).reshape(-1)
    pos = np.asarray(pos, dtype=np.float64).reshape(-1, 3)
    tri = mesh.vertices[mesh.faces[face]]
    e1, e2, w = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0], pos - tri[:, 0]
    d11, d12, d22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    w1, w2 = (w * e1).sum(1), (w * e2).sum(1)
    den = d11 * d22 - d12 * d12
    den = np.where(den > 0, den, 1.0)  # degenerate triangle: the corner p0
    bary = np.clip(np.stack([(d22 * w1 - d12 * w2) / den, (d11 * w2 - d12 * w1) / den], axis=1), 0.0, 1.0)
    return SurfacePoints(pos, face, bary, np.sqrt(np.maximum(np.asarray(sq, dtype=np.float64).reshape(-1), 0.0)))


@dataclass(eq=False)
class TexelCorrespondence:
    """Where each texel of a target atlas reads a source map (:func:`texel_correspondence`).

    Attributes
    ----------
    size : int, the target maps' side
    uv : (size, size, 2) float64, the source uv of each texel (NaN where outside)
    inside : (size, size) bool, the texel is in a target chart and reached the source surface
    in_chart : (size, size) bool, the texel is in a target uv chart at all
    distance : (size, size) float64, mm, target point to its closest source point (NaN off the charts)
    """

    size: int
    uv: np.ndarray
    inside: np.ndarray
    in_chart: np.ndarray
    distance: np.ndarray

    def coverage(self, region=None) -> float:
        """Fraction of the charted texels (within ``region``, a (size, size) bool mask) that are inside."""
        m = self.in_chart if region is None else self.in_chart & np.asarray(region, dtype=bool)
        return float(self.inside[m].mean()) if m.any() else 0.0


def texel_correspondence(target: TriMesh, source: TriMesh, size: int, *, max_distance_mm: float = 10.0,
                         max_angle_deg: float = 60.0) -> TexelCorrespondence:
    """For every texel of ``target``'s uv atlas, the source uv behind it (module docstring, step 4).

    Parameters
    ----------
    target : TriMesh with uvs
        The template placed over the source surface (mm); its uvs are the atlas.
    source : TriMesh with uvs
        The surface the maps belong to.
    size : int
        Side of the target maps.
    max_distance_mm, max_angle_deg : float
        A texel whose closest source point is farther, or whose source normal
        turns away from the target's normal by more, is outside.
    """
    check_mesh(target, need_uvs=True, what="texel_correspondence (target)")
    check_mesh(source, need_uvs=True, what="texel_correspondence (source)")
    if not max_distance_mm > 0 or not 0 < max_angle_deg <= 180:
        raise InputError(f"max_distance_mm must be > 0 and max_angle_deg in (0, 180], "
                         f"got {max_distance_mm!r}, {max_angle_deg!r}")
    face, bary, _ = rasterize_uv(target, size)
    in_chart = face >= 0
    sel = np.flatnonzero(in_chart.ravel())
    tp = SurfacePoints(np.zeros((sel.size, 3)), face.ravel()[sel], bary.reshape(-1, 2)[sel], np.zeros(sel.size))
    xyz = tp.interpolate(target, target.vertices)
    t_normal = target.face_normals()[tp.face]
    hit = closest_points(source, xyz)
    s_normal = source.face_normals()[hit.face]
    ok = (hit.distance <= max_distance_mm) & ((t_normal * s_normal).sum(1) >= np.cos(np.radians(max_angle_deg)))
    uv = np.full((size * size, 2), np.nan)
    uv[sel[ok]] = hit.interpolate(source, source.uvs)[ok]
    dist = np.full(size * size, np.nan)
    dist[sel] = hit.distance
    inside = np.zeros(size * size, bool)
    inside[sel[ok]] = True
    return TexelCorrespondence(size, uv.reshape(size, size, 2), inside.reshape(size, size), in_chart,
                               dist.reshape(size, size))


def resample_map(texture, corr: TexelCorrespondence, *, unit_vectors: bool = False) -> np.ndarray:
    """A source map ``(H, W, C)`` read into the target atlas: bilinear at :attr:`TexelCorrespondence.uv`.

    Texels outside are filled by push-pull (module docstring); ``unit_vectors``
    renormalises every texel afterwards (object-space normal maps: the
    target mesh lies on the source surface in the same frame, so an
    object-space normal needs no other change). float32 out.
    """
    tex = np.asarray(texture)
    if tex.ndim != 3:
        raise InputError(f"texture must be (H, W, C), got {tex.shape}")
    out = np.zeros((corr.size * corr.size, tex.shape[2]))
    inside = corr.inside.ravel()
    if not inside.any():
        raise GeometryError("no texel of the target atlas reaches the source surface: nothing to resample")
    out[inside] = sample_bilinear(tex, corr.uv.reshape(-1, 2)[inside])
    out = fill_holes(out.reshape(corr.size, corr.size, -1), corr.inside)
    if unit_vectors:
        length = np.linalg.norm(out, axis=2, keepdims=True)
        out = out / np.where(length > 0, length, 1.0)
    return out.astype(np.float32)
