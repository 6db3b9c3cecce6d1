"""The atom key's pooling as it was written first (``app.events.service.pool_key`` before its projections were
vectorised and before clusters that cannot lie in the key's cell were skipped): every row projected one by one,
every cluster pooled, the events kept by their home. ``test_event_store`` checks the service against it."""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from typing import Any

import h3

from app.events.pooling import Detection, PassOver, pool_events
from app.events.service import NEAR_BUCKET_DEG, OwnedEvent, along_across_m, circular_mean_deg, offset_point
from app.segments.key import bucket_centre_deg, segment_key
from app.segments.layout import heading_diff_deg

__all__ = ["reference_pool_key"]


def reference_pool_key(cell: str, bucket: int, detections: Sequence[Any], spans: Sequence[Any],
                       h3_resolution: int) -> list[OwnedEvent]:
    centre = bucket_centre_deg(cell, bucket)
    key = segment_key(cell, centre)
    near = [d for d in detections if heading_diff_deg(d.heading_deg, centre) <= NEAR_BUCKET_DEG]
    if not near:
        return []
    axis = circular_mean_deg(sorted(d.heading_deg for d in near))
    lat0, lon0 = h3.cell_to_latlng(cell)
    dets: list[Detection] = []
    across: dict[str, float] = {}
    by_id: dict[str, Any] = {}
    for d in near:
        u, across[d.detection_id] = along_across_m(lat0, lon0, axis, d.lat, d.lon)
        by_id[d.detection_id] = d
        dets.append(Detection(detection_id=d.detection_id, offset_m=u, time=d.detected_at, pass_id=d.pass_id,
                              vehicle_id=d.vehicle_id, kind=d.kind, amplitude_m=d.amplitude_m, length_m=d.length_m))
    passes = []
    for s in spans:
        if heading_diff_deg(s.heading_deg, centre) > NEAR_BUCKET_DEG:
            continue
        a, _ = along_across_m(lat0, lon0, axis, s.start_lat, s.start_lon)
        b, _ = along_across_m(lat0, lon0, axis, s.end_lat, s.end_lon)
        passes.append(PassOver(pass_id=s.pass_id, time=s.passed_at, start_m=min(a, b), end_m=max(a, b)))
    out = []
    for ev in pool_events(dets, passes):
        mid = statistics.median(across[i] for i in ev.detection_ids)
        lat, lon = offset_point(lat0, lon0, axis, ev.offset_m)
        lat, lon = offset_point(lat, lon, (axis + 90.0) % 360.0, mid)
        heading = circular_mean_deg(sorted(by_id[i].heading_deg for i in ev.detection_ids))
        home = h3.latlng_to_cell(lat, lon, h3_resolution)
        if segment_key(home, heading) == key:
            out.append(OwnedEvent(key=key, cell=home, lat=lat, lon=lon, heading_deg=heading, pooled=ev))
    return out
