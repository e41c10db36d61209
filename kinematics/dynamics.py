"""Rigid-body inertia of the front linkage: M(q) and C(q, q̇) q̇ of the planar 3-link chain.

Equation of motion (Lagrange), joint angles q of the D-H chain (``docs/architecture.md``):

    M(q) q̈ + C(q, q̇) q̇ + g(q) = diag(∂L/∂q) f + Jᵀ F_ext

g(q) is `statics.gravity_torques`; this module holds the left-hand inertia terms, shared by the
plant (`sim.arm`) and the force estimator (`controller.estimator`, which subtracts them from
the quasi-static balance). The model is what a machine description gives: each body k —
boom, stick, bucket (+ payload at the bucket's CoG) — has its mass m_k at its CoG
(`machine.MassModel`, D-H body frames) and the rotational inertia of a slender body about it,
I_k = m_k ℓ_k² / 12, ℓ_k the largest pin-to-pin distance on the body (boom: boom joint ↔ stick
joint …; the payload shares the bucket's ℓ) — unless the machine's mass model carries identified
values (`machine.MassModel.inertia_kgm2`, from a calibration, `controller.calibration`), which then
replace I_1..I_3 (the payload keeps its slender-body share). Rocker, link and cylinders carry weight in g(q)
but their inertia is neglected (< 10 % of the moving mass, slow relative to their pins).

Closed form. With absolute angles θ = S q (θ1 = q1, θ2 = q1 + q2, θ3 = q1 + q2 + q3) the CoG
of body k is p_k = O + Σ_{i≤k} ρ_ik, with ρ_ik = a_i e(θ_i) for i < k (the link vectors) and
ρ_kk = R(θ_k) c_k (the CoG in its frame). Then, with D_ij = Σ_k m_k ρ_ik·ρ_jk (+ I_i on the
diagonal) and X_ij = Σ_k m_k ρ_ik × ρ_jk (scalar cross product, antisymmetric),

    D(θ) ω̇ + h = Q,    h_i = −Σ_j X_ij ω_j²,     M = Sᵀ D S,   C(q, q̇) q̇ = Sᵀ h.

D and X depend on the relative angles q2, q3 only, so neither M nor C does on q1. Their
formulas live in one plain-float kernel, `inertia_dx`, fed with cos/sin of q2, q3, q2 + q3 (a
tick has them already); `inertia_terms` maps them to M and C q̇ for `mass_matrix` and
`bias_torques`, and `inertial_torques` (the force estimator, every tick) forms Sᵀ (D ω̇ + h)
from them in one pass. The plant's step (`sim.arm`, every 2 ms by default) uses
`inertia_kernel`, the two fused with the machine's constants hoisted out, the same operations
term by term (a test holds it to them bit for bit).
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
        Rotational inertia of boom, stick, bucket (empty) about their CoG, kg·m² (m ℓ² / 12, or
        the mass model's ``inertia_kgm2`` where it gives them).
    """

    length_m: Triple
    inertia_kgm2: Triple
    # constants of D and X (see the module docstring); the bucket's mass is m3 = bucket_kg + payload
    _a1: float
    _a2: float
    _m3: float
    _d11_0: float  # I1 + m1|c1|² + m2 a1²
    _d22_0: float  # I2 + m2|c2|²
    _d33_u: float  # ℓ3²/12 + |c3|², per kg of bucket + payload
    _p2x: float  # m2 a1 c2: the stick's part of ρ12·ρ22, ρ12×ρ22 (c2 its CoG in its frame), kg·m²
    _p2y: float
    _b3x: float  # bucket CoG in its frame, m
    _b3y: float
    _d33_x: float = 0.0  # I3 − m_bucket ℓ3²/12: an identified bucket inertia's excess over the slender body, kg·m²

    @classmethod
    def of(cls, m: Machine) -> Inertia:
        """The slender-body inertia model of machine ``m``."""
        lk, ms, p = m.linkage, m.mass, m.pins
        length = (
            _max_pin_distance((p.boom_joint, p.boom_cyl_rod, p.stick_cyl_base, p.stick_joint)),
            _max_pin_distance((p.stick_joint, p.stick_cyl_rod, p.bucket_cyl_base, p.rocker_pivot, p.bucket_joint)),
            _max_pin_distance((p.bucket_joint, p.link_pin, p.tool_point)),
        )
        slender = (
            ms.boom_kg * length[0] ** 2 / 12.0,
            ms.stick_kg * length[1] ** 2 / 12.0,
            ms.bucket_kg * length[2] ** 2 / 12.0,
        )
        inertia = slender if ms.inertia_kgm2 is None else tuple(float(v) for v in ms.inertia_kgm2)
        a1, a2, m2 = lk.a1, lk.a2, ms.stick_kg
        return cls(
            length, inertia, a1, a2, ms.bucket_kg,
            inertia[0] + ms.boom_kg * (ms.boom_x ** 2 + ms.boom_y ** 2) + m2 * a1 * a1,
            inertia[1] + m2 * (ms.stick_x ** 2 + ms.stick_y ** 2),
            length[2] ** 2 / 12.0 + ms.bucket_x ** 2 + ms.bucket_y ** 2,
            m2 * a1 * ms.stick_x, m2 * a1 * ms.stick_y, ms.bucket_x, ms.bucket_y,
            # d33 = m3 (ℓ3²/12 + |c3|²) + (I3 − m_bucket ℓ3²/12); exactly 0.0 for the slender model
            0.0 if ms.inertia_kgm2 is None else inertia[2] - slender[2],
        )


def inertia_dx(
    c: Inertia, cq2: float, sq2: float, cq3: float, sq3: float, cq23: float, sq23: float,
    payload_kg: float = 0.0,
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """D (its six unique entries) and X12, X13, X23 of the module docstring, kg·m².

    They depend on the relative angles q2, q3 only; this is the one place their formulas live
    (`inertia_terms` maps them to joint space, `inertial_torques` uses them directly).

    Parameters
    ----------
    c : Inertia
        The machine's inertia model.
    cq2, sq2, cq3, sq3, cq23, sq23 : float
        cos/sin of the stick and bucket joint angles q2, q3 and of q2 + q3.
    payload_kg : float
        Payload at the bucket's CoG, kg.

    Returns
    -------
    tuple of 9 float
        ``(d11, d22, d33, d12, d13, d23, x12, x13, x23)``.
    """
    m3 = c._m3 + payload_kg
    a1, a2 = c._a1, c._a2
    # ρ12·ρ22 = a1 (sx cos q2 − sy sin q2), ρ12×ρ22 = a1 (sx sin q2 + sy cos q2), likewise
    p2x, p2y, b3x, b3y = c._p2x, c._p2y, c._b3x, c._b3y
    d11 = c._d11_0 + m3 * a1 * a1
    d22 = c._d22_0 + m3 * a2 * a2
    d33 = m3 * c._d33_u + c._d33_x
    t = m3 * a1
    d13 = t * (b3x * cq23 - b3y * sq23)
    x13 = t * (b3x * sq23 + b3y * cq23)
    t = t * a2
    d12 = p2x * cq2 - p2y * sq2 + t * cq2
    x12 = p2x * sq2 + p2y * cq2 + t * sq2
    t = m3 * a2
    d23 = t * (b3x * cq3 - b3y * sq3)
    x23 = t * (b3x * sq3 + b3y * cq3)
    return d11, d22, d33, d12, d13, d23, x12, x13, x23


def inertia_terms(
    c: Inertia, cq2: float, sq2: float, cq3: float, sq3: float, cq23: float, sq23: float,
    qd1: float, qd2: float, qd3: float, payload_kg: float = 0.0,
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """The unique entries of M(q) and the bias torques C(q, q̇) q̇, in joint coordinates.

    M = Sᵀ D S and C q̇ = Sᵀ h from `inertia_dx`: the kernel behind `mass_matrix`,
    `bias_torques` and the plant's step (`sim.arm`, which has the cos/sin from its pose record).

    Parameters
    ----------
    c : Inertia
        The machine's inertia model.
    cq2, sq2, cq3, sq3, cq23, sq23 : float
        cos/sin of the stick and bucket joint angles q2, q3 and of q2 + q3.
    qd1, qd2, qd3 : float
        Joint rates q̇, rad/s (boom, stick, bucket).
    payload_kg : float
        Payload at the bucket's CoG, kg.

    Returns
    -------
    tuple of 9 float
        ``(m11, m12, m13, m22, m23, m33, h1, h2, h3)``: M, kg·m² (symmetric), and
        C(q, q̇) q̇ = (h1, h2, h3), N·m.
    """
    d11, d22, d33, d12, d13, d23, x12, x13, x23 = inertia_dx(c, cq2, sq2, cq3, sq3, cq23, sq23, payload_kg)
    # M = Sᵀ D S (S lower-triangular ones)
    m23 = d23 + d33
    m22 = d22 + d23 + m23
    m13 = d13 + m23
    m12 = d12 + d13 + m22
    m11 = d11 + d22 + d33 + 2.0 * (d12 + d13 + d23)
    # C q̇ = Sᵀ h, h_i = −Σ_j X_ij ω_j² (X antisymmetric), ω = S q̇
    w1s = qd1 * qd1
    w2 = qd1 + qd2
    w2s = w2 * w2
    w3 = w2 + qd3
    w3s = w3 * w3
    h3 = x13 * w1s + x23 * w2s
    h23 = x12 * w1s - x23 * w3s + h3
    return m11, m12, m13, m22, m23, d33, h23 - (x12 * w2s + x13 * w3s), h23, h3


def inertia_kernel(c: Inertia):
    """``terms(cq2, sq2, cq3, sq3, cq23, sq23, qd1, qd2, qd3, payload_kg)`` -> the 9 floats of
    `inertia_terms` for the machine of ``c``: `inertia_dx` and `inertia_terms` fused into one
    closure over the constants of ``c``, the same floating-point operations in the same order
    (the plant's step calls it every step, where the second call, the attribute reads and
    the intermediate 9-tuple are a measurable part; `tests/test_dynamics.py` holds the two
    equal bit for bit). The arguments are those of `inertia_terms` without ``c``."""
    a1, a2, m3_0 = c._a1, c._a2, c._m3
    d11_0, d22_0, d33_u, d33_x = c._d11_0, c._d22_0, c._d33_u, c._d33_x
    p2x, p2y, b3x, b3y = c._p2x, c._p2y, c._b3x, c._b3y

    def terms(cq2: float, sq2: float, cq3: float, sq3: float, cq23: float, sq23: float,
              qd1: float, qd2: float, qd3: float, payload_kg: float):
        # D and X, as `inertia_dx`
        m3 = m3_0 + payload_kg
        d11 = d11_0 + m3 * a1 * a1
        d22 = d22_0 + m3 * a2 * a2
        d33 = m3 * d33_u + d33_x
        t = m3 * a1
        d13 = t * (b3x * cq23 - b3y * sq23)
        x13 = t * (b3x * sq23 + b3y * cq23)
        t = t * a2
        d12 = p2x * cq2 - p2y * sq2 + t * cq2
        x12 = p2x * sq2 + p2y * cq2 + t * sq2
        t = m3 * a2
        d23 = t * (b3x * cq3 - b3y * sq3)
        x23 = t * (b3x * sq3 + b3y * cq3)
        # M = Sᵀ D S and C q̇ = Sᵀ h, as `inertia_terms`
        m23 = d23 + d33
        m22 = d22 + d23 + m23
        m13 = d13 + m23
        m12 = d12 + d13 + m22
        m11 = d11 + d22 + d33 + 2.0 * (d12 + d13 + d23)
        w1s = qd1 * qd1
        w2 = qd1 + qd2
        w2s = w2 * w2
        w3 = w2 + qd3
        w3s = w3 * w3
        h3 = x13 * w1s + x23 * w2s
        h23 = x12 * w1s - x23 * w3s + h3
        return m11, m12, m13, m22, m23, d33, h23 - (x12 * w2s + x13 * w3s), h23, h3

    return terms


def _terms_at(c: Inertia, q2: float, q3: float, qd: Sequence[float], payload_kg: float):
    return inertia_terms(c, math.cos(q2), math.sin(q2), math.cos(q3), math.sin(q3),
                         math.cos(q2 + q3), math.sin(q2 + q3), qd[0], qd[1], qd[2], payload_kg)


def mass_matrix(c: Inertia, q: Sequence[float], payload_kg: float = 0.0) -> Matrix3:
    """M(q) = Sᵀ D S, kg·m², symmetric positive definite (joint coordinates)."""
    m11, m12, m13, m22, m23, m33, _, _, _ = _terms_at(c, q[1], q[2], (0.0, 0.0, 0.0), payload_kg)
    return ((m11, m12, m13), (m12, m22, m23), (m13, m23, m33))


def bias_torques(c: Inertia, q: Sequence[float], qd: Sequence[float], payload_kg: float = 0.0) -> Triple:
    """C(q, q̇) q̇ = Sᵀ h, N·m: the Coriolis and centrifugal torques in joint coordinates."""
    *_, h1, h2, h3 = _terms_at(c, q[1], q[2], qd, payload_kg)
    return (h1, h2, h3)


def inertial_torques(
    c: Inertia, q2: float, q3: float, qd: Sequence[float], qdd: Sequence[float], payload_kg: float = 0.0
) -> Triple:
    """M(q) q̈ + C(q, q̇) q̇, N·m, in one pass (M and C do not depend on q1).

    ``q2``, ``q3``: stick and bucket joint angles, rad; ``qd``, ``qdd``: joint rates (rad/s)
    and accelerations (rad/s²), boom, stick, bucket.
    """
    d11, d22, d33, d12, d13, d23, x12, x13, x23 = inertia_dx(
        c, math.cos(q2), math.sin(q2), math.cos(q3), math.sin(q3), math.cos(q2 + q3), math.sin(q2 + q3),
        payload_kg)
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


__all__ = ["Inertia", "bias_torques", "inertia_dx", "inertia_kernel", "inertia_terms", "inertial_torques", "mass_matrix"]
