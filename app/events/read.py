"""Road events as read: severity, the GeoJSON feature of an event, and its detections."""

from __future__ import annotations

from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.contract.constants import EVENT_SEVERITY_BANDS_M
from app.db import iso_utc
from app.events.models import EventDetection, RoadEvent
from app.segments.models import SegmentAtom


def severity(amplitude_m: float) -> str:
    """The contract's band of ``amplitude_m`` [m]: low under 25 mm, medium 25-50 mm, high over 50 mm."""
    for band, upper_m in EVENT_SEVERITY_BANDS_M:
        if upper_m is None or amplitude_m <= upper_m:
            return band
    raise AssertionError("the last band is unbounded")


def severity_bounds_m(band: str) -> tuple[float | None, float | None]:
    """(lower exclusive, upper inclusive) amplitude of ``band`` [m]; None: unbounded."""
    lower: float | None = None
    for name, upper_m in EVENT_SEVERITY_BANDS_M:
        if name == band:
            return lower, upper_m
        lower = upper_m
    raise ValueError(band)


def segment_ids_of_atoms(session: Session, atom_ids: set[str]) -> dict[str, str]:
    """The segment each of ``atom_ids`` is part of (an atom key not pooled into has none)."""
    want = sorted(atom_ids)
    out: dict[str, str] = {}
    for i in range(0, len(want), 500):
        out.update({a: s for a, s in session.execute(select(SegmentAtom.atom_id, SegmentAtom.segment_id).where(
            SegmentAtom.atom_id.in_(want[i:i + 500])))})
    return out


def feature(e: RoadEvent, segment_id: str | None) -> dict[str, Any]:
    """An event as a GeoJSON Point feature with the contract's properties."""
    props = {
        "event_id": e.event_id, "kind": e.kind, "segment_id": segment_id, "heading_deg": round(e.heading_deg, 2),
        "amplitude_m": round(e.amplitude_m, 4), "length_m": round(e.length_m, 2),
        "severity": severity(e.amplitude_m), "passes_detected": e.passes_detected, "passes_over": e.passes_over,
        "vehicles": e.vehicles, "confidence": e.confidence, "first_seen": iso_utc(e.first_seen),
        "last_seen": iso_utc(e.last_seen), "status": e.status, "updated_at": iso_utc(e.updated_at),
    }
    return {"type": "Feature", "id": e.event_id, "geometry": {"type": "Point", "coordinates": [e.lon, e.lat]},
            "properties": props}


def detections(session: Session, event_id: str, *, limit: int, offset: int) -> list[dict[str, Any]]:
    """The event's detections, newest first, paged."""
    rows = session.scalars(select(EventDetection).where(EventDetection.event_id == event_id).order_by(
        EventDetection.detected_at.desc(), EventDetection.detection_id.desc()).offset(offset).limit(limit)).all()
    return [{"detected_at": iso_utc(r.detected_at), "pass_id": r.pass_id, "kind": r.kind,
             "amplitude_m": r.amplitude_m, "length_m": r.length_m, "speed_mps": r.speed_mps,
             "position": {"type": "Point", "coordinates": [r.lon, r.lat]}, "heading_deg": r.heading_deg}
            for r in rows]
