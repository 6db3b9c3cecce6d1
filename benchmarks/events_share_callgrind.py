#!/usr/bin/env python
"""The event stage's share of the whole chain in instructions (valgrind callgrind): repeatable on a busy machine.

Run from the repository root::

    .venv/bin/python benchmarks/events_share_callgrind.py                # 5 min at 500 Hz, ~5-10 min in all
    .venv/bin/python benchmarks/events_share_callgrind.py --minutes 2 --rate 1000

Wall times on a shared machine swing with its load; instruction counts do not (to a fraction of a
per cent). Three processes run under ``valgrind --tool=callgrind`` on the same saved drive:

* ``none``: the imports, the drive loaded, the chain (from the design cache: numpy only), a
  ``TripProcessor`` of each configuration warmed up on one chunk (lazy imports), nothing else;
* ``on``: the same, then the whole chain (``TripProcessor`` fed ``--chunk-seconds`` chunks, ``finish()``)
  with road events (the default ``ProcessingConfig``);
* ``off``: the same with ``ProcessingConfig(events=False)``.

(``none`` runs first and last; the smaller count is used: see the comment in :func:`main`.)

So ``on - none`` is the chain with events, ``off - none`` without, and ``(on - off) / (off - none)`` is
what the event stage adds (issue 11: at most 10 %). The drive (``prepare``, outside valgrind) is
``bench_chain.py``'s: the thesis car on an ISO 8608 class C road at 20 +- 4 m/s with a pothole, bump or
joint every 60-90 m (``--no-features``: the plain road). Instructions are not time (a cache miss
costs more than an add), but the two stages run the same kind of code (numpy and the compiled kernels).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # benchmarks/
from _callgrind import measure, report_share  # noqa: I001 (first: one thread per library)

import argparse  # noqa: E402


def prepare(args, work: Path) -> None:
    """The drive as .npz, and the chain's design and sections in a cache directory (``ROADAHEAD_CACHE_DIR``)."""
    import numpy as np
    from bench_chain import make_input

    from estimator.design_cache import cached_chain
    from estimator.vehicle import THESIS_QUARTER_CAR

    ns = argparse.Namespace(hours=args.minutes / 60.0, rate=args.rate, sim_minutes=None, seed=args.seed,
                            no_features=args.no_features)
    x, info = make_input(ns, THESIS_QUARTER_CAR)
    np.savez(work / "drive.npz", **x)
    cached_chain(THESIS_QUARTER_CAR, float(args.rate), directory=work / "cache")
    print(f"drive: {info['samples']:,} samples at {args.rate:g} Hz, {info['distance_km']:.1f} km, "
          f"{info['features']} road features")


def run(mode: str, work: Path, rate: float, chunk_seconds: float, warm: bool = False) -> None:
    """What each valgrind process runs (``--run MODE``)."""
    import numpy as np

    from estimator.design_cache import cached_chain
    from estimator.trip import ProcessingConfig, TripProcessor
    from estimator.vehicle import THESIS_QUARTER_CAR as car

    x = dict(np.load(work / "drive.npz"))
    chain, _hit, _s = cached_chain(car, rate, directory=work / "cache")
    chunk = int(round(chunk_seconds * rate))
    off = ProcessingConfig(events=False)

    def chain_run(config, n: int):
        tp = TripProcessor(car, rate, config, chain=chain)
        for i in range(0, n, chunk):
            sl = slice(i, min(i + chunk, n))
            tp.feed(sprung_accel_mps2=x["sprung_accel_mps2"][sl], deflection_m=x["deflection_m"][sl],
                    speed_mps=x["speed_mps"][sl], damper_current_a=x["damper_current_a"][sl])
        return tp.finish()

    for config in (None, off):  # warm-up, in every mode alike: lazy imports and the chain's tables
        chain_run(config, min(chunk, x["deflection_m"].size))
    # the detector's memos live on the chain (estimator.events): forgotten, so that the measured run sizes its
    # events as the first trip of a chain does, the warm-up's events included (the chain's road-gain table,
    # made once per chain, stays, as it did when the memos were per trip)
    for response in chain.event_responses.values():
        response.clear_memos()
    if warm:  # --warm: a later trip of the chain instead, the same drive driven once before, uncounted apart
        chain_run(None, x["deflection_m"].size)
    if mode != "none":
        res = chain_run(None if mode == "on" else off, x["deflection_m"].size)
        print(f"{mode}: {len(res.windows)} windows, {len(res.events)} events")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=5.0, help="drive length [min] (5)")
    ap.add_argument("--rate", type=float, default=500.0, help="sample rate [Hz] (500)")
    ap.add_argument("--chunk-seconds", type=float, default=60.0, help="feed chunk [s] (60)")
    ap.add_argument("--no-features", action="store_true", help="the plain road, without potholes, bumps, joints")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--keep", action="store_true", help="keep the work directory")
    ap.add_argument("--warm", action="store_true",
                    help="measure a later trip of the chain: the drive is run once with events before, in every "
                         "mode (the first trip's cost, the default, is the worst case)")
    ap.add_argument("--run", choices=("none", "on", "off"), help=argparse.SUPPRESS)  # internal: one valgrind process
    ap.add_argument("--work", type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.run:
        run(args.run, args.work, args.rate, args.chunk_seconds, warm=args.warm)
        return 0
    counts = measure(Path(__file__).resolve(), prefix="events-callgrind-", keep=args.keep,
                     prepare=lambda work: prepare(args, work),
                     extra_args=["--rate", str(args.rate), "--chunk-seconds", str(args.chunk_seconds)]
                     + (["--warm"] if args.warm else []),
                     extra_env=lambda work: {"ROADAHEAD_CACHE_DIR": str(work / "cache")})
    report_share(counts, "whole chain")
    return 0


if __name__ == "__main__":
    sys.exit(main())
