"""What the service and the CLI import at start (issue 9: "fit for the field", a fast start).

``roadahead serve`` and every test server (``tests/conftest.py`` runs ``uvicorn
app.main:create_app``) import ``app.main`` before they answer ``/healthz``; the
scientific stack (scipy, numba, python-control, matplotlib) costs seconds to
import and is needed only when a batch is processed, so it must stay off that
path: the first batch imports it. Checked in a fresh interpreter through
``sys.modules`` (an import made by this test process would hide it).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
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
