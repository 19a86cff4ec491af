// The shader chunks against the values the Python model exported (scene.json "checks"): each chunk's
// function evaluated on the GPU at the Python inputs, read back as float32, compared by relative error.
import * as THREE from "three";
import { Model, MAX_BASIS_GROUPS } from "./skin";

const N = 64;

export interface CheckResult { name: string; max_rel_error: number; n: number }

export function runChecks(renderer: THREE.WebGLRenderer, model: Model): CheckResult[] {
  const c = model.scene.checks;
  const sc = model.scene;
  const [nh, nd, npd] = sc.basis.shape;
  const nb = c.surface_brdf.wi.length;
  const groups = sc.basis.groups;
  const coef = new Float32Array(N * MAX_BASIS_GROUPS * 4);
  c.surface_brdf.coeffs.forEach((row: number[], i: number) => row.forEach((v, k) => { coef[(i * MAX_BASIS_GROUPS + (k >> 2)) * 4 + (k & 3)] = v; }));
  const coefTex = new THREE.DataTexture(coef, MAX_BASIS_GROUPS, N, THREE.RGBAFormat, THREE.FloatType);
  coefTex.needsUpdate = true;
  const vec = (a: number[][]) => Array.from({ length: N }, (_, i) => new THREE.Vector3().fromArray(a[i] ?? [0, 0, 1]));
  const nsog = c.sog_weights.rd.length;
  const nk = sc.sog.variances_mm2.length;
  const mat = new THREE.ShaderMaterial({
    glslVersion: THREE.GLSL3,
    defines: { MAX_BASIS_GROUPS, BASIS_NTH: nh.toFixed(1), BASIS_NTD: nd.toFixed(1), BASIS_NPD: npd.toFixed(1), N_CHECK: N },
    uniforms: {
      eta: { value: sc.eta }, cosines: { value: c.fresnel_reflectance.cos.concat(Array(N).fill(0)).slice(0, N) },
      wis: { value: vec(c.surface_brdf.wi) }, wos: { value: vec(c.surface_brdf.wo) }, coefTex: { value: coefTex },
      basisTex: { value: model.basis }, basisGroups: { value: groups }, cubeSpace: { value: sc.fit_space === "cube-root" },
      surfaceFresnel: { value: sc.surface_fresnel }, sogTex: { value: model.sog },
      sogRd: { value: new THREE.Vector3().fromArray(sc.sog.rd) },
      sogLogTr: { value: new THREE.Vector3().fromArray(sc.sog.log_translucency) },
      sogIn: { value: Array.from({ length: N }, (_, i) => new THREE.Vector2(c.sog_weights.rd[i] ?? 0.5, c.sog_weights.translucency[i] ?? 1)) },
    },
    vertexShader: `out vec2 vUv; void main() { vUv = uv; gl_Position = vec4(position.xy * 2.0, 0.0, 1.0); }`,
    fragmentShader: /* glsl */ `
      uniform float eta; uniform float cosines[N_CHECK]; uniform vec3 wis[N_CHECK]; uniform vec3 wos[N_CHECK];
      uniform sampler2D coefTex; uniform vec2 sogIn[N_CHECK];
      out vec4 outColor;
      #include <faceskin_fresnel_reflectance>
      #include <faceskin_halfdiff>
      #include <faceskin_surface_brdf>
      #include <faceskin_sog_weights>
      int row;
      vec4 coeff_group(vec2 uv, int g) { return texelFetch(coefTex, ivec2(g, row), 0); }
      void main() {
        int x = int(gl_FragCoord.x); int y = int(gl_FragCoord.y);
        float v = 0.0;
        if (y == 0) v = fresnel_reflectance(cosines[x], eta);
        else if (y == 1) { row = x; v = surface_brdf(basis_combination(wis[x], wos[x], vec2(0.0)), wis[x].z, eta); }
        else { int k = y - 2; v = sog_weights(sogIn[x].x, sogIn[x].y, k); }
        outColor = vec4(v, 0.0, 0.0, 1.0);
      }`,
  });
  const rows = 2 + nk;
  const target = new THREE.WebGLRenderTarget(N, rows, { type: THREE.FloatType, format: THREE.RGBAFormat,
    minFilter: THREE.NearestFilter, magFilter: THREE.NearestFilter, depthBuffer: false });
  const scene = new THREE.Scene();
  const quad = new THREE.Mesh(new THREE.PlaneGeometry(1, 1), mat);
  quad.frustumCulled = false;
  scene.add(quad);
  const prev = renderer.getRenderTarget();
  renderer.setRenderTarget(target);
  renderer.render(scene, new THREE.OrthographicCamera(-1, 1, 1, -1, 0, 1));
  const out = new Float32Array(N * rows * 4);
  renderer.readRenderTargetPixels(target, 0, 0, N, rows, out);
  renderer.setRenderTarget(prev);
  target.dispose(); mat.dispose(); coefTex.dispose();
  const at = (x: number, y: number) => out[(y * N + x) * 4];
  const rel = (got: number, want: number) => Math.abs(got - want) / Math.max(Math.abs(want), 1e-6);
  const fr = c.fresnel_reflectance.value.map((w: number, i: number) => rel(at(i, 0), w));
  const bs = c.surface_brdf.value.map((w: number, i: number) => rel(at(i, 1), w));
  const sg: number[] = [];
  for (let i = 0; i < nsog; i++) for (let k = 0; k < nk; k++) {
    const want = c.sog_weights.value[i][k];
    sg.push(Math.abs(at(i, 2 + k) - want) / Math.max(c.sog_weights.rd[i], 1e-6));  // relative to the total Rd
  }
  void nb;
  return [
    { name: "fresnel_reflectance", max_rel_error: Math.max(...fr), n: fr.length },
    { name: "surface_brdf", max_rel_error: Math.max(...bs), n: bs.length },
    { name: "sog_weights", max_rel_error: Math.max(...sg), n: sg.length },
  ];
}
