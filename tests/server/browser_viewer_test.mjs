// End-to-end browser test of the viewer (issue #8): `holocap serve` with its built-in sample,
// Debian's headless Chromium driven by playwright-core (from web/node_modules; it never downloads
// a browser). The page must connect with the token from the URL fragment, decode >= 30 frames
// with DRACOLoader (decoder files served by the gateway, no network), show increasing frame ids,
// and render the subject: non-background pixels in the centre of the canvas.
//   node tests/server/browser_viewer_test.mjs path/to/holocap [screenshot.png]
import { spawn } from 'node:child_process';
import fs from 'node:fs';
import os from 'node:os';
import path from 'node:path';
import { createRequire } from 'node:module';
import { fileURLToPath } from 'node:url';

const root = path.resolve(path.dirname(fileURLToPath(import.meta.url)), '../..');
const require = createRequire(path.join(root, 'web', 'package.json'));
const CHROMIUM = '/usr/bin/chromium';
let chromium;
try {
  ({ chromium } = require('playwright-core'));
} catch (e) {
  console.error(`browser_viewer_test: web/node_modules lacks playwright-core (${e.message}); run scripts/install-deps.sh`);
  process.exit(1);
}
if (!fs.existsSync(CHROMIUM)) {
  console.error(`browser_viewer_test: ${CHROMIUM} missing; run scripts/install-deps.sh (installs chromium)`);
  process.exit(1);
}
const holocap = process.argv[2];
const screenshotPath = process.argv[3];
let failures = 0, checks = 0;
function check(cond, what) {
  checks++;
  if (!cond) { failures++; console.error(`FAIL: ${what}`); }
}

const TOKEN = 'browser-test-token-7';
const server = spawn(holocap, ['--quiet', 'serve', '--port', '0', '--token', TOKEN, '--web', path.join(root, 'web')],
                     { stdio: ['ignore', 'pipe', 'inherit'] });
let out = '';
const exited = new Promise((resolve) => server.on('exit', (code) => resolve(code)));
const port = await new Promise((resolve, reject) => {
  const timer = setTimeout(() => reject(new Error('holocap serve printed no port within 20 s')), 20000);
  server.stdout.on('data', (c) => {
    out += c;
    const m = /listening on http:\/\/127\.0\.0\.1:(\d+)\//.exec(out);
    if (m) { clearTimeout(timer); resolve(Number(m[1])); }
  });
});

const userDataDir = fs.mkdtempSync(path.join(os.tmpdir(), 'holocap-chromium-'));
let browser;
try {
  browser = await chromium.launchPersistentContext(userDataDir, {
    executablePath: CHROMIUM,
    headless: true,
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking'],
    viewport: { width: 640, height: 480 },
  });
  const page = browser.pages()[0] || await browser.newPage();
  const requests = [];
  page.on('request', (r) => requests.push(r.url()));
  const consoleErrors = [];
  page.on('console', (m) => { if (m.type() === 'error') consoleErrors.push(m.text()); });
  await page.goto(`http://127.0.0.1:${port}/#token=${TOKEN}`);
  const ids = [];
  const t0 = Date.now();
  while (Date.now() - t0 < 30000) {
    const s = await page.evaluate(() => ({ ...window.holocapViewer }));
    if (s.lastShownId >= 0 && ids.at(-1) !== s.lastShownId) ids.push(s.lastShownId);
    if (s.shown >= 30) break;
    await page.waitForTimeout(100);
  }
  const state = await page.evaluate(() => ({ ...window.holocapViewer }));
  check(state.connected && state.welcome && state.welcome.units === 'm', `connected with a welcome (${JSON.stringify(state.welcome)})`);
  check(state.shown >= 30, `decoded and shown ${state.shown} frames (want >= 30)`);
  check(state.vertices > 0, `the mesh on screen has ${state.vertices} vertices`);
  for (let i = 1; i < ids.length; i++) check(ids[i] > ids[i - 1], `shown ids increase: ${ids[i - 1]} then ${ids[i]}`);
  check(Number.isFinite(state.latencyMs) && state.latencyMs < 5000, `latency ${state.latencyMs} ms is measured`);
  check(!state.error, `no viewer error (${state.error})`);
  // Worker scripts come as blob: URLs of the page's origin; nothing may leave the gateway.
  const local = (u) => u.replace(/^blob:/, '').startsWith(`http://127.0.0.1:${port}/`) || u.startsWith('data:');
  check(requests.length > 0 && requests.every(local),
        `every request went to the gateway: ${requests.filter((u) => !local(u)).join(', ')}`);
  check(consoleErrors.length === 0, `no console errors: ${consoleErrors.join(' | ')}`);

  // The subject in the centre: pixels that differ from the background colour (0x1d1f24).
  const centre = await page.evaluate(() => {
    const src = document.querySelector('#view canvas');
    const c = document.createElement('canvas');
    c.width = src.width; c.height = src.height;
    const g = c.getContext('2d');
    g.drawImage(src, 0, 0);
    const w = Math.floor(c.width / 4), h = Math.floor(c.height / 4);
    const d = g.getImageData(Math.floor(c.width / 2 - w / 2), Math.floor(c.height / 2 - h / 2), w, h).data;
    let subject = 0;
    for (let i = 0; i < d.length; i += 4) {
      if (Math.abs(d[i] - 0x1d) + Math.abs(d[i + 1] - 0x1f) + Math.abs(d[i + 2] - 0x24) > 40) subject++;
    }
    return { subject, total: d.length / 4 };
  });
  check(centre.subject > 0.5 * centre.total,
        `centre of the canvas shows the subject: ${centre.subject} of ${centre.total} pixels differ from the background`);
  if (screenshotPath) await page.screenshot({ path: screenshotPath });
  console.log(`browser_viewer_test: ${state.shown} frames shown (last id ${state.lastShownId}), ` +
              `${state.droppedStale} stale decodes dropped, latency ${Math.round(state.latencyMs)} ms, ` +
              `centre ${centre.subject}/${centre.total} subject pixels`);
} catch (e) {
  check(false, `browser run: ${e.stack || e}`);
} finally {
  if (browser) await browser.close();
  fs.rmSync(userDataDir, { recursive: true, force: true });
  server.kill('SIGTERM');
  const code = await Promise.race([exited, new Promise((r) => setTimeout(() => r('timeout'), 10000))]);
  if (code === 'timeout') server.kill('SIGKILL');
  check(code === 0, `holocap serve exited with ${code} after SIGTERM`);
}
console.log(`${checks - failures} passed, ${failures} failed`);
process.exit(failures ? 1 : 0);
