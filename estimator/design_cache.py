"""On-disk cache of observer designs, so that a process (the offline ``roadahead process``) synthesises once.

The H-infinity synthesis imports python-control, slycot's SB10AD and matplotlib (through control) and
runs in a forked, time-bounded child: seconds per process. A design is continuous-time plain data
(:class:`estimator.observer.ObserverDesign`, exact through JSON), so a later process reads it back and
builds the same chain, bit for bit, with numpy and scipy only (:func:`estimator.chain.chain_from_design`).

Layout: one JSON file per design, ``<digest>.json`` in :func:`cache_dir`, the digest a SHA-256 of the
car's parameters (:meth:`QuarterCar.key`), the observer kind, the weights,
:data:`estimator.observer.DESIGN_FORMAT_VERSION` and the synthesis code (estimator/observer.py's bytes). Files are written to a temporary file in the same
directory and moved into place with :func:`os.replace` (atomic on POSIX and Windows), so a reader sees a
whole file or none. A damaged file, or one of another format version, is ignored and written anew. A
directory that cannot be created or written is not an error: the design is synthesised as without a
cache, and one warning goes to stderr.

Location: ``$ROADAHEAD_CACHE_DIR``, else ``$XDG_CACHE_HOME/roadahead``, else ``~/.cache/roadahead``
(the XDG Base Directory Specification, https://specifications.freedesktop.org/basedir-spec/latest/).

This module is part of the estimator and imports nothing from ``app``.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from . import observer as _observer
from .observer import (
    DESIGN_FORMAT_VERSION,
    ObserverDesign,
    ObserverWeights,
    design_observer,
)
from .vehicle import QuarterCar

__all__ = ["cache_dir", "cached_design", "design_digest", "load_design", "store_design"]

_warned: set[str] = set()


def cache_dir() -> Path:
    """The cache directory: ``$ROADAHEAD_CACHE_DIR``, else ``$XDG_CACHE_HOME/roadahead``, else ``~/.cache/roadahead``."""
    explicit = os.environ.get("ROADAHEAD_CACHE_DIR")
    if explicit:
        return Path(explicit)
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg and os.path.isabs(xdg):  # the spec: a relative path is invalid and is ignored
        return Path(xdg) / "roadahead"
    return Path.home() / ".cache" / "roadahead"


def _canonical(value):
    """JSON-ready and exact: floats as their hex (no rounding question), bytes as hex."""
    if isinstance(value, float):
        return float.hex(value)
    if isinstance(value, bytes):
        return value.hex()
    if isinstance(value, (tuple, list)):
        return [_canonical(v) for v in value]
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in value.items()}
    return value


@functools.cache
def _synthesis_source_digest() -> str:
    """SHA-256 of estimator/observer.py: a changed synthesis (or its defaults) is not served an old design.

    Why: the format version tells the layout, not the numbers; a fix in the synthesis that keeps the
    layout would otherwise be hidden by the cache. Any edit of the file costs one synthesis, no more.
    """
    return hashlib.sha256(Path(_observer.__file__).read_bytes()).hexdigest()


def design_digest(car: QuarterCar, kind: str, weights: ObserverWeights) -> str:
    """SHA-256 hex digest of what a design depends on: the car, the kind, the weights, the format version
    and the synthesis code (:func:`_synthesis_source_digest`)."""
    material = {"format_version": DESIGN_FORMAT_VERSION, "kind": kind, "synthesis": _synthesis_source_digest(),
                "car": _canonical(car.key()), "weights": _canonical(weights.key())}
    return hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()


def _path(directory: Path, car: QuarterCar, kind: str, weights: ObserverWeights) -> Path:
    return Path(directory) / f"{design_digest(car, kind, weights)}.json"


def load_design(car: QuarterCar, kind: str = "hinf", weights: ObserverWeights | None = None, *,
                directory: Path | None = None) -> ObserverDesign | None:
    """The cached design, or ``None`` if there is none, or it is damaged, of another version or another design."""
    wt = weights or ObserverWeights()
    path = _path(directory or cache_dir(), car, kind, wt)
    try:
        design = ObserverDesign.from_dict(json.loads(path.read_bytes()))
    except (OSError, ValueError, KeyError, TypeError, IndexError):  # absent, unreadable, damaged, other version
        return None
    if design.kind != kind or design.weights.key() != wt.key():  # a file copied under another name
        return None
    return design


def _warn_once(directory: Path, exc: OSError, warn: Callable[[str], None] | None) -> None:
    key = str(directory)
    if key in _warned:
        return
    _warned.add(key)
    msg = f"observer design cache {directory} is not writable ({exc.strerror or exc}); not caching"
    if warn is not None:
        warn(msg)
    else:
        print(f"warning: {msg}", file=sys.stderr)


def store_design(design: ObserverDesign, car: QuarterCar, *, directory: Path | None = None,
                 warn: Callable[[str], None] | None = None) -> Path | None:
    """Write ``design`` atomically (temporary file + :func:`os.replace`); its path, or ``None`` if not writable.

    An unwritable directory gives one warning per directory and process (``warn``, else stderr).
    """
    directory = Path(directory or cache_dir())
    path = _path(directory, car, design.kind, design.weights)
    tmp = None
    try:
        directory.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.stem + ".", suffix=".tmp", dir=directory)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(design.to_dict(), f)
        os.replace(tmp, path)
        return path
    except OSError as exc:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
        _warn_once(directory, exc, warn)
        return None


def cached_design(car: QuarterCar, kind: str = "hinf", weights: ObserverWeights | None = None, *,
                  directory: Path | None = None, timeout_s: float = 30.0,
                  warn: Callable[[str], None] | None = None) -> tuple[ObserverDesign, bool, float]:
    """The design from the cache, else synthesised and stored: ``(design, was_cached, seconds)``."""
    t0 = time.perf_counter()
    wt = weights or ObserverWeights()
    design = load_design(car, kind, wt, directory=directory)
    if design is not None:
        return design, True, time.perf_counter() - t0
    design = design_observer(car, kind, wt, timeout_s=timeout_s)
    store_design(design, car, directory=directory, warn=warn)
    return design, False, time.perf_counter() - t0
