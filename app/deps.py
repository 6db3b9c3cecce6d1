"""FastAPI dependencies as typed aliases: the session, the caller and the roles."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from app.auth.service import Principal, authenticate_db, authenticate_dbapi
from app.problems import Problem


def get_session(request: Request) -> Iterator[Session]:
    with request.app.state.db.session() as s:
        yield s


SessionDep = Annotated[Session, Depends(get_session)]


async def current_principal(request: Request) -> Principal:
    """The caller, from one indexed token lookup on its own pooled connection (not the request's session).

    SQLite: on the event loop (an indexed read in WAL mode, tens of microseconds: cheaper than a thread hop);
    otherwise in the threadpool.
    """
    header = request.headers.get("authorization", "")
    scheme, _, raw = header.partition(" ")
    if scheme.lower() != "bearer" or not raw.strip():
        raise Problem(401, "a bearer token is required", headers={"WWW-Authenticate": "Bearer"})
    admin = request.app.state.settings.admin_token
    admin_raw = admin.get_secret_value() if admin else None
    db = request.app.state.db
    if db.is_sqlite:
        try:
            p = authenticate_dbapi(db.loop_connection(), raw=raw.strip(), admin_token=admin_raw)
        except Exception:  # noqa: BLE001 - a broken kept connection: a fresh one, once
            db.drop_loop_connection()
            p = authenticate_dbapi(db.loop_connection(), raw=raw.strip(), admin_token=admin_raw)
    else:
        p = await run_in_threadpool(authenticate_db, db, raw=raw.strip(), admin_token=admin_raw)
    if p is None:
        raise Problem(401, "unknown or revoked token", headers={"WWW-Authenticate": "Bearer"})
    return p


PrincipalDep = Annotated[Principal, Depends(current_principal)]


async def require_admin(p: PrincipalDep) -> Principal:
    if p.role != "admin":
        raise Problem(403, "this call needs the admin token")
    return p


async def require_vehicle(p: PrincipalDep) -> Principal:
    if p.role != "vehicle":
        raise Problem(403, "this call needs a vehicle token")
    return p


async def require_reader(p: PrincipalDep) -> Principal:
    return p  # every role may read segments and road ahead


AdminDep = Annotated[Principal, Depends(require_admin)]
VehicleDep = Annotated[Principal, Depends(require_vehicle)]
ReaderDep = Annotated[Principal, Depends(require_reader)]
