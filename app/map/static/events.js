// The road events on the map (GET /v1/events): one marker per event in its own pane above the segments,
// a symbol per kind that differs in shape and letter as well as colour (pothole: circle P, bump: triangle
// B, joint: square J), sized by severity; each a focusable button, added, changed and removed as the
// answers of a refresh come in (keyed.js, as the segments).
//
// Each marker is `.event[data-event-id]` with `kind-<kind>` and `sev-<severity>` (the test contract,
// docs/map.md).

import * as L from '../vendor/leaflet/leaflet-src.esm.js';
import { fmt } from './format.js';
import { bindButtons, KeyedLayers } from './keyed.js';

/** The kinds of the contract, each with its symbol. */
export const EVENT_KINDS = [
  { kind: 'pothole', letter: 'P', shape: 'circle' },
  { kind: 'bump', letter: 'B', shape: 'triangle' },
  { kind: 'joint', letter: 'J', shape: 'square' },
];
/** The severity bands of the contract (the amplitude's), each with its symbol's size in px. */
export const SEVERITIES = [
  { severity: 'low', px: 16, range: 'under 25 mm' },
  { severity: 'medium', px: 22, range: '25–50 mm' },
  { severity: 'high', px: 30, range: 'over 50 mm' },
];
const PANE = 'events';
const NS = 'http://www.w3.org/2000/svg';

let eventGroup, markers;

function sizeOf(severity) {
  return (SEVERITIES.find((s) => s.severity === severity) || SEVERITIES[0]).px;
}

/** The symbol of an event of `kind` and `severity` (an SVG of the severity's size; the colours: map.css). */
export function eventSymbol(kind, severity) {
  const k = EVENT_KINDS.find((x) => x.kind === kind) || { kind: 'unknown', letter: '?', shape: 'circle' };
  const px = sizeOf(severity);
  const svg = document.createElementNS(NS, 'svg');
  for (const [a, v] of Object.entries({ class: `event-symbol kind-${k.kind}`, width: px, height: px,
    viewBox: '0 0 20 20', 'aria-hidden': 'true' })) svg.setAttribute(a, v);
  let shape;
  if (k.shape === 'circle') {
    shape = document.createElementNS(NS, 'circle');
    for (const [a, v] of Object.entries({ cx: 10, cy: 10, r: 8.6 })) shape.setAttribute(a, v);
  } else if (k.shape === 'triangle') {
    shape = document.createElementNS(NS, 'path');
    shape.setAttribute('d', 'M10,1.2 L19,18 L1,18 Z');
  } else {
    shape = document.createElementNS(NS, 'rect');
    for (const [a, v] of Object.entries({ x: 1.8, y: 1.8, width: 16.4, height: 16.4 })) shape.setAttribute(a, v);
  }
  shape.setAttribute('class', 'shape');
  const text = document.createElementNS(NS, 'text');
  for (const [a, v] of Object.entries({ x: 10, y: k.shape === 'triangle' ? 15.5 : 14.2, 'text-anchor': 'middle',
    class: 'letter' })) text.setAttribute(a, v);
  text.textContent = k.letter;
  svg.append(shape, text);
  return svg;
}

/** What a screen reader says for an event (the marker is a button: Enter or Space opens the detail). */
function eventLabel(p) {
  return `${p.kind}, ${p.severity}, ${fmt(p.amplitude_m * 1000, 0, ' mm')}, ${p.passes_detected} of `
    + `${p.passes_over} passes`;
}

function iconFor(p) {
  const px = sizeOf(p.severity);
  return L.divIcon({ className: `event kind-${p.kind} sev-${p.severity}`, html: eventSymbol(p.kind, p.severity),
    iconSize: [px, px], iconAnchor: [px / 2, px / 2] });
}

const latLngOf = (f) => [f.geometry.coordinates[1], f.geometry.coordinates[0]];

function mountMarker(layer) {
  const p = layer.feature.properties;
  const el = layer.getElement();
  el.setAttribute('data-event-id', p.event_id);
  el.setAttribute('tabindex', '0');
  el.setAttribute('role', 'button');
  el.setAttribute('aria-label', eventLabel(p));
  el.classList.toggle('selected', markers.isSelected(p.event_id));
}

function updateMarker(layer, was) { // touch the DOM only for what changed
  const p = layer.feature.properties, q = was.properties;
  if (p.kind !== q.kind || p.severity !== q.severity) layer.setIcon(iconFor(p)); // the same element, new classes
  const [lon, lat] = layer.feature.geometry.coordinates;
  if (lon !== was.geometry.coordinates[0] || lat !== was.geometry.coordinates[1]) layer.setLatLng([lat, lon]);
  mountMarker(layer);
}

/** The events' pane (above the segments') and layer group on `m`; `onOpen(event_id)` on a click, Enter or Space. */
export function initEvents(m, { onOpen }) {
  m.createPane(PANE).style.zIndex = 620; // over the segments (450) and Leaflet's markers (600), under tooltips
  eventGroup = L.featureGroup().addTo(m);
  markers = new KeyedLayers({
    group: eventGroup, idOf: (f) => f.properties.event_id, mount: mountMarker, update: updateMarker,
    create: (f) => L.marker(latLngOf(f), { icon: iconFor(f.properties), pane: PANE, keyboard: false,
      bubblingMouseEvents: false, riseOnHover: true }),
    restyle: (layer, selected) => {
      layer.getElement()?.classList.toggle('selected', selected);
      layer.setZIndexOffset(selected ? 1000 : 0);
    },
  });
  eventGroup.on('click', (e) => onOpen(e.layer.feature.properties.event_id));
  bindButtons(m, PANE, (el) => {
    const host = el && el.closest && el.closest('.event[data-event-id]');
    return (host && markers.get(host.dataset.eventId)) || null;
  }, (layer) => onOpen(layer.feature.properties.event_id));
}

/** Draw one page of an answer (a marker already drawn is updated in place); each event_id goes into `seen`. */
export function drawEventPage(features, seen, signal) {
  return markers.drawPage(features, seen, signal);
}

/** Remove the markers whose event_id is not in `seen` (not in the latest answer). */
export function removeStaleEvents(seen) {
  markers.removeStale(seen);
}

/** How many markers are drawn. */
export function eventCount() {
  return markers.count();
}

/** The events drawn now, by event_id (what the export writes). */
export function drawnEvents() {
  return markers.features();
}

/** Mark the marker of `id` selected (null: none), in front of the others. */
export function selectEvent(id) {
  markers.select(id);
}

/** The selected marker's element (null: none selected, or no longer drawn). */
export function selectedEventElement() {
  return markers.selectedElement();
}
