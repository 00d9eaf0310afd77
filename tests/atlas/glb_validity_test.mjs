// Issue #7's validity target, end to end: `holocap simulate` a 2-frame take, `holocap reconstruct
// --format glb` it (Draco + the per-triangle atlas), then every GLB must pass the Khronos glTF
// validator (npm gltf-validator, from web/node_modules) with 0 errors, and its Draco buffer must
// decode with Debian's draco_decoder (package draco) into as many triangles as reconstruct reported.
//   node tests/atlas/glb_validity_test.mjs build/bin/holocap
import { execFileSync } from 'node:child_process';
import { mkdtempSync, readFileSync, rmSync, statSync, writeFileSync } from 'node:fs';
import { createRequire } from 'node:module';
import { tmpdir } from 'node:os';
import { join, resolve } from 'node:path';

const holocap = resolve(process.argv[2] ?? 'build/bin/holocap');
const root = resolve(new URL('../..', import.meta.url).pathname);
const require = createRequire(join(root, 'web', 'package.json'));
let validator;
try {
  validator = require('gltf-validator');
} catch (e) {
  console.error('gltf-validator missing from web/node_modules: run scripts/install-deps.sh');
  process.exit(1);
}

const dir = mkdtempSync(join(tmpdir(), 'holocap-glb-'));
let failed = 0;
const fail = (msg) => { console.error('FAIL: ' + msg); failed++; };
try {
  const run = (args) => execFileSync(holocap, args, { cwd: root, stdio: ['ignore', 'pipe', 'pipe'] });
  run(['--quiet', 'simulate', '--rig', 'configs/rig/studio8-small.yaml', '--frames', '2', '--jpeg',
       '--out', join(dir, 'seq')]);
  // 8 mm voxels and Euclidean skinning keep it quick under the sanitizers: validity, not accuracy.
  run(['reconstruct', '--sequence', join(dir, 'seq'), '--out', join(dir, 'out'), '--format', 'glb',
       '--max-triangles', '20000', '--set', 'fusion.voxel_m=0.008', '--set', 'graph.heat_skinning=false']);
  const report = JSON.parse(readFileSync(join(dir, 'out', 'report.json'), 'utf8'));
  const frames = report.frames.filter((f) => f.file);
  if (frames.length !== 2) fail(`expected 2 meshes, report lists ${frames.length}`);
  for (const f of frames) {
    const path = join(dir, 'out', f.file);
    const bytes = new Uint8Array(readFileSync(path));
    const result = await validator.validateBytes(bytes, { uri: f.file, maxIssues: 50 });
    const { numErrors, numWarnings, numInfos } = result.issues;
    const required = result.info?.extensionsRequired ?? [];
    console.log(`${f.file}: ${bytes.length} bytes, ${f.mesh.triangles} triangles; validator: ${numErrors} errors, ` +
                `${numWarnings} warnings, ${numInfos} infos; extensionsRequired ${JSON.stringify(required)}`);
    for (const m of result.issues.messages.filter((m) => m.severity === 0)) console.error('  ', m.code, m.pointer, m.message);
    if (numErrors !== 0) fail(`${f.file}: ${numErrors} validator errors`);
    if (!required.includes('KHR_draco_mesh_compression')) fail(`${f.file}: KHR_draco_mesh_compression not required`);
    if ((result.info?.hasTextures ?? false) !== true) fail(`${f.file}: no texture`);
    // Debian's draco_decoder reads raw Draco (.drc), not GLB: the primitive's compressed bufferView
    // is cut out of the GLB's BIN chunk as it is and decoded to an OBJ.
    const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
    const jsonLen = view.getUint32(12, true);
    const gltf = JSON.parse(new TextDecoder().decode(bytes.subarray(20, 20 + jsonLen)));
    const binStart = 20 + jsonLen + 8;
    const ext = gltf.meshes[0].primitives[0].extensions.KHR_draco_mesh_compression;
    const bv = gltf.bufferViews[ext.bufferView];
    const drc = join(dir, `frame_${f.frame}.drc`);
    writeFileSync(drc, bytes.subarray(binStart + (bv.byteOffset ?? 0), binStart + (bv.byteOffset ?? 0) + bv.byteLength));
    const obj = join(dir, `decoded_${f.frame}.obj`);
    execFileSync('draco_decoder', ['-i', drc, '-o', obj], { stdio: ['ignore', 'pipe', 'pipe'] });
    const faces = readFileSync(obj, 'utf8').split('\n').filter((l) => l.startsWith('f ')).length;
    console.log(`  draco_decoder: ${faces} faces (${statSync(obj).size} bytes of OBJ)`);
    if (faces !== f.mesh.triangles) fail(`${f.file}: draco_decoder gave ${faces} faces, reconstruct wrote ${f.mesh.triangles}`);
  }
} catch (e) {
  fail(String(e.stderr ?? e));
} finally {
  rmSync(dir, { recursive: true, force: true });
}
if (failed) process.exit(1);
console.log('glb validity: all GLBs valid and decodable');
