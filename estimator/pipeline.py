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
trip start, so the cut does not change them (tests pin within 1 %).

References
----------
.. [1] Madhusudhana (``shared/seed``), sections 3.1-3.2.
.. [2] ISO 8608:2016. [3] ASTM E1926-08, Sayers et al. (1986).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import iri as iri_mod
from . import iso8608, spectrum
from .chain import RoadChain, chain_for
from .spatial import TEMPORAL_BAND_HZ, SpatialResampler, moving_average_gain, seen_band_cycles_per_m
from .vehicle import QuarterCar

__all__ = ["ProcessingConfig", "Window", "DriveResult", "TripProcessor", "process_drive", "POOL_GRID_EDGES"]

#: Fixed log-spaced spatial-frequency grid on which windows report their PSD for
#: pooling across passes: 6 bins per octave over ISO 8608's band. [cycles/m]
POOL_GRID_EDGES = np.geomspace(0.011, 2.83, int(round(6 * np.log2(2.83 / 0.011))) + 1)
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
        def f(x):
            return None if x is None or not np.isfinite(x) else float(x)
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
    >>> # tp = TripProcessor(car, 500.0); windows = tp.feed(...); result = tp.finish()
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
        self._next_window = 0
        self._gps = np.empty((4, 0))  # rows t_s, lat, lon, heading_deg (NaN if unknown), pruned as windows pass
        self.windows: list[Window] = []
        self.samples = 0
        self._step_pts = int(round(cfg.window_step_m / cfg.spacing_m))
        self._len_pts = int(round(cfg.window_length_m / cfg.spacing_m))
        # |H(f)|^2 on a log grid, interpolated per window
        self._f_tab = np.geomspace(0.01, 0.5 * self.fs, 1200)
        self._h2_tab = np.abs(self.chain.road_gain(self._f_tab, force_measured=force_measured)) ** 2 + 1e-30
        self._noise_parts = self.chain.noise_components(self._f_tab)
        self._slope_t: list[np.ndarray] = []  # damper-map slope dF/dv, every SLOPE_DECIMATION-th sample
        self._slope_s: list[np.ndarray] = []

    # -- persistence ---------------------------------------------------------
    def __getstate__(self) -> dict:
        """Picklable state for carrying a trip across processes: the chain is rebuilt (cached) on load."""
        state = self.__dict__.copy()
        chain = state.pop("chain")
        state["_chain_spec"] = (chain.design.kind, chain.design.weights)
        return state

    def __setstate__(self, state: dict) -> None:
        kind, weights = state.pop("_chain_spec")
        self.__dict__.update(state)
        self.chain = chain_for(self.car, self.fs, kind=kind, weights=weights)

    # -- input ---------------------------------------------------------------
    def feed(self, *, sprung_accel_mps2, deflection_m, speed_mps, damper_current_a=None,
             damper_force_n=None, lat=None, lon=None, heading_deg=None, gps_time_s=None) -> list[Window]:
        """Feed the next contiguous chunk (per-sample arrays). Returns windows completed by it.

        GPS: either per-sample ``lat``, ``lon``, ``heading_deg`` or fixes at
        ``gps_time_s`` (seconds from the trip start).
        """
        a = np.asarray(sprung_accel_mps2, dtype=float)
        d = np.asarray(deflection_m, dtype=float)
        v = np.asarray(speed_mps, dtype=float)
        if not (a.shape == d.shape == v.shape) or a.ndim != 1:
            raise ValueError(f"sprung_accel_mps2, deflection_m and speed_mps must be 1-D of one length, "
                             f"shapes {a.shape}, {d.shape}, {v.shape} were given")
        t = (self.samples + np.arange(a.size)) / self.fs
        if lat is not None and lon is not None:
            self._add_gps(t if gps_time_s is None else np.asarray(gps_time_s, dtype=float), lat, lon, heading_deg)
        t0 = time.perf_counter()
        road, _vel, _force, self.state = self.chain.run(
            deflection_m=d, sprung_accel_mps2=a, damper_current_a=damper_current_a,
            damper_force_n=damper_force_n, state=self.state)
        if damper_force_n is None:
            pick = np.nonzero((self.samples + np.arange(a.size)) % SLOPE_DECIMATION == 0)[0]
            vel, cur = _vel[pick], np.asarray(damper_current_a, dtype=float)[pick]
            dmap = self.car.damper
            slope = (dmap.force_n(vel + SLOPE_STEP_MPS, cur) - dmap.force_n(vel - SLOPE_STEP_MPS, cur)) / (
                2 * SLOPE_STEP_MPS)
            self._slope_t.append(t[pick])
            self._slope_s.append(slope)
        t1 = time.perf_counter()
        g, z, tg = self.resampler.feed(t, v, road)
        vg = np.interp(tg, t, v) if g.size else np.empty(0)
        z = self._moving_average(z)
        self._buf_z = np.concatenate((self._buf_z, z))
        self._buf_t = np.concatenate((self._buf_t, tg))
        self._buf_v = np.concatenate((self._buf_v, vg))
        self.samples += a.size
        t2 = time.perf_counter()
        self.seconds["filter"] += t1 - t0
        self.seconds["spatial"] += t2 - t1
        return self._emit_windows()

    def _add_gps(self, t_s, lat, lon, heading_deg) -> None:
        """Keep GPS fixes at most ``GPS_KEEP_HZ`` (per-sample positions are thinned) for the window centres."""
        t_s = np.asarray(t_s, dtype=float)
        hd = np.full(t_s.size, np.nan) if heading_deg is None else np.asarray(heading_deg, dtype=float)
        fix = np.vstack([t_s, np.asarray(lat, dtype=float), np.asarray(lon, dtype=float), hd])
        dt = (t_s[-1] - t_s[0]) / (t_s.size - 1) if t_s.size > 1 else 0.0
        if dt > 0:
            step = max(1, int(round(1.0 / (GPS_KEEP_HZ * dt))))
            keep = np.zeros(t_s.size, dtype=bool)
            keep[::step] = True
            keep[-1] = True
            fix = fix[:, keep]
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
    def _emit_windows(self) -> list[Window]:
        out = []
        buf_end = self._buf_start + self._buf_z.size
        while self._next_window * self._step_pts + self._len_pts <= buf_end:
            k = self._next_window
            i0 = k * self._step_pts - self._buf_start
            sl = slice(i0, i0 + self._len_pts)
            t0 = time.perf_counter()
            w = self._window(k, self._buf_z[sl], self._buf_t[sl], self._buf_v[sl])
            self.seconds["spectrum"] += time.perf_counter() - t0
            if w is not None:
                self.windows.append(w)
                out.append(w)
            self._next_window += 1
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
        else:
            m1 = m2 = None
            if self._slope_t:
                ts, ss = np.concatenate(self._slope_t), np.concatenate(self._slope_s)
                sel = ss[(ts >= t_from) & (ts <= t_to)]
                if sel.size:
                    m1, m2 = float(sel.mean()), float(np.mean(sel * sel))
            if m1 is None:
                m1 = self.chain.design.b0_n_s_per_m
                m2 = m1 * m1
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

        def pick(x):
            return None if x is None else np.asarray(x)[sl]
        tp.feed(sprung_accel_mps2=pick(sprung_accel_mps2), deflection_m=pick(deflection_m),
                speed_mps=pick(speed_mps), damper_current_a=pick(damper_current_a),
                damper_force_n=pick(damper_force_n), lat=pick(lat), lon=pick(lon),
                heading_deg=pick(heading_deg))
        if progress is not None:
            progress(sl.stop - sl.start)
    return tp.finish()
