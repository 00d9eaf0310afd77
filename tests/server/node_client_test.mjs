// Node client test of the mesh stream (issue #8, docs/stream-protocol.md), with the client
// libraries a developer would use: `ws` and `draco3d` from web/node_modules.
//   node tests/server/node_client_test.mjs path/to/holocap
// Writes a manifest with four binary PLY meshes of different vertex counts, starts
// `holocap serve --port 0 --loop` on it, sends the hello, decodes every frame it receives, and
// checks: HCM1 header fields, strictly increasing frame ids, decoded vertex and triangle counts
// equal to the mesh the frame id stands for (frame_id mod 4) and to what GET /status reports,
// colours present, positions inside the meshes' bounds; then a wrong token gets close code 1008,
// and SIGTERM (sent by pid) stops the server with exit code 0.
import { spawn } from 'node:child_process';
import fs from 'node:fs';
import http from 'node:http';
import os from 'node:os';
import path from 'node:path';
import { createRequire } from 'node:module';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));
const root = path.resolve(here, '../..');
const require = createRequire(path.join(root, 'web', 'package.json'));
let WebSocket, draco3d;
try {
  WebSocket = require('ws');
  draco3d = require('draco3d');
} catch (e) {
  console.error(`node_client_test: web/node_modules lacks ws or draco3d (${e.message}); run scripts/install-deps.sh`);
  process.exit(1);
}

const holocap = process.argv[2];
if (!holocap || !fs.existsSync(holocap)) {
  console.error('usage: node node_client_test.mjs path/to/holocap');
  process.exit(2);
}

const TOKEN = 'node-test-token-42';
const FRAMES_WANTED = 40;
const GRIDS = [6, 9, 12, 15];  // n×n vertices per mesh
let failures = 0, checks = 0;
function check(cond, what) {
  checks++;
  if (!cond) {
    failures++;
    console.error(`FAIL: ${what}`);
  }
}

// A binary little-endian PLY of an n×n height-field grid with per-vertex colour.
function writeGridPly(file, n) {
  const nv = n * n, nf = 2 * (n - 1) * (n - 1);
  const header = 'ply\nformat binary_little_endian 1.0\n' +
      `element vertex ${nv}\nproperty float x\nproperty float y\nproperty float z\n` +
      'property uchar red\nproperty uchar green\nproperty uchar blue\n' +
      `element face ${nf}\nproperty list uchar int vertex_indices\nend_header\n`;
  const body = Buffer.alloc(nv * 15 + nf * 13);
  let o = 0;
  for (let j = 0; j < n; j++) {
    for (let i = 0; i < n; i++) {
      const x = -0.5 + i / (n - 1), z = -0.5 + j / (n - 1);
      body.writeFloatLE(x, o); body.writeFloatLE(1 + 0.1 * Math.sin(5 * x) * Math.cos(4 * z), o + 4);
      body.writeFloatLE(z, o + 8);
      body.writeUInt8((i * 37) & 255, o + 12); body.writeUInt8((j * 59) & 255, o + 13); body.writeUInt8(128, o + 14);
      o += 15;
    }
  }
  for (let j = 0; j + 1 < n; j++) {
    for (let i = 0; i + 1 < n; i++) {
      const a = j * n + i, b = a + 1, c = a + n, d = c + 1;
      for (const [p, q, r] of [[a, c, b], [b, c, d]]) {
        body.writeUInt8(3, o); body.writeInt32LE(p, o + 1); body.writeInt32LE(q, o + 5); body.writeInt32LE(r, o + 9);
        o += 13;
      }
    }
  }
  fs.writeFileSync(file, Buffer.concat([Buffer.from(header, 'ascii'), body]));
  return { vertices: nv, triangles: nf };
}

function getJson(port, target) {
  return new Promise((resolve, reject) => {
    http.get({ host: '127.0.0.1', port, path: target }, (res) => {
      let data = '';
      res.on('data', (c) => (data += c));
      res.on('end', () => { try { resolve(JSON.parse(data)); } catch (e) { reject(e); } });
    }).on('error', reject);
  });
}

const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'holocap-node-client-'));
fs.mkdirSync(path.join(dir, 'mesh'));
const expected = GRIDS.map((n, k) => writeGridPly(path.join(dir, 'mesh', `${String(k).padStart(6, '0')}.ply`), n));
fs.writeFileSync(path.join(dir, 'manifest.json'), JSON.stringify({
  format: 'holocap-meshes', version: 1, fps: 30,
  frames: GRIDS.map((_, k) => ({ frame: k, file: `mesh/${String(k).padStart(6, '0')}.ply` })),
}));

const server = spawn(holocap, ['--quiet', 'serve', '--meshes', dir, '--port', '0', '--token', TOKEN, '--fps', '60',
                               '--loop'], { stdio: ['ignore', 'pipe', 'inherit'] });
let serverOut = '';
const serverExit = new Promise((resolve) => server.on('exit', (code, signal) => resolve({ code, signal })));
const port = await new Promise((resolve, reject) => {
  const timer = setTimeout(() => reject(new Error('holocap serve printed no port within 20 s')), 20000);
  server.stdout.on('data', (chunk) => {
    serverOut += chunk;
    const m = /listening on http:\/\/127\.0\.0\.1:(\d+)\//.exec(serverOut);
    if (m) { clearTimeout(timer); resolve(Number(m[1])); }
  });
  server.on('exit', () => reject(new Error(`holocap serve exited early:\n${serverOut}`)));
});

const decoderModule = await draco3d.createDecoderModule({});
function decodeDraco(bytes) {
  const decoder = new decoderModule.Decoder();
  const mesh = new decoderModule.Mesh();
  const status = decoder.DecodeArrayToMesh(new Int8Array(bytes.buffer, bytes.byteOffset, bytes.length),
                                           bytes.length, mesh);
  const out = { ok: status.ok(), error: status.error_msg() };
  if (out.ok) {
    out.points = mesh.num_points();
    out.faces = mesh.num_faces();
    const pos = decoder.GetAttribute(mesh, decoder.GetAttributeId(mesh, decoderModule.POSITION));
    const values = new decoderModule.DracoFloat32Array();
    decoder.GetAttributeFloatForAllPoints(mesh, pos, values);
    out.minY = Infinity; out.maxY = -Infinity; out.maxAbsXZ = 0;
    for (let i = 0; i < out.points; i++) {
      const x = values.GetValue(3 * i), y = values.GetValue(3 * i + 1), z = values.GetValue(3 * i + 2);
      out.minY = Math.min(out.minY, y); out.maxY = Math.max(out.maxY, y);
      out.maxAbsXZ = Math.max(out.maxAbsXZ, Math.abs(x), Math.abs(z));
    }
    out.hasColor = decoder.GetAttributeId(mesh, decoderModule.COLOR) >= 0;
    decoderModule.destroy(values);
  }
  decoderModule.destroy(mesh);
  decoderModule.destroy(decoder);
  return out;
}

function runClient(token, onFrame) {
  return new Promise((resolve) => {
    const ws = new WebSocket(`ws://127.0.0.1:${port}/stream`);
    ws.binaryType = 'nodebuffer';
    const result = { welcome: null, frames: 0, closeCode: null };
    const timer = setTimeout(() => { result.timedOut = true; ws.terminate(); }, 20000);
    ws.on('open', () => ws.send(JSON.stringify({ type: 'hello', protocol: 1, token })));
    ws.on('message', (data, isBinary) => {
      if (!isBinary) {
        const msg = JSON.parse(data.toString());
        if (msg.type === 'welcome') result.welcome = msg;
        return;
      }
      result.frames++;
      if (onFrame(data) === 'done') ws.close(1000);
    });
    ws.on('close', (code) => { clearTimeout(timer); result.closeCode = code; resolve(result); });
    ws.on('error', () => {});
  });
}

const received = [];
const good = await runClient(TOKEN, (data) => {
  check(data.length >= 40, `frame of ${data.length} bytes holds the 40-byte header`);
  check(data.toString('ascii', 0, 4) === 'HCM1', 'magic HCM1');
  const headerBytes = data.readUInt32LE(4);
  const frameId = Number(data.readBigUInt64LE(8));
  const captureNs = data.readBigUInt64LE(16);
  const geometryBytes = data.readUInt32LE(24), textureBytes = data.readUInt32LE(28), reserved = data.readUInt32LE(36);
  check(headerBytes === 40, `header_bytes ${headerBytes} == 40`);
  check(headerBytes + geometryBytes + textureBytes === data.length, `frame ${frameId}: sizes add up to the message`);
  check(textureBytes === 0 && reserved === 0, `frame ${frameId}: texture_bytes and reserved are 0`);
  const ageMs = Date.now() - Number(captureNs / 1000000n);
  check(ageMs > -1000 && ageMs < 10000, `frame ${frameId}: capture_time_ns is recent (${ageMs} ms)`);
  const mesh = decodeDraco(data.subarray(headerBytes, headerBytes + geometryBytes));
  check(mesh.ok, `frame ${frameId}: draco3d decodes it (${mesh.error})`);
  received.push({ frameId, points: mesh.points, faces: mesh.faces });
  if (mesh.ok) {
    const want = expected[frameId % expected.length];
    check(mesh.points === want.vertices, `frame ${frameId}: ${mesh.points} vertices, the PLY has ${want.vertices}`);
    check(mesh.faces === want.triangles, `frame ${frameId}: ${mesh.faces} triangles, the PLY has ${want.triangles}`);
    check(mesh.hasColor, `frame ${frameId}: COLOR attribute present`);
    check(mesh.minY > 0.89 && mesh.maxY < 1.11 && mesh.maxAbsXZ < 0.501, `frame ${frameId}: positions inside the grid`);
  }
  return received.length >= FRAMES_WANTED ? 'done' : '';
});
check(!good.timedOut, `the good client got ${FRAMES_WANTED} frames within 20 s (got ${good.frames})`);
check(good.welcome && good.welcome.protocol === 1 && good.welcome.units === 'm' && good.welcome.up === '+Y' &&
      good.welcome.fps === 60, `welcome ${JSON.stringify(good.welcome)}`);
check(received.length >= FRAMES_WANTED, `received ${received.length} frames`);
for (let i = 1; i < received.length; i++) {
  check(received[i].frameId > received[i - 1].frameId,
        `frame ids increase: ${received[i - 1].frameId} then ${received[i].frameId}`);
}

// What the server says it sent.
const status = await getJson(port, '/status');
const reported = new Map(status.recent_frames.map((f) => [f.frame_id, f]));
let matched = 0;
for (const r of received) {
  const s = reported.get(r.frameId);
  if (!s) continue;
  matched++;
  check(s.vertices === r.points && s.triangles === r.faces,
        `frame ${r.frameId}: /status reports ${s.vertices}/${s.triangles}, decoded ${r.points}/${r.faces}`);
}
check(matched >= 10, `${matched} received frames are in /status's recent_frames`);

const bad = await runClient('wrong-token', () => '');
check(bad.closeCode === 1008, `wrong token closed with ${bad.closeCode}, expected 1008`);
check(bad.frames === 0, 'no frame reaches a client with a wrong token');

server.kill('SIGTERM');
const exit = await Promise.race([serverExit, new Promise((r) => setTimeout(() => r({ code: 'timeout' }), 10000))]);
check(exit.code === 0, `holocap serve exited with ${exit.code} (signal ${exit.signal}) after SIGTERM`);
if (exit.code === 'timeout') server.kill('SIGKILL');
check(/stopped/.test(serverOut), 'holocap serve reported a clean stop');
fs.rmSync(dir, { recursive: true, force: true });

console.log(`node_client_test: ${received.length} frames decoded, ids ${received[0]?.frameId}…` +
            `${received.at(-1)?.frameId}, ${matched} matched /status`);
console.log(`${checks - failures} passed, ${failures} failed`);
process.exit(failures ? 1 : 0);
