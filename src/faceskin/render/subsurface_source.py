"""The subsurface term's source: transmitted irradiance at the texture surfels, and what the integrators make of it.

The part of :class:`faceskin.render.renderer.Renderer` that does not depend on
the view (ARCHITECTURE.md "The model"): the texture surfels that carry the
subsurface term's irradiance (:meth:`SubsurfaceSource.irradiance_points`), the
transmitted irradiance on them under the light samples,

    E_t = sum_l Ft(eta, cos_i) E_l                         (shadowed; PAPER.md §1)

with the weighting's factors (:func:`faceskin.model.bssrdf.directional_weight`,
the ``"angular"`` incidence gain), a texel's value the area mean over
``irradiance_supersampling^2`` sub-texel samples; and from it the
integrators' view-independent source: the surfel tree of the hierarchical
dipole (Jensen & Buhler 2002, :mod:`faceskin.render.subsurface`) or the
texture-space diffusion of d'Eon & Luebke 2007
(:class:`~faceskin.render.diffusion.TextureDiffusion`, with the Gaussians
narrower than ``sharp_sigma_texels`` evaluated at the camera samples). The
renderer's module docstring says why each choice was made; the measurements
are ``benchmarks/convergence.py``'s.

A mixin: the methods read the renderer's model, options, ray caster and
shading normals (``self.model``, ``self.options``, ``self.eta``,
``self.weighting``, ``self._shading_normal``, ``self._embree_args``, ``self.view_alpha``, and
``self._pixel_mm``: the finest pixel footprint of the views made, for :meth:`SubsurfaceSource.supersampling`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from faceskin.errors import InputError
from faceskin.geometry.surfels import surfels_from_texture
from faceskin.model import angular
from faceskin.model.fresnel import fresnel_transmittance
from faceskin.model.texture import sample_bilinear
from faceskin.render.diffusion import TextureDiffusion, stretch_map
from faceskin.render.direct_lighting import light_terms_kernel
from faceskin.render.lights import PointSamples
from faceskin.render.near_field import SubTexelGrid
from faceskin.render.sample_gather import GATHER_DELTA_SPACINGS, SampleGather
from faceskin.render.subsurface import integrate
from faceskin.render.sum_of_gaussians import default_sog_table, sog_weights
from faceskin.render.surfel_tree import build_tree

if TYPE_CHECKING:
    from faceskin.render.renderer import View

__all__ = ["IRRADIANCE_SUPERSAMPLING", "SUPERSAMPLING_MIN_PIXELS", "SubsurfaceSource", "normalize"]

IRRADIANCE_SUPERSAMPLING = 2
"""Sub-texel samples per side of the area-mean irradiance of a texel (:meth:`Renderer.transmitted_irradiance`)."""
SUPERSAMPLING_MIN_PIXELS = 1.0
"""``RenderOptions(irradiance_supersampling=None)``: the sub-texel samples are taken only where an irradiance
texel (its median side, mm) spans more than this many pixels of the finest view the renderer has made.

A texel smaller than a pixel cannot draw a shadow edge in texel steps that the pixel shows: the pixel's
samples already average several texels (the dome's 128^2 photographs of a 256^2 subject, a 1024^2 render on
a 2048^2 irradiance grid). Where the texels are larger (the dome's 256^2 photographs of a 256^2 subject:
1.7 px) the area mean stays. ``benchmarks/README.md`` ("The demo's time") has the measured differences."""


def normalize(v: np.ndarray) -> np.ndarray:
    """Unit vectors along the last axis (a zero vector stays zero)."""
    n = np.sqrt(np.einsum("...i,...i->...", v, v))[..., None]
    return v / np.where(n > 0, n, 1.0)


class SubsurfaceSource:
    """Irradiance at the texture surfels and the subsurface integrators' source (module docstring)."""

    # ....................................................... irradiance ...
    def supersampling(self, texel_mm: float) -> int:
        """Sub-texel samples per side of irradiance texels of median side ``texel_mm`` (``options.irradiance_supersampling``).

        ``None`` in the options: :data:`IRRADIANCE_SUPERSAMPLING` where a texel spans more than
        :data:`SUPERSAMPLING_MIN_PIXELS` pixels of the finest view made so far (a pixel's footprint
        at the mesh's centre), 1 where it spans fewer; before any view, :data:`IRRADIANCE_SUPERSAMPLING`.
        """
        f = self.options.irradiance_supersampling
        if f is not None:
            return int(f)
        if self._pixel_mm is None or texel_mm > SUPERSAMPLING_MIN_PIXELS * self._pixel_mm:
            return IRRADIANCE_SUPERSAMPLING
        return 1

    def irradiance_points(self):
        """The texture surfels that carry the subsurface term's irradiance, their shading normals and texels."""
        if self._irr is None:
            size = self.options.irradiance_size or min(self.model.size, 1024)
            surfels, texels = surfels_from_texture(self.model.mesh, int(size))
            n = self._shading_normal(surfels.uv, surfels.normal, surfels.normal)
            f = self.supersampling(float(np.median(np.sqrt(surfels.area))))
            self._irr = {"surfels": surfels, "texels": texels, "normal": n, "size": int(size), "supersampling": f,
                         "area": surfels.area}
            if f > 1:
                sub = self._irr["sub"] = self._sub_texel_points(surfels, texels, int(size), f)
                # a texel's area inside its chart: its sub-texels' (a chart's border texels cover less than a texel)
                self._irr["area"] = np.where(sub["texel_area"] > 0, sub["texel_area"], surfels.area)
        return self._irr

    def _sub_texel_points(self, surfels, texels: np.ndarray, size: int, f: int) -> dict:
        """The ``f x f`` sub-texel surfels of each texel (a ``f size`` map's), for the texel's area-mean irradiance.

        A sub-texel belongs to the texel it lies in when it is within ``4 sqrt(A)`` (A: the texel's area) of
        the texel's surfel: a sub-texel of another chart island packed into the same texel is elsewhere on
        the face. A sub-texel in a texel without a surfel (a chart's border texel whose centre lies outside
        the chart) belongs, in the ``"hierarchical"`` mode, to the nearest surfel of the 8 neighbouring texels
        within ``2 sqrt(A)``, so that the texels' sub-texel areas (``texel_area``, the surfels' areas there)
        cover the chart up to its edge, neither overlapping a neighbouring chart along a seam nor leaving a gap
        (the ``"texture"`` mode, the dome's, keeps each texel's own sub-texels). ``parent``: each kept sub-texel's surfel index;
        ``alone``: surfels with no sub-texel (a texel cut by a chart edge), which keep their centre's value.
        """
        sub, sub_texels = surfels_from_texture(self.model.mesh, size * f)
        index = np.full(size * size, -1, dtype=np.int64)
        index[texels[:, 0] * size + texels[:, 1]] = np.arange(texels.shape[0])
        tr, tc = sub_texels[:, 0] // f, sub_texels[:, 1] // f
        parent = index[tr * size + tc]

        keep = parent >= 0
        keep[keep] = (np.einsum("ij,ij->i", *(2 * [sub.position[keep] - surfels.position[parent[keep]]]))
                      <= 16.0 * surfels.area[parent[keep]])
        # the hierarchical mode's areas only: the texture mode's texel means stay its dome's (the fits' world)
        orphan = np.flatnonzero(parent < 0) if self.options.subsurface == "hierarchical" else np.zeros(0, np.int64)
        best, best_d = np.full(orphan.size, -1, dtype=np.int64), np.full(orphan.size, np.inf)
        for dr, dc in ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)):
            r, c = tr[orphan] + dr, tc[orphan] + dc
            inside = (r >= 0) & (r < size) & (c >= 0) & (c < size)
            cand = np.where(inside, index[np.clip(r, 0, size - 1) * size + np.clip(c, 0, size - 1)], -1)
            ok = cand >= 0
            d = np.full(orphan.size, np.inf)
            d[ok] = np.einsum("ij,ij->i", *(2 * [sub.position[orphan[ok]] - surfels.position[cand[ok]]]))
            ok[ok] = d[ok] <= 4.0 * surfels.area[cand[ok]]
            better = ok & (d < best_d)
            best[better], best_d[better] = cand[better], d[better]
        parent[orphan] = best
        keep[orphan] = best >= 0
        parent = parent[keep]
        uv, position, gnormal = sub.uv[keep], sub.position[keep], sub.normal[keep]
        area = sub.area[keep]
        total = np.bincount(parent, weights=area, minlength=texels.shape[0])
        return {"parent": parent, "weight": area / np.where(total > 0, total, 1.0)[parent], "uv": uv,
                "position": position, "gnormal": gnormal, "normal": self._shading_normal(uv, gnormal, gnormal),
                "alone": np.flatnonzero(total <= 0), "area": area, "texels": sub_texels[keep], "texel_area": total}

    def reduced_albedo(self, rd: np.ndarray) -> np.ndarray:
        """``alpha'`` of diffuse reflectance ``rd`` under the rendered subsurface model (clipped to its range)."""
        return self._subsurface_model.reduced_albedo_clipped(rd, self.eta)

    def _kept_gain(self, store: dict, key, uv=None, alpha=None) -> angular.IncidenceGain:
        """The ``"angular"`` weighting's incidence gain at some points, kept in ``store[key]``.

        Light independent (its albedo's table search is the costly part), so it is made once per set of
        points -- the irradiance texels, their sub-texel samples, a view's samples -- and reused by every
        light and every render of this renderer (the dome renders each of its lights on its own).
        ``alpha'`` from the albedo map at ``uv``, or given.
        """
        if key not in store:
            a = self.reduced_albedo(sample_bilinear(self.model.albedo, uv)) if alpha is None else alpha
            store[key] = angular.IncidenceGain(a, self.eta)
        return store[key]

    def _light_terms(self, points, normals, gnormals, sample):
        """One light sample: unit ``wi`` (N, 3), distance (N,), ``cos_i`` (N,, 0 where unlit or shadowed)."""
        kind, where, _ = sample
        n = points.shape[0]
        where = np.asarray(where, dtype=np.float64)
        wi, dist, cos_i = np.empty((n, 3)), np.empty(n), np.empty(n)
        light_terms_kernel(np.ascontiguousarray(points, dtype=np.float64),
                           np.ascontiguousarray(normals, dtype=np.float64),
                           np.ascontiguousarray(gnormals, dtype=np.float64), where, kind == "point",
                           *self._embree_args(), wi, dist, cos_i)
        return wi, dist, cos_i

    @staticmethod
    def _irradiance(sample, dist, cos_i):
        """(N, 3) irradiance ``E = I cos / d^2`` (points) or ``E_perp cos`` (directions)."""
        kind, _, value = sample
        scale = cos_i / dist ** 2 if kind == "point" else cos_i
        return value[None] * scale[:, None]

    @staticmethod
    def _samples(emitters):
        for em in emitters:
            if isinstance(em, PointSamples):
                for p, i in zip(em.positions, em.intensity):
                    yield ("point", np.asarray(p, float), np.asarray(i, float))
            else:
                for d, e in zip(em.directions, em.irradiance):
                    yield ("dir", normalize(np.asarray(d, float)), np.asarray(e, float))

    @classmethod
    def _light_arrays(cls, emitters):
        """Every light sample as arrays: position or direction (L, 3), intensity or irradiance (L, 3), is_point (L,)."""
        samples = list(cls._samples(emitters))
        where = np.array([s[1] for s in samples], dtype=np.float64).reshape(-1, 3)
        value = np.array([s[2] for s in samples], dtype=np.float64).reshape(-1, 3)
        return where, value, np.array([s[0] == "point" for s in samples], dtype=bool)

    def transmitted_irradiance(self, emitters) -> np.ndarray:
        """``E_t = sum_l Ft(eta, cos_i) E_l`` (RGB) at the texture surfels, shadowed.

        Times ``1 / (1 - F_dr,ext)`` for the ``"normalized"`` and ``"angular"``
        weightings (:func:`faceskin.model.bssrdf.directional_weight`), and for
        the latter the incidence gain ``a(alpha', cos_i)`` per channel.

        A surfel's value is its texel's area mean over ``irradiance_supersampling^2`` sub-texel
        samples (:meth:`_sub_texel_points`): the texel-centre value alone aliases a shadow edge into
        texel steps, which the profile's texel-wide Gaussians and the hierarchy's near field draw.
        """
        return self._transmitted_texels(emitters)[0]

    def _transmitted_texels(self, emitters) -> tuple[np.ndarray, np.ndarray | None]:
        """:meth:`transmitted_irradiance` at the texels (N, 3), and at their sub-texel samples (None without)."""
        irr = self.irradiance_points()
        s = irr["surfels"]
        angular_on = self.weighting == "angular"
        sub = irr.get("sub")
        if sub is None:
            return self._transmitted_at(s.position, irr["normal"], s.normal, emitters,
                                        self._kept_gain(irr, "gain", s.uv) if angular_on else None), None
        gain = self._kept_gain(sub, "gain", sub["uv"]) if angular_on else None
        e_sub = self._transmitted_at(sub["position"], sub["normal"], sub["gnormal"], emitters, gain)
        e_t = np.stack([np.bincount(sub["parent"], weights=sub["weight"] * e_sub[:, c], minlength=len(s))
                        for c in range(3)], axis=1)
        alone = sub["alone"]
        if alone.size:
            gain = self._kept_gain(sub, "gain_alone", s.uv[alone]) if angular_on else None
            e_t[alone] = self._transmitted_at(s.position[alone], irr["normal"][alone], s.normal[alone], emitters,
                                              gain)
        return e_t, e_sub

    def _sub_texel_grid(self) -> SubTexelGrid | None:
        """The hierarchical near field's sub-texel samples (:mod:`faceskin.render.near_field`), built once; None
        without sub-texels or with ``options.near_sub_texels`` off. A surfel without sub-texels (a texel cut by
        a chart edge) is its own sample, in its block's first sub-texel."""
        irr = self.irradiance_points()
        sub = irr.get("sub")
        if sub is None or not self.options.near_sub_texels:
            return None
        if "grid" not in irr:
            fine = self._fine_samples()
            irr["grid"] = SubTexelGrid.build(irr["supersampling"], irr["texels"], irr["surfels"].position,
                                             fine["texels"], fine["parent"], fine["position"], fine["area"],
                                             fine["normal"], stretch_map(self.model.mesh, irr["size"])[0])
        return irr["grid"]

    def _fine_samples(self) -> dict:
        """The irradiance's finest samples, on a ``supersampling x size`` grid: the sub-texels and, as their own
        samples in their block's first sub-texel, the surfels without one (``alone``); without sub-texels the
        surfels themselves. ``texels`` (S, 2), ``parent`` (S,) surfel index, ``position``, ``area``, ``normal``."""
        irr = self.irradiance_points()
        s, sub = irr["surfels"], irr.get("sub")
        if sub is None:
            return {"texels": irr["texels"], "parent": np.arange(len(s.area)), "position": s.position,
                    "area": irr["area"], "normal": s.normal}
        f, alone = irr["supersampling"], sub["alone"]
        return {"texels": np.concatenate([sub["texels"], f * irr["texels"][alone]]),
                "parent": np.concatenate([sub["parent"], alone]),
                "position": np.concatenate([sub["position"], s.position[alone]]),
                "area": np.concatenate([sub["area"], s.area[alone]]),
                "normal": np.concatenate([sub["gnormal"], s.normal[alone]])}

    def _fine_irradiance(self, e_t: np.ndarray, e_sub: np.ndarray | None) -> np.ndarray:
        """``E_t`` at :meth:`_fine_samples`, from :meth:`_transmitted_texels`' two results."""
        if e_sub is None:
            return e_t
        return np.concatenate([e_sub, e_t[self.irradiance_points()["sub"]["alone"]]])

    def _transmitted_at(self, points, normals, gnormals, emitters, gain=None) -> np.ndarray:
        """:meth:`transmitted_irradiance` at any points (N, 3), shading / triangle normals, and (angular) the
        points' :class:`~faceskin.model.angular.IncidenceGain`."""
        e_t = np.zeros((points.shape[0], 3))
        for sample in self._samples(emitters):
            _, dist, cos_i = self._light_terms(points, normals, gnormals, sample)
            t = fresnel_transmittance(cos_i, self.eta)[:, None]
            if gain is not None:
                t = t * gain(cos_i)
            e_t += t * self._irradiance(sample, dist, cos_i)
        if self.weighting_scale != 1.0:
            e_t *= self.weighting_scale
        return e_t

    # ........................................................ subsurface ...
    def subsurface_exitance(self, views: list[View], emitters, *, sample_irradiance=None) -> list[np.ndarray]:
        """``M = (1/pi) ∫ Rd E_t dA`` at every sample of each view, (N, 3) per view.

        ``sample_irradiance``: per view, ``E_t / pi`` at its samples if already at hand (the
        ``"texture"`` mode's sharp Gaussians need it; :meth:`_direct` gives it), else traced here.
        """
        mode = self.options.subsurface
        if mode in ("brdf", "none"):
            raise InputError("subsurface_exitance needs the 'hierarchical' or 'texture' mode")
        source = self._subsurface_source(emitters)
        if mode == "hierarchical":
            kw = {} if self.options.eps is None else {"eps": self.options.eps}
            tree, grid = source
            return [integrate(tree, v.position, constants=v.constants, sub_texels=grid, query_normals=v.gnormal,
                              query_uv=None if grid is None else v.uv,
                              query_irradiance=self._sample_irradiance(v, emitters) if self.options.near_core else None,
                              **kw) for v in views]
        m_tex, e_fine = source
        irr = sample_irradiance or [None] * len(views)
        out = []
        for v, e in zip(views, irr):
            m = sample_bilinear(m_tex, v.uv)
            if self._tex_state_gather is not None:  # E_t at the samples, the gathered Gaussians' core
                e_t = e * np.pi if e is not None else self._sample_irradiance(v, emitters)
                m += self._sharp_exitance(v, emitters, e_t / np.pi) + self._gathered_exitance(v, e_fine, e_t)
            else:
                m += self._sharp_exitance(v, emitters, e)
            out.append(m)
        return out

    def _gathered_exitance(self, view: View, e_fine: np.ndarray, e_t: np.ndarray) -> np.ndarray:
        """The "texture" mode's Gaussians narrower than ``gather_sigma_texels`` texels at the view's samples
        (:mod:`faceskin.render.sample_gather`), (N, 3); ``e_t``: ``E_t`` at the samples."""
        g = self._tex_state_gather
        k = g["gather"].variances_mm2.size
        weights = sample_bilinear(g["weights"], view.uv).reshape(view.n, 3, k)
        return g["gather"](e_fine, view.uv, view.position, e_t, weights) / np.pi

    def _subsurface_source(self, emitters):
        """The view-independent part of the subsurface term under ``emitters``: the surfel tree with its
        ``E_t`` (hierarchical) or the gutter-filled ``M_tex`` (texture).

        Kept for the same light samples (the same objects) while :meth:`render` runs, so that its
        adaptive pass looks up the first pass's instead of tracing and blurring the irradiance again.
        """
        key = tuple(id(em) for em in emitters)
        memo = self._source_memo
        if memo and memo[0] == key:
            return memo[2]
        e_t, e_sub = self._transmitted_texels(emitters)
        irr = self.irradiance_points()
        if self.options.subsurface == "hierarchical":
            grid = self._sub_texel_grid()
            if grid is not None:
                grid = grid.with_irradiance(self._fine_irradiance(e_t, e_sub))
            source = (build_tree(irr["surfels"].position, irr["area"], e_t, normals=irr["surfels"].normal), grid)
        else:
            m_tex = self._texture_diffusion(e_t)  # builds the texture state on a fresh renderer
            e_fine = None
            if self._tex_state_gather is not None:  # the gathered Gaussians' sub-texel irradiance
                g = self._tex_state_gather
                e_fine = np.zeros(g["gather"].shape + (3,))
                e_fine[g["rows"], g["cols"]] = self._fine_irradiance(e_t, e_sub)
            source = (self._tex_state.gutter_filled(m_tex), e_fine)  # gutter filled: no dark seams in the lookup
        if memo is not None:  # inside render(): the emitters are held, so their ids stay theirs
            self._source_memo = (key, list(emitters), source)
        return source

    def _sample_irradiance(self, view: View, emitters) -> np.ndarray:
        """``E_t`` at the view's own samples (N, 3), their own shadow rays, with the surfels' weighting."""
        gain = (self._kept_gain(view.extra, ("gain", self.profile, self.eta), alpha=self.view_alpha(view))
                if self.weighting == "angular" else None)
        return self._transmitted_at(view.position, view.normal, view.gnormal, emitters, gain)

    def _sharp_exitance(self, view: View, emitters, irradiance=None) -> np.ndarray:
        """The "texture" mode's Gaussians narrower than the irradiance texels, at the view's own samples (N, 3).

        ``(1/pi) sum_{k sharp} w_k(xo) E_t(xo)``: a Gaussian with ``sigma < SHARP_SIGMA_TEXELS`` texels is
        no blur on the irradiance texture, only its sampling -- a shadow edge drawn in texel steps.
        At the camera sample (its own shadow rays) the same term follows the edge at pixel resolution.
        """
        self._texture_state()
        sharp = self._tex_state_sharp
        if sharp is None:
            return np.zeros((view.n, 3))
        if irradiance is not None:  # E_t / pi at the samples, from _direct's shadow rays
            return sample_bilinear(sharp, view.uv) * irradiance
        return sample_bilinear(sharp, view.uv) * (self._sample_irradiance(view, emitters) / np.pi)

    def _texture_diffusion(self, e_t: np.ndarray) -> np.ndarray:
        """d'Eon & Luebke texture-space diffusion of ``E_t`` over the chart: ``M`` per texel."""
        irr = self.irradiance_points()
        size = irr["size"]
        rows, cols = irr["texels"][:, 0], irr["texels"][:, 1]
        e_tex = np.zeros((size, size, 3))
        e_tex[rows, cols] = e_t
        return self._texture_state()(e_tex)

    def _texture_state(self) -> TextureDiffusion:
        """The "texture" mode's diffusion, prepared once for all lights (and its sharp weights)."""
        irr = self.irradiance_points()
        size = irr["size"]
        rows, cols = irr["texels"][:, 0], irr["texels"][:, 1]
        if self._tex_state is None:
            stretch, covered = stretch_map(self.model.mesh, size)
            uv = irr["surfels"].uv
            rd = np.full((size, size, 3), 0.5)
            tr = np.ones((size, size, 3))
            rd[rows, cols] = np.clip(sample_bilinear(self.model.albedo, uv), 1e-3, 0.99)
            tr[rows, cols] = np.maximum(sample_bilinear(self.model.translucency, uv), 1e-2)
            coverage = np.zeros((size, size))
            coverage[rows, cols] = 1.0
            table = default_sog_table(self.eta, self.profile)
            weights = sog_weights(rd, tr, table=table)  # per texel, computed once for all lights
            # Gaussians narrower than SHARP_SIGMA_TEXELS texels (along the texel's longer side) are evaluated
            # at the camera samples (_sharp_exitance), not on the texture
            f = irr["supersampling"]
            gathering = self.options.sharp_sigma_texels > 0 and self.options.gather_sigma_texels > 0
            side = stretch.max(axis=2)[..., None]
            sigma_t = np.sqrt(table.variances_mm2)[None, None, :] / np.where(side > 0, side, np.inf)  # texels
            # with the gather, only those far inside its core are deltas (GATHER_DELTA_SPACINGS sub-texel spacings)
            sharp = sigma_t < (GATHER_DELTA_SPACINGS / f if gathering else self.options.sharp_sigma_texels)
            sharp &= coverage[..., None] > 0
            gather = None
            if gathering:  # narrower than gather_sigma_texels: gathered at the samples (_gathered_exitance)
                gather = (sigma_t < self.options.gather_sigma_texels) & ~sharp & (coverage[..., None] > 0)
                used = np.flatnonzero(gather.any(axis=(0, 1)))
                gather = gather[..., used] if used.size else None
            if gather is not None:
                gather_weights = np.where(gather[:, :, None, :], weights[..., used], 0.0)  # (size, size, 3, K_g)
                weights[..., used] = np.where(gather[:, :, None, :], 0.0, weights[..., used])
            if sharp.any():  # in place: no (size, size, 3, K) temporaries (1 GB each at 2048^2)
                self._tex_state_sharp = np.einsum("ijck,ijk->ijc", weights, sharp.astype(weights.dtype))
                weights[np.broadcast_to(sharp[:, :, None, :], weights.shape)] = 0.0
            else:
                self._tex_state_sharp = None
            # checks, kernel widths and recurrence constants prepared once for all lights
            # the variance the grid adds (the area mean's box, the lookup's tent), left out of the blurs when the
            # Gaussians narrower than it go to the samples; without them (0): the plain scheme
            grid_var = (f * f - 1) / (12.0 * f * f) + 1.0 / 6.0 if self.options.sharp_sigma_texels > 0 else 0.0
            self._tex_state = TextureDiffusion(weights, stretch, coverage,
                                               variances_mm2=table.variances_mm2,
                                               coarse_sigma_texels=self.options.diffusion_coarse_sigma,
                                               grid_variance_texels2=grid_var)
            if self._tex_state_sharp is not None:
                self._tex_state_sharp = self._tex_state.gutter_filled(self._tex_state_sharp)
            self._tex_state_gather = None
            if gather is not None:  # the widest Gaussian gathered at each texel sets its window
                sig = np.where(gather, np.sqrt(table.variances_mm2[used])[None, None, :], 0.0).max(axis=2)
                self._tex_state_gather = self._gather_state(gather_weights, table.variances_mm2[used], stretch, sig)
        return self._tex_state

    def _gather_state(self, weights: np.ndarray, variances: np.ndarray, stretch: np.ndarray, sigma: np.ndarray) -> dict:
        """The gathered Gaussians' weights (gutter filled, ``(size, size, 3 K)``) and the sub-texel grid they gather
        on (:class:`~faceskin.render.sample_gather.SampleGather`; the texels themselves without sub-texels)."""
        irr = self.irradiance_points()
        f, fine = irr["supersampling"], self._fine_samples()
        texels, position, area = fine["texels"], fine["position"], fine["area"]
        n = f * irr["size"]
        pos, ar = np.zeros((n, n, 3)), np.zeros((n, n))
        rows, cols = texels[:, 0], texels[:, 1]
        pos[rows, cols] = position
        ar[rows, cols] = area
        st = self._tex_state.gutter_filled(stretch)  # mm per texel, filled where no chart is
        st = np.repeat(np.repeat(np.maximum(st, 1e-6), f, axis=0), f, axis=1) / f
        sig = np.repeat(np.repeat(self._tex_state.gutter_filled(sigma), f, axis=0), f, axis=1)
        gather = SampleGather(pos, ar, st, variances, float(np.sqrt(np.median(area))), sig)
        return {"weights": self._tex_state.gutter_filled(weights.reshape(weights.shape[0], weights.shape[1], -1)),
                "gather": gather, "rows": rows, "cols": cols}
