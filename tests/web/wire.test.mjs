// client/web/wire.js against vectors written out from docs/PROTOCOL.md
// (no browser: node's own test runner).
import { test } from 'node:test';
import assert from 'node:assert/strict';
import * as W from '../../client/web/wire.js';

const bytes = (h) => Uint8Array.from(h.replace(/\s+/g, '').match(/../g), (x) => parseInt(x, 16));

test('PING id 7 is the worked example of PROTOCOL.md', () => {
  assert.equal(W.hex(W.ping(7, 0x0807060504030201n)), '080000000800000007000000' + '0102030405060708');
});

test('HELLO, OPEN, SET_STATE and SUBSCRIBE bytes', () => {
  assert.equal(W.hex(W.hello(1, 'tk', 'web')),
    '11000000' + '0100' + '0000' + '01000000' + '424c5348' + '0100' + '0000' + '0200746b' + '0300776562');
  assert.equal(W.hex(W.open(2, 'ann', 'stage')), '0c00000003000000020000000300616e6e05007374616765');
  // handle 1, seq 9, scale 1.0, one weight anger = 0.5, ACK flag.
  assert.equal(W.hex(W.setState(3, 1, 9, 1, [['anger', 0.5]], true)),
    '19000000' + '0500' + '0100' + '03000000' + '01000000' + '09000000' + '0000803f' + '0100' + '0500616e676572' + '0000003f');
  assert.equal(W.hex(W.subscribe(4, { handle: 1, content: 3, encoding: 5, width: 256, height: 128, maxFps: 30, quality: 85 })),
    '0d000000' + '0600' + '0000' + '04000000' + '01000000' + '03' + '05' + '0001' + '8000' + '1e00' + '55');
});

test('WELCOME, OPENED, FRAME and ERROR decode', () => {
  const welcome = W.decode(bytes('17000000 8100 0000 01000000 0100 0000 0600 626c75736864 02 00100004 0010 0010 3c00'));
  assert.deepEqual({ ...welcome }, { type: 0x81, flags: 0, id: 1, major: 1, minor: 0, serverName: 'blushd', role: 2,
    maxPayload: 0x04001000, maxWidth: 4096, maxHeight: 4096, maxFps: 60 });
  const opened = W.decode(bytes('19000000 8300 0000 02000000 07000000 0300616e6e 2000 1800 0200 0500616e676572 0100 66'));
  assert.equal(opened.handle, 7);
  assert.deepEqual(opened.bases, ['anger', 'f']);
  const frame = W.decode(bytes('20000000 8500 0000 03000000 03000000 09000000 0100000000000000 0500000000000000 01 02 0100 0100 003c'));
  assert.equal(frame.stream, 3);
  assert.equal(frame.stateSeq, 9);
  assert.equal(frame.tReady - frame.tState, 4n);
  assert.equal(W.f16(frame.data[0] | (frame.data[1] << 8)), 1);
  const err = W.decode(bytes('11000000 8800 0000 01000000 0300 0d00 756e6b6e6f776e20746f6b656e'));
  assert.equal(err.codeName, 'AUTH');
  assert.equal(err.message, 'unknown token');
});

test('bad bytes throw', () => {
  assert.throws(() => W.decode(bytes('0000')), W.WireError);
  assert.throws(() => W.decode(bytes('05000000 8800 0000 01000000 0300 0500')), W.WireError); // str past the end
  assert.throws(() => W.decode(bytes('04000000 8800 0000 01000000 0300')), W.WireError);      // length mismatch
  assert.throws(() => W.decode(bytes('00000000 9900 0000 01000000')), W.WireError);           // unknown type
});

test('half floats', () => {
  assert.equal(W.f16(0x3c00), 1);
  assert.equal(W.f16(0xc000), -2);
  assert.equal(W.f16(0x0001), 2 ** -24);
  assert.equal(W.f16(0x7c00), Infinity);
  assert.ok(Number.isNaN(W.f16(0x7e00)));
});

// Protocol 1.1: the same STATE and SET_CURVES vectors as tests/unit/test_wire.c.
test('STATE decodes and SET_CURVES encodes (1.1)', () => {
  const st = W.decode(bytes('3a000000 8900 0000 03000000  03000000 09000000 0001000000000000 0000803f 0200'
    + ' 0500 616e676572 0000003f  0400 66656172 0000803e  0100 0700 6a61774f70656e 0000803f'));
  assert.equal(st.type, W.T.STATE);
  assert.equal(st.stream, 3);
  assert.equal(st.stateSeq, 9);
  assert.equal(st.tState, 256n);
  assert.equal(st.globalScale, 1);
  assert.deepEqual(st.weights, [['anger', 0.5], ['fear', 0.25]]);
  assert.deepEqual(st.curves, [['jawOpen', 1]]);
  assert.equal(st.timecodeNs, null);
  // 1.2: the same STATE with the trailing timecode, frame 1234 at 60 fps.
  const tc = W.decode(bytes('42000000 8900 0000 03000000  03000000 09000000 0001000000000000 0000803f 0200'
    + ' 0500 616e676572 0000003f  0400 66656172 0000803e  0100 0700 6a61774f70656e 0000803f  ab6ddec904000000'));
  assert.deepEqual(tc.curves, [['jawOpen', 1]]);
  assert.equal(tc.timecodeNs, 20566666667n);
  assert.equal(W.hex(W.setCurves(12, 1, 5, [['jawOpen', 0.5], ['headYaw', -0.25]])),
    '24000000' + '0b00' + '0000' + '0c000000' + '01000000' + '05000000' + '0200'
    + '07006a61774f70656e' + '0000003f' + '070068656164596177' + '000080be');
  assert.equal(W.hex(W.calibrate(3, 1, 1, 2)), '09000000' + '0c00' + '0000' + '03000000' + '01000000' + '01' + '00000040');
  assert.equal(W.CURVES.length, 61);
  assert.equal(W.CURVES[17], 'jawOpen');
  assert.equal(W.CURVES[60], 'rightEyeRoll');
  // A STATE whose curve list runs past the payload.
  assert.throws(() => W.decode(bytes('1a000000 8900 0000 01000000  01000000 00000000 0000000000000000 0000803f 0000 0100')),
    W.WireError);
});
