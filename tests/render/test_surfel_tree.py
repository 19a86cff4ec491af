"""Tests of the surfel octree (faceskin.render.surfel_tree): structure and node aggregates against numpy."""

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.render import surfel_tree as st


def test_tree_invariants():
    rng = np.random.default_rng(3)
    n = 3000
    pts = rng.normal(size=(n, 3)) * [10.0, 5.0, 1.0]
    pts[:50] = pts[0]  # duplicates: more than a leaf of identical codes
    areas = rng.uniform(0.1, 0.5, n)
    irr = rng.uniform(0.0, 2.0, (n, 3))
    tree = st.build_tree(pts, areas, irr, leaf_size=8)
    assert tree.n_nodes <= 2 * n - 1
    np.testing.assert_array_equal(np.sort(tree.order), np.arange(n))
    np.testing.assert_array_equal(tree.positions, pts[tree.order])
    assert tree.node_area[0] == pytest.approx(areas.sum(), rel=1e-12)
    np.testing.assert_allclose(tree.node_power[0], (irr * areas[:, None]).sum(0), rtol=1e-12)
    lum = irr[tree.order] @ np.array([0.2126, 0.7152, 0.0722]) * tree.areas
    for k in range(tree.n_nodes):
        s, e = tree.node_start[k], tree.node_end[k]
        p = tree.positions[s:e]
        np.testing.assert_array_equal(tree.node_lo[k], p.min(0))
        np.testing.assert_array_equal(tree.node_hi[k], p.max(0))
        w = lum[s:e]
        np.testing.assert_allclose(tree.node_centre[k], (w @ p) / w.sum(), rtol=1e-9, atol=1e-9)
        if e - s > 1:
            cov = np.cov(p.T, aweights=w, bias=True)
            got = tree.node_cov[k]
            np.testing.assert_allclose(got[[0, 1, 2]], np.diag(cov), rtol=1e-7, atol=1e-9)
            np.testing.assert_allclose(got[[3, 4, 5]], cov[[0, 0, 1], [1, 2, 2]], rtol=1e-7, atol=1e-9)
        nc = tree.node_n_children[k]
        if nc == 0:
            assert e - s <= 8 or np.all(p == p[0])
        else:
            assert nc >= 2
            ch = np.arange(tree.node_first_child[k], tree.node_first_child[k] + nc)
            assert np.all(ch > k)
            assert tree.node_start[ch[0]] == s and tree.node_end[ch[-1]] == e
            np.testing.assert_array_equal(tree.node_start[ch[1:]], tree.node_end[ch[:-1]])


def test_with_irradiance_equals_a_rebuild():
    rng = np.random.default_rng(7)
    n = 500
    pts = rng.normal(size=(n, 3)) * 5.0
    areas = rng.uniform(0.1, 0.5, n)
    e1 = rng.uniform(0.0, 1.0, (n, 3))
    e2 = rng.uniform(0.0, 2.0, (n, 3))
    e2[:100] = 0.0  # unlit surfels: nodes fall back to the area-weighted centroid
    swapped = st.build_tree(pts, areas, e1).with_irradiance(e2)
    rebuilt = st.build_tree(pts, areas, e2)
    for name in ("irradiance", "node_lo", "node_hi", "node_area", "node_power", "node_centre", "node_cov"):
        np.testing.assert_array_equal(getattr(swapped, name), getattr(rebuilt, name), err_msg=name)


def test_bad_input_raises_typed_errors():
    pts = np.zeros((4, 3))
    with pytest.raises(InputError, match=r"positions must have shape \(N, 3\)"):
        st.build_tree(pts[:, :2], np.ones(4), np.ones((4, 3)))
    with pytest.raises(InputError, match=r"areas must have shape \(4,\)"):
        st.build_tree(pts, np.ones(3), np.ones((4, 3)))
    with pytest.raises(InputError, match="areas must be > 0"):
        st.build_tree(pts, np.zeros(4), np.ones((4, 3)))
    with pytest.raises(InputError, match=r"irradiance must have shape \(4, 3\)"):
        st.build_tree(pts, np.ones(4), np.ones((4, 2)))
    with pytest.raises(InputError, match="irradiance has NaN"):
        st.build_tree(pts, np.ones(4), np.full((4, 3), np.nan))
    with pytest.raises(InputError, match="real"):
        st.build_tree(pts + 1j, np.ones(4), np.ones((4, 3)))
