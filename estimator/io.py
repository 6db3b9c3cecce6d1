"""Reading a recorded drive from an ``.npz`` of arrays, and the JSON files the CLI reads (a model, a batch).

One corner of one drive comes back as a :class:`DriveInput` of per-sample arrays, checked: one
value per sample, equal lengths, a sample rate the estimator supports (:mod:`estimator.limits`, the
v1 contract's range too: ``docs/api.md``, "Uploading measurement batches"), finite values, GPS within
range. Every refusal is an :class:`InputError` whose message names the file (and the batch, the corner
or the array) and what is wrong, in one sentence: ``roadahead process`` prints it as its error line.

- :func:`read_npz_drive`: an ``.npz`` holding ``sample_rate_hz``, ``sprung_accel_mps2``,
  ``deflection_m``, ``speed_mps`` and ``damper_current_a`` or ``damper_force_n`` (optionally
  ``lat``, ``lon``, ``heading_deg``), as ``roadahead simulate`` writes it. Its arrays
  are memory-mapped (:mod:`estimator.npz_io`) and their values are checked chunk by chunk as the
  drive is walked (:meth:`DriveInput.chunks`), so the file is read once.
- :func:`read_json`, :func:`existing_file`: a JSON file, an input file, refused by name.

The batch JSON files of one trip are read by ``app.cli.batch_input`` through the service's v1
contract (``app.contract``), which this package does not import. No command line here: the CLI
(``app.cli``) maps :class:`InputError` to its own error.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from estimator.limits import SAMPLE_RATE_RANGE_HZ
from estimator.npz_io import NpzError, npz_keys, read_npz_arrays

__all__ = ["NPZ_KEYS", "SAMPLE_ARRAYS", "SAMPLE_RATE_RANGE_HZ", "DriveInput", "InputError", "existing_file",
           "read_json", "read_npz_drive"]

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
    lo_hz, hi_hz = SAMPLE_RATE_RANGE_HZ
    if not (math.isfinite(fs) and lo_hz <= fs <= hi_hz):
        raise InputError(f"{where}: sample_rate_hz must be {lo_hz:g} to {hi_hz:g} Hz, {fs:g} was given")
    return fs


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
