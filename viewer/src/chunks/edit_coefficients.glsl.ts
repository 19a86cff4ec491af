// faceskin.edit.brdf.edit_coefficients over faceskin.model.energy.energy_project (exact=False): a texel's
// coefficients moved by a trait combination inside the edit region (PAPER.md §11),
//   c' = project(c + r d),   d = sum_t w_t d_t (faceskin.viewer.traits; r the region weight, 0: unchanged),
// project clamping at 0 and scaling the texel to the energy target where its peak directional albedo
// exceeds it: A(theta) = c . row(theta) (linear space, exact) or the Minkowski bound (c . row(theta))^3
// (cube-root space; the editor scales by the exact albedo there, a little less), scale target / A (linear)
// or (target / A)^(1/3) (cube-root). The rows are faceskin.model.energy.energy_rows over the page's
// coefficients (energyRows: x the group of four, y the incidence angle). Needs cubeSpace (surface_brdf).
export default /* glsl */ `
uniform highp sampler2D energyRows;
uniform int nEnergy;
uniform float energyTarget;
void edit_coefficients(inout vec4 c[MAX_BASIS_GROUPS], vec4 d[MAX_BASIS_GROUPS], float r, int groups) {
  if (r <= 0.0) return;
  for (int g = 0; g < MAX_BASIS_GROUPS; g++) {
    if (g >= groups) break;
    c[g] = max(c[g] + r * d[g], 0.0);
  }
  float peak = 0.0;
  for (int t = 0; t < N_ENERGY_MAX; t++) {
    if (t >= nEnergy) break;
    float a = 0.0;
    for (int g = 0; g < MAX_BASIS_GROUPS; g++) {
      if (g >= groups) break;
      a += dot(c[g], texelFetch(energyRows, ivec2(g, t), 0));
    }
    if (cubeSpace) a = a * a * a;
    peak = max(peak, a);
  }
  if (peak > energyTarget) {
    float s = energyTarget / peak;
    if (cubeSpace) s = pow(s, 1.0 / 3.0);
    for (int g = 0; g < MAX_BASIS_GROUPS; g++) {
      if (g >= groups) break;
      c[g] *= s;
    }
  }
}
`;
