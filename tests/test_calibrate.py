"""Calibration (kinematics.identify, controller.calibration, digloop.excitation and
digloop.calibrate): the regressor against the dynamics, recovery of a simulated plant's
parameters from a short excitation, the calibration file and its errors, ill-conditioned logs,
the CLI, the estimator that ``--calibration`` configures, and the weighing of carried loads in
closed loop with it.

One 20 s excitation of ``free_motion`` (the mismatched plant: masses, CoGs and seal friction off
the machine file) is shared by the tests that need a log (run once: pytest-xdist's
``--dist loadfile`` in pyproject.toml keeps a module on one worker).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kinematics as K
from controller import calibration as CF
from controller import estimator as E
from controller.loop import ControllerConfig
from controller.sensing import SensedSample
from digloop import calibrate as C
from digloop import excitation as EX
from digloop.cli import main
from digloop.experiment import run_dig
from runlog import read_run_log, write_run_log
from kinematics import identify as ID
from kinematics.dynamics import Inertia, inertial_torques, mass_matrix
from kinematics.machine import PIN_NAMES, with_mass_model
from sim.plant import SimMachine
from sim.scenario import load_scenario

from conftest import MACHINES, assert_close, examples, joint_fractions, pose_at

_RATE = st.floats(-1.5, 1.5, allow_nan=False)
_FRAC = st.floats(-0.3, 0.3, allow_nan=False)


def _deviated(m: K.Machine, dm, dx, dy, inertia_frac) -> K.Machine:
    """``m`` with boom, stick and bucket masses, CoGs and rotational inertias changed."""
    ms = m.mass
    kw = {}
    for k, name in enumerate(ID.JOINTS):
        kw[f"{name}_kg"] = getattr(ms, f"{name}_kg") * (1.0 + dm[k])
        kw[f"{name}_x"] = getattr(ms, f"{name}_x") + dx[k]
        kw[f"{name}_y"] = getattr(ms, f"{name}_y") + dy[k]
    out = with_mass_model(m, dataclasses.replace(ms, **kw))
    i0 = Inertia.of(out).inertia_kgm2
    return with_mass_model(out, dataclasses.replace(out.mass, inertia_kgm2=tuple(v * (1.0 + f) for v, f in zip(i0, inertia_frac))))


# ------------------------------------------------------------------------------ the model


@settings(max_examples=examples(60), deadline=None)
@given(name=st.sampled_from(MACHINES), frac=joint_fractions(), qd=st.tuples(_RATE, _RATE, _RATE),
       qdd=st.tuples(_RATE, _RATE, _RATE), dm=st.tuples(_FRAC, _FRAC, _FRAC), dx=st.tuples(_FRAC, _FRAC, _FRAC),
       dy=st.tuples(_FRAC, _FRAC, _FRAC), di=st.tuples(_FRAC, _FRAC, _FRAC))
def test_regressor_times_the_base_parameters_is_the_equation_of_motion(name, frac, qd, qdd, dm, dx, dy, di):
    """Y(q, q̇, q̈) β(machine) + g° = M q̈ + C q̇ + g (kinematics.dynamics + statics), any machine."""
    m = _deviated(K.shipped_machine(name), dm, dx, dy, di)
    q = pose_at(m, frac)
    Y = ID.regressor(m, np.array([q]), np.array([qd]), np.array([qdd]))[0]
    g0 = np.array(K.gravity_torques(ID.known_machine(m), q))
    got = Y @ ID.rigid_body_parameters(m) + g0
    want = np.array(inertial_torques(Inertia.of(m), q[1], q[2], qd, qdd)) + np.array(K.gravity_torques(m, q))
    assert_close(got, want, rtol=1e-9, atol=1e-9 * float(np.max(np.abs(want))), what="Y β + g°")


def test_the_slender_body_inertia_is_unchanged_without_an_override():
    m = K.default_machine()
    assert m.mass.inertia_kgm2 is None
    c = Inertia.of(m)
    ms = m.mass
    assert c.inertia_kgm2 == (ms.boom_kg * c.length_m[0] ** 2 / 12.0, ms.stick_kg * c.length_m[1] ** 2 / 12.0,
                              ms.bucket_kg * c.length_m[2] ** 2 / 12.0)
    assert c._d33_x == 0.0


@settings(max_examples=examples(30), deadline=None)
@given(name=st.sampled_from(MACHINES), dm=st.tuples(_FRAC, _FRAC, _FRAC), dx=st.tuples(_FRAC, _FRAC, _FRAC),
       dy=st.tuples(_FRAC, _FRAC, _FRAC), di=st.tuples(_FRAC, _FRAC, _FRAC), frac=joint_fractions())
def test_a_calibration_applied_to_the_nominal_machine_has_the_identified_model(name, dm, dx, dy, di, frac):
    """Calibration.machine keeps the nominal masses and reproduces the identified lumps: its
    gravity and M(q) are those of the machine whose β was identified (the empty bucket's: a
    payload sits at the bucket's CoG, which only the lump, not the mass, fixes)."""
    nominal = K.shipped_machine(name)
    truth = _deviated(nominal, dm, dx, dy, di)
    # the deviated machine's rocker, link and cylinders are the nominal ones (g° is shared)
    beta = ID.rigid_body_parameters(truth)
    z3 = (0.0, 0.0, 0.0)
    cal = CF.Calibration(nominal.name, "log", "date", tuple(beta[:6]), (0.0,) * 6, tuple(beta[6:]), z3, z3, z3, z3, z3,
                        z3, z3, 1, 1.0, z3, (1.0, 1.0, 1.0), 5.0, 0.3, 0.02)
    got = cal.machine(nominal)
    assert got.mass.boom_kg == nominal.mass.boom_kg and got.mass.bucket_kg == nominal.mass.bucket_kg
    assert_close(ID.rigid_body_parameters(got), beta, rtol=1e-9, atol=1e-6, what="β")
    q = pose_at(nominal, frac)
    assert_close(K.gravity_torques(got, q), K.gravity_torques(truth, q), rtol=1e-9, atol=1e-6, what="g")
    assert_close(mass_matrix(Inertia.of(got), q), mass_matrix(Inertia.of(truth), q), rtol=1e-9, atol=1e-6, what="M")
    # the bodies' global CoGs agree with the mass model (re-derived from the reference pose)
    for b, body in zip(got.bodies, ID.JOINTS):
        assert b.name == body
    m2 = K.machine_from_dict(_as_dict(got), "<calibrated>")
    for body in ID.JOINTS:
        assert_close((getattr(m2.mass, f"{body}_x"), getattr(m2.mass, f"{body}_y")),
                     (getattr(got.mass, f"{body}_x"), getattr(got.mass, f"{body}_y")), rtol=1e-9, atol=1e-9, what=body)


def _as_dict(m: K.Machine) -> dict:
    """A schema-1 mapping of machine ``m`` (pins, cylinders, bodies) for `machine_from_dict`."""
    p = m.pins
    return {
        "schema": 1, "name": m.name,
        "pins": {f: list(getattr(p, f)) for f in PIN_NAMES},
        "cylinders": {c.name: {"count": c.count, "bore": c.bore_m, "rod": c.rod_m, "length_min": c.length_min_m,
                               "length_max": c.length_max_m} for c in m.cylinders},
        "bodies": {b.name: {"mass": b.mass_kg, "cog": list(b.cog)} for b in m.bodies},
        "bucket": {"width": m.bucket_width_m, "capacity": m.bucket_capacity_m3},
        "hydraulics": {"working_pressure": m.working_pressure_pa, "holding_pressure": m.holding_pressure_pa},
    }


# ------------------------------------------------------------------------------ a simulated log

EXCITE_S = 20.0


@pytest.fixture(scope="module")
def excited(tmp_path_factory):
    """A 20 s excitation of free_motion, its log on disk, the calibration, and the truth."""
    sc = load_scenario("free_motion")
    m = K.default_machine()
    table, summary = EX.run_excitation(sc, m, duration_s=EXCITE_S, machine_source="default")
    path = tmp_path_factory.mktemp("excite") / "excite.parquet"
    write_run_log(table, path)
    cal, fit = C.calibrate_log(path, m, date="2026-12-16T00:00:00Z")
    plant = SimMachine(sc, m)
    cap, rod = plant.sensors.offsets_pa
    offsets = [cap[i] * c.cap_area_m2 - rod[i] * c.rod_area_m2 for i, c in enumerate(m.cylinders)]
    truth = np.concatenate([ID.rigid_body_parameters(plant.plant_machine),
                            np.ravel([[f.coulomb_n, f.viscous_n_s_per_m, o] for f, o in zip(sc.plant.friction, offsets)])])
    return {"m": m, "path": path, "summary": summary, "cal": cal, "fit": fit, "truth": truth, "sc": sc}


def test_the_excitation_is_a_run_log_of_free_motion_within_the_strokes(excited):
    table, meta = read_run_log(excited["path"])
    s = excited["summary"]
    assert meta["run"] == "excitation" and meta["scenario"] == "free_motion" and not s.stopped
    assert meta["control_period_s"] == excited["sc"].sensors.sample_period_s
    assert table.num_rows == round(EXCITE_S / meta["control_period_s"])
    assert set(table.column("mode").to_pylist()) == {"excite"}
    m = excited["m"]
    for i, c in enumerate(m.cylinders):
        ref = table.column(f"ref_{c.name}_length_m").to_numpy()
        lo, hi = EX.EXCITE_STROKE_BAND
        assert ref.min() >= c.length_min_m + lo * c.stroke_m - 1e-9 and ref.max() <= c.length_min_m + hi * c.stroke_m + 1e-9
        assert s.range_frac[i] > ID.MIN_RANGE_FRAC and s.tracking_rms_m[i] < 0.02


def test_recovers_the_simulated_plant_within_the_stated_uncertainty(excited):
    """Every parameter (gravity lumps, inertia, Coulomb + viscous friction, the transducers'
    force offsets) within 3σ of the plant's truth, and the gravity far closer than the file's."""
    fit, truth, m = excited["fit"], excited["truth"], excited["m"]
    z = (fit.theta - truth) / fit.sigma
    assert np.all(np.abs(z) < 3.0), dict(zip(ID._PARAM_NAMES, np.round(z, 2)))
    nominal = ID.rigid_body_parameters(m)
    for b, body in enumerate(ID.JOINTS):
        sl = slice(2 * b, 2 * b + 2)
        err = np.linalg.norm(fit.theta[sl] - truth[sl]) / np.linalg.norm(truth[sl])
        err_nominal = np.linalg.norm(nominal[sl] - truth[sl]) / np.linalg.norm(truth[sl])
        assert err < 0.03 and err < 0.5 * err_nominal, (body, err, err_nominal)
    cal = excited["cal"]
    assert cal.samples == sum(fit.rows) and 1.0 <= cal.condition_number < ID.MAX_CONDITION
    assert all(k > 1.0 for k in cal.inflation)


def test_the_calibrated_estimator_sees_less_force_in_free_motion(excited):
    """Replaying the log's sensed samples: with the calibration's machine and friction the
    estimated wrench (truly zero in the air) is smaller than with the machine file's."""
    table, meta = read_run_log(excited["path"])
    m, cal = excited["m"], excited["cal"]
    col = {n: table.column(n).to_numpy() for n in table.column_names if n.endswith(("_pa", "_length_m", "_q_rad", "time_s"))}
    dt = meta["control_period_s"]
    nominal = E.EstimatorConfig(m, sample_period_s=dt)
    calibrated = ControllerConfig.build(m, dt, calibration=cal).estimator
    rms = []
    ok = (True, True, True)
    for cfg in (nominal, calibrated):
        state, w = E.init(cfg), []
        for k in range(0, table.num_rows):
            pc = tuple(float(col[f"{j}_cap_pa"][k]) for j in ID.JOINTS)
            pr = tuple(float(col[f"{j}_rod_pa"][k]) for j in ID.JOINTS)
            q = tuple(float(col[f"{j}_q_rad"][k]) for j in ID.JOINTS)
            f = tuple(a * c.cap_area_m2 - b * c.rod_area_m2 for a, b, c in zip(pc, pr, m.cylinders))
            lengths = tuple(float(col[f"{j}_length_m"][k]) for j in ID.JOINTS)
            s = SensedSample(float(col["time_s"][k]), pc, pr, lengths, f, q, ok, ok, ok, ok, False, ())
            est, state = E.step(cfg, state, s, q, 0.0, False)
            w.append(est.wrench[:2])
        w = np.array(w)[round(EX.EXCITE_FADE_S / dt):]
        rms.append(float(np.sqrt(np.mean(np.sum(w**2, axis=1)))))
    assert rms[1] < 0.9 * rms[0], rms


def test_the_calibration_file_round_trips(excited, tmp_path):
    cal = excited["cal"]
    path = tmp_path / "c.toml"
    cal.save(path)
    assert CF.load_calibration(path, excited["m"]) == cal
    text = path.read_text()
    assert "[friction.bucket]" in text and "coulomb_n_sigma" in text and "[fit]" in text
    assert not list(tmp_path.glob(".*.tmp"))  # atomic: no temporary left


# ------------------------------------------------------------------------------ bad logs


@pytest.fixture(scope="module")
def arrays(excited):
    return C.read_free_motion_log(excited["path"], excited["m"])


def test_a_joint_that_never_moves_is_named(arrays, excited):
    t, L, pc, pr = (a.copy() for a in arrays)
    L[:, 2] = L[0, 2]
    with pytest.raises(ID.CalibrationError, match=r"the bucket joint covered only 0° of its range \(170°\): a calibration "
                                                   r"needs at least 51° \(30 %\)"):
        ID.fit_arrays(excited["m"], t, L, pc, pr, source="frozen.parquet")


def test_a_ram_that_never_retracts_fast_is_named(arrays, excited):
    t, L, pc, pr = (a.copy() for a in arrays)
    c = excited["m"].cylinders[1]
    up = np.cumsum(np.concatenate([[0.0], np.maximum(np.diff(L[:, 1]), 0.0)]))
    L[:, 1] = c.length_min_m + c.stroke_m * (0.15 + 0.7 * up / up[-1])  # the stick only ever extends, over 70 %
    with pytest.raises(ID.CalibrationError, match=r"^log: the stick cylinder never moved faster than \d+ mm/s while "
                                                   r"retracting"):
        ID.fit_arrays(excited["m"], t, L, pc, pr, source="log")


def test_a_log_without_a_long_enough_stretch_is_an_error(arrays, excited):
    t, L, pc, pr = (a[:200].copy() for a in arrays)
    with pytest.raises(ID.CalibrationError, match="no stretch of valid samples longer than"):
        ID.fit_arrays(excited["m"], t, L, pc, pr)


def test_a_dig_log_or_another_machine_is_refused(excited, tmp_path):
    table, meta = read_run_log(excited["path"])
    import pyarrow as pa

    def rewrite(changes: dict) -> Path:
        md = dict(table.schema.metadata)
        md[b"digloop"] = json.dumps({**meta, **changes}).encode()
        path = tmp_path / f"log_{len(list(tmp_path.iterdir()))}.parquet"
        write_run_log(pa.Table.from_arrays(table.columns, schema=table.schema.with_metadata(md)), path)
        return path

    with pytest.raises(ID.CalibrationError, match="a dig's run log"):
        C.calibrate_log(rewrite({"run": None, "summary": {"finished": True}}), excited["m"])
    with pytest.raises(ID.CalibrationError, match="machine: the log was recorded on 'other', not"):
        C.calibrate_log(rewrite({"machine": "other"}), excited["m"])
    # an excitation shorter than digloop excite now allows: refused with the same constant
    short = {**meta["excitation"], "duration_s": EX.EXCITE_MIN_DURATION_S - 4.0}
    with pytest.raises(ID.CalibrationError, match=r"an excitation of 16 s: a calibration needs one of at least 20 s "
                                                   r"\(digloop excite --duration\)"):
        C.calibrate_log(rewrite({"excitation": short}), excited["m"])


def test_an_excitation_needs_the_soil_off():
    with pytest.raises(ID.CalibrationError, match="loam: the soil is enabled"):
        EX.run_excitation("loam", duration_s=10.0)


# ------------------------------------------------------------------------------ the file's errors


def _valid_text() -> str:
    z3, one3 = (10.0, 20.0, 30.0), (1.0, 2.0, 3.0)
    cal = CF.Calibration(K.default_machine().name, "x.parquet", "2026-12-16T00:00:00Z", (1.0, 2.0, 3.0, 4.0, 5.0, 6.0),
                        (0.1,) * 6, (7.0, 8.0, 9.0), one3, z3, one3, z3, one3, (-5.0, 0.0, 5.0), one3, 100, 12.5, z3,
                        (3.0, 4.0, 5.0), 5.0, 0.3, 0.02)
    return cal.to_toml()


def _keys(text: str) -> list[tuple[str, str]]:
    """(table, key) of every ``key = value`` line."""
    out, table = [], ""
    for line in text.splitlines():
        s = line.split("#")[0].strip()
        if s.startswith("["):
            table = s.strip("[]")
        elif "=" in s:
            out.append((table, s.split("=")[0].strip()))
    return out


_VALID = _valid_text()
_ALL_KEYS = _keys(_VALID)
_CORRUPTIONS = ("delete", "nan", "inf", "text", "negative", "bool", "unknown")


def _corrupt(text: str, table: str, key: str, how: str) -> str:
    lines, cur, out = text.splitlines(), "", []
    for line in lines:
        s = line.split("#")[0].strip()
        if s.startswith("["):
            cur = s.strip("[]")
        if cur == table and "=" in s and s.split("=")[0].strip() == key:
            if how == "delete":
                continue
            if how == "unknown":
                out += [line, f"{key}_typo = 1.0"]
                continue
            value = {"nan": "nan", "inf": "inf", "text": '"many"', "negative": "-1.0", "bool": "true"}[how]
            out.append(f"{key} = {value}")
            continue
        out.append(line)
    return "\n".join(out) + "\n"


def _bad(table: str, key: str, how: str) -> bool:
    """Whether the corruption makes the file invalid: text is a valid machine, log or date; a
    negative gravity lump or offset is valid; everything else breaks a rule."""
    strings = table == "" and key in ("machine", "log", "date")
    if how == "text":
        return not strings
    if how == "negative":
        return not (table in ("gravity", "offset") and not key.endswith("_sigma"))
    return True


@settings(max_examples=examples(120), deadline=None)
@given(item=st.sampled_from(_ALL_KEYS), how=st.sampled_from(_CORRUPTIONS))
def test_a_corrupted_calibration_file_names_the_file_and_the_key(tmp_path_factory, item, how):
    table, key = item
    text = _corrupt(_VALID, table, key, how)
    path = tmp_path_factory.mktemp("bad") / "bad.toml"
    path.write_text(text)
    dotted = f"{table}.{key}" if table else key
    if not _bad(table, key, how):
        CF.load_calibration(path)  # still valid
        return
    with pytest.raises(ID.CalibrationError) as e:
        CF.load_calibration(path)
    msg = str(e.value)
    assert msg.startswith(f"{path}: ") and "\n" not in msg
    named = f"{dotted}_typo" if how == "unknown" else dotted
    assert f": {named}: " in msg or (how == "delete" and key == "schema" and ": schema: missing" in msg), msg


def test_file_level_errors(tmp_path):
    p = tmp_path / "c.toml"
    with pytest.raises(ID.CalibrationError, match=r"c\.toml: cannot read"):
        CF.load_calibration(p)
    p.write_text("schema = 1\nmachine = [")
    with pytest.raises(ID.CalibrationError, match=r"c\.toml: not valid TOML"):
        CF.load_calibration(p)
    p.write_text(_VALID.replace("schema = 1", "schema = 2"))
    with pytest.raises(ID.CalibrationError, match=r"c\.toml: schema: only schema 1 is supported, got 2"):
        CF.load_calibration(p)
    p.write_text(_VALID)
    with pytest.raises(ID.CalibrationError, match=r"c\.toml: machine: the calibration is for '20-t class backhoe"):
        CF.load_calibration(p, K.shipped_machine("mini"))


# ------------------------------------------------------------------------------ the controller


def test_calibration_configures_the_estimator_only(excited):
    m, cal = excited["m"], excited["cal"]
    nominal = ControllerConfig.build(m)
    cfg = ControllerConfig.build(m, calibration=cal)
    assert cfg.machine == m and cfg.servo == nominal.servo and cfg.safety == nominal.safety
    assert cfg.sensing == nominal.sensing and cfg.residual == nominal.residual
    assert cfg.estimator.machine != m and cfg.estimator.friction == cal.friction
    assert cfg.estimator.friction[0].coulomb_n == cal.coulomb_n[0] > 0.0
    assert_close(ID.rigid_body_parameters(cfg.estimator.machine), cal.gravity_kgm + cal.inertia_kgm2, rtol=1e-9, what="β")
    assert nominal.estimator.friction is None


def test_the_campaign_builds_its_config_with_the_calibration(excited, monkeypatch, tmp_path):
    """``digloop dig --calibration`` loads the file and hands it to the config (built once)."""
    from digloop import campaign

    seen = []

    class Stop(Exception):
        pass

    def build(m, period, **kw):
        seen.append(kw.get("calibration"))
        raise Stop

    monkeypatch.setattr(campaign.ControllerConfig, "build", staticmethod(build))
    path = tmp_path / "c.toml"
    excited["cal"].save(path)
    with pytest.raises(Stop):
        main(["dig", "--calibration", str(path), "--quiet"])
    assert seen == [excited["cal"]]


def test_carried_loads_are_weighed_within_one_percent_of_the_rated_payload(excited):
    """loam_mismatch with IMUs, calibrated from the module's 20 s free-motion
    excitation: the weighed payload of four finished digs against the
    plant's, RMS within 1 % of the bucket's rated payload (heaped capacity × 1800 kg/m³,
    `bench/estimator.py`); each stated σ covers its error (measured, the scenario's seed 5:
    +1.37, +0.88, +0.40, +0.71 %, RMS 0.91 % of 2142 kg; with a seed-1 excitation 0.38 %)."""
    m, cal = excited["m"], excited["cal"]
    cfg = ControllerConfig.build(m, 0.01, calibration=cal)
    rated = m.bucket_capacity_m3 * 1800.0
    errs = []
    for seed in (1, 2, 3, 4):
        s = run_dig(dataclasses.replace(load_scenario("loam_mismatch"), seed=seed), m, config=cfg)
        assert s.finished and s.carried_s > 0.5
        err = s.payload_est_kg - s.payload_kg
        assert abs(err) <= 2.0 * s.payload_sigma_kg
        errs.append(err / rated)
    rms = math.sqrt(sum(e * e for e in errs) / len(errs))
    print(f"\npayload errors {[round(e * 100, 2) for e in errs]} % of {rated:.0f} kg, RMS {rms * 100:.2f} %")
    assert rms <= 0.01


# ------------------------------------------------------------------------------ the CLI


@pytest.mark.parametrize("argv, message", [
    (["calibrate", "missing.parquet", "-o", "{tmp}/c.toml"], "missing.parquet: no such file"),
    (["calibrate", "{log}", "-o", "{tmp}/nodir/c.toml"], "-o/--out: the directory"),
    (["calibrate", "{log}", "--machine", "mini", "-o", "{tmp}/c.toml"], "machine: the log was recorded on"),
    (["excite", "--scenario", "loam", "-o", "{tmp}/e.parquet"], "loam: the soil is enabled"),
    (["excite", "--scenario", "no_such", "-o", "{tmp}/e.parquet"], "no shipped scenario"),
    (["excite", "--duration", "2", "-o", "{tmp}/e.parquet"], "--duration: must be a number of seconds from 20 to 300, got '2'"),
    (["excite", "--duration", "1e9", "-o", "{tmp}/e.parquet"], "--duration: must be a number of seconds from 20 to 300"),
    (["excite", "--duration", "nan", "-o", "{tmp}/e.parquet"], "--duration: must be a number of seconds from 20 to 300"),
    (["dig", "--calibration", "{tmp}/missing.toml"], "missing.toml: cannot read"),
    (["dig", "--machine", "mini", "--calibration", "{cal}"], "machine: the calibration is for"),
    (["estimate", "{log}", "--calibration", "{tmp}/missing.toml", "-o", "{tmp}/o.csv"], "missing.toml: cannot read"),
])
def test_bad_input_is_one_line_and_exit_code_2(argv, message, excited, tmp_path, capsys):
    cal = tmp_path / "cal.toml"
    excited["cal"].save(cal)
    argv = [a.format(tmp=tmp_path, log=excited["path"], cal=cal) for a in argv]
    try:
        code = main(argv)
    except SystemExit as e:  # argparse's usage errors
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and message in err, err


def test_calibrate_and_estimate_from_the_command_line(excited, tmp_path, capsys):
    out = tmp_path / "c.toml"
    assert main(["calibrate", str(excited["path"]), "-o", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out, parse_constant=lambda name: pytest.fail(f"not strict JSON: {name}"))
    assert report["output"] == str(out) and report["samples"] == excited["cal"].samples
    cal = CF.load_calibration(out, excited["m"])
    assert cal.gravity_kgm == excited["cal"].gravity_kgm and cal.friction == excited["cal"].friction
    est = tmp_path / "e.csv"
    assert main(["estimate", str(excited["path"]), "--calibration", str(out), "-o", str(est)]) == 0
    assert f"calibrated with {out}" in capsys.readouterr().out and est.is_file()


def test_an_ill_conditioned_regressor_names_what_it_cannot_separate(arrays, excited, monkeypatch):
    monkeypatch.setattr(ID, "MAX_CONDITION", 2.0)
    with pytest.raises(ID.CalibrationError, match=r"^log: the log does not separate the .+ \(condition number .+ > 2e\+00\): "
                                                   r"excite the joints more independently"):
        ID.fit_arrays(excited["m"], *arrays, source="log")
