// The legend (a Leaflet control, bottom right): each class as the map draws its lines, with its
// Gd(n0) range, and the unclassified ones; then the road events' symbols (kind) and sizes (severity).

import * as L from '../vendor/leaflet/leaflet-src.esm.js';
import { CLASSES, classLine, classRange } from './iso8608.js';
import { EVENT_KINDS, eventSymbol, SEVERITIES } from './events.js';

const NS = 'http://www.w3.org/2000/svg';

/** A short line as the map draws a segment of `letter` (colour, width, dash), for the legend. */
function swatch(letter) {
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

/** The road events' rows: `.legend-event-row[data-event-kind]` per kind, `[data-severity]` per severity. */
function eventRows(div) {
  const h = document.createElement('div');
  h.className = 'legend-title legend-events-title';
  h.textContent = 'Road events (size: severity)';
  div.appendChild(h);
  const row = (key, value, symbol, text) => {
    const r = document.createElement('div');
    r.className = 'legend-event-row';
    r.dataset[key] = value;
    const t = document.createElement('span');
    t.textContent = text;
    r.append(symbol, t);
    div.appendChild(r);
  };
  for (const k of EVENT_KINDS) row('eventKind', k.kind, eventSymbol(k.kind, 'medium'), `${k.letter}  ${k.kind}`);
  for (const s of SEVERITIES) row('severity', s.severity, eventSymbol('pothole', s.severity), `${s.severity}, ${s.range}`);
}

/** The legend control (rows `.legend-row[data-class]`: A-H, then `none`; then the road events'). */
export function legendControl() {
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
    eventRows(div);
    L.DomEvent.disableClickPropagation(div);
    return div;
  };
  return ctl;
}
