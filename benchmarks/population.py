"""Benchmark: the population issue's measured claims, on databases built by ``faceskin population build``.

Each part analyses databases with :func:`faceskin.experiments.population_analysis.analyze_database`
(what ``faceskin analyze`` runs) and prints a table:

(a) ``--fitted DB --truth DB``: Table 2 (mean sigma_tr per site and channel)
    from the models fitted from captures against the same faces' ground
    truth: the largest relative difference of a mean (the claim: <= 5 %).
(b) ``--a DB --b DB``: the NMF error curves' level-off k of one face (the
    first of A), of dataset A and of dataset B (the paper: 4, 6, >= 8; the
    claim: one face < A < B).
(c) ``--inclusive DB``: leave-one-out nearest-centroid accuracy of the
    Fitzpatrick group (I-II, III-IV, V-VI) in H-PCA space (the claim: >= 90 %).
(d) ``--time DB``: the wall time of the whole analysis of a database (the
    claim: 87 faces from ground truth at 1024^2 in <= 10 min on 2 cores).

The databases of the figures in ``benchmarks/README.md``::

    faceskin population build B24cap --dataset B --faces 24 --size 512 --via capture \\
        --image-size 128 --lights 40 --cameras 8 --fit-size 128
    faceskin population build B24gt  --dataset B --faces 24 --size 512 --via ground-truth
    faceskin population build A7cap  --dataset A --size 512 --via capture \\
        --image-size 128 --lights 40 --cameras 8 --fit-size 128
    faceskin population build inc42gt --dataset inclusive --size 512 --via ground-truth
    faceskin population build B87gt  --dataset B --size 1024 --via ground-truth

    python benchmarks/population.py --fitted B24cap --truth B24gt --a A7cap --b B24cap \\
        --inclusive inc42gt --time B87gt
"""

from __future__ import annotations

import argparse
import time


from faceskin.experiments.population_analysis import AnalysisOptions, analyze_database


def _analyze(db, **kw):
    t = time.perf_counter()
    res = analyze_database(db, AnalysisOptions(progress=False, **kw))
    return res, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fitted")
    ap.add_argument("--truth")
    ap.add_argument("--a")
    ap.add_argument("--b")
    ap.add_argument("--inclusive")
    ap.add_argument("--time")
    args = ap.parse_args()
    rows = []
    cache = {}

    def get(db):
        if db not in cache:
            cache[db] = _analyze(db)
        return cache[db]

    if args.fitted and args.truth:
        fit, t_fit = get(args.fitted)
        tru, t_tru = get(args.truth)
        worst = (0.0, "")
        print("Table 2, mean sigma_tr (mm^-1): fitted / truth / relative difference")
        for site, tf in fit.translucency["table2"].items():
            tt = tru.translucency["table2"][site]
            for j, ch in enumerate("RGB"):
                a, b = tf["mean"][j], tt["mean"][j]
                d = (a - b) / b
                print(f"  {site:9s} {ch}: {a:.4f} / {b:.4f} / {100 * d:+.2f} %  (var {tf['var'][j]:.4f} / "
                      f"{tt['var'][j]:.4f})")
                if abs(d) > abs(worst[0]):
                    worst = (d, f"{site} {ch}")
        rows.append(("Table 2 means, fitted vs truth: largest |difference|",
                     f"{100 * abs(worst[0]):.2f} % ({worst[1]}); {len(fit.face_ids)} faces", "<= 5 %"))
        rows.append(("analysis time (fitted / truth)", f"{t_fit:.0f} s / {t_tru:.0f} s", ""))
    if args.a and args.b:
        ra, _ = get(args.a)
        rb, _ = get(args.b)
        one = next(c for k, c in ra.brdf["nmf_curves"].items() if k.startswith("one face"))
        ka = ra.brdf["nmf_curves"]["database"]["level_off_k"]
        kb = rb.brdf["nmf_curves"]["database"]["level_off_k"]
        for label, c in (("one face", one), ("A", ra.brdf["nmf_curves"]["database"]),
                         ("B", rb.brdf["nmf_curves"]["database"])):
            print(f"NMF relative error, {label}: " + ", ".join(f"k={k}: {e:.4f}" for k, e in
                                                              zip(c["ks"], c["relative_error"])))
        rows.append(("NMF level-off k: one face / A / B", f"{one['level_off_k']} / {ka} / {kb}",
                     "one < A < B (paper 4 / 6 / >= 8)"))
    if args.inclusive:
        ri, t_i = get(args.inclusive)
        cls = ri.albedo["classification"]
        rows.append(("Fitzpatrick group, nearest centroid in H-PCA, leave-one-out",
                     f"{100 * cls['accuracy']:.1f} % of {cls['n_faces']} faces", ">= 90 %"))
    if args.time:
        rt, t = _analyze(args.time)
        rows.append((f"analysis of {len(rt.face_ids)} faces at {rt.meta['map_size']}^2",
                     f"{t / 60:.1f} min", "<= 10 min (87 faces, 1024^2, 2 cores)"))
    width = max(len(r[0]) for r in rows) if rows else 0
    print()
    for name, value, claim in rows:
        print(f"{name:{width}s}  {value:32s}  {claim}")
    if not rows:
        ap.error("nothing to measure: give --fitted/--truth, --a/--b, --inclusive or --time")


if __name__ == "__main__":
    main()
