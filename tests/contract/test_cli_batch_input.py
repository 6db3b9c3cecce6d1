"""The CLI reads batch files through the server's validator (app/cli/batch_input.py): it accepts what the
server accepts and refuses the rest with the server's field path and message.

Each case of ``LOOSER_BEFORE`` is a batch the CLI's own parser (estimator/io.py until issue 10) took and
the server refuses; the CLI now refuses it too, naming the file.
"""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.cli.batch_input import read_batch_trip
from app.contract.constants import CORNERS, MAX_SEQ, SAMPLE_RATE_RANGE_HZ
from app.contract.validation import BatchInvalid, validate_batch
from app.inputs import INT32_MAX
from estimator import io as estimator_io
from estimator.io import InputError

FS = 50
N = 100  # two seconds at 50 Hz


def _body(seq: int = 0, **changes) -> dict:
    rng = np.random.default_rng(seq)
    body = {
        "batch_id": f"00000000-0000-4000-8000-{seq:012d}", "trip_id": "t-1", "seq": seq,
        "start_time": f"2026-12-01T10:00:{2 * seq:02d}Z", "sample_rate_hz": FS,
        "corners": {"FL": {"sprung_accel_mps2": rng.normal(size=N).tolist(),
                           "deflection_m": (0.01 * rng.normal(size=N)).tolist(),
                           "damper_current_a": [1.0] * N}},
        "gps": {"t_s": [0.0, 0.9, 1.8], "lat": [48.1, 48.1001, 48.1002], "lon": [11.5, 11.5, 11.5],
                "speed_mps": [10.0, 10.0, 10.0], "heading_deg": [0.0, 0.0, 0.0]},
    }
    body.update(changes)
    return body


def _write(tmp_path: Path, *bodies: dict) -> list[Path]:
    paths = []
    for i, b in enumerate(bodies):
        p = tmp_path / f"b{i}.json"
        p.write_text(json.dumps(b))
        paths.append(p)
    return paths


def _edit(path: str, value=None, *, delete: bool = False):
    """A change to the body at a dotted path (``gps.heading_deg``, ``corners.FL.deflection_m.0``)."""
    def apply(body: dict) -> dict:
        body = copy.deepcopy(body)
        *parents, last = path.split(".")
        node = body
        for p in parents:
            node = node[int(p)] if isinstance(node, list) else node[p]
        key = int(last) if isinstance(node, list) else last
        if delete:
            del node[key]
        else:
            node[key] = value
        return body
    return apply


# case -> (the change, the server's path and the start of its message)
LOOSER_BEFORE = {
    "heading_deg missing (was optional)": (_edit("gps.heading_deg", delete=True), "$.gps.heading_deg is required"),
    "seq missing in a lone batch (was 0)": (_edit("seq", delete=True), "$.seq is required"),
    "batch_id missing (was ignored)": (_edit("batch_id", delete=True), "$.batch_id is required"),
    "batch_id not a UUID (was ignored)": (_edit("batch_id", "b-1"), "$.batch_id must be a UUID"),
    "trip_id missing (was none)": (_edit("trip_id", delete=True), "$.trip_id is required"),
    "trip_id too long": (_edit("trip_id", "t" * 201), "$.trip_id must be a non-empty string"),
    "trip_id with NUL": (_edit("trip_id", "t\x00"), "$.trip_id must not contain the NUL character"),
    "seq past the INTEGER column": (_edit("seq", MAX_SEQ + 1), f"$.seq must be an integer from 0 to {MAX_SEQ}"),
    "start_time missing (was optional)": (_edit("start_time", delete=True), "$.start_time is required"),
    "start_time past year 9999 in UTC": (_edit("start_time", "9999-12-31T23:59:59-12:00"),
                                         "$.start_time must be an RFC 3339 time"),
    "sample_rate_hz as a string": (_edit("sample_rate_hz", "50"), "$.sample_rate_hz must be a number from 50 to 5000"),
    "sample_rate_hz as a list": (_edit("sample_rate_hz", [50]), "$.sample_rate_hz must be a number"),
    "a true among the samples": (_edit("corners.FL.deflection_m.3", True),
                                 "$.corners.FL.deflection_m[3] must be a number (bool given"),
    "a numeric string among the samples": (_edit("corners.FL.sprung_accel_mps2.0", "1.5"),
                                           "$.corners.FL.sprung_accel_mps2[0] must be a number (str given"),
    "both damper channels (force was used)": (_edit("corners.FL.damper_force_n", [100.0] * N),
                                              "$.corners.FL.damper_current_a give exactly one of"),
    "an unknown corner field (was ignored)": (_edit("corners.FL.extra", [1.0]), "$.corners.FL.extra unknown field"),
    "another corner invalid (was not read)": (_edit("corners.RR", {"sprung_accel_mps2": [0.0] * N}),
                                              "$.corners.RR.deflection_m is required"),
    "another corner of another length": (
        _edit("corners.RR", {"sprung_accel_mps2": [0.0] * (N - 1), "deflection_m": [0.0] * (N - 1),
                             "damper_current_a": [1.0] * (N - 1)}),
        "$.corners.RR.sprung_accel_mps2 has 99 values; every corner array must have 100"),
    "speed over 150 m/s (was >= 0 only)": (_edit("gps.speed_mps.1", 151.0), "$.gps.speed_mps[1] out of range [0, 150]"),
    "heading of 360 (was not checked)": (_edit("gps.heading_deg.2", 360.0),
                                         "$.gps.heading_deg[2] out of range [0, 360]"),
    "GPS under 1 Hz (was not checked)": (_edit("gps.t_s", [0.0, 0.5, 2.0]),
                                         "$.gps.t_s[2] GPS must be at least 1 Hz"),
    "GPS beside the samples (was not checked)": (_edit("gps.t_s", [10.0, 11.0, 12.0]),
                                                 "$.gps.t_s no GPS fix within the samples' time span"),
}


@pytest.mark.parametrize("case", list(LOOSER_BEFORE))
def test_what_the_server_refuses_the_cli_refuses_with_its_message(case, tmp_path):
    change, expect = LOOSER_BEFORE[case]
    body = change(_body())
    with pytest.raises(BatchInvalid) as server:
        validate_batch(body)
    first = server.value.errors[0]
    assert f"{first['path']} {first['message']}".startswith(expect), server.value.errors
    (path,) = _write(tmp_path, body)
    with pytest.raises(InputError) as cli:
        read_batch_trip([path])
    assert str(cli.value).startswith(f"{path}: {expect}"), str(cli.value)


def test_a_batch_in_a_list_is_named_by_its_index(tmp_path):
    p = tmp_path / "list.json"
    p.write_text(json.dumps([_body(0), _edit("gps.heading_deg", delete=True)(_body(1))]))
    with pytest.raises(InputError, match=r"list\.json batch 1: \$\.gps\.heading_deg is required"):
        read_batch_trip([p])


def test_many_problems_make_one_line(tmp_path):
    (path,) = _write(tmp_path, {"corners": {}})
    with pytest.raises(InputError) as cli:
        read_batch_trip([path])
    message = str(cli.value)
    assert "\n" not in message and message.count("is required") == 3 and message.endswith("; and 4 more")


def test_valid_batches_join_into_one_drive(tmp_path):
    bodies = [_body(s) for s in range(3)]
    drive = read_batch_trip(_write(tmp_path, *bodies[::-1]))
    assert (drive.trip_id, drive.batches, drive.corner, drive.n_samples) == ("t-1", 3, "FL", 3 * N)
    want = np.concatenate([b["corners"]["FL"]["deflection_m"] for b in bodies])
    assert drive.deflection_m.tobytes() == want.tobytes()
    assert drive.heading_deg is not None and drive.damper_force_n is None and not drive.warnings


def test_trip_rules_stay_the_clis(tmp_path):
    with pytest.raises(InputError, match="seq 1 is missing"):
        read_batch_trip(_write(tmp_path, _body(0), _body(2)))
    with pytest.raises(InputError, match="more than one trip"):
        read_batch_trip(_write(tmp_path, _body(0), _body(1, trip_id="t-2")))


def test_the_estimators_npz_rate_range_is_the_contracts():
    assert estimator_io.SAMPLE_RATE_RANGE_HZ is SAMPLE_RATE_RANGE_HZ
    assert CORNERS == ("FL", "FR", "RL", "RR")


def test_the_contracts_limits_are_the_storages():
    assert MAX_SEQ == INT32_MAX - 1


def test_the_contracts_constants_import_no_validation_library():
    root = Path(__file__).resolve().parents[2]
    code = "import sys, app.contract.constants; print(sorted(m for m in sys.modules if m.split('.')[0] == 'pydantic'))"
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=120,
                         env=dict(os.environ, PYTHONPATH=str(root)), check=True)
    assert out.stdout.strip() == "[]"
