// Export of what the map draws (after the filters) as GeoJSON and CSV, made in the browser (a Blob): the
// segments (a line each: its centre in the CSV) and the road events (a point each).

/** The property columns of the segments' CSV: the v1 segment properties in the contract's order. */
export const PROPERTY_COLUMNS = [
  'segment_id', 'iso_class', 'gd_n0_m3', 'waviness', 'iri_m_per_km', 'heading_deg', 'length_m', 'passes',
  'vehicles', 'confidence', 'n_min_cycles_per_m', 'n_max_cycles_per_m', 'updated_at',
];

/** The property columns of the events' CSV: the v1 road-event properties in the contract's order. */
export const EVENT_COLUMNS = [
  'event_id', 'kind', 'segment_id', 'heading_deg', 'amplitude_m', 'length_m', 'severity', 'passes_detected',
  'passes_over', 'vehicles', 'confidence', 'first_seen', 'last_seen', 'status',
];

/** The point halfway along a LineString ([lon, lat] pairs, planar in degrees: segments are ~100 m). */
export function centre(coords) {
  if (!coords || !coords.length) return [null, null];
  if (coords.length === 1) return coords[0];
  const seg = [];
  let total = 0;
  for (let i = 1; i < coords.length; i++) {
    const d = Math.hypot(coords[i][0] - coords[i - 1][0], coords[i][1] - coords[i - 1][1]);
    seg.push(d);
    total += d;
  }
  let half = total / 2;
  for (let i = 1; i < coords.length; i++) {
    if (half <= seg[i - 1] || i === coords.length - 1) {
      const f = seg[i - 1] > 0 ? Math.min(1, half / seg[i - 1]) : 0;
      return [coords[i - 1][0] + f * (coords[i][0] - coords[i - 1][0]),
        coords[i - 1][1] + f * (coords[i][1] - coords[i - 1][1])];
    }
    half -= seg[i - 1];
  }
  return coords[coords.length - 1];
}

function csvCell(v) {
  if (v === null || v === undefined) return '';
  const s = String(v);
  return /[",\r\n]/.test(s) ? `"${s.replace(/"/g, '""')}"` : s;
}

/**
 * The CSV of `features`: `columns`, then any other property any feature has (in order of appearance), then
 * the position: `centre_lon`, `centre_lat` of a line (the segments, the default) or `lon`, `lat` of a point.
 */
export function toCsv(features, { columns = PROPERTY_COLUMNS, point = false } = {}) {
  const extra = [];
  for (const f of features) {
    for (const k of Object.keys(f.properties || {})) {
      if (!columns.includes(k) && !extra.includes(k)) extra.push(k);
    }
  }
  const cols = [...columns, ...extra];
  const lines = [[...cols, ...(point ? ['lon', 'lat'] : ['centre_lon', 'centre_lat'])].join(',')];
  for (const f of features) {
    const coords = f.geometry && f.geometry.coordinates;
    const [lon, lat] = point ? (coords || [null, null]) : centre(coords);
    const p = f.properties || {};
    lines.push([...cols.map((c) => csvCell(p[c])), csvCell(lon === null ? null : +lon.toFixed(7)),
      csvCell(lat === null ? null : +lat.toFixed(7))].join(','));
  }
  return lines.join('\r\n') + '\r\n';
}

export function toGeoJson(features, meta) {
  return JSON.stringify({ type: 'FeatureCollection', features, roadahead_export: meta }, null, 1);
}

function stamp() {
  return new Date().toISOString().replace(/[-:]/g, '').replace(/\.\d+Z$/, 'Z');
}

/** Start a download of `text` as `roadahead-<what>-<time>.ext` (a Blob URL, revoked afterwards). */
export function download(text, ext, type, what = 'segments') {
  const blob = new Blob([text], { type });
  const url = URL.createObjectURL(blob);
  const a = document.createElement('a');
  a.href = url;
  a.download = `roadahead-${what}-${stamp()}.${ext}`;
  a.rel = 'noopener';
  document.body.appendChild(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 10000);
  return a.download;
}
