"""Rigid-body dynamics of the front linkage: boom, stick and bucket as a planar 3-link chain.

Equation of motion (Lagrange), joint angles q of the D-H chain (``docs/architecture.md``):

    M(q) q̈ + C(q, q̇) q̇ + g(q) = diag(∂L/∂q) f + Jᵀ F_ext

* g(q) = ∂V/∂q is the gravity of the whole front linkage — boom, stick, bucket, rocker, link
  and the cylinders (CoG at mid-length) — plus the payload at the bucket CoG, exactly as
  `kinematics.gravity_torques` computes it, so the plant and any estimator agree on statics.
  The hot path evaluates it in the fused float routine `kinematics.fused.pose_terms`
  (`ArmModel.pose_terms`), which repeats the kinematics formulas term by term; the tests hold it
  to `kinematics.gravity_torques`, `ram_lengths`, `moment_arms` and `fk_jac` at round-off level.
* M(q) and C(q, q̇) q̇ are `kinematics.dynamics` (slender-body inertia of boom, stick and bucket
  + payload, in closed form); the step takes them from its kernel
  `kinematics.dynamics.inertia_kernel` (`inertia_terms` with `inertia_dx` fused in, the same
  operations, held to them bit for bit), fed with the cos/sin of the pose record, so the
  plant, `ArmModel.mass_matrix` / `bias_torques` and the force estimator share one set of
  inertia formulas.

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
from typing import NamedTuple, Sequence

from kinematics import Machine, gravity_torques, potential_energy
from kinematics.dynamics import Inertia, bias_torques, inertia_kernel, mass_matrix
from kinematics.fused import pose_terms
from kinematics.linalg import solve2

Triple = tuple[float, float, float]
Matrix3 = tuple[Triple, Triple, Triple]


@dataclass(frozen=True, slots=True)
class ArmState:
    """Joint angles q (rad) and rates q̇ (rad/s), ordered boom, stick, bucket."""

    q: Triple
    qd: Triple


class RamLaw(NamedTuple):
    """The force each ram delivers over one step, linear in its rate: f_i = f0_i − c_i L̇_i
    (boom, stick, bucket; the hydraulic law of `sim.hydraulics`, less any seal friction).

    Attributes
    ----------
    f01_n, f02_n, f03_n : float
        f0_i, N (+ extends).
    c1_n_s_per_m, c2_n_s_per_m, c3_n_s_per_m : float
        c_i, N·s/m (≥ 0: the step takes it implicitly).
    """

    f01_n: float
    f02_n: float
    f03_n: float
    c1_n_s_per_m: float
    c2_n_s_per_m: float
    c3_n_s_per_m: float


class ToolLoad(NamedTuple):
    """What the tool point gives the bucket over one step: the wrench (fx, fy, mz) − K v_tip⁺,
    K = [[kxx, kxy], [kyx, kyy]] a damping taken implicitly (the soil's stiff
    velocity-regularised part, `sim.plant`).

    Attributes
    ----------
    fx_n, fy_n : float
        Force on the bucket at the tool point, N (global frame).
    mz_nm : float
        Moment about the tool point, N·m.
    kxx, kxy, kyx, kyy : float
        The tool-point damping matrix K, N·s/m.
    """

    fx_n: float
    fy_n: float
    mz_nm: float
    kxx: float
    kxy: float
    kyx: float
    kyy: float


#: No load at the tool point.
NO_LOAD = ToolLoad(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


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
        #: ``pose_terms(q1, q2, q3) -> kinematics.fused.PoseTerms``: everything the step needs at
        #: one pose (tool pose, Jacobian, ram lengths, moment arms, gravity, cos/sin).
        self.pose_terms = pose_terms(machine)
        #: ``advance(terms, q, qd, ram, load, payload_kg, dt) -> (q1, q2, q3, qd1, qd2, qd3)``:
        #: one semi-implicit Euler step from the joint state ``q`` (rad), ``qd`` (rad/s), with
        #: ``terms = pose_terms(*q)``. Ram i delivers f0_i − c_i L̇_i⁺ (L̇⁺ = r_i q̇_i⁺; ``ram``
        #: a `RamLaw`); the tool point receives (fx, fy, mz) − K v_tip⁺ (``load`` a `ToolLoad`);
        #: gravity includes ``payload_kg``; the end stops are applied (if enabled). A plain tuple
        #: of a record's fields in order serves as well (the plant's step passes those).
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
        terms = self.pose_terms(q[0], q[1], q[2])
        ram = RamLaw(ram_forces[0], ram_forces[1], ram_forces[2], 0.0, 0.0, 0.0)
        load = ToolLoad(wrench_ext[0], wrench_ext[1], wrench_ext[2], 0.0, 0.0, 0.0, 0.0)
        r = self.advance(terms, q, qd, ram, load, payload_kg, dt)
        return ArmState((r[0], r[1], r[2]), (r[3], r[4], r[5]))


def _make_advance(model: ArmModel):
    inertia_terms = inertia_kernel(model.inertia)
    stops = model.stops
    lo, hi = model.q_min, model.q_max
    lo1, lo2, lo3 = lo
    hi1, hi2, hi3 = hi

    def advance(terms, q, qd, ram, load, payload_kg, dt):
        q1, q2, q3 = q
        qd1, qd2, qd3 = qd
        f01, f02, f03, c1_, c2_, c3_ = ram
        fx, fy, mz, kxx, kxy, kyx, kyy = load
        j00, j01, j02, j10, j11, j12 = terms.j00, terms.j01, terms.j02, terms.j10, terms.j11, terms.j12
        r1, r2, r3 = terms.arm1_m, terms.arm2_m, terms.arm3_m
        c1, s1, c12, s12, c123, s123 = terms.c1, terms.s1, terms.c12, terms.s12, terms.c123, terms.s123
        # M and C q̇ (`kinematics.dynamics`), from cos/sin of the relative angles q2, q3, q2 + q3
        m11, m12, m13, m22, m23, m33, h1, h2, h3 = inertia_terms(
            c1 * c12 + s1 * s12, c1 * s12 - s1 * c12, c12 * c123 + s12 * s123, c12 * s123 - s12 * c123,
            c1 * c123 + s1 * s123, c1 * s123 - s1 * c123, qd1, qd2, qd3, payload_kg)
        # rhs = M q̇ + Δt (r∘f0 − g + Jᵀ F0 − C q̇)
        b1 = m11 * qd1 + m12 * qd2 + m13 * qd3 + dt * (
            r1 * f01 - terms.grav1_nm - payload_kg * terms.payload1_nm_per_kg + j00 * fx + j10 * fy + mz - h1)
        b2 = m12 * qd1 + m22 * qd2 + m23 * qd3 + dt * (
            r2 * f02 - terms.grav2_nm - payload_kg * terms.payload2_nm_per_kg + j01 * fx + j11 * fy + mz - h2)
        b3 = m13 * qd1 + m23 * qd2 + m33 * qd3 + dt * (
            r3 * f03 - terms.grav3_nm - payload_kg * terms.payload3_nm_per_kg + j02 * fx + j12 * fy + mz - h3)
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
        # Cramer's rule, the expansion of `kinematics.linalg.solve3` written out: the call would
        # be a measurable part of this step (A is never singular: M is positive definite)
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
            # the rare path, for one or more joints at their stops
            return _stopped(((a11, a12, a13), (a21, a22, a23), (a31, a32, a33)), (b1, b2, b3),
                            (q1, q2, q3), (nqd1, nqd2, nqd3), lo, hi, dt)
        return nq1, nq2, nq3, nqd1, nqd2, nqd3

    return advance


def _stopped(A, b, q, qd, lo, hi, dt):
    """Velocity solve with joints held at their stops (the rare path of `advance`).

    A joint whose step would pass a stop gets the velocity that lands it on the stop; the
    free joints are solved from their own rows with that velocity prescribed (the stop's
    reaction acts only on the stopped joint); repeated until no free joint passes a stop.
    The stopped joints end at the stop with zero velocity (an inelastic stop).

    Parameters
    ----------
    A : 3×3 nested tuple of float
        The step's matrix M + Δt (diag(c r²) + J_xyᵀ K J_xy), kg·m².
    b : tuple of 3 float
        Its right-hand side M q̇ + Δt τ, N·m·s.
    q : tuple of 3 float
        Joint angles at the start of the step, rad.
    qd : tuple of 3 float
        The unconstrained solution q̇⁺ = A⁻¹ b, rad/s.
    lo, hi : tuple of 3 float
        The joint range, rad.
    dt : float
        Time step, s.

    Returns
    -------
    tuple of 6 float
        q⁺ (rad) and q̇⁺ (rad/s).
    """
    held = [False, False, False]
    qn = [0.0, 0.0, 0.0]
    v = list(qd)
    while True:  # each pass holds at least one more joint, or ends
        changed = False
        for i in (0, 1, 2):
            if not held[i]:
                qi = q[i] + dt * v[i]
                if qi > hi[i] or qi < lo[i]:
                    held[i] = True
                    qn[i] = hi[i] if qi > hi[i] else lo[i]
                    v[i] = (qn[i] - q[i]) / dt
                    changed = True
        if not changed:
            break
        free = [i for i in (0, 1, 2) if not held[i]]
        # the free rows with the held velocities prescribed: A_ff v_f = b_f − A_fh v_h
        if len(free) == 2:
            i, j = free
            k = 3 - i - j
            v[i], v[j] = solve2(A[i][i], A[i][j], A[j][i], A[j][j], b[i] - A[i][k] * v[k], b[j] - A[j][k] * v[k])
        elif len(free) == 1:
            i = free[0]
            j, k = (i + 1) % 3, (i + 2) % 3
            v[i] = (b[i] - (A[i][j] * v[j] + A[i][k] * v[k])) / A[i][i]
        else:
            break
    for i in (0, 1, 2):
        if held[i]:
            v[i] = 0.0
        else:
            qn[i] = q[i] + dt * v[i]
    return qn[0], qn[1], qn[2], v[0], v[1], v[2]


__all__ = ["NO_LOAD", "ArmModel", "ArmState", "RamLaw", "ToolLoad"]
