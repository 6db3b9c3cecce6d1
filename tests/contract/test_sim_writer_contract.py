"""The simulator's writer (``roadahead_sim.writer.to_batches``) writes the v1 contract of ``app.contract``.

Every body it writes passes the server's validator as it is; what the contract refuses of its arguments or
of the drive, it refuses itself (each case beside the contract's refusal of the matching body); and it takes
the contract's names and rules, so that a change of the contract reaches it.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib
import json
import math
import os
import subprocess
import sys
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

import app.contract.constants as contract
from app.contract.validation import BatchInvalid, ClockBounds, validate_batch
from estimator.vehicle import THESIS_QUARTER_CAR
from roadahead_sim import writer
from roadahead_sim.drive import simulate_drive
from roadahead_sim.roads import iso8608_road

ROOT = Path(__file__).resolve().parents[2]
START = datetime(2026, 12, 13, 10, 0, 0, 250000, tzinfo=UTC)
#: Drive length: no whole number of the chunk lengths below, so that their remainders vary. [s]
DURATION_S = 13.37
#: Chunk lengths: odd ones, one that leaves a remainder under 1 s (it joins the last chunk: 4 x 3.1 = 12.4),
#: and one longer than the drive (a single batch). [s]
CHUNKS_S = (2.3, 3.1, 4.9, 1000.0)
RATES_HZ = (50.0, 200.0, 333.3, 500.0, 1000.0)


@pytest.fixture(scope="module")
def road():
    return iso8608_road("C", length_m=400.0, rng=np.random.default_rng(7))


@pytest.fixture(scope="module")
def drives(road):
    """Drives by (sample rate, GPS rate): 10 Hz GPS, and 1 Hz (the contract's slowest) at two rates."""
    out = {}
    for fs, gps_hz in [*((fs, 10.0) for fs in RATES_HZ), (50.0, 1.0), (500.0, 1.0)]:
        out[fs, gps_hz] = simulate_drive(THESIS_QUARTER_CAR, road, speed_mps=18.0, sample_rate_hz=fs,
                                         duration_s=DURATION_S, gps_rate_hz=gps_hz, rng=np.random.default_rng(int(fs)))
    return out


def _server_reads(body: dict) -> object:
    """``body`` as the server reads it: JSON text, decoded, validated against the clock of its upload."""
    doc = json.loads(json.dumps(body))
    now = START + timedelta(seconds=DURATION_S + 5.0)
    return validate_batch(doc, clock=ClockBounds(now=now, max_ahead_s=300.0, max_age_days=365.0))


def _min_samples(drive) -> int:
    """The shortest batch the contract takes of ``drive``: 1 s of samples, two fix intervals."""
    fs = drive.sample_rate_hz
    return max(math.ceil(fs), math.ceil(2.0 * float(np.max(np.diff(drive.gps.t_s))) * fs - 1e-9))


@pytest.mark.parametrize("key", [(50.0, 10.0), (200.0, 10.0), (333.3, 10.0), (500.0, 10.0), (1000.0, 10.0),
                                 (50.0, 1.0), (500.0, 1.0)], ids=lambda k: f"{k[0]:g}Hz-gps{k[1]:g}Hz")
def test_every_body_passes_the_servers_validator_unchanged(drives, key):
    drive = drives[key]
    fs = drive.sample_rate_hz
    n_min = _min_samples(drive)
    chunks_s = [c for c in CHUNKS_S if round(c * fs) >= n_min] + [n_min / fs]
    for k, chunk_s in enumerate(chunks_s):
        corner = contract.CORNERS[k % len(contract.CORNERS)]
        for channel, damper_key, damper in (("current", "damper_current_a", drive.damper_current_a),
                                            ("force", "damper_force_n", drive.measured_damper_force_n)):
            bodies = writer.to_batches(drive, chunk_s, f"trip-{fs:g}-{k}", corner=corner, damper_channel=channel,
                                       start_time=START)
            parsed = [_server_reads(b) for b in bodies]
            assert [list(b) for b in bodies] == [list(contract.BATCH_FIELDS)] * len(bodies)
            assert all(list(b["gps"]) == list(contract.GPS_KEYS) for b in bodies)
            assert [p.seq for p in parsed] == list(range(len(bodies)))
            assert all(list(p.corners) == [corner] and p.sample_rate_hz == fs for p in parsed)
            # the chunks give the drive back exactly, and every fix of the drive once
            for name, whole in (("sprung_accel_mps2", drive.sprung_accel_mps2), ("deflection_m", drive.deflection_m),
                                (damper_key, damper)):
                np.testing.assert_array_equal(np.concatenate([getattr(p.corners[corner], name) for p in parsed]),
                                              whole)
            np.testing.assert_array_equal(np.concatenate([p.gps_lat for p in parsed]), drive.gps.lat)
            # chunks of round(chunk_s * fs) samples; a remainder under the minimum joined the last one
            n_chunk = round(chunk_s * fs)
            lengths = [p.n_samples for p in parsed]
            assert all(n == n_chunk for n in lengths[:-1]) and lengths[-1] < n_chunk + n_min, (chunk_s, lengths)


def test_the_minimum_chunk_is_the_contracts(drives):
    """At 1 Hz GPS two fixes take 2 s: a chunk under that is refused by the writer as by the contract."""
    drive = drives[500.0, 1.0]
    bodies = writer.to_batches(drive, 2.0, "t", start_time=START)
    assert min(len(b["gps"]["t_s"]) for b in bodies) == contract.MIN_GPS_FIXES
    with pytest.raises(ValueError, match=r"^chunk_s must be at least 2 s \(1 s and two GPS fixes\), 1\.9 was given$"):
        writer.to_batches(drive, 1.9, "t", start_time=START)


# --------------------------------------------------------------------------- what the contract refuses
def _body(drives) -> dict:
    return writer.to_batches(drives[500.0, 10.0], 4.0, "t", start_time=START)[1]


def _with_gps(drive, keep=None, t_s=None):
    g = drive.gps
    keep = np.arange(g.t_s.size) if keep is None else keep
    gps = dataclasses.replace(g, t_s=g.t_s[keep] if t_s is None else t_s, lat=g.lat[keep], lon=g.lon[keep],
                              speed_mps=g.speed_mps[keep], heading_deg=g.heading_deg[keep])
    return dataclasses.replace(drive, gps=gps)


def _first_samples(drive, n: int):
    cut = {f: getattr(drive, f)[:n] for f in ("time_s", "sprung_accel_mps2", "deflection_m", "damper_current_a")}
    return dataclasses.replace(drive, **cut)


def _set_corner_samples(b: dict, n: int) -> None:
    (c,) = b["corners"].values()
    for k in c:
        c[k] = c[k][:n]


def _set_gps(b: dict, idx) -> None:
    b["gps"] = {k: [v[i] for i in idx] for k, v in b["gps"].items()}


def _swap_two_fixes(b: dict) -> None:
    t = b["gps"]["t_s"]
    t[2], t[3] = t[3], t[2]


def _late_gps_body(b: dict) -> None:
    b["gps"]["t_s"] = [t + 10.0 for t in b["gps"]["t_s"]]


#: What the contract refuses: (the writer's call on the 500 Hz drive with 10 Hz GPS, the start of its message),
#: and (an edit of a valid body making the same mistake, the path the validator names).
REFUSALS = {
    "unknown corner": (lambda d: writer.to_batches(d, 4.0, "t", corner="XX"), "corner must be FL, FR, RL or RR",
                       lambda b: b.update(corners={"XX": b["corners"]["FL"]}), "$.corners.XX"),
    "empty trip_id": (lambda d: writer.to_batches(d, 4.0, ""), "trip_id must be a non-empty string of at most 200",
                      lambda b: b.update(trip_id=""), "$.trip_id"),
    "trip_id too long": (lambda d: writer.to_batches(d, 4.0, "x" * 201), "trip_id must be a non-empty string",
                         lambda b: b.update(trip_id="x" * 201), "$.trip_id"),
    "rate under the range": (lambda d: writer.to_batches(dataclasses.replace(d, sample_rate_hz=49.5), 4.0, "t"),
                             "the drive's sample_rate_hz must be 50 to 5000", lambda b: b.update(sample_rate_hz=49.5),
                             "$.sample_rate_hz"),
    "rate over the range": (lambda d: writer.to_batches(dataclasses.replace(d, sample_rate_hz=5001.0), 4.0, "t"),
                            "the drive's sample_rate_hz must be 50 to 5000", lambda b: b.update(sample_rate_hz=5001),
                            "$.sample_rate_hz"),
    "chunk under one second": (lambda d: writer.to_batches(d, 0.9, "t"), "chunk_s must be at least 1 s",
                               lambda b: _set_corner_samples(b, 450), "$.corners"),
    "drive under one second": (lambda d: writer.to_batches(_first_samples(d, 499), 4.0, "t"),
                               "the drive (0.998 s) is shorter than one batch (1 s)",
                               lambda b: _set_corner_samples(b, 499), "$.corners"),
    "one GPS fix": (lambda d: writer.to_batches(_with_gps(d, keep=[0]), 4.0, "t"),
                    "a batch needs at least 2 GPS fixes, the drive has 1", lambda b: _set_gps(b, [0]), "$.gps.t_s"),
    "GPS out of time order": (lambda d: writer.to_batches(_with_gps(d, keep=[0, 1, 3, 2, *range(4, d.gps.t_s.size)]),
                                                          4.0, "t"),
                              "the drive's GPS fix times must increase, fix 3 does not", _swap_two_fixes,
                              "$.gps.t_s[3]"),
    "GPS under 1 Hz": (lambda d: writer.to_batches(_with_gps(d, keep=np.arange(0, d.gps.t_s.size, 15)), 4.0, "t"),
                       "the drive's GPS has a gap of 1.5 s", lambda b: _set_gps(b, [0, 15, 30]), "$.gps.t_s[1]"),
    "GPS not over every chunk": (lambda d: writer.to_batches(_with_gps(d, keep=np.arange(0, 60)), 4.0, "t"),
                                 "the drive's GPS does not cover its samples: batch 2 (8 to 12 s of the drive) "
                                 "would carry 0 GPS fixes", lambda b: _set_gps(b, []), "$.gps.t_s"),
    "GPS after the samples": (lambda d: writer.to_batches(_with_gps(d, t_s=d.gps.t_s + 20.0), 1000.0, "t"),
                              "the drive's GPS does not cover its samples: no fix of batch 0", _late_gps_body,
                              "$.gps.t_s"),
}


@pytest.mark.parametrize("case", list(REFUSALS))
def test_the_writer_refuses_what_the_contract_refuses(drives, case):
    write, message, edit, path = REFUSALS[case]
    drive = drives[500.0, 10.0]
    with pytest.raises(ValueError) as refused:
        write(drive)
    assert str(refused.value).startswith(message), str(refused.value)
    body = copy.deepcopy(_body(drives))
    _server_reads(body)  # valid as written
    edit(body)
    with pytest.raises(BatchInvalid) as invalid:
        _server_reads(body)
    assert path in [e["path"] for e in invalid.value.errors], invalid.value.errors


# --------------------------------------------------------------------------- the contract's names and rules
@pytest.fixture
def reloaded_writer(monkeypatch):
    """:mod:`roadahead_sim.writer` imported again under ``monkeypatch``'s edits of the contract, then restored."""
    yield lambda: importlib.reload(writer)
    monkeypatch.undo()
    importlib.reload(writer)


def test_a_change_of_the_contracts_minimum_reaches_the_writer(drives, monkeypatch, reloaded_writer):
    monkeypatch.setattr(contract, "MIN_BATCH_DURATION_S", 3.0)
    changed = reloaded_writer()
    with pytest.raises(ValueError, match=r"^chunk_s must be at least 3 s \(3 s and two GPS fixes\)"):
        changed.to_batches(drives[500.0, 10.0], 2.5, "t")


def test_a_change_of_the_contracts_names_reaches_the_writer(drives, monkeypatch, reloaded_writer):
    monkeypatch.setattr(contract, "GPS_KEYS", ("time_s", *contract.GPS_KEYS[1:]))
    monkeypatch.setattr(contract, "CORNERS", (*contract.CORNERS, "ML"))
    changed = reloaded_writer()
    (body, *_) = changed.to_batches(drives[500.0, 10.0], 4.0, "t", corner="ML")
    assert list(body["gps"]) == ["time_s", "lat", "lon", "speed_mps", "heading_deg"] and list(body["corners"]) == ["ML"]


def test_the_writer_imports_the_contracts_constants_only():
    """No validation library, and of the service only ``app.contract.constants``: the CLI's ``simulate`` stays light."""
    code = "import json, sys, roadahead_sim.writer; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                         capture_output=True, text=True, timeout=120, check=True)
    loaded = set(json.loads(out.stdout))
    assert "roadahead_sim.writer" in loaded and not {m.split(".")[0] for m in loaded} & {"pydantic", "numba"}
    assert {m for m in loaded if m.split(".")[0] == "app"} == {"app", "app.contract", "app.contract.constants"}
