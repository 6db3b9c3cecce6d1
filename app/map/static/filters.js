// The filter form (#filters): class check boxes A-H (#cls-A ... #cls-H), minimum passes, updated since;
// and the /v1/segments parameters they stand for. All filtering is the server's.

import { CLASSES, classRange } from './iso8608.js';
import { chip } from './format.js';

const $ = (id) => document.getElementById(id);

function selectedClasses() {
  return CLASSES.map((c) => c.letter).filter((l) => $(`cls-${l}`).checked);
}

/** The query parameters of the form; `none`: no class ticked (nothing to ask for). */
export function filterParams() {
  const p = {};
  const cls = selectedClasses();
  if (cls.length < CLASSES.length) p.iso_class = cls.join(',');
  const mp = parseInt($('min-passes').value, 10);
  if (Number.isFinite(mp) && mp > 0) p.min_passes = String(mp);
  const since = $('updated-since').value;
  if (since) {
    const d = new Date(since); // datetime-local: the browser's local time
    if (!Number.isNaN(d.getTime())) p.updated_since = d.toISOString();
  }
  return { params: p, none: cls.length === 0 };
}

/** The class check boxes (after the ISO 8608 table is read), and `onChange()` on any change of the form. */
export function buildFilters(onChange) {
  const box = $('class-filter');
  for (const c of CLASSES) {
    const label = document.createElement('label');
    label.className = 'class-option';
    label.title = `Gd(n0) ${classRange(c)} ×10⁻⁶ m³`;
    const cb = document.createElement('input');
    cb.type = 'checkbox';
    cb.id = `cls-${c.letter}`;
    cb.value = c.letter;
    cb.checked = true;
    cb.addEventListener('change', () => onChange());
    label.append(cb, chip(c.letter));
    box.appendChild(label);
  }
  $('min-passes').addEventListener('change', () => onChange());
  $('updated-since').addEventListener('change', () => onChange());
  $('updated-clear').addEventListener('click', () => { $('updated-since').value = ''; onChange(); });
  $('filters').addEventListener('submit', (e) => { e.preventDefault(); onChange(); });
}
