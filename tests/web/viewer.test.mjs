// The web viewer (client/web) in a real browser: Debian's headless Chromium
// driven by playwright-core against a blushd started by
// tests/integration/test_web_viewer.sh, which passes:
//   BLUSH_VIEWER_URL        http://127.0.0.1:PORT/
//   BLUSH_OPERATOR_TOKEN    a token with the operator role
//   BLUSH_VIEWER_TOKEN      a token with the viewer role
//   BLUSH_ARTIFACT_DIR      where the screenshots go
//   BLUSH_OUTAGE_URL, BLUSH_OUTAGE_PID  a second blushd the outage test stops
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

async function page(viewport = { width: 1400, height: 760 }, url = URL_, extra = {}) {
  const ctx = await browser.newContext({ viewport, ...extra });
  const p = await ctx.newPage();
  p.on('pageerror', (e) => console.error('page error:', e.message));
  p.on('console', (m) => { if (m.type() === 'error') console.error('console:', m.text()); });
  // These tests watch blushd's rendered frames; the page's own renderer
  // (?render=client, the default) has gl_render.test.mjs.
  const u = new URL(url);
  if (!u.searchParams.has('render')) u.searchParams.set('render', 'server');
  await p.goto(u.href);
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
  // The derived happiness shows in the APPLIED bars; the sliders keep the
  // operators' weights (anger 1 as set, happiness 0: nobody set it).
  assert.ok(Number(await v.textContent('#applied [data-basis=happiness] output')) > 0.1, 'the applied bar shows the smile');
  assert.equal(await v.inputValue('#w-happiness'), '0', 'the happiness slider is the operators\' 0');
  assert.equal(await v.inputValue('#w-anger'), '1', 'the anger slider is the operator\'s 1');
  assert.equal(await v.isHidden('#tracking-note'), false, 'a note says what the sliders show');
  assert.equal(await v.textContent('#curves-note'), '', 'curves are drawn');
  // The operator's page: the same (its own weights on the sliders).
  await o.waitForFunction(() => Number(document.querySelector('#applied [data-basis=happiness] output').textContent) > 0.1);
  assert.equal(await o.inputValue('#w-happiness'), '0');
  assert.equal(await o.inputValue('#w-anger'), '1');
  assert.equal(await o.evaluate(() => window.blushViewer.weights.happiness || 0), 0, 'nothing derived became the operator\'s');
  await v.screenshot({ path: join(ARTIFACTS, 'viewer-livelink.png') });
  // Neutral calibration from the page: refused for a viewer, taken for the
  // operator while the actor's packets arrive, refused once they stop.
  await v.click('#calibrate');
  await v.waitForFunction(() => document.getElementById('calibrate-note').textContent.includes('Only an operator'));
  const { spawn } = await import('node:child_process');
  // --loop moves the frame numbers on after its first pass, which the
  // server drops as older than the smile just sent (same phone, same frames).
  const sender = spawn(process.env.BLUSH_CLIENT, ['livelink', 'send', process.env.BLUSH_RECORDING, '--to', process.env.BLUSH_LIVELINK,
    '--rate', '60', '--loop', '--quiet'], { stdio: 'inherit' });
  const stopped = new Promise((r) => sender.on('exit', r));
  await o.waitForTimeout(1500);
  await o.click('#calibrate');
  await o.waitForFunction(() => /^(Calibrated|Not calibrated)/.test(document.getElementById('calibrate-note').textContent),
    null, { timeout: 15000 });
  sender.kill('SIGTERM');
  await stopped;
  const calNote = await o.textContent('#calibrate-note');
  assert.match(calNote, /^Calibrated: the rest pose is the mean of the last 2 s/, calNote);
  await o.waitForTimeout(2500); // no packets for over 2 s now
  await o.click('#calibrate');
  await o.waitForFunction(() => document.getElementById('calibrate-note').textContent.startsWith('Not calibrated'),
    null, { timeout: 15000 });
  assert.match(await o.textContent('#calibrate-note'), /no Live Link curves in the last 2 s/);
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

// Issue 14 item 8: the address names the subject, the instance and the
// token (as scripts/demo.sh prints it); the page opens that rig by
// itself and takes the token out of the address bar.
test('the address opens subject, instance and token', async () => {
  const p = await page(undefined, `${URL_}?subject=face&instance=fromurl#token=${OPERATOR}`);
  await p.waitForFunction(() => document.getElementById('opened').textContent.includes('face / fromurl'));
  await p.waitForFunction(() => window.blushViewer.stats.frames.hemo >= 1);
  assert.equal(await p.inputValue('#instance'), 'fromurl');
  const href = await p.evaluate(() => location.href);
  assert.ok(!href.includes(OPERATOR) && !href.includes('token'), `token left the address bar (${href})`);
  assert.match(href, /\?subject=face&instance=fromurl(&render=server)?$/);
  assert.equal(await p.evaluate(() => window.blushViewer.instance), 'fromurl');
  // A subject the server does not have: said, and the first one is shown.
  const q = await page(undefined, `${URL_}?subject=nosuch&instance=x#token=${VIEWER}`);
  await q.waitForSelector('#error:not([hidden])');
  assert.match(await q.textContent('#error'), /"nosuch".*not on this server/);
  await q.waitForFunction(() => document.getElementById('opened').textContent.includes('face / x'));
  await p.context().close();
  await q.context().close();
});

// Item 10: exact values, the paper's presets, the neutral comparison, the
// colour bar and one fps readout per stream.
test('number fields, presets, neutral comparison, colour bar, fps per stream', async () => {
  const p = await page(undefined, `${URL_}?subject=face&instance=precise#token=${OPERATOR}`);
  await p.waitForFunction(() => window.blushViewer.stats.frames.hemo >= 1 && window.blushViewer.lastState !== null);
  // A typed value: the slider moves, the state is sent, STATE reports it.
  await p.fill('#w-anger-n', '0.37');
  assert.equal(await p.inputValue('#w-anger'), '0.37');
  await p.waitForFunction(() => Math.abs(window.blushViewer.lastState.weights.anger - 0.37) < 1e-6);
  await p.fill('#w-global-scale-n', '2.35');
  await p.waitForFunction(() => Math.abs(window.blushViewer.lastState.globalScale - 2.35) < 1e-6);
  // Out of range: marked, not sent, not clamped.
  const seq0 = (await stats(p)).seq;
  await p.fill('#w-anger-n', '1.5');
  assert.equal(await p.evaluate(() => document.getElementById('w-anger-n').classList.contains('bad')), true);
  await p.waitForTimeout(300);
  assert.equal((await stats(p)).seq, seq0, 'an out-of-range number sends nothing');
  assert.equal(await p.inputValue('#w-anger'), '0.37');
  // Presets: the synthetic face has anger and fear; figure 1's sad smile
  // needs sadness, which it may lack (then the button is disabled).
  const names = await p.$$eval('#presets button', (bs) => bs.map((b) => [b.textContent, b.disabled]));
  assert.deepEqual(names.map((n) => n[0]), ['neutral', 'sad smile', 'anger ×1.27', 'fear ×0.81', 'disgust']);
  await p.click('#presets button[data-preset="anger ×1.27"]');
  await p.waitForFunction(() => {
    const s = window.blushViewer.lastState;
    return Math.abs(s.globalScale - 1.27) < 1e-6 && Math.abs(s.weights.anger - 1) < 1e-6 && s.weights.fear === 0;
  });
  assert.equal(await p.inputValue('#w-global-scale-n'), '1.27');
  assert.equal(await p.inputValue('#w-anger-n'), '1.00');
  await p.click('#presets button[data-preset="fear ×0.81"]');
  await p.waitForFunction(() => {
    const s = window.blushViewer.lastState;
    return Math.abs(s.globalScale - 0.81) < 1e-6 && Math.abs(s.weights.fear - 1) < 1e-6 && s.weights.anger === 0;
  });
  await p.click('#presets button[data-preset="anger ×1.27"]');
  await p.waitForFunction(() => Math.abs(window.blushViewer.lastState.globalScale - 1.27) < 1e-6);
  // The colour bar is colour.js's ramp: top = level 255, bottom = level 0.
  const bar = await p.evaluate(() => {
    const cv = document.getElementById('hemo-bar');
    const ctx = cv.getContext('2d');
    return { top: [...ctx.getImageData(0, 0, 1, 1).data.slice(0, 3)], bottom: [...ctx.getImageData(0, cv.height - 1, 1, 1).data.slice(0, 3)],
      hi: document.getElementById('bar-hi').textContent, lo: document.getElementById('bar-lo').textContent };
  });
  assert.deepEqual(bar.top, [252, 253, 191]);
  assert.deepEqual(bar.bottom, [0, 0, 4]);
  assert.equal(bar.hi, '0.08');
  assert.equal(bar.lo, '0');
  // fps: one number per stream, named.
  await p.waitForFunction(() => /frame/.test(document.getElementById('lat-fps').textContent) &&
    /map/.test(document.getElementById('lat-fps').textContent), null, { timeout: 15000 });
  // Side by side: a neutral rig's frames beside the current one; with
  // anger ×1.27 the cheeks differ.
  await p.selectOption('#compare', 'side');
  await p.waitForFunction(() => (window.blushViewer.stats.frames.neutral || 0) >= 1);
  await p.waitForTimeout(300);
  const cur = await renderCheeks(p);
  const a = await regionMean(p, 'neutral', ...RENDER_CHEEKS[0]);
  const b = await regionMean(p, 'neutral', ...RENDER_CHEEKS[1]);
  const neu = a.map((v, i) => (v + b[i]) / 2);
  console.log(`cheeks neutral rgb ${neu.map((v) => v.toFixed(1))}, anger x1.27 ${cur.map((v) => v.toFixed(1))}`);
  assert.ok(dist(cur, neu) > 0.5, `current and neutral differ (${dist(cur, neu).toFixed(2)})`);
  const boxes = await p.evaluate(() => ['neutral', 'render'].map((id) => document.getElementById(id).getBoundingClientRect().toJSON()));
  assert.ok(boxes[0].right <= boxes[1].left + 1, 'neutral is left of current');
  await p.screenshot({ path: join(ARTIFACTS, 'viewer-compare-side.png') });
  await p.selectOption('#compare', 'split');
  await p.fill('#split-pos', '30');
  const clip = await p.evaluate(() => document.getElementById('neutral-fig').style.clipPath);
  assert.equal(clip, 'inset(0px 70% 0px 0px)');
  const sb = await p.evaluate(() => ['neutral', 'render'].map((id) => document.getElementById(id).getBoundingClientRect().toJSON()));
  assert.ok(Math.abs(sb[0].left - sb[1].left) < 1 && Math.abs(sb[0].top - sb[1].top) < 1, 'split: one over the other');
  await p.screenshot({ path: join(ARTIFACTS, 'viewer-compare-split.png') });
  await p.selectOption('#compare', 'none');
  await p.waitForFunction(() => document.getElementById('neutral-fig').hidden);
  await p.context().close();
});

// Item 11: the layout fills a 1920×1080 window and stacks on a phone.
test('layout: fills 1920x1080, stacks on a phone', async () => {
  const big = await page({ width: 1920, height: 1080 }, `${URL_}?subject=face&instance=stage#token=${VIEWER}`);
  await big.waitForFunction(() => window.blushViewer.stats.frames.hemo >= 1 && window.blushViewer.stats.frames.render >= 1);
  const L = await big.evaluate(() => {
    const r = (id) => document.getElementById(id).getBoundingClientRect().toJSON();
    return { render: r('render'), hemo: r('hemo'), controls: document.querySelector('.controls').getBoundingClientRect().toJSON(),
      scrollW: document.documentElement.scrollWidth, side: document.getElementById('render').width,
      hemoW: document.getElementById('hemo').width };
  });
  console.log(`1920x1080: render ${L.render.width.toFixed(0)} px, hemoglobin ${L.hemo.width.toFixed(0)} px, controls at x ${L.controls.left.toFixed(0)}, frames asked ${L.side} px`);
  assert.ok(L.render.width >= 700 && L.hemo.width >= 650, `the views use the window (${L.render.width}, ${L.hemo.width})`);
  assert.ok(L.render.bottom <= 1080 && L.hemo.bottom <= 1080, 'the views fit the window height');
  assert.ok(L.hemo.left > L.render.right, 'the views side by side');
  assert.ok(L.controls.left > L.hemo.right && L.controls.right <= 1920, 'the controls to the right, inside');
  assert.ok(L.scrollW <= 1920, `no horizontal scroll (${L.scrollW})`);
  // Rendered frames are asked for at the canvas's device-pixel size (dpr 1
  // here), not the 256² subject's: no upscaling in the browser. The map
  // stays at the subject's size.
  assert.ok(Math.abs(L.side - Math.round(L.render.width)) <= 2, `rendered frames at the canvas size (${L.side} for ${L.render.width})`);
  assert.equal(L.hemoW, 256, `the map at the subject's size (${L.hemoW})`);
  await big.screenshot({ path: join(ARTIFACTS, 'viewer-1920x1080.png') });
  await big.context().close();

  const phone = await page({ width: 390, height: 844 }, `${URL_}?subject=face&instance=stage#token=${VIEWER}`,
    { deviceScaleFactor: 2, isMobile: true, hasTouch: true });
  await phone.waitForFunction(() => window.blushViewer.stats.frames.hemo >= 1 && window.blushViewer.stats.frames.render >= 1);
  const P = await phone.evaluate(() => {
    const r = (id) => document.getElementById(id).getBoundingClientRect().toJSON();
    return { render: r('render'), hemo: r('hemo'), controls: document.querySelector('.controls').getBoundingClientRect().toJSON(),
      scrollW: document.documentElement.scrollWidth, side: document.getElementById('render').width };
  });
  // devicePixelRatio 2: the frame is asked for at twice the CSS width.
  assert.ok(Math.abs(P.side - Math.round(2 * P.render.width)) <= 3, `phone frames at 2 × ${P.render.width} (${P.side})`);
  console.log(`390x844 phone: render ${P.render.width.toFixed(0)} px at y ${P.render.top.toFixed(0)}, hemoglobin at y ${P.hemo.top.toFixed(0)}, controls at y ${P.controls.top.toFixed(0)}`);
  assert.ok(P.hemo.top >= P.render.bottom, 'stacked: the map below the frame');
  assert.ok(P.controls.top >= P.hemo.bottom, 'stacked: the controls below the map');
  assert.ok(P.render.width >= 300, `the frame spans the phone (${P.render.width})`);
  assert.ok(P.scrollW <= 390, `no horizontal scroll (${P.scrollW})`);
  await phone.screenshot({ path: join(ARTIFACTS, 'viewer-phone.png'), fullPage: true });
  await phone.context().close();
});

// Sharp frames at the canvas size, a floating error banner, side by side
// that fills a 1920x1080 window, and a split divider dragged on the
// picture. Failures are collected so that every screenshot is taken.
test('viewer layout: frames at canvas size, floating banner, side by side fills, split drags', async () => {
  const bad = [];
  const check = (ok, msg) => { if (!ok) bad.push(msg); };
  const big = await page({ width: 1920, height: 1080 }, `${URL_}?subject=face&instance=shots#token=${OPERATOR}`);
  await big.waitForFunction(() => window.blushViewer.stats.frames.hemo >= 1 && window.blushViewer.stats.frames.render >= 1);
  await big.click('#presets button[data-preset="anger ×1.27"]');
  await big.waitForTimeout(800);
  const box = (p, id) => p.evaluate((id) => document.getElementById(id).getBoundingClientRect().toJSON(), id);
  const r0 = await box(big, 'render');
  const side0 = await big.evaluate(() => document.getElementById('render').width);
  console.log(`1920x1080: render canvas ${r0.width.toFixed(0)} css px shows a ${side0} px frame`);
  check(side0 >= Math.round(r0.width) - 2, `rendered frame ${side0} px for a ${r0.width} px canvas`);
  await big.screenshot({ path: join(ARTIFACTS, 'viewer-sharp-1920x1080.png') });
  // An error: the banner floats, the page does not grow or scroll.
  const h0 = await big.evaluate(() => document.documentElement.scrollHeight);
  await big.fill('#instance', 'no spaces allowed');
  await big.click('#open');
  await big.waitForSelector('#error:not([hidden])');
  const h1 = await big.evaluate(() => document.documentElement.scrollHeight);
  const r1 = await box(big, 'render');
  console.log(`error banner: page height ${h0} -> ${h1} px, render top ${r0.top.toFixed(0)} -> ${r1.top.toFixed(0)}`);
  check(h1 <= 1080, `the banner made the page scroll (${h1} px high)`);
  check(Math.abs(r1.top - r0.top) < 1, `the banner moved the views (${r0.top} -> ${r1.top})`);
  await big.screenshot({ path: join(ARTIFACTS, 'viewer-error-1920x1080.png') });
  await big.click('#error');
  check(await big.isHidden('#error'), 'a click dismisses the banner');
  await big.fill('#instance', 'shots');
  // Side by side fills the window: neutral and current each ~ the height.
  await big.selectOption('#compare', 'side');
  await big.waitForFunction(() => (window.blushViewer.stats.frames.neutral || 0) >= 1);
  await big.waitForTimeout(1200); // the resize settles, frames at the new size
  const n = await box(big, 'neutral'), c = await box(big, 'render');
  const used = (n.width * n.height + c.width * c.height) / (1920 * 1080);
  console.log(`side by side 1920x1080: neutral ${n.width.toFixed(0)} px, current ${c.width.toFixed(0)} px, ${(100 * used).toFixed(0)} % of the window`);
  check(n.width >= 700 && c.width >= 700, `side by side frames are small (${n.width}, ${c.width})`);
  check(n.bottom <= 1080 && c.bottom <= 1080, 'side by side frames fit the window height');
  check(used >= 0.5, `side by side uses ${(100 * used).toFixed(0)} % of the window`);
  check(n.right <= c.left + 1, 'neutral left of current');
  // Within 15 % of the canvas the frames keep their size (714 for 769 here).
  const sideNow = await big.evaluate(() => document.getElementById('render').width);
  check(Math.abs(sideNow - c.width) / c.width < 0.15, `side by side, frames at ${sideNow} px for ${c.width} px`);
  await big.screenshot({ path: join(ARTIFACTS, 'viewer-side-1920x1080.png') });
  // Split: drag on the picture from 50 % to 25 %.
  await big.selectOption('#compare', 'split');
  await big.waitForTimeout(600);
  const s = await box(big, 'render');
  await big.mouse.move(s.left + 0.5 * s.width, s.top + 0.5 * s.height);
  await big.mouse.down();
  await big.mouse.move(s.left + 0.4 * s.width, s.top + 0.5 * s.height, { steps: 4 });
  await big.mouse.move(s.left + 0.25 * s.width, s.top + 0.45 * s.height, { steps: 4 });
  await big.mouse.up();
  const pos = Number(await big.inputValue('#split-pos'));
  const clip = await big.evaluate(() => document.getElementById('neutral-fig').style.clipPath);
  console.log(`split dragged on the picture to ${pos} % (${clip})`);
  check(Math.abs(pos - 25) <= 1, `dragging the picture moved the divider to ${pos}, not 25`);
  check(clip === 'inset(0px 75% 0px 0px)', `clip ${clip}`);
  await big.screenshot({ path: join(ARTIFACTS, 'viewer-split-1920x1080.png') });
  // A smaller window: frames are asked for again at the new canvas size.
  await big.selectOption('#compare', 'none');
  await big.setViewportSize({ width: 1200, height: 700 });
  await big.waitForTimeout(300);
  const small = await box(big, 'render');
  await big.waitForFunction((w) => Math.abs(document.getElementById('render').width - w) <= 2, Math.round(small.width),
    { timeout: 8000 }).catch(() => {});
  const sideSmall = await big.evaluate(() => document.getElementById('render').width);
  console.log(`window 1200x700: render canvas ${small.width.toFixed(0)} css px shows a ${sideSmall} px frame`);
  check(Math.abs(sideSmall - Math.round(small.width)) <= 2, `after the resize, frames at ${sideSmall} px for ${small.width} px`);
  await big.context().close();
  // The phone: side by side stacks, the banner floats, the divider drags by touch.
  const phone = await page({ width: 390, height: 844 }, `${URL_}?subject=face&instance=shots#token=${OPERATOR}`,
    { deviceScaleFactor: 2, isMobile: true, hasTouch: true });
  await phone.waitForFunction(() => window.blushViewer.stats.frames.hemo >= 1 && window.blushViewer.stats.frames.render >= 1);
  await phone.selectOption('#compare', 'side');
  await phone.waitForFunction(() => (window.blushViewer.stats.frames.neutral || 0) >= 1);
  const ph0 = await phone.evaluate(() => document.documentElement.scrollHeight);
  await phone.fill('#instance', 'no spaces');
  await phone.click('#open');
  await phone.waitForSelector('#error:not([hidden])');
  const ph1 = await phone.evaluate(() => document.documentElement.scrollHeight);
  check(ph1 === ph0, `the banner changed the phone page's height (${ph0} -> ${ph1})`);
  const pw = await phone.evaluate(() => document.documentElement.scrollWidth);
  check(pw <= 390, `phone scrolls sideways (${pw})`);
  await phone.screenshot({ path: join(ARTIFACTS, 'viewer-side-phone.png') });
  await phone.context().close();
  assert.deepEqual(bad, []);
});

// Item 9: a server outage dims the frame, says since when, and stops the
// latency and fps readouts. A second blushd is stopped for it.
test('outage: dimmed, "disconnected since", readouts stop', async () => {
  const url = process.env.BLUSH_OUTAGE_URL, pid = Number(process.env.BLUSH_OUTAGE_PID);
  assert.ok(url && pid, 'BLUSH_OUTAGE_URL and BLUSH_OUTAGE_PID must be set');
  const p = await page(undefined, `${url}?subject=face&instance=stage#token=${OPERATOR}`);
  await p.waitForFunction(() => window.blushViewer.stats.frames.hemo >= 1 && /ms/.test(document.getElementById('lat-ping').textContent));
  // Frames come when the state changes: a few presets over 1.5 s give the
  // readouts something to show.
  for (let i = 0; i < 6; i++) {
    await p.click(`#presets button[data-preset="${i % 2 ? 'neutral' : 'anger ×1.27'}"]`);
    await p.waitForTimeout(250);
  }
  await p.waitForFunction(() => /map/.test(document.getElementById('lat-fps').textContent) &&
    /ms/.test(document.getElementById('lat-server').textContent), null, { timeout: 15000 });
  assert.equal(await p.isHidden('#outage'), true);
  // A frozen server (the socket stays open, nothing answers): noticed by
  // the missing PONGs within three ping intervals (6 s) plus one.
  const tf = new Date();
  process.kill(pid, 'SIGSTOP');
  try {
    await p.waitForSelector('#outage:not([hidden])', { timeout: 12000 });
    const frozenSince = new Date(await p.evaluate(() => window.blushViewer.downSince));
    console.log(`frozen server noticed after ${((frozenSince - tf) / 1000).toFixed(1)} s`);
    assert.ok(frozenSince - tf > 3000 && frozenSince - tf < 10000, 'noticed by the missing PONGs');
    assert.equal(await p.textContent('#lat-ping'), '–');
  } finally {
    process.kill(pid, 'SIGCONT');
  }
  // Back: the banner goes, the page is connected again.
  await p.waitForSelector('#outage', { state: 'hidden', timeout: 20000 });
  assert.equal(await p.evaluate(() => window.blushViewer.downSince), null);
  await p.waitForFunction(() => document.getElementById('status').textContent.includes('connected as operator'));
  // A server that exits: the socket closes and the outage shows at once.
  const t0 = new Date();
  process.kill(pid, 'SIGTERM');
  await p.waitForSelector('#outage:not([hidden])', { timeout: 10000 });
  const text = await p.textContent('#outage');
  assert.match(text, /^disconnected since \d\d:\d\d:\d\d$/);
  const since = new Date(await p.evaluate(() => window.blushViewer.downSince));
  assert.ok(Math.abs(since - t0) < 5000, `the time is when it went down (${since.toISOString()} vs ${t0.toISOString()})`);
  const dim = await p.evaluate(() => Number(getComputedStyle(document.getElementById('render')).opacity));
  assert.ok(dim < 0.5, `the frame is dimmed (opacity ${dim})`);
  for (const id of ['#lat-server', '#lat-e2e', '#lat-ping', '#lat-fps']) assert.equal(await p.textContent(id), '–', `${id} stopped`);
  await p.waitForTimeout(2500); // a ping interval and a reconnect attempt later: still stopped
  for (const id of ['#lat-ping', '#lat-fps']) assert.equal(await p.textContent(id), '–', `${id} still stopped`);
  assert.match(await p.textContent('#status'), /reconnecting/);
  await p.screenshot({ path: join(ARTIFACTS, 'viewer-outage.png') });
  await p.context().close();
});
