// The segments on the map: one SVG line per segment in its own pane, offset to the right of its
// direction of travel (SegmentLine), added, changed and removed as the answers of a refresh come in;
// the selected one, the hover tooltip and the keyboard (each line is a focusable button).
//
// Each line is `path.segment[data-segment-id]` with `cls-<letter>` (the test contract, docs/map.md).

import * as L from '../vendor/leaflet/leaflet-src.esm.js';
import { CLASSES, classColour, classLine } from './iso8608.js';
import { chip, classKey, fmt, fmtGd } from './format.js';

/** Each line is drawn this many pixels to the right of its direction of travel, so both directions show. */
const OFFSET_PX = 3.5;
/** Segments added per animation frame (the page stays responsive while 10,000 are drawn). */
const ADD_PER_FRAME = 2500;
const PANE = 'segments';

let map, segmentRenderer, segmentGroup, hoverTip;
const layers = new Map(); // segment_id -> layer (layer.feature: the GeoJSON feature)
let selectedId = null;

// Leaflet 1.9's Polyline projects its points in _projectLatlngs; this one shifts them OFFSET_PX to the right
// of the direction of travel (screen y points down: the right-hand normal of (dx, dy) is (-dy, dx)).
const SegmentLine = L.Polyline.extend({
  _projectLatlngs(latlngs, result, projectedBounds) {
    const m = this._map, off = this.options.offsetPx || 0;
    const ring = latlngs.map((ll) => m.latLngToLayerPoint(ll));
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

/**
 * The segments' pane (above the grid's) and layer group on `m`; `onOpen(segment_id)` on a click, Enter
 * or Space on a line.
 */
export function initLayers(m, { onOpen }) {
  map = m;
  map.createPane(PANE).style.zIndex = 450;
  segmentRenderer = L.svg({ pane: PANE, padding: 0.5 });
  segmentGroup = L.featureGroup().addTo(map);
  bindHover(onOpen);
  bindKeyboard(onOpen);
}

/** One arrowhead marker per class (SVG markers take no colour from the line they end), in a hidden SVG. */
export function arrowDefs() {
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
  return `segment, class ${classKey(p.iso_class)}, Gd(n0) ${fmtGd(p.gd_n0_m3)}`;
}

function setClasses(layer, props) {
  const el = layer.getElement();
  if (!el) return;
  el.setAttribute('class', `leaflet-interactive segment cls-${classKey(props.iso_class)}`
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

/**
 * Draw one page of an answer, ADD_PER_FRAME lines a frame (a line already drawn is updated in place);
 * each segment_id goes into `seen`. `afterChunk()` runs after each chunk, before the next frame.
 */
export async function drawPage(features, seen, signal, afterChunk = () => {}) {
  for (let i = 0; i < features.length; i += ADD_PER_FRAME) {
    if (signal.aborted) return;
    for (const f of features.slice(i, i + ADD_PER_FRAME)) {
      seen.add(f.properties.segment_id);
      addFeature(f);
    }
    afterChunk();
    if (i + ADD_PER_FRAME < features.length) await nextFrame();
  }
}

/** Remove the lines whose segment_id is not in `seen` (not in the latest answer). */
export function removeStale(seen) {
  for (const [id, layer] of layers) {
    if (!seen.has(id)) {
      segmentGroup.removeLayer(layer);
      layers.delete(id);
    }
  }
}

/** How many lines are drawn. */
export function drawnCount() {
  return layers.size;
}

/** The features drawn now, by segment_id (what the export writes). */
export function drawnFeatures() {
  return [...layers.values()].map((l) => l.feature)
    .sort((a, b) => (a.properties.segment_id < b.properties.segment_id ? -1 : 1));
}

/** Mark the line of `id` selected (null: none), in front of the others. */
export function select(id) {
  const prev = selectedId && layers.get(selectedId);
  selectedId = id;
  if (prev) setClasses(prev, prev.feature.properties);
  const cur = id && layers.get(id);
  if (cur) {
    setClasses(cur, cur.feature.properties);
    cur.bringToFront();
  }
}

/** The selected line's element (null: none selected, or no longer drawn). */
export function selectedElement() {
  const layer = selectedId && layers.get(selectedId);
  return (layer && layer.getElement()) || null;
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

function bindHover(onOpen) {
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
  segmentGroup.on('click', (e) => onOpen(e.layer.feature.properties.segment_id));
}

/** The keyboard: each segment is a focusable button (Tab), Enter or Space opens its detail. */
function bindKeyboard(onOpen) {
  const pane = map.getPane(PANE);
  const layerOf = (el) => el && el.dataset && el.dataset.segmentId && layers.get(el.dataset.segmentId);
  pane.addEventListener('keydown', (e) => {
    const layer = layerOf(e.target);
    if (!layer || (e.key !== 'Enter' && e.key !== ' ')) return;
    e.preventDefault(); // Space would scroll
    e.stopPropagation(); // not Leaflet's keyboard panning/zooming
    onOpen(layer.feature.properties.segment_id);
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
