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
the pair is counted in, :class:`~faceskin.model.lumitexel.LumitexelCounts`;
:mod:`faceskin.fit.lumitexel_sampling` runs the per-camera tests 1-5):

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
(:attr:`~faceskin.io.lumitexel_store.LumitexelStore.input_counts`) and
reported in one line per problem
(:attr:`~faceskin.io.lumitexel_store.LumitexelStore.warnings`;
:mod:`faceskin.fit.input_report`); a sample is never made from a bad pixel:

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
files opened as memory maps, written atomically; without it, in memory
(:mod:`faceskin.io.lumitexel_store`). Per sample only
``(camera int16, light int16, fr_cos 3 x float32)`` is stored: the directions
are computed when a tile is used (:class:`~faceskin.model.lumitexel.LumitexelTile`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from faceskin._progress import progress as progress_bar
from faceskin.errors import GeometryError, InputError, MissingFileError
from faceskin.fit.input_report import bad_input_report
from faceskin.fit.lumitexel_sampling import (
    CAM_OK,
    EDGE,
    OCCLUDED,
    OUT_OF_FRAME,
    bad_pixels,
    bilinear_samples,
    camera_status,
    sample_image,
)
from faceskin.geometry.raycast import DEFAULT_EPSILON_MM, RayCaster
from faceskin.geometry.subdivision import subdivide_to
from faceskin.geometry.surfels import surfels_from_mesh, surfels_from_texture
from faceskin.geometry.topology import smooth_vertex_normals
from faceskin.io.atomic import atomic_dir
from faceskin.io.capture_bundle import CaptureBundle
from faceskin.io.lumitexel_store import (
    STORE_MANIFEST,
    DiskTileSink,
    LumitexelStore,
    MemoryTileSink,
    write_store_meta,
)
from faceskin.model.lumitexel import COUNT_FIELDS, LumitexelCounts
from faceskin.model.mesh import TriMesh
from faceskin.model.surfels import SurfelSet

__all__ = ["FILTERS", "SATURATION_RTOL", "extract_lumitexels", "subdivided_surfels", "texture_surfels"]

FILTERS = ("bilinear", "box")
SATURATION_RTOL = 1e-6
"""A pixel is saturated at ``>= full_well * (1 - SATURATION_RTOL)`` in any channel."""
_FLUSH_SAMPLES = 1 << 22  # buffered samples of one camera before they are written as chunks


# ----------------------------------------------------------------------------
# surfels
# ----------------------------------------------------------------------------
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
        :class:`faceskin.io.lumitexel_store.LumitexelStore`.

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
        return _extract(capture, surfels, sink=MemoryTileSink(), **args)
    store_dir = Path(store_dir)
    with atomic_dir(store_dir, manifest=STORE_MANIFEST) as tmp:
        store = _extract(capture, surfels, sink=DiskTileSink(tmp), **args)
        write_store_meta(tmp, store)
    return LumitexelStore.open(store_dir)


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
            status, xy, width = camera_status(cam, caster, pos, nrm, hn, s.area, filter=filter, depth_tol=depth_tol)
            cam_ok[ci] = int(np.count_nonzero(status == CAM_OK))
            cam_in_frame[ci] = int(np.count_nonzero(status >= OCCLUDED))
            n_lf = light_facing[pl].sum(axis=0)
            n_lit = lit[pl].sum(axis=0)
            counts["n_out_of_frame"] += np.where(status == OUT_OF_FRAME, n_lf, 0)
            counts["n_occluded"] += np.where(status == OCCLUDED, n_lf, 0)
            counts["n_occluded"] += np.where(status >= EDGE, n_lf - n_lit, 0)
            counts["n_edge"] += np.where(status == EDGE, n_lit, 0)
            ok = np.flatnonzero(status == CAM_OK)
            got_sample = np.zeros(n, dtype=bool)
            buffered: list = []
            n_buf = 0
            for li in np.flatnonzero(pl):
                if filter == "bilinear":
                    n_sel = int(np.count_nonzero(lit[li, ok]))
                    if n_sel:
                        img = np.asarray(capture.images[(ci, int(li))])
                        bad = bad_pixels(img, sat_level, flags.get((ci, int(li))), cam, (ci, int(li)))
                        g = np.empty(n_sel, np.int64)
                        fr_cos = np.empty((n_sel, 3), np.float32)
                        m, n_bad_nan, n_bad_sat = bilinear_samples(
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
                        bad = bad_pixels(img, sat_level, flags.get((ci, int(li))), cam, (ci, int(li)))
                        values, st = sample_image(img, bad, xy[sel], width[sel], filter)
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
    sink.close()

    cnt = LumitexelCounts(**counts, n_cameras=cams_with_samples)
    msgs, input_counts = bad_input_report(rig, root, present, cam_ok, cam_in_frame, light_read, light_sat,
                                          image_nan, cnt, full_well)
    return LumitexelStore(surfel_set=sset, counts=cnt, tile_size=tile_size, light_position=light_pos,
                          light_intensity=intensity, camera_center=cam_center, full_well=full_well,
                          n_missing_images=int((~present).sum()), filter=filter, warnings=msgs,
                          input_counts=input_counts, tile_arrays=tiles)


def _capture_root(capture) -> Path | None:
    """The bundle directory of a capture read from disk (its ImageStore's root), else None."""
    root = getattr(capture.images, "root", None)
    return Path(root) if isinstance(root, (str, os.PathLike)) else None


def _flush(sink, buffered: list, tile_size: int) -> None:
    """Split one camera's buffered (surfels, cam, light, fr_cos) batches by tile and hand them to the sink."""
    buffered = [b for b in buffered if b[0].size]  # a camera whose every pixel was saturated or bad gives nothing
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
