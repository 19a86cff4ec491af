"""Ray-casting throughput: faceskin's RayCaster vs trimesh's Embree path, same rays, same run.

    .venv/bin/python benchmarks/raycast.py [--rays 1000000] [--triangles 100000] [--repeat 3]

Primary rays: one per pixel of a square dome camera (``faceskin.rig.dome``)
900 mm from a sphere of radius 100 mm tessellated into about ``--triangles``
triangles (a UV sphere), so most rays hit, as for a face filling the frame.
Rows:

* ``faceskin intersect``: ``RayCaster.intersect`` -> t, face, barycentrics
  (embreex ``EmbreeScene.run(output=True)`` plus the float64 refinement);
* ``faceskin trace``: the same plus position, shading normal, uv;
* ``faceskin occluded``: Embree's occlusion query (shadow rays, t_max = 2 m);
* ``trimesh intersects_first``: ``trimesh.ray.ray_pyembree`` face ids only;
* ``trimesh intersects_location``: trimesh's default query for hit points
  (``mesh.ray.intersects_location(..., multiple_hits=False)``) plus
  ``points_to_barycentric`` to get the same information as ``intersect``;
* ``trimesh intersects_any``: trimesh's any-hit answer (a first-hit query).

Each time is the best of ``--repeat`` runs (scene build excluded, reported apart).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import trimesh
from trimesh.ray.ray_pyembree import RayMeshIntersector

from faceskin.geometry.raycast import RayCaster
from faceskin.model.mesh import TriMesh
from faceskin.rig.dome import dome_cameras


def _best(fn, repeat):
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rays", type=int, default=1_000_000)
    ap.add_argument("--triangles", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()

    # UV sphere with ~args.triangles faces: trimesh's count=[n, n] gives about 4 n^2 triangles
    n = int(np.ceil(np.sqrt(args.triangles / 4.0)))
    tm = trimesh.creation.uv_sphere(radius=100.0, count=[n, n])
    mesh = TriMesh(tm.vertices, tm.faces, uvs=np.asarray(tm.vertices[:, :2]) / 200.0 + 0.5, name="sphere")
    side = int(np.ceil(np.sqrt(args.rays)))
    cam = dome_cameras(1, 900.0, width=side, height=side, elevations_deg=(0.0,))[0]
    o, d = cam.pixel_rays()
    o, d = o[: args.rays], d[: args.rays]
    n_rays = o.shape[0]
    print(f"mesh: {mesh.n_faces} triangles, {mesh.n_vertices} vertices; rays: {n_rays}")

    rows = []
    t0 = time.perf_counter()
    rc1 = RayCaster(mesh, n_threads=1)
    rc2 = RayCaster(mesh, n_threads=2)
    build_ours = (time.perf_counter() - t0) / 2
    t0 = time.perf_counter()
    tri = RayMeshIntersector(trimesh.Trimesh(mesh.vertices, mesh.faces, process=False))
    tri.intersects_first(o[:1], d[:1])  # builds trimesh's scene
    build_trimesh = time.perf_counter() - t0

    sec, (t, face, bary) = _best(lambda: rc1.intersect(o, d), args.repeat)
    ref_face = face
    rows.append(("faceskin intersect (1 thread)", sec, face))
    sec, (_, face2, _) = _best(lambda: rc2.intersect(o, d), args.repeat)
    rows.append(("faceskin intersect (2 threads)", sec, face2))
    sec, hits = _best(lambda: rc1.trace(o, d), args.repeat)
    rows.append(("faceskin trace (1 thread)", sec, hits.face))
    sec, occ = _best(lambda: rc1.occluded(o, d, 2000.0), args.repeat)
    rows.append(("faceskin occluded (1 thread)", sec, np.where(occ, ref_face, -1)))

    sec, f_tm = _best(lambda: tri.intersects_first(o, d), args.repeat)
    rows.append(("trimesh intersects_first", sec, f_tm))

    def trimesh_location():
        loc, ray_idx, tri_idx = tri.intersects_location(o, d, multiple_hits=False)
        bary_tm = trimesh.triangles.points_to_barycentric(tm.triangles[tri_idx], loc)
        out = np.full(n_rays, -1)
        out[ray_idx] = tri_idx
        return out, bary_tm

    sec, (f_loc, _) = _best(trimesh_location, args.repeat)
    rows.append(("trimesh intersects_location+bary", sec, f_loc))
    sec, any_tm = _best(lambda: tri.intersects_any(o, d), args.repeat)
    rows.append(("trimesh intersects_any", sec, np.where(any_tm, ref_face, -1)))

    print(f"scene build: faceskin {build_ours * 1e3:.0f} ms, trimesh {build_trimesh * 1e3:.0f} ms")
    print(f"{'path':36s} {'time (s)':>9s} {'Mrays/s':>8s} {'hit %':>6s} {'same face as faceskin %':>24s}")
    for name, sec, f in rows:
        same = 100.0 * np.mean(f == ref_face)
        print(f"{name:36s} {sec:9.3f} {n_rays / sec / 1e6:8.2f} {100.0 * np.mean(f >= 0):6.1f} {same:24.2f}")


if __name__ == "__main__":
    main()
