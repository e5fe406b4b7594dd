// The Blush wire protocol v1 (docs/PROTOCOL.md) in plain JavaScript: one
// function per client message that returns its bytes, and decode() for
// every server message. All integers little-endian, no padding; a str is a
// u16 byte count and UTF-8. No I/O here: app.js sends one message per
// binary WebSocket message. Also imported by the node tests (tests/web).
//
// LAYOUT below is the C codec's table (protocol/src/wire_layout.c) in the
// same words; encodeMessage() and decode() walk it, so no message is
// written out twice. tests/web/wire_layout.test.mjs compares the two
// tables field by field (ctest test_wire_js).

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

// Every message's payload in wire order, as protocol/src/wire_layout.c
// describes it (wire_layout_json prints that table): field names are
// PROTOCOL.md's; kinds u8 u16 u32 u64 f32 str magic4, list (a u16 count,
// `max` entries at most, each `of` these fields), f32s (width*height f32,
// `when` a flag bit is set), bytes (to the end of the payload) and
// optional (the fields after it trail: all of them or none).
const fld = (name, kind) => ({ name, kind });
const u8 = (n) => fld(n, 'u8'), u16 = (n) => fld(n, 'u16'), u32 = (n) => fld(n, 'u32');
const u64 = (n) => fld(n, 'u64'), f32 = (n) => fld(n, 'f32'), str = (n) => fld(n, 'str');
const lst = (name, of, max) => (max === undefined ? { name, kind: 'list', of } : { name, kind: 'list', max, of });
const optional = (name) => fld(name, 'optional');
const LIST_MAX = 64, CURVES_MAX = 64;
const BASIS = [str('basis')];
const WEIGHT = [str('basis'), f32('weight')];
const CURVE = [str('curve'), f32('value')];
export const LAYOUT = Object.freeze([
  { type: T.HELLO, name: 'HELLO', fields: [fld('magic', 'magic4'), u16('major'), u16('minor'), str('token'), str('client_name')] },
  { type: T.LIST, name: 'LIST', fields: [] },
  { type: T.OPEN, name: 'OPEN', fields: [str('subject'), str('instance')] },
  { type: T.CLOSE, name: 'CLOSE', fields: [u32('handle')] },
  { type: T.SET_STATE, name: 'SET_STATE', fields: [u32('handle'), u32('seq'), f32('global_scale'), lst('weights', WEIGHT, LIST_MAX)] },
  { type: T.SUBSCRIBE, name: 'SUBSCRIBE', fields: [u32('handle'), u8('content'), u8('encoding'), u16('width'), u16('height'),
    u16('max_fps'), u8('quality'), optional('has_camera'), f32('yaw_deg'), f32('pitch_deg'), f32('distance')] },
  { type: T.UNSUBSCRIBE, name: 'UNSUBSCRIBE', fields: [u32('stream')] },
  { type: T.PING, name: 'PING', fields: [u64('client_time')] },
  { type: T.UPLOAD_NEUTRAL, name: 'UPLOAD_NEUTRAL', fields: [str('new_subject'), str('source_subject'), u16('width'), u16('height'),
    { name: 'hemoglobin', kind: 'f32s', count: 'width*height' }, optional('has_flags'), u8('flags'),
    { name: 'melanin', kind: 'f32s', count: 'width*height', when: { field: 'flags', bit: 2 } }] },
  { type: T.BYE, name: 'BYE', fields: [] },
  { type: T.SET_CURVES, name: 'SET_CURVES', fields: [u32('handle'), u32('seq'), lst('curves', CURVE, CURVES_MAX)] },
  { type: T.CALIBRATE, name: 'CALIBRATE', fields: [u32('handle'), u8('action'), f32('seconds')] },
  { type: T.WELCOME, name: 'WELCOME', fields: [u16('major'), u16('minor'), str('server_name'), u8('role'), u32('max_payload'),
    u16('max_width'), u16('max_height'), u16('max_fps')] },
  { type: T.SUBJECTS, name: 'SUBJECTS', fields: [lst('subjects', [str('name'), u16('width'), u16('height'), lst('bases', BASIS, LIST_MAX)])] },
  { type: T.OPENED, name: 'OPENED', fields: [u32('handle'), str('subject'), u16('width'), u16('height'), lst('bases', BASIS, LIST_MAX),
    optional('has_holders'), u16('holders')] },
  { type: T.SUBSCRIBED, name: 'SUBSCRIBED', fields: [u32('stream'), u8('content'), u8('encoding'), u16('width'), u16('height'), u16('max_fps')] },
  { type: T.FRAME, name: 'FRAME', fields: [u32('stream'), u32('state_seq'), u64('t_state'), u64('t_ready'), u8('content'), u8('encoding'),
    u16('width'), u16('height'), fld('data', 'bytes')] },
  { type: T.PONG, name: 'PONG', fields: [u64('client_time'), u64('server_time')] },
  { type: T.OK, name: 'OK', fields: [] },
  { type: T.ERROR, name: 'ERROR', fields: [u16('code'), str('message')] },
  { type: T.STATE, name: 'STATE', fields: [u32('stream'), u32('state_seq'), u64('t_state'), f32('global_scale'),
    lst('weights', WEIGHT, LIST_MAX), lst('curves', CURVE, CURVES_MAX), optional('has_timecode'), u64('timecode_ns')] },
]);
const BY_TYPE = new Map(LAYOUT.map((l) => [l.type, l]));

// The JavaScript name of a field: server_name -> serverName.
export const jsName = (n) => n.replace(/_([a-z])/g, (_, c) => c.toUpperCase());
// A list of a name and a value (weights, curves) is an array of
// [name, value] pairs on this side; a list of one field (bases) an array
// of its values; any other list an array of objects.
const shape = (of) => (of.length === 1 ? 'bare' : of.length === 2 && of[0].kind === 'str' && of[1].kind === 'f32' ? 'pair' : 'object');
// Bytes the fixed fields after an optional marker need (the C side's rule).
const FIXED = { u8: 1, u16: 2, u32: 4, u64: 8, f32: 4 };
function optionalNeed(fields, from) {
  let n = 0;
  for (let i = from; i < fields.length && FIXED[fields[i].kind]; i++) n += FIXED[fields[i].kind];
  return n;
}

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
  bytes(b) { this.room(b.length); this.buf.set(b, this.n); this.n += b.length; return this; }
  str(s) {
    const b = utf8.encode(s);
    if (b.length > 65535) throw new WireError('string too long');
    return this.u16(b.length).bytes(b);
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

function writeFields(w, fields, v, where) {
  for (let i = 0; i < fields.length; i++) {
    const f = fields[i];
    const x = v[jsName(f.name)];
    if (f.kind === 'optional') {
      // The trailing group goes out when its first field is given.
      if (v[jsName(fields[i + 1].name)] === undefined || v[jsName(fields[i + 1].name)] === null) return;
      continue;
    }
    if (f.kind === 'f32s' && f.when && !(v[jsName(f.when.field)] & f.when.bit)) continue;
    if (x === undefined || x === null) throw new WireError(`${where}: no value for ${f.name}`);
    switch (f.kind) {
      case 'magic4': w.bytes(typeof x === 'string' ? utf8.encode(x) : x); break;
      case 'list': {
        if (f.max !== undefined && x.length > f.max) throw new WireError(`${where}: ${f.name} lists ${x.length} entries, at most ${f.max}`);
        w.u16(x.length);
        const s = shape(f.of);
        for (const e of x) {
          if (s === 'bare') writeFields(w, f.of, { [jsName(f.of[0].name)]: e }, `${where} ${f.name}`);
          else if (s === 'pair') writeFields(w, f.of, { [jsName(f.of[0].name)]: e[0], [jsName(f.of[1].name)]: e[1] }, `${where} ${f.name}`);
          else writeFields(w, f.of, e, `${where} ${f.name}`);
        }
        break;
      }
      case 'f32s': {
        const n = v.width * v.height;
        if (x.length !== n) throw new WireError(`${where}: ${f.name} has ${x.length} values, width*height is ${n}`);
        for (const s of x) w.f32(s);
        break;
      }
      case 'bytes': w.bytes(x); break;
      default: w[f.kind](x);
    }
  }
}

// Any message of LAYOUT from an object of its fields (JavaScript names).
export function encodeMessage(type, id, fields = {}, flags = 0) {
  const l = BY_TYPE.get(type);
  if (!l) throw new WireError(`unknown message type 0x${type.toString(16)}`);
  const w = new Writer();
  writeFields(w, l.fields, fields, l.name);
  return encode(type, id, l.fields.length ? w : null, flags);
}

export const hello = (id, token, clientName, minor = 0) =>
  encodeMessage(T.HELLO, id, { magic: 'BLSH', major: 1, minor, token, clientName });
export const list = (id) => encodeMessage(T.LIST, id);
export const open = (id, subject, instance) => encodeMessage(T.OPEN, id, { subject, instance });
export const close = (id, handle) => encodeMessage(T.CLOSE, id, { handle });
// weights: array of [basis, weight]; bases not named get 0.
export const setState = (id, handle, seq, globalScale, weights, ack = false) =>
  encodeMessage(T.SET_STATE, id, { handle, seq, globalScale, weights }, ack ? FLAG_ACK : 0);
export const subscribe = (id, { handle, content, encoding, width = 0, height = 0, maxFps = 0, quality = 0 }) =>
  encodeMessage(T.SUBSCRIBE, id, { handle, content, encoding, width, height, maxFps, quality });
// curves: array of [name, value] (1.1); names not given get 0.
export const setCurves = (id, handle, seq, curves, ack = false) =>
  encodeMessage(T.SET_CURVES, id, { handle, seq, curves }, ack ? FLAG_ACK : 0);
// A Live Link rig's neutral pose from the last `seconds` of its curves
// (action 1), or cleared (action 0); answered OK or ERROR.
export const calibrate = (id, handle, action, seconds) => encodeMessage(T.CALIBRATE, id, { handle, action, seconds });
export const unsubscribe = (id, stream) => encodeMessage(T.UNSUBSCRIBE, id, { stream });
export const ping = (id, clientTime) => encodeMessage(T.PING, id, { clientTime });
export const bye = (id) => encodeMessage(T.BYE, id);

// Reads fields off a payload, checking every length against what is left.
class Reader {
  constructor(bytes, what) {
    this.b = bytes; this.dv = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength); this.p = 0; this.what = what;
  }
  need(k) { if (this.p + k > this.b.length) throw new WireError(`malformed ${this.what}: a field runs past the payload`); }
  u8() { this.need(1); return this.dv.getUint8(this.p++); }
  u16() { this.need(2); const v = this.dv.getUint16(this.p, true); this.p += 2; return v; }
  u32() { this.need(4); const v = this.dv.getUint32(this.p, true); this.p += 4; return v; }
  u64() { this.need(8); const v = this.dv.getBigUint64(this.p, true); this.p += 8; return v; }
  f32() { this.need(4); const v = this.dv.getFloat32(this.p, true); this.p += 4; return v; }
  take(n) { this.need(n); const r = this.b.subarray(this.p, this.p + n); this.p += n; return r; }
  str() { return utf8dec.decode(this.take(this.u16())); }
  rest() { return this.take(this.b.length - this.p); }
}

function readFields(r, fields, m) {
  for (let i = 0; i < fields.length; i++) {
    const f = fields[i];
    if (f.kind === 'optional') {
      // Fewer bytes than the group needs are ignored like any unknown
      // trailing bytes; its fields are then null.
      if (r.b.length - r.p < optionalNeed(fields, i + 1)) {
        for (const g of fields.slice(i + 1)) m[jsName(g.name)] = null;
        return m;
      }
      continue;
    }
    const k = jsName(f.name);
    switch (f.kind) {
      case 'magic4': m[k] = r.take(4); break;
      case 'list': {
        const n = r.u16();
        if (f.max !== undefined && n > f.max) throw new WireError(`${r.what}: ${f.name} lists ${n} entries, at most ${f.max}`);
        const s = shape(f.of);
        m[k] = [];
        for (let j = 0; j < n; j++) {
          const e = readFields(r, f.of, {});
          m[k].push(s === 'bare' ? e[jsName(f.of[0].name)] : s === 'pair' ? [e[jsName(f.of[0].name)], e[jsName(f.of[1].name)]] : e);
        }
        break;
      }
      case 'f32s': {
        if (f.when && !(m[jsName(f.when.field)] & f.when.bit)) { m[k] = null; break; }
        const n = m.width * m.height;
        m[k] = new Float32Array(n);
        for (let j = 0; j < n; j++) m[k][j] = r.f32();
        break;
      }
      case 'bytes': m[k] = r.rest(); break;
      default: m[k] = r[f.kind]();
    }
  }
  return m;
}

// One whole message (the data of one WebSocket message) from the server to
// an object { type, flags, id, ...fields } (JavaScript names; a trailing
// field the server did not send is null). Throws WireError on bad bytes.
export function decode(data) {
  const bytes = data instanceof Uint8Array ? data : new Uint8Array(data);
  if (bytes.length < HEADER_SIZE) throw new WireError('message shorter than its header');
  const dv = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  const length = dv.getUint32(0, true);
  if (length !== bytes.length - HEADER_SIZE) throw new WireError(`header says ${length} payload bytes, got ${bytes.length - HEADER_SIZE}`);
  const m = { type: dv.getUint16(4, true), flags: dv.getUint16(6, true), id: dv.getUint32(8, true) };
  const l = BY_TYPE.get(m.type);
  // Only server messages (types 0x81 and up) come this way.
  if (!l || !(m.type & 0x80)) throw new WireError(`unknown server message type 0x${m.type.toString(16)}`);
  readFields(new Reader(bytes.subarray(HEADER_SIZE), l.name), l.fields, m);
  if (m.type === T.ERROR) m.codeName = CODE_NAME[m.code] || `code ${m.code}`;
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
