// The comparison tools of gl_render.test.mjs checked on their own: CIEDE2000
// against pairs of Sharma, Wu and Dalal's published test data (2005), and
// a PNG written and read back.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { de2000 } from '../../client/web/deltae.js';
import { readPng, writePng, compare } from './png_de.mjs';

test('CIEDE2000 on Sharma et al.\'s pairs', () => {
  const pairs = [
    [[50, 2.6772, -79.7751], [50, 0, -82.7485], 2.0425],
    [[50, 3.1571, -77.2803], [50, 0, -82.7485], 2.8615],
    [[50, -1.3802, -84.2814], [50, 0, -82.7485], 1.0],
    [[50, 0, 0], [50, -1, 2], 2.3669],
    [[50, 2.49, -0.001], [50, -2.49, 0.0011], 7.2195],
    [[60.2574, -34.0099, 36.2677], [60.4626, -34.1751, 39.4387], 1.2644],
    [[22.7233, 20.0904, -46.694], [23.0331, 14.973, -42.5619], 2.0373],
    [[2.0776, 0.0795, -1.135], [0.9033, -0.0636, -0.5514], 0.9082],
  ];
  for (const [a, b, want] of pairs) assert.ok(Math.abs(de2000(a, b) - want) < 1e-4, `${a} ${b}: ${de2000(a, b)} != ${want}`);
});

test('PNG round trip and the face-pixel comparison', () => {
  const w = 7, h = 5, rgb = new Uint8Array(w * h * 3);
  for (let i = 0; i < rgb.length; i++) rgb[i] = (i * 37) & 255;
  const back = readPng(writePng(w, h, rgb));
  assert.equal(back.width, w);
  assert.deepEqual(Array.from(back.rgb), Array.from(rgb));
  const bg = [rgb[0], rgb[1], rgb[2]];
  const same = compare(back, back, bg);
  assert.equal(same.mean, 0);
  const other = { width: w, height: h, rgb: rgb.map((v, i) => (i % 3 === 0 ? Math.min(255, v + 20) : v)) };
  assert.ok(compare(back, other, bg).mean > 1);
});
