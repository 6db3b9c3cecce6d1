"""A drive, fed whole or in chunks, cut into ~100 m windows, each classed.

The chain per corner (method.md sections 1-5)::

    sensors --(RoadChain: observer + rebuild, time domain)--> z_r_hat(t)
            --(SpatialResampler, 5 cm grid; stopped/slow samples invalid)--> z_r_hat(x)
            --(thesis moving-average FIR)--> windows of 100 m every 50 m
            --(Welch, Hamming 50 %; divided by the chain's response)--> Gd(n)
            --> ISO 8608 (w = 2 fit, free fit, octave bands), IRI (ASTM E1926)

The spectrum correction: the chain from the true road to the rebuilt road is
linear and known (``RoadChain.road_gain``); at speed ``v`` a spatial
frequency ``n`` is the temporal frequency ``f = n v``, so a window's
estimated PSD is divided by the mean of ``|H(n v_k)|^2`` over the window's
speeds ``v_k``, times the moving average's gain. Only the band where that
gain is at least ``min_response_power`` and inside what the car sees at its
speed is reported (``n_min_cycles_per_m``, ``n_max_cycles_per_m``).

IRI per window is computed by ASTM E1926 on the window's profile after the
same correction applied as an amplitude equaliser inside the band.

Streaming: :class:`TripProcessor` keeps the filter states, the distance and
the spatial tail between chunks; windows sit at fixed distances from the
trip start, so the cut does not change them (tests pin within 1 %). Between
processes the state travels as a versioned record of plain arrays
(:meth:`TripProcessor.to_state`, :mod:`estimator.trip_state`), never pickled.

Speed (``benchmarks/bench_chain.py``: 2 h at 1 kHz, 60 s chunks, one core):
the whole chain went from 1.0 to ~12-14 M samples/s with the same numbers.
The filter stage runs compiled sections (``estimator.chain``) and a compiled
damper map (``DamperMap.force_n``), bit for bit as before; the resampling is
compiled (``_resample``), bit for bit; the windows a chunk completes
are done together (``TripProcessor._windows_batch``, 2.2 ms -> ~0.1 ms a
window), every field within 1e-10 relative of the one-window-at-a-time path
(kept as ``TripProcessor._window``: the reference, and the path for
configurations the batch does not cover). This module's kernels are C
(``estimator._c_windows``, built with the package): nothing compiles at run time.

References
----------
.. [1] Madhusudhana (MSc thesis, Chalmers University of Technology), sections 3.1-3.2.
.. [2] ISO 8608:2016. [3] ASTM E1926-08, Sayers et al. (1986).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _c_windows, iso8608, spectrum
from . import iri as iri_mod
from .chain import RoadChain, chain_for
from .pool_grid import POOL_GRID_EDGES
from .spatial import TEMPORAL_BAND_HZ, SpatialResampler, moving_average_gain, seen_band_cycles_per_m
from .vehicle import QuarterCar

__all__ = ["ProcessingConfig", "Window", "DriveResult", "TripProcessor", "process_drive", "POOL_GRID_EDGES"]

#: The damper map's local slope (for the noise model) is sampled on every 8th sample of the trip.
SLOPE_DECIMATION = 8
#: Half-step of the central difference giving the map's slope. [m/s]
SLOPE_STEP_MPS = 0.01
#: GPS fixes kept for placing window centres; per-sample positions are thinned to this rate. [Hz]
GPS_KEEP_HZ = 10.0


@dataclass(frozen=True)
class ProcessingConfig:
    """Settings of the spatial part of the chain; defaults and why.

    spacing_m : 0.05
        Spatial grid: a few cm (method.md 3), finer than the shortest ISO
        wave (1/2.83 m) by a factor of 7.
    min_speed_mps : 3.0
        Below it a sample is invalid: at 3 m/s the 30 Hz band already reaches
        10 cycles/m, and stop-and-go noise dominates.
    window_length_m, window_step_m : 100.0, 50.0
        Windows of about 100 m (the segment size of the map), half-overlapping.
    window_welch_segment_m : 50.0
        Welch segments inside a window (3 segments with 50 % overlap); the
        drive-level PSD averages the windows' whole-length periodograms.
    moving_average_taps : 3
        The thesis' moving-average FIR on the rebuilt profile (15 cm).
    min_response_power : 0.1
        The spectrum is reported only where the chain passes at least 10 % of
        the road's power (|H| >= 0.32), so the correction never divides by a
        near-zero gain.
    sensor_noise_accel_mps2, sensor_noise_deflection_m : 0.02, 1e-4
        Assumed white sensor noise per sample (standard deviation) of a
        production car's accelerometer and ride-height sensor. Its spectrum
        through the chain is known; it is subtracted from the estimate, and
        bins where it exceeds ``1 / min_snr`` of the estimate are not used.
        Deflection noise also reaches the force through the derived velocity
        at the map's local slope, which for a digressive damper near zero
        velocity is well above the nominal ``b0``; the slope's moments are
        measured per window (``SLOPE_DECIMATION``).
    sensor_noise_force_n : 20.0
        The same for a measured damper force.
    min_snr : 3.0
    """

    spacing_m: float = 0.05
    min_speed_mps: float = 3.0
    window_length_m: float = 100.0
    window_step_m: float = 50.0
    window_welch_segment_m: float = 50.0
    moving_average_taps: int = 3
    min_response_power: float = 0.1
    band_hz: tuple[float, float] = TEMPORAL_BAND_HZ
    sensor_noise_accel_mps2: float = 0.02
    sensor_noise_deflection_m: float = 1e-4
    sensor_noise_force_n: float = 20.0
    min_snr: float = 3.0

    def __post_init__(self):
        if not self.spacing_m > 0:
            raise ValueError(f"spacing_m must be positive, {self.spacing_m!r} was given")
        ratio = self.window_step_m / self.spacing_m
        if abs(ratio - round(ratio)) > 1e-9 or self.window_length_m < self.window_step_m:
            raise ValueError("window_step_m must be a whole number of spacings and <= window_length_m")


@dataclass
class Window:
    """One window of a drive: what the service pools into a segment."""

    index: int
    start_m: float
    end_m: float
    center_time_s: float
    lat: float | None
    lon: float | None
    heading_deg: float | None
    mean_speed_mps: float
    n_min_cycles_per_m: float
    n_max_cycles_per_m: float
    gd_n0_m3: float | None
    waviness: float | None
    gd_n0_free_m3: float | None
    iso_class: str | None
    iri_m_per_km: float | None
    psd_n_cycles_per_m: np.ndarray = field(repr=False)
    psd_gd_m3: np.ndarray = field(repr=False)
    pool_gd_m3: np.ndarray = field(repr=False)
    pool_dof: np.ndarray = field(repr=False)
    periodogram_gd_m3: np.ndarray = field(repr=False)

    def to_dict(self) -> dict:
        def f(x):  # math.isfinite: np.isfinite on a scalar cost ~1 us, 11 a window
            return None if x is None or not math.isfinite(x) else float(x)
        return {
            "index": self.index, "start_m": self.start_m, "end_m": self.end_m,
            "center_time_s": f(self.center_time_s), "lat": f(self.lat), "lon": f(self.lon),
            "heading_deg": f(self.heading_deg), "mean_speed_mps": f(self.mean_speed_mps),
            "iso_class": self.iso_class, "gd_n0_m3": f(self.gd_n0_m3), "waviness": f(self.waviness),
            "gd_n0_free_m3": f(self.gd_n0_free_m3), "iri_m_per_km": f(self.iri_m_per_km),
            "n_min_cycles_per_m": f(self.n_min_cycles_per_m), "n_max_cycles_per_m": f(self.n_max_cycles_per_m),
        }


@dataclass
class DriveResult:
    """Drive-level result: the average of the windows' corrected periodograms, fitted."""

    windows: list[Window]
    n_cycles_per_m: np.ndarray
    gd_m3: np.ndarray
    fit: Any  # iso8608.GdFit or None
    free_fit: Any
    octave_bands: list
    iri_m_per_km: float | None
    samples: int
    seconds: dict

    def to_dict(self) -> dict:
        fit, free = self.fit, self.free_fit
        return {
            "iso8608": {
                "iso_class": fit.iso_class if fit else None,
                "gd_n0_m3": fit.gd_n0_m3 if fit else None,
                "waviness": free.waviness if free else None,
                "gd_n0_free_m3": free.gd_n0_m3 if free else None,
                "iso_class_free": free.iso_class if free else None,
                "n_min_cycles_per_m": fit.n_min_cycles_per_m if fit else None,
                "n_max_cycles_per_m": fit.n_max_cycles_per_m if fit else None,
            },
            "iri_m_per_km": self.iri_m_per_km,
            "octave_bands": [_octave_dict(b) for b in self.octave_bands],
            "windows": [w.to_dict() for w in self.windows],
            "samples": self.samples,
            "seconds": self.seconds,
        }


def _octave_dict(b) -> dict:
    return {"n_c_cycles_per_m": b.n_c_cycles_per_m,
            "gd_m3": None if not np.isfinite(b.gd_m3) else float(b.gd_m3),
            "iso_class": b.iso_class, "complete": b.complete}


def _circular_interp(t, tp, deg):
    rad = np.deg2rad(deg)
    s = np.interp(t, tp, np.sin(rad))
    c = np.interp(t, tp, np.cos(rad))
    return float(np.rad2deg(np.arctan2(s, c)) % 360.0)


def _resample(res: SpatialResampler, s0: int, fs: float, v: np.ndarray, road: np.ndarray):
    """``res.feed(t, v, road)`` with ``t = (s0 + arange(len(v))) / fs`` and the speed at the grid
    times, compiled (``estimator._c_windows``); returns ``(z, tg, vg)``.

    The same arithmetic as ``feed`` and ``np.interp``: the times ``t_i = (s0 +
    i) / fs`` as numpy computes them, the distance by the running sum of
    ``0.5 (v_i + v_{i+1}) (t_{i+1} - t_i)`` (as ``cumsum``), the grid points'
    brackets by a forward walk (``searchsorted`` 'left', clipped to [1, n -
    1]), the linear weights and NaN for invalid samples as ``feed`` does; the
    speed at the grid times as ``np.interp`` (its bracket, its formula, its
    end values). Two passes: the distances (which give the number of grid
    points), then the grid points into arrays allocated here.

    Why: the numpy ``feed`` (three concatenations, ``cumsum``, ``searchsorted``)
    and ``np.interp`` took 0.13 s of the 2 h benchmark (a fifth of the whole
    chain once the rest was fast); this ~30 ms. Measured equal to ``feed``
    and ``np.interp`` to the last bit (drives with stops and reversing, chunks
    of 1 to 10^5 samples); the resampler's state is updated as ``feed`` does.
    Non-finite distances (non-finite speeds) go through ``feed`` itself.
    """
    def numpy_feed():
        t = (s0 + np.arange(v.size)) / fs
        g, z, tg = res.feed(t, v, road)
        return z, tg, (np.interp(tg, t, v) if g.size else np.empty(0))

    if type(res) is not SpatialResampler or v.size == 0:
        return numpy_feed()
    vc, yc = np.ascontiguousarray(v, dtype=float), np.ascontiguousarray(road, dtype=float)
    m = vc.size
    has_last = res._last_t is not None
    last_t = float(res._last_t) if res._last_t is not None else 0.0
    last_v, last_y = float(res._last_v), float(res._last_y)
    s0i, fsf, spacing = int(s0), float(fs), float(res.spacing_m)
    x = np.empty(m + has_last)
    dist = _c_windows.resample_distance(vc, m, has_last, last_t, last_v, s0i, fsf, float(res.distance_m), x)
    if not math.isfinite(dist):  # non-finite speeds: let feed raise or cope as it does
        return numpy_feed()
    k_first = int(res._next_index)
    k_last = math.floor(dist / spacing + 1e-9)
    cnt = max(k_last - k_first + 1, 0)
    z, tg, vg = np.empty(cnt), np.empty(cnt), np.empty(cnt)
    if cnt:
        _c_windows.resample_grid(vc, yc, m, has_last, last_t, last_v, last_y, s0i, fsf, x, k_first, cnt,
                                 spacing, float(res.min_speed_mps), z, tg, vg)
    t_last = (s0 + np.arange(m - 1, m)) / fs  # t[-1], computed as numpy computes t
    res._last_t, res._last_v, res._last_y = float(t_last[0]), float(np.maximum(v[-1], 0.0)), float(road[-1])
    res.distance_m = float(dist)
    if k_last >= res._next_index:
        res._next_index = k_last + 1
    return z, tg, vg


def _f64_out(a: np.ndarray, name: str) -> np.ndarray:
    """``a`` itself when the kernels can write into it (C-contiguous float64), else TypeError."""
    if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous and a.flags.writeable):
        raise TypeError(f"{name} must be a writeable C-contiguous float64 array")
    return a


def _chord_removed(z, out):
    """``z - np.linspace(z[:, 0], z[:, -1], m, axis=1)`` into ``out`` with numpy's linspace arithmetic.

    ``y_i = i * step + start`` with ``step = (stop - start) / (m - 1)`` (or,
    when any row's step is 0, ``(i / (m - 1)) * delta + start`` for all rows,
    as numpy does for denormals), the last point ``stop``. One compiled pass
    (``estimator._c_windows``) instead of numpy's five (4.6 -> 0.6 us a window).
    """
    z = np.ascontiguousarray(z, dtype=float)
    if z.ndim != 2 or out.shape != z.shape:
        raise ValueError(f"z must be 2-D and out of its shape, shapes {z.shape}, {out.shape} were given")
    _c_windows.chord_removed(z, z.shape[0], z.shape[1], _f64_out(out, "out"))


#: Windows done together at most (a whole drive fed at once is cut into batches of this many):
#: bounds the batch's work arrays to a few MB; ~20 windows complete per 60 s chunk at 20 m/s.
_BATCH_WINDOWS = 64

#: Speed quantiles at which a window's response and noise power are averaged.
_SPEED_QUANTILES = np.linspace(0.03, 0.97, 16)


def _row_quantiles(x: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``np.quantile(x, q, axis=1).T`` from one sort per row: numpy's 'linear' method, the same lerp.

    (np.quantile partitions around 32 indices per call: 29 us per 2000-sample
    window against 4 us for the sort.)
    """
    s = np.sort(x, axis=1)
    m = x.shape[1]
    virtual = (m - 1) * q
    prev = np.floor(virtual).astype(np.intp)
    nxt = prev + 1
    top = virtual >= m - 1
    prev[top] = m - 1
    nxt[top] = m - 1
    gamma = virtual - prev
    a, b = s[:, prev], s[:, nxt]
    diff = b - a
    out = a + diff * gamma
    out = np.where(gamma >= 0.5, b - diff * (1 - gamma), out)
    nan_rows = np.isnan(s[:, -1])
    if nan_rows.any():
        out[nan_rows] = np.nan
    return out


def _interp_two(lf, xp, fp, sp, fps, sps, j_off, out, outs):
    """``np.interp(lf[w], xp, fp)`` into ``out`` and ``np.interp(lf[w], xp, fps[w])`` into ``outs``.

    numpy's formula with its precomputed slopes ``sp[j] = (fp[j+1] - fp[j]) /
    (xp[j+1] - xp[j])`` (``sps`` likewise per row): ``sp[j] * (x - xp[j]) +
    fp[j]``, ``fp[j]`` on a grid point, the end values at and beyond the
    ends. One bracket for both; along ``c`` the abscissae rise, so the
    bracket walks on from the last one. ``fps``/``sps`` hold table columns
    ``j_off..``: only those the batch's frequencies reach (a frequency that
    needs another column raises ValueError). Compiled: ``estimator._c_windows``.
    """
    lf = np.ascontiguousarray(lf, dtype=float)
    xp, fp, sp = (np.ascontiguousarray(a, dtype=float) for a in (xp, fp, sp))
    fps, sps = np.ascontiguousarray(fps, dtype=float), np.ascontiguousarray(sps, dtype=float)
    if lf.ndim != 3 or fps.ndim != 2 or sps.ndim != 2 or out.shape != lf.shape or outs.shape != lf.shape:
        raise ValueError(f"lf must be 3-D, fps and sps 2-D, out and outs of lf's shape; shapes {lf.shape}, "
                         f"{fps.shape}, {sps.shape}, {out.shape}, {outs.shape} were given")
    _c_windows.interp_two(lf, *lf.shape, xp, xp.size, fp, sp, fps, fps.shape[1], sps, sps.shape[1], int(j_off),
                          _f64_out(out, "out"), _f64_out(outs, "outs"))


def _slope_moments(ss, i0, i1, m1, m2):
    """``m1[i] = ss[i0:i1].mean()``, ``m2[i] = mean(ss[i0:i1]**2)`` where ``i1 > i0``: numpy's pairwise sums.

    Compiled (``estimator._c_windows``); the squares only over the span the runs cover.
    """
    ss = np.ascontiguousarray(ss, dtype=float)
    i0, i1 = np.ascontiguousarray(i0, dtype=np.int64), np.ascontiguousarray(i1, dtype=np.int64)
    if i0.ndim != 1 or i1.shape != i0.shape or m1.shape != i0.shape or m2.shape != i0.shape:
        raise ValueError(f"i0, i1, m1, m2 must be 1-D of one length, shapes {i0.shape}, {i1.shape}, {m1.shape}, "
                         f"{m2.shape} were given")
    _c_windows.slope_moments(ss, ss.size, i0, i1, i0.size, _f64_out(m1, "m1"), _f64_out(m2, "m2"))


def _whittle_fits(n, gd, n0, w_lo, w_hi, w_fixed, out):
    """iso8608.fit_gd_n0 and fit_free_waviness (unit weights) on each row's finite bins.

    ``out[r] = (bins, Gd(n0) at w_fixed, free w, free Gd(n0), status)``, status 0
    when both fits exist, 1 when the free waviness has no root in
    ``[w_lo, w_hi]`` (the per-window path's Iso8608Error: both are dropped).
    ``x = log(n / n0)``, ``Gd(n0) = mean(p * (n / n0) ** w)`` (``pow``), the
    free ``w``: ``estimator.pooled_fit.waviness_root`` (unit weights, from
    2.0, on ``x`` minus its mean). Compiled: ``estimator._c_windows``.
    """
    n, gd = np.ascontiguousarray(n, dtype=float), np.ascontiguousarray(gd, dtype=float)
    if n.ndim != 1 or gd.ndim != 2 or gd.shape[1] != n.size or out.shape != (gd.shape[0], 5):
        raise ValueError(f"n must be 1-D, gd (rows, n.size), out (rows, 5); shapes {n.shape}, {gd.shape}, "
                         f"{out.shape} were given")
    _c_windows.whittle_fits(n, n.size, gd, gd.shape[0], float(n0), float(w_lo), float(w_hi), float(w_fixed),
                            _f64_out(out, "out"))


def _sorted_distinct(x: np.ndarray) -> np.ndarray:
    """``np.unique(x)`` for finite floats, the same sort and the same values (np.unique imports numpy.ma,
    ~12 ms of a CLI run's start)."""
    s = np.sort(x)
    return s[np.concatenate(([True], s[1:] != s[:-1]))] if s.size else s


@dataclass(frozen=True, eq=False)
class _WindowPlan:
    """What the batched windows need, made once per chain, rate, input kind and configuration (not stored).

    ``n`` is the union of the frequency grids used (the 50 m and 100 m Welch
    grids and the IRI's rfft grid; with the defaults the 100 m one holds the
    others), ``col_*`` map each grid into it.
    """

    n: np.ndarray
    ma: np.ndarray
    col_w: np.ndarray
    col_h: np.ndarray
    col_i: np.ndarray
    n_i: np.ndarray
    log_f: np.ndarray
    log_h2: np.ndarray
    dlog_f: np.ndarray
    slope_h2: np.ndarray

    @classmethod
    def build(cls, tp: TripProcessor) -> _WindowPlan | None:
        cfg = tp.config
        try:
            probe = np.zeros((1, tp._len_pts))
            n_w = spectrum.welch_displacement_psd_batch(probe, cfg.spacing_m,
                                                        segment_length_m=cfg.window_welch_segment_m).n_cycles_per_m
            n_h = spectrum.welch_displacement_psd_batch(probe, cfg.spacing_m,
                                                        segment_length_m=cfg.window_length_m).n_cycles_per_m
        except spectrum.SpectrumError:
            return None  # the per-window path raises the same error
        n_i = np.fft.rfftfreq(tp._len_pts, cfg.spacing_m)
        n = _sorted_distinct(np.concatenate((n_w, n_h, n_i)))
        log_f, log_h2 = np.log(tp._f_tab), np.log(tp._h2_tab)
        dlog_f = log_f[1:] - log_f[:-1]
        return cls(n=n, ma=moving_average_gain(np.maximum(n, 1e-9), cfg.moving_average_taps, cfg.spacing_m),
                   col_w=np.searchsorted(n, n_w), col_h=np.searchsorted(n, n_h), col_i=np.searchsorted(n, n_i),
                   n_i=n_i, log_f=log_f, log_h2=log_h2, dlog_f=dlog_f, slope_h2=(log_h2[1:] - log_h2[:-1]) / dlog_f)


class TripProcessor:
    """Process one corner of one trip, chunk by chunk.

    Parameters
    ----------
    car : QuarterCar
        The axle's quarter car (the model the estimator is told).
    sample_rate_hz : float
    config : ProcessingConfig, optional
    observer : ``"hinf"`` (default) or ``"kalman"``
    chain : RoadChain, optional
        A prebuilt chain (else :func:`estimator.chain.chain_for`, cached).
    force_measured : bool
        True when the input is ``damper_force_n`` (changes the chain's
        response slightly: the force is then the true one).

    Examples
    --------
    >>> import numpy as np
    >>> from estimator import simulate
    >>> from estimator.vehicle import THESIS_QUARTER_CAR as car
    >>> rng = np.random.default_rng(0)
    >>> road = simulate.iso8608_road("C", length_m=700.0, rng=rng)
    >>> d = simulate.simulate_drive(car, road, speed_mps=20.0, sample_rate_hz=500.0, rng=rng, duration_s=30.0)
    >>> tp = TripProcessor(car, 500.0)
    >>> for i in range(0, d.n_samples, 5000):  # 10 s chunks, as a car would send them
    ...     _ = tp.feed(sprung_accel_mps2=d.sprung_accel_mps2[i:i + 5000], deflection_m=d.deflection_m[i:i + 5000],
    ...                 speed_mps=d.measured_speed_mps[i:i + 5000], damper_current_a=d.damper_current_a[i:i + 5000])
    >>> result = tp.finish()
    >>> result.fit.iso_class, len(result.windows)
    ('C', 11)
    """

    def __init__(self, car: QuarterCar, sample_rate_hz: float, config: ProcessingConfig | None = None,
                 *, observer: str = "hinf", chain: RoadChain | None = None, force_measured: bool = False):
        self.config = config or ProcessingConfig()
        t0 = time.perf_counter()
        self.chain = chain or chain_for(car, sample_rate_hz, kind=observer)
        self.seconds = {"observer_design": time.perf_counter() - t0, "filter": 0.0, "spatial": 0.0,
                        "spectrum": 0.0}
        self.car = car
        self.fs = float(sample_rate_hz)
        self.force_measured = force_measured
        self.state = self.chain.initial_state()
        cfg = self.config
        self.resampler = SpatialResampler(cfg.spacing_m, cfg.min_speed_mps)
        self._buf_z = np.empty(0)
        self._buf_t = np.empty(0)
        self._buf_v = np.empty(0)
        self._buf_start = 0  # grid index of _buf_z[0]
        self._ma_tail = np.empty(0)  # last taps-1 raw grid values (for the causal moving average)
        self._next_window = 0  # windows completed so far (computed, or pending in _pending_k)
        self._pending_k: list[int] = []  # completed, not computed yet (feed(..., defer_windows=True))
        self._gps = np.empty((4, 0))  # rows t_s, lat, lon, heading_deg (NaN if unknown), pruned as windows pass
        self.windows: list[Window] = []
        self.samples = 0
        self._step_pts = int(round(cfg.window_step_m / cfg.spacing_m))
        self._len_pts = int(round(cfg.window_length_m / cfg.spacing_m))
        self._attach_tables()
        self._slope_t: list[np.ndarray] = []  # damper-map slope dF/dv, every SLOPE_DECIMATION-th sample
        self._slope_s: list[np.ndarray] = []

    # -- state ---------------------------------------------------------------
    def _attach_tables(self) -> None:
        """|H(f)|^2 and the noise components on a log grid (interpolated per window), from the chain.

        They depend only on the chain, the rate and ``force_measured``: computed once per chain and kept on
        it, keyed by those, shared by every processor of that chain (only read, never written in place).
        """
        tables = self.chain.__dict__.setdefault("_trip_tables", {})
        key = (self.fs, bool(self.force_measured))
        hit = tables.get(key)
        if hit is None:
            f_tab = np.geomspace(0.01, 0.5 * self.fs, 1200)
            h2_tab = np.abs(self.chain.road_gain(f_tab, force_measured=self.force_measured)) ** 2 + 1e-30
            hit = tables.setdefault(key, (f_tab, h2_tab, self.chain.noise_components(f_tab)))
        self._f_tab, self._h2_tab, self._noise_parts = hit

    def to_state(self) -> tuple[dict, dict[str, np.ndarray]]:
        """The trip's state as a versioned record: ``(header, arrays)``, a JSON-able dict and numeric arrays.

        Everything the next chunk continues from (filter states, tails, distances, counters, and the car,
        rate, observer and configuration that decide how it goes on); the chain and its tables are rebuilt
        from those by :meth:`from_state`. The windows already returned are not state (not carried).
        Format and fields: :mod:`estimator.trip_state`.
        """
        from .trip_state import processor_state  # it imports this module

        return processor_state(self)

    @classmethod
    def from_state(cls, header: dict, arrays: dict, *, car: QuarterCar | None = None,
                   chain: RoadChain | None = None) -> TripProcessor:
        """The processor :meth:`to_state` described, continuing exactly where it was.

        ``car``: the car expected (the record's must be it); ``chain``: the chain to run on (else
        ``chain_for`` the record's car, rate and observer; cached). Raises
        :class:`estimator.trip_state.TripStateError` (a ``ValueError``, the reason as its message) for a
        record of an unknown or newer version, of another car, or one that does not fit the chain.
        """
        from .trip_state import processor_from_state

        return processor_from_state(cls, header, arrays, car=car, chain=chain)

    def __reduce_ex__(self, protocol):
        # Why: a pickled processor is code to whoever can write the store, and breaks on any change of
        # the classes (issue 9). Carry a trip with to_state / from_state.
        raise TypeError("a TripProcessor is not pickled; carry it with to_state() and TripProcessor.from_state()")

    # -- input ---------------------------------------------------------------
    def feed(self, *, sprung_accel_mps2, deflection_m, speed_mps, damper_current_a=None,
             damper_force_n=None, lat=None, lon=None, heading_deg=None, gps_time_s=None,
             defer_windows: bool = False) -> list[Window]:
        """Feed the next contiguous chunk (per-sample arrays). Returns windows completed by it.

        GPS: either per-sample ``lat``, ``lon``, ``heading_deg`` or fixes at
        ``gps_time_s`` (seconds from the trip start).

        ``defer_windows``: the windows the chunk completes are not computed yet (nothing is returned);
        the next feed without it, or :meth:`flush_windows`, computes them with its own, in one batch.
        A window is the same either way (its index ``k`` tells which chunk completed it: the chunk
        after which :attr:`windows_completed` first exceeded ``k``). Why: the batched window stage costs ~1 ms a
        call whatever the number of windows; a worker processing a run of chunks (a backlog) pays it
        once for the run instead of once a chunk.
        """
        a = np.asarray(sprung_accel_mps2, dtype=float)
        d = np.asarray(deflection_m, dtype=float)
        v = np.asarray(speed_mps, dtype=float)
        if not (a.shape == d.shape == v.shape) or a.ndim != 1:
            raise ValueError(f"sprung_accel_mps2, deflection_m and speed_mps must be 1-D of one length, "
                             f"shapes {a.shape}, {d.shape}, {v.shape} were given")
        if lat is not None and lon is not None:
            self._add_gps(None if gps_time_s is None else np.asarray(gps_time_s, dtype=float), lat, lon,
                          heading_deg, a.size)
        t0 = time.perf_counter()
        road, _vel, _force, self.state = self.chain.run(
            deflection_m=d, sprung_accel_mps2=a, damper_current_a=damper_current_a,
            damper_force_n=damper_force_n, state=self.state)
        if damper_force_n is None:
            # every SLOPE_DECIMATION-th sample of the trip: a strided slice (was np.nonzero of a modulo);
            # the lookups go through the compiled DamperMap.force_n (~10 ms per 2 h instead of ~0.15 s)
            first = (-self.samples) % SLOPE_DECIMATION
            pick = slice(first, None, SLOPE_DECIMATION)
            vel, cur = _vel[pick], np.asarray(damper_current_a, dtype=float)[pick]
            dmap = self.car.damper
            slope = (dmap.force_n(vel + SLOPE_STEP_MPS, cur) - dmap.force_n(vel - SLOPE_STEP_MPS, cur)) / (
                2 * SLOPE_STEP_MPS)
            self._slope_t.append((self.samples + np.arange(first, a.size, SLOPE_DECIMATION)) / self.fs)  # their times
            self._slope_s.append(slope)
        t1 = time.perf_counter()
        z, tg, vg = _resample(self.resampler, self.samples, self.fs, v, road)
        z = self._moving_average(z)
        self._buf_z = np.concatenate((self._buf_z, z))
        self._buf_t = np.concatenate((self._buf_t, tg))
        self._buf_v = np.concatenate((self._buf_v, vg))
        self.samples += a.size
        t2 = time.perf_counter()
        self.seconds["filter"] += t1 - t0
        self.seconds["spatial"] += t2 - t1
        return self._emit_windows(defer=defer_windows)

    def _add_gps(self, t_s, lat, lon, heading_deg, n_samples: int) -> None:
        """Keep GPS fixes at most ``GPS_KEEP_HZ`` (per-sample positions are thinned) for the window centres.

        ``t_s`` None: one fix per sample of this chunk, at the samples' times ``(samples + i) / fs``,
        computed only for the fixes kept (as numpy computes them for all). Only the kept fixes are read:
        per-sample positions of a long chunk are not copied whole (was ~0.35 ms a 60 s chunk at 1 kHz).
        """
        lat, lon = np.asarray(lat, dtype=float), np.asarray(lon, dtype=float)
        hd = None if heading_deg is None else np.asarray(heading_deg, dtype=float)
        n = n_samples if t_s is None else t_s.size
        bad_shape = any(x.ndim != 1 or x.size != n for x in (lat, lon, hd) if x is not None)
        if bad_shape or (t_s is not None and t_s.ndim != 1):
            sizes = [x.shape for x in (t_s, lat, lon, hd) if x is not None]
            raise ValueError(f"GPS arrays must be 1-D, one value per fix, of equal length; shapes {sizes} were given")
        if t_s is None:
            ends = (self.samples + np.array([0, n - 1])) / self.fs
            dt = (ends[1] - ends[0]) / (n - 1) if n > 1 else 0.0
        else:
            dt = (t_s[-1] - t_s[0]) / (t_s.size - 1) if t_s.size > 1 else 0.0
        pick: slice | np.ndarray = slice(None)
        if dt > 0:
            step = max(1, int(round(1.0 / (GPS_KEEP_HZ * dt))))
            kept = np.arange(0, n, step)
            if kept[-1] != n - 1:
                kept = np.append(kept, n - 1)
            pick = kept
        t_keep = (self.samples + np.arange(n)[pick]) / self.fs if t_s is None else t_s[pick]
        fix = np.vstack([t_keep, lat[pick], lon[pick], np.full(t_keep.size, np.nan) if hd is None else hd[pick]])
        self._gps = np.hstack([self._gps, fix])

    def _moving_average(self, z: np.ndarray) -> np.ndarray:
        """Causal ``taps``-point moving average, continuous across chunks (NaN propagates)."""
        taps = self.config.moving_average_taps
        if taps <= 1 or z.size == 0:
            return z
        if self._ma_tail.size < taps - 1:  # trip start: hold the first value as history
            self._ma_tail = np.concatenate((np.full(taps - 1 - self._ma_tail.size, z[0]), self._ma_tail))
        full = np.concatenate((self._ma_tail, z))
        out = np.convolve(full, np.ones(taps) / taps, mode="valid")  # ends at full[-1]
        self._ma_tail = full[-(taps - 1):]
        return out[-z.size:]

    # -- windows -------------------------------------------------------------
    @property
    def windows_completed(self) -> int:
        """How many windows the samples fed so far complete (window ``k`` is complete when ``k`` is below)."""
        return self._next_window

    def flush_windows(self) -> list[Window]:
        """The windows that ``feed(..., defer_windows=True)`` completed but left undone, computed now."""
        return self._emit_windows()

    def _emit_windows(self, defer: bool = False) -> list[Window]:
        out: list[Window] = []
        buf_end = self._buf_start + self._buf_z.size
        pending = self._pending_k
        new: list[int] = []
        while (self._next_window + len(new)) * self._step_pts + self._len_pts <= buf_end:
            new.append(self._next_window + len(new))
        if defer:  # left for flush_windows (or the next feed): the buffers stay as they are
            pending.extend(new)
            self._next_window += len(new)
            return out
        ready = pending + new
        self._pending_k = []
        self._next_window += len(new)
        if ready:
            t0 = time.perf_counter()
            plan = self._window_plan()
            if plan is not None:
                if len(self._slope_t) > 1:  # one array for all the batches below (the same samples)
                    self._slope_t, self._slope_s = [np.concatenate(self._slope_t)], [np.concatenate(self._slope_s)]
                ready_k = np.asarray(ready)
                for i in range(0, ready_k.size, _BATCH_WINDOWS):  # bounded batches: bounded memory
                    out.extend(self._windows_batch(plan, ready_k[i:i + _BATCH_WINDOWS]))
            else:  # a configuration the batch does not cover: one window at a time (raises as before)
                for k in ready:
                    i0 = k * self._step_pts - self._buf_start
                    sl = slice(i0, i0 + self._len_pts)
                    w = self._window(k, self._buf_z[sl], self._buf_t[sl], self._buf_v[sl])
                    if w is not None:
                        out.append(w)
            self.windows.extend(out)
            self.seconds["spectrum"] += time.perf_counter() - t0
        if self._slope_t and self._buf_t.size:
            keep_from = self._buf_t[min(self._next_window * self._step_pts - self._buf_start,
                                        self._buf_t.size - 1)] - 1.0
            ts, ss = np.concatenate(self._slope_t), np.concatenate(self._slope_s)
            self._slope_t, self._slope_s = [ts[ts >= keep_from]], [ss[ts >= keep_from]]
            if self._gps.shape[1] > 2:  # keep one fix before the oldest buffered time
                first = max(0, int(np.searchsorted(self._gps[0], keep_from)) - 1)
                self._gps = self._gps[:, first:]
        drop = self._next_window * self._step_pts - self._buf_start
        if drop > 0:
            self._buf_z, self._buf_t, self._buf_v = self._buf_z[drop:], self._buf_t[drop:], self._buf_v[drop:]
            self._buf_start += drop
        return out

    # -- windows, batched ---------------------------------------------------
    #
    # Why: one window at a time cost ~2.2 ms (2 Welch calls, the response and
    # noise power on every bin with the speed quantiles recomputed five
    # times, the log-grid dof loop, the ISO fits by brentq, IRI set-up), 89 %
    # of the whole chain. All windows a chunk completes (~20 at 60 s chunks)
    # are now done together: the two Welch PSDs as one rfft over all segments
    # (spectrum.welch_displacement_psd_batch), the quantiles from one sort,
    # the response and noise power only on the bins between the batch's
    # lowest and highest band edge (outside the band they are never used),
    # both np.interp's with one bracket search (compiled), the fits compiled
    # (the same Whittle estimates; the free waviness by safeguarded Newton
    # instead of brentq, to 1e-13 instead of 1e-10), the pooling as a matrix
    # product with the dof per bin count, and the IRI equalisation and
    # Golden Car over all rows (iri.iri_m_per_km_batch). The arithmetic is
    # the per-window path's (kept as ``_window``, used for configurations
    # the batch does not cover): measured on simulated drives (200 Hz-1 kHz,
    # 8-30 m/s, stops, GPS, measured force, chunks of 1237 samples to whole
    # drives), every window's fields and the drive result within 1e-10
    # relative of it (the free waviness 1e-11, the rest 1e-13 or better).
    # Measured on the benchmark: 2.25 ms -> ~0.1 ms a window (Welch 16 us,
    # IRI 20 us, response and noise power 25 us, quantiles 6 us, fits 5 us,
    # corrections 5 us, pooling 4 us, the rest ~20 us).
    def _window_plan(self) -> _WindowPlan | None:
        """The plan, shared by the chain's processors of one rate, input kind and configuration.

        (It derives only from those: a processor rebuilt from a trip state takes it from the chain instead
        of building it again, which cost ~0.4 ms a chunk.)
        """
        plan = self.__dict__.get("_plan", False)
        if plan is False:
            plans = self.chain.__dict__.setdefault("_window_plans", {})
            key = (self.fs, bool(self.force_measured), self.config)
            try:
                plan = plans[key]
            except KeyError:
                plan = plans.setdefault(key, _WindowPlan.build(self))
            except TypeError:  # a configuration that does not hash: this processor's own plan
                plan = _WindowPlan.build(self)
            self._plan = plan
        return plan

    def _windows_batch(self, plan: _WindowPlan, ks: np.ndarray) -> list[Window]:
        cfg = self.config
        n_len = self._len_pts
        rows = ks * self._step_pts - self._buf_start  # window k = buffer[rows[k] : rows[k] + n_len]
        view = np.lib.stride_tricks.sliding_window_view
        z = view(self._buf_z, n_len)[rows]
        keep = np.isfinite(z).all(axis=1)  # a stop or a slow stretch: the window contributes nothing
        if not keep.any():
            return []
        if not keep.all():
            ks, rows, z = ks[keep], rows[keep], z[keep]
        t, v = view(self._buf_t, n_len)[rows], view(self._buf_v, n_len)[rows]
        nw = ks.size
        dx = cfg.spacing_m
        pw = spectrum.welch_displacement_psd_batch(z, dx, segment_length_m=cfg.window_welch_segment_m)
        ph = spectrum.welch_displacement_psd_batch(z, dx, segment_length_m=cfg.window_length_m)
        # band per window (seen_band_cycles_per_m, then the resolved lower limits)
        v_min, v_max = v.min(axis=1), v.max(axis=1)
        lo = np.maximum(cfg.band_hz[0] / v_min, 0.011)
        hi = np.minimum(cfg.band_hz[1] / v_max, 2.83)
        empty = ~(lo < hi)
        lo[empty] = np.nan
        hi[empty] = np.nan
        lo_w = np.where(np.isfinite(lo), np.maximum(lo, pw.n_min_resolved_cycles_per_m), lo)
        lo_h = np.where(np.isfinite(lo_w), np.maximum(lo_w, ph.n_min_resolved_cycles_per_m), lo_w)
        # response and noise power on the union grid's columns [c0, c1)
        gain = noise = None
        c0 = c1 = 0
        if np.isfinite(lo_w).any():
            c0 = int(np.searchsorted(plan.n, np.nanmin(lo_w), side="left"))
            c1 = int(np.searchsorted(plan.n, np.nanmax(hi), side="right"))
        if c1 > c0:
            qs = _row_quantiles(v, _SPEED_QUANTILES)
            nn = plan.n[c0:c1]
            lf = np.log(np.maximum(qs[:, :, None] * nn[None, None, :], 1e-9))
            # the noise table only on the columns these frequencies reach (and one either side)
            j0 = max(int(np.searchsorted(plan.log_f, np.nanmin(lf), side="right")) - 2, 0)
            j1 = min(int(np.searchsorted(plan.log_f, np.nanmax(lf), side="left")) + 2, plan.log_f.size)
            log_table = np.log(self._noise_tables(t.min(axis=1), t.max(axis=1), slice(j0, j1)))
            slopes = (log_table[:, 1:] - log_table[:, :-1]) / plan.dlog_f[j0:j1 - 1]
            h_log = np.empty(lf.shape)
            g_log = np.empty(lf.shape)
            _interp_two(lf, plan.log_f, plan.log_h2, plan.slope_h2, log_table, slopes, j0, h_log, g_log)
            ma = plan.ma[c0:c1]
            gain = np.exp(h_log).mean(axis=1) * ma
            noise = (np.exp(g_log) * qs[:, :, None]).mean(axis=1) * ma
        gd, ok = self._corrected_batch(pw, plan.col_w, lo_w, hi, gain, noise, c0, c1)
        per, _ = self._corrected_batch(ph, plan.col_h, lo_h, hi, gain, noise, c0, c1)
        n = pw.n_cycles_per_m
        fits = np.empty((nw, 5))
        _whittle_fits(n, gd, iso8608.N0_CYCLES_PER_M, 0.0, 6.0, iso8608.ISO8608_WAVINESS, fits)
        count, status = fits[:, 0].astype(int), fits[:, 4]
        fitted = (count >= 3) & (status == 0)
        pool_gd, _, pool_dof = spectrum.to_log_grid_batch(
            spectrum.SpatialPsd(n, gd, pw.n_segments, pw.dof, pw.spacing_m, pw.segment_length_m, pw.overlap,
                                pw.n_min_resolved_cycles_per_m), ok, POOL_GRID_EDGES)
        has_band = count >= 3  # n ascending: the band is the first and the last bin used
        band_lo = np.where(has_band, n[np.argmax(ok, axis=1)], np.nan)
        band_hi = np.where(has_band, n[n.size - 1 - np.argmax(ok[:, ::-1], axis=1)], np.nan)
        iri = np.full(nw, np.nan)
        fitted &= np.isfinite(fits[:, 1]) & (fits[:, 1] > 0) & np.isfinite(fits[:, 3]) & (fits[:, 3] > 0)
        classes = iso8608.iso_class(fits[fitted, 1]) if fitted.any() else []
        if fitted.any():
            iri[fitted] = self._iri_batch(plan, z[fitted], band_lo[fitted], band_hi[fitted],
                                          None if gain is None else gain[fitted], c0, c1)
        # window centre: np.interp(len / 2, arange(len), t) on an integer grid
        half = n_len / 2
        j = int(np.floor(half))
        center = t[:, j] if j == half or j + 1 >= n_len else (t[:, j + 1] - t[:, j]) / 1.0 * (half - j) + t[:, j]
        mean_v = v.mean(axis=1).tolist()
        out = []
        nan_pool, zero_pool = np.full(POOL_GRID_EDGES.size - 1, np.nan), np.zeros(POOL_GRID_EDGES.size - 1)
        fi = 0
        gps = self._gps if self._gps.shape[1] else None
        gps_heading = gps is not None and bool(np.all(np.isfinite(gps[3])))
        if gps is not None:  # every window's position at once: np.interp per element, as per window before
            tg, la, lo_, hd = gps
            lat_list, lon_list = np.interp(center, tg, la).tolist(), np.interp(center, tg, lo_).tolist()
            if gps_heading:  # _circular_interp's sine and cosine, interpolated for all the centres
                rad = np.deg2rad(hd)
                hd_sin, hd_cos = np.interp(center, tg, np.sin(rad)), np.interp(center, tg, np.cos(rad))
        k_list, center_list, lo_list, hi_list = ks.tolist(), center.tolist(), band_lo.tolist(), band_hi.tolist()
        fit_list, iri_list, fitted_list, count_list = fits.tolist(), iri.tolist(), fitted.tolist(), count.tolist()
        for i in range(nw):
            k = k_list[i]
            start_m = k * cfg.window_step_m
            center_t = center_list[i]
            lat = lon = hdg = None
            if gps is not None:
                lat, lon = lat_list[i], lon_list[i]
                if gps_heading:
                    hdg = float(np.rad2deg(np.arctan2(hd_sin[i], hd_cos[i])) % 360.0)  # as _circular_interp
            g0 = wv = gf = cls = iri_i = None  # unless fitted (as lat, lon and hdg above)
            if fitted_list[i]:
                _, g0, wv, gf, _ = fit_list[i]
                cls = str(classes[fi])
                fi += 1
                iri_i = iri_list[i] if np.isfinite(iri_list[i]) else None
            any_band = count_list[i] > 0
            out.append(Window(
                index=k, start_m=start_m, end_m=start_m + cfg.window_length_m, center_time_s=center_t,
                lat=lat, lon=lon, heading_deg=hdg, mean_speed_mps=mean_v[i],
                n_min_cycles_per_m=lo_list[i], n_max_cycles_per_m=hi_list[i],
                gd_n0_m3=g0, waviness=wv, gd_n0_free_m3=gf, iso_class=cls, iri_m_per_km=iri_i,
                # rows of this batch's arrays (each row is this window's alone), the grid a copy
                psd_n_cycles_per_m=n.copy(), psd_gd_m3=gd[i],
                pool_gd_m3=pool_gd[i] if any_band else nan_pool.copy(),
                pool_dof=pool_dof[i] if any_band else zero_pool.copy(),
                periodogram_gd_m3=per[i],
            ))
        return out

    def _corrected_batch(self, psd, col, lo, hi, gain, noise, c0, c1):
        """``_corrected`` for every row; ``col`` maps the PSD's bins to the union grid, gains known on [c0, c1)."""
        cfg = self.config
        out = np.full(psd.gd_m3.shape, np.nan)
        ok = np.zeros(psd.gd_m3.shape, dtype=bool)
        sel = np.flatnonzero((col >= c0) & (col < c1))
        if gain is None or sel.size == 0:
            return out, ok
        n = psd.n_cycles_per_m[sel]
        p = psd.gd_m3[:, sel]
        g, nz = gain[:, col[sel] - c0], noise[:, col[sel] - c0]
        okk = ((n >= lo[:, None]) & (n <= hi[:, None]) & (g >= cfg.min_response_power) & (p >= cfg.min_snr * nz))
        out[:, sel] = np.where(okk, (p - nz) / np.where(g > 0, g, 1.0), np.nan)
        ok[:, sel] = okk
        return out, ok

    def _iri_batch(self, plan, z, band_lo, band_hi, gain, c0, c1) -> np.ndarray:
        """``_window_iri`` for every row (NaN where it would give None)."""
        cfg = self.config
        zz = np.empty(z.shape)
        _chord_removed(z, zz)  # z - np.linspace(z[:, 0], z[:, -1], len, axis=1): rfft assumes a periodic signal
        spec = np.fft.rfft(zz, axis=1)
        sel = np.flatnonzero((plan.col_i >= c0) & (plan.col_i < c1))
        if gain is not None and sel.size:
            n = plan.n_i[sel]
            g = np.sqrt(gain[:, plan.col_i[sel] - c0])
            inside = (n >= band_lo[:, None]) & (n <= band_hi[:, None]) & (g ** 2 >= cfg.min_response_power)
            s = spec[:, sel]
            spec[:, sel] = np.where(inside, s / np.where(g > 0, g, 1.0), s)
        eq = np.fft.irfft(spec, n=z.shape[1], axis=1)
        try:
            return iri_mod.iri_m_per_km_batch(eq, cfg.spacing_m)
        except ValueError:  # as _window_iri: a row that cannot give an IRI gives None
            out = np.full(eq.shape[0], np.nan)
            for i, row in enumerate(eq):
                try:
                    out[i] = iri_mod.iri_m_per_km(row, cfg.spacing_m)
                except ValueError:
                    pass
            return out

    def _noise_tables(self, t_from: np.ndarray, t_to: np.ndarray, cols: slice = slice(None)) -> np.ndarray:
        """``_noise_table`` for each window's time span on ``_f_tab[cols]``, shape ``(W, len)`` [m^2/Hz]."""
        cfg = self.config
        c = {k: v[cols] for k, v in self._noise_parts.items()}
        nw = t_from.size
        if self.force_measured:
            m1 = m2 = np.zeros(nw)
        else:
            b0 = self.chain.design.b0_n_s_per_m
            m1, m2 = np.full(nw, b0), np.full(nw, b0 * b0)
            if self._slope_t:
                ts, ss = ((self._slope_t[0], self._slope_s[0]) if len(self._slope_t) == 1
                          else (np.concatenate(self._slope_t), np.concatenate(self._slope_s)))
                i0 = np.searchsorted(ts, t_from, side="left")  # ts ascending: [t_from, t_to] is a run
                i1 = np.searchsorted(ts, t_to, side="right")
                _slope_moments(np.ascontiguousarray(ss, dtype=float), i0, i1, m1, m2)  # = sel.mean(), mean(sel**2)
        sigma_f = cfg.sensor_noise_force_n if self.force_measured else 0.0
        d_gain = c["a"] + c["b"] * m1[:, None] + c["c"] * m2[:, None]
        return (d_gain * cfg.sensor_noise_deflection_m**2 + c["accel"] * cfg.sensor_noise_accel_mps2**2
                + c["force"] * sigma_f**2) * 2.0 / self.fs + 1e-30

    def _response_power(self, n: np.ndarray, speeds: np.ndarray) -> np.ndarray:
        """Mean over the window's speeds of the chain's power gain at ``f = n v``, times the FIR's."""
        qs = np.quantile(speeds, np.linspace(0.03, 0.97, 16))
        f = np.outer(qs, n)
        h2 = np.exp(np.interp(np.log(np.maximum(f, 1e-9)), np.log(self._f_tab), np.log(self._h2_tab)))
        return h2.mean(axis=0) * moving_average_gain(n, self.config.moving_average_taps, self.config.spacing_m)

    def _noise_table(self, t_from: float, t_to: float) -> np.ndarray:
        """Temporal noise PSD of the rebuilt road on ``_f_tab`` for the window's time span [m^2/Hz]."""
        cfg, c = self.config, self._noise_parts
        if self.force_measured:
            m1 = m2 = 0.0
        else:  # the slopes' moments over the span, else the design's damping (no slope seen there)
            m1 = self.chain.design.b0_n_s_per_m
            m2 = m1 * m1
            if self._slope_t:
                ts, ss = np.concatenate(self._slope_t), np.concatenate(self._slope_s)
                sel = ss[(ts >= t_from) & (ts <= t_to)]
                if sel.size:
                    m1, m2 = float(sel.mean()), float(np.mean(sel * sel))
        sigma_f = cfg.sensor_noise_force_n if self.force_measured else 0.0
        d_gain = c["a"] + c["b"] * m1 + c["c"] * m2
        return (d_gain * cfg.sensor_noise_deflection_m**2 + c["accel"] * cfg.sensor_noise_accel_mps2**2
                + c["force"] * sigma_f**2) * 2.0 / self.fs + 1e-30

    def _noise_psd(self, n: np.ndarray, speeds: np.ndarray, table: np.ndarray) -> np.ndarray:
        """Spatial PSD of the assumed sensor noise in the rebuilt, averaged profile [m^3]: ``v G(n v)``."""
        qs = np.quantile(speeds, np.linspace(0.03, 0.97, 16))
        f = np.outer(qs, n)
        g = np.exp(np.interp(np.log(np.maximum(f, 1e-9)), np.log(self._f_tab), np.log(table)))
        return (g * qs[:, None]).mean(axis=0) * moving_average_gain(
            n, self.config.moving_average_taps, self.config.spacing_m)

    def _corrected(self, psd, speeds, lo, hi, noise_table):
        """Divide a Welch PSD by the chain's response after removing the noise; NaN outside the band."""
        cfg = self.config
        n = np.maximum(psd.n_cycles_per_m, 1e-9)
        gain = self._response_power(n, speeds)
        noise = self._noise_psd(n, speeds, noise_table)
        ok = ((psd.n_cycles_per_m >= lo) & (psd.n_cycles_per_m <= hi) & (gain >= cfg.min_response_power)
              & (psd.gd_m3 >= cfg.min_snr * noise))
        return np.where(ok, (psd.gd_m3 - noise) / np.where(gain > 0, gain, 1.0), np.nan), ok

    def _window(self, k: int, z: np.ndarray, t: np.ndarray, v: np.ndarray) -> Window | None:
        cfg = self.config
        if not np.all(np.isfinite(z)):
            return None  # a stop or a slow stretch: the window contributes nothing
        start_m = k * cfg.window_step_m
        welch = spectrum.welch_displacement_psd(z, cfg.spacing_m, segment_length_m=cfg.window_welch_segment_m)
        whole = spectrum.welch_displacement_psd(z, cfg.spacing_m, segment_length_m=cfg.window_length_m)
        lo, hi = seen_band_cycles_per_m(float(v.min()), float(v.max()), cfg.band_hz)
        lo = max(lo, welch.n_min_resolved_cycles_per_m) if np.isfinite(lo) else lo
        n = welch.n_cycles_per_m
        noise_table = self._noise_table(float(t.min()), float(t.max()))
        gd, ok = self._corrected(welch, v, lo, hi, noise_table)
        lo_w = max(lo, whole.n_min_resolved_cycles_per_m) if np.isfinite(lo) else lo
        per, _ = self._corrected(whole, v, lo_w, hi, noise_table)
        fit = free = None
        band_n = n[ok]
        if band_n.size >= 3:
            band = (float(band_n.min()), float(band_n.max()))
            try:
                fit = iso8608.fit_gd_n0(n[ok], gd[ok], band=band)
                free = iso8608.fit_free_waviness(n[ok], gd[ok], band=band)
            except iso8608.Iso8608Error:
                fit = free = None
        else:
            band = (float("nan"), float("nan"))
        pool = spectrum.to_log_grid(
            spectrum.SpatialPsd(n[ok], gd[ok], welch.n_segments, welch.dof[ok], welch.spacing_m,
                                welch.segment_length_m, welch.overlap, welch.n_min_resolved_cycles_per_m),
            POOL_GRID_EDGES) if band_n.size else None
        iri = self._window_iri(z, v, band) if fit is not None else None
        center_t = float(np.interp(len(z) / 2, np.arange(len(z)), t))
        lat = lon = hdg = None
        if self._gps.shape[1]:
            tg, la, lo_, hd = self._gps
            lat = float(np.interp(center_t, tg, la))
            lon = float(np.interp(center_t, tg, lo_))
            if np.all(np.isfinite(hd)):
                hdg = _circular_interp(center_t, tg, hd)
        return Window(
            index=k, start_m=start_m, end_m=start_m + cfg.window_length_m, center_time_s=center_t,
            lat=lat, lon=lon, heading_deg=hdg, mean_speed_mps=float(v.mean()),
            n_min_cycles_per_m=band[0], n_max_cycles_per_m=band[1],
            gd_n0_m3=fit.gd_n0_m3 if fit else None, waviness=free.waviness if free else None,
            gd_n0_free_m3=free.gd_n0_m3 if free else None, iso_class=fit.iso_class if fit else None,
            iri_m_per_km=iri, psd_n_cycles_per_m=n, psd_gd_m3=gd,
            pool_gd_m3=pool.gd_m3 if pool is not None else np.full(POOL_GRID_EDGES.size - 1, np.nan),
            pool_dof=pool.dof if pool is not None else np.zeros(POOL_GRID_EDGES.size - 1),
            periodogram_gd_m3=per,
        )

    def _window_iri(self, z: np.ndarray, v: np.ndarray, band: tuple[float, float]) -> float | None:
        """ASTM E1926 IRI of the window's profile, equalised by the chain's amplitude response in band."""
        cfg = self.config
        zz = z - np.linspace(z[0], z[-1], z.size)  # remove the chord: rfft assumes a periodic signal
        spec = np.fft.rfft(zz)
        n = np.fft.rfftfreq(zz.size, cfg.spacing_m)
        gain = np.sqrt(self._response_power(np.maximum(n, 1e-9), v))
        lo, hi = band
        inside = (n >= lo) & (n <= hi) & (gain ** 2 >= cfg.min_response_power)
        spec = np.where(inside, spec / np.where(gain > 0, gain, 1.0), spec)
        eq = np.fft.irfft(spec, n=zz.size)
        try:
            return iri_mod.iri_m_per_km(eq, cfg.spacing_m)
        except ValueError:
            return None

    # -- end -----------------------------------------------------------------
    def finish(self) -> DriveResult:
        """Drive-level result from every window so far (no partial window is made)."""
        if self._pending_k:  # windows a deferred feed left undone
            self.flush_windows()
        t0 = time.perf_counter()
        n = None
        if self.windows:
            cfg = self.config
            n = np.fft.rfftfreq(self._len_pts, cfg.spacing_m)
            stack = np.vstack([w.periodogram_gd_m3 for w in self.windows])
            valid = np.isfinite(stack)
            count = valid.sum(axis=0)
            with np.errstate(invalid="ignore"):
                mean = np.where(count > 0, np.nansum(stack, axis=0) / np.maximum(count, 1), np.nan)
            use = count >= max(1, 0.5 * len(self.windows))
        fit = free = None
        octaves = []
        iri = None
        if n is not None and np.count_nonzero(use) >= 3:
            band = (float(n[use].min()), float(n[use].max()))
            fit = iso8608.fit_gd_n0(n[use], mean[use], band=band)
            free = iso8608.fit_free_waviness(n[use], mean[use], band=band)
            octaves = iso8608.octave_bands(n[use], mean[use], band=band)
            iris = [w.iri_m_per_km for w in self.windows if w.iri_m_per_km is not None]
            iri = float(np.mean(iris)) if iris else None
        self.seconds["spectrum"] += time.perf_counter() - t0
        secs = dict(self.seconds)
        secs["total"] = sum(secs.values())
        return DriveResult(self.windows, n if n is not None else np.empty(0),
                           mean if n is not None else np.empty(0), fit, free, octaves, iri, self.samples, secs)


def process_drive(car: QuarterCar, sample_rate_hz: float, *, sprung_accel_mps2, deflection_m, speed_mps,
                  damper_current_a=None, damper_force_n=None, lat=None, lon=None, heading_deg=None,
                  config: ProcessingConfig | None = None, observer: str = "hinf",
                  chunk_samples: int | None = None, progress=None) -> DriveResult:
    """Process a whole drive (optionally in chunks of ``chunk_samples``, e.g. for progress)."""
    tp = TripProcessor(car, sample_rate_hz, config, observer=observer,
                       force_measured=damper_force_n is not None)
    n = len(sprung_accel_mps2)
    step = chunk_samples or n
    for i in range(0, n, step):
        sl = slice(i, min(i + step, n))

        def pick(x, sl=sl):  # sl bound now (the function is used within this iteration only)
            return None if x is None else np.asarray(x)[sl]
        tp.feed(sprung_accel_mps2=pick(sprung_accel_mps2), deflection_m=pick(deflection_m),
                speed_mps=pick(speed_mps), damper_current_a=pick(damper_current_a),
                damper_force_n=pick(damper_force_n), lat=pick(lat), lon=pick(lon),
                heading_deg=pick(heading_deg))
        if progress is not None:
            progress(sl.stop - sl.start)
    return tp.finish()
