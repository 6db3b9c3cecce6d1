// The fleet engineers' map: road segments of the visible area coloured by ISO 8608 class, filters,
// a detail panel with the pooled PSD, export, and the operators' view. Plain ES modules, no build step;
// Leaflet comes from node_modules (served at /map/vendor/leaflet/). docs/map.md describes it all.
//
// Test contract (outside checks rely on it): each drawn segment is an SVG path with class `segment`
// and `data-segment-id`; the detail panel is #segment-detail, its PSD chart [data-chart="psd"].
// #map carries data-state (loading | ready | error), data-bbox (the bbox last queried), data-count
// (segments drawn) and data-generation (completed refreshes).

import * as L from '../vendor/leaflet/leaflet-src.esm.js';
import {
  adoptFragmentToken, allowTokenPrompt, api, ApiError, clearToken, config, getToken, onToken, setTokenPrompt, stats,
} from './api.js';
import { CLASSES, BY_LETTER, classColour, classLine, classRange } from './iso8608.js';
import { psdChart, historyChart } from './charts.js';
import { Graticule } from './graticule.js';
import { download, toCsv, toGeoJson } from './export.js';
import * as ops from './ops.js';

const $ = (id) => document.getElementById(id);
const DEBOUNCE_MS = 250;
/** Each line is drawn this many pixels to the right of its direction of travel, so both directions show. */
const OFFSET_PX = 3.5;
/** Arrowheads (the direction of travel) from this zoom on, where a ~100 m segment is long enough. */
const ARROW_MIN_ZOOM = 15;
/** Segments added per animation frame (the page stays responsive while 10,000 are drawn). */
const ADD_PER_FRAME = 2500;

// Timings for the benchmark (benchmarks/bench_map.py): ms from the start of the latest refresh (after the
// debounce) to the first segment added, to all added, and to the frame after that was painted; *At: the same
// as performance.now() (ms since navigation start).
const perf = { refreshStart: 0, firstDrawn: null, allDrawn: null, firstAt: null, allAt: null, paintedAt: null,
  refreshes: [] };
window.roadaheadMap = { perf, stats }; // read by the benchmark and the tests

// ----------------------------------------------------------------------------- a polyline offset in pixels
// Leaflet 1.9's Polyline projects its points in _projectLatlngs; this one shifts them OFFSET_PX to the right
// of the direction of travel (screen y points down: the right-hand normal of (dx, dy) is (-dy, dx)).
const SegmentLine = L.Polyline.extend({
  _projectLatlngs(latlngs, result, projectedBounds) {
    const map = this._map, off = this.options.offsetPx || 0;
    const ring = latlngs.map((ll) => map.latLngToLayerPoint(ll));
    const out = ring.map((p, i) => {
      if (!off || ring.length < 2) return p;
      const a = ring[Math.max(0, i - 1)], b = ring[Math.min(ring.length - 1, i + 1)];
      const dx = b.x - a.x, dy = b.y - a.y, len = Math.hypot(dx, dy) || 1;
      return L.point(p.x - (dy / len) * off, p.y + (dx / len) * off);
    });
    for (const p of out) projectedBounds.extend(p);
    result.push(out);
  },
});

// ----------------------------------------------------------------------------- formatting
function fmtGd(v) {
  return v === null || v === undefined ? '–' : `${(v * 1e6).toPrecision(3)} ×10⁻⁶ m³`;
}
function fmt(v, digits, unit = '') {
  return v === null || v === undefined || !Number.isFinite(v) ? '–' : `${v.toFixed(digits)}${unit}`;
}
function fmtTime(t) {
  return t ? t.replace('T', ' ').replace(/\.\d+/, '').replace('Z', ' UTC') : '–';
}
function chip(letter) {
  const s = document.createElement('span');
  s.className = `class-chip cls-${BY_LETTER[letter] ? letter : 'none'}`;
  s.textContent = letter || '?';
  return s;
}

// ----------------------------------------------------------------------------- the token form
/**
 * Open the token form; resolves with the token typed in, rejects (ApiError 401 'no token given') when the
 * form is closed without one. Escape is refused while a token is needed, but the browser closes a modal
 * dialog anyway on a second Escape without a user gesture in between: the promise settles on 'close', so
 * nothing waits for a token forever.
 */
function tokenPrompt(reason) {
  return new Promise((resolve, reject) => {
    const dlg = $('token-dialog'), form = $('token-form'), input = $('token-input');
    $('token-reason').textContent = reason;
    input.value = '';
    let given = null;
    const onSubmit = (e) => {
      e.preventDefault();
      const t = input.value.trim();
      if (!t) return;
      given = t;
      dlg.close();
    };
    const onCancel = (e) => e.preventDefault(); // a token is needed (every Escape, not only the first)
    const onClose = () => {
      form.removeEventListener('submit', onSubmit);
      dlg.removeEventListener('cancel', onCancel);
      dlg.removeEventListener('close', onClose);
      if (given) resolve(given);
      else reject(new ApiError(401, 'no token given'));
    };
    form.addEventListener('submit', onSubmit);
    dlg.addEventListener('cancel', onCancel);
    dlg.addEventListener('close', onClose);
    if (!dlg.open) dlg.showModal();
    input.focus();
  });
}

/** A token from a fragment opened while the form is open is used as if typed in. */
function submitTokenForm(token) {
  const dlg = $('token-dialog');
  if (!dlg.open) return false;
  $('token-input').value = token;
  $('token-form').requestSubmit();
  return true;
}

function showTokenState(token, role) {
  $('token-state').textContent = token ? `token set${role ? ` (${role})` : ''}` : 'no token';
}

// ----------------------------------------------------------------------------- state
let map, segmentRenderer, segmentGroup, hoverTip, cfg;
const layers = new Map(); // segment_id -> layer (layer.feature: the GeoJSON feature)
let selectedId = null;
let refreshTimer = null, controller = null, refreshSeq = 0, generation = 0;
let detailController = null, detailSeq = 0;
let role = null;
/** What the drawn layers are the answer to: the bbox and filters of the last completed refresh (export). */
let drawnMeta = null;

function setMapState(state, extra = {}) {
  const el = $('map');
  el.dataset.state = state;
  for (const [k, v] of Object.entries(extra)) el.dataset[k] = String(v);
  // export only what a completed refresh drew (not a half-loaded or failed one)
  for (const id of ['export-geojson', 'export-csv']) $(id).disabled = state !== 'ready';
}

function status(text) {
  $('status').textContent = text;
}

// ----------------------------------------------------------------------------- filters
function selectedClasses() {
  return CLASSES.map((c) => c.letter).filter((l) => $(`cls-${l}`).checked);
}

function filterParams() {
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

function buildFilters() {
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
    cb.addEventListener('change', () => scheduleRefresh(0));
    label.append(cb, chip(c.letter));
    box.appendChild(label);
  }
  $('min-passes').addEventListener('change', () => scheduleRefresh(0));
  $('updated-since').addEventListener('change', () => scheduleRefresh(0));
  $('updated-clear').addEventListener('click', () => { $('updated-since').value = ''; scheduleRefresh(0); });
  $('filters').addEventListener('submit', (e) => { e.preventDefault(); scheduleRefresh(0); });
}

// ----------------------------------------------------------------------------- the legend
/** A short line as the map draws a segment of `letter` (colour, width, dash), for the legend. */
function swatch(letter) {
  const NS = 'http://www.w3.org/2000/svg';
  const st = classLine(letter);
  const svg = document.createElementNS(NS, 'svg');
  for (const [k, v] of Object.entries({ class: `swatch-line cls-${letter || 'none'}`, width: 26, height: 9,
    viewBox: '0 0 26 9', 'aria-hidden': 'true' })) svg.setAttribute(k, v);
  const line = document.createElementNS(NS, 'line');
  for (const [k, v] of Object.entries({ x1: 0, y1: 4.5, x2: 26, y2: 4.5, stroke: st.colour, 'stroke-width': st.weight })) {
    line.setAttribute(k, v);
  }
  if (st.dash) line.setAttribute('stroke-dasharray', st.dash);
  svg.appendChild(line);
  return svg;
}

function legendControl() {
  const ctl = L.control({ position: 'bottomright' });
  ctl.onAdd = () => {
    const div = L.DomUtil.create('div', 'legend leaflet-bar');
    const h = document.createElement('div');
    h.className = 'legend-title';
    h.textContent = 'ISO 8608 class, Gd(n0) ×10⁻⁶ m³';
    div.appendChild(h);
    for (const c of [...CLASSES, null]) {
      const row = document.createElement('div');
      row.className = 'legend-row';
      row.dataset.class = c ? c.letter : 'none';
      const t = document.createElement('span');
      t.textContent = c ? `${c.letter}  ${classRange(c)}` : 'no class (not yet fitted)';
      row.append(swatch(c ? c.letter : null), t);
      div.appendChild(row);
    }
    const note = document.createElement('div');
    note.className = 'legend-note';
    note.textContent = 'drawn right of the direction of travel; arrows from zoom 15; F–H wider, G and H dashed';
    div.appendChild(note);
    L.DomEvent.disableClickPropagation(div);
    return div;
  };
  return ctl;
}

// ----------------------------------------------------------------------------- drawing
/** One arrowhead marker per class (SVG markers take no colour from the line they end), in a hidden SVG. */
function arrowDefs() {
  const NS = 'http://www.w3.org/2000/svg';
  const svg = document.createElementNS(NS, 'svg');
  svg.setAttribute('class', 'defs-only');
  svg.setAttribute('aria-hidden', 'true');
  const defs = document.createElementNS(NS, 'defs');
  for (const c of [...CLASSES, { letter: 'none', colour: classColour(null) }]) {
    const m = document.createElementNS(NS, 'marker');
    for (const [k, v] of Object.entries({ id: `ra-arrow-${c.letter}`, viewBox: '0 0 10 10', refX: 9, refY: 5,
      markerWidth: 2.4, markerHeight: 2.4, orient: 'auto', markerUnits: 'strokeWidth' })) m.setAttribute(k, v);
    const path = document.createElementNS(NS, 'path');
    path.setAttribute('d', 'M0,0 L10,5 L0,10 z');
    path.setAttribute('fill', c.colour);
    m.appendChild(path);
    defs.appendChild(m);
  }
  svg.appendChild(defs);
  document.body.appendChild(svg);
}

function styleFor(props) {
  const st = classLine(props.iso_class);
  return { color: st.colour, weight: st.weight, dashArray: st.dash, opacity: 0.95, lineCap: 'butt' };
}

/** What a screen reader says for a segment (the path is a button: Enter or Space opens the detail). */
function segmentLabel(p) {
  return `segment, class ${BY_LETTER[p.iso_class] ? p.iso_class : 'none'}, Gd(n0) ${fmtGd(p.gd_n0_m3)}`;
}

function setClasses(layer, props) {
  const el = layer.getElement();
  if (!el) return;
  el.setAttribute('class', `leaflet-interactive segment cls-${BY_LETTER[props.iso_class] ? props.iso_class : 'none'}`
    + (props.segment_id === selectedId ? ' selected' : ''));
}

function sameLine(a, b) {
  if (a.length !== b.length) return false;
  for (let i = 0; i < a.length; i++) if (a[i][0] !== b[i][0] || a[i][1] !== b[i][1]) return false;
  return true;
}

function addFeature(f) {
  const id = f.properties.segment_id;
  const old = layers.get(id);
  if (old) { // already drawn: touch the DOM only for what changed (a refresh keeps most lines)
    const was = old.feature;
    old.feature = f;
    if (was.properties.iso_class !== f.properties.iso_class) {
      old.setStyle(styleFor(f.properties));
      setClasses(old, f.properties);
    }
    if (was.properties.iso_class !== f.properties.iso_class || was.properties.gd_n0_m3 !== f.properties.gd_n0_m3) {
      old.getElement()?.setAttribute('aria-label', segmentLabel(f.properties));
    }
    if (!sameLine(was.geometry.coordinates, f.geometry.coordinates)) {
      old.setLatLngs(f.geometry.coordinates.map(([lon, lat]) => [lat, lon]));
    }
    return;
  }
  const coords = f.geometry.coordinates.map(([lon, lat]) => [lat, lon]);
  const layer = new SegmentLine(coords, {
    ...styleFor(f.properties), className: 'segment', renderer: segmentRenderer, offsetPx: OFFSET_PX,
    interactive: true, bubblingMouseEvents: false,
  });
  layer.feature = f;
  segmentGroup.addLayer(layer);
  const el = layer.getElement();
  el.setAttribute('data-segment-id', id);
  el.setAttribute('tabindex', '0');
  el.setAttribute('role', 'button');
  el.setAttribute('aria-label', segmentLabel(f.properties));
  setClasses(layer, f.properties);
  layers.set(id, layer);
}

function nextFrame() {
  return new Promise((r) => requestAnimationFrame(() => r()));
}

async function drawPage(features, seen, signal) {
  for (let i = 0; i < features.length; i += ADD_PER_FRAME) {
    if (signal.aborted) return;
    for (const f of features.slice(i, i + ADD_PER_FRAME)) {
      seen.add(f.properties.segment_id);
      addFeature(f);
    }
    if (perf.firstDrawn === null && layers.size) {
      perf.firstAt = performance.now();
      perf.firstDrawn = perf.firstAt - perf.refreshStart;
    }
    if (i + ADD_PER_FRAME < features.length) await nextFrame();
  }
}

function removeStale(seen) {
  for (const [id, layer] of layers) {
    if (!seen.has(id)) {
      segmentGroup.removeLayer(layer);
      layers.delete(id);
    }
  }
}

/** The view as the API's bbox, each edge clamped to [-180, 180] / [-90, 90] (a view past the antimeridian
 * or a pole would otherwise get a 422). */
function viewBbox() {
  const b = map.getBounds();
  const r = (v) => Math.round(v * 1e6) / 1e6;
  const clamp = (v, lim) => Math.min(lim, Math.max(-lim, r(v)));
  const w = clamp(b.getWest(), 180), e = clamp(b.getEast(), 180);
  const s = clamp(b.getSouth(), 90), n = clamp(b.getNorth(), 90);
  return [w, s, e, n].join(',');
}

function scheduleRefresh(delay = DEBOUNCE_MS) {
  clearTimeout(refreshTimer);
  refreshTimer = setTimeout(refresh, delay);
}

async function refresh() {
  const mine = ++refreshSeq;
  if (controller) controller.abort(); // a stale request is dropped
  controller = new AbortController();
  const { signal } = controller;
  const bbox = viewBbox();
  const { params, none } = filterParams();
  perf.refreshStart = performance.now();
  perf.firstDrawn = null;
  perf.allDrawn = null;
  perf.firstAt = perf.allAt = perf.paintedAt = null;
  setMapState('loading', { bbox });
  status('loading…');
  const seen = new Set();
  let pages = 0, capped = false;
  try {
    await loadConfig(); // once, with the token: the paging below and the tile layer
    if (!none) {
      let cursor = null;
      do {
        const q = new URLSearchParams({ bbox, limit: String(cfg.segments_page_limit), ...params });
        if (cursor) q.set('cursor', cursor);
        const doc = await api(`/v1/segments?${q}`, { signal });
        if (signal.aborted || mine !== refreshSeq) return;
        pages += 1;
        await drawPage(doc.features, seen, signal);
        if (signal.aborted || mine !== refreshSeq) return;
        cursor = doc.next_cursor;
        if (cursor) status(`loading… ${seen.size} segments so far`);
        if (seen.size >= cfg.max_segments_drawn && cursor) { capped = true; break; }
      } while (cursor);
    }
    removeStale(seen);
    perf.allAt = performance.now();
    perf.allDrawn = perf.allAt - perf.refreshStart;
    const entry = { ms: perf.allDrawn, first_ms: perf.firstDrawn, segments: layers.size, pages, painted_ms: null };
    perf.refreshes.push(entry);
    requestAnimationFrame(() => requestAnimationFrame(() => { // the frame with them has been painted
      if (mine !== refreshSeq) return;
      perf.paintedAt = performance.now();
      entry.painted_ms = perf.paintedAt - perf.refreshStart;
    }));
    generation += 1;
    drawnMeta = { bbox, filters: params };
    setMapState('ready', { bbox, count: layers.size, generation });
    status(none ? 'no class selected: nothing drawn'
      : `${layers.size} segment${layers.size === 1 ? '' : 's'} in view` + (capped ? ' (the first ' +
        `${layers.size}: zoom in for the rest)` : ''));
  } catch (e) {
    if (e.name === 'AbortError' || signal.aborted || mine !== refreshSeq) return;
    generation += 1;
    setMapState('error', { bbox, generation });
    status(e instanceof ApiError && e.status === 401 && !getToken()
      ? 'no token: "Token…" at the top sets one' : `could not load the segments: ${e.message}`);
  }
}

// ----------------------------------------------------------------------------- hover and click
function tooltipContent(p) {
  const div = document.createElement('div');
  div.className = 'tip';
  const head = document.createElement('div');
  head.append(chip(p.iso_class), document.createTextNode(` class ${p.iso_class || '?'}`));
  div.appendChild(head);
  for (const [k, v] of [['Gd(n0)', fmtGd(p.gd_n0_m3)], ['IRI', fmt(p.iri_m_per_km, 2, ' m/km')],
    ['passes', `${p.passes} (${p.vehicles} vehicle${p.vehicles === 1 ? '' : 's'})`]]) {
    const row = document.createElement('div');
    row.textContent = `${k}: ${v}`;
    div.appendChild(row);
  }
  return div;
}

function bindHover() {
  hoverTip = L.tooltip({ direction: 'top', offset: [0, -6], className: 'segment-tip', opacity: 0.95 });
  segmentGroup.on('mouseover', (e) => {
    hoverTip.setContent(tooltipContent(e.layer.feature.properties)).setLatLng(e.latlng);
    if (!map.hasLayer(hoverTip)) hoverTip.addTo(map);
    e.layer.getElement()?.classList.add('hover');
  });
  segmentGroup.on('mousemove', (e) => hoverTip.setLatLng(e.latlng));
  segmentGroup.on('mouseout', (e) => {
    map.removeLayer(hoverTip);
    e.layer.getElement()?.classList.remove('hover');
  });
  segmentGroup.on('click', (e) => openDetail(e.layer.feature.properties.segment_id));
}

/** The keyboard: each segment is a focusable button (Tab), Enter or Space opens its detail. */
function bindKeyboard() {
  const pane = map.getPane('segments');
  const layerOf = (el) => el && el.dataset && el.dataset.segmentId && layers.get(el.dataset.segmentId);
  pane.addEventListener('keydown', (e) => {
    const layer = layerOf(e.target);
    if (!layer || (e.key !== 'Enter' && e.key !== ' ')) return;
    e.preventDefault(); // Space would scroll
    e.stopPropagation(); // not Leaflet's keyboard panning/zooming
    openDetail(layer.feature.properties.segment_id);
  });
  pane.addEventListener('focusin', (e) => {
    const layer = layerOf(e.target);
    if (!layer) return;
    e.target.classList.add('hover');
    if (!e.target.matches(':focus-visible')) return; // a click focuses it too: no panning then
    const centre = layer.getCenter();
    if (!map.getBounds().contains(centre)) map.panTo(centre, { animate: false }); // Tab onto a line out of view
  });
  pane.addEventListener('focusout', (e) => e.target.classList?.remove('hover'));
  // focus on an element inside the map would scroll its overflow:hidden container: Leaflet positions by
  // transforms and must not be scrolled
  const box = map.getContainer();
  box.addEventListener('scroll', () => { box.scrollTop = 0; box.scrollLeft = 0; });
}

// ----------------------------------------------------------------------------- the detail panel
function prop(dl, name, value) {
  const dt = document.createElement('dt');
  dt.textContent = name;
  const dd = document.createElement('dd');
  if (value instanceof Node) dd.appendChild(value); else dd.textContent = value;
  dl.append(dt, dd);
  return dd;
}

function select(id) {
  const prev = selectedId && layers.get(selectedId);
  selectedId = id;
  if (prev) setClasses(prev, prev.feature.properties);
  const cur = id && layers.get(id);
  if (cur) {
    setClasses(cur, cur.feature.properties);
    cur.bringToFront();
  }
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

async function openDetail(id, { focus = true } = {}) {
  if (detailController) detailController.abort();
  detailController = new AbortController();
  const { signal } = detailController;
  const mine = ++detailSeq; // only the latest click is shown, whatever order the answers come in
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
    if (mine !== detailSeq || signal.aborted) return;
    renderDetail(f);
    panel.dataset.state = 'ready';
  } catch (e) {
    if (e.name === 'AbortError' || mine !== detailSeq) return;
    clearDetail();
    panel.dataset.state = 'error';
    prop($('detail-props'), 'error', e instanceof ApiError && e.status === 404 ? 'segment not found' : e.message);
  }
}

function renderDetail(f) {
  const p = f.properties;
  const c = $('detail-class');
  c.className = `class-chip cls-${BY_LETTER[p.iso_class] ? p.iso_class : 'none'}`;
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

function closeDetail() {
  if (detailController) detailController.abort();
  detailSeq += 1;
  const panel = $('segment-detail');
  const hadFocus = panel.contains(document.activeElement);
  const back = selectedId && layers.get(selectedId);
  panel.hidden = true;
  select(null);
  if (hadFocus && back && back.getElement()) back.getElement().focus({ preventScroll: true }); // back to the line
}

// ----------------------------------------------------------------------------- export
function drawnFeatures() {
  return [...layers.values()].map((l) => l.feature)
    .sort((a, b) => (a.properties.segment_id < b.properties.segment_id ? -1 : 1));
}

function exportAs(kind) {
  if ($('map').dataset.state !== 'ready' || !drawnMeta) return; // the buttons are disabled then too
  const feats = drawnFeatures();
  const meta = { ...drawnMeta, exported_at: new Date().toISOString() };
  const name = kind === 'csv' ? download(toCsv(feats), 'csv', 'text/csv')
    : download(toGeoJson(feats, meta), 'geojson', 'application/geo+json');
  status(`exported ${feats.length} segments to ${name}`);
}

// ----------------------------------------------------------------------------- view in the fragment
function readView() {
  const m = /(?:^|&)view=(\d+(?:\.\d+)?)\/(-?\d+(?:\.\d+)?)\/(-?\d+(?:\.\d+)?)/.exec(window.location.hash.slice(1));
  return m ? { zoom: +m[1], lat: +m[2], lon: +m[3] } : null;
}

function writeView() {
  const c = map.getCenter();
  history.replaceState(history.state, '', `${window.location.pathname}${window.location.search}` +
    `#view=${map.getZoom()}/${c.lat.toFixed(5)}/${c.lng.toFixed(5)}`);
}

// ----------------------------------------------------------------------------- tabs
function showTab(which) {
  const mapTab = which === 'map';
  $('tab-map').setAttribute('aria-selected', String(mapTab));
  $('tab-ops').setAttribute('aria-selected', String(!mapTab));
  $('map-view').hidden = !mapTab;
  $('ops-view').hidden = mapTab;
  if (mapTab) map.invalidateSize();
  else ops.load();
}

// ----------------------------------------------------------------------------- start
async function main() {
  adoptFragmentToken(); // before anything else: the token leaves the address bar at once
  setTokenPrompt(tokenPrompt);
  onToken((t) => showTokenState(t, null));
  showTokenState(getToken(), null);
  buildFilters();
  arrowDefs();
  ops.init();

  // one world: no zooming out past it, no panning off it (the API's bbox is WGS84 without wrapping)
  map = L.map('map', { zoomControl: true, preferCanvas: false, minZoom: 2, maxZoom: 19,
    maxBounds: [[-90, -180], [90, 180]], maxBoundsViscosity: 1, worldCopyJump: false });
  map.createPane('graticule').style.zIndex = 350;
  map.createPane('segments').style.zIndex = 450;
  segmentRenderer = L.svg({ pane: 'segments', padding: 0.5 });
  new Graticule().addTo(map);
  L.control.scale({ metric: true, imperial: false, maxWidth: 160 }).addTo(map);
  legendControl().addTo(map);
  segmentGroup = L.featureGroup().addTo(map);
  window.roadaheadMap.map = map;
  bindHover();
  bindKeyboard();
  const zoomClass = () => $('map').classList.toggle('arrows', map.getZoom() >= ARROW_MIN_ZOOM);
  map.on('zoomend', zoomClass);

  $('tab-map').addEventListener('click', () => showTab('map'));
  $('tab-ops').addEventListener('click', () => showTab('ops'));
  $('token-change').addEventListener('click', async () => {
    allowTokenPrompt(); // even after the form was closed without a token
    clearToken();
    await start();
  });
  $('detail-close').addEventListener('click', closeDetail);
  $('segment-detail').addEventListener('keydown', (e) => {
    if (e.key === 'Escape') { e.preventDefault(); closeDetail(); }
  });
  // a link with #token=... (or #view=...) opened later in this tab: adopt the token, go to the view
  window.addEventListener('hashchange', () => {
    const token = getToken();
    const adopted = adoptFragmentToken(); // removes it from the address bar at once
    const v = readView();
    if (v) map.setView([v.lat, v.lon], v.zoom);
    if (adopted && getToken() !== token) {
      if (!submitTokenForm(getToken())) start();
    }
  });
  $('export-geojson').addEventListener('click', () => exportAs('geojson'));
  $('export-csv').addEventListener('click', () => exportAs('csv'));

  const view = readView();
  if (view) map.setView([view.lat, view.lon], view.zoom);
  else map.setView([20, 0], 2);
  zoomClass();
  await start(!view);
  map.on('moveend', () => { writeView(); scheduleRefresh(); });
}

/**
 * The config, once: it needs a token (the tile URL may carry the tile server's key), so it is read with
 * the first load (after the session). Sets the zoom limit and adds the tile layer. One read shared by
 * overlapping loads; a failed one is tried again by the next load.
 */
let configRead = null;
function loadConfig() {
  if (!configRead) {
    configRead = config().then((c) => {
      cfg = c;
      map.setMaxZoom(cfg.tile_max_zoom || 19);
      if (cfg.tile_url) {
        // no crossOrigin: a plain tile server sends no CORS header, and the page never reads the pixels
        L.tileLayer(cfg.tile_url, { maxZoom: cfg.tile_max_zoom, noWrap: true }).addTo(map);
        $('map').classList.add('with-tiles');
      }
    }, (e) => { configRead = null; throw e; });
  }
  return configRead;
}

/** Check the token (/map/session: role and data extent), open where the data is, and load. */
async function start(fit = false) {
  role = null;
  ops.setRole(null); // until the session says otherwise: no admin actions
  try {
    const s = await api('/map/session');
    role = s.role;
    ops.setRole(role);
    showTokenState(getToken(), role);
    if (fit && s.bbox) {
      const [w, so, e, n] = s.bbox;
      map.fitBounds([[so, w], [n, e]], { padding: [24, 24], maxZoom: 16, animate: false });
    }
  } catch (e) {
    if (e instanceof ApiError && e.status === 401 && !getToken()) { // the form was closed without a token
      generation += 1;
      setMapState('error', { generation });
      status('no token: "Token…" at the top sets one');
      return;
    }
    status(`could not start: ${e.message}`);
  }
  await refresh();
}

main().catch((e) => {
  status(`the map failed to start: ${e.message}`);
  setMapState('error');
});
