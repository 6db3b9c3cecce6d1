"""The ``roadahead`` command line: process drives and profiles, simulate drives.

Commands
--------
``roadahead process --model MODEL.json INPUT...``
    One corner of one drive (an ``.npz`` file, or batch JSON files of the v1
    contract) through :class:`estimator.pipeline.TripProcessor`: ISO 8608
    class, Gd(n0), free waviness, IRI, octave bands and the ~100 m windows.
``roadahead profile analyze PATH``
    A measured longitudinal profile (distance, elevation): IRI (ASTM E1926)
    and ISO 8608 (w = 2 fit, free-waviness fit, octave bands).
``roadahead simulate OUT.npz``
    A simulated drive of the thesis car over an ISO 8608 road (and, with
    ``--batches-dir``, the same drive as batch JSON files).
``roadahead example-model OUT.json``
    The thesis car as a vehicle-model JSON (the body of POST /v1/vehicle-models).

Bad input (missing file, bad JSON, invalid model, missing or bad arrays,
rates out of range, too short a profile, unknown unit) exits with code 2 and
one line on stderr, never a traceback. ``--json`` keeps stdout pure JSON;
progress and warnings go to stderr.

The numeric core is imported lazily, inside the commands, so ``--help`` is fast.
"""

from __future__ import annotations

import functools
import json
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import typer

__all__ = ["app", "CliError"]

app = typer.Typer(
    name="roadahead",
    help="Road roughness (ISO 8608, IRI) from a car's suspension sensors or a measured profile.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
profile_app = typer.Typer(help="Measured longitudinal road profiles.", no_args_is_help=True,
                          pretty_exceptions_enable=False)
app.add_typer(profile_app, name="profile")

#: The v1 contract's limits (docs/api.md, "Uploading measurement batches").
SAMPLE_RATE_RANGE_HZ = (50.0, 5000.0)
CORNERS = ("FL", "FR", "RL", "RR")
OBSERVERS = ("hinf", "kalman")
AXLES = ("front", "rear")
CLASSES = tuple("ABCDEFGH")
#: Inputs longer than this get a progress bar (when stderr is a terminal). [s]
PROGRESS_MIN_S = 60.0


class CliError(Exception):
    """A user error: reported as one line on stderr, exit code 2."""


def _warn(msg: str) -> None:
    typer.echo(f"roadahead: warning: {msg}", err=True)


def _guard(func: Callable) -> Callable:
    """Turn user errors into one line on stderr and exit code 2 (1 for internal errors)."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except CliError as exc:
            typer.echo(f"roadahead: error: {_one_line(str(exc))}", err=True)
            raise typer.Exit(2) from None
        except KeyboardInterrupt:
            typer.echo("roadahead: interrupted", err=True)
            raise typer.Exit(130) from None
        except typer.Exit:
            raise
        except Exception as exc:  # a bug, not the user's fault: still no traceback unless asked
            if os.environ.get("ROADAHEAD_DEBUG"):
                raise
            typer.echo(f"roadahead: internal error: {type(exc).__name__}: {_one_line(str(exc))} "
                       "(set ROADAHEAD_DEBUG=1 for the traceback)", err=True)
            raise typer.Exit(1) from None

    return wrapper


def _one_line(text: str) -> str:
    return " ".join(text.split())


def _clean(obj: Any) -> Any:
    """JSON-safe copy: numpy types to Python, non-finite floats to None."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, np.generic):
        return _clean(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _dump_json(obj: Any) -> None:
    """``obj`` as indented JSON on stdout: numpy values as numbers, non-finite floats as null (as :func:`_clean`).

    orjson: it encodes numpy arrays and scalars itself, so the result of a long drive is not walked
    twice in Python (once by ``_clean``, once by ``json``).
    """
    import orjson

    text = orjson.dumps(obj, option=orjson.OPT_INDENT_2 | orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS)
    typer.echo(text.decode())


#: Free memory glibc's malloc keeps at the top of its heap for ``process`` (``M_TOP_PAD``). [bytes]
MALLOC_TOP_PAD_BYTES = 64 << 20
_M_TOP_PAD = -2  # <malloc.h>


def _keep_freed_heap() -> None:
    """Ask glibc's malloc to keep :data:`MALLOC_TOP_PAD_BYTES` of freed heap for reuse (``mallopt(M_TOP_PAD)``).

    Why: processing allocates and frees arrays of ~0.1-1 MB a chunk and a window batch. A fresh process's
    malloc trims its heap as they are freed and grows it again for the next ones, so their pages are
    faulted in anew each time: measured on the 2 h bench drive, 140-150k minor page faults and 1.43-1.50 s
    for the processing in a fresh process against ~3k and 1.06-1.09 s in a warm one (the library bench);
    with the pad ~18k and 1.13-1.18 s (32 MB: 1.15 s, 16 MB: 1.21 s, 8 MB: 1.38 s). The memory is the
    process's own and goes with it. Linux with glibc only (elsewhere nothing is done); never fails.
    """
    try:
        if not sys.platform.startswith("linux") or not (os.confstr("CS_GNU_LIBC_VERSION") or "").startswith("glibc"):
            return
        import ctypes

        ctypes.CDLL(None).mallopt(_M_TOP_PAD, MALLOC_TOP_PAD_BYTES)
    except (OSError, ValueError, AttributeError):  # no confstr name, no libc symbol: leave malloc as it is
        pass


_freeze_registered = False


def _freeze_at_exit() -> None:
    """At interpreter exit, move every object to gc's permanent generation before the final collections.

    Why: after processing, the interpreter's shutdown collections walk every object the imports made
    (typer's and pydantic's, numpy's); :func:`gc.freeze` at exit (an atexit handler, so it runs only
    when the process ends, never inside a test run that invokes the command) leaves them to be freed
    with the process. Registered once.
    """
    global _freeze_registered
    if not _freeze_registered:
        import atexit
        import gc

        atexit.register(gc.freeze)
        _freeze_registered = True


def _choice(name: str, value: str, choices: tuple[str, ...], *, upper: bool = False) -> str:
    v = value.upper() if upper else value.lower()
    if v not in choices:
        raise CliError(f"{name} must be one of {', '.join(choices)}, {value!r} was given")
    return v


def _existing_file(path: Path, what: str) -> Path:
    if not path.exists():
        raise CliError(f"{what} {path} does not exist")
    if path.is_dir():
        raise CliError(f"{what} {path} is a directory, a file was expected")
    return path


def _read_json(path: Path, what: str) -> Any:
    _existing_file(path, what)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise CliError(f"{what} {path} is not a UTF-8 text file") from None
    except OSError as exc:
        raise CliError(f"{what} {path} cannot be read: {exc.strerror}") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise CliError(f"{what} {path} is not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None


def _fmt_e6(x: float | None) -> str:
    return "-" if x is None else f"{x * 1e6:.1f}e-6"


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, spec)


# =========================================================================== process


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
    #: False for an .npz: its values are checked chunk by chunk as they are processed (_run_processor).
    values_checked: bool = True

    @property
    def n_samples(self) -> int:
        return int(self.sprung_accel_mps2.size)

    @property
    def duration_s(self) -> float:
        return self.n_samples / self.sample_rate_hz


def _as_1d(name: str, value: Any, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise CliError(f"{where}: {name} must be an array of numbers") from None
    if arr.ndim != 1:
        raise CliError(f"{where}: {name} must be one value per sample (1-D), shape {arr.shape} was given")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise CliError(f"{where}: {name} must be finite, {name}[{bad[0]}] = {float(arr[bad[0]])!r} "
                       f"({bad.size} non-finite values)")
    return arr


def _equal_lengths(arrays: dict[str, np.ndarray], where: str) -> int:
    sizes = {k: int(v.size) for k, v in arrays.items() if v is not None}
    lengths = list(sizes.values())
    if len(set(lengths)) > 1:
        common = max(set(lengths), key=lengths.count)
        odd = ", ".join(f"{k} has {n}" for k, n in sizes.items() if n != common)
        raise CliError(f"{where}: arrays of unequal length (one value per sample is needed): {odd}, "
                       f"the others {common}")
    return lengths[0]


def _check_rate(value: Any, where: str) -> float:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise CliError(f"{where}: sample_rate_hz must be a number, {value!r} was given") from None
    if arr.size != 1 or isinstance(value, bool):
        raise CliError(f"{where}: sample_rate_hz must be a single number")
    fs = float(arr.reshape(-1)[0])
    if not (math.isfinite(fs) and SAMPLE_RATE_RANGE_HZ[0] <= fs <= SAMPLE_RATE_RANGE_HZ[1]):
        raise CliError(f"{where}: sample_rate_hz must be 50 to 5000 Hz, {fs:g} was given")
    return fs


def _check_gps_ranges(lat, lon, where: str) -> None:
    """``lat`` within +-90 and ``lon`` within +-180 degrees (by their extremes: no temporary arrays)."""
    if lat is not None and lat.size and not (-90.0 <= lat.min() and lat.max() <= 90.0):
        raise CliError(f"{where}: lat must be -90 to 90 degrees")
    if lon is not None and lon.size and not (-180.0 <= lon.min() and lon.max() <= 180.0):
        raise CliError(f"{where}: lon must be -180 to 180 degrees")


#: The .npz keys ``process`` reads (others, e.g. the ``true_*`` arrays of ``simulate --truth``, are not touched).
NPZ_KEYS = ("sample_rate_hz", "sprung_accel_mps2", "deflection_m", "speed_mps", "damper_current_a",
            "damper_force_n", "lat", "lon", "heading_deg")


def _as_1d_samples(name: str, value: np.ndarray, where: str) -> np.ndarray:
    """:func:`_as_1d` for a (memory-mapped) .npz member: its shape checked where it lies, not copied to float.

    Real numbers stay in their dtype (``TripProcessor.feed`` converts each chunk); other dtypes go
    through :func:`_as_1d`. The values of a real array are checked chunk by chunk as they are processed
    (:func:`_check_chunk_values`), so the file is read once.
    """
    if value.dtype.kind not in "fiu":
        return _as_1d(name, value, where)
    if value.ndim != 1:
        raise CliError(f"{where}: {name} must be one value per sample (1-D), shape {value.shape} was given")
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
            raise CliError(f"{where}: {name} must be finite, {name}[{first_index + int(bad[0])}] = "
                           f"{float(chunk[bad[0]])!r}")
    if name == "lat" and chunk.size and not (-90.0 <= chunk.min() and chunk.max() <= 90.0):
        raise CliError(f"{where}: lat must be -90 to 90 degrees")
    if name == "lon" and chunk.size and not (-180.0 <= chunk.min() and chunk.max() <= 180.0):
        raise CliError(f"{where}: lon must be -180 to 180 degrees")


def _load_npz(path: Path) -> DriveInput:
    """One drive from an ``.npz``: its stored arrays memory-mapped (estimator.npz_io), not read whole."""
    from estimator.npz_io import NpzError, npz_keys, read_npz_arrays

    _existing_file(path, "input")
    where = str(path)
    try:
        raw = read_npz_arrays(path, keys=NPZ_KEYS)
    except (NpzError, OSError, EOFError) as exc:
        raise CliError(f"{where} is not a readable .npz file ({_one_line(str(exc))[:80]})") from None
    keys = set(raw)
    for key in ("sample_rate_hz", "sprung_accel_mps2", "deflection_m", "speed_mps"):
        if key not in keys:
            present = ", ".join(sorted(npz_keys(path))) or "none"
            raise CliError(f"{where}: the key {key!r} is missing (has: {present})")
    if "damper_current_a" not in keys and "damper_force_n" not in keys:
        raise CliError(f"{where}: neither damper_current_a nor damper_force_n is present; one is needed")
    fs = _check_rate(raw["sample_rate_hz"], where)
    arrays = {k: _as_1d_samples(k, v, where) for k, v in raw.items() if k != "sample_rate_hz"}
    if "damper_current_a" in arrays and "damper_force_n" in arrays:
        arrays.pop("damper_current_a")
        warnings = ["both damper_current_a and damper_force_n are present; using the measured damper_force_n"]
    else:
        warnings = []
    if ("lat" in arrays) != ("lon" in arrays):
        raise CliError(f"{where}: lat and lon must come together")
    _equal_lengths(arrays, where)
    return DriveInput(source=where, fmt="npz", sample_rate_hz=fs, values_checked=False,
                      sprung_accel_mps2=arrays["sprung_accel_mps2"], deflection_m=arrays["deflection_m"],
                      speed_mps=arrays["speed_mps"], damper_current_a=arrays.get("damper_current_a"),
                      damper_force_n=arrays.get("damper_force_n"), lat=arrays.get("lat"),
                      lon=arrays.get("lon"), heading_deg=arrays.get("heading_deg"), warnings=warnings)


def _parse_time(value: Any, where: str) -> datetime:
    if not isinstance(value, str):
        raise CliError(f"{where}: start_time must be an RFC 3339 string, {value!r} was given")
    try:
        t = datetime.fromisoformat(value.replace("Z", "+00:00").replace("z", "+00:00"))
    except ValueError:
        raise CliError(f"{where}: start_time must be an RFC 3339 time, {value!r} was given") from None
    if t.tzinfo is None:
        raise CliError(f"{where}: start_time must carry a time zone (e.g. Z), {value!r} was given")
    return t


def _batch_files(paths: list[Path]) -> list[Path]:
    files: list[Path] = []
    for p in paths:
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix.lower() == ".json" and q.is_file())
            if not found:
                raise CliError(f"input directory {p} holds no .json batch files")
            files.extend(found)
        else:
            files.append(_existing_file(p, "input"))
    return files


def _load_batches(paths: list[Path], corner: str | None) -> DriveInput:
    files = _batch_files(paths)
    batches: list[tuple[str, dict]] = []
    for f in files:
        data = _read_json(f, "input")
        items = data if isinstance(data, list) else [data]
        if not items:
            raise CliError(f"{f}: the list of batches is empty")
        for i, b in enumerate(items):
            where = f"{f} batch {i}" if isinstance(data, list) else str(f)
            if not isinstance(b, dict):
                raise CliError(f"{where}: a batch must be a JSON object")
            batches.append((where, b))
    # -- the trip: one trip_id, seq 0, 1, 2 ... without gaps, one sample rate
    for where, b in batches:
        for key in ("sample_rate_hz", "corners", "gps"):
            if key not in b:
                raise CliError(f"{where}: {key} is missing")
        seq = b.get("seq", 0 if len(batches) == 1 else None)
        if isinstance(seq, bool) or not isinstance(seq, int) or seq < 0:
            raise CliError(f"{where}: seq must be a whole number >= 0, {b.get('seq')!r} was given")
    trips = {b.get("trip_id") for _, b in batches}
    if len(trips) > 1:
        raise CliError(f"the batches belong to more than one trip: {sorted(map(str, trips))}; "
                       "process one trip at a time")
    batches.sort(key=lambda wb: wb[1].get("seq", 0))
    seqs = [b.get("seq", 0) for _, b in batches]
    dup = sorted({s for s in seqs if seqs.count(s) > 1})
    if dup:
        raise CliError(f"seq {dup[0]} appears more than once in the batches")
    missing = sorted(set(range(seqs[0], seqs[-1] + 1)) - set(seqs))
    if missing:
        raise CliError(f"the trip has a gap: seq {missing[0]} is missing (seqs {seqs[0]}-{seqs[-1]} given)")
    warnings = []
    if seqs[0] != 0:
        warnings.append(f"the trip starts at seq {seqs[0]}, not 0: earlier batches are missing")
    rates = []
    for where, b in batches:
        rates.append(_check_rate(b["sample_rate_hz"], where))
    if len(set(rates)) > 1:
        raise CliError(f"the batches of one trip must share one sample_rate_hz, {sorted(set(rates))} were given")
    fs = rates[0]
    # -- the corner
    for where, b in batches:
        if not isinstance(b["corners"], dict) or not b["corners"]:
            raise CliError(f"{where}: corners must be an object with at least one of {', '.join(CORNERS)}")
        unknown = sorted(set(b["corners"]) - set(CORNERS))
        if unknown:
            raise CliError(f"{where}: unknown corner {unknown[0]!r}; corners are {', '.join(CORNERS)}")
    if corner is None:
        first = batches[0][1]["corners"]
        corner = next(c for c in CORNERS if c in first)
    for where, b in batches:
        if corner not in b["corners"]:
            raise CliError(f"{where}: corner {corner} is missing (has {', '.join(sorted(b['corners']))})")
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
            raise CliError(f"{cw} must be an object")
        for key in ("sprung_accel_mps2", "deflection_m"):
            if key not in c:
                raise CliError(f"{cw}: {key} is missing")
        has_i, has_f = "damper_current_a" in c, "damper_force_n" in c
        if not (has_i or has_f):
            raise CliError(f"{cw}: neither damper_current_a nor damper_force_n is present; one is needed")
        this = "force" if has_f else "current"
        if channel is not None and this != channel:
            raise CliError(f"{cw}: the trip mixes damper_current_a and damper_force_n between batches")
        channel = this
        arrays = {k: _as_1d(k, c[k], cw) for k in ("sprung_accel_mps2", "deflection_m",
                                                    "damper_force_n" if has_f else "damper_current_a")}
        n = _equal_lengths(arrays, cw)
        if n < fs:
            raise CliError(f"{cw}: under one second of samples ({n} at {fs:g} Hz)")
        parts["a"].append(arrays["sprung_accel_mps2"])
        parts["d"].append(arrays["deflection_m"])
        parts["f" if has_f else "i"].append(arrays["damper_force_n" if has_f else "damper_current_a"])
        # GPS: times relative to this batch's start; on the trip's sample clock
        g = b["gps"]
        gw = f"{where} gps"
        if not isinstance(g, dict):
            raise CliError(f"{gw} must be an object")
        for key in ("t_s", "lat", "lon", "speed_mps"):
            if key not in g:
                raise CliError(f"{gw}: {key} is missing")
        garr = {k: _as_1d(k, g[k], gw) for k in ("t_s", "lat", "lon", "speed_mps", "heading_deg") if k in g}
        m = _equal_lengths(garr, gw)
        if m < 2:
            raise CliError(f"{gw}: fewer than two GPS fixes ({m})")
        if np.any(np.diff(garr["t_s"]) <= 0.0):
            k = int(np.flatnonzero(np.diff(garr["t_s"]) <= 0.0)[0])
            raise CliError(f"{gw}: t_s must increase, t_s[{k}] = {garr['t_s'][k]!r} is followed by "
                           f"t_s[{k + 1}] = {garr['t_s'][k + 1]!r}")
        if np.any(garr["speed_mps"] < 0.0):
            raise CliError(f"{gw}: speed_mps must be >= 0")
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
        raise CliError("GPS times of consecutive batches overlap (t_s beyond the batch's own samples)")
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


def _load_model(path: Path):
    from estimator.vehicle import VehicleModel, VehicleModelError

    data = _read_json(path, "model")
    try:
        return VehicleModel.from_dict(data)
    except VehicleModelError as exc:
        raise CliError(f"invalid vehicle model {path}: {exc}") from None


def _show_progress(mode: bool | None, duration_s: float) -> bool:
    if mode is not None:
        return mode
    try:
        tty = sys.stderr.isatty()
    except (AttributeError, ValueError):
        tty = False
    return tty and duration_s > PROGRESS_MIN_S


def _chain(car, sample_rate_hz: float, observer: str, design_cache: bool):
    """The chain, its design and its sections read from the on-disk cache if there (no synthesis, no
    python-control, scipy.linalg or slycot import: ``estimator.design_cache.cached_chain``).

    Returns ``(chain, design source, seconds)``: the source is ``"cache"``, ``"synthesis"`` (now cached) or
    ``"synthesis, not cached"`` (``--no-design-cache``).
    """
    from estimator.chain import chain_for

    t0 = time.perf_counter()
    if not design_cache:
        return chain_for(car, sample_rate_hz, kind=observer), "synthesis, not cached", time.perf_counter() - t0
    from estimator.design_cache import cached_chain

    chain, hit, _ = cached_chain(car, sample_rate_hz, observer, warn=_warn)
    return chain, "cache" if hit else "synthesis", time.perf_counter() - t0


def _run_processor(drive: DriveInput, car, *, observer: str, chunk_s: float, progress: bool,
                   design_cache: bool = True):
    from estimator.pipeline import TripProcessor

    chain, source, design_s = _chain(car, drive.sample_rate_hz, observer, design_cache)
    tp = TripProcessor(car, drive.sample_rate_hz, observer=observer, chain=chain,
                       force_measured=drive.damper_force_n is not None)
    tp.seconds["observer_design"] = design_s  # the processor was given the chain: count its making here
    n = drive.n_samples
    step = max(1, int(round(chunk_s * drive.sample_rate_hz)))

    names = ("sprung_accel_mps2", "deflection_m", "speed_mps", "damper_current_a", "damper_force_n", "lat", "lon",
             "heading_deg")

    def feed(sl):
        chunks = {}
        for name in names:
            x = getattr(drive, name)
            if x is not None:
                chunks[name] = np.asarray(x[sl])  # a plain view of the chunk (the input may be a memmap): no copy
                if not drive.values_checked:
                    _check_chunk_values(name, chunks[name], sl.start, drive.source)
        tp.feed(**chunks)

    if progress:
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        console = Console(stderr=True)
        with Progress(TextColumn("processing"), BarColumn(),
                      TextColumn("{task.completed:.0f}/{task.total:.0f} s of drive"),
                      TimeRemainingColumn(), console=console, transient=True) as bar:
            task = bar.add_task("process", total=drive.duration_s)
            for i in range(0, n, step):
                sl = slice(i, min(i + step, n))
                feed(sl)
                bar.update(task, completed=sl.stop / drive.sample_rate_hz)
    else:
        for i in range(0, n, step):
            feed(slice(i, min(i + step, n)))
    return tp.finish(), source


def _summary(result: dict, info: dict) -> str:
    iso = result["iso8608"]
    lines = []
    src = info["source"]
    corner = f"corner {info['corner']}, " if info.get("corner") else ""
    lines.append(f"{src}  ({info['format']}, {corner}{info['axle']} axle, observer {info['observer']})")
    lines.append(f"  {info['duration_s']:.1f} s at {info['sample_rate_hz']:g} Hz, {result['samples']} samples, "
                 f"{len(result['windows'])} windows of 100 m")
    if iso["iso_class"] is None:
        lines.append("ISO 8608            no estimate (no complete 100 m window above 3 m/s)")
    else:
        lines.append(f"ISO 8608 class      {iso['iso_class']}   Gd(n0) = {_fmt_e6(iso['gd_n0_m3'])} m^3 (w = 2)")
        if iso["waviness"] is not None:
            lines.append(f"free-waviness fit   w = {iso['waviness']:.2f}, Gd(n0) = {_fmt_e6(iso['gd_n0_free_m3'])} "
                         f"m^3, class {iso['iso_class_free']}")
        lines.append(f"IRI                 {_fmt(result['iri_m_per_km'])} m/km")
        lines.append(f"band                {_fmt(iso['n_min_cycles_per_m'], '.3f')} - "
                     f"{_fmt(iso['n_max_cycles_per_m'], '.3f')} cycles/m")
        oct_ = [f"{b['n_c_cycles_per_m']:g}:{b['iso_class']}{'' if b['complete'] else '*'}"
                for b in result["octave_bands"] if b["iso_class"]]
        if oct_:
            lines.append(f"octave bands        {'  '.join(oct_)}   (* partly covered)")
    wins = result["windows"]
    if wins:
        counts: dict[str, int] = {}
        for w in wins:
            counts[w["iso_class"] or "-"] = counts.get(w["iso_class"] or "-", 0) + 1
        lines.append("windows by class    " + "  ".join(f"{k}: {v}" for k, v in sorted(counts.items())))
        shown = wins if len(wins) <= 25 else wins[:20]
        lines.append("   #   start-end m     class  Gd(n0) 1e-6 m^3   w     IRI m/km  speed m/s")
        for w in shown:
            g = "-" if w["gd_n0_m3"] is None else f"{w['gd_n0_m3'] * 1e6:.1f}"
            lines.append(f"  {w['index']:>3}  {w['start_m']:>6.0f}-{w['end_m']:<7.0f}  {w['iso_class'] or '-':^5}  "
                         f"{g:>15}  {_fmt(w['waviness']):>5}  {_fmt(w['iri_m_per_km']):>8}  "
                         f"{_fmt(w['mean_speed_mps'], '.1f'):>8}")
        if len(shown) < len(wins):
            lines.append(f"  ... {len(wins) - len(shown)} more (use --json for all)")
    s = result["seconds"]
    lines.append("timings             " + ", ".join(f"{k.replace('_', ' ')} {v:.2f} s" for k, v in s.items()))
    return "\n".join(lines)


@app.command()
@_guard
def process(
    inputs: list[Path] = typer.Argument(..., metavar="INPUT...",
                                         help="An .npz drive, or batch JSON file(s) of one trip "
                                              "(or a directory of them)."),
    model: Path = typer.Option(..., "--model", "-m", help="Vehicle model JSON (the body of POST /v1/vehicle-models)."),
    axle: str | None = typer.Option(None, help="front or rear (default: from the corner, F* front, R* rear; "
                                                   "front for .npz)."),
    corner: str | None = typer.Option(None, help="Batch input: FL, FR, RL or RR (default: the first present)."),
    observer: str = typer.Option("hinf", help="hinf or kalman."),
    chunk_s: float = typer.Option(60.0, "--chunk-s", help="Feed the processor in chunks of this many seconds "
                                                         "(results do not depend on it)."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON on stdout."),
    progress: bool | None = typer.Option(None, "--progress/--no-progress",
                                            help="Progress bar on stderr (default: when stderr is a terminal "
                                                 "and the drive is longer than 60 s)."),
    design_cache: bool = typer.Option(True, "--design-cache/--no-design-cache",
                                      help="Keep observer designs in $ROADAHEAD_CACHE_DIR, else "
                                           "$XDG_CACHE_HOME/roadahead, else ~/.cache/roadahead: only the "
                                           "first run for a car synthesises."),
) -> None:
    """Process one corner of a drive: ISO 8608 class, Gd(n0), waviness, IRI, windows."""
    observer = _choice("--observer", observer, OBSERVERS)
    axle = None if axle is None else _choice("--axle", axle, AXLES)
    corner = None if corner is None else _choice("--corner", corner, CORNERS, upper=True)
    if not (math.isfinite(chunk_s) and chunk_s > 0):
        raise CliError(f"--chunk-s must be positive, {chunk_s!r} was given")
    _keep_freed_heap()
    npz = [p for p in inputs if p.suffix.lower() == ".npz"]
    vehicle = _load_model(model)
    if npz:
        if len(inputs) > 1:
            raise CliError("give one .npz file, or batch JSON files, not both or several .npz")
        if corner is not None:
            _warn("--corner applies to batch input only; ignored for .npz")
        drive = _load_npz(npz[0])
    else:
        drive = _load_batches(inputs, corner)
    if drive.n_samples < drive.sample_rate_hz:
        raise CliError(f"{drive.source}: under one second of samples ({drive.n_samples} at "
                       f"{drive.sample_rate_hz:g} Hz)")
    if axle is None:
        axle = "rear" if (drive.corner or "F").startswith("R") else "front"
    for w in drive.warnings:
        _warn(w)
    t0 = time.perf_counter()
    result, design_source = _run_processor(drive, vehicle.axle(axle), observer=observer, chunk_s=chunk_s,
                                           progress=_show_progress(progress, drive.duration_s),
                                           design_cache=design_cache)
    out = result.to_dict()
    if not as_json:  # _dump_json writes numpy values and non-finite floats itself, as _clean would
        out = _clean(out)
    out["seconds"]["wall"] = time.perf_counter() - t0
    info = {"source": drive.source, "format": drive.fmt, "model": vehicle.name, "axle": axle,
            "corner": drive.corner, "trip_id": drive.trip_id, "batches": drive.batches or None,
            "observer": observer, "observer_design": design_source, "sample_rate_hz": drive.sample_rate_hz,
            "duration_s": drive.duration_s,
            "damper_channel": "force" if drive.damper_force_n is not None else "current"}
    out["input"] = info
    if not result.windows:
        msg = (f"no complete 100 m window above 3 m/s in {drive.duration_s:.1f} s of drive: "
               "no ISO 8608 class or IRI")
        _warn(msg)
        out["warnings"] = drive.warnings + [msg]
    else:
        out["warnings"] = drive.warnings
    if as_json:
        _dump_json(out)
    else:
        typer.echo(_summary(out, info))
    _freeze_at_exit()


# =========================================================================== profile analyze


def _auto_segment_m(length_m: float) -> float:
    """Welch segment for a profile: long enough to resolve ISO 8608's lowest band edge, at most half the profile.

    The lowest trusted bin is ``MIN_RESOLVED_BIN / segment`` (estimator.spectrum), so a segment of
    ``3 / 0.011 = 273 m`` reaches 0.011 cycles/m; half the profile leaves three 50 %-overlapping segments.
    """
    from estimator import spectrum
    from estimator.iso8608 import ISO8608_BAND_CYCLES_PER_M

    return min(spectrum.MIN_RESOLVED_BIN / ISO8608_BAND_CYCLES_PER_M[0], length_m / 2.0)


def _analyze_profile(path: Path, elevation_unit: str, segment_m: float | None,
                     spacing_m: float | None) -> dict:
    from estimator import iri as iri_mod
    from estimator import iso8608, spectrum
    from estimator.profile_io import ELEVATION_UNITS_M, ProfileError, load_profile, resample_uniform

    if elevation_unit not in ELEVATION_UNITS_M:
        raise CliError(f"--elevation-unit must be one of {', '.join(sorted(ELEVATION_UNITS_M))}, "
                       f"{elevation_unit!r} was given")
    if segment_m is not None and not (math.isfinite(segment_m) and segment_m > 0):
        raise CliError(f"--segment-m must be positive, {segment_m!r} was given")
    _existing_file(path, "profile")
    try:
        x, y = load_profile(path, elevation_unit)
        xu, yu = resample_uniform(x, y, spacing_m)
    except ProfileError as exc:
        raise CliError(str(exc)) from None
    except UnicodeDecodeError:
        raise CliError(f"profile {path} is not a text file") from None
    except OSError as exc:
        raise CliError(f"profile {path} cannot be read: {exc.strerror}") from None
    dx = float(xu[1] - xu[0])
    length = float(xu[-1] - xu[0])
    need = iri_mod.GOLDEN_CAR.initial_slope_length_m
    too_short = (f"profile {path} too short: {length:g} m ({x.size} points); the IRI needs at least "
                 f"{need:g} m (the Golden Car's initial slope)")
    if length < need:
        raise CliError(too_short)
    try:
        iri = iri_mod.iri_m_per_km(yu, dx)
    except ProfileError as exc:
        raise CliError(f"{too_short}: {exc}" if length < need + 2 * dx else f"profile {path}: {exc}") from None
    if segment_m is None:
        segment_m = _auto_segment_m(length)
    warnings: list[str] = []
    iso: dict[str, Any] = {"iso_class": None, "gd_n0_m3": None, "waviness": None, "gd_n0_free_m3": None,
                           "iso_class_free": None, "n_min_cycles_per_m": None, "n_max_cycles_per_m": None,
                           "segment_length_m": None, "n_segments": None, "n_bins": None}
    bands: list[dict] = []
    if segment_m > length:
        warnings.append(f"the profile ({length:g} m) is shorter than one Welch segment (--segment-m {segment_m:g}): "
                        "no ISO 8608 fit; pass a smaller --segment-m")
    else:
        try:
            psd = spectrum.welch_displacement_psd(yu, dx, segment_length_m=segment_m)
        except spectrum.SpectrumError as exc:
            raise CliError(f"--segment-m {segment_m:g}: {exc}") from None
        lo = max(iso8608.ISO8608_BAND_CYCLES_PER_M[0], psd.n_min_resolved_cycles_per_m)
        hi = min(iso8608.ISO8608_BAND_CYCLES_PER_M[1], 0.5 / dx)
        n, gd, dof = psd.n_cycles_per_m, psd.gd_m3, psd.dof
        sel = (n >= lo) & (n <= hi)
        iso.update(segment_length_m=psd.segment_length_m, n_segments=psd.n_segments)
        if np.count_nonzero(sel) < 3:
            warnings.append(f"fewer than 3 PSD bins in {lo:.3g}-{hi:.3g} cycles/m: no ISO 8608 fit")
        else:
            fit = iso8608.fit_gd_n0(n, gd, dof=dof, band=(lo, hi))
            iso.update(iso_class=fit.iso_class, gd_n0_m3=fit.gd_n0_m3, n_min_cycles_per_m=fit.n_min_cycles_per_m,
                       n_max_cycles_per_m=fit.n_max_cycles_per_m, n_bins=fit.n_bins)
            try:
                free = iso8608.fit_free_waviness(n, gd, dof=dof, band=(lo, hi))
                iso.update(waviness=free.waviness, gd_n0_free_m3=free.gd_n0_m3, iso_class_free=free.iso_class)
            except iso8608.Iso8608Error as exc:
                warnings.append(f"no free-waviness fit: {exc}")
            bands = [{"n_c_cycles_per_m": b.n_c_cycles_per_m,
                      "gd_m3": float(b.gd_m3) if np.isfinite(b.gd_m3) else None,
                      "iso_class": b.iso_class, "complete": b.complete, "n_bins": b.n_bins}
                     for b in iso8608.octave_bands(n, gd, band=(lo, hi))]
    return {"path": str(path), "points": int(x.size), "length_m": length, "spacing_m": dx,
            "elevation_unit": elevation_unit, "iri_m_per_km": iri, "iso8608": iso, "octave_bands": bands,
            "warnings": warnings}


def _profile_summary(r: dict) -> str:
    iso = r["iso8608"]
    lines = [f"{r['path']}: {r['points']} points, {r['length_m']:.2f} m, resampled every {r['spacing_m']:.3g} m",
             f"IRI (ASTM E1926)    {r['iri_m_per_km']:.3f} m/km"]
    if iso["iso_class"] is None:
        lines.append("ISO 8608            no estimate")
    else:
        lines.append(f"ISO 8608, w = 2     class {iso['iso_class']}, Gd(n0) = {_fmt_e6(iso['gd_n0_m3'])} m^3")
        if iso["waviness"] is not None:
            lines.append(f"ISO 8608, free w    class {iso['iso_class_free']}, Gd(n0) = "
                         f"{_fmt_e6(iso['gd_n0_free_m3'])} m^3, w = {iso['waviness']:.2f}")
        lines.append(f"fit band            {iso['n_min_cycles_per_m']:.3f}-{iso['n_max_cycles_per_m']:.3f} cycles/m "
                     f"({iso['n_bins']} bins; Welch, {iso['n_segments']} segments of {iso['segment_length_m']:g} m)")
        lines.append("octave bands        n_c cycles/m   Gd m^3      class")
        for b in r["octave_bands"]:
            if b["iso_class"] is None:
                continue
            lines.append(f"                    {b['n_c_cycles_per_m']:<12g}   {b['gd_m3']:.3e}   {b['iso_class']}"
                         f"{'' if b['complete'] else '  (partly covered)'}")
    return "\n".join(lines)


@profile_app.command("analyze")
@_guard
def profile_analyze(
    path: Path = typer.Argument(..., help="Two columns: distance [m] and elevation (comma or whitespace)."),
    elevation_unit: str = typer.Option("m", "--elevation-unit", help="Unit of the elevation column: m or mm."),
    segment_m: float | None = typer.Option(
        None, "--segment-m",
        help="Welch segment length [m]; the fit starts at 3 / segment cycles/m. "
             "Default: min(273 m, half the profile), which reaches ISO 8608's 0.011 cycles/m."),
    spacing_m: float | None = typer.Option(None, "--spacing-m",
                                              help="Resample spacing [m] (default: the file's median spacing)."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON on stdout."),
) -> None:
    """IRI and ISO 8608 (w = 2 and free-waviness fits, octave bands) of a measured profile."""
    r = _analyze_profile(path, elevation_unit, segment_m, spacing_m)
    for w in r["warnings"]:
        _warn(w)
    if as_json:
        _dump_json(r)
    else:
        typer.echo(_profile_summary(r))


# =========================================================================== simulate, example-model


def _thesis_model():
    from estimator.vehicle import THESIS_QUARTER_CAR, VehicleModel

    return VehicleModel(name="thesis-quarter-car", front=THESIS_QUARTER_CAR, rear=THESIS_QUARTER_CAR)


def _start_time(text: str | None) -> str:
    """``--start-time`` as the batches' RFC 3339 UTC string (now, to the millisecond, when not given)."""
    from datetime import UTC, datetime

    if text is None:
        t = datetime.now(UTC)
    else:
        try:
            t = datetime.fromisoformat(text.replace("Z", "+00:00"))
        except ValueError:
            raise CliError(f"--start-time must be an RFC 3339 time, {text!r} was given") from None
        if t.tzinfo is None:
            raise CliError(f"--start-time needs a time zone (e.g. Z), {text!r} was given")
        t = t.astimezone(UTC)
    return t.isoformat(timespec="milliseconds").replace("+00:00", "Z")


@app.command()
@_guard
def simulate(
    out: Path = typer.Argument(..., metavar="OUT.npz", help="Where to write the drive (numpy .npz)."),
    road_class: str = typer.Option("C", "--class", help="ISO 8608 road class A-H (its geometric-mean Gd(n0))."),
    speed_mps: float = typer.Option(20.0, "--speed-mps", help="Constant speed [m/s]."),
    sample_rate_hz: float = typer.Option(500.0, "--sample-rate-hz", help="Sensor sample rate, 50-5000 [Hz]."),
    length_m: float = typer.Option(2000.0, "--length-m", help="Road length; the car drives to its end [m]."),
    seed: int = typer.Option(0, "--seed", help="Random seed (road and sensor noise)."),
    batches_dir: Path | None = typer.Option(None, "--batches-dir",
                                               help="Also write the drive as v1 batch JSON files here."),
    chunk_s: float = typer.Option(10.0, "--chunk-s", help="Batch length [s]."),
    corner: str = typer.Option("FL", "--corner", help="Corner named in the batches."),
    trip_id: str | None = typer.Option(None, "--trip-id", help="trip_id of the batches (default sim-CLASS-SEED)."),
    damper_channel: str = typer.Option("current", "--damper-channel",
                                       help="Batches carry damper_current_a (current) or damper_force_n (force)."),
    truth: bool = typer.Option(False, "--truth", help="Also store time_s and the true_* arrays in the .npz."),
    start_time: str | None = typer.Option(
        None, "--start-time", help="RFC 3339 time of the batches' first sample (default: now, as the service "
                                   "refuses batches far in the past or future)."),
) -> None:
    """Simulate the thesis car (THESIS_QUARTER_CAR) over an ISO 8608 road."""
    road_class = _choice("--class", road_class, CLASSES, upper=True)
    corner = _choice("--corner", corner, CORNERS, upper=True)
    damper_channel = _choice("--damper-channel", damper_channel, ("current", "force"))
    t0 = _start_time(start_time)
    if not (SAMPLE_RATE_RANGE_HZ[0] <= sample_rate_hz <= SAMPLE_RATE_RANGE_HZ[1]):
        raise CliError(f"--sample-rate-hz must be 50 to 5000, {sample_rate_hz!r} was given")
    if not (math.isfinite(speed_mps) and 0.0 < speed_mps <= 70.0):
        raise CliError(f"--speed-mps must be above 0 and at most 70, {speed_mps!r} was given")
    if not (math.isfinite(length_m) and length_m > 0.0):
        raise CliError(f"--length-m must be positive, {length_m!r} was given")
    if length_m / speed_mps < 2.0:
        raise CliError(f"--length-m {length_m:g} at {speed_mps:g} m/s is under 2 s of drive")
    if length_m > 200_000:
        raise CliError(f"--length-m must be at most 200 km, {length_m!r} was given")
    if seed < 0:
        raise CliError(f"--seed must be >= 0, {seed} was given")
    if not (math.isfinite(chunk_s) and chunk_s > 0):
        raise CliError(f"--chunk-s must be positive, {chunk_s!r} was given")
    if out.is_dir():
        raise CliError(f"OUT {out} is a directory, a file name was expected")
    if not out.parent.exists():
        raise CliError(f"the directory of {out} does not exist")
    from estimator.simulate import iso8608_road, simulate_drive
    from estimator.vehicle import THESIS_QUARTER_CAR

    road_seed, drive_seed = np.random.SeedSequence(seed).spawn(2)
    road = iso8608_road(road_class, length_m=length_m, rng=np.random.default_rng(road_seed))
    drive = simulate_drive(THESIS_QUARTER_CAR, road, speed_mps=speed_mps, sample_rate_hz=sample_rate_hz,
                           rng=np.random.default_rng(drive_seed))
    with open(out, "wb") as f:  # a file object: numpy then does not append ".npz" to the name
        drive.to_npz(f, include_truth=truth)
    msg = (f"wrote {out}: {drive.duration_s:.1f} s, {drive.n_samples} samples at {sample_rate_hz:g} Hz, "
           f"class {road_class} road (Gd(n0) = {road.gd_n0_m3 * 1e6:g}e-6 m^3), {length_m:g} m at {speed_mps:g} m/s")
    typer.echo(msg)
    if batches_dir is not None:
        trip = trip_id or f"sim-{road_class}-{seed}"
        try:
            batches = drive.to_batches(chunk_s, trip, corner=corner, damper_channel=damper_channel, start_time=t0)
        except ValueError as exc:
            raise CliError(str(exc)) from None
        if batches_dir.exists() and not batches_dir.is_dir():
            raise CliError(f"--batches-dir {batches_dir} is a file, a directory was expected")
        batches_dir.mkdir(parents=True, exist_ok=True)
        for b in batches:
            (batches_dir / f"{trip}-{b['seq']:04d}.json").write_text(json.dumps(b), encoding="utf-8")
        typer.echo(f"wrote {len(batches)} batches of {chunk_s:g} s (trip {trip}, corner {corner}) to {batches_dir}")


@app.command("example-model")
@_guard
def example_model(
    out: Path = typer.Argument(..., metavar="OUT.json", help="Where to write the model JSON ('-' for stdout)."),
) -> None:
    """Write the thesis car as a vehicle-model JSON (the body of POST /v1/vehicle-models)."""
    text = json.dumps(_thesis_model().to_dict(), indent=2)
    if str(out) == "-":
        typer.echo(text)
        return
    if out.is_dir():
        raise CliError(f"OUT {out} is a directory, a file name was expected")
    if not out.parent.exists():
        raise CliError(f"the directory of {out} does not exist")
    out.write_text(text + "\n", encoding="utf-8")
    typer.echo(f"wrote {out}: vehicle model thesis-quarter-car (front = rear = THESIS_QUARTER_CAR)")


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import PackageNotFoundError, version

        try:
            typer.echo(f"roadahead {version('roadahead')}")
        except PackageNotFoundError:
            typer.echo("roadahead (not installed)")
        raise typer.Exit()


@app.callback()
def main(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Show the version."),
) -> None:
    """Road roughness (ISO 8608, IRI) from a car's suspension sensors or a measured profile."""


# The service's commands (serve, worker, db, admin, reprocess, demo) register themselves on ``app``.
from app import cli_service  # noqa: E402,F401  (after ``app`` and the helpers exist)
