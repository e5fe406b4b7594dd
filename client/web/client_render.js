// Where the face is drawn: ?render=client (the page's own WebGL2 renderer,
// gl_render.js, driven by the state stream), server (blushd's rendered
// frames) or compare (both side by side with a CIEDE2000 heat map). The
// default is client where WebGL2 and the render assets are there; without
// them the page shows server frames and says why. app.js calls the hooks
// at the bottom (open, state, bytes); everything else is here, including
// the readouts, exported as window.blushStats.
import { GlRenderer, loadAssets } from './gl_render.js';
import { lab, de2000 } from './deltae.js';
import { CURVES } from './wire.js';

const $ = (id) => document.getElementById(id);
const param = new URLSearchParams(location.search).get('render');
const R = {
  want: ['client', 'server', 'compare'].includes(param) ? param : 'client',
  mode: 'server', reason: '', gl: null, assets: null, subjectUrl: '', canvas: null, heat: null,
  token: '', subject: '', state: null, dirty: false, view: { yaw: 0, pitch: 0, distance: 0 },
  reopen: null, loading: null, error: '',
};
const stats = {
  get mode() { return R.mode; }, get reason() { return R.reason; }, get error() { return R.error; },
  fps: 0, frameMs: 0, draws: 0, stateAgeMs: 0, stateAgeP99Ms: 0, bytesPerSec: 0, assetBytes: 0,
  firstPaintMs: null, contextRestores: 0, assetLoads: 0, compare: null, drawnSeq: -1,
  get view() { return { ...R.view }; },
  // A state or view is waiting to be drawn.
  get pending() { return R.dirty; },
};
window.blushStats = stats;

function webgl2() {
  try {
    const gl = document.createElement('canvas').getContext('webgl2');
    if (!gl) return 'this browser has no WebGL2';
    if (!gl.getExtension('EXT_color_buffer_float')) return 'WebGL2 without float render targets (EXT_color_buffer_float)';
    return '';
  } catch (e) { return `WebGL2 failed: ${e.message}`; }
}
const noGl = R.want === 'server' ? 'asked for with ?render=server' : webgl2();
if (noGl) R.reason = noGl;

// ---- the page's parts (made here so index.html stays as it is) ----

function parts() {
  if (R.canvas) return;
  const box = document.querySelector('.current');
  R.canvas = document.createElement('canvas');
  R.canvas.id = 'client-render';
  R.canvas.width = 512; R.canvas.height = 512;
  R.canvas.title = 'drawn in this page: drag to orbit, wheel or pinch to zoom, double-click to reset';
  R.canvas.style.touchAction = 'none';
  box.appendChild(R.canvas);
  R.heat = document.createElement('canvas');
  R.heat.id = 'client-heat';
  R.heat.width = 512; R.heat.height = 512;
  R.heat.title = 'CIEDE2000 between the two: black 0, red 2.5, yellow 5 and above';
  R.heat.hidden = true;
  box.appendChild(R.heat);
  const cap = document.querySelector('#render-label').parentElement;
  const reset = document.createElement('button');
  reset.id = 'reset-view'; reset.type = 'button'; reset.textContent = 'reset view';
  reset.addEventListener('click', resetView);
  cap.appendChild(reset);
  const note = document.createElement('div');
  note.id = 'render-note'; note.className = 'muted small';
  cap.appendChild(note);
  const dl = $('latency');
  for (const [id, label] of [['cl-fps', 'client fps · frame time'], ['cl-age', 'state age (t_state → drawn)'], ['cl-bytes', 'received']]) {
    const dt = document.createElement('dt'); dt.textContent = label; dt.id = `${id}-label`;
    const dd = document.createElement('dd'); dd.id = id; dd.textContent = '–';
    dl.append(dt, dd);
  }
  orbit(R.canvas);
  layout();
}

function layout() {
  if (!R.canvas) return;
  const client = R.mode === 'client' || R.mode === 'compare';
  R.canvas.hidden = !client;
  $('render').hidden = R.mode === 'client';
  R.heat.hidden = R.mode !== 'compare';
  const box = document.querySelector('.current');
  box.style.display = R.mode === 'compare' ? 'grid' : '';
  box.style.gridTemplateColumns = R.mode === 'compare' ? 'repeat(3, 1fr)' : '';
  // The three pictures take the whole width of the views (the map below),
  // as side by side does, so that each is large enough to compare.
  $('views').classList.toggle('compare', R.mode === 'compare');
  for (const c of [R.canvas, R.heat]) { c.style.width = '100%'; c.style.height = 'auto'; }
  $('reset-view').hidden = R.mode !== 'client';
  // The page's own frame rate and state age mean nothing while it draws
  // no face (and two more rows would push the controls past the window).
  for (const id of ['cl-fps', 'cl-age']) $(id).hidden = $(`${id}-label`).hidden = !client;
  const what = { client: 'drawn in this page (WebGL2)', server: 'rendered frame (server)', compare: 'this page · server · ΔE2000' }[R.mode];
  $('render-label').textContent = what;
  $('render-note').textContent = R.reason ? `server frames: ${R.reason}` : R.error;
}

function resetView() { R.view = { yaw: 0, pitch: 0, distance: 0 }; R.dirty = true; }

// Drag orbits, the wheel and a two-finger pinch change the distance: all
// local, no server round trip. Reset = `blush render`'s default camera.
function orbit(cv) {
  const pts = new Map();
  let pinch0 = 0, dist0 = 0;
  const distance = () => R.view.distance || 0.9;
  cv.addEventListener('pointerdown', (e) => { cv.setPointerCapture(e.pointerId); pts.set(e.pointerId, [e.clientX, e.clientY]); });
  cv.addEventListener('pointerup', (e) => { pts.delete(e.pointerId); pinch0 = 0; });
  cv.addEventListener('pointercancel', (e) => { pts.delete(e.pointerId); pinch0 = 0; });
  cv.addEventListener('pointermove', (e) => {
    const p = pts.get(e.pointerId);
    if (!p) return;
    if (pts.size === 1) {
      R.view.yaw = Math.max(-180, Math.min(180, R.view.yaw - (e.clientX - p[0]) * 0.4));
      R.view.pitch = Math.max(-80, Math.min(80, R.view.pitch + (e.clientY - p[1]) * 0.4));
    }
    pts.set(e.pointerId, [e.clientX, e.clientY]);
    if (pts.size === 2) {
      const [a, b] = [...pts.values()];
      const d = Math.hypot(a[0] - b[0], a[1] - b[1]);
      if (!pinch0) { pinch0 = d; dist0 = distance(); } else R.view.distance = Math.max(0.3, Math.min(5, dist0 * pinch0 / d));
    }
    R.dirty = true;
  });
  cv.addEventListener('wheel', (e) => { e.preventDefault(); R.view.distance = Math.max(0.3, Math.min(5, distance() * Math.exp(e.deltaY * 0.001))); R.dirty = true; }, { passive: false });
  cv.addEventListener('dblclick', resetView);
}

// ---- assets and the renderer ----

async function load() {
  const t0 = performance.now();
  const a = await loadAssets(new URL('./', location.href).href, R.token, R.subject, stats);
  stats.assetLoads++;
  R.assets = a;
  R.subjectUrl = a.subjectUrl;
  if (R.gl) {
    // A replaced subject: the same context, every object made again.
    R.gl.assets = a;
    R.gl.init();
  } else {
    R.gl = new GlRenderer(R.canvas, a);
    R.gl.onRestored = () => { stats.contextRestores++; R.dirty = true; };
  }
  R.loadT0 = t0;
  R.dirty = true;
}

function fallback(why) {
  R.error = why;
  R.reason = why;
  const was = R.mode;
  R.mode = 'server';
  layout();
  if (was !== 'server' && R.reopen) R.reopen();
}

// A subject replaced by an upload or a reload has a new subject.bin URL:
// the manifest (small, never cached) is asked again every few seconds.
async function watchSubject() {
  if (R.mode === 'server' || !R.subject || !R.assets || R.loading) return;
  try {
    const r = await fetch(new URL(`assets/manifest.json?subject=${encodeURIComponent(R.subject)}`, location.href),
      { headers: R.token ? { Authorization: `Bearer ${R.token}` } : {}, cache: 'no-store' });
    if (!r.ok) return;
    const m = await r.json();
    if (m.subject && m.subject.url !== R.subjectUrl) { R.loading = load(); await R.loading; }
  } catch (e) {
    fallback(`the new subject's assets were refused: ${e.message}`);
  } finally { R.loading = null; }
}
setInterval(watchSubject, 3000);

// ---- drawing ----

const stateOf = (m) => ({ weights: m.weights, globalScale: m.globalScale,
  curves: m.curves && m.curves.length ? curves61(m.curves) : null });
// The state's curves by name into the 61 of the packet order (wire.js),
// which is also the order of face.bin's ARKit map (its first 52).
function curves61(list) {
  const c = new Float32Array(61), byName = new Map(list);
  CURVES.forEach((n, i) => { c[i] = byName.get(n) || 0; });
  return c;
}

// Server clock → page clock: the smallest (arrival − t_state) seen is the
// offset plus the fastest delivery, so ages measured from it are upper
// bounds that include the network's share.
let offset = Infinity;
const ages = [];
let nFrames = 0, tFps = performance.now(), frameMsSum = 0;

function frame() {
  requestAnimationFrame(frame);
  // Compare: the heat map again whenever the server's frame changed too
  // (it may come after the page drew the same state).
  // A server frame of another size (its stream subscribed again at the
  // canvas's new size) is drawn again at that size first.
  const sf = window.blushViewer ? window.blushViewer.stats.frames.render : 0;
  if (R.mode === 'compare' && R.gl && R.state && ($('render').width !== R.canvas.width || $('render').height !== R.canvas.height)) R.dirty = true;
  if (R.mode === 'compare' && R.gl && stats.draws && !R.dirty && sf !== R.heatFrames) { R.heatFrames = sf; heat(); }
  if (R.mode === 'server' || !R.gl || !R.state || !R.dirty) return;
  if (R.mode === 'compare') { R.canvas.width = $('render').width; R.canvas.height = $('render').height; }
  const view = R.mode === 'compare' ? {} : { ...R.view };
  if (R.state.curves) view.headYpr = [R.state.curves[52], R.state.curves[53], R.state.curves[54]];
  if (!R.gl.draw(R.state, view)) return;
  R.dirty = false;
  stats.draws++;
  stats.drawnSeq = R.stateSeq;
  stats.drawnWeights = Object.fromEntries(R.state.weights || []);
  nFrames++;
  frameMsSum += R.gl.stats.frameMs;
  const now = performance.now();
  if (stats.firstPaintMs === null) stats.firstPaintMs = now; // since navigation start (performance.now's origin)
  if (R.stateArrival !== undefined) {
    // The page's own share: from the state's handling here to its draw.
    stats.drawLagMs = now - R.stateArrival;
    const age = now - (R.stateT + offset);
    stats.stateAgeMs = age;
    ages.push(age);
    if (ages.length > 600) ages.shift();
    const s = [...ages].sort((a, b) => a - b);
    stats.stateAgeP99Ms = s[Math.min(s.length - 1, Math.floor(0.99 * s.length))];
  }
  if (R.mode === 'compare') heat();
}
requestAnimationFrame(frame);

setInterval(() => {
  const now = performance.now(), dt = (now - tFps) / 1000;
  stats.fps = nFrames / dt;
  stats.frameMs = nFrames ? frameMsSum / nFrames : stats.frameMs;
  stats.bytesPerSec = bytes / dt;
  nFrames = 0; frameMsSum = 0; bytes = 0; tFps = now;
  if (!R.canvas) return;
  $('cl-fps').textContent = R.mode === 'server' ? '–' : `${stats.fps.toFixed(1)} · ${stats.frameMs.toFixed(1)} ms`;
  $('cl-age').textContent = R.mode === 'server' || !ages.length ? '–' : `${stats.stateAgeMs.toFixed(1)} ms (p99 ${stats.stateAgeP99Ms.toFixed(1)})`;
  $('cl-bytes').textContent = `${(stats.bytesPerSec / 1024).toFixed(1)} KiB/s`;
}, 1000);

// The server's frame and this page's, pixel by pixel.
function heat() {
  const sv = $('render'), w = sv.width, h = sv.height;
  if (!w || w !== R.canvas.width || h !== R.canvas.height) return;
  const c2 = document.createElement('canvas'); c2.width = w; c2.height = h;
  const x = c2.getContext('2d');
  x.drawImage(R.canvas, 0, 0);
  const a = x.getImageData(0, 0, w, h).data, b = sv.getContext('2d').getImageData(0, 0, w, h).data;
  const hc = R.heat.getContext('2d');
  R.heat.width = w; R.heat.height = h;
  const out = hc.createImageData(w, h);
  const bg = R.assets.face.meta.background.map((v) => Math.round(v * 255));
  let n = 0, sum = 0;
  const all = [];
  for (let i = 0; i < w * h * 4; i += 4) {
    const isBg = (p) => Math.abs(p[i] - bg[0]) <= 1 && Math.abs(p[i + 1] - bg[1]) <= 1 && Math.abs(p[i + 2] - bg[2]) <= 1;
    out.data[i + 3] = 255;
    if (isBg(a) && isBg(b)) continue;
    const d = de2000(lab(a[i], a[i + 1], a[i + 2]), lab(b[i], b[i + 1], b[i + 2]));
    n++; sum += d; all.push(d);
    const t = Math.min(1, d / 5);
    out.data[i] = 255 * Math.min(1, 2 * t); out.data[i + 1] = 255 * Math.max(0, 2 * t - 1); out.data[i + 2] = 64 * (1 - t);
  }
  hc.putImageData(out, 0, 0);
  all.sort((p, q) => p - q);
  // The states compared: the page's drawn one and the server frame's.
  const serverSeq = window.blushViewer ? window.blushViewer.stats.lastSeq.render : -1;
  stats.compare = n ? { pixels: n, mean: sum / n, p50: all[Math.floor(0.5 * n)], p95: all[Math.floor(0.95 * n)], pageSeq: stats.drawnSeq, serverSeq } : null;
  if (stats.compare) $('render-note').textContent = `ΔE2000 over ${n} face pixels: mean ${stats.compare.mean.toFixed(2)}, p95 ${stats.compare.p95.toFixed(2)} (the JPEG's own loss included)`;
}

// ---- hooks for app.js ----

let bytes = 0;
export function init({ reopen }) { R.reopen = reopen; }
// Whether app.js should subscribe to rendered frames.
export function serverFrames() { return R.mode !== 'client'; }
export function mode() { return R.mode; }
// A subject was opened: in client or compare mode, load its assets.
export function opened(token, subject) {
  parts();
  R.token = token;
  const same = subject === R.subject && R.assets;
  R.subject = subject;
  if (noGl) { R.mode = 'server'; layout(); return; }
  if (R.mode === 'server' && R.reason) { layout(); return; } // fell back already
  R.mode = R.want;
  layout();
  if (same) return;
  // Not awaited: the streams open meanwhile; the face appears when its
  // assets are in (or the page falls back to server frames).
  R.loading = load().catch((e) => fallback(`the render assets were refused (${e.message})`)).finally(() => { R.loading = null; });
}
// Every STATE message (content 4).
export function state(m) {
  const now = performance.now(), tms = Number(m.tState) / 1e6;
  offset = Math.min(offset, now - tms);
  R.state = stateOf(m);
  R.stateT = tms;
  R.stateSeq = m.stateSeq;
  R.stateArrival = now;
  R.dirty = true;
}
export function received(n) { bytes += n; }
