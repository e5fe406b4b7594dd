// PNG read/write (8-bit RGB/RGBA, no interlace) on node's zlib, and
// CIEDE2000 between two sRGB images, for the comparison of the page's own
// renderer with `blush render` (gl_render.test.mjs).
import { inflateSync, deflateSync } from 'node:zlib';
import { lab, de2000 } from '../../client/web/deltae.js';

export function readPng(buf) {
  if (buf.readUInt32BE(0) !== 0x89504e47) throw new Error('not a PNG');
  let off = 8, w = 0, h = 0, ct = 0;
  const idat = [];
  while (off < buf.length) {
    const len = buf.readUInt32BE(off), type = buf.toString('ascii', off + 4, off + 8);
    const d = buf.subarray(off + 8, off + 8 + len);
    if (type === 'IHDR') {
      w = d.readUInt32BE(0); h = d.readUInt32BE(4); ct = d[9];
      if (d[8] !== 8 || d[12] !== 0 || (ct !== 2 && ct !== 6)) throw new Error('only 8-bit RGB/RGBA PNGs');
    } else if (type === 'IDAT') idat.push(d);
    off += 12 + len;
  }
  const bpp = ct === 6 ? 4 : 3, stride = w * bpp, raw = inflateSync(Buffer.concat(idat));
  const out = new Uint8Array(w * h * 3), prev = new Uint8Array(stride), cur = new Uint8Array(stride);
  for (let y = 0; y < h; y++) {
    const f = raw[y * (stride + 1)], line = raw.subarray(y * (stride + 1) + 1, (y + 1) * (stride + 1));
    for (let x = 0; x < stride; x++) {
      const a = x >= bpp ? cur[x - bpp] : 0, b = prev[x], c = x >= bpp ? prev[x - bpp] : 0;
      let p = line[x];
      if (f === 1) p += a; else if (f === 2) p += b; else if (f === 3) p += (a + b) >> 1;
      else if (f === 4) { const pa = Math.abs(b - c), pb = Math.abs(a - c), pc = Math.abs(a + b - 2 * c); p += pa <= pb && pa <= pc ? a : pb <= pc ? b : c; }
      cur[x] = p & 255;
    }
    for (let x = 0; x < w; x++) for (let k = 0; k < 3; k++) out[(y * w + x) * 3 + k] = cur[x * bpp + k];
    prev.set(cur);
  }
  return { width: w, height: h, rgb: out };
}

const CRC = (() => { const t = new Int32Array(256); for (let n = 0; n < 256; n++) { let c = n; for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1; t[n] = c; } return t; })();
function crc(b) { let c = -1; for (const x of b) c = CRC[(c ^ x) & 255] ^ (c >>> 8); return (c ^ -1) >>> 0; }
export function writePng(w, h, rgb) {
  const raw = Buffer.alloc(h * (w * 3 + 1));
  for (let y = 0; y < h; y++) Buffer.from(rgb.buffer, rgb.byteOffset + y * w * 3, w * 3).copy(raw, y * (w * 3 + 1) + 1);
  const chunk = (type, d) => { const b = Buffer.alloc(12 + d.length); b.writeUInt32BE(d.length, 0); b.write(type, 4, 'ascii'); d.copy(b, 8); b.writeUInt32BE(crc(b.subarray(4, 8 + d.length)), 8 + d.length); return b; };
  const ih = Buffer.alloc(13); ih.writeUInt32BE(w, 0); ih.writeUInt32BE(h, 4); ih[8] = 8; ih[9] = 2;
  return Buffer.concat([Buffer.from([0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a]), chunk('IHDR', ih), chunk('IDAT', deflateSync(raw)), chunk('IEND', Buffer.alloc(0))]);
}

// ΔE2000 per pixel over the face: pixels where either image differs from
// the background colour bg. Returns the stats and a heat map (0 black,
// 5 and above white-hot, outside the face the reference dimmed).
export function compare(a, b, bg) {
  const n = a.width * a.height, des = [], heat = new Uint8Array(n * 3);
  for (let i = 0; i < n; i++) {
    const o = 3 * i;
    const isBg = (p) => Math.abs(p[o] - bg[0]) <= 1 && Math.abs(p[o + 1] - bg[1]) <= 1 && Math.abs(p[o + 2] - bg[2]) <= 1;
    if (isBg(a.rgb) && isBg(b.rgb)) { for (let k = 0; k < 3; k++) heat[o + k] = a.rgb[o + k] >> 2; continue; }
    const d = de2000(lab(a.rgb[o], a.rgb[o + 1], a.rgb[o + 2]), lab(b.rgb[o], b.rgb[o + 1], b.rgb[o + 2]));
    des.push(d);
    const t = Math.min(1, d / 5);
    heat[o] = Math.round(255 * Math.min(1, 2 * t)); heat[o + 1] = Math.round(255 * Math.max(0, 2 * t - 1)); heat[o + 2] = Math.round(64 * (1 - t));
  }
  des.sort((x, y) => x - y);
  const q = (p) => des[Math.min(des.length - 1, Math.floor(p * des.length))];
  return { pixels: des.length, mean: des.reduce((s, x) => s + x, 0) / des.length, p95: q(0.95), p99: q(0.99), max: des[des.length - 1], heat };
}
