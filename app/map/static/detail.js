// The detail panel of one segment (#segment-detail): GET /v1/segments/{id}, its class and properties,
// the pooled PSD over the class bands, the octave bands and the passes. Opening a segment first empties
// the panel; with two quick clicks only the latest segment's answer is shown.

import { api, ApiError } from './api.js';
import { historyChart, psdChart } from './charts.js';
import { chip, classKey, fmt, fmtGd, fmtTime } from './format.js';
import { select, selectedElement } from './layers.js';
import { latestOnly } from './latest.js';

const $ = (id) => document.getElementById(id);

const detailRequests = latestOnly();

/** The close button and Escape in the panel. */
export function initDetail() {
  $('detail-close').addEventListener('click', closeDetail);
  $('segment-detail').addEventListener('keydown', (e) => {
    if (e.key === 'Escape') { e.preventDefault(); closeDetail(); }
  });
}

/** A `name: value` row of a panel's property list (`value` a string or a node); its <dd>. */
export function prop(dl, name, value) {
  const dt = document.createElement('dt');
  dt.textContent = name;
  const dd = document.createElement('dd');
  if (value instanceof Node) dd.appendChild(value); else dd.textContent = value;
  dl.append(dt, dd);
  return dd;
}

/** Empty the panel of the previous segment (class chip, properties, charts, tables). */
function clearDetail() {
  const c = $('detail-class');
  c.className = 'class-chip cls-none';
  c.textContent = '?';
  c.dataset.isoClass = '';
  for (const id of ['detail-props', 'detail-psd', 'detail-octaves', 'detail-history-chart', 'detail-history']) {
    $(id).replaceChildren();
  }
}

/** Open the panel on segment `id` (selected on the map); `focus`: the panel takes the focus. */
export async function openDetail(id, { focus = true } = {}) {
  const { signal, current } = detailRequests.start(); // only the latest click is shown, whatever order the answers come in
  const panel = $('segment-detail');
  select(id);
  clearDetail();
  panel.hidden = false;
  panel.dataset.state = 'loading';
  panel.dataset.segmentId = id;
  $('detail-id').textContent = id;
  if (focus) panel.focus();
  try {
    const f = await api(`/v1/segments/${encodeURIComponent(id)}`, { signal });
    if (!current()) return;
    renderDetail(f);
    panel.dataset.state = 'ready';
  } catch (e) {
    if (e.name === 'AbortError' || !current()) return;
    clearDetail();
    panel.dataset.state = 'error';
    prop($('detail-props'), 'error', e instanceof ApiError && e.status === 404 ? 'segment not found' : e.message);
  }
}

function renderDetail(f) {
  const p = f.properties;
  const c = $('detail-class');
  c.className = `class-chip cls-${classKey(p.iso_class)}`;
  c.textContent = p.iso_class || '?';
  c.dataset.isoClass = p.iso_class || '';
  const dl = $('detail-props');
  dl.replaceChildren();
  prop(dl, 'ISO 8608 class', p.iso_class || '–').dataset.field = 'iso_class';
  prop(dl, 'Gd(n0)', p.gd_n0_m3 === null ? '–' : `${p.gd_n0_m3.toExponential(3)} m³ (${fmtGd(p.gd_n0_m3)})`);
  prop(dl, 'waviness w', fmt(p.waviness, 2));
  prop(dl, 'IRI', fmt(p.iri_m_per_km, 2, ' m/km'));
  prop(dl, 'passes / vehicles', `${p.passes} / ${p.vehicles}`);
  prop(dl, 'confidence', fmt(p.confidence, 2));
  prop(dl, 'last update', fmtTime(p.updated_at));
  prop(dl, 'heading, length', `${fmt(p.heading_deg, 1, '°')}, ${fmt(p.length_m, 0, ' m')}`);
  prop(dl, 'band', p.n_min_cycles_per_m ? `${p.n_min_cycles_per_m.toPrecision(2)}–${p.n_max_cycles_per_m.toPrecision(2)} cycles/m` : '–');
  psdChart($('detail-psd'), {
    psd: f.psd, gdN0: p.gd_n0_m3, octaves: f.octave_bands || [],
    band: [p.n_min_cycles_per_m, p.n_max_cycles_per_m],
  });
  const oct = $('detail-octaves');
  oct.replaceChildren();
  for (const o of f.octave_bands || []) {
    const d = document.createElement('span');
    d.className = 'octave-cell';
    const n = o.n_c_cycles_per_m;
    const lab = document.createElement('span');
    lab.className = 'octave-n';
    lab.textContent = n >= 1 ? `${n}` : `1/${Math.round(1 / n)}`;
    d.append(lab, chip(o.iso_class));
    d.title = `n_c = ${n} cycles/m, Gd = ${o.gd_m3.toExponential(2)} m³`;
    oct.appendChild(d);
  }
  if (!(f.octave_bands || []).length) oct.textContent = '–';
  renderHistory(f.history || [], p.passes);
}

function renderHistory(history, passes) {
  historyChart($('detail-history-chart'), history);
  const t = $('detail-history');
  t.replaceChildren();
  const cap = document.createElement('caption');
  cap.textContent = (history.length < passes ? `newest ${history.length} of ${passes} passes`
    : `${history.length} pass${history.length === 1 ? '' : 'es'}`) + '; Gd(n0) in 10⁻⁶ m³, IRI in m/km, speed in m/s';
  t.appendChild(cap);
  const head = t.createTHead().insertRow();
  for (const h of ['time (UTC)', 'class', 'Gd(n0)', 'IRI', 'speed', 'vehicle']) {
    const th = document.createElement('th');
    th.textContent = h;
    head.appendChild(th);
  }
  const body = t.createTBody();
  for (const h of history) {
    const r = body.insertRow();
    r.insertCell().textContent = fmtTime(h.passed_at).replace(' UTC', '');
    r.insertCell().appendChild(chip(h.iso_class));
    r.insertCell().textContent = h.gd_n0_m3 === null ? '–' : (h.gd_n0_m3 * 1e6).toPrecision(3);
    r.insertCell().textContent = fmt(h.iri_m_per_km, 2);
    r.insertCell().textContent = fmt(h.speed_mps, 1);
    const v = r.insertCell();
    v.textContent = h.vehicle_id ? `${h.vehicle_id.slice(0, 8)}…` : '';
    v.title = h.vehicle_id || '';
  }
}

/** Close the panel; the focus goes back to the segment's line when it was in the panel. */
export function closeDetail() {
  detailRequests.cancel();
  const panel = $('segment-detail');
  const hadFocus = panel.contains(document.activeElement);
  const back = selectedElement();
  panel.hidden = true;
  select(null);
  if (hadFocus && back) back.focus({ preventScroll: true }); // back to the line
}
