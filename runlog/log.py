"""Run logs: every control tick of a closed-loop dig in one Parquet file (pyarrow).

A run log is a table with one row per control tick (positioning, dig and end hold) and the
columns of `COLUMNS` (name → unit, what it is); typed, columnar, it opens with `read_run_log`
(checked), ``pyarrow.parquet.read_table(path)``, or pandas and polars where they are installed.
The units are in each field's metadata (``unit``) too. Names:
``{cyl}`` is one of ``boom``, ``stick``, ``bucket`` and ``{imu}`` one of ``boom``, ``stick``,
``rocker`` (the link IMUs, NaN where none is fitted); ``meas_`` columns are what the sensors
delivered (raw volts and strokes, the acquisition's valid flags), the unprefixed ones what the
controller made of them, ``est_`` the force estimate, ``true_`` the simulator's ground truth.
The tool-point wrench is what the soil applies to the bucket (docs/architecture.md conventions:
x forward, y up, SI units).

The file's metadata (key ``digloop``, JSON) says what the run was: ``format``
(``"digloop-runlog"``), ``version``, ``scenario``, ``machine`` (its name), ``machine_source``
(a shipped machine's key or a machine file's path, for tools that redraw the arm), ``seed``,
``control_period_s``, ``envelope`` (the envelope file or label, or null), ``terrain_x0_m``,
``terrain_cell_m`` and ``terrain_every`` (the terrain profile ``true_terrain_heights_m`` is
kept every that many ticks, null in between), and the run's summary (`DigSummary` fields).

Columns added after version 1 first appeared (`ADDED_COLUMNS`: the link IMUs, the estimator's
payload σ, the true joint accelerations and seal friction) are filled with nulls when an older
log lacks them, so every version-1 log still reads.

Written atomically (a temporary file beside it, fsync, rename); `read_run_log` checks the
format and version and names the file in every error. No pickle anywhere.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from controller.loop import TickInfo
from envelope.store import atomic_write
from controller.types import IMU_NAMES
from kinematics import CYLINDER_NAMES

from .jsonout import strict_json

FORMAT = "digloop-runlog"
VERSION = 1
#: Most ticks `read_run_log` reads (2.8 h at a 10-ms control period; a dig is ≈ 1500), checked
#: in the file's metadata before anything is read.
MAX_ROWS = 1_000_000
#: Most values of all columns together `read_run_log` reads (the terrain profiles are lists):
#: ≈ 1 GB of float64, checked in the metadata likewise.
MAX_VALUES = 128_000_000
_META_KEY = b"digloop"


def _cyl(template: str, unit: str, what: str) -> dict[str, tuple[str, str]]:
    return {template.format(cyl=c): (unit, what.format(cyl=c)) for c in CYLINDER_NAMES}


def _imu(template: str, unit: str, what: str) -> dict[str, tuple[str, str]]:
    return {template.format(imu=b): (unit, what.format(imu=b)) for b in IMU_NAMES}


#: Every column of a run log: name → (unit, what it is). "1" is dimensionless; "" has no unit.
COLUMNS: dict[str, tuple[str, str]] = {
    "tick": ("", "control tick index from the start of the run"),
    "time_s": ("s", "time of the tick (tick × control period)"),
    "mode": ("", "position, dig or done"),
    "phase": ("", "the mode, or the plan's phase while digging (approach, penetrate, drag, curl, lift)"),
    "s": ("1", "path progress of the dig plan"),
    **_cyl("meas_{cyl}_cap_v", "V", "{cyl} cap-side transducer output as delivered"),
    **_cyl("meas_{cyl}_rod_v", "V", "{cyl} rod-side transducer output as delivered"),
    **_cyl("meas_{cyl}_length_m", "m", "{cyl} stroke sensor (pin-to-pin length) as delivered"),
    **_cyl("meas_{cyl}_cap_valid", "", "{cyl} cap-side sample arrived"),
    **_cyl("meas_{cyl}_rod_valid", "", "{cyl} rod-side sample arrived"),
    **_cyl("meas_{cyl}_length_valid", "", "{cyl} stroke sample arrived"),
    **_cyl("{cyl}_cap_pa", "Pa", "{cyl} cap-side pressure after conversion and checks (NaN: invalid)"),
    **_cyl("{cyl}_rod_pa", "Pa", "{cyl} rod-side pressure after conversion and checks (NaN: invalid)"),
    **_cyl("{cyl}_length_m", "m", "{cyl} stroke after the checks (NaN: invalid)"),
    **_cyl("{cyl}_q_rad", "rad", "{cyl} joint angle from the stroke"),
    **_cyl("ref_{cyl}_length_m", "m", "{cyl} ram-length reference of the servo"),
    "sp_x_m": ("m", "setpoint: tool point x (NaN while positioning)"),
    "sp_y_m": ("m", "setpoint: tool point y"),
    "sp_phi_rad": ("rad", "setpoint: bucket angle"),
    "est_fx_n": ("N", "estimated wrench on the bucket at the tool point, x"),
    "est_fy_n": ("N", "estimated wrench, y"),
    "est_mz_nm": ("N·m", "estimated wrench, moment about the tool point"),
    **{f"est_cov_{a}{b}": (u, f"covariance of the estimated wrench, {a}{b}")
       for a, b, u in (("x", "x", "N²"), ("x", "y", "N²"), ("x", "m", "N²·m"), ("y", "y", "N²"), ("y", "m", "N²·m"),
                       ("m", "m", "N²·m²"))},
    "est_p_n": ("N", "estimated digging force P (seed 000 eq. 19–25)"),
    "est_gamma_rad": ("rad", "angle of P to the path tangent"),
    "est_nis": ("1", "normalised innovation squared of the update (NaN: none)"),
    "est_payload_kg": ("kg", "estimated bucket contents"),
    **_cyl("{cyl}_valve_servo", "1", "{cyl} valve command of the servo, −1…1"),
    **_cyl("{cyl}_valve", "1", "{cyl} valve command sent, after the supervisor, −1…1"),
    "band_lo_n": ("N", "the envelope's lower edge at s (NaN: no envelope)"),
    "band_hi_n": ("N", "the envelope's upper edge at s"),
    "depth_offset_m": ("m", "depth offset of the plan for the next tick (the envelope logic's)"),
    "speed_scale": ("1", "path speed scale for the next tick (negative: backing off)"),
    "envelope_events": ("", "the envelope logic's decisions this tick (texts)"),
    "sensing_reasons": ("", "the sensor checks' and the residual's findings this tick"),
    "safety_reasons": ("", "what the supervisor did this tick"),
    "faults": ("", "fault kinds this tick"),
    **_cyl("true_{cyl}_q_rad", "rad", "{cyl} joint angle (simulator truth)"),
    **_cyl("true_{cyl}_cap_pa", "Pa", "{cyl} cap-side pressure (truth)"),
    **_cyl("true_{cyl}_rod_pa", "Pa", "{cyl} rod-side pressure (truth)"),
    **_cyl("true_{cyl}_force_n", "N", "{cyl} ram force (truth)"),
    **_cyl("true_{cyl}_at_relief", "", "{cyl} at its relief pressure (truth)"),
    "true_x_m": ("m", "tool point x (truth)"),
    "true_y_m": ("m", "tool point y (truth)"),
    "true_phi_rad": ("rad", "bucket angle (truth)"),
    "true_fx_n": ("N", "soil and probe wrench on the bucket, x (truth)"),
    "true_fy_n": ("N", "… y"),
    "true_mz_nm": ("N·m", "… moment about the tool point"),
    "true_fill_frac": ("1", "bucket fill, loose volume over heaped capacity (truth)"),
    "true_payload_kg": ("kg", "bucket contents (truth)"),
    "true_terrain_heights_m": ("m", "terrain profile from terrain_x0_m every terrain_cell_m (every terrain_every ticks; null between)"),
}

#: Columns added to version 1 after it first shipped: read as nulls from a log without them.
ADDED_COLUMNS: dict[str, tuple[str, str]] = {
    **_imu("meas_{imu}_imu_gyro_rad_s", "rad/s", "{imu} IMU angular rate as delivered"),
    **_imu("meas_{imu}_imu_accel_x_m_s2", "m/s²", "{imu} IMU specific force along its x axis as delivered"),
    **_imu("meas_{imu}_imu_accel_y_m_s2", "m/s²", "{imu} IMU specific force along its y axis as delivered"),
    **_imu("meas_{imu}_imu_stamp_s", "s", "{imu} IMU sample time"),
    **_imu("meas_{imu}_imu_valid", "", "{imu} IMU sample arrived"),
    "est_payload_sigma_kg": ("kg", "σ of the estimated bucket contents (NaN before the first carry)"),
    **_cyl("true_{cyl}_qdd_rad_s2", "rad/s²", "{cyl} joint acceleration (truth)"),
    **_cyl("true_{cyl}_friction_n", "N", "{cyl} seal friction on the ram (truth)"),
}
COLUMNS.update(ADDED_COLUMNS)

_TEXT = {"mode", "phase"}
_LISTS = {"envelope_events", "sensing_reasons", "safety_reasons", "faults"}
_INTS = {"tick"}


def _is_bool(name: str) -> bool:
    return name.endswith("_valid") or name.endswith("_at_relief")


def _type(name: str) -> pa.DataType:
    if name in _TEXT:
        return pa.string()
    if name in _LISTS:
        return pa.list_(pa.string())
    if name in _INTS:
        return pa.int64()
    if _is_bool(name):
        return pa.bool_()
    if name == "true_terrain_heights_m":
        return pa.list_(pa.float32())
    return pa.float64()


#: The Arrow schema of a run log, units in the field metadata.
SCHEMA = pa.schema([pa.field(n, _type(n), metadata={"unit": u, "description": d}) for n, (u, d) in COLUMNS.items()])


class RunLogError(ValueError):
    """A run log that cannot be read: the message starts with the file."""


def tick_row(info: TickInfo, meas, gt, terrain: bool = False) -> dict[str, object]:
    """One row of a run log (every column of `COLUMNS`) from a tick's record, the measurement
    it used and the simulator's truth after it (the live viewer draws from the same rows).

    Parameters
    ----------
    info : controller.loop.TickInfo
    meas : controller.types.Measurement
        The sample the tick read (``SimMachine.measurement``).
    gt : sim.plant.GroundTruth
        The truth after the tick (``SimMachine.ground_truth()``).
    terrain : bool
        Include the terrain profile (else None).
    """
    est = info.estimate
    sp = info.setpoint
    on_path = sp is not None and info.mode != "position"
    w, cov = est.wrench, est.covariance
    tx, ty, tphi = gt.tool_pose
    row: dict[str, object] = {
        "tick": info.tick, "time_s": info.time_s, "mode": info.mode, "phase": info.phase, "s": info.s,
        "sp_x_m": sp.x_m if on_path else math.nan,  # type: ignore[union-attr]
        "sp_y_m": sp.y_m if on_path else math.nan,  # type: ignore[union-attr]
        "sp_phi_rad": sp.phi_rad if on_path else math.nan,  # type: ignore[union-attr]
        "est_fx_n": w[0], "est_fy_n": w[1], "est_mz_nm": w[2],
        "est_cov_xx": cov[0][0], "est_cov_xy": cov[0][1], "est_cov_xm": cov[0][2],
        "est_cov_yy": cov[1][1], "est_cov_ym": cov[1][2], "est_cov_mm": cov[2][2],
        "est_p_n": est.digging_force_n, "est_gamma_rad": est.digging_angle_rad, "est_nis": est.nis,
        "est_payload_kg": est.payload_kg, "est_payload_sigma_kg": est.payload_sigma_kg,
        "band_lo_n": info.band_n[0], "band_hi_n": info.band_n[1],
        "depth_offset_m": info.depth_offset_m, "speed_scale": info.speed_scale,
        "envelope_events": [str(r) for r in info.envelope_events],
        "sensing_reasons": [str(r) for r in info.sensing_reasons],
        "safety_reasons": [str(r) for r in info.safety_reasons],
        "faults": list(info.faults),
        "true_x_m": tx, "true_y_m": ty, "true_phi_rad": tphi,
        "true_fx_n": gt.wrench[0], "true_fy_n": gt.wrench[1], "true_mz_nm": gt.wrench[2],
        "true_fill_frac": gt.fill_frac, "true_payload_kg": gt.payload_kg,
        "true_terrain_heights_m": list(gt.terrain_heights_m) if terrain else None,
    }
    for i, cyl in enumerate(CYLINDER_NAMES):
        row[f"meas_{cyl}_cap_v"] = meas.cap_v[i]
        row[f"meas_{cyl}_rod_v"] = meas.rod_v[i]
        row[f"meas_{cyl}_length_m"] = meas.length_m[i]
        row[f"meas_{cyl}_cap_valid"] = meas.cap_valid[i] is True
        row[f"meas_{cyl}_rod_valid"] = meas.rod_valid[i] is True
        row[f"meas_{cyl}_length_valid"] = meas.length_valid[i] is True
        row[f"{cyl}_cap_pa"] = info.p_cap_pa[i]
        row[f"{cyl}_rod_pa"] = info.p_rod_pa[i]
        row[f"{cyl}_length_m"] = info.ram_length_m[i]
        row[f"{cyl}_q_rad"] = info.q_rad[i]
        row[f"ref_{cyl}_length_m"] = info.ram_length_ref_m[i]
        row[f"{cyl}_valve_servo"] = info.valve_servo[i]
        row[f"{cyl}_valve"] = info.valve[i]
        row[f"true_{cyl}_q_rad"] = gt.q[i]
        row[f"true_{cyl}_cap_pa"] = gt.p_cap_pa[i]
        row[f"true_{cyl}_rod_pa"] = gt.p_rod_pa[i]
        row[f"true_{cyl}_force_n"] = gt.ram_force_n[i]
        row[f"true_{cyl}_at_relief"] = bool(gt.at_relief[i])
        row[f"true_{cyl}_qdd_rad_s2"] = gt.qdd[i]
        row[f"true_{cyl}_friction_n"] = gt.friction_n[i]
    for i, body in enumerate(IMU_NAMES):
        row[f"meas_{body}_imu_gyro_rad_s"] = meas.gyro_rad_s[i]
        row[f"meas_{body}_imu_accel_x_m_s2"] = meas.accel_x_m_s2[i]
        row[f"meas_{body}_imu_accel_y_m_s2"] = meas.accel_y_m_s2[i]
        row[f"meas_{body}_imu_stamp_s"] = meas.imu_stamp_s[i]
        row[f"meas_{body}_imu_valid"] = meas.imu_valid[i] is True
    return row


class RunLogRecorder:
    """Collects a run log tick by tick: an ``on_tick(info, plant)`` for `digloop.experiment.run_dig`.

    Parameters
    ----------
    terrain_every : int
        Keep the terrain profile every this many ticks (≥ 1).
    """

    def __init__(self, terrain_every: int = 10) -> None:
        if isinstance(terrain_every, bool) or not isinstance(terrain_every, int) or terrain_every < 1:
            raise ValueError(f"terrain_every: must be an integer ≥ 1, got {terrain_every!r}")
        self.terrain_every = terrain_every
        self._cols: dict[str, list] = {n: [] for n in COLUMNS}
        self.terrain_x0_m = math.nan
        self.terrain_cell_m = math.nan

    def __len__(self) -> int:
        return len(self._cols["tick"])

    def __call__(self, info: TickInfo, plant: object) -> None:
        gt = plant.ground_truth()  # type: ignore[attr-defined]
        k = len(self._cols["tick"])
        row = tick_row(info, plant.measurement, gt, terrain=k % self.terrain_every == 0)  # type: ignore[attr-defined]
        for name, column in self._cols.items():
            column.append(row[name])
        self.terrain_x0_m, self.terrain_cell_m = gt.terrain_x0_m, gt.terrain_cell_m

    def table(self, meta: dict) -> pa.Table:
        """The run log so far, with ``meta`` (the run's description, JSON-able) and the format's
        own keys (``format``, ``version``, the terrain grid) in the file metadata."""
        full = {"format": FORMAT, "version": VERSION, **meta, "terrain_x0_m": self.terrain_x0_m,
                "terrain_cell_m": self.terrain_cell_m, "terrain_every": self.terrain_every}
        arrays = [pa.array(self._cols[f.name], type=f.type) for f in SCHEMA]
        schema = SCHEMA.with_metadata({_META_KEY: json.dumps(strict_json(full), allow_nan=False, default=_jsonable).encode()})
        return pa.Table.from_arrays(arrays, schema=schema)


def _jsonable(v: object) -> object:
    if isinstance(v, (tuple, list)):
        return list(v)
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, np.generic):
        return v.item()
    raise TypeError(f"not JSON-able: {type(v).__name__}")


def write_run_log(table: pa.Table, path: str | Path) -> None:
    """Write ``table`` to ``path`` atomically (`envelope.store.atomic_write`): an interrupted
    write leaves what was there before."""
    atomic_write(path, lambda f: pq.write_table(table, f, compression="zstd"))


def table_meta(table: pa.Table) -> dict:
    """The run's description a table carries in its metadata (`RunLogRecorder.table`); {} for
    a table without one or with one that is not a JSON object.

    Parameters
    ----------
    table : pyarrow.Table
    """
    raw = (table.schema.metadata or {}).get(_META_KEY)
    try:
        meta = json.loads(raw) if raw is not None else None
    except ValueError:
        meta = None
    return meta if isinstance(meta, dict) else {}


def read_run_log(path: str | Path) -> tuple[pa.Table, dict]:
    """A run log and its description (the file metadata's ``digloop`` entry).

    Raises `RunLogError` naming the file for a file that is not a Parquet file, not a run log,
    of another version, lacks a column of `COLUMNS` or has one of a type that `SCHEMA`'s cannot
    take without changing a value (naming the column and both types), or declares more than
    `MAX_ROWS` rows or `MAX_VALUES` values in its metadata (checked before the table is read).
    """
    path = Path(path)
    if not path.is_file():
        raise RunLogError(f"{path}: no such file")
    try:
        md = pq.ParquetFile(path).metadata
        if md.num_rows > MAX_ROWS:
            raise RunLogError(f"{path}: {md.num_rows} rows, more than a run log can have ({MAX_ROWS})")
        values = sum(md.row_group(g).column(c).num_values for g in range(md.num_row_groups) for c in range(md.num_columns))
        if values > MAX_VALUES:
            raise RunLogError(f"{path}: {values} values, more than a run log can hold ({MAX_VALUES})")
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as e:
        raise RunLogError(f"{path}: not a readable Parquet file ({' '.join(str(e).split())})") from None
    meta = table_meta(table)
    if meta.get("format") != FORMAT:
        raise RunLogError(f"{path}: format: not a {FORMAT} file")
    if meta.get("version") != VERSION:
        raise RunLogError(f"{path}: version: expected {VERSION}, got {meta.get('version')!r}")
    for n in ADDED_COLUMNS:
        if n not in table.column_names:
            table = table.append_column(SCHEMA.field(n), pa.nulls(table.num_rows, SCHEMA.field(n).type))
    missing = [n for n in COLUMNS if n not in table.column_names]
    if missing:
        raise RunLogError(f"{path}: missing column {missing[0]!r}" + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""))
    return _typed(path, table), meta


def _numeric(t: pa.DataType) -> bool:
    return pa.types.is_integer(t) or pa.types.is_floating(t) or pa.types.is_boolean(t)


def _typed(path: Path, table: pa.Table) -> pa.Table:
    """``table`` with every column of `COLUMNS` of `SCHEMA`'s type: a column of another numeric
    type (or all nulls) is cast where no value changes (int64 → float64, float32 → float64);
    anything else is a `RunLogError` naming the column and both types."""
    for n in COLUMNS:
        want, got = SCHEMA.field(n).type, table.schema.field(n).type
        if got == want:
            continue
        if pa.types.is_null(got) or (_numeric(got) and _numeric(want)):
            try:
                col = table.column(n).cast(want, safe=True)
            except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
                pass
            else:
                table = table.set_column(table.schema.get_field_index(n), SCHEMA.field(n), col)
                continue
        raise RunLogError(f"{path}: column {n!r}: {got}, expected {want}")
    return table


__all__ = ["ADDED_COLUMNS", "COLUMNS", "FORMAT", "MAX_ROWS", "MAX_VALUES", "SCHEMA", "VERSION", "RunLogError", "RunLogRecorder", "read_run_log", "strict_json", "table_meta", "tick_row", "write_run_log"]
