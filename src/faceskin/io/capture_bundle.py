"""The ``CaptureBundle``: one face captured (or simulated) in the dome.

Layout (ARCHITECTURE.md "On-disk bundles")::

    capture/
      rig.json                    manifest, written last (faceskin.io.rig_json);
                                  also holds the capture's metadata under "capture"
      mesh.ply                    scanned geometry (mm), uvs optional
      images/camCC/lightLLL.exr   HDR linear image of camera CC lit by light LLL
                                  (two-digit camera, three-digit light index;
                                  more digits beyond 99 / 999), channels R, G, B
      sensor.json                 contact-sensor profiles (below)
      ground_truth/               synthetic captures only: the SkinModel bundle
                                  that made it (faceskin.io.model_bundle), and
        physical.exr              its physical parameter maps, named channels
                                  (``ground_truth_maps``: e.g. sigma_s_prime.R,
                                  sigma_a.G in mm^-1, oil.roughness)

``sensor.json``::

    {"format": "faceskin.sensor", "schema_version": 1, "units": "mm",
     "profiles": [{"location": "forehead", "position": [x, y, z], "normal": [nx, ny, nz],
                   "distances_mm": [r_1, ..., r_n], "values": [[R, G, B], ...],
                   "source_radius_mm": a, "metadata": {...}}, ...]}

A profile is the measured radial diffuse reflectance ``Rd(r)`` (mm^-2, per RGB
channel) of the contact sensor (PAPER.md §5: one source fibre, 28 detector
fibres in a line) at one location of the face.

Images are read lazily (:class:`ImageStore`). Missing images are allowed (the
fit decides what it needs); :meth:`ImageStore.missing` lists them. Policy for
bad pixels: an image with any NaN or Inf pixel is refused
(:class:`~faceskin.errors.FileFormatError` naming the file and the count);
negative values (noise after dark-frame subtraction) are kept; saturation is
the rig's ``full_well``, for the fit to handle.

Writes are atomic: :class:`CaptureWriter` (used by :func:`write_capture`)
streams images into a temporary sibling directory and renames it into place
when the ``with`` block ends without an exception.
"""

from __future__ import annotations

import os
import re
import shutil
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from faceskin.errors import CalibrationError, FileFormatError, InputError, MissingFileError
from faceskin.io.atomic import atomic_dir, check_replaceable, is_temp_name, recover
from faceskin.io.manifest import ManifestFields, check_schema, read_json, write_json
from faceskin.io.exr import EXR_COMPRESSIONS, read_exr_info, read_rgb, write_exr, write_rgb
from faceskin.io.mesh import read_mesh, write_mesh
from faceskin.io.model_bundle import MODEL_MANIFEST, write_model
from faceskin.io.rig_json import rig_from_dict, rig_json_text, validate_rig
from faceskin.model.calibration import Rig
from faceskin.model.mesh import TriMesh
from faceskin.model.skin import SkinModel

__all__ = [
    "CAPTURE_MANIFEST",
    "GROUND_TRUTH_MAPS",
    "SENSOR_LOCATIONS",
    "SensorProfile",
    "CaptureBundle",
    "ImageStore",
    "CaptureWriter",
    "read_capture",
    "write_capture",
    "read_sensor",
    "write_sensor",
    "image_relpath",
]

CAPTURE_MANIFEST = "rig.json"
MESH_FILE = "mesh.ply"
SENSOR_FILE = "sensor.json"
IMAGES_DIR = "images"
GROUND_TRUTH_DIR = "ground_truth"
GROUND_TRUTH_MAPS = "physical.exr"
SENSOR_FORMAT = "faceskin.sensor"
SENSOR_SCHEMA_VERSION = 1
SENSOR_LOCATIONS = ("forehead", "cheek", "chin")  # where the paper measures (PAPER.md §5)
_NORMAL_TOL = 1e-3  # | |n| - 1 | allowed for a profile's surface normal (as for normal maps)

_CAM_RE = re.compile(r"^cam(\d{2,})$")
_LIGHT_RE = re.compile(r"^light(\d{3,})\.exr$")


def image_relpath(cam: int, light: int) -> Path:
    """``images/camCC/lightLLL.exr`` of a (camera, light) pair, relative to the bundle."""
    return Path(IMAGES_DIR) / f"cam{int(cam):02d}" / f"light{int(light):03d}.exr"


# --- sensor profiles ----------------------------------------------------------------


@dataclass(eq=False)
class SensorProfile:
    """One contact-sensor measurement: the radial diffuse reflectance profile at a point.

    Attributes
    ----------
    location : str
        Where on the face, usually one of ``SENSOR_LOCATIONS``
        (``"forehead"``, ``"cheek"``, ``"chin"``).
    position : (3,) float64
        Surface point under the source fibre, mm, world frame.
    normal : (3,) float64
        Unit surface normal there.
    distances_mm : (n,) float64
        Source-detector distances of the detector fibres (28 in the paper),
        mm, > 0 and strictly increasing.
    values : (n, 3) float64
        Rd(r) per RGB channel at those distances, mm^-2.
    source_radius_mm : float
        Radius of the source fibre's illuminated spot, mm (0 = a point).
    metadata : dict
        Free-form (exposure, sensor id, ...), JSON-serialisable.
    """

    location: str
    position: np.ndarray
    normal: np.ndarray
    distances_mm: np.ndarray
    values: np.ndarray
    source_radius_mm: float = 0.0
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        self.position = np.asarray(self.position, dtype=np.float64)
        self.normal = np.asarray(self.normal, dtype=np.float64)
        self.distances_mm = np.asarray(self.distances_mm, dtype=np.float64)
        self.values = np.asarray(self.values, dtype=np.float64)
        self.source_radius_mm = float(self.source_radius_mm)

    @property
    def n_fibres(self) -> int:
        return int(self.distances_mm.shape[0])


MAX_SENSOR_RD = 1e3
"""Largest |Rd(r)| (mm^-2) of a sensor reading: skin's profile peaks near 1 mm^-2 at the first fibre
(0.25 mm), a point source on any medium at r >= 0.1 mm stays below 1 / (pi r^2) ~ 32 mm^-2."""
SENSOR_NOISE_FLOOR = 0.1
"""A reading may dip below zero by detector noise, at most 10 % of the channel's peak."""
SENSOR_SITE_MAX_MM = 10.0
"""A contact sensor touches the skin: its site lies within the mesh's bounding box grown by 10 mm (or by a
tenth of the box's diagonal, if more) for registration error; a cheap test that catches a site far off."""


def _check_profile(p: SensorProfile, where: str, fail) -> None:
    if not isinstance(p, SensorProfile):
        fail(f"{where}: need a SensorProfile, got {type(p).__name__}")
    if not isinstance(p.location, str) or not p.location:
        fail(f"{where}: location must be a non-empty string, got {p.location!r}")
    if p.position.shape != (3,) or not np.isfinite(p.position).all():
        fail(f"{where}: position must be 3 finite numbers (mm), got {p.position.tolist()}")
    if p.normal.shape != (3,) or not np.isfinite(p.normal).all():
        fail(f"{where}: normal must be 3 finite numbers, got {p.normal.tolist()}")
    if float(np.abs(p.normal).max()) > 1.0 + _NORMAL_TOL:  # not unit (and |n| of 1e308 entries overflows)
        fail(f"{where}: normal must be unit length, got {p.normal.tolist()}")
    length = float(np.linalg.norm(p.normal))
    if abs(length - 1.0) > _NORMAL_TOL:
        fail(f"{where}: normal must be unit length, |n| = {length:.9g}")
    r = p.distances_mm
    if r.ndim != 1 or r.size == 0:
        fail(f"{where}: distances_mm must be a non-empty (n,) list, got shape {r.shape}")
    bad = ~np.isfinite(r) | (r <= 0) | np.concatenate([[False], np.diff(r) <= 0])
    if bad.any():
        i = int(np.argmax(bad))
        fail(f"{where}: distances_mm must be finite, > 0 and strictly increasing (fibre {i}: {r[i]:.6g} mm)")
    if p.values.shape != (r.size, 3):
        fail(f"{where}: values must be (n, 3) = ({r.size}, 3), got {p.values.shape}")
    if not np.isfinite(p.values).all():
        fail(f"{where}: values have NaN/Inf")
    if float(np.abs(p.values).max()) > MAX_SENSOR_RD:
        fail(f"{where}: values up to {float(np.abs(p.values).max()):g} mm^-2, beyond any diffuse reflectance "
             f"profile (<= {MAX_SENSOR_RD:g} mm^-2)")
    peak = p.values.max(axis=0)
    for c in range(3):
        if peak[c] <= 0:
            fail(f"{where}: channel {'RGB'[c]} has no positive reading: no light reached the detectors")
        low = float(p.values[:, c].min())
        if low < -SENSOR_NOISE_FLOOR * peak[c]:
            fail(f"{where}: channel {'RGB'[c]} reads {low:g} mm^-2, below -{SENSOR_NOISE_FLOOR:g} x its peak "
                 f"{peak[c]:g}: more negative than noise")
    if not np.isfinite(p.source_radius_mm) or p.source_radius_mm < 0:
        fail(f"{where}: source_radius_mm must be finite and >= 0, got {p.source_radius_mm}")
    if not isinstance(p.metadata, dict):
        fail(f"{where}: metadata must be a dict")


def _sensor_dict(profiles: Sequence[SensorProfile], path: Path) -> dict:
    def fail(problem):
        raise FileFormatError(path, problem)

    for i, p in enumerate(profiles):
        _check_profile(p, f"profile {i}", fail)
    return {
        "format": SENSOR_FORMAT,
        "schema_version": SENSOR_SCHEMA_VERSION,
        "units": "mm",
        "profiles": [
            {
                "location": p.location,
                "position": p.position.tolist(),
                "normal": p.normal.tolist(),
                "distances_mm": p.distances_mm.tolist(),
                "values": p.values.tolist(),
                "source_radius_mm": p.source_radius_mm,
                "metadata": p.metadata,
            }
            for p in profiles
        ],
    }


def write_sensor(path: str | os.PathLike, profiles: Sequence[SensorProfile]) -> None:
    """Validate and write contact-sensor profiles as ``sensor.json``, atomically.

    Raises
    ------
    FileFormatError
        A profile is invalid (see :class:`SensorProfile`); names ``path``.
    """
    path = Path(path)
    write_json(path, _sensor_dict(list(profiles), path))


def read_sensor(path: str | os.PathLike) -> list[SensorProfile]:
    """Read and validate ``sensor.json``.

    Raises
    ------
    MissingFileError, SchemaVersionError, FileFormatError
    """
    path = Path(path)
    d = read_json(path)
    f = ManifestFields(path)
    check_schema(f, d, fmt=SENSOR_FORMAT, version=SENSOR_SCHEMA_VERSION)
    out = []
    for i, q in enumerate(f.items(d, "profiles")):
        w = f"profiles[{i}]."
        p = SensorProfile(
            location=f.string(q, "location", w),
            position=f.array(q, "position", w, shape=(3,)),
            normal=f.array(q, "normal", w, shape=(3,)),
            distances_mm=f.array(q, "distances_mm", w, shape=(-1,)),
            values=f.array(q, "values", w, shape=(-1, 3)),
            source_radius_mm=f.number(q, "source_radius_mm", w),
            metadata=f.mapping(q, "metadata", w, default={}),
        )
        _check_profile(p, f"profile {i}", f.fail)
        out.append(p)
    return out


# --- images -------------------------------------------------------------------------


def _check_key(key, rig: Rig) -> tuple[int, int]:
    if not (isinstance(key, tuple) and len(key) == 2):
        raise KeyError(key)
    cam, light = key
    if not all(isinstance(i, (int, np.integer)) and not isinstance(i, bool) for i in key):
        raise KeyError(key)
    cam, light = int(cam), int(light)
    if not (0 <= cam < len(rig.cameras) and 0 <= light < len(rig.lights)):
        raise KeyError(key)
    return cam, light


class ImageStore(Mapping):
    """Lazy mapping ``(cam_index, light_index) -> (H, W, 3) float32`` over ``images/``.

    Each access reads ``images/camCC/lightLLL.exr`` (nothing is cached) and
    checks it: channels R, G, B, size ``(camera.height, camera.width)``, no
    NaN / Inf pixel (FileFormatError naming the file). ``keys()``, ``in`` and
    ``len`` use the files present when the store was made, without reading
    them.

    Parameters
    ----------
    root : str or os.PathLike
        The bundle directory (the one holding ``images/``).
    rig : Rig
        Its calibration: the expected image sizes and index ranges.

    Raises
    ------
    FileFormatError
        An image file names a camera or light index the rig does not have.
    """

    def __init__(self, root: str | os.PathLike, rig: Rig):
        self.root = Path(root)
        self.rig = rig
        self._keys = self._scan()

    def _scan(self) -> frozenset[tuple[int, int]]:
        images = self.root / IMAGES_DIR
        if not images.is_dir():
            return frozenset()
        keys = set()
        n_cam, n_light = len(self.rig.cameras), len(self.rig.lights)
        for cam_dir in sorted(images.iterdir()):
            m = _CAM_RE.match(cam_dir.name)
            if m is None or not cam_dir.is_dir():
                continue
            cam = int(m.group(1))
            for f in sorted(cam_dir.iterdir()):
                ml = _LIGHT_RE.match(f.name)
                if ml is None or is_temp_name(f.name) or not f.is_file():
                    continue
                light = int(ml.group(1))
                if f.relative_to(self.root) != image_relpath(cam, light):
                    raise FileFormatError(f, f"non-canonical image name (expected {image_relpath(cam, light)})")
                if cam >= n_cam:
                    raise FileFormatError(f, f"camera index {cam} is not in the rig ({n_cam} cameras)")
                if light >= n_light:
                    raise FileFormatError(f, f"light index {light} is not in the rig ({n_light} lights)")
                keys.add((cam, light))
        return frozenset(keys)

    def path(self, cam: int, light: int) -> Path:
        """The file of image ``(cam, light)`` (whether or not it exists)."""
        return self.root / image_relpath(cam, light)

    def __getitem__(self, key) -> np.ndarray:
        cam, light = _check_key(key, self.rig)
        if (cam, light) not in self._keys:
            raise KeyError(key)
        file = self.path(cam, light)
        if not file.is_file():
            raise MissingFileError(file, "image listed when the capture was opened has disappeared")
        img = read_rgb(file)
        problem = _image_problem(img, self.rig.cameras[cam], float(self.rig.full_well))
        if problem:
            raise FileFormatError(file, problem)
        return img

    def __contains__(self, key) -> bool:
        try:
            return _check_key(key, self.rig) in self._keys
        except KeyError:
            return False

    def __iter__(self) -> Iterator[tuple[int, int]]:
        return iter(sorted(self._keys))

    def __len__(self) -> int:
        return len(self._keys)

    def expected(self) -> list[tuple[int, int]]:
        """Every (cam, light) pair of the rig, sorted."""
        return [(cam, light) for cam in range(len(self.rig.cameras)) for light in range(len(self.rig.lights))]

    def missing(self) -> list[tuple[int, int]]:
        """(cam, light) pairs of the rig that have no image file, sorted."""
        return [k for k in self.expected() if k not in self._keys]

    def check_sizes(self) -> None:
        """Read every image's header (not its pixels) and check its size and channels.

        Raises
        ------
        FileFormatError
            Naming the first image of the wrong size or without R, G, B.
        """
        for cam, light in self:
            file = self.path(cam, light)
            h, w, names = read_exr_info(file)
            c = self.rig.cameras[cam]
            if (h, w) != (c.height, c.width):
                raise FileFormatError(file, f"image is {w}x{h} but camera {cam} ({c.name!r}) is {c.width}x{c.height}")
            if not {"R", "G", "B"} <= set(names):
                raise FileFormatError(file, f"image lacks R, G, B channels (has {names})")

    def __repr__(self) -> str:
        return f"ImageStore({os.fspath(self.root)!r}: {len(self)} of {len(self.rig.cameras) * len(self.rig.lights)} images)"


MAX_PIXEL_NO_FULL_WELL = 1e30
"""|pixel| bound of an image whose rig gives no full well (``null``): far above any radiance, far below the
float32 limit (3.4e38) where sums overflow."""
FULL_WELL_MARGIN = 1e3
"""A pixel at or above the full well is saturated (the fit leaves it out), so values somewhat above it are
legitimate (a capture tool that does not clip); a thousand full wells is not a camera's."""


def _image_problem(img: np.ndarray, cam, full_well: float = float("inf")) -> str | None:
    """What is wrong with an image for camera ``cam`` (None if nothing).

    Besides the shape and NaN / Inf: values beyond what a camera can give.
    With a finite ``full_well`` (the saturation radiance) a pixel lies in
    ``[-full_well, FULL_WELL_MARGIN * full_well]`` (noise dips below zero by
    far less than a full well); without one, ``|pixel| <= MAX_PIXEL_NO_FULL_WELL``
    (a bound that always holds).
    """
    want = (cam.height, cam.width, 3)
    if img.shape != want:
        return f"image must be (H, W, 3) = {want} for camera {cam.name!r}, got {img.shape}"
    bad = ~np.isfinite(img)
    if bad.any():
        idx = tuple(int(i) for i in np.unravel_index(int(np.argmax(bad)), bad.shape))
        return f"image has {int(bad.sum())} NaN/Inf values (first at row, col, channel {idx})"
    if np.isfinite(full_well):
        lo, hi = max(-full_well, -MAX_PIXEL_NO_FULL_WELL), min(FULL_WELL_MARGIN * full_well, MAX_PIXEL_NO_FULL_WELL)
        why = f"the rig's full_well is {full_well:g}"
    else:
        lo, hi, why = -MAX_PIXEL_NO_FULL_WELL, MAX_PIXEL_NO_FULL_WELL, "no camera gives more"
    bad = (img < lo) | (img > hi)
    if bad.any():
        idx = tuple(int(i) for i in np.unravel_index(int(np.argmax(bad)), bad.shape))
        return (f"image has {int(bad.sum())} values outside [{lo:g}, {hi:g}] ({why}; first at row, col, channel "
                f"{idx}: {float(img[idx]):g})")
    return None


# --- the bundle ---------------------------------------------------------------------


@dataclass(eq=False)
class CaptureBundle:
    """A capture: calibration, geometry, images, contact-sensor profiles.

    Attributes
    ----------
    rig : Rig
        Cameras, lights, exposures (mm).
    mesh : TriMesh
        The scanned geometry (mm), uvs optional.
    images : Mapping[(int, int), (H, W, 3) float32 ndarray]
        ``(cam_index, light_index)`` -> HDR linear image; an :class:`ImageStore`
        (lazy) when read from disk, any mapping (e.g. a dict) when building one.
    sensor : list of SensorProfile
    ground_truth_path : Path or None
        The ``ground_truth/`` SkinModel bundle of a synthetic capture; read it
        with :func:`faceskin.io.model_bundle.read_model` (``fit`` never does).
    metadata : dict
        Free-form, JSON-serialisable (subject id, date, simulator settings).
    """

    rig: Rig
    mesh: TriMesh
    images: Mapping = field(default_factory=dict)
    sensor: list = field(default_factory=list)
    ground_truth_path: Path | None = None
    metadata: dict = field(default_factory=dict)


class CaptureWriter:
    """Stream a capture to disk, atomically (a context manager).

    On entering, the mesh, ``sensor.json`` and the ground truth are written
    into a temporary sibling of ``path``; :meth:`add_image` writes images as
    they come; on a normal exit ``rig.json`` is written last and the directory
    renamed into place. On an exception nothing replaces ``path``.

    Parameters
    ----------
    path : str or os.PathLike
        The capture bundle directory.
    rig : Rig
        Validated now (CalibrationError naming ``path/rig.json``).
    mesh : TriMesh
    sensor : sequence of SensorProfile, keyword-only
    ground_truth : SkinModel or path of a model bundle, optional, keyword-only
        Written (a SkinModel) or copied (a bundle directory) to ``ground_truth/``.
    ground_truth_maps : dict of (H, W) arrays, optional, keyword-only
        Named maps written beside it as ``ground_truth/physical.exr`` (float32).
    metadata : dict, keyword-only
        The capture's metadata (stored in rig.json under ``capture``).
    half : bool, keyword-only
        Store images as HALF floats (values beyond 65504 are refused).
    compression : str, keyword-only
        The images' lossless EXR compression (:data:`faceskin.io.exr.EXR_COMPRESSIONS`);
        default PIZ (wavelet + Huffman), on noisy photographs smaller and faster than ZIP.
    durable : bool, keyword-only
        ``fsync`` before the commit.

    Examples
    --------
    >>> with CaptureWriter(out, rig, mesh, sensor=profiles) as w:  # doctest: +SKIP
    ...     for cam, light, img in render_all():
    ...         w.add_image(cam, light, img)
    """

    def __init__(
        self,
        path: str | os.PathLike,
        rig: Rig,
        mesh: TriMesh,
        *,
        sensor: Sequence[SensorProfile] = (),
        ground_truth: SkinModel | str | os.PathLike | None = None,
        ground_truth_maps: dict | None = None,
        metadata: dict | None = None,
        half: bool = False,
        compression: str = "piz",
        durable: bool = False,
        overwrite: bool = True,
    ):
        self.path = Path(path)
        self.overwrite = bool(overwrite)
        check_replaceable(self.path, manifest=CAPTURE_MANIFEST, overwrite=self.overwrite)  # before any work
        if compression not in EXR_COMPRESSIONS:
            raise InputError(f"{self.path}: compression must be one of {sorted(EXR_COMPRESSIONS)}, got {compression!r}")
        self.compression = compression
        validate_rig(rig, path=self.path / CAPTURE_MANIFEST)
        if not isinstance(mesh, TriMesh):
            raise InputError(f"{self.path / MESH_FILE}: need a TriMesh, got {type(mesh).__name__}")
        self.rig = rig
        self.mesh = mesh
        self.sensor = list(sensor)
        self._sensor_dict = _sensor_dict(self.sensor, self.path / SENSOR_FILE)
        self.metadata = {} if metadata is None else metadata
        if not isinstance(self.metadata, dict):
            raise InputError(f"{self.path / CAPTURE_MANIFEST}: capture metadata must be a dict")
        # Fail on unserialisable metadata before anything is written.
        self._rig_text = rig_json_text(
            rig, path=self.path / CAPTURE_MANIFEST, extra={"capture": {"mesh_name": str(mesh.name), "metadata": self.metadata}}
        )
        if ground_truth is not None and not isinstance(ground_truth, SkinModel):
            gt = Path(ground_truth)
            if not (gt / MODEL_MANIFEST).is_file():
                raise MissingFileError(gt / MODEL_MANIFEST, "ground truth is not a complete model bundle")
            ground_truth = gt
        self.ground_truth = ground_truth
        self.ground_truth_maps = dict(ground_truth_maps or {})
        if self.ground_truth_maps and ground_truth is None:
            raise InputError(f"{self.path}: ground_truth_maps need a ground truth")
        self.half = bool(half)
        self.durable = bool(durable)
        self._cm = None
        self._tmp: Path | None = None
        self._written: set[tuple[int, int]] = set()

    def __enter__(self) -> CaptureWriter:
        if self._cm is not None:
            raise InputError(f"{self.path}: a CaptureWriter can be entered only once")
        self._cm = atomic_dir(self.path, manifest=CAPTURE_MANIFEST, durable=self.durable, overwrite=self.overwrite)
        self._tmp = self._cm.__enter__()
        try:
            write_mesh(self._tmp / MESH_FILE, self.mesh)
            write_json(self._tmp / SENSOR_FILE, self._sensor_dict)
            if isinstance(self.ground_truth, SkinModel):
                write_model(self._tmp / GROUND_TRUTH_DIR, self.ground_truth)
            elif self.ground_truth is not None:
                shutil.copytree(self.ground_truth, self._tmp / GROUND_TRUTH_DIR, symlinks=False)
            if self.ground_truth_maps:
                write_exr(self._tmp / GROUND_TRUTH_DIR / GROUND_TRUTH_MAPS,
                          {k: np.asarray(v, dtype=np.float32) for k, v in self.ground_truth_maps.items()})
        except BaseException as exc:
            self._cm.__exit__(type(exc), exc, exc.__traceback__)
            self._tmp = None
            raise
        return self

    @property
    def images_written(self) -> list[tuple[int, int]]:
        """(cam, light) pairs added so far, sorted."""
        return sorted(self._written)

    def add_image(self, cam: int, light: int, image: np.ndarray) -> None:
        """Write the HDR image of camera ``cam`` under light ``light`` (replaces an earlier one).

        Parameters
        ----------
        cam, light : int
            Indices into ``rig.cameras`` / ``rig.lights``.
        image : (H, W, 3) array_like
            Linear HDR radiance, (camera.height, camera.width, 3), finite;
            stored as float32 (or float16 with ``half``).

        Raises
        ------
        InputError
            Outside the ``with`` block, bad indices, wrong shape, NaN / Inf.
        """
        if self._tmp is None:
            raise InputError(f"{self.path}: add_image() must be called inside the CaptureWriter's with-block")
        try:
            cam_i, light_i = _check_key((cam, light), self.rig)
        except KeyError:
            raise InputError(
                f"{self.path}: image index (cam={cam!r}, light={light!r}) outside the rig "
                f"({len(self.rig.cameras)} cameras, {len(self.rig.lights)} lights)"
            ) from None
        img = np.asarray(image)
        file = self.path / image_relpath(cam_i, light_i)
        if not np.issubdtype(img.dtype, np.number) or np.iscomplexobj(img):
            raise InputError(f"{file}: image must be real numbers, got dtype {img.dtype}")
        img = np.ascontiguousarray(img, dtype=np.float32)
        problem = _image_problem(img, self.rig.cameras[cam_i], float(self.rig.full_well))
        if problem:
            raise InputError(f"{file}: {problem}")
        write_rgb(self._tmp / image_relpath(cam_i, light_i), img, half=self.half, compression=self.compression)
        self._written.add((cam_i, light_i))

    def __exit__(self, exc_type, exc, tb):
        cm, self._cm = self._cm, None
        tmp, self._tmp = self._tmp, None
        if cm is None or tmp is None:
            return False
        if exc_type is None:
            try:
                (tmp / CAPTURE_MANIFEST).write_text(self._rig_text, encoding="utf-8")  # LAST
            except BaseException as err:
                cm.__exit__(type(err), err, err.__traceback__)
                raise
        return cm.__exit__(exc_type, exc, tb)


def write_capture(path: str | os.PathLike, capture: CaptureBundle, *, half: bool = False, durable: bool = False,
                  overwrite: bool = True) -> None:
    """Write a CaptureBundle directory, atomically (through :class:`CaptureWriter`).

    Parameters
    ----------
    path : str or os.PathLike
    capture : CaptureBundle
        ``images`` may be any mapping, including the :class:`ImageStore` of a
        capture read from ``path`` itself (it is read before being replaced);
        ``ground_truth_path`` (a model bundle) is copied.
    half : bool, keyword-only
        Store images as HALF floats.
    durable : bool, keyword-only
        ``fsync`` before the commit.
    overwrite : bool, keyword-only
        Whether an existing capture bundle at ``path`` may be replaced.

    Raises
    ------
    CalibrationError
        The rig is invalid.
    InputError, FileFormatError
        Bad images, mesh, sensor profiles or metadata.
    """
    if not isinstance(capture, CaptureBundle):
        raise InputError(f"{path}: need a CaptureBundle, got {type(capture).__name__}")
    with CaptureWriter(
        path,
        capture.rig,
        capture.mesh,
        sensor=capture.sensor,
        ground_truth=capture.ground_truth_path,
        metadata=capture.metadata,
        half=half,
        durable=durable,
        overwrite=overwrite,
    ) as w:
        for key in capture.images:
            if not (isinstance(key, tuple) and len(key) == 2):
                raise InputError(f"{path}: image keys must be (cam_index, light_index), got {key!r}")
            w.add_image(key[0], key[1], capture.images[key])


def read_capture(path: str | os.PathLike) -> CaptureBundle:
    """Read and validate a CaptureBundle (images stay on disk, see :class:`ImageStore`).

    Parameters
    ----------
    path : str or os.PathLike
        The capture bundle directory.

    Returns
    -------
    CaptureBundle

    Raises
    ------
    MissingFileError
        No bundle, no rig.json (incomplete), no mesh.ply or sensor.json.
    SchemaVersionError
        rig.json or sensor.json of another schema version.
    CalibrationError
        rig.json is inconsistent (see :mod:`faceskin.io.rig_json`).
    FileFormatError
        Bad mesh, sensor profiles, image names or ground truth.
    """
    path = Path(path)
    if is_temp_name(path.name):
        raise FileFormatError(path, "is the temporary directory of an interrupted write, not a bundle")
    recover(path, manifest=CAPTURE_MANIFEST)
    if not path.is_dir():
        raise MissingFileError(path, "no such capture bundle directory" if not path.exists() else "not a directory")
    rig_file = path / CAPTURE_MANIFEST
    if not rig_file.is_file():
        raise MissingFileError(rig_file, "not a complete capture bundle: rig.json is missing")
    d = read_json(rig_file, error=CalibrationError)
    rig = rig_from_dict(d, path=rig_file)
    fields = ManifestFields(rig_file, CalibrationError)
    capture_meta = fields.mapping(d, "capture", default={"metadata": {}})
    metadata = fields.mapping(capture_meta, "metadata", "capture.", default={})
    mesh = read_mesh(path / MESH_FILE)
    mesh.name = str(capture_meta.get("mesh_name", mesh.name))
    sensor = read_sensor(path / SENSOR_FILE)
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    margin = max(SENSOR_SITE_MAX_MM, 0.1 * float(np.linalg.norm(hi - lo)))
    for i, p in enumerate(sensor):
        gap = float(np.linalg.norm(np.maximum(lo - p.position, 0) + np.maximum(p.position - hi, 0)))
        if gap > margin:
            raise FileFormatError(path / SENSOR_FILE, f"profile {i} ({p.location}): the site {p.position.tolist()} is "
                                                      f"{gap:.4g} mm outside the mesh's bounding box (a contact sensor "
                                                      f"touches the skin: <= {margin:.3g} mm)")
    gt = path / GROUND_TRUTH_DIR
    ground_truth_path = None
    if gt.exists():
        if not (gt / MODEL_MANIFEST).is_file():
            raise FileFormatError(gt, "ground_truth/ is not a complete model bundle (no model.json)")
        ground_truth_path = gt
    return CaptureBundle(
        rig=rig,
        mesh=mesh,
        images=ImageStore(path, rig),
        sensor=sensor,
        ground_truth_path=ground_truth_path,
        metadata=metadata,
    )

