"""faceskin.io: every on-disk format, validated, with errors that name the file: MERL, OpenEXR, PNG, meshes, rig.json, the model and capture bundles, the cache of the generated default basis, atomic writes and JSON manifests.

Modules with public names (imported on first use):

* :mod:`~faceskin.io.atomic`
* :mod:`~faceskin.io.basis_cache`
* :mod:`~faceskin.io.capture_bundle`
* :mod:`~faceskin.io.database`
* :mod:`~faceskin.io.exr`
* :mod:`~faceskin.io.lumitexel_store`
* :mod:`~faceskin.io.manifest`
* :mod:`~faceskin.io.merl`
* :mod:`~faceskin.io.mesh`
* :mod:`~faceskin.io.model_bundle`
* :mod:`~faceskin.io.png`
* :mod:`~faceskin.io.rig_json`
"""

from faceskin._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    'atomic': ('atomic_dir', 'atomic_file', 'exchange_paths', 'is_temp_name', 'recover', 'temp_sibling'),
    'basis_cache': ('cached_default_basis', 'default_cache_dir', 'read_cached_tables', 'write_cached_tables'),
    'capture_bundle': ('CaptureBundle', 'CaptureWriter', 'ImageStore', 'SENSOR_LOCATIONS', 'SensorProfile', 'image_relpath', 'read_capture', 'read_sensor', 'write_capture', 'write_sensor'),
    'database': ('BASES_DIR', 'DATABASE_FORMAT', 'DATABASE_MANIFEST', 'DATABASE_SCHEMA_VERSION', 'Database', 'FACES_DIR', 'FaceEntry', 'VIA', 'open_database'),
    'exr': ('natural_sorted', 'read_channels', 'read_exr', 'read_exr_info', 'read_rgb', 'write_channels', 'write_exr', 'write_rgb'),
    'lumitexel_store': ('DiskTileSink', 'LumitexelStore', 'MemoryTileSink', 'STORE_FORMAT', 'STORE_MANIFEST', 'STORE_SCHEMA_VERSION', 'write_store_meta'),
    'manifest': ('ManifestFields', 'check_schema', 'dumps_json', 'read_json', 'write_json'),
    'merl': ('LUMINANCE_WEIGHTS', 'MERL_DIMS', 'MERL_FILE_SIZE', 'MERL_SCALES', 'load_basis', 'read_merl', 'write_basis_merl', 'write_merl'),
    'mesh': ('MESH_FORMATS', 'read_mesh', 'write_mesh', 'write_scene_ply'),
    'model_bundle': ('MODEL_MANIFEST', 'MissingMapError', 'basis_digest', 'read_model', 'write_model'),
    'png': ('srgb_decode', 'srgb_encode', 'write_png'),
    'rig_json': ('RIG_SCHEMA_VERSION', 'read_rig', 'rig_from_dict', 'rig_to_dict', 'validate_rig', 'write_rig'),
})
