"""Recovery figures of a fitted model: held-out relighting and errors against a virtual capture's ground truth.

An experiment over the whole chain, not part of the fit: it renders, and it
reads ``ground_truth/``, which ``fit`` never does.

Protocol (:func:`holdout_split`): every ``light_stride``-th light starting at
``light_offset`` and one camera (by default the middle index, next to the
front of the dome) are removed from the capture before the fit. The model is
then rendered under

* held-out lights seen from training cameras, and
* the held-out camera (under training and held-out lights),

and compared with the photographs on *skin pixels*: pixels fully covered by
the face, unsaturated, lit (non-zero render).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from faceskin.errors import InputError
from faceskin.geometry.surfels import surfels_from_texture
from faceskin.model.texture import sample_bilinear
from faceskin.render.renderer import Renderer, RenderOptions

__all__ = ["HoldOut", "compared_rows", "gap_by_component", "holdout_split", "map_quilting", "recovery",
           "recovery_rows", "relighting_error", "render_texel_grid", "texel_grid"]


TEXEL_GRID_LIGHT = "250,200,650"
"""The light of :func:`recovery`'s texel-grid render (the demo's key light)."""


@dataclass(frozen=True)
class HoldOut:
    """Which cameras and lights a fit may use, and the pairs that test it."""

    train_cameras: tuple
    train_lights: tuple
    lights: tuple          # held-out lights
    camera: int            # held-out camera
    light_pairs: tuple     # (camera, light): training cameras under held-out lights
    camera_pairs: tuple    # (held-out camera, light)


def holdout_split(rig, *, light_stride: int = 15, light_offset: int = 7, camera: int | None = None,
                  n_eval_cameras: int = 3, n_eval_lights: int = 5) -> HoldOut:
    """The held-out lights and camera of a rig (module docstring), and the pairs to evaluate.

    Parameters
    ----------
    rig : Rig
    light_stride, light_offset : int, keyword-only
        Lights ``light_offset, light_offset + light_stride, ...`` are held out
        (10 of the dome's 150 by default).
    camera : int, optional, keyword-only
        The held-out camera (default ``n_cameras // 2``).
    n_eval_cameras, n_eval_lights : int, keyword-only
        Training cameras (spread over the rig) rendered under the held-out
        lights, and lights (spread over all) rendered from the held-out camera.
    """
    n_c, n_l = len(rig.cameras), len(rig.lights)
    if n_c < 2 or n_l < 2:
        raise InputError(f"a held-out split needs >= 2 cameras and lights, the rig has {n_c} and {n_l}")
    stride = max(1, int(light_stride))
    lights = tuple(range(int(light_offset) % stride if n_l > light_offset else 0, n_l, stride))
    if len(lights) >= n_l:
        raise InputError(f"light_stride {light_stride} holds out every light")
    cam = n_c // 2 if camera is None else int(camera)
    if not 0 <= cam < n_c:
        raise InputError(f"camera {cam} is not in the rig (0..{n_c - 1})")
    train_c = tuple(c for c in range(n_c) if c != cam)
    train_l = tuple(l for l in range(n_l) if l not in lights)
    eval_c = [train_c[int(i)] for i in np.linspace(0, len(train_c) - 1, min(n_eval_cameras, len(train_c)))]
    eval_l = [lights[int(i)] for i in np.linspace(0, len(lights) - 1, min(n_eval_lights, len(lights)))]
    spread = [int(i) for i in np.linspace(0, n_l - 1, min(n_eval_lights, n_l))]
    light_pairs = tuple((c, l) for c in dict.fromkeys(eval_c) for l in dict.fromkeys(eval_l))
    camera_pairs = tuple((cam, l) for l in dict.fromkeys(spread))
    return HoldOut(train_c, train_l, lights, cam, light_pairs, camera_pairs)


def relighting_error(model, capture, pairs, *, subsurface: str = "texture") -> dict:
    """Relative RMSE of renders of ``model`` against the photographs ``capture.images[(cam, light)]``.

    Only fully covered, unsaturated, lit face pixels count ("skin pixels").
    Returns ``{"per_pair": [...], "rmse_rel": float}`` (the pooled figure).

    The pairs of one light are shaded together (:meth:`Renderer.shade_views`: the light's subsurface
    source made once for all its cameras); each image equals its own ``shade``'s, and the sums run in
    the order of ``pairs``.
    """

    ren = Renderer(model, RenderOptions(subsurface=subsurface))
    sat = capture.rig.full_well if np.isfinite(capture.rig.full_well) else np.inf
    views, by_light, sums = {}, {}, {}
    for cam, light in pairs:
        if cam not in views:
            views[cam] = ren.view(capture.rig.cameras[cam])
        by_light.setdefault(light, []).append(cam)
    for light, cams in by_light.items():
        cams = list(dict.fromkeys(cams))
        for cam, res in zip(cams, ren.shade_views([views[c] for c in cams], [capture.rig.lights[light]])):
            photo = np.asarray(capture.images[(cam, light)], dtype=np.float64)
            skin = (res.coverage >= 1.0) & (photo.max(axis=2) < 0.999 * sat) & (res.radiance.max(axis=2) > 0)
            d = res.radiance[skin].astype(np.float64) - photo[skin]
            sums[(cam, light)] = (float(np.sum(d ** 2)), float(np.sum(photo[skin] ** 2)), int(skin.sum()))
    num = den = 0.0
    per = []
    for cam, light in pairs:
        n_, d_, pixels = sums[(cam, light)]
        per.append({"camera": cam, "light": light, "rmse_rel": np.sqrt(n_ / d_) if d_ > 0 else float("nan"),
                    "pixels": pixels})
        num += n_
        den += d_
    return {"per_pair": per, "rmse_rel": float(np.sqrt(num / den)) if den > 0 else float("nan")}


def _texel_values(model, texels: np.ndarray, size: int, name: str) -> np.ndarray:
    """A model map at the fit's texels (resampled at the texel centres when the resolutions differ)."""

    tex = getattr(model, name)
    if tex.shape[0] == size and tex.shape[1] == size:
        return tex[texels[:, 0], texels[:, 1]].astype(np.float64)
    uv = np.stack([(texels[:, 1] + 0.5) / size, (texels[:, 0] + 0.5) / size], axis=1)
    return np.asarray(sample_bilinear(tex, uv), dtype=np.float64)


def recovery(result, capture, ground_truth, holdout: HoldOut | None = None, *, min_cameras: int = 3,
             relight: bool = True, model=None, truth_relight: dict | None = None) -> dict:
    """The recovery figures of a fit against the capture's ground truth (issue 4's table).

    Parameters
    ----------
    result : FitResult
        Of :func:`faceskin.fit.pipeline.fit_capture` with texture surfels.
    capture : CaptureBundle
        The *whole* capture (the held-out photographs are read from it).
    ground_truth : SkinModel
        The model that made the capture.
    holdout : HoldOut, optional
        The split the fit used; None skips the relighting figures.
    min_cameras : int, keyword-only
        Normals are scored on texels whose estimate kept >= this many cameras.
    relight : bool, keyword-only
        Render the held-out pairs (the slow part).
    model : SkinModel, optional, keyword-only
        One of ``result.models_by_subsurface`` instead of ``result.model``
        (its sensor fits are ``result.sites_by_subsurface[model.subsurface]``).
    truth_relight : dict, optional, keyword-only
        ``relight_lights_truth`` and ``relight_camera_truth`` of an earlier :func:`recovery` of the same
        capture, ground truth and ``holdout`` (another model of the same fit): taken, not rendered again.

    Returns
    -------
    dict with ``normal_median_deg``, ``normal_p95_deg``, ``normal_texels``,
    ``albedo_median_rel`` (3,), ``sigma_tr_rel`` {site: (3,)},
    ``residual_full``, ``residual_nmf``, and with ``holdout``:
    ``relight_lights``, ``relight_camera``, ``relight_lights_full``,
    ``relight_camera_full`` (a fit with a full-basis model only), ``relight_lights_truth``, ``relight_camera_truth``;
    ``quilting_albedo``, ``quilting_coeffs``: (fit, ground truth) :func:`map_quilting` at the fit's good texels
    (the coefficient maps summed over the basis: the two bases differ); with ``relight`` also ``texel_grid``:
    :func:`render_texel_grid`'s ratio for a ``"brdf"`` render of the fitted model at 4 pixels per texel.
    """

    if result.texels is None:
        raise InputError("recovery needs a fit on texture surfels (FitResult.texels is None)")
    model = result.model if model is None else model
    sites = result.sites_by_subsurface.get(model.subsurface, result.sites) if model is not result.model else result.sites
    size = model.albedo.shape[0]
    tx = result.texels
    good = result.good if result.good is not None else np.ones(tx.shape[0], bool)
    seen = good & (result.n_cameras >= min_cameras)
    n_fit = _texel_values(model, tx, size, "normal")[seen]
    n_gt = _texel_values(ground_truth, tx, size, "normal")[seen]
    n_fit /= np.linalg.norm(n_fit, axis=1, keepdims=True)
    n_gt /= np.linalg.norm(n_gt, axis=1, keepdims=True)
    ang = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", n_fit, n_gt), -1.0, 1.0)))
    a_fit = _texel_values(model, tx, size, "albedo")[good]
    a_gt = _texel_values(ground_truth, tx, size, "albedo")[good]
    out = {"normal_median_deg": float(np.median(ang)), "normal_p95_deg": float(np.percentile(ang, 95)),
           "normal_texels": int(seen.sum()),
           "albedo_median_rel": np.median(np.abs(a_fit - a_gt) / a_gt, axis=0),
           "albedo_texels": int(good.sum()),
           "residual_full": result.residual_full, "residual_nmf": result.residual_nmf,
           "k": int(model.basis.n_basis)}
    skin = tx[good]
    out["quilting_albedo"] = (map_quilting(model.albedo, skin, size), map_quilting(ground_truth.albedo, skin, size))
    out["quilting_coeffs"] = (map_quilting(model.coeffs.sum(axis=2), skin, size),
                              map_quilting(ground_truth.coeffs.sum(axis=2), skin, size))
    if relight:
        from faceskin.render.cameras import default_camera, light_from_text

        cam = default_camera(model, min(4 * size, 2048))
        out["texel_grid"] = render_texel_grid(model, cam, [light_from_text(TEXEL_GRID_LIGHT)])["ratio"]
    gs, gtx = surfels_from_texture(ground_truth.mesh, ground_truth.translucency.shape[0])
    gt_tr = ground_truth.translucency[gtx[:, 0], gtx[:, 1]].astype(np.float64)
    out["sigma_tr_rel"] = {}
    for site in sites:
        j = int(np.argmin(np.linalg.norm(gs.position - site.position, axis=1)))
        out["sigma_tr_rel"][site.location] = np.abs(site.sigma_tr * gt_tr[j] - 1.0)
    if holdout is not None and relight:
        for key, pairs in (("lights", holdout.light_pairs), ("camera", holdout.camera_pairs)):
            out[f"relight_{key}"] = relighting_error(model, capture, pairs)["rmse_rel"]
            if result.full_model is not None and model is result.model:  # a fit with FitOptions.full_basis="everywhere"
                out[f"relight_{key}_full"] = relighting_error(result.full_model, capture, pairs)["rmse_rel"]
            name = f"relight_{key}_truth"
            out[name] = (truth_relight[name] if truth_relight and name in truth_relight else
                         relighting_error(ground_truth, capture, pairs)["rmse_rel"])
    return out


def compared_rows(recs: dict) -> list[tuple[str, str, str]]:
    """:func:`recovery_rows` of several models, one row each per quantity: ``{label: recovery dict}``.

    The rows of a quantity follow each other, each labelled ``quantity -- label``;
    a quantity that is the same for all (the normals, the surface fit) or that
    only one model has (the ground truth's relighting) stands once.
    """
    per = {label: recovery_rows(rec) for label, rec in recs.items()}
    first = next(iter(per.values()))
    out = []
    for i, (quantity, _, target) in enumerate(first):
        values = {label: rows[i][1] for label, rows in per.items() if i < len(rows) and rows[i][0] == quantity}
        if "ground truth itself" in quantity or len(set(values.values())) == 1 and len(values) == len(per):
            out.append((quantity, first[i][1], target))
            continue
        out += [(f"{quantity} -- {label}", v, target) for label, v in values.items()]
    return out


def recovery_rows(rec: dict) -> list[tuple[str, str, str]]:
    """(quantity, measured, target) rows of :func:`recovery`'s figures, for reports."""
    def pct(v):
        return " / ".join(f"{100 * float(x):.2f} %" for x in np.atleast_1d(v))

    rows = [("normal angular error, median (texels seen by >= 3 cameras)", f"{rec['normal_median_deg']:.2f}°",
             "<= 2°"),
            ("normal angular error, 95th percentile", f"{rec['normal_p95_deg']:.2f}°", "<= 6°"),
            ("albedo Rd median relative error (R / G / B)", pct(rec["albedo_median_rel"]), "<= 3 %")]
    for loc, v in rec["sigma_tr_rel"].items():
        rows.append((f"sigma_tr at the {loc} sensor site (R / G / B)", pct(v), "within 5 %"))
    if "relight_lights" in rec:
        k = rec.get("k", 4)
        rows += [(f"relighting, held-out lights ({k}-basis NMF model)", pct(rec["relight_lights"]), "<= 5 %"),
                 (f"relighting, held-out camera ({k}-basis NMF model)", pct(rec["relight_camera"]), "<= 5 %")]
        if "relight_lights_full" in rec:
            rows.append(("relighting, held-out lights / camera (full-basis model)",
                         f"{pct(rec['relight_lights_full'])} / {pct(rec['relight_camera_full'])}", ""))
        rows.append(("relighting, ground truth itself (sensor noise floor)",
                     f"{pct(rec['relight_lights_truth'])} / {pct(rec['relight_camera_truth'])}", ""))
    if "quilting_albedo" in rec:
        for name, key in (("albedo Rd", "quilting_albedo"), ("coefficient maps (sum)", "quilting_coeffs")):
            fit, gt = rec[key]
            rows.append((f"{name} texel-to-texel variation, fit / ground truth (RMS neighbour difference, rel.)",
                         f"{100 * fit:.2f} % / {100 * gt:.2f} %", "fit <= truth + imager noise"))
    if "texel_grid" in rec:
        rows.append(("texel grid of a render at 4 px per texel (texel-frequency / neighbourhood amplitude)",
                     f"{rec['texel_grid']:.2f}", "<= 1.5"))
    ratio = rec["residual_nmf"] / rec["residual_full"]
    rows.append(("NMF fit residual / full-basis fit residual (median relative, NMF sample)",
                 f"{rec['residual_nmf']:.4f} / {rec['residual_full']:.4f} = {ratio:.3f}", "<= 1.10"))
    return rows


GRID_FLOOR = 1e-3
"""The smallest control amplitude :func:`texel_grid` divides by: a modulation of 0.1 % of the luminance, a
fifth of the smallest contrast the eye sees (Weber fraction ~0.5-1 %). Where the image's texture is at
its noise floor both amplitudes fall to ~0 after the floor is subtracted, and their ratio would be the
ratio of two noise estimates (the head scan's smooth fitted maps: 0.0006 over 0.0000, "inf")."""


def texel_grid(radiance: np.ndarray, uv: np.ndarray, mask: np.ndarray, size: int, *, bins: int = 4,
               control: float = 1.37) -> dict:
    """How strongly a render shows the texel grid of ``size`` x ``size`` maps (issue 17, "filtered maps").

    The image's luminance (channel sum) is high-passed, ``h = Y / box(Y) - 1`` with a box of about two
    texels (in pixels, from the uv footprint), and ``h`` is averaged per texel *phase*
    ``(frac(u size - 1/2), frac(v size - 1/2))`` in ``bins x bins`` bins: a pattern locked to the
    texel grid (a seam between texels, the kinks of bilinear interpolation, nearest lookups) survives
    the averaging, anything else (skin detail, noise, shading) averages out. The same is done at a
    grid ``control`` times finer that the maps do not have (the neighbourhood of the texel frequency).

    Parameters
    ----------
    radiance : (H, W, 3) ndarray
    uv : (H, W, 2) ndarray
        The map coordinate seen in each pixel (NaN where none).
    mask : (H, W) bool ndarray
        Pixels to use (skin, fully covered).
    size : int
        The maps' resolution.

    Returns
    -------
    dict with ``amplitude`` (RMS over the bins of the per-phase mean of ``h``, relative), ``control``
    (the same at the control grid) and ``ratio = amplitude / max(control, GRID_FLOOR)`` (~1 or less: no
    texel grid).
    """
    from scipy import ndimage

    y = np.asarray(radiance, np.float64).sum(axis=2)
    uv = np.asarray(uv, np.float64)
    m = np.asarray(mask, bool) & np.isfinite(uv).all(axis=2) & (y > 0)
    if m.sum() < 100 * bins * bins:
        raise InputError(f"texel_grid needs >= {100 * bins * bins} pixels, got {int(m.sum())}")
    du = np.abs(np.diff(uv[..., 0], axis=1))
    dv = np.abs(np.diff(uv[..., 1], axis=0))
    texel_px = 1.0 / (size * max(float(np.nanmedian(du[m[:, 1:] & m[:, :-1]])),
                                 float(np.nanmedian(dv[m[1:] & m[:-1]])), 1e-12))
    k = int(max(3, 2 * round(texel_px) + 1))
    mf = m.astype(np.float64)
    num = ndimage.uniform_filter(np.where(m, y, 0.0), k)
    den = ndimage.uniform_filter(mf, k)
    full = m & (den > 0.999)  # the box lies on skin
    h = y[full] / (num[full] / den[full]) - 1.0

    def amp(freq):
        fu = np.mod(uv[..., 0][full] * freq - 0.5, 1.0)
        fv = np.mod(uv[..., 1][full] * freq - 0.5, 1.0)
        b = (np.minimum((fu * bins).astype(int), bins - 1) * bins + np.minimum((fv * bins).astype(int), bins - 1))
        cnt = np.bincount(b, minlength=bins * bins)
        mean = np.bincount(b, weights=h, minlength=bins * bins) / np.maximum(cnt, 1)
        # minus the noise floor of the bin means (their variance if h had no phase dependence)
        floor = float(np.var(h)) * np.mean(1.0 / np.maximum(cnt, 1))
        return float(np.sqrt(max(np.mean(mean ** 2) - floor, 0.0)))

    a, c = amp(float(size)), amp(float(size) * control)
    return {"amplitude": a, "control": c, "ratio": a / max(c, GRID_FLOOR), "texel_px": texel_px}


def render_texel_grid(model, camera, lights, *, options: RenderOptions | None = None) -> dict:
    """:func:`texel_grid` of a render of ``model`` (its map size; spp 1 view for the uvs, fully covered pixels)."""
    options = options or RenderOptions(subsurface="brdf")
    ren = Renderer(model, replace(options, spp=1, adaptive_spp=None))
    view = ren.view(camera)
    res = ren.shade(view, lights)
    h, w = camera.height, camera.width
    uv = np.full((h * w, 2), np.nan)
    uv[view.pixel] = view.uv
    return texel_grid(res.radiance, uv.reshape(h, w, 2), res.coverage >= 1.0, int(model.albedo.shape[0]))


def map_quilting(tex: np.ndarray, texels: np.ndarray, size: int) -> float:
    """Texel-to-texel variation of a map over skin texels: RMS of neighbour differences over RMS of the values.

    ``texels`` (N, 2) (row, col) of the skin texels of a ``size`` map; a difference counts where both
    texels of a horizontal or vertical pair are skin texels. Compare a fitted map's figure with the
    ground truth's at the same texels: the excess is texel-to-texel noise ("quilting").
    """
    t = np.asarray(_resampled(np.asarray(tex), size), np.float64)
    if t.ndim == 2:
        t = t[..., None]
    skin = np.zeros((size, size), bool)
    skin[texels[:, 0], texels[:, 1]] = True
    diffs = []
    for a, b, s in ((t[:, 1:], t[:, :-1], skin[:, 1:] & skin[:, :-1]), (t[1:], t[:-1], skin[1:] & skin[:-1])):
        diffs.append((a - b)[s])
    d = np.concatenate(diffs)
    ref = t[skin]
    return float(np.sqrt(np.mean(d ** 2)) / np.sqrt(np.mean(ref ** 2)))


def _resampled(tex: np.ndarray, size: int) -> np.ndarray:
    """A map at ``size`` x ``size`` (bilinear at the texel centres; itself when the size matches)."""
    if tex.shape[0] == size and tex.shape[1] == size:
        return tex
    c = (np.arange(size) + 0.5) / size
    uu, vv = np.meshgrid(c, c)
    uv = np.stack([uu.ravel(), vv.ravel()], axis=1)
    return np.asarray(sample_bilinear(tex, uv), dtype=tex.dtype).reshape(size, size, -1)


def gap_by_component(model, ground_truth, capture, pairs, *, subsurface: str = "texture") -> dict:
    """Where a fitted model's relighting error comes from: maps swapped between the fit and the ground truth.

    Each variant is rendered against the photographs of ``pairs`` (as
    :func:`relighting_error`): the fit; the fit with the true normal map; with
    the true albedo and translucency; with all three true (only its surface
    term fitted); the truth with the fit's surface term (its coefficients,
    basis and Fresnel factor); the truth with the fit's subsurface option and
    weighting (its maps kept); and the truth itself (the sensor's noise
    floor). Returns ``{label: rmse_rel}`` in that order.
    """
    size = model.albedo.shape[0]
    gt = {name: _resampled(getattr(ground_truth, name), size) for name in ("normal", "albedo", "translucency")}
    gt_size = ground_truth.albedo.shape[0]
    variants = {
        "fit": model,
        "fit, true normals": replace(model, normal=gt["normal"]),
        "fit, true albedo + translucency": replace(model, albedo=gt["albedo"], translucency=gt["translucency"]),
        "fit, true normals + albedo + translucency": replace(model, **gt),
        "truth, fitted surface term": replace(ground_truth, coeffs=_resampled(model.coeffs, gt_size),
                                              basis=model.basis, surface_fresnel=model.surface_fresnel),
        "truth, the fit's subsurface option": replace(ground_truth, subsurface=model.subsurface,
                                                      weighting=model.weighting),
        "truth itself (noise floor)": ground_truth,
    }
    return {label: relighting_error(m, capture, pairs, subsurface=subsurface)["rmse_rel"]
            for label, m in variants.items()}
