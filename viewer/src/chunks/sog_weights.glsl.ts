// faceskin.render.sum_of_gaussians.sog_weights: the weight w_k of Gaussian k for one channel of a texel,
// the table's energy fraction w_k / Rd interpolated bilinearly in (Rd, log 1/sigma_tr), clamped to the
// table's range, times Rd (d'Eon & Luebke 2007, GPU Gems 3 ch. 14). The table: sogTex, layer k / 4,
// component k % 4; rows Rd, columns log translucency.
export default /* glsl */ `
uniform highp sampler2DArray sogTex;
uniform vec3 sogRd;   // first, last, count
uniform vec3 sogLogTr;
float sog_weights(float rd, float translucency_mm, int k) {
  float x = clamp((rd - sogRd.x) / ((sogRd.y - sogRd.x) / (sogRd.z - 1.0)), 0.0, sogRd.z - 1.0);
  float y = clamp((log(translucency_mm) - sogLogTr.x) / ((sogLogTr.y - sogLogTr.x) / (sogLogTr.z - 1.0)),
                  0.0, sogLogTr.z - 1.0);
  vec4 f = texture(sogTex, vec3((y + 0.5) / sogLogTr.z, (x + 0.5) / sogRd.z, float(k / 4)));
  int c = k - 4 * (k / 4);
  float frac = c == 0 ? f.x : (c == 1 ? f.y : (c == 2 ? f.z : f.w));
  return frac * rd;
}
`;
