"""The ``roadahead`` command line (app/cli/), end to end through typer's CliRunner.

A short simulated drive (630 m of class C road at 20 m/s, 500 Hz) is made
once with ``roadahead simulate`` and processed as ``.npz`` and as batch JSON
files; the real profiles come from ``tests/data`` (see its PROVENANCE.md).

Why 630 m and not 600 m: windows are 100 m every 50 m, and a 600 m drive
ends within centimetres of the last window's end, so whether that window
exists depends on the speed signal's noise (wheel speed in the .npz, GPS
speed in the batches) and moves Gd(n0) by 1-3 %. With 630 m both inputs
hold the same ten windows and agree to 0.6 % (seeds 0-5).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from app.cli import app
from estimator.vehicle import VehicleModel

DATA = Path(__file__).resolve().parents[1] / "data"
PROFILE_1 = DATA / "michalsorel-iri" / "profile_1.txt"
WTP46 = DATA / "sayers-wtp46-reference" / "wtp46_test_profile_0.25m.csv"

runner = CliRunner()


def run(*args: str):
    return runner.invoke(app, [str(a) for a in args])


def ok_json(*args: str) -> dict:
    r = run(*args, "--json")
    assert r.exit_code == 0, (r.exit_code, r.stderr, r.exception)
    return json.loads(r.stdout)  # the whole of stdout is one JSON document


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    r = run("example-model", d / "model.json")
    assert r.exit_code == 0, r.stderr
    r = run("simulate", d / "drive.npz", "--class", "C", "--speed-mps", "20", "--sample-rate-hz", "500",
            "--length-m", "630", "--seed", "0", "--batches-dir", d / "batches", "--chunk-s", "10")
    assert r.exit_code == 0, r.stderr
    return d


# --------------------------------------------------------------------------- simulate, example-model


def test_example_model_is_a_valid_v1_body(drive):
    body = json.loads((drive / "model.json").read_text())
    model = VehicleModel.from_dict(body)
    assert model.name == "thesis-quarter-car"
    assert model.front.sprung_mass_kg == pytest.approx(608.7)


def test_simulate_writes_npz_and_batches(drive):
    with np.load(drive / "drive.npz") as z:
        assert float(z["sample_rate_hz"]) == 500.0
        n = z["sprung_accel_mps2"].size
        assert n == z["deflection_m"].size == z["damper_current_a"].size == z["speed_mps"].size
    assert n == pytest.approx(630 / 20 * 500, abs=2)
    files = sorted((drive / "batches").glob("*.json"))
    bodies = [json.loads(f.read_text()) for f in files]
    assert [b["seq"] for b in bodies] == [0, 1, 2, 3]  # 31.5 s in 10 s chunks (a 1.5 s tail)
    assert sum(len(b["corners"]["FL"]["deflection_m"]) for b in bodies) == n


# --------------------------------------------------------------------------- process


def test_process_npz_json(drive):
    out = ok_json("process", "--model", drive / "model.json", drive / "drive.npz")
    iso = out["iso8608"]
    assert iso["iso_class"] == "C"
    assert iso["iso_class_free"] == "C"
    assert 1.7 < iso["waviness"] < 2.3
    assert 0.0 < iso["n_min_cycles_per_m"] < iso["n_max_cycles_per_m"]
    assert math.isfinite(out["iri_m_per_km"])
    assert len(out["windows"]) == 11  # 630 m: windows start every 50 m from 0 to 500 m
    assert {w["iso_class"] for w in out["windows"]} <= {"B", "C", "D"}
    assert out["samples"] == out["input"]["duration_s"] * 500
    assert {"iso_class", "gd_m3", "n_c_cycles_per_m", "complete"} <= set(out["octave_bands"][0])
    assert "total" in out["seconds"]


def test_batches_give_the_same_class_and_gd(drive, tmp_path):
    npz = ok_json("process", "--model", drive / "model.json", drive / "drive.npz")
    batches = ok_json("process", "--model", drive / "model.json", drive / "batches")
    assert batches["input"]["corner"] == "FL" and batches["input"]["axle"] == "front"
    assert batches["iso8608"]["iso_class"] == npz["iso8608"]["iso_class"] == "C"
    assert batches["iso8608"]["gd_n0_m3"] == pytest.approx(npz["iso8608"]["gd_n0_m3"], rel=0.01)
    # One JSON list of the same batches, out of order: exactly the same result.
    bodies = [json.loads(f.read_text()) for f in sorted((drive / "batches").glob("*.json"))]
    (tmp_path / "trip.json").write_text(json.dumps(bodies[::-1]))
    listed = ok_json("process", "--model", drive / "model.json", tmp_path / "trip.json")
    assert listed["iso8608"] == batches["iso8608"]


def test_process_human_summary(drive):
    r = run("process", "--model", drive / "model.json", drive / "drive.npz", "--no-progress")
    assert r.exit_code == 0, r.stderr
    assert "ISO 8608 class      C" in r.stdout
    assert "free-waviness fit" in r.stdout and "IRI" in r.stdout and "timings" in r.stdout


# --------------------------------------------------------------------------- profile analyze


def test_profile_1_both_fits():
    """PROVENANCE.md: a free fit over 0.011-2 cycles/m gives about class B (w ~ 2.8), w = 2 about A.

    The default segment (min(273 m, half the profile) = 272 m) reaches 0.011 cycles/m; the
    figures pinned are the ones measured (tolerances: a few per cent, the fit is deterministic).
    """
    out = ok_json("profile", "analyze", PROFILE_1)
    assert out["length_m"] == pytest.approx(544.0)
    assert out["iri_m_per_km"] == pytest.approx(3.335, abs=0.005)
    iso = out["iso8608"]
    assert iso["iso_class"] == "A"
    assert iso["gd_n0_m3"] == pytest.approx(22.9e-6, rel=0.02)
    assert iso["iso_class_free"] == "B"
    assert iso["waviness"] == pytest.approx(2.87, abs=0.03)
    assert iso["gd_n0_free_m3"] == pytest.approx(100e-6, rel=0.03)


def test_profile_1_short_segments_change_the_free_class():
    # With 50 m segments the band starts at 0.06 cycles/m and the free fit lands in C (w ~ 3.06).
    iso = ok_json("profile", "analyze", PROFILE_1, "--segment-m", "50")["iso8608"]
    assert iso["iso_class"] == "A"
    assert iso["gd_n0_m3"] == pytest.approx(25.1e-6, rel=0.02)
    assert iso["iso_class_free"] == "C"
    assert iso["waviness"] == pytest.approx(3.06, abs=0.02)


def test_wtp46_iri_and_segment_errors():
    r = run("profile", "analyze", WTP46, "--elevation-unit", "mm", "--json")
    assert r.exit_code == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["iri_m_per_km"] == pytest.approx(1.5557, abs=1e-3)
    assert out["iso8608"]["iso_class"] == "A"  # a 20 mm bump on a flat road
    # a segment longer than the profile: no ISO fit, a warning on stderr only
    r = run("profile", "analyze", WTP46, "--elevation-unit", "mm", "--segment-m", "60", "--json")
    assert r.exit_code == 0
    assert json.loads(r.stdout)["iso8608"]["iso_class"] is None and "shorter than one Welch segment" in r.stderr


# --------------------------------------------------------------------------- bad input


def _npz_variant(src: Path, dst: Path, **changes) -> Path:
    with np.load(src) as z:
        data = {k: z[k] for k in z.files}
    for k, v in changes.items():
        if v is None:
            data.pop(k)
        else:
            data[k] = v(data) if callable(v) else v
    np.savez(dst, **data)
    return dst


def _nan_accel(d):
    a = d["sprung_accel_mps2"].copy()
    a[100] = np.nan
    return a


@pytest.fixture(scope="module")
def bad_inputs(drive):
    d = drive / "bad"
    d.mkdir()
    src = drive / "drive.npz"
    (d / "bad.json").write_text("{not json")
    (d / "model_invalid.json").write_text(json.dumps(
        {"name": "x", "axles": {"front": {"sprung_mass_kg": -1.0, "unsprung_mass_kg": 50,
                                          "spring_stiffness_n_per_m": 4e4, "tire_stiffness_n_per_m": 2e5,
                                          "damper": {"velocity_mps": [-1, 1], "current_a": [1, 2],
                                                     "force_n": [[-1, 1], [-2, 2]]}}}}))
    (d / "short.txt").write_text("x_m,elevation_m\n0 0.0\n1 0.001\n2 0.0\n3 0.002\n")
    _npz_variant(src, d / "no_deflection.npz", deflection_m=None)
    _npz_variant(src, d / "unequal.npz", deflection_m=lambda z: z["deflection_m"][:-5])
    _npz_variant(src, d / "nan.npz", sprung_accel_mps2=_nan_accel)
    _npz_variant(src, d / "rate.npz", sample_rate_hz=np.float64(20.0))
    _npz_variant(src, d / "no_damper.npz", damper_current_a=None)
    return d


BAD = {
    "missing model": (["process", "--model", "{d}/nope.json", "{drive}/drive.npz"], "does not exist"),
    "model bad JSON": (["process", "--model", "{d}/bad.json", "{drive}/drive.npz"], "not valid JSON"),
    "invalid model": (["process", "--model", "{d}/model_invalid.json", "{drive}/drive.npz"],
                      "sprung_mass_kg must be positive"),
    "missing input": (["process", "--model", "{drive}/model.json", "{d}/nope.npz"], "does not exist"),
    "batch bad JSON": (["process", "--model", "{drive}/model.json", "{d}/bad.json"], "not valid JSON"),
    "npz missing key": (["process", "--model", "{drive}/model.json", "{d}/no_deflection.npz"], "'deflection_m'"),
    "unequal arrays": (["process", "--model", "{drive}/model.json", "{d}/unequal.npz"], "unequal length"),
    "NaN": (["process", "--model", "{drive}/model.json", "{d}/nan.npz"], "sprung_accel_mps2[100] = nan"),
    "sample rate": (["process", "--model", "{drive}/model.json", "{d}/rate.npz"], "50 to 5000"),
    "no current or force": (["process", "--model", "{drive}/model.json", "{d}/no_damper.npz"],
                            "neither damper_current_a nor damper_force_n"),
    "unknown corner": (["process", "--model", "{drive}/model.json", "{drive}/batches", "--corner", "RR"],
                       "corner RR is missing"),
    "profile too short": (["profile", "analyze", "{d}/short.txt"], "too short"),
    "unknown unit": (["profile", "analyze", "{d}/short.txt", "--elevation-unit", "cm"], "--elevation-unit"),
    "missing profile": (["profile", "analyze", "{d}/nope.txt"], "does not exist"),
    "unknown class": (["simulate", "{d}/x.npz", "--class", "Z"], "--class"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_input_exits_2_with_one_line(case, drive, bad_inputs):
    args, expect = BAD[case]
    r = run(*[a.format(d=bad_inputs, drive=drive) for a in args])
    assert r.exit_code == 2, (r.exit_code, r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("roadahead: error: ") and expect in lines[0], lines[0]
    assert "Traceback" not in r.output and r.stdout == ""
