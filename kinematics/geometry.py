"""Linkage geometry: forward and inverse kinematics, Jacobian, ram length ↔ joint angle.

Scalar hot paths use plain floats and ``math`` (docs/architecture.md, the layers); the vectorised twins for
offline logs are in ``batch.py``. The ``*_linkage`` functions take the derived `Linkage`
constants and return NaN where the linkage cannot be assembled, never raising; the public
functions taking a `Machine` validate and raise `KinematicsError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from math import isfinite
from typing import TYPE_CHECKING, NamedTuple, Sequence

from .linkage import Linkage, wrap_near

if TYPE_CHECKING:  # for annotations only: machine.py imports this module
    from .machine import AngleSensors, Machine

TWO_PI = 2.0 * math.pi
# Joint-range checks accept this much beyond the stroke-limited range (round-off of a round trip).
RANGE_TOL_RAD = 1e-9


class KinematicsError(ValueError):
    """A pose or ram length outside what the machine can reach; the message says which limit."""


class Pose(NamedTuple):
    """Tool-point pose: position (m) and bucket orientation φ = q1 + q2 + q3 (rad)."""

    x: float
    y: float
    phi: float


# ---------------------------------------------------------------------------------------------
# Forward kinematics and Jacobian (Hemami eq. 5–8)


def fk_jac(lk: Linkage, q1: float, q2: float, q3: float) -> tuple[float, ...]:
    """Tool-point pose and Jacobian on plain floats: the tick-path kernel.

    Returns ``(x, y, phi, j00, j01, j02, j10, j11, j12)``; the third Jacobian row is (1, 1, 1).
    """
    t12 = q1 + q2
    t123 = t12 + q3
    c1, s1 = math.cos(q1), math.sin(q1)
    c12, s12 = math.cos(t12), math.sin(t12)
    c123, s123 = math.cos(t123), math.sin(t123)
    a1, a2, a3 = lk.a1, lk.a2, lk.a3
    # Hemami eq. (8): columns are ∂(x, y)/∂q_i = perp(tool point − joint i)
    x3, y3 = a3 * c123, a3 * s123
    x2, y2 = a2 * c12 + x3, a2 * s12 + y3
    x1, y1 = a1 * c1 + x2, a1 * s1 + y2
    # Hemami eq. (5)–(7), with the boom joint at (x0, y0)
    return (lk.x0 + x1, lk.y0 + y1, t123, -y1, -y2, -y3, x1, x2, x3)


def forward(m: Machine, q: Sequence[float]) -> Pose:
    """Tool-point pose (x, y, φ) for joint angles q (Hemami eq. 5–7).

    Parameters
    ----------
    m : Machine
        The machine; only ``m.linkage`` is read (boom-joint position x0, y0 and D-H link
        lengths a1–a3, m).
    q : sequence of 3 float
        Joint angles, rad (boom, stick, bucket; D-H convention of docs/architecture.md).

    Returns
    -------
    Pose
        Tool-point position x, y, m, and bucket orientation φ = q1 + q2 + q3, rad.
    """
    r = fk_jac(m.linkage, q[0], q[1], q[2])
    return Pose(r[0], r[1], r[2])


def jacobian(m: Machine, q: Sequence[float]):
    """3×3 Jacobian, rows (ẋ, ẏ, φ̇), columns (q̇1, q̇2, q̇3) (Hemami eq. 8). numpy array."""
    import numpy as np

    r = fk_jac(m.linkage, q[0], q[1], q[2])
    return np.array([[r[3], r[4], r[5]], [r[6], r[7], r[8]], [1.0, 1.0, 1.0]])


# ---------------------------------------------------------------------------------------------
# Inverse kinematics (Hemami appendices A and B)


def solve_trig(m_: float, n_: float, h_: float, branch: float) -> float:
    """Solve m·sin x + n·cos x = h (Hemami appendix A); NaN when |h| > √(m² + n²).

    x = atan2(h, ±√(m² + n² − h²)) − atan2(n, m); ``branch`` picks the sign.
    """
    disc = m_ * m_ + n_ * n_ - h_ * h_
    if disc < 0.0:
        return math.nan
    return math.atan2(h_, branch * math.sqrt(disc)) - math.atan2(n_, m_)


def ik_linkage(lk: Linkage, x: float, y: float, phi: float, q_ref: Sequence[float]) -> tuple[float, float, float]:
    """Closed-form IK on the reference pose's elbow branch; NaNs where out of reach."""
    a1, a2, a3 = lk.a1, lk.a2, lk.a3
    # bucket joint from the tool point and orientation (Hemami eq. 7)
    hx = x - lk.x0 - a3 * math.cos(phi)
    hy = y - lk.y0 - a3 * math.sin(phi)
    # Hemami appendix B: y sin q1 + x cos q1 = (x² + y² + a1² − a2²) / (2 a1), solved as in
    # appendix A. The branch: cos(q1 + atan2(x, y)) carries the sign of sin q2 (elbow side).
    h_ = (hx * hx + hy * hy + a1 * a1 - a2 * a2) / (2.0 * a1)
    branch = 1.0 if q_ref[1] >= 0.0 else -1.0
    q1 = solve_trig(hy, hx, h_, branch)
    if math.isnan(q1):
        return (math.nan, math.nan, math.nan)
    q1 = wrap_near(q1, q_ref[0])
    # Hemami eq. (9)–(10): the stick line from the stick joint to the bucket joint
    q12 = math.atan2(hy - a1 * math.sin(q1), hx - a1 * math.cos(q1))
    q2 = wrap_near(q12 - q1, q_ref[1])
    q3 = wrap_near(phi - q1 - q2, q_ref[2])
    return (q1, q2, q3)


def inverse(m: Machine, x: float, y: float, phi: float) -> tuple[float, float, float]:
    """Joint angles for a tool-point pose, on the branch the machine is assembled in.

    Raises
    ------
    KinematicsError
        If the bucket joint is out of reach of boom + stick, or a joint angle falls outside
        the stroke-limited range (the message names the joint, the angle and the cylinder).
    """
    lk = m.linkage
    q = ik_linkage(lk, x, y, phi, m.q_ref)
    if math.isnan(q[0]):
        hx = x - lk.x0 - lk.a3 * math.cos(phi)
        hy = y - lk.y0 - lk.a3 * math.sin(phi)
        r = math.hypot(hx, hy)
        raise KinematicsError(
            f"pose ({x:.3f}, {y:.3f}, {phi:.3f} rad) is out of reach: the bucket joint would be "
            f"{r:.3f} m from the boom joint, boom + stick reach [{abs(lk.a1 - lk.a2):.3f}, {lk.a1 + lk.a2:.3f}] m"
        )
    check_joint_range(m, q)
    return q


def check_joint_range(m: Machine, q: Sequence[float]) -> None:
    """Raise `KinematicsError` naming the first joint outside its stroke-limited range."""
    for i, c in enumerate(m.cylinders):
        if not (m.q_min[i] - RANGE_TOL_RAD <= q[i] <= m.q_max[i] + RANGE_TOL_RAD):
            length = ram_length_linkage(m.linkage, i, q[i])
            side = "length_min" if length < c.length_min_m else "length_max"
            raise KinematicsError(
                f"{c.name} joint angle {q[i]:.4f} rad is outside the stroke-limited range "
                f"[{m.q_min[i]:.4f}, {m.q_max[i]:.4f}] rad: the {c.name} cylinder would be "
                f"{length:.4f} m, beyond {side} = {getattr(c, side + '_m')} m"
            )


# ---------------------------------------------------------------------------------------------
# Ram length ↔ joint angle (Hemami eq. 11–25; seed 000 eq. 11–15)


def _circle_meet(px: float, py: float, r0: float, qx: float, qy: float, r1: float, side: float) -> tuple[float, float]:
    """Intersection of circle(P, r0) and circle(Q, r1) on the ``side`` (+1: left of P→Q).

    Seed 000 eq. (15) solved in closed form; NaNs when the circles do not meet.
    """
    dx, dy = qx - px, qy - py
    d2 = dx * dx + dy * dy
    if not d2 > 0.0:  # concentric (or NaN): no single meeting point, and no division by zero
        return (math.nan, math.nan)
    d = math.sqrt(d2)
    a = (r0 * r0 - r1 * r1 + d2) / (2.0 * d)
    h2 = r0 * r0 - a * a
    if h2 < 0.0:
        return (math.nan, math.nan)
    h = side * math.sqrt(h2)
    ux, uy = dx / d, dy / d
    return (px + a * ux - h * uy, py + a * uy + h * ux)


def fourbar_points(lk: Linkage, q3: float) -> tuple[float, float, float, float]:
    """Linkage pin K and link pin N in the stick frame for bucket angle q3."""
    # N turns with the bucket about H = (a2, 0)
    ang = q3 + lk.n_ang
    nx = lk.a2 + lk.n_r * math.cos(ang)
    ny = lk.n_r * math.sin(ang)
    # K closes the loop rocker (G, |GK|) – link (N, |KN|) (seed 000 eq. 15)
    kx, ky = _circle_meet(lk.gx, lk.gy, lk.rocker_m, nx, ny, lk.link_m, lk.br_k)
    return kx, ky, nx, ny


def ram_length_linkage(lk: Linkage, i: int, q: float) -> float:
    """Pin-to-pin length of cylinder i at joint angle q (NaN if the four-bar cannot close)."""
    if i == 0:
        # Hemami eq. (11) in law-of-cosines form
        return math.sqrt(lk.b_rf**2 + lk.b_rm**2 - 2.0 * lk.b_rf * lk.b_rm * math.cos(q + lk.b_off))
    if i == 1:
        # Hemami eq. (14)
        return math.sqrt(lk.s_rf**2 + lk.s_rm**2 - 2.0 * lk.s_rf * lk.s_rm * math.cos(q + lk.s_off))
    # Hemami eq. (17): bucket cylinder from its base F to the linkage pin K
    kx, ky, _, _ = fourbar_points(lk, q)
    return math.hypot(kx - lk.fx, ky - lk.fy)


def ram_lengths_linkage(lk: Linkage, q: Sequence[float]) -> tuple[float, float, float]:
    return (ram_length_linkage(lk, 0, q[0]), ram_length_linkage(lk, 1, q[1]), ram_length_linkage(lk, 2, q[2]))


def _tri_angle(rf: float, rm: float, off: float, sgn: float, length: float, centre: float) -> float:
    # Hemami eq. (13)/(16): cos(q + off) = (rf² + rm² − L²) / (2 rf rm), branch sign of sin(q + off)
    c = (rf * rf + rm * rm - length * length) / (2.0 * rf * rm)
    if not -1.0 <= c <= 1.0:
        return math.nan
    return wrap_near(sgn * math.acos(c) - off, centre)


def joint_angle_linkage(lk: Linkage, i: int, length: float, centre: float) -> float:
    """Joint angle of cylinder i for pin-to-pin ``length`` (NaN if not assemblable)."""
    if i == 0:
        return _tri_angle(lk.b_rf, lk.b_rm, lk.b_off, lk.b_sgn, length, centre)
    if i == 1:
        return _tri_angle(lk.s_rf, lk.s_rm, lk.s_off, lk.s_sgn, length, centre)
    # Four-bar inverse (Hemami eq. 21–25 via the circle intersections of seed 000 eq. 15):
    # K from the cylinder (F, L) and the rocker (G, |GK|); then N from the link (K, |KN|)
    # and the bucket arm (H, |HN|); q3 is the angle of H→N less its bucket-frame angle.
    kx, ky = _circle_meet(lk.fx, lk.fy, length, lk.gx, lk.gy, lk.rocker_m, lk.br_f)
    nx, ny = _circle_meet(lk.a2, 0.0, lk.n_r, kx, ky, lk.link_m, lk.br_n)
    if math.isnan(nx):
        return math.nan
    return wrap_near(math.atan2(ny, nx - lk.a2) - lk.n_ang, centre)


def fourbar_rates(lk: Linkage, q3: float) -> tuple[float, float, float, float, float, float]:
    """Four-bar velocity ratios per unit q̇3, in the stick frame.

    Returns ``(kx, ky, w_rocker, nx, ny, w_link)``: K, N and the angular velocities of rocker and
    link relative to the stick per unit bucket angular velocity q̇3.
    """
    kx, ky, nx, ny = fourbar_points(lk, q3)
    # v_N = q̇3 · perp(N − H); the link keeps |K − N|: (K − N)·(v_K − v_N) = 0 with
    # v_K = ω_r · perp(K − G)  ⇒  ω_r = [(K − N)·perp(N − H)] / [(K − N)·perp(K − G)]
    lx, ly = kx - nx, ky - ny
    vnx, vny = -ny, nx - lk.a2
    den = lx * -(ky - lk.gy) + ly * (kx - lk.gx)
    w_r = (lx * vnx + ly * vny) / den
    vkx, vky = -w_r * (ky - lk.gy), w_r * (kx - lk.gx)
    # the link: v_K − v_N = ω_l · perp(K − N)
    w_l = (lx * (vky - vny) - ly * (vkx - vnx)) / (lx * lx + ly * ly)
    return kx, ky, w_r, nx, ny, w_l


def moment_arm_linkage(lk: Linkage, i: int, q: float) -> float:
    """dL_i/dq_i, m/rad (Hemami eq. 27–29 in derivative form)."""
    if i == 0:
        length = ram_length_linkage(lk, 0, q)
        return lk.b_rf * lk.b_rm * math.sin(q + lk.b_off) / length
    if i == 1:
        length = ram_length_linkage(lk, 1, q)
        return lk.s_rf * lk.s_rm * math.sin(q + lk.s_off) / length
    kx, ky, w_r, _, _, _ = fourbar_rates(lk, q)
    dx, dy = kx - lk.fx, ky - lk.fy
    # dL3/dq3 = (K − F)/L3 · v_K, v_K = ω_r · perp(K − G)
    return (dx * -(ky - lk.gy) + dy * (kx - lk.gx)) * w_r / math.hypot(dx, dy)


def lengths_and_arms_linkage(lk: Linkage, q1: float, q2: float, q3: float) -> tuple[float, float, float, float, float, float]:
    """``(L1, L2, L3, dL1/dq1, dL2/dq2, dL3/dq3)`` in one pass (the four-bar closed once), as
    `ram_length_linkage` and `moment_arm_linkage`; NaN where the four-bar cannot close."""
    cb, cs = lk.b_rf * lk.b_rm, lk.s_rf * lk.s_rm
    a = q1 + lk.b_off
    l1 = math.sqrt(lk.b_rf * lk.b_rf + lk.b_rm * lk.b_rm - 2.0 * cb * math.cos(a))
    a2 = q2 + lk.s_off
    l2 = math.sqrt(lk.s_rf * lk.s_rf + lk.s_rm * lk.s_rm - 2.0 * cs * math.cos(a2))
    kx, ky, w_r, _, _, _ = fourbar_rates(lk, q3)
    dx, dy = kx - lk.fx, ky - lk.fy
    l3 = math.hypot(dx, dy)
    return (l1, l2, l3, cb * math.sin(a) / l1, cs * math.sin(a2) / l2,
            (dx * -(ky - lk.gy) + dy * (kx - lk.gx)) * w_r / l3)


def ram_lengths(m: Machine, q: Sequence[float]) -> tuple[float, float, float]:
    """Pin-to-pin cylinder lengths (boom, stick, bucket), m, for joint angles q.

    Raises `KinematicsError` if the bucket four-bar cannot be assembled at q3.
    """
    out = ram_lengths_linkage(m.linkage, q)
    if math.isnan(out[2]):
        raise KinematicsError(f"the bucket four-bar cannot be assembled at bucket angle {q[2]:.4f} rad")
    return out


def joint_angles(m: Machine, lengths: Sequence[float]) -> tuple[float, float, float]:
    """Joint angles for pin-to-pin cylinder lengths (inverse of `ram_lengths`).

    Raises
    ------
    KinematicsError
        Naming the cylinder whose length cannot be assembled.
    """
    out = []
    for i, c in enumerate(m.cylinders):
        q = joint_angle_linkage(m.linkage, i, lengths[i], m.q_ref[i])
        if math.isnan(q):
            raise KinematicsError(f"{c.name} cylinder length {lengths[i]!r} m cannot be assembled by the linkage")
        out.append(q)
    return (out[0], out[1], out[2])


def moment_arms(m: Machine, q: Sequence[float]) -> tuple[float, float, float]:
    """dL_i/dq_i for each cylinder (the matrix ∂L/∂q is diagonal), m/rad."""
    lk = m.linkage
    return (moment_arm_linkage(lk, 0, q[0]), moment_arm_linkage(lk, 1, q[1]), moment_arm_linkage(lk, 2, q[2]))


# ---------------------------------------------------------------------------------------------
# Every pin position (seed 000 eq. 7–10)


@dataclass(frozen=True, slots=True)
class PinPositions:
    """Global positions of every pin, m, at one pose (names as in docs/machines.md)."""

    boom_joint: tuple[float, float]
    boom_cyl_base: tuple[float, float]
    boom_cyl_rod: tuple[float, float]
    stick_cyl_base: tuple[float, float]
    stick_joint: tuple[float, float]
    stick_cyl_rod: tuple[float, float]
    bucket_cyl_base: tuple[float, float]
    rocker_pivot: tuple[float, float]
    bucket_joint: tuple[float, float]
    linkage_pin: tuple[float, float]
    link_pin: tuple[float, float]
    tool_point: tuple[float, float]


def _frame(ox: float, oy: float, th: float):
    c, s = math.cos(th), math.sin(th)

    def to_global(px: float, py: float) -> tuple[float, float]:
        return (ox + c * px - s * py, oy + s * px + c * py)

    return to_global


def pin_positions(m: Machine, q: Sequence[float]) -> PinPositions:
    """Every pin of the front linkage at joint angles q (seed 000 eq. 7–10, 15)."""
    lk = m.linkage
    q1, q2, q3 = q
    boom = _frame(lk.x0, lk.y0, q1)
    D = boom(lk.a1, 0.0)
    stick = _frame(D[0], D[1], q1 + q2)
    H = stick(lk.a2, 0.0)
    bucket = _frame(H[0], H[1], q1 + q2 + q3)
    kx, ky, nx, ny = fourbar_points(lk, q3)
    if math.isnan(kx):
        raise KinematicsError(f"the bucket four-bar cannot be assembled at bucket angle {q3:.4f} rad")
    return PinPositions(
        boom_joint=(lk.x0, lk.y0),
        boom_cyl_base=(lk.ax, lk.ay),
        boom_cyl_rod=boom(lk.bx, lk.by),
        stick_cyl_base=boom(lk.cx, lk.cy),
        stick_joint=D,
        stick_cyl_rod=stick(lk.ex, lk.ey),
        bucket_cyl_base=stick(lk.fx, lk.fy),
        rocker_pivot=stick(lk.gx, lk.gy),
        bucket_joint=H,
        linkage_pin=stick(kx, ky),
        link_pin=stick(nx, ny),
        tool_point=bucket(lk.a3, 0.0),
    )


# ---------------------------------------------------------------------------------------------
# The rocker's motion and the link IMUs' default mounting (sim.imu, controller.inertial)


class RockerTerms(NamedTuple):
    """The rocker's angle in the stick frame and its derivatives with respect to q3.

    Attributes
    ----------
    psi_rad : float
        Direction rocker pivot G → linkage pin K in the stick frame, rad.
    rate : float
        dψ/dq3 (`kinematics.PoseTerms.rocker_rate`).
    rate_dq3 : float
        d²ψ/dq3², 1/rad.
    """

    psi_rad: float
    rate: float
    rate_dq3: float


def rocker_terms(lk: Linkage, q3: float) -> RockerTerms:
    """ψ(q3), ψ′ and ψ″ of the bucket four-bar; NaN where it cannot close.

    ψ is the direction rocker pivot G → linkage pin K in the stick frame; ψ′ the rocker's rate
    per unit q̇3 (`kinematics.fused.PoseTerms.rocker_rate`); ψ″ from differentiating the link's
    closure |K − N| = const twice (seed 000 eq. 15; L = K − N, ρ = K − G, r_N = N − H, ω_l the
    link's rate per unit q̇3, ⊥ the +90° rotation)::

        ψ″ = (ψ′² L·ρ − L·r_N − ω_l² |L|²) / (L·ρ⊥)

    The rocker's absolute angular acceleration is then α_stick + ψ′ q̈3 + ψ″ q̇3².
    """
    # N turns with the bucket about H = (a2, 0); K closes rocker (G) – link (N) (seed 000 eq. 15)
    ang = q3 + lk.n_ang
    rnx = lk.n_r * math.cos(ang)
    rny = lk.n_r * math.sin(ang)
    nx, ny = lk.a2 + rnx, rny
    ddx, ddy = nx - lk.gx, ny - lk.gy
    d2 = ddx * ddx + ddy * ddy
    d = math.sqrt(d2)
    r0 = lk.rocker_m
    a = (r0 * r0 - lk.link_m * lk.link_m + d2) / (2.0 * d)
    h2 = r0 * r0 - a * a
    if not h2 >= 0.0:
        return RockerTerms(math.nan, math.nan, math.nan)
    h = lk.br_k * math.sqrt(h2)
    ux, uy = ddx / d, ddy / d
    rgx, rgy = a * ux - h * uy, a * uy + h * ux  # ρ = K − G
    lx, ly = lk.gx + rgx - nx, lk.gy + rgy - ny  # L = K − N
    den = ly * rgx - lx * rgy  # L·ρ⊥
    w_r = (ly * rnx - lx * rny) / den  # L·r_N⊥ / L·ρ⊥
    ll2 = lx * lx + ly * ly
    # the link: K̇ − Ṅ = ω_l L⊥ per unit q̇3
    w_l = (lx * (w_r * rgx - rnx) - ly * (rny - w_r * rgy)) / ll2
    # |L| const, differentiated twice
    w_r2 = (w_r * w_r * (lx * rgx + ly * rgy) - (lx * rnx + ly * rny) - w_l * w_l * ll2) / den
    return RockerTerms(math.atan2(rgy, rgx), w_r, w_r2)


def default_x_m(linkage: Linkage, body: str) -> float:
    """The default link-IMU mounting position along ``body``'s x (mid-link), m: a1/2 on the
    boom, a2/2 on the stick, half the rocker length (pivot → linkage pin) on the rocker."""
    if body == "boom":
        return 0.5 * linkage.a1
    if body == "stick":
        return 0.5 * linkage.a2
    if body == "rocker":
        return 0.5 * linkage.rocker_m
    raise ValueError(f"body: must be one of boom, stick, rocker, got {body!r}")


# ---------------------------------------------------------------------------------------------
# Link angles ↔ joint angles ↔ ram lengths (joints sensed by inclinometers or IMUs' pitch)
#
# A link's pitch relative to gravity is the direction of a line of the link in the plane, from
# the horizontal. Along the D-H chain the pitches are sums of joint angles (docs/architecture.md,
# the conventions), with the house's own pitch θ0 first:
#     θ_boom = θ0 + q1,   θ_stick = θ_boom + q2,   θ_bucket = θ_stick + q3,
# so each joint angle is a difference of two pitches. A sensor on the rocker or the link reads
# θ_stick + β, β the direction of its line in the stick frame, which the four-bar ties to q3
# (seed 000 eq. 15); its inverse closes the four-bar from that line instead of from the
# cylinder. The machine file's `AngleSensors` give each sensor's mounting offset: a reading
# is the pitch + the offset.


class LinkAngles(NamedTuple):
    """What a machine's angle sensors read (`AngleSensors`), rad: the pitch of each sensed line
    plus the sensor's mounting offset. ``house_rad`` is NaN on a machine without a house
    sensor."""

    house_rad: float
    boom_rad: float
    stick_rad: float
    bucket_rad: float


def body_direction_linkage(lk: Linkage, body: str, q3: float) -> float:
    """Direction in the stick frame, rad, of the line the bucket joint's sensor sits on, at
    bucket angle q3: q3 itself on the bucket (bucket joint → tool point), ψ on the rocker (rocker
    pivot → linkage pin), λ on the link (linkage pin → link pin); NaN where the four-bar does not
    close. Not wrapped."""
    if body == "bucket":
        return q3
    kx, ky, nx, ny = fourbar_points(lk, q3)
    if body == "rocker":
        return math.atan2(ky - lk.gy, kx - lk.gx)
    return math.atan2(ny - ky, nx - kx)


def link_side_linkage(lk: Linkage, q3: float) -> float:
    """The assembly branch of the four-bar closed from the link's direction (`AngleSensors`'s
    ``link_side``): the side of the line G → (H − |KN|·u) that K lies on at q3, u the link's
    direction (+1 left)."""
    kx, ky, nx, ny = fourbar_points(lk, q3)
    ln = math.hypot(nx - kx, ny - ky)
    px, py = lk.a2 - (nx - kx) / ln * lk.link_m, -(ny - ky) / ln * lk.link_m
    return 1.0 if (px - lk.gx) * (ky - lk.gy) - (py - lk.gy) * (kx - lk.gx) >= 0.0 else -1.0


def _fourbar_from_direction(lk: Linkage, body: str, link_side: float, beta: float) -> tuple[float, float, float, float]:
    """The linkage pin K and the link pin N (stick frame) with the sensed line at direction
    ``beta`` (finite); NaNs where the four-bar does not close."""
    if body == "bucket":
        return fourbar_points(lk, beta)
    c, s = math.cos(beta), math.sin(beta)
    if body == "rocker":
        # K on the rocker; N where the link (K, |KN|) meets the bucket's arm (H, |HN|)
        kx, ky = lk.gx + lk.rocker_m * c, lk.gy + lk.rocker_m * s
        nx, ny = _circle_meet(lk.a2, 0.0, lk.n_r, kx, ky, lk.link_m, lk.br_n)
        return kx, ky, nx, ny
    # the link: N = K + |KN|·u and |N − H| = |HN|, so K is where the rocker's circle meets the
    # circle of radius |HN| about H − |KN|·u
    kx, ky = _circle_meet(lk.gx, lk.gy, lk.rocker_m, lk.a2 - lk.link_m * c, -lk.link_m * s, lk.n_r, link_side)
    return kx, ky, kx + lk.link_m * c, ky + lk.link_m * s


def _on_branch(lk: Linkage, kx: float, ky: float, nx: float, ny: float) -> bool:
    """K and N on the machine's assembly branches (`Linkage`'s ``br_k``, ``br_f``, ``br_n``): the
    four-bar the forward map closes from q3, and the one the inverse closes from the cylinder's
    length, are then this one, so the length maps back to the same bucket angle. False for NaN."""
    hx = lk.a2
    return ((nx - lk.gx) * (ky - lk.gy) - (ny - lk.gy) * (kx - lk.gx)) * lk.br_k > 0.0 and (
        ((lk.gx - lk.fx) * (ky - lk.fy) - (lk.gy - lk.fy) * (kx - lk.fx)) * lk.br_f > 0.0) and (
        ((kx - hx) * ny - ky * (nx - hx)) * lk.br_n > 0.0)


def _tri_length(rf: float, rm: float, off: float, sgn: float, q: float) -> float:
    # Hemami eq. (11)/(14), on the machine's branch: sgn·sin(q + off) > 0 is what makes
    # `_tri_angle` of the length give q back; beyond a dead point it would give the mirror pose
    if not isfinite(q):  # NaN, or ±inf (whose cos raises)
        return math.nan
    a = q + off
    if not sgn * math.sin(a) > 0.0:
        return math.nan
    return math.sqrt(rf * rf + rm * rm - 2.0 * rf * rm * math.cos(a))


def ram_lengths_from_angles_linkage(lk: Linkage, s: AngleSensors, house: float, boom: float, stick: float,
                                    bucket: float) -> tuple[float, float, float]:
    """Ram lengths, m, for the readings of the angle sensors ``s`` (rad; the tick's kernel):
    NaN for a joint whose angles are not finite, or that the linkage cannot reach on its
    assembly branch (beyond a dead point, or a four-bar that does not close), never raising.
    ``house`` is not read on a machine without a house sensor (the house is then level).

    A length off the cylinder's stroke is returned as it is: the sensor checks refuse it by the
    stroke's range, as a stroke sensor's (`controller.sensing`).
    """
    th0 = 0.0 if s.house_offset_rad is None else house - s.house_offset_rad
    th1 = boom - s.boom_offset_rad
    th2 = stick - s.stick_offset_rad
    # q1 = θ_boom − θ0, q2 = θ_stick − θ_boom (the chain of pitches above)
    l1 = _tri_length(lk.b_rf, lk.b_rm, lk.b_off, lk.b_sgn, th1 - th0)
    l2 = _tri_length(lk.s_rf, lk.s_rm, lk.s_off, lk.s_sgn, th2 - th1)
    beta = bucket - s.bucket_offset_rad - th2  # the sensed line in the stick frame
    if not isfinite(beta):
        return l1, l2, math.nan
    kx, ky, nx, ny = _fourbar_from_direction(lk, s.bucket_body, s.link_side, beta)
    # Hemami eq. (17): the bucket cylinder from its base F to the linkage pin K
    l3 = math.hypot(kx - lk.fx, ky - lk.fy) if _on_branch(lk, kx, ky, nx, ny) else math.nan
    return l1, l2, l3


def bucket_angle_from_direction_linkage(lk: Linkage, s: AngleSensors, beta: float, centre: float) -> float:
    """The bucket angle q3, rad, at which the sensed line of ``s.bucket_body`` has direction
    ``beta`` in the stick frame (`body_direction_linkage`'s inverse), near ``centre``; NaN where
    the four-bar does not close on the machine's branch."""
    if not isfinite(beta):
        return math.nan
    kx, ky, nx, ny = _fourbar_from_direction(lk, s.bucket_body, s.link_side, beta)
    if not _on_branch(lk, kx, ky, nx, ny):
        return math.nan
    return wrap_near(math.atan2(ny, nx - lk.a2) - lk.n_ang, centre)


def _sensors(m: Machine) -> AngleSensors:
    if m.angle_sensors is None:
        raise KinematicsError(f"machine {m.name!r} senses its joints by strokes: its file has no [angle_sensors]")
    return m.angle_sensors


def link_angles(m: Machine, q: Sequence[float], house_rad: float = 0.0) -> LinkAngles:
    """What the machine's angle sensors read at joint angles q with the house pitched
    ``house_rad`` (rad; the house level: 0): each sensed line's pitch plus its offset.

    Raises
    ------
    KinematicsError
        If the machine has no angle sensors, or the bucket four-bar cannot be assembled at q3.
    """
    s = _sensors(m)
    if not (isfinite(q[0]) and isfinite(q[1]) and isfinite(q[2]) and isfinite(house_rad)):
        raise KinematicsError(f"joint angles {tuple(q)!r} and house pitch {house_rad!r} rad: must be finite")
    beta = body_direction_linkage(m.linkage, s.bucket_body, q[2])
    if math.isnan(beta):
        raise KinematicsError(f"the bucket four-bar cannot be assembled at bucket angle {q[2]:.4f} rad")
    th1 = house_rad + q[0]
    th2 = th1 + q[1]
    house = math.nan if s.house_offset_rad is None else house_rad + s.house_offset_rad
    return LinkAngles(house, th1 + s.boom_offset_rad, th2 + s.stick_offset_rad, th2 + beta + s.bucket_offset_rad)


def joint_angles_from_link_angles(m: Machine, angles: LinkAngles) -> tuple[float, float, float]:
    """Joint angles, rad, from what the angle sensors read (`link_angles`' inverse), each on the
    branch of the reference pose.

    Raises
    ------
    KinematicsError
        If the machine has no angle sensors, or naming the joint whose angles the linkage
        cannot reach on its assembly branch.
    """
    s = _sensors(m)
    lk, q_ref = m.linkage, m.q_ref
    lengths = ram_lengths_from_angles_linkage(lk, s, angles.house_rad, angles.boom_rad, angles.stick_rad, angles.bucket_rad)
    for c, length in zip(m.cylinders, lengths):
        if not isfinite(length):
            raise KinematicsError(f"{c.name} joint: the link angles {tuple(angles)!r} rad put it where the linkage "
                                  "cannot reach (not finite, beyond a dead point, or the four-bar open)")
    th0 = 0.0 if s.house_offset_rad is None else angles.house_rad - s.house_offset_rad
    th1 = angles.boom_rad - s.boom_offset_rad
    th2 = angles.stick_rad - s.stick_offset_rad
    return (wrap_near(th1 - th0, q_ref[0]), wrap_near(th2 - th1, q_ref[1]),
            bucket_angle_from_direction_linkage(lk, s, angles.bucket_rad - s.bucket_offset_rad - th2, q_ref[2]))
