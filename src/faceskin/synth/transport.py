"""Monte Carlo light transport in a semi-infinite scattering medium: the ground truth's subsurface physics.

The virtual world must not be made of the model the fit inverts (issue "an
honest virtual world"): its subsurface light comes from transport, not from a
diffusion approximation. This module simulates it directly: an analogue random
walk (Wang, Jacques & Zheng 1995, "MCML", with implicit absorption) in a
homogeneous half-space of reduced coefficients ``sigma_s'``, ``sigma_a``
(isotropic phase function, ``sigma_t' = sigma_s' + sigma_a``) under a smooth
dielectric boundary of relative index ``eta``:

* a narrow beam enters at the origin along the refracted direction of an
  incidence angle ``theta_i`` (the light reflected at the boundary is not part
  of the subsurface term);
* free paths are exponential in optical depth; each interaction scatters
  isotropically and multiplies the path's weight by the albedo
  ``rho = sigma_s' / sigma_t'``; below a weight of ``1e-4`` Russian roulette
  (survival 1/10) ends the path without bias;
* at the boundary the path is reflected with the internal Fresnel probability
  ``Fr(cos, 1/eta)`` (total internal reflection included) and otherwise
  leaves: its weight is tallied at the exit radius ``r`` and the exit angle
  outside, ``sin(theta_o) = eta sin(theta_inside)``.

All in optical units (``sigma_t' = 1``): a medium of other coefficients scales
``r`` by ``1 / sigma_t'`` and the profile by ``sigma_t'^2``.

The tallies give the total diffuse reflectance of the light that entered (the
fraction that re-emerges), the radial profile and the exit-angle distribution:
everything the classical dipole approximates (``benchmarks/dipole_vs_volpath.py``
compares it with Mitsuba 3's volumetric path tracer, an independent code).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from faceskin._parallel import parallel_for, resolve_workers
from faceskin.errors import InputError
from faceskin.model.fresnel import ETA_SKIN, check_eta, fr_dielectric_scalar

__all__ = ["ANGULAR_COS", "ROULETTE_WEIGHT", "TABLE_EDGES", "TABLE_RHO", "TransportTally", "simulate_beam",
           "table_paths", "tabulate_angular", "tabulate_transport"]

ROULETTE_WEIGHT = 1e-4
"""Below this weight a path plays Russian roulette (survives with probability 1/10, weight x10)."""


@numba.njit(cache=True, nogil=True)
def _walk_kernel(rho, eta, cos_i, n_paths, seed, edges, n_cos, radial, angular, totals):  # pragma: no cover
    """``n_paths`` random walks; tallies into ``radial`` (n_r,), ``angular`` (n_cos,), ``totals`` (2,)."""
    np.random.seed(seed)
    n_r = edges.shape[0] - 1
    sin_t = math.sqrt(max(1.0 - cos_i * cos_i, 0.0)) / eta  # the refracted beam inside
    dz0 = -math.sqrt(1.0 - sin_t * sin_t)
    for _ in range(n_paths):
        x = y = z = 0.0  # z < 0 inside
        dx, dy, dz = sin_t, 0.0, dz0
        w = 1.0
        while True:
            s = -math.log(1.0 - np.random.random())
            if dz > 0.0 and z + s * dz >= 0.0:  # reaches the boundary
                t = -z / dz
                x += t * dx
                y += t * dy
                z = 0.0
                if np.random.random() < fr_dielectric_scalar(dz, 1.0 / eta):
                    dz = -dz  # internally reflected: a fresh free path from the boundary (memoryless)
                    continue
                r = math.sqrt(x * x + y * y)
                sin_o = eta * math.sqrt(max(1.0 - dz * dz, 0.0))
                cos_o = math.sqrt(max(1.0 - sin_o * sin_o, 0.0))
                totals[0] += w
                k = max(np.searchsorted(edges, r, side="right") - 1, 0)
                if k < n_r:
                    radial[k] += w
                else:
                    totals[1] += w  # beyond the last ring
                angular[min(int(cos_o * n_cos), n_cos - 1)] += w
                break
            x += s * dx
            y += s * dy
            z += s * dz
            w *= rho
            if w < ROULETTE_WEIGHT:
                if np.random.random() < 0.1:
                    w *= 10.0
                else:
                    break
            # isotropic scattering
            dz = 2.0 * np.random.random() - 1.0
            phi = 2.0 * math.pi * np.random.random()
            st = math.sqrt(max(1.0 - dz * dz, 0.0))
            dx, dy = st * math.cos(phi), st * math.sin(phi)


@dataclass(frozen=True)
class TransportTally:
    """What leaves the medium, per unit power that entered (optical units, ``sigma_t' = 1``).

    Attributes
    ----------
    rho, eta, cos_i : the simulated medium and incidence
    n_paths : int
    total : float
        Fraction of the entered light that re-emerges (the total diffuse reflectance).
    total_stderr : float
        Its standard error (from ``n_batches`` independent batches).
    radius_edges : (n_r + 1,) float64
        Ring edges (optical radii; the first ring also holds ``r < edges[0]``).
    ring_fraction : (n_r,) float64
        Fraction of the entered light leaving in each ring.
    beyond : float
        Fraction leaving beyond the last edge.
    cos_edges : (n_cos + 1,) float64
        Bins of the exit angle's cosine outside, uniform on [0, 1].
    angle_fraction : (n_cos,) float64
        Fraction leaving in each bin of ``cos_o``.
    """

    rho: float
    eta: float
    cos_i: float
    n_paths: int
    total: float
    total_stderr: float
    radius_edges: np.ndarray
    ring_fraction: np.ndarray
    beyond: float
    cos_edges: np.ndarray
    angle_fraction: np.ndarray

    @property
    def profile(self) -> np.ndarray:
        """``Rd(r)`` averaged over each ring (per unit optical area): ``ring_fraction / ring area``."""
        e = self.radius_edges
        return self.ring_fraction / (math.pi * (e[1:] ** 2 - e[:-1] ** 2))

    @property
    def tail(self) -> np.ndarray:
        """``T(r_k)``, the fraction leaving beyond each edge (n_r + 1,)."""
        return np.concatenate([np.cumsum(self.ring_fraction[::-1])[::-1], [0.0]]) + self.beyond


def simulate_beam(rho: float, eta=ETA_SKIN, *, cos_i: float = 1.0, n_paths: int = 100_000, seed: int = 0,
                  radius_edges=None, n_cos: int = 16, n_batches: int = 8, workers=None) -> TransportTally:
    """Random walks of a narrow beam entering a half-space (module docstring).

    Parameters
    ----------
    rho : float
        Albedo ``sigma_s' / sigma_t'`` in [0, 1).
    eta : float
        Relative index of the medium (> 0).
    cos_i : float, keyword-only
        Cosine of the incidence angle outside, in (0, 1].
    n_paths : int, keyword-only
        Paths in all (split into ``n_batches`` batches of independent seeds).
    seed : int, keyword-only
    radius_edges : (n_r + 1,) array, optional, keyword-only
        Increasing ring edges in optical radii (default: geometric, 1e-3 to 100,
        50 rings); the first ring also holds what leaves within ``edges[0]``.
    n_cos : int, keyword-only
        Bins of the exit cosine.
    workers : int or None, keyword-only
        Threads (None: all cores); the result does not depend on it.
    """
    rho = float(rho)
    if not 0.0 <= rho < 1.0:
        raise InputError(f"rho must lie in [0, 1), got {rho}")
    e = float(check_eta(eta))
    cos_i = float(cos_i)
    if not 0.0 < cos_i <= 1.0:
        raise InputError(f"cos_i must lie in (0, 1], got {cos_i}")
    if isinstance(n_paths, bool) or int(n_paths) != n_paths or n_paths < n_batches or n_batches < 2:
        raise InputError(f"n_paths must be an integer >= n_batches >= 2, got {n_paths!r} and {n_batches!r}")
    edges = np.geomspace(1e-3, 100.0, 51) if radius_edges is None else np.asarray(radius_edges, np.float64)
    if edges.ndim != 1 or edges.size < 2 or not (np.isfinite(edges).all() and edges[0] > 0
                                                  and np.all(np.diff(edges) > 0)):
        raise InputError("radius_edges must be increasing, finite, positive ring edges")
    n_r = edges.size - 1
    radial = np.zeros((n_batches, n_r))
    angular = np.zeros((n_batches, n_cos))
    totals = np.zeros((n_batches, 2))
    per = np.full(n_batches, int(n_paths) // n_batches)
    per[: int(n_paths) % n_batches] += 1
    seeds = np.random.SeedSequence([int(seed), int(round(rho * 1e9)), int(round(e * 1e6)),
                                    int(round(cos_i * 1e6))]).generate_state(n_batches)

    def run(b0, b1):
        for b in range(b0, b1):  # each batch seeds the numba generator of the thread that runs it
            _walk_kernel(rho, e, cos_i, int(per[b]), int(seeds[b] % (2 ** 31)), edges, n_cos, radial[b], angular[b], totals[b])

    parallel_for(run, n_batches, (), resolve_workers(workers), min_items=2)
    frac = totals[:, 0] / per
    return TransportTally(
        rho=rho, eta=e, cos_i=cos_i, n_paths=int(n_paths), total=float(totals[:, 0].sum() / per.sum()),
        total_stderr=float(frac.std(ddof=1) / math.sqrt(n_batches)), radius_edges=edges,
        ring_fraction=radial.sum(0) / per.sum(), beyond=float(totals[:, 1].sum() / per.sum()),
        cos_edges=np.linspace(0.0, 1.0, n_cos + 1), angle_fraction=angular.sum(0) / per.sum())


TABLE_RHO = 1.0 - np.geomspace(0.7, 1e-3, 28)
"""Albedos of the shipped transport table: 0.3 ... 0.999, dense towards 1 (skin: alpha' 0.6-0.998)."""
TABLE_EDGES = np.concatenate([[0.0], np.geomspace(2e-3, 200.0, 81)])
"""Ring edges given to the walk, optical radii; the table's first ring is [0, 0.0023), then 79 geometric rings."""


def table_paths(rho, n_paths: int) -> np.ndarray:
    """Paths per albedo of the radial table: ``n_paths``, up to 16x more below ``rho`` = 0.98.

    A path of a low albedo is short (about ``1 / (1 - rho)`` scatterings), and
    its far rings are the thinnest: ``n_paths * clip((1 - rho) / 0.02, 1, 16)``.
    """
    return (int(n_paths) * np.clip((1.0 - np.asarray(rho, np.float64)) / 0.02, 1.0, 16.0)).astype(np.int64)


def tabulate_transport(eta=ETA_SKIN, *, rho=TABLE_RHO, radius_edges=TABLE_EDGES, n_paths: int = 1_000_000,
                       seed: int = 0, workers=None, progress=None) -> dict[str, np.ndarray]:
    """The radial profile and total of a normal beam for each albedo, by :func:`simulate_beam`.

    Returns the arrays that :class:`faceskin.model.bssrdf.TabulatedTransport`
    reads: ``rho`` (n,), ``radius_edges`` (m + 1,), ``ring_fraction`` (n, m)
    (per unit entered power), ``total`` (n,), ``total_stderr`` (n,),
    ``cos_edges`` and ``angle_fraction`` (n, k), ``eta`` and ``n_paths`` (n,:
    :func:`table_paths`). ``progress(i, n)`` is called after each albedo.
    """
    rho = np.asarray(rho, np.float64)
    edges = np.asarray(radius_edges, np.float64)
    walk_edges = edges[1:] if edges[0] == 0.0 else edges  # simulate_beam's first ring holds r < edges[0]
    paths = table_paths(rho, n_paths)
    rings, totals, errs, angles = [], [], [], []
    for i, p in enumerate(rho):
        t = simulate_beam(float(p), eta, n_paths=int(paths[i]), seed=seed + i, radius_edges=walk_edges,
                          workers=workers)
        rings.append(t.ring_fraction)
        totals.append(t.total)
        errs.append(t.total_stderr)
        angles.append(t.angle_fraction)
        if progress is not None:
            progress(i + 1, rho.size)
    # the walk's first ring also holds r < walk_edges[0]: it is [0, walk_edges[1])
    return {"rho": rho, "radius_edges": np.concatenate([[0.0], walk_edges[1:]]), "ring_fraction": np.array(rings),
            "total": np.array(totals), "total_stderr": np.array(errs), "cos_edges": np.linspace(0.0, 1.0, 17),
            "angle_fraction": np.array(angles), "eta": np.float64(float(check_eta(eta))),
            "n_paths": paths}


ANGULAR_COS = np.array([0.05, 0.12, 0.2, 0.3, 0.42, 0.56, 0.72, 0.87, 1.0])
"""Incidence cosines of the shipped angular table (85 deg ... normal)."""


def tabulate_angular(eta=ETA_SKIN, *, rho=TABLE_RHO, cos_i=ANGULAR_COS, n_paths: int = 400_000, n_cos: int = 32,
                     seed: int = 0, workers=None, progress=None) -> dict[str, np.ndarray]:
    """How the subsurface light depends on the directions, by :func:`simulate_beam`, for each albedo.

    Two tallies a medium: the total of the light that entered at each
    incidence cosine in ``cos_i`` (its ratio to normal incidence is the
    incidence gain of :func:`faceskin.model.bssrdf.incidence_gain`), and the
    exit-angle distribution of a normal beam over ``n_cos`` bins of ``cos_o``
    (the exit shape of :func:`faceskin.model.bssrdf.exit_shape`). Returns
    ``rho`` (n,), ``cos_i`` (m,), ``total`` and ``total_stderr`` (n, m),
    ``cos_edges`` (n_cos + 1,), ``angle_fraction`` (n, n_cos), ``eta``, ``n_paths``.
    """
    rho = np.asarray(rho, np.float64)
    cos_i = np.asarray(cos_i, np.float64)
    if cos_i.ndim != 1 or cos_i[-1] != 1.0 or np.any(np.diff(cos_i) <= 0):
        raise InputError("cos_i must be increasing incidence cosines ending at 1 (normal incidence)")
    totals = np.zeros((rho.size, cos_i.size))
    errs = np.zeros_like(totals)
    angles = np.zeros((rho.size, n_cos))
    for i, p in enumerate(rho):
        for j, c in enumerate(cos_i):
            t = simulate_beam(float(p), eta, cos_i=float(c), n_paths=n_paths, seed=seed + 1000 * i + j,
                              n_cos=n_cos, workers=workers)
            totals[i, j], errs[i, j] = t.total, t.total_stderr
        angles[i] = t.angle_fraction  # the last cosine is normal incidence
        if progress is not None:
            progress(i + 1, rho.size)
    return {"rho": rho, "cos_i": cos_i, "total": totals, "total_stderr": errs,
            "cos_edges": np.linspace(0.0, 1.0, n_cos + 1), "angle_fraction": angles,
            "eta": np.float64(float(check_eta(eta))), "n_paths": np.int64(n_paths)}


def main(argv=None) -> int:
    """``python -m faceskin.synth.transport OUT.npz [--eta 1.3] [--paths N] [--angular]``: write a shipped table.

    Without ``--angular`` the radial table (:func:`tabulate_transport`), with
    it the angular one (:func:`tabulate_angular`).
    """
    import argparse
    import time

    ap = argparse.ArgumentParser(description=main.__doc__)
    ap.add_argument("out")
    ap.add_argument("--eta", type=float, default=ETA_SKIN)
    ap.add_argument("--paths", type=int, default=None, help="paths a medium (default 1e6; angular 4e5)")
    ap.add_argument("--angular", action="store_true", help="the angular table instead of the radial one")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()

    def progress(i, n):
        print(f"  albedo {i}/{n}, {time.perf_counter() - t0:.0f} s", flush=True)

    if args.angular:
        table = tabulate_angular(args.eta, n_paths=args.paths or 400_000, progress=progress)
    else:
        table = tabulate_transport(args.eta, n_paths=args.paths or 1_000_000, progress=progress)
    np.savez_compressed(args.out, **table)
    print(f"wrote {args.out} ({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
