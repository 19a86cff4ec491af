"""How ``leeperrysmith_landmarks.json`` was made (run from the repository root; about 10 s).

1. ``faceskin.synth.face.find_landmarks`` on the scan (read with
   ``read_mesh(..., scale=53.0)``: mm, +y up, facing +z) gives the nose tip,
   the eyes, the mouth corners, the chin, the forehead and the point below the chin.
2. A similarity places the ICT neutral face on those seven kinds of point
   (the eye centres of the ICT face taken as the midpoints of its eye corners).
3. ``fit_identity_to_surface`` refines it against the whole scan (ICP over
   the ICT "face_narrow" region, 40 identity modes, 8 iterations, 8 mm trim).
4. Each of the 20 ICT feature vertices (``FEATURE_POINTS``) of the fitted face
   is snapped to the nearest vertex of the scan; those indices are the file.

The result was checked by eye on front and side renders of the scan's colour
texture with the points marked, and on the registered albedo in the ICT atlas.
"""

import json
import sys
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from faceskin.geometry.register import similarity_transform
from faceskin.io.mesh import read_mesh
from faceskin.synth.face import find_landmarks
from faceskin.synth.ict import ICT_DIR, load_ict
from faceskin.synth.ict_register import FEATURE_POINTS, IdentityFit, fit_identity_to_surface

SCAN = ICT_DIR.parent / "leeperrysmith" / "LeePerrySmith_converted.obj"


def main(out: str = "tests/data/leeperrysmith_landmarks.json") -> None:
    scan = read_mesh(SCAN, scale=53.0)
    lm = find_landmarks(scan)
    ict = load_ict()
    v = ict.neutral
    fp = {k: v[ict.split_vertices([i])[0]] for k, i in FEATURE_POINTS.items()}
    eye_r = 0.5 * (fp["eye_outer_right"] + fp["eye_inner_right"])
    eye_l = 0.5 * (fp["eye_outer_left"] + fp["eye_inner_left"])
    src = np.array([fp["nose_tip"], eye_l, eye_r, fp["mouth_left"], fp["mouth_right"], fp["chin"], fp["forehead"],
                    fp["below_chin"]])
    dst = np.array([lm.nose_tip, lm.eye_left, lm.eye_right, lm.mouth_left, lm.mouth_right, lm.chin, lm.forehead,
                    lm.below_chin])
    s, rot, t = similarity_transform(src, dst)
    fit = fit_identity_to_surface(scan, IdentityFit(np.zeros(0), s, rot, t), n_modes=40, iterations=8, trim_mm=8.0)
    placed = fit.mesh(ict).vertices[ict.split_vertices(list(FEATURE_POINTS.values()))]
    dist, vert = cKDTree(scan.vertices).query(placed)
    doc = {
        "note": "20 feature points of the Lee Perry-Smith head scan (LeePerrySmith_converted.obj read by "
                "faceskin.io.mesh.read_mesh(path, scale=53.0)): vertex indices of that mesh, found by "
                "tests/data/find_leeperrysmith_landmarks.py (find_landmarks, a similarity of the ICT face on it, "
                "an ICP identity fit to the whole scan, the fitted ICT feature vertices snapped to the nearest "
                "scan vertex) and checked by eye on renders. Names: faceskin.synth.ict_register.FEATURE_POINTS.",
        "mesh": "LeePerrySmith_converted.obj, scale 53.0",
        "points": {k: int(i) for k, i in zip(FEATURE_POINTS, vert)},
        "snap_distance_mm": {k: round(float(d), 2) for k, d in zip(FEATURE_POINTS, dist)},
    }
    Path(out).write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {out}; snap distances {dist.round(1).tolist()} mm")


if __name__ == "__main__":
    main(*sys.argv[1:])
