"""A simulated fleet for the demo and the benchmarks: cars, a route of road sections, passes, batches.

The route is a straight road of sections of known ISO 8608 classes
(:func:`roadahead_sim.roads.sectioned_road`); each car drives it at its own
speed, logged at 500 Hz on the front-left corner, and the drive is cut into
10 s batches of the v1 contract (:func:`roadahead_sim.writer.to_batches`).
Road features (:mod:`roadahead_sim.features`) can be placed on it; every pass
then carries their ground truth with its place on the ground
(:class:`RouteFeature`), for matching against the events the service finds.
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

import numpy as np

from estimator.vehicle import VehicleModel

from .drive import simulate_drive
from .features import Feature, PlacedFeature, place_features
from .gps import straight_path_lat_lon
from .roads import sectioned_road
from .validation import VALIDATION_CARS
from .writer import to_batches

#: The demo route: (class, length in m), 2.5 km in all.
DEMO_SECTIONS = (("B", 500.0), ("D", 400.0), ("C", 600.0), ("E", 300.0), ("A", 700.0))
DEMO_START_LAT_LON = (57.7000, 11.9700)
DEMO_HEADING_DEG = 60.0
#: The demo route's features, on its smoother sections (B: 0-500 m, C: 900-1500 m, A: 1800-2500 m): the detector
#: finds little on classes D-E (docs/events.md), and a trip's last ~80 m only when the trip is closed, half an
#: hour after it stops (the drive ends at 2470 m).
#: Sizes well above what each section's roughness hides; the joint on class A, where joints are found best. (A
#: 4 m trapezoidal hump there was found as a joint: its ramps read as steps, docs/events.md's "wrong kinds".)
DEMO_FEATURES = (
    Feature("pothole", 160.0, 0.05, 0.8),
    Feature("bump", 320.0, 0.06, 3.0),
    Feature("pothole", 1150.0, 0.06, 1.0),
    Feature("bump", 1950.0, 0.05, 2.5),
    Feature("joint", 2100.0, 0.03),
    Feature("pothole", 2250.0, 0.04, 0.6),
)


@dataclass(frozen=True)
class RouteFeature:
    """A placed feature's truth (``placed.center_m`` along the route) and where it lies on the ground [deg]."""

    placed: PlacedFeature
    lat: float
    lon: float


@dataclass
class Pass:
    car_name: str
    trip_id: str
    batches: list[dict]
    speed_mps: float
    features: tuple[RouteFeature, ...] = ()  # the features on the road this pass drove


def car_models() -> dict[str, dict]:
    """v1 vehicle-model bodies of the validation cars."""
    return {name: VehicleModel(name, car, car).to_dict() for name, car in VALIDATION_CARS.items()}


def simulate_fleet(*, sections=DEMO_SECTIONS, passes_per_car: int = 2, seed: int = 0, sample_rate_hz: float = 500.0,
                   chunk_s: float = 10.0, start_time: datetime | None = None,
                   cars=None, features: Sequence[Feature] = ()) -> tuple[list[Pass], np.ndarray]:
    """Every pass of every car over one route; returns the passes and the section joins [m].

    ``features`` are placed on the route (:func:`roadahead_sim.features.place_features`, under the tyre
    envelope; ``center_m`` from the route's start) and each pass carries their truth in ``Pass.features``.
    Without features the route, and the random stream, are as before. ``start_time``: the first trip's
    (default: early enough that every trip has ended by now; the trips are 10 minutes apart).
    """
    rng = np.random.default_rng(seed)
    road, joins = sectioned_road(list(sections), rng=rng)
    truth: tuple[RouteFeature, ...] = ()
    if features:
        road, placed = place_features(road, features)
        # the drive starts at the road's start (distance 0) on a straight path: the GPS track's truth
        truth = tuple(RouteFeature(p, *straight_path_lat_lon(DEMO_START_LAT_LON, DEMO_HEADING_DEG,
                                                             p.center_m - road.start_m)) for p in placed)
    names = list(cars or VALIDATION_CARS)
    # the trips start 10 min apart: early enough that the last one has ended by now (a server refuses a batch
    # ahead of its clock), and 2 h ago at the latest, as before for the few passes of the tests and the demo
    n_trips = passes_per_car * len(names)
    start_time = start_time or datetime.now(UTC) - max(timedelta(hours=2), timedelta(minutes=10 * n_trips + 30))
    out = []
    k = 0
    for p in range(passes_per_car):
        for name in names:
            speed = float(rng.uniform(14.0, 26.0))
            duration = (road.length_m - 30.0) / speed
            drive = simulate_drive(VALIDATION_CARS[name], road, speed_mps=speed, sample_rate_hz=sample_rate_hz,
                                   rng=rng, duration_s=duration, start_lat_lon=DEMO_START_LAT_LON,
                                   heading_deg=DEMO_HEADING_DEG)
            trip = f"{name}-pass-{p}-{uuid.uuid4().hex[:8]}"
            t0 = start_time + timedelta(minutes=10 * k)
            batches = to_batches(drive, chunk_s, trip, corner="FL", start_time=t0.isoformat().replace("+00:00", "Z"))
            out.append(Pass(name, trip, batches, speed, truth))
            k += 1
    return out, joins
