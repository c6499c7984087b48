// The job viewer's script (viewer.html). Shows the job's enhanced mesh (mesh.glb when the job
// has it, else mesh.drc, decoded in the browser by three.js's Draco loader), the depth-only mesh
// on a toggle, the depth and colour trajectories as lines, orbit controls and the job's report.
//
// The token comes from the URL fragment (#token=...; kept in sessionStorage for reloads) and goes
// to the API as "Authorization: Bearer ...". window.viewerState tells a test when the page is done:
// {ready, error, vertices, triangles, mesh, preview}.
//
// A running live job (issue 13) shows its newest preview (preview_mesh.drc and
// preview_trajectory.txt) and replaces it whenever the job's live.preview_sequence grows; the page
// polls the job every 2 s and shows the final mesh once the job has succeeded.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { DRACOLoader } from 'three/addons/loaders/DRACOLoader.js';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';

const state = { ready: false, error: null, vertices: 0, triangles: 0, mesh: null, preview: 0 };
window.viewerState = state;

const jobId = decodeURIComponent(location.pathname.split('/').filter(Boolean).pop() || '');
const fragment = new URLSearchParams(location.hash.replace(/^#/, ''));
let token = fragment.get('token') || sessionStorage.getItem('rgbd-token') || '';
if (fragment.get('token')) sessionStorage.setItem('rgbd-token', token);
const headers = token ? { Authorization: 'Bearer ' + token } : {};
const api = '/v1/jobs/' + encodeURIComponent(jobId);

const statusEl = document.getElementById('status');
document.getElementById('job').textContent = jobId;
function setStatus(text) { statusEl.textContent = text; }

function fail(message) {
  state.error = message;
  setStatus(message);
  console.error('viewer: ' + message);
}

async function getJson(url) {
  const res = await fetch(url, { headers });
  if (!res.ok) throw new Error(url + ': HTTP ' + res.status);
  return res.json();
}
async function getText(url) {
  const res = await fetch(url, { headers });
  if (!res.ok) throw new Error(url + ': HTTP ' + res.status);
  return res.text();
}

// ---- scene -------------------------------------------------------------------------------------
const container = document.getElementById('view');
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio);
renderer.setClearColor(0x20242a);
container.appendChild(renderer.domElement);
const scene = new THREE.Scene();
const camera = new THREE.PerspectiveCamera(50, 1, 0.01, 100);
const controls = new OrbitControls(camera, renderer.domElement);
controls.enableDamping = true;
// Our world frame is the first camera's (x right, y down, z forward): turn it y-up.
const world = new THREE.Group();
world.rotation.x = Math.PI;
scene.add(world);
scene.add(new THREE.AxesHelper(0.2));

function resize() {
  const w = container.clientWidth, h = container.clientHeight;
  renderer.setSize(w, h, false);
  renderer.domElement.style.width = w + 'px';
  renderer.domElement.style.height = h + 'px';
  camera.aspect = w / Math.max(h, 1);
  camera.updateProjectionMatrix();
}
window.addEventListener('resize', resize);
resize();

function animate() {
  requestAnimationFrame(animate);
  controls.update();
  renderer.render(scene, camera);
}
animate();

// Starts at the first camera's viewpoint (our origin, looking along our +z: three's -z after the
// flip), a little behind it, orbiting around the mesh's centre along that view.
function frame(object) {
  const box = new THREE.Box3().setFromObject(object);
  if (box.isEmpty()) return;
  const centre = box.getCenter(new THREE.Vector3());
  const size = box.getSize(new THREE.Vector3()).length();
  const distance = Math.max(centre.length(), size * 0.25);
  controls.target.set(0, 0, -distance);
  camera.position.set(0, size * 0.05, size * 0.15);
  camera.near = size / 1000;
  camera.far = size * 20;
  camera.updateProjectionMatrix();
  controls.update();
}

// ---- meshes ------------------------------------------------------------------------------------
const draco = new DRACOLoader();
draco.setDecoderPath('/viewer/assets/libs/draco/');
draco.setDecoderConfig({ type: 'wasm' });
draco.setRequestHeader(headers);

const meshes = {};  // 'enhanced' | 'depth' -> THREE.Object3D

function meshFromGeometry(geometry) {
  const material = geometry.getAttribute('color')
    ? new THREE.MeshBasicMaterial({ vertexColors: true, side: THREE.DoubleSide })
    : new THREE.MeshNormalMaterial({ side: THREE.DoubleSide });
  return new THREE.Mesh(geometry, material);
}

function loadDrc(name) {
  return new Promise((resolve, reject) => {
    draco.load(api + '/artifacts/' + name, (geometry) => resolve(meshFromGeometry(geometry)),
               undefined, (e) => reject(new Error(name + ': ' + (e && e.message ? e.message : e))));
  });
}

function loadGlb(name) {
  const loader = new GLTFLoader();
  loader.setDRACOLoader(draco);
  loader.setRequestHeader(headers);
  return new Promise((resolve, reject) => {
    loader.load(api + '/artifacts/' + name, (gltf) => {
      // The GLB's node already turns our frame y-up; undo it under `world`, which does the same.
      const root = gltf.scene;
      root.rotation.set(0, 0, 0);
      root.traverse((o) => {
        if (o.isMesh) {
          o.rotation.set(0, 0, 0);
          o.material = new THREE.MeshBasicMaterial({ vertexColors: !!o.geometry.getAttribute('color'),
                                                     side: THREE.DoubleSide });
        }
      });
      resolve(root);
    }, undefined, (e) => reject(new Error(name + ': ' + (e && e.message ? e.message : e))));
  });
}

function countOf(object) {
  let vertices = 0, triangles = 0;
  object.traverse((o) => {
    if (o.isMesh) {
      vertices += o.geometry.getAttribute('position').count;
      triangles += o.geometry.index ? o.geometry.index.count / 3 : o.geometry.getAttribute('position').count / 3;
    }
  });
  return { vertices, triangles };
}

function show(which) {
  for (const [key, object] of Object.entries(meshes)) object.visible = key === which;
  document.getElementById('show-enhanced').classList.toggle('on', which === 'enhanced');
  document.getElementById('show-depth').classList.toggle('on', which === 'depth');
  state.mesh = which;
}
document.getElementById('show-enhanced').onclick = () => meshes.enhanced && show('enhanced');
document.getElementById('show-depth').onclick = async () => {
  if (!meshes.depth && artifacts.has('mesh_depth_only.drc')) {
    setStatus('loading the depth-only mesh...');
    try {
      meshes.depth = await loadDrc('mesh_depth_only.drc');
      world.add(meshes.depth);
    } catch (e) { return fail(e.message); }
    setStatus('done');
  }
  if (meshes.depth) show('depth');
};

// ---- trajectories (TUM format: time tx ty tz qx qy qz qw) -----------------------------------------
const trajectories = new THREE.Group();
world.add(trajectories);
document.getElementById('show-traj').onchange = (e) => { trajectories.visible = e.target.checked; };

function trajectoryLine(text, colour) {
  const points = [];
  for (const line of text.split('\n')) {
    if (!line.trim() || line.startsWith('#')) continue;
    const v = line.trim().split(/\s+/).map(Number);
    if (v.length >= 4 && v.slice(1, 4).every(Number.isFinite)) points.push(new THREE.Vector3(v[1], v[2], v[3]));
  }
  const geometry = new THREE.BufferGeometry().setFromPoints(points);
  return new THREE.Line(geometry, new THREE.LineBasicMaterial({ color: colour }));
}

// ---- the job -----------------------------------------------------------------------------------
let artifacts = new Set();

// A live job's newest preview in place of the previous one; errors (a preview replaced while it
// was read) wait for the next poll.
const preview = new THREE.Group();
world.add(preview);
async function showPreview(job) {
  const live = job.live || {};
  if (!(live.preview_sequence > state.preview)) return;
  try {
    const mesh = await loadDrc('preview_mesh.drc');
    const line = trajectoryLine(await getText(api + '/artifacts/preview_trajectory.txt'), 0xffd050);
    const first = state.preview === 0;
    preview.clear();
    preview.add(mesh, line);
    if (first) frame(mesh);
    state.preview = live.preview_sequence;
  } catch (e) {
    console.warn('viewer: preview: ' + e.message);
  }
}

async function main() {
  if (!jobId) return fail('no job id in the URL');
  let job;
  try {
    job = await getJson(api);
  } catch (e) {
    return fail(e.message + (token ? '' : ' (no token: open /viewer/JOB#token=YOUR_TOKEN)'));
  }
  if (job.state !== 'succeeded') {
    const live = job.live;
    setStatus('job is ' + job.state + (job.stage ? ' (' + job.stage + ')' : '') +
              (live ? '; live: ' + live.frames_processed + '/' + live.frames_received + ' frames, lag ' +
                      live.lag_seconds.toFixed(1) + ' s, preview ' + live.preview_sequence : '') + '; waiting...');
    if (job.state === 'running') await showPreview(job);
    setTimeout(main, 2000);
    return;
  }
  world.remove(preview);
  const list = await getJson(api + '/artifacts');
  artifacts = new Set(list.artifacts.map((a) => a.name));
  document.getElementById('show-depth').disabled = !artifacts.has('mesh_depth_only.drc');
  try {
    setStatus('loading the mesh...');
    if (artifacts.has('mesh.glb')) {
      meshes.enhanced = await loadGlb('mesh.glb');
    } else if (artifacts.has('mesh.drc')) {
      meshes.enhanced = await loadDrc('mesh.drc');
    } else {
      return fail('the job has no mesh.glb or mesh.drc');
    }
    world.add(meshes.enhanced);
    show('enhanced');
    const counts = countOf(meshes.enhanced);
    state.vertices = counts.vertices;
    state.triangles = counts.triangles;
    for (const [name, colour] of [['trajectory.txt', 0xff5050], ['trajectory_rgb.txt', 0x50a0ff]]) {
      if (artifacts.has(name)) trajectories.add(trajectoryLine(await getText(api + '/artifacts/' + name), colour));
    }
    if (artifacts.has('report.json')) {
      const report = await getJson(api + '/artifacts/report.json');
      document.getElementById('report').textContent = JSON.stringify(report, null, 2);
    }
    frame(meshes.enhanced);
    setStatus('done: ' + counts.vertices + ' vertices, ' + counts.triangles + ' triangles');
    // Two frames later the canvas shows the mesh.
    requestAnimationFrame(() => requestAnimationFrame(() => { state.ready = true; }));
  } catch (e) {
    fail(e.message);
  }
}
main();
