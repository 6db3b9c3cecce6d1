"""The service's commands of ``roadahead``: serve, worker, db, admin, reprocess, demo.

Registered on the same Typer app as the estimator's commands (``app.cli``, :func:`register`).
"""

from __future__ import annotations

import json
import os
import secrets
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import typer

from app.cli.common import CliError, guard, needs_simulator

__all__ = ["BatchSummary", "register", "summarize_batches"]

db_app = typer.Typer(help="Database schema (Alembic migrations).", no_args_is_help=True,
                     pretty_exceptions_enable=False)
admin_app = typer.Typer(help="Register vehicle models, vehicles and viewer tokens (directly in the database).",
                        no_args_is_help=True, pretty_exceptions_enable=False)


def register(app: typer.Typer) -> None:
    """Add these commands to ``app`` (the order of ``--help``: commands, then the ``db`` and ``admin`` groups)."""
    app.command()(serve)
    app.command()(worker)
    app.command()(reprocess)
    app.command()(demo)
    app.add_typer(db_app, name="db")
    app.add_typer(admin_app, name="admin")


def _settings():
    from pydantic import ValidationError

    from app.settings import Settings

    try:
        return Settings()
    except ValidationError as exc:
        raise CliError(f"bad ROADAHEAD_ settings: {exc.errors()[0]['msg']}") from None


# --------------------------------------------------------------------------- serve / worker / db


@guard
def serve(host: str = typer.Option("127.0.0.1", help="Address to listen on."),
          port: int = typer.Option(8000, help="Port."),
          migrate: bool = typer.Option(True, "--migrate/--no-migrate", help="Apply pending migrations first."),
          workers: int = typer.Option(1, help="uvicorn worker processes (scaled: with ROADAHEAD_BROKER_URL).")) -> None:
    """Run the API (with its embedded worker, child processes, unless ROADAHEAD_BROKER_URL is set)."""
    import uvicorn

    from app import migrate as mig

    settings = _settings()
    if migrate:
        mig.upgrade(settings.database_url)
    if workers > 1 and settings.embedded:
        raise CliError("--workers > 1 needs ROADAHEAD_BROKER_URL (the embedded worker belongs to one API process)")
    typer.echo(f"roadahead: serving on http://{host}:{port} ({'embedded' if settings.embedded else 'celery'} worker)",
               err=True)
    uvicorn.run("app.main:create_app", factory=True, host=host, port=port, workers=workers, log_level="info")


@guard
def worker(concurrency: int = typer.Option(2, help="Worker processes."),
           loglevel: str = typer.Option("info")) -> None:
    """Run a Celery worker on ROADAHEAD_BROKER_URL (the scaled deployment)."""
    settings = _settings()
    if settings.embedded:
        raise CliError("ROADAHEAD_BROKER_URL is not set: the embedded server runs its own worker")
    from app.worker.celery_app import make_celery

    celery = make_celery(settings)
    celery.worker_main(["worker", f"--loglevel={loglevel}", f"--concurrency={concurrency}"])


@db_app.command("upgrade")
@guard
def db_upgrade(revision: str = typer.Argument("head")) -> None:
    """Apply migrations up to REVISION (default head)."""
    from app import migrate as mig

    settings = _settings()
    mig.upgrade(settings.database_url, revision)
    typer.echo(f"database at {mig.head_revision() if revision == 'head' else revision}")


@db_app.command("downgrade")
@guard
def db_downgrade(revision: str = typer.Argument(..., help="Target revision, e.g. base.")) -> None:
    from app import migrate as mig

    mig.downgrade(_settings().database_url, revision)
    typer.echo(f"database at {revision}")


@db_app.command("current")
@guard
def db_current() -> None:
    from app import migrate as mig
    from app.db import Database

    db = Database(_settings().database_url)
    typer.echo(f"current {mig.current_revision(db.engine)}, head {mig.head_revision()}")


# --------------------------------------------------------------------------- admin


def _db():
    from app.db import Database

    return Database(_settings().database_url)


@admin_app.command("add-model")
@guard
def admin_add_model(model: Path = typer.Argument(..., help="A v1 vehicle-model body (JSON).")) -> None:
    """Register a vehicle model; prints its id."""
    from app.errors import DomainError
    from app.vehicles.service import register_model

    try:
        body = json.loads(model.read_text())
    except (OSError, ValueError) as exc:
        raise CliError(f"{model}: {exc}") from None
    with _db().session() as s:
        try:
            row = register_model(session=s, body=body)
        except DomainError as exc:  # the service's refusal, its detail as the one line
            raise CliError(exc.detail) from None
        typer.echo(row.id)


@admin_app.command("add-vehicle")
@guard
def admin_add_vehicle(model_id: str = typer.Option(..., "--model-id"), label: str = typer.Option("")) -> None:
    """Register a vehicle; prints its id and its token (shown once)."""
    from app.errors import DomainError
    from app.vehicles.service import register_vehicle

    with _db().session() as s:
        try:
            v, raw = register_vehicle(session=s, vehicle_model_id=model_id, label=label)
        except DomainError as exc:  # the service's refusal, its detail as the one line
            raise CliError(exc.detail) from None
        typer.echo(json.dumps({"id": v.id, "token": raw}))


@admin_app.command("add-viewer-token")
@guard
def admin_add_viewer(label: str = typer.Option("")) -> None:
    """Make a viewer token; prints its id and the token (shown once)."""
    from app.vehicles.service import create_viewer_token

    with _db().session() as s:
        row, raw = create_viewer_token(session=s, label=label)
        typer.echo(json.dumps({"id": row.id, "token": raw}))


def _revoke(revoke, **ids: str) -> None:
    """Run a revoking service call (revoke_token, revoke_vehicle) on ``ids``; NotFound becomes a CLI error."""
    from app.errors import DomainError

    with _db().session() as s:
        try:
            revoke(session=s, **ids)
        except DomainError as exc:  # the service's refusal, its detail as the one line
            raise CliError(exc.detail) from None
    typer.echo("revoked")


@admin_app.command("revoke-token")
@guard
def admin_revoke_token(token_id: str) -> None:
    from app.vehicles.service import revoke_token

    _revoke(revoke_token, token_id=token_id)


@admin_app.command("revoke-vehicle")
@guard
def admin_revoke_vehicle(vehicle_id: str) -> None:
    from app.vehicles.service import revoke_vehicle

    _revoke(revoke_vehicle, vehicle_id=vehicle_id)


# --------------------------------------------------------------------------- reprocess


@guard
def reprocess(status: str = typer.Option("failed", help="Which stored batches: failed, queued or stuck."),
              batch_id: list[str] | None = typer.Option(None, "--batch-id", help="Only these batches.")) -> None:
    """Re-run stored batches here, with progress (failed ones after a fix; queued or stuck ones now).

    Batches already ``done`` are never re-run: they are pooled, and pooling twice would count them twice.
    """
    from sqlalchemy import select

    from app.batches.models import Batch
    from app.batches.processing import process_batch
    from app.batches.service import requeue
    from app.processing_context import ProcessingContext

    if status not in ("failed", "queued", "stuck"):
        raise CliError("--status must be failed, queued or stuck")
    settings = _settings()
    db = _db()
    with db.session() as s:
        q = select(Batch.batch_id).where(Batch.status == ("processing" if status == "stuck" else status))
        if batch_id:
            q = q.where(Batch.batch_id.in_(batch_id))
        ids = list(s.scalars(q.order_by(Batch.vehicle_id, Batch.trip_id, Batch.seq)))
        requeue(s, ids)
        s.commit()
    context = ProcessingContext()  # this command's caches, across its batches
    with typer.progressbar(ids, label=f"reprocessing {len(ids)} batch(es)", file=sys.stderr) as bar:
        for bid in bar:  # a trip's chunks queued in a row go as one run: the later ids are then skipped here
            process_batch(db=db, settings=settings.model_copy(update={"chunk_wait_s": 0.0}), batch_id=bid,
                          context=context)
    counts: dict[str, int] = {}
    with db.session() as s:
        for i in range(0, len(ids), 500):
            for st in s.scalars(select(Batch.status).where(Batch.batch_id.in_(ids[i:i + 500]))):
                counts[st] = counts.get(st, 0) + 1
    typer.echo(json.dumps({"batches": len(ids), **counts}))


# --------------------------------------------------------------------------- demo


@dataclass(frozen=True)
class BatchSummary:
    """How a set of batches ended: counts by status and the failures' reasons (most frequent first)."""

    total: int
    by_status: dict[str, int]
    reasons: list[tuple[str, int]]

    @property
    def ok(self) -> bool:
        return self.by_status.get("done", 0) == self.total

    def text(self) -> str:
        counts = ", ".join(f"{n} {status}" for status, n in sorted(self.by_status.items()))
        lines = [f"batches: {self.total} ({counts})"]
        lines += [f"  {n} x {reason}" for reason, n in self.reasons]
        return "\n".join(lines)


def summarize_batches(statuses: list[dict]) -> BatchSummary:
    """Summarize ``GET /v1/batches/{id}`` bodies.

    A batch not done or failed counts as unfinished, with its last error.
    """
    by_status: dict[str, int] = {}
    reasons: dict[str, int] = {}
    for st in statuses:
        raw = st.get("status")
        status = str(raw) if raw in ("done", "failed") else "unfinished"
        by_status[status] = by_status.get(status, 0) + 1
        if status != "done":
            why = st.get("error") or st.get("last_error") or f"still {st.get('status', 'unknown')}"
            why = f"{status}: {why.splitlines()[0][:200]}"
            reasons[why] = reasons.get(why, 0) + 1
    return BatchSummary(len(statuses), by_status, sorted(reasons.items(), key=lambda kv: (-kv[1], kv[0])))


def _wait_http(url: str, timeout_s: float) -> None:
    import httpx

    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        try:
            if httpx.get(url, timeout=1.0).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise CliError(f"the server did not answer at {url} within {timeout_s:g} s")


@guard
def demo(host: str = typer.Option("127.0.0.1"), port: int = typer.Option(8000),
         passes: int = typer.Option(2, help="Passes per car over the route."),
         database: Path = typer.Option(Path("out/demo.db"), help="SQLite file of the demo (made anew)."),
         keep_running: bool = typer.Option(True, "--keep-running/--exit", help="Leave the server running.")) -> None:
    """Start the embedded service with a simulated fleet driven through it over HTTP; print the URLs.

    The route has potholes, bumps and a joint (``roadahead_sim.fleet.DEMO_FEATURES``); the summary lists, per
    placed feature, the event the service found there (or "not found"), and the events found elsewhere.
    """
    import gzip

    import httpx
    import uvicorn

    from app import migrate as mig
    from app.cli.demo_events import PlacedTruth, found_events, match_events
    from app.main import create_app
    from app.settings import Settings

    with needs_simulator("demo"):
        from roadahead_sim.fleet import DEMO_FEATURES, DEMO_SECTIONS, DEMO_START_LAT_LON, car_models, simulate_fleet

    admin = os.environ.get("ROADAHEAD_ADMIN_TOKEN") or secrets.token_urlsafe(24)
    made_admin = "ROADAHEAD_ADMIN_TOKEN" not in os.environ
    database.parent.mkdir(parents=True, exist_ok=True)
    for suffix in ("", "-wal", "-shm"):
        Path(str(database) + suffix).unlink(missing_ok=True)
    url = f"sqlite:///{database.resolve()}"
    mig.upgrade(url)
    settings = Settings(database_url=url, admin_token=admin, broker_url=None, chunk_wait_s=60.0)
    api = create_app(settings)
    server = uvicorn.Server(uvicorn.Config(api, host=host, port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, name="roadahead-demo-server", daemon=True)
    thread.start()
    base = f"http://{host}:{port}"
    _wait_http(f"{base}/healthz", 30.0)
    a = {"Authorization": f"Bearer {admin}"}
    with httpx.Client(base_url=base, timeout=30.0) as c:
        tokens = {}
        for name, body in car_models().items():
            mid = c.post("/v1/vehicle-models", json=body, headers=a).raise_for_status().json()["id"]
            tokens[name] = c.post("/v1/vehicles", json={"vehicle_model_id": mid, "label": name},
                                  headers=a).raise_for_status().json()["token"]
        typer.echo(f"simulating {len(tokens)} cars x {passes} passes over "
                   + ", ".join(f"{c_} {L:g} m" for c_, L in DEMO_SECTIONS), err=True)
        fleet, _joins = simulate_fleet(passes_per_car=passes, features=DEMO_FEATURES)
        batches = [(p.car_name, b) for p in fleet for b in p.batches]
        with typer.progressbar(batches, label="uploading batches", file=sys.stderr) as bar:
            for name, b in bar:
                data = gzip.compress(json.dumps(b).encode(), compresslevel=1)
                r = c.post("/v1/batches", content=data, headers={
                    "Authorization": f"Bearer {tokens[name]}", "Content-Type": "application/json",
                    "Content-Encoding": "gzip"})
                if r.status_code not in (200, 202):
                    raise CliError(f"upload refused: {r.status_code} {r.text[:200]}")
        ids = [(name, b["batch_id"]) for name, b in batches]
        last: dict[str, dict] = {}  # each batch's newest status body
        with typer.progressbar(length=len(ids), label="processing", file=sys.stderr) as bar:
            done: set[str] = set()
            t_end = time.monotonic() + 600
            while len(done) < len(ids) and time.monotonic() < t_end:
                for name, bid in ids:
                    if bid in done:
                        continue
                    st = c.get(f"/v1/batches/{bid}", headers={"Authorization": f"Bearer {tokens[name]}"}).json()
                    last[bid] = st
                    if st["status"] in ("done", "failed"):
                        done.add(bid)
                        bar.update(1)
                time.sleep(0.5)
        viewer = c.post("/v1/tokens", json={"role": "viewer", "label": "demo"}, headers=a).raise_for_status().json()
        v = {"Authorization": f"Bearer {viewer['token']}"}
        fc = c.get("/v1/segments", params={"bbox": "-180,-90,180,90"}, headers=v).json()
        events_fc = c.get("/v1/events", params={"bbox": "-180,-90,180,90", "limit": 10000}, headers=v).json()
    classes: dict[str, int] = {}
    for f in fc["features"]:
        classes[f["properties"]["iso_class"]] = classes.get(f["properties"]["iso_class"], 0) + 1
    typer.echo(f"\n{len(fc['features'])} segments, by class: {dict(sorted(classes.items()))}")
    truth = fleet[0].features if fleet else ()
    placed = [PlacedTruth(t.placed.kind, t.placed.center_m, t.placed.amplitude_m, t.lat, t.lon) for t in truth]
    typer.echo(match_events(placed, found_events(events_fc), DEMO_START_LAT_LON).text())
    if made_admin:
        typer.echo(f"admin token (made for this demo): {admin}")
    typer.echo(f"viewer token: {viewer['token']}")
    import httpx

    map_ok = httpx.get(f"{base}/map", timeout=10.0).status_code == 200
    typer.echo(f"map:  {base}/map#token={viewer['token']}"
               + ("" if map_ok else "  (not installed: run `make`, which runs npm ci for its Leaflet)"))
    typer.echo(f"API:  {base}/docs   segments: {base}/v1/segments?bbox=-180,-90,180,90   "
               f"events: {base}/v1/events?bbox=-180,-90,180,90")
    summary = summarize_batches([last.get(bid, {"status": "unknown"}) for _name, bid in ids])
    typer.echo(summary.text())
    if not summary.ok:  # the demo did not work: say so by the exit status too, and do not keep serving
        server.should_exit = True
        thread.join(10)
        raise typer.Exit(1)
    if keep_running:
        typer.echo("the server keeps running; Ctrl-C stops it", err=True)
        try:
            while thread.is_alive():
                thread.join(1.0)
        except KeyboardInterrupt:
            server.should_exit = True
            thread.join(10)
    else:
        server.should_exit = True
        thread.join(10)
