"""The identification of the arm's mass parameters and seal friction from a free-motion record.

What the force estimator needs and a machine file gets only approximately right — the gravity of
boom, stick and bucket (mass × CoG, lumped), their inertia, and each cylinder's seal friction —
identified by linear least squares from the strokes and pressures of the arm moving in the air:
`regressor` and `rigid_body_parameters` are the model, `fit_arrays` the fit, `Fit` its result.
The record is a run of ``digloop excite`` (`digloop.excitation`), read and fitted by ``digloop
calibrate`` (`digloop.calibrate`); the result is a calibration file (`controller.calibration`:
written, read, and applied to a machine).

Model
-----
In free motion (no soil, ``F_ext = 0``) the arm's equation of motion (`kinematics.dynamics`,
`kinematics.statics`, the convention of ``docs/architecture.md``) reads, per joint i,

    (M(q) q̈ + C(q, q̇) q̇ + g(q))_i = r_i (f_i − δ_i − F_i(L̇_i)),   r_i = dL_i/dq_i

with f = p_cap A_cap − p_rod A_rod the ram force of the log's pressures, δ_i the constant error
of that force (the transducers' zero offsets: the log's force less the true one) and F_i the
seal friction (`kinematics.friction`),
identified as its Coulomb + viscous part F_i(v) = F_c,i tanh(v/v_ε) + b_i v. The left side is
linear in the *base parameters* of the planar 3R chain. With absolute angles θ1 = q1,
θ2 = q1 + q2, θ3 = q1 + q2 + q3, D-H lengths a1, a2, masses m_k and CoGs c_k = (c_kx, c_ky) of
boom, stick and bucket in their D-H frames (`kinematics.machine.MassModel`), and
J_k = I_k + m_k |c_k|² (I_k about the CoG):

    β_g = (m1 c1x + (m2 + m3) a1,  m1 c1y,               [gravity] boom_mx_kgm, boom_my_kgm
           m2 c2x + m3 a2,         m2 c2y,               stick_mx_kgm, stick_my_kgm
           m3 c3x,                 m3 c3y)               bucket_mx_kgm, bucket_my_kgm     kg·m
    β_J = (J1 + (m2 + m3) a1²,  J2 + m3 a2²,  J3)        [inertia] boom/stick/bucket_kgm2  kg·m²

— each body's mass × CoG with the masses beyond it lumped at its distal joint. The gravity
torques (g_i = ∂V/∂q_i, `statics.gravity_torques`: ∂y/∂q_i of a point beyond joint i is its
x minus the joint's x) are

    g1 = G (β_g1 cθ1 − β_g2 sθ1 + β_g3 cθ2 − β_g4 sθ2 + β_g5 cθ3 − β_g6 sθ3) + g1°
    g2 = G (β_g3 cθ2 − β_g4 sθ2 + β_g5 cθ3 − β_g6 sθ3) + g2°
    g3 = G (β_g5 cθ3 − β_g6 sθ3) + g3°

(G = `statics.G_ACC`; cθ = cos θ, sθ = sin θ), and the inertia matrix of `kinematics.dynamics`
(D_ij = Σ_k m_k ρ_ik·ρ_jk + I_i, X_ij = Σ_k m_k ρ_ik × ρ_jk) has D_ii = β_J,i and couplings
that are the D-H lengths times gravity lumps:

    D12 = a1 (β_g3 cos q2 − β_g4 sin q2)     X12 = a1 (β_g3 sin q2 + β_g4 cos q2)
    D13 = a1 (β_g5 cos q23 − β_g6 sin q23)   X13 = a1 (β_g5 sin q23 + β_g6 cos q23)
    D23 = a2 (β_g5 cos q3 − β_g6 sin q3)     X23 = a2 (β_g5 sin q3 + β_g6 cos q3)

so M q̈ + C q̇ = Sᵀ (D ω̇ + h), h_i = −Σ_j X_ij ω_j² (ω = S q̇), is linear in (β_g, β_J) too.
g° is the gravity of the bodies that stay at their machine-file values — rocker, link and the
cylinders (`statics.gravity_torques` of the machine with boom, stick and bucket weightless),
moved to the known side; their inertia is neglected, as in `kinematics.dynamics`. Per sample
and joint the regression row is therefore

    r_i f_i − g_i° = Y_i(q, q̇, q̈) · β  +  r_i (F_c,i tanh(L̇_i/v_ε) + b_i L̇_i + δ_i)

with 18 unknowns: β_g (6), β_J (3), and (F_c, b, δ) per cylinder. `regressor` builds Y (tested
against `kinematics.dynamics` + `statics` to 1e-9 for any machine); `rigid_body_parameters`
gives β of a machine file. v_ε is `CylinderFriction`'s default ``smooth_m_s`` (what the
estimator's compensation uses). Masses alone (as opposed to mass × CoG) are not identifiable
from joint torques — only these lumps are, and they are what the estimator's balance needs.

Data
----
The log is read with `digloop.offline.read_log` (`digloop.calibrate.read_free_motion_log`: a
run log of ``digloop excite``, or any CSV or Parquet log with ``digloop estimate``'s columns:
time, strokes, pressures in Pa or V). Each
contiguous stretch of valid, evenly spaced samples is processed on its own, in two zero-phase
stages:

1. the joint angles (`kinematics.batch.joint_angles` of the strokes) and the six pressures are
   low-passed alike by a 4th-order Butterworth filter run forwards and backwards
   (`scipy.signal.sosfiltfilt`, ``cutoff_hz`` = 5 Hz: the arm's motion and the boom's and
   stick's hydraulic ringing pass, the 0.2 mm stroke noise does not); q̇ and q̈ are five-point
   central differences of the low-passed angles (error O((ωΔt)⁴), nil below the cutoff);
   one period of the cutoff is dropped at each end of a stretch (the filter's transient);
2. every column of the regressor (and the torques r f − g°) is then smoothed by the same Hann
   window (``window_s`` = 0.3 s). The model is linear in its parameters, so filtering the
   columns keeps it exact — including the friction columns, whose sign(L̇) steps at a reversal
   a low-pass of the signals alone would smear into a bias of F_c down and b up — and it
   averages the noise out of the regressor (errors in the variables would bias the inertia
   low: a 0.25 s Savitzky–Golay q̈ from 100 Hz strokes did so by 4 % on the boom).

A row (sample, joint) counts only where, over the whole window, its ram moves faster than
``stiction_band_m_s`` (20 mm/s by default: in the stiction band the seal's force is anywhere
within ±F_s, and the Stribeck peak below ≈ 2 v_s, v_s = 10 mm/s typically, is not in the
Coulomb + viscous model: it would bias F_c up) and stays `END_MARGIN_FRAC` away from its
stroke ends (an end stop's reaction is not in the model). The filters, in Hz and seconds, do
not depend on the log's rate; the more samples the better (``digloop excite`` records every
1 ms sensor sample: at the 10 ms control period of a dig the fit would use a tenth of them,
and the uncertainties grow ≈ 3×).

Fit
---
Weighted least squares with `scipy.linalg.lstsq` on the column-scaled, weighted regressor.
Pass 0 weights each joint's rows by 1/(its torque scale)²; pass 1 by 1/(κ_i s_i²), s_i the RMS
residual of joint i in pass 0 and κ_i = 1 + 2 Σ_k ρ_i(k) its inflation, ρ_i the autocorrelation
of joint i's residuals summed up to its first non-positive value (Geyer's initial positive
sequence): N/κ_i is the effective number of independent rows of joint i (residuals of filtered
data are correlated over many samples, and σ²(YᵀWY)⁻¹ would claim a precision κ_i times too
good). The covariance is the sandwich A⁻¹ B A⁻¹, A = Σ_i w_i Y_iᵀY_i + P,
B = Σ_i w_i² κ_i s_i² Y_iᵀY_i + P with pass 1's residuals — (Σ_i Y_iᵀY_i / (κ_i s_i²) + P)⁻¹ when
pass 1 leaves the residuals as pass 0 did. On seven seeds of ``free_motion`` the errors over
the stated σ had an RMS of 0.94 (max 2.2) over all 18 parameters.

P is a prior on the offsets δ: each transducer's zero error is within ±`OFFSET_PRIOR_FRAC` of
its full scale (a uniform draw, σ = bound/√3; the machine's ``[sensors]`` full scale). The
boom needs it: its gravity enters joint 1 as cos/sin of q1 alone, and r1(q1) is within 0.6 % of
such a combination over 15–85 % of its stroke, so the data separate δ1 from the boom's lumps
hardly at all; with the prior the boom's lumps carry an uncertainty of about the offset's
torque (≈ 1.5 % of the lump on the default machine), the stick's and bucket's, whose offsets the
data do separate, far less.

Before solving, the log must excite what is being identified; each failure is a
`CalibrationError` with a sentence naming what is missing: each joint must cover
`MIN_RANGE_FRAC` of its range, each ram must move faster than `MIN_SPEED_M_S` in both
directions for `MIN_FAST_S` in all, each joint must keep enough usable rows, and the
column-scaled weighted regressor must have a condition number below `MAX_CONDITION` (else the
message names the parameters of its weakest direction). A Coulomb or viscous coefficient that
comes out negative is set to 0 when it is within 3σ of it (a frictionless cylinder), and is an
error otherwise (the log does not fit the model; `controller.calibration.calibration_from_fit`).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from . import batch
from .dynamics import Inertia
from .friction import CylinderFriction
from .fused import pose_terms
from .machine import Machine
from .statics import G_ACC

JOINTS = ("boom", "stick", "bucket")
#: [gravity] keys, in the order of β_g
GRAVITY_KEYS = ("boom_mx_kgm", "boom_my_kgm", "stick_mx_kgm", "stick_my_kgm", "bucket_mx_kgm", "bucket_my_kgm")
#: [inertia] keys, in the order of β_J
INERTIA_KEYS = ("boom_kgm2", "stick_kgm2", "bucket_kgm2")
#: stage 1, the zero-phase low-pass before the differentiation: Butterworth order and cutoff, Hz
FILTER_ORDER = 4
CUTOFF_HZ = 5.0
#: stage 2, the Hann window over every regression column and the torques, s
WINDOW_S = 0.3
#: periods of the cutoff dropped at each end of a stretch (the filter's start-up transient)
EDGE_PERIODS = 1.0
#: rows with |L̇| below this, m/s, are left out (the stiction band)
STICTION_BAND_M_S = 0.02
#: … and those within this fraction of the stroke from either end
END_MARGIN_FRAC = 0.01
#: each joint must cover this fraction of its stroke-limited range
MIN_RANGE_FRAC = 0.3
#: each ram must move faster than this, m/s, in both directions …
MIN_SPEED_M_S = 0.04
#: … for at least this long in all, s
MIN_FAST_S = 0.5
#: the largest condition number of the column-scaled weighted regressor accepted
MAX_CONDITION = 1e4
#: the transducers' zero error is within ± this fraction of their full scale (the prior on δ)
OFFSET_PRIOR_FRAC = 0.005
#: v_ε of the identified Coulomb term (the estimator's `CylinderFriction` default)
SMOOTH_M_S = CylinderFriction().smooth_m_s

#: the rigid body's parameters, first in `Fit.theta`: β_g (6), β_J (3)
N_RIGID_BODY = 9
#: all the parameters identified: then (F_c, b, δ) per cylinder
N_PARAMETERS = N_RIGID_BODY + 9
_PARAM_NAMES = (
    *(f"gravity.{k}" for k in GRAVITY_KEYS), *(f"inertia.{k}" for k in INERTIA_KEYS),
    *(f"{w}.{j}" for j in JOINTS for w in ("coulomb", "viscous", "offset")),
)
_PARAM_WORDS = (
    "the boom's gravity lump along its line (boom_mx_kgm)", "the boom's gravity lump across its line (boom_my_kgm)",
    "the stick's gravity lump along its line (stick_mx_kgm)", "the stick's gravity lump across its line (stick_my_kgm)",
    "the bucket's gravity lump along its line (bucket_mx_kgm)", "the bucket's gravity lump across its line (bucket_my_kgm)",
    "the boom's inertia", "the stick's inertia", "the bucket's inertia",
    *(f"the {j} cylinder's {w}" for j in JOINTS for w in ("Coulomb friction", "viscous friction", "force offset")),
)


class CalibrationError(ValueError):
    """A log that cannot be calibrated from, or a calibration file that is not valid; the
    message names the file and what is wrong (the key, the joint, the missing motion)."""


# ---------------------------------------------------------------------------------------------
# The model: base parameters and their regressor


def rigid_body_parameters(m: Machine) -> np.ndarray:
    """β = (β_g, β_J) of machine ``m`` (module docstring), shape (9,): kg·m (6), kg·m² (3).

    The bucket empty; I_k as `kinematics.dynamics.Inertia.of` has them.
    """
    ms, lk = m.mass, m.linkage
    a1, a2 = lk.a1, lk.a2
    m1, m2, m3 = ms.boom_kg, ms.stick_kg, ms.bucket_kg
    i1, i2, i3 = Inertia.of(m).inertia_kgm2
    return np.array([
        m1 * ms.boom_x + (m2 + m3) * a1, m1 * ms.boom_y,
        m2 * ms.stick_x + m3 * a2, m2 * ms.stick_y,
        m3 * ms.bucket_x, m3 * ms.bucket_y,
        i1 + m1 * (ms.boom_x**2 + ms.boom_y**2) + (m2 + m3) * a1 * a1,
        i2 + m2 * (ms.stick_x**2 + ms.stick_y**2) + m3 * a2 * a2,
        i3 + m3 * (ms.bucket_x**2 + ms.bucket_y**2),
    ])


def known_machine(m: Machine) -> Machine:
    """Machine ``m`` with boom, stick and bucket weightless: its gravity torques are g°, the
    part of g(q) the calibration takes from the machine file (rocker, link, cylinders)."""
    return dataclasses.replace(m, mass=dataclasses.replace(m.mass, boom_kg=0.0, stick_kg=0.0, bucket_kg=0.0))


def regressor(m: Machine, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
    """Y(q, q̇, q̈) of the module docstring: M q̈ + C q̇ + g − g° = Y β, β from `rigid_body_parameters`.

    Parameters
    ----------
    m : kinematics.Machine
        Its D-H lengths a1, a2 are used (nothing of its masses).
    q, qd, qdd : numpy.ndarray, shape (N, 3)
        Joint angles (rad), rates (rad/s) and accelerations (rad/s²), boom, stick, bucket.

    Returns
    -------
    numpy.ndarray, shape (N, 3, 9)
        Row i of sample n: joint i's torque, N·m, per unit of each base parameter.
    """
    q, qd, qdd = (np.asarray(v, dtype=float) for v in (q, qd, qdd))
    a1, a2 = m.linkage.a1, m.linkage.a2
    n = q.shape[0]
    th1 = q[:, 0]
    th2 = th1 + q[:, 1]
    th3 = th2 + q[:, 2]
    c1, s1, c2, s2, c3, s3 = np.cos(th1), np.sin(th1), np.cos(th2), np.sin(th2), np.cos(th3), np.sin(th3)
    cq2, sq2, cq3, sq3 = np.cos(q[:, 1]), np.sin(q[:, 1]), np.cos(q[:, 2]), np.sin(q[:, 2])
    c23, s23 = np.cos(q[:, 1] + q[:, 2]), np.sin(q[:, 1] + q[:, 2])
    # absolute rates and accelerations ω = S q̇, ω̇ = S q̈
    w1 = qd[:, 0]
    w2 = w1 + qd[:, 1]
    w3 = w2 + qd[:, 2]
    e1 = qdd[:, 0]
    e2 = e1 + qdd[:, 1]
    e3 = e2 + qdd[:, 2]
    w1s, w2s, w3s = w1 * w1, w2 * w2, w3 * w3
    # Q = D ω̇ + h per parameter (absolute coordinates), rows Q1, Q2, Q3
    Q = np.zeros((n, 3, N_RIGID_BODY))
    # β_g3 (D12, X12 per unit): Q1 += a1 (cq2 ω̇2 − sq2 ω2²), Q2 += a1 (cq2 ω̇1 + sq2 ω1²)
    Q[:, 0, 2] = a1 * (cq2 * e2 - sq2 * w2s)
    Q[:, 1, 2] = a1 * (cq2 * e1 + sq2 * w1s)
    # β_g4: D12 = −a1 sq2, X12 = a1 cq2 per unit
    Q[:, 0, 3] = a1 * (-sq2 * e2 - cq2 * w2s)
    Q[:, 1, 3] = a1 * (-sq2 * e1 + cq2 * w1s)
    # β_g5: D13 = a1 c23, X13 = a1 s23, D23 = a2 cq3, X23 = a2 sq3 per unit
    Q[:, 0, 4] = a1 * (c23 * e3 - s23 * w3s)
    Q[:, 1, 4] = a2 * (cq3 * e3 - sq3 * w3s)
    Q[:, 2, 4] = a1 * (c23 * e1 + s23 * w1s) + a2 * (cq3 * e2 + sq3 * w2s)
    # β_g6: D13 = −a1 s23, X13 = a1 c23, D23 = −a2 sq3, X23 = a2 cq3 per unit
    Q[:, 0, 5] = a1 * (-s23 * e3 - c23 * w3s)
    Q[:, 1, 5] = a2 * (-sq3 * e3 - cq3 * w3s)
    Q[:, 2, 5] = a1 * (-s23 * e1 + c23 * w1s) + a2 * (-sq3 * e2 + cq3 * w2s)
    # β_J: the diagonal of D
    Q[:, 0, 6] = e1
    Q[:, 1, 7] = e2
    Q[:, 2, 8] = e3
    # τ = Sᵀ Q
    Y = np.empty_like(Q)
    Y[:, 2] = Q[:, 2]
    Y[:, 1] = Q[:, 1] + Q[:, 2]
    Y[:, 0] = Q[:, 0] + Y[:, 1]
    # gravity: g1 = G (β_g1 cθ1 − β_g2 sθ1 + …), g2 from β_g3 on, g3 from β_g5 on
    Y[:, 0, 0] += G_ACC * c1
    Y[:, 0, 1] -= G_ACC * s1
    for i in (0, 1):
        Y[:, i, 2] += G_ACC * c2
        Y[:, i, 3] -= G_ACC * s2
    for i in (0, 1, 2):
        Y[:, i, 4] += G_ACC * c3
        Y[:, i, 5] -= G_ACC * s3
    return Y


def _pose_columns(m: Machine, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Moment arms dL/dq (N, 3), m/rad, the known gravity g° (N, 3), N·m, and the ram lengths
    (N, 3), m, per sample (`kinematics.fused.pose_terms` of `known_machine`: the geometry is
    ``m``'s)."""
    pose = pose_terms(known_machine(m))
    arms = np.empty_like(q)
    grav = np.empty_like(q)
    lengths = np.empty_like(q)
    for k, (a, b, c) in enumerate(q.tolist()):
        t = pose(a, b, c)
        arms[k] = (t.arm1_m, t.arm2_m, t.arm3_m)
        grav[k] = (t.grav1_nm, t.grav2_nm, t.grav3_nm)
        lengths[k] = (t.length1_m, t.length2_m, t.length3_m)
    return arms, grav, lengths


# ---------------------------------------------------------------------------------------------
# The fit


class Fit(NamedTuple):
    """What `fit_arrays` identified (parameters in the order of the module docstring: β_g,
    β_J, then (F_c, b, δ) per cylinder).

    Attributes
    ----------
    theta : numpy.ndarray, shape (18,)
        The estimate (SI: kg·m, kg·m², N, N·s/m, N).
    covariance : numpy.ndarray, shape (18, 18)
        Its covariance (autocorrelation-inflated sandwich, module docstring).
    rms_residual_nm : tuple of 3 float
        RMS residual per joint, N·m.
    inflation : tuple of 3 float
        κ per joint: sample count over effective sample size.
    rows : tuple of 3 int
        Regression rows per joint.
    condition_number : float
        Of the column-scaled weighted regressor.
    cutoff_hz, window_s, stiction_band_m_s : float
        The settings used (``window_s`` as a whole number of samples).
    """

    theta: np.ndarray
    covariance: np.ndarray
    rms_residual_nm: tuple[float, float, float]
    inflation: tuple[float, float, float]
    rows: tuple[int, int, int]
    condition_number: float
    cutoff_hz: float
    window_s: float
    stiction_band_m_s: float

    @property
    def sigma(self) -> np.ndarray:
        """1σ of each parameter, shape (18,)."""
        return np.sqrt(np.maximum(np.diag(self.covariance), 0.0))


def _segments(time_s: np.ndarray, ok: np.ndarray) -> tuple[float, list[tuple[int, int]]]:
    """The sample period and the [start, stop) ranges of evenly spaced valid rows."""
    dt_all = np.diff(time_s)
    dt = float(np.median(dt_all)) if dt_all.size else math.nan
    if not dt > 0.0:
        raise CalibrationError("time_s: fewer than two samples")
    # a stretch ends before an invalid row and at a gap in time (a step off by more than 1 %)
    n = time_s.shape[0]
    starts = ok & np.concatenate([[True], ~ok[:-1] | (np.abs(dt_all - dt) > 0.01 * dt)])
    out = []
    for a in np.flatnonzero(starts):
        b = a + 1
        while b < n and ok[b] and not starts[b]:
            b += 1
        out.append((int(a), int(b)))
    return dt, out


def _inflation(r: np.ndarray, valid: np.ndarray) -> float:
    """κ = 1 + 2 Σ ρ(k), summed to the first ρ(k) ≤ 0 (module docstring); ``r`` holds the
    residuals of one joint on a sample grid with gaps (``valid`` False, a segment boundary
    padded with invalid samples)."""
    x = np.where(valid, r, 0.0)
    v = valid.astype(float)
    n = int(valid.sum())
    if n < 3:
        return 1.0
    var = float(x @ x) / n
    size = 1 << (2 * x.shape[0] - 1).bit_length()
    fx, fv = np.fft.rfft(x, size), np.fft.rfft(v, size)
    num = np.fft.irfft(fx * np.conj(fx), size)[: x.shape[0]]
    pairs = np.fft.irfft(fv * np.conj(fv), size)[: x.shape[0]]
    kappa = 1.0
    for k in range(1, max(2, n // 4)):
        if pairs[k] < 0.5:
            break
        rho = num[k] / pairs[k] / var
        if not rho > 0.0:
            break
        kappa += 2.0 * rho
    return kappa


def _weakest(vt_row: np.ndarray) -> str:
    """The parameters that dominate a right singular vector, in words."""
    order = np.argsort(-np.abs(vt_row))
    names = [_PARAM_WORDS[k] for k in order[:3] if abs(vt_row[k]) >= 0.3] or [_PARAM_WORDS[order[0]]]
    return ", ".join(names)


class _Filters(NamedTuple):
    """The two filter stages at a log's sample period (module docstring: data)."""

    dt: float  # the sample period, s
    sos: np.ndarray  # stage 1: the Butterworth low-pass, second-order sections
    edge: int  # samples dropped at each end of a stretch (the filter's transient)
    half: int  # stage 2: the Hann window's half-width, samples
    hann: np.ndarray  # … and the window, normalised to a sum of 1


class _Excited(NamedTuple):
    """What the stretches excite, per joint: the angle span and, per direction (extending,
    retracting), the time above `MIN_SPEED_M_S` and the fastest speed."""

    span_lo: np.ndarray  # (3,), rad
    span_hi: np.ndarray  # (3,), rad
    fast: np.ndarray  # (3, 2), s
    top: np.ndarray  # (3, 2), m/s


class _Stretches(NamedTuple):
    """The filtered regression rows of every stretch, per joint, before the rows are masked."""

    cols: list[list[np.ndarray]]  # per joint, per stretch: the windowed regressor rows (n, 18)
    tgt: list[list[np.ndarray]]  # … the windowed torques r f − g° (n,)
    ok_rows: list[list[np.ndarray]]  # … which rows count (n,)
    grid: list[np.ndarray]  # per stretch: its rows' indices on a padded grid (for the autocorrelation)


class _Regression(NamedTuple):
    """The regression rows that count, joint by joint, and where they sit on the padded grid."""

    blocks: list[np.ndarray]  # per joint: the regressor rows (rows_i, 18)
    ys: list[np.ndarray]  # … the torques (rows_i,)
    masks: list[np.ndarray]  # … which of the stretches' rows count
    grid_all: np.ndarray  # every stretch row's index on the padded grid
    rows: tuple[int, int, int]


def _check_settings(cutoff_hz: float, window_s: float, stiction_band_m_s: float, offset_prior_frac: float | None) -> None:
    """Raise `CalibrationError` for a fit setting that is not a finite number > 0."""
    for name, v in (("cutoff_hz", cutoff_hz), ("window_s", window_s), ("stiction_band_m_s", stiction_band_m_s),
                    ("offset_prior_frac", 1.0 if offset_prior_frac is None else offset_prior_frac)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0.0):
            raise CalibrationError(f"{name}: must be a finite number > 0, got {v!r}")


def _record_arrays(source: str, time_s, lengths_m, p_cap_pa, p_rod_pa) -> tuple[np.ndarray, ...]:
    """The record as float arrays, checked for shapes (N,) and (N, 3)."""
    t = np.asarray(time_s, dtype=float)
    L = np.asarray(lengths_m, dtype=float)
    pc = np.asarray(p_cap_pa, dtype=float)
    pr = np.asarray(p_rod_pa, dtype=float)
    if t.ndim != 1 or any(a.shape != (t.shape[0], 3) for a in (L, pc, pr)):
        raise CalibrationError(f"{source}: expected time_s of shape (N,) and lengths and pressures of shape (N, 3), got "
                               f"{t.shape}, {L.shape}, {pc.shape}, {pr.shape}")
    return t, L, pc, pr


def _filters(source: str, dt: float, cutoff_hz: float, window_s: float) -> _Filters:
    """The filters of both stages at sample period ``dt``, checked against the log's rate."""
    from scipy.signal import butter

    if not cutoff_hz < 0.25 / dt:
        raise CalibrationError(f"{source}: cutoff_hz: {cutoff_hz} Hz is not below a quarter of the log's sample rate "
                               f"({1.0 / dt:.0f} Hz)")
    half = int(round(window_s / dt / 2.0))
    if half < 2:
        raise CalibrationError(f"{source}: window_s: {window_s} s is less than 5 samples at the log's {dt * 1e3:.1f} ms")
    # stage 1: zero-phase Butterworth on angles and pressures, then central differences
    sos = butter(FILTER_ORDER, cutoff_hz, fs=1.0 / dt, output="sos")
    edge = max(2, math.ceil(EDGE_PERIODS / (cutoff_hz * dt)))
    # stage 2: a Hann window over every regression column and the torques
    hann = np.hanning(2 * half + 3)[1:-1]
    hann /= hann.sum()
    return _Filters(dt, sos, edge, half, hann)


def _low_passed(m: Machine, f: _Filters, q_raw: np.ndarray, pc: np.ndarray,
                pr: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Stage 1 on one stretch: the low-passed angles, their rates and accelerations (five-point
    central differences) and the ram forces, with `_Filters.edge` samples dropped at each end."""
    from scipy.signal import sosfiltfilt

    dt, sos, edge = f.dt, f.sos, f.edge
    a_cap = np.array([c.cap_area_m2 for c in m.cylinders])
    a_rod = np.array([c.rod_area_m2 for c in m.cylinders])
    qs = sosfiltfilt(sos, q_raw, axis=0)
    fs = sosfiltfilt(sos, pc, axis=0) * a_cap - sosfiltfilt(sos, pr, axis=0) * a_rod
    # five-point central differences of the low-passed angles (error O((ωΔt)⁴))
    qd = np.zeros_like(qs)
    qdd = np.zeros_like(qs)
    qd[2:-2] = (-qs[4:] + 8.0 * qs[3:-1] - 8.0 * qs[1:-3] + qs[:-4]) / (12.0 * dt)
    qdd[2:-2] = (-qs[4:] + 16.0 * qs[3:-1] - 30.0 * qs[2:-2] + 16.0 * qs[1:-3] - qs[:-4]) / (12.0 * dt * dt)
    sl = slice(edge, q_raw.shape[0] - edge)
    return qs[sl], qd[sl], qdd[sl], fs[sl]


def _count_excitation(ex: _Excited, qs: np.ndarray, ld: np.ndarray, dt: float) -> _Excited:
    """``ex`` with one more stretch's angles ``qs`` and ram speeds ``ld`` counted in."""
    fast, top = ex.fast, ex.top
    for i in range(3):
        for d, sign in enumerate((1.0, -1.0)):
            fast[i, d] += np.count_nonzero(sign * ld[:, i] > MIN_SPEED_M_S) * dt
            top[i, d] = max(top[i, d], float((sign * ld[:, i]).max()))
    return _Excited(np.minimum(ex.span_lo, qs.min(0)), np.maximum(ex.span_hi, qs.max(0)), fast, top)


def _joint_rows(m: Machine, i: int, f: _Filters, Y: np.ndarray, arms: np.ndarray, ld: np.ndarray,
                lengths: np.ndarray, y: np.ndarray, stiction_band_m_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stage 2 on one stretch for joint i: its windowed regressor rows and torques, and which
    rows count (the ram outside the stiction band and its stroke ends under the whole window)."""
    from scipy.signal import oaconvolve

    half, hann = f.half, f.hann
    n = Y.shape[0]
    keep = slice(half, n - half)
    c = m.cylinders[i]
    margin = END_MARGIN_FRAC * c.stroke_m
    good = (np.abs(ld[:, i]) >= stiction_band_m_s) & (lengths[:, i] > c.length_min_m + margin) & (
        lengths[:, i] < c.length_max_m - margin)
    X = np.zeros((n, N_PARAMETERS))
    X[:, :N_RIGID_BODY] = Y[:, i, :]
    j = N_RIGID_BODY + 3 * i
    X[:, j] = arms[:, i] * np.tanh(ld[:, i] / SMOOTH_M_S)
    X[:, j + 1] = arms[:, i] * ld[:, i]
    X[:, j + 2] = arms[:, i]
    # a row is valid where every sample under its window is (the window's exact support)
    bad = np.convolve((~good).astype(float), np.ones(2 * half + 1), mode="same") > 0.5
    return (oaconvolve(X, hann[:, None], mode="same", axes=0)[keep], np.convolve(y[:, i], hann, mode="same")[keep],
            ~bad[keep])


def _stretches(m: Machine, f: _Filters, segs: list[tuple[int, int]], q_raw: np.ndarray, pc: np.ndarray,
               pr: np.ndarray, stiction_band_m_s: float) -> tuple[_Stretches, _Excited]:
    """Both filter stages on every stretch long enough: the regression rows per joint, and what
    the stretches excite."""
    edge, half = f.edge, f.half
    ex = _Excited(np.full(3, np.inf), np.full(3, -np.inf), np.zeros((3, 2)), np.zeros((3, 2)))
    st = _Stretches([[], [], []], [[], [], []], [[], [], []], [])
    pos = 0
    for a, b in segs:
        if b - a < 2 * (edge + half) + 10:
            continue
        qs, qd, qdd, fs = _low_passed(m, f, q_raw[a:b], pc[a:b], pr[a:b])
        n = qs.shape[0]
        arms, g0, lengths = _pose_columns(m, qs)
        ld = arms * qd
        ex = _count_excitation(ex, qs, ld, f.dt)
        Y = regressor(m, qs, qd, qdd)
        y = arms * fs - g0
        for i in range(3):
            cols, tgt, ok = _joint_rows(m, i, f, Y, arms, ld, lengths, y, stiction_band_m_s)
            st.cols[i].append(cols)
            st.tgt[i].append(tgt)
            st.ok_rows[i].append(ok)
        k = n - 2 * half
        st.grid.append(np.arange(pos, pos + k))
        pos += k + 2 * half + 2 * edge  # a gap between stretches
    return st, ex


def _check_excitation(source: str, m: Machine, ex: _Excited) -> None:
    """Raise `CalibrationError` naming the joint that was not moved far or fast enough."""
    span = ex.span_hi - ex.span_lo
    fast, top = ex.fast, ex.top
    rng_q = np.array(m.q_max) - np.array(m.q_min)
    for i, joint in enumerate(JOINTS):
        if span[i] < MIN_RANGE_FRAC * rng_q[i]:
            raise CalibrationError(
                f"{source}: the {joint} joint covered only {math.degrees(span[i]):.0f}° of its range "
                f"({math.degrees(rng_q[i]):.0f}°): a calibration needs at least {math.degrees(MIN_RANGE_FRAC * rng_q[i]):.0f}° "
                f"({MIN_RANGE_FRAC * 100:.0f} %); move it further in the excitation")
    for i, joint in enumerate(JOINTS):
        for d, word in enumerate(("extending", "retracting")):
            if fast[i, d] < MIN_FAST_S:
                if top[i, d] <= MIN_SPEED_M_S:
                    raise CalibrationError(
                        f"{source}: the {joint} cylinder never moved faster than {max(top[i, d], 0.0) * 1e3:.0f} mm/s while "
                        f"{word}: identifying its friction needs at least {MIN_FAST_S} s above "
                        f"{MIN_SPEED_M_S * 1e3:.0f} mm/s in each direction")
                raise CalibrationError(
                    f"{source}: the {joint} cylinder moved faster than {MIN_SPEED_M_S * 1e3:.0f} mm/s while {word} for only "
                    f"{fast[i, d]:.2f} s: identifying its friction needs at least {MIN_FAST_S} s in each direction")


def _regression(source: str, st: _Stretches, stiction_band_m_s: float) -> _Regression:
    """The rows that count, joint by joint; `CalibrationError` if a joint keeps too few."""
    masks = [np.concatenate(st.ok_rows[i]) for i in range(3)]
    blocks = [np.concatenate(st.cols[i])[masks[i]] for i in range(3)]
    ys = [np.concatenate(st.tgt[i])[masks[i]] for i in range(3)]
    rows = tuple(int(b.shape[0]) for b in blocks)
    for i, joint in enumerate(JOINTS):
        if rows[i] < 10 * N_PARAMETERS:
            raise CalibrationError(f"{source}: only {rows[i]} samples of the {joint} joint are usable (the ram moving "
                                   f"faster than {stiction_band_m_s * 1e3:.0f} mm/s, away from its stroke ends); "
                                   f"a calibration needs at least {10 * N_PARAMETERS}")
    return _Regression(blocks, ys, masks, np.concatenate(st.grid), rows)  # type: ignore[arg-type]


def _offset_prior(m: Machine, offset_prior_frac: float | None) -> np.ndarray:
    """The offsets' prior δ_i ~ N(0, σ_δ,i²): a pseudo-row per offset (weight 1/σ_δ²), shape
    (3, 18), or (0, 18) without a prior."""
    prior = np.zeros((3, N_PARAMETERS))
    if offset_prior_frac is not None:
        for i, c in enumerate(m.cylinders):
            bound = offset_prior_frac / math.sqrt(3.0)  # σ of a uniform draw in ±frac·FS
            sd = bound * math.hypot(m.cap_cal[i].full_scale_pa * c.cap_area_m2, m.rod_cal[i].full_scale_pa * c.rod_area_m2)
            prior[i, N_RIGID_BODY + 3 * i + 2] = 1.0 / sd
    else:
        prior = prior[:0]
    return prior


def _solve(source: str, reg: _Regression, prior: np.ndarray, w: np.ndarray,
           check: bool) -> tuple[np.ndarray, np.ndarray, float]:
    """θ of the joints' rows weighted by ``w`` and the prior, the column scale and the condition
    number; with ``check``, `CalibrationError` above `MAX_CONDITION`."""
    from scipy.linalg import lstsq, svd

    blocks, ys = reg.blocks, reg.ys
    Xw = np.concatenate([blocks[i] * math.sqrt(w[i]) for i in range(3)] + [prior])
    yw = np.concatenate([ys[i] * math.sqrt(w[i]) for i in range(3)] + [np.zeros(prior.shape[0])])
    scale = np.linalg.norm(Xw, axis=0)
    scale[scale == 0.0] = 1.0
    Xs = Xw / scale
    _, sv, vt = svd(Xs, full_matrices=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0.0 else math.inf
    if check and not cond <= MAX_CONDITION:
        raise CalibrationError(
            f"{source}: the log does not separate {_weakest(vt[-1])} (condition number {cond:.3g} > "
            f"{MAX_CONDITION:.0e}): excite the joints more independently, at more speeds")
    theta_s = lstsq(Xs, yw)[0]
    return theta_s / scale, scale, cond


def _residual_stats(reg: _Regression, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """RMS and κ of each joint's residuals (κ on the padded sample grid)."""
    blocks, ys, masks, grid_all = reg.blocks, reg.ys, reg.masks, reg.grid_all
    rms, kap = np.empty(3), np.empty(3)
    for i in range(3):
        res = ys[i] - blocks[i] @ theta
        rms[i] = math.sqrt(float(np.mean(res**2)))
        r = np.zeros(int(grid_all[-1]) + 1)
        valid = np.zeros(r.shape[0], dtype=bool)
        r[grid_all[masks[i]]] = res
        valid[grid_all[masks[i]]] = True
        kap[i] = _inflation(r, valid)
    return rms, kap


def _covariance(reg: _Regression, prior: np.ndarray, w: np.ndarray, scale: np.ndarray, s1: np.ndarray,
                k1: np.ndarray) -> np.ndarray:
    """The sandwich covariance of θ from pass 1's weights ``w`` and residuals (RMS ``s1``, κ ``k1``)."""
    # sandwich A⁻¹ B A⁻¹, A = Σ w_i X_iᵀX_i + P, B = Σ w_i² κ_i s_i² X_iᵀX_i + P (pass 1's
    # residuals): (Σ X_iᵀX_i / (κ_i s_i²) + P)⁻¹ when pass 1 leaves the residuals as pass 0 did
    A = np.zeros((N_PARAMETERS, N_PARAMETERS))
    B = np.zeros((N_PARAMETERS, N_PARAMETERS))
    for i in range(3):
        Xi = reg.blocks[i] / scale
        Ai = w[i] * (Xi.T @ Xi)
        A += Ai
        B += w[i] * k1[i] * s1[i] ** 2 * Ai
    P = (prior / scale).T @ (prior / scale)
    A += P
    B += P
    Ainv = np.linalg.inv(A)
    return (Ainv @ B @ Ainv) / np.outer(scale, scale)


def fit_arrays(
    m: Machine,
    time_s: np.ndarray,
    lengths_m: np.ndarray,
    p_cap_pa: np.ndarray,
    p_rod_pa: np.ndarray,
    *,
    cutoff_hz: float = CUTOFF_HZ,
    window_s: float = WINDOW_S,
    stiction_band_m_s: float = STICTION_BAND_M_S,
    offset_prior_frac: float | None = OFFSET_PRIOR_FRAC,
    source: str = "<log>",
) -> Fit:
    """Identify the parameters from a free-motion record (module docstring: data and fit).

    Parameters
    ----------
    m : kinematics.Machine
        The nominal machine (geometry, cylinder areas, strokes, and rocker, link and cylinder
        masses).
    time_s : numpy.ndarray, shape (N,)
        Sample times, s, increasing (evenly spaced; a gap ends a stretch).
    lengths_m : numpy.ndarray, shape (N, 3)
        Ram pin-to-pin lengths, m (NaN: missing).
    p_cap_pa, p_rod_pa : numpy.ndarray, shape (N, 3)
        Chamber pressures, Pa (NaN: missing).
    cutoff_hz : float
        Cutoff of the stage-1 low-pass (Butterworth, zero-phase) before the differentiation, Hz.
    window_s : float
        Length of the stage-2 Hann window over the regression columns, s.
    stiction_band_m_s : float
        Rows of a ram slower than this (anywhere under the window) are left out, m/s.
    offset_prior_frac : float or None
        The transducers' zero error bound, fraction of their full scale (the prior on δ,
        module docstring); None: no prior.
    source : str
        The log's name, for the error messages.

    Raises
    ------
    CalibrationError
        If the record does not excite what is identified (a joint's range, a ram's speeds,
        the condition number), naming the joint or the parameters; or the parameters are bad.
    """
    _check_settings(cutoff_hz, window_s, stiction_band_m_s, offset_prior_frac)
    t, L, pc, pr = _record_arrays(source, time_s, lengths_m, p_cap_pa, p_rod_pa)
    q_raw = batch.joint_angles(m, L)
    ok = np.isfinite(t) & np.isfinite(q_raw).all(1) & np.isfinite(pc).all(1) & np.isfinite(pr).all(1)
    try:
        dt, segs = _segments(t, ok)
    except CalibrationError as e:
        raise CalibrationError(f"{source}: {e}") from None
    f = _filters(source, dt, cutoff_hz, window_s)
    st, excited = _stretches(m, f, segs, q_raw, pc, pr, stiction_band_m_s)
    if not st.grid:
        raise CalibrationError(f"{source}: no stretch of valid samples longer than "
                               f"{(2 * (f.edge + f.half) + 10) * dt:.2f} s")
    # what the log excites (before solving), then the regression rows, joint by joint
    _check_excitation(source, m, excited)
    reg = _regression(source, st, stiction_band_m_s)
    prior = _offset_prior(m, offset_prior_frac)
    # pass 0: each joint normalised by its torque scale; pass 1: weights 1/(κ_i s_i²) from
    # pass 0's residuals (the information of N/κ_i independent rows, against the prior)
    w = np.array([1.0 / max(float(np.mean(reg.ys[i] ** 2)), 1e-30) for i in range(3)])
    theta, _, _ = _solve(source, reg, prior, w, True)
    s0, k0 = _residual_stats(reg, theta)
    w = 1.0 / (k0 * np.maximum(s0, 1e-12) ** 2)
    theta, scale, cond = _solve(source, reg, prior, w, True)
    s1, k1 = _residual_stats(reg, theta)
    cov = _covariance(reg, prior, w, scale, s1, k1)
    kappa = k1
    return Fit(theta, cov, tuple(float(v) for v in s1), tuple(float(v) for v in kappa), reg.rows, cond,
               float(cutoff_hz), (2 * f.half + 1) * dt, float(stiction_band_m_s))


__all__ = [
    "CUTOFF_HZ", "END_MARGIN_FRAC", "FILTER_ORDER", "GRAVITY_KEYS", "INERTIA_KEYS", "JOINTS", "MAX_CONDITION",
    "MIN_FAST_S", "MIN_RANGE_FRAC", "MIN_SPEED_M_S", "N_PARAMETERS", "N_RIGID_BODY", "OFFSET_PRIOR_FRAC",
    "STICTION_BAND_M_S", "WINDOW_S",
    "CalibrationError", "Fit", "fit_arrays", "known_machine", "regressor", "rigid_body_parameters",
]
