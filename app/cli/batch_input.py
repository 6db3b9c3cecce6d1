"""``roadahead process`` on v1 batch JSON files: one corner of one trip, read through the server's validator.

Each batch is checked by :func:`app.contract.validation.validate_batch` (without the server's clock
bounds: a recorded trip may be old), so the CLI accepts exactly the batches the server accepts, and
refuses the others with the server's field path and message. On top of that, what makes the batches
one trip: one ``trip_id``, ``seq`` without gaps, one sample rate, one damper channel. The GPS fixes
(times relative to each batch's first sample) are interpolated onto the trip's sample clock.

Every refusal is an :class:`estimator.io.InputError` naming the file (and the batch in a list),
as the .npz reader's are.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from app.contract.constants import CORNERS
from app.contract.validation import BatchInvalid, Error, ParsedBatch, validate_batch
from estimator.io import DriveInput, InputError, existing_file, read_json

__all__ = ["read_batch_trip"]

#: The problems of one batch named in its error line; the others are counted.
SHOWN_ERRORS = 3


def _batch_files(paths: list[Path]) -> list[Path]:
    files: list[Path] = []
    for p in paths:
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix.lower() == ".json" and q.is_file())
            if not found:
                raise InputError(f"input directory {p} holds no .json batch files")
            files.extend(found)
        else:
            files.append(existing_file(p, "input"))
    return files


def _problems(errors: list[Error]) -> str:
    """The validator's problems on one line: ``$.path message; ...`` (the first few, then how many more)."""
    text = "; ".join(f"{e['path']} {e['message']}" for e in errors[:SHOWN_ERRORS])
    more = len(errors) - SHOWN_ERRORS
    return text + (f"; and {more} more" if more > 0 else "")


def _read_batches(files: list[Path]) -> list[tuple[str, ParsedBatch]]:
    """Every batch of ``files`` (a body per file, or a list of them), validated, with where it was read."""
    batches: list[tuple[str, ParsedBatch]] = []
    for f in files:
        data = read_json(f, "input")
        items = data if isinstance(data, list) else [data]
        if not items:
            raise InputError(f"{f}: the list of batches is empty")
        for i, b in enumerate(items):
            where = f"{f} batch {i}" if isinstance(data, list) else str(f)
            try:
                batches.append((where, validate_batch(b)))
            except BatchInvalid as exc:
                raise InputError(f"{where}: {_problems(exc.errors)}") from None
    return batches


def read_batch_trip(paths: list[Path], corner: str | None = None) -> DriveInput:
    """One corner of one trip from v1 batch JSON files (or directories of them), joined in ``seq`` order.

    ``corner``: FL, FR, RL or RR (default: the first present in the first batch, in that order). The
    batches must share one ``trip_id``, one sample rate and one damper channel, with ``seq`` without
    gaps. Raises :class:`estimator.io.InputError`.
    """
    files = _batch_files(paths)
    batches = _read_batches(files)
    # -- the trip: one trip_id, seq n, n + 1, ... without gaps, one sample rate
    trips = {b.trip_id for _, b in batches}
    if len(trips) > 1:
        raise InputError(f"the batches belong to more than one trip: {sorted(trips)}; process one trip at a time")
    batches.sort(key=lambda wb: wb[1].seq)
    seqs = [b.seq for _, b in batches]
    dup = sorted({s for s in seqs if seqs.count(s) > 1})
    if dup:
        raise InputError(f"seq {dup[0]} appears more than once in the batches")
    missing = sorted(set(range(seqs[0], seqs[-1] + 1)) - set(seqs))
    if missing:
        raise InputError(f"the trip has a gap: seq {missing[0]} is missing (seqs {seqs[0]}-{seqs[-1]} given)")
    warnings = []
    if seqs[0] != 0:
        warnings.append(f"the trip starts at seq {seqs[0]}, not 0: earlier batches are missing")
    rates = {b.sample_rate_hz for _, b in batches}
    if len(rates) > 1:
        raise InputError(f"the batches of one trip must share one sample_rate_hz, {sorted(rates)} were given")
    fs = batches[0][1].sample_rate_hz
    # -- the corner
    if corner is None:
        first = batches[0][1].corners
        corner = next(c for c in CORNERS if c in first)
    for where, b in batches:
        if corner not in b.corners:
            raise InputError(f"{where}: corner {corner} is missing (has {', '.join(sorted(b.corners))})")
    # -- the arrays, joined; GPS times relative to each batch's start, on the trip's sample clock
    accel, deflection, current, force = [], [], [], []
    gps_t, gps_lat, gps_lon, gps_speed, gps_heading = [], [], [], [], []
    channel = None
    n_before = 0
    t0 = batches[0][1].start_time
    for where, b in batches:
        c = b.corners[corner]
        this = "force" if c.damper_force_n is not None else "current"
        if channel is not None and this != channel:
            raise InputError(f"{where} corners.{corner}: the trip mixes damper_current_a and damper_force_n "
                             "between batches")
        channel = this
        accel.append(c.sprung_accel_mps2)
        deflection.append(c.deflection_m)
        if c.damper_force_n is not None:
            force.append(c.damper_force_n)
        elif c.damper_current_a is not None:
            current.append(c.damper_current_a)
        offset = n_before / fs
        drift_s = (b.start_time - t0).total_seconds() - offset
        if abs(drift_s) > 1.0:
            warnings.append(f"{where}: start_time is {drift_s:+.1f} s off the sample count; times are taken "
                            "from the sample count")
        gps_t.append(b.gps_t_s + offset)
        gps_lat.append(b.gps_lat)
        gps_lon.append(b.gps_lon)
        gps_speed.append(b.gps_speed_mps)
        gps_heading.append(b.gps_heading_deg)
        n_before += c.deflection_m.size
    tg = np.concatenate(gps_t)
    if np.any(np.diff(tg) <= 0.0):
        raise InputError("GPS times of consecutive batches overlap (t_s beyond the batch's own samples)")
    t = np.arange(n_before) / fs
    hd = np.rad2deg(np.unwrap(np.deg2rad(np.concatenate(gps_heading))))
    return DriveInput(
        source=", ".join(str(f) for f in files) if len(files) <= 3 else f"{files[0]} ... ({len(files)} files)",
        fmt="batch", sample_rate_hz=fs, sprung_accel_mps2=np.concatenate(accel),
        deflection_m=np.concatenate(deflection), speed_mps=np.interp(t, tg, np.concatenate(gps_speed)),
        damper_current_a=np.concatenate(current) if current else None,
        damper_force_n=np.concatenate(force) if force else None,
        lat=np.interp(t, tg, np.concatenate(gps_lat)), lon=np.interp(t, tg, np.concatenate(gps_lon)),
        heading_deg=np.mod(np.interp(t, tg, hd), 360.0), corner=corner, trip_id=batches[0][1].trip_id,
        batches=len(batches), warnings=warnings)
