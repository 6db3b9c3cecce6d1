"""What the map page asks of the server besides the v1 calls: where the segments are, ISO 8608's table."""

from __future__ import annotations

import math
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.segments.models import Segment
from estimator.iso8608 import ISO8608_BAND_CYCLES_PER_M, ISO8608_CLASSES, ISO8608_WAVINESS, N0_CYCLES_PER_M


def segment_extent(*, session: Session) -> dict[str, Any]:
    """``{"bbox": [min_lon, min_lat, max_lon, max_lat] | None, "segments": n}`` of all segment centres. [deg]"""
    lo_lon, lo_lat, hi_lon, hi_lat, n = session.execute(
        select(func.min(Segment.lon), func.min(Segment.lat), func.max(Segment.lon), func.max(Segment.lat),
               func.count())).one()
    return {"bbox": None if not n else [lo_lon, lo_lat, hi_lon, hi_lat], "segments": int(n)}


def iso8608_table() -> dict[str, Any]:
    """ISO 8608's classes as the page draws them (bands, legend, filters), from ``estimator.iso8608``.

    ``{"n0_cycles_per_m", "waviness", "band_cycles_per_m": [n_min, n_max], "classes": [{"letter",
    "lower_gd_n0_m3", "mean_gd_n0_m3", "upper_gd_n0_m3"}, ...]}`` in the estimator's order (A-H).
    A's lower limit is 0 as the estimator stores it; H's upper one (infinite there) is ``None``: JSON has
    no infinity. [cycles/m], [-], [m^3]
    """
    return {
        "n0_cycles_per_m": N0_CYCLES_PER_M,
        "waviness": ISO8608_WAVINESS,
        "band_cycles_per_m": list(ISO8608_BAND_CYCLES_PER_M),
        "classes": [{"letter": c.letter, "lower_gd_n0_m3": c.lower_gd_n0_m3, "mean_gd_n0_m3": c.mean_gd_n0_m3,
                     "upper_gd_n0_m3": c.upper_gd_n0_m3 if math.isfinite(c.upper_gd_n0_m3) else None}
                    for c in ISO8608_CLASSES],
    }
