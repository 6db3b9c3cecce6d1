// ISO 8608 road classes A-H and the map's colour for each.
//
// The classes come from the server, GET /map/iso8608.json (app/map/router.py), which makes them from
// estimator/iso8608.py's constants: the limits and means of Gd(n0) at n0 = 0.1 cycles/m with waviness 2
// [m^3] (docs/method.md section 4), n0, the waviness and ISO 8608's band. The page keeps no copy:
// loadIsoTable() reads it once at start (map.js awaits it before drawing anything); until then CLASSES is
// empty. A has no lower limit (0) and H no upper one (Infinity; null in the JSON).
//
// Colours: viridis (van der Walt and Smith, matplotlib 2015), perceptually uniform, ordered in
// lightness and readable with the common colour-vision deficiencies (and in greyscale), sampled at 8
// even steps over [0, 0.85] of the map and reversed: A (smooth) light yellow-green, H (very rough) dark
// purple, so that on a light map the roughest roads are the most salient. The light end (0.85 to 1,
// the pale yellow) is left out because it does not read on a light background; the lines also get a
// thin dark halo (map.css), and F-H a second cue (classLine). Unclassified segments (iso_class null) are
// grey. See docs/map.md.

const TABLE_URL = '/map/iso8608.json';
/** One colour per class, A first (the palette is the page's; the classes are the server's). */
const VIRIDIS_0_085_REVERSED = ['#9bd93c', '#52c569', '#24aa83', '#228d8d', '#2d708e', '#3c508b', '#472c7a', '#440154'];
const NO_CLASS = { colour: '#888888' };

// Live bindings: set by loadIsoTable(), read by the modules that import them.
/** n0 of Gd(n) = Gd(n0) (n/n0)^-w [cycles/m]. */
export let N0_CYCLES_PER_M = NaN;
/** The waviness w of the classification [-]. */
export let WAVINESS = NaN;
/** ISO 8608's classification band [n_min, n_max] [cycles/m]. */
export let ISO_BAND_CYCLES_PER_M = [NaN, NaN];

/** The classes A-H: { letter, index, lower, mean, upper, colour }, the limits and mean of Gd(n0) [m^3]. */
export const CLASSES = [];
/** CLASSES by letter. */
export const BY_LETTER = {};

let tableRead = null;

/**
 * Read the class table from the server, once (one read shared by every caller; a failed one is tried
 * again by the next call). Resolves when CLASSES, BY_LETTER and the constants above are set.
 */
export function loadIsoTable() {
  if (!tableRead) {
    tableRead = fetchTable().then(setTable).catch((e) => { tableRead = null; throw e; });
  }
  return tableRead;
}

async function fetchTable() {
  // open (no token), from this origin; the request index.html preloads (`as="fetch"`, crossorigin
  // anonymous), so no other option: a request that differs from the preload would be a second one
  const r = await fetch(TABLE_URL, { credentials: 'same-origin' });
  if (!r.ok) throw new Error(`${TABLE_URL}: ${r.status} ${r.statusText}`);
  return r.json();
}

function setTable(t) {
  if (!Array.isArray(t.classes) || t.classes.length !== VIRIDIS_0_085_REVERSED.length) {
    throw new Error(`${TABLE_URL}: ${VIRIDIS_0_085_REVERSED.length} classes expected`);
  }
  N0_CYCLES_PER_M = t.n0_cycles_per_m;
  WAVINESS = t.waviness;
  ISO_BAND_CYCLES_PER_M = [...t.band_cycles_per_m];
  CLASSES.splice(0, CLASSES.length, ...t.classes.map((c, k) => ({
    letter: c.letter,
    index: k,
    mean: c.mean_gd_n0_m3,
    lower: c.lower_gd_n0_m3,
    upper: c.upper_gd_n0_m3 === null ? Infinity : c.upper_gd_n0_m3,
    colour: VIRIDIS_0_085_REVERSED[k],
  })));
  for (const k of Object.keys(BY_LETTER)) delete BY_LETTER[k];
  for (const c of CLASSES) BY_LETTER[c.letter] = c;
}

/** The colour of a class letter; grey for an unknown or missing class. */
export function classColour(letter) {
  return (BY_LETTER[letter] || NO_CLASS).colour;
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

/** A class's Gd at n (the band edges as Gd(n) = Gd(n0) (n/n0)^-w). [m^3] */
export function shift(gdN0, n) {
  return gdN0 * (n / N0_CYCLES_PER_M) ** -WAVINESS;
}

/** "lower-upper" of a class in 1e-6 m^3, as ISO 8608's table writes it (A: "< upper", H: "≥ lower"). */
export function classRange(c) {
  const lo = c.lower > 0 ? `${Math.round(c.lower * 1e6)}` : '';
  const hi = Number.isFinite(c.upper) ? `${Math.round(c.upper * 1e6)}` : '';
  if (!lo) return `< ${hi}`;
  if (!hi) return `≥ ${lo}`;
  return `${lo}–${hi}`;
}
