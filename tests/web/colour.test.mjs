// client/web/colour.js against the C mapping (rig/src/hemo_colour.c): the
// table is written by tests/unit/test_hemo_colour.c (BLUSH_COLOUR_TABLE);
// every colour and every level must be equal.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync } from 'node:fs';
import { level, ramp, LUT, HEMO_LO, HEMO_HI } from '../../client/web/colour.js';
import { f16 } from '../../client/web/wire.js';

const path = process.env.BLUSH_COLOUR_TABLE;

test('C and JavaScript map hemoglobin to the same colours', () => {
  assert.ok(path, 'BLUSH_COLOUR_TABLE must name the C side table');
  const lines = readFileSync(path, 'utf8').trim().split('\n');
  let nl = 0, nh = 0, nv = 0;
  const bad = [];
  for (const line of lines) {
    const f = line.split(' ');
    if (f[0] === 'lut') {
      const i = +f[1], want = [+f[2], +f[3], +f[4]];
      const got = ramp(i), lut = [LUT[3 * i], LUT[3 * i + 1], LUT[3 * i + 2]];
      if (got.join() !== want.join() || lut.join() !== want.join()) bad.push(`lut ${i}: C ${want} JS ${got}`);
      nl++;
    } else if (f[0] === 'half') {
      const got = level(f16(+f[1]), HEMO_LO, HEMO_HI);
      if (got !== +f[2]) bad.push(`half 0x${(+f[1]).toString(16)}: C ${f[2]} JS ${got}`);
      nh++;
    } else if (f[0] === 'val') {
      const got = level(Number(f[1]), Number(f[2]), Number(f[3]));
      if (got !== +f[4]) bad.push(`${f[1]} in ${f[2]}:${f[3]}: C ${f[4]} JS ${got}`);
      nv++;
    }
  }
  assert.equal(nl, 256);
  assert.equal(nh, 65536);
  assert.ok(nv >= 20000, `only ${nv} values`);
  assert.deepEqual(bad.slice(0, 10), [], `${bad.length} differences`);
});
