"""Database engine, sessions and the declarative base (SQLite embedded, PostgreSQL scaled).

Alembic owns the schema (``migrations/``); nothing here creates tables.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import datetime, timezone

import orjson
from sqlalchemy import MetaData, create_engine, event
from sqlalchemy.engine import Engine
from sqlalchemy.orm import DeclarativeBase, Session, sessionmaker

NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


def iso_utc(t: datetime | None) -> str | None:
    """RFC 3339 UTC (``...Z``); SQLite returns naive datetimes, which are UTC here."""
    if t is None:
        return None
    t = t.replace(tzinfo=timezone.utc) if t.tzinfo is None else t.astimezone(timezone.utc)
    return t.isoformat().replace("+00:00", "Z")


def normalize_url(url: str) -> str:
    """``postgresql://`` -> the psycopg 3 driver."""
    if url.startswith("postgresql://") or url.startswith("postgres://"):
        return "postgresql+psycopg://" + url.split("://", 1)[1]
    return url


def json_dumps(value) -> str:
    """JSON columns written with orjson (~10x the standard encoder on the pooled spectra's number lists).

    orjson writes NaN and infinities as ``null``; a value whose output holds a ``null`` is written by
    the standard library instead, so a stored value reads back as it was given.
    """
    try:
        out = orjson.dumps(value)
    except TypeError:  # what orjson refuses (ints past 64 bits, non-str keys): the standard library's rules
        return json.dumps(value)
    return json.dumps(value) if b"null" in out else out.decode()


def json_loads(text):
    """JSON columns read with orjson; the standard library for the ``NaN`` tokens it refuses."""
    try:
        return orjson.loads(text)
    except orjson.JSONDecodeError:
        return json.loads(text)


def make_engine(url: str) -> Engine:
    url = normalize_url(url)
    json_codec = {"json_serializer": json_dumps, "json_deserializer": json_loads}
    if url.startswith("sqlite"):
        # as many pooled connections as the request threadpool has threads (40): fewer made requests wait for a
        # connection held by a request waiting for its thread, and lock the server up beyond ~15 in flight
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30}, pool_size=40,
                               max_overflow=20, **json_codec)

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_conn, _record):  # WAL: readers never block the writer
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.close()

        return engine
    return create_engine(url, pool_pre_ping=True, pool_size=10, max_overflow=20, **json_codec)


#: tables whose committed changes the road-ahead read model must see (``Database.write_seq``)
WATCHED_TABLES = frozenset({"segments", "segment_links"})


class Database:
    """An engine and its session factory.

    ``write_seq`` changes after every commit (of a session from this factory) that changed a row of
    ``WATCHED_TABLES``: readers holding a copy (the road-ahead read model) compare it to know they are behind.
    """

    def __init__(self, url: str):
        self.url = normalize_url(url)
        self.engine = make_engine(url)
        self.sessionmaker = sessionmaker(self.engine, expire_on_commit=False)
        self._seq = itertools.count(1)
        self.write_seq = 0
        event.listen(self.sessionmaker, "after_flush", self._after_flush)
        event.listen(self.sessionmaker, "do_orm_execute", self._orm_execute)
        event.listen(self.sessionmaker, "after_commit", self._after_commit)
        event.listen(self.sessionmaker, "after_rollback", self._after_rollback)

    @staticmethod
    def _after_flush(session, _ctx) -> None:
        if not session.info.get("watched_write"):
            for objs in (session.new, session.dirty, session.deleted):
                if any(getattr(o, "__tablename__", None) in WATCHED_TABLES for o in objs):
                    session.info["watched_write"] = True
                    break

    @staticmethod
    def _orm_execute(state) -> None:  # session.execute(insert/update/delete(Segment) ...)
        if (state.is_insert or state.is_update or state.is_delete) and not state.session.info.get("watched_write"):
            if getattr(getattr(state.statement, "table", None), "name", None) in WATCHED_TABLES:
                state.session.info["watched_write"] = True

    def _after_commit(self, session) -> None:
        if session.info.pop("watched_write", False):
            self.write_seq = next(self._seq)  # next() on a count is atomic: no bump is lost

    @staticmethod
    def _after_rollback(session) -> None:
        session.info.pop("watched_write", None)

    @property
    def is_sqlite(self) -> bool:
        return self.url.startswith("sqlite")

    @contextmanager
    def session(self) -> Iterator[Session]:
        s = self.sessionmaker()
        try:
            yield s
        finally:
            s.close()

    def loop_connection(self):
        """SQLite: one DB-API connection kept for quick indexed reads on the event loop (its thread only).

        Outside the pool, so such a read never waits for a pooled connection; in autocommit-on-read mode (a
        SELECT opens no transaction), so it holds no snapshot between reads.
        """
        conn = getattr(self, "_loop_conn", None)
        if conn is None:
            conn = self._loop_conn = self.engine.raw_connection()
        return conn

    def drop_loop_connection(self) -> None:
        conn, self._loop_conn = getattr(self, "_loop_conn", None), None
        if conn is not None:
            try:
                conn.invalidate()
            except Exception:  # noqa: BLE001 - it is being thrown away
                pass

    def dispose(self) -> None:
        self.drop_loop_connection()
        self.engine.dispose()
