"""Joint rates and accelerations from the stroke-derived joint angles and, where link IMUs are
fitted, their gyro rates (steady-state Kalman).

The force estimator needs q̇ and q̈ to take the arm's inertia out of the pressure balance
(`estimator`, M(q) q̈ + C(q, q̇) q̇). Differencing stroke readings twice at the control rate is
useless (0.2 mm of stroke noise at 100 Hz is ≈ 10 rad/s² of q̈ noise), so each joint gets a
Kalman filter on the constant-acceleration model driven by white jerk::

    x = (q, q̇, q̈),   x_{k+1} = A x_k + w_k,   A = [[1, Δt, Δt²/2], [0, 1, Δt], [0, 0, 1]]
    Q = q_j² · ∫₀^Δt e^{As} G Gᵀ e^{Aᵀs} ds   (continuous white jerk of spectral density q_j²,
                                              `white_jerk_q`, filterpy's ``Q_continuous_white_noise``)
    z_k = q_k + v_k,   v_k ~ N(0, r²),   r = σ_L / |dL/dq| at the machine's reference pose

The model is time-invariant, so the filter runs at its steady-state gain K (the discrete
algebraic Riccati equation, `solve_dare`, solved once at start-up); the
tick is x ← A x + K (z − (A x)₀) on plain floats. A missing angle (NaN) predicts only, for at
most ``max_predict_s``; after that the joint restarts, at rest, on its next valid angle. The
steady-state gain is right only for the steady prior covariance, while the prediction's grows
without measurements (as q_j² t⁵ / 20 for the angle), so after a long gap the constant-
acceleration prediction has run away and the old gain would turn the innovation into a large
false rate and acceleration — the supervisor's joint-speed check and the inertia term would act
on motion that never happened. Gaps that long only occur when the supervisor has stopped the
machine (the watchdog), so "at rest" is the right prior.

With link IMUs (`controller.types.IMU_NAMES`), each joint also gets its rate from the gyros,
z_r = q̇ + b + v_r: q̇1 = ω_boom, q̇2 = ω_stick − ω_boom, q̇3 = (ω_rocker − ω_stick) / ψ'(q3)
(ψ' the rocker's rate per unit bucket-joint rate, `kinematics.fused.PoseTerms.rocker_rate`;
the caller forms these). The state gains the gyro bias b of that combination, a random walk
of intensity ``bias_density`` (a MEMS gyro's turn-on bias is ≈ 0.1–0.5 °/s, its in-run
drift a few °/h; the strokes make it observable), and the white-jerk intensity is the much
higher ``rate_jerk_density``: a rate measured to ≈ 10⁻³ rad/s differentiates to q̈ without the
lag the strokes need. The gain of this two-measurement filter is again the steady state of the
DARE, one per joint; a joint whose gyro rate is missing this tick (an IMU absent, dropped or
failed its checks) takes the stroke-only gain of the three-state filter for that tick and
keeps its bias as it was (the estimate degrades to the strokes' accuracy, nothing stops).
Innovation gates: a gyro rate further than ``rate_gate_rad_s`` from the prediction (or an
accelerometer q̈ further than ``accel_gate_rad_s2``) is not used that tick: the joint takes the
gain it would without it, and ``gated`` counts the ticks in a row its rate was refused (the
caller reports an IMU that stays refused, `controller.estimator`). The gates are ≈ 3× the
largest innovation of clean digs (loam and stiff clay on the mismatched plant, 200 Hz IMUs:
rates 0.012 / 0.047 / 0.28 rad/s, accelerations 1.3 / 11 / 66 rad/s² on boom / stick / bucket;
the bucket's q̈ has the plant's shocks in it); a spike, a stuck output or a jump of a gyro
beyond them is kept out of the inertia term, a slow drift within them is taken up by the bias
state.

The gyro sample is older than the strokes' by its latency; the caller passes that age, and
the rate is carried forward by the predicted q̈ before the update (z_r + q̈⁻·age).

The IMUs' accelerometers measure the joint accelerations themselves (`controller.inertial`:
one projection of the specific force per link, chained from the boom), z_a = q̈ + b_a + v_a,
with v_a ≈ σ_f / |r| (σ_f one sample's specific-force noise, r the mounting radius) and b_a
the offset an unknown mounting angle or accelerometer bias makes (g δ / |r| for a mounting
error δ; it changes with the pose, so it is a random walk of ``accel_bias_density``). With all
three measurements the state is (q, q̇, q̈, b_r, b_a) and the white-jerk intensity is
``accel_jerk_density``; a joint with a rate but no acceleration this tick takes the gain of the
four-state filter and keeps b_a; one with neither, the stroke-only gain.

q_j trades lag against noise. The defaults (0.5, 2, 2) rad/s³/√Hz for boom, stick, bucket
were chosen on closed-loop loam and clay digs of the default machine (`bench/estimator.py`)
together with the probe scenario (the machine holding still): the boom's inertia is the
largest (M₁₁ ≈ 2·10⁵ kg·m²) and its accelerations the smallest, so its observer is the
slowest: at the others' density its q̈ noise, times that inertia, would dominate a force
estimate at rest.
"""

from __future__ import annotations

import math
from math import isfinite
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from kinematics.fused import pose_terms
from kinematics.geometry import moment_arm_linkage
from kinematics.machine import Machine

from .inertial import ImuGeometry
from .types import record

Triple = tuple[float, float, float]
Gain = tuple[float, float, float]
# (K_q, K_q̇, K_q̈, K_b) on the angle's innovation, then the same on the rate's
RateGain = tuple[float, float, float, float, float, float, float, float]
# (K_q, K_q̇, K_q̈, K_br, K_ba) on the angle's, the rate's and the acceleration's innovations
AccelGain = tuple[float, ...]


@dataclass(frozen=True, slots=True)
class MotionConfig:
    """Design of the three joint observers (frozen; gains solved once in ``__post_init__``).

    Parameters
    ----------
    machine : kinematics.Machine
    sample_period_s : float
        Δt between `step` calls, s.
    length_sigma_m : float
        σ_L of one stroke reading, m (noise and quantisation together; default 0.2 mm noise
        with 0.1 mm steps: √(0.2² + 0.1²/12) mm).
    jerk_density : tuple of 3 float
        q_j per joint (boom, stick, bucket), the white-jerk intensity, rad/s³/√Hz.
    max_predict_s : float
        Longest prediction without a valid angle before a joint restarts, s (default 0.05 s:
        the supervisor's watchdog time, `controller.safety.SafetyConfig.watchdog_s`).
    gyro_sigma_rad_s : float
        σ of one gyro rate sample, rad/s (noise density × √(bandwidth); the default is the
        ≈ 1.5·10⁻³ rad/s of an industrial MEMS IMU at a 200 Hz output rate, `sim.imu`).
    rate_jerk_density : tuple of 3 float
        q_j per joint while the gyros are used, rad/s³/√Hz.
    bias_density : float
        Random-walk intensity of each joint's gyro-rate bias, rad/s/√s.
    accel_sigma_m_s2 : float
        σ of one specific-force sample, m/s² (0.023 m/s² of the simulator's default IMU at
        200 Hz, `sim.imu`).
    accel_jerk_density : tuple of 3 float
        q_j per joint while the accelerometers are used, rad/s³/√Hz.
    accel_bias_density : float
        Random-walk intensity of each joint's acceleration offset, rad/s²/√s.
    imu_mounts : tuple of 3 (x_m, y_m, angle_rad) or None
        Where the IMUs sit (`controller.inertial.ImuGeometry`; None: mid-link).
    rate_gate_rad_s, accel_gate_rad_s2 : tuple of 3 float
        Innovation gates per joint: a gyro rate (or an accelerometer q̈) further than this from
        the prediction is not used that tick (module docstring).
    """

    machine: Machine
    sample_period_s: float = 0.01
    length_sigma_m: float = math.sqrt(0.2e-3**2 + 0.1e-3**2 / 12.0)
    jerk_density: Triple = (0.5, 2.0, 2.0)
    max_predict_s: float = 0.05
    gyro_sigma_rad_s: float = 1.5e-3
    rate_jerk_density: Triple = (20.0, 50.0, 50.0)
    bias_density: float = 1e-4
    accel_sigma_m_s2: float = 0.023
    accel_jerk_density: Triple = (20.0, 50.0, 50.0)
    accel_bias_density: float = 1.0
    imu_mounts: tuple | None = None
    rate_gate_rad_s: Triple = (0.05, 0.15, 1.0)
    accel_gate_rad_s2: Triple = (4.0, 30.0, 200.0)
    # derived: steady-state gains (K_q, K_q̇, K_q̈) per joint; with the gyro rate, (K_q, K_q̇, K_q̈,
    # K_b) for the angle's innovation and for the rate's; the longest gap in ticks
    gains: tuple[Gain, Gain, Gain] = field(init=False, repr=False, compare=False)
    rate_gains: tuple[RateGain, RateGain, RateGain] = field(init=False, repr=False, compare=False)
    accel_gains: tuple[AccelGain, AccelGain, AccelGain] = field(init=False, repr=False, compare=False)
    imu: ImuGeometry = field(init=False, repr=False, compare=False)
    max_predict_ticks: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("sample_period_s", "length_sigma_m", "max_predict_s", "gyro_sigma_rad_s", "bias_density",
                     "accel_sigma_m_s2", "accel_bias_density"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name}: must be a finite number > 0, got {v!r}")
        for name in ("jerk_density", "rate_jerk_density", "accel_jerk_density", "rate_gate_rad_s", "accel_gate_rad_s2"):
            jd = getattr(self, name)
            if (not isinstance(jd, (tuple, list)) or len(jd) != 3
                    or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0 for v in jd)):
                raise ValueError(f"{name}: expected 3 finite numbers > 0, got {jd!r}")
        dt = self.sample_period_s
        lk, q_ref = self.machine.linkage, self.machine.q_ref
        psi_ref = abs(pose_terms(self.machine)(*q_ref).rocker_rate)
        sg = self.gyro_sigma_rad_s
        rate_sigma = (sg, math.sqrt(2.0) * sg, math.sqrt(2.0) * sg / psi_ref)
        imu = ImuGeometry(self.machine, self.imu_mounts)
        radius = [math.hypot(mt[0], mt[1]) for mt in imu.imu_mounts]  # type: ignore[union-attr]
        sa = self.accel_sigma_m_s2
        acc_sigma = (sa / radius[0], sa / radius[1], sa / radius[2] / psi_ref)
        gains, rate_gains, accel_gains = [], [], []
        for i in range(3):
            r = self.length_sigma_m / abs(moment_arm_linkage(lk, i, q_ref[i]))
            # the stroke alone: x = (q, q̇, q̈), z = q
            gains.append(_steady_gain(dt, self.jerk_density[i], (), (r,)))
            # with the gyro rate: x = (q, q̇, q̈, b), z = (q, q̇ + b)
            rate_gains.append(_steady_gain(dt, self.rate_jerk_density[i], (self.bias_density,), (r, rate_sigma[i])))
            # with the acceleration too: x = (q, q̇, q̈, b_r, b_a), z = (q, q̇ + b_r, q̈ + b_a)
            accel_gains.append(_steady_gain(dt, self.accel_jerk_density[i], (self.bias_density, self.accel_bias_density),
                                            (r, rate_sigma[i], acc_sigma[i])))
        object.__setattr__(self, "imu", imu)
        object.__setattr__(self, "gains", tuple(gains))
        object.__setattr__(self, "rate_gains", tuple(rate_gains))
        object.__setattr__(self, "accel_gains", tuple(accel_gains))
        object.__setattr__(self, "max_predict_ticks", max(1, round(self.max_predict_s / dt)))


def white_jerk_q(dt: float, spectral_density: float) -> np.ndarray:
    """Q of (q, q̇, q̈) over Δt under continuous white jerk of ``spectral_density`` (the module
    docstring's integral), shape (3, 3): filterpy's ``Q_continuous_white_noise(dim=3)``, the same
    operations (tests/test_motion.py holds them bit-identical), without importing filterpy,
    which imports every one of its subpackages and scipy.stats (≈ 0.6 s)."""
    return np.array([[dt**5 / 20.0, dt**4 / 8.0, dt**3 / 6.0],
                     [dt**4 / 8.0, dt**3 / 3.0, dt**2 / 2.0],
                     [dt**3 / 6.0, dt**2 / 2.0, dt]]) * spectral_density


def solve_dare(a: np.ndarray, c: np.ndarray, q: np.ndarray, r: np.ndarray, max_doublings: int = 64) -> np.ndarray:
    """The steady prior covariance P of the Kalman filter x⁺ = a x + w, z = c x + v (Q = ``q``,
    R = ``r``): the filter's discrete algebraic Riccati equation
    P = a P aᵀ − a P cᵀ (c P cᵀ + r)⁻¹ c P aᵀ + q, what ``scipy.linalg.solve_discrete_are(a.T,
    c.T, q, r)`` solves, by the structure-preserving doubling algorithm (E. K.-W. Chu, H.-Y. Fan,
    W.-W. Lin, C.-S. Wang, Int. J. Control 77 (2004) 767–788, the DARE's SDA on the dual
    (aᵀ, cᵀ)): A₀ = aᵀ, G₀ = cᵀ r⁻¹ c, H₀ = q and, with W = I + G_k H_k,

        A_{k+1} = A_k W⁻¹ A_k,   G_{k+1} = G_k + A_k W⁻¹ G_k A_kᵀ,   H_{k+1} = H_k + A_kᵀ H_k W⁻¹ A_k

    H_k → P quadratically (the error after k doublings goes as ρ^(2^k), ρ the spectral radius
    of the steady filter's a − K c; W.-W. Lin, S.-F. Xu, SIAM J. Matrix Anal. Appl. 28 (2006)
    26–39), stopped when a doubling moves no entry by more than ε of the largest.

    Here and not scipy's: numpy alone, so that a dig's start-up does not import scipy.linalg
    (about half of ``digloop dig``'s import time, `bench/cli.py`); tests/test_motion.py holds the two
    to each other and the Riccati residual to rounding.

    Raises
    ------
    ValueError
        If it has not converged in ``max_doublings`` (a pair (a, c) that is not detectable).
    """
    eye = np.eye(a.shape[0])
    A, G, H = a.T.copy(), c.T @ np.linalg.solve(r, c), np.array(q, dtype=float)
    for _ in range(max_doublings):
        W = eye + G @ H
        WA, WG = np.linalg.solve(W, A), np.linalg.solve(W, G)
        H_next = H + A.T @ H @ WA
        G = G + A @ WG @ A.T
        A = A @ WA
        H_next = 0.5 * (H_next + H_next.T)
        G = 0.5 * (G + G.T)
        moved = float(np.abs(H_next - H).max())
        H = H_next
        if moved <= np.finfo(float).eps * float(np.abs(H).max()):
            return H
    raise ValueError(f"the Riccati doubling did not converge in {max_doublings} steps: (a, c) not detectable?")


def _steady_gain(dt: float, jerk_density: float, bias_densities: tuple[float, ...], sigmas: tuple[float, ...]) -> tuple[float, ...]:
    """Steady-state Kalman gain of one joint's constant-acceleration observer with bias states:
    x = (q, q̇, q̈, b_1 … b_n) with white jerk of ``jerk_density`` and each bias a random walk of
    its density, z = (q, q̇ + b_1, q̈ + b_2)[:len(sigmas)] with the measurement σ's ``sigmas``
    (n = len(sigmas) − 1). P from the discrete algebraic Riccati equation, K = P Hᵀ S⁻¹;
    returned column by column (the gain of z_0, then of z_1, …)."""
    n, m = 3 + len(bias_densities), len(sigmas)
    A = np.eye(n)
    A[:3, :3] = [[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]]
    H = np.zeros((m, n))
    for k in range(m):
        H[k, k] = 1.0
        if k:
            H[k, 2 + k] = 1.0
    Q = np.zeros((n, n))
    Q[:3, :3] = white_jerk_q(dt, jerk_density**2)
    for j, d in enumerate(bias_densities):
        Q[3 + j, 3 + j] = d**2 * dt
    R = np.diag([v * v for v in sigmas])
    # prior covariance of the steady state: P = A P Aᵀ − A P Hᵀ (H P Hᵀ + R)⁻¹ H P Aᵀ + Q
    P = solve_dare(A, H, Q, R)
    S = H @ P @ H.T + R
    K = P @ H.T / S[0, 0] if m == 1 else P @ H.T @ np.linalg.inv(S)
    return tuple(float(v) for v in K.T.ravel())


class MotionState(NamedTuple):
    """Per joint (q, q̇, q̈) in rad, rad/s, rad/s²; NaN until the joint's first valid angle (and
    again after a gap longer than ``max_predict_s``, with q̇ = q̈ = 0); ``gap`` counts the ticks
    each joint has predicted without a valid angle; ``bias`` is the gyro-rate bias of each
    joint's rate, rad/s; ``rate_used`` says which joints took a gyro rate this tick;
    ``accel_bias`` and ``accel_used`` the same for the accelerometers' q̈, rad/s²; ``gated`` the
    ticks in a row each joint's gyro rate was refused by its innovation gate."""

    q: Triple = (math.nan, math.nan, math.nan)
    qd: Triple = (0.0, 0.0, 0.0)
    qdd: Triple = (0.0, 0.0, 0.0)
    gap: tuple[int, int, int] = (0, 0, 0)
    bias: Triple = (0.0, 0.0, 0.0)
    rate_used: tuple[bool, bool, bool] = (False, False, False)
    accel_bias: Triple = (0.0, 0.0, 0.0)
    accel_used: tuple[bool, bool, bool] = (False, False, False)
    gated: tuple[int, int, int] = (0, 0, 0)


def _joint(
    q: float, qd: float, qdd: float, gap: int, b: float, ba: float, z: float, zr: float, za: float, age: float,
    gain: Gain, rgain: RateGain, again: AccelGain, dt: float, h2: float, max_gap: int, gate_r: float, gate_a: float,
    gated: int,
) -> tuple[float, float, float, int, float, bool, float, bool, int]:
    """One joint: predict x⁻ = A x, then x = x⁻ + K (z − H x⁻) with the measurements that are
    numbers this tick and pass their gates (the angle z, the gyro's rate zr, the accelerometers'
    q̈ za; the rate and acceleration only with the angle); (q, q̇, q̈, gap, b_r, rate used, b_a,
    acceleration used, ticks the rate has been refused)."""
    finite = isfinite(z)
    if q != q:  # not started (or restarted): take the first valid angle, at rest
        return (z, 0.0, 0.0, 0, b, False, ba, False, 0) if finite else (q, 0.0, 0.0, 0, b, False, ba, False, 0)
    q = q + dt * qd + h2 * qdd
    qd = qd + dt * qdd
    if finite:
        y = z - q
        if isfinite(zr):
            # the IMU sampled ``age`` earlier: the rate carried forward by the predicted q̈
            yr = zr + qdd * age - qd - b
            if -gate_r <= yr <= gate_r:
                if isfinite(za):
                    ya = za - qdd - ba
                    if -gate_a <= ya <= gate_a:
                        k = again
                        return (q + k[0] * y + k[5] * yr + k[10] * ya, qd + k[1] * y + k[6] * yr + k[11] * ya,
                                qdd + k[2] * y + k[7] * yr + k[12] * ya, 0, b + k[3] * y + k[8] * yr + k[13] * ya, True,
                                ba + k[4] * y + k[9] * yr + k[14] * ya, True, 0)
                k = rgain
                return (q + k[0] * y + k[4] * yr, qd + k[1] * y + k[5] * yr, qdd + k[2] * y + k[6] * yr, 0,
                        b + k[3] * y + k[7] * yr, True, ba, False, 0)
            gated += 1  # the rate is refused: this tick the stroke alone
        else:
            gated = 0
        return (q + gain[0] * y, qd + gain[1] * y, qdd + gain[2] * y, 0, b, False, ba, False, gated)
    if gap >= max_gap:  # predicted too long for the steady-state gain: restart (module docstring)
        return (math.nan, 0.0, 0.0, 0, b, False, ba, False, gated)
    return (q, qd, qdd, gap + 1, b, False, ba, False, gated)


def init(config: MotionConfig) -> MotionState:
    """The observers before the first angle: not started (``config`` for the shape every block
    shares)."""
    return MotionState()


_NO_RATES: Triple = (math.nan, math.nan, math.nan)


def step(
    config: MotionConfig, state: MotionState, q_meas: Triple, rate_meas: Triple = _NO_RATES, rate_age_s: float = 0.0,
    accel_meas: Triple = _NO_RATES,
) -> tuple[MotionState, MotionState]:
    """One predict + steady-state update per joint: ``(estimate, state)``, the same record twice
    (an observer's output is its state). Never raises; NaN angles predict only (for at most
    ``max_predict_s``, then the joint restarts); a NaN rate leaves that joint to its stroke, a
    NaN acceleration to its stroke and rate.

    Parameters
    ----------
    config : MotionConfig
    state : MotionState
        From `init` or the previous step.
    q_meas : tuple of 3 float
        Joint angles from the strokes, rad (NaN where invalid).
    rate_meas : tuple of 3 float
        Joint rates from the link gyros, rad/s (module docstring; NaN where not available).
    rate_age_s : float
        How much earlier than the strokes the IMUs sampled, s.
    accel_meas : tuple of 3 float
        Joint accelerations from the link accelerometers, rad/s² (`controller.inertial`; NaN
        where not available).
    """
    dt = config.sample_period_s
    h2 = 0.5 * dt * dt
    q, qd, qdd, gap, bias, ab = state.q, state.qd, state.qdd, state.gap, state.bias, state.accel_bias
    g, rg, ag, n = config.gains, config.rate_gains, config.accel_gains, config.max_predict_ticks
    zr, za, gr, ga, gd = rate_meas, accel_meas, config.rate_gate_rad_s, config.accel_gate_rad_s2, state.gated
    a = _joint(q[0], qd[0], qdd[0], gap[0], bias[0], ab[0], q_meas[0], zr[0], za[0], rate_age_s, g[0], rg[0], ag[0], dt, h2, n,
               gr[0], ga[0], gd[0])
    b = _joint(q[1], qd[1], qdd[1], gap[1], bias[1], ab[1], q_meas[1], zr[1], za[1], rate_age_s, g[1], rg[1], ag[1], dt, h2, n,
               gr[1], ga[1], gd[1])
    c = _joint(q[2], qd[2], qdd[2], gap[2], bias[2], ab[2], q_meas[2], zr[2], za[2], rate_age_s, g[2], rg[2], ag[2], dt, h2, n,
               gr[2], ga[2], gd[2])
    new = record(MotionState, ((a[0], b[0], c[0]), (a[1], b[1], c[1]), (a[2], b[2], c[2]), (a[3], b[3], c[3]),
                             (a[4], b[4], c[4]), (a[5], b[5], c[5]), (a[6], b[6], c[6]), (a[7], b[7], c[7]),
                             (a[8], b[8], c[8])))
    return new, new


__all__ = ["MotionConfig", "MotionState", "init", "solve_dare", "step", "white_jerk_q"]
