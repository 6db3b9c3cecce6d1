"""What the ``*_callgrind.py`` benchmarks share: one thread per numeric library, the valgrind runs of one
script in the modes ``none``, ``off``, ``on`` and ``none`` again, and the event stage's share of them.

Import it before numpy: the thread counts are read when the libraries load.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
             "VECLIB_MAXIMUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

import re  # noqa: E402 (after the thread counts)
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

from _report import TARGET_EVENTS_EXTRA, verdict  # noqa: E402 (benchmarks/_report.py)

ROOT = Path(__file__).resolve().parents[1]


def instructions(out_file: Path) -> int:
    """The total Ir of a callgrind output file (its ``summary:`` or ``totals:`` line)."""
    text = out_file.read_text(errors="replace")
    m = re.search(r"^(?:summary|totals):\s*(\d+)", text, flags=re.M)
    if not m:
        raise RuntimeError(f"no totals in {out_file}")
    return int(m.group(1))


def measure(script: Path, *, prefix: str, keep: bool, prepare: Callable[[Path], None], extra_args: list[str],
            extra_env: Callable[[Path], dict[str, str]] = lambda work: {}) -> dict[str, int]:
    """In a new work directory: ``prepare(work)`` (outside valgrind), then :func:`count_modes`; the directory
    removed after unless ``keep``."""
    if shutil.which("valgrind") is None:
        raise SystemExit("valgrind is not installed (apt-get install valgrind)")
    work = Path(tempfile.mkdtemp(prefix=prefix))
    try:
        prepare(work)
        return count_modes(script, work, extra_args, dict(os.environ, **extra_env(work)))
    finally:
        if keep:
            print(f"work directory kept: {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)


def count_modes(script: Path, work: Path, extra_args: list[str], env: dict[str, str]) -> dict[str, int]:
    """``script --run MODE --work WORK *extra_args`` under callgrind for each mode; the instructions per mode.

    ``none`` is measured first and again last, the smaller count kept: the first process under valgrind has
    been seen to count several times the instructions of the same process run later (7.7 G against 1.18 G on
    2026-12-24, cause not found), which would make the measured part's count negative.
    """
    counts: dict[str, int] = {}
    for i, mode in enumerate(("none", "off", "on", "none")):
        out = work / f"callgrind.{mode}.{i}.out"
        cmd = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable, str(script),
               "--run", mode, "--work", str(work)] + extra_args
        # a fixed hash seed: set and dict orders, and so the instructions, the same in every process
        p = subprocess.run(cmd, cwd=str(ROOT), env=dict(env, PYTHONHASHSEED="0"), capture_output=True, text=True)
        if p.returncode != 0:
            raise SystemExit(f"{mode}: valgrind failed ({p.returncode}): {p.stderr[-2000:]}")
        n = instructions(out)
        counts[mode] = min(n, counts.get(mode, n))
        print(f"  {mode:4s}: {n:,} instructions (Ir). {p.stdout.strip()}")
    return counts


def report_share(counts: dict[str, int], what: str) -> float:
    """Print ``what`` with and without events and the event stage's share; returns what it adds."""
    with_ev, without = counts["on"] - counts["none"], counts["off"] - counts["none"]
    if with_ev <= 0 or without <= 0:  # the baseline process did more than the measured runs: no share to give
        raise SystemExit(f"inconsistent counts (none {counts['none']:,} >= on or off): not a measurement")
    extra = (with_ev - without) / without
    print(f"{what} with events {with_ev:,} Ir, without {without:,} Ir; the event stage "
          f"{with_ev - without:,} Ir = {(with_ev - without) / with_ev:.1%} of it with events")
    print(f"event stage adds <= {TARGET_EVENTS_EXTRA:.0%} (instructions, with / without - 1): {extra:+.1%}  "
          f"{verdict(extra <= TARGET_EVENTS_EXTRA)}")
    return extra
