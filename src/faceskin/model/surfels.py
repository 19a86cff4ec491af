"""Surfels: oriented point samples of the face surface, and the set whose lumitexels are measured (PAPER.md §2).

These are plain data shared by ``geometry`` (which makes surfels from a mesh,
:mod:`faceskin.geometry.surfels`), ``fit`` (which measures a lumitexel per
surfel, :mod:`faceskin.fit.lumitexels`) and ``io`` (which stores them with
the lumitexels, :mod:`faceskin.io.lumitexel_store`). They live in ``model``
so that ``io`` can read and write them without importing geometry code.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from faceskin.model.mesh import TriMesh

__all__ = ["SurfelSet", "Surfels"]


@dataclass(eq=False)
class Surfels:
    """An unstructured list of oriented surface samples.

    Attributes
    ----------
    position : (N, 3) float64 ndarray, mm
    normal : (N, 3) float64 ndarray, unit, outward
    area : (N,) float64 ndarray, mm^2
        Surface area each surfel stands for; the areas sum to the sampled area.
    uv : (N, 2) float64 ndarray
        Texture coordinate (glTF convention); NaN when the mesh has no uvs.
    face : (N,) int64 ndarray
        Source triangle of the mesh the surfel lies on.
    bary : (N, 2) float64 ndarray
        Position within ``face`` as Embree barycentrics ``(u, v)`` (weights
        ``1 - u - v, u, v`` of the triangle's corners 0, 1, 2), so per-vertex
        data can be interpolated with :func:`faceskin.geometry.raycast.interpolate`.
    """

    position: np.ndarray
    normal: np.ndarray
    area: np.ndarray
    uv: np.ndarray
    face: np.ndarray
    bary: np.ndarray

    def __len__(self) -> int:
        return int(self.position.shape[0])

    def subset(self, index: np.ndarray) -> Surfels:
        """The surfels selected by ``index`` (a bool mask or integer indices)."""
        return Surfels(
            position=self.position[index],
            normal=self.normal[index],
            area=self.area[index],
            uv=self.uv[index],
            face=self.face[index],
            bary=self.bary[index],
        )


@dataclass(eq=False)
class SurfelSet:
    """The surface points whose lumitexels are measured.

    Made by :func:`faceskin.fit.lumitexels.texture_surfels` (one surfel per
    texel) or :func:`faceskin.fit.lumitexels.subdivided_surfels` (one per
    vertex of the subdivided scan).

    Attributes
    ----------
    surfels : Surfels
        Positions (mm), unit smooth normals, areas (mm^2), uvs.
    horizon_normal : (N, 3) float64
        Normal of the horizon / self-shadow test and of the shadow-ray offset:
        the triangle's normal for texture surfels, the vertex normal for vertex surfels.
    mesh : TriMesh
        The surface the surfels lie on, against which visibility rays are cast.
    texels : (N, 2) int64 or None
        ``(row, col)`` of each surfel's texel in a ``size x size`` map
        (texture surfels), None for vertex surfels.
    size : int or None
        The map resolution of ``texels``.
    kind : str
        ``"texture"`` or ``"vertex"``.
    """

    surfels: Surfels
    horizon_normal: np.ndarray
    mesh: TriMesh
    texels: np.ndarray | None = None
    size: int | None = None
    kind: str = "texture"

    def __len__(self) -> int:
        return len(self.surfels)
