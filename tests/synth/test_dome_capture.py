"""The virtual dome's capture loop: the writer threads keep the bytes of a serial capture in any order."""

import numpy as np

from faceskin.io.capture_bundle import read_capture
from faceskin.render.renderer import Renderer, RenderOptions
from faceskin.rig.dome import make_dome
from faceskin.synth.dome import image_rng, virtual_capture
from faceskin.synth.sensor import ImagerModel, photograph
from faceskin.synth.subject import make_subject
from faceskin.synth.traits import Traits


def test_capture_equals_serial_render_and_photograph(tmp_path):
    model = make_subject(Traits(), seed=3, size=64)
    rig = make_dome(6, 3, 48)
    virtual_capture(model, rig, tmp_path / "cap", seed=5, progress=False)
    cap = read_capture(tmp_path / "cap")
    # the serial reference, camera-major (the capture goes light by light, on several threads):
    # each image's own noise stream
    ren = Renderer(model, RenderOptions(subsurface="texture", interpolation="trilinear", spp=1))
    imager = ImagerModel()
    for ci, cam in enumerate(rig.cameras):
        view = ren.view(cam)
        for li, light in enumerate(rig.lights):
            hdr, _ = photograph(ren.shade_views([view], [light])[0].radiance, imager, image_rng(5, ci, li))
            assert cap.images[(ci, li)].tobytes() == hdr.tobytes(), (ci, li)
    # independent streams: no two images share their noise
    a = image_rng(5, 0, 1).standard_normal(64)
    assert not np.allclose(a, image_rng(5, 1, 0).standard_normal(64))
    assert not np.allclose(a, np.random.default_rng(5).standard_normal(64))
