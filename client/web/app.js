// The Blush viewer: connects to the blushd that served this page over its
// WebSocket endpoint (/ws), speaks the v1 protocol (wire.js), shows the
// rendered frame beside the hemoglobin map, and lets an operator move the
// bases. docs/WEB.md describes it; tests/web/viewer.test.mjs drives it.
import * as W from './wire.js';

const $ = (id) => document.getElementById(id);
// Frames are asked for at the subject's size, but no side above this: a
// preview on a laptop, not the master.
const MAX_SIDE = 512;
const MAX_FPS = 30;
// Hemoglobin is shown from 0 to this fraction (the range of `blush synth`'s
// previews), fixed so that a change of state shows as a change of colour.
const HEMO_RANGE = 0.25;
const PING_MS = 2000;
const BACKOFF_MS = [500, 1000, 2000, 4000, 8000];

class ServerError extends Error {
  constructor(m) {
    super(m.message);
    this.code = m.code;
    this.codeName = m.codeName;
  }
}

const S = {
  ws: null, want: false, fatal: false, retries: 0, timer: 0, pingTimer: 0,
  token: '', role: 0, serverName: '', welcome: null, nextId: 1, pending: new Map(), stateIds: new Set(),
  subjects: [], subject: '', instance: 'stage',
  handle: 0, bases: [], weights: {}, scale: 1, seq: 0, stateSent: false, stateQueued: false,
  streams: new Map(), sentAt: new Map(),
  stats: { frames: { render: 0, hemo: 0 }, lastSeq: { render: -1, hemo: -1 }, connects: 0, errors: [] },
  renderLabel: '',
  // 1.1: what the rig applies (STATE), and a take being recorded.
  applied: {}, curves: [], lastState: null, stateStream: 0, recording: null,
};
// For tests and the console: the state, never the token.
window.blushViewer = { get role() { return S.role; }, get handle() { return S.handle; }, get seq() { return S.seq; },
  stats: S.stats, get connected() { return !!S.welcome; },
  get lastState() { return S.lastState; }, get recording() { return !!S.recording; },
  // The take recorded so far (or the last one), as the CSV the record button saves.
  takeCsv() { return takeCsv(S.recording || S.lastTake); },
  // Drops the socket as a network fault would (the page then reconnects).
  dropConnection() { if (S.ws) S.ws.close(4000, 'dropped'); } };

// ------------------------------------------------------------------
// Messages

function friendly(e) {
  if (!(e instanceof ServerError)) return e.message || String(e);
  switch (e.code) {
    case W.CODE.AUTH: return `Wrong token: the server does not know this token (${e.message}).`;
    case W.CODE.VERSION: return `This server speaks another protocol version (${e.message}).`;
    case W.CODE.FORBIDDEN: return `Not allowed for your role: ${e.message}.`;
    case W.CODE.NOT_FOUND: return `Not found: ${e.message}.`;
    case W.CODE.LIMIT: return `Over a server limit: ${e.message}.`;
    case W.CODE.INVALID_VALUE: return `Invalid value: ${e.message}.`;
    case W.CODE.UNSUPPORTED: return `Not supported by this server: ${e.message}.`;
    case W.CODE.BUSY: return `The server is busy: ${e.message}.`;
    default: return `Server error ${e.codeName}: ${e.message}.`;
  }
}

function showError(text) {
  const el = $('error');
  el.textContent = text;
  el.hidden = false;
  S.stats.errors.push(text);
}
function hideError() { $('error').hidden = true; }
function setStatus(text, ok = false) {
  const el = $('status');
  el.textContent = text;
  el.classList.toggle('ok', ok);
}

function send(bytes) {
  if (S.ws && S.ws.readyState === WebSocket.OPEN) S.ws.send(bytes);
}

// A request whose reply (or ERROR) echoes its id; replies come in order.
function request(make) {
  const id = S.nextId++;
  return new Promise((resolve, reject) => {
    if (!S.ws || S.ws.readyState !== WebSocket.OPEN) { reject(new Error('not connected')); return; }
    S.pending.set(id, { resolve, reject });
    send(make(id));
  });
}

function onMessage(ev) {
  let m;
  try {
    m = W.decode(ev.data);
  } catch (e) {
    showError(`Bad message from the server: ${e.message}`);
    return;
  }
  if (m.type === W.T.FRAME) { onFrame(m); return; }
  if (m.type === W.T.STATE) { onState(m); return; }
  const p = S.pending.get(m.id);
  if (p) S.pending.delete(m.id);
  if (m.type === W.T.ERROR) {
    const e = new ServerError(m);
    if (m.code === W.CODE.AUTH || m.code === W.CODE.VERSION) S.fatal = true;
    if (p) p.reject(e);
    else if (S.stateIds.delete(m.id)) showError(`The state was refused. ${friendly(e)}`);
    else showError(friendly(e));
    return;
  }
  if (p) p.resolve(m);
}

// ------------------------------------------------------------------
// Connection

function connect() {
  clearTimeout(S.timer);
  S.token = $('token').value;
  if (!S.token) { showError('Enter a token first.'); return; }
  try { sessionStorage.setItem('blush.token', S.token); } catch { /* private mode */ }
  S.want = true;
  S.fatal = false;
  if (S.ws) return;
  setStatus('connecting…');
  const url = `${location.protocol === 'https:' ? 'wss:' : 'ws:'}//${location.host}/ws`;
  const ws = new WebSocket(url);
  ws.binaryType = 'arraybuffer';
  S.ws = ws;
  ws.onopen = () => session(ws).catch((e) => {
    if (ws !== S.ws) return;
    showError(friendly(e));
    if (!S.welcome) ws.close();
  });
  ws.onmessage = onMessage;
  ws.onclose = (ev) => onClose(ws, ev);
  $('connect').disabled = true;
  $('disconnect').disabled = false;
}

async function session(ws) {
  const welcome = await request((id) => W.hello(id, S.token, 'web-viewer', 1));
  S.welcome = welcome;
  S.role = welcome.role;
  S.serverName = welcome.serverName;
  S.retries = 0;
  S.stats.connects++;
  hideError();
  setStatus(`connected as ${W.ROLE_NAME[S.role] || 'role ' + S.role} to ${S.serverName}`, true);
  $('server-name').textContent = `${S.serverName} (protocol ${welcome.major}.${welcome.minor})`;
  startPing();
  const list = await request((id) => W.list(id));
  S.subjects = list.subjects;
  fillPicker();
  if (!S.subjects.length) { showError('The server has no subjects.'); return; }
  const restoring = !!S.subject && S.subjects.some((s) => s.name === S.subject);
  if (!restoring) S.subject = S.subjects[0].name;
  $('subject').value = S.subject;
  await openSubject(restoring);
}

function onClose(ws, ev) {
  if (ws !== S.ws) return;
  S.ws = null;
  S.welcome = null;
  S.handle = 0;
  S.streams.clear();
  clearInterval(S.pingTimer);
  for (const p of S.pending.values()) p.reject(new Error('connection closed'));
  S.pending.clear();
  S.stateIds.clear();
  updateControls();
  $('subject').disabled = true;
  $('open').disabled = true;
  const why = ev.code && ev.code !== 1005 ? ` (${ev.code}${ev.reason ? ': ' + ev.reason : ''})` : '';
  if (S.want && !S.fatal) {
    const delay = BACKOFF_MS[Math.min(S.retries, BACKOFF_MS.length - 1)];
    S.retries++;
    setStatus(`connection lost${why}; reconnecting in ${(delay / 1000).toFixed(1)} s`);
    S.timer = setTimeout(connect, delay);
    return;
  }
  setStatus(S.fatal ? `not connected${why}` : 'not connected');
  $('connect').disabled = false;
  $('disconnect').disabled = true;
}

function disconnect() {
  S.want = false;
  clearTimeout(S.timer);
  if (S.ws) {
    send(W.bye(S.nextId++));
    S.ws.close(1000, 'bye');
  } else {
    setStatus('not connected');
    $('connect').disabled = false;
    $('disconnect').disabled = true;
  }
}

function startPing() {
  clearInterval(S.pingTimer);
  const once = () => {
    const t0 = performance.now();
    request((id) => W.ping(id, BigInt(Math.round(t0 * 1000))))
      .then(() => { $('lat-ping').textContent = `${(performance.now() - t0).toFixed(1)} ms`; })
      .catch(() => {});
  };
  once();
  S.pingTimer = setInterval(once, PING_MS);
}

// ------------------------------------------------------------------
// Subject, instance, streams

function fillPicker() {
  const sel = $('subject');
  sel.replaceChildren(...S.subjects.map((s) => {
    const o = document.createElement('option');
    o.value = s.name;
    o.textContent = `${s.name} (${s.width}×${s.height}, ${s.bases.length} bases)`;
    return o;
  }));
  sel.disabled = false;
  $('open').disabled = false;
}

function fit(w, h) {
  const wl = Math.min(MAX_SIDE, S.welcome.maxWidth), hl = Math.min(MAX_SIDE, S.welcome.maxHeight);
  const k = Math.min(1, wl / w, hl / h);
  return [Math.max(1, Math.round(w * k)), Math.max(1, Math.round(h * k))];
}

async function openSubject(restoring) {
  if (S.handle) {
    const old = S.handle;
    S.handle = 0;
    S.streams.clear();
    await request((id) => W.close(id, old)).catch(() => {});
  }
  const o = await request((id) => W.open(id, S.subject, S.instance));
  S.handle = o.handle;
  const sameBases = S.bases.join(',') === o.bases.join(',');
  S.bases = o.bases;
  if (!restoring || !sameBases) { S.weights = {}; S.scale = 1; S.stateSent = false; }
  $('opened').textContent = `${o.subject} / ${S.instance || '(private)'} · handle ${o.handle}`;
  buildSliders();
  const [w, h] = fit(o.width, o.height);
  let render;
  try {
    render = await request((id) => W.subscribe(id, { handle: o.handle, content: W.CONTENT.RENDER,
      encoding: W.ENC.JPEG, width: w, height: h, maxFps: MAX_FPS, quality: 85 }));
    S.renderLabel = 'rendered frame';
  } catch (e) {
    if (!(e instanceof ServerError) || e.code !== W.CODE.UNSUPPORTED) throw e;
    // No renderer on this server: the albedo is the next best colour view.
    render = await request((id) => W.subscribe(id, { handle: o.handle, content: W.CONTENT.ALBEDO,
      encoding: W.ENC.JPEG, width: w, height: h, maxFps: MAX_FPS, quality: 85 }));
    S.renderLabel = `albedo (no rendered frames: ${e.message})`;
  }
  $('render-label').textContent = S.renderLabel;
  S.streams.set(render.stream, { kind: 'render', drawn: 0, queued: 0, seen: new Set() });
  const hemo = await request((id) => W.subscribe(id, { handle: o.handle, content: W.CONTENT.HEMOGLOBIN,
    encoding: W.ENC.F16, width: w, height: h, maxFps: MAX_FPS }));
  S.streams.set(hemo.stream, { kind: 'hemo', drawn: 0, queued: 0, seen: new Set() });
  $('hemo-scale').textContent = `(0 – ${HEMO_RANGE} Chd)`;
  // 1.1: the state stream makes the sliders follow what the rig applies
  // (other operators, timelines, face tracking). A 1.0 server refuses it.
  S.stateStream = 0;
  if (S.welcome.minor >= 1) {
    const sub = await request((id) => W.subscribe(id, { handle: o.handle, content: W.CONTENT.STATE, encoding: 0,
      maxFps: MAX_FPS })).catch(() => null);
    if (sub) S.stateStream = sub.stream;
  }
  // After a reconnect, what this operator had set is set again; a viewer
  // only watches whatever the instance shows.
  if (restoring && S.stateSent && canOperate()) sendState();
}

// ------------------------------------------------------------------
// Sliders and state

const canOperate = () => S.role >= 2;

function sliderRow(id, label, min, max, step, value, onInput) {
  const row = document.createElement('div');
  row.className = 'slider';
  const l = document.createElement('label');
  l.htmlFor = id;
  l.textContent = label;
  const input = document.createElement('input');
  Object.assign(input, { type: 'range', id, min, max, step, value });
  const out = document.createElement('output');
  out.htmlFor = id;
  out.textContent = Number(value).toFixed(2);
  input.addEventListener('input', () => {
    out.textContent = Number(input.value).toFixed(2);
    onInput(Number(input.value));
  });
  row.append(l, input, out);
  return row;
}

function buildSliders() {
  const box = $('sliders');
  const rows = S.bases.map((b) => sliderRow(`w-${b}`, b, 0, 1, 0.01, S.weights[b] || 0, (v) => {
    S.weights[b] = v;
    queueState();
  }));
  rows.push(sliderRow('w-global-scale', 'global scale', 0, 4, 0.01, S.scale, (v) => {
    S.scale = v;
    queueState();
  }));
  box.replaceChildren(...rows);
  updateControls();
}

function updateControls() {
  const on = !!S.handle && canOperate();
  for (const el of $('sliders').querySelectorAll('input')) el.disabled = !on;
  $('viewer-note').hidden = !(S.welcome && !canOperate());
}

// Coalesces slider moves to one SET_STATE per animation frame.
function queueState() {
  if (S.stateQueued) return;
  S.stateQueued = true;
  requestAnimationFrame(() => {
    S.stateQueued = false;
    sendState();
  });
}

function sendState() {
  if (!S.handle || !canOperate()) return;
  const seq = ++S.seq;
  const id = S.nextId++;
  S.stateIds.add(id);
  if (S.stateIds.size > 256) S.stateIds.delete(S.stateIds.values().next().value);
  S.sentAt.set(seq, performance.now());
  if (S.sentAt.size > 256) S.sentAt.delete(S.sentAt.keys().next().value);
  S.stateSent = true;
  send(W.setState(id, S.handle, seq, S.scale, S.bases.map((b) => [b, S.weights[b] || 0])));
}

// ------------------------------------------------------------------
// The state stream (protocol 1.1)

// A slider follows the applied weight unless the user holds it: the value
// under the pointer or the keyboard is the user's until they let go.
const held = (el) => el === document.activeElement && S.dragging;
let dragTimer = 0;
document.addEventListener('input', () => { S.dragging = true; clearTimeout(dragTimer); dragTimer = setTimeout(() => { S.dragging = false; }, 400); });

function onState(m) {
  if (m.stream !== S.stateStream) return;
  S.lastState = { seq: m.stateSeq, globalScale: m.globalScale, weights: Object.fromEntries(m.weights),
    curves: Object.fromEntries(m.curves) };
  S.applied = S.lastState.weights;
  S.curves = m.curves;
  for (const [b, v] of m.weights) {
    const el = $(`w-${b}`);
    if (!el || held(el)) continue;
    el.value = String(v);
    const out = el.parentElement.querySelector('output');
    if (out) out.textContent = v.toFixed(2);
  }
  const g = $('w-global-scale');
  if (g && !held(g)) {
    g.value = String(m.globalScale);
    g.parentElement.querySelector('output').textContent = m.globalScale.toFixed(2);
  }
  // Without curves, what is applied is what operators set: adopt it, so
  // this page's next move starts from the shared state, not a stale one.
  // With curves, part of it is derived from the face and is not ours.
  if (!m.curves.length && !S.dragging) {
    for (const [b, v] of m.weights) S.weights[b] = v;
    S.scale = m.globalScale;
  }
  drawWeights(m.weights);
  drawCurves(m.curves);
  if (S.recording) recordRow(m);
}

// The applied weights as bars (operator + face tracking, after the model's
// normalisation): the derived emotions move here as the actor's face does.
function drawWeights(weights) {
  const box = $('applied');
  if (box.children.length !== weights.length) {
    box.replaceChildren(...weights.map(([b]) => {
      const row = document.createElement('div');
      row.className = 'bar';
      row.innerHTML = `<span></span><i><b></b></i><output></output>`;
      row.firstChild.textContent = b;
      row.dataset.basis = b;
      return row;
    }));
  }
  weights.forEach(([b, v], i) => {
    const row = box.children[i];
    row.querySelector('b').style.width = `${Math.round(Math.max(0, Math.min(1, v)) * 100)}%`;
    row.querySelector('output').textContent = v.toFixed(2);
  });
}

// 61 curves in one canvas: 52 coefficients as bars up from the baseline,
// the 9 rotations (radians) as bars either way from the middle.
function drawCurves(curves) {
  const cv = $('curves');
  const ctx = cv.getContext('2d');
  const w = cv.width, h = cv.height;
  ctx.fillStyle = '#111214';
  ctx.fillRect(0, 0, w, h);
  $('curves-note').textContent = curves.length ? '' : 'no face tracking on this rig';
  if (!curves.length) return;
  const bw = w / curves.length;
  curves.forEach(([name, v], i) => {
    const rot = i >= 52;
    ctx.fillStyle = rot ? '#7aa6e0' : '#e0766a';
    if (rot) {
      const y = (v / Math.PI) * (h / 2);
      ctx.fillRect(i * bw + 1, h / 2 - Math.max(0, y), bw - 2, Math.abs(y));
    } else {
      const y = Math.max(0, Math.min(1, v)) * (h - 2);
      ctx.fillRect(i * bw + 1, h - y, bw - 2, y);
    }
  });
  ctx.fillStyle = '#44474d';
  ctx.fillRect(52 * bw, 0, 1, h);
}

// ------------------------------------------------------------------
// Recording a take: Live Link Face's CSV (Timecode, BlendShapeCount, the
// curves capitalised) so `blush-client play` replays it, plus state_*
// columns with the weights applied (kept for reference, not replayed).

function timecode(ms) {
  const fps = 60, t = ms / 1000;
  const hh = Math.floor(t / 3600), mm = Math.floor(t / 60) % 60, ss = Math.floor(t) % 60;
  const ff = (t - Math.floor(t)) * fps;
  const p2 = (x) => String(x).padStart(2, '0');
  return `${p2(hh)}:${p2(mm)}:${p2(ss)}:${ff.toFixed(3).padStart(6, '0')}`;
}

function recordRow(m) {
  const r = S.recording;
  if (r.rows.length >= 216000) { toggleRecord(); return; } // an hour at 60 Hz
  const curves = Object.fromEntries(m.curves);
  r.rows.push([timecode(performance.now() - r.t0), W.CURVES.length, ...W.CURVES.map((c) => curves[c] ?? 0),
    ...r.bases.map((b) => Object.fromEntries(m.weights)[b] ?? 0), m.globalScale]);
}

function takeCsv(r) {
  if (!r) return '';
  const cap = (s) => s[0].toUpperCase() + s.slice(1);
  const head = ['Timecode', 'BlendShapeCount', ...W.CURVES.map(cap), ...r.bases.map((b) => `state_${b}`), 'state_global_scale'];
  return [head.join(','), ...r.rows.map((row) => row.map((v) => (typeof v === 'number' ? +v.toFixed(6) : v)).join(','))].join('\n') + '\n';
}

function toggleRecord() {
  const btn = $('record');
  if (!S.recording) {
    S.recording = { t0: performance.now(), bases: [...S.bases], rows: [] };
    if (S.lastState) recordRow({ curves: Object.entries(S.lastState.curves), weights: Object.entries(S.lastState.weights),
      globalScale: S.lastState.globalScale });
    btn.textContent = '■ Stop and save take';
    btn.classList.add('on');
    return;
  }
  S.lastTake = S.recording;
  S.recording = null;
  btn.textContent = '● Record take';
  btn.classList.remove('on');
  const url = URL.createObjectURL(new Blob([takeCsv(S.lastTake)], { type: 'text/csv' }));
  const a = document.createElement('a');
  a.href = url;
  a.download = `take-${S.subject}-${new Date().toISOString().replace(/[:.]/g, '-')}.csv`;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
  $('record-note').textContent = `${S.lastTake.rows.length} states saved; replay with blush-client play FILE.csv ${S.subject}/${S.instance || 'INSTANCE'}`;
}

// ------------------------------------------------------------------
// Frames

// A colour map from black through purple and red to pale yellow (a
// magma-like ramp), so more blood reads as warmer and brighter.
const CMAP = (() => {
  const stops = [[0, 0, 4], [59, 15, 112], [140, 41, 129], [222, 73, 104], [254, 159, 109], [252, 253, 191]];
  const lut = new Uint8Array(256 * 3);
  for (let i = 0; i < 256; i++) {
    const x = (i / 255) * (stops.length - 1), k = Math.min(stops.length - 2, Math.floor(x)), f = x - k;
    for (let c = 0; c < 3; c++) lut[3 * i + c] = Math.round(stops[k][c] * (1 - f) + stops[k + 1][c] * f);
  }
  return lut;
})();
const level = (v) => (v > 0 ? Math.min(255, Math.round((v / HEMO_RANGE) * 255)) : 0);
// Every half-float bit pattern to its colour index, once.
const HALF_LEVEL = (() => {
  const t = new Uint8Array(65536);
  for (let h = 0; h < 65536; h++) t[h] = level(W.f16(h));
  return t;
})();

function drawHemo(st, m) {
  const n = m.width * m.height, size = W.ENC.F16 === m.encoding ? 2 : m.encoding === W.ENC.F32 ? 4 : 0;
  if (!size || m.data.length !== n * size) { showError(`A hemoglobin frame of ${m.data.length} bytes does not match ${m.width}×${m.height}`); return false; }
  const cv = $('hemo');
  if (cv.width !== m.width || cv.height !== m.height) { cv.width = m.width; cv.height = m.height; }
  const ctx = cv.getContext('2d');
  const img = ctx.createImageData(m.width, m.height);
  const px = img.data, dv = new DataView(m.data.buffer, m.data.byteOffset, m.data.byteLength);
  for (let i = 0; i < n; i++) {
    const k = size === 2 ? HALF_LEVEL[dv.getUint16(2 * i, true)] : level(dv.getFloat32(4 * i, true));
    px[4 * i] = CMAP[3 * k];
    px[4 * i + 1] = CMAP[3 * k + 1];
    px[4 * i + 2] = CMAP[3 * k + 2];
    px[4 * i + 3] = 255;
  }
  ctx.putImageData(img, 0, 0);
  return true;
}

async function drawJpeg(st, m) {
  const my = ++st.queued;
  const bmp = await createImageBitmap(new Blob([m.data], { type: 'image/jpeg' }));
  // Decodes finish out of order; an older frame never covers a newer one.
  if (my < st.drawn) { bmp.close(); return false; }
  st.drawn = my;
  const cv = $('render');
  if (cv.width !== bmp.width || cv.height !== bmp.height) { cv.width = bmp.width; cv.height = bmp.height; }
  cv.getContext('2d').drawImage(bmp, 0, 0);
  bmp.close();
  return true;
}

let fpsCount = 0, fpsT0 = performance.now();

async function onFrame(m) {
  const st = S.streams.get(m.stream);
  if (!st) return;
  const ok = st.kind === 'hemo' ? drawHemo(st, m) : await drawJpeg(st, m).catch((e) => { showError(`Cannot decode a frame: ${e.message}`); return false; });
  if (!ok) return;
  S.stats.frames[st.kind]++;
  S.stats.lastSeq[st.kind] = m.stateSeq;
  $('lat-server').textContent = `${(Number(m.tReady - m.tState) / 1e6).toFixed(1)} ms`;
  const t = S.sentAt.get(m.stateSeq);
  if (t !== undefined && !st.seen.has(m.stateSeq)) {
    st.seen.add(m.stateSeq);
    if (st.seen.size > 256) st.seen.delete(st.seen.values().next().value);
    st.e2e = performance.now() - t;
    const parts = [...S.streams.values()].filter((s) => s.e2e !== undefined)
      .map((s) => `${s.e2e.toFixed(0)} ms ${s.kind === 'hemo' ? 'map' : 'frame'}`);
    $('lat-e2e').textContent = parts.join(' · ');
  }
  fpsCount++;
  const now = performance.now();
  if (now - fpsT0 >= 1000) {
    $('lat-fps').textContent = `${((fpsCount * 1000) / (now - fpsT0)).toFixed(1)}`;
    fpsCount = 0;
    fpsT0 = now;
  }
}

// ------------------------------------------------------------------
// Page

$('connect-form').addEventListener('submit', (e) => { e.preventDefault(); connect(); });
$('disconnect').addEventListener('click', disconnect);
$('record').addEventListener('click', toggleRecord);
$('subject').addEventListener('change', () => { S.subject = $('subject').value; });
$('open').addEventListener('click', () => {
  const inst = $('instance').value.trim();
  if (!/^[A-Za-z0-9_.-]{0,63}$/.test(inst)) { showError('An instance name is up to 63 of A-Z a-z 0-9 _ . - (empty: private).'); return; }
  S.instance = inst;
  S.subject = $('subject').value;
  hideError();
  openSubject(false).catch((e) => showError(friendly(e)));
});
window.addEventListener('beforeunload', () => { if (S.ws) send(W.bye(S.nextId++)); });
try {
  const saved = sessionStorage.getItem('blush.token');
  if (saved) { $('token').value = saved; connect(); }
} catch { /* no storage */ }
