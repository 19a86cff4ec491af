"""Benchmark: the fused 59-BRDF basis gather against a naive per-basis numpy lookup.

For ``--n`` random direction pairs (uniform on the upper hemisphere, fixed
seed) and one non-negative coefficient vector, it times

* ``evaluate`` (fused numba kernel: half/diff index + one gather of the 59
  values of the bin + weighted sum), nearest and trilinear, on one thread and
  on all cores;
* ``gather`` (the same, returning the (N, 59) float32 values), in chunks;
* the naive numpy way: ``merl_index`` once, then 59 separate fancy-index
  gathers from 59 separate per-basis 1D tables, then the weighted sum;

and prints samples per second and the speed-up over the naive lookup. The
fused nearest result is checked against the naive one.

Usage::

    python benchmarks/gather.py              # N = 10^7
    python benchmarks/gather.py --n 1000000  # quicker
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from faceskin.io.basis_cache import cached_default_basis
from faceskin.model.halfdiff import merl_index


def _hemisphere(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v[:, 2] = np.abs(v[:, 2])
    return v


def _timed(fn, repeats: int):
    best = np.inf
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=10_000_000, help="direction pairs (default 10^7)")
    ap.add_argument("--chunk", type=int, default=1_000_000, help="pairs per chunk for gather / naive (memory)")
    ap.add_argument("--repeats", type=int, default=1, help="best of this many runs per method")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    n, chunk = int(args.n), int(args.chunk)

    basis = cached_default_basis("linear")
    k = basis.n_basis
    rng = np.random.default_rng(args.seed)
    wi, wo = _hemisphere(rng, n), _hemisphere(rng, n)
    coeffs = rng.uniform(0.0, 1.0, k)
    cores = os.cpu_count() or 1
    bounds = list(range(0, n, chunk)) + [n]

    # warm up every kernel (numba cache load / compile) on a small batch
    for interp in ("nearest", "trilinear"):
        basis.evaluate(coeffs, wi[:1000], wo[:1000], interpolation=interp)
        basis.gather(wi[:1000], wo[:1000], interpolation=interp)
    merl_index(wi[:1000], wo[:1000])

    # the naive layout: one separate 1D table per basis BRDF
    columns = [np.ascontiguousarray(basis.tables[:, j]) for j in range(k)]

    def naive():
        out = np.empty(n)
        for a, b in zip(bounds[:-1], bounds[1:]):
            idx = merl_index(wi[a:b], wo[a:b])
            acc = np.zeros(b - a)
            for j in range(k):
                acc += coeffs[j] * columns[j][idx]
            out[a:b] = acc
        return out

    def gather(interp, workers):
        def run():
            s = 0.0
            for a, b in zip(bounds[:-1], bounds[1:]):
                g = basis.gather(wi[a:b], wo[a:b], interpolation=interp, workers=workers)
                s += float(g[0, 0])
            return s
        return run

    rows = []
    t_naive, ref = _timed(naive, args.repeats)
    rows.append(("naive numpy: merl_index + 59 x 1D fancy-index gathers + weighted sum", 1, t_naive))
    for interp in ("nearest", "trilinear"):
        for workers in sorted({1, cores}):
            t, out = _timed(lambda: basis.evaluate(coeffs, wi, wo, interpolation=interp, workers=workers),
                            args.repeats)
            rows.append((f"fused evaluate, {interp} (gather + weighted sum)", workers, t))
            if interp == "nearest":
                err = float(np.max(np.abs(out - ref) / np.maximum(np.abs(ref), 1e-30)))
                assert err < 1e-5, f"fused and naive nearest disagree: {err}"
        t, _ = _timed(gather(interp, cores), args.repeats)
        rows.append((f"fused gather, {interp} ((N, 59) float32 out, chunks of {chunk:,})", cores, t))

    print(f"faceskin gather benchmark: N = {n:,} random upper-hemisphere pairs, {k} basis BRDFs "
          f"(table {basis.tables.nbytes / 2**20:.0f} MiB)")
    print(f"machine: {platform.processor() or platform.machine()}, {cores} cores, numpy {np.__version__}")
    print()
    print(f"| {'method':<78} | threads | seconds | Msamples/s | vs naive |")
    print(f"|{'-' * 80}|---------|---------|------------|----------|")
    for name, workers, t in rows:
        print(f"| {name:<78} | {workers:>7} | {t:7.2f} | {n / t / 1e6:10.2f} | {t_naive / t:7.2f}x |")


if __name__ == "__main__":
    main()
