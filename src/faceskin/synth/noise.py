"""Stochastic surface detail: 3D value noise, Poisson points on a mesh, and area-conserving spot splats.

The ground-truth maps (:mod:`faceskin.synth.maps`) draw their detail on the
*surface*, not in texture space: smooth variation is fractal value noise of
the texels' 3D positions (:func:`value_noise`, lattice noise after Perlin
1985), and local features (pores, freckles, moles, follicles) are Poisson
points on the mesh's triangles (:func:`sample_surface`) splatted into the
maps as Gaussian spots of a physical size (:func:`splat_spots`). A seed thus
gives the same subject at every map size: only the sampling of the maps
changes.

References
----------
.. [1] K. Perlin, "An image synthesizer", SIGGRAPH 1985 (lattice noise).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from faceskin.errors import InputError
from faceskin.model.checks import nonnegative
from faceskin.model.mesh import TriMesh

__all__ = ["sample_surface", "splat_spots", "value_noise"]


@numba.njit(cache=True)
def _value_noise_kernel(p, freq, octaves, perm, vals, out):  # pragma: no cover - numba kernel
    """fBm of trilinear lattice value noise (Perlin 1985 lattice, smoothstep weights), octaves halve."""
    for n in range(p.shape[0]):
        total = 0.0
        amp = 1.0
        norm = 0.0
        f = freq
        for o in range(octaves):
            x = p[n, 0] * f + 17.31 * o
            y = p[n, 1] * f + 5.77 * o
            z = p[n, 2] * f + 11.13 * o
            ix = math.floor(x)
            iy = math.floor(y)
            iz = math.floor(z)
            fx = x - ix
            fy = y - iy
            fz = z - iz
            ux = fx * fx * (3.0 - 2.0 * fx)
            uy = fy * fy * (3.0 - 2.0 * fy)
            uz = fz * fz * (3.0 - 2.0 * fz)
            acc = 0.0
            for dx in range(2):
                wx = ux if dx else 1.0 - ux
                for dy in range(2):
                    wy = uy if dy else 1.0 - uy
                    for dz in range(2):
                        wz = uz if dz else 1.0 - uz
                        h = perm[(perm[(perm[(int(ix) + dx) & 255] + int(iy) + dy) & 255] + int(iz) + dz) & 255]
                        acc += wx * wy * wz * vals[h]
            total += amp * acc
            norm += amp
            amp *= 0.5
            f *= 2.0
        out[n] = total / norm


def value_noise(points, rng: np.random.Generator, *, scale_mm: float, octaves: int = 3) -> np.ndarray:
    """Smooth 3D fractal value noise at surface points, roughly in [-1, 1].

    Parameters
    ----------
    points : (N, 3) array_like, mm
    rng : numpy.random.Generator
        Draws the lattice (a permutation and 256 values): one call, one field.
    scale_mm : float
        Feature size of the first octave (lattice spacing, mm).
    octaves : int, optional
        Each octave halves the size and the amplitude.

    Returns
    -------
    (N,) float64 ndarray, zero-mean over the lattice values' distribution
    """
    p = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    if not (scale_mm > 0):
        raise InputError(f"scale_mm must be > 0, got {scale_mm!r}")
    perm = rng.permutation(256).astype(np.int64)
    vals = rng.uniform(-1.0, 1.0, size=256)
    out = np.empty(p.shape[0])
    _value_noise_kernel(p, 1.0 / float(scale_mm), int(octaves), perm, vals, out)
    return out


@numba.njit(cache=True)
def _splat_kernel(cx, cy, r_px, amp, cap, out):  # pragma: no cover - numba kernel
    """Add Gaussian spots ``exp(-(d/r)^2)`` of amplitude ``amp``, area-conserving.

    Each spot's profile over the texels is normalised to its analytic
    integral ``pi r^2`` (texel units), so spots smaller than a texel add
    their area fraction instead of vanishing or spiking (below 0.35 texel
    the area fraction is spread bilinearly over the four nearest texels);
    with ``cap`` the per-texel value of one spot is capped at ``amp`` (a coverage).
    """
    h, w = out.shape
    for s in range(cx.shape[0]):
        r = r_px[s]
        if r <= 0.0:
            continue
        if r < 0.35:  # much smaller than a texel: its area fraction, bilinearly onto the 4 nearest texels
            c0 = int(math.floor(cx[s]))
            r0 = int(math.floor(cy[s]))
            tx = cx[s] - c0
            ty = cy[s] - r0
            v = math.pi * r * r
            for di in range(2):
                for dj in range(2):
                    i = r0 + di
                    j = c0 + dj
                    if 0 <= i < h and 0 <= j < w:
                        wgt = (ty if di else 1.0 - ty) * (tx if dj else 1.0 - tx)
                        out[i, j] += amp[s] * v * wgt
            continue
        rad = int(math.ceil(3.0 * r)) + 1
        c0 = int(math.floor(cx[s]))
        r0 = int(math.floor(cy[s]))
        total = 0.0
        for i in range(r0 - rad, r0 + rad + 1):
            for j in range(c0 - rad, c0 + rad + 1):
                d2 = ((j - cx[s]) ** 2 + (i - cy[s]) ** 2) / (r * r)
                total += math.exp(-d2)
        if total <= 0.0:
            continue
        norm = math.pi * r * r / total
        for i in range(r0 - rad, r0 + rad + 1):
            if i < 0 or i >= h:
                continue
            for j in range(c0 - rad, c0 + rad + 1):
                if j < 0 or j >= w:
                    continue
                d2 = ((j - cx[s]) ** 2 + (i - cy[s]) ** 2) / (r * r)
                v = math.exp(-d2) * norm
                if cap and v > 1.0:
                    v = 1.0
                out[i, j] += amp[s] * v


def sample_surface(mesh: TriMesh, tri_density, rng: np.random.Generator, *,
                   expected: float | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Poisson sample of points on a uv-mapped mesh with density ``tri_density`` (per mm^2, per triangle).

    The number of points is Poisson with mean ``sum_f A_f rho_f`` (or
    ``expected``); each picks a triangle with probability ``A_f rho_f`` and a
    uniform point on it (square-root barycentrics).

    Parameters
    ----------
    mesh : TriMesh
        mm, with uvs.
    tri_density : float or (F,) array_like, mm^-2
        Non-negative density of each triangle.
    rng : numpy.random.Generator
    expected : float, optional
        Mean number of points instead of the integral of the density (the
        density then only shapes where they fall).

    Returns
    -------
    points : (n, 3) float64, mm
    uvs : (n, 2) float64
    uv_per_mm : (n,) float64
        The uv-to-surface scale ``sqrt(A_uv / A_3d)`` of each point's triangle.
    """
    if not isinstance(mesh, TriMesh) or mesh.uvs is None:
        raise InputError("sample_surface needs a TriMesh with uvs")
    area = mesh.face_areas()
    mass = area * nonnegative(tri_density, "tri_density")
    total = float(mass.sum()) if expected is None else float(expected)
    n = int(rng.poisson(max(total, 0.0)))
    if n == 0 or mass.sum() <= 0:
        return np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0)
    cdf = np.cumsum(mass)
    f = np.minimum(np.searchsorted(cdf, rng.uniform(0.0, cdf[-1], size=n), side="right"), len(cdf) - 1)
    r1 = np.sqrt(rng.uniform(size=n))
    r2 = rng.uniform(size=n)
    b = np.stack([1.0 - r1, r1 * (1.0 - r2), r1 * r2], axis=1)  # uniform on the triangle
    tri = mesh.faces[f]
    pts = np.einsum("nk,nkd->nd", b, mesh.vertices[tri])
    uvs = np.einsum("nk,nkd->nd", b, mesh.uvs[tri])
    t_uv = mesh.uvs[mesh.faces]
    a_uv = 0.5 * np.abs((t_uv[:, 1, 0] - t_uv[:, 0, 0]) * (t_uv[:, 2, 1] - t_uv[:, 0, 1])
                        - (t_uv[:, 2, 0] - t_uv[:, 0, 0]) * (t_uv[:, 1, 1] - t_uv[:, 0, 1]))
    scale = np.sqrt(a_uv[f] / np.maximum(area[f], 1e-12))
    return pts, uvs, scale


def splat_spots(size: int, uvs, uv_per_mm, radius_mm, amplitude, *, cap: bool) -> np.ndarray:
    """A ``size x size`` map of Gaussian spots ``amplitude exp(-(d / r)^2)`` at uv positions, area-conserving.

    Each spot's radius is ``radius_mm`` on the surface, ``radius_mm
    uv_per_mm size`` texels in the map; its profile is normalised to its
    analytic integral ``pi r^2``, so spots smaller than a texel add their
    area fraction instead of vanishing or spiking. With ``cap`` one spot adds
    at most ``amplitude`` to a texel (a coverage).

    Parameters
    ----------
    size : int
        Texels per side; texel (row, col) centres at uv ``((col, row) + 0.5) / size``.
    uvs : (n, 2) array_like
        Spot centres (:func:`sample_surface`).
    uv_per_mm, radius_mm, amplitude : (n,) array_like
    cap : bool, keyword-only

    Returns
    -------
    (size, size) float64 ndarray
    """
    size = int(size)
    if size < 1:
        raise InputError(f"size must be >= 1, got {size}")
    uvs = np.asarray(uvs, dtype=np.float64).reshape(-1, 2)
    out = np.zeros((size, size))
    if uvs.shape[0]:
        cx = np.ascontiguousarray(uvs[:, 0] * size - 0.5)  # texel (row, col) centres at integers
        cy = np.ascontiguousarray(uvs[:, 1] * size - 0.5)
        r_px = np.ascontiguousarray(np.asarray(radius_mm, dtype=np.float64) * uv_per_mm * size)
        if r_px.shape != cx.shape:
            raise InputError(f"radius_mm and uv_per_mm must give one radius per spot ({cx.shape[0]}), got {r_px.shape}")
        amp = np.empty_like(cx)
        amp[...] = amplitude
        _splat_kernel(cx, cy, r_px, amp, bool(cap), out)
    return out
