// The face drawn in the page: a WebGL2 host of the renderer's own shader
// files (render/shaders/, fetched from blushd), fed by the render assets
// (docs/WEB.md "Assets") and driven by the state stream. Each step is the
// one render/src/frame.c runs (docs/RENDER.md "Frame pipeline"):
// blend shapes by transform feedback, normals by transform feedback, the
// rig's basis sum per vertex on the CPU (vertex_basis), the G pass into 4x
// multisampled targets, SSS H then V, composite with the Neutral tone map.
// What differs is only what WebGL2 lacks: buffer textures (2-D textures
// 4096 wide, behind the prelude's BUF_FETCH) and multisampled textures
// (multisampled renderbuffers resolved by blit; a small pass then divides
// by the coverage, which gives the C resolve's mean over covered samples).

const BUF_W = 4096;
const PRELUDE = '#version 300 es\nprecision highp float;\nprecision highp int;\nprecision highp sampler2D;\n' +
  'precision highp isampler2D;\n#define BUF_F sampler2D\n#define BUF_I isampler2D\n' +
  '#define BUF_FETCH(s, i) texelFetch(s, ivec2((i) & 4095, (i) >> 12), 0)\n#define RIG_MODE 1\n#line 1\n';
// Transform feedback needs a fragment shader to link; it never runs.
const FS_NONE = '#version 300 es\nprecision highp float;\nout vec4 o;\nvoid main() { o = vec4(0.0); }\n';
// The coverage division after the blit resolve (see the header comment).
const FS_COVER = '#version 300 es\nprecision highp float;\nuniform sampler2D u_d, u_a, u_s;\n' +
  'layout(location = 0) out vec4 o_diffuse;\nlayout(location = 1) out vec4 o_albedo;\nlayout(location = 2) out vec4 o_spec;\n' +
  'void main() {\n  ivec2 p = ivec2(gl_FragCoord.xy);\n  vec4 a = texelFetch(u_a, p, 0);\n' +
  '  if (a.a <= 0.0) { o_diffuse = vec4(0.0); o_albedo = vec4(0.0); o_spec = vec4(0.0); return; }\n' +
  '  o_diffuse = texelFetch(u_d, p, 0) / a.a;\n  o_albedo = vec4(a.rgb / a.a, a.a);\n  o_spec = texelFetch(u_s, p, 0) / a.a;\n}\n';

export const SHADER_FILES = ['blend.vert.glsl', 'normals.vert.glsl', 'face.vert.glsl', 'face.frag.glsl',
  'quad.vert.glsl', 'sss.frag.glsl', 'composite.frag.glsl'];

// ---- assets ----

// SHA-1 (FIPS 180-4): crypto.subtle where the page is a secure context,
// this otherwise (an http:// page on a LAN address has no crypto.subtle).
function sha1js(bytes) {
  const n = bytes.length, words = new Uint32Array((((n + 8) >> 6) + 1) * 16);
  for (let i = 0; i < n; i++) words[i >> 2] |= bytes[i] << (24 - (i & 3) * 8);
  words[n >> 2] |= 0x80 << (24 - (n & 3) * 8);
  words[words.length - 1] = n * 8;
  words[words.length - 2] = Math.floor(n / 0x20000000);
  let [a, b, c, d, e] = [0x67452301, 0xefcdab89, 0x98badcfe, 0x10325476, 0xc3d2e1f0];
  const w = new Uint32Array(80);
  for (let o = 0; o < words.length; o += 16) {
    for (let t = 0; t < 80; t++) {
      w[t] = t < 16 ? words[o + t] : ((x) => (x << 1) | (x >>> 31))(w[t - 3] ^ w[t - 8] ^ w[t - 14] ^ w[t - 16]);
    }
    let [A, B, C, D, E] = [a, b, c, d, e];
    for (let t = 0; t < 80; t++) {
      const f = t < 20 ? (B & C) | (~B & D) : t < 40 ? B ^ C ^ D : t < 60 ? (B & C) | (B & D) | (C & D) : B ^ C ^ D;
      const k = t < 20 ? 0x5a827999 : t < 40 ? 0x6ed9eba1 : t < 60 ? 0x8f1bbcdc : 0xca62c1d6;
      const tmp = (((A << 5) | (A >>> 27)) + f + E + k + w[t]) >>> 0;
      E = D; D = C; C = ((B << 30) | (B >>> 2)) >>> 0; B = A; A = tmp;
    }
    a = (a + A) >>> 0; b = (b + B) >>> 0; c = (c + C) >>> 0; d = (d + D) >>> 0; e = (e + E) >>> 0;
  }
  return [a, b, c, d, e].map((x) => x.toString(16).padStart(8, '0')).join('');
}

async function sha1hex(buf) {
  if (globalThis.crypto && crypto.subtle) {
    const d = new Uint8Array(await crypto.subtle.digest('SHA-1', buf));
    return Array.from(d, (x) => x.toString(16).padStart(2, '0')).join('');
  }
  return sha1js(new Uint8Array(buf));
}

export class AssetError extends Error {}

// Fetches one asset and refuses it unless its bytes hash to its URL.
export async function fetchAsset(url, token, stats) {
  const r = await fetch(url, { headers: token ? { Authorization: `Bearer ${token}` } : {} });
  if (r.status === 401) throw new AssetError(`${url}: 401, the token is not accepted`);
  if (!r.ok) throw new AssetError(`${url}: HTTP ${r.status}`);
  const buf = await r.arrayBuffer();
  if (stats) stats.assetBytes += buf.byteLength;
  const m = /^\/assets\/([0-9a-f]{16})\//.exec(new URL(url, location.href).pathname);
  if (!m) throw new AssetError(`${url}: not an asset URL`);
  const h = (await sha1hex(buf)).slice(0, 16);
  if (h !== m[1]) throw new AssetError(`${url}: its bytes hash to ${h}, not ${m[1]} (tampered or truncated); not drawn`);
  return buf;
}

// The BLSA container (docs/WEB.md): every length checked before use.
export function parseContainer(buf, what) {
  const dv = new DataView(buf);
  const fail = (why) => { throw new AssetError(`${what}: ${why}; not drawn`); };
  if (buf.byteLength < 12) fail(`${buf.byteLength} bytes, shorter than the container head`);
  if (String.fromCharCode(dv.getUint8(0), dv.getUint8(1), dv.getUint8(2), dv.getUint8(3)) !== 'BLSA') fail('not a BLSA container');
  if (dv.getUint32(4, true) !== 1) fail(`container version ${dv.getUint32(4, true)}, this page reads 1`);
  const hl = dv.getUint32(8, true);
  if (12 + hl > buf.byteLength) fail(`header of ${hl} bytes runs past the end`);
  let h;
  try { h = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 12, hl))); } catch (e) { fail(`header is not JSON (${e.message})`); }
  if (h.bytes !== buf.byteLength) fail(`${buf.byteLength} bytes, the header says ${h.bytes} (truncated)`);
  const arrays = {};
  for (const [name, a] of Object.entries(h.arrays || {})) {
    const size = a.type === 'f16' ? 2 : 4;
    if (!Number.isInteger(a.offset) || !Number.isInteger(a.count) || a.offset % 4 || a.offset + a.count * size > buf.byteLength) {
      fail(`array ${name} (offset ${a.offset}, ${a.count} of ${a.type}) lies outside the file`);
    }
    const T = { f32: Float32Array, u32: Uint32Array, i32: Int32Array, f16: Uint16Array }[a.type];
    if (!T) fail(`array ${name} has type ${a.type}`);
    arrays[name] = new T(buf, a.offset, a.count);
  }
  return { meta: h.meta, arrays };
}

function halfToFloat(h) {
  const e = (h >> 10) & 31, m = h & 1023;
  const v = e === 0 ? m * 2 ** -24 : e === 31 ? (m ? NaN : Infinity) : (m + 1024) * 2 ** (e - 25);
  return h & 0x8000 ? -v : v;
}
function halves(u16) {
  const f = new Float32Array(u16.length);
  for (let i = 0; i < u16.length; i++) f[i] = halfToFloat(u16[i]);
  return f;
}

// Everything the renderer needs, fetched (the browser's cache keeps the
// hashed URLs) and verified.
export async function loadAssets(base, token, subject, stats = { assetBytes: 0 }) {
  // blushd makes the assets off its loop, after it starts listening and a
  // subject's the first time it is asked for: until then the manifest is a
  // 503 with Retry-After, asked again here every 200 ms for up to 60 s.
  let r;
  for (let tries = 0; ; tries++) {
    r = await fetch(new URL(`assets/manifest.json?subject=${encodeURIComponent(subject)}`, base),
      { headers: token ? { Authorization: `Bearer ${token}` } : {}, cache: 'no-store' });
    if (r.status !== 503 || !r.headers.get('Retry-After') || tries >= 300) break;
    await new Promise((res) => setTimeout(res, 200));
  }
  if (r.status === 401) throw new AssetError('assets: 401, the token is not accepted');
  if (!r.ok) throw new AssetError(`assets: manifest HTTP ${r.status}`);
  const man = await r.json();
  if (!man.subject) throw new AssetError(`assets: no subject "${subject}"`);
  const url = (u) => new URL(u, base).href;
  const [face, shapes, lut, subj, ...srcs] = await Promise.all([
    fetchAsset(url(man.files['face.bin'].url), token, stats), fetchAsset(url(man.files['shapes.bin'].url), token, stats),
    fetchAsset(url(man.files['lut.bin'].url), token, stats),
    fetchAsset(url(man.subject.url), token, stats),
    ...SHADER_FILES.map((f) => fetchAsset(url(man.files[f].url), token, stats))]);
  const shaders = {};
  SHADER_FILES.forEach((f, i) => { shaders[f] = new TextDecoder().decode(srcs[i]); });
  const f = parseContainer(face, 'face.bin');
  Object.assign(f.arrays, parseContainer(shapes, 'shapes.bin').arrays);
  for (const k of ['base', 'attr', 'index', 'adj_range', 'adj_tris', 'delta_start', 'delta_vertex', 'delta_xyz']) {
    if (!f.arrays[k]) throw new AssetError(`face.bin / shapes.bin: no array ${k}; not drawn`);
  }
  const V = f.meta.nverts, ds = f.arrays.delta_start, nd = f.arrays.delta_vertex.length;
  if (f.arrays.base.length !== 4 * V || f.arrays.attr.length !== 8 * V || ds.length !== f.meta.nshapes + 1 ||
      ds[ds.length - 1] !== nd || f.arrays.delta_xyz.length !== 3 * nd) {
    throw new AssetError('face.bin / shapes.bin: array sizes disagree with the header; not drawn');
  }
  for (let i = 0; i < nd; i++) if (f.arrays.delta_vertex[i] >= V) throw new AssetError(`shapes.bin: delta vertex ${f.arrays.delta_vertex[i]} >= ${V}; not drawn`);
  for (const x of f.arrays.index) if (x >= V) throw new AssetError(`face.bin: index ${x} >= ${V} vertices; not drawn`);
  return { face: f, lut: parseContainer(lut, 'lut.bin'),
    subject: parseContainer(subj, 'subject.bin'), shaders, subjectUrl: man.subject.url };
}

// ---- camera (render/src/camera.c rnd__camera_make, rnd__model_view; arkit.c head matrix) ----

function mul(a, b) {
  const r = new Float32Array(16);
  for (let c = 0; c < 4; c++) for (let rr = 0; rr < 4; rr++) {
    let s = 0;
    for (let k = 0; k < 4; k++) s = Math.fround(s + Math.fround(a[k * 4 + rr] * b[c * 4 + k]));
    r[c * 4 + rr] = s;
  }
  return r;
}

function headMatrix(ypr) {
  const NECK = [0, -0.09, -0.03];
  const [cy, sy, cp, sp, cr, sr] = [Math.cos(ypr[0]), Math.sin(ypr[0]), Math.cos(ypr[1]), Math.sin(ypr[1]), Math.cos(ypr[2]), Math.sin(ypr[2])];
  const r = [cy * cr + sy * sp * sr, cp * sr, -sy * cr + cy * sp * sr, -cy * sr + sy * sp * cr, cp * cr, sy * sr + cy * sp * cr, sy * cp, -sp, cy * cp];
  const m = new Float32Array(16);
  for (let c = 0; c < 3; c++) for (let rr = 0; rr < 3; rr++) m[c * 4 + rr] = r[c * 3 + rr];
  m[15] = 1;
  for (let rr = 0; rr < 3; rr++) m[12 + rr] = NECK[rr] - (r[rr] * NECK[0] + r[3 + rr] * NECK[1] + r[6 + rr] * NECK[2]);
  return m;
}

// One head, no chart: what `blush render` does with --yaw/--pitch/--distance.
export function camera(meta, w, h, view) {
  const C = meta.head_centre, [HW, HH] = meta.head_half_w_h_spacing;
  const f32 = Math.fround;
  const aspect = f32(w / h), t = f32(Math.tan(f32(f32(meta.fov_deg * 0.5) * f32(Math.PI) / 180)));
  let d = view.distance || 0;
  if (d <= 0) {
    const dh = f32(HH / t), dw = f32(HW / f32(t * aspect));
    d = f32(Math.max(dh, dw) + 0.11);
  }
  const yaw = (view.yaw || 0) * Math.PI / 180, pitch = (view.pitch || 0) * Math.PI / 180;
  const eye = [C[0] + d * Math.sin(yaw) * Math.cos(pitch), C[1] + d * Math.sin(pitch), C[2] + d * Math.cos(yaw) * Math.cos(pitch)];
  const f = [C[0] - eye[0], C[1] - eye[1], C[2] - eye[2]];
  const fl = Math.hypot(...f); for (let i = 0; i < 3; i++) f[i] /= fl;
  const s = [-f[2], 0, f[0]]; // f x (0, 1, 0)
  const sl = Math.hypot(...s); for (let i = 0; i < 3; i++) s[i] /= sl;
  const u = [s[1] * f[2] - s[2] * f[1], s[2] * f[0] - s[0] * f[2], s[0] * f[1] - s[1] * f[0]];
  const v = new Float32Array([s[0], u[0], -f[0], 0, s[1], u[1], -f[1], 0, s[2], u[2], -f[2], 0,
    -(s[0] * eye[0] + s[1] * eye[1] + s[2] * eye[2]), -(u[0] * eye[0] + u[1] * eye[1] + u[2] * eye[2]),
    f[0] * eye[0] + f[1] * eye[1] + f[2] * eye[2], 1]);
  const n = 0.02, fa = d + 2 + 0.5 * 1 * meta.head_half_w_h_spacing[2];
  const p = new Float32Array(16);
  p[0] = 1 / (t * aspect); p[5] = 1 / t; p[10] = -(fa + n) / (fa - n); p[11] = -1; p[14] = -2 * fa * n / (fa - n);
  const model = new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]);
  const pose = headMatrix(view.headYpr || [0, 0, 0]);
  const mv = mul(v, mul(model, pose));
  return { view: v, proj: p, mv, focal: 0.5 * h / t };
}

// ---- the rig on the CPU (rig/src/state.c, face/src/expressions.c, arkit.c, render/src/subject_gpu.c) ----

// state: { weights: [[name, w]...], globalScale, curves: Float32Array(61) | null }
export function resolve(subjMeta, faceMeta, state) {
  let sum = 0;
  for (const [, w] of state.weights) sum += w;
  const norm = sum > 1 ? 1 / sum : 1;
  const active = [];
  for (const [name, w] of state.weights) {
    if (w === 0) continue;
    const i = subjMeta.bases.indexOf(name);
    if (i >= 0) active.push([i, Math.fround(w * norm)]);
  }
  const shapes = new Float32Array(faceMeta.nshapes);
  if (state.curves) {
    faceMeta.arkit.forEach((e, c) => { const v = state.curves[c]; if (v) for (const s of e.shapes) shapes[s] = v; });
  } else {
    for (const [name, w] of state.weights) {
      if (w === 0) continue;
      const terms = faceMeta.expressions[name];
      if (!terms) continue;
      for (const [shape, tw] of Object.entries(terms)) {
        const k = faceMeta.shape_names.indexOf(shape);
        if (k >= 0) shapes[k] = Math.fround(shapes[k] + Math.fround(Math.fround(w * norm) * tw));
      }
    }
    for (let k = 0; k < shapes.length; k++) if (shapes[k] > 1) shapes[k] = 1;
  }
  return { g: state.globalScale, active, shapes };
}

// ---- GL ----

function compile(gl, type, src, name) {
  const sh = gl.createShader(type);
  gl.shaderSource(sh, src);
  gl.compileShader(sh);
  if (!gl.getShaderParameter(sh, gl.COMPILE_STATUS) && !gl.isContextLost()) {
    throw new Error(`${name}: ${gl.getShaderInfoLog(sh)}`);
  }
  return sh;
}
function program(gl, vs, fs, name, tf) {
  const p = gl.createProgram();
  gl.attachShader(p, compile(gl, gl.VERTEX_SHADER, vs, name + ' (vertex)'));
  gl.attachShader(p, compile(gl, gl.FRAGMENT_SHADER, fs, name + ' (fragment)'));
  if (tf) gl.transformFeedbackVaryings(p, tf, gl.INTERLEAVED_ATTRIBS);
  gl.linkProgram(p);
  if (!gl.getProgramParameter(p, gl.LINK_STATUS) && !gl.isContextLost()) throw new Error(`${name}: ${gl.getProgramInfoLog(p)}`);
  p.loc = {};
  return p;
}
function U(gl, p, name) {
  if (!(name in p.loc)) p.loc[name] = gl.getUniformLocation(p, name);
  return p.loc[name];
}
function tex2d(gl, ifmt, w, h, fmt, type, data, filter) {
  const t = gl.createTexture();
  gl.bindTexture(gl.TEXTURE_2D, t);
  gl.texImage2D(gl.TEXTURE_2D, 0, ifmt, w, h, 0, fmt, type, data);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, filter);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, filter);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE);
  gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
  return t;
}
// A "buffer texture": n texels of c channels in rows of BUF_W.
function bufTex(gl, data, n, kind) {
  const rows = Math.max(1, Math.ceil(n / BUF_W));
  const C = data.length / n;
  const full = new data.constructor(rows * BUF_W * C);
  full.set(data);
  const F = {
    f4: [gl.RGBA32F, gl.RGBA, gl.FLOAT], i2: [gl.RG32I, gl.RG_INTEGER, gl.INT], i4: [gl.RGBA32I, gl.RGBA_INTEGER, gl.INT],
  }[kind];
  return tex2d(gl, F[0], BUF_W, rows, F[1], F[2], full, gl.NEAREST);
}

export class GlRenderer {
  constructor(canvas, assets) {
    this.canvas = canvas;
    this.assets = assets;
    this.stats = { frames: 0, frameMs: 0, fps: 0 };
    canvas.addEventListener('webglcontextlost', (e) => { e.preventDefault(); this.lost = true; this.ready = false; });
    canvas.addEventListener('webglcontextrestored', () => {
      this.lost = false;
      this.contextRestores = (this.contextRestores || 0) + 1;
      this.init(); // every GL object again, from the assets still held
      if (this.onRestored) this.onRestored();
    });
    this.init();
  }

  init() {
    const gl = this.canvas.getContext('webgl2', { antialias: false, alpha: false, depth: false, preserveDrawingBuffer: true });
    if (!gl) throw new Error('no WebGL2');
    if (!gl.getExtension('EXT_color_buffer_float')) throw new Error('WebGL2 without EXT_color_buffer_float (float render targets)');
    this.gl = gl;
    const { face, lut, subject, shaders } = this.assets;
    const fm = face.meta, sm = subject.meta;
    const S = (f) => PRELUDE + shaders[f];
    this.pBlend = program(gl, S('blend.vert.glsl'), FS_NONE, 'blend', ['v_pos']);
    this.pNormals = program(gl, S('normals.vert.glsl'), FS_NONE, 'normals', ['v_nrm']);
    this.pFace = program(gl, S('face.vert.glsl'), S('face.frag.glsl'), 'face');
    this.pSss = program(gl, S('quad.vert.glsl'), S('sss.frag.glsl'), 'sss');
    this.pComp = program(gl, S('quad.vert.glsl'), S('composite.frag.glsl'), 'composite');
    this.pCover = program(gl, S('quad.vert.glsl'), FS_COVER, 'coverage');
    const V = fm.nverts;
    this.V = V;
    this.rows = Math.ceil(V / BUF_W);
    // Mesh: the same arrays blushd's renderer uploads (face_draw_mesh_build).
    this.tBase = bufTex(gl, face.arrays.base, V, 'f4');
    const S_ = fm.nshapes;
    const dense = new Float32Array((S_ * V + 1) * 4);
    const ds = face.arrays.delta_start, dvx = face.arrays.delta_vertex, dxyz = face.arrays.delta_xyz;
    for (let s = 0; s < S_; s++) {
      for (let k = ds[s]; k < ds[s + 1]; k++) {
        const o = 4 * (s * V + dvx[k]);
        dense[o] = dxyz[3 * k]; dense[o + 1] = dxyz[3 * k + 1]; dense[o + 2] = dxyz[3 * k + 2];
      }
    }
    this.tDeltas = bufTex(gl, dense, S_ * V + 1, 'f4');
    this.tRange = bufTex(gl, face.arrays.adj_range, V, 'i2');
    this.tTris = bufTex(gl, face.arrays.adj_tris, face.arrays.adj_tris.length / 4, 'i4');
    this.tfBuf = [0, 1, 2].map(() => {
      const b = gl.createBuffer();
      gl.bindBuffer(gl.ARRAY_BUFFER, b);
      gl.bufferData(gl.ARRAY_BUFFER, this.rows * BUF_W * 16, gl.DYNAMIC_COPY);
      return b;
    });
    gl.bindBuffer(gl.ARRAY_BUFFER, null);
    this.tPos = [0, 1].map(() => tex2d(gl, gl.RGBA32F, BUF_W, this.rows, gl.RGBA, gl.FLOAT, null, gl.NEAREST));
    this.tNrm = tex2d(gl, gl.RGBA32F, BUF_W, this.rows, gl.RGBA, gl.FLOAT, null, gl.NEAREST);
    this.tf = gl.createTransformFeedback();
    this.vaoEmpty = gl.createVertexArray();
    this.vao = gl.createVertexArray();
    gl.bindVertexArray(this.vao);
    const vb = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, vb);
    gl.bufferData(gl.ARRAY_BUFFER, face.arrays.attr, gl.STATIC_DRAW);
    gl.enableVertexAttribArray(0); gl.vertexAttribPointer(0, 2, gl.FLOAT, false, 32, 0);
    gl.enableVertexAttribArray(1); gl.vertexAttribPointer(1, 4, gl.FLOAT, false, 32, 8);
    gl.enableVertexAttribArray(2); gl.vertexAttribPointer(2, 2, gl.FLOAT, false, 32, 24);
    this.bsv = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, this.bsv);
    gl.bufferData(gl.ARRAY_BUFFER, V * 16, gl.DYNAMIC_DRAW);
    gl.enableVertexAttribArray(3); gl.vertexAttribPointer(3, 4, gl.FLOAT, false, 16, 0);
    const eb = gl.createBuffer();
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, eb);
    gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, face.arrays.index, gl.STATIC_DRAW);
    gl.bindVertexArray(null);
    // Subject and LUT.
    const W = sm.width, H = sm.height, n = W * H;
    const hnh0 = new Uint16Array(2 * n);
    const hn = subject.arrays.hn, h0 = subject.arrays.h0;
    for (let i = 0; i < n; i++) { hnh0[2 * i] = hn[i]; hnh0[2 * i + 1] = h0[i]; }
    this.tHnH0 = tex2d(gl, gl.RG16F, W, H, gl.RG, gl.HALF_FLOAT, hnh0, gl.LINEAR);
    this.tCm = subject.arrays.cm ? tex2d(gl, gl.R16F, W, H, gl.RED, gl.HALF_FLOAT, subject.arrays.cm, gl.LINEAR)
      : tex2d(gl, gl.R16F, 1, 1, gl.RED, gl.HALF_FLOAT, new Uint16Array(1), gl.NEAREST);
    this.tLut = tex2d(gl, gl.RGB16F, lut.meta.size, lut.meta.size, gl.RGB, gl.HALF_FLOAT, lut.arrays.rgb, gl.LINEAR);
    this.tZero = tex2d(gl, gl.RG16F, 1, 1, gl.RG, gl.HALF_FLOAT, new Uint16Array(2), gl.NEAREST);
    this.db = sm.bases.map((b) => halves(subject.arrays['db_' + b]));
    this.dsc = sm.bases.map((b) => halves(subject.arrays['ds_' + b]));
    this.skinUv = new Float32Array(fm.nskin * 2);
    for (let i = 0; i < fm.nskin; i++) { this.skinUv[2 * i] = face.arrays.attr[8 * i]; this.skinUv[2 * i + 1] = face.arrays.attr[8 * i + 1]; }
    this.fw = 0; this.fh = 0;
    this.basisKey = null;
    this.ready = true;
  }

  targets(w, h) {
    if (this.fw === w && this.fh === h) return;
    const gl = this.gl;
    this.fw = w; this.fh = h;
    const rb = (fmt) => { const r = gl.createRenderbuffer(); gl.bindRenderbuffer(gl.RENDERBUFFER, r); gl.renderbufferStorageMultisample(gl.RENDERBUFFER, 4, fmt, w, h); return r; };
    this.fboMs = gl.createFramebuffer();
    gl.bindFramebuffer(gl.FRAMEBUFFER, this.fboMs);
    for (let i = 0; i < 3; i++) gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0 + i, gl.RENDERBUFFER, rb(gl.RGBA16F));
    gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.DEPTH_ATTACHMENT, gl.RENDERBUFFER, rb(gl.DEPTH_COMPONENT24));
    const st = gl.checkFramebufferStatus(gl.FRAMEBUFFER);
    if (st !== gl.FRAMEBUFFER_COMPLETE) throw new Error(`4-sample G buffer incomplete (0x${st.toString(16)})`);
    const t = (filter) => tex2d(gl, gl.RGBA16F, w, h, gl.RGBA, gl.HALF_FLOAT, null, filter);
    const fbo = (texs) => {
      const f = gl.createFramebuffer();
      gl.bindFramebuffer(gl.FRAMEBUFFER, f);
      texs.forEach((x, i) => gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0 + i, gl.TEXTURE_2D, x, 0));
      gl.drawBuffers(texs.map((_, i) => gl.COLOR_ATTACHMENT0 + i));
      return f;
    };
    this.tBlit = [t(gl.NEAREST), t(gl.NEAREST), t(gl.NEAREST)];
    this.fboBlit = this.tBlit.map((x) => fbo([x]));
    this.tG = [t(gl.LINEAR), t(gl.NEAREST), t(gl.NEAREST)];
    this.fboG = fbo(this.tG);
    this.tTmp = t(gl.LINEAR); this.fboTmp = fbo([this.tTmp]);
    this.tD2 = t(gl.NEAREST); this.fboD2 = fbo([this.tD2]);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
  }

  // The basis sum and its per-vertex samples (render/src/subject_gpu.c rnd__upload_basis, vertex_basis).
  basis(rs) {
    const key = JSON.stringify(rs.active);
    if (key === this.basisKey) return;
    this.basisKey = key;
    const sm = this.assets.subject.meta, bw = sm.basis_width, bh = sm.basis_height, n = bw * bh;
    const rg = new Float32Array(2 * n);
    for (const [bi, w] of rs.active) {
      const db = this.db[bi], ds = this.dsc[bi];
      for (let k = 0; k < n; k++) { rg[2 * k] = Math.fround(rg[2 * k] + Math.fround(w * db[k])); rg[2 * k + 1] = Math.fround(rg[2 * k + 1] + Math.fround(w * ds[k])); }
    }
    let mb = 0, ms = 0;
    for (let k = 0; k < n; k++) { mb += rg[2 * k]; ms += rg[2 * k + 1]; }
    this.bMean = mb / n; this.sMean = ms / n;
    const at = (u, v, out) => {
      const x = u * bw - 0.5, y = v * bh - 0.5, fx0 = Math.floor(x), fy0 = Math.floor(y), fx = x - fx0, fy = y - fy0;
      const cl = (a, m) => (a < 0 ? 0 : a >= m ? m - 1 : a);
      const x0 = cl(fx0, bw), x1 = cl(fx0 + 1, bw), y0 = cl(fy0, bh), y1 = cl(fy0 + 1, bh);
      for (let k = 0; k < 2; k++) {
        const a = rg[2 * (y0 * bw + x0) + k], b = rg[2 * (y0 * bw + x1) + k], c = rg[2 * (y1 * bw + x0) + k], d = rg[2 * (y1 * bw + x1) + k];
        const top = a + fx * (b - a), bot = c + fx * (d - c);
        out[k] = top + fy * (bot - top);
      }
    };
    const V = this.V, t = new Float32Array(V * 4), du = 1 / bw, dv = 1 / bh;
    const f = [0, 0], up = [0, 0], um = [0, 0], vp = [0, 0], vm = [0, 0];
    const nskin = this.assets.face.meta.nskin;
    for (let i = 0; i < nskin; i++) {
      const u = this.skinUv[2 * i], v = this.skinUv[2 * i + 1];
      at(u, v, f); at(u + du, v, up); at(u - du, v, um); at(u, v + dv, vp); at(u, v - dv, vm);
      const gu = (up[0] - um[0]) / (2 * du), gv = (vp[0] - vm[0]) / (2 * dv);
      t[4 * i] = f[0] - 0.5 * (gu * u + gv * v); t[4 * i + 1] = f[1]; t[4 * i + 2] = 0.5 * gu; t[4 * i + 3] = 0.5 * gv;
    }
    const gl = this.gl;
    gl.bindBuffer(gl.ARRAY_BUFFER, this.bsv);
    gl.bufferSubData(gl.ARRAY_BUFFER, 0, t);
    gl.bindBuffer(gl.ARRAY_BUFFER, null);
  }

  // One transform-feedback pass of prog into tfBuf[bi], copied into tex.
  feedback(prog, bi, tex) {
    const gl = this.gl;
    gl.bindVertexArray(this.vaoEmpty);
    gl.enable(gl.RASTERIZER_DISCARD);
    gl.bindTransformFeedback(gl.TRANSFORM_FEEDBACK, this.tf);
    gl.bindBufferBase(gl.TRANSFORM_FEEDBACK_BUFFER, 0, this.tfBuf[bi]);
    gl.beginTransformFeedback(gl.POINTS);
    gl.drawArrays(gl.POINTS, 0, this.V);
    gl.endTransformFeedback();
    gl.bindBufferBase(gl.TRANSFORM_FEEDBACK_BUFFER, 0, null);
    gl.bindTransformFeedback(gl.TRANSFORM_FEEDBACK, null);
    gl.disable(gl.RASTERIZER_DISCARD);
    gl.bindBuffer(gl.PIXEL_UNPACK_BUFFER, this.tfBuf[bi]);
    gl.bindTexture(gl.TEXTURE_2D, tex);
    gl.texSubImage2D(gl.TEXTURE_2D, 0, 0, 0, BUF_W, this.rows, gl.RGBA, gl.FLOAT, 0);
    gl.bindBuffer(gl.PIXEL_UNPACK_BUFFER, null);
  }

  bind(p, name, unit, tex) {
    const gl = this.gl;
    gl.activeTexture(gl.TEXTURE0 + unit);
    gl.bindTexture(gl.TEXTURE_2D, tex);
    gl.uniform1i(U(gl, p, name), unit);
  }

  // state as resolve() takes it; view {yaw, pitch, distance, headYpr}.
  draw(state, view = {}) {
    if (!this.ready || this.gl.isContextLost()) return false;
    const t0 = performance.now();
    const gl = this.gl, fm = this.assets.face.meta, sm = this.assets.subject.meta;
    // this.profile: per-step times (each step waited for), for measuring.
    const prof = this.profile ? {} : null;
    let tp = t0;
    const mark = (k) => {
      if (!prof) return;
      // gl.finish does not wait in Chrome; a 1-pixel read does.
      if (!this.syncFbo) {
        this.syncFbo = gl.createFramebuffer();
        gl.bindFramebuffer(gl.FRAMEBUFFER, this.syncFbo);
        gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D,
          tex2d(gl, gl.RGBA8, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, null, gl.NEAREST), 0);
      }
      const fb = gl.getParameter(gl.FRAMEBUFFER_BINDING);
      gl.bindFramebuffer(gl.FRAMEBUFFER, this.syncFbo);
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));
      gl.bindFramebuffer(gl.FRAMEBUFFER, fb);
      const t = performance.now(); prof[k] = t - tp; tp = t;
    };
    const w = this.canvas.width, h = this.canvas.height;
    this.targets(w, h);
    const rs = resolve(sm, fm, state);
    const cam = camera(fm, w, h, view);
    // Blend shapes.
    const active = [];
    for (let s = 0; s < rs.shapes.length; s++) if (rs.shapes[s] !== 0) active.push(s);
    let pos = this.tBase;
    gl.useProgram(this.pBlend);
    gl.uniform1i(U(gl, this.pBlend, 'u_nverts'), this.V);
    for (let first = 0, k = 0; first < active.length; first += 64, k ^= 1) {
      const ids = active.slice(first, first + 64);
      gl.uniform1i(U(gl, this.pBlend, 'u_count'), ids.length);
      gl.uniform1iv(U(gl, this.pBlend, 'u_shape'), new Int32Array(64).map((_, i) => ids[i] || 0));
      gl.uniform1fv(U(gl, this.pBlend, 'u_weight'), new Float32Array(64).map((_, i) => (i < ids.length ? rs.shapes[ids[i]] : 0)));
      this.bind(this.pBlend, 'u_src', 0, pos);
      this.bind(this.pBlend, 'u_deltas', 1, this.tDeltas);
      this.feedback(this.pBlend, k, this.tPos[k]);
      pos = this.tPos[k];
    }
    gl.useProgram(this.pNormals);
    this.bind(this.pNormals, 'u_pos', 0, pos);
    gl.activeTexture(gl.TEXTURE1); gl.bindTexture(gl.TEXTURE_2D, this.tRange); gl.uniform1i(U(gl, this.pNormals, 'u_adj_range'), 1);
    gl.activeTexture(gl.TEXTURE2); gl.bindTexture(gl.TEXTURE_2D, this.tTris); gl.uniform1i(U(gl, this.pNormals, 'u_adj_tris'), 2);
    this.feedback(this.pNormals, 2, this.tNrm);
    mark('blend+normals');
    this.basis(rs);
    mark('basis');
    // G pass.
    gl.bindFramebuffer(gl.FRAMEBUFFER, this.fboMs);
    gl.drawBuffers([gl.COLOR_ATTACHMENT0, gl.COLOR_ATTACHMENT1, gl.COLOR_ATTACHMENT2]);
    gl.viewport(0, 0, w, h);
    gl.clearColor(0, 0, 0, 0);
    gl.clearDepth(1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.enable(gl.DEPTH_TEST);
    gl.depthFunc(gl.LESS);
    const p = this.pFace;
    gl.useProgram(p);
    gl.uniformMatrix4fv(U(gl, p, 'u_proj'), false, cam.proj);
    gl.uniformMatrix4fv(U(gl, p, 'u_model_view'), false, cam.mv);
    gl.uniform3fv(U(gl, p, 'u_light_dir'), fm.light_dir);
    gl.uniform3fv(U(gl, p, 'u_light_col'), fm.light_col);
    gl.uniform3fv(U(gl, p, 'u_sky'), fm.sky);
    gl.uniform3fv(U(gl, p, 'u_ground'), fm.ground);
    gl.uniform3fv(U(gl, p, 'u_up'), [cam.view[4], cam.view[5], cam.view[6]]);
    gl.uniform3fv(U(gl, p, 'u_mat'), fm.mat);
    gl.uniform4fv(U(gl, p, 'u_eye_c'), fm.eye_c);
    gl.uniform4fv(U(gl, p, 'u_eye_g'), fm.eye_g);
    gl.uniform3fv(U(gl, p, 'u_iris'), fm.iris);
    gl.uniform3fv(U(gl, p, 'u_pupil'), fm.pupil);
    gl.uniform1i(U(gl, p, 'u_spec'), 1);
    gl.uniform1f(U(gl, p, 'u_g'), rs.g);
    gl.uniform4f(U(gl, p, 'u_back'), sm.hn_mean, sm.cm_mean, this.bMean, sm.h0_mean * this.sMean);
    this.bind(p, 'u_hnh0', 0, this.tHnH0);
    this.bind(p, 'u_cm', 2, this.tCm);
    this.bind(p, 'u_lut', 3, this.tLut);
    this.bind(p, 'u_basis', 4, this.tZero);
    this.bind(p, 'u_rest', 8, this.tBase);
    this.bind(p, 'u_pos', 7, pos);
    this.bind(p, 'u_nrm', 6, this.tNrm);
    gl.bindVertexArray(this.vao);
    gl.enable(gl.CULL_FACE);
    for (const side of [gl.BACK, gl.FRONT]) {
      gl.cullFace(side);
      gl.drawElements(gl.TRIANGLES, fm.nidx, gl.UNSIGNED_INT, 0);
    }
    gl.disable(gl.CULL_FACE);
    gl.disable(gl.DEPTH_TEST);
    mark('gpass');
    // Resolve: blit each target, then the mean over covered samples.
    gl.bindFramebuffer(gl.READ_FRAMEBUFFER, this.fboMs);
    for (let i = 0; i < 3; i++) {
      gl.readBuffer(gl.COLOR_ATTACHMENT0 + i);
      gl.bindFramebuffer(gl.DRAW_FRAMEBUFFER, this.fboBlit[i]);
      gl.blitFramebuffer(0, 0, w, h, 0, 0, w, h, gl.COLOR_BUFFER_BIT, gl.NEAREST);
    }
    gl.bindFramebuffer(gl.READ_FRAMEBUFFER, null);
    gl.bindVertexArray(this.vaoEmpty);
    gl.bindFramebuffer(gl.FRAMEBUFFER, this.fboG);
    gl.useProgram(this.pCover);
    this.bind(this.pCover, 'u_d', 0, this.tBlit[0]);
    this.bind(this.pCover, 'u_a', 1, this.tBlit[1]);
    this.bind(this.pCover, 'u_s', 2, this.tBlit[2]);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    mark('resolve');
    // SSS.
    const q = this.pSss;
    gl.useProgram(q);
    gl.uniform2f(U(gl, q, 'u_size'), w, h);
    gl.uniform1f(U(gl, q, 'u_focal'), cam.focal);
    gl.uniform1f(U(gl, q, 'u_width'), 1);
    gl.uniform1i(U(gl, q, 'u_n'), fm.sss_taps);
    gl.uniform4fv(U(gl, q, 'u_kernel'), fm.sss_kernel);
    gl.bindFramebuffer(gl.FRAMEBUFFER, this.fboTmp);
    this.bind(q, 'u_src', 0, this.tG[0]);
    gl.uniform2f(U(gl, q, 'u_dir'), 1, 0);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    gl.bindFramebuffer(gl.FRAMEBUFFER, this.fboD2);
    this.bind(q, 'u_src', 0, this.tTmp);
    gl.uniform2f(U(gl, q, 'u_dir'), 0, 1);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    mark('sss');
    // Composite into the canvas.
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    const c = this.pComp;
    gl.useProgram(c);
    this.bind(c, 'u_diffuse', 0, this.tD2);
    this.bind(c, 'u_albedo', 1, this.tG[1]);
    this.bind(c, 'u_spec', 2, this.tG[2]);
    gl.uniform1i(U(gl, c, 'u_use_spec'), 1);
    gl.uniform1f(U(gl, c, 'u_exposure'), 1);
    gl.uniform1i(U(gl, c, 'u_tonemap'), 0);
    gl.uniform1i(U(gl, c, 'u_show'), 0);
    gl.uniform1f(U(gl, c, 'u_f90'), fm.f90);
    gl.uniform3fv(U(gl, c, 'u_bg'), fm.background);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    mark('composite');
    this.lastProfile = prof;
    this.stats.frames++;
    this.stats.frameMs = performance.now() - t0;
    return true;
  }
}
