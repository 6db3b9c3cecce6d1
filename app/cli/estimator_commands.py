"""The estimator's commands of ``roadahead``: process, profile analyze, simulate, example-model.

Thin: the inputs are read and checked by :mod:`estimator.io` (an ``.npz``, a model, a profile) and
:mod:`app.cli.batch_input` (batch JSON files, through the server's validator); their ``InputError``
becomes this tool's one error line, exit code 2. The work is the estimator's. The numeric core is imported
lazily, inside the commands, so ``--help`` is fast. ``simulate`` runs the simulator
(``roadahead_sim``, the optional extra ``[sim]``): without it, it exits 2 with a line that names the extra.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import typer

from app.cli.common import CliError, clean, dump_json, guard, needs_simulator, warn

if TYPE_CHECKING:
    from estimator.io import DriveInput

__all__ = ["register"]

profile_app = typer.Typer(help="Measured longitudinal road profiles.", no_args_is_help=True,
                          pretty_exceptions_enable=False)

OBSERVERS = ("hinf", "kalman")
AXLES = ("front", "rear")
CLASSES = tuple("ABCDEFGH")
#: Inputs longer than this get a progress bar (when stderr is a terminal). [s]
PROGRESS_MIN_S = 60.0


def register(app: typer.Typer) -> None:
    """Add these commands to ``app`` (the order of ``--help``: commands, then the ``profile`` group)."""
    app.command()(process)
    app.command()(simulate)
    app.command("example-model")(example_model)
    app.add_typer(profile_app, name="profile")


@contextmanager
def _input_errors() -> Iterator[None]:
    """:class:`estimator.io.InputError` (a file that cannot be used) as a :class:`CliError`, its message kept."""
    from estimator.io import InputError

    try:
        yield
    except InputError as exc:
        raise CliError(str(exc)) from None


#: Free memory glibc's malloc keeps at the top of its heap for ``process`` (``M_TOP_PAD``). [bytes]
MALLOC_TOP_PAD_BYTES = 64 << 20
_M_TOP_PAD = -2  # <malloc.h>


def _keep_freed_heap() -> None:
    """Ask glibc's malloc to keep :data:`MALLOC_TOP_PAD_BYTES` of freed heap for reuse (``mallopt(M_TOP_PAD)``).

    Why: processing allocates and frees arrays of ~0.1-1 MB a chunk and a window batch. A fresh process's
    malloc trims its heap as they are freed and grows it again for the next ones, so their pages are
    faulted in anew each time; with the pad they are reused, as in a warm process. The memory is the
    process's own and goes with it. Linux with glibc only (elsewhere nothing is done); never fails.
    """
    try:
        if not sys.platform.startswith("linux") or not (os.confstr("CS_GNU_LIBC_VERSION") or "").startswith("glibc"):
            return
        import ctypes

        ctypes.CDLL(None).mallopt(_M_TOP_PAD, MALLOC_TOP_PAD_BYTES)
    except (OSError, ValueError, AttributeError):  # no confstr name, no libc symbol: leave malloc as it is
        pass


_freeze_registered = False


def _freeze_at_exit() -> None:
    """At interpreter exit, move every object to gc's permanent generation before the final collections.

    Why: after processing, the interpreter's shutdown collections walk every object the imports made
    (typer's and numpy's, the CLI's own); :func:`gc.freeze` at exit (an atexit handler, so it runs only
    when the process ends, never inside a test run that invokes the command) leaves them to be freed
    with the process. Registered once.
    """
    global _freeze_registered
    if not _freeze_registered:
        import atexit
        import gc

        atexit.register(gc.freeze)
        _freeze_registered = True


def _choice(name: str, value: str, choices: tuple[str, ...], *, upper: bool = False) -> str:
    v = value.upper() if upper else value.lower()
    if v not in choices:
        raise CliError(f"{name} must be one of {', '.join(choices)}, {value!r} was given")
    return v


def _fmt_e6(x: float | None) -> str:
    return "-" if x is None else f"{x * 1e6:.1f}e-6"


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None or not math.isfinite(x) else format(x, spec)


# =========================================================================== process


def _load_model(path: Path):
    from estimator.io import read_json
    from estimator.vehicle import VehicleModel, VehicleModelError

    with _input_errors():
        data = read_json(path, "model")
    try:
        return VehicleModel.from_dict(data)
    except VehicleModelError as exc:
        raise CliError(f"invalid vehicle model {path}: {exc}") from None


def _show_progress(mode: bool | None, duration_s: float) -> bool:
    if mode is not None:
        return mode
    try:
        tty = sys.stderr.isatty()
    except (AttributeError, ValueError):
        tty = False
    return tty and duration_s > PROGRESS_MIN_S


def _chain(car, sample_rate_hz: float, observer: str, design_cache: bool):
    """The chain, its design and its sections read from the on-disk cache if there (no synthesis, no
    python-control, scipy.linalg or slycot import: ``estimator.design_cache.cached_chain``).

    Returns ``(chain, design source, seconds)``: the source is ``"cache"``, ``"synthesis"`` (and stored in the
    cache) or ``"synthesis, not cached"`` (``--no-design-cache``).
    """
    from estimator.chain import chain_for

    t0 = time.perf_counter()
    if not design_cache:
        return chain_for(car, sample_rate_hz, kind=observer), "synthesis, not cached", time.perf_counter() - t0
    from estimator.design_cache import cached_chain

    chain, hit, _ = cached_chain(car, sample_rate_hz, observer, warn=warn)
    return chain, "cache" if hit else "synthesis", time.perf_counter() - t0


def _run_processor(drive: DriveInput, car, *, observer: str, chunk_s: float, progress: bool,
                   design_cache: bool = True):
    from estimator.trip import TripProcessor

    chain, source, design_s = _chain(car, drive.sample_rate_hz, observer, design_cache)
    tp = TripProcessor(car, drive.sample_rate_hz, observer=observer, chain=chain,
                       force_measured=drive.damper_force_n is not None)
    tp.seconds["observer_design"] = design_s  # the processor was given the chain: count its making here
    step = max(1, int(round(chunk_s * drive.sample_rate_hz)))
    if progress:
        from rich.console import Console
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        console = Console(stderr=True)
        with Progress(TextColumn("processing"), BarColumn(),
                      TextColumn("{task.completed:.0f}/{task.total:.0f} s of drive"),
                      TimeRemainingColumn(), console=console, transient=True) as bar:
            task = bar.add_task("process", total=drive.duration_s)
            for sl, chunk in drive.chunks(step):
                tp.feed(**chunk)
                bar.update(task, completed=sl.stop / drive.sample_rate_hz)
    else:
        for _sl, chunk in drive.chunks(step):
            tp.feed(**chunk)
    return tp.finish(), source


def _summary(result: dict, info: dict) -> str:
    iso = result["iso8608"]
    lines = []
    src = info["source"]
    corner = f"corner {info['corner']}, " if info.get("corner") else ""
    lines.append(f"{src}  ({info['format']}, {corner}{info['axle']} axle, observer {info['observer']})")
    lines.append(f"  {info['duration_s']:.1f} s at {info['sample_rate_hz']:g} Hz, {result['samples']} samples, "
                 f"{len(result['windows'])} windows of 100 m")
    if iso["iso_class"] is None:
        lines.append("ISO 8608            no estimate (no complete 100 m window above 3 m/s)")
    else:
        lines.append(f"ISO 8608 class      {iso['iso_class']}   Gd(n0) = {_fmt_e6(iso['gd_n0_m3'])} m^3 (w = 2)")
        if iso["waviness"] is not None:
            lines.append(f"free-waviness fit   w = {iso['waviness']:.2f}, Gd(n0) = {_fmt_e6(iso['gd_n0_free_m3'])} "
                         f"m^3, class {iso['iso_class_free']}")
        lines.append(f"IRI                 {_fmt(result['iri_m_per_km'])} m/km")
        lines.append(f"band                {_fmt(iso['n_min_cycles_per_m'], '.3f')} - "
                     f"{_fmt(iso['n_max_cycles_per_m'], '.3f')} cycles/m")
        oct_ = [f"{b['n_c_cycles_per_m']:g}:{b['iso_class']}{'' if b['complete'] else '*'}"
                for b in result["octave_bands"] if b["iso_class"]]
        if oct_:
            lines.append(f"octave bands        {'  '.join(oct_)}   (* partly covered)")
    wins = result["windows"]
    if wins:
        counts: dict[str, int] = {}
        for w in wins:
            counts[w["iso_class"] or "-"] = counts.get(w["iso_class"] or "-", 0) + 1
        lines.append("windows by class    " + "  ".join(f"{k}: {v}" for k, v in sorted(counts.items())))
        shown = wins if len(wins) <= 25 else wins[:20]
        lines.append("   #   start-end m     class  Gd(n0) 1e-6 m^3   w     IRI m/km  speed m/s")
        for w in shown:
            g = "-" if w["gd_n0_m3"] is None else f"{w['gd_n0_m3'] * 1e6:.1f}"
            lines.append(f"  {w['index']:>3}  {w['start_m']:>6.0f}-{w['end_m']:<7.0f}  {w['iso_class'] or '-':^5}  "
                         f"{g:>15}  {_fmt(w['waviness']):>5}  {_fmt(w['iri_m_per_km']):>8}  "
                         f"{_fmt(w['mean_speed_mps'], '.1f'):>8}")
        if len(shown) < len(wins):
            lines.append(f"  ... {len(wins) - len(shown)} more (use --json for all)")
    lines.extend(_events_table(result.get("events", [])))
    s = result["seconds"]
    lines.append("timings             " + ", ".join(f"{k.replace('_', ' ')} {v:.2f} s" for k, v in s.items()))
    return "\n".join(lines)


def _events_out(events) -> list[dict]:
    """Road events as the JSON lists them: ``RoadEvent.to_dict()`` plus ``severity``."""
    from estimator.events import severity

    return [dict(e.to_dict(), severity=severity(e.amplitude_m)) for e in events]


def _events_table(events: list[dict]) -> list[str]:
    """A short table of road events (at most 25 rows) for the text output."""
    if not events:
        return ["road events         none"]
    lines = [f"road events         {len(events)}", "   at m     kind      amplitude mm  length m  severity  score"]
    for e in events[:25]:
        lines.append(f"  {e['distance_m']:>7.1f}  {e['kind']:<8}  {e['amplitude_m'] * 1e3:>12.1f}  "
                     f"{e['length_m']:>8.2f}  {e['severity']:<8}  {e['score']:>5.1f}")
    if len(events) > 25:
        lines.append(f"  ... {len(events) - 25} more (use --json for all)")
    return lines


@guard
def process(
    inputs: list[Path] = typer.Argument(..., metavar="INPUT...",
                                         help="An .npz drive, or batch JSON file(s) of one trip "
                                              "(or a directory of them)."),
    model: Path = typer.Option(..., "--model", "-m", help="Vehicle model JSON (the body of POST /v1/vehicle-models)."),
    axle: str | None = typer.Option(None, help="front or rear (default: from the corner, F* front, R* rear; "
                                                   "front for .npz)."),
    corner: str | None = typer.Option(None, help="Batch input: FL, FR, RL or RR (default: the first present)."),
    observer: str = typer.Option("hinf", help="hinf or kalman."),
    chunk_s: float = typer.Option(60.0, "--chunk-s", help="Feed the processor in chunks of this many seconds "
                                                         "(results do not depend on it)."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON on stdout."),
    progress: bool | None = typer.Option(None, "--progress/--no-progress",
                                            help="Progress bar on stderr (default: when stderr is a terminal "
                                                 "and the drive is longer than 60 s)."),
    design_cache: bool = typer.Option(True, "--design-cache/--no-design-cache",
                                      help="Keep observer designs in $ROADAHEAD_CACHE_DIR, else "
                                           "$XDG_CACHE_HOME/roadahead, else ~/.cache/roadahead: only the "
                                           "first run for a car synthesises."),
) -> None:
    """Process one corner of a drive: ISO 8608 class, Gd(n0), waviness, IRI, windows."""
    from app.contract.constants import CORNERS
    from estimator.io import read_npz_drive

    observer = _choice("--observer", observer, OBSERVERS)
    axle = None if axle is None else _choice("--axle", axle, AXLES)
    corner = None if corner is None else _choice("--corner", corner, CORNERS, upper=True)
    if not (math.isfinite(chunk_s) and chunk_s > 0):
        raise CliError(f"--chunk-s must be positive, {chunk_s!r} was given")
    _keep_freed_heap()
    npz = [p for p in inputs if p.suffix.lower() == ".npz"]
    vehicle = _load_model(model)
    if npz:
        if len(inputs) > 1:
            raise CliError("give one .npz file, or batch JSON files, not both or several .npz")
        if corner is not None:
            warn("--corner applies to batch input only; ignored for .npz")
        with _input_errors():
            drive = read_npz_drive(npz[0])
    else:
        from app.cli.batch_input import read_batch_trip  # the validator: not imported for an .npz

        with _input_errors():
            drive = read_batch_trip(inputs, corner)
    if drive.n_samples < drive.sample_rate_hz:
        raise CliError(f"{drive.source}: under one second of samples ({drive.n_samples} at "
                       f"{drive.sample_rate_hz:g} Hz)")
    if axle is None:
        axle = "rear" if (drive.corner or "F").startswith("R") else "front"
    for w in drive.warnings:
        warn(w)
    t0 = time.perf_counter()
    with _input_errors():  # an .npz's values are checked chunk by chunk as they are processed
        result, design_source = _run_processor(drive, vehicle.axle(axle), observer=observer, chunk_s=chunk_s,
                                               progress=_show_progress(progress, drive.duration_s),
                                               design_cache=design_cache)
    out = result.to_dict()
    out["events"] = _events_out(result.events)
    if not as_json:  # dump_json writes numpy values and non-finite floats itself, as clean would
        out = clean(out)
    out["seconds"]["wall"] = time.perf_counter() - t0
    info = {"source": drive.source, "format": drive.fmt, "model": vehicle.name, "axle": axle,
            "corner": drive.corner, "trip_id": drive.trip_id, "batches": drive.batches or None,
            "observer": observer, "observer_design": design_source, "sample_rate_hz": drive.sample_rate_hz,
            "duration_s": drive.duration_s,
            "damper_channel": "force" if drive.damper_force_n is not None else "current"}
    out["input"] = info
    if not result.windows:
        msg = (f"no complete 100 m window above 3 m/s in {drive.duration_s:.1f} s of drive: "
               "no ISO 8608 class or IRI")
        warn(msg)
        out["warnings"] = drive.warnings + [msg]
    else:
        out["warnings"] = drive.warnings
    if as_json:
        dump_json(out)
    else:
        typer.echo(_summary(out, info))
    _freeze_at_exit()


# =========================================================================== profile analyze


def _auto_segment_m(length_m: float) -> float:
    """Welch segment for a profile: long enough to resolve ISO 8608's lowest band edge, at most half the profile.

    The lowest trusted bin is ``MIN_RESOLVED_BIN / segment`` (estimator.spectrum), so a segment of
    ``3 / 0.011 = 273 m`` reaches 0.011 cycles/m; half the profile leaves three 50 %-overlapping segments.
    """
    from estimator import spectrum
    from estimator.iso8608 import ISO8608_BAND_CYCLES_PER_M

    return min(spectrum.MIN_RESOLVED_BIN / ISO8608_BAND_CYCLES_PER_M[0], length_m / 2.0)


def _analyze_profile(path: Path, elevation_unit: str, segment_m: float | None,
                     spacing_m: float | None) -> dict:
    from estimator import iri as iri_mod
    from estimator import iso8608, spectrum
    from estimator.io import existing_file
    from estimator.profile_io import ELEVATION_UNITS_M, ProfileError, load_profile, resample_uniform

    if elevation_unit not in ELEVATION_UNITS_M:
        raise CliError(f"--elevation-unit must be one of {', '.join(sorted(ELEVATION_UNITS_M))}, "
                       f"{elevation_unit!r} was given")
    if segment_m is not None and not (math.isfinite(segment_m) and segment_m > 0):
        raise CliError(f"--segment-m must be positive, {segment_m!r} was given")
    with _input_errors():
        existing_file(path, "profile")
    try:
        x, y = load_profile(path, elevation_unit)
        xu, yu = resample_uniform(x, y, spacing_m)
    except ProfileError as exc:
        raise CliError(str(exc)) from None
    except UnicodeDecodeError:
        raise CliError(f"profile {path} is not a text file") from None
    except OSError as exc:
        raise CliError(f"profile {path} cannot be read: {exc.strerror}") from None
    dx = float(xu[1] - xu[0])
    length = float(xu[-1] - xu[0])
    need = iri_mod.GOLDEN_CAR.initial_slope_length_m
    too_short = (f"profile {path} too short: {length:g} m ({x.size} points); the IRI needs at least "
                 f"{need:g} m (the Golden Car's initial slope)")
    if length < need:
        raise CliError(too_short)
    try:
        iri = iri_mod.iri_m_per_km(yu, dx)
    except ProfileError as exc:
        raise CliError(f"{too_short}: {exc}" if length < need + 2 * dx else f"profile {path}: {exc}") from None
    if segment_m is None:
        segment_m = _auto_segment_m(length)
    warnings: list[str] = []
    iso: dict[str, Any] = {"iso_class": None, "gd_n0_m3": None, "waviness": None, "gd_n0_free_m3": None,
                           "iso_class_free": None, "n_min_cycles_per_m": None, "n_max_cycles_per_m": None,
                           "segment_length_m": None, "n_segments": None, "n_bins": None}
    bands: list[dict] = []
    if segment_m > length:
        warnings.append(f"the profile ({length:g} m) is shorter than one Welch segment (--segment-m {segment_m:g}): "
                        "no ISO 8608 fit; pass a smaller --segment-m")
    else:
        try:
            psd = spectrum.welch_displacement_psd(yu, dx, segment_length_m=segment_m)
        except spectrum.SpectrumError as exc:
            raise CliError(f"--segment-m {segment_m:g}: {exc}") from None
        lo = max(iso8608.ISO8608_BAND_CYCLES_PER_M[0], psd.n_min_resolved_cycles_per_m)
        hi = min(iso8608.ISO8608_BAND_CYCLES_PER_M[1], 0.5 / dx)
        n, gd, dof = psd.n_cycles_per_m, psd.gd_m3, psd.dof
        sel = (n >= lo) & (n <= hi)
        iso.update(segment_length_m=psd.segment_length_m, n_segments=psd.n_segments)
        if np.count_nonzero(sel) < 3:
            warnings.append(f"fewer than 3 PSD bins in {lo:.3g}-{hi:.3g} cycles/m: no ISO 8608 fit")
        else:
            fit = iso8608.fit_gd_n0(n, gd, dof=dof, band=(lo, hi))
            iso.update(iso_class=fit.iso_class, gd_n0_m3=fit.gd_n0_m3, n_min_cycles_per_m=fit.n_min_cycles_per_m,
                       n_max_cycles_per_m=fit.n_max_cycles_per_m, n_bins=fit.n_bins)
            try:
                free = iso8608.fit_free_waviness(n, gd, dof=dof, band=(lo, hi))
                iso.update(waviness=free.waviness, gd_n0_free_m3=free.gd_n0_m3, iso_class_free=free.iso_class)
            except iso8608.Iso8608Error as exc:
                warnings.append(f"no free-waviness fit: {exc}")
            bands = [{"n_c_cycles_per_m": b.n_c_cycles_per_m,
                      "gd_m3": float(b.gd_m3) if np.isfinite(b.gd_m3) else None,
                      "iso_class": b.iso_class, "complete": b.complete, "n_bins": b.n_bins}
                     for b in iso8608.octave_bands(n, gd, band=(lo, hi))]
    from estimator.events import detect_profile_events

    # localized roughness: the detector on the profile itself; a profile has no chain, so no chain correction
    events = _events_out(detect_profile_events(xu, yu))
    return {"path": str(path), "points": int(x.size), "length_m": length, "spacing_m": dx,
            "elevation_unit": elevation_unit, "iri_m_per_km": iri, "iso8608": iso, "octave_bands": bands,
            "events": events, "events_note": "detected on the profile itself (no chain correction)",
            "warnings": warnings}


def _profile_summary(r: dict) -> str:
    iso = r["iso8608"]
    lines = [f"{r['path']}: {r['points']} points, {r['length_m']:.2f} m, resampled every {r['spacing_m']:.3g} m",
             f"IRI (ASTM E1926)    {r['iri_m_per_km']:.3f} m/km"]
    if iso["iso_class"] is None:
        lines.append("ISO 8608            no estimate")
    else:
        lines.append(f"ISO 8608, w = 2     class {iso['iso_class']}, Gd(n0) = {_fmt_e6(iso['gd_n0_m3'])} m^3")
        if iso["waviness"] is not None:
            lines.append(f"ISO 8608, free w    class {iso['iso_class_free']}, Gd(n0) = "
                         f"{_fmt_e6(iso['gd_n0_free_m3'])} m^3, w = {iso['waviness']:.2f}")
        lines.append(f"fit band            {iso['n_min_cycles_per_m']:.3f}-{iso['n_max_cycles_per_m']:.3f} cycles/m "
                     f"({iso['n_bins']} bins; Welch, {iso['n_segments']} segments of {iso['segment_length_m']:g} m)")
        lines.append("octave bands        n_c cycles/m   Gd m^3      class")
        for b in r["octave_bands"]:
            if b["iso_class"] is None:
                continue
            lines.append(f"                    {b['n_c_cycles_per_m']:<12g}   {b['gd_m3']:.3e}   {b['iso_class']}"
                         f"{'' if b['complete'] else '  (partly covered)'}")
    lines.extend(_events_table(r["events"]))
    lines.append("                    (events on the profile itself: no chain correction)")
    return "\n".join(lines)


@profile_app.command("analyze")
@guard
def profile_analyze(
    path: Path = typer.Argument(..., help="Two columns: distance [m] and elevation (comma or whitespace)."),
    elevation_unit: str = typer.Option("m", "--elevation-unit", help="Unit of the elevation column: m or mm."),
    segment_m: float | None = typer.Option(
        None, "--segment-m",
        help="Welch segment length [m]; the fit starts at 3 / segment cycles/m. "
             "Default: min(273 m, half the profile), which reaches ISO 8608's 0.011 cycles/m."),
    spacing_m: float | None = typer.Option(None, "--spacing-m",
                                              help="Resample spacing [m] (default: the file's median spacing)."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON on stdout."),
) -> None:
    """IRI and ISO 8608 (w = 2 and free-waviness fits, octave bands) of a measured profile."""
    r = _analyze_profile(path, elevation_unit, segment_m, spacing_m)
    for w in r["warnings"]:
        warn(w)
    if as_json:
        dump_json(r)
    else:
        typer.echo(_profile_summary(r))


# =========================================================================== simulate, example-model


def _thesis_model():
    from estimator.vehicle import THESIS_QUARTER_CAR, VehicleModel

    return VehicleModel(name="thesis-quarter-car", front=THESIS_QUARTER_CAR, rear=THESIS_QUARTER_CAR)


def _start_time(text: str | None) -> str:
    """``--start-time`` as the batches' RFC 3339 UTC string (now, to the millisecond, when not given)."""
    from datetime import UTC, datetime

    if text is None:
        t = datetime.now(UTC)
    else:
        try:
            t = datetime.fromisoformat(text.replace("Z", "+00:00"))
        except ValueError:
            raise CliError(f"--start-time must be an RFC 3339 time, {text!r} was given") from None
        if t.tzinfo is None:
            raise CliError(f"--start-time needs a time zone (e.g. Z), {text!r} was given")
        t = t.astimezone(UTC)
    return t.isoformat(timespec="milliseconds").replace("+00:00", "Z")


@guard
def simulate(
    out: Path = typer.Argument(..., metavar="OUT.npz", help="Where to write the drive (numpy .npz)."),
    road_class: str = typer.Option("C", "--class", help="ISO 8608 road class A-H (its geometric-mean Gd(n0))."),
    speed_mps: float = typer.Option(20.0, "--speed-mps", help="Constant speed [m/s]."),
    sample_rate_hz: float = typer.Option(500.0, "--sample-rate-hz", help="Sensor sample rate, 50-5000 [Hz]."),
    length_m: float = typer.Option(2000.0, "--length-m", help="Road length; the car drives to its end [m]."),
    seed: int = typer.Option(0, "--seed", help="Random seed (road and sensor noise)."),
    batches_dir: Path | None = typer.Option(None, "--batches-dir",
                                               help="Also write the drive as v1 batch JSON files here."),
    chunk_s: float = typer.Option(10.0, "--chunk-s", help="Batch length [s]."),
    corner: str = typer.Option("FL", "--corner", help="Corner named in the batches."),
    trip_id: str | None = typer.Option(None, "--trip-id", help="trip_id of the batches (default sim-CLASS-SEED)."),
    damper_channel: str = typer.Option("current", "--damper-channel",
                                       help="Batches carry damper_current_a (current) or damper_force_n (force)."),
    truth: bool = typer.Option(False, "--truth", help="Also store time_s and the true_* arrays in the .npz."),
    start_time: str | None = typer.Option(
        None, "--start-time", help="RFC 3339 time of the batches' first sample (default: now, as the service "
                                   "refuses batches far in the past or future)."),
) -> None:
    """Simulate the thesis car (THESIS_QUARTER_CAR) over an ISO 8608 road."""
    from app.contract.constants import CORNERS, SAMPLE_RATE_RANGE_HZ

    road_class = _choice("--class", road_class, CLASSES, upper=True)
    corner = _choice("--corner", corner, CORNERS, upper=True)
    damper_channel = _choice("--damper-channel", damper_channel, ("current", "force"))
    t0 = _start_time(start_time)
    if not (SAMPLE_RATE_RANGE_HZ[0] <= sample_rate_hz <= SAMPLE_RATE_RANGE_HZ[1]):
        raise CliError(f"--sample-rate-hz must be {SAMPLE_RATE_RANGE_HZ[0]:g} to {SAMPLE_RATE_RANGE_HZ[1]:g}, "
                       f"{sample_rate_hz!r} was given")
    if not (math.isfinite(speed_mps) and 0.0 < speed_mps <= 70.0):
        raise CliError(f"--speed-mps must be above 0 and at most 70, {speed_mps!r} was given")
    if not (math.isfinite(length_m) and length_m > 0.0):
        raise CliError(f"--length-m must be positive, {length_m!r} was given")
    if length_m / speed_mps < 2.0:
        raise CliError(f"--length-m {length_m:g} at {speed_mps:g} m/s is under 2 s of drive")
    if length_m > 200_000:
        raise CliError(f"--length-m must be at most 200 km, {length_m!r} was given")
    if seed < 0:
        raise CliError(f"--seed must be >= 0, {seed} was given")
    if not (math.isfinite(chunk_s) and chunk_s > 0):
        raise CliError(f"--chunk-s must be positive, {chunk_s!r} was given")
    if out.is_dir():
        raise CliError(f"OUT {out} is a directory, a file name was expected")
    if not out.parent.exists():
        raise CliError(f"the directory of {out} does not exist")
    with needs_simulator("simulate"):
        from roadahead_sim.drive import simulate_drive
        from roadahead_sim.roads import iso8608_road
        from roadahead_sim.writer import to_batches, to_npz
    from estimator.vehicle import THESIS_QUARTER_CAR

    road_seed, drive_seed = np.random.SeedSequence(seed).spawn(2)
    road = iso8608_road(road_class, length_m=length_m, rng=np.random.default_rng(road_seed))
    drive = simulate_drive(THESIS_QUARTER_CAR, road, speed_mps=speed_mps, sample_rate_hz=sample_rate_hz,
                           rng=np.random.default_rng(drive_seed))
    with open(out, "wb") as f:  # a file object: numpy then does not append ".npz" to the name
        to_npz(drive, f, include_truth=truth)
    msg = (f"wrote {out}: {drive.duration_s:.1f} s, {drive.n_samples} samples at {sample_rate_hz:g} Hz, "
           f"class {road_class} road (Gd(n0) = {road.gd_n0_m3 * 1e6:g}e-6 m^3), {length_m:g} m at {speed_mps:g} m/s")
    typer.echo(msg)
    if batches_dir is not None:
        trip = trip_id or f"sim-{road_class}-{seed}"
        try:
            batches = to_batches(drive, chunk_s, trip, corner=corner, damper_channel=damper_channel, start_time=t0)
        except ValueError as exc:
            raise CliError(str(exc)) from None
        if batches_dir.exists() and not batches_dir.is_dir():
            raise CliError(f"--batches-dir {batches_dir} is a file, a directory was expected")
        batches_dir.mkdir(parents=True, exist_ok=True)
        for b in batches:
            (batches_dir / f"{trip}-{b['seq']:04d}.json").write_text(json.dumps(b), encoding="utf-8")
        typer.echo(f"wrote {len(batches)} batches of {chunk_s:g} s (trip {trip}, corner {corner}) to {batches_dir}")


@guard
def example_model(
    out: Path = typer.Argument(..., metavar="OUT.json", help="Where to write the model JSON ('-' for stdout)."),
) -> None:
    """Write the thesis car as a vehicle-model JSON (the body of POST /v1/vehicle-models)."""
    text = json.dumps(_thesis_model().to_dict(), indent=2)
    if str(out) == "-":
        typer.echo(text)
        return
    if out.is_dir():
        raise CliError(f"OUT {out} is a directory, a file name was expected")
    if not out.parent.exists():
        raise CliError(f"the directory of {out} does not exist")
    out.write_text(text + "\n", encoding="utf-8")
    typer.echo(f"wrote {out}: vehicle model thesis-quarter-car (front = rear = THESIS_QUARTER_CAR)")
