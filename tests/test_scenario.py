"""Tests of scenario loading and validation (sim/scenario.py, sim/scenario_records.py)."""

import dataclasses
import math
from pathlib import Path

import pytest

from sim.scenario import ScenarioError, load_scenario, parse_scenario, shipped_scenarios
from sim.scenario_records import SOIL_CLASS_NAMES, Probe, Scenario, SoilOverrides, SoilVariability, TerrainSpec
from sim.sensors import FAULT_KINDS, Fault, SensorSettings

SHIPPED = ("boulder", "clay_lens", "faults", "free_motion", "loam", "loam_mismatch", "low_ground", "probe", "rocky",
           "stiff_clay", "stiff_clay_mismatch")

BASE = """\
schema = 1
name = "base"
description = "test scenario"
machine = "default"
seed = 7
duration_s = 10.0
step_s = 0.001
control_period_s = 0.01
#TOP

[soil]
class = "loam"
enabled = true
#SOIL

[terrain]
points = [[-2.0, 0.0], [4.0, 0.0], [12.0, -0.5]]
cell_m = 0.025
#TERRAIN

[sensors]
noise_frac = 0.01
#SENSORS

[[faults]]
kind = "dropout"
signal = "cap"
cylinder = "boom"
start_s = 2.0
duration_s = 0.5
#FAULT

[[probes]]
kind = "constant"
wrench = [-20000.0, 5000.0, 0.0]
start_s = 1.0
duration_s = 5.0
#PROBE
"""


ZONE = """
[[soil.zones]]
x_m = [4.8, 5.6]
depth_m = [0.1, 1.2]
class = "stiff_clay"
"""
ROCK = """
[[soil.rocks]]
x_m = 5.4
depth_m = 0.3
radius_m = 0.2
break_force_n = 4.0e5
"""

FAULT_BLOCK = BASE[BASE.index("[[faults]]"):BASE.index("[[probes]]")]
PROBE_BLOCK = BASE[BASE.index("[[probes]]"):]


def _write(tmp_path, text, name="scenario.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _variant(*edits):
    text = BASE
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


# ------------------------------------------------------------------------------ valid files


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_scenario_loads(name):
    s = load_scenario(name)
    assert isinstance(s, Scenario)
    assert s.name == name
    assert s.machine == "default"
    assert s.duration_s > 0 and s.control_every_steps >= 1
    assert s.source is not None and s.source.name == f"{name}.toml"


def test_shipped_list():
    assert shipped_scenarios() == SHIPPED


def test_shipped_contents():
    rocky = load_scenario("rocky")
    assert rocky.soil.class_name in ("loam", "gravel") and rocky.soil.variability.rocks_per_m > 0
    probe = load_scenario("probe")
    assert probe.soil.enabled is False
    assert [p.kind for p in probe.probes] == ["constant", "step"]
    assert probe.probes[0].end_s <= probe.probes[1].start_s
    assert all(p.end_s <= 7.0 for p in probe.probes)  # off before the carry (the plan lifts at ≈ 7.4 s)
    faults = load_scenario("faults")
    assert faults.soil.class_name == "loam"
    windows = [(f.start_s, f.end_s) for f in faults.faults]
    assert windows == sorted(windows) and all(a[1] <= b[0] for a, b in zip(windows, windows[1:]))  # staggered
    # the faults ridden through first (the watchdog's stop, the IMU's), the latching one last
    assert [(f.kind, f.signal) for f in faults.faults] == [("stale", "all"), ("dropout", "gyro"), ("stuck", "gyro"),
                                                            ("wire_break", "cap")]
    assert set(f.kind for f in faults.faults) <= set(FAULT_KINDS)
    assert load_scenario("stiff_clay").soil.class_name == "stiff_clay"


def test_new_scenarios_are_what_they_say():
    lens = load_scenario("clay_lens")
    assert lens.soil.class_name == "loam" and lens.soil.rocks == ()
    (zone,) = lens.soil.zones
    assert zone.class_name == "stiff_clay" and zone.depth_m[0] < 0.3 < zone.depth_m[1]
    boulder = load_scenario("boulder")
    (rock,) = boulder.soil.rocks
    assert rock.break_force_n > 500e3 and rock.radius_m >= 0.2 and boulder.soil.zones == ()
    low = load_scenario("low_ground")
    assert low.terrain.height_at(6.0) < -0.1 and low.terrain.height_at(0.0) == 0.0
    assert load_scenario("rocky").soil.variability.rocks_per_m >= 2.0


def test_zones_and_rocks_parse_in_order(tmp_path):
    text = _variant(("#SOIL", ZONE + "cohesion_pa = 80e3\nfriction_deg = 10\n" + ROCK + """
[[soil.zones]]
x_m = [5.0, 7]
depth_m = [0, 0.5]
adhesion_pa = 5e3
"""))
    soil = load_scenario(_write(tmp_path, text)).soil
    first, second = soil.zones
    assert (first.x_m, first.depth_m, first.class_name) == ((4.8, 5.6), (0.1, 1.2), "stiff_clay")
    assert first.overrides.items() == (("cohesion_pa", 80e3), ("friction_deg", 10.0))
    assert (second.x_m, second.depth_m, second.class_name) == ((5.0, 7.0), (0.0, 0.5), None)
    assert second.overrides.items() == (("adhesion_pa", 5e3),)
    (rock,) = soil.rocks
    assert (rock.x_m, rock.depth_m, rock.radius_m, rock.break_force_n) == (5.4, 0.3, 0.2, 4.0e5)
    assert all(type(v) is float for v in second.x_m + second.depth_m)
    # absent: none
    assert load_scenario(_write(tmp_path, BASE, "plain.toml")).soil.zones == ()


def test_base_parses_to_expected_values(tmp_path):
    s = load_scenario(_write(tmp_path, BASE))
    assert s.name == "base" and s.seed == 7 and s.description == "test scenario"
    assert s.duration_s == 10.0 and s.step_s == 0.001 and s.control_period_s == 0.01
    assert s.control_every_steps == 10 and s.sample_every_steps == 1
    assert s.soil.class_name == "loam" and s.soil.enabled
    assert s.soil.overrides == SoilOverrides()
    assert s.soil.variability == SoilVariability()
    assert s.terrain.points == ((-2.0, 0.0), (4.0, 0.0), (12.0, -0.5))
    assert s.sensors == SensorSettings(noise_frac=0.01)
    assert s.faults == (Fault(kind="dropout", signal="cap", cylinder=0, start_s=2.0,
                              duration_s=0.5),)
    assert s.probes == (Probe("constant", (-20000.0, 5000.0, 0.0), 1.0, 5.0),)
    assert s.source == tmp_path / "scenario.toml"


def test_defaults_and_optional_sections(tmp_path):
    text = """\
schema = 1
name = "minimal"
seed = 0
duration_s = 3

[soil]
class = "gravel"

[terrain]
flat = -0.25
"""
    s = load_scenario(_write(tmp_path, text))
    assert s.machine == "default" and s.description == ""
    assert s.duration_s == 3.0 and isinstance(s.duration_s, float)
    assert s.step_s == 0.002 and s.control_period_s == 0.01
    assert s.sensors == SensorSettings()
    assert s.sample_every_steps == 1 and s.samples_per_step == 2
    assert s.faults == () and s.probes == ()
    assert s.soil.enabled is True
    assert s.terrain == TerrainSpec.flat(-0.25)
    assert s.terrain.height_at(5.0) == -0.25


def test_soil_overrides_and_variability(tmp_path):
    s = load_scenario(_write(tmp_path, _variant(
        ("#SOIL", "cohesion_pa = 35e3\nswell = 1.3\nrocks_per_m = 0.5\nnoise_cov = 0"))))
    assert s.soil.overrides.items() == (("cohesion_pa", 35e3), ("swell", 1.3))
    assert s.soil.variability.items() == (("noise_cov", 0.0), ("rocks_per_m", 0.5))
    assert s.soil.variability.noise_cov == 0.0 and s.soil.variability.calibration is None


def test_infinite_fault_and_probe_durations(tmp_path):
    s = load_scenario(_write(tmp_path, _variant(
        ("start_s = 2.0\nduration_s = 0.5", "start_s = 2.0\nduration_s = inf"),
        ("start_s = 1.0\nduration_s = 5.0", "start_s = 1.0"))))
    assert s.faults[0].duration_s == math.inf
    assert s.probes[0].duration_s == math.inf
    assert s.probe_wrench_at(9.9) == (-20000.0, 5000.0, 0.0)


def test_machine_path_resolved_relative_to_scenario(tmp_path):
    machine = tmp_path / "machines" / "big.toml"
    machine.parent.mkdir()
    machine.write_text("schema = 1\n")
    sub = tmp_path / "scenarios"
    sub.mkdir()
    path = _write(sub, _variant(('machine = "default"', 'machine = "../machines/big.toml"')))
    s = load_scenario(str(path))
    assert s.machine == machine.resolve()
    assert isinstance(s.machine, Path) and s.machine.is_absolute()
    assert load_scenario(_write(tmp_path, _variant(('machine = "default"',
                                                    'machine = "mini"')))).machine == "mini"


def test_parse_scenario_from_text():
    s = parse_scenario(BASE)
    assert s.name == "base" and s.source is None


def test_scenario_is_frozen():
    s = parse_scenario(BASE)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.seed = 3


def test_probe_wrench_at():
    constant = Probe("constant", (-10.0, 4.0, 2.0), start_s=1.0, duration_s=2.0)
    assert constant.wrench_at(0.999) == (0.0, 0.0, 0.0)
    assert constant.wrench_at(1.0) == (-10.0, 4.0, 2.0)
    assert constant.wrench_at(2.999) == (-10.0, 4.0, 2.0)
    assert constant.wrench_at(3.0) == (0.0, 0.0, 0.0)
    ramp = Probe("ramp", (-10.0, 4.0, 2.0), start_s=1.0, duration_s=5.0, ramp_s=2.0)
    assert ramp.wrench_at(0.5) == (0.0, 0.0, 0.0)
    assert ramp.wrench_at(1.5) == pytest.approx((-2.5, 1.0, 0.5))
    assert ramp.wrench_at(2.0) == pytest.approx((-5.0, 2.0, 1.0))
    assert ramp.wrench_at(4.0) == (-10.0, 4.0, 2.0)
    assert ramp.wrench_at(6.0) == (0.0, 0.0, 0.0)
    step = Probe("step", (100.0, 0.0, 0.0), start_s=2.0)
    assert step.wrench_at(1.99) == (0.0, 0.0, 0.0)
    assert step.wrench_at(2.0) == (100.0, 0.0, 0.0)
    assert step.wrench_at(1e6) == (100.0, 0.0, 0.0)


def test_probe_wrenches_sum(tmp_path):
    extra = '\n[[probes]]\nkind = "step"\nwrench = [1000.0, 0.0, 10.0]\nstart_s = 3.0\n'
    s = load_scenario(_write(tmp_path, _variant(("#PROBE", extra))))
    assert s.probe_wrench_at(0.5) == (0.0, 0.0, 0.0)
    assert s.probe_wrench_at(2.0) == (-20000.0, 5000.0, 0.0)
    assert s.probe_wrench_at(4.0) == (-19000.0, 5000.0, 10.0)
    assert s.probe_wrench_at(7.0) == (1000.0, 0.0, 10.0)


def test_terrain_height_at():
    t = TerrainSpec(((-2.0, 0.0), (4.0, 0.0), (12.0, -0.5)))
    assert t.height_at(-10.0) == 0.0
    assert t.height_at(1.0) == 0.0
    assert t.height_at(8.0) == pytest.approx(-0.25)
    assert t.height_at(20.0) == -0.5


def test_soil_class_names():
    assert SOIL_CLASS_NAMES == ("loose_sand", "dense_sand", "sandy_loam", "loam",
                                "medium_clay", "stiff_clay", "gravel")


# ------------------------------------------------------------------------------ broken files

BROKEN = [
    # top level
    ("unknown top key", [("#TOP", "durration_s = 3.0")], "durration_s"),
    ("missing schema", [("schema = 1\n", "")], "schema"),
    ("schema version", [("schema = 1", "schema = 2")], "schema"),
    ("schema float", [("schema = 1", "schema = 1.0")], "schema"),
    ("empty name", [('name = "base"', 'name = ""')], "name"),
    ("name not string", [('name = "base"', "name = 3")], "name"),
    ("missing seed", [("seed = 7\n", "")], "seed"),
    ("seed float", [("seed = 7", "seed = 7.5")], "seed"),
    ("seed negative", [("seed = 7", "seed = -1")], "seed"),
    ("seed bool", [("seed = 7", "seed = true")], "seed"),
    ("duration bool", [("duration_s = 10.0", "duration_s = true")], "duration_s"),
    ("duration string", [("duration_s = 10.0", 'duration_s = "10"')], "duration_s"),
    ("duration nan", [("duration_s = 10.0", "duration_s = nan")], "duration_s"),
    ("duration inf", [("duration_s = 10.0", "duration_s = inf")], "duration_s"),
    ("duration negative", [("duration_s = 10.0", "duration_s = -1.0")], "duration_s"),
    ("missing duration", [("duration_s = 10.0\n", "")], "duration_s"),
    ("step zero", [("step_s = 0.001", "step_s = 0.0")], "step_s"),
    ("step above duration", [("step_s = 0.001", "step_s = 20.0"),
                             ("control_period_s = 0.01", "control_period_s = 20.0")], "step_s"),
    ("control period not multiple", [("control_period_s = 0.01", "control_period_s = 0.0015")],
     "control_period_s"),
    ("control period below step", [("control_period_s = 0.01", "control_period_s = 0.0004")],
     "control_period_s"),
    ("machine missing file", [('machine = "default"', 'machine = "nope/none.toml"')], "machine"),
    ("machine not string", [('machine = "default"', "machine = 5")], "machine"),
    ("faults not tables", [("#TOP", "faults = 3"), (FAULT_BLOCK, "")], "faults"),
    ("probes not tables", [("#TOP", 'probes = ["constant"]'), (PROBE_BLOCK, "")], "probes"),
    # soil
    ("missing soil", [('[soil]\nclass = "loam"\nenabled = true\n#SOIL\n', "")], "soil"),
    ("soil not table", [("#TOP", "soil = 1"), ('[soil]\nclass = "loam"\nenabled = true\n'
                                                '#SOIL\n', "")], "soil"),
    ("unknown soil key", [("#SOIL", "cohesion_kpa = 20")], "soil.cohesion_kpa"),
    ("missing soil class", [('class = "loam"\n', "")], "soil.class"),
    ("unknown soil class", [('class = "loam"', 'class = "peat"')], "soil.class"),
    ("soil enabled not bool", [("enabled = true", "enabled = 1")], "soil.enabled"),
    ("negative cohesion", [("#SOIL", "cohesion_pa = -5.0")], "soil.cohesion_pa"),
    ("friction too large", [("#SOIL", "friction_deg = 95.0")], "soil.friction_deg"),
    ("density zero", [("#SOIL", "density_kg_m3 = 0")], "soil.density_kg_m3"),
    ("swell below one", [("#SOIL", "swell = 0.9")], "soil.swell"),
    ("override bool", [("#SOIL", "adhesion_pa = false")], "soil.adhesion_pa"),
    ("negative rocks", [("#SOIL", "rocks_per_m = -1.0")], "soil.rocks_per_m"),
    ("zero calibration", [("#SOIL", "calibration = 0.0")], "soil.calibration"),
    ("zero correlation length", [("#SOIL", "spatial_correlation_m = 0.0")],
     "soil.spatial_correlation_m"),
    ("tan friction cov too large", [("#SOIL", "tan_friction_cov = 0.4")],
     "soil.tan_friction_cov"),
    # terrain
    ("missing terrain", [("[terrain]\npoints = [[-2.0, 0.0], [4.0, 0.0], [12.0, -0.5]]\n"
                          "cell_m = 0.025\n#TERRAIN\n", "")], "terrain"),
    ("unknown terrain key", [("#TERRAIN", "slope = 0.1")], "terrain.slope"),
    ("points and flat", [("#TERRAIN", "flat = 0.0")], "terrain.points"),
    ("neither points nor flat", [("points = [[-2.0, 0.0], [4.0, 0.0], [12.0, -0.5]]\n", "")],
     "terrain.points"),
    ("one point", [("[[-2.0, 0.0], [4.0, 0.0], [12.0, -0.5]]", "[[-2.0, 0.0]]")],
     "terrain.points"),
    ("x not increasing", [("[[-2.0, 0.0], [4.0, 0.0], [12.0, -0.5]]",
                           "[[-2.0, 0.0], [-2.0, 0.1], [12.0, -0.5]]")], "terrain.points[1][0]"),
    ("point of three", [("[4.0, 0.0]", "[4.0, 0.0, 1.0]")], "terrain.points[1]"),
    ("point not number", [("[4.0, 0.0]", '[4.0, "0"]')], "terrain.points[1][1]"),
    ("points nan", [("[4.0, 0.0]", "[nan, 0.0]")], "terrain.points[1][0]"),
    ("cell zero", [("cell_m = 0.025", "cell_m = 0.0")], "terrain.cell_m"),
    ("x_range with points", [("#TERRAIN", "x_range = [0.0, 1.0]")], "terrain.x_range"),
    ("flat decreasing range", [("points = [[-2.0, 0.0], [4.0, 0.0], [12.0, -0.5]]",
                                "flat = 0.0\nx_range = [3.0, 1.0]")], "terrain.x_range"),
    # sensors
    ("unknown sensors key", [("#SENSORS", "noise_pct = 1.0")], "sensors.noise_pct"),
    ("negative noise", [("noise_frac = 0.01", "noise_frac = -1")], "sensors.noise_frac"),
    ("full scale length", [("#SENSORS", "full_scale_pa = [40e6, 40e6]")],
     "sensors.full_scale_pa"),
    ("full scale zero", [("#SENSORS", "full_scale_pa = [40e6, 0.0, 40e6]")],
     "sensors.full_scale_pa[1]"),
    ("adc bits float", [("#SENSORS", "adc_bits = 12.0")], "sensors.adc_bits"),
    ("sample period not multiple", [("#SENSORS", "sample_period_s = 0.0015")],
     "sensors.sample_period_s"),
    # faults
    ("unknown fault key", [("#FAULT", "magnitud = 1.0")], "faults[0].magnitud"),
    ("unknown fault kind", [('kind = "dropout"', 'kind = "melt"')], "faults[0].kind"),
    ("unknown fault signal", [('signal = "cap"', 'signal = "flow"')], "faults[0].signal"),
    ("unknown cylinder", [('cylinder = "boom"', 'cylinder = "arm"')], "faults[0].cylinder"),
    ("cylinder index range", [('cylinder = "boom"', "cylinder = 3")], "faults[0].cylinder"),
    ("cylinder bool", [('cylinder = "boom"', "cylinder = true")], "faults[0].cylinder"),
    ("fault start missing", [("start_s = 2.0\n", "")], "faults[0].start_s"),
    ("fault start after end", [("start_s = 2.0", "start_s = 10.0")], "faults[0].start_s"),
    ("fault duration zero", [("start_s = 2.0\nduration_s = 0.5", "start_s = 2.0\nduration_s = 0")],
     "faults[0].duration_s"),
    ("spike without magnitude", [('kind = "dropout"', 'kind = "spike"')], "faults[0].magnitude"),
    ("value on dropout", [("#FAULT", "value = 1.0")], "faults[0].value"),
    ("stale with signal", [('kind = "dropout"', 'kind = "stale"')], "faults[0].signal"),
    ("second fault broken", [("#FAULT", '\n[[faults]]\nkind = "drift"\nstart_s = 1.0\n'
                                        'signal = "rod"\ncylinder = 1\nmagnitude = 0')],
     "faults[1].magnitude"),
    # probes
    ("unknown probe key", [("#PROBE", "wrenchh = [0, 0, 0]")], "probes[0].wrenchh"),
    ("unknown probe kind", [('kind = "constant"', 'kind = "sine"')], "probes[0].kind"),
    ("wrench of two", [("wrench = [-20000.0, 5000.0, 0.0]", "wrench = [-20000.0, 5000.0]")],
     "probes[0].wrench"),
    ("wrench not array", [("wrench = [-20000.0, 5000.0, 0.0]", "wrench = 5.0")],
     "probes[0].wrench"),
    ("wrench bool", [("wrench = [-20000.0, 5000.0, 0.0]", "wrench = [-20000.0, true, 0.0]")],
     "probes[0].wrench[1]"),
    ("missing wrench", [("wrench = [-20000.0, 5000.0, 0.0]\n", "")], "probes[0].wrench"),
    ("ramp without ramp_s", [('kind = "constant"', 'kind = "ramp"')], "probes[0].ramp_s"),
    ("ramp_s on constant", [("#PROBE", "ramp_s = 1.0")], "probes[0].ramp_s"),
    ("ramp longer than window", [('kind = "constant"', 'kind = "ramp"'),
                                 ("#PROBE", "ramp_s = 6.0")], "probes[0].ramp_s"),
    ("probe start after end", [("start_s = 1.0", "start_s = 11.0")], "probes[0].start_s"),
    ("probe negative start", [("start_s = 1.0", "start_s = -1.0")], "probes[0].start_s"),
    ("probe duration nan", [("start_s = 1.0\nduration_s = 5.0", "start_s = 1.0\nduration_s = nan")],
     "probes[0].duration_s"),
    # [[soil.zones]] and [[soil.rocks]]
    ("zone x reversed", [("#SOIL", ZONE.replace("x_m = [4.8, 5.6]", "x_m = [5.6, 4.8]"))],
     "soil.zones[0].x_m"),
    ("zone x equal", [("#SOIL", ZONE.replace("x_m = [4.8, 5.6]", "x_m = [4.8, 4.8]"))],
     "soil.zones[0].x_m"),
    ("zone x one value", [("#SOIL", ZONE.replace("x_m = [4.8, 5.6]", "x_m = [4.8]"))],
     "soil.zones[0].x_m"),
    ("zone x not array", [("#SOIL", ZONE.replace("x_m = [4.8, 5.6]", "x_m = 4.8"))],
     "soil.zones[0].x_m"),
    ("zone x nan", [("#SOIL", ZONE.replace("x_m = [4.8, 5.6]", "x_m = [nan, 5.6]"))],
     "soil.zones[0].x_m[0]"),
    ("zone missing x", [("#SOIL", ZONE.replace("x_m = [4.8, 5.6]\n", ""))], "soil.zones[0].x_m"),
    ("zone depth negative", [("#SOIL", ZONE.replace("depth_m = [0.1, 1.2]", "depth_m = [-0.1, 1.2]"))],
     "soil.zones[0].depth_m"),
    ("zone depth reversed", [("#SOIL", ZONE.replace("depth_m = [0.1, 1.2]", "depth_m = [1.2, 0.1]"))],
     "soil.zones[0].depth_m"),
    ("zone depth bool", [("#SOIL", ZONE.replace("depth_m = [0.1, 1.2]", "depth_m = [0.1, true]"))],
     "soil.zones[0].depth_m[1]"),
    ("zone missing depth", [("#SOIL", ZONE.replace("depth_m = [0.1, 1.2]\n", ""))],
     "soil.zones[0].depth_m"),
    ("zone unknown class", [("#SOIL", ZONE.replace('"stiff_clay"', '"mud"'))], "soil.zones[0].class"),
    ("zone class not string", [("#SOIL", ZONE.replace('"stiff_clay"', "3"))], "soil.zones[0].class"),
    ("zone without class or override", [("#SOIL", ZONE.replace('class = "stiff_clay"\n', ""))],
     "soil.zones[0].class"),
    ("zone bad override", [("#SOIL", ZONE + "friction_deg = 95.0\n")], "soil.zones[0].friction_deg"),
    ("zone unknown key", [("#SOIL", ZONE + "rocks_per_m = 1.0\n")], "soil.zones[0].rocks_per_m"),
    ("second zone bad", [("#SOIL", ZONE + ZONE.replace("x_m = [4.8, 5.6]", "x_m = [5.6, 4.8]"))],
     "soil.zones[1].x_m"),
    ("zones not tables", [("#SOIL", "zones = [1, 2]")], "soil.zones"),
    ("rock radius zero", [("#SOIL", ROCK.replace("radius_m = 0.2", "radius_m = 0.0"))],
     "soil.rocks[0].radius_m"),
    ("rock depth negative", [("#SOIL", ROCK.replace("depth_m = 0.3", "depth_m = -0.3"))],
     "soil.rocks[0].depth_m"),
    ("rock break zero", [("#SOIL", ROCK.replace("break_force_n = 4.0e5", "break_force_n = 0.0"))],
     "soil.rocks[0].break_force_n"),
    ("rock x string", [("#SOIL", ROCK.replace("x_m = 5.4", 'x_m = "5.4"'))], "soil.rocks[0].x_m"),
    ("rock x inf", [("#SOIL", ROCK.replace("x_m = 5.4", "x_m = inf"))], "soil.rocks[0].x_m"),
    ("rock missing break", [("#SOIL", ROCK.replace("break_force_n = 4.0e5\n", ""))],
     "soil.rocks[0].break_force_n"),
    ("rock unknown key", [("#SOIL", ROCK + "class = \"gravel\"\n")], "soil.rocks[0].class"),
]


@pytest.mark.parametrize(("edits", "key"), [c[1:] for c in BROKEN], ids=[c[0] for c in BROKEN])
def test_broken_file_names_key_and_file(tmp_path, edits, key):
    path = _write(tmp_path, _variant(*edits))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.key == key
    assert info.value.source == str(path)
    assert str(info.value).startswith(f"{path}: {key}: ")
    assert isinstance(info.value, ValueError)


def test_error_message_format(tmp_path):
    path = _write(tmp_path, _variant(("noise_frac = 0.01", "noise_frac = -1")))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: sensors.noise_frac: must be ≥ 0, got -1.0"


def test_invalid_toml(tmp_path):
    path = _write(tmp_path, BASE + "\nthis is not toml\n")
    with pytest.raises(ScenarioError, match="invalid TOML") as info:
        load_scenario(path)
    assert info.value.key is None and str(path) in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "absent.toml")


def test_unknown_shipped_name():
    with pytest.raises(ScenarioError, match="no shipped scenario") as info:
        load_scenario("no_such_scenario")
    assert "loam" in str(info.value)


def test_sensor_period_and_step_are_multiples_one_of_the_other():
    soil, terrain = load_scenario("loam").soil, TerrainSpec.flat(0.0)

    def make(step_s, period_s):
        return Scenario(name="x", machine="default", seed=0, duration_s=1.0, soil=soil, terrain=terrain,
                        step_s=step_s, sensors=SensorSettings(sample_period_s=period_s))

    fast = make(0.002, 0.0005)
    assert fast.sample_every_steps == 1 and fast.samples_per_step == 4
    slow = make(0.001, 0.003)
    assert slow.sample_every_steps == 3 and slow.samples_per_step == 1
    with pytest.raises(ValueError, match=r"^sensors\.sample_period_s: .* or divide it, got 0\.003"):
        make(0.002, 0.003)
    # at_step keeps the sensors' period where it can, else samples once a step
    assert fast.at_step(0.001).sensors.sample_period_s == 0.0005
    assert make(0.001, 0.001).at_step(0.0025).sensors.sample_period_s == 0.0025


def test_scenario_constructor_validates():
    soil = load_scenario("loam").soil
    terrain = TerrainSpec.flat(0.0)
    with pytest.raises(ValueError, match="^control_period_s:"):
        Scenario(name="x", machine="default", seed=0, duration_s=1.0, soil=soil,
                 terrain=terrain, step_s=0.002, control_period_s=0.003)
    with pytest.raises(ValueError, match="^machine:"):
        Scenario(name="x", machine=Path("relative.toml"), seed=0, duration_s=1.0, soil=soil,
                 terrain=terrain)
    with pytest.raises(ValueError, match=r"^faults\[0\]\.start_s:"):
        Scenario(name="x", machine="default", seed=0, duration_s=1.0, soil=soil,
                 terrain=terrain, faults=(Fault(kind="stale", start_s=1.0),))
