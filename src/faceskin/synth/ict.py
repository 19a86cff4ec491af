"""Faces of many shapes in one uv space: the ICT Face Model Light (Li et al. 2020; MIT).

``../shared/refdata/heads/ict-facekit`` holds a generic neutral face, head and
neck (11,248 vertices, mm, +y up, facing +z, quads and a few triangles) with
one uv layout, 100 PCA identity modes built from light-stage scans (offsets
from the neutral vertices; a face is ``neutral + sum_i w_i modes_i`` with
``w_i ~ N(0, 1)``) and 68 landmarks. Every identity shares the topology and
the uvs, so the maps of different faces correspond texel for texel: the
paper's common uv space (PAPER.md §7).

The source's uvs are two UDIM-style islands (the face in ``u`` [0, 1), the
head and neck in [1, 2)); faceskin lays them into one square atlas
(:data:`ATLAS`): the face island scaled by 2/3 into the atlas's left 2/3
(its bottom two thirds, in faceskin's top-left uv convention rows 1/3 to 1),
the head and neck scaled by 1/3 into the top-right third. At 1024^2 maps a
face texel is about 0.43 mm, a head texel about 1.2 mm. The loaded mesh is
triangulated and split at uv seams (:func:`faceskin.io.mesh.read_mesh`:
11,657 vertices, 22,288 triangles); :attr:`ICTModel.source_index` maps each
of its vertices back to the model's.
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from faceskin.errors import FileFormatError, InputError, MissingFileError
from faceskin.io.mesh import read_mesh
from faceskin.model.mesh import TriMesh
from faceskin.synth.face import FaceLandmarks, snap_landmarks

__all__ = ["ATLAS", "ICT_DIR", "N_IDENTITY_MODES", "ICTModel", "ict_face", "ict_landmarks", "identity_weights", "load_ict"]

ICT_DIR = Path(__file__).resolve().parents[3] / ".." / "shared" / "refdata" / "heads" / "ict-facekit"
"""Where the model is read from by default (the repository's ``../shared/refdata``)."""
N_IDENTITY_MODES = 100
ATLAS = ((0.0, 1.0 / 3.0, 2.0 / 3.0), (2.0 / 3.0, 0.0, 1.0 / 3.0))
"""``(u0, v0, scale)`` of the face island and of the head-and-neck island in the atlas (module docstring)."""


@dataclass(frozen=True)
class ICTModel:
    """The loaded model (module docstring).

    Attributes
    ----------
    neutral : (V, 3) float64
        Neutral positions of the split mesh's vertices, mm.
    faces : (F, 3) int64
    uvs : (V, 2) float64
        Atlas uvs in [0, 1) (faceskin's top-left convention).
    source_index : (V,) int64
        The model vertex (0 ... 11,247) of each split vertex.
    modes : (100, 11248, 3) float32
        Identity modes, mm, per model vertex.
    landmarks : dict
        ``"multi_pie_68"``, ``"jawline_left"``, ``"jawline_right"``: model vertex
        indices (as in ``landmarks.json``); ``"regions"``: inclusive model vertex ranges.
    """

    neutral: np.ndarray
    faces: np.ndarray
    uvs: np.ndarray
    source_index: np.ndarray
    modes: np.ndarray
    landmarks: dict

    def split_vertices(self, model_vertices) -> np.ndarray:
        """The first split vertex of each model vertex index (a landmark's vertex in the loaded mesh)."""
        idx = np.asarray(model_vertices, dtype=np.int64)
        first = np.full(self.modes.shape[1], -1, np.int64)
        order = np.argsort(self.source_index, kind="stable")
        src = self.source_index[order]
        starts = np.flatnonzero(np.r_[True, src[1:] != src[:-1]])
        first[src[starts]] = order[starts]
        return first[idx]


def _atlas(uv: np.ndarray) -> np.ndarray:
    out = np.empty_like(uv)
    head = uv[:, 0] >= 1.0
    for island, mask in ((0, ~head), (1, head)):
        u0, v0, s = ATLAS[island]
        out[mask, 0] = u0 + s * (uv[mask, 0] - island)
        out[mask, 1] = v0 + s * uv[mask, 1]
    return out


@functools.lru_cache(maxsize=2)
def _load(root: str) -> ICTModel:
    root_p = Path(root)
    files = {name: root_p / name for name in ("neutral.obj", "identity_modes.npz", "landmarks.json")}
    for f in files.values():
        if not f.is_file():
            raise MissingFileError(f, "the ICT Face Model Light file is missing (../shared/refdata/heads/ict-facekit)")
    mesh = read_mesh(files["neutral.obj"])
    if mesh.uvs is None:
        raise FileFormatError(files["neutral.obj"], "the ICT neutral mesh has no uvs")
    with open(files["neutral.obj"], encoding="utf-8") as fh:
        model_v = np.array([line.split()[1:4] for line in fh if line.startswith("v ")], dtype=np.float64)
    dist, source = cKDTree(model_v).query(mesh.vertices)
    if dist.max() > 1e-9 or np.unique(source).size != model_v.shape[0]:
        raise FileFormatError(files["neutral.obj"], "the loaded vertices do not map one to one onto the OBJ's")
    try:
        with np.load(files["identity_modes.npz"]) as z:
            modes = np.asarray(z["modes"], dtype=np.float32)
    except (OSError, ValueError, KeyError) as exc:
        raise FileFormatError(files["identity_modes.npz"], f"not a readable identity-mode table: {exc}") from None
    if modes.shape[1:] != model_v.shape:
        raise FileFormatError(files["identity_modes.npz"], f"modes must be [n, {model_v.shape[0]}, 3], "
                                                           f"got {modes.shape}")
    try:
        landmarks = json.loads(files["landmarks.json"].read_text(encoding="utf-8"))
        idx = np.asarray(landmarks["multi_pie_68"], dtype=np.int64)
    except (ValueError, KeyError, TypeError) as exc:
        raise FileFormatError(files["landmarks.json"], f"not the ICT landmark file: {exc}") from None
    if idx.shape != (68,) or idx.min() < 0 or idx.max() >= model_v.shape[0]:
        raise FileFormatError(files["landmarks.json"], "multi_pie_68 must hold 68 vertex indices of the model")
    return ICTModel(neutral=mesh.vertices, faces=mesh.faces, uvs=_atlas(mesh.uvs), source_index=source,
                    modes=modes, landmarks=landmarks)


def load_ict(root=ICT_DIR) -> ICTModel:
    """The ICT Face Model Light at ``root`` (cached); MissingFileError / FileFormatError naming a bad file."""
    return _load(str(Path(root).resolve()))


def identity_weights(seed: int, n_modes: int = N_IDENTITY_MODES) -> np.ndarray:
    """``n_modes`` identity weights drawn from N(0, 1) (``numpy.random.default_rng(seed)``)."""
    if isinstance(n_modes, bool) or not 0 <= int(n_modes) <= N_IDENTITY_MODES:
        raise InputError(f"n_modes must lie in [0, {N_IDENTITY_MODES}], got {n_modes!r}")
    return np.random.default_rng(int(seed)).standard_normal(int(n_modes))


def ict_face(weights=None, *, seed: int | None = None, root=ICT_DIR, name: str | None = None) -> TriMesh:
    """One identity of the model as a TriMesh (mm, atlas uvs): ``neutral + sum_i weights_i modes_i``.

    ``weights`` (up to 100 values; the rest 0), or ``seed`` for
    :func:`identity_weights` of all 100; neither: the neutral face.
    """
    model = load_ict(root)
    if weights is not None and seed is not None:
        raise InputError("give identity weights or a seed, not both")
    w = identity_weights(seed) if seed is not None else np.zeros(0) if weights is None else \
        np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.size > model.modes.shape[0] or not np.isfinite(w).all():
        raise InputError(f"identity weights must be at most {model.modes.shape[0]} finite values, got {w.size}")
    offset = np.tensordot(w, model.modes[:w.size].astype(np.float64), axes=1) if w.size else 0.0
    vertices = model.neutral + (offset[model.source_index] if w.size else 0.0)
    label = name or ("ict-neutral" if not w.size else f"ict-seed{seed}" if seed is not None else "ict")
    return TriMesh(vertices, model.faces.copy(), model.uvs.copy(), name=label)


def ict_landmarks(mesh: TriMesh, root=ICT_DIR) -> FaceLandmarks:
    """The :class:`~faceskin.synth.face.FaceLandmarks` of an ICT face, from its 68 Multi-PIE landmarks.

    ``mesh`` is :func:`ict_face` (or its Loop subdivision, whose first
    vertices are the original ones). Multi-PIE indices, 0-based: 8 menton,
    30 nose tip, 36-41 / 42-47 the subject's right / left eye, 48 / 54 the
    right / left mouth corner, 51 / 57 the upper / lower lip's middle. From
    them, with the anthropometric placements of
    :func:`~faceskin.synth.face.find_landmarks` (Farkas 1994):

    * ``eye_*``: on the upper lid (mean of the lid's two middle points, 37-38
      / 43-44), 2 mm above it -- the model has no eyeballs, so the pupil's
      position is a hole;
    * ``mouth_*``: 48 / 54; ``chin`` (pogonion): on the midline 35 % of the
      way from the menton up to the lower lip;
    * ``forehead``: on the midline ``0.5 (y_eye - y_mouth)`` above the eyes;
      ``cheek_*``: ``1.3`` x half the inter-eye distance beside the midline,
      at the nose tip's height;
    * ``below_chin``: where a ray rising at 30 degrees towards the point
      ``10 s`` below the menton and ``25 s`` behind the chin meets the
      skin (``s`` = nose-to-chin height / 70 mm).

    All are projected onto the surface (:func:`~faceskin.synth.face.snap_landmarks`),
    so a landmark sits on the same part of every identity's face, and on the
    same texels of the common uv space to within a few texels.
    """
    model = load_ict(root)
    idx = model.split_vertices(model.landmarks["multi_pie_68"])
    if idx.max() >= mesh.n_vertices:
        raise InputError(f"mesh '{mesh.name}' is not an ICT face ({mesh.n_vertices} vertices)")
    p = mesh.vertices[idx]
    eye_r = 0.5 * (p[37] + p[38]) + [0.0, 2.0, 0.0]
    eye_l = 0.5 * (p[43] + p[44]) + [0.0, 2.0, 0.0]
    mid_x = 0.5 * (eye_l[0] + eye_r[0])
    y_eye = 0.5 * (eye_l[1] + eye_r[1])
    y_mouth = 0.5 * (p[48, 1] + p[54, 1])
    half_ipd = 0.5 * abs(eye_l[0] - eye_r[0])
    nose = p[30]
    y_chin = p[8, 1] + 0.35 * (p[57, 1] - p[8, 1])
    s = (nose[1] - y_chin) / 70.0
    z0 = float(mesh.vertices[:, 2].max()) + 50.0
    points = {
        "nose_tip": nose,
        "eye_left": eye_l, "eye_right": eye_r,
        "mouth_left": p[54], "mouth_right": p[48],
        "chin": (p[8, 0], y_chin, z0),
        "forehead": (mid_x, y_eye + 0.5 * (y_eye - y_mouth), z0),
        "cheek_left": (mid_x + 1.3 * half_ipd, nose[1], z0),
        "cheek_right": (mid_x - 1.3 * half_ipd, nose[1], z0),
        "below_chin": (p[8, 0], p[8, 1] - 10.0 * s, p[8, 2] - 25.0 * s),
    }
    return snap_landmarks(mesh, points, snap_nose_tip=True)
