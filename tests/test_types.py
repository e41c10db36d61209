"""Tests of the message contract (controller/types.py)."""

import dataclasses
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from controller.types import (
    CYLINDER_NAMES,
    Command,
    Machine,
    Measurement,
    PressureCalibration,
)

CAL = PressureCalibration(40e6)


def _measurement(cap_v=(0.5, 2.5, 4.5), rod_v=(1.0, math.nan, 0.5)):
    """A measurement and the calibrations its volts are read with (the stick's 35 MPa)."""
    cals = (CAL, PressureCalibration(35e6), CAL)
    return Measurement(
        tick=7,
        stamp_s=0.007,
        cap_v=cap_v,
        rod_v=rod_v,
        length_m=(2.0, 1.8, 1.5),
        cap_valid=(True, True, True),
        rod_valid=(True, False, True),
        length_valid=(True, True, True),
    ), cals


def test_cylinder_order():
    assert CYLINDER_NAMES == ("boom", "stick", "bucket")


def test_calibration_reference_points():
    # Hemami et al.: 0.5 V = 0 bar, 4.5 V = full scale
    assert CAL.to_pa(0.5) == 0.0
    assert CAL.to_pa(4.5) == pytest.approx(40e6, rel=1e-15)
    assert CAL.to_v(20e6) == pytest.approx(2.5, rel=1e-15)
    assert math.isnan(CAL.to_pa(math.nan))
    assert math.isnan(CAL.to_v(math.nan))


@given(st.floats(min_value=-1e8, max_value=1e8), st.floats(min_value=1e5, max_value=1e9))
def test_calibration_round_trip_pa(p_pa, full_scale_pa):
    cal = PressureCalibration(full_scale_pa)
    assert cal.to_pa(cal.to_v(p_pa)) == pytest.approx(p_pa, rel=1e-12, abs=1e-9 * full_scale_pa)


@given(st.floats(min_value=0.0, max_value=5.0))
def test_calibration_round_trip_v(v):
    assert CAL.to_v(CAL.to_pa(v)) == pytest.approx(v, rel=1e-12, abs=1e-12)


def test_calibration_range_check():
    assert CAL.in_range(0.2) and CAL.in_range(4.8) and CAL.in_range(2.5)
    assert not CAL.in_range(0.19)
    assert not CAL.in_range(4.81)
    assert not CAL.in_range(math.nan)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"full_scale_pa": 0.0}, "full_scale_pa"),
        ({"full_scale_pa": math.inf}, "full_scale_pa"),
        ({"full_scale_pa": True}, "full_scale_pa"),
        ({"full_scale_pa": 40e6, "v_full": 0.4}, "v_full"),
        ({"full_scale_pa": 40e6, "v_wire_break": 0.6}, "v_wire_break"),
        ({"full_scale_pa": 40e6, "v_short": 4.4}, "v_short"),
        ({"full_scale_pa": 40e6, "v_zero": math.nan}, "v_zero"),
    ],
)
def test_calibration_validation_names_field(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        PressureCalibration(**kwargs)


def test_measurement_pa_helpers():
    m, cals = _measurement()
    cap = m.cap_pa(cals)  # each cylinder through its own calibration (stick: 35 MPa)
    assert cap == pytest.approx((0.0, 17.5e6, 40e6), rel=1e-15)
    rod = m.rod_pa(cals)
    assert rod[0] == pytest.approx(5e6, rel=1e-15)
    assert math.isnan(rod[1])  # NaN stays NaN, uses the stick's 35 MPa calibration
    assert rod[2] == 0.0
    m, cals = _measurement(rod_v=(1.0, 4.5, 0.5))
    assert m.rod_pa(cals)[1] == pytest.approx(35e6, rel=1e-15)


def test_measurement_is_frozen():
    m, _ = _measurement()
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.tick = 8


def test_command_clipped():
    c = Command.clipped(3, (2.0, -0.25, -7.0))
    assert c == Command(3, (1.0, -0.25, -1.0))
    assert all(type(u) is float for u in c.valve)


def test_command_nan_and_inf():
    c = Command.clipped(4, [math.nan, math.inf, -math.inf])
    assert c.valve == (0.0, 1.0, -1.0)


def test_command_clipped_rejects_wrong_length():
    with pytest.raises(ValueError, match="^valve:"):
        Command.clipped(0, (0.1, 0.2))


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=3, max_size=3))
def test_command_clipped_always_in_range(values):
    c = Command.clipped(0, values)
    assert all(-1.0 <= u <= 1.0 for u in c.valve)
    for u, raw in zip(c.valve, values):
        if -1.0 <= raw <= 1.0:
            assert u == raw


def test_command_stop():
    c = Command.stop(12)
    assert c.tick == 12
    assert c.valve == (0.0, 0.0, 0.0)


def test_machine_protocol():
    class Fake:
        def __init__(self):
            self.written = []

        def read(self):
            return _measurement()[0]

        def write(self, command):
            self.written.append(command)

    class NotAMachine:
        def read(self):
            return _measurement()[0]

    fake = Fake()
    assert isinstance(fake, Machine)
    assert not isinstance(NotAMachine(), Machine)
    fake.write(Command.stop(0))
    assert fake.written == [Command.stop(0)]


def test_checked_makes_plain_floats_and_bools_and_never_raises():
    import numpy as np

    m, _ = _measurement()
    assert Measurement.checked(m) == m  # a clean measurement passes unchanged
    raw = Measurement(np.int64(3), np.float64(0.5), [np.float64(1.0), "x", None], (1.0,), (2.0, True, math.inf),
                      (np.bool_(True), 1, "yes"), [True, True, True, True], None)  # type: ignore[arg-type]
    c = Measurement.checked(raw)
    assert c.tick == 3 and type(c.stamp_s) is float and c.stamp_s == 0.5
    assert c.cap_v[0] == 1.0 and type(c.cap_v[0]) is float and math.isnan(c.cap_v[1]) and math.isnan(c.cap_v[2])
    assert c.rod_v[0] == 1.0 and math.isnan(c.rod_v[1]) and math.isnan(c.rod_v[2])
    assert c.length_m[0] == 2.0 and math.isnan(c.length_m[1]) and c.length_m[2] == math.inf  # ±inf is data: sensing rejects it
    assert c.cap_valid == (True, False, False) and c.rod_valid == (True, True, True) and c.length_valid == (False, False, False)
    nothing = Measurement.checked(object())
    assert math.isnan(nothing.stamp_s) and not any(nothing.cap_valid + nothing.rod_valid + nothing.length_valid)


@given(st.lists(st.one_of(st.floats(), st.none(), st.text(max_size=2), st.integers(), st.booleans()), min_size=7, max_size=7))
def test_checked_values_are_floats(vals):
    c = Measurement.checked(Measurement(0, vals[0], tuple(vals[1:4]), tuple(vals[4:7]), tuple(vals[4:7]), (True,) * 3, (True,) * 3, (True,) * 3))  # type: ignore[arg-type]
    assert all(type(v) is float for v in (c.stamp_s, *c.cap_v, *c.rod_v, *c.length_m))


def test_checked_cleans_the_imu_fields_like_the_others():
    """The link-IMU fields (optional: NaN / False when not given) go through the same boundary
    check: plain floats or NaN, flags True only for True, exactly three entries."""
    import numpy as np

    m, _ = _measurement()
    assert m.imu_valid == (False, False, False) and all(math.isnan(v) for v in m.gyro_rad_s + m.imu_stamp_s)
    raw = dataclasses.replace(m, gyro_rad_s=[np.float64(0.1), "x"], accel_x_m_s2=(1.0, None, True), accel_y_m_s2=np.array([9.8, 9.7, 9.6]),
                  imu_stamp_s=(0.0, 0.0, 0.0, 1.0), imu_valid=(np.bool_(True), 1, True))  # type: ignore[arg-type]
    c = Measurement.checked(raw)
    assert c.gyro_rad_s[0] == 0.1 and type(c.gyro_rad_s[0]) is float and math.isnan(c.gyro_rad_s[1]) and math.isnan(c.gyro_rad_s[2])
    assert c.accel_x_m_s2[0] == 1.0 and math.isnan(c.accel_x_m_s2[1]) and math.isnan(c.accel_x_m_s2[2])
    assert c.accel_y_m_s2 == (9.8, 9.7, 9.6) and all(type(v) is float for v in c.accel_y_m_s2)
    assert c.imu_stamp_s == (0.0, 0.0, 0.0) and c.imu_valid == (True, False, True)
    nothing = Measurement.checked(object())
    assert nothing.imu_valid == (False, False, False)


def _reason_kinds_in_source() -> dict[str, set[str]]:
    """The kinds every ``Reason(where, kind, …)`` call in controller/ passes, by module: string
    literals, and module-level names bound to strings (the envelope logic's ``ABOVE`` …); a kind
    computed at the call (safety's fence loop) is taken from the string constants of the tuple
    it iterates, which end in ``_floor`` / ``_wall`` here."""
    import ast
    from pathlib import Path

    out: dict[str, set[str]] = {}
    for path in sorted((Path(__file__).resolve().parents[1] / "controller").glob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        consts: dict[str, str] = {}
        for node in tree.body:  # NAME = "…" and A, B = "…", "…" at module level
            if isinstance(node, ast.Assign):
                for tgt in node.targets:
                    names = tgt.elts if isinstance(tgt, ast.Tuple) else [tgt]
                    vals = node.value.elts if isinstance(node.value, ast.Tuple) else [node.value]
                    for n, v in zip(names, vals):
                        if isinstance(n, ast.Name) and isinstance(v, ast.Constant) and isinstance(v.value, str):
                            consts[n.id] = v.value
        kinds = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "Reason" and len(node.args) >= 2:
                k = node.args[1]
                if isinstance(k, ast.Constant):
                    kinds.add(k.value)
                elif isinstance(k, ast.Name) and k.id in consts:
                    kinds.add(consts[k.id])
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and node.value.startswith("e_fence_"):
                kinds.add(node.value)
        if kinds:
            out[path.name] = kinds
    return out


def test_every_reason_kind_is_one_word_in_the_table():
    """Each kind a block emits is listed in `REASON_KINDS` (one table, with its meaning), and
    every listed kind, and every fault kind, is one word a decision can compare."""
    import re

    from controller.types import FAULT_KINDS, REASON_KINDS

    word = re.compile(r"[a-z]+(_[a-z]+)*")
    assert all(word.fullmatch(k) for k in (*REASON_KINDS, *FAULT_KINDS)), [k for k in (*REASON_KINDS, *FAULT_KINDS) if not word.fullmatch(k)]
    found = _reason_kinds_in_source()
    assert {"sensing.py", "safety.py", "estimator.py", "residuals.py", "envelope_logic.py"} <= set(found), found
    emitted = set().union(*found.values())
    assert emitted - set(REASON_KINDS) == set(), {m: k - set(REASON_KINDS) for m, k in found.items()}
    assert set(REASON_KINDS) - emitted == set(), "listed but never emitted"


def test_the_tick_and_the_supervisor_speak_the_fault_kinds_of_the_table():
    from controller import loop
    from controller.safety import SafetyConfig
    from controller.types import FAULT_KINDS

    raised = {loop.PRESSURE_SENSOR, loop.LENGTH_SENSOR, loop.ESTIMATOR_DIVERGED, loop.IMU_SENSOR}
    assert raised | set(SafetyConfig.__dataclass_fields__["stop_faults"].default) == set(FAULT_KINDS)
    assert loop.IMU_SENSOR not in SafetyConfig.__dataclass_fields__["stop_faults"].default


def test_positional_records_name_their_fields_in_order():
    """Where the tick builds a NamedTuple positionally (`controller.types.record`, one field per
    line with its name as a comment), the comments are the record's fields in their order: a
    field added, dropped or moved in the class fails here, not silently in a replay."""
    import importlib
    import re
    from pathlib import Path

    block = re.compile(r"record\((\w+), \(\n((?:[^\n]*\n)*?)\s*\)\)")
    slot = re.compile(r".*,\s*#\s*(\w+)\s*$")
    checked = 0
    for path in sorted((Path(__file__).resolve().parents[1] / "controller").glob("*.py")):
        mod = importlib.import_module(f"controller.{path.stem}")
        for name, body in block.findall(path.read_text(encoding="utf-8")):
            names = [m.group(1) for m in map(slot.match, body.splitlines()) if m]
            if not names:
                continue  # a short record on one line
            assert tuple(names) == getattr(mod, name)._fields, (path.name, name, names)
            checked += 1
    assert checked >= 3  # the tick's state and record, the path block's state


def test_the_stop_flag_fails_safe():
    """`Measurement.checked` keeps the machine's stop flag off only for False (or a numpy
    false): anything else an adapter might put there stops the machine."""
    import math

    import numpy as np

    from controller.types import Measurement

    nan3, no = (math.nan,) * 3, (False,) * 3
    for flag, stop in ((False, False), (np.False_, False), (True, True), (np.True_, True), (None, True), (0, True),
                       ("no", True), (np.array([False]), True)):
        got = Measurement.checked(Measurement(1, 0.0, nan3, nan3, nan3, no, no, no, operator_stop=flag)).operator_stop
        assert got is stop, (flag, got)
    assert Measurement(1, 0.0, nan3, nan3, nan3, no, no, no).operator_stop is False
