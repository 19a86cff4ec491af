"""The virtual dome's capture loop: the writer thread keeps the serial capture's bytes."""

import numpy as np

from faceskin.io.capture_bundle import read_capture
from faceskin.render.renderer import Renderer, RenderOptions
from faceskin.rig.dome import make_dome
from faceskin.synth.dome import contact_sensor_profiles, virtual_capture
from faceskin.synth.sensor import ImagerModel, photograph
from faceskin.synth.subject import make_subject
from faceskin.synth.traits import Traits


def test_capture_equals_serial_render_and_photograph(tmp_path):
    model = make_subject(Traits(), seed=3, size=64)
    rig = make_dome(6, 3, 48)
    virtual_capture(model, rig, tmp_path / "cap", seed=5, progress=False)
    cap = read_capture(tmp_path / "cap")
    # the serial reference: every light in turn, every camera in turn, one random stream
    ren = Renderer(model, RenderOptions(subsurface="texture", interpolation="trilinear", spp=1))
    views = [ren.view(c) for c in rig.cameras]
    rng = np.random.default_rng(5)
    contact_sensor_profiles(ren, {}, rng=rng)
    imager = ImagerModel()
    for li, light in enumerate(rig.lights):
        for ci, res in enumerate(ren.shade_views(views, [light])):
            hdr, _ = photograph(res.radiance, imager, rng)
            assert cap.images[(ci, li)].tobytes() == hdr.tobytes(), (ci, li)
