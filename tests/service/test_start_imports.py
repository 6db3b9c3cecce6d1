"""What the service and the CLI import at start (issue 9: "fit for the field", a fast start).

``roadahead serve`` and every test server (``tests/factories/processes.py`` runs ``uvicorn
app.main:create_app``) import ``app.main`` before they answer ``/healthz``; the
scientific stack (scipy, numba, python-control, matplotlib) costs seconds to
import and is needed only when a batch is processed, so it must stay off that
path: the first batch imports it. Checked in a fresh interpreter through
``sys.modules`` (an import made by this test process would hide it).

Processing itself (``roadahead process``, a worker's batch) needs numpy and the
estimator's compiled kernels (``estimator._c_*``), not numba, scipy.signal,
scipy.stats, python-control or matplotlib: checked for the modules, for a CLI run
and for a stored design processed as a worker does.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: Top-level packages that must not be imported at the service's start.
HEAVY = ("scipy", "numba", "control", "matplotlib")


def _modules_after(statement: str) -> set[str]:
    """Top-level package names in ``sys.modules`` after running ``statement`` in a fresh interpreter."""
    code = f"{statement}\nimport json, sys\nprint(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}})))"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=120, check=True)
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


@pytest.mark.parametrize("statement", [
    "import app.main",
    "from app.main import create_app; create_app()",
])
def test_service_start_imports_no_scientific_stack(statement):
    loaded = _modules_after(statement)
    assert not loaded & set(HEAVY), f"{statement!r} imported {sorted(loaded & set(HEAVY))}"


def test_estimator_constants_for_the_service_need_numpy_only():
    """The modules the service reads constants from at start (grid, ISO 8608 classes, ride bands)."""
    loaded = _modules_after("import estimator.pool_grid, estimator.iso8608, estimator.ride")
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


def test_cli_help_imports_no_scientific_stack():
    loaded = _modules_after("import app.cli")
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


# --------------------------------------------------------------------------- the processing path
#: What processing a drive must not import (issue 9, "the offline tool as fast as the library"): the
#: scipy.signal package import alone took 0.66 s of every ``roadahead process`` run (its ``__init__``
#: parses docstrings and imports scipy.stats); python-control brings matplotlib. estimator.dsp stands
#: in for what the path used of them. numba cost a fresh process ~0.5 s before its first kernel ran
#: (its import, its registries, and scipy.linalg for its BLAS check): the kernels are C (estimator/_c).
NOT_ON_THE_PROCESSING_PATH = ("numba", "llvmlite", "scipy.signal", "scipy.stats", "matplotlib", "control")
#: The compiled kernels a processing run loads.
KERNELS = ("estimator._c_filters", "estimator._c_spectrum", "estimator._c_windows")


def _all_modules_after(statement: str, **env_extra: str) -> set[str]:
    """Every module name in ``sys.modules`` after running ``statement`` in a fresh interpreter."""
    code = f"{statement}\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    env = dict(os.environ, PYTHONPATH=str(ROOT), OPENBLAS_NUM_THREADS="1", **env_extra)
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=300, check=False)
    assert out.returncode == 0, out.stderr
    return set(json.loads(out.stdout.strip().splitlines()[-1]))


def _forbidden(loaded: set[str]) -> list[str]:
    return sorted(m for m in loaded if any(m == p or m.startswith(p + ".") for p in NOT_ON_THE_PROCESSING_PATH))


@pytest.mark.parametrize("statement", [
    "import estimator.pipeline",
    # what `roadahead process` imports on its way (the CLI, the npz reader, the caches, the pipeline)
    "import app.cli, estimator.npz_io, estimator.vehicle, estimator.design_cache, estimator.pipeline",
    # the worker's processing modules
    "import app.batches.processing, app.batches.trip_state, app.vehicles.designs",
])
def test_processing_modules_import_no_jit_and_no_scipy_signal(statement):
    loaded = _all_modules_after(statement)
    assert "estimator.chain" in loaded or "app.cli" in loaded  # the statement ran
    assert not _forbidden(loaded), f"{statement!r} imported {_forbidden(loaded)}"


@pytest.fixture(scope="module")
def short_drive(tmp_path_factory):
    """A 60 s drive at 500 Hz as the CLI reads it, the thesis car's model and its observer design."""
    import numpy as np
    from typer.testing import CliRunner

    from app.cli import app
    from estimator.chain import chain_for
    from estimator.vehicle import VehicleModel
    from roadahead_sim.drive import simulate_drive
    from roadahead_sim.roads import iso8608_road
    from roadahead_sim.writer import to_npz

    d = tmp_path_factory.mktemp("process_path")
    r = CliRunner().invoke(app, ["example-model", str(d / "model.json")])
    assert r.exit_code == 0, r.stderr
    car = VehicleModel.from_dict(json.loads((d / "model.json").read_text())).axle("front")
    road = iso8608_road("C", length_m=1400.0, rng=np.random.default_rng(11))
    drv = simulate_drive(car, road, speed_mps=20.0, sample_rate_hz=500.0, duration_s=60.0,
                         rng=np.random.default_rng(12))
    with open(d / "drive.npz", "wb") as f:
        to_npz(drv, f)
    (d / "design.json").write_text(json.dumps(chain_for(car, 500.0).design.to_dict()))
    return d


def test_cli_process_imports_no_jit_and_no_scipy_signal(short_drive, tmp_path):
    """``roadahead process`` as a user runs it: the first run fills the design cache, the second is the
    ordinary run (a synthesis imports python-control, so only the second is checked)."""
    run = ("import sys\nfrom app.cli import app\nsys.argv = ['roadahead', 'process', '--json', '--model', "
           f"{str(short_drive / 'model.json')!r}, {str(short_drive / 'drive.npz')!r}]\n"
           "try:\n    app()\nexcept SystemExit as exc:\n    assert not exc.code, exc.code\n")
    cache = {"ROADAHEAD_CACHE_DIR": str(tmp_path / "cache")}
    _all_modules_after(run, **cache)
    loaded = _all_modules_after(run, **cache)
    assert "estimator.trip" in loaded and set(KERNELS) <= loaded  # it processed
    assert not _forbidden(loaded), _forbidden(loaded)


def test_cli_process_imports_no_pydantic(short_drive, tmp_path):
    """The offline tool needs no validation library: typer 0.29 would coerce every option through pydantic
    (pyproject.toml pins typer below it), which cost each run ~0.1 s."""
    run = ("import sys\nfrom app.cli import app\nsys.argv = ['roadahead', 'process', '--json', '--model', "
           f"{str(short_drive / 'model.json')!r}, {str(short_drive / 'drive.npz')!r}]\n"
           "try:\n    app()\nexcept SystemExit as exc:\n    assert not exc.code, exc.code\n")
    loaded = _all_modules_after(run, ROADAHEAD_CACHE_DIR=str(tmp_path / "cache"))
    assert "estimator.trip" in loaded  # it processed
    assert not any(m == "pydantic" or m.startswith("pydantic.") for m in loaded)


def test_processing_a_stored_design_imports_no_jit_and_no_scipy_signal(short_drive):
    """The worker's path: a stored design discretised (estimator.chain.chain_from_design) and a drive
    processed with it."""
    run = f"""
import json
import numpy as np
from estimator.chain import chain_from_design
from estimator.observer import ObserverDesign
from estimator.trip import TripProcessor
from estimator.vehicle import VehicleModel
car = VehicleModel.from_dict(json.load(open({str(short_drive / 'model.json')!r}))).axle("front")
design = ObserverDesign.from_dict(json.load(open({str(short_drive / 'design.json')!r})))
chain = chain_from_design(car, 500.0, design)
with np.load({str(short_drive / 'drive.npz')!r}) as z:
    tp = TripProcessor(car, 500.0, chain=chain)
    tp.feed(sprung_accel_mps2=z["sprung_accel_mps2"], deflection_m=z["deflection_m"],
            speed_mps=z["speed_mps"], damper_current_a=z["damper_current_a"])
assert tp.finish().windows
"""
    loaded = _all_modules_after(run)
    assert "slycot" in loaded and set(KERNELS) <= loaded  # it discretised and processed
    assert not _forbidden(loaded), _forbidden(loaded)
