// The Blush wire protocol v1 (docs/PROTOCOL.md) in plain JavaScript: one
// function per client message that returns its bytes, and decode() for
// every server message. All integers little-endian, no padding; a str is a
// u16 byte count and UTF-8. No I/O here: app.js sends one message per
// binary WebSocket message. Also imported by the node tests (tests/web).

export const T = Object.freeze({
  HELLO: 1, LIST: 2, OPEN: 3, CLOSE: 4, SET_STATE: 5, SUBSCRIBE: 6, UNSUBSCRIBE: 7, PING: 8,
  UPLOAD_NEUTRAL: 9, BYE: 10, SET_CURVES: 11, CALIBRATE: 12,
  WELCOME: 0x81, SUBJECTS: 0x82, OPENED: 0x83, SUBSCRIBED: 0x84, FRAME: 0x85, PONG: 0x86, OK: 0x87,
  ERROR: 0x88, STATE: 0x89,
});

export const CODE = Object.freeze({
  MALFORMED: 1, VERSION: 2, AUTH: 3, FORBIDDEN: 4, NOT_FOUND: 5, LIMIT: 6, INVALID_VALUE: 7,
  UNSUPPORTED: 8, BUSY: 9, INTERNAL: 10,
});
export const CODE_NAME = Object.freeze(Object.fromEntries(Object.entries(CODE).map(([k, v]) => [v, k])));

export const ROLE_NAME = Object.freeze({ 1: 'viewer', 2: 'operator', 3: 'admin' });
export const CONTENT = Object.freeze({ HEMOGLOBIN: 1, ALBEDO: 2, RENDER: 3, STATE: 4 });
// Protocol 1.1: the 61 Live Link Face curves in their packet order.
export const CURVES = Object.freeze(['eyeBlinkLeft', 'eyeLookDownLeft', 'eyeLookInLeft', 'eyeLookOutLeft',
  'eyeLookUpLeft', 'eyeSquintLeft', 'eyeWideLeft', 'eyeBlinkRight', 'eyeLookDownRight', 'eyeLookInRight',
  'eyeLookOutRight', 'eyeLookUpRight', 'eyeSquintRight', 'eyeWideRight', 'jawForward', 'jawLeft', 'jawRight',
  'jawOpen', 'mouthClose', 'mouthFunnel', 'mouthPucker', 'mouthLeft', 'mouthRight', 'mouthSmileLeft',
  'mouthSmileRight', 'mouthFrownLeft', 'mouthFrownRight', 'mouthDimpleLeft', 'mouthDimpleRight',
  'mouthStretchLeft', 'mouthStretchRight', 'mouthRollLower', 'mouthRollUpper', 'mouthShrugLower',
  'mouthShrugUpper', 'mouthPressLeft', 'mouthPressRight', 'mouthLowerDownLeft', 'mouthLowerDownRight',
  'mouthUpperUpLeft', 'mouthUpperUpRight', 'browDownLeft', 'browDownRight', 'browInnerUp', 'browOuterUpLeft',
  'browOuterUpRight', 'cheekPuff', 'cheekSquintLeft', 'cheekSquintRight', 'noseSneerLeft', 'noseSneerRight',
  'tongueOut', 'headYaw', 'headPitch', 'headRoll', 'leftEyeYaw', 'leftEyePitch', 'leftEyeRoll', 'rightEyeYaw',
  'rightEyePitch', 'rightEyeRoll']);
export const ENC = Object.freeze({ F32: 1, F16: 2, U8: 3, PNG: 4, JPEG: 5, EXR: 6 });
export const FLAG_ACK = 1;
export const HEADER_SIZE = 12;

const utf8 = new TextEncoder();
const utf8dec = new TextDecoder('utf-8');

export class WireError extends Error {}

// Collects the payload, then prefixes the 12-byte header.
class Writer {
  constructor() { this.buf = new Uint8Array(64); this.dv = new DataView(this.buf.buffer); this.n = 0; }
  room(k) {
    if (this.n + k <= this.buf.length) return;
    let cap = this.buf.length * 2;
    while (cap < this.n + k) cap *= 2;
    const nb = new Uint8Array(cap);
    nb.set(this.buf.subarray(0, this.n));
    this.buf = nb;
    this.dv = new DataView(nb.buffer);
  }
  u8(v) { this.room(1); this.dv.setUint8(this.n, v); this.n += 1; return this; }
  u16(v) { this.room(2); this.dv.setUint16(this.n, v, true); this.n += 2; return this; }
  u32(v) { this.room(4); this.dv.setUint32(this.n, v >>> 0, true); this.n += 4; return this; }
  u64(v) { this.room(8); this.dv.setBigUint64(this.n, BigInt(v), true); this.n += 8; return this; }
  f32(v) { this.room(4); this.dv.setFloat32(this.n, v, true); this.n += 4; return this; }
  str(s) {
    const b = utf8.encode(s);
    if (b.length > 65535) throw new WireError('string too long');
    this.u16(b.length);
    this.room(b.length);
    this.buf.set(b, this.n);
    this.n += b.length;
    return this;
  }
}

export function encode(type, id, payload = null, flags = 0) {
  const len = payload ? payload.n : 0;
  const out = new Uint8Array(HEADER_SIZE + len);
  const dv = new DataView(out.buffer);
  dv.setUint32(0, len, true);
  dv.setUint16(4, type, true);
  dv.setUint16(6, flags, true);
  dv.setUint32(8, id >>> 0, true);
  if (payload) out.set(payload.buf.subarray(0, len), HEADER_SIZE);
  return out;
}

export function hello(id, token, clientName, minor = 0) {
  const w = new Writer();
  w.u8(0x42).u8(0x4c).u8(0x53).u8(0x48); // "BLSH"
  w.u16(1).u16(minor).str(token).str(clientName);
  return encode(T.HELLO, id, w);
}
export const list = (id) => encode(T.LIST, id);
export const open = (id, subject, instance) => encode(T.OPEN, id, new Writer().str(subject).str(instance));
export const close = (id, handle) => encode(T.CLOSE, id, new Writer().u32(handle));
// weights: array of [basis, weight]; bases not named get 0.
export function setState(id, handle, seq, globalScale, weights, ack = false) {
  const w = new Writer().u32(handle).u32(seq).f32(globalScale).u16(weights.length);
  for (const [name, v] of weights) w.str(name).f32(v);
  return encode(T.SET_STATE, id, w, ack ? FLAG_ACK : 0);
}
export function subscribe(id, { handle, content, encoding, width = 0, height = 0, maxFps = 0, quality = 0 }) {
  const w = new Writer().u32(handle).u8(content).u8(encoding).u16(width).u16(height).u16(maxFps).u8(quality);
  return encode(T.SUBSCRIBE, id, w);
}
// curves: array of [name, value] (1.1); names not given get 0.
export function setCurves(id, handle, seq, curves, ack = false) {
  const w = new Writer().u32(handle).u32(seq).u16(curves.length);
  for (const [name, v] of curves) w.str(name).f32(v);
  return encode(T.SET_CURVES, id, w, ack ? FLAG_ACK : 0);
}
// A Live Link rig's neutral pose from the last `seconds` of its curves
// (action 1), or cleared (action 0); answered OK or ERROR.
export const calibrate = (id, handle, action, seconds) =>
  encode(T.CALIBRATE, id, new Writer().u32(handle).u8(action).f32(seconds));
export const unsubscribe = (id, stream) => encode(T.UNSUBSCRIBE, id, new Writer().u32(stream));
export const ping = (id, clientTime) => encode(T.PING, id, new Writer().u64(clientTime));
export const bye = (id) => encode(T.BYE, id);

// Reads fields off a payload, checking every length against what is left.
class Reader {
  constructor(bytes) { this.b = bytes; this.dv = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength); this.p = 0; }
  need(k) { if (this.p + k > this.b.length) throw new WireError('malformed message: a field runs past the payload'); }
  u8() { this.need(1); return this.dv.getUint8(this.p++); }
  u16() { this.need(2); const v = this.dv.getUint16(this.p, true); this.p += 2; return v; }
  u32() { this.need(4); const v = this.dv.getUint32(this.p, true); this.p += 4; return v; }
  u64() { this.need(8); const v = this.dv.getBigUint64(this.p, true); this.p += 8; return v; }
  f32() { this.need(4); const v = this.dv.getFloat32(this.p, true); this.p += 4; return v; }
  str() { const n = this.u16(); this.need(n); const s = utf8dec.decode(this.b.subarray(this.p, this.p + n)); this.p += n; return s; }
  rest() { const r = this.b.subarray(this.p); this.p = this.b.length; return r; }
}

function bases(r) {
  const n = r.u16();
  const out = [];
  for (let i = 0; i < n; i++) out.push(r.str());
  return out;
}

// One whole message (the data of one WebSocket message) to an object
// { type, flags, id, ...fields }. Throws WireError on bad bytes.
export function decode(data) {
  const bytes = data instanceof Uint8Array ? data : new Uint8Array(data);
  if (bytes.length < HEADER_SIZE) throw new WireError('message shorter than its header');
  const dv = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const length = dv.getUint32(0, true);
  if (length !== bytes.length - HEADER_SIZE) throw new WireError(`header says ${length} payload bytes, got ${bytes.length - HEADER_SIZE}`);
  const m = { type: dv.getUint16(4, true), flags: dv.getUint16(6, true), id: dv.getUint32(8, true) };
  const r = new Reader(bytes.subarray(HEADER_SIZE));
  switch (m.type) {
    case T.WELCOME:
      Object.assign(m, { major: r.u16(), minor: r.u16(), serverName: r.str(), role: r.u8(), maxPayload: r.u32(),
        maxWidth: r.u16(), maxHeight: r.u16(), maxFps: r.u16() });
      break;
    case T.SUBJECTS: {
      const n = r.u16();
      m.subjects = [];
      for (let i = 0; i < n; i++) m.subjects.push({ name: r.str(), width: r.u16(), height: r.u16(), bases: bases(r) });
      break;
    }
    case T.OPENED:
      Object.assign(m, { handle: r.u32(), subject: r.str(), width: r.u16(), height: r.u16() });
      m.bases = bases(r);
      break;
    case T.SUBSCRIBED:
      Object.assign(m, { stream: r.u32(), content: r.u8(), encoding: r.u8(), width: r.u16(), height: r.u16(), maxFps: r.u16() });
      break;
    case T.FRAME:
      Object.assign(m, { stream: r.u32(), stateSeq: r.u32(), tState: r.u64(), tReady: r.u64(), content: r.u8(),
        encoding: r.u8(), width: r.u16(), height: r.u16() });
      m.data = r.rest();
      break;
    case T.PONG:
      Object.assign(m, { clientTime: r.u64(), serverTime: r.u64() });
      break;
    case T.STATE: {
      Object.assign(m, { stream: r.u32(), stateSeq: r.u32(), tState: r.u64(), globalScale: r.f32() });
      const n = r.u16();
      m.weights = [];
      for (let i = 0; i < n; i++) m.weights.push([r.str(), r.f32()]);
      const k = r.u16();
      m.curves = [];
      for (let i = 0; i < k; i++) m.curves.push([r.str(), r.f32()]);
      // 1.2: the Live Link packet's timecode (ns of its frame clock), when
      // the server sends one; fewer than 8 trailing bytes are ignored.
      m.timecodeNs = r.b.length - r.p >= 8 ? r.u64() : null;
      break;
    }
    case T.OK:
      break;
    case T.ERROR:
      Object.assign(m, { code: r.u16(), message: r.str() });
      m.codeName = CODE_NAME[m.code] || `code ${m.code}`;
      break;
    default:
      throw new WireError(`unknown server message type 0x${m.type.toString(16)}`);
  }
  return m;
}

// IEEE 754 half to a number.
export function f16(h) {
  const s = h & 0x8000 ? -1 : 1, e = (h >> 10) & 0x1f, f = h & 0x3ff;
  if (e === 0) return s * f * 2 ** -24;
  if (e === 31) return f ? NaN : s * Infinity;
  return s * (1 + f / 1024) * 2 ** (e - 15);
}

// The hex of some bytes, for tests and logs.
export const hex = (b) => Array.from(b, (x) => x.toString(16).padStart(2, '0')).join('');
