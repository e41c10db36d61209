"""Strict JSON for everything digloop prints or writes (``--json``, ``summary.json``, run-log
metadata): a figure a run did not produce (NaN) or an unbounded one (±inf) is ``null``, so
that any JSON parser reads the output (Python's ``json`` would otherwise write ``NaN`` and
``Infinity``, which are not JSON). Imports nothing beyond the standard library.
"""

from __future__ import annotations

import json
import math
from pathlib import PurePath


def strict_json(v: object) -> object:
    """``v`` with every non-finite float as None, tuples as lists, paths as strings and numpy
    scalars as Python numbers (dicts, lists and tuples are walked), ready for
    ``json.dumps(..., allow_nan=False)``."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: strict_json(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [strict_json(x) for x in v]
    if isinstance(v, PurePath):
        return str(v)
    if type(v).__module__ == "numpy" and hasattr(v, "item"):  # a numpy scalar, without importing numpy
        return strict_json(v.item())
    return v


def dumps(v: object, **kw) -> str:
    """``json.dumps`` of `strict_json` (``v``), refusing anything that is not strict JSON."""
    return json.dumps(strict_json(v), allow_nan=False, **kw)


__all__ = ["dumps", "strict_json"]
