// The page's own renderer (client/web/gl_render.js, ?render=client) in
// Debian's headless Chromium, whose WebGL2 runs on SwiftShader, against a
// blushd started by tests/integration/test_web_render.sh, which passes:
//   BLUSH_VIEWER_URL, BLUSH_OPERATOR_TOKEN, BLUSH_VIEWER_TOKEN
//   BLUSH_REF_DIR      blush render's PNGs: neutral, anger (1 x 1.27), fear (1 x 0.81), 512x512
//   BLUSH_SUBJECTS     blushd's subjects folder (face.exr), BLUSH_SUBJECT2 another subject
//   BLUSH_SERVER_PID   blushd, for the SIGHUP that reloads the subjects
//   BLUSH_ARTIFACT_DIR where the pairs and their CIEDE2000 maps go
import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { copyFileSync, readFileSync, writeFileSync } from 'node:fs';
import { join } from 'node:path';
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
async function open(instance, ctx = null, params = '') {
  const c = ctx || await browser.newContext({ viewport: { width: 1400, height: 900 } });
  const p = await c.newPage();
  p.on('pageerror', (e) => { errors.push(e.message); console.error('page error:', e.message); });
  p.on('console', (m) => { if (m.type() === 'error') console.error('console:', m.text()); });
  await p.goto(`${URL_}?subject=face&instance=${instance}&render=client${params}#token=${OPERATOR}`);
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
