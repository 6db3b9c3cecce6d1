"""The writer: a simulated drive as the CLI's ``.npz`` and as v1 batch bodies.

:func:`to_npz` writes the arrays ``roadahead process`` reads;
:func:`to_batches` cuts the drive into the JSON bodies of ``POST /v1/batches``
(``docs/api.md``). Kept apart from :mod:`roadahead_sim.drive`, which makes
the :class:`~roadahead_sim.drive.Drive`, so that the simulator's wire format
lives in one module. The body's names, the rate range and the minimum chunk
are the contract's (:mod:`app.contract.constants`, the one part of ``app``
the simulator imports), so that the server takes every body written. No numba.
"""

from __future__ import annotations

import math
import uuid
from datetime import UTC, datetime, timedelta
from typing import TYPE_CHECKING, Any

import numpy as np

from app.contract.constants import (
    BATCH_FIELDS,
    CORNER_KEYS,
    CORNERS,
    GPS_KEYS,
    GPS_OVERLAP_MARGIN_S,
    MAX_GPS_GAP_S,
    MIN_BATCH_DURATION_S,
    MIN_GPS_FIXES,
    SAMPLE_RATE_RANGE_HZ,
    TRIP_ID_MAX_CHARS,
)

from ._checks import positive

if TYPE_CHECKING:
    from .drive import Drive

__all__ = ["to_npz", "to_batches"]

# The body's names are the contract's, unpacked: a field the contract adds or drops stops this module at
# import instead of letting it write bodies the server refuses.
_BATCH_ID_KEY, _TRIP_ID_KEY, _SEQ_KEY, _START_TIME_KEY, _SAMPLE_RATE_KEY, _CORNERS_KEY, _GPS_KEY = BATCH_FIELDS
_ACCEL_KEY, _DEFLECTION_KEY, _CURRENT_KEY, _FORCE_KEY = CORNER_KEYS
_GPS_T_KEY, _GPS_LAT_KEY, _GPS_LON_KEY, _GPS_SPEED_KEY, _GPS_HEADING_KEY = GPS_KEYS
#: The damper channel a body carries, by the name :func:`to_batches` takes it by.
_DAMPER_KEY_OF_CHANNEL = {"current": _CURRENT_KEY, "force": _FORCE_KEY}


def to_npz(drive: Drive, path: Any, *, include_truth: bool = False) -> None:
    """Write ``drive`` in the CLI's input format (``numpy.savez``; :func:`estimator.io.read_npz_drive` reads it).

    Keys: ``sample_rate_hz`` (scalar), and per sample
    ``sprung_accel_mps2``, ``deflection_m``, ``damper_current_a``,
    ``speed_mps`` (the car's measured speed), ``lat``, ``lon``,
    ``heading_deg`` (GPS interpolated to the samples). With
    ``include_truth`` also ``time_s`` and ``true_*`` arrays.
    """
    lat, lon, hd = drive.gps.at(drive.time_s)
    data: dict[str, Any] = dict(
        sample_rate_hz=np.float64(drive.sample_rate_hz), sprung_accel_mps2=drive.sprung_accel_mps2,
        deflection_m=drive.deflection_m, damper_current_a=drive.damper_current_a,
        speed_mps=drive.measured_speed_mps, lat=lat, lon=lon, heading_deg=hd)
    if include_truth:
        data.update(time_s=drive.time_s, true_sprung_accel_mps2=drive.true_sprung_accel_mps2,
                    true_deflection_m=drive.true_deflection_m, true_damper_force_n=drive.damper_force_n,
                    true_speed_mps=drive.speed_mps, true_distance_m=drive.distance_m,
                    true_road_elevation_m=drive.road_elevation_at_tyre_m)
    np.savez(path, **data)


def to_batches(drive: Drive, chunk_s: float, trip_id: str, *, corner: str = "FL",
               start_time: str | datetime = "2026-12-13T10:00:00.000Z",
               damper_channel: str = "current") -> list[dict]:
    """``drive`` cut into v1-contract batch bodies (JSON-serialisable dicts).

    Chunks of ``round(chunk_s * fs)`` samples numbered ``seq`` from 0; a
    remainder shorter than the contract's minimum (1 s, and two GPS
    fixes) joins the last chunk, so concatenating the chunks gives the
    drive back exactly. Each GPS fix goes to the chunk whose time span
    ``[start, next start)`` holds it; ``t_s`` is relative to the chunk's
    ``start_time``. ``batch_id`` is a UUID5 of (trip_id, seq, chunk
    length): re-cutting the same drive the same way is idempotent; use a
    new ``trip_id`` for a different drive.

    The names, the rate range and the minimum chunk are the contract's
    (:mod:`app.contract.constants`). What the contract would refuse of the
    arguments or the drive raises ``ValueError`` here: an unknown corner, a
    ``trip_id`` empty or too long, a sample rate out of range, GPS with fewer
    than two fixes, out of time order or slower than 1 Hz, and a chunk
    whose GPS does not reach its samples.

    Parameters
    ----------
    drive : Drive
    chunk_s : float
        Chunk length. [s]
    trip_id : str
    corner : {"FL", "FR", "RL", "RR"}
    start_time : str (RFC 3339) or datetime
        Time of the drive's first sample.
    damper_channel : {"current", "force"}
        Send ``damper_current_a`` or ``damper_force_n`` (measured, noisy).
    """
    if corner not in CORNERS:
        raise ValueError(f"corner must be {', '.join(CORNERS[:-1])} or {CORNERS[-1]}, {corner!r} was given")
    if damper_channel not in _DAMPER_KEY_OF_CHANNEL:
        raise ValueError(f"damper_channel must be {' or '.join(map(repr, _DAMPER_KEY_OF_CHANNEL))}, "
                         f"{damper_channel!r} was given")
    if not isinstance(trip_id, str) or not 0 < len(trip_id) <= TRIP_ID_MAX_CHARS:
        given = f"{len(trip_id)} characters" if isinstance(trip_id, str) and trip_id else repr(trip_id)
        raise ValueError(f"trip_id must be a non-empty string of at most {TRIP_ID_MAX_CHARS} characters, "
                         f"{given} was given")
    fs = drive.sample_rate_hz
    lo_hz, hi_hz = SAMPLE_RATE_RANGE_HZ
    if not lo_hz <= fs <= hi_hz:
        raise ValueError(f"the drive's sample_rate_hz must be {lo_hz:g} to {hi_hz:g} for v1 batches, {fs:g} was given")
    g = drive.gps
    if g.t_s.size < MIN_GPS_FIXES:
        raise ValueError(f"a batch needs at least {MIN_GPS_FIXES} GPS fixes, the drive has {g.t_s.size}")
    gps_gaps_s = np.diff(g.t_s)
    if np.any(gps_gaps_s <= 0.0):
        i = int(np.argmax(gps_gaps_s <= 0.0)) + 1
        raise ValueError(f"the drive's GPS fix times must increase, fix {i} does not")
    gps_dt = float(np.max(gps_gaps_s))
    if gps_dt > MAX_GPS_GAP_S:
        raise ValueError(f"the drive's GPS has a gap of {gps_dt:g} s, v1 batches need fixes at most "
                         f"{MAX_GPS_GAP_S:g} s apart")
    # The duration term is the validator's rule exactly. The GPS term is a float product (a 10 Hz interval
    # may read 0.1000...01 s): 1e-9 of a sample keeps a whole number of samples from rounding up.
    min_len = max(math.ceil(MIN_BATCH_DURATION_S * fs), math.ceil(MIN_GPS_FIXES * gps_dt * fs - 1e-9))
    n_chunk = int(round(positive("chunk_s", chunk_s) * fs))
    if n_chunk < min_len:
        raise ValueError(f"chunk_s must be at least {min_len / fs:g} s ({MIN_BATCH_DURATION_S:g} s and two GPS "
                         f"fixes), {chunk_s!r} was given")
    n = drive.n_samples
    if n < min_len:
        raise ValueError(f"the drive ({n / fs:g} s) is shorter than one batch ({min_len / fs:g} s)")
    bounds = list(range(0, n, n_chunk)) + [n]
    if len(bounds) > 2 and bounds[-1] - bounds[-2] < min_len:
        del bounds[-2]  # a short tail joins the previous chunk
    if isinstance(start_time, str):
        t_start = datetime.fromisoformat(start_time.replace("Z", "+00:00"))
    else:
        t_start = start_time
    if t_start.tzinfo is None:
        raise ValueError(f"start_time must carry a time zone, {start_time!r} was given")
    t_start = t_start.astimezone(UTC)
    damper = drive.damper_current_a if damper_channel == "current" else drive.measured_damper_force_n
    values = {_ACCEL_KEY: drive.sprung_accel_mps2, _DEFLECTION_KEY: drive.deflection_m,
              _DAMPER_KEY_OF_CHANNEL[damper_channel]: damper}
    fix_pos = g.t_s * fs  # fix times in samples, to compare with the integer chunk bounds
    batches = []
    for seq, (i0, i1) in enumerate(zip(bounds[:-1], bounds[1:], strict=False)):
        last = i1 == n
        sel = (fix_pos >= i0 - 1e-6) & ((fix_pos < i1 - 1e-6) | last)
        t0 = i0 / fs
        # A fix at the chunk start may compute as -1e-17: it is at 0.
        t_s = np.maximum(g.t_s[sel] - t0, 0.0)
        _check_chunk_gps(t_s, (i1 - i0) / fs, seq, t0)
        stamp = t_start + timedelta(seconds=t0)
        batches.append({
            _BATCH_ID_KEY: str(uuid.uuid5(uuid.NAMESPACE_URL, f"roadahead-sim/{trip_id}/{seq}/{n_chunk}")),
            _TRIP_ID_KEY: trip_id,
            _SEQ_KEY: seq,
            _START_TIME_KEY: _rfc3339(stamp),
            _SAMPLE_RATE_KEY: int(fs) if float(fs).is_integer() else float(fs),
            _CORNERS_KEY: {corner: {k: v[i0:i1].tolist() for k, v in values.items()}},
            _GPS_KEY: {
                _GPS_T_KEY: t_s.tolist(),
                _GPS_LAT_KEY: g.lat[sel].tolist(),
                _GPS_LON_KEY: g.lon[sel].tolist(),
                _GPS_SPEED_KEY: g.speed_mps[sel].tolist(),
                _GPS_HEADING_KEY: g.heading_deg[sel].tolist(),
            },
        })
    return batches


def _check_chunk_gps(t_s: np.ndarray, span_s: float, seq: int, t0: float) -> None:
    """Refuse a chunk whose fixes the contract would: too few, or none near its samples (``app.contract.validation``).

    Only a drive whose GPS leaves part of its samples uncovered is refused here: with fixes throughout, the
    minimum chunk holds enough of them.
    """
    where = f"batch {seq} ({t0:g} to {t0 + span_s:g} s of the drive)"
    if t_s.size < MIN_GPS_FIXES:
        raise ValueError(f"the drive's GPS does not cover its samples: {where} would carry {t_s.size} GPS fixes, "
                         f"at least {MIN_GPS_FIXES} are needed")
    # t_s >= 0 here, so only the far end of the contract's overlap window can be missed
    if not np.any(t_s <= span_s + GPS_OVERLAP_MARGIN_S):
        raise ValueError(f"the drive's GPS does not cover its samples: no fix of {where} lies within its time "
                         f"span (+- {GPS_OVERLAP_MARGIN_S:g} s)")


def _rfc3339(t: datetime) -> str:
    frac = f"{t.microsecond // 1000:03d}" if t.microsecond % 1000 == 0 else f"{t.microsecond:06d}"
    return t.strftime("%Y-%m-%dT%H:%M:%S.") + frac + "Z"
