"""Bearer tokens: made once, stored as SHA-256 hashes, compared in constant time."""

from __future__ import annotations

import hashlib
import hmac
import secrets
import uuid
from dataclasses import dataclass
from typing import TYPE_CHECKING

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.auth.models import Token
from app.db import utcnow

if TYPE_CHECKING:
    from sqlalchemy import Connection
    from sqlalchemy.engine.interfaces import DBAPIConnection

    from app.db import Database


@dataclass(frozen=True)
class Principal:
    role: str  # admin | vehicle | viewer
    token_id: str | None = None
    vehicle_id: str | None = None


def hash_token(raw: str) -> str:
    return hashlib.sha256(raw.encode("utf-8")).hexdigest()


def new_token_value(prefix: str) -> str:
    return f"ra_{prefix}_{secrets.token_urlsafe(32)}"


def create_token(*, session: Session, role: str, label: str = "", vehicle_id: str | None = None) -> tuple[Token, str]:
    raw = new_token_value(role[:3])
    row = Token(id=str(uuid.uuid4()), token_hash=hash_token(raw), role=role, label=label, vehicle_id=vehicle_id)
    session.add(row)
    return row, raw


def authenticate(*, session: Session, raw: str, admin_token: str | None) -> Principal | None:
    """The principal of a raw token, or None. Admin first (constant-time), then the stored hashes."""
    digest = hash_token(raw)
    if admin_token is not None and hmac.compare_digest(digest, hash_token(admin_token)):
        return Principal("admin")
    row = session.scalars(select(Token).where(Token.token_hash == digest)).first()
    if row is None or row.revoked_at is not None or not hmac.compare_digest(row.token_hash, digest):
        return None
    return Principal(row.role, row.id, row.vehicle_id)


def authenticate_conn(conn: Connection, *, raw: str, admin_token: str | None) -> Principal | None:
    """``authenticate`` with one indexed lookup on a Core connection (no ORM session; the same answers)."""
    digest = hash_token(raw)
    if admin_token is not None and hmac.compare_digest(digest, hash_token(admin_token)):
        return Principal("admin")
    t = Token.__table__
    row = conn.execute(select(t.c.id, t.c.role, t.c.vehicle_id, t.c.revoked_at, t.c.token_hash)
                       .where(t.c.token_hash == digest)).first()
    if row is None or row[3] is not None or not hmac.compare_digest(row[4], digest):
        return None
    return Principal(row[1], row[0], row[2])


_TOKEN_SQL = "SELECT id, role, vehicle_id, revoked_at, token_hash FROM tokens WHERE token_hash = ?"


def authenticate_dbapi(dbapi_conn: DBAPIConnection, *, raw: str, admin_token: str | None) -> Principal | None:
    """``authenticate`` on a SQLite DB-API connection: one prepared indexed lookup (cheap enough for the event loop)."""
    digest = hash_token(raw)
    if admin_token is not None and hmac.compare_digest(digest, hash_token(admin_token)):
        return Principal("admin")
    cur = dbapi_conn.cursor()
    try:
        cur.execute(_TOKEN_SQL, (digest,))
        rows = cur.fetchall()  # to the end: the statement is reset, no read stays open
    finally:
        cur.close()
    row = rows[0] if rows else None
    if row is None or row[3] is not None or not hmac.compare_digest(row[4], digest):
        return None
    return Principal(row[1], row[0], row[2])


def authenticate_db(db: Database, *, raw: str, admin_token: str | None) -> Principal | None:
    with db.engine.connect() as conn:
        return authenticate_conn(conn, raw=raw, admin_token=admin_token)


def revoke(*, session: Session, token_id: str) -> bool:
    row = session.get(Token, token_id)
    if row is None or row.revoked_at is not None:
        return False
    row.revoked_at = utcnow()
    return True
