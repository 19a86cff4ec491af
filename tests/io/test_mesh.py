"""PLY / OBJ meshes with uvs (faceskin.io.mesh), on synthetic meshes and the real head scan."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from faceskin.errors import FileFormatError, InputError, MissingFileError
from faceskin.io.mesh import read_mesh, write_mesh
from faceskin.model.mesh import TriMesh


def _parse_obj(path):
    """Independent minimal OBJ parse: v, vt and triangle corners (v/vt/vn)."""
    v, vt, corners = [], [], []
    with open(path) as fh:
        for line in fh:
            tok = line.split()
            if not tok:
                continue
            if tok[0] == "v":
                v.append([float(x) for x in tok[1:4]])
            elif tok[0] == "vt":
                vt.append([float(x) for x in tok[1:3]])
            elif tok[0] == "f":
                corners.append([[int(i) for i in c.split("/")[:2]] for c in tok[1:]])
    return np.array(v), np.array(vt), np.array(corners) - 1  # (F, 3, 2) 0-based (v, vt)


def test_head_scan_counts_and_corners(head_obj):
    v, vt, corners = _parse_obj(head_obj)
    assert (len(v), len(vt), len(corners)) == (8844, 9218, 17684)
    mesh = read_mesh(head_obj)
    # vertices are split at uv seams: one per distinct (v, vt) pair used by the faces
    n_pairs = len({(a, b) for a, b in corners.reshape(-1, 2)})
    assert n_pairs == 9223
    assert (mesh.n_vertices, mesh.n_faces) == (9223, 17684)
    assert mesh.vertices.dtype == np.float64 and mesh.faces.dtype == np.int64
    # every triangle corner has the file's position and the file's uv with v flipped
    np.testing.assert_array_equal(mesh.vertices[mesh.faces], v[corners[..., 0]])
    uv_file = vt[corners[..., 1]]
    np.testing.assert_array_equal(mesh.uvs[mesh.faces][..., 0], uv_file[..., 0])
    np.testing.assert_array_equal(mesh.uvs[mesh.faces][..., 1], 1.0 - uv_file[..., 1])
    assert mesh.uvs.min() >= 0.0 and mesh.uvs.max() <= 1.0
    # world frame of ARCHITECTURE.md (+y up, the face looks towards +z): the frontmost
    # point (nose tip) is on the symmetry plane, above the centre
    tip = mesh.vertices[np.argmax(mesh.vertices[:, 2])]
    assert abs(tip[0]) < 0.02 * np.ptp(mesh.vertices[:, 0]) and tip[1] > 0
    # counter-clockwise seen from outside: positive signed volume (divergence theorem)
    tri = mesh.vertices[mesh.faces]
    assert np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6 > 0


def test_head_scan_scale_to_mm(head_obj):
    raw = read_mesh(head_obj)
    mm = read_mesh(head_obj, scale=53.0)
    np.testing.assert_array_equal(mm.vertices, raw.vertices * 53.0)
    np.testing.assert_array_equal(mm.faces, raw.faces)
    np.testing.assert_array_equal(mm.uvs, raw.uvs)
    height = np.ptp(mm.vertices[:, 1])
    assert 300 < height < 500  # the scan includes neck and shoulders: ~8 units of ~53 mm


def test_head_scan_ply_round_trip_is_bit_exact(head_obj, tmp_path):
    mesh = read_mesh(head_obj, scale=53.0)
    write_mesh(tmp_path / "head.ply", mesh)
    back = read_mesh(tmp_path / "head.ply")
    np.testing.assert_array_equal(back.vertices, mesh.vertices)
    np.testing.assert_array_equal(back.faces, mesh.faces)
    np.testing.assert_array_equal(back.uvs, mesh.uvs)
    assert back.name == "head"


def _random_mesh(rng, n=400, f=700, uvs=True) -> TriMesh:
    verts = rng.normal(scale=80.0, size=(n, 3))
    faces = rng.integers(0, n, size=(f, 3))
    uv = None
    if uvs:
        uv = rng.random((n, 2))
        # values whose v does not survive 1 - (1 - v) in float64
        m = min(n, 61)
        uv[: m - 11, 1] = rng.random(m - 11) * 0.37 + 1e-3 * np.pi
        uv[m - 11 : m - 1, 1] = rng.random(10) * 1e-20
        uv[m - 1, :] = [0.0, 1.0]
    return TriMesh(verts, faces, uv)


def test_ply_round_trip_bit_exact_uvs(tmp_path):
    mesh = _random_mesh(np.random.default_rng(7))
    naive = 1.0 - (1.0 - mesh.uvs[:, 1])
    assert (naive != mesh.uvs[:, 1]).sum() >= 20  # the flip alone would lose bits here
    write_mesh(tmp_path / "m.ply", mesh)
    back = read_mesh(tmp_path / "m.ply")
    np.testing.assert_array_equal(back.vertices, mesh.vertices)
    np.testing.assert_array_equal(back.faces, mesh.faces)
    np.testing.assert_array_equal(back.uvs.view(np.uint64), mesh.uvs.view(np.uint64))


def test_ply_is_standard_for_other_tools(tmp_path):
    """trimesh (another reader) sees the same positions and s, t = (u, 1 - v)."""
    mesh = _random_mesh(np.random.default_rng(8))
    write_mesh(tmp_path / "m.ply", mesh)
    other = trimesh.load(tmp_path / "m.ply", process=False, fix_texture=False)
    np.testing.assert_array_equal(other.vertices, mesh.vertices)
    np.testing.assert_array_equal(other.faces, mesh.faces)
    raw = other.metadata["_ply_raw"]["vertex"]["data"]
    np.testing.assert_array_equal(raw["s"], mesh.uvs[:, 0])
    np.testing.assert_allclose(raw["t"], 1.0 - mesh.uvs[:, 1], rtol=0, atol=2.3e-16)
    head = (tmp_path / "m.ply").read_bytes()[:400]
    assert b"format binary_little_endian 1.0" in head and b"property double x" in head


def test_obj_round_trip(tmp_path):
    mesh = _random_mesh(np.random.default_rng(9))
    write_mesh(tmp_path / "m.obj", mesh, scale=0.5)
    back = read_mesh(tmp_path / "m.obj", scale=2.0)
    # trimesh reorders vertices by first use; compare per corner
    np.testing.assert_array_equal(back.vertices[back.faces], mesh.vertices[mesh.faces])
    # OBJ has no residual field: v may lose one ulp in the flip
    np.testing.assert_allclose(back.uvs[back.faces], mesh.uvs[mesh.faces], rtol=0, atol=2.3e-16)


def test_no_uvs_round_trip(tmp_path):
    mesh = _random_mesh(np.random.default_rng(10), uvs=False)
    for ext in ("ply", "obj"):
        write_mesh(tmp_path / f"m.{ext}", mesh)
        back = read_mesh(tmp_path / f"m.{ext}")
        assert back.uvs is None
        np.testing.assert_array_equal(back.vertices[back.faces], mesh.vertices[mesh.faces])


def test_foreign_ascii_ply_with_texture_u_v(tmp_path):
    p = tmp_path / "a.ply"
    p.write_text(
        "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
        "property float texture_u\nproperty float texture_v\nelement face 1\nproperty list uchar int vertex_indices\n"
        "end_header\n0 0 0 0 0\n1 0 0 1 0\n1 1 0 1 1\n0 1 0 0 1\n4 0 1 2 3\n"
    )
    mesh = read_mesh(p)
    assert mesh.n_faces == 2  # the quad is triangulated
    np.testing.assert_allclose(mesh.face_areas().sum(), 1.0)
    np.testing.assert_array_equal(mesh.uvs, [[0, 1], [1, 1], [1, 0], [0, 0]])  # v flipped


def test_obj_quads_and_negative_indices(tmp_path):
    p = tmp_path / "q.obj"
    p.write_text("v 0 0 0\nv 2 0 0\nv 2 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf -4/-4 -3/-3 -2/-2 -1/-1\n")
    mesh = read_mesh(p)
    assert mesh.n_faces == 2
    np.testing.assert_allclose(mesh.face_areas().sum(), 2.0)
    np.testing.assert_allclose(mesh.face_normals(), [[0, 0, 1], [0, 0, 1]])
    # uv (file) (1, 1) at position (2, 1, 0) -> ours (1, 0)
    k = np.nonzero((mesh.vertices == [2, 1, 0]).all(axis=1))[0]
    np.testing.assert_array_equal(mesh.uvs[k], [[1.0, 0.0]] * len(k))


BAD_OBJS = {
    "empty.obj": ("", "empty mesh"),
    "garbage.obj": ("this is not a mesh\n", "empty mesh"),
    "noface.obj": ("v 0 0 0\nv 1 0 0\nv 0 1 0\n", "(empty mesh|no triangles)"),
    "nan.obj": ("v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n", "NaN/Inf coordinates"),
    "range.obj": ("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 5\n", "out of range"),
}


@pytest.mark.parametrize("name", sorted(BAD_OBJS))
def test_bad_obj_files(tmp_path, name):
    text, problem = BAD_OBJS[name]
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(FileFormatError, match=rf"{name}: .*{problem}"):
        read_mesh(p)


def _ply_bytes(n_vertices, faces, *, uv=True, vertex_values=None):
    props = "xyz" + ("st" if uv else "")
    lines = ["ply", "format binary_little_endian 1.0", f"element vertex {n_vertices}"]
    lines += [f"property double {c}" for c in props]
    lines += [f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    vd = np.zeros((n_vertices, len(props))) if vertex_values is None else vertex_values
    fd = np.zeros(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    fd["n"], fd["i"] = 3, faces
    return ("\n".join(lines) + "\n").encode() + vd.astype("<f8").tobytes() + fd.tobytes()


@pytest.mark.parametrize("uv", [True, False])
def test_bad_ply_files(tmp_path, uv):
    rng = np.random.default_rng(11)
    values = rng.random((4, 5 if uv else 3))
    p = tmp_path / "range.ply"
    p.write_bytes(_ply_bytes(4, [[0, 1, 2], [1, 2, 7]], uv=uv, vertex_values=values))
    with pytest.raises(FileFormatError, match="range.ply: .*out of range"):
        read_mesh(p)
    values[2, 1] = np.inf
    p = tmp_path / "inf.ply"
    p.write_bytes(_ply_bytes(4, [[0, 1, 2]], uv=uv, vertex_values=values))
    with pytest.raises(FileFormatError, match="inf.ply: 1 vertices have NaN/Inf"):
        read_mesh(p)
    good = _ply_bytes(4, [[0, 1, 2]], uv=uv, vertex_values=rng.random((4, 5 if uv else 3)))
    p = tmp_path / "cut.ply"
    p.write_bytes(good[: len(good) - 30])
    with pytest.raises(FileFormatError, match="cut.ply"):
        read_mesh(p)


def test_missing_and_unsupported(tmp_path):
    with pytest.raises(MissingFileError, match="nope.ply: no such file"):
        read_mesh(tmp_path / "nope.ply")
    (tmp_path / "m.stl").write_text("solid x\nendsolid x\n")
    with pytest.raises(FileFormatError, match="m.stl: unsupported mesh format"):
        read_mesh(tmp_path / "m.stl")


def test_write_rejects_bad_meshes(tmp_path):
    rng = np.random.default_rng(12)
    good = _random_mesh(rng, n=20, f=5)
    cases = {
        "out of range": TriMesh(good.vertices, np.array([[0, 1, 20]]), good.uvs),
        "NaN/Inf coordinates": TriMesh(np.where(np.arange(20)[:, None] == 3, np.nan, good.vertices), good.faces, good.uvs),
        "NaN/Inf uvs": TriMesh(good.vertices, good.faces, np.full((20, 2), np.nan)),
        "uvs must be": TriMesh(good.vertices, good.faces, np.zeros((19, 2))),
        "no triangles": TriMesh(good.vertices, np.zeros((0, 3)), good.uvs),
    }
    for problem, mesh in cases.items():
        with pytest.raises(InputError, match=f"m.ply: .*{problem}"):
            write_mesh(tmp_path / "m.ply", mesh)
    with pytest.raises(InputError, match="unsupported mesh format"):
        write_mesh(tmp_path / "m.stl", good)
    assert list(tmp_path.iterdir()) == []
