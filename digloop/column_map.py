"""A column map for ``digloop estimate --columns MAP.toml``: which column of a log holds which
signal, in which unit, so that a machine's own log is estimated without renaming its columns.

A map is a TOML file with one table per signal it maps; a signal it does not map keeps its
standard column name (`digloop.offline`'s module docstring)::

    [time]
    column = "t"
    unit = "ms"
    [boom_cap]
    column = "P_boom_head"
    unit = "bar"
    [boom_length]
    column = "boom_stroke"
    unit = "mm"
    offset = 1850.0     # added after the scale, in the column's unit (a stroke sensor's zero)

Each table has ``column`` (the column's name in the log) and ``unit``, both required, and
optionally ``scale`` (a finite non-zero number, default 1) and ``offset`` (a finite number,
default 0): the signal is ``(scale · value + offset)`` in ``unit``, converted to SI once, after
reading (`Conversion.apply`). The signals (`SIGNALS`) and their units (`UNITS`):

===============================================  ===========================================
signal                                           units
===============================================  ===========================================
``time``                                         s, ms
``boom_length``, ``stick_length``,               m, mm (ram pin-to-pin lengths)
``bucket_length``
``boom_angle``, ``stick_angle``,                 rad, deg (what the joints' angle sensors read,
``bucket_angle``, ``house_angle``                on a machine whose file has ``[angle_sensors]``)
``boom_cap``, ``boom_rod``, ``stick_cap`` …      Pa, kPa, bar, MPa, psi (gauge) — or V, mV:
``bucket_rod``                                   transducer outputs, converted with the
                                                 machine's ``[sensors]`` calibration
``payload``                                      kg, t
===============================================  ===========================================

The six pressures of one log are all pressures or all transducer outputs: the pressures the
map leaves out are read from their standard columns of the same kind (``*_pa`` or ``*_v``).
An angle's ``offset`` is the log's own zero, in its unit; the sensor's mounting offset is the
machine file's (`kinematics.AngleSensors`), applied after it.
Loading a map reads at most `MAX_MAP_BYTES` and parses it with `tomllib` (data only: nothing in
it runs). Every problem is a `ColumnMapError` naming the file, the table and the key.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np

from kinematics.machine import TextFileError, read_toml_file

#: Largest map file, bytes (a map of every signal is well under 2 kB).
MAX_MAP_BYTES = 64 * 1024

_JOINTS = ("boom", "stick", "bucket")
#: The signals a map may name, in log order, and each one's kind.
SIGNALS: dict[str, str] = {
    "time": "time",
    **{f"{j}_length": "length" for j in _JOINTS},
    **{f"{j}_angle": "angle" for j in _JOINTS + ("house",)},
    **{f"{j}_{side}": "pressure" for side in ("cap", "rod") for j in _JOINTS},
    "payload": "mass",
}
#: The units of each kind of signal, and the factor to SI (or to volts, for ``voltage``).
UNITS: dict[str, dict[str, float]] = {
    "time": {"s": 1.0, "ms": 1e-3},
    "length": {"m": 1.0, "mm": 1e-3},
    "angle": {"rad": 1.0, "deg": math.pi / 180.0},
    "pressure": {"Pa": 1.0, "kPa": 1e3, "bar": 1e5, "MPa": 1e6, "psi": 6894.757293168361},  # psi: lbf/in²
    "voltage": {"V": 1.0, "mV": 1e-3},
    "mass": {"kg": 1.0, "t": 1e3},
}
_KEYS = ("column", "unit", "scale", "offset")


class ColumnMapError(ValueError):
    """A column map that cannot be used; the message names the file, the table and the key."""


class Conversion(NamedTuple):
    """One mapped signal: its column, its unit, and the conversion of the column to SI (volts
    for a transducer output)."""

    column: str
    unit: str
    kind: str  # a key of UNITS
    scale: float
    offset: float

    def apply(self, values: np.ndarray) -> np.ndarray:
        """``values`` (the column as read) in SI: ``(scale · values + offset) · factor``.

        Parameters
        ----------
        values : numpy.ndarray
            The column, in its unit (NaN stays NaN).
        """
        factor = UNITS[self.kind][self.unit]
        if self.scale == 1.0 and self.offset == 0.0 and factor == 1.0:
            return values
        return (values * self.scale + self.offset) * factor


class ColumnMap(NamedTuple):
    """A loaded map (`load_column_map`): ``signals`` maps a signal of `SIGNALS` to its
    `Conversion`; ``path`` is the file, for messages."""

    path: str
    signals: dict[str, Conversion]

    def pressure_kind(self) -> str | None:
        """"Pa" if the map's pressures are pressures, "V" if transducer outputs, None if it
        maps none."""
        kinds = {c.kind for s, c in self.signals.items() if SIGNALS[s] == "pressure"}
        return None if not kinds else ("V" if kinds == {"voltage"} else "Pa")


def _number(path: str, signal: str, key: str, value, default: float) -> float:
    """A table's finite number (``default`` if absent)."""
    if value is None:
        return default
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ColumnMapError(f"{path}: [{signal}] {key}: must be a finite number, got {value!r}")
    return float(value)


def _conversion(path: str, signal: str, table) -> Conversion:
    """One table of the map, checked."""
    if not isinstance(table, dict):
        raise ColumnMapError(f"{path}: {signal}: must be a table ([{signal}] with column and unit), got {table!r}")
    for key in table:
        if key not in _KEYS:
            raise ColumnMapError(f"{path}: [{signal}] {key}: unknown key (the keys: {', '.join(_KEYS)})")
    for key in ("column", "unit"):
        if key not in table:
            raise ColumnMapError(f"{path}: [{signal}] {key}: missing (a mapped signal needs column and unit)")
        if not isinstance(table[key], str) or not table[key]:
            raise ColumnMapError(f"{path}: [{signal}] {key}: must be a non-empty string, got {table[key]!r}")
    unit, kind = table["unit"], SIGNALS[signal]
    kinds = ("pressure", "voltage") if kind == "pressure" else (kind,)
    found = next((k for k in kinds if unit in UNITS[k]), None)
    if found is None:
        known = sorted({u for units in UNITS.values() for u in units})
        what = "unknown unit" if unit not in known else "a unit of the wrong kind"
        allowed = ", ".join(u for k in kinds for u in UNITS[k])
        raise ColumnMapError(f"{path}: [{signal}] unit: {what} {unit!r} (for {signal}: {allowed})")
    scale = _number(path, signal, "scale", table.get("scale"), 1.0)
    if scale == 0.0:
        raise ColumnMapError(f"{path}: [{signal}] scale: must be a finite non-zero number, got {table['scale']!r}")
    return Conversion(table["column"], unit, found, scale, _number(path, signal, "offset", table.get("offset"), 0.0))


def parse_column_map(data: dict, path: str = "<column map>") -> ColumnMap:
    """A column map from its parsed TOML table, checked.

    Parameters
    ----------
    data : dict
        What ``tomllib`` returned.
    path : str
        The file, for messages.

    Raises
    ------
    ColumnMapError
        An unknown signal or key, a missing column or unit, an unknown unit or one of the wrong
        kind for its signal, a scale that is not a finite non-zero number, an offset that is
        not finite, two signals on one column, or pressures and transducer outputs mixed.
    """
    signals: dict[str, Conversion] = {}
    for signal, table in data.items():
        if signal not in SIGNALS:
            raise ColumnMapError(f"{path}: [{signal}]: unknown signal (the signals: {', '.join(SIGNALS)})")
        signals[signal] = _conversion(path, signal, table)
    owner: dict[str, str] = {}
    for signal, c in signals.items():
        if c.column in owner:
            raise ColumnMapError(f"{path}: [{signal}] column: {c.column!r} is already the column of [{owner[c.column]}]"
                                 " (one column holds one signal)")
        owner[c.column] = signal
    kinds = {c.kind for s, c in signals.items() if SIGNALS[s] == "pressure"}
    if len(kinds) > 1:
        first = {k: next(s for s, c in signals.items() if c.kind == k) for k in kinds}
        raise ColumnMapError(f"{path}: [{first['voltage']}] unit: the pressures of one log are all pressures or all "
                             f"transducer outputs, and [{first['pressure']}] is a pressure")
    return ColumnMap(path, {s: signals[s] for s in SIGNALS if s in signals})


def load_column_map(path: str | os.PathLike) -> ColumnMap:
    """Read and check a column map file (the module docstring).

    Parameters
    ----------
    path : str or path-like
        The TOML file.

    Raises
    ------
    ColumnMapError
        If the file cannot be read, is larger than `MAX_MAP_BYTES`, is not UTF-8 TOML, or
        `parse_column_map` refuses it.
    """
    try:
        data = read_toml_file(path, MAX_MAP_BYTES, "column map")
    except TextFileError as e:
        raise ColumnMapError(f"{path}: {e}") from None
    return parse_column_map(data, str(Path(path)))


__all__ = ["MAX_MAP_BYTES", "SIGNALS", "UNITS", "ColumnMap", "ColumnMapError", "Conversion", "load_column_map",
           "parse_column_map"]
