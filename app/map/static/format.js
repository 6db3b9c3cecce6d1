// How the page writes Gd(n0), other numbers, times and a class letter (tooltip, detail panel, filters).

import { BY_LETTER } from './iso8608.js';

/** Gd(n0) [m^3] in 10⁻⁶ m³, as ISO 8608 tabulates it; '–' for none. */
export function fmtGd(v) {
  return v === null || v === undefined ? '–' : `${(v * 1e6).toPrecision(3)} ×10⁻⁶ m³`;
}

export function fmt(v, digits, unit = '') {
  return v === null || v === undefined || !Number.isFinite(v) ? '–' : `${v.toFixed(digits)}${unit}`;
}

/** An RFC 3339 UTC time as "YYYY-MM-DD hh:mm:ss UTC". */
export function fmtTime(t) {
  return t ? t.replace('T', ' ').replace(/\.\d+/, '').replace('Z', ' UTC') : '–';
}

/** The class of a letter for CSS (`cls-<letter>`): 'none' for an unknown or missing one. */
export function classKey(letter) {
  return BY_LETTER[letter] ? letter : 'none';
}

/** A class letter in its colour (map.css `.class-chip.cls-<letter>`). */
export function chip(letter) {
  const s = document.createElement('span');
  s.className = `class-chip cls-${classKey(letter)}`;
  s.textContent = letter || '?';
  return s;
}

/** An RFC 3339 time in the browser's local time: "YYYY-MM-DD hh:mm:ss UTC+hh:mm" ('UTC' at offset 0). */
export function fmtLocalTime(t) {
  if (!t) return '–';
  const d = new Date(t);
  if (Number.isNaN(d.getTime())) return t;
  const p2 = (n) => String(n).padStart(2, '0');
  const off = -d.getTimezoneOffset(); // minutes east of UTC
  const zone = off === 0 ? 'UTC'
    : `UTC${off > 0 ? '+' : '-'}${p2(Math.floor(Math.abs(off) / 60))}:${p2(Math.abs(off) % 60)}`;
  return `${d.getFullYear()}-${p2(d.getMonth() + 1)}-${p2(d.getDate())} `
    + `${p2(d.getHours())}:${p2(d.getMinutes())}:${p2(d.getSeconds())} ${zone}`;
}
