"""The service commands of the CLI: db, admin, reprocess (against a real SQLite file)."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from app.batches.models import Batch
from app.batches.service import store_batch
from app.cli import app
from app.contract.validation import validate_batch
from app.db import Database
from estimator.vehicle import THESIS_QUARTER_CAR
from roadahead_sim.drive import simulate_drive
from roadahead_sim.roads import iso8608_road
from roadahead_sim.writer import to_batches

runner = CliRunner()


@pytest.fixture
def env(tmp_path, monkeypatch):
    url = f"sqlite:///{tmp_path / 'cli.db'}"
    monkeypatch.setenv("ROADAHEAD_DATABASE_URL", url)
    monkeypatch.delenv("ROADAHEAD_BROKER_URL", raising=False)
    r = runner.invoke(app, ["db", "upgrade"])
    assert r.exit_code == 0, r.output
    return url, tmp_path


def test_admin_commands_register_and_revoke(env):
    url, tmp = env
    model = tmp / "model.json"
    assert runner.invoke(app, ["example-model", str(model)]).exit_code == 0
    r = runner.invoke(app, ["admin", "add-model", str(model)])
    assert r.exit_code == 0, r.output
    model_id = r.output.strip()
    r = runner.invoke(app, ["admin", "add-vehicle", "--model-id", model_id, "--label", "car 1"])
    vehicle = json.loads(r.output)
    assert vehicle["token"].startswith("ra_veh_")
    r = runner.invoke(app, ["admin", "add-viewer-token", "--label", "eng"])
    viewer = json.loads(r.output)
    assert runner.invoke(app, ["admin", "revoke-token", viewer["id"]]).exit_code == 0
    again = runner.invoke(app, ["admin", "revoke-token", viewer["id"]])
    assert again.exit_code == 2 and "not found" in again.output
    r = runner.invoke(app, ["admin", "revoke-vehicle", vehicle["id"]])
    assert r.exit_code == 0 and r.output.strip() == "revoked", r.output
    gone = runner.invoke(app, ["admin", "revoke-vehicle", "no-such-vehicle"])
    assert gone.exit_code == 2 and "not found" in gone.output, gone.output
    bad = runner.invoke(app, ["admin", "add-vehicle", "--model-id", "nope"])
    assert bad.exit_code == 2 and "does not exist" in bad.output


def test_reprocess_runs_failed_batches_to_done(env):
    url, tmp = env
    model = tmp / "model.json"
    runner.invoke(app, ["example-model", str(model)])
    model_id = runner.invoke(app, ["admin", "add-model", str(model)]).output.strip()
    vehicle = json.loads(runner.invoke(app, ["admin", "add-vehicle", "--model-id", model_id]).output)
    rng = np.random.default_rng(2)
    road = iso8608_road("C", length_m=500, rng=rng)
    drive = simulate_drive(THESIS_QUARTER_CAR, road, speed_mps=20, sample_rate_hz=200, rng=rng, duration_s=20)
    db = Database(url)
    ids = []
    with db.session() as s:
        for b in to_batches(drive, 10, "trip-r"):
            raw = json.dumps(b).encode()
            row, created = store_batch(session=s, vehicle_id=vehicle["id"], raw=raw,
                                       parsed=validate_batch(b))
            assert created
            stored = s.get(Batch, row.batch_id)
            stored.status, stored.error = "failed", "simulated earlier failure"
            s.commit()
            ids.append(row.batch_id)
    r = runner.invoke(app, ["reprocess", "--status", "failed"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.output.strip().splitlines()[-1])["done"] == len(ids)
    with db.session() as s:
        assert {s.get(Batch, i).status for i in ids} == {"done"}
        assert all(s.get(Batch, i).error is None for i in ids)
    assert runner.invoke(app, ["reprocess", "--status", "done"]).exit_code == 2  # never re-pool done batches
