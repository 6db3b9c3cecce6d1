"""Road events pooled by the service over 5 passes (issue 11), matched to the truth on the ground, as a table.

Each road: a random ISO road (class A-D, 1.2 km) with potholes (15-80 mm x 0.3-1.5 m), bumps (20-100 mm x
0.5-4 m) and joints (10-30 mm) every 60-90 m, driven 5 times (the three validation cars, 8-25 m/s,
200/500/1000 Hz, sensor noise, lift-off and GPS noise on: 3 m, correlated over 10 s), each pass cut into v1
batches and processed by the real processing into one fresh SQLite database per road
(tests/factories/event_pooling.py); the active events as GET /v1/events gives them, matched one to one to the
true features within 10 m on the ground. False events: plain class C and D roads, also 5 passes each.

    PYTHONPATH=. .venv/bin/python benchmarks/events_pooled_accuracy.py --roads-per-class 3 --plain-km 10
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

from tests.factories.event_pooling import (
    PassSpec,
    RoadResult,
    event_truth_pairs,
    rotating_passes,
    run_road,
    severity_of,
    summarize,
)


def passes_of(road: int, n: int = 5) -> list[PassSpec]:
    """Pass ``k`` of road ``road``: every speed once, cars and rates turning (seeds apart from the tests')."""
    return rotating_passes(road, seed_base=90000, n=n)


def table(results: list[RoadResult]) -> str:
    lines = ["group                 truths  found  recall  events  precision  pos err med m (along)  severity right"]
    rows_all = [(r, row, rms) for r in results for row, rms in zip(r.rows, r.local_rms_m, strict=True)]
    pairs = event_truth_pairs(results)

    def add(name, rows, evs):
        if not rows and not evs:
            return
        s = summarize(rows, evs)
        lines.append(f"{name:<20} {s['truths']:>7}  {s['found']:>5}  {s['recall']:>6.0%}  {s['events']:>6}  "
                     f"{s['precision']:>9.0%}  {s['median_position_error_m']:>12.2f} ({s['median_along_error_m']:.2f})"
                     f"  {s['severity_right']:>13.0%}")

    for kind in ("pothole", "bump", "joint"):
        add(kind, [row for _r, row, _s in rows_all if row["truth"].kind == kind],
            [p for p in pairs if p[0]["properties"]["kind"] == kind])
    for sev in ("low", "medium", "high"):
        add(f"severity {sev}", [row for _r, row, _s in rows_all if severity_of(row["truth"].amplitude_m) == sev],
            [p for p in pairs if p[0]["properties"]["severity"] == sev])
    for c in sorted({r.iso_class for r in results}):
        add(f"class {c}", [row for r, row, _s in rows_all if r.iso_class == c],
            event_truth_pairs([r for r in results if r.iso_class == c]))
    for c in sorted({r.iso_class for r in results}):
        for kind in ("pothole", "bump", "joint"):
            add(f"  {c} {kind}", [row for r, row, _s in rows_all if r.iso_class == c and row["truth"].kind == kind],
                [p for p in event_truth_pairs([r for r in results if r.iso_class == c])
                 if p[0]["properties"]["kind"] == kind])
    add("all", [row for _r, row, _s in rows_all], pairs)
    lines.append("")
    lines.append("recall against the feature's effective amplitude / the road's own roughness (RMS of the plain road's")
    lines.append("0.3-5 m wavelengths within 10 m), all classes:")
    edges = (0.0, 3.0, 5.0, 8.0, 12.0, math.inf)
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = [row for _r, row, s in rows_all if lo <= row["truth"].effective_amplitude_m / s < hi]
        if sel:
            s = summarize(sel, [])
            lines.append(f"  ratio {lo:>4g}-{hi:<4g}  truths {s['truths']:>4}  recall {s['recall']:>4.0%}")
    for ratio in (8.0, 12.0):
        sel = [row for _r, row, s in rows_all if row["truth"].effective_amplitude_m >= ratio * s]
        found = [row for row in sel if row["event"] is not None]
        s = summarize(sel, [])
        right = sum(row["event"]["properties"]["kind"] == row["truth"].kind for row in found) / max(len(found), 1)
        lines.append(f"  ratio >= {ratio:g}: truths {s['truths']}, recall {s['recall']:.0%}, right kind of those found "
                     f"{right:.0%}, pos err med {s['median_position_error_m']:.2f} m, severity right "
                     f"{s['severity_right']:.0%}")
    kinds: dict[tuple[str, str], int] = {}
    for _r, row, _s in rows_all:
        if row["event"] is not None:
            k = (row["truth"].kind, row["event"]["properties"]["kind"])
            kinds[k] = kinds.get(k, 0) + 1
    lines.append("kind found for each true kind: " + ", ".join(f"{a}->{b} {n}" for (a, b), n in sorted(kinds.items())))
    lines.append(f"events matching no truth: {sum(len(r.false) for r in results)}; gone events: "
                 f"{sum(len(r.gone) for r in results)}")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--roads-per-class", type=int, default=3)
    ap.add_argument("--classes", default="ABCD")
    ap.add_argument("--plain-km", type=float, default=10.0, help="km of plain class C-D road, 2.5 km a road")
    ap.add_argument("--passes", type=int, default=5)
    a = ap.parse_args()
    t0 = time.process_time()
    results = []
    with tempfile.TemporaryDirectory() as d:
        i = 0
        for c in a.classes:
            for _ in range(a.roads_per_class):
                results.append(run_road(Path(d), c, 3000 + i, passes_of(i, a.passes)))
                i += 1
        print(f"POOLED OVER {a.passes} PASSES: {len(results)} roads of 1.2 km, classes {a.classes}, matched within "
              "10 m on the ground")
        print(table(results))
        km, false, j = 0.0, 0, 0
        while km < a.plain_km - 1e-9:
            r = run_road(Path(d), "CD"[j % 2], 6000 + j, passes_of(100 + j, a.passes), length_m=2500.0,
                         with_features=False)
            km += r.km
            false += len(r.false)
            j += 1
    print(f"\nfalse events on plain class C-D roads (no feature, pooled over {a.passes} passes, active): {false} in "
          f"{km:.1f} km of road = {false / km * 10:.2f} per 10 km")
    print(f"cpu time of this process: {time.process_time() - t0:.0f} s")


if __name__ == "__main__":
    main()
