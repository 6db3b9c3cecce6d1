#!/usr/bin/env python
"""What the map page (/map) costs in a real Chromium with 10,000 segments in view, next to 1,000 and the raw fetch.

Run from the repository root (after ``make``: Leaflet in node_modules, Debian's chromium)::

    .venv/bin/python benchmarks/bench_map.py                 # ~1 min
    .venv/bin/python benchmarks/bench_map.py --repeats 5 --json /tmp/bench_map.json

What is measured, all in one run:

1. Data: ``build_segments`` of ``tests/factories/network.py`` (as bench_road_ahead.py and the tests): parallel
   straight roads 556 m apart of 100 segments of ~100 m each (classes B-E, a pooled PSD each), into a
   freshly migrated SQLite database. ``--roads`` (100) x 100 = 10,000 segments; the baseline is the same
   with ``--baseline-roads`` (10) = 1,000 segments. A viewer token is made in each database.
2. Server: ``uvicorn app.main:create_app --factory`` as a child process on a loopback port (the same
   ``start_server`` as bench_road_ahead), one per database.
3. Page: headless ``/usr/bin/chromium`` driven by Playwright (1400 x 900 window), ``/map?instrument=1#token=...``
   with no view in the fragment, so the page opens on the bbox of all segments (every one of them in view).
   Each load is a fresh browser context (no cache). From the page's own timings (``window.roadaheadMap.perf``,
   there only with ``?instrument=1``: app/map/static/instrument.js; ms since navigation start): first
   segment added, all added, and the frame after that painted (two requestAnimationFrame). From the
   Resource Timing API: bytes of the segments JSON and of everything, requests. From the Chrome DevTools
   Protocol after a forced garbage collection (``HeapProfiler.collectGarbage``, ``Performance.getMetrics``):
   JS heap used, DOM nodes.
   The median of ``--repeats`` (3) loads is printed.
4. Refresh: with all segments drawn, ``map.panBy`` 300 px north (no animation), and back; zoom in one level
   and out again. Each is ``moveend`` -> 250 ms debounce -> ``GET /v1/segments`` of the new bbox ->
   the diff (keep, add, remove) -> painted. Printed: the refresh from its request to painted, and from
   the input (including the debounce), median of 3. The same moves with the lines' halo filter
   (map.css) switched off, in turn with it on, show what that filter costs.
5. Baselines in the same run: the 1,000-segment page, and the raw call the page makes for 10,000
   (``fetch`` + ``JSON.parse`` in the page, nothing drawn; and the same GET from Python with httpx).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import secrets
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import Table, cpu_model  # benchmarks/_report.py

if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
from tests.factories.browser import CHROMIUM, CHROMIUM_ARGS  # as the map's browser tests launch it
from tests.factories.network import build_segments, make_viewer_token
from tests.factories.processes import stop_process

VIEWPORT = {"width": 1400, "height": 900}
PER_ROAD = 100
#: Each move of the refresh table is timed this many times (median), with the lines' halo filter on and off.
REFRESH_REPEATS = 3
#: The page with its timings and the Leaflet map on window.roadaheadMap (nothing there without the flag).
PAGE = "/map?instrument=1"


def seed(tmp: Path, name: str, roads: int, seed_: int) -> dict:
    from app import migrate

    url = f"sqlite:///{tmp / (name + '.db')}"
    migrate.upgrade(url)
    built = build_segments(url, roads=roads, per_road=PER_ROAD, seed=seed_)
    return {"url": url, "token": make_viewer_token(url), "built": built}


def _wait_generation(page, g: int, timeout_ms: int = 120_000) -> None:
    page.wait_for_function(
        f"() => {{ const m = document.getElementById('map'); return m.dataset.state === 'ready' &&"
        f" +m.dataset.generation > {g} && window.roadaheadMap.perf.paintedAt !== null; }}", timeout=timeout_ms)


def _generation(page) -> int:
    return int(page.get_attribute("#map", "data-generation") or 0)


def _refresh(page, action_js: str) -> dict:
    """Run ``action_js`` (moves the map) and time the refresh it triggers."""
    g = _generation(page)
    t_input = page.evaluate(f"() => {{ const t = performance.now(); {action_js}; return t; }}")
    _wait_generation(page, g)
    p = page.evaluate("() => window.roadaheadMap.perf")
    last = p["refreshes"][-1]
    return {"segments": last["segments"], "request_to_drawn_ms": last["ms"],
            "request_to_painted_ms": last["painted_ms"], "input_to_painted_ms": p["paintedAt"] - t_input}


def load_page(browser, base: str, token: str, *, refreshes: bool) -> dict:
    ctx = browser.new_context(viewport=VIEWPORT, timezone_id="UTC")
    page = ctx.new_page()
    requests = []
    page.on("request", lambda r: requests.append(r.url))
    errors = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    cdp = ctx.new_cdp_session(page)
    cdp.send("Performance.enable")
    page.goto(f"{base}{PAGE}#token={token}")
    page.wait_for_selector("#map[data-state=ready]", timeout=180_000)
    page.wait_for_function("() => window.roadaheadMap.perf.paintedAt !== null", timeout=60_000)
    perf = page.evaluate("() => window.roadaheadMap.perf")
    count = page.locator(".segment[data-segment-id]").count()
    res = page.evaluate("""() => performance.getEntriesByType('resource').map(e => ({name: e.name,
        transfer: e.transferSize, decoded: e.decodedBodySize, start: e.startTime, end: e.responseEnd}))""")
    nav = page.evaluate("() => performance.getEntriesByType('navigation')[0].transferSize")
    seg = [r for r in res if "/v1/segments?" in r["name"]]
    cdp.send("HeapProfiler.enable")
    cdp.send("HeapProfiler.collectGarbage")
    metrics = {m["name"]: m["value"] for m in cdp.send("Performance.getMetrics")["metrics"]}
    out = {
        "count": count, "first_drawn_ms": perf["firstAt"], "all_drawn_ms": perf["allAt"],
        "painted_ms": perf["paintedAt"], "refresh_painted_ms": perf["refreshes"][-1]["painted_ms"],
        "segments_request_ms": sum(r["end"] - r["start"] for r in seg),
        "segments_json_bytes": sum(r["transfer"] for r in seg),
        "segments_json_decoded_bytes": sum(r["decoded"] for r in seg),
        "total_bytes": nav + sum(r["transfer"] for r in res), "requests": len(requests),
        "segment_requests": len(seg), "js_heap_used_mb": metrics["JSHeapUsedSize"] / 2**20,
        "dom_nodes": int(metrics["Nodes"]), "errors": errors,
    }
    if refreshes:
        moves = {
            "pan 300 px north": "window.roadaheadMap.map.panBy([0, -300], {animate: false})",
            "pan back": "window.roadaheadMap.map.panBy([0, 300], {animate: false})",
            "zoom in one level": "window.roadaheadMap.map.zoomIn(1, {animate: false})",
            "zoom out again": "window.roadaheadMap.map.zoomOut(1, {animate: false})",
        }
        halo = "document.querySelector('.leaflet-segments-pane svg').style.filter"
        runs: dict[str, list] = {}
        for _ in range(REFRESH_REPEATS):  # halo on and off in turn, so that load on the machine hits both
            for filt in ("", "none"):
                page.evaluate(f"() => {{ {halo} = '{filt}'; }}")
                for name, js in moves.items():
                    runs.setdefault((name + (", halo filter off" if filt else "")), []).append(_refresh(page, js))
        page.evaluate(f"() => {{ {halo} = ''; }}")
        out["refresh"] = {name: {k: statistics.median(r[k] for r in rs) for k in rs[0]} for name, rs in runs.items()}
        bbox = page.get_attribute("#map", "data-bbox")
        out["raw_fetch"] = page.evaluate("""async (bbox) => {
            const q = new URLSearchParams({bbox, limit: '10000'});
            const h = {Authorization: 'Bearer ' + sessionStorage.getItem('roadahead.token')};
            const t0 = performance.now();
            const r = await fetch('/v1/segments?' + q, {headers: h, cache: 'no-store'});
            const text = await r.text();
            const t1 = performance.now();
            const doc = JSON.parse(text);
            const t2 = performance.now();
            return {fetch_ms: t1 - t0, parse_ms: t2 - t1, chars: text.length, n: doc.features.length};
        }""", bbox)
        out["bbox"] = bbox
    ctx.close()
    return out


def median(rows: list[dict], key: str) -> float:
    return statistics.median(r[key] for r in rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--roads", type=int, default=100, help="roads of 100 segments (100: 10,000 segments)")
    ap.add_argument("--baseline-roads", type=int, default=10, help="the baseline's roads (10: 1,000 segments)")
    ap.add_argument("--repeats", type=int, default=3, help="page loads per size (median printed)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="write the figures here")
    args = ap.parse_args()
    if not os.access(CHROMIUM, os.X_OK):
        raise SystemExit(f"{CHROMIUM} is missing: make browser")
    from app.map.router import leaflet_installed

    if not leaflet_installed():
        raise SystemExit("node_modules/leaflet is missing: make node")
    import httpx
    from playwright.sync_api import sync_playwright

    t_start = time.time()
    load0 = os.getloadavg()
    print(f"bench_map: {_dt.datetime.now(_dt.UTC):%Y-%m-%d %H:%M} UTC, {cpu_model()}, nproc {os.cpu_count()}, "
          f"Python {platform.python_version()}, load average {load0[0]:.2f}")
    import bench_road_ahead as rb  # its start_server (this folder is on sys.path)
    tmp = Path(tempfile.mkdtemp(prefix="bench-map-"))
    sizes = {"big": seed(tmp, "big", args.roads, args.seed),
             "base": seed(tmp, "base", args.baseline_roads, args.seed + 1)}
    for k, v in sizes.items():
        print(f"data ({k}): {v['built']['segments']} segments built in {v['built']['seconds']:.1f} s")
    res: dict = {"date_utc": f"{_dt.datetime.now(_dt.UTC):%Y-%m-%d %H:%M}", "cpu": cpu_model(),
                 "nproc": os.cpu_count(), "load_average_start": load0}
    servers = []
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            print(f"chromium {browser.version}")
            res["chromium"] = browser.version
            for k, v in sizes.items():
                env = dict(os.environ, ROADAHEAD_DATABASE_URL=v["url"], ROADAHEAD_ADMIN_TOKEN=secrets.token_hex(16))
                env.pop("ROADAHEAD_BROKER_URL", None)
                env.pop("ROADAHEAD_TILE_URL", None)
                proc, base, _port = rb.start_server(env, tmp, log_name=f"server-{k}.log")
                servers.append(proc)
                load_page(browser, base, v["token"], refreshes=False)  # warm the server (imports, caches)
                runs = [load_page(browser, base, v["token"], refreshes=(k == "big" and i == 0))
                        for i in range(args.repeats)]
                n = v["built"]["segments"]
                bad = [r["count"] for r in runs if r["count"] != n]
                if bad:
                    raise SystemExit(f"{k}: the page drew {bad} segments, {n} were in view")
                errors = sorted({e for r in runs for e in r["errors"]})
                if errors:
                    print(f"  console errors ({k}): {errors[:3]}")
                res[k] = {"segments": n, "runs": runs}
                if k == "big":
                    bbox = runs[0]["bbox"]
                    times = []
                    with httpx.Client(base_url=base, headers={"Authorization": f"Bearer {v['token']}"},
                                      timeout=60) as c:
                        for _ in range(args.repeats):
                            t0 = time.perf_counter()
                            r = c.get("/v1/segments", params={"bbox": bbox, "limit": 10000})
                            r.raise_for_status()
                            times.append(time.perf_counter() - t0)
                    res["httpx_ms"] = 1e3 * statistics.median(times)
                    res["httpx_bytes"] = len(r.content)
            browser.close()
    finally:
        for proc in servers:
            stop_process(proc)
    res["load_average_end"] = os.getloadavg()

    big, base = res["big"], res["base"]
    t = Table(f"Loading /map with every segment in view, fresh context each, median of {args.repeats} loads",
              ["", f"{base['segments']:,} segments (baseline)", f"{big['segments']:,} segments"])
    rows = [
        ("first segment drawn (ms from navigation)", "first_drawn_ms", "{:.0f}"),
        ("all drawn (ms from navigation)", "all_drawn_ms", "{:.0f}"),
        ("all painted (ms from navigation)", "painted_ms", "{:.0f}"),
        ("GET /v1/segments, request to last byte (ms)", "segments_request_ms", "{:.0f}"),
        ("segments JSON transferred (kB)", "segments_json_bytes", "{:.0f}", 1e-3),
        ("everything transferred (kB)", "total_bytes", "{:.0f}", 1e-3),
        ("requests", "requests", "{:.0f}"),
        ("of them GET /v1/segments", "segment_requests", "{:.0f}"),
        ("JS heap used after GC (MB)", "js_heap_used_mb", "{:.1f}"),
        ("DOM nodes", "dom_nodes", "{:.0f}"),
    ]
    for label, key, f, *scale in rows:
        s = scale[0] if scale else 1
        t.add(label, f.format(median(base["runs"], key) * s), f.format(median(big["runs"], key) * s))
    t.show()
    b0, b1 = median(base["runs"], "js_heap_used_mb"), median(big["runs"], "js_heap_used_mb")
    n0, n1 = base["segments"], big["segments"]
    print(f"  JS heap per segment: {(b1 - b0) * 2**20 / (n1 - n0) / 1024:.2f} kB; "
          f"JSON per segment: {median(big['runs'], 'segments_json_bytes') / n1:.0f} bytes")
    raw = big["runs"][0]["raw_fetch"]
    t = Table(f"Baseline: the same {big['segments']:,}-segment call without drawing",
              ["", "ms", "kB"])
    t.add("in the page: fetch to the last byte", f"{raw['fetch_ms']:.0f}", f"{raw['chars'] / 1e3:.0f}")
    t.add("in the page: JSON.parse", f"{raw['parse_ms']:.0f}", "")
    t.add("httpx from Python (median)", f"{res['httpx_ms']:.0f}", f"{res['httpx_bytes'] / 1e3:.0f}")
    t.add("the page: its request to all painted (median load)", f"{median(big['runs'], 'refresh_painted_ms'):.0f}", "")
    t.show()
    t = Table(f"Refresh with {big['segments']:,} segments loaded (median of {REFRESH_REPEATS}; debounce 250 ms)",
              ["move", "segments after", "request to drawn ms", "request to painted ms", "input to painted ms"])
    for name, r in big["runs"][0]["refresh"].items():
        t.add(name, r["segments"], f"{r['request_to_drawn_ms']:.0f}", f"{r['request_to_painted_ms']:.0f}",
              f"{r['input_to_painted_ms']:.0f}")
    t.show()
    la = res["load_average_end"]
    print(f"\n  load average at the end {la[0]:.2f} (nproc {os.cpu_count()}); total time {time.time() - t_start:.0f} s")
    if args.json:
        args.json.write_text(json.dumps(res, indent=2, default=str))
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
