// faceskin.render.diffusion.TextureDiffusion: one 1-D pass of the incremental Gaussian blur of the state
// (E_t c, c) on the texture atlas, the kernel's width in texels sqrt(dv) / (mm per texel) at the output
// texel (stretch map, d'Eon & Luebke 2007 §14.5.2); normalised convolution (Knutsson & Westin 1993): the
// coverage c is blurred alike and divided out when accumulating. At most 2 MAX_TAPS + 1 taps, spread over
// +-4 sigma (wider kernels sample sparser, filtered by the hardware).
export default /* glsl */ `
uniform sampler2D stateTex;
uniform sampler2D stretchTex;
uniform vec2 blurDir;       // (1, 0): along u; (0, 1): along v
uniform float sigmaMM;      // sqrt(v_k - v_{k-1}), mm
uniform float texSize;
vec4 texture_diffusion_pass(vec2 uv) {
  vec4 s = texture(stretchTex, uv);
  float mpt = blurDir.x > 0.5 ? s.x : s.y;
  float sigma = sigmaMM / max(mpt, 1e-6);
  if (sigma < 0.05) return texture(stateTex, uv);
  int n = int(min(ceil(4.0 * sigma), float(MAX_TAPS)));
  float stp = 4.0 * sigma / float(n);
  vec4 acc = vec4(0.0);
  float wsum = 0.0;
  for (int i = -MAX_TAPS; i <= MAX_TAPS; i++) {
    if (i < -n || i > n) continue;
    float x = float(i) * stp;
    float w = exp(-0.5 * x * x / (sigma * sigma));
    acc += w * texture(stateTex, uv + blurDir * (x / texSize));
    wsum += w;
  }
  return acc / wsum;
}
`;
