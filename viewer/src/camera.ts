// OpenCV pinhole cameras (ARCHITECTURE.md conventions: K, world-to-camera R, t; x right, y down, z forward;
// pixel centres at integer + 0.5) as three.js cameras (x right, y up, z backwards).
import * as THREE from "three";

export function applyPinhole(cam: THREE.PerspectiveCamera, K: number[][], R: number[][], t: number[],
  width: number, height: number, near = 10, far = 5000) {
  const [fx, cx, fy, cy] = [K[0][0], K[0][2], K[1][1], K[1][2]];
  // clip = P x_gl with x_gl = diag(1, -1, -1) (R x + t): x_ndc = 2 u / W - 1, y_ndc = 1 - 2 v / H
  cam.projectionMatrix.set(
    2 * fx / width, 0, 1 - 2 * cx / width, 0,
    0, 2 * fy / height, 2 * cy / height - 1, 0,
    0, 0, -(far + near) / (far - near), -2 * far * near / (far - near),
    0, 0, -1, 0);
  cam.projectionMatrixInverse.copy(cam.projectionMatrix).invert();
  const view = new THREE.Matrix4().set(
    R[0][0], R[0][1], R[0][2], t[0],
    -R[1][0], -R[1][1], -R[1][2], -t[1],
    -R[2][0], -R[2][1], -R[2][2], -t[2],
    0, 0, 0, 1);
  cam.matrixAutoUpdate = false;
  cam.matrix.copy(view).invert();
  cam.matrix.decompose(cam.position, cam.quaternion, cam.scale);
  cam.matrixWorldNeedsUpdate = true;
  cam.updateMatrixWorld(true);
}
