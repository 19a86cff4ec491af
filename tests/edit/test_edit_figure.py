"""The Figure 19 progression: one face, weights 0 .. 1 towards two traits, one light."""

from __future__ import annotations

import numpy as np


def test_progression_figure_renders_every_step(types_db, tmp_path):
    from faceskin.experiments.edit_figure import edit_progression_figure
    from faceskin.io.database import open_database
    from matplotlib.image import imread

    root, r = types_db
    m = open_database(root).read_face("tII-1")
    out = edit_progression_figure(m, r.traits, ["types-V-VI", "male"], tmp_path / "fig19.png", size=64,
                                  steps=(0.0, 0.5, 1.0))
    img = np.asarray(imread(out))
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 150 and img[..., :3].std() > 0.02
