"""``roadahead process`` on an .npz streams it (memory-mapped members, 60 s chunks) and gives what the
in-memory path gives: the whole drive read with ``numpy.load`` and fed to ``TripProcessor`` in the 10 s
chunks of a car's batches (what the command did before, and what the service does).

Tolerance: classes, counts and window positions equal; numbers to 1e-5 relative. The chain's filter
state carried across a different set of cuts rounds differently at the last bits, and the free-waviness
root (brentq, xtol 1e-10) turns that into a few 1e-6 at most: 4e-6 worst over the 2878 windows of a
2 h drive at 1 kHz (benchmarks/README.md, "The offline tool").
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from app.cli import app
from estimator.events import severity
from estimator.pipeline import process_drive
from estimator.vehicle import THESIS_QUARTER_CAR
from roadahead_sim.drive import simulate_drive
from roadahead_sim.roads import iso8608_road
from roadahead_sim.writer import to_npz

REL = 1e-5
FS_HZ = 500.0


@pytest.fixture(scope="module")
def drive_npz(tmp_path_factory):
    d = tmp_path_factory.mktemp("stream")
    road = iso8608_road("C", length_m=3200.0, rng=np.random.default_rng(3))
    drv = simulate_drive(THESIS_QUARTER_CAR, road, speed_mps=20.0, sample_rate_hz=FS_HZ,
                         rng=np.random.default_rng(4))
    with open(d / "drive.npz", "wb") as f:
        to_npz(drv, f)
    r = CliRunner().invoke(app, ["example-model", str(d / "model.json")])
    assert r.exit_code == 0, r.stderr
    return d


def _close(got, want, path=""):
    if isinstance(want, dict):
        assert set(got) == set(want), path
        for k in want:
            _close(got[k], want[k], f"{path}.{k}")
    elif isinstance(want, list):
        assert len(got) == len(want), path
        for i, (g, w) in enumerate(zip(got, want, strict=False)):
            _close(g, w, f"{path}[{i}]")
    elif isinstance(want, float) and isinstance(got, float):
        assert got == pytest.approx(want, rel=REL, abs=1e-300), path
    else:
        assert got == want, path


def test_process_npz_equals_the_in_memory_10s_chunk_path(drive_npz):
    r = CliRunner().invoke(app, ["process", "--json", "--model", str(drive_npz / "model.json"),
                                 str(drive_npz / "drive.npz")])
    assert r.exit_code == 0, (r.stderr, r.exception)
    cli = json.loads(r.stdout)
    with np.load(drive_npz / "drive.npz") as z:
        x = {k: z[k] for k in z.files}
    ref = process_drive(THESIS_QUARTER_CAR, float(x["sample_rate_hz"]), sprung_accel_mps2=x["sprung_accel_mps2"],
                        deflection_m=x["deflection_m"], speed_mps=x["speed_mps"],
                        damper_current_a=x["damper_current_a"], lat=x["lat"], lon=x["lon"],
                        heading_deg=x["heading_deg"], chunk_samples=int(10 * FS_HZ))
    want = json.loads(json.dumps(ref.to_dict(), default=float))
    # the road events, as the CLI lists them (RoadEvent.to_dict() plus the contract's severity band)
    want["events"] = [dict(e.to_dict(), severity=severity(e.amplitude_m)) for e in ref.events]
    cli.pop("input"), cli.pop("warnings")
    cli.pop("seconds"), want.pop("seconds")
    assert len(want["windows"]) == 62  # 3200 m: windows of 100 m every 50 m (as measured on this drive)
    assert cli["samples"] == want["samples"] == x["deflection_m"].size
    _close(cli, want)


@pytest.mark.parametrize(("key", "index", "value", "message"), [
    ("deflection_m", 0, np.nan, "deflection_m must be finite, deflection_m[0] = nan"),
    ("sprung_accel_mps2", 61_234, np.inf, "sprung_accel_mps2 must be finite, sprung_accel_mps2[61234] = inf"),
    ("speed_mps", -1, -np.inf, "speed_mps must be finite, speed_mps[{last}] = -inf"),
    ("lat", 45_000, 91.0, "lat must be -90 to 90 degrees"),
    ("lon", -1, -180.5, "lon must be -180 to 180 degrees"),
])
def test_a_bad_value_anywhere_in_an_npz_is_refused_by_name(drive_npz, tmp_path, key, index, value, message):
    """A non-finite sample or an impossible GPS position, at the start, inside a later chunk or at the very
    end of the drive: exit 2 with the file, the key and (for samples) the index, and no result on stdout."""
    with np.load(drive_npz / "drive.npz") as z:
        x = {k: z[k].copy() for k in z.files}
    x[key][index] = value
    bad = tmp_path / "bad.npz"
    np.savez(bad, **x)
    r = CliRunner().invoke(app, ["process", "--json", "--model", str(drive_npz / "model.json"), str(bad)])
    assert r.exit_code == 2, (r.stdout[-300:], r.stderr)  # a usage or input error, as for every CliError
    assert message.format(last=x[key].size - 1) in r.stderr, r.stderr
    assert str(bad) in r.stderr
    assert r.stdout == ""
