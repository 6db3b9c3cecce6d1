"""The ride-band rule of estimator.ride, pinned (thesis 4.3.3, method.md section 6)."""

import numpy as np
import pytest

from estimator.iso8608 import N0_CYCLES_PER_M, displacement_psd_m3
from estimator.ride import SMOOTH_GD_N0_M3, ride_hint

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


# ride_hint's arithmetic as it was before ride_hints shared it (one road, each band on its own): the reference
def _former_band_power(f_lo, f_hi, speed_mps, n, gd, gd_n0_m3, waviness, points=64):
    f = np.geomspace(f_lo, f_hi, points)
    n_f = f / speed_mps
    model = gd_n0_m3 * (n_f / N0_CYCLES_PER_M) ** (-waviness)
    if n is not None and n.size >= 2:
        inside = (n_f >= n[0]) & (n_f <= n[-1])
        measured = np.exp(np.interp(np.log(n_f), np.log(n), np.log(gd)))
        g_n = np.where(inside, measured, model)
    else:
        g_n = model
    return float(np.trapezoid((2 * np.pi * f) ** 2 * (g_n / speed_mps), f))


def _former_ride_hint(speed_mps, gd_n0_m3, waviness, n_cycles_per_m=None, gd_m3=None) -> tuple:
    w = float(waviness) if waviness is not None and np.isfinite(waviness) else 2.0
    n = g = None
    if n_cycles_per_m is not None:
        n, g = np.asarray(n_cycles_per_m, dtype=float), np.asarray(gd_m3, dtype=float)
        ok = np.isfinite(n) & np.isfinite(g) & (n > 0) & (g > 0)
        order = np.argsort(n[ok])
        n, g = n[ok][order], g[ok][order]
    e_p = _former_band_power(0.5, 6.0, speed_mps, n, g, gd_n0_m3, w)
    e_s = _former_band_power(8.0, 30.0, speed_mps, n, g, gd_n0_m3, w)
    r = (e_s / e_p) / 4.0 if e_p > 0 else float("inf")
    band = "secondary" if r > 2.0 else "primary" if r < 0.5 else "broadband"
    hint = ("normal" if gd_n0_m3 < SMOOTH_GD_N0_M3
            else {"primary": "firm", "secondary": "soft", "broadband": "normal"}[band])
    return band, hint, r, e_p, e_s


def _random_roads(rng, k: int) -> list[dict]:
    from app.segments.service import POOL_N  # the pool grid the service's spectra are on

    roads = []
    for _ in range(k):
        g0 = 16e-6 * 4 ** rng.uniform(0, 6)
        road = {"gd_n0_m3": g0, "waviness": rng.choice([None, float("nan"), rng.uniform(0.5, 4.0)])}
        if rng.random() < 0.8:
            lo, hi = rng.uniform(0.01, 0.3), rng.uniform(0.4, 3.0)
            n = POOL_N[(POOL_N >= lo) & (POOL_N <= hi)] if rng.random() > 0.1 else POOL_N[:1]
            g = g0 * (n / 0.1) ** -rng.uniform(1.0, 3.5) * np.exp([rng.gauss(0, 0.3) for _ in n])
            if rng.random() < 0.2:
                g[::3] = np.nan  # bins without weight
            road.update(n_cycles_per_m=n, gd_m3=g)
        roads.append(road)
    return roads


def test_ride_hint_keeps_its_former_arithmetic():
    """The same numbers, not just the same bands: the grids are made once and shared with ride_hints."""
    import random

    rng = random.Random(4)
    for road in _random_roads(rng, 1500):
        v = rng.choice([0.3, 1.0, 8.0, 20.0, 35.0, 100.0, rng.uniform(1.0, 60.0)])
        h = ride_hint(speed_mps=v, **road)
        ref = _former_ride_hint(v, **road)
        assert (h.ride_band, h.damper_hint, h.ratio_to_iso, h.primary_velocity_power_m2_per_s2,
                h.secondary_velocity_power_m2_per_s2) == ref


def test_ride_hints_are_ride_hint_road_by_road():
    import random

    from estimator.ride import ride_curve, ride_hints

    rng = random.Random(6)
    for k in (1, 2, 11, 40, 300):  # 300: past the shifts made once
        roads = _random_roads(rng, k)
        curves = [ride_curve(r["n_cycles_per_m"], r["gd_m3"]) if "gd_m3" in r else None for r in roads]
        for v in (1.0, 13.7, 33.3):
            got = ride_hints(v, [r["gd_n0_m3"] for r in roads], [r["waviness"] for r in roads], curves)
            ref = [ride_hint(speed_mps=v, **r) for r in roads]
            assert got == [(h.ride_band, h.damper_hint) for h in ref]
    assert ride_hints(20.0, [], [], []) == []


def test_ride_hints_refuse_what_ride_hint_refuses():
    from estimator.ride import ride_hints

    with pytest.raises(ValueError, match="speed_mps must be positive"):
        ride_hints(0.0, [D], [2.0], [None])
    for bad in (0.0, -D, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="gd_n0_m3 must be positive"):
            ride_hints(20.0, [D, bad], [2.0, 2.0], [None, None])
    with pytest.raises(TypeError):  # as ride_hint(gd_n0_m3=None)
        ride_hints(20.0, [D, None], [2.0, 2.0], [None, None])
    with pytest.raises(TypeError):
        ride_hint(speed_mps=20.0, gd_n0_m3=None)
