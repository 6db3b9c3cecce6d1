"""The on-disk observer design cache (estimator/design_cache.py) and ``roadahead process`` using it.

- A design read back from the cache builds a chain equal to the freshly synthesised one, bit for bit,
  and the CLI's JSON is identical with a cold and a warm cache.
- A second CLI run with the same cache directory imports neither python-control nor matplotlib
  (checked in a subprocess, from its ``sys.modules``).
- Damaged and other-version files are ignored and rewritten; an unwritable directory is no error,
  one warning.
- The chain's sections are cached too (``cached_chain``): a chain rebuilt from them equals the
  discretised one bit for bit, and a warm CLI run discretises nothing (no slycot import).
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from app.cli import app
from estimator import chain as chain_mod
from estimator import design_cache
from estimator.chain import chain_from_design, chain_sections, clear_chain_cache
from estimator.observer import DESIGN_FORMAT_VERSION, ObserverWeights, design_observer
from estimator.vehicle import THESIS_QUARTER_CAR
from roadahead_sim.drive import simulate_drive
from roadahead_sim.roads import iso8608_road
from roadahead_sim.writer import to_npz

ROOT = Path(__file__).resolve().parents[2]
FS_HZ = 500.0
car = THESIS_QUARTER_CAR

#: Runs the CLI, then writes the top-level names of the loaded modules to argv[1].
_CLI_THEN_MODULES = """
import json, sys
out = sys.argv.pop(1)
from app.cli import app
sys.argv[0] = "roadahead"
try:
    app()
except SystemExit as exc:
    code = exc.code
else:
    code = 0
with open(out, "w") as f:
    json.dump(sorted({m.split(".")[0] for m in sys.modules}), f)
sys.exit(code)
"""


@pytest.fixture(scope="module")
def design():
    return design_observer(car, "hinf")


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    d = tmp_path_factory.mktemp("design_cache")
    road = iso8608_road("C", length_m=800.0, rng=np.random.default_rng(5))
    drv = simulate_drive(car, road, speed_mps=20.0, sample_rate_hz=FS_HZ, rng=np.random.default_rng(6))
    with open(d / "drive.npz", "wb") as f:
        to_npz(drv, f)
    r = CliRunner().invoke(app, ["example-model", str(d / "model.json")])
    assert r.exit_code == 0, r.stderr
    return d


def _chain_arrays(chain):
    return [chain.velocity_sos, chain.output_sos, *chain.input_sos]


def test_cached_design_builds_the_same_chain_bit_for_bit(tmp_path, design):
    assert design_cache.store_design(design, car, directory=tmp_path) is not None
    back = design_cache.load_design(car, "hinf", directory=tmp_path)
    assert back is not None
    for k in ("a", "b", "c", "d"):
        assert np.array_equal(getattr(back, k), getattr(design, k))
    assert back.b0_n_s_per_m == design.b0_n_s_per_m and back.gamma == design.gamma
    fresh, cached = chain_from_design(car, FS_HZ, design), chain_from_design(car, FS_HZ, back)
    for x, y in zip(_chain_arrays(fresh), _chain_arrays(cached), strict=True):
        assert np.array_equal(x, y)
    rng = np.random.default_rng(1)
    n = 5000
    inputs = {"deflection_m": 1e-3 * rng.standard_normal(n), "sprung_accel_mps2": rng.standard_normal(n),
              "damper_current_a": np.full(n, 1.0)}
    assert np.array_equal(fresh.run(**inputs, state=fresh.initial_state())[0],
                          cached.run(**inputs, state=cached.initial_state())[0])


def test_the_digest_tells_car_kind_weights_and_format_apart(design):
    base = design_cache.design_digest(car, "hinf", ObserverWeights())
    assert base == design_cache.design_digest(car, "hinf", ObserverWeights())
    heavier = dataclasses.replace(car, sprung_mass_kg=car.sprung_mass_kg + 1e-9)
    others = {design_cache.design_digest(heavier, "hinf", ObserverWeights()),
              design_cache.design_digest(car, "kalman", ObserverWeights()),
              design_cache.design_digest(car, "hinf", ObserverWeights(road_speed_mps=21.0))}
    assert base not in others and len(others) == 3


def test_a_changed_synthesis_is_not_served_an_old_design(monkeypatch):
    base = design_cache.design_digest(car, "hinf", ObserverWeights())
    monkeypatch.setattr(design_cache, "_synthesis_source_digest", lambda: "0" * 64)
    assert design_cache.design_digest(car, "hinf", ObserverWeights()) != base


def test_damaged_or_other_version_files_are_ignored_and_rewritten(tmp_path, design, monkeypatch):
    path = design_cache.store_design(design, car, directory=tmp_path)
    good = path.read_bytes()
    calls = []

    def fake_synthesis(*args, **kwargs):  # counts the syntheses; returns the design made once above
        calls.append(args)
        return design

    monkeypatch.setattr(design_cache, "design_observer", fake_synthesis)
    stale = json.loads(good)
    stale["format_version"] = DESIGN_FORMAT_VERSION + 1
    for bad in (good[: len(good) // 2], b"", json.dumps(stale).encode(), b'{"format_version": 1}'):
        path.write_bytes(bad)
        assert design_cache.load_design(car, directory=tmp_path) is None
        got, hit, _ = design_cache.cached_design(car, directory=tmp_path)
        assert not hit and got is design
        assert design_cache.load_design(car, directory=tmp_path) is not None  # written anew
    assert len(calls) == 4
    got, hit, _ = design_cache.cached_design(car, directory=tmp_path)
    assert hit and len(calls) == 4
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary file left


def test_unwritable_directory_is_no_error_and_warns_once(tmp_path, design, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setattr(design_cache, "design_observer", lambda *a, **k: design)
    monkeypatch.setattr(design_cache, "_warned", set())
    warnings = []
    for _ in range(3):
        got, hit, _ = design_cache.cached_design(car, directory=blocker / "sub", warn=warnings.append)
        assert got is design and not hit
    assert len(warnings) == 1 and "not writable" in warnings[0]


def test_cli_with_an_unwritable_cache_warns_once_and_processes(drive, tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("ROADAHEAD_CACHE_DIR", str(blocker / "sub"))
    monkeypatch.setattr(design_cache, "_warned", set())
    r = CliRunner().invoke(app, ["process", "--json", "--model", str(drive / "model.json"), str(drive / "drive.npz")])
    assert r.exit_code == 0, (r.stderr, r.exception)
    assert r.stderr.count("not writable") == 1 and "warning: warning" not in r.stderr
    assert json.loads(r.stdout)["input"]["observer_design"] == "synthesis"


def test_location_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("ROADAHEAD_CACHE_DIR", str(tmp_path / "a"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "x"))
    assert design_cache.cache_dir() == tmp_path / "a"
    monkeypatch.delenv("ROADAHEAD_CACHE_DIR")
    assert design_cache.cache_dir() == tmp_path / "x" / "roadahead"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert design_cache.cache_dir() == tmp_path / "home" / ".cache" / "roadahead"


def _cli(drive: Path, cache: Path, modules_out: Path, *extra: str) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROADAHEAD_")}
    env.update(PYTHONPATH=str(ROOT), ROADAHEAD_CACHE_DIR=str(cache), OPENBLAS_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-c", _CLI_THEN_MODULES, str(modules_out), "process", "--json",
                           "--model", str(drive / "model.json"), *extra, str(drive / "drive.npz")],
                          env=env, cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_second_cli_run_reads_the_design_and_imports_no_control(drive, tmp_path):
    cache = tmp_path / "cache"
    first = _cli(drive, cache, tmp_path / "m1.json")
    second = _cli(drive, cache, tmp_path / "m2.json")
    loaded = set(json.loads((tmp_path / "m2.json").read_text()))
    assert "numpy" in loaded and "estimator" in loaded  # the list is real
    assert not loaded & {"control", "matplotlib"}, loaded & {"control", "matplotlib"}
    assert "control" in set(json.loads((tmp_path / "m1.json").read_text()))  # the first run synthesised
    assert first["input"]["observer_design"] == "synthesis"
    assert second["input"]["observer_design"] == "cache"
    assert len(list(cache.glob("*.json"))) == 1
    for out in (first, second):
        out.pop("seconds"), out["input"].pop("observer_design")
    assert first == second  # bit-identical results (JSON floats are exact reprs)
    no_cache = _cli(drive, tmp_path / "unused", tmp_path / "m3.json", "--no-design-cache")
    assert no_cache["input"].pop("observer_design") == "synthesis, not cached"
    no_cache.pop("seconds")
    assert no_cache == first and not (tmp_path / "unused").exists()


def test_cached_chain_is_rebuilt_from_its_sections_bit_for_bit(tmp_path, design, monkeypatch):
    design_cache.store_design(design, car, directory=tmp_path)
    clear_chain_cache()
    first, hit, _ = design_cache.cached_chain(car, FS_HZ, directory=tmp_path)
    assert hit
    (record,) = (tmp_path / "sections").iterdir()
    assert json.loads(record.read_text()) == chain_sections(first)
    clear_chain_cache()

    def no_discretisation(*args, **kwargs):
        raise AssertionError("the sections were in the cache: nothing is discretised")
    monkeypatch.setattr(chain_mod, "chain_from_design", no_discretisation)
    again, hit, _ = design_cache.cached_chain(car, FS_HZ, directory=tmp_path)
    monkeypatch.undo()
    clear_chain_cache()
    fresh = chain_from_design(car, FS_HZ, design)
    for x, y, z in zip(_chain_arrays(fresh), _chain_arrays(first), _chain_arrays(again), strict=True):
        assert np.array_equal(x, y) and np.array_equal(x, z)
    for x, y in zip(fresh.continuous_abcd + fresh.velocity_continuous_abcd,
                    again.continuous_abcd + again.velocity_continuous_abcd, strict=False):
        assert np.array_equal(x, y)
    f = np.geomspace(0.01, 0.5 * FS_HZ, 300)
    assert np.array_equal(fresh.road_gain(f), again.road_gain(f))
    assert all(np.array_equal(a, b) for a, b in zip(fresh.noise_components(f).values(),
                                                     again.noise_components(f).values(), strict=False))
    rng = np.random.default_rng(2)
    n = 5000
    inputs = {"deflection_m": 1e-3 * rng.standard_normal(n), "sprung_accel_mps2": rng.standard_normal(n),
              "damper_current_a": np.full(n, 1.0)}
    assert np.array_equal(fresh.run(**inputs)[0], again.run(**inputs)[0])


def test_sections_digest_tells_design_rate_car_and_code_apart(design, monkeypatch):
    base = design_cache.sections_digest(car, design, FS_HZ)
    assert base == design_cache.sections_digest(car, dataclasses.replace(design, synthesis_seconds=9.0), FS_HZ)
    other_design = dataclasses.replace(design, a=design.a * (1 + 1e-15))
    heavier = dataclasses.replace(car, sprung_mass_kg=car.sprung_mass_kg + 1e-9)
    others = {design_cache.sections_digest(car, other_design, FS_HZ),
              design_cache.sections_digest(car, design, 1000.0),
              design_cache.sections_digest(heavier, design, FS_HZ)}
    assert base not in others and len(others) == 3
    monkeypatch.setattr(design_cache, "_discretisation_source_digest", lambda: "0" * 64)
    assert design_cache.sections_digest(car, design, FS_HZ) != base


def test_damaged_or_other_version_sections_are_ignored_and_rewritten(tmp_path, design):
    design_cache.store_design(design, car, directory=tmp_path)
    clear_chain_cache()
    good_chain, _, _ = design_cache.cached_chain(car, FS_HZ, directory=tmp_path)
    (path,) = (tmp_path / "sections").iterdir()
    good = path.read_bytes()
    stale, other_rate, short = (json.loads(good) for _ in range(3))
    stale["format_version"] += 1
    other_rate["sample_rate_hz"] = 1000.0
    short["input_sos"] = short["input_sos"][:3]
    for bad in (good[: len(good) // 2], b"[]", json.dumps(stale).encode(), json.dumps(other_rate).encode(),
                json.dumps(short).encode()):
        path.write_bytes(bad)
        clear_chain_cache()
        got, hit, _ = design_cache.cached_chain(car, FS_HZ, directory=tmp_path)
        assert hit and all(np.array_equal(x, y)
                           for x, y in zip(_chain_arrays(got), _chain_arrays(good_chain), strict=False))
        assert path.read_bytes() == good  # written anew
    assert sorted(p.name for p in (tmp_path / "sections").iterdir()) == [path.name]  # no temporary file left
    clear_chain_cache()


def test_second_cli_run_reads_the_sections_and_discretises_nothing(drive, tmp_path):
    """A warm run imports no slycot (the minimal realisation) and no python-control; the JSON is the same."""
    cache = tmp_path / "cache"
    first = _cli(drive, cache, tmp_path / "m1.json")
    second = _cli(drive, cache, tmp_path / "m2.json")
    loaded = set(json.loads((tmp_path / "m2.json").read_text()))
    assert "numpy" in loaded and "estimator" in loaded  # the list is real
    assert not loaded & {"slycot", "control", "matplotlib"}, loaded & {"slycot", "control", "matplotlib"}
    assert "slycot" in set(json.loads((tmp_path / "m1.json").read_text()))  # the first run discretised
    assert len(list((cache / "sections").glob("*.json"))) == 1
    for out in (first, second):
        out.pop("seconds"), out["input"].pop("observer_design")
    assert first == second
