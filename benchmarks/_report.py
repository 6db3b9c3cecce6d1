"""Helpers shared by the benchmarks: the CPU model, a plain-text table, the target verdict, and the targets
more than one benchmark checks."""

from __future__ import annotations

import platform

#: Issue 11: the event stage (detection, and in the service event pooling) may add at most this fraction to
#: processing: the chain's time (bench_chain.py), its instructions (events_share_callgrind.py), the worker's
#: CPU per sample (bench_ingest.py).
TARGET_EVENTS_EXTRA = 0.10


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def verdict(ok: bool) -> str:
    return "MET" if ok else "NOT MET"


class Table:
    def __init__(self, title: str, columns: list[str]):
        self.title, self.columns, self.rows = title, columns, []

    def add(self, *cells):
        self.rows.append([str(c) for c in cells])

    def show(self):
        widths = [max(len(c), *(len(r[i]) for r in self.rows)) if self.rows else len(c)
                  for i, c in enumerate(self.columns)]
        print(f"\n{self.title}")
        print("  " + "  ".join(c.ljust(w) for c, w in zip(self.columns, widths, strict=False)))
        print("  " + "  ".join("-" * w for w in widths))
        for r in self.rows:
            print("  " + "  ".join(c.ljust(w) if i == 0 else c.rjust(w)
                                   for i, (c, w) in enumerate(zip(r, widths, strict=False))))
