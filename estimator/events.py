"""Road events (potholes, bumps, joints) in a rebuilt profile, streaming: the detector and its result.

The detector works on the rebuilt road on the spatial grid (the profile the spectrum is taken of:
chain, 40 Hz anti-alias low-pass, resampling, the thesis' moving average). A feature is what stands
out from the *local* roughness (docs/events.md gives the reasoning and the numbers):

1. **Residuals against a local baseline**, per point ``i`` and scale: for pulse scales ``L`` of 0.4,
   0.8, 1.6 and 3.2 m, the mean over a centre window of length ``L`` minus the mean of two side
   windows (each ``max(L, 0.5 m)``, a gap ``L / 10`` away): a second difference at the feature's scale,
   which removes the long waves that carry most of a road's roughness (ISO 8608's ``w = 2``); a
   step statistic (right minus left mean over 1.5 m windows, less the slope the outer windows show);
   and an edge statistic (the mean of 0.1 m after the point minus the mean of 0.1 m before it), matched
   to a sharp edge where the road's slope is white.
2. **A robust local scale** per statistic: ``sqrt(pi / 2) x`` the median over +-5 blocks of 10 m
   (110 m) of each block's mean ``|residual|``. A feature inflates its own block's mean, but the median
   over eleven blocks not at all; a class D road's scale is some four times a class B's, so its
   threshold is. The statistics are evaluated every ``STAT_STEP`` grid points (0.1 m).
3. **Score** ``|residual| / max(scale, FLOOR_M / THRESHOLD)``: an event is a local maximum (+-2.5 m)
   of the best score over the statistics with score ``>= THRESHOLD``. The floor keeps sensor noise on a
   very smooth road from passing as millimetre features. The edge statistic only adds events: its peaks
   (score ``>= EDGE_THRESHOLD``) clear by ``EDGE_CLEAR_M`` of every point the others score ``>= THRESHOLD``;
   one with an opposite edge of comparable strength within ``EDGE_PAIR_M`` is measured as the pulse between
   the two, one without as a joint.
4. **Kind**: ``joint`` when a line plus a step fits the profile around the event with less than
   ``STEP_RSS_RATIO`` (0.65) of the residual of a line plus the pulse's box, or when the pulse has one
   sharp edge only (its weaker edge under ``EDGE_STEP_BALANCE`` of its stronger: the rebuild lets a step
   decay back, so a joint can look like a pulse); else the sign of the deviation: ``pothole`` below,
   ``bump`` above.
5. **Size**: the deviation from the straight line through the side windows; its extreme is the
   amplitude seen, its extent at a quarter of the extreme the length seen. Both are then corrected for
   what the chain passes at the car's speed: the detector's template (a flat-topped pulse with cosine
   edges, or a step) of a trial length through ``RoadChain.road_gain`` (and the moving average) is
   measured the same way, the trial length adjusted until its measured length is the one seen; the
   amplitude seen is divided by the template's measured amplitude, the centre moved by the template's
   shift (the chain's delay).

Streaming: every quantity is a function of the profile at fixed grid indices from the trip start
(blocks of ``BLOCK_M``), so the cut into chunks changes nothing but float rounding. Memory is
bounded: the grid points from the oldest block still undecided less the context, the residuals and
block medians still needed. An event is complete ``(K_BLOCKS + 2) x BLOCK_M + context`` (about
80 m) after its position. :meth:`EventDetector.state_arrays` and :meth:`EventDetector.from_state`
carry it in the trip state.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace

import numpy as np

from . import _c_windows

__all__ = ["EVENT_KINDS", "RoadEvent", "severity", "EventDetector", "detect_profile_events", "THRESHOLD",
           "FLOOR_M", "SEVERITY_LOW_BELOW_M", "SEVERITY_HIGH_ABOVE_M"]

EVENT_KINDS = ("pothole", "bump", "joint")
#: Severity bands of the contract: "low" below 25 mm, "medium" 25-50 mm, "high" above 50 mm. [m]
SEVERITY_LOW_BELOW_M = 0.025
SEVERITY_HIGH_ABOVE_M = 0.050

#: Detection threshold on the score (robust standard deviations of the local residual). [-]
THRESHOLD = 6.0
#: Smallest residual an event can have: below it the scale floor applies (sensor noise on smooth roads). [m]
FLOOR_M = 0.006
#: Pulse scales (centre window lengths). [m]
SCALES_M = (0.4, 0.8, 1.6, 3.2)
#: A pulse's side windows: each ``max(L, PULSE_SIDE_MIN_M)`` long, ``PULSE_GAP_FRACTION x L`` from the centre
#: window. An ISO road's slope is white (``w = 2``): what stands out of it is a feature's edges, so sides close
#: to the edges and not longer than needed see more of the feature against less roughness (docs/events.md,
#: "How far from the ideal"; sides max(L, 1 m) and a gap L / 4 found 61 % pooled, these 64 %). [m], [-]
PULSE_SIDE_MIN_M, PULSE_GAP_FRACTION = 0.5, 0.1
#: The sizing's side windows (the line an event's amplitude and extent are read from): longer and further out,
#: clear of a long feature's flanks (with the detection's a 2 m bump read 27 % low). [m], [-]
SIZE_SIDE_MIN_M, SIZE_GAP_FRACTION = 1.0, 0.25
#: Step statistic: gap each side of the step and window length. [m]
STEP_GAP_M, STEP_SIDE_M = 0.25, 1.5
#: Half-width of the pulse-or-step fit, and how much better (residual ratio) a step must fit to be a joint. [m], [-]
STEP_FIT_M, STEP_RSS_RATIO = 3.0, 0.65
#: Edges: a short difference (the mean of ``e`` after a point minus the mean of ``e`` before it), with
#: ``e = max(EDGE_MIN_M, speed x EDGE_TIME_S)`` (what the 40 Hz low-pass and the tyre leave of a sharp edge).
#: A pulse has two edges of opposite sign, a step one: the rebuilt profile does not hold a step (it decays
#: back over some metres), so a joint can read as a pulse whose far edge is soft. An edge balance (the weaker
#: edge over the stronger) below EDGE_STEP_BALANCE makes a candidate a joint whatever the step fit says
#: (docs/events.md: 0.35 and 0.5 tried on three sets of roads, 0.65 lost class C; a pulse made of balanced edges
#: against a step fit's joint changed nothing). [m], [s], [-]
EDGE_MIN_M, EDGE_TIME_S = 0.15, 0.02
EDGE_STEP_BALANCE = 0.5
#: The edge statistic: ``|mean(z[p : p + e]) - mean(z[p - e : p])|`` with ``e = EDGE_DETECT_M``, scored against
#: its own local scale as the others are. What stands out of a road whose slope is white is a feature's edges,
#: and this short difference is the statistic matched to a sharp one: on the benchmark's class C roads it reads
#: 0.72 of an ideal detector's ``d`` at joints, where the best of the others reads 0.48 (docs/events.md, "How
#: far from the ideal"). It only adds events: a peak of it (``>= EDGE_THRESHOLD``) within ``EDGE_CLEAR_M`` of
#: a point the other statistics score ``>= THRESHOLD`` is left to them. An edge with an opposite edge of at
#: least ``EDGE_STEP_BALANCE`` its strength within ``EDGE_PAIR_M`` is one edge of a pulse, measured at their
#: middle as the others' events are; else it is a joint. [m], [-], [m], [m]
EDGE_DETECT_M, EDGE_THRESHOLD, EDGE_CLEAR_M, EDGE_PAIR_M = 0.1, 6.0, 4.0, 4.0
#: A joint of the edge statistic is sized by an edge difference this long (over a unit step's through the chain):
#: longer than the detecting one, so that the tyre's envelope of the step leaves more of its height (0.87 of 20 mm
#: joints on class C profiles, 0.81 with 0.1 m), shorter than the step statistic's 1.5 m windows, which read
#: 15 mm joints there as 0.6-31 mm (docs/events.md). [m]
EDGE_SIZE_M = 0.2
#: The statistics are evaluated at every STAT_STEP-th grid point (0.1 m at 5 cm): the shortest window
#: is 0.4 m, so the peak loses little; an event's size and place are read at full resolution. [-]
STAT_STEP = 2
#: Blocks for the local scale, and how many each side enter a block's scale. [m], [-]
BLOCK_M = 10.0
K_BLOCKS = 5
#: A Gaussian's standard deviation over its mean absolute value, sqrt(pi / 2). [-]
MEAN_ABS_TO_SIGMA = math.sqrt(math.pi / 2.0)
#: Half-width of the local-maximum test. [m]
PEAK_HALF_M = 2.5
#: Level (of the extreme) at which a pulse's extent is read. [-]
EXTENT_LEVEL = 0.25
#: Points in the template used for the chain correction (at the grid spacing). [-]
_TEMPLATE_POINTS = 2048
#: Smallest share of the template's amplitude the chain may pass before the correction is capped. [-]
_MIN_GAIN = 0.2

_KIND_CODE = {k: i for i, k in enumerate(EVENT_KINDS)}
#: Run the statistics compiled (False: the numpy path, the reference).
_COMPILED = True


def severity(amplitude_m: float) -> str:
    """``"low"`` below 25 mm, ``"medium"`` from 25 to 50 mm, ``"high"`` above 50 mm (the contract's table)."""
    if amplitude_m < SEVERITY_LOW_BELOW_M:
        return "low"
    return "medium" if amplitude_m <= SEVERITY_HIGH_ABOVE_M else "high"


@dataclass(frozen=True)
class RoadEvent:
    """One road event detected in one pass (one corner of one trip)."""

    kind: str
    distance_m: float
    center_time_s: float
    lat: float | None
    lon: float | None
    heading_deg: float | None
    amplitude_m: float
    length_m: float
    speed_mps: float
    score: float

    def to_dict(self) -> dict:
        def f(x):
            return None if x is None or not math.isfinite(x) else float(x)
        return {"kind": self.kind, "distance_m": f(self.distance_m), "center_time_s": f(self.center_time_s),
                "lat": f(self.lat), "lon": f(self.lon), "heading_deg": f(self.heading_deg),
                "amplitude_m": f(self.amplitude_m), "length_m": f(self.length_m), "speed_mps": f(self.speed_mps),
                "score": f(self.score)}


# --------------------------------------------------------------------------- statistics


@dataclass(frozen=True)
class _Geometry:
    """The statistics' windows in grid points, from the spacing."""

    dx: float
    pulses: tuple[tuple[int, int, int], ...]  # (centre c, gap g, side s) per pulse scale
    step: tuple[int, int]  # (gap, side)
    ctx: int  # reach of the widest statistic each side
    block: int
    peak_half: int
    taps: tuple = ()
    flat: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # the kernel's geo

    @classmethod
    def of(cls, dx: float, side_min_m: float = PULSE_SIDE_MIN_M, gap_fraction: float = PULSE_GAP_FRACTION,
           min_ctx: int = 0) -> _Geometry:
        """The detection's windows (by default) or the sizing's (``SIZE_SIDE_MIN_M``, ``SIZE_GAP_FRACTION``);
        ``ctx`` at least ``min_ctx``."""
        def pts(m):
            return max(1, int(round(m / dx)))
        pulses = tuple((pts(L), pts(gap_fraction * L), pts(max(L, side_min_m))) for L in SCALES_M)
        step = (pts(STEP_GAP_M), pts(STEP_SIDE_M))
        reach = max(max(c // 2 + c % 2 + g + s for c, g, s in pulses), step[0] + 2 * step[1], min_ctx - 2)
        geo = cls(dx, pulses, step, reach + 2, pts(BLOCK_M), pts(PEAK_HALF_M))
        flat = np.array([x for p in pulses for x in p] + list(step), dtype=np.int64)
        return cls(dx, pulses, step, reach + 2, pts(BLOCK_M), pts(PEAK_HALF_M), tuple(_stat_taps(geo)), flat)

    @property
    def n_stats(self) -> int:
        return len(self.pulses) + 1


def _stat_taps(geo: _Geometry) -> list[dict[int, float]]:
    """Each statistic as weights on the profile's running sum ``cs`` at offsets from the point.

    A window mean over ``[p + a, p + a + n)`` is ``(cs[p + a + n] - cs[p + a]) / n``, so every statistic
    (a combination of window means) is a combination of a few shifted running sums: one multiply-add
    per offset over contiguous slices, no gathers.
    """
    def add(taps, a, n, w):
        taps[a + n] = taps.get(a + n, 0.0) + w / n
        taps[a] = taps.get(a, 0.0) - w / n

    out = []
    for c, g, s in geo.pulses:
        a = -(c // 2)
        taps: dict[int, float] = {}
        add(taps, a, c, 1.0)
        add(taps, a - g - s, s, -0.5)
        add(taps, a + c + g, s, -0.5)
        out.append(taps)
    g, s = geo.step
    k = (2 * g + s) / (2.0 * s)  # the slope's weight: slope * (2 g + s) with slope = (...) / (2 s)
    taps = {}
    add(taps, g, s, 1.0 + k)  # r1 (1 + k), l1 -(1 + k), r2 -k, l2 +k
    add(taps, -g - s, s, -(1.0 + k))
    add(taps, g + s, s, -k)
    add(taps, -g - 2 * s, s, k)
    out.append(taps)
    return out


def _stats(z: np.ndarray, geo: _Geometry, first: int, count: int, step: int = 1,
           absolute: bool = False, edge: int = 0) -> np.ndarray:
    """Residuals, shape (n_stats, count // step), at every ``step``-th local index from ``first`` on, below
    ``first + count``, of ``z``; with ``edge`` > 0 one row more, the edge statistic of ``edge`` points
    (:func:`_edges_at`'s formula on the same running sum).

    ``z`` must reach ``geo.ctx`` points past both ends (NaN where there is no profile); a statistic
    whose windows hold a NaN is NaN. Window sums from one running sum: ``sum(z[p + a : p + a + n]) =
    cs[p + a + n] - cs[p + a]``, one array per window length, read as contiguous slices; each statistic
    is then a few multiply-adds of those slices (the weights of :func:`_stat_taps`, grouped).
    ``absolute``: ``|r|``. A profile without NaN goes through the compiled kernel
    (``estimator._c_windows.event_stats``: the same operations in the same order, equal to the last bit).
    """
    finite = np.isfinite(z)
    all_finite = bool(finite.all())
    n_out = len(range(0, count, step))
    if all_finite and _COMPILED and absolute:
        z = np.ascontiguousarray(z, dtype=float)
        out = np.empty((geo.n_stats + (edge > 0), n_out))
        cs = np.empty(z.size + 1)  # the kernel leaves the running sum there: the edge row reads it
        _c_windows.event_stats(z, z.size, first, count, step, geo.flat, geo.flat.size, cs, out[:geo.n_stats])
        if edge > 0:
            _edge_row(cs, first, n_out, step, edge, out[-1])
            np.abs(out[-1], out=out[-1])
        return out
    cs = np.empty(z.size + 1)
    cs[0] = 0.0
    np.cumsum(z if all_finite else np.where(finite, z, 0.0), out=cs[1:])
    sums: dict[int, np.ndarray] = {}

    def wsum(a: int, n: int) -> np.ndarray:  # sum over [p + a, p + a + n) for p in first .. first + count
        m = sums.get(n)
        if m is None:
            m = sums[n] = cs[n:] - cs[:-n]  # m[q] = sum z[q : q + n]
        return m[first + a:first + a + count:step]

    out = np.empty((geo.n_stats + (edge > 0), n_out))
    tmp = np.empty(n_out)
    for j, (c, g, s) in enumerate(geo.pulses):
        a = -(c // 2)
        row = out[j]
        np.add(wsum(a - g - s, s), wsum(a + c + g, s), out=tmp)
        tmp *= -0.5 / s
        np.multiply(wsum(a, c), 1.0 / c, out=row)
        row += tmp
    g, s = geo.step
    k = (2 * g + s) / (2.0 * s)  # the slope's weight: slope * (2 g + s) with slope = (...) / (2 s)
    row = out[geo.n_stats - 1]
    np.subtract(wsum(g, s), wsum(-g - s, s), out=row)  # r1 - l1
    np.subtract(wsum(g + s, s), wsum(-g - 2 * s, s), out=tmp)  # r2 - l2
    row *= (1.0 + k) / s
    tmp *= k / s
    row -= tmp
    if not all_finite:
        cb = np.concatenate(([0], np.cumsum(~finite)))
        for j, taps in enumerate(geo.taps):
            lo, hi = min(taps), max(taps)
            out[j, cb[first + hi:first + hi + count:step] > cb[first + lo:first + lo + count:step]] = np.nan
    if edge > 0:
        _edge_row(cs, first, n_out, step, edge, out[-1])
        if not all_finite:
            out[-1, cb[first + edge:first + edge + count:step] > cb[first - edge:first - edge + count:step]] = np.nan
    if absolute:
        np.abs(out, out=out)
    return out


def _edge_row(cs: np.ndarray, first: int, n_out: int, step: int, e: int, row: np.ndarray) -> None:
    """The edge statistic (signed) into ``row`` from the running sum ``cs``, at ``first``, ``first + step``, ...:
    ``((cs[p + e] - cs[p]) - (cs[p] - cs[p - e])) / e`` (strided slices, no gathers)."""
    def at(off: int) -> np.ndarray:
        return cs[first + off:first + off + (n_out - 1) * step + 1:step]

    tmp = np.subtract(at(0), at(-e))
    np.subtract(at(e), at(0), out=row)
    row -= tmp
    row /= e


def _stat_at(z: np.ndarray, geo: _Geometry, p: int, j: int) -> float:
    """Statistic ``j`` (signed) at local index ``p`` of ``z``: ``_stats(z, geo, p, 1)[j, 0]`` to the last bit,
    for a candidate, without the arrays of every window length over all of ``z``.

    The same running sum and the same float operations in the same order (``(a + b) * (-0.5 / s)`` etc.)
    on the few sums the statistic reads; a profile holding a NaN (a trip's ends) falls back to :func:`_stats`.
    """
    if not np.isfinite(z).all():  # (a NaN anywhere spoils the running sum after it)
        return float(_stats(z, geo, p, 1)[j, 0])
    cs = np.empty(z.size + 1)
    cs[0] = 0.0
    np.cumsum(z, out=cs[1:])
    csl = cs.tolist()

    def wsum(a: int, n: int) -> float:
        return csl[p + a + n] - csl[p + a]

    if j < len(geo.pulses):
        c, g, s = geo.pulses[j]
        a = -(c // 2)
        tmp = (wsum(a - g - s, s) + wsum(a + c + g, s)) * (-0.5 / s)
        return wsum(a, c) * (1.0 / c) + tmp
    g, s = geo.step
    k = (2 * g + s) / (2.0 * s)
    row = (wsum(g, s) - wsum(-g - s, s)) * ((1.0 + k) / s)
    tmp = (wsum(g + s, s) - wsum(-g - 2 * s, s)) * (k / s)
    return row - tmp


def _edges_at(z: np.ndarray, first: int, count: int, e: int, step: int = 1) -> np.ndarray:
    """``mean(z[q : q + e]) - mean(z[q - e : q])`` at ``q = first, first + step, ...`` below ``first + count``
    (each within ``[e, z.size - e]``), by :func:`_edge_row` on the running sum; NaN where a window holds a NaN."""
    finite = np.isfinite(z)
    cs = np.empty(z.size + 1)
    cs[0] = 0.0
    np.cumsum(np.where(finite, z, 0.0), out=cs[1:])
    out = np.empty(len(range(0, count, step)))
    _edge_row(cs, first, out.size, step, e, out)
    if not finite.all():
        cb = np.concatenate(([0], np.cumsum(~finite)))
        out[cb[first + e:first + e + count:step] > cb[first - e:first - e + count:step]] = np.nan
    return out


def _nanmedian(a: np.ndarray) -> np.ndarray:
    """Median over the last axis, ignoring NaN (NaN where none is finite): a sort and a gather, as
    ``np.nanmedian`` gives it, several times faster for many short rows."""
    finite = np.isfinite(a)
    if finite.all():
        return np.median(a, axis=-1)
    srt = np.sort(a, axis=-1)  # NaN sort last
    count = finite.sum(axis=-1)
    lo = np.clip((count - 1) // 2, 0, None)[..., None]
    hi = np.clip(count // 2, 0, a.shape[-1] - 1)[..., None]
    med = 0.5 * (np.take_along_axis(srt, lo, -1) + np.take_along_axis(srt, hi, -1))[..., 0]
    return np.where(count > 0, med, np.nan)


def _block_medians(r: np.ndarray, block: int) -> np.ndarray:
    """Mean ``|r|`` per block, shape (blocks, n_stats); NaN for a block less than half valid.

    (A mean, not a median, inside a block: one pass. The robustness is in :func:`_scales`, the median
    over 11 blocks, which a feature's block or a few cannot move.)
    """
    n_stats, n = r.shape
    a = r.reshape(n_stats, n // block, block)  # already |r|
    finite = np.isfinite(a)
    if finite.all():
        mean = a.mean(axis=2)
    else:
        count = finite.sum(axis=2)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = np.where(finite, a, 0.0).sum(axis=2) / count
        mean[count < block // 2] = np.nan
    return mean.T


def _scales(med: np.ndarray) -> np.ndarray:
    """Local scale per block from the block medians (rows: blocks, +-K_BLOCKS around each). Shape like med,
    less 2 K_BLOCKS rows."""
    view = np.lib.stride_tricks.sliding_window_view(med, 2 * K_BLOCKS + 1, axis=0)
    return MEAN_ABS_TO_SIGMA * _nanmedian(view)


# --------------------------------------------------------------------------- sizing


def _tukey(n_pts: int, length_pts: float) -> np.ndarray:
    """The detector's pulse template: flat top, cosine edges an eighth of the length each, centred.

    Evaluated on its support only (``|k - n_pts // 2| < length_pts / 2``, zero beyond): the same
    values point by point as over the whole length, a tenth of the work for a short pulse.
    """
    mid = n_pts // 2
    half = min(int(length_pts / 2.0) + 2, mid)  # |k - mid| > half has u >= 1 (zero) whatever the rounding
    k = np.arange(mid - half, min(mid + half + 1, n_pts))
    u = np.abs(k - mid) / max(length_pts, 1e-9) * 2.0  # 1 at the pulse's edge
    edge = 0.25
    y = np.where(u <= 1.0 - edge, 1.0, 0.5 * (1.0 + np.cos(np.pi * (u - (1.0 - edge)) / edge)))
    out = np.zeros(n_pts)
    out[k] = np.where(u >= 1.0, 0.0, y)
    return out


def _measure_pulse(dev: np.ndarray, m: int) -> tuple[float, int, int]:
    """(extreme, first, last) of the pulse around index ``m`` of a deviation (its sign at ``m``)."""
    peak = dev[m]
    level = EXTENT_LEVEL * abs(peak)
    sgn = 1.0 if peak >= 0 else -1.0
    s = sgn * dev
    lo = m
    while lo > 0 and s[lo - 1] >= level:
        lo -= 1
    hi = m
    while hi < dev.size - 1 and s[hi + 1] >= level:
        hi += 1
    return float(peak), lo, hi


class _ChainResponse:
    """The chain's response (road -> rebuilt profile on the grid) to the detector's templates."""

    def __init__(self, chain, force_measured: bool, spacing_m: float, taps: int):
        self.chain, self.force_measured, self.dx, self.taps = chain, force_measured, spacing_m, taps
        self.n_cyc = np.fft.rfftfreq(_TEMPLATE_POINTS, spacing_m)
        x = np.pi * self.n_cyc * spacing_m
        with np.errstate(invalid="ignore", divide="ignore"):
            ma = np.where(x == 0.0, 1.0, np.sin(taps * x) / (taps * np.sin(x)))
        # the causal moving average delays by (taps - 1) / 2 points
        self.ma = ma * np.exp(-1j * 2.0 * x * (taps - 1) / 2.0) if taps > 1 else np.ones_like(x, dtype=complex)
        self._road_gain_table: tuple[np.ndarray, np.ndarray] | None = None
        self._gain: dict[float, np.ndarray] = {}
        # what a template measures through the chain, per speed bin (and trial length): a function of
        # them alone, so computed once (the iterations of one event and events alike repeat them)
        self._pulse: dict[tuple[float, float], tuple[float, int, int]] = {}
        self._step: dict[float, tuple[float, int]] = {}
        self._edge: dict[tuple[float, int], tuple[float, int]] = {}
        self._step_y: dict[float, np.ndarray] = {}  # the unit step through the chain per speed bin
        self._spectra: dict[float, np.ndarray] = {}  # rfft of the pulse template per trial length
        self._correction: dict[tuple[float, float], tuple[float, float, float]] = {}

    def clear_memos(self) -> None:
        """Forget what was measured through the chain per speed bin and length (the road-gain table stays)."""
        for memo in (self._gain, self._pulse, self._step, self._edge, self._step_y, self._spectra, self._correction):
            memo.clear()

    def gain(self, speed_mps: float) -> np.ndarray:
        v = round(float(speed_mps), 1)  # 0.1 m/s steps: the response changes little within one
        g = self._gain.get(v)
        if g is None:
            if self.chain is not None:
                f_tab, h_tab = self._table()
                f = self.n_cyc * v
                h = np.zeros(f.size, dtype=complex)
                inside = f < f_tab[-1]
                h[inside] = np.interp(f[inside], f_tab, h_tab.real) + 1j * np.interp(f[inside], f_tab, h_tab.imag)
            else:  # a measured profile: no chain
                h = np.ones(self.n_cyc.size, dtype=complex)
            g = h * self.ma
            if len(self._gain) > 256:
                self._gain.clear()
            self._gain[v] = g
        return g

    def _table(self) -> tuple[np.ndarray, np.ndarray]:
        """The chain's complex road gain on a dense log grid up to Nyquist: one ``road_gain`` per response
        (per chain, :func:`_response_for`) instead of one per event speed."""
        if self._road_gain_table is None:
            f_tab = np.geomspace(0.01, 0.5 * self.chain.sample_rate_hz, 4000)
            self._road_gain_table = (f_tab, self.chain.road_gain(f_tab, force_measured=self.force_measured))
        return self._road_gain_table

    def through(self, template: np.ndarray, speed_mps: float) -> np.ndarray:
        return np.fft.irfft(np.fft.rfft(template) * self.gain(speed_mps), n=template.size)

    def pulse(self, trial_pts: float, speed_mps: float) -> tuple[float, int, int]:
        """(extreme, first, last) of the pulse template of length ``trial_pts`` through the chain (memo)."""
        key = (round(float(speed_mps), 1), float(trial_pts))  # gain() reads the same 0.1 m/s bin
        hit = self._pulse.get(key)
        if hit is None:
            if len(self._pulse) > 4096:
                self._pulse.clear()
            spec = self._spectra.get(float(trial_pts))
            if spec is None:  # the template's spectrum does not depend on the speed
                if len(self._spectra) > 1024:
                    self._spectra.clear()
                spec = self._spectra[float(trial_pts)] = np.fft.rfft(_tukey(_TEMPLATE_POINTS, trial_pts))
            y = np.fft.irfft(spec * self.gain(speed_mps), n=_TEMPLATE_POINTS)
            hit = self._pulse[key] = _measure_pulse(y, int(np.argmax(y)))
        return hit

    def pulse_correction(self, len_seen_pts: float, speed_mps: float) -> tuple[float, float, float]:
        """:func:`_pulse_correction` (memo): a function of the speed bin and the length seen (whole points)
        alone, so the iterations run once per pair and events alike reuse them."""
        key = (round(float(speed_mps), 1), float(len_seen_pts))
        hit = self._correction.get(key)
        if hit is None:
            if len(self._correction) > 4096:
                self._correction.clear()
            hit = self._correction[key] = _pulse_correction(self, len_seen_pts, speed_mps)
        return hit

    def step(self, geo: _Geometry, speed_mps: float) -> tuple[float, int]:
        """(step statistic's extreme, its offset from the step) of a unit step through the chain (memo per bin;
        ``geo`` is the detector's, the same for every call)."""
        key = round(float(speed_mps), 1)
        hit = self._step.get(key)
        if hit is None:
            n = _TEMPLATE_POINTS
            mid = n // 2
            y = self._unit_step(speed_mps)
            lo, hi = mid - n // 8, mid + n // 8
            stat = _stats(y, geo, lo, hi - lo)[-1]
            k = int(np.argmax(stat))
            hit = self._step[key] = (float(stat[k]), lo + k - mid)
        return hit

    def _unit_step(self, speed_mps: float) -> np.ndarray:
        """A unit step at the template's middle through the chain (memo per speed bin, read only): what
        :meth:`step` and :meth:`edge` measure. Made periodic for the FFT by stepping back far away (beyond
        any statistic's reach)."""
        key = round(float(speed_mps), 1)
        y = self._step_y.get(key)
        if y is None:
            n = _TEMPLATE_POINTS
            x = np.arange(n)
            y = self.through(((x >= n // 2) & (x < n // 2 + n // 4)).astype(float), speed_mps)
            y.setflags(write=False)
            if len(self._step_y) > 256:
                self._step_y.clear()
            self._step_y[key] = y
        return y

    def edge(self, e: int, speed_mps: float) -> tuple[float, int]:
        """(the edge statistic's extreme, its offset from the step) of a unit step through the chain, edges of
        ``e`` points (memo per speed bin)."""
        key = (round(float(speed_mps), 1), int(e))
        hit = self._edge.get(key)
        if hit is None:
            n = _TEMPLATE_POINTS
            d = _edges_at(self._unit_step(speed_mps), n // 2 - n // 8, n // 4, e)
            k = int(np.argmax(d))
            if len(self._edge) > 1024:
                self._edge.clear()
            hit = self._edge[key] = (float(d[k]), k - n // 8)
        return hit


def _response_for(chain, force_measured: bool, spacing_m: float, taps: int) -> _ChainResponse:
    """The :class:`_ChainResponse` for this grid and filter: ``chain``'s own (``RoadChain.event_responses``),
    shared by every detector of the chain (its trips, its threads), since what it memoises is a function of
    the chain, the grid and the speed bin alone; a new one for a measured profile (``chain`` None)."""
    if chain is None:
        return _ChainResponse(None, force_measured, spacing_m, taps)
    key = (bool(force_measured), float(spacing_m), int(taps))
    resp = chain.event_responses.get(key)
    if resp is None:
        resp = chain.event_responses.setdefault(key, _ChainResponse(chain, force_measured, spacing_m, taps))
    return resp


def _size_pulse(resp: _ChainResponse, speed_mps: float, amp_seen: float, len_seen_pts: float,
                centre_seen: float) -> tuple[float, float, float]:
    """(amplitude, length_pts, centre) corrected for the chain at ``speed_mps``."""
    gain, trial, shift = resp.pulse_correction(len_seen_pts, speed_mps)
    return abs(amp_seen) / gain, trial, centre_seen - shift


def _pulse_correction(resp: _ChainResponse, len_seen_pts: float, speed_mps: float) -> tuple[float, float, float]:
    """(gain, trial length, shift) of the pulse template whose length through the chain is ``len_seen_pts``:
    the trial length adjusted (four steps at most) until its measured length is the one seen."""
    mid = _TEMPLATE_POINTS // 2
    trial = max(len_seen_pts, 2.0)
    gain, shift = 1.0, 0.0
    for _ in range(4):
        peak, lo, hi = resp.pulse(trial, speed_mps)
        measured = hi - lo + 1
        gain, shift = max(peak, _MIN_GAIN), 0.5 * (lo + hi) - mid
        if measured <= 0:
            break
        trial = min(max(trial * len_seen_pts / measured, 1.0), 0.8 * _TEMPLATE_POINTS / 4)  # np.clip's result
    return gain, trial, shift


def _size_step(resp: _ChainResponse, geo: _Geometry, speed_mps: float, amp_seen: float,
               centre_seen: float) -> tuple[float, float]:
    """(amplitude, centre) of a step, corrected for the chain: the step statistic of a unit step through it."""
    stat_k, offset = resp.step(geo, speed_mps)
    return abs(amp_seen) / max(stat_k, _MIN_GAIN), centre_seen - offset


def _line_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(slope, intercept) of the least-squares line through ``(x, y)``: ``np.polyfit(x, y, 1)`` in closed form
    (centred sums; the same line to rounding, without an SVD per candidate)."""
    xm, ym = float(x.mean()), float(y.mean())
    xd = x - xm
    slope = float(xd @ (y - ym)) / float(xd @ xd)
    return slope, ym - slope * xm


@functools.lru_cache(maxsize=64)
def _line_basis(w: int) -> np.ndarray:
    """Orthonormal basis (QR) of a line ``[1, x]`` over ``x = -w .. w`` (scaled by ``w``): the same for every
    candidate with that half-width, so computed once (read only)."""
    xc = np.arange(-w, w + 1) / w
    basis = np.linalg.qr(np.column_stack((np.ones_like(xc), xc)))[0]
    basis.setflags(write=False)
    return basis


def _step_fit(z: np.ndarray, reach: int, lo: int, hi: int, geo: _Geometry) -> tuple[int | None, float | None]:
    """Whether a step fits the profile around a candidate better than a pulse does.

    Over +-3 m (``STEP_FIT_M``), or half the pulse's extent + 2 m when longer, around the candidate:
    least squares of a line plus either the pulse's extent ``[lo, hi]`` as a box, or a step at each
    point of that extent +-0.5 m. Returns (the best step's index, its height) when the step's residual
    is below ``STEP_RSS_RATIO`` times the box's, else ``(None, None)``.
    """
    fit_w, fit_extra, pad = _fit_widths(geo)
    w = min(max(fit_w, (hi - lo) // 2 + fit_extra), reach - 1)
    x = np.arange(reach - w, reach + w + 1)
    y = z[x]
    if not np.isfinite(y).all():
        return None, None
    box = ((x >= lo) & (x <= hi)).astype(float)
    at = np.arange(max(lo - pad, x[0] + 2), min(hi + pad, x[-1] - 2) + 1)
    cols = np.vstack((box, (x[None, :] >= at[:, None]).astype(float)))  # the box, then each step
    # least squares of y on [1, x, col] for every col at once: both projected off the line [1, x]
    basis = _line_basis(w)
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


def _fit_widths(geo: _Geometry) -> tuple[int, int, int]:
    """:func:`_step_fit`'s widths in grid points: the half-width at least, what is added to half the pulse's
    extent, the margin of the step positions beyond the extent."""
    return int(round(STEP_FIT_M / geo.dx)), int(round(2.0 / geo.dx)), int(round(0.5 / geo.dx))


def _edge_balance(z: np.ndarray, lo: int, hi: int, e: int, sign: float) -> tuple[float, int] | None:
    """(the weaker edge over the stronger, the stronger's index) of the pulse ``[lo, hi]`` on ``z`` (``sign`` +1 a
    bump, -1 a pothole): each edge the largest short difference (the mean of ``e`` points after minus the mean
    of ``e`` before) of the pulse's sign within ``e`` of its end, rising at ``lo`` and falling at ``hi``. None
    when the pulse is shorter than two edges or the profile there is not held."""
    if hi - lo < 2 * e or lo - 2 * e < 0 or hi + 2 * e + 1 > z.size:
        return None
    if not np.isfinite(z[lo - 2 * e:hi + 2 * e + 1]).all():
        return None
    rise = (sign * _edges_at(z, lo - e, 2 * e + 1, e)).tolist()  # at lo - e .. lo + e
    fall = (-sign * _edges_at(z, hi - e, 2 * e + 1, e)).tolist()  # at hi - e .. hi + e
    a, b = max(rise), max(fall)
    if max(a, b) <= 0.0:
        return None
    strong = lo - e + (rise.index(a) if a >= b else hi - lo + fall.index(b))
    return max(min(a, b), 0.0) / max(a, b), strong


def _edge_kind(z: np.ndarray, geo: _Geometry, balance: float | None, strong: int, step_at: int | None,
               step_m: float | None, step_best: bool, r: float) -> tuple[int | None, float | None, bool, float]:
    """The step fit's verdict (``step_at``, ``step_m``, ``step_best``, ``r``) as the pulse's edges amend it
    (``balance`` and ``strong``, :func:`_edge_balance` on ``z``): a pulse with one edge (a balance below
    ``EDGE_STEP_BALANCE``) is a joint at that edge, sized by the step statistic there; else the verdict as it
    was."""
    if step_at is not None or balance is None or balance >= EDGE_STEP_BALANCE:
        return step_at, step_m, step_best, r
    r_step = _step_stat_at(z, geo, strong)
    if not math.isfinite(r_step):
        return step_at, step_m, step_best, r
    return strong, r_step, True, r_step


def _step_stat_at(z: np.ndarray, geo: _Geometry, p: int) -> float:
    """The step statistic (signed) at index ``p`` of ``z`` from its four window sums (``_stats``' formula; NaN
    when a window leaves ``z`` or holds a NaN)."""
    g, s = geo.step
    if p - g - 2 * s < 0 or p + g + 2 * s > z.size:
        return math.nan
    k = (2 * g + s) / (2.0 * s)
    near = float(z[p + g:p + g + s].sum()) - float(z[p - g - s:p - g].sum())
    far = float(z[p + g + s:p + g + 2 * s].sum()) - float(z[p - g - 2 * s:p - g - s].sum())
    return near * ((1.0 + k) / s) - far * (k / s)


def _edge_points(spacing_m: float, speed_mps: float) -> int:
    return max(1, int(round(max(EDGE_MIN_M, speed_mps * EDGE_TIME_S) / spacing_m)))


_Shape = tuple[float, float, int, int, int | None, float | None, float | None, int]


def _shape_numpy(z: np.ndarray, reach: int, geo: _Geometry, stat: int, pulse: int, edge: int) -> _Shape | None:
    """A candidate's measurement on ``z`` (the profile at ``reach`` either side, NaN where not held): (the
    signed statistic ``stat``, the pulse's extreme, first and last index in the deviation from the line
    through the side windows of statistic ``pulse``, the step's index and height or None, the pulse's edge
    balance or None and its stronger edge's index or -1, edges of ``edge`` points), or None when too little
    profile is held. The numpy path; :func:`_shape` runs it compiled."""
    r = _stat_at(z, geo, reach, stat)  # the signed residual, again
    c, g, s = geo.pulses[pulse]
    a = -(c // 2)
    left = np.arange(reach + a - g - s, reach + a - g)
    right = np.arange(reach + a + c + g, reach + a + c + g + s)
    xs = np.concatenate((left, right))
    zs = z[xs]
    ok = np.isfinite(zs)
    if ok.sum() < 4 or not np.isfinite(z[reach - geo.peak_half:reach + geo.peak_half]).all():
        return None
    slope, intercept = _line_fit(xs[ok], zs[ok])
    dev = z - (slope * np.arange(z.size) + intercept)
    smooth = np.convolve(np.where(np.isfinite(dev), dev, 0.0), np.ones(3) / 3.0, mode="same")
    span = slice(reach + a - g, reach + a + c + g)  # the extreme inside the centre window and gaps
    seg = smooth[span]
    m = span.start + int(np.argmin(seg) if r < 0 else np.argmax(seg))
    peak, lo, hi = _measure_pulse(smooth, m)
    step_at, step_m = _step_fit(z, reach, lo, hi, geo)
    bal = _edge_balance(z, lo, hi, edge, 1.0 if peak > 0 else -1.0)
    return r, peak, lo, hi, step_at, step_m, (bal[0] if bal else None), (bal[1] if bal else -1)


def _shape(z: np.ndarray, origin: int, reach: int, geo: _Geometry, stat: int, pulse: int,
           edge: int) -> _Shape | None:
    """:func:`_shape_numpy` of ``z[origin : origin + 2 reach + 1]`` (NaN outside ``z``), compiled
    (``estimator._c_windows.event_shape``): the same quantities to rounding, the step fit in closed form
    (docs/events.md). One call per candidate instead of some sixty numpy calls."""
    out = np.empty(10)
    fit_w, fit_extra, pad = _fit_widths(geo)
    _c_windows.event_shape(z, z.size, origin, reach, geo.flat, geo.flat.size, stat, pulse, geo.peak_half, fit_w,
                           fit_extra, pad, STEP_RSS_RATIO, EXTENT_LEVEL, edge, out)
    held, r, peak, lo, hi, step, step_at, step_m, balance, strong = out.tolist()
    if not held:
        return None
    return (r, peak, int(lo), int(hi), (int(step_at) if step else None), (step_m if step else None),
            (None if math.isnan(balance) else balance), int(strong))


def _local_peaks(s: np.ndarray, lo: int, hi: int, threshold: float, h: int) -> np.ndarray:
    """The indices in ``[lo, hi)`` where ``s >= threshold`` and ``s`` is the maximum of ``s[i - h : i + h + 1]``
    (ties: the first wins; NaN never)."""
    return _peaks_of(s, np.flatnonzero(s[lo:hi] >= threshold) + lo, h)


def _peaks_of(s: np.ndarray, cand: np.ndarray, h: int) -> np.ndarray:
    """The indices of ``cand`` where ``s`` is the maximum of ``s[i - h : i + h + 1]`` (ties: the first wins)."""
    if not cand.size:
        return cand
    padded = np.concatenate((np.zeros(h), s, np.zeros(h)))
    win = np.nan_to_num(np.lib.stride_tricks.sliding_window_view(padded, 2 * h + 1)[cand], nan=0.0)
    out: np.ndarray = cand[np.argmax(win, axis=1) == h]
    return out


# --------------------------------------------------------------------------- the detector


class EventDetector:
    """Streaming detector over the spatial grid of one trip (see the module's docstring).

    ``chain``: the chain whose response corrects the sizes (None: a measured profile, no correction).
    Feed the grid points in order (:meth:`feed`: profile, time, speed); GPS fixes ``(4, n)`` rows
    ``t_s, lat, lon, heading_deg`` come with each call, for the events it completes.
    """

    def __init__(self, spacing_m: float, *, chain=None, force_measured: bool = False, moving_average_taps: int = 3):
        # the sizing reads the line through its own, wider side windows: the context is the wider of the two
        self.size_geo = _Geometry.of(spacing_m, SIZE_SIDE_MIN_M, SIZE_GAP_FRACTION)
        self.geo = _Geometry.of(spacing_m, min_ctx=self.size_geo.ctx)
        self.spacing_m = float(spacing_m)
        self._resp = _response_for(chain, force_measured, spacing_m, moving_average_taps)
        self.edge_pts = max(1, int(round(EDGE_DETECT_M / spacing_m)))
        self.start = 0  # global grid index of the raw buffer's first point
        self.z = np.empty(0)
        self.t = np.empty(0)
        self.v = np.empty(0)
        self.next_stat_block = 0  # residuals and medians are known for blocks below
        # rows: the pulse and step statistics (geo.n_stats), then the edge statistic
        self.r = np.empty((self.n_rows, 0))  # |residuals| from block r_block0
        self.r_block0 = 0
        self.med = np.empty((0, self.n_rows))  # block medians from block r_block0 - med_lead
        self.med_block0 = 0
        self.next_decide = 0  # blocks below are decided
        self.pending: list[RoadEvent] = []

    @property
    def end(self) -> int:
        return self.start + self.z.size

    @property
    def n_rows(self) -> int:
        """Rows of the residuals: the statistics of ``geo``, then the edge statistic."""
        return self.geo.n_stats + 1

    def window_spec(self) -> list[int]:
        """The statistics' windows in grid points (``geo.flat``, then the edge's): a trip state's residuals
        are this detector's only when its spec is this."""
        return self.geo.flat.tolist() + [self.edge_pts]

    def start_at(self, grid_index: int) -> None:
        """Begin at ``grid_index`` (a trip continued from a state that had no detector): nothing before it."""
        b = -(-grid_index // self.geo.block)
        self.start = grid_index
        self.next_stat_block = self.r_block0 = self.med_block0 = self.next_decide = b

    def oldest_time_s(self) -> float | None:
        """The time of the oldest grid point an undecided event may lie at (GPS older is not needed)."""
        return float(self.t[0]) if self.t.size else None

    def feed(self, z: np.ndarray, t: np.ndarray, v: np.ndarray, gps: np.ndarray | None = None) -> list[RoadEvent]:
        """Append grid points; returns the events completed (also kept in :attr:`pending` until taken)."""
        self.z = np.concatenate((self.z, z))
        self.t = np.concatenate((self.t, t))
        self.v = np.concatenate((self.v, v))
        return self._advance(gps, final=False)

    def finish(self, gps: np.ndarray | None = None) -> list[RoadEvent]:
        """Decide every block left (the profile ends: no context beyond it)."""
        return self._advance(gps, final=True)

    def take(self) -> list[RoadEvent]:
        out, self.pending = self.pending, []
        return out

    # -- internals -----------------------------------------------------------
    def _raw(self, lo: int, hi: int) -> np.ndarray:
        """Profile at global indices [lo, hi), NaN where not held (before the trip, beyond its end); a read-only
        view of the buffer when it holds all of it (no copy)."""
        if lo >= self.start and hi <= self.end:
            view = self.z[lo - self.start:hi - self.start]
            view.flags.writeable = False
            return view
        out = np.full(hi - lo, np.nan)
        a, b = max(lo, self.start), min(hi, self.end)
        if b > a:
            out[a - lo:b - lo] = self.z[a - self.start:b - self.start]
        return out

    def _advance(self, gps, final: bool) -> list[RoadEvent]:
        geo, B = self.geo, self.geo.block
        # 1. residuals and block medians of the blocks whose context is in
        if final:
            last_block = -(-self.end // B)  # the block holding the last point, padded with NaN
        else:
            last_block = (self.end - geo.ctx) // B
        if last_block > self.next_stat_block:
            lo, hi = self.next_stat_block * B, last_block * B
            # only |r| is kept: the sign is read again at a candidate
            r = _stats(self._raw(lo - geo.ctx, hi + geo.ctx), geo, geo.ctx, hi - lo, STAT_STEP, absolute=True,
                       edge=self.edge_pts)
            self.r = np.hstack((self.r, r))
            self.med = np.vstack((self.med, _block_medians(r, B // STAT_STEP)))
            self.next_stat_block = last_block
        # 2. decide the blocks whose neighbours' scales are known
        # (a block's local-maximum test reads the next block's scores, whose scale needs K_BLOCKS beyond it)
        decide_to = self.next_stat_block if final else self.next_stat_block - K_BLOCKS - 2
        events: list[RoadEvent] = []
        if decide_to > self.next_decide:
            events = self._decide(self.next_decide, decide_to, gps, final)
            self.next_decide = decide_to
        # 3. forget what no later decision needs
        keep_block = self.next_decide - 1
        drop_r = (keep_block - self.r_block0) * (B // STAT_STEP)
        if drop_r > 0:
            self.r = np.ascontiguousarray(self.r[:, drop_r:])  # (the few blocks kept: _scores reads it in place)
            self.r_block0 = keep_block
        drop_m = (self.next_decide - 1 - K_BLOCKS) - self.med_block0
        if drop_m > 0:
            self.med = self.med[drop_m:]
            self.med_block0 += drop_m
        keep_raw = self.next_decide * B - geo.peak_half - 2 * geo.ctx
        drop = keep_raw - self.start
        if drop > 0:
            self.z, self.t, self.v = self.z[drop:], self.t[drop:], self.v[drop:]
            self.start = keep_raw
        self.pending.extend(events)
        return events

    def _scores(self, b0: int, b1: int, rows: slice) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """The best score of the residuals' ``rows`` over blocks [b0 - 1, b1 + 1) (clipped to the residuals
        known), at every ``STAT_STEP``-th point: returns (|residuals| (rows, points), 1 / scale (blocks, rows),
        best score (points), global index of the first point). Compiled (``_c_windows.event_best``) or numpy,
        equal."""
        B = self.geo.block
        r_all = self.r[rows]  # (a slice of rows of a C-contiguous array: C-contiguous, no copy)
        ns = r_all.shape[0]
        lo_b, hi_b = max(b0 - 1, self.r_block0), min(b1 + 1, self.next_stat_block)
        bc = B // STAT_STEP
        c0, c1 = (lo_b - self.r_block0) * bc, (hi_b - self.r_block0) * bc
        floor = FLOOR_M / THRESHOLD
        if _COMPILED:  # (the rows are C-contiguous: the kernel reads their columns in place)
            med = np.ascontiguousarray(self.med[:, rows])
            inv = np.empty((hi_b - lo_b, ns))
            best = np.empty(c1 - c0)
            _c_windows.event_best(r_all, ns, r_all.shape[1], c0, c1 - c0, bc, med, med.shape[0],
                                  lo_b - self.med_block0, K_BLOCKS, MEAN_ABS_TO_SIGMA, floor, inv, best)
            return r_all[:, c0:c1], inv, best, lo_b * B
        r = r_all[:, c0:c1]
        # scales: pad the block means with NaN rows so every block has +-K neighbours
        pad = np.full((K_BLOCKS, ns), np.nan)
        med = np.vstack((pad, self.med[:, rows], pad))  # row j + K_BLOCKS: block med_block0 + j
        sc = _scales(med[lo_b - self.med_block0:hi_b - self.med_block0 + 2 * K_BLOCKS])  # blocks lo_b .. hi_b
        inv = 1.0 / np.where(np.isfinite(sc), np.maximum(sc, floor), floor)  # (blocks, n_stats)
        score = (r.reshape(ns, hi_b - lo_b, bc) * inv.T[:, :, None]).reshape(ns, -1)
        best = np.fmax.reduce(score, axis=0)  # NaN only where every statistic is NaN (never >= THRESHOLD)
        return r, inv, best, lo_b * B

    def _decide(self, b0: int, b1: int, gps, final: bool) -> list[RoadEvent]:
        geo, B = self.geo, self.geo.block
        r, inv, s, g0 = self._scores(b0, b1, slice(0, geo.n_stats))
        bc = B // STAT_STEP
        lo, hi = (b0 * B - g0) // STAT_STEP, (b1 * B - g0) // STAT_STEP
        out: list[RoadEvent] = []
        peaks = _local_peaks(s, lo, hi, THRESHOLD, geo.peak_half // STAT_STEP)
        if peaks.size:
            cols = r[:, peaks] * inv[peaks // bc].T
            cols = np.where(np.isfinite(cols), cols, -1.0)
            stats, pulses = np.argmax(cols, axis=0).tolist(), np.argmax(cols[:-1], axis=0).tolist()
            for i, stat, pulse in zip(peaks.tolist(), stats, pulses, strict=True):
                ev = self._event(g0 + i * STAT_STEP, stat, pulse, float(s[i]))
                if ev is not None:
                    out.append(ev)
        out += self._edge_events(b0, b1, s, g0, lo, hi)
        out = _placed(out, gps)
        out.sort(key=lambda e: e.distance_m)
        return out

    def _event(self, gi: int, stat: int, pulse: int, score: float) -> RoadEvent | None:
        """The event at grid index ``gi``: ``stat`` the best statistic, ``pulse`` the best pulse statistic; its
        GPS position is left to ``_placed``."""
        geo = self.size_geo
        reach = 2 * self.geo.ctx
        speed = self._speed(gi)
        edge = _edge_points(self.spacing_m, speed)
        shape = _shape(self.z, gi - reach - self.start, reach, geo, stat, pulse, edge) if _COMPILED else \
            _shape_numpy(self._raw(gi - reach, gi + reach + 1), reach, geo, stat, pulse, edge)
        if shape is None:
            return None
        r, peak, lo, hi, step_at, step_m, balance, strong = shape
        step_best = stat == len(geo.pulses)
        if step_at is None and balance is not None and balance < EDGE_STEP_BALANCE:
            step_at, step_m, step_best, r = _edge_kind(self._raw(gi - reach, gi + reach + 1), geo, balance, strong,
                                                       step_at, step_m, step_best, r)
        if step_at is not None and step_m is not None:  # a step explains the profile better than a pulse: a joint
            kind = "joint"
            seen = r if step_best else step_m
            amp, centre = _size_step(self._resp, geo, speed, seen, gi - reach + float(step_at))
            length = self.spacing_m
        else:
            kind = "pothole" if peak < 0 else "bump"
            amp, length_pts, centre = _size_pulse(self._resp, speed, peak, hi - lo + 1,
                                                  gi - reach + 0.5 * (lo + hi))
            length = length_pts * self.spacing_m
        tc = self._at(self.t, centre)
        return RoadEvent(kind, centre * self.spacing_m, tc, None, None, None, float(amp), float(length), speed, score)

    def _edge_events(self, b0: int, b1: int, s: np.ndarray, g0: int, lo: int, hi: int) -> list[RoadEvent]:
        """The events of the edge statistic's peaks in ``[lo, hi)`` (of :meth:`_scores`' points from ``g0``) that
        lie clear of every point the other statistics score ``>= THRESHOLD`` (``s``, their best). All of blocks
        [b0 - 1, b1 + 1) is scored and the clearance is shorter than a block: the answer is the grid's, not the
        chunks'. Unplaced (no GPS position)."""
        geo = self.geo
        _r, _inv, se, g0e = self._scores(b0, b1, slice(geo.n_stats, geo.n_stats + 1))
        assert g0e == g0
        edges = np.flatnonzero(se[lo:hi] >= EDGE_THRESHOLD) + lo
        strong = np.flatnonzero(s >= THRESHOLD)
        if edges.size and strong.size:  # (clear first: most of the edges' points are those of the others' events)
            clear = int(round(EDGE_CLEAR_M / self.spacing_m)) // STAT_STEP
            k = np.clip(np.searchsorted(strong, edges), 1, strong.size) - 1
            near = np.minimum(np.abs(strong[k] - edges), np.abs(strong[np.minimum(k + 1, strong.size - 1)] - edges))
            edges = edges[near > clear]
        edges = _peaks_of(se, edges, geo.peak_half // STAT_STEP)
        out = []
        for i in edges.tolist():
            ev = self._edge_event(g0 + i * STAT_STEP, float(se[i]))
            if ev is not None:
                out.append(ev)
        return out

    def _pulse_event(self, gi: int, stat: int, pulse: int, score: float) -> RoadEvent | None:
        """:meth:`_event`, for the pulse an edge's peak makes (a subclass may measure it its own way)."""
        return self._event(gi, stat, pulse, score)

    def _edge_event(self, gi: int, score: float) -> RoadEvent | None:
        """The event of the edge statistic's peak at grid index ``gi``: with an opposite edge of at least
        ``EDGE_STEP_BALANCE`` its strength within ``EDGE_PAIR_M``, the pulse between them, measured at its
        middle as :meth:`_event` measures (None when the opposite edge is the stronger: its own peak makes the
        pulse); else a joint at the edge, sized by the edge through the chain (:meth:`_ChainResponse.edge`)."""
        e = self.edge_pts
        es = max(1, int(round(EDGE_SIZE_M / self.spacing_m)))
        span = int(round(EDGE_PAIR_M / self.spacing_m))
        reach = span + 2 * max(e, es)  # (what the pairing and the sizing read)
        z = self._raw(gi - reach, gi + reach + 1)
        c0 = reach
        idx = np.arange(max(e, c0 - span), min(z.size - e, c0 + span) + 1)
        edge = _edges_at(z, int(idx[0]), idx.size, e)
        e0 = float(edge[c0 - idx[0]])
        if not math.isfinite(e0) or e0 == 0.0:
            return None
        opposite = np.where(np.isfinite(edge) & (np.abs(idx - c0) > 2 * e), -math.copysign(1.0, e0) * edge, -np.inf)
        j = int(np.argmax(opposite))
        if opposite[j] >= EDGE_STEP_BALANCE * abs(e0):
            if opposite[j] > abs(e0) or (opposite[j] == abs(e0) and idx[j] < c0):
                return None
            a, b = sorted((c0, int(idx[j])))
            length_m = (b - a) * self.spacing_m
            pulse = int(np.argmin([abs(math.log(L / length_m)) for L in SCALES_M]))
            return self._pulse_event(gi - reach + (a + b) // 2, pulse, pulse, score)
        # sized by an edge difference, as the chain passes a unit step to it: the step statistic's windows (1.5 m)
        # hold more of a rough road's roughness than the edge that stood out of it
        near = np.arange(max(es, c0 - e), min(z.size - es, c0 + e) + 1)
        seen = math.copysign(1.0, e0) * _edges_at(z, int(near[0]), near.size, es)
        if not np.isfinite(seen).any():
            return None
        k = int(np.nanargmax(seen))
        speed = self._speed(gi)
        gain, offset = self._resp.edge(es, speed)
        amp, centre = float(seen[k]) / max(gain, _MIN_GAIN), float(gi + int(near[k]) - c0 - offset)
        tc = self._at(self.t, centre)
        return RoadEvent("joint", centre * self.spacing_m, tc, None, None, None, float(amp), self.spacing_m, speed,
                         score)

    def _speed(self, gi: int) -> float:
        v = self._at(self.v, float(gi))
        return v if math.isfinite(v) else float(np.nanmedian(self.v)) if self.v.size else 0.0

    def _at(self, arr: np.ndarray, gi: float) -> float:
        """``arr`` (held from ``start``) at grid index ``gi``: ``np.interp(gi - start, np.arange(arr.size), arr)``
        to the last bit, in plain floats on the two points around it (numpy's own steps: clamped ends, a point
        on a node its value, ``slope * (x - x_j) + y_j``, the other side when that is NaN)."""
        x = gi - self.start
        n = arr.size
        if n == 0:
            return float("nan")
        if n == 1:  # (np.interp gives the one value whatever x)
            return float(arr[0])
        if x != x:
            return float("nan")
        if x <= 0.0:
            return float(arr[0])
        if x >= n - 1:
            return float(arr[n - 1])
        j = int(x)  # x > 0: the node at or below it
        y0, y1 = float(arr[j]), float(arr[j + 1])
        if x == j:
            return y0
        slope = (y1 - y0) / 1.0
        out = slope * (x - j) + y0
        if out != out:
            out = slope * (x - (j + 1)) + y1
            if out != out and y0 == y1:
                out = y0
        return out

    # -- state ---------------------------------------------------------------
    def state_arrays(self) -> tuple[dict, dict[str, np.ndarray]]:
        """``(header fields, arrays)`` of the detector for the trip state."""
        head = {"windows": self.window_spec(), "start": int(self.start),
                "next_stat_block": int(self.next_stat_block), "r_block0": int(self.r_block0),
                "med_block0": int(self.med_block0), "next_decide": int(self.next_decide)}
        ev = self.pending
        arrays = {"events.z_m": np.array(self.z, dtype=float), "events.t_s": np.array(self.t, dtype=float),
                  "events.v_mps": np.array(self.v, dtype=float), "events.residual_m": np.array(self.r, dtype=float),
                  "events.block_median_m": np.array(self.med, dtype=float),
                  "events.pending_kind": np.array([_KIND_CODE[e.kind] for e in ev], dtype=np.int64),
                  "events.pending": np.array([[e.distance_m, e.center_time_s, _nan(e.lat), _nan(e.lon),
                                               _nan(e.heading_deg), e.amplitude_m, e.length_m, e.speed_mps, e.score]
                                              for e in ev], dtype=float).reshape(len(ev), 9)}
        return head, arrays

    def load_state(self, head: dict, arrays: dict) -> None:
        """Continue from :meth:`state_arrays` (validated by the caller's record reader)."""
        for k in ("start", "next_stat_block", "r_block0", "med_block0", "next_decide"):
            setattr(self, k, int(head[k]))
        self.z, self.t, self.v = (np.array(arrays[f"events.{k}"], dtype=float) for k in ("z_m", "t_s", "v_mps"))
        self.r = np.array(arrays["events.residual_m"], dtype=float).reshape(self.n_rows, -1)
        if self.r.shape[1] != (self.next_stat_block - self.r_block0) * (self.geo.block // STAT_STEP):
            raise ValueError("events.residual_m does not cover the blocks its counters say")
        self.med = np.array(arrays["events.block_median_m"], dtype=float).reshape(-1, self.n_rows)
        kinds, rows = arrays["events.pending_kind"], np.asarray(arrays["events.pending"], dtype=float).reshape(-1, 9)
        self.pending = [RoadEvent(EVENT_KINDS[int(k)], row[0], row[1], _none(row[2]), _none(row[3]), _none(row[4]),
                                  row[5], row[6], row[7], row[8]) for k, row in zip(kinds, rows.tolist(), strict=True)]


def _placed(events: list[RoadEvent], gps) -> list[RoadEvent]:
    """``events`` with the GPS position and heading at their centre time, interpolated in ``gps`` (rows time s,
    lat, lon, heading deg); the heading by its sine and cosine, so that 359 and 1 average to 0. One
    interpolation per quantity for all the events of a call."""
    if gps is None or not gps.shape[1] or not events:
        return events
    tc = np.array([e.center_time_s for e in events])
    placed = np.isfinite(tc)
    if not placed.any():
        return events
    lat, lon = np.interp(tc, gps[0], gps[1]).tolist(), np.interp(tc, gps[0], gps[2]).tolist()
    hdg: list[float | None] = [None] * len(events)
    if np.all(np.isfinite(gps[3])):
        rad = np.deg2rad(gps[3])
        hdg = (np.rad2deg(np.arctan2(np.interp(tc, gps[0], np.sin(rad)), np.interp(tc, gps[0], np.cos(rad))))
               % 360.0).tolist()
    return [replace(e, lat=lat[k], lon=lon[k], heading_deg=hdg[k]) if placed[k] else e
            for k, e in enumerate(events)]


def _nan(x: float | None) -> float:
    return float("nan") if x is None else float(x)


def _none(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def detect_profile_events(distance_m: np.ndarray, elevation_m: np.ndarray, *, spacing_m: float = 0.05,
                          speed_mps: float = 1.0) -> list[RoadEvent]:
    """Events of a measured profile (no chain: nothing to correct), resampled to ``spacing_m``.

    The same detector; ``center_time_s`` is ``distance / speed_mps`` (a profile has no time) and
    ``speed_mps`` that nominal speed.
    """
    x = np.asarray(distance_m, dtype=float)
    z = np.asarray(elevation_m, dtype=float)
    grid = np.arange(0.0, x[-1] - x[0] + 1e-9, spacing_m)
    zg = np.interp(grid + x[0], x, z)
    det = EventDetector(spacing_m, chain=None, moving_average_taps=1)
    det.feed(zg, grid / speed_mps, np.full(grid.size, float(speed_mps)))
    det.finish()
    events = det.take()
    return [e if x[0] == 0 else RoadEvent(e.kind, e.distance_m + float(x[0]), e.center_time_s, e.lat, e.lon,
                                          e.heading_deg, e.amplitude_m, e.length_m, e.speed_mps, e.score)
            for e in events]
