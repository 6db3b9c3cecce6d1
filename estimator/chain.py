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
warns that polynomial forms lose accuracy) and run with
``scipy.signal.sosfilt``, carrying the filter state from chunk to chunk.

The deflection velocity ``v`` is the deflection through a band-limited
differentiator (Butterworth low-pass times ``s``), also run as sections.

Because the chain is known exactly, so is its frequency response from the
true road to the estimate; ``estimator.pipeline`` divides the spectrum by it
(method.md section 3).

References
----------
.. [1] Madhusudhana, "Road profile estimation and classification", Chalmers
   (``shared/seed``), eq. 2.8.
.. [2] scipy.signal.zpk2sos, sosfilt.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import control
import numpy as np
from scipy import signal

from .observer import ObserverDesign, ObserverWeights, design_observer, quarter_car_plant
from .vehicle import QuarterCar

__all__ = ["ChainState", "RoadChain", "build_chain", "chain_for", "clear_chain_cache"]

TWO_PI = 2.0 * np.pi
#: Cut-off of the low-pass on the unsprung acceleration and of the deflection
#: differentiator: above the 30 Hz road band, below Nyquist [Hz].
_DERIVATIVE_CUTOFF_HZ = 60.0
#: At low sample rates the cut-off is capped at this fraction of the sample rate.
_DERIVATIVE_CUTOFF_MAX_FRACTION_OF_FS = 0.3
#: Anti-alias low-pass on the rebuilt road before it is resampled in space: a 4th-order
#: Butterworth at 40 Hz, above the 30 Hz road band. Without it the chain's high-frequency
#: noise (it differentiates the deflection) folds into the ISO band on the 5 cm grid:
#: measured here, 0.1 mm of deflection noise read a class A road at 8 m/s 1.3-1.4 times
#: too rough although its in-band share was under 1 %.
OUTPUT_LOWPASS_HZ = 40.0
OUTPUT_LOWPASS_ORDER = 4


def _derivative_cutoff_hz(fs: float) -> float:
    return min(_DERIVATIVE_CUTOFF_HZ, _DERIVATIVE_CUTOFF_MAX_FRACTION_OF_FS * fs)


def _filtered_derivative(cutoff_hz: float) -> control.StateSpace:
    """``s wc^2 / (s^2 + sqrt(2) wc s + wc^2)``: a derivative with a 2nd-order Butterworth roll-off."""
    wc = TWO_PI * cutoff_hz
    return control.ss(control.tf([wc**2, 0.0], [1.0, np.sqrt(2.0) * wc, wc**2]))


def _continuous_chain(car: QuarterCar, design: ObserverDesign, cutoff_hz: float) -> control.StateSpace:
    """Inputs ``[d, a_s, v, F]`` -> ``z_r_hat``, continuous time."""
    b0 = design.b0_n_s_per_m
    ks, kt, mus = car.spring_stiffness_n_per_m, car.tire_stiffness_n_per_m, car.unsprung_mass_kg
    # observer inputs [d, a_s, v, u_F] with u_F = F - b0 v
    m = np.eye(4)
    m[3, 2] = -b0
    to_obs = control.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((4, 0)), m)
    x_hat = design.system * to_obs  # 4 outputs: z_s, zdot_s, z_us, zdot_us
    rebuild_static = control.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((1, 0)),
                                np.array([[-ks / kt, 0.0, 1.0 + ks / kt, 0.0]]))
    pick_zdot_us = control.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((1, 0)),
                              np.array([[0.0, 0.0, 0.0, 1.0]]))
    accel_us = (mus / kt) * _filtered_derivative(cutoff_hz) * pick_zdot_us
    force_term = control.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((1, 0)),
                            np.array([[0.0, 0.0, 0.0, -1.0 / kt]]))
    return (rebuild_static + accel_us) * x_hat + force_term


def _siso_to_sos(sys_d: control.StateSpace, fs: float) -> np.ndarray:
    """Second-order sections of a discrete SISO state-space system, via its poles and zeros."""
    sys_d = control.minreal(sys_d, tol=1e-9, verbose=False) if sys_d.nstates else sys_d
    a, b, c, d = (np.asarray(x, dtype=float) for x in (sys_d.A, sys_d.B, sys_d.C, sys_d.D))
    if a.size == 0:
        return np.array([[float(d[0, 0]), 0.0, 0.0, 1.0, 0.0, 0.0]])
    poles = np.linalg.eigvals(a)
    zeros = np.asarray(control.zeros(sys_d), dtype=complex)
    zeros = zeros[np.isfinite(zeros)]
    # gain: match the state-space response at a reference frequency (10 Hz, or fs/10)
    f_ref = min(10.0, fs / 10.0)
    zref = np.exp(1j * TWO_PI * f_ref / fs)
    h_ss = (c @ np.linalg.solve(zref * np.eye(a.shape[0]) - a, b) + d)[0, 0]
    h_zpk = np.prod(zref - zeros) / np.prod(zref - poles)
    k = h_ss / h_zpk
    if abs(k.imag) > 1e-6 * abs(k):
        raise ArithmeticError("pole-zero gain is not real; the realisation is ill-conditioned")
    return signal.zpk2sos(zeros, poles, k.real)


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
    continuous: control.StateSpace = field(repr=False)
    input_sos: tuple[np.ndarray, ...] = field(repr=False)
    velocity_sos: np.ndarray = field(repr=False)
    velocity_continuous: control.StateSpace = field(repr=False)
    output_sos: np.ndarray = field(repr=False, default=None)
    build_seconds: float = 0.0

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
        v, state.velocity_zi = signal.sosfilt(self.velocity_sos, deflection_m, zi=state.velocity_zi)
        return v

    def damper_force(self, velocity_mps: np.ndarray, current_a: np.ndarray) -> np.ndarray:
        """Resisting force from the model's damper map at the derived velocity [N]."""
        return self.car.damper.force_n(velocity_mps, current_a)

    def road(self, deflection_m, sprung_accel_mps2, velocity_mps, force_n, state: ChainState) -> np.ndarray:
        """Rebuilt road elevation under the tyre, per sample [m]; updates ``state``."""
        out = None
        for j, x in enumerate((deflection_m, sprung_accel_mps2, velocity_mps, force_n)):
            y, state.input_zi[j] = signal.sosfilt(self.input_sos[j], x, zi=state.input_zi[j])
            out = y if out is None else out + y
        out, state.output_zi = signal.sosfilt(self.output_sos, out, zi=state.output_zi)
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
        _, h_out = signal.sosfreqz(self.output_sos, worN=w)
        for j, sos in enumerate(self.input_sos):
            _, h = signal.sosfreqz(sos, worN=w)
            out[j] = h * h_out
        del z
        return out

    def velocity_response(self, f_hz: np.ndarray) -> np.ndarray:
        _, h = signal.sosfreqz(self.velocity_sos, worN=TWO_PI * np.asarray(f_hz) / self.sample_rate_hz)
        return h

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
        plant = quarter_car_plant(true_car, b0)
        # plant outputs [d, a_s, v, ...] for road input (index 1), continuous time
        g = control.frequency_response(plant[0:3, 1], TWO_PI * np.maximum(f, 1e-6))
        g = np.asarray(g.complex).reshape(3, -1)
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


def build_chain(car: QuarterCar, sample_rate_hz: float, *, kind: str = "hinf",
                weights: ObserverWeights | None = None, timeout_s: float = 30.0) -> RoadChain:
    """Design the observer and discretise the whole chain at ``sample_rate_hz``."""
    fs = float(sample_rate_hz)
    if not np.isfinite(fs) or not 50.0 <= fs <= 5000.0:
        raise ValueError(f"sample_rate_hz must be 50-5000, {sample_rate_hz!r} was given")
    t0 = time.perf_counter()
    design = design_observer(car, kind, weights, timeout_s=timeout_s)
    cutoff = _derivative_cutoff_hz(fs)
    cont = _continuous_chain(car, design, cutoff)
    disc = control.c2d(cont, 1.0 / fs, method="tustin")
    sos = tuple(_siso_to_sos(disc[0, j], fs) for j in range(4))
    vel_c = _filtered_derivative(cutoff)
    vel_d = control.c2d(vel_c, 1.0 / fs, method="tustin")
    vel_sos = _siso_to_sos(vel_d, fs)
    out_sos = signal.butter(OUTPUT_LOWPASS_ORDER, min(OUTPUT_LOWPASS_HZ, 0.4 * fs), fs=fs, output="sos")
    return RoadChain(car, fs, design, cont, sos, vel_sos, vel_c, out_sos, time.perf_counter() - t0)


_CACHE: dict[tuple, RoadChain] = {}
_CACHE_LOCK = threading.Lock()


def chain_for(car: QuarterCar, sample_rate_hz: float, *, kind: str = "hinf",
              weights: ObserverWeights | None = None, timeout_s: float = 30.0) -> RoadChain:
    """:func:`build_chain`, cached per car parameters, sample rate, observer kind and weights."""
    wt = weights or ObserverWeights()
    key = (car.key(), float(sample_rate_hz), kind, wt.key())
    with _CACHE_LOCK:
        hit = _CACHE.get(key)
    if hit is not None:
        return hit
    chain = build_chain(car, sample_rate_hz, kind=kind, weights=wt, timeout_s=timeout_s)
    with _CACHE_LOCK:
        _CACHE.setdefault(key, chain)
    return chain


def clear_chain_cache() -> None:
    with _CACHE_LOCK:
        _CACHE.clear()
