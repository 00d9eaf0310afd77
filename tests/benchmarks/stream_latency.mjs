// Loopback stream latency (issue #8 target: mesh ready → client decoded ≤ 30 ms p99 for a
// 50k-triangle mesh). Writes one manifest of a 50k-triangle grid (four frames, so consecutive
// meshes differ), runs `holocap serve --encode-live` at --fps (each mesh is Draco-encoded as it is
// published, with capture_time_ns taken before the encode, as the live reconstruct worker does), and
// for N frames measures in a Node client (ws + draco3d) Date.now() − capture_time_ns at the end of
// its Draco decode: encode, queueing, transfer and decode together. PREENCODED=1 runs serve without
// --encode-live (every mesh encoded once at start-up, capture_time_ns at publish), which leaves the
// encode out; SPEED=k passes --draco-speed k (default 5). With STALLED > 0, that many extra clients
// send the hello and then never read (their sockets paused), to measure what a stalled client costs
// the others (reliability.md G11).
// Not a test: prints medians and p99, over all frames and over the frames after the first
// WARMUP = 10, plus the arrival latency (before the decode) of the same frames and the six worst
// frames. Node compiles draco3d's WebAssembly lazily and tiers it up while it runs: a cold decoder
// takes 50–110 ms for its first 50k-triangle meshes and holds the next frames in Node's event loop.
// So by default the client does what a live client should do at start-up, before it joins: it
// encodes the same kind of grid with draco3d's encoder and decodes it PREWARM = 20 times (the
// times are printed). COLD = 1 skips that, to measure a cold client.
//   [COLD=1] [PREENCODED=1] [SPEED=k] node tests/benchmarks/stream_latency.mjs path/to/holocap [frames=300] [fps=30] [stalled=0]
import { spawn } from 'node:child_process';
import fs from 'node:fs';
import http from 'node:http';
import os from 'node:os';
import path from 'node:path';
import { createRequire } from 'node:module';
import { fileURLToPath } from 'node:url';

const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
const require = createRequire(path.join(root, 'web', 'package.json'));
const WebSocket = require('ws');
const draco3d = require('draco3d');
const [holocap, framesArg = '300', fpsArg = '30', stalledArg = '0'] = process.argv.slice(2);
const STALLED = Number(stalledArg);
const FRAMES = Number(framesArg), FPS = Number(fpsArg), N = 159;  // 2·158² = 49,928 triangles
const WARMUP = 10, PREWARM = process.env.COLD === '1' ? 0 : 20;

// The grid's vertices (x, y, z), colours and triangles for one phase.
function grid(phase) {
  const positions = new Float32Array(3 * N * N), colors = new Uint8Array(3 * N * N);
  const faces = new Uint32Array(6 * (N - 1) * (N - 1));
  for (let j = 0, v = 0; j < N; j++) for (let i = 0; i < N; i++, v++) {
    const x = -0.5 + i / (N - 1), z = -0.5 + j / (N - 1);
    positions.set([x, 1 + 0.1 * Math.sin(6 * x + phase) * Math.cos(5 * z), z], 3 * v);
    colors.set([i & 255, j & 255, 99], 3 * v);
  }
  for (let j = 0, f = 0; j + 1 < N; j++) for (let i = 0; i + 1 < N; i++, f += 6) {
    const a = j * N + i;
    faces.set([a, a + N, a + 1, a + 1, a + N, a + N + 1], f);
  }
  return { positions, colors, faces };
}

function writeGrid(file, phase) {
  const { positions, colors, faces } = grid(phase);
  const nv = N * N, nf = faces.length / 3;
  const header = `ply\nformat binary_little_endian 1.0\nelement vertex ${nv}\nproperty float x\nproperty float y\n` +
      'property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n' +
      `element face ${nf}\nproperty list uchar int vertex_indices\nend_header\n`;
  const b = Buffer.alloc(nv * 15 + nf * 13);
  let o = 0;
  for (let v = 0; v < nv; v++, o += 15) {
    for (let c = 0; c < 3; c++) b.writeFloatLE(positions[3 * v + c], o + 4 * c);
    for (let c = 0; c < 3; c++) b.writeUInt8(colors[3 * v + c], o + 12 + c);
  }
  for (let f = 0; f < nf; f++, o += 13) {
    b.writeUInt8(3, o);
    for (let c = 0; c < 3; c++) b.writeInt32LE(faces[3 * f + c], o + 1 + 4 * c);
  }
  fs.writeFileSync(file, Buffer.concat([Buffer.from(header), b]));
}

// A Draco buffer of the grid as the server encodes it (12 position bits, speed 5), for the
// decoder's warm-up. The client builds it itself, so the warm-up needs nothing from the server.
async function encodeGrid(phase) {
  const em = await draco3d.createEncoderModule({});
  const { positions, colors, faces } = grid(phase);
  const builder = new em.MeshBuilder(), mesh = new em.Mesh(), encoder = new em.Encoder();
  builder.AddFacesToMesh(mesh, faces.length / 3, faces);
  builder.AddFloatAttributeToMesh(mesh, em.POSITION, N * N, 3, positions);
  builder.AddUInt8Attribute(mesh, em.COLOR, N * N, 3, colors);
  encoder.SetAttributeQuantization(em.POSITION, 12);
  encoder.SetSpeedOptions(Number(SPEED), Number(SPEED));
  const out = new em.DracoInt8Array();
  const length = encoder.EncodeMeshToDracoBuffer(mesh, out);
  if (length <= 0) throw new Error('draco3d could not encode the warm-up grid');
  const data = new Int8Array(length);
  for (let i = 0; i < length; i++) data[i] = out.GetValue(i);
  for (const o of [out, encoder, mesh, builder]) em.destroy(o);
  return data;
}

function decode(dm, data) {
  const d = new dm.Decoder(), mesh = new dm.Mesh();
  const s = d.DecodeArrayToMesh(data, data.length, mesh);
  if (!s.ok()) throw new Error(s.error_msg());
  const faces = mesh.num_faces();
  dm.destroy(mesh); dm.destroy(d);
  return faces;
}

const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'holocap-latency-'));
fs.mkdirSync(path.join(dir, 'mesh'));
const frames = [0, 1, 2, 3].map((k) => {
  const file = `mesh/${String(k).padStart(6, '0')}.ply`;
  writeGrid(path.join(dir, file), k * 0.7);
  return { frame: k, file };
});
fs.writeFileSync(path.join(dir, 'manifest.json'), JSON.stringify({ format: 'holocap-meshes', version: 1, fps: FPS, frames }));
const PREENCODED = process.env.PREENCODED === '1', SPEED = process.env.SPEED || '5';
const serveArgs = ['--quiet', 'serve', '--meshes', dir, '--port', '0', '--token', 't', '--loop', '--draco-speed', SPEED];
if (!PREENCODED) serveArgs.push('--encode-live');
const server = spawn(holocap, serveArgs,
                     { stdio: ['ignore', 'pipe', 'inherit'] });
let out = '';
const port = await new Promise((resolve) => server.stdout.on('data', (c) => {
  out += c;
  const m = /listening on http:\/\/127\.0\.0\.1:(\d+)\//.exec(out);
  if (m) resolve(Number(m[1]));
}));
const stalled = [];
for (let k = 0; k < STALLED; k++) {
  const ws = new WebSocket(`ws://127.0.0.1:${port}/stream`);
  ws.on('open', () => {
    ws.send(JSON.stringify({ type: 'hello', protocol: 1, token: 't' }));
    setTimeout(() => ws._socket.pause(), 100);  // reads the welcome, then stops reading
  });
  ws.on('error', () => {});
  stalled.push(ws);
}
const dm = await draco3d.createDecoderModule({});
const prewarmMs = [];
if (PREWARM > 0) {
  const sample = await encodeGrid(0.3);
  for (let k = 0; k < PREWARM; k++) {
    const t0 = performance.now();
    if (decode(dm, sample) !== 2 * (N - 1) ** 2) throw new Error('warm-up decode lost triangles');
    prewarmMs.push(performance.now() - t0);
  }
}
const latencies = [], decodeMs = [], arrival = [];
let bytes = 0;
await new Promise((resolve) => {
  const ws = new WebSocket(`ws://127.0.0.1:${port}/stream`);
  ws.on('open', () => ws.send(JSON.stringify({ type: 'hello', protocol: 1, token: 't' })));
  ws.on('message', (data, binary) => {
    if (!binary) return;
    const captureMs = Number(data.readBigUInt64LE(16)) / 1e6, geometry = data.readUInt32LE(24);
    arrival.push(Date.now() - captureMs);
    const t0 = performance.now();
    decode(dm, new Int8Array(data.buffer, data.byteOffset + 40, geometry));
    decodeMs.push(performance.now() - t0);
    latencies.push(Date.now() - captureMs);
    bytes = data.length;
    if (latencies.length >= FRAMES) { ws.close(); resolve(); }
  });
});
const metrics = await new Promise((resolve) => http.get({ host: '127.0.0.1', port, path: '/metrics' }, (r) => {
  let t = ''; r.on('data', (c) => (t += c)); r.on('end', () => resolve(t));
}));
const status = await new Promise((resolve) => http.get({ host: '127.0.0.1', port, path: '/status' }, (r) => {
  let t = ''; r.on('data', (c) => (t += c)); r.on('end', () => resolve(JSON.parse(t)));
}));
for (const ws of stalled) ws.terminate();
server.kill('SIGTERM');
fs.rmSync(dir, { recursive: true, force: true });
const q = (a, p) => { const s = [...a].sort((x, y) => x - y); return s[Math.min(s.length - 1, Math.floor(p * s.length))]; };
const num = (name) => Number((new RegExp(`^${name} (\\S+)`, 'm').exec(metrics) || [])[1]);
const encodeMean = 1e3 * num('holocap_stream_encode_seconds_sum') / num('holocap_stream_encode_seconds_count');
console.log(`stream_latency: ${FRAMES} frames at ${FPS} fps, ${2 * (N - 1) ** 2} triangles, ${bytes} bytes/message, ` +
            `Draco speed ${SPEED}, ${PREENCODED ? 'pre-encoded (capture_time_ns at publish: the encode is left out)' :
                                   'encoded live (capture_time_ns before the encode)'}`);
console.log(PREWARM > 0
  ? `  client decoder warmed up before joining: ${PREWARM} decodes, ms: ${prewarmMs.map((v) => v.toFixed(0)).join(' ')}`
  : '  cold client (COLD=1): no decoder warm-up before joining');
console.log(`  ready → decoded: p50 ${q(latencies, 0.5).toFixed(1)} ms, p99 ${q(latencies, 0.99).toFixed(1)} ms, ` +
            `max ${Math.max(...latencies).toFixed(1)} ms`);
const steady = latencies.slice(WARMUP), steadyArrival = arrival.slice(WARMUP), steadyDecode = decodeMs.slice(WARMUP);
console.log(`  after the first ${WARMUP} frames: ready → decoded p50 ${q(steady, 0.5).toFixed(1)} ms, ` +
            `p99 ${q(steady, 0.99).toFixed(1)} ms, max ${Math.max(...steady).toFixed(1)} ms; ` +
            `ready → received p50 ${q(steadyArrival, 0.5).toFixed(1)} ms, p99 ${q(steadyArrival, 0.99).toFixed(1)} ms; ` +
            `decode p99 ${q(steadyDecode, 0.99).toFixed(1)} ms`);
const worst = latencies.map((v, i) => [v, i]).sort((a, b) => b[0] - a[0]).slice(0, 6);
console.log('  worst frames (decoded ms @ index / received ms): ' +
            worst.map(([v, i]) => `${v.toFixed(0)} @ ${i} / ${arrival[i].toFixed(0)}`).join(', '));
console.log(`  draco3d decode alone: p50 ${q(decodeMs, 0.5).toFixed(1)} ms, p99 ${q(decodeMs, 0.99).toFixed(1)} ms`);
console.log(`  Draco encode (server${PREENCODED ? ', at start-up' : ', per published mesh'}): mean ${encodeMean.toFixed(1)} ms`);
console.log(`  ${STALLED} stalled clients; server: max_held_frames ${status.max_held_frames}, ` +
            `frames_dropped ${status.frames_dropped}`);
