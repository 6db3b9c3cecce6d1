"""On-disk cache of observer designs and their discretisations, so that a process (the offline
``roadahead process``) synthesises once and discretises once per rate.

The H-infinity synthesis imports python-control, slycot's SB10AD and matplotlib (through control) and
runs in a forked, time-bounded child: the costliest step of a fresh process. A design is continuous-time plain data
(:class:`estimator.observer.ObserverDesign`, exact through JSON), so a later process reads it back and
builds the same chain, bit for bit, with numpy, scipy.linalg and slycot (:func:`estimator.chain.chain_from_design`).

Discretising it needs scipy.linalg (generalised eigenvalues) and slycot (minimal realisation), imports
every process would pay; so the chain's sections at a rate are kept too (:func:`cached_chain`), and a later
process rebuilds the chain from them with numpy alone (:func:`estimator.chain.chain_from_sections`),
bit for bit. A sections record is named by a SHA-256 of the design's matrices (its content, not how it
was asked for), the car, the rate, :data:`estimator.chain.SECTIONS_FORMAT_VERSION` and the discretisation
code (estimator/chain.py's and estimator/dsp.py's bytes): ``sections/<digest>.json`` in the cache directory,
written and read as the designs are.

Layout: one JSON file per design, ``<digest>.json`` in :func:`cache_dir`, the digest a SHA-256 of the
car's parameters (:meth:`QuarterCar.key`), the observer kind, the weights,
:data:`estimator.observer.DESIGN_FORMAT_VERSION` and the synthesis code (estimator/observer.py's bytes).
Files are written to a temporary file in the same directory and moved into place with :func:`os.replace`
(atomic on POSIX and Windows), so a reader sees a whole file or none. A damaged file, or one of another
format version, is ignored and written anew. A directory that cannot be created or written is not an
error: the design is synthesised as without a cache, and one warning goes to stderr.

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

from . import chain as _chain
from . import dsp as _dsp
from . import observer as _observer
from .chain import SECTIONS_FORMAT_VERSION, RoadChain, _same_design, chain_for, chain_sections
from .observer import (
    DESIGN_FORMAT_VERSION,
    ObserverDesign,
    ObserverWeights,
    design_observer,
)
from .vehicle import QuarterCar

__all__ = ["cache_dir", "cached_chain", "cached_design", "design_digest", "load_design", "sections_digest",
           "store_design"]

_warned: set[str] = set()


def cache_dir() -> Path:
    """The cache directory.

    ``$ROADAHEAD_CACHE_DIR``, else ``$XDG_CACHE_HOME/roadahead``, else ``~/.cache/roadahead``.
    """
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
    return _write_atomic(directory, _path(directory, car, design.kind, design.weights), design.to_dict(), warn)


def _write_atomic(directory: Path, path: Path, data: dict, warn: Callable[[str], None] | None) -> Path | None:
    """``data`` as JSON at ``path`` (in ``directory`` or below it) by a temporary file and :func:`os.replace`;
    ``None`` if not writable (one warning per cache ``directory``)."""
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.stem + ".", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(data, f)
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


@functools.cache
def _discretisation_source_digest() -> str:
    """SHA-256 of estimator/chain.py and estimator/dsp.py: changed discretisation code is not served old sections."""
    h = hashlib.sha256()
    for module in (_chain, _dsp):
        assert module.__file__ is not None  # (source modules, not namespace packages)
        h.update(Path(module.__file__).read_bytes())
    return h.hexdigest()


def sections_digest(car: QuarterCar, design: ObserverDesign, sample_rate_hz: float) -> str:
    """SHA-256 hex digest of what a chain's sections depend on: the design's matrices and nominal damping,
    the car, the rate, the sections format and the discretisation code."""
    d = design.to_dict()
    material = {"format_version": SECTIONS_FORMAT_VERSION, "code": _discretisation_source_digest(),
                "car": _canonical(car.key()), "sample_rate_hz": float.hex(float(sample_rate_hz)),
                "design": _canonical({k: d[k] for k in ("kind", "a", "b", "c", "d", "b0_n_s_per_m")})}
    return hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()


def cached_chain(car: QuarterCar, sample_rate_hz: float, kind: str = "hinf", weights: ObserverWeights | None = None,
                 *, directory: Path | None = None, timeout_s: float = 30.0,
                 warn: Callable[[str], None] | None = None) -> tuple[RoadChain, bool, float]:
    """The chain of the cached design at ``sample_rate_hz``: ``(chain, design_was_cached, seconds)``.

    The design as :func:`cached_design` gives it; the chain rebuilt from its sections in the cache
    (numpy only: no scipy.linalg or slycot import), else discretised by
    :func:`estimator.chain.chain_for` and its sections stored. A damaged record, or one of another
    version, is ignored and written anew. The chain is :func:`estimator.chain.chain_for`'s (cached in
    memory for the process), equal bit for bit to a freshly discretised one.
    """
    t0 = time.perf_counter()
    design, hit, _ = cached_design(car, kind, weights, directory=directory, timeout_s=timeout_s, warn=warn)
    directory = Path(directory or cache_dir())
    path = directory / "sections" / f"{sections_digest(car, design, sample_rate_hz)}.json"
    chain = None
    try:
        record = json.loads(path.read_bytes())
    except (OSError, ValueError):  # absent, unreadable, damaged
        record = None
    if isinstance(record, dict):
        try:
            chain = chain_for(car, sample_rate_hz, design=design, sections=record)
        except ValueError:  # another version, another rate, malformed sections
            chain = None
    if chain is None:
        chain = chain_for(car, sample_rate_hz, design=design)
        if _same_design(chain.design, design):  # (another design remembered for the car: not these sections)
            _write_atomic(directory, path, chain_sections(chain), warn)
    return chain, hit, time.perf_counter() - t0
