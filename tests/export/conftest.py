"""Fixtures of the export tests: one small synthetic subject (ICT identity 0, 64^2 maps) and its exports."""

from __future__ import annotations

import numpy as np
import pytest

from faceskin.model.calibration import Light


@pytest.fixture(scope="session")
def subject():
    from faceskin.synth.subject import Traits, make_subject

    return make_subject(Traits(), seed=0, size=64, shape="ict:0")


@pytest.fixture(scope="session")
def subject_maps(subject):
    from faceskin.export.maps import derive_maps

    return derive_maps(subject)


@pytest.fixture(scope="session")
def view(subject):
    from faceskin.render.cameras import default_camera

    return default_camera(subject, 64), [Light(position=np.array([300.0, 250.0, 700.0]),
                                               intensity=np.full(3, 300.0 ** 2 + 250.0 ** 2 + 700.0 ** 2))]


@pytest.fixture(scope="session")
def exports(subject, subject_maps, view, tmp_path_factory):
    """Every format exported once: {format: main file}."""
    from faceskin.export.formats import FORMATS, export_model

    root = tmp_path_factory.mktemp("exports")
    cam, lights = view
    return {f: export_model(subject, root / f, f, camera=cam, lights=lights, maps=subject_maps, spp=4)
            for f in FORMATS}
