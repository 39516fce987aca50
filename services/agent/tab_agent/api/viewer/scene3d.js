// The interactive 3D view: the scene's decimated cloud, the target's fused points and the box, all in the scene's
// aligned frame (z up, metres), with orbit controls centred on the box.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { PLYLoader } from 'three/addons/loaders/PLYLoader.js';
import { authHeaders, url } from './api.js';

const TARGET_TINT = new THREE.Color(0xff3da5);

function points(geometry, size, tint) {
  if (tint) {
    const colors = geometry.getAttribute('color');
    for (let i = 0; i < colors.count; i++) {
      colors.setXYZ(i, (colors.getX(i) + tint.r) / 2, (colors.getY(i) + tint.g) / 2, (colors.getZ(i) + tint.b) / 2);
    }
  }
  return new THREE.Points(geometry, new THREE.PointsMaterial({ size, vertexColors: true }));
}

export async function drawScene(container, job, sceneCloudUrl) {
  const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio);
  renderer.setSize(container.clientWidth, container.clientHeight);
  container.append(renderer.domElement);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0x111111);
  const loader = new PLYLoader().setRequestHeader(authHeaders());
  const [sceneCloud, target] = await Promise.all([
    loader.loadAsync(sceneCloudUrl), loader.loadAsync(url(job.links.exports['target.ply'])),
  ]);
  scene.add(points(sceneCloud, 0.035));
  scene.add(points(target, 0.03, TARGET_TINT));
  const { center, size } = job.result.aabb;
  const box = new THREE.Box3(new THREE.Vector3(...center).addScaledVector(new THREE.Vector3(...size), -0.5),
    new THREE.Vector3(...center).addScaledVector(new THREE.Vector3(...size), 0.5));
  scene.add(new THREE.Box3Helper(box, 0x00c800));
  scene.add(new THREE.AxesHelper(0.5));

  const camera = new THREE.PerspectiveCamera(55, container.clientWidth / container.clientHeight, 0.01, 200);
  camera.up.set(0, 0, 1);
  const reach = Math.max(1.8, 2.2 * Math.max(...size));
  camera.position.set(center[0] - reach, center[1] - reach, center[2] + reach * 0.9);
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.target.set(...center);
  controls.update();
  const render = () => renderer.render(scene, camera);
  controls.addEventListener('change', render);
  new ResizeObserver(() => {
    camera.aspect = container.clientWidth / container.clientHeight;
    camera.updateProjectionMatrix();
    renderer.setSize(container.clientWidth, container.clientHeight);
    render();
  }).observe(container);
  render();
  container.dataset.points = String(sceneCloud.getAttribute('position').count + target.getAttribute('position').count);
}
