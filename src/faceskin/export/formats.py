"""``export_model``: one model bundle -> a directory of scene files for one target renderer, written atomically.

Every target reads the same derived maps (:func:`faceskin.export.maps.derive_maps`:
Rd, ``1/sigma_t'``, the per-texel GGX fit, the tangent-space normal map) so
that the four exports agree with each other; ``export.json`` records what was
written, the GGX fit's error and the view.

==========  =====================================================================
format      files (beside ``textures/`` and ``export.json``)
==========  =====================================================================
gltf        ``face.glb`` (textures embedded), ``faceskin/*.exr`` (the model's maps)
blender     ``blender_scene.py``, ``mesh_blender.npz``
mitsuba     ``scene.xml``, ``mesh_mitsuba.ply``
pbrt        ``scene.pbrt``, ``mesh_pbrt.ply``
==========  =====================================================================
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from faceskin.errors import InputError
from faceskin.export.blender_scene import write_blender_scene
from faceskin.export.gltf import write_glb
from faceskin.export.maps import ExportMaps, derive_maps, write_common_textures
from faceskin.export.mitsuba_scene import write_mitsuba_scene
from faceskin.export.pbrt_scene import write_pbrt_scene
from faceskin.io.atomic import atomic_dir
from faceskin.io.model_bundle import basis_digest
from faceskin.model.calibration import Camera, Light
from faceskin.model.skin import SkinModel

__all__ = ["EXPORT_MANIFEST", "FORMATS", "export_model"]

FORMATS = ("gltf", "blender", "mitsuba", "pbrt")
EXPORT_MANIFEST = "export.json"


def export_model(model: SkinModel, out: str | os.PathLike, fmt: str, *, camera: Camera | None = None,
                 lights: list[Light] | None = None, source: str | os.PathLike | None = None,
                 maps: ExportMaps | None = None, spp: int = 64, thickness_mm: float = 3.0) -> Path:
    """Export ``model`` for one renderer into the directory ``out`` (replaced atomically).

    Parameters
    ----------
    model : SkinModel
        Validated here (a bad model is one :class:`~faceskin.errors.InputError`).
    out : path
        Output directory.
    fmt : "gltf", "blender", "mitsuba" or "pbrt"
    camera : Camera, keyword-only
        The view of the scene files (required except for glTF, which holds no camera).
    lights : list of Light, keyword-only
        Point lights of the scene files.
    source : path, keyword-only
        The model bundle read (recorded relative to ``out`` in glTF's extras).
    maps : ExportMaps, keyword-only
        Derived maps to reuse (default: derived here).
    spp : int, keyword-only
        Samples per pixel written into the Mitsuba and pbrt scenes.
    thickness_mm : float, keyword-only
        glTF volume thickness.

    Returns
    -------
    Path of the main file (``face.glb``, ``blender_scene.py``, ``scene.xml``, ``scene.pbrt``)
    """
    if fmt not in FORMATS:
        raise InputError(f"unknown export format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if fmt != "gltf" and camera is None:
        raise InputError(f"the {fmt} export needs a camera")
    lights = list(lights or [])
    maps = derive_maps(model) if maps is None else maps
    out = Path(out)
    rel_source = None
    if source is not None:
        rel_source = os.path.relpath(Path(source).resolve(), out.resolve())
    with atomic_dir(out, manifest=EXPORT_MANIFEST) as tmp:
        write_common_textures(tmp, maps)
        if fmt == "gltf":
            digest = basis_digest(model.basis.tables, model.basis.names, model.fit_space)
            main = write_glb(tmp, model, maps, source=rel_source, basis_digest=digest, thickness_mm=thickness_mm)
        elif fmt == "blender":
            main = write_blender_scene(tmp, model, maps, camera, lights)
        elif fmt == "mitsuba":
            main = write_mitsuba_scene(tmp, model, maps, camera, lights, spp=spp)
        else:
            main = write_pbrt_scene(tmp, model, maps, camera, lights, spp=spp)
        record = {"format": fmt, "main": main.name, "source": rel_source, "eta": float(model.eta),
                  "specular_fit": maps.specular.summary(maps.covered),
                  "camera": None if camera is None else {"K": camera.K.tolist(), "R": camera.R.tolist(),
                                                         "t": camera.t.tolist(), "width": camera.width,
                                                         "height": camera.height},
                  "lights": [{"position": light.position.tolist(), "intensity": light.intensity.tolist()}
                             for light in lights]}
        (tmp / EXPORT_MANIFEST).write_text(json.dumps(record, indent=1) + "\n")
    return out / main.name
