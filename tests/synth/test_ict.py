"""The ICT Face Model Light as faceskin meshes: one topology and one uv atlas for every identity."""

import numpy as np
import pytest

from faceskin.errors import InputError, MissingFileError
from faceskin.synth.ict import ATLAS, ict_face, identity_weights, load_ict


def test_every_identity_shares_topology_and_atlas():
    m = load_ict()
    assert m.neutral.shape == (11657, 3) and m.faces.shape == (22288, 3) and m.modes.shape == (100, 11248, 3)
    a, b = ict_face(seed=1), ict_face(seed=2)
    np.testing.assert_array_equal(a.faces, b.faces)
    np.testing.assert_array_equal(a.uvs, b.uvs)
    assert (a.uvs >= 0).all() and (a.uvs < 1).all()
    # the two islands land in their own parts of the atlas, without overlap, and no triangle spans both
    (fu, fv, fs), (hu, hv, hs) = ATLAS
    head = a.uvs[:, 0] >= hu
    assert (a.uvs[~head, 0] < fu + fs).all() and (a.uvs[~head, 1] >= fv).all()
    assert (a.uvs[head, 1] < hv + hs).all() and 0.1 < head.mean() < 0.5
    assert (head[a.faces].all(axis=1) | ~head[a.faces].any(axis=1)).all()
    # seam copies of one model vertex move together
    same = m.source_index == m.source_index[np.flatnonzero(np.bincount(m.source_index) > 1)[0]]
    assert same.sum() > 1 and np.ptp(a.vertices[same], axis=0).max() == 0.0


def test_identities_are_the_model_s_linear_combinations():
    m = load_ict()
    np.testing.assert_array_equal(ict_face().vertices, m.neutral)
    w = identity_weights(7)
    np.testing.assert_array_equal(w, np.random.default_rng(7).standard_normal(100))
    np.testing.assert_array_equal(ict_face(seed=7).vertices, ict_face(w).vertices)
    one = ict_face([1.0]).vertices - m.neutral  # mode 0: RMS offset 4.7 mm (the data's README)
    assert np.sqrt(np.mean(np.sum(m.modes[0].astype(np.float64) ** 2, axis=1))) == pytest.approx(4.7, abs=0.1)
    np.testing.assert_allclose(one, m.modes[0][m.source_index], atol=1e-6)
    assert np.abs(ict_face(seed=1).vertices - ict_face(seed=2).vertices).max() > 1.0  # mm
    # the face looks towards +z: the nose tip (Multi-PIE landmark 30) stands out furthest of the face
    tip = m.split_vertices(m.landmarks["multi_pie_68"])[30]
    face = m.source_index <= m.landmarks["regions"]["face_narrow"][1]
    assert m.neutral[tip, 2] >= np.percentile(m.neutral[face, 2], 99.5)


def test_bad_input(tmp_path):
    with pytest.raises(InputError, match="not both"):
        ict_face([0.5], seed=1)
    with pytest.raises(InputError, match="at most 100"):
        ict_face(np.zeros(101))
    with pytest.raises(InputError, match="n_modes"):
        identity_weights(0, 101)
    with pytest.raises(MissingFileError, match="neutral.obj"):
        load_ict(tmp_path)


def _uv_of(mesh, point):
    """The uv of the mesh vertex nearest ``point`` (landmarks lie on the surface)."""
    return mesh.uvs[int(np.argmin(np.linalg.norm(mesh.vertices - point, axis=1)))]


def test_landmarks_are_anatomical_and_sit_on_the_same_texels_for_every_identity():
    from faceskin.geometry.subdivision import loop_subdivide
    from faceskin.synth.face import LANDMARK_NAMES
    from faceskin.synth.ict import ict_face, ict_landmarks

    uvs = []
    for seed in (0, 3, 7, 11):
        mesh = loop_subdivide(ict_face(seed=seed))
        lm = ict_landmarks(mesh)
        assert lm.nose_tip[2] >= mesh.vertices[:, 2].max() - 1e-9  # the frontmost point
        assert lm.eye_left[0] > 15 and lm.eye_right[0] < -15  # the subject's left is +x
        assert lm.mouth_left[0] > 10 and lm.mouth_right[0] < -10
        assert lm.forehead[1] > lm.eye_left[1] + 20 > lm.nose_tip[1] + 20 > lm.mouth_left[1] + 20
        assert lm.chin[1] < lm.mouth_left[1] - 10 and lm.below_chin[1] < lm.chin[1]
        assert lm.below_chin[2] < lm.chin[2] - 20  # under the jaw, behind the chin
        assert all(n in lm.normals for n in LANDMARK_NAMES)
        uvs.append(np.array([_uv_of(mesh, getattr(lm, n)) for n in LANDMARK_NAMES]))
    # one uv space: each landmark lands on nearly the same texel whatever the identity
    # (measured over these four: <= 0.017 of the atlas below the chin, where a ray finds it; <= 0.0095 elsewhere)
    spread = np.max([np.abs(u - uvs[0]) for u in uvs[1:]], axis=(0, 2))
    assert spread.max() < 0.035 and np.delete(spread, LANDMARK_NAMES.index("below_chin")).max() < 0.02, spread
