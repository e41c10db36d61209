"""The e-fence on a floor that follows a design surface (`controller.safety.FloorProfile`).

Unit tests of the profile itself (interpolation, validation), of the supervisor's floor rule on
it (a flat profile is the flat floor, a 45° wall is held against a horizontal drag, a joint
moving out of the floor keeps its valve, nothing raises), and a closed-loop dig into a trench
whose floor is shallower than the plan.
"""

from __future__ import annotations

import dataclasses

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kinematics as K
from conftest import assert_close, examples
from controller.loop import ControllerConfig
from controller.safety import PROFILE_NODES_MAX, FloorProfile, SafetyConfig, SafetyState
from controller.safety import step as supervise
from controller.trajectory import DigPlan
from controller.types import REASON_KINDS
from kinematics.geometry import fk_jac

finite = st.floats(-5.0, 5.0, allow_nan=False)


@pytest.fixture(scope="module")
def m():
    return K.shipped_machine("default")


def _grid(p: FloorProfile) -> np.ndarray:
    return p.x0_m + p.dx_m * np.arange(len(p.heights_m))


# -- the profile


@settings(max_examples=examples(200))
@given(st.lists(finite, min_size=2, max_size=30), st.floats(-10.0, 10.0), st.floats(0.01, 2.0), st.data())
def test_at_is_numpy_interp_on_the_grid(heights, x0, dx, data):
    """Between the nodes the straight line, beyond them the end heights: numpy.interp."""
    p = FloorProfile(x0, dx, tuple(heights))
    end = x0 + dx * (len(heights) - 1)
    for x in data.draw(st.lists(st.floats(x0 - 5.0, end + 5.0), min_size=1, max_size=10)):
        assert_close(p.at(x), np.interp(x, _grid(p), heights), rtol=1e-12, atol=1e-12, what=f"x={x}")
    assert p.at(math.inf) == heights[-1] and p.at(-math.inf) == heights[0] and math.isnan(p.at(math.nan))
    assert isinstance(p.heights_m, tuple)


@settings(max_examples=examples(100))
@given(st.lists(st.tuples(st.floats(0.05, 1.0), finite), min_size=2, max_size=8), st.floats(0.01, 0.5))
def test_from_points_samples_the_polyline_on_the_grid(steps, dx):
    """The nodes lie on the points' polyline (numpy.interp through them), from the first point
    to the first node at or beyond the last."""
    xs = np.cumsum([s for s, _ in steps]) - steps[0][0]
    ys = [y for _, y in steps]
    p = FloorProfile.from_points(list(xs), ys, dx)
    grid = _grid(p)
    assert p.x0_m == xs[0] and p.dx_m == dx
    assert grid[-1] >= xs[-1] - 1e-9 * dx and grid[-2] < xs[-1]
    assert_close(p.heights_m, np.interp(grid, xs, ys), rtol=1e-9, atol=1e-9, what="nodes")


def test_from_points_keeps_kinks_on_nodes_exactly():
    p = FloorProfile.from_points([0.0, 1.0, 1.5, 4.0], [0.0, 0.0, -0.5, -0.5], 0.25)
    assert p.heights_m == (0.0, 0.0, 0.0, 0.0, 0.0, -0.25, -0.5) + (-0.5,) * 10
    assert p.at(1.25) == -0.25 and p.at(99.0) == -0.5 and p.at(-99.0) == 0.0


@pytest.mark.parametrize("kw, name", [
    ({"x0_m": math.nan}, "x0_m"),
    ({"x0_m": math.inf}, "x0_m"),
    ({"dx_m": 0.0}, "dx_m"),
    ({"dx_m": -0.1}, "dx_m"),
    ({"dx_m": math.inf}, "dx_m"),
    ({"heights_m": (1.0,)}, "heights_m"),
    ({"heights_m": (1.0, math.nan)}, r"heights_m\[1\]"),
    ({"heights_m": (1.0, True)}, r"heights_m\[1\]"),
    ({"heights_m": "ab"}, "heights_m"),
    ({"heights_m": (1e308, -1e308)}, "heights_m"),
])
def test_a_bad_profile_names_its_field(kw, name):
    args = {"x0_m": 0.0, "dx_m": 0.1, "heights_m": (0.0, 1.0), **kw}
    with pytest.raises(ValueError, match=f"^{name}"):
        FloorProfile(**args)


@pytest.mark.parametrize("args, name", [
    (([0.0], [0.0], 0.1), "xs"),
    (([0.0, 1.0], [0.0], 0.1), "ys"),
    (([0.0, 1.0, 1.0], [0.0, 0.0, 1.0], 0.1), "xs"),
    (([0.0, math.nan], [0.0, 0.0], 0.1), r"xs\[1\]"),
    (([0.0, 1.0], [0.0, math.inf], 0.1), r"ys\[1\]"),
    ((None, [0.0, 0.0], 0.1), "xs"),
    (([0.0, 1.0], [0.0, 0.0], 0.0), "dx_m"),
    (([0.0, 1.0], [0.0, 0.0], "0.1"), "dx_m"),
    (([0.0, 100.0], [0.0, 0.0], 100.0 / PROFILE_NODES_MAX / 2), "dx_m"),
])
def test_bad_points_name_the_argument(args, name):
    with pytest.raises(ValueError, match=f"^{name}"):
        FloorProfile.from_points(*args)


def test_the_config_takes_a_profile_or_none(m):
    with pytest.raises(ValueError, match="^floor_profile"):
        SafetyConfig.for_machine(m, floor_profile=(0.0, 0.1, (0.0, 1.0)))
    p = FloorProfile(0.0, 1.0, (-1.0, -3.0))
    cfg = SafetyConfig.for_machine(m, floor_y_m=-2.0, floor_profile=p)
    assert cfg.floor_at(0.0) == -1.0 and cfg.floor_at(1.0) == -2.0 and cfg.floor_at(0.25) == -1.5
    assert SafetyConfig.for_machine(m, floor_y_m=-2.0).floor_at(0.0) == -2.0
    built = ControllerConfig.build(m, 0.01, floor_profile=p)
    assert built.safety.floor_profile is p and ControllerConfig.build(m, 0.01).safety.floor_profile is None


# -- the rule: a flat profile is the flat floor


def _random_case(rng, m, base):
    q = tuple(rng.uniform(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo)) for lo, hi in zip(m.q_min, m.q_max))
    u = tuple(rng.uniform(-1.3, 1.3, 3))
    qd = tuple(rng.uniform(-1.5, 1.5) * lim for lim in base.joint_speed_max_radps)
    lengths = K.ram_lengths(m, q)
    x, y = fk_jac(m.linkage, *q)[:2]
    return q, u, qd, lengths, x, y


def test_a_flat_profile_gives_the_flat_floors_commands(m):
    """2000 seeded states with a floor within the look-ahead: a flat profile at the floor's
    height (the tool over it or beyond either end), and a profile wholly below the flat floor,
    give the flat floor's commands and reason kinds, bit for bit; a tenth at least are stopped."""
    rng = np.random.default_rng(7)
    base = SafetyConfig.for_machine(m)
    stopped = 0
    for _ in range(2000):
        q, u, qd, lengths, x, y = _random_case(rng, m, base)
        floor = y - rng.uniform(-0.05, 0.3)
        x0 = x + rng.uniform(-3.0, 1.0)
        dx = rng.uniform(0.01, 0.5)
        n = int(rng.integers(2, 40))
        flat = FloorProfile(x0, dx, (floor,) * n)
        below = FloorProfile(x0, dx, tuple(floor - rng.uniform(0.0, 2.0, n)))
        # the machine's limits derived once (`base`), the floors set on them as for_machine sets them
        want = supervise(dataclasses.replace(base, floor_y_m=floor), SafetyState(), u, q, qd, lengths, (x, y), 1.0, 1.0)[0]
        for cfg in (dataclasses.replace(base, floor_profile=flat), dataclasses.replace(base, floor_y_m=floor, floor_profile=below)):
            got = supervise(cfg, SafetyState(), u, q, qd, lengths, (x, y), 1.0, 1.0)[0]
            assert got.valves == want.valves, (q, u, qd, floor)
            assert [(r.where, r.kind) for r in got.reasons] == [(r.where, r.kind) for r in want.reasons]
        stopped += any(r.kind == "e_fence_floor" for r in want.reasons)
    assert stopped >= 200, stopped


# -- the rule on a 45° wall


@pytest.fixture(scope="module")
def fast(m):
    """The supervisor without joint-speed scaling (the valves' own predictions), and the
    reference pose's tool point."""
    cfg = SafetyConfig.for_machine(m, joint_speed_max_radps=(10.0, 10.0, 10.0))
    return cfg, fk_jac(m.linkage, *m.q_ref)[:2]


def _contribution(m, cfg, i: int, u: float) -> tuple[float, float]:
    """Joint ``i``'s tool velocity (ẋ, ẏ) at valve ``u``, the supervisor's model, m/s."""
    j = fk_jac(m.linkage, *m.q_ref)
    v = cfg.valve_speed_mps[i] if u >= 0.0 else cfg.valve_speed_retract_mps[i]
    qd = u * v / K.moment_arms(m, m.q_ref)[i]
    return j[3 + i] * qd, j[6 + i] * qd


def _horizontal(m, cfg, stick: float) -> tuple[tuple[float, float, float], float]:
    """Valves (boom, stick, 0) whose tool velocity is horizontal at the reference pose, and
    that velocity's ẋ: the stick at ``stick``, the boom cancelling its ẏ."""
    sx, sy = _contribution(m, cfg, 1, stick)
    unit = -1.0 if sy > 0.0 else 1.0
    bx, by = _contribution(m, cfg, 0, unit)
    ub = unit * (-sy / by)
    bx, by = _contribution(m, cfg, 0, ub)
    assert abs(by + sy) < 1e-12
    return (ub, stick, 0.0), bx + sx


def _wall(x_foot: float, bottom: float, towards: float) -> FloorProfile:
    """A flat bottom at ``bottom`` with a 45° wall rising from ``x_foot`` towards ``towards``
    (−1: −x, +1: +x), the foot on a node."""
    xs = [x_foot - 2.0, x_foot, x_foot + 2.0]
    ys = [bottom + 2.0, bottom, bottom] if towards < 0 else [bottom, bottom, bottom + 2.0]
    return FloorProfile.from_points(xs, ys, 0.01)


def _supervise(m, cfg, u, tool, qd=(0.0, 0.0, 0.0)):
    (v, reasons), st = supervise(cfg, SafetyState(), u, m.q_ref, qd, K.ram_lengths(m, m.q_ref), tool, 1.0, 1.0)
    assert not st.stopped
    return v, reasons


@pytest.mark.parametrize("stick", [0.6, -0.6])
def test_a_horizontal_drag_into_a_wall_stops_within_the_lookahead(m, fast, stick):
    """The tool 5 cm over the bottom, moving horizontally towards a 45° wall that is not under
    it: stopped where it would meet the wall within the look-ahead (90 % of the way), let
    through where it would not (110 %); the stick moving away from the wall with the tool 2 cm
    over its slope, let through. The flat floor at the bottom's height never stops it."""
    cfg0, (x, y) = fast
    la = cfg0.lookahead_s
    u, vx = _horizontal(m, cfg0, stick)
    towards = math.copysign(1.0, vx)
    for frac, blocked in ((0.9, True), (1.1, False)):
        d = frac * la * abs(vx)  # to where the wall is at the tool's height
        cfg = SafetyConfig.for_machine(m, joint_speed_max_radps=(10.0,) * 3,
                                       floor_profile=_wall(x + towards * (d - 0.05), y - 0.05, towards))
        v, reasons = _supervise(m, cfg, u, (x, y))
        if blocked:  # the stick drives into the wall; the boom only where it does too
            into = [_contribution(m, cfg0, i, u[i])[1] - towards * _contribution(m, cfg0, i, u[i])[0] < 0.0 for i in range(2)]
            assert into[1] and v == tuple(0.0 if i < 2 and into[i] else u[i] for i in range(3)), (frac, v, reasons)
            assert {r.kind for r in reasons} == {"e_fence_floor"} and [r.where for r in reasons] == [n for n, b in zip(("boom", "stick"), into) if b]
            assert reasons[0].detail == f"x = {x:.3f} m, y = {y:.3f} m, floor {y - 0.05:.3f} m"
        else:
            assert v == u and reasons == (), (frac, reasons)
    flat = SafetyConfig.for_machine(m, joint_speed_max_radps=(10.0,) * 3, floor_y_m=y - 0.05)
    assert _supervise(m, flat, u, (x, y)) == (u, ())
    # the stick away from the wall (nearly horizontal): the tool over its slope, 2 cm above it
    away = (0.0, -u[1], 0.0)
    assert _contribution(m, cfg0, 1, -u[1])[0] * towards < 0.0
    cfg = SafetyConfig.for_machine(m, joint_speed_max_radps=(10.0,) * 3,
                                   floor_profile=_wall(x - towards * 0.03, y - 0.05, towards))
    assert cfg.floor_at(x) == pytest.approx(y - 0.02)
    assert _supervise(m, cfg, away, (x, y)) == (away, ())


def test_the_measured_motion_into_a_wall_counts_too(m, fast):
    """Valves closed but the joints still turning towards the wall (flow in flight): a small
    command that adds to it is stopped, one out of the wall is not."""
    cfg0, (x, y) = fast
    u, vx = _horizontal(m, cfg0, 0.6)
    arms = K.moment_arms(m, m.q_ref)
    qd = tuple(u[i] * (cfg0.valve_speed_mps[i] if u[i] >= 0 else cfg0.valve_speed_retract_mps[i]) / arms[i] for i in range(3))
    towards = math.copysign(1.0, vx)
    cfg = SafetyConfig.for_machine(m, joint_speed_max_radps=(10.0,) * 3,
                                   floor_profile=_wall(x + towards * (0.5 * cfg0.lookahead_s * abs(vx) - 0.05), y - 0.05, towards))
    small = (0.0, 0.02 * math.copysign(1.0, u[1]), 0.0)
    v, reasons = _supervise(m, cfg, small, (x, y), qd)
    assert v == (0.0, 0.0, 0.0) and [r.where for r in reasons] == ["stick"]
    assert _supervise(m, cfg, small, (x, y)) == (small, ())  # the same command at rest: far enough


def test_a_joint_moving_out_of_the_floor_keeps_its_valve(m, fast):
    """The tool on a 45° slope (rising towards −x), its valves commanding one joint into it and
    one along it downwards but out of it (ẏ < 0, ẏ − s·ẋ > 0): only the first is stopped — the
    flat floor at the same height would stop both. On the bottom by the wall's foot a joint
    moving up, but towards the wall at less than 45°, is stopped: the flat floor lets it be."""
    cfg0, (x, y) = fast
    kw = {"joint_speed_max_radps": (10.0,) * 3}
    bx, by = _contribution(m, cfg0, 0, -0.3)  # boom down: into the slope
    sx, sy = _contribution(m, cfg0, 1, -0.3)  # stick out: +x, a little down
    assert by < 0.0 and by + bx < 0.0 and sy < 0.0 and sy + sx > 0.0
    slope = SafetyConfig.for_machine(m, floor_profile=_wall(x + 1.0, y - 1.0, -1.0), **kw)
    assert slope.floor_at(x) == pytest.approx(y)
    v, reasons = _supervise(m, slope, (-0.3, -0.3, 0.0), (x, y))
    assert v == (0.0, -0.3, 0.0) and [(r.where, r.kind) for r in reasons] == [("boom", "e_fence_floor")]
    flat = SafetyConfig.for_machine(m, floor_y_m=y, **kw)
    assert _supervise(m, flat, (-0.3, -0.3, 0.0), (x, y))[0] == (0.0, 0.0, 0.0)
    kx, ky = _contribution(m, cfg0, 2, 0.3)  # bucket curl: −x, up at less than 45°
    assert kx < 0.0 and 0.0 < ky < -kx
    foot = SafetyConfig.for_machine(m, floor_profile=_wall(x - 0.005, y - 0.005, -1.0), **kw)
    v, reasons = _supervise(m, foot, (0.0, 0.0, 0.3), (x, y))
    assert v == (0.0, 0.0, 0.0) and [r.where for r in reasons] == ["bucket"]
    assert _supervise(m, SafetyConfig.for_machine(m, floor_y_m=y - 0.005, **kw), (0.0, 0.0, 0.3), (x, y)) == ((0.0, 0.0, 0.3), ())


def test_a_ridge_between_the_ends_of_the_travel_is_seen(m, fast):
    """A floor the tool clears at both ends of its predicted travel but not in between (a
    ridge's top edge under it): stopped."""
    cfg0, (x, y) = fast
    u, vx = _horizontal(m, cfg0, 0.6)
    travel = cfg0.lookahead_s * vx
    mid = x + 0.5 * travel
    ridge = FloorProfile.from_points([mid - 0.05, mid, mid + 0.05], [y - 0.1, y + 0.01, y - 0.1], 0.01)
    cfg = SafetyConfig.for_machine(m, joint_speed_max_radps=(10.0,) * 3, floor_profile=ridge)
    assert cfg.floor_at(x) < y and cfg.floor_at(x + travel) < y
    v, reasons = _supervise(m, cfg, u, (x, y))
    assert v == (0.0, 0.0, 0.0) and reasons and reasons[0].kind == "e_fence_floor"


@settings(max_examples=examples(200))
@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True),
       st.tuples(*[st.floats(-1e300, 1e300)] * 3), st.tuples(*[st.floats(-1.5, 1.5)] * 3))
def test_nothing_raises_for_any_tool_point(m, x, y, qd, u):
    """Any tool point and joint rates (huge finite ones included) on a trench profile: no
    exception, reasons of the known kinds; a NaN or infinite point is the safe stop of any
    invalid input, as without a profile."""
    prof = FloorProfile.from_points([0.0, 4.0, 4.5, 7.0, 7.5, 12.0], [0.0, 0.0, -0.5, -0.5, 0.0, 0.0], 0.05)
    cfg = SafetyConfig.for_machine(m, floor_profile=prof)
    (v, reasons), st_ = supervise(cfg, SafetyState(), u, m.q_ref, qd, K.ram_lengths(m, m.q_ref), (x, y), 1.0, 1.0)
    assert all(r.kind in REASON_KINDS for r in reasons)
    if not (math.isfinite(x) and math.isfinite(y)):
        assert v == (0.0, 0.0, 0.0) and st_.stopped and reasons[0].kind == "invalid_input"
    assert all(-1.0 <= a <= 1.0 for a in v)


# -- closed loop: a trench shallower than the plan

#: The worst penetration of the true tool point below a profile floor found in closed loop:
#: the plan's drag (0.5 m deep) into a 45° wall, over loam and clay_lens seeds 1–3, bottoms
#: 0.35–0.68 m, wall feet at x = 5.4 and 5.8 m: 13.1 mm vertically (9.3 mm normal to the wall),
#: loam seed 1, bottom 0.62 m, foot 5.4 m. The fence acts on its look-ahead prediction once a
#: control period: about one period of travel at the drag's 1.3–1.4 m/s. The margin allowed:
PROFILE_TOL_M = 0.02


@pytest.mark.parametrize("bottom, foot", [(-0.35, 5.0), (-0.62, 5.4)])
def test_a_dig_deeper_than_the_trench_keeps_to_its_floor(m, bottom, foot):
    """A plan 0.5 m deep in a trench whose floor is ``bottom``, rising at 45° towards the
    machine from ``foot`` to the ground: the supervisor reports ``e_fence_floor`` and the true
    tool point stays above the floor less `PROFILE_TOL_M`; without the profile it cuts through."""
    from digloop.design_cache import servo_gains
    from digloop.experiment import run_dig

    plan = DigPlan.for_machine(m, depth_m=0.5)
    prof = FloorProfile.from_points([3.0, foot + bottom, foot, 8.0], [0.0, 0.0, bottom, bottom], 0.05)
    worst = {}
    for label, profile in (("profile", prof), ("none", None)):
        cfg = ControllerConfig.build(m, 0.01, plan, floor_profile=profile, servo=servo_gains(m, 0.01))
        clearance, fenced = [], []

        def on_tick(info, plant):
            tx, ty = plant.ground_truth().tool_pose[:2]
            clearance.append(ty - prof.at(tx))
            fenced.append(any(r.kind == "e_fence_floor" for r in info.safety_reasons))

        run_dig("loam", seed=1, config=cfg, on_tick=on_tick)
        worst[label] = (min(clearance), any(fenced))
    assert worst["profile"][1] and worst["profile"][0] >= -PROFILE_TOL_M, worst
    assert not worst["none"][1] and worst["none"][0] < -0.1, worst
