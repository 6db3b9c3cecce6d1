"""Trip state as a versioned record of plain arrays: it round-trips mid-trip, bit for bit, and is never a pickle."""

import json
import pickle

import numpy as np
import pytest

from estimator.chain import chain_for
from estimator.trip import TripProcessor
from estimator.trip_state import STATE_VERSION, TripStateError
from estimator.vehicle import THESIS_QUARTER_CAR as CAR
from roadahead_sim.drive import simulate_drive
from roadahead_sim.roads import iso8608_road
from roadahead_sim.speed import speed_profile

FS_HZ = 200.0
#: Every field of a window, compared exactly (None as None).
FIELDS = ("index", "start_m", "end_m", "center_time_s", "lat", "lon", "heading_deg", "mean_speed_mps",
          "n_min_cycles_per_m", "n_max_cycles_per_m", "gd_n0_m3", "waviness", "gd_n0_free_m3", "iso_class",
          "iri_m_per_km")
ARRAYS = ("psd_n_cycles_per_m", "psd_gd_m3", "pool_gd_m3", "pool_dof", "periodogram_gd_m3")


@pytest.fixture(scope="module")
def drive():
    """55 s at 200 Hz with a stop (the tails then hold NaN) and GPS fixes at 10 Hz."""
    rng = np.random.default_rng(5)
    road = iso8608_road("C", length_m=800, rng=rng)
    speed = speed_profile(15.0, duration_s=55.0, stops_s=(20.0,), swing_mps=2.0)
    return simulate_drive(CAR, road, speed_mps=speed, sample_rate_hz=FS_HZ, rng=rng)


def _chunk(d, sl: slice, *, force: bool = False) -> dict:
    """``feed``'s inputs for the samples ``sl``, with the GPS fixes in its time span (as the service feeds)."""
    g = d.gps
    t0, t1 = sl.start / FS_HZ, (min(sl.stop, d.n_samples) - 1) / FS_HZ
    k = (g.t_s >= t0) & (g.t_s <= t1)
    kw = {"sprung_accel_mps2": d.sprung_accel_mps2[sl], "deflection_m": d.deflection_m[sl],
          "speed_mps": d.measured_speed_mps[sl], "lat": g.lat[k], "lon": g.lon[k], "heading_deg": g.heading_deg[k],
          "gps_time_s": g.t_s[k]}
    if force:
        kw["damper_force_n"] = d.measured_damper_force_n[sl]
    else:
        kw["damper_current_a"] = d.damper_current_a[sl]
    return kw


def assert_same_windows(got, want):
    assert [w.index for w in got] == [w.index for w in want]
    for a, b in zip(got, want, strict=False):
        for f in FIELDS:
            assert getattr(a, f) == getattr(b, f) or (
                getattr(a, f) != getattr(a, f) and getattr(b, f) != getattr(b, f)), f
        for f in ARRAYS:
            assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), f


def _through_json(header: dict, arrays: dict) -> tuple[dict, dict]:
    """What a store keeps: the header as JSON text, the arrays as raw bytes with dtype and shape."""
    raw = {k: (a.dtype.str, a.shape, a.tobytes()) for k, a in arrays.items()}
    return json.loads(json.dumps(header, allow_nan=False)), {
        k: np.frombuffer(b, dtype=np.dtype(dt)).reshape(shape) for k, (dt, shape, b) in raw.items()}


@pytest.mark.parametrize("cut", [1733, 4100, 6001])  # inside a window, during the stop, after it
def test_a_record_mid_trip_continues_bit_for_bit(drive, cut):
    n = drive.n_samples
    whole = TripProcessor(CAR, FS_HZ)
    whole.feed(**_chunk(drive, slice(0, cut)))
    want = whole.feed(**_chunk(drive, slice(cut, n)))
    a = TripProcessor(CAR, FS_HZ)
    a.feed(**_chunk(drive, slice(0, cut)))
    header, arrays = a.to_state()
    assert all(arr.dtype.kind in "fi" for arr in arrays.values())  # plain numbers only
    b = TripProcessor.from_state(*_through_json(header, arrays))
    assert b._f_tab is a._f_tab and b._noise_parts is a._noise_parts  # the chain's cached tables, not stored
    got = b.feed(**_chunk(drive, slice(cut, n)))
    assert len(want) >= 2
    assert_same_windows(got, want)
    assert b._plan is whole._plan  # one window plan per chain, rate, input kind and configuration
    assert b.samples == whole.samples and b.windows_completed == whole.windows_completed


def test_deferred_windows_and_a_measured_force_on_the_kalman_chain_round_trip(drive):
    """The pending windows, ``force_measured``, the observer kind: all carried; the chain is rebuilt from them."""
    cut, n = 5000, drive.n_samples
    whole = TripProcessor(CAR, FS_HZ, observer="kalman", force_measured=True)
    whole.feed(**_chunk(drive, slice(0, cut), force=True), defer_windows=True)
    want = whole.feed(**_chunk(drive, slice(cut, n), force=True))
    a = TripProcessor(CAR, FS_HZ, observer="kalman", force_measured=True)
    a.feed(**_chunk(drive, slice(0, cut), force=True), defer_windows=True)
    assert a._pending_k
    header, arrays = a.to_state()
    b = TripProcessor.from_state(*_through_json(header, arrays))
    assert b.chain is chain_for(CAR, FS_HZ, kind="kalman") and b.force_measured
    assert_same_windows(b.feed(**_chunk(drive, slice(cut, n), force=True)), want)


def test_a_record_of_another_version_or_shape_is_refused_with_its_reason(drive):
    a = TripProcessor(CAR, FS_HZ)
    a.feed(**_chunk(drive, slice(0, 3000)))
    header, arrays = a.to_state()
    with pytest.raises(TripStateError, match=f"version {STATE_VERSION + 1}.*reads version {STATE_VERSION}"):
        TripProcessor.from_state(dict(header, version=STATE_VERSION + 1), arrays)
    with pytest.raises(TripStateError, match="not a trip state record"):
        TripProcessor.from_state({"version": STATE_VERSION}, arrays)
    with pytest.raises(TripStateError, match="chain.output_zi has shape"):
        TripProcessor.from_state(header, dict(arrays, **{"chain.output_zi": np.zeros((7, 2))}))
    with pytest.raises(TripStateError, match="buf.z_m must be 1-D float64"):
        TripProcessor.from_state(header, dict(arrays, **{"buf.z_m": arrays["buf.z_m"].astype(object)}))
    with pytest.raises(TripStateError, match="config: unknown field"):
        TripProcessor.from_state(dict(header, config=dict(header["config"], shiny=1)), arrays)
    with pytest.raises(TripStateError, match="of another car"):
        TripProcessor.from_state(header, arrays, car=CAR.perturbed(mass_factor=1.1))
    assert TripProcessor.from_state(header, arrays, car=CAR).car is CAR  # the expected car, not a rebuilt one
    with pytest.raises(TripStateError, match="not the one this state ran on"):
        TripProcessor.from_state(header, arrays, chain=chain_for(CAR, FS_HZ, kind="kalman"))


def test_a_processor_is_not_pickled():
    with pytest.raises(TypeError, match="to_state"):
        pickle.dumps(TripProcessor(CAR, FS_HZ, observer="kalman"))
