"""Contact sheet of a BRDF basis: every BRDF on a lit sphere (cf. Weyrich et al. 2006, Figure 14).

Each BRDF is rendered on a unit sphere seen orthographically along ``-z``
(viewer at ``+z``, image ``x`` right, ``y`` up), lit by a distant point light
from two directions side by side (default: one frontal from the upper left,
one grazing from behind on the right). Pixel radiance is
``L = fs(wi, wo) cos(theta_i)`` (unit irradiance at normal incidence), the
BRDF looked up in the tables with the sphere's normal as the local frame.
Display: ``(L / L_ref)^(1/3)`` clipped to [0, 1], ``L_ref`` the 99.9th
percentile of the BRDF's two images (cube root as in the paper's fit space, so
that highlights do not swamp the lobe shapes), each BRDF scaled on its own.
"""

from __future__ import annotations

import math
import os

import numpy as np

from faceskin.errors import InputError
from faceskin.io.atomic import atomic_file
from faceskin.model.brdf import BRDFBasis
from faceskin.model.skin import to_local, local_frame

__all__ = ["DEFAULT_LIGHT_DIRS", "plot_basis_sheet", "render_spheres"]

#: (frontal-ish from the upper left, grazing from behind on the right), world frame, towards the light.
DEFAULT_LIGHT_DIRS = ((-0.35, 0.40, 0.85), (0.90, 0.25, -0.35))


def _unit_lights(light_dirs) -> np.ndarray:
    lights = np.asarray(light_dirs, dtype=np.float64)
    if lights.ndim != 2 or lights.shape[1] != 3 or lights.shape[0] < 1:
        raise InputError(f"light_dirs must be a sequence of 3-vectors, got shape {lights.shape}")
    norm = np.linalg.norm(lights, axis=1, keepdims=True)
    if not np.isfinite(lights).all() or (norm < 1e-12).any():
        raise InputError("light_dirs must be finite, non-zero vectors")
    return lights / norm


def render_spheres(basis: BRDFBasis, *, light_dirs=DEFAULT_LIGHT_DIRS, size: int = 96,
                   interpolation: str = "trilinear") -> np.ndarray:
    """Radiance images of every basis BRDF on a sphere under each light.

    Parameters
    ----------
    basis : BRDFBasis
    light_dirs : (L, 3) array_like, keyword-only
        Directions towards the (distant) light, world frame (viewer at +z).
    size : int, keyword-only
        Image side, pixels.
    interpolation : "nearest" or "trilinear", keyword-only

    Returns
    -------
    (K, L, size, size) float32 ndarray
        ``fs cos(theta_i)``, 0 outside the sphere and where the light is
        below the local horizon. Row 0 is the top of the image.
    """
    if not isinstance(basis, BRDFBasis):
        raise InputError(f"render_spheres needs a BRDFBasis, got {type(basis).__name__}")
    size = int(size)
    if size < 8:
        raise InputError(f"size must be >= 8 pixels, got {size}")
    lights = _unit_lights(light_dirs)
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    x, y = np.meshgrid(c, -c)  # y up: row 0 at the top
    r2 = x * x + y * y
    inside = r2 < 1.0
    n = np.stack([x[inside], y[inside], np.sqrt(1.0 - r2[inside])], axis=1)
    t, s, n = local_frame(n)
    wo = to_local(np.broadcast_to([0.0, 0.0, 1.0], n.shape), t, s, n)
    out = np.zeros((basis.n_basis, lights.shape[0], size, size), dtype=np.float32)
    for li, light in enumerate(lights):
        wi = to_local(np.broadcast_to(light, n.shape), t, s, n)
        lit = wi[:, 2] > 0.0
        vals = basis.gather(wi[lit], wo[lit], interpolation=interpolation).astype(np.float64)
        if basis.space == "cube-root":
            vals = vals ** 3
        radiance = vals * wi[lit, 2:3]
        img = np.zeros((int(inside.sum()), basis.n_basis))
        img[lit] = radiance
        for k in range(basis.n_basis):
            plane = np.zeros((size, size))
            plane[inside] = img[:, k]
            out[k, li] = plane
    return out


def plot_basis_sheet(basis: BRDFBasis, out_png, *, light_dirs=DEFAULT_LIGHT_DIRS, size: int = 96,
                     columns: int = 6, interpolation: str = "trilinear", title: str | None = None) -> None:
    """Write a labelled contact sheet PNG of every basis BRDF on a lit sphere.

    Parameters
    ----------
    basis : BRDFBasis
    out_png : str or os.PathLike
        Output file (written atomically).
    light_dirs : (L, 3) array_like, keyword-only
        Light directions, one image per direction side by side (module docstring).
    size : int, keyword-only
        Sphere image side, pixels.
    columns : int, keyword-only
        BRDFs per row of the sheet.
    interpolation : "nearest" or "trilinear", keyword-only
    title : str, optional, keyword-only

    Notes
    -----
    Display mapping in the module docstring; a pixel is black outside the
    sphere and where the light is below the horizon.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    columns = int(columns)
    if columns < 1:
        raise InputError(f"columns must be >= 1, got {columns}")
    images = render_spheres(basis, light_dirs=light_dirs, size=size, interpolation=interpolation)
    n_basis, n_lights = images.shape[:2]
    rows = math.ceil(n_basis / columns)
    gap = max(2, size // 24)
    pair_w = n_lights * size + (n_lights - 1) * gap
    label_h = 16
    dpi = 100
    cell_w, cell_h = pair_w + 3 * gap, size + label_h + gap
    head = 28
    fig_w, fig_h = columns * cell_w, rows * cell_h + head
    fig = plt.figure(figsize=(fig_w / dpi, fig_h / dpi), dpi=dpi, facecolor="white")
    for k in range(n_basis):
        lit = images[k]
        ref = float(np.percentile(lit[lit > 0], 99.9)) if (lit > 0).any() else 1.0
        disp = np.cbrt(np.clip(lit / ref, 0.0, 1.0))
        pair = np.ones((size, pair_w))
        for li in range(n_lights):
            x0 = li * (size + gap)
            pair[:, x0:x0 + size] = disp[li]
        row, col = divmod(k, columns)
        left = (col * cell_w + 1.5 * gap) / fig_w
        bottom = 1.0 - (head + row * cell_h + label_h + size) / fig_h
        ax = fig.add_axes((left, bottom, pair_w / fig_w, size / fig_h))
        ax.imshow(pair, cmap="gray", vmin=0.0, vmax=1.0, interpolation="nearest")
        ax.set_axis_off()
        ax.set_title(f"{k}: {basis.names[k]}", fontsize=7, pad=2)
    lights = _unit_lights(light_dirs)
    text = title or f"{n_basis} basis BRDFs ({basis.space} tables), lights " + ", ".join(
        "(" + ", ".join(f"{v:+.2f}" for v in light) + ")" for light in lights)
    fig.text(0.5, 1.0 - 6 / fig_h, text + "; display (fs cos / L_ref)^(1/3)", ha="center", va="top", fontsize=9)
    with atomic_file(out_png) as tmp:
        fig.savefig(os.fspath(tmp), format="png", dpi=dpi, facecolor="white")
    plt.close(fig)
