"""Benchmark: the surface BRDF fit (batched NNLS over the 59-BRDF basis, PAPER.md §4).

Four parts, in one run:

(a) ``batched_nnls`` against a Python loop of ``scipy.optimize.nnls`` on the
    same ``--problems`` lumitexels (default 10^4), each 900 samples x 59 basis
    BRDFs, built from real default-basis gathers (trilinear, cube-root space,
    the fit system of :mod:`faceskin.fit.specular`) at dome direction pairs.
    Wall and CPU seconds, the speed-up, and the largest objective difference,
    for two inputs of the same systems: dense float64 ``A`` (``batched_nnls``)
    and the form the fit itself hands the solver (``_fit_chunk``: the float32
    gathered basis rows ``T`` with float64 per-sample scales ``s`` and
    right-hand sides, ``A = s T`` exactly; half the bytes to read);
    then (c) the solver's Gram kernel against OpenBLAS dsyrk on one thread,
    and (d) the floors of this machine under the speed-up: reading ``A`` once
    from memory, and the solver's float32 Gram kernel on cached data (its
    GFLOP/s printed), each on 1 and ``--workers`` threads, with the largest
    speed-up the two leave; then the whole solver on one cached problem.
(e) ``--paper-order``: the same paper-scale stream fitted in the paper's order,
    as ``fit_capture`` does by default: the 59-BRDF basis on the first
    5,000 lumitexels (the NMF sample; the stream is in random order), their
    NMF (k = 4) refitted in the data space on their systems' normal
    equations, then the 4 NMF BRDFs on every lumitexel: wall time per stage,
    peak RSS.
(b) ``fit_lumitexels`` at paper scale: ``--surfels`` lumitexels (default
    500,000) with ~900 samples each (up to 1,200, padded to 1,200 slots with
    a ``valid`` mask), streamed in chunks; wall time, peak RSS, the stage split
    (gather vs. solve, measured on the first chunk) and the FLOP / byte floor
    of the NNLS stage next to the measured time.

Directions: the virtual dome (:func:`faceskin.rig.dome.make_dome`: 150
lights, 16 cameras) seen from surfels on a 90 mm sphere around the head
centre, normals within 70 degrees of the face direction +z; a pair is kept
when both directions are at least 3 degrees above the surfel's horizon, then
a random subset of 750-1,200 of those pairs (occlusion, framing; fewer where
the dome offers fewer: mean ~900, 5th percentile ~700) is kept.
Reflectance: the model's interface reflection ``Fr fs`` for 3-sparse random
coefficients over the default basis (cube-root space), times ``1 + 0.02 N(0,
1)``. Part (b) draws its surfels from a pool of ``--pool`` synthesised
lumitexels, each reused with a fresh random rotation about its normal (the
basis is isotropic, so the reflectance is unchanged) and fresh noise, so that
the synthesis does not dominate the run.

Usage::

    python benchmarks/fit.py                                # (a) 10^4 problems, (b) 500k surfels
    python benchmarks/fit.py --problems 2000 --surfels 20000  # quick
    python benchmarks/fit.py --skip-scipy --surfels 500000    # (b) only
    python benchmarks/fit.py --problems 0 --paper-order       # (e) only
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import resource
import time

import numba
import numpy as np

from faceskin.fit.basis import nmf, nmf_basis, refit_basis_in_data_space
from faceskin.fit.nnls import batched_nnls, gram, solve_rows
from faceskin.fit.specular import fit_lumitexels_csr, iter_fit_lumitexels
from faceskin.io.basis_cache import cached_default_basis
from faceskin.model.fresnel import fresnel_reflectance
from faceskin.rig.dome import make_dome

N_SLOTS = 1200  # padded samples per lumitexel (the paper: up to 1,200)


def _rss_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # Linux: KiB


def _frames(n: np.ndarray):
    """Orthonormal (t, s) around unit normals n (Frisvad 2012, branch-free variant of Duff et al. 2017)."""
    sign = np.where(n[:, 2] >= 0, 1.0, -1.0)
    a = -1.0 / (sign + n[:, 2])
    b = n[:, 0] * n[:, 1] * a
    t = np.stack([1 + sign * n[:, 0] ** 2 * a, sign * b, -sign * n[:, 0]], axis=1)
    s = np.stack([b, sign + n[:, 1] ** 2 * a, -n[:, 1]], axis=1)
    return t, s


class DomeLumitexels:
    """Dome direction pairs and synthetic reflectance for surfels on a sphere (module docstring)."""

    def __init__(self, basis, seed: int):
        rig = make_dome()
        self.lights = np.array([lt.position for lt in rig.lights], dtype=np.float64)
        self.cams = np.array([c.center for c in rig.cameras], dtype=np.float64)
        self.basis = basis
        self.rng = np.random.default_rng(seed)

    def directions(self, P: int, n_min: int, n_max: int):
        """(P, N_SLOTS, 3) local wi, wo, (P, N_SLOTS) valid; exactly n_min..n_max valid samples each."""
        rng = self.rng
        cos_max = math.cos(math.radians(70.0))
        z = rng.uniform(cos_max, 1.0, P)
        phi = rng.uniform(0, 2 * np.pi, P)
        r = np.sqrt(1 - z * z)
        n = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
        x = 90.0 * n
        t, s = _frames(n)
        wi = np.zeros((P, N_SLOTS, 3))
        wo = np.zeros((P, N_SLOTS, 3))
        valid = np.zeros((P, N_SLOTS), dtype=bool)
        z_min = math.sin(math.radians(3.0))
        for p in range(P):
            frame = np.stack([t[p], s[p], n[p]])  # rows: local axes
            dl = self.lights - x[p]
            dl /= np.linalg.norm(dl, axis=1, keepdims=True)
            dc = self.cams - x[p]
            dc /= np.linalg.norm(dc, axis=1, keepdims=True)
            li = dl @ frame.T
            co = dc @ frame.T
            li = li[li[:, 2] > z_min]
            co = co[co[:, 2] > z_min]
            pairs = np.stack(np.meshgrid(np.arange(len(li)), np.arange(len(co)), indexing="ij"), -1).reshape(-1, 2)
            m = min(len(pairs), int(rng.integers(n_min, n_max + 1)))
            pick = pairs[rng.choice(len(pairs), m, replace=False)]
            wi[p, :m] = li[pick[:, 0]]
            wo[p, :m] = co[pick[:, 1]]
            valid[p, :m] = True
        return wi, wo, valid

    def reflectance(self, wi, wo, valid):
        """Clean interface reflection Fr fs for 3-sparse cube-root coefficients; (P, N_SLOTS), 0 where invalid."""
        P = wi.shape[0]
        K = self.basis.n_basis
        X = np.zeros((P, K))
        for p in range(P):
            X[p, self.rng.choice(K, 3, replace=False)] = self.rng.uniform(0.2, 1.0, 3) / 3
        R = np.zeros(valid.shape)
        for p in range(P):
            m = valid[p]
            fs = self.basis.evaluate(X[p], wi[p, m], wo[p, m], interpolation="trilinear")
            R[p, m] = fresnel_reflectance(wi[p, m, 2], 1.3) * fs
        return R, X


def _rotate_z(v, angle):
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    out = np.empty_like(v)
    out[..., 0] = c * v[..., 0] - s * v[..., 1]
    out[..., 1] = s * v[..., 0] + c * v[..., 1]
    out[..., 2] = v[..., 2]
    return out


# ----------------------------------------------------------------- part a ---

def part_a(basis, gen: DomeLumitexels, n_problems: int, chunk: int, workers: int, skip_scipy: bool):
    from scipy.optimize import nnls

    n, K = 900, basis.n_basis
    print(f"(a) batched NNLS vs scipy.optimize.nnls: {n_problems:,} problems, {n} samples x {K} basis BRDFs")
    t_ours = {1: 0.0, workers: 0.0}
    cpu_ours = {1: 0.0, workers: 0.0}
    t_form = {1: 0.0, workers: 0.0}  # the fit's own call: float32 gathered rows, per-sample scales
    cpu_form = {1: 0.0, workers: 0.0}
    t_sc = cpu_sc = 0.0
    worst = worst_form = 0.0
    status = np.zeros(6, dtype=np.int64)
    n_f64 = 0
    done = 0
    batched_nnls(np.ones((1, 4, 2)), np.ones((1, 4)))  # load the compiled kernels (both input types)
    solve_rows(np.ones((4, 2), dtype=np.float32), np.empty(0, dtype=np.int64), np.ones(4), np.ones(4),
                np.array([0, 4], dtype=np.int64), 2, 1e-10, 6, 1)
    while done < n_problems:
        P = min(chunk, n_problems - done)
        wi, wo = np.empty((0, n, 3)), np.empty((0, n, 3))
        while len(wi) < P:  # keep the surfels that see at least n dome pairs
            a, b_, v = gen.directions(P, n, n)
            full = v.sum(axis=1) == n
            wi, wo = np.concatenate([wi, a[full, :n]]), np.concatenate([wo, b_[full, :n]])
        wi, wo = wi[:P], wo[:P]
        R, _ = gen.reflectance(wi, wo, np.ones((P, n), dtype=bool))
        R *= 1 + 0.02 * gen.rng.standard_normal(R.shape)
        cos = wi[..., 2]
        t = basis.gather(wi.reshape(-1, 3), wo.reshape(-1, 3), interpolation="trilinear").reshape(P, n, K)
        scale = np.cbrt(cos * fresnel_reflectance(cos, 1.3))
        A = scale[..., None] * t.astype(np.float64)
        b = np.cbrt(cos * R)
        # the same systems as fit_lumitexels hands them to the solver (fit/specular._fit_chunk): the float32
        # gathered basis rows T, the float64 row scales s and right-hand sides y; A = s T exactly (float64)
        T32 = np.ascontiguousarray(t.reshape(P * n, K))
        s_f, y_f = np.ascontiguousarray(scale.reshape(-1)), np.ascontiguousarray(b.reshape(-1))
        off = np.arange(0, P * n + 1, n, dtype=np.int64)
        del t
        for w in t_ours:
            c0, t0 = time.process_time(), time.perf_counter()
            res = batched_nnls(A, b, workers=w)
            t_ours[w] += time.perf_counter() - t0
            cpu_ours[w] += time.process_time() - c0
            c0, t0 = time.process_time(), time.perf_counter()
            res_form = solve_rows(T32, np.empty(0, dtype=np.int64), s_f, y_f, off, K, 1e-10, 3 * K, w)
            t_form[w] += time.perf_counter() - t0
            cpu_form[w] += time.process_time() - c0
        status += np.bincount(res.status, minlength=6)
        n_f64 += int(res.float64_gram.sum())
        if not skip_scipy:
            c0, t0 = time.process_time(), time.perf_counter()
            f_ref = np.empty(P)
            for p in range(P):
                f_ref[p] = nnls(A[p], b[p])[1] ** 2
            t_sc += time.perf_counter() - t0
            cpu_sc += time.process_time() - c0
            def gap(x):
                r = np.einsum("pnk,pk->pn", A, x) - b
                return float(np.max(np.abs(np.einsum("pn,pn->p", r, r) - f_ref) / f_ref))

            worst = max(worst, gap(res.x))
            worst_form = max(worst_form, gap(res_form.x))
        status += np.bincount(res_form.status, minlength=6)
        n_f64 += int(res_form.float64_gram.sum())
        done += P
        last = (A[:1].copy(), b[:1].copy())
        del A, b, T32
    print(f"    status counts (both forms) {dict(enumerate(status.tolist()))}; mixed-precision solves that needed "
          f"the float64 Gram fallback: {n_f64} of {2 * n_problems}")
    print()
    print("| solver | threads | wall s | CPU s | us/problem (wall) | vs scipy (wall) |")
    print("|---|---:|---:|---:|---:|---:|")
    if not skip_scipy:
        print(f"| scipy.optimize.nnls loop | 1 | {t_sc:.2f} | {cpu_sc:.2f} | {t_sc / n_problems * 1e6:.0f} | 1.0x |")
    for w in sorted(t_ours):
        ratio = f"{t_sc / t_ours[w]:.1f}x" if not skip_scipy else "-"
        print(f"| faceskin batched_nnls, dense float64 A | {w} | {t_ours[w]:.2f} | {cpu_ours[w]:.2f} | "
              f"{t_ours[w] / n_problems * 1e6:.0f} | {ratio} |")
    for w in sorted(t_form):
        ratio = f"{t_sc / t_form[w]:.1f}x" if not skip_scipy else "-"
        print(f"| faceskin, the fit's own call (float32 gathered rows x float64 scales) | {w} | {t_form[w]:.2f} | "
              f"{cpu_form[w]:.2f} | {t_form[w] / n_problems * 1e6:.0f} | {ratio} |")
    if not skip_scipy:
        print(f"\n    largest |f - f_scipy| / f_scipy over all problems: dense {worst:.2e}, the fit's call "
              f"{worst_form:.2e}")
    gram = n_problems * n * K * (K + 1)
    print(f"    Gram A^T A: {gram / 1e9:.1f} GFLOP (P n K (K+1)); at the {workers}-thread wall time that is "
          f"{gram / t_ours[workers] / 1e9:.1f} GFLOP/s for the whole solver")
    a_bytes = n_problems * n * K * 8
    print(f"    floor: reading the float64 A once is {a_bytes / 1e9:.2f} GB ({n * K * 8 / 1e3:.0f} KB per problem); "
          f"at the {workers}-thread wall time {a_bytes / t_ours[workers] / 1e9:.1f} GB/s")
    f_bytes = n_problems * n * (K * 4 + 16)
    print(f"    the fit's call reads {f_bytes / 1e9:.2f} GB ({n * (K * 4 + 16) / 1e3:.0f} KB per problem: float32 rows, "
          f"float64 scales and y); at the {workers}-thread wall time {f_bytes / t_form[workers] / 1e9:.1f} GB/s")
    print()
    return (t_sc / n_problems if not skip_scipy else None), t_ours[workers] / n_problems, last


# ------------------------------------------------------------ part floor ---

@numba.njit(nogil=True, fastmath=True, cache=True)
def _read_pass(A, start, stop, out, slot):
    """Sum of ``A[start:stop]`` (every element read once: the memory floor of any solver given ``A``)."""
    s = 0.0
    for p in range(start, stop):
        for i in range(A.shape[1]):
            for k in range(A.shape[2]):
                s += A[p, i, k]
    out[slot] = s


@numba.njit(nogil=True, cache=True)
def _gram_loop(At32, G32, reps):
    """The solver's float32 Gram kernel ``reps`` times on one L2-resident problem (its FMA floor)."""
    for _ in range(reps):
        gram(At32, G32)


def _threads(target, args_per_thread) -> float:
    import threading

    ths = [threading.Thread(target=target, args=a) for a in args_per_thread]
    t0 = time.perf_counter()
    for th in ths:
        th.start()
    for th in ths:
        th.join()
    return time.perf_counter() - t0


def part_floor(workers: int, t_scipy: float | None, t_ours: float | None, A_hot=None, b_hot=None,
               n_problems: int = 1000, repeats: int = 3):
    """Floors of the 20x target on this machine: reading A once, and the float32 Gram matrix at the FMA peak.

    Any solver given the dense float64 ``(P, 900, 59)`` A reads it at least
    once; ours (and any Lawson-Hanson on the normal equations) also forms the
    Gram matrix, here in float32 at the FMA peak. Both are timed alone, on 1
    and on ``workers`` threads (best of ``repeats``), and the bound they put
    on the speed-up over the scipy loop of part (a) is printed; then the
    whole solver on one cache-resident problem of part (a) (``A_hot``,
    ``b_hot``), its cost without memory traffic.
    """
    n, K = 900, 59
    kp = (K + 1 + 3) // 4 * 4
    rng = np.random.default_rng(2)
    A = rng.random((n_problems, n, K))  # 425 KB per problem, far beyond the caches
    out = np.zeros(max(workers, 1))
    _read_pass(A, 0, 1, out, 0)
    At32 = [np.ascontiguousarray(rng.random((kp, n)), dtype=np.float32) for _ in range(workers)]
    G32 = [np.empty((kp, kp), dtype=np.float32) for _ in range(workers)]
    _gram_loop(At32[0], G32[0], 1)
    reps = 2000
    # the whole solver on one cache-resident problem, solved n_hot times (rows all point at the same n samples)
    gen_a = A[0] if A_hot is None else A_hot[0]
    b_hot = gen_a @ np.abs(rng.standard_normal(K)) if b_hot is None else b_hot[0]
    T1 = np.ascontiguousarray(gen_a)
    n_hot = 2000
    hot_rows = np.tile(np.arange(n, dtype=np.int64), n_hot)
    hot_y = np.tile(b_hot, n_hot)
    hot_off = np.arange(0, n_hot * n + 1, n, dtype=np.int64)
    solve_rows(T1, hot_rows[:n], np.empty(0), hot_y[:n], hot_off[:2], K, 1e-10, 3 * K, 1)
    rows = {}
    for w in sorted({1, workers}):
        bounds = np.linspace(0, n_problems, w + 1).astype(int)
        t_read = min(_threads(_read_pass, [(A, bounds[i], bounds[i + 1], out, i) for i in range(w)])
                     for _ in range(repeats))
        t_gram = min(_threads(_gram_loop, [(At32[i], G32[i], reps // w) for i in range(w)]) for _ in range(repeats))
        t_hot = min(_threads(lambda: solve_rows(T1, hot_rows, np.empty(0), hot_y, hot_off, K, 1e-10, 3 * K, w), [()])
                    for _ in range(repeats))
        rows[w] = (t_read / n_problems * 1e6, t_gram / (reps // w * w) * 1e6, t_hot / n_hot * 1e6)
    print(f"(d) floors on this machine: per problem, wall time of the {workers}-thread throughput (best of {repeats})")
    print()
    print("| piece | 1 thread, us | " + (f"{workers} threads, us | scaling |" if workers > 1 else ""))
    print("|---|---:|" + ("---:|---:|" if workers > 1 else ""))
    gflop = n * kp * (kp + 4) / 2 * 2 / 1e3  # the 4 x 4-block kernel's multiply-adds, x 2, in GFLOP per µs
    names = (f"read the float64 A once ({n * K * 8 / 1e3:.0f} KB per problem, from memory)",
             f"the solver's float32 Gram kernel, {kp} x {kp} x {n}, cached "
             f"({gflop / rows[1][1]:.0f} GFLOP/s on 1 thread)",
             "the whole solver on one dome problem whose A is cached (its row indices and y stream)")
    for j, name in enumerate(names):
        line = f"| {name} | {rows[1][j]:.1f} |"
        if workers > 1:
            line += f" {rows[workers][j]:.1f} | {rows[1][j] / rows[workers][j]:.2f}x |"
        print(line)
    r, g, _ = rows[workers]
    print(f"\n    read + Gram back to back: {r + g:.1f} us; perfectly overlapped: {max(r, g):.1f} us "
          f"(the solver's active-set stages come on top)")
    if t_scipy is not None:
        print(f"    scipy loop {t_scipy * 1e6:.0f} us/problem: the 20x target needs <= {t_scipy / 20 * 1e6:.1f} us; "
              f"these two pieces alone allow at most {t_scipy * 1e6 / (r + g):.1f}x back to back, "
              f"{t_scipy * 1e6 / max(r, g):.1f}x perfectly overlapped"
              + (f"; measured {t_scipy / t_ours:.1f}x" if t_ours else ""))
    print()


def part_gram(n_problems: int = 200):
    """The Gram kernel of the solver against OpenBLAS dsyrk (one thread, CPU time per 59 x 900 matrix)."""
    import threadpoolctl
    from scipy.linalg import blas

    from faceskin.fit.nnls import gram

    rng = np.random.default_rng(1)
    n, K = 900, 59
    kp = (K + 1 + 3) // 4 * 4
    At = np.zeros((n_problems, kp, n))
    At[:, :K] = rng.random((n_problems, K, n))
    G = np.empty((kp, kp))
    gram(At[0], G)
    rows = []
    c0 = time.process_time()
    for p in range(n_problems):
        gram(At[p], G)
    rows.append(("faceskin _gram float64 (augmented, K + 1 = 60 rows)", time.process_time() - c0))
    At32 = At.astype(np.float32)
    G32 = np.empty((kp, kp), dtype=np.float32)
    gram(At32[0], G32)
    c0 = time.process_time()
    for p in range(n_problems):
        gram(At32[p], G32)
    rows.append(("faceskin _gram float32 (the mixed-precision solver's)", time.process_time() - c0))
    Af = [np.asfortranarray(At[p, :K].T) for p in range(n_problems)]
    with threadpoolctl.threadpool_limits(1):
        blas.dsyrk(1.0, Af[0], trans=1)
        c0 = time.process_time()
        for a in Af:
            blas.dsyrk(1.0, a, trans=1)
        rows.append(("OpenBLAS dsyrk (scipy.linalg.blas, 1 thread)", time.process_time() - c0))
    print(f"(c) Gram matrix A^T A of one {n} x {K} problem, one thread, CPU time")
    print()
    print("| kernel | us/problem | GFLOP/s (n K (K+1)) |")
    print("|---|---:|---:|")
    for name, t in rows:
        print(f"| {name} | {t / n_problems * 1e6:.0f} | {n_problems * n * K * (K + 1) / t / 1e9:.1f} |")
    print()


# ----------------------------------------------------------------- part b ---

def part_b(basis, gen: DomeLumitexels, surfels: int, pool: int, chunk: int, workers: int):
    print(f"(b) paper scale: {surfels:,} surfels, up to 1,200 samples each (padded to {N_SLOTS}), "
          f"{basis.n_basis} basis BRDFs, chunks of {chunk}")
    t0 = time.perf_counter()
    pool = min(pool, surfels)
    wi_pool, wo_pool, valid_pool = gen.directions(pool, 750, 1200)
    R_pool, _ = gen.reflectance(wi_pool, wo_pool, valid_pool)
    t_pool = time.perf_counter() - t0
    print(f"    synthesised a pool of {pool} lumitexels in {t_pool:.1f} s")
    rng = np.random.default_rng(123)
    counts = {"samples": 0}
    t_synth = [0.0]

    def chunks():
        for c0 in range(0, surfels, chunk):
            s0 = time.perf_counter()
            P = min(chunk, surfels - c0)
            idx = (np.arange(c0, c0 + P) % pool)
            ang = rng.uniform(0, 2 * np.pi, P)
            wi = _rotate_z(wi_pool[idx], ang)
            wo = _rotate_z(wo_pool[idx], ang)
            valid = valid_pool[idx]
            R = R_pool[idx] * (1 + 0.02 * rng.standard_normal((P, N_SLOTS)))
            counts["samples"] += int(valid.sum())
            t_synth[0] += time.perf_counter() - s0
            yield wi, wo, R, valid

    # stage split: time every basis gather the fit makes (an instance attribute shadows the method)
    gather_time = {"wall": 0.0, "cpu": 0.0}
    plain_gather = basis.gather

    def timed_gather(*a, **kw):
        g0, p0 = time.perf_counter(), time.process_time()
        out = plain_gather(*a, **kw)
        gather_time["wall"] += time.perf_counter() - g0
        gather_time["cpu"] += time.process_time() - p0
        return out

    basis.gather = timed_gather

    c0, w0 = time.process_time(), time.perf_counter()
    n_done = 0
    status = np.zeros(6, dtype=np.int64)
    flagged = 0
    last = w0
    for part in iter_fit_lumitexels(chunks(), basis, workers=workers):
        n_done += part.coeffs.shape[0]
        status += np.bincount(part.status, minlength=6)
        flagged += int(part.badly_conditioned().sum())
        now = time.perf_counter()
        if now - last > 60 or n_done == surfels:
            el = now - w0
            eta = el / n_done * (surfels - n_done)
            print(f"    {n_done:>9,} / {surfels:,} surfels, {el:7.1f} s, ETA {eta:7.1f} s, "
                  f"peak RSS {_rss_gib():.2f} GiB", flush=True)
            last = now
    wall = time.perf_counter() - w0
    cpu = time.process_time() - c0
    n_samp = counts["samples"]
    K = basis.n_basis
    print(f"    status counts {dict(enumerate(status.tolist()))}; flagged badly conditioned "
          f"(badly_conditioned defaults): {flagged:,}")
    print()
    print("| quantity | value |")
    print("|---|---:|")
    print(f"| surfels | {surfels:,} |")
    print(f"| samples (valid) | {n_samp:,} ({n_samp / surfels:.0f} per surfel) |")
    print(f"| wall time, fit (incl. {t_synth[0]:.0f} s streaming the synthetic chunks) | {wall:.0f} s "
          f"({wall / 60:.1f} min) |")
    print(f"| CPU time | {cpu:.0f} s |")
    print(f"| peak RSS (whole process, incl. the 344 MB basis and the pool) | {_rss_gib():.2f} GiB |")
    gw, gc = gather_time["wall"], gather_time["cpu"]
    print(f"| gather stage (BRDFBasis.gather, trilinear) | {gw:.0f} s wall, {gc:.0f} s CPU, "
          f"{n_samp / gw / 1e6:.2f} Msamples/s |")
    rest = wall - gw - t_synth[0]
    print(f"| solve stage + chunk bookkeeping (the rest) | {rest:.0f} s wall, {cpu - gc:.0f} s CPU |")
    gram = n_samp * K * (K + 1)
    gather_bytes = n_samp * 8 * K * 4
    print(f"| NNLS floor: Gram flops, n K (K+1) per lumitexel | {gram / 1e12:.2f} TFLOP "
          f"(solve stage at {gram / rest / 1e9:.1f} GFLOP/s Gram-equivalent) |")
    print(f"| NNLS floor: trilinear gather reads, 8 rows x {K} x 4 B per sample | {gather_bytes / 1e12:.2f} TB "
          f"(gather stage at {gather_bytes / gw / 1e9:.1f} GB/s) |")
    print(f"| NNLS floor: float64 A^T written + read, 2 x {K} x 8 B per sample | {n_samp * K * 16 / 1e12:.2f} TB |")
    basis.__dict__.pop("gather", None)
    print()


def _stream(gen, surfels: int, pool: int, chunk: int, seed: int = 123):
    """Part (b)'s stream: chunks ``(wi, wo, R, valid)`` of lumitexels drawn from a synthesised pool."""
    pool = min(pool, surfels)
    wi_pool, wo_pool, valid_pool = gen.directions(pool, 750, 1200)
    R_pool, _ = gen.reflectance(wi_pool, wo_pool, valid_pool)
    rng = np.random.default_rng(seed)
    for c0 in range(0, surfels, chunk):
        P = min(chunk, surfels - c0)
        idx = (np.arange(c0, c0 + P) % pool)
        ang = rng.uniform(0, 2 * np.pi, P)
        yield (_rotate_z(wi_pool[idx], ang), _rotate_z(wo_pool[idx], ang),
               R_pool[idx] * (1 + 0.02 * rng.standard_normal((P, N_SLOTS))), valid_pool[idx])


def _csr(wi, wo, R, valid):
    """A padded chunk as CSR samples (the lumitexel store's layout)."""
    counts = valid.sum(axis=1)
    off = np.zeros(counts.size + 1, np.int64)
    np.cumsum(counts, out=off[1:])
    keep = valid.ravel()
    return wi.reshape(-1, 3)[keep], wo.reshape(-1, 3)[keep], R.ravel()[keep], off


def part_e(basis, gen: DomeLumitexels, surfels: int, pool: int, chunk: int, workers: int, k: int = 4,
           nmf_points: int = 5000, data_points: int = 4000, data_iters: int = 50):
    print(f"(e) paper scale in the paper's order: {surfels:,} surfels (~900 samples each), the "
          f"{basis.n_basis}-BRDF basis on {nmf_points:,} of them, NMF k = {k}, then k = {k} everywhere")
    t0 = time.perf_counter()
    stages = {}
    nmf_points = min(nmf_points, surfels)
    # 1. the full basis on the NMF sample: the stream's first nmf_points lumitexels (random by construction)
    coeffs, grams, n_samp = [], [], 0
    for wi, wo, R, valid in _stream(gen, nmf_points, pool, chunk, seed=7):
        fit, g = fit_lumitexels_csr(*_csr(wi, wo, R, valid), basis, chunk_size=chunk, workers=workers, gram=True)
        coeffs.append(np.where(fit.badly_conditioned()[:, None], np.nan, fit.coeffs))
        grams.append(g)
        n_samp += int(valid.sum())
    X = np.concatenate(coeffs)
    G, b, yy = (np.concatenate([g[i] for g in grams]) for i in range(3))
    stages["full basis on the NMF sample (incl. synthesising it)"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    ok = np.isfinite(X).all(axis=1)
    f = nmf(X[ok], k, seed=0, max_points=nmf_points)
    pts = np.flatnonzero(ok)[:data_points]
    H = refit_basis_in_data_space(G[pts], b[pts], f.H, y_sq=yy[pts], n_iter=data_iters).H
    nb = nmf_basis(H, basis)
    stages[f"NMF k = {k} + data-space refit ({data_iters} alternations, {pts.size} points)"] = time.perf_counter() - t1
    del G, b, yy
    # 2. k NMF BRDFs everywhere
    t2 = time.perf_counter()
    t_synth = 0.0
    n_done, n_all = 0, 0
    last = t2
    s0 = time.perf_counter()
    for wi, wo, R, valid in _stream(gen, surfels, pool, chunk):
        t_synth += time.perf_counter() - s0
        fit = fit_lumitexels_csr(*_csr(wi, wo, R, valid), nb, chunk_size=chunk, workers=workers)
        n_done += fit.coeffs.shape[0]
        n_all += int(valid.sum())
        now = time.perf_counter()
        if now - last > 60 or n_done == surfels:
            print(f"    {n_done:>9,} / {surfels:,} surfels, {now - t2:7.1f} s, peak RSS {_rss_gib():.2f} GiB", flush=True)
            last = now
        s0 = time.perf_counter()
    stages[f"k = {k} everywhere ({n_all / max(n_done, 1):.0f} samples a lumitexel; of which {t_synth:.0f} s "
           "synthesising the stream)"] = time.perf_counter() - t2
    wall = time.perf_counter() - t0
    print()
    print("| stage | wall |")
    print("|---|---:|")
    for name, sec in stages.items():
        print(f"| {name} | {sec:.1f} s |")
    print(f"| **total** | **{wall:.1f} s ({wall / 60:.2f} min)**, fit alone {wall - t_synth:.1f} s |")
    print(f"| peak RSS (whole process, incl. the 344 MB basis) | {_rss_gib():.2f} GiB |")
    print()


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=10_000, help="problems in part (a) (default 10^4)")
    ap.add_argument("--surfels", type=int, default=500_000, help="surfels in part (b) (default 5 x 10^5; 0 skips)")
    ap.add_argument("--pool", type=int, default=4096, help="distinct synthetic lumitexels behind part (b)")
    ap.add_argument("--chunk", type=int, default=1024, help="lumitexels per chunk")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--skip-scipy", action="store_true", help="part (a) without the scipy loop")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--paper-order", action="store_true",
                    help="part (e) instead of (b): full basis on 5,000 lumitexels, NMF k = 4, k = 4 everywhere")
    args = ap.parse_args(argv)

    t0 = time.perf_counter()
    basis = cached_default_basis("cube-root")
    print(f"faceskin fit benchmark: default basis ({basis.n_basis} BRDFs, cube-root tables) loaded in "
          f"{time.perf_counter() - t0:.1f} s")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.1f} at start, numpy {np.__version__}")
    print()
    gen = DomeLumitexels(basis, args.seed)
    if args.problems > 0:
        t_scipy, t_ours, (A1, b1) = part_a(basis, gen, args.problems, args.chunk, args.workers, args.skip_scipy)
        part_gram()
        part_floor(args.workers, t_scipy, t_ours, A1, b1)
    if args.surfels > 0 and args.paper_order:
        part_e(basis, gen, args.surfels, args.pool, args.chunk, args.workers)
    elif args.surfels > 0:
        part_b(basis, gen, args.surfels, args.pool, args.chunk, args.workers)
    print(f"load average at the end {os.getloadavg()[0]:.1f}; peak RSS {_rss_gib():.2f} GiB")


if __name__ == "__main__":
    main()
