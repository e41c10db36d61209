"""Rigid-body dynamics of the front linkage: boom, stick and bucket as a planar 3-link chain.

Equation of motion (Lagrange), joint angles q of the D-H chain (``ARCHITECTURE.md``):

    M(q) q̈ + C(q, q̇) q̇ + g(q) = diag(∂L/∂q) f + Jᵀ F_ext

* g(q) = ∂V/∂q is the gravity of the whole front linkage — boom, stick, bucket, rocker, link
  and the cylinders (CoG at mid-length) — plus the payload at the bucket CoG, exactly as
  `kinematics.gravity_torques` computes it, so the plant and any estimator agree on statics.
  The hot path evaluates it in the fused float routine `kinematics.fused.pose_terms`
  (`ArmModel.geometry`), which repeats the kinematics formulas term by term; the tests hold it
  to `kinematics.gravity_torques`, `ram_lengths`, `moment_arms` and `fk_jac` at round-off level.
* M(q) and C(q, q̇) q̇ are `kinematics.dynamics` (slender-body inertia of boom, stick and bucket
  + payload, in closed form); the hot path repeats its formulas fused with the integration
  step, and the tests hold `ArmModel.mass_matrix` / `bias_torques` to it.

Integration: fixed step, semi-implicit (symplectic) Euler — the velocity first, then the
position with the new velocity. Dissipative forces that are stiff at a 1 ms step are taken
implicitly in the velocity: a linear damping per ram (f_i = f0_i − c_i L̇_i, the hydraulic
damping of `sim.hydraulics`) and a tool-point damping matrix K (F = F0 − K v_tip, the
velocity-regularised soil resistance):

    (M + Δt (diag(c r²) + J_xyᵀ K J_xy)) q̇⁺ = M q̇ + Δt (r∘f0 − g + Jᵀ F0 − C q̇)
    q⁺ = q + Δt q̇⁺

End stops: the stroke limits map to the joint range [q_min, q_max] of the machine. A joint
whose step would pass its stop is held: it gets the velocity that lands it exactly on the stop,
the free joints are re-solved from their own rows with that velocity prescribed (the stop's
reaction acts on the stopped joint only, so its deceleration does not leak into the others),
and its velocity is then zeroed — a perfectly inelastic stop, a kinematic constraint rather
than a spring.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from kinematics import Machine, gravity_torques, potential_energy
from kinematics.dynamics import Inertia, bias_torques, mass_matrix
from kinematics.fused import pose_terms

Triple = tuple[float, float, float]
Matrix3 = tuple[Triple, Triple, Triple]

@dataclass(frozen=True, slots=True)
class ArmState:
    """Joint angles q (rad) and rates q̇ (rad/s), ordered boom, stick, bucket."""

    q: Triple
    qd: Triple


class ArmModel:
    """Dynamics of one machine's front linkage (constants derived once from the `Machine`).

    Parameters
    ----------
    machine : kinematics.Machine
        Geometry, masses and stroke-limited joint range.
    stops : bool
        Apply the end stops (default True); the energy tests switch them off.

    Attributes
    ----------
    inertia : kinematics.dynamics.Inertia
        The machine's inertia model (M and C q̇ come from it).
    inertia_kgm2 : tuple of 3 float
        Rotational inertia of boom, stick, bucket about their CoG, kg·m² (m ℓ² / 12).
    length_m : tuple of 3 float
        The ℓ used for each body, m.
    """

    def __init__(self, machine: Machine, *, stops: bool = True) -> None:
        self.machine = machine
        self.stops = stops
        self.inertia = Inertia.of(machine)
        self.length_m = self.inertia.length_m
        self.inertia_kgm2 = self.inertia.inertia_kgm2
        self.q_min = machine.q_min
        self.q_max = machine.q_max
        #: ``geometry(q1, q2, q3) -> kinematics.fused.PoseTerms``: everything the step needs at
        #: one pose (tool pose, Jacobian, ram lengths, moment arms, gravity, cos/sin).
        self.geometry = pose_terms(machine)
        #: ``advance(geom, q1, q2, q3, qd1, qd2, qd3, f01, f02, f03, c1, c2, c3, fx, fy, mz,
        #: kxx, kxy, kyx, kyy, payload_kg, dt) -> (q1, q2, q3, qd1, qd2, qd3)``: one
        #: semi-implicit Euler step from q, with ``geom = geometry(q)``. Ram i delivers
        #: f0_i − c_i L̇_i⁺ (L̇⁺ = r_i q̇_i⁺); the tool point receives (fx, fy, mz) − K v_tip⁺,
        #: K = [[kxx, kxy], [kyx, kyy]] N·s/m; gravity includes ``payload_kg``; the end stops
        #: are applied (if enabled).
        self.advance = _make_advance(self)

    # ------------------------------------------------------------------ mass matrix

    def mass_matrix(self, q: Sequence[float], payload_kg: float = 0.0) -> Matrix3:
        """M(q), kg·m², symmetric positive definite (`kinematics.dynamics.mass_matrix`)."""
        return mass_matrix(self.inertia, q, payload_kg)

    def bias_torques(self, q: Sequence[float], qd: Sequence[float], payload_kg: float = 0.0) -> Triple:
        """C(q, q̇) q̇, N·m (`kinematics.dynamics.bias_torques`)."""
        return bias_torques(self.inertia, q, qd, payload_kg)

    def gravity(self, q: Sequence[float], payload_kg: float = 0.0) -> Triple:
        """g(q), N·m — `kinematics.gravity_torques` itself (the reference the hot path matches)."""
        return gravity_torques(self.machine, q, payload_kg)

    def kinetic_energy(self, q: Sequence[float], qd: Sequence[float], payload_kg: float = 0.0) -> float:
        """T = ½ q̇ᵀ M q̇, J."""
        M = self.mass_matrix(q, payload_kg)
        return 0.5 * sum(qd[i] * M[i][j] * qd[j] for i in range(3) for j in range(3))

    def energy(self, q: Sequence[float], qd: Sequence[float], payload_kg: float = 0.0) -> float:
        """T + V with V = `kinematics.potential_energy`, J."""
        return self.kinetic_energy(q, qd, payload_kg) + potential_energy(self.machine, q, payload_kg)

    # ------------------------------------------------------------------ integration

    def step(
        self,
        state: ArmState,
        ram_forces: Sequence[float],
        wrench_ext: Sequence[float] = (0.0, 0.0, 0.0),
        payload_kg: float = 0.0,
        dt: float = 1e-3,
    ) -> ArmState:
        """Advance ``state`` by ``dt`` under explicit ram forces (N) and a tool-point wrench.

        ``wrench_ext`` = (Fx, Fy, Mz) applied to the bucket at the tool point (N, N·m).
        Deterministic; semi-implicit Euler; end stops as in the module docstring.
        """
        q, qd = state.q, state.qd
        geom = self.geometry(q[0], q[1], q[2])
        r = self.advance(
            geom, q[0], q[1], q[2], qd[0], qd[1], qd[2],
            ram_forces[0], ram_forces[1], ram_forces[2], 0.0, 0.0, 0.0,
            wrench_ext[0], wrench_ext[1], wrench_ext[2], 0.0, 0.0, 0.0, 0.0,
            payload_kg, dt,
        )
        return ArmState((r[0], r[1], r[2]), (r[3], r[4], r[5]))


def _make_advance(model: ArmModel):
    ms, lk = model.machine.mass, model.machine.linkage
    a1, a2 = lk.a1, lk.a2
    m2, m3_0 = ms.stick_kg, ms.bucket_kg
    l3_12 = model.length_m[2] ** 2 / 12.0
    i1, i2 = model.inertia_kgm2[0], model.inertia_kgm2[1]
    # constant parts of D (absolute-angle inertia); the bucket's mass m3 = m3_0 + payload
    d11_0 = i1 + ms.boom_kg * (ms.boom_x ** 2 + ms.boom_y ** 2) + m2 * a1 * a1
    d22_0 = i2 + m2 * (ms.stick_x ** 2 + ms.stick_y ** 2)
    d33_u = l3_12 + ms.bucket_x ** 2 + ms.bucket_y ** 2  # per kg of bucket + payload
    a1a1, a2a2, a1a2 = a1 * a1, a2 * a2, a1 * a2
    # ρ12·ρ22 = a1 (sx cos q2 − sy sin q2), ρ12×ρ22 = a1 (sx sin q2 + sy cos q2), likewise
    p2x, p2y = m2 * a1 * ms.stick_x, m2 * a1 * ms.stick_y
    b3x, b3y = ms.bucket_x, ms.bucket_y
    stops = model.stops
    lo1, lo2, lo3 = model.q_min
    hi1, hi2, hi3 = model.q_max

    def advance(geom, q1, q2, q3, qd1, qd2, qd3, f01, f02, f03, c1_, c2_, c3_,
                fx, fy, mz, kxx, kxy, kyx, kyy, payload_kg, dt):
        j00, j01, j02, j10, j11, j12 = geom.j00, geom.j01, geom.j02, geom.j10, geom.j11, geom.j12
        r1, r2, r3 = geom.arm1_m, geom.arm2_m, geom.arm3_m
        gs1, gs2, gs3 = geom.grav1_nm, geom.grav2_nm, geom.grav3_nm
        gp1, gp2, gp3 = geom.payload1_nm_per_kg, geom.payload2_nm_per_kg, geom.payload3_nm_per_kg
        c1, s1, c12, s12, c123, s123 = geom.c1, geom.s1, geom.c12, geom.s12, geom.c123, geom.s123
        m3 = m3_0 + payload_kg
        # relative angles from the absolute ones
        cq2 = c1 * c12 + s1 * s12
        sq2 = c1 * s12 - s1 * c12
        cq3 = c12 * c123 + s12 * s123
        sq3 = c12 * s123 - s12 * c123
        cq23 = c1 * c123 + s1 * s123
        sq23 = c1 * s123 - s1 * c123
        # D_ij = Σ_k m_k ρ_ik·ρ_jk (+ I), X_ij = Σ_k m_k ρ_ik × ρ_jk
        d11 = d11_0 + m3 * a1a1
        d22 = d22_0 + m3 * a2a2
        d33 = m3 * d33_u
        d12 = p2x * cq2 - p2y * sq2 + m3 * a1a2 * cq2
        x12 = p2x * sq2 + p2y * cq2 + m3 * a1a2 * sq2
        t = m3 * a1
        d13 = t * (b3x * cq23 - b3y * sq23)
        x13 = t * (b3x * sq23 + b3y * cq23)
        t = m3 * a2
        d23 = t * (b3x * cq3 - b3y * sq3)
        x23 = t * (b3x * sq3 + b3y * cq3)
        # M = Sᵀ D S (S lower-triangular ones)
        m33 = d33
        m23 = d23 + d33
        m22 = d22 + d23 + m23
        m13 = d13 + m23
        m12 = d12 + d13 + m22
        m11 = d11 + d22 + d33 + 2.0 * (d12 + d13 + d23)
        # C q̇ = Sᵀ h, h_i = −Σ_j X_ij ω_j²
        w1s = qd1 * qd1
        w2 = qd1 + qd2
        w2s = w2 * w2
        w3 = w2 + qd3
        w3s = w3 * w3
        h3 = x13 * w1s + x23 * w2s
        h23 = x12 * w1s - x23 * w3s + h3
        h123 = h23 - (x12 * w2s + x13 * w3s)
        # rhs = M q̇ + Δt (r∘f0 − g + Jᵀ F0 − C q̇)
        b1 = m11 * qd1 + m12 * qd2 + m13 * qd3 + dt * (
            r1 * f01 - gs1 - payload_kg * gp1 + j00 * fx + j10 * fy + mz - h123)
        b2 = m12 * qd1 + m22 * qd2 + m23 * qd3 + dt * (
            r2 * f02 - gs2 - payload_kg * gp2 + j01 * fx + j11 * fy + mz - h23)
        b3 = m13 * qd1 + m23 * qd2 + m33 * qd3 + dt * (
            r3 * f03 - gs3 - payload_kg * gp3 + j02 * fx + j12 * fy + mz - h3)
        # A = M + Δt (diag(c r²) + J_xyᵀ K J_xy)
        a11 = m11 + dt * c1_ * r1 * r1
        a22 = m22 + dt * c2_ * r2 * r2
        a33 = m33 + dt * c3_ * r3 * r3
        if kxx != 0.0 or kxy != 0.0 or kyx != 0.0 or kyy != 0.0:
            u1 = dt * (kxx * j00 + kxy * j10)
            u2 = dt * (kxx * j01 + kxy * j11)
            u3 = dt * (kxx * j02 + kxy * j12)
            v1 = dt * (kyx * j00 + kyy * j10)
            v2 = dt * (kyx * j01 + kyy * j11)
            v3 = dt * (kyx * j02 + kyy * j12)
            a11 += j00 * u1 + j10 * v1
            a12 = m12 + j00 * u2 + j10 * v2
            a13 = m13 + j00 * u3 + j10 * v3
            a21 = m12 + j01 * u1 + j11 * v1
            a22 += j01 * u2 + j11 * v2
            a23 = m23 + j01 * u3 + j11 * v3
            a31 = m13 + j02 * u1 + j12 * v1
            a32 = m23 + j02 * u2 + j12 * v2
            a33 += j02 * u3 + j12 * v3
        else:
            a12 = a21 = m12
            a13 = a31 = m13
            a23 = a32 = m23
        # Cramer's rule
        k11 = a22 * a33 - a23 * a32
        k12 = a23 * a31 - a21 * a33
        k13 = a21 * a32 - a22 * a31
        inv = 1.0 / (a11 * k11 + a12 * k12 + a13 * k13)
        nqd1 = (b1 * k11 + a12 * (b3 * a23 - b2 * a33) + a13 * (b2 * a32 - b3 * a22)) * inv
        nqd2 = (a11 * (b2 * a33 - b3 * a23) + b1 * k12 + a13 * (b3 * a21 - b2 * a31)) * inv
        nqd3 = (a11 * (b3 * a22 - b2 * a32) + a12 * (b2 * a31 - b3 * a21) + b1 * k13) * inv
        nq1 = q1 + dt * nqd1
        nq2 = q2 + dt * nqd2
        nq3 = q3 + dt * nqd3
        if stops and (nq1 > hi1 or nq1 < lo1 or nq2 > hi2 or nq2 < lo2 or nq3 > hi3 or nq3 < lo3):
            o1 = nq1 > hi1 or nq1 < lo1
            o2 = nq2 > hi2 or nq2 < lo2
            o3 = nq3 > hi3 or nq3 < lo3
            if o1 + o2 + o3 == 1:
                # one joint on its stop (the common case): prescribe its velocity, solve the
                # other two from their rows (2×2), re-check them
                if o1:
                    e1 = hi1 if nq1 > hi1 else lo1
                    v = (e1 - q1) / dt
                    p1 = b2 - a21 * v
                    p2 = b3 - a31 * v
                    det = a22 * a33 - a23 * a32
                    x = (p1 * a33 - a23 * p2) / det
                    z = (a22 * p2 - a32 * p1) / det
                    nq2 = q2 + dt * x
                    nq3 = q3 + dt * z
                    if lo2 <= nq2 <= hi2 and lo3 <= nq3 <= hi3:
                        return e1, nq2, nq3, 0.0, x, z
                elif o2:
                    e2 = hi2 if nq2 > hi2 else lo2
                    v = (e2 - q2) / dt
                    p1 = b1 - a12 * v
                    p2 = b3 - a32 * v
                    det = a11 * a33 - a13 * a31
                    x = (p1 * a33 - a13 * p2) / det
                    z = (a11 * p2 - a31 * p1) / det
                    nq1 = q1 + dt * x
                    nq3 = q3 + dt * z
                    if lo1 <= nq1 <= hi1 and lo3 <= nq3 <= hi3:
                        return nq1, e2, nq3, x, 0.0, z
                else:
                    e3 = hi3 if nq3 > hi3 else lo3
                    v = (e3 - q3) / dt
                    p1 = b1 - a13 * v
                    p2 = b2 - a23 * v
                    det = a11 * a22 - a12 * a21
                    x = (p1 * a22 - a12 * p2) / det
                    z = (a11 * p2 - a21 * p1) / det
                    nq1 = q1 + dt * x
                    nq2 = q2 + dt * z
                    if lo1 <= nq1 <= hi1 and lo2 <= nq2 <= hi2:
                        return nq1, nq2, e3, x, z, 0.0
            return _stopped(((a11, a12, a13), (a21, a22, a23), (a31, a32, a33)), (b1, b2, b3),
                            (q1, q2, q3), (nqd1, nqd2, nqd3), (lo1, lo2, lo3), (hi1, hi2, hi3), dt)
        return nq1, nq2, nq3, nqd1, nqd2, nqd3

    return advance


def _stopped(A, b, q, qd, lo, hi, dt):
    """Velocity solve with joints held at their stops (the rare path of `advance`).

    A joint whose step would pass a stop gets the velocity that lands it on the stop; the
    free joints are solved from their own rows with that velocity prescribed (the stop's
    reaction acts only on the stopped joint); repeated until no free joint passes a stop.
    The stopped joints end at the stop with zero velocity (an inelastic stop).
    """
    held = [False, False, False]
    qn = [0.0, 0.0, 0.0]
    v = list(qd)
    for _ in range(3):
        changed = False
        for i in range(3):
            if held[i]:
                continue
            qi = q[i] + dt * v[i]
            if qi > hi[i] or qi < lo[i]:
                held[i] = True
                qn[i] = hi[i] if qi > hi[i] else lo[i]
                v[i] = (qn[i] - q[i]) / dt
                changed = True
        if not changed:
            break
        free = [i for i in range(3) if not held[i]]
        if not free:
            break
        rhs = [b[i] - sum(A[i][j] * v[j] for j in range(3) if held[j]) for i in free]
        sub = [[A[i][j] for j in free] for i in free]
        for i, x in zip(free, _solve_small(sub, rhs)):
            v[i] = x
    for i in range(3):
        if held[i]:
            v[i] = 0.0
        else:
            qn[i] = q[i] + dt * v[i]
    return qn[0], qn[1], qn[2], v[0], v[1], v[2]


def _solve_small(A, b):
    """Solve a 1×1, 2×2 or 3×3 system (Cramer's rule)."""
    n = len(b)
    if n == 1:
        return [b[0] / A[0][0]]
    if n == 2:
        det = A[0][0] * A[1][1] - A[0][1] * A[1][0]
        return [(b[0] * A[1][1] - A[0][1] * b[1]) / det, (A[0][0] * b[1] - A[1][0] * b[0]) / det]
    (a11, a12, a13), (a21, a22, a23), (a31, a32, a33) = A
    b1, b2, b3 = b
    k11 = a22 * a33 - a23 * a32
    k12 = a23 * a31 - a21 * a33
    k13 = a21 * a32 - a22 * a31
    inv = 1.0 / (a11 * k11 + a12 * k12 + a13 * k13)
    return [
        (b1 * k11 + a12 * (b3 * a23 - b2 * a33) + a13 * (b2 * a32 - b3 * a22)) * inv,
        (a11 * (b2 * a33 - b3 * a23) + b1 * k12 + a13 * (b3 * a21 - b2 * a31)) * inv,
        (a11 * (b3 * a22 - b2 * a32) + a12 * (b2 * a31 - b3 * a21) + b1 * k13) * inv,
    ]


__all__ = ["ArmModel", "ArmState"]
