#!/usr/bin/env python
"""Resident memory of the embedded service, the worker in child processes against the worker in threads.

Run from the repository root::

    .venv/bin/python benchmarks/worker_memory.py

For each ``ROADAHEAD_EMBEDDED_WORKER`` (process, then thread): a live server (``uvicorn``, fresh SQLite,
``worker_threads=2``), its RSS idle, then after registering a vehicle (which synthesises the observer in the
API process) and processing one 20 s trip; the API process's and each child's (``/proc/<pid>/status``).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import httpx  # noqa: E402  (after the path: the tests' factories live in the repository)

from tests.factories.batches import short_trip_batches  # noqa: E402
from tests.factories.processes import child_pids, start_live_server  # noqa: E402
from tests.factories.service import bearer, post_batch, register_vehicle  # noqa: E402

ADMIN = "a" * 32


def rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) / 1024
    return float("nan")


def show(mode: str, when: str, pid: int) -> None:
    kids = ", ".join(f"{rss_mb(k):.0f} MB" for k in child_pids(pid)) or "none"
    print(f"  worker in a {mode:7s} {when:14s} API {rss_mb(pid):5.0f} MB; children: {kids}")


def main() -> int:
    print("RSS of the embedded service (worker_threads=2):")
    for mode in ("process", "thread"):
        server = start_live_server(Path(tempfile.mkdtemp(prefix="worker-memory-")) / "live", admin_token=ADMIN,
                                   embedded_worker=mode, worker_threads=2)
        try:
            with httpx.Client(base_url=server.url, timeout=60) as c:
                show(mode, "idle", server.process.pid)
                car = register_vehicle(c, ADMIN)
                ids = [post_batch(c, car.token, d).json()["batch_id"] for d in short_trip_batches("rss", 20.0)]
                deadline = time.monotonic() + 120
                while any(c.get(f"/v1/batches/{b}", headers=bearer(car.token)).json()["status"]
                          not in ("done", "failed") for b in ids):
                    if time.monotonic() > deadline:
                        raise SystemExit("the trip was not processed in 120 s")
                    time.sleep(0.2)
                show(mode, "after a trip", server.process.pid)
        finally:
            server.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
