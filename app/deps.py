"""FastAPI dependencies as typed aliases: the session, the caller and the roles."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy.orm import Session

from app.auth.service import Principal, authenticate
from app.problems import Problem


def get_session(request: Request) -> Iterator[Session]:
    with request.app.state.db.session() as s:
        yield s


SessionDep = Annotated[Session, Depends(get_session)]


def current_principal(request: Request, session: SessionDep) -> Principal:
    header = request.headers.get("authorization", "")
    scheme, _, raw = header.partition(" ")
    if scheme.lower() != "bearer" or not raw.strip():
        raise Problem(401, "a bearer token is required", headers={"WWW-Authenticate": "Bearer"})
    admin = request.app.state.settings.admin_token
    p = authenticate(session=session, raw=raw.strip(), admin_token=admin.get_secret_value() if admin else None)
    if p is None:
        raise Problem(401, "unknown or revoked token", headers={"WWW-Authenticate": "Bearer"})
    return p


PrincipalDep = Annotated[Principal, Depends(current_principal)]


def require_admin(p: PrincipalDep) -> Principal:
    if p.role != "admin":
        raise Problem(403, "this call needs the admin token")
    return p


def require_vehicle(p: PrincipalDep) -> Principal:
    if p.role != "vehicle":
        raise Problem(403, "this call needs a vehicle token")
    return p


def require_reader(p: PrincipalDep) -> Principal:
    return p  # every role may read segments and road ahead


AdminDep = Annotated[Principal, Depends(require_admin)]
VehicleDep = Annotated[Principal, Depends(require_vehicle)]
ReaderDep = Annotated[Principal, Depends(require_reader)]
