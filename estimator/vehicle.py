"""Quarter-car parameters and the controllable (CCD) damper map.

One sign convention throughout (``docs/method.md`` section 1): states
``x = [z_s, zdot_s, z_us, zdot_us]`` [m, m/s, m, m/s], deflection
``d = z_s - z_us`` (extension positive), deflection velocity
``v = zdot_s - zdot_us`` and ``F`` the damper's *resisting* force, which has
the sign of ``v``::

    m_s  zddot_s  = -k_s d - F
    m_us zddot_us =  k_s d + F - k_t (z_us - z_r)

The damper map is the table of the v1 contract (``docs/api.md``,
"Vehicle models"): ``force_n[i][j]`` at ``current_a[i]`` and
``velocity_mps[j]``, bilinear between grid points, clamped outside it.

References
----------
.. [1] Madhusudhana, "Road profile estimation and classification", Chalmers
   (MSc thesis, Chalmers University of Technology), eq. 2.1-2.2 and Table 2.1.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from . import _c_filters  # the numpy path below is the reference (``_COMPILED = False``)
from ._checks import positive_float

__all__ = [
    "VehicleModelError",
    "DamperMap",
    "QuarterCar",
    "VehicleModel",
    "THESIS_QUARTER_CAR",
]


class VehicleModelError(ValueError):
    """A vehicle model or damper map that cannot describe a real suspension."""


def _as_positive(name: str, value: Any) -> float:
    return positive_float(name, value, VehicleModelError)


def _strictly_ascending(name: str, values: Any) -> np.ndarray:
    arr = np.asarray(values, dtype=float)
    if arr.ndim != 1 or arr.size < 2:
        raise VehicleModelError(f"{name} must be a list of at least 2 numbers, shape {arr.shape} was given")
    if not np.all(np.isfinite(arr)):
        raise VehicleModelError(f"{name} must be finite")
    if np.any(np.diff(arr) <= 0.0):
        raise VehicleModelError(f"{name} must be strictly ascending, {arr.tolist()} was given")
    return arr


@dataclass(frozen=True, eq=False)
class DamperMap:
    """Resisting force of a controllable damper over velocity and coil current.

    Parameters
    ----------
    velocity_mps : array-like, shape (J,)
        Deflection velocity grid, strictly ascending. [m/s]
    current_a : array-like, shape (I,)
        Coil current grid, strictly ascending. [A]
    force_n : array-like, shape (I, J)
        Resisting force at each (current, velocity); it has the sign of the
        velocity (positive in extension). [N]

    Examples
    --------
    >>> m = DamperMap([-1, 0, 1], [0.5, 1.5], [[-800, 0, 600], [-2400, 0, 1800]])
    >>> float(m.force_n(0.5, 1.0))
    600.0
    """

    velocity_mps: np.ndarray
    current_a: np.ndarray
    force_table_n: np.ndarray

    def __init__(self, velocity_mps: Any, current_a: Any, force_n: Any):
        v = _strictly_ascending("damper.velocity_mps", velocity_mps)
        i = _strictly_ascending("damper.current_a", current_a)
        try:
            f = np.asarray(force_n, dtype=float)
        except (TypeError, ValueError):
            raise VehicleModelError("damper.force_n must be a table of numbers (one row per current)") from None
        if f.shape != (i.size, v.size):
            raise VehicleModelError(
                f"damper.force_n must have one row per current and one column per velocity, "
                f"shape ({i.size}, {v.size}); shape {f.shape} was given"
            )
        if not np.all(np.isfinite(f)):
            raise VehicleModelError("damper.force_n must be finite")
        # A damper only dissipates: its resisting force never opposes the velocity's sign.
        if np.any(f * np.sign(v)[None, :] < 0.0):
            raise VehicleModelError("damper.force_n must have the sign of the velocity (a damper resists motion)")
        if i.size < 1:
            raise VehicleModelError("damper.current_a must not be empty")
        object.__setattr__(self, "velocity_mps", v)
        object.__setattr__(self, "current_a", i)
        object.__setattr__(self, "force_table_n", f)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DamperMap:
        try:
            return cls(data["velocity_mps"], data["current_a"], data["force_n"])
        except KeyError as exc:
            raise VehicleModelError(f"damper.{exc.args[0]} is missing") from None

    def to_dict(self) -> dict:
        return {
            "velocity_mps": self.velocity_mps.tolist(),
            "current_a": self.current_a.tolist(),
            "force_n": self.force_table_n.tolist(),
        }

    def force_n(self, velocity_mps: Any, current_a: Any) -> np.ndarray:
        """Bilinear, clamped lookup of the resisting force. [N]

        Vectorised over equal-shaped (or broadcastable) velocity and current.
        Rows are first interpolated along velocity with ``np.interp`` (which
        clamps at the ends), then blended linearly between the two bracketing
        currents (clamped likewise).

        Speed: arrays go through a compiled loop (``_force_compiled``) doing the
        numpy path's arithmetic operation for operation (equal to the last bit,
        NaN and clamping included; ``tests/estimator/test_c_filters.py``); the numpy path
        (``_force_n_numpy``) is the reference. The compiled loop is several
        times faster on the benchmark's drive (benchmarks/README.md).
        """
        if _COMPILED:
            v = np.asarray(velocity_mps, dtype=float)
            c = np.asarray(current_a, dtype=float)
            if v.shape != c.shape:
                v, c = np.broadcast_arrays(v, c)
            out = np.empty(v.shape)
            _force_compiled(np.ascontiguousarray(v).reshape(-1), np.ascontiguousarray(c).reshape(-1),
                            *self._lookup_tables(), out.reshape(-1))
            return out if out.ndim else out[()]
        return self._force_n_numpy(velocity_mps, current_a)

    def _lookup_tables(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, bool]:
        """Arrays for the compiled lookup, made once per map: grids, table, numpy's row slopes, bracket seed."""
        tabs = self.__dict__.get("_tables")
        if tabs is None:
            vg, f = self.velocity_mps, self.force_table_n
            slopes = np.ascontiguousarray(np.diff(f, axis=1) / np.diff(vg)[None, :])  # as np.interp's
            scale = (vg.size - 1) / (vg[-1] - vg[0])
            # The seed int((v - vg[0]) * scale) is within one interval of the bracket when every grid
            # point lies within a quarter interval of its uniform position; then two branch-free
            # corrections find the bracket. Otherwise the loop searches (slower, same result).
            uniform = bool(np.all(np.abs((vg - vg[0]) * scale - np.arange(vg.size)) < 0.25))
            tabs = (vg, self.current_a, np.ascontiguousarray(f), slopes, float(scale), uniform)
            object.__setattr__(self, "_tables", tabs)
        return tabs

    def _force_n_numpy(self, velocity_mps: Any, current_a: Any) -> np.ndarray:
        """:meth:`force_n` in numpy (the reference the compiled loop reproduces). [N]"""
        v = np.asarray(velocity_mps, dtype=float)
        c = np.asarray(current_a, dtype=float)
        v, c = np.broadcast_arrays(v, c)
        grid_c = self.current_a
        if grid_c.size == 1:
            return np.interp(v, self.velocity_mps, self.force_table_n[0])
        # Clamp the current to the grid: outside it the map is held constant.
        c_clamped = np.clip(c, grid_c[0], grid_c[-1])
        k = np.clip(np.searchsorted(grid_c, c_clamped, side="right") - 1, 0, grid_c.size - 2)
        t = (c_clamped - grid_c[k]) / (grid_c[k + 1] - grid_c[k])
        rows = np.stack([np.interp(v, self.velocity_mps, row) for row in self.force_table_n])
        lo = np.take_along_axis(rows, k[None, ...], axis=0)[0]
        hi = np.take_along_axis(rows, (k + 1)[None, ...], axis=0)[0]
        return lo + t * (hi - lo)

    def nominal_damping_n_s_per_m(self) -> float:
        """Least-squares linear damping coefficient of the whole map. [N s/m]

        The slope through the origin fitted to every table point; the
        observer puts it into its ``A`` matrix (method.md section 2: no poles
        on the imaginary axis) and feeds the remainder ``F - b0 v`` as a known
        input.
        """
        # Typical suspension velocities are below 0.5 m/s; fit there when the grid allows.
        near = np.abs(self.velocity_mps) <= 0.5
        if np.count_nonzero(near & (self.velocity_mps != 0.0)) < 2:
            near = np.ones_like(near)
        v = np.broadcast_to(self.velocity_mps[near], (self.force_table_n.shape[0], int(near.sum())))
        b0 = float(np.sum(v * self.force_table_n[:, near]) / np.sum(v * v))
        return max(b0, 1.0)  # a zero map (all forces 0) still needs some damping in A

    def scaled(self, factor: float) -> DamperMap:
        """The same map with every force multiplied by ``factor`` (for model-error studies)."""
        return DamperMap(self.velocity_mps, self.current_a, self.force_table_n * factor)


def _force_compiled(v, c, vg, cg, table, slopes, scale, uniform, out):
    """``DamperMap._force_n_numpy`` per element, the same operations in the same order (C,
    estimator/_c/filters.c); ``v``, ``c``, ``out`` float64 of one length, the rest from
    ``DamperMap._lookup_tables``.

    Current: clamped, ``k = searchsorted(grid, c, 'right') - 1`` clipped to
    ``[0, I - 2]`` (counted branch-free), ``t = (c - grid[k]) / (grid[k+1] - grid[k])``.
    Velocity: each row as ``np.interp`` does it, ``slope[j] * (v - vg[j]) + f[j]``
    inside (``slope * 0 + f[j]`` is ``f[j]`` on a grid point), the end values
    beyond the grid and at its last point; then ``lo + t * (hi - lo)``.
    NaN in, NaN out. On a uniform grid the bracket is the seed ``int((v - vg[0]) * scale)``
    corrected by at most one step each way (no search).
    """
    _c_filters.damper_force(v, c, vg, cg, table, slopes, float(scale), bool(uniform), out,
                            v.shape[0], cg.shape[0], vg.shape[0])


#: Use the compiled lookup (set False to run the numpy reference path).
_COMPILED = True


@dataclass(frozen=True)
class QuarterCar:
    """One axle's quarter car: masses, stiffnesses and its damper map.

    Parameters
    ----------
    sprung_mass_kg, unsprung_mass_kg : float
        Quarter of the body, and wheel with hub. [kg]
    spring_stiffness_n_per_m, tire_stiffness_n_per_m : float
        Suspension spring and tyre vertical stiffness. [N/m]
    damper : DamperMap
    """

    sprung_mass_kg: float
    unsprung_mass_kg: float
    spring_stiffness_n_per_m: float
    tire_stiffness_n_per_m: float
    damper: DamperMap = field(compare=False)

    def __post_init__(self):
        for name in ("sprung_mass_kg", "unsprung_mass_kg", "spring_stiffness_n_per_m", "tire_stiffness_n_per_m"):
            object.__setattr__(self, name, _as_positive(name, getattr(self, name)))
        if not isinstance(self.damper, DamperMap):
            raise VehicleModelError("damper must be a DamperMap")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, where: str = "axle") -> QuarterCar:
        if not isinstance(data, Mapping):
            raise VehicleModelError(f"{where} must be an object")
        missing = [k for k in ("sprung_mass_kg", "unsprung_mass_kg", "spring_stiffness_n_per_m",
                               "tire_stiffness_n_per_m", "damper") if k not in data]
        if missing:
            raise VehicleModelError(f"{where}: missing {', '.join(missing)}")
        try:
            return cls(
                data["sprung_mass_kg"], data["unsprung_mass_kg"], data["spring_stiffness_n_per_m"],
                data["tire_stiffness_n_per_m"], DamperMap.from_dict(data["damper"]),
            )
        except VehicleModelError as exc:
            raise VehicleModelError(f"{where}: {exc}") from None

    def to_dict(self) -> dict:
        return {
            "sprung_mass_kg": self.sprung_mass_kg,
            "unsprung_mass_kg": self.unsprung_mass_kg,
            "spring_stiffness_n_per_m": self.spring_stiffness_n_per_m,
            "tire_stiffness_n_per_m": self.tire_stiffness_n_per_m,
            "damper": self.damper.to_dict(),
        }

    def perturbed(self, *, mass_factor: float = 1.0, stiffness_factor: float = 1.0,
                  damper_factor: float = 1.0) -> QuarterCar:
        """A car differing from this one by the given factors (for model-error studies)."""
        return replace(
            self,
            sprung_mass_kg=self.sprung_mass_kg * mass_factor,
            unsprung_mass_kg=self.unsprung_mass_kg * mass_factor,
            spring_stiffness_n_per_m=self.spring_stiffness_n_per_m * stiffness_factor,
            tire_stiffness_n_per_m=self.tire_stiffness_n_per_m * stiffness_factor,
            damper=self.damper.scaled(damper_factor),
        )

    def key(self) -> tuple:
        """A hashable identity of the parameters, for caching observers."""
        d = self.damper
        return (self.sprung_mass_kg, self.unsprung_mass_kg, self.spring_stiffness_n_per_m,
                self.tire_stiffness_n_per_m, d.velocity_mps.tobytes(), d.current_a.tobytes(),
                d.force_table_n.tobytes())

    def body_frequency_hz(self) -> float:
        ks, kt = self.spring_stiffness_n_per_m, self.tire_stiffness_n_per_m
        return float(np.sqrt(ks * kt / (ks + kt) / self.sprung_mass_kg) / (2 * np.pi))

    def wheel_hop_frequency_hz(self) -> float:
        return float(np.sqrt((self.spring_stiffness_n_per_m + self.tire_stiffness_n_per_m)
                             / self.unsprung_mass_kg) / (2 * np.pi))


@dataclass(frozen=True)
class VehicleModel:
    """A car model: a quarter car per axle (the body of ``POST /v1/vehicle-models``)."""

    name: str
    front: QuarterCar
    rear: QuarterCar

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> VehicleModel:
        if not isinstance(data, Mapping):
            raise VehicleModelError("a vehicle model must be a JSON object")
        name = data.get("name")
        if not isinstance(name, str) or not name.strip():
            raise VehicleModelError("name must be a non-empty string")
        axles = data.get("axles")
        if not isinstance(axles, Mapping) or "front" not in axles:
            raise VehicleModelError("axles.front is missing")
        unknown = set(axles) - {"front", "rear"}
        if unknown:
            raise VehicleModelError(f"axles: unknown axle(s) {sorted(unknown)}; only front and rear")
        front = QuarterCar.from_dict(axles["front"], where="axles.front")
        rear = QuarterCar.from_dict(axles["rear"], where="axles.rear") if axles.get("rear") is not None else front
        return cls(name=name, front=front, rear=rear)

    def to_dict(self) -> dict:
        return {"name": self.name, "axles": {"front": self.front.to_dict(), "rear": self.rear.to_dict()}}

    def axle(self, which: str) -> QuarterCar:
        if which == "front":
            return self.front
        if which == "rear":
            return self.rear
        raise VehicleModelError(f"axle must be front or rear, {which!r} was given")


def _thesis_damper() -> DamperMap:
    """A CCD map shaped like thesis figure 2.1 (digressive, softer in compression).

    The thesis prints no table; this one is ours, for the thesis car's demo
    and tests: a slope of 2500-7000 N s/m near zero velocity over 0.3-1.8 A.
    """
    v = np.round(np.linspace(-1.5, 1.5, 31), 6)
    currents = np.array([0.3, 0.8, 1.3, 1.8])
    rows = []
    for c in currents:
        c_lin = 2500.0 + 3000.0 * (c - 0.3)  # slope near zero velocity [N s/m]
        v_knee = 0.15  # digressive knee [m/s]
        mag = c_lin * v_knee * np.log1p(np.abs(v) / v_knee)
        asym = np.where(v > 0.0, 1.0, 0.7)  # rebound (extension) stiffer than compression
        rows.append(np.sign(v) * mag * asym)
    return DamperMap(v, currents, np.array(rows))


#: Thesis Table 2.1 quarter car (m_s, m_us, k_s, k_t) with the damper of ``_thesis_damper``.
THESIS_QUARTER_CAR = QuarterCar(608.7, 52.611, 45356.3, 286882.0, _thesis_damper())
