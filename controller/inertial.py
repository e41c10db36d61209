"""Joint rates and accelerations measured by the link IMUs (the arithmetic the observers need).

The IMUs (`controller.types.IMU_NAMES`: boom, stick, the bucket linkage's rocker) sit at known
points r of their bodies (body frames: the D-H frames of boom and stick; the rocker's at its
pivot G with x towards the linkage pin, as `kinematics.machine.MassModel` uses), their axes
turned by a nominal ``angle_rad`` from the body's. Planar rigid-body kinematics (the chain
`sim.imu` simulates) give each sensor's reading, in its own axes, as

    R(δ) f = R(−θ) a_o + α r⊥ − ω² r + g (sin θ, cos θ)        f = a − g, g = (0, −g)

with θ, ω, α the body's absolute angle, rate and angular acceleration, a_o the acceleration of
the body frame's origin (zero for the boom, the boom tip's for the stick, the rocker pivot's for
the rocker) and δ the mounting angle. So α, the quantity the inertia term needs and the strokes
cannot give, is one projection of a measured vector:

    α = (R(δ) f − R(−θ) a_o − g (sin θ, cos θ) + ω² r) · r⊥ / |r|²

Joint accelerations follow along the chain: q̈1 = α_boom, q̈2 = α_stick − q̈1, q̈3 =
(α_rocker − α_stick − ψ″ q̇3²) / ψ′ (`kinematics.geometry.rocker_terms`). The origins'
accelerations a_o use the earlier links' α as measured this tick, not the observers' prior:
the stick's origin is a1 ≈ 6 m out along the boom, so a prior 10 ms old, off by 0.05 rad/s²,
would put 0.3 m/s² into the stick's reading (0.2 rad/s² of its α); the raw boom reading is off
by its noise alone (≈ 0.01 rad/s²). Where an earlier link's reading is missing, the prior
stands in. A mounting angle or bias the
controller does not know makes a slowly varying offset in these accelerations; the observers
carry a bias state for it (`controller.motion`), held observable by the strokes.

θ comes from the strokes (an error of 10⁻³ rad turns g into 0.01 m/s², 0.003 rad/s² of α at
3 m), ω from the gyros. Joint rates: q̇1 = ω_boom, q̇2 = ω_stick − ω_boom, q̇3 = (ω_rocker −
ω_stick) / ψ′.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from kinematics.fused import PoseTerms
from kinematics.geometry import default_x_m, rocker_terms
from kinematics.machine import Machine
from kinematics.statics import G_ACC

from .types import IMU_NAMES, Triple

_NAN = math.nan
_TABLE_POINTS = 2001

Mount = tuple[float, float, float]  # x, y in the body frame (m), axes' angle to the body's (rad)


@dataclass(frozen=True, slots=True)
class ImuGeometry:
    """Where the link IMUs sit (frozen; the rocker's ψ and ψ″ tabulated once over q3).

    Parameters
    ----------
    machine : kinematics.Machine
    imu_mounts : tuple of 3 (x_m, y_m, angle_rad) or None
        Per IMU (`IMU_NAMES`), its position in its body frame and the nominal angle of its axes;
        None: mid-link on the body's x axis, axes along the body's
        (`kinematics.geometry.default_x_m`, the simulator's default mounting).
    """

    machine: Machine
    imu_mounts: tuple[Mount, Mount, Mount] | None = None
    # derived once: link constants and the ψ, ψ″ tables
    _a1: float = field(init=False, repr=False, compare=False, default=0.0)
    _g: tuple[float, float] = field(init=False, repr=False, compare=False, default=(0.0, 0.0))
    _q3_lo: float = field(init=False, repr=False, compare=False, default=0.0)
    _q3_step: float = field(init=False, repr=False, compare=False, default=1.0)
    _psi: tuple[float, ...] = field(init=False, repr=False, compare=False, default=())
    _psi2: tuple[float, ...] = field(init=False, repr=False, compare=False, default=())
    _rot: tuple[tuple[float, float], ...] = field(init=False, repr=False, compare=False, default=())

    def __post_init__(self) -> None:
        lk = self.machine.linkage
        mounts = self.imu_mounts
        if mounts is None:
            mounts = tuple((default_x_m(lk, name), 0.0, 0.0) for name in IMU_NAMES)
        if not (isinstance(mounts, tuple) and len(mounts) == 3 and all(
                isinstance(mt, tuple) and len(mt) == 3 and all(
                    isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in mt)
                for mt in mounts)):
            raise ValueError(f"imu_mounts: expected None or 3 (x_m, y_m, angle_rad) of finite numbers, got {mounts!r}")
        for name, (x, y, _) in zip(IMU_NAMES, mounts):
            if x * x + y * y < 0.01:
                raise ValueError(f"imu_mounts: the {name} IMU is within 0.1 m of its body's origin, where α is not observable")
        object.__setattr__(self, "imu_mounts", tuple(tuple(float(v) for v in mt) for mt in mounts))
        object.__setattr__(self, "_rot", tuple((math.cos(a), math.sin(a)) for _, _, a in mounts))
        object.__setattr__(self, "_a1", lk.a1)
        object.__setattr__(self, "_g", (lk.gx, lk.gy))
        lo, hi = self.machine.q_min[2] - 0.1, self.machine.q_max[2] + 0.1
        step = (hi - lo) / (_TABLE_POINTS - 1)
        psi, psi2 = [], []
        for k in range(_TABLE_POINTS):
            r = rocker_terms(lk, lo + k * step)
            psi.append(r.psi_rad)
            psi2.append(r.rate_dq3)
        object.__setattr__(self, "_q3_lo", lo)
        object.__setattr__(self, "_q3_step", step)
        object.__setattr__(self, "_psi", tuple(psi))
        object.__setattr__(self, "_psi2", tuple(psi2))

    def rocker(self, q3: float) -> tuple[float, float]:
        """(ψ, ψ″) at ``q3`` by linear interpolation of the tables (NaN outside them)."""
        u = (q3 - self._q3_lo) / self._q3_step
        if not 0.0 <= u < _TABLE_POINTS - 1:
            return _NAN, _NAN
        i = int(u)
        t = u - i
        p, p2 = self._psi, self._psi2
        return p[i] + t * (p[i + 1] - p[i]), p2[i] + t * (p2[i + 1] - p2[i])


def joint_rates(terms: PoseTerms, w: Triple) -> Triple:
    """Joint rates from the links' absolute rates ``w`` (boom, stick, rocker), rad/s (NaN where a
    needed rate is NaN)."""
    return (w[0], w[1] - w[0], (w[2] - w[1]) / terms.rocker_rate)


def _alpha(fx: float, fy: float, rot: tuple[float, float], rx: float, ry: float, aox: float, aoy: float,
           c: float, s: float, w: float) -> tuple[float, float]:
    """(α, ρ) of a body from its IMU's specific force (fx, fy) in the sensor axes: α the module
    docstring's projection on r⊥, ρ the parity residual on r (m/s²); (aox, aoy) the origin's
    acceleration in the body frame, (c, s) the body's absolute cos θ, sin θ, w its rate."""
    cd, sd = rot
    ux = cd * fx - sd * fy - aox - G_ACC * s + w * w * rx
    uy = sd * fx + cd * fy - aoy - G_ACC * c + w * w * ry
    r2 = rx * rx + ry * ry
    return (-ry * ux + rx * uy) / r2, (rx * ux + ry * uy) / math.sqrt(r2)


def imu_accelerations(
    geom: ImuGeometry, terms: PoseTerms, q3: float, w: Triple, fx: Triple, fy: Triple, qd: Triple, qdd_prior: Triple
) -> tuple[Triple, Triple]:
    """``(q̈, ρ)``: the joint accelerations measured by the IMUs, rad/s² (module docstring), and
    each IMU's parity residual ρ, m/s² — the specific force along its radius r that the rigid
    body does not explain, (R(δ) f − R(−θ) a_o − g (sin θ, cos θ) + ω² r) · r / |r|, zero for a
    healthy sensor but for its noise, its mounting error (≈ g δ) and the model's; NaN where a
    needed reading is NaN.

    Parameters
    ----------
    geom : ImuGeometry
    terms : PoseTerms
        The pose record (cos/sin of the link angles, ψ′).
    q3 : float
        Bucket joint angle, rad (for ψ, ψ″).
    w, fx, fy : tuple of 3 float
        The IMUs' rates and specific forces (boom, stick, rocker).
    qd : tuple of 3 float
        Joint rates for the centripetal terms (the gyros'), rad/s.
    qdd_prior : tuple of 3 float
        The observers' q̈ before this tick's update, rad/s² (where an earlier link's reading is
        missing).
    """
    (bx, by, _), (sx, sy, _), (kx, ky, _) = geom.imu_mounts  # type: ignore[misc]
    rb, rs, rk = geom._rot
    c1, s1, c12, s12 = terms.c1, terms.s1, terms.c12, terms.s12
    w1, w2, w3 = w
    a_boom, p_boom = _alpha(fx[0], fy[0], rb, bx, by, 0.0, 0.0, c1, s1, w1)
    # the stick's origin (boom tip, a1 along the boom's x) accelerates, in the boom frame, by
    # a1 (−ω1², α1); turned into the stick frame by −q2
    a1 = geom._a1
    qdd1 = a_boom if a_boom == a_boom else qdd_prior[0]
    c2 = c12 * c1 + s12 * s1
    s2 = s12 * c1 - c12 * s1
    ox, oy = -a1 * w1 * w1, a1 * qdd1
    aox, aoy = c2 * ox + s2 * oy, -s2 * ox + c2 * oy
    a_stick, p_stick = _alpha(fx[1], fy[1], rs, sx, sy, aox, aoy, c12, s12, w2)
    # the joint's acceleration relative to the boom: against the same boom α its origin used
    # the rocker pivot G on the stick: a_G = a_O2 + α2 G⊥ − ω2² G (stick frame), turned by −ψ
    psi, psi2 = geom.rocker(q3)
    gx, gy = geom._g
    al2 = a_stick if a_stick == a_stick else qdd1 + qdd_prior[1]
    agx = aox - al2 * gy - w2 * w2 * gx
    agy = aoy + al2 * gx - w2 * w2 * gy
    cp, sp = math.cos(psi), math.sin(psi)
    ck, sk = c12 * cp - s12 * sp, s12 * cp + c12 * sp  # the rocker's absolute angle θ2 + ψ
    a_rocker, p_rocker = _alpha(fx[2], fy[2], rk, kx, ky, cp * agx + sp * agy, -sp * agx + cp * agy, ck, sk, w3)
    qd3 = qd[2]
    return (a_boom, a_stick - qdd1, (a_rocker - al2 - psi2 * qd3 * qd3) / terms.rocker_rate), (p_boom, p_stick, p_rocker)


__all__ = ["ImuGeometry", "imu_accelerations", "joint_rates"]
