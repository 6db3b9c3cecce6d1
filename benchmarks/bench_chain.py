#!/usr/bin/env python
"""Throughput of the estimator chain on a long drive, next to a scipy.signal.dlsim baseline.

Run from the repository root::

    .venv/bin/python benchmarks/bench_chain.py                 # 2 h at 1 kHz (7.2 M samples)
    .venv/bin/python benchmarks/bench_chain.py --hours 0.5 --rate 500
    .venv/bin/python benchmarks/bench_chain.py --sim-minutes 10   # simulate 10 min, tile to --hours

What is measured (one process, one thread: the BLAS/OpenMP thread counts are
set to 1 before numpy is imported):

1. Input: a drive simulated with ``roadahead_sim.drive.simulate_drive`` (the
   nonlinear quarter car) over an ISO 8608 class C road, speed 20 +- 4 m/s
   with a stop every 30 min. Road features (potholes, bumps, joints) are placed
   every 60-90 m (``roadahead_sim.event_validation.random_features``, the
   tyre's envelope: ``roadahead_sim.features.place_features``) so that the
   event detector has work; ``--no-features`` drives the plain road. The
   simulation time is reported. With
   ``--sim-minutes`` a shorter drive is simulated and tiled to the requested
   length (the chain's cost does not depend on the content).
2. Whole chain: ``TripProcessor`` (cached chain, construction included) fed
   in ``--chunk-seconds`` chunks of the raw arrays (sprung acceleration,
   deflection, damper current, wheel speed), then ``finish()``: filter,
   spatial resampling, windows (Welch, response correction, ISO 8608 fits,
   IRI), the road events (``seconds['events']``, its share of the whole) and
   the drive result. Samples per second. The same chain with the event stage
   off (``ProcessingConfig(events=False)``) runs in the same process, its runs
   alternating with those of the default chain (a shared machine's load then
   falls on both alike); the best of each and their ratio are reported.
3. Filter stage alone: ``RoadChain.run`` over the same chunks (state carried),
   split into deflection velocity, damper map and observer + rebuild SOS.
4. Baseline, same run: the same discrete chain with ``scipy.signal.dlsim``:
   ``control.c2d(chain.continuous, 1/fs, 'tustin')`` driven by the four
   inputs ``[d, a_s, v, F]`` (and ``v`` itself by dlsim of
   ``chain.velocity_continuous``), on a ``--baseline-seconds`` slice. Its
   output is checked against the SOS output (relative rms < 1e-6).
5. Synthesis: ``hinf_observer``, ``build_chain`` cold, ``chain_for`` cold
   (after ``clear_chain_cache()``) and cached, for three cars at several
   sample rates.
6. If the whole chain is below the target, a cProfile breakdown of it.

Targets (the issues): whole chain >= 10 M samples/s per core; >= 30 times the
dlsim implementation; the event stage adds at most 10 % to the whole chain
(issue 11: best with events / best without - 1).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS",
             "VECLIB_MAXIMUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import cProfile
import datetime as _dt
import json
import platform
import pstats
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # benchmarks/, also when imported as a module
from _report import TARGET_EVENTS_EXTRA, Table, cpu_model, verdict  # benchmarks/_report.py

TARGET_SAMPLES_PER_S = 10e6
TARGET_RATIO = 30.0
EQUALITY_TOL = 1e-6


# ----------------------------------------------------------------------------- helpers
def thread_info() -> str:
    try:
        import threadpoolctl
    except ImportError:
        blas = np.show_config(mode="dicts").get("Build Dependencies", {}).get("blas", {})
        return (f"threadpoolctl not installed; numpy BLAS {blas.get('name', '?')} {blas.get('version', '')}, "
                f"OPENBLAS_NUM_THREADS={os.environ['OPENBLAS_NUM_THREADS']} OMP_NUM_THREADS="
                f"{os.environ['OMP_NUM_THREADS']} MKL_NUM_THREADS={os.environ['MKL_NUM_THREADS']}")
    info = threadpoolctl.threadpool_info()
    return "; ".join(f"{i.get('internal_api')} {i.get('version')} threads={i.get('num_threads')}" for i in info) \
        or "threadpoolctl: no native thread pools loaded"


def load_info() -> str:
    """The 1/5/15-min load average against the CPUs: a busy machine slows every figure below."""
    try:
        la = os.getloadavg()
    except OSError:
        return "load average unknown"
    return f"load average {la[0]:.2f} / {la[1]:.2f} / {la[2]:.2f} on {os.cpu_count()} CPUs"


def msps(n: int, seconds: float) -> float:
    return n / seconds / 1e6 if seconds > 0 else float("inf")


def rel_rms(x: np.ndarray, ref: np.ndarray) -> float:
    return float(np.sqrt(np.mean((x - ref) ** 2)) / np.sqrt(np.mean(ref ** 2)))


def fmt_s(seconds: float) -> str:
    if seconds < 1e-3:
        return f"{seconds * 1e6:8.1f} us"
    if seconds < 1.0:
        return f"{seconds * 1e3:8.1f} ms"
    return f"{seconds:8.2f} s "


# ----------------------------------------------------------------------------- input
def make_input(args, car):
    """Raw arrays of a simulated drive of ``args.hours`` at ``args.rate`` (tiled if --sim-minutes)."""
    from roadahead_sim.drive import simulate_drive
    from roadahead_sim.roads import iso8608_road
    from roadahead_sim.speed import speed_profile

    fs = float(args.rate)
    n_total = int(round(args.hours * 3600.0 * fs))
    sim_s = args.hours * 3600.0 if args.sim_minutes is None else min(args.sim_minutes * 60.0, args.hours * 3600.0)
    stops = list(np.arange(1800.0, sim_s - 60.0, 1800.0))
    prof = speed_profile(20.0, duration_s=sim_s, swing_mps=4.0, swing_period_s=90.0, stops_s=stops)
    t0 = time.perf_counter()
    road = iso8608_road("C", length_m=float(prof.distance_m(sim_s)) + 200.0, rng=args.seed)
    n_features = 0
    if not args.no_features:  # potholes, bumps and joints every 60-90 m: the event detector's work
        from roadahead_sim.event_validation import random_features
        from roadahead_sim.features import place_features

        road, placed = place_features(road, random_features(np.random.default_rng(args.seed + 2), road.length_m))
        n_features = len(placed)
    t1 = time.perf_counter()
    drive = simulate_drive(car, road, speed_mps=prof, sample_rate_hz=fs, duration_s=sim_s, rng=args.seed + 1)
    t2 = time.perf_counter()
    arrays = {"sprung_accel_mps2": drive.sprung_accel_mps2, "deflection_m": drive.deflection_m,
              "damper_current_a": drive.damper_current_a, "speed_mps": drive.measured_speed_mps}
    info = {"simulated_s": sim_s, "simulated_samples": drive.n_samples, "road_s": t1 - t0, "simulate_s": t2 - t1,
            "internal_rate_hz": drive.internal_rate_hz, "distance_km": float(drive.distance_m[-1] / 1e3),
            "stops_s": stops, "features": n_features}
    del drive, road
    if arrays["deflection_m"].size < n_total:
        reps = int(np.ceil(n_total / arrays["deflection_m"].size))
        arrays = {k: np.ascontiguousarray(np.tile(v, reps)[:n_total]) for k, v in arrays.items()}
        info["tiled"] = reps
    else:
        arrays = {k: np.ascontiguousarray(v[:n_total]) for k, v in arrays.items()}
        info["tiled"] = 1
    info["samples"] = n_total
    return arrays, info


def chunks(n: int, step: int):
    for i in range(0, n, step):
        yield slice(i, min(i + step, n))


# ----------------------------------------------------------------------------- measurements
def whole_chain(car, fs, chain, x, chunk, repeats, config=None):
    from estimator.trip import TripProcessor

    n = x["deflection_m"].size
    runs = []
    for _ in range(repeats):
        c0 = time.process_time()
        t0 = time.perf_counter()
        tp = TripProcessor(car, fs, config, chain=chain)
        t_init = time.perf_counter() - t0
        for sl in chunks(n, chunk):
            tp.feed(sprung_accel_mps2=x["sprung_accel_mps2"][sl], deflection_m=x["deflection_m"][sl],
                    speed_mps=x["speed_mps"][sl], damper_current_a=x["damper_current_a"][sl])
        res = tp.finish()
        runs.append((time.perf_counter() - t0, t_init, dict(tp.seconds, cpu=time.process_time() - c0), res))
    best = min(runs, key=lambda r: r[0])
    return best, [r[0] for r in runs]


def filter_stage(chain, x, chunk, repeats):
    n = x["deflection_m"].size
    d, a, i = x["deflection_m"], x["sprung_accel_mps2"], x["damper_current_a"]

    def run_chunked():
        st = chain.initial_state()
        t0 = time.perf_counter()
        for sl in chunks(n, chunk):
            chain.run(deflection_m=d[sl], sprung_accel_mps2=a[sl], damper_current_a=i[sl], state=st)
        return time.perf_counter() - t0

    def split():
        st = chain.initial_state()
        tv = tf = tr = 0.0
        for sl in chunks(n, chunk):
            t0 = time.perf_counter()
            v = chain.deflection_velocity(d[sl], st)
            t1 = time.perf_counter()
            f = chain.damper_force(v, i[sl])
            t2 = time.perf_counter()
            chain.road(d[sl], a[sl], v, f, st)
            t3 = time.perf_counter()
            tv, tf, tr = tv + t1 - t0, tf + t2 - t1, tr + t3 - t2
        return tv, tf, tr

    times = [run_chunked() for _ in range(repeats)]
    parts = min((split() for _ in range(repeats)), key=sum)
    t0 = time.perf_counter()
    chain.run(deflection_m=d, sprung_accel_mps2=a, damper_current_a=i)
    t_one = time.perf_counter() - t0
    return min(times), times, parts, t_one


def dlsim_baseline(chain, x, n_base, repeats):
    import control
    from scipy import signal

    fs = chain.sample_rate_hz
    d = x["deflection_m"][:n_base]
    a = x["sprung_accel_mps2"][:n_base]
    cur = x["damper_current_a"][:n_base]
    # SOS reference on the same slice, from rest
    road_sos, v_sos, f_sos, _ = chain.run(deflection_m=d, sprung_accel_mps2=a, damper_current_a=cur)
    t_sos = min(_timed(lambda: chain.run(deflection_m=d, sprung_accel_mps2=a, damper_current_a=cur))
                for _ in range(repeats))

    def obs_only():
        st = chain.initial_state()
        chain.road(d, a, v_sos, f_sos, st)
    t_sos_obs = min(_timed(obs_only) for _ in range(repeats))

    t0 = time.perf_counter()
    disc = control.c2d(chain.continuous, 1.0 / fs, method="tustin")
    vel = control.c2d(chain.velocity_continuous, 1.0 / fs, method="tustin")
    out_sos = getattr(chain, "output_sos", None)
    if out_sos is not None:  # the output low-pass on the rebuilt road, in series, as state space too
        lp = control.ss(*signal.zpk2ss(*signal.sos2zpk(out_sos)), 1.0 / fs)
        disc = control.series(disc, lp)
    t_c2d = time.perf_counter() - t0
    obs = (np.asarray(disc.A), np.asarray(disc.B), np.asarray(disc.C), np.asarray(disc.D), 1.0 / fs)
    velm = (np.asarray(vel.A), np.asarray(vel.B), np.asarray(vel.C), np.asarray(vel.D), 1.0 / fs)
    # (a) the observer alone on the same four inputs as the SOS run
    t0 = time.perf_counter()
    _, y_obs, _ = signal.dlsim(obs, np.column_stack([d, a, v_sos, f_sos]))
    t_dl_obs = time.perf_counter() - t0
    # (b) the whole filter stage done the dlsim way: v by dlsim, the damper map, the observer by dlsim
    t0 = time.perf_counter()
    _, v_dl, _ = signal.dlsim(velm, d)
    v_dl = v_dl[:, 0]
    t1 = time.perf_counter()
    f_dl = chain.damper_force(v_dl, cur)
    t2 = time.perf_counter()
    _, y_dl, _ = signal.dlsim(obs, np.column_stack([d, a, v_dl, f_dl]))
    t3 = time.perf_counter()
    return {
        "samples": n_base, "states": disc.nstates, "c2d_s": t_c2d,
        "sos_run_s": t_sos, "sos_observer_s": t_sos_obs,
        "dlsim_observer_s": t_dl_obs, "dlsim_chain_s": t3 - t0,
        "dlsim_velocity_s": t1 - t0, "dlsim_map_s": t2 - t1, "dlsim_obs_in_chain_s": t3 - t2,
        "rel_rms_observer": rel_rms(y_obs[:, 0], road_sos),
        "rel_rms_chain": rel_rms(y_dl[:, 0], road_sos),
        "rel_rms_velocity": rel_rms(v_dl, v_sos),
        "output_lowpass_sections": 0 if out_sos is None else int(out_sos.shape[0]),
    }


def n_sections(chain, velocity=False) -> str | int:
    """Second-order sections per sample: the 4 input paths (+ output low-pass) (+ velocity)."""
    paths = [s.shape[0] for s in chain.input_sos]
    out = getattr(chain, "output_sos", None)
    n_out = 0 if out is None else out.shape[0]
    if velocity:
        return int(sum(paths) + n_out + chain.velocity_sos.shape[0])
    return f"{sum(paths)} in 4 paths ({'+'.join(map(str, paths))})" + (f" + {n_out} output low-pass" if n_out else "")


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def synthesis_cars():
    from estimator.vehicle import THESIS_QUARTER_CAR, QuarterCar

    thesis = THESIS_QUARTER_CAR
    suv = QuarterCar(850.0, 75.0, 70_000.0, 380_000.0, thesis.damper.scaled(1.5))
    small = QuarterCar(280.0, 32.0, 22_000.0, 200_000.0, thesis.damper.scaled(0.55))
    return [("thesis car", thesis), ("SUV", suv), ("small car", small)]


def synthesis(rates, repeats):
    from estimator.chain import build_chain, chain_for, clear_chain_cache
    from estimator.observer import hinf_observer

    rows = []
    for name, car in synthesis_cars():
        hinf = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            des = hinf_observer(car)
            hinf.append((time.perf_counter() - t0, des.synthesis_seconds, des.gamma))
        for fs in rates:
            builds, colds, cached = [], [], []
            for _ in range(repeats):
                clear_chain_cache()
                t0 = time.perf_counter()
                build_chain(car, fs)
                builds.append(time.perf_counter() - t0)
                clear_chain_cache()
                t0 = time.perf_counter()
                ch = chain_for(car, fs)
                colds.append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                k = 2000
                for _ in range(k):
                    assert chain_for(car, fs) is ch
                cached.append((time.perf_counter() - t0) / k)
            rows.append({
                "model": name, "fs_hz": fs, "body_hz": car.body_frequency_hz(),
                "wheel_hz": car.wheel_hop_frequency_hz(),
                "hinf_observer_s": statistics.median(h[0] for h in hinf),
                "hinfsyn_child_s": statistics.median(h[1] for h in hinf), "gamma": hinf[0][2],
                "build_chain_cold_s": statistics.median(builds), "chain_for_cold_s": statistics.median(colds),
                "chain_for_cached_s": statistics.median(cached),
                "sections": n_sections(ch, velocity=True),
            })
    clear_chain_cache()
    return rows


_BUCKETS = [  # (label, file suffix, function name); cumulative times, nested entries overlap their parents
    ("filter: RoadChain.run", "chain.py", "run"),
    ("  deflection velocity: RoadChain.deflection_velocity", "chain.py", "deflection_velocity"),
    ("  damper map: DamperMap.force_n", "vehicle.py", "force_n"),
    ("  observer + rebuild: RoadChain.road", "chain.py", "road"),
    ("spatial: trip._resample", "trip.py", "_resample"),
    ("spatial: TripProcessor._moving_average", "trip.py", "_moving_average"),
    ("windows: TripProcessor._windows (all)", "trip.py", "_windows"),
    ("  Welch: spectrum.welch_displacement_psd_batch", "spectrum.py", "welch_displacement_psd_batch"),
    ("  speed quantiles: windows._row_quantiles", "windows.py", "_row_quantiles"),
    ("  noise tables: windows._noise_tables", "windows.py", "_noise_tables"),
    ("  gains: windows._interp_two (compiled)", "windows.py", "_interp_two"),
    ("  correction: windows._corrected_batch", "windows.py", "_corrected_batch"),
    ("  ISO fits: windows._whittle_fits (compiled)", "windows.py", "_whittle_fits"),
    ("  pooling: spectrum.to_log_grid_batch", "spectrum.py", "to_log_grid_batch"),
    ("  IRI: windows._iri_batch", "windows.py", "_iri_batch"),
    ("    of it iri.iri_m_per_km_batch", "iri.py", "iri_m_per_km_batch"),
    ("events: EventDetector.feed", "events.py", "feed"),
    ("events: EventDetector.finish", "events.py", "finish"),
    ("drive result: TripProcessor.finish", "trip.py", "finish"),
]


def profile_whole_chain(car, fs, chain, x, chunk, n_prof, top):
    from estimator.trip import TripProcessor

    sub = {k: v[:n_prof] for k, v in x.items()}

    def go():
        tp = TripProcessor(car, fs, chain=chain)
        for sl in chunks(n_prof, chunk):
            tp.feed(sprung_accel_mps2=sub["sprung_accel_mps2"][sl], deflection_m=sub["deflection_m"][sl],
                    speed_mps=sub["speed_mps"][sl], damper_current_a=sub["damper_current_a"][sl])
        return tp.finish()

    prof = cProfile.Profile()
    prof.enable()
    res = go()
    prof.disable()
    st = pstats.Stats(prof)
    total = max(v[3] for k, v in st.stats.items() if k[2] == "go") if any(k[2] == "go" for k in st.stats) else None
    buckets = []
    for label, fsuffix, fname in _BUCKETS:
        cum = sum(v[3] for k, v in st.stats.items() if k[2] == fname and k[0].endswith(fsuffix))
        calls = sum(v[1] for k, v in st.stats.items() if k[2] == fname and k[0].endswith(fsuffix))
        buckets.append((label, calls, cum))
    tops = sorted(((v[2], v[1], f"{os.path.basename(k[0])}:{k[1]}({k[2]})") for k, v in st.stats.items()),
                  reverse=True)[:top]
    return total, buckets, tops, len(res.windows)


# ----------------------------------------------------------------------------- main
def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--hours", type=float, default=2.0, help="drive length [h] (default 2)")
    p.add_argument("--rate", type=float, default=1000.0, help="sample rate [Hz] (default 1000)")
    p.add_argument("--chunk-seconds", type=float, default=60.0, help="feed chunk [s] (default 60)")
    p.add_argument("--sim-minutes", type=float, default=None,
                   help="simulate only this long and tile it to --hours (default: simulate it all)")
    p.add_argument("--baseline-seconds", type=float, default=60.0, help="dlsim slice [s] (default 60)")
    p.add_argument("--repeats", type=int, default=5, help="repeats of each timing; the best is reported (default 5)")
    p.add_argument("--synthesis-rates", default="200,500,1000", help="sample rates for the synthesis table [Hz]")
    p.add_argument("--synthesis-repeats", type=int, default=3, help="median over this many (default 3)")
    p.add_argument("--no-synthesis", action="store_true")
    p.add_argument("--profile", choices=("auto", "yes", "no"), default="auto",
                   help="cProfile breakdown of the whole chain (auto: when below the target)")
    p.add_argument("--profile-minutes", type=float, default=10.0, help="drive length profiled [min]")
    p.add_argument("--no-features", action="store_true",
                   help="drive the plain ISO 8608 road, without potholes, bumps and joints")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--json", default=None, help="also write the figures to this JSON file")
    args = p.parse_args(argv)

    import control
    import numba
    import scipy
    import slycot

    from estimator.chain import chain_for, clear_chain_cache
    from estimator.vehicle import THESIS_QUARTER_CAR

    out: dict = {}
    now = _dt.datetime.now().astimezone()
    aff = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print("RoadAhead chain benchmark")
    print(f"  date      {now.isoformat(timespec='seconds')}")
    print(f"  machine   {cpu_model()}, nproc {aff} (os.cpu_count {os.cpu_count()}), {platform.machine()}, "
          f"{platform.system()} {platform.release()}")
    print(f"  software  Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
          f"control {control.__version__}, slycot {slycot.__version__}, numba {numba.__version__}")
    print(f"  threads   {thread_info()}")
    print(f"  load      {load_info()}")
    out["meta"] = {"date": now.isoformat(timespec="seconds"), "cpu": cpu_model(), "nproc": aff,
                   "python": platform.python_version(), "numpy": np.__version__, "scipy": scipy.__version__,
                   "control": control.__version__, "args": vars(args)}

    car = THESIS_QUARTER_CAR
    fs = float(args.rate)
    clear_chain_cache()
    t0 = time.perf_counter()
    chain = chain_for(car, fs)
    t_first_chain = time.perf_counter() - t0

    # ---- input
    t0 = time.perf_counter()
    x, info = make_input(args, car)
    t_input = time.perf_counter() - t0
    n = info["samples"]
    chunk = max(1, int(round(args.chunk_seconds * fs)))
    sim_rate = info["simulated_samples"] / info["simulate_s"]
    print(f"\nInput: {n:,} samples = {args.hours:g} h at {fs:g} Hz, thesis quarter car, ISO 8608 class C road, "
          f"20 +- 4 m/s, " + (f"stops at {', '.join(f'{s / 60:.0f}' for s in info['stops_s'])} min"
                              if info['stops_s'] else "no stops"))
    print(f"  simulated {info['simulated_s'] / 60:.1f} min ({info['simulated_samples']:,} samples, "
          f"{info['distance_km']:.1f} km, RK4 at {info['internal_rate_hz']:g} Hz): road {info['road_s']:.1f} s, "
          f"simulate_drive {info['simulate_s']:.1f} s ({sim_rate / 1e6:.2f} M output samples/s)")
    if info["tiled"] > 1:
        print(f"  TILED: the simulated drive is repeated {info['tiled']} times to reach {n:,} samples "
              f"(the chain's cost does not depend on the content)")
    print(f"  fed in chunks of {chunk:,} samples ({args.chunk_seconds:g} s); input prepared in {t_input:.1f} s")
    out["input"] = info

    # ---- whole chain
    chain.run(deflection_m=x["deflection_m"][:chunk], sprung_accel_mps2=x["sprung_accel_mps2"][:chunk],
              damper_current_a=x["damper_current_a"][:chunk])  # warm-up (lazy imports)
    from estimator.trip import ProcessingConfig

    # with and without the event stage, interleaved (a shared machine's load then falls on both alike),
    # after one short run of each: the first run of a configuration pays its lazy imports and tables
    head = {k: v[:2 * chunk] for k, v in x.items()}
    for config in (None, ProcessingConfig(events=False)):
        whole_chain(car, fs, chain, head, chunk, 1, config)
    with_events, without_events = [], []
    for _ in range(args.repeats):
        with_events.append(whole_chain(car, fs, chain, x, chunk, 1)[0])
        without_events.append(whole_chain(car, fs, chain, x, chunk, 1, ProcessingConfig(events=False))[0])
    t_whole, t_init, secs, res = min(with_events, key=lambda r: r[0])
    whole_times = [r[0] for r in with_events]
    t_no_events = min(r[0] for r in without_events)
    no_event_times = [r[0] for r in without_events]
    events_extra = t_whole / t_no_events - 1.0  # what the event stage adds to the whole chain
    events_share = secs.get("events", 0.0) / t_whole  # seconds['events'] of the best run with events
    whole_rate = n / t_whole
    nw = len(res.windows)
    fit = res.fit
    # ---- filter stage
    t_filter, filter_times, (tv, tf, tr), t_one = filter_stage(chain, x, chunk, args.repeats)
    filter_rate = n / t_filter
    # ---- baseline
    n_base = min(n, int(round(args.baseline_seconds * fs)))
    base = dlsim_baseline(chain, x, n_base, args.repeats)
    dl_chain_rate = n_base / base["dlsim_chain_s"]
    dl_obs_rate = n_base / base["dlsim_observer_s"]
    sos_obs_rate = n_base / base["sos_observer_s"]

    t = Table(f"Throughput, single thread ({n:,} samples; best of {args.repeats}; M samples/s)",
              ["stage", "time", "M samples/s", "x dlsim chain"])
    t.add(f"whole chain: TripProcessor.feed x {len(range(0, n, chunk))} + finish", fmt_s(t_whole),
          f"{whole_rate / 1e6:.2f}", f"{whole_rate / dl_chain_rate:.1f}")
    t.add("  same runs, process CPU time of the best (time.process_time)", fmt_s(secs["cpu"]),
          f"{msps(n, secs['cpu']):.2f}", "")
    t.add("  of it: TripProcessor() with cached chain", fmt_s(t_init), "", "")
    t.add("  of it: seconds['filter'] (RoadChain.run, damper-map slope)", fmt_s(secs["filter"]),
          f"{msps(n, secs['filter']):.2f}", "")
    t.add("  of it: seconds['spatial'] (resample, moving average)", fmt_s(secs["spatial"]),
          f"{msps(n, secs['spatial']):.2f}", "")
    t.add(f"  of it: seconds['spectrum'] (windows + finish: {nw}, {secs['spectrum'] / max(nw, 1) * 1e6:.0f} us each)",
          fmt_s(secs["spectrum"]), f"{msps(n, secs['spectrum']):.2f}", "")
    t.add(f"  of it: seconds['events'] (road events: {len(res.events)} found)", fmt_s(secs.get("events", 0.0)),
          f"{msps(n, secs.get('events', 0.0)):.2f}", f"{events_share:.1%} of the whole")
    t.add("whole chain without events (ProcessingConfig(events=False), runs alternating)", fmt_s(t_no_events),
          f"{msps(n, t_no_events):.2f}", f"with: {events_extra:+.1%}")
    t.add("filter stage alone: RoadChain.run in chunks", fmt_s(t_filter), f"{filter_rate / 1e6:.2f}",
          f"{filter_rate / dl_chain_rate:.0f}")
    t.add("  deflection velocity (1 SOS)", fmt_s(tv), f"{msps(n, tv):.1f}", "")
    t.add("  damper map (DamperMap.force_n, compiled)", fmt_s(tf), f"{msps(n, tf):.1f}", "")
    t.add(f"  observer + rebuild SOS: {n_sections(chain)}", fmt_s(tr),
          f"{msps(n, tr):.1f}", "")
    t.add("filter stage, one call on all samples", fmt_s(t_one), f"{msps(n, t_one):.2f}", "")
    t.add(f"dlsim chain on {n_base:,} samples (v, map, observer)", fmt_s(base["dlsim_chain_s"]),
          f"{dl_chain_rate / 1e6:.3f}", "1.0")
    t.add(f"dlsim observer only ({base['states']} states, 4 inputs"
          f"{', incl. output low-pass' if base['output_lowpass_sections'] else ''})", fmt_s(base["dlsim_observer_s"]),
          f"{dl_obs_rate / 1e6:.3f}", "")
    t.add(f"SOS observer only, same {n_base:,} samples", fmt_s(base["sos_observer_s"]),
          f"{sos_obs_rate / 1e6:.1f}", f"{sos_obs_rate / dl_obs_rate:.0f} (vs dlsim obs)")
    t.add(f"SOS RoadChain.run, same {n_base:,} samples", fmt_s(base["sos_run_s"]),
          f"{msps(n_base, base['sos_run_s']):.1f}", f"{n_base / base['sos_run_s'] / dl_chain_rate:.0f}")
    t.show()
    print(f"  whole-chain runs: {', '.join(f'{s:.3f} s' for s in whole_times)}; without events: "
          f"{', '.join(f'{s:.3f} s' for s in no_event_times)}; road features on the input: {info['features']}, "
          f"road events found: {len(res.events)}")
    print(f"  filter-stage runs: {', '.join(f'{s:.3f} s' for s in filter_times)}; {load_info()}")
    print(f"  drive result: {nw} windows, drive class {fit.iso_class if fit else None}, Gd(n0) "
          f"{fit.gd_n0_m3 * 1e6 if fit else float('nan'):.0f}e-6 m^3, IRI "
          f"{res.iri_m_per_km if res.iri_m_per_km is not None else float('nan'):.2f} m/km")
    same_or_not = ('same observer' if max(base['rel_rms_observer'], base['rel_rms_chain']) < EQUALITY_TOL
                   else 'DIFFERENT')
    print(f"  dlsim = SOS check on {n_base:,} samples: relative rms {base['rel_rms_observer']:.1e} (observer, same "
          f"inputs), {base['rel_rms_chain']:.1e} (whole filter stage), {base['rel_rms_velocity']:.1e} (velocity) "
          f"-> {same_or_not}"
          f" (tolerance {EQUALITY_TOL:g})")
    print(f"  c2d of the {base['states']}-state chain: {base['c2d_s'] * 1e3:.1f} ms; dlsim chain split: velocity "
          f"{base['dlsim_velocity_s']:.2f} s, map {base['dlsim_map_s'] * 1e3:.1f} ms, observer "
          f"{base['dlsim_obs_in_chain_s']:.2f} s")
    spw = fs * 50.0 / 20.0
    print(f"  note: at 20 m/s and {fs:g} Hz a 50 m window step is {spw:,.0f} samples, so the whole chain's rate is "
          f"about 1 / (filter time per sample + window time / {spw:,.0f})")
    out["throughput"] = {"samples": n, "whole_chain_s": t_whole, "whole_chain_runs_s": whole_times,
                         "whole_chain_msps": whole_rate / 1e6, "trip_processor_init_s": t_init,
                         "stage_seconds": secs, "windows": nw, "ms_per_window": secs["spectrum"] / max(nw, 1) * 1e3,
                         "filter_stage_s": t_filter, "filter_stage_msps": filter_rate / 1e6,
                         "filter_split_s": {"velocity": tv, "damper_map": tf, "observer_sos": tr},
                         "filter_one_call_s": t_one, "baseline": base,
                         "dlsim_chain_msps": dl_chain_rate / 1e6, "dlsim_observer_msps": dl_obs_rate / 1e6,
                         "drive_class": fit.iso_class if fit else None, "drive_iri": res.iri_m_per_km,
                         "without_events_s": t_no_events, "without_events_runs_s": no_event_times,
                         "events_extra": events_extra, "events_share": events_share,
                         "events_found": len(res.events), "road_features": info["features"]}

    # ---- synthesis
    if not args.no_synthesis:
        rates = [float(r) for r in args.synthesis_rates.split(",") if r.strip()]
        rows = synthesis(rates, args.synthesis_repeats)
        t = Table(f"Observer synthesis and chain build per model (median of {args.synthesis_repeats}; first "
                  f"chain_for of the process: {t_first_chain * 1e3:.0f} ms)",
                  ["model", "body/wheel Hz", "fs Hz", "hinf_observer", "of it SB10AD", "gamma",
                   "build_chain cold", "chain_for cold", "chain_for cached", "SOS"])
        for r in rows:
            t.add(r["model"], f"{r['body_hz']:.2f}/{r['wheel_hz']:.1f}", f"{r['fs_hz']:g}", fmt_s(r["hinf_observer_s"]),
                  fmt_s(r["hinfsyn_child_s"]), f"{r['gamma']:.3f}", fmt_s(r["build_chain_cold_s"]),
                  fmt_s(r["chain_for_cold_s"]), fmt_s(r["chain_for_cached_s"]), r["sections"])
        t.show()
        print("  hinf_observer: wall time incl. the forked, time-bounded child; 'of it SB10AD': "
              "hinfsyn inside the child. cold = after clear_chain_cache(); "
              "cached = a dict lookup keyed by the car's parameters.")
        out["synthesis"] = rows
        out["first_chain_for_s"] = t_first_chain

    # ---- targets
    ratio_filter = filter_rate / dl_chain_rate
    ratio_whole = whole_rate / dl_chain_rate
    ok_whole = whole_rate >= TARGET_SAMPLES_PER_S
    print("\nTargets")
    print(f"  whole chain >= {TARGET_SAMPLES_PER_S / 1e6:g} M samples/s per core : {whole_rate / 1e6:6.2f} M/s  "
          f"{verdict(ok_whole)}")
    print(f"  filter stage >= {TARGET_SAMPLES_PER_S / 1e6:g} M samples/s per core: {filter_rate / 1e6:6.2f} M/s  "
          f"{verdict(filter_rate >= TARGET_SAMPLES_PER_S)}")
    print(f"  >= {TARGET_RATIO:g} x dlsim, filter stage vs dlsim chain         : {ratio_filter:6.0f} x     "
          f"{verdict(ratio_filter >= TARGET_RATIO)}")
    print(f"  >= {TARGET_RATIO:g} x dlsim, SOS observer vs dlsim observer      : "
          f"{sos_obs_rate / dl_obs_rate:6.0f} x     "
          f"{verdict(sos_obs_rate / dl_obs_rate >= TARGET_RATIO)}")
    print(f"  >= {TARGET_RATIO:g} x dlsim, whole chain vs dlsim chain          : {ratio_whole:6.1f} x     "
          f"{verdict(ratio_whole >= TARGET_RATIO)}")
    print(f"  dlsim output = SOS output (rel rms < {EQUALITY_TOL:g})           : "
          f"{max(base['rel_rms_observer'], base['rel_rms_chain']):.1e}   "
          f"{verdict(max(base['rel_rms_observer'], base['rel_rms_chain']) < EQUALITY_TOL)}")
    ok_events = events_extra <= TARGET_EVENTS_EXTRA
    print(f"  event stage adds <= {TARGET_EVENTS_EXTRA:.0%} (best with / best without - 1)  : "
          f"{events_extra:+6.1%}     {verdict(ok_events)}  (seconds['events'] {events_share:.1%} of the whole)")
    out["targets"] = {"events_extra_met": ok_events,
                      "whole_chain_met": ok_whole, "filter_stage_met": filter_rate >= TARGET_SAMPLES_PER_S,
                      "ratio_filter_vs_dlsim": ratio_filter, "ratio_whole_vs_dlsim": ratio_whole,
                      "ratio_observer_vs_dlsim": sos_obs_rate / dl_obs_rate}

    # ---- profile
    if args.profile == "yes" or (args.profile == "auto" and not ok_whole):
        n_prof = min(n, int(round(args.profile_minutes * 60.0 * fs)))
        total, buckets, tops, nwp = profile_whole_chain(car, fs, chain, x, chunk, n_prof, 15)
        t = Table(f"cProfile of the whole chain on {n_prof:,} samples ({nwp} windows; cumulative seconds, "
                  f"nested rows are part of the row above; profiler overhead included)",
                  ["where", "calls", "seconds", "share"])
        for label, calls, cum in buckets:
            t.add(label, calls, f"{cum:.3f}", f"{cum / total * 100:5.1f} %" if total else "")
        t.add("total", "", f"{total:.3f}" if total else "?", "100.0 %")
        t.show()
        t = Table("  top functions by own time", ["function", "calls", "own seconds"])
        for own, calls, name in tops:
            t.add(name, calls, f"{own:.3f}")
        t.show()
        out["profile"] = {"samples": n_prof, "total_s": total,
                          "buckets": [{"where": b[0].strip(), "calls": b[1], "seconds": b[2]} for b in buckets],
                          "top_own": [{"function": s, "calls": c, "seconds": o} for o, c, s in tops]}

    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1, default=float)
        print(f"\nfigures written to {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
