"""The recall an ideal detector could reach on the pooled-accuracy roads (issue 11): a bound, not a detector.

For each feature that ``events_pooled_accuracy.py`` places (the same roads and seeds), the detectability
index ``d`` of the ideal observer that knows the feature's shape, size and place, against the road's own
roughness as Gaussian noise (ISO 8608, ``w = 2``, the class's Gd(n0)) [1]:

    d^2 = integral over |n| in [n_lo, n_hi] of |F(n)|^2 / (Gd(n) / 2) dn

with ``F`` the spectrum of the feature as the tyre envelopes it (``roadahead_sim.features``, R = 0.30 m)
and ``Gd / 2`` the two-sided displacement PSD. With ``w = 2``, ``|F|^2 / Gd`` is ``|F'|^2`` over the slope's
flat PSD: the slope of an ISO road is white, so what a detector sees of a feature is its edges, not its
extent. The band is what the slowest pass (8 m/s) can carry: ``n_lo`` = 0.1 Hz / 8 m/s (the observer's
lower edge), ``n_hi`` = 40 Hz / 8 m/s (the anti-alias low-pass). The passes over one road meet the same
roughness, so pooling them adds nothing against it: this ``d`` bounds the pooled one too. Sensor noise,
the chain's own errors and the unknown shape, size and place only lower it.

A detector that may raise at most one false event per 10 km must test some 3 x 10^4 places (0.3 m apart)
there: its threshold is about 4 standard deviations (one-sided 3e-5). The ideal detector finds a feature
with probability ``Phi(d - 4)``; the table gives the mean of that per class and kind (the bound on recall)
and the share of features with ``d >= 4``.

    PYTHONPATH=. .venv/bin/python benchmarks/events_recall_bound.py --roads-per-class 4

References
----------
.. [1] Barrett, H. H., Myers, K. J., "Foundations of Image Science", Wiley, 2004, ch. 13 (the ideal
   observer and the detectability index in Gaussian noise of any spectrum).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from estimator.chain import chain_for  # noqa: E402
from roadahead_sim.event_validation import random_features  # noqa: E402
from roadahead_sim.features import TYRE_RADIUS_M, Feature, feature_profile, rigid_circle_envelope  # noqa: E402
from roadahead_sim.roads import ISO8608_CLASS_GD_N0_M3, iso8608_road  # noqa: E402
from roadahead_sim.sensors import SensorSpec  # noqa: E402
from roadahead_sim.validation import VALIDATION_CARS  # noqa: E402
from tests.factories.event_pooling import TAIL_M, PassSpec, make_road, rotating_passes  # noqa: E402

N0_CYCLES_PER_M = 0.1
#: The ideal detector's threshold against one false event per 10 km (see the module's docstring). [sd]
THRESHOLD_SD = 4.0
SPACING_M = 0.01
HALF_WINDOW_M = 20.0


def features_of(iso_class: str, seed: int, length_m: float = 1200.0) -> list[Feature]:
    """The features ``tests.factories.event_pooling.make_road`` places on that road (the same draws)."""
    rng = np.random.default_rng(seed)
    iso8608_road(iso_class, length_m=length_m + TAIL_M + 60.0, rng=rng)
    return random_features(rng, length_m)


N_GRID = np.fft.rfftfreq(int(round(2 * HALF_WINDOW_M / SPACING_M)) - 1, SPACING_M)


def sensor_noise_psd(passes: list[PassSpec], band_hz: tuple[float, float]) -> np.ndarray:
    """The least sensor noise any of ``passes`` leaves in the rebuilt road, divided by their number, as a
    one-sided spatial PSD on ``N_GRID`` [m^3] (inf where no pass's band reaches): the noise of the passes
    averaged at best (``1 / sum(1 / P_k) >= min P_k / K``), so a bound for the pooled passes too."""
    out = np.full(N_GRID.size, np.inf)
    for p in passes:
        chain = chain_for(VALIDATION_CARS[p.car], p.fs_hz)
        f = N_GRID * p.speed_mps
        inside = (f >= band_hz[0]) & (f <= min(band_hz[1], 0.5 * p.fs_hz))
        s = SensorSpec()
        noise_t = chain.noise_gain_sq(f[inside], noise_deflection_m=s.deflection_noise_std_m,
                                      noise_accel_mps2=s.accel_noise_std_mps2)  # [m^2/Hz]
        gain_sq = np.abs(chain.road_gain(f[inside])) ** 2
        psd = np.full(N_GRID.size, np.inf)
        psd[inside] = noise_t * p.speed_mps / np.maximum(gain_sq, 1e-12)  # at the road's input, per cycle/m
        out = np.minimum(out, psd)
    return out / max(len(passes), 1)


def detectability(f: Feature, gd_n0_m3: float, noise_psd: np.ndarray) -> float:
    """``d`` of the module's docstring for feature ``f`` (enveloped) on a road of Gd(n0) ``gd_n0_m3``, with
    ``noise_psd`` (one-sided, on ``N_GRID``; inf outside the band) added to the road's roughness."""
    x = np.arange(-HALF_WINDOW_M, HALF_WINDOW_M, SPACING_M)[:N_GRID.size * 2 - 1] + f.center_m
    z = rigid_circle_envelope(feature_profile(f, x), SPACING_M, TYRE_RADIUS_M)
    slope = np.diff(z) / SPACING_M  # a joint's step is a pulse of slope: no wrap-around in the FFT
    spec = np.fft.rfft(slope, n=2 * N_GRID.size - 2) * SPACING_M
    n = N_GRID
    ok = np.isfinite(noise_psd) & (n > 0)
    feature_sq = np.abs(spec[ok]) ** 2 / (4.0 * math.pi ** 2 * n[ok] ** 2)  # |F|^2 from |F'|^2
    roughness = gd_n0_m3 * (n[ok] / N0_CYCLES_PER_M) ** -2.0
    # two-sided: |F|^2 / ((Gd + N) / 2) over both signs of n
    d2 = 2.0 * np.sum(feature_sq / (0.5 * (roughness + noise_psd[ok]))) * (n[1] - n[0])
    return math.sqrt(d2)


def phi(x: float) -> float:
    return 0.5 * (1.0 + math.erf(x / math.sqrt(2.0)))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--roads-per-class", type=int, default=4)
    ap.add_argument("--classes", default="ABCD")
    ap.add_argument("--band-hz", type=float, nargs=2, default=(0.1, 40.0))
    ap.add_argument("--no-sensor-noise", action="store_true", help="the road's roughness alone")
    a = ap.parse_args()
    band = (a.band_hz[0], a.band_hz[1])
    print(f"ideal detector over the 5 passes of each road, {band[0]:g}-{band[1]:g} Hz at each pass's speed, "
          f"{'no sensor noise' if a.no_sensor_noise else 'sensor noise of the quietest pass / 5'}, threshold "
          f"{THRESHOLD_SD:g} sd")
    print("group              features  bound on recall  d >= 4   d median")
    rows: list[tuple[str, str, float]] = []
    i = 0
    for c in a.classes:
        for _ in range(a.roads_per_class):
            feats = features_of(c, 3000 + i)
            passes = rotating_passes(i, seed_base=90000)  # events_pooled_accuracy.passes_of
            noise = sensor_noise_psd(passes, band)
            if a.no_sensor_noise:
                noise = np.where(np.isfinite(noise), 0.0, np.inf)
            _road, truth, _m = make_road(c, 3000 + i, 1200.0)
            assert [round(t.amplitude_m, 12) for t in truth] == [round(f.amplitude_m, 12) for f in feats]
            rows += [(c, f.kind, detectability(f, ISO8608_CLASS_GD_N0_M3[c], noise)) for f in feats]
            i += 1

    def line(name: str, ds: list[float]) -> None:
        if ds:
            print(f"{name:<18} {len(ds):>8}  {np.mean([phi(d - THRESHOLD_SD) for d in ds]):>15.0%}  "
                  f"{np.mean([d >= THRESHOLD_SD for d in ds]):>6.0%}  {np.median(ds):>9.1f}")

    for c in a.classes:
        line(f"class {c}", [d for cc, _k, d in rows if cc == c])
        for kind in ("pothole", "bump", "joint"):
            line(f"  {c} {kind}", [d for cc, k, d in rows if cc == c and k == kind])
    line("all", [d for _c, _k, d in rows])


if __name__ == "__main__":
    main()
