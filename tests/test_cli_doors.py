"""The command line as a newcomer meets it: hints that work, shipped scenarios that do what
their descriptions say, strict JSON of one shape, bounded options, and the same doors on every
command (``-o/--out``, ``.rrd`` recordings, folders of run logs, machine names, estimate's
columns and its rows without an estimate)."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import kinematics as K
from conftest import run_cli
from digloop import campaign, cli
from sim.scenario import load_scenario, shipped_scenarios


def _strict(text: str):
    """``text`` as strict JSON: NaN, Infinity and -Infinity refused."""
    def refuse(name):
        raise AssertionError(f"not strict JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def _one_line_error(code, out: str, err: str, names: str) -> None:
    assert code == 2 and out == "", (code, out, err)
    assert len(err.strip().splitlines()) == 1 and names in err and "Traceback" not in err, err


@pytest.fixture(scope="module")
def tiny_scenario(tmp_path_factory) -> str:
    """loam, 0.3 s: a dig that writes a run log in a fraction of a second."""
    from importlib import resources

    d = tmp_path_factory.mktemp("tiny")
    text = resources.files("sim").joinpath("scenarios", "loam.toml").read_text(encoding="utf-8")
    assert "duration_s = 12.0" in text
    path = d / "tiny.toml"
    path.write_text(text.replace("duration_s = 12.0", "duration_s = 0.3"))
    return str(path)


@pytest.fixture(scope="module")
def two_logs(tiny_scenario, tmp_path_factory):
    """``digloop dig --runs 2 -o DIR --json`` of the tiny scenario: (DIR, its JSON)."""
    d = tmp_path_factory.mktemp("runs") / "runs"
    code, out, err = run_cli(["dig", "--scenario", tiny_scenario, "--runs", "2", "--jobs", "1", "-o", str(d), "--json"])
    assert code == 0, err
    return d, out


# ------------------------------------------------------------------------------------ hints that work


def test_the_run_log_hint_runs_where_digloop_is_installed(tiny_scenario, tmp_path):
    code, out, _ = run_cli(["dig", "--scenario", tiny_scenario, "-o", str(tmp_path / "runs"), "--quiet"])
    assert code == 0 and "pandas" not in out
    line = next(t for t in out.splitlines() if t.startswith("run logs and summary.json in"))
    statement = line.split("read a run log in Python with: ", 1)[1]
    scope: dict = {}
    exec(statement, scope)  # the printed statement, as a user pastes it
    assert scope["table"].num_rows > 10 and scope["meta"]["seed"] == 1


def test_the_recording_hint_names_a_viewer_that_is_installed(tiny_scenario, tmp_path):
    rrd = tmp_path / "digs.rrd"
    code, out, _ = run_cli(["dig", "--scenario", tiny_scenario, "--rrd", str(rrd), "--quiet"])
    assert code == 0 and f"open it with: rerun {rrd}" in out and rrd.is_file()
    # rerun-sdk installs the viewer's command beside the interpreter
    assert shutil.which("rerun", path=os.path.dirname(sys.executable)) is not None


# ------------------------------------------------------------------------------------ shipped scenarios


def _promise_faults(r: dict) -> None:
    faults = [what for _, what in r["sensor_faults"]]
    assert faults[0] == "all: stale" and faults[-1] == "stick.cap: wire_break"
    assert {"stick.imu: missing", "stick.imu: stuck"} <= set(faults)
    times = dict((what, t) for t, what in r["sensor_faults"])
    assert 1.0 <= times["all: stale"] < 1.2 and 2.5 <= times["stick.imu: missing"] < 3.0 and times["stick.cap: wire_break"] == 5.0
    assert "safe stop: watchdog" in r["intervention_reasons"]  # the stale stream: stopped, not latched …
    assert r["stopped"] and r["stop_reasons"] == ["pressure_sensor"]  # … and the wire break ends the dig
    assert r["stop_causes"] == ["stick.cap: wire_break (0.05 V < 0.20 V)"] and r["sim_time_s"] < 5.1


def _promise_probe(r: dict) -> None:
    # the estimator check in the air: it finishes, and the carry weighs an empty bucket
    assert r["finished"] and not r["stopped"] and r["fill_frac"] == 0.0 and r["sensor_faults"] == []
    assert abs(r["payload_est_kg"]) < 3.0 * r["payload_sigma_kg"] and r["estimator_rms_error_frac"] < 0.1


def _clean_dig(r: dict) -> None:
    assert r["finished"] and r["fill_frac"] > 0.5 and r["safety_interventions"] == 0 and r["sensor_faults"] == []


def _hard_ground(r: dict) -> None:
    assert r["relief_time_s"] > 1.0 and r["peak_digging_force_n"] > 140e3 and r["sensor_faults"] == []


#: what each shipped scenario's description promises, and how long a dig must run to show it
PROMISES = {
    "boulder": (7.0, lambda r: r["relief_time_s"] > 1.0 and r["peak_digging_force_n"] > 140e3),
    "clay_lens": (7.0, lambda r: r["relief_time_s"] > 1.0),
    "faults": (None, _promise_faults),
    "free_motion": (None, lambda r: r["finished"] and r["fill_frac"] == 0.0 and r["safety_interventions"] == 0),
    "loam": (None, _clean_dig),
    "loam_mismatch": (None, _clean_dig),
    "low_ground": (None, lambda r: r["finished"] and 0.0 < r["fill_frac"] < 0.6),  # the bucket passes over the low ground
    "probe": (None, _promise_probe),
    "rocky": (None, lambda r: r["relief_time_s"] > 0.0),  # a rock holds the bucket at relief
    "stiff_clay": (7.0, _hard_ground),
    "stiff_clay_mismatch": (7.0, _hard_ground),
}


def test_every_shipped_scenario_has_its_promise_checked():
    assert sorted(PROMISES) == sorted(shipped_scenarios())


@pytest.mark.parametrize("name", sorted(PROMISES))
def test_a_shipped_scenario_does_what_its_description_says(name, monkeypatch):
    """``digloop dig --scenario NAME --json`` at the scenario's own seed, cut short where the
    promise is kept by then."""
    import sim.scenario

    duration, promise = PROMISES[name]
    if duration is not None:  # where the command loads it
        load = sim.scenario.load_scenario
        monkeypatch.setattr(sim.scenario, "load_scenario",
                            lambda n: dataclasses.replace(load(n), duration_s=duration) if n == name else load(n))
    code, out, err = run_cli(["dig", "--scenario", name, "--json"])
    assert code == 0, err
    doc = _strict(out)
    assert doc["scenario"] == name and doc["runs"][0]["seed"] == load_scenario(name).seed
    assert promise(doc["runs"][0]) is not False, doc["runs"][0]


def test_the_printout_says_why_a_dig_stopped(monkeypatch):
    code, out, _ = run_cli(["dig", "--scenario", "faults"])
    head = out.splitlines()[0]
    assert code == 0 and head.endswith("— stopped by the supervisor at t = 5.01 s: stick.cap: wire_break "
                                       "(0.05 V < 0.20 V) (latched: pressure_sensor)"), head
    faults = next(t for t in out.splitlines() if t.strip().startswith("sensor faults (first seen)"))
    assert "all: stale at 1.05 s" in faults and faults.rstrip().endswith("stick.cap: wire_break at 5.00 s")


# ------------------------------------------------------------------------------------ strict JSON, one shape


def test_one_dig_and_a_campaign_print_the_same_record(two_logs, tiny_scenario):
    d, out = two_logs
    many = _strict(out)
    assert many == _strict((d / "summary.json").read_text())
    code, one_text, _ = run_cli(["dig", "--scenario", tiny_scenario, "--json"])
    one = _strict(one_text)
    assert code == 0 and set(one) == set(many) == {"format", "version", "scenario", "machine", "envelope", "calibration",
                                                     "runs", "mean"}
    assert list(one["runs"][0]) == list(many["runs"][0]) == list(campaign.RUN_FIELDS)
    assert one["runs"][0] == {**many["runs"][0], "log": None}  # the same dig, seed 1, without its log file
    assert [r["log"] for r in many["runs"]] == ["run_0001.parquet", "run_0002.parquet"]


def test_a_figure_a_run_does_not_have_is_null(monkeypatch):
    """NaN (never carried, no direction error) and ±inf become null, never NaN or Infinity."""
    from digloop.experiment import DigSummary

    fake = DigSummary(scenario="loam", machine="m", seed=1, finished=False, stopped=True, stop_reasons=("pressure_sensor",),
                      sim_time_s=1.0, dig_time_s=0.5, fill_frac=0.0, payload_kg=0.0, peak_digging_force_n=0.0,
                      peak_digging_force_est_n=0.0, estimator_rms_error_n=math.nan, estimator_rms_error_frac=math.nan,
                      direction_error_deg=math.nan, tracking_rms_m=math.nan, tracking_max_m=math.inf,
                      safety_interventions=0, intervention_reasons=(), tick_median_us=1.0, tick_p99_us=2.0)
    monkeypatch.setattr(campaign, "run_dig", lambda *a, **k: fake)
    code, out, _ = run_cli(["dig", "--json"])
    run = _strict(out)["runs"][0]
    assert code == 0 and run["payload_est_kg"] is None and run["tracking_max_m"] is None and run["direction_error_deg"] is None
    assert _strict(out)["mean"]["payload_est_kg"] is None


def test_rate_estimate_and_envelope_show_print_strict_json(tmp_path):
    import envelope as E
    import numpy as np

    code, out, _ = run_cli(["rate", "--json"])
    assert code == 0 and _strict(out)["bucket_force_n"] > 0
    log = _log(tmp_path / "log.csv")
    code, out, _ = run_cli(["estimate", str(log), "-o", str(tmp_path / "e.csv"), "--json"])
    assert code == 0 and _strict(out)["rows_nan"] == 3
    rng = np.random.default_rng(3)
    s = np.linspace(0.0, 1.0, 12)
    runs = [E.run_from_samples(s, {c: rng.normal(1e4, 2e3, 12) for c in E.CHANNELS}) for _ in range(3)]
    E.save(E.learn(runs, 40, run_ids=[1, 2, 3], machine="m", plan="p", soil="loam"), tmp_path / "env.json")  # empty bins
    code, out, _ = run_cli(["envelope", "show", str(tmp_path / "env.json"), "--json"])
    assert code == 0 and _strict(out)["empty_bins"] > 0


def test_excite_prints_strict_json(monkeypatch, tmp_path):
    import runlog
    from digloop import excitation as EX

    nan3 = (math.nan,) * 3
    summary = EX.ExcitationSummary("free_motion", "m", 5, 20.0, False, (), nan3, (0.5,) * 3, nan3, 1.0)
    monkeypatch.setattr(EX, "run_excitation", lambda *a, **k: (None, summary))
    monkeypatch.setattr(runlog, "write_run_log", lambda table, path: None)
    code, out, _ = run_cli(["excite", "--duration", "20", "-o", str(tmp_path / "e.parquet"), "--json"])
    assert code == 0 and _strict(out)["tracking_rms_m"] == [None, None, None]


def test_strict_json_nulls_what_json_cannot_hold():
    from runlog.jsonout import dumps, strict_json

    assert strict_json({"a": (math.nan, math.inf, -math.inf, 1.5), "p": Path("x/y")}) == {"a": [None, None, None, 1.5], "p": "x/y"}
    import numpy as np

    assert _strict(dumps({"v": np.float64("nan"), "n": np.int64(3), "b": np.bool_(True)})) == {"v": None, "n": 3, "b": True}


# ------------------------------------------------------------------------------------ bounded options

OUT_OF_RANGE = [
    # argv, the option the one line names
    (["dig", "--seed", str(2**32)], "--seed"),
    (["dig", "--seed", "1e3"], "--seed"),
    (["dig", "--runs", "0"], "--runs"),
    (["dig", "--runs", "10000001"], "--runs"),
    (["dig", "--learn", "0"], "--learn"),
    (["dig", "--jobs", "4097"], "--jobs"),
    (["envelope", "learn", "--bins", "0", "-o", "x.json"], "--bins"),
    (["envelope", "learn", "--seed", "-1", "-o", "x.json"], "--seed"),
    (["envelope", "learn", "--runs", "99999999999999999999", "-o", "x.json"], "--runs"),
    (["excite", "--duration", "1e9", "-o", "x.parquet"], "--duration: must be a number of seconds from 20 to 300"),
    (["excite", "--duration", "100000", "-o", "x.parquet"], "--duration"),
    (["excite", "--duration", "19.9", "-o", "x.parquet"], "--duration"),
    (["excite", "--duration", "inf", "-o", "x.parquet"], "--duration"),
    (["excite", "--duration", "nan", "-o", "x.parquet"], "--duration"),
    (["excite", "--seed", "-3", "-o", "x.parquet"], "--seed"),
]


@pytest.mark.parametrize("argv, names", OUT_OF_RANGE, ids=[" ".join(a) for a, _ in OUT_OF_RANGE])
def test_a_value_out_of_its_range_is_one_line_naming_the_option(argv, names, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _one_line_error(*run_cli(argv), names)


def test_the_edges_of_the_ranges_are_taken():
    from digloop._args import MAX_SEED
    from digloop.excitation import EXCITE_MAX_DURATION_S, EXCITE_MIN_DURATION_S

    p = cli.build_parser()
    args = p.parse_args(["dig", "--seed", str(MAX_SEED), "--runs", str(cli.MAX_RUNS), "--jobs", str(cli.MAX_JOBS)])
    assert (args.seed, args.runs, args.jobs) == (MAX_SEED, cli.MAX_RUNS, cli.MAX_JOBS)
    for d in (EXCITE_MIN_DURATION_S, EXCITE_MAX_DURATION_S):
        assert p.parse_args(["excite", "--duration", repr(d), "-o", "x.parquet"]).duration == d


def test_excite_and_calibrate_share_the_shortest_excitation():
    """One constant: the excitation's design refuses below it, as the option does."""
    from digloop import excitation as EX
    from kinematics.identify import CalibrationError

    with pytest.raises(CalibrationError, match="duration_s: must be a number of seconds from 20 to 300"):
        EX.excitation_design(K.default_machine(), EX.EXCITE_MIN_DURATION_S - 0.5)
    EX.excitation_design(K.default_machine(), EX.EXCITE_MIN_DURATION_S)


def test_excite_shows_its_progress(monkeypatch, tmp_path):
    from digloop import excitation as EX
    from kinematics.identify import CalibrationError

    seen = []

    def fake(sc, m, seed, duration_s, machine_source=None, progress=None):
        for _ in range(int(duration_s)):
            progress(1.0)
        seen.append(duration_s)
        raise CalibrationError("stop here")

    monkeypatch.setattr(EX, "run_excitation", fake)
    code, _, err = run_cli(["excite", "--duration", "25", "-o", str(tmp_path / "e.parquet")])
    assert code == 2 and seen == [25.0] and "excitation" in err and "25.0/25.0" in err
    code, _, err = run_cli(["excite", "--duration", "25", "--quiet", "-o", str(tmp_path / "e.parquet")])
    assert code == 2 and err == "digloop: stop here\n"


# ------------------------------------------------------------------------------------ the doors


@pytest.mark.parametrize("command, old", [
    (["estimate", "log.csv"], "--output"), (["excite"], "--output"), (["calibrate", "log.parquet"], "--output"),
    (["envelope", "learn", "--runs", "1"], "--output"), (["replay", "runs"], "--rrd"), (["dig"], None),
])
def test_every_primary_output_is_o_or_out(command, old):
    p = cli.build_parser()
    path = "x.rrd" if command[0] == "replay" else "x.out"
    for flag in ("-o", "--out") + ((old,) if old else ()):
        assert p.parse_args([*command, flag, path]).out == path, flag
    words = [w for w in command if not w.endswith((".csv", ".parquet")) and w not in ("runs", "--runs", "1")]
    code, text, _ = run_cli([*words, "--help"])
    assert code == 0 and "-o PATH, --out PATH" in text
    assert old is None or old not in text.replace("--rrd FILE.rrd", "")  # the old name works, unshown


@pytest.mark.parametrize("argv, names", [
    (["dig", "--rrd", "digs.txt"], "argument --rrd: a Rerun recording's file name must end in .rrd, got 'digs.txt'"),
    (["replay", "run_0001.parquet", "-o", "r"], "argument -o/--out: a Rerun recording's file name must end in .rrd"),
    (["replay", "run_0001.parquet", "--rrd", "r.parquet"], "argument --rrd: a Rerun recording's file name must end in .rrd"),
    (["replay", "run_0001.parquet"], "one of the arguments -o/--out is required"),
])
def test_a_recording_is_a_dot_rrd_file(argv, names):
    _one_line_error(*run_cli(argv), names)


def test_replay_takes_a_folder_of_run_logs(two_logs, tmp_path):
    d, _ = two_logs
    rrd = tmp_path / "r.rrd"
    code, out, err = run_cli(["replay", str(d), "-o", str(rrd)])
    assert code == 0, err
    assert out == (f"recording of 2 run(s) (2 from {d}/ (run_0001.parquet … run_0002.parquet)): {rrd} — "
                   f"open it with: rerun {rrd}\n")
    assert rrd.stat().st_size > 10_000
    code, out, _ = run_cli(["replay", str(d / "run_0002.parquet"), "--rrd", str(tmp_path / "old.rrd")])  # the old door
    assert code == 0 and out.startswith("recording of 1 run(s): ")


def test_replay_of_a_folder_without_run_logs_is_one_line(tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "empty" / "summary.json").write_text("{}")
    _one_line_error(*run_cli(["replay", str(tmp_path / "empty"), "-o", str(tmp_path / "r.rrd")]),
                    f"{tmp_path / 'empty'}: no run logs (run_*.parquet) in this folder")


@pytest.mark.parametrize("argv", [
    ["rate", "--machine", "minii"], ["dig", "--machine", "defualt"], ["excite", "--machine", "mni", "-o", "e.parquet"],
    ["estimate", "log.csv", "--machine", "big", "-o", "e.csv"], ["envelope", "learn", "--runs", "1", "--machine", "x1", "-o", "e.json"],
])
def test_a_mistyped_machine_lists_the_shipped_ones(argv, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    _log(tmp_path / "log.csv")
    name = argv[argv.index("--machine") + 1]
    _one_line_error(*run_cli(argv), f"{name}: no shipped machine of that name (shipped: {', '.join(K.shipped_machine_names())})")


def test_a_machine_file_is_still_a_path(tmp_path, capsys):
    path = tmp_path / "minii"  # a plain word that is a file: the file
    path.write_bytes((Path(K.__file__).parent / "machines" / "mini.toml").read_bytes())
    code, out, _ = run_cli(["rate", "--machine", str(path)])
    assert code == 0 and out.startswith(f"machine: {K.shipped_machine('mini').name}")


def test_estimate_help_lists_the_columns():
    code, out, _ = run_cli(["estimate", "--help"])
    assert code == 0
    for column in ("time_s", "boom_length_m", "bucket_length_m", "boom_cap_pa", "bucket_rod_pa", "boom_cap_v", "payload_kg", "meas_"):
        assert column in out, column


def test_estimate_names_every_missing_column_at_once(tmp_path):
    path = tmp_path / "few.csv"
    path.write_text("time_s,boom_length_m,boom_cap_pa\n0.0,3.0,1e6\n")
    code, out, err = run_cli(["estimate", str(path), "-o", str(tmp_path / "e.csv")])
    _one_line_error(code, out, err, "missing columns 'stick_length_m' (or 'meas_stick_length_m'), 'bucket_length_m'")
    for c in ("boom_rod_pa", "stick_cap_pa", "stick_rod_pa", "bucket_cap_pa", "bucket_rod_pa"):
        assert repr(c) in err, c
    assert "'boom_cap_pa'" not in err and "all six *_pa columns or all six *_v columns" in err


def _log(path: Path, n: int = 20) -> Path:
    """A log of the default machine at rest mid-stroke (Pa), with one row each without a
    pressure (3), with a stroke beyond its cylinder (5) and without a stroke (7)."""
    m = K.default_machine()
    names = ["time_s", *(f"{c.name}_length_m" for c in m.cylinders), *(f"{c.name}_{s}_pa" for c in m.cylinders for s in ("cap", "rod"))]
    rows = []
    for k in range(n):
        lengths = [0.5 * (c.length_min_m + c.length_max_m) for c in m.cylinders]
        pressures = [5e6, 1e6] * 3
        if k == 3:
            pressures[2] = math.nan
        if k == 5:
            lengths[1] = 100.0  # far beyond what the linkage can reach
        if k == 7:
            lengths[0] = math.nan
        rows.append([k * 0.01, *lengths, *pressures])
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        w.writerows([["" if v != v else repr(v) for v in r] for r in rows])
    return path


def test_estimate_says_which_rows_have_no_estimate_and_why(tmp_path):
    log = _log(tmp_path / "log.csv")
    code, out, _ = run_cli(["estimate", str(log), "-o", str(tmp_path / "e.csv"), "--json"])
    r = _strict(out)
    assert code == 0 and r["rows_nan"] == 3
    assert r["rows_nan_by_reason"] == {"stroke_missing": 1, "stroke_out_of_range": 1, "not_assemblable": 0,
                                       "pressure_missing": 1, "payload_missing": 0, "other": 0}
    code, out, _ = run_cli(["estimate", str(log), "-o", str(tmp_path / "e.csv")])
    assert code == 0
    assert "       1 rows: a pressure is missing" in out and "       1 rows: a stroke outside its cylinder's range" in out
    assert "       1 rows: a stroke is missing" in out and "payload" not in out


# ------------------------------------------------------------------------------------ a closed pipe


def test_a_reader_that_goes_away_is_not_a_traceback():
    """``digloop rate | head -1``: the rest of the output has nowhere to go; exit quietly."""
    code = ("import os, sys\nr, w = os.pipe()\nos.close(r)\nos.dup2(w, 1)\n"
            "from digloop.cli import main\nsys.exit(main(['rate']))\n")
    p = subprocess.run([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True, timeout=120)
    assert p.returncode == 0 and "Traceback" not in p.stderr and "BrokenPipe" not in p.stderr, p.stderr
