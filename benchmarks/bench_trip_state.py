"""Trip state: size and store + load time of the record (``RTS1``) against the pickle of the same processor.

The processor: the thesis car at 500 Hz, a class C road at 18 m/s, fed 95 s in 10 s chunks (a
mid-trip state: the spatial tail holds most of a window). Compared, on that one processor:

- ``record``: ``app.batches.trip_state.dump_processor`` / ``load_processor(blob, car=car)`` (what the
  worker does now: the car it expects is given, so the record's is compared, not rebuilt);
- ``npz``: the same header and arrays through ``np.savez`` / ``np.load(allow_pickle=False)`` (the
  alternative the issue named);
- ``pickle``: what 996f69f stored, reproduced here: ``pickle.dumps`` of its ``__getstate__`` dict
  (the chain as its ``(kind, weights)`` spec, the tables left out) and, to load, ``pickle.loads``
  plus its ``__setstate__`` (``chain_for`` from the cache and ``_attach_tables``).

Store + load is timed as the best of 7 repeats of 200 round trips (the chain is cached, as in a
worker). Figures taken on a loaded machine are noisy; the ratios hold better than the times.

    PYTHONPATH=. .venv/bin/python benchmarks/bench_trip_state.py
"""

from __future__ import annotations

import io
import json
import pickle
import timeit

import numpy as np

from app.batches.trip_state import dump_processor, load_processor
from estimator.chain import chain_for
from estimator.trip import TripProcessor
from estimator.vehicle import THESIS_QUARTER_CAR as CAR
from roadahead_sim.drive import simulate_drive
from roadahead_sim.roads import iso8608_road

FS_HZ, CHUNK, REPEAT, NUMBER = 500.0, 5000, 7, 200


def processor() -> TripProcessor:
    chain_for(CAR, FS_HZ, timeout_s=600.0)  # the synthesis is not measured: a generous bound on a loaded machine
    rng = np.random.default_rng(3)
    road = iso8608_road("C", length_m=2000.0, rng=rng)
    d = simulate_drive(CAR, road, speed_mps=18.0, sample_rate_hz=FS_HZ, rng=rng, duration_s=95.0)
    tp = TripProcessor(CAR, FS_HZ)
    for i in range(0, d.n_samples, CHUNK):
        sl = slice(i, i + CHUNK)
        tp.feed(sprung_accel_mps2=d.sprung_accel_mps2[sl], deflection_m=d.deflection_m[sl],
                speed_mps=d.measured_speed_mps[sl], damper_current_a=d.damper_current_a[sl])
    tp.windows = []  # as the worker stores it
    return tp


def old_pickle(tp: TripProcessor) -> bytes:
    """996f69f's ``__getstate__``, then ``pickle.dumps``."""
    state = tp.__dict__.copy()
    for name in ("_plan", "_f_tab", "_h2_tab", "_noise_parts"):
        state.pop(name, None)
    chain = state.pop("chain")
    state["_chain_spec"] = (chain.design.kind, chain.design.weights)
    return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)


def old_unpickle(blob: bytes) -> TripProcessor:
    """``pickle.loads``, then 996f69f's ``__setstate__``."""
    state = pickle.loads(blob)
    kind, weights = state.pop("_chain_spec")
    tp = TripProcessor.__new__(TripProcessor)
    tp.__dict__.update(state)
    tp.chain = chain_for(tp.car, tp.fs, kind=kind, weights=weights)
    tp._attach_tables()
    return tp


def npz_dump(tp: TripProcessor) -> bytes:
    header, arrays = tp.to_state()
    buf = io.BytesIO()
    np.savez(buf, header=np.frombuffer(json.dumps(header).encode(), np.uint8), **arrays)
    return buf.getvalue()


def npz_load(blob: bytes) -> TripProcessor:
    with np.load(io.BytesIO(blob), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    header = json.loads(arrays.pop("header").tobytes())
    return TripProcessor.from_state(header, arrays)


def main() -> None:
    tp = processor()
    ways = {"record (RTS1)": (dump_processor, lambda b: load_processor(b, car=CAR)), "npz": (npz_dump, npz_load),
            "pickle (996f69f)": (old_pickle, old_unpickle)}
    print(f"mid-trip processor: {tp.samples} samples fed, {tp._buf_z.size} grid points buffered")
    print(f"{'format':18} {'bytes':>8} {'store us':>9} {'load us':>9} {'store+load us':>14}")
    for name, (dump, load) in ways.items():
        blob = dump(tp)
        load(blob)  # warm (the chain cache, numpy's imports)
        t_store = min(timeit.repeat(lambda d=dump: d(tp), number=NUMBER, repeat=REPEAT)) / NUMBER * 1e6
        t_load = min(timeit.repeat(lambda f=load, b=blob: f(b), number=NUMBER, repeat=REPEAT)) / NUMBER * 1e6
        print(f"{name:18} {len(blob):8d} {t_store:9.1f} {t_load:9.1f} {t_store + t_load:14.1f}")


if __name__ == "__main__":
    main()
