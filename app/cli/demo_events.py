"""The demo's road events: the features placed on its route next to the events the service found.

:func:`match_events` pairs each placed feature with the nearest found event within ``MATCH_M`` on the ground,
one to one (closest pairs first), whatever the kinds; the found events no placed feature took are extras
(false events, or a feature found twice), placed by their distance from the route's start (the demo's route is
straight). :meth:`EventsSummary.text` is what ``roadahead demo`` prints.

Only plain values cross here (no simulator import): the demo turns its fleet's truth into :class:`PlacedTruth`.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from app.events.read import severity
from app.segments.layout import EARTH_RADIUS_M

__all__ = ["MATCH_M", "EventMatch", "EventsSummary", "FoundEvent", "PlacedTruth", "found_events",
           "ground_distance_m", "match_events"]

#: A found event this close to a placed feature is that feature's: pooled positions lie within a few metres of
#: the truth (GPS error 3 m per axis, pooled over passes), and the pooling merges detections closer than 6 m
#: (``app.events.pooling.GAP_M``), so the demo's features sit much further apart than this. [m]
MATCH_M = 10.0


@dataclass(frozen=True)
class PlacedTruth:
    """A feature placed on the route: kind, distance from the route's start [m], geometric amplitude [m],
    ground position [deg]."""

    kind: str
    center_m: float
    amplitude_m: float
    lat: float
    lon: float


@dataclass(frozen=True)
class FoundEvent:
    """An event of ``GET /v1/events``, as the summary reads it."""

    event_id: str
    kind: str
    severity: str
    amplitude_m: float
    lat: float
    lon: float
    passes_detected: int
    passes_over: int


@dataclass(frozen=True)
class EventMatch:
    placed: PlacedTruth
    found: FoundEvent | None
    distance_m: float | None  # on the ground, between the two [m]

    @property
    def kind_right(self) -> bool:
        return self.found is not None and self.found.kind == self.placed.kind


@dataclass(frozen=True)
class EventsSummary:
    """Per placed feature (route order) its match, and the found events no feature took with their distance from
    the route's start [m] (route order)."""

    matches: list[EventMatch]
    extra: list[tuple[FoundEvent, float]]

    @property
    def found(self) -> int:
        return sum(m.found is not None for m in self.matches)

    def text(self) -> str:
        lines = [f"road events: {len(self.matches)} placed, {self.found} found "
                 f"({sum(m.kind_right for m in self.matches)} of the right kind), {len(self.extra)} extra"]
        for m in self.matches:
            p = m.placed
            head = f"  {p.kind:<7} at {p.center_m:6.0f} m, {1000 * p.amplitude_m:3.0f} mm ({severity(p.amplitude_m)})"
            if m.found is None or m.distance_m is None:
                lines.append(f"{head}: not found")
            else:
                lines.append(f"{head}: {_describe(m.found)}, {m.distance_m:.1f} m away")
        lines += [f"  extra   at {at_m:6.0f} m: {_describe(e)}" for e, at_m in self.extra]
        return "\n".join(lines)


def _describe(e: FoundEvent) -> str:
    return (f"{e.kind} {e.severity} {1000 * e.amplitude_m:.0f} mm "
            f"(detected by {e.passes_detected} of {e.passes_over} passes)")


def ground_distance_m(lat_a: float, lon_a: float, lat_b: float, lon_b: float) -> float:
    """Distance between two nearby points (equirectangular; far below 0.1 % off within a few km). [m]"""
    mean_lat = math.radians(0.5 * (lat_a + lat_b))
    dx = math.radians(lon_b - lon_a) * math.cos(mean_lat)
    dy = math.radians(lat_b - lat_a)
    return EARTH_RADIUS_M * math.hypot(dx, dy)


def found_events(feature_collection: dict[str, Any]) -> list[FoundEvent]:
    """The events of a ``GET /v1/events`` answer (a GeoJSON FeatureCollection)."""
    out = []
    for f in feature_collection["features"]:
        p = f["properties"]
        lon, lat = f["geometry"]["coordinates"]
        out.append(FoundEvent(p["event_id"], p["kind"], p["severity"], float(p["amplitude_m"]), float(lat),
                              float(lon), int(p["passes_detected"]), int(p["passes_over"])))
    return out


def match_events(placed: Sequence[PlacedTruth], found: Iterable[FoundEvent], route_start: tuple[float, float],
                 max_distance_m: float = MATCH_M) -> EventsSummary:
    """Each placed feature's nearest found event within ``max_distance_m``, one to one, closest pairs first.

    ``route_start``: (lat, lon) of the route's start [deg], from which the extras' distances are measured.
    """
    events = list(found)
    pairs = sorted((ground_distance_m(p.lat, p.lon, e.lat, e.lon), i, j)
                   for i, p in enumerate(placed) for j, e in enumerate(events))
    taken_p: dict[int, tuple[int, float]] = {}
    taken_e: set[int] = set()
    for d, i, j in pairs:
        if d > max_distance_m:
            break
        if i not in taken_p and j not in taken_e:
            taken_p[i] = (j, d)
            taken_e.add(j)
    matches = []
    for i, p in enumerate(placed):
        j, d = taken_p.get(i, (-1, math.nan))
        matches.append(EventMatch(p, events[j] if j >= 0 else None, d if j >= 0 else None))
    extra = sorted(((e, ground_distance_m(*route_start, e.lat, e.lon)) for j, e in enumerate(events)
                    if j not in taken_e), key=lambda ea: (ea[1], ea[0].event_id))
    return EventsSummary(sorted(matches, key=lambda m: m.placed.center_m), extra)
