"""Decoding and validating a measurement batch (v1 contract), every problem named by its JSON path.

Validation is done on numpy arrays (fast for large batches); the pydantic
schema in ``schemas.py`` documents the same body in the OpenAPI document.
"""

from __future__ import annotations

import json
import math
import uuid
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta

import numpy as np

from app.inputs import INT32_MAX, unstorable_text

CORNERS = ("FL", "FR", "RL", "RR")
SAMPLE_RATE_RANGE_HZ = (50.0, 5000.0)
#: GPS at least 1 Hz: no gap between fixes longer than this. [s]
MAX_GPS_GAP_S = 1.0 + 1e-6
#: A batch's GPS overlaps its samples when a fix lies within their time span widened by this on each
#: side: at 1 Hz the fix nearest an edge of the span may lie up to one interval outside it. [s]
GPS_OVERLAP_MARGIN_S = MAX_GPS_GAP_S
#: What a sample array may hold: JSON numbers. ``bool`` is a subclass of ``int`` that numpy would read
#: as 1.0/0.0, and numpy reads a numeric string ("1.5") as its number: both are refused.
_NUMBER_TYPES = frozenset({float, int})
#: The largest ``seq``: the worker stores ``seq + 1`` (the trip's next chunk) in an INTEGER column too.
MAX_SEQ = INT32_MAX - 1


@dataclass(frozen=True)
class ClockBounds:
    """The start times a new batch may have, by the server's clock ``now`` (UTC).

    From ``max_age_days`` before ``now`` (a fleet uploading its backlog) to ``max_ahead_s`` after it (clock
    skew): a car whose clock is years ahead would otherwise outweigh every other pass (the recency weight
    grows as exp(t / tau), ``app.segments.service``) and date its segments in the future.
    """

    now: datetime
    max_ahead_s: float
    max_age_days: float

    @property
    def earliest(self) -> datetime:
        return self.now - timedelta(days=self.max_age_days)

    @property
    def latest(self) -> datetime:
        return self.now + timedelta(seconds=self.max_ahead_s)


@dataclass
class Corner:
    name: str
    sprung_accel_mps2: np.ndarray
    deflection_m: np.ndarray
    damper_current_a: np.ndarray | None
    damper_force_n: np.ndarray | None


@dataclass
class ParsedBatch:
    batch_id: str
    trip_id: str
    seq: int
    start_time: datetime
    sample_rate_hz: float
    corners: dict[str, Corner]
    gps_t_s: np.ndarray
    gps_lat: np.ndarray
    gps_lon: np.ndarray
    gps_speed_mps: np.ndarray
    gps_heading_deg: np.ndarray

    @property
    def n_samples(self) -> int:
        return next(iter(self.corners.values())).deflection_m.size


class BatchInvalid(ValueError):
    def __init__(self, errors: list[dict]):
        super().__init__(f"{len(errors)} invalid field(s)")
        self.errors = errors


def parse_rfc3339(value: str) -> datetime:
    s = value.strip()
    if s.endswith(("Z", "z")):
        s = s[:-1] + "+00:00"
    dt = datetime.fromisoformat(s)
    if dt.tzinfo is None:
        raise ValueError("a time zone is required")
    try:
        return dt.astimezone(UTC)
    except OverflowError:  # 9999-12-31T23:59:59-12:00 or 0001-01-01T00:00:00+05:00: outside years 1-9999 in UTC
        raise ValueError("outside the years 1-9999 once converted to UTC") from None


def _path_key(name: str) -> str:
    """An object key as written in an error's path: escaped as in JSON when it is not storable text (a lone
    surrogate could not even be encoded into the answer)."""
    return name if unstorable_text(name) is None else json.dumps(name)[1:-1]


def _past_float64(x: int) -> bool:
    try:
        float(x)
    except OverflowError:
        return True
    return False


def _array(errors, path, value, *, min_len=1):
    """A flat array of finite numbers (JSON numbers only: not true, false, strings or null), or None with
    the error appended.

    numpy infers the type in the conversion: floats and integers give a numeric array, anything else
    (strings, null, huge integers, nesting) does not and takes the long way. Only true and false hide in a
    numeric array, as 1 and 0, so only elements equal to those have their types looked at: a scan of every
    element's type would cost about as much again as the conversion.
    """
    if not isinstance(value, list):
        errors.append({"path": path, "message": "must be an array of numbers"})
        return None
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError, OverflowError):
        arr = None
    if arr is None or arr.ndim != 1 or arr.dtype.kind not in "fi":
        return _array_checked(errors, path, value, min_len=min_len)
    for i in np.flatnonzero((arr == 0) | (arr == 1)).tolist():
        if type(value[i]) not in _NUMBER_TYPES:
            return _array_checked(errors, path, value, min_len=min_len)
    if arr.dtype != np.float64:
        arr = arr.astype(np.float64)
    return _sized_and_finite(errors, path, arr, min_len)


def _array_checked(errors, path, value, *, min_len=1):
    """``_array`` the long way: every element's type looked at, so that the error names the first bad one."""
    kinds = set(map(type, value))  # one pass in C, about as long as the conversion below
    if not kinds <= _NUMBER_TYPES and list not in kinds:
        i = next(i for i, x in enumerate(value) if type(x) not in _NUMBER_TYPES)
        errors.append({"path": f"{path}[{i}]",
                       "message": f"must be a number ({type(value[i]).__name__} given: not true, false, a string "
                                  "or null)"})
        return None
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        errors.append({"path": path, "message": "must be an array of numbers"})
        return None
    except OverflowError:  # an integer literal past float64's range
        i = next(i for i, x in enumerate(value) if type(x) is int and _past_float64(x))
        errors.append({"path": f"{path}[{i}]", "message": "must be a finite number (too large given)"})
        return None
    if arr.ndim != 1:
        errors.append({"path": path, "message": "must be a flat array of numbers"})
        return None
    return _sized_and_finite(errors, path, arr, min_len)


def _sized_and_finite(errors, path, arr, min_len):
    if arr.size < min_len:
        errors.append({"path": path, "message": f"must have at least {min_len} values"})
        return None
    bad = ~np.isfinite(arr)
    if bad.any():
        i = int(np.argmax(bad))
        errors.append({"path": f"{path}[{i}]", "message": "must be a finite number (NaN or infinite given)"})
        return None
    return arr


def validate_batch(doc, *, clock: ClockBounds | None = None) -> ParsedBatch:
    """Validate a decoded JSON batch; raises :class:`BatchInvalid` with every problem found.

    ``clock``: the start times a new batch may have; None (a stored batch read again) checks none.
    """
    errors: list[dict] = []
    if not isinstance(doc, dict):
        raise BatchInvalid([{"path": "$", "message": "the body must be a JSON object"}])
    for key in ("batch_id", "trip_id", "seq", "start_time", "sample_rate_hz", "corners", "gps"):
        if key not in doc:
            errors.append({"path": f"$.{key}", "message": "is required"})
    batch_id = doc.get("batch_id")
    if "batch_id" in doc:
        try:
            batch_id = str(uuid.UUID(str(batch_id)))
        except ValueError:
            errors.append({"path": "$.batch_id", "message": "must be a UUID"})
    trip_id = doc.get("trip_id")
    if "trip_id" in doc:
        if not isinstance(trip_id, str) or not trip_id or len(trip_id) > 200:
            errors.append({"path": "$.trip_id", "message": "must be a non-empty string of at most 200 characters"})
        elif (why := unstorable_text(trip_id)) is not None:
            errors.append({"path": "$.trip_id", "message": why})
    seq = doc.get("seq")
    if "seq" in doc and (not isinstance(seq, int) or isinstance(seq, bool) or not 0 <= seq <= MAX_SEQ):
        errors.append({"path": "$.seq", "message": f"must be an integer from 0 to {MAX_SEQ}"})
    start = None
    if "start_time" in doc:
        try:
            start = parse_rfc3339(doc["start_time"])
        except (TypeError, ValueError, AttributeError):
            errors.append({"path": "$.start_time", "message": "must be an RFC 3339 time with a zone, years 1-9999"})
        else:
            if clock is not None and start > clock.latest:
                errors.append({"path": "$.start_time", "message": f"is more than {clock.max_ahead_s:g} s ahead of "
                                                                  f"the server's clock ({clock.now.isoformat()})"})
            elif clock is not None and start < clock.earliest:
                errors.append({"path": "$.start_time",
                               "message": f"is more than {clock.max_age_days:g} days "
                                          f"before the server's clock ({clock.now.isoformat()})"})
    fs = doc.get("sample_rate_hz")
    if "sample_rate_hz" in doc:
        # the range test first: math.isfinite of an integer past float64's range raises OverflowError
        if not isinstance(fs, (int, float)) or isinstance(fs, bool) \
                or not SAMPLE_RATE_RANGE_HZ[0] <= fs <= SAMPLE_RATE_RANGE_HZ[1] or not math.isfinite(fs):
            errors.append({"path": "$.sample_rate_hz", "message": "must be a number from 50 to 5000"})
            fs = None
        else:
            fs = float(fs)
    corners: dict[str, Corner] = {}
    length = None  # samples per corner array, once one is read
    raw_corners = doc.get("corners")
    if "corners" in doc:
        if not isinstance(raw_corners, dict) or not raw_corners:
            errors.append({"path": "$.corners", "message": "must be an object with at least one of FL, FR, RL, RR"})
        else:
            for name, c in raw_corners.items():
                base = f"$.corners.{_path_key(name)}"
                if name not in CORNERS:
                    errors.append({"path": base, "message": "unknown corner: use FL, FR, RL or RR"})
                    continue
                if not isinstance(c, dict):
                    errors.append({"path": base, "message": "must be an object"})
                    continue
                unknown = set(c) - {"sprung_accel_mps2", "deflection_m", "damper_current_a", "damper_force_n"}
                for u in sorted(unknown):
                    errors.append({"path": f"{base}.{_path_key(u)}", "message": "unknown field"})
                arrs = {}
                for key in ("sprung_accel_mps2", "deflection_m"):
                    if key not in c:
                        errors.append({"path": f"{base}.{key}", "message": "is required"})
                    else:
                        arrs[key] = _array(errors, f"{base}.{key}", c[key])
                has_i, has_f = "damper_current_a" in c, "damper_force_n" in c
                if has_i == has_f:
                    errors.append({"path": f"{base}.damper_current_a",
                                   "message": "give exactly one of damper_current_a and damper_force_n"})
                for key in ("damper_current_a", "damper_force_n"):
                    if key in c:
                        arrs[key] = _array(errors, f"{base}.{key}", c[key])
                for key, arr in arrs.items():
                    if arr is None:
                        continue
                    if length is None:
                        length = arr.size
                    elif arr.size != length:
                        errors.append({"path": f"{base}.{key}",
                                       "message": f"has {arr.size} values; every corner array must have {length}"})
                if all(arrs.get(k) is not None for k in ("sprung_accel_mps2", "deflection_m")) and has_i != has_f:
                    corners[name] = Corner(name, arrs["sprung_accel_mps2"], arrs["deflection_m"],
                                           arrs.get("damper_current_a"), arrs.get("damper_force_n"))
            if length is not None and fs is not None and length < fs:
                errors.append({"path": "$.corners", "message": f"under one second of samples ({length} at {fs:g} Hz)"})
    gps = doc.get("gps")
    g = {}
    if "gps" in doc:
        if not isinstance(gps, dict):
            errors.append({"path": "$.gps", "message": "must be an object"})
        else:
            for key in ("t_s", "lat", "lon", "speed_mps", "heading_deg"):
                if key not in gps:
                    errors.append({"path": f"$.gps.{key}", "message": "is required"})
                else:
                    g[key] = _array(errors, f"$.gps.{key}", gps[key])
            sizes = {k: a.size for k, a in g.items() if a is not None}
            if sizes and len(set(sizes.values())) > 1:
                n_t = sizes.get("t_s", max(sizes.values()))
                for k, n in sizes.items():
                    if n != n_t:
                        errors.append({"path": f"$.gps.{k}", "message": f"has {n} values; gps.t_s has {n_t}"})
            t = g.get("t_s")
            if t is not None:
                if t.size < 2:
                    errors.append({"path": "$.gps.t_s", "message": "fewer than two GPS fixes"})
                elif np.any(np.diff(t) <= 0):
                    i = int(np.argmax(np.diff(t) <= 0)) + 1
                    errors.append({"path": f"$.gps.t_s[{i}]", "message": "must increase in time"})
                elif np.max(np.diff(t)) > MAX_GPS_GAP_S:
                    i = int(np.argmax(np.diff(t))) + 1
                    errors.append({"path": f"$.gps.t_s[{i}]", "message": "GPS must be at least 1 Hz (a gap over 1 s)"})
                elif length is not None and fs is not None:
                    span_s = length / fs
                    inside = (t >= -GPS_OVERLAP_MARGIN_S) & (t <= span_s + GPS_OVERLAP_MARGIN_S)
                    if not inside.any():
                        errors.append({"path": "$.gps.t_s",
                                       "message": f"no GPS fix within the samples' time span, 0 to {span_s:g} s "
                                                  f"(+- {GPS_OVERLAP_MARGIN_S:g} s); fixes span {t[0]:g} to "
                                                  f"{t[-1]:g} s"})
            for key, lo, hi in (("lat", -90, 90), ("lon", -180, 180), ("speed_mps", 0, 150), ("heading_deg", 0, 360)):
                a = g.get(key)
                if a is not None:
                    bad = (a < lo) | (a > hi) if key != "heading_deg" else (a < lo) | (a >= hi)
                    if bad.any():
                        i = int(np.argmax(bad))
                        errors.append({"path": f"$.gps.{key}[{i}]", "message": f"out of range [{lo}, {hi}]"})
    if errors:
        raise BatchInvalid(errors)
    # (no error: each of them was present and valid)
    assert batch_id is not None and trip_id is not None and seq is not None and start is not None and fs is not None
    return ParsedBatch(batch_id, trip_id, seq, start, fs, corners, g["t_s"], g["lat"], g["lon"],
                       g["speed_mps"], g["heading_deg"])
