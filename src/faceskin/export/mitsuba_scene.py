"""Mitsuba 3 scene XML of a skin model (``scene.xml`` + ``mesh_mitsuba.ply`` + ``textures/``).

The skin's radiance is the sum of a surface and a subsurface term (PAPER.md
§1). Mitsuba 3 has no additive BSDF; ``blendbsdf`` with weight 1/2 of two
BSDFs whose reflectances are doubled is their sum, exactly:

    f = 1/2 (2 f_spec) + 1/2 (2 f_diff)

* surface: ``roughconductor`` with ``distribution = ggx``, ``eta`` = the
  model's, ``k = 0`` (conductor Fresnel with ``k = 0`` is the dielectric
  ``Fr(eta, h.wi)``), ``alpha`` = the fitted per-texel GGX alpha and
  ``specular_reflectance = 2 s`` (:mod:`faceskin.export.specular_fit`): the
  fitted lobe, exactly (its error against the NMF term is the fit's).
* subsurface (approximated): Mitsuba cannot hold a textured BSSRDF (its
  volumetric path tracer would need the medium as a 3D grid under a
  dielectric boundary). The dipole's BRDF approximation (PAPER.md §3) is
  used, ``Ft(eta, n.wi) Ft(eta, n.wo) Rd / pi``, as the Lambertian with its
  albedo at normal incidence (Mitsuba's ``diffuse``):
  ``reflectance = 2 Ft(eta, 1) (1 - F_dr,ext(eta)) Rd``
  (:func:`faceskin.export.maps.diffuse_albedo_factor`, 0.923 at eta 1.3).
  Lost: the spatial blur of the dipole (``1/sigma_tr``) and the angular
  shape of ``Ft Ft`` (brighter than the model at grazing angles, darker near
  the normal).
* ``normalmap`` wraps both, with the tangent-space normal map (Mitsuba's
  shading frame from ``dp/du``, per triangle, instead of the exported
  per-vertex tangents).
* camera: ``perspective`` from the OpenCV pinhole (local frame = OpenCV's with
  x and y negated, ``fov`` along x), point lights as ``point`` emitters with
  the same radiant intensity, the ``direct`` integrator (as
  ``faceskin.render.mitsuba.scene_dict``).

Textures are linear EXR (``raw``) except the normal map (8-bit PNG, ``raw``).
"""

from __future__ import annotations

import os
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from faceskin.errors import InputError
from faceskin.export.maps import TEXTURES, ExportMaps, diffuse_albedo_factor
from faceskin.export.scene_mesh import camera_fov_deg, write_ply_with_uvs
from faceskin.io.exr import write_rgb
from faceskin.model.calibration import Camera, Light
from faceskin.model.skin import SkinModel

__all__ = ["MITSUBA_SCENE", "write_mitsuba_scene"]

MITSUBA_SCENE = "scene.xml"


def _v(x) -> str:
    return ", ".join(f"{float(a):.9g}" for a in np.ravel(x))


def _bitmap(name: str, filename: str) -> str:
    return (f'<texture type="bitmap" name="{name}"><string name="filename" value={quoteattr(filename)}/>'
            '<boolean name="raw" value="true"/><string name="filter_type" value="bilinear"/>'
            '<string name="wrap_mode" value="clamp"/></texture>')


def write_mitsuba_scene(root: str | os.PathLike, model: SkinModel, maps: ExportMaps, camera: Camera,
                        lights: list[Light], *, spp: int = 64, components: str = "full") -> Path:
    """Write ``root/scene.xml`` (and its mesh and textures) for ``mitsuba`` / ``mi.load_file``.

    Parameters
    ----------
    root : path
        Output directory (exists; ``textures/`` written by
        :func:`~faceskin.export.maps.write_common_textures` is expected for
        the normal map).
    model, maps : the model and its derived maps
    camera : Camera
        OpenCV pinhole, square pixels, centred principal point.
    lights : list of Light
        Point lights (mm, radiant intensity).
    spp : int, keyword-only
    components : "full", "surface" or "subsurface", keyword-only
        Which term the scene holds (``benchmarks/validate_exports.py`` renders each).

    Returns
    -------
    Path of the XML file
    """
    root = Path(root)
    write_ply_with_uvs(root / "mesh_mitsuba.ply", model.mesh, maps.vertex_normals)
    if components not in ("full", "surface", "subsurface"):
        raise InputError(f"components must be full, surface or subsurface, got {components!r}")
    diffuse_tex = f"textures/mitsuba_{components}_diffuse_x2.exr"
    specular_tex = f"textures/mitsuba_{components}_specular_x2.exr"
    albedo_factor = diffuse_albedo_factor(model.eta)
    spec_w = 0.0 if components == "subsurface" else 2.0
    diff_w = 0.0 if components == "surface" else 2.0 * albedo_factor
    write_rgb(root / diffuse_tex, (diff_w * maps.albedo).astype(np.float32))
    write_rgb(root / specular_tex, np.repeat((spec_w * maps.specular.scale)[..., None], 3, axis=2).astype(np.float32))
    fov = camera_fov_deg(camera)
    to_world = camera.world_from_camera() @ np.diag([-1.0, -1.0, 1.0, 1.0])
    lines = [
        '<?xml version="1.0" encoding="utf-8"?>',
        f"<!-- faceskin export: {model.mesh.name}, eta {model.eta:g}; see faceskin.export.mitsuba_scene -->",
        '<scene version="3.0.0">',
        '  <integrator type="direct"><integer name="emitter_samples" value="1"/>'
        '<integer name="bsdf_samples" value="0"/></integrator>',
        '  <sensor type="perspective">',
        f'    <float name="fov" value="{fov:.9g}"/><string name="fov_axis" value="x"/>',
        '    <float name="near_clip" value="1"/><float name="far_clip" value="100000"/>',
        f'    <transform name="to_world"><matrix value="{_v(to_world)}"/></transform>',
        f'    <sampler type="stratified"><integer name="sample_count" value="{int(spp)}"/></sampler>',
        f'    <film type="hdrfilm"><integer name="width" value="{camera.width}"/>'
        f'<integer name="height" value="{camera.height}"/><string name="pixel_format" value="rgb"/>'
        '<rfilter type="box"/></film>',
        "  </sensor>",
        '  <shape type="ply">',
        '    <string name="filename" value="mesh_mitsuba.ply"/><boolean name="face_normals" value="false"/>',
        '    <bsdf type="normalmap">',
        f'      {_bitmap("normalmap", TEXTURES["normal"])}',
        '      <bsdf type="blendbsdf">',
        '        <float name="weight" value="0.5"/>',
        f'        <bsdf type="diffuse">{_bitmap("reflectance", diffuse_tex)}</bsdf>',
        '        <bsdf type="roughconductor"><string name="distribution" value="ggx"/>',
        f'          {_bitmap("alpha", TEXTURES["alpha"])}',
        f'          {_bitmap("specular_reflectance", specular_tex)}',
        f'          <rgb name="eta" value="{_v([model.eta] * 3)}"/><rgb name="k" value="0, 0, 0"/>',
        "        </bsdf>",
        "      </bsdf>",
        "    </bsdf>",
        "  </shape>",
    ]
    for light in lights:
        lines.append(f'  <emitter type="point"><point name="position" value="{_v(light.position)}"/>'
                     f'<rgb name="intensity" value="{_v(light.intensity)}"/></emitter>')
    lines.append("</scene>")
    path = root / (MITSUBA_SCENE if components == "full" else f"scene_{components}.xml")
    path.write_text("\n".join(lines) + "\n")
    return path
