// The page's own timings of its refreshes (perf), for benchmarks/bench_map.py and the browser tests.
//
// They are kept always (a few numbers a refresh) but shown to nobody: only a page opened with
// `?instrument=1` in its URL puts them on window (window.roadaheadMap = { perf, stats, map }, with the
// API call counters and the Leaflet map), so that the benchmark and the tests can read them and drive
// the map. Without the flag the page puts nothing on window.

/**
 * ms from the start of the latest refresh (after the debounce) to the first segment added, to all
 * added, and to the frame after that was painted; *At: the same as performance.now() (ms since
 * navigation start); refreshes: one entry per completed refresh
 * ({ ms, first_ms, segments, pages, painted_ms }).
 */
export const perf = { refreshStart: 0, firstDrawn: null, allDrawn: null, firstAt: null, allAt: null, paintedAt: null,
  refreshes: [] };

/** True when the page was opened with ?instrument=1. */
export function instrumented() {
  return new URLSearchParams(window.location.search).get('instrument') === '1';
}

/** With ?instrument=1: window.roadaheadMap = { perf, ...parts }; else nothing. */
export function expose(parts) {
  if (instrumented()) window.roadaheadMap = { perf, ...parts };
}
