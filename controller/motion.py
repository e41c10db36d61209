"""Joint rates and accelerations from the stroke-derived joint angles (steady-state Kalman).

The force estimator needs q̇ and q̈ to take the arm's inertia out of the pressure balance
(`estimator`, M(q) q̈ + C(q, q̇) q̇). Differencing stroke readings twice at the control rate is
useless (0.2 mm of stroke noise at 100 Hz is ≈ 10 rad/s² of q̈ noise), so each joint gets a
Kalman filter on the constant-acceleration model driven by white jerk::

    x = (q, q̇, q̈),   x_{k+1} = A x_k + w_k,   A = [[1, Δt, Δt²/2], [0, 1, Δt], [0, 0, 1]]
    Q = q_j² · ∫₀^Δt e^{As} G Gᵀ e^{Aᵀs} ds   (continuous white jerk of spectral density q_j²,
                                              filterpy's ``Q_continuous_white_noise``)
    z_k = q_k + v_k,   v_k ~ N(0, r²),   r = σ_L / |dL/dq| at the machine's reference pose

The model is time-invariant, so the filter runs at its steady-state gain K (the discrete
algebraic Riccati equation, `scipy.linalg.solve_discrete_are`, solved once at start-up); the
tick is x ← A x + K (z − (A x)₀) on plain floats. A missing angle (NaN) predicts only, for at
most ``max_predict_s``; after that the joint restarts, at rest, on its next valid angle. The
steady-state gain is right only for the steady prior covariance, while the prediction's grows
without measurements (as q_j² t⁵ / 20 for the angle), so after a long gap the constant-
acceleration prediction has run away and the old gain would turn the innovation into a large
false rate and acceleration — the supervisor's joint-speed check and the inertia term would act
on motion that never happened. Gaps that long only occur when the supervisor has stopped the
machine (the watchdog), so "at rest" is the right prior.

q_j trades lag against noise. The defaults (0.5, 2, 2) rad/s³/√Hz for boom, stick, bucket
were chosen on closed-loop loam and clay digs of the default machine (`bench/estimator.py`)
together with the probe scenario (the machine holding still): the boom's inertia is the
largest (M₁₁ ≈ 2·10⁵ kg·m²) and its accelerations the smallest, so its observer is the
slowest: at the others' density its q̈ noise, times that inertia, would dominate a force
estimate at rest.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import scipy.linalg
from filterpy.common import Q_continuous_white_noise

from kinematics.geometry import moment_arm_linkage
from kinematics.machine import Machine

# builds a NamedTuple from a tuple without its generated __new__ (half the cost on the tick path)
_new = tuple.__new__

Triple = tuple[float, float, float]
Gain = tuple[float, float, float]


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
    """

    machine: Machine
    sample_period_s: float = 0.01
    length_sigma_m: float = math.sqrt(0.2e-3**2 + 0.1e-3**2 / 12.0)
    jerk_density: Triple = (0.5, 2.0, 2.0)
    max_predict_s: float = 0.05
    # derived: steady-state gains (K_q, K_q̇, K_q̈) per joint; the longest gap in ticks
    gains: tuple[Gain, Gain, Gain] = field(init=False, repr=False, compare=False)
    max_predict_ticks: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("sample_period_s", "length_sigma_m", "max_predict_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name}: must be a finite number > 0, got {v!r}")
        jd = self.jerk_density
        if len(jd) != 3 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0 for v in jd):
            raise ValueError(f"jerk_density: expected 3 finite numbers > 0, got {jd!r}")
        dt = self.sample_period_s
        A = np.array([[1.0, dt, 0.5 * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
        H = np.array([[1.0, 0.0, 0.0]])
        lk, q_ref = self.machine.linkage, self.machine.q_ref
        gains = []
        for i in range(3):
            Q = Q_continuous_white_noise(dim=3, dt=dt, spectral_density=jd[i] ** 2)
            r = self.length_sigma_m / abs(moment_arm_linkage(lk, i, q_ref[i]))
            # prior covariance of the steady state: P = A P Aᵀ − A P Hᵀ (H P Hᵀ + r²)⁻¹ H P Aᵀ + Q
            P = scipy.linalg.solve_discrete_are(A.T, H.T, Q, np.array([[r * r]]))
            K = (P @ H.T / (H @ P @ H.T + r * r)).ravel()
            gains.append((float(K[0]), float(K[1]), float(K[2])))
        object.__setattr__(self, "gains", tuple(gains))
        object.__setattr__(self, "max_predict_ticks", max(1, round(self.max_predict_s / dt)))


class MotionState(NamedTuple):
    """Per joint (q, q̇, q̈) in rad, rad/s, rad/s²; NaN until the joint's first valid angle (and
    again after a gap longer than ``max_predict_s``, with q̇ = q̈ = 0); ``gap`` counts the ticks
    each joint has predicted without a valid angle."""

    q: Triple = (math.nan, math.nan, math.nan)
    qd: Triple = (0.0, 0.0, 0.0)
    qdd: Triple = (0.0, 0.0, 0.0)
    gap: tuple[int, int, int] = (0, 0, 0)


def _joint(q: float, qd: float, qdd: float, gap: int, z: float, gain: Gain, dt: float, h2: float, max_gap: int) -> tuple[float, float, float, int]:
    """One joint: predict x⁻ = A x, then x = x⁻ + K (z − q⁻) if z is a number; (q, q̇, q̈, gap)."""
    finite = z - z == 0.0  # False for NaN and ±inf
    if q != q:  # not started (or restarted): take the first valid angle, at rest
        return (z, 0.0, 0.0, 0) if finite else (q, 0.0, 0.0, 0)
    q = q + dt * qd + h2 * qdd
    qd = qd + dt * qdd
    if finite:
        y = z - q
        return (q + gain[0] * y, qd + gain[1] * y, qdd + gain[2] * y, 0)
    if gap >= max_gap:  # predicted too long for the steady-state gain: restart (module docstring)
        return (math.nan, 0.0, 0.0, 0)
    return (q, qd, qdd, gap + 1)


def init(config: MotionConfig) -> MotionState:
    """The observers before the first angle: not started (``config`` for the shape every block
    shares)."""
    return MotionState()


def step(config: MotionConfig, state: MotionState, q_meas: Triple) -> tuple[MotionState, MotionState]:
    """One predict + steady-state update per joint: ``(estimate, state)``, the same record twice
    (an observer's output is its state). Never raises; NaN angles predict only (for at most
    ``max_predict_s``, then the joint restarts).

    Parameters
    ----------
    config : MotionConfig
    state : MotionState
        From `init` or the previous step.
    q_meas : tuple of 3 float
        Joint angles from the strokes, rad (NaN where invalid).
    """
    dt = config.sample_period_s
    h2 = 0.5 * dt * dt
    q, qd, qdd, gap, g, n = state.q, state.qd, state.qdd, state.gap, config.gains, config.max_predict_ticks
    a = _joint(q[0], qd[0], qdd[0], gap[0], q_meas[0], g[0], dt, h2, n)
    b = _joint(q[1], qd[1], qdd[1], gap[1], q_meas[1], g[1], dt, h2, n)
    c = _joint(q[2], qd[2], qdd[2], gap[2], q_meas[2], g[2], dt, h2, n)
    new = _new(MotionState, ((a[0], b[0], c[0]), (a[1], b[1], c[1]), (a[2], b[2], c[2]), (a[3], b[3], c[3])))
    return new, new


__all__ = ["MotionConfig", "MotionState", "init", "step"]
