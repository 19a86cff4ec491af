// faceskin.model.skin.surface_brdf_scalar over faceskin.model.brdf.BRDFBasis.evaluate: the model's surface
// BRDF Fr(eta, cos_i) fs with fs = sum_k c_k b_k in the fit space (cube-root: cubed after the sum; PAPER.md
// §1, §4). The basis lives in one 3D texture in MERL half/diff bins (theta_h square-root mapped, theta_d,
// phi_d over [0, pi) by reciprocity), resampled to BASIS_N* bins by faceskin.viewer.assets.resample_basis;
// four basis BRDFs per RGBA group, the groups side by side along x, each padded by one phi_d bin at either
// end (phi_d is periodic). The includer defines coeff_group(uv, g): the coefficients of group g at uv.
// Needs halfdiff and fresnel_reflectance.
export default /* glsl */ `
uniform highp sampler3D basisTex;
uniform int basisGroups;
uniform bool cubeSpace;
uniform bool surfaceFresnel;
vec4 coeff_group(vec2 uv, int g);
float basis_combination(vec3 wi, vec3 wo, vec2 uv) {
  vec4 hd = halfdiff_one(wi, wo);
  const float HALF_PI = 1.5707963267948966;
  const float PI = 3.141592653589793;
  float ch = hd.x <= 0.0 ? 0.0 : sqrt(hd.x / HALF_PI) * BASIS_NTH;
  float cd = hd.z / HALF_PI * BASIS_NTD;
  float pd = hd.w < 0.0 ? hd.w + PI : hd.w;
  float cp = clamp(pd / PI * BASIS_NPD, 0.0, BASIS_NPD);
  float z = clamp(ch, 0.5, BASIS_NTH - 0.5) / BASIS_NTH;
  float y = clamp(cd, 0.5, BASIS_NTD - 0.5) / BASIS_NTD;
  float width = float(basisGroups) * (BASIS_NPD + 2.0);
  float fs = 0.0;
  for (int g = 0; g < MAX_BASIS_GROUPS; g++) {
    if (g >= basisGroups) break;
    float x = (float(g) * (BASIS_NPD + 2.0) + 1.0 + cp) / width;
    fs += dot(texture(basisTex, vec3(x, y, z)), coeff_group(uv, g));
  }
  return fs;
}
float surface_brdf(float fs, float cos_i, float eta) {
  float f = max(fs, 0.0);
  if (cubeSpace) f = f * f * f;
  if (surfaceFresnel) f *= fresnel_reflectance(cos_i, eta);
  return f;
}
`;
