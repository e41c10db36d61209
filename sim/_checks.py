"""Validation of the simulator's settings, shared by its modules (errors name the field)."""

from __future__ import annotations

import math


def number(name: str, value: object) -> float:
    """``value`` as a float; ValueError naming ``name`` unless it is a real number (not a bool)
    and not NaN (±inf passes)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}: must be a number, got {value!r}")
    if math.isnan(value):
        raise ValueError(f"{name}: must not be NaN")
    return float(value)


def finite(name: str, value: object, *, minimum: float | None = None, strict: bool = False) -> float:
    """``value`` as a float; ValueError naming ``name`` unless it is a finite number ≥
    ``minimum`` (> with ``strict``)."""
    x = number(name, value)
    if not math.isfinite(x):
        raise ValueError(f"{name}: must be finite, got {value!r}")
    if minimum is not None:
        if strict and not x > minimum:
            raise ValueError(f"{name}: must be > {minimum:g}, got {value!r}")
        if not strict and not x >= minimum:
            raise ValueError(f"{name}: must be ≥ {minimum:g}, got {value!r}")
    return x


def real_number(name: str, value: object, *, allow_inf: bool = False) -> float:
    """``value`` as a float; ValueError naming ``name`` unless it is a real number (not a bool),
    not NaN, and finite unless ``allow_inf`` (the rule of a scenario's numbers)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"{name}: must be a number, got {value!r}")
    if math.isnan(value) or (not allow_inf and math.isinf(value)):
        raise ValueError(f"{name}: must be finite, got {value!r}")
    return float(value)


def check_bounds(name: str, x: float, *, gt: float | None = None, ge: float | None = None,
                 lt: float | None = None) -> None:
    """ValueError naming ``name`` unless ``x`` > ``gt``, ≥ ``ge`` and < ``lt`` (those given)."""
    if gt is not None and not x > gt:
        raise ValueError(f"{name}: must be > {gt:g}, got {x!r}")
    if ge is not None and not x >= ge:
        raise ValueError(f"{name}: must be ≥ {ge:g}, got {x!r}")
    if lt is not None and not x < lt:
        raise ValueError(f"{name}: must be < {lt:g}, got {x!r}")
