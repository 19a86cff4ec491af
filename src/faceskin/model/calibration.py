"""Calibration types of a capture rig: cameras (OpenCV pinhole) and point lights.

These are plain data shared by ``rig`` (which builds the dome), ``io`` (which
reads and writes ``rig.json``), ``render`` and ``fit``. They live in ``model``
so that ``io`` can read them without importing scene code.

Conventions (ARCHITECTURE.md): mm; world-to-camera ``x_cam = R x_world + t``;
camera x right, y down, z forward; pixel centres at integer + 0.5, so the pixel
``(col, row)`` covers ``[col, col+1) x [row, row+1)`` in ``K @ x_cam / z``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(eq=False)
class Camera:
    """OpenCV pinhole camera.

    Attributes
    ----------
    K : (3, 3) float64 intrinsics (pixels)
    R : (3, 3) float64 world-to-camera rotation
    t : (3,) float64 world-to-camera translation (mm)
    width, height : image size in pixels
    name : e.g. ``"cam00"``
    """

    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int
    name: str = "cam"

    def __post_init__(self):
        self.K = np.asarray(self.K, dtype=np.float64).reshape(3, 3)
        self.R = np.asarray(self.R, dtype=np.float64).reshape(3, 3)
        self.t = np.asarray(self.t, dtype=np.float64).reshape(3)
        self.width = int(self.width)
        self.height = int(self.height)

    @property
    def center(self) -> np.ndarray:
        """(3,) camera centre in world coordinates (mm): ``-R^T t``."""
        return -self.R.T @ self.t

    def world_from_camera(self) -> np.ndarray:
        """(4, 4) camera-to-world transform."""
        m = np.eye(4)
        m[:3, :3] = self.R.T
        m[:3, 3] = self.center
        return m

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project (N, 3) world points; returns (N, 2) pixel coords (x, y) and (N,) depth z (mm)."""
        # einsum, not ``@``: numpy's matmul of tall (N, 3) arrays is slow (seconds for 10^6 rows here)
        pc = np.einsum("ij,nj->ni", self.R, np.asarray(points, dtype=np.float64)) + self.t
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uvw = np.einsum("ij,nj->ni", self.K, pc)
            xy = uvw[:, :2] / uvw[:, 2:3]
        return xy, z

    def pixel_rays(self, xy: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World-space ray origins and unit directions through pixel positions.

        ``xy`` is (N, 2) continuous pixel coordinates; default: every pixel centre,
        row-major (row 0 first), N = width * height.
        """
        if xy is None:
            cols, rows = np.meshgrid(np.arange(self.width) + 0.5, np.arange(self.height) + 0.5)
            xy = np.stack([cols.ravel(), rows.ravel()], axis=1)
        xy = np.asarray(xy, dtype=np.float64)
        pix = np.concatenate([xy, np.ones((xy.shape[0], 1))], axis=1)
        d_cam = np.einsum("ij,nj->ni", np.linalg.inv(self.K), pix)
        d = np.einsum("ji,nj->ni", self.R, d_cam)  # R^T d_cam
        d /= np.sqrt(np.einsum("ni,ni->n", d, d))[:, None]
        o = np.broadcast_to(self.center, d.shape).copy()
        return o, d


@dataclass(eq=False)
class Light:
    """A point light (an LED of the dome), optionally with a disk radius.

    Attributes
    ----------
    position : (3,) mm
    intensity : (3,) RGB radiant intensity; irradiance at distance d is ``I cos / d^2``
    radius : mm, the emitter's disk radius (0 = ideal point); used for the
        basis' disk filter (PAPER.md §4) and for soft shadows.
    name : e.g. ``"light000"``
    """

    position: np.ndarray
    intensity: np.ndarray
    radius: float = 0.0
    name: str = "light"

    def __post_init__(self):
        self.position = np.asarray(self.position, dtype=np.float64).reshape(3)
        self.intensity = np.asarray(self.intensity, dtype=np.float64).reshape(3)
        self.radius = float(self.radius)


@dataclass(eq=False)
class Rig:
    """Cameras, lights and exposure settings of a capture.

    ``exposures`` are relative exposure times of the bracketed shots merged to
    HDR (e.g. ``[1.0, 1/16]``); ``full_well`` is the sensor's saturation level in
    the units of the merged images at exposure 1.
    """

    cameras: list[Camera]
    lights: list[Light]
    exposures: list[float] = field(default_factory=lambda: [1.0])
    full_well: float = float("inf")
    head_center: np.ndarray = field(default_factory=lambda: np.zeros(3))
    head_radius: float = 0.0  # mm; lights must be farther than this from head_center
    metadata: dict = field(default_factory=dict)
