// A light lat/lon grid with labels, drawn by us so the map reads without a tile server.
// One small SVG in its own pane (between tiles and segments), redrawn after each move: a few tens of
// lines at a "nice" spacing of about 120 px.

import * as L from '../vendor/leaflet/leaflet-src.esm.js';

const NS = 'http://www.w3.org/2000/svg';
const STEPS = [];
for (let e = -5; e <= 1; e++) for (const m of [1, 2, 5]) STEPS.push(m * 10 ** e);

function niceStep(spanDeg, pixels, targetPx = 120) {
  const want = spanDeg / Math.max(1, pixels / targetPx);
  return STEPS.find((s) => s >= want) || 30;
}

function decimals(step) {
  return Math.max(0, Math.ceil(-Math.log10(step) - 1e-9));
}

function label(v, step, pos, neg) {
  const d = decimals(step);
  return `${Math.abs(v).toFixed(d)}°${v >= 0 ? pos : neg}`;
}

export const Graticule = L.Layer.extend({
  options: { pane: 'graticule' },

  onAdd(map) {
    this._svg = document.createElementNS(NS, 'svg');
    this._svg.setAttribute('class', 'graticule leaflet-zoom-hide');
    this._svg.setAttribute('aria-hidden', 'true');
    this.getPane().appendChild(this._svg);
    map.on('moveend zoomend viewreset resize', this._draw, this);
    this._draw();
  },

  onRemove(map) {
    map.off('moveend zoomend viewreset resize', this._draw, this);
    this._svg.remove();
  },

  _draw() {
    const map = this._map, size = map.getSize(), svg = this._svg;
    L.DomUtil.setPosition(svg, map.containerPointToLayerPoint([0, 0]));
    svg.setAttribute('width', size.x);
    svg.setAttribute('height', size.y);
    svg.setAttribute('viewBox', `0 0 ${size.x} ${size.y}`);
    const b = map.getBounds();
    const west = Math.max(-180, b.getWest()), east = Math.min(180, b.getEast());
    const south = Math.max(-85, b.getSouth()), north = Math.min(85, b.getNorth());
    const frag = document.createDocumentFragment();
    const add = (tag, attrs, txt) => {
      const e = document.createElementNS(NS, tag);
      for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
      if (txt !== undefined) e.textContent = txt;
      frag.appendChild(e);
    };
    const lonStep = niceStep(east - west, size.x), latStep = niceStep(north - south, size.y);
    const lat0 = map.getCenter().lat;
    for (let lon = Math.ceil(west / lonStep) * lonStep; lon <= east + 1e-12; lon += lonStep) {
      const x = map.latLngToContainerPoint([lat0, lon]).x.toFixed(1);
      add('line', { x1: x, x2: x, y1: 0, y2: size.y, class: 'gl' });
      if (x > 52) add('text', { x: Number(x) + 3, y: 12, class: 'gt' }, label(lon, lonStep, 'E', 'W')); // clear of the zoom buttons
    }
    const lon0 = map.getCenter().lng;
    for (let lat = Math.ceil(south / latStep) * latStep; lat <= north + 1e-12; lat += latStep) {
      const y = map.latLngToContainerPoint([lat, lon0]).y.toFixed(1);
      add('line', { x1: 0, x2: size.x, y1: y, y2: y, class: 'gl' });
      if (y > 96 && y < size.y - 36) add('text', { x: 3, y: Number(y) - 3, class: 'gt' }, label(lat, latStep, 'N', 'S'));
    }
    svg.replaceChildren(frag);
  },
});
