"""The one-window-at-a-time path of the windows: the reference the batched path is held to (tests only).

:class:`ReferenceTripProcessor` is :class:`estimator.trip.TripProcessor` with each window computed on
its own, by the library's one-profile functions: ``spectrum.welch_displacement_psd`` (scipy's
Welch), ``np.quantile`` of the speeds, ``np.interp`` of the chain's tables on every bin,
``iso8608.fit_gd_n0`` and ``fit_free_waviness`` (brentq), ``spectrum.to_log_grid`` and
``iri.iri_m_per_km``, and the window centre's position by ``np.interp`` (the heading on the circle).
Everything else (the chain, the resampling, the buffers, the drive result) is the processor's own.

:mod:`estimator.windows` claims its batch is this arithmetic: every window's fields and the drive
result within 1e-10 relative (``tests/estimator/test_reference_windows.py``).
"""

from __future__ import annotations

import numpy as np

from estimator import iri as iri_mod
from estimator import iso8608, spectrum
from estimator.pool_grid import POOL_GRID_EDGES
from estimator.spatial import moving_average_gain, seen_band_cycles_per_m
from estimator.trip import TripProcessor
from estimator.windows import Window

__all__ = ["ReferenceTripProcessor"]


def _circular_interp(t, tp, deg):
    rad = np.deg2rad(deg)
    s = np.interp(t, tp, np.sin(rad))
    c = np.interp(t, tp, np.cos(rad))
    return float(np.rad2deg(np.arctan2(s, c)) % 360.0)


class ReferenceTripProcessor(TripProcessor):
    """A :class:`~estimator.trip.TripProcessor` whose windows are computed one at a time (see the module)."""

    def _windows(self, ks: np.ndarray) -> list[Window]:
        out = []
        for k in ks.tolist():
            i0 = k * self._step_pts - self._buf_start
            sl = slice(i0, i0 + self._len_pts)
            w = self._window(k, self._buf_z[sl], self._buf_t[sl], self._buf_v[sl])
            if w is not None:
                out.append(w)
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
