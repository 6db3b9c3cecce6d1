"""What a JSON request body must be before it is parsed: UTF-8 and nested at most a bounded depth.

RFC 8259 section 8.1: JSON exchanged between systems "MUST be encoded using UTF-8"; a body in
UTF-16 or UTF-32 (with or without a byte order mark) is refused with 415, which RFC 9110 section
15.5.16 allows "as a result of inspecting the data directly". Nesting is bounded (RFC 8259 section
9 lets a parser "set limits on the maximum depth of nesting") so that no recursive decoder,
validator or encoder downstream can run out of stack (a RecursionError, a 500).
"""

from __future__ import annotations

import json
import re

from app.problems import Problem

#: No body of the v1 contract nests deeper than 6 (a quantized channel in a corner of a batch);
#: 64 leaves room for any client's extra fields. [levels]
MAX_JSON_DEPTH = 64

_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"')  # a JSON string token (linear: no nested quantifiers)
_NOT_BRACKETS = bytes(b for b in range(256) if b not in b"[]{}")
_OPEN = frozenset(b"[{")


def require_utf8(raw: bytes) -> None:
    """415 unless ``raw`` is UTF-8 (RFC 8259 section 8.1); the detected encoding is named."""
    # json.detect_encoding reads the first four bytes (the BOM, or the pattern of zero bytes, RFC 4627 section 3)
    encoding = json.detect_encoding(raw)
    if encoding not in ("utf-8", "utf-8-sig"):
        raise Problem(415, f"JSON bodies must be UTF-8 (RFC 8259 section 8.1); this one is {encoding.upper()}")
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise Problem(415, f"JSON bodies must be UTF-8 (RFC 8259 section 8.1): invalid byte at {exc.start}") from None


def json_depth_exceeds(raw: bytes, limit: int = MAX_JSON_DEPTH) -> bool:
    """True if the arrays and objects of ``raw`` nest deeper than ``limit`` (brackets inside strings ignored).

    >>> json_depth_exceeds(b'{"a": [[1], "[[[["]}', 3), json_depth_exceeds(b'{"a": [[1]]}', 2)
    (False, True)
    """
    brackets = _STRING.sub(b"", raw).translate(None, _NOT_BRACKETS)
    depth = 0
    for b in brackets:
        if b in _OPEN:
            depth += 1
            if depth > limit:
                return True
        else:
            depth -= 1
    return False


def require_shallow(raw: bytes, limit: int = MAX_JSON_DEPTH) -> None:
    """422 naming the bound if ``raw`` nests deeper than ``limit``."""
    if json_depth_exceeds(raw, limit):
        raise Problem(422, f"the JSON body nests deeper than {limit} levels",
                      errors=[{"path": "$", "message": f"nested deeper than {limit} arrays/objects"}])
