// The Blush viewer: connects to the blushd that served this page over its
// WebSocket endpoint (/ws), speaks the v1 protocol (wire.js), shows the
// rendered frame beside the hemoglobin map, and lets an operator move the
// bases. docs/WEB.md describes it; tests/web/viewer.test.mjs drives it.
import * as W from './wire.js';
import * as C from './colour.js';
import * as CR from './client_render.js';

const $ = (id) => document.getElementById(id);
// Rendered frames are a camera's picture, not the subject's maps: they are
// asked for at the size the canvas shows them in device pixels (CSS pixels
// × devicePixelRatio), capped only by the server's max_width/max_height,
// so a 256² subject is not upscaled (and blurred) in the browser. The
// hemoglobin map is data: it comes at the subject's size, but no larger
// than it is shown, and never above 1024 (a preview, not the master).
const MAX_SIDE = 1024;
const dpr = () => window.devicePixelRatio || 1;
const shownSide = () => Math.max(256, Math.ceil(($('render').clientWidth || 512) * dpr()));
// A size change of the canvas (window, compare mode) past this fraction
// asks for frames at the new size.
const RESIZE_STEP = 0.15;
const MAX_FPS = 30;
// Hemoglobin is shown in the one documented mapping (colour.js, the twin of
// rig_hemoglobin_colour), over a fixed range so that a change of state
// shows as a change of colour, with a colour bar beside the map.
// The neutral face for the comparison view changes only with the subject.
const NEUTRAL_FPS = 5;
// The paper's states (figure 1 and its global scales: anger at 127 %,
// fear at 81 %), as render/src/expressions.c face_figure1_states has them.
const PRESETS = [
  { name: 'neutral', weights: {}, scale: 1 },
  { name: 'sad smile', weights: { sadness: 0.5, happiness: 0.5 }, scale: 1 },
  { name: 'anger ×1.27', weights: { anger: 1 }, scale: 1.27 },
  { name: 'fear ×0.81', weights: { fear: 1 }, scale: 0.81 },
  { name: 'disgust', weights: { disgust: 1 }, scale: 1 },
];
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
  // Outage: when the connection was lost (Date), null while connected.
  downSince: null,
  // Comparison with the neutral face: 'none', 'side' or 'split'.
  compare: 'none', neutralHandle: 0,
  // 1.1: what the rig applies (STATE), and a take being recorded.
  applied: {}, curves: [], lastState: null, stateStream: 0, recording: null,
};
// For tests and the console: the state, never the token.
window.blushViewer = { get role() { return S.role; }, get handle() { return S.handle; }, get seq() { return S.seq; },
  stats: S.stats, get connected() { return !!S.welcome; },
  get downSince() { return S.downSince ? S.downSince.toISOString() : null; },
  get subject() { return S.subject; }, get instance() { return S.instance; },
  get scale() { return S.scale; }, get weights() { return { ...S.weights }; },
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

// The banner floats over the page (style.css): it never moves the views,
// so a message cannot push the page into scrolling. A click dismisses it.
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
  CR.received(ev.data.byteLength || 0);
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
  markUp();
  hideError();
  setStatus(`connected as ${W.ROLE_NAME[S.role] || 'role ' + S.role} to ${S.serverName}`, true);
  $('server-name').textContent = `${S.serverName} (protocol ${welcome.major}.${welcome.minor})`;
  startPing();
  const list = await request((id) => W.list(id));
  S.subjects = list.subjects;
  fillPicker();
  if (!S.subjects.length) { showError('The server has no subjects.'); return; }
  const known = S.subjects.some((s) => s.name === S.subject);
  // A subject named by the page's URL (?subject=) opens fresh; after a
  // reconnect the same subject is restored with this page's state.
  const restoring = known && S.stats.connects > 1;
  if (S.subject && !known) showError(`The subject "${S.subject}" (from the address) is not on this server; showing "${S.subjects[0].name}".`);
  if (!known) S.subject = S.subjects[0].name;
  $('subject').value = S.subject;
  await openSubject(restoring);
}

// An outage: the last frames stay, dimmed, under "disconnected since", and
// the latency and fps readouts stop (they would describe a dead stream).
function markDown() {
  if (!S.downSince) S.downSince = new Date();
  const t = S.downSince.toTimeString().slice(0, 8);
  $('outage').textContent = `disconnected since ${t}`;
  $('outage').hidden = false;
  document.body.classList.add('down');
  for (const id of ['lat-server', 'lat-e2e', 'lat-ping', 'lat-fps']) $(id).textContent = '–';
  for (const st of S.streams.values()) st.fps = undefined;
}
function markUp() {
  S.downSince = null;
  $('outage').hidden = true;
  document.body.classList.remove('down');
}

function onClose(ws, ev) {
  if (ws !== S.ws) return;
  S.ws = null;
  S.welcome = null;
  S.handle = 0;
  S.neutralHandle = 0;
  if (S.stats.connects > 0) markDown();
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

// A server that stops answering without closing the socket (frozen, a
// dead link, a half-open TCP connection) counts as an outage once no PONG
// came for this long: three pings.
const PONG_TIMEOUT_MS = 3 * PING_MS;

function startPing() {
  clearInterval(S.pingTimer);
  S.lastPong = performance.now();
  const once = () => {
    const t0 = performance.now();
    if (t0 - S.lastPong > PONG_TIMEOUT_MS && S.ws) {
      // Give up on this socket now rather than wait for TCP: the page
      // shows the outage and reconnects as after a close.
      const ws = S.ws;
      ws.onmessage = null;
      ws.onclose = null;
      onClose(ws, { code: 4001, reason: `no answer for ${(PONG_TIMEOUT_MS / 1000).toFixed(0)} s` });
      try { ws.close(4001, 'no answer'); } catch { /* already closing */ }
      return;
    }
    request((id) => W.ping(id, BigInt(Math.round(t0 * 1000))))
      .then(() => {
        S.lastPong = performance.now();
        if (!S.downSince) $('lat-ping').textContent = `${(performance.now() - t0).toFixed(1)} ms`;
      })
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
  const side = Math.min(MAX_SIDE, shownSide());
  const wl = Math.min(side, S.welcome.maxWidth), hl = Math.min(side, S.welcome.maxHeight);
  const k = Math.min(1, wl / w, hl / h);
  return [Math.max(1, Math.round(w * k)), Math.max(1, Math.round(h * k))];
}
// A rendered (or albedo) frame's size for the canvas id: square, as the
// canvas is, at its device-pixel size within the server's limits.
function frameSize(id) {
  const css = $(id).clientWidth || $('render').clientWidth || 512;
  const side = Math.max(64, Math.round(css * dpr()));
  return [Math.min(side, S.welcome.maxWidth), Math.min(side, S.welcome.maxHeight)];
}

async function openSubject(restoring) {
  if (S.handle) {
    const old = S.handle, oldN = S.neutralHandle;
    S.handle = 0;
    S.neutralHandle = 0;
    S.streams.clear();
    await request((id) => W.close(id, old)).catch(() => {});
    if (oldN) await request((id) => W.close(id, oldN)).catch(() => {});
  }
  const o = await request((id) => W.open(id, S.subject, S.instance));
  S.handle = o.handle;
  const sameBases = S.bases.join(',') === o.bases.join(',');
  S.bases = o.bases;
  if (!restoring || !sameBases) { S.weights = {}; S.scale = 1; S.stateSent = false; }
  $('opened').textContent = `${o.subject} / ${S.instance || '(private)'} · handle ${o.handle}`;
  buildSliders();
  const [w, h] = fit(o.width, o.height);
  const [rw, rh] = frameSize('render');
  // ?render=client draws the face in the page (client_render.js) from
  // the state stream: no rendered frames are asked for then.
  CR.opened(S.token, S.subject);
  let render = null, params;
  if (CR.serverFrames()) try {
    // Compare mode: quality 97, which blushd encodes without chroma
    // subsampling (4:4:4 from 95 up), so the heat map shows the renderers'
    // difference rather than the JPEG's smear of the background into the
    // silhouette.
    params = { handle: o.handle, content: W.CONTENT.RENDER, encoding: W.ENC.JPEG, width: rw, height: rh,
      maxFps: MAX_FPS, quality: CR.mode() === 'compare' ? 97 : 85 };
    render = await request((id) => W.subscribe(id, params));
    S.renderLabel = 'rendered frame';
  } catch (e) {
    if (!(e instanceof ServerError) || e.code !== W.CODE.UNSUPPORTED) throw e;
    // No renderer on this server: the albedo is the next best colour view
    // (a map: at the subject's size, as the hemoglobin).
    params = { handle: o.handle, content: W.CONTENT.ALBEDO, encoding: W.ENC.JPEG, width: w, height: h,
      maxFps: MAX_FPS, quality: 85 };
    render = await request((id) => W.subscribe(id, params));
    S.renderLabel = `albedo (no rendered frames: ${e.message})`;
  }
  if (render) {
    if (CR.mode() === 'server') $('render-label').textContent = S.renderLabel; // compare: its own label
    S.streams.set(render.stream, newStream('render', 'render', params));
  }
  const hemo = await request((id) => W.subscribe(id, { handle: o.handle, content: W.CONTENT.HEMOGLOBIN,
    encoding: W.ENC.F16, width: w, height: h, maxFps: MAX_FPS }));
  S.streams.set(hemo.stream, newStream('hemo', 'hemo'));
  $('hemo-scale').textContent = `(Chd ${C.HEMO_LO} – ${C.HEMO_HI})`;
  if (S.compare !== 'none') await openNeutral().catch((e) => showError(`No neutral view: ${friendly(e)}`));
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

const newStream = (kind, canvas, params = null) => ({ kind, canvas, params, drawn: 0, queued: 0, seen: new Set(), n: 0,
  t0: performance.now() });

// The canvas of a rendered stream changed size (window, compare mode, a
// phone turned): its frames are asked for again at the new size, once the
// change has settled and only past RESIZE_STEP (a few pixels are not worth
// a new subscription). Albedo streams are maps and keep their size.
let resizeTimer = 0;
function onCanvasResize() {
  clearTimeout(resizeTimer);
  resizeTimer = setTimeout(() => { resubscribeRendered().catch((e) => showError(friendly(e))); }, 250);
}
async function resubscribeRendered() {
  if (!S.welcome) return;
  for (const [sid, st] of [...S.streams]) {
    const p = st.params;
    if (!p || p.content !== W.CONTENT.RENDER || !$(st.canvas).clientWidth) continue;
    const [w, h] = frameSize(st.canvas);
    if (Math.abs(w - p.width) / p.width < RESIZE_STEP) continue;
    const np = { ...p, width: w, height: h };
    const sub = await request((id) => W.subscribe(id, np));
    // The new stream first, then the old one goes: no gap without frames.
    S.streams.set(sub.stream, newStream(st.kind, st.canvas, np));
    S.streams.delete(sid);
    await request((id) => W.unsubscribe(id, sid)).catch(() => {});
  }
}
if (window.ResizeObserver) {
  const ro = new ResizeObserver(onCanvasResize);
  ro.observe($('render'));
  ro.observe($('neutral'));
}

// The comparison view: a private rig of the same subject, left at the
// neutral state, whose frame is shown beside (or split with) the current one.
async function openNeutral() {
  if (!S.handle || S.neutralHandle) return;
  const o = await request((id) => W.open(id, S.subject, ''));
  S.neutralHandle = o.handle;
  const content = S.renderLabel === 'rendered frame' ? W.CONTENT.RENDER : W.CONTENT.ALBEDO;
  const [w, h] = content === W.CONTENT.RENDER ? frameSize('neutral') : fit(o.width, o.height);
  const params = { handle: o.handle, content, encoding: W.ENC.JPEG, width: w, height: h, maxFps: NEUTRAL_FPS, quality: 85 };
  const sub = await request((id) => W.subscribe(id, params));
  S.streams.set(sub.stream, newStream('neutral', 'neutral', params));
}
async function closeNeutral() {
  const h = S.neutralHandle;
  if (!h) return;
  S.neutralHandle = 0;
  for (const [id, st] of S.streams) if (st.kind === 'neutral') S.streams.delete(id);
  await request((id) => W.close(id, h)).catch(() => {});
}
function setCompare(mode) {
  S.compare = mode;
  const views = $('views');
  views.classList.toggle('side', mode === 'side');
  views.classList.toggle('split', mode === 'split');
  $('split-pos').hidden = mode !== 'split';
  $('neutral-fig').hidden = mode === 'none';
  applySplit();
  if (mode === 'none') closeNeutral();
  else if (S.handle) openNeutral().catch((e) => showError(`No neutral view: ${friendly(e)}`));
}
// Split: the neutral face covers the current one left of the divider.
function applySplit() {
  const x = Number($('split-pos').value);
  $('neutral-fig').style.clipPath = S.compare === 'split' ? `inset(0 ${100 - x}% 0 0)` : '';
  document.querySelector('.frame-box').style.setProperty('--split', `${x}%`);
}
// The divider is dragged on the picture itself (mouse, pen or finger); the
// range slider under it stays for the keyboard.
function splitFromPointer(ev) {
  const r = $('render').getBoundingClientRect();
  if (!r.width) return;
  const x = Math.round(Math.max(0, Math.min(1, (ev.clientX - r.left) / r.width)) * 100);
  $('split-pos').value = String(x);
  applySplit();
}
{
  const box = document.querySelector('.frame-box');
  box.addEventListener('pointerdown', (ev) => {
    if (S.compare !== 'split' || ev.button > 0) return;
    ev.preventDefault();
    box.setPointerCapture(ev.pointerId);
    box.classList.add('dragging');
    splitFromPointer(ev);
  });
  box.addEventListener('pointermove', (ev) => { if (box.hasPointerCapture(ev.pointerId)) splitFromPointer(ev); });
  const end = (ev) => {
    if (box.hasPointerCapture(ev.pointerId)) box.releasePointerCapture(ev.pointerId);
    box.classList.remove('dragging');
  };
  box.addEventListener('pointerup', end);
  box.addEventListener('pointercancel', end);
}

// ------------------------------------------------------------------
// Sliders and state

const canOperate = () => S.role >= 2;

// A slider and a number field for one value: the slider for feel, the
// field for an exact value (typed, or stepped by 0.01 with the arrows).
// A typed value out of range is refused, never clamped silently.
function sliderRow(id, label, min, max, step, value, onInput) {
  const row = document.createElement('div');
  row.className = 'slider';
  const l = document.createElement('label');
  l.htmlFor = id;
  l.textContent = label;
  const input = document.createElement('input');
  Object.assign(input, { type: 'range', id, min, max, step, value });
  const num = document.createElement('input');
  Object.assign(num, { type: 'number', id: `${id}-n`, min, max, step, value: Number(value).toFixed(2) });
  num.setAttribute('aria-label', `${label} value`);
  input.addEventListener('input', () => {
    num.value = Number(input.value).toFixed(2);
    num.classList.remove('bad');
    onInput(Number(input.value));
  });
  num.addEventListener('input', () => {
    const v = Number(num.value);
    const ok = num.value !== '' && Number.isFinite(v) && v >= min && v <= max;
    num.classList.toggle('bad', !ok);
    num.title = ok ? '' : `a number from ${min} to ${max}`;
    if (!ok) return;
    input.value = String(v);
    onInput(v);
  });
  row.append(l, input, num);
  return row;
}

// Shows a value on a slider and its field (not while the user holds either).
function showValue(id, v) {
  const el = $(id), num = $(`${id}-n`);
  if (!el || held(el) || held(num)) return;
  el.value = String(v);
  if (num) { num.value = v.toFixed(2); num.classList.remove('bad'); }
}

function applyPreset(p) {
  for (const b of S.bases) S.weights[b] = p.weights[b] || 0;
  S.scale = p.scale;
  for (const b of S.bases) showValue(`w-${b}`, S.weights[b]);
  showValue('w-global-scale', S.scale);
  queueState();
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
  // Presets a subject can show (every basis they name exists on it).
  $('presets').replaceChildren(...PRESETS.map((p) => {
    const btn = document.createElement('button');
    btn.type = 'button';
    btn.textContent = p.name;
    btn.dataset.preset = p.name;
    const missing = Object.keys(p.weights).filter((b) => !S.bases.includes(b));
    btn.dataset.missing = missing.join(',');
    btn.title = missing.length ? `this subject has no ${missing.join(', ')} basis` :
      `${Object.entries(p.weights).map(([b, v]) => `${b} ${v}`).join(' + ') || 'all weights 0'}, global scale ${p.scale}`;
    btn.addEventListener('click', () => applyPreset(p));
    return btn;
  }));
  updateControls();
}

function updateControls() {
  const on = !!S.handle && canOperate();
  for (const el of $('sliders').querySelectorAll('input')) el.disabled = !on;
  for (const el of $('presets').querySelectorAll('button')) el.disabled = !on || !!el.dataset.missing;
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
  CR.state(m);
  S.lastState = { seq: m.stateSeq, globalScale: m.globalScale, weights: Object.fromEntries(m.weights),
    curves: Object.fromEntries(m.curves) };
  S.applied = S.lastState.weights;
  S.curves = m.curves;
  // The sliders are the operators' weights, the APPLIED bars what the rig
  // applies. Without curves the two are the same: the sliders follow it
  // (other operators, timelines) and this page adopts it, so its next move
  // starts from the shared state. With face tracking, STATE's weights are
  // the operators' plus what the face derives: not anyone's setting, so
  // the sliders keep the operators' weights as last seen (or as this page
  // set them) and only the bars move with the face. The global scale is
  // never derived.
  const tracking = m.curves.length > 0;
  if (!tracking) {
    for (const [b, v] of m.weights) showValue(`w-${b}`, v);
    if (!S.dragging) for (const [b, v] of m.weights) S.weights[b] = v;
  }
  showValue('w-global-scale', m.globalScale);
  if (!S.dragging) S.scale = m.globalScale;
  $('tracking-note').hidden = !tracking;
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
  // The Live Link timecode of the state (protocol 1.2) when it has one.
  const tc = m.timecodeNs != null ? timecode(Number(m.timecodeNs) / 1e6) : timecode(performance.now() - r.t0);
  r.rows.push([tc, W.CURVES.length, ...W.CURVES.map((c) => curves[c] ?? 0),
    ...r.bases.map((b) => Object.fromEntries(m.weights)[b] ?? 0), m.globalScale]);
}

function takeCsv(r) {
  if (!r) return '';
  const cap = (s) => s[0].toUpperCase() + s.slice(1);
  const head = ['Timecode', 'BlendShapeCount', ...W.CURVES.map(cap), ...r.bases.map((b) => `state_${b}`), 'state_global_scale'];
  return [head.join(','), ...r.rows.map((row) => row.map((v) => (typeof v === 'number' ? +v.toFixed(6) : v)).join(','))].join('\n') + '\n';
}

// Neutral calibration of a Live Link rig (operator): the actor holds a
// rest face while the page counts CALIBRATE_S down, then the server takes
// the mean of that span of the actor's packets as the rest pose
// (docs/PROTOCOL.md, CALIBRATE), as `blush-client livelink calibrate` does.
const CALIBRATE_S = 2;
async function calibrateNeutral() {
  const btn = $('calibrate'), note = $('calibrate-note');
  if (!S.handle || !canOperate()) { note.textContent = 'Only an operator can calibrate.'; return; }
  btn.disabled = true;
  const handle = S.handle;
  try {
    for (let left = CALIBRATE_S; left > 0; left--) {
      note.textContent = `Hold a neutral face… ${left} s`;
      await new Promise((r) => setTimeout(r, 1000));
    }
    if (S.handle !== handle) throw new Error('another rig was opened meanwhile');
    await request((id) => W.calibrate(id, handle, 1, CALIBRATE_S));
    note.textContent = `Calibrated: the rest pose is the mean of the last ${CALIBRATE_S} s of the actor's curves.`;
  } catch (e) {
    note.textContent = `Not calibrated: ${friendly(e)}`;
  } finally {
    btn.disabled = false;
  }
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

const CMAP = C.LUT;
const level = (v) => C.level(v, C.HEMO_LO, C.HEMO_HI);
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
  const cv = $(st.canvas);
  if (cv.width !== bmp.width || cv.height !== bmp.height) { cv.width = bmp.width; cv.height = bmp.height; }
  cv.getContext('2d').drawImage(bmp, 0, 0);
  bmp.close();
  return true;
}

async function onFrame(m) {
  const st = S.streams.get(m.stream);
  if (!st) return;
  const ok = st.kind === 'hemo' ? drawHemo(st, m) : await drawJpeg(st, m).catch((e) => { showError(`Cannot decode a frame: ${e.message}`); return false; });
  if (!ok) return;
  S.stats.frames[st.kind] = (S.stats.frames[st.kind] || 0) + 1;
  S.stats.lastSeq[st.kind] = m.stateSeq;
  if (st.kind === 'neutral' || S.downSince) return; // no readouts for the reference or a dead link
  countFps(st);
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
}

// Frames per second of each stream over the last second, shown apart: the
// rendered frame and the map come at their own rates. Frames are counted as
// they come and the rates taken once a second by one timer, so a stream that
// sends only on change (a held state renders nothing) reads 0 while nothing
// comes, not the rate of its last burst frozen.
function countFps(st) {
  st.n++;
}
setInterval(() => {
  if (S.downSince) return;
  const now = performance.now();
  let changed = false;
  for (const st of S.streams.values()) {
    if (st.kind === 'neutral' || now - st.t0 < 1000) continue;
    st.fps = (st.n * 1000) / (now - st.t0);
    st.n = 0;
    st.t0 = now;
    changed = true;
  }
  if (changed) showFps();
}, 1000);
function showFps() {
  const parts = [];
  for (const st of S.streams.values()) {
    if (st.kind === 'neutral' || st.fps === undefined) continue;
    parts.push(`${st.fps.toFixed(1)} ${st.kind === 'hemo' ? 'map' : 'frame'}`);
  }
  $('lat-fps').textContent = parts.join(' · ') || '–';
  window.blushViewer.fps = Object.fromEntries([...S.streams.values()].filter((s) => s.fps !== undefined).map((s) => [s.kind, s.fps]));
}

// The colour bar beside the hemoglobin map: the ramp from the top of the
// range (top) to its foot, as colour.js maps it.
function drawColourBar() {
  const cv = $('hemo-bar');
  const ctx = cv.getContext('2d');
  const img = ctx.createImageData(cv.width, cv.height);
  for (let y = 0; y < cv.height; y++) {
    const k = Math.round(((cv.height - 1 - y) / (cv.height - 1)) * 255);
    for (let x = 0; x < cv.width; x++) {
      const i = 4 * (y * cv.width + x);
      img.data[i] = CMAP[3 * k]; img.data[i + 1] = CMAP[3 * k + 1]; img.data[i + 2] = CMAP[3 * k + 2]; img.data[i + 3] = 255;
    }
  }
  ctx.putImageData(img, 0, 0);
  $('bar-hi').textContent = `${C.HEMO_HI}`;
  $('bar-mid').textContent = `${(C.HEMO_LO + C.HEMO_HI) / 2}`;
  $('bar-lo').textContent = `${C.HEMO_LO}`;
}

// ------------------------------------------------------------------
// Page

$('connect-form').addEventListener('submit', (e) => { e.preventDefault(); connect(); });
$('disconnect').addEventListener('click', disconnect);
$('record').addEventListener('click', toggleRecord);
$('calibrate').addEventListener('click', () => { calibrateNeutral(); });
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
// A page that falls back from drawing the face itself opens server frames.
CR.init({ reopen: () => openSubject(true).catch((e) => showError(friendly(e))) });
$('compare').addEventListener('change', () => setCompare($('compare').value));
$('split-pos').addEventListener('input', applySplit);
$('error').addEventListener('click', hideError);
drawColourBar();

// The address may name what to open: ?subject=S&instance=I#token=T (what
// scripts/demo.sh prints). The token goes in the fragment, which the
// browser never sends to a server, and is taken out of the address bar at
// once so that it does not stay in the history or a shared screenshot.
function fromAddress() {
  const q = new URLSearchParams(location.search);
  const h = new URLSearchParams(location.hash.replace(/^#/, ''));
  if (q.has('subject')) S.subject = q.get('subject');
  if (q.has('instance')) {
    const inst = q.get('instance');
    if (/^[A-Za-z0-9_.-]{0,63}$/.test(inst)) { S.instance = inst; $('instance').value = inst; }
    else showError(`The address names the instance "${inst}", which is not a valid name; opening "${S.instance}".`);
  }
  const token = h.get('token') || q.get('token');
  if (token) {
    q.delete('token');
    history.replaceState(null, '', `${location.pathname}${q.toString() ? '?' + q : ''}`);
  }
  return token;
}
const urlToken = fromAddress();
try {
  const saved = urlToken || sessionStorage.getItem('blush.token');
  if (saved) { $('token').value = saved; connect(); }
} catch {
  if (urlToken) { $('token').value = urlToken; connect(); }
}
