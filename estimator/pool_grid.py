"""The pooling grid: the spatial-frequency bin edges every window's PSD is pooled on.

A module of its own (numpy only) so that the service, which pools windows into
segments and publishes the grid (``GET /v1/estimator``), reads it without
importing the processing chain (:mod:`estimator.windows`, which pools on it).

``POOL_GRID_EDGES`` spans ISO 8608's band 0.011-2.83 cycles/m
(``estimator.iso8608.ISO8608_BAND_CYCLES_PER_M``) in sixth-octave bins. [cycles/m]
"""

from __future__ import annotations

import numpy as np

__all__ = ["POOL_GRID_EDGES"]

#: Fixed log-spaced spatial-frequency grid on which windows report their PSD for
#: pooling across passes: 6 bins per octave over ISO 8608's band. [cycles/m]
POOL_GRID_EDGES = np.geomspace(0.011, 2.83, round(6 * np.log2(2.83 / 0.011)) + 1)
