"""RFC 9457 problem documents for every error, and the project's own exceptions.

Third-party exceptions and the services' domain errors (``app.errors``) are translated at the
boundary (here) into problems; validation errors name each bad field by its JSON path.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DBAPIError
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.errors import Conflict, DomainError, Invalid, NotFound, Unavailable

if TYPE_CHECKING:
    from starlette.datastructures import State

log = logging.getLogger("roadahead.api")

PROBLEM_JSON = "application/problem+json"
#: Retry-After of a 503 from an unavailable database [s]: about what an operator needs to free space.
RETRY_AFTER_S = 30
_TITLES = {400: "Bad Request", 401: "Unauthorized", 403: "Forbidden", 404: "Not Found", 405: "Method Not Allowed",
           409: "Conflict", 413: "Content Too Large", 415: "Unsupported Media Type", 422: "Unprocessable Content",
           500: "Internal Server Error", 503: "Service Unavailable"}


class Problem(Exception):
    """An error the API answers with a problem document."""

    def __init__(self, status: int, detail: str, *, title: str | None = None, type_: str = "about:blank",
                 errors: list[dict[str, Any]] | None = None, headers: dict[str, str] | None = None):
        super().__init__(detail)
        self.status, self.detail, self.errors, self.headers = status, detail, errors, headers
        self.title = title or _TITLES.get(status, "Error")
        self.type = type_


def json_path(loc: tuple[int | str, ...] | list[int | str]) -> str:
    """``("body", "corners", "FL", "deflection_m", 3)`` -> ``$.corners.FL.deflection_m[3]``."""
    out = "$"
    for part in loc:
        if part in ("body",) and out == "$":
            continue
        out += f"[{part}]" if isinstance(part, int) else f".{part}"
    return out


def problem_response(status: int, detail: str, *, title: str | None = None, type_: str = "about:blank",
                     errors: list[dict[str, Any]] | None = None, headers: dict[str, str] | None = None) -> JSONResponse:
    body: dict[str, Any] = {"type": type_, "title": title or _TITLES.get(status, "Error"), "status": status,
                            "detail": detail}
    if errors is not None:
        body["errors"] = errors
    return JSONResponse(body, status_code=status, media_type=PROBLEM_JSON, headers=headers)


def database_problem(state: State, exc: DBAPIError) -> JSONResponse:
    """A database error's answer: 503 with Retry-After while the database cannot serve, else 500.

    A full or read-only database, a lost connection (``app.db``): 503 while it lasts (``/readyz`` says
    why). ``state``: the app's state. Also answered by ``app.guard``, whose errors (a middleware's) never
    reach the app's exception handlers.
    """
    from app.db import storage_fault, transient_cause

    reason = storage_fault(exc)
    if reason is not None:
        state.db.note_storage_fault(reason)
    reason = reason or transient_cause(exc)
    if reason is None:
        log.error("internal error", exc_info=exc)
        return problem_response(500, f"internal error ({type(exc).__name__})")
    log.warning("database unavailable (%s): %s", reason, exc)
    return problem_response(503, f"the database cannot serve this now: {reason}",
                            headers={"Retry-After": str(RETRY_AFTER_S)})


#: The status of each kind of domain refusal (``app.errors``).
DOMAIN_STATUS = ((NotFound, 404), (Conflict, 409), (Invalid, 422), (Unavailable, 503))


def domain_problem(exc: DomainError) -> JSONResponse:
    """A service's refusal as the API answers it: the status of its kind, its detail, the bad field
    (``errors``) of an :class:`~app.errors.Invalid`, ``Retry-After`` of an :class:`~app.errors.Unavailable`."""
    status = next((code for kind, code in DOMAIN_STATUS if isinstance(exc, kind)), None)
    if status is None:  # a kind without a status here is a bug of the service, not the caller's
        log.error("unmapped domain error", exc_info=exc)
        return problem_response(500, f"internal error ({type(exc).__name__})")
    errors = exc.field_errors() if isinstance(exc, Invalid) else None
    headers = {"Retry-After": str(exc.retry_after_s)} if isinstance(exc, Unavailable) else None
    return problem_response(status, exc.detail, errors=errors, headers=headers)


async def domain_error_handler(_req: Request, exc: DomainError) -> JSONResponse:
    """The app's handler of :class:`~app.errors.DomainError` (``app.main`` registers it)."""
    return domain_problem(exc)


def install(app: FastAPI) -> None:
    @app.exception_handler(Problem)
    async def _problem(_req: Request, exc: Problem) -> JSONResponse:
        return problem_response(exc.status, exc.detail, title=exc.title, type_=exc.type, errors=exc.errors,
                                headers=exc.headers)

    @app.exception_handler(RequestValidationError)
    async def _validation(_req: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [{"path": json_path(e.get("loc", ())), "message": e.get("msg", "invalid")} for e in exc.errors()]
        return problem_response(422, f"{len(errors)} invalid field(s)", errors=errors)

    @app.exception_handler(StarletteHTTPException)
    async def _http(req: Request, exc: StarletteHTTPException) -> JSONResponse:
        headers = getattr(exc, "headers", None)
        if exc.status_code == 405:  # RFC 9110 section 15.5.6: Allow lists every method of the resource
            from app.guard import allowed_methods  # here: app.guard imports this module

            methods = allowed_methods(req.app, req.url.path)
            if methods:
                headers = {**(headers or {}), "Allow": ", ".join(methods)}
        return problem_response(exc.status_code, str(exc.detail), headers=headers)

    @app.exception_handler(DBAPIError)
    async def _database(req: Request, exc: DBAPIError) -> JSONResponse:
        return database_problem(req.app.state, exc)

    @app.exception_handler(Exception)
    async def _unexpected(_req: Request, exc: Exception) -> JSONResponse:  # never leak a traceback
        return problem_response(500, f"internal error ({type(exc).__name__})")
