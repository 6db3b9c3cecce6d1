"""Transient failures of a batch: when to try again, and when to give up.

A transient failure (``app.db.transient_cause``: a timeout, a lost connection, a full or read-only
database, a worker lost mid-batch) puts the batch back in the queue with a time before which it is
not claimed; after ``max_attempts`` attempts it ends ``failed``, saying so. Anything else (the data,
the model, a bug) fails the batch at once.

The delay doubles with each attempt up to a cap, and is drawn between half of that and all of it
("equal jitter", M. Brooker, *Exponential Backoff And Jitter*, AWS Architecture Blog, 2015): batches
that failed together (a CPU-starved burst) do not come back together.
"""

from __future__ import annotations

import random

_RNG = random.Random()


def retry_delay_s(*, attempts: int, base_s: float, max_s: float, rng: random.Random = _RNG) -> float:
    """Seconds to wait after the ``attempts``-th attempt failed transiently (``attempts`` >= 1) [s].

    ``d = min(max_s, base_s * 2**(attempts - 1))``, drawn uniformly in ``[d / 2, d]``.

    >>> 2.5 <= retry_delay_s(attempts=1, base_s=5.0, max_s=600.0) <= 5.0
    True
    """
    d = min(max_s, base_s * 2.0 ** max(0, min(attempts - 1, 60)))  # 2**60: past any cap, no float overflow
    return d / 2 + rng.uniform(0.0, d / 2)


def gave_up_message(*, cause: str, attempts: int, error: str) -> str:
    """The ``error`` of a batch that failed transiently ``attempts`` times in a row."""
    return f"transient failure ({cause}), gave up after {attempts} attempt(s): {error}"
