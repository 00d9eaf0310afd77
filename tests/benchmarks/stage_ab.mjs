// Two holocap builds side by side on the same take: `holocap reconstruct` with each binary in
// alternated rounds (A, B, A, B, …, so a slow period of this shared machine hits both), then per run
// the median over frames 1 … N−1 of the frame's stage sum and of each stage (`ms` of report.json,
// a queue finish per stage), and whether B's meshes are byte-identical to A's (the check every
// speed-only change in docs/benchmarks.md quotes). Not a test: it prints.
//   node tests/benchmarks/stage_ab.mjs BIN_A BIN_B SEQUENCE [rounds=2] [-- reconstruct args…]
// e.g. node tests/benchmarks/stage_ab.mjs /tmp/holocap-before build/bin/holocap /work/seqs/demo60 2 \
//        -- --config configs/pipeline/reconstruct.yaml --frames 0:12
// (copy the "before" binary out of build/ first: a rebuild replaces it). Outputs go to a temporary
// folder that is removed at the end.
import { spawnSync } from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';

const argv = process.argv.slice(2);
const dash = argv.indexOf('--');
const positional = dash >= 0 ? argv.slice(0, dash) : argv;
const extra = dash >= 0 ? argv.slice(dash + 1) : [];
const [binA, binB, sequence, roundsArg = '2'] = positional;
if (!binA || !binB || !sequence) {
  console.error('usage: node tests/benchmarks/stage_ab.mjs BIN_A BIN_B SEQUENCE [rounds=2] [-- reconstruct args…]');
  process.exit(2);
}
const rounds = Number(roundsArg);
if (!Number.isInteger(rounds) || rounds < 1) {
  console.error(`stage_ab: rounds = '${roundsArg}': must be a positive integer`);
  process.exit(2);
}
for (const b of [binA, binB]) {
  if (!fs.existsSync(b)) {
    console.error(`stage_ab: ${b}: no such binary (build it, or copy the baseline build there first)`);
    process.exit(2);
  }
}

const median = (v) => {
  const s = [...v].sort((a, b) => a - b);
  const n = s.length;
  return n === 0 ? NaN : n % 2 ? s[(n - 1) / 2] : 0.5 * (s[n / 2 - 1] + s[n / 2]);
};

const work = fs.mkdtempSync(path.join(os.tmpdir(), 'stage-ab-'));
const runs = [];
try {
  for (let r = 1; r <= rounds; ++r) {
    for (const [label, bin] of [['A', binA], ['B', binB]]) {
      const out = path.join(work, `${label}${r}`);
      const res = spawnSync(bin, ['reconstruct', '--sequence', sequence, '--out', out, ...extra], {
        stdio: ['ignore', 'ignore', 'pipe'],
        encoding: 'utf8',
      });
      if (res.status !== 0) {
        console.error(`stage_ab: ${bin} reconstruct failed (exit ${res.status}):\n${(res.stderr || '').slice(-2000)}`);
        process.exit(1);
      }
      const report = JSON.parse(fs.readFileSync(path.join(out, 'report.json'), 'utf8'));
      const frames = report.frames.slice(1);
      const stages = [...new Set(frames.flatMap((f) => Object.keys(f.ms)))].sort();
      const totals = frames.map((f) => Object.values(f.ms).reduce((a, b) => a + b, 0));
      const perStage = Object.fromEntries(stages.map((s) => [s, median(frames.map((f) => f.ms[s] ?? 0))]));
      runs.push({ label, round: r, out, total: median(totals), perStage, frames: frames.length });
      const cells = stages.filter((s) => perStage[s] > 0).map((s) => `${s} ${perStage[s].toFixed(1)}`).join(', ');
      console.log(`${label} round ${r}: frame ${median(totals).toFixed(1)} ms (median of ${frames.length}); ${cells}`);
    }
  }
  // Byte identity of every mesh file of B's first run against A's.
  const meshA = path.join(runs[0].out, 'mesh'), meshB = path.join(runs[1].out, 'mesh');
  const files = fs.readdirSync(meshA).sort();
  const differ = files.filter((f) => {
    const b = path.join(meshB, f);
    return !fs.existsSync(b) || !fs.readFileSync(path.join(meshA, f)).equals(fs.readFileSync(b));
  });
  console.log(differ.length === 0 && fs.readdirSync(meshB).length === files.length
                  ? `meshes: byte-identical (${files.length} files)`
                  : `meshes: ${differ.length} of ${files.length} files differ (first: ${differ.slice(0, 3).join(', ')})`);
  const ratio = median(runs.filter((x) => x.label === 'B').map((x) => x.total)) /
                median(runs.filter((x) => x.label === 'A').map((x) => x.total));
  console.log(`B / A frame time: ${ratio.toFixed(3)} (medians of the runs' medians)`);
} finally {
  fs.rmSync(work, { recursive: true, force: true });
}
