// holocap live viewer: connects to the gateway's /stream (docs/stream-protocol.md), decodes each
// HCM1 message's Draco geometry with three.js' DRACOLoader (decoder files served from
// node_modules, no CDN), and shows the newest mesh with orbit controls, fps and latency. A message
// with texture_bytes > 0 also carries the atlas JPEG: it is decoded (createImageBitmap) alongside
// the geometry into an sRGB texture with flipY off (the Draco UVs are glTF's: v = 0 is the top
// row) on an unlit material (the atlas is the captured colour); without one the vertex colours
// show. Decodes run in up to 2 workers and can finish out of order: a result (geometry and atlas
// both) older than the mesh on screen is dropped, and a message that arrives while 2 decodes are
// busy is skipped (the server sends only the latest frame anyway). The token comes from the URL fragment (#token=…, never
// sent to a server) or the login form.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { DRACOLoader } from 'three/addons/loaders/DRACOLoader.js';

const HEADER_BYTES = 40;
const MAX_DECODES = 2;

const hud = document.getElementById('hud');
const state = {
  connected: false, welcome: null, received: 0, decoded: 0, shown: 0, droppedStale: 0, skippedBusy: 0,
  lastFrameId: -1, lastShownId: -1, latencyMs: NaN, decodeMs: NaN, fps: 0, vertices: 0, error: '', closeCode: null,
  textured: false, textureWidth: 0, textureHeight: 0, texturesShown: 0,
};
window.holocapViewer = state;  // for tests and the console

const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(window.devicePixelRatio);
renderer.setSize(window.innerWidth, window.innerHeight);
document.getElementById('view').appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x1d1f24);
const camera = new THREE.PerspectiveCamera(45, window.innerWidth / window.innerHeight, 0.05, 100);
camera.position.set(0, 1.3, 3.0);
const controls = new OrbitControls(camera, renderer.domElement);
controls.target.set(0, 1.0, 0);
controls.update();
scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 2.0));
const sun = new THREE.DirectionalLight(0xffffff, 1.5);
sun.position.set(2, 4, 3);
scene.add(sun);
const grid = new THREE.GridHelper(4, 8, 0x555555, 0x333333);
scene.add(grid);
const material = new THREE.MeshStandardMaterial({ vertexColors: true, roughness: 1, metalness: 0 });
const texturedMaterial = new THREE.MeshBasicMaterial({ color: 0xffffff });
let meshObject = null;

const loader = new DRACOLoader();
loader.setDecoderPath('./node_modules/three/examples/jsm/libs/draco/');
loader.setWorkerLimit(MAX_DECODES);
loader.preload();

let inFlight = 0;
const shownTimes = [];

// The atlas JPEG as a texture (null when the message has none).
async function decodeTexture(jpegBytes) {
  if (!jpegBytes) return null;
  const bitmap = await createImageBitmap(new Blob([jpegBytes], { type: 'image/jpeg' }));
  const texture = new THREE.Texture(bitmap);
  texture.flipY = false;  // glTF UVs: v down from the first row (ImageBitmaps are never flipped anyway)
  texture.colorSpace = THREE.SRGBColorSpace;
  texture.generateMipmaps = false;  // per-triangle charts: mipmaps would bleed across chart edges
  texture.minFilter = THREE.LinearFilter;
  texture.needsUpdate = true;
  return texture;
}

function disposeTexture(texture) {
  if (!texture) return;
  if (texture.image && texture.image.close) texture.image.close();
  texture.dispose();
}

function showFrame(frameId, captureMs, startMs, geometry, texture) {
  state.decoded++;
  if (frameId <= state.lastShownId) {  // finished after a newer one: drop it
    state.droppedStale++;
    geometry.dispose();
    disposeTexture(texture);
    return;
  }
  if (!geometry.getAttribute('normal')) geometry.computeVertexNormals();
  const textured = texture !== null && !!geometry.getAttribute('uv');
  if (texture && !textured) disposeTexture(texture);  // an atlas without UVs: show the vertex colours
  const colors = !!geometry.getAttribute('color');
  if (!textured && material.vertexColors !== colors) {
    material.vertexColors = colors;
    material.needsUpdate = true;
  }
  const old = texturedMaterial.map;
  texturedMaterial.map = textured ? texture : null;
  if (old && old !== texturedMaterial.map) disposeTexture(old);
  const wanted = textured ? texturedMaterial : material;
  if (meshObject) {
    meshObject.geometry.dispose();
    meshObject.geometry = geometry;
    meshObject.material = wanted;
  } else {
    meshObject = new THREE.Mesh(geometry, wanted);
    scene.add(meshObject);
  }
  if (textured) {
    texturedMaterial.needsUpdate = true;
    state.texturesShown++;
    state.textureWidth = texture.image.width;
    state.textureHeight = texture.image.height;
  }
  state.textured = textured;
  const now = performance.now();
  state.lastShownId = frameId;
  state.shown++;
  state.vertices = geometry.getAttribute('position').count;
  state.decodeMs = now - startMs;
  state.latencyMs = Date.now() - captureMs;
  shownTimes.push(now);
  while (shownTimes.length && shownTimes[0] < now - 1000) shownTimes.shift();
  state.fps = shownTimes.length;
}

function decodeGeometry(drcBuffer) {
  return new Promise((resolve, reject) => loader.parse(drcBuffer, resolve, reject));
}

function onBinary(buffer) {
  state.received++;
  if (buffer.byteLength < HEADER_BYTES) return;
  const view = new DataView(buffer);
  const magic = String.fromCharCode(view.getUint8(0), view.getUint8(1), view.getUint8(2), view.getUint8(3));
  if (magic !== 'HCM1') { state.error = `not an HCM1 message (${magic})`; return; }
  const headerBytes = view.getUint32(4, true);
  const frameId = Number(view.getBigUint64(8, true));
  const captureMs = Number(view.getBigUint64(16, true) / 1000000n);
  const geometryBytes = view.getUint32(24, true);
  const textureBytes = view.getUint32(28, true);
  if (headerBytes + geometryBytes + textureBytes > buffer.byteLength) { state.error = 'truncated message'; return; }
  state.lastFrameId = frameId;
  if (inFlight >= MAX_DECODES) { state.skippedBusy++; return; }
  inFlight++;
  const startMs = performance.now();
  const drc = buffer.slice(headerBytes, headerBytes + geometryBytes);
  const jpeg = textureBytes > 0
      ? new Uint8Array(buffer, headerBytes + geometryBytes, textureBytes) : null;
  // Both decodes in parallel; the frame shows when both are done (and only if still the newest).
  const geometry = decodeGeometry(drc);
  const texture = decodeTexture(jpeg);
  Promise.allSettled([geometry, texture]).then(([g, t]) => {
    inFlight--;
    if (g.status !== 'fulfilled') {
      if (t.status === 'fulfilled') disposeTexture(t.value);
      state.error = `decode: ${g.reason && g.reason.message ? g.reason.message : g.reason}`;
      return;
    }
    if (t.status !== 'fulfilled') state.error = `texture: ${t.reason && t.reason.message ? t.reason.message : t.reason}`;
    showFrame(frameId, captureMs, startMs, g.value, t.status === 'fulfilled' ? t.value : null);
  });
}

function connect(token) {
  const scheme = location.protocol === 'https:' ? 'wss' : 'ws';
  const ws = new WebSocket(`${scheme}://${location.host}/stream`);
  ws.binaryType = 'arraybuffer';
  ws.onopen = () => ws.send(JSON.stringify({ type: 'hello', protocol: 1, token }));
  ws.onmessage = (e) => {
    if (typeof e.data === 'string') {
      const msg = JSON.parse(e.data);
      if (msg.type === 'welcome') { state.welcome = msg; state.connected = true; }
      return;
    }
    onBinary(e.data);
  };
  ws.onclose = (e) => {
    state.connected = false;
    state.closeCode = e.code;
    if (e.code === 1008) {  // wrong token: ask again
      state.error = `closed: ${e.reason || 'policy'} (1008)`;
      document.getElementById('login').style.display = 'block';
      return;
    }
    state.error = `closed (${e.code}); reconnecting`;
    setTimeout(() => connect(token), 1000);
  };
}

function fmt(x, digits = 0) { return Number.isFinite(x) ? x.toFixed(digits) : '–'; }
function updateHud() {
  const w = state.welcome;
  hud.textContent =
      `${state.connected ? 'live' : 'offline'}${w ? `  ${w.server}  ${w.fps} fps nominal  ${w.units}, up ${w.up}` : ''}\n` +
      `frame ${state.lastShownId}  ${state.vertices} vertices` +
      (state.textured ? `  atlas ${state.textureWidth}×${state.textureHeight}` : '  vertex colour') + '\n' +
      `fps ${state.fps}  latency ${fmt(state.latencyMs)} ms  decode ${fmt(state.decodeMs, 1)} ms\n` +
      `received ${state.received}  shown ${state.shown}  stale ${state.droppedStale}  skipped ${state.skippedBusy}` +
      (state.error ? `\n${state.error}` : '');
}

window.addEventListener('resize', () => {
  camera.aspect = window.innerWidth / window.innerHeight;
  camera.updateProjectionMatrix();
  renderer.setSize(window.innerWidth, window.innerHeight);
});
renderer.setAnimationLoop(() => {
  controls.update();
  renderer.render(scene, camera);
  updateHud();
});

const form = document.getElementById('login');
form.addEventListener('submit', (e) => {
  e.preventDefault();
  form.style.display = 'none';
  connect(document.getElementById('token').value);
});
const fromHash = new URLSearchParams(location.hash.slice(1)).get('token');
if (fromHash) connect(fromHash);
else form.style.display = 'block';
