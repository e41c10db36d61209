"""Safety supervisor: one test per rule, pass-through, latching, no-raise."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

import kinematics as K
from controller.safety import JOINT_SPEED_FRAC, NAMES, STROKE_MARGIN_FRAC, SafetyConfig, SafetyState, reset
from controller.safety import step as supervise
from controller.servo import nominal_flows
from controller.types import REASON_KINDS
from kinematics.geometry import fk_jac, moment_arm_linkage
from conftest import MACHINES, assert_close, texts


@pytest.fixture(scope="module")
def m():
    return K.shipped_machine("default")


@pytest.fixture(scope="module")
def cfg(m):
    # a floor 1 m below and a wall 2 m behind the tool point of the reference pose
    x, y = fk_jac(m.linkage, *m.q_ref)[:2]
    return SafetyConfig.for_machine(m, floor_y_m=y - 1.0, wall_x_min_m=x - 2.0)


def _call(cfg, m, u, q=None, qd=(0.0, 0.0, 0.0), lengths=None, tool=None, state=None, stamp=1.0, now=1.0, faults=()):
    q = m.q_ref if q is None else q
    lengths = K.ram_lengths(m, q) if lengths is None else lengths
    if tool is None:
        p = fk_jac(m.linkage, *q)
        tool = (p[0], p[1])
    (v, reasons), st = supervise(cfg, state or SafetyState(), u, q, qd, lengths, tool, stamp, now, faults)
    return v, st, reasons


def test_healthy_command_passes_unchanged(cfg, m):
    u = (0.3, -0.4, 0.2)
    v, st, reasons = _call(cfg, m, u)
    assert v == u and reasons == () and not st.latched


def test_stroke_end_margin_blocks_only_motion_into_it(cfg, m):
    lengths = list(K.ram_lengths(m, m.q_ref))
    lengths[1] = m.cylinders[1].length_max_m - 0.0021
    v, _, reasons = _call(cfg, m, (0.2, 0.5, 0.2), lengths=tuple(lengths))
    assert v == (0.2, 0.0, 0.2)
    assert texts(reasons) == ("stick: stroke end margin (2.1 mm to length_max)",)
    v, _, reasons = _call(cfg, m, (0.2, -0.3, 0.2), lengths=tuple(lengths))  # back out: allowed
    assert v == (0.2, -0.3, 0.2) and reasons == ()
    lengths[2] = m.cylinders[2].length_min_m + 0.001
    v, _, reasons = _call(cfg, m, (0.0, 0.0, -0.3), lengths=tuple(lengths))
    assert v == (0.0, 0.0, 0.0) and "bucket: stroke end margin (1.0 mm to length_min)" in texts(reasons)


def test_joint_speed_limit_scales_all_valves(m):
    cfg = SafetyConfig.for_machine(m, joint_speed_max_radps=(0.05, 0.8, 1.5))
    u = (1.0, 0.2, -0.1)
    v, _, reasons = _call(cfg, m, u)
    arm = K.moment_arms(m, m.q_ref)[0]
    f = 0.05 / (1.0 * cfg.valve_speed_mps[0] / abs(arm))
    assert v == pytest.approx(tuple(x * f for x in u), rel=1e-12)
    assert len(reasons) == 1 and str(reasons[0]).startswith("boom: joint speed limit")
    # a measured overspeed in the commanded direction scales too
    cfg2 = SafetyConfig.for_machine(m)
    qd_pred1 = 0.1 * cfg2.valve_speed_mps[1] / K.moment_arms(m, m.q_ref)[1]
    lim1 = cfg2.joint_speed_max_radps[1]
    v, _, reasons = _call(cfg2, m, (0.0, 0.1, 0.0), qd=(0.0, math.copysign(2.0 * lim1, qd_pred1), 0.0))
    assert v[1] == pytest.approx(0.1 * 0.5) and str(reasons[0]).startswith("stick: joint speed limit")


def test_joint_speed_prediction_uses_the_commanded_direction(m):
    """Retracting rams move faster (Q / A_rod): the same valve opening predicts a faster joint
    when it retracts, so a limit between the two speeds scales only the retracting command."""
    cfg = SafetyConfig.for_machine(m)
    arm = abs(K.moment_arms(m, m.q_ref)[1])
    ext, ret = 0.5 * cfg.valve_speed_mps[1] / arm, 0.5 * cfg.valve_speed_retract_mps[1] / arm
    assert ret > 1.5 * ext
    lim = (ext + ret) / 2
    cfg = SafetyConfig.for_machine(m, joint_speed_max_radps=(10.0, lim, 10.0))
    v, _, reasons = _call(cfg, m, (0.0, 0.5, 0.0))
    assert v == (0.0, 0.5, 0.0) and reasons == ()
    v, _, reasons = _call(cfg, m, (0.0, -0.5, 0.0))
    assert v[1] == pytest.approx(-0.5 * lim / ret) and str(reasons[0]).startswith("stick: joint speed limit")


@pytest.mark.parametrize("name", MACHINES)
def test_limits_derive_from_the_machine(name):
    """Valve speeds Q/A from the servo's nominal flows; joint-speed limits a third of the fastest
    joint speed the hydraulics give over the joint range (searched here on a finer grid);
    stroke margins 1.5 % of the stroke."""
    mm = K.shipped_machine(name)
    cfg = SafetyConfig.for_machine(mm)
    flows = nominal_flows(mm)
    for i, c in enumerate(mm.cylinders):
        assert_close(cfg.valve_speed_mps[i], flows[i] / c.cap_area_m2, what=f"{c.name} extend")
        assert_close(cfg.valve_speed_retract_mps[i], flows[i] / c.rod_area_m2, what=f"{c.name} retract")
        assert_close(cfg.stroke_margin_m[i], STROKE_MARGIN_FRAC * c.stroke_m, what=f"{c.name} margin")
        qs = np.linspace(mm.q_min[i], mm.q_max[i], 2001)
        arm = min(abs(moment_arm_linkage(mm.linkage, i, float(q))) for q in qs)
        fastest = max(cfg.valve_speed_mps[i], cfg.valve_speed_retract_mps[i]) / arm
        assert_close(cfg.joint_speed_max_radps[i], JOINT_SPEED_FRAC * fastest, rtol=2e-3, what=f"{c.name} joint speed")
    # a keyword still wins
    assert SafetyConfig.for_machine(mm, stroke_margin_m=(0.02, 0.02, 0.02)).stroke_margin_m == (0.02, 0.02, 0.02)


def test_limits_scale_with_the_machine():
    """The 1.5-t mini turns its joints 2–4 times faster than the 20-t default for alike ram
    speeds (shorter moment arms), and its strokes are a third as long: its limits follow."""
    big = SafetyConfig.for_machine(K.shipped_machine("default"))
    mini = SafetyConfig.for_machine(K.shipped_machine("mini"))
    ratio = [a / b for a, b in zip(mini.joint_speed_max_radps, big.joint_speed_max_radps)]
    assert all(1.5 < r < 5.0 for r in ratio), ratio
    assert all(0.2 < a / b < 0.5 for a, b in zip(mini.stroke_margin_m, big.stroke_margin_m))
    # the default keeps (within 15 %) the limits it was tuned with
    assert_close(big.joint_speed_max_radps, (0.5, 0.8, 1.5), rtol=0.15, what="default joint speeds")
    assert_close(big.stroke_margin_m, (0.02, 0.02, 0.02), rtol=0.2, what="default stroke margins")


def test_direct_config_keeps_one_valve_speed_both_ways(m):
    cfg = SafetyConfig(m.linkage, (1.0, 1.0, 1.0), (2.0, 2.0, 2.0))
    assert cfg.valve_speed_retract_mps == cfg.valve_speed_mps == (0.3, 0.9, 0.6)
    with pytest.raises(ValueError, match="joint_speed_frac"):
        SafetyConfig.for_machine(m, joint_speed_frac=0.0)


def test_floor_fence_stops_motion_down_allows_motion_up(m):
    p = fk_jac(m.linkage, *m.q_ref)
    cfg = SafetyConfig.for_machine(m, floor_y_m=p[1] + 0.01)  # tool already 1 cm below the floor
    # boom: dL/dq > 0, so extending the boom raises the tool; retracting lowers it
    v, _, reasons = _call(cfg, m, (-0.3, 0.0, 0.0))
    assert v == (0.0, 0.0, 0.0) and "e-fence floor" in str(reasons[0])
    v, _, reasons = _call(cfg, m, (0.3, 0.0, 0.0))
    assert v == (0.3, 0.0, 0.0) and reasons == ()


def test_wall_fence(m):
    p = fk_jac(m.linkage, *m.q_ref)
    cfg = SafetyConfig.for_machine(m, wall_x_min_m=p[0] + 0.01)
    # find which stick direction moves the tool towards the machine (−x)
    j01 = fk_jac(m.linkage, *m.q_ref)[3 + 1]
    arm = K.moment_arms(m, m.q_ref)[1]
    u_in = -0.3 if (j01 * 1.0 / arm) > 0 else 0.3  # valve sign whose ẋ < 0
    v, _, reasons = _call(cfg, m, (0.0, u_in, 0.0))
    assert v == (0.0, 0.0, 0.0) and "e-fence wall" in str(reasons[0])
    v, _, reasons = _call(cfg, m, (0.0, -u_in, 0.0))
    assert v == (0.0, -u_in, 0.0) and reasons == ()


def test_watchdog_on_stale_stamp(cfg, m):
    _, st, _ = _call(cfg, m, (0.1, 0.1, 0.1), stamp=1.0, now=1.0)
    v, st, r = _call(cfg, m, (0.1, 0.1, 0.1), state=st, stamp=1.0, now=1.04)
    assert v == (0.1, 0.1, 0.1) and r == ()
    v, st, r = _call(cfg, m, (0.1, 0.1, 0.1), state=st, stamp=1.0, now=1.06)
    assert v == (0.0, 0.0, 0.0) and str(r[0]).startswith("safe stop: watchdog")
    v, st, r = _call(cfg, m, (0.1, 0.1, 0.1), state=st, stamp=1.06, now=1.07)  # fresh again: resumes
    assert v == (0.1, 0.1, 0.1)


def test_fault_safe_stop_is_latched_until_reset(cfg, m):
    v, st, r = _call(cfg, m, (0.1, 0.1, 0.1), faults=("length_sensor",))
    assert v == (0.0, 0.0, 0.0) and st.latched and "length_sensor" in str(r[0])
    v, st, r = _call(cfg, m, (0.1, 0.1, 0.1), state=st, stamp=1.01, now=1.01)  # fault gone: still stopped
    assert v == (0.0, 0.0, 0.0) and "latched" in str(r[0])
    v, st, r = _call(cfg, m, (0.1, 0.1, 0.1), state=reset(st), stamp=1.02, now=1.02)
    assert v == (0.1, 0.1, 0.1) and not st.latched
    # an unlisted fault name does not stop
    v, _, r = _call(cfg, m, (0.1, 0.1, 0.1), faults=("just_a_note",))
    assert v == (0.1, 0.1, 0.1)


@pytest.mark.parametrize("where", ["u", "q", "qd", "len", "tool", "stamp", "now"])
def test_nan_inputs_give_safe_stop(cfg, m, where):
    nan = math.nan
    kw = {
        "u": {"u": (nan, 0.1, 0.1)},
        "q": {"q": (nan, m.q_ref[1], m.q_ref[2]), "lengths": K.ram_lengths(m, m.q_ref), "tool": (5.0, 1.0)},
        "qd": {"qd": (0.0, nan, 0.0)},
        "len": {"lengths": (nan, 3.0, 2.5)},
        "tool": {"tool": (nan, 1.0)},
        "stamp": {"stamp": nan},
        "now": {"now": nan},
    }[where]
    u = kw.pop("u", (0.1, 0.1, 0.1))
    v, _, r = _call(cfg, m, u, **kw)
    assert v == (0.0, 0.0, 0.0) and r and str(r[0]).startswith("safe stop")


def test_a_wrong_type_is_a_bug_that_propagates(cfg, m):
    """Inputs are plain floats (the tick's blocks make them): a wrong type is a bug, and it
    fails loudly instead of turning into a quiet safe stop."""
    with pytest.raises((TypeError, ValueError)):
        supervise(cfg, SafetyState(), (0.1,), None, (), (), (), "x", 1.0)  # type: ignore[arg-type]


def test_config_validation(m):
    with pytest.raises(ValueError, match="watchdog_s"):
        SafetyConfig.for_machine(m, watchdog_s=-1.0)
    with pytest.raises(ValueError, match="wall_x_max_m"):
        SafetyConfig.for_machine(m, wall_x_min_m=3.0, wall_x_max_m=2.0)


def _tool_rates(m, q, u_i: int, valve: float, cfg):
    """Tool velocity (ẋ, ẏ) from joint ``u_i`` alone at valve ``valve`` (the supervisor's model)."""
    j = fk_jac(m.linkage, *q)
    arm = K.moment_arms(m, q)[u_i]
    v = cfg.valve_speed_mps[u_i] if valve >= 0.0 else cfg.valve_speed_retract_mps[u_i]
    qd = valve * v / arm
    return j[3 + u_i] * qd, j[6 + u_i] * qd


def test_lookahead_is_the_valves_stopping_time(m):
    from controller.servo import cylinder_models

    cfg = SafetyConfig.for_machine(m)
    assert cfg.lookahead_s == max(c.delay_s + c.lag_s for c in cylinder_models(m))


@pytest.mark.parametrize("fence", ["floor", "wall_min", "wall_max"])
def test_fence_acts_within_the_lookahead_from_inside(m, fence):
    """The tool inside the fence, moving towards it at the commanded velocity: stopped when it
    would cross within ``lookahead_s`` (90 % of the way), let through when it would not (110 %)."""
    q = m.q_ref
    x, y = fk_jac(m.linkage, *q)[:2]
    base = SafetyConfig.for_machine(m)
    la = base.lookahead_s
    checked = 0
    for joint in range(3):
        for valve in (0.3, -0.3):
            xd, yd = _tool_rates(m, q, joint, valve, base)
            rate = {"floor": -yd, "wall_min": -xd, "wall_max": xd}[fence]  # towards the fence
            if rate < 0.05:
                continue
            u = [0.0, 0.0, 0.0]
            u[joint] = valve
            for frac, blocked in ((0.9, True), (1.1, False)):
                d = frac * la * rate
                kw = {"floor": {"floor_y_m": y - d}, "wall_min": {"wall_x_min_m": x - d}, "wall_max": {"wall_x_max_m": x + d}}[fence]
                cfg = SafetyConfig.for_machine(m, **kw)
                v, _, reasons = _call(cfg, m, tuple(u))
                if blocked:
                    assert v == (0.0, 0.0, 0.0) and reasons and "e-fence" in str(reasons[0]), (fence, joint, valve, reasons)
                else:
                    assert v == tuple(u) and reasons == (), (fence, joint, valve, reasons)
            checked += 1
    assert checked >= 2, f"{fence}: no joint moves the tool towards it at the reference pose"


def test_fence_looks_ahead_at_the_measured_velocity_too(m):
    """A tool still moving down after its valves closed (measured joint rates, no command into
    the floor) within the look-ahead of the floor: a command that adds to that motion is
    stopped, one that does not is let through."""
    q = m.q_ref
    j = fk_jac(m.linkage, *q)
    x, y = j[:2]
    cfg0 = SafetyConfig.for_machine(m)
    qd_meas = (-0.2, 0.0, 0.0)  # boom lowering: dy/dq1 > 0 here, so the tool moves down
    yd = j[6] * qd_meas[0]
    assert yd < -0.1
    cfg = SafetyConfig.for_machine(m, floor_y_m=y + 0.5 * cfg0.lookahead_s * yd)
    # a small boom-down command (predicted alone it would not reach the floor in time)
    v, _, reasons = _call(cfg, m, (-0.01, 0.0, 0.0), qd=qd_meas)
    assert v == (0.0, 0.0, 0.0) and "e-fence floor" in str(reasons[0])
    v, _, reasons = _call(cfg, m, (0.2, 0.0, 0.0), qd=qd_meas)  # boom up: out of it
    assert v == (0.2, 0.0, 0.0) and reasons == ()
    # the same measured motion far from the floor: nothing to do
    cfg = SafetyConfig.for_machine(m, floor_y_m=y + 2.0 * cfg0.lookahead_s * yd)
    v, _, reasons = _call(cfg, m, (-0.01, 0.0, 0.0), qd=qd_meas)
    assert v == (-0.01, 0.0, 0.0) and reasons == ()


@pytest.mark.parametrize("end", ["max", "min"])
def test_stroke_margin_looks_ahead_at_commanded_and_measured_speed(m, end):
    """A ram heading for its end stops being driven there once it would enter the margin within
    ``lookahead_s``: at the commanded ram speed u·v_max, or at the measured one dL/dq·q̇."""
    cfg = SafetyConfig.for_machine(m)
    la, i = cfg.lookahead_s, 1
    c = m.cylinders[i]
    margin = cfg.stroke_margin_m[i]
    arm = K.moment_arms(m, m.q_ref)[i]
    sign = 1.0 if end == "max" else -1.0
    u = [0.0, 0.0, 0.0]
    u[i] = 0.5 * sign
    v_cmd = 0.5 * (cfg.valve_speed_mps[i] if sign > 0 else cfg.valve_speed_retract_mps[i])
    for frac, blocked in ((0.9, True), (1.1, False)):
        gap = margin + frac * la * v_cmd
        lengths = list(K.ram_lengths(m, m.q_ref))
        lengths[i] = c.length_max_m - gap if sign > 0 else c.length_min_m + gap
        v, _, reasons = _call(cfg, m, tuple(u), lengths=tuple(lengths))
        assert (v[i] == 0.0) is blocked, (frac, v, reasons)
        assert (reasons != () and "stroke end margin" in str(reasons[0])) is blocked
    # a slow command, but the ram measured moving fast into the end (4× the commanded speed)
    u[i] = 0.1 * sign
    gap = margin + 0.9 * la * v_cmd
    lengths = list(K.ram_lengths(m, m.q_ref))
    lengths[i] = c.length_max_m - gap if sign > 0 else c.length_min_m + gap
    qd = [0.0, 0.0, 0.0]
    qd[i] = sign * 2.0 * v_cmd / arm
    v, _, reasons = _call(cfg, m, tuple(u), lengths=tuple(lengths))
    assert v[i] == u[i]  # commanded alone: it would not get there in time
    v, _, reasons = _call(cfg, m, tuple(u), lengths=tuple(lengths), qd=tuple(qd))
    assert v[i] == 0.0 and "stroke end margin" in str(reasons[0])


def test_watchdog_takes_precedence_over_invalid_inputs(cfg, m):
    """A frozen stream whose samples have already been invalidated upstream (NaN lengths) stops
    with the watchdog's reason, and a latched fault with the latch's."""
    _, st, _ = _call(cfg, m, (0.1, 0.1, 0.1), stamp=1.0, now=1.0)
    nan3 = (math.nan,) * 3
    v, st2, r = _call(cfg, m, (0.1, 0.1, 0.1), lengths=nan3, state=st, stamp=1.0, now=1.0 + cfg.watchdog_s + 0.01)
    assert v == (0.0, 0.0, 0.0) and str(r[0]).startswith("safe stop: watchdog") and st2.stopped
    v, st3, r = _call(cfg, m, (0.1, 0.1, 0.1), lengths=nan3, state=st, stamp=1.0, now=1.0 + 0.01)
    assert v == (0.0, 0.0, 0.0) and texts(r) == ("safe stop: NaN or infinite input",) and st3.stopped
    v, st4, r = _call(cfg, m, (0.1, 0.1, 0.1), state=st, stamp=1.0, now=2.0, faults=("pressure_sensor",))
    assert str(r[0]).startswith("safe stop (latched)") and st4.stopped and st4.latched


def test_stopped_flag_says_whether_the_command_was_a_safe_stop(cfg, m):
    _, st, r = _call(cfg, m, (0.1, 0.1, 0.1))
    assert not st.stopped and r == ()
    lengths = list(K.ram_lengths(m, m.q_ref))
    lengths[1] = m.cylinders[1].length_max_m - 0.001
    v, st, r = _call(cfg, m, (0.0, 0.5, 0.0), lengths=tuple(lengths))  # an intervention, not a stop
    assert v == (0.0, 0.0, 0.0) and r and not st.stopped
    _, st, _ = _call(cfg, m, (0.1, 0.1, 0.1), faults=("length_sensor",))
    assert st.stopped and not reset(st).stopped


# -- a reference implementation of rules 2–4, written from the module docstring in vector form,
#    against which the supervisor is checked on seeded random inputs


def _reference(cfg, m, u, q, qd, lengths, tool):
    """Rules 2–4 of `controller.safety` from the docstring, with numpy and the public kinematics
    (`K.jacobian`, `K.moment_arms`): the expected valve commands."""
    v = np.clip(np.asarray(u, float), -1.0, 1.0)
    arm = np.asarray(K.moment_arms(m, q))
    qd = np.asarray(qd, float)
    la = cfg.lookahead_s
    v_ext, v_ret = np.asarray(cfg.valve_speed_mps), np.asarray(cfg.valve_speed_retract_mps)
    lo = np.asarray(lengths) - np.asarray(cfg.length_min_m)
    hi = np.asarray(cfg.length_max_m) - np.asarray(lengths)
    ld = arm * qd
    margin = np.asarray(cfg.stroke_margin_m)
    into_max = (v > 0) & (hi - la * np.maximum(v * v_ext, ld) <= margin)
    into_min = (v < 0) & (lo + la * np.minimum(v * v_ret, ld) <= margin)
    v[into_max | into_min] = 0.0
    speed_at_full = np.where(v >= 0, v_ext, v_ret)
    qd_pred = v * speed_at_full / arm
    speed = np.abs(qd_pred)
    same_way = (v != 0) & (qd * qd_pred > 0)
    speed[same_way] = np.maximum(speed[same_way], np.abs(qd[same_way]))
    lim = np.asarray(cfg.joint_speed_max_radps)
    over = speed > lim
    factor = float(np.min(lim[over] / speed[over])) if over.any() else 1.0
    v, qd_pred = v * factor, qd_pred * factor
    jac = np.asarray(K.jacobian(m, q))[:2]  # d(x, y)/dq
    contrib = jac * qd_pred  # column i: joint i's share of the tool velocity
    x, y = tool
    meas = jac * qd

    def through(row: int, sign: float) -> float:
        """Towards the fence: the sum of the contributions that drive through it, commanded or
        measured, whichever is faster."""
        c, w = contrib[row], meas[row]
        return sign * max(np.sum(c[c * sign > 0]) * sign, np.sum(w[w * sign > 0]) * sign)

    crossed = (
        (y + la * through(1, -1.0) <= cfg.floor_y_m, contrib[1], -1.0),
        (x + la * through(0, -1.0) <= cfg.wall_x_min_m, contrib[0], -1.0),
        (x + la * through(0, 1.0) >= cfg.wall_x_max_m, contrib[0], 1.0),
    )
    for hit, comp, outward in crossed:
        if hit:
            v[(v != 0) & (comp * outward > 0)] = 0.0
    return v


def test_supervisor_agrees_with_the_reference_on_random_inputs(m):
    """2000 seeded cases: poses over the joint range, valves in ±1.3, measured joint rates
    around the limits, rams near either stroke end, fences within the look-ahead of the tool.
    The supervisor (with and without the tick's pose record) gives the reference's commands,
    and at least a tenth of the cases exercise each rule."""
    from kinematics.fused import pose_terms

    rng = np.random.default_rng(2026)
    terms = pose_terms(m)
    hits = {"stroke": 0, "speed": 0, "floor": 0, "wall_min": 0, "wall_max": 0}
    base = SafetyConfig.for_machine(m)
    for _ in range(2000):
        q = tuple(rng.uniform(lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo)) for lo, hi in zip(m.q_min, m.q_max))
        u = tuple(rng.uniform(-1.3, 1.3, 3))
        qd = tuple(rng.uniform(-1.5, 1.5) * lim for lim in base.joint_speed_max_radps)
        lengths = list(K.ram_lengths(m, q))
        for i in rng.choice(3, size=rng.integers(0, 3), replace=False):
            c = m.cylinders[i]
            gap = rng.uniform(0.0, 0.15)
            lengths[i] = c.length_max_m - gap if rng.random() < 0.5 else c.length_min_m + gap
        x, y = fk_jac(m.linkage, *q)[:2]
        d = rng.uniform(-0.05, 0.3, 3)
        wall = rng.random()  # one wall at a time: either may be crossed already (d < 0)
        cfg = SafetyConfig.for_machine(
            m, floor_y_m=y - d[0] if rng.random() < 0.6 else -math.inf,
            wall_x_min_m=x - d[1] if wall < 0.4 else -math.inf,
            wall_x_max_m=x + d[2] if wall > 0.6 else math.inf,
        )
        want = _reference(cfg, m, u, q, qd, tuple(lengths), (x, y))
        for record in (None, terms(*q)):
            (got, reasons), st = supervise(cfg, SafetyState(), u, q, qd, tuple(lengths), (x, y), 1.0, 1.0, (), record)
            assert not st.stopped
            assert_close(got, want, rtol=1e-9, atol=1e-12, what=f"q={q} u={u} qd={qd} L={lengths}")
            assert all(r.kind in REASON_KINDS for r in reasons), reasons
        wall_key = "wall_min" if cfg.wall_x_min_m > -math.inf else "wall_max"
        for key, word in (("stroke", "stroke end"), ("speed", "joint speed"), ("floor", "e-fence floor"), (wall_key, "e-fence wall")):
            if any(word in str(r) for r in reasons):
                hits[key] += 1
    assert min(hits.values()) >= 100, hits


def test_valve_commands_are_clipped_component_by_component(m):
    cfg = SafetyConfig.for_machine(m, joint_speed_max_radps=(10.0, 10.0, 10.0))
    for i in range(3):
        for big in (1.5, -1.5):
            u = [0.1, 0.1, 0.1]
            u[i] = big
            v, _, r = _call(cfg, m, tuple(u))
            want = [0.1, 0.1, 0.1]
            want[i] = math.copysign(1.0, big)
            assert v == tuple(want) and texts(r) == ("valve command clipped to [-1, 1]",)


def test_reason_texts(m):
    """What an operator reads: the exact texts of the latch, the watchdog and the stroke margins."""
    cfg = SafetyConfig.for_machine(m, lookahead_s=0.0)
    _, st, r = _call(cfg, m, (0.1, 0.1, 0.1), faults=("pressure_sensor", "length_sensor"))
    assert texts(r) == ("safe stop (latched): fault pressure_sensor, length_sensor",)
    assert texts(st.latch_reasons) == ("pressure_sensor", "length_sensor")
    _, st, _ = _call(cfg, m, (0.1, 0.1, 0.1), stamp=1.0, now=1.0)
    _, _, r = _call(cfg, m, (0.1, 0.1, 0.1), state=st, stamp=1.0, now=1.5)
    assert texts(r) == ("safe stop: watchdog (no fresh measurement for 500.0 ms > 50.0 ms)",)
    _, _, r = _call(cfg, m, (0.1, 0.1, 0.1), stamp=math.nan, now=1.0)  # nothing fresh ever
    assert texts(r) == ("safe stop: watchdog (no fresh measurement for inf ms > 50.0 ms)",)
    lengths = list(K.ram_lengths(m, m.q_ref))
    lengths[0] = m.cylinders[0].length_max_m - 0.0155
    lengths[2] = m.cylinders[2].length_min_m + 0.0125
    _, _, r = _call(cfg, m, (0.2, 0.0, -0.2), lengths=tuple(lengths))
    assert texts(r) == ("boom: stroke end margin (15.5 mm to length_max)", "bucket: stroke end margin (12.5 mm to length_min)")
    cfg = SafetyConfig.for_machine(m, stroke_margin_m=(0.2, 0.2, 0.2), lookahead_s=0.0)
    lengths = list(K.ram_lengths(m, m.q_ref))
    lengths[1] = m.cylinders[1].length_min_m + 0.1005
    _, _, r = _call(cfg, m, (0.0, -0.2, 0.0), lengths=tuple(lengths))
    assert texts(r) == ("stick: stroke end margin (100.5 mm to length_min)",)
    lengths[1] = m.cylinders[1].length_max_m - 0.1005
    _, _, r = _call(cfg, m, (0.0, 0.2, 0.0), lengths=tuple(lengths))
    assert texts(r) == ("stick: stroke end margin (100.5 mm to length_max)",)
    # the fences name themselves and where the tool is
    x, y = fk_jac(m.linkage, *m.q_ref)[:2]
    for kw, text in (
        ({"floor_y_m": 0.5}, f"e-fence floor (y = {y:.3f} m, floor 0.500 m)"),
        ({"wall_x_min_m": 8.25}, f"e-fence wall (x = {x:.3f} m, wall 8.250 m)"),
        ({"wall_x_max_m": 1.5}, f"e-fence wall (x = {x:.3f} m, wall 1.500 m)"),
    ):
        c = SafetyConfig.for_machine(m, **kw)
        said = [texts(r) for r in (_call(c, m, u)[2] for u in ((0.3, 0.0, 0.0), (-0.3, 0.0, 0.0))) if r]
        assert said == [(f"boom: {text}: motion through it stopped",)], said


def test_limits_are_inclusive_at_exact_boundaries(m):
    """At the boundary itself (values exact in binary, no look-ahead) the rule acts: a ram exactly
    at its margin, a tool exactly on the floor or a wall, a stamp exactly ``watchdog_s`` old
    does not yet trip the watchdog (it trips past it)."""
    lk = m.linkage
    q = m.q_ref
    x, y = fk_jac(lk, *q)[:2]
    # ram lengths of exact binary values and margins of exact binary values
    cfg = SafetyConfig(lk, (1.0, 1.0, 1.0), (2.0, 2.0, 2.0), stroke_margin_m=(0.25, 0.25, 0.25), lookahead_s=0.0, watchdog_s=0.25)
    for lengths, u in (((1.75, 1.5, 1.5), (0.1, 0.0, 0.0)), ((1.25, 1.5, 1.5), (-0.1, 0.0, 0.0))):
        (v, r), _ = supervise(cfg, SafetyState(), u, q, (0.0, 0.0, 0.0), lengths, (x, y), 1.0, 1.0)
        assert v == (0.0, 0.0, 0.0) and r and "stroke end margin" in str(r[0])
    # the same rams a hair outside the margin pass
    (v, r), _ = supervise(cfg, SafetyState(), (0.1, 0.0, 0.0), q, (0.0, 0.0, 0.0), (1.74, 1.5, 1.5), (x, y), 1.0, 1.0)
    assert v == (0.1, 0.0, 0.0) and r == ()
    # a ram inside its margin with its valve closed: nothing to say
    (v, r), _ = supervise(cfg, SafetyState(), (0.0, 0.1, 0.0), q, (0.0, 0.0, 0.0), (1.9, 1.5, 1.1), (x, y), 1.0, 1.0)
    assert r == () and v == (0.0, 0.1, 0.0)
    # watchdog: exactly watchdog_s old passes, past it stops
    _, st = supervise(cfg, SafetyState(), (0.1, 0.0, 0.0), q, (0.0, 0.0, 0.0), (1.5,) * 3, (x, y), 1.0, 1.0)
    (v, r), _ = supervise(cfg, st, (0.1, 0.0, 0.0), q, (0.0, 0.0, 0.0), (1.5,) * 3, (x, y), 1.0, 1.25)
    assert v == (0.1, 0.0, 0.0) and r == ()
    (v, r), _ = supervise(cfg, st, (0.1, 0.0, 0.0), q, (0.0, 0.0, 0.0), (1.5,) * 3, (x, y), 1.0, 1.375)
    assert v == (0.0, 0.0, 0.0) and str(r[0]).startswith("safe stop: watchdog")
    # fences: the tool exactly on the floor / a wall, driven through it
    for i in range(3):
        for valve in (0.3, -0.3):
            xd, yd = _tool_rates(m, q, i, valve, SafetyConfig.for_machine(m))
            u = [0.0, 0.0, 0.0]
            u[i] = valve
            for kw, through in (({"floor_y_m": y}, yd < 0), ({"wall_x_min_m": x}, xd < 0), ({"wall_x_max_m": x}, xd > 0)):
                c = SafetyConfig.for_machine(m, lookahead_s=0.0, **kw)
                v, _, r = _call(c, m, tuple(u))
                assert (v == (0.0, 0.0, 0.0)) is bool(through), (kw, i, valve, v, r)
    with pytest.raises(ValueError, match="wall_x_max_m"):
        SafetyConfig.for_machine(m, wall_x_min_m=3.0, wall_x_max_m=3.0)


def test_joint_speed_uses_the_measured_rate_only_where_the_command_drives_that_way(m):
    """A joint turning fast with its own valve closed does not scale the other valves; a joint
    commanded at full valve and measured faster than predicted in that direction does."""
    cfg = SafetyConfig.for_machine(m)
    lim = cfg.joint_speed_max_radps
    v, _, r = _call(cfg, m, (0.0, 0.1, 0.1), qd=(3.0 * lim[0], 0.0, 0.0))
    assert v == (0.0, 0.1, 0.1) and r == ()
    arm = K.moment_arms(m, m.q_ref)[2]
    pred = 1.0 * cfg.valve_speed_mps[2] / arm
    cfg2 = SafetyConfig.for_machine(m, joint_speed_max_radps=(lim[0], lim[1], 1.2 * abs(pred)))
    v, _, r = _call(cfg2, m, (0.0, 0.0, 1.0), qd=(0.0, 0.0, 2.4 * pred))
    assert v[2] == pytest.approx(0.5) and str(r[0]).startswith("bucket: joint speed limit")


def test_degenerate_moment_arm_predicts_no_joint_speed(m):
    """A pose record whose moment arm is 0 or NaN (a dead centre of a linkage) predicts no joint
    speed from that valve instead of dividing by it."""
    from kinematics.fused import pose_terms

    terms = pose_terms(m)(*m.q_ref)
    cfg = SafetyConfig.for_machine(m, joint_speed_max_radps=(0.01, 10.0, 10.0))
    x, y = terms.x_m, terms.y_m
    for bad in (0.0, math.nan):
        g = terms._replace(arm1_m=bad)
        for qd in ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)):  # measured fast, too: no prediction to compare with
            (v, r), st = supervise(cfg, SafetyState(), (0.5, 0.0, 0.0), m.q_ref, qd, K.ram_lengths(m, m.q_ref), (x, y), 1.0, 1.0, (), g)
            assert v == (0.5, 0.0, 0.0) and r == () and not st.stopped
        # on the floor: a valve that moves no joint (no predicted contribution) is let through
        on_floor = SafetyConfig.for_machine(m, floor_y_m=y + 0.01)
        (v, r), _ = supervise(on_floor, SafetyState(), (0.5, 0.0, 0.0), m.q_ref, (0.0, 0.0, 0.0), K.ram_lengths(m, m.q_ref), (x, y), 1.0, 1.0, (), g)
        assert v == (0.5, 0.0, 0.0) and r == ()


def test_scaled_commands_are_what_the_fence_predicts_with(m):
    """After joint-speed scaling the e-fence predicts with the scaled speeds: a floor the unscaled
    command would reach within the look-ahead but the scaled one would not lets it through."""
    q = m.q_ref
    base = SafetyConfig.for_machine(m)
    xd, yd = _tool_rates(m, q, 0, -1.0, base)  # boom down at full valve
    assert yd < 0
    qd_full = abs(-1.0 * base.valve_speed_retract_mps[0] / K.moment_arms(m, q)[0])
    lim = 0.25 * qd_full  # scales the command by 0.25
    y = fk_jac(m.linkage, *q)[1]
    cfg = SafetyConfig.for_machine(m, joint_speed_max_radps=(lim, 10.0, 10.0), floor_y_m=y + 0.5 * base.lookahead_s * yd)
    v, _, r = _call(cfg, m, (-1.0, 0.0, 0.0))
    assert v[0] == pytest.approx(-0.25) and len(r) == 1 and "joint speed" in str(r[0])


def test_reset_keeps_the_watchdog_memory(cfg, m):
    _, st, _ = _call(cfg, m, (0.1, 0.1, 0.1), stamp=1.0, now=1.0, faults=("length_sensor",))
    assert st.latched and st.last_stamp_s == 1.0 and st.fresh_at_s == 1.0
    assert reset(st) == SafetyState(False, (), 1.0, 1.0, False)
    # the stamp is still the one seen at 1.0: 60 ms later it is stale for the watchdog
    v, _, r = _call(cfg, m, (0.1, 0.1, 0.1), state=reset(st), stamp=1.0, now=1.06)
    assert v == (0.0, 0.0, 0.0) and str(r[0]).startswith("safe stop: watchdog")


def test_a_stop_keeps_counting_the_watchdog(cfg, m):
    """The stamp memory advances on ticks that stop for another reason too: a stamp seen while
    the inputs were invalid is not fresh again 60 ms later."""
    nan3 = (math.nan,) * 3
    _, st, r = _call(cfg, m, (0.1, 0.1, 0.1), lengths=nan3, stamp=1.0, now=1.0)
    assert texts(r) == ("safe stop: NaN or infinite input",) and st.last_stamp_s == 1.0 and st.fresh_at_s == 1.0
    assert st == SafetyState(False, (), 1.0, 1.0, True)
    v, st, r = _call(cfg, m, (0.1, 0.1, 0.1), state=st, stamp=1.0, now=1.06)
    assert v == (0.0, 0.0, 0.0) and str(r[0]).startswith("safe stop: watchdog")


def test_healthy_tick_state(cfg, m):
    _, st, _ = _call(cfg, m, (0.1, 0.1, 0.1), stamp=2.0, now=2.5)
    assert st == SafetyState(False, (), 2.0, 2.5, False)
    assert st.latched is False and st.stopped is False


@pytest.mark.parametrize("where", ["stamp", "now"])
def test_a_nan_time_after_fresh_samples_is_an_invalid_input(cfg, m, where):
    _, st, _ = _call(cfg, m, (0.1, 0.1, 0.1), stamp=1.0, now=1.0)
    kw = {"stamp": math.nan, "now": 1.01} if where == "stamp" else {"stamp": 1.01, "now": math.nan}
    v, _, r = _call(cfg, m, (0.1, 0.1, 0.1), state=st, **kw)
    assert v == (0.0, 0.0, 0.0) and texts(r) == ("safe stop: NaN or infinite input",)


def test_a_supervisor_error_propagates(cfg, m):
    """Nothing in the supervisor catches everything: a bug (here a pose that is not a number
    sequence) raises out of ``step``."""
    state = SafetyState(False, (), 3.0, 3.5, False)
    with pytest.raises(TypeError):
        supervise(cfg, state, (0.1, 0.1, 0.1), None, (), (), (), "x", 1.0)  # type: ignore[arg-type]


def test_config_validation_names_the_field(m):
    lk = m.linkage
    lo, hi = (1.0, 1.0, 1.0), (2.0, 2.0, 2.0)
    for f in ("stroke_margin_m", "valve_speed_mps", "valve_speed_retract_mps", "joint_speed_max_radps"):
        for bad in ((0.1, 0.1), (0.1, -0.1, 0.1), (0.1, math.inf, 0.1), (0.1, math.nan, 0.1)):
            with pytest.raises(ValueError, match=f"^{f}: expected 3 finite values >= 0"):
                SafetyConfig(lk, lo, hi, **{f: bad})
        SafetyConfig(lk, lo, hi, **{f: (0.0, 0.0, 0.0)})  # zero is allowed
    for f in ("lookahead_s", "watchdog_s"):
        for bad in (-0.1, math.inf, math.nan):
            with pytest.raises(ValueError, match=f"^{f}: must be a finite number >= 0"):
                SafetyConfig(lk, lo, hi, **{f: bad})
        SafetyConfig(lk, lo, hi, **{f: 0.0})
    for f in ("floor_y_m", "wall_x_min_m", "wall_x_max_m"):
        with pytest.raises(ValueError, match=f"^{f}: must not be NaN"):
            SafetyConfig(lk, lo, hi, **{f: math.nan})
    for name in ("joint_speed_frac", "stroke_margin_frac"):
        for bad in (0.0, -1.0, math.inf, True, "0.3"):
            with pytest.raises(ValueError, match=f"^{name}: must be a finite number > 0"):
                SafetyConfig.for_machine(m, **{name: bad})


def test_a_vanishing_moment_arm_asks_for_the_limits(m, monkeypatch):
    import controller.safety as S

    monkeypatch.setattr(S, "moment_arm_linkage", lambda lk, i, q: 0.0 if i == 1 else 1.0)
    with pytest.raises(ValueError, match="^joint_speed_max_radps: the stick moment arm vanishes"):
        SafetyConfig.for_machine(m)


def test_every_intervention_is_a_typed_reason(m):
    """Each rule says what it did as a `Reason` whose fields a program can read (where, kind,
    detail), beside the text for people: the latch, the watchdog, invalid inputs, clipping,
    the stroke margins, the joint-speed limit and each fence."""
    cfg = SafetyConfig.for_machine(m, lookahead_s=0.0)
    fields = lambda rs: [(r.where, r.kind, r.detail) for r in rs]  # noqa: E731
    _, _, r = _call(cfg, m, (0.1, 0.1, 0.1), faults=("pressure_sensor", "length_sensor"))
    assert fields(r) == [("safe stop (latched)", "fault", "pressure_sensor, length_sensor")]
    _, st, _ = _call(cfg, m, (0.1, 0.1, 0.1), stamp=1.0, now=1.0)
    _, _, r = _call(cfg, m, (0.1, 0.1, 0.1), state=st, stamp=1.0, now=1.5)
    assert fields(r) == [("safe stop", "watchdog", "no fresh measurement for 500.0 ms > 50.0 ms")]
    _, _, r = _call(cfg, m, (math.nan, 0.1, 0.1))
    assert fields(r) == [("safe stop", "invalid_input", "")]
    _, _, r = _call(cfg, m, (1.5, 0.0, 0.0))
    assert fields(r)[0] == ("supervisor", "clipped", "")
    lengths = list(K.ram_lengths(m, m.q_ref))
    lengths[0] = m.cylinders[0].length_max_m - 0.0155
    _, _, r = _call(cfg, m, (0.1, 0.0, 0.0), lengths=tuple(lengths))
    assert fields(r) == [("boom", "stroke_end_margin", "15.5 mm to length_max")]
    lengths[0] = m.cylinders[0].length_min_m + 0.0155
    _, _, r = _call(cfg, m, (-0.1, 0.0, 0.0), lengths=tuple(lengths))
    assert fields(r) == [("boom", "stroke_end_margin", "15.5 mm to length_min")]
    slow = SafetyConfig.for_machine(m, lookahead_s=0.0, joint_speed_max_radps=(0.01, 10.0, 10.0))
    _, _, r = _call(slow, m, (0.5, 0.0, 0.0))
    assert fields(r) == [("boom", "joint_speed_limit", "0.010 rad/s")]
    assert re.fullmatch(r"boom: joint speed limit \(0\.010 rad/s\), commands scaled by 0\.\d{3}", str(r[0])), str(r[0])
    x, y = fk_jac(m.linkage, *m.q_ref)[:2]
    for kw, u, kind, detail in (
        ({"floor_y_m": y + 0.5}, (-0.3, 0.0, 0.0), "e_fence_floor", f"y = {y:.3f} m, floor {y + 0.5:.3f} m"),
        ({"wall_x_min_m": x + 0.5}, None, "e_fence_wall", f"x = {x:.3f} m, wall {x + 0.5:.3f} m"),
        ({"wall_x_max_m": x - 0.5}, None, "e_fence_wall", f"x = {x:.3f} m, wall {x - 0.5:.3f} m"),
    ):
        fenced = SafetyConfig.for_machine(m, lookahead_s=0.0, **kw)
        said = [fields(_call(fenced, m, uu)[2]) for uu in ((u,) if u else ((0.3, 0.0, 0.0), (-0.3, 0.0, 0.0)))]
        hits = [f for f in said if f]
        assert hits and all(len(f) == 1 and f[0][1:] == (kind, detail) and f[0][0] in NAMES for f in hits), (kw, said)
