"""Sensors and control: noise, bias, quantisation, the anti-alias front end, the skyhook current.

:class:`SensorSpec` describes the car's sensors and :func:`measure` turns the
compiled loop's true channels into what they log (the anti-aliased
acceleration and deflection get bias, noise and quantisation; current, force
and speed get noise). :class:`ControlLaw` is the damper's current law run
inside the loop (a skyhook [5], or a constant); :func:`antialias_coefficients`
is the front end's filter at the internal rate, :func:`sensor_frontend_response`
its frequency response.

References
----------
.. [5] Karnopp, D., Crosby, M. J. and Harwood, R. A., "Vibration control
   using semi-active force generators", J. Eng. Ind. 96(2), 619-626, 1974.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy import signal

from ._checks import non_negative, positive
from .dynamics import STANDARD_GRAVITY_MPS2, internal_substeps

__all__ = ["SensorSpec", "ControlLaw", "Readings", "measure", "antialias_coefficients", "sensor_frontend_response",
           "ANTIALIAS_MODES"]

#: The anti-alias modes, as the compiled loop numbers them.
ANTIALIAS_MODES = {"none": 0, "butterworth2": 1, "mean": 2}


@dataclass(frozen=True)
class SensorSpec:
    """The car's sensors: noise, bias, quantisation and the anti-alias front end.

    Defaults ("noise on") describe an ordinary production car: a 16-bit MEMS
    accelerometer at +-2 g, a Hall-type ride-height sensor read to 0.05 mm,
    the damper ECU's current measurement, wheel-speed-based speed.

    Parameters
    ----------
    accel_noise_std_mps2 : float, default 0.02
        White noise per sample (about 150 ug/sqrt(Hz) over 250 Hz). [m/s^2]
    accel_bias_mps2 : float, default 0.05
        Constant bias. [m/s^2]
    accel_bias_random_walk_mps2_per_sqrt_s : float, default 0.001
        Bias random walk: its std grows as this times sqrt(t). [m/s^2/sqrt(s)]
    accel_quantum_mps2 : float, default 0.0006
        Resolution (4 g over 2^16 counts). [m/s^2]
    deflection_noise_std_m : float, default 1e-4
        White noise per sample. [m]
    deflection_quantum_m : float, default 5e-5
        Resolution. [m]
    deflection_offset_m : float, default 0
        Ride-height calibration offset. [m]
    current_noise_std_a : float, default 0.01
        White noise on the logged coil current. [A]
    force_noise_std_n : float, default 20
        White noise on a measured damper force (when a batch carries
        ``damper_force_n``). [N]
    speed_noise_std_mps : float, default 0.05
        White noise on the car's per-sample speed. [m/s]
    speed_scale_error : float, default 0
        Relative speed error (tyre radius): 0.01 reads 1 % fast. [-]
    antialias : {"butterworth2", "mean", "none"}
        Low-pass before decimation, run at the internal rate on acceleration
        and deflection: a 2nd-order Butterworth (bilinear, prewarped) at
        ``antialias_cutoff_ratio * fs``; the mean over the sample period
        (an integrating ADC); or point samples.
    antialias_cutoff_ratio : float, default 0.4
        Butterworth corner as a fraction of the sample rate. [-]
    """

    accel_noise_std_mps2: float = 0.02
    accel_bias_mps2: float = 0.05
    accel_bias_random_walk_mps2_per_sqrt_s: float = 0.001
    accel_quantum_mps2: float = 4.0 * STANDARD_GRAVITY_MPS2 / 2 ** 16
    deflection_noise_std_m: float = 1e-4
    deflection_quantum_m: float = 5e-5
    deflection_offset_m: float = 0.0
    current_noise_std_a: float = 0.01
    force_noise_std_n: float = 20.0
    speed_noise_std_mps: float = 0.05
    speed_scale_error: float = 0.0
    antialias: str = "butterworth2"
    antialias_cutoff_ratio: float = 0.4

    def __post_init__(self):
        for name in ("accel_noise_std_mps2", "accel_bias_random_walk_mps2_per_sqrt_s", "accel_quantum_mps2",
                     "deflection_noise_std_m", "deflection_quantum_m", "current_noise_std_a",
                     "force_noise_std_n", "speed_noise_std_mps"):
            non_negative(name, getattr(self, name))
        if self.antialias not in ANTIALIAS_MODES:
            raise ValueError(f"antialias must be one of {sorted(ANTIALIAS_MODES)}, {self.antialias!r} was given")
        if not (0.0 < self.antialias_cutoff_ratio < 0.5):
            raise ValueError(f"antialias_cutoff_ratio must be in (0, 0.5), {self.antialias_cutoff_ratio!r} was given")

    @classmethod
    def noiseless(cls, **overrides) -> SensorSpec:
        """No noise, bias, offset or quantisation; the anti-alias front end kept."""
        zero: dict[str, Any] = dict(
                    accel_noise_std_mps2=0.0, accel_bias_mps2=0.0, accel_bias_random_walk_mps2_per_sqrt_s=0.0,
                    accel_quantum_mps2=0.0, deflection_noise_std_m=0.0, deflection_quantum_m=0.0,
                    deflection_offset_m=0.0, current_noise_std_a=0.0, force_noise_std_n=0.0,
                    speed_noise_std_mps=0.0, speed_scale_error=0.0)
        zero.update(overrides)
        return cls(**zero)

    @classmethod
    def ideal(cls) -> SensorSpec:
        """Noiseless point samples of the truth (no anti-alias filter)."""
        return cls.noiseless(antialias="none")


@dataclass(frozen=True)
class ControlLaw:
    """The damper's current law, run inside the simulation loop.

    ``kind="skyhook"``: a continuous skyhook [5] on the true states, updated
    at ``rate_hz`` and held::

        i = i_min + (i_max - i_min) min(1, |zd_s| / v_sat)   if zd_s v > 0
        i = i_min                                              otherwise

    (the damper can only supply the skyhook force ``-c zd_s`` when it
    resists the relative motion; ``v_sat`` sets how fast it firms up).
    ``kind="constant"``: ``current_a`` throughout. The coil follows the
    command with a first-order lag ``current_time_constant_s``; the coil
    current is what the force map sees and what is logged.

    Parameters
    ----------
    kind : {"skyhook", "constant"}
    current_a : float or None
        The constant current. [A]
    saturation_velocity_mps : float, default 0.1
        ``v_sat``. [m/s]
    rate_hz : float, default 100
        Controller rate (rounded to whole internal steps). [Hz]
    current_time_constant_s : float, default 0.005
        Coil lag (0: instantaneous). [s]
    min_current_a, max_current_a : float or None
        Current range (default: the damper map's grid ends). [A]
    """

    kind: str = "skyhook"
    current_a: float | None = None
    saturation_velocity_mps: float = 0.1
    rate_hz: float = 100.0
    current_time_constant_s: float = 0.005
    min_current_a: float | None = None
    max_current_a: float | None = None

    def __post_init__(self):
        if self.kind not in ("skyhook", "constant"):
            raise ValueError(f"kind must be 'skyhook' or 'constant', {self.kind!r} was given")
        if self.kind == "constant" and self.current_a is None:
            raise ValueError("a constant control law needs current_a")
        positive("saturation_velocity_mps", self.saturation_velocity_mps)
        positive("rate_hz", self.rate_hz)
        non_negative("current_time_constant_s", self.current_time_constant_s)

    @classmethod
    def constant(cls, current_a: float, **kwargs) -> ControlLaw:
        return cls(kind="constant", current_a=float(current_a), **kwargs)

    @classmethod
    def skyhook(cls, **kwargs) -> ControlLaw:
        return cls(kind="skyhook", **kwargs)


def antialias_coefficients(sensor: SensorSpec, fs: float, substeps: int) -> tuple[np.ndarray, np.ndarray]:
    """The front end's biquad (b, a) at the internal rate ``fs * substeps`` (a pass-through unless Butterworth)."""
    if sensor.antialias == "butterworth2":
        b, a = signal.butter(2, sensor.antialias_cutoff_ratio * fs, btype="low", fs=fs * substeps)
        return np.ascontiguousarray(b, dtype=float), np.ascontiguousarray(a, dtype=float)
    return np.array([1.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])


def sensor_frontend_response(frequency_hz: Any, *, sample_rate_hz: float, sensor: SensorSpec,
                             internal_rate_hz: float | None = None) -> np.ndarray:
    """Complex response of the anti-alias front end at ``frequency_hz`` [-].

    What the simulator's sensors do to acceleration and deflection before
    decimation (for checks, and for a chain that wants to model it).
    """
    f = np.asarray(frequency_hz, dtype=float)
    m = internal_substeps(sample_rate_hz, internal_rate_hz)
    fi = sample_rate_hz * m
    w = 2.0 * np.pi * f / fi
    if sensor.antialias == "butterworth2":
        b, a = antialias_coefficients(sensor, sample_rate_hz, m)
        return signal.freqz(b, a, worN=w)[1]
    if sensor.antialias == "mean":
        k = np.arange(m)
        return np.exp(-1j * np.outer(np.atleast_1d(w), k)).mean(axis=1).reshape(f.shape)
    return np.ones_like(f, dtype=complex)


class Readings(NamedTuple):
    """What the car's sensors log, per sample (the measured fields of a drive)."""

    sprung_accel_mps2: np.ndarray
    deflection_m: np.ndarray
    damper_current_a: np.ndarray
    measured_damper_force_n: np.ndarray
    measured_speed_mps: np.ndarray


def measure(sensor: SensorSpec, channels: Mapping[str, np.ndarray], sample_rate_hz: float,
            gen: np.random.Generator) -> Readings:
    """The sensors' readings of the compiled loop's output ``channels`` (``dynamics.CHANNELS``).

    The random draws come from ``gen`` in a fixed order (bias walk, then the
    accelerometer's, deflection's, current's, force's and speed's noise), so a
    drive is the same for the same seed.
    """
    col = channels
    n_out = col["accel_aa"].size
    fs = sample_rate_hz
    s = sensor
    # Accelerometer: front end, then bias (constant + random walk), white noise, quantisation.
    walk = np.concatenate([[0.0], np.cumsum(gen.standard_normal(n_out - 1))]) \
        * s.accel_bias_random_walk_mps2_per_sqrt_s * math.sqrt(1.0 / fs)
    accel = col["accel_aa"] + s.accel_bias_mps2 + walk + s.accel_noise_std_mps2 * gen.standard_normal(n_out)
    defl = col["defl_aa"] + s.deflection_offset_m + s.deflection_noise_std_m * gen.standard_normal(n_out)
    accel = _quantise(accel, s.accel_quantum_mps2)
    defl = _quantise(defl, s.deflection_quantum_m)
    current = col["current"] + s.current_noise_std_a * gen.standard_normal(n_out)
    force_meas = col["force"] + s.force_noise_std_n * gen.standard_normal(n_out)
    speed_meas = col["speed"] * (1.0 + s.speed_scale_error) + s.speed_noise_std_mps * gen.standard_normal(n_out)
    speed_meas = np.where(col["speed"] == 0.0, 0.0, speed_meas)  # wheel speed reads exactly 0 at rest
    return Readings(accel, defl, current, force_meas, speed_meas)


def _quantise(x: np.ndarray, quantum: float) -> np.ndarray:
    return x if quantum <= 0.0 else np.round(x / quantum) * quantum
