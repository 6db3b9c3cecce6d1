"""One sample rate range (issue 10): the estimator's (``estimator.limits``), which the v1 contract, the .npz
reader, the chain and the simulator all use, so that each refuses the same rates."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import app.contract.constants as contract
import estimator.chain as chain
import estimator.io as estimator_io
import estimator.limits as limits
import roadahead_sim.drive as sim_drive
from app.contract.validation import BatchInvalid, validate_batch
from estimator.vehicle import THESIS_QUARTER_CAR
from roadahead_sim.roads import iso8608_road

ROOT = Path(__file__).resolve().parents[2]
LO_HZ, HI_HZ = limits.SAMPLE_RATE_RANGE_HZ


@pytest.mark.parametrize("module", [contract, chain, estimator_io, sim_drive], ids=lambda m: m.__name__)
def test_every_rate_check_reads_the_one_range(module):
    assert module.SAMPLE_RATE_RANGE_HZ is limits.SAMPLE_RATE_RANGE_HZ


def test_the_contracts_constants_bring_neither_numpy_nor_pydantic():
    code = "import json, sys, app.contract.constants; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                         capture_output=True, text=True, timeout=120, check=True)
    loaded = set(json.loads(out.stdout))
    assert not {m.split(".")[0] for m in loaded} & {"numpy", "pydantic"}
    assert {m for m in loaded if m.split(".")[0] in ("app", "estimator")} == {
        "app", "app.contract", "app.contract.constants", "estimator", "estimator.limits"}


def _contract_refuses(fs_hz: float) -> bool:
    try:
        validate_batch({"sample_rate_hz": fs_hz})
    except BatchInvalid as exc:
        return any(e["path"] == "$.sample_rate_hz" for e in exc.errors)
    raise AssertionError("an empty body passed")


def _refuses(check, fs_hz: float) -> bool:
    try:
        check(fs_hz)
    except ValueError as exc:  # estimator.io.InputError is one
        assert "sample_rate_hz must be" in str(exc)
        return True
    return False


def _simulate(fs_hz: float) -> None:
    sim_drive.simulate_drive(THESIS_QUARTER_CAR, iso8608_road("C", length_m=20.0, rng=1), speed_mps=10.0,
                             sample_rate_hz=fs_hz, rng=2, duration_s=0.1)


@pytest.mark.parametrize("fs_hz, refused", [
    (LO_HZ, False), (HI_HZ, False), (float(np.nextafter(LO_HZ, 0.0)), True), (float(np.nextafter(HI_HZ, np.inf)), True),
])
def test_every_reader_refuses_the_same_rates(fs_hz, refused):
    assert _contract_refuses(fs_hz) is refused
    assert _refuses(chain._check_rate, fs_hz) is refused
    assert _refuses(lambda v: estimator_io._check_rate(v, "drive.npz"), fs_hz) is refused
    assert _refuses(_simulate, fs_hz) is refused


def test_the_messages_name_the_range():
    with pytest.raises(ValueError, match=r"^sample_rate_hz must be 50-5000, 40\.0 was given$"):
        chain._check_rate(40.0)
    with pytest.raises(estimator_io.InputError, match=r"^d\.npz: sample_rate_hz must be 50 to 5000 Hz, 40 was given$"):
        estimator_io._check_rate(40.0, "d.npz")
    with pytest.raises(ValueError, match=r"^sample_rate_hz must be 50-5000, 40\.0 was given$"):
        _simulate(40.0)
