"""Road events pooled by the service over several simulated passes, matched to the truth on the ground.

A road (:func:`roadahead_sim.roads.iso8608_road`) with features placed
(:func:`roadahead_sim.event_validation.random_features`, :func:`roadahead_sim.features.place_features`: the
simulator's shapes, the tyre's rigid-circle envelope) is laid on the ground at (``LAT0``, ``LON0``) heading
``HEADING_DEG``; each pass drives it (:func:`roadahead_sim.drive.simulate_drive`: a car of
:data:`roadahead_sim.validation.VALIDATION_CARS`, lift-off on, sensor noise on, GPS noise on, 3 m, correlated
over 10 s), is cut into v1 batches (:func:`roadahead_sim.writer.to_batches`), stored as ``POST /v1/batches``
stores them and processed by the real processing (:func:`app.batches.processing.process_batch`) into one fresh
SQLite database. The events are then read as ``GET /v1/events`` writes them (:func:`app.events.read.feature`,
every status) and each true feature is matched to the nearest event on the ground (metres, one to one, within
``MATCH_M``).

Kept in ``tests/factories`` rather than ``roadahead_sim``: it runs the service, and the simulator imports
nothing of ``app`` but the contract (``tests/estimator/test_layering.py``).

A trip's last ~80 m of events are decided only when the trip is closed (``app.batches.trip_close``: by the
sweep, ``trip_close_s`` after its last chunk; a trip has no end marker), which this harness does not wait
for: every pass drives ``TAIL_M`` beyond the road's last feature.

Used by ``tests/service/test_events_pooled_accuracy.py`` (thresholds), ``test_events_repair.py`` and
``benchmarks/events_pooled_accuracy.py`` (the table).
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np

#: Where the road lies: its start and its course [deg from north].
LAT0, LON0, HEADING_DEG = 57.70, 11.97, 60.0
#: A true feature and an event further apart than this on the ground do not match: features are 60-90 m
#: apart, GPS puts one pass some 3 m off, the pooled median of five about half of it. [m]
MATCH_M = 10.0
#: Driven beyond the road's last feature, so that the detector completes its events (~80 m) in the stream. [m]
TAIL_M = 150.0
#: Batch length. [s]
CHUNK_S = 10.0
T0 = datetime(2026, 12, 1, 8, 0, tzinfo=UTC)


@dataclass(frozen=True)
class PassSpec:
    """One pass: which car, how fast, at which rate, and the seed of its sensor and GPS noise."""

    car: str
    speed_mps: float
    fs_hz: float
    drive_seed: int


#: What the passes of a road turn through (issue 11: two or more car models, 8-25 m/s, 200-1000 Hz).
CARS = ("thesis-sedan", "hatchback", "suv")
SPEEDS = (8.0, 12.0, 15.0, 20.0, 25.0)
RATES = (200.0, 500.0, 1000.0)


def rotating_passes(road: int, *, seed_base: int, n: int = 5) -> list[PassSpec]:
    """Pass ``k`` of road ``road``: every speed once in five passes, cars and rates turning; drive seeds
    ``seed_base + 10 road + k``."""
    return [PassSpec(CARS[(road + k) % 3], SPEEDS[(road + 2 * k) % 5], RATES[(road + k + k // 3) % 3],
                     drive_seed=seed_base + 10 * road + k) for k in range(n)]


@dataclass
class TruthOnGround:
    kind: str
    center_m: float  # along the road from its start [m]
    amplitude_m: float  # geometric [m]
    effective_amplitude_m: float
    length_m: float
    lat: float
    lon: float


def ground_point(along_m: float) -> tuple[float, float]:
    """The point ``along_m`` from the road's start along its course, as the simulator's GPS places it.

    The WGS84 radii of curvature at the start, as :func:`roadahead_sim.gps.gps_track` (without its noise):
    the service's sphere (``app.events.service.offset_point``) would put the truth 0.2 % of the distance
    off at this latitude and course (2.4 m at 1 km), a bias of the harness, not of the service.
    """
    from roadahead_sim.gps import WGS84_FLATTENING, WGS84_SEMI_MAJOR_AXIS_M

    e2 = WGS84_FLATTENING * (2.0 - WGS84_FLATTENING)
    sl = math.sin(math.radians(LAT0))
    m_radius = WGS84_SEMI_MAJOR_AXIS_M * (1.0 - e2) / (1.0 - e2 * sl * sl) ** 1.5
    n_radius = WGS84_SEMI_MAJOR_AXIS_M / math.sqrt(1.0 - e2 * sl * sl)
    rad = math.radians(HEADING_DEG)
    return (LAT0 + math.degrees(along_m * math.cos(rad) / m_radius),
            LON0 + math.degrees(along_m * math.sin(rad) / (n_radius * math.cos(math.radians(LAT0)))))


def ground_m(lat_a: float, lon_a: float, lat_b: float, lon_b: float) -> tuple[float, float]:
    """(along, across) of b from a on the road's course, in metres."""
    from app.events.service import along_across_m

    return along_across_m(lat_a, lon_a, HEADING_DEG, lat_b, lon_b)


class PooledRoad:
    """One fresh database (SQLite by default) that passes over one road are processed into, in pass order."""

    def __init__(self, directory: Path, name: str = "events.db", url: str | None = None):
        """``url``: another database than the SQLite file ``directory / name`` (e.g. a fresh PostgreSQL one)."""
        from app import migrate
        from app.db import Database
        from app.processing_context import ProcessingContext
        from app.settings import Settings

        url = url or f"sqlite:///{directory / name}"
        migrate.upgrade(url)
        self.db = Database(url)
        self.settings = Settings(database_url=url, admin_token=None, broker_url=None, chunk_wait_s=0.0,
                                 max_batch_age_days=36500)
        self.context = ProcessingContext()
        self.vehicles: dict[str, str] = {}  # car name -> vehicle id
        self.passes = 0

    def _vehicle(self, car: str) -> str:
        from app.vehicles.models import Vehicle
        from app.vehicles.service import register_model
        from estimator.vehicle import VehicleModel
        from roadahead_sim.validation import VALIDATION_CARS

        if car not in self.vehicles:
            qc = VALIDATION_CARS[car]
            with self.db.session() as s:
                row = register_model(session=s, body=VehicleModel(car, qc, qc).to_dict())
                vid = f"veh-{car}"
                s.add(Vehicle(id=vid, vehicle_model_id=row.id, label=car))
                s.commit()
            self.vehicles[car] = vid
        return self.vehicles[car]

    def drive(self, road: Any, spec: PassSpec, drive_m: float) -> list[str]:
        """Drive ``road`` for ``drive_m`` as ``spec`` says, one day after the previous pass; process its batches."""
        from app.batches.processing import process_batch
        from app.batches.service import store_batch
        from app.contract.validation import validate_batch
        from roadahead_sim.drive import simulate_drive
        from roadahead_sim.validation import VALIDATION_CARS
        from roadahead_sim.writer import to_batches

        vid = self._vehicle(spec.car)
        d = simulate_drive(VALIDATION_CARS[spec.car], road, speed_mps=spec.speed_mps, sample_rate_hz=spec.fs_hz,
                           rng=spec.drive_seed, duration_s=drive_m / spec.speed_mps, start_lat_lon=(LAT0, LON0),
                           heading_deg=HEADING_DEG)
        k = self.passes
        self.passes += 1
        trip = f"pass-{k}-{spec.car}-{spec.drive_seed}"
        docs = to_batches(d, CHUNK_S, trip, start_time=T0 + timedelta(days=k))
        with self.db.session() as s:
            for doc in docs:
                store_batch(session=s, vehicle_id=vid, raw=json.dumps(doc).encode(), parsed=validate_batch(doc))
            s.commit()
        for doc in docs:
            out = process_batch(db=self.db, settings=self.settings, batch_id=doc["batch_id"], context=self.context)
            if out.status not in ("done", "skipped"):
                raise RuntimeError(f"batch {doc['batch_id']} of {trip}: {out}")
        return [doc["batch_id"] for doc in docs]

    def events(self) -> list[dict]:
        """Every stored event (active and gone) as ``GET /v1/events`` writes it (a GeoJSON feature)."""
        from sqlalchemy import select

        from app.events import read
        from app.events.models import RoadEvent

        with self.db.session() as s:
            rows = list(s.scalars(select(RoadEvent).order_by(RoadEvent.event_id)))
            segs = read.segment_ids_of_atoms(s, {r.atom_id for r in rows})
            return [read.feature(r, segs.get(r.atom_id)) for r in rows]

    def dispose(self) -> None:
        self.db.dispose()


def make_road(iso_class: str, seed: int, length_m: float, with_features: bool = True):
    """(road, truth on the ground, metres to drive) of a road with ``random_features`` (80 m from each end)."""
    from roadahead_sim.event_validation import random_features
    from roadahead_sim.features import place_features
    from roadahead_sim.roads import iso8608_road

    rng = np.random.default_rng(seed)
    road = iso8608_road(iso_class, length_m=length_m + TAIL_M + 60.0, rng=rng)
    feats = random_features(rng, length_m) if with_features else []
    road, placed = place_features(road, feats)
    return road, truth_of(placed, road.start_m), length_m + TAIL_M


def truth_of(placed: Sequence[Any], road_start_m: float) -> list[TruthOnGround]:
    out = []
    for p in placed:
        lat, lon = ground_point(p.center_m - road_start_m)
        out.append(TruthOnGround(p.kind, p.center_m, p.amplitude_m, p.effective_amplitude_m, p.length_m, lat, lon))
    return out


@dataclass
class RoadResult:
    iso_class: str
    seed: int
    km: float  # the road's length with features, or the plain road's length [km]
    passes: list[PassSpec]
    truth: list[TruthOnGround]
    events: list[dict]  # active ones, the API's features
    gone: list[dict]
    rows: list[dict] = field(default_factory=list)  # per truth: {"truth", "event", "dist_m", "along_m"}
    false: list[dict] = field(default_factory=list)  # active events matching no truth
    local_rms_m: list[float] = field(default_factory=list)  # per truth: the road's own roughness near it


def match(truth: Sequence[TruthOnGround], events: Sequence[dict], match_m: float = MATCH_M):
    """One-to-one, nearest pairs first: (rows per truth, unmatched events)."""
    pairs = []
    for i, t in enumerate(truth):
        for j, e in enumerate(events):
            lon, lat = e["geometry"]["coordinates"]
            along, across = ground_m(t.lat, t.lon, lat, lon)
            dist = math.hypot(along, across)
            if dist <= match_m:
                pairs.append((dist, i, j, along))
    pairs.sort()
    used_t: dict[int, tuple[int, float, float]] = {}
    used_e: set[int] = set()
    for dist, i, j, along in pairs:
        if i in used_t or j in used_e:
            continue
        used_t[i] = (j, dist, along)
        used_e.add(j)
    rows = []
    for i, t in enumerate(truth):
        if i in used_t:
            j, dist, along = used_t[i]
            rows.append({"truth": t, "event": events[j], "dist_m": dist, "along_m": along})
        else:
            rows.append({"truth": t, "event": None, "dist_m": math.nan, "along_m": math.nan})
    return rows, [e for j, e in enumerate(events) if j not in used_e]


def local_roughness_m(road_plain: Any, center_m: float, half_m: float = 10.0) -> float:
    """RMS of the plain road's 0.3-5 m wavelengths within ``half_m`` of ``center_m`` (before features). [m]

    A band-pass in space: the road minus its 5 m moving mean, then minus the 0.3 m moving mean of that.
    """
    z = road_plain.elevation_m
    dx = road_plain.spacing_m

    def moving(x, width_m):
        n = max(int(round(width_m / dx)), 1)
        return np.convolve(x, np.ones(n) / n, mode="same")

    band = moving(z - moving(z, 5.0), 0.3)
    x = road_plain.distance_m
    sel = np.abs(x - center_m) <= half_m
    return float(np.sqrt(np.mean(band[sel] ** 2)))


def run_road(directory: Path, iso_class: str, seed: int, passes: Sequence[PassSpec], length_m: float = 1200.0,
             with_features: bool = True, name: str | None = None) -> RoadResult:
    """Drive one road ``len(passes)`` times through the service into a fresh database; the matched result."""
    from roadahead_sim.roads import iso8608_road

    road, truth, drive_m = make_road(iso_class, seed, length_m, with_features)
    pr = PooledRoad(directory, name or f"road-{iso_class}-{seed}.db")
    try:
        for spec in passes:
            pr.drive(road, spec, drive_m)
        feats = pr.events()
    finally:
        pr.dispose()
    # only what lies on the stretch the features span (the detector's first metres settle; the tail is a margin)
    active = [f for f in feats if f["properties"]["status"] == "active"]
    gone = [f for f in feats if f["properties"]["status"] == "gone"]
    rows, unmatched = match(truth, active)
    false = [e for e in unmatched if 20.0 <= along_of(e) <= length_m]
    plain = iso8608_road(iso_class, length_m=length_m + TAIL_M + 60.0, rng=np.random.default_rng(seed))
    rms = [local_roughness_m(plain, t.center_m) for t in truth]
    return RoadResult(iso_class, seed, length_m / 1000.0, list(passes), truth, active, gone, rows, false, rms)


def along_of(feature: dict) -> float:
    """An event's distance along the road from its start, on the ground. [m]"""
    lon, lat = feature["geometry"]["coordinates"]
    return ground_m(LAT0, LON0, lat, lon)[0]


def severity_of(amplitude_m: float) -> str:
    from app.events.read import severity

    return severity(amplitude_m)


def summarize(rows: Sequence[dict], events: Sequence[tuple[dict, TruthOnGround | None]]) -> dict:
    """Recall (truths with an event of their kind), precision (events matched to a truth of their kind), median
    ground distance and along-track error [m], severity right (of those found with the right kind, against the
    geometric amplitude)."""
    ok = [r for r in rows if r["event"] is not None and r["event"]["properties"]["kind"] == r["truth"].kind]
    good = [e for e, t in events if t is not None and t.kind == e["properties"]["kind"]]
    dist = [r["dist_m"] for r in ok]
    along = [abs(r["along_m"]) for r in ok]
    sev = [severity_of(r["event"]["properties"]["amplitude_m"]) == severity_of(r["truth"].amplitude_m) for r in ok]
    nan = math.nan
    return {"truths": len(rows), "found": len(ok), "recall": len(ok) / len(rows) if rows else nan,
            "events": len(events), "precision": len(good) / len(events) if events else nan,
            "median_position_error_m": statistics.median(dist) if dist else nan,
            "median_along_error_m": statistics.median(along) if along else nan,
            "severity_right": sum(sev) / len(sev) if sev else nan}


def event_truth_pairs(results: Sequence[RoadResult]) -> list[tuple[dict, TruthOnGround | None]]:
    """Every active event on the features' stretch, with the truth it matched (None: a false event)."""
    out: list[tuple[dict, TruthOnGround | None]] = []
    for r in results:
        out += [(row["event"], row["truth"]) for row in r.rows if row["event"] is not None]
        out += [(e, None) for e in r.false]
    return out
