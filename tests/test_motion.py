"""controller.motion: the joint-rate observers (steady-state Kalman on white jerk)."""

from __future__ import annotations

import math

import numpy as np
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter

import kinematics as K
from controller.motion import MotionConfig, MotionState
from controller.motion import step as motion_step
from kinematics.geometry import moment_arm_linkage

from conftest import assert_close

DT_S = 0.01


def test_gains_are_filterpys_converged_kalman_gain():
    """The DARE gain equals filterpy's KalmanFilter run until its gain stops changing."""
    m = K.default_machine()
    cfg = MotionConfig(m, DT_S)
    for i in range(3):
        kf = KalmanFilter(dim_x=3, dim_z=1)
        kf.F = np.array([[1.0, DT_S, 0.5 * DT_S**2], [0.0, 1.0, DT_S], [0.0, 0.0, 1.0]])
        kf.H = np.array([[1.0, 0.0, 0.0]])
        kf.Q = Q_continuous_white_noise(3, DT_S, cfg.jerk_density[i] ** 2)
        kf.R = np.array([[(cfg.length_sigma_m / moment_arm_linkage(m.linkage, i, m.q_ref[i])) ** 2]])
        kf.P *= 1.0
        for _ in range(5000):
            kf.predict()
            kf.update(np.array([0.0]))
        assert_close(cfg.gains[i], kf.K.ravel(), rtol=1e-6, what=f"gain of joint {i}")


def test_constant_acceleration_is_tracked_without_error():
    """Noise-free q = q0 + v t + a t²/2: the estimates converge to (q, v, a) exactly."""
    cfg = MotionConfig(K.default_machine(), DT_S)
    q0, v, a = np.array([0.1, -1.2, -0.5]), np.array([0.05, -0.2, 0.3]), np.array([0.02, 0.1, -0.4])
    st = MotionState()
    for k in range(1500):
        t = k * DT_S
        _, st = motion_step(cfg, st, tuple(q0 + v * t + 0.5 * a * t * t))
    t = 1499 * DT_S
    assert_close(st.q, q0 + v * t + 0.5 * a * t * t, atol=1e-9, what="q")
    assert_close(st.qd, v + a * t, atol=1e-7, what="q̇")
    assert_close(st.qdd, a, atol=1e-6, what="q̈")


def test_noisy_sinusoid_rates_are_bounded():
    """Seeded stroke-like noise on a 0.5 Hz swing of 0.1 rad: RMS errors of q̇ and q̈ against
    their amplitudes (0.31 rad/s, 0.99 rad/s²). Measured: 3.0 % and 21.6 %."""
    m = K.default_machine()
    cfg = MotionConfig(m, DT_S)
    rng = np.random.default_rng(7)
    w = 2 * math.pi * 0.5
    sigma = [cfg.length_sigma_m / abs(moment_arm_linkage(m.linkage, i, m.q_ref[i])) for i in range(3)]
    st = MotionState()
    e_qd, e_qdd = [], []
    for k in range(600):
        t = k * DT_S
        q = [m.q_ref[i] + 0.1 * math.sin(w * t) + sigma[i] * rng.standard_normal() for i in range(3)]
        _, st = motion_step(cfg, st, tuple(q))
        if k >= 200:
            e_qd.append(np.array(st.qd) - 0.1 * w * math.cos(w * t))
            e_qdd.append(np.array(st.qdd) + 0.1 * w * w * math.sin(w * t))
    rms_qd, rms_qdd = np.sqrt(np.mean(np.square(e_qd))), np.sqrt(np.mean(np.square(e_qdd)))
    print(f"q̇ RMS error {rms_qd / (0.1 * w):.1%}, q̈ RMS error {rms_qdd / (0.1 * w * w):.1%} of amplitude")
    assert rms_qd < 0.06 * 0.1 * w
    assert rms_qdd < 0.3 * 0.1 * w * w


def test_missing_angle_predicts_only():
    cfg = MotionConfig(K.default_machine(), DT_S)
    st = MotionState((0.1, 0.2, 0.3), (1.0, 0.0, 0.0), (0.0, 0.0, 2.0))
    _, out = motion_step(cfg, st, (math.nan, math.inf, math.nan))
    assert_close(out.q, (0.1 + DT_S, 0.2, 0.3 + DT_S * DT_S), rtol=1e-12, what="predicted q")
    assert_close(out.qd, (1.0, 0.0, 2.0 * DT_S), rtol=1e-12, what="predicted q̇")
    assert math.isnan(motion_step(cfg, MotionState(), (math.nan, 0.0, 0.0))[1].q[0])


def test_a_long_gap_restarts_the_joint_at_rest():
    """Predicting alone for longer than ``max_predict_s`` the joint restarts: q̇ = q̈ = 0 and the
    next valid angle is taken as it is (a regression test: after a 1 s frozen stream the
    constant-acceleration prediction had run away, and the steady-state gain turned the
    innovation into false rates and accelerations). A gap within the limit keeps predicting."""
    cfg = MotionConfig(K.default_machine(), DT_S)
    assert cfg.max_predict_ticks == round(cfg.max_predict_s / DT_S) == 5
    st = MotionState((0.1, 0.2, 0.3), (0.5, -0.2, 0.0), (1.0, 0.0, -2.0))
    nan3 = (math.nan, math.nan, math.nan)
    for k in range(cfg.max_predict_ticks):
        _, st = motion_step(cfg, st, nan3)
        assert st.gap == (k + 1,) * 3 and all(math.isfinite(v) for v in st.q)
    _, st = motion_step(cfg, st, nan3)
    assert all(math.isnan(v) for v in st.q) and st.qd == (0.0, 0.0, 0.0) and st.qdd == (0.0, 0.0, 0.0)
    assert st.gap == (0, 0, 0)
    _, st = motion_step(cfg, st, (0.4, 0.5, 0.6))
    assert st.q == (0.4, 0.5, 0.6) and st.qd == (0.0, 0.0, 0.0) and st.qdd == (0.0, 0.0, 0.0)
    # a gap of the limit's length, then a valid angle: an update of the prediction, gap reset
    st = MotionState((0.1, 0.2, 0.3), (0.5, -0.2, 0.0), (1.0, 0.0, -2.0))
    for _ in range(cfg.max_predict_ticks):
        _, st = motion_step(cfg, st, nan3)
    _, st = motion_step(cfg, st, (0.1, 0.2, 0.3))
    assert st.gap == (0, 0, 0) and st.qd[0] != 0.0 and all(math.isfinite(v) for v in st.q)
