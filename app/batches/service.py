"""Storing batches durably and idempotently, and reading them back."""

from __future__ import annotations

import base64
import gzip
import hashlib
import json
import zlib
from collections.abc import Sequence
from datetime import datetime
from typing import TYPE_CHECKING, Any

import orjson
from sqlalchemy import and_, func, insert, or_, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.batches import arrays
from app.batches.models import Batch, BatchBody, BatchSegment
from app.contract.validation import ParsedBatch, parse_rfc3339, validate_batch
from app.db import iso_utc, utcnow
from app.errors import Conflict, Invalid, NotFound
from app.inputs import unstorable_text
from app.segments.models import SegmentAtom

if TYPE_CHECKING:
    from app.segments.service import BatchContribution


def decode_json(raw: bytes) -> Any:
    """Decode a JSON body: orjson (several times faster on number arrays), else the standard library.

    orjson refuses the non-standard ``NaN``/``Infinity`` tokens; the standard decoder accepts them, so
    such a body still gets its 422 naming the non-finite field (``app.contract.validation``).
    """
    try:
        return orjson.loads(raw)
    except orjson.JSONDecodeError:
        return json.loads(raw)


_BATCH_INSERT = insert(Batch.__table__)
_BODY_INSERT = insert(BatchBody.__table__)


def store_batch(*, session: Session, vehicle_id: str, raw: bytes, parsed: ParsedBatch) -> tuple[Batch, bool]:
    """Store a validated batch; ``(batch, created)``. Same id and body: the stored one; other body: Conflict.

    Stored: the validated arrays, packed (``app.batches.arrays``: no recompression, no decoding
    again in the worker), and the SHA-256 of the body as received (``raw``, inflated). A repeat
    whose bytes differ (other whitespace, other number spelling) is compared by its packed arrays
    before it is called a conflict. Two Core inserts and a commit (no lookup first, no unit of work: cheaper
    than the ORM's, benchmarks/README.md); a repeat is told by the primary key. A new batch
    comes back as a transient ``Batch`` (not in the session).
    """
    digest = hashlib.sha256(raw).hexdigest()
    row = dict(batch_id=parsed.batch_id, vehicle_id=vehicle_id, trip_id=parsed.trip_id, seq=parsed.seq,
               body_sha256=digest, sample_rate_hz=parsed.sample_rate_hz, n_samples=parsed.n_samples,
               start_time=parsed.start_time, status="queued", received_at=utcnow(), attempts=0)
    try:
        session.execute(_BATCH_INSERT, row)
        session.execute(_BODY_INSERT, {"batch_id": parsed.batch_id, "body": arrays.pack(parsed)})
        session.commit()
    except IntegrityError:  # the batch_id is stored already (a repeat, or a concurrent post that won the race)
        session.rollback()
        existing = session.get(Batch, parsed.batch_id)
        if existing is None:
            raise
        return _same_or_conflict(session, existing, vehicle_id, digest, parsed), False
    return Batch(**row), True


def _same_or_conflict(session: Session, existing: Batch, vehicle_id: str, digest: str,
                      parsed: ParsedBatch) -> Batch:
    """The stored batch if ``parsed`` is the same batch (same bytes, or the same values); else Conflict.

    Another vehicle's batch id is NotFound, as reading that batch is (the v1 contract: a vehicle never
    learns of another's batches), and before anything of the stored batch is compared.
    """
    if existing.vehicle_id != vehicle_id:
        raise NotFound(f"batch {existing.batch_id} not found")
    same = existing.body_sha256 == digest
    if not same:  # other bytes: the same values? (a stored body of either form, read back and packed)
        stored = session.get(BatchBody, existing.batch_id)
        assert stored is not None  # a batch row has its body row (one transaction writes both)
        same = arrays.pack(load_parsed(stored.body)) == arrays.pack(parsed)
    if not same:
        raise Conflict(f"batch {existing.batch_id} was already stored with a different body")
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


def load_parsed(body: bytes) -> ParsedBatch:
    """A stored body as a :class:`ParsedBatch`: packed arrays as they are, an older gzip JSON body validated again."""
    if arrays.is_packed(body):
        return arrays.unpack(body)
    return validate_batch(decode_json(gunzip(body)))


_BATCH_SEGMENT_INSERT = insert(BatchSegment.__table__)


def record_contributions(session: Session, contributions: Sequence[BatchContribution]) -> None:
    """Write what pooling says the batches contributed (``PoolContext.finish``) as their ``batch_segments``
    rows, in the caller's transaction: one statement, ids in the order pooled."""
    if contributions:
        session.execute(_BATCH_SEGMENT_INSERT, [
            {"batch_id": c.batch_id, "segment_id": c.atom_id, "corner": c.corner, "iso_class": c.iso_class,
             "gd_n0_m3": c.gd_n0_m3} for c in contributions])


def get_batch(*, session: Session, batch_id: str, vehicle_id: str | None) -> Batch:
    """The stored batch ``batch_id``; ``vehicle_id``: only that vehicle's (another's is NotFound too)."""
    batch = session.get(Batch, batch_id)
    if batch is None or (vehicle_id is not None and batch.vehicle_id != vehicle_id):
        raise NotFound(f"batch {batch_id} not found")
    return batch


def batch_out(*, session: Session, batch: Batch) -> dict[str, Any]:
    rows = session.execute(select(BatchSegment, SegmentAtom.segment_id.label("group_id"))
                           .outerjoin(SegmentAtom, SegmentAtom.atom_id == BatchSegment.segment_id)
                           .where(BatchSegment.batch_id == batch.batch_id).order_by(BatchSegment.id)).all()
    # a row per atom the batch pooled into, named by the segment the atom is part of now (once per corner)
    segs: list[tuple[str, BatchSegment]] = []
    seen: set[tuple[str, str]] = set()
    for s, group_id in rows:
        sid = group_id or s.segment_id
        if (sid, s.corner) not in seen:
            seen.add((sid, s.corner))
            segs.append((sid, s))
    return {
        "batch_id": batch.batch_id, "trip_id": batch.trip_id, "seq": batch.seq, "status": batch.status,
        "error": batch.error, "received_at": iso_utc(batch.received_at), "processed_at": iso_utc(batch.processed_at),
        "segments": [{"segment_id": sid, "corner": s.corner, "iso_class": s.iso_class,
                      "gd_n0_m3": s.gd_n0_m3} for sid, s in segs],
        "attempts": batch.attempts or 0, "next_attempt_at": iso_utc(batch.next_attempt_at) if
        batch.status == "queued" else None, "last_error": batch.last_error,
    }


#: The batch states, in the order an operator reads them.
STATUSES = ("queued", "processing", "done", "failed")


def requeue(session: Session, batch_ids: list[str]) -> None:
    """Put stored batches back in the queue: claim, error and claim time cleared (the caller commits)."""
    if batch_ids:
        session.execute(update(Batch).where(Batch.batch_id.in_(batch_ids))
                        .values(status="queued", claim_token=None, claimed_at=None, claimed_by=None, error=None,
                                next_attempt_at=None, attempts=0))


def reprocess(*, session: Session, batch_id: str) -> None:
    """Queue a failed (or still queued) batch again, committed. A done batch is pooled already, and one
    being processed is someone's: Conflict (pooling it twice would count it twice)."""
    batch = session.get(Batch, batch_id)
    if batch is None:
        raise NotFound(f"batch {batch_id} not found")
    if batch.status not in ("failed", "queued"):
        raise Conflict(f"batch {batch_id} is {batch.status}; only failed or queued batches are re-run")
    requeue(session, [batch_id])
    session.commit()


def _cursor_encode(received_at: datetime | None, batch_id: str) -> str:
    raw = f"{iso_utc(received_at)}|{batch_id}".encode()
    return base64.urlsafe_b64encode(raw).decode().rstrip("=")


def _cursor_decode(cursor: str) -> tuple[datetime, str]:
    try:
        text = base64.urlsafe_b64decode(cursor + "=" * (-len(cursor) % 4)).decode()
        when, batch_id = text.split("|", 1)
        if unstorable_text(batch_id) is not None:
            raise ValueError(batch_id)
        return parse_rfc3339(when), batch_id
    except (ValueError, UnicodeDecodeError):
        raise ValueError("not a cursor of this listing") from None


def list_batches(*, session: Session, vehicle_id: str | None, status: str | None, limit: int,
                 cursor: str | None) -> dict[str, Any]:
    """Batches newest first (an operator's view), with counts by status; ``vehicle_id`` limits to one car's.

    A ``cursor`` this listing did not give is :class:`~app.errors.Invalid`.
    """
    q = select(Batch)
    counts_q = select(Batch.status, func.count()).group_by(Batch.status)
    if vehicle_id is not None:
        q = q.where(Batch.vehicle_id == vehicle_id)
        counts_q = counts_q.where(Batch.vehicle_id == vehicle_id)
    if status is not None:
        q = q.where(Batch.status == status)
    if cursor:
        try:
            when, after_id = _cursor_decode(cursor)
        except ValueError as exc:
            raise Invalid(str(exc), field="$.query.cursor", message=str(exc)) from None
        q = q.where(or_(Batch.received_at < when, and_(Batch.received_at == when, Batch.batch_id > after_id)))
    rows = session.scalars(q.order_by(Batch.received_at.desc(), Batch.batch_id).limit(limit + 1)).all()
    more = len(rows) > limit
    rows = rows[:limit]
    counts = dict.fromkeys(STATUSES, 0) | {k: int(n) for k, n in session.execute(counts_q)}
    return {
        "batches": [{"batch_id": b.batch_id, "trip_id": b.trip_id, "seq": b.seq, "vehicle_id": b.vehicle_id,
                     "status": b.status, "error": b.error, "received_at": iso_utc(b.received_at),
                     "processed_at": iso_utc(b.processed_at), "attempts": b.attempts,
                     "claimed_by": b.claimed_by, "last_error": b.last_error,
                     "next_attempt_at": iso_utc(b.next_attempt_at) if b.status == "queued" else None} for b in rows],
        "next_cursor": _cursor_encode(rows[-1].received_at, rows[-1].batch_id) if more else None,
        "counts": counts,
    }
