"""The outside services a test may need (PostgreSQL, Redis, RabbitMQ), and fresh PostgreSQL databases.

Unreachable: the test is skipped, or failed with ``ROADAHEAD_REQUIRE_SERVICES=1`` (CI sets it where those
services run): see :func:`require_service`.
"""

from __future__ import annotations

import os
import secrets
import socket
import uuid
from contextlib import contextmanager
from urllib.parse import urlsplit

import pytest

POSTGRES_URL = os.environ.get("ROADAHEAD_TEST_POSTGRES_URL", "postgresql+psycopg://postgres@127.0.0.1:5432/postgres")
REDIS_URL = os.environ.get("ROADAHEAD_TEST_REDIS_URL", "redis://127.0.0.1:6379/0")
AMQP_URL = os.environ.get("ROADAHEAD_TEST_AMQP_URL", "amqp://guest:guest@127.0.0.1:5672//")


def services_required() -> bool:
    """``ROADAHEAD_REQUIRE_SERVICES=1`` (CI): a missing service fails the test instead of skipping it."""
    return os.environ.get("ROADAHEAD_REQUIRE_SERVICES", "").strip().lower() in ("1", "true", "yes")


def _reachable(name: str, url: str) -> str | None:
    """None if the service answers, else why not."""
    try:
        if name.lower().startswith("postgres"):
            from sqlalchemy import create_engine, text

            from app.db import normalize_url

            engine = create_engine(normalize_url(url), connect_args={"connect_timeout": 3})
            try:
                with engine.connect() as conn:
                    conn.execute(text("SELECT 1"))
            finally:
                engine.dispose()
        elif name.lower() == "redis":
            import redis

            client = redis.Redis.from_url(url, socket_connect_timeout=3, socket_timeout=3)
            try:
                client.ping()
            finally:
                client.close()
        else:
            parts = urlsplit(url)
            with socket.create_connection((parts.hostname or "127.0.0.1", parts.port or 80), timeout=3):
                pass
    except Exception as exc:  # any failure means "not reachable"
        return f"{type(exc).__name__}: {exc}"
    return None


def require_service(name: str, url: str) -> str:
    """``url`` if the service ``name`` ("postgresql", "redis", or any TCP service) answers.

    If it does not: ``pytest.fail`` when ``ROADAHEAD_REQUIRE_SERVICES=1``
    (CI, where the service must be there), else ``pytest.skip``.
    """
    why = _reachable(name, url)
    if why is not None:
        msg = f"{name} at {url} is not reachable ({why})"
        if services_required():
            pytest.fail(msg + "; ROADAHEAD_REQUIRE_SERVICES=1 requires it", pytrace=False)
        pytest.skip(msg + " (set ROADAHEAD_REQUIRE_SERVICES=1 to fail instead)")
    return url


def unavailable(what: str, exc: BaseException) -> None:
    """``what`` could not be reached (``exc``): fail with ``ROADAHEAD_REQUIRE_SERVICES=1``, else skip."""
    msg = f"{what} unreachable: {type(exc).__name__}: {exc}"
    if services_required():
        pytest.fail(msg)
    pytest.skip(msg)


@contextmanager
def fresh_postgres_url(prefix: str = "roadahead_test"):
    """A new, empty PostgreSQL database on ``ROADAHEAD_TEST_POSTGRES_URL``'s server, dropped afterwards.

    Unreachable: skipped, or failed with ``ROADAHEAD_REQUIRE_SERVICES=1`` (:func:`require_service`).
    """
    import sqlalchemy as sa

    require_service("postgresql", POSTGRES_URL)
    admin = sa.create_engine(POSTGRES_URL, isolation_level="AUTOCOMMIT")
    name = f"{prefix}_{uuid.uuid4().hex[:8]}"
    with admin.connect() as c:
        c.execute(sa.text(f'CREATE DATABASE "{name}"'))
    try:
        yield POSTGRES_URL.rsplit("/", 1)[0] + "/" + name
    finally:
        with admin.connect() as c:
            c.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


def libpq_url(url: str) -> str:
    """A SQLAlchemy PostgreSQL URL as libpq (psycopg.connect) takes it."""
    from sqlalchemy.engine import make_url

    return make_url(url).set(drivername="postgresql").render_as_string(hide_password=False)


@contextmanager
def migrated_postgres_url():
    """A fresh PostgreSQL database migrated to head (psycopg's driver); its SQLAlchemy URL. Dropped afterwards."""
    import psycopg
    from sqlalchemy.engine import make_url

    from app import migrate

    try:
        admin = psycopg.connect(libpq_url(POSTGRES_URL), autocommit=True, connect_timeout=3)
    except Exception as exc:
        unavailable(f"PostgreSQL at {POSTGRES_URL}", exc)
    name = f"roadahead_test_{secrets.token_hex(6)}"
    try:
        admin.execute(f'CREATE DATABASE "{name}"')
        url = make_url(POSTGRES_URL).set(drivername="postgresql+psycopg", database=name).render_as_string(
            hide_password=False)
        migrate.upgrade(url)
        yield url
    finally:
        try:
            admin.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')
        finally:
            admin.close()
