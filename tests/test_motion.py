"""controller.motion: the joint-rate observers (steady-state Kalman on white jerk)."""

from __future__ import annotations

import math

import numpy as np
from filterpy.common import Q_continuous_white_noise
from filterpy.kalman import KalmanFilter

import kinematics as K
from controller.motion import MotionConfig, MotionState
from controller.motion import step as motion_step
from controller.motion import white_jerk_q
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


def _swing(cfg, m, seed, rates, w=2 * math.pi * 0.5, amp=0.1, n=1500, gyro_bias=(0.0, 0.0, 0.0)):
    """RMS q̈ error over the last 1000 ticks of a seeded swing, with or without gyro rates."""
    rng = np.random.default_rng(seed)
    sigma = [cfg.length_sigma_m / abs(moment_arm_linkage(m.linkage, i, m.q_ref[i])) for i in range(3)]
    sg = cfg.gyro_sigma_rad_s
    rate_sigma = (sg, math.sqrt(2) * sg, math.sqrt(2) * sg)
    st, err, bias = MotionState(), [], None
    for k in range(n):
        t = k * DT_S
        q = [m.q_ref[i] + amp * math.sin(w * t + i) for i in range(3)]
        qd = [amp * w * math.cos(w * t + i) for i in range(3)]
        qdd = [-amp * w * w * math.sin(w * t + i) for i in range(3)]
        z = tuple(q[i] + sigma[i] * rng.standard_normal() for i in range(3))
        zr = tuple(qd[i] + gyro_bias[i] + rate_sigma[i] * rng.standard_normal() for i in range(3)) if rates else (math.nan,) * 3
        _, st = motion_step(cfg, st, z, zr)
        if k >= n - 1000:
            err.append([st.qdd[i] - qdd[i] for i in range(3)])
        bias = st.bias
    return np.sqrt(np.mean(np.square(err), axis=0)), st, bias


def test_gyro_rates_make_the_accelerations_better():
    """The same 0.5 Hz swing (q̈ amplitude 0.99 rad/s²), strokes alone against strokes and
    gyro rates at the default σ and the same jerk density: every joint's q̈ error at least 1.5×
    smaller with the gyros (measured 0.058, 0.116, 0.102 against 0.163, 0.198, 0.218 rad/s²),
    the rate bias found (0.01 rad/s put in, within 10 %), and the record says the rates were used."""
    m = K.default_machine()
    cfg = MotionConfig(m, DT_S)
    strokes, st0, _ = _swing(cfg, m, 3, rates=False)
    same = MotionConfig(m, DT_S, rate_jerk_density=cfg.jerk_density)
    gyros, st1, bias = _swing(same, m, 3, rates=True, gyro_bias=(0.01, -0.01, 0.01), n=4000)
    assert all(gyros * 1.5 < strokes), (gyros, strokes)
    assert_close(bias, (0.01, -0.01, 0.01), rtol=0.1, what="bias")
    assert st1.rate_used == (True, True, True) and st0.rate_used == (False, False, False)


def test_rate_gains_are_the_two_measurement_steady_state():
    """The DARE gains with the gyro equal filterpy's KalmanFilter (x = q, q̇, q̈, b; z = q, q̇ + b)
    run until its gain stops changing."""
    m = K.default_machine()
    cfg = MotionConfig(m, DT_S)
    psi = abs(K.pose_terms(m)(*m.q_ref).rocker_rate) if hasattr(K, "pose_terms") else None
    from kinematics.fused import pose_terms

    psi = abs(pose_terms(m)(*m.q_ref).rocker_rate)
    sg = cfg.gyro_sigma_rad_s
    for i in range(3):
        kf = KalmanFilter(dim_x=4, dim_z=2)
        F = np.eye(4)
        F[:3, :3] = [[1.0, DT_S, 0.5 * DT_S**2], [0.0, 1.0, DT_S], [0.0, 0.0, 1.0]]
        kf.F = F
        kf.H = np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 1.0]])
        Q = np.zeros((4, 4))
        Q[:3, :3] = Q_continuous_white_noise(3, DT_S, cfg.rate_jerk_density[i] ** 2)
        Q[3, 3] = cfg.bias_density**2 * DT_S
        kf.Q = Q
        r = cfg.length_sigma_m / moment_arm_linkage(m.linkage, i, m.q_ref[i])
        rs = (sg, math.sqrt(2) * sg, math.sqrt(2) * sg / psi)[i]
        kf.R = np.diag([r * r, rs * rs])
        gain = np.zeros(8)
        for _ in range(40):  # until the gain stops changing (here after 2500–4000 steps)
            for _ in range(500):
                kf.predict()
                kf.update(np.array([0.0, 0.0]))
            prev, gain = gain, np.concatenate([kf.K[:, 0], kf.K[:, 1]])
            if np.all(np.abs(gain - prev) <= 1e-9 * np.abs(gain)):
                break
        else:
            raise AssertionError(f"joint {i}: the filter's gain still changes after 20000 steps")
        assert_close(cfg.rate_gains[i], np.concatenate([kf.K[:, 0], kf.K[:, 1]]), rtol=1e-4, atol=1e-9, what=f"joint {i}")


def test_a_missing_rate_falls_back_to_the_stroke_gain_for_that_joint():
    """A NaN rate on one joint: that joint updates exactly as the stroke-only filter, its bias
    kept; the others use their gyro."""
    m = K.default_machine()
    cfg = MotionConfig(m, DT_S)
    st = MotionState(q=(0.1, -1.0, -0.5), qd=(0.01, 0.02, 0.03), qdd=(0.0, 0.1, 0.0), bias=(0.0, 0.002, 0.0))
    z = (0.1002, -0.999, -0.4995)
    both, _ = motion_step(cfg, st, z, (0.011, math.nan, 0.029))
    strokes, _ = motion_step(cfg, st._replace(bias=(0.0, 0.0, 0.0)), z)
    assert both.rate_used == (True, False, True)
    assert (both.q[1], both.qd[1], both.qdd[1]) == (strokes.q[1], strokes.qd[1], strokes.qdd[1])
    assert both.bias[1] == 0.002


def test_a_rate_out_of_its_gate_is_refused_and_counted():
    """A gyro rate 0.5 rad/s off the prediction (beyond the stick's 0.15 rad/s gate) is not
    used: the joint updates exactly as the stroke-only filter and ``gated`` counts the ticks; a
    rate inside the gate is used and resets the count."""
    m = K.default_machine()
    cfg = MotionConfig(m, DT_S)
    st = MotionState(q=(0.1, -1.0, -0.5), qd=(0.01, 0.02, 0.03), gated=(0, 2, 0))
    z = (0.1001, -0.9998, -0.4997)
    off, _ = motion_step(cfg, st, z, (0.01, 0.52, 0.03))
    strokes, _ = motion_step(cfg, st._replace(gated=(0, 0, 0)), z)
    assert off.rate_used == (True, False, True) and off.gated == (0, 3, 0)
    assert (off.q[1], off.qd[1], off.qdd[1]) == (strokes.q[1], strokes.qd[1], strokes.qdd[1])
    back, _ = motion_step(cfg, off, z, (0.01, 0.02, 0.03))
    assert back.rate_used == (True, True, True) and back.gated == (0, 0, 0)


def test_white_jerk_q_is_filterpys_bit_for_bit():
    """Regression: the observer's Q is filterpy's, computed without importing filterpy."""
    for dt in (0.001, 0.002, 0.01, 0.0137):
        for density in (1.0, 40.0**2, 3.7e-3):
            want = Q_continuous_white_noise(dim=3, dt=dt, spectral_density=density)
            got = white_jerk_q(dt, density)
            assert got.dtype == want.dtype and got.tobytes() == want.tobytes()


def _riccati_residual(a, c, q, r, p):
    """max |a P aᵀ − a P cᵀ (c P cᵀ + r)⁻¹ c P aᵀ + q − P| relative to max |P|."""
    s = c @ p @ c.T + r
    return float(np.abs(a @ p @ a.T - a @ p @ c.T @ np.linalg.solve(s, c @ p @ a.T) + q - p).max() / np.abs(p).max())


def test_the_riccati_doubling_is_scipys_dare():
    """`solve_dare` (numpy's doubling) against ``scipy.linalg.solve_discrete_are`` on the
    observers' own systems of the default machine (3, 4 and 5 states, 1 ms and 10 ms) and on
    seeded random detectable systems: agree to 1e-9 of each entry (the observers' systems are
    ill-conditioned: two LAPACK kernels' solutions differ by ≈ 1e-10, tests/test_recorded_ticks.py)
    and leave a Riccati residual of rounding; a pair that is not detectable is an error."""
    import pytest
    import scipy.linalg

    from controller import motion

    systems = []
    original = motion.solve_dare

    def record(a, c, q, r):
        systems.append((a, c, q, r))
        return original(a, c, q, r)

    motion.solve_dare = record
    try:
        for dt in (0.001, 0.01):
            MotionConfig(K.default_machine(), sample_period_s=dt)
    finally:
        motion.solve_dare = original
    assert sorted({s[0].shape[0] for s in systems}) == [3, 4, 5]
    rng = np.random.default_rng(7)
    for _ in range(20):
        n, m = int(rng.integers(2, 6)), int(rng.integers(1, 3))
        a = rng.normal(size=(n, n)) / math.sqrt(n)
        c = rng.normal(size=(m, n))
        g = rng.normal(size=(n, n))
        systems.append((a, c, g @ g.T + 1e-3 * np.eye(n), np.diag(rng.uniform(0.1, 2.0, m))))
    for a, c, q, r in systems:
        want = scipy.linalg.solve_discrete_are(a.T, c.T, q, r)
        got = motion.solve_dare(a, c, q, r)
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * float(np.abs(want).max()))
        assert _riccati_residual(a, c, q, r, got) < 1e-12
    with pytest.raises(ValueError, match="did not converge"):
        motion.solve_dare(np.eye(2), np.zeros((1, 2)), np.eye(2), np.eye(1))
