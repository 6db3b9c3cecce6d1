"""A validated batch as stored: its arrays as little-endian float64 columns behind a small JSON header.

Why not the received JSON: the worker would decode it again (gunzip,
``json.loads``, validation), and a plain body would be gzipped at accept
time, both large parts of their paths (``benchmarks/bench_ingest.py``,
benchmarks/README.md "Ingest: packed arrays"). Read back here with
``np.frombuffer`` (no copy, no parsing), the columns are the very float64
values the validation produced from the JSON numbers, so nothing the
estimator uses is lost; the SHA-256 of the body as received stays on the
batch row for idempotency.

Layout (version 1)::

    b"RAB1" | uint32 LE header length | header (JSON, UTF-8) | columns (float64 LE, in header order)

header: ``{"batch_id", "trip_id", "seq", "start_time", "sample_rate_hz",
"columns": [[name, length], ...]}``; names are ``gps.<key>`` and
``<corner>.<key>`` (``FL.deflection_m``, ...).
"""

from __future__ import annotations

import struct

import numpy as np
import orjson

from app.contract.constants import CORNER_KEYS, GPS_KEYS
from app.contract.validation import Corner, ParsedBatch, parse_rfc3339

MAGIC = b"RAB1"
_LEN = struct.Struct("<I")
_F8 = np.dtype("<f8")


def is_packed(blob: bytes) -> bool:
    return blob[:4] == MAGIC


def pack(parsed: ParsedBatch) -> bytes:
    """The stored form of a validated batch (see the module's docstring)."""
    columns = [(f"gps.{k}", getattr(parsed, f"gps_{k}")) for k in GPS_KEYS]
    for name, corner in parsed.corners.items():
        columns += [(f"{name}.{k}", getattr(corner, k)) for k in CORNER_KEYS if getattr(corner, k) is not None]
    header = orjson.dumps({
        "batch_id": parsed.batch_id, "trip_id": parsed.trip_id, "seq": parsed.seq,
        "start_time": parsed.start_time.isoformat(), "sample_rate_hz": parsed.sample_rate_hz,
        "columns": [[n, int(a.size)] for n, a in columns]})
    parts = [MAGIC, _LEN.pack(len(header)), header]
    parts += [np.asarray(a, dtype=_F8).tobytes() for _n, a in columns]
    return b"".join(parts)


def unpack(blob: bytes) -> ParsedBatch:
    """A :class:`ParsedBatch` whose arrays are read-only views of ``blob`` (no copy)."""
    if not is_packed(blob):
        raise ValueError("not a packed batch (no RAB1 header)")
    (n_header,) = _LEN.unpack_from(blob, 4)
    start = 8 + n_header
    head = orjson.loads(blob[8:start])
    cols: dict[str, np.ndarray] = {}
    offset = start
    for name, n in head["columns"]:
        cols[name] = np.frombuffer(blob, dtype=_F8, count=n, offset=offset)
        offset += 8 * n
    if offset != len(blob):
        raise ValueError(f"packed batch of {len(blob)} bytes, columns end at {offset}")
    corners = {}
    for name in dict.fromkeys(c.split(".", 1)[0] for c in cols if not c.startswith("gps.")):
        # pack() writes both required columns of a corner; a damaged blob lacking one still unpacks, with None
        # there (cols[...] would make that a KeyError here)
        corners[name] = Corner(name, *(cols.get(f"{name}.{k}") for k in CORNER_KEYS))  # type: ignore[arg-type]
    return ParsedBatch(head["batch_id"], head["trip_id"], head["seq"], parse_rfc3339(head["start_time"]),
                       head["sample_rate_hz"], corners, *(cols[f"gps.{k}"] for k in GPS_KEYS))
