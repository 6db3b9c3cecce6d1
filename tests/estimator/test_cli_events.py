"""``roadahead process`` and ``roadahead profile analyze`` print road events (issue 11)."""

from __future__ import annotations

import json

import numpy as np
from typer.testing import CliRunner

from app.cli import app
from estimator.vehicle import THESIS_QUARTER_CAR as CAR
from roadahead_sim.drive import simulate_drive
from roadahead_sim.features import Feature, place_features
from roadahead_sim.roads import iso8608_road
from roadahead_sim.writer import to_npz

runner = CliRunner()


def _run(*args):
    return runner.invoke(app, [str(a) for a in args])


def test_process_prints_the_drive_events(tmp_path):
    rng = np.random.default_rng(3)
    road, truth = place_features(iso8608_road("B", length_m=400.0, rng=rng),
                                 [Feature("pothole", 150.0, 0.06, 1.0), Feature("bump", 260.0, 0.05, 2.0)])
    d = simulate_drive(CAR, road, speed_mps=15.0, sample_rate_hz=500.0, rng=rng, duration_s=25.0)
    path = tmp_path / "drive.npz"
    to_npz(d, path)
    model = tmp_path / "model.json"
    assert _run("example-model", model).exit_code == 0
    r = _run("process", "--model", model, path, "--json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    ev = out["events"]
    assert [e["kind"] for e in ev] == ["pothole", "bump"]
    assert [e["severity"] for e in ev] == ["high", "medium"]
    for e, t in zip(ev, truth, strict=True):
        assert abs(e["distance_m"] + d.distance_m[0] - t.center_m) < 0.5
    text = _run("process", "--model", model, path)
    assert text.exit_code == 0 and "road events         2" in text.stdout and "pothole" in text.stdout


def test_profile_analyze_prints_the_profile_events(tmp_path):
    road, truth = place_features(iso8608_road("A", length_m=300.0, rng=8),
                                 [Feature("pothole", 100.0, 0.03, 0.7), Feature("joint", 200.0, 0.02)],
                                 tyre_radius_m=None)
    path = tmp_path / "p.csv"
    np.savetxt(path, np.column_stack((road.distance_m, road.elevation_m * 1e3)), delimiter=",")
    r = _run("profile", "analyze", path, "--elevation-unit", "mm", "--json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    assert [e["kind"] for e in out["events"]] == ["pothole", "joint"]
    assert "no chain correction" in out["events_note"]
    assert abs(out["events"][0]["amplitude_m"] - 0.03) < 0.006
    text = _run("profile", "analyze", path, "--elevation-unit", "mm")
    assert "road events         2" in text.stdout and "no chain correction" in text.stdout
