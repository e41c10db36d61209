"""Rigid-body inertia of the front linkage: M(q) and C(q, q̇) q̇ of the planar 3-link chain.

Equation of motion (Lagrange), joint angles q of the D-H chain (``ARCHITECTURE.md``):

    M(q) q̈ + C(q, q̇) q̇ + g(q) = diag(∂L/∂q) f + Jᵀ F_ext

g(q) is `statics.gravity_torques`; this module holds the left-hand inertia terms, shared by the
plant (`sim.arm`) and the force estimator (`controller.estimator`, which subtracts them from
the quasi-static balance). The model is what a machine description gives: each body k —
boom, stick, bucket (+ payload at the bucket's CoG) — has its mass m_k at its CoG
(`machine.MassModel`, D-H body frames) and the rotational inertia of a slender body about it,
I_k = m_k ℓ_k² / 12, ℓ_k the largest pin-to-pin distance on the body (boom: boom joint ↔ stick
joint …; the payload shares the bucket's ℓ). Rocker, link and cylinders carry weight in g(q)
but their inertia is neglected (< 10 % of the moving mass, slow relative to their pins).

Closed form. With absolute angles θ = S q (θ1 = q1, θ2 = q1 + q2, θ3 = q1 + q2 + q3) the CoG
of body k is p_k = O + Σ_{i≤k} ρ_ik, with ρ_ik = a_i e(θ_i) for i < k (the link vectors) and
ρ_kk = R(θ_k) c_k (the CoG in its frame). Then, with D_ij = Σ_k m_k ρ_ik·ρ_jk (+ I_i on the
diagonal) and X_ij = Σ_k m_k ρ_ik × ρ_jk (scalar cross product, antisymmetric),

    D(θ) ω̇ + h = Q,    h_i = −Σ_j X_ij ω_j²,     M = Sᵀ D S,   C(q, q̇) q̇ = Sᵀ h.

Plain floats (a handful of products per call: the estimator calls it every tick).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from .machine import Machine

Triple = tuple[float, float, float]
Matrix3 = tuple[Triple, Triple, Triple]


def _max_pin_distance(points: Sequence[tuple[float, float]]) -> float:
    best = 0.0
    for i, p in enumerate(points):
        for r in points[i + 1:]:
            best = max(best, math.hypot(p[0] - r[0], p[1] - r[1]))
    return best


@dataclass(frozen=True, slots=True)
class Inertia:
    """Inertia constants of one machine's boom, stick and bucket (build with `Inertia.of`).

    Attributes
    ----------
    length_m : tuple of 3 float
        The ℓ used for each body, m.
    inertia_kgm2 : tuple of 3 float
        Rotational inertia of boom, stick, bucket (empty) about their CoG, kg·m² (m ℓ² / 12).
    """

    length_m: Triple
    inertia_kgm2: Triple
    # constants of D (see the module docstring); the bucket's mass is m3 = bucket_kg + payload
    _a1: float
    _a2: float
    _m2: float
    _m3: float
    _d11_0: float  # I1 + m1|c1|² + m2 a1²
    _d22_0: float  # I2 + m2|c2|²
    _d33_u: float  # ℓ3²/12 + |c3|², per kg of bucket + payload
    _s2x: float  # stick CoG in its frame, m
    _s2y: float
    _b3x: float  # bucket CoG in its frame, m
    _b3y: float

    @classmethod
    def of(cls, m: Machine) -> Inertia:
        """The slender-body inertia model of machine ``m``."""
        lk, ms, p = m.linkage, m.mass, m.pins
        length = (
            _max_pin_distance((p.boom_joint, p.boom_cyl_rod, p.stick_cyl_base, p.stick_joint)),
            _max_pin_distance((p.stick_joint, p.stick_cyl_rod, p.bucket_cyl_base, p.rocker_pivot, p.bucket_joint)),
            _max_pin_distance((p.bucket_joint, p.link_pin, p.tool_point)),
        )
        inertia = (
            ms.boom_kg * length[0] ** 2 / 12.0,
            ms.stick_kg * length[1] ** 2 / 12.0,
            ms.bucket_kg * length[2] ** 2 / 12.0,
        )
        a1, a2, m2 = lk.a1, lk.a2, ms.stick_kg
        return cls(
            length, inertia, a1, a2, m2, ms.bucket_kg,
            inertia[0] + ms.boom_kg * (ms.boom_x ** 2 + ms.boom_y ** 2) + m2 * a1 * a1,
            inertia[1] + m2 * (ms.stick_x ** 2 + ms.stick_y ** 2),
            length[2] ** 2 / 12.0 + ms.bucket_x ** 2 + ms.bucket_y ** 2,
            ms.stick_x, ms.stick_y, ms.bucket_x, ms.bucket_y,
        )


def _dx(c: Inertia, q2: float, q3: float, payload_kg: float) -> tuple[float, ...]:
    """D (6 entries) and X12, X13, X23; they depend on the relative angles q2, q3 only."""
    m3 = c._m3 + payload_kg
    a1, a2 = c._a1, c._a2
    cq2, sq2 = math.cos(q2), math.sin(q2)
    cq3, sq3 = math.cos(q3), math.sin(q3)
    cq23, sq23 = math.cos(q2 + q3), math.sin(q2 + q3)
    # ρ12·ρ22 = a1 (sx cos q2 − sy sin q2), ρ12×ρ22 = a1 (sx sin q2 + sy cos q2), likewise
    p2x, p2y = c._m2 * a1 * c._s2x, c._m2 * a1 * c._s2y
    d11 = c._d11_0 + m3 * a1 * a1
    d22 = c._d22_0 + m3 * a2 * a2
    d33 = m3 * c._d33_u
    d12 = p2x * cq2 - p2y * sq2 + m3 * a1 * a2 * cq2
    x12 = p2x * sq2 + p2y * cq2 + m3 * a1 * a2 * sq2
    t = m3 * a1
    d13 = t * (c._b3x * cq23 - c._b3y * sq23)
    x13 = t * (c._b3x * sq23 + c._b3y * cq23)
    t = m3 * a2
    d23 = t * (c._b3x * cq3 - c._b3y * sq3)
    x23 = t * (c._b3x * sq3 + c._b3y * cq3)
    return d11, d22, d33, d12, d13, d23, x12, x13, x23


def mass_matrix(c: Inertia, q: Sequence[float], payload_kg: float = 0.0) -> Matrix3:
    """M(q) = Sᵀ D S, kg·m², symmetric positive definite (joint coordinates)."""
    d11, d22, d33, d12, d13, d23, _, _, _ = _dx(c, q[1], q[2], payload_kg)
    m33 = d33
    m23 = d23 + d33
    m22 = d22 + 2.0 * d23 + d33
    m13 = d13 + d23 + d33
    m12 = d12 + d13 + d22 + 2.0 * d23 + d33
    m11 = d11 + d22 + d33 + 2.0 * (d12 + d13 + d23)
    return ((m11, m12, m13), (m12, m22, m23), (m13, m23, m33))


def bias_torques(c: Inertia, q: Sequence[float], qd: Sequence[float], payload_kg: float = 0.0) -> Triple:
    """C(q, q̇) q̇ = Sᵀ h, N·m: the Coriolis and centrifugal torques in joint coordinates."""
    *_, x12, x13, x23 = _dx(c, q[1], q[2], payload_kg)
    w1 = qd[0]
    w2 = w1 + qd[1]
    w3 = w2 + qd[2]
    w1s, w2s, w3s = w1 * w1, w2 * w2, w3 * w3
    # h_i = −Σ_j X_ij ω_j², X antisymmetric
    h1 = -(x12 * w2s + x13 * w3s)
    h2 = x12 * w1s - x23 * w3s
    h3 = x13 * w1s + x23 * w2s
    return (h1 + h2 + h3, h2 + h3, h3)


def inertial_torques(
    c: Inertia, q2: float, q3: float, qd: Sequence[float], qdd: Sequence[float], payload_kg: float = 0.0
) -> Triple:
    """M(q) q̈ + C(q, q̇) q̇, N·m, in one pass (M and C do not depend on q1).

    ``q2``, ``q3``: stick and bucket joint angles, rad; ``qd``, ``qdd``: joint rates (rad/s)
    and accelerations (rad/s²), boom, stick, bucket.
    """
    d11, d22, d33, d12, d13, d23, x12, x13, x23 = _dx(c, q2, q3, payload_kg)
    # absolute angular rates and accelerations ω = S q̇, ω̇ = S q̈
    w1 = qd[0]
    w2 = w1 + qd[1]
    w3 = w2 + qd[2]
    a1 = qdd[0]
    a2 = a1 + qdd[1]
    a3 = a2 + qdd[2]
    w1s, w2s, w3s = w1 * w1, w2 * w2, w3 * w3
    # Q = D ω̇ + h (absolute coordinates), then Sᵀ Q
    t1 = d11 * a1 + d12 * a2 + d13 * a3 - (x12 * w2s + x13 * w3s)
    t2 = d12 * a1 + d22 * a2 + d23 * a3 + x12 * w1s - x23 * w3s
    t3 = d13 * a1 + d23 * a2 + d33 * a3 + x13 * w1s + x23 * w2s
    return (t1 + t2 + t3, t2 + t3, t3)


__all__ = ["Inertia", "bias_torques", "inertial_torques", "mass_matrix"]
