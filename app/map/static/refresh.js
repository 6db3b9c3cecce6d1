// Loading the view's segments: GET /v1/segments for the view's bbox and the filters, following
// next_cursor page by page onto the layers (layers.js). On `moveend` (map.js) and a change of the filters
// a refresh runs after a debounce; it aborts the one still running (AbortController, and a sequence
// number: an answer for an earlier view is never drawn), keeps the lines still in the answer, adds the new
// ones and removes the rest. The config (page size, cap, tile layer) is read with the first refresh.

import * as L from '../vendor/leaflet/leaflet-src.esm.js';
import { api, ApiError, config, getToken } from './api.js';
import { filterParams } from './filters.js';
import { drawnCount, drawPage, removeStale } from './layers.js';
import { perf } from './instrument.js';
import { completeRefresh, setMapState, status } from './status.js';

const $ = (id) => document.getElementById(id);
const DEBOUNCE_MS = 250;

let map, cfg;
let refreshTimer = null, controller = null, refreshSeq = 0;
/** What the drawn layers are the answer to: the bbox and filters of the last completed refresh (export). */
let drawnMeta = null;

export function initRefresh(m) {
  map = m;
}

/** The bbox and filters of the last completed refresh (null before one). */
export function lastDrawn() {
  return drawnMeta;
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

export async function refresh() {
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
  const afterChunk = () => {
    if (perf.firstDrawn === null && drawnCount()) {
      perf.firstAt = performance.now();
      perf.firstDrawn = perf.firstAt - perf.refreshStart;
    }
  };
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
        await drawPage(doc.features, seen, signal, afterChunk);
        if (signal.aborted || mine !== refreshSeq) return;
        cursor = doc.next_cursor;
        if (cursor) status(`loading… ${seen.size} segments so far`);
        if (seen.size >= cfg.max_segments_drawn && cursor) { capped = true; break; }
      } while (cursor);
    }
    removeStale(seen);
    const count = drawnCount();
    perf.allAt = performance.now();
    perf.allDrawn = perf.allAt - perf.refreshStart;
    const entry = { ms: perf.allDrawn, first_ms: perf.firstDrawn, segments: count, pages, painted_ms: null };
    perf.refreshes.push(entry);
    requestAnimationFrame(() => requestAnimationFrame(() => { // the frame with them has been painted
      if (mine !== refreshSeq) return;
      perf.paintedAt = performance.now();
      entry.painted_ms = perf.paintedAt - perf.refreshStart;
    }));
    drawnMeta = { bbox, filters: params };
    completeRefresh('ready', { bbox, count });
    status(none ? 'no class selected: nothing drawn'
      : `${count} segment${count === 1 ? '' : 's'} in view` + (capped ? ' (the first ' +
        `${count}: zoom in for the rest)` : ''));
  } catch (e) {
    if (e.name === 'AbortError' || signal.aborted || mine !== refreshSeq) return;
    completeRefresh('error', { bbox });
    status(e instanceof ApiError && e.status === 401 && !getToken()
      ? 'no token: "Token…" at the top sets one' : `could not load the segments: ${e.message}`);
  }
}
