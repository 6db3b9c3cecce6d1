#!/usr/bin/env python
"""Ingest throughput of the service over HTTP: accepted and processed samples/s, with in-process baselines.

Run from the repository root::

    .venv/bin/python benchmarks/bench_ingest.py                 # ~1 min
    .venv/bin/python benchmarks/bench_ingest.py --passes 1      # quicker
    .venv/bin/python benchmarks/bench_ingest.py --json /tmp/ingest.json

What is measured, all in one run:

1. The server: ``create_app(Settings(...))`` under uvicorn in a *child process*
   on a free 127.0.0.1 port, SQLite (WAL) in a temporary directory, the
   embedded dispatcher with ``worker_threads=1`` (so one process or thread
   processes and "per core" means something). The child adds one route of its own,
   ``/_bench/threads`` (thread names and native ids), so the CPU time of a
   worker thread can be told apart from the event loop's (read from
   ``/proc/<pid>/task/<tid>/stat``); the worker's child process (the default,
   ``ROADAHEAD_EMBEDDED_WORKER=process``) is counted from ``/proc/<pid>/stat``.
   For ``--thread-worker-cases``, again with the worker in a thread of the
   API process (``ROADAHEAD_EMBEDDED_WORKER=thread``), the baseline. Twice: with the default
   ``ROADAHEAD_DISPATCH_DELAY_S`` (a batch is worked on that long after it
   arrives, so chunks that come meanwhile are claimed with it as one run),
   and, for ``--baseline-cases``, with 0 (every chunk processed as it
   arrives, the baseline: a backlog then mostly goes one chunk at a time,
   as a car uploading while it drives always does). And, for ``--events-off-cases``,
   right after the default server, with ``ROADAHEAD_EVENTS=false`` (no event
   detection, no pass spans, no event pooling: ``Settings.events``): the
   event stage's cost is the ratio of the two (issue 11: at most 10 % more).
2. Input: ``roadahead_sim.fleet.simulate_fleet`` (three cars over the demo route,
   500 Hz, cut into 10 s batches), with a pothole, bump or joint every 60-90 m of
   the route (``roadahead_sim.event_validation.random_features``; ``--no-features``:
   the plain route), so that the event detector has work. For the 4-corner cases FR, RL and RR are
   FL's channels with independent accelerometer noise added (the cost does
   not depend on the content). Each case gets its own trip ids.
3. Upload: ``--clients`` asyncio httpx clients, each posting one trip's
   batches in order (bodies serialised beforehand: the clients cost little),
   plain JSON and gzip (level 6). A warm-up trip per car first, so the
   observers are designed (``chain_for`` cache) before anything is timed.
   * accepted samples/s = samples of the 202 answers / (last 202 - first send)
   * processed samples/s = samples / (newest ``processed_at`` - first send)
   where samples = n_samples x corners. Also per CPU second: the worker
   thread's CPU (processing) and the rest of the server process (accepting:
   event loop and the threads that run the sync dependencies), less the
   road-ahead read model's refresh thread (``roadahead-model``: it rebuilds
   after the worker's commits), whose CPU is a column of its own.
4. Baselines, same run, in this process, one thread: (a) the estimator alone,
   ``TripProcessor.feed`` on the same batches (the per-sample GPS
   interpolation of ``app.batches.processing._run`` done beforehand, not
   timed); (b) ``decode_json`` (orjson, the service's decoder) + ``validate_batch`` alone on the same
   bodies, the standard library's ``json.loads`` beside it
   (and with gunzip for the gzip bodies); (c) the rest of the accept path
   without the database (sha256 + packing the arrays, ``app.batches.arrays``)
   next to ``gzip.compress(level 1)`` of the plain body, the store form before.
   The same with ``ROADAHEAD_EVENTS`` off (``Settings(events=False)``), the
   runs alternating with the default ones, for the event stage's cost.
5. cProfile of the server-side processing path in process: the batches stored
   with ``store_batch`` in a fresh database, then ``process_batch`` on each,
   split into unpacking the stored arrays, estimator
   (``TripProcessor`` construction and ``feed``), of it the event detector
   (``EventDetector.feed`` and ``finish``), trip state (pickle),
   pooling (``pool_windows`` without its database calls), database and ORM
   (every call from app/ code into SQLAlchemy), road events' pooling
   (``_pool_events``: detections and pass spans stored and pooled), other. The accept path
   (``decode_json``, ``validate_batch``, ``store_batch``) is profiled the same way.

Targets (the issues): ingest, accepted and processed, >= 1 M samples/s per core,
decoding included; the event stage adds at most 10 % to processing (issue 11:
worker CPU per sample with events on / off - 1, over HTTP and in process).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
             "VECLIB_MAXIMUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import asyncio
import cProfile
import datetime as _dt
import gzip
import hashlib
import json
import platform
import pstats
import secrets
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))  # benchmarks/, also when imported as a module
from _report import TARGET_EVENTS_EXTRA, Table, cpu_model, verdict  # benchmarks/_report.py

if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
from tests.factories.batches import noisy_corner  # the corners the processing tests add too
from tests.factories.processes import child_pids, free_port, stop_process, wait_until_answering

TARGET_SAMPLES_PER_S = 1e6
CLK_TCK = os.sysconf("SC_CLK_TCK")


# ----------------------------------------------------------------------------- the server (child process)
def serve_main(port: int) -> None:
    """The child: the app from ROADAHEAD_* settings plus /_bench/threads, under uvicorn, until SIGTERM."""
    import threading

    import uvicorn

    from app.main import create_app
    from app.settings import Settings

    api = create_app(Settings())

    @api.get("/_bench/threads", include_in_schema=False)
    def _threads():
        return {"pid": os.getpid(),
                "threads": [{"name": t.name, "native_id": t.native_id} for t in threading.enumerate()]}

    uvicorn.Server(uvicorn.Config(api, host="127.0.0.1", port=port, log_level="warning", access_log=False)).run()


def thread_cpu(pid: int) -> dict[int, float]:
    """CPU seconds (user + system) of every live thread of ``pid``."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as fh:
                parts = fh.read().rsplit(")", 1)[1].split()
            out[int(tid)] = (int(parts[11]) + int(parts[12])) / CLK_TCK
        except (OSError, IndexError, ValueError):
            pass
    return out


def child_cpu(pid: int) -> dict[int, float]:
    """CPU seconds of the live child processes of ``pid`` (worker processes, if a dispatcher uses them)."""
    out = {}
    for kid in child_pids(pid):
        try:
            out[kid] = process_cpu(kid)
        except OSError:  # it exited meanwhile
            pass
    return out


def process_cpu(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as fh:
        parts = fh.read().rsplit(")", 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / CLK_TCK


# ----------------------------------------------------------------------------- helpers
def msps(n: float, seconds: float) -> float:
    return n / seconds / 1e6 if seconds > 0 else float("nan")


# ----------------------------------------------------------------------------- input
@dataclass
class Trip:
    car: str
    trip_id: str
    docs: list[dict]
    bodies: list[bytes] = field(default_factory=list)  # what is sent (plain or gzip)
    plain: list[bytes] = field(default_factory=list)
    samples: list[int] = field(default_factory=list)  # n_samples x corners, per batch


def four_corners(doc: dict, rng) -> dict:
    fl = doc["corners"]["FL"]
    out = dict(doc, corners={"FL": fl})
    for name in ("FR", "RL", "RR"):
        out["corners"][name] = noisy_corner(fl, rng)
    return out


def make_trips(fleet, *, tag: str, corners: int, encoding: str, seed: int) -> list[Trip]:
    import numpy as np

    rng = np.random.default_rng(seed)
    trips = []
    for p in fleet:
        trip_id = f"{tag}-{p.trip_id}"
        tr = Trip(p.car_name, trip_id, [])
        for b in p.batches:
            d = dict(b, trip_id=trip_id,
                     batch_id=str(uuid.uuid5(uuid.NAMESPACE_URL, f"bench-ingest/{trip_id}/{b['seq']}")))
            if corners == 4:
                d = four_corners(d, rng)
            raw = json.dumps(d).encode()
            tr.docs.append(d)
            tr.plain.append(raw)
            tr.bodies.append(gzip.compress(raw, compresslevel=6) if encoding == "gzip" else raw)
            tr.samples.append(len(d["corners"]["FL"]["deflection_m"]) * len(d["corners"]))
        trips.append(tr)
    return trips


def route_features(*, no_features: bool, seed: int) -> list:
    """A pothole, bump or joint every 60-90 m of the demo route (as the accuracy runs place them), or none."""
    if no_features:
        return []
    import numpy as np

    from roadahead_sim.event_validation import random_features
    from roadahead_sim.fleet import DEMO_SECTIONS

    return random_features(np.random.default_rng(seed), sum(length for _cls, length in DEMO_SECTIONS))


# ----------------------------------------------------------------------------- upload
async def upload(base: str, trips: list[Trip], tokens: dict, *, encoding: str, clients: int, deadline: float):
    import httpx

    queue: asyncio.Queue = asyncio.Queue()
    for tr in trips:
        queue.put_nowait(tr)
    log: list[tuple[float, float, int, int]] = []  # (t_send, t_done, status, samples)

    async def client_task(c):
        while not queue.empty():
            tr = queue.get_nowait()
            headers = {"Authorization": f"Bearer {tokens[tr.car]}", "Content-Type": "application/json"}
            if encoding == "gzip":
                headers["Content-Encoding"] = "gzip"
            for body, n in zip(tr.bodies, tr.samples, strict=False):
                if time.time() > deadline:
                    return
                t0 = time.time()
                r = await c.post("/v1/batches", content=body, headers=headers)
                log.append((t0, time.time(), r.status_code, n))
                if r.status_code not in (200, 202):
                    print(f"  upload refused: {r.status_code} {r.text[:200]}", file=sys.stderr)

    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)
    async with httpx.AsyncClient(base_url=base, timeout=120.0, limits=limits) as c:
        await asyncio.gather(*(client_task(c) for _ in range(clients)))
    return log


def wait_done(db_path: Path, trip_ids: list[str], n_batches: int, deadline: float) -> dict:
    """Poll the database (read-only, WAL) until every batch of these trips is done or failed."""
    marks = ",".join("?" * len(trip_ids))
    con = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True, timeout=30)
    try:
        while True:
            rows = dict(con.execute(f"SELECT status, count(*) FROM batches WHERE trip_id IN ({marks}) "
                                    f"GROUP BY status", trip_ids).fetchall())
            finished = rows.get("done", 0) + rows.get("failed", 0)
            if finished >= n_batches or time.time() > deadline:
                break
            time.sleep(0.1)
        # a run's chunks are marked done in one statement: one processed_at (and claim) per run
        last, busy, commits = con.execute(
            f"SELECT max(processed_at), sum(processing_seconds), count(DISTINCT processed_at) FROM batches "
            f"WHERE trip_id IN ({marks}) AND status = 'done'", trip_ids).fetchone()
        # the road events these trips' batches stored (none with ROADAHEAD_EVENTS=false): the detector's work
        detections = con.execute(
            f"SELECT count(*) FROM event_detections WHERE batch_id IN (SELECT batch_id FROM batches "
            f"WHERE trip_id IN ({marks}))", trip_ids).fetchone()[0]
    finally:
        con.close()
    t_last = None
    if last:
        t_last = _dt.datetime.fromisoformat(str(last)).replace(tzinfo=_dt.UTC).timestamp()
    return {"status": rows, "t_last_done": t_last, "busy_s": busy or 0.0, "runs": commits or 0,
            "detections": detections}


# ----------------------------------------------------------------------------- baselines
def prep_inputs(parsed):
    """The per-sample arrays ``app.batches.processing._run`` builds before ``feed``."""
    import numpy as np

    fs = parsed.sample_rate_hz
    t = np.arange(parsed.n_samples) / fs
    g = parsed.gps_t_s
    rad = np.deg2rad(parsed.gps_heading_deg)
    heading = np.rad2deg(np.arctan2(np.interp(t, g, np.sin(rad)), np.interp(t, g, np.cos(rad)))) % 360.0
    return dict(speed_mps=np.interp(t, g, parsed.gps_speed_mps), lat=np.interp(t, g, parsed.gps_lat),
                lon=np.interp(t, g, parsed.gps_lon), heading_deg=heading)


def baseline_estimator(trips: list[Trip], events: bool = True) -> dict:
    from app.contract.validation import validate_batch
    from estimator.trip import ProcessingConfig, TripProcessor
    from roadahead_sim.validation import VALIDATION_CARS

    config = None if events else ProcessingConfig(events=False)

    feed_s, build_s, samples, windows = 0.0, 0.0, 0, 0
    for tr in trips:
        car = VALIDATION_CARS[tr.car]
        tps = {}
        for doc in tr.docs:
            parsed = validate_batch(doc)
            common = prep_inputs(parsed)
            for name, c in parsed.corners.items():
                if name not in tps:
                    t0 = time.perf_counter()
                    tps[name] = TripProcessor(car, parsed.sample_rate_hz, config)
                    build_s += time.perf_counter() - t0
                t0 = time.perf_counter()
                w = tps[name].feed(sprung_accel_mps2=c.sprung_accel_mps2, deflection_m=c.deflection_m,
                                   damper_current_a=c.damper_current_a, damper_force_n=c.damper_force_n, **common)
                feed_s += time.perf_counter() - t0
                samples += c.deflection_m.size
                windows += len(w)
    return {"samples": samples, "feed_s": feed_s, "build_s": build_s, "windows": windows}


def baseline_decode(trips: list[Trip], *, gz: bool, repeats: int = 3) -> dict:
    from app.contract.validation import validate_batch

    bodies = [gzip.compress(b, compresslevel=6) if gz else b for tr in trips for b in tr.plain]
    samples = sum(n for tr in trips for n in tr.samples)
    from app.batches.service import decode_json

    best = {"gunzip_s": float("inf"), "loads_s": float("inf"), "decode_s": float("inf"), "validate_s": float("inf")}
    for _ in range(repeats):
        t_gz = t_loads = t_dec = t_val = 0.0
        for b in bodies:
            t0 = time.perf_counter()
            raw = gzip.decompress(b) if gz else b
            t1 = time.perf_counter()
            json.loads(raw)  # the standard library, for comparison
            t2 = time.perf_counter()
            doc = decode_json(raw)  # the service's decoder (orjson)
            t3 = time.perf_counter()
            validate_batch(doc)
            t4 = time.perf_counter()
            t_gz, t_loads, t_dec, t_val = t_gz + t1 - t0, t_loads + t2 - t1, t_dec + t3 - t2, t_val + t4 - t3
        for k, v in (("gunzip_s", t_gz), ("loads_s", t_loads), ("decode_s", t_dec), ("validate_s", t_val)):
            best[k] = min(best[k], v)
    best["samples"] = samples
    best["bytes"] = sum(len(b) for b in bodies)
    return best


def baseline_store_encode(trips: list[Trip]) -> dict:
    """What storing costs besides the database: sha256 of the body and packing the arrays; and, for
    comparison, gzip.compress(level 1) of the plain body (the store form before packed arrays)."""
    from app.batches.arrays import pack
    from app.contract.validation import validate_batch

    samples = sum(n for tr in trips for n in tr.samples)
    t_pack = t_sha = t_gz = 0.0
    for tr in trips:
        for doc, body in zip(tr.docs, tr.plain, strict=False):
            parsed = validate_batch(doc)
            t0 = time.perf_counter()
            pack(parsed)
            t1 = time.perf_counter()
            hashlib.sha256(body).hexdigest()
            t2 = time.perf_counter()
            gzip.compress(body, compresslevel=1)
            t3 = time.perf_counter()
            t_pack, t_sha, t_gz = t_pack + t1 - t0, t_sha + t2 - t1, t_gz + t3 - t2
    return {"samples": samples, "pack_s": t_pack, "sha_s": t_sha, "gzip_s": t_gz}


# ----------------------------------------------------------------------------- profiles
def _is(key, file_suffix: str, name: str) -> bool:
    return key[0].replace("\\", "/").endswith(file_suffix) and key[2] == name


def _in_app(key) -> bool:
    return "/app/" in key[0].replace("\\", "/") and str(ROOT) in key[0]


def _in_sqlalchemy(key) -> bool:
    return "/sqlalchemy/" in key[0].replace("\\", "/")


def _edge_ct(stats, callee_pred, caller_pred) -> float:
    total = 0.0
    for key, (_cc, _nc, _tt, _ct, callers) in stats.items():
        if callee_pred(key):
            for ckey, edge in callers.items():
                if caller_pred(ckey):
                    total += edge[3]
    return total


def _cum(stats, pred) -> float:
    return sum(v[3] for k, v in stats.items() if pred(k))


def processing_shares(prof: cProfile.Profile) -> tuple[float, list[tuple[str, float]]]:
    st = pstats.Stats(prof).stats
    total = _cum(st, lambda k: _is(k, "app/batches/processing.py", "process_batch"))
    from_run = lambda k: k[0].replace("\\", "/").endswith("app/batches/processing.py")  # noqa: E731 - a key filter
    unpack = _edge_ct(st, lambda k: _is(k, "app/batches/service.py", "load_parsed"), from_run)
    feed = _edge_ct(st, lambda k: _is(k, "estimator/trip.py", "feed")
                    or _is(k, "estimator/trip.py", "flush_windows"), from_run)
    build = _edge_ct(st, lambda k: _is(k, "estimator/trip.py", "__init__"), from_run)
    from_trip = lambda k: k[0].replace("\\", "/").endswith("estimator/trip.py")  # noqa: E731 - a key filter
    detect = _edge_ct(st, lambda k: _is(k, "estimator/events.py", "feed") or _is(k, "estimator/events.py", "finish"),
                      from_trip)
    feed -= detect
    ev_pool = _edge_ct(st, lambda k: _is(k, "app/batches/processing.py", "_pool_events"),
                       lambda k: _is(k, "app/batches/processing.py", "_commit"))
    ev_db = _edge_ct(st, _in_sqlalchemy, lambda k: "/app/events/" in k[0].replace("\\", "/"))
    pickling = _edge_ct(st, lambda k: (k[0] == "~" and ("pickle.loads" in k[2] or "pickle.dumps" in k[2]))
                        or _is(k, "app/batches/trip_state.py", "dump_processor")
                        or _is(k, "app/batches/trip_state.py", "load_processor"), from_run)
    pool_total = _cum(st, lambda k: _is(k, "app/segments/service.py", "pool_windows"))
    # a PoolContext shared by the corners: its prefetch and finish run from _commit, outside pool_windows
    from_commit = lambda k: _is(k, "app/batches/processing.py", "_commit")  # noqa: E731 - a key filter
    pool_total += _edge_ct(st, lambda k: _is(k, "app/segments/service.py", "prefetch")
                           or _is(k, "app/segments/service.py", "finish"), from_commit)
    pool_db = _edge_ct(st, _in_sqlalchemy, lambda k: "/app/segments/" in k[0].replace("\\", "/"))
    db_all = _edge_ct(st, _in_sqlalchemy, _in_app)
    parts = [("stored body: unpack the packed arrays", unpack),
             ("estimator: TripProcessor.feed + flush_windows, no events", feed),
             ("road events: EventDetector.feed + finish", detect),
             ("estimator: TripProcessor() construction", build),
             ("trip state: pickle or record, load + dump", pickling),
             ("pooling (pool_windows without its DB calls)", pool_total - pool_db),
             ("DB + ORM: of it inside pool_windows", pool_db),
             ("road events: _pool_events without its DB calls", ev_pool - ev_db),
             ("DB + ORM: of it inside _pool_events", ev_db),
             ("DB + ORM: the rest (claim, order, commit, ...)", db_all - pool_db - ev_db)]
    parts.append(("other (model load, GPS interpolation, ...)", total - sum(v for _, v in parts)))
    return total, parts


def accept_shares(prof: cProfile.Profile) -> tuple[float, list[tuple[str, float]]]:
    st = pstats.Stats(prof).stats
    total = _cum(st, lambda k: k[2] == "_accept_one")
    from_acc = lambda k: k[2] == "_accept_one"  # noqa: E731 - a key filter
    from_store = lambda k: _is(k, "app/batches/service.py", "store_batch")  # noqa: E731 - a key filter
    gunzip = _edge_ct(st, lambda k: _is(k, "gzip.py", "decompress"), from_acc)
    loads = _edge_ct(st, lambda k: _is(k, "app/batches/service.py", "decode_json")
                     or (k[0] == "~" and "orjson.loads" in k[2]), from_acc)
    validation = _edge_ct(st, lambda k: _is(k, "app/contract/validation.py", "validate_batch"), from_acc)
    sha = _edge_ct(st, lambda k: k[0] == "~" and "sha256" in k[2], from_store)
    packing = _edge_ct(st, lambda k: _is(k, "app/batches/arrays.py", "pack"), from_store)
    db = _edge_ct(st, _in_sqlalchemy, _in_app)
    parts = [("gunzip (gzip bodies)", gunzip), ("JSON decode: decode_json (orjson)", loads),
             ("validation (validate_batch)", validation),
             ("sha256", sha), ("pack arrays (the store form)", packing),
             ("DB + ORM (insert, commit)", db)]
    parts.append(("other", total - sum(v for _, v in parts)))
    return total, parts


class Attribution:
    """Exclusive wall time per category from a few wrapped functions (cheap, unlike cProfile's per-call cost).

    A wrapped call's time goes to its category minus the time of wrapped calls
    inside it, which go to theirs; database calls inside pooling are kept apart.
    """

    def __init__(self):
        self.seconds: dict[str, float] = {}
        self._stack: list[list] = []  # [category, child seconds]
        self._patches: list[tuple] = []

    def wrap(self, category: str, fn):
        def wrapper(*a, **k):
            cat = category
            if cat == "db" and any(c == "pooling" for c, _ in self._stack):
                cat = "db_pool"
            elif cat == "db" and any(c == "event_pooling" for c, _ in self._stack):
                cat = "db_events"
            self._stack.append([cat, 0.0])
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                el = time.perf_counter() - t0
                _c, child = self._stack.pop()
                self.seconds[cat] = self.seconds.get(cat, 0.0) + el - child
                if self._stack:
                    self._stack[-1][1] += el
        wrapper.__wrapped__ = fn
        return wrapper

    def patch(self, obj, name: str, category: str):
        orig = getattr(obj, name)
        self._patches.append((obj, name, orig))
        setattr(obj, name, self.wrap(category, orig))

    def replace(self, obj, name: str, value):
        self._patches.append((obj, name, getattr(obj, name)))
        setattr(obj, name, value)

    def restore(self):
        for obj, name, orig in reversed(self._patches):
            setattr(obj, name, orig)
        self._patches.clear()


class _Shim:
    """A stand-in for a module inside one app module, with some functions wrapped."""

    def __init__(self, module, **wrapped):
        self._module = module
        self.__dict__.update(wrapped)

    def __getattr__(self, name):
        return getattr(self._module, name)


def _instrument(att: Attribution):
    """Wrap the pieces of the accept and processing paths (undone by ``att.restore()``)."""
    import pickle

    from sqlalchemy.orm import Session

    import app.batches.arrays as arrays
    import app.batches.processing as proc
    import app.batches.service as svc
    from estimator.trip import TripProcessor

    att.replace(svc, "hashlib", _Shim(hashlib, sha256=att.wrap("sha256", hashlib.sha256)))
    att.patch(arrays, "pack", "pack")
    att.patch(proc, "load_parsed", "unpack")
    if hasattr(proc, "pickle"):  # the code before issue 9 pickled the trip state
        att.replace(proc, "pickle", _Shim(pickle, loads=att.wrap("pickle", pickle.loads),
                                          dumps=att.wrap("pickle", pickle.dumps)))
    else:  # a versioned record (app.batches.trip_state), imported by processing.py where it is used
        import app.batches.trip_state as trip_state

        att.patch(trip_state, "dump_processor", "pickle")
        att.patch(trip_state, "load_processor", "pickle")
    att.patch(proc, "pool_windows", "pooling")
    import app.segments.service as seg_svc
    if hasattr(seg_svc, "PoolContext"):  # the batch-level pooling context: its prefetch and finish are pooling
        att.patch(seg_svc.PoolContext, "prefetch", "pooling")
        att.patch(seg_svc.PoolContext, "finish", "pooling")
    att.patch(TripProcessor, "feed", "estimator")
    if hasattr(TripProcessor, "flush_windows"):  # a run's windows, computed at its end
        att.patch(TripProcessor, "flush_windows", "estimator")
    att.patch(TripProcessor, "__init__", "estimator_build")
    from estimator.events import EventDetector

    att.patch(EventDetector, "feed", "events")  # inside TripProcessor.feed / finish: apart from the estimator
    att.patch(EventDetector, "finish", "events")
    if hasattr(proc, "_pool_events"):  # road events' detections and pass spans stored and pooled (issue 11)
        att.patch(proc, "_pool_events", "event_pooling")
    for name in ("execute", "scalars", "scalar", "get", "flush", "commit", "rollback", "close"):
        att.patch(Session, name, "db")


def _accept_one(session, vehicle_id, body, gz, att: Attribution | None = None):
    """What ``POST /v1/batches`` does after reading the body (mirrors app.batches.router.post_batch)."""
    import app.batches.service as svc
    from app.contract.validation import validate_batch

    w = (lambda c, f: att.wrap(c, f)) if att else (lambda c, f: f)
    raw = w("gunzip", gzip.decompress)(body) if gz else body
    doc = w("json_loads", getattr(svc.decode_json, "__wrapped__", svc.decode_json))(raw)  # the router's decoder
    parsed = w("validation", validate_batch)(doc)
    return svc.store_batch(session=session, vehicle_id=vehicle_id, raw=raw, parsed=parsed)


PROCESSING_PARTS = [("unpack", "stored body: unpack the packed arrays"),
                    ("estimator", "estimator: TripProcessor.feed + flush_windows, no events"),
                    ("events", "road events: EventDetector.feed + finish"),
                    ("estimator_build", "estimator: TripProcessor() for a new trip"),
                    ("pickle", "trip state: pickle or record, load + dump"),
                    ("pooling", "pooling: pool_windows + PoolContext, no DB"),
                    ("db_pool", "DB: Session calls inside pooling"),
                    ("event_pooling", "road events: _pool_events, no DB"),
                    ("db_events", "DB: Session calls inside _pool_events"),
                    ("db", "DB: the other Session calls (claim, order, commit)"),
                    ("other", "other (model load, GPS interpolation, ORM attributes)")]
ACCEPT_PARTS = [("gunzip", "gunzip (gzip bodies)"), ("json_loads", "JSON decode: decode_json (orjson)"),
                ("validation", "validation (validate_batch)"),
                ("sha256", "sha256"), ("pack", "pack arrays (the store form)"), ("db", "DB (insert, commit)"),
                ("other", "other")]


def _fresh_db(tmp: Path, name: str):
    from app import migrate
    from app.db import Database
    from app.vehicles.service import register_model, register_vehicle
    from roadahead_sim.fleet import car_models

    url = f"sqlite:///{tmp / (name + '.db')}"
    migrate.upgrade(url)
    db = Database(url)
    vehicles = {}
    with db.session() as s:
        for car, body in car_models().items():
            row = register_model(session=s, body=body)
            v, _raw = register_vehicle(session=s, vehicle_model_id=row.id, label=car)
            vehicles[car] = v.id
        s.commit()
    return url, db, vehicles


def runs_in_process(trips: list[Trip], tmp: Path, name: str, repeats: int = 3) -> dict:
    """Processing in this process, one thread, no server: each chunk alone (``run_max_chunks=1``: a car
    uploading as it drives) against runs of up to ``RUN_MAX_CHUNKS`` (a backlog), each with road events on
    (the default) and off (``Settings(events=False)``); the best of ``repeats`` fresh databases each, in thread
    CPU seconds (the worker thread's own, as over HTTP). The four alternate within each repeat, so that a
    shared machine's load falls on them alike."""
    from sqlalchemy import func, select

    from app.batches.models import Batch
    from app.batches.processing import PROCESSORS, RUN_MAX_CHUNKS, process_batch
    from app.events.models import EventDetection
    from app.settings import Settings

    samples = sum(n for tr in trips for n in tr.samples)
    out: dict = {"samples": samples}
    variants = [(label + suffix, run_max, events) for events, suffix in ((True, ""), (False, "_events_off"))
                for label, run_max in (("one_by_one", 1), ("runs", RUN_MAX_CHUNKS))]
    best = {label: float("inf") for label, _r, _e in variants}
    for rep in range(repeats):
        for label, run_max, events in variants:
            url, db, vehicles = _fresh_db(tmp, f"{name}-{label}-{rep}")
            settings = Settings(database_url=url, admin_token=None, broker_url=None, worker_threads=1,
                                chunk_wait_s=0.0, events=events)
            try:
                with db.session() as s:
                    for tr in trips:
                        for raw in tr.plain:
                            _accept_one(s, vehicles[tr.car], raw, False)
                    ids = list(s.scalars(select(Batch.batch_id).order_by(Batch.vehicle_id, Batch.trip_id, Batch.seq)))
                PROCESSORS.clear()
                t0 = time.thread_time()
                for bid in ids:
                    process_batch(db=db, settings=settings, batch_id=bid, run_max_chunks=run_max)
                best[label] = min(best[label], time.thread_time() - t0)
                with db.session() as s:
                    out[f"detections_{label}"] = s.scalar(select(func.count()).select_from(EventDetection))
            finally:
                db.dispose()
    out.update(best)
    out["batches"] = len(ids)
    return out


def profile_in_process(trips: list[Trip], tmp: Path, name: str, *, gz: bool) -> dict:
    """Accept (store) then process the trips in process, twice: timed with wrappers, and under cProfile."""
    from sqlalchemy import select

    from app.batches.models import Batch
    from app.batches.processing import process_batch
    from app.settings import Settings

    samples = sum(n for tr in trips for n in tr.samples)
    out = {"samples": samples}
    for mode in ("timed", "cprofile"):
        url, db, vehicles = _fresh_db(tmp, f"{name}-{mode}")
        settings = Settings(database_url=url, admin_token=None, broker_url=None, worker_threads=1, chunk_wait_s=0.0)
        att = Attribution()
        prof_acc, prof = cProfile.Profile(), cProfile.Profile()
        bodies = [(tr.car, gzip.compress(raw, compresslevel=6) if gz else raw) for tr in trips for raw in tr.plain]
        if mode == "timed":
            _instrument(att)
        try:
            acc_s = 0.0
            with db.session() as s:
                for car, body in bodies:
                    if mode == "timed":
                        t0 = time.perf_counter()
                        att.wrap("other", _accept_one)(s, vehicles[car], body, gz, att)
                        acc_s += time.perf_counter() - t0
                    else:
                        prof_acc.enable()
                        _accept_one(s, vehicles[car], body, gz)
                        prof_acc.disable()
                ids = list(s.scalars(select(Batch.batch_id).where(Batch.trip_id.in_([t.trip_id for t in trips]))
                                     .order_by(Batch.vehicle_id, Batch.trip_id, Batch.seq)))
            acc_seconds = dict(att.seconds)
            att.seconds.clear()
            statuses: dict[str, int] = {}
            proc_s = 0.0
            for bid in ids:
                if mode == "timed":
                    t0 = time.perf_counter()
                    o = att.wrap("other", process_batch)(db=db, settings=settings, batch_id=bid)
                    proc_s += time.perf_counter() - t0
                else:
                    prof.enable()
                    o = process_batch(db=db, settings=settings, batch_id=bid)
                    prof.disable()
                statuses[o.status] = statuses.get(o.status, 0) + 1
        finally:
            att.restore()
            db.dispose()
        out["batches"], out["statuses"] = len(ids), statuses
        if mode == "timed":
            out["timed"] = {"accept_total_s": acc_s, "accept": [(lbl, acc_seconds.get(k, 0.0)) for k, lbl in
                                                                 ACCEPT_PARTS],
                            "processing_total_s": proc_s,
                            "processing": [(lbl, att.seconds.get(k, 0.0)) for k, lbl in PROCESSING_PARTS]}
        else:
            p_total, p_parts = processing_shares(prof)
            a_total, a_parts = accept_shares(prof_acc)
            out["cprofile"] = {"accept_total_s": a_total, "accept": a_parts, "processing_total_s": p_total,
                               "processing": p_parts}
            out["prof"] = prof
    return out


def serve_and_upload(cases, warm_trips, *, tmp: Path, clients: int, dispatch_delay_s: float | None,
                     default_delay_s: float, deadline: float, events: bool = True,
                     embedded_worker: str) -> list[dict]:
    """A server (child process, fresh SQLite) with ``ROADAHEAD_DISPATCH_DELAY_S`` (None: its default),
    ``ROADAHEAD_EVENTS`` (``events``) and ``ROADAHEAD_EMBEDDED_WORKER``, warmed up, then each case uploaded and
    waited for; one row of figures per case."""
    import httpx

    from app import migrate
    from roadahead_sim.fleet import car_models

    tag = (("default" if dispatch_delay_s is None else f"delay{dispatch_delay_s:g}") + ("" if events else "-noevents")
           + f"-{embedded_worker}")
    db_path = tmp / f"server-{tag}.db"
    url = f"sqlite:///{db_path}"
    migrate.upgrade(url)
    admin = secrets.token_hex(16)
    port = free_port()
    env = dict(os.environ, ROADAHEAD_DATABASE_URL=url, ROADAHEAD_ADMIN_TOKEN=admin, ROADAHEAD_WORKER_THREADS="1",
               ROADAHEAD_CHUNK_WAIT_S="60", ROADAHEAD_SWEEP_INTERVAL_S="1")
    env.pop("ROADAHEAD_BROKER_URL", None)
    env.pop("ROADAHEAD_DISPATCH_DELAY_S", None)
    env["ROADAHEAD_EVENTS"] = "true" if events else "false"
    env["ROADAHEAD_EMBEDDED_WORKER"] = embedded_worker
    if dispatch_delay_s is not None:
        env["ROADAHEAD_DISPATCH_DELAY_S"] = str(dispatch_delay_s)
    delay = default_delay_s if dispatch_delay_s is None else dispatch_delay_s
    rows = []
    server = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--serve", str(port)], env=env,
                              cwd=str(ROOT))
    base = f"http://127.0.0.1:{port}"
    try:
        if not wait_until_answering(f"{base}/healthz", server, 30.0, request_timeout_s=1.0):
            raise SystemExit("the server did not start")
        a = {"Authorization": f"Bearer {admin}"}
        tokens = {}
        with httpx.Client(base_url=base, timeout=30.0) as c:
            for name, body in car_models().items():
                mid = c.post("/v1/vehicle-models", json=body, headers=a).raise_for_status().json()["id"]
                tokens[name] = c.post("/v1/vehicles", json={"vehicle_model_id": mid, "label": name},
                                      headers=a).raise_for_status().json()["token"]
        # warm-up: design every car's observer in the server (chain_for cache), not timed
        t0 = time.time()
        asyncio.run(upload(base, warm_trips, tokens, encoding="plain", clients=clients, deadline=deadline))
        w = wait_done(db_path, [t.trip_id for t in warm_trips], sum(len(t.bodies) for t in warm_trips), deadline)
        print(f"server with dispatch delay {delay:g} s, events {'on' if events else 'OFF'}, "
              f"the worker in a {embedded_worker}; "
              f"warm-up (observer design for 3 cars in the server): "
              f"{time.time() - t0:.1f} s, {w['status']}")
        threads = httpx.get(f"{base}/_bench/threads", timeout=5).json()
        worker_tids = {t["native_id"] for t in threads["threads"] if t["name"].startswith("roadahead-worker")}
        sweep_tids = {t["native_id"] for t in threads["threads"] if t["name"].startswith("roadahead-sweep")}
        # the road-ahead read model's refresh thread: it rebuilds after the worker's commits, so its CPU follows
        # the processing runs, not the accepting; counted apart from both
        model_tids = {t["native_id"] for t in threads["threads"] if t["name"].startswith("roadahead-model")}

        for corners, enc, trips in cases:
            if time.time() > deadline - 20:
                print(f"skipping {corners} corner(s) {enc}: time limit")
                continue
            n_batches = sum(len(t.bodies) for t in trips)
            samples = sum(sum(t.samples) for t in trips)
            nbytes = sum(len(b) for t in trips for b in t.bodies)
            cpu0, proc0, kids0 = thread_cpu(server.pid), process_cpu(server.pid), child_cpu(server.pid)
            log = asyncio.run(upload(base, trips, tokens, encoding=enc, clients=clients, deadline=deadline))
            cpu_acc_end = thread_cpu(server.pid)
            proc_acc_end = process_cpu(server.pid)
            done = wait_done(db_path, [t.trip_id for t in trips], n_batches, deadline)
            cpu1, proc1, kids1 = thread_cpu(server.pid), process_cpu(server.pid), child_cpu(server.pid)
            t_first = min(x[0] for x in log)
            ok = [x for x in log if x[2] == 202]
            t_acc = max(x[1] for x in ok) - t_first if ok else float("nan")
            acc_samples = sum(x[3] for x in ok)
            t_proc = (done["t_last_done"] - t_first) if done["t_last_done"] else float("nan")
            worker_cpu = sum(cpu1.get(t, 0) - cpu0.get(t, 0) for t in worker_tids)
            worker_cpu += sum(v - kids0.get(k, 0.0) for k, v in kids1.items())  # worker processes, if any
            sweep_cpu = sum(cpu1.get(t, 0) - cpu0.get(t, 0) for t in sweep_tids)
            model_cpu = sum(cpu1.get(t, 0) - cpu0.get(t, 0) for t in model_tids)
            worker_cpu_acc = sum(cpu_acc_end.get(t, 0) - cpu0.get(t, 0) for t in worker_tids | sweep_tids | model_tids)
            accept_cpu = (proc_acc_end - proc0) - worker_cpu_acc  # event loop + the accepting threads
            lat = sorted(x[1] - x[0] for x in ok)
            row = {"corners": corners, "encoding": enc, "dispatch_delay_s": delay, "events": events,
                   "embedded_worker": embedded_worker,
                   "detections_stored": done["detections"], "batches": n_batches,
                   "samples": samples, "body_mb": nbytes / 1e6, "status_codes": sorted({x[2] for x in log}),
                   "batch_status": done["status"], "accept_wall_s": t_acc, "processed_wall_s": t_proc,
                   "accepted_msps": msps(acc_samples, t_acc), "processed_msps": msps(samples, t_proc),
                   "post_p50_ms": 1e3 * lat[len(lat) // 2] if lat else None,
                   "post_p99_ms": 1e3 * lat[min(len(lat) - 1, int(0.99 * len(lat)))] if lat else None,
                   "server_cpu_s": proc1 - proc0, "accept_cpu_s": accept_cpu, "worker_cpu_s": worker_cpu,
                   "sweep_cpu_s": sweep_cpu, "model_cpu_s": model_cpu,
                   "worker_busy_s": done["busy_s"], "runs": done["runs"],
                   "accept_msps_per_cpu_s": msps(acc_samples, accept_cpu),
                   "processed_msps_per_cpu_s": msps(samples, worker_cpu)}
            rows.append(row)
            print(f"  {corners} corner(s) {enc:5s}, dispatch delay {delay:g} s, events {'on' if events else 'OFF'}, "
                  f"worker {embedded_worker}: "
                  f"{done['detections']} detections stored, {n_batches} batches, "
                  f"{samples / 1e6:.2f} M samples, "
                  f"{nbytes / 1e6:.1f} MB sent; accepted in {t_acc:.2f} s, all processed in {t_proc:.2f} s "
                  f"{done['status']}")
    finally:
        stop_process(server, 15.0)
    return rows


# ----------------------------------------------------------------------------- main
def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--passes", type=int, default=2, help="passes per car (3 cars) of simulate_fleet (2)")
    ap.add_argument("--clients", type=int, default=4, help="concurrent HTTP clients (4)")
    ap.add_argument("--cases", default="1:plain,1:gzip,4:plain,4:gzip", help="corners:encoding, comma separated")
    ap.add_argument("--profile-passes", type=int, default=1,
                    help="passes per car in the cProfile run (1; 0: no profile)")
    ap.add_argument("--time-limit", type=float, default=300.0, help="overall bound in seconds (300)")
    ap.add_argument("--json", type=Path, help="write the figures here")
    ap.add_argument("--keep", action="store_true", help="keep the temporary databases")
    ap.add_argument("--baseline-cases", default="1:plain,4:plain",
                    help="cases run again on a server with ROADAHEAD_DISPATCH_DELAY_S=0 (each chunk processed as it "
                         "arrives), the baseline of the dispatch delay; empty: none")
    ap.add_argument("--events-off-cases", default="1:plain,4:plain",
                    help="cases run again on a server with ROADAHEAD_EVENTS=false (no road events), right after the "
                         "default one: the event stage's cost; empty: none")
    ap.add_argument("--thread-worker-cases", default="1:plain,4:plain",
                    help="cases run again on a server with ROADAHEAD_EMBEDDED_WORKER=thread (the batches processed "
                         "in a thread of the API process), the baseline of the worker processes; empty: none")
    ap.add_argument("--no-features", action="store_true",
                    help="the plain demo route, without potholes, bumps and joints (the detector then has little work)")
    ap.add_argument("--serve", type=int, help=argparse.SUPPRESS)  # internal: the child server on this port
    args = ap.parse_args()
    if args.serve:
        serve_main(args.serve)
        return 0

    t_start = time.time()
    deadline = t_start + args.time_limit
    import numpy as np

    from roadahead_sim.fleet import simulate_fleet

    print(f"bench_ingest: {_dt.datetime.now(_dt.UTC):%Y-%m-%d %H:%M} UTC, {cpu_model()}, "
          f"nproc {os.cpu_count()}, Python {platform.python_version()}, numpy {np.__version__}")
    t0 = time.perf_counter()
    features = route_features(no_features=args.no_features, seed=1)
    fleet, _joins = simulate_fleet(passes_per_car=args.passes, seed=1, features=features)
    warm, _ = simulate_fleet(passes_per_car=1, seed=99, features=features)
    sim_s = time.perf_counter() - t0
    n_b = sum(len(p.batches) for p in fleet)
    n_s = sum(len(b["corners"]["FL"]["deflection_m"]) for p in fleet for b in p.batches)
    print(f"input: {len(fleet)} trips ({args.passes} passes x 3 cars), {n_b} batches of 10 s at 500 Hz, "
          f"{n_s} samples per corner (simulated in {sim_s:.1f} s); {len(features)} road features on the route")

    cases = []
    for i, spec in enumerate(args.cases.split(",")):
        corners, enc = spec.split(":")
        cases.append((int(corners), enc, make_trips(fleet, tag=f"c{i}-{corners}{enc}", corners=int(corners),
                                                    encoding=enc, seed=10 + i)))
    warm_trips = make_trips(warm, tag="warm", corners=1, encoding="plain", seed=5)
    for tr in warm_trips:  # two batches per car are enough to design its observer
        tr.docs, tr.bodies, tr.plain, tr.samples = tr.docs[:2], tr.bodies[:2], tr.plain[:2], tr.samples[:2]

    tmp = Path(tempfile.mkdtemp(prefix="bench-ingest-"))
    results: dict = {"date_utc": f"{_dt.datetime.now(_dt.UTC):%Y-%m-%d %H:%M}", "cpu": cpu_model(),
                     "nproc": os.cpu_count(), "python": platform.python_version(), "cases": []}
    from app.settings import Settings

    default_delay = Settings.model_fields["dispatch_delay_s"].default
    def chosen(spec: str) -> list:
        wanted = {tuple(x.split(":")) for x in spec.split(",") if x.strip()}
        return [c for c in cases if (str(c[0]), c[1]) in wanted]

    worker = Settings.model_fields["embedded_worker"].default
    runs = [(None, True, worker, cases)]  # the server as configured by default
    if args.events_off_cases:  # next to it, the same cases without road events (ROADAHEAD_EVENTS=false)
        runs.append((None, False, worker, chosen(args.events_off_cases)))
    if args.thread_worker_cases and worker != "thread":  # baseline: the worker in a thread of the API process
        runs.append((None, True, "thread", chosen(args.thread_worker_cases)))
        if args.events_off_cases:
            runs.append((None, False, "thread", chosen(args.thread_worker_cases)))
    if args.baseline_cases and default_delay > 0:  # baseline: every chunk dispatched as it arrives
        runs.append((0.0, True, worker, chosen(args.baseline_cases)))
    for delay, events, embedded_worker, run_cases in runs:
        if run_cases:
            results["cases"] += serve_and_upload(run_cases, warm_trips, tmp=tmp, clients=args.clients,
                                                 dispatch_delay_s=delay, default_delay_s=default_delay,
                                                 deadline=deadline, events=events, embedded_worker=embedded_worker)

    # ---- baselines, same run, in this process
    base_trips = {(c, e): trips for c, e, trips in cases}
    b_rows = []
    for corners in sorted({c for c, _e, _t in cases}):
        trips = next(t for (c, _e), t in base_trips.items() if c == corners)
        if time.time() > deadline - 15:
            break
        baseline_estimator(trips[:1])  # warm this process's chain cache (observer design), not timed
        est = baseline_estimator(trips)
        est_off = baseline_estimator(trips, events=False)
        dec_p = baseline_decode(trips, gz=False)
        dec_g = baseline_decode(trips, gz=True)
        enc_ = baseline_store_encode(trips)
        b_rows.append({"corners": corners, "estimator": est, "estimator_events_off": est_off,
                       "decode_plain": dec_p, "decode_gzip": dec_g,
                       "store_encode": enc_})
    results["baselines"] = b_rows

    # ---- chunks one by one against runs, in process
    run_res = []
    for corners in sorted({c for c, _e, _t in cases}):
        if time.time() > deadline - 15:
            break
        trips = next(t for (c, _e), t in base_trips.items() if c == corners)
        r = runs_in_process(trips, tmp, f"runs{corners}")
        r["corners"] = corners
        run_res.append(r)
    results["runs_in_process"] = run_res

    # ---- cProfile of the server-side paths, in process
    prof_res = []
    for corners in sorted({c for c, _e, _t in cases}) if args.profile_passes > 0 else []:
        if time.time() > deadline - 10:
            print("skipping the profile: time limit")
            break
        pf, _ = simulate_fleet(passes_per_car=args.profile_passes, seed=7, features=features)
        trips = make_trips(pf, tag=f"prof{corners}", corners=corners, encoding="plain", seed=3)
        pr = profile_in_process(trips, tmp, f"profile{corners}", gz=False)
        pr["corners"] = corners
        prof_res.append(pr)

    # ---- report
    t = Table("Over HTTP (uvicorn child process, SQLite, worker_threads=1); M samples/s, samples = n x corners",
              ["case", "worker in a", "dispatch delay s", "events (detections stored)", "batches",
               "M samples", "MB sent", "accepted M/s", "processed M/s",
               "accept M/CPU-s", "process M/CPU-s", "chunks a run", "POST p50/p99 ms",
               "server CPU s (loop+accept / worker / read model)"])
    for r in results["cases"]:
        t.add(f"{r['corners']} corner{'s' if r['corners'] > 1 else ''}, {r['encoding']}", r["embedded_worker"],
              f"{r['dispatch_delay_s']:g}" + (" (baseline)" if r["dispatch_delay_s"] == 0 else ""),
              f"{'on' if r['events'] else 'OFF'} ({r['detections_stored']})", r["batches"],
              f"{r['samples'] / 1e6:.2f}", f"{r['body_mb']:.1f}", f"{r['accepted_msps']:.2f}",
              f"{r['processed_msps']:.2f}", f"{r['accept_msps_per_cpu_s']:.2f}",
              f"{r['processed_msps_per_cpu_s']:.2f}", f"{r['batches'] / max(r['runs'], 1):.1f}",
              f"{r['post_p50_ms']:.0f} / {r['post_p99_ms']:.0f}",
              f"{r['accept_cpu_s']:.2f} / {r['worker_cpu_s']:.2f} / {r['model_cpu_s']:.2f}")
    t.show()
    t = Table("Baselines, same run, this process, one thread (M samples/s)",
              ["corners", "(a) TripProcessor.feed", "(a) events off",
               "(b) json.loads (stdlib)", "(b) decode_json (orjson)",
               "(b) validate_batch", "(b) decode + validate", "(b) gunzip + decode + validate", "(c) pack arrays",
               "(c) sha256", "(c) gzip.compress(1), the old store form", "windows"])
    for b in b_rows:
        e, p, g, s = b["estimator"], b["decode_plain"], b["decode_gzip"], b["store_encode"]
        eo = b["estimator_events_off"]
        t.add(b["corners"], f"{msps(e['samples'], e['feed_s']):.2f}", f"{msps(eo['samples'], eo['feed_s']):.2f}",
              f"{msps(p['samples'], p['loads_s']):.2f}",
              f"{msps(p['samples'], p['decode_s']):.2f}",
              f"{msps(p['samples'], p['validate_s']):.1f}",
              f"{msps(p['samples'], p['decode_s'] + p['validate_s']):.2f}",
              f"{msps(g['samples'], g['gunzip_s'] + g['decode_s'] + g['validate_s']):.2f}",
              f"{msps(s['samples'], s['pack_s']):.1f}", f"{msps(s['samples'], s['sha_s']):.1f}",
              f"{msps(s['samples'], s['gzip_s']):.2f}", e["windows"])
    t.show()
    t = Table("Processing in process, one thread, no server (M samples per CPU-second of the thread; best of 3; "
              "events on and off alternating)",
              ["corners", "batches", "each chunk alone (a car uploading as it drives)",
               "runs of up to 16 (a backlog)", "runs / alone", "alone, events off", "runs, events off",
               "events add: alone / runs", "detections stored (on / off)"])
    for r in run_res:
        t.add(r["corners"], r["batches"], f"{msps(r['samples'], r['one_by_one']):.2f}",
              f"{msps(r['samples'], r['runs']):.2f}", f"{r['one_by_one'] / r['runs']:.2f}x",
              f"{msps(r['samples'], r['one_by_one_events_off']):.2f}",
              f"{msps(r['samples'], r['runs_events_off']):.2f}",
              f"{r['one_by_one'] / r['one_by_one_events_off'] - 1:+.1%} / {r['runs'] / r['runs_events_off'] - 1:+.1%}",
              f"{r['detections_one_by_one']} / {r['detections_one_by_one_events_off']}")
    t.show()
    for pr in prof_res:
        for label, key in (("processing: process_batch", "processing"),
                           ("accepting: decode_json + validate_batch + store_batch", "accept")):
            tt, tc = pr["timed"][f"{key}_total_s"], pr["cprofile"][f"{key}_total_s"]
            t = Table(f"{label}, in process, {pr['corners']} corner(s), {pr['batches']} batches, "
                      f"{pr['samples'] / 1e6:.2f} M samples: {tt:.2f} s timed = {msps(pr['samples'], tt):.2f} "
                      f"M samples/s ({tc:.2f} s under cProfile)",
                      ["part", "timed s", "timed share", "cProfile s", "cProfile share"])
            for (name, v), (_n2, vc) in zip(pr["timed"][key], pr["cprofile"][key], strict=False):
                t.add(name, f"{v:.3f}", f"{100 * v / tt:5.1f} %" if tt else "-", f"{vc:.3f}",
                      f"{100 * vc / tc:5.1f} %" if tc else "-")
            t.show()
        print(f"  processing outcomes: {pr['statuses']}")
    if prof_res:
        print("\nTop 15 by own time, processing, "
              f"{prof_res[-1]['corners']} corner(s):")
        pstats.Stats(prof_res[-1]["prof"]).sort_stats("tottime").print_stats(15)
    # "per core": samples per CPU-second of the threads doing the work (accepting: the event loop and the
    # threads of the sync dependencies; processing: the one worker thread); the wall rates, on 2 cores that
    # the two paths share (and one GIL), are printed beside them
    print("\nTargets (>= 1 M samples/s per core, decoding included; per CPU-second of the work's threads):")
    for r in results["cases"]:
        name = f"{r['corners']} corner(s) {r['encoding']}, delay {r['dispatch_delay_s']:g} s, {r['embedded_worker']}"
        print(f"  {name:30s} accepted {r['accept_msps_per_cpu_s']:.2f} M/CPU-s ({r['accepted_msps']:.2f} M/s wall): "
              f"{verdict(r['accept_msps_per_cpu_s'] >= 1.0)}; "
              f"processed {r['processed_msps_per_cpu_s']:.2f} M/CPU-s of the worker ({r['processed_msps']:.2f} M/s "
              f"wall): {verdict(r['processed_msps_per_cpu_s'] >= 1.0)}")
    print(f"\nTarget (issue 11): the event stage adds <= {TARGET_EVENTS_EXTRA:.0%} to processing (worker CPU per "
          f"sample, events on / ROADAHEAD_EVENTS=false - 1):")
    results["events_cost"] = []
    for on in results["cases"]:
        off = next((r for r in results["cases"] if not r["events"] and r["corners"] == on["corners"]
                    and r["encoding"] == on["encoding"] and r["dispatch_delay_s"] == on["dispatch_delay_s"]
                    and r["embedded_worker"] == on["embedded_worker"]), None)
        if not on["events"] or off is None:
            continue
        extra = off["processed_msps_per_cpu_s"] / on["processed_msps_per_cpu_s"] - 1.0
        results["events_cost"].append({"where": f"http, worker {on['embedded_worker']}", "corners": on["corners"],
                                       "encoding": on["encoding"], "extra": extra, "met": extra <= TARGET_EVENTS_EXTRA})
        print(f"  over HTTP, {on['corners']} corner(s) {on['encoding']:5s}, worker {on['embedded_worker']}: processed "
              f"{on['processed_msps_per_cpu_s']:.2f} "
              f"M/CPU-s with events ({on['detections_stored']} detections stored), "
              f"{off['processed_msps_per_cpu_s']:.2f} without: {extra:+.1%} {verdict(extra <= TARGET_EVENTS_EXTRA)}")
    for r in run_res:
        for label, name in (("one_by_one", "each chunk alone"), ("runs", "runs of up to 16")):
            extra = r[label] / r[f"{label}_events_off"] - 1.0
            results["events_cost"].append({"where": f"in process, {name}", "corners": r["corners"], "extra": extra,
                                           "met": extra <= TARGET_EVENTS_EXTRA})
            print(f"  in process, {r['corners']} corner(s), {name:16s}: {msps(r['samples'], r[label]):.2f} M/CPU-s "
                  f"with events, {msps(r['samples'], r[label + '_events_off']):.2f} without: {extra:+.1%} "
                  f"{verdict(extra <= TARGET_EVENTS_EXTRA)}")
    if not args.keep:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"\ntotal time {time.time() - t_start:.0f} s" + (f"; databases kept in {tmp}" if args.keep else ""))
    if args.json:
        for pr in prof_res:
            pr.pop("prof", None)
        results["profiles"] = prof_res
        args.json.write_text(json.dumps(results, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
