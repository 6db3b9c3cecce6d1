"""The writer: a simulated drive as the CLI's ``.npz`` and as v1 batch bodies.

:func:`to_npz` writes the arrays ``roadahead process`` reads;
:func:`to_batches` cuts the drive into the JSON bodies of ``POST /v1/batches``
(``docs/api.md``). Kept apart from :mod:`roadahead_sim.drive`, which makes
the :class:`~roadahead_sim.drive.Drive`, so that the simulator's wire format
lives in one module. No numba.
"""

from __future__ import annotations

import math
import uuid
from datetime import UTC, datetime, timedelta
from typing import TYPE_CHECKING, Any

import numpy as np

from ._checks import positive

if TYPE_CHECKING:
    from .drive import Drive

__all__ = ["to_npz", "to_batches"]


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
    if corner not in ("FL", "FR", "RL", "RR"):
        raise ValueError(f"corner must be FL, FR, RL or RR, {corner!r} was given")
    if damper_channel not in ("current", "force"):
        raise ValueError(f"damper_channel must be 'current' or 'force', {damper_channel!r} was given")
    fs = drive.sample_rate_hz
    gps_dt = float(np.max(np.diff(drive.gps.t_s))) if drive.gps.t_s.size > 1 else math.inf
    min_len = int(math.ceil(max(1.0, 2.0 * gps_dt) * fs - 1e-9))
    n_chunk = int(round(positive("chunk_s", chunk_s) * fs))
    if n_chunk < min_len:
        raise ValueError(f"chunk_s must be at least {min_len / fs:g} s (1 s and two GPS fixes), "
                         f"{chunk_s!r} was given")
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
    values = {"sprung_accel_mps2": drive.sprung_accel_mps2, "deflection_m": drive.deflection_m}
    if damper_channel == "current":
        values["damper_current_a"] = drive.damper_current_a
    else:
        values["damper_force_n"] = drive.measured_damper_force_n
    g = drive.gps
    fix_pos = g.t_s * fs  # fix times in samples, to compare with the integer chunk bounds
    batches = []
    for seq, (i0, i1) in enumerate(zip(bounds[:-1], bounds[1:], strict=False)):
        last = i1 == n
        sel = (fix_pos >= i0 - 1e-6) & ((fix_pos < i1 - 1e-6) | last)
        t0 = i0 / fs
        stamp = t_start + timedelta(seconds=t0)
        batches.append({
            "batch_id": str(uuid.uuid5(uuid.NAMESPACE_URL, f"roadahead-sim/{trip_id}/{seq}/{n_chunk}")),
            "trip_id": trip_id,
            "seq": seq,
            "start_time": _rfc3339(stamp),
            "sample_rate_hz": int(fs) if float(fs).is_integer() else float(fs),
            "corners": {corner: {k: v[i0:i1].tolist() for k, v in values.items()}},
            "gps": {
                # A fix at the chunk start may compute as -1e-17: it is at 0.
                "t_s": np.maximum(g.t_s[sel] - t0, 0.0).tolist(),
                "lat": g.lat[sel].tolist(),
                "lon": g.lon[sel].tolist(),
                "speed_mps": g.speed_mps[sel].tolist(),
                "heading_deg": g.heading_deg[sel].tolist(),
            },
        })
    return batches


def _rfc3339(t: datetime) -> str:
    frac = f"{t.microsecond // 1000:03d}" if t.microsecond % 1000 == 0 else f"{t.microsecond:06d}"
    return t.strftime("%Y-%m-%dT%H:%M:%S.") + frac + "Z"
