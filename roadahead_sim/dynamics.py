"""Dynamics: the nonlinear quarter car, integrated by RK4 in a compiled fine-step loop.

The one module of the simulator that imports numba (the optional extra
``[sim]``). States are deviations from static equilibrium (gravity removed),
``d = z_s - z_us``, ``v = zd_s - zd_us``, ``F`` the damper's resisting force
with the sign of ``v`` (``docs/method.md`` section 1, as in
:mod:`estimator.vehicle`)::

    m_s  zdd_s  = -k_s d - F
    m_us zdd_us =  k_s d + F + (N - F0)
    N = max(0, F0 + k_t (z_r - z_us) + c_t (zd_r - zd_us)),  F0 = (m_s + m_us) g

(plus, optionally, a bump-stop force beside ``k_s d`` beyond a travel
limit), which, while the tyre is in contact and ``c_t = 0``, is eq. 2.1-2.2 of [1]
(``N - F0 = -k_t (z_us - z_r)``). ``F`` is the damper map's bilinear, clamped
``force_n(v, current)`` (equal to :meth:`estimator.vehicle.DamperMap.force_n`,
:func:`damper_force_compiled` checks it), and the tyre cannot pull (lift-off).
The road under the tyre at time ``t`` is ``z_r(x(t))`` with ``x(t) = start_m +
integral of speed``, interpolated linearly on the road's fine grid. The
skyhook controller (held between its updates), the coil lag and the anti-alias
front end run inside the same loop (their laws: :mod:`roadahead_sim.sensors`).

Why numba: a nonlinear ODE (clamped table lookup, lift-off, a controller with
held output) over millions of internal steps cannot be vectorised over time
(each step needs the last), and a Python loop over them would be too slow for
the drives of the tests and benchmarks; the loop is compiled (``@njit(cache=True)``).

References
----------
.. [1] Madhusudhana, "Road profile estimation and classification", Chalmers
   (MSc thesis, Chalmers University of Technology), eq. 2.1-2.2 and Table 2.1.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from estimator.vehicle import DamperMap

from ._checks import positive

try:
    from numba import njit
except ImportError as exc:  # not installed (it is the extra [sim]), or not usable with this numpy
    raise ImportError(f"the simulator (roadahead_sim) needs numba, the optional extra [sim]: "
                      f"pip install 'roadahead[sim]' ({exc})", name="numba") from exc

__all__ = ["STANDARD_GRAVITY_MPS2", "MIN_INTERNAL_RATE_HZ", "MIN_SUBSTEPS", "CHANNELS", "CHANNEL", "drive_kernel",
           "damper_force_compiled", "damper_slopes", "internal_substeps"]

#: Standard acceleration of gravity (3rd CGPM, 1901). [m/s^2]
STANDARD_GRAVITY_MPS2 = 9.80665

#: Minimum internal integration rate [Hz] and minimum internal steps per sample.
MIN_INTERNAL_RATE_HZ = 10_000.0
MIN_SUBSTEPS = 8


# --------------------------------------------------------------------------- compiled core
#
# The leaf helpers are compiled with ``_nrt=False``: they never allocate, and
# without numba's runtime their array arguments carry no atomic reference
# counting, which would otherwise cost more than the lookup itself. The RK4
# stages are a chain of dependent evaluations, so the loop is latency-bound:
# reciprocals replace divisions where the result need not match numpy bit for bit.


@njit(cache=True, _nrt=False)  # type: ignore[call-overload]  # _nrt: numba's private flag
def _current_bracket(c, cgrid):  # pragma: no cover - compiled
    """(k, t): the current clamped to the grid, its bracket and blend weight.

    As ``DamperMap.force_n``: ``k = searchsorted(grid, c, 'right') - 1``
    clipped to ``[0, I - 2]``, ``t = (c - grid[k]) / (grid[k + 1] - grid[k])``.
    (DamperMap guarantees at least two currents.)
    """
    ni = cgrid.shape[0]
    cc = c
    if cc < cgrid[0]:
        cc = cgrid[0]
    elif cc > cgrid[ni - 1]:
        cc = cgrid[ni - 1]
    k = 0
    while k < ni - 2 and cgrid[k + 1] <= cc:
        k += 1
    return k, (cc - cgrid[k]) / (cgrid[k + 1] - cgrid[k])


@njit(cache=True, _nrt=False)  # type: ignore[call-overload]  # _nrt: numba's private flag
def _damper_force_kt(v, k, t, vel, vel_scale, table, slopes):  # pragma: no cover - compiled
    """Map force at velocity v between current rows k and k + 1 (weight t).

    Each row as ``np.interp(v, vel, row)`` computes it (held beyond the ends;
    ``slope * (v - vel[j]) + row[j]`` inside, with numpy's slopes), then
    ``lo + t * (hi - lo)``. ``vel_scale = (J - 1) / (vel[-1] - vel[0])``
    only seeds the bracket search; the search itself is exact for any
    ascending grid.
    """
    nj = vel.shape[0]
    if v <= vel[0]:
        lo_f = table[k, 0]
        hi_f = table[k + 1, 0]
    elif v >= vel[nj - 1]:
        lo_f = table[k, nj - 1]
        hi_f = table[k + 1, nj - 1]
    else:
        j = int((v - vel[0]) * vel_scale)
        if j > nj - 2:
            j = nj - 2
        while j > 0 and vel[j] > v:
            j -= 1
        while j < nj - 2 and vel[j + 1] <= v:
            j += 1
        if v == vel[j]:
            lo_f = table[k, j]
            hi_f = table[k + 1, j]
        else:
            dv = v - vel[j]
            lo_f = slopes[k, j] * dv + table[k, j]
            hi_f = slopes[k + 1, j] * dv + table[k + 1, j]
    return lo_f + t * (hi_f - lo_f)


@njit(cache=True, _nrt=False)  # type: ignore[call-overload]  # _nrt: numba's private flag
def _damper_force(v, c, vel, cgrid, table, slopes):  # pragma: no cover - compiled
    """``DamperMap.force_n`` for one (velocity, current), same arithmetic. [N]"""
    k, t = _current_bracket(c, cgrid)
    scale = (vel.shape[0] - 1) / (vel[vel.shape[0] - 1] - vel[0])
    return _damper_force_kt(v, k, t, vel, scale, table, slopes)


def damper_slopes(damper: DamperMap) -> np.ndarray:
    """Per-interval slopes of each map row, computed as np.interp computes them. [N s/m]"""
    f = damper.force_table_n
    return np.ascontiguousarray(np.diff(f, axis=1) / np.diff(damper.velocity_mps)[None, :])


@njit(cache=True)
def _damper_force_many(v, c, vel, cgrid, table, slopes):  # pragma: no cover - compiled
    out = np.empty(v.shape[0])
    for i in range(v.shape[0]):
        out[i] = _damper_force(v[i], c[i], vel, cgrid, table, slopes)
    return out


@njit(cache=True, _nrt=False)  # type: ignore[call-overload]  # _nrt: numba's private flag
def _road_height(x, x0, inv_dx, z):  # pragma: no cover - compiled
    """Road height and slope at distance x, linear on the grid, held beyond it."""
    n = z.shape[0]
    u = (x - x0) * inv_dx
    if u <= 0.0:
        return z[0], 0.0
    i = int(u)
    if i >= n - 1:
        return z[n - 1], 0.0
    dz = z[i + 1] - z[i]
    return z[i] + (u - i) * dz, dz * inv_dx


@njit(cache=True, _nrt=False)  # type: ignore[call-overload]  # _nrt: numba's private flag
def _motion(t, dt, v, xn):  # pragma: no cover - compiled
    """Distance and speed at time t from a piecewise-linear speed on a uniform grid."""
    n = v.shape[0]
    i = int(t / dt)
    if i >= n - 1:
        return xn[n - 1] + v[n - 1] * (t - (n - 1) * dt), v[n - 1]
    tau = t - i * dt
    acc = (v[i + 1] - v[i]) / dt
    return xn[i] + (v[i] + 0.5 * acc * tau) * tau, v[i] + acc * tau


@njit(cache=True, _nrt=False)  # type: ignore[call-overload]  # _nrt: numba's private flag
def _rhs(zs, vs, zus, vus, zr, zrd, k, t, p, vel, vel_scale, table, slopes):  # pragma: no cover - compiled
    """Accelerations of both masses, damper force and tyre load.

    ``p = [1/m_s, 1/m_us, k_s, k_t, c_t, F0, liftoff, travel, k_bump]``; (k, t)
    the current's bracket. Past ``+-travel`` a bump stop adds ``k_bump`` to the spring.
    """
    d = zs - zus
    F = _damper_force_kt(vs - vus, k, t, vel, vel_scale, table, slopes)
    fb = 0.0  # bump-stop force, acting like the spring (with d)
    if d > p[7]:
        fb = p[8] * (d - p[7])
    elif d < -p[7]:
        fb = p[8] * (d + p[7])
    dyn = p[3] * (zr - zus) + p[4] * (zrd - vus)  # tyre load minus the static load [N]
    if p[6] > 0.5 and dyn < -p[5]:
        dyn = -p[5]  # lift-off: the tyre cannot pull
    a_s = (-p[2] * d - F - fb) * p[0]
    a_us = (p[2] * d + F + fb + dyn) * p[1]
    return a_s, a_us, F, p[5] + dyn


#: Output channels of the compiled loop (rows of ``out``) and each one's row.
CHANNELS = ("z_s", "zd_s", "z_us", "zd_us", "zdd_s", "zdd_us", "force", "current", "z_r", "x", "speed",
            "tire_load", "accel_aa", "defl_aa", "current_cmd")
CHANNEL = {name: i for i, name in enumerate(CHANNELS)}


@njit(cache=True)
def drive_kernel(n_out, substeps, h, p, road_x0, road_inv_dx, road_z, spd_dt, spd_v, spd_x,
                  vel, cgrid, table, slopes, ctrl, aa_mode, aa_b, aa_a, out):  # pragma: no cover - compiled
    """The fine-step loop: RK4, controller, coil lag, anti-alias; fills ``out[channel, sample]``.

    Returns the number of internal steps with tyre load <= 0.
    """
    mode = int(ctrl[0])
    i_min = ctrl[2]
    i_max = ctrl[3]
    v_sat = ctrl[4]
    ctrl_steps = int(ctrl[5])
    lag = ctrl[6]
    vel_scale = (vel.shape[0] - 1) / (vel[vel.shape[0] - 1] - vel[0])
    x, sp = _motion(0.0, spd_dt, spd_v, spd_x)
    zr, slope = _road_height(x, road_x0, road_inv_dx, road_z)
    zrd = sp * slope
    zs = zr  # start at rest in static equilibrium over the road
    zus = zr
    vs = 0.0
    vus = 0.0
    i_cmd = ctrl[1] if mode == 0 else i_min
    i_coil = i_cmd
    s1a = 0.0
    s2a = 0.0
    s1d = 0.0
    s2d = 0.0
    suma = 0.0
    sumd = 0.0
    cnt = 0
    n_lift = 0
    k = 0
    ctrl_count = 0
    half = 0.5 * h
    sixth = h / 6.0
    for j in range(n_out):
        for s in range(substeps):
            t = k * h
            if mode == 1 and ctrl_count == 0:
                vrel = vs - vus
                if vs * vrel > 0.0:
                    r = abs(vs) / v_sat
                    if r > 1.0:
                        r = 1.0
                    i_cmd = i_min + (i_max - i_min) * r
                else:
                    i_cmd = i_min
            ctrl_count += 1
            if ctrl_count == ctrl_steps:
                ctrl_count = 0
            i_coil = i_cmd + lag * (i_coil - i_cmd)  # first-order coil lag, then held over the step
            kc, tc = _current_bracket(i_coil, cgrid)  # the coil current is held over the step
            a1s, a1us, F, N = _rhs(zs, vs, zus, vus, zr, zrd, kc, tc, p, vel, vel_scale, table, slopes)
            if N <= 0.0:
                n_lift += 1
            d = zs - zus
            if aa_mode == 1:  # biquad, transposed direct form II
                ya = aa_b[0] * a1s + s1a
                s1a = aa_b[1] * a1s - aa_a[1] * ya + s2a
                s2a = aa_b[2] * a1s - aa_a[2] * ya
                yd = aa_b[0] * d + s1d
                s1d = aa_b[1] * d - aa_a[1] * yd + s2d
                s2d = aa_b[2] * d - aa_a[2] * yd
            elif aa_mode == 2:  # mean over the sample period
                suma += a1s
                sumd += d
                cnt += 1
                ya = suma / cnt
                yd = sumd / cnt
            else:
                ya = a1s
                yd = d
            if s == 0:
                out[0, j] = zs
                out[1, j] = vs
                out[2, j] = zus
                out[3, j] = vus
                out[4, j] = a1s
                out[5, j] = a1us
                out[6, j] = F
                out[7, j] = i_coil
                out[8, j] = zr
                out[9, j] = x
                out[10, j] = sp
                out[11, j] = N
                out[12, j] = ya
                out[13, j] = yd
                out[14, j] = i_cmd
                if aa_mode == 2:
                    suma = 0.0
                    sumd = 0.0
                    cnt = 0
            # RK4 over [t, t + h]; the road at the half and the full step.
            x2, sp2 = _motion(t + half, spd_dt, spd_v, spd_x)
            zr2, sl2 = _road_height(x2, road_x0, road_inv_dx, road_z)
            zrd2 = sp2 * sl2
            x3, sp3 = _motion(t + h, spd_dt, spd_v, spd_x)
            zr3, sl3 = _road_height(x3, road_x0, road_inv_dx, road_z)
            zrd3 = sp3 * sl3
            v2s = vs + half * a1s
            v2us = vus + half * a1us
            b2s, b2us, _, _ = _rhs(zs + half * vs, v2s, zus + half * vus, v2us,
                                   zr2, zrd2, kc, tc, p, vel, vel_scale, table, slopes)
            v3s = vs + half * b2s
            v3us = vus + half * b2us
            b3s, b3us, _, _ = _rhs(zs + half * v2s, v3s, zus + half * v2us, v3us,
                                   zr2, zrd2, kc, tc, p, vel, vel_scale, table, slopes)
            v4s = vs + h * b3s
            v4us = vus + h * b3us
            b4s, b4us, _, _ = _rhs(zs + h * v3s, v4s, zus + h * v3us, v4us,
                                   zr3, zrd3, kc, tc, p, vel, vel_scale, table, slopes)
            zs += sixth * (vs + 2.0 * v2s + 2.0 * v3s + v4s)
            zus += sixth * (vus + 2.0 * v2us + 2.0 * v3us + v4us)
            vs += sixth * (a1s + 2.0 * b2s + 2.0 * b3s + b4s)
            vus += sixth * (a1us + 2.0 * b2us + 2.0 * b3us + b4us)
            zr = zr3
            zrd = zrd3
            x = x3
            sp = sp3
            k += 1
    return n_lift


def damper_force_compiled(damper: DamperMap, velocity_mps: Any, current_a: Any) -> np.ndarray:
    """The compiled loop's damper lookup, vectorised (to check it against ``DamperMap.force_n``). [N]"""
    v, c = np.broadcast_arrays(np.asarray(velocity_mps, dtype=float), np.asarray(current_a, dtype=float))
    f = _damper_force_many(np.ascontiguousarray(v.ravel()), np.ascontiguousarray(c.ravel()),
                           damper.velocity_mps, damper.current_a, np.ascontiguousarray(damper.force_table_n),
                           damper_slopes(damper))
    return f.reshape(v.shape)


def internal_substeps(sample_rate_hz: float, internal_rate_hz: float | None = None) -> int:
    """Internal steps per output sample: ``ceil(max(10 kHz, 8 fs) / fs)`` unless given."""
    fs = positive("sample_rate_hz", sample_rate_hz)
    if internal_rate_hz is None:
        return int(math.ceil(max(MIN_INTERNAL_RATE_HZ, MIN_SUBSTEPS * fs) / fs - 1e-9))
    return max(1, int(math.ceil(positive("internal_rate_hz", internal_rate_hz) / fs - 1e-9)))
