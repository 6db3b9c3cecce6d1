"""A trip's state between chunks as an explicit, versioned record: a small header and plain arrays.

:meth:`TripProcessor.to_state <estimator.trip.TripProcessor.to_state>` gives ``(header, arrays)``:
``header`` a JSON-able dict (numbers, strings, booleans, lists), ``arrays`` numeric numpy arrays
(float64, or int64 for indices). :meth:`TripProcessor.from_state` rebuilds the processor from them;
the chain (observer, filters) and its cached tables are rebuilt from the car, the rate, the observer
kind and weights (``estimator.chain.chain_for``), not stored. No Python object is ever serialised,
so reading a state runs no code, and a change of the classes does not break the states stored.

Version 1 (``STATE_VERSION``), what it carries and why:

header
    ``format`` (``"roadahead.trip_state"``), ``version``; what decides how the trip continues:
    ``sample_rate_hz``, ``force_measured``, ``observer`` (``kind`` and its ``weights``), ``car`` (the
    quarter car's masses and stiffnesses; its damper map in the arrays), ``config`` (the
    :class:`~estimator.trip.ProcessingConfig` fields); the counters: ``samples`` (fed so far),
    ``chain_samples_seen``, ``buf_start`` (grid index of the buffer's first point), ``next_window``
    (windows completed), ``resampler_next_index``, ``resampler_has_last``; ``seconds`` (time spent
    per stage, carried for the trip's totals).
arrays
    ``chain.velocity_zi``, ``chain.input_zi.0`` .. ``chain.input_zi.{n-1}`` (``header["input_paths"]``),
    ``chain.output_zi``: the filters' second-order-section states; ``resampler.scalars``:
    ``[distance_m, last_t_s, last_speed_mps, last_value_m]``; ``buf.z_m``, ``buf.t_s``, ``buf.v_mps``:
    the spatial tail not yet consumed by a window; ``ma_tail_m``: the moving average's history;
    ``gps``: rows ``t_s, lat, lon, heading_deg``; ``slope.t_s``, ``slope.n_s_per_m``: the damper map's
    slope samples still needed by the noise model; ``pending_k``: windows completed but not computed
    (``feed(..., defer_windows=True)``); ``car.damper.velocity_mps``, ``car.damper.current_a``,
    ``car.damper.force_n``.

Version 2 adds the event detector (:mod:`estimator.events`): header ``events`` (``windows`` and its counters:
``start``, ``next_stat_block``, ``r_block0``, ``med_block0``, ``next_decide``; absent when the
configuration detects none) and arrays ``events.z_m``, ``events.t_s``, ``events.v_mps`` (the grid
points still needed), ``events.residual_m`` (absolute, statistics x points), ``events.block_median_m`` (blocks x
statistics), ``events.pending_kind`` and ``events.pending`` (events completed, not yet taken). A version 1
record still loads; its detector starts at the buffered tail's first point (fed that tail at once). So does a
version 2 record whose ``events`` header holds other ``windows`` (the statistics' windows in grid points,
``EventDetector.window_spec()``: ``_Geometry.flat`` and the edge statistic's) than this detector's, or none
(written before the windows changed, 2026-12-25; a record written before the edge statistic, later that day,
has one number fewer): its residuals are of other statistics.

Not carried: the windows already returned (results, not state: a processor from a state starts with
none, so its ``finish()`` covers the windows after the load) and the per-processor caches.

A record of another version is refused (:class:`TripStateError`, with the reason); the caller then
starts the trip afresh. Tests: ``tests/estimator/test_trip_state.py`` (every window after the load equal to
an uninterrupted run's, bit for bit).
"""

from __future__ import annotations

from dataclasses import fields
from typing import TYPE_CHECKING

import numpy as np

from .chain import ChainState, RoadChain, chain_for
from .observer import ObserverWeights
from .spatial import SpatialResampler
from .vehicle import DamperMap, QuarterCar, VehicleModelError

if TYPE_CHECKING:  # trip imports this module lazily
    from .trip import TripProcessor

__all__ = ["READ_VERSIONS", "STATE_FORMAT", "STATE_VERSION", "TripStateError", "processor_from_state",
           "processor_state"]

STATE_FORMAT = "roadahead.trip_state"
#: The record version this code writes; it reads this one and the older ones in ``READ_VERSIONS``.
STATE_VERSION = 2
#: Version 1 has no event detector: a trip continued from one detects events from the buffered tail on.
READ_VERSIONS = (1, 2)

_CAR_SCALARS = ("sprung_mass_kg", "unsprung_mass_kg", "spring_stiffness_n_per_m", "tire_stiffness_n_per_m")
_F8, _I8 = np.dtype("float64"), np.dtype("int64")


class TripStateError(ValueError):
    """A trip state record that this code cannot continue from (the reason is the message)."""


def _floats(a) -> np.ndarray:
    return np.array(a, dtype=_F8)  # a copy: the record never shares the processor's buffers


def processor_state(tp: TripProcessor) -> tuple[dict, dict[str, np.ndarray]]:
    """``(header, arrays)`` of a processor (see the module's docstring for the fields)."""
    chain, st, res, car = tp.chain, tp.state, tp.resampler, tp.car
    has_last = res._last_t is not None
    header = {
        "format": STATE_FORMAT, "version": STATE_VERSION,
        "sample_rate_hz": float(tp.fs), "force_measured": bool(tp.force_measured),
        "observer": {"kind": chain.design.kind, "weights": _jsonable(chain.design.weights)},
        "car": {k: float(getattr(car, k)) for k in _CAR_SCALARS},
        "config": _jsonable(tp.config),
        "samples": int(tp.samples), "chain_samples_seen": int(st.samples_seen),
        "buf_start": int(tp._buf_start), "next_window": int(tp._next_window),
        "resampler_next_index": int(res._next_index), "resampler_has_last": has_last,
        "input_paths": len(st.input_zi),
        "seconds": {k: float(v) for k, v in tp.seconds.items()},
    }
    det = tp._detector
    det_arrays: dict[str, np.ndarray] = {}
    if det is not None:
        header["events"], det_arrays = det.state_arrays()
    slope_t = np.concatenate(tp._slope_t) if tp._slope_t else np.empty(0)  # one run: the code concatenates too
    slope_s = np.concatenate(tp._slope_s) if tp._slope_s else np.empty(0)
    arrays = {
        "chain.velocity_zi": _floats(st.velocity_zi), "chain.output_zi": _floats(st.output_zi),
        **{f"chain.input_zi.{j}": _floats(z) for j, z in enumerate(st.input_zi)},
        "resampler.scalars": _floats([res.distance_m, res._last_t if has_last else 0.0, res._last_v, res._last_y]),
        "buf.z_m": _floats(tp._buf_z), "buf.t_s": _floats(tp._buf_t), "buf.v_mps": _floats(tp._buf_v),
        "ma_tail_m": _floats(tp._ma_tail), "gps": _floats(tp._gps),
        "slope.t_s": _floats(slope_t), "slope.n_s_per_m": _floats(slope_s),
        "pending_k": np.array(tp._pending_k, dtype=_I8),
        "car.damper.velocity_mps": _floats(car.damper.velocity_mps),
        "car.damper.current_a": _floats(car.damper.current_a),
        "car.damper.force_n": _floats(car.damper.force_table_n),
        **det_arrays,
    }
    return header, arrays


def _jsonable(obj) -> dict:
    """A flat dataclass's fields, tuples as lists (JSON has no tuple; :func:`_dataclass_of` turns them back).

    (Not ``dataclasses.asdict``: its deep copy is a large part of writing a record.)
    """
    out = {}
    for k in obj.__dataclass_fields__:
        v = getattr(obj, k)
        out[k] = list(v) if isinstance(v, tuple) else v
    return out


def _dataclass_of(cls, data, what: str):
    """``cls(**data)`` with list fields as tuples; unknown or missing fields are a :class:`TripStateError`."""
    if not isinstance(data, dict):
        raise TripStateError(f"{what} must be an object, {type(data).__name__} was given")
    names = {f.name for f in fields(cls)}
    unknown = set(data) - names
    if unknown:
        raise TripStateError(f"{what}: unknown field(s) {sorted(unknown)}")
    try:
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})
    except (TypeError, ValueError) as exc:
        raise TripStateError(f"{what}: {exc}") from None


def _array(arrays: dict, name: str, ndim: int, dtype=_F8) -> np.ndarray:
    a = arrays.get(name)
    if a is None:
        raise TripStateError(f"array {name} is missing")
    a = np.asarray(a)
    if a.dtype != dtype or a.ndim != ndim:
        raise TripStateError(f"array {name} must be {ndim}-D {dtype}, {a.ndim}-D {a.dtype} was given")
    return np.array(a)  # a writable copy: the processor appends to and slices its buffers


def _int(header: dict, name: str) -> int:
    v = header.get(name)
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise TripStateError(f"{name} must be a non-negative integer, {v!r} was given")
    return v


def processor_from_state(cls, header: dict, arrays: dict, *, car: QuarterCar | None = None,
                         chain: RoadChain | None = None) -> TripProcessor:
    """The processor a record describes (``cls``: :class:`~estimator.trip.TripProcessor`).

    ``car``: the car the caller expects the trip to continue on; the record's must be that one
    (then it is used, not rebuilt). ``chain``: the chain to continue on (else ``chain_for`` the
    record's car, rate, kind and weights); it must be that one. Raises :class:`TripStateError` (why)
    for a record of another format or version, another car, or one that does not fit the chain.
    """
    if not isinstance(header, dict) or header.get("format") != STATE_FORMAT:
        raise TripStateError("not a trip state record (no roadahead.trip_state header)")
    version = header.get("version")
    if version not in READ_VERSIONS:
        raise TripStateError(f"trip state version {version!r}; this code reads version {STATE_VERSION}"
                             f" (and {', '.join(str(v) for v in READ_VERSIONS if v != STATE_VERSION)})")
    try:
        car = _car(header["car"], arrays, car)
        fs = float(header["sample_rate_hz"])
        observer = header["observer"]
        kind = str(observer["kind"])
        force_measured = header["force_measured"]
    except (KeyError, TypeError, VehicleModelError) as exc:
        raise TripStateError(f"header: {type(exc).__name__}: {exc}") from None
    if not isinstance(force_measured, bool):
        raise TripStateError(f"force_measured must be true or false, {force_measured!r} was given")
    from .trip import ProcessingConfig  # trip imports this module: here, not at the top

    weights = _dataclass_of(ObserverWeights, observer.get("weights"), "observer.weights")
    config = _dataclass_of(ProcessingConfig, header.get("config"), "config")
    if chain is None:
        try:
            chain = chain_for(car, fs, kind=kind, weights=weights)
        except ValueError as exc:  # a rate or kind this code does not build (raised before any synthesis)
            raise TripStateError(f"no chain for this state: {exc}") from None
    elif (chain.car.key() != car.key() or chain.sample_rate_hz != fs or chain.design.kind != kind
          or chain.design.weights.key() != weights.key()):
        raise TripStateError("the chain given is not the one this state ran on (car, rate, observer)")
    tp = cls(car, fs, config, observer=kind, chain=chain, force_measured=force_measured)
    tp.state = _chain_state(chain, header, arrays)
    tp.resampler = _resampler(config, header, arrays)
    tp._buf_z, tp._buf_t, tp._buf_v = (_array(arrays, f"buf.{k}", 1) for k in ("z_m", "t_s", "v_mps"))
    if not tp._buf_z.size == tp._buf_t.size == tp._buf_v.size:
        raise TripStateError("buf.z_m, buf.t_s and buf.v_mps must be of one length")
    tp._ma_tail = _array(arrays, "ma_tail_m", 1)
    tp._gps = _array(arrays, "gps", 2)
    if tp._gps.shape[0] != 4:
        raise TripStateError(f"gps must have 4 rows (t_s, lat, lon, heading_deg), {tp._gps.shape[0]} were given")
    slope_t, slope_s = _array(arrays, "slope.t_s", 1), _array(arrays, "slope.n_s_per_m", 1)
    if slope_t.size != slope_s.size:
        raise TripStateError("slope.t_s and slope.n_s_per_m must be of one length")
    tp._slope_t, tp._slope_s = ([slope_t], [slope_s]) if slope_t.size else ([], [])
    tp._pending_k = [int(k) for k in _array(arrays, "pending_k", 1, _I8)]
    tp.samples, tp._buf_start, tp._next_window = (_int(header, k) for k in ("samples", "buf_start", "next_window"))
    seconds = header.get("seconds", {})
    if isinstance(seconds, dict):
        tp.seconds.update({k: float(v) for k, v in seconds.items() if isinstance(v, (int, float))})
    if tp._detector is not None:
        _detector(tp, header, arrays, version)
    return tp


def _detector(tp: TripProcessor, header: dict, arrays: dict, version) -> None:
    """The event detector's state (version 2), or a fresh detector over the buffered tail (version 1)."""
    det = tp._detector
    assert det is not None
    head = header.get("events")
    # residuals of other statistics' windows (a state written before they changed: no "windows") are not
    # comparable with this detector's: start it afresh over the buffered tail, as for version 1
    if version == 1 or head is None or (isinstance(head, dict) and head.get("windows") != det.window_spec()):
        det.start_at(tp._buf_start)
        if tp._buf_z.size:
            det.feed(tp._buf_z, tp._buf_t, tp._buf_v, tp._gps if tp._gps.shape[1] else None)
        return
    if not isinstance(head, dict):
        raise TripStateError("events must be an object")
    counters = {k: _int(head, k) for k in ("start", "next_stat_block", "r_block0", "med_block0", "next_decide")}
    loaded = {f"events.{k}": _array(arrays, f"events.{k}", 1) for k in ("z_m", "t_s", "v_mps")}
    if not loaded["events.z_m"].size == loaded["events.t_s"].size == loaded["events.v_mps"].size:
        raise TripStateError("events.z_m, events.t_s and events.v_mps must be of one length")
    n_stats = det.n_rows
    loaded["events.residual_m"] = _array(arrays, "events.residual_m", 2)
    loaded["events.block_median_m"] = _array(arrays, "events.block_median_m", 2)
    loaded["events.pending_kind"] = _array(arrays, "events.pending_kind", 1, _I8)
    loaded["events.pending"] = _array(arrays, "events.pending", 2)
    if loaded["events.residual_m"].shape[0] != n_stats or loaded["events.block_median_m"].shape[1] != n_stats:
        raise TripStateError(f"the event statistics must have {n_stats} rows / columns")
    kinds, rows = loaded["events.pending_kind"], loaded["events.pending"]
    if rows.shape != (kinds.size, 9) or np.any((kinds < 0) | (kinds > 2)):
        raise TripStateError("events.pending must be (events, 9) with a kind code 0-2 per event")
    det.load_state(counters, loaded)


def _car(scalars: dict, arrays: dict, expected: QuarterCar | None) -> QuarterCar:
    """The record's quarter car: ``expected`` when it is that car, else built (and validated) from the record."""
    table = [_array(arrays, f"car.damper.{k}", n) for k, n in (("velocity_mps", 1), ("current_a", 1), ("force_n", 2))]
    if expected is None:
        return QuarterCar(**{k: scalars[k] for k in _CAR_SCALARS}, damper=DamperMap(*table))
    d = expected.damper
    if any(float(scalars[k]) != getattr(expected, k) for k in _CAR_SCALARS) or not all(
            np.array_equal(a, b) for a, b in zip(table, (d.velocity_mps, d.current_a, d.force_table_n), strict=False)):
        raise TripStateError("the state is of another car (the vehicle's model is not the one it ran on)")
    return expected


def _chain_state(chain: RoadChain, header: dict, arrays: dict) -> ChainState:
    """The filters' states, each of the shape the chain's sections need (a redesigned chain is refused)."""
    fresh = chain.initial_state()
    n_in = _int(header, "input_paths")
    if n_in != len(fresh.input_zi):
        raise TripStateError(f"{n_in} input paths stored, the chain has {len(fresh.input_zi)}")
    st = ChainState(velocity_zi=_array(arrays, "chain.velocity_zi", 2),
                    input_zi=[_array(arrays, f"chain.input_zi.{j}", 2) for j in range(n_in)],
                    output_zi=_array(arrays, "chain.output_zi", 2),
                    samples_seen=_int(header, "chain_samples_seen"))
    for name, got, want in [("chain.velocity_zi", st.velocity_zi, fresh.velocity_zi),
                            ("chain.output_zi", st.output_zi, fresh.output_zi),
                            *((f"chain.input_zi.{j}", g, w)
                              for j, (g, w) in enumerate(zip(st.input_zi, fresh.input_zi, strict=False)))]:
        if got.shape != want.shape:
            raise TripStateError(f"{name} has shape {got.shape}, the chain's sections need {want.shape}")
    return st


def _resampler(config, header: dict, arrays: dict) -> SpatialResampler:
    scalars = _array(arrays, "resampler.scalars", 1)
    if scalars.size != 4:
        raise TripStateError(f"resampler.scalars must hold 4 numbers, {scalars.size} were given")
    has_last = header.get("resampler_has_last")
    if not isinstance(has_last, bool):
        raise TripStateError(f"resampler_has_last must be true or false, {has_last!r} was given")
    distance, last_t, last_v, last_y = (float(x) for x in scalars)
    return SpatialResampler(config.spacing_m, config.min_speed_mps, distance_m=distance,
                            _last_t=last_t if has_last else None, _last_v=last_v, _last_y=last_y,
                            _next_index=_int(header, "resampler_next_index"))
