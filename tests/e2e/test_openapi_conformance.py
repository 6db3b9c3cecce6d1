"""schemathesis over every operation of the published OpenAPI document, with every check, as each role.

Issue 9 (5): errors were sent as ``application/problem+json`` but documented as JSON, ``/metrics``
as JSON while it is Prometheus text; a client generated from ``/openapi.json`` mishandled every
error. Here schemathesis (its CLI, all phases: examples, coverage, fuzzing, stateful) runs against a
real server (``live_server``) with ``--checks all`` once per role; a documented 401/403 for a role is
an answer, not a failure. ``tests/e2e/schemathesis.toml`` lists the few operations whose rules a JSON
Schema cannot state (and why). The seed is fixed so that a run is reproducible; examples are bounded
so that the three runs take about two minutes on two busy cores.

Run by hand: ``schemathesis --config-file tests/e2e/schemathesis.toml run URL/openapi.json --checks all
-H "Authorization: Bearer TOKEN"``.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from estimator.vehicle import THESIS_QUARTER_CAR, VehicleModel
from tests.factories.service import bearer

pytest.importorskip("schemathesis")

CONFIG = Path(__file__).with_name("schemathesis.toml")
MAX_EXAMPLES = 15  # per operation and phase
SEED = 20261216
RUN_TIMEOUT_S = 600


@pytest.fixture(scope="module")
def role_tokens(live_server) -> dict[str, str]:
    """One token per role on a fresh server: a registered vehicle's and a viewer's, and the admin's."""
    with httpx.Client(base_url=live_server.url, headers=bearer(live_server.admin_token), timeout=30) as http:
        model = http.post("/v1/vehicle-models", json=VehicleModel("conformance", THESIS_QUARTER_CAR,
                                                                    THESIS_QUARTER_CAR).to_dict())
        assert model.status_code == 201, model.text
        vehicle = http.post("/v1/vehicles", json={"vehicle_model_id": model.json()["id"], "label": "conformance"})
        assert vehicle.status_code == 201, vehicle.text
        viewer = http.post("/v1/tokens", json={"role": "viewer", "label": "conformance"})
        assert viewer.status_code == 201, viewer.text
    return {"vehicle": vehicle.json()["token"], "viewer": viewer.json()["token"], "admin": live_server.admin_token}


def schemathesis_command() -> list[str]:
    exe = Path(sys.executable).with_name("schemathesis")
    return [str(exe)] if exe.exists() else [shutil.which("schemathesis") or "schemathesis"]


def run_schemathesis(url: str, token: str, workdir: Path) -> tuple[int, str]:
    cmd = [*schemathesis_command(), "--config-file", str(CONFIG), "run", f"{url}/openapi.json", "--checks", "all",
           "-H", f"Authorization: Bearer {token}", "--max-examples", str(MAX_EXAMPLES), "--seed", str(SEED),
           "--workers", "1", "--no-color", "--request-timeout", "60"]
    # in workdir: schemathesis keeps a cache folder (.schemathesis/) where it runs
    proc = subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=RUN_TIMEOUT_S, cwd=workdir)
    return proc.returncode, proc.stdout + proc.stderr


# vehicle and viewer first: the admin's stateful phase may revoke what it finds (DELETE /v1/vehicles/{id})
@pytest.mark.parametrize("role", ["vehicle", "viewer", "admin"])
def test_schemathesis_finds_no_failure(live_server, role_tokens, role, tmp_path):
    code, out = run_schemathesis(live_server.url, role_tokens[role], tmp_path)
    assert code == 0, f"schemathesis as {role} (exit {code}):\n{out[-20000:]}"
    tested = re.search(r"Tested: (\d+)", out)
    cases = re.search(r"(\d+) generated, (\d+) passed", out)  # the line has no "found ... failure" on success
    assert tested and cases and cases.group(1) == cases.group(2), out[-5000:]
    paths = httpx.get(f"{live_server.url}/openapi.json").json()["paths"]
    assert int(tested.group(1)) == sum(len(item) for item in paths.values())  # every operation was tested
    print(f"\nschemathesis as {role}: {tested.group(1)} operations, {cases.group(1)} test cases, 0 failures")
