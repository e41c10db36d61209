"""Validation of configuration fields, shared by the controller's configs (errors name the field)."""

from __future__ import annotations

import math


def finite_triple(name: str, v: object, lo: float = -math.inf, strict: bool = False) -> None:
    """Raise ValueError naming ``name`` unless ``v`` is a tuple of 3 finite numbers ≥ ``lo``
    (> ``lo`` with ``strict``)."""
    ok = isinstance(v, tuple) and len(v) == 3 and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) and (x > lo if strict else x >= lo)
        for x in v
    )
    if not ok:
        bound = f" {'>' if strict else '>='} {lo:g}" if lo > -math.inf else ""
        raise ValueError(f"{name}: expected a tuple of 3 finite numbers{bound}, got {v!r}")


def positive(name: str, v: object, strict: bool = True) -> None:
    """Raise ValueError naming ``name`` unless ``v`` is a finite number > 0 (≥ 0 without
    ``strict``); bools are not numbers."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (v <= 0.0 if strict else v < 0.0):
        raise ValueError(f"{name}: must be a finite number {'>' if strict else '>='} 0, got {v!r}")
