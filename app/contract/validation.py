"""Validating a measurement batch (v1 contract), every problem named by its JSON path.

Validation is done on numpy arrays (fast for large batches); the pydantic
schema in ``schemas.py`` documents the same body in the OpenAPI document.
The server (``app.batches``) and the CLI (``app.cli.batch_input``) both read
a batch through :func:`validate_batch`.
"""

from __future__ import annotations

import json
import math
import uuid
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any

import numpy as np
import numpy.typing as npt

from app.contract.constants import (
    BATCH_FIELDS,
    CORNER_KEYS,
    CORNERS,
    GPS_KEYS,
    GPS_OVERLAP_MARGIN_S,
    GPS_RANGES,
    MAX_GPS_GAP_S,
    MAX_SEQ,
    MIN_BATCH_DURATION_S,
    MIN_GPS_FIXES,
    SAMPLE_RATE_RANGE_HZ,
    TRIP_ID_MAX_CHARS,
)
from app.inputs import unstorable_text

#: A validated sample array. [unit of its field]
FloatArray = npt.NDArray[np.float64]
#: A problem found: ``{"path": JSON path, "message": what is wrong}``.
Error = dict[str, str]
#: What a sample array may hold: JSON numbers. ``bool`` is a subclass of ``int`` that numpy would read
#: as 1.0/0.0, and numpy reads a numeric string ("1.5") as its number: both are refused.
_NUMBER_TYPES: frozenset[type] = frozenset({float, int})
_CORNER_LIST = f"{', '.join(CORNERS[:-1])} or {CORNERS[-1]}"
_RATE_LO, _RATE_HI = SAMPLE_RATE_RANGE_HZ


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
    sprung_accel_mps2: FloatArray
    deflection_m: FloatArray
    damper_current_a: FloatArray | None
    damper_force_n: FloatArray | None


@dataclass
class ParsedBatch:
    batch_id: str
    trip_id: str
    seq: int
    start_time: datetime
    sample_rate_hz: float
    corners: dict[str, Corner]
    gps_t_s: FloatArray
    gps_lat: FloatArray
    gps_lon: FloatArray
    gps_speed_mps: FloatArray
    gps_heading_deg: FloatArray

    @property
    def n_samples(self) -> int:
        return next(iter(self.corners.values())).deflection_m.size


class BatchInvalid(ValueError):
    def __init__(self, errors: list[Error]):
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


def _array(errors: list[Error], path: str, value: Any, *, min_len: int = 1) -> FloatArray | None:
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


def _array_checked(errors: list[Error], path: str, value: list[Any], *, min_len: int = 1) -> FloatArray | None:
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


def _sized_and_finite(errors: list[Error], path: str, arr: FloatArray, min_len: int) -> FloatArray | None:
    if arr.size < min_len:
        errors.append({"path": path, "message": f"must have at least {min_len} values"})
        return None
    bad = ~np.isfinite(arr)
    if bad.any():
        i = int(np.argmax(bad))
        errors.append({"path": f"{path}[{i}]", "message": "must be a finite number (NaN or infinite given)"})
        return None
    return arr


def validate_batch(doc: Any, *, clock: ClockBounds | None = None) -> ParsedBatch:
    """Validate a decoded JSON batch; raises :class:`BatchInvalid` with every problem found.

    ``clock``: the start times a new batch may have; None (a stored batch read again) checks none.
    """
    errors: list[Error] = []
    if not isinstance(doc, dict):
        raise BatchInvalid([{"path": "$", "message": "the body must be a JSON object"}])
    for key in BATCH_FIELDS:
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
        if not isinstance(trip_id, str) or not trip_id or len(trip_id) > TRIP_ID_MAX_CHARS:
            errors.append({"path": "$.trip_id",
                           "message": f"must be a non-empty string of at most {TRIP_ID_MAX_CHARS} characters"})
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
                or not _RATE_LO <= fs <= _RATE_HI or not math.isfinite(fs):
            errors.append({"path": "$.sample_rate_hz",
                           "message": f"must be a number from {_RATE_LO:g} to {_RATE_HI:g}"})
            fs = None
        else:
            fs = float(fs)
    corners: dict[str, Corner] = {}
    length = None  # samples per corner array, once one is read
    raw_corners = doc.get("corners")
    if "corners" in doc:
        if not isinstance(raw_corners, dict) or not raw_corners:
            errors.append({"path": "$.corners",
                           "message": f"must be an object with at least one of {', '.join(CORNERS)}"})
        else:
            for name, c in raw_corners.items():
                base = f"$.corners.{_path_key(name)}"
                if name not in CORNERS:
                    errors.append({"path": base, "message": f"unknown corner: use {_CORNER_LIST}"})
                    continue
                if not isinstance(c, dict):
                    errors.append({"path": base, "message": "must be an object"})
                    continue
                unknown = set(c) - set(CORNER_KEYS)
                for u in sorted(unknown):
                    errors.append({"path": f"{base}.{_path_key(u)}", "message": "unknown field"})
                arrs: dict[str, FloatArray | None] = {}
                for key in CORNER_KEYS[:2]:
                    if key not in c:
                        errors.append({"path": f"{base}.{key}", "message": "is required"})
                    else:
                        arrs[key] = _array(errors, f"{base}.{key}", c[key])
                has_i, has_f = "damper_current_a" in c, "damper_force_n" in c
                if has_i == has_f:
                    errors.append({"path": f"{base}.damper_current_a",
                                   "message": "give exactly one of damper_current_a and damper_force_n"})
                for key in CORNER_KEYS[2:]:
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
                accel, deflection = arrs.get("sprung_accel_mps2"), arrs.get("deflection_m")
                if accel is not None and deflection is not None and has_i != has_f:
                    corners[name] = Corner(name, accel, deflection, arrs.get("damper_current_a"),
                                           arrs.get("damper_force_n"))
            if length is not None and fs is not None and length < MIN_BATCH_DURATION_S * fs:
                errors.append({"path": "$.corners", "message": f"under one second of samples ({length} at {fs:g} Hz)"})
    gps = doc.get("gps")
    g: dict[str, FloatArray | None] = {}
    if "gps" in doc:
        if not isinstance(gps, dict):
            errors.append({"path": "$.gps", "message": "must be an object"})
        else:
            for key in GPS_KEYS:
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
                if t.size < MIN_GPS_FIXES:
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
            for key, lo, hi in GPS_RANGES:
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
    t_s, lat, lon, speed, heading = (g[k] for k in GPS_KEYS)
    assert t_s is not None and lat is not None and lon is not None and speed is not None and heading is not None
    return ParsedBatch(batch_id, trip_id, seq, start, fs, corners, t_s, lat, lon, speed, heading)
