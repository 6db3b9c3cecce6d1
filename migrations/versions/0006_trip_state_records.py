"""trip states as versioned records of plain arrays, not pickles (issue 9)

Revision ID: 0006_trip_state_records
Revises: 0005_batch_attempts
Create Date: 2026-12-16

Before this revision ``trip_states.state`` held ``pickle.dumps(TripProcessor)``: whoever could write
the table could run code in every worker, and a change of the classes broke the stored states. From
it, the state is the estimator's record (``estimator.trip_state``, version 1) packed by
``app.batches.trip_state`` (``RTS1``): a JSON header and raw float64 / int64 arrays.

Upgrade: each stored pickle is read ONCE, here, by :class:`_RestrictedUnpickler`: its ``find_class``
gives, for the seven estimator classes such a state holds, an inert stand-in that only records the
attributes (no project code runs, whatever the pickle says), for numpy only the array reconstruction
(``ndarray``, ``dtype``, ``_reconstruct``, ``_frombuffer``), and refuses every other name
(``os.system``, ``builtins.eval``, ...) before anything is called. The attributes are then written
as a version-1 record. A state that cannot be converted (refused, damaged, of an unexpected shape) is
dropped (``state`` set to NULL, the row and its ``next_seq`` kept) with its reason logged: the trip's
next chunk then starts on a fresh state, as after a gap. The migration is self-contained (its own
reader and writer of the version-1 layout: migrations do not import the application, which will change).

Downgrade: drops the states (``state`` set to NULL): the older code then starts each trip's next
chunk on a fresh state (it reads a NULL state as none).
"""
import io
import json
import logging
import pickle
import struct
from collections.abc import Sequence

import numpy as np
import sqlalchemy as sa
from alembic import op

revision: str = "0006_trip_state_records"
down_revision: str | None = "0005_batch_attempts"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

log = logging.getLogger("roadahead.migrations")

#: The estimator classes a stored TripProcessor pickle holds (stood in for, never imported).
_STATE_CLASSES = {
    ("estimator.pipeline", "TripProcessor"), ("estimator.pipeline", "ProcessingConfig"),
    ("estimator.chain", "ChainState"), ("estimator.spatial", "SpatialResampler"),
    ("estimator.vehicle", "QuarterCar"), ("estimator.vehicle", "DamperMap"),
    ("estimator.observer", "ObserverWeights"),
}
#: numpy's array reconstruction (numpy 2 names, and numpy 1's for states pickled under it).
_CORE = getattr(np, "_core", None) or np.core
_NUMPY = {("numpy", "ndarray"): np.ndarray, ("numpy", "dtype"): np.dtype}
for _mod in ("numpy._core", "numpy.core"):
    _NUMPY[(f"{_mod}.multiarray", "_reconstruct")] = _CORE.multiarray._reconstruct
    _NUMPY[(f"{_mod}.numeric", "_frombuffer")] = _CORE.numeric._frombuffer

MAGIC = b"RTS1"
_LEN = struct.Struct("<I")
_CAR_SCALARS = ("sprung_mass_kg", "unsprung_mass_kg", "spring_stiffness_n_per_m", "tire_stiffness_n_per_m")


class _Stand:
    """An object of a pickled estimator class, inert: its class name, constructor arguments and state."""

    qualname = ""

    def __new__(cls, *args):
        obj = object.__new__(cls)
        obj.args, obj.state = args, None
        return obj

    def __setstate__(self, state):
        self.state = state


_STANDS = {key: type(key[1], (_Stand,), {"qualname": ".".join(key)}) for key in _STATE_CLASSES}


class StateRefused(ValueError):
    """A stored state the migration does not convert (the reason is the message)."""


class _RestrictedUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if (module, name) in _STANDS:
            return _STANDS[(module, name)]
        if (module, name) in _NUMPY:
            return _NUMPY[(module, name)]
        raise StateRefused(f"the pickle names {module}.{name}, which a trip state does not hold")


def restricted_loads(blob: bytes):
    """Unpickle ``blob`` with :class:`_RestrictedUnpickler` (any other name refused before it is called)."""
    try:
        return _RestrictedUnpickler(io.BytesIO(blob)).load()
    except StateRefused:
        raise
    except Exception as exc:  # a damaged pickle: any error of the reader
        raise StateRefused(f"unreadable pickle: {type(exc).__name__}: {exc}") from None


def _attrs(obj, qualname: str) -> dict:
    if not isinstance(obj, _Stand) or obj.qualname != qualname or not isinstance(obj.state, (dict, tuple)):
        raise StateRefused(f"expected a {qualname}, found {type(obj).__name__}")
    state = obj.state
    if isinstance(state, tuple):  # (dict, slots) of a class with slots
        state = {k: v for part in state if isinstance(part, dict) for k, v in part.items()}
    return state


def _floats(x, name: str, ndim: int) -> np.ndarray:
    a = np.asarray(x)
    if a.dtype.kind not in "fiu" or a.ndim != ndim:
        raise StateRefused(f"{name}: expected a {ndim}-D numeric array, found {a.ndim}-D {a.dtype}")
    return np.ascontiguousarray(a, dtype="<f8")


def _number(x, name: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise StateRefused(f"{name}: expected a number, found {type(x).__name__}")
    return float(x)


def _count(x, name: str) -> int:
    if isinstance(x, bool) or not isinstance(x, int) or x < 0:
        raise StateRefused(f"{name}: expected a count, found {x!r}")
    return x


def _flag(x, name: str) -> bool:
    if not isinstance(x, bool):
        raise StateRefused(f"{name}: expected true or false, found {type(x).__name__}")
    return x


def _plain(d: dict, name: str) -> dict:
    """A dataclass's fields as JSON (numbers, strings, booleans, lists of numbers)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, tuple):
            v = [_number(x, f"{name}.{k}") for x in v]
        elif not isinstance(v, (bool, int, float, str)):
            raise StateRefused(f"{name}.{k}: unexpected {type(v).__name__}")
        out[str(k)] = v
    return out


def record_of_pickle(blob: bytes) -> bytes:
    """The version-1 record (``RTS1`` bytes) of a TripProcessor pickled by the code before this revision."""
    tp = _attrs(restricted_loads(blob), "estimator.pipeline.TripProcessor")
    try:
        kind, weights = tp["_chain_spec"]
        car = _attrs(tp["car"], "estimator.vehicle.QuarterCar")
        damper = _attrs(car["damper"], "estimator.vehicle.DamperMap")
        chain = _attrs(tp["state"], "estimator.chain.ChainState")
        res = _attrs(tp["resampler"], "estimator.spatial.SpatialResampler")
        config = _attrs(tp["config"], "estimator.pipeline.ProcessingConfig")
        weights = _attrs(weights, "estimator.observer.ObserverWeights")
        has_last = res["_last_t"] is not None
        slope_t = [_floats(a, "_slope_t", 1) for a in tp["_slope_t"]]
        slope_s = [_floats(a, "_slope_s", 1) for a in tp["_slope_s"]]
        header = {
            "format": "roadahead.trip_state", "version": 1,
            "sample_rate_hz": _number(tp["fs"], "fs"), "force_measured": _flag(tp["force_measured"], "force_measured"),
            "observer": {"kind": str(kind), "weights": _plain(weights, "weights")},
            "car": {k: _number(car[k], k) for k in _CAR_SCALARS},
            "config": _plain(config, "config"),
            "samples": _count(tp["samples"], "samples"),
            "chain_samples_seen": _count(chain["samples_seen"], "samples_seen"),
            "buf_start": _count(tp["_buf_start"], "_buf_start"),
            "next_window": _count(tp["_next_window"], "_next_window"),
            "resampler_next_index": _count(res["_next_index"], "_next_index"), "resampler_has_last": has_last,
            "input_paths": len(chain["input_zi"]),
            "seconds": {str(k): _number(v, k) for k, v in tp.get("seconds", {}).items()},
        }
        arrays = {
            "chain.velocity_zi": _floats(chain["velocity_zi"], "velocity_zi", 2),
            "chain.output_zi": _floats(chain["output_zi"], "output_zi", 2),
            **{f"chain.input_zi.{j}": _floats(z, "input_zi", 2) for j, z in enumerate(chain["input_zi"])},
            "resampler.scalars": np.array([_number(res["distance_m"], "distance_m"),
                                           _number(res["_last_t"], "_last_t") if has_last else 0.0,
                                           _number(res["_last_v"], "_last_v"), _number(res["_last_y"], "_last_y")]),
            "buf.z_m": _floats(tp["_buf_z"], "_buf_z", 1), "buf.t_s": _floats(tp["_buf_t"], "_buf_t", 1),
            "buf.v_mps": _floats(tp["_buf_v"], "_buf_v", 1), "ma_tail_m": _floats(tp["_ma_tail"], "_ma_tail", 1),
            "gps": _floats(tp["_gps"], "_gps", 2),
            "slope.t_s": np.concatenate(slope_t) if slope_t else np.empty(0),
            "slope.n_s_per_m": np.concatenate(slope_s) if slope_s else np.empty(0),
            "pending_k": np.array([_count(k, "_pending_k") for k in tp.get("_pending_k", [])], dtype="<i8"),
            "car.damper.velocity_mps": _floats(damper["velocity_mps"], "damper.velocity_mps", 1),
            "car.damper.current_a": _floats(damper["current_a"], "damper.current_a", 1),
            "car.damper.force_n": _floats(damper["force_table_n"], "damper.force_n", 2),
        }
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, StateRefused):
            raise
        raise StateRefused(f"not the state of a TripProcessor: {type(exc).__name__}: {exc}") from None
    laid = [(k, np.ascontiguousarray(a, dtype="<i8" if a.dtype.kind == "i" else "<f8")) for k, a in arrays.items()]
    try:
        head = json.dumps(dict(header, arrays=[[k, a.dtype.str, list(a.shape)] for k, a in laid]),
                          allow_nan=False, separators=(",", ":")).encode()
    except ValueError as exc:  # a NaN or infinite number in the header: not JSON
        raise StateRefused(f"header: {exc}") from None
    return b"".join([MAGIC, _LEN.pack(len(head)), head, *(a.tobytes() for _k, a in laid)])


def upgrade() -> None:
    conn = op.get_bind()
    keys = conn.execute(sa.text("SELECT vehicle_id, trip_id, corner FROM trip_states WHERE state IS NOT NULL")).all()
    converted = dropped = 0
    for vid, tid, corner in keys:  # one blob in memory at a time
        key = {"v": vid, "t": tid, "c": corner}
        blob = bytes(conn.execute(sa.text("SELECT state FROM trip_states WHERE vehicle_id = :v AND trip_id = :t "
                                          "AND corner = :c"), key).scalar())
        if blob[:4] == MAGIC:
            continue  # already a record
        try:
            record = record_of_pickle(blob)
        except StateRefused as exc:
            log.warning("trip state %s/%s/%s dropped (its next chunk starts fresh): %s", vid, tid, corner, exc)
            record = None
            dropped += 1
        else:
            converted += 1
        conn.execute(sa.text("UPDATE trip_states SET state = :s WHERE vehicle_id = :v AND trip_id = :t "
                             "AND corner = :c"), dict(key, s=record))
    log.info("trip states: %d converted to records, %d dropped", converted, dropped)


def downgrade() -> None:
    op.get_bind().execute(sa.text("UPDATE trip_states SET state = NULL WHERE state IS NOT NULL"))
