"""Safety supervisor: one test per rule, pass-through, latching, no-raise."""

from __future__ import annotations

import math

import numpy as np
import pytest

import kinematics as K
from controller.safety import JOINT_SPEED_FRAC, STROKE_MARGIN_FRAC, SafetyConfig, SafetyState, reset, supervise
from controller.servo import nominal_flows
from kinematics.geometry import fk_jac, moment_arm_linkage
from conftest import MACHINES, assert_close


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
    return supervise(cfg, state or SafetyState(), u, q, qd, lengths, tool, stamp, now, faults)


def test_healthy_command_passes_unchanged(cfg, m):
    u = (0.3, -0.4, 0.2)
    v, st, reasons = _call(cfg, m, u)
    assert v == u and reasons == () and not st.latched


def test_stroke_end_margin_blocks_only_motion_into_it(cfg, m):
    lengths = list(K.ram_lengths(m, m.q_ref))
    lengths[1] = m.cylinders[1].length_max_m - 0.0021
    v, _, reasons = _call(cfg, m, (0.2, 0.5, 0.2), lengths=tuple(lengths))
    assert v == (0.2, 0.0, 0.2)
    assert reasons == ("stick: stroke end margin (2.1 mm to length_max)",)
    v, _, reasons = _call(cfg, m, (0.2, -0.3, 0.2), lengths=tuple(lengths))  # back out: allowed
    assert v == (0.2, -0.3, 0.2) and reasons == ()
    lengths[2] = m.cylinders[2].length_min_m + 0.001
    v, _, reasons = _call(cfg, m, (0.0, 0.0, -0.3), lengths=tuple(lengths))
    assert v == (0.0, 0.0, 0.0) and "bucket: stroke end margin (1.0 mm to length_min)" in reasons


def test_joint_speed_limit_scales_all_valves(m):
    cfg = SafetyConfig.for_machine(m, joint_speed_max_radps=(0.05, 0.8, 1.5))
    u = (1.0, 0.2, -0.1)
    v, _, reasons = _call(cfg, m, u)
    arm = K.moment_arms(m, m.q_ref)[0]
    f = 0.05 / (1.0 * cfg.valve_speed_mps[0] / abs(arm))
    assert v == pytest.approx(tuple(x * f for x in u), rel=1e-12)
    assert len(reasons) == 1 and reasons[0].startswith("boom: joint speed limit")
    # a measured overspeed in the commanded direction scales too
    cfg2 = SafetyConfig.for_machine(m)
    qd_pred1 = 0.1 * cfg2.valve_speed_mps[1] / K.moment_arms(m, m.q_ref)[1]
    lim1 = cfg2.joint_speed_max_radps[1]
    v, _, reasons = _call(cfg2, m, (0.0, 0.1, 0.0), qd=(0.0, math.copysign(2.0 * lim1, qd_pred1), 0.0))
    assert v[1] == pytest.approx(0.1 * 0.5) and reasons[0].startswith("stick: joint speed limit")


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
    assert v[1] == pytest.approx(-0.5 * lim / ret) and reasons[0].startswith("stick: joint speed limit")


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
    assert v == (0.0, 0.0, 0.0) and "e-fence floor" in reasons[0]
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
    assert v == (0.0, 0.0, 0.0) and "e-fence wall" in reasons[0]
    v, _, reasons = _call(cfg, m, (0.0, -u_in, 0.0))
    assert v == (0.0, -u_in, 0.0) and reasons == ()


def test_watchdog_on_stale_stamp(cfg, m):
    _, st, _ = _call(cfg, m, (0.1, 0.1, 0.1), stamp=1.0, now=1.0)
    v, st, r = _call(cfg, m, (0.1, 0.1, 0.1), state=st, stamp=1.0, now=1.04)
    assert v == (0.1, 0.1, 0.1) and r == ()
    v, st, r = _call(cfg, m, (0.1, 0.1, 0.1), state=st, stamp=1.0, now=1.06)
    assert v == (0.0, 0.0, 0.0) and r[0].startswith("safe stop: watchdog")
    v, st, r = _call(cfg, m, (0.1, 0.1, 0.1), state=st, stamp=1.06, now=1.07)  # fresh again: resumes
    assert v == (0.1, 0.1, 0.1)


def test_fault_safe_stop_is_latched_until_reset(cfg, m):
    v, st, r = _call(cfg, m, (0.1, 0.1, 0.1), faults=("length_sensor",))
    assert v == (0.0, 0.0, 0.0) and st.latched and "length_sensor" in r[0]
    v, st, r = _call(cfg, m, (0.1, 0.1, 0.1), state=st, stamp=1.01, now=1.01)  # fault gone: still stopped
    assert v == (0.0, 0.0, 0.0) and "latched" in r[0]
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
    assert v == (0.0, 0.0, 0.0) and r and r[0].startswith("safe stop")


def test_garbage_never_raises(cfg, m):
    v, st, r = supervise(cfg, SafetyState(), (0.1,), None, (), (), (), "x", 1.0)  # type: ignore[arg-type]
    assert v == (0.0, 0.0, 0.0) and r[0].startswith("safe stop")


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
                    assert v == (0.0, 0.0, 0.0) and reasons and "e-fence" in reasons[0], (fence, joint, valve, reasons)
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
    assert v == (0.0, 0.0, 0.0) and "e-fence floor" in reasons[0]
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
        assert (reasons != () and "stroke end margin" in reasons[0]) is blocked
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
    assert v[i] == 0.0 and "stroke end margin" in reasons[0]


def test_watchdog_takes_precedence_over_invalid_inputs(cfg, m):
    """A frozen stream whose samples have already been invalidated upstream (NaN lengths) stops
    with the watchdog's reason, and a latched fault with the latch's."""
    _, st, _ = _call(cfg, m, (0.1, 0.1, 0.1), stamp=1.0, now=1.0)
    nan3 = (math.nan,) * 3
    v, st2, r = _call(cfg, m, (0.1, 0.1, 0.1), lengths=nan3, state=st, stamp=1.0, now=1.0 + cfg.watchdog_s + 0.01)
    assert v == (0.0, 0.0, 0.0) and r[0].startswith("safe stop: watchdog") and st2.stopped
    v, st3, r = _call(cfg, m, (0.1, 0.1, 0.1), lengths=nan3, state=st, stamp=1.0, now=1.0 + 0.01)
    assert v == (0.0, 0.0, 0.0) and r == ("safe stop: NaN or infinite input",) and st3.stopped
    v, st4, r = _call(cfg, m, (0.1, 0.1, 0.1), state=st, stamp=1.0, now=2.0, faults=("pressure_sensor",))
    assert r[0].startswith("safe stop (latched)") and st4.stopped and st4.latched


def test_stopped_flag_says_whether_the_command_was_a_safe_stop(cfg, m):
    _, st, r = _call(cfg, m, (0.1, 0.1, 0.1))
    assert not st.stopped and r == ()
    lengths = list(K.ram_lengths(m, m.q_ref))
    lengths[1] = m.cylinders[1].length_max_m - 0.001
    v, st, r = _call(cfg, m, (0.0, 0.5, 0.0), lengths=tuple(lengths))  # an intervention, not a stop
    assert v == (0.0, 0.0, 0.0) and r and not st.stopped
    _, st, _ = _call(cfg, m, (0.1, 0.1, 0.1), faults=("length_sensor",))
    assert st.stopped and not reset(st).stopped
