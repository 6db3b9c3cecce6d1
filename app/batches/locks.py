"""What a writer that pools into some cells holds first: a chunk's commit, a trip's close."""

from __future__ import annotations

import h3
from sqlalchemy import text
from sqlalchemy.orm import Session

from app.db import Database


def lock_for_pooling(db: Database, s: Session, cells: set[str]) -> None:
    """Take, in ``s``'s transaction, what a writer that pools into ``cells`` holds before it reads.

    SQLite: the write lock (pysqlite begins a transaction only at the first write, so two workers would read
    the same segment sums and one update be lost). PostgreSQL: pooling reads an atom, adds to it and writes it
    back, and may create one; the layout then reads the atoms of two rings around the touched cells and
    rewrites the segments there (app.segments.layout), and event pooling reads two rings too: two workers near
    one cell would lose an update or read a stale group. So every cell and two rings around it is locked, in
    sorted order.
    """
    if db.is_sqlite:
        s.connection().exec_driver_sql("BEGIN IMMEDIATE")
    else:
        for cell in sorted({c for home in cells for c in h3.grid_disk(home, 2)}):
            s.execute(text("SELECT pg_advisory_xact_lock(hashtext(:cell))"), {"cell": cell})
