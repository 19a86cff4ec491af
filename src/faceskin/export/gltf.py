"""glTF 2.0 binary (.glb) of a skin model: mesh, maps, and the faceskin data in ``extras``.

How the model's parameters become glTF's (glTF 2.0 §3.9 metallic-roughness
material; the Khronos extension specifications named):

==============================  ===============================================================
glTF                            from the model
==============================  ===============================================================
``POSITION``                    mesh vertices, mm -> m (glTF's unit)
``NORMAL`` / ``TANGENT``        area-weighted vertex normals; tangents from uv derivatives
                                (:mod:`faceskin.export.tangents`)
``TEXCOORD_0``                  the model's uvs as they are (faceskin uses glTF's v-down convention)
``baseColorTexture``            Rd, sRGB 8-bit; glTF's diffuse lobe ``(1 - F) Rd / pi`` stands for
                                the dipole's BRDF approximation ``Ft Ft Rd / pi`` (PAPER.md §3)
``metallicRoughnessTexture``    G = ``sqrt(alpha)`` of the per-texel GGX fit
                                (:mod:`faceskin.export.specular_fit`), B = metallic = 0
``normalTexture``               tangent-space normals from the object-space normal map
``KHR_materials_ior``           ``ior = eta``
``KHR_materials_specular``      ``specularTexture`` (A) = ``s / s_max``, ``specularColorFactor = s_max``:
                                the fitted lobe is ``s`` times a dielectric of index eta
``KHR_materials_volume``        ``thicknessFactor = thickness_mm``; Beer-Lambert at the diffusion
                                decay rate ``sigma_tr``: ``attenuationDistance`` = the median red
                                ``1/sigma_tr``, ``attenuationColor_k = exp(-sigma_tr,k d)``
                                (medians over the texels)
``KHR_materials_diffuse_``      ``diffuseTransmissionFactor = max_k T_k``,
``transmission``                ``diffuseTransmissionColorFactor = T / max_k T_k`` with
                                ``T_k = exp(-sigma_tr,k thickness)``: what diffuses through a slab
                                of the volume's thickness (a face is nearly opaque)
``extras.faceskin``             eta, fit space, subsurface model, the source bundle (relative path),
                                the basis names and sha256 digest, the model's maps as EXR files
                                (``faceskin/*.exr``), the GGX fit's error
==============================  ===============================================================

The container is written directly (glTF 2.0 §4.4, "GLB File Format
Specification"): a 12-byte header (magic ``glTF``, version 2, length), a JSON
chunk padded with spaces and a BIN chunk padded with zeros, both to 4 bytes;
every buffer view starts at a multiple of 4.
"""

from __future__ import annotations

import json
import os
import struct
from pathlib import Path

import numpy as np

from faceskin.errors import FileFormatError
from faceskin.export.maps import ExportMaps, texture_pngs, write_faceskin_maps
from faceskin.model.skin import SkinModel

__all__ = ["GLB_NAME", "EXTENSIONS", "build_gltf", "read_glb", "write_glb"]

GLB_NAME = "face.glb"
EXTENSIONS = ("KHR_materials_diffuse_transmission", "KHR_materials_ior", "KHR_materials_specular",
              "KHR_materials_volume")

_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_FLOAT, _UNSIGNED_INT = 5126, 5125
_LINEAR, _LINEAR_MIPMAP_LINEAR, _CLAMP = 9729, 9987, 33071


class _Bin:
    """The BIN chunk under construction: aligned buffer views and their accessors."""

    def __init__(self):
        self.data = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def view(self, raw: bytes, target: int | None = None) -> int:
        while len(self.data) % 4:
            self.data.append(0)
        v = {"buffer": 0, "byteOffset": len(self.data), "byteLength": len(raw)}
        if target is not None:
            v["target"] = target
        self.data.extend(raw)
        self.views.append(v)
        return len(self.views) - 1

    def accessor(self, a: np.ndarray, kind: str, *, target: int, bounds: bool = False) -> int:
        comp = _UNSIGNED_INT if a.dtype == np.uint32 else _FLOAT
        acc = {"bufferView": self.view(np.ascontiguousarray(a).tobytes(), target), "componentType": comp,
               "count": int(a.shape[0]), "type": kind}
        if bounds:
            flat = a.reshape(a.shape[0], -1)
            acc["min"] = [float(x) for x in flat.min(axis=0)]
            acc["max"] = [float(x) for x in flat.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def _median_translucency(model: SkinModel, maps: ExportMaps) -> np.ndarray:
    t = np.asarray(model.translucency, np.float64)
    sel = t[maps.covered] if maps.covered.any() else t.reshape(-1, 3)
    return np.median(sel, axis=0)


def build_gltf(model: SkinModel, maps: ExportMaps, *, thickness_mm: float = 3.0, extras: dict | None = None):
    """The glTF JSON document and its BIN chunk (module docstring's table).

    Parameters
    ----------
    model : SkinModel
    maps : ExportMaps
        :func:`faceskin.export.maps.derive_maps` of ``model``.
    thickness_mm : float, keyword-only
        Thickness of the volume (``KHR_materials_volume``) and of the slab of
        the diffuse-transmission estimate, mm.
    extras : dict, keyword-only
        Merged into ``materials[0].extras.faceskin`` (the writer's file references).

    Returns
    -------
    gltf : dict
    bin_chunk : bytes
    """
    mesh = model.mesh
    b = _Bin()
    pos = b.accessor((mesh.vertices * 1e-3).astype("<f4"), "VEC3", target=_ARRAY_BUFFER, bounds=True)
    nrm = b.accessor(maps.vertex_normals.astype("<f4"), "VEC3", target=_ARRAY_BUFFER)
    tan = b.accessor(maps.vertex_tangents.astype("<f4"), "VEC4", target=_ARRAY_BUFFER)
    uv = b.accessor(mesh.uvs.astype("<f4"), "VEC2", target=_ARRAY_BUFFER)
    idx = b.accessor(mesh.faces.reshape(-1).astype("<u4"), "SCALAR", target=_ELEMENT_ARRAY_BUFFER)
    pngs = texture_pngs(maps)
    names = ["base_color", "metallic_roughness", "normal", "specular"]
    images = [{"bufferView": b.view(pngs[n]), "mimeType": "image/png", "name": n} for n in names]
    tex = {n: i for i, n in enumerate(names)}

    ell = _median_translucency(model, maps)                   # 1/sigma_tr, mm
    d_att = float(ell.max())
    att_color = np.exp(-d_att / ell)
    t_diff = np.exp(-float(thickness_mm) / ell)
    t_max = float(t_diff.max())
    material = {
        "name": "skin",
        "pbrMetallicRoughness": {
            "baseColorTexture": {"index": tex["base_color"]},
            "metallicFactor": 0.0,
            "roughnessFactor": 1.0,
            "metallicRoughnessTexture": {"index": tex["metallic_roughness"]},
        },
        "normalTexture": {"index": tex["normal"]},
        "extensions": {
            "KHR_materials_ior": {"ior": float(model.eta)},
            "KHR_materials_specular": {"specularFactor": 1.0, "specularTexture": {"index": tex["specular"]},
                                       "specularColorFactor": [maps.scale_max] * 3},
            "KHR_materials_volume": {"thicknessFactor": float(thickness_mm) * 1e-3,
                                     "attenuationDistance": d_att * 1e-3,
                                     "attenuationColor": [float(x) for x in att_color]},
            "KHR_materials_diffuse_transmission": {
                "diffuseTransmissionFactor": t_max,
                "diffuseTransmissionColorFactor": [float(x) for x in (t_diff / t_max if t_max > 0 else t_diff)]},
        },
        "extras": {"faceskin": dict(extras or {})},
    }
    gltf = {
        "asset": {"version": "2.0", "generator": "faceskin export"},
        "extensionsUsed": list(EXTENSIONS),
        "scene": 0,
        "scenes": [{"nodes": [0], "name": "faceskin"}],
        "nodes": [{"mesh": 0, "name": mesh.name or "face"}],
        "meshes": [{"name": mesh.name or "face", "primitives": [{
            "attributes": {"POSITION": pos, "NORMAL": nrm, "TANGENT": tan, "TEXCOORD_0": uv},
            "indices": idx, "material": 0, "mode": 4}]}],
        "materials": [material],
        "samplers": [{"magFilter": _LINEAR, "minFilter": _LINEAR_MIPMAP_LINEAR, "wrapS": _CLAMP, "wrapT": _CLAMP}],
        "images": images,
        "textures": [{"sampler": 0, "source": i} for i in range(len(images))],
        "accessors": b.accessors,
        "bufferViews": b.views,
        "buffers": [{"byteLength": 0}],
    }
    while len(b.data) % 4:
        b.data.append(0)
    gltf["buffers"][0]["byteLength"] = len(b.data)
    return gltf, bytes(b.data)


def _glb(gltf: dict, bin_chunk: bytes) -> bytes:
    js = json.dumps(gltf, separators=(",", ":")).encode("utf-8")
    js += b" " * (-len(js) % 4)
    bn = bin_chunk + b"\0" * (-len(bin_chunk) % 4)
    total = 12 + 8 + len(js) + 8 + len(bn)
    return (struct.pack("<4sII", b"glTF", 2, total) + struct.pack("<I4s", len(js), b"JSON") + js
            + struct.pack("<I4s", len(bn), b"BIN\0") + bn)


def write_glb(root: str | os.PathLike, model: SkinModel, maps: ExportMaps, *, source: str | None = None,
              basis_digest: str | None = None, thickness_mm: float = 3.0) -> Path:
    """Write ``root/face.glb`` and the model's maps (``root/faceskin/*.exr``) it refers to in ``extras``.

    Parameters
    ----------
    root : path
        Output directory (exists).
    model, maps : the model and :func:`~faceskin.export.maps.derive_maps` of it
    source : str, keyword-only
        The model bundle's path relative to ``root`` (recorded, not copied).
    basis_digest : str, keyword-only
        sha256 of the basis tables (:func:`faceskin.io.model_bundle.basis_digest`).
    thickness_mm : float, keyword-only

    Returns
    -------
    Path of the .glb
    """
    root = Path(root)
    files = write_faceskin_maps(root, model)
    extras = {
        "format": "faceskin.model", "units": "mm (positions scaled to m)", "eta": float(model.eta),
        "fit_space": model.fit_space, "subsurface": model.subsurface, "weighting": model.weighting,
        "surface_fresnel": bool(model.surface_fresnel), "maps": files,
        "map_channels": {"albedo": "Rd RGB", "translucency": "1/sigma_tr RGB, mm", "normal": "object space XYZ",
                         "coeffs": "c0..c{} over the basis".format(model.basis.n_basis - 1)},
        "basis": {"names": list(model.basis.names), "space": model.fit_space, "sha256": basis_digest,
                  "bundle": source, "file": "basis.npz"},
        "bundle": source,
        "specular_fit": maps.specular.summary(maps.covered),
        "thickness_mm": float(thickness_mm),
    }
    gltf, bin_chunk = build_gltf(model, maps, thickness_mm=thickness_mm, extras=extras)
    path = root / GLB_NAME
    path.write_bytes(_glb(gltf, bin_chunk))
    return path


def read_glb(path: str | os.PathLike) -> tuple[dict, bytes]:
    """Parse a .glb into its JSON document and BIN chunk; :class:`FileFormatError` naming the file otherwise."""
    path = Path(path)
    data = path.read_bytes()
    if len(data) < 20:
        raise FileFormatError(path, "too short for a GLB header")
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF" or version != 2 or length != len(data):
        raise FileFormatError(path, f"not a glTF 2.0 binary (magic {magic!r}, version {version}, length {length})")
    js_len, js_type = struct.unpack_from("<I4s", data, 12)
    if js_type != b"JSON":
        raise FileFormatError(path, "first chunk is not JSON")
    gltf = json.loads(data[20:20 + js_len])
    off = 20 + js_len
    bin_chunk = b""
    if off < len(data):
        bn_len, bn_type = struct.unpack_from("<I4s", data, off)
        if bn_type != b"BIN\0":
            raise FileFormatError(path, "second chunk is not BIN")
        bin_chunk = data[off + 8: off + 8 + bn_len]
    return gltf, bin_chunk
