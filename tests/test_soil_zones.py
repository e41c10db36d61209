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

# Soil wrench Fx, Fy (N) and tool point x, y (m) every 0.25 s of FAST_DIG on the scenario's
# step: scenarios without zones and scripted rocks must give exactly these. Recorded before zones
# existed, again when the contact law changed (the lip's heading, `sim.terrain.lip_heading`;
# docs/simulator.md) and when the soil's time noise moved to its own grid
# (`sim.soil.NOISE_GRID_S`): regenerate only for a deliberate change of the physics.
RECORDED = {
    "faults": [
        [0.0, 0.0, 6.690215846711723, 0.3251850287457052],
        [40608.19739296087, 37019.55824281197, 6.633764529311584, -0.4632706022588633],
        [107373.32056278134, 97680.47017981806, 6.607211813838556, -1.0206087237825399],
        [90453.50907691724, 122795.35419038657, 6.619242358331596, -1.3851531955988352],
        [34944.56040789622, 67580.6091424699, 6.6343805081278795, -1.5089608035835567],
        [114771.68158339684, 18990.62411619528, 6.633436871562468, -1.5094384981822357],
        [114460.10281940746, 19122.555991838304, 6.632416818117002, -1.5094080911966214],
        [114358.04525600203, 19158.181432745925, 6.63070763163401, -1.5093605815272535],
    ],
    "loam": [
        [0.0, 0.0, 6.690215846711723, 0.3251850287457052],
        [-26153.230614428856, 30907.167338202868, 6.63133925873684, -0.478233595293315],
        [-81357.49560482595, 77210.92008544698, 6.592614378727901, -1.1122212656842643],
        [-73047.24417087475, 57727.00027617882, 6.592527155444443, -1.4839670794495445],
        [101516.27941511478, 40568.92776152295, 6.600390922981425, -1.7997844274881363],
        [115488.56685073487, 14633.529674742978, 6.598723615384432, -1.8004093455684749],
        [115419.74014406848, 14678.92287331919, 6.597795338762371, -1.8003444050702275],
        [115417.55053878603, 14683.482049557384, 6.596951840582579, -1.8002854514214626],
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
    "stiff_clay": [
        [0.0, 0.0, 6.729137455575577, 0.5090277851119991],
        [-47699.53793022802, 74543.41875752862, 6.6945795980924405, -0.25795026338049487],
        [-86122.71926998178, 75907.4833683801, 6.705199756348783, -0.5459719629331201],
        [-66829.91676055848, 93002.35901815954, 6.713726236930278, -0.589507870722406],
        [-1728.8616379163068, 72713.50248108356, 6.714370530914804, -0.5906523023327881],
        [112562.88027755721, 32717.309178843356, 6.713796179585591, -0.5912661420364711],
        [113119.08969600798, 32213.3043681793, 6.712653123525282, -0.5917854784960608],
        [113104.96728677253, 32203.432887349423, 6.711510395385143, -0.5923054784263946],
    ],
}


@pytest.mark.parametrize("name", sorted(RECORDED))
def test_scenarios_without_zones_keep_their_soil_forces(name):
    assert_close(_fast_dig_record(name), RECORDED[name], rtol=1e-12, atol=1e-9, what=name)


def _fast_dig_record(name: str) -> list[list[float]]:
    """`RECORDED`'s rows of scenario ``name``: 2 s of FAST_DIG, a row every 0.25 s."""
    sm = SimMachine(name)
    every = round(0.25 / sm.dt_s)
    k, got = 0, []
    for n in range(1, 8 * every + 1):
        while k < len(FAST_DIG) and sm.time_s >= FAST_DIG[k][0] - 1e-12:
            sm.write(Command(sm.steps, FAST_DIG[k][1]))
            k += 1
        sm.advance(1)
        if n % every == 0:
            g = sm.ground_truth()
            got.append(list(g.soil_wrench[:2]) + list(g.tool_pose[:2]))
    return got
