"""A drive, fed whole or in chunks, cut into ~100 m windows, each classed: :func:`process_drive`.

The chain per corner (method.md sections 1-5)::

    sensors --(RoadChain: observer + rebuild, time domain)--> z_r_hat(t)
            --(SpatialResampler, 5 cm grid; stopped/slow samples invalid)--> z_r_hat(x)
            --(thesis moving-average FIR)--> windows of 100 m every 50 m
            --(Welch, Hamming 50 %; divided by the chain's response)--> Gd(n)
            --> ISO 8608 (w = 2 fit, free fit, octave bands), IRI (ASTM E1926)

The streaming part (filter states, distance, the spatial tail between chunks) is
:class:`estimator.trip.TripProcessor`; the windows, their spectrum correction and
their classes are :mod:`estimator.windows`. This module composes them for a drive
held whole.

References
----------
.. [1] Madhusudhana (MSc thesis, Chalmers University of Technology), sections 3.1-3.2.
.. [2] ISO 8608:2016. [3] ASTM E1926-08, Sayers et al. (1986).
"""

from __future__ import annotations

import numpy as np

from .trip import DriveResult, ProcessingConfig, TripProcessor
from .vehicle import QuarterCar

__all__ = ["process_drive"]


def process_drive(car: QuarterCar, sample_rate_hz: float, *, sprung_accel_mps2, deflection_m, speed_mps,
                  damper_current_a=None, damper_force_n=None, lat=None, lon=None, heading_deg=None,
                  config: ProcessingConfig | None = None, observer: str = "hinf",
                  chunk_samples: int | None = None, progress=None) -> DriveResult:
    """Process a whole drive (optionally in chunks of ``chunk_samples``, e.g. for progress)."""
    tp = TripProcessor(car, sample_rate_hz, config, observer=observer,
                       force_measured=damper_force_n is not None)
    n = len(sprung_accel_mps2)
    step = chunk_samples or n
    for i in range(0, n, step):
        sl = slice(i, min(i + step, n))

        def pick(x, sl=sl):  # sl bound now (the function is used within this iteration only)
            return None if x is None else np.asarray(x)[sl]
        tp.feed(sprung_accel_mps2=pick(sprung_accel_mps2), deflection_m=pick(deflection_m),
                speed_mps=pick(speed_mps), damper_current_a=pick(damper_current_a),
                damper_force_n=pick(damper_force_n), lat=pick(lat), lon=pick(lon),
                heading_deg=pick(heading_deg))
        if progress is not None:
            progress(sl.stop - sl.start)
    return tp.finish()
