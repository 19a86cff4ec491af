"""An exported ``.glb`` (``faceskin export MODEL OUT --format gltf``) as the viewer's assets, for the glTF page.

``faceskin view OUT/face.glb`` serves the page ``gltf.html`` (built from
``viewer/src/gltf.ts``), which opens the file with three.js's own
``GLTFLoader``: the material is the ``MeshPhysicalMaterial`` the loader makes
from glTF's core material and the ``KHR_materials_ior``, ``_specular`` and
``_volume`` extensions (three implements no ``KHR_materials_diffuse_transmission``
and ignores it) — what a three.js application gets from the export, as
opposed to the model's own shaders of ``gltf.html``'s sibling ``index.html``.

Only the ``.glb`` itself is served (``/assets/model.glb``): a file that points
at external buffers or images (``uri``) is refused, so nothing beside it is
read. A file that is not a glTF 2.0 binary, or holds no mesh, is a
:class:`~faceskin.errors.FileFormatError` naming it.
"""

from __future__ import annotations

import os
from pathlib import Path

from faceskin.errors import FileFormatError, MissingFileError
from faceskin.export.gltf import read_glb
from faceskin.viewer.assets import ViewerAssets

__all__ = ["GLB_ASSET", "GLB_PAGE", "glb_assets"]

GLB_PAGE = "gltf.html"
"""The built page that opens a .glb (``viewer/gltf.html``)."""

GLB_ASSET = "model.glb"
"""The name the page fetches the file under (``/assets/model.glb``)."""


def glb_assets(path: str | os.PathLike) -> ViewerAssets:
    """The ``.glb`` at ``path`` as :class:`ViewerAssets` (``files = {"model.glb": bytes}``), checked first.

    ``scene`` records the file's name, the extensions it uses and the
    ``extras.faceskin`` of its first material (eta, the maps it refers to).
    """
    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "no such .glb file")
    gltf, _ = read_glb(path)
    meshes = gltf.get("meshes")
    if not isinstance(meshes, list) or not meshes or not all(m.get("primitives") for m in meshes):
        raise FileFormatError(path, "holds no mesh with primitives")
    external = [kind for kind in ("buffers", "images") for item in gltf.get(kind, []) if "uri" in item]
    if external:
        raise FileFormatError(path, f"refers to external files ({', '.join(sorted(set(external)))} with a uri): "
                                    "the viewer serves a self-contained .glb only")
    materials = gltf.get("materials") or [{}]
    scene = {"glb": path.name, "extensionsUsed": list(gltf.get("extensionsUsed", [])),
             "faceskin": (materials[0].get("extras") or {}).get("faceskin", {})}
    return ViewerAssets(scene=scene, files={GLB_ASSET: path.read_bytes()})
