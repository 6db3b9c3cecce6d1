"""Road-event detection accuracy per pass on simulated drives (issue 11), printed as a table.

Each pass: a random ISO road (class A-D) with potholes (15-80 mm x 0.3-1.5 m), bumps (20-100 mm x
0.5-4 m, circular or trapezoidal) and joints (10-30 mm steps) from roadahead_sim.features (the tyre's
rigid-circle envelope, lift-off on), a car of roadahead_sim.validation.VALIDATION_CARS, 8-25 m/s,
200/500/1000 Hz, sensor noise on; the trip processor's events matched to the truth within 3 m.
False events: plain class C and D roads with no feature.

    PYTHONPATH=. .venv/bin/python benchmarks/events_accuracy.py --passes 24 --false-km 50
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np

from estimator.events import severity
from roadahead_sim.event_validation import median_of_passes, run_pass
from roadahead_sim.validation import VALIDATION_CARS


def table(passes: list[dict]) -> str:
    """Recall: truths found with the right kind; precision: detections of the group matched to a truth of
    their kind. Severity groups: truths by their geometric amplitude, detections by their own."""
    lines = ["per pass (one corner, one drive), matched within 3 m; amplitude error against the tyre's effective",
             "amplitude (the feature enveloped by the tyre) and the geometric one", "",
             "group            truths  found  kind ok  recall  dets  precision  pos err m med/p90  amp err eff/geom"]
    dets = [d for p in passes for d in p["det"]]

    def add(name, rows, group_dets):
        if not rows:
            return
        found = [r for r in rows if r["event"] is not None]
        ok = [r for r in found if r["event"].kind == r["truth"].kind]
        good = [e for e, t in group_dets if t is not None and t.kind == e.kind]
        pos = np.array([abs(r["event"].distance_m + r["x0"] - r["truth"].center_m) for r in ok])
        ae = [abs(r["event"].amplitude_m / r["truth"].effective_amplitude_m - 1.0) for r in ok]
        ag = [abs(r["event"].amplitude_m / r["truth"].amplitude_m - 1.0) for r in ok]
        prec = len(good) / len(group_dets) if group_dets else float("nan")
        med = (f"{np.median(pos):>7.2f}/{np.percentile(pos, 90):<5.2f}" if ok else "      -/-    ")
        amp = f"{np.median(ae):>5.0%} / {np.median(ag):<5.0%}" if ok else "  - / -"
        lines.append(f"{name:<16} {len(rows):>6}  {len(found):>5}  {len(ok):>7}  {len(ok) / len(rows):>6.0%}  "
                     f"{len(group_dets):>4}  {prec:>9.0%}  {med}       {amp}")

    all_rows = [r for p in passes for r in p["rows"]]
    for kind in ("pothole", "bump", "joint"):
        add(kind, [r for r in all_rows if r["truth"].kind == kind], [d for d in dets if d[0].kind == kind])
    for sev in ("low", "medium", "high"):
        add(f"severity {sev}", [r for r in all_rows if severity(r["truth"].amplitude_m) == sev],
            [d for d in dets if severity(d[0].amplitude_m) == sev])
    for c in sorted({p["class"] for p in passes}):
        add(f"class {c}", [r for p in passes if p["class"] == c for r in p["rows"]],
            [d for p in passes if p["class"] == c for d in p["det"]])
    for v in sorted({p["speed"] for p in passes}):
        add(f"{v:g} m/s", [r for p in passes if p["speed"] == v for r in p["rows"]],
            [d for p in passes if p["speed"] == v for d in p["det"]])
    add("all", all_rows, dets)
    ok = [r for r in all_rows if r["event"] is not None and r["event"].kind == r["truth"].kind]
    sev_ok = np.mean([severity(r["event"].amplitude_m) == severity(r["truth"].amplitude_m) for r in ok])
    conf = {(t.kind, e.kind): 0 for t in (r["truth"] for r in all_rows) for e in (d[0] for d in dets)}
    for r in all_rows:
        if r["event"] is not None:
            conf[(r["truth"].kind, r["event"].kind)] = conf.get((r["truth"].kind, r["event"].kind), 0) + 1
    lines.append(f"severity right (found with the right kind, vs the geometric amplitude): {sev_ok:.0%}")
    lines.append("kind found for each true kind: " + ", ".join(f"{a}->{b} {n}" for (a, b), n in sorted(conf.items())
                                                             if n))
    lines.append(f"detections matching no truth: {sum(1 for d in dets if d[1] is None)}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--passes", type=int, default=24)
    ap.add_argument("--false-km", type=float, default=50.0)
    ap.add_argument("--roads-of-5", type=int, default=8, help="roads driven 5 times for the median-of-5 figure")
    a = ap.parse_args()
    grid = list(itertools.product("ABCD", (8.0, 15.0, 25.0), (200.0, 500.0, 1000.0)))
    cars = list(VALIDATION_CARS)
    passes = []
    for i in range(a.passes):
        c, v, fs = grid[(i * 7) % len(grid)]
        passes.append(run_pass(c, cars[i % len(cars)], v, fs, seed=1000 + i))
    print(table(passes))
    if a.roads_of_5:
        print("\nMEDIAN OF 5 PASSES (a stand-in, not the service's pooling): per road, 5 passes of the three cars at")
        print("8-25 m/s and 200-1000 Hz; a feature found when >= 3 passes found it, position/amplitude their medians")
        print("class  truths  recall  pos err med m  severity right  amp err med (geom)")
        for r in range(a.roads_of_5):
            c = "ABCD"[r % 4]
            five = [run_pass(c, cars[(r + k) % len(cars)], (8.0, 12.0, 15.0, 20.0, 25.0)[k],
                             (200.0, 500.0, 1000.0)[(r + k) % 3], seed=7000 + r, drive_seed=8000 + 10 * r + k)
                    for k in range(5)]
            m = median_of_passes(five)
            print(f"{c:>5}  {m['truths']:>6}  {m['recall']:>6.0%}  {m['median_position_error_m']:>13.2f}  "
                  f"{m['severity_right']:>14.0%}  {m['median_amplitude_error']:>8.0%}")
    km, false = 0.0, 0
    j = 0
    while km < a.false_km:
        c = "CD"[j % 2]
        v = (15.0, 25.0, 20.0)[j % 3]
        p = run_pass(c, cars[j % len(cars)], v, (500.0, 1000.0, 200.0)[j % 3], seed=5000 + j, length_m=5000.0,
                     with_features=False)
        km += p["km"]
        false += len(p["events"])
        j += 1
    print(f"\nfalse events on plain class C-D roads (no feature): {false} in {km:.0f} km "
          f"= {false / km * 10:.2f} per 10 km")


if __name__ == "__main__":
    main()
