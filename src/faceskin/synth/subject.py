"""Synthetic subjects: a face mesh plus ground-truth maps as a :class:`SkinModel`.

:func:`make_subject` is the ground truth the fitting pipeline is tested
against (ARCHITECTURE.md, data flow): by default an identity of the ICT
Face Model Light (:mod:`faceskin.synth.ict`: a whole head in the common uv
space, every face's maps texel for texel in correspondence), or the
procedural face mask (:func:`faceskin.synth.face.procedural_face`,
``shape="procedural"``), or any user mesh in the world
frame (mm, +y up, looking towards +z) -- with uvs, which are kept exactly,
or without, in which case the mesh must be disk-like and is parameterised
(:func:`faceskin.geometry.parameterize.parameterize`). Landmarks of a user
mesh are found automatically (:func:`faceskin.synth.face.find_landmarks`).

For the real head scan of the test data
(``refdata/heads/leeperrysmith/LeePerrySmith_converted.obj``: units of about
53 mm, already +y up and looking towards +z) read it with
``faceskin.io.mesh.read_mesh(path, scale=53.0)``; its colour texture
``Map-COL.jpg`` can be passed as ``color_map=`` to seed the albedo's
large-scale variation.

:func:`sensor_sites` gives the three contact-sensor locations of PAPER.md
§5 (forehead, cheek, below the chin) of a subject.
"""

from __future__ import annotations

import os
from dataclasses import asdict

import numpy as np

from faceskin.errors import FileFormatError, InputError, MissingFileError
from faceskin.geometry.parameterize import parameterize
from faceskin.geometry.topology import check_mesh
from faceskin.io.basis_cache import cached_default_basis
from faceskin.model import bssrdf, dipole
from faceskin.model.brdf import BRDFBasis, directional_albedo
from faceskin.model.fresnel import ETA_SKIN, diffuse_fresnel_reflectance_exact, fresnel_reflectance
from faceskin.model.mesh import TriMesh
from faceskin.model.skin import SkinModel
from faceskin.geometry.subdivision import loop_subdivide
from faceskin.synth.face import FaceLandmarks, find_landmarks, procedural_face
from faceskin.synth.ict import N_IDENTITY_MODES, ict_face, ict_landmarks, identity_weights
from faceskin.synth.surface import OIL_ROUGHNESS, oil_basis, oil_weights
from faceskin.synth.maps import ground_truth_maps
from faceskin.synth.traits import Traits

__all__ = ["ENERGY_CAP", "SENSOR_SITES", "SHAPES", "ict_subdivisions", "make_subject", "parse_shape", "physical_maps", "read_color_map", "sensor_sites"]

SENSOR_SITES = {"forehead": "forehead", "cheek": "cheek_left", "below_chin": "below_chin"}
"""Contact-sensor sites (PAPER.md §5) and the landmark each sits on (the subject's left cheek)."""

_GENERATOR = "faceskin.synth.subject.make_subject"


def make_subject(
    traits: Traits,
    *,
    seed: int = 0,
    size: int = 1024,
    mesh: TriMesh | None = None,
    basis: BRDFBasis | None = None,
    landmarks: FaceLandmarks | None = None,
    color_map=None,
    resolution_mm: float = 1.0,
    shape_params: dict | None = None,
    shape: str = "ict",
    eta: float = ETA_SKIN,
    subsurface: str = "dipole",
    surface: str = "basis",
) -> SkinModel:
    """A synthetic subject: mesh, ground-truth maps and basis as a SkinModel.

    Parameters
    ----------
    traits : Traits
        Age, gender, skin type, condition.
    seed : int, optional
        Non-negative; seeds the face shape (procedural face) and the maps
        through two independent streams. Same arguments, same bytes.
    size : int, optional
        Texture resolution (default 1024; the paper: 2048).
    mesh : TriMesh, optional
        A face or head in the world frame, in mm. With uvs they are kept as
        they are; without, the mesh must be a topological disk and gets an
        area-preserving parameterisation (the model's mesh is then the
        welded disk). Default: a procedural face.
    basis : BRDFBasis, optional
        Basis of the coefficient maps; default
        :func:`faceskin.io.basis_cache.cached_default_basis` (linear space).
    landmarks : FaceLandmarks, optional
        Of ``mesh``; default: found automatically (or the procedural face's).
    color_map : (H, W, 3) array_like or path, optional
        sRGB colour texture of ``mesh`` (e.g. the head scan's ``Map-COL.jpg``)
        whose low-passed variation modulates the melanin and haemoglobin maps.
    resolution_mm, shape_params : optional
        Of the procedural face (ignored with ``mesh``).
    shape : str, optional
        The face when no ``mesh`` is given (:func:`parse_shape`). ``"ict"``
        (default): an identity of the ICT Face Model Light (a whole head and
        neck in the common uv space, :mod:`faceskin.synth.ict`) whose 100
        identity weights are drawn from N(0, 1) off the subject's seed;
        ``"ict:N"``: the identity of seed ``N`` (the same head whatever the
        subject's seed); ``"procedural"``: the procedural face mask of
        :func:`faceskin.synth.face.procedural_face`. ICT faces are Loop
        subdivided (:func:`ict_subdivisions`) and their landmarks come from
        the model's 68 (:func:`faceskin.synth.ict.ict_landmarks`).
    eta : float, optional
        Relative index of refraction of the skin (1.3).
    subsurface : {"dipole", "transport"}, optional
        The subsurface physics of the subject. ``"dipole"`` (default): the
        maps are the paper's model (the fit's own forward model).
        ``"transport"``: the skin is defined by its coefficients (``sigma_s'``,
        ``sigma_a`` from the sampled albedo and translucency through the
        dipole's relations, so that ``1/sigma_tr`` follows Table 2), its light
        by transport (:class:`faceskin.model.bssrdf.TabulatedTransport`, with
        transport's incidence gain and exit shape: the ``"angular"``
        weighting of :mod:`faceskin.model.angular`), and its albedo map holds the true diffuse
        reflectance of those coefficients (what transport gives, not Eq. 5).
    surface : {"basis", "oil"}, optional
        The subject's surface reflection. ``"basis"`` (default): coefficients
        over ``basis`` (the fit's own lobes). ``"oil"``: the analytic oil layer
        of :mod:`faceskin.synth.surface` (GGX with its own Fresnel at eta 1.42
        and forward scattering, energy-conserving, outside every basis the fit
        uses) with the maps' roughness and coverage; the model's basis is then
        :func:`faceskin.synth.surface.oil_basis`, its ``surface_fresnel``
        False (the lobes carry their own Fresnel).

    Returns
    -------
    SkinModel
        ``provenance`` records the generator, traits, seed, size, mesh
        source, landmarks, the sampled ``sigma_tr`` at the sensor sites, the
        appearance parameters and the feature counts (all JSON-serialisable).

    Raises
    ------
    InputError
        Bad traits, seed, size or color map.
    GeometryError
        A mesh without uvs that is not disk-like (the message says why), or
        one on which no face can be found.
    FileFormatError
        ``color_map`` names an unreadable image.

    Examples
    --------
    >>> model = make_subject(Traits(31, "male", "caucasian"), size=64,
    ...                      resolution_mm=4.0)  # doctest: +SKIP
    """
    if not isinstance(traits, Traits):
        raise InputError(f"traits must be a Traits, got {type(traits).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    eta = float(eta)
    if not (1.0 < eta < 2.0):
        raise InputError(f"eta must lie in (1, 2), got {eta}")
    if subsurface not in ("dipole", "transport"):
        raise InputError(f"subsurface must be 'dipole' or 'transport', got {subsurface!r}")
    if surface not in ("basis", "oil"):
        raise InputError(f"surface must be 'basis' or 'oil', got {surface!r}")
    face_rng, maps_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
    distortion = None
    kind, identity_seed = parse_shape(shape)
    if mesh is None and kind == "ict":
        weights = identity_weights(identity_seed) if identity_seed is not None else \
            face_rng.standard_normal(N_IDENTITY_MODES)
        levels = ict_subdivisions(int(size))
        mesh = ict_face(weights, name="ict" if identity_seed is None else f"ict-seed{identity_seed}")
        for _ in range(levels):
            mesh = loop_subdivide(mesh)
        source = {"kind": "ict", "identity_seed": identity_seed, "subdivisions": levels,
                  "identity_weights": [float(w) for w in weights]}
        landmarks = ict_landmarks(mesh) if landmarks is None else landmarks
    elif mesh is None:
        mesh, found, distortion = procedural_face(resolution_mm=resolution_mm, seed=face_rng,
                                                  shape_params=shape_params, return_distortion=True)
        source = {"kind": "procedural", "resolution_mm": float(resolution_mm),
                  "shape_params": dict(shape_params or {})}
        landmarks = found if landmarks is None else landmarks
    else:
        check_mesh(mesh, what="make_subject")
        if mesh.uvs is None:
            param = parameterize(mesh, method="slim")  # GeometryError unless disk-like
            mesh = param.mesh
            distortion = {k: getattr(param, k) for k in ("area_log_rms", "area_ratio_p01", "area_ratio_p99",
                                                         "stretch_l2", "n_flipped")}
            source = {"kind": "user", "name": mesh.name, "uvs": "parameterised (slim)"}
        else:
            source = {"kind": "user", "name": mesh.name, "uvs": "kept"}
        if landmarks is None:
            landmarks = find_landmarks(mesh)
    if not isinstance(landmarks, FaceLandmarks):
        raise InputError(f"landmarks must be a FaceLandmarks, got {type(landmarks).__name__}")
    if color_map is not None:
        if isinstance(color_map, (str, os.PathLike)):
            source["color_map"] = os.fspath(color_map)
            color_map = read_color_map(color_map)
        else:
            source["color_map"] = "array"
    if basis is None:
        basis = cached_default_basis()
    maps = ground_truth_maps(mesh, landmarks, traits, seed=maps_rng, size=size, basis=basis, color_map=color_map)
    provenance = {
        "generator": _GENERATOR,
        "traits": traits.to_dict(),
        "seed": seed,
        "size": int(size),
        "mesh": source,
        "landmarks": landmarks.to_json(),
        "sigma_tr_sites_per_mm": {k: [float(x) for x in v] for k, v in maps.sigma_tr_sites.items()},
        "appearance": {k: float(v) for k, v in asdict(maps.appearance).items()},
        "features": {k: int(v) for k, v in maps.features.items()},
        "basis_names": list(basis.names),
    }
    if distortion is not None:
        provenance["uv_distortion"] = {k: float(v) for k, v in distortion.items()}
    if surface == "oil":
        basis = oil_basis()
        coeffs = oil_weights(maps.surface.roughness, maps.surface.weight)
        provenance["basis_names"] = list(basis.names)
    else:
        # The model's surface term is Fr(eta, n.wi) fs (PAPER.md §1) and the basis lobes carry their own
        # Fresnel, so the maps' lobe weights (which target the lobes' own specular albedo, 0.02-0.08) are
        # divided by the cosine-weighted hemispherical mean of Fr, F_dr,ext(eta) = 2 ∫ Fr(mu) mu dmu
        # (0.061 at eta 1.3): averaged over incidence, Fr fs then has the lobes' specular albedo. (Dividing
        # by Fr(eta, 1) instead matches at normal incidence but makes grazing highlights ~3.6x too strong.)
        fr_mean = float(diffuse_fresnel_reflectance_exact(eta, inside=False))
        provenance["coefficient_scale"] = 1.0 / fr_mean
        coeffs, n_capped = _energy_capped(maps.coeffs / np.float32(fr_mean), basis, eta)
        provenance["energy_capped_texels"] = n_capped
    albedo, weighting = maps.albedo, "paper"
    if subsurface == "transport":
        albedo, weighting = _transport_albedo(maps.albedo, eta), "angular"
    provenance["subsurface"] = subsurface
    provenance["surface"] = surface
    return SkinModel(
        mesh=mesh,
        albedo=albedo,
        translucency=maps.translucency,
        normal=maps.normal,
        coeffs=coeffs,
        basis=basis,
        eta=eta,
        subsurface=subsurface,
        weighting=weighting,
        surface_fresnel=surface != "oil",
        provenance=provenance,
    )


SHAPES = ("ict", "procedural")
"""The faces :func:`make_subject` makes without a mesh (``"ict"`` also as ``"ict:SEED"``)."""


def ict_subdivisions(size: int) -> int:
    """Loop subdivisions of an ICT face for maps of ``size``: 1 up to 1024^2 (face edges ~1.2 mm), else 2.

    The model's face edges are about 2.3 mm long, its head's 6.3 mm: one
    level takes silhouettes and shadow edges below the detail of a 1024^2
    map; the maps' normals carry everything finer.
    """
    return 1 if size <= 1024 else 2


def parse_shape(shape) -> tuple[str, int | None]:
    """``"ict"`` -> ("ict", None), ``"ict:7"`` -> ("ict", 7), ``"procedural"`` -> ("procedural", None).

    Raises
    ------
    InputError
        Anything else (the message lists the forms).
    """
    text = shape.strip() if isinstance(shape, str) else None
    if text in SHAPES:
        return text, None
    if text and text.startswith("ict:") and text[4:].strip().isdigit():
        return "ict", int(text[4:].strip())
    raise InputError(f"shape must be 'ict', 'ict:SEED' (SEED a non-negative integer) or 'procedural', got {shape!r}")


ENERGY_CAP = 0.9
"""Largest directional albedo ``max_theta ∫ Fr fs cos`` of a basis-surface subject's texel (the fit's bound is 1)."""


def _energy_capped(coeffs: np.ndarray, basis: BRDFBasis, eta: float) -> tuple[np.ndarray, int]:
    """The coefficients scaled per texel so that ``Fr fs`` reflects at most :data:`ENERGY_CAP` at every incidence.

    ``∫ Fr(eta, n.wi) fs cos dω_o = Fr(theta_i) sum_k c_k a_k(theta_i)`` with the
    lobes' directional albedos ``a_k`` (half-vector quadrature, 48 x 96, at 25
    incidences up to 89.5°). Returns the coefficients (float32) and how many
    texels were scaled down.
    """
    theta = np.radians(np.concatenate([np.linspace(0.0, 88.0, 23), [89.0, 89.5]]))
    a = directional_albedo(basis, theta, n=48)  # (25, K)
    flat = coeffs.reshape(-1, coeffs.shape[-1]).astype(np.float64)
    peak = (fresnel_reflectance(np.cos(theta), eta)[None] * (flat @ a.T)).max(axis=1)
    scale = np.where(peak > ENERGY_CAP, ENERGY_CAP / np.maximum(peak, 1e-30), 1.0)
    out = (flat * scale[:, None]).reshape(coeffs.shape).astype(np.float32)
    return out, int((scale < 1.0).sum())


def _transport_albedo(rd_dipole: np.ndarray, eta: float) -> np.ndarray:
    """The true diffuse reflectance of the skin whose dipole albedo is ``rd_dipole``.

    Its coefficients follow the dipole's relations (Jensen 2001 Eq. 5 gives
    ``alpha'``; the translucency map, ``1/sigma_tr``, is the same for both and
    fixes ``sigma_t'``); transport's total depends on ``alpha'`` alone.
    """
    alpha_prime = dipole.reduced_albedo_from_rd(np.clip(rd_dipole, 0.0, 0.999), eta)
    return bssrdf.get("transport").total_reflectance(alpha_prime, eta).astype(np.float32)


def physical_maps(model: SkinModel) -> dict[str, np.ndarray]:
    """A subject's physical parameter maps, as named (H, W) float32 channels (``ground_truth/physical.exr``).

    ``sigma_s_prime.R/G/B`` and ``sigma_a.R/G/B`` (mm^-1): the coefficients its
    albedo and translucency maps stand for under its own subsurface model
    (:meth:`faceskin.model.bssrdf.SubsurfaceModel.coefficients_from_rd_translucency`;
    0 outside the chart). With the oil surface also ``oil.roughness`` (GGX
    ``alpha``), ``oil.coverage`` (the film's fraction) and ``oil.forward`` (the
    forward lobe's weight), from its coefficients over
    :func:`faceskin.synth.surface.oil_basis`.
    """
    rd, tr = model.albedo.astype(np.float64), model.translucency.astype(np.float64)
    chart = (rd > 0).all(axis=2) & (tr > 0).all(axis=2)
    ssp, sa = np.zeros_like(rd), np.zeros_like(rd)
    sub = bssrdf.get(model.subsurface)
    rd_chart = np.clip(rd[chart], 1e-6, sub.largest_rd(model.eta))
    ssp[chart], sa[chart] = sub.coefficients_from_rd_translucency(rd_chart, tr[chart], model.eta)
    out = {f"{name}.{ch}": a[..., k].astype(np.float32) for name, a in (("sigma_s_prime", ssp), ("sigma_a", sa))
           for k, ch in enumerate("RGB")}
    if tuple(model.basis.names) == tuple(oil_basis().names):
        c = model.coeffs.astype(np.float64)
        ggx = c[..., :len(OIL_ROUGHNESS)]
        coverage = ggx.sum(axis=2)
        log_a = np.log(np.asarray(OIL_ROUGHNESS))
        with np.errstate(invalid="ignore", divide="ignore"):
            rough = np.exp(np.where(coverage > 0, (ggx * log_a).sum(axis=2) / coverage, log_a[0]))
        out.update({"oil.roughness": rough.astype(np.float32), "oil.coverage": coverage.astype(np.float32),
                    "oil.forward": c[..., -1].astype(np.float32)})
    return out


def sensor_sites(model_or_landmarks) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Contact-sensor locations of a subject: forehead, cheek and below the chin (PAPER.md §5).

    Parameters
    ----------
    model_or_landmarks : SkinModel or FaceLandmarks
        A model made by :func:`make_subject` (its ``provenance["landmarks"]``)
        or any SkinModel (landmarks are then found on its mesh), or landmarks
        with normals.

    Returns
    -------
    dict of str -> (position (3,), normal (3,)) float64, mm
        Keys "forehead", "cheek" (the subject's left), "below_chin"; the
        normal is the unit outward surface normal.
    """
    if isinstance(model_or_landmarks, FaceLandmarks):
        lm = model_or_landmarks
    elif isinstance(model_or_landmarks, SkinModel):
        rec = model_or_landmarks.provenance.get("landmarks") if isinstance(model_or_landmarks.provenance, dict) else None
        lm = FaceLandmarks.from_json(rec) if rec is not None else find_landmarks(model_or_landmarks.mesh)
    else:
        raise InputError(f"sensor_sites needs a SkinModel or FaceLandmarks, got {type(model_or_landmarks).__name__}")
    out = {}
    for site, name in SENSOR_SITES.items():
        if name not in lm.normals:
            raise InputError(f"landmark {name!r} has no normal; snap the landmarks onto the mesh "
                             "(faceskin.synth.face.snap_landmarks) first")
        out[site] = (np.array(getattr(lm, name), dtype=np.float64), np.array(lm.normals[name], dtype=np.float64))
    return out


def read_color_map(path) -> np.ndarray:
    """Read an 8-bit sRGB colour texture (JPEG / PNG) as an (H, W, 3) uint8 array.

    Raises
    ------
    MissingFileError
        No such file.
    FileFormatError
        Not a readable RGB image.
    """
    import imageio.v3 as iio  # noqa: PLC0415

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise MissingFileError(path, "no such colour map")
    try:
        img = np.asarray(iio.imread(path))
    except Exception as exc:  # imageio raises many types for malformed files
        raise FileFormatError(path, f"cannot read the colour map ({type(exc).__name__}: {exc})") from None
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] < 3:
        raise FileFormatError(path, f"colour map must be an RGB image, got shape {img.shape}")
    if img.dtype != np.uint8:
        raise FileFormatError(path, f"colour map must be 8-bit sRGB, got {img.dtype}")
    return np.ascontiguousarray(img[..., :3])
