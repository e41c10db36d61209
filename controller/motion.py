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
tick is x ← A x + K (z − (A x)₀) on plain floats. A missing angle (NaN) predicts only.

q_j trades lag against noise. The defaults (0.5, 2, 2) rad/s³/√Hz for boom, stick, bucket
were chosen on closed-loop loam and clay digs of the default machine (`bench/estimator.py`)
together with the probe scenario (the machine holding still): the boom's inertia is the
largest (M₁₁ ≈ 2·10⁵ kg·m²) and its accelerations the smallest, so its observer is the
slowest — at 2 it would add 2.7 kN RMS of noise to a force estimate at rest.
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

Triple = tuple[float, float, float]
Gain = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class MotionConfig:
    """Design of the three joint observers (frozen; gains solved once in ``__post_init__``).

    Parameters
    ----------
    machine : kinematics.Machine
    sample_period_s : float
        Δt between `motion_step` calls, s.
    length_sigma_m : float
        σ_L of one stroke reading, m (noise and quantisation together; default 0.2 mm noise
        with 0.1 mm steps: √(0.2² + 0.1²/12) mm).
    jerk_density : tuple of 3 float
        q_j per joint (boom, stick, bucket), the white-jerk intensity, rad/s³/√Hz.
    """

    machine: Machine
    sample_period_s: float = 0.01
    length_sigma_m: float = math.sqrt(0.2e-3**2 + 0.1e-3**2 / 12.0)
    jerk_density: Triple = (0.5, 2.0, 2.0)
    # derived: steady-state gains (K_q, K_q̇, K_q̈) per joint
    gains: tuple[Gain, Gain, Gain] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("sample_period_s", "length_sigma_m"):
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


class MotionState(NamedTuple):
    """Per joint (q, q̇, q̈) in rad, rad/s, rad/s²; NaN until the joint's first valid angle."""

    q: Triple = (math.nan, math.nan, math.nan)
    qd: Triple = (0.0, 0.0, 0.0)
    qdd: Triple = (0.0, 0.0, 0.0)


def _joint(q: float, qd: float, qdd: float, z: float, gain: Gain, dt: float, h2: float) -> Triple:
    """One joint: predict x⁻ = A x, then x = x⁻ + K (z − q⁻) if z is a number."""
    finite = z - z == 0.0  # False for NaN and ±inf
    if q != q:  # not started: take the first valid angle, at rest
        return (z, 0.0, 0.0) if finite else (q, qd, qdd)
    q = q + dt * qd + h2 * qdd
    qd = qd + dt * qdd
    if finite:
        y = z - q
        return (q + gain[0] * y, qd + gain[1] * y, qdd + gain[2] * y)
    return (q, qd, qdd)


def motion_step(config: MotionConfig, state: MotionState, q_meas: Triple) -> MotionState:
    """One predict + steady-state update per joint. Never raises; NaN angles predict only."""
    dt = config.sample_period_s
    h2 = 0.5 * dt * dt
    q, qd, qdd, g = state.q, state.qd, state.qdd, config.gains
    a = _joint(q[0], qd[0], qdd[0], q_meas[0], g[0], dt, h2)
    b = _joint(q[1], qd[1], qdd[1], q_meas[1], g[1], dt, h2)
    c = _joint(q[2], qd[2], qdd[2], q_meas[2], g[2], dt, h2)
    return MotionState((a[0], b[0], c[0]), (a[1], b[1], c[1]), (a[2], b[2], c[2]))


__all__ = ["MotionConfig", "MotionState", "motion_step"]
