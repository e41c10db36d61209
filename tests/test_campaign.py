"""Campaigns and run logs: ``digloop dig --runs/--learn/--jobs/--out`` end to end, the Parquet
run log's columns, units and values, summary.json, and the errors of bad logs and options."""

from __future__ import annotations

import contextlib
import io
import json
import math

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import kinematics as K
from runlog import log as runlog
from digloop.cli import main


def _run(argv: list[str]) -> tuple[int, str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(argv)
    return code, out.getvalue()


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    """Two loam digs (seeds 7, 8) with run logs, in two processes; and the same in one."""
    out2 = tmp_path_factory.mktemp("jobs2")
    out1 = tmp_path_factory.mktemp("jobs1")
    code2, text2 = _run(["dig", "--runs", "2", "--seed", "7", "--jobs", "2", "--out", str(out2), "--json"])
    code1, text1 = _run(["dig", "--runs", "2", "--seed", "7", "--jobs", "1", "--out", str(out1), "--json"])
    assert code1 == code2 == 0
    return out1, out2, json.loads(text1), json.loads(text2)


def test_a_campaign_writes_a_log_per_run_and_the_summary(campaign):
    out1, _, summary, _ = campaign
    assert sorted(p.name for p in out1.iterdir()) == ["run_0007.parquet", "run_0008.parquet", "summary.json"]
    on_disk = json.loads((out1 / "summary.json").read_text())
    assert on_disk == summary and on_disk["format"] == "digloop-campaign" and on_disk["scenario"] == "loam"
    assert [r["seed"] for r in on_disk["runs"]] == [7, 8] and [r["log"] for r in on_disk["runs"]] == ["run_0007.parquet", "run_0008.parquet"]
    cap = K.default_machine().bucket_capacity_m3
    for r in on_disk["runs"]:
        assert r["finished"] and 0.5 < r["fill_frac"] <= 1.2 and r["fill_m3"] == pytest.approx(r["fill_frac"] * cap)
        assert r["relief_time_s"] >= 0.0 and r["dig_time_s"] > 3.0 and r["peak_digging_force_n"] > 10e3
        assert r["estimator_rms_error_n"] > 0.0 and r["time_above_band_s"] == 0.0 and r["envelope"] is None
    assert on_disk["mean"]["fill_frac"] == pytest.approx(np.mean([r["fill_frac"] for r in on_disk["runs"]]))
    assert on_disk["envelope"] is None


def test_two_processes_give_the_same_campaign_as_one(campaign):
    out1, out2, s1, s2 = campaign
    assert s1 == s2
    assert (out1 / "summary.json").read_bytes() == (out2 / "summary.json").read_bytes()
    a, _ = runlog.read_run_log(out1 / "run_0008.parquet")
    b, _ = runlog.read_run_log(out2 / "run_0008.parquet")
    for name in a.column_names:  # NaN-aware: NaN marks values a tick does not have
        x, y = a.column(name), b.column(name)
        if pa.types.is_floating(x.type):
            assert np.array_equal(x.to_numpy(), y.to_numpy(), equal_nan=True), name
        else:
            assert x.to_pylist() == y.to_pylist(), name


def test_the_run_log_has_every_column_with_its_unit_and_the_run_s_values(campaign):
    out1, _, summary, _ = campaign
    table, meta = runlog.read_run_log(out1 / "run_0007.parquet")
    assert table.schema.names == list(runlog.COLUMNS)
    for name, (unit, _) in runlog.COLUMNS.items():
        assert table.schema.field(name).metadata[b"unit"].decode() == unit
    assert meta["format"] == "digloop-runlog" and meta["seed"] == 7 and meta["machine_source"] == "default"
    assert meta["summary"]["fill_frac"] == summary["runs"][0]["fill_frac"]
    t = {n: table.column(n).to_numpy(zero_copy_only=False) for n in ("tick", "time_s", "est_p_n", "true_fill_frac", "boom_cap_pa",
                                                                     "meas_boom_cap_v", "mode")}
    assert (np.diff(t["tick"]) == 1).all() and np.allclose(np.diff(t["time_s"]), meta["control_period_s"])
    dig = t["mode"] == "dig"
    assert dig.sum() > 300 and np.isfinite(t["est_p_n"][dig]).all()
    assert t["true_fill_frac"][-1] == pytest.approx(summary["runs"][0]["fill_frac"])
    # the sensed pressure is the transducer's volts through the machine's calibration
    cal = K.default_machine().cap_cal[0]
    assert np.allclose(t["boom_cap_pa"], [cal.to_pa(v) for v in t["meas_boom_cap_v"]], rtol=1e-12)
    terrain = table.column("true_terrain_heights_m").to_pylist()
    kept = [k for k, h in enumerate(terrain) if h is not None]
    assert kept[:3] == [0, meta["terrain_every"], 2 * meta["terrain_every"]]
    assert min(terrain[kept[-1]]) < -0.2  # the cut is in the last profile


def test_learn_first_then_dig_with_the_envelope(tmp_path):
    code, text = _run(["dig", "--runs", "1", "--seed", "3", "--learn", "2", "--out", str(tmp_path), "--json", "--jobs", "1"])
    assert code == 0
    s = json.loads(text)
    assert (tmp_path / "envelope.json").is_file() and s["envelope"] == str(tmp_path / "envelope.json")
    import envelope

    env = envelope.load(tmp_path / "envelope.json")
    assert env.meta.runs == (1000, 1001) and sorted(p.name for p in (tmp_path / "learn").iterdir())[:2] == ["run_1000.parquet", "run_1001.parquet"]
    table, _ = runlog.read_run_log(tmp_path / "run_0003.parquet")
    band = table.column("band_hi_n").to_numpy()
    assert np.isfinite(band[table.column("mode").to_numpy(zero_copy_only=False) == "dig"]).all()


@pytest.mark.parametrize(("argv", "names"), [
    (["dig", "--spawn", "--jobs", "2"], "--spawn"),
    (["dig", "--learn", "2", "--envelope", "x.json"], "--learn"),
    (["dig", "--runs", "0"], "--runs"),
    (["dig", "--jobs", "0"], "--jobs"),
    (["dig", "--rrd", "/no/such/dir/x.rrd"], "--rrd"),
])
def test_bad_campaign_options_are_one_line_and_exit_2(capsys, argv, names):
    try:
        code = main(argv)
    except SystemExit as e:  # argparse's own checks exit from inside
        code = e.code
    assert code == 2
    err = capsys.readouterr().err
    assert names in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_out_that_is_a_file_is_an_error(tmp_path, capsys):
    f = tmp_path / "f"
    f.write_text("")
    assert main(["dig", "--out", str(f)]) == 2
    assert "--out" in capsys.readouterr().err


# ------------------------------------------------------------------------------------ bad logs


@pytest.fixture(scope="module")
def good_log(campaign):
    return campaign[0] / "run_0007.parquet"


def test_a_file_that_is_not_parquet_is_named(tmp_path):
    bad = tmp_path / "x.parquet"
    bad.write_text("tick,time_s\n1,0.0\n")
    with pytest.raises(runlog.RunLogError, match=r"x\.parquet: not a readable Parquet file"):
        runlog.read_run_log(bad)


def test_a_truncated_log_is_named(tmp_path, good_log):
    cut = tmp_path / "cut.parquet"
    data = good_log.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(runlog.RunLogError, match=r"cut\.parquet: not a readable Parquet file"):
        runlog.read_run_log(cut)


def test_a_parquet_file_that_is_not_a_run_log_or_of_another_version(tmp_path, good_log):
    other = tmp_path / "other.parquet"
    pq.write_table(pa.table({"a": [1.0]}), other)
    with pytest.raises(runlog.RunLogError, match="other.parquet: format: not a digloop-runlog file"):
        runlog.read_run_log(other)
    table, meta = runlog.read_run_log(good_log)
    v2 = tmp_path / "v2.parquet"
    pq.write_table(table.replace_schema_metadata({b"digloop": json.dumps({**meta, "version": 2}).encode()}), v2)
    with pytest.raises(runlog.RunLogError, match="v2.parquet: version: expected 1, got 2"):
        runlog.read_run_log(v2)
    short = tmp_path / "short.parquet"
    pq.write_table(table.drop_columns(["est_p_n", "band_lo_n"]), short)
    with pytest.raises(runlog.RunLogError, match="short.parquet: missing column 'est_p_n' \\(and 1 more\\)"):
        runlog.read_run_log(short)


def test_a_column_of_the_wrong_type_is_named_and_a_lossless_one_is_cast(tmp_path, good_log):
    """A column whose type cannot become the schema's without changing a value (text, or a
    float where an integer belongs) is named with both types; a narrower numeric one (float32
    for float64) reads as the schema's type."""
    table, meta = runlog.read_run_log(good_log)
    md = table.schema.metadata
    i = table.schema.get_field_index("est_p_n")
    texts = table.set_column(i, "est_p_n", pa.array([str(v) for v in table.column("est_p_n").to_pylist()]))
    bad = tmp_path / "text.parquet"
    pq.write_table(texts.replace_schema_metadata(md), bad)
    with pytest.raises(runlog.RunLogError, match=r"text\.parquet: column 'est_p_n': string, expected double"):
        runlog.read_run_log(bad)
    int_col = next(f.name for f in runlog.SCHEMA if pa.types.is_integer(f.type))
    j = table.schema.get_field_index(int_col)
    halves = table.set_column(j, int_col, pa.array([v + 0.5 for v in table.column(int_col).to_pylist()], pa.float64()))
    frac = tmp_path / "frac.parquet"
    pq.write_table(halves.replace_schema_metadata(md), frac)
    with pytest.raises(runlog.RunLogError, match=rf"frac\.parquet: column '{int_col}': double, expected "):
        runlog.read_run_log(frac)
    narrow = table.set_column(i, "est_p_n", table.column("est_p_n").cast(pa.float32()))
    small = tmp_path / "narrow.parquet"
    pq.write_table(narrow.replace_schema_metadata(md), small)
    again, _ = runlog.read_run_log(small)
    assert again.schema.field("est_p_n").type == pa.float64()
    assert again.column("est_p_n").to_pylist() == table.column("est_p_n").cast(pa.float32()).cast(pa.float64()).to_pylist()


def test_a_log_from_before_the_added_columns_reads_with_nulls(tmp_path, good_log):
    """A version-1 log written before `runlog.ADDED_COLUMNS` existed (the IMUs, the payload σ,
    the true q̈ and friction) reads: those columns are there, all null, the others unchanged."""
    table, meta = runlog.read_run_log(good_log)
    old = tmp_path / "old.parquet"
    pq.write_table(table.drop_columns(list(runlog.ADDED_COLUMNS)), old)
    again, meta2 = runlog.read_run_log(old)
    assert set(again.column_names) == set(runlog.COLUMNS) and meta2 == meta
    for n in runlog.ADDED_COLUMNS:
        assert again.column(n).null_count == again.num_rows
    assert again.column("est_p_n").equals(table.column("est_p_n"))


def test_an_interrupted_write_leaves_the_previous_log(tmp_path, good_log, monkeypatch):
    table, _ = runlog.read_run_log(good_log)
    path = tmp_path / "run.parquet"
    runlog.write_run_log(table, path)
    before = path.read_bytes()

    def broken(t, f, **kw):
        f.write(b"PAR1 half a file")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pq, "write_table", broken)
    with pytest.raises(OSError):
        runlog.write_run_log(table, path)
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["run.parquet"]


def test_the_recorder_rejects_a_bad_terrain_interval():
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="^terrain_every:"):
            runlog.RunLogRecorder(bad)


def test_every_column_is_documented_with_a_unit_or_none():
    for name, (unit, what) in runlog.COLUMNS.items():
        assert what and isinstance(unit, str), name
        assert not (name.endswith("_m") and unit != "m") or "terrain" in name
        assert not (name.endswith("_pa") and unit != "Pa"), name
    assert not math.isnan(runlog.VERSION)


def test_an_envelope_from_run_logs_is_the_envelope_of_those_digs(campaign, tmp_path):
    """``digloop envelope learn LOG… -o FILE`` learns from the recorded digs what learning from
    the digs themselves gives (the run log holds the channels the recorder takes)."""
    import envelope
    from digloop.envelopes import learn_from_digs

    out1 = campaign[0]
    path = tmp_path / "env.json"
    code, text = _run(["envelope", "learn", str(out1 / "run_0007.parquet"), str(out1 / "run_0008.parquet"), "--bins", "20", "-o", str(path)])
    assert code == 0 and "2 run logs" in text
    from_logs = envelope.load(path)
    direct = learn_from_digs("loam", runs=2, seed=7, n_bins=20)
    assert from_logs.meta.runs == direct.meta.runs == (7, 8)
    for c in envelope.CHANNELS:
        for stat in ("min", "max", "mean"):
            assert np.array_equal(from_logs.statistic(c, stat), direct.statistic(c, stat), equal_nan=True), (c, stat)


def test_learning_from_logs_and_runs_at_once_or_a_bad_log_is_an_error(campaign, tmp_path, capsys):
    log = str(campaign[0] / "run_0007.parquet")
    assert main(["envelope", "learn", log, "--runs", "2", "-o", str(tmp_path / "e.json")]) == 2
    assert "--runs" in capsys.readouterr().err
    assert main(["envelope", "learn", "-o", str(tmp_path / "e.json")]) == 2
    assert "--runs: required" in capsys.readouterr().err
    bad = tmp_path / "bad.parquet"
    bad.write_text("nope")
    assert main(["envelope", "learn", str(bad), "-o", str(tmp_path / "e.json")]) == 2
    assert "bad.parquet: not a readable Parquet file" in capsys.readouterr().err
    assert not (tmp_path / "e.json").exists()


def test_a_campaign_recording_and_a_replay_of_its_logs(campaign, tmp_path, capsys):
    """``--rrd`` records the digs of the campaign (from their run logs) and ``digloop replay``
    records any run logs; what the recording holds is `tests/test_viz.py`'s part."""
    from rerun.chunk import RrdReader

    rrd = tmp_path / "digs.rrd"
    code, text = _run(["dig", "--runs", "1", "--seed", "7", "--rrd", str(rrd), "--quiet"])
    assert code == 0 and f"open it with: rerun {rrd}" in text and rrd.stat().st_size > 10_000
    paths = {c.entity_path for c in RrdReader(rrd).stream().to_chunks()}
    assert any(p.startswith("/runs/seed_0007") for p in paths), sorted(paths)[:5]
    logs = [str(campaign[0] / "run_0007.parquet"), str(campaign[0] / "run_0008.parquet")]
    code, text = _run(["replay", *logs, "--rrd", str(tmp_path / "two.rrd")])
    assert code == 0 and "recording of 2 run(s)" in text
    paths = {c.entity_path for c in RrdReader(tmp_path / "two.rrd").stream().to_chunks()}
    assert {p.split("/")[2] for p in paths if p.startswith("/runs/")} == {"seed_0007", "seed_0008"}
    assert main(["replay", str(tmp_path / "missing.parquet"), "--rrd", str(tmp_path / "x.rrd")]) == 2
    assert "missing.parquet: no such file" in capsys.readouterr().err
