"""The cached steerable pyramid equals pyrtools' (bands and reconstruction of modified bands)."""

from __future__ import annotations

import numpy as np
import pyrtools as pt

from faceskin.edit.pyramid import CachedSteerablePyramid, supports


def test_cached_pyramid_equals_pyrtools():
    rng = np.random.default_rng(0)
    x = rng.random((128, 128))
    fast = CachedSteerablePyramid(128, 5)
    ref = pt.pyramids.SteerablePyramidFreq(x, height=5, order=3)
    bands = fast.bands(x)
    assert len(bands) == 22  # high-pass, 5 x 4 oriented, low-pass (the image is not a pyramid band)
    for k, b in zip(fast.keys, bands):
        r = np.asarray(ref.pyr_coeffs[k])
        assert b.shape == r.shape
        np.testing.assert_allclose(b, r, rtol=0, atol=1e-12 * np.abs(r).max())
    np.testing.assert_allclose(fast.reconstruct(bands), ref.recon_pyr(), atol=1e-10)
    mod = [b * (1.0 + 0.3 * np.sin(np.arange(b.size)).reshape(b.shape)) for b in bands]
    for k, b in zip(fast.keys, mod):
        ref.pyr_coeffs[k] = b
    np.testing.assert_allclose(fast.reconstruct(mod), ref.recon_pyr(), atol=1e-10)
    assert supports(128, 5) and supports(2048, 7) and not supports(96, 5)


def test_region_histograms_equal_the_analysis(types_db):
    from faceskin.analysis.histograms import face_histograms
    from faceskin.edit.albedo import region_histograms
    from faceskin.edit.regions import face_regions_of
    from faceskin.io.database import open_database

    root, r = types_db
    tv = r.traits
    m = open_database(root).read_face("tIV-1")
    reg = face_regions_of(m)
    beard = reg.mask("beard")
    want = face_histograms(m.albedo, reg.skin, {"beard": beard}, tv.color_space, tv.edges)
    np.testing.assert_array_equal(region_histograms(m.albedo, reg.skin, beard, tv.color_space, tv.edges),
                                  want["beard"])
    np.testing.assert_array_equal(region_histograms(m.albedo, reg.skin, reg.skin, tv.color_space, tv.edges),
                                  want["skin"])
