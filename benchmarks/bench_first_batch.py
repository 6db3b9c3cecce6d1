#!/usr/bin/env python
"""A fresh process's first batch: imports, the chain from a stored design, one 10 s chunk processed.

Run from the repository root::

    .venv/bin/python benchmarks/bench_first_batch.py                   # this checkout
    .venv/bin/python benchmarks/bench_first_batch.py --old /tmp/b985  # and another checkout, alternating

What a new worker process (or a test's subprocess) pays before its first result: the interpreter, the
estimator's imports, ``estimator.chain.chain_from_design`` for a stored H-infinity design at 500 Hz
(the worker's path: no synthesis), and ``TripProcessor.feed`` of one 10 s chunk of a simulated class C
drive at 20 m/s, then ``finish``. Each round runs every checkout once, in a new interpreter with one
BLAS/OpenMP/numba thread; every round is printed, then the medians. The design and the drive are made
once in this process (with this checkout) and written to a temporary folder. A checkout whose kernels
are JIT-compiled (numba) has its on-disk cache warmed by an unreported first run, as a deployed
worker would.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
THREADS = {v: "1" for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")}

#: The child: everything a worker's first batch does, timed from the interpreter's start.
CHILD = """
import json, sys, time
t0 = time.perf_counter()
import numpy as np
from estimator.chain import chain_from_design
from estimator.observer import ObserverDesign
from estimator.trip import TripProcessor
from estimator.vehicle import THESIS_QUARTER_CAR as car
t_import = time.perf_counter()
design = ObserverDesign.from_dict(json.load(open(sys.argv[1])))
chain = chain_from_design(car, 500.0, design)
t_chain = time.perf_counter()
with np.load(sys.argv[2]) as z:
    x = {k: z[k] for k in ("sprung_accel_mps2", "deflection_m", "speed_mps", "damper_current_a")}
tp = TripProcessor(car, 500.0, chain=chain)
tp.feed(**x)
res = tp.finish()
t_done = time.perf_counter()
print(json.dumps({"import_s": t_import - t0, "chain_s": t_chain - t_import, "batch_s": t_done - t_chain,
                  "windows": len(res.windows), "jit": "numba" in sys.modules}))
"""


def run_child(code: Path, design: Path, drive: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ROADAHEAD_")} | THREADS
    env["PYTHONPATH"] = str(code)
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", CHILD, str(design), str(drive)], env=env, cwd=code,
                          capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{code}: the child failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1]) | {"wall_s": wall}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--old", type=Path, default=None, help="another checkout to time alternately")
    p.add_argument("--repeats", type=int, default=5, help="rounds (default 5)")
    args = p.parse_args(argv)
    os.environ.update(THREADS)

    import numpy as np

    from estimator.chain import chain_for
    from estimator.vehicle import THESIS_QUARTER_CAR as car
    from roadahead_sim.drive import simulate_drive
    from roadahead_sim.roads import iso8608_road
    from roadahead_sim.writer import to_npz

    codes = {"this": ROOT} | ({"old": args.old.resolve()} if args.old else {})
    with tempfile.TemporaryDirectory(prefix="roadahead-first-batch-") as tmp:
        design, drive = Path(tmp, "design.json"), Path(tmp, "drive.npz")
        design.write_text(json.dumps(chain_for(car, 500.0).design.to_dict()))
        road = iso8608_road("C", length_m=400.0, rng=np.random.default_rng(1))
        d = simulate_drive(car, road, speed_mps=20.0, sample_rate_hz=500.0, duration_s=10.0,
                           rng=np.random.default_rng(2))
        with open(drive, "wb") as f:
            to_npz(d, f)
        for code in codes.values():  # a JIT checkout's disk cache warmed (not reported)
            run_child(code, design, drive)
        rows: dict[str, list[dict]] = {name: [] for name in codes}
        print("round  checkout  load 1 min  wall s  imports s  chain s  batch s  windows  JIT")
        for r in range(args.repeats):
            for name, code in codes.items():
                load = os.getloadavg()[0]
                x = run_child(code, design, drive)
                rows[name].append(x)
                print(f"{r:5d}  {name:8s}  {load:10.1f}  {x['wall_s']:6.2f}  {x['import_s']:9.2f}  "
                      f"{x['chain_s']:7.3f}  {x['batch_s']:7.3f}  {x['windows']:7d}  {x['jit']}", flush=True)
    for name, xs in rows.items():
        med = {k: statistics.median(x[k] for x in xs) for k in ("wall_s", "import_s", "chain_s", "batch_s")}
        best = min(x["wall_s"] for x in xs)
        print(f"  {name}: median wall {med['wall_s']:.2f} s (imports {med['import_s']:.2f}, chain "
              f"{med['chain_s']:.3f}, first batch {med['batch_s']:.3f}); best wall {best:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
