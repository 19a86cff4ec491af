"""Benchmark: faces through the real path (subject -> dome capture -> fit), serially and on a Dask LocalCluster.

``faceskin.experiments.faces.build_faces`` with the population build's
defaults (1024^2 ground-truth maps, 16 cameras x 150 lights at 256^2, maps
fitted at 256^2, k = 4, the paper's fit order). Prints, per face, the stage
times (subject, capture, fit) and the whole; with ``--cluster`` the same
faces are built again on a ``LocalCluster`` (``"processes:N"``) into another
folder and every file of every bundle is compared byte for byte. The
projection to a database (87 faces, PAPER.md §6) is the serial time per face
times 87.

Usage::

    python benchmarks/faces.py --faces 1                    # one face, serially
    python benchmarks/faces.py --faces 2 --cluster 2        # two faces, then the same on 2 worker processes
"""

from __future__ import annotations

import argparse
import filecmp
import resource
import shutil
import time
from pathlib import Path


def _specs(n: int):
    from faceskin.experiments.faces import FaceSpec
    from faceskin.synth.traits import Traits

    kinds = [Traits(31, "male", "caucasian"), Traits(45, "female", "asian"), Traits(24, "female", "V"),
             Traits(62, "male", "asian-subcontinental")]
    return [FaceSpec(f"face{i:03d}", kinds[i % len(kinds)], seed=4242 + i) for i in range(n)]


def _same_tree(a: Path, b: Path) -> tuple[int, list]:
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    other = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    differ = [str(f) for f in files if not filecmp.cmp(a / f, b / f, shallow=False)] if files == other else ["(file lists differ)"]
    return len(files), differ


def main() -> None:
    from faceskin.experiments.faces import FaceBuildOptions, build_faces

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faces", type=int, default=1)
    ap.add_argument("--cluster", type=int, default=0, help="also build on a LocalCluster of N worker processes")
    ap.add_argument("--work", type=Path, default=Path("/tmp/faceskin-bench-faces"))
    ap.add_argument("--image-size", type=int, default=256)
    ap.add_argument("--fit-size", type=int, default=256)
    args = ap.parse_args()

    opts = FaceBuildOptions(image_size=args.image_size, fit_size=args.fit_size, resume=False)
    specs = _specs(args.faces)
    serial = args.work / "serial"
    shutil.rmtree(args.work, ignore_errors=True)
    t0 = time.perf_counter()
    recs = build_faces(specs, serial, opts, scheduler=None)
    wall = time.perf_counter() - t0
    print(f"\n{len(specs)} face(s), serial, {wall:.1f} s ({wall / len(specs):.1f} s a face; 87 faces: "
          f"{87 * wall / len(specs) / 3600:.2f} h); peak RSS "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20:.2f} GiB")
    print("| face | traits | subject s | capture s | fit s | total s |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for r in recs:
        t = r.timings
        print(f"| {r.face_id} | {r.traits.age} {r.traits.gender} {r.traits.skin_type} | {t['subject']:.1f} | "
              f"{t['capture']:.1f} | {t['fit']:.1f} | {sum(t.values()):.1f} |")
    if args.cluster:
        dask_root = args.work / "cluster"
        t0 = time.perf_counter()
        build_faces(specs, dask_root, opts, scheduler=f"processes:{args.cluster}")
        wall_c = time.perf_counter() - t0
        print(f"\nLocalCluster of {args.cluster} processes: {wall_c:.1f} s (serial {wall:.1f} s, "
              f"ratio {wall / wall_c:.2f}x)")
        for r in recs:
            n, differ = _same_tree(serial / "faces" / r.face_id, dask_root / "faces" / r.face_id)
            print(f"{r.face_id}: {n} files, {'byte-identical' if not differ else 'DIFFER: ' + ', '.join(differ)}")


if __name__ == "__main__":
    main()
