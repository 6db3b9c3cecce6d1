"""A trip's estimator state as stored in ``trip_states.state``: the estimator's record, packed; never a pickle.

The record (header and plain arrays) is the estimator's (:mod:`estimator.trip_state`); this module
only lays it out as bytes and reads it back. Reading parses JSON and copies numbers: no code runs,
whatever the bytes (a pickle's would). Why not ``np.savez``: the zip archive is several times slower
to write and read than this layout, and larger (``benchmarks/bench_trip_state.py``).

Layout (packing version 1)::

    b"RTS1" | uint32 LE header length | header (JSON, UTF-8) | arrays (raw, C order, in header order)

header: the estimator's header, plus ``"arrays": [[name, dtype, shape], ...]`` with dtype ``"<f8"``
or ``"<i8"`` (no other is read). A blob that is not this (a pickle left by an older version, a record
of a newer one) is refused by :func:`load_processor` with the reason: the caller starts the trip afresh.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np
import orjson

from estimator.chain import RoadChain
from estimator.trip import TripProcessor
from estimator.trip_state import TripStateError
from estimator.vehicle import QuarterCar

__all__ = ["MAGIC", "TripStateError", "dump_processor", "load_processor"]

MAGIC = b"RTS1"
_LEN = struct.Struct("<I")
#: The only array types stored and read (little-endian float64, int64).
_DTYPES = {"<f8": np.dtype("<f8"), "<i8": np.dtype("<i8")}


def dump_processor(tp: TripProcessor) -> bytes:
    """The stored form of a processor's state (see the module's docstring)."""
    header, arrays = tp.to_state()
    laid = [(name, np.ascontiguousarray(a, dtype=_DTYPES["<i8" if a.dtype.kind == "i" else "<f8"]))
            for name, a in arrays.items()]
    head = orjson.dumps(dict(header, arrays=[[name, a.dtype.str, list(a.shape)] for name, a in laid]))
    return b"".join([MAGIC, _LEN.pack(len(head)), head, *(a.tobytes() for _n, a in laid)])


def unpack(blob: bytes) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """``(header, arrays)`` of a stored state; the arrays are read-only views of ``blob``.

    Raises :class:`TripStateError` when ``blob`` is not a packed record (the reason as its message).
    """
    blob = bytes(blob)
    if blob[:4] != MAGIC:
        raise TripStateError(f"not a packed trip state (first bytes {blob[:4]!r}, expected {MAGIC!r})")
    try:
        (n_head,) = _LEN.unpack_from(blob, 4)
        header = orjson.loads(blob[8:8 + n_head])
        layout = header.pop("arrays")
        arrays, offset = {}, 8 + n_head
        for name, dtype, shape in layout:
            dt = _DTYPES[dtype]
            count = math.prod(shape)
            arrays[name] = np.frombuffer(blob, dtype=dt, count=count, offset=offset).reshape(shape)
            offset += count * dt.itemsize
    except (struct.error, orjson.JSONDecodeError, AttributeError, KeyError, TypeError, ValueError) as exc:
        raise TripStateError(f"a damaged trip state: {type(exc).__name__}: {exc}") from None
    if offset != len(blob):
        raise TripStateError(f"a damaged trip state: {len(blob)} bytes, its arrays end at {offset}")
    return header, arrays


def load_processor(blob: bytes, *, car: QuarterCar | None = None, chain: RoadChain | None = None) -> TripProcessor:
    """The processor a stored state describes (``car``, ``chain``: see :meth:`TripProcessor.from_state`).

    Raises :class:`TripStateError` (why) for bytes that are not a record this code reads.
    """
    header, arrays = unpack(blob)
    return TripProcessor.from_state(header, arrays, car=car, chain=chain)
