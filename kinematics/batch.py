"""Vectorised twins of the tick-path chain, for offline logs (N samples at once).

stroke sensors → joint angles → moment arms, Jacobian, gravity → wrench on the bucket, the same
equations as `geometry` and `statics` (tested equal to them), written on numpy arrays of shape
(N,) per quantity. Inputs of shape (N, 3) are ordered boom, stick, bucket. Lengths that the
linkage cannot assemble give NaN rows, never an exception.
"""

from __future__ import annotations

import math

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
