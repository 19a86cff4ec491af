"""A procedural human face: an implicit head, meshed, cropped to a disk and uv-mapped.

The head is a signed-distance-like field built from ellipsoids and tapered
capsules combined with *smooth* unions and subtractions (polynomial smooth
minimum, Quilez 2013): cranium, forehead and brow ridge, eye sockets with
eyeballs or closed lids, a nose (bridge, tip, alae, columella, nostril hints),
cheekbones and cheeks, upper and lower lips with the mouth slit, chin, jaw,
ears and the start of the neck. Everything is in millimetres in the world
frame of ARCHITECTURE.md (+y up, the face looks towards +z, head centre near
the origin). Default proportions (before the seed's small variation):

===========================  ==========================================
chin (menton) to brow        ~126 mm   (y = -90 ... +36)
chin to crown                ~220 mm   (the crop keeps y = -128 ... +95)
head width (cranium)         ~150 mm   (the crop: ~154 mm)
inter-pupil distance         ~64 mm
nose tip protrusion          ~20 mm in front of the subnasale, ~26 mm in
                             front of the cheeks beside the nose
===========================  ==========================================

:func:`procedural_face` meshes the field with marching cubes
(``skimage.measure.marching_cubes``, Lewiner et al. 2003), smooths it lightly
(Taubin 1995), crops the front of the head (in front of the ears, from the
hairline to the neck) to a topological disk, simplifies it to the paper's
scan size (40k triangles, quadric error metrics) and gives it an
area-preserving uv parameterisation. The nose is real geometry: it occludes
lights and cameras as on a real face.

:func:`find_landmarks` locates the landmarks of *any* face mesh in the world
frame (procedural or scanned) from its frontal depth profile; the procedural
face knows its own landmarks from its construction and snaps them onto the
mesh.

References
----------
.. [1] I. Quilez, "Smooth minimum" (2013) and "Ellipsoid SDF" (2008),
   https://iquilezles.org/articles/ -- the polynomial smooth min and the
   bound ``k0 (k0 - 1) / k1`` for an ellipsoid's distance.
.. [2] T. Lewiner et al., "Efficient implementation of Marching Cubes' cases
   with topological guarantees", J. Graphics Tools 8(2), 2003.
.. [3] G. Taubin, "A signal processing approach to fair surface design",
   SIGGRAPH 1995.
.. [4] L. G. Farkas, "Anthropometry of the Head and Face", 2nd ed., Raven
   Press 1994 -- the adult proportions the defaults follow.
.. [5] M. Garland, P. S. Heckbert, "Surface simplification using quadric
   error metrics", SIGGRAPH 1997.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import igl
import numba
import numpy as np
import scipy.sparse as sp
from scipy.ndimage import gaussian_filter, gaussian_filter1d, median_filter
from skimage.measure import marching_cubes

from faceskin.errors import GeometryError, InputError
from faceskin.geometry.parameterize import parameterize
from faceskin.geometry.raycast import RayCaster
from faceskin.geometry.topology import smooth_vertex_normals, unique_edges
from faceskin.model.mesh import TriMesh

__all__ = [
    "LANDMARK_NAMES",
    "SHAPE_PARAMS",
    "FaceLandmarks",
    "find_landmarks",
    "procedural_face",
    "snap_landmarks",
]

LANDMARK_NAMES = (
    "nose_tip",
    "eye_left",
    "eye_right",
    "mouth_left",
    "mouth_right",
    "chin",
    "forehead",
    "cheek_left",
    "cheek_right",
    "below_chin",
)
"""Landmark names; "left"/"right" are the subject's own (the subject's left is +x)."""

SHAPE_PARAMS = {
    "head_width": 1.0,
    "face_height": 1.0,
    "face_depth": 1.0,
    "nose_length": 1.0,
    "nose_width": 1.0,
    "jaw_width": 1.0,
    "lip_fullness": 1.0,
    "chin_prominence": 1.0,
    "cheekbones": 1.0,
    "brow_ridge": 1.0,
    "eyes_closed": 1.0,
}
"""Shape parameters of :func:`procedural_face` and their defaults.

All but ``eyes_closed`` are multiplicative factors around the average adult
face (1.0; the seed adds a few per cent of variation on top): ``head_width``
(x), ``face_height`` (y), ``face_depth`` (z) scale the whole head;
``nose_length`` scales the nose's protrusion and length, ``nose_width`` its
width; ``jaw_width``, ``lip_fullness``, ``chin_prominence``, ``cheekbones``,
``brow_ridge`` scale those features. ``eyes_closed`` is 1.0 for closed lids
(the default: subjects of a capture close their eyes against the flashes)
and 0.0 for open eyes (eyeballs in the sockets).
"""

_PARAM_RANGE = (0.6, 1.6)  # accepted range of the multiplicative shape factors
_SEED_SPREAD = 0.035  # lognormal spread of the seed's variation of the shape factors
_POSITION_JITTER_MM = 0.8  # seed's jitter of feature positions (mm), mirrored left/right

# crop of the front of the head, before scaling by head_width / face_height / face_depth (mm)
_CROP_Z = 8.0  # in front of the ears (which span z in [-28, 6])
_CROP_TOP = 95.0  # hairline
_CROP_BOTTOM = -128.0  # the neck, ~35 mm below the menton

# primitive kinds and operations of the field kernel
_ELLIPSOID = 0
_CAPSULE = 1  # tapered capsule: segment a -> b, radius r_a -> r_b
_UNION = 0
_SUBTRACT = 1


# ----------------------------------------------------------------------------
# landmarks
# ----------------------------------------------------------------------------
@dataclass(eq=False)
class FaceLandmarks:
    """3D landmarks of a face, on its surface (mm, world frame).

    "Left" and "right" are the subject's own: the subject's left is +x. The
    forehead, the (left) cheek and the point below the chin are the three
    contact-sensor sites of PAPER.md §5.

    Attributes
    ----------
    nose_tip, eye_left, eye_right, mouth_left, mouth_right, chin, forehead,
    cheek_left, cheek_right, below_chin : (3,) float64 ndarray, mm
        Points on the surface. ``eye_*`` is the front of the eyelid / eye at
        the pupil, ``chin`` the most protruding point of the chin (pogonion),
        ``below_chin`` a point on the midline under the jaw, about 10 mm
        below the menton (where a ray rising at 30 degrees aimed 25 mm
        behind the chin meets the skin).
    normals : dict of str -> (3,) float64 ndarray
        Unit outward surface normal at each landmark (same keys as
        :data:`LANDMARK_NAMES`).
    """

    nose_tip: np.ndarray
    eye_left: np.ndarray
    eye_right: np.ndarray
    mouth_left: np.ndarray
    mouth_right: np.ndarray
    chin: np.ndarray
    forehead: np.ndarray
    cheek_left: np.ndarray
    cheek_right: np.ndarray
    below_chin: np.ndarray
    normals: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in LANDMARK_NAMES:
            p = np.asarray(getattr(self, name), dtype=np.float64).reshape(-1)
            if p.shape != (3,) or not np.isfinite(p).all():
                raise InputError(f"landmark {name!r} must be a finite 3-vector (mm), got {getattr(self, name)!r}")
            setattr(self, name, p)
        normals = {}
        for name, n in dict(self.normals).items():
            if name not in LANDMARK_NAMES:
                raise InputError(f"unknown landmark {name!r} in normals; names: {LANDMARK_NAMES}")
            n = np.asarray(n, dtype=np.float64).reshape(-1)
            length = float(np.linalg.norm(n)) if n.shape == (3,) else 0.0
            if not (np.isfinite(length) and length > 0):
                raise InputError(f"normal of landmark {name!r} must be a non-zero finite 3-vector")
            normals[name] = n / length
        self.normals = normals

    def as_dict(self) -> dict[str, np.ndarray]:
        """``{name: (3,) position}`` in the order of :data:`LANDMARK_NAMES`."""
        return {name: getattr(self, name) for name in LANDMARK_NAMES}

    def to_json(self) -> dict:
        """A JSON-serialisable dict (positions and normals as lists, mm)."""
        return {
            "positions": {k: [float(x) for x in v] for k, v in self.as_dict().items()},
            "normals": {k: [float(x) for x in v] for k, v in self.normals.items()},
        }

    @classmethod
    def from_json(cls, data: dict) -> FaceLandmarks:
        """Inverse of :meth:`to_json`."""
        try:
            pos = data["positions"]
            return cls(**{k: pos[k] for k in LANDMARK_NAMES}, normals=dict(data.get("normals", {})))
        except (KeyError, TypeError) as exc:
            raise InputError(f"landmark record lacks {exc}; needs positions of {LANDMARK_NAMES}") from None

    @property
    def face_height(self) -> float:
        """Chin (pogonion) to mid-eye height (mm), the scale the region masks use."""
        eye_y = 0.5 * (self.eye_left[1] + self.eye_right[1])
        return float(eye_y - self.chin[1])


# ----------------------------------------------------------------------------
# public API
# ----------------------------------------------------------------------------
def procedural_face(
    *,
    resolution_mm: float = 1.0,
    seed: int | np.random.Generator = 0,
    shape_params: dict | None = None,
    max_faces: int | None = 40000,
    return_distortion: bool = False,
):
    """A procedural adult face as a uv-mapped disk-like mesh, with its landmarks.

    Parameters
    ----------
    resolution_mm : float, optional
        Voxel edge of the marching-cubes grid (mm), in [0.3, 5]. 1 mm (the
        default) resolves the lips and nostrils; 3 mm (~17k triangles) is
        enough for tests.
    seed : int or numpy.random.Generator, optional
        Seeds the few per cent of variation of the shape factors and feature
        positions. Same seed and arguments, same bytes.
    shape_params : dict, optional
        Overrides of :data:`SHAPE_PARAMS` (the seed's variation multiplies
        them). Factors must lie in [0.6, 1.6]; ``eyes_closed`` in [0, 1].
    max_faces : int or None, optional
        Simplify the marching-cubes mesh to at most this many triangles with
        quadric error metrics (libigl ``qslim``; Garland & Heckbert 1997).
        The default 40,000 is the size of the paper's scans (PAPER.md §2);
        at 1 mm voxels this deviates from the unsimplified surface by
        < 0.05 mm. None keeps every triangle (~165k at 1 mm).
    return_distortion : bool, optional
        Also return the parameterisation's distortion statistics
        (:class:`faceskin.geometry.parameterize.ParamResult` fields).

    Returns
    -------
    mesh : TriMesh
        The front of the head (in front of the ears, hairline to neck), mm,
        world frame; a topological disk (one boundary loop, Euler
        characteristic 1, manifold) with per-vertex uvs from the
        area-preserving SLIM parameterisation
        (:func:`faceskin.geometry.parameterize.parameterize`), upright like a
        photograph: u grows towards +x (the subject's left), v downwards
        (forehead at the top). Triangles are counter-clockwise seen from outside.
    landmarks : FaceLandmarks
        From the construction, snapped onto the mesh; the nose tip is the
        frontmost vertex.
    distortion : dict
        Only with ``return_distortion``: ``area_log_rms``, ``area_ratio_p01``,
        ``area_ratio_p99``, ``stretch_l2``, ``n_flipped`` (at the defaults:
        0.17, 0.59, 1.31, 1.02, 0).

    Raises
    ------
    InputError
        Bad resolution, face count or shape parameters.
    GeometryError
        The crop did not give a disk (extreme shape parameters).

    Examples
    --------
    >>> mesh, lm = procedural_face(resolution_mm=4.0)
    >>> bool(lm.nose_tip[2] == mesh.vertices[:, 2].max())
    True
    """
    res = _check_resolution(resolution_mm)
    if max_faces is not None and (isinstance(max_faces, bool) or int(max_faces) != max_faces or max_faces < 1000):
        raise InputError(f"max_faces must be an integer >= 1000 or None, got {max_faces!r}")
    params = _shape_params(shape_params)
    rng = np.random.default_rng(seed)
    params, jitter = _vary(params, rng)
    prims = _head_primitives(params, jitter)
    scale = np.array([params["head_width"], params["face_height"], params["face_depth"]])
    vertices, faces = _mesh_field(prims, res, scale)
    vertices = _taubin_smooth(vertices, faces, iterations=8)
    keep = _crop_mask(vertices, faces, scale)
    vertices, faces = _crop_to_disk(vertices, faces, keep)
    if max_faces is not None and faces.shape[0] > max_faces:
        vertices, faces = _simplify(vertices, faces, int(max_faces))
    param = parameterize(TriMesh(vertices, faces, None, name="procedural_face"), method="slim")
    mesh = param.mesh
    design = _design_landmarks(prims, params)
    landmarks = snap_landmarks(mesh, design, snap_nose_tip=True)
    if return_distortion:
        stats = {k: getattr(param, k) for k in ("area_log_rms", "area_ratio_min", "area_ratio_max",
                                                  "area_ratio_p01", "area_ratio_p99", "stretch_l2", "n_flipped")}
        return mesh, landmarks, stats
    return mesh, landmarks


def find_landmarks(mesh: TriMesh) -> FaceLandmarks:
    """Locate the landmarks of a face mesh from its frontal depth map.

    Works on any face in the world frame (mm, +y up, looking towards +z),
    with or without the back of the head or shoulders: procedural faces and
    head scans alike.

    Parameters
    ----------
    mesh : TriMesh
        Face or head, mm.

    Returns
    -------
    FaceLandmarks
        On the surface, with normals.

    Raises
    ------
    GeometryError
        No face-like frontal profile (nothing in front, no chin below the
        nose tip, no eye sockets), e.g. a mesh not in the world frame or not in mm.

    Notes
    -----
    1. A depth map ``z(x, y)`` is ray cast along ``-z`` on a 1 mm grid.
    2. Nose tip: the frontmost point within the central third of the width.
    3. Midline profile ``z(y)`` through the nose tip, median-filtered over
       5 mm (so a mouth slit does not read as a drop). Scanning down from
       the nose tip, the *menton* is the first height below which the profile
       stays 45 mm behind the nose tip for 15 mm (the drop under the jaw);
       the chin (pogonion) is the frontmost profile point in the 25 mm above
       the menton; the mouth is the deepest point of the (unfiltered)
       profile's concavity (profile minus its 6 mm Gaussian smoothing) in 35-62 % of the
       nose-to-chin height.
    4. Eyes: their height is the centroid of the vertical concavity (depth
       minus its 10 mm Gaussian smoothing along y) in windows 8-60 mm beside
       and 15-60 mm above the nose tip (scaled by the nose-to-chin height /
       70 mm); their lateral position is the crest of the lid or eyeball on
       the horizontal depth profile at that height (its highest interior local
       maximum 15-50 mm beside the nose).
    5. Anthropometric placements (Farkas 1994, adult means): mouth corners
       at +-0.79 x half the inter-eye distance from the profile; forehead on
       the profile 0.5 x (eye-to-mouth height) above the eyes; cheeks at 1.3 x
       the eyes' lateral offset, at the height of the nose tip; below the
       chin: where a ray rising at 30 degrees towards the point 10 mm below
       the menton and 25 mm behind the chin meets the surface.
    All but the nose tip are projected onto the surface along ``-z``
    (:func:`snap_landmarks`).
    """
    if not isinstance(mesh, TriMesh):
        raise InputError(f"find_landmarks needs a TriMesh, got {type(mesh).__name__}")
    caster = RayCaster(mesh, vertex_normals=smooth_vertex_normals(mesh))
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    step = 1.0
    xs = np.arange(lo[0], hi[0] + step, step)
    ys = np.arange(lo[1], hi[1] + step, step)
    gx, gy = np.meshgrid(xs, ys)  # (ny, nx); rows are increasing y
    z0 = hi[2] + 50.0
    origins = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, z0)], axis=1)
    t, _, _ = caster.intersect(origins, np.array([0.0, 0.0, -1.0]))
    depth = (z0 - t).reshape(gx.shape)  # -inf where missed
    hit = np.isfinite(depth)
    if not hit.any():
        raise GeometryError(f"mesh '{mesh.name}': no surface seen from the front (+z); is it in the world frame?")
    floor = float(depth[hit].min()) - 100.0
    filled = np.where(hit, depth, floor)
    central = np.abs(gx - 0.5 * (lo[0] + hi[0])) < (hi[0] - lo[0]) / 6.0
    iy, ix = np.unravel_index(int(np.argmax(np.where(central, filled, -np.inf))), filled.shape)
    nose_x, nose_y, nose_z = xs[ix], ys[iy], filled[iy, ix]
    # (3) midline profile
    prof = median_filter(filled[:, ix], size=int(round(5.0 / step)), mode="nearest")
    dropped = prof < nose_z - 45.0
    run = int(round(15.0 / step))
    i_menton = next((i for i in range(iy, run - 1, -1) if dropped[i - run + 1:i + 1].all()), None)
    if i_menton is None:
        raise GeometryError(
            f"mesh '{mesh.name}': no chin found below the nose tip (the frontal profile never falls "
            "45 mm behind the tip); is the face in the world frame and in mm?"
        )
    while i_menton < iy and dropped[i_menton + 1]:
        i_menton += 1  # the top of the drop
    y_menton = ys[i_menton]
    win = np.arange(i_menton, min(i_menton + int(round(25.0 / step)) + 1, iy))
    i_chin = int(win[np.argmax(prof[win])]) if win.size else i_menton
    y_chin = ys[i_chin]
    span = nose_y - y_chin
    if span < 25.0:
        raise GeometryError(f"mesh '{mesh.name}': nose tip and chin only {span:.1f} mm apart; not a face in mm?")
    s = span / 70.0  # relative to the average nose-tip-to-pogonion height
    raw = filled[:, ix]  # unfiltered: the groove between the lips is only a few mm wide
    concave = raw - gaussian_filter1d(raw, 6.0 / step, mode="nearest")
    mw = (ys >= y_chin + 0.35 * span) & (ys <= y_chin + 0.62 * span)
    y_mouth = ys[np.flatnonzero(mw)[np.argmin(concave[mw])]]
    # (4) eyes
    vert = gaussian_filter(filled, 2.0 / step)
    vert_band = vert - gaussian_filter1d(vert, 10.0 / step, axis=0, mode="nearest")
    eyes = []
    for side in (+1.0, -1.0):
        dx = side * (gx - nose_x)
        wdw = (dx > 8.0 * s) & (dx < 60.0 * s) & (gy > nose_y + 15.0 * s) & (gy < nose_y + 60.0 * s) & hit
        w = np.where(wdw, np.maximum(-vert_band, 0.0), 0.0)
        if not (w > 0).any():
            raise GeometryError(f"mesh '{mesh.name}': no eye socket (concavity) found above the nose")
        y_eye = float((w * gy).sum() / w.sum())
        row = int(np.clip(np.searchsorted(ys, y_eye), 0, ys.size - 1))
        cols = np.flatnonzero((side * (xs - nose_x) > 15.0 * s) & (side * (xs - nose_x) < 50.0 * s) & hit[row])
        if cols.size == 0:
            raise GeometryError(f"mesh '{mesh.name}': no surface at the height of the eyes")
        prow = vert[row, cols]
        crest = np.flatnonzero((prow[1:-1] >= prow[:-2]) & (prow[1:-1] >= prow[2:])) + 1  # interior local maxima
        k = crest[np.argmax(prow[crest])] if crest.size else int(np.argmax(prow))
        eyes.append((float(xs[cols[k]]), y_eye))
    (xl, yl), (xr, yr) = eyes
    y_eye = 0.5 * (yl + yr)
    half_ipd = 0.5 * abs(xl - xr)
    mid_x = 0.5 * (xl + xr)
    mouth_half = 0.79 * half_ipd
    points = {
        "nose_tip": (nose_x, nose_y),
        "eye_left": (xl, yl),
        "eye_right": (xr, yr),
        "mouth_left": (nose_x + mouth_half, y_mouth),
        "mouth_right": (nose_x - mouth_half, y_mouth),
        "chin": (nose_x, y_chin),
        "forehead": (mid_x, y_eye + 0.5 * (y_eye - y_mouth)),
        "cheek_left": (mid_x + 1.3 * half_ipd, nose_y),
        "cheek_right": (mid_x - 1.3 * half_ipd, nose_y),
    }
    points = {k: np.array([x, y, z0]) for k, (x, y) in points.items()}
    points["nose_tip"] = np.array([nose_x, nose_y, nose_z])
    points["below_chin"] = np.array([nose_x, y_menton - 10.0 * s, prof[i_chin] - 25.0 * s])
    return snap_landmarks(mesh, points, caster=caster)


def snap_landmarks(
    mesh: TriMesh,
    points: dict,
    *,
    caster: RayCaster | None = None,
    snap_nose_tip: bool = False,
) -> FaceLandmarks:
    """Project approximate landmark positions onto the surface of a face mesh.

    Parameters
    ----------
    mesh : TriMesh
        The face, mm, world frame.
    points : dict of str -> (3,) array_like
        One approximate position per name of :data:`LANDMARK_NAMES` (mm).
        Each is replaced by the first hit of a ray cast from far in front
        (z = max + 50 mm) at its (x, y) along ``-z``; ``below_chin`` by the
        first hit of a ray rising at 30 degrees (direction
        ``(0, sin 30, -cos 30)``) through the given point, started 150 mm
        before it, so that it lands under the jaw.
    caster : RayCaster, optional
        Reuse one built for ``mesh``.
    snap_nose_tip : bool, optional
        Replace the nose tip by the frontmost mesh vertex within 15 mm of it
        (so that it *is* the frontmost point).

    Returns
    -------
    FaceLandmarks

    Raises
    ------
    GeometryError
        A ray misses the mesh (the landmark is off the face).
    """
    missing = [k for k in LANDMARK_NAMES if k not in points]
    if missing:
        raise InputError(f"snap_landmarks needs positions of {missing}")
    if caster is None:
        caster = RayCaster(mesh, vertex_normals=smooth_vertex_normals(mesh))
    z_front = float(mesh.vertices[:, 2].max()) + 50.0
    names = list(LANDMARK_NAMES)
    p = np.array([np.asarray(points[k], dtype=np.float64).reshape(3) for k in names])
    origins = np.column_stack([p[:, 0], p[:, 1], np.full(len(names), z_front)])
    dirs = np.tile([0.0, 0.0, -1.0], (len(names), 1))
    k = names.index("below_chin")
    rise = np.array([0.0, math.sin(math.radians(30.0)), -math.cos(math.radians(30.0))])
    origins[k] = p[k] - 150.0 * rise
    dirs[k] = rise
    if snap_nose_tip:
        i = names.index("nose_tip")
        near = np.linalg.norm(mesh.vertices - p[i], axis=1) < 15.0
        if near.any():
            j = np.flatnonzero(near)[np.argmax(mesh.vertices[near, 2])]
            origins[i] = [mesh.vertices[j, 0], mesh.vertices[j, 1], z_front]
    hits = caster.trace(origins, dirs)
    if not hits.hit.all():
        bad = [names[i] for i in np.flatnonzero(~hits.hit)]
        raise GeometryError(f"mesh '{mesh.name}': landmark(s) {bad} do not lie on the face (rays miss it)")
    pos = hits.position
    if snap_nose_tip:
        i = names.index("nose_tip")
        near = np.linalg.norm(mesh.vertices - pos[i], axis=1) < 15.0
        j = np.flatnonzero(near)[np.argmax(mesh.vertices[near, 2])]
        pos[i] = mesh.vertices[j]
    normals = {n: hits.normal[i] for i, n in enumerate(names)}
    return FaceLandmarks(**{n: pos[i] for i, n in enumerate(names)}, normals=normals)


# ----------------------------------------------------------------------------
# validation
# ----------------------------------------------------------------------------
def _check_resolution(resolution_mm) -> float:
    try:
        r = float(resolution_mm)
    except (TypeError, ValueError):
        raise InputError(f"resolution_mm must be a number (mm), got {resolution_mm!r}") from None
    if not (0.3 <= r <= 5.0):
        raise InputError(f"resolution_mm must lie in [0.3, 5] mm, got {resolution_mm!r}")
    return r


def _shape_params(shape_params) -> dict:
    params = dict(SHAPE_PARAMS)
    if shape_params is None:
        return params
    if not isinstance(shape_params, dict):
        raise InputError(f"shape_params must be a dict, got {type(shape_params).__name__}")
    for key, value in shape_params.items():
        if key not in SHAPE_PARAMS:
            raise InputError(f"unknown shape parameter {key!r}; known: {sorted(SHAPE_PARAMS)}")
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise InputError(f"shape parameter {key!r} must be a number, got {value!r}") from None
        lo, hi = (0.0, 1.0) if key == "eyes_closed" else _PARAM_RANGE
        if not (lo <= v <= hi):
            raise InputError(f"shape parameter {key!r} must lie in [{lo}, {hi}], got {value!r}")
        params[key] = v
    return params


def _vary(params: dict, rng: np.random.Generator) -> tuple[dict, np.ndarray]:
    """The seed's variation: lognormal factors on the shape parameters, mirrored position jitter."""
    out = dict(params)
    for key in sorted(SHAPE_PARAMS):  # fixed order: same seed, same draws
        f = float(np.exp(rng.normal(0.0, _SEED_SPREAD)))
        if key != "eyes_closed":
            out[key] = float(np.clip(params[key] * f, *_PARAM_RANGE))
    jitter = rng.normal(0.0, _POSITION_JITTER_MM, size=(64, 3))
    return out, jitter


# ----------------------------------------------------------------------------
# the implicit head
# ----------------------------------------------------------------------------
def _head_primitives(p: dict, jitter: np.ndarray) -> dict:
    """Primitive table of the head (before the global head_width/face_height/face_depth scale).

    Returns a dict of arrays: ``kind (P,)``, ``op (P,)``, ``k (P,)`` blend
    radius (mm), ``par (P, 8)`` (ellipsoid: centre, radii; capsule: a, b
    endpoints' x, y, z then r_a, r_b packed as a[3], b[3], r_a, r_b), and
    ``names`` for the design landmarks. Paired features are mirrored in x; a
    feature's jitter is shared by its left/right copies (mirrored) so the face
    stays nearly symmetric.
    """
    rows = []
    names = []
    counter = [0]

    def jit(scale=1.0):
        j = jitter[counter[0] % jitter.shape[0]] * scale
        counter[0] += 1
        return j

    def ell(name, c, r, op=_UNION, k=4.0, mirror=False, jscale=1.0):
        j = jit(jscale)
        c = np.asarray(c, float) + j
        r = np.asarray(r, float)
        sides = (1.0, -1.0) if mirror else (1.0,)
        for s in sides:
            cc = c.copy()
            cc[0] = s * c[0] if mirror else c[0]
            rows.append((_ELLIPSOID, op, k, [*cc, *r, 0.0, 0.0]))
            names.append(name + ("_left" if s > 0 else "_right") if mirror else name)

    def cap(name, a, b, ra, rb, op=_UNION, k=4.0, mirror=False):
        j = jit()
        a = np.asarray(a, float) + j
        b = np.asarray(b, float) + j
        sides = (1.0, -1.0) if mirror else (1.0,)
        for s in sides:
            aa, bb = a.copy(), b.copy()
            if mirror:
                aa[0], bb[0] = s * a[0], s * b[0]
            rows.append((_CAPSULE, op, k, [*aa, *bb, ra, rb]))
            names.append(name + ("_left" if s > 0 else "_right") if mirror else name)

    nl, nw = p["nose_length"], p["nose_width"]
    jw, lf, ch = p["jaw_width"], p["lip_fullness"], p["chin_prominence"]
    cb, br = p["cheekbones"], p["brow_ridge"]
    closed = p["eyes_closed"]
    # cranium and the big masses of the face
    ell("cranium", [0.0, 35.0, -10.0], [75.0, 96.0, 100.0], k=0.0, jscale=0.5)
    ell("midface", [0.0, -12.0, 38.0], [60.0, 42.0, 49.0], k=24.0)
    ell("jaw", [0.0, -52.0, 20.0], [52.0 * jw, 40.0, 63.0], k=24.0)
    ell("chin", [0.0, -73.0, 74.0 + 3.0 * (ch - 1.0)], [20.0, 16.0, 15.0 * ch], k=14.0)
    ell("brow", [0.0, 36.0, 75.0], [56.0, 12.0, 16.0 * br], k=14.0)
    ell("cheekbone", [48.0, 9.0, 47.0], [20.0 * cb, 14.0, 26.0 * cb], k=16.0, mirror=True)
    ell("cheek", [35.0, -14.0, 57.0], [26.0, 24.0, 26.0], k=16.0, mirror=True)
    ell("ear", [76.0, 12.0, -12.0], [6.0, 30.0, 17.0], k=6.0, mirror=True)
    cap("neck", [0.0, -70.0, -12.0], [0.0, -200.0, -22.0], 55.0, 57.0, k=24.0)
    # eyes: sockets carved, then an eyeball (open) or a lid (closed) filled in
    ell("socket", [31.0, 27.0, 86.0], [19.0, 13.0, 13.0], op=_SUBTRACT, k=9.0, mirror=True)
    if closed >= 0.5:
        ell("eye", [31.0, 25.0, 68.0], [16.0, 11.5, 12.5], k=6.0, mirror=True)
    else:
        ell("eye", [31.0, 25.0, 68.0], [12.5, 12.5, 12.5], k=2.0, mirror=True)
    # nose
    cap("nose_body", [0.0, 22.0, 80.0], [0.0, -14.0, 74.0 + 22.0 * nl], 5.0 * nw, 13.0 * nw, k=7.0)
    cap("nose_bridge", [0.0, 24.0, 84.0], [0.0, -6.0, 84.0 + 22.0 * nl], 5.5 * nw, 7.5 * nw, k=6.0)
    ell("nose_tip", [0.0, -12.0, 84.0 + 22.0 * nl], [9.5 * nw, 8.5, 9.0], k=5.0)
    ell("ala", [14.0 * nw, -18.5, 90.0 + 2.0 * (nl - 1.0)], [7.5 * nw, 7.0, 8.0], k=5.0, mirror=True)
    ell("columella", [0.0, -20.5, 91.0 + 5.0 * nl], [14.0 * nw, 5.5, 11.0 * nl], k=5.0)
    ell("nostril", [7.0 * nw, -27.0, 94.0 + 4.0 * (nl - 1.0)], [3.0 * nw, 2.2, 4.0], op=_SUBTRACT, k=1.2, mirror=True)
    # mouth
    ell("upper_lip", [0.0, -38.0, 86.5], [25.0, 9.0, 9.0 * lf], k=8.0)
    ell("lower_lip", [0.0, -50.5, 85.0], [22.0, 7.0, 9.0 * lf], k=8.0)
    ell("mouth_slit", [0.0, -44.5, 94.0], [24.0, 1.1, 9.5], op=_SUBTRACT, k=2.0)
    kind, op, k, par = zip(*rows)
    return {
        "kind": np.array(kind, np.int64),
        "op": np.array(op, np.int64),
        "k": np.array(k, np.float64),
        "par": np.array(par, np.float64),
        "names": tuple(names),
    }


def _design_landmarks(prims: dict, p: dict) -> dict:
    """Approximate landmark positions (mm, scaled) from the primitive table; snapped later."""
    par = prims["par"]
    idx = {n: i for i, n in enumerate(prims["names"])}
    scale = np.array([p["head_width"], p["face_height"], p["face_depth"]])

    def c(name):
        return par[idx[name], :3] * scale

    eye_l, eye_r = c("eye_left"), c("eye_right")
    slit = c("mouth_slit")
    chin = c("chin")
    nose = c("nose_tip")
    y_eye = 0.5 * (eye_l[1] + eye_r[1])
    half = par[idx["mouth_slit"], 3] * scale[0] * 0.92
    return {
        "nose_tip": nose,
        "eye_left": eye_l,
        "eye_right": eye_r,
        "mouth_left": slit + [half, 0.0, 0.0],
        "mouth_right": slit - [half, 0.0, 0.0],
        "chin": chin,
        "forehead": np.array([0.0, y_eye + 0.5 * (y_eye - slit[1]), 0.0]),
        "cheek_left": np.array([1.3 * eye_l[0], nose[1], 0.0]),
        "cheek_right": np.array([1.3 * eye_r[0], nose[1], 0.0]),
        "below_chin": np.array([0.0, chin[1] - par[idx["chin"], 4] * scale[1] - 10.0, chin[2] + par[idx["chin"], 5] * scale[2] - 25.0]),
    }


@numba.njit(cache=True, inline="always")
def _smin(a, b, k):
    """Polynomial smooth minimum (Quilez 2013): ``min(a, b) - h^2 k / 4``, ``h = max(k - |a - b|, 0) / k``."""
    if k <= 0.0:
        return min(a, b)
    h = max(k - abs(a - b), 0.0) / k
    return min(a, b) - h * h * k * 0.25


@numba.njit(cache=True, inline="always")
def _prim_distance(kind, q, x, y, z):
    if kind == 0:  # ellipsoid: bound k0 (k0 - 1) / k1 (Quilez 2008)
        px = (x - q[0]) / q[3]
        py = (y - q[1]) / q[4]
        pz = (z - q[2]) / q[5]
        k0 = math.sqrt(px * px + py * py + pz * pz)
        k1 = math.sqrt(px * px / (q[3] * q[3]) + py * py / (q[4] * q[4]) + pz * pz / (q[5] * q[5]))
        if k1 < 1e-12:
            return -min(q[3], min(q[4], q[5]))
        return k0 * (k0 - 1.0) / k1
    # tapered capsule a -> b, radius r_a -> r_b
    bx = q[3] - q[0]
    by = q[4] - q[1]
    bz = q[5] - q[2]
    px = x - q[0]
    py = y - q[1]
    pz = z - q[2]
    bb = bx * bx + by * by + bz * bz
    t = (px * bx + py * by + pz * bz) / bb if bb > 0.0 else 0.0
    t = min(max(t, 0.0), 1.0)
    dx = px - t * bx
    dy = py - t * by
    dz = pz - t * bz
    return math.sqrt(dx * dx + dy * dy + dz * dz) - (q[6] + t * (q[7] - q[6]))


@numba.njit(cache=True)
def _field_kernel(xs, ys, zs, kind, op, k, par, out):  # pragma: no cover - numba kernel
    """Evaluate the smooth CSG field on the grid ``xs x ys x zs`` (already unscaled coordinates)."""
    for i in range(xs.shape[0]):
        for j in range(ys.shape[0]):
            for m in range(zs.shape[0]):
                x = xs[i]
                y = ys[j]
                z = zs[m]
                d = 1e9
                for n in range(kind.shape[0]):
                    dn = _prim_distance(kind[n], par[n], x, y, z)
                    if op[n] == 0:
                        d = _smin(d, dn, k[n])
                    else:  # smooth subtraction: max(d, -dn) smoothed
                        d = -_smin(-d, dn, k[n])
                out[i, j, m] = d


def _mesh_field(prims: dict, res: float, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Marching cubes of the scaled field over the front of the head; outward-oriented triangles."""
    par = prims["par"]
    front = np.where(prims["kind"] == _ELLIPSOID, par[:, 2] + par[:, 5],
                     np.maximum(par[:, 2], par[:, 5]) + np.maximum(par[:, 6], par[:, 7]))
    z_hi = max(128.0, float(front[prims["op"] == _UNION].max()) + 8.0)  # in front of the nose tip
    lo = np.array([-92.0, _CROP_BOTTOM - 8.0, _CROP_Z - 6.0]) * scale
    hi = np.array([92.0, _CROP_TOP + 8.0, z_hi]) * scale
    n = np.ceil((hi - lo) / res).astype(int) + 1
    axes = [lo[a] + res * np.arange(n[a]) for a in range(3)]
    vol = np.empty(tuple(n), dtype=np.float64)
    # the field is evaluated in unscaled coordinates; scaling the distance by the mean factor
    # keeps it ~ a distance in mm (only its zero set matters for meshing)
    _field_kernel(axes[0] / scale[0], axes[1] / scale[1], axes[2] / scale[2],
                  prims["kind"], prims["op"], prims["k"], prims["par"], vol)
    vol *= float(scale.mean())
    verts, faces, _, _ = marching_cubes(vol, 0.0, spacing=(res, res, res), gradient_direction="ascent",
                                        allow_degenerate=False)
    verts = verts + lo
    faces = faces.astype(np.int64)
    # orient outwards: the field grows outwards, so outward normals follow its gradient
    v = verts[faces]
    fn = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    front = verts[faces[:, 0], 2] > np.percentile(verts[:, 2], 90)
    if np.sum(fn[front, 2]) < 0:
        faces = faces[:, ::-1].copy()
    return verts.astype(np.float64), faces


def _taubin_smooth(vertices: np.ndarray, faces: np.ndarray, *, iterations: int,
                   lam: float = 0.5, mu: float = -0.53) -> np.ndarray:
    """Taubin lambda|mu smoothing with the uniform Laplacian (Taubin 1995, §4); boundary vertices fixed."""
    edges, _ = unique_edges(faces, vertices.shape[0])
    n = vertices.shape[0]
    adj = sp.coo_matrix((np.ones(2 * len(edges)), (np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]])),
                        shape=(n, n)).tocsr()
    deg = np.asarray(adj.sum(axis=1)).ravel()
    avg = sp.diags(1.0 / np.maximum(deg, 1.0)) @ adj
    fixed = _boundary_vertices(faces, n)
    v = vertices.copy()
    for _ in range(iterations):
        for f in (lam, mu):
            delta = avg @ v - v
            delta[fixed] = 0.0
            v = v + f * delta
    return v


def _boundary_vertices(faces: np.ndarray, n: int) -> np.ndarray:
    edges, he = unique_edges(faces, n)
    count = np.bincount(he.ravel(), minlength=len(edges))
    b = edges[count == 1].ravel()
    mask = np.zeros(n, dtype=bool)
    mask[b] = True
    return mask


# ----------------------------------------------------------------------------
# crop to a disk
# ----------------------------------------------------------------------------
def _crop_mask(vertices: np.ndarray, faces: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Faces of the front of the head: in front of the ears, from the hairline down to the neck."""
    c = vertices[faces].mean(axis=1)
    return (c[:, 2] > _CROP_Z * scale[2]) & (c[:, 1] < _CROP_TOP * scale[1]) & (c[:, 1] > _CROP_BOTTOM * scale[1])


def _crop_to_disk(vertices: np.ndarray, faces: np.ndarray, keep: np.ndarray,
                  max_rounds: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """The largest component of ``faces[keep]``, its holes filled and pinches removed, as a disk.

    Holes (components of the complement not reaching the open edge of the
    meshing grid or the outer crop) are added back; vertices where the
    selection meets itself only at a corner (a non-manifold "bow tie") get
    their whole one-ring added. Repeats until the selection has one boundary
    loop and Euler characteristic 1.
    """
    n_v = vertices.shape[0]
    edges, he = unique_edges(faces, n_v)
    n_f = faces.shape[0]
    # face adjacency through shared edges
    inc = sp.csr_matrix((np.ones(he.size), (np.repeat(np.arange(n_f), 3), he.ravel())), shape=(n_f, len(edges)))
    adj = (inc @ inc.T).tocsr()
    adj.setdiag(0)
    adj.eliminate_zeros()
    sel = _largest(adj, keep)
    vf = sp.csr_matrix((np.ones(faces.size), (faces.ravel(), np.repeat(np.arange(n_f), 3))), shape=(n_v, n_f))
    # faces on the open edge of the meshing grid: the complement's components that reach it are outside
    open_edge = np.bincount(he.ravel(), minlength=len(edges)) == 1
    on_grid_edge = open_edge[he].any(axis=1)
    for _ in range(max_rounds):
        # fill holes: components of the complement that are neither the largest nor reach the grid edge
        rest = ~sel
        if rest.any():
            idx = np.flatnonzero(rest)
            n_c, lab = sp.csgraph.connected_components(adj[idx][:, idx], directed=False)
            if n_c > 1:
                outside = np.zeros(n_c, dtype=bool)
                outside[np.argmax(np.bincount(lab))] = True
                outside[np.unique(lab[on_grid_edge[idx]])] = True
                sel[idx[~outside[lab]]] = True
        f = faces[sel]
        e_sel, he_sel = unique_edges(f, n_v)
        count = np.bincount(he_sel.ravel(), minlength=len(e_sel))
        bnd = e_sel[count == 1]
        bdeg = np.bincount(bnd.ravel(), minlength=n_v)
        pinched = np.flatnonzero(bdeg > 2)
        if pinched.size == 0:
            used = np.unique(f)
            chi = used.size - len(e_sel) + f.shape[0]
            if chi == 1 and _n_loops(bnd) == 1:
                break
            # a handle or several loops that are not pinches: grow by one ring of the boundary
            pinched = np.unique(bnd)
        ring = np.unique(vf[pinched].indices)
        sel[ring] = True
        sel = _largest(adj, sel)
    else:
        raise GeometryError("procedural face: the crop of the front of the head is not a disk "
                            "(extreme shape parameters?)")
    f = faces[sel]
    used, inverse = np.unique(f, return_inverse=True)
    return vertices[used], inverse.reshape(f.shape).astype(np.int64)


def _largest(adj: sp.csr_matrix, sel: np.ndarray) -> np.ndarray:
    idx = np.flatnonzero(sel)
    n_c, lab = sp.csgraph.connected_components(adj[idx][:, idx], directed=False)
    out = np.zeros(sel.shape, dtype=bool)
    out[idx[lab == np.argmax(np.bincount(lab))]] = True
    return out


def _n_loops(boundary_edges: np.ndarray) -> int:
    if boundary_edges.size == 0:
        return 0
    v, inv = np.unique(boundary_edges.ravel(), return_inverse=True)
    e = inv.reshape(-1, 2)
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(v.size, v.size))
    n, _ = sp.csgraph.connected_components(g, directed=False)
    return int(n)


def _simplify(vertices: np.ndarray, faces: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadric-error edge collapses down to ``max_faces`` (Garland & Heckbert 1997; libigl ``qslim``)."""
    v, f, _, _ = igl.qslim(np.asfortranarray(vertices), np.asfortranarray(faces.astype(np.int32)), int(max_faces))
    f = np.asarray(f, dtype=np.int64)
    used, inverse = np.unique(f, return_inverse=True)
    return np.ascontiguousarray(np.asarray(v)[used], dtype=np.float64), inverse.reshape(f.shape)
