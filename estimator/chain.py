"""The linear chain from suspension sensors to the rebuilt road, run fast.

Everything between the sensors and the road estimate is linear once the
damper force is known: the observer (``estimator.observer``), the road rebuild
from the unsprung-mass equation (method.md section 1, the thesis' eq. 2.8
with the corrected sign)::

    z_r_hat = z_us_hat + (m_us zddot_us_hat - k_s d_hat - F) / k_t

and the filtered derivative that gives ``zddot_us_hat`` from the estimated
``zdot_us``. So the chain is one multi-input, single-output LTI system with
inputs ``[d, zddot_s, v, F]``. It is designed in continuous time, discretised
at the batch's sample rate (Tustin), and each input's path is turned into
second-order sections from its poles and zeros (no ``ss2tf``: method.md
warns that polynomial forms lose accuracy; ``zpk2sos``) and run as
``scipy.signal.sosfilt`` runs them, carrying the filter state from chunk to chunk: compiled (C,
estimator/_c/filters.c) with the same direct-form II transposed arithmetic in the same order, so
the output equals sosfilt's to the last bit (``_sosfilt``; sosfilt itself is the reference path
with ``_COMPILED = False``). See "compiled sections" below.

The deflection velocity ``v`` is the deflection through a band-limited
differentiator (Butterworth low-pass times ``s``), also run as sections.

Because the chain is known exactly, so is its frequency response from the
true road to the estimate; ``estimator.windows`` divides the spectrum by it
(method.md section 3).

Building a chain from a design (:func:`chain_from_design`) needs no
python-control (which imports matplotlib): the interconnection as block
matrices, Tustin as ``scipy.signal.cont2discrete`` runs it, the minimal
realisation and zeros of each path by the SLICOT routines python-control
called for them (TB01PD, AB08ND, through slycot), the sections as
``scipy.signal.zpk2sos`` pairs them. python-control is imported only when a
design has to be synthesised (:func:`chain_for` on a cache miss,
:func:`build_chain`).

No scipy.signal either: its package import alone is a large share of every
``roadahead process`` run (a fresh process per drive; :mod:`estimator.dsp`). The few functions
the chain uses (``tf2ss``, ``cont2discrete``, ``zpk2sos``, ``butter``,
``sosfreqz``) are :mod:`estimator.dsp`'s numpy equivalents, equal to scipy's
bit for bit; scipy.linalg and slycot are imported only to discretise
(:func:`chain_from_design`), and a discretisation kept as plain data
(:func:`chain_sections`) rebuilds the same chain with numpy alone
(:func:`chain_from_sections`; ``roadahead process`` keeps them in its cache,
``estimator.design_cache``). Running a chain (:meth:`RoadChain.run`) and its
responses are numpy and the compiled sections.

References
----------
.. [1] Madhusudhana, "Road profile estimation and classification", Chalmers
   (MSc thesis, Chalmers University of Technology), eq. 2.8.
.. [2] scipy.signal.zpk2sos, sosfilt (estimator.dsp, ``_sosfilt``).
.. [3] Varga, "Minimal realization procedures based on balancing and related
   techniques", 1991 (the orthogonal staircase of SLICOT TB01PD, which
   ``control.minreal`` calls).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import numpy as np

from . import _c_filters, dsp
from .limits import SAMPLE_RATE_RANGE_HZ
from .observer import (
    ObserverDesign,
    ObserverWeights,
    design_observer,
    quarter_car_matrices,
)
from .vehicle import QuarterCar

__all__ = ["ChainState", "RoadChain", "build_chain", "chain_for", "chain_from_design", "chain_from_sections",
           "chain_sections", "clear_chain_cache", "SECTIONS_FORMAT_VERSION"]

TWO_PI = 2.0 * np.pi
#: Cut-off of the low-pass on the unsprung acceleration and of the deflection
#: differentiator: above the 30 Hz road band, below Nyquist [Hz].
_DERIVATIVE_CUTOFF_HZ = 60.0
#: At low sample rates the cut-off is capped at this fraction of the sample rate.
_DERIVATIVE_CUTOFF_MAX_FRACTION_OF_FS = 0.3
#: Anti-alias low-pass on the rebuilt road before it is resampled in space: a 4th-order
#: Butterworth at 40 Hz, above the 30 Hz road band. Without it the chain's high-frequency
#: noise (it differentiates the deflection) folds into the ISO band on the 5 cm grid and
#: makes a smooth road read rougher than it is, although that noise's in-band share is small.
OUTPUT_LOWPASS_HZ = 40.0
OUTPUT_LOWPASS_ORDER = 4


def _derivative_cutoff_hz(fs: float) -> float:
    return min(_DERIVATIVE_CUTOFF_HZ, _DERIVATIVE_CUTOFF_MAX_FRACTION_OF_FS * fs)


#: A state-space system as plain matrices ``(A, B, C, D)``.
Abcd = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
#: Rank tolerance of the minimal realisation (SLICOT TB01PD, as ``control.minreal(tol=1e-9)`` ran it).
_MINREAL_TOL = 1e-9


def _filtered_derivative(cutoff_hz: float) -> Abcd:
    """``s wc^2 / (s^2 + sqrt(2) wc s + wc^2)``: a derivative with a 2nd-order Butterworth roll-off."""
    wc = TWO_PI * cutoff_hz
    a, b, c, d = dsp.tf2ss([wc**2, 0.0], [1.0, np.sqrt(2.0) * wc, wc**2])
    return a, b, c, d


def _continuous_chain(car: QuarterCar, design: ObserverDesign, cutoff_hz: float) -> Abcd:
    """Inputs ``[d, a_s, v, F]`` -> ``z_r_hat``, continuous time (states: observer, then differentiator)."""
    b0 = design.b0_n_s_per_m
    ks, kt, mus = car.spring_stiffness_n_per_m, car.tire_stiffness_n_per_m, car.unsprung_mass_kg
    # observer inputs [d, a_s, v, u_F] with u_F = F - b0 v
    to_obs = np.eye(4)
    to_obs[3, 2] = -b0
    ao, bo, co, do = design.a, design.b @ to_obs, design.c, design.d @ to_obs  # x_hat = [z_s, zdot_s, z_us, zdot_us]
    rebuild = np.array([[-ks / kt, 0.0, 1.0 + ks / kt, 0.0]])
    af, bf, cf, df = _filtered_derivative(cutoff_hz)  # zddot_us from zdot_us (row 3 of x_hat)
    gain = mus / kt
    n, nf = ao.shape[0], af.shape[0]
    a = np.block([[ao, np.zeros((n, nf))], [bf @ co[3:4], af]])
    b = np.vstack([bo, bf @ do[3:4]])
    c = np.hstack([rebuild @ co + gain * (df @ co[3:4]), gain * cf])
    d = rebuild @ do + gain * (df @ do[3:4]) + np.array([[0.0, 0.0, 0.0, -1.0 / kt]])
    return a, b, c, d


def _tustin(sys_c: Abcd, fs: float) -> Abcd:
    """Bilinear (Tustin) discretisation at ``fs`` [Hz] (what ``control.c2d(..., 'tustin')`` runs)."""
    return dsp.tustin(sys_c, 1.0 / fs)


def _minimal_siso(sys_d: Abcd, tol: float = _MINREAL_TOL) -> Abcd:
    """Minimal realisation of a SISO system: SLICOT TB01PD (orthogonal staircase, [3]) through slycot.

    What ``control.minreal`` calls, without importing python-control. Why not numpy alone: the chain's
    paths have near-cancellations (the known-input superposition cancels to about 1e-7, a weak accelerometer
    direction sits at 1e-10 to 1e-7 of its neighbours); a Krylov staircase written in numpy keeps other
    states than TB01PD on some car/observer/rate cases, so the sections would change.
    """
    from slycot import tb01pd

    a, b, c, d = sys_d
    n = a.shape[0]
    bb = np.zeros((n, 1))
    bb[:, :1] = b
    cc = np.zeros((1, n))
    cc[:1, :] = c
    ar, br, cr, nr = tb01pd(n, 1, 1, a, bb, cc, tol=tol)
    return ar[:nr, :nr], br[:nr, :1], cr[:1, :nr], d


def _siso_zeros(a: np.ndarray, b: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Finite transmission zeros: SLICOT AB08ND's reduced pencil, then its generalised eigenvalues
    (what ``control.zeros`` runs)."""
    from scipy import linalg
    from slycot import ab08nd

    out = ab08nd(a.shape[0], b.shape[1], c.shape[0], a, b, c, d)
    nu = out[0]
    if nu == 0:
        return np.array([], dtype=complex)
    z = linalg.eigvals(out[8][0:nu, 0:nu], out[9][0:nu, 0:nu]).astype(complex)
    return z[np.isfinite(z)]


def _siso_to_sos(sys_d: Abcd, fs: float) -> np.ndarray:
    """Second-order sections of a discrete SISO state-space system, via its poles and zeros."""
    if sys_d[0].size:
        sys_d = _minimal_siso(sys_d)
    a, b, c, d = (np.asarray(x, dtype=float) for x in sys_d)
    if a.size == 0:
        return np.array([[float(d[0, 0]), 0.0, 0.0, 1.0, 0.0, 0.0]])
    poles = np.linalg.eigvals(a)
    zeros = _siso_zeros(a, b, c, d)
    # gain: match the state-space response at a reference frequency (10 Hz, or fs/10)
    f_ref = min(10.0, fs / 10.0)
    zref = np.exp(1j * TWO_PI * f_ref / fs)
    h_ss = (c @ np.linalg.solve(zref * np.eye(a.shape[0]) - a, b) + d)[0, 0]
    h_zpk = np.prod(zref - zeros) / np.prod(zref - poles)
    k = h_ss / h_zpk
    if abs(k.imag) > 1e-6 * abs(k):
        raise ArithmeticError("pole-zero gain is not real; the realisation is ill-conditioned")
    return dsp.zpk2sos(zeros, poles, k.real)


def _frequency_response(sys_c: Abcd, omega_rad_s: np.ndarray) -> np.ndarray:
    """``C (j w I - A)^-1 B + D`` of a continuous system, shape (outputs, inputs, len(w)).

    One stacked solve over the frequencies: numpy runs LAPACK's gesv on each matrix of the stack as it
    does for one, so the numbers are those of a loop of solves (tests/estimator/test_observer.py), without a Python
    loop over the frequencies of a processor's tables (a fresh ``roadahead process`` pays it; benchmarks/README.md).
    """
    a, b, c, d = sys_c
    w = np.asarray(omega_rad_s, dtype=float).reshape(-1)
    m = 1j * w[:, None, None] * np.eye(a.shape[0]) - a
    x = np.linalg.solve(m, np.broadcast_to(b, (w.size,) + b.shape))
    return np.moveaxis(c @ x + d, 0, -1)


# --------------------------------------------------------------------------- compiled sections
#
# Why: scipy's ``sosfilt`` keeps each section's two delays in memory and walks a
# runtime-length section loop per sample. The C kernels (estimator/_c/filters.c,
# ``RA_DF2T``) run up to 8 sections with the delays in locals, one loop per section
# count, the same direct-form II transposed arithmetic as scipy's ``_sosfilt`` in the
# same order, so the output is equal to the last bit (tests/estimator/test_c_filters.py):
# ``y = b0 x + z0; z0 = b1 x - a1 y + z1; z1 = b2 x - a2 y`` (a0 = 1), and with
# ``b0 == 1`` (every section but the first, from zpk2sos) ``b0 x`` is ``x`` exactly and
# skipped (``unit``). ``_pair8`` runs two paths in the two lanes of a vector, each lane
# doing the scalar operations.
def _cascade8(x, sos, zi, out, accumulate, unit):
    """``out = sosfilt(sos, x, zi)`` (or ``out += ...``) for at most 8 sections; ``zi`` updated in place.

    ``x``, ``out``: float64 of one length (may be the same array); ``sos`` (n, 6) and ``zi`` (n, 2),
    float64, C-contiguous. ``unit``: sections 1.. have ``b0 == 1`` (one multiply fewer per section).
    """
    _c_filters.cascade8(x, sos, zi, out, x.shape[0], sos.shape[0], accumulate, unit)


def _pair8(xa, sa, za, ua, xb, sb, zb, ub, out, accumulate, so, zo, uo, lowpass):
    """Two paths of at most 8 sections in one loop: ``out = ya + yb`` or ``(out + ya) + yb``,
    then, with ``lowpass``, through ``so`` (at most 2 sections). The per-path arithmetic of
    ``_cascade8``; ``za``, ``zb`` and (with ``lowpass``) ``zo`` updated in place."""
    _c_filters.pair8(xa, sa, za, ua, xb, sb, zb, ub, out, accumulate, so, zo, uo, lowpass,
                     xa.shape[0], sa.shape[0], sb.shape[0], so.shape[0])


#: Run the sections compiled (set False for scipy's sosfilt, the reference path).
_COMPILED = True


def _sosfilt(sos: np.ndarray, x: np.ndarray, zi: np.ndarray, out: np.ndarray | None = None,
             accumulate: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``scipy.signal.sosfilt(sos, x, zi=zi)``, compiled: returns ``(y, zf)``; with ``out``, y goes there
    (``accumulate``: added to it). ``zf`` is ``zi`` itself when it is a C-contiguous float array."""
    x = np.ascontiguousarray(x, dtype=float)
    zi = np.ascontiguousarray(zi, dtype=float)
    if not _COMPILED:
        from scipy import signal  # the reference path only

        y, zf = signal.sosfilt(sos, x, zi=zi)
        if out is None:
            return y, zf
        if accumulate:
            out += y
        else:
            out[...] = y
        zi[...] = zf
        return out, zi
    if out is None:
        out = np.empty(x.shape)
        accumulate = False
    ns = sos.shape[0]
    sos = np.ascontiguousarray(sos, dtype=float)
    if ns <= 8:
        _cascade8(x, sos, zi, out, accumulate, bool(np.all(sos[1:, 0] == 1.0)))
        return out, zi
    tmp = np.empty(x.shape)  # longer cascades: blocks of 8 sections, one after the other
    src = x
    for s0 in range(0, ns, 8):
        last = s0 + 8 >= ns
        block = np.ascontiguousarray(sos[s0:s0 + 8])
        _cascade8(src, block, zi[s0:s0 + 8], out if last else tmp, accumulate and last,
                  bool(np.all(block[1:, 0] == 1.0)))
        src = tmp
    return out, zi


@dataclass
class ChainState:
    """Filter state carried from one chunk to the next (one per corner and trip)."""

    velocity_zi: np.ndarray
    input_zi: list[np.ndarray]
    output_zi: np.ndarray
    samples_seen: int = 0


@dataclass(frozen=True, eq=False)
class RoadChain:
    """The discrete chain for one quarter car at one sample rate.

    Use :func:`chain_for` (cached) rather than building one directly.
    """

    car: QuarterCar
    sample_rate_hz: float
    design: ObserverDesign
    continuous_abcd: Abcd = field(repr=False)
    input_sos: tuple[np.ndarray, ...] = field(repr=False)
    velocity_sos: np.ndarray = field(repr=False)
    velocity_continuous_abcd: Abcd = field(repr=False)
    output_sos: np.ndarray = field(repr=False)
    build_seconds: float = 0.0
    #: The road-event detector's memo of this chain's response to its templates (``estimator.events``), by
    #: (force_measured, grid spacing, moving-average taps): every trip of the chain shares it.
    event_responses: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def continuous(self):
        """The continuous chain (inputs ``[d, a_s, v, F]``) as a ``control.StateSpace`` (imports python-control)."""
        import control

        return control.ss(*self.continuous_abcd)

    @property
    def velocity_continuous(self):
        """The band-limited differentiator as a ``control.StateSpace`` (imports python-control)."""
        import control

        return control.ss(*self.velocity_continuous_abcd)

    # -- running -----------------------------------------------------------
    def initial_state(self, deflection_m: float = 0.0) -> ChainState:
        """Zero state (at rest, deflection offset ``deflection_m`` assumed zero-mean)."""
        del deflection_m
        return ChainState(
            velocity_zi=np.zeros((self.velocity_sos.shape[0], 2)),
            input_zi=[np.zeros((s.shape[0], 2)) for s in self.input_sos],
            output_zi=np.zeros((self.output_sos.shape[0], 2)),
        )

    def deflection_velocity(self, deflection_m: np.ndarray, state: ChainState) -> np.ndarray:
        """Deflection velocity from the deflection [m/s]; updates ``state``."""
        v, state.velocity_zi = _sosfilt(self.velocity_sos, deflection_m, state.velocity_zi)
        return v

    def damper_force(self, velocity_mps: np.ndarray, current_a: np.ndarray) -> np.ndarray:
        """Resisting force from the model's damper map at the derived velocity [N]."""
        return self.car.damper.force_n(velocity_mps, current_a)

    def road(self, deflection_m, sprung_accel_mps2, velocity_mps, force_n, state: ChainState) -> np.ndarray:
        """Rebuilt road elevation under the tyre, per sample [m]; updates ``state``."""
        # The four paths summed in this order, ((d + a_s) + v) + F, then the output low-pass, as
        # the sosfilt path below does; compiled, two paths per loop (``_pair8``, the low-pass in the second loop) or
        # one path per loop accumulating in place: equal to the last bit either way.
        xs = [np.ascontiguousarray(x, dtype=float) for x in (deflection_m, sprung_accel_mps2, velocity_mps, force_n)]
        if _COMPILED and max(s.shape[0] for s in self.input_sos) <= 8 and self.output_sos.shape[0] <= 2:
            zs = [np.ascontiguousarray(z, dtype=float) for z in state.input_zi]
            zo = np.ascontiguousarray(state.output_zi, dtype=float)
            sos = [np.ascontiguousarray(s, dtype=float) for s in self.input_sos]
            so = np.ascontiguousarray(self.output_sos, dtype=float)
            unit = [bool(np.all(s[1:, 0] == 1.0)) for s in sos + [so]]
            out = np.empty(xs[0].shape)
            _pair8(xs[0], sos[0], zs[0], unit[0], xs[1], sos[1], zs[1], unit[1], out, False, so, zo, unit[4], False)
            _pair8(xs[2], sos[2], zs[2], unit[2], xs[3], sos[3], zs[3], unit[3], out, True, so, zo, unit[4], True)
            state.input_zi, state.output_zi = zs, zo
        else:
            acc, state.input_zi[0] = _sosfilt(self.input_sos[0], xs[0], state.input_zi[0])
            for j in range(1, len(xs)):
                acc, state.input_zi[j] = _sosfilt(self.input_sos[j], xs[j], state.input_zi[j], out=acc,
                                                  accumulate=True)
            out, state.output_zi = _sosfilt(self.output_sos, acc, state.output_zi, out=acc)
        state.samples_seen += len(deflection_m)
        return out

    def run(self, *, deflection_m, sprung_accel_mps2, damper_current_a=None, damper_force_n=None,
            state: ChainState | None = None):
        """Whole chain on one chunk. Returns ``(road_m, velocity_mps, force_n, state)``."""
        state = state or self.initial_state()
        d = np.asarray(deflection_m, dtype=float)
        a = np.asarray(sprung_accel_mps2, dtype=float)
        v = self.deflection_velocity(d, state)
        if damper_force_n is not None:
            f = np.asarray(damper_force_n, dtype=float)
        elif damper_current_a is not None:
            f = self.damper_force(v, np.asarray(damper_current_a, dtype=float))
        else:
            raise ValueError("either damper_current_a or damper_force_n is needed")
        return self.road(d, a, v, f, state), v, f, state

    # -- frequency responses ----------------------------------------------
    def _chain_response(self, f_hz: np.ndarray) -> np.ndarray:
        """Discrete chain's response per input, shape (4, len(f)) (inputs d, a_s, v, F), output low-pass included."""
        z = np.exp(1j * TWO_PI * np.asarray(f_hz, dtype=float) / self.sample_rate_hz)
        out = np.empty((4, z.size), dtype=complex)
        w = TWO_PI * np.asarray(f_hz) / self.sample_rate_hz
        h_out = dsp.sosfreqz(self.output_sos, w)
        for j, sos in enumerate(self.input_sos):
            h = dsp.sosfreqz(sos, w)
            out[j] = h * h_out
        del z
        return out

    def velocity_response(self, f_hz: np.ndarray) -> np.ndarray:
        return dsp.sosfreqz(self.velocity_sos, TWO_PI * np.asarray(f_hz) / self.sample_rate_hz)

    def road_gain(self, f_hz, *, force_measured: bool = False, car: QuarterCar | None = None) -> np.ndarray:
        """Complex response from the true road to the rebuilt road at temporal frequency ``f_hz``.

        The true car is linearised with the nominal damping ``b0`` (the known-
        input structure makes the answer nearly independent of the actual
        damping). With ``force_measured`` the force input is the true force;
        otherwise it is the map at the derived velocity (``b0 v_derived``).
        ``car`` may name a different true car (model-error studies).
        """
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        true_car = car or self.car
        b0 = self.design.b0_n_s_per_m
        a, b, c, d = quarter_car_matrices(true_car, b0)
        # plant outputs [d, a_s, v, ...] for road input (index 1), continuous time
        g = _frequency_response((a, b[:, 1:2], c[0:3], d[0:3, 1:2]), TWO_PI * np.maximum(f, 1e-6))[:, 0, :]
        g_d, g_a, g_v = g
        dv = self.velocity_response(f)
        v_meas = dv * g_d
        force = b0 * (g_v if force_measured else v_meas)
        t = self._chain_response(f)
        return t[0] * g_d + t[1] * g_a + t[2] * v_meas + t[3] * force

    def noise_components(self, f_hz) -> dict[str, np.ndarray]:
        """Power gains from white sensor noise to the rebuilt road, by path, at ``f_hz``.

        Deflection noise reaches the road directly, through the derived
        velocity, and through the damper force computed from that velocity
        at the map's local slope ``s = dF/dv``; its power gain is
        ``|h0 + s h1|^2 = a + b s + c s^2`` with ``h0 = T_d + T_v D``,
        ``h1 = T_F D`` (``D`` the differentiator). Returns ``a``, ``b``, ``c``,
        the accelerometer's ``|T_a|^2`` and a measured force's ``|T_F|^2``.
        """
        f = np.atleast_1d(np.asarray(f_hz, dtype=float))
        t = self._chain_response(f)
        dv = self.velocity_response(f)
        h0 = t[0] + t[2] * dv
        h1 = t[3] * dv
        return {"a": np.abs(h0) ** 2, "b": 2.0 * np.real(np.conj(h0) * h1), "c": np.abs(h1) ** 2,
                "accel": np.abs(t[1]) ** 2, "force": np.abs(t[3]) ** 2}

    def noise_gain_sq(self, f_hz, *, noise_deflection_m: float, noise_accel_mps2: float,
                      slope_mean_n_s_per_m: float | None = None, slope_sq_mean: float | None = None,
                      noise_force_n: float = 0.0) -> np.ndarray:
        """One-sided PSD of the road estimate caused by white sensor noise [m^2/Hz].

        ``noise_*`` are noise standard deviations per sample; their one-sided
        density is ``sigma^2 * 2 / fs``. The damper map's slope moments
        ``E[s]``, ``E[s^2]`` default to the nominal ``b0`` (pass 0 when the
        force is measured, with its noise as ``noise_force_n``).
        """
        c = self.noise_components(f_hz)
        b0 = self.design.b0_n_s_per_m
        m1 = b0 if slope_mean_n_s_per_m is None else slope_mean_n_s_per_m
        m2 = b0 * b0 if slope_sq_mean is None else slope_sq_mean
        d_gain = c["a"] + c["b"] * m1 + c["c"] * m2
        return (d_gain * noise_deflection_m**2 + c["accel"] * noise_accel_mps2**2
                + c["force"] * noise_force_n**2) * 2.0 / self.sample_rate_hz


def _check_rate(sample_rate_hz) -> float:
    fs = float(sample_rate_hz)
    lo_hz, hi_hz = SAMPLE_RATE_RANGE_HZ
    if not np.isfinite(fs) or not lo_hz <= fs <= hi_hz:
        raise ValueError(f"sample_rate_hz must be {lo_hz:g}-{hi_hz:g}, {sample_rate_hz!r} was given")
    return fs


def chain_from_design(car: QuarterCar, sample_rate_hz: float, design: ObserverDesign) -> RoadChain:
    """Discretise the chain of a given (stored) observer design at ``sample_rate_hz``; numpy, scipy.linalg, slycot.

    Parameters
    ----------
    car : QuarterCar
        The car the design was made for (its masses and stiffnesses enter the rebuild, eq. 2.8 of [1]).
    sample_rate_hz : float
        50-5000 Hz.
    design : ObserverDesign
        E.g. ``ObserverDesign.from_dict(stored)``; a design is continuous-time, one serves every rate.

    Examples
    --------
    >>> from estimator.observer import ObserverDesign, design_observer
    >>> from estimator.vehicle import THESIS_QUARTER_CAR as car
    >>> stored = design_observer(car).to_dict()  # once, e.g. when the model is registered
    >>> chain = chain_from_design(car, 500.0, ObserverDesign.from_dict(stored))
    >>> [s.shape[0] for s in chain.input_sos]
    [7, 7, 7, 7]
    """
    fs = _check_rate(sample_rate_hz)
    t0 = time.perf_counter()
    cutoff = _derivative_cutoff_hz(fs)
    cont = _continuous_chain(car, design, cutoff)
    a, b, c, d = _tustin(cont, fs)
    sos = tuple(_siso_to_sos((a, b[:, j:j + 1], c, d[:, j:j + 1]), fs) for j in range(4))
    vel_c = _filtered_derivative(cutoff)
    vel_sos = _siso_to_sos(_tustin(vel_c, fs), fs)
    out_sos = dsp.butter_lowpass(OUTPUT_LOWPASS_ORDER, min(OUTPUT_LOWPASS_HZ, 0.4 * fs), fs)
    return RoadChain(car, fs, design, cont, sos, vel_sos, vel_c, out_sos, time.perf_counter() - t0)


#: Layout version of :func:`chain_sections` records (a record of another version is not read).
SECTIONS_FORMAT_VERSION = 1


def chain_sections(chain: RoadChain) -> dict:
    """The discretisation of ``chain`` as plain data: its sample rate and sections, JSON-ready and exact
    (Python writes the shortest repr that reads back to the same double).

    What :func:`chain_from_sections` rebuilds the chain from, with numpy alone; the design and the car
    are not in it (the caller keeps them, e.g. ``estimator.design_cache`` keys a record by both).
    """
    return {"format_version": SECTIONS_FORMAT_VERSION, "sample_rate_hz": chain.sample_rate_hz,
            "input_sos": [s.tolist() for s in chain.input_sos], "velocity_sos": chain.velocity_sos.tolist(),
            "output_sos": chain.output_sos.tolist()}


def _sections_array(value, what: str) -> np.ndarray:
    sos = np.array(value, dtype=float)
    if sos.ndim != 2 or sos.shape[1] != 6 or sos.shape[0] < 1 or not np.all(np.isfinite(sos)) \
            or not np.all(sos[:, 3] == 1.0):
        raise ValueError(f"{what} must be finite sections of shape (n >= 1, 6) with a0 = 1")
    return sos


def chain_from_sections(car: QuarterCar, sample_rate_hz: float, design: ObserverDesign,
                        sections: dict) -> RoadChain:
    """The chain :func:`chain_from_design` makes of ``design`` at ``sample_rate_hz``, from its
    :func:`chain_sections` record: no discretisation, so no scipy and no slycot (numpy only).

    The record must come from that car, design and rate (its rate is checked, the rest is the caller's
    key); the continuous-time parts (for the responses) are rebuilt from ``car`` and ``design`` as
    :func:`chain_from_design` builds them. Raises ``ValueError`` for a record of another version or rate,
    or with malformed sections.
    """
    fs = _check_rate(sample_rate_hz)
    t0 = time.perf_counter()
    try:
        version, rate = sections["format_version"], float(sections["sample_rate_hz"])
        ins, vel, out = sections["input_sos"], sections["velocity_sos"], sections["output_sos"]
    except (KeyError, TypeError) as exc:
        raise ValueError(f"not a chain sections record ({exc!r})") from None
    if version != SECTIONS_FORMAT_VERSION:
        raise ValueError(f"sections format_version must be {SECTIONS_FORMAT_VERSION}, {version!r} was given")
    if rate != fs:
        raise ValueError(f"the sections are for {rate:g} Hz, not {fs:g} Hz")
    if not isinstance(ins, list) or len(ins) != 4:
        raise ValueError("input_sos must hold the four input paths [d, a_s, v, F]")
    sos = tuple(_sections_array(x, f"input_sos[{j}]") for j, x in enumerate(ins))
    cutoff = _derivative_cutoff_hz(fs)
    return RoadChain(car, fs, design, _continuous_chain(car, design, cutoff), sos,
                     _sections_array(vel, "velocity_sos"), _filtered_derivative(cutoff),
                     _sections_array(out, "output_sos"), time.perf_counter() - t0)


def build_chain(car: QuarterCar, sample_rate_hz: float, *, kind: str = "hinf",
                weights: ObserverWeights | None = None, timeout_s: float = 30.0) -> RoadChain:
    """Design the observer (a synthesis, every call) and discretise the whole chain at ``sample_rate_hz``."""
    fs = _check_rate(sample_rate_hz)
    t0 = time.perf_counter()
    design = design_observer(car, kind, weights, timeout_s=timeout_s)
    chain = chain_from_design(car, fs, design)
    object.__setattr__(chain, "build_seconds", time.perf_counter() - t0)
    return chain


def _design_key(car: QuarterCar, kind: str, weights: ObserverWeights) -> tuple:
    return (car.key(), kind, weights.key())


_CACHE: dict[tuple, RoadChain] = {}
_DESIGNS: dict[tuple, ObserverDesign] = {}
_CACHE_LOCK = threading.Lock()


def chain_for(car: QuarterCar, sample_rate_hz: float, *, kind: str = "hinf",
              weights: ObserverWeights | None = None, timeout_s: float = 30.0,
              design: ObserverDesign | None = None, sections: dict | None = None) -> RoadChain:
    """The chain for a car at a rate, cached per car parameters, sample rate, observer kind and weights.

    The designs are cached too (continuous time, one per car, kind and weights): a second rate is a
    discretisation, not a synthesis. ``design``: a stored design to use (it is remembered for the car,
    so later calls, a trip state unpickled among them, find it); without one, a design cached here, else
    a synthesis. ``design.kind`` and ``design.weights`` win over ``kind`` and ``weights``.
    ``sections``: the :func:`chain_sections` record of ``design``'s chain at this rate: the chain is
    rebuilt from it (:func:`chain_from_sections`) instead of discretised, unless another design is
    already remembered for the car (then the record is not that design's and is not used).
    """
    if design is not None:
        kind, wt = design.kind, design.weights
    else:
        wt = weights or ObserverWeights()
    dkey = _design_key(car, kind, wt)
    key = (dkey, _check_rate(sample_rate_hz))
    with _CACHE_LOCK:
        hit = _CACHE.get(key)
        if design is not None:
            _DESIGNS.setdefault(dkey, design)
        known = _DESIGNS.get(dkey)
    if hit is not None:
        return hit
    if known is None:
        known = design_observer(car, kind, wt, timeout_s=timeout_s)
        with _CACHE_LOCK:
            known = _DESIGNS.setdefault(dkey, known)
    if sections is not None and _same_design(known, design):
        chain = chain_from_sections(car, sample_rate_hz, known, sections)
    else:
        chain = chain_from_design(car, sample_rate_hz, known)
    with _CACHE_LOCK:
        return _CACHE.setdefault(key, chain)


def _same_design(a: ObserverDesign | None, b: ObserverDesign | None) -> bool:
    """The same design for the chain: kind, matrices and nominal damping (the synthesis time aside)."""
    if a is b:
        return True
    if a is None or b is None:
        return False
    return (a.kind == b.kind and a.b0_n_s_per_m == b.b0_n_s_per_m
            and all(np.array_equal(getattr(a, k), getattr(b, k)) for k in ("a", "b", "c", "d")))


def clear_chain_cache() -> None:
    """Forget every cached chain and design (the next :func:`chain_for` synthesises again)."""
    with _CACHE_LOCK:
        _CACHE.clear()
        _DESIGNS.clear()
