// The hemoglobin colour mapping of docs/MODEL.md section 7: the
// twin of rig/src/hemo_colour.c (rig_hemoglobin_level, rig_hemoglobin_ramp),
// the same arithmetic in the same order, so the viewer and every PNG
// preview give a Chd value the same colour. tests/web/colour.test.mjs holds
// the two equal (test_hemo_colour writes the C side's table).

// Default range: the model's whole Chd range (SKIN_CHD_MAX).
export const HEMO_LO = 0;
export const HEMO_HI = 0.08;

// Black, purple, red, pale yellow: lightness rises all the way.
const STOPS = [[0, 0, 4], [59, 15, 112], [140, 41, 129], [222, 73, 104], [254, 159, 109], [252, 253, 191]];

// 0..255; NaN and values at or below lo are 0.
export function level(chd, lo = HEMO_LO, hi = HEMO_HI) {
  if (!(hi > lo) || !(chd > lo)) return 0;
  const q = ((chd - lo) / (hi - lo)) * 255.0;
  if (q >= 255.0) return 255;
  return Math.floor(q + 0.5);
}

export function ramp(lev) {
  const l = Math.max(0, Math.min(255, lev));
  const x = (l / 255.0) * 5.0;
  const k = Math.min(4, Math.floor(x));
  const f = x - k;
  return [0, 1, 2].map((c) => Math.floor(STOPS[k][c] * (1.0 - f) + STOPS[k + 1][c] * f + 0.5));
}

// The 256 colours, RGB interleaved.
export const LUT = (() => {
  const t = new Uint8Array(256 * 3);
  for (let i = 0; i < 256; i++) t.set(ramp(i), 3 * i);
  return t;
})();
