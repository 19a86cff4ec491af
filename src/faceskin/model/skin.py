"""``SkinModel``: the fitted (or ground-truth) appearance of one face.

(Skeleton: the data type is fixed here; evaluation is being written.)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from faceskin.model.brdf import BRDFBasis
from faceskin.model.mesh import TriMesh

SCHEMA_VERSION = 1


@dataclass(eq=False)
class SkinModel:
    """Mesh, maps and basis of the Weyrich et al. 2006 skin model (PAPER.md §1).

    Attributes
    ----------
    mesh : TriMesh with uvs, mm
    albedo : (H, W, 3) float32, diffuse reflectance Rd per channel, in [0, 1)
    translucency : (H, W, 3) float32, 1/sigma_tr per channel, mm
    normal : (H, W, 3) float32, unit object-space normals
    coeffs : (H, W, n_basis) float32, non-negative coefficients over ``basis``
    basis : BRDFBasis (its ``space`` is the model's fit space)
    eta : relative index of refraction of the skin surface (1.3)
    provenance : free-form dict (who made it, from what)
    """

    mesh: TriMesh
    albedo: np.ndarray
    translucency: np.ndarray
    normal: np.ndarray
    coeffs: np.ndarray
    basis: BRDFBasis
    eta: float = 1.3
    provenance: dict = field(default_factory=dict)

    @property
    def fit_space(self) -> str:
        return self.basis.space

    @property
    def size(self) -> int:
        return int(self.albedo.shape[0])
