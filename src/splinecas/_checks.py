"""Argument checks shared by the public boundaries (messages start with the argument's name)."""

from __future__ import annotations

import math
import numbers
from typing import Any


def real_number(name: str, value: Any, *, positive: bool = False,
                non_negative: bool = False) -> float:
    """``value`` as a float if it is a finite real number (bool excluded), else ValueError."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not math.isfinite(value):
        raise ValueError(f"{name}: expected a finite number, got {value!r}")
    if positive and not value > 0:
        raise ValueError(f"{name}: expected a positive number, got {value!r}")
    if non_negative and not value >= 0:
        raise ValueError(f"{name}: expected a non-negative number, got {value!r}")
    return float(value)
