"""What storage takes, for every input: the integer ranges of the columns and the text both databases store.

Checked at the HTTP edge so that a value a database would refuse (or overflow on) answers 422 naming the
field, never a 500 from the driver:

* Integers: an ``INTEGER`` column holds -2^31 .. 2^31-1 on PostgreSQL, a ``BIGINT``, SQLite's integer
  and a ``LIMIT``/``OFFSET`` -2^63 .. 2^63-1 (PostgreSQL docs, 8.1 "Numeric Types"; SQLite docs,
  "Datatypes In SQLite" 2.). Every integer column of this schema is ``INTEGER``.
* Text: PostgreSQL refuses the NUL character in ``text``/``varchar`` (8.3 "Character Types": "the
  character with code zero cannot be stored"); both databases refuse what is not UTF-8, such as the
  lone surrogates a JSON ``"\\ud800"`` escape decodes to in Python.

References
----------
PostgreSQL 16 documentation, https://www.postgresql.org/docs/16/datatype.html
SQLite, "Datatypes In SQLite", https://www.sqlite.org/datatype3.html
"""

from __future__ import annotations

from typing import Annotated

from pydantic import AfterValidator

#: The largest value of a PostgreSQL ``INTEGER`` column (``seq``, ``passes``, ...).
INT32_MAX = 2**31 - 1
#: The largest value of a ``BIGINT``, of SQLite's integers and of ``LIMIT``/``OFFSET``.
INT64_MAX = 2**63 - 1


def unstorable_text(value: str) -> str | None:
    """Why ``value`` cannot be stored as text (a NUL, a lone surrogate), or None if it can."""
    if "\x00" in value:
        return "must not contain the NUL character (U+0000)"
    if not value.isascii():
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            return "must be valid Unicode text (a lone surrogate was given)"
    return None


def _storable(value: str) -> str:
    why = unstorable_text(value)
    if why is not None:
        raise ValueError(why)
    return value


#: A string field, query value or path id that both databases store as text.
StoredText = Annotated[str, AfterValidator(_storable)]
