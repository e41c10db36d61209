"""Tests of the link IMUs (sim/imu.py), their faults, scenario tables and SimMachine wiring.

Reference values: a single rotating link in closed form, the chain against finite differences
of `kinematics.pin_positions`, the rocker's ψ′ against `PoseTerms.rocker_rate`; then noise and
bias-walk statistics, latency and rate, faults, parsing errors, and a seeded run of the plant.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from conftest import assert_close, examples, joint_fractions, pose_at
from hypothesis import given, settings
from hypothesis import strategies as st

import kinematics as K
from controller.types import IMU_NAMES, Command, Measurement
from kinematics.fused import pose_terms
from kinematics.statics import G_ACC
from sim.imu import (
    NO_IMU,
    ImuModel,
    ImuMount,
    ImuSettings,
    default_x_m,
    imu_truth,
    link_motion,
    resolve_mounts,
    rocker_terms,
)
from sim.plant import SimMachine
from sim.scenario import ScenarioError, load_scenario, parse_scenario, shipped_scenarios
from sim.scenario_records import Scenario, SoilSpec, TerrainSpec
from sim.sensors import Fault, SensorModel, SensorSettings

M = K.default_machine()
LK = M.linkage
ALL3 = dict(boom=ImuMount(), stick=ImuMount(), rocker=ImuMount())
#: no noise, no bias, no walk: the IMUs read the truth
IDEAL = ImuSettings(**ALL3, gyro_noise_rad_s_rthz=0.0, gyro_bias_rad_s=0.0, gyro_walk_rad_s_rts=0.0,
                    accel_noise_m_s2_rthz=0.0, accel_bias_m_s2=0.0, accel_walk_m_s2_rts=0.0)
rates = st.floats(-1.0, 1.0, allow_nan=False)
accels = st.floats(-5.0, 5.0, allow_nan=False)
triples = st.tuples


def _rot(theta, x, y):
    c, s = math.cos(theta), math.sin(theta)
    return (c * x - s * y, s * x + c * y)


# ------------------------------------------------------------------------------ true motion


@settings(max_examples=examples(100))
@given(th=st.floats(-1.2, 1.2), w=st.floats(-2.0, 2.0), al=st.floats(-10.0, 10.0),
       x=st.floats(0.0, 6.0), y=st.floats(-0.5, 0.5), delta=st.floats(-0.3, 0.3))
def test_single_link_rate_and_specific_force_analytic(th, w, al, x, y, delta):
    """The boom turning about its fixed joint: a = α r⊥ − ω² r, f = a + (0, g) in the
    sensor's axes, gravity included (the joint rates of stick and bucket are zero)."""
    motion = link_motion(LK, (th, M.q_ref[1], M.q_ref[2]), (w, 0.0, 0.0), (al, 0.0, 0.0))
    got = imu_truth(motion.boom, ImuMount(x, y, delta))
    # in the body frame: centripetal −ω² r, tangential α r⊥, gravity's reaction Rᵀ(0, g)
    fx_b = -w * w * x - al * y + G_ACC * math.sin(th)
    fy_b = -w * w * y + al * x + G_ACC * math.cos(th)
    c, s = math.cos(delta), math.sin(delta)
    assert_close((got.gyro_rad_s, got.accel_x_m_s2, got.accel_y_m_s2),
                 (w, c * fx_b + s * fy_b, -s * fx_b + c * fy_b), rtol=1e-12, atol=1e-12, what="boom IMU")


def _frames(q):
    """Origins and angles of the boom, stick and rocker frames from `pin_positions`."""
    p = K.pin_positions(M, q)
    out = []
    for origin, towards in ((p.boom_joint, p.stick_joint), (p.stick_joint, p.bucket_joint),
                            (p.rocker_pivot, p.linkage_pin)):
        out.append((origin, math.atan2(towards[1] - origin[1], towards[0] - origin[0])))
    return out


@settings(max_examples=examples(60))
@given(frac=joint_fractions(), qd=triples(rates, rates, rates), qdd=triples(accels, accels, accels),
       x=st.floats(-0.5, 2.0), y=st.floats(-0.3, 0.3))
def test_chain_matches_finite_differences_of_the_pins(frac, qd, qdd, x, y):
    """ω, α and the acceleration of a body point of boom, stick and rocker are the time
    derivatives of `pin_positions` along q(t) = q + q̇ t + q̈ t²/2 (central differences)."""
    lo = [a + 0.02 * (b - a) for a, b in zip(M.q_min, M.q_max)]
    hi = [b - 0.02 * (b - a) for a, b in zip(M.q_min, M.q_max)]
    q = tuple(l + u * (h - l) for l, h, u in zip(lo, hi, frac))
    h = 1e-3

    def at(t):
        qt = tuple(a + b * t + 0.5 * c * t * t for a, b, c in zip(q, qd, qdd))
        return _frames(qt)

    before, now, after = at(-h), at(0.0), at(h)
    motion = link_motion(LK, q, qd, qdd)
    for name, body, fb, fn, fa in zip(IMU_NAMES, motion, before, now, after):
        th_b, th_n, th_a = fb[1], fn[1], fa[1]
        th_b = th_n + math.remainder(th_b - th_n, 2 * math.pi)
        th_a = th_n + math.remainder(th_a - th_n, 2 * math.pi)
        assert_close(math.remainder(body.theta_rad - th_n, 2 * math.pi), 0.0, atol=1e-12, what=f"{name} angle")
        assert_close(body.point(0.0, 0.0), fn[0], atol=1e-12, what=f"{name} origin")
        assert_close(body.omega_rad_s, (th_a - th_b) / (2 * h), atol=2e-5, what=f"{name} ω")
        assert_close(body.alpha_rad_s2, (th_a - 2 * th_n + th_b) / (h * h), atol=1e-3, what=f"{name} α")
        pts = [np.add(o, _rot(th, x, y)) for (o, _), th in zip((fb, fn, fa), (th_b, th_n, th_a))]
        fd = (pts[2] - 2 * pts[1] + pts[0]) / (h * h)
        assert_close(body.point_acceleration(x, y), fd, atol=2e-3, what=f"{name} point acceleration")


@settings(max_examples=examples(50))
@given(u=st.floats(0.02, 0.98))
def test_rocker_terms_are_the_four_bar_and_its_derivatives(u):
    q3 = M.q_min[2] + u * (M.q_max[2] - M.q_min[2])
    r = rocker_terms(LK, q3)
    kx, ky, _, _ = K.geometry.fourbar_points(LK, q3)
    assert_close(r.psi_rad, math.atan2(ky - LK.gy, kx - LK.gx), atol=1e-13, what="ψ")
    assert_close(r.rate, pose_terms(M)(*M.q_ref[:2], q3).rocker_rate, rtol=1e-12, atol=1e-14, what="ψ′")
    h = 1e-5
    fd = (rocker_terms(LK, q3 + h).rate - rocker_terms(LK, q3 - h).rate) / (2 * h)
    assert_close(r.rate_dq3, fd, rtol=1e-6, atol=1e-8, what="ψ″")


@pytest.mark.parametrize("name", IMU_NAMES)
@pytest.mark.parametrize("delta", [0.0, 0.2, -1.0, math.pi])
def test_at_rest_specific_force_is_g_along_up(name, delta):
    motion = link_motion(LK, M.q_ref, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    body = getattr(motion, name)
    got = imu_truth(body, ImuMount(0.7, -0.1, delta))
    assert got.gyro_rad_s == 0.0
    assert_close(math.hypot(got.accel_x_m_s2, got.accel_y_m_s2), G_ACC, rtol=1e-14, what="|f|")
    # up (0, g) seen from axes turned by θ + δ
    phi = body.theta_rad + delta
    assert_close((got.accel_x_m_s2, got.accel_y_m_s2), (G_ACC * math.sin(phi), G_ACC * math.cos(phi)),
                 atol=1e-12, what="direction")


@settings(max_examples=examples(60))
@given(frac=joint_fractions(), qd=triples(rates, rates, rates), qdd=triples(accels, accels, accels),
       x=st.floats(-0.5, 2.0), y=st.floats(-0.3, 0.3), delta=st.floats(-0.5, 0.5))
def test_model_kernel_is_the_reference(frac, qd, qdd, x, y, delta):
    """`ImuModel.sample` (plain-float kernel) reads `imu_truth(link_motion(…))` exactly when
    noise, bias and walk are zero."""
    q = pose_at(M, frac)
    mount = ImuMount(x, y, delta)
    model = ImuModel(dataclasses.replace(IDEAL, boom=mount, stick=mount, rocker=mount), LK, seed=3)
    r = model.sample(5, q, qd, qdd)
    motion = link_motion(LK, q, qd, qdd)
    for i, body in enumerate(motion):
        want = imu_truth(body, mount)
        assert_close((r.gyro_rad_s[i], r.accel_x_m_s2[i], r.accel_y_m_s2[i]), want, rtol=1e-12, atol=1e-11,
                     what=IMU_NAMES[i])
    assert r.imu_valid == (True, True, True) and r.imu_stamp_s == (0.025, 0.025, 0.025)


def test_default_mounts_are_mid_link():
    mounts = resolve_mounts(ImuSettings(**ALL3), LK)
    assert [m.x_m for m in mounts] == [LK.a1 / 2, LK.a2 / 2, LK.rocker_m / 2]
    assert default_x_m(LK, "rocker") == LK.rocker_m / 2
    assert resolve_mounts(ImuSettings(stick=ImuMount(1.0, 0.2, 0.1)), LK) == (None, ImuMount(1.0, 0.2, 0.1), None)
    with pytest.raises(ValueError, match="^mount.x_m:"):
        imu_truth(link_motion(LK, M.q_ref, (0, 0, 0), (0, 0, 0)).boom, ImuMount())


# ------------------------------------------------------------------------------ noise and bias


def _static_errors(settings_, n, every=1, seed=4, faults=()):
    """Readings − truth of a static arm, every ``every``-th sample, shape (n, 9)."""
    model = ImuModel(settings_, LK, faults, seed=seed)
    zero = (0.0, 0.0, 0.0)
    truth = [imu_truth(b, m) if m is not None else (math.nan,) * 3
             for b, m in zip(link_motion(LK, M.q_ref, zero, zero), model.mounts)]
    out = []
    for j in range(n):
        r = model.sample(j * every, M.q_ref, zero, zero)
        out.append([r[c][i] - truth[i][c] for i in range(3) for c in range(3)])
    return np.array(out)


def test_white_noise_std_is_density_times_root_half_rate():
    s = dataclasses.replace(ImuSettings(**ALL3), gyro_bias_rad_s=0.0, gyro_walk_rad_s_rts=0.0,
                            accel_bias_m_s2=0.0, accel_walk_m_s2_rts=0.0, rate_hz=400.0)
    n = 20000
    err = _static_errors(s, n)
    sigma = np.tile([s.gyro_noise_rad_s_rthz, s.accel_noise_m_s2_rthz, s.accel_noise_m_s2_rthz], 3) * math.sqrt(200.0)
    assert_close(err.std(axis=0), sigma, rtol=5.0 / math.sqrt(2 * n), what="σ")
    assert_close(err.mean(axis=0), np.zeros(9), atol=5.0 * sigma / math.sqrt(n), what="mean")
    # independent channels
    corr = np.corrcoef(err.T)
    assert np.abs(corr - np.eye(9)).max() < 5.0 / math.sqrt(n)


@pytest.mark.parametrize("every", [1, 7])
def test_bias_walk_increments_match_the_setting_across_skipped_samples(every):
    """With white noise off, reading − truth is the bias; its increments between computed
    samples k apart have σ_w √(k T), whether the samples in between were computed or not."""
    s = ImuSettings(**ALL3, gyro_noise_rad_s_rthz=0.0, accel_noise_m_s2_rthz=0.0, gyro_bias_rad_s=0.0,
                    accel_bias_m_s2=0.0, gyro_walk_rad_s_rts=1e-3, accel_walk_m_s2_rts=2e-3)
    n = 8000
    inc = np.diff(_static_errors(s, n, every=every), axis=0)
    dt = every / s.rate_hz
    want = np.tile([1e-3, 2e-3, 2e-3], 3) * math.sqrt(dt)
    assert_close(inc.std(axis=0), want, rtol=5.0 / math.sqrt(2 * n), what="walk increments")
    assert_close(inc.mean(axis=0), np.zeros(9), atol=5.0 * want / math.sqrt(n), what="walk mean")


def test_turn_on_bias_drawn_per_run_with_the_set_spread():
    s = ImuSettings(**ALL3)
    draws = np.array([ImuModel(s, LK, seed=k).turn_on_bias for k in range(1500)])
    want = np.tile([s.gyro_bias_rad_s, s.accel_bias_m_s2, s.accel_bias_m_s2], 3)
    assert_close(draws.std(axis=0), want, rtol=5.0 / math.sqrt(2 * 1500), what="turn-on σ")
    # constant within a run: the readings of a still arm with the walk off scatter about it
    fixed = dataclasses.replace(s, gyro_walk_rad_s_rts=0.0, accel_walk_m_s2_rts=0.0)
    err = _static_errors(fixed, 4000, seed=9)
    sigma = np.tile([fixed.gyro_sigma_rad_s, fixed.accel_sigma_m_s2, fixed.accel_sigma_m_s2], 3)
    bias = np.array(ImuModel(fixed, LK, seed=9).turn_on_bias)
    assert_close(err.mean(axis=0), bias, atol=5.0 * sigma / math.sqrt(4000), what="bias")


def test_same_seed_same_samples_and_one_imu_independent_of_the_others():
    a = _static_errors(ImuSettings(**ALL3), 50, seed=2)
    b = _static_errors(ImuSettings(**ALL3), 50, seed=2)
    assert (a == b).all()
    stick_only = _static_errors(ImuSettings(stick=ImuMount()), 50, seed=2)
    assert (stick_only[:, 3:6] == a[:, 3:6]).all()
    assert np.isnan(stick_only[:, :3]).all() and np.isnan(stick_only[:, 6:]).all()
    assert (_static_errors(ImuSettings(**ALL3), 50, seed=3) != a).any()


def test_repeated_sample_is_returned_unchanged():
    model = ImuModel(ImuSettings(**ALL3), LK, seed=1)
    zero = (0.0, 0.0, 0.0)
    r = model.sample(3, M.q_ref, zero, zero)
    assert model.sample(3, M.q_ref, zero, zero) is r


def test_saturation_at_the_range():
    s = dataclasses.replace(IDEAL, gyro_range_rad_s=0.5, accel_range_m_s2=3.0)
    r = ImuModel(s, LK).sample(0, M.q_ref, (2.0, -3.0, 0.0), (0.0, 0.0, 0.0))
    assert r.gyro_rad_s[0] == 0.5 and r.gyro_rad_s[1] == -0.5
    assert all(abs(v) <= 3.0 for v in r.accel_x_m_s2 + r.accel_y_m_s2)
    assert max(abs(v) for v in r.accel_y_m_s2) == 3.0


# ------------------------------------------------------------------------------ faults


def _faulty_and_reference(fault, n=120):
    s = ImuSettings(**ALL3)
    zero = (0.0, 0.0, 0.0)
    runs = []
    for faults in ((fault,), ()):
        model = ImuModel(s, LK, faults, seed=6)
        runs.append([model.sample(k, M.q_ref, zero, zero) for k in range(n)])
    return runs


def _in_window(k, fault, period=0.005):
    t = k * period
    return fault.start_s - 1e-9 <= t < fault.start_s + max(fault.duration_s, period) - 1e-9


def test_dropout_of_one_imu_gives_nan_and_invalid():
    fault = Fault(kind="dropout", signal="imu", imu="stick", start_s=0.1, duration_s=0.1)
    faulty, ref = _faulty_and_reference(fault)
    hit = 0
    for k, (m, r) in enumerate(zip(faulty, ref)):
        if _in_window(k, fault):
            hit += 1
            assert math.isnan(m.gyro_rad_s[1]) and math.isnan(m.accel_x_m_s2[1]) and math.isnan(m.accel_y_m_s2[1])
            assert math.isnan(m.imu_stamp_s[1]) and m.imu_valid == (True, False, True)
            assert m.gyro_rad_s[0] == r.gyro_rad_s[0] and m.accel_y_m_s2[2] == r.accel_y_m_s2[2]
        else:
            assert m == r
    assert hit == 20


def test_gyro_dropout_keeps_the_accelerometer_and_stamp():
    fault = Fault(kind="dropout", signal="gyro", imu=0, start_s=0.2, duration_s=0.001)
    faulty, ref = _faulty_and_reference(fault)
    m, r = faulty[40], ref[40]
    assert math.isnan(m.gyro_rad_s[0]) and m.accel_x_m_s2 == r.accel_x_m_s2
    assert m.imu_stamp_s == r.imu_stamp_s and m.imu_valid == (False, True, True)
    assert faulty[39] == ref[39] and faulty[41] == ref[41]  # a window shorter than T hits one sample


def test_stuck_holds_the_values_at_the_fault_start():
    fault = Fault(kind="stuck", signal="accel", start_s=0.1, duration_s=0.2)  # every IMU
    faulty, ref = _faulty_and_reference(fault)
    k0 = 20
    for k, (m, r) in enumerate(zip(faulty, ref)):
        if _in_window(k, fault):
            assert m.accel_x_m_s2 == ref[k0].accel_x_m_s2 and m.accel_y_m_s2 == ref[k0].accel_y_m_s2
            assert m.gyro_rad_s == r.gyro_rad_s and m.imu_stamp_s == r.imu_stamp_s
            assert m.imu_valid == (True, True, True)
        else:
            assert m == r
    given = Fault(kind="stuck", signal="gyro", imu="rocker", value=0.25, start_s=0.0, duration_s=0.05)
    faulty, _ = _faulty_and_reference(given)
    assert all(m.gyro_rad_s[2] == 0.25 for m in faulty[:10]) and faulty[10].gyro_rad_s[2] != 0.25


@pytest.mark.parametrize(("signal", "magnitude"), [("gyro", 0.3), ("accel", -4.0)])
def test_spike_adds_its_magnitude(signal, magnitude):
    fault = Fault(kind="spike", signal=signal, imu="boom", magnitude=magnitude, start_s=0.1, duration_s=0.02)
    faulty, ref = _faulty_and_reference(fault)
    for k, (m, r) in enumerate(zip(faulty, ref)):
        if _in_window(k, fault):
            if signal == "gyro":
                assert_close(m.gyro_rad_s[0] - r.gyro_rad_s[0], magnitude, rtol=1e-12, what="gyro spike")
                assert m.accel_x_m_s2 == r.accel_x_m_s2
            else:
                assert_close(np.subtract(m.accel_x_m_s2[:1] + m.accel_y_m_s2[:1], r.accel_x_m_s2[:1] + r.accel_y_m_s2[:1]),
                             [magnitude, magnitude], rtol=1e-12, what="accel spike")
                assert m.gyro_rad_s == r.gyro_rad_s
            assert m.gyro_rad_s[1:] == r.gyro_rad_s[1:] and m.accel_x_m_s2[1:] == r.accel_x_m_s2[1:]
        else:
            assert m == r


def test_drift_grows_linearly():
    fault = Fault(kind="drift", signal="gyro", imu="stick", magnitude=0.5, start_s=0.1, duration_s=0.1)
    faulty, ref = _faulty_and_reference(fault)
    for k in range(20, 40):
        assert_close(faulty[k].gyro_rad_s[1] - ref[k].gyro_rad_s[1], 0.5 * (k * 0.005 - 0.1), atol=1e-12)


def test_imu_faults_leave_the_cylinder_channels_alone():
    fault = Fault(kind="dropout", signal="imu", start_s=0.0)
    assert fault.channels() == () and fault.imu_channels() == tuple(range(9))
    assert Fault(kind="spike", signal="accel", imu="rocker", magnitude=1.0, start_s=0.0).imu_channels() == (7, 8)
    assert Fault(kind="dropout", start_s=0.0).imu_channels() == ()
    model = SensorModel(SensorSettings(), [fault], seed=1)
    reference = SensorModel(SensorSettings(), [], seed=1)
    for k in range(5):
        args = (k, k * 0.001, (10e6,) * 3, (5e6,) * 3, (2.0, 2.0, 1.5))
        assert model.sample(*args) == reference.sample(*args)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"kind": "dropout", "signal": "gyro", "imu": "bucket"}, "imu"),
        ({"kind": "dropout", "signal": "gyro", "imu": 3}, "imu"),
        ({"kind": "dropout", "signal": "gyro", "imu": True}, "imu"),
        ({"kind": "dropout", "signal": "cap", "imu": "boom"}, "imu"),
        ({"kind": "dropout", "signal": "gyro", "cylinder": "boom"}, "cylinder"),
        ({"kind": "wire_break", "signal": "gyro"}, "signal"),
        ({"kind": "short", "signal": "imu"}, "signal"),
        ({"kind": "stuck", "signal": "imu", "value": 1.0}, "value"),
        ({"kind": "spike", "signal": "imu", "magnitude": 1.0}, "magnitude"),
        ({"kind": "spike", "signal": "accel"}, "magnitude"),
        ({"kind": "stale", "signal": "imu"}, "signal"),
        ({"kind": "dropout", "signal": "magnetometer"}, "signal"),
    ],
)
def test_imu_fault_validation_names_field(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        Fault(start_s=0.0, **kwargs)


def test_fault_imu_name_stored_as_index():
    assert Fault(kind="dropout", signal="gyro", imu="rocker", start_s=0.0).imu == 2
    assert Fault(kind="dropout", signal="imu", start_s=0.0).imu is None


def test_model_rejects_faults_on_imus_not_fitted():
    with pytest.raises(ValueError, match=r"^faults\[1\]\.imu: the rocker IMU is not fitted"):
        ImuModel(ImuSettings(boom=ImuMount()), LK,
                 [Fault(kind="dropout", start_s=0.0), Fault(kind="dropout", signal="gyro", imu="rocker", start_s=0.0)])
    with pytest.raises(ValueError, match=r"^faults\[0\]\.signal:"):
        ImuModel(ImuSettings(), LK, [Fault(kind="dropout", signal="imu", start_s=0.0)])
    with pytest.raises(ValueError, match="^seed:"):
        ImuModel(ImuSettings(**ALL3), LK, seed=-1)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"rate_hz": 0.0}, "rate_hz"),
        ({"latency_s": -0.001}, "latency_s"),
        ({"gyro_noise_rad_s_rthz": math.nan}, "gyro_noise_rad_s_rthz"),
        ({"accel_bias_m_s2": -1.0}, "accel_bias_m_s2"),
        ({"gyro_range_rad_s": 0.0}, "gyro_range_rad_s"),
        ({"accel_walk_m_s2_rts": True}, "accel_walk_m_s2_rts"),
        ({"boom": (1.0, 0.0, 0.0)}, "boom"),
    ],
)
def test_settings_validation_names_field(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        ImuSettings(**kwargs)


@pytest.mark.parametrize(("kwargs", "field"), [({"x_m": math.inf}, "x_m"), ({"y_m": "0"}, "y_m"),
                                               ({"angle_rad": 5.0}, "angle_rad")])
def test_mount_validation_names_field(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        ImuMount(**kwargs)


def test_default_figures_are_the_cited_part():
    s = ImuSettings()
    assert s.fitted == (False, False, False) and not s.any_fitted
    assert_close(s.gyro_noise_rad_s_rthz, math.radians(0.008), rtol=1e-12)
    assert_close(s.gyro_range_rad_s, math.radians(2000.0), rtol=1e-12)
    assert_close(s.accel_range_m_s2, 40 * G_ACC, rtol=1e-12)
    assert_close(s.gyro_walk_rad_s_rts * math.sqrt(100.0), math.radians(8.0) / 3600.0, rtol=1e-12)
    assert_close(s.accel_walk_m_s2_rts * math.sqrt(100.0), 13e-6 * G_ACC, rtol=1e-12)
    assert_close(s.gyro_sigma_rad_s, s.gyro_noise_rad_s_rthz * 10.0, rtol=1e-12)
    assert s.rate_hz == 200.0 and s.latency_s == 0.002


# ------------------------------------------------------------------------------ scenarios

SCENARIO = """\
schema = 1
name = "imu"
seed = 3
duration_s = 5.0

[soil]
class = "loam"
enabled = false

[terrain]
flat = -3.0

[sensors]
noise_frac = 0.005

[sensors.imu]
rate_hz = 100.0
latency_s = 0.003
gyro_bias_rad_s = 0.001
#IMU

[sensors.imu.boom]
x_m = 2.5
y_m = 0.2
angle_rad = 0.02
#BOOM

[sensors.imu.rocker]
#FAULTS
"""


def _parse(*edits):
    text = SCENARIO
    for old, new in edits:
        assert old in text, old
        text = text.replace(old, new, 1)
    return parse_scenario(text, source="imu.toml")


def test_imu_tables_parse():
    s = _parse()
    imu = s.sensors.imu
    assert imu == ImuSettings(boom=ImuMount(2.5, 0.2, 0.02), rocker=ImuMount(), rate_hz=100.0, latency_s=0.003,
                              gyro_bias_rad_s=0.001)
    assert imu.fitted == (True, False, True)
    assert s.sensors.noise_frac == 0.005
    f = _parse(("#FAULTS", '[[faults]]\nkind = "spike"\nsignal = "gyro"\nimu = "rocker"\nstart_s = 1.0\n'
                           "magnitude = 0.1\n")).faults
    assert f == (Fault(kind="spike", signal="gyro", imu=2, start_s=1.0, magnitude=0.1),)


BROKEN = [
    ("unknown figure", [("#IMU", "rate = 100.0")], "sensors.imu.rate"),
    ("rate zero", [("rate_hz = 100.0", "rate_hz = 0.0")], "sensors.imu.rate_hz"),
    ("rate string", [("rate_hz = 100.0", 'rate_hz = "100"')], "sensors.imu.rate_hz"),
    ("negative latency", [("latency_s = 0.003", "latency_s = -0.003")], "sensors.imu.latency_s"),
    ("negative noise", [("#IMU", "accel_noise_m_s2_rthz = -1.0")], "sensors.imu.accel_noise_m_s2_rthz"),
    ("bias nan", [("gyro_bias_rad_s = 0.001", "gyro_bias_rad_s = nan")], "sensors.imu.gyro_bias_rad_s"),
    ("unknown mount key", [("#BOOM", "z_m = 0.1")], "sensors.imu.boom.z_m"),
    ("mount angle in degrees", [("angle_rad = 0.02", "angle_rad = 20.0")], "sensors.imu.boom.angle_rad"),
    ("mount x not a number", [("x_m = 2.5", 'x_m = "mid"')], "sensors.imu.boom.x_m"),
    ("mount y bool", [("y_m = 0.2", "y_m = true")], "sensors.imu.boom.y_m"),
    ("unknown body", [("[sensors.imu.rocker]", "[sensors.imu.bucket]")], "sensors.imu.bucket"),
    ("mount not a table", [("[sensors.imu.rocker]\n", ""), ("#IMU", "stick = 1.5")], "sensors.imu.stick"),
    ("no IMU fitted", [("[sensors.imu.boom]\nx_m = 2.5\ny_m = 0.2\nangle_rad = 0.02\n#BOOM\n", ""),
                       ("[sensors.imu.rocker]\n", "")], "sensors.imu"),
    ("imu not a table", [("noise_frac = 0.005\n", "noise_frac = 0.005\nimu = 3\n"),
                         (SCENARIO[SCENARIO.index("[sensors.imu]"):SCENARIO.index("#FAULTS")], "")], "sensors.imu"),
    ("fault on an IMU not fitted", [("#FAULTS", '[[faults]]\nkind = "dropout"\nsignal = "imu"\nimu = "stick"\n'
                                                "start_s = 1.0\n")], "faults[0].imu"),
    ("fault imu unknown", [("#FAULTS", '[[faults]]\nkind = "dropout"\nsignal = "imu"\nimu = "bucket"\n'
                                       "start_s = 1.0\n")], "faults[0].imu"),
    ("fault imu float", [("#FAULTS", '[[faults]]\nkind = "dropout"\nsignal = "imu"\nimu = 1.0\n'
                                     "start_s = 1.0\n")], "faults[0].imu"),
    ("fault imu with cylinder signal", [("#FAULTS", '[[faults]]\nkind = "dropout"\nsignal = "cap"\nimu = "boom"\n'
                                                    "start_s = 1.0\n")], "faults[0].imu"),
    ("fault gyro with cylinder", [("#FAULTS", '[[faults]]\nkind = "dropout"\nsignal = "gyro"\ncylinder = "boom"\n'
                                              "start_s = 1.0\n")], "faults[0].cylinder"),
    ("fault accel magnitude missing", [("#FAULTS", '[[faults]]\nkind = "spike"\nsignal = "accel"\n'
                                                   "start_s = 1.0\n")], "faults[0].magnitude"),
]


@pytest.mark.parametrize(("edits", "key"), [c[1:] for c in BROKEN], ids=[c[0] for c in BROKEN])
def test_broken_imu_tables_name_the_dotted_key(edits, key):
    with pytest.raises(ScenarioError) as info:
        _parse(*edits)
    assert info.value.key == key, str(info.value)
    assert str(info.value).startswith(f"imu.toml: {key}: ")


def test_a_fault_needs_a_fitted_imu():
    with pytest.raises(ValueError, match=r"^faults\[0\]\.signal:"):
        Scenario(name="x", machine="default", seed=0, duration_s=1.0, soil=SoilSpec("loam"),
                 terrain=TerrainSpec.flat(0.0), faults=(Fault(kind="dropout", signal="gyro", start_s=0.0),))


# ------------------------------------------------------------------------------ SimMachine


def _sim(imu: ImuSettings, faults=(), seed=5, sample_period_s=0.001, step_s=0.001) -> SimMachine:
    """A soil-free plant with these IMUs, on a 1 ms step: every IMU instant of the default 200 Hz
    is a step's, so readings are compared with a step's ground truth exactly."""
    sc = Scenario(name="imu", machine="default", seed=seed, duration_s=30.0, step_s=step_s,
                  soil=SoilSpec("loam", enabled=False),
                  terrain=TerrainSpec.flat(-3.0), sensors=SensorSettings(imu=imu, sample_period_s=sample_period_s),
                  faults=tuple(faults))
    return SimMachine(sc)


MOVE = Command(0, (-0.5, 0.6, 0.7))


@pytest.mark.parametrize(("rate_hz", "latency_s", "sample_period_s"), [(200.0, 0.002, 0.001), (100.0, 0.007, 0.002),
                                                                       (500.0, 0.0, 0.001)])
def test_stamps_step_by_the_period_and_lag_by_the_latency(rate_hz, latency_s, sample_period_s):
    sm = _sim(dataclasses.replace(IDEAL, rate_hz=rate_hz, latency_s=latency_s), sample_period_s=sample_period_s)
    sm.write(MOVE)
    period = 1.0 / rate_hz
    stamps = []
    for _ in range(300):
        m = sm.read()
        t = m.stamp_s
        s = m.imu_stamp_s[0]
        assert m.imu_stamp_s == (s, s, s) and m.imu_valid == (True, True, True)
        # the latest sample taken at or before t − latency
        assert s <= t - latency_s + 1e-12 < s + period
        assert_close(s / period, round(s / period), atol=1e-9, what="on the IMU grid")
        stamps.append(s)
        sm.step()
    steps = np.diff(sorted(set(stamps)))
    assert_close(steps, np.full(len(steps), period), atol=1e-12, what="stamp steps")
    # before the first sample is old enough, the machine's rest before t = 0 is delivered
    assert stamps[0] == math.floor(-latency_s / period + 1e-9) * period


def test_readings_are_the_truth_at_the_sample_instant():
    """Noise-free IMUs read `imu_truth(link_motion(q, q̇, q̈))` of the ground truth at their
    sample's stamp, q̈ being GroundTruth.qdd of that step."""
    sm = _sim(dataclasses.replace(IDEAL, boom=ImuMount(2.0, 0.3, 0.05), stick=ImuMount(1.0, -0.1, -0.1)))
    sm.write(MOVE)
    truth = {0: sm.ground_truth()}
    mounts = sm.imu.mounts
    moving = 0
    for n in range(1, 1500):
        sm.step()
        gt = sm.ground_truth()
        truth[gt.step] = gt
        m = sm.read()
        step = round(m.imu_stamp_s[0] / sm.dt_s)
        if step < 0:
            continue
        g = truth[step]
        want = [imu_truth(b, mt) for b, mt in zip(link_motion(LK, g.q, g.qd, g.qdd), mounts)]
        got = [(m.gyro_rad_s[i], m.accel_x_m_s2[i], m.accel_y_m_s2[i]) for i in range(3)]
        assert_close(got, want, rtol=1e-12, atol=1e-10, what=f"step {n}")
        moving += abs(g.qd[1]) > 0.05
    assert moving > 500, "the arm moved"


def test_noisy_readings_match_truth_within_noise_and_bias():
    """Default figures, read at 100 Hz: reading − truth − the bias (ground truth of the model)
    is the white noise, within 6σ and with about its σ."""
    imu = ImuSettings(**ALL3)
    sm = _sim(imu, seed=11)
    sm.write(MOVE)
    truth = {0: sm.ground_truth()}
    errs = []
    for n in range(1, 3001):
        sm.step()
        truth[n] = sm.ground_truth()
        if n % 10:
            continue
        m = sm.read()
        g = truth[round(m.imu_stamp_s[0] / sm.dt_s)]
        want = [imu_truth(b, mt) for b, mt in zip(link_motion(LK, g.q, g.qd, g.qdd), sm.imu.mounts)]
        got = (m.gyro_rad_s, m.accel_x_m_s2, m.accel_y_m_s2)
        bias = sm.imu.bias
        errs.append([got[c][i] - want[i][c] - bias[3 * i + c] for i in range(3) for c in range(3)])
    errs = np.array(errs)
    sigma = np.tile([imu.gyro_sigma_rad_s, imu.accel_sigma_m_s2, imu.accel_sigma_m_s2], 3)
    assert (np.abs(errs) < 6 * sigma).all()
    assert_close(errs.std(axis=0), sigma, rtol=5.0 / math.sqrt(2 * len(errs)), what="noise about truth + bias")
    assert_close(np.array(sm.imu.turn_on_bias), np.array(sm.imu.bias), atol=6 * 1.3e-5 * math.sqrt(3.0),
                 what="walk over 3 s")


def test_imu_faults_reach_the_measurement_and_stale_repeats_the_imu_fields():
    faults = (Fault(kind="dropout", signal="imu", imu="rocker", start_s=0.1, duration_s=0.05),
              Fault(kind="stale", start_s=0.3, duration_s=0.02))
    sm = _sim(ImuSettings(**ALL3), faults)
    sm.write(MOVE)
    sm.run_until(0.12)
    m = sm.read()
    assert m.imu_valid == (True, True, False) and math.isnan(m.gyro_rad_s[2]) and math.isnan(m.imu_stamp_s[2])
    sm.run_until(0.299)
    before = sm.read()
    sm.run_until(0.31)
    stale = sm.read()
    assert stale.stamp_s == before.stamp_s and stale.imu_stamp_s == before.imu_stamp_s
    assert stale.gyro_rad_s == before.gyro_rad_s and stale.accel_y_m_s2 == before.accel_y_m_s2
    assert Measurement.checked(stale) == stale


def test_imus_do_not_change_the_other_sensors_or_the_plant():
    """The IMUs draw from their own stream (seed k = 3): pressures, strokes and the arm's motion
    are those of the same run without them."""
    a, b = _sim(ImuSettings(**ALL3), seed=8), _sim(ImuSettings(), seed=8)
    for sm in (a, b):
        sm.write(MOVE)
    for _ in range(100):
        a.advance(10)
        b.advance(10)
        ma, mb = a.read(), b.read()
        assert (ma.cap_v, ma.rod_v, ma.length_m, ma.stamp_s) == (mb.cap_v, mb.rod_v, mb.length_m, mb.stamp_s)
        assert a.ground_truth() == b.ground_truth()
    assert all(ma.imu_valid) and mb.imu_valid == (False, False, False)
    assert all(type(v) is float for v in ma.gyro_rad_s + ma.accel_x_m_s2 + ma.accel_y_m_s2 + ma.imu_stamp_s)
    assert all(type(v) is bool for v in ma.imu_valid)
    assert Measurement.checked(ma) == ma


def test_ground_truth_qdd_is_the_last_steps_acceleration():
    sm = _sim(ImuSettings())
    assert sm.ground_truth().qdd == (0.0, 0.0, 0.0)
    sm.write(MOVE)
    sm.advance(150)
    before = sm.ground_truth()
    sm.step()
    after = sm.ground_truth()
    assert_close(after.qdd, np.subtract(after.qd, before.qd) / sm.dt_s, rtol=1e-12, atol=1e-12, what="q̈")
    assert any(abs(x) > 1e-3 for x in after.qdd)


#: the shipped scenarios that fit link IMUs: the realistic-mismatch set (mounted a little off),
#: and the fault demonstration (mounted as drawn; its gyro dropout and stuck gyro)
MISMATCH_IMUS = ("free_motion", "loam_mismatch", "stiff_clay_mismatch")
WITH_IMUS = (*MISMATCH_IMUS, "faults")


@pytest.mark.parametrize("name", [n for n in shipped_scenarios() if n not in WITH_IMUS])
def test_shipped_scenarios_without_imus_read_none(name):
    """The scenarios from before the IMUs existed keep their sensors: no IMU, NaN fields."""
    sc = load_scenario(name)
    assert sc.sensors.imu == ImuSettings()
    sm = SimMachine(sc)
    assert sm.imu is None
    for _ in range(3):
        m = sm.read()
        assert m.imu_valid == (False, False, False)
        assert all(math.isnan(v) for v in m.gyro_rad_s + m.accel_x_m_s2 + m.accel_y_m_s2 + m.imu_stamp_s)
        sm.advance(50)
    assert NO_IMU.imu_valid == (False, False, False)


@pytest.mark.parametrize("name", MISMATCH_IMUS)
def test_the_mismatch_scenarios_fit_three_imus_a_little_off(name):
    """The realistic-mismatch scenarios fit all three IMUs, mid-link, each with a mounting
    angle of 0.5–1.5° the controller does not know, and their first reads are valid."""
    sc = load_scenario(name)
    assert sc.sensors.imu.fitted == (True, True, True)
    assert all(0.005 <= abs(mt.angle_rad) <= 0.03 for mt in sc.sensors.imu.mounts)
    assert SimMachine(sc).read().imu_valid == (True, True, True)


@pytest.mark.parametrize("rate_hz", [300.0, 1000.0])
def test_an_imu_period_that_is_not_a_whole_number_of_steps_samples_at_its_own_instants(rate_hz):
    """300 Hz on the 2 ms plant (the ADIS16470's 200 Hz alike): the noise-free boom gyro of
    sample k is the boom's rate at k / 300 s, linear between the plant steps around that instant
    — not the rate of the step after it. 1 kHz: two instants in every step, each kept (a step
    once captured only the first, and the ring lost the second)."""
    from sim.scripted import open_loop_dig

    quiet = ImuSettings(boom=ImuMount(), rate_hz=rate_hz, latency_s=0.0, gyro_noise_rad_s_rthz=0.0,
                        gyro_bias_rad_s=0.0, gyro_walk_rad_s_rts=0.0, accel_noise_m_s2_rthz=0.0,
                        accel_bias_m_s2=0.0, accel_walk_m_s2_rts=0.0)
    sc = load_scenario("loam").at_step(0.002)
    sc = dataclasses.replace(sc, sensors=dataclasses.replace(sc.sensors, imu=quiet))
    m = K.shipped_machine(sc.machine)
    q0, script = open_loop_dig(m)
    plant = SimMachine(sc, m, q0=q0)
    plant.write(Command(0, script[0][1]))
    rates = [0.0]
    checked = 0
    for n in range(1, 601):
        plant.advance(1)
        rates.append(plant.ground_truth().qd[0])
        if n % 2 == 0:
            k = math.floor(n * sc.step_s * rate_hz + 1e-9)
            at = k / rate_hz / sc.step_s
            i = math.floor(at)
            want = rates[i] + (at - i) * (rates[min(i + 1, n)] - rates[i])
            got = plant.read().gyro_rad_s[0]
            assert_close(got, want, rtol=1e-9, atol=1e-12)
            checked += abs(rates[min(i + 1, n)] - want) > 1e-7  # the step after would be off
    assert max(abs(r) for r in rates) > 0.02
    assert checked > 150 if rate_hz == 300.0 else checked == 0  # 1 kHz read at steps: step instants
