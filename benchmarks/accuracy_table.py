"""Accuracy and robustness tables of the estimator on simulated drives.

Run: ``.venv/bin/python benchmarks/accuracy_table.py [--quick]``.

Prints, per case, the estimated and true class, the Gd(n0) ratio and the IRI
ratio, then the summary; then the same drives with the car's masses and
stiffnesses off by 15 % and its damper map off by 20 %, for the H-infinity
observer and the plain Kalman-filter baseline side by side.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from roadahead_sim.validation import accuracy_cases, run_case, summarize


def _table(title, results):
    print(f"\n## {title}\n")
    print("| car | gen | class | v m/s | fs Hz | est | Gd ratio | w | IRI est | IRI true | IRI ratio | band c/m |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in results:
        c = r["case"]
        print(f"| {c.car} | {c.generator} | {c.iso_class} | {c.speed_mps:g} | {c.sample_rate_hz:g} | "
              f"{r['est_class']} | {r['gd_ratio']:.3f} | {r.get('waviness', float('nan')):.2f} | "
              f"{r.get('est_iri_m_per_km', float('nan')):.2f} | {r['true_iri_m_per_km']:.2f} | "
              f"{r['iri_ratio']:.3f} | {r.get('n_min', float('nan')):.3f}-{r.get('n_max', float('nan')):.3f} |")
    s = summarize(results)
    print("\n" + ", ".join(f"{k} = {v:.3f}" if isinstance(v, float) else f"{k} = {v}" for k, v in s.items()))
    return s


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="speeds 8 and 35 only")
    args = ap.parse_args()
    speeds = (8.0, 35.0) if args.quick else (8.0, 15.0, 25.0, 35.0)
    t0 = time.perf_counter()
    base = accuracy_cases(speeds=speeds)
    _table("Accuracy: H-infinity observer, exact model, sensor noise on", [run_case(c) for c in base])
    errs = [dict(mass_factor=1.15, stiffness_factor=0.85, damper_factor=1.2),
            dict(mass_factor=0.85, stiffness_factor=1.15, damper_factor=0.8)]
    robust = [dataclasses.replace(c, **errs[i % 2]) for i, c in enumerate(base)]
    summaries = {}
    for obs in ("hinf", "kalman"):
        rs = [run_case(dataclasses.replace(c, observer=obs)) for c in robust]
        summaries[obs] = _table(f"Robustness (masses/stiffnesses 15 % off, damper 20 % off): {obs}", rs)
    exact_kf = [run_case(dataclasses.replace(c, observer="kalman")) for c in base]
    summaries["kalman-exact"] = _table("Kalman baseline, exact model", exact_kf)
    print(f"\n{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
