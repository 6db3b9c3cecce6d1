#!/usr/bin/env python
"""Whole-process time of ``roadahead process --json`` and of ``roadahead serve`` to ``/healthz``.

Run from the repository root::

    .venv/bin/python benchmarks/bench_cli_process.py                     # 2 h at 1 kHz, this checkout
    .venv/bin/python benchmarks/bench_cli_process.py --old /tmp/old-996  # and another checkout, alternating
    .venv/bin/python benchmarks/bench_cli_process.py --hours 0.25 --repeats 1 --no-serve

What is measured, in one run (each figure per round, rounds alternate the checkouts):

1. Interpreter start: ``python -c pass`` (best of 5).
2. CLI: ``roadahead process --json --model MODEL DRIVE`` as a subprocess (``PYTHONPATH`` = the
   checkout), from start to exit; with the stages the command reports in its JSON (``seconds``:
   observer design, filter, spatial, spectrum). The drive is made once with ``roadahead
   simulate`` (class C road at 20 m/s; cached under ``--cache-dir``, never committed). Each checkout
   gets its own empty observer design cache (``ROADAHEAD_CACHE_DIR``): its first run (``cold``,
   printed apart) synthesises and fills it, the rounds then run with it warm (a checkout without the
   cache synthesises in every run).
3. Library: ``bench_chain.whole_chain`` on the same drive's four sample arrays in this process, a
   ``TripProcessor`` with the chain already built (the synthesis is not in it), 60 s chunks.
   Target (issue 9): CLI <= 1.5 x (library + interpreter start). Also, apart: the same chain fed the
   drive's GPS arrays too (``lat``, ``lon``, ``heading_deg``), as the CLI processes them: the ratio to
   it is the CLI's own overhead for the same work.
4. Serve: ``roadahead serve --no-migrate`` on a migrated SQLite database, from start to the first
   200 from ``/healthz``; and ``python -c 'import fastapi, sqlalchemy, uvicorn'``.
   Target: serve <= that import + 1.5 s.

The machine may be shared: every round is printed, not only the best.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"  # as bench_chain.py: one thread, so the two are compared on equal terms

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.append(str(ROOT))  # for tests.factories; the code measured stays what PYTHONPATH or the install names
from tests.factories.processes import free_port, stop_process

#: The CLI entry point as a one-liner (the installed ``roadahead`` script may point at another checkout).
CLI = "import sys; from app.cli import app; sys.argv[0] = 'roadahead'; app()"
#: Issue 9's targets.
CLI_FACTOR = 1.5
SERVE_MARGIN_S = 1.5


def env_for(code: Path, **extra: str) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROADAHEAD_")}
    env.update(PYTHONPATH=str(code), **extra)
    return env


def timed_run(args: list[str], env: dict, cwd: Path) -> tuple[float, subprocess.CompletedProcess]:
    t0 = time.perf_counter()
    proc = subprocess.run(args, env=env, cwd=cwd, capture_output=True, text=True, check=False)
    return time.perf_counter() - t0, proc


def ensure_drive(args) -> tuple[Path, Path]:
    cache = Path(args.cache_dir)
    cache.mkdir(parents=True, exist_ok=True)
    drive = cache / f"drive_{args.hours:g}h_{args.rate:g}hz.npz"
    model = cache / "model.json"
    env = env_for(ROOT)
    if not model.exists():
        subprocess.run([sys.executable, "-c", CLI, "example-model", str(model)], env=env, cwd=ROOT, check=True)
    if not drive.exists():
        length_m = 20.0 * args.hours * 3600.0
        print(f"simulating {drive} ({args.hours:g} h at {args.rate:g} Hz) ...", flush=True)
        subprocess.run([sys.executable, "-c", CLI, "simulate", str(drive), "--sample-rate-hz", str(args.rate),
                        "--length-m", str(length_m), "--speed-mps", "20", "--seed", "1"],
                       env=env, cwd=ROOT, check=True)
    return drive, model


def cli_once(code: Path, drive: Path, model: Path, design_dir: Path) -> dict:
    load = os.getloadavg()[0]
    wall, proc = timed_run([sys.executable, "-c", CLI, "process", "--json", "--model", str(model), str(drive)],
                           env_for(code, ROADAHEAD_CACHE_DIR=str(design_dir)), code)
    if proc.returncode != 0:
        return {"wall_s": wall, "load_1min": load,
                "error": proc.stderr.strip().splitlines()[-1] if proc.stderr else "failed"}
    out = json.loads(proc.stdout)
    return {"wall_s": wall, "load_1min": load, "stages_s": out["seconds"], "windows": len(out["windows"]),
            "observer_design": out["input"].get("observer_design", "synthesis (no cache)"),
            "iso_class": out["iso8608"]["iso_class"], "gd_n0_m3": out["iso8608"]["gd_n0_m3"]}


def library_once(arrays: dict, fs: float, car, chain) -> float:
    from bench_chain import whole_chain

    (wall, _init, _secs, _res), _runs = whole_chain(car, fs, chain, arrays, round(60.0 * fs), 1)
    return wall


def library_gps_once(arrays: dict, fs: float, car, chain) -> float:
    """The library's chain as ``library_once``, fed the GPS arrays too (as the CLI is): the same work."""
    from estimator.trip import TripProcessor

    n, step = arrays["deflection_m"].size, round(60.0 * fs)
    t0 = time.perf_counter()
    tp = TripProcessor(car, fs, chain=chain)
    for i in range(0, n, step):
        tp.feed(**{k: v[i:i + step] for k, v in arrays.items()})
    tp.finish()
    return time.perf_counter() - t0


def serve_once(code: Path, db_url: str, timeout_s: float = 120.0) -> float | None:
    port = free_port()
    env = env_for(code, ROADAHEAD_DATABASE_URL=db_url, ROADAHEAD_ADMIN_TOKEN="bench-" + "x" * 24)
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-c", CLI, "serve", "--no-migrate", "--port", str(port)], env=env,
                            cwd=code, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        while time.perf_counter() - t0 < timeout_s and proc.poll() is None:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=1.0) as r:
                    if r.status == 200:
                        return time.perf_counter() - t0
            except (urllib.error.URLError, ConnectionError, TimeoutError):
                time.sleep(0.02)
        return None
    finally:
        stop_process(proc, 10.0)


def fmt(x: float | None) -> str:
    return "   -   " if x is None else f"{x:7.2f}"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--hours", type=float, default=2.0, help="drive length [h] (default 2)")
    p.add_argument("--rate", type=float, default=1000.0, help="sample rate [Hz] (default 1000)")
    p.add_argument("--cache-dir", default=os.path.join(tempfile.gettempdir(), "roadahead-bench"))
    p.add_argument("--old", type=Path, default=None, help="another checkout to time alternately (e.g. 996f69f)")
    p.add_argument("--repeats", type=int, default=3, help="rounds (default 3)")
    p.add_argument("--no-serve", action="store_true")
    p.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = p.parse_args(argv)

    codes = {"this": ROOT} | ({"old": args.old.resolve()} if args.old else {})
    drive, model = ensure_drive(args)
    start = min(timed_run([sys.executable, "-c", "pass"], env_for(ROOT), ROOT)[0] for _ in range(5))
    print(f"interpreter start (python -c pass, best of 5): {start:.3f} s")

    import numpy as np

    from estimator.chain import chain_for
    from estimator.vehicle import VehicleModel

    car = VehicleModel.from_dict(json.loads(model.read_text())).axle("front")
    with np.load(drive) as z:
        fs = float(z["sample_rate_hz"])
        arrays = {k: z[k] for k in ("sprung_accel_mps2", "deflection_m", "damper_current_a", "speed_mps")}
        gps = {k: z[k] for k in ("lat", "lon", "heading_deg") if k in z.files}
    for attempt in range(3):  # the synthesis has a 30 s bound, which a loaded machine can exceed
        try:
            chain = chain_for(car, fs)
            break
        except RuntimeError as exc:
            print(f"chain_for failed ({exc}); attempt {attempt + 1} of 3", flush=True)
    else:
        return 1
    n = arrays["deflection_m"].size
    print(f"drive {drive}: {n} samples at {fs:g} Hz")

    rounds = []
    design_tmp = tempfile.TemporaryDirectory(prefix="roadahead-designs-")
    design_dirs = {name: Path(design_tmp.name) / name for name in codes}
    print("round  checkout  load 1 min  CLI wall s  design s  filter s  spectrum s  CLI - design s  library s  "
          "CLI / (library + start)  library with GPS s  CLI / (that + start)  design from")
    for r in ["cold", *range(args.repeats)]:
        for name, code in codes.items():
            c = cli_once(code, drive, model, design_dirs[name])
            lib = library_once(arrays, fs, car, chain)
            lib_gps = library_gps_once(arrays | gps, fs, car, chain) if gps else None
            st = c.get("stages_s", {})
            syn = st.get("observer_design")
            rest = None if syn is None else c["wall_s"] - syn
            rounds.append({"round": r, "checkout": name, "cli": c, "library_s": lib, "library_gps_s": lib_gps})
            print(f"{r!s:>5}  {name:8s}  {c['load_1min']:10.1f}  {fmt(c['wall_s'])}     {fmt(syn)}  "
                  f"{fmt(st.get('filter'))}   {fmt(st.get('spectrum'))}         {fmt(rest)}    {fmt(lib)}  "
                  f"{c['wall_s'] / (lib + start):23.2f}  {fmt(lib_gps):>18}  "
                  f"{'-' if lib_gps is None else format(c['wall_s'] / (lib_gps + start), '.2f'):>20}  "
                  f"{c.get('observer_design', '-')}"
                  + (f"   ERROR {c['error']}" if "error" in c else ""), flush=True)
    design_tmp.cleanup()
    rounds_warm = [x for x in rounds if x["round"] != "cold"]
    lib_best = min(x["library_s"] for x in rounds_warm)
    target = CLI_FACTOR * (lib_best + start)
    print(f"target: CLI <= {CLI_FACTOR} x (library {lib_best:.2f} s + start {start:.2f} s) = {target:.2f} s")
    for name in codes:
        ok = [x["cli"] for x in rounds_warm if x["checkout"] == name and "stages_s" in x["cli"]]
        if ok:
            walls = [x["wall_s"] for x in ok]
            rest = [x["wall_s"] - x["stages_s"]["observer_design"] for x in ok]
            ratio = [x["cli"]["wall_s"] / (x["library_s"] + start) for x in rounds_warm
                     if x["checkout"] == name and "stages_s" in x["cli"]]
            print(f"  {name}: CLI wall median {statistics.median(walls):.2f} s (best {min(walls):.2f}); "
                  f"without the design median {statistics.median(rest):.2f} s (best {min(rest):.2f}); "
                  f"CLI / (library + start) in the same round: median {statistics.median(ratio):.2f} "
                  f"(target {CLI_FACTOR})")

    serve = []
    if not args.no_serve:
        imp = [timed_run([sys.executable, "-c", "import fastapi, sqlalchemy, uvicorn"], env_for(ROOT), ROOT)[0]
               for _ in range(args.repeats)]
        with tempfile.TemporaryDirectory() as tmp:
            db_urls = {}
            for name, code in codes.items():
                db_urls[name] = f"sqlite:///{tmp}/{name}.db"
                subprocess.run([sys.executable, "-c", CLI, "db", "upgrade"], check=True, cwd=code,
                               env=env_for(code, ROADAHEAD_DATABASE_URL=db_urls[name],
                                           ROADAHEAD_ADMIN_TOKEN="bench-" + "x" * 24),
                               capture_output=True)
            print("round  checkout  serve to /healthz s  import fastapi, sqlalchemy, uvicorn s")
            for r in range(args.repeats):
                for name, code in codes.items():
                    s = serve_once(code, db_urls[name])
                    serve.append({"round": r, "checkout": name, "serve_s": s})
                    print(f"{r:5d}  {name:8s}  {fmt(s)}              {imp[r]:7.2f}", flush=True)
        print(f"target: serve <= import {min(imp):.2f} s + {SERVE_MARGIN_S} s = {min(imp) + SERVE_MARGIN_S:.2f} s "
              "(best import)")
    if args.json:
        Path(args.json).write_text(json.dumps({"interpreter_start_s": start, "samples": n, "rate_hz": fs,
                                               "rounds": rounds, "serve": serve}, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
