"""Argument checks shared by the estimator's modules and the simulator.

Each raises the caller's own error class (a ``ValueError``) with a message that names the argument,
so that a bad input reads the same wherever it is refused.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["non_negative_float", "positive_float"]


def positive_float(name: str, value: Any, error: type[ValueError] = ValueError) -> float:
    """``value`` as a float, or ``error`` unless it is a finite number above 0."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise error(f"{name} must be a number, {value!r} was given") from None
    if not math.isfinite(x) or x <= 0.0:
        raise error(f"{name} must be positive and finite, {value!r} was given")
    return x


def non_negative_float(name: str, value: Any, error: type[ValueError] = ValueError) -> float:
    """``value`` as a float, or ``error`` unless it is a finite number of 0 or more."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise error(f"{name} must be a number, {value!r} was given") from None
    if not math.isfinite(x) or x < 0.0:
        raise error(f"{name} must be non-negative and finite, {value!r} was given")
    return x
