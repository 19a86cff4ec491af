"""faceskin.geometry: meshes, surfels, Loop subdivision, uv parameterisation, push-pull, ray casting.

* :mod:`~faceskin.geometry.raycast` -- Embree ray casting (:class:`RayCaster`).
* :mod:`~faceskin.geometry.rasterize` -- z-buffer rasterisation of a camera view (the face behind each sample).
* :mod:`~faceskin.geometry.camera_rays` -- pixel-sample rays of a pinhole camera, float64 triangle hits.
* :mod:`~faceskin.geometry.subdivision` -- Loop subdivision carrying uvs.
* :mod:`~faceskin.geometry.surfels` -- per-vertex and per-texel surfels (the type: :class:`faceskin.model.surfels.Surfels`).
* :mod:`~faceskin.geometry.uv_raster` -- the triangle and barycentrics behind each texel of a uv map.
* :mod:`~faceskin.geometry.parameterize` -- disk uv maps (SLIM, LSCM, Tutte).
* :mod:`~faceskin.geometry.pushpull` -- splatting and pull-push hole filling.
* :mod:`~faceskin.geometry.topology` -- welding seams, edges, components.
* :mod:`~faceskin.geometry.register` -- feature-point registration: similarity, thin-plate warp, closest points, map transfer.
"""

from faceskin.geometry.parameterize import ParamResult, check_disk, distortion, parameterize
from faceskin.geometry.pushpull import fill_holes, push_pull, splat
from faceskin.geometry.register import (
    LandmarkWarp,
    SurfacePoints,
    TexelCorrespondence,
    closest_points,
    resample_map,
    similarity_transform,
    texel_correspondence,
)
from faceskin.geometry.raycast import DEFAULT_EPSILON_MM, RayCaster, RayHits, interpolate
from faceskin.geometry.subdivision import loop_subdivide, subdivide_to
from faceskin.geometry.surfels import surfels_from_mesh, surfels_from_texture
from faceskin.geometry.topology import (
    connected_components,
    largest_component,
    smooth_vertex_normals,
    submesh,
    unique_edges,
    weld,
)
from faceskin.geometry.uv_raster import rasterize_uv

__all__ = [
    "DEFAULT_EPSILON_MM",
    "LandmarkWarp",
    "SurfacePoints",
    "TexelCorrespondence",
    "closest_points",
    "resample_map",
    "similarity_transform",
    "texel_correspondence",
    "ParamResult",
    "RayCaster",
    "RayHits",
    "check_disk",
    "connected_components",
    "distortion",
    "fill_holes",
    "interpolate",
    "largest_component",
    "loop_subdivide",
    "parameterize",
    "push_pull",
    "rasterize_uv",
    "smooth_vertex_normals",
    "splat",
    "subdivide_to",
    "submesh",
    "surfels_from_mesh",
    "surfels_from_texture",
    "unique_edges",
    "weld",
]
