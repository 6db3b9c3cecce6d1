"""Road-event accuracy cases on simulated drives: features placed, a pass driven, events matched to the truth.

A pass: a random ISO 8608 road (:func:`roadahead_sim.roads.iso8608_road`) with potholes (15-80 mm x
0.3-1.5 m), bumps (20-100 mm x 0.5-4 m, circular or trapezoidal) and joints (10-30 mm steps, up or
down) every 60-90 m (:mod:`roadahead_sim.features`: the simulator's own shapes, the tyre's rigid-circle
envelope), a car of :data:`roadahead_sim.validation.VALIDATION_CARS` (lift-off on, sensor noise on),
the trip processor fed in 10 s chunks, each true feature matched to the nearest event within
``MATCH_M``. Used by ``tests/estimator/test_events_accuracy.py`` (thresholds) and
``benchmarks/events_accuracy.py`` (the table).
"""

from __future__ import annotations

import numpy as np

from estimator.trip import TripProcessor

from .drive import simulate_drive
from .features import Feature, place_features
from .roads import iso8608_road
from .validation import VALIDATION_CARS

__all__ = ["MATCH_M", "median_of_passes", "random_features", "run_pass", "summarize"]

MATCH_M = 3.0


def random_features(rng, length_m: float) -> list[Feature]:
    out, x = [], 80.0
    while x < length_m - 80.0:
        kind = rng.choice(["pothole", "bump", "joint"])
        if kind == "pothole":
            out.append(Feature("pothole", x, rng.uniform(0.015, 0.08), rng.uniform(0.3, 1.5)))
        elif kind == "bump":
            out.append(Feature("bump", x, rng.uniform(0.02, 0.10), rng.uniform(0.5, 4.0),
                               shape=str(rng.choice(["circular", "trapezoid"]))))
        else:
            out.append(Feature("joint", x, rng.uniform(0.01, 0.03), step_up=bool(rng.random() < 0.5)))
        x += rng.uniform(60.0, 90.0)
    return out


def run_pass(iso_class: str, car: str, speed: float, fs: float, seed: int, length_m: float = 1200.0,
             with_features: bool = True, drive_seed: int | None = None) -> dict:
    """One pass; ``seed`` draws the road and its features, ``drive_seed`` (default: the same stream) the
    sensor and GPS noise, so passes of several cars over one road share ``seed``."""
    rng = np.random.default_rng(seed)
    road = iso8608_road(iso_class, length_m=length_m + 60.0, rng=rng)
    feats = random_features(rng, length_m) if with_features else []
    road, truth = place_features(road, feats)
    qc = VALIDATION_CARS[car]
    drive_rng = rng if drive_seed is None else np.random.default_rng(drive_seed)
    d = simulate_drive(qc, road, speed_mps=speed, sample_rate_hz=fs, rng=drive_rng, duration_s=length_m / speed)
    tp = TripProcessor(qc, fs)
    n = int(10 * fs)
    for i in range(0, d.n_samples, n):
        sl = slice(i, i + n)
        tp.feed(sprung_accel_mps2=d.sprung_accel_mps2[sl], deflection_m=d.deflection_m[sl],
                speed_mps=d.measured_speed_mps[sl], damper_current_a=d.damper_current_a[sl])
    res = tp.finish()
    x0 = d.distance_m[0]
    events = [e for e in res.events if 20.0 < e.distance_m < length_m - 20.0]
    used, rows = set(), []
    for t in truth:
        gaps = [(abs(e.distance_m + x0 - t.center_m), j) for j, e in enumerate(events) if j not in used]
        gap, best = min(gaps, default=(np.inf, -1))
        e = events[best] if gap <= MATCH_M else None
        if e is not None:
            used.add(best)
        rows.append({"truth": t, "event": e, "x0": x0})
    matched = {id(r["event"]): r["truth"] for r in rows if r["event"] is not None}
    false = [e for j, e in enumerate(events) if j not in used]
    return {"class": iso_class, "car": car, "speed": speed, "fs": fs, "rows": rows, "false": false,
            "det": [(e, matched.get(id(e))) for e in events],
            "events": events, "km": length_m / 1000.0, "seconds": res.seconds}


def summarize(passes: list[dict]) -> dict:
    """Recall (truths found with the right kind), precision (events matched to a truth of their kind),
    median position error [m] and median relative amplitude error (against the effective amplitude)."""
    rows = [r for p in passes for r in p["rows"]]
    ok = [r for r in rows if r["event"] is not None and r["event"].kind == r["truth"].kind]
    dets = [d for p in passes for d in p["det"]]
    good = [e for e, t in dets if t is not None and t.kind == e.kind]
    pos = [abs(r["event"].distance_m + r["x0"] - r["truth"].center_m) for r in ok]
    amp = [abs(r["event"].amplitude_m / r["truth"].effective_amplitude_m - 1.0) for r in ok]
    return {"truths": len(rows), "recall": len(ok) / max(len(rows), 1), "events": len(dets),
            "precision": len(good) / max(len(dets), 1), "median_position_error_m": float(np.median(pos)) if pos
            else float("nan"), "median_amplitude_error": float(np.median(amp)) if amp else float("nan"),
            "false_events": sum(1 for _e, t in dets if t is None)}


def median_of_passes(passes: list[dict], min_passes: int = 3) -> dict:
    """A simple stand-in for the service's pooling, over passes of one road (one ``seed``): a true feature is
    found when at least ``min_passes`` passes found it; its kind is the passes' most common, its position
    and amplitude their medians. Not the service's pooling (no GPS clustering): a lower bound on what
    pooling gains. Returns recall (right kind), median position error [m], severity right, median
    amplitude error (vs the geometric amplitude)."""
    from estimator.events import severity

    n_truth = len(passes[0]["rows"])
    found, pos, sev, amp = 0, [], [], []
    for k in range(n_truth):
        t = passes[0]["rows"][k]["truth"]
        hits = [(p["rows"][k]["event"], p["rows"][k]["x0"]) for p in passes if p["rows"][k]["event"] is not None]
        if len(hits) < min_passes:
            continue
        kinds = [e.kind for e, _x in hits]
        kind = max(set(kinds), key=kinds.count)
        if kind != t.kind:
            continue
        found += 1
        pos.append(abs(float(np.median([e.distance_m + x0 for e, x0 in hits])) - t.center_m))
        a = float(np.median([e.amplitude_m for e, _x in hits]))
        amp.append(abs(a / t.amplitude_m - 1.0))
        sev.append(severity(a) == severity(t.amplitude_m))
    return {"truths": n_truth, "recall": found / max(n_truth, 1),
            "median_position_error_m": float(np.median(pos)) if pos else float("nan"),
            "severity_right": float(np.mean(sev)) if sev else float("nan"),
            "median_amplitude_error": float(np.median(amp)) if amp else float("nan")}
