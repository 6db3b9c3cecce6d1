"""The inputs the estimator supports, for every module that checks them.

It imports nothing, so that the service's v1 contract (``app.contract.constants``) takes the sample
rate range from here without bringing numpy along, and every reader of a rate refuses the same ones.
"""

from __future__ import annotations

from typing import Final

#: The sample rates the estimator's chains are made for, inclusive. [Hz]
SAMPLE_RATE_RANGE_HZ: Final = (50.0, 5000.0)
