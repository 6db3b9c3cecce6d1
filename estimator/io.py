"""Reading a recorded drive from files: an ``.npz`` of arrays, or the batch JSON files of one trip.

One corner of one drive comes back as a :class:`DriveInput` of per-sample arrays, checked: one
value per sample, equal lengths, a sample rate within the v1 contract's limits (``docs/api.md``,
"Uploading measurement batches"), finite values, GPS within range. Every refusal is an
:class:`InputError` whose message names the file (and the batch, the corner or the array) and what
is wrong, in one sentence: ``roadahead process`` prints it as its error line.

- :func:`read_npz_drive`: an ``.npz`` holding ``sample_rate_hz``, ``sprung_accel_mps2``,
  ``deflection_m``, ``speed_mps`` and ``damper_current_a`` or ``damper_force_n`` (optionally
  ``lat``, ``lon``, ``heading_deg``), as ``roadahead simulate`` writes it. Its arrays
  are memory-mapped (:mod:`estimator.npz_io`) and their values are checked chunk by chunk as the
  drive is walked (:meth:`DriveInput.chunks`), so the file is read once.
- :func:`read_batch_trip`: v1 batch bodies (one per file, or a list per file) of one trip, joined in
  ``seq`` order; the GPS fixes interpolated onto the trip's sample clock.

No command line here: the CLI (``app.cli``) maps :class:`InputError` to its own error.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from estimator.npz_io import NpzError, npz_keys, read_npz_arrays

__all__ = ["CORNERS", "NPZ_KEYS", "SAMPLE_ARRAYS", "SAMPLE_RATE_RANGE_HZ", "DriveInput", "InputError",
           "existing_file", "read_batch_trip", "read_json", "read_npz_drive"]

#: The v1 contract's limits (docs/api.md, "Uploading measurement batches").
SAMPLE_RATE_RANGE_HZ = (50.0, 5000.0)
CORNERS = ("FL", "FR", "RL", "RR")
#: A drive's per-sample arrays, in the order :meth:`DriveInput.chunks` hands them out
#: (the keywords of ``estimator.pipeline.TripProcessor.feed``).
SAMPLE_ARRAYS = ("sprung_accel_mps2", "deflection_m", "speed_mps", "damper_current_a", "damper_force_n", "lat",
                 "lon", "heading_deg")
#: The .npz keys :func:`read_npz_drive` reads (others, e.g. the ``true_*`` arrays of ``simulate --truth``,
#: are not touched).
NPZ_KEYS = ("sample_rate_hz", *SAMPLE_ARRAYS)


class InputError(ValueError):
    """An input file that cannot be used; the message says which and why, in one sentence."""


@dataclass
class DriveInput:
    """One corner of one drive, per-sample arrays, validated."""

    source: str
    fmt: str  # "npz" or "batch"
    sample_rate_hz: float
    sprung_accel_mps2: np.ndarray
    deflection_m: np.ndarray
    speed_mps: np.ndarray
    damper_current_a: np.ndarray | None = None
    damper_force_n: np.ndarray | None = None
    lat: np.ndarray | None = None
    lon: np.ndarray | None = None
    heading_deg: np.ndarray | None = None
    corner: str | None = None
    trip_id: str | None = None
    batches: int = 0
    warnings: list = field(default_factory=list)
    #: False for an .npz: its values are checked chunk by chunk as :meth:`chunks` hands them out.
    values_checked: bool = True

    @property
    def n_samples(self) -> int:
        return int(self.sprung_accel_mps2.size)

    @property
    def duration_s(self) -> float:
        return self.n_samples / self.sample_rate_hz

    def chunks(self, step: int) -> Iterator[tuple[slice, dict[str, Any]]]:
        """The drive in chunks of ``step`` samples: each chunk's slice and its arrays by name (``feed``'s keywords).

        The arrays are plain views of the chunk (the input may be a memmap): no copy. When the values
        are not checked yet (an .npz), each chunk's are, before it is handed out; raises
        :class:`InputError` at the first bad one.
        """
        n = self.n_samples
        for i in range(0, n, step):
            sl = slice(i, min(i + step, n))
            out: dict[str, Any] = {}
            for name in SAMPLE_ARRAYS:
                x = getattr(self, name)
                if x is not None:
                    out[name] = np.asarray(x[sl])
                    if not self.values_checked:
                        _check_chunk_values(name, out[name], i, self.source)
            yield sl, out


def _one_line(text: str) -> str:
    return " ".join(text.split())


def existing_file(path: Path, what: str) -> Path:
    """``path`` if it is an existing file, else :class:`InputError` naming it as ``what``."""
    if not path.exists():
        raise InputError(f"{what} {path} does not exist")
    if path.is_dir():
        raise InputError(f"{what} {path} is a directory, a file was expected")
    return path


def read_json(path: Path, what: str) -> Any:
    """The JSON value of a UTF-8 file; :class:`InputError` (naming it as ``what``) when it cannot be had."""
    existing_file(path, what)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(f"{what} {path} is not a UTF-8 text file") from None
    except OSError as exc:
        raise InputError(f"{what} {path} cannot be read: {exc.strerror}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{what} {path} is not valid JSON: {exc.msg} at line {exc.lineno} "
                         f"column {exc.colno}") from None


# --------------------------------------------------------------------------- checks


def _as_1d(name: str, value: Any, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{where}: {name} must be an array of numbers") from None
    if arr.ndim != 1:
        raise InputError(f"{where}: {name} must be one value per sample (1-D), shape {arr.shape} was given")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise InputError(f"{where}: {name} must be finite, {name}[{bad[0]}] = {float(arr[bad[0]])!r} "
                         f"({bad.size} non-finite values)")
    return arr


def _equal_lengths(arrays: dict[str, np.ndarray], where: str) -> int:
    sizes = {k: int(v.size) for k, v in arrays.items() if v is not None}
    lengths = list(sizes.values())
    if len(set(lengths)) > 1:
        common = max(set(lengths), key=lengths.count)
        odd = ", ".join(f"{k} has {n}" for k, n in sizes.items() if n != common)
        raise InputError(f"{where}: arrays of unequal length (one value per sample is needed): {odd}, "
                         f"the others {common}")
    return lengths[0]


def _check_rate(value: Any, where: str) -> float:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{where}: sample_rate_hz must be a number, {value!r} was given") from None
    if arr.size != 1 or isinstance(value, bool):
        raise InputError(f"{where}: sample_rate_hz must be a single number")
    fs = float(arr.reshape(-1)[0])
    if not (math.isfinite(fs) and SAMPLE_RATE_RANGE_HZ[0] <= fs <= SAMPLE_RATE_RANGE_HZ[1]):
        raise InputError(f"{where}: sample_rate_hz must be 50 to 5000 Hz, {fs:g} was given")
    return fs


def _check_gps_ranges(lat, lon, where: str) -> None:
    """``lat`` within +-90 and ``lon`` within +-180 degrees (by their extremes: no temporary arrays)."""
    if lat is not None and lat.size and not (-90.0 <= lat.min() and lat.max() <= 90.0):
        raise InputError(f"{where}: lat must be -90 to 90 degrees")
    if lon is not None and lon.size and not (-180.0 <= lon.min() and lon.max() <= 180.0):
        raise InputError(f"{where}: lon must be -180 to 180 degrees")


def _as_1d_samples(name: str, value: np.ndarray, where: str) -> np.ndarray:
    """:func:`_as_1d` for a (memory-mapped) .npz member: its shape checked where it lies, not copied to float.

    Real numbers stay in their dtype (``TripProcessor.feed`` converts each chunk); other dtypes go
    through :func:`_as_1d`. The values of a real array are checked chunk by chunk as they are walked
    (:func:`_check_chunk_values`), so the file is read once.
    """
    if value.dtype.kind not in "fiu":
        return _as_1d(name, value, where)
    if value.ndim != 1:
        raise InputError(f"{where}: {name} must be one value per sample (1-D), shape {value.shape} was given")
    return value


def _check_chunk_values(name: str, chunk: np.ndarray, first_index: int, where: str) -> None:
    """A chunk of a drive's array: finite samples, and ``lat``/``lon`` within +-90/+-180 degrees.

    Finite by its sum first (no temporary array: a NaN or an infinity makes the sum non-finite, so a
    finite sum means finite values; a sum that overflows is checked value by value). ``first_index``:
    the chunk's first sample in the drive, for the message.
    """
    if chunk.dtype.kind == "f" and not np.isfinite(np.sum(chunk)):
        finite = np.isfinite(chunk)
        if not finite.all():
            bad = np.flatnonzero(~finite)
            raise InputError(f"{where}: {name} must be finite, {name}[{first_index + int(bad[0])}] = "
                             f"{float(chunk[bad[0]])!r}")
    if name == "lat" and chunk.size and not (-90.0 <= chunk.min() and chunk.max() <= 90.0):
        raise InputError(f"{where}: lat must be -90 to 90 degrees")
    if name == "lon" and chunk.size and not (-180.0 <= chunk.min() and chunk.max() <= 180.0):
        raise InputError(f"{where}: lon must be -180 to 180 degrees")


def _parse_time(value: Any, where: str) -> datetime:
    if not isinstance(value, str):
        raise InputError(f"{where}: start_time must be an RFC 3339 string, {value!r} was given")
    try:
        t = datetime.fromisoformat(value.replace("Z", "+00:00").replace("z", "+00:00"))
    except ValueError:
        raise InputError(f"{where}: start_time must be an RFC 3339 time, {value!r} was given") from None
    if t.tzinfo is None:
        raise InputError(f"{where}: start_time must carry a time zone (e.g. Z), {value!r} was given")
    return t


# --------------------------------------------------------------------------- .npz


def read_npz_drive(path: Path) -> DriveInput:
    """One drive from an ``.npz``: its stored arrays memory-mapped (:mod:`estimator.npz_io`), not read whole.

    Shapes, lengths and the sample rate are checked here; the values as :meth:`DriveInput.chunks`
    walks the drive (``values_checked`` is False). Raises :class:`InputError`.
    """
    existing_file(path, "input")
    where = str(path)
    try:
        raw = read_npz_arrays(path, keys=NPZ_KEYS)
    except (NpzError, OSError, EOFError) as exc:
        raise InputError(f"{where} is not a readable .npz file ({_one_line(str(exc))[:80]})") from None
    keys = set(raw)
    for key in ("sample_rate_hz", "sprung_accel_mps2", "deflection_m", "speed_mps"):
        if key not in keys:
            present = ", ".join(sorted(npz_keys(path))) or "none"
            raise InputError(f"{where}: the key {key!r} is missing (has: {present})")
    if "damper_current_a" not in keys and "damper_force_n" not in keys:
        raise InputError(f"{where}: neither damper_current_a nor damper_force_n is present; one is needed")
    fs = _check_rate(raw["sample_rate_hz"], where)
    arrays = {k: _as_1d_samples(k, v, where) for k, v in raw.items() if k != "sample_rate_hz"}
    if "damper_current_a" in arrays and "damper_force_n" in arrays:
        arrays.pop("damper_current_a")
        warnings = ["both damper_current_a and damper_force_n are present; using the measured damper_force_n"]
    else:
        warnings = []
    if ("lat" in arrays) != ("lon" in arrays):
        raise InputError(f"{where}: lat and lon must come together")
    _equal_lengths(arrays, where)
    return DriveInput(source=where, fmt="npz", sample_rate_hz=fs, values_checked=False,
                      sprung_accel_mps2=arrays["sprung_accel_mps2"], deflection_m=arrays["deflection_m"],
                      speed_mps=arrays["speed_mps"], damper_current_a=arrays.get("damper_current_a"),
                      damper_force_n=arrays.get("damper_force_n"), lat=arrays.get("lat"),
                      lon=arrays.get("lon"), heading_deg=arrays.get("heading_deg"), warnings=warnings)


# --------------------------------------------------------------------------- batch JSON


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


def read_batch_trip(paths: list[Path], corner: str | None = None) -> DriveInput:
    """One corner of one trip from v1 batch JSON files (or directories of them), joined in ``seq`` order.

    ``corner``: FL, FR, RL or RR (default: the first present in the first batch). The batches must
    share one ``trip_id`` and one sample rate, with ``seq`` without gaps; the GPS fixes (times
    relative to each batch's first sample) are interpolated onto the trip's sample clock. Raises
    :class:`InputError`.
    """
    files = _batch_files(paths)
    batches: list[tuple[str, dict]] = []
    for f in files:
        data = read_json(f, "input")
        items = data if isinstance(data, list) else [data]
        if not items:
            raise InputError(f"{f}: the list of batches is empty")
        for i, b in enumerate(items):
            where = f"{f} batch {i}" if isinstance(data, list) else str(f)
            if not isinstance(b, dict):
                raise InputError(f"{where}: a batch must be a JSON object")
            batches.append((where, b))
    # -- the trip: one trip_id, seq 0, 1, 2 ... without gaps, one sample rate
    for where, b in batches:
        for key in ("sample_rate_hz", "corners", "gps"):
            if key not in b:
                raise InputError(f"{where}: {key} is missing")
        seq = b.get("seq", 0 if len(batches) == 1 else None)
        if isinstance(seq, bool) or not isinstance(seq, int) or seq < 0:
            raise InputError(f"{where}: seq must be a whole number >= 0, {b.get('seq')!r} was given")
    trips = {b.get("trip_id") for _, b in batches}
    if len(trips) > 1:
        raise InputError(f"the batches belong to more than one trip: {sorted(map(str, trips))}; "
                         "process one trip at a time")
    batches.sort(key=lambda wb: wb[1].get("seq", 0))
    seqs = [b.get("seq", 0) for _, b in batches]
    dup = sorted({s for s in seqs if seqs.count(s) > 1})
    if dup:
        raise InputError(f"seq {dup[0]} appears more than once in the batches")
    missing = sorted(set(range(seqs[0], seqs[-1] + 1)) - set(seqs))
    if missing:
        raise InputError(f"the trip has a gap: seq {missing[0]} is missing (seqs {seqs[0]}-{seqs[-1]} given)")
    warnings = []
    if seqs[0] != 0:
        warnings.append(f"the trip starts at seq {seqs[0]}, not 0: earlier batches are missing")
    rates = []
    for where, b in batches:
        rates.append(_check_rate(b["sample_rate_hz"], where))
    if len(set(rates)) > 1:
        raise InputError(f"the batches of one trip must share one sample_rate_hz, {sorted(set(rates))} were given")
    fs = rates[0]
    # -- the corner
    for where, b in batches:
        if not isinstance(b["corners"], dict) or not b["corners"]:
            raise InputError(f"{where}: corners must be an object with at least one of {', '.join(CORNERS)}")
        unknown = sorted(set(b["corners"]) - set(CORNERS))
        if unknown:
            raise InputError(f"{where}: unknown corner {unknown[0]!r}; corners are {', '.join(CORNERS)}")
    if corner is None:
        first = batches[0][1]["corners"]
        corner = next(c for c in CORNERS if c in first)
    for where, b in batches:
        if corner not in b["corners"]:
            raise InputError(f"{where}: corner {corner} is missing (has {', '.join(sorted(b['corners']))})")
    # -- per batch arrays
    parts: dict[str, list] = {k: [] for k in ("a", "d", "i", "f")}
    gps_parts: dict[str, list] = {k: [] for k in ("t", "lat", "lon", "v", "hd")}
    channel = None
    n_before = 0
    t0 = None
    for where, b in batches:
        c = b["corners"][corner]
        cw = f"{where} corners.{corner}"
        if not isinstance(c, dict):
            raise InputError(f"{cw} must be an object")
        for key in ("sprung_accel_mps2", "deflection_m"):
            if key not in c:
                raise InputError(f"{cw}: {key} is missing")
        has_i, has_f = "damper_current_a" in c, "damper_force_n" in c
        if not (has_i or has_f):
            raise InputError(f"{cw}: neither damper_current_a nor damper_force_n is present; one is needed")
        this = "force" if has_f else "current"
        if channel is not None and this != channel:
            raise InputError(f"{cw}: the trip mixes damper_current_a and damper_force_n between batches")
        channel = this
        arrays = {k: _as_1d(k, c[k], cw) for k in ("sprung_accel_mps2", "deflection_m",
                                                    "damper_force_n" if has_f else "damper_current_a")}
        n = _equal_lengths(arrays, cw)
        if n < fs:
            raise InputError(f"{cw}: under one second of samples ({n} at {fs:g} Hz)")
        parts["a"].append(arrays["sprung_accel_mps2"])
        parts["d"].append(arrays["deflection_m"])
        parts["f" if has_f else "i"].append(arrays["damper_force_n" if has_f else "damper_current_a"])
        # GPS: times relative to this batch's start; on the trip's sample clock
        g = b["gps"]
        gw = f"{where} gps"
        if not isinstance(g, dict):
            raise InputError(f"{gw} must be an object")
        for key in ("t_s", "lat", "lon", "speed_mps"):
            if key not in g:
                raise InputError(f"{gw}: {key} is missing")
        garr = {k: _as_1d(k, g[k], gw) for k in ("t_s", "lat", "lon", "speed_mps", "heading_deg") if k in g}
        m = _equal_lengths(garr, gw)
        if m < 2:
            raise InputError(f"{gw}: fewer than two GPS fixes ({m})")
        if np.any(np.diff(garr["t_s"]) <= 0.0):
            k = int(np.flatnonzero(np.diff(garr["t_s"]) <= 0.0)[0])
            raise InputError(f"{gw}: t_s must increase, t_s[{k}] = {garr['t_s'][k]!r} is followed by "
                             f"t_s[{k + 1}] = {garr['t_s'][k + 1]!r}")
        if np.any(garr["speed_mps"] < 0.0):
            raise InputError(f"{gw}: speed_mps must be >= 0")
        _check_gps_ranges(garr["lat"], garr["lon"], gw)
        offset = n_before / fs
        start = _parse_time(b.get("start_time"), where) if "start_time" in b else None
        if start is not None:
            if t0 is None:
                t0 = start
            elif abs((start - t0).total_seconds() - offset) > 1.0:
                warnings.append(f"{where}: start_time is {(start - t0).total_seconds() - offset:+.1f} s off the "
                                f"sample count; times are taken from the sample count")
        gps_parts["t"].append(garr["t_s"] + offset)
        gps_parts["lat"].append(garr["lat"])
        gps_parts["lon"].append(garr["lon"])
        gps_parts["v"].append(garr["speed_mps"])
        gps_parts["hd"].append(garr.get("heading_deg"))
        n_before += n
    tg = np.concatenate(gps_parts["t"])
    if np.any(np.diff(tg) <= 0.0):
        raise InputError("GPS times of consecutive batches overlap (t_s beyond the batch's own samples)")
    t = np.arange(n_before) / fs
    speed = np.interp(t, tg, np.concatenate(gps_parts["v"]))
    lat = np.interp(t, tg, np.concatenate(gps_parts["lat"]))
    lon = np.interp(t, tg, np.concatenate(gps_parts["lon"]))
    heading = None
    if all(h is not None for h in gps_parts["hd"]):
        hd = np.rad2deg(np.unwrap(np.deg2rad(np.concatenate(gps_parts["hd"]))))
        heading = np.mod(np.interp(t, tg, hd), 360.0)
    return DriveInput(
        source=", ".join(str(f) for f in files) if len(files) <= 3 else f"{files[0]} ... ({len(files)} files)",
        fmt="batch", sample_rate_hz=fs, sprung_accel_mps2=np.concatenate(parts["a"]),
        deflection_m=np.concatenate(parts["d"]), speed_mps=speed,
        damper_current_a=np.concatenate(parts["i"]) if parts["i"] else None,
        damper_force_n=np.concatenate(parts["f"]) if parts["f"] else None,
        lat=lat, lon=lon, heading_deg=heading, corner=corner, trip_id=next(iter(trips)),
        batches=len(batches), warnings=warnings)
