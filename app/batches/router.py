"""HTTP edge of batches: size limits before reading whole, gzip with an inflated-size cap, 415, 422, 409."""

from __future__ import annotations

import functools
import logging
from typing import TYPE_CHECKING, Annotated, Any, Literal

# Inflating gzip bodies: ISA-L's igzip through python-isal (zlib's API), faster than zlib's inflate
# (benchmarks/README.md); zlib where its wheel is missing.
if TYPE_CHECKING:  # the same API, checked against the standard library's types
    import zlib
else:
    try:
        from isal import isal_zlib as zlib
    except ImportError:  # pragma: no cover - a platform without the wheel
        import zlib

import anyio
import orjson
from fastapi import APIRouter, Query, Request
from fastapi.responses import JSONResponse

from app.batches import service
from app.batches.schemas import BatchAccepted, BatchList, BatchOut
from app.batches.service import decode_json
from app.contract.validation import BatchInvalid, ClockBounds, validate_batch
from app.db import utcnow
from app.deps import AdminDep, PrincipalDep, SessionDep, VehicleDep
from app.inputs import StoredText
from app.json_body import require_shallow, require_utf8
from app.problems import Problem

router = APIRouter(prefix="/v1", tags=["batches"])
log = logging.getLogger("roadahead.api")

_BODY_SCHEMA = {"$ref": "#/components/schemas/BatchIn"}  # filled in by app.main's OpenAPI hook


_GZIP_MAGIC = b"\x1f\x8b"  # RFC 1952 section 2.3.1: ID1 ID2 open every member


async def read_body_limited(request: Request, limit: int) -> bytes:
    """The request body, inflated if gzip, refused with 413 as soon as it passes ``limit`` bytes.

    A gzip body is one or more whole members (RFC 1952 section 2.2); anything else after a member
    (trailing garbage) is refused with 400, as a truncated or corrupt one is.
    """
    declared = request.headers.get("content-length")
    encoding = request.headers.get("content-encoding", "identity").lower().strip()
    if encoding not in ("identity", "gzip", ""):
        raise Problem(415, f"Content-Encoding {encoding!r} is not supported (use gzip or none)")
    if encoding != "gzip" and declared is not None and declared.isdigit() and int(declared) > limit:
        raise Problem(413, f"the body is larger than {limit} bytes")
    inflater = zlib.decompressobj(16 + zlib.MAX_WBITS) if encoding == "gzip" else None
    out = bytearray()
    async for chunk in request.stream():
        if inflater is None:
            out += chunk
        else:
            inflater = _inflate_into(out, inflater, chunk, limit)
        if len(out) > limit:
            raise Problem(413, f"the body is larger than {limit} bytes" + (" once inflated" if inflater else ""))
    if inflater is not None and not inflater.eof:
        raise Problem(400, "the gzip body is truncated")
    return bytes(out)


def _inflate_into(out: bytearray, inflater: zlib._Decompress, chunk: bytes, limit: int) -> zlib._Decompress:
    """Inflate ``chunk`` onto ``out`` (at most ``limit`` + 1 bytes); the inflater for the next chunk.

    A member's end with bytes after it starts the next member if they open one, else 400.
    """
    while True:
        try:
            out += inflater.decompress(chunk, limit + 1 - len(out))
            while inflater.unconsumed_tail and len(out) <= limit:
                out += inflater.decompress(inflater.unconsumed_tail, limit + 1 - len(out))
        except zlib.error:
            raise Problem(400, "the gzip body is corrupt") from None
        if not inflater.eof or not inflater.unused_data or len(out) > limit:
            return inflater
        chunk = inflater.unused_data
        if not _GZIP_MAGIC.startswith(chunk[:2]):
            raise Problem(400, f"the gzip body has {len(chunk)} byte(s) of trailing garbage after its end")
        inflater = zlib.decompressobj(16 + zlib.MAX_WBITS)


def decode_batch_json(raw: bytes) -> Any:
    """The batch document: 415 unless UTF-8, 422 if not JSON or nested too deep (``app.json_body``)."""
    try:
        return orjson.loads(raw)  # the fast path: C, strict UTF-8, its own nesting bound (1024)
    except orjson.JSONDecodeError:
        pass
    require_utf8(raw)  # json.loads(bytes) would take UTF-16 and UTF-32 too
    require_shallow(raw)  # the standard decoder (NaN, Infinity: decode_json) recurses: bounded first
    try:
        return decode_json(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise Problem(422, "the body is not valid JSON", errors=[{"path": "$", "message": str(exc)[:200]}]) from None


def _dispatch_after_commit(request: Request, batch_id: str, key: str | None = None) -> None:
    """Publish "work on ``batch_id``" (only after the commit): a broker that fails it is logged and counted,
    not the caller's error; the batch is stored and queued, and the sweep dispatches it later.
    ``key``: the batch's trip (``Dispatcher.dispatch``)."""
    try:
        request.app.state.dispatcher.dispatch(batch_id, key=key)
    except Exception as exc:  # DispatchFailed, or whatever a dispatcher raises: never a 500 here
        log.warning("batch %s stored, its dispatch failed (the sweep retries): %s", batch_id, exc)
        request.app.state.metrics.dispatch_failures.inc()


@router.post("/batches", status_code=202, response_model=BatchAccepted,
             responses={200: {"model": BatchOut, "description": "the same batch was already stored"},
                        404: {"description": "the batch_id is another vehicle's batch"},
                        409: {"description": "same batch_id, different body"}, 413: {}, 415: {}, 422: {}},
             openapi_extra={"requestBody": {"required": True,
                                            "content": {"application/json": {"schema": _BODY_SCHEMA}}}})
async def post_batch(request: Request, vehicle: VehicleDep) -> JSONResponse:
    # The body is read here, on the event loop (streamed, bounded as it comes: app.guard checked the token
    # and the declared length before it); what blocks (decoding, validation, the commit, a broker's
    # publish) runs on the threadpool, in one hop, one batch at a time: that work holds the GIL, and
    # batches decoded on several threads at once only contend for it.
    ctype = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if ctype != "application/json":
        raise Problem(415, f"Content-Type must be application/json, {ctype or 'none'} was given")
    raw = await read_body_limited(request, request.app.state.settings.max_body_bytes)
    assert vehicle.vehicle_id is not None  # require_vehicle: a vehicle's token
    return await anyio.to_thread.run_sync(functools.partial(_accept, request, vehicle.vehicle_id, raw),
                                          limiter=request.app.state.batch_accept_limiter)


def _accept(request: Request, vehicle_id: str, raw: bytes) -> JSONResponse:
    """A batch body read whole: decoded, validated, stored and committed, then dispatched (off the loop).

    The session is opened here, not by the SessionDep dependency: FastAPI enters and leaves a sync
    generator dependency on the threadpool, two more thread hops a request.
    """
    doc = decode_batch_json(raw)
    settings = request.app.state.settings
    clock = ClockBounds(now=utcnow(), max_ahead_s=settings.max_clock_ahead_s, max_age_days=settings.max_batch_age_days)
    try:
        parsed = validate_batch(doc, clock=clock)
    except BatchInvalid as exc:
        raise Problem(422, f"{len(exc.errors)} invalid field(s)", errors=exc.errors) from None
    with request.app.state.db.session() as session:
        batch, created = service.store_batch(session=session, vehicle_id=vehicle_id, raw=raw, parsed=parsed)
        if not created:
            return JSONResponse(service.batch_out(session=session, batch=batch), status_code=200)
    _dispatch_after_commit(request, batch.batch_id, f"{batch.vehicle_id}/{batch.trip_id}")
    request.app.state.metrics.batches_received.inc()
    # the BatchAccepted body as it is (response_model documents it; returning the response skips FastAPI's
    # validation and encoding of the model, a fixed cost every post)
    return JSONResponse({"batch_id": batch.batch_id, "status": batch.status,
                         "status_url": f"/v1/batches/{batch.batch_id}"}, status_code=202)


@router.get("/batches", response_model=BatchList, responses={403: {}, 422: {}})
def list_batches(session: SessionDep, principal: PrincipalDep,
                 status: Literal["queued", "processing", "done", "failed"] | None = None,
                 limit: Annotated[int, Query(ge=1, le=1000)] = 100, cursor: StoredText | None = None) -> dict[str, Any]:
    """Batches newest first with counts by status (the operators' view): the admin sees all, a vehicle its own."""
    if principal.role not in ("admin", "vehicle"):
        raise Problem(403, "batches are listed for their vehicle or the admin")
    return service.list_batches(session=session, limit=limit, status=status, cursor=cursor,
                                vehicle_id=principal.vehicle_id if principal.role == "vehicle" else None)


@router.post("/batches/{batch_id}/reprocess", status_code=202, response_model=BatchAccepted,
             responses={403: {}, 404: {}, 409: {"description": "the batch is done or being processed"}})
def reprocess_batch(batch_id: StoredText, request: Request, session: SessionDep, _admin: AdminDep) -> BatchAccepted:
    """Queue a failed (or still queued) batch again (admin). A done batch is pooled already: 409."""
    service.reprocess(session=session, batch_id=batch_id)
    _dispatch_after_commit(request, batch_id)
    return BatchAccepted(batch_id=batch_id, status="queued", status_url=f"/v1/batches/{batch_id}")


@router.get("/batches/{batch_id}", response_model=BatchOut, responses={403: {}})
def get_batch(batch_id: StoredText, session: SessionDep, principal: PrincipalDep) -> dict[str, Any]:
    if principal.role not in ("admin", "vehicle"):
        raise Problem(403, "batches are read by their vehicle or the admin")
    batch = service.get_batch(session=session, batch_id=batch_id,
                              vehicle_id=principal.vehicle_id if principal.role == "vehicle" else None)
    return service.batch_out(session=session, batch=batch)
