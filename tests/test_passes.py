"""Pass planning from the known ground (`controller.passes`) and the band across passes
(`controller.pass_band`): the planner's identities, without the simulator in the loop."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import kinematics as K
from conftest import assert_close, examples
from controller.pass_band import PassBand, relative_run
from controller.passes import DesignSurface, ForceModel, KnownGround, PassOutcome, PlannerConfig, measured_lead, plan_pass
from controller.trajectory import DigPlan, sample
from envelope import CHANNELS, run_from_samples
from hypothesis import settings
from sim.terrain import Terrain

RATING_N = 140e3
M = K.shipped_machine("default")


def _trench(xs: np.ndarray, near=5.0, far=7.0, bottom=-0.9) -> np.ndarray:
    """A trench with 45° walls (the shipped sites' design)."""
    return np.maximum(bottom, np.maximum(bottom + (near - xs), bottom + (xs - far)))


def _flat() -> KnownGround:
    return KnownGround.from_points([-2.0, 12.0], [0.0, 0.0], 0.025)


@settings(max_examples=examples(60))
@given(st.lists(st.tuples(st.floats(-1.0, 9.0), st.floats(-1.0, 0.5)), min_size=1, max_size=40))
def test_traced_lowers_the_ground_as_the_plant_cuts_it(path):
    """The known ground follows `sim.terrain.Terrain.cut`'s rule exactly: an edge that moved
    along the path leaves the same heights in both."""
    known = KnownGround.from_points([-2.0, 0.0, 4.0, 10.0], [0.0, 0.2, -0.3, 0.1], 0.025)
    terrain = Terrain.from_points([-2.0, 0.0, 4.0, 10.0], [0.0, 0.2, -0.3, 0.1], 0.025)
    pts = path if len(path) > 1 else path * 2
    for (x0, y0), (x1, y1) in zip(pts[:-1], pts[1:]):
        terrain.cut(x0, x1, min(y0, y1), 1.0)
    traced = known.traced([p[0] for p in path], [p[1] for p in path])
    assert np.array_equal(traced.heights_m, terrain.heights_m)
    assert np.all(traced.heights_m <= known.heights_m)
    # tracing the same path again changes nothing
    again = traced.traced([p[0] for p in path], [p[1] for p in path])
    assert np.array_equal(again.heights_m, traced.heights_m)


def test_traced_skips_non_finite_points():
    known = _flat()
    traced = known.traced([1.0, math.nan, 1.5], [-0.2, -5.0, -0.2])
    assert float(np.min(traced.heights_m)) == -0.2


def test_force_model_recovers_a_line_and_the_depth_for_a_force():
    """Exact points of P = 14 kN + 91 kN/m · d give the line back; `depth_for` inverts it."""
    model = ForceModel()
    for d in (0.1, 0.2, 0.3):
        model = model.with_pass(PassOutcome(d, 14e3 + 91e3 * d, 0.0))
    a, b = model.line()
    assert_close(a, 14e3, rtol=1e-9)
    assert_close(b, 91e3, rtol=1e-9)
    assert_close(model.depth_for(14e3 + 91e3 * 0.25), 0.25, rtol=1e-9)


def test_force_model_through_the_origin_from_one_depth_and_without_stalls():
    model = ForceModel().with_pass(PassOutcome(0.15, 30e3, 0.0)).with_pass(PassOutcome(0.3, 140e3, 5.0))
    assert model.line() == (0.0, pytest.approx(200e3))  # the stalled pass is left out
    assert model.stall_depth() == 0.3
    assert ForceModel().line() is None and ForceModel().depth_for(1e5) is None


def test_thickness_rules():
    cfg = PlannerConfig(bucket_force_n=RATING_N)
    assert cfg.thickness(ForceModel()) == (cfg.first_depth_m, "first")
    model = ForceModel().with_pass(PassOutcome(0.15, 0.5 * RATING_N, 0.0))
    d, why = cfg.thickness(model)
    assert why == "force" and d == pytest.approx(min(0.15 * cfg.force_frac / 0.5, cfg.depth_max_m))
    stalled = model.with_pass(PassOutcome(0.12, RATING_N, 3.0))
    assert cfg.thickness(stalled) == (pytest.approx(max(0.7 * 0.12, cfg.depth_min_m)), "stall")
    assert PlannerConfig(bucket_force_n=RATING_N, fixed_depth_m=0.3).thickness(model) == (0.3, "fixed")


@pytest.mark.parametrize("field, value", [("bucket_force_n", 0.0), ("force_frac", math.nan), ("fixed_depth_m", -0.1),
                                          ("swell", math.inf)])
def test_planner_config_names_the_bad_field(field, value):
    with pytest.raises(ValueError, match=f"^{field}:"):
        PlannerConfig(**{"bucket_force_n": RATING_N, field: value})


def _path(plan: DigPlan, offset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    pts = [sample(plan, float(s), depth_offset_m=offset) for s in np.linspace(0.0, 1.0, 1001)]
    return np.array([p.x_m for p in pts]), np.array([p.y_m for p in pts])


@pytest.mark.parametrize("fixed", [None, 0.3])
def test_first_pass_stays_above_the_design_and_cuts_the_top_layer(fixed):
    known = _flat()
    design = DesignSurface(_trench(known.xs_m), 0.05)
    cfg = PlannerConfig(bucket_force_n=RATING_N, fixed_depth_m=fixed)
    pp = plan_pass(M, known, design, ForceModel(), cfg)
    # equal roughing layers from the top (0) down to the roughing clearance above the bottom (-0.9)
    rough = 0.9 - cfg.rough_clearance_m
    n = math.ceil(rough / cfg.thickness(ForceModel())[0] - 1e-9)
    assert_close(pp.level_m, -rough / n, atol=1e-12)
    # the path, nominal and at the deepest adjustment, never below the design
    for off in (0.0, pp.plan.deepen_max_m):
        x, y = _path(pp.plan, off)
        assert np.all(y >= np.interp(x, known.xs_m, design.heights_m) - 1e-9)
    # the drag lies at the level, inside the trench's walls at that level
    assert pp.drag_to_m < pp.drag_from_m <= 7.0 + (pp.level_m + 0.9)
    assert pp.bank_m3 <= cfg.fill_target * M.bucket_capacity_m3 / cfg.swell + 1e-9


def test_at_grade_plans_nothing_and_the_last_layer_is_the_design():
    known = _flat()
    design = DesignSurface(_trench(known.xs_m), 0.05)
    done = KnownGround(known.x0_m, known.dx_m, np.minimum(known.heights_m, design.heights_m + 0.04))
    assert design.at_grade(done)
    assert plan_pass(M, done, design, ForceModel(), PlannerConfig(bucket_force_n=RATING_N)) is None
    cfg = PlannerConfig(bucket_force_n=RATING_N)
    # roughed to its clearance above the bottom: the finishing pass goes to the design, slower
    roughed = KnownGround(known.x0_m, known.dx_m,
                          np.minimum(known.heights_m, np.maximum(design.heights_m, -0.9 + cfg.rough_clearance_m)))
    pp = plan_pass(M, roughed, design, ForceModel(), cfg)
    assert pp.level_m == pytest.approx(-0.9) and pp.reason == "finish"
    assert pp.plan.speed_mps == pytest.approx(cfg.finish_speed_frac * 0.08 * cfg.reach_m)


def _run(plan: DigPlan, scale: float):
    s = np.linspace(0.0, 1.0, 301)
    p = scale * (1.0 + np.sin(7.0 * s) ** 2) * 1e4
    return run_from_samples(s, {c: p * (i + 1) for i, c in enumerate(CHANNELS)})


def test_relative_run_maps_back_onto_its_own_plan():
    plan = DigPlan.for_machine(M)
    run = _run(plan, 1.0)
    rel = relative_run(run, plan, 0.36)
    from controller.pass_band import _onto

    back = _onto(rel, plan, 0.36)  # scaled back by what it was scaled down by
    assert_close(back.s, run.s, atol=1e-12)
    for c in CHANNELS:
        assert_close(back.forces[c], run.forces[c], rtol=1e-12)


def test_band_scales_with_the_expected_force_and_waits_for_its_passes():
    """Passes learned at 0.3 m, a pass planned at 0.15 m: the band scales by the force model's
    P̂(0.15) / P̂(0.3) (here a line with an intercept: not the thickness ratio)."""
    plan = DigPlan.for_machine(M)
    model = ForceModel().with_pass(PassOutcome(0.1, 24e3, 0.0)).with_pass(PassOutcome(0.3, 42e3, 0.0))
    band = PassBand(min_passes=3)
    for i, k in enumerate((0.9, 1.0, 1.1)):
        assert band.envelope_for(plan, 0.3, model.expected_n) is None
        band = band.with_pass(_run(plan, k), plan, 0.3, i)
    env1 = band.envelope_for(plan, 0.3, model.expected_n)
    env2 = band.envelope_for(plan, 0.15, model.expected_n)
    ratio = model.expected_n(0.15) / model.expected_n(0.3)
    assert_close(ratio, (15e3 + 90e3 * 0.15) / (15e3 + 90e3 * 0.3), rtol=1e-9)
    for stat in ("min", "max", "lower", "upper"):
        a, b = env1.statistic("P", stat), env2.statistic("P", stat)
        ok = np.isfinite(a)
        assert_close(b[ok], ratio * a[ok], rtol=1e-9)


def test_band_transfers_by_phase_between_plans_of_different_shape():
    """A pass with a longer drag: the drag's samples land in the drag of the other plan."""
    short = DigPlan.for_machine(M, drag_length_m=1.0)
    long = DigPlan.for_machine(M, drag_length_m=2.5)
    s = np.linspace(0.0, 1.0, 2001)
    in_drag = (s > short.s_ends[1]) & (s <= short.s_ends[2])
    p = np.where(in_drag, 5e4, 1e3)
    run = run_from_samples(s, {c: p for c in CHANNELS})
    band = PassBand(min_passes=1).with_pass(run, short, 0.3, 0)
    env = band.envelope_for(long, 0.3, ForceModel().expected_n)
    mid = np.linspace(0.0, 1.0, env.n_bins + 1)
    centres = 0.5 * (mid[:-1] + mid[1:])
    drag_bins = (centres > long.s_ends[1] + 0.02) & (centres < long.s_ends[2] - 0.02)
    assert_close(env.statistic("P", "max")[drag_bins], np.full(int(drag_bins.sum()), 5e4), rtol=1e-12)
    early = centres < long.s_ends[1] - 0.02
    assert_close(env.statistic("P", "max")[early], np.full(int(early.sum()), 1e3), rtol=1e-12)


def test_the_lead_is_how_much_nearer_the_machine_the_edge_went_at_the_level():
    known = _flat()
    design = DesignSurface(_trench(known.xs_m), 0.05)
    pp = plan_pass(M, known, design, ForceModel(), PlannerConfig(bucket_force_n=RATING_N))
    x, y = _path(pp.plan)
    assert measured_lead(pp.plan, pp.level_m, x, y) == pytest.approx(0.0, abs=0.01)  # 1001 points against 400
    assert measured_lead(pp.plan, pp.level_m, x - 0.2, y) == pytest.approx(0.2, abs=0.01)
    assert math.isnan(measured_lead(pp.plan, pp.level_m, x, y + 5.0))  # the edge never came down to the level


def test_a_lead_floor_holds_for_every_drag_and_keeps_the_drag_off_the_near_wall():
    cfg = PlannerConfig(bucket_force_n=RATING_N)
    assert cfg.lead_at(0.3) == 0.0 and cfg.lead_at(2.0) == cfg.lead_m
    floored = PlannerConfig(bucket_force_n=RATING_N, lead_floor_m=0.25)
    assert floored.lead_at(0.3) == 0.25 and floored.lead_at(2.0) == 0.25
    # a floor of 0.3 m: the drag towards the near wall ends sooner
    known = _flat()
    design = DesignSurface(_trench(known.xs_m), 0.05)
    plain = plan_pass(M, known, design, ForceModel(), cfg)
    ahead = plan_pass(M, known, design, ForceModel(), PlannerConfig(bucket_force_n=RATING_N, lead_floor_m=0.3))
    assert ahead.drag_to_m > plain.drag_to_m + 0.1


def _model(*points: tuple[float, float]) -> ForceModel:
    m = ForceModel()
    for d, p in points:
        m = m.with_pass(PassOutcome(d, p, 0.0))
    return m


def test_near_grade_the_dig_phases_slow_for_a_heavy_cut_and_a_roughing_pass_its_curl():
    """`PlannerConfig.grade_force_frac`: a finishing pass whose cut the site's force line
    expects to need P̂ > grade_force_frac · rating runs its penetration, drag and curl at
    grade_force_frac · rating / P̂ of its speed; a roughing pass only its curl; light cuts
    (loam's forces), the fixed planner and a site without passes keep their speeds."""
    known = _flat()
    design = DesignSurface(_trench(known.xs_m), 0.05)
    cfg = PlannerConfig(bucket_force_n=RATING_N, grade_force_frac=0.25)
    heavy = _model((0.05, 55e3), (0.1, 65e3))  # stiff clay: P = 45 kN + 200 kN/m · d
    light = _model((0.1, 14e3), (0.2, 25e3))  # loam
    roughed = KnownGround(known.x0_m, known.dx_m,
                          np.minimum(known.heights_m, np.maximum(design.heights_m, -0.9 + cfg.rough_clearance_m)))
    pp = plan_pass(M, roughed, design, heavy, cfg)
    assert pp.reason == "finish"
    k = 0.25 * RATING_N / heavy.expected_n(pp.mean_cut_m(M.bucket_width_m))
    assert 0.3 < k < 1.0
    assert_close(np.array(pp.plan.phase_speed_frac), np.full(3, k), rtol=1e-12)
    assert pp.plan.speed_mps == pytest.approx(cfg.finish_speed_frac * 0.08 * cfg.reach_m)  # the finishing speed, × k
    assert plan_pass(M, roughed, design, light, cfg).plan.phase_speed_frac == (1.0, 1.0, 1.0)
    assert plan_pass(M, roughed, design, ForceModel(), cfg).plan.phase_speed_frac == (1.0, 1.0, 1.0)
    fixed = PlannerConfig(bucket_force_n=RATING_N, fixed_depth_m=0.3, grade_force_frac=0.25)
    assert plan_pass(M, roughed, design, heavy, fixed).plan.phase_speed_frac == (1.0, 1.0, 1.0)
    off = PlannerConfig(bucket_force_n=RATING_N)  # the default: off
    assert plan_pass(M, roughed, design, heavy, off).plan.phase_speed_frac == (1.0, 1.0, 1.0)
    # a roughing layer from the top: its curl up the near wall only
    top = plan_pass(M, known, design, heavy, cfg)
    assert top.reason == "force"
    ktop = min(1.0, max(0.25 * RATING_N / heavy.expected_n(top.mean_cut_m(M.bucket_width_m)), cfg.grade_speed_min_frac))
    assert top.plan.phase_speed_frac == (1.0, 1.0, pytest.approx(ktop, rel=1e-12)) and ktop < 1.0


def test_the_approach_comes_down_the_penetrations_line():
    """With `PlannerConfig.line_start_fracs` a planned pass starts that far up the
    penetration's line from the pre-entry point (no corner between the approach and the
    penetration; the first pass's stick reaches only the nearest), and its path, approach
    included, stays above the design; without, straight above it."""
    known = _flat()
    design = DesignSurface(_trench(known.xs_m), 0.05)
    fracs = (0.05, 0.035, 0.025)
    cfg = PlannerConfig(bucket_force_n=RATING_N, line_start_fracs=fracs)
    plain = plan_pass(M, known, design, ForceModel(), PlannerConfig(bucket_force_n=RATING_N)).plan
    p = plan_pass(M, known, design, ForceModel(), cfg).plan
    assert plain.start_x_m == pytest.approx(plain.entry_x_m + plain.clearance_m, abs=1e-12)  # straight above
    a = p.penetrate_angle_rad
    x0, y0 = p.entry_x_m + p.clearance_m / math.tan(a), p.ground_y_m + p.clearance_m
    assert_close(math.atan2(p.start_y_m - y0, p.start_x_m - x0), a, atol=1e-12)
    run = math.hypot(p.start_x_m - x0, p.start_y_m - y0) / cfg.reach_m
    assert min(abs(run - f) for f in fracs) < 1e-12
    approach = sample(p, 0.5 * p.s_ends[0])
    assert approach.phase == "approach"
    assert_close(approach.tangent_rad, a - math.pi, atol=1e-9)  # down the line
    x, y = _path(p)
    assert np.all(y >= np.interp(x, known.xs_m, design.heights_m) - 1e-9)
