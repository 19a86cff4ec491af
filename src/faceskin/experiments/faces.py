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
from dataclasses import dataclass, field
from pathlib import Path

from faceskin.errors import InputError
from faceskin.fit.distributed import map_tiles
from faceskin.fit.pipeline import FitOptions, fit_capture
from faceskin.io.basis_cache import cached_default_basis
from faceskin.io.capture_bundle import read_capture
from faceskin.io.database import BASES_DIR, open_database
from faceskin.io.model_bundle import write_model
from faceskin.rig.dome import make_dome
from faceskin.synth.dome import virtual_capture
from faceskin.synth.subject import make_subject, sensor_sites
from faceskin.synth.traits import Traits

__all__ = ["FaceBuildOptions", "FaceRecord", "FaceSpec", "build_face", "build_faces"]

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

    The defaults are the population build's: 1024^2 ground-truth maps on the
    procedural face meshed at 1 mm (``face_resolution_mm``), the 16 x 150
    dome at 256^2, maps fitted at 256^2 (the capture resolves about
    that many texels), k = 4, the paper's fit order.
    """

    subject_size: int = 1024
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
    resume: bool = True

    def __post_init__(self):
        for name in ("subject_size", "image_size", "n_cameras", "n_lights", "fit_size", "n_nmf", "nmf_points"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InputError(f"FaceBuildOptions.{name} must be a positive integer, got {v!r}")
        if not (isinstance(self.face_resolution_mm, (int, float)) and 0.1 <= self.face_resolution_mm <= 5.0):
            raise InputError(f"FaceBuildOptions.face_resolution_mm must be in [0.1, 5] mm, "
                             f"got {self.face_resolution_mm!r}")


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
    if opts.resume and (bundle / "model.json").is_file():
        return FaceRecord(spec.face_id, spec.traits, spec.seed, bundle, resumed=True)
    root.mkdir(parents=True, exist_ok=True)
    timings = {}
    t = time.perf_counter()
    subject = make_subject(spec.traits, seed=spec.seed, size=opts.subject_size,
                           resolution_mm=float(opts.face_resolution_mm))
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
        del subject
        timings["capture"] = time.perf_counter() - t

        t = time.perf_counter()
        fit_opts = FitOptions(size=opts.fit_size, n_nmf=opts.n_nmf, nmf_points=opts.nmf_points, seed=spec.seed,
                              nmf_ks=())
        res = fit_capture(read_capture(cap_dir), cached_default_basis(), fit_opts, progress=progress,
                          work_dir=work or root)
        write_model(bundle, res.model, basis_store=root / BASES_DIR)
        timings["fit"] = time.perf_counter() - t
    finally:
        if work is not None:
            shutil.rmtree(work, ignore_errors=True)
    return FaceRecord(spec.face_id, spec.traits, spec.seed, bundle, timings, dict(res.counts))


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
    db = open_database(root, create=True)
    by_id = {s.face_id: s for s in specs}
    out = []
    for _, rec in map_tiles(_build_task, specs, str(root), opts, scheduler=scheduler, progress=progress,
                            label="faces", total=len(specs)):
        # the workers write the bundles; this process alone writes database.json, a face at a time
        if not (rec.resumed and rec.face_id in db):
            db.record_face(rec.face_id, traits=by_id[rec.face_id].traits.to_dict(), via="capture",
                           seeds={"face": by_id[rec.face_id].seed})
        out.append(rec)
    return out


def _build_task(spec: FaceSpec, root: str, options: FaceBuildOptions) -> FaceRecord:
    """One face on a worker (no bars: the build shows faces done)."""
    return build_face(spec, root, options, progress=False)
