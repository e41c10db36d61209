"""Kalman filter of the wrench on the bucket from validated ram forces.

Model (random walk; the caller owns the state: docs/architecture.md, the shape of a block)::

    x = F_ext = (Fx, Fy, Mz)            N, N, N·m, the wrench the soil applies to the bucket
    x_{k+1} = x_k + w_k,   w_k ~ N(0, Q),  Q = diag(q_F², q_F², q_M²)·Δt
    z_i = b_i + (M(q) q̈ + C(q, q̇) q̇)_i = (Jᵀ F)_i + v_i,   b_i = g_i(q) − f_i·dL_i/dq_i
                                                          (Hemami eq. 26–29; seed 000 §2.3)

i.e. the joint torque balance of the arm, M q̈ + C q̇ + g = diag(dL/dq) f + Jᵀ F, solved for the
part the soil applies. Hemami and seed 000 use its quasi-static form (b_i alone); a digging
arm rings at 1–2 Hz (the position loops amplify the soil's force fluctuations near their phase
crossover, see `controller.servo`), its inertia term is of the order of 10–25 % of the digging
force, and the quasi-static estimate carries all of it as error. q̇ and q̈ come from
per-joint steady-state Kalman observers on the stroke-derived angles (`controller.motion`),
M and C from the machine's inertia model (`kinematics.dynamics`), the bucket's contents the
caller's estimate from the cut, then the weighed payload (see below; ``dynamics=False`` gives
the quasi-static filter). What the inertia term leaves is mostly the accelerations the
observers cannot follow from 0.2 mm stroke readings. Where link IMUs are fitted, the observers
take their rates and accelerations too (`controller.inertial`, `controller.motion`): while all
three joints have them, R uses ``dynamics_torque_imu_nm`` instead of ``dynamics_torque_nm``,
and a joint whose IMU is missing falls back to its stroke that tick. `bench/estimator.py`
measures the filters on closed-loop digs (the README's figures table has the last run).

IMU checks beyond `controller.sensing`'s (a stuck, drifting or offset IMU inside its range and
the observers' innovation gates feeds a wrong q̈ into the inertia term; each is reported as
``<body>.imu: implausible``, an IMU fault that does not stop the machine):

* parity: the accelerometer measures two components and the inertia term needs one; the other,
  along the sensor's radius, is fixed by the rigid body (gravity, ω² r, the origin's
  acceleration: `controller.inertial.imu_accelerations`' ρ). Low-passed over
  ``imu_parity_time_s``, ρ of healthy IMUs stays below 0.5 m/s² on clean digs (the unknown
  mounting angles included); beyond ``imu_parity_m_s2`` the first IMU of the chain over half
  the limit is blamed (a link's ρ carries the errors chained into its origin's acceleration),
  and the IMU (its rate too, as `controller.sensing` takes a failed IMU out whole) and the
  accelerations chained from it are not used until ρ̄ falls below half (measured, a
  +4.3 m/s³ drift on the stick's accelerometer, loam_mismatch seed 2: 12.6 % of rating
  unchecked, 3.0 % refused, 3.5 % with its rate kept; 2.0 % clean);
* gyro bias: a joint whose rate-bias estimate leaves ±``gyro_bias_limit_rad_s`` (1.7 °/s,
  ≈ 9σ of the turn-on bias a factory-calibrated part leaves; clean digs stay below 0.01 rad/s)
  has a drifting gyro; its link's IMU is not used again (its bias is then held; measured on a
  slow drift, −0.09 rad/s², the run without the boom IMU is no better than the one with the
  drift, 5.5 % against 4.6 % of rating, 2.0 % clean; a faster drift opens the gate first).

The carry check (the one analytic redundancy the pressures have): while the bucket digs, the
wrench's three components and the three ram forces determine each other, so a transducer's
offset or slow drift within the physically possible pressures is a soil force to every check
on these signals. Carried clear of the soil, the wrench is the contents' weight (0, −m g,
Mz): the mean F̂x of the carry (from `WEIGH_SETTLE_S` on, judged once it holds another
`WEIGH_SETTLE_S` of samples) beyond ``carry_force_limit_frac``
of the bucket cylinder's force at the working pressure (5.9 kN on the default machine, 5× the
largest |mean F̂x| of 17 clean carries on the shipped soils, 1.2 kN) is reported as
``pressures: implausible`` — a pressure-sensor fault, the supervisor's stop. A boom
transducer's offset is not among what it finds: in the carry the boom's torque maps into Fy,
which the unknown payload takes up; only a payload no bucket can hold gives it away — below
``payload_range_kg_per_m3[0]`` or above ``[1]`` per m³ of heaped capacity (−450 and
2700 kg/m³: the weighing's error on an empty bucket is ≈ 0.2 t, and no loose soil is as dense as
2.7 t/m³; clean digs weigh 350–1750 kg in a 1.19 m³ bucket), also ``pressures: implausible``.

The measurement model is linear in the state with H row i = (J0i, J1i, 1) at the current pose
(it changes every tick: filterpy's procedural `predict`/`update`). A random walk rather than a
constant-velocity model: digging forces are a broadband process (chip failures, τ ≈ 0.2 s) with
no usable rate to extrapolate, and three states keep the update cheap.

Measurement noise (diagonal: each b_i depends on one cylinder's two transducers only)::

    σ_f,i² = (A_cap,i σ_p)² + (A_rod,i σ_p)²                 σ_p = 0.5 % of 40 MPa = 200 kPa
    R_ii   = (dL_i/dq_i)² σ_f,i² + σ_dyn,i²

σ_dyn is what the inertia term leaves: the error of M q̈ from observed rather than true
accelerations (the observers lag and smooth a q̈ that is broadband), and the inertia the model
leaves out (rocker, link, cylinders). Defaults (3.0, 1.5, 0.5) kN·m for boom, stick, bucket:
I ≈ 6·10⁴ kg·m² about the boom joint at a q̈ error of ≈ 0.05 rad/s², ≈ 4·10³ kg·m² about the
stick joint at 0.3 rad/s², ≈ 500 kg·m² about the bucket joint at 1 rad/s².

Observability (Hemami; seed 000 §2.3 cases):

* three cylinders valid — the full wrench;
* two valid — add the pseudo-measurement Mz = 0 (σ_Mz,pseudo): the force is estimated as if
  applied at the tool point;
* one valid — add Mz = 0 and "the force lies along the known direction u" as
  u × F = −u_y Fx + u_x Fy = 0 (σ_⊥,pseudo), u at ``digging_angle_rad`` from the path tangent
  the caller passes (seed 000 case a: the bucket cylinder alone);
* none, or the pose unknown — predict only; the covariance grows by Q each tick.

Payload: while the caller says the bucket is carried clear of the soil, the wrench is the
payload's weight (its CoG is at the bucket's, so Mz ≠ 0 but Fy = −m·g); the weighed payload is
the mean of −Fy/g over the n ticks of the carry so far, m ← m + (−Fy/g − m)/n — a low-pass
of τ_payload once the carry lasts longer, n held at τ_payload/Δt — and held otherwise. It owes
nothing to a prior: a carry of a second weighs with every tick of it. Fy is taken against the
empty bucket's, the mean F̂y over the ticks the caller says the bucket is empty and clear of
the soil (``empty``: the approach to the cut), as on-board weighing systems zero on the empty
bucket: what the pressures' zero offsets and the model's residual errors put into F̂y there is
much what they put into it while carrying (``payload_error_frac_fs`` of `bench/estimator.py`). Its σ is the filter's
own σ of Fy over g (errors of Fy are correlated from tick to tick, so averaging does not
shrink it).

The bucket's contents move with the bucket, so they belong in the inertia term: M and C are
those of the bucket plus ``contents_kg``, the caller's estimate from the cut so far
(`controller.fill`), until the carried bucket has been weighed for `WEIGH_SETTLE_S`; from then
on the weighed payload.

Two update back ends, selected by ``EstimatorConfig.backend``:

* ``"filterpy"`` — `filterpy.kalman.predict` / `update` (numpy; the Joseph form inside);
* ``"scalar"``  — the same filter on plain floats: with diagonal R the batch update equals
  sequential scalar updates, each in Joseph form P ← (I − k h)P(I − k h)ᵀ + k r kᵀ (expanded
  for the rank-one update as P − k aᵀ − a kᵀ + s k kᵀ, a = P hᵀ, on the six unique entries of
  the symmetric P), and the sum of the scalar y²/s equals the batch NIS yᵀS⁻¹y. Tested against
  the filterpy back end to 1e-9; `bench/controller.py` times both in one run.
"""

from __future__ import annotations

import math
from math import isfinite
import numbers
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from kinematics.dynamics import Inertia, inertial_torques
from kinematics.friction import CylinderFriction
from kinematics.fused import PoseTerms, pose_terms
from kinematics.machine import Machine
from kinematics.statics import G_ACC, digging_force

from . import motion as _motion
from .inertial import imu_accelerations, joint_rates
from .motion import MotionConfig, MotionState
from .sensing import SensedSample
from .types import IMU_NAMES, BoolTriple, Reason, Triple, finite3, record

_BACKENDS = ("filterpy", "scalar")
_EYE3 = np.eye(3)
_NAN = math.nan
# |b_i| beyond this, N·m, is not a reading (the largest machines stay below 10⁷ N·m)
_B_MAX_NM = 1e9
_NO_ROWS: tuple = ((), (), (), (False, False, False), ())
#: the carried bucket's weighed payload replaces the cut's estimate in the inertia term after this, s
WEIGH_SETTLE_S = 0.25
#: the tare starts this long after the filter's start (its prior has gone), s
TARE_SETTLE_S = 0.3
#: a link IMU whose joint rate stays out of its innovation gate this many ticks is reported
GATE_TICKS = 3
_IMPLAUSIBLE = tuple(Reason(f"{n}.imu", "implausible", f"its rate left the {j} joint's innovation gate for {GATE_TICKS} ticks")
                     for n, j in zip(IMU_NAMES, ("boom", "stick", "bucket")))
_NON_FINITE = Reason("estimator", "non_finite", "update dropped, prediction kept")


@dataclass(frozen=True, slots=True)
class EstimatorConfig:
    """Design of the wrench filter (frozen; validated once).

    Parameters
    ----------
    machine : kinematics.Machine
    sample_period_s : float
        Δt between `step` calls, s.
    force_rate_noise_n_per_sqrt_s : float
        q_F, random-walk intensity of Fx and Fy, N/√s.
    moment_rate_noise_nm_per_sqrt_s : float
        q_M, random-walk intensity of Mz, N·m/√s.
    pressure_noise_pa : float
        σ_p of one transducer, Pa (0.5 % of 40 MPa).
    dynamics_torque_nm : tuple of 3 float
        σ_dyn per joint, N·m (model mismatch, see the module docstring).
    pseudo_moment_sigma_nm : float
        σ of the pseudo-measurement Mz = 0, N·m.
    pseudo_perp_sigma_n : float
        σ of the pseudo-measurement u × F = 0, N.
    digging_angle_rad : float
        Assumed angle γ of the digging force to the path tangent when only one cylinder is
        valid, rad (seed 000 eq. 19–25 convention of `kinematics.digging_force`).
    initial_sigma_n : float
        Prior σ of Fx and Fy, N; the prior mean is zero.
    initial_sigma_nm : float
        Prior σ of Mz, N·m; the prior mean is zero.
    payload_time_constant_s : float
        τ_payload, the longest memory of the weighing, s (module docstring).
    gravity : bool
        Subtract the linkage's gravity torques (`kinematics.gravity_torques`).
    dynamics : bool
        Add the arm's inertia torques M q̈ + C q̇ (observed rates; see the module docstring).
    jerk_density : tuple of 3 float
        q_j per joint of the joint-rate observers, rad/s³/√Hz (`controller.motion.MotionConfig`).
    rate_jerk_density : tuple of 3 float
        q_j per joint while the link gyros are used, rad/s³/√Hz (`controller.motion.MotionConfig`).
    dynamics_torque_imu_nm : tuple of 3 float
        σ_dyn per joint, N·m, while all three joint rates come from the link gyros (their q̈ is
        far better than the strokes'; see the module docstring).
    imu_mounts : tuple of 3 (x_m, y_m, angle_rad) or None
        Where the link IMUs sit on their bodies (`controller.inertial.ImuGeometry`; None:
        mid-link, axes along the body's).
    backend : str
        ``"scalar"`` (the default: plain floats, the tick's) or ``"filterpy"``.
    imu_parity_m_s2 : float
        An IMU whose parity residual ρ (`controller.inertial.imu_accelerations`: the specific
        force along its radius that the rigid body does not explain), low-passed over
        ``imu_parity_time_s``, exceeds this is refused, m/s² (module docstring, IMU checks).
    imu_parity_time_s : float
        Time constant of that low-pass, s.
    gyro_bias_limit_rad_s : float
        A joint's gyro-rate bias estimate beyond this refuses its link's IMU, rad/s.
    carry_force_limit_frac : float
        The carry check's limit on |mean F̂x| while the bucket is carried clear of the soil, as
        a fraction of the bucket cylinder's force at the working pressure (module docstring).
    payload_range_kg_per_m3 : tuple of 2 float
        The carry check's plausible weighed payload per m³ of the bucket's heaped capacity,
        (lowest, highest), kg/m³ (module docstring).
    friction : tuple of 3 kinematics.friction.CylinderFriction, optional
        Seal friction per cylinder, identified by a calibration (`controller.calibration`): the
        force reaching the linkage is the pressures' f less F(L̇), L̇ = (dL/dq) q̇ from the
        joint-rate observers. None (the default) assumes frictionless rams.
    """

    machine: Machine
    sample_period_s: float = 0.01
    force_rate_noise_n_per_sqrt_s: float = 50e3
    moment_rate_noise_nm_per_sqrt_s: float = 50e3
    pressure_noise_pa: float = 0.005 * 40e6
    dynamics_torque_nm: Triple = (3000.0, 1500.0, 500.0)
    pseudo_moment_sigma_nm: float = 500.0
    pseudo_perp_sigma_n: float = 500.0
    digging_angle_rad: float = 0.0
    initial_sigma_n: float = 300e3
    initial_sigma_nm: float = 300e3
    payload_time_constant_s: float = 2.0
    gravity: bool = True
    dynamics: bool = True
    jerk_density: Triple = (0.5, 2.0, 2.0)
    rate_jerk_density: Triple = (20.0, 50.0, 50.0)
    dynamics_torque_imu_nm: Triple = (1000.0, 500.0, 200.0)
    imu_mounts: tuple | None = None
    backend: str = "scalar"
    friction: tuple[CylinderFriction, CylinderFriction, CylinderFriction] | None = None
    imu_parity_m_s2: float = 1.5
    imu_parity_time_s: float = 0.05
    gyro_bias_limit_rad_s: float = 0.03
    carry_force_limit_frac: float = 0.015
    payload_range_kg_per_m3: tuple[float, float] = (-450.0, 2700.0)
    # derived once in __post_init__: the inertia model and the joint-rate observers
    inertia: Inertia = field(init=False, repr=False, compare=False)
    motion: MotionConfig = field(init=False, repr=False, compare=False)
    #: ``pose_terms(q1, q2, q3)``: the machine's pose-record kernel (`kinematics.fused.pose_terms`)
    pose_terms: Callable[[float, float, float], PoseTerms] = field(init=False, repr=False, compare=False)
    _dyn_sq: Triple = field(init=False, repr=False, compare=False, default=(0.0, 0.0, 0.0))
    _dyn_imu_sq: Triple = field(init=False, repr=False, compare=False, default=(0.0, 0.0, 0.0))
    _weighed_ticks: int = field(init=False, repr=False, compare=False, default=0)
    _memory_ticks: int = field(init=False, repr=False, compare=False, default=1)
    _settle_ticks: int = field(init=False, repr=False, compare=False, default=0)
    # the IMU parity check: low-pass gain per tick, refuse above, clear below (half the limit)
    _parity: tuple[float, float, float] = field(init=False, repr=False, compare=False, default=(0.0, 0.0, 0.0))
    # the carry check's limits: |mean F̂x|, N; the weighed payload (lowest, highest), kg
    _carry_fx_n: float = field(init=False, repr=False, compare=False, default=0.0)
    _payload_range_kg: tuple[float, float] = field(init=False, repr=False, compare=False, default=(0.0, 0.0))
    # derived once in __post_init__ (tick path): σ_f per ram, N, and the diagonal of Q
    _sigma_f_n: Triple = field(init=False, repr=False, compare=False, default=(0.0, 0.0, 0.0))
    _q_diag: Triple = field(init=False, repr=False, compare=False, default=(0.0, 0.0, 0.0))

    def __post_init__(self) -> None:
        if not isinstance(self.machine, Machine):
            raise ValueError(f"machine: expected a kinematics.Machine, got {type(self.machine).__name__}")
        for name in ("gravity", "dynamics"):
            # a truthy string ("False", "no") would switch the term on without a word
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: must be True or False, got {getattr(self, name)!r}")
        for name in (
            "sample_period_s",
            "force_rate_noise_n_per_sqrt_s",
            "moment_rate_noise_nm_per_sqrt_s",
            "pseudo_moment_sigma_nm",
            "pseudo_perp_sigma_n",
            "initial_sigma_n",
            "initial_sigma_nm",
            "payload_time_constant_s",
            "imu_parity_m_s2",
            "imu_parity_time_s",
            "gyro_bias_limit_rad_s",
            "carry_force_limit_frac",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name}: must be a finite number > 0, got {v!r}")
        v = self.pressure_noise_pa
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ValueError(f"pressure_noise_pa: must be a finite number ≥ 0, got {v!r}")
        d = self.dynamics_torque_nm
        if not _is_triple(d) or not all(x >= 0 for x in d):
            raise ValueError(f"dynamics_torque_nm: expected 3 finite numbers ≥ 0, got {d!r}")
        v = self.digging_angle_rad
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"digging_angle_rad: must be finite, got {v!r}")
        for name in ("jerk_density", "rate_jerk_density"):
            if not _is_triple(getattr(self, name)) or not all(x > 0 for x in getattr(self, name)):
                raise ValueError(f"{name}: expected 3 finite numbers > 0, got {getattr(self, name)!r}")
        pr = self.payload_range_kg_per_m3
        if not (isinstance(pr, tuple) and len(pr) == 2 and all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in pr) and pr[0] < pr[1]):
            raise ValueError(f"payload_range_kg_per_m3: expected (lowest, highest) finite numbers, lowest < highest, got {pr!r}")
        di = self.dynamics_torque_imu_nm
        if not _is_triple(di) or not all(x >= 0 for x in di):
            raise ValueError(f"dynamics_torque_imu_nm: expected 3 finite numbers ≥ 0, got {di!r}")
        if self.backend not in _BACKENDS:
            raise ValueError(f"backend: must be one of {_BACKENDS}, got {self.backend!r}")
        fr = self.friction
        if fr is not None:
            if not (isinstance(fr, tuple) and len(fr) == 3 and all(isinstance(f, CylinderFriction) for f in fr)):
                raise ValueError(f"friction: expected None or 3 CylinderFriction (boom, stick, bucket), got {fr!r}")
            if all(f.is_zero for f in fr):
                object.__setattr__(self, "friction", None)
        if self.pressure_noise_pa == 0 and min(d) == 0:
            raise ValueError("pressure_noise_pa, dynamics_torque_nm: R would be singular (all zero)")
        c = self.machine.cylinders
        sp = self.pressure_noise_pa
        object.__setattr__(self, "_sigma_f_n", tuple(sp * math.hypot(ci.cap_area_m2, ci.rod_area_m2) for ci in c))
        dt = self.sample_period_s
        qf, qm = self.force_rate_noise_n_per_sqrt_s**2 * dt, self.moment_rate_noise_nm_per_sqrt_s**2 * dt
        object.__setattr__(self, "_q_diag", (qf, qf, qm))
        object.__setattr__(self, "inertia", Inertia.of(self.machine))
        object.__setattr__(self, "pose_terms", pose_terms(self.machine))
        object.__setattr__(self, "_dyn_sq", tuple(v * v for v in d))
        object.__setattr__(self, "_dyn_imu_sq", tuple(v * v for v in di))
        object.__setattr__(self, "_weighed_ticks", max(1, round(WEIGH_SETTLE_S / dt)))
        object.__setattr__(self, "_memory_ticks", max(1, round(self.payload_time_constant_s / dt)))
        object.__setattr__(self, "_settle_ticks", round(TARE_SETTLE_S / dt))
        object.__setattr__(self, "_carry_fx_n", self.carry_force_limit_frac * self.machine.working_pressure_pa
                           * self.machine.cylinders[2].cap_area_m2)
        object.__setattr__(self, "_payload_range_kg", tuple(v * self.machine.bucket_capacity_m3 for v in pr))
        object.__setattr__(self, "_parity", (-math.expm1(-dt / self.imu_parity_time_s), self.imu_parity_m_s2,
                                             0.5 * self.imu_parity_m_s2))
        object.__setattr__(self, "motion", MotionConfig(
            self.machine, dt, jerk_density=tuple(self.jerk_density), rate_jerk_density=tuple(self.rate_jerk_density),
            imu_mounts=self.imu_mounts))

    def force_sigma_n(self) -> Triple:
        """σ_f per ram, N: σ_f² = (A_cap σ_p)² + (A_rod σ_p)²."""
        return self._sigma_f_n


class EstimatorState(NamedTuple):
    """Filter state between ticks: mean, covariance (row-major 3×3), payload, tick count, the
    joint-rate observers, the ticks the bucket has been carried, the payload's σ, the
    empty bucket's Fy (the weighing's tare, N) with the ticks it is the mean of, and the link
    IMUs' low-passed parity residuals (m/s²) with which of them the parity check refuses, and
    the mean F̂x of the carry (N)."""

    x: Triple
    P: tuple[float, float, float, float, float, float, float, float, float]
    payload_kg: float
    ticks: int
    motion: MotionState = MotionState()
    carried_ticks: int = 0
    payload_sigma_kg: float = math.nan
    tare_n: float = 0.0
    tare_ticks: int = 0
    imu_parity: Triple = (0.0, 0.0, 0.0)
    imu_refused: BoolTriple = (False, False, False)
    carry_fx_n: float = 0.0


class ForceEstimate(NamedTuple):
    """Output of one `step`.

    Attributes
    ----------
    wrench : tuple of 3 float
        (Fx, Fy, Mz) on the bucket at the tool point, N, N, N·m.
    covariance : tuple of 3 tuples of 3 float
        Its covariance (N², N²·m, N²·m²).
    digging_force_n : float
        P = |(Fx, Fy)|, N (seed 000 eq. 19–25).
    digging_angle_rad : float
        γ of the digging force −(Fx, Fy) to the path tangent, rad.
    nis : float
        Normalised innovation squared yᵀS⁻¹y over all rows used (pseudo-measurements
        included); NaN when no update was made.
    nis_dof : int
        Its degrees of freedom (the number of rows), 0 when predict-only.
    used : tuple of 3 bool
        Which cylinders' measurements entered the update.
    pseudo : tuple of str
        Pseudo-measurements applied: ``"Mz=0"``, ``"u×F=0"``.
    payload_kg : float
        Low-passed payload estimate, kg.
    reason : Reason or None
        Why the update was dropped (``estimator: non_finite``), or a link IMU the joint-rate
        observers have refused for `GATE_TICKS` ticks (``<body>.imu: implausible``); None
        normally.
    payload_sigma_kg : float
        σ of ``payload_kg``, kg (NaN before the bucket was first carried).
    """

    wrench: Triple
    covariance: tuple[Triple, Triple, Triple]
    digging_force_n: float
    digging_angle_rad: float
    nis: float
    nis_dof: int
    used: BoolTriple
    pseudo: tuple[str, ...]
    payload_kg: float
    reason: Reason | None = None
    payload_sigma_kg: float = math.nan


def _is_triple(v: object) -> bool:
    """Three finite real numbers (not bools) in a tuple, list or 1-d array."""
    return (
        (isinstance(v, (tuple, list)) or (isinstance(v, np.ndarray) and v.ndim == 1))
        and len(v) == 3
        and all(isinstance(x, numbers.Real) and not isinstance(x, (bool, np.bool_)) and math.isfinite(x) for x in v)
    )


def init(config: EstimatorConfig) -> EstimatorState:
    """The prior: zero wrench, covariance diag(σ0_F², σ0_F², σ0_M²)."""
    sf, sm = config.initial_sigma_n**2, config.initial_sigma_nm**2
    return EstimatorState((0.0, 0.0, 0.0), (sf, 0.0, 0.0, 0.0, sf, 0.0, 0.0, 0.0, sm), 0.0, 0)


def _rows(
    config: EstimatorConfig, forces: Triple, terms: PoseTerms, tangent_rad: float, inertial: Triple, qd: Triple,
    dyn: Triple,
) -> tuple[list[tuple[float, float, float]], list[float], list[float], list[bool], list[str]]:
    """Measurement rows (h, z, r) for this tick from the pose record ``terms``
    (`kinematics.fused.PoseTerms`) and the observed joint rates ``qd`` (friction); empty when
    nothing is usable."""
    j00, j01, j02, j10, j11, j12 = terms.j00, terms.j01, terms.j02, terms.j10, terms.j11, terms.j12
    arms = (terms.arm1_m, terms.arm2_m, terms.arm3_m)
    fr = config.friction
    if fr is not None:
        # the linkage receives the pressures' force less the seal friction F(L̇)
        forces = (forces[0] - fr[0].force_n(arms[0] * qd[0]), forces[1] - fr[1].force_n(arms[1] * qd[1]),
                  forces[2] - fr[2].force_n(arms[2] * qd[2]))
    grav = (terms.grav1_nm, terms.grav2_nm, terms.grav3_nm) if config.gravity else (0.0, 0.0, 0.0)
    h_all = ((j00, j10, 1.0), (j01, j11, 1.0), (j02, j12, 1.0))
    sf = config._sigma_f_n
    hs: list[tuple[float, float, float]] = []
    zs: list[float] = []
    rs: list[float] = []
    used = [False, False, False]
    for i in range(3):
        # b_i = g_i − f_i dL_i/dq_i (Hemami eq. 26–29), plus the inertia term
        arm = arms[i]
        bi = grav[i] - forces[i] * arm + inertial[i]
        if not (abs(bi) <= _B_MAX_NM):  # NaN, ±inf and absurd values are left out
            continue
        # σ_b = |dL/dq|·σ_f ; R_ii = σ_b² + σ_dyn²
        r = (arm * sf[i]) ** 2 + dyn[i]
        if not (r > 0.0 and r < math.inf):
            continue
        hs.append(h_all[i])
        zs.append(bi)
        rs.append(r)
        used[i] = True
    pseudo: list[str] = []
    n = len(zs)
    if n == 0 or n == 3:
        return hs, zs, rs, used, pseudo
    hs.append((0.0, 0.0, 1.0))
    zs.append(0.0)
    rs.append(config.pseudo_moment_sigma_nm**2)
    pseudo.append("Mz=0")
    if n == 1:
        ang = tangent_rad
        if isfinite(ang):
            # the force on the bucket is opposite to the digging force at γ from the tangent
            a = ang + config.digging_angle_rad + math.pi
            ux, uy = math.cos(a), math.sin(a)
            hs.append((-uy, ux, 0.0))
            zs.append(0.0)
            rs.append(config.pseudo_perp_sigma_n**2)
            pseudo.append("u×F=0")
    return hs, zs, rs, used, pseudo


def _predict_q(config: EstimatorConfig) -> Triple:
    # random walk: Q = diag(q_F², q_F², q_M²)·Δt
    return config._q_diag


def _step_filterpy(x, P, qd, hs, zs, rs):
    # here, not at the top: importing filterpy.kalman imports every filterpy subpackage and
    # scipy.stats (≈ 0.6 s), which the default scalar back end never needs
    from filterpy.kalman import predict as _kf_predict
    from filterpy.kalman import update as _kf_update

    xa = np.array(x)
    Pa = np.array(P).reshape(3, 3)
    # random walk: F = I, Q = diag(q)·Δt
    xa, Pa = _kf_predict(xa, Pa, _EYE3, np.diag(qd))
    if not zs:
        return tuple(xa.tolist()), tuple(Pa.ravel().tolist()), math.nan
    H = np.array(hs)
    R = np.diag(rs)
    z = np.array(zs)
    # NIS from the prior: y = z − Hx, S = H P Hᵀ + R
    y = z - H @ xa
    S = H @ Pa @ H.T + R
    nis = float(y @ np.linalg.solve(S, y))
    xa, Pa = _kf_update(xa, Pa, z, R, H)
    return tuple(xa.tolist()), tuple(Pa.ravel().tolist()), nis


def _predict_scalar(P: tuple, qd: Triple) -> tuple:
    # random walk: x stays, P ← P + Q (Q diagonal)
    p00, p01, p02, _, p11, p12, _, _, p22 = P
    return (p00 + qd[0], p01, p02, p01, p11 + qd[1], p12, p02, p12, p22 + qd[2])


def _step_scalar(x, P, qd, hs, zs, rs):
    x0, x1, x2 = x
    p00, p01, p02, _, p11, p12, _, _, p22 = _predict_scalar(P, qd)
    if not zs:
        return (x0, x1, x2), (p00, p01, p02, p01, p11, p12, p02, p12, p22), math.nan
    nis = 0.0
    for (h0, h1, h2), z, r in zip(hs, zs, rs):
        # a = P hᵀ, s = h P hᵀ + r, k = a / s
        a0 = p00 * h0 + p01 * h1 + p02 * h2
        a1 = p01 * h0 + p11 * h1 + p12 * h2
        a2 = p02 * h0 + p12 * h1 + p22 * h2
        s = h0 * a0 + h1 * a1 + h2 * a2 + r
        k0, k1, k2 = a0 / s, a1 / s, a2 / s
        y = z - (h0 * x0 + h1 * x1 + h2 * x2)
        nis += y * y / s
        x0 += k0 * y
        x1 += k1 * y
        x2 += k2 * y
        # Joseph form P ← (I − k h) P (I − k h)ᵀ + r k kᵀ, expanded for the rank-one update:
        # P − k aᵀ − a kᵀ + s k kᵀ (the same for any gain k), on the six unique entries so
        # that P stays exactly symmetric
        p00 += (s * k0 - 2.0 * a0) * k0
        p01 += s * k0 * k1 - k0 * a1 - a0 * k1
        p02 += s * k0 * k2 - k0 * a2 - a0 * k2
        p11 += (s * k1 - 2.0 * a1) * k1
        p12 += s * k1 * k2 - k1 * a2 - a1 * k2
        p22 += (s * k2 - 2.0 * a2) * k2
    return (x0, x1, x2), (p00, p01, p02, p01, p11, p12, p02, p12, p22), nis


def step(
    config: EstimatorConfig,
    state: EstimatorState,
    sensed_sample: SensedSample,
    q: Triple,
    tangent_rad: float,
    carrying: bool,
    terms: PoseTerms | None = None,
    contents_kg: float = math.nan,
    empty: bool = False,
) -> tuple[ForceEstimate, EstimatorState]:
    """One predict + update of the wrench filter.

    Parameters
    ----------
    config : EstimatorConfig
    state : EstimatorState
        From `init` or the previous step.
    sensed_sample : SensedSample
        Its ``ram_force_n`` (NaN entries are left out).
    q : tuple of 3 float
        Joint angles for the Jacobian and gravity, rad (usually ``sensed_sample.q_rad``); any
        NaN makes the step predict-only.
    tangent_rad : float
        Direction of the path tangent (direction of travel), rad from +x.
    carrying : bool
        True while the bucket is carried clear of the soil (payload estimation).
    terms : PoseTerms, optional
        ``config.pose_terms(*q)`` if the caller has it already (the control tick shares one pose
        record between its blocks); computed here otherwise.
    contents_kg : float
        The bucket's contents estimated from the cut (`controller.fill`), kg, for the inertia
        term until the carried bucket is weighed; NaN: the weighed payload throughout.
    empty : bool
        True while the bucket is empty and clear of the soil (the weighing's tare).

    Returns
    -------
    estimate : ForceEstimate
    state : EstimatorState

    Never raises on plain-float inputs (NaN where unknown); a non-finite result leaves the
    state at the predicted prior and says so in ``estimate.reason``.
    """
    q0, q1, q2 = q
    finite = finite3(q0, q1, q2)
    if finite and terms is None:
        terms = config.pose_terms(q0, q1, q2)
    motion, parity, refused, imu_reason = _imu_motion(config, state, sensed_sample, q, finite, terms)
    hs, zs, rs, used, pseudo = _NO_ROWS
    if finite:
        hs, zs, rs, used, pseudo = _balance_rows(config, state, sensed_sample, terms, tangent_rad, motion, contents_kg)
    qd = _predict_q(config)
    kf_step = _step_scalar if config.backend == "scalar" else _step_filterpy
    x, P, nis = kf_step(state.x, state.P, qd, hs, zs, rs)
    reason = None
    if not all(map(math.isfinite, x + P)):
        # guard: keep the prediction, drop the update
        x, P = state.x, _predict_scalar(state.P, qd)
        nis, hs, used, pseudo = math.nan, [], [False, False, False], []
        reason = _NON_FINITE
    gd = motion.gated
    if reason is None:
        reason = _gated_imu(gd) if gd[0] >= GATE_TICKS or gd[1] >= GATE_TICKS or gd[2] >= GATE_TICKS else imu_reason
    wg = state  # nothing to weigh: the weighing's fields (`_Weighing`'s names) stay the state's
    if (carrying is True or empty is True) and (used[0] or used[1] or used[2]):
        wg = _weigh(config, state, x, P, carrying, empty)
        if reason is None:
            reason = wg.reason
    p_dig, gamma = digging_force(x, tangent_rad if isfinite(tangent_rad) else 0.0)
    est = record(ForceEstimate, (
        x,  # wrench
        ((P[0], P[1], P[2]), (P[3], P[4], P[5]), (P[6], P[7], P[8])),  # covariance
        p_dig,  # digging_force_n
        gamma,  # digging_angle_rad
        nis,  # nis
        len(hs),  # nis_dof
        (used[0], used[1], used[2]),  # used
        tuple(pseudo),  # pseudo
        wg.payload_kg,  # payload_kg
        reason,  # reason
        wg.payload_sigma_kg,  # payload_sigma_kg
    ))
    return est, record(EstimatorState, (
        x,  # x
        P,  # P
        wg.payload_kg,  # payload_kg
        state.ticks + 1,  # ticks
        motion,  # motion
        wg.carried_ticks,  # carried_ticks
        wg.payload_sigma_kg,  # payload_sigma_kg
        wg.tare_n,  # tare_n
        wg.tare_ticks,  # tare_ticks
        parity,  # imu_parity
        refused,  # imu_refused
        wg.carry_fx_n,  # carry_fx_n
    ))


def _gated_imu(gd: tuple[int, int, int]) -> Reason:
    """The IMU blamed when a joint's rate has been out of its gate for `GATE_TICKS`: the first
    such joint's (a later joint's rate is its IMU's less the earlier link's)."""
    return _IMPLAUSIBLE[0 if gd[0] >= GATE_TICKS else (1 if gd[1] >= GATE_TICKS else 2)]


def _balance_rows(config: EstimatorConfig, state: EstimatorState, sensed_sample: SensedSample, terms: PoseTerms,
                  tangent_rad: float, motion: MotionState, contents_kg: float):
    """The update's rows (`_rows`): the rams' forces balanced against gravity and, with
    ``config.dynamics``, the inertia of the arm and the payload — the weighed one once the carry
    has been weighed, else the contents estimated from the cut."""
    inertial = (0.0, 0.0, 0.0)
    if config.dynamics:
        weighed = state.carried_ticks >= config._weighed_ticks or contents_kg != contents_kg
        mq = motion.q
        inertial = inertial_torques(config.inertia, mq[1], mq[2], motion.qd, motion.qdd,
                                    state.payload_kg if weighed else contents_kg)
    ru = motion.rate_used
    dyn = config._dyn_imu_sq if (ru[0] and ru[1] and ru[2]) else config._dyn_sq
    return _rows(config, sensed_sample.ram_force_n, terms, tangent_rad, inertial, motion.qd, dyn)


def _imu_motion(config: EstimatorConfig, state: EstimatorState, sensed_sample: SensedSample, q: Triple,
                finite: bool, terms: PoseTerms | None) -> tuple[MotionState, Triple, BoolTriple, Reason | None]:
    """The joint motion filter's step (`controller.motion`), fed the link IMUs' rates and
    accelerations (`controller.inertial`) where they are plausible: the motion state, the
    parity residuals and refusals, and the reason an IMU was left out (or None)."""
    w = sensed_sample.imu_rate_rad_s
    w0, w1, w2 = w
    parity, refused, imu_reason = state.imu_parity, state.imu_refused, None
    if not (finite and (w0 == w0 or w1 == w1 or w2 == w2)):
        motion, _ = _motion.step(config.motion, state.motion, q)
        return motion, parity, refused, imu_reason
    # a gyro whose bias estimate has left what any turn-on bias is: its IMU is not used
    # (its joint then keeps its bias: refused for the rest of the run)
    b_lim, (b0, b1, b2) = config.gyro_bias_limit_rad_s, state.motion.bias
    gb = 0 if not -b_lim <= b0 <= b_lim else 1 if not -b_lim <= b1 <= b_lim else 2 if not -b_lim <= b2 <= b_lim else -1
    fx, fy = sensed_sample.imu_accel_x_m_s2, sensed_sample.imu_accel_y_m_s2
    if gb >= 0:
        w = tuple(_NAN if k == gb else w[k] for k in range(3))  # type: ignore[assignment]
        imu_reason = Reason(f"{IMU_NAMES[gb]}.imu", "implausible",
                            f"gyro bias estimate {state.motion.bias[gb]:+.3f} rad/s beyond ±{b_lim:g} rad/s")
    # joint rates and accelerations from the link IMUs (controller.inertial, .motion)
    rates = joint_rates(terms, w)  # type: ignore[arg-type]
    acc, rho = imu_accelerations(config.motion.imu, terms, q[2], w, fx, fy, rates, state.motion.qdd)  # type: ignore[arg-type]
    parity, refused = _parity_check(config, parity, refused, rho)
    f0, f1, f2 = refused
    if f0 or f1 or f2:
        # blamed: the first link of the chain already over half the limit (a link's ρ carries
        # the error of the accelerations chained into its origin's: a stick IMU's drift
        # shows on the rocker's too, where the rocker's short radius may show it first)
        _, hi, lo = config._parity
        p0, p1, _ = parity
        j = 0 if not -lo <= p0 <= lo else (1 if not -lo <= p1 <= lo else 2)
        acc = tuple(_NAN if k >= j else acc[k] for k in range(3))  # type: ignore[assignment]
        rates = joint_rates(terms, tuple(_NAN if k == j else w[k] for k in range(3)))  # type: ignore[arg-type]
        if imu_reason is None:
            imu_reason = Reason(f"{IMU_NAMES[j]}.imu", "implausible",
                                f"specific force {parity[j]:+.2f} m/s² off the rigid body's along its radius"
                                f" (> {hi:g} m/s²)")
    t0, t1, t2 = sensed_sample.imu_stamp_s
    # the oldest IMU sample's age (0 without a stamp: a caller's sample may give rates without)
    age = sensed_sample.stamp_s - min((t for t in (t0, t1, t2) if t == t), default=_NAN)
    motion, _ = _motion.step(config.motion, state.motion, q, rates, age if age > 0.0 else 0.0, acc)
    return motion, parity, refused, imu_reason


def _parity_check(config: EstimatorConfig, parity: Triple, refused: BoolTriple, rho: Triple) -> tuple[Triple, BoolTriple]:
    """The IMUs' parity check: ρ low-passed, an IMU refused above the limit until below half of
    it (a refused IMU, and the accelerations chained from it, is not used)."""
    gain, hi, lo = config._parity
    p0, p1, p2 = parity
    r0, r1, r2 = rho
    p0 = p0 + gain * (r0 - p0) if r0 == r0 else p0
    p1 = p1 + gain * (r1 - p1) if r1 == r1 else p1
    p2 = p2 + gain * (r2 - p2) if r2 == r2 else p2
    f0, f1, f2 = refused
    f0 = not -(lo if f0 else hi) <= p0 <= (lo if f0 else hi)
    f1 = not -(lo if f1 else hi) <= p1 <= (lo if f1 else hi)
    f2 = not -(lo if f2 else hi) <= p2 <= (lo if f2 else hi)
    return (p0, p1, p2), (f0, f1, f2)


class _Weighing(NamedTuple):
    """The payload weighing's state after a tick, and its plausibility reason (or None); its
    fields but the reason are `EstimatorState`'s by name, so that a tick with nothing to weigh
    reads them from the state itself."""

    payload_kg: float
    payload_sigma_kg: float
    carried_ticks: int
    tare_n: float
    tare_ticks: int
    carry_fx_n: float
    reason: Reason | None


def _weigh(config: EstimatorConfig, state: EstimatorState, x: Triple, P: tuple, carrying: bool,
           empty: bool) -> _Weighing:
    """The payload weighed while the bucket is carried clear of the soil (with its carry check),
    and the empty bucket's tare while it is empty, on a tick whose update used a row."""
    payload, payload_sigma = state.payload_kg, state.payload_sigma_kg
    tare, tare_ticks, carry_fx = state.tare_n, state.tare_ticks, state.carry_fx_n
    carried = state.carried_ticks
    reason = None
    if carrying is True:
        carried += 1
        # carried clear of the soil: F_ext is the payload's weight, Fy = −m g (less the empty
        # bucket's tare); the mean of the carry so far, a low-pass of τ_payload once the carry
        # is longer than that
        n = carried if carried < config._memory_ticks else config._memory_ticks
        payload += (-(x[1] - tare) / G_ACC - payload) / n
        payload_sigma = math.sqrt(P[4]) / G_ACC
        # the carry check: the weight has no horizontal part (the mean from WEIGH_SETTLE_S on:
        # lifting out of the cut rings first)
        settled = carried - config._weighed_ticks
        if settled > 0:
            carry_fx += (x[0] - carry_fx) / (settled if settled < config._memory_ticks else config._memory_ticks)
            m_lo, m_hi = config._payload_range_kg
            # judged once the mean holds `WEIGH_SETTLE_S` of samples: its first few are one
            # transient of the estimate each (the curl's fast end reaches |F̂x| 6 kN for a tick)
            if settled >= config._weighed_ticks and not -config._carry_fx_n <= carry_fx <= config._carry_fx_n:
                reason = Reason("pressures", "implausible",
                                f"mean Fx {carry_fx / 1e3:+.1f} kN while carried clear of the soil"
                                f" (> {config._carry_fx_n / 1e3:.1f} kN): a transducer's offset or drift")
            elif not m_lo <= payload <= m_hi:
                reason = Reason("pressures", "implausible",
                                f"weighed payload {payload:.0f} kg outside [{m_lo:.0f}, {m_hi:.0f}] kg:"
                                " a transducer's offset or drift")
    if empty is True and state.ticks >= config._settle_ticks:
        tare_ticks += 1
        tare += (x[1] - tare) / tare_ticks
    return record(_Weighing, (payload, payload_sigma, carried, tare, tare_ticks, carry_fx, reason))

__all__ = ["EstimatorConfig", "EstimatorState", "ForceEstimate", "init", "step"]
