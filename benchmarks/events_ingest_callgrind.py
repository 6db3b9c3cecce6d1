#!/usr/bin/env python
"""The event stage's share of the worker's processing in instructions (valgrind callgrind): the service side.

Run from the repository root::

    .venv/bin/python benchmarks/events_ingest_callgrind.py              # 3 passes x 3 cars, 1 corner: ~10 min
    .venv/bin/python benchmarks/events_ingest_callgrind.py --passes 2 --corners 4
    .venv/bin/python benchmarks/events_ingest_callgrind.py --pool-delay-s 0 --warm  # each commit pools; warm memos

``bench_ingest.py`` times the worker with events on and off over HTTP and in process; on a shared
machine those times swing by a factor of two between runs a minute apart, more than what is measured.
Instruction counts do not. The input is ``bench_ingest.py``'s profile input (``simulate_fleet`` over the demo
route with a pothole, bump or joint every 60-90 m, ``--passes`` per car, seed 7; ``make_trips``), simulated
once outside valgrind, with a SQLite database in which the three car models are registered (their observers
designed). Each valgrind process copies that database and:

* ``none``: accepts every batch (``POST /v1/batches``' path after the body is read: decode, validate,
  store), then processes a warm-up trip's first two batches per car with events off (the chains made,
  lazy imports), nothing else;
* ``on``: the same, then processes every batch (``app.batches.processing.process_batch``, one at a time
  in trip order, as one worker thread does) with the default settings (events on). All accepted first, the
  input is a backlog: its events are pooled once, by the last commit (``app.batches.event_queue``);
  ``--pool-delay-s 0`` pools after every commit, as a worker that finds nothing else pending does;
* ``off``: the same with ``Settings(events=False)`` (no detection, no pass spans, no event pooling).

So ``on - none`` is the processing with events, ``off - none`` without, and ``(on - off) / (off - none)``
what the event stage adds (issue 11: at most 10 %). ``none`` runs first and last, the smaller kept
(``benchmarks/_callgrind.py``). The detector's memos (``RoadChain.event_responses``) start empty: the
first trips of each car size their events cold, the later ones reuse them, as in a fresh worker.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # benchmarks/
from _callgrind import measure, report_share  # noqa: I001 (first: one thread per library)

import argparse  # noqa: E402
import itertools  # noqa: E402
import os  # noqa: E402
import pickle  # noqa: E402
import shutil  # noqa: E402
import time  # noqa: E402
import uuid  # noqa: E402
from unittest import mock  # noqa: E402


def prepare(args, work: Path) -> None:
    """The trips' bodies (pickled) and a database with the car models and vehicles registered."""
    from bench_ingest import make_trips, route_features

    from roadahead_sim.fleet import simulate_fleet

    features = route_features(no_features=args.no_features, seed=1)
    fleet, _ = simulate_fleet(passes_per_car=args.passes, seed=7, features=features)
    warm, _ = simulate_fleet(passes_per_car=1, seed=99, features=features)
    trips = make_trips(fleet, tag="measured", corners=args.corners, encoding="plain", seed=3)
    warm_trips = make_trips(warm, tag="warm", corners=args.corners, encoding="plain", seed=5)
    vehicles = _template_db(work / "template.db")
    bodies = {"vehicles": vehicles,
              "measured": [(tr.car, raw) for tr in trips for raw in tr.plain],
              "warm": [(tr.car, raw) for tr in warm_trips for raw in tr.plain[:2]],
              "warm_full": [(tr.car, raw) for tr in warm_trips for raw in tr.plain]}
    (work / "bodies.pickle").write_bytes(pickle.dumps(bodies))
    n = sum(len(tr.plain) for tr in trips)
    print(f"input: {len(trips)} trips ({args.passes} passes x 3 cars), {n} batches of 10 s, {args.corners} "
          f"corner(s), {len(features)} road features on the route")


def _template_db(path: Path) -> dict[str, str]:
    """A migrated SQLite file with the three car models registered (observers designed) and one vehicle each,
    with fixed ids (and the models'): a vehicle id goes into every pass id and event id, so random ones would
    change the instructions between invocations (sorts and sets of other strings)."""
    from app import migrate
    from app.db import Database
    from app.vehicles.models import Vehicle
    from app.vehicles.service import register_model
    from roadahead_sim.fleet import car_models

    url = f"sqlite:///{path}"
    migrate.upgrade(url)
    db = Database(url)
    vehicles = {}
    ids = itertools.count(1)
    try:
        with db.session() as s, mock.patch("uuid.uuid4", lambda: uuid.UUID(int=next(ids))):  # (the models' ids)
            for car, body in car_models().items():
                row = register_model(session=s, body=body)
                s.add(Vehicle(id=f"veh-{car}", vehicle_model_id=row.id, label=car))
                vehicles[car] = f"veh-{car}"
            s.commit()
    finally:
        db.dispose()
    return vehicles


def run(mode: str, work: Path, pool_delay_s: float | None = None, warm: bool = False) -> None:
    """What each valgrind process runs (``--run MODE``); ``pool_delay_s``: ``Settings.event_pool_delay_s``
    (None: its default); ``warm``: first, in every mode, the warm-up fleet's whole trips processed with events
    on into a database of their own (the detector's memos on the chains warm, as in a worker that has run a
    while; nothing of them in the measured database)."""
    from bench_ingest import _accept_one
    from sqlalchemy import func, select

    from app.batches.models import Batch
    from app.batches.processing import process_batch
    from app.db import Database
    from app.events.models import EventDetection
    from app.settings import Settings

    bodies = pickle.loads((work / "bodies.pickle").read_bytes())
    db_path = work / f"run-{mode}-{os.getpid()}.db"
    shutil.copyfile(work / "template.db", db_path)
    url = f"sqlite:///{db_path}"
    db = Database(url)
    common: dict = dict(database_url=url, admin_token=None, broker_url=None, worker_threads=1, chunk_wait_s=0.0,
                        max_batch_age_days=36500)
    if pool_delay_s is not None:
        common["event_pool_delay_s"] = pool_delay_s
    if warm:
        _warm_memos(bodies, work, common)
    try:
        with db.session() as s:
            for part in ("warm", "measured"):
                for car, raw in bodies[part]:
                    _accept_one(s, bodies["vehicles"][car], raw, False)
            order = (Batch.vehicle_id, Batch.trip_id, Batch.seq)
            warm_ids = list(s.scalars(select(Batch.batch_id).where(Batch.trip_id.like("warm-%")).order_by(*order)))
            ids = list(s.scalars(select(Batch.batch_id).where(Batch.trip_id.like("measured-%")).order_by(*order)))
        warm_settings = Settings(**common, events=False)
        for bid in warm_ids:
            process_batch(db=db, settings=warm_settings, batch_id=bid)
        if mode != "none":
            settings = Settings(**common, events=mode == "on")
            statuses: dict[str, int] = {}
            cpu0 = time.process_time()
            for bid in ids:
                o = process_batch(db=db, settings=settings, batch_id=bid)
                statuses[o.status] = statuses.get(o.status, 0) + 1
            cpu_s = time.process_time() - cpu0  # read by events_ingest_timed.py
            with db.session() as s:
                n_det = s.scalar(select(func.count()).select_from(EventDetection))
            print(f"{mode}: {len(ids)} batches {statuses}, {n_det} detections stored; processing_cpu_s={cpu_s:.4f}")
    finally:
        db.dispose()


def _warm_memos(bodies: dict, work: Path, common: dict) -> None:
    """The warm-up fleet's whole trips, events on, processed into a copy of the template database."""
    from bench_ingest import _accept_one
    from sqlalchemy import select

    from app.batches.models import Batch
    from app.batches.processing import process_batch
    from app.db import Database
    from app.settings import Settings

    path = work / f"warm-{os.getpid()}.db"
    shutil.copyfile(work / "template.db", path)
    url = f"sqlite:///{path}"
    db = Database(url)
    try:
        with db.session() as s:
            for car, raw in bodies["warm_full"]:
                _accept_one(s, bodies["vehicles"][car], raw, False)
            ids = list(s.scalars(select(Batch.batch_id).order_by(Batch.vehicle_id, Batch.trip_id, Batch.seq)))
        settings = Settings(**dict(common, database_url=url))
        for bid in ids:
            process_batch(db=db, settings=settings, batch_id=bid)
    finally:
        db.dispose()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--passes", type=int, default=3, help="passes per car (3 cars) (3)")
    ap.add_argument("--corners", type=int, choices=(1, 4), default=1, help="corners per batch (1)")
    ap.add_argument("--no-features", action="store_true", help="the route without potholes, bumps, joints")
    ap.add_argument("--pool-delay-s", type=float, default=None,
                    help="ROADAHEAD_EVENT_POOL_DELAY_S (default: the setting's, 30: the input, all accepted first, "
                         "is a backlog, pooled by its last commit; 0: pooled after every commit)")
    ap.add_argument("--warm", action="store_true",
                    help="warm the detector's memos first (the warm-up fleet's whole trips, events on, into a "
                         "database of their own): a worker that has run a while, not a fresh one")
    ap.add_argument("--keep", action="store_true", help="keep the work directory")
    ap.add_argument("--run", choices=("none", "on", "off"), help=argparse.SUPPRESS)  # internal: one valgrind process
    ap.add_argument("--work", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.run:
        run(args.run, args.work, args.pool_delay_s, args.warm)
        return 0
    extra = ([] if args.pool_delay_s is None else ["--pool-delay-s", str(args.pool_delay_s)]) + (
        ["--warm"] if args.warm else [])
    counts = measure(Path(__file__).resolve(), prefix="events-ingest-callgrind-", keep=args.keep,
                     prepare=lambda work: prepare(args, work), extra_args=extra)
    report_share(counts, "processing")
    return 0


if __name__ == "__main__":
    sys.exit(main())
