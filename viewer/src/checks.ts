// The shader chunks against the values the Python model exported (scene.json "checks"): each chunk's
// function evaluated on the GPU at the Python inputs, read back as float32, compared by relative error.
import * as THREE from "three";
import { Model, MAX_BASIS_GROUPS, N_ENERGY_MAX } from "./skin";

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
  // edit_coefficients (with --db): per check x, texel coefficients then the trait change, groups side by side
  const ec = c.edit_coefficients;
  const ne = ec ? ec.coeffs.length : 0;
  const editIn = new Float32Array(N * 2 * MAX_BASIS_GROUPS * 4);
  if (ec) for (let i = 0; i < ne; i++) for (let k = 0; k < groups * 4; k++) {
    editIn[(i * 2 * MAX_BASIS_GROUPS + (k >> 2)) * 4 + (k & 3)] = ec.coeffs[i][k];
    editIn[(i * 2 * MAX_BASIS_GROUPS + MAX_BASIS_GROUPS + (k >> 2)) * 4 + (k & 3)] = ec.delta[i][k];
  }
  const editTex = new THREE.DataTexture(editIn, 2 * MAX_BASIS_GROUPS, N, THREE.RGBAFormat, THREE.FloatType);
  editTex.needsUpdate = true;
  const editRows = ec ? groups * 4 : 0;
  const vec = (a: number[][]) => Array.from({ length: N }, (_, i) => new THREE.Vector3().fromArray(a[i] ?? [0, 0, 1]));
  const nsog = c.sog_weights.rd.length;
  const nk = sc.sog.variances_mm2.length;
  const mat = new THREE.ShaderMaterial({
    glslVersion: THREE.GLSL3,
    defines: { MAX_BASIS_GROUPS, N_ENERGY_MAX, BASIS_NTH: nh.toFixed(1), BASIS_NTD: nd.toFixed(1), BASIS_NPD: npd.toFixed(1), N_CHECK: N,
      N_GAUSSIANS: nk },
    uniforms: {
      eta: { value: sc.eta }, cosines: { value: c.fresnel_reflectance.cos.concat(Array(N).fill(0)).slice(0, N) },
      wis: { value: vec(c.surface_brdf.wi) }, wos: { value: vec(c.surface_brdf.wo) }, coefTex: { value: coefTex },
      basisTex: { value: model.basis }, basisGroups: { value: groups }, cubeSpace: { value: sc.fit_space === "cube-root" },
      surfaceFresnel: { value: sc.surface_fresnel }, sogTex: { value: model.sog },
      sogRd: { value: new THREE.Vector3().fromArray(sc.sog.rd) },
      sogLogTr: { value: new THREE.Vector3().fromArray(sc.sog.log_translucency) },
      editTex: { value: editTex }, energyRows: { value: model.energyRows },
      nEnergy: { value: sc.traits?.n_energy ?? 0 }, energyTarget: { value: sc.traits?.energy_target ?? 1 },
      sogIn: { value: Array.from({ length: N }, (_, i) => new THREE.Vector2(c.sog_weights.rd[i] ?? 0.5, c.sog_weights.translucency[i] ?? 1)) },
    },
    vertexShader: `out vec2 vUv; void main() { vUv = uv; gl_Position = vec4(position.xy * 2.0, 0.0, 1.0); }`,
    fragmentShader: /* glsl */ `
      uniform float eta; uniform float cosines[N_CHECK]; uniform vec3 wis[N_CHECK]; uniform vec3 wos[N_CHECK];
      uniform sampler2D coefTex; uniform vec2 sogIn[N_CHECK]; uniform sampler2D editTex;
      out vec4 outColor;
      #include <faceskin_fresnel_reflectance>
      #include <faceskin_halfdiff>
      #include <faceskin_surface_brdf>
      #include <faceskin_sog_weights>
      #include <faceskin_edit_coefficients>
      int row;
      vec4 coeff_group(vec2 uv, int g) { return texelFetch(coefTex, ivec2(g, row), 0); }
      void main() {
        int x = int(gl_FragCoord.x); int y = int(gl_FragCoord.y);
        float v = 0.0;
        if (y == 0) v = fresnel_reflectance(cosines[x], eta);
        else if (y == 1) { row = x; v = surface_brdf(basis_combination(wis[x], wos[x], vec2(0.0)), wis[x].z, eta); }
        else if (y < 2 + N_GAUSSIANS) { int k = y - 2; v = sog_weights(sogIn[x].x, sogIn[x].y, k); }
        else {
          vec4 cc[MAX_BASIS_GROUPS]; vec4 dd[MAX_BASIS_GROUPS];
          for (int g = 0; g < MAX_BASIS_GROUPS; g++) {
            cc[g] = texelFetch(editTex, ivec2(g, x), 0); dd[g] = texelFetch(editTex, ivec2(MAX_BASIS_GROUPS + g, x), 0);
          }
          edit_coefficients(cc, dd, 1.0, basisGroups);
          int k = y - 2 - N_GAUSSIANS;
          v = cc[k >> 2][k & 3];
        }
        outColor = vec4(v, 0.0, 0.0, 1.0);
      }`,
  });
  const rows = 2 + nk + editRows;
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
  target.dispose(); mat.dispose(); coefTex.dispose(); editTex.dispose();
  const at = (x: number, y: number) => out[(y * N + x) * 4];
  const rel = (got: number, want: number) => Math.abs(got - want) / Math.max(Math.abs(want), 1e-6);
  const fr = c.fresnel_reflectance.value.map((w: number, i: number) => rel(at(i, 0), w));
  const bs = c.surface_brdf.value.map((w: number, i: number) => rel(at(i, 1), w));
  const sg: number[] = [];
  for (let i = 0; i < nsog; i++) for (let k = 0; k < nk; k++) {
    const want = c.sog_weights.value[i][k];
    sg.push(Math.abs(at(i, 2 + k) - want) / Math.max(c.sog_weights.rd[i], 1e-6));  // relative to the total Rd
  }
  // edit_coefficients: each vector's largest error relative to its largest coefficient
  const ed: number[] = [];
  for (let i = 0; i < ne; i++) {
    const want: number[] = ec.value[i];
    const top = Math.max(...want.map(Math.abs), 1e-6);
    ed.push(Math.max(...want.map((w, k) => Math.abs(at(i, 2 + nk + k) - w))) / top);
  }
  void nb;
  const results: CheckResult[] = [
    { name: "fresnel_reflectance", max_rel_error: Math.max(...fr), n: fr.length },
    { name: "surface_brdf", max_rel_error: Math.max(...bs), n: bs.length },
    { name: "sog_weights", max_rel_error: Math.max(...sg), n: sg.length },
  ];
  if (ec) results.push({ name: "edit_coefficients", max_rel_error: Math.max(...ed), n: ed.length });
  return results;
}
