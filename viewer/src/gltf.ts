// The exported .glb (faceskin export MODEL OUT --format gltf) in three.js's own GLTFLoader: the material is the
// MeshPhysicalMaterial that the loader builds from glTF's core material and its KHR_materials_ior / _specular /
// _volume extensions (three ignores KHR_materials_diffuse_transmission, which it does not implement); an orbit
// camera framing the mesh, a room environment (PMREM) and two point lights. window.faceskin: the test hooks.
import * as THREE from "three";
import { OrbitControls } from "three/examples/jsm/controls/OrbitControls.js";
import { bindScreenshot } from "./screenshot";
import { GLTFLoader } from "three/examples/jsm/loaders/GLTFLoader.js";
import { RoomEnvironment } from "three/examples/jsm/environments/RoomEnvironment.js";

declare global { interface Window { faceskin: any } }

async function main() {
  const status = document.getElementById("status")!;
  const canvas = document.getElementById("view") as HTMLCanvasElement;
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(1);
  renderer.outputColorSpace = THREE.SRGBColorSpace;
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0.16, 0.17, 0.19);
  const pmrem = new THREE.PMREMGenerator(renderer);
  scene.environment = pmrem.fromScene(new RoomEnvironment(), 0.04).texture;
  scene.environmentIntensity = 0.6;

  const gltf = await new GLTFLoader().loadAsync("assets/model.glb");
  scene.add(gltf.scene);
  const meshes: THREE.Mesh[] = [];
  gltf.scene.traverse((o) => { if ((o as THREE.Mesh).isMesh) meshes.push(o as THREE.Mesh); });
  if (!meshes.length) throw new Error("the .glb holds no mesh");
  const material = meshes[0].material as THREE.MeshPhysicalMaterial;

  // frame the mesh (glTF units: m), +y up, looking down -z like faceskin's default camera
  const box = new THREE.Box3().setFromObject(gltf.scene);
  const center = box.getCenter(new THREE.Vector3());
  const radius = box.getSize(new THREE.Vector3()).length() / 2;
  const camera = new THREE.PerspectiveCamera(25, 1, radius / 100, radius * 100);
  const distance = radius / Math.sin((camera.fov * Math.PI / 180) / 2);
  camera.position.set(center.x, center.y, center.z + distance);
  const controls = new OrbitControls(camera, canvas);
  controls.target.copy(center);
  controls.update();
  for (const [x, y, z, watts] of [[0.3, 0.25, 0.7, 40], [-0.5, 0.1, 0.5, 15]]) {
    const light = new THREE.PointLight(0xffffff, watts / (4 * Math.PI), 0, 2);  // candela = W / 4 pi at 1 lm / W
    light.position.set(center.x + x, center.y + y, center.z + z);
    scene.add(light);
  }

  function resize() {
    const w = canvas.clientWidth || 720, h = canvas.clientHeight || 720;
    renderer.setSize(w, h, false);
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
  }
  resize();
  window.addEventListener("resize", resize);
  const frame = () => renderer.render(scene, camera);
  renderer.setAnimationLoop(() => { controls.update(); frame(); });
  bindScreenshot(document.getElementById("screenshot")!, canvas, () => frame(), "faceskin-glb.png");

  const extras = (material.userData?.faceskin ?? {}) as Record<string, any>;
  window.faceskin = {
    frame,
    material: {
      type: material.type, ior: material.ior, specularIntensity: material.specularIntensity,
      hasMap: !!material.map, hasNormalMap: !!material.normalMap, hasRoughnessMap: !!material.roughnessMap,
      hasSpecularIntensityMap: !!material.specularIntensityMap, thickness: material.thickness,
      attenuationDistance: material.attenuationDistance,
    },
    extensionsUsed: (gltf.parser.json.extensionsUsed ?? []) as string[],
    extras,
    triangles: meshes.reduce((n, m) => n + (m.geometry.index ? m.geometry.index.count / 3 : 0), 0),
  };
  status.textContent = `${window.faceskin.triangles} triangles, ${material.type}, ior ${material.ior.toFixed(3)}`
    + (extras.eta !== undefined ? ` (faceskin eta ${extras.eta})` : "");
  window.faceskin.ready = true;
}

main().catch((err) => {
  console.error(`faceskin glb viewer: ${err?.message ?? err}`);
  const s = document.getElementById("status");
  if (s) s.textContent = `error: ${err?.message ?? err}`;
});
