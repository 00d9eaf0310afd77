// Node client test of the mesh stream (issue #8, docs/stream-protocol.md), with the client
// libraries a developer would use: `ws` and `draco3d` from web/node_modules.
//   node tests/server/node_client_test.mjs path/to/holocap
// Writes a manifest with four binary PLY meshes of different vertex counts, starts
// `holocap serve --port 0 --loop` on it, sends the hello, decodes every frame it receives, and
// checks: HCM1 header fields, strictly increasing frame ids, decoded vertex and triangle counts
// equal to the mesh the frame id stands for (frame_id mod 4) and to what GET /status reports,
// colours present, positions inside the meshes' bounds; then a wrong token gets close code 1008,
// and SIGTERM (sent by pid) stops the server with exit code 0. Then `holocap serve
// --texture-sample` (the sample with an atlas): every frame has texture_bytes > 0, a baseline JPEG
// (FFD8 … FFD9, SOF0 with the atlas size the layout implies), and a Draco TEX_COORD attribute of
// 2 components on as many points as GET /status reports (and no COLOR attribute). Then `serve
// --encode-live --draco-speed 10` on the first manifest: frames decode to the PLY's counts, are
// larger than the speed-5 encodes, and /metrics counts one encode per published mesh.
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

function startServer(args) {
  const proc = spawn(holocap, ['--quiet', 'serve', ...args, '--port', '0', '--token', TOKEN, '--fps', '60', '--loop'],
                     { stdio: ['ignore', 'pipe', 'inherit'] });
  const srv = { proc, out: '' };
  srv.exit = new Promise((resolve) => proc.on('exit', (code, signal) => resolve({ code, signal })));
  srv.port = new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error('holocap serve printed no port within 20 s')), 20000);
    proc.stdout.on('data', (chunk) => {
      srv.out += chunk;
      const m = /listening on http:\/\/127\.0\.0\.1:(\d+)\//.exec(srv.out);
      if (m) { clearTimeout(timer); resolve(Number(m[1])); }
    });
    proc.on('exit', () => reject(new Error(`holocap serve exited early:\n${srv.out}`)));
  });
  return srv;
}

async function stopServer(srv, what) {
  srv.proc.kill('SIGTERM');
  const exit = await Promise.race([srv.exit, new Promise((r) => setTimeout(() => r({ code: 'timeout' }), 10000))]);
  check(exit.code === 0, `${what} exited with ${exit.code} (signal ${exit.signal}) after SIGTERM`);
  if (exit.code === 'timeout') srv.proc.kill('SIGKILL');
  check(/stopped/.test(srv.out), `${what} reported a clean stop`);
}

const server = startServer(['--meshes', dir]);
let port = await server.port;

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
    const uvId = decoder.GetAttributeId(mesh, decoderModule.TEX_COORD);
    out.hasUv = uvId >= 0;
    if (out.hasUv) {
      const uv = decoder.GetAttribute(mesh, uvId);
      out.uvComponents = uv.num_components();
      const uvs = new decoderModule.DracoFloat32Array();
      decoder.GetAttributeFloatForAllPoints(mesh, uv, uvs);
      out.uvValues = uvs.size();
      out.uvMin = Infinity; out.uvMax = -Infinity;
      for (let i = 0; i < out.uvValues; i++) {
        out.uvMin = Math.min(out.uvMin, uvs.GetValue(i)); out.uvMax = Math.max(out.uvMax, uvs.GetValue(i));
      }
      decoderModule.destroy(uvs);
    }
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
  received.push({ frameId, points: mesh.points, faces: mesh.faces, geometryBytes });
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

await stopServer(server, 'holocap serve --meshes');

// The textured sample: the atlas JPEG after the geometry, UVs in TEX_COORD.
// The JPEG's frame size from its SOF marker (baseline: FFC0), or null.
function jpegFrame(bytes) {
  for (let o = 2; o + 9 < bytes.length;) {
    if (bytes[o] !== 0xff) return null;
    const marker = bytes[o + 1], length = bytes.readUInt16BE(o + 2);
    if (marker >= 0xc0 && marker <= 0xcf && marker !== 0xc4 && marker !== 0xc8 && marker !== 0xcc)
      return { marker, height: bytes.readUInt16BE(o + 5), width: bytes.readUInt16BE(o + 7) };
    o += 2 + length;
  }
  return null;
}
const textured = startServer(['--texture-sample']);
port = await textured.port;
const texturedFrames = [];
const tex = await runClient(TOKEN, (data) => {
  const headerBytes = data.readUInt32LE(4), frameId = Number(data.readBigUInt64LE(8));
  const geometryBytes = data.readUInt32LE(24), textureBytes = data.readUInt32LE(28), flags = data.readUInt32LE(32);
  check(headerBytes + geometryBytes + textureBytes === data.length, `textured frame ${frameId}: sizes add up`);
  check(textureBytes > 0, `textured frame ${frameId}: texture_bytes ${textureBytes} > 0`);
  check((flags & 2) === 0, `textured frame ${frameId}: no per-vertex colour flag`);
  const jpeg = data.subarray(headerBytes + geometryBytes, headerBytes + geometryBytes + textureBytes);
  check(jpeg.length >= 4 && jpeg[0] === 0xff && jpeg[1] === 0xd8, `textured frame ${frameId}: JPEG starts with FFD8`);
  check(jpeg.length >= 4 && jpeg.at(-2) === 0xff && jpeg.at(-1) === 0xd9, `textured frame ${frameId}: JPEG ends with FFD9`);
  const mesh = decodeDraco(data.subarray(headerBytes, headerBytes + geometryBytes));
  check(mesh.ok, `textured frame ${frameId}: draco3d decodes it (${mesh.error})`);
  if (mesh.ok) {
    check(mesh.hasUv && mesh.uvComponents === 2, `textured frame ${frameId}: TEX_COORD with 2 components`);
    check(mesh.uvValues === 2 * mesh.points, `textured frame ${frameId}: ${mesh.uvValues} UV values for ${mesh.points} points`);
    check(mesh.uvMin >= 0 && mesh.uvMax <= 1, `textured frame ${frameId}: UVs in [0, 1] (${mesh.uvMin}…${mesh.uvMax})`);
    check(!mesh.hasColor, `textured frame ${frameId}: no COLOR attribute (the atlas replaces it)`);
    // The per-triangle layout of --texture-sample: ceil(sqrt(F)) squares of 8 texels per row.
    const cols = Math.ceil(Math.sqrt(mesh.faces)), rows = Math.ceil(mesh.faces / cols);
    const sof = jpegFrame(jpeg);
    check(sof && sof.marker === 0xc0, `textured frame ${frameId}: baseline JPEG (SOF0), got ${sof && sof.marker}`);
    check(sof && sof.width === 8 * cols && sof.height === 8 * rows,
          `textured frame ${frameId}: atlas ${sof && sof.width}x${sof && sof.height}, layout ${8 * cols}x${8 * rows}`);
  }
  texturedFrames.push({ frameId, points: mesh.points, textureBytes });
  return texturedFrames.length >= 20 ? 'done' : '';
});
check(!tex.timedOut && texturedFrames.length >= 20, `the textured client got 20 frames (got ${tex.frames})`);
const texStatus = await getJson(port, '/status');
const texReported = new Map(texStatus.recent_frames.map((f) => [f.frame_id, f]));
let texMatched = 0;
for (const r of texturedFrames) {
  const s = texReported.get(r.frameId);
  if (!s) continue;
  texMatched++;
  check(s.vertices === r.points && s.texture_bytes === r.textureBytes,
        `textured frame ${r.frameId}: /status reports ${s.vertices} points and ${s.texture_bytes} texture bytes, ` +
        `decoded ${r.points} and received ${r.textureBytes}`);
}
check(texMatched >= 10, `${texMatched} textured frames are in /status's recent_frames`);
await stopServer(textured, 'holocap serve --texture-sample');

// --encode-live: each mesh encoded as it is published (capture_time_ns before the encode), here at
// Draco speed 10 (sequential connectivity: larger than the speed-5 start-up encodes above).
const speed5Bytes = new Map(received.map((r) => [r.frameId % expected.length, r.geometryBytes]));
const live = startServer(['--meshes', dir, '--encode-live', '--draco-speed', '10']);
port = await live.port;
const liveFrames = [];
const liveRun = await runClient(TOKEN, (data) => {
  const headerBytes = data.readUInt32LE(4), frameId = Number(data.readBigUInt64LE(8));
  const geometryBytes = data.readUInt32LE(24);
  const ageMs = Date.now() - Number(data.readBigUInt64LE(16) / 1000000n);
  check(ageMs > -1000 && ageMs < 10000, `live frame ${frameId}: capture_time_ns is recent (${ageMs} ms)`);
  const mesh = decodeDraco(data.subarray(headerBytes, headerBytes + geometryBytes));
  check(mesh.ok, `live frame ${frameId}: draco3d decodes it (${mesh.error})`);
  if (mesh.ok) {
    const want = expected[frameId % expected.length];
    check(mesh.points === want.vertices && mesh.faces === want.triangles,
          `live frame ${frameId}: ${mesh.points}/${mesh.faces}, the PLY has ${want.vertices}/${want.triangles}`);
    const before = speed5Bytes.get(frameId % expected.length);
    if (before !== undefined)
      check(geometryBytes > before, `live frame ${frameId}: speed 10 gives ${geometryBytes} bytes, more than speed 5's ${before}`);
  }
  liveFrames.push(frameId);
  return liveFrames.length >= 20 ? 'done' : '';
});
check(!liveRun.timedOut && liveFrames.length >= 20, `the --encode-live client got 20 frames (got ${liveRun.frames})`);
// /status first: every publish records its encode before it publishes, so the later count of
// encodes is at least the earlier count of published meshes.
const liveStatus = await getJson(port, '/status');
const liveMetrics = await new Promise((resolve) => http.get({ host: '127.0.0.1', port, path: '/metrics' }, (r) => {
  let t = ''; r.on('data', (c) => (t += c)); r.on('end', () => resolve(t));
}));
const encodes = Number((/^holocap_stream_encode_seconds_count (\S+)/m.exec(liveMetrics) || [])[1]);
check(encodes >= liveStatus.frames_in && liveStatus.frames_in >= 20,
      `--encode-live encoded once per published mesh: ${encodes} encodes for ${liveStatus.frames_in} meshes published`);
await stopServer(live, 'holocap serve --encode-live');
fs.rmSync(dir, { recursive: true, force: true });

console.log(`node_client_test: ${received.length} frames decoded, ids ${received[0]?.frameId}…` +
            `${received.at(-1)?.frameId}, ${matched} matched /status`);
console.log(`node_client_test: ${texturedFrames.length} textured frames, ${texMatched} matched /status, ` +
            `atlas JPEG ${texturedFrames[0]?.textureBytes} bytes`);
console.log(`${checks - failures} passed, ${failures} failed`);
process.exit(failures ? 1 : 0);
