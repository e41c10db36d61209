"""Kalman wrench estimator on synthetic measurements (seeded; figures printed with -s).

Synthetic plant: a pose in the stroke-limited joint range, a known wrench, the ram forces that
hold it (`ram_forces_for_wrench`, with gravity), chamber pressures consistent with them (the
low side at 1 MPa back pressure), volts through the calibration, Gaussian noise of 0.5 % FS
(200 kPa) on each transducer. 100 Hz for 2 s unless stated.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
from conftest import MACHINES, assert_close

import kinematics as K
from controller.estimator import EstimatorConfig, estimator_init, estimator_step
from controller.sensing import SensingConfig, convert, sensing_init
from controller.types import Measurement, PressureCalibration

CAL = PressureCalibration(40e6)
CALS = (CAL, CAL, CAL)
P_BACK_PA = 1e6
SIGMA_P_PA = 0.005 * 40e6
DT_S = 0.01
T3 = (True, True, True)


def chamber_pressures(m: K.Machine, f) -> tuple[list[float], list[float]]:
    """(p_cap, p_rod), Pa, giving ram forces f with the low side at 1 MPa."""
    pc, pr = [], []
    for fi, c in zip(f, m.cylinders):
        p_cap, p_rod = (fi + P_BACK_PA * c.rod_area_m2) / c.cap_area_m2, P_BACK_PA
        if p_cap < P_BACK_PA:
            p_cap, p_rod = P_BACK_PA, (P_BACK_PA * c.cap_area_m2 - fi) / c.rod_area_m2
        pc.append(p_cap)
        pr.append(p_rod)
    return pc, pr


def measurement(m, k, q, wrench, rng, bias_pa=(0.0, 0.0, 0.0), valid=T3, payload_kg=0.0):
    f = K.ram_forces_for_wrench(m, q, wrench, True, payload_kg)
    pc, pr = chamber_pressures(m, f)
    n = rng.standard_normal(6) * SIGMA_P_PA
    cap = tuple(CAL.to_v(pc[i] + n[i] + bias_pa[i]) if valid[i] else math.nan for i in range(3))
    rod = tuple(CAL.to_v(pr[i] + n[3 + i]) if valid[i] else math.nan for i in range(3))
    return Measurement(k, k * DT_S, cap, rod, tuple(K.ram_lengths(m, q)), valid, valid, T3, CALS, CALS)


def good_poses(m: K.Machine, wrench, n: int, seed: int):
    """Seeded poses over the joint range where every pressure stays within 2…35 MPa-ish."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q = tuple(float(v) for v in rng.uniform(m.q_min, m.q_max))
        pc, pr = chamber_pressures(m, K.ram_forces_for_wrench(m, q, wrench))
        if max(pc + pr) < 35e6:
            out.append(q)
    return out


def run(m, q, wrench_at, n_ticks, seed, cfg=None, valid_at=None, bias_pa=(0.0, 0.0, 0.0), tangent=0.0, carrying=False, payload_kg=0.0):
    rng = np.random.default_rng(seed)
    sc = SensingConfig(m, control_period_s=DT_S)
    ec = cfg or EstimatorConfig(m, sample_period_s=DT_S)
    ss, es = sensing_init(), estimator_init(ec)
    out = []
    for k in range(n_ticks):
        valid = valid_at(k) if valid_at else T3
        meas = measurement(m, k, q, wrench_at(k), rng, bias_pa, valid, payload_kg)
        s, ss = convert(sc, ss, meas)
        e, es = estimator_step(ec, es, s, s.q_rad, tangent, carrying)
        out.append(e)
    return out


def force_err(ests, wrench_at):
    return np.array([math.hypot(e.wrench[0] - wrench_at(k)[0], e.wrench[1] - wrench_at(k)[1]) for k, e in enumerate(ests)])


def force_err_xy(ests, wrench_at):
    return np.array([(e.wrench[0] - wrench_at(k)[0], e.wrench[1] - wrench_at(k)[1]) for k, e in enumerate(ests)])


def settling_ticks(err_xy, band, window=10):
    """First tick after which |mean of the (Fx, Fy) error over ``window`` ticks (0.1 s)| ≤ band."""
    kern = np.ones(window) / window
    sx = np.convolve(err_xy[:, 0], kern)[: len(err_xy)]
    sy = np.convolve(err_xy[:, 1], kern)[: len(err_xy)]
    err = np.hypot(sx, sy)
    bad = np.nonzero(err > band)[0]
    return 0 if bad.size == 0 else int(bad[-1]) + 1


W0 = (40e3, -20e3, 0.0)  # N, N, N·m: soil pushes the bucket forward and down


@pytest.mark.parametrize("name", MACHINES)
def test_converges_to_true_wrench(name):
    m = K.shipped_machine(name)
    settle, rms = [], []
    for j, q in enumerate(good_poses(m, W0, 6, seed=1)):
        ests = run(m, q, lambda k: W0, 200, seed=100 + j)
        err = force_err(ests, lambda k: W0)
        settle.append(settling_ticks(force_err_xy(ests, lambda k: W0), 0.1 * math.hypot(W0[0], W0[1]), window=25) * DT_S)
        rms.append(float(np.sqrt(np.mean(err[100:] ** 2))))
        assert all(e.used == T3 and e.nis_dof == 3 for e in ests)
    print(f"\n[{name}] settling (|0.25 s mean ΔF| within 10 % of |F| = 4.5 kN) s: {np.round(settle, 2)}; steady RMS |ΔF| N: {np.round(rms)}")
    assert max(settle) <= 0.2
    assert max(rms) <= 3000.0  # ≈ 7 % of |F|; see the report for the figures


def test_step_is_tracked():
    m = K.default_machine()
    w1 = (60e3, -10e3, 0.0)
    wrench_at = lambda k: W0 if k < 100 else w1  # noqa: E731
    q = good_poses(m, w1, 1, seed=2)[0]
    ests = run(m, q, wrench_at, 200, seed=3)
    err = force_err_xy(ests, wrench_at)[100:]
    step = math.hypot(w1[0] - W0[0], w1[1] - W0[1])
    t_settle = settling_ticks(err, 0.1 * step) * DT_S
    print(f"\nstep of {step / 1e3:.1f} kN: |0.1 s mean ΔF| settles within 10 % of the step in {t_settle:.2f} s")
    assert t_settle <= 0.2


def test_drop_one_cylinder_keeps_force_under_mz_zero():
    m = K.default_machine()
    q = good_poses(m, W0, 1, seed=4)[0]
    valid_at = lambda k: T3 if k < 100 else (False, True, True)  # noqa: E731
    ests = run(m, q, lambda k: W0, 200, seed=5, valid_at=valid_at)
    late = ests[130:]
    assert all(e.used == (False, True, True) and e.pseudo == ("Mz=0",) and e.nis_dof == 3 for e in late)
    err = force_err(ests, lambda k: W0)[130:]
    print(f"\nboom dropped: RMS |ΔF| = {np.sqrt(np.mean(err**2)):.0f} N, |Mz| ≤ {max(abs(e.wrench[2]) for e in late):.0f} N·m")
    assert np.sqrt(np.mean(err**2)) <= 3000.0
    assert max(abs(e.wrench[2]) for e in late) <= 3000.0


def test_one_cylinder_with_known_direction_recovers_force():
    m = K.default_machine()
    gamma0 = 0.3
    cfg = EstimatorConfig(m, sample_period_s=DT_S, digging_angle_rad=gamma0)
    # digging force −F at γ0 from the tangent ⇒ tangent = angle(−F) − γ0
    tangent = math.atan2(-W0[1], -W0[0]) - gamma0
    q = good_poses(m, W0, 1, seed=6)[0]
    ests = run(m, q, lambda k: W0, 200, seed=7, cfg=cfg, valid_at=lambda k: (False, False, True), tangent=tangent)
    e = ests[-1]
    assert e.used == (False, False, True) and e.pseudo == ("Mz=0", "u×F=0")
    err = force_err(ests, lambda k: W0)
    rms = float(np.sqrt(np.mean(err[100:] ** 2)))
    print(f"\nbucket alone: RMS |ΔF| = {rms:.0f} N; γ = {e.digging_angle_rad:.4f} rad (configured {gamma0})")
    assert rms <= 0.05 * math.hypot(W0[0], W0[1])
    assert abs(e.digging_angle_rad - gamma0) <= 0.02


def test_none_valid_covariance_grows_monotonically():
    m = K.default_machine()
    q = good_poses(m, W0, 1, seed=8)[0]
    ests = run(m, q, lambda k: W0, 150, seed=9, valid_at=lambda k: T3 if k < 50 else (False, False, False))
    tr = [np.trace(np.array(e.covariance)) for e in ests[50:]]
    assert all(b > a for a, b in zip(tr, tr[1:]))
    assert all(e.wrench == ests[50].wrench and e.nis_dof == 0 and math.isnan(e.nis) for e in ests[50:])


def test_nis_is_chi2_consistent_and_flags_bias():
    m = K.default_machine()
    # consistency needs the data to follow the model: no dynamics term (static synthetic data) and
    # a true wrench that is a random walk with the filter's own Q (small, to stay in range)
    cfg = EstimatorConfig(
        m, sample_period_s=DT_S, dynamics_torque_nm=(0.0, 0.0, 0.0),
        force_rate_noise_n_per_sqrt_s=2e3, moment_rate_noise_nm_per_sqrt_s=2e3,
    )
    n = 2000
    rng = np.random.default_rng(10)
    qf = cfg.force_rate_noise_n_per_sqrt_s * math.sqrt(DT_S)
    qm = cfg.moment_rate_noise_nm_per_sqrt_s * math.sqrt(DT_S)
    steps = rng.standard_normal((n, 3)) * (qf, qf, qm)
    walk = np.array(W0) + np.cumsum(steps, axis=0)
    q = good_poses(m, W0, 1, seed=11)[0]
    healthy = run(m, q, lambda k: tuple(walk[k]), n, seed=12, cfg=cfg)
    nis = np.array([e.nis for e in healthy[20:]])
    # mean of N χ²(3) draws: 3 ± 3·sqrt(2·3/N) ≈ 3 ± 0.17 (3σ) for N = 1980
    print(f"\nhealthy mean NIS = {nis.mean():.3f} (dof 3)")
    assert 2.6 <= nis.mean() <= 3.4
    # A bias present from the start is absorbed into the wrench (3 rows, 3 states: no redundancy);
    # what NIS sees is its onset. Stick cap +3 MPa (15σ) from t = 10 s on.
    onset = n // 2
    biased = run_biased(m, q, walk, n, onset, cfg)
    nis_b = np.array([e.nis for e in biased[onset : onset + 50]])
    print(f"stick cap +3 MPa bias from 10 s: mean NIS over the next 0.5 s = {nis_b.mean():.1f}, first tick {nis_b[0]:.0f}")
    assert nis_b[0] >= 100.0
    assert nis_b.mean() >= 10.0


def run_biased(m, q, walk, n, onset, cfg):
    rng = np.random.default_rng(12)
    sc = SensingConfig(m, control_period_s=DT_S)
    ss, es = sensing_init(), estimator_init(cfg)
    out = []
    for k in range(n):
        bias = (0.0, 3e6, 0.0) if k >= onset else (0.0, 0.0, 0.0)
        s, ss = convert(sc, ss, measurement(m, k, q, tuple(walk[k]), rng, bias))
        e, es = estimator_step(cfg, es, s, s.q_rad, 0.0, False)
        out.append(e)
    return out


def test_payload_estimate_when_carrying():
    m = K.default_machine()
    payload = 1500.0
    q = good_poses(m, (0.0, 0.0, 0.0), 1, seed=13)[0]
    ests = run(m, q, lambda k: (0.0, 0.0, 0.0), 400, seed=14, carrying=True, payload_kg=payload)
    print(f"\npayload estimate after 4 s: {ests[-1].payload_kg:.1f} kg (true {payload})")
    assert abs(ests[-1].payload_kg - payload) <= 0.03 * payload
    held = run(m, q, lambda k: (0.0, 0.0, 0.0), 50, seed=14, carrying=False, payload_kg=payload)
    assert held[-1].payload_kg == 0.0


def test_scalar_backend_agrees_with_filterpy():
    m = K.default_machine()
    q = good_poses(m, W0, 1, seed=15)[0]
    pattern = [T3, (False, True, True), (False, False, True), (False, False, False)]
    valid_at = lambda k: pattern[(k // 25) % 4]  # noqa: E731
    a = run(m, q, lambda k: W0, 200, seed=16, cfg=EstimatorConfig(m, sample_period_s=DT_S, backend="filterpy"), valid_at=valid_at, tangent=0.4)
    b = run(m, q, lambda k: W0, 200, seed=16, cfg=EstimatorConfig(m, sample_period_s=DT_S, backend="scalar"), valid_at=valid_at, tangent=0.4)
    for ea, eb in zip(a, b):
        assert_close(eb.wrench, ea.wrench, rtol=1e-9, atol=1e-6, what="wrench")
        assert_close(eb.covariance, ea.covariance, rtol=1e-9, atol=1e-3, what="covariance")
        if ea.nis_dof:
            assert_close(eb.nis, ea.nis, rtol=1e-9, atol=1e-12, what="nis")
        assert ea.used == eb.used and ea.pseudo == eb.pseudo and ea.nis_dof == eb.nis_dof


@pytest.mark.parametrize("backend", ["filterpy", "scalar"])
def test_nan_and_garbage_do_not_raise(backend):
    m = K.default_machine()
    cfg = EstimatorConfig(m, sample_period_s=DT_S, backend=backend)
    q = good_poses(m, W0, 1, seed=17)[0]
    rng = np.random.default_rng(18)
    s, _ = convert(SensingConfig(m), sensing_init(), measurement(m, 0, q, W0, rng))
    es = estimator_init(cfg)
    for qq, tan in [((math.nan, 0.0, 0.0), 0.0), (q, math.nan), (q, math.inf), ((1e9, 1e9, 1e9), 0.0), (None, "x"), (q, None)]:
        e, es2 = estimator_step(cfg, es, s, qq, tan, False)
        assert all(math.isfinite(v) for v in e.wrench)
    bad = s._replace(ram_force_n=(math.inf, math.nan, 1e300))
    e, _ = estimator_step(cfg, es, bad, q, 0.0, True)
    assert all(math.isfinite(v) for v in e.wrench)


def test_replay_is_deterministic():
    m = K.default_machine()
    q = good_poses(m, W0, 1, seed=19)[0]
    a = run(m, q, lambda k: W0, 100, seed=20)
    b = run(m, q, lambda k: W0, 100, seed=20)
    assert a == b


def test_inertia_is_taken_out_on_a_swinging_arm():
    """The arm swings at 0.7 Hz (0.05 / 0.15 / 0.3 rad on boom / stick / bucket) under a
    constant wrench; the ram forces are those of the full dynamics, M q̈ + C q̇ + g − Jᵀ F
    (`kinematics.dynamics`), with transducer noise (seeded; a noise-free constant back pressure
    would read as a stuck sensor). The quasi-static filter carries the inertia as error; with
    the inertia term what is left is the joint observers' lag and the noise. Measured (default
    machine, |F| = 44.7 kN): 17.0 kN quasi-static, 4.4 kN with the inertia term."""
    from kinematics.dynamics import Inertia, inertial_torques
    from kinematics.geometry import moment_arm_linkage

    m = K.default_machine()
    inertia = Inertia.of(m)
    w = 2 * math.pi * 0.7
    amp = (0.05, 0.15, 0.3)
    wrench = W0
    sc = SensingConfig(m, control_period_s=DT_S)
    rms = {}
    for dyn in (False, True):
        rng = np.random.default_rng(4)
        ec = EstimatorConfig(m, sample_period_s=DT_S, dynamics=dyn, backend="scalar")
        ss, es = sensing_init(), estimator_init(ec)
        err = []
        for k in range(300):
            t = k * DT_S
            q = tuple(m.q_ref[i] + amp[i] * math.sin(w * t) for i in range(3))
            qd = tuple(amp[i] * w * math.cos(w * t) for i in range(3))
            qdd = tuple(-amp[i] * w * w * math.sin(w * t) for i in range(3))
            tin = inertial_torques(inertia, q[1], q[2], qd, qdd)
            f = [fi + ti / moment_arm_linkage(m.linkage, i, q[i]) for i, (fi, ti) in enumerate(zip(K.ram_forces_for_wrench(m, q, wrench), tin))]
            pc, pr = chamber_pressures(m, f)
            n = rng.standard_normal(6) * SIGMA_P_PA
            cap = tuple(CAL.to_v(p + n[i]) for i, p in enumerate(pc))
            rod = tuple(CAL.to_v(p + n[3 + i]) for i, p in enumerate(pr))
            meas = Measurement(k, t, cap, rod, tuple(K.ram_lengths(m, q)), T3, T3, T3, CALS, CALS)
            s, ss = convert(sc, ss, meas)
            e, es = estimator_step(ec, es, s, s.q_rad, 0.0, False)
            assert s.reasons == ()
            if k >= 150:
                err.append(math.hypot(e.wrench[0] - wrench[0], e.wrench[1] - wrench[1]))
        rms[dyn] = float(np.sqrt(np.mean(np.square(err))))
    size = math.hypot(wrench[0], wrench[1])
    print(f"\nRMS |ΔF| quasi-static {rms[False]:.0f} N, with inertia {rms[True]:.0f} N (|F| = {size:.0f} N)")
    assert rms[True] < 0.3 * rms[False]
    assert rms[True] < 0.1 * size


# Every documented parameter of EstimatorConfig and values it must refuse, with the field named.
_BAD_CONFIG = {
    "machine": (None, "default", 3.0),
    "sample_period_s": (0.0, -0.01, math.nan, math.inf, True, "0.01", None),
    "force_rate_noise_n_per_sqrt_s": (0.0, -1.0, math.nan, math.inf, True, "5e4", None),
    "moment_rate_noise_nm_per_sqrt_s": (0.0, -1.0, math.nan, math.inf, True, None),
    "pressure_noise_pa": (-1.0, math.nan, math.inf, True, "2e5", None),
    "dynamics_torque_nm": ((1.0, 2.0), (1.0, 2.0, 3.0, 4.0), (1.0, -1.0, 1.0), (1.0, math.nan, 1.0), (True, 1.0, 1.0), "abc", 5.0, None),
    "pseudo_moment_sigma_nm": (0.0, -1.0, math.nan, True, None),
    "pseudo_perp_sigma_n": (0.0, -1.0, math.inf, True, None),
    "digging_angle_rad": (math.nan, math.inf, True, "0.3", None),
    "initial_sigma_n": (0.0, -1.0, math.nan, True, None),
    "initial_sigma_nm": (0.0, -1.0, math.inf, True, None),
    "payload_time_constant_s": (0.0, -0.5, math.nan, True, None),
    "gravity": ("no", "False", 1, 0.0, None),
    "dynamics": ("no", "False", 1, 0.0, None),
    "jerk_density": ((0.5, 2.0), (0.0, 2.0, 2.0), (0.5, -2.0, 2.0), (0.5, math.nan, 2.0), (True, 2.0, 2.0), "abc", 2.0, None),
    "backend": ("numpy", "", None, ("scalar",)),
}


def test_every_documented_config_parameter_is_checked():
    """The Parameters section of `EstimatorConfig` names exactly the constructor's fields, and
    each has bad values in `_BAD_CONFIG` (python-control's test for undocumented arguments)."""
    doc = EstimatorConfig.__doc__.split("Parameters\n    ----------\n", 1)[1]
    # parameter lines are indented four spaces, their descriptions eight
    documented = {n for line in doc.splitlines() if re.match(r"    \w", line) for n in re.findall(r"(\w+) :", line)}
    fields = {f.name for f in dataclasses.fields(EstimatorConfig) if f.init}
    assert documented == fields
    assert set(_BAD_CONFIG) == fields


def test_config_rejects_bad_values_naming_the_field():
    """Every bad value in `_BAD_CONFIG` raises a ValueError whose message starts with the field."""
    m = K.default_machine()
    wrong = []
    for name, values in _BAD_CONFIG.items():
        for value in values:
            try:
                EstimatorConfig(**{"machine": m, name: value})
                wrong.append(f"{name}={value!r}: accepted")
            except ValueError as exc:
                if not str(exc).startswith(f"{name}: "):
                    wrong.append(f"{name}={value!r}: {exc}")
            except Exception as exc:  # noqa: BLE001 - any other error is the finding
                wrong.append(f"{name}={value!r}: {type(exc).__name__}: {exc}")
    assert not wrong, "\n".join(wrong)


def test_config_rejects_a_singular_measurement_noise():
    with pytest.raises(ValueError, match=r"^pressure_noise_pa, dynamics_torque_nm: "):
        EstimatorConfig(K.default_machine(), pressure_noise_pa=0.0, dynamics_torque_nm=(0.0, 1.0, 1.0))
    EstimatorConfig(K.default_machine(), pressure_noise_pa=0.0)  # σ_dyn alone keeps R regular
