"""Kalman wrench estimator on synthetic measurements (seeded; figures printed with -s).

Synthetic plant: a pose in the stroke-limited joint range, a known wrench, the ram forces that
hold it (`ram_forces_for_wrench`, with gravity), chamber pressures consistent with them (the
low side at 1 MPa back pressure), volts through the calibration, Gaussian noise of 0.5 % FS
(200 kPa) on each transducer. 100 Hz for 2 s unless stated.

Settling (`settling_tick`) is the tick from which the mean (Fx, Fy) error over every full
trailing window stays inside the band to the end of the record; only full windows count (no
zero padding). The settling tests start outside the band and take their bounds from the
filter's design: the steady state of the model in the estimator's module docstring
(`steady_state_filter`) gives the noise-free error response, and `design_settling` brackets
the noisy record's settling tick by that response's settling into half and one and a half
bands (the noise of the window mean stays below half a band in these cases).

Tests that run many ticks use the scalar back end (the one the control loop runs; it equals
filterpy's to 1e-9, `test_scalar_backend_agrees_with_filterpy`).

The swinging-arm test takes its joint torques from `Lagrangian`, an Euler–Lagrange model built
here from pin positions, masses and slender-body inertias without `kinematics.dynamics`;
`test_lagrangian_torques_agree_with_kinematics_dynamics` holds the two to each other.
"""

from __future__ import annotations

import dataclasses
import math
import re

import numpy as np
import pytest
import scipy.linalg
from conftest import MACHINES, assert_close

import kinematics as K
from kinematics.friction import CylinderFriction
from controller.estimator import EstimatorConfig
from controller.estimator import init as estimator_init
from controller.estimator import step as estimator_step
from controller.sensing import SensingConfig
from controller.sensing import init as sensing_init
from controller.sensing import step as convert
from controller.types import Measurement, PressureCalibration
from kinematics.statics import G_ACC

CAL = PressureCalibration(40e6)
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
    return Measurement(k, k * DT_S, cap, rod, tuple(K.ram_lengths(m, q)), valid, valid, T3)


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


def step_sensing(m: K.Machine) -> SensingConfig:
    """Sensing for the synthetic one-tick wrench steps: the rate check (200 MPa/s) would hold a
    pressure step no hydraulics can make back as a ``jump`` and then flag it as a ``step``
    fault, and the estimate would lose those cylinders for two ticks; with ṗ_max out of the way
    the estimator's own response is what is measured. W0 loads the mini's chambers beyond its
    port relief (22 MPa), which the sensing takes for a transducer fault (``out_of_range``): the
    noise allowance is widened to keep the physical range out of the way too."""
    return SensingConfig(m, control_period_s=DT_S, max_pressure_rate_pa_per_s=1e12, pressure_noise_pa=20e6)


def run(m, q, wrench_at, n_ticks, seed, cfg=None, valid_at=None, bias_pa=(0.0, 0.0, 0.0), tangent=0.0, carrying=False,
        payload_kg=0.0, sc=None, state=None, empty=False, final_state=None):
    rng = np.random.default_rng(seed)
    sc = sc or SensingConfig(m, control_period_s=DT_S)
    ec = cfg or EstimatorConfig(m, sample_period_s=DT_S)
    ss, es = sensing_init(sc), state or estimator_init(ec)
    out = []
    for k in range(n_ticks):
        valid = valid_at(k) if valid_at else T3
        meas = measurement(m, k, q, wrench_at(k), rng, bias_pa, valid, payload_kg)
        s, ss = convert(sc, ss, meas)
        e, es = estimator_step(ec, es, s, s.q_rad, tangent, carrying, empty=empty)
        out.append(e)
    if final_state is not None:
        final_state.append(es)
    return out


def force_err(ests, wrench_at):
    return np.array([math.hypot(e.wrench[0] - wrench_at(k)[0], e.wrench[1] - wrench_at(k)[1]) for k, e in enumerate(ests)])


def force_err_xy(ests, wrench_at):
    return np.array([(e.wrench[0] - wrench_at(k)[0], e.wrench[1] - wrench_at(k)[1]) for k, e in enumerate(ests)])


def windowed_error(err_xy, window):
    """|mean (Fx, Fy) error| over each full trailing window: entry j is the window of ticks
    j … j + window − 1 (it ends at tick j + window − 1); len(err_xy) − window + 1 entries."""
    e = np.asarray(err_xy, dtype=float)
    if not 1 <= window <= len(e):
        raise ValueError(f"window: {window} ticks for a record of {len(e)}")
    c = np.cumsum(np.vstack([np.zeros((1, 2)), e]), axis=0)
    mean = (c[window:] - c[:-window]) / window
    return np.hypot(mean[:, 0], mean[:, 1])


def settling_tick(err_xy, band, window):
    """The first tick k from which every full window ending at k or later has its mean (Fx, Fy)
    error within ``band``; ``window − 1`` if all are, ``len(err_xy)`` if the last one is not."""
    bad = np.nonzero(windowed_error(err_xy, window) > band)[0]
    return window - 1 if bad.size == 0 else int(bad[-1]) + window


def steady_state_filter(cfg: EstimatorConfig, q) -> tuple[np.ndarray, np.ndarray]:
    """(A, P) of the wrench filter in steady state at the fixed pose ``q``, from the model of
    the estimator's module docstring: H row i = (J0i, J1i, 1), R_ii = (dL_i/dq_i σ_f,i)² +
    σ_dyn,i², Q = diag(q_F², q_F², q_M²)·Δt; the prior covariance P⁻ from the DARE, the gain
    K = P⁻Hᵀ(HP⁻Hᵀ + R)⁻¹, the error transition A = I − KH and the posterior P = A P⁻."""
    m = cfg.machine
    J = np.array(K.jacobian(m, q))
    H = np.column_stack([J[0], J[1], np.ones(3)])
    arms = np.array(K.moment_arms(m, q))
    R = np.diag((arms * np.array(cfg.force_sigma_n())) ** 2 + np.square(cfg.dynamics_torque_nm))
    qf, qm = cfg.force_rate_noise_n_per_sqrt_s, cfg.moment_rate_noise_nm_per_sqrt_s
    Q = np.diag([qf * qf, qf * qf, qm * qm]) * cfg.sample_period_s
    P_prior = scipy.linalg.solve_discrete_are(np.eye(3), H.T, Q, R)
    gain = P_prior @ H.T @ np.linalg.inv(H @ P_prior @ H.T + R)
    A = np.eye(3) - gain @ H
    return A, A @ P_prior


def design_settling(A, e_first, lead: int, n: int, band: float, window: int) -> tuple[int, int]:
    """Bracket (lo, hi) of the settling tick from the noise-free design response: ``lead``
    ticks at the error ``e_first`` (wrench, N, N, N·m), then ``n`` updates e ← A e. While the
    noise of the window mean stays below band/2, the noisy record is still outside the band
    while the noise-free one is outside 1.5·band (lo), and inside once it is inside band/2 (hi)."""
    e = np.asarray(e_first, dtype=float)
    rec = [e[:2]] * lead
    for _ in range(n):
        e = A @ e
        rec.append(e[:2])
    rec = np.array(rec)
    return settling_tick(rec, 1.5 * band, window), settling_tick(rec, 0.5 * band, window)


W0 = (40e3, -20e3, 0.0)  # N, N, N·m: soil pushes the bucket forward and down
WINDOW = 10  # ticks: settling is judged on the 0.1 s mean error
CHIP_TIME_S = 0.2  # τ of the chip failures the filter must follow (estimator module docstring)


def test_settling_tick_on_synthetic_errors():
    """`settling_tick` on sequences with a known answer, worked by hand."""
    # 50·0.5^k along x, band 1: 50/2⁵ = 1.56 > 1, 50/2⁶ = 0.78 → tick 6
    decay = np.array([(50.0 * 0.5**k, 0.0) for k in range(60)])
    assert settling_tick(decay, 1.0, 1) == 6
    # window 4: the mean over k−3 … k is 50·0.5^(k−3)·1.875/4 ≤ 1 from k = 8 on (k = 7: 1.46)
    assert settling_tick(decay, 1.0, 4) == 8
    # leaving the band again late: 3 N at ticks 40 and 41 puts the windows ending at 41, 42, 43
    # at 1.5 N; the one ending at 44 holds only tick 41 (0.75 N)
    late = decay.copy()
    late[40:42, 0] += 3.0
    assert settling_tick(late, 1.0, 4) == 44
    # still outside at the end: the record never settles
    tail = decay.copy()
    tail[-1, 1] = 10.0
    assert settling_tick(tail, 1.0, 4) == len(tail)
    # no zero padding: a constant 19 kN error reads 19 kN in the first window, not 1.9 kN
    const = np.tile((19e3, 0.0), (200, 1))
    assert_close(windowed_error(const, 10), np.full(191, 19e3), rtol=1e-12, what="windowed constant error")
    assert settling_tick(const, 4.5e3, 10) == 200
    # inside from the first full window on; the mean is of the error vector (±10 N cancel)
    assert settling_tick(np.zeros((20, 2)), 1.0, 5) == 4
    assert settling_tick(np.array([(10.0 * (-1) ** k, 0.0) for k in range(20)]), 1.0, 2) == 1
    with pytest.raises(ValueError, match="window"):
        windowed_error(decay[:3], 4)


@pytest.mark.parametrize("name", MACHINES)
def test_converges_to_true_wrench(name):
    """Contact onset at six seeded poses: the filter has settled on a zero wrench for 0.5 s when
    W0 (|F| = 44.7 kN) comes on in one tick. The 0.1 s mean error starts 9× outside a band of
    10 % of |F| (the window ending at the step tick still holds nine ticks from before it) and
    settles within the design bracket (`design_settling`) and within the chip-failure time
    (0.2 s). Steady RMS over the last second ≤ 3 kN (≈ 7 % of |F|) and within the design's own
    σ radius √(P_xx + P_yy) (`steady_state_filter`). Measured: settled 0.08–0.09 s after the
    onset, design 0.08–0.09 s (mini 0.09 s, design 0.08–0.10 s); steady RMS 1.2–1.5 kN against
    σ radii of 1.4–2.3 kN (mini 0.2 kN against 3.0–4.0 kN)."""
    m = K.shipped_machine(name)
    k_step = 50
    wrench_at = lambda k: (0.0, 0.0, 0.0) if k < k_step else W0  # noqa: E731
    band = 0.1 * math.hypot(W0[0], W0[1])
    cfg = EstimatorConfig(m, sample_period_s=DT_S, backend="scalar")
    settle, bracket, rms = [], [], []
    for j, q in enumerate(good_poses(m, W0, 6, seed=1)):
        ests = run(m, q, wrench_at, 200, seed=100 + j, cfg=cfg, sc=step_sensing(m))
        assert all(e.used == T3 and e.nis_dof == 3 for e in ests)
        err = force_err_xy(ests[k_step - WINDOW + 1:], lambda k: W0)
        A, P = steady_state_filter(cfg, q)
        lo, hi = design_settling(A, np.subtract((0.0, 0.0, 0.0), W0), WINDOW - 1, len(err) - WINDOW + 1, band, WINDOW)
        assert windowed_error(err, WINDOW)[0] > 5 * band
        k = settling_tick(err, band, WINDOW)
        assert lo <= k <= hi, (j, lo, k, hi)
        settle.append((k - WINDOW + 1) * DT_S)
        bracket.append(((lo - WINDOW + 1) * DT_S, (hi - WINDOW + 1) * DT_S))
        rms.append(float(np.sqrt(np.mean(force_err(ests, wrench_at)[100:] ** 2))))
        assert rms[-1] <= math.sqrt(P[0, 0] + P[1, 1])
    print(f"\n[{name}] settled (0.1 s mean within 4.5 kN) s after the onset: {np.round(settle, 2)}, design {bracket}; steady RMS |ΔF| N: {np.round(rms)}")
    assert max(settle) <= CHIP_TIME_S
    assert max(rms) <= 3000.0


def test_step_is_tracked():
    """A step W0 → (60, −10, 0) kN (22.4 kN) after 1 s at one seeded pose: the 0.1 s mean error,
    9× outside a band of 10 % of the step at the step tick, settles into it within the design
    bracket and the chip-failure time (0.2 s). Measured: 20.0 kN at the step, settled 0.09 s
    after it (design 0.08–0.09 s)."""
    m = K.default_machine()
    w1 = (60e3, -10e3, 0.0)
    k_step = 100
    wrench_at = lambda k: W0 if k < k_step else w1  # noqa: E731
    q = good_poses(m, w1, 1, seed=2)[0]
    cfg = EstimatorConfig(m, sample_period_s=DT_S, backend="scalar")
    ests = run(m, q, wrench_at, 200, seed=3, cfg=cfg, sc=step_sensing(m))
    assert all(e.used == T3 for e in ests)
    step = math.hypot(w1[0] - W0[0], w1[1] - W0[1])
    band = 0.1 * step
    err = force_err_xy(ests[k_step - WINDOW + 1:], lambda k: w1)
    lo, hi = design_settling(steady_state_filter(cfg, q)[0], np.subtract(W0, w1), WINDOW - 1, len(err) - WINDOW + 1, band, WINDOW)
    first = windowed_error(err, WINDOW)[0]
    k = settling_tick(err, band, WINDOW)
    t_settle = (k - WINDOW + 1) * DT_S
    print(f"\nstep of {step / 1e3:.1f} kN: 0.1 s mean error {first / 1e3:.1f} kN at the step, within 10 % of the step "
          f"{t_settle:.2f} s after it (design {(lo - WINDOW + 1) * DT_S:.2f}–{(hi - WINDOW + 1) * DT_S:.2f} s)")
    assert first > 5 * band
    assert lo <= k <= hi
    assert t_settle <= CHIP_TIME_S


@pytest.mark.parametrize("name", MACHINES)
def test_settling_follows_the_design_time_constant(name):
    """A slow filter (q_F = q_M = 2 kN/√s: time constants of 10–25 ticks at these poses, where
    the default filter's are about one tick) initialised far from the truth — mean zero with
    its own steady-state covariance while W0 acts — settles into 10 % of |F| within the design
    bracket: a filter whose gain is off by a factor of two misses it. Measured (default): ticks
    33 and 15 in brackets 23–47 and 12–20; (mini) 58 and 51 in 49–75 and 43–65."""
    m = K.shipped_machine(name)
    cfg = EstimatorConfig(m, sample_period_s=DT_S, force_rate_noise_n_per_sqrt_s=2e3, moment_rate_noise_nm_per_sqrt_s=2e3, backend="scalar")
    band = 0.1 * math.hypot(W0[0], W0[1])
    out = []
    for j, q in enumerate(good_poses(m, W0, 2, seed=1)):
        A, P = steady_state_filter(cfg, q)
        state = estimator_init(cfg)._replace(P=tuple(P.ravel().tolist()))
        ests = run(m, q, lambda k: W0, 150, seed=7 + j, cfg=cfg, state=state, sc=step_sensing(m))
        err = force_err_xy(ests, lambda k: W0)
        lo, hi = design_settling(A, np.subtract((0.0, 0.0, 0.0), W0), 0, len(err), band, WINDOW)
        k = settling_tick(err, band, WINDOW)
        tau = -1.0 / math.log(max(abs(np.linalg.eigvals(A))))
        out.append((round(tau, 1), lo, k, hi))
        assert windowed_error(err, WINDOW)[0] > 2 * band
        assert lo <= k <= hi, out[-1]
    print(f"\n[{name}] (time constant ticks, design lo, settled, design hi): {out}")


@pytest.mark.parametrize("dropped", K.CYLINDER_NAMES)
def test_drop_one_cylinder_keeps_force_under_mz_zero(dropped):
    """One cylinder's pressures lost after 1 s (boom, stick or bucket): the two others plus
    Mz = 0 carry the force. RMS |ΔF| ≤ 3 kN and within the filter's own σ radius
    √(P_xx + P_yy) (it must not claim more than it knows; the synthetic data carry no σ_dyn, so
    it is conservative here). Measured: RMS 1.20 / 0.81 / 1.09 kN with boom / stick / bucket
    dropped, against σ radii of 1.60 / 1.13 / 1.32 kN; |Mz| ≤ 20 N·m."""
    m = K.default_machine()
    i = K.CYLINDER_NAMES.index(dropped)
    valid = tuple(j != i for j in range(3))
    q = good_poses(m, W0, 1, seed=4)[0]
    valid_at = lambda k: T3 if k < 100 else valid  # noqa: E731
    ests = run(m, q, lambda k: W0, 200, seed=5, cfg=EstimatorConfig(m, sample_period_s=DT_S, backend="scalar"), valid_at=valid_at)
    late = ests[130:]
    assert all(e.used == valid and e.pseudo == ("Mz=0",) and e.nis_dof == 3 for e in late)
    rms = float(np.sqrt(np.mean(force_err(ests, lambda k: W0)[130:] ** 2)))
    sigma = float(np.sqrt(np.mean([e.covariance[0][0] + e.covariance[1][1] for e in late])))
    mz = max(abs(e.wrench[2]) for e in late)
    print(f"\n{dropped} dropped: RMS |ΔF| = {rms:.0f} N (filter's σ radius {sigma:.0f} N), |Mz| ≤ {mz:.0f} N·m")
    assert rms <= 3000.0
    assert rms <= sigma
    assert mz <= 3000.0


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


def test_one_cylinder_without_direction_holds_what_it_cannot_see():
    """Bucket cylinder alone after 1 s and no path tangent (NaN), so the direction u of the
    force is unknown: of the one-cylinder rows (module docstring: the cylinder, Mz = 0,
    u × F = 0) only the two that need no u are applied — 2 rows for 3 states. What they cannot
    see is the force along n ⊥ (J02, J12), the direction that turns the bucket joint not at
    all: the estimate holds its last value along n (a random walk without measurements), its
    variance there grows by exactly q_F²Δt a tick, and the part the bucket cylinder does see
    is still tracked. Nothing is NaN. Measured: the n error 0.45 kN, frozen to 1e-10 N; the
    growth 1.0000 q_F²Δt a tick; the seen part 0.66 kN RMS (filter σ 0.84 kN)."""
    m = K.default_machine()
    cfg = EstimatorConfig(m, sample_period_s=DT_S, backend="scalar")
    q = good_poses(m, W0, 1, seed=4)[0]
    ests = run(m, q, lambda k: W0, 300, seed=5, cfg=cfg, valid_at=lambda k: T3 if k < 100 else (False, False, True), tangent=math.nan)
    late = ests[150:]
    for e in late:
        assert e.used == (False, False, True) and e.pseudo == ("Mz=0",) and e.nis_dof == 2
        assert all(math.isfinite(v) for v in (*e.wrench, *np.ravel(e.covariance), e.nis, e.digging_force_n, e.digging_angle_rad))
    J = np.array(K.jacobian(m, q))
    seen = np.array([J[0][2], J[1][2]]) / math.hypot(J[0][2], J[1][2])
    n = np.array([-seen[1], seen[0]])
    err = force_err_xy(late, lambda k: W0)
    held = err @ n
    var_n = np.array([n @ np.array(e.covariance)[:2, :2] @ n for e in late])
    growth = np.diff(var_n) / (cfg.force_rate_noise_n_per_sqrt_s**2 * DT_S)
    rms_seen = float(np.sqrt(np.mean((err @ seen) ** 2)))
    sigma_seen = float(np.sqrt(np.mean([seen @ np.array(e.covariance)[:2, :2] @ seen for e in late])))
    print(f"\nbucket alone, no tangent: error along n {held[-1]:.0f} N (spread {np.ptp(held):.1e} N), variance growth "
          f"{growth.min():.4f}–{growth.max():.4f} q_F²Δt a tick; seen part RMS {rms_seen:.0f} N (σ {sigma_seen:.0f} N)")
    assert np.ptp(held) <= 1.0  # N: no information along n, so no update moves it
    assert_close(growth, np.ones_like(growth), rtol=1e-6, what="variance growth along n per q_F²Δt")
    assert abs(held[-1]) <= 3000.0  # held from the three-cylinder estimate (its 3 kN bound)
    assert rms_seen <= sigma_seen
    assert max(abs(e.wrench[2]) for e in late) <= 3000.0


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
    ss, es = sensing_init(sc), estimator_init(cfg)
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


def test_the_carry_check_names_a_horizontal_force_or_an_impossible_payload():
    """Carried clear of the soil the wrench is the weight: a plausible payload says nothing;
    a horizontal force beyond the limit (1.5 % of the bucket cylinder's working force) or a
    weighed payload outside −450 … 2700 kg per m³ of heaped capacity is ``pressures:
    implausible`` once the weighing has settled (`WEIGH_SETTLE_S`), not before."""
    from controller.estimator import WEIGH_SETTLE_S

    m = K.default_machine()
    cfg = EstimatorConfig(m, sample_period_s=DT_S)
    q = good_poses(m, (0.0, 0.0, 0.0), 1, seed=13)[0]
    limit_n = 0.015 * m.working_pressure_pa * m.cylinders[2].cap_area_m2
    cases = (((0.0, 0.0, 0.0), 1500.0, None),
             ((2.0 * limit_n, 0.0, 0.0), 1500.0, "mean Fx"),
             ((0.0, 0.0, 0.0), 3000.0 * m.bucket_capacity_m3, "weighed payload"),
             ((0.0, 0.0, 0.0), -600.0 * m.bucket_capacity_m3, "weighed payload"))
    settle = round(WEIGH_SETTLE_S / DT_S)
    for wrench, payload, word in cases:
        ests = run(m, q, lambda k: wrench, 200, seed=14, cfg=cfg, carrying=True, payload_kg=payload)
        said = [k for k, e in enumerate(ests) if e.reason is not None]
        if word is None:
            assert said == [], ests[said[0]].reason
            continue
        assert said and said[0] >= settle, (word, said[:1])
        r = ests[-1].reason
        assert (r.where, r.kind) == ("pressures", "implausible") and word in r.detail, r
        assert r.detail.endswith(" kg: a transducer's offset or drift" if word == "weighed payload"
                                 else " kN): a transducer's offset or drift"), r.detail


@pytest.mark.parametrize("valid, weighed", [
    ((True, False, False), True), ((False, True, False), True), ((False, False, True), True),
    ((False, False, False), False),
])
def test_the_carry_is_weighed_while_any_cylinder_is_used(valid, weighed):
    """The weighing counts a carried tick while the update uses any one cylinder's force (its
    row constrains F̂ and so the weight); with none it counts nothing and the payload stays."""
    m = K.default_machine()
    q = good_poses(m, (0.0, 0.0, 0.0), 1, seed=13)[0]
    final: list = []
    ests = run(m, q, lambda k: (0.0, 0.0, 0.0), 30, seed=14, valid_at=lambda k: valid, carrying=True,
               payload_kg=1500.0, final_state=final)
    assert ests[-1].used == valid
    assert final[0].carried_ticks == (30 if weighed else 0)
    assert bool(ests[-1].payload_kg != 0.0) == weighed


@pytest.mark.parametrize("valid, counted", [
    ((True, False, False), True), ((False, True, False), True), ((False, False, True), True),
    ((False, False, False), False),
])
def test_the_tare_counts_while_any_cylinder_is_used(valid, counted):
    """The empty bucket's tare takes a tick (after the settling time) while the update uses any
    one cylinder's force; with none it takes nothing."""
    m = K.default_machine()
    cfg = EstimatorConfig(m, sample_period_s=DT_S)
    q = good_poses(m, (0.0, 0.0, 0.0), 1, seed=13)[0]
    final: list = []
    run(m, q, lambda k: (0.0, 0.0, 0.0), cfg._settle_ticks + 20, seed=14, cfg=cfg, valid_at=lambda k: valid,
        empty=True, final_state=final)
    assert final[0].tare_ticks == (20 if counted else 0)


def test_the_carry_check_forgets_with_the_payload_time_constant():
    """Past ``payload_time_constant_s`` of settled carry the mean F̂x is a low-pass of that
    length, not the mean of the whole carry: a horizontal force of twice the limit that starts
    after 1 s of a clean carry is named within a few time constants (0.05 s here), where the
    mean of the whole carry would need as long again; the reason states the mean and the limit
    in kN."""
    m = K.default_machine()
    cfg = EstimatorConfig(m, sample_period_s=DT_S, payload_time_constant_s=0.05)
    q = good_poses(m, (0.0, 0.0, 0.0), 1, seed=13)[0]
    limit_n = cfg._carry_fx_n
    wrench = lambda k: (2.0 * limit_n, 0.0, 0.0) if k >= 100 else (0.0, 0.0, 0.0)
    final: list = []
    ests = run(m, q, wrench, 120, seed=14, cfg=cfg, carrying=True, payload_kg=1500.0, final_state=final)
    said = [k for k, e in enumerate(ests) if e.reason is not None]
    assert said and 100 <= said[0] <= 110, said[:1]
    r = ests[-1].reason
    assert f"mean Fx {final[0].carry_fx_n / 1e3:+.1f} kN" in r.detail and f"(> {limit_n / 1e3:.1f} kN)" in r.detail, r


def test_the_weighing_is_the_mean_of_the_carry_against_the_empty_buckets_tare():
    """A zero offset on one cap transducer (100 kPa, 2.3 kN of ram force on the boom) puts a
    bias into F̂. 3 s empty and clear of the soil, 0.5 s loaded (the curl), then a 1 s carry:
    weighed against the empty bucket's F̂y, the payload is the same whichever transducer is
    off and within 1 % of the true 1500 kg; without the tare the offset is in the payload
    (measured: 1489.8 kg with the tare whichever transducer — what is left is the tare's own
    noise, the mean of 2.7 s of F̂y; 1496.7, 1461.6, 1514.5 kg without, offset on boom, stick,
    bucket)."""
    m = K.default_machine()
    payload = 1500.0
    q = good_poses(m, (0.0, 0.0, 0.0), 1, seed=13)[0]
    zero = lambda k: (0.0, 0.0, 0.0)  # noqa: E731
    weighed, plain = [], []
    for i in range(3):
        bias = tuple(100e3 if j == i else 0.0 for j in range(3))
        st: list = []
        run(m, q, zero, 300, seed=14, bias_pa=bias, empty=True, final_state=st)
        assert st[0].tare_ticks == 300 - 30  # after TARE_SETTLE_S
        run(m, q, zero, 50, seed=15, bias_pa=bias, payload_kg=payload, state=st[0], final_state=st)
        weighed.append(run(m, q, zero, 100, seed=16, bias_pa=bias, carrying=True, payload_kg=payload, state=st[1])[-1])
        plain.append(run(m, q, zero, 100, seed=16, bias_pa=bias, carrying=True, payload_kg=payload)[-1])
    print("\nweighed " + ", ".join(f"{e.payload_kg:.1f}" for e in weighed) + " kg with the tare, "
          + ", ".join(f"{e.payload_kg:.1f}" for e in plain) + f" kg without (true {payload})")
    assert all(abs(e.payload_kg - payload) <= 0.01 * payload for e in weighed)
    assert max(e.payload_kg for e in weighed) - min(e.payload_kg for e in weighed) < 1.0
    assert max(abs(e.payload_kg - payload) for e in plain) > 0.02 * payload
    e = weighed[0]
    assert math.isclose(e.payload_sigma_kg, math.sqrt(e.covariance[1][1]) / K.G_ACC)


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
def test_nan_does_not_raise_and_a_wrong_type_does(backend):
    m = K.default_machine()
    cfg = EstimatorConfig(m, sample_period_s=DT_S, backend=backend)
    q = good_poses(m, W0, 1, seed=17)[0]
    rng = np.random.default_rng(18)
    s, _ = convert(SensingConfig(m), sensing_init(SensingConfig(m)), measurement(m, 0, q, W0, rng))
    es = estimator_init(cfg)
    for qq, tan in [((math.nan, 0.0, 0.0), 0.0), (q, math.nan), (q, math.inf), ((1e9, 1e9, 1e9), 0.0)]:
        e, es2 = estimator_step(cfg, es, s, qq, tan, False)
        assert all(math.isfinite(v) for v in e.wrench)
    # the inputs are plain floats (the tick's blocks make them): a wrong type is a bug and raises
    for qq, tan in [(None, 0.0), (q, None)]:
        with pytest.raises(TypeError):
            estimator_step(cfg, es, s, qq, tan, False)
    bad = s._replace(ram_force_n=(math.inf, math.nan, 1e300))
    e, _ = estimator_step(cfg, es, bad, q, 0.0, True)
    assert all(math.isfinite(v) for v in e.wrench)


def test_replay_is_deterministic():
    m = K.default_machine()
    q = good_poses(m, W0, 1, seed=19)[0]
    a = run(m, q, lambda k: W0, 100, seed=20)
    b = run(m, q, lambda k: W0, 100, seed=20)
    assert a == b


def noise_budget(cfg: EstimatorConfig, q, sigma_p_pa: float, sigma_l_m: float) -> tuple[float, float, float]:
    """σ radius √(σ_Fx² + σ_Fy²) of the estimate of an arm at rest at ``q``, N, from the pressure
    noise alone, the stroke noise alone, and both: the joint observers (`controller.motion`,
    x ← (I − K c) A x + K z per joint) and the wrench filter in steady state
    (`steady_state_filter`) as one linear system driven by white noise, its covariance from the
    discrete Lyapunov equation. The stroke noise enters as σ_L/|dL/dq| on each angle and
    reaches the filter through the observed q̈ times M(q) (`kinematics.dynamics`, the model the
    estimator subtracts); the pressure noise as dL/dq·σ_f on each joint torque."""
    from kinematics.dynamics import mass_matrix

    dt = cfg.sample_period_s
    A_f, _ = steady_state_filter(cfg, q)
    arms = np.array(K.moment_arms(cfg.machine, q))
    m = cfg.machine
    J = np.array(K.jacobian(m, q))
    H = np.column_stack([J[0], J[1], np.ones(3)])
    # the filter's gain from A = I − K H (H is square and regular with three cylinders)
    gain = (np.eye(3) - A_f) @ np.linalg.inv(H)
    a_obs = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    c = np.array([[1.0, 0.0, 0.0]])
    ks = [np.array(g).reshape(3, 1) for g in cfg.motion.gains]
    A_o = scipy.linalg.block_diag(*[(np.eye(3) - k @ c) @ a_obs for k in ks])
    B_o = scipy.linalg.block_diag(*ks)
    qdd = np.zeros((3, 9))
    qdd[0, 2] = qdd[1, 5] = qdd[2, 8] = 1.0
    MS = np.array(mass_matrix(cfg.inertia, q)) @ qdd
    # s = (observer states, wrench error); n = (angle noise, torque noise):
    # x_o ← A_o x_o + B_o v,  e ← A_f e + K (w + M q̈(x_o))
    phi = np.block([[A_o, np.zeros((9, 3))], [gain @ MS @ A_o, A_f]])
    gam = np.block([[B_o, np.zeros((9, 3))], [gain @ MS @ B_o, gain]])
    var_v = (sigma_l_m / np.abs(arms)) ** 2
    var_w = (arms * sigma_p_pa * np.array([math.hypot(ci.cap_area_m2, ci.rod_area_m2) for ci in m.cylinders])) ** 2
    out = []
    for w in (np.r_[0.0 * var_v, var_w], np.r_[var_v, 0.0 * var_w], np.r_[var_v, var_w]):
        S = scipy.linalg.solve_discrete_lyapunov(phi, gam @ np.diag(w) @ gam.T)
        out.append(math.sqrt(S[9, 9] + S[10, 10]))
    return out[0], out[1], out[2]


def test_noise_at_rest_follows_the_noise_budget():
    """The arm at rest in the `probe` scenario's pose under its first probe wrench
    (−20, 5, 0) kN·(m), with the simulator's transducer figures: 0.5 % FS (200 kPa) white on
    every pressure, 0.2 mm noise and 0.1 mm steps on every stroke (`sim.sensors` defaults). The
    RMS of |ΔF| over 9 s is the `noise_budget` within ±10 % (its sampling spread is ≈ 2 %).
    Budget (default machine): 1.24 kN from the pressures, 1.10 kN from the strokes through the
    q̈ observers, 1.66 kN together; measured 1.71 kN."""
    from sim.plant import SimMachine

    m = K.default_machine()
    q = SimMachine("probe", m).ground_truth().q  # the start pose, boom raised clear of the ground
    wrench = (-20e3, 5e3, 0.0)
    cfg = EstimatorConfig(m, sample_period_s=DT_S, backend="scalar")
    sigma_l, res = 0.2e-3, 0.1e-3
    p_only, l_only, total = noise_budget(cfg, q, SIGMA_P_PA, math.sqrt(sigma_l**2 + res**2 / 12.0))
    rng = np.random.default_rng(21)
    sc = SensingConfig(m, control_period_s=DT_S)
    ss, es = sensing_init(sc), estimator_init(cfg)
    lengths = np.array(K.ram_lengths(m, q))
    err = []
    for k in range(1000):
        meas = measurement(m, k, q, wrench, rng)
        noisy = res * np.round((lengths + sigma_l * rng.standard_normal(3)) / res)
        s, ss = convert(sc, ss, dataclasses.replace(meas, length_m=tuple(noisy.tolist())))
        e, es = estimator_step(cfg, es, s, s.q_rad, 0.0, False)
        assert s.reasons == ()
        if k >= 100:
            err.append((e.wrench[0] - wrench[0], e.wrench[1] - wrench[1]))
    rms = float(np.sqrt(np.mean(np.sum(np.square(err), axis=1))))
    print(f"\nat rest: budget {p_only:.0f} N (pressures) ⊕ {l_only:.0f} N (strokes) = {total:.0f} N; measured RMS {rms:.0f} N")
    assert 0.9 * total <= rms <= 1.1 * total


# Every documented parameter of EstimatorConfig and values it must refuse, with the field named.
_BAD_CONFIG = {
    "payload_range_kg_per_m3": ((1.0, 0.0), (0.0, math.nan), (0.0,), [0.0, 1.0], (True, 2.0), None, "0, 1"),
    "carry_force_limit_frac": (0.0, -0.05, math.nan, math.inf, True, None),
    "imu_parity_m_s2": (0.0, -1.0, math.nan, math.inf, True, "1.5", None),
    "imu_parity_time_s": (0.0, -1.0, math.nan, math.inf, True, None),
    "gyro_bias_limit_rad_s": (0.0, -0.03, math.nan, math.inf, False, None),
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
    "rate_jerk_density": ((0.5, 2.0), (0.0, 2.0, 2.0), (0.5, math.nan, 2.0), "abc", None),
    "dynamics_torque_imu_nm": ((1.0, 2.0), (1.0, -1.0, 1.0), (1.0, math.nan, 1.0), "abc", None),
    "imu_mounts": (((0.0, 0.0, 0.0),) * 3, ((1.0, 0.0),) * 3, "abc", 5.0),
    "friction": ((), (CylinderFriction(),) * 2, [CylinderFriction()] * 3, (1.0, 2.0, 3.0), "abc", 5.0),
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


# ---------------------------------------------------------------------------------------------
# An independent Lagrangian of the front linkage (no `kinematics.dynamics`)

# Bodies with kinetic energy (`kinematics.dynamics` docstring: boom, stick, bucket + payload as
# slender bodies of length ℓ, the largest distance between the pins on the body): name, the two
# pins that carry the body frame (origin, x axis), the pins on the body.
_KINETIC = (
    ("boom", ("boom_joint", "stick_joint"), ("boom_joint", "boom_cyl_rod", "stick_cyl_base", "stick_joint")),
    ("stick", ("stick_joint", "bucket_joint"), ("stick_joint", "stick_cyl_rod", "bucket_cyl_base", "rocker_pivot", "bucket_joint")),
    ("bucket", ("bucket_joint", "tool_point"), ("bucket_joint", "link_pin", "tool_point")),
)
# Bodies with weight only (their inertia is neglected in the model): the bucket four-bar's
# rocker and link, and the cylinders with their CoG at mid-length (seed 000 eq. 13).
_FOURBAR = (("rocker", ("rocker_pivot", "linkage_pin")), ("link", ("linkage_pin", "link_pin")))
_CYLINDER_PINS = (("boom_cyl_base", "boom_cyl_rod"), ("stick_cyl_base", "stick_cyl_rod"), ("bucket_cyl_base", "linkage_pin"))


def _d5(f, h: float = 1e-3):
    """f′(0) by the five-point central difference, error O(h⁴)."""
    return (f(-2.0 * h) - 8.0 * f(-h) + 8.0 * f(h) - f(2.0 * h)) / (12.0 * h)


def _d3(f, h: float = 1e-4):
    """f′(0) by the three-point central difference, error O(h²)."""
    return (f(h) - f(-h)) / (2.0 * h)


def _pin_frame(pins, names) -> tuple[float, float, float]:
    (ax, ay), (bx, by) = getattr(pins, names[0]), getattr(pins, names[1])
    return ax, ay, math.atan2(by - ay, bx - ax)


class Lagrangian:
    """L(q, q̇) = T − V of the front linkage, and the joint torques of a motion from it.

    Built from what the machine file says, by another route than `kinematics.dynamics`: each
    body's CoG (given globally in the reference pose) moves rigidly with the two pins that
    carry it (`kinematics.pin_positions`); its velocity and angular rate are the
    finite-difference Jacobians of that position and of the pin line's angle times q̇;
    T = Σ ½ m_k |v_k|² + ½ I_k ω_k² over boom, stick and bucket (+ payload at the bucket's CoG,
    sharing its ℓ), I_k = m_k ℓ_k²/12; V = g Σ m_k y_k over every body with a mass (boom,
    stick, bucket, payload, rocker, link, cylinders at mid-length). The torques of a motion are
    τ = d/dt ∂L/∂q̇ − ∂L/∂q (Euler–Lagrange) by finite differences of L.
    """

    def __init__(self, m: K.Machine, payload_kg: float = 0.0, precise: bool = True) -> None:
        self.machine = m
        #: five-point differences (≈ 1e-10 of the torques) or three-point ones (≈ 1e-8, a
        #: quarter of the pin evaluations)
        self._d = _d5 if precise else _d3
        ref = m.pins

        def local(frame_pins, p):
            ox, oy, th = _pin_frame(ref, frame_pins)
            dx, dy = p[0] - ox, p[1] - oy
            return (math.cos(th) * dx + math.sin(th) * dy, -math.sin(th) * dx + math.cos(th) * dy)

        #: (mass kg, rotational inertia about the CoG kg·m², frame pins, CoG in the frame or
        #: None for the mid-point of the two pins); the first `n_kinetic` carry kinetic energy
        self.bodies = []
        for name, frame_pins, on in _KINETIC:
            b = m.body(name)
            mass = b.mass_kg + (payload_kg if name == "bucket" else 0.0)
            ell = max(math.dist(getattr(ref, u), getattr(ref, v)) for i, u in enumerate(on) for v in on[i + 1:])
            self.bodies.append((mass, mass * ell * ell / 12.0, frame_pins, local(frame_pins, b.cog)))
        self.n_kinetic = len(self.bodies)
        for name, frame_pins in _FOURBAR:
            b = m.body(name)
            if b is not None:
                self.bodies.append((b.mass_kg, 0.0, frame_pins, local(frame_pins, b.cog)))
        for cyl, pins in zip(m.cylinders, _CYLINDER_PINS):
            self.bodies.append((cyl.count * cyl.mass_kg, 0.0, pins, None))
        self._kin: dict = {}

    def points(self, q, n: int | None = None) -> list[tuple[float, float, float]]:
        """(x, y, θ) of the CoG and frame of every body (of the first ``n``) at joint angles q,
        m, m, rad."""
        p = K.pin_positions(self.machine, q)
        out = []
        for _, _, frame_pins, c in self.bodies[:n]:
            if c is None:
                (ax, ay), (bx, by) = getattr(p, frame_pins[0]), getattr(p, frame_pins[1])
                out.append((0.5 * (ax + bx), 0.5 * (ay + by), 0.0))
            else:
                ox, oy, th = _pin_frame(p, frame_pins)
                ct, st = math.cos(th), math.sin(th)
                out.append((ox + ct * c[0] - st * c[1], oy + st * c[0] + ct * c[1], th))
        return out

    def _kinematics(self, q):
        """Points at q, and the Jacobian columns ∂(x, y, θ)/∂q_j of the kinetic bodies'."""
        key = tuple(q)
        hit = self._kin.get(key)
        if hit is None:
            cols = []
            for j in range(3):
                def moved(h, j=j):
                    qq = list(key)
                    qq[j] += h
                    return np.array(self.points(qq, self.n_kinetic))
                cols.append(self._d(moved))
            hit = self._kin[key] = (np.array(self.points(key)), np.stack(cols, axis=-1))
        return hit

    def kinetic(self, q, qd) -> float:
        """T, J."""
        _, jac = self._kinematics(q)
        t = 0.0
        for k in range(self.n_kinetic):
            mass, inertia = self.bodies[k][0], self.bodies[k][1]
            vx, vy, w = jac[k] @ np.asarray(qd, dtype=float)
            t += 0.5 * mass * (vx * vx + vy * vy) + 0.5 * inertia * w * w
        return t

    def potential(self, q) -> float:
        """V, J (zero at y = 0)."""
        pts, _ = self._kinematics(q)
        return G_ACC * sum(b[0] * y for b, y in zip(self.bodies, pts[:, 1]))

    def torques(self, q, qd, qdd, gravity: bool = True) -> tuple[float, float, float]:
        """τ = d/dt ∂L/∂q̇ − ∂L/∂q, N·m, of the motion through (q, q̇, q̈): along the path
        q(s) = q + q̇ s + q̈ s²/2 for d/dt, at fixed q̇ for ∂/∂q. T is quadratic in q̇ (its
        velocities are linear in q̇), so ∂L/∂q̇ is a central difference with no truncation
        error. ``gravity=False`` leaves V out (the inertia torques M q̈ + C q̇ alone)."""
        q, qd, qdd = (np.asarray(v, dtype=float) for v in (q, qd, qdd))

        def lag(qq, vv):
            return self.kinetic(qq, vv) - (self.potential(qq) if gravity else 0.0)

        def momentum(s, i):
            qs, vs = q + qd * s + 0.5 * qdd * s * s, qd + qdd * s
            e = np.eye(3)[i]
            return 0.5 * (lag(qs, vs + e) - lag(qs, vs - e))

        d = self._d
        tau = tuple(float(d(lambda s: momentum(s, i)) - d(lambda h: lag(q + h * np.eye(3)[i], qd))) for i in range(3))
        self._kin.clear()
        return tau


def test_lagrangian_torques_agree_with_kinematics_dynamics():
    """Identity (Lagrange's equations ≡ the closed form of `kinematics.dynamics`, and ∂V/∂q ≡
    `kinematics.gravity_torques`, i.e. virtual work): at seeded states (q, q̇, q̈) of both
    shipped machines, empty and with a payload of the bucket's own mass, the Euler–Lagrange
    torques of `Lagrangian` equal M(q) q̈ + C(q, q̇) q̇ + g(q) to 1e-8 of the largest torque,
    with and without gravity (the three-point variant to 1e-6). Measured: ≤ 3.4e-10 (three-point
    ≈ 1e-8)."""
    from kinematics.dynamics import Inertia, bias_torques, inertial_torques, mass_matrix

    worst = 0.0
    for name in MACHINES:
        m = K.shipped_machine(name)
        inertia = Inertia.of(m)
        rng = np.random.default_rng(30)
        for payload in (0.0, m.body("bucket").mass_kg):
            lag, fast = Lagrangian(m, payload), Lagrangian(m, payload, precise=False)
            for _ in range(4):
                q, qd, qdd = rng.uniform(m.q_min, m.q_max), rng.uniform(-1.0, 1.0, 3), rng.uniform(-3.0, 3.0, 3)
                inert = np.array(mass_matrix(inertia, q, payload)) @ qdd + np.array(bias_torques(inertia, q, qd, payload))
                full = inert + np.array(K.gravity_torques(m, q, payload))
                for got, want, what in (
                    (lag.torques(q, qd, qdd, gravity=False), inert, "M q̈ + C q̇"),
                    (lag.torques(q, qd, qdd), full, "M q̈ + C q̇ + g"),
                ):
                    scale = float(np.max(np.abs(want)))
                    assert_close(got, want, rtol=0.0, atol=1e-8 * scale, what=f"{name}, payload {payload} kg: {what}")
                    worst = max(worst, float(np.max(np.abs(np.subtract(got, want)))) / scale)
                # the three-point variant the swinging-arm test uses
                assert_close(fast.torques(q, qd, qdd), full, rtol=0.0, atol=1e-6 * float(np.max(np.abs(full))), what="three-point")
                # the one-pass kernel the estimator calls is the same M q̈ + C q̇
                assert_close(inertial_torques(inertia, q[1], q[2], qd, qdd, payload), inert, rtol=1e-12, atol=1e-9, what="inertial_torques")
    print(f"\nEuler–Lagrange by finite differences vs kinematics.dynamics: worst {worst:.1e} of the largest torque")


def test_inertia_is_taken_out_on_a_swinging_arm():
    """The arm swings at 0.7 Hz (0.05 / 0.15 / 0.3 rad on boom / stick / bucket) under a
    constant wrench; the ram forces are those of the independent Euler–Lagrange torques
    (`Lagrangian`, not `kinematics.dynamics`): f_i = (τ_i − (Jᵀ F)_i) / (dL_i/dq_i), with
    transducer noise (seeded; a noise-free constant back pressure would read as a stuck
    sensor). The quasi-static filter carries the inertia as error; with the inertia term what
    is left is the joint observers' lag and the noise; with link IMUs (readings of the
    simulator's IMU chain at the default noise, sampled 2 ms before the strokes, mounted 1° off
    the controller's assumption) the observers' lag is mostly gone. Measured (default machine,
    |F| = 44.7 kN): 17.0 kN quasi-static, 4.4 kN with the inertia term from the strokes,
    1.4 kN with the IMUs."""
    from sim.imu import ImuMount, imu_truth, link_motion

    m = K.default_machine()
    lag = Lagrangian(m, precise=False)
    w = 2 * math.pi * 0.7
    amp = (0.05, 0.15, 0.3)
    wrench = W0
    n_ticks = 300
    age = 0.002
    mounts = [ImuMount(0.5 * m.linkage.a1, 0.0, 0.0175), ImuMount(0.5 * m.linkage.a2, 0.0, -0.0175),
              ImuMount(0.5 * m.linkage.rocker_m, 0.0, 0.0175)]

    def motion(t):
        q = tuple(m.q_ref[i] + amp[i] * math.sin(w * t) for i in range(3))
        qd = tuple(amp[i] * w * math.cos(w * t) for i in range(3))
        qdd = tuple(-amp[i] * w * w * math.sin(w * t) for i in range(3))
        return q, qd, qdd

    forces = []
    for k in range(n_ticks):
        t = k * DT_S
        q, qd, qdd = motion(t)
        tau = lag.torques(q, qd, qdd)
        J = K.jacobian(m, q)
        arms = K.moment_arms(m, q)
        imu = [imu_truth(b, mt) for b, mt in zip(link_motion(m.linkage, *motion(t - age)), mounts)]
        forces.append((q, [(tau[i] - (J[0][i] * wrench[0] + J[1][i] * wrench[1] + wrench[2])) / arms[i] for i in range(3)], imu))
    sc = SensingConfig(m, control_period_s=DT_S)
    rms = {}
    for mode in ("quasi-static", "strokes", "imu"):
        rng = np.random.default_rng(4)
        ec = EstimatorConfig(m, sample_period_s=DT_S, dynamics=mode != "quasi-static", backend="scalar")
        ss, es = sensing_init(sc), estimator_init(ec)
        err = []
        for k, (q, f, imu) in enumerate(forces):
            pc, pr = chamber_pressures(m, f)
            n = rng.standard_normal(6) * SIGMA_P_PA
            cap = tuple(CAL.to_v(p + n[i]) for i, p in enumerate(pc))
            rod = tuple(CAL.to_v(p + n[3 + i]) for i, p in enumerate(pr))
            meas = Measurement(k, k * DT_S, cap, rod, tuple(K.ram_lengths(m, q)), T3, T3, T3)
            if mode == "imu":
                g = rng.standard_normal(9)
                meas = dataclasses.replace(
                    meas, gyro_rad_s=tuple(r.gyro_rad_s + 1.4e-3 * g[i] for i, r in enumerate(imu)),
                    accel_x_m_s2=tuple(r.accel_x_m_s2 + 0.023 * g[3 + i] for i, r in enumerate(imu)),
                    accel_y_m_s2=tuple(r.accel_y_m_s2 + 0.023 * g[6 + i] for i, r in enumerate(imu)),
                    imu_stamp_s=(k * DT_S - age,) * 3, imu_valid=T3)
            s, ss = convert(sc, ss, meas)
            e, es = estimator_step(ec, es, s, s.q_rad, 0.0, False)
            assert s.reasons == ()
            if k >= 150:
                err.append(math.hypot(e.wrench[0] - wrench[0], e.wrench[1] - wrench[1]))
        if mode == "imu":
            assert es.motion.accel_used == T3
        rms[mode] = float(np.sqrt(np.mean(np.square(err))))
    size = math.hypot(wrench[0], wrench[1])
    print(f"\nRMS |ΔF| quasi-static {rms['quasi-static']:.0f} N, strokes {rms['strokes']:.0f} N, IMUs {rms['imu']:.0f} N "
          f"(|F| = {size:.0f} N)")
    assert rms["strokes"] < 0.3 * rms["quasi-static"]
    assert rms["strokes"] < 0.1 * size
    assert rms["imu"] < 0.5 * rms["strokes"]


def test_one_transient_at_the_carrys_start_is_not_an_offset():
    """The carry check judges the mean F̂x once it holds `WEIGH_SETTLE_S` of samples: a
    horizontal force of 5× the limit for two ticks right where the weighing has settled (the
    curl's fast end, as a site's pass met it) is not named — the mean of its first samples
    would be (regression: `pressures: implausible` stopped 3 of 60 sites) — while the same
    force held is named, at the earliest when the mean holds that many samples."""
    from controller.estimator import WEIGH_SETTLE_S

    m = K.default_machine()
    cfg = EstimatorConfig(m, sample_period_s=DT_S)
    q = good_poses(m, (0.0, 0.0, 0.0), 1, seed=13)[0]
    settle = round(WEIGH_SETTLE_S / DT_S)
    spike = lambda k: (5.0 * cfg._carry_fx_n, 0.0, 0.0) if settle <= k < settle + 2 else (0.0, 0.0, 0.0)
    ests = run(m, q, spike, 3 * settle, seed=14, cfg=cfg, carrying=True, payload_kg=1500.0)
    assert all(e.reason is None for e in ests), next(e.reason for e in ests if e.reason)
    held = lambda k: (5.0 * cfg._carry_fx_n, 0.0, 0.0) if k >= settle else (0.0, 0.0, 0.0)
    ests = run(m, q, held, 3 * settle, seed=14, cfg=cfg, carrying=True, payload_kg=1500.0)
    said = [k for k, e in enumerate(ests) if e.reason is not None]
    assert said and said[0] >= 2 * settle - 1 and "mean Fx" in ests[said[0]].reason.detail, said[:1]


def test_the_carry_check_judges_on_the_tick_its_mean_holds_the_settle_window():
    """The module docstring's rule: the mean F̂x of the carry counts from `WEIGH_SETTLE_S` on and
    is judged once it holds another `WEIGH_SETTLE_S` of samples — on that tick, not a tick later.
    A horizontal force of 2× and 5× the limit held from the weighing's settling on is named first
    on the carry's tick 2·`WEIGH_SETTLE_S`/Δt (index 2·settle − 1), with the mean in the text."""
    from controller.estimator import WEIGH_SETTLE_S

    m = K.default_machine()
    cfg = EstimatorConfig(m, sample_period_s=DT_S)
    q = good_poses(m, (0.0, 0.0, 0.0), 1, seed=13)[0]
    settle = round(WEIGH_SETTLE_S / DT_S)
    assert settle == cfg._weighed_ticks  # the premise: the window is whole ticks
    for times in (2.0, 5.0):
        held = lambda k, fx=times * cfg._carry_fx_n: (fx, 0.0, 0.0) if k >= settle else (0.0, 0.0, 0.0)
        ests = run(m, q, held, 2 * settle + 5, seed=14, cfg=cfg, carrying=True, payload_kg=1500.0)
        said = [k for k, e in enumerate(ests) if e.reason is not None]
        assert said[:1] == [2 * settle - 1], (times, said[:1])
        assert "mean Fx" in ests[said[0]].reason.detail, ests[said[0]].reason
