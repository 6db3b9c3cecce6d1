"""Argument checks shared by the simulator's modules (their messages name the argument)."""

from __future__ import annotations

from typing import Any

import numpy as np

# The estimator's checks, raising ValueError (the simulator has no error class of its own).
from estimator._checks import non_negative_float as non_negative
from estimator._checks import positive_float as positive

__all__ = ["as_rng", "non_negative", "positive"]


def as_rng(rng: Any) -> np.random.Generator:
    """A Generator from a Generator, a seed, or None (fresh entropy)."""
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(rng)
