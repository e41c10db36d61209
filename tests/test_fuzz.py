"""Bad input at every door (issue 13): a property-based fuzz suite over every file and argument a
user hands in.

Every case ends in a result or in the loader's documented error (a `ValueError` subclass whose
message names the file and the key, field or line at fault); the CLI returns 0 or exits 2 with
one line on stderr, never a traceback; no loader reads without a bound; an interrupted save
leaves the previous file and no temporary.

Example counts: each test's count is scaled by the hypothesis profile (`conftest.examples`:
1× in the default derandomized ``seeded`` profile, so the normal run draws the same cases every
time; 10× and fresh cases with ``pytest --hypothesis-profile=random tests/test_fuzz.py``).
``FUZZ_EXAMPLES=N`` (an environment variable) multiplies the counts by N on top, for a long
search by hand, e.g. ``FUZZ_EXAMPLES=20 pytest --hypothesis-profile=random tests/test_fuzz.py``.

Nothing here runs a simulation: the fixtures write one run log of a 0.3-s dig; the CLI tests
replace the campaign, the learning digs and the excitation by fakes that return that run's
records, so a drawn valid ``dig`` or ``excite`` is as fast as a drawn invalid one.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
from importlib import resources
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, assume, event, given, settings
from hypothesis import strategies as st

import envelope as E
import kinematics as K
from conftest import examples, run_cli
from controller import calibration as CF
from digloop import excitation as EX
from digloop import offline
from kinematics import identify as ID
from runlog import log as runlog
from envelope import store
from sim import scenario as S
from sim.scenario_records import Scenario

_FACTOR = max(1, int(os.environ.get("FUZZ_EXAMPLES", "1") or 1))


def n_examples(n: int) -> int:
    """``n`` scaled by the profile (`conftest.examples`) and by ``FUZZ_EXAMPLES``."""
    return examples(n) * _FACTOR


def fuzz(n: int):
    """The settings of one fuzz test: ``n`` examples (scaled), the profile's derandomization, and
    no health check on the fixtures it shares across examples."""
    return settings(max_examples=n_examples(n), suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                       HealthCheck.too_slow])


# ------------------------------------------------------------------------------------ mutations

#: Values a mutation puts after a key's ``=``: other types, huge, tiny, negative, NaN, inf.
VALUES = (
    '"text"', '""', "true", "false", "[]", "[1, 2]", "[[1.0, 2.0], [3.0]]", '{ a = 1 }', "0", "-1", "1", "0.0",
    "-0.0", "1e400", "-1e400", "nan", "inf", "-inf", "+inf", "1e308", "-1e308", "99999999999999999999", "1e-300",
    "5e-324", "2026-12-16", "1979-05-27T07:32:00Z", '"\\u0000"', "[nan, inf]", "[1e308, 1e308]", "-99999", "1e9", "1e10",
    "1e200",
)
_OPS = ("delete", "duplicate", "swap", "value", "value", "value", "unknown_key", "bytes", "non_utf8", "table")


@st.composite
def mutated(draw, base: bytes, comment: bytes = b"#") -> bytes:
    """``base`` (a text file's bytes) with 1–4 line mutations and maybe a truncation."""
    lines = base.split(b"\n")
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(_OPS))
        i = draw(st.integers(0, max(0, len(lines) - 1)))
        keyed = [k for k, line in enumerate(lines) if b"=" in line and not line.lstrip().startswith(comment)]
        if op == "delete" and lines:
            del lines[i]
        elif op == "duplicate" and lines:
            lines.insert(i, lines[i])
        elif op == "swap" and lines:
            j = draw(st.integers(0, len(lines) - 1))
            lines[i], lines[j] = lines[j], lines[i]
        elif op == "value" and keyed:
            k = draw(st.sampled_from(keyed))
            key = lines[k].split(b"=", 1)[0]
            lines[k] = key + b"= " + draw(st.sampled_from(VALUES)).encode()
        elif op == "unknown_key":
            lines.insert(i, b"bogus_key = 1")
        elif op == "table":
            lines.insert(i, draw(st.sampled_from([b"[bogus]", b"[[bogus]]", b"[pins]", b"[soil]", b"[[faults]]"])))
        elif op == "bytes":
            lines.insert(i, draw(st.binary(max_size=24)))
        elif op == "non_utf8" and lines:
            lines[i] = lines[i] + b"\xff\xfe\xc3"
    data = b"\n".join(lines)
    if draw(st.integers(0, 3)) == 0:
        data = data[: draw(st.integers(0, len(data)))]
    return data


#: After ``FILE: ``, the message names a field (``pins.tool_point[0]: …``, ``(top level): …``) or
#: a line (a TOML or JSON syntax error's ``line 3, column 5`` or ``end of document``).
_WHERE = re.compile(r"^((\(top level\)|[A-Za-z_][\w.\[\]-]*): |.*\bline \d+|.*end of document)", re.DOTALL)


def assert_names_file_and_where(e: Exception, path: Path, types: tuple[type, ...]) -> None:
    assert isinstance(e, types), f"{type(e).__name__} is not one of {types}: {e}"
    assert isinstance(e, ValueError)
    msg = str(e)
    assert msg.startswith(f"{path}: "), msg
    assert _WHERE.match(msg[len(str(path)) + 2:]), msg


def _load_or_error(load, path: Path, error: type, data: bytes):
    """``load(path)``: the object, or None after the documented error (checked)."""
    path.write_bytes(data)
    try:
        out = load(path)
    except error as e:
        assert_names_file_and_where(e, path, (error,))
        event("refused")
        return None
    event("loaded")
    return out


# ------------------------------------------------------------------------------------ machine and scenario TOML


def _shipped(package: str, folder: str) -> dict[str, bytes]:
    files = resources.files(package).joinpath(folder)
    return {f.name: f.read_bytes() for f in sorted(files.iterdir(), key=lambda f: f.name) if f.name.endswith(".toml")}


MACHINE_TEXTS = _shipped("kinematics", "machines")
SCENARIO_TEXTS = _shipped("sim", "scenarios")


@st.composite
def mutated_of(draw, texts: dict[str, bytes]) -> bytes:
    return draw(mutated(texts[draw(st.sampled_from(sorted(texts)))]))


@fuzz(150)
@given(data=mutated_of(MACHINE_TEXTS))
def test_a_mutated_machine_file_loads_or_is_a_machine_error(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("m") / "machine.toml"
    m = _load_or_error(K.load_machine, path, K.MachineError, data)
    if m is not None:  # what is derived from a loaded machine is finite (a bore of 1e308 overflowed)
        assert isinstance(m, K.Machine)
        assert all(math.isfinite(v) for c in m.cylinders for v in (c.cap_area_m2, c.rod_area_m2, c.stroke_m))
        assert all(math.isfinite(v) for v in (*m.q_min, *m.q_max, *m.a))


@fuzz(150)
@given(data=mutated_of(SCENARIO_TEXTS))
def test_a_mutated_scenario_file_loads_or_is_a_scenario_error(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("s") / "scenario.toml"
    sc = _load_or_error(S.load_scenario, path, S.ScenarioError, data)
    assert sc is None or isinstance(sc, Scenario)


@fuzz(40)
@given(data=st.binary(max_size=400))
def test_random_bytes_are_a_machine_scenario_or_calibration_error(tmp_path_factory, data):
    d = tmp_path_factory.mktemp("b")
    assert _load_or_error(K.load_machine, d / "m.toml", K.MachineError, data) is None
    assert _load_or_error(S.load_scenario, d / "s.toml", S.ScenarioError, data) is None
    assert _load_or_error(CF.load_calibration, d / "c.toml", ID.CalibrationError, data) is None
    assert _load_or_error(store.load, d / "e.json", E.EnvelopeError, data) is None


# ------------------------------------------------------------------------------------ envelope and calibration files


def _envelope() -> E.Envelope:
    rng = np.random.default_rng(3)
    s = np.linspace(0.0, 1.0, 12)
    runs = [E.run_from_samples(s, {c: rng.normal(1e4, 2e3, 12) for c in E.CHANNELS}) for _ in range(3)]
    return E.learn(runs, 8, run_ids=[1, 2, 3], machine="m", plan="p", soil="loam")


def _calibration() -> CF.Calibration:
    m = K.default_machine()
    beta = ID.rigid_body_parameters(m)
    z3 = (0.0, 0.0, 0.0)
    return CF.Calibration(m.name, "x.parquet", "2026-12-16T00:00:00Z", tuple(beta[:6]), (1.0,) * 6, tuple(beta[6:]),
                         (1.0,) * 3, (500.0, 400.0, 300.0), z3, (1e3, 1e3, 1e3), z3, z3, z3, 100, 10.0, z3,
                         (1.0, 1.0, 1.0), 5.0, 0.3, 0.02)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Real files written by the project's own writers."""
    d = tmp_path_factory.mktemp("real")
    E.save(_envelope(), d / "env.json")
    _calibration().save(d / "cal.toml")
    return {"envelope": (d / "env.json").read_bytes(), "calibration": (d / "cal.toml").read_bytes()}


def _resign(text: bytes) -> bytes:
    """An envelope file's text with its checksum recomputed (so a mutation of the content is
    checked past the checksum); the text itself if it is not a JSON object."""
    try:
        data = json.loads(text)
    except (ValueError, RecursionError):
        return text
    if not isinstance(data, dict):
        return text
    data.pop("sha256", None)
    try:
        data["sha256"] = store._digest(data)
    except (ValueError, TypeError):
        return text
    return json.dumps(data, indent=1).encode()


def _json_mutations(data: dict, draw) -> dict:
    """1–3 structural mutations of an envelope's JSON object: a value of another type, a
    shape, a key removed or added."""
    junk = st.sampled_from([None, True, -1, 0, 1, 2**70, 1e308, -1e308, 0.5, "x", [], [None], [1.0, "a"], {}, {"a": 1},
                            [[1.0]], list(range(3))])
    for _ in range(draw(st.integers(1, 3))):
        path = [data]
        node = data
        # walk down to a random container
        for _ in range(draw(st.integers(0, 3))):
            kids = list(node) if isinstance(node, dict) else list(range(len(node))) if isinstance(node, list) else []
            kids = [k for k in kids if isinstance(node[k], (dict, list)) and node[k]]
            if not kids:
                break
            node = node[draw(st.sampled_from(kids))]
            path.append(node)
        import copy

        if isinstance(node, dict) and node:
            key = draw(st.sampled_from(sorted(node)))
            op = draw(st.sampled_from(["set", "del", "add"]))
            if op == "set":
                node[key] = copy.deepcopy(draw(junk))
            elif op == "del":
                del node[key]
            else:
                node["bogus"] = copy.deepcopy(draw(junk))
        elif isinstance(node, list) and node:
            i = draw(st.integers(0, len(node) - 1))
            op = draw(st.sampled_from(["set", "del", "append"]))
            if op == "set":
                node[i] = copy.deepcopy(draw(junk))
            elif op == "del":
                del node[i]
            else:
                node.append(copy.deepcopy(node[i]))
    return data


@fuzz(120)
@given(d=st.data())
def test_a_mutated_envelope_file_loads_or_is_an_envelope_error(tmp_path_factory, files, d):
    base = files["envelope"]
    if d.draw(st.booleans()):
        data = _resign(d.draw(mutated(base, comment=b"\x00")))
    else:  # structure, re-signed: the checks behind the checksum
        data = _resign(json.dumps(_json_mutations(json.loads(base), d.draw)).encode())
    path = tmp_path_factory.mktemp("e") / "env.json"
    env = _load_or_error(store.load, path, E.EnvelopeError, data)
    if env is not None:
        assert isinstance(env, E.Envelope)
        env.lookup()  # a loaded envelope is usable


@fuzz(120)
@given(data=st.data())
def test_a_mutated_calibration_file_loads_or_is_a_calibration_error(tmp_path_factory, files, data):
    path = tmp_path_factory.mktemp("c") / "cal.toml"
    m = K.default_machine()
    cal = _load_or_error(lambda p: CF.load_calibration(p, m), path, ID.CalibrationError,
                         data.draw(mutated(files["calibration"])))
    if cal is not None:
        assert isinstance(cal.machine(m), K.Machine)


# ------------------------------------------------------------------------------------ bounded loads


def _huge_toml(base: bytes, size: int) -> bytes:
    pad = b"# " + b"x" * 1000 + b"\n"
    return base + pad * (size // len(pad) + 1)


@pytest.mark.parametrize("load, error, base", [
    (K.load_machine, K.MachineError, MACHINE_TEXTS["default.toml"]),
    (S.load_scenario, S.ScenarioError, SCENARIO_TEXTS["loam.toml"]),
    (CF.load_calibration, ID.CalibrationError, None),
    (store.load, E.EnvelopeError, None),
], ids=["machine", "scenario", "calibration", "envelope"])
def test_a_huge_file_is_refused_before_it_is_parsed(tmp_path, files, load, error, base):
    """A 70-MB file (beyond every text loader's bound) is one clear error, quickly."""
    import time

    if base is None:
        base = files["calibration"] if error is ID.CalibrationError else files["envelope"].rstrip() + b"\n"
    path = tmp_path / ("big.json" if error is E.EnvelopeError else "big.toml")
    path.write_bytes(_huge_toml(base, 70 * 1024 * 1024) if error is not E.EnvelopeError else base + b" " * (70 << 20))
    t = time.perf_counter()
    with pytest.raises(error, match=r"big\.(toml|json): (more than \d+ bytes|\d+ bytes, more than)"):
        load(path)
    assert time.perf_counter() - t < 1.0


@pytest.mark.parametrize("load, error", [
    (K.load_machine, K.MachineError), (S.load_scenario, S.ScenarioError),
    (CF.load_calibration, ID.CalibrationError), (store.load, E.EnvelopeError),
], ids=["machine", "scenario", "calibration", "envelope"])
def test_an_endless_file_is_refused(load, error):
    """``/dev/zero`` has no size to check first: the read itself is bounded."""
    if not Path("/dev/zero").exists():
        pytest.skip("no /dev/zero")
    with pytest.raises(error, match=r"/dev/zero: more than \d+ bytes"):
        load("/dev/zero")


def test_a_parquet_log_that_declares_too_many_rows_is_refused(tmp_path):
    """A column of nulls compresses to nothing: 10⁷ rows are a few kB on disk and would be
    ≥ 1 GB in memory as a log's 13 columns. The row count in the metadata is checked before
    anything is read, by `digloop.offline.read_log` and by `runlog.read_run_log`."""
    import time

    n = 10_000_000
    assert n > offline.MAX_LOG_ROWS and n > runlog.MAX_ROWS
    path = tmp_path / "big.parquet"
    meta = {b"digloop": json.dumps({"format": runlog.FORMAT, "version": runlog.VERSION}).encode()}
    pq.write_table(pa.table({"time_s": pa.nulls(n, pa.float64())}).replace_schema_metadata(meta), path)
    assert path.stat().st_size < 1 << 20
    t = time.perf_counter()
    with pytest.raises(offline.LogError, match=rf"big.parquet: {n} rows, more than a log can have"):
        offline.read_log(path)
    with pytest.raises(runlog.RunLogError, match=rf"big.parquet: {n} rows, more than a run log can have"):
        runlog.read_run_log(path)
    assert time.perf_counter() - t < 1.0
    code, _, err = run_cli(["estimate", str(path), "-o", str(tmp_path / "out.csv")])
    assert code == 2 and "rows, more than" in err and not (tmp_path / "out.csv").exists()


def test_a_csv_log_larger_than_the_bound_is_refused_by_its_size(tmp_path, monkeypatch):
    path = tmp_path / "big.csv"
    path.write_text("time_s\n" + "0.0\n" * 1000)
    monkeypatch.setattr(offline, "MAX_CSV_BYTES", 1000)
    with pytest.raises(offline.LogError, match=r"big.csv: \d+ bytes, more than a CSV log can be \(1000\)"):
        offline.read_log(path)


# ------------------------------------------------------------------------------------ interrupted saves


@fuzz(60)
@given(k=st.integers(0, 5000), how=st.sampled_from(["write", "fsync", "replace", "interrupt"]))
def test_an_interrupted_save_leaves_the_previous_file_and_no_temporary(tmp_path_factory, files, monkeypatch, k, how):
    """The writer killed after ``k`` bytes (an exception in the write callback, a KeyboardInterrupt
    as a signal gives), or fsync or the rename failing: the previous envelope is intact."""
    d = tmp_path_factory.mktemp("save")
    target = d / "env.json"
    target.write_bytes(files["envelope"])
    new = _envelope()
    text = store.dumps(new).encode()

    def killed(f):
        f.write(text[:k])
        raise (KeyboardInterrupt if how == "interrupt" else OSError(28, "No space left on device"))

    with monkeypatch.context() as mp:
        if how == "fsync":
            mp.setattr(os, "fsync", lambda fd: (_ for _ in ()).throw(OSError(5, "I/O error")))
            writer = lambda f: f.write(text)  # noqa: E731
        elif how == "replace":
            mp.setattr(os, "replace", lambda a, b: (_ for _ in ()).throw(OSError(18, "cross-device")))
            writer = lambda f: f.write(text)  # noqa: E731
        else:
            writer = killed
        with pytest.raises((OSError, KeyboardInterrupt)):
            store.atomic_write(target, writer)
    assert target.read_bytes() == files["envelope"]
    assert sorted(p.name for p in d.iterdir()) == ["env.json"]
    store.load(target)
    store.atomic_write(target, lambda f: f.write(text))  # and the next save goes through
    assert store.load(target).n_bins == new.n_bins


# ------------------------------------------------------------------------------------ logs (estimate, replay, envelope learn)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One 0.3-s dig: its run log (Parquet), a CSV log of its measurements, and its summary."""
    from digloop.campaign import log_name, run_campaign

    d = tmp_path_factory.mktemp("run")
    sc = S.parse_scenario(SCENARIO_TEXTS["loam.toml"].decode().replace("duration_s = 12.0", "duration_s = 0.3"),
                          source="tiny")
    assert sc.duration_s == 0.3
    (d / "tiny.toml").write_bytes(SCENARIO_TEXTS["loam.toml"].replace(b"duration_s = 12.0", b"duration_s = 0.3"))
    summaries = run_campaign(sc, K.default_machine(), [1], None, d / "logs", 1)
    log = d / "logs" / log_name(1)
    table, _ = runlog.read_run_log(log)
    csv_cols = ["time_s", *(f"meas_{c}" for c in offline._STROKES), *(f"meas_{c}" for c in offline._PRESSURES["V"][0]),
                *(f"meas_{c}" for c in offline._PRESSURES["V"][1])]
    from pyarrow import csv as pacsv

    pacsv.write_csv(table.select(csv_cols), d / "log.csv")
    return {"dir": d, "log": log, "csv": d / "log.csv", "summary": summaries[0], "table": table,
            "scenario": d / "tiny.toml"}


_BAD_VALUES = st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -1.0, 1e308, -1e308, 5e-324, 1e9])


@st.composite
def broken_table(draw, table: pa.Table) -> pa.Table:
    """``table`` with 1–3 of: rows dropped (down to none), columns dropped or renamed, a column
    of another type (text, bool, a list, all null), NaN/inf/huge values, time running back."""
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["rows", "drop", "rename", "type", "values", "values", "time"]))
        names = table.column_names
        if op == "rows":
            a = draw(st.integers(0, table.num_rows))
            table = table.slice(a, draw(st.integers(0, max(0, table.num_rows - a))))
        elif op in ("drop", "rename") and names:
            n = draw(st.sampled_from(names))
            if op == "drop":
                table = table.drop_columns([n])
            else:
                table = table.rename_columns([("x" + c if c == n else c) for c in names])
        elif op == "type" and names:
            n = draw(st.sampled_from(names))
            i = names.index(n)
            rows = table.num_rows
            col = draw(st.sampled_from([
                pa.array(["abc"] * rows), pa.array(["1.5"] * rows), pa.array([True] * rows), pa.nulls(rows),
                pa.nulls(rows, pa.float64()), pa.array([[1.0]] * rows), pa.array(range(rows), pa.int64()),
                pa.array([1] * rows, pa.int8()), pa.array([b"\xff"] * rows, pa.binary()),
            ]))
            table = table.set_column(i, pa.field(n, col.type), col)
        elif op in ("values", "time") and table.num_rows:
            floats = [n for n in names if pa.types.is_floating(table.schema.field(n).type)]
            n = "time_s" if op == "time" and "time_s" in names else (draw(st.sampled_from(floats)) if floats else None)
            if n is None or not pa.types.is_floating(table.schema.field(n).type):
                continue
            v = table.column(n).to_numpy(zero_copy_only=False).astype(float)
            v[draw(st.integers(0, len(v) - 1))] = draw(_BAD_VALUES)
            table = table.set_column(names.index(n), pa.field(n, pa.float64(), metadata=table.schema.field(n).metadata),
                                     pa.array(v))
    return table


_TQDM = re.compile(r"\d+/\d+ \[|\d+%\|")


def assert_result_or_one_line(code: int, err: str, outputs=()) -> None:
    """Exit 0, or 2 with one line on stderr (progress bars aside) and no partly written output."""
    assert code in (0, 2), (code, err)
    if code == 2:
        lines = [ln for ln in err.replace("\r", "\n").split("\n") if ln.strip() and not _TQDM.search(ln)]
        assert len(lines) == 1 and err.endswith("\n"), err
        assert "Traceback" not in err
        for p in outputs:
            p = Path(p)
            assert not p.exists(), f"{p} was written by a run that failed: {err}"
            if p.parent.is_dir():
                assert not [q for q in p.parent.iterdir() if q.name.endswith(".tmp")], err


@fuzz(60)
@given(data=st.data())
def test_a_broken_log_for_estimate_is_a_result_or_one_line(tmp_path_factory, run, data):
    d = tmp_path_factory.mktemp("est")
    table = run["table"] if data.draw(st.booleans()) else pa.csv.read_csv(run["csv"])
    table = data.draw(broken_table(table))
    kind = data.draw(st.sampled_from(["parquet", "csv", "truncated", "bytes"]))
    if kind in ("parquet", "truncated"):
        log = d / "log.parquet"
        pq.write_table(table, log)
        if kind == "truncated":
            raw = log.read_bytes()
            log.write_bytes(raw[: data.draw(st.integers(0, len(raw) - 1))])
    elif kind == "csv":
        log = d / "log.csv"
        flat = [f.name for f in table.schema if not (pa.types.is_nested(f.type) or pa.types.is_binary(f.type))]
        pa.csv.write_csv(table.select(flat), log)
    else:
        log = d / data.draw(st.sampled_from(["log.csv", "log.parquet"]))
        log.write_bytes(data.draw(st.binary(max_size=300)))
    out = d / data.draw(st.sampled_from(["est.csv", "est.parquet"]))
    code, _, err = run_cli(["estimate", str(log), "-o", str(out)])
    assert_result_or_one_line(code, err, [out])
    if code == 2:
        assert str(log) in err or str(out) in err, err
    try:
        offline.read_log(log)
    except offline.LogError as e:
        assert str(e).startswith(f"{log}: "), e


@fuzz(40)
@given(data=st.data())
def test_a_broken_run_log_for_replay_and_envelope_learn_is_a_result_or_one_line(tmp_path_factory, run, data):
    d = tmp_path_factory.mktemp("rl")
    log = d / "run_0001.parquet"
    how = data.draw(st.sampled_from(["table", "table", "truncated", "bytes", "meta"]))
    table = run["table"]
    if how in ("table", "truncated"):
        table = data.draw(broken_table(table))
    if how == "meta":
        meta = data.draw(st.sampled_from([b"", b"null", b"[]", b"{", b'{"format": "digloop-runlog"}',
                                          b'{"format": "digloop-runlog", "version": true}',
                                          b'{"format": "digloop-runlog", "version": 1}',
                                          b'{"format": "digloop-runlog", "version": 1, "machine_source": 3}']))
        table = table.replace_schema_metadata({b"digloop": meta})
    if how == "bytes":
        log.write_bytes(data.draw(st.binary(max_size=300)))
    else:
        pq.write_table(table, log)
        if how == "truncated":
            raw = log.read_bytes()
            log.write_bytes(raw[: data.draw(st.integers(0, len(raw) - 1))])
    try:
        runlog.read_run_log(log)
    except runlog.RunLogError as e:
        assert str(e).startswith(f"{log}: "), e
    if data.draw(st.booleans()):
        out = d / "rec.rrd"
        code, _, err = run_cli(["replay", str(log), "--rrd", str(out)])
    else:
        out = d / "env.json"
        code, _, err = run_cli(["envelope", "learn", str(log), "--bins", "5", "-o", str(out)])
    assert_result_or_one_line(code, err, [out])


# ------------------------------------------------------------------------------------ CLI arguments


@pytest.fixture(scope="module")
def cli_world(tmp_path_factory, run, files):
    """Files a drawn argument may name, good and bad."""
    d = tmp_path_factory.mktemp("cli")
    (d / "env.json").write_bytes(files["envelope"])
    (d / "cal.toml").write_bytes(files["calibration"])
    (d / "broken.toml").write_text('schema = 1\nname = "unterminated\n')
    (d / "broken.json").write_text('{"format": ')
    (d / "latin1.toml").write_bytes(b'name = "\xe9"\n')
    (d / "machine.toml").write_bytes(MACHINE_TEXTS["mini.toml"])
    (d / "adir").mkdir()
    shutil.copy(run["log"], d / "run_0001.parquet")
    shutil.copy(run["csv"], d / "log.csv")
    paths = [d / n for n in ("env.json", "cal.toml", "broken.toml", "broken.json", "latin1.toml", "machine.toml",
                             "adir", "run_0001.parquet", "log.csv", "missing.toml")]
    return {"dir": d, "paths": [str(p) for p in paths] + [str(run["scenario"]), "/dev/null", "no/such/dir/x.json"]}


FLAGS = {"--json", "--spawn", "--quiet"}
OPTIONS = {
    ("rate",): ["--machine", "--json"],
    ("dig",): ["--scenario", "--machine", "--seed", "--runs", "--envelope", "--learn", "--learn-scenario", "--calibration",
               "--jobs", "--out", "--rrd", "--spawn", "--quiet", "--json"],
    ("replay",): ["-o", "--rrd", "--machine", None, None],
    ("estimate",): ["--machine", "--calibration", "--columns", "-o", "--json", None],
    ("excite",): ["--scenario", "--machine", "--seed", "--duration", "-o", "--quiet", "--json"],
    ("calibrate",): ["--machine", "-o", "--json", None],
    ("envelope", "learn"): ["--scenario", "--machine", "--runs", "--seed", "--bins", "--index", "-o", "--quiet", None],
    ("envelope", "show"): ["--json", None],
}
#: Values of the options: numbers in and out of range, text, names. Counts stay small (≤ 3):
#: ``--runs`` etc. have no upper bound (reported: a huge count is a long run, not an error).
WORDS = ["0", "1", "2", "3", "-1", "-5", "1.5", "nan", "inf", "", " ", "abc", "1e3", "0x10", "--json", "-", "progress",
         "sample", "time", "loam", "mini", "default", "free_motion", "no_such_name", "20", "99999999999999999999", "é"]


@st.composite
def argvs(draw, world) -> list[str]:
    cmd = draw(st.sampled_from(sorted(OPTIONS)))
    argv = list(cmd)
    opts = OPTIONS[cmd]
    values = st.one_of(st.sampled_from(WORDS), st.sampled_from(world["paths"]),
                       st.builds(lambda n: str(world["dir"] / f"out_{n}"), st.sampled_from(
                           ["a.json", "b.parquet", "c.csv", "d.toml", "e.rrd", "f"])),
                       st.text(st.characters(blacklist_characters="\x00"), max_size=6))  # argv has no NUL
    for _ in range(draw(st.integers(0, 6))):
        opt = draw(st.sampled_from(opts + ["--bogus"] if draw(st.integers(0, 9)) == 0 else opts))
        if opt is None:
            argv.append(draw(values))
        elif opt in FLAGS:
            argv.append(opt)
        else:
            argv += [opt, draw(values)] if draw(st.integers(0, 9)) else [opt]
    if draw(st.integers(0, 2)) == 0 and "-o" in opts:
        argv += ["-o", str(world["dir"] / f"out_{draw(st.integers(0, 99))}.{draw(st.sampled_from(['json', 'toml', 'csv', 'parquet']))}")]
    return argv


@pytest.fixture
def no_simulation(monkeypatch, run):
    """The campaign, the learning digs, the excitation and the live viewer replaced by the
    fixture run's records: a valid ``dig`` returns as fast as an invalid one."""
    import digloop.campaign
    import digloop.cli
    import digloop.envelopes
    from digloop.campaign import log_name

    def campaign(sc, machine, seeds, env=None, out_dir=None, *args, **kw):
        assume(len(seeds) <= 20)  # a drawn --runs 999999 is a long campaign, not an input error: skipped
        if out_dir is not None:
            Path(out_dir).mkdir(parents=True, exist_ok=True)
            for s in seeds:
                shutil.copy(run["log"], Path(out_dir) / log_name(s))
        return [run["summary"]] * len(seeds)

    def excitation(sc, machine=None, seed=None, duration_s=None, **kw):
        s = EX.ExcitationSummary(sc.name, K.default_machine().name, 1, 0.3, False, (), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, 0.0)
        return run["table"], s

    monkeypatch.setattr(digloop.campaign, "run_campaign", campaign)
    monkeypatch.setattr(digloop.cli, "_dig_live", lambda sc, m, seeds, *a, **k: campaign(sc, m, seeds))
    monkeypatch.setattr(digloop.envelopes, "learn_from_digs", lambda *a, **k: _envelope())
    monkeypatch.setattr(EX, "run_excitation", excitation)


@fuzz(250)
@given(data=st.data())
def test_random_arguments_are_a_result_or_one_line_exit_2(cli_world, no_simulation, monkeypatch, data):
    # drawn words ("-", "0", "inf" …) are paths too: relative ones land in the test's folder
    monkeypatch.chdir(cli_world["dir"])
    argv = data.draw(argvs(cli_world))
    before = {p.name for p in cli_world["dir"].iterdir()}
    code, _, err = run_cli(argv)
    assert_result_or_one_line(code, err)
    if code == 2:  # a failed command leaves no new file (an --out folder aside) and no temporary
        new = {p.name for p in cli_world["dir"].iterdir()} - before
        assert all(not n.endswith(".tmp") for n in new), (argv, new)


# ------------------------------------------------------------------------------------ regressions (what the fuzz found)


def test_a_bore_of_1e308_is_a_machine_error_not_an_overflow_in_rate(tmp_path, capsys):
    """Found by the fuzz: a bore of 1e308 loaded, and `digloop rate` died of an OverflowError
    squaring it. Numbers beyond ±`MAX_ABS_VALUE` are refused, naming the field."""
    path = tmp_path / "m.toml"
    path.write_bytes(MACHINE_TEXTS["default.toml"].replace(b"bore = 0.1200", b"bore = 1e308", 1))
    with pytest.raises(K.MachineError, match=r"m\.toml: cylinders\.boom\.bore: must be within ±1e\+09"):
        K.load_machine(path)
    code, _, err = run_cli(["rate", "--machine", str(path)])
    assert code == 2 and "cylinders.boom.bore" in err


def test_a_machine_file_that_is_not_utf8_names_the_line(tmp_path):
    """Found by the fuzz: a non-UTF-8 byte was a UnicodeDecodeError, not a MachineError."""
    path = tmp_path / "m.toml"
    path.write_bytes(b"schema = 1\n# caf\xe9\n")
    with pytest.raises(K.MachineError, match=r"m\.toml: line 2: not UTF-8 text \(byte 0xe9 at offset 16\)"):
        K.load_machine(path)


def test_an_envelope_with_nested_rows_is_an_envelope_error(files, tmp_path):
    """Found by the fuzz (as ragged quantile rows, format 1): rows of another shape were numpy's
    ValueError."""
    data = json.loads(files["envelope"])
    data["runs"][0]["stats"]["P"]["max"][1] = [1.0, 2.0]
    path = tmp_path / "e.json"
    path.write_bytes(_resign(json.dumps(data).encode()))
    with pytest.raises(E.EnvelopeError, match=r"e\.json: runs\[0\]\.stats\.P\.max: expected a list of numbers"):
        store.load(path)


def test_dig_with_a_recording_that_is_a_directory_exits_2(tmp_path, no_simulation):
    """Found by the fuzz: ``dig --rrd DIR`` raised replay's ValueError after the digs (a name
    without .rrd is refused by the option itself; a folder named like a recording here)."""
    code, _, err = run_cli(["dig", "--rrd", str(tmp_path)])
    assert code == 2 and "--rrd" in err and "must end in .rrd" in err
    (tmp_path / "d.rrd").mkdir()
    code, _, err = run_cli(["dig", "--rrd", str(tmp_path / "d.rrd")])
    assert code == 2 and "--rrd" in err and "is a directory" in err


def test_a_terrain_of_too_many_cells_is_a_scenario_error():
    """A cell of 1 nm over 14 m would be a 10¹⁰-cell height profile at the start of a dig."""
    text = SCENARIO_TEXTS["loam.toml"].decode().replace("cell_m = 0.025", "cell_m = 1e-9")
    with pytest.raises(S.ScenarioError, match=r"x\.toml: terrain\.cell_m: .* more than the simulator keeps"):
        S.parse_scenario(text, source="x.toml")


def test_a_scenario_machine_path_with_a_nul_byte_names_the_key(tmp_path):
    """Found by the fuzz: ``machine = "\\u0000"`` was the OS's "embedded null byte" under no key."""
    text = SCENARIO_TEXTS["loam.toml"].decode().replace('machine = "default"', 'machine = "a\\u0000b"')
    with pytest.raises(S.ScenarioError, match=r"x\.toml: machine: not a shipped machine") as info:
        S.parse_scenario(text, source="x.toml")
    assert info.value.key == "machine"


def test_an_envelope_count_beyond_int64_is_an_envelope_error(files, tmp_path):
    """Found by the fuzz: a count of 2⁷⁰ was numpy's OverflowError."""
    data = json.loads(files["envelope"])
    data["runs"][0]["count"][0] = 2**70
    path = tmp_path / "e.json"
    path.write_bytes(_resign(json.dumps(data).encode()))
    with pytest.raises(E.EnvelopeError, match=r"e\.json: runs\[0\]\.count: expected a list of integers in 0"):
        store.load(path)


def test_a_usage_error_about_an_argument_with_a_newline_is_one_line():
    """Found by the fuzz: argparse quoted the argument ``"\\n"`` verbatim, a second line."""
    code, _, err = run_cli(["envelope", "show", "a.json", "x\ny"])
    assert code == 2 and err.count("\n") == 1 and "unrecognized arguments: x y" in err


def test_a_control_period_of_1e308_steps_of_1e_300_is_a_scenario_error():
    """Found by the fuzz: the ratio overflowed (OverflowError in round) instead of failing the
    whole-multiple check."""
    text = SCENARIO_TEXTS["loam.toml"].decode().replace("control_period_s = 0.01", "control_period_s = 1e308")
    text = text.replace("step_s = 0.001", "step_s = 1e-300")
    with pytest.raises(S.ScenarioError, match=r"x\.toml: control_period_s: "):
        S.parse_scenario(text, source="x.toml")


def test_a_calibration_lump_of_1e308_is_a_calibration_error(files, tmp_path):
    """Found by the fuzz: applying it overflowed (OverflowError squaring the CoG)."""
    path = tmp_path / "c.toml"
    text = files["calibration"].decode()
    line = next(ln for ln in text.splitlines() if ln.startswith("boom_mx_kgm ="))
    path.write_text(text.replace(line, "boom_mx_kgm = 1e308"))
    with pytest.raises(ID.CalibrationError, match=r"c\.toml: gravity\.boom_mx_kgm: must be within ±1e\+12"):
        CF.load_calibration(path, K.default_machine())


def test_a_scenario_of_1e308_seconds_is_a_scenario_error():
    """A dig that would never end is refused at the door (`sim.scenario_records.MAX_DURATION_S`)."""
    from sim.scenario import ScenarioError, parse_scenario
    from sim.scenario_records import MAX_DURATION_S

    text = (Path(__file__).parents[1] / "sim" / "scenarios" / "loam.toml").read_text()
    with pytest.raises(ScenarioError, match="duration_s: at most"):
        parse_scenario(text.replace("duration_s = 12.0", "duration_s = 1e308"), source="x.toml")
    assert MAX_DURATION_S >= 3600.0
