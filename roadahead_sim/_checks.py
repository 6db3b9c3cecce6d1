"""Argument checks shared by the simulator's modules (their messages name the argument)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["as_rng", "non_negative", "positive"]


def as_rng(rng: Any) -> np.random.Generator:
    """A Generator from a Generator, a seed, or None (fresh entropy)."""
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(rng)


def positive(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, {value!r} was given") from None
    if not math.isfinite(x) or x <= 0.0:
        raise ValueError(f"{name} must be positive and finite, {value!r} was given")
    return x


def non_negative(name: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, {value!r} was given") from None
    if not math.isfinite(x) or x < 0.0:
        raise ValueError(f"{name} must be non-negative and finite, {value!r} was given")
    return x
