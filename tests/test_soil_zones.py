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
# (`sim.soil.NOISE_GRID_S`), and when a lip backing out of the face stopped meeting it
# (`sim.terrain.lip_contact`; the drag's first second moves the tip back along +x as it goes
# down): regenerate only for a deliberate change of the physics.
RECORDED = {
    "faults": [
        [0.0, 0.0, 6.6902128053310985, 0.32384792797601714],
        [-32372.861643208693, 42789.66117385139, 6.635672457135907, -0.46415563647750036],
        [-80168.7926060959, 70796.38319485827, 6.618420374125334, -1.0287092201538695],
        [-14210.28998194648, 121654.8821460832, 6.633009783611319, -1.3289096503241216],
        [-693.2012658025851, 77194.02726565526, 6.6350074620035615, -1.332382279076218],
        [112785.13797053354, 21752.907154271128, 6.631550389016613, -1.3382977862112333],
        [113753.40783776337, 21313.45262696809, 6.630626805222734, -1.3382871580359401],
        [113712.0882135947, 21331.854639570545, 6.629688088376121, -1.338276402758631],
    ],
    "loam": [
        [0.0, 0.0, 6.6902128053310985, 0.32384792797601714],
        [30379.886182601058, 27245.245392831242, 6.632007575542318, -0.47964988138650755],
        [86232.0603608039, 75180.61970410182, 6.60293783964639, -1.107950316739991],
        [-78737.71190025815, 78619.32112240954, 6.605721033395108, -1.5021000941790432],
        [51012.61344837562, 41510.71287982627, 6.619030910068979, -1.5909126516636674],
        [114895.31411512182, 17813.945511051174, 6.615912046749984, -1.5925108623284814],
        [114706.76298789681, 17913.692968760675, 6.615050320952336, -1.5924742804014698],
        [114712.14221390276, 17920.026257089336, 6.614350609333786, -1.5924446880628587],
    ],
    "probe": [
        [0.0, 0.0, 6.6902128053310985, 0.32384792797601714],
        [0.0, 0.0, 6.614523304659446, -0.5151249058084431],
        [0.0, 0.0, 6.507834120490426, -1.2632235392190614],
        [0.0, 0.0, 6.3299233978066995, -1.9711652282362486],
        [0.0, 0.0, 5.86425527841477, -2.55005184203022],
        [0.0, 0.0, 5.29645706266294, -2.771262395958136],
        [0.0, 0.0, 4.666551611103609, -2.9021698978312993],
        [0.0, 0.0, 4.04058164505486, -2.936851589858833],
    ],
    "stiff_clay": [
        [0.0, 0.0, 6.72916918123256, 0.5076752826692181],
        [-42068.90449933847, 77196.1132382948, 6.695684569300292, -0.2590377999388327],
        [-69683.98606850847, 93268.66377846457, 6.718467153334504, -0.5448003522897729],
        [-65993.75832314204, 94773.80124902775, 6.726744217703371, -0.56917277868004],
        [-1664.9635446228167, 74378.56830898089, 6.727503346128637, -0.5704132316439625],
        [112036.03818471011, 33205.68360508863, 6.721347474113687, -0.573939968949611],
        [113091.56751683878, 32574.62296687728, 6.719574700001722, -0.5746913900535344],
        [113018.15320932811, 32406.318732676827, 6.717988604967817, -0.5753731114408609],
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
