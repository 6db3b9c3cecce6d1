"""The ride-band rule of estimator.ride, pinned (thesis 4.3.3, method.md section 6)."""

import numpy as np
import pytest

from estimator.iso8608 import displacement_psd_m3
from estimator.ride import ride_hint

D = 1024e-6  # class D Gd(n0)


@pytest.mark.parametrize("speed", [8.0, 20.0, 35.0])
def test_iso_shape_is_broadband_at_any_speed(speed):
    h = ride_hint(speed_mps=speed, gd_n0_m3=D, waviness=2.0)
    assert h.ride_band == "broadband" and h.damper_hint == "normal"
    assert h.ratio_to_iso == pytest.approx(1.0, rel=0.02)


def test_long_wave_road_is_primary_and_wants_firm_damping():
    h = ride_hint(speed_mps=20.0, gd_n0_m3=D, waviness=3.0)
    assert h.ride_band == "primary" and h.damper_hint == "firm"


def test_short_wave_road_is_secondary_and_wants_soft_damping():
    h = ride_hint(speed_mps=20.0, gd_n0_m3=D, waviness=1.0)
    assert h.ride_band == "secondary" and h.damper_hint == "soft"


def test_smooth_road_is_always_normal():
    h = ride_hint(speed_mps=20.0, gd_n0_m3=40e-6, waviness=3.0)
    assert h.ride_band == "primary" and h.damper_hint == "normal"


def test_speed_moves_a_band_limited_bump_between_bands():
    """A road whose roughness sits at 0.5-1 cycles/m: at 8 m/s that is 4-8 Hz, at 30 m/s 15-30 Hz."""
    n = np.geomspace(0.02, 2.8, 200)
    gd = displacement_psd_m3(n, 1e-4, 2.0)
    gd = np.where((n > 0.5) & (n < 1.0), gd * 200, gd)
    slow = ride_hint(speed_mps=8.0, gd_n0_m3=D, n_cycles_per_m=n, gd_m3=gd)
    fast = ride_hint(speed_mps=30.0, gd_n0_m3=D, n_cycles_per_m=n, gd_m3=gd)
    assert slow.ride_band == "primary" and fast.ride_band == "secondary"


def test_bad_speed():
    with pytest.raises(ValueError, match="speed_mps must be positive"):
        ride_hint(speed_mps=0.0, gd_n0_m3=D)
