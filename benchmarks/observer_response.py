"""Frequency responses behind docs/observer.md: the weights and the chain's road gain.

Run: ``.venv/bin/python benchmarks/observer_response.py``. Prints |W_zr|, |W_Fd|/F_ref,
|W_e| (relative) and |H(f)| (true road -> rebuilt road) of the H-infinity design and the
Kalman baseline, for the three validation cars at 500 Hz, and gamma.
"""

import numpy as np

from estimator.chain import chain_for
from estimator.observer import ObserverWeights
from roadahead_sim.validation import VALIDATION_CARS

F_HZ = np.array([0.1, 0.3, 0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 10.0, 12.0, 15.0, 20.0, 30.0, 50.0])


def weights_table(wt: ObserverWeights) -> None:
    s = 2j * np.pi * F_HZ
    w_lo, w_hi = (2 * np.pi * f for f in wt.road_band_hz)
    w_zr = wt.road_velocity_level() * w_hi / ((s + w_lo) * (s + w_hi))
    r0, rinf = wt.force_uncertainty_low, wt.force_uncertainty_high
    tau = np.sqrt((1 - r0**2) / (1 - 1 / rinf**2)) / (2 * np.pi * wt.force_uncertainty_unity_hz)
    w_fd = (tau * s + r0) / (tau * s / rinf + 1)
    wb = 2 * np.pi * wt.performance_crossover_hz
    w_e = (s / wt.performance_high_frequency_peak + wb) / (s + wb / wt.performance_low_frequency_gain)
    print("| f Hz | |W_zr| m/unit | |W_Fd|/F_ref | |W_e| shape |")
    print("|---|---|---|---|")
    for f, a, b, c in zip(F_HZ, np.abs(w_zr), np.abs(w_fd), np.abs(w_e), strict=False):
        print(f"| {f:g} | {a:.3g} | {b:.2f} | {c:.3f} |")


def main() -> None:
    wt = ObserverWeights()
    print("## Weights (defaults of ObserverWeights)\n")
    weights_table(wt)
    print("\n## |H(f)|: true road -> rebuilt road, 500 Hz\n")
    print("| car | observer | gamma | " + " | ".join(f"{f:g}" for f in F_HZ) + " |")
    print("|---|---|---|" + "---|" * F_HZ.size)
    for name, car in VALIDATION_CARS.items():
        for kind in ("hinf", "kalman"):
            ch = chain_for(car, 500.0, kind=kind)
            h = np.abs(ch.road_gain(F_HZ))
            g = ch.design.gamma
            print(f"| {name} | {kind} | {'-' if g is None else f'{g:.4f}'} | "
                  + " | ".join(f"{x:.2f}" for x in h) + " |")
    ch = chain_for(VALIDATION_CARS["thesis-sedan"], 500.0)
    print(f"\nH-infinity observer order {ch.design.system.nstates} (with known-input superposition), "
          f"second-order sections per input: {[s.shape[0] for s in ch.input_sos]}")


if __name__ == "__main__":
    main()
