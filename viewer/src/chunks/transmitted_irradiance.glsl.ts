// faceskin.render.renderer.Renderer.transmitted_irradiance: E_t = sum_l Ft(eta, cos_i) E_l at a surface
// point, E = I cos_i / d^2 for a point light (shadowed: light_range), E_perp cos_i for a direction (the
// environment's median-cut samples, unshadowed on the page). Needs fresnel_reflectance and light_range.
export default /* glsl */ `
uniform vec3 envDir[MAX_ENV];
uniform vec3 envIrradiance[MAX_ENV];
uniform int nEnv;
vec3 transmitted_irradiance(vec3 p, vec3 n, vec3 gn, float eta) {
  vec3 e = vec3(0.0);
  for (int l = 0; l < MAX_LIGHTS; l++) {
    if (l >= nLights) break;
    vec3 wi; float dist2;
    float c = light_range(p, n, gn, l, wi, dist2);
    if (c > 0.0) e += fresnel_transmittance(c, eta) * lightIntensity[l] * c / dist2;
  }
  for (int l = 0; l < MAX_ENV; l++) {
    if (l >= nEnv) break;
    vec3 wi = envDir[l];
    float c = dot(n, wi);
    if (c > 0.0 && dot(gn, wi) > 0.0) e += fresnel_transmittance(c, eta) * envIrradiance[l] * c;
  }
  return e;
}
`;
