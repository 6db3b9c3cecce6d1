"""Road events in the stream (estimator.events in TripProcessor): chunks, trip states, sizes, severity."""

import math

import numpy as np
import pytest

from estimator import events as ev
from estimator.events import EVENT_KINDS, RoadEvent, detect_profile_events, severity
from estimator.trip import ProcessingConfig, TripProcessor
from estimator.trip_state import STATE_VERSION
from estimator.vehicle import THESIS_QUARTER_CAR as CAR
from roadahead_sim.drive import simulate_drive
from roadahead_sim.features import Feature, place_features
from roadahead_sim.roads import iso8608_road

FS = 500.0
FEATURES = [Feature("pothole", 120.0, 0.05, 1.0), Feature("bump", 230.0, 0.07, 3.0, shape="trapezoid"),
            Feature("joint", 330.0, 0.025), Feature("pothole", 420.0, 0.03, 0.6)]


@pytest.fixture(scope="module")
def drive():
    rng = np.random.default_rng(11)
    road, truth = place_features(iso8608_road("B", length_m=620.0, rng=rng), FEATURES)
    return simulate_drive(CAR, road, speed_mps=15.0, sample_rate_hz=FS, rng=rng, duration_s=38.0), truth


def _inputs(d, sl):
    lo, hi = (sl.start or 0) / FS, (d.n_samples if sl.stop is None else sl.stop) / FS
    g = (d.gps.t_s >= lo) & (d.gps.t_s < hi)
    return {"sprung_accel_mps2": d.sprung_accel_mps2[sl], "deflection_m": d.deflection_m[sl],
            "speed_mps": d.measured_speed_mps[sl], "damper_current_a": d.damper_current_a[sl],
            "lat": d.gps.lat[g], "lon": d.gps.lon[g], "heading_deg": d.gps.heading_deg[g], "gps_time_s": d.gps.t_s[g]}


def _run(d, chunk_s: float | None):
    tp = TripProcessor(CAR, FS)
    n = d.n_samples if chunk_s is None else int(round(chunk_s * FS))
    taken: list[RoadEvent] = []
    for i in range(0, d.n_samples, n):
        sl = slice(i, i + n)
        tp.feed(**_inputs(d, sl))
        got = tp.take_events()
        assert [e.distance_m for e in got] == sorted(e.distance_m for e in got)
        taken += got
    res = tp.finish()
    taken += tp.take_events()
    assert [e.to_dict() for e in taken] == [e.to_dict() for e in res.events]
    return res.events


def _same(a, b):
    assert [e.kind for e in a] == [e.kind for e in b]
    for x, y in zip(a, b, strict=True):
        for k, v in x.to_dict().items():
            w = y.to_dict()[k]
            assert (v == w) if isinstance(v, str) or v is None else v == pytest.approx(w, rel=1e-9, abs=1e-12), k


def test_the_features_are_found_sized_and_placed(drive):
    d, truth = drive
    events = _run(d, None)
    x0 = d.distance_m[0]
    assert len(events) == len(truth)
    for e, t in zip(events, truth, strict=True):
        assert e.kind == t.kind
        assert abs(e.distance_m + x0 - t.center_m) < 0.5
        assert abs(e.amplitude_m - t.effective_amplitude_m) < 0.35 * t.effective_amplitude_m
        assert e.lat is not None and e.lon is not None and e.heading_deg is not None and e.score >= 6.0
        assert e.speed_mps == pytest.approx(15.0, abs=0.3)
        assert abs(e.center_time_s - (t.center_m - x0) / 15.0) < 0.1
        assert set(e.to_dict()) == {"kind", "distance_m", "center_time_s", "lat", "lon", "heading_deg",
                                    "amplitude_m", "length_m", "speed_mps", "score"}
    pulses = [(e, t) for e, t in zip(events, truth, strict=True) if t.kind != "joint"]
    assert all(abs(e.length_m - t.length_m) < 0.5 * t.length_m + 0.2 for e, t in pulses)


def test_chunk_lengths_do_not_change_the_events(drive):
    d, _ = drive
    whole = _run(d, None)
    assert len(whole) >= 3
    _same(_run(d, 0.37), whole)
    _same(_run(d, 10.0), whole)


def test_events_carry_across_trip_states(drive):
    d, _ = drive
    whole = _run(d, None)
    tp = TripProcessor(CAR, FS)
    cut = int(16.3 * FS)  # mid-trip: after the first feature, events pending and undecided
    tp.feed(**_inputs(d, slice(0, cut)))
    header, arrays = tp.to_state()
    assert header["version"] == STATE_VERSION == 2 and "events" in header
    tp2 = TripProcessor.from_state(header, arrays, car=CAR)
    tp2.feed(**_inputs(d, slice(cut, None)))
    tp2.finish()
    _same(tp2.take_events(), whole)  # the pending ones came across untaken, the rest after


def test_finish_events_decides_the_last_stretch_of_a_trip_left_open(drive):
    d, truth = drive
    cut = int(31.0 * FS)  # some 465 m: the pothole at 420 m lies in the last ~80 m, not decided in the stream
    tp = TripProcessor(CAR, FS)
    tp.feed(**_inputs(d, slice(0, cut)))
    streamed = tp.take_events()
    tail = tp.finish_events()
    x0 = d.distance_m[0]
    assert [round(e.distance_m + x0) for e in tail] == [420] and tail[0].kind == truth[-1].kind == "pothole"
    assert all(e.distance_m > streamed[-1].distance_m for e in tail)
    ref = TripProcessor(CAR, FS)
    ref.feed(**_inputs(d, slice(0, cut)))
    _same(streamed + tail, ref.finish().events)  # what finish() would have given
    assert tp.finish_events() == [] and tp.take_events() == []  # decided once


def test_a_version_1_state_still_loads_and_detects_from_its_tail(drive):
    d, truth = drive
    tp = TripProcessor(CAR, FS)
    cut = int(20.0 * FS)
    tp.feed(**_inputs(d, slice(0, cut)))
    header, arrays = tp.to_state()
    old_header = {k: v for k, v in header.items() if k != "events"}
    old_header["version"] = 1
    old_header["config"] = {k: v for k, v in header["config"].items() if k != "events"}
    old_arrays = {k: v for k, v in arrays.items() if not k.startswith("events.")}
    tp1 = TripProcessor.from_state(old_header, old_arrays, car=CAR)
    tp1.feed(**_inputs(d, slice(cut, None)))
    res = tp1.finish()
    later = [t for t in truth if t.center_m - d.distance_m[0] > tp._buf_start * 0.05 + 10.0]
    assert [e.kind for e in res.events][-len(later):] == [t.kind for t in later]
    assert all(e.distance_m >= tp._buf_start * 0.05 for e in res.events)


@pytest.mark.parametrize("windows", ["absent", "other"])
def test_a_state_of_other_statistics_windows_restarts_the_detector_at_its_tail(drive, windows):
    """A version 2 state written before the windows changed (no ``windows``), or with others: its residuals are
    not this detector's, so it starts afresh at the buffered tail, as from version 1; the same state with this
    detector's windows continues where it was."""
    d, truth = drive
    tp = TripProcessor(CAR, FS)
    cut = int(20.0 * FS)
    tp.feed(**_inputs(d, slice(0, cut)))
    header, arrays = tp.to_state()
    assert header["events"]["windows"] == tp._detector.window_spec()
    head = {k: v for k, v in header["events"].items() if k != "windows"}
    if windows == "other":
        head["windows"] = [w + 1 for w in header["events"]["windows"]]
    tp1 = TripProcessor.from_state(dict(header, events=head), arrays, car=CAR)
    assert tp1._detector.start == tp._buf_start != tp._detector.start  # afresh, from the tail
    tp1.feed(**_inputs(d, slice(cut, None)))
    res = tp1.finish()
    later = [t for t in truth if t.center_m - d.distance_m[0] > tp._buf_start * 0.05 + 10.0]
    assert [e.kind for e in res.events][-len(later):] == [t.kind for t in later]
    assert all(e.distance_m >= tp._buf_start * 0.05 for e in res.events)
    same = TripProcessor.from_state(header, arrays, car=CAR)
    assert same._detector.start == tp._detector.start


def test_no_events_without_the_stage_and_severity_bands(drive):
    d, _ = drive
    tp = TripProcessor(CAR, FS, ProcessingConfig(events=False))
    tp.feed(**_inputs(d, slice(None)))
    assert tp.finish().events == [] and tp.take_events() == [] and "events" not in tp.to_state()[0]
    assert [severity(a) for a in (0.01, 0.0249, 0.025, 0.05, 0.0501)] == ["low", "low", "medium", "medium", "high"]
    assert EVENT_KINDS == ("pothole", "bump", "joint")
    ev = RoadEvent("bump", 1.0, float("nan"), None, None, None, 0.02, 0.5, 10.0, 7.0)
    assert ev.to_dict()["center_time_s"] is None


def test_profile_events_without_a_chain():
    x = np.arange(0.0, 300.0, 0.01)
    rough = iso8608_road("A", length_m=300.0, rng=4)
    road, truth = place_features(rough, [Feature("pothole", 100.0, 0.04, 0.8), Feature("bump", 200.0, 0.05, 2.0)],
                                 tyre_radius_m=None)
    events = detect_profile_events(road.distance_m, road.elevation_m)
    assert [e.kind for e in events] == ["pothole", "bump"]
    for e, t in zip(events, truth, strict=True):
        assert abs(e.distance_m - t.center_m) < 0.2 and abs(e.amplitude_m - t.amplitude_m) < 0.2 * t.amplitude_m
    assert detect_profile_events(x, np.zeros_like(x)) == [] and math.isfinite(events[0].score)


def test_compiled_statistics_equal_the_numpy_path(monkeypatch):
    from estimator import events as ev

    rng = np.random.default_rng(2)
    n = 120_000
    z = np.cumsum(rng.standard_normal(n)) * 1.6e-4
    z[30_000:30_400] -= 0.03  # a pothole, a bump, a stop (NaN: the numpy path for that part)
    z[60_000:60_050] += 0.04
    z[80_000:80_600] = np.nan
    t, v = np.arange(n) * 0.0025, np.full(n, 20.0)
    got = {}
    for compiled in (True, False):
        monkeypatch.setattr(ev, "_COMPILED", compiled)
        det = ev.EventDetector(0.05)
        for i in range(0, n, 7777):
            det.feed(z[i:i + 7777], t[i:i + 7777], v[i:i + 7777])
        det.finish()
        got[compiled] = [e.to_dict() for e in det.take()]
    assert len(got[True]) >= 2 and got[True] == got[False]  # equal to the last bit
    # the scores themselves (event_best against np.fmax.reduce), NaN where every statistic is NaN included
    det = ev.EventDetector(0.05)
    det.feed(z[79_000:80_450], t[79_000:80_450], v[79_000:80_450])
    for rows in (slice(0, det.geo.n_stats), slice(det.geo.n_stats, det.n_rows)):  # the statistics, the edge's
        scores = {}
        for compiled in (True, False):
            monkeypatch.setattr(ev, "_COMPILED", compiled)
            scores[compiled] = det._scores(det.r_block0 + 1, det.next_stat_block - 1, rows)
        for a, b in zip(scores[True], scores[False], strict=True):
            np.testing.assert_array_equal(a, b)
        assert np.isnan(scores[True][2]).any() and (scores[True][2] > 0).any()
    geo = ev._Geometry.of(0.05)
    for step, edge in ((1, 0), (2, 0), (3, 0), (2, 2), (3, 5)):  # (the kernel reads the running sum by phase)
        monkeypatch.setattr(ev, "_COMPILED", True)
        a = ev._stats(z[:5000], geo, geo.ctx, 3001, step, absolute=True, edge=edge)
        monkeypatch.setattr(ev, "_COMPILED", False)
        np.testing.assert_array_equal(a, ev._stats(z[:5000], geo, geo.ctx, 3001, step, absolute=True, edge=edge))
        assert a.shape[0] == geo.n_stats + (edge > 0)
        if edge:  # the edge row is |_edges_at| of the same points, to rounding (another running sum's start)
            want = np.abs(ev._edges_at(z[:5000], geo.ctx, 3001, edge, step))
            np.testing.assert_allclose(a[-1], want, rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match="col0 <= rstride - ncol"):  # columns past the rows: refused, not read
        ev._c_windows.event_best(np.zeros(10), 1, 10, 5, 10, 5, np.zeros(2), 2, 0, 1, 1.0, 1e-3, np.zeros(2),
                                 np.zeros(10))
    with pytest.raises(ValueError, match="beyond the profile"):
        ev._c_windows.event_stats(z[:100], 100, 0, 50, 2, geo.flat, geo.flat.size, np.empty(101),
                                  np.empty((geo.n_stats, 25)))


@pytest.fixture(scope="module")
def busy_drive():
    """Class C at 20 +- 4 m/s with a pothole, bump or joint every 60-90 m (benchmarks/bench_chain.py's drive)."""
    from roadahead_sim.event_validation import random_features
    from roadahead_sim.speed import speed_profile

    prof = speed_profile(20.0, duration_s=75.0, swing_mps=4.0, swing_period_s=30.0)
    road = iso8608_road("C", length_m=float(prof.distance_m(75.0)) + 200.0, rng=5)
    road, _placed = place_features(road, random_features(np.random.default_rng(7), road.length_m))
    return simulate_drive(CAR, road, speed_mps=prof, sample_rate_hz=FS, duration_s=75.0, rng=6)


def test_the_fast_candidate_evaluation_equals_the_reference(busy_drive, monkeypatch):
    """The cached sizing, the template on its support, the one-point statistics and the cached QR give the
    events of the code before them (tests/estimator/_events_reference.py) to 1e-9, on every kind."""
    from estimator import trip

    from ._events_reference import ReferenceDetector

    got = {}
    for name in ("fast", "reference"):
        if name == "reference":
            monkeypatch.setattr(trip, "EventDetector", ReferenceDetector)
        tp = TripProcessor(CAR, FS)
        for i in range(0, busy_drive.n_samples, 20_000):
            tp.feed(**_inputs(busy_drive, slice(i, i + 20_000)))
        got[name] = tp.finish().events
    assert type(tp._detector) is ReferenceDetector  # the reference did run
    fast, ref = got["fast"], got["reference"]
    assert {e.kind for e in ref} == set(EVENT_KINDS) and len(ref) >= 15
    assert [e.kind for e in fast] == [e.kind for e in ref]
    for a, b in zip(fast, ref, strict=True):
        for k in ("distance_m", "amplitude_m", "length_m", "center_time_s", "score", "lat", "lon", "heading_deg"):
            assert getattr(a, k) == pytest.approx(getattr(b, k), rel=1e-9, abs=0.0), k


def test_the_fast_helpers_equal_their_reference_to_the_last_bit():
    """One-point statistics, the two-point interpolation and the template on its support: bit-equal."""
    from estimator import events as ev

    from . import _events_reference as ref

    rng = np.random.default_rng(4)
    geo = ev._Geometry.of(0.05)
    for t in range(60):
        z = np.cumsum(rng.standard_normal(4 * geo.ctx + 1)) * 1e-3 + rng.uniform(-5.0, 5.0)
        if t % 6 == 0:
            z[rng.integers(0, z.size)] = np.nan  # the fallback to _stats
        want = ev._stats(z, geo, 2 * geo.ctx, 1)[:, 0]
        got = [ev._stat_at(z, geo, 2 * geo.ctx, j) for j in range(geo.n_stats)]
        np.testing.assert_array_equal(got, want)
    det = ev.EventDetector(0.05)
    for t in range(3000):
        arr = rng.standard_normal(int(rng.integers(1, 40))) * 10 ** rng.uniform(-3, 3)
        if t % 5 == 0:
            arr[rng.integers(0, arr.size)] = (np.nan, np.inf)[t % 2]
        det.start = int(rng.integers(0, 10**6))
        x = rng.uniform(-3, arr.size + 3) if t % 4 else float(int(rng.integers(-2, arr.size + 2)))
        gi = det.start + x
        want = float(np.interp(gi - det.start, np.arange(arr.size), arr))  # what _at did
        got = det._at(arr, gi)
        assert got == want or (math.isnan(got) and math.isnan(want)), (arr, x)
    for length_pts in np.concatenate((np.arange(1.0, 412.0, 0.37), np.arange(1, 60), [1e-3, 409.6])):
        np.testing.assert_array_equal(ev._tukey(2048, length_pts), ref._tukey(2048, length_pts))



class _FlatChain:
    """A stand-in chain whose road gain is one: enough for the shared responses' bookkeeping."""

    sample_rate_hz = 500.0

    def __init__(self):
        self.event_responses = {}

    def road_gain(self, f_hz, force_measured=False):
        return np.ones(np.size(f_hz), dtype=complex)


def test_a_chains_response_is_shared_by_its_detectors_only():
    from estimator import events as ev

    chain = _FlatChain()
    a, b = ev.EventDetector(0.05, chain=chain), ev.EventDetector(0.05, chain=chain)
    assert a._resp is b._resp and list(chain.event_responses.values()) == [a._resp]
    assert ev.EventDetector(0.05, chain=chain, force_measured=True)._resp is not a._resp
    assert ev.EventDetector(0.05, chain=chain, moving_average_taps=1)._resp is not a._resp
    assert ev.EventDetector(0.05, chain=_FlatChain())._resp is not a._resp
    assert ev.EventDetector(0.05)._resp is not ev.EventDetector(0.05)._resp  # no chain: each its own


def test_the_memoised_pulse_correction_is_the_iteration_itself():
    from estimator import events as ev

    chain = _FlatChain()
    shared = ev.EventDetector(0.05, chain=chain)._resp
    for length_pts in (1.0, 2.0, 7.0, 33.0, 120.0):
        for speed in (8.04, 15.0, 22.36):
            fresh = ev._ChainResponse(chain, False, 0.05, 3)
            want = ev._pulse_correction(fresh, length_pts, speed)
            assert shared.pulse_correction(length_pts, speed) == want
            assert shared.pulse_correction(length_pts, round(speed, 1)) == want  # a speed bin's one answer


def test_a_warm_response_gives_a_trips_events_to_the_last_bit(busy_drive):
    """The second trip of one chain reads the first one's memos: the same events, bit for bit."""
    from estimator.chain import chain_for

    chain_for(CAR, FS).event_responses.clear()  # cold: as the first trip of a chain
    runs = []
    for _ in range(2):
        tp = TripProcessor(CAR, FS)
        for i in range(0, busy_drive.n_samples, 20_000):
            tp.feed(**_inputs(busy_drive, slice(i, i + 20_000)))
        runs.append([e.to_dict() for e in tp.finish().events])
    assert len(runs[0]) >= 15 and runs[0] == runs[1]


def test_clearing_the_memos_keeps_the_road_gain_table_and_the_answers():
    from estimator import events as ev

    chain = _FlatChain()
    resp = ev.EventDetector(0.05, chain=chain)._resp
    before = resp.pulse_correction(12.0, 14.0)
    table = resp._table()
    resp.clear_memos()
    assert not resp._correction and not resp._pulse and not resp._gain
    assert resp._table() is table and resp.pulse_correction(12.0, 14.0) == before


def test_the_compiled_candidate_measurement_equals_the_numpy_one():
    """``_shape`` (C, the step fit in closed form) against ``_shape_numpy`` (a QR projection of every step
    column): the same indices and the same values to rounding, on pulses, steps and plain roughness, with
    the profile's ends (NaN) inside the reach and an infinity in it."""
    from estimator import events as ev

    rng = np.random.default_rng(11)
    geo = ev._Geometry.of(0.05)
    reach = 2 * geo.ctx
    n = 2 * reach + 1
    x = np.arange(n)
    seen = {"held": 0, "steps": 0, "none": 0, "edges": 0}
    for t in range(400):
        z = np.cumsum(rng.standard_normal(n)) * 2e-4 + rng.uniform(-1.0, 1.0)
        length = int(rng.integers(4, 60))
        if t % 3 == 0:
            z[reach - length // 2:reach + length // 2 + 1] -= rng.uniform(0.01, 0.08)  # a pothole
        elif t % 3 == 1:
            z[x >= reach + int(rng.integers(-5, 6))] += rng.uniform(0.01, 0.03)  # a joint
        buf = np.concatenate((np.full(50, np.nan), z, np.full(50, np.nan)))
        origin = 50 + int(rng.integers(-reach, reach)) if t % 10 == 9 else 50  # the trip's ends within reach
        if t % 25 == 24:
            buf[50 + reach + int(rng.integers(-reach, reach))] = np.inf
        local = np.array([buf[origin + i] if 0 <= origin + i < buf.size else np.nan for i in range(n)])
        stat, pulse = int(rng.integers(0, geo.n_stats)), int(rng.integers(0, len(geo.pulses)))
        edge = int(rng.integers(1, 12))
        want = ev._shape_numpy(local, reach, geo, stat, pulse, edge)
        got = ev._shape(buf, origin, reach, geo, stat, pulse, edge)
        if want is None:
            assert got is None
            seen["none"] += 1
            continue
        seen["held"] += 1
        assert got is not None
        r, peak, lo, hi, step_at, step_m, balance, strong = got
        assert (lo, hi, step_at) == want[2:5]
        assert strong == want[7] and (balance is None) == (want[6] is None)
        if balance is not None:
            seen["edges"] += 1
            assert balance == pytest.approx(want[6], rel=1e-9, abs=1e-12)
        assert r == pytest.approx(want[0], rel=1e-9, abs=1e-15) or (math.isnan(r) and math.isnan(want[0]))
        assert peak == pytest.approx(want[1], rel=1e-9)
        if step_at is not None:
            seen["steps"] += 1
            assert step_m == pytest.approx(want[5], rel=1e-7)
        else:
            assert want[5] is None
    assert seen["held"] > 300 and seen["steps"] > 80 and seen["none"] > 5 and seen["edges"] > 50, seen


def test_a_step_the_rebuild_lets_decay_is_a_joint_by_its_one_edge(monkeypatch):
    """The rebuilt profile does not hold a step: it decays back over some metres (docs/events.md). On this class B
    profile the step fit reads such a step as a bump; its edges (one sharp, one soft) make it a joint, while a
    pothole's and a bump's two edges leave them as they are."""
    rough = iso8608_road("B", length_m=300.0, rng=2)
    road, _ = place_features(rough, [Feature("pothole", 100.0, 0.03, 0.8), Feature("bump", 250.0, 0.03, 1.5)],
                             tyre_radius_m=None)
    x, z = road.distance_m, road.elevation_m.copy()
    z += np.where(x >= 180.0, 0.02 * np.exp(-(x - 180.0) / 3.0), 0.0)  # 20 mm up, decaying over 3 m
    events = detect_profile_events(x, z)
    assert [(e.kind, round(e.distance_m)) for e in events] == [("pothole", 100), ("joint", 180), ("bump", 250)]
    assert abs(events[1].distance_m - 180.0) < 0.3 and 0.010 < events[1].amplitude_m < 0.025
    monkeypatch.setattr(ev, "EDGE_STEP_BALANCE", 0.0)  # the step fit alone
    assert [e.kind for e in detect_profile_events(x, z)] == ["pothole", "bump", "bump"]


def test_the_edge_statistic_finds_the_features_a_rough_road_hides_from_the_others(monkeypatch):
    """On this class C profile neither a 15 mm joint nor a 20 mm pothole of 0.8 m reaches the pulse and step
    statistics' threshold; the edge statistic finds both: the joint's one edge as a joint, sized by the edge
    (a rigid-circle tyre and the moving average leave some 80 % of its height to a 0.1 m difference), the
    pothole's two edges as the pulse between them."""
    rough = iso8608_road("C", length_m=300.0, rng=15)
    road, _ = place_features(rough, [Feature("joint", 100.0, 0.015), Feature("pothole", 200.0, 0.02, 0.8)])
    x, z = road.distance_m, road.elevation_m
    events = detect_profile_events(x, z)
    assert [(e.kind, round(e.distance_m)) for e in events] == [("joint", 100), ("pothole", 200)]
    assert abs(events[0].distance_m - 100.0) < 0.3 and 0.010 < events[0].amplitude_m < 0.016
    assert abs(events[1].distance_m - 200.0) < 0.3 and 0.014 < events[1].amplitude_m < 0.026
    assert all(e.score >= ev.EDGE_THRESHOLD for e in events)
    monkeypatch.setattr(ev, "EDGE_THRESHOLD", math.inf)  # the pulse and step statistics alone
    assert detect_profile_events(x, z) == []
