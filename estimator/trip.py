"""One corner of one trip, fed chunk by chunk: the streaming state between chunks.

:class:`TripProcessor` runs the chain on each chunk (``RoadChain``: observer and rebuild, time domain),
resamples the rebuilt road onto the 5 cm grid from the trip start (``SpatialResampler``; stopped or
slow samples are invalid), applies the thesis' moving average, and cuts windows at fixed distances
from the trip start (:mod:`estimator.windows` computes them), so the cut into chunks does not change
them (tests pin within 1 %). Between chunks it keeps the filter states, the distance, the spatial tail
not yet in a window, the damper map's slopes and the GPS fixes the next windows need; between
processes that state travels as a versioned record of plain arrays (:meth:`TripProcessor.to_state`,
:mod:`estimator.trip_state`), never pickled.

The filter stage runs compiled sections (``estimator.chain``, equal to ``sosfilt`` to the last bit) and
a compiled damper map (``DamperMap.force_n``, equal to its numpy path to the last bit); the resampling is
compiled (:func:`_resample`, ``estimator._c_windows``), equal to ``SpatialResampler.feed`` to the last bit.

References
----------
.. [1] Madhusudhana (MSc thesis, Chalmers University of Technology), sections 3.1-3.2.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _c_windows, iso8608
from .chain import RoadChain, chain_for
from .events import EventDetector, RoadEvent
from .spatial import TEMPORAL_BAND_HZ, SpatialResampler
from .vehicle import QuarterCar
from .windows import Window, WindowPlan, windows_batch

__all__ = ["ProcessingConfig", "DriveResult", "TripProcessor"]

#: The damper map's local slope (for the noise model) is sampled on every 8th sample of the trip.
SLOPE_DECIMATION = 8
#: Half-step of the central difference giving the map's slope. [m/s]
SLOPE_STEP_MPS = 0.01
#: GPS fixes kept for placing window centres; per-sample positions are thinned to this rate. [Hz]
GPS_KEEP_HZ = 10.0
#: Windows done together at most (a whole drive fed at once is cut into batches of this many):
#: bounds the batch's work arrays to a few MB; ~20 windows complete per 60 s chunk at 20 m/s.
_BATCH_WINDOWS = 64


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
    events : True
        Detect road events (potholes, bumps, joints; :mod:`estimator.events`, docs/events.md) on the
        rebuilt profile as the stream goes.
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
    events: bool = True

    def __post_init__(self):
        if not self.spacing_m > 0:
            raise ValueError(f"spacing_m must be positive, {self.spacing_m!r} was given")
        ratio = self.window_step_m / self.spacing_m
        if abs(ratio - round(ratio)) > 1e-9 or self.window_length_m < self.window_step_m:
            raise ValueError("window_step_m must be a whole number of spacings and <= window_length_m")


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
    events: list[RoadEvent] = field(default_factory=list)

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
    and ``np.interp`` pass over the chunk several times, each with its own
    temporaries; two compiled passes do the same arithmetic. Measured equal to ``feed``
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
    >>> from estimator.vehicle import THESIS_QUARTER_CAR as car
    >>> from roadahead_sim.drive import simulate_drive  # the simulator: the extra [sim]
    >>> from roadahead_sim.roads import iso8608_road
    >>> rng = np.random.default_rng(0)
    >>> road = iso8608_road("C", length_m=700.0, rng=rng)
    >>> d = simulate_drive(car, road, speed_mps=20.0, sample_rate_hz=500.0, rng=rng, duration_s=30.0)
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
                        "spectrum": 0.0, "events": 0.0}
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
        self.events: list[RoadEvent] = []  # every event of the trip so far (results, not state)
        self._detector = (EventDetector(cfg.spacing_m, chain=self.chain, force_measured=force_measured,
                                        moving_average_taps=cfg.moving_average_taps) if cfg.events else None)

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
        after which :attr:`windows_completed` first exceeded ``k``). Why: the batched window stage has a cost
        a call whatever the number of windows; a worker processing a run of chunks (a backlog) pays it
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
            # every SLOPE_DECIMATION-th sample of the trip (a strided slice), looked up in the compiled map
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
        if self._detector is not None:
            self.events.extend(self._detector.feed(z, tg, vg, self._gps if self._gps.shape[1] else None))
            self.seconds["events"] += time.perf_counter() - t2
        return self._emit_windows(defer=defer_windows)

    def take_events(self) -> list[RoadEvent]:
        """The road events completed since the last call, in ``distance_m`` order (:mod:`estimator.events`).

        An event is complete once the profile some 80 m past it is in; :meth:`finish` (or
        :meth:`finish_events`) completes the rest.
        """
        return [] if self._detector is None else self._detector.take()

    def finish_events(self) -> list[RoadEvent]:
        """The events of the trip's last stretch, decided now as if the profile ended here (as :meth:`finish`
        decides them), with any completed ones not taken yet; in ``distance_m`` order.

        For a trip that has ended but whose end was never marked (a service's trip has no last chunk): the
        processor is not to be fed after this (its detector has no context beyond this point).
        """
        self._decide_last_events()
        return self.take_events()

    def _decide_last_events(self) -> None:
        """The detector decides what is left of the profile, as at its end (its events kept and pending)."""
        if self._detector is not None:
            t_ev = time.perf_counter()
            self.events.extend(self._detector.finish(self._gps if self._gps.shape[1] else None))
            self.seconds["events"] += time.perf_counter() - t_ev

    def _add_gps(self, t_s, lat, lon, heading_deg, n_samples: int) -> None:
        """Keep GPS fixes at most ``GPS_KEEP_HZ`` (per-sample positions are thinned) for the window centres.

        ``t_s`` None: one fix per sample of this chunk, at the samples' times ``(samples + i) / fs``,
        computed only for the fixes kept (as numpy computes them for all). Only the kept fixes are read:
        per-sample positions of a long chunk are not copied whole.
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
            if len(self._slope_t) > 1:  # one array for all the batches below (the same samples)
                self._slope_t, self._slope_s = [np.concatenate(self._slope_t)], [np.concatenate(self._slope_s)]
            ready_k = np.asarray(ready)
            for i in range(0, ready_k.size, _BATCH_WINDOWS):  # bounded batches: bounded memory
                out.extend(self._windows(ready_k[i:i + _BATCH_WINDOWS]))
            self.windows.extend(out)
            self.seconds["spectrum"] += time.perf_counter() - t0
        if self._slope_t and self._buf_t.size:
            keep_from = self._buf_t[min(self._next_window * self._step_pts - self._buf_start,
                                        self._buf_t.size - 1)] - 1.0
            ts, ss = np.concatenate(self._slope_t), np.concatenate(self._slope_s)
            self._slope_t, self._slope_s = [ts[ts >= keep_from]], [ss[ts >= keep_from]]
            if self._gps.shape[1] > 2:  # keep one fix before the oldest buffered time
                gps_from = keep_from
                oldest = self._detector.oldest_time_s() if self._detector is not None else None
                if oldest is not None and oldest - 1.0 < gps_from:  # the detector places events further back
                    gps_from = oldest - 1.0
                first = max(0, int(np.searchsorted(self._gps[0], gps_from)) - 1)
                self._gps = self._gps[:, first:]
        drop = self._next_window * self._step_pts - self._buf_start
        if drop > 0:
            self._buf_z, self._buf_t, self._buf_v = self._buf_z[drop:], self._buf_t[drop:], self._buf_v[drop:]
            self._buf_start += drop
        return out

    def _window_plan(self) -> WindowPlan:
        """The plan, shared by the chain's processors of one rate, input kind and configuration.

        (It derives only from those: a processor rebuilt from a trip state takes it from the chain instead
        of building it again.) Raises :class:`~estimator.spectrum.SpectrumError` for a configuration whose
        Welch segments do not fit a window (:meth:`WindowPlan.build`); nothing is kept then.
        """
        plan = self.__dict__.get("_plan")
        if plan is None:
            plans = self.chain.__dict__.setdefault("_window_plans", {})
            key = (self.fs, bool(self.force_measured), self.config)
            try:
                plan = plans[key]
            except KeyError:
                plan = plans.setdefault(key, self._build_plan())
            except TypeError:  # a configuration that does not hash: this processor's own plan
                plan = self._build_plan()
            self._plan = plan
        return plan

    def _build_plan(self) -> WindowPlan:
        return WindowPlan.build(self.config, self.fs, window_points=self._len_pts, force_measured=self.force_measured,
                                b0_n_s_per_m=self.chain.design.b0_n_s_per_m, f_tab=self._f_tab, h2_tab=self._h2_tab,
                                noise_parts=self._noise_parts)

    def _windows(self, ks: np.ndarray) -> list[Window]:
        """The windows ``ks`` (complete, in the buffer), computed together; one holding a stop or a slow
        stretch contributes nothing. The plan is asked for only when a window is left to compute."""
        n_len = self._len_pts
        rows = ks * self._step_pts - self._buf_start  # window k = buffer[rows[k] : rows[k] + n_len]
        view = np.lib.stride_tricks.sliding_window_view
        z = view(self._buf_z, n_len)[rows]
        keep = np.isfinite(z).all(axis=1)
        if not keep.any():
            return []
        if not keep.all():
            ks, rows, z = ks[keep], rows[keep], z[keep]
        t, v = view(self._buf_t, n_len)[rows], view(self._buf_v, n_len)[rows]
        slopes = None
        if self._slope_t:
            slopes = ((self._slope_t[0], self._slope_s[0]) if len(self._slope_t) == 1
                      else (np.concatenate(self._slope_t), np.concatenate(self._slope_s)))
        return windows_batch(self._window_plan(), ks, z, t, v, damper_slopes=slopes,
                             gps=self._gps if self._gps.shape[1] else None)

    def finish(self) -> DriveResult:
        """Drive-level result from every window so far (no partial window is made)."""
        if self._pending_k:  # windows a deferred feed left undone
            self.flush_windows()
        self._decide_last_events()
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
                           mean if n is not None else np.empty(0), fit, free, octaves, iri, self.samples, secs,
                           sorted(self.events, key=lambda e: e.distance_m))
