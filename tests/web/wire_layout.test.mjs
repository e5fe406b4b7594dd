// client/web/wire.js's LAYOUT against the C codec's table: the JSON that
// tests/web/wire_layout_json.c prints from protocol/src/wire_layout.c, in
// $BLUSH_WIRE_LAYOUT (tests/unit/test_wire_js.sh writes it). Every message,
// field, kind, capacity and trailing group must agree, in order.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { readFileSync } from 'node:fs';
import * as W from '../../client/web/wire.js';

const path = process.env.BLUSH_WIRE_LAYOUT;
if (!path) throw new Error('BLUSH_WIRE_LAYOUT is not set: run through ctest test_wire_js');
const c = JSON.parse(readFileSync(path, 'utf8'));

// Differences between two field lists, each naming the message and the
// field path, so a failure says where the tables part.
function diffFields(where, a, b, out) {
  const n = Math.max(a.length, b.length);
  for (let i = 0; i < n; i++) {
    const x = a[i], y = b[i];
    const at = `${where} field ${i + 1}`;
    if (!x) { out.push(`${at}: C has ${y.kind} ${y.name}, wire.js has nothing`); continue; }
    if (!y) { out.push(`${at}: wire.js has ${x.kind} ${x.name}, C has nothing`); continue; }
    for (const k of new Set([...Object.keys(x), ...Object.keys(y)])) {
      if (k === 'of') continue;
      if (JSON.stringify(x[k]) !== JSON.stringify(y[k]))
        out.push(`${at} (${y.name}): ${k} is ${JSON.stringify(x[k])} in wire.js, ${JSON.stringify(y[k])} in C`);
    }
    if (x.of || y.of) diffFields(`${where} ${y.name}[]`, x.of || [], y.of || [], out);
  }
}

export function diffLayouts(js, cTable) {
  const out = [];
  const byType = new Map(js.map((l) => [l.type, l]));
  for (const m of cTable.messages) {
    const l = byType.get(m.type);
    if (!l) { out.push(`${m.name} (type ${m.type}): not in wire.js`); continue; }
    byType.delete(m.type);
    if (l.name !== m.name) out.push(`type ${m.type}: named ${l.name} in wire.js, ${m.name} in C`);
    diffFields(m.name, l.fields, m.fields, out);
  }
  for (const l of byType.values()) out.push(`${l.name} (type ${l.type}): in wire.js only`);
  return out;
}

test('wire.js LAYOUT is the C codec table', () => {
  assert.equal(W.HEADER_SIZE, c.header_size);
  assert.deepEqual(diffLayouts(W.LAYOUT, c), []);
  // Every message type both sides number is in the table.
  assert.deepEqual(Object.values(W.T).sort((a, b) => a - b), c.messages.map((m) => m.type).sort((a, b) => a - b));
});

// The comparison itself can fail: a C table with STATE's two lists swapped
// and SUBSCRIBE's quality widened must be reported by message and field.
test('a changed C table is reported by message and field', () => {
  const planted = JSON.parse(JSON.stringify(c));
  const state = planted.messages.find((m) => m.name === 'STATE');
  const i = state.fields.findIndex((f) => f.name === 'weights');
  [state.fields[i], state.fields[i + 1]] = [state.fields[i + 1], state.fields[i]];
  planted.messages.find((m) => m.name === 'SUBSCRIBE').fields.find((f) => f.name === 'quality').kind = 'u16';
  const d = diffLayouts(W.LAYOUT, planted);
  assert.ok(d.some((s) => s.startsWith('STATE field 5 (curves): name is "weights" in wire.js')), d.join('\n'));
  assert.ok(d.some((s) => s === 'SUBSCRIBE field 7 (quality): kind is "u8" in wire.js, "u16" in C'), d.join('\n'));
});

// The table drives wire.js's codec: a message encoded from it decodes back
// (server messages) and the bytes follow the field list.
test('wire.js encodes and decodes from its LAYOUT', () => {
  const st = W.encodeMessage(W.T.STATE, 3, { stream: 3, stateSeq: 9, tState: 256n, globalScale: 1,
    weights: [['anger', 0.5]], curves: [['jawOpen', 1]], timecodeNs: 7n });
  const m = W.decode(st);
  assert.deepEqual(m.weights, [['anger', 0.5]]);
  assert.equal(m.timecodeNs, 7n);
  const op = W.decode(W.encodeMessage(W.T.OPENED, 1, { handle: 2, subject: 'ann', width: 4, height: 2, bases: ['a', 'b'] }));
  assert.deepEqual(op.bases, ['a', 'b']);
  assert.equal(op.holders, null);
  assert.throws(() => W.setState(1, 1, 1, 1, Array.from({ length: 65 }, (_, k) => [`b${k}`, 0])),
    /SET_STATE: weights lists 65 entries, at most 64/);
  assert.throws(() => W.encodeMessage(W.T.CLOSE, 1, {}), /CLOSE: no value for handle/);
});
