// Loopback stream latency (issue #8 target: mesh ready → client decoded ≤ 30 ms p99 for a
// 50k-triangle mesh). Writes one manifest of a 50k-triangle grid (four frames, so consecutive
// meshes differ), runs `holocap serve` at --fps, and for N frames measures in a Node client
// (ws + draco3d) Date.now() − capture_time_ns at the end of the Draco decode. capture_time_ns is
// taken when the mesh is published (serve pre-encodes; the encode time is reported from /metrics
// separately). With STALLED > 0, that many extra clients send the hello and then never read
// (their sockets paused), to measure what a stalled client costs the others (reliability.md G11).
// Not a test: prints medians and p99, over all frames and over the frames after the first
// WARMUP = 10 (draco3d's WebAssembly is compiled lazily: the first decodes take 50 ms and hold the
// next frames in Node's event loop), plus the arrival latency (before the decode) of the same frames
// and the six worst frames.
//   node tests/benchmarks/stream_latency.mjs path/to/holocap [frames=300] [fps=30] [stalled=0]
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
const WARMUP = 10;

function writeGrid(file, phase) {
  const nv = N * N, nf = 2 * (N - 1) * (N - 1);
  const header = `ply\nformat binary_little_endian 1.0\nelement vertex ${nv}\nproperty float x\nproperty float y\n` +
      'property float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n' +
      `element face ${nf}\nproperty list uchar int vertex_indices\nend_header\n`;
  const b = Buffer.alloc(nv * 15 + nf * 13);
  let o = 0;
  for (let j = 0; j < N; j++) for (let i = 0; i < N; i++) {
    const x = -0.5 + i / (N - 1), z = -0.5 + j / (N - 1);
    b.writeFloatLE(x, o); b.writeFloatLE(1 + 0.1 * Math.sin(6 * x + phase) * Math.cos(5 * z), o + 4);
    b.writeFloatLE(z, o + 8); b.writeUInt8(i & 255, o + 12); b.writeUInt8(j & 255, o + 13); b.writeUInt8(99, o + 14);
    o += 15;
  }
  for (let j = 0; j + 1 < N; j++) for (let i = 0; i + 1 < N; i++) {
    const a = j * N + i;
    for (const t of [[a, a + N, a + 1], [a + 1, a + N, a + N + 1]]) {
      b.writeUInt8(3, o); b.writeInt32LE(t[0], o + 1); b.writeInt32LE(t[1], o + 5); b.writeInt32LE(t[2], o + 9);
      o += 13;
    }
  }
  fs.writeFileSync(file, Buffer.concat([Buffer.from(header), b]));
}

const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'holocap-latency-'));
fs.mkdirSync(path.join(dir, 'mesh'));
const frames = [0, 1, 2, 3].map((k) => {
  const file = `mesh/${String(k).padStart(6, '0')}.ply`;
  writeGrid(path.join(dir, file), k * 0.7);
  return { frame: k, file };
});
fs.writeFileSync(path.join(dir, 'manifest.json'), JSON.stringify({ format: 'holocap-meshes', version: 1, fps: FPS, frames }));
const server = spawn(holocap, ['--quiet', 'serve', '--meshes', dir, '--port', '0', '--token', 't', '--loop'],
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
    const d = new dm.Decoder(), mesh = new dm.Mesh();
    const s = d.DecodeArrayToMesh(new Int8Array(data.buffer, data.byteOffset + 40, geometry), geometry, mesh);
    if (!s.ok()) throw new Error(s.error_msg());
    dm.destroy(mesh); dm.destroy(d);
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
console.log(`stream_latency: ${FRAMES} frames at ${FPS} fps, ${2 * (N - 1) ** 2} triangles, ${bytes} bytes/message`);
console.log(`  publish → decoded: p50 ${q(latencies, 0.5).toFixed(1)} ms, p99 ${q(latencies, 0.99).toFixed(1)} ms, ` +
            `max ${Math.max(...latencies).toFixed(1)} ms`);
const steady = latencies.slice(WARMUP), steadyArrival = arrival.slice(WARMUP), steadyDecode = decodeMs.slice(WARMUP);
console.log(`  after the first ${WARMUP} frames: publish → decoded p50 ${q(steady, 0.5).toFixed(1)} ms, ` +
            `p99 ${q(steady, 0.99).toFixed(1)} ms, max ${Math.max(...steady).toFixed(1)} ms; ` +
            `publish → received p50 ${q(steadyArrival, 0.5).toFixed(1)} ms, p99 ${q(steadyArrival, 0.99).toFixed(1)} ms; ` +
            `decode p99 ${q(steadyDecode, 0.99).toFixed(1)} ms`);
const worst = latencies.map((v, i) => [v, i]).sort((a, b) => b[0] - a[0]).slice(0, 6);
console.log('  worst frames (decoded ms @ index / received ms): ' +
            worst.map(([v, i]) => `${v.toFixed(0)} @ ${i} / ${arrival[i].toFixed(0)}`).join(', '));
console.log(`  draco3d decode alone: p50 ${q(decodeMs, 0.5).toFixed(1)} ms, p99 ${q(decodeMs, 0.99).toFixed(1)} ms`);
console.log(`  Draco encode (server, at load): mean ${encodeMean.toFixed(1)} ms`);
console.log(`  ${STALLED} stalled clients; server: max_held_frames ${status.max_held_frames}, ` +
            `frames_dropped ${status.frames_dropped}`);
