"""Ground that varies within a dig: `sim.soil.SoilZone` boxes, scripted rocks beside the
Poisson ones, and their way from a scenario (``[[soil.zones]]``, ``[[soil.rocks]]``) into the
plant — with the forces of scenarios without them unchanged."""

from __future__ import annotations

import dataclasses
import math

import pytest

from controller.types import Command
from sim.plant import SimMachine, scenario_zones
from sim.scenario import load_scenario
from sim.soil import Rock, SoilModel, SoilParams, SoilRealization, SoilZone, soil_class
from conftest import assert_close

WIDTH_M = 1.2
CAPACITY_M3 = 1.19
DT_S = 0.001
ANGLE_45_RAD = math.radians(-135.0)
QUIET = SoilParams().without_noise()
CLAY = soil_class("stiff_clay")
LENS = SoilZone(4.8, 5.6, 0.1, 1.2, CLAY)


def _model(soil="loam", params=QUIET, seed=0, zones=(), ground=0.0, **kw):
    return SoilModel.realize(soil, params, seed, -2.0, 12.0, WIDTH_M, CAPACITY_M3,
                             ground_y_m=ground, zones=zones, **kw)


def _drag(model, x_m, y_m, surface_y_m=0.0):
    # empty bucket, no heap: the contents and surcharge stay the main soil's inside a zone
    return model.wrench(x_m, y_m, -0.5, 0.0, ANGLE_45_RAD, surface_y_m, 0.0, 0.0, DT_S)


def test_a_zone_acts_only_inside_its_box():
    loam, clay, lens = _model("loam"), _model("stiff_clay"), _model("loam", zones=[LENS])
    for x, depth in ((5.0, 0.3), (4.8, 0.1), (5.6, 1.2), (5.2, 0.8)):  # inside, edges included
        got = _drag(lens, x, -depth)
        assert got == _drag(clay, x, -depth) and got != _drag(loam, x, -depth), (x, depth)
        assert lens.breakdown().zone == 0
    for x, depth in ((4.79, 0.3), (5.61, 0.3), (5.0, 0.09), (5.0, 1.25), (3.0, 0.3)):
        assert _drag(lens, x, -depth) == _drag(loam, x, -depth), (x, depth)
        assert lens.breakdown().zone is None
    # the depth is below the original surface, not below the cut one: with 0.25 m cut away
    # (lip surface at −0.25) a tip at y = −0.3 is 0.3 m deep in the lens, cutting 0.05 m
    assert _drag(lens, 5.0, -0.3, -0.25) == _drag(clay, 5.0, -0.3, -0.25)
    fx_loam = abs(_drag(loam, 5.0, -0.3)[0])
    assert abs(_drag(lens, 5.0, -0.3)[0]) > 3.0 * fx_loam  # stiff clay: several times loam


def test_later_zones_win_and_depth_follows_the_original_ground():
    soft = dataclasses.replace(CLAY, name="soft", cohesion_pa=40e3, adhesion_pa=10e3)
    both = _model("loam", zones=[LENS, SoilZone(5.2, 6.0, 0.0, 0.5, soft)])
    only_soft = _model(soft)
    assert _drag(both, 5.3, -0.3) == _drag(only_soft, 5.3, -0.3) and both.breakdown().zone == 1
    assert _drag(both, 5.3, -0.8) == _drag(_model("stiff_clay"), 5.3, -0.8)  # below the later
    assert both.breakdown().zone == 0
    # sloping original ground y = 0.1 x: the box moves with it
    slope = _model("loam", zones=[LENS], ground=lambda x: 0.1 * x)
    assert _drag(slope, 5.0, 0.5 - 0.3, 0.5) == _drag(_model("stiff_clay"), 5.0, 0.2, 0.5)
    assert slope.breakdown().zone == 0
    assert _drag(slope, 5.0, 0.45, 0.5) == _drag(_model("loam"), 5.0, 0.45, 0.5)  # 0.05 m deep
    assert slope.breakdown().zone is None


def test_zones_take_the_runs_draws_and_no_zones_changes_nothing():
    noisy = SoilParams()
    plain = SoilRealization.draw("loam", noisy, 7, -2.0, 12.0, WIDTH_M, CAPACITY_M3)
    lens = SoilRealization.draw("loam", noisy, 7, -2.0, 12.0, WIDTH_M, CAPACITY_M3, zones=[LENS])
    clay = SoilRealization.draw("stiff_clay", noisy, 7, -2.0, 12.0, WIDTH_M, CAPACITY_M3)
    assert dataclasses.replace(lens, zones=(), zone_soils=(), zone_fee_tables=(), zone_ground=(),
                               zone_ground_dx_m=()) == plain
    assert lens.zone_soils == (clay.soil,) and lens.zone_fee_tables == (clay.fee_table,)
    assert lens.zone_at(5.0, -0.3) == 0 and lens.zone_at(5.0, -0.05) is None
    a, b = SoilModel(plain), SoilModel(lens)
    for k in range(400):  # outside the lens (x > 5.6) the noisy runs are the same run
        x = 7.0 - 0.005 * k
        same = _drag(a, x, -0.3) == _drag(b, x, -0.3)
        assert same == (x > LENS.x_max_m), x


def test_scripted_rocks_join_the_poisson_ones():
    params = SoilParams(rock_density_per_m=1.0)
    extra = (Rock(5.4, -0.3, 0.2, 4.0e5), Rock(-1.0, -0.5, 0.1, 2e4))
    drawn = SoilRealization.draw("loam", params, 3, -2.0, 12.0, WIDTH_M, CAPACITY_M3)
    both = SoilRealization.draw("loam", params, 3, -2.0, 12.0, WIDTH_M, CAPACITY_M3,
                                extra_rocks=extra)
    assert len(drawn.rocks) > 0
    assert [r for r in both.rocks if r not in extra] == list(drawn.rocks)
    assert set(extra) <= set(both.rocks) and len(both.rocks) == len(drawn.rocks) + 2
    assert [r.x_m for r in both.rocks] == sorted(r.x_m for r in both.rocks)
    with pytest.raises(ValueError, match="extra_rocks"):
        SoilRealization.draw("loam", params, 3, -2.0, 12.0, WIDTH_M, CAPACITY_M3, extra_rocks=[1])


def test_the_plant_places_the_scenarios_zones_and_rocks():
    lens = SimMachine("clay_lens")
    (zone,) = lens.soil.realization.zones
    spec = lens.scenario.soil.zones[0]
    assert zone == SoilZone(spec.x_m[0], spec.x_m[1], spec.depth_m[0], spec.depth_m[1], CLAY)
    assert scenario_zones(lens.scenario) == (zone,)
    boulder = SimMachine("boulder")
    (spec,) = boulder.scenario.soil.rocks
    scripted = [r for r in boulder.soil.realization.rocks if r.break_force_n == spec.break_force_n]
    assert scripted == [Rock(spec.x_m, 0.0 - spec.depth_m, spec.radius_m, spec.break_force_n)]
    # the Poisson rocks of the seed are there as well, unchanged
    loam = SimMachine("loam")
    assert [r for r in boulder.soil.realization.rocks if r not in scripted] == list(loam.soil.realization.rocks)
    # a zone without a class is the [soil] soil with the zone's overrides
    sc = load_scenario("clay_lens")
    bare = dataclasses.replace(sc.soil.zones[0], class_name=None,
                               overrides=dataclasses.replace(sc.soil.zones[0].overrides, cohesion_pa=50e3))
    (z,) = scenario_zones(dataclasses.replace(sc, soil=dataclasses.replace(sc.soil, zones=(bare,))))
    assert z.soil == dataclasses.replace(soil_class("loam"), cohesion_pa=50e3)


FAST_DIG = ((0.0, (-0.6, 0.0, -0.5)), (1.0, (-0.3, 0.8, 0.0)))  # down into the ground, then drag

# Soil wrench Fx, Fy (N) and tool point x, y (m) every 250 steps of FAST_DIG, recorded before
# zones and scripted rocks existed: scenarios without them must give exactly these.
RECORDED = {
    "loam": [
        [0.0, 0.0, 6.690215846711723, 0.3251850287457052],
        [37161.41768084285, 32642.739720946105, 6.633461228314286, -0.4656645849104244],
        [-81234.8385336296, 81549.37244254266, 6.595780774643105, -1.1130754017181315],
        [-19095.95659081908, 22035.458907779204, 6.587127426854392, -1.6508388058422026],
        [119414.96196623641, 10831.355513388662, 6.586300981485255, -1.9403915371542126],
        [115927.54095932665, 12533.05681724366, 6.58579497069205, -1.940344740080131],
        [115851.56383649941, 12576.160493722586, 6.585206044557156, -1.9402915050047045],
        [115836.61328823955, 12584.2325920883, 6.58468959165296, -1.9402449401141655],
    ],
    "stiff_clay": [
        [0.0, 0.0, 6.729137455575577, 0.5090277851119991],
        [-52009.53503978211, 83230.75286712708, 6.695689094151449, -0.24978175311393436],
        [-63421.251620010764, 90680.4503455329, 6.701051929364207, -0.4255585181694248],
        [-67737.71407317794, 85149.30854748, 6.7019936113710035, -0.42763956273346304],
        [6995.887663272402, 71759.73754715233, 6.706051895205925, -0.4428497571266381],
        [112910.33493531324, 34407.10513123614, 6.7050704101364955, -0.44388798751339564],
        [113070.4216457703, 33768.43515680211, 6.703662297886454, -0.4446576039223289],
        [113119.72292888467, 33944.46791113061, 6.702260354650916, -0.44542540703356925],
    ],
    "probe": [
        [0.0, 0.0, 6.690215846711723, 0.3251850287457052],
        [0.0, 0.0, 6.614697946106245, -0.5134902135861155],
        [0.0, 0.0, 6.508232270126355, -1.2615510570022344],
        [0.0, 0.0, 6.330415339972881, -1.9696660475444658],
        [0.0, 0.0, 5.865484284086692, -2.54919393935292],
        [0.0, 0.0, 5.297806847320251, -2.7707694080846275],
        [0.0, 0.0, 4.667910654951109, -2.9018856287427712],
        [0.0, 0.0, 4.041915142698852, -2.9367451637266337],
    ],
    "faults": [
        [0.0, 0.0, 6.690215846711723, 0.3251850287457052],
        [35809.70180642653, 31055.749968871663, 6.63229293306428, -0.47301086379757384],
        [-13101.624859849462, 21915.980013073793, 6.606124212725593, -1.0913102371648056],
        [-127436.34966793652, 114136.43821580615, 6.612601097938096, -1.5276688687328188],
        [84349.80685406705, 32305.146863404985, 6.610497925758547, -1.7185462447366038],
        [115249.82211615438, 15821.142519802544, 6.609959068113031, -1.7185327372361834],
        [115180.18946103838, 15860.967976408487, 6.609247388724007, -1.718489529425844],
        [115156.90077797713, 15872.021316442608, 6.608669029492083, -1.7184545379170313],
    ],
}


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_scenarios_without_zones_keep_their_soil_forces(name):
    sm = SimMachine(name)
    k, got = 0, []
    for n in range(1, 2001):
        while k < len(FAST_DIG) and sm.time_s >= FAST_DIG[k][0] - 1e-12:
            sm.write(Command(sm.steps, FAST_DIG[k][1]))
            k += 1
        sm.advance(1)
        if n % 250 == 0:
            g = sm.ground_truth()
            got.append(list(g.soil_wrench[:2]) + list(g.tool_pose[:2]))
    assert_close(got, RECORDED[name], rtol=1e-12, atol=1e-9, what=name)
