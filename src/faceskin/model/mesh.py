"""A plain triangle mesh: the geometry every module passes around.

Vertices are in millimetres in the world frame of ARCHITECTURE.md (+y up, the
face looks towards +z). Texture coordinates are per vertex (vertices are split
at uv seams), in the glTF convention: uv (0, 0) is the top-left of a texture,
v grows downwards.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(eq=False)
class TriMesh:
    """Triangle mesh with optional per-vertex uvs.

    Attributes
    ----------
    vertices : (V, 3) float64 ndarray, mm
    faces : (F, 3) int64 ndarray, counter-clockwise seen from outside
    uvs : (V, 2) float64 ndarray or None, glTF convention (v down)
    """

    vertices: np.ndarray
    faces: np.ndarray
    uvs: np.ndarray | None = None
    name: str = field(default="mesh")

    def __post_init__(self):
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)
        if self.uvs is not None:
            self.uvs = np.ascontiguousarray(self.uvs, dtype=np.float64)

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    def face_normals(self) -> np.ndarray:
        """(F, 3) unit normals of the triangles (right-hand rule)."""
        v = self.vertices[self.faces]
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return n / np.where(length > 0, length, 1.0)

    def face_areas(self) -> np.ndarray:
        """(F,) triangle areas in mm^2."""
        v = self.vertices[self.faces]
        return 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)

    def vertex_normals(self) -> np.ndarray:
        """(V, 3) area-weighted unit vertex normals."""
        v = self.vertices[self.faces]
        fn = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])  # length = 2 * area
        vn = np.zeros_like(self.vertices)
        for k in range(3):
            np.add.at(vn, self.faces[:, k], fn)
        length = np.linalg.norm(vn, axis=1, keepdims=True)
        return vn / np.where(length > 0, length, 1.0)
