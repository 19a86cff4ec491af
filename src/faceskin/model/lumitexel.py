"""Lumitexels as data: a tile of them in CSR order, and the per-surfel count of what became of each candidate sample.

A *lumitexel* is the list of reflectance samples of one surface point, one per
camera x light pair that sees and lights it (PAPER.md §2). Per sample only
``(camera int16, light int16, fr_cos 3 x float32)`` is kept,
``fr_cos = L / (I / d^2) = fr(wi, wo) cos(theta_i)``; the directions are exact
functions of the surfel position and the calibrated light and camera
positions, computed when a tile is used (:class:`LumitexelTile`).

Measured by :func:`faceskin.fit.lumitexels.extract_lumitexels` (which says how
a candidate (camera, light) pair falls in each category of
:class:`LumitexelCounts`), stored by :mod:`faceskin.io.lumitexel_store`; they
live in ``model`` so that both can use them.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from functools import cached_property

import numba
import numpy as np

from faceskin._parallel import parallel_for
from faceskin.errors import InputError
from faceskin.model.skin import local_frame

__all__ = ["COUNT_FIELDS", "LumitexelCounts", "LumitexelTile"]

COUNT_FIELDS = ("n_samples", "n_out_of_frame", "n_occluded", "n_edge", "n_nan", "n_saturated")
"""The categories of :class:`LumitexelCounts`; per surfel they sum to ``n_candidates``."""


@dataclass(eq=False)
class LumitexelCounts:
    """Per-surfel accounting of the candidate (camera, light) pairs (:mod:`faceskin.fit.lumitexels`).

    Every attribute is an ``(N,)`` int64 array; ``n_candidates`` is their sum.
    ``n_cameras`` counts the cameras that gave the surfel at least one sample.
    """

    n_samples: np.ndarray
    n_out_of_frame: np.ndarray
    n_occluded: np.ndarray
    n_edge: np.ndarray
    n_nan: np.ndarray
    n_saturated: np.ndarray
    n_cameras: np.ndarray

    @property
    def n_candidates(self) -> np.ndarray:
        return sum(getattr(self, f) for f in COUNT_FIELDS)

    def totals(self) -> dict[str, int]:
        """Sums over all surfels of every count."""
        out = {f: int(getattr(self, f).sum()) for f in COUNT_FIELDS}
        out["n_candidates"] = int(self.n_candidates.sum())
        return out

    def as_dict(self) -> dict[str, np.ndarray]:
        return {f: getattr(self, f) for f in (*COUNT_FIELDS, "n_cameras")}


@dataclass(eq=False)
class LumitexelTile:
    """The lumitexels of surfels ``start:stop``, samples in CSR order.

    Attributes
    ----------
    start, stop : int
        Global indices of the tile's first and one-past-last surfel.
    offsets : (n + 1,) int64
        Samples of local surfel ``j`` are ``offsets[j]:offsets[j + 1]``.
    camera, light : (M,) int16
        Camera and light index of each sample (sorted by camera, then light, per surfel).
    fr_cos : (M, 3) float32
        ``L / (I / d^2)`` per RGB channel (``fr cos_i``; module docstring).
    position, normal : (n, 3) float64
        The tile's surfels (mm; unit smooth normals).
    light_position : (L, 3) float64, camera_center : (C, 3) float64
        Of the rig (mm).

    Derived per-sample quantities (computed on first access, float64):
    ``wi``, ``wo`` (M, 3) unit world directions to the light and to the
    camera; ``wi_local``, ``wo_local`` in the frame ``(t, s, n)`` of the
    surfel's smooth normal (:func:`faceskin.model.skin.local_frame`);
    ``cos_i``, ``cos_o`` (M,) against that normal; ``light_distance`` (M,) mm.
    """

    start: int
    stop: int
    offsets: np.ndarray
    camera: np.ndarray
    light: np.ndarray
    fr_cos: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    light_position: np.ndarray
    camera_center: np.ndarray

    @property
    def n_surfels(self) -> int:
        return self.stop - self.start

    @property
    def n_total(self) -> int:
        """Samples in the tile."""
        return int(self.offsets[-1])

    @property
    def n_samples(self) -> np.ndarray:
        """(n,) samples per surfel."""
        return np.diff(self.offsets)

    @cached_property
    def sample_surfel(self) -> np.ndarray:
        """(M,) local surfel index of each sample."""
        return np.repeat(np.arange(self.n_surfels, dtype=np.int64), self.n_samples)

    @cached_property
    def _geometry(self):
        m = self.n_total
        wi, wo, dist = np.empty((m, 3)), np.empty((m, 3)), np.empty(m)
        if m:
            parallel_for(_directions_kernel, self.n_surfels,
                         (np.ascontiguousarray(self.offsets, dtype=np.int64), np.ascontiguousarray(self.position, dtype=np.float64),
                          np.ascontiguousarray(self.light), np.ascontiguousarray(self.camera),
                          np.ascontiguousarray(self.light_position, dtype=np.float64),
                          np.ascontiguousarray(self.camera_center, dtype=np.float64), wi, wo, dist),
                          None, min_items=256)
        return wi, wo, dist

    @property
    def wi(self) -> np.ndarray:
        return self._geometry[0]

    @property
    def wo(self) -> np.ndarray:
        return self._geometry[1]

    @property
    def light_distance(self) -> np.ndarray:
        return self._geometry[2]

    @cached_property
    def _frames(self):
        t, s, n = local_frame(self.normal)
        return t[self.sample_surfel], s[self.sample_surfel], n[self.sample_surfel]

    def _local(self, d: np.ndarray) -> np.ndarray:
        t, s, n = self._frames
        return np.stack([np.einsum("ij,ij->i", d, t), np.einsum("ij,ij->i", d, s), np.einsum("ij,ij->i", d, n)], 1)

    @cached_property
    def wi_local(self) -> np.ndarray:
        return self._local(self.wi)

    @cached_property
    def wo_local(self) -> np.ndarray:
        return self._local(self.wo)

    @property
    def cos_i(self) -> np.ndarray:
        return self.wi_local[:, 2]

    @property
    def cos_o(self) -> np.ndarray:
        return self.wo_local[:, 2]

    def part(self, j0: int, j1: int) -> LumitexelTile:
        """Local surfels ``j0:j1`` as a tile of their own (global ``start + j0 : start + j1``; views, no copies).

        The per-sample arrays a stage derives (directions, frames, gathers)
        then exist for one part at a time: a tile's stages run part by part to
        bound their memory (:mod:`faceskin.fit.pipeline`).
        """
        j0, j1 = int(j0), int(j1)
        if not 0 <= j0 <= j1 <= self.n_surfels:
            raise InputError(f"part {j0}:{j1} outside the tile's {self.n_surfels} surfels")
        lo, hi = int(self.offsets[j0]), int(self.offsets[j1])
        return LumitexelTile(start=self.start + j0, stop=self.start + j1, offsets=np.asarray(self.offsets[j0:j1 + 1]) - lo,
                             camera=self.camera[lo:hi], light=self.light[lo:hi], fr_cos=self.fr_cos[lo:hi],
                             position=self.position[j0:j1], normal=self.normal[j0:j1],
                             light_position=self.light_position, camera_center=self.camera_center)

    def parts(self, n: int) -> Iterator[LumitexelTile]:
        """The tile in consecutive parts of at most ``n`` surfels (:meth:`part`)."""
        n = max(1, int(n))
        for j0 in range(0, self.n_surfels, n):
            yield self.part(j0, min(j0 + n, self.n_surfels))

    def lumitexel(self, j: int) -> dict[str, np.ndarray]:
        """The samples of local surfel ``j`` as a dict (``camera``, ``light``, ``fr_cos``, ``wi``, ``wo``, ...)."""
        s = slice(int(self.offsets[j]), int(self.offsets[j + 1]))
        return {"camera": self.camera[s], "light": self.light[s], "fr_cos": self.fr_cos[s], "wi": self.wi[s],
                "wo": self.wo[s], "wi_local": self.wi_local[s], "wo_local": self.wo_local[s],
                "cos_i": self.cos_i[s], "cos_o": self.cos_o[s]}


@numba.njit(cache=True, nogil=True)
def _directions_kernel(offsets, position, light, camera, light_pos, cam_center, wi, wo, dist, start, stop):  # pragma: no cover
    """Unit directions to the light and the camera, and the light distance, of surfels ``start:stop``'s samples."""
    for j in range(start, stop):
        px, py, pz = position[j, 0], position[j, 1], position[j, 2]
        for q in range(offsets[j], offsets[j + 1]):
            li, ci = light[q], camera[q]
            ax, ay, az = light_pos[li, 0] - px, light_pos[li, 1] - py, light_pos[li, 2] - pz
            d = np.sqrt(ax * ax + ay * ay + az * az)
            wi[q, 0], wi[q, 1], wi[q, 2] = ax / d, ay / d, az / d
            dist[q] = d
            bx, by, bz = cam_center[ci, 0] - px, cam_center[ci, 1] - py, cam_center[ci, 2] - pz
            e = np.sqrt(bx * bx + by * by + bz * bz)
            wo[q, 0], wo[q, 1], wo[q, 2] = bx / e, by / e, bz / e
