// faceskin.model.fresnel.fresnel_reflectance / fr_dielectric_scalar: unpolarised dielectric Fresnel
// reflectance of light arriving from outside (Born & Wolf; ARCHITECTURE.md "The model"), and
// fresnel_transmittance = 1 - Fr. cos is clipped to [0, 1]; total internal reflection gives 1.
export default /* glsl */ `
float fresnel_reflectance(float cos_theta, float eta) {
  float c = clamp(cos_theta, 0.0, 1.0);
  float sin2_t = (1.0 - c * c) / (eta * eta);
  if (sin2_t >= 1.0) return 1.0;
  float cos_t = sqrt(1.0 - sin2_t);
  float r_s = (c - eta * cos_t) / (c + eta * cos_t);
  float r_p = (eta * c - cos_t) / (eta * c + cos_t);
  return 0.5 * (r_s * r_s + r_p * r_p);
}
float fresnel_transmittance(float cos_theta, float eta) {
  return cos_theta <= 0.0 ? 0.0 : 1.0 - fresnel_reflectance(cos_theta, eta);
}
`;
