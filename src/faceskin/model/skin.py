"""``SkinModel``: the fitted (or ground-truth) appearance of one face.

The model of Weyrich et al. 2006 (§3, PAPER.md §1, ARCHITECTURE.md "The
model"): radiance leaving ``xo`` towards ``wo`` is

    L = Fr(eta, wi) fs(x, wi, wo) E(wi)                      surface (oil layer)
      + Ft(eta, wo) ∫ S_d(|xi - xo|) Ft(eta, wi) E(xi) dA     subsurface (dipole)

with the monochrome surface BRDF ``fs`` a non-negative combination of the
basis BRDFs (coefficient maps ``coeffs``), and the dipole parametrised by the
albedo map ``Rd`` and the translucency map ``1/sigma_tr``. This module
evaluates the local terms at texture coordinates; the spatial integral of the
subsurface term is the renderer's job (``faceskin.render``).

Maps are square ``(H, W, C)`` float32 textures in the glTF convention: uv
``(0, 0)`` is the top-left corner, row 0 is the top row, texel ``(row, col)``
covers ``u in [col/W, (col+1)/W)``, ``v in [row/H, (row+1)/H)`` and its centre
is at ``((col + 0.5)/W, (row + 0.5)/H)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from faceskin.errors import InputError
from faceskin.model import bssrdf
from faceskin.model.brdf import BRDFBasis
from faceskin.model.mesh import TriMesh
from faceskin.model.texture import sample_bilinear
from faceskin.model.fresnel import ETA_SKIN, fr_dielectric_scalar

SCHEMA_VERSION = 1

__all__ = ["MapSamples", "Parameter", "SCHEMA_VERSION", "SkinModel", "local_frame", "surface_brdf",
           "surface_brdf_scalar", "to_local"]


@dataclass(frozen=True)
class Parameter:
    """One fittable / editable parameter of the model (the single list, cf. Mitsuba's ``traverse()``).

    Attributes
    ----------
    name : str
        Public name (CLI, editor, viewer).
    attribute : str
        The :class:`SkinModel` attribute holding it.
    kind : "map" or "scalar"
    channels : tuple of str
        Channel names of a map (``("r", "g", "b")``, basis names, ...); ``()``
        for a scalar.
    units : str
        ``"1"`` for dimensionless.
    range : (float, float)
        Valid interval of every value (every component of a vector).
    fittable : bool
        Estimated by ``faceskin.fit`` from a capture.
    editable : bool
        Changed by ``faceskin.edit`` (traits, local features).
    description : str
        Meaning, with the paper section.
    closed : (bool, bool)
        Whether each end of ``range`` is allowed.
    unit_vector : bool
        Each texel is a unit vector (to ``UNIT_TOLERANCE``).

    :meth:`SkinModel.validate` checks every value against this list and
    ``faceskin info`` prints it.
    """

    name: str
    attribute: str
    kind: str
    channels: tuple[str, ...]
    units: str
    range: tuple[float, float]
    fittable: bool
    editable: bool
    description: str
    closed: tuple[bool, bool] = (True, True)
    unit_vector: bool = False

    @property
    def interval(self) -> str:
        """The range as text: ``[0, 1)``, ``> 0``, ``>= 1``, ..."""
        lo, hi = self.range
        if math.isinf(hi):
            return f"{'>=' if self.closed[0] else '>'} {lo:g}"
        return f"{'[' if self.closed[0] else '('}{lo:g}, {hi:g}{']' if self.closed[1] else ')'}"

    def problem(self, value) -> str | None:
        """What is wrong with finite ``value`` (a map or a scalar) for this parameter, or None."""
        v = np.asarray(value, dtype=np.float64)
        lo, hi = self.range
        below = (v < lo) if self.closed[0] else (v <= lo)
        above = (v > hi) if self.closed[1] else (v >= hi)
        bad = below | above
        if bad.any():
            units = "" if self.units == "1" else f", {self.units}"
            return (f"{self.name} ({self.description.split(',')[0]}{units}) must be {self.interval}: "
                    f"{int(bad.sum())} value(s) outside, in [{v.min():.4g}, {v.max():.4g}]")
        if self.unit_vector:
            length = np.linalg.norm(v, axis=-1)
            if np.abs(length - 1.0).max() > UNIT_TOLERANCE:
                return f"{self.name} map is not unit length (|n| in [{length.min():.3g}, {length.max():.3g}])"
        return None


UNIT_TOLERANCE = 1e-2
"""How far from 1 the length of a unit-vector parameter may be (maps are stored as float16 / float32)."""


@dataclass(eq=False)
class MapSamples:
    """Maps sampled at ``N`` texture coordinates (:meth:`SkinModel.sample_maps`).

    Attributes
    ----------
    albedo : (N, 3) float64, Rd
    translucency : (N, 3) float64, 1/sigma_tr in mm
    normal : (N, 3) float64, unit object-space normals (renormalised after interpolation)
    coeffs : (N, n_basis) float32, non-negative (float32 to keep N x 59 small)
    """

    albedo: np.ndarray
    translucency: np.ndarray
    normal: np.ndarray
    coeffs: np.ndarray


# ------------------------------------------------------------------ frames ---

@numba.njit(cache=True, nogil=True)
def surface_brdf_scalar(fs, cos_i, eta, cube, fresnel):
    """The model's surface BRDF ``Fr(eta, cos_i) fs`` (PAPER.md §1, the first term of Eq. 1), one value.

    ``fs`` is the basis combination ``sum_j c_j b_j(wi, wo)`` in the fit
    space: clipped at 0, then cubed when ``cube`` (the cube-root space);
    times the dielectric ``Fr`` of the oil layer at incidence ``cos_i`` unless
    ``fresnel`` is False. The one copy of the formula: the renderer's direct
    lighting, the fit's systems (``fs = 1``: the row scale ``Fr cos_i``) and
    :meth:`SkinModel.surface_term` call it. Multiply by the irradiance
    ``E = E_perp cos_i`` for the reflected radiance.
    """
    f = fs if fs > 0.0 else 0.0
    if cube:
        f = f * f * f
    if fresnel:
        f *= fr_dielectric_scalar(cos_i, eta)
    return f


@numba.njit(cache=True, nogil=True)
def _surface_brdf_kernel(fs, cos_i, eta, cube, fresnel, out):
    for q in range(fs.size):
        out[q] = surface_brdf_scalar(fs[q], cos_i[q], eta, cube, fresnel)


def surface_brdf(fs, cos_i, eta: float = ETA_SKIN, *, cube: bool = False, fresnel: bool = True) -> np.ndarray:
    """:func:`surface_brdf_scalar` over arrays: ``Fr(eta, cos_i) max(fs, 0)^(3 if cube)``, float64, shape of ``fs``."""
    f = np.ascontiguousarray(fs, dtype=np.float64)
    c = np.ascontiguousarray(np.broadcast_to(np.asarray(cos_i, dtype=np.float64), f.shape))
    out = np.empty(f.shape)
    _surface_brdf_kernel(f.reshape(-1), c.reshape(-1), float(eta), bool(cube), bool(fresnel), out.reshape(-1))
    return out


def local_frame(normal) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Orthonormal tangent frames ``(t, s, n)`` around unit normals.

    Duff et al. 2017 ("Building an Orthonormal Basis, Revisited"), branch-free
    and continuous except across ``n_z = 0``; the tables are isotropic, so any
    tangent will do.

    Parameters
    ----------
    normal : (N, 3) array_like, unit

    Returns
    -------
    t, s, n : (N, 3) float64 ndarrays, right-handed (``t x s = n``)
    """
    n = np.asarray(normal, dtype=np.float64)
    nx, ny, nz = n[:, 0], n[:, 1], n[:, 2]
    sign = np.where(nz >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + nz)
    b = nx * ny * a
    t = np.stack([1.0 + sign * nx * nx * a, sign * b, -sign * nx], axis=1)
    s = np.stack([b, sign + ny * ny * a, -ny], axis=1)
    return t, s, n


def to_local(d: np.ndarray, t: np.ndarray, s: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Directions ``d`` (N, 3) in the frames ``(t, s, n)`` (each (N, 3), :func:`local_frame`): ``(d.t, d.s, d.n)``."""
    return np.ascontiguousarray(np.stack([np.einsum("ij,ij->i", d, t), np.einsum("ij,ij->i", d, s),
                                          np.einsum("ij,ij->i", d, n)], axis=1))


def _unit_directions(d, name: str, n_points: int) -> np.ndarray:
    try:
        d = np.asarray(d, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a real array: {exc}") from None
    if d.ndim == 1:
        d = d[None]
    if d.ndim != 2 or d.shape[1] != 3 or d.shape[0] not in (1, n_points):
        raise InputError(f"{name} must have shape ({n_points}, 3) or (3,), got {d.shape}")
    if not np.isfinite(d).all():
        raise InputError(f"{name} contains NaN or Inf")
    length = np.linalg.norm(d, axis=1, keepdims=True)
    if (length < 1e-12).any():
        raise InputError(f"{name} contains zero-length directions")
    return np.broadcast_to(d / length, (n_points, 3))


# ------------------------------------------------------------------- model ---

@dataclass(eq=False)
class SkinModel:
    """Mesh, maps and basis of the Weyrich et al. 2006 skin model (PAPER.md §1).

    Attributes
    ----------
    mesh : TriMesh with uvs, mm
    albedo : (H, W, 3) float32, diffuse reflectance Rd per channel, in [0, 1)
    translucency : (H, W, 3) float32, 1/sigma_tr per channel, mm
    normal : (H, W, 3) float32, unit object-space normals
    coeffs : (H, W, n_basis) float32, non-negative coefficients over ``basis``
    basis : BRDFBasis (its ``space`` is the model's fit space)
    eta : relative index of refraction of the skin surface (1.3)
    subsurface : the subsurface model the albedo and translucency maps belong
        to, by name (:func:`faceskin.model.bssrdf.names`; the paper's ``"dipole"``)
    weighting : the directional weighting of the subsurface radiance
        (:data:`faceskin.model.bssrdf.WEIGHTINGS`; the paper's ``"paper"``)
    surface_fresnel : the surface term is ``Fr(eta, n.wi) fs`` (True, the
        paper's model), or ``fs`` itself (False: BRDFs that carry their own
        Fresnel, e.g. the virtual world's oil layer, :mod:`faceskin.synth.surface`)
    provenance : free-form dict (who made it, from what)
    """

    mesh: TriMesh
    albedo: np.ndarray
    translucency: np.ndarray
    normal: np.ndarray
    coeffs: np.ndarray
    basis: BRDFBasis
    eta: float = ETA_SKIN
    subsurface: str = "dipole"
    weighting: str = "paper"
    surface_fresnel: bool = True
    provenance: dict = field(default_factory=dict)

    @property
    def fit_space(self) -> str:
        return self.basis.space

    @property
    def size(self) -> int:
        return int(self.albedo.shape[0])

    # --------------------------------------------------------- parameters ---

    def parameters(self) -> list[Parameter]:
        """The model's fittable / editable parameters, in one list.

        The CLI, the editor and the viewer read this list (STYLE.md "what to
        absorb" 5, after Mitsuba 3's ``traverse()``). The basis tables are the
        dictionary the coefficients refer to, not a parameter.
        """
        inf = math.inf
        return [
            Parameter("albedo", "albedo", "map", ("r", "g", "b"), "1", (0.0, 1.0), True, True,
                      "diffuse reflectance Rd of the dipole, per channel (PAPER.md §3)", closed=(True, False)),
            Parameter("translucency", "translucency", "map", ("r", "g", "b"), "mm", (0.0, inf), True, True,
                      "translucency 1/sigma_tr, per channel (PAPER.md §5)", closed=(False, False)),
            Parameter("normal", "normal", "map", ("x", "y", "z"), "1", (-1.0, 1.0), True, False,
                      "fine-scale object-space unit normal (PAPER.md §3)", unit_vector=True),
            Parameter("coeffs", "coeffs", "map", tuple(self.basis.names), "1", (0.0, inf), True, True,
                      f"non-negative coefficients of the surface BRDF over the basis, {self.fit_space} space "
                      "(PAPER.md §4)", closed=(True, False)),
            Parameter("eta", "eta", "scalar", (), "1", (1.0, inf), False, False,
                      "relative index of refraction of the oil layer / skin, Fr and Ft (PAPER.md §1)",
                      closed=(True, False)),
        ]

    # --------------------------------------------------------- validation ---

    def validate(self) -> None:
        """Check shapes and values; raise :class:`~faceskin.errors.InputError` naming the problem.

        Checks, reading :meth:`parameters`: the maps are ``(S, S, C)`` with one
        common square size and the parameter's channel count; no NaN / Inf;
        every value in its parameter's range (albedo in ``[0, 1)``,
        translucency ``> 0``, unit normals to ``UNIT_TOLERANCE``, non-negative
        coefficients, ``eta >= 1``); the mesh has uvs; the basis has valid
        tables.
        """
        if not isinstance(self.basis, BRDFBasis):
            raise InputError(f"basis must be a BRDFBasis, got {type(self.basis).__name__}")
        if not isinstance(self.mesh, TriMesh):
            raise InputError(f"mesh must be a TriMesh, got {type(self.mesh).__name__}")
        if self.mesh.uvs is None:
            raise InputError("mesh has no uvs: the maps cannot be placed on it")
        params = self.parameters()
        size = None
        for p in params:
            if p.kind != "map":
                continue
            m = getattr(self, p.attribute)
            channels = len(p.channels)
            if not isinstance(m, np.ndarray) or m.ndim != 3:
                raise InputError(f"{p.name} map must be an (H, W, {channels}) array, got {np.shape(m)}")
            if m.shape[2] != channels:
                raise InputError(f"{p.name} map has {m.shape[2]} channels, expected {channels}")
            if m.shape[0] != m.shape[1]:
                raise InputError(f"{p.name} map is {m.shape[0]}x{m.shape[1]}; textures are square")
            if size is None:
                size = m.shape[0]
            elif m.shape[0] != size:
                raise InputError(f"{p.name} map is {m.shape[0]}^2 but albedo is {size}^2")
            if not np.issubdtype(m.dtype, np.floating):
                raise InputError(f"{p.name} map must be floating point, got {m.dtype}")
            if not np.isfinite(m).all():
                raise InputError(f"{p.name} map contains NaN or Inf")
        if size == 0:
            raise InputError("maps are empty")
        for p in params:
            value = getattr(self, p.attribute)
            if p.kind == "scalar":
                try:
                    value = float(value)
                except (TypeError, ValueError):
                    raise InputError(f"{p.name} must be a number, got {value!r}") from None
                if not math.isfinite(value):
                    raise InputError(f"{p.name} must be finite, got {value!r}")
            problem = p.problem(value)
            if problem:
                raise InputError(problem)
        bssrdf.get(self.subsurface)  # InputError naming the choices
        bssrdf.check_weighting(self.weighting)
        if not isinstance(self.surface_fresnel, (bool, np.bool_)):
            raise InputError(f"surface_fresnel must be True or False, got {self.surface_fresnel!r}")
        self.basis.validate()

    # ----------------------------------------------------------- sampling ---

    def sample_maps(self, uv) -> MapSamples:
        """Bilinear samples of every map at texture coordinates.

        Parameters
        ----------
        uv : (N, 2) array_like
            glTF convention (module docstring); clamped to ``[0, 1]`` and to
            the edge texels.

        Returns
        -------
        MapSamples
        """
        uv = _as_uv(uv)
        normal = sample_bilinear(self.normal, uv)
        length = np.linalg.norm(normal, axis=1, keepdims=True)
        normal = np.where(length > 1e-12, normal / np.where(length > 1e-12, length, 1.0), [0.0, 0.0, 1.0])
        return MapSamples(
            albedo=sample_bilinear(self.albedo, uv),
            translucency=sample_bilinear(self.translucency, uv),
            normal=normal,
            coeffs=sample_bilinear(self.coeffs, uv, dtype=np.float32),
        )

    def _normals(self, uv: np.ndarray, normal) -> np.ndarray:
        if normal is None:
            normal = sample_bilinear(self.normal, uv)
        return np.ascontiguousarray(_unit_directions(normal, "normal", uv.shape[0]))

    # --------------------------------------------------------- evaluation ---

    def surface_term(self, uv, wi, wo, normal=None, *, interpolation: str = "nearest", workers=None) -> np.ndarray:
        """Surface reflection ``Fr(eta, n.wi) fs(wi, wo)`` at texture coordinates (PAPER.md §1).

        Parameters
        ----------
        uv : (N, 2) array_like
            Texture coordinates (glTF convention).
        wi, wo : (N, 3) or (3,) array_like
            World-space directions to the light and to the viewer, away from
            the surface (normalised here).
        normal : (N, 3) array_like, optional
            Shading normals; default: the normal map at ``uv``. The local
            frame is any tangent frame around it (:func:`local_frame`; the
            basis is isotropic).
        interpolation : "nearest" or "trilinear", keyword-only
            Table lookup (:meth:`BRDFBasis.evaluate`).
        workers : int or None, keyword-only

        Returns
        -------
        (N,) float64 ndarray, 1/sr
            Monochrome; 0 where ``n.wi <= 0`` or ``n.wo <= 0``. Multiply by
            the irradiance ``E`` for the radiance.
        """

        uv = _as_uv(uv)
        n_pts = uv.shape[0]
        wi = _unit_directions(wi, "wi", n_pts)
        wo = _unit_directions(wo, "wo", n_pts)
        t, s, n = local_frame(self._normals(uv, normal))
        wi_l = to_local(wi, t, s, n)
        wo_l = to_local(wo, t, s, n)
        coeffs = sample_bilinear(self.coeffs, uv, dtype=np.float32)
        fs = self.basis.evaluate(coeffs, wi_l, wo_l, interpolation=interpolation, workers=workers)
        visible = (wi_l[:, 2] > 0.0) & (wo_l[:, 2] > 0.0)
        return np.where(visible, surface_brdf(fs, wi_l[:, 2], self.eta, fresnel=bool(self.surface_fresnel)), 0.0)

    def diffuse_brdf_term(self, uv, wi, wo, normal=None) -> np.ndarray:
        """BRDF approximation of the subsurface term, ``W(wi, wo) Rd`` (PAPER.md §3).

        ``W`` is the model's directional weighting
        (:func:`faceskin.model.bssrdf.directional_weight`; the paper's:
        ``Ft(eta, n.wi) Ft(eta, n.wo) / pi``).

        Parameters
        ----------
        uv : (N, 2) array_like
        wi, wo : (N, 3) or (3,) array_like
            World-space directions, away from the surface.
        normal : (N, 3) array_like, optional
            Default: the normal map at ``uv``.

        Returns
        -------
        (N, 3) float64 ndarray, 1/sr, RGB
            0 where ``n.wi <= 0`` or ``n.wo <= 0`` (``Ft = 0`` at grazing).
        """

        uv = _as_uv(uv)
        n_pts = uv.shape[0]
        wi = _unit_directions(wi, "wi", n_pts)
        wo = _unit_directions(wo, "wo", n_pts)
        n = self._normals(uv, normal)
        cos_i = np.einsum("ij,ij->i", wi, n)
        cos_o = np.einsum("ij,ij->i", wo, n)
        rd = sample_bilinear(self.albedo, uv)
        ci, co = np.clip(cos_i, 0.0, 1.0)[:, None], np.clip(cos_o, 0.0, 1.0)[:, None]
        alpha = self.reduced_albedo(rd) if self.weighting == "angular" else None
        w = bssrdf.directional_weight(ci, co, self.eta, self.weighting, alpha_prime=alpha)
        w = np.where(((cos_i > 0.0) & (cos_o > 0.0))[:, None], w, 0.0)
        return w * rd

    def reduced_albedo(self, rd) -> np.ndarray:
        """``alpha'`` of diffuse reflectance ``rd`` under the model's subsurface option (clipped to its range)."""
        return bssrdf.get(self.subsurface).reduced_albedo_clipped(rd, self.eta)


def _as_uv(uv) -> np.ndarray:
    try:
        uv = np.asarray(uv, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"uv must be a real array: {exc}") from None
    if uv.ndim == 1 and uv.shape[0] == 2:
        uv = uv[None]
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise InputError(f"uv must have shape (N, 2), got {uv.shape}")
    if not np.isfinite(uv).all():
        raise InputError("uv contains NaN or Inf")
    return np.ascontiguousarray(uv)
