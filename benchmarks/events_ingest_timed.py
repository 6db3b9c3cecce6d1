#!/usr/bin/env python
"""The event stage's share of the worker's processing in CPU seconds, over paired rounds: the service side.

Run from the repository root::

    .venv/bin/python benchmarks/events_ingest_timed.py                       # 3 passes x 3 cars, 12 rounds: ~4 min
    .venv/bin/python benchmarks/events_ingest_timed.py --passes 9 --rounds 10 # 339 batches: ~12 min
    .venv/bin/python benchmarks/events_ingest_timed.py --pool-delay-s 0      # each commit pools

``events_ingest_callgrind.py`` counts instructions: repeatable, but an instruction of the event stage (Python,
SQLite, memory copies) does not cost what one of the chain's vectorised numpy does, so its share need not be
the share of time. This runs the same input and the same processes (``events_ingest_callgrind.py --run on``
and ``--run off``, outside valgrind), each in a fresh interpreter, and reads the CPU seconds of the
processing loop alone (``time.process_time`` around ``process_batch``; accepting and imports outside it).
A round is one ``on`` and one ``off`` process, their order alternating from round to round; what a round
gives is ``on / off - 1``. On a shared machine a single round swings by tens of per cent, so the result is
the median over the rounds with a distribution-free 95 % interval for it (order statistics of the binomial),
and the verdict is MET only when the whole interval is at or under the target, NOT MET only when it is all
above it, and otherwise says the target is within the noise.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # benchmarks/
import _callgrind  # noqa: F401, I001 (first: one thread per library)

import argparse  # noqa: E402
import os  # noqa: E402
import re  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402

from _report import TARGET_EVENTS_EXTRA, Table, cpu_model, verdict  # noqa: E402
from events_ingest_callgrind import prepare  # noqa: E402

SCRIPT = Path(__file__).resolve().parent / "events_ingest_callgrind.py"
ROOT = Path(__file__).resolve().parents[1]


def median_interval(values: list[float], confidence: float = 0.95) -> tuple[float, float]:
    """A distribution-free interval for the median: the k-th smallest and the k-th largest value, k the largest
    with 2 P(Binomial(n, 1/2) <= k - 1) <= 1 - confidence; under 6 values no k does, and the whole range is
    given (its confidence 1 - 2^(1-n), under 95 %)."""
    from scipy.stats import binom

    xs = sorted(values)
    n = len(xs)
    k = 1
    while k + 1 <= (n + 1) // 2 and 2 * binom.cdf(k, n, 0.5) <= 1.0 - confidence:
        k += 1
    if 2 * binom.cdf(k - 1, n, 0.5) > 1.0 - confidence:
        return xs[0], xs[-1]
    return xs[k - 1], xs[n - k]


def one_process(mode: str, work: Path, extra: list[str]) -> float:
    """The processing loop's CPU seconds of ``events_ingest_callgrind.py --run MODE`` in a fresh interpreter."""
    cmd = [sys.executable, str(SCRIPT), "--run", mode, "--work", str(work)] + extra
    p = subprocess.run(cmd, cwd=str(ROOT), env=dict(os.environ, PYTHONHASHSEED="0"), capture_output=True, text=True)
    if p.returncode != 0:
        raise SystemExit(f"{mode}: failed ({p.returncode}): {p.stderr[-2000:]}")
    m = re.search(r"processing_cpu_s=([0-9.]+)", p.stdout)
    if not m:
        raise SystemExit(f"{mode}: no processing_cpu_s in its output: {p.stdout[-500:]}")
    return float(m.group(1))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--passes", type=int, default=3, help="passes per car (3 cars) (3)")
    ap.add_argument("--corners", type=int, choices=(1, 4), default=1, help="corners per batch (1)")
    ap.add_argument("--rounds", type=int, default=12, help="paired rounds (12)")
    ap.add_argument("--no-features", action="store_true", help="the route without potholes, bumps, joints")
    ap.add_argument("--pool-delay-s", type=float, default=None,
                    help="ROADAHEAD_EVENT_POOL_DELAY_S (default: the setting's: a backlog pooled by its last "
                         "commit; 0: pooled after every commit)")
    ap.add_argument("--warm", action="store_true", help="warm the detector's memos first (outside the timed loop)")
    args = ap.parse_args(argv)
    if args.rounds < 1:
        ap.error("--rounds must be at least 1")
    extra = ([] if args.pool_delay_s is None else ["--pool-delay-s", str(args.pool_delay_s)]) + (
        ["--warm"] if args.warm else [])
    work = Path(tempfile.mkdtemp(prefix="events-ingest-timed-"))
    try:
        prepare(args, work)
        rows = []
        for r in range(args.rounds):
            order = ("on", "off") if r % 2 == 0 else ("off", "on")
            got = {mode: one_process(mode, work, extra) for mode in order}
            rows.append(got)
            print(f"  round {r + 1:2d}: on {got['on']:.3f} s, off {got['off']:.3f} s, "
                  f"{got['on'] / got['off'] - 1:+.1%}", flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    ratios = [row["on"] / row["off"] - 1 for row in rows]
    lo, hi = median_interval(ratios)
    med = statistics.median(ratios)
    t = Table(f"the worker's processing CPU, {args.rounds} paired rounds, {args.passes} passes x 3 cars "
              f"({'every commit pools' if args.pool_delay_s == 0 else 'a backlog'}); {cpu_model()}",
              ["", "median", "min", "max"])
    for mode in ("on", "off"):
        xs = [row[mode] for row in rows]
        t.add(f"events {mode} (s)", f"{statistics.median(xs):.3f}", f"{min(xs):.3f}", f"{max(xs):.3f}")
    t.add("on / off - 1", f"{med:+.1%}", f"{min(ratios):+.1%}", f"{max(ratios):+.1%}")
    t.show()
    # the fastest run of each is the one least disturbed by the rest of the machine
    fastest = min(row["on"] for row in rows) / min(row["off"] for row in rows) - 1
    print(f"\nthe fastest 'on' against the fastest 'off': {fastest:+.1%}")
    if hi <= TARGET_EVENTS_EXTRA:
        word = verdict(True)
    elif lo > TARGET_EVENTS_EXTRA:
        word = verdict(False)
    else:
        word = "WITHIN NOISE (the interval holds the target)"
    print(f"event stage adds <= {TARGET_EVENTS_EXTRA:.0%} (CPU seconds, median of on / off - 1 over the rounds): "
          f"{med:+.1%}, 95 % interval for the median {lo:+.1%} to {hi:+.1%}  {word}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
