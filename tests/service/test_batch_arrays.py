"""The stored form of a batch (``app.batches.arrays``): exact float64 round trip, every corner and channel."""

import numpy as np
import pytest

from app.batches.arrays import is_packed, pack, unpack
from app.contract.validation import validate_batch
from estimator.vehicle import THESIS_QUARTER_CAR
from roadahead_sim.drive import simulate_drive
from roadahead_sim.roads import iso8608_road
from roadahead_sim.writer import to_batches


def _doc(channel: str) -> dict:
    road = iso8608_road("D", length_m=200.0, rng=np.random.default_rng(3))
    drive = simulate_drive(THESIS_QUARTER_CAR, road, speed_mps=12.0, sample_rate_hz=250.0,
                           rng=np.random.default_rng(4), duration_s=2.5)
    doc = to_batches(drive, 2.0, "trip", damper_channel=channel)[0]
    fl = doc["corners"]["FL"]
    doc["corners"]["RR"] = {k: [v * 1.5 for v in vals] for k, vals in fl.items()}
    return doc


@pytest.mark.parametrize("channel", ["current", "force"])
def test_pack_unpack_is_exact_for_every_corner_and_channel(channel):
    parsed = validate_batch(_doc(channel))
    blob = pack(parsed)
    assert is_packed(blob)
    back = unpack(blob)
    for key in ("batch_id", "trip_id", "seq", "start_time", "sample_rate_hz", "n_samples"):
        assert getattr(back, key) == getattr(parsed, key), key
    assert list(back.corners) == list(parsed.corners) == ["FL", "RR"]
    for name, c in parsed.corners.items():
        b = back.corners[name]
        for key in ("sprung_accel_mps2", "deflection_m", "damper_current_a", "damper_force_n"):
            want, got = getattr(c, key), getattr(b, key)
            assert (want is None) == (got is None), key
            if want is not None:
                assert got.dtype == np.float64 and np.array_equal(got, want), key
    for key in ("t_s", "lat", "lon", "speed_mps", "heading_deg"):
        assert np.array_equal(getattr(back, f"gps_{key}"), getattr(parsed, f"gps_{key}"))


def test_a_truncated_or_foreign_blob_is_refused():
    blob = pack(validate_batch(_doc("current")))
    with pytest.raises(ValueError):
        unpack(blob[:-8])
    with pytest.raises(ValueError):
        unpack(b"\x1f\x8b" + blob[2:])
