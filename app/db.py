"""Database engine, sessions and the declarative base (SQLite embedded, PostgreSQL scaled).

Alembic owns the schema (``migrations/``); nothing here creates tables.
"""

from __future__ import annotations

import itertools
import json
import os
import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any, ClassVar

import orjson
from sqlalchemy import MetaData, Table, create_engine, event
from sqlalchemy.engine import Engine
from sqlalchemy.orm import DeclarativeBase, Session, sessionmaker

if TYPE_CHECKING:
    from ctypes import Array, c_longlong

    from sqlalchemy.engine.interfaces import DBAPIConnection
    from sqlalchemy.orm import ORMExecuteState, UOWTransaction
    from sqlalchemy.pool import ConnectionPoolEntry, PoolProxiedConnection

    SharedCounters = Array[c_longlong]

NAMING_CONVENTION = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)
    # every model here is mapped to a Table (DeclarativeBase types it as any FromClause): for Core statements
    __table__: ClassVar[Table]


def utcnow() -> datetime:
    return datetime.now(UTC)


def iso_utc(t: datetime | None) -> str | None:
    """RFC 3339 UTC (``...Z``); SQLite returns naive datetimes, which are UTC here."""
    if t is None:
        return None
    t = t.replace(tzinfo=UTC) if t.tzinfo is None else t.astimezone(UTC)
    return t.isoformat().replace("+00:00", "Z")


def normalize_url(url: str) -> str:
    """``postgresql://`` -> the psycopg 3 driver."""
    if url.startswith("postgresql://") or url.startswith("postgres://"):
        return "postgresql+psycopg://" + url.split("://", 1)[1]
    return url


def json_dumps(value: Any) -> str:
    """JSON columns written with orjson (much faster than the standard encoder on the pooled spectra's number lists).

    orjson writes NaN and infinities as ``null``; a value whose output holds a ``null`` is written by
    the standard library instead, so a stored value reads back as it was given.
    """
    try:
        out = orjson.dumps(value)
    except TypeError:  # what orjson refuses (ints past 64 bits, non-str keys): the standard library's rules
        return json.dumps(value)
    return json.dumps(value) if b"null" in out else out.decode()


def json_loads(text: str | bytes) -> Any:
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

        # WAL: readers never block the writer
        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_conn: DBAPIConnection, _record: ConnectionPoolEntry) -> None:
            cur = dbapi_conn.cursor()
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.close()

        return engine
    return create_engine(url, pool_pre_ping=True, pool_size=10, max_overflow=20, **json_codec)


# --------------------------------------------------------------------------- classifying failures

#: SQLite primary result codes (https://www.sqlite.org/rescode.html): a write the storage refuses ...
_SQLITE_STORAGE = {8: "read-only database", 13: "disk full", 14: "database file cannot be opened"}
#: ... and a lock held by another connection (the busy timeout ran out): worth a retry, not a fault.
_SQLITE_BUSY = {5: "database busy", 6: "database table locked"}
#: PostgreSQL SQLSTATEs (Appendix A of its manual): class 53 insufficient resources, a read-only transaction.
_PG_STORAGE = {"53100": "disk full", "53200": "out of memory", "25006": "read-only database"}


def _chain(exc: BaseException) -> Iterator[BaseException]:
    """``exc`` and its causes: SQLAlchemy's ``.orig`` (the DB-API error) and ``__cause__``/``__context__``."""
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        seen.add(id(cur))
        yield cur
        cur = getattr(cur, "orig", None) or cur.__cause__ or cur.__context__


def storage_fault(exc: BaseException) -> str | None:
    """Why the database cannot store anything now (``"disk full"``, ``"read-only database"``), or None.

    A fault that lasts until an operator clears it: the API answers 503 and ``/readyz`` not ready.
    SQLite's result code (``sqlite3.Error.sqlite_errorcode``, Python 3.11) or PostgreSQL's SQLSTATE.
    """
    for e in _chain(exc):
        if isinstance(e, sqlite3.Error):
            code = getattr(e, "sqlite_errorcode", None)
            if code is not None and code & 0xFF in _SQLITE_STORAGE:  # extended codes keep the primary in the low byte
                return _SQLITE_STORAGE[code & 0xFF]
            msg = str(e).lower()
            if "disk is full" in msg:
                return "disk full"
            if "readonly database" in msg or "read-only" in msg:
                return "read-only database"
        sqlstate = getattr(e, "sqlstate", None)
        if isinstance(sqlstate, str) and sqlstate in _PG_STORAGE:
            return _PG_STORAGE[sqlstate]
        if isinstance(e, OSError) and e.errno in (28, 30):  # ENOSPC, EROFS
            return "disk full" if e.errno == 28 else "read-only file system"
    return None


def transient_cause(exc: BaseException) -> str | None:
    """Why ``exc`` is worth another attempt later, or None when it is permanent (the data, the model, a bug).

    Transient: a timeout (the observer synthesis not finishing within its bound:
    ``estimator.observer.SynthesisError`` saying "did not finish within", or its subclass
    ``SynthesisTimeout``; ``TimeoutError``), a lost or refused database connection (SQLAlchemy's
    ``connection_invalidated``, psycopg's ``OperationalError``), a lock held too long, and the storage
    faults of :func:`storage_fault`.
    """
    fault = storage_fault(exc)
    if fault is not None:
        return fault
    for e in _chain(exc):
        names = {c.__name__ for c in type(e).__mro__}
        if "SynthesisTimeout" in names or ("SynthesisError" in names and "did not finish within" in str(e)):
            return "observer synthesis timed out"
        if isinstance(e, TimeoutError):
            return "timed out"
        if getattr(e, "connection_invalidated", False):
            return "database connection lost"
        if isinstance(e, sqlite3.Error):
            code = getattr(e, "sqlite_errorcode", None)
            if code is not None and code & 0xFF in _SQLITE_BUSY:
                return _SQLITE_BUSY[code & 0xFF]
        if type(e).__module__.startswith("psycopg") and "OperationalError" in names:
            return "database connection lost"
    return None


# --------------------------------------------------------------------------- the database

#: Below this much free space beside an SQLite file its disk counts as full [bytes]: a 10 s batch of
#: four corners at 500 Hz is about 0.5 MB stored, with its WAL frames as much again.
MIN_FREE_BYTES = 1 << 20


#: tables whose committed changes the road-ahead read model must see (``Database.write_seq``)
WATCHED_TABLES = frozenset({"segments", "segment_links", "road_events"})


class Database:
    """An engine and its session factory.

    ``write_seq`` changes after every commit (of a session from this factory) that changed a row of
    ``WATCHED_TABLES``: readers holding a copy (the road-ahead read model) compare it to know they are behind.

    ``shared_seqs``: counters in shared memory (a ``multiprocessing`` ``RawArray``), one a process, whose sum
    ``write_seq`` includes; with ``shared_slot``, such commits also count on that one (each has one writer,
    so no lock). The embedded worker's child processes count on the API process's array
    (``app.worker.processes``), so its read model sees their commits as its own.
    """

    _loop_conn: PoolProxiedConnection | None  # (set on first use: loop_connection)

    def __init__(self, url: str, *, shared_seqs: SharedCounters | None = None, shared_slot: int | None = None):
        self.url = normalize_url(url)
        self.engine = make_engine(url)
        self.sessionmaker = sessionmaker(self.engine, expire_on_commit=False)
        self._seq = itertools.count(1)
        self._own_seq = 0
        self.shared_seqs, self.shared_slot = shared_seqs, shared_slot
        self._storage_fault: tuple[str, float] | None = None  # (reason, time.monotonic()) of the newest one
        event.listen(self.sessionmaker, "after_flush", self._after_flush)
        event.listen(self.sessionmaker, "do_orm_execute", self._orm_execute)
        event.listen(self.sessionmaker, "after_commit", self._after_commit)
        event.listen(self.sessionmaker, "after_rollback", self._after_rollback)

    @staticmethod
    def _after_flush(session: Session, _ctx: UOWTransaction) -> None:
        if not session.info.get("watched_write"):
            for objs in (session.new, session.dirty, session.deleted):
                if any(getattr(o, "__tablename__", None) in WATCHED_TABLES for o in objs):
                    session.info["watched_write"] = True
                    break

    @staticmethod
    def _orm_execute(state: ORMExecuteState) -> None:  # session.execute(insert/update/delete(Segment) ...)
        if (state.is_insert or state.is_update or state.is_delete) and not state.session.info.get("watched_write"):
            if getattr(getattr(state.statement, "table", None), "name", None) in WATCHED_TABLES:
                state.session.info["watched_write"] = True

    @property
    def write_seq(self) -> int:
        """Changes after each commit here (or counted on ``shared_seqs``) that changed ``WATCHED_TABLES``."""
        shared = self.shared_seqs
        return self._own_seq if shared is None else self._own_seq + sum(shared)

    def _after_commit(self, session: Session) -> None:
        if session.info.pop("watched_write", False):
            self._own_seq = next(self._seq)  # next() on a count is atomic: no bump is lost
            if self.shared_seqs is not None and self.shared_slot is not None:
                self.shared_seqs[self.shared_slot] += 1

    @staticmethod
    def _after_rollback(session: Session) -> None:
        session.info.pop("watched_write", None)

    def note_storage_fault(self, reason: str) -> None:
        """A write was refused for ``reason`` (:func:`storage_fault`): readiness probes until a write works."""
        self._storage_fault = (reason, time.monotonic())

    def storage_problem(self) -> str | None:
        """Why the database cannot store anything now, or None (``/readyz``).

        Read-only is checked on every call (cheap: SQLite's ``query_only``, PostgreSQL's
        ``transaction_read_only``). After a refused write (:meth:`note_storage_fault`), a write is
        tried and rolled back (a table made in a transaction: it needs a new page, so a full SQLite
        file refuses it too), until one succeeds.
        """
        with self.engine.connect() as conn:
            if self.is_sqlite:
                if conn.exec_driver_sql("PRAGMA query_only").scalar():
                    return "read-only database"
                # a write may still fit in the WAL file's room while the disk is full: ask the file system
                main = conn.exec_driver_sql("PRAGMA database_list").first()
                assert main is not None  # the list has "main" at least
                path = main[2]
                if path:
                    st = os.statvfs(os.path.dirname(path))
                    if st.f_bavail * st.f_frsize < MIN_FREE_BYTES:
                        return "disk full"
            elif conn.exec_driver_sql("SHOW transaction_read_only").scalar() == "on":
                return "read-only database"
            conn.rollback()
            if self._storage_fault is None:
                return None
            try:
                if self.is_sqlite:
                    conn.exec_driver_sql("BEGIN IMMEDIATE")
                conn.exec_driver_sql("CREATE TABLE roadahead_write_probe (x BLOB)")
                conn.exec_driver_sql("INSERT INTO roadahead_write_probe VALUES (zeroblob(8192))" if self.is_sqlite
                                     else "INSERT INTO roadahead_write_probe "
                                          "VALUES (decode(repeat('00', 8192), 'hex'))")
            except Exception as exc:  # the probe's answer
                reason = storage_fault(exc)
                if reason is not None:
                    return reason
                raise
            finally:
                conn.rollback()  # pysqlite rolls the BEGIN IMMEDIATE back too: nothing of the probe stays
        self._storage_fault = None
        return None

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

    def loop_connection(self) -> PoolProxiedConnection:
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
            except Exception:  # it is being thrown away
                pass

    def dispose(self) -> None:
        self.drop_loop_connection()
        self.engine.dispose()
