"""Pipeline: windows, streaming (chunked equals whole), stops, GPS of the window centre."""

import numpy as np
import pytest

from estimator.pipeline import process_drive
from estimator.trip import ProcessingConfig, TripProcessor
from estimator.vehicle import THESIS_QUARTER_CAR as CAR
from roadahead_sim.drive import simulate_drive
from roadahead_sim.roads import iso8608_road
from roadahead_sim.speed import speed_profile


@pytest.fixture(scope="module")
def drive():
    rng = np.random.default_rng(11)
    road = iso8608_road("D", length_m=1500, rng=rng)
    speed = speed_profile(18.0, duration_s=70.0, stops_s=(35.0,), swing_mps=3.0)
    return simulate_drive(CAR, road, speed_mps=speed, sample_rate_hz=500.0, rng=rng)


def _feed(d, chunk):
    n = d.n_samples
    lat, lon, hd = d.gps.at(d.time_s) if hasattr(d.gps, "at") else (None, None, None)
    return process_drive(CAR, d.sample_rate_hz, sprung_accel_mps2=d.sprung_accel_mps2,
                         deflection_m=d.deflection_m, speed_mps=d.measured_speed_mps,
                         damper_current_a=d.damper_current_a, lat=lat, lon=lon, heading_deg=hd,
                         chunk_samples=chunk or n)


def test_chunked_equals_whole_within_one_percent(drive):
    whole = _feed(drive, None)
    assert len(whole.windows) >= 10
    for chunk in (5000, 1237):  # 10 s chunks, and an odd size that cuts everywhere
        part = _feed(drive, chunk)
        assert [w.index for w in part.windows] == [w.index for w in whole.windows]
        for a, b in zip(whole.windows, part.windows, strict=False):
            assert a.iso_class == b.iso_class
            assert b.gd_n0_m3 == pytest.approx(a.gd_n0_m3, rel=0.01)
            assert b.iri_m_per_km == pytest.approx(a.iri_m_per_km, rel=0.01)
        assert part.fit.gd_n0_m3 == pytest.approx(whole.fit.gd_n0_m3, rel=0.01)


def test_a_stop_contributes_nothing_and_breaks_nothing(drive):
    res = _feed(drive, 5000)
    # the stop lies around 35 s; no window holds a sample slower than the minimum speed
    v = drive.measured_speed_mps
    t_slow = drive.time_s[v < ProcessingConfig().min_speed_mps]
    assert t_slow.size > 0
    starts = np.array([w.start_m for w in res.windows])
    assert np.all(np.diff(starts) > 0)
    # windows around the stop are missing: indices are not contiguous
    idx = [w.index for w in res.windows]
    assert max(idx) - min(idx) + 1 > len(idx)
    assert res.fit.iso_class == "D"
    assert all(np.isfinite(w.gd_n0_m3) for w in res.windows)


def test_window_fields_and_gps_centre(drive):
    res = _feed(drive, None)
    w = res.windows[3]
    assert w.end_m - w.start_m == pytest.approx(100.0)
    assert res.windows[4].start_m - w.start_m == pytest.approx(50.0)
    assert 0.011 <= w.n_min_cycles_per_m < w.n_max_cycles_per_m <= 2.83
    d = w.to_dict()
    for key in ("start_m", "end_m", "lat", "lon", "heading_deg", "iso_class", "gd_n0_m3", "iri_m_per_km"):
        assert key in d
    if d["lat"] is not None:
        assert abs(d["lat"] - 57.7) < 0.05 and abs(d["heading_deg"] - 45.0) < 20.0


def test_unequal_lengths_are_refused():
    tp = TripProcessor(CAR, 500.0)
    with pytest.raises(ValueError, match="one length"):
        tp.feed(sprung_accel_mps2=np.zeros(10), deflection_m=np.zeros(9), speed_mps=np.zeros(10),
                damper_current_a=np.zeros(10))


def test_force_input_gives_the_same_class(drive):
    a = _feed(drive, None)
    b = process_drive(CAR, drive.sample_rate_hz, sprung_accel_mps2=drive.sprung_accel_mps2,
                      deflection_m=drive.deflection_m, speed_mps=drive.measured_speed_mps,
                      damper_force_n=drive.measured_damper_force_n)
    assert b.fit.iso_class == a.fit.iso_class
    assert b.fit.gd_n0_m3 == pytest.approx(a.fit.gd_n0_m3, rel=0.25)


def _inputs(drive, sl=slice(None)) -> dict:
    """``TripProcessor.feed``'s measured inputs: the samples ``sl`` of a simulated drive."""
    return dict(sprung_accel_mps2=drive.sprung_accel_mps2[sl], deflection_m=drive.deflection_m[sl],
                speed_mps=drive.measured_speed_mps[sl], damper_current_a=drive.damper_current_a[sl])


def test_deferred_windows_are_the_windows_of_chunk_by_chunk(drive):
    """feed(defer_windows=True) over several chunks, then flush_windows(): the same windows, bit for bit."""
    step = 2500  # 5 s chunks at 500 Hz: windows complete in some chunks and not in others

    def kw(i):
        return _inputs(drive, slice(i, i + step))

    a, b = TripProcessor(CAR, drive.sample_rate_hz), TripProcessor(CAR, drive.sample_rate_hz)
    wa, wb, owner = [], [], {}
    starts = list(range(0, drive.n_samples, step))
    for j, i in enumerate(starts):
        got = a.feed(**kw(i))
        wa += [(j, w) for w in got]
        before = b.windows_completed
        assert b.feed(**kw(i), defer_windows=j < len(starts) - 3) == [] or j >= len(starts) - 3
        owner.update({k: j for k in range(before, b.windows_completed)})
        if j == len(starts) - 4:
            wb += b.flush_windows()
    wb += [w for w in b.windows if w not in wb]
    assert len(wa) == len(wb) > 5
    for (j, x), y in zip(wa, sorted(wb, key=lambda w: w.index), strict=False):
        assert owner[y.index] == j  # windows_completed tells which chunk completed a window
        for f in ("index", "center_time_s", "gd_n0_m3", "waviness", "iri_m_per_km", "iso_class", "mean_speed_mps"):
            assert getattr(x, f) == getattr(y, f), f
        assert np.array_equal(x.pool_gd_m3, y.pool_gd_m3, equal_nan=True)
        assert np.array_equal(x.pool_dof, y.pool_dof)
    assert a._buf_z.size == b._buf_z.size and a._buf_start == b._buf_start  # trimmed alike once flushed


def test_finish_computes_the_windows_a_deferred_feed_left(drive):
    a, b = TripProcessor(CAR, drive.sample_rate_hz), TripProcessor(CAR, drive.sample_rate_hz)
    kw = _inputs(drive)
    a.feed(**kw)
    assert b.feed(**kw, defer_windows=True) == []
    ra, rb = a.finish(), b.finish()
    assert len(rb.windows) == len(ra.windows) > 0 and rb.fit.gd_n0_m3 == ra.fit.gd_n0_m3


def _thinned_fixes(t, lat, lon, hd):
    """The fixes ``TripProcessor`` kept of one chunk before they were read thinned (26fa6f9): all the
    fixes stacked, then every ``round(1 / (10 Hz dt))``-th and the last."""
    fix = np.vstack([t, lat, lon, np.full(t.size, np.nan) if hd is None else hd])
    dt = (t[-1] - t[0]) / (t.size - 1) if t.size > 1 else 0.0
    if dt > 0:
        keep = np.zeros(t.size, dtype=bool)
        keep[::max(1, int(round(1.0 / (10.0 * dt))))] = True
        keep[-1] = True
        fix = fix[:, keep]
    return fix


@pytest.mark.parametrize("chunk, heading, gps_clock", [(1237, True, False), (5000, False, False),
                                                        (None, True, False), (2500, True, True)])
def test_window_positions_are_the_per_window_interpolation_bit_for_bit(drive, chunk, heading, gps_clock):
    """The fixes kept (read thinned, not copied whole) and every window's position interpolated for all
    windows at once equal what thinning all the fixes and interpolating window by window gave."""
    from tests.estimator.reference_windows import _circular_interp

    fs, n = drive.sample_rate_hz, drive.n_samples
    lat, lon, hd = drive.gps.at(drive.time_s)
    step = chunk or n
    tp, fixes = TripProcessor(CAR, fs), []
    for i in range(0, n, step):
        sl = slice(i, min(i + step, n))
        t = (i + np.arange(sl.stop - i)) / fs
        if gps_clock:  # batch input: 5 Hz fixes with their own times
            pick = np.arange(0, t.size, int(fs / 5))
            g = dict(lat=lat[sl][pick], lon=lon[sl][pick], heading_deg=hd[sl][pick], gps_time_s=t[pick] + 0.01)
            fixes.append(_thinned_fixes(t[pick] + 0.01, lat[sl][pick], lon[sl][pick], hd[sl][pick]))
        else:
            g = dict(lat=lat[sl], lon=lon[sl], heading_deg=hd[sl] if heading else None)
            fixes.append(_thinned_fixes(t, lat[sl], lon[sl], hd[sl] if heading else None))
        tp.feed(**_inputs(drive, sl), **g)
    res = tp.finish()
    tg, la, lo, h = np.hstack(fixes)
    assert len(res.windows) > 5
    for w in res.windows:
        assert w.lat == float(np.interp(w.center_time_s, tg, la))
        assert w.lon == float(np.interp(w.center_time_s, tg, lo))
        assert w.heading_deg == (_circular_interp(w.center_time_s, tg, h) if heading else None)


def test_gps_of_another_length_is_refused():
    tp = TripProcessor(CAR, 500.0)
    z = np.zeros(1000)
    with pytest.raises(ValueError, match="GPS arrays"):
        tp.feed(sprung_accel_mps2=z, deflection_m=z, speed_mps=z + 10.0, damper_current_a=z,
                lat=np.zeros(999), lon=np.zeros(1000))


def test_sorted_distinct_is_np_unique():
    from estimator.windows import _sorted_distinct

    rng = np.random.default_rng(8)
    for x in (np.empty(0), np.array([3.0]), np.repeat(rng.uniform(0, 5, 40), 3), np.fft.rfftfreq(2000, 0.05),
              np.concatenate((np.fft.rfftfreq(1000, 0.05), np.fft.rfftfreq(2000, 0.05), [-0.0, 0.0]))):
        assert np.array_equal(_sorted_distinct(x), np.unique(x))
