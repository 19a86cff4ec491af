"""A model made on a scan with uvs of its own, brought into faceskin's common uv space (the ICT atlas).

The paper registers every face into one uv space "by 20 feature points and
RBF interpolation" (Weyrich et al. 2006 §10, PAPER.md §7). faceskin's common
uv space is the atlas of the ICT Face Model Light (:mod:`faceskin.synth.ict`),
so registering a face means placing the ICT mesh over its scan:

1. **Feature points.** :data:`FEATURE_POINTS` names 20 vertices of the ICT
   model; the user gives the same 20 names on the scan (a JSON file,
   :func:`read_feature_points`: vertex indices of the model's mesh or points
   in mm).
2. **Identity fit** (optional, ``n_modes`` > 0): the similarity ``s R`` and
   the first ``n_modes`` identity weights ``w`` of the ICT face
   ``x(w) = neutral + sum_i w_i modes_i`` that best reach the scan's points,
   ``min sum_j |s R x_j(w) + t - y_j|^2 + sigma^2 |w|^2`` (a Gaussian prior
   ``w ~ N(0, I)`` against landmark noise ``sigma`` mm), solved by
   alternating Umeyama's similarity and the linear ridge solve for ``w``
   (:func:`fit_identity`). With ``n_modes = 0`` only the similarity.
3. **Thin-plate warp** (:class:`faceskin.geometry.register.LandmarkWarp`)
   of the fitted face taking its 20 points exactly (``smoothing`` 0) or
   nearly onto the scan's.
4. **Projection.** Every warped vertex moves to its closest point on the
   scan (:func:`faceskin.geometry.register.closest_points`) unless that is
   farther than ``max_distance_mm`` (parts of the ICT head the scan lacks:
   they stay where the warp put them).
5. **Maps.** Every texel of the atlas at the model's map size reads the
   scan's maps where its point on the warped mesh meets the scan
   (:func:`faceskin.geometry.register.texel_correspondence`); texels
   outside are push-pull filled as every faceskin map is outside its charts.
   faceskin's normal maps are object space and the registered mesh lies on
   the scan in the scan's frame, so the normals are resampled and
   renormalised, not re-expressed.

The result is a :class:`~faceskin.model.skin.SkinModel` with the ICT topology
and atlas uvs, and a :class:`RegistrationReport` (also in its provenance):
the residuals at the 20 points, the RMS projection distance and the
coverage of the face island.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from faceskin.errors import FileFormatError, GeometryError, InputError, MissingFileError
from faceskin.geometry.register import LandmarkWarp, closest_points, resample_map, similarity_transform, \
    texel_correspondence
from faceskin.model.mesh import TriMesh
from faceskin.model.skin import SkinModel
from faceskin.synth.ict import ATLAS, ICT_DIR, load_ict

__all__ = ["FEATURE_POINTS", "IdentityFit", "RegistrationReport", "face_island_mask", "fit_identity",
           "fit_identity_to_surface", "read_feature_points", "register_model"]

FEATURE_POINTS = {
    "brow_outer_right": 268, "brow_outer_left": 2509,
    "eye_outer_right": 1507, "eye_inner_right": 1528, "eye_inner_left": 3742, "eye_outer_left": 3721,
    "nasion": 978, "nose_tip": 4857, "subnasale": 1147, "alar_right": 1140, "alar_left": 3360,
    "mouth_right": 5708, "mouth_left": 6213, "upper_lip": 0, "lower_lip": 5518, "chin": 966,
    "jaw_top_right": 1225, "jaw_top_left": 3443, "forehead": 974, "below_chin": 1683,
}
"""The 20 feature points as vertex indices of the ICT model (``neutral.obj``; "right" is the subject's right, -x).

Multi-PIE 68 landmarks of ``landmarks.json`` (0-based positions): the outer
brow ends 17 / 26, the eye corners 36, 39, 42, 45, the nasion 27, the nose
tip 30, the subnasale 33, the alar bases 31 / 35, the mouth corners 48 / 54,
the upper and lower lip centres 51 / 57, the chin 8 and the top ends of the
jawline 0 / 16 (in front of the ears, at eye height). Two more on the
midline (``|x| < 0.5`` mm, face island) of the neutral face, by rule: the
forehead, the frontal vertex nearest the height ``y_nasion + 0.7 (y_nasion -
y_subnasale)`` (36 mm above the nasion), and below the chin, the vertex 5-40
mm below the chin nearest the depth ``z_chin - 25`` mm (under the jaw, where
the paper's contact sensor goes). :func:`_feature_points_by_rule` derives
them all again; a test checks that it agrees.
"""


def _feature_points_by_rule(ict) -> dict[str, int]:
    """:data:`FEATURE_POINTS` derived from the model's landmarks and neutral geometry (its docstring)."""
    mp = np.asarray(ict.landmarks["multi_pie_68"], dtype=np.int64)
    names = {"brow_outer_right": 17, "brow_outer_left": 26, "eye_outer_right": 36, "eye_inner_right": 39,
             "eye_inner_left": 42, "eye_outer_left": 45, "nasion": 27, "nose_tip": 30, "subnasale": 33,
             "alar_right": 31, "alar_left": 35, "mouth_right": 48, "mouth_left": 54, "upper_lip": 51,
             "lower_lip": 57, "chin": 8, "jaw_top_right": 0, "jaw_top_left": 16}
    out = {k: int(mp[i]) for k, i in names.items()}
    mv = _model_vertices(ict)
    face_end = int(ict.landmarks["regions"]["face_full"][1])
    mid = np.flatnonzero((np.abs(mv[:, 0]) < 0.5) & (np.arange(mv.shape[0]) <= face_end))
    nas, sub, chin = mv[out["nasion"]], mv[out["subnasale"]], mv[out["chin"]]
    front = mid[mv[mid, 2] > nas[2] - 40.0]
    out["forehead"] = int(front[np.argmin(np.abs(mv[front, 1] - (nas[1] + 0.7 * (nas[1] - sub[1]))))])
    under = mid[(mv[mid, 1] < chin[1] - 5.0) & (mv[mid, 1] > chin[1] - 40.0)]
    out["below_chin"] = int(under[np.argmin(np.abs(mv[under, 2] - (chin[2] - 25.0)))])
    return out


def _model_vertices(ict) -> np.ndarray:
    """(11248, 3) neutral positions per model vertex."""
    mv = np.zeros((ict.modes.shape[1], 3))
    mv[ict.source_index] = ict.neutral
    return mv


def face_island_mask(size: int) -> np.ndarray:
    """(size, size) bool: texel centres inside the atlas's face island (:data:`faceskin.synth.ict.ATLAS`)."""
    u0, v0, s = ATLAS[0]
    c = (np.arange(int(size)) + 0.5) / int(size)
    in_u = (c >= u0) & (c < u0 + s)
    in_v = (c >= v0) & (c < v0 + s)
    return in_v[:, None] & in_u[None, :]


# ------------------------------------------------------------ feature points ---

def read_feature_points(path: str | os.PathLike, mesh: TriMesh) -> np.ndarray:
    """The 20 feature points of a scan from a JSON file, in :data:`FEATURE_POINTS` order, (20, 3) mm.

    The file: ``{"points": {"nose_tip": 1234, "chin": [x, y, z], ...}, ...}``:
    each of the 20 names once, as a vertex index of ``mesh`` (the model
    bundle's mesh, 0-based) or a point in mm (moved onto ``mesh``'s closest
    point). Other top-level keys (a ``"note"``) are ignored.

    Raises
    ------
    MissingFileError, FileFormatError
        No file; not JSON; no ``points`` object; names missing or unknown;
        a vertex index out of range; a point not three finite numbers.
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "no such feature-point file")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise FileFormatError(path, f"not valid JSON: {exc}") from None
    points = doc.get("points") if isinstance(doc, dict) else None
    if not isinstance(points, dict):
        raise FileFormatError(path, 'expected an object {"points": {name: vertex index or [x, y, z], ...}}')
    missing = [n for n in FEATURE_POINTS if n not in points]
    unknown = [n for n in points if n not in FEATURE_POINTS]
    if missing or unknown or len(points) != len(FEATURE_POINTS):
        raise FileFormatError(path, f"needs the {len(FEATURE_POINTS)} feature points {', '.join(FEATURE_POINTS)}; "
                                    f"got {len(points)}" + (f", missing {', '.join(missing)}" if missing else "")
                              + (f", unknown {', '.join(map(str, unknown))}" if unknown else ""))
    out = np.zeros((len(FEATURE_POINTS), 3))
    free = []
    for k, name in enumerate(FEATURE_POINTS):
        value = points[name]
        if isinstance(value, int) and not isinstance(value, bool):
            if not 0 <= value < mesh.n_vertices:
                raise FileFormatError(path, f"{name}: vertex index {value} outside the mesh's [0, {mesh.n_vertices - 1}]")
            out[k] = mesh.vertices[value]
        elif (isinstance(value, list) and len(value) == 3
              and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in value)
              and np.isfinite(value).all()):
            out[k] = value
            free.append(k)
        else:
            raise FileFormatError(path, f"{name}: expected a vertex index or [x, y, z] in mm, got {value!r}")
    if free:
        out[free] = closest_points(mesh, out[free]).position
    return out


# ------------------------------------------------------------- identity fit ---

@dataclass(eq=False)
class IdentityFit:
    """An ICT face placed in a scan's frame: ``s R (neutral + sum_i w_i modes_i) + t`` (module docstring, step 2).

    Attributes
    ----------
    weights : (n,) float64, identity weights of the first n modes
    scale : float, rotation : (3, 3), translation : (3,) mm
    """

    weights: np.ndarray
    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def model_vertices(self, ict=None) -> np.ndarray:
        """(11248, 3) positions of the model's vertices, mm, in the scan's frame."""
        ict = load_ict() if ict is None else ict
        return self._place(_model_vertices(ict) + self._offset(ict))

    def mesh(self, ict=None) -> TriMesh:
        """The placed face as a TriMesh with the atlas uvs (the split mesh of :func:`faceskin.synth.ict.load_ict`)."""
        ict = load_ict() if ict is None else ict
        v = self._place(ict.neutral + self._offset(ict)[ict.source_index])
        return TriMesh(v, ict.faces.copy(), ict.uvs.copy(), name="ict-fitted")

    def _offset(self, ict) -> np.ndarray:
        w = self.weights
        if not w.size:
            return np.zeros(ict.modes.shape[1:])
        return np.tensordot(w, ict.modes[:w.size].astype(np.float64), axes=1)

    def _place(self, x: np.ndarray) -> np.ndarray:
        return self.scale * x @ self.rotation.T + self.translation


def fit_identity(targets, model_vertices, *, n_modes: int = 40, sigma_mm: float = 1.0, iterations: int = 10,
                 point_weights=None, root=ICT_DIR) -> IdentityFit:
    """Similarity and identity weights of the ICT face that best reach ``targets`` (module docstring, step 2).

    Parameters
    ----------
    targets : (N, 3) array_like, mm
        Where the model vertices ``model_vertices`` (N indices into the
        11,248) should go.
    n_modes : int
        How many leading identity modes to fit (0: similarity only).
    sigma_mm : float
        Landmark noise of the Gaussian prior on the weights (ridge ``sigma^2``).
    iterations : int
        Alternations of similarity and weights.
    point_weights : (N,) array_like, optional
        Non-negative weight of each target.
    """
    ict = load_ict(root)
    y = np.asarray(targets, dtype=np.float64)
    idx = np.asarray(model_vertices, dtype=np.int64).reshape(-1)
    if y.shape != (idx.size, 3) or not np.isfinite(y).all():
        raise InputError(f"targets must be ({idx.size}, 3) finite points, got {y.shape}")
    pw = np.ones(idx.size) if point_weights is None else np.asarray(point_weights, dtype=np.float64).reshape(-1)
    if pw.shape != (idx.size,) or not (np.isfinite(pw).all() and (pw >= 0).all() and pw.sum() > 0):
        raise InputError(f"point_weights must be {idx.size} finite values >= 0, not all 0")
    if idx.size and (idx.min() < 0 or idx.max() >= ict.modes.shape[1]):
        raise InputError(f"model vertex indices must lie in [0, {ict.modes.shape[1] - 1}]")
    if isinstance(n_modes, bool) or not 0 <= int(n_modes) <= ict.modes.shape[0]:
        raise InputError(f"n_modes must lie in [0, {ict.modes.shape[0]}], got {n_modes!r}")
    if not sigma_mm > 0:
        raise InputError(f"sigma_mm must be > 0, got {sigma_mm!r}")
    n = int(n_modes)
    base = _model_vertices(ict)[idx]
    a = ict.modes[:n, idx].astype(np.float64).reshape(n, 3 * idx.size).T  # (3N, n)
    w = np.zeros(n)
    sw = np.sqrt(np.repeat(pw, 3))[:, None]
    for _ in range(max(1, int(iterations)) if n else 1):
        x = base + (a @ w).reshape(-1, 3)
        s, rot, t = similarity_transform(x, y, weights=pw)
        if not n:
            break
        back = (y - t) @ rot / s  # targets in the model's frame
        rhs = (back - base).reshape(-1)
        aw = a * sw
        w = np.linalg.solve(aw.T @ aw + (sigma_mm / s) ** 2 * np.eye(n), aw.T @ (rhs * sw[:, 0]))
    return IdentityFit(w, float(s), rot, t)


def fit_identity_to_surface(mesh: TriMesh, start: IdentityFit, *, n_modes: int = 40, sigma_mm: float = 2.0,
                            iterations: int = 8, trim_mm: float = 8.0, region: str | None = "face_narrow",
                            root=ICT_DIR) -> IdentityFit:
    """Refine an identity fit against a whole surface (ICP): closest points of the region's vertices as targets.

    Each iteration moves the model vertices of ``region`` (``landmarks.json``'s
    ``regions``) to their closest points on ``mesh``, drops those farther than
    ``trim_mm`` or facing away (normals more than 60 degrees apart), and
    refits :func:`fit_identity` to the rest (``region`` None: every
    vertex). Not the paper's registration (that uses the 20 points only):
    the tool with which the Lee Perry-Smith scan's 20 points were found
    (``tests/data/find_leeperrysmith_landmarks.py``), and
    :func:`register_model`'s optional refinement.

    Raises
    ------
    GeometryError
        Fewer than 10 vertices of the region come within ``trim_mm`` of the
        surface (the start does not overlap it).
    """
    ict = load_ict(root)
    if region is None:
        idx = np.arange(ict.modes.shape[1])
    elif region in ict.landmarks["regions"]:
        lo, hi = ict.landmarks["regions"][region]
        idx = np.arange(int(lo), int(hi) + 1)
    else:
        raise InputError(f"unknown ICT region {region!r}: {', '.join(ict.landmarks['regions'])} or None")
    fit = start
    face_normals = mesh.face_normals()
    for _ in range(int(iterations)):
        placed = fit.mesh(ict)
        v = placed.vertices[ict.split_vertices(idx)]
        vn = placed.vertex_normals()[ict.split_vertices(idx)]
        hit = closest_points(mesh, v)
        ok = (hit.distance < trim_mm) & ((face_normals[hit.face] * vn).sum(1) > 0.5)
        if ok.sum() < 10:
            raise GeometryError(f"only {int(ok.sum())} ICT vertices come within {trim_mm:g} mm of mesh "
                                f"'{mesh.name}': the start does not overlap it (wrong frame or units?)")
        fit = fit_identity(hit.position, idx, n_modes=n_modes, sigma_mm=sigma_mm, iterations=3,
                           point_weights=ok.astype(np.float64), root=root)
    return fit


# ---------------------------------------------------------------- register ---

@dataclass(eq=False)
class RegistrationReport:
    """What a registration achieved (all distances mm; also in the model's provenance under ``"registration"``).

    Attributes
    ----------
    names : tuple of str, the feature points
    fit_residual : (20,) after the identity fit (before the warp)
    warp_residual : (20,) after the thin-plate warp
    projected_residual : (20,) after projecting onto the scan
    rms_projection_mm : RMS warp-to-scan distance of the face-island vertices within ``max_distance_mm``
    face_coverage : fraction of the atlas's face-island texels that reach the scan
    atlas_coverage : the same over every charted texel (face, head and neck)
    vertex_coverage : fraction of the ICT vertices projected onto the scan
    n_modes, smoothing, max_distance_mm, refine_iterations : the settings
    """

    names: tuple
    fit_residual: np.ndarray
    warp_residual: np.ndarray
    projected_residual: np.ndarray
    rms_projection_mm: float
    face_coverage: float
    atlas_coverage: float
    vertex_coverage: float
    n_modes: int
    smoothing: float
    max_distance_mm: float
    refine_iterations: int = 0
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """JSON-ready summary (rounded to 0.01 mm / 1e-4)."""
        per = {n: {"fit": round(float(a), 3), "warp": round(float(b), 3), "projected": round(float(c), 3)}
               for n, a, b, c in zip(self.names, self.fit_residual, self.warp_residual, self.projected_residual)}
        rms = lambda r: round(float(np.sqrt(np.mean(np.square(r)))), 3)  # noqa: E731
        return {"method": "ICT identity fit + thin-plate RBF warp on 20 feature points + closest-point projection "
                          "(Weyrich et al. 2006 §10)",
                "n_identity_modes": self.n_modes, "smoothing": self.smoothing,
                "refine_iterations": self.refine_iterations,
                "max_distance_mm": self.max_distance_mm,
                "rms_fit_residual_mm": rms(self.fit_residual), "rms_warp_residual_mm": rms(self.warp_residual),
                "rms_projected_residual_mm": rms(self.projected_residual),
                "rms_projection_mm": round(self.rms_projection_mm, 3),
                "face_coverage": round(self.face_coverage, 4), "atlas_coverage": round(self.atlas_coverage, 4),
                "vertex_coverage": round(self.vertex_coverage, 4), "residuals_mm": per, **self.extra}


def register_model(model: SkinModel, feature_points, *, n_modes: int = 40, sigma_mm: float = 1.0,
                   smoothing: float = 1e4, max_distance_mm: float = 10.0, max_angle_deg: float = 60.0,
                   refine_iterations: int = 0, size: int | None = None, source: str | None = None,
                   root=ICT_DIR) -> tuple[SkinModel, RegistrationReport]:
    """``model`` resampled into the ICT atlas (module docstring, steps 2-5).

    Parameters
    ----------
    model : SkinModel
        Made on a scan with its own uvs (mm, the world frame).
    feature_points : (20, 3) array_like, mm
        The scan's points, in :data:`FEATURE_POINTS` order
        (:func:`read_feature_points`).
    n_modes, sigma_mm : identity fit (0 modes: similarity only)
    smoothing : float
        Of the thin-plate warp (scipy's ``RBFInterpolator`` units: added to
        the kernel matrix's diagonal, whose entries ``r^2 log r`` are 1e3-1e4
        mm^2 for feature points 30-100 mm apart); 0 hits the points exactly.
        The defaults (40 modes, ``sigma`` 1 mm, smoothing 1e4) are the best
        of a sweep over eight ICT identities registered onto the neutral
        (docs/experiments.md, "Registration into the ICT atlas"): face vertices 1.84 / 2.47 / 3.66 mm
        RMS from their true place with 0 / 2 / 4 mm of noise on the points,
        against 2.36 / 3.25 / 5.00 mm for 20 modes, ``sigma`` 2 mm and an exact warp.
    refine_iterations : int
        0 (the paper's way): the face is placed by the 20 points alone. More:
        that many ICP iterations of :func:`fit_identity_to_surface` over every
        ICT vertex before the warp (covers the back of the head, which no
        feature point reaches).
    max_distance_mm, max_angle_deg : float
        A vertex or texel farther from the scan (or facing away) is outside.
    size : int, optional
        Side of the output maps (default: the model's).
    source : str, optional
        What the feature points came from (a file name), for the provenance.

    Returns
    -------
    SkinModel
        ICT topology at the projected positions, atlas uvs, resampled maps,
        the model's basis and settings; provenance ``{"registration": ...,
        "source": <the model's provenance>}``.
    RegistrationReport
    """
    ict = load_ict(root)
    y = np.asarray(feature_points, dtype=np.float64)
    if y.shape != (len(FEATURE_POINTS), 3) or not np.isfinite(y).all():
        raise InputError(f"feature_points must be ({len(FEATURE_POINTS)}, 3) finite points in mm, got {y.shape}")
    size = model.size if size is None else int(size)
    idx = np.array(list(FEATURE_POINTS.values()))
    fit = fit_identity(y, idx, n_modes=n_modes, sigma_mm=sigma_mm, root=root)
    if refine_iterations:
        fit = fit_identity_to_surface(model.mesh, fit, n_modes=max(int(n_modes), 1), sigma_mm=sigma_mm,
                                      iterations=refine_iterations, trim_mm=max_distance_mm, region=None, root=root)
    fitted = fit.mesh(ict)
    split = ict.split_vertices(idx)
    warp = LandmarkWarp(fitted.vertices[split], y, smoothing=smoothing)
    warped = TriMesh(warp(fitted.vertices), fitted.faces, fitted.uvs, name="ict-warped")
    scan = model.mesh
    hit = closest_points(scan, warped.vertices)
    on = hit.distance <= max_distance_mm
    projected = np.where(on[:, None], hit.position, warped.vertices)
    face_end = int(ict.landmarks["regions"]["face_full"][1])
    face_v = on & (ict.source_index <= face_end)
    corr = texel_correspondence(warped, scan, size, max_distance_mm=max_distance_mm, max_angle_deg=max_angle_deg)
    report = RegistrationReport(
        names=tuple(FEATURE_POINTS), fit_residual=np.linalg.norm(fitted.vertices[split] - y, axis=1),
        warp_residual=warp.residuals(), projected_residual=np.linalg.norm(projected[split] - y, axis=1),
        rms_projection_mm=float(np.sqrt(np.mean(hit.distance[face_v] ** 2))) if face_v.any() else float("nan"),
        face_coverage=corr.coverage(face_island_mask(size)), atlas_coverage=corr.coverage(),
        vertex_coverage=float(on.mean()), n_modes=int(n_modes), smoothing=float(smoothing),
        max_distance_mm=float(max_distance_mm), refine_iterations=int(refine_iterations),
        extra={"feature_points": source or "array", "identity_weights": [round(float(v), 4) for v in fit.weights],
               "similarity_scale": round(fit.scale, 5), "size": size})
    out = SkinModel(
        mesh=TriMesh(projected, ict.faces.copy(), ict.uvs.copy(), name=f"{scan.name}-ict"),
        albedo=np.clip(resample_map(model.albedo, corr), 0.0, np.nextafter(np.float32(1.0), np.float32(0.0))),
        translucency=resample_map(model.translucency, corr),
        normal=resample_map(model.normal, corr, unit_vectors=True),
        coeffs=np.maximum(resample_map(model.coeffs, corr), 0.0),
        basis=model.basis, eta=model.eta, subsurface=model.subsurface, weighting=model.weighting,
        surface_fresnel=model.surface_fresnel,
        provenance={"registration": report.as_dict(), "source": model.provenance})
    return out, report
