// The filter form (#filters): class check boxes A-H (#cls-A ... #cls-H), minimum passes, updated since,
// and the /v1/segments parameters they stand for; the road events' kind (#ev-kind-pothole, -bump, -joint)
// and severity (#ev-sev-low, -medium, -high) check boxes and the /v1/events parameters. All filtering is
// the server's.

import { CLASSES, classRange } from './iso8608.js';
import { chip } from './format.js';
import { EVENT_KINDS, eventSymbol, SEVERITIES } from './events.js';

const $ = (id) => document.getElementById(id);

/** A ticked check box `id` with `content` after it, in `box`; `onChange()` when it changes. */
function checkbox(box, id, value, content, title, onChange) {
  const label = document.createElement('label');
  label.className = 'class-option';
  label.title = title;
  const cb = document.createElement('input');
  cb.type = 'checkbox';
  cb.id = id;
  cb.value = value;
  cb.checked = true;
  cb.addEventListener('change', () => onChange());
  label.append(cb, ...content);
  box.appendChild(label);
}

/** The values of the ticked boxes `${prefix}${value}` of `values`. */
function ticked(prefix, values) {
  return values.filter((v) => $(`${prefix}${v}`).checked);
}

function selectedClasses() {
  return ticked('cls-', CLASSES.map((c) => c.letter));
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

/**
 * The /v1/events parameters of the kind and severity boxes (all ticked: none sent); `none`: no kind or no
 * severity ticked (nothing to ask for).
 */
export function eventFilterParams() {
  const p = {};
  const kinds = ticked('ev-kind-', EVENT_KINDS.map((k) => k.kind));
  const bands = ticked('ev-sev-', SEVERITIES.map((s) => s.severity));
  if (kinds.length < EVENT_KINDS.length) p.kind = kinds.join(',');
  if (bands.length < SEVERITIES.length) p.severity = bands.join(',');
  return { params: p, none: kinds.length === 0 || bands.length === 0 };
}

/**
 * The class check boxes (after the ISO 8608 table is read) and the events' kind and severity boxes, and
 * `onChange()` on any change of the form.
 */
export function buildFilters(onChange) {
  const box = $('class-filter');
  for (const c of CLASSES) {
    checkbox(box, `cls-${c.letter}`, c.letter, [chip(c.letter)], `Gd(n0) ${classRange(c)} ×10⁻⁶ m³`, onChange);
  }
  for (const k of EVENT_KINDS) {
    checkbox($('event-kind-filter'), `ev-kind-${k.kind}`, k.kind, [eventSymbol(k.kind, 'low'), k.kind], k.kind,
      onChange);
  }
  for (const s of SEVERITIES) {
    checkbox($('event-severity-filter'), `ev-sev-${s.severity}`, s.severity, [s.severity], `amplitude ${s.range}`,
      onChange);
  }
  $('min-passes').addEventListener('change', () => onChange());
  $('updated-since').addEventListener('change', () => onChange());
  $('updated-clear').addEventListener('click', () => { $('updated-since').value = ''; onChange(); });
  $('filters').addEventListener('submit', (e) => { e.preventDefault(); onChange(); });
}
