"""Servo loops: design margins, closed-loop tracking on the nominal plant, difference equation."""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections import deque

import numpy as np
import pytest

import kinematics as K
from controller.loop import ControllerConfig
from controller.servo import (
    CylinderModel,
    ServoState,
    compensator_tf,
    cylinder_models,
    dead_band_inverse,
    design_servo,
    loop_step,
    plant_tf,
)
from conftest import assert_close
from controller.servo import init as servo_init
from controller.servo import step as servo_step

TS = 0.01  # 100 Hz control
V_RAMP = 0.2  # m/s, a drag-like ram rate (the default plan's stick runs at up to 0.33 m/s)
# Step overshoot allowed. The ramp's late error is the same figure times v·(τ + T_d) (see
# `test_ramp_tracking_steady_error`), so both tests hold the loop to this one number.
OVERSHOOT_MAX = 0.10

# The design these figures follow from (stick loop at 100 Hz): M_s ≤ 1.6 allows at most
# ω_c = 3.0 rad/s (without it the scan takes 4.6 rad/s at M_s = 1.88); the PI zero sits at
# 1/T_i = ω_c/8 = 0.38 rad/s and leaves the slowest closed-loop pair at ≈ 0.66 rad/s, which
# sets every settling time below.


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
        # crossover, rad/s: ≥ 2.5 as at every control period (below); the rise-time bound
        # (t_90 ≈ 1.57/ω_c) needs ≥ 2.85
        assert 2.5 <= wcp <= 10.0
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


@pytest.fixture(scope="module")
def ramp_run(gains, models):
    """The stick following a ramp that starts as a velocity step at t = 0: (t, L_ref − L)."""
    t, length, ref = _simulate(gains.loops[1], models[1], lambda t: 3.0 + V_RAMP * t, lambda t: V_RAMP, 12.0, 3.0)
    return t, ref - length


def test_ramp_tracking_steady_error(models, ramp_run):
    mdl = models[1]  # stick
    t, e = ramp_run
    err = np.abs(e)
    # With feed-forward the error is S(s)·(1 − sP(s))·v/s² → S(s)·v(τ + T_d)/s: the loop's
    # answer to a step of v(τ + T_d) = 40 mm (what the lag and the delay alone would cost). A
    # type-2 loop repays the first lobe (30 mm at 0.23 s) with an overshoot of equal area, so
    # after the first second the error is that overshoot: ≤ v(τ + T_d)·OVERSHOOT_MAX = 4.0 mm
    # (measured 3.44 mm at 2.9 s, the linear design's 8.7 %; in the step test the dead band's
    # residual zone hides part of it, 7.5 %). It decays with the slow pair: within 1 mm (2.5 %
    # of 40 mm) from 6.7 s ≈ 2.5·T_i (T_i = 8/ω_c = 2.6 s), 0.055 mm at 12 s.
    assert err[t > 1.0].max() < V_RAMP * (mdl.lag_s + mdl.delay_s) * OVERSHOOT_MAX
    assert err[t > 7.0].max() < 1e-3
    assert err[-1] < 1e-4
    # a corner of the dig path steps the ram rates like this (the default plan's stick by up
    # to 0.26 m/s); the path must not wait for the servo there: the first lobe (29.8 mm, set
    # by τ + T_d) stays below the error at which progress stops
    lag_stop_m = {f.name: f.default for f in dataclasses.fields(ControllerConfig)}["lag_stop_m"]
    assert err.max() < lag_stop_m


def test_ramp_follows_the_linear_design(gains, models, ramp_run):
    """The figures above are the design's, not the implementation's: the simulated loop (dead
    band and its inverse, the exact delay, a 1 ms plant, the controller every 10 ms) follows
    the ramp as the continuous loop C(s)·P(s) of the design predicts, e = S(1 − sP)·v/s²."""
    import control as ct

    lg, mdl = gains.loops[1], models[1]
    t, e = ramp_run
    c = compensator_tf(lg.kp, lg.ti_s, lg.lead_alpha, lg.lead_t_s)
    p = plant_tf(mdl, pade_order=5)
    s = ct.tf("s")
    tt = np.concatenate([[0.0], t])
    e_lin = V_RAMP * np.asarray(ct.step_response(ct.feedback(1, c * p) * (1 - s * p) / s, tt).outputs).ravel()[1:]
    # after the first second |ė| ≤ 9 mm/s: sampling and holding at 10 ms shift e by < 0.05 mm,
    # the Padé delay by less; 0.2 mm is 6 % of the overshoot the bound above is about
    # (measured 0.08 mm; 10 % more integrator gain gives 0.45 mm, 5 % more k_p 0.29 mm, a
    # valve dead band of 0.11 instead of the 0.10 the inverse assumes 1.0 mm)
    assert np.abs(e - e_lin)[t > 1.0].max() < 0.2e-3


def test_step_overshoot_and_settling(gains, models):
    lg, mdl = gains.loops[1], models[1]  # stick
    step = 0.05  # m
    t, length, ref = _simulate(lg, mdl, lambda t: 3.05, lambda t: 0.0, 10.0, 3.0)
    overshoot = (length.max() - 3.05) / step
    # stated: overshoot ≤ OVERSHOOT_MAX (measured 7.5 %). 90 % rise ≤ 0.55 s (0.50 s): for this
    # loop shape t_90 ≈ 1.57/ω_c (linear design: 0.52 s at 3.04 rad/s, 0.34 s at 4.6), so 0.55 s
    # asks for ω_c ≥ 2.85 rad/s; 0.4 s would need ω_c ≥ 3.9, which M_s ≤ 1.6 excludes.
    # Within 1 mm (2 % of the step) after 9.5 s (8.9 s): the linear design is there at 7.0 s
    # (the slow pair); below ≈ 2.4 mm the proportional action kp·e asks for less than the
    # dead-band inverse passes when retracting (its residual zone, 0.48 % of v_max = 4.4 mm/s),
    # so the last millimetres wait for the integrator, up to about T_i = 2.6 s more.
    assert overshoot < OVERSHOOT_MAX, overshoot
    assert t[np.argmax(length >= 3.0 + 0.9 * step)] < 0.55
    assert np.abs(length[t > 9.5] - 3.05).max() < 1e-3


def test_saturation_and_anti_windup(gains, models):
    lg, mdl = gains.loops[0], models[0]  # boom, slowest
    t, length, ref = _simulate(lg, mdl, lambda t: 3.0, lambda t: 0.0, 15.0, 2.2)
    overshoot = length.max() - 3.0
    assert overshoot < 0.02, overshoot  # a 0.8 m saturated move overshoots < 20 mm (16.7 mm)
    # within 1 mm from 13.1 s: at 3.0 m after 4.0 s (saturated 0.4–2.1 s), then the slow pair's
    # tail as in the step test
    assert abs(length[-1] - 3.0) < 1e-3


def test_dead_band_inverse():
    assert dead_band_inverse(0.0, 0.1) == 0.0
    assert_close(dead_band_inverse(1.0, 0.1), 1.0)
    assert_close(dead_band_inverse(-0.5, 0.1), -0.55)
    assert_close(dead_band_inverse(0.001, 0.1), 0.001 * (0.1 + 0.9 * 0.005) / 0.005)


def test_servo_step_never_raises_and_nan_gives_zero(gains):
    u, st = servo_step(gains, servo_init(gains), (3.0, math.nan, 2.5), (0.0, 0.0, math.inf), (3.0, 3.0, 2.5))
    assert u[1] == 0.0 and u[2] == 0.0
    assert all(type(x) is float for x in u)
    assert all(-1.0 <= x <= 1.0 for x in servo_step(gains, servo_init(gains), (9.0,) * 3, (5.0,) * 3, (0.0,) * 3)[0])


def test_feedforward_only_at_zero_error(gains, models):
    u, _ = servo_step(gains, servo_init(gains), (3.0, 3.0, 2.5), (0.1, -0.2, 0.05), (3.0, 3.0, 2.5))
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


# The design of python-control's full scan (every candidate's exact margins, before the
# vectorised screen skipped the clear failures), both shipped machines (their cylinders share
# τ and T_d, so one loop shape per period), as float.hex.
#
# What must hold on any CPU: the screen picks the full scan's candidate, so the compensator's
# coefficients are the same few float operations on the same crossover: equal to COEFF_REL
# (2e-13 ≈ 1e3 ε: libm's ulp in the shape's tan/sqrt, a handful of products). The margins and
# the exact crossover are python-control's, through LAPACK (the loop's frequency-response roots),
# and move with the BLAS kernel: by up to 7.3e-16 (≈ 3 ε) with OPENBLAS_CORETYPE=Prescott (the
# coefficients not at all); held to
# MARGIN_REL = 1e-9. Another candidate changes kp and the lead by per cent and fails both.
COEFF_REL = 2e-13
MARGIN_REL = 1e-9
_MARGINS = ("crossover_radps", "phase_margin_deg", "gain_margin_db", "sensitivity_peak")
_SCAN_DESIGN = {
    0.01: {
        "kp": "0x1.da215f2dba0c9p+0", "b0": "0x1.79704b382c3c0p+1", "b1": "-0x1.72e096705877fp+1",
        "a1": "-0x1.e5c12ce0b0efcp-1", "ki": "0x1.f1a4e81556642p-10", "crossover_radps": "0x1.84c89a4d1ffcap+1",
        "phase_margin_deg": "0x1.383a6aa89947cp+6", "gain_margin_db": "0x1.5aa2d47490122p+3",
        "sensitivity_peak": "0x1.90262b595d248p+0",
        "num": ("0x1.640ec7d14102fp+1", "0x1.7bca28a005654p+2", "0x1.da215f2dba0c9p+0"),
        "den": ("0x1.0054c56a62c14p-1", "0x1.5121fdb4f6ce2p+1", "0x0.0p+0"),
        "ti_s": "0x1.5121fdb4f6ce2p+1", "lead_alpha": "0x1.8000000000000p+1", "lead_t_s": "0x1.85499306c7404p-3",
    },
    0.001: {
        "kp": "0x1.00524aa8abc45p+1", "b0": "0x1.7f47bc271e668p+1", "b1": "-0x1.7e8f784e3ccd1p+1",
        "a1": "-0x1.fd1ef09c799a5p-1", "ki": "0x1.aabde0891bec9p-13", "crossover_radps": "0x1.a0bd6c97e3fc2p+1",
        "phase_margin_deg": "0x1.32127a5abd7f0p+6", "gain_margin_db": "0x1.58648a13bb07fp+3",
        "sensitivity_peak": "0x1.9321d53638830p+0",
        "num": ("0x1.4f0fe271d54a6p+1", "0x1.7f17cbaf75a20p+2", "0x1.00524aa8abc45p+1"),
        "den": ("0x1.be306af58a55fp-2", "0x1.3a8479cfdef1bp+1", "0x0.0p+0"),
        "ti_s": "0x1.3a8479cfdef1bp+1", "lead_alpha": "0x1.8000000000000p+1", "lead_t_s": "0x1.6b2c6b013421ep-3",
    },
}


def _floats(v) -> tuple[float, ...]:
    return tuple(float.fromhex(x) for x in v) if isinstance(v, tuple) else (float.fromhex(v),)


@pytest.mark.parametrize("period_s", sorted(_SCAN_DESIGN))
@pytest.mark.parametrize("machine", K.shipped_machine_names())
def test_design_is_the_full_scans(machine, period_s):
    """Regression: the screened scan gives the design of the full scan (its coefficients to
    `COEFF_REL`, python-control's margins to `MARGIN_REL`)."""
    models = cylinder_models(K.shipped_machine(machine))
    g = design_servo(models, period_s)
    for lg, mdl in zip(g.loops, models):
        for key, want in _SCAN_DESIGN[period_s].items():
            got = getattr(lg, key)
            assert_close(got if isinstance(got, tuple) else (got,), _floats(want),
                         rtol=MARGIN_REL if key in _MARGINS else COEFF_REL, what=f"{mdl.name} {key}")
        assert (lg.name, lg.v_max_extend_mps, lg.v_max_retract_mps, lg.dead_band) == (
            mdl.name, mdl.v_max_extend_mps, mdl.v_max_retract_mps, mdl.dead_band)


def test_the_screen_skips_only_candidates_the_exact_margins_refuse():
    """Around the accepted crossover (where pm, gm and M_s pass their bounds one after another),
    the screen's margins are within a tenth of its tolerance of python-control's."""
    import control as ct

    from controller import servo

    mdl = cylinder_models(K.default_machine())[1]
    pd = ct.c2d(ct.ss(plant_tf(mdl)), TS, "zoh")
    omega = np.geomspace(1e-2, 0.999 * math.pi / TS, 500)
    grid = [float(w) for w in np.geomspace(3.0 / (mdl.lag_s + mdl.delay_s), 0.2 / (mdl.lag_s + mdl.delay_s), 40)]
    near = grid[12:25]
    screened = servo._screen(mdl, pd, omega, near, 30.0, 8.0)
    for wc, (pm_s, gm_s, ms_s) in zip(near, screened):
        kp, ti, alpha, t = servo._shape(mdl, wc, 30.0, 8.0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pm, gm_db, _, ms = servo._margins(pd, omega, ct.c2d(ct.ss(compensator_tf(kp, ti, alpha, t)), TS, "tustin"))
        assert abs(pm_s - pm) < 0.1 * servo._SCREEN_PM_DEG
        assert abs(gm_s - gm_db) < 0.1 * servo._SCREEN_GM_DB
        assert abs(ms_s - ms) < 0.1 * servo._SCREEN_MS_FRAC * ms
