"""Servo loops: design margins, closed-loop tracking on the nominal plant, difference equation."""

from __future__ import annotations

import math
import warnings
from collections import deque

import numpy as np
import pytest

import kinematics as K
from controller.servo import (
    CylinderModel,
    ServoState,
    compensator_tf,
    cylinder_models,
    dead_band_inverse,
    design_servo,
    initial_state,
    loop_step,
    plant_tf,
    servo_step,
)
from conftest import assert_close

TS = 0.01  # 100 Hz control


@pytest.fixture(scope="module")
def models():
    return cylinder_models(K.shipped_machine("default"))


@pytest.fixture(scope="module")
def gains(models):
    return design_servo(models, TS)


def test_design_meets_margins_discrete_and_continuous(gains, models):
    import control as ct

    for lg, mdl in zip(gains.loops, models):
        assert lg.phase_margin_deg >= 45.0 and lg.gain_margin_db >= 6.0
        c = compensator_tf(lg.kp, lg.ti_s, lg.lead_alpha, lg.lead_t_s)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gm, pm, sm, _, wcp, _ = ct.stability_margins(ct.c2d(c, TS, "tustin") * ct.c2d(plant_tf(mdl), TS, "zoh"))
            gmc, pmc, _, _ = ct.margin(c * plant_tf(mdl, pade_order=5))
        assert pm >= 45.0 and 20 * math.log10(gm) >= 6.0, (lg.name, pm, gm)
        assert pmc >= 45.0 and 20 * math.log10(gmc) >= 6.0, (lg.name, pmc, gmc)
        # sensitivity peak bound of the design (the soil's disturbances are amplified by M_s)
        assert 1.0 / sm <= 1.6 and lg.sensitivity_peak <= 1.6
        assert_close(1.0 / sm, lg.sensitivity_peak, rtol=1e-6, what="M_s")
        assert 2.0 <= wcp <= 10.0  # crossover, rad/s
        assert_close(wcp, lg.crossover_radps, rtol=1e-6)


def test_difference_equation_equals_forced_response(gains):
    import control as ct

    lg = gains.loops[1]
    c = ct.c2d(compensator_tf(lg.kp, lg.ti_s, lg.lead_alpha, lg.lead_t_s), TS, "tustin")
    n = 300
    t = np.arange(n) * TS
    e = 0.01 * np.sin(2.0 * t) + 0.004 * np.sign(np.sin(7.0 * t))  # small: no saturation
    st = ServoState()
    out = []
    for k in range(n):
        _, st = loop_step(lg, st, float(e[k]), 0.0, 0.0)
        out.append(st.v_fb)
    ref = ct.forced_response(c, T=t, U=e).outputs
    assert_close(out, ref, rtol=1e-9, atol=1e-12, what="difference equation vs forced_response")


def _simulate(lg, mdl, l_ref, ld_ref, t_end, l0, dt=0.001):
    """Nominal plant: dead band → v_max·u_eff → lag τ → delay T_d → ∫; controller every TS."""
    n_delay = int(round(mdl.delay_s / dt))
    buf = deque([0.0] * n_delay)
    v_lag, length = 0.0, l0
    st, u = ServoState(), 0.0
    per = int(round(TS / dt))
    ts, ls, refs = [], [], []
    for k in range(int(round(t_end / dt))):
        t = k * dt
        if k % per == 0:
            u, st = loop_step(lg, st, l_ref(t), ld_ref(t), length)
        a = abs(u)
        u_eff = 0.0 if a <= mdl.dead_band else math.copysign((a - mdl.dead_band) / (1 - mdl.dead_band), u)
        v_cmd = u_eff * (mdl.v_max_extend_mps if u_eff >= 0 else mdl.v_max_retract_mps)
        v_lag += dt / mdl.lag_s * (v_cmd - v_lag)
        buf.append(v_lag)
        length += dt * buf.popleft()
        ts.append(t + dt)
        ls.append(length)
        refs.append(l_ref(t + dt))
    return np.array(ts), np.array(ls), np.array(refs)


def test_ramp_tracking_steady_error(gains, models):
    lg, mdl = gains.loops[1], models[1]  # stick
    v = 0.2  # m/s, a drag-like ram rate, starting as a velocity step at t = 0
    t, length, ref = _simulate(lg, mdl, lambda t: 3.0 + v * t, lambda t: v, 12.0, 3.0)
    err = np.abs(ref - length)
    # stated: ≤ 3.5 mm after 1 s, ≤ 1 mm after 7 s, steady error → 0 (≤ 0.1 mm at 12 s);
    # measured 3.44 mm, 1 mm at 6.66 s, 0.055 mm (the M_s-bounded design's slow integrator,
    # T_i = 8/ω_c = 2.6 s). Without feed-forward the lag + delay alone would cost
    # v·(τ + T_d) = 40 mm.
    assert err[t > 1.0].max() < 3.5e-3
    assert err[t > 7.0].max() < 1e-3
    assert err[-1] < 1e-4


def test_step_overshoot_and_settling(gains, models):
    lg, mdl = gains.loops[1], models[1]  # stick
    step = 0.05  # m
    t, length, ref = _simulate(lg, mdl, lambda t: 3.05, lambda t: 0.0, 10.0, 3.0)
    overshoot = (length.max() - 3.05) / step
    # stated: overshoot ≤ 10 % (measured 7.5 %), 90 % rise ≤ 0.55 s (0.50 s), within 1 mm
    # after 9.5 s (8.9 s: the PI zero at 1/T_i = 0.38 rad/s leaves a slow tail)
    assert overshoot < 0.10, overshoot
    assert t[np.argmax(length >= 3.0 + 0.9 * step)] < 0.55
    assert np.abs(length[t > 9.5] - 3.05).max() < 1e-3


def test_saturation_and_anti_windup(gains, models):
    lg, mdl = gains.loops[0], models[0]  # boom, slowest
    t, length, ref = _simulate(lg, mdl, lambda t: 3.0, lambda t: 0.0, 15.0, 2.2)
    overshoot = length.max() - 3.0
    assert overshoot < 0.02, overshoot  # a 0.8 m saturated move overshoots < 20 mm (16.7 mm)
    assert abs(length[-1] - 3.0) < 1e-3  # within 1 mm from 13.1 s


def test_dead_band_inverse():
    assert dead_band_inverse(0.0, 0.1) == 0.0
    assert_close(dead_band_inverse(1.0, 0.1), 1.0)
    assert_close(dead_band_inverse(-0.5, 0.1), -0.55)
    assert_close(dead_band_inverse(0.001, 0.1), 0.001 * (0.1 + 0.9 * 0.005) / 0.005)


def test_servo_step_never_raises_and_nan_gives_zero(gains):
    u, st = servo_step(gains, initial_state(), (3.0, math.nan, 2.5), (0.0, 0.0, math.inf), (3.0, 3.0, 2.5))
    assert u[1] == 0.0 and u[2] == 0.0
    assert all(type(x) is float for x in u)
    assert all(-1.0 <= x <= 1.0 for x in servo_step(gains, initial_state(), (9.0,) * 3, (5.0,) * 3, (0.0,) * 3)[0])


def test_feedforward_only_at_zero_error(gains, models):
    u, _ = servo_step(gains, initial_state(), (3.0, 3.0, 2.5), (0.1, -0.2, 0.05), (3.0, 3.0, 2.5))
    for ui, lg, ld in zip(u, gains.loops, (0.1, -0.2, 0.05)):
        vmax = lg.v_max_extend_mps if ld > 0 else lg.v_max_retract_mps
        assert_close(ui, dead_band_inverse(ld / vmax, lg.dead_band), rtol=1e-12)


def test_model_validation():
    with pytest.raises(ValueError, match="lag_s"):
        CylinderModel("x", 0.3, 0.6, lag_s=0.0)
    with pytest.raises(ValueError, match="control_period_s"):
        design_servo(cylinder_models(K.shipped_machine("default")), 0.0)


@pytest.mark.parametrize("period_s", [0.001, 0.002, 0.005])
def test_design_holds_at_short_control_periods(period_s):
    """Regression: with transfer functions the discretised loop lost its precision at 1 ms (the
    Padé-delayed plant's poles crowd z = 1) and no crossover passed; in state space the design
    finds about the same loop at every rate (ω_c 3.0–3.3 rad/s, M_s ≤ 1.6)."""
    import control as ct

    models = cylinder_models(K.default_machine())
    g = design_servo(models, period_s)
    for lg, mdl in zip(g.loops, models):
        assert 2.5 <= lg.crossover_radps <= 4.0 and lg.sensitivity_peak <= 1.6
        # the continuous loop, independent of the discretisation, agrees on the margins
        c = compensator_tf(lg.kp, lg.ti_s, lg.lead_alpha, lg.lead_t_s)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            gmc, pmc, _, _ = ct.margin(c * plant_tf(mdl, pade_order=5))
        assert pmc >= 45.0 and 20 * math.log10(gmc) >= 6.0
