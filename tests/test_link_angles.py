"""Joints sensed as link angles (`kinematics.AngleSensors`, the machine file's
``[angle_sensors]``): the geometry's round trips over the joint ranges, its batch twin, the
machine file's checks, the tick's stage before sensing (`controller.link_angles`), the offline
estimate of a log in angles, and a closed-loop dig whose joints are sensed as angles.

Tolerances are the float budgets of the chains they test (`_budget`): a joint angle comes back
from a ram length through an arccos (or the four-bar's circle intersections), so its error is a
few roundings of the length over the moment arm, δq ≈ k·ε·L/|dL/dq|, plus the roundings of the
pitches' differences, ε·|θ| each.
"""

from __future__ import annotations

import math
import re
import tomllib
from importlib import resources

import numpy as np
import pytest
from conftest import MACHINES, assert_close, examples, joint_fractions, pose_at, run_cli, seeded_poses
from hypothesis import given, settings
from hypothesis import strategies as st

import kinematics as K
from controller import link_angles as LA
from controller.loop import ControllerConfig, controller_init, step
from controller.types import Measurement
from kinematics import batch
from kinematics import geometry as G

EPS = float(np.finfo(float).eps)
JOINTS = ("boom", "stick", "bucket")
#: mounting offsets of the test machines' sensors, rad (boom, stick, bucket's body): a bracket a
#: degree or so off on boom and stick, the rocker's sensor along the rocker's own face
OFFSETS = (0.021, -0.013, 0.35)


def _data(name: str) -> dict:
    return tomllib.loads(resources.files("kinematics").joinpath("machines", f"{name}.toml").read_text())


def angle_machine(name: str = "default", body: str = "rocker", offsets=OFFSETS, house: float | None = None,
                  bucket_length_min: float | None = None) -> K.Machine:
    """A shipped machine with its joints sensed as link angles (``[angle_sensors]`` added)."""
    d = _data(name)
    d["angle_sensors"] = {"boom": {"offset_rad": offsets[0]}, "stick": {"offset_rad": offsets[1]},
                          "bucket": {"body": body, "offset_rad": offsets[2]}}
    if house is not None:
        d["angle_sensors"]["house"] = {"offset_rad": house}
    if bucket_length_min is not None:
        d["cylinders"]["bucket"]["length_min"] = bucket_length_min
    return K.machine_from_dict(d, f"{name}+angles")


#: the default machine with a bucket stroke short enough (1.75 m of 1.484–2.588 m) that its
#: link's angle turns one way over it: the shipped strokes take the link past its turning point
LINK_STROKE_MIN_M = 1.75


def _budget(m: K.Machine, q) -> np.ndarray:
    """Per joint, the round trip's float budget, rad (module docstring): k = 64 roundings of
    the length over the moment arm, and of the pitches' differences (|θ| ≤ 2π)."""
    lengths = np.array(K.ram_lengths(m, q))
    arms = np.abs(np.array(K.moment_arms(m, q)))
    return 64 * EPS * (2 * math.pi + lengths / arms)


def _wrapped(a, b) -> np.ndarray:
    return np.abs(np.remainder(np.asarray(a) - np.asarray(b) + math.pi, 2 * math.pi) - math.pi)


@pytest.fixture(scope="module", params=[(n, b) for n in MACHINES for b in ("bucket", "rocker")] + [("default", "link")],
                ids=lambda p: f"{p[0]}-{p[1]}")
def sensed(request) -> K.Machine:
    name, body = request.param
    return angle_machine(name, body, house=-0.04, bucket_length_min=LINK_STROKE_MIN_M if body == "link" else None)


# ------------------------------------------------------------------------------- geometry


@settings(max_examples=examples(60))
@given(frac=joint_fractions(), house=st.floats(-0.3, 0.3))
def test_angles_to_lengths_to_angles_round_trip_over_the_joint_ranges(sensed, frac, house):
    """q → what the sensors read (house pitched) → ram lengths → q, by the strokes' inverse and
    by the angles' own; both within the float budget, over the whole stroke-limited range."""
    m = sensed
    q = pose_at(m, frac)
    a = K.link_angles(m, q, house_rad=house)
    lengths = G.ram_lengths_from_angles_linkage(m.linkage, m.angle_sensors, *a)
    budget = _budget(m, q)
    assert (_wrapped(K.joint_angles(m, lengths), q) <= budget).all(), (q, lengths)
    assert (_wrapped(K.joint_angles_from_link_angles(m, a), q) <= budget).all()
    assert_close(lengths, K.ram_lengths(m, q), rtol=64 * EPS, what="lengths")


def test_the_round_trip_error_is_well_inside_its_budget(sensed):
    """The budget is not loose by orders of magnitude: over 2000 seeded poses the worst error is
    within 1/8 of it … and above 1/2000 of it (the chain does round)."""
    m = sensed
    worst = 0.0
    for q in seeded_poses(m, 2000, seed=3):
        a = K.link_angles(m, q, house_rad=0.05)
        back = K.joint_angles(m, G.ram_lengths_from_angles_linkage(m.linkage, m.angle_sensors, *a))
        worst = max(worst, float(np.max(_wrapped(back, q) / _budget(m, q))))
    assert 1 / 2000 < worst <= 1 / 8, worst


def test_the_batch_twin_gives_the_scalar_lengths(sensed):
    """`kinematics.batch.ram_lengths_from_angles` against the tick's kernel, row by row, on
    seeded poses and on readings it must refuse (NaN, ±inf, beyond a dead point, a four-bar
    that does not close); a huge finite reading is a direction like any other (mod 2π)."""
    m = sensed
    rows = [K.link_angles(m, q, house_rad=h) for q, h in zip(seeded_poses(m, 300, seed=5), np.linspace(-0.2, 0.2, 300))]
    good = rows[0]
    rows += [good._replace(boom_rad=math.nan), good._replace(stick_rad=math.inf), good._replace(house_rad=-math.inf),
             good._replace(boom_rad=good.boom_rad + math.pi), good._replace(bucket_rad=good.bucket_rad + 2.5),
             good._replace(stick_rad=1e300)]
    scalar = np.array([G.ram_lengths_from_angles_linkage(m.linkage, m.angle_sensors, *r) for r in rows])
    arr = np.array(rows)
    vec = batch.ram_lengths_from_angles(m, arr[:, 1:], arr[:, 0])
    assert np.array_equal(np.isnan(vec), np.isnan(scalar))
    assert np.isnan(scalar[300:305]).any(axis=1).all()  # each refused row loses a joint
    assert not np.isnan(scalar[:300]).any()
    assert_close(vec[~np.isnan(vec)], scalar[~np.isnan(scalar)], rtol=16 * EPS, what="lengths")


@settings(max_examples=examples(200))
@given(readings=st.tuples(*[st.floats(allow_nan=True, allow_infinity=True)] * 4))
def test_any_readings_give_a_length_the_strokes_map_back_or_nan(readings):
    """Whatever the sensors say, the kernel never raises, and each length it gives is one the
    stroke path (`joint_angle_linkage`, what sensing uses) maps back to the joint angle the
    readings imply: never the mirror pose beyond a dead point."""
    m = angle_machine("default", "rocker", house=0.01)
    s, lk = m.angle_sensors, m.linkage
    house, boom, stick, bucket = readings
    lengths = G.ram_lengths_from_angles_linkage(lk, s, house, boom, stick, bucket)
    with np.errstate(invalid="ignore", over="ignore"):
        th0, th1, th2 = house - s.house_offset_rad, boom - s.boom_offset_rad, stick - s.stick_offset_rad
        implied = (th1 - th0, th2 - th1, G.bucket_angle_from_direction_linkage(lk, s, bucket - s.bucket_offset_rad - th2, 0.0))
    for i, (length, q) in enumerate(zip(lengths, implied)):
        assert isinstance(length, float)
        if math.isnan(length):
            continue
        arm = abs(G.moment_arm_linkage(lk, i, q))
        back = G.joint_angle_linkage(lk, i, length, m.q_ref[i])
        assert _wrapped(back, q) <= 64 * EPS * (abs(q) + 2 * math.pi + length / arm), (i, readings)


def test_the_shipped_rockers_sense_the_bucket_with_margin():
    """`kinematics.machine.MIN_BUCKET_SENSOR_RATE` (0.1) against the shipped machines: a
    rocker's angle moves ≥ 0.27 rad per rad of bucket over the whole stroke."""
    from kinematics.machine import MIN_BUCKET_SENSOR_RATE

    for name in MACHINES:
        m = K.shipped_machine(name)
        rates = [G.fourbar_rates(m.linkage, q)[2] for q in np.linspace(m.q_min[2], m.q_max[2], 401)]
        assert min(rates) >= 0.26 > MIN_BUCKET_SENSOR_RATE, (name, min(rates))


# ------------------------------------------------------------------------- the machine file


def _angle_table(**changes) -> dict:
    t = {"boom": {"offset_rad": 0.0}, "stick": {"offset_rad": 0.0}, "bucket": {"body": "rocker", "offset_rad": 0.0}}
    for path, value in changes.items():
        *head, last = path.split("__")
        d = t
        for k in head:
            d = d.setdefault(k, {})
        if value is None:
            del d[last]
        else:
            d[last] = value
    return t


def _toml(text: str, table) -> str:
    """The machine file ``text`` with ``[angle_sensors]`` (numbers, strings, lists of strings)."""
    if not isinstance(table, dict):  # a top-level key goes before the first table
        return f"angle_sensors = {table!r}\n".replace("'", '"') + text

    def value(v) -> str:
        return ("nan" if isinstance(v, float) and math.isnan(v) else repr(v)).replace("'", '"')

    lines = ["[angle_sensors]"] + [f"{k} = {value(v)}" for k, v in table.items() if not isinstance(v, dict)]
    for name, sub in table.items():
        if isinstance(sub, dict):
            lines += [f"[angle_sensors.{name}]"] + [f"{k} = {value(v)}" for k, v in sub.items()]
    return text + "\n" + "\n".join(lines) + "\n"


@pytest.mark.parametrize("table, message", [
    ("x", r"angle_sensors: expected a table"),
    (_angle_table(arm={"offset_rad": 0.0}), r"angle_sensors\.arm: unknown key \(allowed: boom, stick, bucket, house\)"),
    (_angle_table(stick=None), r"angle_sensors\.stick: missing"),
    (_angle_table(boom=0.0), r"angle_sensors\.boom: expected a table"),
    (_angle_table(boom__offset_rad=None), r"angle_sensors\.boom\.offset_rad: missing"),
    (_angle_table(boom__offset=0.0), r"angle_sensors\.boom\.offset: unknown key \(allowed: offset_rad\)"),
    (_angle_table(stick__offset_rad="1°"), r"angle_sensors\.stick\.offset_rad: expected a number, got '1°'"),
    (_angle_table(stick__offset_rad=math.nan), r"angle_sensors\.stick\.offset_rad: must be finite"),
    (_angle_table(house__offset_rad=5.0), r"angle_sensors\.house\.offset_rad: must be within ±π, got 5\.0 \(radians, not degrees\)"),
    (_angle_table(bucket__body=None), r"angle_sensors\.bucket\.body: missing"),
    (_angle_table(bucket__body="stick"), r"angle_sensors\.bucket\.body: must be one of bucket, rocker, link, got 'stick'"),
    (_angle_table(bucket__body=["rocker"]), r"angle_sensors\.bucket\.body: must be one of bucket, rocker, link, got \['rocker'\]"),
    (_angle_table(boom__body="boom"), r"angle_sensors\.boom\.body: unknown key"),
    (_angle_table(bucket__body="link"), r"angle_sensors\.bucket\.body: the link's angle turns back within the bucket's "
                                        r"stroke \(dβ/dq3 from -0\.023 to 0\.663\): it cannot sense the bucket; put it on "
                                        r"bucket or rocker"),
])
def test_a_bad_angle_sensors_table_names_the_field(tmp_path, table, message):
    d = _data("default")
    d["angle_sensors"] = table
    with pytest.raises(K.MachineError, match=rf"^<machine>: {message}"):
        K.machine_from_dict(d)
    path = tmp_path / "m.toml"
    path.write_text(_toml(resources.files("kinematics").joinpath("machines", "default.toml").read_text(), table))
    code, out, err = run_cli(["rate", "--machine", str(path)])
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert f"{path}: angle_sensors" in err


def test_a_link_sensor_that_barely_turns_is_refused_and_one_that_turns_is_taken():
    """With a bucket stroke from 1.70 m the link still turns one way, but by 0.09 rad per rad of
    bucket at its short end (below `MIN_BUCKET_SENSOR_RATE`); from `LINK_STROKE_MIN_M` it is
    accepted, its four-bar branch derived on load."""
    with pytest.raises(K.MachineError, match=r"angle_sensors\.bucket\.body: the link's angle moves less than 0\.1 rad "
                                             r"per rad of bucket somewhere in the stroke \(dβ/dq3 from 0\.0"):
        angle_machine("default", "link", bucket_length_min=1.70)
    s = angle_machine("default", "link", bucket_length_min=LINK_STROKE_MIN_M).angle_sensors
    assert s.bucket_body == "link" and s.link_side in (1.0, -1.0)
    assert angle_machine("default", "rocker").angle_sensors.link_side == 0.0


def test_a_machine_without_the_table_senses_strokes():
    m = K.default_machine()
    assert m.angle_sensors is None
    with pytest.raises(K.KinematicsError, match=r"senses its joints by strokes: its file has no \[angle_sensors\]"):
        K.link_angles(m, m.q_ref)
    s = angle_machine(house=0.02).angle_sensors
    assert (s.bucket_body, s.boom_offset_rad, s.stick_offset_rad, s.bucket_offset_rad, s.house_offset_rad) == \
        ("rocker", *OFFSETS, 0.02)


def test_joint_angles_from_unreachable_link_angles_name_the_joint():
    m = angle_machine()
    a = K.link_angles(m, m.q_ref)
    with pytest.raises(K.KinematicsError, match=r"^boom joint: the link angles .* cannot reach"):
        K.joint_angles_from_link_angles(m, a._replace(boom_rad=a.boom_rad + math.pi))
    with pytest.raises(K.KinematicsError, match=r"^bucket joint"):
        K.joint_angles_from_link_angles(m, a._replace(bucket_rad=math.inf))


# ----------------------------------------------------------------- the measurement and the tick

NAN3, TRUE3, FALSE3 = (math.nan,) * 3, (True,) * 3, (False,) * 3


def in_angles(m: K.Machine, meas: Measurement, q=None, house_rad: float = 0.0) -> Measurement:
    """``meas`` as a machine sensed by link angles sends it: what ``m``'s sensors read at the
    joint angles of its strokes (or at ``q``), the strokes themselves not sent."""
    q = K.joint_angles(m, meas.length_m) if q is None else q
    a = K.link_angles(m, q, house_rad=house_rad)
    return Measurement(
        meas.tick, meas.stamp_s, meas.cap_v, meas.rod_v, NAN3, meas.cap_valid, meas.rod_valid, FALSE3,
        meas.gyro_rad_s, meas.accel_x_m_s2, meas.accel_y_m_s2, meas.imu_stamp_s, meas.imu_valid, meas.operator_stop,
        link_angle_rad=(a.boom_rad, a.stick_rad, a.bucket_rad), link_angle_valid=TRUE3,
        house_angle_rad=a.house_rad, house_angle_valid=m.angle_sensors.house_offset_rad is not None)


def test_checked_cleans_the_angle_fields_like_the_others():
    """The link-angle fields (NaN / False when not given) go through `Measurement.checked` as
    every other: plain floats or NaN, flags True only for True, three entries."""
    m = Measurement(1, 0.0, NAN3, NAN3, NAN3, FALSE3, FALSE3, FALSE3)
    assert m.link_angle_valid == FALSE3 and m.house_angle_valid is False and math.isnan(m.house_angle_rad)
    raw = Measurement(1, 0.0, NAN3, NAN3, NAN3, FALSE3, FALSE3, FALSE3, link_angle_rad=[np.float64(0.1), "x"],
                      link_angle_valid=(np.bool_(True), 1, True), house_angle_rad=np.float32(0.5),
                      house_angle_valid=1)  # type: ignore[arg-type]
    c = Measurement.checked(raw)
    assert c.link_angle_rad[0] == 0.1 and type(c.link_angle_rad[0]) is float and math.isnan(c.link_angle_rad[1])
    assert math.isnan(c.link_angle_rad[2]) and c.link_angle_valid == (True, False, True)
    assert c.house_angle_rad == 0.5 and type(c.house_angle_rad) is float and c.house_angle_valid is False
    assert Measurement.checked(object()).link_angle_valid == FALSE3


@pytest.fixture(scope="module")
def recorded():
    """``(strokes config, angles config, measurements)``: 9 s of a closed-loop loam dig at
    100 Hz on the default machine's strokes; the angles' config is the same machine with
    `OFFSETS` and a house sensor, sharing the servo design."""
    from controller.loop import Controller
    from controller.trajectory import sample
    from sim.plant import SimMachine

    m = K.default_machine()
    cfg = ControllerConfig.build(m, 0.01)
    cfg_angles = ControllerConfig.build(angle_machine(house=0.002), 0.01, servo=cfg.servo)
    plant = SimMachine("loam", m, q0=sample(cfg.plan, 0.0).q_rad)
    ctl = Controller(cfg)
    meas = []
    for _ in range(900):
        meas.append(plant.read())
        plant.write(ctl.step(meas[-1]))
        plant.advance(plant.scenario.control_every_steps)
    return cfg, cfg_angles, meas


def test_a_dig_replayed_in_angles_gives_the_commands_of_its_strokes(recorded):
    """The tick on a machine sensed by link angles, fed a recorded dig's strokes turned into
    what its sensors read, does what the strokes' tick did: the same modes, reasons and faults
    every tick, lengths within 64 ε, valve commands within 1e-9 (the lengths' ≈ 4e-14 m
    through the servo's gains, < 1e3 per m, and the observers' 1/Δt of 100 per s; measured
    5e-13)."""
    cfg, cfg_angles, meas = recorded
    a, b = controller_init(cfg), controller_init(cfg_angles)
    for mm in meas:
        ca, a, ia = step(cfg, a, mm)
        cb, b, ib = step(cfg_angles, b, in_angles(cfg_angles.machine, mm))
        assert (ib.mode, ib.phase, ib.faults, ib.sensing_reasons) == (ia.mode, ia.phase, ia.faults, ia.sensing_reasons)
        assert_close(ib.ram_length_m, ia.ram_length_m, rtol=64 * EPS, what=f"tick {mm.tick}")
        assert_close(cb.valve, ca.valve, atol=1e-9, what=f"tick {mm.tick}")
    assert ia.mode == "done" and ia.faults == ()


def test_a_failed_stick_sensor_takes_the_bucket_joint_with_it_and_stops_the_machine(recorded):
    """A pitch enters two joints: an invalid stick angle leaves the stick and the bucket joint
    without lengths (sensing's ``missing``), a length_sensor fault and a latched stop; a house
    sensor's takes the boom."""
    _, cfg, meas = recorded
    state = controller_init(cfg)
    for mm in meas[:50]:
        _, state, info = step(cfg, state, in_angles(cfg.machine, mm))
    good = in_angles(cfg.machine, meas[50])
    for field, value, lost in (("link_angle_valid", (True, False, True), ("stick", "bucket")),
                               ("house_angle_valid", False, ("boom",))):
        bad = Measurement(**{**{f: getattr(good, f) for f in Measurement.__dataclass_fields__}, field: value})
        cmd, after, info = step(cfg, state, bad)
        assert [str(r) for r in info.sensing_reasons] == [f"{j}.length: missing (nan)" for j in lost]
        assert info.faults == ("length_sensor",) and after.safety.latched and cmd.valve == (0.0, 0.0, 0.0)


def test_an_angle_past_the_stroke_is_refused_with_its_length_and_one_past_a_dead_point_is_missing(recorded):
    """Within the linkage's reach but off the cylinder: the length it implies, refused by the
    stroke's range with the figure. Past the boom cylinder's dead point: no length at all."""
    _, cfg, meas = recorded
    m = cfg.machine
    q = K.joint_angles(m, meas[0].length_m)
    past = (m.q_max[0] + 0.2, q[1], q[2])
    sample = LA.to_lengths(m, in_angles(m, meas[0], q=past))
    assert sample.length_valid == TRUE3 and sample.length_m[0] > m.cylinders[0].length_max_m + 0.03
    _, _, info = step(cfg, controller_init(cfg), sample)
    assert str(info.sensing_reasons[0]).startswith("boom.length: out_of_range (") and info.faults == ("length_sensor",)
    mirror = LA.to_lengths(m, in_angles(m, meas[0], q=(-q[0] - 2 * m.linkage.b_off, q[1], q[2])))
    assert mirror.length_valid == (False, True, True) and math.isnan(mirror.length_m[0])


@settings(max_examples=examples(200))
@given(angles=st.tuples(*[st.floats(allow_nan=True, allow_infinity=True)] * 4),
       valid=st.tuples(*[st.sampled_from([True, False, None, 1])] * 4))
def test_the_stage_never_raises_and_an_invalid_angle_is_an_invalid_length(angles, valid):
    m = angle_machine(house=0.0)
    raw = Measurement(3, 0.03, (1.0,) * 3, (1.0,) * 3, (2.5,) * 3, TRUE3, TRUE3, TRUE3, link_angle_rad=angles[:3],
                      link_angle_valid=valid[:3], house_angle_rad=angles[3], house_angle_valid=valid[3])
    checked = Measurement.checked(raw)
    out = LA.to_lengths(m, checked)
    ok = [v is True and math.isfinite(a) for v, a in zip(valid, angles)]
    needs = ((3, 0), (0, 1), (1, 2))  # each joint's two pitches (house, boom, stick, bucket)
    for i, (j, k) in enumerate(needs):
        assert out.length_valid[i] == (out.length_m[i] == out.length_m[i])
        if not (ok[j] and ok[k]):
            assert not out.length_valid[i]
    assert (out.tick, out.cap_v, out.link_angle_rad, out.house_angle_valid) == \
        (checked.tick, checked.cap_v, checked.link_angle_rad, checked.house_angle_valid)  # the rest as it came


def test_the_stage_builds_the_measurement_field_by_field_in_order():
    """`to_lengths` builds its `Measurement` positionally (the tick's speed), one field per line
    with its name as a comment: the comments are the dataclass's fields in their order."""
    import re
    from pathlib import Path

    text = Path(LA.__file__).read_text(encoding="utf-8")
    body = re.search(r"return Measurement\(\n((?:[^\n]*\n)*?)\s*\)\n", text).group(1)
    names = re.findall(r",\s*#\s*(\w+)\s*$", body, flags=re.M)
    assert tuple(names) == tuple(Measurement.__dataclass_fields__)


# ---------------------------------------------------------------------- the offline estimate

N_LOG = 24
HOUSE_OFFSET = -0.015  # rad, the house sensor's mounting offset in the log tests
#: the angle log's own names and units: degrees, a stick sensor mounted facing the other way
#: (it reads the pitch negated: scale −1), a logger that wrote the bucket sensor less 90°
#: (offset 90), the house in rad; bar and ms
ANGLE_MAP = """\
[time]
column = "t_ms"
unit = "ms"
[boom_angle]
column = "imu_boom_pitch"
unit = "deg"
[stick_angle]
column = "imu_arm_pitch"
unit = "deg"
scale = -1.0
[bucket_angle]
column = "dogbone_pitch"
unit = "deg"
offset = 90.0
[house_angle]
column = "chassis_pitch"
unit = "rad"
""" + "".join(f'[{j}_{s}]\ncolumn = "p_{j}_{s}"\nunit = "bar"\n' for j in JOINTS for s in ("cap", "rod"))


def _logs(m: K.Machine) -> tuple[dict, dict]:
    """(the strokes' log, standard names; the angles' log, `ANGLE_MAP`'s names) of the same
    poses, pressures and payload: a sweep of the three cylinders, the house pitching from
    −0.05 to 0.05 rad, time at 100 Hz."""
    s = np.linspace(0.15, 0.85, N_LOG)
    house = np.linspace(-0.05, 0.05, N_LOG)
    strokes: dict[str, np.ndarray] = {"time_s": 0.5 + 0.01 * np.arange(N_LOG)}
    q = np.array([pose_at(m, (u, 1.0 - u, u)) for u in s])
    lengths = np.array([K.ram_lengths(m, qi) for qi in q])
    readings = np.array([K.link_angles(m, qi, house_rad=h) for qi, h in zip(q, house)])
    for k, j in enumerate(JOINTS):
        strokes[f"{j}_length_m"] = lengths[:, k]
    for k, j in enumerate(JOINTS):
        strokes[f"{j}_cap_pa"] = 4e6 + 8e6 * s * (k + 1) / 3
        strokes[f"{j}_rod_pa"] = 1.5e6 + 1e6 * s[::-1]
    angles = {"t_ms": strokes["time_s"] * 1e3, "imu_boom_pitch": np.degrees(readings[:, 1]),
              "imu_arm_pitch": -np.degrees(readings[:, 2]), "dogbone_pitch": np.degrees(readings[:, 3]) - 90.0,
              "chassis_pitch": readings[:, 0],
              **{f"p_{j}_{sd}": strokes[f"{j}_{sd}_pa"] / 1e5 for j in JOINTS for sd in ("cap", "rod")}}
    return strokes, angles


def _write_csv(path, cols: dict):
    import csv

    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(list(cols))
        w.writerows([["" if v != v else repr(float(v)) for v in row] for row in zip(*cols.values())])
    return path


def _read(path) -> dict:
    import pyarrow.parquet as pq

    t = pq.read_table(path)
    return {n: t.column(n).to_numpy() for n in t.column_names}


@pytest.fixture(scope="module")
def angles_file(tmp_path_factory):
    """The default machine's file with the rocker-mounted sensors of `OFFSETS` and a house
    sensor: ``(path, machine)``."""
    text = resources.files("kinematics").joinpath("machines", "default.toml").read_text()
    table = {"boom": {"offset_rad": OFFSETS[0]}, "stick": {"offset_rad": OFFSETS[1]},
             "bucket": {"body": "rocker", "offset_rad": OFFSETS[2]}, "house": {"offset_rad": HOUSE_OFFSET}}
    path = tmp_path_factory.mktemp("machine") / "angles.toml"
    path.write_text(_toml(text, table))
    return path, K.load_machine(path)


def test_a_log_in_degrees_through_a_map_gives_the_wrench_of_its_strokes(angles_file, tmp_path):
    """The same poses logged as strokes (standard names) and as link angles in degrees, with
    mounting offsets, a negated sensor, a logger's zero and a pitching house, through a column
    map: ``digloop estimate`` gives the same joint angles, pose, wrench, P, γ and pin forces.
    Tolerance: the angles' round trip is ≈ 1e-14 rad (`_budget`), and deg → rad, the scale and
    the offsets round a few times more; the wrench moves by ∂F/∂q · δq, far inside 1e-9 of each
    record's largest component (as tests/test_column_map.py's conversions)."""
    from digloop import offline

    path, m = angles_file
    strokes, angles = _logs(m)
    (tmp_path / "map.toml").write_text(ANGLE_MAP)
    _write_csv(tmp_path / "strokes.csv", strokes)
    _write_csv(tmp_path / "angles.csv", angles)
    code, out, err = run_cli(["estimate", str(tmp_path / "strokes.csv"), "-o", str(tmp_path / "s.parquet")])
    assert code == 0 and err == ""
    code, out, err = run_cli(["estimate", str(tmp_path / "angles.csv"), "--machine", str(path), "--columns",
                              str(tmp_path / "map.toml"), "-o", str(tmp_path / "a.parquet"), "--json"])
    assert code == 0 and err == "", err
    import json

    r = json.loads(out)
    assert (r["joints"], r["rows_nan"], r["pressures"]) == ("link angles", 0, "Pa")
    a, b = _read(tmp_path / "a.parquet"), _read(tmp_path / "s.parquet")
    for n in offline.OUTPUT_COLUMNS:
        assert_close(a[n], b[n], rtol=1e-9, atol=1e-9 * float(np.nanmax(np.abs(b[n]))), what=n)
    assert np.isfinite(a["gamma_rad"]).all()
    # the strokes' log read for the angles' machine: its strokes, since it has no angle column
    assert offline.read_log(tmp_path / "strokes.csv", machine=m).angles_rad is None


def test_rows_whose_angles_are_missing_or_out_of_reach_are_counted_apart(angles_file, tmp_path):
    path, m = angles_file
    strokes, angles = _logs(m)
    std = {"time_s": strokes["time_s"], **{f"{j}_angle_rad": np.radians(angles[c]) for j, c in
                                          zip(JOINTS, ("imu_boom_pitch", "imu_arm_pitch", "dogbone_pitch"))}}
    std["stick_angle_rad"] *= -1.0
    std["bucket_angle_rad"] += math.pi / 2
    std["meas_house_angle_rad"] = angles["chassis_pitch"]
    std.update({k: v for k, v in strokes.items() if k.endswith("_pa")})
    std["boom_angle_rad"][3] = math.nan
    std["meas_house_angle_rad"][5] = math.nan
    std["boom_angle_rad"][7] += math.pi  # past the boom cylinder's dead point: the mirror pose
    std["boom_cap_pa"][9] = math.nan
    _write_csv(tmp_path / "log.csv", std)
    code, out, err = run_cli(["estimate", str(tmp_path / "log.csv"), "--machine", str(path), "-o",
                              str(tmp_path / "e.csv")])
    assert code == 0, err
    assert "joints from link angles" in out
    assert "       2 rows: a link angle is missing" in out and "       1 rows: a pressure is missing" in out
    assert "       1 rows: link angles the linkage cannot reach (beyond a dead point, or the four-bar open)" in out
    from digloop import offline

    r = offline.estimate_log(tmp_path / "log.csv", m, tmp_path / "e.parquet")
    assert r["rows_nan_by_reason"] == {"angle_missing": 2, "angle_out_of_reach": 1, "stroke_out_of_range": 0,
                                       "not_assemblable": 0, "pressure_missing": 1, "payload_missing": 0, "other": 0}


@pytest.mark.parametrize("map_text, machine, message", [
    ('[boom_angle]\ncolumn = "a"\nunit = "grad"\n', "angles",
     r"\[boom_angle\] unit: unknown unit 'grad' \(for boom_angle: rad, deg\)"),
    ('[boom_angle]\ncolumn = "a"\nunit = "mm"\n', "angles",
     r"\[boom_angle\] unit: a unit of the wrong kind 'mm' \(for boom_angle: rad, deg\)"),
    ('[stick_angle]\ncolumn = "a"\nunit = "deg"\nscale = 0\n', "angles", r"\[stick_angle\] scale: must be a finite non-zero"),
    ('[bucket_angle]\ncolumn = "a"\nunit = "deg"\noffset = "90"\n', "angles", r"\[bucket_angle\] offset: must be a finite"),
    ('[boom_angle]\ncolumn = "a"\nunit = "deg"\n', "default",
     r"\[boom_angle\]: machine '20-t class backhoe \(Caterpillar 320 figures\)' senses its joints by strokes \(its file "
     r"has no \[angle_sensors\]\)"),
    ('[house_angle]\ncolumn = "a"\nunit = "deg"\n', "no house",
     r"\[house_angle\]: machine '.*' senses no house angle \(its file has no \[angle_sensors\.house\]\)"),
])
def test_a_map_of_angles_the_estimate_cannot_use_is_one_line(angles_file, tmp_path, map_text, machine, message):
    path, m = angles_file
    if machine == "no house":
        path = tmp_path / "nohouse.toml"
        path.write_text(angles_file[0].read_text().replace("[angle_sensors.house]\noffset_rad = -0.015\n", ""))
    strokes, angles = _logs(m)
    _write_csv(tmp_path / "log.csv", {"a": np.degrees(angles["imu_boom_pitch"]), **strokes})
    (tmp_path / "map.toml").write_text(map_text)
    code, out, err = run_cli(["estimate", str(tmp_path / "log.csv"), "--machine", "default" if machine == "default" else
                              str(path), "--columns", str(tmp_path / "map.toml"), "-o", str(tmp_path / "e.csv")])
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert re.search(rf"{re.escape(str(tmp_path / 'map.toml'))}: {message}", err), err
    assert not (tmp_path / "e.csv").exists()


def test_a_log_of_angles_without_all_its_columns_names_them(angles_file, tmp_path):
    path, m = angles_file
    strokes, angles = _logs(m)
    cols = {"time_s": strokes["time_s"], "boom_angle_rad": np.radians(angles["imu_boom_pitch"]),
            **{k: v for k, v in strokes.items() if k.endswith("_pa")}}
    _write_csv(tmp_path / "log.csv", cols)
    code, out, err = run_cli(["estimate", str(tmp_path / "log.csv"), "--machine", str(path), "-o", str(tmp_path / "e.csv")])
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert ("missing columns 'stick_angle_rad' (or 'meas_stick_angle_rad'), 'bucket_angle_rad' (or "
            "'meas_bucket_angle_rad'), 'house_angle_rad' (or 'meas_house_angle_rad'): machine '20-t class backhoe "
            "(Caterpillar 320 figures)' senses its joints as link angles ([angle_sensors])") in err


# ----------------------------------------------------------------------- a closed-loop dig

#: the figures of a dig's summary compared (`digloop.experiment.DigSummary`)
FIGURES = ("fill_frac", "payload_kg", "peak_digging_force_n", "peak_digging_force_est_n", "estimator_rms_error_n",
           "direction_error_deg", "tracking_rms_m", "tracking_max_m", "payload_est_kg", "dig_time_s")
#: an inclinometer's resolution in the closed loop, rad: 0.01° moves a ram by at most 0.14 mm
#: on the boom (|dL/dq| ≤ 0.81 m/rad), 0.16 mm on the stick and 0.11 mm on the bucket through
#: the rocker (|dL3/dψ| ≤ 0.62 m/rad): about the stroke sensors' 0.1 mm
ANGLE_RESOLUTION_RAD = math.radians(0.01)


class _Link:
    """The plant behind a conversion of its samples (`digloop.experiment.run_dig`'s ``link``)."""

    def __init__(self, plant, convert) -> None:
        self.plant, self.convert, self.dt_s = plant, convert, plant.dt_s

    def read(self) -> Measurement:
        return self.convert(self.plant.read())

    def write(self, command) -> None:
        self.plant.write(command)

    def advance(self, n_steps: int) -> None:
        self.plant.advance(n_steps)


def _strokes_at(res_m: float, shift: float = 0.0):
    """Stroke sensors of resolution ``res_m`` on the plant's true strokes, their grid shifted by
    ``shift`` counts."""
    import dataclasses

    def convert(mm: Measurement) -> Measurement:
        return dataclasses.replace(mm, length_m=tuple(res_m * (round(x / res_m - shift) + shift) for x in mm.length_m))

    return lambda plant: _Link(plant, convert)


def _angles_at(m: K.Machine, res_rad: float | None):
    """``m``'s angle sensors on the plant's true pose (its strokes' joint angles, the house
    level), read at resolution ``res_rad`` (None: exact); the strokes not sent."""
    def convert(mm: Measurement) -> Measurement:
        out = in_angles(m, mm)
        if res_rad is None:
            return out
        a = [res_rad * round(v / res_rad) for v in (*out.link_angle_rad, out.house_angle_rad)]
        return Measurement(**{**{f: getattr(out, f) for f in Measurement.__dataclass_fields__},
                              "link_angle_rad": tuple(a[:3]), "house_angle_rad": a[3]})

    return lambda plant: _Link(plant, convert)


@pytest.fixture(scope="module")
def digs() -> dict:
    """loam, seed 1 (the bus test's), the scenario's stroke sensors without noise or
    quantisation so that the plant's samples carry its true strokes; then sensed as: the truth,
    strokes at 0.1 mm (the shipped resolution) and on a grid shifted half a count, and the
    rocker-mounted angle sensors of `angle_machine` (a house sensor too) exact and at
    `ANGLE_RESOLUTION_RAD`. The pressures are the scenario's, sample for sample."""
    import dataclasses

    from digloop.experiment import run_dig
    from sim.scenario import load_scenario

    sc = load_scenario("loam")
    sc = dataclasses.replace(sc, seed=1, sensors=dataclasses.replace(sc.sensors, length_noise_m=0.0, length_resolution_m=0.0))
    m = angle_machine(house=HOUSE_OFFSET)
    return {
        "truth": run_dig(sc),
        "strokes": run_dig(sc, link=_strokes_at(1e-4)),
        "strokes_shifted": run_dig(sc, link=_strokes_at(1e-4, 0.5)),
        "angles_exact": run_dig(sc, machine=m, link=_angles_at(m, None)),
        "angles": run_dig(sc, machine=m, link=_angles_at(m, ANGLE_RESOLUTION_RAD)),
    }


def test_a_dig_sensed_by_exact_link_angles_is_the_dig_of_its_strokes(digs):
    """The angles of the true pose, converted back to lengths in the tick, dig the dig the true
    strokes dig: every figure within 1e-9 of itself (the lengths differ by the round trip's
    ≈ 1e-14 rad, and no decision flips on it; measured ≤ 1.3e-13)."""
    a, t = digs["angles_exact"], digs["truth"]
    assert (a.finished, a.stopped, a.sensor_faults, a.sim_time_s) == (t.finished, t.stopped, t.sensor_faults, t.sim_time_s)
    assert a.finished and not a.stopped and a.sensor_faults == ()
    for k in FIGURES:
        assert_close(getattr(a, k), getattr(t, k), rtol=1e-9, what=k)


def test_a_dig_sensed_by_quantised_link_angles_differs_from_its_strokes_as_quantisation_does(digs):
    """Angles at 0.01° against strokes at 0.1 mm: the same run (finished, no faults, the same
    dig time), each figure apart by no more than 10× what the strokes' own quantisation moves
    it (the most apart of the truth, 0.1 mm, and 0.1 mm shifted half a count): the angles'
    quantisation is of the strokes' size in length (`ANGLE_RESOLUTION_RAD`), so it explains a
    change of that order. Measured, loam seed 1: the ratio ≤ 1.4 for every figure but the
    tracking error's RMS (4.5: 0.106 mm of 86 mm) and maximum (1.7); fill 0.8932 against
    0.8931, the peak force estimate 129.06 kN against 129.08 kN, the estimate's RMS error
    8.599 kN against 8.605 kN."""
    a, s = digs["angles"], digs["strokes"]
    assert (a.finished, a.stopped, a.sensor_faults) == (s.finished, s.stopped, s.sensor_faults) == (True, False, ())
    runs = [digs["truth"], s, digs["strokes_shifted"]]
    for k in FIGURES:
        spread = max(abs(getattr(x, k) - getattr(y, k)) for x in runs for y in runs)
        assert abs(getattr(a, k) - getattr(s, k)) <= 10 * spread, (k, getattr(a, k), getattr(s, k), spread)
    assert abs(a.fill_frac - s.fill_frac) <= 0.005  # and the bus test's bounds (tests/test_canbus.py)
    assert a.peak_digging_force_est_n == pytest.approx(s.peak_digging_force_est_n, rel=0.005)
    assert a.estimator_rms_error_n == pytest.approx(s.estimator_rms_error_n, rel=0.02)
