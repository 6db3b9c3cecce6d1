"""Storing batches durably and idempotently, and reading them back."""

from __future__ import annotations

import gzip
import hashlib
import json

from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.batches.models import Batch, BatchSegment
from app.batches.validation import ParsedBatch
from app.db import iso_utc
from app.problems import Problem


def canonical_json(doc) -> bytes:
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def store_batch(*, session: Session, vehicle_id: str, doc: dict, parsed: ParsedBatch) -> tuple[Batch, bool]:
    """Store a validated batch; ``(batch, created)``. Same id and body: the stored one; other body: 409."""
    body = canonical_json(doc)
    digest = hashlib.sha256(body).hexdigest()
    existing = session.get(Batch, parsed.batch_id)
    if existing is not None:
        return _same_or_conflict(existing, vehicle_id, digest), False
    row = Batch(batch_id=parsed.batch_id, vehicle_id=vehicle_id, trip_id=parsed.trip_id, seq=parsed.seq,
                body_sha256=digest, body_gz=gzip.compress(body, compresslevel=1),
                sample_rate_hz=parsed.sample_rate_hz, n_samples=parsed.n_samples, start_time=parsed.start_time,
                status="queued")
    session.add(row)
    try:
        session.commit()
    except IntegrityError:  # a concurrent post of the same batch_id won the race
        session.rollback()
        existing = session.get(Batch, parsed.batch_id)
        if existing is None:
            raise
        return _same_or_conflict(existing, vehicle_id, digest), False
    return row, True


def _same_or_conflict(existing: Batch, vehicle_id: str, digest: str) -> Batch:
    if existing.vehicle_id != vehicle_id or existing.body_sha256 != digest:
        raise Problem(409, f"batch {existing.batch_id} was already stored with a different body")
    return existing


def load_body(batch: Batch) -> dict:
    return json.loads(gzip.decompress(batch.body_gz))


def batch_out(*, session: Session, batch: Batch) -> dict:
    segs = session.scalars(select(BatchSegment).where(BatchSegment.batch_id == batch.batch_id)
                           .order_by(BatchSegment.id)).all()
    return {
        "batch_id": batch.batch_id, "trip_id": batch.trip_id, "seq": batch.seq, "status": batch.status,
        "error": batch.error, "received_at": iso_utc(batch.received_at), "processed_at": iso_utc(batch.processed_at),
        "segments": [{"segment_id": s.segment_id, "corner": s.corner, "iso_class": s.iso_class,
                      "gd_n0_m3": s.gd_n0_m3} for s in segs],
    }
