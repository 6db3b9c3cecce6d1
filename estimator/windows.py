"""The windows of a trip: 100 m of rebuilt profile every 50 m, each corrected and classed.

A window's Welch PSD (Hamming, 50 %) is divided by the chain's known response:
the chain from the true road to the rebuilt road is linear (``RoadChain.road_gain``);
at speed ``v`` a spatial frequency ``n`` is the temporal frequency ``f = n v``,
so the estimate is divided by the mean of ``|H(n v_k)|^2`` over the window's
speeds ``v_k``, times the moving average's gain, after the assumed sensor
noise's PSD through the same chain is subtracted. Only the band where that gain
is at least ``min_response_power`` and inside what the car sees at its speed is
reported (``n_min_cycles_per_m``, ``n_max_cycles_per_m``), and fitted by ISO 8608
(``w = 2`` and free waviness) and pooled on ``POOL_GRID_EDGES``. IRI per window
is ASTM E1926 on the window's profile after the same correction applied as an
amplitude equaliser inside the band.

The windows a chunk completes are computed together (:func:`windows_batch`): the
two Welch PSDs as one rfft over all segments, the speed quantiles from one sort,
the response and noise power only on the bins between the batch's lowest and
highest band edge (outside the band they are never used), both interpolations
with one bracket search, the fits compiled (the same Whittle estimates; the free
waviness by safeguarded Newton instead of brentq, to 1e-13 instead of 1e-10),
the pooling as a matrix product, and the IRI over all rows
(``iri.iri_m_per_km_batch``). Why: one window at a time repeats every step's
set-up (scipy's Welch, the quantiles, the root finder, the IRI's filter) per
window. The arithmetic is the one-window-at-a-time reference's
(``tests/estimator/reference_windows.py``): every window's fields and the drive result
within 1e-10 relative of it; the free fit differs most (the reference's root
stops at 1e-10), the rest by ~1e-14 (``tests/estimator/test_reference_windows.py``). The
kernels are C (``estimator._c_windows``, built with the package): nothing
compiles at run time.

References
----------
.. [1] Madhusudhana (MSc thesis, Chalmers University of Technology), sections 3.1-3.2.
.. [2] ISO 8608:2016. [3] ASTM E1926-08, Sayers et al. (1986).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from . import _c_windows, iso8608, spectrum
from . import iri as iri_mod
from .pool_grid import POOL_GRID_EDGES
from .spatial import moving_average_gain

if TYPE_CHECKING:  # trip imports this module
    from .trip import ProcessingConfig

__all__ = ["Window", "WindowPlan", "windows_batch"]

#: Speed quantiles at which a window's response and noise power are averaged.
_SPEED_QUANTILES = np.linspace(0.03, 0.97, 16)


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
        def f(x):  # math.isfinite: these are scalars, np.isfinite's array machinery is not needed
            return None if x is None or not math.isfinite(x) else float(x)
        return {
            "index": self.index, "start_m": self.start_m, "end_m": self.end_m,
            "center_time_s": f(self.center_time_s), "lat": f(self.lat), "lon": f(self.lon),
            "heading_deg": f(self.heading_deg), "mean_speed_mps": f(self.mean_speed_mps),
            "iso_class": self.iso_class, "gd_n0_m3": f(self.gd_n0_m3), "waviness": f(self.waviness),
            "gd_n0_free_m3": f(self.gd_n0_free_m3), "iri_m_per_km": f(self.iri_m_per_km),
            "n_min_cycles_per_m": f(self.n_min_cycles_per_m), "n_max_cycles_per_m": f(self.n_max_cycles_per_m),
        }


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
    (``estimator._c_windows``) instead of numpy's five.
    """
    z = np.ascontiguousarray(z, dtype=float)
    if z.ndim != 2 or out.shape != z.shape:
        raise ValueError(f"z must be 2-D and out of its shape, shapes {z.shape}, {out.shape} were given")
    _c_windows.chord_removed(z, z.shape[0], z.shape[1], _f64_out(out, "out"))


def _row_quantiles(x: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``np.quantile(x, q, axis=1).T`` from one sort per row: numpy's 'linear' method, the same lerp.

    (np.quantile partitions around 32 indices a call; one sort serves all of them.)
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
    ``[w_lo, w_hi]`` (iso8608's Iso8608Error: both are dropped).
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
    which a CLI run's start otherwise does without)."""
    s = np.sort(x)
    return s[np.concatenate(([True], s[1:] != s[:-1]))] if s.size else s


@dataclass(frozen=True, eq=False)
class WindowPlan:
    """What the batched windows need, made once per chain, rate, input kind and configuration (not stored).

    ``n`` is the union of the frequency grids used (the 50 m and 100 m Welch
    grids and the IRI's rfft grid; with the defaults the 100 m one holds the
    others), ``col_*`` map each grid into it; ``log_f``, ``log_h2`` the chain's
    power gain ``|H(f)|^2`` on its log grid, ``noise_parts`` the sensor noise's
    components there (``RoadChain.noise_components``), ``b0_n_s_per_m`` the
    damping the noise model assumes where no slope of the damper map was seen.
    """

    config: ProcessingConfig
    sample_rate_hz: float
    force_measured: bool
    b0_n_s_per_m: float
    noise_parts: dict[str, np.ndarray]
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
    def build(cls, config: ProcessingConfig, sample_rate_hz: float, *, window_points: int, force_measured: bool,
              b0_n_s_per_m: float, f_tab: np.ndarray, h2_tab: np.ndarray,
              noise_parts: dict[str, np.ndarray]) -> WindowPlan:
        """The plan for windows of ``window_points`` grid points; ``f_tab``, ``h2_tab``: ``|H(f)|^2`` on a log grid.

        Raises :class:`~estimator.spectrum.SpectrumError` when a Welch segment of the configuration does not
        fit a window (``window_welch_segment_m`` longer than ``window_length_m``, or either shorter than 8
        grid points): the error :func:`~estimator.spectrum.welch_displacement_psd` gives on such a window.
        """
        cfg = config
        probe = np.zeros((1, window_points))
        unfit: spectrum.SpectrumError | None = None
        try:
            n_w = spectrum.welch_displacement_psd_batch(probe, cfg.spacing_m,
                                                        segment_length_m=cfg.window_welch_segment_m).n_cycles_per_m
            n_h = spectrum.welch_displacement_psd_batch(probe, cfg.spacing_m,
                                                        segment_length_m=cfg.window_length_m).n_cycles_per_m
        except spectrum.SpectrumError as exc:
            unfit = exc
        if unfit is not None:  # the one-profile estimate's error, in the order a window meets the two lengths
            for seg in (cfg.window_welch_segment_m, cfg.window_length_m):
                spectrum.welch_displacement_psd(probe[0], cfg.spacing_m, segment_length_m=seg)
            raise unfit
        n_i = np.fft.rfftfreq(window_points, cfg.spacing_m)
        n = _sorted_distinct(np.concatenate((n_w, n_h, n_i)))
        log_f, log_h2 = np.log(f_tab), np.log(h2_tab)
        dlog_f = log_f[1:] - log_f[:-1]
        return cls(config=cfg, sample_rate_hz=sample_rate_hz, force_measured=force_measured,
                   b0_n_s_per_m=b0_n_s_per_m, noise_parts=noise_parts,
                   n=n, ma=moving_average_gain(np.maximum(n, 1e-9), cfg.moving_average_taps, cfg.spacing_m),
                   col_w=np.searchsorted(n, n_w), col_h=np.searchsorted(n, n_h), col_i=np.searchsorted(n, n_i),
                   n_i=n_i, log_f=log_f, log_h2=log_h2, dlog_f=dlog_f, slope_h2=(log_h2[1:] - log_h2[:-1]) / dlog_f)


def windows_batch(plan: WindowPlan, ks: np.ndarray, z: np.ndarray, t: np.ndarray, v: np.ndarray, *,
                  damper_slopes: tuple[np.ndarray, np.ndarray] | None, gps: np.ndarray | None) -> list[Window]:
    """The windows ``ks`` from their profiles ``z`` (finite), grid times ``t`` and speeds ``v``, one row each.

    ``damper_slopes``: ``(t_s, dF/dv)``, the damper map's slope samples (ascending times) the noise model
    averages over each window's time span (None: none seen; the design's damping is assumed);
    ``gps``: rows ``t_s, lat, lon, heading_deg`` (NaN headings: none reported), or None.
    """
    cfg = plan.config
    n_len = z.shape[1]
    if gps is not None and not gps.shape[1]:
        gps = None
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
        log_table = np.log(_noise_tables(plan, damper_slopes, t.min(axis=1), t.max(axis=1), slice(j0, j1)))
        slopes = (log_table[:, 1:] - log_table[:, :-1]) / plan.dlog_f[j0:j1 - 1]
        h_log = np.empty(lf.shape)
        g_log = np.empty(lf.shape)
        _interp_two(lf, plan.log_f, plan.log_h2, plan.slope_h2, log_table, slopes, j0, h_log, g_log)
        ma = plan.ma[c0:c1]
        gain = np.exp(h_log).mean(axis=1) * ma
        noise = (np.exp(g_log) * qs[:, :, None]).mean(axis=1) * ma
    gd, ok = _corrected_batch(cfg, pw, plan.col_w, lo_w, hi, gain, noise, c0, c1)
    per, _ = _corrected_batch(cfg, ph, plan.col_h, lo_h, hi, gain, noise, c0, c1)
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
        iri[fitted] = _iri_batch(plan, z[fitted], band_lo[fitted], band_hi[fitted],
                                 None if gain is None else gain[fitted], c0, c1)
    # window centre: np.interp(len / 2, arange(len), t) on an integer grid
    half = n_len / 2
    j = int(np.floor(half))
    center = t[:, j] if j == half or j + 1 >= n_len else (t[:, j + 1] - t[:, j]) / 1.0 * (half - j) + t[:, j]
    mean_v = v.mean(axis=1).tolist()
    out = []
    nan_pool, zero_pool = np.full(POOL_GRID_EDGES.size - 1, np.nan), np.zeros(POOL_GRID_EDGES.size - 1)
    fi = 0
    gps_heading = gps is not None and bool(np.all(np.isfinite(gps[3])))
    if gps is not None:  # every window's position at once: np.interp per element, as the reference's one by one
        tg, la, lo_, hd = gps
        lat_list, lon_list = np.interp(center, tg, la).tolist(), np.interp(center, tg, lo_).tolist()
        if gps_heading:  # the circular interpolation's sine and cosine, for all the centres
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
                hdg = float(np.rad2deg(np.arctan2(hd_sin[i], hd_cos[i])) % 360.0)  # sine and cosine, as above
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


def _corrected_batch(cfg, psd, col, lo, hi, gain, noise, c0, c1):
    """The PSD's rows less the noise, divided by the gain inside each row's band ``[lo, hi]`` where the gain is
    at least ``min_response_power`` and the PSD ``min_snr`` times the noise, else NaN; and that mask.

    ``col`` maps the PSD's bins to the union grid; the gain and noise are known on its columns ``[c0, c1)``.
    """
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


def _iri_batch(plan, z, band_lo, band_hi, gain, c0, c1) -> np.ndarray:
    """ASTM E1926 IRI of every row, equalised by the chain's amplitude response in band (NaN: none)."""
    cfg = plan.config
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
    except ValueError:  # a row that cannot give an IRI gives NaN, the others theirs
        out = np.full(eq.shape[0], np.nan)
        for i, row in enumerate(eq):
            try:
                out[i] = iri_mod.iri_m_per_km(row, cfg.spacing_m)
            except ValueError:
                pass
        return out


def _noise_tables(plan, damper_slopes, t_from: np.ndarray, t_to: np.ndarray, cols: slice = slice(None)) -> np.ndarray:
    """Temporal noise PSD of the rebuilt road for each window's time span on the plan's log grid's ``cols``,
    shape ``(W, len)`` [m^2/Hz]: the damper map's slope moments over the span (else the design's damping)."""
    cfg = plan.config
    c = {k: v[cols] for k, v in plan.noise_parts.items()}
    nw = t_from.size
    if plan.force_measured:
        m1 = m2 = np.zeros(nw)
    else:
        b0 = plan.b0_n_s_per_m
        m1, m2 = np.full(nw, b0), np.full(nw, b0 * b0)
        if damper_slopes is not None:
            ts, ss = damper_slopes
            i0 = np.searchsorted(ts, t_from, side="left")  # ts ascending: [t_from, t_to] is a run
            i1 = np.searchsorted(ts, t_to, side="right")
            _slope_moments(np.ascontiguousarray(ss, dtype=float), i0, i1, m1, m2)  # = sel.mean(), mean(sel**2)
    sigma_f = cfg.sensor_noise_force_n if plan.force_measured else 0.0
    d_gain = c["a"] + c["b"] * m1[:, None] + c["c"] * m2[:, None]
    return (d_gain * cfg.sensor_noise_deflection_m**2 + c["accel"] * cfg.sensor_noise_accel_mps2**2
            + c["force"] * sigma_f**2) * 2.0 / plan.sample_rate_hz + 1e-30

