"""Faces built the real way, one task a face: synthetic subject -> virtual dome -> fit.

A database of the paper's size (87 faces in its dataset B) is built through
the same path as a real one (PAPER.md §6): each face is a synthetic subject
(:func:`faceskin.synth.subject.make_subject`), photographed by the virtual
dome (:func:`faceskin.synth.dome.virtual_capture`, written as a capture
bundle), and fitted (:func:`faceskin.fit.pipeline.fit_capture`, written as a
model bundle). Faces are independent, so :func:`build_faces` runs one task a
face wherever :func:`faceskin.fit.distributed.map_tiles` runs tiles: in this
process, on a ``LocalCluster`` (``"processes"``), or on a Dask scheduler.
Each face is seeded by its own :attr:`FaceSpec.seed` only, so where it runs
changes no byte of its bundle (tested).

Layout under ``root`` (a face database, :mod:`faceskin.io.database`)::

    database.json         one record per face built (traits, seed, made via "capture")
    bases/<sha256>.npz    each basis once (the fitted faces' NMF bases, the truths' default basis)
    samples/<face_id>.npz a fitted face's NMF sample: full-basis coefficients (:func:`write_nmf_sample`)
    faces/<face_id>/      the fitted model bundle (what the analysis reads)
    truth/<face_id>/      the subject (ground truth), with keep_truth=True
    captures/<face_id>/   the capture, with keep_capture=True

A capture that is not kept is written to a hidden work folder under ``root``
and removed once its fit is written; a face whose model bundle already exists
is not built again (``resume=True``), so a killed build goes on where it
stopped (bundle writes are atomic: a bundle on disk is whole).
"""

from __future__ import annotations

import os
import re
import shutil
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from faceskin.errors import FileFormatError, InputError, MissingFileError
from faceskin.fit.distributed import TilePool, map_tiles
from faceskin.fit.pipeline import FitOptions, fit_capture
from faceskin.io.basis_cache import cached_default_basis
from faceskin.io.atomic import atomic_file
from faceskin.io.capture_bundle import read_capture
from faceskin.io.database import BASES_DIR, VIA, open_database
from faceskin.io.model_bundle import write_model
from faceskin.rig.dome import make_dome
from faceskin.synth.dome import virtual_capture
from faceskin.synth.subject import make_subject, parse_shape, sensor_sites
from faceskin.synth.traits import Traits

__all__ = ["SAMPLES_DIR", "FaceBuildOptions", "FaceRecord", "FaceSpec", "build_face", "build_faces",
           "read_nmf_sample", "write_nmf_sample"]

SAMPLES_DIR = "samples"
"""``samples/<face_id>.npz``: a fitted face's NMF sample, its full-basis coefficients (for the analysis)."""

_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


@dataclass(frozen=True)
class FaceSpec:
    """One face to build: its id (a folder name), its traits and its seed (subject, sensor noise and fit)."""

    face_id: str
    traits: Traits = field(default_factory=Traits)
    seed: int = 0

    def __post_init__(self):
        if not isinstance(self.face_id, str) or not _ID.match(self.face_id):
            raise InputError(f"face id {self.face_id!r}: use 1-64 letters, digits, '_', '-' or '.', "
                             f"starting with a letter or digit")


@dataclass(frozen=True)
class FaceBuildOptions:
    """The path's settings, one set for every face of a build.

    The defaults are the population build's: 1024^2 ground-truth maps on an
    ICT identity drawn from the face's seed (``shape``, as
    :func:`faceskin.synth.subject.make_subject` takes it; the procedural face
    is meshed at ``face_resolution_mm``), the 16 x 150
    dome at 256^2, maps fitted at 256^2 (the capture resolves about
    that many texels), k = 4, the paper's fit order. The faces are made of
    the honest world (``world``: transport's subsurface, ``world_surface``:
    the oil layer, physics the fit does not contain) and fitted with
    faceskin's options (``fit_subsurface`` photon beam diffusion,
    ``fit_weighting`` angular, ``fit_surface_fresnel`` False: the lobes'
    own Fresnel), the combination whose maps come back within a few per cent
    on the demo (README, "What is measured"); the paper's model is
    ``fit_subsurface="dipole", fit_weighting="paper", fit_surface_fresnel=True``.

    ``truth_db`` (a folder, with ``via="capture"``): each subject is also
    written there as a face of a ground-truth database, the same bundle a
    ``via="ground-truth"`` build of that folder makes, without synthesising
    the subject a second time (:func:`build_faces` records it).
    """

    subject_size: int = 1024
    shape: str = "ict"
    face_resolution_mm: float = 1.0
    image_size: int = 256
    n_cameras: int = 16
    n_lights: int = 150
    fit_size: int = 256
    n_nmf: int = 4
    nmf_points: int = 5000
    half: bool = True
    keep_capture: bool = False
    keep_truth: bool = False
    truth_db: str | None = None
    resume: bool = True
    via: str = "capture"
    world: str = "transport"
    world_surface: str = "oil"
    fit_subsurface: str = "pbd"
    fit_weighting: str = "angular"
    fit_surface_fresnel: bool = False

    def __post_init__(self):
        for name in ("subject_size", "image_size", "n_cameras", "n_lights", "fit_size", "n_nmf", "nmf_points"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InputError(f"FaceBuildOptions.{name} must be a positive integer, got {v!r}")
        if not (isinstance(self.face_resolution_mm, (int, float)) and 0.1 <= self.face_resolution_mm <= 5.0):
            raise InputError(f"FaceBuildOptions.face_resolution_mm must be in [0.1, 5] mm, "
                             f"got {self.face_resolution_mm!r}")
        parse_shape(self.shape)
        if self.via not in VIA:
            raise InputError(f"FaceBuildOptions.via must be one of {VIA}, got {self.via!r}")
        if self.truth_db is not None and self.via != "capture":
            raise InputError("FaceBuildOptions.truth_db is for builds via capture (a ground-truth build is one)")


@dataclass
class FaceRecord:
    """What :func:`build_face` did: where the bundle is and what each stage took (s; empty when resumed)."""

    face_id: str
    traits: Traits
    seed: int
    bundle: Path
    timings: dict = field(default_factory=dict)
    counts: dict = field(default_factory=dict)
    resumed: bool = False


def build_face(spec: FaceSpec, root: str | os.PathLike, options: FaceBuildOptions | None = None, *,
               progress: bool = False) -> FaceRecord:
    """Synthesise, photograph and fit one face; write its model bundle to ``root/faces/<face_id>``.

    With ``options.via == "ground-truth"`` the synthetic subject itself is
    the face's bundle (no capture, no fit: the fast path of a population
    build, and the truth a fitted build is compared with).

    Parameters
    ----------
    spec : FaceSpec
    root : path
        The build's folder (created if missing).
    options : FaceBuildOptions, optional
    progress : bool, keyword-only
        Stage lines / bars of the capture and the fit.

    Returns
    -------
    FaceRecord
    """
    opts = options or FaceBuildOptions()
    root = Path(root)
    bundle = root / "faces" / spec.face_id
    truth_bundle = None if opts.truth_db is None else Path(opts.truth_db) / "faces" / spec.face_id
    if opts.resume and (bundle / "model.json").is_file():
        if truth_bundle is not None and not (truth_bundle / "model.json").is_file():  # fitted before, truth not kept
            build_face(spec, opts.truth_db, replace(opts, via="ground-truth", truth_db=None), progress=progress)
        return FaceRecord(spec.face_id, spec.traits, spec.seed, bundle, resumed=True)
    root.mkdir(parents=True, exist_ok=True)
    timings = {}
    t = time.perf_counter()
    subject = make_subject(spec.traits, seed=spec.seed, size=opts.subject_size, shape=opts.shape,
                           resolution_mm=float(opts.face_resolution_mm), subsurface=opts.world,
                           surface=opts.world_surface)
    if opts.via == "ground-truth":
        write_model(bundle, subject, basis_store=root / BASES_DIR)
        timings["subject"] = time.perf_counter() - t
        return FaceRecord(spec.face_id, spec.traits, spec.seed, bundle, timings)
    if truth_bundle is not None:
        write_model(truth_bundle, subject, basis_store=Path(opts.truth_db) / BASES_DIR)
    if opts.keep_truth:
        write_model(root / "truth" / spec.face_id, subject, basis_store=root / BASES_DIR)
    timings["subject"] = time.perf_counter() - t

    work = None
    if opts.keep_capture:
        cap_dir = root / "captures" / spec.face_id
    else:
        work = root / f".faceskin-build-{spec.face_id}"
        shutil.rmtree(work, ignore_errors=True)
        cap_dir = work / "capture"
    try:
        t = time.perf_counter()
        rig = make_dome(opts.n_lights, opts.n_cameras, opts.image_size)
        virtual_capture(subject, rig, cap_dir, sites=sensor_sites(subject), seed=spec.seed, half=opts.half,
                        progress=progress)
        landmarks = subject.provenance.get("landmarks")
        del subject
        timings["capture"] = time.perf_counter() - t

        t = time.perf_counter()
        fit_opts = FitOptions(size=opts.fit_size, n_nmf=opts.n_nmf, nmf_points=opts.nmf_points, seed=spec.seed,
                              nmf_ks=(), subsurface=opts.fit_subsurface, weighting=opts.fit_weighting,
                              surface_fresnel=opts.fit_surface_fresnel)
        res = fit_capture(read_capture(cap_dir), cached_default_basis(), fit_opts, progress=progress,
                          work_dir=work or root)
        if landmarks is not None:  # the scanned mesh's landmarks (a lab marks them on its scan): regions, sites
            res.model.provenance["landmarks"] = landmarks
            res.model.provenance["landmarks_from"] = "the capture's mesh (the subject's landmarks)"
        write_nmf_sample(root / SAMPLES_DIR / f"{spec.face_id}.npz", res)
        write_model(bundle, res.model, basis_store=root / BASES_DIR)
        timings["fit"] = time.perf_counter() - t
    finally:
        if work is not None:
            shutil.rmtree(work, ignore_errors=True)
    return FaceRecord(spec.face_id, spec.traits, spec.seed, bundle, timings, dict(res.counts))


def write_nmf_sample(path: str | os.PathLike, result) -> Path:
    """Write a fit's NMF sample (atomic): the full-basis coefficients the paper's analysis reads (§10.1).

    ``coeffs`` (S, K) float32: the full basis's NNLS coefficients of the
    sample's trusted lumitexels (the fit's ``sample_coeffs``; untrusted
    ones dropped); ``texels`` (S, 2) int64: their texel (row, col) at the
    model's map size; ``basis_names`` (K,): the full basis's BRDF names, in
    order (the default basis of :func:`faceskin.io.basis_cache.cached_default_basis`).
    """
    path = Path(path)
    if result.sample is None or result.sample_coeffs is None:
        raise InputError(f"{path}: the fit kept no NMF sample (full_basis='everywhere')")
    c = np.asarray(result.sample_coeffs, dtype=np.float32)
    keep = np.isfinite(c).all(axis=1)
    texels = np.asarray(result.texels)[np.asarray(result.sample)[keep]].astype(np.int64)
    names = np.array(cached_default_basis().names)
    with atomic_file(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, coeffs=c[keep], texels=texels, basis_names=names)
    return path


def read_nmf_sample(path: str | os.PathLike) -> dict:
    """``{"coeffs", "texels", "basis_names"}`` of :func:`write_nmf_sample` (FileFormatError naming a bad file)."""
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "no NMF sample for this face")
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: np.asarray(z[k]) for k in ("coeffs", "texels", "basis_names")}
    except (OSError, ValueError, KeyError) as exc:
        raise FileFormatError(path, f"not an NMF sample file: {exc}") from None
    c = out["coeffs"]
    if c.ndim != 2 or c.shape[1] != out["basis_names"].shape[0] or out["texels"].shape != (c.shape[0], 2) \
            or not np.isfinite(c).all() or (c < 0).any():
        raise FileFormatError(path, "coeffs must be finite, non-negative (S, K) with (S, 2) texels and K names")
    return out


def build_faces(specs, root: str | os.PathLike, options: FaceBuildOptions | None = None, *, scheduler=None,
                progress: bool = True) -> list[FaceRecord]:
    """Build every face of ``specs`` (one task a face); records in the order of ``specs``.

    ``scheduler`` is that of :func:`faceskin.fit.distributed.map_tiles`:
    None (this process, face after face), ``"processes"`` /
    ``"processes:N"`` (a LocalCluster), a scheduler address, or an open
    pool / client. Every face's bundle is the same, byte for byte, wherever
    it was built. Duplicate face ids are an :class:`InputError` (two tasks
    would write one folder).
    """
    specs = list(specs)
    seen: set = set()
    for s in specs:
        if not isinstance(s, FaceSpec):
            raise InputError(f"build_faces takes FaceSpec items, got {type(s).__name__}")
        if s.face_id in seen:
            raise InputError(f"face id {s.face_id!r} appears twice")
        seen.add(s.face_id)
    opts = options or FaceBuildOptions()
    root = Path(root).resolve()  # workers may run elsewhere: an absolute path (a shared file system)
    if isinstance(scheduler, str):  # connect before the database is created: a bad address leaves nothing behind
        with TilePool(scheduler) as pool:
            return build_faces(specs, root, opts, scheduler=pool, progress=progress)
    db = open_database(root, create=True)
    truth_db = None
    if opts.truth_db is not None:
        opts = replace(opts, truth_db=str(Path(opts.truth_db).resolve()))
        truth_db = open_database(opts.truth_db, create=True)
    by_id = {s.face_id: s for s in specs}
    out = []
    if scheduler is None:  # here, face after face: each face's own bars (capture, fit), a line per face
        def here():
            for i, s in enumerate(specs):
                _announce(s, i, len(specs), progress)
                yield s, build_face(s, root, opts, progress=progress)

        results = here()
    else:
        results = map_tiles(_build_task, specs, str(root), opts, scheduler=scheduler, progress=progress,
                            label="faces", total=len(specs))
    for _, rec in results:
        # the workers write the bundles; this process alone writes database.json, a face at a time
        if rec.resumed and progress:
            print(f"  {rec.face_id}: already built, skipped", flush=True)
        if not (rec.resumed and rec.face_id in db):
            db.record_face(rec.face_id, traits=by_id[rec.face_id].traits.to_dict(), via=opts.via,
                           seeds={"face": by_id[rec.face_id].seed})
        if truth_db is not None and rec.face_id not in truth_db:
            truth_db.record_face(rec.face_id, traits=by_id[rec.face_id].traits.to_dict(), via="ground-truth",
                                 seeds={"face": by_id[rec.face_id].seed})
        out.append(rec)
    return out


def _announce(spec: FaceSpec, index: int, total: int, enabled: bool) -> None:
    """The whole build's progress, in process: ``[faces] 3/24 b003 (...)`` before each face."""
    if enabled:
        t = spec.traits
        print(f"[faces] {index + 1}/{total} {spec.face_id} ({t.age}, {t.gender}, {t.skin_type}, {t.condition})",
              flush=True)


def _build_task(spec: FaceSpec, root: str, options: FaceBuildOptions) -> FaceRecord:
    """One face on a worker (no bars: the build shows faces done)."""
    return build_face(spec, root, options, progress=False)
