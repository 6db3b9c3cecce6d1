"""Fixtures of the service tests."""

import pytest

from tests.factories.services import fresh_postgres_url


@pytest.fixture
def pg_database():
    """A fresh, empty PostgreSQL database (no migration run); its URL. Dropped afterwards."""
    with fresh_postgres_url("roadahead_mig") as url:
        yield url
