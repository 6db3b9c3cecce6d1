"""Applying and inspecting the Alembic migrations from code (``roadahead db upgrade``, ``serve``).

Alembic is configured here, not by ``alembic.ini``: the scripts are the ``migrations`` package,
found with :mod:`importlib.resources`, so an installed wheel (``pip install .``, the image) migrates
from any working directory as a checkout does. ``alembic.ini`` stays for developers' ``alembic``
command only. The layout follows full-stack-fastapi-template (migrations inside the installed code,
Alembic configured from code); Alembic's ``Config`` API:
https://alembic.sqlalchemy.org/en/latest/api/config.html
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory

if TYPE_CHECKING:
    from sqlalchemy import Engine

#: The package that holds ``env.py``, ``script.py.mako`` and ``versions/``.
MIGRATIONS_PACKAGE = "migrations"


def script_location() -> Path:
    """The directory of the ``migrations`` package, as installed (site-packages) or in a checkout."""
    location = resources.files(MIGRATIONS_PACKAGE)
    # Alembic reads env.py and versions/ by path, so a zipped install (no real directory) cannot work.
    if not isinstance(location, Path) or not (location / "env.py").is_file():
        raise RuntimeError(f"the {MIGRATIONS_PACKAGE} package is not a directory with env.py: {location}")
    return location


def alembic_config(database_url: str | None = None) -> Config:
    """Alembic's configuration, built in code; ``database_url`` goes to ``migrations/env.py``."""
    cfg = Config()  # no ini file: nothing at run time depends on the working directory
    cfg.set_main_option("script_location", str(script_location()))
    cfg.attributes["configure_logging"] = False
    if database_url:
        cfg.attributes["database_url"] = database_url
    return cfg


def upgrade(database_url: str, revision: str = "head") -> None:
    command.upgrade(alembic_config(database_url), revision)


def downgrade(database_url: str, revision: str) -> None:
    command.downgrade(alembic_config(database_url), revision)


def head_revision() -> str:
    head = ScriptDirectory.from_config(alembic_config()).get_current_head()
    assert head is not None, "migrations/versions holds no revision"
    return head


def current_revision(engine: Engine) -> str | None:
    with engine.connect() as conn:
        return MigrationContext.configure(conn).get_current_revision()
