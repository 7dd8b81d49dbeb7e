// blendforge preview: source and generated target side by side, one slider per ARKit shape.
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

const view = document.getElementById("view");
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(1);
renderer.setSize(view.clientWidth, view.clientHeight);
renderer.setClearColor(0xffffff);
view.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.add(new THREE.HemisphereLight(0xffffff, 0x667788, 1.6));
const sun = new THREE.DirectionalLight(0xffffff, 1.8);
sun.position.set(0.4, 0.6, 1.0);
scene.add(sun);
const camera = new THREE.PerspectiveCamera(30, view.clientWidth / view.clientHeight, 0.01, 100);
function frame() {
  // fit both heads (side by side, 2 units tall each) whatever the window's shape
  const t = Math.tan(THREE.MathUtils.degToRad(camera.fov / 2));
  camera.aspect = view.clientWidth / Math.max(view.clientHeight, 1);
  camera.position.set(0, 0, Math.max(1.35 / t, 2.3 / (t * camera.aspect)));
  camera.updateProjectionMatrix();
}
frame();
const controls = new OrbitControls(camera, renderer.domElement);
controls.addEventListener("change", draw);

function draw() { renderer.render(scene, camera); }

function firstMorphMesh(root) {
  let found = null;
  root.traverse((o) => { if (!found && o.isMesh && o.morphTargetDictionary) found = o; });
  if (!found) root.traverse((o) => { if (!found && o.isMesh) found = o; });
  return found;
}

function place(mesh, x, parts = []) {
  // scale each head to a height of 2 and put it side by side
  // the rest pose's box (three's computeBoundingBox also spans the morph targets)
  const box = new THREE.Box3().setFromBufferAttribute(mesh.geometry.attributes.position);
  const size = new THREE.Vector3(), center = new THREE.Vector3();
  box.getSize(size); box.getCenter(center);
  const s = 2.0 / Math.max(size.y, 1e-9);
  const group = new THREE.Group();
  for (const m of [mesh, ...parts]) {  // a whole head's teeth, eyes ... sit where the head's frame puts them
    m.position.copy(center).multiplyScalar(-1);
    m.scale.setScalar(1);
    m.rotation.set(0, 0, 0);
    group.add(m);
    m.material = new THREE.MeshStandardMaterial({ color: m === mesh ? 0xd4d4d8 : 0xf0e8dc, flatShading: true,
                                                  roughness: 0.7, side: THREE.DoubleSide });
  }
  group.scale.setScalar(s);
  group.position.set(x, 0, 0);
  scene.add(group);
}

function morphMeshes(root) {
  const out = [];
  root.traverse((o) => { if (o.isMesh && o.morphTargetDictionary) out.push(o); });
  return out;
}

async function load(url) {
  const gltf = await new GLTFLoader().loadAsync(url);
  const head = firstMorphMesh(gltf.scene);
  // the head is the morph mesh with the most vertices; the others are its parts (teeth, eyes ...)
  const all = morphMeshes(gltf.scene);
  const main = all.reduce((a, b) => (b.geometry.attributes.position.count > a.geometry.attributes.position.count ? b : a), head);
  main.userData.parts = all.filter((m) => m !== main);
  return main;
}

const [source, target, metrics, mapping] = await Promise.all([
  load("/source.glb").catch(() => null), load("/target.glb"),
  fetch("/metrics.json").then((r) => r.json()).catch(() => ({})),
  fetch("/mapping.json").then((r) => r.json()).catch(() => ({})),
]);
if (source) place(source, -1.05);
place(target, source ? 1.05 : 0, target.userData.parts || []);
document.getElementById("title").textContent =
  `${metrics.backend || "blendforge"}: ${metrics.source || "source"} → ${metrics.target || "target"}`;
const perShape = metrics.per_shape || {};
document.getElementById("legend").textContent = Object.keys(perShape).length
  ? "red number: relative error against the ground truth (0 = exact, 1 = no better than the neutral)"
  : "no ground truth given: no per-shape error";

const names = Object.keys(target.morphTargetDictionary);
const mirrorOf = {};
for (const e of (mapping.shapes || [])) mirrorOf[e.arkit] = e.mirror;
const sliders = {};

function setWeight(name, value) {
  for (const mesh of [source, target, ...(target.userData.parts || [])]) {
    if (!mesh || !mesh.morphTargetDictionary) continue;
    const i = mesh.morphTargetDictionary[name];
    if (i !== undefined) mesh.morphTargetInfluences[i] = value;
  }
  if (sliders[name]) sliders[name].value = value;
}

const box = document.getElementById("sliders");
for (const name of names) {
  const row = document.createElement("div");
  row.className = "row";
  const label = document.createElement("label");
  label.textContent = name;
  const input = document.createElement("input");
  Object.assign(input, { type: "range", min: 0, max: 1, step: 0.01, value: 0 });
  input.id = `w-${name}`;
  input.setAttribute("aria-label", name);
  const err = document.createElement("span");
  err.className = "err";
  err.textContent = perShape[name] ? perShape[name].rel.toFixed(2) : "";
  input.addEventListener("input", () => {
    const v = parseFloat(input.value);
    setWeight(name, v);
    const m = mirrorOf[name];
    if (document.getElementById("mirror").checked && m && m !== name) setWeight(m, v);
    draw();
  });
  sliders[name] = input;
  row.append(label, input, err);
  box.appendChild(row);
}
document.getElementById("reset").addEventListener("click", () => { for (const n of names) setWeight(n, 0); draw(); });
window.addEventListener("resize", () => {
  renderer.setSize(view.clientWidth, view.clientHeight);
  frame();
  draw();
});
draw();
window.blendforgeReady = true;
