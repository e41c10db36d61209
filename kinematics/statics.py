"""Statics: pressures → ram forces → joint torques → the wrench on the bucket, and back.

Conventions (docs/architecture.md): ram force f > 0 pushes the cylinder out; the wrench
F = (Fx, Fy, Mz) is what the soil applies to the bucket at the tool point. Power balance gives

    τ = (∂L/∂q)ᵀ f = g(q) − Jᵀ F                                   (Hemami eq. 26–29)

with g = ∂V/∂q the gradient of the potential energy of the front linkage (and payload). ∂L/∂q
is diagonal (each cylinder drives one joint), so τ_i = f_i · dL_i/dq_i.

The scalar functions run in the control tick; `batch.py` holds their vectorised twins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from .geometry import fk_jac, fourbar_points, fourbar_rates, joint_angle_linkage
from .linalg import solve2
from .machine import Machine

G_ACC = 9.80665  # m/s², standard gravity

Wrench = tuple[float, float, float]


def ram_forces(m: Machine, p_cap: Sequence[float], p_rod: Sequence[float] | None = None) -> tuple[float, float, float]:
    """Ram forces (boom, stick, bucket), N, from chamber pressures, Pa (gauge).

    f = n·(p_cap·A_cap − p_rod·A_rod) (docs/architecture.md). ``p_rod=None`` means the rod sides are
    not measured and taken at tank pressure (0 gauge). A NaN pressure gives a NaN force: that
    cylinder's force is unknown, and the estimators leave it out.
    """
    c = m.cylinders
    if p_rod is None:
        return (p_cap[0] * c[0].cap_area_m2, p_cap[1] * c[1].cap_area_m2, p_cap[2] * c[2].cap_area_m2)
    return (
        p_cap[0] * c[0].cap_area_m2 - p_rod[0] * c[0].rod_area_m2,
        p_cap[1] * c[1].cap_area_m2 - p_rod[1] * c[1].rod_area_m2,
        p_cap[2] * c[2].cap_area_m2 - p_rod[2] * c[2].rod_area_m2,
    )


# ---------------------------------------------------------------------------------------------
# Gravity: potential energy and its gradient


@dataclass(frozen=True, slots=True)
class _Points:
    """Global positions of the centres of gravity at one pose (internal; the potential
    energy and the free-body equilibrium use them, the tick path does not)."""

    boom: tuple[float, float]
    stick: tuple[float, float]
    bucket: tuple[float, float]
    rocker: tuple[float, float]
    link: tuple[float, float]
    boom_cyl: tuple[float, float]
    stick_cyl: tuple[float, float]
    bucket_cyl: tuple[float, float]


def _points(m: Machine, q1: float, q2: float, q3: float) -> _Points:
    lk, ms = m.linkage, m.mass
    th2 = q1 + q2
    th3 = th2 + q3
    c1, s1 = math.cos(q1), math.sin(q1)
    c2, s2 = math.cos(th2), math.sin(th2)
    c3, s3 = math.cos(th3), math.sin(th3)
    x0, y0 = lk.x0, lk.y0
    dx, dy = x0 + lk.a1 * c1, y0 + lk.a1 * s1
    hx, hy = dx + lk.a2 * c2, dy + lk.a2 * s2

    def on_boom(px: float, py: float) -> tuple[float, float]:
        return (x0 + c1 * px - s1 * py, y0 + s1 * px + c1 * py)

    def on_stick(px: float, py: float) -> tuple[float, float]:
        return (dx + c2 * px - s2 * py, dy + s2 * px + c2 * py)

    kx, ky, nx, ny = fourbar_points(lk, q3)
    # rocker frame: origin G, x along G→K; link frame: origin K, x along K→N (stick frame)
    rdx, rdy = kx - lk.gx, ky - lk.gy
    rl = math.hypot(rdx, rdy)
    rc, rs = rdx / rl, rdy / rl
    ldx, ldy = nx - kx, ny - ky
    ll = math.hypot(ldx, ldy)
    lc, ls = ldx / ll, ldy / ll
    rocker = on_stick(lk.gx + rc * ms.rocker_x - rs * ms.rocker_y, lk.gy + rs * ms.rocker_x + rc * ms.rocker_y)
    link = on_stick(kx + lc * ms.link_x - ls * ms.link_y, ky + ls * ms.link_x + lc * ms.link_y)
    b = on_boom(lk.bx, lk.by)
    c = on_boom(lk.cx, lk.cy)
    e = on_stick(lk.ex, lk.ey)
    f = on_stick(lk.fx, lk.fy)
    k = on_stick(kx, ky)
    return _Points(
        boom=on_boom(ms.boom_x, ms.boom_y),
        stick=on_stick(ms.stick_x, ms.stick_y),
        bucket=(hx + c3 * ms.bucket_x - s3 * ms.bucket_y, hy + s3 * ms.bucket_x + c3 * ms.bucket_y),
        rocker=rocker,
        link=link,
        boom_cyl=((lk.ax + b[0]) / 2.0, (lk.ay + b[1]) / 2.0),
        stick_cyl=((c[0] + e[0]) / 2.0, (c[1] + e[1]) / 2.0),
        bucket_cyl=((f[0] + k[0]) / 2.0, (f[1] + k[1]) / 2.0),
    )


def potential_energy(m: Machine, q: Sequence[float], payload_kg: float = 0.0) -> float:
    """Gravitational potential energy of the front linkage and payload, J (zero at y = 0)."""
    ms = m.mass
    p = _points(m, q[0], q[1], q[2])
    return G_ACC * (
        ms.boom_kg * p.boom[1]
        + ms.stick_kg * p.stick[1]
        + (ms.bucket_kg + payload_kg) * p.bucket[1]
        + ms.rocker_kg * p.rocker[1]
        + ms.link_kg * p.link[1]
        + ms.boom_cyl_kg * p.boom_cyl[1]
        + ms.stick_cyl_kg * p.stick_cyl[1]
        + ms.bucket_cyl_kg * p.bucket_cyl[1]
    )


def _terms(m: Machine, q1: float, q2: float, q3: float, gravity: bool, payload_kg: float):
    """Everything the statics need at one pose, on plain floats (the tick path):
    ``(t, arm1, arm2, arm3, g1, g2, g3)`` with t the `fk_jac` output, arm_i = dL_i/dq_i and
    g = ∂V/∂q (zeros when ``gravity`` is off)."""
    lk, ms = m.linkage, m.mass
    t = fk_jac(lk, q1, q2, q3)
    # boom and stick cylinders: law of cosines (Hemami eq. 11, 14) and its derivative
    cb = lk.b_rf * lk.b_rm
    arm1 = cb * math.sin(q1 + lk.b_off) / math.sqrt(lk.b_rf**2 + lk.b_rm**2 - 2.0 * cb * math.cos(q1 + lk.b_off))
    cs = lk.s_rf * lk.s_rm
    arm2 = cs * math.sin(q2 + lk.s_off) / math.sqrt(lk.s_rf**2 + lk.s_rm**2 - 2.0 * cs * math.cos(q2 + lk.s_off))
    # bucket four-bar (stick frame): dL3/dq3 = (K − F)/L3 · ω_r perp(K − G)
    kx, ky, w_r, nx, ny, w_l = fourbar_rates(lk, q3)
    rgx, rgy = kx - lk.gx, ky - lk.gy
    dkx, dky = kx - lk.fx, ky - lk.fy
    arm3 = (dky * rgx - dkx * rgy) * w_r / math.sqrt(dkx * dkx + dky * dky)
    if not gravity:
        return t, arm1, arm2, arm3, 0.0, 0.0, 0.0
    # g_i = ∂V/∂q_i = g Σ m_k ∂y_k/∂q_i. Turning joint i moves every point beyond it rigidly
    # about the joint (∂y/∂q_i = x − x_joint), except a cylinder whose base stays behind (its
    # mid-point moves half as far); q3 moves the four-bar bodies with the rates ω_r, ω_l.
    # Only x coordinates are needed.
    c1, s1 = math.cos(q1), math.sin(q1)
    th2 = q1 + q2
    c2, s2 = math.cos(th2), math.sin(th2)
    th3 = th2 + q3
    c3, s3 = math.cos(th3), math.sin(th3)
    x0 = lk.x0
    dx = x0 + lk.a1 * c1
    hx = dx + lk.a2 * c2
    boom = x0 + c1 * ms.boom_x - s1 * ms.boom_y
    stick = dx + c2 * ms.stick_x - s2 * ms.stick_y
    bucket = hx + c3 * ms.bucket_x - s3 * ms.bucket_y
    rl = math.sqrt(rgx * rgx + rgy * rgy)
    rc, rs = rgx / rl, rgy / rl
    ldx, ldy = nx - kx, ny - ky
    ll = math.sqrt(ldx * ldx + ldy * ldy)
    lc, ls = ldx / ll, ldy / ll
    px, py = lk.gx + rc * ms.rocker_x - rs * ms.rocker_y, lk.gy + rs * ms.rocker_x + rc * ms.rocker_y
    rocker = dx + c2 * px - s2 * py
    px, py = kx + lc * ms.link_x - ls * ms.link_y, ky + ls * ms.link_x + lc * ms.link_y
    link = dx + c2 * px - s2 * py
    bx = x0 + c1 * lk.bx - s1 * lk.by
    cx = x0 + c1 * lk.cx - s1 * lk.cy
    ex = dx + c2 * lk.ex - s2 * lk.ey
    fxg = dx + c2 * lk.fx - s2 * lk.fy
    kxg = dx + c2 * kx - s2 * ky
    nxg = dx + c2 * nx - s2 * ny
    gxg = dx + c2 * lk.gx - s2 * lk.gy
    stick_cyl = (cx + ex) / 2.0
    bucket_cyl = (fxg + kxg) / 2.0
    mb = ms.bucket_kg + payload_kg
    beyond = ms.stick_kg * stick + mb * bucket + ms.rocker_kg * rocker + ms.link_kg * link + ms.bucket_cyl_kg * bucket_cyl
    m_beyond = ms.stick_kg + mb + ms.rocker_kg + ms.link_kg + ms.bucket_cyl_kg
    g1 = ms.boom_kg * (boom - x0) + beyond - m_beyond * x0 + ms.stick_cyl_kg * (stick_cyl - x0) + ms.boom_cyl_kg * (bx - x0) / 2.0
    g2 = beyond - m_beyond * dx + ms.stick_cyl_kg * (ex - dx) / 2.0
    g3 = (
        mb * (bucket - hx)
        + ms.rocker_kg * w_r * (rocker - gxg)
        + ms.link_kg * ((nxg - hx) + w_l * (link - nxg))
        + ms.bucket_cyl_kg * w_r * (kxg - gxg) / 2.0
    )
    return t, arm1, arm2, arm3, G_ACC * g1, G_ACC * g2, G_ACC * g3


def gravity_torques(m: Machine, q: Sequence[float], payload_kg: float = 0.0) -> tuple[float, float, float]:
    """g(q) = ∂V/∂q, N·m: the joint torques the rams must supply to hold the linkage still.

    Includes boom, stick, bucket, rocker, link and cylinder bodies (CoG at mid-length, seed 000
    eq. 13) where the machine gives their masses, and ``payload_kg`` at the bucket's CoG.
    """
    r = _terms(m, q[0], q[1], q[2], True, payload_kg)
    return (r[4], r[5], r[6])


# ---------------------------------------------------------------------------------------------
# Ram forces ↔ wrench


def _solve3_jt(t: tuple[float, ...], b0: float, b1: float, b2: float) -> Wrench:
    """Solve Jᵀ F = b for F, J from `fk_jac` (third row ones): a 2×2 solve after eliminating Mz
    (NaN where boom and stick are in line)."""
    j02, j12 = t[5], t[8]
    # Jᵀ rows: (j0i, j1i, 1). Subtracting row 2 removes Mz:
    fx, fy = solve2(t[3] - j02, t[6] - j12, t[4] - j02, t[7] - j12, b0 - b2, b1 - b2)
    return (fx, fy, b2 - j02 * fx - j12 * fy)


def tool_wrench(
    m: Machine, q: Sequence[float], ram_forces: Sequence[float], gravity: bool = True, payload_kg: float = 0.0
) -> Wrench:
    """The wrench (Fx, Fy, Mz) the soil applies to the bucket, from three ram forces.

    F = J⁻ᵀ (g(q) − (∂L/∂q)ᵀ f)  (Hemami eq. 26; seed 000 §2.3 with gravity).
    Singular only with boom and stick in line (never within a real machine's range).
    """
    t, a1, a2, a3, g1, g2, g3 = _terms(m, q[0], q[1], q[2], gravity, payload_kg)
    return _solve3_jt(t, g1 - ram_forces[0] * a1, g2 - ram_forces[1] * a2, g3 - ram_forces[2] * a3)


def ram_forces_for_wrench(
    m: Machine, q: Sequence[float], wrench: Sequence[float], gravity: bool = True, payload_kg: float = 0.0
) -> tuple[float, float, float]:
    """Ram forces that hold the linkage still against ``wrench`` on the bucket (and gravity).

    f_i = (g_i − (Jᵀ F)_i) / (dL_i/dq_i).
    """
    t, a1, a2, a3, g1, g2, g3 = _terms(m, q[0], q[1], q[2], gravity, payload_kg)
    fx, fy, mz = wrench
    return (
        (g1 - (t[3] * fx + t[6] * fy + mz)) / a1,
        (g2 - (t[4] * fx + t[7] * fy + mz)) / a2,
        (g3 - (t[5] * fx + t[8] * fy + mz)) / a3,
    )


def joint_residuals(
    m: Machine, q: Sequence[float], ram_forces: Sequence[float], gravity: bool = True, payload_kg: float = 0.0
) -> tuple[tuple[float, ...], tuple[float, float, float]]:
    """The pieces every estimator needs at one pose: ``(t, b)`` with t = `fk_jac` output and
    b_i = g_i − τ_i = (Jᵀ F)_i. NaN ram forces give NaN entries of b."""
    t, a1, a2, a3, g1, g2, g3 = _terms(m, q[0], q[1], q[2], gravity, payload_kg)
    return t, (g1 - ram_forces[0] * a1, g2 - ram_forces[1] * a2, g3 - ram_forces[2] * a3)


def tool_force_two(
    m: Machine,
    q: Sequence[float],
    ram_forces: Sequence[float],
    cylinders: tuple[int, int] = (0, 1),
    gravity: bool = True,
    payload_kg: float = 0.0,
) -> Wrench:
    """Tool-point force from two ram forces, assuming Mz = 0 (force applied at the tool point).

    ``cylinders=(0, 1)``: boom + stick, as Hemami et al. measured on LUCIE; ``(1, 2)``: stick +
    bucket, seed 000 case b. The third ram force is not used (it may be NaN).
    Returns (Fx, Fy, 0.0); NaN where the two rows are parallel.
    """
    i, j = cylinders
    t, b = joint_residuals(m, q, ram_forces, gravity, payload_kg)
    # rows i and j of Jᵀ F = b with Mz = 0: j0i Fx + j1i Fy = b_i
    fx, fy = solve2(t[3 + i], t[6 + i], t[3 + j], t[6 + j], b[i], b[j])
    return (fx, fy, 0.0)


def tool_force_along(
    m: Machine,
    q: Sequence[float],
    ram_force: float,
    cylinder: int,
    direction_rad: float,
    gravity: bool = True,
    payload_kg: float = 0.0,
) -> Wrench:
    """Tool-point force of known direction from one ram force (seed 000 case a: the bucket
    cylinder alone, ``cylinder=2``). ``direction_rad`` is the direction of the force on the
    bucket, from +x. Returns (Fx, Fy, 0.0); NaN where the force direction has no moment about
    the cylinder's joint."""
    forces = [math.nan, math.nan, math.nan]
    forces[cylinder] = ram_force
    t, b = joint_residuals(m, q, forces, gravity, payload_kg)
    ux, uy = math.cos(direction_rad), math.sin(direction_rad)
    lever = t[3 + cylinder] * ux + t[6 + cylinder] * uy
    if lever == 0.0:
        return (math.nan, math.nan, 0.0)
    p = b[cylinder] / lever
    return (p * ux, p * uy, 0.0)


def digging_force(wrench: Sequence[float], tangent_rad: float) -> tuple[float, float]:
    """Digging force magnitude P, N, and its angle γ, rad, to the path tangent (seed 000 eq. 19–25).

    The digging force is what the bucket exerts on the soil, −(Fx, Fy); γ is its angle measured
    counter-clockwise from the path tangent (direction of travel at ``tangent_rad``), so γ = 0
    when the soil resists exactly along the path; P_t = P cos γ, P_n = P sin γ.
    """
    px, py = -wrench[0], -wrench[1]
    tx, ty = math.cos(tangent_rad), math.sin(tangent_rad)
    pt = px * tx + py * ty
    pn = -px * ty + py * tx
    return math.hypot(px, py), math.atan2(pn, pt)


# ---------------------------------------------------------------------------------------------
# Joint reactions (seed 000 eq. 26: equilibrium of every body)


@dataclass(frozen=True, slots=True)
class JointReactions:
    """Pin forces, N, at one pose, with the tool-point wrench they imply.

    Each entry is the force (Fx, Fy) that the first-named body applies to the second at that
    pin: ``boom_joint`` chassis→boom, ``stick_joint`` boom→stick, ``bucket_joint``
    stick→bucket, ``rocker_pivot`` stick→rocker, ``linkage_pin`` link→rocker, ``link_pin``
    link→bucket. The cylinder pins carry f·u plus half the cylinder weight: ``boom_cyl_rod``
    cylinder→boom, ``stick_cyl_base`` cylinder→boom, ``stick_cyl_rod`` cylinder→stick,
    ``bucket_cyl_base`` cylinder→stick, ``bucket_cyl_rod`` cylinder→rocker (at the linkage pin).
    """

    wrench: Wrench
    boom_joint: tuple[float, float]
    stick_joint: tuple[float, float]
    bucket_joint: tuple[float, float]
    rocker_pivot: tuple[float, float]
    linkage_pin: tuple[float, float]
    link_pin: tuple[float, float]
    boom_cyl_rod: tuple[float, float]
    stick_cyl_base: tuple[float, float]
    stick_cyl_rod: tuple[float, float]
    bucket_cyl_base: tuple[float, float]
    bucket_cyl_rod: tuple[float, float]


def joint_reactions(
    m: Machine, q: Sequence[float], ram_forces: Sequence[float], gravity: bool = True, payload_kg: float = 0.0
) -> JointReactions:
    """Solve the equilibrium of boom, stick, bucket, rocker and link (seed 000 eq. 26) for the
    twelve unknown pin-force components and the three of the tool-point wrench.

    Independent of the virtual-work route of `tool_wrench` (it must give the same wrench).
    """
    import numpy as np

    from .geometry import pin_positions

    P = pin_positions(m, q)
    pts = _points(m, q[0], q[1], q[2])
    ms = m.mass
    g = G_ACC if gravity else 0.0

    def unit(a, b):
        dx, dy = b[0] - a[0], b[1] - a[1]
        n = math.hypot(dx, dy)
        return (dx / n, dy / n)

    u1 = unit(P.boom_cyl_base, P.boom_cyl_rod)
    u2 = unit(P.stick_cyl_base, P.stick_cyl_rod)
    u3 = unit(P.bucket_cyl_base, P.linkage_pin)
    f1, f2, f3 = ram_forces
    half = lambda kg: (0.0, -g * kg / 2.0)  # noqa: E731 - half a cylinder's weight at each pin
    cyl = {
        "boom_cyl_rod": (f1 * u1[0], f1 * u1[1] + half(ms.boom_cyl_kg)[1]),
        "stick_cyl_base": (-f2 * u2[0], -f2 * u2[1] + half(ms.stick_cyl_kg)[1]),
        "stick_cyl_rod": (f2 * u2[0], f2 * u2[1] + half(ms.stick_cyl_kg)[1]),
        "bucket_cyl_base": (-f3 * u3[0], -f3 * u3[1] + half(ms.bucket_cyl_kg)[1]),
        "bucket_cyl_rod": (f3 * u3[0], f3 * u3[1] + half(ms.bucket_cyl_kg)[1]),
    }
    # unknowns: R_O, R_D, R_H, R_G, R_N, R_K (2 each), Fx, Fy, Mz
    idx = {"O": 0, "D": 2, "H": 4, "G": 6, "N": 8, "K": 10}
    A = np.zeros((15, 15))
    rhs = np.zeros(15)

    def add_unknown(body: int, key: str, point, sign: float) -> None:
        c = idx[key]
        r = 3 * body
        A[r, c] += sign
        A[r + 1, c + 1] += sign
        A[r + 2, c] += -sign * point[1]  # moment of (Rx, 0) about the origin
        A[r + 2, c + 1] += sign * point[0]

    def add_known(body: int, point, force) -> None:
        r = 3 * body
        rhs[r] -= force[0]
        rhs[r + 1] -= force[1]
        rhs[r + 2] -= point[0] * force[1] - point[1] * force[0]

    boom, stick, bucket, rocker, link = range(5)
    add_unknown(boom, "O", P.boom_joint, 1.0)
    add_unknown(boom, "D", P.stick_joint, -1.0)
    add_unknown(stick, "D", P.stick_joint, 1.0)
    add_unknown(stick, "H", P.bucket_joint, -1.0)
    add_unknown(stick, "G", P.rocker_pivot, -1.0)
    add_unknown(bucket, "H", P.bucket_joint, 1.0)
    add_unknown(bucket, "N", P.link_pin, 1.0)
    add_unknown(rocker, "G", P.rocker_pivot, 1.0)
    add_unknown(rocker, "K", P.linkage_pin, 1.0)
    add_unknown(link, "N", P.link_pin, -1.0)
    add_unknown(link, "K", P.linkage_pin, -1.0)
    # the wrench on the bucket at the tool point
    r = 3 * bucket
    A[r, 12] = 1.0
    A[r + 1, 13] = 1.0
    A[r + 2, 12] = -P.tool_point[1]
    A[r + 2, 13] = P.tool_point[0]
    A[r + 2, 14] = 1.0
    # known loads: cylinders and weights
    add_known(boom, P.boom_cyl_rod, cyl["boom_cyl_rod"])
    add_known(boom, P.stick_cyl_base, cyl["stick_cyl_base"])
    add_known(stick, P.stick_cyl_rod, cyl["stick_cyl_rod"])
    add_known(stick, P.bucket_cyl_base, cyl["bucket_cyl_base"])
    add_known(rocker, P.linkage_pin, cyl["bucket_cyl_rod"])
    add_known(boom, pts.boom, (0.0, -g * ms.boom_kg))
    add_known(stick, pts.stick, (0.0, -g * ms.stick_kg))
    add_known(bucket, pts.bucket, (0.0, -g * (ms.bucket_kg + payload_kg)))
    add_known(rocker, pts.rocker, (0.0, -g * ms.rocker_kg))
    add_known(link, pts.link, (0.0, -g * ms.link_kg))
    x = np.linalg.solve(A, rhs)
    pair = lambda k: (float(x[idx[k]]), float(x[idx[k] + 1]))  # noqa: E731
    return JointReactions(
        wrench=(float(x[12]), float(x[13]), float(x[14])),
        boom_joint=pair("O"),
        stick_joint=pair("D"),
        bucket_joint=pair("H"),
        rocker_pivot=pair("G"),
        linkage_pin=pair("K"),
        link_pin=pair("N"),
        **cyl,
    )


# ---------------------------------------------------------------------------------------------
# The tick-path chain: stroke sensors + pressures → wrench


def wrench_from_sensors(
    m: Machine,
    lengths: Sequence[float],
    p_cap: Sequence[float],
    p_rod: Sequence[float] | None = None,
    gravity: bool = True,
    payload_kg: float = 0.0,
) -> Wrench:
    """Ram lengths (m) and chamber pressures (Pa) → the wrench on the bucket (scalar, no raise;
    NaN out when a length cannot be assembled)."""
    lk = m.linkage
    qr = m.q_ref
    q = (
        joint_angle_linkage(lk, 0, lengths[0], qr[0]),
        joint_angle_linkage(lk, 1, lengths[1], qr[1]),
        joint_angle_linkage(lk, 2, lengths[2], qr[2]),
    )
    if q[0] != q[0] or q[1] != q[1] or q[2] != q[2]:
        return (math.nan, math.nan, math.nan)
    return tool_wrench(m, q, ram_forces(m, p_cap, p_rod), gravity, payload_kg)


__all__ = [
    "G_ACC",
    "JointReactions",
    "digging_force",
    "gravity_torques",
    "joint_reactions",
    "joint_residuals",
    "potential_energy",
    "ram_forces",
    "ram_forces_for_wrench",
    "tool_force_along",
    "tool_force_two",
    "tool_wrench",
    "wrench_from_sensors",
]
