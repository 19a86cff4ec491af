"""pbrt-v4 scene of a skin model (``scene.pbrt`` + ``mesh_pbrt.ply`` + ``textures/``).

pbrt-v4's ``subsurface`` material (pbrt-v4 ``materials.h``, ``SubsurfaceMaterial``;
file-format documentation "Materials") holds the model's subsurface term
without the BRDF approximation:

* ``reflectance`` = Rd (``textures/albedo.exr``, linear) and ``mfp`` =
  ``1/sigma_t'`` in mm (``textures/mfp.exr``, :mod:`faceskin.export.maps`):
  pbrt inverts its own photon-beam-diffusion table
  (``SubsurfaceFromDiffuse``) from ``(reflectance, mfp)`` to ``sigma_a``,
  ``sigma_s``; with ``g = 0`` its ``1/sigma_t`` is faceskin's ``1/sigma_t'``.
  Approximated: pbrt's PBD profile instead of the classical dipole (the
  total reflectance is the given Rd either way; the profile's shape differs,
  cf. ``faceskin.model.bssrdf`` "pbd").
* ``eta`` = the model's; the interface is a Trowbridge-Reitz dielectric with
  ``roughness`` = the fitted GGX alpha (``remaproughness false``). The
  fitted specular scale ``s`` has no counterpart (pbrt's interface reflects
  ``Fr``, i.e. ``s = 1``): approximated.
* ``normalmap``: the tangent-space normal map (pbrt's frame from ``dp/du``).
* mesh in mm (``scale`` 1: ``mfp`` is in scene units), uvs with ``1 - v``
  (pbrt's image textures use the OpenGL convention); point lights ``I`` =
  the radiant intensity; the camera is the OpenCV pinhole: pbrt's camera
  space is x right, y up, z forward (left-handed), so the camera transform is
  ``diag(1, -1, 1) [R | t]`` (given to ``Transform`` column-major), ``fov``
  the field of view of the shorter image axis.

Not rendered here (no pbrt-v4 binary on these machines): the file is checked
by tokenising it (``tests/export``).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from faceskin.export.maps import TEXTURES, ExportMaps
from faceskin.export.scene_mesh import camera_fov_deg, write_ply_with_uvs
from faceskin.model.calibration import Camera, Light
from faceskin.model.skin import SkinModel

__all__ = ["PBRT_SCENE", "write_pbrt_scene"]

PBRT_SCENE = "scene.pbrt"


def _f(x) -> str:
    return " ".join(f"{float(a):.9g}" for a in np.ravel(x))


def write_pbrt_scene(root: str | os.PathLike, model: SkinModel, maps: ExportMaps, camera: Camera,
                     lights: list[Light], *, spp: int = 64, film: str = "pbrt.exr") -> Path:
    """Write ``root/scene.pbrt`` and its mesh (textures from :func:`~faceskin.export.maps.write_common_textures`).

    Parameters
    ----------
    root : path
        Output directory (exists).
    model, maps : the model and its derived maps
    camera : Camera
        OpenCV pinhole with square pixels and a centred principal point.
    lights : list of Light
    spp : int, keyword-only
    film : str, keyword-only
        Output image name of the ``rgb`` film.

    Returns
    -------
    Path of the scene file
    """
    root = Path(root)
    write_ply_with_uvs(root / "mesh_pbrt.ply", model.mesh, maps.vertex_normals, flip_v=True)
    cam_from_world = np.eye(4)
    cam_from_world[:3, :3] = camera.R
    cam_from_world[:3, 3] = camera.t
    pbrt_cam = np.diag([1.0, -1.0, 1.0, 1.0]) @ cam_from_world
    fov = camera_fov_deg(camera)
    if camera.height < camera.width:  # pbrt's fov spans the shorter axis
        fov = float(np.degrees(2.0 * np.arctan(camera.height / (2.0 * camera.K[1, 1]))))
    lines = [
        f"# faceskin export: {model.mesh.name}, eta {model.eta:g}; see faceskin.export.pbrt_scene",
        f"Transform [ {_f(pbrt_cam.T)} ]",
        f'Camera "perspective" "float fov" [ {fov:.9g} ]',
        f'Film "rgb" "integer xresolution" [ {camera.width} ] "integer yresolution" [ {camera.height} ] '
        f'"string filename" "{film}"',
        f'Sampler "zsobol" "integer pixelsamples" [ {int(spp)} ]',
        'Integrator "volpath" "integer maxdepth" [ 64 ]',
        "WorldBegin",
    ]
    for light in lights:
        lines.append(f'LightSource "point" "point3 from" [ {_f(light.position)} ] "rgb I" [ {_f(light.intensity)} ]')
    lines += [
        f'Texture "rd" "spectrum" "imagemap" "string filename" "{TEXTURES["albedo"]}" "string encoding" "linear"',
        f'Texture "mfp" "spectrum" "imagemap" "string filename" "{TEXTURES["mfp"]}" "string encoding" "linear"',
        f'Texture "alpha" "float" "imagemap" "string filename" "{TEXTURES["alpha"]}" "string encoding" "linear"',
        "AttributeBegin",
        f'  Material "subsurface" "texture reflectance" "rd" "texture mfp" "mfp" "float eta" [ {model.eta:.9g} ]',
        '    "float g" [ 0 ] "float scale" [ 1 ] "texture roughness" "alpha" "bool remaproughness" false',
        f'    "string normalmap" "{TEXTURES["normal"]}"',
        '  Shape "plymesh" "string filename" "mesh_pbrt.ply"',
        "AttributeEnd",
    ]
    path = root / PBRT_SCENE
    path.write_text("\n".join(lines) + "\n")
    return path
