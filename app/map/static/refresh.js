// Loading the view's segments and road events: GET /v1/segments and GET /v1/events for the view's bbox and
// the filters, side by side, each following next_cursor page by page onto its layers (layers.js,
// events.js). On `moveend` (map.js) and a change of the filters a refresh runs after a debounce; it aborts
// the one still running (latest.js: an answer for an earlier view is never drawn), keeps the lines and
// markers still in the answers, adds the new ones and removes the rest. The config (page sizes, caps, tile
// layer) is read with the first refresh.

import * as L from '../vendor/leaflet/leaflet-src.esm.js';
import { ApiError, config, getToken, pages } from './api.js';
import { eventFilterParams, filterParams } from './filters.js';
import { drawnCount, drawPage, removeStale } from './layers.js';
import { drawEventPage, eventCount, removeStaleEvents } from './events.js';
import { perf } from './instrument.js';
import { latestOnly } from './latest.js';
import { completeRefresh, setMapState, status } from './status.js';

const $ = (id) => document.getElementById(id);
const DEBOUNCE_MS = 250;

let map, cfg;
let refreshTimer = null;
const refreshes = latestOnly();
/** What the drawn layers are the answer to: the bbox and filters of the last completed refresh (export). */
let drawnMeta = null, drawnEventsMeta = null;

export function initRefresh(m) {
  map = m;
}

/** The bbox and segment filters of the last completed refresh (null before one). */
export function lastDrawn() {
  return drawnMeta;
}

/** The bbox and event filters of the last completed refresh (null before one). */
export function lastDrawnEvents() {
  return drawnEventsMeta;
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

export function scheduleRefresh(delay = DEBOUNCE_MS) {
  clearTimeout(refreshTimer);
  refreshTimer = setTimeout(refresh, delay);
}

/** Tag an error with what failed to load (the status line names it). */
function failed(what) {
  return (e) => { e.what = e.what || what; throw e; };
}

/** The view's segments, page by page onto the lines, up to the config's cap. */
async function loadSegments(bbox, params, signal, current) {
  const seen = new Set();
  let npages = 0, capped = false;
  const afterChunk = () => {
    if (perf.firstDrawn === null && drawnCount()) {
      perf.firstAt = performance.now();
      perf.firstDrawn = perf.firstAt - perf.refreshStart;
    }
  };
  const q = { bbox, limit: String(cfg.segments_page_limit), ...params };
  for await (const doc of pages('/v1/segments', q, { signal })) {
    if (!current()) return null;
    npages += 1;
    await drawPage(doc.features, seen, signal, afterChunk);
    if (!current()) return null;
    if (doc.next_cursor) status(`loading… ${seen.size} segments so far`);
    if (seen.size >= cfg.max_segments_drawn && doc.next_cursor) { capped = true; break; }
  }
  return { seen, pages: npages, capped };
}

/** The view's road events, page by page onto the markers, up to the config's cap. */
async function loadEvents(bbox, params, signal, current) {
  const seen = new Set();
  let capped = false;
  const q = { bbox, limit: String(cfg.events_page_limit), ...params };
  for await (const doc of pages('/v1/events', q, { signal })) {
    if (!current()) return null;
    await drawEventPage(doc.features, seen, signal);
    if (!current()) return null;
    if (seen.size >= cfg.max_events_drawn && doc.next_cursor) { capped = true; break; }
  }
  return { seen, capped };
}

const plural = (n, one, many) => `${n} ${n === 1 ? one : many}`;

export async function refresh() {
  const { signal, current, abort } = refreshes.start(); // a stale request is dropped
  const bbox = viewBbox();
  const segFilters = filterParams(), evFilters = eventFilterParams();
  perf.refreshStart = performance.now();
  perf.firstDrawn = null;
  perf.allDrawn = null;
  perf.firstAt = perf.allAt = perf.paintedAt = null;
  setMapState('loading', { bbox });
  status('loading…');
  const nothing = { seen: new Set(), pages: 0, capped: false };
  try {
    await loadConfig(); // once, with the token: the paging below and the tile layer
    const [segs, evs] = await Promise.all([
      segFilters.none ? nothing : loadSegments(bbox, segFilters.params, signal, current).catch(failed('segments')),
      evFilters.none ? nothing : loadEvents(bbox, evFilters.params, signal, current).catch(failed('road events')),
    ]);
    if (!segs || !evs || !current()) return;
    removeStale(segs.seen);
    removeStaleEvents(evs.seen);
    const count = drawnCount(), events = eventCount();
    perf.allAt = performance.now();
    perf.allDrawn = perf.allAt - perf.refreshStart;
    const entry = { ms: perf.allDrawn, first_ms: perf.firstDrawn, segments: count, pages: segs.pages,
      painted_ms: null };
    perf.refreshes.push(entry);
    requestAnimationFrame(() => requestAnimationFrame(() => { // the frame with them has been painted
      if (!current()) return;
      perf.paintedAt = performance.now();
      entry.painted_ms = perf.paintedAt - perf.refreshStart;
    }));
    drawnMeta = { bbox, filters: segFilters.params };
    drawnEventsMeta = { bbox, filters: evFilters.params };
    completeRefresh('ready', { bbox, count, eventCount: events });
    const segText = segFilters.none ? 'no class selected: no segments drawn'
      : `${plural(count, 'segment', 'segments')} in view` + (segs.capped ? ` (the first ${count}: zoom in for the rest)` : '');
    const evText = evFilters.none ? 'no event kind or severity selected'
      : plural(events, 'road event', 'road events') + (evs.capped ? ` (the first ${events}: zoom in)` : '');
    status(`${segText}; ${evText}`);
  } catch (e) {
    if (e.name === 'AbortError' || !current()) return;
    abort(); // the other listing, if it is still loading
    completeRefresh('error', { bbox });
    status(e instanceof ApiError && e.status === 401 && !getToken()
      ? 'no token: "Token…" at the top sets one' : `could not load the ${e.what || 'map'}: ${e.message}`);
  }
}
