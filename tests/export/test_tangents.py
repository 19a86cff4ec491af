"""Tangent frames and the tangent-space normal map: unit, orthogonal, glTF's handedness, an exact round trip."""

import numpy as np
import pytest

from faceskin.export.tangents import (object_from_tangent_normals, tangent_frames_at_texels, tangent_space_normal_map,
                                      vertex_tangents)
from faceskin.model.mesh import TriMesh


def _quad(flip_u=False):
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    # glTF uvs: v runs down the image, so the top edge (y = 1) has v = 0
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], float)
    if flip_u:
        uv[:, 0] = 1 - uv[:, 0]
    return TriMesh(v, np.array([[0, 1, 2], [0, 2, 3]]), uv)


def test_plane_tangent_along_u_and_bitangent_up_the_image():
    t = vertex_tangents(_quad())
    assert np.allclose(t[:, :3], [1, 0, 0]) and np.allclose(t[:, 3], 1.0)
    # B = w N x T = +y = -dp/dv (v runs down the image): the normal map's green channel points up
    n = np.array([0, 0, 1.0])
    assert np.allclose(t[0, 3] * np.cross(n, t[0, :3]), [0, 1, 0])


def test_mirrored_uvs_flip_the_handedness():
    t = vertex_tangents(_quad(flip_u=True))
    assert np.allclose(t[:, :3], [-1, 0, 0]) and np.allclose(t[:, 3], -1.0)
    assert np.allclose(t[0, 3] * np.cross([0, 0, 1.0], t[0, :3]), [0, 1, 0])


def test_subject_tangents_unit_and_orthogonal(subject_maps):
    t, n = subject_maps.vertex_tangents, subject_maps.vertex_normals
    assert np.allclose(np.linalg.norm(t[:, :3], axis=1), 1.0, atol=1e-9)
    assert np.abs(np.sum(t[:, :3] * n, axis=1)).max() < 1e-9
    assert set(np.unique(t[:, 3])) <= {-1.0, 1.0}


def test_tilted_normal_on_a_plane():
    mesh = _quad()
    nm = np.zeros((8, 8, 3))
    nm[...] = [np.sin(0.3), 0.0, np.cos(0.3)]
    nt = tangent_space_normal_map(mesh, nm)
    assert np.allclose(nt, [np.sin(0.3), 0.0, np.cos(0.3)], atol=1e-9)


def test_round_trip_through_8_bit(subject, subject_maps):
    frames, covered = tangent_frames_at_texels(subject.mesh, subject.size, subject_maps.vertex_normals,
                                               subject_maps.vertex_tangents)
    code = np.rint((subject_maps.normal_tangent + 1.0) * 127.5) / 255.0  # what the PNG holds
    back = object_from_tangent_normals(frames[covered], 2.0 * code[covered] - 1.0)
    n = subject.normal[covered] / np.linalg.norm(subject.normal[covered], axis=1, keepdims=True)
    angle = np.degrees(np.arccos(np.clip(np.sum(back * n, axis=1), -1.0, 1.0)))
    # measured: median 0.18 deg, max 0.32 deg (8-bit quantisation of the tangent-space map); bounds 2x
    assert np.median(angle) < 0.36
    assert angle.max() < 0.65
    # without quantisation the round trip is exact up to the float32 map (measured max 0.012 deg)
    exact = object_from_tangent_normals(frames[covered], subject_maps.normal_tangent[covered])
    assert np.degrees(np.arccos(np.clip(np.sum(exact * n, axis=1), -1, 1))).max() < 0.03
