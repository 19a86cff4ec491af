// faceskin.model.halfdiff.halfdiff_one and faceskin.model.skin.local_frame: Rusinkiewicz (1998)
// half/difference angles of a local-frame direction pair (normal +z), and the Duff et al. 2017
// orthonormal frame around a normal (rows t, s, n). Returns (theta_h, phi_h, theta_d, phi_d).
export default /* glsl */ `
mat3 local_frame(vec3 n) {
  float sgn = n.z >= 0.0 ? 1.0 : -1.0;
  float a = -1.0 / (sgn + n.z);
  float b = n.x * n.y * a;
  vec3 t = vec3(1.0 + sgn * n.x * n.x * a, sgn * b, -sgn * n.x);
  vec3 s = vec3(b, sgn + n.y * n.y * a, -n.y);
  return mat3(t, s, n);  // columns; transpose(frame) * d = (d.t, d.s, d.n)
}
vec4 halfdiff_one(vec3 wi, vec3 wo) {
  vec3 h = wi + wo;
  float len = length(h);
  h = len > 0.0 ? h / len : vec3(0.0, 0.0, 1.0);
  float theta_h = acos(clamp(h.z, -1.0, 1.0));
  float phi_h = atan(h.y, h.x);
  float r = length(h.xy);
  float cp = r > 0.0 ? h.x / r : 1.0;
  float sp = r > 0.0 ? h.y / r : 0.0;
  float tx = wi.x * cp + wi.y * sp;
  float ty = wi.y * cp - wi.x * sp;
  float tz = wi.z;
  float dx = tx * h.z - tz * r;
  float dy = ty;
  float dz = tz * h.z + tx * r;
  float theta_d = acos(clamp(dz, -1.0, 1.0));
  float phi_d = atan(dy, dx);
  return vec4(theta_h, phi_h, theta_d, phi_d);
}
`;
