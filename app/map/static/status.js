// What the page says about what it draws: #map's data-state (loading | ready | error) and data-bbox,
// data-count (segments), data-event-count (road events), data-generation (the test contract, docs/map.md),
// and the status line (#status).

const $ = (id) => document.getElementById(id);

/** Refreshes completed (drawn or failed): #map's data-generation. */
let generation = 0;

export function setMapState(state, extra = {}) {
  const el = $('map');
  el.dataset.state = state;
  for (const [k, v] of Object.entries(extra)) el.dataset[k] = String(v);
  // export only what a completed refresh drew (not a half-loaded or failed one)
  for (const id of ['export-geojson', 'export-csv', 'export-events-geojson', 'export-events-csv']) $(id).disabled = state !== 'ready';
}

/** A refresh has completed (`ready` or `error`): the state, `extra` and the next generation. */
export function completeRefresh(state, extra = {}) {
  generation += 1;
  setMapState(state, { ...extra, generation });
}

export function status(text) {
  $('status').textContent = text;
}
