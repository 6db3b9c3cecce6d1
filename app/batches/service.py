"""Storing batches durably and idempotently, and reading them back."""

from __future__ import annotations

import gzip
import hashlib
import json
import zlib

import orjson

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.batches.models import Batch, BatchBody, BatchSegment
from app.batches.validation import ParsedBatch
from app.db import iso_utc
from app.problems import Problem


def decode_json(raw: bytes):
    """Decode a JSON body: orjson (several times faster on number arrays), else the standard library.

    orjson refuses the non-standard ``NaN``/``Infinity`` tokens; the standard decoder accepts them, so
    such a body still gets its 422 naming the non-finite field (``validation.py``).
    """
    try:
        return orjson.loads(raw)
    except orjson.JSONDecodeError:
        return json.loads(raw)


def store_batch(*, session: Session, vehicle_id: str, raw: bytes, packed: bytes | None,
                parsed: ParsedBatch) -> tuple[Batch, bool]:
    """Store a validated batch; ``(batch, created)``. Same id and body: the stored one; other body: 409.

    The body is stored as received (the client's gzip as is, a plain body gzipped at level 1) and
    hashed as received; a repeat whose bytes differ (other whitespace, other gzip) is compared
    decoded before it is called a conflict.
    """
    digest = hashlib.sha256(raw).hexdigest()
    existing = session.get(Batch, parsed.batch_id)
    if existing is not None:
        return _same_or_conflict(session, existing, vehicle_id, digest, raw), False
    row = Batch(batch_id=parsed.batch_id, vehicle_id=vehicle_id, trip_id=parsed.trip_id, seq=parsed.seq,
                body_sha256=digest,
                sample_rate_hz=parsed.sample_rate_hz, n_samples=parsed.n_samples, start_time=parsed.start_time,
                status="queued")
    session.add(row)
    session.add(BatchBody(batch_id=parsed.batch_id,
                          body_gz=packed if packed is not None else gzip.compress(raw, compresslevel=1)))
    try:
        session.commit()
    except IntegrityError:  # a concurrent post of the same batch_id won the race
        session.rollback()
        existing = session.get(Batch, parsed.batch_id)
        if existing is None:
            raise
        return _same_or_conflict(session, existing, vehicle_id, digest, raw), False
    return row, True


def _same_or_conflict(session: Session, existing: Batch, vehicle_id: str, digest: str, raw: bytes) -> Batch:
    same = existing.body_sha256 == digest or load_body(session.get(BatchBody, existing.batch_id)) == decode_json(raw)
    if existing.vehicle_id != vehicle_id or not same:
        raise Problem(409, f"batch {existing.batch_id} was already stored with a different body")
    return existing


def gunzip(data: bytes) -> bytes:
    """``gzip.decompress``, in one zlib call for the usual one-member body (zlib checks the CRC and length)."""
    d = zlib.decompressobj(wbits=16 + zlib.MAX_WBITS)
    try:
        out = d.decompress(data)
    except zlib.error:
        return gzip.decompress(data)  # its own error for a corrupt body
    if not d.eof or d.unused_data:
        return gzip.decompress(data)  # truncated, or several members
    return out


def load_body(batch) -> dict:
    """The decoded body of a batch: anything with the stored ``body_gz`` (a BatchBody, a joined row)."""
    return decode_json(gunzip(batch.body_gz))


def batch_out(*, session: Session, batch: Batch) -> dict:
    segs = session.scalars(select(BatchSegment).where(BatchSegment.batch_id == batch.batch_id)
                           .order_by(BatchSegment.id)).all()
    return {
        "batch_id": batch.batch_id, "trip_id": batch.trip_id, "seq": batch.seq, "status": batch.status,
        "error": batch.error, "received_at": iso_utc(batch.received_at), "processed_at": iso_utc(batch.processed_at),
        "segments": [{"segment_id": s.segment_id, "corner": s.corner, "iso_class": s.iso_class,
                      "gd_n0_m3": s.gd_n0_m3} for s in segs],
    }
