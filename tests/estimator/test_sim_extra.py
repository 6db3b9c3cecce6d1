"""The simulator is an optional extra (``pip install 'roadahead[sim]'``, for numba): without it the product works.

Each check runs a fresh interpreter in which numba cannot be imported (``sys.modules['numba'] = None``
makes every ``import numba`` raise ``ImportError``), as on an install without the extra.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
NO_NUMBA = "import sys\nsys.modules['numba'] = None\n"
INSTALL = "pip install 'roadahead[sim]'"


def _run(code: str, *args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-c", NO_NUMBA + code, *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300, check=False)


def _modules(package: str) -> list[str]:
    """Every module of ``package`` by its file (``__main__`` left out: importing it runs the CLI)."""
    out = []
    for path in sorted((ROOT / package).rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__main__":
            continue
        if parts[-1] == "__init__":
            parts.pop()
        out.append(".".join(parts))
    return out


def test_every_estimator_and_app_module_imports_without_numba():
    modules = _modules("estimator") + _modules("app")
    assert len(modules) > 40 and "app.cli.estimator_commands" in modules and "estimator.trip_state" in modules
    code = "import importlib\nfor m in sys.argv[1:]:\n    importlib.import_module(m)\nprint(len(sys.argv) - 1)\n"
    out = _run(code, *modules)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().splitlines()[-1] == str(len(modules))


def test_the_simulators_import_names_the_extra():
    out = _run("import roadahead_sim.drive\n")
    assert out.returncode == 1
    assert "ImportError" in out.stderr and INSTALL in out.stderr, out.stderr
    # what needs no numba imports without it
    out = _run("import roadahead_sim.roads, roadahead_sim.speed, roadahead_sim.gps, roadahead_sim.writer\n")
    assert out.returncode == 0, out.stderr


CLI = "from app.cli import app\napp(prog_name='roadahead')\n"


@pytest.mark.parametrize("args", [
    ["simulate", "drive.npz", "--length-m", "200"],
    ["demo", "--exit", "--database", "demo.db", "--port", "1"],
])
def test_simulate_and_demo_exit_2_naming_the_extra(args, tmp_path):
    out = _run(CLI, *args, cwd=tmp_path)
    assert out.returncode == 2, (out.returncode, out.stderr)
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("roadahead: error: ") and INSTALL in lines[0], out.stderr
    assert "Traceback" not in out.stderr
    assert not (tmp_path / "drive.npz").exists()


def test_the_other_commands_work_without_numba(tmp_path):
    out = _run(CLI, "example-model", str(tmp_path / "model.json"))
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "model.json").stat().st_size > 100
