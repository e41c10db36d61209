"""Everything that depends on the pose alone, in one fused pass on plain floats (tick paths).

`pose_terms(machine)` returns the kernel ``pose(q1, q2, q3) -> PoseTerms``, one named record of:

* the tool pose and Jacobian, as `geometry.fk_jac` (Hemami eq. 5–8);
* the ram lengths L and moment arms r = dL/dq, as `geometry.ram_lengths` / `moment_arms`
  (Hemami eq. 11–16; the four-bar by seed 000 eq. 15);
* gravity g = gs + payload·gp: gs = `statics.gravity_torques` of the linkage, gp its change per
  kg of payload at the bucket's CoG;
* the rocker's and the link's angular rates per unit bucket-joint rate (seed 000 eq. 15);
* cos/sin of the absolute angles.

The kernel repeats the kinematics formulas term by term with the machine's constants hoisted
out of the call (a tick computes them once and shares them: the plant step, the force
estimator, the supervisor, the setpoint's ram lengths). `geometry` and `statics` stay the
readable reference implementations; `tests/test_arm.py` holds the kernel to them at round-off
level, and `kinematics.batch` is its vectorised twin. Consumers read the record by name.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

from .machine import Machine
from .statics import G_ACC

# builds a NamedTuple from a tuple without its generated __new__ (half the cost on the tick path)
_new = tuple.__new__


class PoseTerms(NamedTuple):
    """Everything a tick needs at one pose (SI; arrays ordered boom, stick, bucket).

    Attributes
    ----------
    x_m, y_m, phi_rad : float
        Tool-point pose (Hemami eq. 5–7), φ = q1 + q2 + q3.
    j00, j01, j02, j10, j11, j12 : float
        Jacobian rows ∂x/∂q and ∂y/∂q, m/rad (Hemami eq. 8); the third row is (1, 1, 1).
    length1_m, length2_m, length3_m : float
        Ram pin-to-pin lengths L (Hemami eq. 11–16; the bucket's by the four-bar).
    arm1_m, arm2_m, arm3_m : float
        Moment arms dL_i/dq_i, m/rad.
    grav1_nm, grav2_nm, grav3_nm : float
        Gravity torques ∂V/∂q of the empty linkage, N·m (`statics.gravity_torques`).
    payload1_nm_per_kg, payload2_nm_per_kg, payload3_nm_per_kg : float
        Their change per kg of payload at the bucket's CoG, N·m/kg.
    rocker_rate, link_rate : float
        Rocker and link angular rates per unit bucket-joint rate q̇3 (four-bar, seed 000 eq. 15).
    c1, s1, c12, s12, c123, s123 : float
        cos/sin of the absolute link angles q1, q1 + q2, q1 + q2 + q3.
    """

    x_m: float
    y_m: float
    phi_rad: float
    j00: float
    j01: float
    j02: float
    j10: float
    j11: float
    j12: float
    length1_m: float
    length2_m: float
    length3_m: float
    arm1_m: float
    arm2_m: float
    arm3_m: float
    grav1_nm: float
    grav2_nm: float
    grav3_nm: float
    payload1_nm_per_kg: float
    payload2_nm_per_kg: float
    payload3_nm_per_kg: float
    rocker_rate: float
    link_rate: float
    c1: float
    s1: float
    c12: float
    s12: float
    c123: float
    s123: float


# Long by choice: the four-bar written into the kernel each plant step and tick calls: -1.2 % of the step's instructions
def pose_terms(machine: Machine) -> Callable[[float, float, float], PoseTerms]:
    """The kernel ``pose(q1, q2, q3) -> PoseTerms`` for ``machine``: a closure over its
    constants (see the module docstring). Angles must be finite (the callers check); where the
    four-bar cannot be assembled the bucket's fields are NaN."""
    lk, ms = machine.linkage, machine.mass
    cos, sin, sqrt = math.cos, math.sin, math.sqrt
    a1, a2, a3, x0, y0 = lk.a1, lk.a2, lk.a3, lk.x0, lk.y0
    # boom and stick cylinders: L² = rf² + rm² − 2 rf rm cos(q + off)  (Hemami eq. 11, 14)
    b_cb, b_sq, b_off = lk.b_rf * lk.b_rm, lk.b_rf * lk.b_rf + lk.b_rm * lk.b_rm, lk.b_off
    b_2cb = 2.0 * b_cb
    s_cs, s_sq, s_off = lk.s_rf * lk.s_rm, lk.s_rf * lk.s_rf + lk.s_rm * lk.s_rm, lk.s_off
    s_2cs = 2.0 * s_cs
    gx, gy, fx, fy = lk.gx, lk.gy, lk.fx, lk.fy
    # the bucket four-bar: N turns with the bucket about H = (a2, 0); K closes rocker (G) – link (N)
    n_ang, n_r = lk.n_ang, lk.n_r
    r0sq_minus_l2 = lk.rocker_m * lk.rocker_m - lk.link_m * lk.link_m
    r0sq = lk.rocker_m * lk.rocker_m
    br_k = lk.br_k
    # masses (the bucket's without payload; payload gravity is returned separately)
    m_boom, m_stick, m_bucket = ms.boom_kg, ms.stick_kg, ms.bucket_kg
    m_rocker, m_link = ms.rocker_kg, ms.link_kg
    m_boom_cyl, m_stick_cyl, m_bucket_cyl = ms.boom_cyl_kg, ms.stick_cyl_kg, ms.bucket_cyl_kg
    boom_x, boom_y = ms.boom_x, ms.boom_y
    stick_x, stick_y = ms.stick_x, ms.stick_y
    bucket_x, bucket_y = ms.bucket_x, ms.bucket_y
    rocker_x, rocker_y = ms.rocker_x, ms.rocker_y
    link_x, link_y = ms.link_x, ms.link_y
    lbx, lby, lcx, lcy, lex, ley = lk.bx, lk.by, lk.cx, lk.cy, lk.ex, lk.ey
    m_beyond = m_stick + m_bucket + m_rocker + m_link + m_bucket_cyl
    g_acc = G_ACC

    record = PoseTerms

    def pose(q1: float, q2: float, q3: float) -> PoseTerms:
        t12 = q1 + q2
        t123 = t12 + q3
        c1 = cos(q1)
        s1 = sin(q1)
        c12 = cos(t12)
        s12 = sin(t12)
        c123 = cos(t123)
        s123 = sin(t123)
        # Hemami eq. (5)–(8), as kinematics.fk_jac
        x3 = a3 * c123
        y3 = a3 * s123
        x2 = a2 * c12 + x3
        y2 = a2 * s12 + y3
        x1 = a1 * c1 + x2
        y1 = a1 * s1 + y2
        # boom and stick cylinders and their moment arms dL/dq = rf rm sin(q + off) / L
        ab = q1 + b_off
        L1 = sqrt(b_sq - b_2cb * cos(ab))
        r1 = b_cb * sin(ab) / L1
        as_ = q2 + s_off
        L2 = sqrt(s_sq - s_2cs * cos(as_))
        r2 = s_cs * sin(as_) / L2
        # the bucket four-bar in the stick frame (seed 000 eq. 15, as `kinematics.fourbar_rates`;
        # written in rather than a call of its own: the kernel runs every plant step)
        ang = q3 + n_ang
        nx = a2 + n_r * cos(ang)
        ny = n_r * sin(ang)
        ddx = nx - gx
        ddy = ny - gy
        d2 = ddx * ddx + ddy * ddy
        d = sqrt(d2)
        aa = (r0sq_minus_l2 + d2) / (2.0 * d)
        h2 = r0sq - aa * aa
        h = br_k * sqrt(h2 if h2 > 0.0 else 0.0)
        ux = ddx / d
        uy = ddy / d
        kx = gx + aa * ux - h * uy
        ky = gy + aa * uy + h * ux
        lx = kx - nx
        ly = ky - ny
        rgx = kx - gx
        rgy = ky - gy
        # rocker and link rates per unit q̇3 (the link keeps |K − N|)
        w_r = (lx * -ny + ly * (nx - a2)) / (ly * rgx - lx * rgy)
        ll2 = lx * lx + ly * ly
        w_l = (lx * (w_r * rgx - nx + a2) - ly * (ny - w_r * rgy)) / ll2
        # the bucket ram's length L3 and moment arm dL3/dq3
        dkx = kx - fx
        dky = ky - fy
        L3 = sqrt(dkx * dkx + dky * dky)
        r3 = (dky * rgx - dkx * rgy) * w_r / L3
        # gravity g = ∂V/∂q, as kinematics.statics (x coordinates only)
        dx = x0 + a1 * c1
        hx = dx + a2 * c12
        boom = x0 + c1 * boom_x - s1 * boom_y
        stick = dx + c12 * stick_x - s12 * stick_y
        bucket = hx + c123 * bucket_x - s123 * bucket_y
        rl = sqrt(rgx * rgx + rgy * rgy)
        rc = rgx / rl
        rs = rgy / rl
        ll = sqrt(ll2)
        lc = -lx / ll
        ls = -ly / ll
        px = gx + rc * rocker_x - rs * rocker_y
        py = gy + rs * rocker_x + rc * rocker_y
        rocker = dx + c12 * px - s12 * py
        px = kx + lc * link_x - ls * link_y
        py = ky + ls * link_x + lc * link_y
        link = dx + c12 * px - s12 * py
        bxg = x0 + c1 * lbx - s1 * lby
        cxg = x0 + c1 * lcx - s1 * lcy
        exg = dx + c12 * lex - s12 * ley
        fxg = dx + c12 * fx - s12 * fy
        kxg = dx + c12 * kx - s12 * ky
        nxg = dx + c12 * nx - s12 * ny
        gxg = dx + c12 * gx - s12 * gy
        beyond = (m_stick * stick + m_bucket * bucket + m_rocker * rocker + m_link * link
                  + m_bucket_cyl * (fxg + kxg) / 2.0)
        g1 = (m_boom * (boom - x0) + beyond - m_beyond * x0 + m_stick_cyl * ((cxg + exg) / 2.0 - x0)
              + m_boom_cyl * (bxg - x0) / 2.0)
        g2 = beyond - m_beyond * dx + m_stick_cyl * (exg - dx) / 2.0
        g3 = (m_bucket * (bucket - hx) + m_rocker * w_r * (rocker - gxg)
              + m_link * ((nxg - hx) + w_l * (link - nxg)) + m_bucket_cyl * w_r * (kxg - gxg) / 2.0)
        return _new(record, (
            x0 + x1, y0 + y1, t123,
            -y1, -y2, -y3, x1, x2, x3,
            L1, L2, L3,
            r1, r2, r3,
            g_acc * g1, g_acc * g2, g_acc * g3,
            g_acc * (bucket - x0), g_acc * (bucket - dx), g_acc * (bucket - hx),
            w_r, w_l,
            c1, s1, c12, s12, c123, s123,
        ))

    return pose


__all__ = ["PoseTerms", "pose_terms"]
