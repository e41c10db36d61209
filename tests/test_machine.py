"""Machine files: every validation rule has a broken-file test; shipped machines load."""

from __future__ import annotations

import copy
import math
import tomllib
from importlib import resources
from pathlib import Path

import pytest

import kinematics as K
from conftest import MACHINES


def _data(name: str = "default") -> dict:
    return tomllib.loads(resources.files("kinematics").joinpath("machines", f"{name}.toml").read_text())


def _broken(mutate) -> dict:
    d = copy.deepcopy(_data())
    mutate(d)
    return d


def _lengths(d: dict) -> dict:
    m = K.machine_from_dict(d)
    return dict(zip(("boom", "stick", "bucket"), K.ram_lengths(m, m.q_ref)))


def _set(path: str, value):
    def mutate(d):
        *head, last = path.split(".")
        t = d
        for k in head:
            t = t[k]
        t[last] = value

    return mutate


def _delete(path: str):
    def mutate(d):
        *head, last = path.split(".")
        t = d
        for k in head:
            t = t[k]
        del t[last]

    return mutate


CASES = [
    ("unknown top-level key", _set("colour", "yellow"), r"colour: unknown key"),
    ("unknown pin", _set("pins.boom_jiont", [0.0, 0.0]), r"pins\.boom_jiont: unknown key"),
    ("unknown cylinder key", _set("cylinders.boom.diameter", 0.1), r"cylinders\.boom\.diameter: unknown key"),
    ("unknown body key", _set("bodies.boom.inertia", 1.0), r"bodies\.boom\.inertia: unknown key"),
    ("missing pin", _delete("pins.link_pin"), r"pins\.link_pin: missing"),
    ("missing section", _delete("hydraulics"), r"hydraulics: missing"),
    ("schema 2", _set("schema", 2), r"schema: only schema 1"),
    ("pin not a pair", _set("pins.tool_point", [1.0]), r"pins\.tool_point: expected \[x, y\]"),
    ("pin not a number", _set("pins.tool_point", [1.0, "a"]), r"pins\.tool_point\[1\]: expected a number"),
    ("pin not finite", _set("pins.tool_point", [math.nan, 0.0]), r"pins\.tool_point\[0\]: must be finite"),
    ("pin is a bool", _set("pins.tool_point", [True, 0.0]), r"pins\.tool_point\[0\]: expected a number"),
    ("count zero", _set("cylinders.boom.count", 0), r"cylinders\.boom\.count: must be an integer ≥ 1"),
    ("count float", _set("cylinders.boom.count", 1.5), r"cylinders\.boom\.count: must be an integer ≥ 1"),
    ("rod ≥ bore", _set("cylinders.stick.rod", 0.5), r"cylinders\.stick\.rod: must satisfy 0 < rod < bore"),
    ("rod ≤ 0", _set("cylinders.stick.rod", 0.0), r"cylinders\.stick\.rod: must satisfy"),
    ("bore ≤ 0", _set("cylinders.stick.bore", -0.1), r"cylinders\.stick\.bore: must be > 0"),
    ("length_max ≤ length_min", _set("cylinders.bucket.length_max", 0.5), r"cylinders\.bucket\.length_max: must be > length_min"),
    ("length_min ≤ 0", _set("cylinders.bucket.length_min", 0.0), r"cylinders\.bucket\.length_min: must be > 0"),
    ("negative mass", _set("bodies.stick.mass", -1.0), r"bodies\.stick\.mass: must be ≥ 0"),
    ("negative cylinder mass", _set("bodies.boom_cylinder", {"mass": -1.0}), r"bodies\.boom_cylinder\.mass: must be ≥ 0"),
    ("cylinder body with cog", _set("bodies.boom_cylinder", {"mass": 1.0, "cog": [0, 0]}), r"bodies\.boom_cylinder\.cog: unknown key"),
    ("missing body", _delete("bodies.bucket"), r"bodies\.bucket: missing"),
    ("working pressure ≤ 0", _set("hydraulics.working_pressure", 0.0), r"hydraulics\.working_pressure: must be > 0"),
    ("holding pressure ≤ 0", _set("hydraulics.holding_pressure", -5.0), r"hydraulics\.holding_pressure: must be > 0"),
    ("bucket width ≤ 0", _set("bucket.width", 0.0), r"bucket\.width: must be > 0"),
    ("bucket capacity ≤ 0", _set("bucket.capacity", -1.0), r"bucket\.capacity: must be > 0"),
    ("name not text", _set("name", 3), r"name: expected a string"),
    ("sensors not a table", _set("sensors", 3), r"sensors: expected a table"),
    ("sensors unknown key", _set("sensors", {"full_scale_pa": 40e6}), r"sensors\.full_scale_pa: unknown key"),
    ("sensors full scale ≤ 0", _set("sensors", {"full_scale": 0.0}), r"sensors\.full_scale: must be > 0"),
    ("sensors full scale count", _set("sensors", {"full_scale": [40e6, 40e6]}), r"sensors\.full_scale: expected one number or 3"),
    ("sensors full scale entry", _set("sensors", {"full_scale": [40e6, "x", 40e6]}), r"sensors\.full_scale\[1\]: expected a number"),
    ("sensors volts out of order", _set("sensors", {"v_zero": 0.1}), r"sensors\.v_wire_break: must be < v_zero"),
    ("sensors volts not finite", _set("sensors", {"v_short": math.inf}), r"sensors\.v_short: must be finite"),
]


@pytest.mark.parametrize("label,mutate,message", CASES, ids=[c[0] for c in CASES])
def test_broken_file_names_the_field(label, mutate, message):
    with pytest.raises(K.MachineError, match=message):
        K.machine_from_dict(_broken(mutate), "broken.toml")


def test_coincident_joints():
    d = _broken(lambda d: d["pins"].__setitem__("bucket_joint", list(d["pins"]["stick_joint"])))
    with pytest.raises(K.MachineError, match=r"pins\.bucket_joint: coincides with pins\.stick_joint"):
        K.machine_from_dict(d)


def test_collinear_triangle_is_a_dead_point():
    def mutate(d):
        o, a = d["pins"]["stick_joint"], d["pins"]["stick_cyl_base"]
        # put the stick cylinder's rod pin on the line through the stick joint and its base
        d["pins"]["stick_cyl_rod"] = [o[0] + 0.3 * (o[0] - a[0]), o[1] + 0.3 * (o[1] - a[1])]

    with pytest.raises(K.MachineError, match=r"pins\.stick_cyl_rod: collinear with pins\.stick_joint and pins\.stick_cyl_base"):
        K.machine_from_dict(_broken(mutate))


def test_reference_length_outside_stroke():
    ref = _lengths(_data())["boom"]
    d = _broken(_set("cylinders.boom.length_min", ref + 0.1))
    d["cylinders"]["boom"]["length_max"] = ref + 0.5
    with pytest.raises(K.MachineError, match=r"cylinders\.boom: pin-to-pin length in the reference pose"):
        K.machine_from_dict(d)


def test_stroke_that_cannot_be_assembled():
    ref = _lengths(_data())["bucket"]
    d = _broken(_set("cylinders.bucket.length_max", ref + 10.0))
    with pytest.raises(K.MachineError, match=r"cylinders\.bucket: the linkage cannot be assembled at length"):
        K.machine_from_dict(d)


def test_unreadable_and_invalid_files(tmp_path):
    with pytest.raises(K.MachineError, match="cannot read"):
        K.load_machine(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("schema = 1\nname = \n")
    with pytest.raises(K.MachineError, match=r"bad\.toml: not valid TOML"):
        K.load_machine(bad)


def test_error_is_a_value_error():
    assert issubclass(K.MachineError, ValueError)


@pytest.mark.parametrize("name", MACHINES)
def test_shipped_machines_load_and_are_frozen(name):
    m = K.shipped_machine(name)
    with pytest.raises(AttributeError):
        m.name = "x"  # type: ignore[misc]
    assert all(lo < r < hi for lo, r, hi in zip(m.q_min, m.q_ref, m.q_max))
    assert K.default_machine() is K.default_machine()


def test_unknown_shipped_machine():
    with pytest.raises(K.MachineError, match="no shipped machine 'nope'"):
        K.shipped_machine("nope")


def test_a_mistyped_machine_name_lists_the_shipped_ones(tmp_path, monkeypatch):
    """Regression: ``find_machine("minii")`` said "minii: cannot read: No such file or directory"."""
    monkeypatch.chdir(tmp_path)
    with pytest.raises(K.MachineError, match=r"^minii: no shipped machine of that name \(shipped: default, mini\), and no "
                                             r"such machine file$"):
        K.find_machine("minii")
    with pytest.raises(K.MachineError, match="minii.toml: cannot read"):  # a file name stays a file's error
        K.find_machine("minii.toml")
    (tmp_path / "minii").write_text((Path(K.__file__).parent / "machines" / "mini.toml").read_text())
    assert K.find_machine("minii").name == K.shipped_machine("mini").name  # a plain word that is a file: the file


def test_stick_stroke_through_the_boom_line_is_rejected():
    path = Path(__file__).parent / "data" / "stick_through_boom_line.toml"
    with pytest.raises(K.MachineError, match=r"cylinders\.stick: the stroke takes the stick line through the boom line"):
        K.load_machine(path)


def test_sensors_table_gives_the_transducer_calibrations():
    """Without a ``[sensors]`` table every transducer is the 400 bar, 0.5–4.5 V default; with one
    its values apply to the cap and the rod side, a full scale per cylinder if given as three."""
    m = K.machine_from_dict(_data())
    assert m.cap_cal == m.rod_cal == (K.PressureCalibration(40e6),) * 3
    d = _data()
    d["sensors"] = {"full_scale": [40e6, 35e6, 25e6], "v_zero": 1.0, "v_full": 4.0, "v_wire_break": 0.5, "v_short": 4.5}
    m = K.machine_from_dict(d)
    want = tuple(K.PressureCalibration(fs, 1.0, 4.0, 0.5, 4.5) for fs in (40e6, 35e6, 25e6))
    assert m.cap_cal == want and m.rod_cal == want
    d["sensors"] = {"full_scale": 25e6}
    assert K.machine_from_dict(d).rod_cal == (K.PressureCalibration(25e6),) * 3
