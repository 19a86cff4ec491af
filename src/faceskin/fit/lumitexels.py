"""Lumitexels: every (camera, light) observation of every surfel (PAPER.md §2).

A *lumitexel* is the list of reflectance samples of one surface point, one per
camera x light pair that sees and lights it. Each sample is the observed
radiance divided by the light's irradiance **without** the cosine
(PAPER.md §4, "cosine on the basis, not divided out of the data")::

    fr_cos = L(wo) / (I / d^2)  =  fr(wi, wo) cos(theta_i)          (per RGB channel)

with ``L`` the HDR pixel value, ``I`` the light's RGB radiant intensity and
``d`` the surfel-light distance (mm). The BRDF value is ``fr = fr_cos / cos_i``
with ``cos_i`` taken against whichever normal the caller trusts (the scan's, or
the fine-scale normal of :mod:`faceskin.fit.normals`).

Surfels
-------
By default one surfel per texel of the ``size x size`` output maps
(:func:`texture_surfels`, the scan's own uvs), so every lumitexel is one texel
of the fitted maps and a virtual capture's results compare texel for texel
with its ground truth. :func:`subdivided_surfels` gives the paper's choice:
one surfel per vertex of the Loop-subdivided scan (0.5-1 M).

Which samples a surfel gets
---------------------------
For surfel ``p`` (smooth normal ``n``, triangle normal ``n_g``), camera ``c``
and light ``l``, in this order (the first test that fails names the category
the pair is counted in, :class:`LumitexelCounts`):

1. *candidate*: ``p`` faces the camera and the light (``n . w > 0`` and
   ``n_g . w > 0`` for ``w = wo`` and ``w = wi``) and image ``(c, l)`` exists;
2. *in frame*: the projection lies in ``[1/2, W - 1/2] x [1/2, H - 1/2]``
   pixels, where the four bilinear taps exist (for the box filter: the whole
   box inside the image) -- else ``n_out_of_frame``;
3. *visible*: the camera's ray towards ``p`` hits the mesh first at ``p``
   (``|t - |c - p|| <= depth_tol_mm``), and the segment from ``p`` (offset
   ``epsilon_mm`` along ``n_g``) to the light is unoccluded -- else
   ``n_occluded``;
4. *clean footprint*: every pixel the filter reads sees the same surface --
   the camera ray through that pixel's centre hits within
   ``EDGE_FACTOR * s_px / max(cos_o, 0.1) + depth_tol_mm`` of ``p``, ``s_px``
   the pixel's footprint at ``p``'s depth -- else ``n_edge`` (the sample would
   mix in the background or an occluding contour);
5. no read pixel is NaN / Inf -- else ``n_nan``; none is saturated
   (``>= rig.full_well (1 - 1e-6)`` in any channel, or flagged by the caller)
   -- else ``n_saturated``;
6. otherwise the pair is a sample (``n_samples``).

So per surfel ``n_candidates = n_samples + n_out_of_frame + n_occluded +
n_edge + n_nan + n_saturated`` exactly.

Bad input
---------
What the capture lacks or gets wrong is either refused or left out, counted
(:attr:`LumitexelStore.input_counts`) and reported in one line per problem
(:attr:`LumitexelStore.warnings`); a sample is never made from a bad pixel:

* *missing images*: the (camera, light) pairs without an image give no
  candidates (``n_missing_images``; a camera or light without any image,
  ``n_missing_cameras`` / ``n_missing_lights``, is named). No image at all:
  :class:`~faceskin.errors.MissingFileError` naming the capture's
  ``images/`` folder.
* *an image of the wrong size*: refused before anything is measured
  (:meth:`~faceskin.io.capture_bundle.ImageStore.check_sizes`: a
  :class:`~faceskin.errors.FileFormatError` naming the file, its size and the
  camera's): a calibration that disagrees with its images gives garbage.
* *NaN / Inf pixels* (in-memory captures; the on-disk bundle refuses such an
  image, :mod:`faceskin.io.capture_bundle`): their samples are left out and
  counted in ``n_nan``; a warning names the worst images when more than
  ``NAN_WARN_FRACTION`` of the read samples are lost.
* *a saturated light*: its saturated samples are left out (``n_saturated``);
  a light with at least ``SATURATED_LIGHT_FRACTION`` of its samples
  saturated is named (``n_saturated_lights``).
* *a camera that sees nothing* (its pose in ``rig.json`` points away from the
  head, or the scan is elsewhere): named (``n_blind_cameras``), its images
  are not read. If no camera sees the scan:
  :class:`~faceskin.errors.GeometryError`; if no sample is left at all (every
  pixel saturated or NaN): :class:`~faceskin.errors.InputError`, both naming
  the capture.

Filtering: ``"bilinear"`` (default) interpolates the image at the projected
point; ``"box"`` averages it over a square matching the surfel's projected
footprint, ``max(1, sqrt(area cos_o) f / z)`` pixels wide (exact area
integral of the piecewise-constant pixels through a summed-area table; a
1-pixel box is the bilinear interpolation).

Storage
-------
Samples stream camera by camera (and light by light within a camera) into
per-tile chunks of ``tile_size`` consecutive surfels (16,384 by default); at
the end every tile is sorted into a CSR layout (samples of a surfel
contiguous, by camera then light). With ``store_dir`` the tiles are ``.npy``
files opened as memory maps (a paper-scale capture, ~0.5 G samples of 16
bytes, never has to fit in memory), written atomically (manifest
``lumitexels.json`` last); without it, in memory. Per sample only
``(camera int16, light int16, fr_cos 3 x float32)`` is stored: the directions
are exact functions of the surfel position and the calibrated light and camera
positions and are computed when a tile is used
(:class:`LumitexelTile`).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numba
import numpy as np

from faceskin._parallel import parallel_for
from faceskin._progress import progress as progress_bar
from faceskin.errors import FileFormatError, GeometryError, InputError, MissingFileError
from faceskin.geometry.raycast import DEFAULT_EPSILON_MM, RayCaster
from faceskin.geometry.subdivision import subdivide_to
from faceskin.geometry.surfels import Surfels, surfels_from_mesh, surfels_from_texture
from faceskin.geometry.topology import smooth_vertex_normals
from faceskin.io.atomic import atomic_dir
from faceskin.io.manifest import read_json, write_json
from faceskin.io.capture_bundle import CaptureBundle, image_relpath
from faceskin.model.mesh import TriMesh
from faceskin.model.skin import local_frame

__all__ = [
    "COUNT_FIELDS",
    "EDGE_FACTOR",
    "FILTERS",
    "INPUT_COUNT_FIELDS",
    "NAN_WARN_FRACTION",
    "SATURATED_LIGHT_FRACTION",
    "LumitexelCounts",
    "LumitexelStore",
    "LumitexelTile",
    "SurfelSet",
    "extract_lumitexels",
    "subdivided_surfels",
    "texture_surfels",
]

STORE_MANIFEST = "lumitexels.json"
STORE_FORMAT = "faceskin.lumitexels"
STORE_SCHEMA_VERSION = 1
FILTERS = ("bilinear", "box")
EDGE_FACTOR = 2.0
"""Footprint test: a read pixel must see the surface within this many pixel footprints (over cos_o) of the surfel."""
SATURATION_RTOL = 1e-6
"""A pixel is saturated at ``>= full_well * (1 - SATURATION_RTOL)`` in any channel."""
NAN_WARN_FRACTION = 1e-3
"""A warning when more than this fraction of the samples read from images hit a NaN / Inf pixel."""
SATURATED_LIGHT_FRACTION = 0.5
"""A light with at least this fraction of its read samples saturated is named in a warning."""
INPUT_COUNT_FIELDS = ("n_missing_images", "n_missing_cameras", "n_missing_lights", "n_blind_cameras",
                      "n_saturated_lights")
_MIN_COS_EDGE = 0.1
_FLUSH_SAMPLES = 1 << 22  # buffered samples of one camera before they are written as chunks

COUNT_FIELDS = ("n_samples", "n_out_of_frame", "n_occluded", "n_edge", "n_nan", "n_saturated")

# camera status of a surfel (per camera)
_NOT_FACING, _OUT_OF_FRAME, _OCCLUDED, _EDGE, _OK = 0, 1, 2, 3, 4


# ----------------------------------------------------------------------------
# surfels
# ----------------------------------------------------------------------------
@dataclass(eq=False)
class SurfelSet:
    """The surface points whose lumitexels are measured.

    Attributes
    ----------
    surfels : Surfels
        Positions (mm), unit smooth normals, areas (mm^2), uvs.
    horizon_normal : (N, 3) float64
        Normal of the horizon / self-shadow test and of the shadow-ray offset:
        the triangle's normal for texture surfels, the vertex normal for vertex surfels.
    mesh : TriMesh
        The surface the surfels lie on, against which visibility rays are cast.
    texels : (N, 2) int64 or None
        ``(row, col)`` of each surfel's texel in a ``size x size`` map
        (texture surfels), None for vertex surfels.
    size : int or None
        The map resolution of ``texels``.
    kind : str
        ``"texture"`` or ``"vertex"``.
    """

    surfels: Surfels
    horizon_normal: np.ndarray
    mesh: TriMesh
    texels: np.ndarray | None = None
    size: int | None = None
    kind: str = "texture"

    def __len__(self) -> int:
        return len(self.surfels)


def texture_surfels(mesh: TriMesh, size: int) -> SurfelSet:
    """One surfel per texel of a ``size x size`` map that the mesh's uvs cover.

    Parameters
    ----------
    mesh : TriMesh
        The scan (mm) with uvs (glTF convention).
    size : int
        Map resolution (default of the fit: 1024; the paper: 2048).

    Returns
    -------
    SurfelSet
        Surfels in row-major texel order (a tile of consecutive surfels is a
        band of texture rows).

    Raises
    ------
    GeometryError
        The mesh has no uvs (parameterise it, or use :func:`subdivided_surfels`).
    """
    if not isinstance(mesh, TriMesh):
        raise InputError(f"texture_surfels needs a TriMesh, got {type(mesh).__name__}")
    if mesh.uvs is None:
        raise GeometryError(
            f"mesh '{mesh.name}' has no uvs: texture surfels need a uv map "
            "(faceskin.geometry.parameterize), or use subdivided_surfels()"
        )
    surfels, texels = surfels_from_texture(mesh, size)
    return SurfelSet(surfels=surfels, horizon_normal=mesh.face_normals()[surfels.face], mesh=mesh,
                     texels=texels, size=int(size), kind="texture")


def subdivided_surfels(mesh: TriMesh, *, n_vertices: int = 500_000) -> SurfelSet:
    """One surfel per vertex of the Loop-subdivided scan (PAPER.md §2: 0.5-1 M).

    Parameters
    ----------
    mesh : TriMesh
        The scan (mm), uvs optional (carried through the subdivision).
    n_vertices : int, keyword-only
        Subdivide until at least this many vertices (:func:`~faceskin.geometry.subdivide_to`).

    Returns
    -------
    SurfelSet
        ``mesh`` is the subdivided mesh (visibility is traced against it);
        ``texels`` is None (bake by uv, :func:`faceskin.fit.bake.bake_maps`).

    Notes
    -----
    Subdivision smooths the surface: its vertices lie up to ~1 mm off the
    scanned triangles the images show. Use a ``depth_tol_mm`` of that order in
    :func:`extract_lumitexels`.
    """
    sub = subdivide_to(mesh, int(n_vertices))
    normals = smooth_vertex_normals(sub)
    surfels = surfels_from_mesh(sub, normals=normals)
    return SurfelSet(surfels=surfels, horizon_normal=surfels.normal.copy(), mesh=sub, texels=None, size=None,
                     kind="vertex")


# ----------------------------------------------------------------------------
# counts, tiles, store
# ----------------------------------------------------------------------------
@dataclass(eq=False)
class LumitexelCounts:
    """Per-surfel accounting of the candidate (camera, light) pairs (module docstring).

    Every attribute is an ``(N,)`` int64 array; ``n_candidates`` is their sum.
    ``n_cameras`` counts the cameras that gave the surfel at least one sample.
    """

    n_samples: np.ndarray
    n_out_of_frame: np.ndarray
    n_occluded: np.ndarray
    n_edge: np.ndarray
    n_nan: np.ndarray
    n_saturated: np.ndarray
    n_cameras: np.ndarray

    @property
    def n_candidates(self) -> np.ndarray:
        return sum(getattr(self, f) for f in COUNT_FIELDS)

    def totals(self) -> dict[str, int]:
        """Sums over all surfels of every count."""
        out = {f: int(getattr(self, f).sum()) for f in COUNT_FIELDS}
        out["n_candidates"] = int(self.n_candidates.sum())
        return out

    def as_dict(self) -> dict[str, np.ndarray]:
        return {f: getattr(self, f) for f in (*COUNT_FIELDS, "n_cameras")}


@dataclass(eq=False)
class LumitexelTile:
    """The lumitexels of surfels ``start:stop``, samples in CSR order.

    Attributes
    ----------
    start, stop : int
        Global indices of the tile's first and one-past-last surfel.
    offsets : (n + 1,) int64
        Samples of local surfel ``j`` are ``offsets[j]:offsets[j + 1]``.
    camera, light : (M,) int16
        Camera and light index of each sample (sorted by camera, then light, per surfel).
    fr_cos : (M, 3) float32
        ``L / (I / d^2)`` per RGB channel (``fr cos_i``; module docstring).
    position, normal : (n, 3) float64
        The tile's surfels (mm; unit smooth normals).
    light_position : (L, 3) float64, camera_center : (C, 3) float64
        Of the rig (mm).

    Derived per-sample quantities (computed on first access, float64):
    ``wi``, ``wo`` (M, 3) unit world directions to the light and to the
    camera; ``wi_local``, ``wo_local`` in the frame ``(t, s, n)`` of the
    surfel's smooth normal (:func:`faceskin.model.skin.local_frame`);
    ``cos_i``, ``cos_o`` (M,) against that normal; ``light_distance`` (M,) mm.
    """

    start: int
    stop: int
    offsets: np.ndarray
    camera: np.ndarray
    light: np.ndarray
    fr_cos: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    light_position: np.ndarray
    camera_center: np.ndarray

    @property
    def n_surfels(self) -> int:
        return self.stop - self.start

    @property
    def n_total(self) -> int:
        """Samples in the tile."""
        return int(self.offsets[-1])

    @property
    def n_samples(self) -> np.ndarray:
        """(n,) samples per surfel."""
        return np.diff(self.offsets)

    @cached_property
    def sample_surfel(self) -> np.ndarray:
        """(M,) local surfel index of each sample."""
        return np.repeat(np.arange(self.n_surfels, dtype=np.int64), self.n_samples)

    @cached_property
    def _geometry(self):
        m = self.n_total
        wi, wo, dist = np.empty((m, 3)), np.empty((m, 3)), np.empty(m)
        if m:
            parallel_for(_directions_kernel, self.n_surfels,
                         (np.ascontiguousarray(self.offsets, dtype=np.int64), np.ascontiguousarray(self.position, dtype=np.float64),
                          np.ascontiguousarray(self.light), np.ascontiguousarray(self.camera),
                          np.ascontiguousarray(self.light_position, dtype=np.float64),
                          np.ascontiguousarray(self.camera_center, dtype=np.float64), wi, wo, dist),
                          None, min_items=256)
        return wi, wo, dist

    @property
    def wi(self) -> np.ndarray:
        return self._geometry[0]

    @property
    def wo(self) -> np.ndarray:
        return self._geometry[1]

    @property
    def light_distance(self) -> np.ndarray:
        return self._geometry[2]

    @cached_property
    def _frames(self):
        t, s, n = local_frame(self.normal)
        return t[self.sample_surfel], s[self.sample_surfel], n[self.sample_surfel]

    def _local(self, d: np.ndarray) -> np.ndarray:
        t, s, n = self._frames
        return np.stack([np.einsum("ij,ij->i", d, t), np.einsum("ij,ij->i", d, s), np.einsum("ij,ij->i", d, n)], 1)

    @cached_property
    def wi_local(self) -> np.ndarray:
        return self._local(self.wi)

    @cached_property
    def wo_local(self) -> np.ndarray:
        return self._local(self.wo)

    @property
    def cos_i(self) -> np.ndarray:
        return self.wi_local[:, 2]

    @property
    def cos_o(self) -> np.ndarray:
        return self.wo_local[:, 2]

    def part(self, j0: int, j1: int) -> LumitexelTile:
        """Local surfels ``j0:j1`` as a tile of their own (global ``start + j0 : start + j1``; views, no copies).

        The per-sample arrays a stage derives (directions, frames, gathers)
        then exist for one part at a time: a tile's stages run part by part to
        bound their memory (:mod:`faceskin.fit.pipeline`).
        """
        j0, j1 = int(j0), int(j1)
        if not 0 <= j0 <= j1 <= self.n_surfels:
            raise InputError(f"part {j0}:{j1} outside the tile's {self.n_surfels} surfels")
        lo, hi = int(self.offsets[j0]), int(self.offsets[j1])
        return LumitexelTile(start=self.start + j0, stop=self.start + j1, offsets=np.asarray(self.offsets[j0:j1 + 1]) - lo,
                             camera=self.camera[lo:hi], light=self.light[lo:hi], fr_cos=self.fr_cos[lo:hi],
                             position=self.position[j0:j1], normal=self.normal[j0:j1],
                             light_position=self.light_position, camera_center=self.camera_center)

    def parts(self, n: int) -> Iterator[LumitexelTile]:
        """The tile in consecutive parts of at most ``n`` surfels (:meth:`part`)."""
        n = max(1, int(n))
        for j0 in range(0, self.n_surfels, n):
            yield self.part(j0, min(j0 + n, self.n_surfels))

    def lumitexel(self, j: int) -> dict[str, np.ndarray]:
        """The samples of local surfel ``j`` as a dict (``camera``, ``light``, ``fr_cos``, ``wi``, ``wo``, ...)."""
        s = slice(int(self.offsets[j]), int(self.offsets[j + 1]))
        return {"camera": self.camera[s], "light": self.light[s], "fr_cos": self.fr_cos[s], "wi": self.wi[s],
                "wo": self.wo[s], "wi_local": self.wi_local[s], "wo_local": self.wo_local[s],
                "cos_i": self.cos_i[s], "cos_o": self.cos_o[s]}


@numba.njit(cache=True, nogil=True)
def _directions_kernel(offsets, position, light, camera, light_pos, cam_center, wi, wo, dist, start, stop):  # pragma: no cover
    """Unit directions to the light and the camera, and the light distance, of surfels ``start:stop``'s samples."""
    for j in range(start, stop):
        px, py, pz = position[j, 0], position[j, 1], position[j, 2]
        for q in range(offsets[j], offsets[j + 1]):
            li, ci = light[q], camera[q]
            ax, ay, az = light_pos[li, 0] - px, light_pos[li, 1] - py, light_pos[li, 2] - pz
            d = np.sqrt(ax * ax + ay * ay + az * az)
            wi[q, 0], wi[q, 1], wi[q, 2] = ax / d, ay / d, az / d
            dist[q] = d
            bx, by, bz = cam_center[ci, 0] - px, cam_center[ci, 1] - py, cam_center[ci, 2] - pz
            e = np.sqrt(bx * bx + by * by + bz * bz)
            wo[q, 0], wo[q, 1], wo[q, 2] = bx / e, by / e, bz / e


@dataclass(eq=False)
class LumitexelStore:
    """All lumitexels of a capture, tile by tile (:func:`extract_lumitexels`).

    Attributes
    ----------
    surfel_set : SurfelSet
    counts : LumitexelCounts
    tile_size : int
    light_position : (L, 3) float64, light_intensity : (L, 3) float64
    camera_center : (C, 3) float64
    full_well : float
    n_missing_images : int
        (camera, light) pairs of the rig without an image.
    filter : str
    path : Path or None
        The store directory (None: in memory).
    warnings : list of str
        One line per problem of the input (module docstring, "Bad input").
    input_counts : dict of str -> int
        The problems counted (``INPUT_COUNT_FIELDS``).
    """

    surfel_set: SurfelSet
    counts: LumitexelCounts
    tile_size: int
    light_position: np.ndarray
    light_intensity: np.ndarray
    camera_center: np.ndarray
    full_well: float
    n_missing_images: int = 0
    filter: str = "bilinear"
    path: Path | None = None
    warnings: list = field(default_factory=list)
    input_counts: dict = field(default_factory=dict)
    _tiles: list = field(default_factory=list, repr=False)

    # ...................................................... shape ...
    @property
    def n_surfels(self) -> int:
        return len(self.surfel_set)

    @property
    def n_tiles(self) -> int:
        return len(self._tiles)

    @property
    def surfels(self) -> Surfels:
        return self.surfel_set.surfels

    @property
    def texels(self) -> np.ndarray | None:
        return self.surfel_set.texels

    @property
    def size(self) -> int | None:
        return self.surfel_set.size

    def tile_range(self, k: int) -> tuple[int, int]:
        """Global surfel range ``(start, stop)`` of tile ``k``."""
        start = k * self.tile_size
        return start, min(start + self.tile_size, self.n_surfels)

    def tile(self, k: int) -> LumitexelTile:
        """Tile ``k`` (memory-mapped when the store is on disk)."""
        if not 0 <= k < self.n_tiles:
            raise InputError(f"tile index {k} outside [0, {self.n_tiles})")
        start, stop = self.tile_range(k)
        t = self._tiles[k]
        if isinstance(t, (str, os.PathLike)):
            d = Path(t)
            t = {name: np.load(d / f"{name}.npy", mmap_mode="r") for name in ("offsets", "camera", "light", "fr_cos")}
        s = self.surfels
        return LumitexelTile(start=start, stop=stop, offsets=np.asarray(t["offsets"]), camera=t["camera"],
                             light=t["light"], fr_cos=t["fr_cos"], position=s.position[start:stop],
                             normal=s.normal[start:stop], light_position=self.light_position,
                             camera_center=self.camera_center)

    def tiles(self) -> Iterator[LumitexelTile]:
        """Every tile in order."""
        for k in range(self.n_tiles):
            yield self.tile(k)

    def summary(self) -> dict:
        """Totals of the counts plus sample statistics per lumitexel."""
        out = self.counts.totals()
        n = self.counts.n_samples
        out.update(n_surfels=self.n_surfels, n_tiles=self.n_tiles, n_missing_images=int(self.n_missing_images),
                   mean_samples=float(n.mean()) if n.size else 0.0, max_samples=int(n.max(initial=0)),
                   n_empty=int(np.count_nonzero(n == 0)))
        out.update({k: int(v) for k, v in self.input_counts.items()})
        return out

    # ...................................................... disk ...
    @classmethod
    def open(cls, path: str | os.PathLike) -> LumitexelStore:
        """Open a store written by :func:`extract_lumitexels` with ``store_dir``.

        Raises
        ------
        MissingFileError, FileFormatError
            Not a complete store (its manifest is written last), another
            schema version, or inconsistent files.
        """
        path = Path(path)
        man = read_json(path / STORE_MANIFEST)
        if man.get("format") != STORE_FORMAT or man.get("schema_version") != STORE_SCHEMA_VERSION:
            raise FileFormatError(path / STORE_MANIFEST, f"not a {STORE_FORMAT} v{STORE_SCHEMA_VERSION} manifest")
        try:
            with np.load(path / "surfels.npz") as z:
                surfels = Surfels(position=z["position"], normal=z["normal"], area=z["area"], uv=z["uv"],
                                  face=z["face"], bary=z["bary"])
                hn = z["horizon_normal"]
                texels = z["texels"] if "texels" in z.files else None
                mesh = TriMesh(z["mesh_vertices"], z["mesh_faces"], z["mesh_uvs"] if "mesh_uvs" in z.files else None)
            with np.load(path / "rig.npz") as z:
                lp, li, cc = z["light_position"], z["light_intensity"], z["camera_center"]
            with np.load(path / "counts.npz") as z:
                counts = LumitexelCounts(**{k: z[k] for k in (*COUNT_FIELDS, "n_cameras")})
        except (OSError, KeyError, ValueError) as exc:
            raise FileFormatError(path, f"incomplete or corrupt lumitexel store ({exc})") from None
        n_tiles = int(man["n_tiles"])
        tiles = [path / "tiles" / f"t{k:05d}" for k in range(n_tiles)]
        for d in tiles:
            if not (d / "offsets.npy").is_file():
                raise FileFormatError(d, "lumitexel tile missing")
        sset = SurfelSet(surfels=surfels, horizon_normal=hn, mesh=mesh, texels=texels,
                         size=man.get("size"), kind=man.get("kind", "texture"))
        return cls(surfel_set=sset, counts=counts, tile_size=int(man["tile_size"]), light_position=lp,
                   light_intensity=li, camera_center=cc, full_well=float(man["full_well"]),
                   n_missing_images=int(man["n_missing_images"]), filter=man["filter"], path=path,
                   warnings=[str(w) for w in man.get("warnings", [])],
                   input_counts={str(k): int(v) for k, v in man.get("input_counts", {}).items()}, _tiles=tiles)


# ----------------------------------------------------------------------------
# extraction
# ----------------------------------------------------------------------------
def extract_lumitexels(
    capture: CaptureBundle,
    *,
    size: int = 1024,
    surfels: SurfelSet | None = None,
    progress: bool = True,
    store_dir: str | os.PathLike | None = None,
    tile_size: int = 16384,
    filter: str = "bilinear",  # noqa: A002 (the image filter)
    depth_tol_mm: float = 0.5,
    epsilon_mm: float = DEFAULT_EPSILON_MM,
    flags: Mapping | None = None,
    workers: int | None = 1,
) -> LumitexelStore:
    """Measure the lumitexel of every surfel of a capture (PAPER.md §2).

    Parameters
    ----------
    capture : CaptureBundle
        Rig, scan (mm) and HDR images ``(cam, light) -> (H, W, 3)``; missing
        images are skipped (counted in ``n_missing_images``).
    size : int, keyword-only
        Map resolution of the default texture surfels (one surfel per texel
        of ``capture.mesh``'s uv map); ignored when ``surfels`` is given.
    surfels : SurfelSet, optional, keyword-only
        :func:`texture_surfels` or :func:`subdivided_surfels` of the scan.
    progress : bool, keyword-only
        Show a progress bar (rich).
    store_dir : path, optional, keyword-only
        Write the store there (atomically) and memory-map its tiles;
        default: in memory.
    tile_size : int, keyword-only
        Surfels per tile (16,384).
    filter : {"bilinear", "box"}, keyword-only
        Image filter (module docstring).
    depth_tol_mm : float, keyword-only
        Depth test of the camera ray and slack of the footprint test (0.5 mm;
        texture surfels lie exactly on the scan).
    epsilon_mm : float, keyword-only
        Shadow-ray offset along the triangle normal.
    flags : mapping ``(cam, light) -> (H, W) bool``, optional, keyword-only
        Extra bad pixels (True) of an image, counted with the saturated ones.
    workers : int or None, keyword-only
        Threads of the ray caster (None: all cores).

    Returns
    -------
    LumitexelStore

    Raises
    ------
    InputError
        Bad options, a light with a non-positive intensity, a flag mask of the
        wrong shape, an in-memory image of the wrong shape, no usable sample
        left (every read pixel saturated or NaN).
    MissingFileError
        The capture has no image at all.
    FileFormatError
        An image file whose size is not its camera's (checked from the
        headers before anything is measured).
    GeometryError
        No texture surfels (mesh without uvs) or no camera sees the scan.

    Notes
    -----
    Problems that leave part of the capture usable are counted and reported
    (``store.warnings``, ``store.input_counts``; module docstring, "Bad input").
    """
    if not isinstance(capture, CaptureBundle):
        raise InputError(f"extract_lumitexels needs a CaptureBundle, got {type(capture).__name__}")
    if filter not in FILTERS:
        raise InputError(f"filter must be one of {FILTERS}, got {filter!r}")
    if isinstance(tile_size, bool) or int(tile_size) != tile_size or int(tile_size) < 1:
        raise InputError(f"tile_size must be a positive integer, got {tile_size!r}")
    depth_tol_mm, epsilon_mm = float(depth_tol_mm), float(epsilon_mm)
    if not (np.isfinite(depth_tol_mm) and depth_tol_mm > 0):
        raise InputError(f"depth_tol_mm must be > 0, got {depth_tol_mm}")
    if not (np.isfinite(epsilon_mm) and epsilon_mm >= 0):
        raise InputError(f"epsilon_mm must be >= 0, got {epsilon_mm}")
    rig = capture.rig
    intensity = np.array([lt.intensity for lt in rig.lights], dtype=np.float64).reshape(-1, 3)
    if not (np.isfinite(intensity).all() and (intensity > 0).all()):
        bad = int(np.argmax(~(np.isfinite(intensity) & (intensity > 0)).all(axis=1)))
        raise InputError(f"light {bad} ({rig.lights[bad].name!r}) has a non-positive intensity {intensity[bad]}")
    if surfels is None:
        surfels = texture_surfels(capture.mesh, size)
    elif not isinstance(surfels, SurfelSet):
        raise InputError(f"surfels must be a SurfelSet (texture_surfels / subdivided_surfels), got {type(surfels).__name__}")
    if flags is not None and not isinstance(flags, Mapping):
        raise InputError(f"flags must be a mapping (cam, light) -> (H, W) bool, got {type(flags).__name__}")
    check_sizes = getattr(capture.images, "check_sizes", None)
    if callable(check_sizes):  # an on-disk ImageStore: every header, before any work (FileFormatError)
        check_sizes()
    args = dict(filter=filter, depth_tol=depth_tol_mm, eps=epsilon_mm, flags=flags or {}, workers=workers,
                progress=bool(progress), tile_size=int(tile_size), intensity=intensity)
    if store_dir is None:
        return _extract(capture, surfels, sink=_MemorySink(), **args)
    store_dir = Path(store_dir)
    with atomic_dir(store_dir, manifest=STORE_MANIFEST) as tmp:
        store = _extract(capture, surfels, sink=_DiskSink(tmp), **args)
        _write_store_meta(tmp, store)
    return LumitexelStore.open(store_dir)


class _MemorySink:
    """Chunks of samples per tile, kept in memory.

    A chunk holds one camera's samples of one tile: the surfels' local index
    in the tile (uint16 while tiles have at most 65,536 surfels), the light
    (int16) and ``fr_cos`` (3 x float32): 16 bytes a sample, the camera once.
    """

    def __init__(self):
        self.chunks: dict[int, list] = {}

    def add(self, tile: int, local, camera: int, light, fr_cos) -> None:
        self.chunks.setdefault(tile, []).append((local, camera, light, fr_cos))

    def _load(self, tile: int) -> list:
        return self.chunks.pop(tile, [])

    def _save(self, tile: int, arrays: dict):
        return arrays

    def finish(self, tile: int, start: int, stop: int):
        parts = self._load(tile)
        if parts:
            local = np.concatenate([p[0] for p in parts]).astype(np.int64)
            camera = np.concatenate([np.full(p[0].size, p[1], np.int16) for p in parts])
            light = np.concatenate([p[2] for p in parts])
            fr_cos = np.concatenate([p[3] for p in parts])
        else:
            local = np.zeros(0, np.int64)
            camera = light = np.zeros(0, np.int16)
            fr_cos = np.zeros((0, 3), np.float32)
        order = np.argsort(local, kind="stable")  # chunks arrive camera-major, light-minor: keep that order
        counts = np.bincount(local, minlength=stop - start)
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        arrays = {"offsets": offsets, "camera": camera[order], "light": light[order], "fr_cos": fr_cos[order]}
        return self._save(tile, arrays)


class _DiskSink(_MemorySink):
    """Chunks of samples per tile as ``.npz`` files, tiles as ``.npy`` files (memory-mappable).

    A tile's chunks are removed as it is finished, so the disk holds about
    one copy of the samples at any time (16 bytes each).
    """

    def __init__(self, root: Path):
        super().__init__()
        self.root = root
        self.chunk_dir = root / "chunks"
        self.chunk_dir.mkdir()
        (root / "tiles").mkdir()
        self.n_chunks: dict[int, int] = {}

    def add(self, tile, local, camera, light, fr_cos):
        k = self.n_chunks.get(tile, 0)
        np.savez(self.chunk_dir / f"t{tile:05d}_{k:06d}.npz", local=local, camera=np.int16(camera), light=light,
                 fr_cos=fr_cos)
        self.n_chunks[tile] = k + 1

    def _load(self, tile):
        parts = []
        for k in range(self.n_chunks.get(tile, 0)):
            f = self.chunk_dir / f"t{tile:05d}_{k:06d}.npz"
            with np.load(f) as z:
                parts.append((z["local"], int(z["camera"]), z["light"], z["fr_cos"]))
            f.unlink()
        return parts

    def _save(self, tile, arrays):
        d = self.root / "tiles" / f"t{tile:05d}"
        d.mkdir()
        for name, a in arrays.items():
            np.save(d / f"{name}.npy", a)
        return d

    def close(self):
        shutil.rmtree(self.chunk_dir, ignore_errors=True)


def _write_store_meta(root: Path, store: LumitexelStore) -> None:
    s = store.surfel_set
    geo = dict(position=s.surfels.position, normal=s.surfels.normal, area=s.surfels.area, uv=s.surfels.uv,
               face=s.surfels.face, bary=s.surfels.bary, horizon_normal=s.horizon_normal,
               mesh_vertices=s.mesh.vertices, mesh_faces=s.mesh.faces)
    if s.texels is not None:
        geo["texels"] = s.texels
    if s.mesh.uvs is not None:
        geo["mesh_uvs"] = s.mesh.uvs
    np.savez(root / "surfels.npz", **geo)
    np.savez(root / "rig.npz", light_position=store.light_position, light_intensity=store.light_intensity,
             camera_center=store.camera_center)
    np.savez(root / "counts.npz", **store.counts.as_dict())
    write_json(root / STORE_MANIFEST, {
        "format": STORE_FORMAT, "schema_version": STORE_SCHEMA_VERSION, "units": "mm",
        "n_surfels": store.n_surfels, "n_tiles": store.n_tiles, "tile_size": store.tile_size,
        "size": s.size, "kind": s.kind, "filter": store.filter, "full_well": store.full_well,
        "n_missing_images": store.n_missing_images, "totals": store.counts.totals(),
        "warnings": list(store.warnings), "input_counts": dict(store.input_counts),
        "sample_record": "camera int16, light int16, fr_cos 3 x float32 = L / (I / d^2)",
    })


def _extract(capture, sset: SurfelSet, *, sink, filter, depth_tol, eps, flags, workers, progress, tile_size,
             intensity) -> LumitexelStore:
    rig = capture.rig
    s = sset.surfels
    n = len(s)
    if n == 0:
        raise GeometryError("no surfels to measure")
    n_cam, n_light = len(rig.cameras), len(rig.lights)
    if n_cam > np.iinfo(np.int16).max or n_light > np.iinfo(np.int16).max:
        raise InputError(f"at most {np.iinfo(np.int16).max} cameras and lights, got {n_cam} and {n_light}")
    pos, nrm, hn = s.position, s.normal, sset.horizon_normal
    caster = RayCaster(sset.mesh, n_threads=workers)
    light_pos = np.array([lt.position for lt in rig.lights], dtype=np.float64).reshape(-1, 3)
    cam_center = np.array([c.center for c in rig.cameras], dtype=np.float64).reshape(-1, 3)
    full_well = float(rig.full_well)
    sat_level = full_well * (1.0 - SATURATION_RTOL) if np.isfinite(full_well) else np.inf
    present = np.array([[(c, l) in capture.images for l in range(n_light)] for c in range(n_cam)], dtype=bool)
    root = _capture_root(capture)
    if not present.any():
        if root is not None:
            raise MissingFileError(root / "images", f"the capture has no image (expected {n_cam} x {n_light} "
                                                    "files images/camCC/lightLLL.exr)")
        raise InputError(f"the capture has no image ({n_cam} cameras x {n_light} lights expected)")
    counts = {f: np.zeros(n, np.int64) for f in COUNT_FIELDS}
    cam_ok = np.zeros(n_cam, np.int64)  # surfels each camera sees cleanly (-1: not looked at, no image)
    cam_in_frame = np.zeros(n_cam, np.int64)
    light_read = np.zeros(n_light, np.int64)  # samples read from images, per light
    light_sat = np.zeros(n_light, np.int64)
    image_nan: dict[tuple[int, int], int] = {}
    cams_with_samples = np.zeros(n, np.int64)
    n_tiles = (n + tile_size - 1) // tile_size

    # -- pass 1: light visibility of every surfel (view independent, once per light)
    with progress_bar("lumitexels: light visibility", n_light, progress) as bar:
        light_facing = np.zeros((n_light, n), dtype=bool)  # light-major: one light's surfels contiguous
        lit = np.zeros((n_light, n), dtype=bool)
        for li in range(n_light):
            to_l = light_pos[li][None] - pos
            facing = (np.einsum("ij,ij->i", nrm, to_l) > 0) & (np.einsum("ij,ij->i", hn, to_l) > 0)
            light_facing[li] = facing
            idx = np.flatnonzero(facing)
            if idx.size:
                lit[li, idx] = caster.visible(pos[idx], hn[idx], light_pos[li], epsilon_mm=eps)
            bar.advance()
    # -- pass 2: camera by camera, light by light
    with progress_bar("lumitexels: images", int(present.sum()), progress) as bar:
        for ci, cam in enumerate(rig.cameras):
            pl = present[ci]
            if not pl.any():
                cam_ok[ci] = -1
                continue
            status, xy, width = _camera_status(cam, caster, pos, nrm, hn, s.area, filter=filter, depth_tol=depth_tol)
            cam_ok[ci] = int(np.count_nonzero(status == _OK))
            cam_in_frame[ci] = int(np.count_nonzero(status >= _OCCLUDED))
            n_lf = light_facing[pl].sum(axis=0)
            n_lit = lit[pl].sum(axis=0)
            counts["n_out_of_frame"] += np.where(status == _OUT_OF_FRAME, n_lf, 0)
            counts["n_occluded"] += np.where(status == _OCCLUDED, n_lf, 0)
            counts["n_occluded"] += np.where(status >= _EDGE, n_lf - n_lit, 0)
            counts["n_edge"] += np.where(status == _EDGE, n_lit, 0)
            ok = np.flatnonzero(status == _OK)
            got_sample = np.zeros(n, dtype=bool)
            buffered: list = []
            n_buf = 0
            for li in np.flatnonzero(pl):
                if filter == "bilinear":
                    n_sel = int(np.count_nonzero(lit[li, ok]))
                    if n_sel:
                        img = np.asarray(capture.images[(ci, int(li))])
                        bad = _bad_pixels(img, sat_level, flags.get((ci, int(li))), cam, (ci, int(li)))
                        g = np.empty(n_sel, np.int64)
                        fr_cos = np.empty((n_sel, 3), np.float32)
                        m, n_bad_nan, n_bad_sat = _bilinear_samples(
                            np.ascontiguousarray(img, dtype=np.float32), bad, ok, lit[li], xy, pos, light_pos[li],
                            intensity[li], counts["n_nan"], counts["n_saturated"], counts["n_samples"], got_sample,
                            g, fr_cos)
                        g, fr_cos = g[:m], fr_cos[:m]
                        light_read[li] += n_sel
                        light_sat[li] += n_bad_sat
                        if n_bad_nan:
                            image_nan[(ci, int(li))] = n_bad_nan
                        buffered.append((g, ci, int(li), fr_cos))
                        n_buf += m
                else:
                    sel = ok[lit[li, ok]]
                    if sel.size:
                        img = np.asarray(capture.images[(ci, int(li))])
                        bad = _bad_pixels(img, sat_level, flags.get((ci, int(li))), cam, (ci, int(li)))
                        values, st = _sample(img, bad, xy[sel], width[sel], filter)
                        counts["n_nan"][sel[st == 1]] += 1
                        counts["n_saturated"][sel[st == 2]] += 1
                        light_read[li] += sel.size
                        light_sat[li] += int(np.count_nonzero(st == 2))
                        if (st == 1).any():
                            image_nan[(ci, int(li))] = int(np.count_nonzero(st == 1))
                        good = st == 0
                        g = sel[good]
                        counts["n_samples"][g] += 1
                        got_sample[g] = True
                        d2 = np.sum((light_pos[li][None] - pos[g]) ** 2, axis=1)
                        fr_cos = (values[good] * d2[:, None] / intensity[li][None]).astype(np.float32)
                        buffered.append((g, ci, int(li), fr_cos))
                        n_buf += g.size
                if n_buf >= _FLUSH_SAMPLES:
                    _flush(sink, buffered, tile_size)
                    buffered, n_buf = [], 0
                bar.advance()
            _flush(sink, buffered, tile_size)
            cams_with_samples += got_sample
    tiles = []
    for k in range(n_tiles):
        start = k * tile_size
        tiles.append(sink.finish(k, start, min(start + tile_size, n)))
    if hasattr(sink, "close"):
        sink.close()

    cnt = LumitexelCounts(**counts, n_cameras=cams_with_samples)
    msgs, input_counts = _input_report(rig, root, present, cam_ok, cam_in_frame, light_read, light_sat, image_nan,
                                       cnt, full_well)
    return LumitexelStore(surfel_set=sset, counts=cnt, tile_size=tile_size, light_position=light_pos,
                          light_intensity=intensity, camera_center=cam_center, full_well=full_well,
                          n_missing_images=int((~present).sum()), filter=filter, warnings=msgs,
                          input_counts=input_counts, _tiles=tiles)


def _capture_root(capture) -> Path | None:
    """The bundle directory of a capture read from disk (its ImageStore's root), else None."""
    root = getattr(capture.images, "root", None)
    return Path(root) if isinstance(root, (str, os.PathLike)) else None


def _names(items: list, limit: int = 4) -> str:
    """``a, b, c, d (+N more)``."""
    head = ", ".join(str(x) for x in items[:limit])
    return head + (f" (+{len(items) - limit} more)" if len(items) > limit else "")


def _input_report(rig, root, present, cam_ok, cam_in_frame, light_read, light_sat, image_nan, cnt, full_well):
    """Warnings and counts of the capture's problems (module docstring, "Bad input"); raises when nothing is left.

    ``cam_ok[c]``: surfels camera ``c`` sees cleanly (-1: it has no image);
    ``cam_in_frame[c]``: facing surfels that project into its frame;
    ``light_read`` / ``light_sat``: samples read / saturated per light;
    ``image_nan``: NaN samples per (camera, light) image.
    """
    where = f"{root}: " if root is not None else ""
    n_cam, n_light = present.shape
    msgs: list[str] = []
    out = dict.fromkeys(INPUT_COUNT_FIELDS, 0)
    # -- missing images
    n_missing = int((~present).sum())
    out["n_missing_images"] = n_missing
    if n_missing:
        gone_c = [c for c in range(n_cam) if not present[c].any()]
        gone_l = [li for li in range(n_light) if not present[:, li].any()]
        out["n_missing_cameras"], out["n_missing_lights"] = len(gone_c), len(gone_l)
        loose = [str(image_relpath(c, li)) for c, li in zip(*np.nonzero(~present), strict=True)
                 if c not in gone_c and li not in gone_l]
        msg = f"{where}{n_missing} of {n_cam * n_light} images missing; their samples are left out"
        if gone_c:
            msg += "; no image of camera(s) " + _names([f"{c} ({rig.cameras[c].name!r})" for c in gone_c])
        if gone_l:
            msg += "; no image under light(s) " + _names([f"{li} ({rig.lights[li].name!r})" for li in gone_l])
        if loose:
            msg += "; missing " + _names(loose)
        msgs.append(msg)
    # -- cameras that see nothing
    looked = cam_ok >= 0
    blind = np.flatnonzero(cam_ok == 0)
    out["n_blind_cameras"] = int(blind.size)
    for c in blind:
        msgs.append(f"{where}camera {c} ({rig.cameras[c].name!r}) sees no surfel of the scan "
                    f"({int(cam_in_frame[c])} in its frame, none unoccluded with a clean footprint): its images "
                    "are not used; check its pose in rig.json")
    if looked.any() and blind.size == int(looked.sum()):
        raise GeometryError(f"{where}no camera sees the scan (rig.json poses or mesh.ply units wrong?): "
                            f"{blind.size} camera(s) with images, none sees a surfel")
    # -- saturated lights
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(light_read > 0, light_sat / np.maximum(light_read, 1), 0.0)
    hot = np.flatnonzero((light_read > 0) & (frac >= SATURATED_LIGHT_FRACTION))
    out["n_saturated_lights"] = int(hot.size)
    for li in hot:
        how = "every one" if light_sat[li] == light_read[li] else f"{100 * frac[li]:.0f} %"
        msgs.append(f"{where}light {li} ({rig.lights[li].name!r}) is saturated: {how} of its {int(light_read[li])} "
                    f"samples at or above full_well {full_well:g} are left out")
    # -- NaN / Inf pixels
    n_nan = int(cnt.n_nan.sum())
    n_read = int(cnt.n_samples.sum()) + n_nan + int(cnt.n_saturated.sum())
    if n_nan and n_nan > NAN_WARN_FRACTION * n_read:
        worst = sorted(image_nan.items(), key=lambda kv: (-kv[1], kv[0]))
        msgs.append(f"{where}{n_nan} samples ({100 * n_nan / n_read:.2g} % of those read) fall on NaN/Inf pixels "
                    "and are left out; most in " + _names([f"{image_relpath(*k)} ({v})" for k, v in worst], 3))
    # -- nothing left
    if int(cnt.n_samples.sum()) == 0:
        tot = cnt.totals()
        raise InputError(f"{where}no usable sample: of {tot['n_candidates']} candidate (surfel, camera, light) "
                         f"pairs {tot['n_saturated']} are saturated, {tot['n_nan']} NaN/Inf, "
                         f"{tot['n_out_of_frame']} out of frame, {tot['n_occluded']} occluded, "
                         f"{tot['n_edge']} at an edge")
    return msgs, out


def _flush(sink, buffered: list, tile_size: int) -> None:
    """Split one camera's buffered (surfels, cam, light, fr_cos) batches by tile and hand them to the sink."""
    if not buffered:
        return
    camera = buffered[0][1]
    surfel = np.concatenate([b[0] for b in buffered]).astype(np.int64)
    light = np.concatenate([np.full(b[0].size, b[2], np.int16) for b in buffered])
    fr_cos = np.concatenate([b[3] for b in buffered])
    tile = surfel // tile_size
    order = np.argsort(tile, kind="stable")
    bounds = np.searchsorted(tile[order], np.arange(tile.max() + 2))
    local_type = np.uint16 if tile_size <= 1 << 16 else np.int32
    for k in np.unique(tile):
        idx = order[bounds[k]:bounds[k + 1]]
        sink.add(int(k), (surfel[idx] - k * tile_size).astype(local_type), camera, light[idx], fr_cos[idx])


def _camera_status(cam, caster: RayCaster, pos, nrm, hn, area, *, filter: str, depth_tol: float):
    """Per surfel: camera status code, projected (x, y) pixels and filter width (pixels)."""
    n = pos.shape[0]
    status = np.full(n, _NOT_FACING, dtype=np.int8)
    xy = np.full((n, 2), np.nan)
    width = np.ones(n)
    to_c = cam.center[None] - pos
    dist = np.linalg.norm(to_c, axis=1)
    wo = to_c / dist[:, None]
    cos_o = np.einsum("ij,ij->i", nrm, wo)
    facing = (cos_o > 0) & (np.einsum("ij,ij->i", hn, wo) > 0)
    idx = np.flatnonzero(facing)
    if idx.size == 0:
        return status, xy, width
    p_xy, z = cam.project(pos[idx])
    fx = float(cam.K[0, 0])
    px_mm = z / fx  # footprint of one pixel at the surfel's depth, mm
    if filter == "box":
        w = np.maximum(1.0, np.sqrt(area[idx] * np.clip(cos_o[idx], 0.0, 1.0)) / np.maximum(px_mm, 1e-12))
    else:
        w = np.ones(idx.size)
    half = 0.5 * w
    inside = ((z > 0) & (p_xy[:, 0] >= half) & (p_xy[:, 0] <= cam.width - half)
              & (p_xy[:, 1] >= half) & (p_xy[:, 1] <= cam.height - half))
    status[idx] = _OUT_OF_FRAME
    xy[idx] = p_xy
    width[idx] = w
    idx_in = idx[inside]
    if idx_in.size == 0:
        return status, xy, width
    # depth test: the camera's ray towards the surfel must hit the surface first at the surfel
    t, face, _ = caster.intersect(np.broadcast_to(cam.center, (idx_in.size, 3)), -wo[idx_in])
    seen = (face >= 0) & (np.abs(t - dist[idx_in]) <= depth_tol)
    status[idx_in] = np.where(seen, _EDGE, _OCCLUDED)
    idx_seen = idx_in[seen]
    if idx_seen.size == 0:
        return status, xy, width
    # footprint test: every pixel the filter reads must see the same surface
    o, d = cam.pixel_rays()
    t_px, face_px, _ = caster.intersect(o, d)
    hit_px = np.where((face_px >= 0)[:, None], o + np.where(np.isfinite(t_px), t_px, 0.0)[:, None] * d, np.nan)
    hit_px = hit_px.reshape(cam.height, cam.width, 3)
    px_full = np.zeros(n)
    px_full[idx] = px_mm
    radius = (EDGE_FACTOR * px_full[idx_seen] * width[idx_seen] / np.maximum(cos_o[idx_seen], _MIN_COS_EDGE)
              + depth_tol)
    worst = _footprint_distance(hit_px, xy[idx_seen], width[idx_seen], pos[idx_seen])
    clean = worst <= radius
    status[idx_seen[clean]] = _OK
    return status, xy, width


@numba.njit(cache=True)
def _footprint_distance(hit_px, xy, width, pos):  # pragma: no cover - numba kernel
    """Largest distance from each surfel to the surface points seen by the pixels its filter reads.

    Bilinear (width 1): the four taps; box: the pixels at the box's corners
    and centre. A pixel that sees nothing counts as infinitely far.
    """
    h, w = hit_px.shape[0], hit_px.shape[1]
    out = np.empty(xy.shape[0])
    for m in range(xy.shape[0]):
        half = 0.5 * width[m]
        if width[m] <= 1.0:
            c0 = min(max(int(np.floor(xy[m, 0] - 0.5)), 0), w - 1)
            r0 = min(max(int(np.floor(xy[m, 1] - 0.5)), 0), h - 1)
            c1, r1 = min(c0 + 1, w - 1), min(r0 + 1, h - 1)
        else:
            c0 = min(max(int(np.floor(xy[m, 0] - half)), 0), w - 1)
            r0 = min(max(int(np.floor(xy[m, 1] - half)), 0), h - 1)
            c1 = min(max(int(np.ceil(xy[m, 0] + half)) - 1, 0), w - 1)
            r1 = min(max(int(np.ceil(xy[m, 1] + half)) - 1, 0), h - 1)
        cc = min(max(int(np.floor(xy[m, 0])), 0), w - 1)
        rc = min(max(int(np.floor(xy[m, 1])), 0), h - 1)
        worst = 0.0
        for k in range(5):
            if k == 0:
                r, c = r0, c0
            elif k == 1:
                r, c = r0, c1
            elif k == 2:
                r, c = r1, c0
            elif k == 3:
                r, c = r1, c1
            else:
                r, c = rc, cc
            dx = hit_px[r, c, 0] - pos[m, 0]
            dy = hit_px[r, c, 1] - pos[m, 1]
            dz = hit_px[r, c, 2] - pos[m, 2]
            d = np.sqrt(dx * dx + dy * dy + dz * dz)
            if not np.isfinite(d):
                d = np.inf
            worst = max(worst, d)
        out[m] = worst
    return out


def _bad_pixels(img: np.ndarray, sat_level: float, flag, cam, key) -> np.ndarray:
    """(H, W) uint8: bit 0 NaN / Inf in any channel, bit 1 saturated or flagged."""
    if img.shape != (cam.height, cam.width, 3):
        raise InputError(f"image {key} must be {(cam.height, cam.width, 3)} for camera {cam.name!r}, got {img.shape}")
    bad = (~np.isfinite(img).all(axis=2)).astype(np.uint8)
    with np.errstate(invalid="ignore"):
        sat = (img >= sat_level).any(axis=2)
    if flag is not None:
        f = np.asarray(flag)
        if f.shape != (cam.height, cam.width) or f.dtype != bool:
            raise InputError(f"flags[{key}] must be a ({cam.height}, {cam.width}) bool mask, got {f.shape} {f.dtype}")
        sat |= f
    bad |= sat.astype(np.uint8) << 1
    return bad


def _sample(img, bad, xy, width, filter):
    """Filtered values (M, 3) and status (M,): 0 good, 1 NaN, 2 saturated."""
    m = xy.shape[0]
    out = np.zeros((m, 3))
    status = np.zeros(m, dtype=np.int8)
    img = np.ascontiguousarray(img, dtype=np.float32)
    xy = np.ascontiguousarray(xy)
    if filter == "bilinear":
        _bilinear_kernel(img, bad, xy, out, status)
    else:
        clean = np.where(bad[:, :, None] > 0, 0.0, img.astype(np.float64))
        sat_img = np.concatenate([clean, ((bad & 1) > 0)[:, :, None], ((bad & 2) > 0)[:, :, None]], axis=2)
        sat = np.zeros((img.shape[0] + 1, img.shape[1] + 1, 5))
        sat[1:, 1:] = sat_img.cumsum(0).cumsum(1)
        _box_kernel(sat, xy, np.ascontiguousarray(width), out, status)
    return out, status


@numba.njit(cache=True)
def _bilinear_samples(img, bad, ok, lit, xy, pos, lp, intensity, n_nan, n_sat, n_samples, got, out_surfel,
                      out_fr):  # pragma: no cover - numba kernel
    """One image's samples of the surfels ``ok`` that light ``lit`` reaches: bilinear, counted, ``fr_cos``.

    The fused form of :func:`_sample` (bilinear) and the sample arithmetic
    of :func:`_extract`: per surfel, a NaN / Inf or saturated tap is counted
    (``n_nan``, ``n_sat``) and left out; otherwise ``fr_cos = L d^2 / I``
    (float64, then float32) goes to ``out_surfel`` / ``out_fr``. Returns the
    number of samples written and of NaN and saturated taps.
    """
    m = 0
    c_nan = 0
    c_sat = 0
    v = np.empty(3)
    for i in range(ok.size):
        j = ok[i]
        if not lit[j]:
            continue
        st = _bilinear_at(img, bad, xy[j, 0], xy[j, 1], v)
        if st == 1:
            n_nan[j] += 1
            c_nan += 1
            continue
        if st == 2:
            n_sat[j] += 1
            c_sat += 1
            continue
        n_samples[j] += 1
        got[j] = True
        dx, dy, dz = lp[0] - pos[j, 0], lp[1] - pos[j, 1], lp[2] - pos[j, 2]
        d2 = dx * dx + dy * dy + dz * dz
        for k in range(3):
            out_fr[m, k] = np.float32(v[k] * d2 / intensity[k])
        out_surfel[m] = j
        m += 1
    return m, c_nan, c_sat


@numba.njit(cache=True, inline="always")
def _bilinear_at(img, bad, px, py, v):  # pragma: no cover - numba kernel
    """Bilinear interpolation at pixel coordinates ``(px, py)`` (centres at integer + 0.5) into ``v`` (3,).

    Returns 0 (good), 1 (a NaN / Inf tap) or 2 (a saturated or flagged tap);
    the caller keeps the point in ``[0.5, W - 0.5] x [0.5, H - 0.5]``.
    """
    h, w = bad.shape
    x = px - 0.5
    y = py - 0.5
    c0 = min(max(int(np.floor(x)), 0), w - 1)
    r0 = min(max(int(np.floor(y)), 0), h - 1)
    c1, r1 = min(c0 + 1, w - 1), min(r0 + 1, h - 1)
    fx = min(max(x - c0, 0.0), 1.0)
    fy = min(max(y - r0, 0.0), 1.0)
    f = bad[r0, c0] | bad[r0, c1] | bad[r1, c0] | bad[r1, c1]
    if f & 1:
        return 1
    if f & 2:
        return 2
    for k in range(3):
        v[k] = ((1.0 - fy) * ((1.0 - fx) * img[r0, c0, k] + fx * img[r0, c1, k])
                + fy * ((1.0 - fx) * img[r1, c0, k] + fx * img[r1, c1, k]))
    return 0


@numba.njit(cache=True)
def _bilinear_kernel(img, bad, xy, out, status):  # pragma: no cover - numba kernel
    """:func:`_bilinear_at` at every point of ``xy``."""
    v = np.empty(3)
    for m in range(xy.shape[0]):
        st = _bilinear_at(img, bad, xy[m, 0], xy[m, 1], v)
        status[m] = st
        if st == 0:
            out[m, 0], out[m, 1], out[m, 2] = v[0], v[1], v[2]


@numba.njit(cache=True)
def _sat_at(sat, x, y, k):  # pragma: no cover - numba kernel
    """Bilinear lookup of a summed-area table at continuous (x, y): exact for piecewise-constant pixels."""
    hp, wp = sat.shape[0] - 1, sat.shape[1] - 1
    x = min(max(x, 0.0), float(wp))
    y = min(max(y, 0.0), float(hp))
    c0 = min(int(np.floor(x)), wp - 1)
    r0 = min(int(np.floor(y)), hp - 1)
    fx, fy = x - c0, y - r0
    return ((1.0 - fy) * ((1.0 - fx) * sat[r0, c0, k] + fx * sat[r0, c0 + 1, k])
            + fy * ((1.0 - fx) * sat[r0 + 1, c0, k] + fx * sat[r0 + 1, c0 + 1, k]))


@numba.njit(cache=True)
def _box_kernel(sat, xy, width, out, status):  # pragma: no cover - numba kernel
    """Mean of the image over the box ``xy +- width / 2`` (pixel units), from its summed-area table."""
    for m in range(xy.shape[0]):
        half = 0.5 * width[m]
        x0, x1 = xy[m, 0] - half, xy[m, 0] + half
        y0, y1 = xy[m, 1] - half, xy[m, 1] + half
        area = (x1 - x0) * (y1 - y0)
        vals = np.empty(5)
        for k in range(5):
            vals[k] = _sat_at(sat, x1, y1, k) - _sat_at(sat, x0, y1, k) - _sat_at(sat, x1, y0, k) + _sat_at(sat, x0, y0, k)
        if vals[3] > 1e-9 * area:
            status[m] = 1
            continue
        if vals[4] > 1e-9 * area:
            status[m] = 2
            continue
        for k in range(3):
            out[m, k] = vals[k] / area
