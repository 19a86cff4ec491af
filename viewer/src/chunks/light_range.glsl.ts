// faceskin.render.direct_lighting.light_range: the unit direction wi to point light l, its squared distance,
// and cos_i = n . wi, 0 below the shading or the geometric horizon or in shadow. The Python renderer traces a
// shadow ray (Embree); the page looks the light's shadow map up instead: layer l of shadowTex holds
// 1 / (distance to the nearest surface) seen from the light through lightViewProj[l] (0: nothing there).
export default /* glsl */ `
uniform vec3 lightPos[MAX_LIGHTS];
uniform vec3 lightIntensity[MAX_LIGHTS];
uniform mat4 lightViewProj[MAX_LIGHTS];
uniform int nLights;
uniform bool shadowsOn;
uniform highp sampler2DArray shadowTex;
float light_range(vec3 p, vec3 n, vec3 gn, int l, out vec3 wi, out float dist2) {
  vec3 d = lightPos[l] - p;
  dist2 = dot(d, d);
  float dist = sqrt(dist2);
  wi = d / dist;
  float c = dot(n, wi);
  float g = dot(gn, wi);
  if (c <= 0.0 || g <= 0.0) return 0.0;
  if (shadowsOn) {
    vec4 clip = lightViewProj[l] * vec4(p, 1.0);
    vec2 st = clip.xy / clip.w * 0.5 + 0.5;
    float inv = texture(shadowTex, vec3(st, float(l))).r;
    float bias = SHADOW_BIAS_MM * (1.0 + 2.0 * sqrt(1.0 - g * g) / max(g, 0.2));
    if (inv > 0.0 && dist - bias > 1.0 / inv) return 0.0;
  }
  return c;
}
`;
