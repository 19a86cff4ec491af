"""Ray-casting throughput: faceskin's RayCaster vs trimesh's Embree path, same rays, same run.

    .venv/bin/python benchmarks/raycast.py [--rays 1000000] [--triangles 100000] [--repeat 3]

Primary rays: one per pixel of a square dome camera (``faceskin.rig.dome``)
900 mm from a sphere of radius 100 mm tessellated into about ``--triangles``
triangles (a UV sphere), so most rays hit, as for a face filling the frame.
Rows:

* ``faceskin intersect``: ``RayCaster.intersect`` -> t, face, barycentrics
  (Embree 4's ``rtcIntersect1`` called from a numba kernel, plus the float64 refinement);
* ``faceskin trace``: the same plus position, shading normal, uv;
* ``faceskin occluded``: Embree's occlusion query (shadow rays, t_max = 2 m);
* ``faceskin camera_faces``: the same primary rays answered by the z-buffer rasteriser
  (``RayCaster.camera_faces``: the face of each pixel-centre ray);
* ``embreex run`` / ``embreex occluded``: the previous backend, embreex's
  ``EmbreeScene.run`` (its Cython loop over ``rtcIntersect1``), same scene and rays;
* ``shadows: ...``: segments from every hit point (lifted 0.02 mm) to a point
  light, in image order: ``RayCaster.occluded`` (single rays), the renderer's
  way (16 consecutive rays per ``rtcOccluded16`` packet, from a numba kernel),
  and embreex's OCCLUDED query.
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
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh as EmbreexTriangleMesh
from trimesh.ray.ray_pyembree import RayMeshIntersector

from faceskin.geometry import embree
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
    rc1.scene, rc2.scene  # the Embree scenes are built on first use
    build_ours = (time.perf_counter() - t0) / 2
    t0 = time.perf_counter()
    tri = RayMeshIntersector(trimesh.Trimesh(mesh.vertices, mesh.faces, process=False))
    tri.intersects_first(o[:1], d[:1])  # builds trimesh's scene
    build_trimesh = time.perf_counter() - t0

    rc1.intersect(o[:10], d[:10])  # compile / load the kernels
    rc1.occluded(o[:10], d[:10], 1.0)
    sec, (t, face, bary) = _best(lambda: rc1.intersect(o, d), args.repeat)
    ref_face = face
    rows.append(("faceskin intersect (1 thread)", sec, face))
    sec, (_, face2, _) = _best(lambda: rc2.intersect(o, d), args.repeat)
    rows.append(("faceskin intersect (2 threads)", sec, face2))
    sec, hits = _best(lambda: rc1.trace(o, d), args.repeat)
    rows.append(("faceskin trace (1 thread)", sec, hits.face))
    sec, occ = _best(lambda: rc1.occluded(o, d, 2000.0), args.repeat)
    rows.append(("faceskin occluded (1 thread)", sec, np.where(occ, ref_face, -1)))
    if cam.width * cam.height == n_rays:
        rc1.camera_faces(cam)
        sec, f_raster = _best(lambda: rc1.camera_faces(cam), args.repeat)
        rows.append(("faceskin camera_faces (1 thread)", sec, f_raster.astype(np.int64)))
        sec, f_raster2 = _best(lambda: rc2.camera_faces(cam), args.repeat)
        rows.append(("faceskin camera_faces (2 threads)", sec, f_raster2.astype(np.int64)))

    es = rtcore_scene.EmbreeScene(robust=True)
    EmbreexTriangleMesh(scene=es, vertices=(mesh.vertices - rc1.shift).astype(np.float32),
                        indices=mesh.faces.astype(np.int32))
    o32, d32 = (o - rc1.shift).astype(np.float32), d.astype(np.float32)
    es.run(o32[:1], d32[:1])
    sec, res = _best(lambda: es.run(o32, d32, output=True), args.repeat)
    rows.append(("embreex run (previous backend)", sec, res["primID"].astype(np.int64)))
    far = np.full(n_rays, 2000.0, np.float32)
    sec, occ_x = _best(lambda: es.run(o32, d32, dists=far.copy(), query="OCCLUDED"), args.repeat)
    rows.append(("embreex occluded", sec, np.where(occ_x != -1, ref_face, -1)))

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

    # shadow segments from the hit points to a point light up and to the side of the camera
    light = cam.center + np.array([600.0, 500.0, 0.0])
    hit = ref_face >= 0
    p = o[hit] + t[hit, None] * d[hit]
    n_f = mesh.face_normals()[ref_face[hit]]
    n_f = np.where((np.einsum("ij,ij->i", n_f, -d[hit]) < 0)[:, None], -n_f, n_f)
    so = p + 0.02 * n_f
    seg = light - so
    seg_len = np.linalg.norm(seg, axis=1)
    seg_dir = seg / seg_len[:, None]
    shadow_rows = []
    sec, occ_e = _best(lambda: rc1.occluded(so, seg_dir, seg_len - 1e-4, epsilon_mm=0.0), args.repeat)
    shadow_rows.append(("shadows: RayCaster.occluded (1 thread)", sec, occ_e))
    so32 = np.ascontiguousarray((so - rc1.shift).astype(np.float32))
    sd32 = np.ascontiguousarray(seg_dir.astype(np.float32))
    far32 = (seg_len - 1e-4).astype(np.float32)
    occ_p = np.empty(so.shape[0], bool)
    fns, handle = rc1.scene.functions, rc1.scene.handle
    embree.occluded_packets(fns, handle, so32[:16], sd32[:16], far32[:16], occ_p[:16])  # compile
    sec, _ = _best(lambda: embree.occluded_packets(fns, handle, so32, sd32, far32, occ_p), args.repeat)
    shadow_rows.append(("shadows: 16-ray packets (1 thread)", sec, occ_p.copy()))
    sec, occ_x = _best(lambda: es.run(so32, sd32, dists=far32.copy(), query="OCCLUDED") != -1, args.repeat)
    shadow_rows.append(("shadows: embreex occluded", sec, occ_x))

    print(f"scene build: faceskin {build_ours * 1e3:.0f} ms, trimesh {build_trimesh * 1e3:.0f} ms")
    print(f"{'path':36s} {'time (s)':>9s} {'Mrays/s':>8s} {'hit %':>6s} {'same face as faceskin %':>24s}")
    for name, sec, f in rows:
        same = 100.0 * np.mean(f == ref_face)
        print(f"{name:36s} {sec:9.3f} {n_rays / sec / 1e6:8.2f} {100.0 * np.mean(f >= 0):6.1f} {same:24.2f}")
    print(f"{'shadow segments':36s} {'time (s)':>9s} {'Mseg/s':>8s} {'occl %':>6s} {'same as Embree %':>24s}")
    for name, sec, occ in shadow_rows:
        same = 100.0 * np.mean(occ == occ_e)
        print(f"{name:36s} {sec:9.3f} {occ.size / sec / 1e6:8.2f} {100.0 * np.mean(occ):6.1f} {same:24.2f}")


if __name__ == "__main__":
    main()
