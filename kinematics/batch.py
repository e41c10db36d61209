"""Vectorised twins of the tick-path chain, for offline logs (N samples at once).

stroke sensors → joint angles → moment arms, Jacobian, gravity → wrench on the bucket, the same
equations as `geometry` and `statics` (tested equal to them), written on numpy arrays of shape
(N,) per quantity. Inputs of shape (N, 3) are ordered boom, stick, bucket. Lengths that the
linkage cannot assemble give NaN rows, never an exception.

For offline logs (`digloop.offline`) there are also `forward` (tool-point pose),
`digging_force` (P and γ, seed 000 eq. 19–25) and `joint_reactions` (pin forces, seed 000
eq. 26), each the twin of the scalar function of the same name, `chain_from_sensors`, which
gives angles, pose, wrench and pin forces from the sensors in one pass, and
`ram_lengths_from_angles`, the strokes of a log whose joints were sensed as link angles
(`kinematics.AngleSensors`), the twin of `geometry.ram_lengths_from_angles_linkage`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .machine import Machine
from .statics import G_ACC

_TWO_PI = 2.0 * math.pi


def _wrap_near(a: np.ndarray, centre: float) -> np.ndarray:
    return centre + np.remainder(a - centre + math.pi, _TWO_PI) - math.pi


def _circle_meet(px, py, r0, qx, qy, r1, side: float):
    # seed 000 eq. (15), as geometry._circle_meet; NaN where the circles do not meet
    dx, dy = qx - px, qy - py
    d2 = dx * dx + dy * dy
    d = np.sqrt(d2)
    a = (r0 * r0 - r1 * r1 + d2) / (2.0 * d)
    with np.errstate(invalid="ignore"):
        h = side * np.sqrt(r0 * r0 - a * a)
    ux, uy = dx / d, dy / d
    return px + a * ux - h * uy, py + a * uy + h * ux


def _tri_angle(rf, rm, off, sgn, length, centre):
    c = (rf * rf + rm * rm - length * length) / (2.0 * rf * rm)
    with np.errstate(invalid="ignore"):
        q = sgn * np.arccos(c) - off  # NaN outside [−1, 1]
    return _wrap_near(q, centre)


def joint_angles(m: Machine, lengths: np.ndarray) -> np.ndarray:
    """(N, 3) pin-to-pin lengths, m → (N, 3) joint angles, rad (NaN where not assemblable)."""
    lk = m.linkage
    lengths = np.asarray(lengths, dtype=float)
    q = np.empty_like(lengths)
    q[:, 0] = _tri_angle(lk.b_rf, lk.b_rm, lk.b_off, lk.b_sgn, lengths[:, 0], m.q_ref[0])
    q[:, 1] = _tri_angle(lk.s_rf, lk.s_rm, lk.s_off, lk.s_sgn, lengths[:, 1], m.q_ref[1])
    kx, ky = _circle_meet(lk.fx, lk.fy, lengths[:, 2], lk.gx, lk.gy, lk.rocker_m, lk.br_f)
    nx, ny = _circle_meet(lk.a2, 0.0, lk.n_r, kx, ky, lk.link_m, lk.br_n)
    q[:, 2] = _wrap_near(np.arctan2(ny, nx - lk.a2) - lk.n_ang, m.q_ref[2])
    return q


def _tri_length(rf: float, rm: float, off: float, sgn: float, q: np.ndarray) -> np.ndarray:
    # as geometry._tri_length: Hemami eq. (11)/(14), NaN off the machine's branch (sgn·sin(q + off) ≤ 0,
    # where `_tri_angle` would give the mirror pose) and where q is not finite
    a = q + off
    with np.errstate(invalid="ignore"):
        return np.where(sgn * np.sin(a) > 0.0, np.sqrt(rf * rf + rm * rm - 2.0 * rf * rm * np.cos(a)), np.nan)


def ram_lengths_from_angles(m: Machine, angles: np.ndarray, house_rad: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) readings of the machine's angle sensors (boom, stick, bucket; rad) → (N, 3) ram
    lengths, m: the batch twin of `geometry.ram_lengths_from_angles_linkage` (NaN where the
    angles are not finite or the linkage cannot reach them on its branch; a length off the
    stroke as it is).

    Parameters
    ----------
    m : Machine
        A machine with angle sensors (`Machine.angle_sensors`).
    angles : array_like, shape (N, 3)
        What the boom, stick and bucket joint's sensors read, rad (pitch + mounting offset).
    house_rad : array_like of shape (N,), optional
        What the house sensor reads, rad: required on a machine with one, not read otherwise.

    Raises
    ------
    ValueError
        If the machine has no angle sensors, or has a house sensor and ``house_rad`` is None.
    """
    s, lk = m.angle_sensors, m.linkage
    if s is None:
        raise ValueError(f"machine {m.name!r} senses its joints by strokes: its file has no [angle_sensors]")
    if s.house_offset_rad is not None and house_rad is None:
        raise ValueError(f"house_rad: machine {m.name!r} has a house sensor; its readings are needed")
    a = np.asarray(angles, dtype=float)
    th0 = 0.0 if s.house_offset_rad is None else np.asarray(house_rad, dtype=float) - s.house_offset_rad
    th1 = a[:, 0] - s.boom_offset_rad
    th2 = a[:, 1] - s.stick_offset_rad
    out = np.empty_like(a)
    with np.errstate(invalid="ignore"):
        out[:, 0] = _tri_length(lk.b_rf, lk.b_rm, lk.b_off, lk.b_sgn, th1 - th0)
        out[:, 1] = _tri_length(lk.s_rf, lk.s_rm, lk.s_off, lk.s_sgn, th2 - th1)
        out[:, 2] = _bucket_length(lk, s.bucket_body, s.link_side, a[:, 2] - s.bucket_offset_rad - th2)
    return out


def _bucket_length(lk, body: str, link_side: float, beta: np.ndarray) -> np.ndarray:
    """The bucket cylinder's length for the sensed line's direction β in the stick frame, as
    `geometry.ram_lengths_from_angles_linkage` (the four-bar closed from that line)."""
    with np.errstate(invalid="ignore", divide="ignore"):
        c, s = np.cos(beta), np.sin(beta)
        if body == "bucket":
            nx, ny = lk.a2 + lk.n_r * np.cos(beta + lk.n_ang), lk.n_r * np.sin(beta + lk.n_ang)
            kx, ky = _circle_meet(lk.gx, lk.gy, lk.rocker_m, nx, ny, lk.link_m, lk.br_k)
        elif body == "rocker":
            kx, ky = lk.gx + lk.rocker_m * c, lk.gy + lk.rocker_m * s
            nx, ny = _circle_meet(lk.a2, 0.0, lk.n_r, kx, ky, lk.link_m, lk.br_n)
        else:  # N = K + |KN|·u, |N − H| = |HN|
            kx, ky = _circle_meet(lk.gx, lk.gy, lk.rocker_m, lk.a2 - lk.link_m * c, -lk.link_m * s, lk.n_r, link_side)
            nx, ny = kx + lk.link_m * c, ky + lk.link_m * s
        # on the machine's assembly branches (geometry._on_branch): False for NaN
        hx = lk.a2
        ok = ((((nx - lk.gx) * (ky - lk.gy) - (ny - lk.gy) * (kx - lk.gx)) * lk.br_k > 0.0)
              & (((lk.gx - lk.fx) * (ky - lk.fy) - (lk.gy - lk.fy) * (kx - lk.fx)) * lk.br_f > 0.0)
              & (((kx - hx) * ny - ky * (nx - hx)) * lk.br_n > 0.0))
        return np.where(ok, np.hypot(kx - lk.fx, ky - lk.fy), np.nan)


def ram_forces(m: Machine, p_cap: np.ndarray, p_rod: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) chamber pressures, Pa → (N, 3) ram forces, N (as `statics.ram_forces`)."""
    cap = np.array([c.cap_area_m2 for c in m.cylinders])
    f = np.asarray(p_cap, dtype=float) * cap
    if p_rod is not None:
        f -= np.asarray(p_rod, dtype=float) * np.array([c.rod_area_m2 for c in m.cylinders])
    return f


def tool_wrench(
    m: Machine, q: np.ndarray, ram_forces: np.ndarray, gravity: bool = True, payload_kg: float | np.ndarray = 0.0
) -> np.ndarray:
    """(N, 3) joint angles and (N, 3) ram forces → (N, 3) wrench (Fx, Fy, Mz) on the bucket.

    The batch twin of `statics.tool_wrench`: F = J⁻ᵀ (g(q) − (∂L/∂q)ᵀ f).
    """
    lk = m.linkage
    q = np.asarray(q, dtype=float)
    f = np.asarray(ram_forces, dtype=float)
    out = np.empty((q.shape[0], 3))
    for sl in _chunks(q.shape[0]):
        q1, q2, q3 = q[sl, 0], q[sl, 1], q[sl, 2]
        ang = q3 + lk.n_ang
        nx = lk.a2 + lk.n_r * np.cos(ang)
        ny = lk.n_r * np.sin(ang)
        kx, ky = _circle_meet(lk.gx, lk.gy, lk.rocker_m, nx, ny, lk.link_m, lk.br_k)
        cb, sb = np.cos(q1 + lk.b_off), np.sin(q1 + lk.b_off)
        cs, ss = np.cos(q2 + lk.s_off), np.sin(q2 + lk.s_off)
        _core(m, np.cos(q1), np.sin(q1), np.cos(q2), np.sin(q2), np.cos(q3), np.sin(q3),
              _arm(lk.b_rf, lk.b_rm, cb, sb), _arm(lk.s_rf, lk.s_rm, cs, ss),
              kx, ky, nx, ny, f[sl], gravity, _take(payload_kg, sl), out[sl])
    return out


# Rows per block: the temporaries of one block stay in the CPU cache.
_CHUNK = 8192


def _chunks(n: int):
    for i in range(0, n, _CHUNK):
        yield slice(i, min(n, i + _CHUNK))


def _take(v, sl):
    return v[sl] if isinstance(v, np.ndarray) and v.ndim else v


def _arm(rf: float, rm: float, c: np.ndarray, s: np.ndarray) -> np.ndarray:
    # dL/dq = rf·rm·sin(q + off) / L with L² = rf² + rm² − 2·rf·rm·cos(q + off) (Hemami eq. 11, 14)
    return rf * rm * s / np.sqrt(rf * rf + rm * rm - 2.0 * rf * rm * c)


def _core(m, c1, s1, cq2, sq2, cq3, sq3, arm1, arm2, kx, ky, nx, ny, f, gravity, payload_kg, out) -> None:
    """Wrench from direction cosines of the joints, the first two moment arms and the four-bar
    pins K, N (stick frame); writes (Fx, Fy, Mz) into ``out``."""
    lk = m.linkage
    c2 = c1 * cq2 - s1 * sq2
    s2 = s1 * cq2 + c1 * sq2
    c3 = c2 * cq3 - s2 * sq3
    s3 = s2 * cq3 + c2 * sq3
    # Hemami eq. (8): Jacobian columns (x, y parts) = perp(T − joint)
    x3, y3 = lk.a3 * c3, lk.a3 * s3
    x2, y2 = lk.a2 * c2 + x3, lk.a2 * s2 + y3
    x1, y1 = lk.a1 * c1 + x2, lk.a1 * s1 + y2
    # four-bar rates per unit q̇3, as geometry.fourbar_rates
    lx, ly = kx - nx, ky - ny
    vnx, vny = -ny, nx - lk.a2
    rgx, rgy = kx - lk.gx, ky - lk.gy
    w_r = (lx * vnx + ly * vny) / (ly * rgx - lx * rgy)
    dkx, dky = kx - lk.fx, ky - lk.fy
    arm3 = (dky * rgx - dkx * rgy) * w_r / np.sqrt(dkx * dkx + dky * dky)
    b0 = -f[:, 0] * arm1
    b1 = -f[:, 1] * arm2
    b2 = -f[:, 2] * arm3
    if gravity:
        vkx, vky = -w_r * rgy, w_r * rgx
        w_l = (lx * (vky - vny) - ly * (vkx - vnx)) / (lx * lx + ly * ly)
        g1, g2, g3 = _gravity(m, lk, m.mass, c1, s1, c2, s2, c3, s3, kx, ky, nx, ny, w_r, w_l, payload_kg)
        b0 += g1
        b1 += g2
        b2 += g3
    # Jᵀ F = b by Cramer's rule, as statics._solve3_jt
    a00, a01, r0 = y3 - y1, x1 - x3, b0 - b2
    a10, a11, r1 = y3 - y2, x2 - x3, b1 - b2
    inv = 1.0 / (a00 * a11 - a01 * a10)
    fx = (r0 * a11 - a01 * r1) * inv
    fy = (a00 * r1 - a10 * r0) * inv
    out[:, 0] = fx
    out[:, 1] = fy
    out[:, 2] = b2 + y3 * fx - x3 * fy


def _gravity(m, lk, ms, c1, s1, c2, s2, c3, s3, kx, ky, nx, ny, w_r, w_l, payload_kg):
    # statics._gravity on arrays; only x coordinates are needed (∂y/∂q_i = x − x_joint_i).
    x0 = lk.x0
    dx = x0 + lk.a1 * c1
    hx = dx + lk.a2 * c2

    def stick_x(px, py):
        return dx + c2 * px - s2 * py

    boom = x0 + c1 * ms.boom_x - s1 * ms.boom_y
    stick = stick_x(ms.stick_x, ms.stick_y)
    bucket = hx + c3 * ms.bucket_x - s3 * ms.bucket_y
    rdx, rdy = kx - lk.gx, ky - lk.gy
    rl = np.hypot(rdx, rdy)
    rc, rs = rdx / rl, rdy / rl
    ldx, ldy = nx - kx, ny - ky
    ll = np.hypot(ldx, ldy)
    lc, ls = ldx / ll, ldy / ll
    rocker = stick_x(lk.gx + rc * ms.rocker_x - rs * ms.rocker_y, lk.gy + rs * ms.rocker_x + rc * ms.rocker_y)
    link = stick_x(kx + lc * ms.link_x - ls * ms.link_y, ky + ls * ms.link_x + lc * ms.link_y)
    bx = x0 + c1 * lk.bx - s1 * lk.by
    cx = x0 + c1 * lk.cx - s1 * lk.cy
    ex = stick_x(lk.ex, lk.ey)
    fx = stick_x(lk.fx, lk.fy)
    kgx = stick_x(kx, ky)
    ngx = stick_x(nx, ny)
    gx = stick_x(lk.gx, lk.gy)
    stick_cyl = (cx + ex) / 2.0
    bucket_cyl = (fx + kgx) / 2.0
    mb = ms.bucket_kg + payload_kg
    beyond = ms.stick_kg * stick + mb * bucket + ms.rocker_kg * rocker + ms.link_kg * link + ms.bucket_cyl_kg * bucket_cyl
    m_beyond = ms.stick_kg + mb + ms.rocker_kg + ms.link_kg + ms.bucket_cyl_kg
    g1 = ms.boom_kg * (boom - x0) + beyond - m_beyond * x0 + ms.stick_cyl_kg * (stick_cyl - x0) + ms.boom_cyl_kg * (bx - x0) / 2.0
    g2 = beyond - m_beyond * dx + ms.stick_cyl_kg * (ex - dx) / 2.0
    g3 = (
        mb * (bucket - hx)
        + ms.rocker_kg * w_r * (rocker - gx)
        + ms.link_kg * ((ngx - hx) + w_l * (link - ngx))
        + ms.bucket_cyl_kg * w_r * (kgx - gx) / 2.0
    )
    return G_ACC * g1, G_ACC * g2, G_ACC * g3


def _cs_from_length(rf: float, rm: float, off: float, sgn: float, length: np.ndarray):
    """cos q, sin q and dL/dq from a law-of-cosines cylinder length, without inverse trig:
    cos(q + off) = (rf² + rm² − L²)/(2 rf rm) (Hemami eq. 13/16), sin(q + off) on the branch."""
    c = (rf * rf + rm * rm - length * length) / (2.0 * rf * rm)
    with np.errstate(invalid="ignore"):
        s = sgn * np.sqrt(1.0 - c * c)  # NaN where |c| > 1: not assemblable
    co, so = math.cos(off), math.sin(off)
    return c * co + s * so, s * co - c * so, rf * rm * s / length


def wrench_from_sensors(
    m: Machine,
    lengths: np.ndarray,
    p_cap: np.ndarray,
    p_rod: np.ndarray | None = None,
    gravity: bool = True,
    payload_kg: float | np.ndarray = 0.0,
) -> np.ndarray:
    """(N, 3) ram lengths (m) and chamber pressures (Pa) → (N, 3) wrench on the bucket.

    The batch twin of `statics.wrench_from_sensors`. It never forms the joint angles: the law of
    cosines gives their cosines and sines directly and the four-bar gives the bucket's from the
    link pin, so the chain needs square roots only (no trigonometric calls).
    """
    lk = m.linkage
    lengths = np.asarray(lengths, dtype=float)
    f = ram_forces(m, p_cap, p_rod)
    out = np.empty((lengths.shape[0], 3))
    cn, sn = math.cos(lk.n_ang), math.sin(lk.n_ang)
    for sl in _chunks(lengths.shape[0]):
        c1, s1, arm1 = _cs_from_length(lk.b_rf, lk.b_rm, lk.b_off, lk.b_sgn, lengths[sl, 0])
        cq2, sq2, arm2 = _cs_from_length(lk.s_rf, lk.s_rm, lk.s_off, lk.s_sgn, lengths[sl, 1])
        kx, ky = _circle_meet(lk.fx, lk.fy, lengths[sl, 2], lk.gx, lk.gy, lk.rocker_m, lk.br_f)
        nx, ny = _circle_meet(lk.a2, 0.0, lk.n_r, kx, ky, lk.link_m, lk.br_n)
        # direction of H→N is q3 + n_ang: rotate back by n_ang
        ux, uy = (nx - lk.a2) / lk.n_r, ny / lk.n_r
        _core(m, c1, s1, cq2, sq2, ux * cn + uy * sn, uy * cn - ux * sn, arm1, arm2,
              kx, ky, nx, ny, f[sl], gravity, _take(payload_kg, sl), out[sl])
    return out


# ---------------------------------------------------------------------------------------------
# Pose, digging force and joint reactions: the twins `digloop.offline` needs


def pin_positions(m: Machine, q: np.ndarray) -> np.ndarray:
    """Every pin of the front linkage for N joint-angle rows (the batch twin of
    `geometry.pin_positions`, seed 000 eq. 7–10, 15), in the field order of
    `geometry.PinPositions`.

    Parameters
    ----------
    m : Machine
        The machine; only ``m.linkage`` is read.
    q : array_like, shape (N, 3)
        Joint angles, rad (boom, stick, bucket).

    Returns
    -------
    numpy.ndarray, shape (N, 12, 2)
        Pin positions, m; NaN rows where an angle is NaN or the four-bar cannot be assembled
        (where the scalar function raises).
    """
    lk = m.linkage
    q = np.asarray(q, dtype=float)
    t1, t12 = q[:, 0], q[:, 0] + q[:, 1]
    t123 = t12 + q[:, 2]
    c1, s1, c12, s12, c123, s123 = np.cos(t1), np.sin(t1), np.cos(t12), np.sin(t12), np.cos(t123), np.sin(t123)

    def frame(ox, oy, c, s, px, py):
        return np.stack([ox + c * px - s * py, oy + s * px + c * py], axis=-1)

    dx, dy = lk.x0 + lk.a1 * c1, lk.y0 + lk.a1 * s1
    hx, hy = dx + lk.a2 * c12, dy + lk.a2 * s12
    # the four-bar in the stick frame: N turns with the bucket about H, K closes rocker and link
    ang = q[:, 2] + lk.n_ang
    nx, ny = lk.a2 + lk.n_r * np.cos(ang), lk.n_r * np.sin(ang)
    with np.errstate(invalid="ignore", divide="ignore"):
        kx, ky = _circle_meet(lk.gx, lk.gy, lk.rocker_m, nx, ny, lk.link_m, lk.br_k)
    n = q.shape[0]
    out = np.empty((n, 12, 2))
    out[:, 0] = (lk.x0, lk.y0)
    out[:, 1] = (lk.ax, lk.ay)
    out[:, 2] = frame(lk.x0, lk.y0, c1, s1, lk.bx, lk.by)
    out[:, 3] = frame(lk.x0, lk.y0, c1, s1, lk.cx, lk.cy)
    out[:, 4] = np.stack([dx, dy], axis=-1)
    out[:, 5] = frame(dx, dy, c12, s12, lk.ex, lk.ey)
    out[:, 6] = frame(dx, dy, c12, s12, lk.fx, lk.fy)
    out[:, 7] = frame(dx, dy, c12, s12, lk.gx, lk.gy)
    out[:, 8] = np.stack([hx, hy], axis=-1)
    out[:, 9] = frame(dx, dy, c12, s12, kx, ky)
    out[:, 10] = frame(dx, dy, c12, s12, nx, ny)
    out[:, 11] = frame(hx, hy, c123, s123, lk.a3, 0.0)
    bad = ~(np.isfinite(q).all(axis=1) & np.isfinite(kx) & np.isfinite(ky))
    out[bad] = np.nan
    return out


def forward(m: Machine, q: np.ndarray) -> np.ndarray:
    """Tool-point pose for N joint-angle rows (the batch twin of `geometry.forward`).

    Parameters
    ----------
    m : Machine
        The machine; only ``m.linkage`` is read.
    q : array_like, shape (N, 3)
        Joint angles, rad (boom, stick, bucket).

    Returns
    -------
    numpy.ndarray, shape (N, 3)
        x, y, m, and the bucket orientation φ = q1 + q2 + q3, rad (NaN rows stay NaN).
    """
    lk = m.linkage
    q = np.asarray(q, dtype=float)
    t1 = q[:, 0]
    t12 = t1 + q[:, 1]
    t123 = t12 + q[:, 2]
    out = np.empty_like(q)
    # Hemami eq. (5)–(7), summed from the tool point back as in `geometry.fk_jac`
    out[:, 0] = lk.x0 + (lk.a1 * np.cos(t1) + (lk.a2 * np.cos(t12) + lk.a3 * np.cos(t123)))
    out[:, 1] = lk.y0 + (lk.a1 * np.sin(t1) + (lk.a2 * np.sin(t12) + lk.a3 * np.sin(t123)))
    out[:, 2] = t123
    return out


def digging_force(wrench: np.ndarray, tangent_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Digging force magnitude P and its angle γ to the path tangent, per row (the batch twin of
    `statics.digging_force`, seed 000 eq. 19–25).

    Parameters
    ----------
    wrench : array_like, shape (N, 3)
        (Fx, Fy, Mz) the soil applies to the bucket, N and N·m; only Fx, Fy are read.
    tangent_rad : array_like, shape (N,)
        Direction of travel of the tool point, rad from +x (NaN: no direction, γ is NaN).

    Returns
    -------
    P : numpy.ndarray, shape (N,)
        |(Fx, Fy)|, N (the bucket pushes the soil with −(Fx, Fy)).
    gamma : numpy.ndarray, shape (N,)
        Angle of −(Fx, Fy) counter-clockwise from the tangent, rad, in (−π, π].
    """
    w = np.asarray(wrench, dtype=float)
    px, py = -w[:, 0], -w[:, 1]
    tangent_rad = np.asarray(tangent_rad, dtype=float)
    tx, ty = np.cos(tangent_rad), np.sin(tangent_rad)
    # seed 000 eq. (23)–(24) inverted: components along and across the path
    pt = px * tx + py * ty
    pn = -px * ty + py * tx
    return np.hypot(px, py), np.arctan2(pn, pt)


class JointReactionArrays(NamedTuple):
    """The pin forces of N poses: the fields of `statics.JointReactions` as arrays.

    ``wrench`` has shape (N, 3) (Fx, Fy in N, Mz in N·m); every pin field has shape (N, 2)
    (Fx, Fy, N), with the same meaning and sign as in `statics.JointReactions`. Each column is
    contiguous in memory (Fortran order).
    """

    wrench: np.ndarray
    boom_joint: np.ndarray
    stick_joint: np.ndarray
    bucket_joint: np.ndarray
    rocker_pivot: np.ndarray
    linkage_pin: np.ndarray
    link_pin: np.ndarray
    boom_cyl_rod: np.ndarray
    stick_cyl_base: np.ndarray
    stick_cyl_rod: np.ndarray
    bucket_cyl_base: np.ndarray
    bucket_cyl_rod: np.ndarray


def joint_reactions(
    m: Machine, q: np.ndarray, ram_forces: np.ndarray, gravity: bool = True, payload_kg: float | np.ndarray = 0.0
) -> JointReactionArrays:
    """Pin forces and the tool-point wrench of N poses (the batch twin of
    `statics.joint_reactions`: the equilibrium of every body, seed 000 eq. 26).

    The same fifteen equations in the same fifteen unknowns, solved by eliminating body by body
    instead of one 15×15 factorisation per row (see `_reactions`).

    Parameters
    ----------
    m : Machine
        The machine (linkage, masses).
    q : array_like, shape (N, 3)
        Joint angles, rad.
    ram_forces : array_like, shape (N, 3)
        Ram forces, N (> 0 pushes the cylinder out).
    gravity : bool
        Include the weights of the bodies, the cylinders and the payload.
    payload_kg : float or array_like of shape (N,)
        Payload in the bucket, kg, at the bucket's centre of gravity.

    Returns
    -------
    JointReactionArrays
        NaN rows where the four-bar cannot be assembled or an input is NaN.
    """
    lk = m.linkage
    q = np.asarray(q, dtype=float)
    f = np.asarray(ram_forces, dtype=float)
    out = _new_reactions(q.shape[0])
    for sl in _chunks(q.shape[0]):
        q1, q2, q3 = q[sl, 0], q[sl, 1], q[sl, 2]
        t12 = q1 + q2
        t123 = t12 + q3
        # the four-bar in the stick frame, as geometry.fourbar_points
        ang = q3 + lk.n_ang
        nx, ny = lk.a2 + lk.n_r * np.cos(ang), lk.n_r * np.sin(ang)
        kx, ky = _circle_meet(lk.gx, lk.gy, lk.rocker_m, nx, ny, lk.link_m, lk.br_k)
        _reactions(m, np.cos(q1), np.sin(q1), np.cos(t12), np.sin(t12), np.cos(t123), np.sin(t123),
                   kx, ky, nx, ny, f[sl], gravity, _take(payload_kg, sl), [a[sl] for a in out])
    return out


def _columns(n: int, k: int) -> np.ndarray:
    # (n, k) with each column contiguous: a columnar file (Arrow, Parquet) takes a column as is
    return np.empty((k, n)).T


def _new_reactions(n: int) -> JointReactionArrays:
    return JointReactionArrays(_columns(n, 3), *(_columns(n, 2) for _ in JointReactionArrays._fields[1:]))


def _cross(ax, ay, bx, by):
    # z of a × b: the moment of force b at lever a
    return ax * by - ay * bx


def _norm(x, y):
    return np.sqrt(x * x + y * y)  # np.hypot is ten times slower, and these never overflow


def _reactions(m: Machine, c1, s1, c2, s2, c3, s3, kxs, kys, nxs, nys, f, gravity: bool, payload_kg, out) -> None:
    """`statics.joint_reactions` for one block of rows, from the global directions of boom,
    stick and bucket (cᵢ, sᵢ of q1, q1 + q2, q1 + q2 + q3) and the four-bar pins K, N in the
    stick frame; writes the fields of `JointReactionArrays` into ``out`` in order.

    Unknowns R_O, R_D, R_H, R_G, R_N, R_K (pin forces) and F = (Fx, Fy, Mz), with the signs of
    `statics.joint_reactions`. The link's moment about N and the rocker's about G give R_K;
    their force balances R_N and R_G. The bucket's and the stick's force balances give
    R_H = H_k − F and R_D = D_k − F; the stick's moment about D and the boom's about O are then
    two equations in (Fx, Fy); the bucket's moment about H gives Mz, the boom's force balance R_O.
    Moments need only levers (a pin relative to the joint), so no pin is placed globally.
    """
    lk, ms = m.linkage, m.mass
    g = G_ACC if gravity else 0.0

    def rot1(px, py):  # a boom-frame vector, globally
        return c1 * px - s1 * py, s1 * px + c1 * py

    def rot2(px, py):  # a stick-frame vector, globally
        return c2 * px - s2 * py, s2 * px + c2 * py

    # levers: X_Y is pin X relative to pin Y (O boom joint, D stick joint, H bucket joint)
    d_o = lk.a1 * c1, lk.a1 * s1
    b_o = rot1(lk.bx, lk.by)
    c_o = rot1(lk.cx, lk.cy)
    h_d = lk.a2 * c2, lk.a2 * s2
    e_d = rot2(lk.ex, lk.ey)
    f_d = rot2(lk.fx, lk.fy)
    g_d = rot2(lk.gx, lk.gy)
    t_h = lk.a3 * c3, lk.a3 * s3
    n_h = rot2(nxs - lk.a2, nys)
    rdx, rdy = kxs - lk.gx, kys - lk.gy  # K − G, stick frame
    ldx, ldy = nxs - kxs, nys - kys  # N − K, stick frame
    k_g = rot2(rdx, rdy)
    k_n = rot2(-ldx, -ldy)
    # x of the centres of gravity (statics._points) relative to the joint of their moment:
    # every weight is vertical; the rocker frame is at G along G→K, the link's at K along K→N
    rl = _norm(rdx, rdy)
    rc, rs = rdx / rl, rdy / rl
    ll = _norm(ldx, ldy)
    lc, ls = ldx / ll, ldy / ll
    xr_g = c2 * (rc * ms.rocker_x - rs * ms.rocker_y) - s2 * (rs * ms.rocker_x + rc * ms.rocker_y)
    xl_n = c2 * (lc * ms.link_x - ls * ms.link_y - ldx) - s2 * (ls * ms.link_x + lc * ms.link_y - ldy)
    xs_d = c2 * ms.stick_x - s2 * ms.stick_y
    xb_o = c1 * ms.boom_x - s1 * ms.boom_y
    xk_h = c3 * ms.bucket_x - s3 * ms.bucket_y
    # weights (y components, N)
    w_boom, w_stick, w_rocker, w_link = -g * ms.boom_kg, -g * ms.stick_kg, -g * ms.rocker_kg, -g * ms.link_kg
    w_bucket = -g * (ms.bucket_kg + payload_kg)
    # cylinder loads: f·u along the cylinder (A→B, C→E, F→K) plus half its weight at each pin
    d1x, d1y = lk.x0 - lk.ax + b_o[0], lk.y0 - lk.ay + b_o[1]
    d2x, d2y = d_o[0] + e_d[0] - c_o[0], d_o[1] + e_d[1] - c_o[1]
    d3x, d3y = rot2(kxs - lk.fx, kys - lk.fy)
    f1 = f[:, 0] / _norm(d1x, d1y)
    f2 = f[:, 1] / _norm(d2x, d2y)
    f3 = f[:, 2] / _norm(d3x, d3y)
    h1, h2, h3 = -g * ms.boom_cyl_kg / 2.0, -g * ms.stick_cyl_kg / 2.0, -g * ms.bucket_cyl_kg / 2.0
    brx, bry = f1 * d1x, f1 * d1y + h1  # boom_cyl_rod, on the boom at B
    sbx, sby = -f2 * d2x, -f2 * d2y + h2  # stick_cyl_base, on the boom at C
    srx, sry = f2 * d2x, f2 * d2y + h2  # stick_cyl_rod, on the stick at E
    kbx, kby = -f3 * d3x, -f3 * d3y + h3  # bucket_cyl_base, on the stick at F
    krx, kry = f3 * d3x, f3 * d3y + h3  # bucket_cyl_rod, on the rocker at K
    # R_K: rocker about G, (K − G) × (R_K + f_rod) + x_r·W_r = 0; link about N, (K − N) × R_K = x_l·W_l
    r1 = -(_cross(*k_g, krx, kry) + xr_g * w_rocker)
    r2 = xl_n * w_link
    inv = 1.0 / _cross(*k_g, *k_n)
    rkx = (r1 * k_n[0] - k_g[0] * r2) * inv
    rky = (k_n[1] * r1 - k_g[1] * r2) * inv
    rnx, rny = -rkx, w_link - rky  # link: −R_N − R_K + W_l = 0
    rgx, rgy = -rkx - krx, -rky - kry - w_rocker  # rocker: R_G + R_K + f_rod + W_r = 0
    # bucket R_H + R_N + F + W_k = 0 → R_H = H_k − F; stick R_D − R_H − R_G + loads + W_s = 0 → R_D = D_k − F
    hkx, hky = -rnx, -rny - w_bucket
    dkx = hkx + rgx - srx - kbx
    dky = hky + rgy - sry - kby - w_stick
    # stick about D: −(H − D) × (H_k − F) − (G − D) × R_G + (E − D) × f + (F − D) × f + x_s·W_s = 0
    q_s = _cross(*h_d, hkx, hky) - (-_cross(*g_d, rgx, rgy) + _cross(*e_d, srx, sry) + _cross(*f_d, kbx, kby)
                                    + xs_d * w_stick)  # = (H − D) × F
    # boom about O: −(D − O) × (D_k − F) + (B − O) × f + (C − O) × f + x_b·W_b = 0
    q_b = _cross(*d_o, dkx, dky) - (_cross(*b_o, brx, bry) + _cross(*c_o, sbx, sby) + xb_o * w_boom)  # = (D − O) × F
    (ux, uy), (vx, vy) = h_d, d_o
    inv = 1.0 / _cross(ux, uy, vx, vy)
    wfx = (q_s * vx - ux * q_b) * inv
    wfy = (vy * q_s - uy * q_b) * inv
    # bucket about H: (N − H) × R_N + (T − H) × F + Mz + x_k·W_k = 0
    mz = -(_cross(*n_h, rnx, rny) + _cross(*t_h, wfx, wfy) + xk_h * w_bucket)
    rdx_, rdy_ = dkx - wfx, dky - wfy
    cols = ((wfx, wfy, mz), (rdx_ - brx - sbx, rdy_ - bry - sby - w_boom), (rdx_, rdy_), (hkx - wfx, hky - wfy),
            (rgx, rgy), (rkx, rky), (rnx, rny), (brx, bry), (sbx, sby), (srx, sry), (kbx, kby), (krx, kry))
    for dst, src in zip(out, cols):
        for j, v in enumerate(src):
            dst[:, j] = v


# ---------------------------------------------------------------------------------------------
# The whole chain from the sensors in one pass (offline logs)


class SensorChain(NamedTuple):
    """What `chain_from_sensors` gives for N samples (NaN rows where not assemblable).

    ``q`` (N, 3) joint angles, rad; ``pose`` (N, 3) tool point x, y, m, and φ, rad; ``wrench``
    (N, 3) on the bucket by virtual work, as `wrench_from_sensors`; ``reactions`` the pin
    forces by the equilibrium of every body, as `joint_reactions`. Each column is contiguous in
    memory (Fortran order), so a column goes into a columnar file without a copy.
    """

    q: np.ndarray
    pose: np.ndarray
    wrench: np.ndarray
    reactions: JointReactionArrays


def chain_from_sensors(
    m: Machine,
    lengths: np.ndarray,
    p_cap: np.ndarray,
    p_rod: np.ndarray | None = None,
    gravity: bool = True,
    payload_kg: float | np.ndarray = 0.0,
) -> SensorChain:
    """Joint angles, pose, wrench and pin forces from stroke sensors and pressures, in one pass.

    The same results as `joint_angles`, `forward`, `wrench_from_sensors` and `joint_reactions`
    in turn, but the direction cosines come from the law of cosines and the four-bar (as in
    `wrench_from_sensors`), so the only transcendental calls are the three that form q.

    Parameters
    ----------
    m : Machine
        The machine.
    lengths : array_like, shape (N, 3)
        Ram pin-to-pin lengths, m.
    p_cap : array_like, shape (N, 3)
        Cap-side pressures, Pa (gauge).
    p_rod : array_like of shape (N, 3), optional
        Rod-side pressures, Pa; None: at tank pressure (0 gauge).
    gravity : bool
        Include the weights of the front linkage and the payload.
    payload_kg : float or array_like of shape (N,)
        Payload in the bucket, kg.

    Returns
    -------
    SensorChain
    """
    lk = m.linkage
    lengths = np.asarray(lengths, dtype=float)
    n = lengths.shape[0]
    f = ram_forces(m, p_cap, p_rod)
    q, pose, wrench = _columns(n, 3), _columns(n, 3), _columns(n, 3)
    reactions = _new_reactions(n)
    cn, sn = math.cos(lk.n_ang), math.sin(lk.n_ang)
    for sl in _chunks(n):
        ln = lengths[sl]
        c1, s1, arm1 = _cs_from_length(lk.b_rf, lk.b_rm, lk.b_off, lk.b_sgn, ln[:, 0])
        cq2, sq2, arm2 = _cs_from_length(lk.s_rf, lk.s_rm, lk.s_off, lk.s_sgn, ln[:, 1])
        kx, ky = _circle_meet(lk.fx, lk.fy, ln[:, 2], lk.gx, lk.gy, lk.rocker_m, lk.br_f)
        nx, ny = _circle_meet(lk.a2, 0.0, lk.n_r, kx, ky, lk.link_m, lk.br_n)
        # direction of H→N is q3 + n_ang: rotate back by n_ang
        ux, uy = (nx - lk.a2) / lk.n_r, ny / lk.n_r
        cq3, sq3 = ux * cn + uy * sn, uy * cn - ux * sn
        # the angles themselves, as joint_angles
        q[sl, 0] = _tri_angle(lk.b_rf, lk.b_rm, lk.b_off, lk.b_sgn, ln[:, 0], m.q_ref[0])
        q[sl, 1] = _tri_angle(lk.s_rf, lk.s_rm, lk.s_off, lk.s_sgn, ln[:, 1], m.q_ref[1])
        q[sl, 2] = _wrap_near(np.arctan2(ny, nx - lk.a2) - lk.n_ang, m.q_ref[2])
        # global directions of stick and bucket
        c2 = c1 * cq2 - s1 * sq2
        s2 = s1 * cq2 + c1 * sq2
        c3 = c2 * cq3 - s2 * sq3
        s3 = s2 * cq3 + c2 * sq3
        # Hemami eq. (5)–(7)
        pose[sl, 0] = lk.x0 + (lk.a1 * c1 + (lk.a2 * c2 + lk.a3 * c3))
        pose[sl, 1] = lk.y0 + (lk.a1 * s1 + (lk.a2 * s2 + lk.a3 * s3))
        pose[sl, 2] = q[sl, 0] + q[sl, 1] + q[sl, 2]
        pay = _take(payload_kg, sl)
        _core(m, c1, s1, cq2, sq2, cq3, sq3, arm1, arm2, kx, ky, nx, ny, f[sl], gravity, pay, wrench[sl])
        _reactions(m, c1, s1, c2, s2, c3, s3, kx, ky, nx, ny, f[sl], gravity, pay, [a[sl] for a in reactions])
    return SensorChain(q, pose, wrench, reactions)
