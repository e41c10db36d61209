"""Dig trajectory: geometry of the phases, IK consistency, feed-forward, validation, no-raise."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kinematics as K
from controller.trajectory import PHASES, DigPlan, advance, duration_s, sample
from kinematics.geometry import ram_length_linkage

from conftest import MACHINES, assert_close


@pytest.fixture(scope="module", params=MACHINES)
def plan(request) -> DigPlan:
    return DigPlan.for_machine(K.shipped_machine(request.param))


def test_default_plan_numbers_20t():
    p = DigPlan.for_machine(K.shipped_machine("default"))
    assert 0.2 <= p.depth_m <= 0.5  # soil-and-hydraulics.md "Rates"
    assert 0.5 <= p.speed_mps <= 1.5
    # dig phase (penetrate + drag) 3–6 s at the nominal speed
    assert 2.5 <= (p.lengths_m[1] + p.lengths_m[2]) / p.speed_mps <= 6.0
    assert p.s_ends[-1] == 1.0 and all(a < b for a, b in zip(p.s_ends, p.s_ends[1:]))


def test_phases_in_order_and_drag_is_horizontal_at_constant_angle(plan):
    seen = []
    drag = []
    for k in range(501):
        sp = sample(plan, k / 500)
        assert sp.ik_ok
        if not seen or seen[-1] != sp.phase:
            seen.append(sp.phase)
        if sp.phase == "drag":
            drag.append(sp)
    assert tuple(seen) == PHASES
    for sp in drag:
        assert_close(sp.y_m, plan.ground_y_m - plan.depth_m, atol=1e-9, what="drag depth")
        assert_close(sp.phi_rad, plan.drag_phi_rad, atol=1e-12, what="drag angle")
        assert_close(sp.tangent_rad, math.pi, atol=1e-9, what="drag heads towards the machine")
    xs = [sp.x_m for sp in drag]
    assert all(a > b for a, b in zip(xs, xs[1:]))


def test_ik_fk_and_ram_feedforward_consistent(plan):
    m_lk = plan.linkage
    for k in range(1, 100):
        s = k / 100
        sp = sample(plan, s, depth_offset_m=0.05, speed_scale=1.3)
        p = K.geometry.fk_jac(m_lk, *sp.q_rad)
        assert_close(p[:3], (sp.x_m, sp.y_m, sp.phi_rad), atol=1e-9, what="FK∘IK")
        # ram rate by finite difference in time: dL/dt ≈ ΔL/Δs · ṡ, ṡ from a small advance
        h = 1e-4
        s2 = advance(plan, s, h, 0.05, 1.3)
        sp2 = sample(plan, s2, depth_offset_m=0.05, speed_scale=1.3)
        if sp2.phase != sp.phase:
            continue
        fd = [(b - a) / h for a, b in zip(sp.ram_length_m, sp2.ram_length_m)]
        assert_close(fd, sp.ram_rate_mps, rtol=2e-2, atol=2e-3, what=f"ram rates at s={s}")
        assert_close(sp.ram_length_m, [ram_length_linkage(m_lk, i, sp.q_rad[i]) for i in range(3)], atol=1e-12)


def test_speed_profile_smooth_ends_and_scale(plan):
    assert sample(plan, 0.0).path_speed_mps == 0.0
    assert sample(plan, 1.0).path_speed_mps == 0.0
    mid = sample(plan, 0.5)
    assert_close(mid.path_speed_mps, plan.speed_mps, rtol=1e-12)
    assert_close(math.hypot(mid.xd_mps, mid.yd_mps) if mid.phase == "drag" else plan.speed_mps, plan.speed_mps, rtol=1e-9)
    assert_close(sample(plan, 0.5, speed_scale=0.5).path_speed_mps, 0.5 * plan.speed_mps, rtol=1e-12)
    # monotone ramp at the start
    v = [sample(plan, k * 1e-4).path_speed_mps for k in range(200)]
    assert all(b >= a for a, b in zip(v, v[1:]))


def test_advance_runs_the_plan_in_finite_time():
    p = DigPlan.for_machine(K.shipped_machine("default"))
    t = duration_s(p, 0.01)
    # path length / speed plus one ramp time (the raised-cosine ramps each lose T_a/2)
    assert_close(t, p.length_m / p.speed_mps + p.accel_time_s, atol=0.03, what="duration")
    assert_close(duration_s(p, 0.01) , t, rtol=0.0, what="deterministic")


def test_depth_offset_moves_the_drag(plan):
    s = 0.5 * (plan.s_ends[1] + plan.s_ends[2])
    a = sample(plan, s)
    b = sample(plan, s, depth_offset_m=0.05)
    assert a.phase == b.phase == "drag"
    assert_close(b.y_m, a.y_m - 0.05, atol=1e-9)
    # the approach is not moved
    assert_close(sample(plan, 0.5 * plan.s_ends[0], depth_offset_m=0.05).y_m, sample(plan, 0.5 * plan.s_ends[0]).y_m, atol=1e-12)


def test_ik_failure_returns_last_valid_flagged(plan):
    good = sample(plan, 0.5)
    bad = sample(plan, 0.5, depth_offset_m=50.0, last=good)
    assert not bad.ik_ok
    assert (bad.x_m, bad.q_rad) == (good.x_m, good.q_rad)
    nolast = sample(plan, 0.5, depth_offset_m=50.0)
    assert not nolast.ik_ok and nolast.q_rad == good.q_rad
    assert not sample(plan, math.nan).ik_ok
    assert not sample(plan, 0.5, depth_offset_m=math.nan).ik_ok
    assert sample(plan, 0.5, speed_scale=math.nan).path_speed_mps == 0.0
    assert sample(plan, 7.0).s == 1.0


def test_sample_returns_plain_floats(plan):
    sp = sample(plan, 0.4)
    for name in sp._fields:
        v = getattr(sp, name)
        vals = v if isinstance(v, tuple) else (v,)
        for x in vals:
            assert type(x) in (float, str, bool), (name, type(x))


@pytest.fixture(scope="module")
def wr20() -> dict:
    return K.working_range(K.shipped_machine("default"))


@pytest.mark.parametrize(
    "field,kw",
    [
        ("depth_m", {"depth_m": 5.0}),
        ("drag_length_m", {"drag_length_m": 9.0, "drag_phi_rad": math.radians(-115.0)}),
        ("entry_x_m", {"entry_x_m": 30.0}),
        ("depth_m", {"depth_m": -0.1}),
        ("speed_mps", {"speed_mps": math.nan}),
    ],
)
def test_validation_names_the_field(field, kw, wr20):
    m = K.shipped_machine("default")
    with pytest.raises(ValueError, match=field):
        DigPlan.for_machine(m, working_range=wr20, **kw)


def test_validation_of_curl_beyond_bucket_stroke():
    m = K.shipped_machine("default")
    with pytest.raises(ValueError, match="curl_rad"):
        DigPlan.for_machine(m, curl_rad=2.5)


def test_plain_constructor_validates_too():
    p = DigPlan.for_machine(K.shipped_machine("default"))
    with pytest.raises(ValueError, match="lift_height_m|clearance_m"):
        dataclasses.replace(p, clearance_m=-1.0)
    assert dataclasses.replace(p).s_ends == p.s_ends


def test_phase_speeds_slow_only_their_phases():
    """`DigPlan.phase_speed_frac`: each dig phase runs at its fraction of the speed (the
    setpoint's speed and `advance` agree), the approach and the lift at the plan's; the
    time added is each slowed phase's length × (1/k − 1) / v; (1, 1, 1) changes no float."""
    p = DigPlan.for_machine(K.shipped_machine("default"))
    k = (0.5, 0.8, 0.4)
    q = dataclasses.replace(p, phase_speed_frac=k)
    assert q.s_ends == p.s_ends and q.length_m == p.length_m  # the path is the same
    for i, name in enumerate(PHASES):
        s = 0.5 * ((p.s_ends[i - 1] if i else 0.0) + p.s_ends[i])
        frac = k[i - 1] if 1 <= i <= 3 else 1.0
        assert_close(sample(q, s).path_speed_mps, frac * sample(p, s).path_speed_mps, rtol=1e-12, what=name)
    extra = sum(p.lengths_m[i] * (1.0 / k[i - 1] - 1.0) for i in (1, 2, 3)) / p.speed_mps
    assert_close(duration_s(q, 0.001) - duration_s(p, 0.001), extra, atol=0.01, what="added time")
    same = dataclasses.replace(p, phase_speed_frac=(1.0, 1.0, 1.0))
    for s in np.linspace(0.0, 1.0, 97):
        assert sample(same, float(s)) == sample(p, float(s))
        assert advance(same, float(s), 0.01) == advance(p, float(s), 0.01)
    for bad in ((0.5, 0.0, 1.0), (1.0, 1.2, 1.0), (1.0, 1.0), (1.0, math.nan, 1.0)):
        with pytest.raises(ValueError, match="^phase_speed_frac"):
            dataclasses.replace(p, phase_speed_frac=bad)


def test_ramp_time_inverts_the_ramp_distance():
    """Newton's inverse of ℓ(t) round-trips to 1e-12 of the ramp length over 0…ℓ_ramp,
    tiny distances included (x − sin x ≈ x³/6 there)."""
    from controller.trajectory import _ramp_dist, _ramp_time

    v, ta = 0.8, 0.4
    ell_ramp = 0.5 * v * ta
    for ell in [0.0, 1e-15, 1e-9, 1e-6] + list(np.linspace(0.0, ell_ramp, 401)):
        t = _ramp_time(v, ta, ell)
        assert 0.0 <= t <= ta
        assert_close(_ramp_dist(v, ta, t), ell, atol=1e-12 * ell_ramp, what=f"ℓ(t(ℓ)) at ℓ = {ell}")


def test_advance_leaves_the_start_ramp(plan):
    """Regression: a step that crossed the end of the start ramp was clipped to the ramp's end,
    ℓ_ramp / ℓ_total, which can round to just below ℓ_ramp again — s then never advanced (the
    mini's dig stood still after its first 0.4 s). Every step from inside the ramp gains."""
    ell_ramp = 0.5 * plan.speed_mps * plan.accel_time_s
    for ell in (ell_ramp * (1 - 1e-15), ell_ramp * (1 - 1e-9), ell_ramp - 1e-4, 0.5 * ell_ramp):
        s = ell / plan.length_m
        s2 = advance(plan, s, 0.01)
        assert s2 > s, (ell, s, s2)
    assert duration_s(plan) < 60.0


def test_default_curl_keeps_the_bucket_ram_off_its_stroke_margin(plan):
    """The default curl leaves the bucket ram twice the supervisor's stroke margin short of its
    end through the curl and the lift (the lift holds φ while the arm rises, so q3 keeps falling
    after the curl), at every depth offset."""
    from controller.safety import STROKE_MARGIN_FRAC
    from controller.trajectory import PHASES

    m = next(K.shipped_machine(n) for n in MACHINES if K.shipped_machine(n).linkage == plan.linkage)
    c = m.cylinders[2]
    for off in (0.0, plan.depth_offset_max_m, -plan.depth_offset_max_m):
        for k in range(201):
            s = plan.s_ends[PHASES.index("drag")] + (1.0 - plan.s_ends[PHASES.index("drag")]) * k / 200
            length = sample(plan, s, off).ram_length_m[2]
            assert min(length - c.length_min_m, c.length_max_m - length) >= 2.0 * STROKE_MARGIN_FRAC * c.stroke_m - 1e-9


def test_a_plan_error_names_its_field_and_phase():
    """The plan's errors are typed: the field at fault and the failing phase are attributes
    (`DigPlan.for_machine` decides on ``phase``, never on the message text)."""
    import dataclasses

    from controller.trajectory import PlanError

    plan = DigPlan.for_machine(K.default_machine())
    with pytest.raises(PlanError) as e:
        dataclasses.replace(plan, depth_m=-1.0)
    assert e.value.field == "depth_m" and e.value.phase is None and str(e.value).startswith("depth_m: must be > 0")
    with pytest.raises(PlanError) as e:
        dataclasses.replace(plan, lift_height_m=50.0)
    assert e.value.phase == "lift" and e.value.field == "lift_height_m" and isinstance(e.value, ValueError)


def test_the_adjustment_range_is_reachable_and_leaves_the_nominal_path_alone():
    """`DigPlan.for_machine` lets an envelope adjustment raise the 20-t machine's cut by 0.25 m
    (over a rock as large as the cut) and deepen it by 0.2 m, both validated as reachable; the
    nominal path is the one chosen at ±depth_offset_max_m (the same nodes with or without)."""
    import dataclasses

    from controller.trajectory import PlanError

    m = K.default_machine()
    plan = DigPlan.for_machine(m)
    assert plan.raise_max_m >= 0.25 and plan.deepen_max_m >= 0.2 and plan.raise_max_m < plan.depth_m
    narrow = dataclasses.replace(plan, raise_max_m=None, deepen_max_m=None)
    assert narrow.raise_max_m == narrow.deepen_max_m == plan.depth_offset_max_m
    assert narrow._nodes0 == plan._nodes0 and narrow.curl_rad == plan.curl_rad
    for off in (-plan.raise_max_m, plan.deepen_max_m):
        assert sample(plan, 0.4, off).ik_ok
    with pytest.raises(PlanError, match="^raise_max_m: must be < depth_m"):
        dataclasses.replace(plan, raise_max_m=plan.depth_m)
    with pytest.raises(PlanError, match="^deepen_max_m: must be a finite number >= 0"):
        dataclasses.replace(plan, deepen_max_m=-0.1)
    mini = DigPlan.for_machine(K.shipped_machine("mini"))
    assert mini.depth_offset_max_m <= mini.raise_max_m < mini.depth_m


def test_a_negative_speed_scale_runs_the_path_backwards_between_the_ramps(plan):
    """The envelope logic's back-off: ṡ reverses with the speed scale, the setpoint's velocity
    with it; s never enters the start ramp backwards and stays put inside the end ramp."""
    dt = 0.01
    s0 = 0.5 * (plan.s_ends[1] + plan.s_ends[2])  # mid-drag, at the full speed
    back = advance(plan, s0, dt, 0.05, -0.5)
    fwd = advance(plan, s0, dt, 0.05, 0.5)
    assert back < s0 < fwd
    assert_close(s0 - back, fwd - s0, rtol=1e-9, what="backwards at the rate forwards")
    assert_close(advance(plan, back, dt, 0.05, 0.5), s0, atol=1e-12, what="there and back")
    a, b = sample(plan, s0, 0.05, 0.5), sample(plan, s0, 0.05, -0.5)
    assert b.path_speed_mps == -a.path_speed_mps < 0.0
    assert_close(b.xd_mps, -a.xd_mps, atol=1e-12) and b.x_m == a.x_m
    assert_close(np.array(b.ram_rate_mps), -np.array(a.ram_rate_mps), atol=1e-12, what="ram rates reversed")
    ramp_s = 0.5 * plan.speed_mps * plan.accel_time_s / plan.length_m
    assert advance(plan, 0.5 * ramp_s, dt, 0.0, -1.0) == 0.5 * ramp_s  # inside the start ramp: held
    assert advance(plan, 1.0 - 0.5 * ramp_s, dt, 0.0, -1.0) == 1.0 - 0.5 * ramp_s  # inside the end ramp: held
    s = ramp_s + 1e-4
    for _ in range(100):
        s = advance(plan, s, dt, 0.0, -1.0)
    assert s == ramp_s  # stops at the start ramp's end


# ---- progress_at: where the bucket is on the path's straight cutting phases


@pytest.mark.parametrize("depth", [0.0, -0.1, 0.15])
def test_progress_at_a_point_of_the_path_ahead_is_that_point_s_progress(depth):
    """On the penetrate and the drag (the bucket angle held, the tool point on a segment), a
    point of the path at s' ahead of s gives s' back, and so does that point moved off the path
    at right angles to it."""
    from controller.trajectory import progress_at

    p = DigPlan.for_machine(K.default_machine())
    rng = np.random.default_rng(7)
    for phase in (1, 2):
        s0, s1 = p.s_ends[phase - 1], p.s_ends[phase]
        for _ in range(20):
            s, ahead = np.sort(rng.uniform(s0, s1, 2))
            sp = sample(p, float(ahead), depth)
            assert sp.phase == PHASES[phase]
            assert progress_at(p, float(s), depth, sp.x_m, sp.y_m) == pytest.approx(ahead, abs=1e-9)
            nx, ny = -math.sin(sp.tangent_rad), math.cos(sp.tangent_rad)  # the path's normal
            off = progress_at(p, float(s), depth, sp.x_m + 0.2 * nx, sp.y_m + 0.2 * ny)
            assert off == pytest.approx(ahead, abs=1e-9)


def test_progress_at_never_goes_back_past_the_phase_or_off_a_turning_bucket():
    from controller.trajectory import progress_at

    p = DigPlan.for_machine(K.default_machine())
    s_drag = 0.5 * (p.s_ends[1] + p.s_ends[2])
    behind = sample(p, s_drag - 0.05)
    assert progress_at(p, s_drag, 0.0, behind.x_m, behind.y_m) == s_drag  # behind: s itself
    far = sample(p, p.s_ends[3])  # in the curl, beyond the drag's end: the drag's end
    assert progress_at(p, s_drag, 0.0, far.x_m - 5.0, p.ground_y_m - p.depth_m) == pytest.approx(p.s_ends[2])
    s_curl = 0.5 * (p.s_ends[2] + p.s_ends[3])
    ahead = sample(p, s_curl + 0.05)
    assert progress_at(p, s_curl, 0.0, ahead.x_m, ahead.y_m) == s_curl  # the bucket turns: not a segment
    for bad in ((math.nan, 0.0), (0.0, math.inf)):
        assert progress_at(p, s_drag, 0.0, *bad) == s_drag
    assert progress_at(p, s_drag, math.nan, behind.x_m, behind.y_m) == s_drag


def test_progress_near_goes_behind_the_path_too():
    """`progress_near` is `progress_at` without the floor at s: a point of the segment behind s
    gives its own progress (within the segment), one ahead the same as `progress_at`."""
    from controller.trajectory import progress_at, progress_near

    p = DigPlan.for_machine(K.default_machine())
    s_drag = 0.5 * (p.s_ends[1] + p.s_ends[2])
    for ds in (-0.05, 0.03):
        pt = sample(p, s_drag + ds)
        assert progress_near(p, s_drag, 0.0, pt.x_m, pt.y_m) == pytest.approx(s_drag + ds, abs=1e-9)
        assert progress_at(p, s_drag, 0.0, pt.x_m, pt.y_m) == pytest.approx(max(s_drag, s_drag + ds), abs=1e-9)
    far = sample(p, p.s_ends[0])  # behind the drag's start: its start
    assert progress_near(p, s_drag, 0.0, far.x_m + 1.0, far.y_m) == pytest.approx(p.s_ends[1])
    assert progress_near(p, s_drag, 0.0, math.nan, 0.0) == s_drag


@pytest.mark.parametrize("depth", [0.0, -0.2, 0.1])
def test_joint_on_path_puts_the_setpoint_s_joint_where_the_bucket_joint_is(depth):
    """On the drag, for a bucket joint H anywhere near it (ahead, behind, above, below), the
    setpoint at (s_h, offset_h) has its joint at H: the boom and stick angles those of the pose
    with H there (Hemami eq. 5–7: H fixes q1 and q2). On the penetration the offset is kept and
    the progress is the nearest point's; off the straight phases or for NaN, (s, offset)."""
    from controller.trajectory import joint_on_path

    p = DigPlan.for_machine(K.default_machine())
    a3 = p.linkage.a3
    rng = np.random.default_rng(11)
    s0, s1 = p.s_ends[1], p.s_ends[2]
    for _ in range(20):
        s, at = rng.uniform(s0 + 0.02, s1 - 0.02, 2)
        sp = sample(p, float(at), depth)
        hx, hy = sp.x_m - a3 * math.cos(sp.phi_rad), sp.y_m - a3 * math.sin(sp.phi_rad)
        dx, dy = rng.uniform(-0.05, 0.05, 2)
        sh, oh = joint_on_path(p, float(s), 0.0, hx + dx, hy + dy)
        got = sample(p, sh, oh)
        assert got.phase == "drag" and oh == pytest.approx(depth - dy, abs=1e-12)
        assert got.x_m - a3 * math.cos(got.phi_rad) == pytest.approx(hx + dx, abs=1e-9)
        assert got.y_m - a3 * math.sin(got.phi_rad) == pytest.approx(hy + dy, abs=1e-9)
    s_pen = 0.5 * (p.s_ends[0] + p.s_ends[1])
    pen = sample(p, s_pen, depth)
    hx, hy = pen.x_m - a3 * math.cos(pen.phi_rad), pen.y_m - a3 * math.sin(pen.phi_rad)
    assert joint_on_path(p, s_pen, depth, hx, hy) == (pytest.approx(s_pen, abs=1e-9), depth)
    s_curl = 0.5 * (p.s_ends[2] + p.s_ends[3])
    assert joint_on_path(p, s_curl, depth, hx, hy) == (s_curl, depth)
    assert joint_on_path(p, s_pen, depth, math.nan, hy) == (s_pen, depth)


def test_a_plan_from_another_ground_is_the_same_path_lower():
    """`DigPlan.for_machine(ground_y_m=g)`: the cut measured from ground g (a floor an earlier
    pass left) is the plan from the tracks' ground moved by g, for a given bucket angle and curl."""
    import kinematics as _K
    from controller.trajectory import DigPlan as _Plan, sample as _sample

    m = _K.shipped_machine("default")
    base = _Plan.for_machine(m)
    kw = dict(drag_phi_rad=base.drag_phi_rad, curl_rad=base.curl_rad, start=None)
    top = _Plan.for_machine(m, **{k: v for k, v in kw.items() if v is not None})
    low = _Plan.for_machine(m, ground_y_m=-0.2, **{k: v for k, v in kw.items() if v is not None})
    assert low.ground_y_m == -0.2
    for s in (0.0, 0.1, 0.3, 0.5, 0.7, 0.95):
        a, b = _sample(top, s), _sample(low, s)
        assert abs(a.x_m - b.x_m) <= 1e-9 and abs((a.y_m - 0.2) - b.y_m) <= 1e-9


def _scalar_check_reachable(p, depth_offset_m, phases):
    """The reachability check as it was written before its vectorised pass: every sample through
    `_raw_sample`; the first that is not ``ik_ok`` raises (the message's figures aside, which
    are `_check_reachable`'s own)."""
    from controller.trajectory import _CHECK_STEP_M, _raw_sample

    for i in phases:
        s0, s1 = (p.s_ends[i - 1] if i > 0 else 0.0), p.s_ends[i]
        n = max(2, int(math.ceil(p.lengths_m[i] / _CHECK_STEP_M)) + 1)
        for k in range(n):
            s = s0 + (s1 - s0) * k / (n - 1)
            if not _raw_sample(p, s, depth_offset_m, 1.0).ik_ok:
                return (i, s)
    return None


@settings(max_examples=30, deadline=None, derandomize=True)
@given(name=st.sampled_from(MACHINES), ground=st.floats(-1.5, 0.5), offset=st.floats(-3.0, 4.0))
def test_the_vectorised_reach_check_is_the_scalar_check(name, ground, offset):
    """Plans on grounds from 1.5 m below to 0.5 m above the machine's (scaled by its boom),
    probed at depth offsets far beyond their validated range (about a third of these examples
    leave reach, in the penetrate, drag and lift phases): where the vectorised pass vouches for a
    sample, `_raw_sample` finds it ``ik_ok``; and `_check_reachable` fails exactly where the
    all-scalar check finds its first bad sample, naming that sample's phase and progress."""
    from controller.trajectory import PlanError, _check_reachable, _clearly_reachable, _raw_sample

    m = K.shipped_machine(name)
    scale = m.linkage.a1 / K.default_machine().linkage.a1
    p = DigPlan.for_machine(m, ground_y_m=ground * scale)
    off = offset * scale
    ss = np.linspace(0.0, 1.0, 401)
    clear = _clearly_reachable(p, ss, off)
    assert all(_raw_sample(p, float(s), off, 1.0).ik_ok for s in ss[clear])
    first = _scalar_check_reachable(p, off, (1, 2, 3, 4, 0))
    if first is None:
        _check_reachable(p, off)
    else:
        with pytest.raises(PlanError, match=rf"at s = {first[1]:.4f}:") as e:
            _check_reachable(p, off)
        assert e.value.phase == PHASES[first[0]]


def test_the_vectorised_reach_check_vouches_for_the_nominal_path():
    """On the shipped machines' default plans every checked sample is vouched for: the scalar
    path runs only where a limit is near (the speed-up depends on it)."""
    from controller.trajectory import _clearly_reachable

    for name in MACHINES:
        p = DigPlan.for_machine(K.shipped_machine(name))
        for off in (0.0, p.deepen_max_m, -p.raise_max_m):
            assert _clearly_reachable(p, np.linspace(0.0, 1.0, 2001), off).all()


@settings(max_examples=20, deadline=None, derandomize=True)
@given(name=st.sampled_from(MACHINES), ground=st.floats(-1.5, 0.5), offset=st.floats(-3.0, 4.0))
def test_sample_xy_gives_sample_s_tool_points(name, ground, offset):
    """On plans in and far out of reach (as above): `sample_xy` is `sample`'s tool point at
    each progress, its fallback where IK fails included, to within the few ulps by which
    numpy's sin and cos may differ from libm's."""
    from controller.trajectory import sample_xy

    m = K.shipped_machine(name)
    scale = m.linkage.a1 / K.default_machine().linkage.a1
    p = DigPlan.for_machine(m, ground_y_m=ground * scale)
    ss = np.linspace(0.0, 1.0, 201)
    x, y = sample_xy(p, ss, offset * scale)
    want = [sample(p, float(s), depth_offset_m=offset * scale) for s in ss]
    assert_close(x, [w.x_m for w in want], rtol=0.0, atol=1e-12)
    assert_close(y, [w.y_m for w in want], rtol=0.0, atol=1e-12)


@settings(max_examples=20, deadline=None, derandomize=True)
@given(name=st.sampled_from(MACHINES), ground=st.floats(-1.5, 0.5), dq=st.floats(-0.3, 0.3), exact=st.booleans())
def test_the_vectorised_bucket_clearance_is_the_scalar_one(name, ground, dq, exact):
    """`_keeps_bucket_clear(p, t)` is ``_lowest_bucket_angle(p) >= t`` for thresholds around
    the lowest angle, the lowest angle itself included (where only the scalar can decide)."""
    from controller.trajectory import PlanError, _keeps_bucket_clear, _lowest_bucket_angle

    m = K.shipped_machine(name)
    try:
        p = DigPlan.for_machine(m, ground_y_m=ground * m.linkage.a1 / K.default_machine().linkage.a1)
    except PlanError:
        p = DigPlan.for_machine(m)
    lo = _lowest_bucket_angle(p)
    for t in ((lo, math.nextafter(lo, math.inf), math.nextafter(lo, -math.inf)) if exact else (lo + dq,)):
        assert _keeps_bucket_clear(p, t) == (lo >= t)
