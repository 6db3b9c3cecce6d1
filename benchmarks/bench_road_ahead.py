#!/usr/bin/env python
"""Road ahead on 10,000 segments over HTTP: latency under an open-loop 200 requests/s, and throughput vs /healthz.

Run from the repository root::

    .venv/bin/python benchmarks/bench_road_ahead.py                  # ~1.5 min
    .venv/bin/python benchmarks/bench_road_ahead.py --rate 200 --duration 20 --connections 16
    .venv/bin/python benchmarks/bench_road_ahead.py --json /tmp/road_ahead.json

What is measured, all on one server in one run:

1. Data: ``--roads`` (100) parallel straight roads running east, 556 m apart
   (farther than the matching radius and the H3 ring searched), each of
   ``--segments-per-road`` (100) segments of about 100 m: 10,000 ``Segment``
   rows inserted with SQLAlchemy (``tests/factories/network.py``, which the
   road-ahead tests use too) into a freshly migrated SQLite database. Each
   has an ISO 8608 class (B to E, changing every ~1 km), Gd(n0), waviness,
   IRI, passes, vehicles, confidence, the band, and ``psd_w``/``psd_wsum`` on the
   pool grid (``POOL_N``, 49 bins; zero outside the band the passes covered).
   Successor links ``k -> k+1`` (counted as the passes), and every 10th segment
   a weaker link to the neighbouring road (a junction the walk must not take).
   Road events (issue 11): ``--events-per-segment`` (2, so 20,000) active
   ``road_events`` rows on each segment's axis, owned by the segment's one atom
   (a ``segment_atoms`` row per segment; ``tests/factories/network.py``
   ``build_events``), inserted as the segments are. The warm-up checks that the
   answers carry them: a sample of answers must list events, each with an
   ``offset_m`` within its segment's offsets.
2. Server: ``uvicorn app.main:create_app --factory`` as one child process on a
   free 127.0.0.1 port (uvloop and httptools when installed, access log off),
   configured through ``ROADAHEAD_*`` variables, embedded worker; a viewer
   token made in the database.
3. Open loop: ``GET /v1/road-ahead`` at ``--rate`` (200/s) for ``--duration``
   (20 s), random positions on the roads (3 m GPS noise, heading 90 +- 5 deg,
   10-30 m/s, ``horizon_m=1000``, placed so that the full horizon is known:
   about 11 segments per answer). The generator is a small asyncio HTTP/1.1
   client in *another process*; requests are sent on schedule whatever the
   answers do (a new keep-alive connection when none is free), and latency is
   counted from the scheduled time (no coordinated omission). Its own lag
   (sent - scheduled) is reported, to show it is not the bottleneck.
4. Closed loop, maximum throughput: ``wrk`` (if installed; a Lua script adds
   the bearer header and picks random road-ahead positions), else the same
   asyncio client with ``--connections`` concurrent connections; first
   ``/healthz``, then ``/v1/road-ahead``, ``--closed-seconds`` (8) each.
5. In process: ``app.roadahead.service.road_ahead`` on the same database
   (no HTTP), its time per call, and a cProfile split (matching, successor
   queries, ``session.get``, the segments' views, the answer's ``ride_hints``, the rest). Then the read
   model the endpoint answers from (``app.roadahead.graph``): its load time, time per call as a dict
   and as the endpoint's JSON body, an idle change check, and how many of 500 answers (``--in-process-queries``,
   1000 by default, bounds all of this part) differ from the
   database walk. Its events: how many it holds, the time to read them all (``graph._read_events``), and
   a refresh after one segment changed (one pooled pass: it re-reads every event, ``refresh_snapshot``).

Targets (the issues): p99 <= 10 ms at 200 requests/s, and road-ahead throughput
>= half of /healthz on the same server; issue 11: both with the 20,000 events.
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
import json
import math
import platform
import pstats
import random
import re
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))  # benchmarks/, also when imported as a module
from _report import Table, cpu_model, verdict  # benchmarks/_report.py

if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
from tests.factories.network import (  # the segment network the road-ahead tests use too
    build_events,
    build_segments,
    make_viewer_token,
    random_queries,
)
from tests.factories.processes import free_port, stop_process, wait_until_answering

TARGET_P99_MS = 10.0
TARGET_RATIO = 0.5


# ----------------------------------------------------------------------------- helpers
def pct(xs: list[float], q: float) -> float:
    if not xs:
        return float("nan")
    xs = sorted(xs)
    return xs[min(len(xs) - 1, max(0, int(math.ceil(q / 100.0 * len(xs))) - 1))]


def query_path(q: dict) -> str:
    return ("/v1/road-ahead?" + "&".join(f"{k}={v}" for k, v in q.items()))


# ----------------------------------------------------------------------------- the load generator (child)
class _Conn:
    def __init__(self, reader, writer):
        self.reader, self.writer = reader, writer
        self.last_used = time.perf_counter()


#: uvicorn closes a keep-alive connection idle for 5 s: the generator drops its own idle ones sooner
IDLE_MAX_S = 3.0


async def _open(host: str, port: int) -> _Conn:
    r, w = await asyncio.open_connection(host, port)
    sock = w.get_extra_info("socket")
    if sock is not None:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return _Conn(r, w)


async def _roundtrip(conn: _Conn, request: bytes) -> tuple[int, int]:
    conn.writer.write(request)
    head = await conn.reader.readuntil(b"\r\n\r\n")
    status = int(head[9:12])
    m = re.search(rb"(?i)\r\ncontent-length:\s*(\d+)", head)
    if m:
        body = await conn.reader.readexactly(int(m.group(1)))
        return status, len(body)
    if re.search(rb"(?i)\r\ntransfer-encoding:\s*chunked", head):
        size = 0
        while True:
            line = await conn.reader.readuntil(b"\r\n")
            n = int(line.strip().split(b";")[0], 16)
            await conn.reader.readexactly(n + 2)
            size += n
            if n == 0:
                return status, size
    raise RuntimeError("a response without a length")


def _requests(cfg: dict) -> list[bytes]:
    hdr = f"Host: {cfg['host']}:{cfg['port']}\r\nAuthorization: Bearer {cfg['token']}\r\n\r\n"
    return [f"GET {p} HTTP/1.1\r\n{hdr}".encode() for p in cfg["paths"]]


async def _open_loop(cfg: dict) -> dict:
    reqs = _requests(cfg)
    rate, duration = cfg["rate"], cfg["duration"]
    n = int(rate * duration)
    idle: list[_Conn] = [await _open(cfg["host"], cfg["port"]) for _ in range(cfg.get("prewarm_connections", 4))]
    lat, svc, lag, statuses, sizes = [], [], [], {}, []
    opened = [len(idle)]
    clock = time.perf_counter  # uvloop's loop.time() has a 1 ms resolution

    inflight = [0]

    async def one(i: int, t_sched: float):
        if inflight[0] >= cfg.get("max_inflight", 1000):  # keep the generator's sockets bounded
            statuses["dropped"] = statuses.get("dropped", 0) + 1
            lat.append(float("inf"))
            return
        inflight[0] += 1
        try:
            await _one(i, t_sched)
        finally:
            inflight[0] -= 1

    async def _one(i: int, t_sched: float):
        conn = None
        while idle:
            conn = idle.pop()
            if clock() - conn.last_used < IDLE_MAX_S:
                break
            conn.writer.close()
            conn = None
        if conn is None:
            conn = await _open(cfg["host"], cfg["port"])
            opened[0] += 1
        t_sent = clock()
        try:
            status, size = await asyncio.wait_for(_roundtrip(conn, reqs[i % len(reqs)]), cfg["timeout_s"])
        except (TimeoutError, OSError, asyncio.IncompleteReadError, RuntimeError, ValueError) as exc:
            kind = "timeout" if isinstance(exc, asyncio.TimeoutError) else "error"
            statuses[kind] = statuses.get(kind, 0) + 1
            lat.append(float("inf"))  # a failure counts as slower than anything in the percentiles
            conn.writer.close()
            return
        t_done = clock()
        conn.last_used = t_done
        idle.append(conn)
        lat.append(t_done - t_sched)
        svc.append(t_done - t_sent)
        lag.append(t_sent - t_sched)
        statuses[str(status)] = statuses.get(str(status), 0) + 1
        sizes.append(size)

    tasks = []
    t0 = clock() + 0.05
    for i in range(n):
        t_sched = t0 + i / rate
        delay = t_sched - clock()
        if delay > 0:
            await asyncio.sleep(delay)
        tasks.append(asyncio.ensure_future(one(i, t_sched)))
    t_last_sched = clock()
    await asyncio.gather(*tasks)
    t_end = clock()
    for c in idle:
        c.writer.close()
    ok = statuses.get("200", 0)
    return {"sent": n, "completed": ok, "statuses": statuses, "wall_s": t_end - t0,
            "schedule_s": t_last_sched - t0, "achieved_rps": ok / (t_end - t0),
            "lat_ms": [x * 1e3 for x in lat], "svc_ms": [x * 1e3 for x in svc], "lag_ms": [x * 1e3 for x in lag],
            "connections_opened": opened[0], "mean_body_bytes": sum(sizes) / len(sizes) if sizes else 0}


async def _closed_loop(cfg: dict) -> dict:
    reqs = _requests(cfg)
    conns = [await _open(cfg["host"], cfg["port"]) for _ in range(cfg["connections"])]
    clock = time.perf_counter  # uvloop's loop.time() has a 1 ms resolution
    t_end = clock() + cfg["duration"]
    lat, statuses = [], {}
    rng = random.Random(1)

    async def worker(conn):
        while clock() < t_end:
            t0 = clock()
            status, _ = await _roundtrip(conn, reqs[rng.randrange(len(reqs))])
            lat.append(clock() - t0)
            statuses[str(status)] = statuses.get(str(status), 0) + 1

    t0 = clock()
    await asyncio.gather(*(worker(c) for c in conns))
    wall = clock() - t0
    for c in conns:
        c.writer.close()
    return {"requests": len(lat), "rps": len(lat) / wall, "statuses": statuses,
            "p50_ms": pct(lat, 50) * 1e3, "p99_ms": pct(lat, 99) * 1e3}


def loadgen_main(cfg_path: str) -> None:
    cfg = json.loads(Path(cfg_path).read_text())
    try:
        import uvloop

        uvloop.install()
    except ImportError:
        pass
    res = asyncio.run(_open_loop(cfg) if cfg["mode"] == "open" else _closed_loop(cfg))
    res["generator_cpu_s"] = time.process_time()  # the whole generator process
    Path(cfg["out"]).write_text(json.dumps(res))


def run_loadgen(cfg: dict, tmp: Path, timeout: float) -> dict:
    cfg_path, out = tmp / f"lg-{cfg['mode']}-{time.monotonic_ns()}.json", tmp / f"lg-out-{time.monotonic_ns()}.json"
    cfg["out"] = str(out)
    cfg_path.write_text(json.dumps(cfg))
    subprocess.run([sys.executable, str(Path(__file__).resolve()), "--loadgen", str(cfg_path)], check=True,
                   timeout=timeout, cwd=str(ROOT))
    return json.loads(out.read_text())


# ----------------------------------------------------------------------------- wrk
WRK_LUA = """
wrk.headers["Authorization"] = "Bearer %(token)s"
local paths = {%(paths)s}
local n = #paths
math.randomseed(%(seed)d)
request = function()
  return wrk.format("GET", paths[math.random(n)])
end
done = function(summary, latency, requests)
  local e = summary.errors
  io.write(string.format(
    'WRKJSON {"requests": %%d, "duration_us": %%d, "status_errors": %%d, "connect": %%d, "read": %%d, ' ..
    '"write": %%d, "timeout": %%d, "p50_us": %%d, "p99_us": %%d, "mean_us": %%f}\\n',
    summary.requests, summary.duration, e.status, e.connect, e.read, e.write, e.timeout,
    latency:percentile(50), latency:percentile(99), latency.mean))
end
"""


def run_wrk(base: str, paths: list[str], token: str, *, connections: int, seconds: float, tmp: Path) -> dict:
    lua = tmp / f"wrk-{time.monotonic_ns()}.lua"
    lua.write_text(WRK_LUA % {"token": token, "paths": ", ".join(json.dumps(p) for p in paths), "seed": 7})
    cmd = ["wrk", "-t1", f"-c{connections}", f"-d{max(1, int(round(seconds)))}s", "--timeout", "10s",
           "-s", str(lua), base + paths[0]]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 30)
    m = re.search(r"WRKJSON (\{.*\})", p.stdout)
    if not m:
        raise RuntimeError(f"wrk gave no summary: {p.stdout[-500:]} {p.stderr[-500:]}")
    d = json.loads(m.group(1))
    d["rps"] = d["requests"] / (d["duration_us"] / 1e6)
    d["p50_ms"], d["p99_ms"] = d["p50_us"] / 1e3, d["p99_us"] / 1e3
    return d


def start_server(env: dict, tmp: Path, log_name: str = "server.log"):
    """``uvicorn app.main:create_app --factory`` on a free loopback port; (process, base URL, port)."""
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "uvicorn", "app.main:create_app", "--factory", "--host",
                             "127.0.0.1", "--port", str(port), "--log-level", "warning", "--no-access-log"],
                            env=env, cwd=str(ROOT), stdout=subprocess.DEVNULL, stderr=open(tmp / log_name, "w"))
    base = f"http://127.0.0.1:{port}"
    if not wait_until_answering(f"{base}/healthz", proc, 30.0, request_timeout_s=1.0):
        stop_process(proc)
        raise SystemExit("the server did not start")
    return proc, base, port


def wait_recovered(base: str, path: str, token: str, *, timeout_s: float) -> bool:
    """After an overload: wait until the server answers both endpoints quickly again."""
    import httpx

    t_end = time.time() + timeout_s
    while time.time() < t_end:
        try:
            t0 = time.perf_counter()
            ok = httpx.get(base + "/healthz", timeout=2).status_code == 200 and httpx.get(
                base + path, headers={"Authorization": f"Bearer {token}"}, timeout=2).status_code == 200
            if ok and time.perf_counter() - t0 < 0.5:
                return True
        except httpx.HTTPError:
            pass
        time.sleep(0.5)
    return False


# ----------------------------------------------------------------------------- in process
def in_process(url: str, queries: list[dict], resolution: int) -> dict:
    from app.db import Database
    from app.roadahead import service

    db = Database(url)
    lens, times = [], []
    with db.session() as s:
        for q in queries[:50]:  # warm the connection and caches
            service.road_ahead(session=s, lat=q["lat"], lon=q["lon"], heading_deg=q["heading_deg"],
                               speed_mps=q["speed_mps"], horizon_m=q["horizon_m"], resolution=resolution)
    for q in queries:
        with db.session() as s:  # a session per request, as the endpoint has
            t0 = time.perf_counter()
            out = service.road_ahead(session=s, lat=q["lat"], lon=q["lon"], heading_deg=q["heading_deg"],
                                     speed_mps=q["speed_mps"], horizon_m=q["horizon_m"], resolution=resolution)
            times.append(time.perf_counter() - t0)
        lens.append(len(out["segments"]))
    prof = cProfile.Profile()
    for q in queries:
        with db.session() as s:
            prof.enable()
            service.road_ahead(session=s, lat=q["lat"], lon=q["lon"], heading_deg=q["heading_deg"],
                               speed_mps=q["speed_mps"], horizon_m=q["horizon_m"], resolution=resolution)
            prof.disable()
    # the read model the endpoint answers from (app.roadahead.graph): load, time per call, same answers
    from app.roadahead.graph import RoadModel

    model = RoadModel(db, refresh_s=3600)
    t0 = time.perf_counter()
    model.refresh()
    load_s = time.perf_counter() - t0
    mtimes, jtimes, mismatches = [], [], 0
    for i, q in enumerate(queries):
        t0 = time.perf_counter()
        got = model.road_ahead(resolution=resolution, **q)
        t1 = time.perf_counter()
        model.road_ahead_json(resolution=resolution, **q)
        jtimes.append(time.perf_counter() - t1)
        mtimes.append(t1 - t0)
        if i < 500:  # (of at most 500: the report names how many)
            with db.session() as s:
                mismatches += got != service.road_ahead_db(session=s, resolution=resolution, **q)
    t0 = time.perf_counter()
    model.refresh()  # a change check that finds nothing (what the 1 s timer costs when idle)
    check_s = time.perf_counter() - t0
    # the events: all of them read (what a refresh does on any change), and a refresh after one pooled pass
    from app.roadahead import graph

    assert model.snap is not None
    n_events = sum(len(v) for v in model.snap.events_by_segment.values())
    with db.engine.connect() as conn:
        t0 = time.perf_counter()
        graph._read_events(conn)  # from scratch, as the first load
        read_events_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        graph._read_events(conn, model.snap.event_rows)  # again, the views of unchanged rows reused (a refresh)
        reread_events_s = time.perf_counter() - t0
    with db.engine.begin() as conn:  # one segment gets a window more, as a pooled pass leaves it
        conn.execute(graph._T.update().where(graph._T.c.segment_id == next(iter(model.snap.by_id)))
                     .values(n_windows=graph._T.c.n_windows + 1))
    before = model.snap
    t0 = time.perf_counter()
    model.refresh()
    change_s = time.perf_counter() - t0
    events_reread = model.snap.events_by_segment is not before.events_by_segment
    db.dispose()
    st = pstats.Stats(prof).stats

    def is_(k, suffix, name):
        return k[0].replace("\\", "/").endswith(suffix) and k[2] == name

    def cum(suffix, name) -> float:
        return sum(v[3] for k, v in st.items() if is_(k, suffix, name))

    from_ra = lambda k: is_(k, "app/roadahead/service.py", "road_ahead")  # noqa: E731 - a key filter
    total = sum(v[3] for k, v in st.items() if from_ra(k))
    view = cum("app/roadahead/walk.py", "segment_view")
    ride = cum("estimator/ride.py", "ride_hints")
    events = cum("app/roadahead/service.py", "events")  # DatabaseSource.events, from inside _answer
    parts = [("matching (h3 ring, candidates query, nearest)", cum("app/roadahead/walk.py", "_nearest")),
             ("successor queries (building and running them)", cum("app/roadahead/service.py", "best_successor")),
             ("session.get(Segment) per step", cum("app/roadahead/service.py", "segment") - view),
             ("segment_view per segment (PSD curve, answer fields)", view),
             ("the answer: ride_hints (one pass)", ride),
             ("the answer: events query per segment (DatabaseSource.events)", events),
             ("the answer: the rest (dicts)", cum("app/roadahead/walk.py", "_answer") - ride - events)]
    parts.append(("other", total - sum(v for _, v in parts)))
    return {"calls": len(queries), "mean_ms": 1e3 * sum(times) / len(times), "p50_ms": 1e3 * pct(times, 50),
            "p99_ms": 1e3 * pct(times, 99), "mean_segments": sum(lens) / len(lens),
            "empty": sum(1 for n in lens if n == 0), "profile_total_s": total, "profile": parts, "prof": prof,
            "model": {"load_s": load_s, "idle_check_ms": 1e3 * check_s, "mean_ms": 1e3 * sum(mtimes) / len(mtimes),
                      "p99_ms": 1e3 * pct(mtimes, 99), "json_mean_ms": 1e3 * sum(jtimes) / len(jtimes),
                      "json_p99_ms": 1e3 * pct(jtimes, 99), "mismatches_of_500": mismatches,
                      "compared": min(500, len(queries)),
                      "events": n_events, "read_events_ms": 1e3 * read_events_s,
                      "reread_events_ms": 1e3 * reread_events_s,
                      "refresh_one_segment_ms": 1e3 * change_s, "refresh_rereads_events": events_reread}}


# ----------------------------------------------------------------------------- main
def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--roads", type=int, default=100)
    ap.add_argument("--segments-per-road", type=int, default=100)
    ap.add_argument("--events-per-segment", type=int, default=2,
                    help="active road events on each segment (2: 20,000 on the 10,000 segments; 0: none)")
    ap.add_argument("--rate", type=float, default=200.0, help="open-loop requests/s (200)")
    ap.add_argument("--duration", type=float, default=20.0, help="open-loop seconds (20)")
    ap.add_argument("--connections", type=int, default=16, help="closed-loop concurrent connections (16)")
    ap.add_argument("--closed-seconds", type=float, default=8.0, help="closed-loop seconds per endpoint (8)")
    ap.add_argument("--request-timeout", type=float, default=5.0,
                    help="open loop: a request unanswered after this many seconds is a failure (5)")
    ap.add_argument("--no-wrk", action="store_true", help="use the asyncio client for the closed loop too")
    ap.add_argument("--in-process-queries", type=int, default=1000,
                    help="queries of the in-process part (1000); the comparison with the database walk takes at "
                         "most 500 of them")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="write the figures here")
    ap.add_argument("--keep", action="store_true", help="keep the temporary database")
    ap.add_argument("--loadgen", help=argparse.SUPPRESS)  # internal: run the load generator from this config
    args = ap.parse_args()
    if args.loadgen:
        loadgen_main(args.loadgen)
        return 0

    t_start = time.time()
    import httpx

    from app import migrate

    load0 = os.getloadavg()
    print(f"bench_road_ahead: {_dt.datetime.now(_dt.UTC):%Y-%m-%d %H:%M} UTC, {cpu_model()}, "
          f"nproc {os.cpu_count()}, Python {platform.python_version()}, load average {load0[0]:.2f}")
    tmp = Path(tempfile.mkdtemp(prefix="bench-road-ahead-"))
    db_path = tmp / "segments.db"
    url = f"sqlite:///{db_path}"
    migrate.upgrade(url)
    built = build_segments(url, roads=args.roads, per_road=args.segments_per_road, seed=args.seed)
    events = build_events(url, per_segment=args.events_per_segment, seed=args.seed + 2)
    token = make_viewer_token(url)
    print(f"data: {built['segments']} segments ({args.roads} roads x {args.segments_per_road}), {built['links']} "
          f"links, psd lists of {built['bins']} bins, built in {built['seconds']:.1f} s; {events['events']} active "
          f"road events on {events['atoms']} atoms, in {events['seconds']:.1f} s; "
          f"database {db_path.stat().st_size / 1e6:.1f} MB")
    queries = random_queries(2000, roads=args.roads, per_road=args.segments_per_road, seed=args.seed + 1)
    paths = [query_path(q) for q in queries]

    env = dict(os.environ, ROADAHEAD_DATABASE_URL=url, ROADAHEAD_ADMIN_TOKEN=secrets.token_hex(16))
    env.pop("ROADAHEAD_BROKER_URL", None)
    res: dict = {"date_utc": f"{_dt.datetime.now(_dt.UTC):%Y-%m-%d %H:%M}", "cpu": cpu_model(),
                 "nproc": os.cpu_count(), "python": platform.python_version(), "load_average_start": load0,
                 "data": dict(built, events=events["events"], atoms=events["atoms"])}
    have_wrk = shutil.which("wrk") is not None and not args.no_wrk
    server = None
    try:
        server, base, port = start_server(env, tmp)
        # check the answers and warm the server up
        seg_counts, ev_counts, misplaced = [], [], 0
        with httpx.Client(base_url=base, headers={"Authorization": f"Bearer {token}"}, timeout=10) as c:
            for p in paths[:200]:
                r = c.get(p)
                r.raise_for_status()
                segs = r.json()["segments"]
                seg_counts.append(len(segs))
                ev_counts.append(sum(len(sg["events"]) for sg in segs))
                misplaced += sum(1 for sg in segs for e in sg["events"]
                                 if not sg["offset_start_m"] <= e["offset_m"] <= sg["offset_end_m"])
            sample = c.get(paths[0]).json()
        res["answer"] = {"mean_segments": sum(seg_counts) / len(seg_counts),
                         "empty": sum(1 for n in seg_counts if n == 0),
                         "last_offset_end_m": sample["segments"][-1]["offset_end_m"] if sample["segments"] else None,
                         "mean_events": sum(ev_counts) / len(ev_counts),
                         "with_events": sum(1 for n in ev_counts if n), "events_outside_their_segment": misplaced}
        print(f"answers: {res['answer']['mean_segments']:.1f} segments and {res['answer']['mean_events']:.1f} "
              f"events on average over 200 warm-up requests, {res['answer']['empty']} empty, "
              f"{res['answer']['with_events']} with events; e.g. the last ends at "
              f"{res['answer']['last_offset_end_m']} m")
        if events["events"] and (not res["answer"]["with_events"] or misplaced):
            raise SystemExit(f"the answers do not carry the events seeded: {res['answer']['with_events']} of 200 "
                             f"list any, {misplaced} outside their segment's offsets")

        cfg = {"host": "127.0.0.1", "port": port, "token": token, "paths": paths}
        op = run_loadgen(dict(cfg, mode="open", rate=args.rate, duration=args.duration,
                              timeout_s=args.request_timeout), tmp, timeout=args.duration + args.request_timeout + 60)
        res["open_loop"] = {k: v for k, v in op.items() if not k.endswith("_ms")}
        for key in ("lat_ms", "svc_ms", "lag_ms"):
            res["open_loop"][key] = {f"p{q}": pct(op[key], q) for q in (50, 90, 95, 99, 99.9)}
            res["open_loop"][key]["max"] = max(op[key]) if op[key] else float("nan")
        print(f"open loop: {op['completed']}/{op['sent']} answered 200 at {op['achieved_rps']:.1f} req/s, "
              f"statuses {op['statuses']}, {op['connections_opened']} connections")
        res["restarted_after_open_loop"] = False
        if not wait_recovered(base, paths[0], token, timeout_s=15):
            print("  the server did not recover within 15 s: restarting it for the closed-loop part")
            stop_process(server)
            server, base, port = start_server(env, tmp, log_name="server-2.log")
            res["restarted_after_open_loop"] = True
            with httpx.Client(base_url=base, headers={"Authorization": f"Bearer {token}"}, timeout=10) as c:
                for p in paths[:200]:
                    c.get(p).raise_for_status()
        closed = {}
        for name, plist in (("healthz", ["/healthz"]), ("road-ahead", paths)):
            if have_wrk:
                closed[name] = run_wrk(base, plist, token, connections=args.connections, seconds=args.closed_seconds,
                                       tmp=tmp)
                closed[name]["tool"] = "wrk -t1"
            else:
                closed[name] = run_loadgen(dict(cfg, port=port, paths=plist, mode="closed",
                                                connections=args.connections, duration=args.closed_seconds), tmp,
                                           timeout=args.closed_seconds + 60)
                closed[name]["tool"] = "asyncio client"
            print(f"closed loop {name}: {closed[name]['rps']:.0f} req/s ({closed[name]['tool']}, "
                  f"{args.connections} connections)")
        res["closed_loop"] = closed
    finally:
        if server is not None:
            stop_process(server)

    log_text = "".join(f.read_text(errors="replace") for f in sorted(tmp.glob("server*.log")))
    errors = re.findall(r"^(\w+(?:\.\w+)*(?:Error|Exception)\b.*)$", log_text, flags=re.M)
    res["server_errors"] = {"asgi_exceptions": log_text.count("Exception in ASGI application"),
                            "kinds": sorted({e.split(":")[0] for e in errors}),
                            "last": errors[-1][:200] if errors else None}
    if res["server_errors"]["asgi_exceptions"]:
        print(f"server: {res['server_errors']['asgi_exceptions']} requests failed with an exception, e.g. "
              f"{res['server_errors']['last']}")
    ip = in_process(url, queries[:args.in_process_queries], resolution=10)
    prof = ip.pop("prof")
    res["in_process"] = ip
    res["load_average_end"] = os.getloadavg()

    # ---- report
    o = res["open_loop"]
    t = Table(f"Open loop: GET /v1/road-ahead at {args.rate:g} req/s for {args.duration:g} s, horizon 1000 m, "
              f"{built['segments']} segments (ms)", ["", "p50", "p90", "p95", "p99", "p99.9", "max"])
    for key, label in (("lat_ms", "latency from the scheduled time"), ("svc_ms", "latency from the send"),
                       ("lag_ms", "generator lag (sent - scheduled)")):
        d = o[key]
        t.add(label, *(f"{d[f'p{q}']:.2f}" for q in (50, 90, 95, 99, 99.9)), f"{d['max']:.2f}")
    t.show()
    print(f"  achieved {o['achieved_rps']:.1f} req/s ({o['completed']} of {o['sent']} answered, statuses "
          f"{o['statuses']}), generator CPU {o['generator_cpu_s']:.2f} s for {o['wall_s']:.1f} s, "
          f"mean answer {o['mean_body_bytes'] / 1e3:.1f} kB")
    c = res["closed_loop"]
    t = Table(f"Closed loop, {args.connections} connections, {args.closed_seconds:g} s each, same server",
              ["endpoint", "tool", "req/s", "p50 ms", "p99 ms", "errors"])
    for name in ("healthz", "road-ahead"):
        d = c[name]
        errs = d.get("status_errors", 0) + d.get("connect", 0) + d.get("read", 0) + d.get("timeout", 0) \
            if "status_errors" in d else sum(v for k, v in d["statuses"].items() if k != "200")
        t.add(name, d["tool"], f"{d['rps']:.0f}", f"{d['p50_ms']:.2f}", f"{d['p99_ms']:.2f}", errs)
    t.show()
    ratio = c["road-ahead"]["rps"] / c["healthz"]["rps"] if c["healthz"]["rps"] > 0 else float("nan")
    print(f"  road-ahead / healthz = {ratio:.2f}")
    t = Table(f"In process: service.road_ahead, {ip['calls']} calls, a session each (no HTTP): mean "
              f"{ip['mean_ms']:.2f} ms, p50 {ip['p50_ms']:.2f}, p99 {ip['p99_ms']:.2f}; "
              f"{ip['mean_segments']:.1f} segments per answer", ["part (cProfile)", "seconds", "share"])
    for name, v in ip["profile"]:
        t.add(name, f"{v:.3f}", f"{100 * v / ip['profile_total_s']:5.1f} %")
    t.show()
    m = ip["model"]
    print(f"\n  read model (app.roadahead.graph, what the endpoint answers from): loaded in {m['load_s']:.2f} s, "
          f"{m['mean_ms']:.3f} ms per call (p99 {m['p99_ms']:.3f}), as the JSON body {m['json_mean_ms']:.3f} ms "
          f"(p99 {m['json_p99_ms']:.3f}), idle change check {m['idle_check_ms']:.2f} ms; "
          f"answers differing from the database walk: {m['mismatches_of_500']} of {m['compared']}")
    print(f"  its events: {m['events']} held; all read in {m['read_events_ms']:.1f} ms (graph._read_events), "
          f"{m['reread_events_ms']:.1f} ms again with the views of unchanged rows reused; a "
          f"refresh after one segment changed (one pooled pass) {m['refresh_one_segment_ms']:.1f} ms, "
          f"{'re-reading every event' if m['refresh_rereads_events'] else 'keeping the events'}")
    print("\n  top 12 by own time:")
    pstats.Stats(prof).sort_stats("tottime").print_stats(12)
    p99 = o["lat_ms"]["p99"]
    met_rate = o["achieved_rps"] >= 0.97 * args.rate
    print("Targets:")
    print(f"  with {built['segments']} segments and {res['data']['events']} active road events")
    print(f"  p99 at {args.rate:g} req/s: {p99:.2f} ms (<= {TARGET_P99_MS:g} ms, rate achieved "
          f"{o['achieved_rps']:.1f}): {verdict(p99 <= TARGET_P99_MS and met_rate)}")
    print(f"  road-ahead throughput {c['road-ahead']['rps']:.0f} req/s vs /healthz {c['healthz']['rps']:.0f} "
          f"req/s = {ratio:.2f} (>= {TARGET_RATIO}): {verdict(ratio >= TARGET_RATIO)}")
    la = res["load_average_end"]
    print(f"  load average at the end {la[0]:.2f} (nproc {os.cpu_count()}); total time {time.time() - t_start:.0f} s")
    res["targets"] = {"p99_ms": p99, "p99_met": p99 <= TARGET_P99_MS and met_rate, "ratio": ratio,
                      "ratio_met": ratio >= TARGET_RATIO}
    if args.json:
        args.json.write_text(json.dumps(res, indent=2, default=str))
    if not args.keep:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
