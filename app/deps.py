"""FastAPI dependencies as typed aliases: the session, the caller and the roles."""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING, Annotated

from fastapi import Depends, Request
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from app.auth.service import Principal, authenticate_db, authenticate_dbapi
from app.problems import Problem

if TYPE_CHECKING:
    from starlette.datastructures import State


def get_session(request: Request) -> Iterator[Session]:
    with request.app.state.db.session() as s:
        yield s


SessionDep = Annotated[Session, Depends(get_session)]


#: Where ``app.guard.RequestGuard`` leaves the caller it authenticated before the body (one lookup a request).
PRINCIPAL_SCOPE_KEY = "roadahead.principal"


async def principal_from_header(state: State, authorization: str) -> Principal:
    """The caller of an ``Authorization`` header, from one indexed token lookup on its own pooled connection.

    ``state`` is the app's state (settings, db). 401 without a bearer token or with an unknown one.
    SQLite: on the event loop (an indexed read in WAL mode is cheaper than a thread hop);
    otherwise in the threadpool.
    """
    scheme, _, raw = authorization.partition(" ")
    if scheme.lower() != "bearer" or not raw.strip():
        raise Problem(401, "a bearer token is required", headers={"WWW-Authenticate": "Bearer"})
    admin = state.settings.admin_token
    admin_raw = admin.get_secret_value() if admin else None
    db = state.db
    if db.is_sqlite:
        try:
            p = authenticate_dbapi(db.loop_connection(), raw=raw.strip(), admin_token=admin_raw)
        except Exception:  # a broken kept connection: a fresh one, once
            db.drop_loop_connection()
            p = authenticate_dbapi(db.loop_connection(), raw=raw.strip(), admin_token=admin_raw)
    else:
        p = await run_in_threadpool(authenticate_db, db, raw=raw.strip(), admin_token=admin_raw)
    if p is None:
        raise Problem(401, "unknown or revoked token", headers={"WWW-Authenticate": "Bearer"})
    return p


async def current_principal(request: Request) -> Principal:
    """The caller: the one the guard authenticated before the body, else from the header now."""
    p: Principal | None = request.scope.get(PRINCIPAL_SCOPE_KEY)
    if p is not None:
        return p
    return await principal_from_header(request.app.state, request.headers.get("authorization", ""))


PrincipalDep = Annotated[Principal, Depends(current_principal)]


#: The role each role dependency admits, and what a 403 says otherwise (``app.guard`` checks it before the body).
ROLE_RULES = {"admin": "this call needs the admin token", "vehicle": "this call needs a vehicle token"}


def require_role(p: Principal, role: str) -> Principal:
    if p.role != role:
        raise Problem(403, ROLE_RULES[role])
    return p


async def require_admin(p: PrincipalDep) -> Principal:
    return require_role(p, "admin")


async def require_vehicle(p: PrincipalDep) -> Principal:
    return require_role(p, "vehicle")


async def require_reader(p: PrincipalDep) -> Principal:
    return p  # every role may read segments and road ahead


AdminDep = Annotated[Principal, Depends(require_admin)]
VehicleDep = Annotated[Principal, Depends(require_vehicle)]
ReaderDep = Annotated[Principal, Depends(require_reader)]
