// The faceskin material: a SkinModel rendered by its own terms (ARCHITECTURE.md "The model").
//   L = Fr(eta, wi) fs(x, wi, wo) E(wi)                        surface: the basis BRDFs and coefficient maps
//     + Ft(eta, wo) (1/pi) sum_k w_k (G_k * E_t)(x)            subsurface: texture-space diffusion (SoG)
// Each frame (when lights or translucency change): E_t on the atlas, 10 incremental separable blurs with
// per-texel widths, each accumulated with its per-texel, per-channel weights; then the view.
import * as THREE from "three";
import fresnel_reflectance from "./chunks/fresnel_reflectance.glsl";
import edit_coefficients from "./chunks/edit_coefficients.glsl";
import halfdiff from "./chunks/halfdiff.glsl";
import light_range from "./chunks/light_range.glsl";
import sog_weights from "./chunks/sog_weights.glsl";
import surface_brdf from "./chunks/surface_brdf.glsl";
import texture_diffusion from "./chunks/texture_diffusion.glsl";
import transmitted_irradiance from "./chunks/transmitted_irradiance.glsl";

export interface Scene {
  eta: number; fit_space: string; surface_fresnel: boolean; map_size: number;
  mesh: { vertices: number; faces: number; center: number[] };
  basis: { shape: number[]; groups: number; names: string[]; scale: number[] };
  sog: { variances_mm2: number[]; rd: number[]; log_translucency: number[]; layers: number };
  camera: { K: number[][]; R: number[][]; t: number[]; width: number; height: number };
  lights: { position: number[]; intensity: number[]; name: string }[];
  environment: { directions: number[][]; irradiance: number[][] };
  checks: any;
  /** With `faceskin view --db`: the traits, each one's coefficient change at weight 1 (page units, G * 4). */
  traits?: { names: string[]; delta: number[][]; energy_target: number; n_energy: number; region_file: string;
    energy_file: string };
}

export const MAX_LIGHTS = 8;
export const MAX_ENV = 32;
export const MAX_BASIS_GROUPS = 16;
export const MAX_TAPS = 24;
export const N_ENERGY_MAX = 32;
export const SHADOW_SIZE = 1024;
/** Shadow-map depth bias at normal incidence (mm), grown with the slope; the Python shadow ray starts 0.02 mm off. */
export const SHADOW_BIAS_MM = 0.4;

const CHUNKS: Record<string, string> = {
  faceskin_fresnel_reflectance: fresnel_reflectance, faceskin_halfdiff: halfdiff, faceskin_light_range: light_range,
  faceskin_surface_brdf: surface_brdf, faceskin_sog_weights: sog_weights, faceskin_edit_coefficients: edit_coefficients,
  faceskin_texture_diffusion: texture_diffusion, faceskin_transmitted_irradiance: transmitted_irradiance,
};
for (const [name, code] of Object.entries(CHUNKS)) (THREE.ShaderChunk as any)[name] = code;

async function fetchBin(base: string, name: string): Promise<ArrayBuffer> {
  const r = await fetch(`${base}${name}`);
  if (!r.ok) throw new Error(`cannot load ${name}: HTTP ${r.status}`);
  return r.arrayBuffer();
}

function tex2D(buf: ArrayBuffer, size: number): THREE.DataTexture {
  const t = new THREE.DataTexture(new Uint16Array(buf), size, size, THREE.RGBAFormat, THREE.HalfFloatType);
  t.minFilter = THREE.LinearFilter; t.magFilter = THREE.LinearFilter;
  t.wrapS = t.wrapT = THREE.ClampToEdgeWrapping; t.generateMipmaps = false; t.needsUpdate = true;
  return t;
}

function rt(size: number, w = size, type: THREE.TextureDataType = THREE.HalfFloatType) {
  return new THREE.WebGLRenderTarget(w, size, {
    type, format: THREE.RGBAFormat, minFilter: THREE.LinearFilter, magFilter: THREE.LinearFilter,
    depthBuffer: false, generateMipmaps: false, wrapS: THREE.ClampToEdgeWrapping, wrapT: THREE.ClampToEdgeWrapping,
  });
}

export interface Model {
  scene: Scene; geometry: THREE.BufferGeometry; albedo: THREE.DataTexture; translucency: THREE.DataTexture;
  normal: THREE.DataTexture; stretch: THREE.DataTexture; coeffs: THREE.DataArrayTexture;
  basis: THREE.Data3DTexture; sog: THREE.DataArrayTexture; minMmPerTexel: number;
  /** The trait edits' region (R8, 1 where they apply) and energy rows (G x n_energy); 1x1 zeros without --db. */
  editRegion: THREE.DataTexture; energyRows: THREE.DataTexture;
}

export async function loadModel(base = "assets/"): Promise<Model> {
  const scene: Scene = await (await fetch(`${base}scene.json`)).json();
  const names = ["mesh_positions.bin", "mesh_uvs.bin", "mesh_indices.bin", "albedo.bin", "translucency.bin",
    "normal.bin", "stretch.bin", "coeffs.bin", "basis.bin", "sog.bin"];
  const [pos, uv, idx, alb, tr, nrm, str, cof, bas, sog] = await Promise.all(names.map((n) => fetchBin(base, n)));
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute("position", new THREE.BufferAttribute(new Float32Array(pos), 3));
  geometry.setAttribute("uv", new THREE.BufferAttribute(new Float32Array(uv), 2));
  geometry.setIndex(new THREE.BufferAttribute(new Uint32Array(idx), 1));
  geometry.computeVertexNormals();  // for three's own materials (the benchmark); faceskin shades with the map
  const s = scene.map_size;
  const coeffs = new THREE.DataArrayTexture(new Uint16Array(cof), s, s, scene.basis.groups);
  const [nh, nd, npd] = scene.basis.shape;
  const basis = new THREE.Data3DTexture(new Uint16Array(bas), scene.basis.groups * (npd + 2), nd, nh);
  const sogTex = new THREE.DataArrayTexture(new Uint16Array(sog), scene.sog.log_translucency[2], scene.sog.rd[2],
    scene.sog.layers);
  for (const t of [coeffs, basis, sogTex]) {
    t.format = THREE.RGBAFormat; t.type = THREE.HalfFloatType;
    t.minFilter = THREE.LinearFilter; t.magFilter = THREE.LinearFilter; t.generateMipmaps = false;
    t.wrapS = t.wrapT = THREE.ClampToEdgeWrapping; t.needsUpdate = true;
  }
  basis.wrapR = THREE.ClampToEdgeWrapping;
  // the smallest mm per texel on the chart: a Gaussian narrower than 0.05 texel there is an identity blur
  const sv = new Uint16Array(str);
  let minMpt = Infinity;
  for (let i = 0; i < s * s; i++) {
    if (THREE.DataUtils.fromHalfFloat(sv[4 * i + 2]) > 0.5) {
      minMpt = Math.min(minMpt, THREE.DataUtils.fromHalfFloat(sv[4 * i]), THREE.DataUtils.fromHalfFloat(sv[4 * i + 1]));
    }
  }
  const tt = scene.traits;
  const [reg, rows] = tt ? await Promise.all([fetchBin(base, tt.region_file), fetchBin(base, tt.energy_file)])
    : [new ArrayBuffer(1), new ArrayBuffer(16)];
  const editRegion = new THREE.DataTexture(new Uint8Array(reg), tt ? s : 1, tt ? s : 1, THREE.RedFormat,
    THREE.UnsignedByteType);
  editRegion.minFilter = editRegion.magFilter = THREE.LinearFilter;
  editRegion.unpackAlignment = 1;
  const energyRows = new THREE.DataTexture(new Float32Array(rows), tt ? scene.basis.groups : 1, tt ? tt.n_energy : 1,
    THREE.RGBAFormat, THREE.FloatType);
  energyRows.minFilter = energyRows.magFilter = THREE.NearestFilter;
  for (const t of [editRegion, energyRows]) { t.generateMipmaps = false; t.needsUpdate = true; }
  return { scene, geometry, albedo: tex2D(alb, s), translucency: tex2D(tr, s), normal: tex2D(nrm, s),
    stretch: tex2D(str, s), coeffs, basis, sog: sogTex, minMmPerTexel: minMpt, editRegion, energyRows };
}

function defines(m: Model): Record<string, string | number> {
  const [nh, nd, npd] = m.scene.basis.shape;
  return { MAX_LIGHTS, MAX_ENV, MAX_BASIS_GROUPS, MAX_TAPS, N_ENERGY_MAX, SHADOW_BIAS_MM: SHADOW_BIAS_MM.toFixed(3), BASIS_NTH: nh.toFixed(1), BASIS_NTD: nd.toFixed(1),
    BASIS_NPD: npd.toFixed(1), N_GAUSSIANS: m.scene.sog.variances_mm2.length };
}

const UV_VERTEX = /* glsl */ `
out vec3 vPos; out vec2 vUv;
void main() { vPos = position; vUv = uv; gl_Position = vec4(uv * 2.0 - 1.0, 0.0, 1.0); }`;
const QUAD_VERTEX = /* glsl */ `
out vec2 vUv;
void main() { vUv = uv; gl_Position = vec4(position.xy * 2.0, 0.0, 1.0); }`;

export interface LightSet { positions: number[][]; intensities: number[][]; envDirs: number[][]; envIrr: number[][] }

function lightUniforms(): Record<string, THREE.IUniform> {
  return {
    lightPos: { value: Array.from({ length: MAX_LIGHTS }, () => new THREE.Vector3()) },
    lightIntensity: { value: Array.from({ length: MAX_LIGHTS }, () => new THREE.Vector3()) },
    lightViewProj: { value: Array.from({ length: MAX_LIGHTS }, () => new THREE.Matrix4()) },
    nLights: { value: 0 }, shadowsOn: { value: true }, shadowTex: { value: null },
    envDir: { value: Array.from({ length: MAX_ENV }, () => new THREE.Vector3()) },
    envIrradiance: { value: Array.from({ length: MAX_ENV }, () => new THREE.Vector3()) },
    nEnv: { value: 0 },
  };
}

function setLights(u: Record<string, THREE.IUniform>, l: LightSet) {
  const n = Math.min(l.positions.length, MAX_LIGHTS);
  for (let i = 0; i < MAX_LIGHTS; i++) {
    u.lightPos.value[i].fromArray(i < n ? l.positions[i] : [0, 0, 0]);
    u.lightIntensity.value[i].fromArray(i < n ? l.intensities[i] : [0, 0, 0]);
  }
  u.nLights.value = n;
  const e = Math.min(l.envDirs.length, MAX_ENV);
  for (let i = 0; i < MAX_ENV; i++) {
    u.envDir.value[i].fromArray(i < e ? l.envDirs[i] : [0, 0, 1]);
    u.envIrradiance.value[i].fromArray(i < e ? l.envIrr[i] : [0, 0, 0]);
  }
  u.nEnv.value = e;
}

export type Mode = "full" | "surface" | "subsurface";

/** The faceskin renderer of one model: texture-space passes and the view material. */
export class SkinRenderer {
  readonly model: Model;
  readonly mesh: THREE.Mesh;
  readonly material: THREE.ShaderMaterial;
  translucencyScale = 1.0;
  mode: Mode = "full";
  exposure = 1.0;
  private uvScene = new THREE.Scene();
  private quadScene = new THREE.Scene();
  private quad: THREE.Mesh;
  private ortho = new THREE.OrthographicCamera(-1, 1, 1, -1, 0, 1);
  private irrMat: THREE.ShaderMaterial;
  private blurMat: THREE.ShaderMaterial;
  private accMat: THREE.ShaderMaterial;
  private targets: THREE.WebGLRenderTarget[];
  private exitance: THREE.WebGLRenderTarget;
  private dirty = true;
  private shadowTarget: THREE.WebGLArrayRenderTarget | null = null;
  private shadowMat: THREE.ShaderMaterial;
  private shadowScene = new THREE.Scene();
  private lightCams: THREE.PerspectiveCamera[] = [];
  lights: LightSet;

  constructor(model: Model) {
    this.model = model;
    const sc = model.scene;
    const size = sc.map_size;
    const def = defines(model);
    this.lights = { positions: sc.lights.map((l) => l.position), intensities: sc.lights.map((l) => l.intensity),
      envDirs: sc.environment.directions, envIrr: sc.environment.irradiance };
    this.targets = [rt(size), rt(size), rt(size)];
    this.exitance = rt(size);
    const common = { eta: { value: sc.eta }, albedoMap: { value: model.albedo }, normalMap: { value: model.normal },
      translucencyMap: { value: model.translucency }, stretchTex: { value: model.stretch } };
    this.irrMat = new THREE.ShaderMaterial({
      glslVersion: THREE.GLSL3, defines: def, side: THREE.DoubleSide, depthTest: false, depthWrite: false,
      uniforms: { ...common, ...lightUniforms() },
      vertexShader: UV_VERTEX,
      fragmentShader: /* glsl */ `
        uniform float eta; uniform sampler2D normalMap;
        in vec3 vPos; in vec2 vUv; out vec4 outColor;
        #include <faceskin_fresnel_reflectance>
        #include <faceskin_light_range>
        #include <faceskin_transmitted_irradiance>
        void main() {
          vec3 n = normalize(texture(normalMap, vUv).xyz);
          vec3 gn = normalize(cross(dFdx(vPos), dFdy(vPos)));
          if (dot(gn, n) < 0.0) gn = -gn;
          outColor = vec4(transmitted_irradiance(vPos, n, gn, eta), 1.0);
        }`,
    });
    this.blurMat = new THREE.ShaderMaterial({
      glslVersion: THREE.GLSL3, defines: def, depthTest: false, depthWrite: false,
      uniforms: { stateTex: { value: null }, stretchTex: { value: model.stretch }, blurDir: { value: new THREE.Vector2() },
        sigmaMM: { value: 0 }, texSize: { value: size } },
      vertexShader: QUAD_VERTEX,
      fragmentShader: /* glsl */ `
        in vec2 vUv; out vec4 outColor;
        #include <faceskin_texture_diffusion>
        void main() { outColor = texture_diffusion_pass(vUv); }`,
    });
    this.accMat = new THREE.ShaderMaterial({
      glslVersion: THREE.GLSL3, defines: def, depthTest: false, depthWrite: false,
      blending: THREE.CustomBlending, blendEquation: THREE.AddEquation, blendSrc: THREE.OneFactor,
      blendDst: THREE.OneFactor, blendSrcAlpha: THREE.OneFactor, blendDstAlpha: THREE.OneFactor,
      uniforms: { ...common, stateTex: { value: null }, sogTex: { value: model.sog }, k: { value: 0 },
        translucencyScale: { value: 1 },
        sogRd: { value: new THREE.Vector3().fromArray(sc.sog.rd) },
        sogLogTr: { value: new THREE.Vector3().fromArray(sc.sog.log_translucency) } },
      vertexShader: QUAD_VERTEX,
      fragmentShader: /* glsl */ `
        uniform sampler2D stateTex; uniform sampler2D albedoMap; uniform sampler2D translucencyMap;
        uniform sampler2D stretchTex; uniform int k; uniform float translucencyScale;
        in vec2 vUv; out vec4 outColor;
        #include <faceskin_sog_weights>
        void main() {
          float c = texture(stretchTex, vUv).z;     // uv coverage
          vec4 s = texture(stateTex, vUv);
          vec3 ratio = s.a > 1e-4 ? s.rgb / s.a : vec3(0.0);
          vec3 rd = clamp(texture(albedoMap, vUv).rgb, 1e-3, 0.99);
          vec3 tr = max(texture(translucencyMap, vUv).rgb * translucencyScale, 1e-2);
          vec3 w = vec3(sog_weights(rd.r, tr.r, k), sog_weights(rd.g, tr.g, k), sog_weights(rd.b, tr.b, k));
          outColor = vec4(w * ratio * c, c / float(N_GAUSSIANS));  // (M c, c): a covered-only lookup later
        }`,
    });
    this.quad = new THREE.Mesh(new THREE.PlaneGeometry(1, 1), this.blurMat);
    this.quad.frustumCulled = false;
    this.quadScene.add(this.quad);
    const uvMesh = new THREE.Mesh(model.geometry, this.irrMat);
    uvMesh.frustumCulled = false;
    this.uvScene.add(uvMesh);

    this.material = new THREE.ShaderMaterial({
      glslVersion: THREE.GLSL3, defines: def, side: THREE.DoubleSide,
      uniforms: { ...common, ...lightUniforms(), coeffMaps: { value: model.coeffs }, basisTex: { value: model.basis },
        basisGroups: { value: sc.basis.groups }, cubeSpace: { value: sc.fit_space === "cube-root" },
        surfaceFresnel: { value: sc.surface_fresnel }, exitanceTex: { value: this.exitance.texture },
        traitDelta: { value: Array.from({ length: MAX_BASIS_GROUPS }, () => new THREE.Vector4()) },
        traitEdit: { value: false }, editRegion: { value: model.editRegion }, energyRows: { value: model.energyRows },
        nEnergy: { value: sc.traits?.n_energy ?? 0 }, energyTarget: { value: sc.traits?.energy_target ?? 1 },
        surfaceOn: { value: 1 }, subsurfaceOn: { value: 1 }, envSurface: { value: false }, exposure: { value: 1 }, encodeSRGB: { value: true } },
      vertexShader: /* glsl */ `
        out vec3 vPos; out vec2 vUv;
        void main() { vPos = position; vUv = uv; gl_Position = projectionMatrix * modelViewMatrix * vec4(position, 1.0); }`,
      fragmentShader: /* glsl */ `
        uniform float eta; uniform sampler2D normalMap; uniform highp sampler2DArray coeffMaps;
        uniform sampler2D exitanceTex; uniform float surfaceOn; uniform float subsurfaceOn;
        uniform float exposure; uniform bool encodeSRGB; uniform bool envSurface;
        uniform vec4 traitDelta[MAX_BASIS_GROUPS]; uniform bool traitEdit; uniform sampler2D editRegion;
        in vec3 vPos; in vec2 vUv; out vec4 outColor;
        #include <faceskin_fresnel_reflectance>
        #include <faceskin_halfdiff>
        #include <faceskin_light_range>
        #include <faceskin_transmitted_irradiance>
        #include <faceskin_surface_brdf>
        #include <faceskin_edit_coefficients>
        vec4 coeffs[MAX_BASIS_GROUPS];              // this texel's coefficients, fetched once for every light
        vec4 coeff_group(vec2 uv, int g) { return coeffs[g]; }
        vec3 srgb(vec3 c) {
          c = clamp(c, 0.0, 1.0);
          return mix(12.92 * c, 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055, step(0.0031308, c));
        }
        void main() {
          vec3 n = normalize(texture(normalMap, vUv).xyz);
          vec3 wo = normalize(cameraPosition - vPos);
          vec3 gn = normalize(cross(dFdx(vPos), dFdy(vPos)));
          if (dot(gn, wo) < 0.0) gn = -gn;           // the triangle's normal on the camera's side
          mat3 fr = local_frame(n);
          vec3 wo_l = wo * fr;                          // (wo.t, wo.s, wo.n)
          vec3 surface = vec3(0.0);
          if (surfaceOn > 0.5) {
            for (int g = 0; g < MAX_BASIS_GROUPS; g++) {
              if (g >= basisGroups) break;
              coeffs[g] = texture(coeffMaps, vec3(vUv, float(g)));
            }
            if (traitEdit) edit_coefficients(coeffs, traitDelta, texture(editRegion, vUv).r, basisGroups);
            for (int l = 0; l < MAX_LIGHTS; l++) {
              if (l >= nLights) break;
              vec3 wi; float dist2;
              float c = light_range(vPos, n, gn, l, wi, dist2);
              if (c <= 0.0) continue;
              float f = surface_brdf(basis_combination(wi * fr, wo_l, vUv), c, eta);
              surface += f * lightIntensity[l] * c / dist2;
            }
            for (int l = 0; l < MAX_ENV; l++) {
              if (l >= nEnv || !envSurface) break;
              vec3 wi = envDir[l];
              float c = dot(n, wi);
              if (c <= 0.0 || dot(gn, wi) <= 0.0) continue;
              surface += surface_brdf(basis_combination(wi * fr, wo_l, vUv), c, eta) * envIrradiance[l] * c;
            }
          }
          vec3 sss = vec3(0.0);
          if (subsurfaceOn > 0.5) {
            vec4 m = texture(exitanceTex, vUv);
            vec3 mx = m.a > 1e-4 ? m.rgb / m.a : vec3(0.0);
            sss = fresnel_transmittance(dot(n, wo), eta) * mx / 3.141592653589793;
          }
          vec3 L = (surface + sss) * exposure;
          outColor = vec4(encodeSRGB ? srgb(L) : L, 1.0);
        }`,
    });
    this.mesh = new THREE.Mesh(model.geometry, this.material);
    this.shadowMat = new THREE.ShaderMaterial({
      glslVersion: THREE.GLSL3, side: THREE.DoubleSide,
      uniforms: { lightP: { value: new THREE.Vector3() } },
      vertexShader: `out vec3 vPos; void main() { vPos = position; gl_Position = projectionMatrix * modelViewMatrix * vec4(position, 1.0); }`,
      fragmentShader: `uniform vec3 lightP; in vec3 vPos; out vec4 outColor;
        void main() { outColor = vec4(1.0 / length(vPos - lightP), 0.0, 0.0, 1.0); }`,
    });
    const shadowMesh = new THREE.Mesh(model.geometry, this.shadowMat);
    shadowMesh.frustumCulled = false;
    this.shadowScene.add(shadowMesh);
    this.setLights(this.lights);
  }

  setLights(l: LightSet) {
    this.lights = l;
    // one perspective shadow camera per point light, framing the mesh's bounding sphere
    const geo = this.model.geometry;
    geo.computeBoundingSphere();
    const sphere = geo.boundingSphere!;
    this.lightCams = l.positions.slice(0, MAX_LIGHTS).map((p) => {
      const pos = new THREE.Vector3().fromArray(p);
      const dist = pos.distanceTo(sphere.center);
      const half = Math.asin(Math.min(0.99, sphere.radius * 1.05 / dist));
      const cam = new THREE.PerspectiveCamera(2 * half * 180 / Math.PI, 1, Math.max(1, dist - sphere.radius * 1.1),
        dist + sphere.radius * 1.1);
      cam.position.copy(pos);
      cam.lookAt(sphere.center);
      cam.updateMatrixWorld(true);
      cam.updateProjectionMatrix();
      return cam;
    });
    for (const u of [this.irrMat.uniforms, this.material.uniforms]) {
      this.lightCams.forEach((cam, i) => u.lightViewProj.value[i].multiplyMatrices(cam.projectionMatrix, cam.matrixWorldInverse));
    }
    setLights(this.irrMat.uniforms, l);
    setLights(this.material.uniforms, l);
    this.dirty = true;
  }

  setTranslucency(s: number) { this.translucencyScale = s; this.dirty = true; }

  /** The BRDF traits' blend: d = sum_t w_t d_t into the shader (edit_coefficients); all weights 0: the model's own. */
  setTraitWeights(weights: Record<string, number>) {
    const tt = this.model.scene.traits;
    if (!tt) return;
    const u = this.material.uniforms;
    const d = new Array(MAX_BASIS_GROUPS * 4).fill(0);
    let any = false;
    tt.names.forEach((name, t) => {
      const w = weights[name] ?? 0;
      if (w === 0) return;
      any = true;
      tt.delta[t].forEach((v, k) => { d[k] += w * v; });
    });
    for (let g = 0; g < MAX_BASIS_GROUPS; g++) u.traitDelta.value[g].fromArray(d, 4 * g);
    u.traitEdit.value = any;
  }

  /** Replace the albedo map (the server's edit, albedo.bin's format) and diffuse again. */
  setAlbedo(buf: ArrayBuffer) {
    const t = this.model.albedo;
    (t.image.data as Uint16Array).set(new Uint16Array(buf));
    t.needsUpdate = true;
    this.dirty = true;
  }

  setShadows(on: boolean) {
    this.irrMat.uniforms.shadowsOn.value = on;
    this.material.uniforms.shadowsOn.value = on;
    this.dirty = true;
  }

  /** Each point light's shadow map: 1 / distance to the nearest surface, one layer per light. */
  private renderShadows(renderer: THREE.WebGLRenderer) {
    const n = Math.max(1, this.lightCams.length);
    if (!this.shadowTarget || this.shadowTarget.depth !== n) {
      this.shadowTarget?.dispose();
      this.shadowTarget = new THREE.WebGLArrayRenderTarget(SHADOW_SIZE, SHADOW_SIZE, n, {
        type: THREE.FloatType, format: THREE.RedFormat, minFilter: THREE.NearestFilter, magFilter: THREE.NearestFilter,
        depthBuffer: true, generateMipmaps: false });
    }
    this.lightCams.forEach((cam, i) => {
      this.shadowMat.uniforms.lightP.value.copy(cam.position);
      renderer.setRenderTarget(this.shadowTarget, i);
      renderer.clear();
      renderer.render(this.shadowScene, cam);
    });
    this.irrMat.uniforms.shadowTex.value = this.shadowTarget!.texture;
    this.material.uniforms.shadowTex.value = this.shadowTarget!.texture;
  }

  setMode(m: Mode) {
    this.mode = m;
    this.material.uniforms.surfaceOn.value = m !== "subsurface" ? 1 : 0;
    this.material.uniforms.subsurfaceOn.value = m !== "surface" ? 1 : 0;
  }

  /** The texture-space diffusion: E_t, the incremental blurs, the weighted sum into the exitance target. */
  diffuse(renderer: THREE.WebGLRenderer) {
    const prevTarget = renderer.getRenderTarget();
    const prevAuto = renderer.autoClear;
    const clear = new THREE.Color(); renderer.getClearColor(clear); const alpha = renderer.getClearAlpha();
    renderer.setClearColor(0x000000, 0); renderer.autoClear = true;
    this.renderShadows(renderer);
    let [state, tmp, other] = this.targets;
    renderer.setRenderTarget(state);
    renderer.render(this.uvScene, this.ortho);
    renderer.setRenderTarget(this.exitance); renderer.clear();
    const v = this.model.scene.sog.variances_mm2;
    this.accMat.uniforms.translucencyScale.value = this.translucencyScale;
    let prev = 0;
    for (let k = 0; k < v.length; k++) {
      const sd = Math.sqrt(v[k] - prev);
      prev = v[k];
      if (sd / this.model.minMmPerTexel >= 0.05) {  // narrower everywhere: an identity blur
        this.quad.material = this.blurMat;
        this.blurMat.uniforms.sigmaMM.value = sd;
        this.blurMat.uniforms.stateTex.value = state.texture;
        this.blurMat.uniforms.blurDir.value.set(1, 0);
        renderer.setRenderTarget(tmp); renderer.render(this.quadScene, this.ortho);
        this.blurMat.uniforms.stateTex.value = tmp.texture;
        this.blurMat.uniforms.blurDir.value.set(0, 1);
        renderer.setRenderTarget(other); renderer.render(this.quadScene, this.ortho);
        [state, other] = [other, state];
      }
      this.quad.material = this.accMat;
      this.accMat.uniforms.stateTex.value = state.texture;
      this.accMat.uniforms.k.value = k;
      renderer.autoClear = false;
      renderer.setRenderTarget(this.exitance); renderer.render(this.quadScene, this.ortho);
      renderer.autoClear = true;
    }
    renderer.setRenderTarget(prevTarget);
    renderer.autoClear = prevAuto;
    renderer.setClearColor(clear, alpha);
    this.dirty = false;
  }

  /** Diffuse if the lights or the translucency changed (always, with force: the benchmark). */
  update(renderer: THREE.WebGLRenderer, force = false) { if (this.dirty || force) this.diffuse(renderer); }
}
