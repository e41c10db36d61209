"""``digloop estimate --columns MAP.toml`` (`digloop.column_map`): a log written from the
kinematics at known poses gives the same wrench with its standard names and units as renamed
with bar, mm (and a zero offset), ms, t and mV columns through a map; every map the estimate
cannot use is refused with one line that names the file, the table and the key.

Tolerance: the conversions round once or twice per value (a scale, an offset, a power of ten),
so the two estimates agree to 1e-9 relative to each record's largest component (as
tests/test_offline.py's `_scale_close`), not bit for bit.
"""

from __future__ import annotations

import csv
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_close, examples, run_cli
from hypothesis import given, settings
from hypothesis import strategies as st

import kinematics as K
from digloop import column_map as CM
from digloop import offline

JOINTS = ("boom", "stick", "bucket")
N = 24
WRENCH = ("fx_n", "fy_n", "mz_nm")


def _standard_log(m: K.Machine) -> dict[str, np.ndarray]:
    """Poses along a sweep of the three cylinders (their angles from the strokes, the strokes
    back from the angles), pressures and payload varying, time at 100 Hz; standard names."""
    s = np.linspace(0.15, 0.85, N)
    cols: dict[str, np.ndarray] = {"time_s": 0.5 + 0.01 * np.arange(N)}
    lengths = np.empty((N, 3))
    for i in range(N):
        mid = [c.length_min_m + (s[i] if k != 1 else 1.0 - s[i]) * (c.length_max_m - c.length_min_m)
               for k, c in enumerate(m.cylinders)]
        lengths[i] = K.ram_lengths(m, K.joint_angles(m, mid))
    for k, j in enumerate(JOINTS):
        cols[f"{j}_length_m"] = lengths[:, k]
    for k, j in enumerate(JOINTS):
        cols[f"{j}_cap_pa"] = 4e6 + 8e6 * s * (k + 1) / 3
        cols[f"{j}_rod_pa"] = 1.5e6 + 1e6 * s[::-1]
    cols["payload_kg"] = np.linspace(0.0, 1200.0, N)
    return cols


def _write_csv(path: Path, cols: dict) -> Path:
    names = list(cols)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        w.writerows([[repr(float(v)) for v in row] for row in zip(*(cols[n] for n in names))])
    return path


def _read(path: Path) -> dict[str, np.ndarray]:
    import pyarrow.parquet as pq

    t = pq.read_table(path)
    return {n: t.column(n).to_numpy() for n in t.column_names}


def _close(a: dict, b: dict, names=tuple(offline.OUTPUT_COLUMNS)) -> None:
    for n in names:
        e = np.asarray(b[n], dtype=float)
        assert_close(a[n], e, rtol=1e-9, atol=1e-9 * float(np.nanmax(np.abs(e))), what=n)


#: the renamed log: column, unit, scale, offset of every signal, and the raw value from SI
RENAMED = {
    "time": ("t", "ms", None, None, lambda v: v * 1e3),
    "boom_length": ("boom_stroke", "mm", None, 1850.0, lambda v: v * 1e3 - 1850.0),
    "stick_length": ("arm_stroke_cm", "mm", 10.0, None, lambda v: v * 1e2),
    "bucket_length": ("tilt_len", "m", None, None, lambda v: v),
    **{f"{j}_{s}": (f"P_{j}_{'head' if s == 'cap' else 'rod'}", "bar", None, None, lambda v: v / 1e5)
       for j in JOINTS for s in ("cap", "rod")},
    "payload": ("load", "t", None, None, lambda v: v / 1e3),
}


def _map_text(spec: dict) -> str:
    lines = []
    for signal, (column, unit, scale, offset, _) in spec.items():
        lines += [f"[{signal}]", f"column = {column!r}".replace("'", '"'), f'unit = "{unit}"']
        lines += [f"scale = {scale!r}"] if scale is not None else []
        lines += [f"offset = {offset!r}"] if offset is not None else []
    return "\n".join(lines) + "\n"


def _renamed(std: dict, spec: dict) -> dict:
    out = {}
    for signal, (column, _unit, _scale, _offset, raw) in spec.items():
        std_name = next(n for n in std if offline._signal(n) == signal)
        out[column] = raw(std[std_name])
    return out


@pytest.fixture(scope="module")
def machine() -> K.Machine:
    return K.default_machine()


@pytest.fixture(scope="module")
def std(machine):
    return _standard_log(machine)


# ------------------------------------------------------------------------- the same wrench


def test_a_renamed_log_through_a_map_gives_the_same_wrench(machine, std, tmp_path):
    offline.estimate_log(_write_csv(tmp_path / "std.csv", std), machine, tmp_path / "std.parquet")
    a = _read(tmp_path / "std.parquet")
    for i in range(N):  # the standard log is the kinematics' own wrench
        w = K.wrench_from_sensors(machine, [std[f"{j}_length_m"][i] for j in JOINTS],
                                  [std[f"{j}_cap_pa"][i] for j in JOINTS], [std[f"{j}_rod_pa"][i] for j in JOINTS],
                                  payload_kg=std["payload_kg"][i])
        assert_close([a[n][i] for n in WRENCH], w, rtol=1e-9, atol=1e-9 * max(map(abs, w)), what=f"sample {i}")
    (tmp_path / "map.toml").write_text(_map_text(RENAMED))
    log = _write_csv(tmp_path / "mine.csv", _renamed(std, RENAMED))
    code, out, err = run_cli(["estimate", str(log), "--columns", str(tmp_path / "map.toml"), "-o", str(tmp_path / "mine.parquet")])
    assert code == 0 and err == "" and f"columns of {tmp_path / 'map.toml'}" in out
    b = _read(tmp_path / "mine.parquet")
    _close(b, a)
    assert np.isfinite(b["gamma_rad"]).all()  # the poses move: every sample has a tangent


def test_transducer_outputs_in_mv_through_a_map_are_calibrated(machine, std, tmp_path):
    volts = {"time_s": std["time_s"], **{f"{j}_length_m": std[f"{j}_length_m"] for j in JOINTS}}
    for k, j in enumerate(JOINTS):
        volts[f"{j}_cap_v"] = machine.cap_cal[k].to_v(std[f"{j}_cap_pa"])
        volts[f"{j}_rod_v"] = machine.rod_cal[k].to_v(std[f"{j}_rod_pa"])
    offline.estimate_log(_write_csv(tmp_path / "v.csv", volts), machine, tmp_path / "v.parquet")
    spec = {f"{j}_{s}": (f"{j}{s}_mv", "mV", None, None, lambda v: v * 1e3) for j in JOINTS for s in ("cap", "rod")}
    mine = {"time_s": std["time_s"], **{f"{j}_length_m": std[f"{j}_length_m"] for j in JOINTS}}
    for signal, (column, *_rest, raw) in spec.items():
        mine[column] = raw(volts[f"{signal}_v"])
    r = offline.estimate_log(_write_csv(tmp_path / "mv.csv", mine), machine, tmp_path / "mv.parquet",
                             CM.parse_column_map(__import__("tomllib").loads(_map_text(spec)), "mv.toml"))
    assert r["pressures"] == "V" and r["columns"] == "mv.toml"
    _close(_read(tmp_path / "mv.parquet"), _read(tmp_path / "v.parquet"))


def test_signals_the_map_leaves_out_keep_their_standard_names(machine, std, tmp_path):
    """Only the time is mapped (and a Parquet log): the rest is read as always, bit for bit."""
    offline.estimate_log(_write_csv(tmp_path / "std.csv", std), machine, tmp_path / "std.parquet")
    cols = dict(std)
    cols["stamp"] = cols.pop("time_s")
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq.write_table(pa.table(cols), tmp_path / "log.parquet")
    cmap = CM.parse_column_map({"time": {"column": "stamp", "unit": "s"}})
    offline.estimate_log(tmp_path / "log.parquet", machine, tmp_path / "out.parquet", cmap)
    a, b = _read(tmp_path / "out.parquet"), _read(tmp_path / "std.parquet")
    for n in a:
        assert np.array_equal(a[n], b[n], equal_nan=True), n


_CHOICES = {
    "time": [("s", 1.0), ("ms", 1e3)],
    "length": [("m", 1.0), ("mm", 1e3)],
    "pressure": [("Pa", 1.0), ("kPa", 1e-3), ("bar", 1e-5), ("MPa", 1e-6), ("psi", 1 / 6894.757293168361)],
    "mass": [("kg", 1.0), ("t", 1e-3)],
}


@settings(max_examples=examples(15))
@given(data=st.data())
def test_any_choice_of_units_gives_the_same_wrench(machine, std, data):
    spec = {}
    for signal, kind in CM.SIGNALS.items():
        if kind == "angle":
            continue  # a log of strokes (a log of link angles: tests/test_link_angles.py)
        if data.draw(st.booleans(), label=f"map {signal}"):
            unit, per_si = data.draw(st.sampled_from(_CHOICES[kind]), label=signal)
            scales = [None, 2.0] if kind == "time" else [None, 2.0, -0.5]  # time must still increase
            scale = data.draw(st.sampled_from(scales), label=f"{signal} scale")
            offset = data.draw(st.sampled_from([None, 0.0, 7.0]), label=f"{signal} offset")

            def raw(v, per_si=per_si, scale=scale, offset=offset):
                return (v * per_si - (offset or 0.0)) / (scale or 1.0)

            spec[signal] = (f"c_{signal}", unit, scale, offset, raw)
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        offline.estimate_log(_write_csv(d / "std.csv", std), machine, d / "std.parquet")
        cols = {n: v for n, v in std.items() if offline._signal(n) not in spec} | _renamed(std, spec)
        (d / "map.toml").write_text(_map_text(spec))
        offline.estimate_log(_write_csv(d / "mine.csv", cols), machine, d / "mine.parquet", CM.load_column_map(d / "map.toml"))
        _close(_read(d / "mine.parquet"), _read(d / "std.parquet"), WRENCH + ("q1_rad", "x_m", "p_n"))


# ------------------------------------------------------------------------------- refusals


@pytest.mark.parametrize("text, message", [
    ('[boom_pressure]\ncolumn = "a"\nunit = "bar"\n', r"\[boom_pressure\]: unknown signal \(the signals: time, boom_length"),
    ('[boom_cap]\ncolumn = "a"\nunit = "atm"\n', r"\[boom_cap\] unit: unknown unit 'atm' \(for boom_cap: Pa, kPa, bar, MPa, psi, V, mV\)"),
    ('[time]\ncolumn = "a"\nunit = "bar"\n', r"\[time\] unit: a unit of the wrong kind 'bar' \(for time: s, ms\)"),
    ('[boom_length]\ncolumn = "a"\nunit = "mV"\n', r"\[boom_length\] unit: a unit of the wrong kind 'mV' \(for boom_length: m, mm\)"),
    ('[payload]\ncolumn = "a"\nunit = "mm"\n', r"\[payload\] unit: a unit of the wrong kind 'mm'"),
    ('[boom_cap]\ncolumn = "a"\nunit = "bar"\nscale = 0\n', r"\[boom_cap\] scale: must be a finite non-zero number, got 0"),
    ('[boom_cap]\ncolumn = "a"\nunit = "bar"\nscale = nan\n', r"\[boom_cap\] scale: must be a finite number, got nan"),
    ('[boom_cap]\ncolumn = "a"\nunit = "bar"\nscale = inf\n', r"\[boom_cap\] scale: must be a finite number, got inf"),
    ('[boom_cap]\ncolumn = "a"\nunit = "bar"\nscale = "2"\n', r"\[boom_cap\] scale: must be a finite number, got '2'"),
    ('[boom_cap]\ncolumn = "a"\nunit = "bar"\noffset = true\n', r"\[boom_cap\] offset: must be a finite number, got True"),
    ('[boom_cap]\nunit = "bar"\n', r"\[boom_cap\] column: missing"),
    ('[boom_cap]\ncolumn = "a"\n', r"\[boom_cap\] unit: missing"),
    ('[boom_cap]\ncolumn = 3\nunit = "bar"\n', r"\[boom_cap\] column: must be a non-empty string, got 3"),
    ('[boom_cap]\ncolumn = "a"\nunit = "bar"\nfactor = 2\n', r"\[boom_cap\] factor: unknown key \(the keys: column, unit, scale, offset\)"),
    ('time = "t"\n', r"time: must be a table"),
    ('[boom_cap]\ncolumn = "P"\nunit = "bar"\n[stick_cap]\ncolumn = "P"\nunit = "bar"\n',
     r"\[stick_cap\] column: 'P' is already the column of \[boom_cap\]"),
    ('[boom_cap]\ncolumn = "a"\nunit = "bar"\n[stick_cap]\ncolumn = "b"\nunit = "mV"\n',
     r"\[stick_cap\] unit: the pressures of one log are all pressures or all transducer outputs, and \[boom_cap\] is a pressure"),
    ('[time\ncolumn = "t"\n', r"not valid TOML"),
])
def test_a_map_the_estimate_cannot_use_is_one_line(tmp_path, text, message):
    (tmp_path / "map.toml").write_text(text)
    with pytest.raises(CM.ColumnMapError, match=rf"^{tmp_path / 'map.toml'}: .*{message}"):
        CM.load_column_map(tmp_path / "map.toml")
    log = _write_csv(tmp_path / "log.csv", _standard_log(K.default_machine()))
    code, out, err = run_cli(["estimate", str(log), "--columns", str(tmp_path / "map.toml"), "-o", str(tmp_path / "e.csv")])
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert str(tmp_path / "map.toml") in err and not (tmp_path / "e.csv").exists()


def test_a_map_file_is_bounded(tmp_path):
    (tmp_path / "big.toml").write_text("# " + "x" * CM.MAX_MAP_BYTES + "\n")
    with pytest.raises(CM.ColumnMapError, match=rf"big\.toml: more than {CM.MAX_MAP_BYTES} bytes: too large for a column map"):
        CM.load_column_map(tmp_path / "big.toml")
    with pytest.raises(CM.ColumnMapError, match=r"nope\.toml: cannot read"):
        CM.load_column_map(tmp_path / "nope.toml")


def test_every_missing_column_is_named_at_once(machine, std, tmp_path):
    cols = _renamed(std, RENAMED)
    for c in ("P_boom_head", "tilt_len"):
        del cols[c]
    (tmp_path / "map.toml").write_text(_map_text({s: v for s, v in RENAMED.items() if s != "stick_length"}))
    log = _write_csv(tmp_path / "log.csv", cols)
    code, out, err = run_cli(["estimate", str(log), "--columns", str(tmp_path / "map.toml"), "-o", str(tmp_path / "e.csv")])
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    m = str(tmp_path / "map.toml")
    assert (f"log.csv: missing columns 'stick_length_m' (or 'meas_stick_length_m'), 'tilt_len' ([bucket_length] column "
            f"of {m}), 'P_boom_head' ([boom_cap] column of {m})") in err
    # the pressures a map leaves out are of its kind
    cmap = CM.parse_column_map({"boom_cap": {"column": "x", "unit": "mV"}}, "v.toml")
    with pytest.raises(offline.LogError, match=r"'boom_rod_v' \(or 'meas_boom_rod_v'\).*the pressures not in v\.toml "
                                               r"need their \*_v columns"):
        offline.read_log(_write_csv(tmp_path / "pa.csv", {**std, "x": std["boom_cap_pa"]}), cmap)
    cmap = CM.parse_column_map({"payload": {"column": "load", "unit": "t"}}, "p.toml")
    with pytest.raises(offline.LogError, match=r"missing column 'load' \(\[payload\] column of p\.toml\)$"):
        offline.read_log(_write_csv(tmp_path / "std.csv", std), cmap)


def test_a_mapped_column_that_is_another_signals_standard_column_is_refused(std, tmp_path):
    cmap = CM.parse_column_map({"boom_cap": {"column": "stick_cap_pa", "unit": "Pa"}}, "m.toml")
    with pytest.raises(offline.LogError, match=r"^m\.toml: \[boom_cap\] column: 'stick_cap_pa' is also the column of "
                                               r"stick_cap \(its standard name\); map stick_cap to its own column$"):
        offline.read_log(_write_csv(tmp_path / "std.csv", std), cmap)
    # its own standard column, in another unit, is fine
    cmap = CM.parse_column_map({"time": {"column": "time_s", "unit": "ms"}}, "m.toml")
    assert_close(offline.read_log(tmp_path / "std.csv", cmap).time_s, std["time_s"] * 1e-3)


def test_a_scale_that_makes_time_run_backwards_names_the_row(std, tmp_path):
    cmap = CM.parse_column_map({"time": {"column": "time_s", "unit": "s", "scale": -1.0}}, "m.toml")
    with pytest.raises(offline.LogError, match=r"column 'time_s', data row 2: time -0\.51 s does not increase"):
        offline.read_log(_write_csv(tmp_path / "std.csv", std), cmap)


def test_the_help_documents_the_map():
    code, out, _ = run_cli(["estimate", "--help"])
    assert code == 0 and "--columns MAP.toml" in out
    for word in ("[time]", 'unit = "bar"', "offset = 1850.0", "psi", "mV", "payload: kg, t", "scale"):
        assert word in out, word


def test_the_psi_factor():
    assert math.isclose(CM.UNITS["pressure"]["psi"], 0.45359237 * 9.80665 / 0.0254**2, rel_tol=1e-15)
