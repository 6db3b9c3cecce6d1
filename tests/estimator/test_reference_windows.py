"""The batched windows (estimator.windows) against the one-window-at-a-time reference (reference_windows.py here).

Every field of every window and of the drive result within 1e-10 relative (``RTOL``), NaN where the
reference has NaN and None where it has None: on drives with stops at 100 Hz to 1 kHz, fed in chunks,
with the damper current or a measured damper force, with GPS per sample (with and without heading),
as fixes at their own times, or none; and on every case of the window plan (the default grids, a Welch
grid the window's does not hold, an odd number of points, no moving average, a band too narrow to fit,
no band at all, windows too short for an IRI and more than a batch of them, a configuration that does
not hash). The free fit differs most (the reference's brentq stops at 1e-10, the batch's Newton at
1e-13); the rest agree to ~1e-14.

A configuration whose Welch segment does not fit a window has no plan: the processor raises the error
the reference raises, at the same feed (windows of a stop before it raise nothing).
"""

import numpy as np
import pytest

from estimator.spectrum import SpectrumError
from estimator.trip import ProcessingConfig, TripProcessor
from estimator.vehicle import THESIS_QUARTER_CAR as CAR
from roadahead_sim.drive import simulate_drive
from roadahead_sim.roads import iso8608_road
from roadahead_sim.speed import speed_profile
from tests.estimator.reference_windows import ReferenceTripProcessor

RTOL = 1e-10
#: Window scalars compared within RTOL (None as None), and the window's arrays (NaN as NaN).
SCALARS = ("center_time_s", "lat", "lon", "heading_deg", "mean_speed_mps", "n_min_cycles_per_m",
           "n_max_cycles_per_m", "gd_n0_m3", "waviness", "gd_n0_free_m3", "iri_m_per_km")
ARRAYS = ("psd_n_cycles_per_m", "psd_gd_m3", "pool_gd_m3", "pool_dof", "periodogram_gd_m3")
#: (ISO class, cruise speed [m/s], stops [s], seed) per sample rate [Hz]; 70 s each.
DRIVES = {100.0: ("E", 10.0, (40.0,), 8), 200.0: ("D", 15.0, (30.0,), 5), 500.0: ("C", 18.0, (35.0,), 11),
          1000.0: ("B", 25.0, (), 3)}


@pytest.fixture(scope="module")
def drives():
    out = {}
    for fs, (cls, cruise, stops, seed) in DRIVES.items():
        rng = np.random.default_rng(seed)
        road = iso8608_road(cls, length_m=cruise * 70.0 * 1.3 + 200.0, rng=rng)
        speed = speed_profile(cruise, duration_s=70.0, stops_s=stops, swing_mps=3.0)
        out[fs] = simulate_drive(CAR, road, speed_mps=speed, sample_rate_hz=fs, rng=rng)
    return out


def _run(cls, d, *, config=None, chunk=None, force=False, gps="heading", defer_every=0):
    """Feed a drive to a processor of class ``cls``; ``gps``: "heading", "no-heading", "fixes" or None."""
    fs, n = d.sample_rate_hz, d.n_samples
    tp = cls(CAR, fs, config, force_measured=force)
    lat, lon, hd = d.gps.at(d.time_s)
    step = chunk or n
    for j, i in enumerate(range(0, n, step)):
        sl = slice(i, min(i + step, n))
        kw = ({"damper_force_n": d.measured_damper_force_n[sl]} if force
              else {"damper_current_a": d.damper_current_a[sl]})
        if gps in ("heading", "no-heading"):
            kw.update(lat=lat[sl], lon=lon[sl], heading_deg=hd[sl] if gps == "heading" else None)
        elif gps == "fixes":
            g = d.gps
            k = (g.t_s >= i / fs) & (g.t_s <= (sl.stop - 1) / fs)
            kw.update(lat=g.lat[k], lon=g.lon[k], heading_deg=g.heading_deg[k], gps_time_s=g.t_s[k])
        tp.feed(sprung_accel_mps2=d.sprung_accel_mps2[sl], deflection_m=d.deflection_m[sl],
                speed_mps=d.measured_speed_mps[sl], defer_windows=bool(defer_every) and j % defer_every == 1, **kw)
    return tp.finish()


def _close(got, want, what):
    assert (got is None) == (want is None), what
    if want is not None:
        np.testing.assert_allclose(got, want, rtol=RTOL, atol=0.0, equal_nan=True, err_msg=what)


def assert_as_reference(got, want):
    """``got`` (a DriveResult of the batched path) equals ``want`` (the reference's) to RTOL."""
    assert [w.index for w in got.windows] == [w.index for w in want.windows]
    assert got.windows
    for a, b in zip(got.windows, want.windows, strict=True):
        where = f"window {b.index}"
        assert (a.start_m, a.end_m, a.iso_class) == (b.start_m, b.end_m, b.iso_class), where
        for f in SCALARS:
            _close(getattr(a, f), getattr(b, f), f"{where}: {f}")
        for f in ARRAYS:
            assert getattr(a, f).shape == getattr(b, f).shape, f"{where}: {f}"
            _close(getattr(a, f), getattr(b, f), f"{where}: {f}")
    assert got.samples == want.samples
    _close(got.n_cycles_per_m, want.n_cycles_per_m, "drive: n_cycles_per_m")
    _close(got.gd_m3, want.gd_m3, "drive: gd_m3")
    _close(got.iri_m_per_km, want.iri_m_per_km, "drive: iri_m_per_km")
    for name in ("fit", "free_fit"):
        a, b = getattr(got, name), getattr(want, name)
        assert (a is None) == (b is None), name
        if b is not None:
            assert a.iso_class == b.iso_class, name
            for f in ("gd_n0_m3", "waviness", "n_min_cycles_per_m", "n_max_cycles_per_m"):
                _close(getattr(a, f), getattr(b, f), f"drive: {name}.{f}")
    assert [(o.n_c_cycles_per_m, o.iso_class, o.complete) for o in got.octave_bands] == [
        (o.n_c_cycles_per_m, o.iso_class, o.complete) for o in want.octave_bands]
    _close([o.gd_m3 for o in got.octave_bands], [o.gd_m3 for o in want.octave_bands], "drive: octave bands")


@pytest.mark.parametrize("fs", sorted(DRIVES))
@pytest.mark.parametrize("inputs", [dict(gps="heading"), dict(gps=None), dict(gps="no-heading", force=True),
                                    dict(gps="fixes", defer_every=3)])
def test_batched_windows_are_the_reference(drives, fs, inputs):
    d = drives[fs]
    kw = dict(chunk=int(13.7 * fs), **inputs)  # an odd chunk: windows complete anywhere in it
    got, want = _run(TripProcessor, d, **kw), _run(ReferenceTripProcessor, d, **kw)
    assert_as_reference(got, want)
    if fs in (100.0, 200.0, 500.0):  # the stop: windows are missing around it
        idx = [w.index for w in got.windows]
        assert max(idx) - min(idx) + 1 > len(idx)


PLAN_CASES = {
    "default": (ProcessingConfig(), 5000),
    "welch grid outside the window's": (ProcessingConfig(window_welch_segment_m=30.0), 5000),
    "odd number of points": (ProcessingConfig(window_length_m=99.95), 5000),
    "no moving average, short windows": (
        ProcessingConfig(window_length_m=60.0, window_step_m=30.0, window_welch_segment_m=20.0,
                         moving_average_taps=1), 5000),
    "a band too narrow to fit": (ProcessingConfig(band_hz=(5.0, 6.0)), 5000),
    "no band": (ProcessingConfig(band_hz=(20.0, 21.0)), 5000),
    "no IRI, several batches": (ProcessingConfig(window_length_m=10.0, window_step_m=5.0, window_welch_segment_m=5.0),
                                None),
    "a configuration that does not hash": (ProcessingConfig(band_hz=[0.3, 30.0]), 5000),
}


@pytest.mark.parametrize("case", list(PLAN_CASES))
def test_every_window_plan_case_is_the_reference(drives, case):
    config, chunk = PLAN_CASES[case]
    d = drives[500.0]
    got = _run(TripProcessor, d, config=config, chunk=chunk)
    assert_as_reference(got, _run(ReferenceTripProcessor, d, config=config, chunk=chunk))
    fitted = [w.gd_n0_m3 is not None for w in got.windows]
    if case in ("a band too narrow to fit", "no band"):
        assert not any(fitted)
    elif case == "no IRI, several batches":
        assert len(got.windows) > 64 and any(fitted)
        assert all(w.iri_m_per_km is None for w in got.windows)
    else:
        assert all(fitted) and all(w.iri_m_per_km is not None for w in got.windows)


def _first_error(cls, d, config, chunk):
    """``(chunk index, windows completed before it, type, message)`` of the first feed that raised."""
    tp = cls(CAR, d.sample_rate_hz, config)
    for j, i in enumerate(range(0, d.n_samples, chunk)):
        sl = slice(i, i + chunk)
        before = tp.windows_completed
        try:
            tp.feed(sprung_accel_mps2=d.sprung_accel_mps2[sl], deflection_m=d.deflection_m[sl],
                    speed_mps=d.measured_speed_mps[sl], damper_current_a=d.damper_current_a[sl])
        except Exception as exc:
            return j, before, type(exc), str(exc)
    return None


@pytest.mark.parametrize("config, message", [
    (ProcessingConfig(window_welch_segment_m=150.0), "too few for one segment"),
    (ProcessingConfig(window_welch_segment_m=0.3), "at least 8 samples"),
    (ProcessingConfig(window_length_m=0.3, window_step_m=0.3, window_welch_segment_m=0.3), "at least 8 samples"),
])
def test_a_welch_segment_that_does_not_fit_raises_the_references_error(config, message):
    rng = np.random.default_rng(2)
    road = iso8608_road("C", length_m=900.0, rng=rng)
    speed = speed_profile(15.0, duration_s=50.0, start_from_rest=True, stops_s=(25.0,), stop_hold_s=8.0)
    d = simulate_drive(CAR, road, speed_mps=speed, sample_rate_hz=200.0, rng=rng)
    got = _first_error(TripProcessor, d, config, 400)
    assert got is not None and got[2] is SpectrumError and message in got[3]
    assert got == _first_error(ReferenceTripProcessor, d, config, 400)
    if config.window_welch_segment_m == 150.0:  # the trip starts at rest: its first window raised nothing
        assert got[1] > 0
