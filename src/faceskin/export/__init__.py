"""faceskin.export: scenes for other renderers (glTF 2.0, Blender, Mitsuba 3, pbrt-v4) from a model bundle.

Modules with public names (imported on first use):

* :mod:`~faceskin.export.blender_scene`
* :mod:`~faceskin.export.formats`
* :mod:`~faceskin.export.gltf`
* :mod:`~faceskin.export.maps`
* :mod:`~faceskin.export.mitsuba_scene`
* :mod:`~faceskin.export.pbrt_scene`
* :mod:`~faceskin.export.scene_mesh`
* :mod:`~faceskin.export.specular_fit`
* :mod:`~faceskin.export.tangents`
"""

from faceskin._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    'blender_scene': ('BLENDER_SCRIPT', 'blender_view', 'write_blender_scene'),
    'formats': ('EXPORT_MANIFEST', 'FORMATS', 'export_model'),
    'gltf': ('EXTENSIONS', 'GLB_NAME', 'build_gltf', 'read_glb', 'write_glb'),
    'maps': ('ExportMaps', 'TEXTURES', 'derive_maps', 'diffuse_albedo_factor', 'png_bytes', 'texture_pngs', 'write_common_textures',
             'write_faceskin_maps'),
    'mitsuba_scene': ('MITSUBA_SCENE', 'write_mitsuba_scene'),
    'pbrt_scene': ('PBRT_SCENE', 'write_pbrt_scene'),
    'scene_mesh': ('camera_fov_deg', 'write_ply_with_uvs'),
    'specular_fit': ('ALPHA_GRID', 'SpecularFit', 'fit_specular', 'ggx_lobe', 'model_surface_samples',
                     'sample_directions'),
    'tangents': ('object_from_tangent_normals', 'tangent_frames_at_texels', 'tangent_space_normal_map',
                 'vertex_tangents'),
})
