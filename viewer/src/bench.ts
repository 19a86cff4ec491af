// Frame-time benchmark (benchmarks/viewer_frame.py): the faceskin material (texture-space diffusion redone every
// frame, the surface term over every light; with --db also a trait's BRDF blend) beside three.js's
// MeshPhysicalMaterial on the same mesh and lights.
import * as THREE from "three";
import { loadModel, SkinRenderer } from "./skin";

declare global { interface Window { bench: any } }

async function main() {
  const model = await loadModel("assets/");
  const sc = model.scene;
  const params = new URLSearchParams(location.search);
  const w = Number(params.get("w") ?? 1280), h = Number(params.get("h") ?? 720);
  const canvas = document.getElementById("view") as HTMLCanvasElement;
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: false });
  renderer.setPixelRatio(1);
  renderer.setSize(w, h, false);
  const camera = new THREE.PerspectiveCamera(2 * Math.atan(sc.camera.height / (2 * sc.camera.K[1][1])) * 180 / Math.PI, w / h, 10, 5000);
  const c = sc.camera;
  camera.position.set(...([0, 1, 2].map((j) => -(c.R[0][j] * c.t[0] + c.R[1][j] * c.t[1] + c.R[2][j] * c.t[2])) as [number, number, number]));
  camera.lookAt(new THREE.Vector3().fromArray(sc.mesh.center));
  const skin = new SkinRenderer(model);
  const faceskinScene = new THREE.Scene();
  faceskinScene.add(skin.mesh);
  const physScene = new THREE.Scene();
  const albedo = model.albedo.clone();
  albedo.colorSpace = THREE.LinearSRGBColorSpace; albedo.needsUpdate = true;
  const phys = new THREE.MeshPhysicalMaterial({ map: albedo, roughness: 0.45, ior: sc.eta, sheen: 0.0,
    thickness: 2.0, attenuationColor: new THREE.Color(0.9, 0.4, 0.3), attenuationDistance: 2.0 });
  physScene.add(new THREE.Mesh(model.geometry, phys));
  for (const l of sc.lights) {
    const p = new THREE.PointLight(0xffffff, l.intensity[0] / 1e3, 0, 2);  // three's units: not comparable, shape only
    p.position.fromArray(l.position);
    physScene.add(p);
  }
  physScene.add(new THREE.HemisphereLight(0xddeeff, 0x202020, 0.3));

  function time(render: () => void, frames: number): number {
    const gl = renderer.getContext();
    const px = new Uint8Array(4);
    render(); gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);  // warm-up: shader compilation
    const t0 = performance.now();
    for (let i = 0; i < frames; i++) { render(); gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px); }
    return (performance.now() - t0) / frames;
  }
  window.bench = {
    run: (frames = 5) => ({
      width: w, height: h,
      faceskin_full_ms: time(() => { skin.update(renderer, true); renderer.render(faceskinScene, camera); }, frames),
      faceskin_view_only_ms: time(() => renderer.render(faceskinScene, camera), frames),
      faceskin_view_env_surface_ms: (() => {
        skin.material.uniforms.envSurface.value = true;
        const ms = time(() => renderer.render(faceskinScene, camera), frames);
        skin.material.uniforms.envSurface.value = false;
        return ms;
      })(),
      faceskin_view_traits_ms: sc.traits ? (() => {  // with --db: a trait's BRDF blend on (edit_coefficients)
        skin.setTraitWeights({ [sc.traits!.names[0]]: 0.5 });
        const ms = time(() => renderer.render(faceskinScene, camera), frames);
        skin.setTraitWeights({});
        return ms;
      })() : null,
      mesh_physical_ms: time(() => renderer.render(physScene, camera), frames),
      renderer: (renderer.getContext().getParameter(renderer.getContext().RENDERER) as string),
    }),
    ready: true, skin, renderer, scene: faceskinScene, camera,
  };
}
main().catch((err) => console.error(`faceskin bench: ${err?.message ?? err}`));
