"""The map page (/map) in a real headless Chromium, against a real server with a simulated fleet uploaded.

One ``uvicorn app.main:create_app`` child process on a loopback port
(``live_server_factory``); three cars (the validation cars) drive a 1.2 km
road of class B, D and C sections once each, uploaded in 10 s batches as a
car would and processed by the embedded worker. Chromium is Debian's
(``/usr/bin/chromium``, ``make browser``), driven by Playwright for Python
(never ``playwright install``: no browser is downloaded). Leaflet is served
from ``node_modules`` (``make node``).

What a fleet engineer would notice is checked: nothing leaves the machine and
nothing errs in the console; every segment of the view is drawn, coloured by
its class; a click opens the detail with the pooled PSD; the filters change
what is drawn; the export holds what is drawn; the token never shows in a URL;
the operators' view lists batches by status and re-runs a failed one. And the
races an engineer would hit without noticing: a slow answer (segments of an
earlier view, the detail of an earlier click) never wins over the latest, held
back with ``page.route`` and let go at the end.

The test contract the page keeps (docs/map.md): each drawn segment is an
element with class ``segment`` and ``data-segment-id``; the detail panel is
``#segment-detail`` and its PSD chart ``[data-chart="psd"]``. The tests open
``/map?instrument=1`` (``PAGE``), where the page sets ``window.roadaheadMap``
(its timings, call counters and the Leaflet map); without the flag it puts
nothing on ``window``.

Without ``/usr/bin/chromium`` these tests skip, unless ``ROADAHEAD_REQUIRE_SERVICES=1``
(CI), where they fail.
"""

from __future__ import annotations

import base64
import csv
import io
import json
import math
import os
import re
import sqlite3
import time
from datetime import UTC, datetime, timedelta
from urllib.parse import parse_qs, urlsplit
from zoneinfo import ZoneInfo

import httpx
import pytest

from tests.factories.browser import CHROMIUM, CHROMIUM_ARGS
from tests.factories.processes import ROOT
from tests.factories.service import bearer, fresh_sqlite_url, make_settings, register_vehicle, wait_done
from tests.factories.services import services_required

SHOTS = ROOT / "out" / "screenshots"
#: The test road: 1.2 km, three ISO 8608 sections (roadahead_sim.fleet's simulator), driven once by each car.
SECTIONS = (("B", 400.0), ("D", 400.0), ("C", 400.0))
READY_MS = 30_000
#: The page as the tests open it: instrumented (window.roadaheadMap, app/map/static/instrument.js).
PAGE = "/map?instrument=1"

#: A real server and a real Chromium: the service run whole (make test, not make test-fast).
pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]


def _need_chromium() -> None:
    if not os.access(CHROMIUM, os.X_OK):
        msg = f"{CHROMIUM} is missing (make browser installs Debian's chromium)"
        if services_required():
            pytest.fail(msg + "; ROADAHEAD_REQUIRE_SERVICES=1 requires it", pytrace=False)
        pytest.skip(msg + " (set ROADAHEAD_REQUIRE_SERVICES=1 to fail instead)")


# --------------------------------------------------------------------------- the server and its fleet


class Fleet:
    pass


@pytest.fixture(scope="module")
def fleet(live_server_factory):
    _need_chromium()
    from roadahead_sim.fleet import simulate_fleet
    from roadahead_sim.validation import VALIDATION_CARS

    server = live_server_factory()
    f = Fleet()
    f.server, f.url, f.admin = server, server.url, server.admin_token
    f.http = httpx.Client(base_url=server.url, timeout=60.0)
    r = f.http.post("/v1/tokens", json={"role": "viewer", "label": "map-test"}, headers=bearer(f.admin))
    assert r.status_code == 201, r.text
    f.viewer = r.json()["token"]
    passes, _joins = simulate_fleet(sections=SECTIONS, passes_per_car=1, seed=11)
    f.vehicles = {name: register_vehicle(f.http, f.admin, label=name, car=VALIDATION_CARS[name])
                  for name in {p.car_name for p in passes}}
    f.batch_ids = []
    for p in passes:
        token = f.vehicles[p.car_name].token
        for b in p.batches:
            r = f.http.post("/v1/batches", content=json.dumps(b).encode(),
                            headers={**bearer(token), "Content-Type": "application/json"})
            assert r.status_code == 202, r.text
            f.batch_ids.append((token, b["batch_id"]))
    for token in {t for t, _ in f.batch_ids}:
        wait_done(f.http, token, [b for t, b in f.batch_ids if t == token], timeout=150)
    f.features = segments(f, "-180,-90,180,90")
    assert len(f.features) >= 8, "the fleet made too few segments"
    yield f
    f.http.close()


def segments(f, bbox: str, **filters) -> list[dict]:
    """Every segment the API returns for ``bbox`` (following next_cursor), as the page would ask."""
    out, cursor = [], None
    while True:
        params = {"bbox": bbox, "limit": 10000, **filters}
        if cursor:
            params["cursor"] = cursor
        r = f.http.get("/v1/segments", params=params, headers=bearer(f.viewer))
        assert r.status_code == 200, r.text
        out += r.json()["features"]
        cursor = r.json()["next_cursor"]
        if not cursor:
            return out


# --------------------------------------------------------------------------- the browser


@pytest.fixture(scope="module")
def browser():
    _need_chromium()
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:  # pip's playwright is in the test extra
        if services_required():
            pytest.fail("playwright is not installed (pip install -e '.[test]')", pytrace=False)
        pytest.skip("playwright is not installed")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


class Recorder:
    """Every request the page makes and every console error / page error."""

    def __init__(self, page):
        self.requests, self.errors = [], []
        page.on("request", self.requests.append)
        page.on("console", lambda m: self.errors.append(f"console: {m.text}") if m.type == "error" else None)
        page.on("pageerror", lambda e: self.errors.append(f"pageerror: {e}"))

    def urls(self) -> list[str]:
        return [r.url for r in self.requests]


@pytest.fixture()
def context(browser):
    ctx = browser.new_context(viewport={"width": 1400, "height": 900}, accept_downloads=True, timezone_id="UTC",
                              locale="en-GB")
    yield ctx
    ctx.close()


def open_map(context, f, token: str | None, *, fragment: str = "", instrument: bool = True):
    page = context.new_page()
    rec = Recorder(page)
    frag = "&".join(x for x in ((f"token={token}" if token else ""), fragment) if x)
    page.goto(f"{f.url}{PAGE if instrument else '/map'}" + (f"#{frag}" if frag else ""))
    if token:
        page.wait_for_selector("#map[data-state=ready]", timeout=READY_MS)
    return page, rec


def drawn_ids(page) -> list[str]:
    return page.eval_on_selector_all(".segment[data-segment-id]", "els => els.map(e => e.dataset.segmentId)")


def wait_refreshed(page, generation: int) -> None:
    page.wait_for_function(f"() => {{ const m = document.getElementById('map');"
                           f" return m.dataset.state === 'ready' && +m.dataset.generation > {generation}; }}",
                           timeout=READY_MS)


def generation(page) -> int:
    return int(page.get_attribute("#map", "data-generation") or 0)


def ids(features) -> set[str]:
    return {ft["properties"]["segment_id"] for ft in features}


def palette(page) -> dict:
    """The page's own class table (app/map/static/iso8608.js), read through the page."""
    return page.evaluate("""async () => {
        const m = await import('/map/static/iso8608.js');
        const line = (l) => m.classLine(l);
        return { classes: m.CLASSES.map((c) => ({ letter: c.letter, colour: c.colour, lower: c.lower,
                                                   upper: c.upper, mean: c.mean, line: line(c.letter) })),
                 none: { colour: m.classColour(null), line: line(null) } };
    }""")


def colour_of(pal: dict, letter: str | None) -> str:
    return next((c["colour"] for c in pal["classes"] if c["letter"] == letter), pal["none"]["colour"])


def path_points(d: str) -> list[list[tuple[float, float]]]:
    """The parts (M ... L ...) of an SVG path as Leaflet writes a polyline."""
    parts = []
    for cmd, x, y in re.findall(r"([ML])\s*(-?[\d.]+(?:e-?\d+)?)[\s,]+(-?[\d.]+(?:e-?\d+)?)", d):
        if cmd == "M":
            parts.append([])
        parts[-1].append((float(x), float(y)))
    return parts


def segments_route(page, handler) -> None:
    """Route the listing ``GET /v1/segments?...`` only (not ``/v1/segments/{id}``)."""
    page.route(lambda url: urlsplit(url).path == "/v1/segments", handler)


def wait_until(page, cond, timeout_s: float = 30.0) -> None:
    """Let the page (and Playwright's route handlers) run until ``cond()``."""
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, "timed out"
        page.wait_for_timeout(50)


def release(route) -> None:
    """Let a held request go on; the page may have aborted it meanwhile (which is the point)."""
    try:
        route.continue_()
    except Exception:  # the request was cancelled by the page
        pass


#: A 1x1 PNG, as a tile server would send.
PNG = base64.b64decode("iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJ"
                       "AAAADUlEQVR42mNk+M9QDwADhgGAWjR9awAAAABJRU5ErkJggg==")


# --------------------------------------------------------------------------- 1. offline, no errors


def test_the_page_loads_offline_without_console_errors(fleet, context):
    page, rec = open_map(context, fleet, fleet.viewer)
    page.wait_for_timeout(500)  # anything late (fonts, tiles, source maps) would show up here
    hosts = {urlsplit(u.removeprefix("blob:")).hostname for u in rec.urls() if not u.startswith("data:")}
    assert hosts == {"127.0.0.1"}, rec.urls()
    assert not rec.errors, rec.errors
    paths = {urlsplit(u).path for u in rec.urls()}
    assert "/map/vendor/leaflet/leaflet-src.esm.js" in paths and "/map/static/map.js" in paths
    # no tile server configured: no tiles, but a scale bar, the grid and the legend make the map readable
    assert page.locator(".leaflet-tile").count() == 0
    assert page.locator(".leaflet-control-scale-line").is_visible()
    assert page.locator("svg.graticule line").count() >= 2
    assert page.locator("svg.graticule text").count() >= 2
    legend = page.locator(".legend").inner_text()
    for letter in "ABCDEFGH":
        assert letter in legend
    assert "no class" in legend  # unclassified segments (iso_class null) are grey
    # one world: zoom 2 up to the tile zoom (also without tiles), no panning off it
    assert page.evaluate("""() => { const m = roadaheadMap.map, b = m.options.maxBounds;
        return [m.getMinZoom(), m.getMaxZoom(), b.getSouth(), b.getWest(), b.getNorth(), b.getEast(),
                m.options.maxBoundsViscosity]; }""") == [2, 19, -90, -180, 90, 180, 1]
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SHOTS / "map.png"))


# --------------------------------------------------------------------------- 2. the fleet's segments are drawn


def test_the_fleets_segments_are_drawn_coloured_by_class(fleet, context):
    page, _rec = open_map(context, fleet, fleet.viewer)
    bbox = page.get_attribute("#map", "data-bbox")
    want = segments(fleet, bbox)
    got = drawn_ids(page)
    assert len(got) == len(set(got)) == len(want) == int(page.get_attribute("#map", "data-count"))
    assert set(got) == ids(want)
    # the page opens on the data: all of the fleet's segments are in view
    assert set(got) == ids(fleet.features)
    # each line in the palette colour (iso8608.js) of the class the API gives it, with its class's width
    pal = palette(page)
    drawn = {x["id"]: x for x in page.eval_on_selector_all(".segment[data-segment-id]",
        """els => els.map(e => ({ id: e.dataset.segmentId, stroke: e.getAttribute('stroke'),
            width: e.getAttribute('stroke-width'), d: e.getAttribute('d'), cls: e.getAttribute('class') }))""")}
    line = {c["letter"]: c["line"] for c in pal["classes"]}
    for ft in want:
        p = ft["properties"]
        el = drawn[p["segment_id"]]
        assert el["stroke"] == colour_of(pal, p["iso_class"]), (p["iso_class"], el["stroke"])
        assert float(el["width"]) == line.get(p["iso_class"], pal["none"]["line"])["weight"]
        assert f"cls-{p['iso_class'] or 'none'}" in el["cls"].split()
    assert len({ft["properties"]["iso_class"] for ft in want}) >= 2
    # each line carries its direction of travel: drawn from the first coordinate to the last, 3.5 px to
    # its right; checked on every line wholly in view (one that is cut at the edge starts elsewhere)
    checked = 0
    for ft in want:
        coords = ft["geometry"]["coordinates"]
        ends = page.evaluate("""cs => { const m = roadaheadMap.map, b = m.getBounds();
            if (!cs.every(([lon, lat]) => b.contains([lat, lon]))) return null;
            return [cs[0], cs[cs.length - 1]].map(([lon, lat]) => { const p = m.latLngToLayerPoint([lat, lon]);
                return [p.x, p.y]; }); }""", coords)
        if ends is None:
            continue
        parts = path_points(drawn[ft["properties"]["segment_id"]]["d"])
        assert len(parts) == 1, parts
        first, last = parts[0][0], parts[0][-1]
        assert math.dist(first, ends[0]) <= 5.0, (first, ends)
        assert math.dist(last, ends[1]) <= 5.0, (last, ends)
        if math.dist(ends[0], ends[1]) > 12:  # long enough on screen that a reversed line would fail
            assert math.dist(first, ends[1]) > 5.0
            checked += 1
    assert checked >= len(want) // 2, checked


# --------------------------------------------------------------------------- 3. the detail panel


def test_a_click_opens_the_detail_with_the_psd_and_the_class(fleet, context):
    page, rec = open_map(context, fleet, fleet.viewer)
    # the best-pooled segment (most passes), as an engineer would pick
    ft = max(fleet.features, key=lambda x: (x["properties"]["passes"], x["properties"]["segment_id"]))
    sid = ft["properties"]["segment_id"]
    assert page.locator("#segment-detail").is_hidden()
    page.locator(f'.segment[data-segment-id="{sid}"]').hover()
    page.wait_for_selector(".segment-tip", state="visible")  # the hover tooltip: class, Gd(n0), IRI, passes
    tip = page.locator(".segment-tip").inner_text()
    assert f"class {ft['properties']['iso_class']}" in tip and "IRI" in tip and "passes" in tip
    page.locator(f'.segment[data-segment-id="{sid}"]').click()
    page.wait_for_selector("#segment-detail[data-state=ready]", timeout=READY_MS)
    detail = fleet.http.get(f"/v1/segments/{sid}", headers=bearer(fleet.viewer)).json()
    panel = page.locator("#segment-detail")
    assert panel.is_visible()
    assert page.locator("#detail-class").inner_text() == detail["properties"]["iso_class"]
    assert page.locator("#detail-id").inner_text() == sid
    chart = page.locator('#segment-detail [data-chart="psd"]')
    assert chart.is_visible()
    psd = chart.locator('path[data-series="psd"]')
    assert psd.count() == 1 and psd.is_visible()
    n_points = len(detail["psd"]["n_cycles_per_m"])
    assert n_points >= 3
    assert int(psd.get_attribute("data-points")) == n_points
    assert psd.get_attribute("d").count("L") == n_points - 1
    # the ISO 8608 class bands A-H behind it and the fitted line
    assert chart.locator("polygon[data-class]").count() == 8
    assert chart.locator('[data-series="fit"]').count() == 1
    # the bands' limits are the estimator's (estimator/iso8608.py ISO8608_CLASSES), all eight classes
    from estimator.iso8608 import ISO8608_CLASSES

    page_classes = palette(page)["classes"]
    assert [c["letter"] for c in page_classes] == [c.letter for c in ISO8608_CLASSES] == list("ABCDEFGH")
    for k, (js, py) in enumerate(zip(page_classes, ISO8608_CLASSES, strict=False)):
        assert js["mean"] == pytest.approx(py.mean_gd_n0_m3, rel=1e-12), py.letter
        if k > 0:  # A has no lower limit (0 in Python; the page draws it open below)
            assert js["lower"] == pytest.approx(py.lower_gd_n0_m3, rel=1e-12), py.letter
        if k < 7:  # H has no upper limit (inf in Python; drawn open above)
            assert js["upper"] == pytest.approx(py.upper_gd_n0_m3, rel=1e-12), py.letter
    # and the chart draws them so: the bands tile the plane (each upper edge the next one's lower edge),
    # and the fitted Gd(n0) (the dot at n0) lies in the band of the class the API gives the segment
    bands = {}
    for poly in chart.locator("polygon[data-class]").all():
        pts = [tuple(map(float, xy.split(","))) for xy in poly.get_attribute("points").split()]
        bands[poly.get_attribute("data-class")] = pts  # [x_lo, lo], [x_hi, lo], [x_hi, hi], [x_lo, hi]
    assert list(bands) == list("ABCDEFGH")
    for a, b in zip("ABCDEFG", "BCDEFGH", strict=False):
        assert bands[a][3] == pytest.approx(bands[b][0], abs=0.15)
        assert bands[a][2] == pytest.approx(bands[b][1], abs=0.15)
    n0 = chart.locator("circle.n0")
    cx, cy = float(n0.get_attribute("cx")), float(n0.get_attribute("cy"))

    def edge_y(p0, p1):  # a band edge is a straight line on the log-log axes
        return p0[1] + (cx - p0[0]) / (p1[0] - p0[0]) * (p1[1] - p0[1])

    band = bands[detail["properties"]["iso_class"]]
    assert edge_y(band[3], band[2]) - 0.2 <= cy <= edge_y(band[0], band[1]) + 0.2, (cy, band)
    assert chart.locator("rect.octave").count() == len(detail["octave_bands"])
    # passes: one history row per pass returned
    assert page.locator("#detail-history tbody tr").count() == len(detail["history"]) >= 1
    text = panel.inner_text()
    for word in ("Gd(n0)", "IRI", "confidence", "last update", "passes / vehicles"):
        assert word in text
    assert not rec.errors, rec.errors
    page.set_viewport_size({"width": 1400, "height": 1250})  # the whole panel in the picture
    page.wait_for_timeout(200)
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SHOTS / "detail.png"))


def test_segments_are_keyboard_buttons_and_escape_closes_the_detail(fleet, context):
    page, rec = open_map(context, fleet, fleet.viewer)
    ft = fleet.features[len(fleet.features) // 2]
    sid, cls = ft["properties"]["segment_id"], ft["properties"]["iso_class"]
    seg = page.locator(f'.segment[data-segment-id="{sid}"]')
    assert seg.get_attribute("tabindex") == "0" and seg.get_attribute("role") == "button"
    label = seg.get_attribute("aria-label")
    assert f"class {cls}" in label and "Gd(n0)" in label and "×10⁻⁶ m³" in label, label
    assert page.get_attribute("#detail-close", "aria-label") == "Close detail"
    assert page.get_attribute("#updated-clear", "aria-label") == "Clear updated since"
    for key in ("Enter", " "):
        seg.focus()
        page.keyboard.press(key)
        page.wait_for_selector("#segment-detail[data-state=ready]", timeout=READY_MS)
        assert page.locator("#detail-id").inner_text() == sid
        assert page.evaluate("() => document.activeElement.id") == "segment-detail"  # the panel has the focus
        assert "selected" in seg.get_attribute("class").split()
        page.keyboard.press("Escape")
        assert page.locator("#segment-detail").is_hidden()
        assert page.evaluate("() => document.activeElement.dataset.segmentId") == sid  # back on the line
        assert "selected" not in seg.get_attribute("class").split()
    # the legend: every class as the map draws it (F-H wider, G and H dashed), and unclassified grey
    pal = palette(page)
    rows = page.eval_on_selector_all(".legend .legend-row", """rs => rs.map(r => ({ cls: r.dataset.class,
        text: r.innerText, stroke: r.querySelector('line').getAttribute('stroke'),
        width: +r.querySelector('line').getAttribute('stroke-width'),
        dash: r.querySelector('line').getAttribute('stroke-dasharray') }))""")
    assert [r["cls"] for r in rows] == list("ABCDEFGH") + ["none"]
    for r, c in zip(rows, pal["classes"] + [dict(pal["none"], letter=None)], strict=False):
        assert (r["stroke"], r["width"], r["dash"]) == (c["colour"], c["line"]["weight"], c["line"]["dash"]), r
    widths = {r["cls"]: r["width"] for r in rows}
    assert min(widths[x] for x in "FGH") > max(widths[x] for x in "ABCDE")
    assert rows[6]["dash"] and rows[7]["dash"] and rows[6]["dash"] != rows[7]["dash"]
    assert "no class" in rows[8]["text"] and rows[8]["stroke"] == "#888888"
    assert not rec.errors, rec.errors


def test_a_slow_detail_answer_never_shows_under_another_segment(fleet, context):
    page, rec = open_map(context, fleet, fleet.viewer)
    by_class: dict[str, list] = {}
    for ft in fleet.features:
        by_class.setdefault(ft["properties"]["iso_class"], []).append(ft["properties"]["segment_id"])
    (c0, first), (c1, second), (c2, third) = [(c, v[len(v) // 2]) for c, v in sorted(by_class.items())][:3]
    # the first segment's detail, fully loaded
    page.locator(f'.segment[data-segment-id="{first}"]').click()
    page.wait_for_selector("#segment-detail[data-state=ready]", timeout=READY_MS)
    assert page.locator("#detail-class").inner_text() == c0
    # the second's answer is held back; the panel must not show the first's data under the second's id
    held = []

    def detail(route):
        if not held:
            held.append(route)
        else:
            route.continue_()

    page.route(lambda url: urlsplit(url).path.startswith("/v1/segments/"), detail)
    page.locator(f'.segment[data-segment-id="{second}"]').click()
    wait_until(page, lambda: held)
    assert page.get_attribute("#segment-detail", "data-state") == "loading"
    assert page.locator("#detail-id").inner_text() == second
    assert page.locator("#detail-class").inner_text() == "?"
    assert page.locator("#detail-props dt").count() == 0
    assert page.locator('[data-chart="psd"] svg, [data-chart="history"] svg, #detail-octaves *').count() == 0
    assert page.locator("#detail-history tr").count() == 0
    # a third click while the second is still out: only the third is shown, also once the second arrives
    page.locator(f'.segment[data-segment-id="{third}"]').click()
    page.wait_for_selector(f'#segment-detail[data-state=ready][data-segment-id="{third}"]', timeout=READY_MS)
    release(held[0])
    page.wait_for_timeout(500)
    assert page.get_attribute("#segment-detail", "data-state") == "ready"
    assert page.locator("#detail-id").inner_text() == third
    assert page.locator("#detail-class").inner_text() == c2 != c1
    assert page.locator('[data-chart="psd"] path[data-series="psd"]').count() == 1
    assert page.eval_on_selector_all(".segment.selected", "els => els.map(e => e.dataset.segmentId)") == [third]
    assert all("net::ERR" in e or "abort" in e.lower() for e in rec.errors), rec.errors


# --------------------------------------------------------------------------- 4. the filters


def test_the_filters_change_what_is_drawn(fleet, context):
    page, rec = open_map(context, fleet, fleet.viewer)
    bbox = page.get_attribute("#map", "data-bbox")
    everything = segments(fleet, bbox)
    by_class: dict[str, int] = {}
    for ft in everything:
        by_class[ft["properties"]["iso_class"]] = by_class.get(ft["properties"]["iso_class"], 0) + 1
    gone = max(by_class, key=by_class.get)  # the most frequent class
    # untick one class: its segments disappear, the others stay
    g = generation(page)
    page.locator(f"#cls-{gone}").uncheck()
    wait_refreshed(page, g)
    keep = [c for c in "ABCDEFGH" if c != gone]
    want = segments(fleet, bbox, iso_class=",".join(keep))
    assert set(drawn_ids(page)) == ids(want) == ids(everything) - {ft["properties"]["segment_id"] for ft in
                                                                   everything if ft["properties"]["iso_class"] == gone}
    assert any(parse_qs(urlsplit(u).query).get("iso_class") == [",".join(keep)] for u in rec.urls())
    g = generation(page)
    page.locator(f"#cls-{gone}").check()
    wait_refreshed(page, g)
    assert set(drawn_ids(page)) == ids(everything)
    # minimum passes above the most any segment has: nothing
    top = max(ft["properties"]["passes"] for ft in everything)
    g = generation(page)
    page.fill("#min-passes", str(top + 1))
    page.locator("#min-passes").dispatch_event("change")
    wait_refreshed(page, g)
    assert drawn_ids(page) == []
    assert "0 segments" in page.locator("#status").inner_text()
    g = generation(page)
    page.fill("#min-passes", str(top))
    page.locator("#min-passes").dispatch_event("change")
    wait_refreshed(page, g)
    assert set(drawn_ids(page)) == ids(segments(fleet, bbox, min_passes=top)) != set()
    g = generation(page)
    page.fill("#min-passes", "0")
    page.locator("#min-passes").dispatch_event("change")
    wait_refreshed(page, g)
    # all classes ticked again: no iso_class at all (the server's iso_class leaves out unclassified segments)
    last = [u for u in rec.urls() if urlsplit(u).path == "/v1/segments"][-1]
    assert "iso_class" not in parse_qs(urlsplit(last).query), last
    assert set(drawn_ids(page)) == ids(everything)
    assert not rec.errors, rec.errors


def test_updated_since_is_the_local_time_sent_as_utc(fleet, browser):
    # a browser in Stockholm (UTC+1, summer UTC+2): the engineer types local time, the API gets UTC
    tz = ZoneInfo("Europe/Stockholm")
    ctx = browser.new_context(viewport={"width": 1400, "height": 900}, timezone_id="Europe/Stockholm", locale="sv-SE")
    try:
        page, rec = open_map(ctx, fleet, fleet.viewer)
        assert page.evaluate("() => Intl.DateTimeFormat().resolvedOptions().timeZone") == "Europe/Stockholm"
        bbox = page.get_attribute("#map", "data-bbox")
        everything = segments(fleet, bbox)
        stamps = [datetime.fromisoformat(ft["properties"]["updated_at"].replace("Z", "+00:00")) for ft in everything]
        newest, oldest = max(stamps), min(stamps)
        # after the newest pass: nothing; before the oldest: everything
        for when, expect in ((newest + timedelta(minutes=1), set()), (oldest - timedelta(minutes=1), ids(everything))):
            local = when.astimezone(tz).replace(microsecond=0)
            utc = when.astimezone(UTC).replace(microsecond=0)
            assert local.hour != utc.hour  # the conversion is visible
            g = generation(page)
            page.fill("#updated-since", local.strftime("%Y-%m-%dT%H:%M:%S"))
            page.locator("#updated-since").dispatch_event("change")
            wait_refreshed(page, g)
            assert set(drawn_ids(page)) == expect
            last = [u for u in rec.urls() if urlsplit(u).path == "/v1/segments"][-1]
            assert parse_qs(urlsplit(last).query)["updated_since"] == [utc.strftime("%Y-%m-%dT%H:%M:%S.000Z")]
        # × clears it: no updated_since
        g = generation(page)
        page.click("#updated-clear")
        wait_refreshed(page, g)
        last = [u for u in rec.urls() if urlsplit(u).path == "/v1/segments"][-1]
        assert "updated_since" not in parse_qs(urlsplit(last).query)
        assert set(drawn_ids(page)) == ids(everything)
        assert not rec.errors, rec.errors
    finally:
        ctx.close()


# --------------------------------------------------------------------------- 5. the export


def test_the_export_holds_what_is_drawn(fleet, context):
    page, rec = open_map(context, fleet, fleet.viewer)
    assert page.locator("#export-geojson").is_enabled() and page.locator("#export-csv").is_enabled()
    # while a refresh is loading, nothing can be exported (the drawn lines are half old, half new)
    held = []
    segments_route(page, lambda route: held.append(route))
    g = generation(page)
    page.locator("#cls-B").uncheck()  # export after a filter: what is drawn, not everything
    wait_until(page, lambda: held)
    assert page.get_attribute("#map", "data-state") == "loading"
    assert page.locator("#export-geojson").is_disabled() and page.locator("#export-csv").is_disabled()
    page.unroute_all()
    release(held[0])
    wait_refreshed(page, g)
    shown = set(drawn_ids(page))
    assert shown
    bbox = page.get_attribute("#map", "data-bbox")
    with page.expect_download() as info:
        page.click("#export-geojson")
    dl = info.value
    assert dl.suggested_filename.startswith("roadahead-segments-") and dl.suggested_filename.endswith(".geojson")
    doc = json.loads(open(dl.path(), encoding="utf-8").read())
    assert doc["type"] == "FeatureCollection"
    # the metadata is that of the refresh that drew these lines
    assert doc["roadahead_export"]["bbox"] == bbox
    assert doc["roadahead_export"]["filters"] == {"iso_class": "A,C,D,E,F,G,H"}
    assert ids(doc["features"]) == shown and len(doc["features"]) == len(shown)
    assert all(ft["geometry"]["type"] == "LineString" for ft in doc["features"])
    assert all(ft["properties"]["iso_class"] != "B" for ft in doc["features"])
    with page.expect_download() as info:
        page.click("#export-csv")
    dl = info.value
    assert dl.suggested_filename.endswith(".csv")
    rows = list(csv.DictReader(io.StringIO(open(dl.path(), encoding="utf-8").read())))
    assert {r["segment_id"] for r in rows} == shown and len(rows) == len(shown)
    props = set(fleet.features[0]["properties"])
    assert props | {"centre_lon", "centre_lat"} <= set(rows[0])
    by_id = {ft["properties"]["segment_id"]: ft for ft in doc["features"]}
    for r in rows:
        (lon_a, lat_a), (lon_b, lat_b) = by_id[r["segment_id"]]["geometry"]["coordinates"][:2]
        assert float(r["centre_lon"]) == pytest.approx((lon_a + lon_b) / 2, abs=1e-6)
        assert float(r["centre_lat"]) == pytest.approx((lat_a + lat_b) / 2, abs=1e-6)
        assert r["iso_class"] == by_id[r["segment_id"]]["properties"]["iso_class"]
        assert int(r["passes"]) == by_id[r["segment_id"]]["properties"]["passes"]
    assert not rec.errors, rec.errors
    # a refresh that fails: the export stays off until one completes
    segments_route(page, lambda route: route.fulfill(status=500, content_type="application/problem+json",
                                                     body=json.dumps({"title": "boom", "detail": "boom"})))
    g = generation(page)
    page.fill("#min-passes", "1")
    page.locator("#min-passes").dispatch_event("change")
    page.wait_for_function(f"() => document.getElementById('map').dataset.state === 'error'"
                           f" && +document.getElementById('map').dataset.generation > {g}", timeout=READY_MS)
    assert page.locator("#export-geojson").is_disabled() and page.locator("#export-csv").is_disabled()
    assert "boom" in page.locator("#status").inner_text()
    page.unroute_all()
    g = generation(page)
    page.fill("#min-passes", "0")
    page.locator("#min-passes").dispatch_event("change")
    wait_refreshed(page, g)
    assert page.locator("#export-geojson").is_enabled()
    assert all("500" in e for e in rec.errors), rec.errors


# --------------------------------------------------------------------------- 6. the token


def test_the_token_goes_from_the_fragment_to_session_storage_and_only_into_headers(fleet, context):
    page, rec = open_map(context, fleet, fleet.viewer, fragment="view=15/57.7013/11.9736")
    assert fleet.viewer not in page.url and "token" not in page.url
    assert page.evaluate("() => sessionStorage.getItem('roadahead.token')") == fleet.viewer
    assert page.evaluate("() => window.location.hash").startswith("#view=")
    # the rest of the fragment is kept as written: the page opens on that view
    assert page.evaluate("() => { const m = roadaheadMap.map, c = m.getCenter(); return [m.getZoom(),"
                         " +c.lat.toFixed(4), +c.lng.toFixed(4)]; }") == [15, 57.7013, 11.9736]
    for u in rec.urls():
        assert fleet.viewer not in u, u
        assert "token" not in parse_qs(urlsplit(u).query), u
    data_calls = [r for r in rec.requests if urlsplit(r.url).path.startswith(("/v1/", "/map/session"))]
    assert any(urlsplit(r.url).path == "/v1/segments" for r in data_calls)
    for r in data_calls:
        assert r.all_headers().get("authorization") == f"Bearer {fleet.viewer}", r.url
    static = [r for r in rec.requests if "/map/static/" in r.url or "/map/vendor/" in r.url]
    assert static and all("authorization" not in r.all_headers() for r in static)
    # the view is kept in the fragment (a link to share), still without the token
    page.mouse.move(500, 400)
    g = generation(page)
    page.mouse.down()
    page.mouse.move(350, 300, steps=5)
    page.mouse.up()
    wait_refreshed(page, g)
    assert page.url.split("#")[1].startswith("view=") and fleet.viewer not in page.url
    assert not rec.errors, rec.errors


def test_without_a_token_or_with_a_refused_one_the_page_asks(fleet, context):
    # no token: the form; a token typed in is kept and used
    page, rec = open_map(context, fleet, None)
    page.wait_for_selector("#token-dialog[open]", timeout=READY_MS)
    assert not [u for u in rec.urls() if "/v1/" in urlsplit(u).path]
    page.fill("#token-input", fleet.viewer)
    page.click("#token-submit")
    page.wait_for_selector("#map[data-state=ready]", timeout=READY_MS)
    assert page.evaluate("() => sessionStorage.getItem('roadahead.token')") == fleet.viewer
    assert len(drawn_ids(page)) == len(fleet.features)
    page.close()
    # a refused token (401): dropped, asked for again, then the page goes on with the new one
    page, rec = open_map(context, fleet, None, fragment="token=ra_vie_not-a-real-token")
    page.wait_for_selector("#token-dialog[open]", timeout=READY_MS)
    assert "refused" in page.locator("#token-reason").inner_text()
    assert page.evaluate("() => sessionStorage.getItem('roadahead.token')") is None
    page.fill("#token-input", fleet.viewer)
    page.click("#token-submit")
    page.wait_for_selector("#map[data-state=ready]", timeout=READY_MS)
    assert len(drawn_ids(page)) == len(fleet.features)
    assert "not-a-real-token" not in page.url
    # the only errors are the browser's own notes of the 401 answers
    assert all("401" in e for e in rec.errors), rec.errors


def test_closing_the_token_form_without_a_token_does_not_hang_the_page(fleet, context):
    page, rec = open_map(context, fleet, None)
    page.wait_for_selector("#token-dialog[open]", timeout=READY_MS)
    # the page refuses Escape (cancel), but the browser closes a modal dialog anyway on a repeated Escape
    # without a user gesture in between (Chromium's close-watcher rule; without any gesture, on the first)
    page.keyboard.press("Escape")
    page.wait_for_timeout(100)
    if page.locator("#token-dialog[open]").count():
        page.keyboard.press("Escape")
    page.wait_for_selector("#token-dialog:not([open])", state="attached", timeout=5_000)
    page.wait_for_selector("#map[data-state=error]", timeout=READY_MS)
    assert "no token" in page.locator("#status").inner_text()
    assert not [u for u in rec.urls() if "/v1/" in urlsplit(u).path]
    # the page does not nag: a pan refreshes without opening the form again
    g = generation(page)
    page.evaluate("() => roadaheadMap.map.panBy([80, 0], { animate: false })")
    page.wait_for_function(f"() => +document.getElementById('map').dataset.generation > {g}", timeout=READY_MS)
    assert page.locator("#token-dialog[open]").count() == 0
    # and "Token…" still works
    page.click("#token-change")
    page.wait_for_selector("#token-dialog[open]", timeout=READY_MS)
    page.fill("#token-input", fleet.viewer)
    page.click("#token-submit")
    page.wait_for_selector("#map[data-state=ready]", timeout=READY_MS)
    assert page.locator("#token-state").inner_text() == "token set (viewer)"
    assert drawn_ids(page)
    assert not rec.errors, rec.errors


def test_a_token_link_opened_later_in_the_same_tab_is_adopted(fleet, context):
    # with the form open (no token yet): the link's token is used as if typed in
    page, rec = open_map(context, fleet, None)
    page.wait_for_selector("#token-dialog[open]", timeout=READY_MS)
    page.evaluate("t => { window.location.hash = 'token=' + t; }", fleet.viewer)
    page.wait_for_selector("#map[data-state=ready]", timeout=READY_MS)
    assert page.locator("#token-dialog[open]").count() == 0
    assert "token" not in page.url and fleet.viewer not in page.url
    assert page.locator("#token-state").inner_text() == "token set (viewer)"
    # with a token in use: a link with another one switches to it (and leaves the view in the fragment)
    page.evaluate("t => { window.location.hash = 'token=' + t + '&view=16/' + roadaheadMap.map.getCenter().lat"
                  " + '/' + roadaheadMap.map.getCenter().lng; }", fleet.admin)
    page.wait_for_function("() => document.getElementById('token-state').textContent === 'token set (admin)'",
                           timeout=READY_MS)
    assert page.evaluate("() => sessionStorage.getItem('roadahead.token')") == fleet.admin
    assert "token" not in page.url and fleet.admin not in page.url
    assert page.evaluate("() => roadaheadMap.map.getZoom()") == 16
    session_calls = [r for r in rec.requests if urlsplit(r.url).path == "/map/session"]
    assert session_calls[-1].all_headers()["authorization"] == f"Bearer {fleet.admin}"
    assert not rec.errors, rec.errors


# --------------------------------------------------------------------------- 7. the operators' view


def test_the_operators_view_lists_batches_by_status_and_reprocesses(fleet, context):
    r = fleet.http.get("/v1/batches", params={"limit": 1}, headers=bearer(fleet.admin))
    assert r.status_code == 200, f"GET /v1/batches (the operators' backend) answered {r.status_code}: {r.text}"
    # a batch that failed: one of a fourth car's drive far from the fleet's road, marked failed in the
    # database as a failure of an earlier release would have left it (the estimator does not fail on purpose)
    failed_id, error, _vehicle_token = _failed_batch(fleet)
    total = len(fleet.batch_ids) + 1

    page, rec = open_map(context, fleet, fleet.admin)
    page.click("#tab-ops")
    page.wait_for_selector("#ops-view[data-state=ready]", timeout=READY_MS)
    assert page.locator("#map-view").is_hidden()
    counts = page.locator("#ops-counts").inner_text()
    assert f"done {total - 1}" in counts and "failed 1" in counts, counts
    # failed is what it opens on: the failed batch with its error and a reprocess button
    rows = page.locator("#ops-table tbody tr")
    assert rows.count() == 1
    assert rows.first.get_attribute("data-batch-id") == failed_id
    assert error in rows.first.inner_text()
    # done: every processed batch
    page.select_option("#ops-status", "done")
    page.wait_for_function(f"() => document.querySelectorAll('#ops-table tbody tr[data-status=done]').length"
                           f" === {total - 1}", timeout=READY_MS)
    page.select_option("#ops-status", "failed")
    page.wait_for_selector(f'#ops-table tbody tr[data-batch-id="{failed_id}"]', timeout=READY_MS)
    page.click(f'#ops-table tbody tr[data-batch-id="{failed_id}"] button.reprocess')
    page.wait_for_selector(f'#ops-table tbody tr[data-batch-id="{failed_id}"][data-status=queued]',
                           timeout=READY_MS)
    assert any(r_.method == "POST" and urlsplit(r_.url).path == f"/v1/batches/{failed_id}/reprocess"
               for r_ in rec.requests)
    deadline = time.monotonic() + 60
    while fleet.http.get(f"/v1/batches/{failed_id}", headers=bearer(fleet.admin)).json()["status"] in (
            "queued", "processing") and time.monotonic() < deadline:
        time.sleep(0.2)
    assert fleet.http.get(f"/v1/batches/{failed_id}", headers=bearer(fleet.admin)).json()["status"] == "done"
    assert not rec.errors, rec.errors
    page.close()
    # a viewer token: 403, and the page says so
    page, rec = open_map(context, fleet, fleet.viewer)
    page.click("#tab-ops")
    page.wait_for_selector("#ops-view[data-state=ready]", timeout=READY_MS)
    assert "needs an admin token" in page.locator("#ops-message").inner_text()
    assert page.locator("#ops-table tbody tr").count() == 0


def _failed_batch(fleet, label: str = "ops-car") -> tuple[str, str, str]:
    """A batch of a new car, processed, then marked failed: (batch_id, error, the car's token)."""
    import numpy as np

    from estimator.vehicle import THESIS_QUARTER_CAR
    from roadahead_sim.drive import simulate_drive
    from roadahead_sim.roads import iso8608_road
    from roadahead_sim.writer import to_batches

    v = register_vehicle(fleet.http, fleet.admin, label=label)
    rng = np.random.default_rng(5)
    road = iso8608_road("C", length_m=500, rng=rng)
    drive = simulate_drive(THESIS_QUARTER_CAR, road, speed_mps=20, sample_rate_hz=200, rng=rng, duration_s=15,
                           start_lat_lon=(10.0, 10.0), heading_deg=0.0)
    trip = "ops-trip" if label == "ops-car" else f"{label}-trip"  # the batch id follows from the trip
    (batch,) = to_batches(drive, 60.0, trip, start_time="2026-12-01T08:00:00.000Z")
    r = fleet.http.post("/v1/batches", content=json.dumps(batch).encode(),
                        headers={**bearer(v.token), "Content-Type": "application/json"})
    assert r.status_code == 202, r.text
    wait_done(fleet.http, v.token, [batch["batch_id"]])
    error = "RuntimeError: simulated failure of an earlier release"
    path = fleet.server.database_url.removeprefix("sqlite:///")
    with sqlite3.connect(path, timeout=30) as conn:
        conn.execute("UPDATE batches SET status = 'failed', error = ? WHERE batch_id = ?", (error, batch["batch_id"]))
    return batch["batch_id"], error, v.token


def _set_batch_status(fleet, batch_id: str, status: str) -> None:
    path = fleet.server.database_url.removeprefix("sqlite:///")
    with sqlite3.connect(path, timeout=30) as conn:
        conn.execute("UPDATE batches SET status = ? WHERE batch_id = ?", (status, batch_id))


def test_reprocess_is_offered_to_admins_only_and_a_409_is_shown(fleet, context):
    failed_id, error, vehicle_token = _failed_batch(fleet, label="ops-car-2")
    row = f'#ops-table tbody tr[data-batch-id="{failed_id}"]'
    # a vehicle token lists its own batches, the failed one too, but gets no Reprocess button
    page, rec = open_map(context, fleet, vehicle_token)
    page.click("#tab-ops")
    page.wait_for_selector(row, timeout=READY_MS)
    assert page.locator("#token-state").inner_text() == "token set (vehicle)"
    assert error in page.locator(row).inner_text()
    assert page.locator("button.reprocess").count() == 0
    assert not rec.errors, rec.errors
    page.close()
    # a viewer token, shown the admin's list (the server would say 403): still no Reprocess button
    page, rec = open_map(context, fleet, fleet.viewer)

    def admins_list(route):
        q = parse_qs(urlsplit(route.request.url).query)
        r = fleet.http.get("/v1/batches", params={k: v[0] for k, v in q.items()}, headers=bearer(fleet.admin))
        route.fulfill(status=r.status_code, content_type="application/json", body=r.content)

    page.route(lambda url: urlsplit(url).path == "/v1/batches", admins_list)
    page.click("#tab-ops")
    page.wait_for_selector(row, timeout=READY_MS)
    assert page.locator("#ops-table tbody tr").count() >= 1
    assert page.locator("button.reprocess").count() == 0
    assert not rec.errors, rec.errors
    page.close()
    # the admin: the button; but the batch was re-run meanwhile (done): the 409 is shown, the list reloaded
    page, rec = open_map(context, fleet, fleet.admin)
    page.click("#tab-ops")
    page.wait_for_selector(f"{row} button.reprocess", timeout=READY_MS)
    _set_batch_status(fleet, failed_id, "done")
    lists_before = sum(1 for r_ in rec.requests if urlsplit(r_.url).path == "/v1/batches")
    page.click(f"{row} button.reprocess")
    page.wait_for_function("() => /not reprocessed: .*only failed or queued/.test("
                           "document.getElementById('ops-message').textContent)", timeout=READY_MS)
    assert sum(1 for r_ in rec.requests if urlsplit(r_.url).path == "/v1/batches") > lists_before
    page.wait_for_selector(row, state="detached", timeout=READY_MS)  # no longer among the failed ones
    assert page.get_attribute("#ops-message", "data-kind") == "error"
    assert all("409" in e for e in rec.errors), rec.errors


# --------------------------------------------------------------------------- 8. paging, races, tiles


def config_route(page, fleet, **changes) -> None:
    """Serve /map/config.json with some of its values changed (the rest as the server says)."""
    def handler(route):
        response = route.fetch()
        route.fulfill(response=response, json={**response.json(), **changes})

    page.route(lambda url: urlsplit(url).path == "/map/config.json", handler)


def test_the_page_size_comes_from_the_config_and_every_page_is_drawn(fleet, context):
    page = context.new_page()
    rec = Recorder(page)
    config_route(page, fleet, segments_page_limit=3)
    page.goto(f"{fleet.url}{PAGE}#token={fleet.viewer}")
    page.wait_for_selector("#map[data-state=ready]", timeout=READY_MS)
    bbox = page.get_attribute("#map", "data-bbox")
    want = segments(fleet, bbox)
    assert set(drawn_ids(page)) == ids(want) and len(want) > 3
    calls = [parse_qs(urlsplit(u).query) for u in rec.urls() if urlsplit(u).path == "/v1/segments"]
    assert len(calls) == math.ceil(len(want) / 3) > 1, len(calls)  # next_cursor followed to the end
    assert all(q["limit"] == ["3"] and q["bbox"] == [bbox] for q in calls)
    assert "cursor" not in calls[0] and all("cursor" in q for q in calls[1:])
    assert page.evaluate("() => roadaheadMap.perf.refreshes.at(-1).pages") == len(calls)
    assert not rec.errors, rec.errors


def test_a_slow_answer_for_an_earlier_view_never_wins(fleet, context):
    page, rec = open_map(context, fleet, fleet.viewer)
    # pan along the road so that half of it leaves the view, then the other way so that the other half
    # does: the two views have different segments
    w, h = page.evaluate("() => { const s = roadaheadMap.map.getSize(); return [s.x, s.y]; }")
    extent = page.evaluate("""() => {
        const ps = [...document.querySelectorAll('.segment')].map(e => e.getBBox());
        const xs = ps.flatMap(p => [p.x, p.x + p.width]), ys = ps.flatMap(p => [p.y, p.y + p.height]);
        return [Math.max(...xs) - Math.min(...xs), Math.max(...ys) - Math.min(...ys)]; }""")
    along_x = extent[0] >= extent[1]
    step = (w if along_x else h) / 2

    def pan(k):
        page.evaluate("d => roadaheadMap.map.panBy(d, { animate: false })",
                      [k * step, 0] if along_x else [0, k * step])

    held = []

    def slow(route):
        if not held:
            held.append(route)  # the first refresh after the pan: answered only at the end
        else:
            route.continue_()

    segments_route(page, slow)
    g = generation(page)
    pan(+1)
    wait_until(page, lambda: held)
    first_bbox = parse_qs(urlsplit(held[0].request.url).query)["bbox"][0]
    pan(-2)
    page.wait_for_function(f"() => {{ const m = document.getElementById('map'); return m.dataset.state === 'ready'"
                           f" && +m.dataset.generation > {g} && m.dataset.bbox !== {json.dumps(first_bbox)}; }}",
                           timeout=READY_MS)
    final_bbox = page.get_attribute("#map", "data-bbox")
    want = ids(segments(fleet, final_bbox))
    assert want != ids(segments(fleet, first_bbox)) and want, "the two views should differ"
    release(held[0])  # the old view's answer comes in last (if the page had not dropped it)
    page.wait_for_timeout(800)
    assert page.get_attribute("#map", "data-state") == "ready"
    assert page.get_attribute("#map", "data-bbox") == final_bbox
    assert set(drawn_ids(page)) == want
    assert int(page.get_attribute("#map", "data-count")) == len(want)
    assert all("ERR" in e or "abort" in e.lower() for e in rec.errors), rec.errors


def test_the_tile_layer_loads_without_cors_and_the_bbox_stays_in_range(fleet, context):
    page = context.new_page()
    rec = Recorder(page)
    tiles = []

    def tile(route):
        tiles.append(route.request)
        route.fulfill(status=200, content_type="image/png", body=PNG)  # a plain tile server: no CORS header

    config_route(page, fleet, tile_url=f"{fleet.url}/test-tiles/{{z}}/{{x}}/{{y}}.png", tile_max_zoom=17)
    page.route(lambda url: urlsplit(url).path.startswith("/test-tiles/"), tile)
    page.goto(f"{fleet.url}{PAGE}#token={fleet.viewer}")
    page.wait_for_selector("#map[data-state=ready]", timeout=READY_MS)
    page.wait_for_selector(".leaflet-tile-loaded", timeout=READY_MS)
    assert tiles and page.locator(".leaflet-tile").count() >= 1
    assert page.eval_on_selector_all(".leaflet-tile", "els => els.filter(e => e.hasAttribute('crossorigin'))"
                                     ".length") == 0
    assert all(r.all_headers().get("sec-fetch-mode", "no-cors") == "no-cors" for r in tiles)
    assert page.evaluate("() => roadaheadMap.map.getMaxZoom()") == 17
    # zoomed right out on a wide screen the view is wider than the world: the bbox asked for is clamped
    page.set_viewport_size({"width": 2600, "height": 900})
    g = generation(page)
    page.evaluate("() => { const m = roadaheadMap.map; m.invalidateSize();"
                  " m.setView([0, 170], 2, { animate: false }); }")
    wait_refreshed(page, g)
    w, s_, e, n = map(float, page.get_attribute("#map", "data-bbox").split(","))
    assert -180 <= w < e <= 180 and -90 <= s_ < n <= 90
    assert (w, e) == (-180, 180)
    assert page.evaluate("() => roadaheadMap.map.getZoom()") == 2
    statuses = {r.url: r.response().status for r in rec.requests if urlsplit(r.url).path == "/v1/segments"}
    assert statuses and set(statuses.values()) == {200}, statuses
    assert not rec.errors, rec.errors


def test_the_config_is_read_with_the_token_and_the_tiles_come_without_the_servers_credentials(
        live_server_factory, context):
    """No fleet needed: an empty map with a tile server whose URL carries a user, a password and a key."""
    server = live_server_factory(tile_url="http://tile-user:tile-secret@tiles.invalid/{z}/{x}/{y}.png?apikey=k3y")
    page = context.new_page()
    rec = Recorder(page)
    tiles = []

    def tile(route):
        tiles.append(route.request.url)
        route.fulfill(status=200, content_type="image/png", body=PNG)

    page.route(lambda url: urlsplit(url).hostname == "tiles.invalid", tile)
    page.goto(f"{server.url}/map#token={server.admin_token}")
    page.wait_for_selector("#map[data-state=ready]", timeout=READY_MS)
    page.wait_for_selector(".leaflet-tile-loaded", timeout=READY_MS)
    paths = [urlsplit(r.url).path for r in rec.requests]
    assert paths.index("/map/session") < paths.index("/map/config.json")  # the token first
    (cfg_request,) = [r for r in rec.requests if urlsplit(r.url).path == "/map/config.json"]
    assert cfg_request.all_headers()["authorization"] == f"Bearer {server.admin_token}"
    assert tiles and all(urlsplit(u).query == "apikey=k3y" and "tile-secret" not in u and "tile-user" not in u
                         for u in tiles), tiles
    assert not rec.errors, rec.errors


# --------------------------------------------------------------------------- 9. the class table, the flag


def test_the_class_table_is_the_servers_read_once_without_a_token(fleet, context):
    page, rec = open_map(context, fleet, fleet.viewer)
    reads = [r for r in rec.requests if urlsplit(r.url).path == "/map/iso8608.json"]
    assert len(reads) == 1 and "authorization" not in reads[0].all_headers()
    served = fleet.http.get("/map/iso8608.json").json()
    got = page.evaluate("""async () => { const m = await import('/map/static/iso8608.js');
        return { n0: m.N0_CYCLES_PER_M, w: m.WAVINESS, band: m.ISO_BAND_CYCLES_PER_M,
                 classes: m.CLASSES.map((c) => [c.letter, c.lower, c.mean, """
                        """c.upper === Infinity ? null : c.upper]) }; }""")
    assert got == {"n0": served["n0_cycles_per_m"], "w": served["waviness"], "band": served["band_cycles_per_m"],
                   "classes": [[c["letter"], c["lower_gd_n0_m3"], c["mean_gd_n0_m3"], c["upper_gd_n0_m3"]]
                               for c in served["classes"]]}
    # the legend and the filters write the ranges as the page's own copy of the table did (edd1289)
    ranges = ["< 32", "32–128", "128–512", "512–2048", "2048–8192", "8192–32768", "32768–131072", "≥ 131072"]
    legend = page.eval_on_selector_all(".legend .legend-row span", "els => els.map(e => e.textContent)")
    assert legend == [f"{c}  {r}" for c, r in zip("ABCDEFGH", ranges, strict=False)] + ["no class (not yet fitted)"]
    titles = page.eval_on_selector_all("#class-filter label", "els => els.map(e => e.title)")
    assert titles == [f"Gd(n0) {r} ×10⁻⁶ m³" for r in ranges]
    assert not rec.errors, rec.errors
    page.close()
    # without the table the page does not start, and says so
    page = context.new_page()
    rec = Recorder(page)
    page.route(lambda url: urlsplit(url).path == "/map/iso8608.json",
               lambda route: route.fulfill(status=503, content_type="application/problem+json",
                                           body=json.dumps({"title": "down", "status": 503, "detail": "down"})))
    page.goto(f"{fleet.url}{PAGE}#token={fleet.viewer}")
    page.wait_for_selector("#map[data-state=error]", timeout=READY_MS)
    assert "the map failed to start" in page.locator("#status").inner_text()
    assert all("503" in e for e in rec.errors), rec.errors


def test_without_the_instrument_flag_the_page_puts_nothing_on_window(fleet, context):
    page, rec = open_map(context, fleet, fleet.viewer, instrument=False)
    want = ids(segments(fleet, page.get_attribute("#map", "data-bbox")))
    assert set(drawn_ids(page)) == want  # the same page otherwise
    assert page.evaluate("() => 'roadaheadMap' in window") is False
    assert not rec.errors, rec.errors
    page.close()
    page, rec = open_map(context, fleet, fleet.viewer)
    assert page.evaluate("() => Object.keys(window.roadaheadMap).sort()") == ["map", "perf", "stats"]
    perf = page.evaluate("() => roadaheadMap.perf")
    assert perf["refreshes"][-1]["segments"] == len(drawn_ids(page)) == len(want)
    assert perf["allAt"] >= perf["firstAt"] > 0
    assert page.evaluate("() => roadaheadMap.stats.requests") >= 3  # /map/session, /map/config.json, /v1/segments
    assert not rec.errors, rec.errors


# --------------------------------------------------------------------------- the page's edges, in process


def test_without_node_modules_the_map_answers_503_saying_to_run_make(tmp_path):
    from fastapi.testclient import TestClient

    from app.main import create_app

    settings = make_settings(fresh_sqlite_url(tmp_path), "a" * 32, node_modules_dir=str(tmp_path / "node_modules"))
    with TestClient(create_app(settings)) as c:
        for path in ("/map", "/map/vendor/leaflet/leaflet.css"):
            r = c.get(path)
            assert r.status_code == 503, (path, r.status_code)
            assert r.headers["content-type"].startswith("application/problem+json")
            assert "make" in r.json()["detail"]
        assert c.get("/healthz").status_code == 200  # the rest of the service is unaffected
        assert c.get("/map/static/map.js").status_code == 200


def test_the_config_needs_a_token_and_names_the_tile_layer_without_credentials(tmp_path):
    from fastapi.testclient import TestClient

    from app.main import create_app

    url = fresh_sqlite_url(tmp_path)
    admin = {"Authorization": "Bearer " + "a" * 32}
    with TestClient(create_app(make_settings(url, "a" * 32))) as c:
        assert c.get("/map/config.json", headers=admin).json()["tile_url"] is None
        r = c.get("/map")
        assert r.status_code == 200 and "<title>RoadAhead" in r.text
        assert "default-src 'self'" in r.headers["content-security-policy"]
        assert c.get("/map/session").status_code == 401  # the data calls need a token
    tiles = "https://{s}.tiles.example.org/{z}/{x}/{y}.png"
    with TestClient(create_app(make_settings(url, "a" * 32, tile_url=tiles))) as c:
        assert c.get("/map/config.json", headers=admin).json()["tile_url"] == tiles
        assert "img-src 'self' data: blob: https://*.tiles.example.org;" in c.get("/map").headers[
            "content-security-policy"]
    # a tile server's credentials: the user and password never leave; the key only to a token holder
    tiles = "https://user:pa%3Ass@{s}.tiles.example.org/{z}/{x}/{y}.png?apikey=k3y"
    with TestClient(create_app(make_settings(url, "a" * 32, tile_url=tiles))) as c:
        r = c.get("/map/config.json")
        assert r.status_code == 401 and "k3y" not in r.text
        r = c.get("/map/config.json", headers=admin)
        assert r.json()["tile_url"] == "https://{s}.tiles.example.org/{z}/{x}/{y}.png?apikey=k3y"
        assert "user" not in r.text and "pa%3Ass" not in r.text
        page = c.get("/map")
        assert "pa%3Ass" not in page.headers["content-security-policy"] and "k3y" not in page.text


def test_the_csp_names_the_tile_hosts_for_both_forms_of_subdomain_template():
    from app.map.router import content_security_policy

    def img_src(tile_url):
        csp = content_security_policy(tile_url)
        (directive,) = [d.strip() for d in csp.split(";") if d.strip().startswith("img-src")]
        return directive

    # {s} as the leftmost label: the one place CSP takes a wildcard
    assert img_src("https://{s}.tile.example.org/{z}/{x}/{y}.png") == (
        "img-src 'self' data: blob: https://*.tile.example.org")
    # {s} inside a label: no wildcard there in CSP, so Leaflet's default subdomains a, b, c are listed
    assert img_src("https://tile-{s}.example.org/{z}/{x}/{y}.png") == (
        "img-src 'self' data: blob: https://tile-a.example.org https://tile-b.example.org https://tile-c.example.org")
    assert img_src("https://maps.{s}.example.org:8443/{z}/{x}/{y}.png") == (
        "img-src 'self' data: blob: https://maps.a.example.org:8443 https://maps.b.example.org:8443"
        " https://maps.c.example.org:8443")
    # no templating in the host: that host; none configured: this origin only
    assert img_src("http://127.0.0.1:8080/{z}/{x}/{y}.png") == "img-src 'self' data: blob: http://127.0.0.1:8080"
    assert img_src(None) == "img-src 'self' data: blob:"
    assert img_src("https://{r}.example.org/{z}/{x}/{y}.png") == "img-src 'self' data: blob:"  # unknown template
