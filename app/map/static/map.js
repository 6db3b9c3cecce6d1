// The fleet engineers' map: road segments of the visible area coloured by ISO 8608 class, filters,
// a detail panel with the pooled PSD, export, and the operators' view. Plain ES modules, no build step;
// Leaflet comes from node_modules (served at /map/vendor/leaflet/). docs/map.md describes it all.
//
// This module puts the page together; each part is its own module: the token form (token.js; the token
// and the API calls: api.js), the ISO 8608 table and palette (iso8608.js), the filters (filters.js), the
// segments on the map (layers.js) and the road events (events.js; both keyed.js), loading them
// (refresh.js), the legend (legend.js), the detail panels (detail.js, eventdetail.js; latest.js), #map's
// state and the status line (status.js), the timings for the benchmark (instrument.js), the grid
// (graticule.js), export (export.js) and the operators' view (ops.js).
//
// Test contract (outside checks rely on it): each drawn segment is an SVG path with class `segment`
// and `data-segment-id`; the detail panel is #segment-detail, its PSD chart [data-chart="psd"]. Each
// drawn road event is an element with class `event` and `data-event-id`; its panel is #event-detail.
// #map carries data-state (loading | ready | error), data-bbox (the bbox last queried), data-count
// (segments drawn), data-event-count (events drawn) and data-generation (completed refreshes). Opened with ?instrument=1, the page sets
// window.roadaheadMap = { perf, stats, map } for the benchmark and the tests (instrument.js).

import * as L from '../vendor/leaflet/leaflet-src.esm.js';
import { adoptFragmentToken, allowTokenPrompt, api, ApiError, clearToken, getToken, onToken, setTokenPrompt, stats }
  from './api.js';
import { loadIsoTable } from './iso8608.js';
import { showTokenState, submitTokenForm, tokenPrompt } from './token.js';
import { buildFilters } from './filters.js';
import { legendControl } from './legend.js';
import { arrowDefs, drawnFeatures, initLayers } from './layers.js';
import { drawnEvents, initEvents } from './events.js';
import { initRefresh, lastDrawn, lastDrawnEvents, refresh, scheduleRefresh } from './refresh.js';
import { closeDetail, initDetail, openDetail } from './detail.js';
import { closeEventDetail, initEventDetail, openEventDetail } from './eventdetail.js';
import { completeRefresh, setMapState, status } from './status.js';
import { expose } from './instrument.js';
import { Graticule } from './graticule.js';
import { download, EVENT_COLUMNS, toCsv, toGeoJson } from './export.js';
import * as ops from './ops.js';

const $ = (id) => document.getElementById(id);
/** Arrowheads (the direction of travel) from this zoom on, where a ~100 m segment is long enough. */
const ARROW_MIN_ZOOM = 15;

let map;

// ----------------------------------------------------------------------------- export
/** Export what is drawn: `what` 'segments' or 'events', `kind` 'geojson' or 'csv'. */
function exportAs(what, kind) {
  const drawn = what === 'events' ? lastDrawnEvents() : lastDrawn();
  if ($('map').dataset.state !== 'ready' || !drawn) return; // the buttons are disabled then too
  const feats = what === 'events' ? drawnEvents() : drawnFeatures();
  const meta = { ...drawn, exported_at: new Date().toISOString() };
  const csv = what === 'events' ? { columns: EVENT_COLUMNS, point: true } : {};
  const name = kind === 'csv' ? download(toCsv(feats, csv), 'csv', 'text/csv', what)
    : download(toGeoJson(feats, meta), 'geojson', 'application/geo+json', what);
  status(`exported ${feats.length} ${what === 'events' ? 'road events' : 'segments'} to ${name}`);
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
  const tableRead = loadIsoTable(); // on its way while the map is set up
  ops.init();

  // one world: no zooming out past it, no panning off it (the API's bbox is WGS84 without wrapping)
  map = L.map('map', { zoomControl: true, preferCanvas: false, minZoom: 2, maxZoom: 19,
    maxBounds: [[-90, -180], [90, 180]], maxBoundsViscosity: 1, worldCopyJump: false });
  map.createPane('graticule').style.zIndex = 350;
  new Graticule().addTo(map);
  L.control.scale({ metric: true, imperial: false, maxWidth: 160 }).addTo(map);
  // one panel at a time: a segment's closes an event's and the other way round
  initLayers(map, { onOpen: (id) => { closeEventDetail(); openDetail(id); } });
  initEvents(map, { onOpen: (id) => { closeDetail(); openEventDetail(id); } });
  initRefresh(map);
  initDetail();
  initEventDetail();
  expose({ stats, map });

  await tableRead; // the classes of the filters, the legend and the lines: nothing below runs without them
  buildFilters(() => scheduleRefresh(0));
  arrowDefs();
  legendControl().addTo(map);
  const zoomClass = () => $('map').classList.toggle('arrows', map.getZoom() >= ARROW_MIN_ZOOM);
  map.on('zoomend', zoomClass);

  $('tab-map').addEventListener('click', () => showTab('map'));
  $('tab-ops').addEventListener('click', () => showTab('ops'));
  $('token-change').addEventListener('click', async () => {
    allowTokenPrompt(); // even after the form was closed without a token
    clearToken();
    await start();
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
  $('export-geojson').addEventListener('click', () => exportAs('segments', 'geojson'));
  $('export-csv').addEventListener('click', () => exportAs('segments', 'csv'));
  $('export-events-geojson').addEventListener('click', () => exportAs('events', 'geojson'));
  $('export-events-csv').addEventListener('click', () => exportAs('events', 'csv'));

  const view = readView();
  if (view) map.setView([view.lat, view.lon], view.zoom);
  else map.setView([20, 0], 2);
  zoomClass();
  await start(!view);
  map.on('moveend', () => { writeView(); scheduleRefresh(); });
}

/** Check the token (/map/session: role and data extent), open where the data is, and load. */
async function start(fit = false) {
  ops.setRole(null); // until the session says otherwise: no admin actions
  try {
    const s = await api('/map/session');
    ops.setRole(s.role);
    showTokenState(getToken(), s.role);
    if (fit && s.bbox) {
      const [w, so, e, n] = s.bbox;
      map.fitBounds([[so, w], [n, e]], { padding: [24, 24], maxZoom: 16, animate: false });
    }
  } catch (e) {
    if (e instanceof ApiError && e.status === 401 && !getToken()) { // the form was closed without a token
      completeRefresh('error');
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
