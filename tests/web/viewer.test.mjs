// The web viewer (client/web) in a real browser: Debian's headless Chromium
// driven by playwright-core against a blushd started by
// tests/integration/test_web_viewer.sh, which passes:
//   BLUSH_VIEWER_URL        http://127.0.0.1:PORT/
//   BLUSH_OPERATOR_TOKEN    a token with the operator role
//   BLUSH_VIEWER_TOKEN      a token with the viewer role
//   BLUSH_ARTIFACT_DIR      where the screenshots go
//   CHROMIUM                the browser (default /usr/bin/chromium)
// The subject is `blush synth`'s synthetic face, whose hemoglobin map has
// the cheeks at about (0.33, 0.38) and (0.67, 0.38) of its UV square.
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { mkdirSync } from 'node:fs';
import { join } from 'node:path';
import { chromium } from 'playwright-core';

const URL_ = process.env.BLUSH_VIEWER_URL;
const OPERATOR = process.env.BLUSH_OPERATOR_TOKEN;
const VIEWER = process.env.BLUSH_VIEWER_TOKEN;
const ARTIFACTS = process.env.BLUSH_ARTIFACT_DIR || 'artifacts';
const CHROMIUM = process.env.CHROMIUM || '/usr/bin/chromium';
mkdirSync(ARTIFACTS, { recursive: true });

let browser;
before(async () => {
  assert.ok(URL_ && OPERATOR && VIEWER, 'BLUSH_VIEWER_URL, BLUSH_OPERATOR_TOKEN and BLUSH_VIEWER_TOKEN must be set');
  // playwright gives every launch a fresh temporary --user-data-dir. The
  // background-networking flags keep Chromium off a network it cannot reach.
  browser = await chromium.launch({
    executablePath: CHROMIUM,
    headless: true,
    args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync', '--disable-dev-shm-usage'],
  });
});
after(async () => { if (browser) await browser.close(); });

async function page() {
  const ctx = await browser.newContext({ viewport: { width: 1400, height: 760 } });
  const p = await ctx.newPage();
  p.on('pageerror', (e) => console.error('page error:', e.message));
  p.on('console', (m) => { if (m.type() === 'error') console.error('console:', m.text()); });
  await p.goto(URL_);
  return p;
}

async function connectAs(p, token) {
  await p.fill('#token', token);
  await p.click('#connect');
}

const stats = (p) => p.evaluate(() => ({
  frames: { ...window.blushViewer.stats.frames },
  lastSeq: { ...window.blushViewer.stats.lastSeq },
  connects: window.blushViewer.stats.connects,
  seq: window.blushViewer.seq,
}));

// Mean RGB of a rectangle given in fractions of the canvas.
function regionMean(p, id, x0, y0, x1, y1) {
  return p.evaluate(([id, x0, y0, x1, y1]) => {
    const cv = document.getElementById(id);
    const ctx = cv.getContext('2d');
    const X0 = Math.floor(x0 * cv.width), Y0 = Math.floor(y0 * cv.height);
    const w = Math.max(1, Math.floor((x1 - x0) * cv.width)), h = Math.max(1, Math.floor((y1 - y0) * cv.height));
    const d = ctx.getImageData(X0, Y0, w, h).data;
    const s = [0, 0, 0];
    for (let i = 0; i < d.length; i += 4) { s[0] += d[i]; s[1] += d[i + 1]; s[2] += d[i + 2]; }
    const n = d.length / 4;
    return s.map((v) => v / n);
  }, [id, x0, y0, x1, y1]);
}

const CHEEKS = [[0.27, 0.32, 0.39, 0.44], [0.61, 0.32, 0.73, 0.44]];
async function cheekMean(p, id) {
  const a = await regionMean(p, id, ...CHEEKS[0]);
  const b = await regionMean(p, id, ...CHEEKS[1]);
  return a.map((v, i) => (v + b[i]) / 2);
}
// In the rendered frame (a frontal view), the cheeks sit beside the nose,
// below the eyes.
const RENDER_CHEEKS = [[0.38, 0.55, 0.46, 0.64], [0.56, 0.55, 0.64, 0.64]];
async function renderCheeks(p) {
  const a = await regionMean(p, 'render', ...RENDER_CHEEKS[0]);
  const b = await regionMean(p, 'render', ...RENDER_CHEEKS[1]);
  return a.map((v, i) => (v + b[i]) / 2);
}
const dist = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);

test('operator: connect, move the anger slider, the cheeks change colour in a new frame', async () => {
  const p = await page();
  await connectAs(p, OPERATOR);
  await p.waitForFunction(() => document.getElementById('status').textContent.includes('connected as operator'));
  await p.waitForFunction(() => window.blushViewer.stats.frames.hemo >= 1 && window.blushViewer.stats.frames.render >= 1);
  assert.equal(await p.isDisabled('#w-anger'), false, 'an operator can move the sliders');
  assert.equal(await p.isHidden('#viewer-note'), true);
  const before = await stats(p);
  const hemo0 = await cheekMean(p, 'hemo');
  const render0 = await renderCheeks(p);
  // The slider as a person moves it: focus, then End (weight 1).
  await p.focus('#w-anger');
  await p.keyboard.press('End');
  assert.equal(await p.inputValue('#w-anger'), '1');
  await p.waitForFunction((b) => {
    const s = window.blushViewer.stats;
    return window.blushViewer.seq > b.seq && s.lastSeq.hemo >= window.blushViewer.seq && s.frames.hemo > b.frames.hemo &&
      s.lastSeq.render >= window.blushViewer.seq && s.frames.render > b.frames.render;
  }, before);
  const after_ = await stats(p);
  assert.ok(after_.frames.hemo > before.frames.hemo, 'a new hemoglobin frame arrived');
  const hemo1 = await cheekMean(p, 'hemo');
  const render1 = await renderCheeks(p);
  const dh = dist(hemo0, hemo1), dr = dist(render0, render1);
  console.log(`cheeks (hemoglobin map) rgb ${hemo0.map((v) => v.toFixed(1))} -> ${hemo1.map((v) => v.toFixed(1))}, distance ${dh.toFixed(1)}`);
  console.log(`cheeks (rendered frame) rgb ${render0.map((v) => v.toFixed(1))} -> ${render1.map((v) => v.toFixed(1))}, distance ${dr.toFixed(1)}`);
  // Anger adds blood to the cheeks: warmer and brighter on the colour map.
  assert.ok(dh > 10, `the cheeks' colour changed measurably (${dh.toFixed(1)} of 441)`);
  assert.ok(hemo1[0] > hemo0[0], 'the cheeks got redder on the map');
  assert.ok(dr > 0.5, `the rendered frame changed (${dr.toFixed(2)})`);
  // The latency readout shows numbers.
  await p.waitForFunction(() => /ms/.test(document.getElementById('lat-ping').textContent));
  assert.match(await p.textContent('#lat-server'), /\d+(\.\d+)? ms/);
  assert.match(await p.textContent('#lat-e2e'), /\d+ ms/);
  await p.screenshot({ path: join(ARTIFACTS, 'viewer.png') });

  // Reconnect: the socket drops, the page comes back on its own to the same
  // subject and instance, with its subscriptions and its state.
  const s0 = await stats(p);
  await p.evaluate(() => window.blushViewer.dropConnection());
  await p.waitForFunction((c) => window.blushViewer.stats.connects > c, s0.connects, { timeout: 10000 });
  // The restored state is sent again under a new seq; wait for its frame.
  await p.waitForFunction((s) => {
    const v = window.blushViewer;
    return v.seq > s.seq && v.stats.lastSeq.hemo >= v.seq && v.stats.frames.hemo > s.frames.hemo;
  }, s0);
  const hemo2 = await cheekMean(p, 'hemo');
  assert.ok(dist(hemo1, hemo2) < 3, `after the reconnect the state is the same (${dist(hemo1, hemo2).toFixed(1)})`);
  assert.equal(await p.inputValue('#w-anger'), '1');
  await p.context().close();
});

test('viewer role: frames arrive, no active sliders, a note says why', async () => {
  const p = await page();
  await connectAs(p, VIEWER);
  await p.waitForFunction(() => document.getElementById('status').textContent.includes('connected as viewer'));
  await p.waitForFunction(() => window.blushViewer.stats.frames.hemo >= 1);
  const sliders = await p.$$('#sliders input[type=range]');
  assert.ok(sliders.length >= 2, `sliders are shown (${sliders.length})`);
  for (const s of sliders) assert.equal(await s.isDisabled(), true, 'every slider is disabled');
  assert.equal(await p.isVisible('#viewer-note'), true);
  // A disabled slider ignores the keyboard: no state is sent.
  await p.focus('#w-anger').catch(() => {});
  await p.keyboard.press('End');
  assert.equal((await stats(p)).seq, 0, 'a viewer sends no SET_STATE');
  await p.screenshot({ path: join(ARTIFACTS, 'viewer-role.png') });
  await p.context().close();
});

test('a wrong token shows a clear error and does not retry', async () => {
  const p = await page();
  await connectAs(p, 'not-a-token');
  await p.waitForSelector('#error:not([hidden])');
  const text = await p.textContent('#error');
  assert.match(text, /wrong token/i);
  await p.waitForFunction(() => document.getElementById('status').textContent.startsWith('not connected'));
  await p.waitForTimeout(1500);
  assert.equal((await stats(p)).connects, 0);
  assert.match(await p.textContent('#status'), /^not connected/);
  await p.screenshot({ path: join(ARTIFACTS, 'viewer-wrong-token.png') });
  await p.context().close();
});

// Protocol 1.1: a viewer's sliders follow the state stream (an operator's
// move on another page, then the face tracking that blushd --livelink
// receives), the curves and applied weights show, and the record button
// keeps a take that `blush-client play` can read.
test('sliders follow STATE; face tracking shows; a take is recorded', async () => {
  const { execFileSync } = await import('node:child_process');
  const openLive = async (p) => {
    await p.fill('#instance', 'live');
    await p.click('#open');
    await p.waitForFunction(() => document.getElementById('opened').textContent.includes('/ live') &&
      window.blushViewer.lastState !== null);
  };
  const v = await page();
  await connectAs(v, VIEWER);
  await v.waitForFunction(() => document.getElementById('status').textContent.includes('connected as viewer'));
  await openLive(v);
  assert.equal(await v.inputValue('#w-anger'), '0');
  const o = await page();
  await connectAs(o, OPERATOR);
  await o.waitForFunction(() => document.getElementById('status').textContent.includes('connected as operator'));
  await openLive(o);
  await o.focus('#w-anger');
  await o.keyboard.press('End');
  // The viewer never touched its (disabled) slider: it moved with the state.
  await v.waitForFunction(() => document.getElementById('w-anger').value === '1');
  assert.equal(await v.textContent('#applied [data-basis=anger] output'), '1.00');
  await v.click('#record');
  assert.equal(await v.evaluate(() => window.blushViewer.recording), true);
  // The actor smiles: a Live Link Face recording over UDP into face/live.
  execFileSync(process.env.BLUSH_CLIENT, ['livelink', 'send', process.env.BLUSH_RECORDING, '--to', process.env.BLUSH_LIVELINK,
    '--rate', '120', '--quiet'], { stdio: 'inherit' });
  await v.waitForFunction(() => {
    const s = window.blushViewer.lastState;
    return s && s.curves.mouthSmileLeft > 0.9;
  });
  const st = await v.evaluate(() => window.blushViewer.lastState);
  assert.ok(st.weights.happiness > 0.1, `happiness derived from the smile (${st.weights.happiness})`);
  assert.ok(Number(await v.inputValue('#w-happiness')) > 0.1, 'the happiness slider followed');
  assert.equal(await v.textContent('#curves-note'), '', 'curves are drawn');
  // The operator's page follows too (it did not move happiness itself).
  await o.waitForFunction(() => Number(document.getElementById('w-happiness').value) > 0.1);
  await v.screenshot({ path: join(ARTIFACTS, 'viewer-livelink.png') });
  const download = v.waitForEvent('download');
  await v.click('#record');
  const dl = await download;
  assert.match(dl.suggestedFilename(), /^take-face-.*\.csv$/);
  const csv = await v.evaluate(() => window.blushViewer.takeCsv());
  const lines = csv.trim().split('\n');
  assert.match(lines[0], /^Timecode,BlendShapeCount,EyeBlinkLeft,EyeLookDownLeft,/);
  assert.match(lines[0], /,state_anger,/);
  assert.ok(lines.length > 5, `rows recorded (${lines.length - 1})`);
  const head = lines[0].split(','), last = lines[lines.length - 1].split(',');
  assert.equal(head.length, last.length);
  assert.ok(Number(last[head.indexOf('MouthSmileLeft')]) > 0.9);
  assert.match(last[0], /^\d\d:\d\d:\d\d:\d\d\.\d{3}$/);
  // Kept as an artifact (test_client_livelink.sh plays such a take back).
  const { writeFileSync } = await import('node:fs');
  writeFileSync(join(ARTIFACTS, 'viewer-take.csv'), csv);
  await v.context().close();
  await o.context().close();
});
