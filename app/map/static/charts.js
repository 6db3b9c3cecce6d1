// Small hand-written SVG charts of the detail panel: the pooled PSD on log-log axes with the ISO 8608
// class bands behind it, and the per-pass Gd(n0) over time. Presentation attributes only (no inline
// style attributes: the page's Content-Security-Policy has no 'unsafe-inline').

import { CLASSES, N0_CYCLES_PER_M, ISO_BAND_CYCLES_PER_M, classColour, shift } from './iso8608.js';

const NS = 'http://www.w3.org/2000/svg';
let clipSeq = 0;

function el(tag, attrs, parent) {
  const e = document.createElementNS(NS, tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v !== undefined && v !== null) e.setAttribute(k, String(v));
  }
  if (parent) parent.appendChild(e);
  return e;
}

function text(parent, x, y, s, attrs) {
  const t = el('text', { x, y, ...attrs }, parent);
  t.textContent = s;
  return t;
}

const SUP = { '-': '⁻', 0: '⁰', 1: '¹', 2: '²', 3: '³', 4: '⁴', 5: '⁵', 6: '⁶', 7: '⁷', 8: '⁸', 9: '⁹' };
/** "10⁻⁶" for a decade exponent. */
export function decade(k) {
  if (k === 0) return '1';
  if (k === 1) return '10';
  return '10' + String(k).split('').map((c) => SUP[c]).join('');
}

/** A log10 axis over [lo, hi] (powers of ten, lo < hi) mapped onto pixels [a, b]. */
function logScale(lo, hi, a, b) {
  const l0 = Math.log10(lo), l1 = Math.log10(hi);
  const f = (v) => a + (Math.log10(v) - l0) / (l1 - l0) * (b - a);
  f.lo = lo; f.hi = hi; f.l0 = l0; f.l1 = l1;
  return f;
}

function finitePositive(xs) {
  return xs.filter((v) => Number.isFinite(v) && v > 0);
}

function frame(parent, W, H, m) {
  const svg = el('svg', { viewBox: `0 0 ${W} ${H}`, width: '100%', role: 'img', class: 'chart' }, null);
  parent.replaceChildren(svg);
  const id = `clip-${++clipSeq}`;
  const defs = el('defs', {}, svg);
  el('rect', { x: m.l, y: m.t, width: W - m.l - m.r, height: H - m.t - m.b }, el('clipPath', { id }, defs));
  const plot = el('g', { 'clip-path': `url(#${id})` }, svg);
  return { svg, plot };
}

function logTicks(svg, scale, axis, { x0, y0, x1, y1 }, label) {
  // decade lines with labels, and the 2..9 minor ticks
  for (let k = Math.ceil(scale.l0 - 1e-9); k <= Math.floor(scale.l1 + 1e-9); k++) {
    const p = scale(10 ** k);
    if (axis === 'x') {
      el('line', { x1: p, x2: p, y1: y0, y2: y1, class: 'grid' }, svg);
      text(svg, p, y1 + 14, decade(k), { 'text-anchor': 'middle', class: 'tick' });
    } else {
      el('line', { x1: x0, x2: x1, y1: p, y2: p, class: 'grid' }, svg);
      text(svg, x0 - 4, p + 4, decade(k), { 'text-anchor': 'end', class: 'tick' });
    }
    for (let j = 2; j <= 9; j++) {
      const v = j * 10 ** k;
      if (v < scale.lo || v > scale.hi) continue;
      const q = scale(v);
      if (axis === 'x') el('line', { x1: q, x2: q, y1: y1, y2: y1 - 3, class: 'minor' }, svg);
      else el('line', { x1: x0, x2: x0 + 3, y1: q, y2: q, class: 'minor' }, svg);
    }
  }
  if (axis === 'x') text(svg, (x0 + x1) / 2, y1 + 28, label, { 'text-anchor': 'middle', class: 'axis-label' });
  else {
    const t = text(svg, 0, 0, label, { 'text-anchor': 'middle', class: 'axis-label' });
    t.setAttribute('transform', `translate(12 ${(y0 + y1) / 2}) rotate(-90)`);
  }
}

/**
 * The pooled PSD of one segment: `psd` {n_cycles_per_m, gd_m3}, `gdN0` the fitted Gd(n0) [m^3],
 * `octaves` [{n_c_cycles_per_m, gd_m3, iso_class}], `band` [n_min, n_max] of the estimate.
 */
export function psdChart(container, { psd, gdN0, octaves = [], band = null }) {
  const W = 380, H = 260, m = { l: 50, r: 20, t: 8, b: 38 };
  const n = (psd && psd.n_cycles_per_m) || [];
  const g = (psd && psd.gd_m3) || [];
  const pts = n.map((v, i) => [v, g[i]]).filter(([a, b]) => a > 0 && b > 0 && Number.isFinite(a) && Number.isFinite(b));
  // x: decades around ISO 8608's band and the data; y: decades around the data (and the fit over x)
  const nAll = finitePositive([...pts.map((p) => p[0]), ...ISO_BAND_CYCLES_PER_M]);
  const xlo = 10 ** Math.floor(Math.log10(Math.min(...nAll))), xhi = 10 ** Math.ceil(Math.log10(Math.max(...nAll)));
  const ys = pts.map((p) => p[1]);
  const [bandLo, bandHi] = ISO_BAND_CYCLES_PER_M;
  if (gdN0 > 0) ys.push(shift(gdN0, Math.max(xlo, bandLo)), shift(gdN0, Math.min(xhi, bandHi)));
  for (const o of octaves) if (o.gd_m3 > 0) ys.push(o.gd_m3);
  const yv = finitePositive(ys);
  let ylo = yv.length ? 10 ** Math.floor(Math.log10(Math.min(...yv)) - 0.3) : 1e-8;
  let yhi = yv.length ? 10 ** Math.ceil(Math.log10(Math.max(...yv)) + 0.3) : 1e-2;
  if (yhi / ylo < 1e3) { ylo /= 10; yhi *= 10; }
  const x = logScale(xlo, xhi, m.l, W - m.r), y = logScale(ylo, yhi, H - m.b, m.t);
  const { svg, plot } = frame(container, W, H, m);
  svg.setAttribute('aria-label', 'pooled displacement PSD with the ISO 8608 class bands');

  // the class bands, Gd(n) = Gd(n0)(n/n0)^-2 between each class's limits; A open below, H above
  const bands = el('g', { class: 'bands' }, plot);
  for (const c of CLASSES) {
    const lo = c.index === 0 ? ylo / 1e6 : c.lower, hi = c.index === 7 ? yhi * 1e6 : c.upper;
    const p = [[xlo, shift(lo, xlo)], [xhi, shift(lo, xhi)], [xhi, shift(hi, xhi)], [xlo, shift(hi, xlo)]];
    el('polygon', {
      points: p.map(([a, b]) => `${x(a).toFixed(1)},${y(b).toFixed(1)}`).join(' '),
      fill: c.colour, 'fill-opacity': 0.22, stroke: c.colour, 'stroke-opacity': 0.5, 'stroke-width': 0.6,
      'data-class': c.letter,
    }, bands);
  }
  // each class letter on its band's geometric-mean line, where it is farthest from the data (ties: right)
  const dataPx = pts.map(([a, b]) => [x(a), y(b)]);
  for (const o of octaves) if (o.gd_m3 > 0) dataPx.push([x(o.n_c_cycles_per_m), y(o.gd_m3)]);
  for (const c of CLASSES) {
    let best = null;
    for (let j = 1; j <= 24; j++) {
      const nx = xhi / (xhi / xlo) ** (j / 25);
      const px = x(nx), py = y(shift(c.mean, nx));
      if (py < m.t + 10 || py > H - m.b - 4 || px > W - m.r - 6 || px < m.l + 6) continue;
      const clear = Math.min(60, ...dataPx.map(([a, b]) => Math.hypot(a - px, b - py)));
      if (!best || clear > best.clear + 1e-9) best = { clear, px, py };
    }
    if (best) text(bands, best.px, best.py + 4, c.letter, { class: 'band-label', 'text-anchor': 'middle' });
  }
  // ISO 8608's band
  el('rect', { x: x(ISO_BAND_CYCLES_PER_M[0]), width: x(ISO_BAND_CYCLES_PER_M[1]) - x(ISO_BAND_CYCLES_PER_M[0]),
    y: m.t, height: H - m.t - m.b, class: 'iso-band' }, plot);
  // the fitted line over the segment's band (else ISO 8608's)
  if (gdN0 > 0) {
    const [a, b] = band && band[0] > 0 && band[1] > band[0] ? band : ISO_BAND_CYCLES_PER_M;
    el('line', { x1: x(a), y1: y(shift(gdN0, a)), x2: x(b), y2: y(shift(gdN0, b)), class: 'fit', 'data-series': 'fit' }, plot);
    el('circle', { cx: x(N0_CYCLES_PER_M), cy: y(gdN0), r: 3.5, class: 'n0' }, plot);
  }
  // the pooled PSD
  if (pts.length) {
    const d = pts.map(([a, b], i) => `${i ? 'L' : 'M'}${x(a).toFixed(1)} ${y(b).toFixed(1)}`).join('');
    el('path', { d, class: 'psd', 'data-series': 'psd', 'data-points': pts.length }, plot);
    const dots = el('g', { class: 'psd-dots' }, plot);
    for (const [a, b] of pts) el('circle', { cx: x(a).toFixed(1), cy: y(b).toFixed(1), r: 1.6 }, dots);
  }
  // octave bands
  const oct = el('g', { class: 'octaves', 'data-series': 'octaves' }, plot);
  for (const o of octaves) {
    if (!(o.gd_m3 > 0)) continue;
    const cx = x(o.n_c_cycles_per_m), cy = y(o.gd_m3);
    el('rect', { x: cx - 3.5, y: cy - 3.5, width: 7, height: 7, fill: classColour(o.iso_class), class: 'octave' }, oct);
  }
  el('rect', { x: m.l, y: m.t, width: W - m.l - m.r, height: H - m.t - m.b, class: 'frame' }, svg);
  logTicks(svg, x, 'x', { x0: m.l, x1: W - m.r, y0: m.t, y1: H - m.b }, 'n  [cycles/m]');
  logTicks(svg, y, 'y', { x0: m.l, x1: W - m.r, y0: H - m.b, y1: m.t }, 'Gd  [m³]');
  if (!pts.length) text(svg, W / 2, H / 2, 'no pooled spectrum yet', { 'text-anchor': 'middle', class: 'empty' });
  return svg;
}

/** Per-pass Gd(n0) over time (`history`, newest first), on log y with the class bands. */
export function historyChart(container, history) {
  const W = 380, H = 150, m = { l: 50, r: 20, t: 8, b: 30 };
  const rows = history.filter((h) => h.gd_n0_m3 > 0 && h.passed_at)
    .map((h) => ({ t: Date.parse(h.passed_at), g: h.gd_n0_m3, c: h.iso_class }))
    .filter((h) => Number.isFinite(h.t));
  if (!rows.length) {
    container.replaceChildren();
    return null;
  }
  let t0 = Math.min(...rows.map((r) => r.t)), t1 = Math.max(...rows.map((r) => r.t));
  const pad = Math.max((t1 - t0) * 0.06, 30 * 60 * 1000);
  t0 -= pad; t1 += pad;
  const gs = rows.map((r) => r.g);
  const ylo = 10 ** Math.floor(Math.log10(Math.min(...gs)) - 0.4), yhi = 10 ** Math.ceil(Math.log10(Math.max(...gs)) + 0.4);
  const x = (t) => m.l + (t - t0) / (t1 - t0) * (W - m.l - m.r);
  const y = logScale(ylo, yhi, H - m.b, m.t);
  const { svg, plot } = frame(container, W, H, m);
  svg.setAttribute('aria-label', 'Gd(n0) of each pass over time');
  for (const c of CLASSES) {
    const lo = c.index === 0 ? ylo / 10 : c.lower, hi = c.index === 7 ? yhi * 10 : c.upper;
    el('rect', { x: m.l, width: W - m.l - m.r, y: y(hi), height: Math.max(0, y(lo) - y(hi)), fill: c.colour,
      'fill-opacity': 0.22 }, plot);
    const mid = y(c.mean);
    if (mid > m.t + 8 && mid < H - m.b - 2) text(plot, W - m.r - 8, mid + 4, c.letter, { class: 'band-label', 'text-anchor': 'middle' });
  }
  const sorted = [...rows].sort((a, b) => a.t - b.t);
  el('path', { d: sorted.map((r, i) => `${i ? 'L' : 'M'}${x(r.t).toFixed(1)} ${y(r.g).toFixed(1)}`).join(''), class: 'history-line' }, plot);
  for (const r of sorted) el('circle', { cx: x(r.t).toFixed(1), cy: y(r.g).toFixed(1), r: 3.2, fill: classColour(r.c), class: 'pass' }, plot);
  el('rect', { x: m.l, y: m.t, width: W - m.l - m.r, height: H - m.t - m.b, class: 'frame' }, svg);
  logTicks(svg, y, 'y', { x0: m.l, x1: W - m.r, y0: H - m.b, y1: m.t }, 'Gd(n0) [m³]');
  const fmt = (t) => new Date(t).toISOString().slice(0, 16).replace('T', ' ');
  text(svg, m.l, H - m.b + 14, fmt(sorted[0].t), { class: 'tick', 'text-anchor': 'start' });
  if (sorted.length > 1) text(svg, W - m.r, H - m.b + 14, fmt(sorted[sorted.length - 1].t), { class: 'tick', 'text-anchor': 'end' });
  text(svg, (m.l + W - m.r) / 2, H - 4, 'pass time (UTC)', { class: 'axis-label', 'text-anchor': 'middle' });
  return svg;
}
