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
};
// For tests and the console: the state, never the token.
window.blushViewer = { get role() { return S.role; }, get handle() { return S.handle; }, get seq() { return S.seq; },
  stats: S.stats, get connected() { return !!S.welcome; },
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
  const welcome = await request((id) => W.hello(id, S.token, 'web-viewer'));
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
