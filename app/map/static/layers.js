// The segments on the map: one SVG line per segment in its own pane, offset to the right of its
// direction of travel (SegmentLine), added, changed and removed as the answers of a refresh come in;
// the selected one, the hover tooltip and the keyboard (each line is a focusable button).
//
// Each line is `path.segment[data-segment-id]` with `cls-<letter>` (the test contract, docs/map.md).

import * as L from '../vendor/leaflet/leaflet-src.esm.js';
import { CLASSES, classColour, classLine } from './iso8608.js';
import { chip, classKey, fmt, fmtGd } from './format.js';
import { bindButtons, KeyedLayers } from './keyed.js';

/** Each line is drawn this many pixels to the right of its direction of travel, so both directions show. */
const OFFSET_PX = 3.5;
const PANE = 'segments';

let map, segmentRenderer, segmentGroup, hoverTip, lines;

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
  lines = new KeyedLayers({ group: segmentGroup, idOf: (f) => f.properties.segment_id, create: createLine,
    mount: mountLine, update: updateLine, restyle: (layer, selected) => {
      setClasses(layer, layer.feature.properties);
      if (selected) layer.bringToFront();
    } });
  bindHover(onOpen);
  bindButtons(map, PANE, (el) => (el && el.dataset && el.dataset.segmentId && lines.get(el.dataset.segmentId)) || null,
    (layer) => onOpen(layer.feature.properties.segment_id));
  // focus on an element inside the map would scroll its overflow:hidden container: Leaflet positions by
  // transforms and must not be scrolled
  const box = map.getContainer();
  box.addEventListener('scroll', () => { box.scrollTop = 0; box.scrollLeft = 0; });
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
    + (lines.isSelected(props.segment_id) ? ' selected' : ''));
}

function sameLine(a, b) {
  if (a.length !== b.length) return false;
  for (let i = 0; i < a.length; i++) if (a[i][0] !== b[i][0] || a[i][1] !== b[i][1]) return false;
  return true;
}

function updateLine(layer, was) { // touch the DOM only for what changed
  const f = layer.feature;
  if (was.properties.iso_class !== f.properties.iso_class) {
    layer.setStyle(styleFor(f.properties));
    setClasses(layer, f.properties);
  }
  if (was.properties.iso_class !== f.properties.iso_class || was.properties.gd_n0_m3 !== f.properties.gd_n0_m3) {
    layer.getElement()?.setAttribute('aria-label', segmentLabel(f.properties));
  }
  if (!sameLine(was.geometry.coordinates, f.geometry.coordinates)) {
    layer.setLatLngs(f.geometry.coordinates.map(([lon, lat]) => [lat, lon]));
  }
}

function createLine(f) {
  const coords = f.geometry.coordinates.map(([lon, lat]) => [lat, lon]);
  return new SegmentLine(coords, {
    ...styleFor(f.properties), className: 'segment', renderer: segmentRenderer, offsetPx: OFFSET_PX,
    interactive: true, bubblingMouseEvents: false,
  });
}

function mountLine(layer) {
  const p = layer.feature.properties;
  const el = layer.getElement();
  el.setAttribute('data-segment-id', p.segment_id);
  el.setAttribute('tabindex', '0');
  el.setAttribute('role', 'button');
  el.setAttribute('aria-label', segmentLabel(p));
  setClasses(layer, p);
}

/**
 * Draw one page of an answer (a line already drawn is updated in place); each segment_id goes into `seen`.
 * `afterChunk()` runs after each chunk of lines, before the next frame.
 */
export function drawPage(features, seen, signal, afterChunk) {
  return lines.drawPage(features, seen, signal, afterChunk);
}

/** Remove the lines whose segment_id is not in `seen` (not in the latest answer). */
export function removeStale(seen) {
  lines.removeStale(seen);
}

/** How many lines are drawn. */
export function drawnCount() {
  return lines.count();
}

/** The features drawn now, by segment_id (what the export writes). */
export function drawnFeatures() {
  return lines.features();
}

/** Mark the line of `id` selected (null: none), in front of the others. */
export function select(id) {
  lines.select(id);
}

/** The selected line's element (null: none selected, or no longer drawn). */
export function selectedElement() {
  return lines.selectedElement();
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
