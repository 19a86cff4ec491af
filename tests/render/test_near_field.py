"""The hierarchical integrator's near field over sub-texel samples (faceskin.render.near_field).

References: the dipole's closed-form total (a uniformly lit plane gives ``Rd_total E / pi``, a linearly
lit one the same at the query point: the odd part integrates to zero), and the same integral over the
sub-texels as surfels (what the near field approximates with fewer points).
"""

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.model.dipole import rd_translucency_from_coefficients
from faceskin.render.near_field import SubTexelGrid
from faceskin.render.subsurface import build_tree, integrate

SIZE, F, L = 48, 2, 48.0  # a 48 mm plane, 1 mm texels, 2 x 2 sub-texels
SIGMA_S, SIGMA_A = [1.0, 1.2, 1.5], [0.05, 0.08, 0.2]


def lattice(n, side):
    rows, cols = np.mgrid[0:n, 0:n]
    texels = np.stack([rows.ravel(), cols.ravel()], 1)
    pos = np.stack([(cols.ravel() + 0.5) * side / n, (rows.ravel() + 0.5) * side / n, np.zeros(n * n)], 1)
    return texels, pos, np.full(n * n, (side / n) ** 2)


def plane(irradiance):
    """Surfels and their sub-texel grid with ``irradiance(positions) -> (N,)`` on them; the surfels' value is
    their sub-texels' mean (as the renderer's area mean)."""
    tex, pos, area = lattice(SIZE, L)
    ftex, fpos, farea = lattice(F * SIZE, L)
    e_sub = np.repeat(irradiance(fpos)[:, None], 3, 1)
    parent = (ftex[:, 0] // F) * SIZE + ftex[:, 1] // F
    e_t = np.stack([np.bincount(parent, weights=e_sub[:, c]) / F**2 for c in range(3)], 1)
    grid = SubTexelGrid.build(F, tex, pos, ftex, parent, fpos, farea, np.tile([0.0, 0.0, 1.0], (len(fpos), 1)), np.full((SIZE, SIZE, 2), L / SIZE))
    return build_tree(pos, area, e_t), grid.with_irradiance(e_sub), (fpos, farea, e_sub)


QUERY = np.array([[24.0, 24.0, 0.0], [24.3, 23.8, 0.0], [20.55, 26.2, 0.0]])
QUERY_UV = QUERY[:, :2] / L


@pytest.mark.parametrize("slope", [0.0, 0.02])
def test_a_plane_lit_uniformly_or_linearly_gives_the_closed_form_total(slope):
    """``M = Rd_total E(x) / pi`` to 0.2 % with the sub-texels (measured: 0.08 %), with the surfels alone (0.04 %) and
    with the core taking the query point's own irradiance (0.08 %)."""
    tree, grid, _ = plane(lambda p: 1.0 + slope * (p[:, 0] - 24.0) + 0.5 * slope * (p[:, 1] - 24.0))
    rd = rd_translucency_from_coefficients(np.array(SIGMA_S), np.array(SIGMA_A))[0]
    e_x = 1.0 + slope * (QUERY[:, 0] - 24.0) + 0.5 * slope * (QUERY[:, 1] - 24.0)
    want = rd[None] * e_x[:, None] / np.pi
    with_grid = integrate(tree, QUERY, SIGMA_S, SIGMA_A, sub_texels=grid, query_uv=QUERY_UV)
    alone = integrate(tree, QUERY, SIGMA_S, SIGMA_A)
    core = integrate(tree, QUERY, SIGMA_S, SIGMA_A, sub_texels=grid, query_uv=QUERY_UV,
                     query_irradiance=np.repeat(e_x[:, None], 3, 1))
    assert np.abs(with_grid / want - 1).max() < 0.002
    assert np.abs(alone / want - 1).max() < 0.002
    assert np.abs(core / want - 1).max() < 0.002


def test_the_near_field_over_sub_texels_follows_the_sub_texel_surfels():
    """A shadow edge 0.3 mm from the query points: with the sub-texel near field the result is the sub-texels-as-surfels'
    (the finer quadrature everywhere) to 1 % of the surfels' own difference from it (measured: 0.24 %)."""
    edge = lambda p: (p[:, 0] > 24.3).astype(float)
    tree, grid, (fpos, farea, e_sub) = plane(edge)
    q = np.array([[24.0, 24.0, 0.0], [24.6, 24.1, 0.0]])
    fine = integrate(build_tree(fpos, farea, e_sub), q, SIGMA_S, SIGMA_A)
    with_grid = integrate(tree, q, SIGMA_S, SIGMA_A, sub_texels=grid, query_uv=q[:, :2] / L)
    alone = integrate(tree, q, SIGMA_S, SIGMA_A)
    assert np.abs(with_grid - fine).max() < 0.01 * np.abs(alone - fine).max()


def test_a_sub_texel_grid_without_its_irradiance_or_uvs_is_refused():
    tree, grid, _ = plane(lambda p: np.ones(len(p)))
    ftex, fpos, farea = lattice(F * SIZE, L)
    parent = (ftex[:, 0] // F) * SIZE + ftex[:, 1] // F
    bare = SubTexelGrid.build(F, *lattice(SIZE, L)[:2], ftex, parent, fpos, farea, np.tile([0.0, 0.0, 1.0], (4 * SIZE * SIZE, 1)), np.full((SIZE, SIZE, 2), 1.0))
    with pytest.raises(InputError, match="irradiance"):
        integrate(tree, QUERY, SIGMA_S, SIGMA_A, sub_texels=bare, query_uv=QUERY_UV)
    with pytest.raises(InputError, match="query_uv"):
        integrate(tree, QUERY, SIGMA_S, SIGMA_A, sub_texels=grid)
    with pytest.raises(InputError, match="E_t per sub-texel"):
        grid.with_irradiance(np.ones((5, 3)))


def test_a_facing_sheet_within_the_near_field_is_summed_as_far_points():
    """Two planes 0.6 mm apart facing each other (a closed slit): uniformly lit, ``M = (2 Rd_total - G(g)) E / pi``
    with ``G(g) = ∫_0^g Rd 2 pi r dr`` (the far sheet seen at distance sqrt(rho^2 + g^2)). With the surfels' normals
    within 0.1 % (measured: 0.005 %); without them the far sheet fills the near field's coverage (measured: +4.5 %,
    +7.7 %, +16.8 % in R, G, B)."""
    from faceskin.model.dipole_kernels import disk_integral
    from faceskin.render.subsurface import dipole_constants

    gap, h = 0.6, 0.5
    g = (np.arange(-60, 61) + 0.5) * h
    xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    pos = np.concatenate([np.column_stack([xy, np.zeros(len(xy))]), np.column_stack([xy, np.full(len(xy), gap)])])
    nrm = np.concatenate([np.tile([0.0, 0.0, 1.0], (len(xy), 1)), np.tile([0.0, 0.0, -1.0], (len(xy), 1))])
    area, e = np.full(len(pos), h * h), np.ones((len(pos), 3))
    q, qn = np.array([[0.1, -0.2, 0.0]]), np.array([[0.0, 0.0, 1.0]])
    k = dipole_constants(SIGMA_S, SIGMA_A)  # (3, 4): one material
    total = np.array([disk_integral(1e4, *k[c]) for c in range(3)])
    want = (2 * total - np.array([disk_integral(gap, *k[c]) for c in range(3)])) / np.pi
    sheets = integrate(build_tree(pos, area, e, normals=nrm), q, SIGMA_S, SIGMA_A, query_normals=qn)[0]
    plain = integrate(build_tree(pos, area, e), q, SIGMA_S, SIGMA_A)[0]
    assert np.abs(sheets / want - 1).max() < 1e-3
    assert (plain / want - 1).min() > 0.02
