#!/usr/bin/env python
"""How the service's event pooling grows with the passes already stored (issue 11).

Run from the repository root::

    .venv/bin/python benchmarks/events_repool_growth.py 1 3 6     # passes per car (3 cars), one run each

For each number of passes per car: ``events_ingest_callgrind.py``'s input (the demo route with a feature every
60-90 m, 1 corner) accepted into a fresh database and processed in process, one ``process_batch`` at a time
in trip order, pooled after every commit (``event_pool_delay_s = 0``, as a worker that finds nothing else
pending does), with ``app.events.service.repool`` timed (CPU seconds of this process) on every commit. Each
commit pools every atom key near the cells it touched from every detection and pass span stored there, so
its cost grows with the passes stored; the first and the last third of the commits are printed apart.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # benchmarks/
import events_ingest_callgrind as ingest  # noqa: E402

import app.batches.event_queue as event_queue  # noqa: E402


def measure(passes: int) -> list[float]:
    """CPU seconds of each ``repool`` for ``passes`` per car."""
    work = Path(tempfile.mkdtemp(prefix=f"repool-growth-{passes}-"))
    try:
        ingest.prepare(argparse.Namespace(passes=passes, corners=1, no_features=False), work)
        seconds: list[float] = []
        real = event_queue.repool

        def timed(session, cells, h3_resolution):
            t0 = time.process_time()
            try:
                return real(session, cells, h3_resolution)
            finally:
                seconds.append(time.process_time() - t0)

        event_queue.repool = timed  # pool_queued_events looks it up in the module at each call
        try:
            ingest.run("on", work, pool_delay_s=0.0)  # pooled after every commit, as with nothing else pending
        finally:
            event_queue.repool = real
        return seconds
    finally:
        shutil.rmtree(work, ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("passes", type=int, nargs="*", default=[1, 3, 6], help="passes per car, one run each (1 3 6)")
    args = ap.parse_args(argv)
    rows = []
    for p in args.passes:
        s = measure(p)
        third = max(1, len(s) // 3)
        rows.append((p, len(s), sum(s), 1e3 * sum(s[:third]) / third, 1e3 * sum(s[-third:]) / third))
    print("\npasses a car  commits  repool total s  ms a commit, first third  ms a commit, last third")
    for p, n, total, first, last in rows:
        print(f"{p:12d}  {n:7d}  {total:14.3f}  {first:24.1f}  {last:23.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
