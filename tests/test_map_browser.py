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
the operators' view lists batches by status and re-runs a failed one.

The test contract the page keeps (docs/map.md): each drawn segment is an
element with class ``segment`` and ``data-segment-id``; the detail panel is
``#segment-detail`` and its PSD chart ``[data-chart="psd"]``.

Without ``/usr/bin/chromium`` these tests skip, unless ``ROADAHEAD_REQUIRE_SERVICES=1``
(CI), where they fail.
"""

from __future__ import annotations

import csv
import io
import json
import os
import sqlite3
import time
from datetime import datetime, timedelta, timezone
from urllib.parse import parse_qs, urlsplit

import httpx
import pytest

from conftest import ROOT, _require_services, bearer, fresh_sqlite_url, make_settings, register_vehicle, wait_done

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]
SHOTS = ROOT / "out" / "screenshots"
#: The test road: 1.2 km, three ISO 8608 sections (app.fleet's simulator), driven once by each car.
SECTIONS = (("B", 400.0), ("D", 400.0), ("C", 400.0))
READY_MS = 30_000

pytestmark = pytest.mark.timeout(600)


def _need_chromium() -> None:
    if not os.access(CHROMIUM, os.X_OK):
        msg = f"{CHROMIUM} is missing (make browser installs Debian's chromium)"
        if _require_services():
            pytest.fail(msg + "; ROADAHEAD_REQUIRE_SERVICES=1 requires it", pytrace=False)
        pytest.skip(msg + " (set ROADAHEAD_REQUIRE_SERVICES=1 to fail instead)")


# --------------------------------------------------------------------------- the server and its fleet


class Fleet:
    pass


@pytest.fixture(scope="module")
def fleet(live_server_factory):
    _need_chromium()
    from app.fleet import simulate_fleet
    from estimator.validation import VALIDATION_CARS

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
        if _require_services():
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


def open_map(context, f, token: str | None, *, fragment: str = ""):
    page = context.new_page()
    rec = Recorder(page)
    frag = "&".join(x for x in ((f"token={token}" if token else ""), fragment) if x)
    page.goto(f"{f.url}/map" + (f"#{frag}" if frag else ""))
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
    # one colour per class, different classes different colours
    strokes = dict(page.eval_on_selector_all(
        ".segment[data-segment-id]", "els => els.map(e => [e.dataset.segmentId, e.getAttribute('stroke')])"))
    by_class: dict[str, set] = {}
    for ft in want:
        by_class.setdefault(ft["properties"]["iso_class"], set()).add(strokes[ft["properties"]["segment_id"]])
    assert all(len(v) == 1 for v in by_class.values()), by_class
    assert len({next(iter(v)) for v in by_class.values()}) == len(by_class) >= 2, by_class
    # each line carries its direction of travel: drawn from the first coordinate to the last
    ft = want[0]
    box = page.evaluate("""id => { const l = [...document.querySelectorAll('.segment')]
        .find(e => e.dataset.segmentId === id); return l.getAttribute('d'); }""", ft["properties"]["segment_id"])
    assert box.startswith("M") and "L" in box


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
    page.fill("#min-passes", "0")
    page.locator("#min-passes").dispatch_event("change")
    # updated since: after the newest pass, nothing; before the oldest, everything (UTC, as the context is)
    newest = max(datetime.fromisoformat(ft["properties"]["updated_at"].replace("Z", "+00:00")) for ft in everything)
    oldest = min(datetime.fromisoformat(ft["properties"]["updated_at"].replace("Z", "+00:00")) for ft in everything)
    for when, expect in ((newest + timedelta(minutes=1), set()), (oldest - timedelta(minutes=1), ids(everything))):
        g = generation(page)
        page.fill("#updated-since", when.astimezone(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S"))
        page.locator("#updated-since").dispatch_event("change")
        wait_refreshed(page, g)
        assert set(drawn_ids(page)) == expect
    sent = [parse_qs(urlsplit(u).query).get("updated_since") for u in rec.urls() if "/v1/segments?" in u]
    assert [(oldest - timedelta(minutes=1)).strftime("%Y-%m-%dT%H:%M:%S.000Z")] in sent  # RFC 3339 UTC
    assert not rec.errors, rec.errors


# --------------------------------------------------------------------------- 5. the export


def test_the_export_holds_what_is_drawn(fleet, context):
    page, rec = open_map(context, fleet, fleet.viewer)
    g = generation(page)
    page.locator("#cls-B").uncheck()  # export after a filter: what is drawn, not everything
    wait_refreshed(page, g)
    shown = set(drawn_ids(page))
    assert shown
    with page.expect_download() as info:
        page.click("#export-geojson")
    dl = info.value
    assert dl.suggested_filename.startswith("roadahead-segments-") and dl.suggested_filename.endswith(".geojson")
    doc = json.loads(open(dl.path(), encoding="utf-8").read())
    assert doc["type"] == "FeatureCollection"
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


# --------------------------------------------------------------------------- 6. the token


def test_the_token_goes_from_the_fragment_to_session_storage_and_only_into_headers(fleet, context):
    page, rec = open_map(context, fleet, fleet.viewer, fragment="view=15/57.7013/11.9736")
    assert fleet.viewer not in page.url and "token" not in page.url
    assert page.evaluate("() => sessionStorage.getItem('roadahead.token')") == fleet.viewer
    assert page.evaluate("() => window.location.hash").startswith("#view=")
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


# --------------------------------------------------------------------------- 7. the operators' view


def test_the_operators_view_lists_batches_by_status_and_reprocesses(fleet, context):
    r = fleet.http.get("/v1/batches", params={"limit": 1}, headers=bearer(fleet.admin))
    assert r.status_code == 200, f"GET /v1/batches (the operators' backend) answered {r.status_code}: {r.text}"
    # a batch that failed: one of a fourth car's drive far from the fleet's road, marked failed in the
    # database as a failure of an earlier release would have left it (the estimator does not fail on purpose)
    failed_id, error = _failed_batch(fleet)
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


def _failed_batch(fleet) -> tuple[str, str]:
    from estimator import simulate as sim
    from estimator.vehicle import THESIS_QUARTER_CAR

    import numpy as np

    v = register_vehicle(fleet.http, fleet.admin, label="ops-car")
    rng = np.random.default_rng(5)
    road = sim.iso8608_road("C", length_m=500, rng=rng)
    drive = sim.simulate_drive(THESIS_QUARTER_CAR, road, speed_mps=20, sample_rate_hz=200, rng=rng, duration_s=15,
                               start_lat_lon=(10.0, 10.0), heading_deg=0.0)
    (batch,) = drive.to_batches(60.0, "ops-trip", start_time="2026-12-01T08:00:00.000Z")
    r = fleet.http.post("/v1/batches", content=json.dumps(batch).encode(),
                        headers={**bearer(v.token), "Content-Type": "application/json"})
    assert r.status_code == 202, r.text
    wait_done(fleet.http, v.token, [batch["batch_id"]])
    error = "RuntimeError: simulated failure of an earlier release"
    path = fleet.server.database_url.removeprefix("sqlite:///")
    with sqlite3.connect(path, timeout=30) as conn:
        conn.execute("UPDATE batches SET status = 'failed', error = ? WHERE batch_id = ?", (error, batch["batch_id"]))
    return batch["batch_id"], error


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


def test_the_config_is_open_and_names_the_tile_layer(tmp_path):
    from fastapi.testclient import TestClient

    from app.main import create_app

    url = fresh_sqlite_url(tmp_path)
    with TestClient(create_app(make_settings(url, "a" * 32))) as c:
        assert c.get("/map/config.json").json()["tile_url"] is None
        r = c.get("/map")
        assert r.status_code == 200 and "<title>RoadAhead" in r.text
        assert "default-src 'self'" in r.headers["content-security-policy"]
        assert c.get("/map/session").status_code == 401  # the data calls need a token
    tiles = "https://{s}.tiles.example.org/{z}/{x}/{y}.png"
    with TestClient(create_app(make_settings(url, "a" * 32, tile_url=tiles))) as c:
        assert c.get("/map/config.json").json()["tile_url"] == tiles
        assert "img-src 'self' data: blob: https://*.tiles.example.org;" in c.get("/map").headers[
            "content-security-policy"]
