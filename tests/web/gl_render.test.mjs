// The page's own renderer (client/web/gl_render.js, ?render=client) in
// Debian's headless Chromium, whose WebGL2 runs on SwiftShader, against a
// blushd started by tests/integration/test_web_render.sh, which passes:
//   BLUSH_VIEWER_URL, BLUSH_OPERATOR_TOKEN, BLUSH_VIEWER_TOKEN
//   BLUSH_REF_DIR      blush render's PNGs: neutral, anger (1 x 1.27), fear (1 x 0.81), 512x512
//   BLUSH_SUBJECTS     blushd's subjects folder (face.exr), BLUSH_SUBJECT2 another subject
//   BLUSH_SERVER_PID   blushd, for the SIGHUP that reloads the subjects
//   BLUSH_ARTIFACT_DIR where the pairs and their CIEDE2000 maps go
//   BLUSH_CLIENT, BLUSH_LIVELINK, BLUSH_RECORDING  blush-client, blushd's --livelink
//                      address (driving face/live), a Live Link Face recording
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { copyFileSync, readFileSync, writeFileSync } from 'node:fs';
import { join } from 'node:path';
import { spawn } from 'node:child_process';
import { chromium } from 'playwright-core';
import { readPng, writePng, compare } from './png_de.mjs';

const URL_ = process.env.BLUSH_VIEWER_URL;
const OPERATOR = process.env.BLUSH_OPERATOR_TOKEN;
const REF = process.env.BLUSH_REF_DIR;
const ART = process.env.BLUSH_ARTIFACT_DIR || 'artifacts';
const CHROMIUM = process.env.CHROMIUM || '/usr/bin/chromium';
const BG = [38, 40, 46]; // rnd_background_srgb
// SwiftShader draws a 512x512 frame in seconds on a loaded machine.
const SLOW = { timeout: 120000 };
// Polled on a timer: requestAnimationFrame polling stalled in runs here.
const WAIT = { timeout: 120000, polling: 250 };

let browser;
before(async () => {
  assert.ok(URL_ && OPERATOR && REF, 'BLUSH_VIEWER_URL, BLUSH_OPERATOR_TOKEN and BLUSH_REF_DIR must be set');
  browser = await chromium.launch({
    executablePath: CHROMIUM, headless: true,
    args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync', '--disable-dev-shm-usage'],
  });
});
after(async () => { if (browser) await browser.close(); });

const errors = [];
async function open(instance, ctx = null, params = '', mode = 'client') {
  const c = ctx || await browser.newContext({ viewport: { width: 1400, height: 900 } });
  const p = await c.newPage();
  p.on('pageerror', (e) => { errors.push(e.message); console.error('page error:', e.message); });
  p.on('console', (m) => { if (m.type() === 'error') console.error('console:', m.text()); });
  await p.goto(`${URL_}?subject=face&instance=${instance}&render=${mode}${params}#token=${OPERATOR}`);
  await p.waitForFunction(() => window.blushViewer && window.blushViewer.connected && window.blushViewer.handle > 0, null, WAIT);
  return { p, ctx: c };
}

const PRESETS = { neutral: [{}, 1], 'anger ×1.27': [{ anger: 1 }, 1.27], 'fear ×0.81': [{ fear: 1 }, 0.81] };
// Clicks a preset and waits until the page has drawn the state the rig
// applies, and that state is the preset (a preset equal to the current
// state sends nothing new on the state stream).
async function show(p, preset) {
  const shown = await p.evaluate(([w, g]) => {
    const l = window.blushViewer.lastState;
    return !!l && Math.abs(l.globalScale - g) < 1e-5 && Object.entries(l.weights).every(([k, v]) => Math.abs(v - (w[k] || 0)) < 1e-6);
  }, PRESETS[preset]);
  if (!shown) await p.click(`#presets button[data-preset="${preset}"]`, { timeout: 120000 });
  await p.waitForFunction(([w, g]) => {
    const l = window.blushViewer.lastState, s = window.blushStats;
    if (!l || Math.abs(l.globalScale - g) > 1e-5) return false;
    for (const [k, v] of Object.entries(l.weights)) if (Math.abs(v - (w[k] || 0)) > 1e-6) return false;
    return s.draws > 0 && s.drawnSeq === l.seq && !s.pending;
  }, PRESETS[preset], WAIT);
}

async function canvasPng(p) {
  const url = await p.evaluate(() => document.getElementById('client-render').toDataURL('image/png'));
  return readPng(Buffer.from(url.split(',')[1], 'base64'));
}

test('the page draws what blush render draws: neutral, anger 1 x 1.27, fear 1 x 0.81 at 512x512', SLOW, async () => {
  const { p, ctx } = await open('same');
  assert.equal(await p.evaluate(() => window.blushStats.mode), 'client', 'WebGL2 present: client mode by default');
  for (const [name, preset] of [['neutral', 'neutral'], ['anger', 'anger ×1.27'], ['fear', 'fear ×0.81']]) {
    await show(p, preset);
    const page = await canvasPng(p);
    const ref = readPng(readFileSync(join(REF, `${name}.png`)));
    assert.equal(page.width, 512);
    assert.equal(page.height, 512);
    const r = compare(ref, page, BG);
    writeFileSync(join(ART, `${name}-page.png`), writePng(512, 512, page.rgb));
    writeFileSync(join(ART, `${name}-blush-render.png`), writePng(512, 512, ref.rgb));
    writeFileSync(join(ART, `${name}-de.png`), writePng(512, 512, r.heat));
    console.log(`${name}: ΔE2000 over ${r.pixels} face pixels: mean ${r.mean.toFixed(3)}, p95 ${r.p95.toFixed(3)}, p99 ${r.p99.toFixed(3)}, max ${r.max.toFixed(2)}`);
    assert.ok(r.pixels > 50000, `the face covers ${r.pixels} pixels`);
    assert.ok(r.mean <= 1.5, `${name}: mean ΔE2000 ${r.mean.toFixed(3)} <= 1.5`);
    assert.ok(r.p95 <= 5, `${name}: p95 ΔE2000 ${r.p95.toFixed(3)} <= 5`);
  }
  // The states differ from each other far more than the two renderers do.
  const anger = readPng(readFileSync(join(ART, 'anger-page.png'))), neutral = readPng(readFileSync(join(ART, 'neutral-page.png')));
  const dn = compare(neutral, anger, BG);
  console.log(`anger against neutral (both drawn by the page): mean ΔE2000 ${dn.mean.toFixed(3)}, p99 ${dn.p99.toFixed(2)}`);
  assert.ok(dn.p99 > 3, 'anger moves the face and its colour');
  const s = await p.evaluate(() => ({ ...window.blushStats }));
  console.log(`readouts: frame ${s.frameMs.toFixed(0)} ms, state age ${s.stateAgeMs.toFixed(1)} ms (p99 ${s.stateAgeP99Ms.toFixed(1)}), ${(s.bytesPerSec).toFixed(0)} B/s, assets ${s.assetBytes} B`);
  assert.ok(s.draws >= 3 && s.frameMs > 0 && Number.isFinite(s.stateAgeMs));
  await ctx.close();
});

test('compare mode: the page beside the server frame, and their ΔE2000 heat map', { timeout: 240000 }, async () => {
  // A wide window: each of the three pictures several hundred pixels, so
  // the silhouette's few pixels do not weigh in the mean.
  const big = await browser.newContext({ viewport: { width: 1920, height: 1080 } });
  const { p, ctx } = await open('compare', big, '', 'compare');
  assert.equal(await p.evaluate(() => window.blushStats.mode), 'compare');
  await show(p, 'anger ×1.27');
  // The heat map of the same state on both sides (the server frame may
  // come after the page drew it; the map is made again when it does).
  await p.waitForFunction(() => {
    const c = window.blushStats.compare, l = window.blushViewer.lastState;
    return c && l && c.pageSeq === l.seq && c.serverSeq === l.seq;
  }, null, WAIT);
  const c = await p.evaluate(() => ({ ...window.blushStats.compare,
    note: document.getElementById('render-note').textContent,
    heat: (() => { const h = [...document.querySelectorAll('canvas')].find((e) => e.id && /heat/.test(e.id));
      if (!h) return null; const r = h.getBoundingClientRect();
      const d = h.getContext('2d').getImageData(0, 0, h.width, h.height).data; let lit = 0;
      for (let i = 0; i < d.length; i += 4) if (d[i] + d[i + 1] + d[i + 2] > 0) lit++;
      return { id: h.id, w: h.width, h: h.height, shown: r.width > 0 && !h.hidden, lit }; })() }));
  console.log(`compare: ΔE2000 page vs server JPEG over ${c.pixels} face pixels: mean ${c.mean.toFixed(3)}, p50 ${c.p50.toFixed(3)}, p95 ${c.p95.toFixed(3)}; heat map ${c.heat && `${c.heat.w}x${c.heat.h}`}, ${c.heat && c.heat.lit} pixels lit; note "${c.note}"`);
  await p.screenshot({ path: join(ART, 'compare.png') });
  assert.ok(c.heat && c.heat.shown, 'the heat map is shown');
  assert.ok(c.heat.lit > 1000, 'the heat map has the face in it');
  assert.ok(c.pixels > 10000, `the face covers ${c.pixels} pixels`);
  // The server's side is a JPEG (quality 97, no chroma subsampling), so
  // the mean carries its loss as well as the silhouette's few pixels; the
  // page's own budget against blush render's PNG (mean 1.5) holds all the
  // same. Two different states (anger against neutral) differ by a mean
  // of ~5.6.
  assert.ok(c.p50 <= 1, `median ΔE2000 ${c.p50.toFixed(3)} <= 1`);
  assert.ok(c.mean <= 1.5, `mean ΔE2000 ${c.mean.toFixed(3)} <= 1.5 (the JPEG's loss included)`);
  assert.ok(c.heat.w >= 400, `each picture ${c.heat.w} px wide: the three take the whole width of the views`);
  assert.match(c.note, /ΔE2000 over \d+ face pixels: mean/);
  await ctx.close();
});

// Pixels of a compare() whose ΔE2000 is over 3 (its heat's green > 51).
function changedPixels(m) {
  let k = 0;
  for (let o = 0; o < m.heat.length; o += 3) if (m.heat[o] === 255 && m.heat[o + 1] > 51) k++;
  return k;
}

// The mean RGB of both cheeks on the page's canvas (512x512, default camera).
const CHEEKS = [[185, 210, 40, 35], [290, 210, 40, 35]];
function cheeks(png) {
  const m = [0, 0, 0];
  let n = 0;
  for (const [x0, y0, w, h] of CHEEKS) for (let y = y0; y < y0 + h; y++) for (let x = x0; x < x0 + w; x++) {
    const i = 3 * (y * png.width + x);
    for (let k = 0; k < 3; k++) m[k] += png.rgb[i + k];
    n++;
  }
  return m.map((v) => v / n);
}

test('a Live Link take replayed into the served rig moves and blushes the page\'s face', { timeout: 240000 }, async () => {
  assert.ok(process.env.BLUSH_CLIENT && process.env.BLUSH_LIVELINK && process.env.BLUSH_RECORDING,
    'BLUSH_CLIENT, BLUSH_LIVELINK and BLUSH_RECORDING must be set');
  const { p, ctx } = await open('live');
  // The operator's global scale at its top (4): the take's one-sided smile
  // derives at most 0.25 happiness (data/emotion_map.csv), a blush too
  // faint to see at scale 1.
  await p.fill('#w-global-scale-n', '4');
  await p.waitForFunction(() => {
    const l = window.blushViewer.lastState, s = window.blushStats;
    return l && Math.abs(l.globalScale - 4) < 1e-6 && s.draws > 0 && s.drawnSeq === l.seq && !s.pending;
  }, null, WAIT);
  const before_ = await canvasPng(p);
  // The actor smiles, again and again: the take (66 packets, the smile up
  // and down) at 15 packets a second, 4.4 s a smile, so that the derived
  // happiness, smoothed on the server, rises well before the smile ends,
  // and a page drawing one frame every few seconds sees it.
  const sender = spawn(process.env.BLUSH_CLIENT, ['livelink', 'send', process.env.BLUSH_RECORDING, '--to',
    process.env.BLUSH_LIVELINK, '--rate', '15', '--loop', '--quiet'], { stdio: 'inherit' });
  const stopped = new Promise((r) => sender.on('exit', r));
  // One evaluate reads the readouts and, for a new draw when asked, the
  // canvas: nothing can be drawn between them.
  const poll = (seen, shot) => p.evaluate(([seen_, shot_]) => {
    const s = window.blushStats;
    const r = { draws: s.draws, t: performance.now(), age: s.stateAgeMs, lag: s.drawLagMs, w: s.drawnWeights || {}, fps: s.fps };
    if (shot_ && s.draws !== seen_) r.png = document.getElementById('client-render').toDataURL('image/png');
    return r;
  }, [seen, shot]);
  // First the readouts alone (reading a canvas back holds the page's main
  // thread and so the states behind it): every draw's state age and time.
  const draws = [];
  let best = null, bestH = -1, moved = null, bestW = null;
  try {
    let t0 = Date.now();
    while (Date.now() - t0 < 20000 && draws.length < 10) {
      const s = await poll(-1, false);
      if (!draws.length || s.draws !== draws[draws.length - 1].draws) draws.push(s);
      await p.waitForTimeout(50);
    }
    draws.shift(); // the draw before the take (its state age counts from the scale's move)
    // Then the pictures: each new draw read back, the most changed kept.
    let last = -1, shots = 0;
    t0 = Date.now();
    while (Date.now() - t0 < 30000 && shots < 8) {
      const s = await poll(last, true);
      if (s.png) {
        last = s.draws;
        shots++;
        const png = readPng(Buffer.from(s.png.split(',')[1], 'base64'));
        const h = s.w.happiness || 0, m = compare(before_, png, BG);
        m.changed = changedPixels(m);
        if (h > bestH) { bestH = h; best = png; bestW = s.w; }
        if (!moved || m.changed > moved.changed) moved = m;
        if (bestH > 0.2 && moved.changed >= 300) break;
      }
      await p.waitForTimeout(100);
    }
  } finally {
    sender.kill('SIGTERM');
    await stopped;
  }
  const st = await p.evaluate(() => ({ ...window.blushStats }));
  const q99 = (v) => v[Math.min(v.length - 1, Math.floor(0.99 * v.length))];
  const ages = draws.map((d) => d.age).sort((a, b) => a - b), p99 = q99(ages);
  const lags = draws.map((d) => d.lag).sort((a, b) => a - b), lag99 = q99(lags);
  const span = draws.length > 1 ? (draws[draws.length - 1].t - draws[0].t) / (draws[draws.length - 1].draws - draws[0].draws) : NaN;
  const cb = cheeks(before_), ca = cheeks(best);
  const r = moved;
  const dc = Math.hypot(ca[0] - cb[0], ca[1] - cb[1], ca[2] - cb[2]);
  console.log(`live: ${draws.length} draws timed, one every ${span.toFixed(0)} ms ` +
    `(${(1000 / span).toFixed(2)} fps on SwiftShader; the page's own fps readout ${st.fps.toFixed(2)}), ` +
    `state age per draw p50 ${ages[ages.length >> 1].toFixed(0)} / p99 ${p99.toFixed(0)} ms ` +
    `(page's p99 readout ${st.stateAgeP99Ms.toFixed(0)} ms) = ${(p99 / span).toFixed(2)} page frames; ` +
    `from the page's handling of the state to its draw p50 ${lags[lags.length >> 1].toFixed(0)} / p99 ${lag99.toFixed(0)} ms = ${(lag99 / span).toFixed(2)} page frames`);
  console.log(`live: happiness drawn up to ${bestH.toFixed(3)} (x scale 4); cheeks RGB ${cb.map((v) => v.toFixed(1))} -> ${ca.map((v) => v.toFixed(1))} ` +
    `(moved ${dc.toFixed(2)}); the draw that moved most: ${r.changed} pixels over ΔE2000 3, mean ${r.mean.toFixed(3)}, max ${r.max.toFixed(1)}`);
  writeFileSync(join(ART, 'live-before.png'), writePng(512, 512, before_.rgb));
  writeFileSync(join(ART, 'live-smile.png'), writePng(512, 512, best.rgb));
  writeFileSync(join(ART, 'live-de.png'), writePng(512, 512, moved.heat));
  assert.ok(draws.length >= 3, `the page drew the stream (${draws.length} draws)`);
  assert.ok(bestH > 0.1, `the derived happiness reached the page's draw (${bestH}, ${JSON.stringify(bestW)})`);
  assert.ok(dc > 1, `the cheeks changed (${dc.toFixed(2)} RGB units)`);
  assert.ok(ca[0] - ca[1] > cb[0] - cb[1], 'and got redder');
  assert.ok(r.changed >= 300, `the face moved (${r.changed} pixels changed by ΔE2000 > 3)`);
  // Each draw takes the newest state the page has: from its handling to
  // the draw at most the draw before and its own, two page frames. The
  // whole age (printed above) adds the delivery and the wait in the page's
  // task queue, which on this shared machine is the machine's load.
  assert.ok(lag99 <= 2 * span, `state handled -> drawn p99 ${lag99.toFixed(0)} ms <= 2 page frames (${(2 * span).toFixed(0)} ms)`);
  await ctx.close();
});

test('first paint with a cold and a warm cache, and the bytes fetched', SLOW, async () => {
  const ctx = await browser.newContext({ viewport: { width: 1400, height: 900 } });
  const paint = async () => {
    const { p } = await open('paint', ctx);
    await p.waitForFunction(() => window.blushStats.draws > 0, null, WAIT);
    const r = await p.evaluate(() => {
      const res = performance.getEntriesByType('resource').filter((e) => e.name.includes('/assets/'));
      return { ms: window.blushStats.firstPaintMs, transferred: res.reduce((s, e) => s + e.transferSize, 0),
        decoded: res.reduce((s, e) => s + e.decodedBodySize, 0) };
    });
    await p.close();
    return r;
  };
  const cold = await paint(), warm = await paint();
  console.log(`first paint cold: ${cold.ms.toFixed(0)} ms, ${cold.transferred} bytes over the network (${cold.decoded} decoded)`);
  console.log(`first paint warm: ${warm.ms.toFixed(0)} ms, ${warm.transferred} bytes over the network (${warm.decoded} decoded)`);
  assert.ok(cold.transferred > 1e6, 'the cold page fetched the assets');
  assert.ok(warm.transferred < cold.transferred / 20, 'the warm page took the hashed assets from its cache');
  await ctx.close();
});

test('a lost WebGL context recovers and draws the same face', SLOW, async () => {
  const { p, ctx } = await open('lost');
  await show(p, 'anger ×1.27');
  const before_ = await canvasPng(p);
  await p.evaluate(() => { window.__lose = document.getElementById('client-render').getContext('webgl2').getExtension('WEBGL_lose_context'); window.__lose.loseContext(); });
  await p.waitForFunction(() => document.getElementById('client-render').getContext('webgl2').isContextLost(), null, WAIT);
  await p.evaluate(() => window.__lose.restoreContext());
  await p.waitForFunction(() => window.blushStats.contextRestores >= 1, null, WAIT);
  const d0 = await p.evaluate(() => window.blushStats.draws);
  await show(p, 'neutral');
  await show(p, 'anger ×1.27');
  assert.ok(await p.evaluate((d) => window.blushStats.draws > d, d0));
  const r = compare(before_, await canvasPng(p), BG);
  console.log(`after the context came back: ΔE2000 against before, mean ${r.mean.toFixed(4)}, max ${r.max.toFixed(3)}`);
  assert.ok(r.mean < 0.05, 'the same face again');
  await ctx.close();
});

test('a tampered or truncated asset is refused with a message and never drawn', SLOW, async () => {
  for (const how of ['tampered', 'truncated']) {
    const ctx = await browser.newContext({ viewport: { width: 1400, height: 900 } });
    await ctx.route('**/assets/*/subject.bin', async (route) => {
      const res = await route.fetch();
      let body = await res.body();
      if (how === 'tampered') { body = Buffer.from(body); body[body.length >> 1] ^= 0x40; } else body = body.subarray(0, body.length >> 1);
      await route.fulfill({ response: res, body });
    });
    const { p } = await open(`bad-${how}`, ctx);
    await p.waitForFunction(() => window.blushStats.mode === 'server', null, WAIT);
    const s = await p.evaluate(() => ({ reason: window.blushStats.reason, draws: window.blushStats.draws,
      note: document.getElementById('render-note').textContent }));
    console.log(`${how}: ${s.note}`);
    assert.match(s.reason, /tampered or truncated/);
    assert.match(s.note, /refused/);
    assert.equal(s.draws, 0, 'nothing was drawn from it');
    // The page carries on with blushd's frames.
    await p.waitForFunction(() => window.blushViewer.stats.frames.render >= 1, null, WAIT);
    await ctx.close();
  }
});

test('a subject replaced while the page is open reloads its assets and redraws', SLOW, async () => {
  const { p, ctx } = await open('replace');
  await show(p, 'neutral');
  const a = await canvasPng(p);
  const [loads, d0] = await p.evaluate(() => [window.blushStats.assetLoads, window.blushStats.draws]);
  copyFileSync(process.env.BLUSH_SUBJECT2, join(process.env.BLUSH_SUBJECTS, 'face.exr'));
  process.kill(Number(process.env.BLUSH_SERVER_PID), 'SIGHUP');
  // The state does not change: the draw after the new assets is the redraw.
  await p.waitForFunction(([n, d]) => window.blushStats.assetLoads > n && window.blushStats.draws > d && !window.blushStats.pending,
    [loads, d0], WAIT);
  const r = compare(a, await canvasPng(p), BG);
  console.log(`replaced subject: ΔE2000 against the old one, mean ${r.mean.toFixed(2)}`);
  assert.ok(r.mean > 3, 'the new subject (another skin type) is drawn');
  await ctx.close();
  assert.deepEqual(errors, [], 'no page errors');
});
