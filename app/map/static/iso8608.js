// ISO 8608 road classes A-H and the map's colour for each.
//
// Class limits, Gd(n0) at n0 = 0.1 cycles/m with waviness 2 [m^3]: ISO 8608 as tabulated in
// docs/method.md section 4, the same table as estimator/iso8608.py (ISO8608_CLASSES).
// Class k (A = 0 ... H = 7) has the geometric mean 16e-6 * 4^k and the limits
// 2^(2k+3)e-6 .. 2^(2k+5)e-6; A has no lower and H no upper limit (the nominal ones are kept here
// for drawing the bands).
//
// Colours: viridis (van der Walt and Smith, matplotlib 2015), perceptually uniform, ordered in
// lightness and readable with the common colour-vision deficiencies (and in greyscale), sampled at 8
// even steps over [0, 0.85] of the map and reversed: A (smooth) light yellow-green, H (very rough) dark
// purple, so that on a light map the roughest roads are the most salient. The light end (0.85 to 1,
// the pale yellow) is left out because it does not read on a light background; the lines also get a
// thin dark halo (map.css), and F-H a second cue (classLine). Unclassified segments (iso_class null) are
// grey. See docs/map.md.

export const N0_CYCLES_PER_M = 0.1;
export const WAVINESS = 2;
/** ISO 8608's classification band [cycles/m] (estimator/iso8608.py ISO8608_BAND_CYCLES_PER_M). */
export const ISO_BAND_CYCLES_PER_M = [0.011, 2.83];

const VIRIDIS_0_085_REVERSED = ['#9bd93c', '#52c569', '#24aa83', '#228d8d', '#2d708e', '#3c508b', '#472c7a', '#440154'];

export const CLASSES = 'ABCDEFGH'.split('').map((letter, k) => ({
  letter,
  index: k,
  mean: 16e-6 * 4 ** k,
  lower: 2 ** (2 * k + 3) * 1e-6, // nominal for A (ISO 8608 gives none)
  upper: 2 ** (2 * k + 5) * 1e-6, // nominal for H
  colour: VIRIDIS_0_085_REVERSED[k],
}));

export const BY_LETTER = Object.fromEntries(CLASSES.map((c) => [c.letter, c]));

/** The colour of a class letter; grey for an unknown or missing class. */
export function classColour(letter) {
  return (BY_LETTER[letter] || { colour: '#888888' }).colour;
}

/**
 * How a segment of a class is drawn: its colour, and for the three darkest classes (whose purples are
 * the hardest to tell apart) a second cue: F-H 1.5 px wider, G dashed long, H dashed short. The legend
 * draws the same. `dash` is an SVG stroke-dasharray (null: solid).
 */
export function classLine(letter) {
  const c = BY_LETTER[letter];
  const k = c ? c.index : -1;
  return {
    colour: classColour(letter),
    weight: k >= 5 ? 6.5 : 5,
    dash: letter === 'G' ? '9 3' : letter === 'H' ? '4 2.5' : null,
  };
}

/** A class's Gd at n (the band edges as Gd(n) = Gd(n0) (n/n0)^-2). [m^3] */
export function shift(gdN0, n) {
  return gdN0 * (n / N0_CYCLES_PER_M) ** -WAVINESS;
}

/** "lower-upper" of a class in 1e-6 m^3, as ISO 8608's table writes it. */
export function classRange(c) {
  const lo = c.index === 0 ? '' : `${Math.round(c.lower * 1e6)}`;
  const hi = c.index === 7 ? '' : `${Math.round(c.upper * 1e6)}`;
  if (!lo) return `< ${hi}`;
  if (!hi) return `≥ ${lo}`;
  return `${lo}–${hi}`;
}
