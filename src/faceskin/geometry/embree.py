"""Embree 4 called directly from numba kernels.

``embreex`` traces one ray per call of its Cython loop and hands the results
back as numpy arrays; the renderer wants to trace from inside its own numba
kernels (a shadow ray per shading sample, no (N, 3) temporaries). This module
loads the Embree 4 library that the ``embreex`` wheel ships
(``site-packages/embreex.libs/libembree4*.so*``) with :mod:`ctypes`, builds a
triangle scene, and exposes the query functions to numba:

* :class:`EmbreeScene` -- one triangle mesh, committed; ``handle`` (the
  ``RTCScene`` pointer) and ``functions`` (the addresses of ``rtcIntersect1``,
  ``rtcOccluded1``, ``rtcIntersect16``, ``rtcOccluded16``) are what a kernel
  receives as plain integers;
* :func:`workspace` -- an aligned ray buffer for one thread;
* :func:`intersect1`, :func:`occluded1` -- one ray;
* :func:`set_lane`, :func:`occluded16`, :func:`lane_occluded` -- a packet of 16
  shadow rays (the layout of ``RTCRay16``; coherent rays traverse faster in a
  packet).

The function pointers are called through a small LLVM intrinsic
(``inttoptr`` + ``call``) rather than as ctypes globals, so the kernels stay
cacheable (numba does not cache functions that hold ctypes pointers) and
release the GIL.

Layouts (Embree 4, ``include/embree4/rtcore_ray.h``): ``RTCRay`` is 12
32-bit fields (``org_xyz, tnear, dir_xyz, time, tfar, mask, id, flags``),
16-byte aligned; ``RTCHit`` follows at byte 48 (``Ng_xyz, u, v, primID,
geomID, instID[1]``, possibly ``instPrimID[1]``); the 16-wide packets store
each field as 16 consecutive values (64-byte aligned). A hit leaves ``tfar``
at the hit distance; an occluded ray gets ``tfar = -inf``.
"""

from __future__ import annotations

import ctypes
import glob
import importlib.util
import os
import sys

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

from faceskin.errors import FaceskinError, GeometryError

__all__ = [
    "EmbreeScene",
    "EmbreeUnavailable",
    "INVALID_ID",
    "PACKET",
    "intersect1",
    "lane_occluded",
    "library_path",
    "occluded1",
    "occluded16",
    "occluded_packets",
    "set_lane",
    "workspace",
]

INVALID_ID = 0xFFFFFFFF
"""``RTC_INVALID_GEOMETRY_ID``: ``primID`` / ``geomID`` of a miss."""

PACKET = 16
"""Rays per packet (``RTCRay16``)."""

# enum values of include/embree4/rtcore_common.h, rtcore_scene.h, rtcore_buffer.h, rtcore_geometry.h
_RTC_GEOMETRY_TYPE_TRIANGLE = 0
_RTC_BUFFER_TYPE_INDEX = 0
_RTC_BUFFER_TYPE_VERTEX = 1
_RTC_FORMAT_UINT3 = 0x5003
_RTC_FORMAT_FLOAT3 = 0x9003
_RTC_SCENE_FLAG_ROBUST = 1 << 2
_RTC_BUILD_QUALITY_MEDIUM = 1

# float32 slots of the single-ray RTCRayHit and of RTCRay16
_TFAR1, _MASK1, _ID1, _FLAGS1 = 8, 9, 10, 11
_U1, _V1, _PRIM1, _GEOM1, _INST1 = 15, 16, 17, 18, 19
_P = PACKET
_WS_FLOATS = 24 * _P + 16  # RTCRayHit16 (<= 22 x 16 floats) with room to align to 64 bytes
_VALID_INTS = _P + 16


class EmbreeUnavailable(FaceskinError, ImportError):
    """The Embree 4 library of the ``embreex`` package could not be found or loaded."""


_LIB = None


def library_path() -> str:
    """Path of the Embree 4 shared library bundled with ``embreex``.

    Raises
    ------
    EmbreeUnavailable
        ``embreex`` is not installed, or its wheel holds no ``libembree4``.
    """
    spec = importlib.util.find_spec("embreex")
    if spec is None or not spec.submodule_search_locations:
        raise EmbreeUnavailable("the 'embreex' package is not installed: it provides the Embree 4 library")
    pkg = list(spec.submodule_search_locations)[0]
    names = {"linux": "libembree4*.so*", "darwin": "libembree4*.dylib"}.get(sys.platform, "embree4*.dll")
    dirs = [os.path.join(os.path.dirname(pkg), "embreex.libs"), os.path.join(os.path.dirname(pkg), ".dylibs"),
            os.path.join(pkg, ".dylibs"), pkg, os.path.join(os.path.dirname(pkg), "embreex.libs", "lib")]
    found = sorted(p for d in dirs for p in glob.glob(os.path.join(d, names)))
    if not found:
        raise EmbreeUnavailable(f"no Embree 4 library ({names}) next to the embreex package in {os.path.dirname(pkg)}")
    return found[0]


def _library():
    """The loaded library with argument types set (loaded once)."""
    global _LIB
    if _LIB is not None:
        return _LIB
    path = library_path()
    try:
        lib = ctypes.CDLL(path)
    except OSError as exc:
        raise EmbreeUnavailable(f"cannot load the Embree 4 library {path}: {exc}") from None
    p, u, i = ctypes.c_void_p, ctypes.c_uint, ctypes.c_int
    sigs = {
        "rtcNewDevice": (p, [ctypes.c_char_p]),
        "rtcReleaseDevice": (None, [p]),
        "rtcGetDeviceError": (i, [p]),
        "rtcGetDeviceLastErrorMessage": (ctypes.c_char_p, [p]),
        "rtcNewScene": (p, [p]),
        "rtcReleaseScene": (None, [p]),
        "rtcSetSceneFlags": (None, [p, i]),
        "rtcSetSceneBuildQuality": (None, [p, i]),
        "rtcCommitScene": (None, [p]),
        "rtcNewGeometry": (p, [p, i]),
        "rtcSetSharedGeometryBuffer": (None, [p, i, u, i, p, ctypes.c_size_t, ctypes.c_size_t, ctypes.c_size_t]),
        "rtcCommitGeometry": (None, [p]),
        "rtcAttachGeometry": (u, [p, p]),
        "rtcReleaseGeometry": (None, [p]),
    }
    for name, (res, args) in sigs.items():
        try:
            fn = getattr(lib, name)
        except AttributeError:
            raise EmbreeUnavailable(f"{path} has no function {name}: not an Embree 4 library") from None
        fn.restype, fn.argtypes = res, args
    for name in ("rtcIntersect1", "rtcOccluded1", "rtcIntersect16", "rtcOccluded16"):
        if not hasattr(lib, name):
            raise EmbreeUnavailable(f"{path} has no function {name}: not an Embree 4 library")
    _LIB = lib
    return lib


class EmbreeScene:
    """An Embree 4 triangle scene, committed, for numba kernels.

    Parameters
    ----------
    vertices : (V, 3) array_like
        Vertex positions, converted to float32 (centre them first for precision).
    faces : (F, 3) int array_like
        Triangles, indices into ``vertices``.
    robust : bool, keyword-only
        ``RTC_SCENE_FLAG_ROBUST`` (watertight traversal), default True.

    Attributes
    ----------
    handle : int
        The ``RTCScene`` pointer.
    functions : (4,) int64 ndarray
        Addresses of ``rtcIntersect1``, ``rtcOccluded1``, ``rtcIntersect16``, ``rtcOccluded16``.

    Notes
    -----
    The scene shares its float32 / uint32 buffers with Embree and keeps them
    alive; :meth:`close` (or garbage collection) releases the scene and device.
    Queries are thread-safe.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, *, robust: bool = True):
        lib = _library()
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3 or f.shape[0] == 0:
            raise GeometryError(f"an Embree scene needs (V, 3) vertices and (F >= 1, 3) faces, got {v.shape}, "
                                f"{f.shape}")
        if f.min() < 0 or f.max() >= v.shape[0]:
            raise GeometryError(f"face indices outside [0, {v.shape[0] - 1}]")
        # 16-byte vertex stride plus one spare vertex: Embree may read 16 bytes at the last vertex
        self._vertices = np.zeros((v.shape[0] + 1, 4), dtype=np.float32)
        self._vertices[:-1, :3] = v
        self._faces = np.ascontiguousarray(f, dtype=np.uint32)
        self._lib = lib
        self._device = lib.rtcNewDevice(None)
        if not self._device:
            raise GeometryError("Embree could not create a device (rtcNewDevice failed)")
        self._scene = lib.rtcNewScene(self._device)
        lib.rtcSetSceneFlags(self._scene, _RTC_SCENE_FLAG_ROBUST if robust else 0)
        lib.rtcSetSceneBuildQuality(self._scene, _RTC_BUILD_QUALITY_MEDIUM)
        geom = lib.rtcNewGeometry(self._device, _RTC_GEOMETRY_TYPE_TRIANGLE)
        lib.rtcSetSharedGeometryBuffer(geom, _RTC_BUFFER_TYPE_VERTEX, 0, _RTC_FORMAT_FLOAT3,
                                       self._vertices.ctypes.data, 0, 16, v.shape[0])
        lib.rtcSetSharedGeometryBuffer(geom, _RTC_BUFFER_TYPE_INDEX, 0, _RTC_FORMAT_UINT3,
                                       self._faces.ctypes.data, 0, 12, self._faces.shape[0])
        lib.rtcCommitGeometry(geom)
        lib.rtcAttachGeometry(self._scene, geom)
        lib.rtcReleaseGeometry(geom)
        lib.rtcCommitScene(self._scene)
        err = lib.rtcGetDeviceError(self._device)
        if err != 0:
            msg = lib.rtcGetDeviceLastErrorMessage(self._device)
            self.close()
            raise GeometryError(f"Embree error {err} building the scene: {(msg or b'').decode(errors='replace')}")
        self.handle = int(self._scene)
        self.functions = np.array([ctypes.cast(getattr(lib, n), ctypes.c_void_p).value for n in
                                   ("rtcIntersect1", "rtcOccluded1", "rtcIntersect16", "rtcOccluded16")],
                                  dtype=np.int64)

    @property
    def n_faces(self) -> int:
        return int(self._faces.shape[0])

    def close(self) -> None:
        """Release the scene and the device (idempotent); the scene cannot be queried afterwards."""
        if getattr(self, "_scene", None):
            self._lib.rtcReleaseScene(self._scene)
            self._scene = None
        if getattr(self, "_device", None):
            self._lib.rtcReleaseDevice(self._device)
            self._device = None
        self.handle = 0

    def __del__(self):
        try:
            self.close()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# ------------------------------------------------------------ numba side ---

@intrinsic
def _call3(typingctx, fn, a, b, c):
    """``((void (*)(void*, void*, void*)) fn)(a, b, c)``: every argument an integer address."""
    if not all(isinstance(x, types.Integer) for x in (fn, a, b, c)):
        return None
    sig = types.void(fn, a, b, c)

    def codegen(context, builder, signature, args):
        i64 = ir.IntType(64)
        vals = [context.cast(builder, v, t, types.int64) for v, t in zip(args, signature.args)]
        fnty = ir.FunctionType(ir.VoidType(), [i64, i64, i64])
        builder.call(builder.inttoptr(vals[0], fnty.as_pointer()), vals[1:])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _call4(typingctx, fn, a, b, c, d):
    """``((void (*)(void*, void*, void*, void*)) fn)(a, b, c, d)``."""
    if not all(isinstance(x, types.Integer) for x in (fn, a, b, c, d)):
        return None
    sig = types.void(fn, a, b, c, d)

    def codegen(context, builder, signature, args):
        i64 = ir.IntType(64)
        vals = [context.cast(builder, v, t, types.int64) for v, t in zip(args, signature.args)]
        fnty = ir.FunctionType(ir.VoidType(), [i64, i64, i64, i64])
        builder.call(builder.inttoptr(vals[0], fnty.as_pointer()), vals[1:])
        return context.get_dummy_value()

    return sig, codegen


@numba.njit(cache=True, nogil=True)
def workspace():
    """Aligned buffers for one thread's queries.

    Returns
    -------
    f : (384,) float32 view, 64-byte aligned -- the ray (single or packet)
    u : the same memory as uint32
    addr : int, address of ``f``
    valid : (16,) int32 view, 64-byte aligned -- the packet's valid mask
    valid_addr : int
    """
    raw = np.empty(_WS_FLOATS, dtype=np.float32)
    base = raw.ctypes.data
    off = ((-base) & 63) // 4
    f = raw[off:off + 24 * _P]
    rawv = np.empty(_VALID_INTS, dtype=np.int32)
    vbase = rawv.ctypes.data
    voff = ((-vbase) & 63) // 4
    valid = rawv[voff:voff + _P]
    return f, f.view(np.uint32), base + 4 * off, valid, vbase + 4 * voff


@numba.njit(cache=True, nogil=True, inline="always")
def _set_ray1(f, u, ox, oy, oz, dx, dy, dz, tnear, tfar):
    f[0] = ox
    f[1] = oy
    f[2] = oz
    f[3] = tnear
    f[4] = dx
    f[5] = dy
    f[6] = dz
    f[7] = 0.0
    f[_TFAR1] = tfar
    u[_MASK1] = INVALID_ID  # every geometry
    u[_ID1] = 0
    u[_FLAGS1] = 0


@numba.njit(cache=True, nogil=True, inline="always")
def intersect1(fns, scene, f, u, addr, ox, oy, oz, dx, dy, dz, tfar):
    """First hit of one ray (float32 coordinates of the scene): ``(prim, t, u, v)``, ``prim = -1`` on a miss."""
    _set_ray1(f, u, ox, oy, oz, dx, dy, dz, 0.0, tfar)
    u[_PRIM1] = INVALID_ID
    u[_GEOM1] = INVALID_ID
    u[_INST1] = INVALID_ID
    _call3(fns[0], scene, addr, 0)
    if u[_GEOM1] == INVALID_ID:
        return -1, np.inf, np.nan, np.nan
    return np.int64(u[_PRIM1]), np.float64(f[_TFAR1]), np.float64(f[_U1]), np.float64(f[_V1])


@numba.njit(cache=True, nogil=True, inline="always")
def occluded1(fns, scene, f, u, addr, ox, oy, oz, dx, dy, dz, tfar):
    """Is any triangle hit by the ray within ``[0, tfar]``?"""
    _set_ray1(f, u, ox, oy, oz, dx, dy, dz, 0.0, tfar)
    _call3(fns[1], scene, addr, 0)
    return f[_TFAR1] < 0.0


@numba.njit(cache=True, nogil=True, inline="always")
def set_lane(f, u, valid, k, ox, oy, oz, dx, dy, dz, tfar):
    """Put a shadow ray in lane ``k`` of the packet and mark the lane valid."""
    f[k] = ox
    f[_P + k] = oy
    f[2 * _P + k] = oz
    f[3 * _P + k] = 0.0
    f[4 * _P + k] = dx
    f[5 * _P + k] = dy
    f[6 * _P + k] = dz
    f[7 * _P + k] = 0.0
    f[8 * _P + k] = tfar
    u[9 * _P + k] = INVALID_ID
    u[10 * _P + k] = 0
    u[11 * _P + k] = 0
    valid[k] = -1


@numba.njit(cache=True, nogil=True, inline="always")
def occluded16(fns, scene, valid, n_lanes, addr, valid_addr):
    """Trace the packet's lanes ``0 .. n_lanes - 1`` (set by :func:`set_lane`) for occlusion."""
    for k in range(n_lanes, _P):
        valid[k] = 0
    _call4(fns[3], valid_addr, scene, addr, 0)


@numba.njit(cache=True, nogil=True, inline="always")
def lane_occluded(f, k):
    """After :func:`occluded16`: was lane ``k`` blocked?"""
    return f[8 * _P + k] < 0.0


@numba.njit(cache=True, nogil=True)
def occluded_packets(fns, scene, o, d, far, out):  # pragma: no cover - numba kernel
    """Segments ``o + t d``, ``0 <= t <= far`` (float32, scene coordinates): ``out[i]`` True where blocked.

    Rays ``16 p .. 16 p + 15`` go to Embree as one ``rtcOccluded16`` packet
    (:func:`set_lane`, :func:`occluded16`), in the order given.
    """
    f, u, addr, valid, valid_addr = workspace()
    for p in range(0, o.shape[0], _P):
        n = min(_P, o.shape[0] - p)
        for k in range(n):
            i = p + k
            set_lane(f, u, valid, k, o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2], far[i])
        occluded16(fns, scene, valid, n, addr, valid_addr)
        for k in range(n):
            out[p + k] = lane_occluded(f, k)
