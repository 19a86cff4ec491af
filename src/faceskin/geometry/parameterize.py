"""uv parameterisation of a disk-like mesh (a cropped face) with libigl.

The paper maps between the face surface and its 2048^2 textures through an
area-preserving parameterisation (Desbrun et al. 2002; PAPER.md §2). Here:

* ``method="slim"`` (default, the area-preserving option): a Tutte embedding
  with mean-value weights onto a circle (Floater 2003: bijective), then
  SLIM (Rabinovich et al. 2017, libigl ``slim_solve``) minimising the
  symmetric Dirichlet energy ``sigma_1^2 + sigma_1^-2 + sigma_2^2 + sigma_2^-2``
  of the Jacobian's singular values with a free boundary. The energy is
  minimal (4) for an isometry, penalises expansion and compression of area
  alike and is infinite for degenerate triangles, so the line search keeps
  the map bijective. (Desbrun's discrete authalic map can have negative
  weights and fold on faces with deep concavities such as eye sockets.)
* ``method="lscm"``: least-squares conformal maps (Levy et al. 2002,
  ``igl.lscm``; equivalent to Desbrun's natural conformal map), free boundary,
  two boundary vertices pinned. Angle preserving, area distorting; not
  guaranteed bijective (``n_flipped`` reports folds).
* ``method="tutte"``: the bijective mean-value embedding onto the circle alone.

The result is rotated (or reflected) to best align with the image axes
(3D +x -> +u, 3D +y -> -v, so the face is upright in a glTF texture), scaled
uniformly into ``[margin, 1 - margin]^2`` and centred.

Distortion (``ParamResult``): per triangle ``r = (A_uv / sum A_uv) / (A_3d / sum A_3d)``;
``area_log_rms`` is the area-weighted RMS of ``log r`` (0 for an authalic map);
``stretch_l2`` is Sander et al. 2001's L2 stretch with uv area scaled to the 3D
area (1 for an isometry).
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from faceskin.errors import GeometryError, InputError
from faceskin.geometry.topology import check_mesh, connected_components, submesh, weld
from faceskin.model.mesh import TriMesh

__all__ = ["ParamResult", "check_disk", "distortion", "parameterize"]

_METHODS = ("slim", "lscm", "tutte")


@dataclass(eq=False)
class ParamResult:
    """A parameterisation and its distortion.

    Attributes
    ----------
    mesh : TriMesh
        The welded input (no seams) with the new uvs in ``[0, 1]^2``.
    vertex_index : (V_in,) int64 ndarray
        Vertex of ``mesh`` for each input vertex (seam copies share one).
    method : str
    n_flipped : int
        Triangles whose uv orientation opposes the majority (0 = bijective locally).
    area_log_rms : float
        Area-weighted RMS of ``log r``, ``r`` the normalised area ratio.
    area_ratio_min, area_ratio_max : float
        Extremes of ``r`` (their quotient is the worst relative area change).
    area_ratio_p01, area_ratio_p99 : float
        1st and 99th area-weighted percentiles of ``r``.
    stretch_l2 : float
        Sander et al. 2001 L2 stretch, uv area normalised to the 3D area (>= 1; 1 = isometric).
    """

    mesh: TriMesh
    vertex_index: np.ndarray
    method: str
    n_flipped: int
    area_log_rms: float
    area_ratio_min: float
    area_ratio_max: float
    area_ratio_p01: float
    area_ratio_p99: float
    stretch_l2: float


def check_disk(mesh: TriMesh) -> TriMesh:
    """Raise GeometryError unless ``mesh`` (welded at uv seams) is a topological disk.

    A disk: one edge-connected component, edge- and vertex-manifold, no
    degenerate triangle, exactly one boundary loop and Euler characteristic
    ``V - E + F = 1``.

    Returns
    -------
    TriMesh
        The welded mesh restricted to referenced vertices (no uvs).
    """
    check_mesh(mesh, what="parameterize")
    welded, _ = weld(mesh)
    welded = submesh(welded, np.ones(welded.n_faces, dtype=bool))
    name = f"mesh '{mesh.name}'"
    area = welded.face_areas()
    if not (area > 0).all():
        raise GeometryError(f"{name} has {(area <= 0).sum()} degenerate (zero-area) triangles; remove them first")
    n_comp, _ = connected_components(welded.faces)
    if n_comp != 1:
        raise GeometryError(f"{name} is not disk-like: it has {n_comp} connected components (keep the largest)")
    if not igl.is_edge_manifold(welded.faces)[0]:
        raise GeometryError(f"{name} is not disk-like: it has non-manifold edges (more than two triangles on an edge)")
    if not igl.is_vertex_manifold(welded.faces).all():
        raise GeometryError(f"{name} is not disk-like: it has non-manifold vertices (fans touching at a point)")
    loops = igl.boundary_loop_all(welded.faces)
    chi = int(igl.euler_characteristic(welded.faces))
    if len(loops) == 0:
        raise GeometryError(
            f"{name} is not disk-like: it is closed (no boundary, Euler characteristic {chi}); "
            "crop it to an open region such as the face first"
        )
    if len(loops) > 1:
        raise GeometryError(
            f"{name} is not disk-like: it has {len(loops)} boundary loops (holes); fill the holes or crop them away"
        )
    if chi != 1:
        raise GeometryError(f"{name} is not disk-like: Euler characteristic {chi} (a disk has 1; the mesh has handles)")
    return welded


def parameterize(
    mesh: TriMesh,
    *,
    method: str = "slim",
    margin: float = 0.02,
    iterations: int = 100,
    tol: float = 1e-4,
    orient: bool = True,
) -> ParamResult:
    """uv-parameterise a disk-like mesh into ``[0, 1]^2``.

    Parameters
    ----------
    mesh : TriMesh
        Geometry in mm; existing uvs are ignored (seams are welded first).
    method : {"slim", "lscm", "tutte"}, optional
        See the module docstring; ``"slim"`` is the area-preserving option.
    margin : float, optional
        Empty border left on each side of the unit square, in uv units (default 0.02).
    iterations : int, optional
        Maximum SLIM iterations (``"slim"`` only), default 100.
    tol : float, optional
        SLIM stops when an iteration block (10 iterations) lowers the energy by
        less than this relative amount.
    orient : bool, optional
        Rotate / reflect so 3D +x -> +u and 3D +y -> -v (glTF upright), default True.

    Returns
    -------
    ParamResult

    Raises
    ------
    GeometryError
        The mesh is not a topological disk (:func:`check_disk`), or a solve failed.
    """
    if method not in _METHODS:
        raise InputError(f"method must be one of {_METHODS}, got {method!r}")
    margin = float(margin)
    if not 0.0 <= margin < 0.5:
        raise InputError(f"margin must lie in [0, 0.5), got {margin}")
    disk = check_disk(mesh)
    # vertex map input -> disk mesh (weld, then drop unreferenced vertices)
    welded, index = weld(mesh)
    used = np.unique(welded.faces)
    renum = np.full(welded.n_vertices, -1, dtype=np.int64)
    renum[used] = np.arange(used.size)
    vertex_index = renum[index]

    v, f = disk.vertices, disk.faces
    if method == "lscm":
        uv = _lscm(v, f)
    else:
        uv = _tutte(v, f)
        if method == "slim":
            uv = _slim(v, f, uv, int(iterations), float(tol))
    if not np.isfinite(uv).all():
        raise GeometryError(f"mesh '{mesh.name}': the {method} solve produced non-finite uvs (degenerate geometry?)")
    if orient:
        uv = _orient(uv, v)
    uv = _normalise(uv, margin)
    out = TriMesh(v, f, uv, name=mesh.name)
    stats = distortion(out)
    return ParamResult(mesh=out, vertex_index=vertex_index, method=method, **stats)


def distortion(mesh: TriMesh) -> dict:
    """Area and stretch distortion of a mesh's uv map (see :class:`ParamResult`).

    Returns
    -------
    dict
        ``n_flipped, area_log_rms, area_ratio_min, area_ratio_max,
        area_ratio_p01, area_ratio_p99, stretch_l2``.
    """
    check_mesh(mesh, need_uvs=True, what="distortion")
    a3 = mesh.face_areas()
    q = mesh.uvs[mesh.faces]
    signed = 0.5 * (
        (q[:, 1, 0] - q[:, 0, 0]) * (q[:, 2, 1] - q[:, 0, 1]) - (q[:, 2, 0] - q[:, 0, 0]) * (q[:, 1, 1] - q[:, 0, 1])
    )
    sign = 1.0 if signed.sum() >= 0 else -1.0
    n_flipped = int((signed * sign <= 0).sum())
    a_uv = np.abs(signed)
    r = (a_uv / a_uv.sum()) / (a3 / a3.sum())
    wts = a3 / a3.sum()
    with np.errstate(divide="ignore"):
        log_r = np.log(r)
    rms = float(np.sqrt(np.sum(wts * log_r**2)))
    order = np.argsort(r)
    cum = np.cumsum(wts[order])
    p01 = float(r[order][np.searchsorted(cum, 0.01)])
    p99 = float(r[order][min(np.searchsorted(cum, 0.99), r.size - 1)])
    # Sander et al. 2001, L2 stretch of the map uv -> 3D, uv scaled to the 3D area
    scale = np.sqrt(a_uv.sum() / a3.sum())
    s, t = q[:, :, 0] / scale, q[:, :, 1] / scale
    p = mesh.vertices[mesh.faces]
    with np.errstate(divide="ignore", invalid="ignore"):
        a2 = ((s[:, 1] - s[:, 0]) * (t[:, 2] - t[:, 0]) - (s[:, 2] - s[:, 0]) * (t[:, 1] - t[:, 0]))[:, None]
        ss = (p[:, 0] * (t[:, 1] - t[:, 2])[:, None] + p[:, 1] * (t[:, 2] - t[:, 0])[:, None]
              + p[:, 2] * (t[:, 0] - t[:, 1])[:, None]) / a2  # fmt: skip
        st = (p[:, 0] * (s[:, 2] - s[:, 1])[:, None] + p[:, 1] * (s[:, 0] - s[:, 2])[:, None]
              + p[:, 2] * (s[:, 1] - s[:, 0])[:, None]) / a2  # fmt: skip
        l2_sq = 0.5 * (np.sum(ss**2, axis=1) + np.sum(st**2, axis=1))
    stretch = float(np.sqrt(np.sum(wts * l2_sq)))
    return {
        "n_flipped": n_flipped,
        "area_log_rms": rms,
        "area_ratio_min": float(r.min()),
        "area_ratio_max": float(r.max()),
        "area_ratio_p01": p01,
        "area_ratio_p99": p99,
        "stretch_l2": stretch,
    }


# ---------------------------------------------------------------- kernels
def _boundary(f: np.ndarray) -> np.ndarray:
    return np.asarray(igl.boundary_loop(f), dtype=np.int64)


def _lscm(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """igl.lscm with the two (approximately) farthest boundary vertices pinned."""
    bnd = _boundary(f)
    pb = v[bnd]
    i = int(np.argmax(np.linalg.norm(pb - pb[0], axis=1)))
    j = int(np.argmax(np.linalg.norm(pb - pb[i], axis=1)))
    d = float(np.linalg.norm(pb[i] - pb[j]))
    b = np.array([bnd[i], bnd[j]], dtype=np.int64)
    bc = np.array([[0.0, 0.0], [d, 0.0]])
    uv, _ = igl.lscm(v, f, b, bc)
    return np.asarray(uv, dtype=np.float64)


def _mean_value_weights(v: np.ndarray, f: np.ndarray) -> sp.csr_matrix:
    """Floater 2003 mean-value weights ``w_ij = (tan(a/2) + tan(b/2)) / |x_i - x_j|`` (positive)."""
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j, l = f[:, k], f[:, (k + 1) % 3], f[:, (k + 2) % 3]
        e_ij, e_il = v[j] - v[i], v[l] - v[i]
        len_ij, len_il = np.linalg.norm(e_ij, axis=1), np.linalg.norm(e_il, axis=1)
        cos = np.clip(np.einsum("ij,ij->i", e_ij, e_il) / (len_ij * len_il), -1.0, 1.0)
        half_tan = np.tan(0.5 * np.arccos(cos))  # angle at i in this triangle
        rows += [i, i]
        cols += [j, l]
        vals += [half_tan / len_ij, half_tan / len_il]
    n = v.shape[0]
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))


def _tutte(v: np.ndarray, f: np.ndarray) -> np.ndarray:
    """Mean-value embedding with the boundary on a circle (arc-length spacing), radius sqrt(A / pi)."""
    n = v.shape[0]
    bnd = _boundary(f)
    radius = np.sqrt(0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum() / np.pi)
    bc = np.asarray(igl.map_vertices_to_circle(np.asfortranarray(v), bnd.astype(np.int32)), dtype=np.float64) * radius
    w = _mean_value_weights(v, f)
    lap = (sp.diags(np.asarray(w.sum(axis=1)).ravel()) - w).tocsr()
    interior = np.setdiff1d(np.arange(n), bnd)
    uv = np.zeros((n, 2))
    uv[bnd] = bc
    if interior.size:
        a_ii = lap[interior][:, interior].tocsc()
        rhs = -(lap[interior][:, bnd] @ bc)
        try:
            uv[interior] = spla.splu(a_ii).solve(rhs)
        except RuntimeError as exc:  # singular: disconnected interior
            raise GeometryError(f"Tutte embedding failed: {exc}") from None
    return uv


def _slim(v: np.ndarray, f: np.ndarray, uv0: np.ndarray, iterations: int, tol: float) -> np.ndarray:
    """SLIM, symmetric Dirichlet, free boundary, in blocks of 10 iterations until the energy settles."""
    f32 = np.asfortranarray(f.astype(np.int32))
    data = igl.slim_precompute(
        np.asfortranarray(v),
        f32,
        np.asfortranarray(uv0),
        igl.MappingEnergyType.SYMMETRIC_DIRICHLET,
        np.zeros(0, dtype=np.int32),
        np.zeros((0, 2), order="F"),
        0.0,
    )
    uv = uv0
    energy = _symmetric_dirichlet(v, f, uv)
    done = 0
    while done < iterations:
        step = min(10, iterations - done)
        uv = np.asarray(igl.slim_solve(data, step), dtype=np.float64)[:, :2]
        done += step
        e_new = _symmetric_dirichlet(v, f, uv)
        if not np.isfinite(e_new) or energy - e_new < tol * energy:
            break
        energy = e_new
    return uv


def _symmetric_dirichlet(v: np.ndarray, f: np.ndarray, uv: np.ndarray) -> float:
    """Area-weighted mean of ``|J|_F^2 + |J^-1|_F^2`` (4 for an isometry)."""
    p = v[f]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    l1 = np.linalg.norm(e1, axis=1)
    x2 = np.einsum("ij,ij->i", e1, e2) / l1
    a3 = np.linalg.norm(np.cross(e1, e2), axis=1)
    y2 = a3 / l1  # triangle in its own plane: (0,0), (l1,0), (x2,y2)
    q = uv[f]
    d1, d2 = q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]
    # J maps the local frame to uv: J [l1 x2; 0 y2] = [d1 d2]
    j11 = d1[:, 0] / l1
    j21 = d1[:, 1] / l1
    j12 = (d2[:, 0] - j11 * x2) / y2
    j22 = (d2[:, 1] - j21 * x2) / y2
    det = j11 * j22 - j12 * j21
    fro = j11**2 + j12**2 + j21**2 + j22**2
    with np.errstate(divide="ignore", invalid="ignore"):
        e = fro + fro / det**2
    return float(np.sum(a3 * e) / np.sum(a3))


def _orient(uv: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Orthogonal Procrustes (rotation or reflection) taking uv closest to (x, -y) of the 3D points."""
    target = np.stack([v[:, 0], -v[:, 1]], axis=1)
    a = uv - uv.mean(axis=0)
    b = target - target.mean(axis=0)
    u_, _, vt = np.linalg.svd(a.T @ b)
    return a @ (u_ @ vt)


def _normalise(uv: np.ndarray, margin: float) -> np.ndarray:
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    extent = float((hi - lo).max())
    if not extent > 0:
        raise GeometryError("the parameterisation collapsed to a point")
    scale = (1.0 - 2.0 * margin) / extent
    return (uv - 0.5 * (lo + hi)) * scale + 0.5
