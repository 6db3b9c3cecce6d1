"""The map's road-events layer in a real headless Chromium, against a real server with features driven over.

One server (``live_server_factory``); the three validation cars drive once each a 700 m class A road with
potholes, bumps and a joint placed in it (``roadahead_sim.features.place_features``), uploaded in 10 s
batches and processed by the embedded worker, so that the events come from the detector and the pooling,
not from a fixture. The features lie in the first 560 m: a trip's last ~80 m yields no events (the
detector needs the profile past a feature) and each drive stops 30 m before the road's end.

Checked against the API (``GET /v1/events``, ``/v1/events/{id}``), through the test contract of
``docs/map.md``: each drawn event is ``.event[data-event-id]`` with ``kind-<kind>`` and ``sev-<severity>``,
its panel ``#event-detail``. The browser runs in Stockholm's time zone, so that "local time" differs from
the API's UTC. Chromium, Playwright and the helpers are those of ``test_map_browser.py``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from datetime import UTC, datetime, timedelta
from urllib.parse import parse_qs, urlsplit
from zoneinfo import ZoneInfo

import httpx
import pytest

from tests.browser.test_map_browser import (  # noqa: F401 (browser: a fixture)
    PAGE,
    READY_MS,
    SHOTS,
    Recorder,
    _need_chromium,
    browser,
    config_route,
    generation,
    release,
    wait_refreshed,
    wait_until,
)
from tests.factories.service import bearer, register_vehicle, wait_done

pytestmark = [pytest.mark.integration, pytest.mark.timeout(600)]

TZ = ZoneInfo("Europe/Stockholm")
ROAD_M = 700.0
#: (kind, centre [m], amplitude [m], length [m], shape): two kinds at least twice, all three severities.
FEATURES = (("pothole", 120.0, 0.065, 0.9, ""), ("bump", 200.0, 0.035, 3.0, "circular"),
            ("pothole", 290.0, 0.035, 1.2, ""), ("joint", 380.0, 0.03, 0.0, ""),
            ("bump", 470.0, 0.07, 3.5, "trapezoid"), ("pothole", 560.0, 0.02, 1.0, ""))
#: The CSV's property columns: the contract's properties in its order (docs/api.md, "Road events").
CONTRACT_COLUMNS = ["event_id", "kind", "segment_id", "heading_deg", "amplitude_m", "length_m", "severity",
                    "passes_detected", "passes_over", "vehicles", "confidence", "first_seen", "last_seen", "status"]


class Road:
    pass


@pytest.fixture(scope="module")
def road(live_server_factory):
    """The server, a viewer token, and the events the three cars' passes made."""
    _need_chromium()
    import numpy as np

    from roadahead_sim.drive import simulate_drive
    from roadahead_sim.features import Feature, place_features
    from roadahead_sim.fleet import DEMO_HEADING_DEG, DEMO_START_LAT_LON
    from roadahead_sim.roads import sectioned_road
    from roadahead_sim.validation import VALIDATION_CARS
    from roadahead_sim.writer import to_batches

    server = live_server_factory()
    f = Road()
    f.url = server.url
    f.http = httpx.Client(base_url=server.url, timeout=60.0)
    r = f.http.post("/v1/tokens", json={"role": "viewer", "label": "events-map"}, headers=bearer(server.admin_token))
    assert r.status_code == 201, r.text
    f.viewer = r.json()["token"]
    rng = np.random.default_rng(21)
    base, _joins = sectioned_road([("A", ROAD_M)], rng=rng)
    bumpy, _truth = place_features(base, [Feature(k, c, a, length, shape=s) for k, c, a, length, s in FEATURES])
    t0 = datetime.now(UTC) - timedelta(hours=2)
    uploads = []
    for k, name in enumerate(VALIDATION_CARS):
        vehicle = register_vehicle(f.http, server.admin_token, label=name, car=VALIDATION_CARS[name])
        speed = 12.0 + 2.0 * k  # m/s: town speeds, where a damper meets potholes
        drive = simulate_drive(VALIDATION_CARS[name], bumpy, speed_mps=speed, sample_rate_hz=500.0, rng=rng,
                               duration_s=(ROAD_M - 30.0) / speed, start_lat_lon=DEMO_START_LAT_LON,
                               heading_deg=DEMO_HEADING_DEG)
        start = (t0 + timedelta(minutes=10 * k)).isoformat().replace("+00:00", "Z")
        for b in to_batches(drive, 10.0, f"{name}-events-{k}", corner="FL", start_time=start):
            r = f.http.post("/v1/batches", content=json.dumps(b).encode(),
                            headers={**bearer(vehicle.token), "Content-Type": "application/json"})
            assert r.status_code == 202, r.text
            uploads.append((vehicle.token, b["batch_id"]))
    for token in {t for t, _ in uploads}:
        wait_done(f.http, token, [b for t, b in uploads if t == token], timeout=150)
    f.events = events(f, "-180,-90,180,90")
    kinds = {e["properties"]["kind"] for e in f.events}
    bands = {e["properties"]["severity"] for e in f.events}
    assert len(f.events) >= 4 and len(kinds) >= 2 and len(bands) >= 2, [e["properties"] for e in f.events]
    yield f
    f.http.close()


def events(f, bbox: str, **filters) -> list[dict]:
    """Every event the API lists for ``bbox`` (following next_cursor), as the page would ask."""
    out, cursor = [], None
    while True:
        params = {"bbox": bbox, "limit": 10000, **filters}
        if cursor:
            params["cursor"] = cursor
        r = f.http.get("/v1/events", params=params, headers=bearer(f.viewer))
        assert r.status_code == 200, r.text
        out += r.json()["features"]
        cursor = r.json()["next_cursor"]
        if not cursor:
            return out


def ids(features) -> set[str]:
    return {ft["properties"]["event_id"] for ft in features}


@pytest.fixture()
def context(browser):  # noqa: F811 (the fixture imported above)
    ctx = browser.new_context(viewport={"width": 1400, "height": 900}, accept_downloads=True,
                              timezone_id="Europe/Stockholm", locale="sv-SE")
    yield ctx
    ctx.close()


def open_map(context, f):
    page = context.new_page()
    rec = Recorder(page)
    page.goto(f"{f.url}{PAGE}#token={f.viewer}")
    page.wait_for_selector("#map[data-state=ready]", timeout=READY_MS)
    return page, rec


def drawn_events(page) -> list[str]:
    return page.eval_on_selector_all(".event[data-event-id]", "els => els.map(e => e.dataset.eventId)")


def event_calls(rec) -> list[dict]:
    return [parse_qs(urlsplit(u).query) for u in rec.urls() if urlsplit(u).path == "/v1/events"]


def isolated(f) -> list[str]:
    """The events with no other within ~20 m (a marker that no other covers on the screen), by event_id."""
    pts = {e["properties"]["event_id"]: e["geometry"]["coordinates"] for e in f.events}
    far = lambda a, b: max(abs(a[0] - b[0]) / 2, abs(a[1] - b[1])) > 2e-4  # noqa: E731 (degrees, ~20 m)
    return sorted(i for i, p in pts.items() if all(far(p, q) for j, q in pts.items() if j != i))


def settled(page, cond) -> None:
    """Wait until the map is ready and ``cond()`` holds (the refresh after a few quick clicks is debounced)."""
    wait_until(page, lambda: page.get_attribute("#map", "data-state") == "ready" and cond())


def local(rfc3339: str) -> str:
    """An API time as the page writes it in the browser's local time (format.js fmtLocalTime)."""
    t = datetime.fromisoformat(rfc3339.replace("Z", "+00:00")).astimezone(TZ)
    off = int(t.utcoffset().total_seconds() // 60)
    zone = "UTC" if off == 0 else f"UTC{'+' if off > 0 else '-'}{abs(off) // 60:02d}:{abs(off) % 60:02d}"
    return t.strftime("%Y-%m-%d %H:%M:%S ") + zone


# --------------------------------------------------------------------------- the layer


def test_the_events_drawn_are_the_apis_with_a_symbol_per_kind_sized_by_severity(road, context):
    page, rec = open_map(context, road)
    bbox = page.get_attribute("#map", "data-bbox")
    want = events(road, bbox)
    got = drawn_events(page)
    assert len(got) == len(set(got)) == len(want) == int(page.get_attribute("#map", "data-event-count"))
    assert set(got) == ids(want) == ids(road.events)  # the page opens on the data
    calls = event_calls(rec)
    assert calls and all(q["bbox"] == [bbox] and "kind" not in q and "severity" not in q for q in calls)
    marks = {m["id"]: m for m in page.eval_on_selector_all(".event[data-event-id]", """els => els.map(e => ({
        id: e.dataset.eventId, cls: e.getAttribute('class').split(' '), tab: e.getAttribute('tabindex'),
        role: e.getAttribute('role'), label: e.getAttribute('aria-label'),
        shape: e.querySelector('.shape').tagName, letter: e.querySelector('.letter').textContent,
        px: e.querySelector('svg').getBoundingClientRect().width }))""")}
    shape_of, letter_of, px_of = {}, {}, {}
    for ft in want:
        p, m = ft["properties"], marks[ft["properties"]["event_id"]]
        assert f"kind-{p['kind']}" in m["cls"] and f"sev-{p['severity']}" in m["cls"], m
        assert m["tab"] == "0" and m["role"] == "button" and p["kind"] in m["label"] and p["severity"] in m["label"]
        # one symbol per kind, one size per severity
        assert shape_of.setdefault(p["kind"], m["shape"]) == m["shape"]
        assert letter_of.setdefault(p["kind"], m["letter"]) == m["letter"] == p["kind"][0].upper()
        assert px_of.setdefault(p["severity"], m["px"]) == m["px"]
    assert len(set(shape_of.values())) == len(shape_of)  # the kinds differ in shape, not colour alone
    order = [px_of[s] for s in ("low", "medium", "high") if s in px_of]
    assert order == sorted(order) and len(set(order)) == len(order)
    # the legend: the three kinds' symbols and the three severities' sizes
    rows = page.eval_on_selector_all(".legend .legend-event-row", """rs => rs.map(r => ({
        kind: r.dataset.eventKind || null, sev: r.dataset.severity || null, text: r.innerText,
        shape: r.querySelector('.shape').tagName }))""")
    assert [r["kind"] for r in rows if r["kind"]] == ["pothole", "bump", "joint"]
    assert [r["sev"] for r in rows if r["sev"]] == ["low", "medium", "high"]
    assert all(shape_of.get(r["kind"], r["shape"]) == r["shape"] for r in rows if r["kind"])
    assert f"{len(want)} road events" in page.locator("#status").inner_text()
    assert not rec.errors, rec.errors
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SHOTS / "events.png"))


# --------------------------------------------------------------------------- the detail


def test_a_click_shows_the_detections_and_first_and_last_seen_in_local_time(road, context):
    page, rec = open_map(context, road)
    alone = isolated(road)
    ft = max((e for e in road.events if e["properties"]["event_id"] in alone),
             key=lambda x: (x["properties"]["passes_detected"], x["properties"]["event_id"]))
    eid = ft["properties"]["event_id"]
    assert page.locator("#event-detail").is_hidden()
    page.locator(f'.event[data-event-id="{eid}"]').click()
    page.wait_for_selector(f'#event-detail[data-state=ready][data-event-id="{eid}"]', timeout=READY_MS)
    detail = road.http.get(f"/v1/events/{eid}", headers=bearer(road.viewer)).json()
    p = detail["properties"]
    field = lambda k: page.locator(f'#event-detail-props dd[data-field="{k}"]').inner_text()  # noqa: E731
    assert page.locator("#event-detail-id").inner_text() == eid
    assert field("kind") == p["kind"] and field("severity") == p["severity"]
    assert field("amplitude_m") == f"{round(p['amplitude_m'] * 1000)} mm"
    assert field("length_m") == f"{p['length_m']:.2f} m"
    assert field("passes") == f"{p['passes_detected']} / {p['passes_over']}"
    assert field("vehicles") == str(p["vehicles"]) and field("confidence") == f"{p['confidence']:.2f}"
    assert field("first_seen") == local(p["first_seen"]) != p["first_seen"]
    assert field("last_seen") == local(p["last_seen"])
    # the detections, newest first, as the API gives them
    rows = page.eval_on_selector_all("#event-detections tbody tr", """rs => rs.map(r => ({ pass: r.dataset.passId,
        time: r.cells[0].textContent, kind: r.cells[1].textContent, size: r.cells[2].textContent }))""")
    assert len(rows) == len(detail["detections"]) >= 1
    for row, d in zip(rows, detail["detections"], strict=True):
        assert (row["pass"], row["time"], row["kind"]) == (d["pass_id"], local(d["detected_at"]), d["kind"])
        assert row["size"] == str(round(d["amplitude_m"] * 1000))
    assert page.eval_on_selector_all(".event.selected", "els => els.map(e => e.dataset.eventId)") == [eid]
    # the keyboard: another event by Enter, Escape closes and gives the focus back to its marker
    other = next(e["properties"]["event_id"] for e in road.events if e["properties"]["event_id"] != eid)
    page.locator(f'.event[data-event-id="{other}"]').focus()
    page.keyboard.press("Enter")
    page.wait_for_selector(f'#event-detail[data-state=ready][data-event-id="{other}"]', timeout=READY_MS)
    assert page.evaluate("() => document.activeElement.id") == "event-detail"
    page.keyboard.press("Escape")
    assert page.locator("#event-detail").is_hidden()
    assert page.evaluate("() => document.activeElement.dataset.eventId") == other
    assert page.locator(".event.selected").count() == 0
    # one panel at a time: a segment's closes the event's
    page.locator(f'.event[data-event-id="{eid}"]').click()
    page.wait_for_selector("#event-detail[data-state=ready]", timeout=READY_MS)
    page.locator(".segment[data-segment-id]").first.focus()
    page.keyboard.press("Enter")
    page.wait_for_selector("#segment-detail[data-state=ready]", timeout=READY_MS)
    assert page.locator("#event-detail").is_hidden()
    assert not rec.errors, rec.errors


def test_a_slow_event_answer_never_shows_under_another_event(road, context):
    page, rec = open_map(context, road)
    first, second, third = isolated(road)[:3]
    page.locator(f'.event[data-event-id="{first}"]').click()
    page.wait_for_selector(f'#event-detail[data-state=ready][data-event-id="{first}"]', timeout=READY_MS)
    held = []

    def detail(route):
        if not held:
            held.append(route)
        else:
            route.continue_()

    page.route(lambda url: urlsplit(url).path.startswith("/v1/events/"), detail)
    page.locator(f'.event[data-event-id="{second}"]').click()
    wait_until(page, lambda: held)
    assert page.get_attribute("#event-detail", "data-state") == "loading"
    assert page.locator("#event-detail-id").inner_text() == second
    assert page.locator("#event-detail-props dt").count() == 0 and page.locator("#event-detections tr").count() == 0
    page.locator(f'.event[data-event-id="{third}"]').click()
    page.wait_for_selector(f'#event-detail[data-state=ready][data-event-id="{third}"]', timeout=READY_MS)
    release(held[0])
    page.wait_for_timeout(500)
    assert page.get_attribute("#event-detail", "data-event-id") == third
    assert page.locator("#event-detail-id").inner_text() == third
    detail = road.http.get(f"/v1/events/{third}", headers=bearer(road.viewer)).json()
    assert page.locator("#event-detections tbody tr").count() == len(detail["detections"])
    assert page.eval_on_selector_all(".event.selected", "els => els.map(e => e.dataset.eventId)") == [third]
    assert all("net::ERR" in e or "abort" in e.lower() for e in rec.errors), rec.errors


# --------------------------------------------------------------------------- the filters


def test_the_kind_and_severity_filters_change_what_is_drawn(road, context):
    page, rec = open_map(context, road)
    bbox = page.get_attribute("#map", "data-bbox")
    everything = events(road, bbox)
    count = lambda key: {v: sum(e["properties"][key] == v for e in everything)  # noqa: E731
                         for v in {e["properties"][key] for e in everything}}
    kinds, bands = count("kind"), count("severity")
    gone = max(kinds, key=kinds.get)  # the most frequent kind
    keep = [k for k in ("pothole", "bump", "joint") if k != gone]
    g = generation(page)
    page.locator(f"#ev-kind-{gone}").uncheck()
    wait_refreshed(page, g)
    want = events(road, bbox, kind=",".join(keep))
    assert set(drawn_events(page)) == ids(want) == {e["properties"]["event_id"] for e in everything
                                                    if e["properties"]["kind"] != gone} != set()
    assert event_calls(rec)[-1]["kind"] == [",".join(keep)]
    g = generation(page)
    page.locator(f"#ev-kind-{gone}").check()
    wait_refreshed(page, g)
    assert set(drawn_events(page)) == ids(everything) and "kind" not in event_calls(rec)[-1]
    # one severity only
    band = max(bands, key=bands.get)
    g = generation(page)
    for s in ("low", "medium", "high"):
        if s != band:
            page.locator(f"#ev-sev-{s}").uncheck()
    wait_refreshed(page, g)
    settled(page, lambda: event_calls(rec)[-1].get("severity") == [band])
    assert set(drawn_events(page)) == ids(events(road, bbox, severity=band)) == {
        e["properties"]["event_id"] for e in everything if e["properties"]["severity"] == band} != set()
    assert all(f"sev-{band}" in c for c in page.eval_on_selector_all(".event", "els => els.map(e => e.className)"))
    # no kind at all: nothing drawn, nothing asked; the segments stay
    segments_drawn = page.locator(".segment[data-segment-id]").count()
    calls = len(event_calls(rec))
    g = generation(page)
    page.evaluate("""() => { for (const k of ['pothole', 'bump', 'joint']) {  // at once: one refresh after them
        const cb = document.getElementById(`ev-kind-${k}`); cb.checked = false;
        cb.dispatchEvent(new Event('change')); } }""")
    wait_refreshed(page, g)
    assert drawn_events(page) == [] and len(event_calls(rec)) == calls
    assert page.locator(".segment[data-segment-id]").count() == segments_drawn > 0
    assert not rec.errors, rec.errors


# --------------------------------------------------------------------------- the export


def test_the_event_export_holds_what_is_drawn(road, context):
    page, rec = open_map(context, road)
    kinds = sorted({e["properties"]["kind"] for e in road.events})
    g = generation(page)
    page.locator(f"#ev-kind-{kinds[0]}").uncheck()  # export after a filter: what is drawn, not everything
    wait_refreshed(page, g)
    shown = set(drawn_events(page))
    assert shown and shown != ids(road.events)
    bbox = page.get_attribute("#map", "data-bbox")
    assert page.locator("#export-events-geojson").is_enabled() and page.locator("#export-events-csv").is_enabled()
    with page.expect_download() as info:
        page.click("#export-events-geojson")
    dl = info.value
    assert dl.suggested_filename.startswith("roadahead-events-") and dl.suggested_filename.endswith(".geojson")
    doc = json.loads(open(dl.path(), encoding="utf-8").read())
    assert doc["type"] == "FeatureCollection"
    assert doc["roadahead_export"]["bbox"] == bbox
    assert doc["roadahead_export"]["filters"] == {"kind": ",".join(k for k in ("pothole", "bump", "joint")
                                                                   if k != kinds[0])}
    assert ids(doc["features"]) == shown and len(doc["features"]) == len(shown)
    api = {e["properties"]["event_id"]: e for e in events(road, bbox)}
    for ft in doc["features"]:
        assert ft["geometry"]["type"] == "Point" and ft == api[ft["properties"]["event_id"]]
    with page.expect_download() as info:
        page.click("#export-events-csv")
    dl = info.value
    assert dl.suggested_filename.startswith("roadahead-events-") and dl.suggested_filename.endswith(".csv")
    text = open(dl.path(), encoding="utf-8").read()
    header = next(csv.reader(io.StringIO(text)))
    assert header[:len(CONTRACT_COLUMNS)] == CONTRACT_COLUMNS and header[-2:] == ["lon", "lat"]
    rows = list(csv.DictReader(io.StringIO(text)))
    assert {r["event_id"] for r in rows} == shown and len(rows) == len(shown)
    for r in rows:
        ft = api[r["event_id"]]
        lon, lat = ft["geometry"]["coordinates"]
        assert float(r["lon"]) == pytest.approx(lon, abs=1e-7) and float(r["lat"]) == pytest.approx(lat, abs=1e-7)
        for k in CONTRACT_COLUMNS:
            v = ft["properties"][k]
            assert r[k] == ("" if v is None else str(v)) or float(r[k]) == pytest.approx(v), (k, r[k], v)
    # the segments' export is still the segments'
    with page.expect_download() as info:
        page.click("#export-geojson")
    assert info.value.suggested_filename.startswith("roadahead-segments-")
    seg = json.loads(open(info.value.path(), encoding="utf-8").read())
    assert seg["features"] and all(ft["geometry"]["type"] == "LineString" for ft in seg["features"])
    assert not rec.errors, rec.errors


# --------------------------------------------------------------------------- paging and a failed listing


def test_every_page_of_events_is_drawn_and_a_failed_listing_says_so(road, context):
    page = context.new_page()
    rec = Recorder(page)
    config_route(page, road, events_page_limit=2)
    page.goto(f"{road.url}{PAGE}#token={road.viewer}")
    page.wait_for_selector("#map[data-state=ready]", timeout=READY_MS)
    bbox = page.get_attribute("#map", "data-bbox")
    want = events(road, bbox)
    assert set(drawn_events(page)) == ids(want) and len(want) > 2
    calls = event_calls(rec)
    assert len(calls) == math.ceil(len(want) / 2) > 1, calls  # next_cursor followed to the end
    assert all(q["limit"] == ["2"] and q["bbox"] == [bbox] for q in calls)
    assert "cursor" not in calls[0] and all("cursor" in q for q in calls[1:])
    assert not rec.errors, rec.errors
    # the events' listing fails: the map says so and offers no export until a refresh completes
    page.route(lambda url: urlsplit(url).path == "/v1/events",
               lambda route: route.fulfill(status=500, content_type="application/problem+json",
                                           body=json.dumps({"title": "boom", "detail": "boom"})))
    g = generation(page)
    page.locator("#ev-sev-low").uncheck()
    page.wait_for_function(f"() => document.getElementById('map').dataset.state === 'error'"
                           f" && +document.getElementById('map').dataset.generation > {g}", timeout=READY_MS)
    assert "could not load the road events: 500: boom" in page.locator("#status").inner_text()
    assert page.locator("#export-events-geojson").is_disabled() and page.locator("#export-geojson").is_disabled()
    page.unroute_all()
    g = generation(page)
    page.locator("#ev-sev-low").check()
    wait_refreshed(page, g)
    assert set(drawn_events(page)) == ids(want) and page.locator("#export-events-csv").is_enabled()
    assert all("500" in e for e in rec.errors), rec.errors
