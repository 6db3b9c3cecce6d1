"""State observers for the quarter car: the thesis' H-infinity design and a Kalman baseline.

Both observers map the measurements ``y = [d, zddot_s, v]`` (deflection [m],
sprung acceleration [m/s^2], deflection velocity [m/s], the last derived from
the deflection) and the known damper-force remainder ``u_F = F - b0 v`` [N]
to the estimated car states ``x_hat = [z_s, zdot_s, z_us, zdot_us]``.

The plant carries a nominal linear damping ``b0`` in its ``A`` matrix so that
it has no poles on the imaginary axis (method.md section 2: SB10AD needs
that); the measured force minus ``b0 v`` enters as a known input. Known inputs
are handled by superposition: the observer ``K`` of the synthesis sees the
measurements minus the nominal model's response to ``u_F``, and the model's
state response to ``u_F`` is added back::

    x_hat = K (y - G_yu u_F) + G_xu u_F

which is exact for the linear model whatever ``K`` is (no assumption on the
realisation SB10AD returns).

H-infinity design (thesis section 3.1, figure 3.3; method.md section 2)
------------------------------------------------------------------------
Generalised plant ``P`` with exogenous inputs ``w = [w_r, w_F, n_d, n_a, n_v]``
and the estimate as "control" input ``u = x_hat``::

    z_r   = W_zr(s) w_r          road shaping: leaky, band 0.3-30 Hz
    dF    = W_Fd(s) w_F          damper-force uncertainty, 40 % -> 200 %
    y     = G [dF, z_r] + W_n n  every channel its own noise (SB10AD rank)
    z     = W_e (x - u)          performance: weighted state error

so ``B2 = 0`` and ``D12 = -W_e``. ``control.hinfsyn`` (SLICOT SB10AD through
slycot) returns the central observer and gamma. The weights and why they are
what they are: see :class:`ObserverWeights` and ``docs/observer.md``.

A design is plain matrices (:class:`ObserverDesign`, :meth:`ObserverDesign.to_dict`
and :meth:`ObserverDesign.from_dict`), so it can be stored once and turned
into a chain at any sample rate without synthesising again
(``estimator.chain.chain_from_design``). ``control`` (and through it
matplotlib, seconds to import) is imported only where a synthesis runs.

References
----------
.. [1] Madhusudhana, "Road profile estimation and classification", Chalmers
   (MSc thesis, Chalmers University of Technology), eq. 2.9-2.17, 3.2-3.5, figures 3.3-3.7.
.. [2] Skogestad & Postlethwaite, "Multivariable Feedback Control", 2nd ed.,
   Wiley 2005, section 9.3 (H-infinity loop shaping and weights).
.. [3] python-control ``hinfsyn``; SLICOT SB10AD.
"""

from __future__ import annotations

import ctypes
import os
import pickle
import select
import signal
import time
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from .vehicle import QuarterCar

__all__ = [
    "DESIGN_FORMAT_VERSION",
    "ObserverDesign",
    "ObserverWeights",
    "SynthesisError",
    "SynthesisTimeout",
    "design_observer",
    "hinf_observer",
    "kalman_observer",
    "quarter_car_matrices",
    "quarter_car_plant",
    "synthesis_count",
]

TWO_PI = 2.0 * np.pi
#: ISO 8608 reference spatial frequency [cycles/m]; the road weight is scaled at it.
_N0_CYCLES_PER_M = 0.1


#: Version of :meth:`ObserverDesign.to_dict`'s layout; a stored design of another version is synthesised again.
DESIGN_FORMAT_VERSION = 1

#: Linux ``prctl`` option: signal sent to this process when its parent thread dies (``<sys/prctl.h>``).
_PR_SET_PDEATHSIG = 1


def _control():
    """python-control, imported when a synthesis runs (it imports matplotlib.pyplot: seconds on a cold start)."""
    import control

    return control


class SynthesisError(RuntimeError):
    """The observer could not be synthesised (no solution, ill-conditioned, or too slow).

    ``gamma`` is the achieved H-infinity norm when the synthesis got that far, else None.
    """

    #: the axle it was for: set by the caller that knows it (app.vehicles.designs.synthesise_axles)
    axle: str

    def __init__(self, message: str, *, gamma: float | None = None):
        super().__init__(message)
        self.gamma = gamma


class SynthesisTimeout(SynthesisError):
    """The synthesis did not finish within its wall-clock bound: transient (load), not the model's fault."""


_SYNTHESES = [0]


def synthesis_count() -> int:
    """How many H-infinity syntheses this process has started (tests count them; no timing needed)."""
    return _SYNTHESES[0]


@dataclass(frozen=True)
class ObserverWeights:
    """Weights of the H-infinity design (thesis figure 3.3) and the Kalman baseline.

    All amplitudes are per unit exogenous input; only their ratios shape the
    observer. Defaults, and why:

    road_band_hz : (0.3, 30.0)
        ``W_zr``: a leaky integrator with a pole at 0.3 Hz and a roll-off at
        30 Hz, so road *velocity* is flat in between (an ISO 8608 ``w = 2``
        road has white velocity in time at constant speed). Thesis 3.1:
        below 0.3 Hz the road does not move the car, above 30 Hz the sensors
        cannot see it. Leaky, not a pure integrator (method.md: absolute
        height is unobservable).
    road_gd_n0_m3, road_speed_mps : 256e-6, 20.0
        Level of ``W_zr``: a class C road at 20 m/s, velocity density
        ``sqrt(4 pi^2 Gd(n0) n0^2 v)`` [m/s per sqrt(Hz)].
    force_uncertainty_low, force_uncertainty_high, force_uncertainty_unity_hz : 0.4, 2.0, 3.0
        ``W_Fd = F_ref (tau s + 0.4)/(tau s/2 + 1)``: 40 % of the nominal
        damper force at low frequency, 100 % at 3 Hz, 200 % far above
        (thesis figure 3.5). ``F_ref = b0 * road velocity level``.
    noise_deflection_m, noise_accel_mps2, noise_velocity_mps : 5e-6, 2e-3, 2e-2
        ``W_n``: sensor-noise densities per sqrt(Hz): about 0.1 mm rms
        deflection and 0.04 m/s^2 rms acceleration over 400 Hz; the
        differentiated deflection is trusted little (it is the deflection
        again, lagged by its filter).
    force_reference_scale : 1.0
        Multiplies ``F_ref``.
    error_weights : (0.01, 0.3, 0.01, 1.0)
        Static part of ``W_e`` on ``[z_s, zdot_s, z_us, zdot_us]`` errors,
        each divided by the state's typical size (``state_scale``). Velocity
        errors weigh most: road *velocity* is flat over the band, so a
        velocity-error norm weighs every frequency of the band alike, while a
        position-error norm is dominated by the lowest frequencies, where
        absolute height is unobservable (position weights leave the rebuilt
        road far below the truth below 2 Hz: ``docs/observer.md``).
        ``zdot_us`` feeds the rebuild (eq. 2.8).
    state_scale : (0.01, 0.1, 0.01, 0.1)
        Typical size of each state [m, m/s, m, m/s].
    performance_crossover_hz, performance_low_frequency_gain, performance_high_frequency_peak : 0.3, 0.02, 2.0
        Dynamic part of ``W_e``: ``(s/M + wb)/(s + wb/A)`` with ``wb = 2 pi
        0.3 Hz``, ``A = 0.02``, ``M = 2`` (Skogestad & Postlethwaite's
        first-order weight, eq. 2.105 of [2]). With ``A < 1/M`` it is a
        high-pass: errors below the road band (drift) are not penalised,
        errors inside it are, at ``1/M``.
    """

    road_band_hz: tuple[float, float] = (0.3, 30.0)
    road_gd_n0_m3: float = 256e-6
    road_speed_mps: float = 20.0
    force_uncertainty_low: float = 0.4
    force_uncertainty_high: float = 2.0
    force_uncertainty_unity_hz: float = 3.0
    noise_deflection_m: float = 5e-6
    noise_accel_mps2: float = 2e-3
    noise_velocity_mps: float = 2e-2
    force_reference_scale: float = 1.0
    error_weights: tuple[float, float, float, float] = (0.01, 0.3, 0.01, 1.0)
    performance_crossover_hz: float = 0.3
    performance_low_frequency_gain: float = 0.02
    performance_high_frequency_peak: float = 2.0
    state_scale: tuple[float, float, float, float] = (0.01, 0.1, 0.01, 0.1)

    def road_velocity_level(self) -> float:
        """Road vertical velocity density of the reference road [m/s per sqrt(Hz)]."""
        return float(np.sqrt(4 * np.pi**2 * self.road_gd_n0_m3 * _N0_CYCLES_PER_M**2 * self.road_speed_mps))

    def key(self) -> tuple:
        return tuple(sorted(asdict(self).items()))

    def to_dict(self) -> dict:
        """JSON-ready fields (tuples as lists)."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict) -> ObserverWeights:
        """Inverse of :meth:`to_dict`; a field missing from ``data`` keeps its default."""
        known = {f.name for f in fields(cls)}
        values: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items() if k in known}
        return cls(**values)


@dataclass(frozen=True, eq=False)
class ObserverDesign:
    """A designed continuous-time observer with known-input handling, as plain matrices.

    The system ``(a, b, c, d)`` has inputs ``[d, zddot_s, v, u_F]`` and
    outputs ``[z_s, zdot_s, z_us, zdot_us]`` estimates; ``b0`` is the nominal
    damping [N s/m] that turns the measured force into ``u_F = F - b0 v``.
    Continuous time: one design serves every sample rate.
    """

    kind: str
    a: np.ndarray = field(repr=False)
    b: np.ndarray = field(repr=False)
    c: np.ndarray = field(repr=False)
    d: np.ndarray = field(repr=False)
    b0_n_s_per_m: float
    gamma: float | None
    synthesis_seconds: float
    weights: ObserverWeights

    @property
    def system(self):
        """The design as a ``control.StateSpace`` (imports python-control)."""
        return _control().ss(self.a, self.b, self.c, self.d)

    def to_dict(self) -> dict:
        """Everything needed to rebuild the chain exactly, JSON-ready.

        Floats survive JSON exactly (Python writes the shortest repr that reads back to the same double),
        so a chain built from a stored design equals the one built from the design in memory, bit for bit.
        """
        return {"format_version": DESIGN_FORMAT_VERSION, "kind": self.kind,
                "a": self.a.tolist(), "b": self.b.tolist(), "c": self.c.tolist(), "d": self.d.tolist(),
                "b0_n_s_per_m": self.b0_n_s_per_m, "gamma": self.gamma,
                "synthesis_seconds": self.synthesis_seconds, "weights": self.weights.to_dict()}

    @classmethod
    def from_dict(cls, data: dict) -> ObserverDesign:
        """Inverse of :meth:`to_dict`; ``ValueError`` for another format version."""
        version = data.get("format_version")
        if version != DESIGN_FORMAT_VERSION:
            raise ValueError(f"design format_version must be {DESIGN_FORMAT_VERSION}, {version!r} was given")
        n = len(data["a"])
        mats = [np.array(data[k], dtype=float).reshape(shape) for k, shape in
                (("a", (n, n)), ("b", (n, -1)), ("c", (-1, n)))]
        d = np.array(data["d"], dtype=float).reshape(mats[2].shape[0], mats[1].shape[1])
        a, b, c = mats
        return cls(data["kind"], a, b, c, d, float(data["b0_n_s_per_m"]),
                   None if data["gamma"] is None else float(data["gamma"]), float(data["synthesis_seconds"]),
                   ObserverWeights.from_dict(data["weights"]))


def _design_from_system(kind: str, system, b0: float, gamma: float | None, seconds: float,
                        weights: ObserverWeights) -> ObserverDesign:
    a, b, c, d = (np.array(m, dtype=float) for m in (system.A, system.B, system.C, system.D))
    return ObserverDesign(kind, a, b, c, d, b0, gamma, seconds, weights)


def quarter_car_matrices(car: QuarterCar, b0_n_s_per_m: float) -> tuple[np.ndarray, ...]:
    """``(A, B, C, D)`` of :func:`quarter_car_plant` as numpy arrays (no python-control)."""
    ms, mus = car.sprung_mass_kg, car.unsprung_mass_kg
    ks, kt, b0 = car.spring_stiffness_n_per_m, car.tire_stiffness_n_per_m, b0_n_s_per_m
    a = np.array([
        [0.0, 1.0, 0.0, 0.0],
        [-ks / ms, -b0 / ms, ks / ms, b0 / ms],
        [0.0, 0.0, 0.0, 1.0],
        [ks / mus, b0 / mus, -(ks + kt) / mus, -b0 / mus],
    ])
    b = np.array([[0.0, 0.0], [-1.0 / ms, 0.0], [0.0, 0.0], [1.0 / mus, kt / mus]])
    c = np.vstack([[1.0, 0.0, -1.0, 0.0], a[1], [0.0, 1.0, 0.0, -1.0], np.eye(4)])
    d = np.zeros((7, 2))
    d[1, 0] = -1.0 / ms
    return a, b, c, d


def quarter_car_plant(car: QuarterCar, b0_n_s_per_m: float):
    """Linear quarter car with nominal damping ``b0`` (eq. 2.2-2.6 of [1], method.md sign convention).

    Inputs ``[u_F, z_r]``: force remainder [N] (resisting, acting ``-`` on the
    sprung and ``+`` on the unsprung mass) and road [m]. Outputs
    ``[d, zddot_s, v, z_s, zdot_s, z_us, zdot_us]``. A ``control.StateSpace``.
    """
    return _control().ss(*quarter_car_matrices(car, b0_n_s_per_m))


def _generalized_plant(car: QuarterCar, b0: float, wt: ObserverWeights):
    """The interconnection ``P`` of thesis eq. 3.5 as one state-space system."""
    control = _control()
    ag, bg, cg, dg = quarter_car_matrices(car, b0)
    w_lo, w_hi = (TWO_PI * f for f in wt.road_band_hz)
    k_r = wt.road_velocity_level()
    # W_zr: x_r1' = -w_lo x_r1 + k_r w_r ; x_r2' = -w_hi x_r2 + w_hi x_r1 ; z_r = x_r2
    ar = np.array([[-w_lo, 0.0], [w_hi, -w_hi]])
    br = np.array([[k_r], [0.0]])
    cr = np.array([[0.0, 1.0]])
    # W_Fd = F_ref (tau s + r0)/(tau s / rinf + 1) = F_ref (rinf + (r0 - rinf)/(tau s / rinf + 1))
    r0, rinf = wt.force_uncertainty_low, wt.force_uncertainty_high
    a_unity = np.sqrt((1.0 - r0**2) / (1.0 - 1.0 / rinf**2))  # tau * omega where |W|/F_ref = 1
    tau = a_unity / (TWO_PI * wt.force_uncertainty_unity_hz)
    f_ref = wt.force_reference_scale * b0 * k_r
    af = np.array([[-rinf / tau]])
    bf = np.array([[rinf / tau]])
    cf = np.array([[f_ref * (r0 - rinf)]])
    df = np.array([[f_ref * rinf]])

    # W_e(s) = diag(w_i / scale_i) * (s/M + wb)/(s + wb A): large at low frequency (track the
    # slow road), 1/M above wb (Skogestad & Postlethwaite eq. 2.105 form, [2]).
    we_static = np.diag(np.asarray(wt.error_weights) / np.asarray(wt.state_scale))
    wb = TWO_PI * wt.performance_crossover_hz
    amp_lo, m_hi = wt.performance_low_frequency_gain, wt.performance_high_frequency_peak
    leak = wb / amp_lo  # pole of the weight: |W_e(0)| = amp_lo ... (s + wb/amp_lo)
    c_we = wb - leak / m_hi  # residue of W_e - 1/M

    nx = 4 + 2 + 1 + 4
    a = np.zeros((nx, nx))
    a[:4, :4] = ag
    a[:4, 4:6] = bg[:, [1]] @ cr  # road into the car
    a[:4, 6:7] = bg[:, [0]] @ cf  # force uncertainty into the car
    a[4:6, 4:6] = ar
    a[6:7, 6:7] = af
    a[7:11, 7:11] = -leak * np.eye(4)
    a[7:11, :4] = np.eye(4)  # x_e' = -leak x_e + (x - u)
    # inputs: w_r, w_F, n_d, n_a, n_v | u (4)
    b1 = np.zeros((nx, 5))
    b1[4:6, 0:1] = br
    b1[6:7, 1:2] = bf
    b1[:4, 1:2] = bg[:, [0]] @ df
    b2 = np.zeros((nx, 4))
    b2[7:11, :] = -np.eye(4)
    # z = W_e (x - u) = we_static (c_we x_e + (x - u)/M)
    c1 = np.zeros((4, nx))
    c1[:, :4] = we_static / m_hi
    c1[:, 7:11] = we_static * c_we
    d11 = np.zeros((4, 5))
    d12 = -we_static / m_hi
    # y = [d, a_s, v] + noise
    c2 = np.zeros((3, nx))
    c2[:, :4] = cg[:3]
    c2[:, 4:6] = dg[:3, [1]] @ cr
    c2[:, 6:7] = dg[:3, [0]] @ cf
    d21 = np.zeros((3, 5))
    d21[:, 1:2] = dg[:3, [0]] @ df
    d21[:, 2:5] = np.diag([wt.noise_deflection_m, wt.noise_accel_mps2, wt.noise_velocity_mps])
    d22 = np.zeros((3, 4))
    return control.ss(a, np.hstack([b1, b2]), np.vstack([c1, c2]),
                      np.block([[d11, d12], [d21, d22]]))


def _with_known_input(k, car: QuarterCar, b0: float):
    """``x_hat = K (y - G_yu u_F) + G_xu u_F`` with inputs ``[d, a_s, v, u_F]``."""
    control = _control()
    g = quarter_car_plant(car, b0)
    g_u = g[:, 0]  # response to u_F: outputs [d, a_s, v, x(4)]
    g_yu, g_xu = g_u[0:3, 0], g_u[3:7, 0]
    k = control.ss(k.A, k.B, k.C, k.D)
    # y_res = [I3 | -G_yu] [y; u_F]
    sel_y = control.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((3, 0)), np.hstack([np.eye(3), np.zeros((3, 1))]))
    sel_u = control.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((1, 0)), np.array([[0.0, 0.0, 0.0, 1.0]]))
    y_res = sel_y - g_yu * sel_u
    return k * y_res + g_xu * sel_u


def _hinfsyn_child(p, nmeas, ncon) -> tuple:
    try:
        k, _cl, gamma, rcond = _control().hinfsyn(p, nmeas, ncon)
        # StateSpace objects do not pickle; send the matrices.
        return ("ok", (np.asarray(k.A), np.asarray(k.B), np.asarray(k.C), np.asarray(k.D),
                       float(gamma), list(rcond)))
    except Exception as exc:  # reported to the parent with its reason
        return ("error", f"{type(exc).__name__}: {exc}")


def _libc_prctl():
    """``prctl(2)`` of the C library, or None off Linux."""
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        return None


def _child_setup(parent_pid: int, keep_fd: int) -> None:  # pragma: no cover - runs in the forked child
    """Make the synthesis child harmless: bound to its parent, holding no inherited descriptor, one BLAS thread.

    * ``PR_SET_PDEATHSIG`` SIGKILL: the kernel kills the child when the thread that forked it dies (a server
      killed with -9 leaves no orphan synthesising on). Checked against ``getppid`` afterwards: a parent
      that died between ``fork`` and ``prctl`` is not signalled, the child sees itself re-parented and exits.
    * Every descriptor but the result pipe closed, stdio onto /dev/null: a forked child otherwise holds the
      parent's listening socket (a restarted server cannot bind its port) and its database connections.
    * One BLAS thread per OpenBLAS library loaded (numpy's, scipy's and slycot's each bring one):
      ``OPENBLAS_NUM_THREADS`` is read when a library loads, so after fork it changes nothing (the
      child would still run a second BLAS thread); threadpoolctl calls each library's
      ``openblas_set_num_threads``, which does. Under a loaded machine two threads on two shared cores
      spin in ``exec_blas`` against each other.
    """
    prctl = _libc_prctl()
    if prctl is not None:
        prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent_pid:
        os._exit(1)
    null = os.open(os.devnull, os.O_RDWR)
    for fd in (0, 1, 2):
        if fd != keep_fd:
            os.dup2(null, fd)
    low = 3
    for fd in sorted((keep_fd, null)):
        if fd >= low:
            os.closerange(low, fd)
            low = fd + 1
    os.closerange(low, max(os.sysconf("SC_OPEN_MAX"), low + 1))
    if null != keep_fd and null > 2:
        os.close(null)
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


def _hinfsyn_bounded(p, nmeas: int, ncon: int, timeout_s: float):
    """``control.hinfsyn`` in a forked child, killed after ``timeout_s``.

    SB10AD is Fortran and cannot be interrupted from Python; a child process
    can (method.md: on a discrete plant it hung for over a minute). A plain
    ``os.fork`` rather than ``multiprocessing``: the latter refuses to start
    children from a daemonic process, which is what a Celery prefork worker
    is (every batch would fail there). The child is set up by
    :func:`_child_setup` (dies with its parent, no inherited sockets, one BLAS thread).
    """
    _SYNTHESES[0] += 1
    parent_pid = os.getpid()
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        try:
            _child_setup(parent_pid, w)
            data = pickle.dumps(_hinfsyn_child(p, nmeas, ncon))
            view = memoryview(data)
            while view:
                view = view[os.write(w, view):]
        finally:
            os._exit(0)
    os.close(w)
    chunks, deadline = [], time.monotonic() + timeout_s
    try:
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise SynthesisTimeout(f"H-infinity synthesis did not finish within {timeout_s:g} s")
            ready, _, _ = select.select([r], [], [], remaining)
            if ready:
                chunk = os.read(r, 1 << 16)
                if not chunk:
                    break
                chunks.append(chunk)
    finally:
        os.close(r)
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        os.waitpid(pid, 0)
    if not chunks:
        raise SynthesisError("H-infinity synthesis process died without an answer")
    status, payload = pickle.loads(b"".join(chunks))
    if status != "ok":
        raise SynthesisError(f"H-infinity synthesis failed: {payload}")
    return payload


def hinf_observer(car: QuarterCar, weights: ObserverWeights | None = None, *,
                  timeout_s: float = 30.0) -> ObserverDesign:
    """Synthesise the thesis' H-infinity observer for one quarter car.

    Parameters
    ----------
    car : QuarterCar
    weights : ObserverWeights, optional
    timeout_s : float
        Wall-clock bound on the synthesis [s]; beyond it :class:`SynthesisTimeout`
        (a :class:`SynthesisError`).

    Returns
    -------
    ObserverDesign
        With ``gamma``, the achieved H-infinity norm of the weighted error.

    Examples
    --------
    >>> from estimator.vehicle import THESIS_QUARTER_CAR
    >>> d = hinf_observer(THESIS_QUARTER_CAR)
    >>> d.gamma < 1.0
    True
    """
    wt = weights or ObserverWeights()
    b0 = car.damper.nominal_damping_n_s_per_m()
    p = _generalized_plant(car, b0, wt)
    t0 = time.perf_counter()
    ka, kb, kc, kd, gamma, _rcond = _hinfsyn_bounded(p, 3, 4, timeout_s)
    seconds = time.perf_counter() - t0
    k = _control().ss(ka, kb, kc, kd)
    if not np.all(np.real(np.linalg.eigvals(np.asarray(k.A))) < 0):
        raise SynthesisError(f"H-infinity observer is not stable (gamma {float(gamma):.4g})", gamma=float(gamma))
    return _design_from_system("hinf", _with_known_input(k, car, b0), b0, float(gamma), seconds, wt)


def kalman_observer(car: QuarterCar, weights: ObserverWeights | None = None) -> ObserverDesign:
    """A plain steady-state Kalman filter with the road as a leaky-integrated state.

    The baseline of method.md section 3: states ``[x_car, z_r]`` with
    ``z_r' = -2 pi f_lo z_r + w_r``, process noise on the road velocity and the
    damper force, measurement noise from the same densities as the H-infinity
    weights (so the two designs see the same assumptions). No shaping, no
    uncertainty weights.
    """
    wt = weights or ObserverWeights()
    control = _control()
    b0 = car.damper.nominal_damping_n_s_per_m()
    ag, bg, cg, dg = quarter_car_matrices(car, b0)
    w_lo = TWO_PI * wt.road_band_hz[0]
    a = np.zeros((5, 5))
    a[:4, :4] = ag
    a[:4, 4] = bg[:, 1]
    a[4, 4] = -w_lo
    b_u = np.zeros((5, 1))
    b_u[:4, 0] = bg[:, 0]
    c = np.zeros((3, 5))
    c[:, :4] = cg[:3]
    c[:, 4] = dg[:3, 1]
    d_u = dg[:3, [0]]
    k_r = wt.road_velocity_level()
    f_ref = wt.force_reference_scale * b0 * k_r
    g_noise = np.zeros((5, 2))
    g_noise[4, 0] = 1.0
    g_noise[:4, 1] = bg[:, 0]
    qn = np.diag([k_r**2, f_ref**2])
    rn = np.diag([wt.noise_deflection_m, wt.noise_accel_mps2, wt.noise_velocity_mps]) ** 2
    t0 = time.perf_counter()
    l_gain, _p, _e = control.lqe(a, g_noise, c, qn, rn)
    seconds = time.perf_counter() - t0
    l_gain = np.asarray(l_gain)
    # x_hat' = (A - L C) x_hat + L y + (B_u - L D_u) u_F ; outputs the car states
    a_obs = a - l_gain @ c
    b_obs = np.hstack([l_gain, b_u - l_gain @ d_u])
    c_obs = np.hstack([np.eye(4), np.zeros((4, 1))])
    return ObserverDesign("kalman", a_obs, b_obs, c_obs, np.zeros((4, 4)), b0, None, seconds, wt)


def design_observer(car: QuarterCar, kind: str = "hinf", weights: ObserverWeights | None = None,
                    *, timeout_s: float = 30.0) -> ObserverDesign:
    """Design an observer by name: ``"hinf"`` (default, the thesis) or ``"kalman"``."""
    if kind == "hinf":
        return hinf_observer(car, weights, timeout_s=timeout_s)
    if kind == "kalman":
        return kalman_observer(car, weights)
    raise ValueError(f"observer kind must be 'hinf' or 'kalman', {kind!r} was given")
