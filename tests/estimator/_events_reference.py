"""The road-event detector's sizing and candidate evaluation as they were before the per-event cost cut:
the test reference (tests/estimator/test_events.py pins the fast path in estimator.events to it).

Kept verbatim from estimator/events.py (branch events, fb35ca0): no caches, the full-length template,
the statistics of a candidate over its whole window, the QR per event.
"""

from __future__ import annotations

import math

import numpy as np

from estimator.events import (
    _MIN_GAIN,
    _TEMPLATE_POINTS,
    STAT_STEP,
    STEP_FIT_M,
    STEP_RSS_RATIO,
    THRESHOLD,
    EventDetector,
    RoadEvent,
    _ChainResponse,
    _edge_balance,
    _edge_kind,
    _edge_points,
    _Geometry,
    _measure_pulse,
    _placed,
    _stats,
)

__all__ = ["ReferenceDetector"]


def _through(resp: _ChainResponse, template: np.ndarray, speed_mps: float) -> np.ndarray:
    return np.fft.irfft(np.fft.rfft(template) * resp.gain(speed_mps), n=template.size)


def _tukey(n_pts: int, length_pts: float) -> np.ndarray:
    """The detector's pulse template: flat top, cosine edges an eighth of the length each, centred."""
    u = np.abs(np.arange(n_pts) - n_pts // 2) / max(length_pts, 1e-9) * 2.0  # 1 at the pulse's edge
    edge = 0.25
    y = np.where(u <= 1.0 - edge, 1.0, 0.5 * (1.0 + np.cos(np.pi * (u - (1.0 - edge)) / edge)))
    return np.where(u >= 1.0, 0.0, y)


def _size_pulse(resp: _ChainResponse, speed_mps: float, amp_seen: float, len_seen_pts: float,
                centre_seen: float) -> tuple[float, float, float]:
    """(amplitude, length_pts, centre) corrected for the chain at ``speed_mps``."""
    n = _TEMPLATE_POINTS
    mid = n // 2
    trial = max(len_seen_pts, 2.0)
    gain, shift = 1.0, 0.0
    for _ in range(4):
        y = _through(resp, _tukey(n, trial), speed_mps)
        m = int(np.argmax(y))
        peak, lo, hi = _measure_pulse(y, m)
        measured = hi - lo + 1
        gain, shift = max(peak, _MIN_GAIN), 0.5 * (lo + hi) - mid
        if measured <= 0:
            break
        trial = float(np.clip(trial * len_seen_pts / measured, 1.0, 0.8 * n / 4))
    return abs(amp_seen) / gain, trial, centre_seen - shift


def _size_step(resp: _ChainResponse, geo: _Geometry, speed_mps: float, amp_seen: float,
               centre_seen: float) -> tuple[float, float]:
    """(amplitude, centre) of a step, corrected for the chain: the step statistic of a unit step through it."""
    n = _TEMPLATE_POINTS
    mid = n // 2
    # a unit step, made periodic for the FFT by stepping back far away (beyond any statistic's reach)
    x = np.arange(n)
    template = ((x >= mid) & (x < mid + n // 4)).astype(float) - 0.0
    y = _through(resp, template, speed_mps)
    lo, hi = mid - n // 8, mid + n // 8
    stat = _stats(y, geo, lo, hi - lo)[-1]
    k = int(np.argmax(stat))
    return abs(amp_seen) / max(float(stat[k]), _MIN_GAIN), centre_seen - (lo + k - mid)


def _step_fit(z: np.ndarray, reach: int, lo: int, hi: int, geo: _Geometry) -> tuple[int | None, float | None]:
    """Whether a step fits the profile around a candidate better than a pulse does.

    Over +-3 m (``STEP_FIT_M``), or half the pulse's extent + 2 m when longer, around the candidate:
    least squares of a line plus either the pulse's extent ``[lo, hi]`` as a box, or a step at each
    point of that extent +-0.5 m. Returns (the best step's index, its height) when the step's residual
    is below ``STEP_RSS_RATIO`` times the box's, else ``(None, None)``.
    """
    w = min(max(int(round(STEP_FIT_M / geo.dx)), (hi - lo) // 2 + int(round(2.0 / geo.dx))), reach - 1)
    x = np.arange(reach - w, reach + w + 1)
    y = z[x]
    if not np.isfinite(y).all():
        return None, None
    xc = (x - reach) / w
    box = ((x >= lo) & (x <= hi)).astype(float)
    pad = int(round(0.5 / geo.dx))
    at = np.arange(max(lo - pad, x[0] + 2), min(hi + pad, x[-1] - 2) + 1)
    cols = np.vstack((box, (x[None, :] >= at[:, None]).astype(float)))  # the box, then each step
    # least squares of y on [1, x, col] for every col at once: both projected off the line [1, x]
    basis = np.linalg.qr(np.column_stack((np.ones_like(xc), xc)))[0]
    y_off = y - basis @ (basis.T @ y)
    c_off = cols - (cols @ basis) @ basis.T
    cc = np.einsum("ij,ij->i", c_off, c_off)
    cy = c_off @ y_off
    ok = cc > 1e-12
    heights = np.where(ok, cy / np.where(ok, cc, 1.0), 0.0)
    rss = y_off @ y_off - heights * cy
    if rss.size < 2 or not ok[0]:
        return None, None
    k = int(np.argmin(rss[1:])) + 1
    if rss[k] < STEP_RSS_RATIO * rss[0]:
        return int(at[k - 1]), float(heights[k])
    return None, None


class ReferenceDetector(EventDetector):
    """The detector with the reference candidate evaluation (one candidate, and its GPS position, at a time)."""

    def _decide(self, b0: int, b1: int, gps, final: bool) -> list[RoadEvent]:
        geo, B = self.geo, self.geo.block
        r, inv, s, g0 = self._scores(b0, b1, slice(0, geo.n_stats))
        bc = B // STAT_STEP
        h = geo.peak_half // STAT_STEP
        lo, hi = (b0 * B - g0) // STAT_STEP, (b1 * B - g0) // STAT_STEP
        cand = np.flatnonzero(s[lo:hi] >= THRESHOLD) + lo
        # (the edge statistic's events, estimator.events._edge_events, since 2026-12-25: pulses measured here)
        out: list[RoadEvent] = _placed(self._edge_events(b0, b1, s, g0, lo, hi), gps)
        if not cand.size:
            out.sort(key=lambda e: e.distance_m)
            return out
        padded = np.concatenate((np.zeros(h), s, np.zeros(h)))
        win = np.nan_to_num(np.lib.stride_tricks.sliding_window_view(padded, 2 * h + 1)[cand], nan=0.0)
        peaks = cand[(np.argmax(win, axis=1) == h)]
        for i in peaks.tolist():
            col = r[:, i] * inv[i // bc]
            col = np.where(np.isfinite(col), col, -1.0)
            ev = self._event(g0 + i * STAT_STEP, int(np.argmax(col)), int(np.argmax(col[:-1])), float(s[i]), gps)
            if ev is not None:
                out.append(ev)
        out.sort(key=lambda e: e.distance_m)
        return out

    def _pulse_event(self, gi: int, stat: int, pulse: int, score: float) -> RoadEvent | None:
        return self._event(gi, stat, pulse, score, None)

    def _event(self, gi: int, stat: int, pulse: int, score: float, gps) -> RoadEvent | None:
        """The event at grid index ``gi``: ``stat`` the best statistic, ``pulse`` the best pulse statistic."""
        geo = self.size_geo  # (the sizing's windows, estimator.events.SIZE_SIDE_MIN_M: since 2026-12-25)
        reach = 2 * self.geo.ctx
        z = self._raw(gi - reach, gi + reach + 1)
        r = float(_stats(z, geo, reach, 1)[stat, 0])  # the signed residual, again
        step_best = stat == len(geo.pulses)
        c, g, s = geo.pulses[pulse]
        a = -(c // 2)
        left = np.arange(reach + a - g - s, reach + a - g)
        right = np.arange(reach + a + c + g, reach + a + c + g + s)
        xs = np.concatenate((left, right))
        zs = z[xs]
        ok = np.isfinite(zs)
        if ok.sum() < 4 or not np.isfinite(z[reach - geo.peak_half:reach + geo.peak_half]).all():
            return None
        coef = np.polyfit(xs[ok], zs[ok], 1)
        dev = z - np.polyval(coef, np.arange(z.size))
        smooth = np.convolve(np.where(np.isfinite(dev), dev, 0.0), np.ones(3) / 3.0, mode="same")
        span = slice(reach + a - g, reach + a + c + g)  # the extreme inside the centre window and gaps
        seg = smooth[span]
        m = span.start + int(np.argmin(seg) if r < 0 else np.argmax(seg))
        peak, lo, hi = _measure_pulse(smooth, m)
        step_at, step_m = _step_fit(z, reach, lo, hi, geo)
        # (the edges' amendment, estimator.events._edge_kind: since 2026-12-25)
        bal = _edge_balance(z, lo, hi, _edge_points(self.spacing_m, self._speed(gi)), 1.0 if peak > 0 else -1.0)
        step_at, step_m, step_best, r = _edge_kind(z, geo, bal[0] if bal else None, bal[1] if bal else -1, step_at,
                                                   step_m, step_best, r)
        if step_at is not None and step_m is not None:  # a step explains the profile better than a pulse: a joint
            kind = "joint"
            seen = r if step_best else step_m
            amp, centre = _size_step(self._resp, geo, self._speed(gi), seen, gi - reach + float(step_at))
            length = self.spacing_m
        else:
            kind = "pothole" if peak < 0 else "bump"
            amp, length_pts, centre = _size_pulse(self._resp, self._speed(gi), peak, hi - lo + 1,
                                                  gi - reach + 0.5 * (lo + hi))
            length = length_pts * self.spacing_m
        tc = self._at(self.t, centre)
        lat = lon = hdg = None
        if gps is not None and gps.shape[1] and math.isfinite(tc):
            lat, lon = float(np.interp(tc, gps[0], gps[1])), float(np.interp(tc, gps[0], gps[2]))
            if np.all(np.isfinite(gps[3])):
                rad = np.deg2rad(gps[3])
                hdg = float(np.rad2deg(np.arctan2(np.interp(tc, gps[0], np.sin(rad)),
                                                  np.interp(tc, gps[0], np.cos(rad)))) % 360.0)
        return RoadEvent(kind, centre * self.spacing_m, tc, lat, lon, hdg, float(amp), float(length),
                         self._speed(gi), score)
