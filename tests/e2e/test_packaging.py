"""The wheel is the product: built, installed into a fresh venv, it migrates and serves from an empty directory.

What the Docker image does (``pip install .``, then ``roadahead serve``), without the image: the
wheel is built offline from a copy of the source (``pip wheel --no-deps --no-build-isolation``,
with this venv's setuptools), installed with ``--no-deps`` into a new venv, and only then is this
venv's site-packages appended to the new one by a ``.pth`` line, for the dependencies. A ``.pth``
line adds a path and runs none of the ``.pth`` files in it, so the editable install of the checkout
stays out, and nothing may come from the source tree: the children run from an empty directory,
without ``PYTHONPATH``. Packaging guide: https://packaging.python.org/en/latest/guides/writing-pyproject-toml/
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import uuid
import zipfile
from dataclasses import dataclass
from email.parser import HeaderParser
from pathlib import Path

import httpx
import pytest

from tests.factories.processes import ROOT, free_port, stop_process, wait_until_answering
from tests.factories.services import fresh_postgres_url, services_required

pytestmark = pytest.mark.timeout(600)

#: Not part of the source the wheel is built from (the venvs, npm's folder, build leftovers).
NOT_SOURCE = shutil.ignore_patterns(".git", ".venv*", "node_modules", "__pycache__", "build", "dist", "*.egg-info",
                                    ".pytest_cache", "out", "*.db", "*.db-wal", "*.db-shm", "*.so")
#: What the migrations package must hold for Alembic (app/migrate.py reads it by path).
MIGRATION_FILES = ["migrations/__init__.py", "migrations/env.py", "migrations/script.py.mako"] + sorted(
    f"migrations/versions/{p.name}" for p in (ROOT / "migrations" / "versions").glob("*.py"))
NODE_MODULES = ROOT / "node_modules"
READY_TIMEOUT_S = 120.0  # generous: the machine is shared; only reached when something is broken


@dataclass(frozen=True)
class Installed:
    wheel: Path
    venv: Path

    @property
    def bin(self) -> Path:
        return self.venv / "bin"


def _run(cmd: list, *, env: dict | None = None, **kwargs) -> subprocess.CompletedProcess:
    """``cmd`` in :func:`_child_env` unless told otherwise: with PYTHONPATH on the checkout, pip
    would take its egg-info for an installed roadahead and install nothing."""
    proc = subprocess.run([str(c) for c in cmd], check=False, capture_output=True, text=True, timeout=300,
                          env=_child_env() if env is None else env, **kwargs)
    assert proc.returncode == 0, f"{cmd} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}"
    return proc


def _child_env(**settings: str) -> dict:
    """This environment without anything that points into the checkout, plus ``ROADAHEAD_<NAME>`` settings."""
    drop = ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")
    env = {k: v for k, v in os.environ.items() if k not in drop and not k.startswith("ROADAHEAD_")}
    env.update({f"ROADAHEAD_{k.upper()}": v for k, v in settings.items()})
    return env


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Installed:
    base = tmp_path_factory.mktemp("packaging")
    source = base / "source"
    shutil.copytree(ROOT, source, ignore=NOT_SOURCE)  # a copy: no build/ or egg-info left in the checkout
    dist = base / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation", "--no-index",
          "--wheel-dir", dist, source])
    (wheel,) = dist.glob("roadahead-*.whl")
    venv = base / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv])
    python = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", python, "install", "--quiet", "--no-deps", "--no-index", wheel])
    site = _run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip()
    ours = sysconfig.get_paths()
    # after the install: pip must not see (nor touch) this venv's editable roadahead
    Path(site, "roadahead-test-dependencies.pth").write_text(
        "\n".join(dict.fromkeys([ours["purelib"], ours["platlib"]])) + "\n", encoding="utf-8")
    return Installed(wheel=wheel, venv=venv)


def test_the_wheel_ships_the_migrations_and_the_map_files_and_no_ini(installed):
    names = set(zipfile.ZipFile(installed.wheel).namelist())
    assert set(MIGRATION_FILES) <= names, sorted(set(MIGRATION_FILES) - names)
    static = {f"app/map/static/{p.name}" for p in (ROOT / "app" / "map" / "static").iterdir() if p.is_file()}
    assert static <= names, sorted(static - names)
    assert not any(n.endswith("alembic.ini") for n in names)
    # the compiled kernels, built from estimator/_c by the wheel's build (the copy held no .so)
    for kernel in ("_c_filters", "_c_spectrum", "_c_windows"):
        assert any(n.startswith(f"estimator/{kernel}.") and n.endswith(".so") for n in names), kernel
        assert f"estimator/{kernel}.pyi" in names, kernel  # its type stub
    (metadata,) = [n for n in names if n.endswith(".dist-info/METADATA")]
    headers = HeaderParser().parsestr(zipfile.ZipFile(installed.wheel).read(metadata).decode())
    assert headers["License-Expression"] == "Apache-2.0"  # an SPDX expression, not the deprecated table
    assert headers["Requires-Python"] == ">=3.11"  # no upper bound: 3.12 and 3.13 install too


def test_the_simulator_ships_as_the_optional_extra_sim(installed):
    """roadahead_sim is in the wheel; its numba is a requirement of the extra [sim] only."""
    wheel = zipfile.ZipFile(installed.wheel)
    names = set(wheel.namelist())
    modules = {f"roadahead_sim/{p.name}" for p in (ROOT / "roadahead_sim").glob("*.py")}
    assert "roadahead_sim/dynamics.py" in modules and modules <= names, sorted(modules - names)
    (metadata,) = [n for n in names if n.endswith(".dist-info/METADATA")]
    headers = HeaderParser().parsestr(wheel.read(metadata).decode())
    requires = headers.get_all("Requires-Dist")
    numba = [r for r in requires if r.split(";")[0].strip().startswith("numba")]
    assert numba == ['numba>=0.60; extra == "sim"'], numba
    assert "sim" in headers.get_all("Provides-Extra")
    # installed with the extra's numba (this venv's, on the .pth line), it imports from the fresh venv
    probe = "import roadahead_sim.drive; print(roadahead_sim.drive.__file__)"
    path = _run([installed.bin / "python", "-c", probe], cwd=installed.venv, env=_child_env()).stdout.strip()
    assert Path(path).resolve().is_relative_to(installed.venv.resolve()), path


def test_app_estimator_and_migrations_import_from_the_fresh_venv(installed, tmp_path):
    probe = ("import json, app, estimator, migrations, app.migrate; "
             "print(json.dumps({'app': app.__file__, 'estimator': estimator.__file__, "
             "'migrations': migrations.__file__, 'script_location': str(app.migrate.script_location()), "
             "'head': app.migrate.head_revision()}))")
    out = json.loads(_run([installed.bin / "python", "-c", probe], cwd=tmp_path, env=_child_env()).stdout)
    site = installed.venv.resolve()
    for name in ("app", "estimator", "migrations", "script_location"):
        assert Path(out[name]).resolve().is_relative_to(site), (name, out[name])
    from app import migrate  # the checkout's own view of the head, for comparison

    assert out["head"] == migrate.head_revision()


# --------------------------------------------------------------------------- migrate and serve


@dataclass
class Served:
    url: str
    process: subprocess.Popen
    log: Path

    def stop(self) -> None:
        stop_process(self.process, 30.0)


def _upgrade_and_serve(installed: Installed, workdir: Path, log: Path, env: dict) -> Served:
    """``roadahead db upgrade``, then ``roadahead serve``, both in ``workdir``; returns once /readyz answers 200."""
    _run([installed.bin / "roadahead", "db", "upgrade"], cwd=workdir, env=env)
    port = free_port()
    with open(log, "wb") as out:
        proc = subprocess.Popen([installed.bin / "roadahead", "serve", "--host", "127.0.0.1", "--port", str(port)],
                                cwd=workdir, env=env, stdout=out, stderr=subprocess.STDOUT)
    served = Served(f"http://127.0.0.1:{port}", proc, log)
    if wait_until_answering(served.url + "/readyz", proc, READY_TIMEOUT_S, poll_s=0.2):
        return served
    served.stop()
    pytest.fail(f"roadahead serve never answered /readyz 200 (exit {proc.poll()}):\n{log.read_text(errors='replace')}")


def _need_leaflet() -> None:
    if not (NODE_MODULES / "leaflet" / "dist" / "leaflet.css").is_file():
        msg = f"{NODE_MODULES}/leaflet is missing (make node installs it)"
        if services_required():
            pytest.fail(msg + "; ROADAHEAD_REQUIRE_SERVICES=1 requires it", pytrace=False)
        pytest.skip(msg)


def test_sqlite_upgrade_and_serve_from_an_empty_directory(installed, tmp_path):
    _need_leaflet()
    workdir = tmp_path / "empty"
    workdir.mkdir()
    # the default database URL (sqlite:///./roadahead.db): the file lands in the working directory
    env = _child_env(admin_token=uuid.uuid4().hex, node_modules_dir=str(NODE_MODULES))
    served = _upgrade_and_serve(installed, workdir, tmp_path / "serve.log", env)
    try:
        ready = httpx.get(served.url + "/readyz", timeout=10.0)
        assert set(ready.json()["checks"].values()) == {"ok"} and "database" in ready.json()["checks"]
        assert httpx.get(served.url + "/map", timeout=10.0).status_code == 200
        js = httpx.get(served.url + "/map/static/map.js", timeout=10.0)
        assert js.status_code == 200 and js.content == (ROOT / "app" / "map" / "static" / "map.js").read_bytes()
        css = httpx.get(served.url + "/map/vendor/leaflet/leaflet.css", timeout=10.0)
        assert css.status_code == 200 and css.content == (
            NODE_MODULES / "leaflet" / "dist" / "leaflet.css").read_bytes()
    finally:
        served.stop()
    assert sorted(p.name for p in workdir.iterdir() if not p.name.startswith("roadahead.db-")) == ["roadahead.db"]


@pytest.fixture
def pg_database_url():
    with fresh_postgres_url("roadahead_pkg") as url:
        yield url


def test_postgresql_upgrade_and_serve_from_an_empty_directory(installed, tmp_path, pg_database_url):
    workdir = tmp_path / "empty"
    workdir.mkdir()
    env = _child_env(database_url=pg_database_url, admin_token=uuid.uuid4().hex)
    served = _upgrade_and_serve(installed, workdir, tmp_path / "serve.log", env)
    try:
        ready = httpx.get(served.url + "/readyz", timeout=10.0)
        assert set(ready.json()["checks"].values()) == {"ok"} and "database" in ready.json()["checks"]
    finally:
        served.stop()
    assert list(workdir.iterdir()) == []  # nothing written where it was started
