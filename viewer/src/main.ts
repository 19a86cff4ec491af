// The faceskin viewer page: the model's own material under the dome's lights and an environment; orbit camera;
// surface / subsurface / full; a translucency slider; a screenshot button. window.faceskin: the test hooks.
import * as THREE from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
import { bindScreenshot } from "./screenshot";
import { bindTraits, TraitControls } from "./traits";
import { applyPinhole } from "./camera";
import { runChecks, CheckResult } from "./checks";
import { loadModel, Mode, SkinRenderer } from "./skin";

declare global { interface Window { faceskin: any } }

async function main() {
  const status = document.getElementById("status")!;
  const model = await loadModel("assets/");
  const sc = model.scene;
  const canvas = document.getElementById("view") as HTMLCanvasElement;
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
  renderer.outputColorSpace = THREE.LinearSRGBColorSpace;  // the material encodes sRGB itself
  renderer.setPixelRatio(1);
  const skin = new SkinRenderer(model);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0.16, 0.17, 0.19);
  scene.add(skin.mesh);
  const camera = new THREE.PerspectiveCamera(25, 1, 10, 5000);
  const c = sc.camera;
  const center = new THREE.Vector3().fromArray(sc.mesh.center);
  let fixed = false;
  const controls = new OrbitControls(camera, canvas);
  function resetOrbit() {
    fixed = false;
    camera.matrixAutoUpdate = true;
    const eye = new THREE.Vector3(...[0, 1, 2].map((j) => -(c.R[0][j] * c.t[0] + c.R[1][j] * c.t[1] + c.R[2][j] * c.t[2])));  // -R^T t
    camera.position.copy(eye);
    camera.up.set(0, 1, 0);
    camera.fov = 2 * Math.atan(c.height / (2 * c.K[1][1])) * 180 / Math.PI;
    controls.target.copy(center);
    controls.enabled = true;
    controls.update();
  }
  function resize() {
    if (fixed) return;
    const w = canvas.clientWidth || 720, h = canvas.clientHeight || 720;
    renderer.setSize(w, h, false);
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
  }
  resetOrbit();
  resize();
  window.addEventListener("resize", resize);
  const checks: CheckResult[] = runChecks(renderer, model);

  function frame(force = false) {
    skin.update(renderer, force);
    renderer.render(scene, camera);
  }
  renderer.setAnimationLoop(() => { if (!fixed) controls.update(); frame(); });

  // controls
  const modeSel = document.querySelectorAll<HTMLInputElement>("input[name=mode]");
  modeSel.forEach((el) => el.addEventListener("change", () => skin.setMode(el.value as Mode)));
  const slider = document.getElementById("translucency") as HTMLInputElement;
  const sliderOut = document.getElementById("translucency-value")!;
  slider.addEventListener("input", () => { skin.setTranslucency(Number(slider.value)); sliderOut.textContent = `x${Number(slider.value).toFixed(2)}`; });
  const expo = document.getElementById("exposure") as HTMLInputElement;
  expo.addEventListener("input", () => { skin.material.uniforms.exposure.value = Math.pow(2, Number(expo.value)); });
  const envBox = document.getElementById("environment") as HTMLInputElement;
  envBox.addEventListener("change", () => skin.setLights({ ...skin.lights,
    envDirs: envBox.checked ? sc.environment.directions : [], envIrr: envBox.checked ? sc.environment.irradiance : [] }));
  const envSurface = document.getElementById("env-surface") as HTMLInputElement;
  envSurface.addEventListener("change", () => { skin.material.uniforms.envSurface.value = envSurface.checked; });
  bindScreenshot(document.getElementById("screenshot")!, canvas, () => frame(), "faceskin-view.png");
  const traits: TraitControls | null = sc.traits ? bindTraits(document.getElementById("traits")!, skin, "edit/albedo") : null;

  // hooks for the tests and the benchmark
  window.faceskin = {
    scene: sc, checks, renderer, skin,
    setMode: (m: Mode) => skin.setMode(m),
    setTranslucency: (s: number) => skin.setTranslucency(s),
    /** With --db: the sliders' weights (trait -> w); the BRDF blend at once, the albedo edit on the server. */
    setTraits: (w: Record<string, number>) => traits?.set(w),
    editAlbedo: () => traits?.editAlbedo(),
    setLights: (positions: number[][], intensities: number[][], env = false) => skin.setLights({ positions, intensities,
      envDirs: env ? sc.environment.directions : [], envIrr: env ? sc.environment.irradiance : [] }),
    setPinhole: (K: number[][], R: number[][], t: number[], width: number, height: number) => {
      fixed = true; controls.enabled = false;
      renderer.setSize(width, height, false);
      applyPinhole(camera, K, R, t, width, height);
    },
    resetOrbit: () => { resetOrbit(); resize(); },
    /** Linear radiance (H x W x 3, row 0 at the top) at exposure 1, rendered into a float target. */
    renderLinear: () => {
      const size = new THREE.Vector2(); renderer.getSize(size);
      const target = new THREE.WebGLRenderTarget(size.x, size.y, { type: THREE.FloatType, format: THREE.RGBAFormat });
      skin.update(renderer);
      const u = skin.material.uniforms;
      const [e, enc] = [u.exposure.value, u.encodeSRGB.value];
      u.exposure.value = 1; u.encodeSRGB.value = false;
      const bg = scene.background; scene.background = new THREE.Color(0, 0, 0);
      renderer.setRenderTarget(target); renderer.render(scene, camera); renderer.setRenderTarget(null);
      scene.background = bg; u.exposure.value = e; u.encodeSRGB.value = enc;
      const px = new Float32Array(size.x * size.y * 4);
      renderer.readRenderTargetPixels(target, 0, 0, size.x, size.y, px);
      target.dispose();
      const out: number[] = new Array(size.x * size.y * 3);
      for (let y = 0; y < size.y; y++) for (let x = 0; x < size.x; x++) for (let k = 0; k < 3; k++) {
        out[((size.y - 1 - y) * size.x + x) * 3 + k] = px[(y * size.x + x) * 4 + k];
      }
      return { width: size.x, height: size.y, data: out };
    },
    frame: () => frame(),
  };
  const bad = checks.filter((r) => !(r.max_rel_error < 0.05));
  if (bad.length) console.error(`faceskin: shader checks failed: ${JSON.stringify(bad)}`);
  status.textContent = `${sc.mesh.faces} triangles, ${sc.basis.names.length} basis BRDFs (${sc.fit_space}), eta ${sc.eta}`;
  window.faceskin.ready = true;
}

main().catch((err) => {
  console.error(`faceskin viewer: ${err?.message ?? err}`);
  const s = document.getElementById("status");
  if (s) s.textContent = `error: ${err?.message ?? err}`;
});
