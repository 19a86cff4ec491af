"""A Blender scene of a skin model: ``blender_scene.py`` for ``blender --python`` (or ``bpy``), + mesh and textures.

The script builds (Blender 4.x names, with 3.x fallbacks):

* the mesh from ``mesh_blender.npz`` (vertices in m, faceskin's +y-up world
  turned to Blender's +z-up one, ``(x, y, z) -> (x, -z, y)``; uvs with
  ``1 - v``: Blender's are v-up), smooth shaded;
* one Principled BSDF: ``subsurface_method = 'RANDOM_WALK_SKIN'``
  ("Random Walk (Skin)"), ``Subsurface Weight`` 1. What Blender 4.5's Cycles
  does with it (its kernel source ships in the ``bpy`` wheel,
  ``cycles/source/kernel``: ``svm/closure.h``, ``closure/bssrdf.h``,
  ``integrator/subsurface*.h``) sets each input:

  - ``Subsurface Radius`` = the model's ``1/sigma_tr`` per channel
    (``textures/translucency.exr``, Non-Color), ``Subsurface Scale`` 0.001
    (mm -> m). The Skin method turns the radius ``r`` into the walk's
    ``1/sigma_t' = r sqrt(3 (1 - alpha'))`` with ``alpha'`` from inverting
    Jensen's dipole ``Rd(alpha')`` at the Base Color and the Subsurface IOR
    (``bssrdf_setup_radius``), so that ``sigma_tr = sqrt(3 (1 - alpha'))
    sigma_t' = 1/r``: the radius is the diffusion length, the model's
    translucency map, not ``1/sigma_t'`` (which made the walk's profile
    ``sqrt(3 (1 - alpha'))`` times too narrow);
  - ``Subsurface IOR`` = ``IOR`` = eta;
  - ``Base Color`` = Rd (``textures/base_color.png``, sRGB) times
    ``Ft(eta, n.wo)`` (Blender's Fresnel node at eta, on the normal-mapped
    normal and the view ray: the paper's view-side transmission) times
    ``Ft(eta, 1)`` (the light side). Cycles' walk reproduces its albedo as
    the total diffuse reflectance (``subsurface_random_walk_remap``) and
    leaves through a plain Lambertian at the exit point
    (``subsurface_shader_data_setup``), so the model's light-side
    ``Ft(eta, n.wi)`` becomes a constant: its value at normal incidence
    (within 1 % of it up to 45 deg at eta 1.3; the cosine-weighted
    hemispherical mean ``1 - F_dr,ext`` would be 4.5 % lower). The Skin
    method keeps ``sigma_tr = 1/r`` whatever the albedo, so the view-dependent
    factor scales the reflectance without changing the profile's width;
  - ``Roughness`` = ``sqrt(alpha)`` of the GGX fit (``textures/roughness.exr``,
    Non-Color); ``Specular IOR Level`` = ``s / 2`` (0.5 leaves the dielectric
    ``F0`` of the IOR unchanged, the level scales it linearly: the fitted
    scale ``s``); ``Normal`` from the tangent-space map
    (``textures/normal.png``, Non-Color) through a Normal Map node;
* the camera and point lights of the export (the OpenCV pinhole turned into
  a Blender camera looking down its -z with +y up, ``lens`` from ``fx`` on a
  36 mm sensor; a point light of radiant intensity ``I`` (W/sr, mm^2 scaled
  to m^2) gets ``energy = 4 pi I``, Blender's point-light power being
  ``4 pi`` times its radiant intensity), a black world, Cycles: direct light
  only (diffuse, glossy and transmission bounces 0, as ``faceskin render``
  and Mitsuba's ``direct``; the walk inside the skin is not a bounce and
  runs up to Cycles' own 256 steps), a fixed sample count (adaptive sampling
  off) and a one-pixel box filter (faceskin's pixels; Cycles' default width
  is 1.5 px).

Run ``blender --background --python blender_scene.py -- --render out.exr
[--samples N]`` to render (``--component surface|subsurface`` keeps one term).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from faceskin.export.maps import TEXTURES, ExportMaps
from faceskin.model.calibration import Camera, Light
from faceskin.model.fresnel import fresnel_reflectance
from faceskin.model.skin import SkinModel

__all__ = ["BLENDER_SCRIPT", "blender_view", "write_blender_scene"]

BLENDER_SCRIPT = "blender_scene.py"

_C = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # faceskin world -> Blender world


def blender_view(camera: Camera, lights: list[Light]) -> dict:
    """The camera's Blender ``matrix_world`` (m), lens and resolution, and the lights' positions (m) and energy (W)."""
    c4 = np.eye(4)
    c4[:3, :3] = _C
    world = c4 @ camera.world_from_camera() @ np.diag([1.0, -1.0, -1.0, 1.0])
    world[:3, 3] *= 1e-3
    out = {
        "matrix_world": world.tolist(),
        "lens_mm": float(camera.K[0, 0] * 36.0 / camera.width),
        "sensor_mm": 36.0,
        "resolution": [camera.width, camera.height],
        "lights": [],
    }
    for light in lights:
        inten = np.asarray(light.intensity, float) * 1e-6  # W/sr with mm -> m distances
        peak = float(inten.max()) if inten.max() > 0 else 1.0
        out["lights"].append({"position": (_C @ light.position * 1e-3).tolist(), "energy": float(4.0 * np.pi * peak),
                              "color": (inten / peak).tolist()})
    return out


_SCRIPT = r'''"""Blender scene of a faceskin skin model (written by faceskin export; see faceskin.export.blender_scene).

blender --background --python blender_scene.py -- [--render OUT.exr] [--samples N] [--seed S] [--component full|surface|subsurface]
"""
import argparse
import json
import math
import os
import sys

import bpy
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
CONFIG = json.loads(r"""@CONFIG@""")


def _input(node, *names):
    for n in names:
        if n in node.inputs:
            return node.inputs[n]
    raise KeyError(f"none of {names} on {node.name}")


def _image(nodes, rel, colorspace):
    tex = nodes.new("ShaderNodeTexImage")
    tex.image = bpy.data.images.load(os.path.join(HERE, rel))
    tex.image.colorspace_settings.name = colorspace
    tex.interpolation = "Linear"
    tex.extension = "EXTEND"
    return tex


def build_mesh():
    d = np.load(os.path.join(HERE, "mesh_blender.npz"))
    v = d["vertices"] * 1e-3
    v = np.stack([v[:, 0], -v[:, 2], v[:, 1]], axis=1)
    f = d["faces"]
    me = bpy.data.meshes.new("face")
    me.from_pydata(v.tolist(), [], f.tolist())
    uv = d["uvs"].copy()
    uv[:, 1] = 1.0 - uv[:, 1]
    layer = me.uv_layers.new(name="UVMap")
    loops = np.empty(len(me.loops), dtype=np.int64)
    me.loops.foreach_get("vertex_index", loops)
    layer.data.foreach_set("uv", uv[loops].astype(np.float32).ravel())
    me.polygons.foreach_set("use_smooth", np.ones(len(me.polygons), dtype=bool))
    me.update()
    ob = bpy.data.objects.new("face", me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def build_material(component="full"):
    cfg = CONFIG["material"]
    mat = bpy.data.materials.new("skin")
    mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = nodes.get("Principled BSDF") or nodes.new("ShaderNodeBsdfPrincipled")
    bsdf.subsurface_method = "RANDOM_WALK_SKIN"
    base = _image(nodes, cfg["base_color"], "sRGB")
    albedo = nodes.new("ShaderNodeVectorMath")
    albedo.operation = "SCALE"
    albedo.inputs["Scale"].default_value = cfg["light_transmission"]  # Ft(eta, 1): the light side
    links.new(base.outputs["Color"], albedo.inputs[0])
    fresnel = nodes.new("ShaderNodeFresnel")  # Fr(eta, n.wo) on the view ray
    fresnel.inputs["IOR"].default_value = cfg["eta"]
    view_ft = nodes.new("ShaderNodeMath")
    view_ft.operation = "SUBTRACT"
    view_ft.inputs[0].default_value = 1.0
    links.new(fresnel.outputs["Fac"], view_ft.inputs[1])
    color = nodes.new("ShaderNodeVectorMath")
    color.operation = "SCALE"
    links.new(albedo.outputs["Vector"], color.inputs[0])
    links.new(view_ft.outputs["Value"], color.inputs["Scale"])
    links.new(color.outputs["Vector"], _input(bsdf, "Base Color"))
    _input(bsdf, "Subsurface Weight", "Subsurface").default_value = 1.0
    radius = _image(nodes, cfg["translucency"], "Non-Color")
    links.new(radius.outputs["Color"], _input(bsdf, "Subsurface Radius"))
    _input(bsdf, "Subsurface Scale").default_value = 1e-3  # mm -> m
    _input(bsdf, "Subsurface IOR").default_value = cfg["eta"]
    _input(bsdf, "IOR").default_value = cfg["eta"]
    rough = _image(nodes, cfg["roughness"], "Non-Color")
    links.new(rough.outputs["Color"], _input(bsdf, "Roughness"))
    spec = _image(nodes, cfg["specular_scale"], "Non-Color")
    half = nodes.new("ShaderNodeMath")
    half.operation = "MULTIPLY"
    half.inputs[1].default_value = 0.0 if component == "subsurface" else 0.5
    links.new(spec.outputs["Color"], half.inputs[0])
    links.new(half.outputs["Value"], _input(bsdf, "Specular IOR Level", "Specular"))
    normal = _image(nodes, cfg["normal"], "Non-Color")
    nmap = nodes.new("ShaderNodeNormalMap")
    nmap.space = "TANGENT"
    nmap.uv_map = "UVMap"
    links.new(normal.outputs["Color"], nmap.inputs["Color"])
    links.new(nmap.outputs["Normal"], _input(bsdf, "Normal"))
    links.new(nmap.outputs["Normal"], fresnel.inputs["Normal"])
    if component == "surface":
        _input(bsdf, "Subsurface Weight", "Subsurface").default_value = 0.0
        _input(bsdf, "Base Color").default_value = (0.0, 0.0, 0.0, 1.0)
        for link in list(color.outputs["Vector"].links):
            links.remove(link)
    return mat


def build_view():
    view = CONFIG["view"]
    scene = bpy.context.scene
    cam_data = bpy.data.cameras.new("camera")
    cam_data.sensor_fit = "HORIZONTAL"
    cam_data.sensor_width = view["sensor_mm"]
    cam_data.lens = view["lens_mm"]
    cam_data.clip_start, cam_data.clip_end = 0.001, 100.0
    cam = bpy.data.objects.new("camera", cam_data)
    scene.collection.objects.link(cam)
    from mathutils import Matrix
    cam.matrix_world = Matrix(view["matrix_world"])
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y = view["resolution"]
    scene.render.resolution_percentage = 100
    for i, light in enumerate(view["lights"]):
        data = bpy.data.lights.new(f"light{i}", type="POINT")
        data.energy = light["energy"]
        data.color = light["color"]
        data.shadow_soft_size = 0.0
        ob = bpy.data.objects.new(f"light{i}", data)
        ob.location = light["position"]
        scene.collection.objects.link(ob)
    world = bpy.data.worlds.new("black")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0
    scene.world = world


def build(component="full", samples=64, seed=0):
    for ob in list(bpy.data.objects):
        bpy.data.objects.remove(ob, do_unlink=True)
    ob = build_mesh()
    ob.data.materials.append(build_material(component))
    build_view()
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = int(samples)
    scene.cycles.seed = int(seed)
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False  # the sample count given, everywhere
    scene.cycles.pixel_filter_type = "BOX"  # as faceskin's and Mitsuba's box-filtered pixels,
    scene.cycles.filter_width = 1.0  # one pixel wide (Cycles' default is 1.5)
    scene.cycles.max_bounces = 64
    # direct light only, as faceskin render and Mitsuba's direct integrator; the random walk under
    # the surface is no bounce (Cycles caps it at its own 256 steps)
    scene.cycles.diffuse_bounces = 0
    scene.cycles.glossy_bounces = 0
    scene.cycles.transmission_bounces = 0
    scene.view_settings.view_transform = "Standard"
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    return scene


def main(argv):
    p = argparse.ArgumentParser(prog="blender_scene.py")
    p.add_argument("--render", default=None)
    p.add_argument("--samples", type=int, default=64)
    p.add_argument("--component", default="full", choices=["full", "surface", "subsurface"])
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    scene = build(args.component, args.samples, args.seed)
    if args.render:
        scene.render.filepath = os.path.abspath(args.render)
        bpy.ops.render.render(write_still=True)


if __name__ == "__main__":
    main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else [])
'''


def write_blender_scene(root: str | os.PathLike, model: SkinModel, maps: ExportMaps, camera: Camera,
                        lights: list[Light]) -> Path:
    """Write ``root/blender_scene.py`` and ``root/mesh_blender.npz`` (textures: :func:`~faceskin.export.maps.write_common_textures`)."""
    root = Path(root)
    np.savez(root / "mesh_blender.npz", vertices=model.mesh.vertices.astype(np.float32),
             faces=model.mesh.faces.astype(np.int32), uvs=model.mesh.uvs.astype(np.float32))
    config = {
        "material": {"base_color": TEXTURES["base_color"], "translucency": TEXTURES["translucency"],
                     "roughness": TEXTURES["roughness"],
                     "specular_scale": TEXTURES["specular_scale"], "normal": TEXTURES["normal"],
                     "eta": float(model.eta), "light_transmission": 1.0 - float(fresnel_reflectance(1.0, model.eta))},
        "view": blender_view(camera, lights),
    }
    path = root / BLENDER_SCRIPT
    path.write_text(_SCRIPT.replace("@CONFIG@", json.dumps(config, indent=1)))
    return path
