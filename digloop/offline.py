"""``digloop estimate``: the digging force of a recorded log, offline (seed 000's use of the method).

A log is a table with one row per sample, CSV (a header line, then data rows) or Parquet,
chosen by the file's suffix (``.csv`` / ``.parquet``). Columns (extra columns are ignored):

=========================================  ====  ==========================================
column                                     unit
=========================================  ====  ==========================================
``time_s``                                 s     required; finite and strictly increasing
``boom_length_m``, ``stick_length_m``,     m     required; ram pin-to-pin lengths (strokes) …
``bucket_length_m``
``boom_angle_rad``, ``stick_angle_rad``,   rad   … or, for a machine whose joints are sensed as
``bucket_angle_rad``, ``house_angle_rad``        link angles (``[angle_sensors]``), what its
                                                 angle sensors read (the house's where it has
                                                 one)
``boom_cap_pa``, ``boom_rod_pa``,          Pa    chamber pressures (gauge), all six …
``stick_cap_pa`` … ``bucket_rod_pa``
``boom_cap_v``, ``boom_rod_v``,            V     … or the transducer outputs, all six,
``stick_cap_v`` … ``bucket_rod_v``               converted with the machine's ``[sensors]``
                                                 calibration (`Machine.cap_cal`/``rod_cal``)
``payload_kg``                             kg    optional (default 0), at the bucket's CoG
=========================================  ====  ==========================================

A machine with angle sensors has its log's angle columns read when the log has one (or the
column map maps one), or lacks a stroke; each row's angles become the ram lengths the linkage
has there (`kinematics.batch.ram_lengths_from_angles`: the sensors' mounting offsets off, each
joint angle a difference of two pitches, the bucket's by the four-bar), and the estimate goes
on from those lengths as from strokes. A row whose angles are missing or out of the linkage's
reach has no estimate.

Every name may also carry the prefix ``meas_`` (``meas_boom_cap_v``, ``meas_boom_length_m``, …),
as a run log of the simulator records the raw `controller.types.Measurement`; the plain name
wins when both are present, and the Pa columns win over the volt columns. An empty cell (or
null, ``nan``) in a stroke, pressure or payload column is a missing sample (see below). A log
with other names or units is read through a column map (`digloop.column_map`, ``digloop
estimate --columns MAP.toml``): the signals it maps are at its columns, converted to the units
above once after reading; the others keep these names.

For each sample the output (`OUTPUT_COLUMNS`, CSV or Parquet by the output's suffix) holds the
joint angles, the tool-point pose, the wrench on the bucket (gravity and payload included; by
virtual work, as `kinematics.batch.wrench_from_sensors`), the digging force P and its angle γ
to the path tangent (seed 000 eq. 19–25) and the force at every pin (the equilibrium of every
body, seed 000 eq. 26, as `kinematics.batch.joint_reactions`), all from one pass of
`kinematics.batch.chain_from_sensors`. The path tangent is the direction of the tool point's
motion, from a central difference of (x, y) over time (one-sided at the ends and beside a NaN
row); γ is NaN where the tool point moves slower than `MIN_SPEED_MPS` (1 mm/s: no direction of
travel), while P, the magnitude, is still given. A row whose strokes the linkage cannot
assemble (or with a stroke missing) is NaN in every column but ``time_s``, never an exception;
a missing pressure or payload makes NaN the forces that depend on it (the wrench, P, γ and
most pin forces).

Problems with a log raise `LogError` naming the file, the column and the row: the 1-based data
row of a CSV (the line after the header is data row 1) or the 0-based row index of a Parquet
file. The output is written atomically (a temporary file in the same directory, fsync,
`os.replace`): after an error nothing is at the output path that was not there before, and no
temporary file is left.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import NamedTuple

import numpy as np

import kinematics as K
from envelope.store import atomic_write
from kinematics import batch

from .column_map import SIGNALS, ColumnMap, ColumnMapError, load_column_map

#: Below this tool-point speed, m/s, the path has no tangent and γ is NaN.
MIN_SPEED_MPS = 1e-3
#: Most rows `read_log` reads (83 min at 1 kHz; its columns take ≈ 0.6 GB in memory). A Parquet
#: file's row count is checked in its metadata before anything is read (a constant column
#: compresses to nothing), a CSV's after it is read, and a CSV larger than `MAX_CSV_BYTES` is
#: refused by its size.
MAX_LOG_ROWS = 5_000_000
#: Largest CSV log `read_log` reads, bytes (≈ 200 bytes a row at `MAX_LOG_ROWS`).
MAX_CSV_BYTES = 1 << 30

_PIN_FIELDS = batch.JointReactionArrays._fields[1:]

#: The output's columns and their units, in file order (also the Parquet fields' ``unit``).
OUTPUT_COLUMNS: dict[str, str] = {
    "time_s": "s",
    "q1_rad": "rad",
    "q2_rad": "rad",
    "q3_rad": "rad",
    "x_m": "m",
    "y_m": "m",
    "phi_rad": "rad",
    "fx_n": "N",
    "fy_n": "N",
    "mz_nm": "N·m",
    "p_n": "N",
    "gamma_rad": "rad",
    **{f"{pin}_{axis}_n": "N" for pin in _PIN_FIELDS for axis in ("x", "y")},
}

_JOINTS = ("boom", "stick", "bucket")
_STROKES = tuple(f"{j}_length_m" for j in _JOINTS)
_ANGLES = tuple(f"{j}_angle_rad" for j in _JOINTS)
_HOUSE = "house_angle_rad"
_PRESSURES = {
    "Pa": (tuple(f"{j}_cap_pa" for j in _JOINTS), tuple(f"{j}_rod_pa" for j in _JOINTS)),
    "V": (tuple(f"{j}_cap_v" for j in _JOINTS), tuple(f"{j}_rod_v" for j in _JOINTS)),
}
_PREFIX = "meas_"
_FORMATS = (".csv", ".parquet")


class LogError(ValueError):
    """A log cannot be read or estimated, or the output cannot be written; the message names
    the file and, where one is at fault, the column and the row."""


class Log(NamedTuple):
    """The columns of a log that the estimate reads, checked (`read_log`).

    ``time_s`` has shape (N,); ``lengths_m``, ``cap`` and ``rod`` (N, 3), ordered boom, stick,
    bucket; ``cap``/``rod`` are in ``pressure_unit`` ("Pa" or "V", as recorded);
    ``payload_kg`` has shape (N,) (zeros without the column). A log of link angles has them
    in ``angles_rad`` (N, 3) and, with a house sensor, ``house_angle_rad`` (N,), as read (in
    rad); its ``lengths_m`` are the ram lengths at those angles
    (`kinematics.batch.ram_lengths_from_angles`, NaN where not reached).
    """

    time_s: np.ndarray
    lengths_m: np.ndarray
    cap: np.ndarray
    rod: np.ndarray
    pressure_unit: str
    payload_kg: np.ndarray
    angles_rad: np.ndarray | None = None
    house_angle_rad: np.ndarray | None = None


# ---------------------------------------------------------------------------------------------
# Reading


def _suffix(path: Path, what: str) -> str:
    suffix = path.suffix.lower()
    if suffix not in _FORMATS:
        raise LogError(f"{path}: unknown {what} format {path.suffix or '(no suffix)'!r} (expected .csv or .parquet)")
    return suffix


def _where(suffix: str, i: int) -> str:
    return f"data row {i + 1}" if suffix == ".csv" else f"row index {i}"


def _signal(column: str) -> str:
    """The signal (`digloop.column_map.SIGNALS`) of a standard column: ``boom_cap_pa`` → ``boom_cap``."""
    return "payload" if column == "payload_kg" else ("time" if column == "time_s" else column.rsplit("_", 1)[0])


def _resolve(path: Path, names: list[str], cmap: ColumnMap | None = None,
             machine: K.Machine | None = None) -> tuple[dict[str, str], str, tuple[str, ...]]:
    """Standard column → the name in the file, the pressure unit, and the joints' columns (the
    strokes, or the link angles: `_joint_columns`); LogError naming every missing column at
    once. A signal ``cmap`` maps is at its column, and its kind fixes the pressure unit."""
    present = set(names)
    mapped = {} if cmap is None else cmap.signals

    def find(c: str) -> str | None:
        if _signal(c) in mapped:
            return mapped[_signal(c)].column if mapped[_signal(c)].column in present else None
        return c if c in present else (_PREFIX + c if _PREFIX + c in present else None)

    def listed(c: str) -> str:
        if _signal(c) in mapped:
            return f"{mapped[_signal(c)].column!r} ([{_signal(c)}] column of {cmap.path})"  # type: ignore[union-attr]
        return f"{c!r} (or {_PREFIX + c!r})"

    joints, joints_why = _joint_columns(find, cmap, machine)
    missing = [c for c in ("time_s",) + joints if find(c) is None]
    kind = None if cmap is None else cmap.pressure_kind()
    sets = {unit: cap + rod for unit, (cap, rod) in _PRESSURES.items() if kind in (None, unit)}
    complete = [unit for unit in sets if all(find(c) is not None for c in sets[unit])]
    unit = complete[0] if complete else max(sets, key=lambda u: sum(find(c) is not None for c in sets[u]))  # "Pa" on a tie
    pressures = [] if complete else [c for c in sets[unit] if find(c) is None]
    payload = ["payload_kg"] if "payload" in mapped and find("payload_kg") is None else []
    if missing or pressures or payload:
        why = joints_why if any(c in joints[:3] or c == _HOUSE for c in missing) else ""
        if pressures:
            why = ": the pressures need all six *_pa columns or all six *_v columns" if kind is None else \
                f": the pressures not in {cmap.path} need their *_{unit.lower()} columns"  # type: ignore[union-attr]
        names_ = missing + pressures + payload
        raise LogError(f"{path}: missing column{'s' if len(names_) > 1 else ''} {', '.join(map(listed, names_))}{why}")
    use = {c: find(c) for c in ("time_s",) + joints + sets[unit]}
    if find("payload_kg") is not None:
        use["payload_kg"] = find("payload_kg")
    if cmap is not None:
        _one_signal_a_column(use, mapped, cmap.path)
    return use, unit, joints  # type: ignore[return-value]


def _joint_columns(find, cmap: ColumnMap | None, machine: K.Machine | None) -> tuple[tuple[str, ...], str]:
    """The joints' columns and what to add to a missing one's error: the link angles (and the
    house's, with a house sensor) where the machine has angle sensors and the log has an angle
    column, the map maps one, or the log lacks a stroke; the strokes otherwise. LogError for a
    mapped angle the machine has no sensor for."""
    sensors = None if machine is None else machine.angle_sensors
    mapped = [] if cmap is None else [s for s in cmap.signals if SIGNALS[s] == "angle"]
    for s in mapped:
        if sensors is None or (s == "house_angle" and sensors.house_offset_rad is None):
            what = ("its joints by strokes (its file has no [angle_sensors])" if sensors is None
                    else "no house angle (its file has no [angle_sensors.house])")
            name = "the default machine" if machine is None else f"machine {machine.name!r}"
            raise LogError(f"{cmap.path}: [{s}]: {name} senses {what}")  # type: ignore[union-attr]
    if sensors is None:
        return _STROKES, ""
    angles = _ANGLES + ((_HOUSE,) if sensors.house_offset_rad is not None else ())
    if mapped or any(find(c) is not None for c in angles) or any(find(c) is None for c in _STROKES):
        return angles, f": machine {machine.name!r} senses its joints as link angles ([angle_sensors])"  # type: ignore[union-attr]
    return _STROKES, ""


def _one_signal_a_column(use: dict, mapped: dict, map_path: str) -> None:
    """LogError if a mapped column is also the standard column of a signal the map leaves out."""
    for c, name in use.items():
        for s, conv in mapped.items():
            if conv.column == name and _signal(c) != s:
                raise LogError(f"{map_path}: [{s}] column: {name!r} is also the column of {_signal(c)} (its standard "
                               f"name); map {_signal(c)} to its own column")


def _first_text(path: Path, suffix: str, column: str, values: list, null_values) -> LogError | None:
    """The error for the first value of ``values`` (strings or None) that is not a number."""
    for i, v in enumerate(values):
        if v is None or v.strip() in null_values:
            continue
        try:
            float(v)
        except ValueError:
            return LogError(f"{path}: column {column!r}, {_where(suffix, i)}: {v!r} is not a number")
    return None


def _read_csv(path: Path, use: dict[str, str]):
    import pyarrow as pa
    from pyarrow import csv as pacsv

    names = sorted(set(use.values()))
    try:
        return pacsv.read_csv(path, convert_options=pacsv.ConvertOptions(
            include_columns=names, column_types={n: pa.float64() for n in names}))
    except pa.ArrowInvalid as e:
        # pyarrow names neither the row nor (reliably) the column: find them (the slow path)
        try:
            text = pacsv.read_csv(path, convert_options=pacsv.ConvertOptions(
                include_columns=names, column_types={n: pa.string() for n in names}, strings_can_be_null=True))
        except pa.ArrowInvalid:
            raise LogError(f"{path}: not a readable CSV file ({e})") from None
        nulls = set(pacsv.ConvertOptions().null_values)
        for n in names:
            err = _first_text(path, ".csv", n, text.column(n).to_pylist(), nulls)
            if err is not None:
                raise err from None
        raise LogError(f"{path}: not a readable CSV file ({e})") from None


def _read_parquet(path: Path, cmap: ColumnMap | None, machine: K.Machine | None):
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        pf = pq.ParquetFile(path)
        if pf.metadata.num_rows > MAX_LOG_ROWS:
            raise LogError(f"{path}: {pf.metadata.num_rows} rows, more than a log can have ({MAX_LOG_ROWS})")
        use, unit, joints = _resolve(path, pf.schema_arrow.names, cmap, machine)
        table = pf.read(columns=sorted(set(use.values())))
    except (pa.ArrowException, OSError) as e:
        raise LogError(f"{path}: not a readable Parquet file ({e})") from None
    cols = {}
    for n in table.column_names:
        col = table.column(n)
        if pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
            values = col.to_pylist()
            err = _first_text(path, ".parquet", n, values, ("",))
            if err is not None:
                raise err
            col = pa.chunked_array([pa.array([math.nan if v is None or not v.strip() else float(v) for v in values])])
        elif not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type)):
            raise LogError(f"{path}: column {n!r}: expected numbers, the file holds {col.type}")
        cols[n] = col.cast(pa.float64())
    return use, unit, joints, pa.table(cols)


def read_log(path: str | os.PathLike, columns: ColumnMap | None = None, machine: K.Machine | None = None) -> Log:
    """Read and check a log (the columns of the module docstring).

    Parameters
    ----------
    path : str or path-like
        A ``.csv`` file with a header line, or a ``.parquet`` file.
    columns : digloop.column_map.ColumnMap, optional
        Where the log holds the signals it maps, in which unit (converted to the standard
        units once, after reading); the other signals are at their standard columns.
    machine : kinematics.Machine, optional
        The machine that recorded it: one whose joints are sensed as link angles
        (`kinematics.AngleSensors`) has its log's angle columns read and turned into ram
        lengths. None: a log of strokes.

    Returns
    -------
    Log

    Raises
    ------
    LogError
        Naming the file, and the column and row at fault: an unknown suffix, an unreadable,
        empty or corrupt file, a missing column, text in a number column, a missing or
        non-finite time, time that does not increase (the first row that does not), more
        than `MAX_LOG_ROWS` rows or a CSV file larger than `MAX_CSV_BYTES`; or naming the
        map's table of an angle the machine has no sensor for.
    """
    path = Path(path)
    suffix = _suffix(path, "log")
    if suffix == ".csv":
        try:
            size = path.stat().st_size
            if size > MAX_CSV_BYTES:
                raise LogError(f"{path}: {size} bytes, more than a CSV log can be ({MAX_CSV_BYTES})")
            with open(path, newline="", encoding="utf-8-sig") as fh:
                header = next(csv.reader(fh), None)
        except (OSError, UnicodeDecodeError) as e:
            raise LogError(f"{path}: cannot read ({getattr(e, 'strerror', None) or e})") from None
        if header is None:
            raise LogError(f"{path}: empty file (no header line, no data rows)")
        use, unit, joints = _resolve(path, header, columns, machine)
        table = _read_csv(path, use)
    else:
        use, unit, joints, table = _read_parquet(path, columns, machine)
    if table.num_rows == 0:
        raise LogError(f"{path}: no data rows")
    if table.num_rows > MAX_LOG_ROWS:
        raise LogError(f"{path}: {table.num_rows} rows, more than a log can have ({MAX_LOG_ROWS})")
    mapped = {} if columns is None else columns.signals

    def cols(names) -> np.ndarray:
        # (N, k) with each column contiguous (Fortran order), chunk by chunk: one copy
        out = np.empty((len(names), table.num_rows))
        for k, c in enumerate(names):
            i = 0
            for chunk in table.column(use[c]).chunks:
                out[k, i:i + len(chunk)] = chunk.to_numpy(zero_copy_only=False)  # nulls as NaN
                i += len(chunk)
            if _signal(c) in mapped:
                out[k] = mapped[_signal(c)].apply(out[k])
        return out.T

    t = cols(["time_s"])[:, 0]
    _check_time(path, suffix, use["time_s"], t)
    angles = house = None
    if joints == _STROKES:
        lengths = cols(_STROKES)
    else:  # link angles: the ram lengths at them (with the house's pitch, where it has a sensor)
        angles = cols(_ANGLES)
        house = cols([_HOUSE])[:, 0] if _HOUSE in joints else None
        lengths = np.asfortranarray(batch.ram_lengths_from_angles(machine, angles, house))  # type: ignore[arg-type]
    cap_names, rod_names = _PRESSURES[unit]
    return Log(
        time_s=t,
        lengths_m=lengths,
        cap=cols(cap_names),
        rod=cols(rod_names),
        pressure_unit=unit,
        payload_kg=cols(["payload_kg"])[:, 0] if "payload_kg" in use else np.zeros(t.shape[0]),
        angles_rad=angles,
        house_angle_rad=house,
    )


def _check_time(path: Path, suffix: str, column: str, t: np.ndarray) -> None:
    """LogError naming the first row whose time is missing, not finite, or not increasing."""
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise LogError(f"{path}: column {column!r}, {_where(suffix, bad[0])}: time is missing or not finite")
    back = np.flatnonzero(~(np.diff(t) > 0.0))
    if back.size:
        i = int(back[0]) + 1
        raise LogError(f"{path}: column {column!r}, {_where(suffix, i)}: time {float(t[i])!r} s does not "
                       f"increase (the row before has {float(t[i - 1])!r} s)")


# ---------------------------------------------------------------------------------------------
# Estimating


def path_tangent(time_s: np.ndarray, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
    """Direction of travel of the tool point, rad from +x, per sample.

    A central difference over the neighbouring rows, one-sided at the ends and where a
    neighbour is NaN (so a NaN row does not spread to its neighbours); NaN where the row's own
    position is NaN, no neighbour is finite, or the speed is below `MIN_SPEED_MPS`.

    Parameters
    ----------
    time_s : numpy.ndarray, shape (N,)
        Sample times, s, strictly increasing.
    x_m, y_m : numpy.ndarray, shape (N,)
        Tool-point position, m.
    """
    n = time_s.shape[0]
    ok = np.isfinite(x_m) & np.isfinite(y_m)
    i = np.arange(n)
    lo = np.maximum(i - 1, 0)
    lo = np.where(ok[lo], lo, i)
    hi = np.minimum(i + 1, n - 1)
    hi = np.where(ok[hi], hi, i)
    with np.errstate(invalid="ignore", divide="ignore"):
        dt = time_s[hi] - time_s[lo]
        vx = (x_m[hi] - x_m[lo]) / dt
        vy = (y_m[hi] - y_m[lo]) / dt
        moving = ok & (np.sqrt(vx * vx + vy * vy) >= MIN_SPEED_MPS)  # False for NaN (hi == lo: 0/0)
    return np.where(moving, np.arctan2(vy, vx), np.nan)


def estimate_arrays(
    m: K.Machine,
    time_s: np.ndarray,
    lengths_m: np.ndarray,
    p_cap_pa: np.ndarray,
    p_rod_pa: np.ndarray,
    payload_kg: float | np.ndarray = 0.0,
) -> dict[str, np.ndarray]:
    """The estimate of every sample, in memory: `OUTPUT_COLUMNS` → array of shape (N,).

    Parameters
    ----------
    m : kinematics.Machine
        The machine that recorded the log.
    time_s : numpy.ndarray, shape (N,)
        Sample times, s, strictly increasing.
    lengths_m : numpy.ndarray, shape (N, 3)
        Ram pin-to-pin lengths, m (boom, stick, bucket).
    p_cap_pa, p_rod_pa : numpy.ndarray, shape (N, 3)
        Cap- and rod-side pressures, Pa (gauge).
    payload_kg : float or numpy.ndarray of shape (N,)
        Payload in the bucket, kg.
    """
    c = batch.chain_from_sensors(m, lengths_m, p_cap_pa, p_rod_pa, True, payload_kg)
    p, gamma = batch.digging_force(c.wrench, path_tangent(time_s, c.pose[:, 0], c.pose[:, 1]))
    arrays = [*c.q.T, *c.pose.T, *c.wrench.T, p, gamma]
    for pin in _PIN_FIELDS:
        arrays.extend(getattr(c.reactions, pin).T)
    unassembled = np.isnan(c.q).any(axis=1)
    if unassembled.any():
        # batch leaves what does not depend on the missing joint (its angles, a cylinder's
        # load): a row of the file is estimated whole or not at all
        for a in arrays:
            a[unassembled] = np.nan
    return dict(zip(OUTPUT_COLUMNS, [time_s, *arrays]))


# ---------------------------------------------------------------------------------------------
# Writing

#: Rows per row group of the output: estimated, then written while the next group is estimated.
GROUP_ROWS = 65536


def _groups(m: K.Machine, time_s, lengths_m, p_cap_pa, p_rod_pa, payload_kg):
    """`estimate_arrays` of the whole log, ``GROUP_ROWS`` rows at a time.

    Each group is estimated with one row more on either side, so that its path tangent has the
    neighbours it would have in one piece (central differences), and the extra rows are dropped.
    """
    n = time_s.shape[0]
    for a in range(0, n, GROUP_ROWS):
        b = min(n, a + GROUP_ROWS)
        lo, hi = max(0, a - 1), min(n, b + 1)
        cols = estimate_arrays(m, time_s[lo:hi], lengths_m[lo:hi], p_cap_pa[lo:hi], p_rod_pa[lo:hi], payload_kg[lo:hi])
        yield {k: v[a - lo:b - lo] for k, v in cols.items()}


def _write(groups, out: Path, suffix: str, metadata: dict[str, str]) -> tuple[float, float]:
    """Write the column groups to ``out`` atomically (`envelope.store.atomic_write`: on any
    error nothing new is at ``out`` and no temporary is left). A group is written on a helper
    thread while the next one is estimated (Arrow writes without holding the GIL). Returns
    (seconds estimating, seconds writing)."""
    import pyarrow as pa

    schema = pa.schema([pa.field(n, pa.float64(), metadata={"unit": u}) for n, u in OUTPUT_COLUMNS.items()],
                       metadata=metadata)
    times = [0.0, 0.0]  # estimating, writing

    def write_all(f) -> None:
        if suffix == ".parquet":
            import pyarrow.parquet as pq

            # dictionary encoding of measured floats never pays, and it costs half the write
            writer = pq.ParquetWriter(f, schema, use_dictionary=False)
        else:
            from pyarrow import csv as pacsv

            writer = pacsv.CSVWriter(f, schema)

        def write(table) -> float:
            t = time.perf_counter()
            writer.write_table(table)
            return time.perf_counter() - t

        try:
            with ThreadPoolExecutor(1) as pool:
                pending = None
                t = time.perf_counter()
                for cols in groups:
                    table = pa.Table.from_arrays([pa.array(np.ascontiguousarray(v)) for v in cols.values()], schema=schema)
                    times[0] += time.perf_counter() - t
                    if pending is not None:
                        times[1] += pending.result()
                    pending = pool.submit(write, table)
                    t = time.perf_counter()
                if pending is not None:
                    times[1] += pending.result()
        finally:
            writer.close()

    t = time.perf_counter()
    atomic_write(out, write_all)
    total = time.perf_counter() - t
    return times[0], total - times[0]


#: Why a row has no estimate, in the order `rows_without_estimate` asks (a row counts once,
#: for the first that applies), and what the report says. A log of strokes is asked the
#: stroke's first, one of link angles the angles' instead.
NO_ESTIMATE_REASONS: dict[str, str] = {
    "angle_missing": "a link angle is missing",
    "angle_out_of_reach": "link angles the linkage cannot reach (beyond a dead point, or the four-bar open)",
    "stroke_missing": "a stroke is missing",
    "stroke_out_of_range": "a stroke outside its cylinder's range",
    "not_assemblable": "the linkage does not assemble at its strokes",
    "pressure_missing": "a pressure is missing",
    "payload_missing": "the payload is missing",
    "other": "no wrench at its pose (the Jacobian is singular)",
}


def rows_without_estimate(m: K.Machine, nan_rows: np.ndarray, lengths_m: np.ndarray, p_cap_pa: np.ndarray,
                          p_rod_pa: np.ndarray, payload_kg: np.ndarray,
                          angles_rad: np.ndarray | None = None) -> dict[str, int]:
    """How many of the rows without an estimate (``nan_rows``, shape (N,)) are so for each of
    `NO_ESTIMATE_REASONS`: the first reason that applies to a row counts it.

    Parameters
    ----------
    m : kinematics.Machine
    nan_rows : numpy.ndarray of bool, shape (N,)
    lengths_m : numpy.ndarray, shape (N, 3)
    p_cap_pa, p_rod_pa : numpy.ndarray, shape (N, 3)
    payload_kg : numpy.ndarray, shape (N,)
    angles_rad : numpy.ndarray of shape (N, k), optional
        A log of link angles: its angle columns (the house's too, where it has one), which the
        lengths come from; the angles' reasons then take the place of ``stroke_missing``.
    """
    L = lengths_m[nan_rows]
    lo = np.array([c.length_min_m for c in m.cylinders])
    hi = np.array([c.length_max_m for c in m.cylinders])
    with np.errstate(invalid="ignore"):
        if angles_rad is None:
            joints = {"stroke_missing": np.isnan(L).any(axis=1)}
        else:
            joints = {"angle_missing": ~np.isfinite(angles_rad[nan_rows]).all(axis=1),
                      "angle_out_of_reach": np.isnan(L).any(axis=1)}
        tests = {
            **joints,
            "stroke_out_of_range": ((L < lo) | (L > hi)).any(axis=1),
            "not_assemblable": np.isnan(batch.joint_angles(m, L)).any(axis=1) if L.size else np.zeros(0, dtype=bool),
            "pressure_missing": np.isnan(p_cap_pa[nan_rows]).any(axis=1) | np.isnan(p_rod_pa[nan_rows]).any(axis=1),
            "payload_missing": np.isnan(payload_kg[nan_rows]),
        }
    left = np.ones(L.shape[0], dtype=bool)
    out = {}
    for reason, hit in tests.items():
        out[reason] = int(np.count_nonzero(hit & left))
        left &= ~hit
    out["other"] = int(np.count_nonzero(left))
    return out


def estimate_log(log_path: str | os.PathLike, machine: K.Machine, out_path: str | os.PathLike,
                 columns: ColumnMap | None = None) -> dict:
    """Read a log, estimate every sample, write the estimate (see the module docstring).

    Parameters
    ----------
    log_path : str or path-like
        The log, ``.csv`` or ``.parquet``.
    machine : kinematics.Machine
        The machine that recorded it (geometry, masses, pressure calibration).
    out_path : str or path-like
        The file to write, ``.csv`` or ``.parquet`` (its directory must exist).
    columns : digloop.column_map.ColumnMap, optional
        The log's column map (`read_log`).

    Returns
    -------
    dict
        ``rows``; ``rows_nan`` (rows without a wrench: strokes not assemblable or a pressure
        missing) and ``rows_nan_by_reason`` (how many of them for each reason,
        `rows_without_estimate`); ``pressures`` ("Pa" or "V", the columns used); ``joints``
        ("strokes" or "link angles", the columns used); ``seconds`` end to end;
        ``read_s`` (reading and checking the log), ``compute_s`` and ``write_s`` (estimating
        and writing, which overlap: they add up to more than the rest of ``seconds``); ``log``,
        ``output``, ``machine`` and ``columns`` (the column map's file, or None).

    Raises
    ------
    LogError
        If the log is not valid (naming file, column and row) or the output cannot be written.
    """
    t0 = time.perf_counter()
    log_path, out = Path(log_path), Path(out_path)
    suffix = _suffix(out, "output")
    if not out.parent.is_dir():
        raise LogError(f"{out}: the directory {str(out.parent)!r} does not exist")
    log = read_log(log_path, columns, machine)
    cap, rod = log.cap, log.rod
    if log.pressure_unit == "V":
        cap, rod = np.empty_like(cap), np.empty_like(rod)  # keeps the columns contiguous
        for i in range(3):
            cap[:, i] = machine.cap_cal[i].to_pa(log.cap[:, i])
            rod[:, i] = machine.rod_cal[i].to_pa(log.rod[:, i])
    t1 = time.perf_counter()
    no_wrench = []  # per group, the rows without a wrench

    def counted(groups):
        for cols in groups:
            no_wrench.append(np.isnan(cols["fx_n"]))
            yield cols

    groups = counted(_groups(machine, log.time_s, log.lengths_m, cap, rod, log.payload_kg))
    try:
        compute_s, write_s = _write(groups, out, suffix, {"machine": machine.name, "log": str(log_path)})
    except OSError as e:
        raise LogError(f"{out}: cannot write ({e.strerror or e})") from e
    nan_rows = np.concatenate(no_wrench) if no_wrench else np.zeros(0, dtype=bool)
    return {
        "rows": int(log.time_s.shape[0]),
        "rows_nan": int(np.count_nonzero(nan_rows)),
        "rows_nan_by_reason": rows_without_estimate(machine, nan_rows, log.lengths_m, cap, rod, log.payload_kg,
                                                    _angle_columns(log)),
        "pressures": log.pressure_unit,
        "joints": "strokes" if log.angles_rad is None else "link angles",
        "seconds": time.perf_counter() - t0,
        "read_s": t1 - t0,
        "compute_s": compute_s,
        "write_s": write_s,
        "log": str(log_path),
        "output": str(out),
        "machine": machine.name,
        "columns": None if columns is None else columns.path,
    }


def _angle_columns(log: Log) -> np.ndarray | None:
    """A log of link angles: its angle columns, the house's after them where it has one."""
    if log.angles_rad is None or log.house_angle_rad is None:
        return log.angles_rad
    return np.column_stack([log.angles_rad, log.house_angle_rad])


# ---------------------------------------------------------------------------------------------
# The command line:
# ``digloop estimate LOG [--machine FILE] [--calibration FILE] [--columns MAP.toml] -o OUT [--json]``

#: What ``digloop estimate --help`` says of the log's columns (the module docstring's table).
COLUMNS_HELP = """\
the log's columns (extra columns are ignored; every name may carry the prefix meas_):
  time_s                                   s    required; finite and strictly increasing
  boom_length_m, stick_length_m,           m    required; ram pin-to-pin lengths (strokes) ...
    bucket_length_m
  boom_angle_rad, stick_angle_rad,         rad  ... or, for a machine with [angle_sensors], what
    bucket_angle_rad, house_angle_rad           its angle sensors read (house: where it has one)
  boom_cap_pa, boom_rod_pa, stick_cap_pa,  Pa   the six chamber pressures (gauge) ...
    stick_rod_pa, bucket_cap_pa, bucket_rod_pa
  boom_cap_v, boom_rod_v, ... bucket_rod_v V    ... or the six transducer outputs, converted
                                                with the machine's [sensors] calibration
  payload_kg                               kg   optional (default 0), at the bucket's CoG
An empty cell (or null, nan) is a missing sample: the row's forces that depend on it are NaN,
and the report counts the rows without an estimate by reason.

--columns MAP.toml says where a log with other names and units holds each signal: one table
per signal it maps (the others keep the names above), with column and unit, and optionally
scale (finite, non-zero; default 1) and offset (default 0): (scale * value + offset) in unit.
  [time]                     time: s, ms
  column = "t"               boom_length, stick_length, bucket_length: m, mm
  unit = "ms"                boom_angle, stick_angle, bucket_angle, house_angle: rad, deg
  [boom_cap]                 boom_cap, boom_rod, ... bucket_rod: Pa, kPa, bar, MPa, psi,
  column = "P_boom_head"       or V, mV (transducer outputs: the [sensors] calibration);
  unit = "bar"                 all six pressures of a log of one kind
  [boom_length]              payload: kg, t
  column = "boom_stroke"
  unit = "mm"
  offset = 1850.0            # the stroke sensor's zero, mm"""


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``estimate`` on a CLI's subparsers (``digloop.cli.build_parser``).

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers`` returned.

    Returns
    -------
    argparse.ArgumentParser
        The ``estimate`` parser (its ``func`` default is `cmd_estimate`).
    """
    from ._args import add_out

    p = subparsers.add_parser("estimate", help="digging force, wrench and pin forces of a recorded log",
                              description="Estimate the wrench on the bucket, the digging force and the pin "
                                          "forces of every sample of a recorded log (CSV or Parquet).",
                              epilog=COLUMNS_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", help="the log: .csv (with a header line) or .parquet")
    p.add_argument("--machine", help="machine TOML file or shipped machine name (default: the embedded default)")
    add_out(p, "the estimate to write: .csv or .parquet", required=True, old="--output")
    p.add_argument("--columns", metavar="MAP.toml", help="a column map: the log's names and units of the "
                                                         "signals (below)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.set_defaults(func=cmd_estimate)
    return p


def cmd_estimate(args: argparse.Namespace, machine: K.Machine | None = None, calibration: str | None = None) -> int:
    """Run ``digloop estimate``: 0 on success; 2 with one line on stderr for a bad log,
    machine or output (as `digloop.cli`).

    Parameters
    ----------
    args : argparse.Namespace
        ``log``, ``machine``, ``columns``, ``out``, ``json`` (from `add_parser`).
    machine : kinematics.Machine, optional
        Estimate with this machine (``digloop.cli``: the calibrated one) instead of
        ``args.machine``'s.
    calibration : str, optional
        The calibration file ``machine`` comes from, for the report.
    """
    from ._args import fail
    from runlog.jsonout import dumps

    try:
        m = K.find_machine(args.machine) if machine is None else machine
        cmap = None if getattr(args, "columns", None) is None else load_column_map(args.columns)
        r = {**estimate_log(args.log, m, args.out, cmap), "calibration": calibration}
    except (LogError, ColumnMapError, K.MachineError) as e:
        return fail(e)
    if args.json:
        print(dumps(r))
        return 0
    _print_report(r)
    return 0


def _print_report(r: dict) -> None:
    rate = r["rows"] / r["seconds"] if r["seconds"] > 0 else math.inf
    cal = "" if r["calibration"] is None else f", calibrated with {r['calibration']}"
    cal += "" if r.get("columns") is None else f", columns of {r['columns']}"
    joints = ", joints from link angles" if r.get("joints") == "link angles" else ""
    print(f"estimate: {r['rows']} samples of {r['log']} (machine {r['machine']}{cal}, pressures in {r['pressures']}"
          f"{joints}) written to {r['output']}")
    print(f"  rows without an estimate  {r['rows_nan']}")
    for reason, n in r["rows_nan_by_reason"].items():
        if n:
            print(f"    {n:>8} rows: {NO_ESTIMATE_REASONS[reason]}")
    print(f"  time                      {r['seconds']:.3f} s ({rate / 1e6:.2f} M samples/s)")


__all__ = [
    "MAX_CSV_BYTES",
    "MAX_LOG_ROWS",
    "MIN_SPEED_MPS",
    "NO_ESTIMATE_REASONS",
    "OUTPUT_COLUMNS",
    "Log",
    "LogError",
    "COLUMNS_HELP",
    "add_parser",
    "cmd_estimate",
    "estimate_arrays",
    "estimate_log",
    "path_tangent",
    "read_log",
    "rows_without_estimate",
]
