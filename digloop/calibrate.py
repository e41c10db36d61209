"""Calibration from a free-motion run: the machine's identifiable mass parameters and seal friction.

``digloop excite -o LOG`` records a scripted free-motion run in the simulator (the arm moving in
the air through its range, no soil); ``digloop calibrate LOG --machine FILE -o CALIB`` identifies
from such a log — by linear least squares — what the force estimator needs and a machine file
gets only approximately right: the gravity of boom, stick and bucket (mass × CoG, lumped), their
inertia, and each cylinder's seal friction. ``digloop dig --calibration CALIB`` digs with it.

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
The log is read with `digloop.offline.read_log` (a run log of ``digloop excite``, or any CSV or
Parquet log with ``digloop estimate``'s columns: time, strokes, pressures in Pa or V). Each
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
error otherwise (the log does not fit the model).

File format (TOML, schema 1)
----------------------------
Written atomically (`envelope.store.atomic_write`), read with `load_calibration`, which checks
every key (unknown or missing keys, non-numbers, non-finite values, negative σ or friction,
non-positive inertia, another schema, and, given the machine, its name) and names the file and
the key; no pickle, no code. Each value has its 1σ beside it as ``<key>_sigma``::

    schema = 1
    machine = "20-t class backhoe (Caterpillar 320 figures)"   # Machine.name it was fitted for
    log = "runs/excite.parquet"                                # the free-motion log
    date = "2026-12-16T09:30:00Z"                              # when it was fitted (UTC)

    [gravity]                   # kg·m, mass × CoG lumps β_g (see above), D-H body frames
    boom_mx_kgm = 15269.3
    boom_mx_kgm_sigma = 228.0
    boom_my_kgm = 324.4         # … and boom_my_kgm_sigma, stick_mx_kgm, stick_my_kgm,
                                # bucket_mx_kgm, bucket_my_kgm, each with its _sigma
    [inertia]                   # kg·m², β_J about each joint (distal masses at the next joint)
    boom_kgm2 = 76750.6         # … boom_kgm2_sigma, stick_kgm2(_sigma), bucket_kgm2(_sigma)

    [friction.boom]             # likewise [friction.stick], [friction.bucket]
    coulomb_n = 3442.7          # F_c, N (≥ 0)
    coulomb_n_sigma = 115.3
    viscous_n_s_per_m = 13816.0 # b, N·s/m (≥ 0)
    viscous_n_s_per_m_sigma = 1460.0

    [offset]                    # N, δ: the transducers' zero error as a ram force (diagnostic:
    boom_n = -265.0             #  identified so it does not bias the rest, not applied)
    boom_n_sigma = 2753.0       # … stick_n(_sigma), bucket_n(_sigma)

    [fit]
    samples = 68397             # regression rows used (all joints)
    condition_number = 158.7    # of the column-scaled weighted regressor
    boom_rms_nm = 479.5         # RMS residual per joint, N·m (stick_rms_nm, bucket_rms_nm)
    boom_inflation = 112.9      # κ per joint (stick_inflation, bucket_inflation)
    cutoff_hz = 5.0             # the settings of the fit
    window_s = 0.301
    stiction_band_m_s = 0.02

Applying it: `Calibration.machine` is the nominal machine with the boom, stick and bucket CoGs
moved so that its lumps equal the identified β_g (masses kept), and rotational inertias
(`MassModel.inertia_kgm2`) such that `kinematics.dynamics.Inertia.of` reproduces β_J;
`Calibration.friction` the three `CylinderFriction` (Coulomb + viscous). The controller uses
both in its force estimator only (`controller.loop.ControllerConfig.build`'s ``calibration``).

Excitation
----------
`run_excitation` drives the simulator with the controller's tick itself (`controller.loop.step`,
with its sensor checks, servo loops, residual, force estimator, fault rule and supervisor; no
virtual floor: the soil is off), whose path block follows the design instead of a dig plan
(`controller.path`, ``reference``), along multi-sine ram-length references: per cylinder a sweep of
one period over the run (±28 % of the stroke about its middle: the range) plus three faster
sines at harmonics no other cylinder uses (accelerations, and speeds in both directions at many
levels), with random phases from the seed, all within 15–85 % of each stroke and the peak ram
speed within half the valve's (`EXCITE_SPEED_FRAC`). The references start from rest (a 3 s
raised-cosine fade-in). The loop runs at the sensors' sample period (1 ms: every sample is
recorded). The run is recorded as a standard run log (`runlog`, every column; ``mode``
and ``phase`` are ``"excite"``, ``s`` the fraction of the run done) whose metadata has
``run = "excitation"``, the references' design (``excitation``) and the run's summary
(``excitation_summary``).
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

import kinematics as K
from envelope.store import atomic_write
from kinematics import batch
from kinematics.dynamics import Inertia
from kinematics.friction import CylinderFriction
from kinematics.fused import pose_terms
from kinematics.machine import TextFileError, read_toml_file, with_mass_model
from kinematics.statics import G_ACC

from ._args import seed as _seed_arg

SCHEMA = 1
#: Largest calibration file `load_calibration` reads, bytes (one is ≈ 2 kB).
MAX_FILE_BYTES = 1024 * 1024
#: Largest magnitude of a calibration's numbers (SI; a 20-t machine's lumps are ≈ 1e4): beyond
#: it applying one (`Calibration.machine`: CoG², inertia) could overflow.
MAX_ABS_VALUE = 1e12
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

_N_RB = 9  # β_g, β_J
_N_PAR = _N_RB + 9  # + (F_c, b, δ) per cylinder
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


def rigid_body_parameters(m: K.Machine) -> np.ndarray:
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


def known_machine(m: K.Machine) -> K.Machine:
    """Machine ``m`` with boom, stick and bucket weightless: its gravity torques are g°, the
    part of g(q) the calibration takes from the machine file (rocker, link, cylinders)."""
    return dataclasses.replace(m, mass=dataclasses.replace(m.mass, boom_kg=0.0, stick_kg=0.0, bucket_kg=0.0))


def regressor(m: K.Machine, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> np.ndarray:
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
    Q = np.zeros((n, 3, _N_RB))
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


def _pose_columns(m: K.Machine, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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


def fit_arrays(
    m: K.Machine,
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
    from scipy.linalg import lstsq, svd
    from scipy.signal import butter, oaconvolve, sosfiltfilt

    for name, v in (("cutoff_hz", cutoff_hz), ("window_s", window_s), ("stiction_band_m_s", stiction_band_m_s),
                    ("offset_prior_frac", 1.0 if offset_prior_frac is None else offset_prior_frac)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0.0):
            raise CalibrationError(f"{name}: must be a finite number > 0, got {v!r}")
    t = np.asarray(time_s, dtype=float)
    L = np.asarray(lengths_m, dtype=float)
    pc = np.asarray(p_cap_pa, dtype=float)
    pr = np.asarray(p_rod_pa, dtype=float)
    if t.ndim != 1 or any(a.shape != (t.shape[0], 3) for a in (L, pc, pr)):
        raise CalibrationError(f"{source}: expected time_s of shape (N,) and lengths and pressures of shape (N, 3), got "
                               f"{t.shape}, {L.shape}, {pc.shape}, {pr.shape}")
    q_raw = batch.joint_angles(m, L)
    ok = np.isfinite(t) & np.isfinite(q_raw).all(1) & np.isfinite(pc).all(1) & np.isfinite(pr).all(1)
    try:
        dt, segs = _segments(t, ok)
    except CalibrationError as e:
        raise CalibrationError(f"{source}: {e}") from None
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
    cyl = m.cylinders
    a_cap = np.array([c.cap_area_m2 for c in cyl])
    a_rod = np.array([c.rod_area_m2 for c in cyl])
    span_lo = np.full(3, np.inf)
    span_hi = np.full(3, -np.inf)
    fast = np.zeros((3, 2))
    top = np.zeros((3, 2))
    cols: list[list[np.ndarray]] = [[], [], []]
    tgt: list[list[np.ndarray]] = [[], [], []]
    ok_rows: list[list[np.ndarray]] = [[], [], []]
    grid: list[np.ndarray] = []  # sample index on a padded grid (for the autocorrelation)
    pos = 0
    for a, b in segs:
        if b - a < 2 * (edge + half) + 10:
            continue
        qs = sosfiltfilt(sos, q_raw[a:b], axis=0)
        fs = sosfiltfilt(sos, pc[a:b], axis=0) * a_cap - sosfiltfilt(sos, pr[a:b], axis=0) * a_rod
        # five-point central differences of the low-passed angles (error O((ωΔt)⁴))
        qd = np.zeros_like(qs)
        qdd = np.zeros_like(qs)
        qd[2:-2] = (-qs[4:] + 8.0 * qs[3:-1] - 8.0 * qs[1:-3] + qs[:-4]) / (12.0 * dt)
        qdd[2:-2] = (-qs[4:] + 16.0 * qs[3:-1] - 30.0 * qs[2:-2] + 16.0 * qs[1:-3] - qs[:-4]) / (12.0 * dt * dt)
        sl = slice(edge, b - a - edge)
        qs, qd, qdd, fs = qs[sl], qd[sl], qdd[sl], fs[sl]
        n = qs.shape[0]
        arms, g0, lengths = _pose_columns(m, qs)
        ld = arms * qd
        span_lo = np.minimum(span_lo, qs.min(0))
        span_hi = np.maximum(span_hi, qs.max(0))
        for i in range(3):
            for d, sign in enumerate((1.0, -1.0)):
                fast[i, d] += np.count_nonzero(sign * ld[:, i] > MIN_SPEED_M_S) * dt
                top[i, d] = max(top[i, d], float((sign * ld[:, i]).max()))
        Y = regressor(m, qs, qd, qdd)
        y = arms * fs - g0
        keep = slice(half, n - half)
        for i in range(3):
            c = cyl[i]
            margin = END_MARGIN_FRAC * c.stroke_m
            good = (np.abs(ld[:, i]) >= stiction_band_m_s) & (lengths[:, i] > c.length_min_m + margin) & (
                lengths[:, i] < c.length_max_m - margin)
            X = np.zeros((n, _N_PAR))
            X[:, :_N_RB] = Y[:, i, :]
            j = _N_RB + 3 * i
            X[:, j] = arms[:, i] * np.tanh(ld[:, i] / SMOOTH_M_S)
            X[:, j + 1] = arms[:, i] * ld[:, i]
            X[:, j + 2] = arms[:, i]
            # a row is valid where every sample under its window is (the window's exact support)
            bad = np.convolve((~good).astype(float), np.ones(2 * half + 1), mode="same") > 0.5
            cols[i].append(oaconvolve(X, hann[:, None], mode="same", axes=0)[keep])
            tgt[i].append(np.convolve(y[:, i], hann, mode="same")[keep])
            ok_rows[i].append(~bad[keep])
        k = n - 2 * half
        grid.append(np.arange(pos, pos + k))
        pos += k + 2 * half + 2 * edge  # a gap between stretches
    if not grid:
        raise CalibrationError(f"{source}: no stretch of valid samples longer than "
                               f"{(2 * (edge + half) + 10) * dt:.2f} s")
    grid_all = np.concatenate(grid)

    # -- what the log excites (before solving)
    span = span_hi - span_lo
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

    # -- the regression rows, joint by joint
    masks = [np.concatenate(ok_rows[i]) for i in range(3)]
    blocks = [np.concatenate(cols[i])[masks[i]] for i in range(3)]
    ys = [np.concatenate(tgt[i])[masks[i]] for i in range(3)]
    rows = tuple(int(b.shape[0]) for b in blocks)
    for i, joint in enumerate(JOINTS):
        if rows[i] < 10 * _N_PAR:
            raise CalibrationError(f"{source}: only {rows[i]} samples of the {joint} joint are usable (the ram moving "
                                   f"faster than {stiction_band_m_s * 1e3:.0f} mm/s, away from its stroke ends); "
                                   f"a calibration needs at least {10 * _N_PAR}")

    # the offsets' prior: δ_i ~ N(0, σ_δ,i²), a pseudo-row per offset (weight 1/σ_δ²)
    prior = np.zeros((3, _N_PAR))
    if offset_prior_frac is not None:
        for i, c in enumerate(cyl):
            bound = offset_prior_frac / math.sqrt(3.0)  # σ of a uniform draw in ±frac·FS
            sd = bound * math.hypot(m.cap_cal[i].full_scale_pa * c.cap_area_m2, m.rod_cal[i].full_scale_pa * c.rod_area_m2)
            prior[i, _N_RB + 3 * i + 2] = 1.0 / sd
    else:
        prior = prior[:0]

    def solve(w: np.ndarray, check: bool) -> tuple[np.ndarray, np.ndarray, float]:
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

    def residual_stats(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """RMS and κ of each joint's residuals (κ on the padded sample grid)."""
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

    # pass 0: each joint normalised by its torque scale; pass 1: weights 1/(κ_i s_i²) from
    # pass 0's residuals (the information of N/κ_i independent rows, against the prior)
    w = np.array([1.0 / max(float(np.mean(ys[i] ** 2)), 1e-30) for i in range(3)])
    theta, _, _ = solve(w, True)
    s0, k0 = residual_stats(theta)
    w = 1.0 / (k0 * np.maximum(s0, 1e-12) ** 2)
    theta, scale, cond = solve(w, True)
    s1, k1 = residual_stats(theta)
    # sandwich A⁻¹ B A⁻¹, A = Σ w_i X_iᵀX_i + P, B = Σ w_i² κ_i s_i² X_iᵀX_i + P (pass 1's
    # residuals): (Σ X_iᵀX_i / (κ_i s_i²) + P)⁻¹ when pass 1 leaves the residuals as pass 0 did
    A = np.zeros((_N_PAR, _N_PAR))
    B = np.zeros((_N_PAR, _N_PAR))
    for i in range(3):
        Xi = blocks[i] / scale
        Ai = w[i] * (Xi.T @ Xi)
        A += Ai
        B += w[i] * k1[i] * s1[i] ** 2 * Ai
    P = (prior / scale).T @ (prior / scale)
    A += P
    B += P
    Ainv = np.linalg.inv(A)
    cov = (Ainv @ B @ Ainv) / np.outer(scale, scale)
    kappa = k1
    return Fit(theta, cov, tuple(float(v) for v in s1), tuple(float(v) for v in kappa), rows, cond,
               float(cutoff_hz), (2 * half + 1) * dt, float(stiction_band_m_s))



# ---------------------------------------------------------------------------------------------
# The excitation: a scripted free-motion run in the simulator

#: length of the excitation run, s (simulated)
EXCITE_DURATION_S = 40.0
#: the shortest excitation a calibration takes, s: `excitation_design` holds the sweep to half
#: the speed budget, so a shorter run sweeps less of each stroke, and `fit_arrays` wants
#: `MIN_RANGE_FRAC` of every joint's range. Runs of 18 s and more pass on both shipped machines
#: (16 s leaves the default machine's bucket at 28 %); tests/test_calibrate.py calibrates from one
#: of this length. ``digloop excite`` refuses a shorter ``--duration``, ``digloop calibrate`` a
#: shorter excitation's log.
EXCITE_MIN_DURATION_S = 20.0
#: the longest, s: the run log is built in memory (≈ 6 MB per simulated second at the 1 ms
#: sample period: ≈ 1.8 GB) and 0.3 M rows stay well inside what the readers take
#: (`runlog.MAX_ROWS`, `digloop.offline.MAX_LOG_ROWS`)
EXCITE_MAX_DURATION_S = 300.0
#: peak planned ram speed, as a fraction of the valve's extending speed at full opening
EXCITE_SPEED_FRAC = 0.5
#: the strokes' band the references stay in, fractions of each stroke
EXCITE_STROKE_BAND = (0.15, 0.85)
#: harmonics of 1/duration per cylinder: a sweep (1) and three no other cylinder shares
EXCITE_HARMONICS = ((1, 3, 8, 17), (1, 5, 11, 19), (1, 6, 13, 23))
#: amplitude of the sweep, fraction of the stroke
EXCITE_SWEEP_FRAC = 0.28
#: raised-cosine fade-in of the references, s
EXCITE_FADE_S = 3.0


class ExcitationDesign(NamedTuple):
    """Multi-sine ram-length references (module docstring: excitation).

    L_i(t) = c_i + d_i(0) + e(t) (d_i(t) − d_i(0)),  d_i(t) = Σ_k a_ik sin(2π n_ik t / T + φ_ik),
    e(t) the fade-in from 0 to 1 over ``fade_s``.

    Attributes
    ----------
    duration_s : float
        T, s.
    harmonics : tuple of 3 tuples of int
        n_ik per cylinder.
    amplitude_m : tuple of 3 tuples of float
        a_ik, m.
    phase_rad : tuple of 3 tuples of float
        φ_ik, rad.
    centre_m : tuple of 3 float
        c_i, m.
    fade_s : float
    """

    duration_s: float
    harmonics: tuple[tuple[int, ...], ...]
    amplitude_m: tuple[tuple[float, ...], ...]
    phase_rad: tuple[tuple[float, ...], ...]
    centre_m: tuple[float, float, float]
    fade_s: float

    def reference(self, t_s: float) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Ram-length references L (m) and their rates L̇ (m/s) at ``t_s``."""
        T, tf = self.duration_s, self.fade_s
        u = min(max(t_s / tf, 0.0), 1.0) if tf > 0.0 else 1.0
        e = 0.5 - 0.5 * math.cos(math.pi * u)
        de = 0.5 * math.pi / tf * math.sin(math.pi * u) if 0.0 < u < 1.0 else 0.0
        L, Ld = [], []
        for i in range(3):
            d0 = d = dd = 0.0
            for n, a, ph in zip(self.harmonics[i], self.amplitude_m[i], self.phase_rad[i]):
                w = 2.0 * math.pi * n / T
                d0 += a * math.sin(ph)
                d += a * math.sin(w * t_s + ph)
                dd += a * w * math.cos(w * t_s + ph)
            L.append(self.centre_m[i] + d0 + e * (d - d0))
            Ld.append(de * (d - d0) + e * dd)
        return (L[0], L[1], L[2]), (Ld[0], Ld[1], Ld[2])

    def as_dict(self) -> dict:
        return {k: (list(map(list, v)) if k in ("harmonics", "amplitude_m", "phase_rad") else v)
                for k, v in self._asdict().items()}


def excitation_design(m: K.Machine, duration_s: float = EXCITE_DURATION_S, seed: int = 0) -> ExcitationDesign:
    """The references of `run_excitation` for machine ``m`` (module docstring), phases from ``seed``.

    Per cylinder: the sweep's amplitude is `EXCITE_SWEEP_FRAC` of the stroke (or less, in a run
    so short that it would take more than half the speed budget), the three faster sines share
    the rest of the speed budget (`EXCITE_SPEED_FRAC` of the valve's extending
    speed, the supervisor's joint-speed limit allowing) equally; then the whole deviation is
    scaled down, if need be, until the reference stays within `EXCITE_STROKE_BAND` and under
    the speed budget on a 10 ms grid.
    """
    from controller.safety import SafetyConfig

    if isinstance(duration_s, bool) or not isinstance(duration_s, (int, float)) or not (
            EXCITE_MIN_DURATION_S <= duration_s <= EXCITE_MAX_DURATION_S):
        raise CalibrationError(f"duration_s: must be a number of seconds from {EXCITE_MIN_DURATION_S:g} to "
                               f"{EXCITE_MAX_DURATION_S:g} (a calibration needs {EXCITE_MIN_DURATION_S:g}), got {duration_s!r}")
    safety = SafetyConfig.for_machine(m)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 7]))
    lo_f, hi_f = EXCITE_STROKE_BAND
    grid = np.arange(0.0, duration_s + 1e-9, 0.01)
    amps, phases, centres = [], [], []
    for i, c in enumerate(m.cylinders):
        # the slowest ram speed a joint-speed limit allows over the band (shortest moment arm)
        arm = min(abs(K.moment_arms(m, _q_at_length(m, i, c.length_min_m + f * c.stroke_m))[i])
                  for f in np.linspace(lo_f, hi_f, 15))
        v_plan = min(EXCITE_SPEED_FRAC * safety.valve_speed_mps[i], 0.6 * safety.joint_speed_max_radps[i] * arm)
        ws = [2.0 * math.pi * n / duration_s for n in EXCITE_HARMONICS[i]]
        a = [EXCITE_SWEEP_FRAC * c.stroke_m]
        if a[0] * ws[0] > 0.5 * v_plan:
            a[0] = 0.5 * v_plan / ws[0]
        rest = (v_plan - a[0] * ws[0]) / (len(ws) - 1)
        a += [rest / w for w in ws[1:]]
        ph = rng.uniform(0.0, 2.0 * math.pi, len(ws))
        # this cylinder's sines on all three channels, about 0: its range and speeds on the grid
        design = ExcitationDesign(duration_s, (EXCITE_HARMONICS[i],) * 3, (tuple(a),) * 3, (tuple(ph),) * 3,
                                  (0.0, 0.0, 0.0), EXCITE_FADE_S)
        ref = np.array([design.reference(t) for t in grid])  # (n, 2, 3)
        x, xd = ref[:, 0, i], ref[:, 1, i]
        k = min(1.0, (hi_f - lo_f) * c.stroke_m / max(x.max() - x.min(), 1e-12), v_plan / max(np.abs(xd).max(), 1e-12))
        a = [v * k for v in a]
        amps.append(tuple(a))
        phases.append(tuple(float(p) for p in ph))
        centres.append(c.length_min_m + 0.5 * (lo_f + hi_f) * c.stroke_m - 0.5 * k * (x.max() + x.min()))
    return ExcitationDesign(float(duration_s), EXCITE_HARMONICS, tuple(amps), tuple(phases), tuple(centres),
                            EXCITE_FADE_S)


def _q_at_length(m: K.Machine, i: int, length: float) -> tuple[float, float, float]:
    """The reference pose with joint i at the angle of ram length ``length``."""
    from kinematics.geometry import joint_angle_linkage

    q = list(m.q_ref)
    q[i] = joint_angle_linkage(m.linkage, i, length, m.q_ref[i])
    return (q[0], q[1], q[2])


class ExcitationSummary(NamedTuple):
    """What `run_excitation` did (SI).

    Attributes
    ----------
    scenario, machine : str
    seed : int
    duration_s : float
        Simulated time run, s.
    stopped : bool
        The supervisor stopped the machine (a latched fault): the log ends there.
    stop_reasons : tuple of str
    tracking_rms_m : tuple of 3 float
        RMS ram-length tracking error per cylinder, m.
    range_frac : tuple of 3 float
        Fraction of each joint's range covered.
    speed_max_m_s : tuple of 3 float
        Fastest ram speed reached per cylinder, m/s (from the strokes: 20 ms means, 50 ms apart).
    wall_s : float
        Wall time of the run, s.
    """

    scenario: str
    machine: str
    seed: int
    duration_s: float
    stopped: bool
    stop_reasons: tuple[str, ...]
    tracking_rms_m: tuple[float, float, float]
    range_frac: tuple[float, float, float]
    speed_max_m_s: tuple[float, float, float]
    wall_s: float


def check_free_motion(sc) -> None:
    """Raise `CalibrationError` if scenario ``sc`` is no place for an excitation: the soil
    enabled, or probes (the arm must move in the air, without an external wrench)."""
    if sc.soil.enabled:
        raise CalibrationError(f"{sc.name}: the soil is enabled: an excitation moves the arm in the air "
                               f"(use free_motion, or a scenario with [soil] enabled = false)")
    if sc.probes:
        raise CalibrationError(f"{sc.name}: the scenario has probes: an excitation needs free motion (no external wrench)")


def run_excitation(scenario="free_motion", machine: K.Machine | None = None, seed: int | None = None,
                   duration_s: float = EXCITE_DURATION_S, machine_source: str | None = None,
                   control_period_s: float | None = None, progress=None):
    """Run the scripted free-motion excitation (module docstring) and record it.

    Parameters
    ----------
    scenario : str or path-like or sim.scenario.Scenario
        A scenario with the soil disabled and no probes (default: the shipped ``free_motion``).
    machine : kinematics.Machine, optional
        Default: the scenario's.
    seed : int, optional
        Replaces the scenario's seed (sensor noise, and the references' phases).
    duration_s : float
        Simulated time, s.
    machine_source : str, optional
        The machine's shipped name or file, recorded in the log.
    control_period_s : float, optional
        Period of the loop and of the log's rows, s; default the sensors' sample period (every
        sample is recorded: the fit's precision grows with the samples, and a dig's 10 ms
        control period would use a tenth of them).
    progress : callable, optional
        Called with 1.0 after each simulated second (e.g. a progress bar's ``update``).

    Returns
    -------
    table : pyarrow.Table
        The run log (`runlog`), ``run = "excitation"`` in its metadata.
    summary : ExcitationSummary

    Raises
    ------
    CalibrationError
        If the scenario has the soil enabled or probes (the arm must move in the air).
    sim.scenario.ScenarioError
        If the scenario does not load.
    """
    from controller.loop import ControllerConfig, controller_init, step
    from sim.plant import SimMachine
    from sim.scenario import Scenario, load_scenario

    from .design_cache import servo_gains
    from .experiment import scenario_machine
    from runlog import RunLogRecorder

    wall0 = time.perf_counter()
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if seed is not None:
        sc = dataclasses.replace(sc, seed=seed)
    check_free_motion(sc)
    m = machine if machine is not None else scenario_machine(sc)
    period = sc.sensors.sample_period_s if control_period_s is None else control_period_s
    design = excitation_design(m, duration_s, sc.seed)
    # the tick itself, following the design instead of a dig plan (controller.path), with no
    # floor: the soil is off and the bucket may pass the ground
    cfg = dataclasses.replace(ControllerConfig.build(m, period, floor_y_m=-math.inf, servo=servo_gains(m, period)),
                              reference=design)
    l0, _ = design.reference(0.0)
    q0 = tuple(_q_at_length(m, i, l0[i])[i] for i in range(3))
    plant = SimMachine(sc, m, q0=q0)
    n_sub = round(period / plant.dt_s)
    if n_sub < 1 or abs(n_sub * plant.dt_s - period) > 1e-9:
        raise CalibrationError(f"{sc.name}: control period {period} s is not a whole multiple of the plant step {plant.dt_s} s")
    ticks = max(1, round(duration_s / period))
    per_second = max(1, round(1.0 / period))
    rec = RunLogRecorder(terrain_every=ticks)
    state = controller_init(cfg)
    for k in range(ticks):
        cmd, state, info = step(cfg, state, plant.read())
        plant.write(cmd)
        rec(info, plant)
        if state.safety.latched:
            break
        plant.advance(n_sub)
        if progress is not None and (k + 1) % per_second == 0:
            progress(1.0)
    saf = state.safety
    meta = {"scenario": sc.name, "machine": m.name, "seed": sc.seed}
    table = rec.table(meta)
    # the summary from the record: truth for the range, strokes (20 ms means) for the speeds
    col = {n: table.column(n).to_numpy(zero_copy_only=False) for n in table.column_names}
    rng_q = np.array(m.q_max) - np.array(m.q_min)
    q_true = np.stack([col[f"true_{j}_q_rad"] for j in JOINTS], axis=1)
    lengths_all = np.stack([col[f"{j}_length_m"] for j in JOINTS], axis=1)
    refs = np.stack([col[f"ref_{j}_length_m"] for j in JOINTS], axis=1)
    err = refs - lengths_all
    err = err[np.isfinite(err).all(1)]
    k = max(1, round(0.02 / period))
    lag = max(1, round(0.05 / period))
    v_max = []
    for i in range(3):
        x = lengths_all[:, i]
        x = np.convolve(np.where(np.isfinite(x), x, np.nanmean(x)), np.ones(k) / k, mode="valid")
        v_max.append(float(np.max(np.abs(x[lag:] - x[:-lag])) / (lag * period)) if x.size > lag else 0.0)
    summary = ExcitationSummary(
        sc.name, m.name, sc.seed, plant.time_s, saf.latched, saf.latch_reasons,
        tuple(float(v) for v in np.sqrt(np.mean(err**2, axis=0))) if err.size else (math.nan,) * 3,
        tuple(float(v) for v in (q_true.max(0) - q_true.min(0)) / rng_q),
        tuple(v_max), time.perf_counter() - wall0)
    meta = {"scenario": sc.name, "machine": m.name, "machine_source": machine_source, "seed": sc.seed,
            "control_period_s": period, "envelope": None, "run": "excitation", "excitation": design.as_dict(),
            "excitation_summary": summary._asdict()}
    return rec.table(meta), summary


# ---------------------------------------------------------------------------------------------
# The calibration: its record, file and application

_FRICTION_KEYS = ("coulomb_n", "viscous_n_s_per_m")
_FIT_KEYS = ("samples", "condition_number", *(f"{j}_rms_nm" for j in JOINTS), *(f"{j}_inflation" for j in JOINTS),
             "cutoff_hz", "window_s", "stiction_band_m_s")
_TOP_KEYS = ("schema", "machine", "log", "date", "gravity", "inertia", "friction", "offset", "fit")
Triple = tuple[float, float, float]


def _finite(field: str, v: object, *, lo: float | None = None, strict: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{field}: expected a number, got {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise ValueError(f"{field}: must be finite, got {v!r}")
    if abs(x) > MAX_ABS_VALUE:
        raise ValueError(f"{field}: must be within ±{MAX_ABS_VALUE:g}, got {v!r}")
    if lo is not None and (x <= lo if strict else x < lo):
        raise ValueError(f"{field}: must be {'>' if strict else '≥'} {lo:g}, got {v!r}")
    return x


@dataclass(frozen=True, slots=True)
class Calibration:
    """An identified machine (module docstring; SI). Build with `calibrate_log` or
    `load_calibration`; apply with `machine` and `friction`.

    Parameters
    ----------
    machine_name : str
        `kinematics.Machine.name` of the machine it was fitted for.
    log : str
        The free-motion log it came from.
    date : str
        When it was fitted (ISO 8601, UTC).
    gravity_kgm, gravity_sigma_kgm : tuple of 6 float
        β_g (`GRAVITY_KEYS` order) and 1σ, kg·m.
    inertia_kgm2, inertia_sigma_kgm2 : tuple of 3 float
        β_J (`INERTIA_KEYS` order) and 1σ, kg·m² (β_J > 0).
    coulomb_n, coulomb_sigma_n : tuple of 3 float
        F_c per cylinder (boom, stick, bucket) and 1σ, N (≥ 0).
    viscous_n_s_per_m, viscous_sigma_n_s_per_m : tuple of 3 float
        b per cylinder and 1σ, N·s/m (≥ 0).
    offset_n, offset_sigma_n : tuple of 3 float
        δ per cylinder and 1σ, N (diagnostic, not applied).
    samples : int
        Regression rows used.
    condition_number : float
    rms_residual_nm : tuple of 3 float
        Per joint, N·m.
    inflation : tuple of 3 float
        κ per joint (≥ 1).
    cutoff_hz, window_s, stiction_band_m_s : float
        The settings of the fit.

    Raises
    ------
    ValueError
        If a value is not finite or out of range (the message names the field).
    """

    machine_name: str
    log: str
    date: str
    gravity_kgm: tuple[float, float, float, float, float, float]
    gravity_sigma_kgm: tuple[float, float, float, float, float, float]
    inertia_kgm2: Triple
    inertia_sigma_kgm2: Triple
    coulomb_n: Triple
    coulomb_sigma_n: Triple
    viscous_n_s_per_m: Triple
    viscous_sigma_n_s_per_m: Triple
    offset_n: Triple
    offset_sigma_n: Triple
    samples: int
    condition_number: float
    rms_residual_nm: Triple
    inflation: Triple
    cutoff_hz: float
    window_s: float
    stiction_band_m_s: float

    def __post_init__(self) -> None:
        for name in ("machine_name", "log", "date"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"{name}: expected a string, got {getattr(self, name)!r}")
        sizes = {"gravity_kgm": 6, "gravity_sigma_kgm": 6}
        lows = {"gravity_sigma_kgm": 0.0, "inertia_kgm2": 0.0, "inertia_sigma_kgm2": 0.0, "coulomb_n": 0.0,
                "coulomb_sigma_n": 0.0, "viscous_n_s_per_m": 0.0, "viscous_sigma_n_s_per_m": 0.0, "offset_sigma_n": 0.0,
                "rms_residual_nm": 0.0, "inflation": 1.0}
        for name in ("gravity_kgm", "gravity_sigma_kgm", "inertia_kgm2", "inertia_sigma_kgm2", "coulomb_n",
                     "coulomb_sigma_n", "viscous_n_s_per_m", "viscous_sigma_n_s_per_m", "offset_n", "offset_sigma_n",
                     "rms_residual_nm", "inflation"):
            v = getattr(self, name)
            n = sizes.get(name, 3)
            if isinstance(v, (str, bytes)) or not hasattr(v, "__len__") or len(v) != n:
                raise ValueError(f"{name}: expected {n} numbers, got {v!r}")
            strict = name == "inertia_kgm2"
            object.__setattr__(self, name, tuple(_finite(f"{name}[{k}]", x, lo=lows.get(name), strict=strict)
                                                 for k, x in enumerate(v)))
        s = self.samples
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 1:
            raise ValueError(f"samples: expected an integer ≥ 1, got {s!r}")
        object.__setattr__(self, "samples", int(s))
        object.__setattr__(self, "condition_number", _finite("condition_number", self.condition_number, lo=1.0))
        object.__setattr__(self, "cutoff_hz", _finite("cutoff_hz", self.cutoff_hz, lo=0.0, strict=True))
        object.__setattr__(self, "window_s", _finite("window_s", self.window_s, lo=0.0, strict=True))
        object.__setattr__(self, "stiction_band_m_s", _finite("stiction_band_m_s", self.stiction_band_m_s, lo=0.0))

    # -- applying it

    @property
    def friction(self) -> tuple[CylinderFriction, CylinderFriction, CylinderFriction]:
        """The seal friction per cylinder (boom, stick, bucket): Coulomb + viscous
        (`kinematics.friction.CylinderFriction`, stiction = Coulomb, v_ε its default)."""
        return tuple(CylinderFriction(c, b) for c, b in zip(self.coulomb_n, self.viscous_n_s_per_m))  # type: ignore[return-value]

    def machine(self, nominal: K.Machine) -> K.Machine:
        """``nominal`` with the identified gravity and inertia (module docstring).

        The masses stay nominal; the boom, stick and bucket CoGs move so that the lumps equal
        β_g, and their rotational inertias about the CoGs (`MassModel.inertia_kgm2`) are set
        so that `kinematics.dynamics.Inertia.of` gives β_J. Those are effective values: with a
        nominal mass that is not the true one, the CoG that carries the lump is not the true CoG
        either, and the inertia about it may even come out negative; what the estimator uses,
        g(q) and M(q), is exactly what was identified (M is checked positive definite).

        Raises
        ------
        CalibrationError
            If ``nominal`` is not the machine the calibration was fitted for (by name), a body
            has no mass to carry its lump, or M(q) would not be positive definite somewhere in
            the joint range.
        """
        if nominal.name != self.machine_name:
            raise CalibrationError(f"machine: the calibration is for {self.machine_name!r}, not {nominal.name!r}")
        ms, lk = nominal.mass, nominal.linkage
        m1, m2, m3 = ms.boom_kg, ms.stick_kg, ms.bucket_kg
        for name, mk in zip(JOINTS, (m1, m2, m3)):
            if not mk > 0.0:
                raise CalibrationError(f"machine: the {name} has no mass in {nominal.name!r}: its CoG cannot carry the "
                                       f"identified gravity")
        g = self.gravity_kgm
        c1 = ((g[0] - (m2 + m3) * lk.a1) / m1, g[1] / m1)
        c2 = ((g[2] - m3 * lk.a2) / m2, g[3] / m2)
        c3 = (g[4] / m3, g[5] / m3)
        J = self.inertia_kgm2
        inertia = (
            J[0] - m1 * (c1[0] ** 2 + c1[1] ** 2) - (m2 + m3) * lk.a1 ** 2,
            J[1] - m2 * (c2[0] ** 2 + c2[1] ** 2) - m3 * lk.a2 ** 2,
            J[2] - m3 * (c3[0] ** 2 + c3[1] ** 2),
        )
        mass = dataclasses.replace(ms, boom_x=c1[0], boom_y=c1[1], stick_x=c2[0], stick_y=c2[1], bucket_x=c3[0],
                                   bucket_y=c3[1], inertia_kgm2=inertia)
        out = with_mass_model(nominal, mass)
        out = dataclasses.replace(out, source=f"{nominal.source} (calibrated: {self.log})" if nominal.source
                                  else f"calibrated: {self.log}")
        # M(q) = Sᵀ D(q2, q3) S must stay positive definite over the joint range
        from kinematics.dynamics import mass_matrix

        c = Inertia.of(out)
        for q2 in np.linspace(nominal.q_min[1], nominal.q_max[1], 13):
            for q3 in np.linspace(nominal.q_min[2], nominal.q_max[2], 13):
                if not np.linalg.eigvalsh(np.array(mass_matrix(c, (0.0, q2, q3))))[0] > 0.0:
                    raise CalibrationError(
                        f"inertia: the identified inertia ({', '.join(f'{v:.6g}' for v in J)} kg·m²) with the gravity "
                        f"lumps makes the mass matrix indefinite at q2 = {math.degrees(q2):.0f}°, q3 = {math.degrees(q3):.0f}°")
        return out

    # -- the file

    def to_toml(self) -> str:
        """The file's text (module docstring: file format)."""
        def num(v: float) -> str:
            return repr(float(v))

        def pair(key: str, v: float, s: float) -> list[str]:
            return [f"{key} = {num(v)}", f"{key}_sigma = {num(s)}"]

        lines = [
            "# digloop calibration (digloop.calibrate): identified from a free-motion log",
            f"schema = {SCHEMA}",
            f"machine = {json.dumps(self.machine_name, ensure_ascii=False)}",
            f"log = {json.dumps(self.log, ensure_ascii=False)}",
            f"date = {json.dumps(self.date)}",
            "",
            "[gravity]   # kg·m, mass × CoG lumps in the D-H body frames",
        ]
        for k, v, s in zip(GRAVITY_KEYS, self.gravity_kgm, self.gravity_sigma_kgm):
            lines += pair(k, v, s)
        lines += ["", "[inertia]   # kg·m², about each joint, the distal masses at the next joint"]
        for k, v, s in zip(INERTIA_KEYS, self.inertia_kgm2, self.inertia_sigma_kgm2):
            lines += pair(k, v, s)
        for i, j in enumerate(JOINTS):
            lines += ["", f"[friction.{j}]"]
            lines += pair("coulomb_n", self.coulomb_n[i], self.coulomb_sigma_n[i])
            lines += pair("viscous_n_s_per_m", self.viscous_n_s_per_m[i], self.viscous_sigma_n_s_per_m[i])
        lines += ["", "[offset]    # N, the transducers' zero error as a ram force (diagnostic, not applied)"]
        for i, j in enumerate(JOINTS):
            lines += pair(f"{j}_n", self.offset_n[i], self.offset_sigma_n[i])
        lines += ["", "[fit]", f"samples = {self.samples}", f"condition_number = {num(self.condition_number)}"]
        lines += [f"{j}_rms_nm = {num(v)}" for j, v in zip(JOINTS, self.rms_residual_nm)]
        lines += [f"{j}_inflation = {num(v)}" for j, v in zip(JOINTS, self.inflation)]
        lines += [f"cutoff_hz = {num(self.cutoff_hz)}", f"window_s = {num(self.window_s)}",
                  f"stiction_band_m_s = {num(self.stiction_band_m_s)}", ""]
        return "\n".join(lines)

    def save(self, path: str | Path) -> None:
        """Write the file atomically (`envelope.store.atomic_write`)."""
        text = self.to_toml().encode("utf-8")
        atomic_write(path, lambda f: f.write(text))


def calibration_from_dict(data: dict, src: str = "<calibration>") -> Calibration:
    """Build and check a `Calibration` from a parsed file (module docstring: file format).

    Raises
    ------
    CalibrationError
        Naming ``src`` and the dotted key: unknown or missing keys, wrong types, non-finite
        values, negative σ or friction, non-positive inertia, another schema.
    """
    def err(key: str, problem: str) -> CalibrationError:
        return CalibrationError(f"{src}: {key}: {problem}")

    def table(t: object, where: str, keys: tuple[str, ...]) -> dict:
        if not isinstance(t, dict):
            raise err(where, f"expected a table, got {t!r}")
        for k in t:
            if k not in keys:
                raise err(f"{where}.{k}" if where else k, f"unknown key (allowed: {', '.join(keys)})")
        for k in keys:
            if k not in t:
                raise err(f"{where}.{k}" if where else k, "missing")
        return t

    def number(t: dict, where: str, key: str, lo: float | None = None, strict: bool = False) -> float:
        try:
            return _finite(key, t[key], lo=lo, strict=strict)
        except ValueError as e:
            raise err(f"{where}.{key}", str(e).partition(": ")[2]) from None

    def valued(keys: tuple[str, ...]) -> tuple[str, ...]:
        return tuple(x for k in keys for x in (k, f"{k}_sigma"))

    table(data, "", _TOP_KEYS)
    schema = data["schema"]
    if isinstance(schema, bool) or schema != SCHEMA:
        raise err("schema", f"only schema {SCHEMA} is supported, got {schema!r}")
    for k in ("machine", "log", "date"):
        if not isinstance(data[k], str):
            raise err(k, f"expected a string, got {data[k]!r}")
    g = table(data["gravity"], "gravity", valued(GRAVITY_KEYS))
    gravity = tuple(number(g, "gravity", k) for k in GRAVITY_KEYS)
    gravity_s = tuple(number(g, "gravity", f"{k}_sigma", 0.0) for k in GRAVITY_KEYS)
    t = table(data["inertia"], "inertia", valued(INERTIA_KEYS))
    inertia = tuple(number(t, "inertia", k, 0.0, True) for k in INERTIA_KEYS)
    inertia_s = tuple(number(t, "inertia", f"{k}_sigma", 0.0) for k in INERTIA_KEYS)
    fr = table(data["friction"], "friction", JOINTS)
    fric = {}
    for j in JOINTS:
        where = f"friction.{j}"
        t = table(fr[j], where, valued(_FRICTION_KEYS))
        fric[j] = tuple(number(t, where, k, 0.0) for k in valued(_FRICTION_KEYS))
    off_keys = tuple(f"{j}_n" for j in JOINTS)
    t = table(data["offset"], "offset", valued(off_keys))
    offset = tuple(number(t, "offset", k) for k in off_keys)
    offset_s = tuple(number(t, "offset", f"{k}_sigma", 0.0) for k in off_keys)
    t = table(data["fit"], "fit", _FIT_KEYS)
    samples = t["samples"]
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise err("fit.samples", f"expected an integer ≥ 1, got {samples!r}")
    return Calibration(
        machine_name=data["machine"], log=data["log"], date=data["date"],
        gravity_kgm=gravity, gravity_sigma_kgm=gravity_s,  # type: ignore[arg-type]
        inertia_kgm2=inertia, inertia_sigma_kgm2=inertia_s,  # type: ignore[arg-type]
        coulomb_n=tuple(fric[j][0] for j in JOINTS), coulomb_sigma_n=tuple(fric[j][1] for j in JOINTS),  # type: ignore[arg-type]
        viscous_n_s_per_m=tuple(fric[j][2] for j in JOINTS),  # type: ignore[arg-type]
        viscous_sigma_n_s_per_m=tuple(fric[j][3] for j in JOINTS),  # type: ignore[arg-type]
        offset_n=offset, offset_sigma_n=offset_s,  # type: ignore[arg-type]
        samples=samples,
        condition_number=number(t, "fit", "condition_number", 1.0),
        rms_residual_nm=tuple(number(t, "fit", f"{j}_rms_nm", 0.0) for j in JOINTS),  # type: ignore[arg-type]
        inflation=tuple(number(t, "fit", f"{j}_inflation", 1.0) for j in JOINTS),  # type: ignore[arg-type]
        cutoff_hz=number(t, "fit", "cutoff_hz", 0.0, True),
        window_s=number(t, "fit", "window_s", 0.0, True),
        stiction_band_m_s=number(t, "fit", "stiction_band_m_s", 0.0),
    )


def load_calibration(path: str | Path, machine: K.Machine | None = None) -> Calibration:
    """Read a calibration file (module docstring: file format).

    Parameters
    ----------
    path : str or pathlib.Path
    machine : kinematics.Machine, optional
        If given, the calibration must be for it (by name), and must apply to it
        (`Calibration.machine`).

    Raises
    ------
    CalibrationError
        Naming the file and the key or line at fault (or the machine); a file larger than
        `MAX_FILE_BYTES` is refused while it is read.
    """
    path = Path(path)
    try:
        data = read_toml_file(path, MAX_FILE_BYTES, "calibration file")
    except TextFileError as e:
        raise CalibrationError(f"{path}: {e}") from None
    cal = calibration_from_dict(data, str(path))
    if machine is not None:
        try:
            cal.machine(machine)
        except CalibrationError as e:
            raise CalibrationError(f"{path}: {e}") from None
    return cal


def calibration_from_fit(fit: Fit, machine: K.Machine, log: str, date: str | None = None) -> Calibration:
    """The `Calibration` of a fit: friction that came out negative within 3σ of 0 is 0.

    Raises
    ------
    CalibrationError
        If a friction coefficient is negative beyond 3σ (the log does not fit the model), or
        the inertia does not apply to ``machine`` (`Calibration.machine`).
    """
    th, sd = fit.theta, fit.sigma
    fr = []
    for i, j in enumerate(JOINTS):
        vals = []
        for k, (word, unit) in enumerate((("Coulomb friction", "N"), ("viscous friction", "N·s/m"))):
            v, s = float(th[_N_RB + 3 * i + k]), float(sd[_N_RB + 3 * i + k])
            if v < 0.0:
                if v < -3.0 * s:
                    raise CalibrationError(
                        f"{log}: the {j} cylinder's {word} came out negative ({v:.4g} ± {s:.2g} {unit}): the log does "
                        f"not fit the free-motion model (soil, a probe or an end stop loading the arm?)")
                v = 0.0
            vals.append((v, s))
        fr.append(vals)
    if date is None:
        date = datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z")
    g = slice(0, 6)
    cal = Calibration(
        machine_name=machine.name, log=log, date=date,
        gravity_kgm=tuple(float(v) for v in th[g]), gravity_sigma_kgm=tuple(float(v) for v in sd[g]),  # type: ignore[arg-type]
        inertia_kgm2=tuple(float(v) for v in th[6:9]), inertia_sigma_kgm2=tuple(float(v) for v in sd[6:9]),  # type: ignore[arg-type]
        coulomb_n=tuple(f[0][0] for f in fr), coulomb_sigma_n=tuple(f[0][1] for f in fr),  # type: ignore[arg-type]
        viscous_n_s_per_m=tuple(f[1][0] for f in fr), viscous_sigma_n_s_per_m=tuple(f[1][1] for f in fr),  # type: ignore[arg-type]
        offset_n=tuple(float(th[_N_RB + 3 * i + 2]) for i in range(3)),  # type: ignore[arg-type]
        offset_sigma_n=tuple(float(sd[_N_RB + 3 * i + 2]) for i in range(3)),  # type: ignore[arg-type]
        samples=int(sum(fit.rows)), condition_number=fit.condition_number, rms_residual_nm=fit.rms_residual_nm,
        inflation=fit.inflation, cutoff_hz=fit.cutoff_hz, window_s=fit.window_s, stiction_band_m_s=fit.stiction_band_m_s,
    )
    try:
        cal.machine(machine)
    except CalibrationError as e:
        raise CalibrationError(f"{log}: {e}") from None
    return cal


def read_free_motion_log(path: str | Path, machine: K.Machine):
    """The time, strokes and pressures (Pa) of a log for `fit_arrays` (`digloop.offline.read_log`:
    CSV or Parquet, Pa or V columns). A run log (`runlog`) must be of ``machine`` and
    not of a dig (the soil loads the bucket there).

    Returns
    -------
    tuple
        ``(time_s, lengths_m, p_cap_pa, p_rod_pa)``, arrays of shape (N,) and (N, 3).

    Raises
    ------
    CalibrationError
        For a log of another machine, of a dig, or of an excitation shorter than
        `EXCITE_MIN_DURATION_S`; `digloop.offline.LogError` for a log that cannot be read
        (naming file, column and row).
    """
    from . import offline
    from runlog import table_meta

    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"{path}: no such file")
    log = offline.read_log(path)
    if path.suffix.lower() == ".parquet":
        import pyarrow.parquet as pq

        schema = pq.read_schema(path)
        meta = table_meta(schema.empty_table())
        if meta.get("machine") not in (None, machine.name):
            raise CalibrationError(f"{path}: machine: the log was recorded on {meta['machine']!r}, not {machine.name!r}")
        if meta.get("format") == "digloop-runlog" and meta.get("run") != "excitation" and "summary" in meta:
            raise CalibrationError(f"{path}: a dig's run log (the soil loads the bucket): a calibration needs a "
                                   f"free-motion run (digloop excite)")
        length = (meta.get("excitation") or {}).get("duration_s") if meta.get("run") == "excitation" else None
        if isinstance(length, (int, float)) and length < EXCITE_MIN_DURATION_S:
            raise CalibrationError(f"{path}: an excitation of {length:g} s: a calibration needs one of at least "
                                   f"{EXCITE_MIN_DURATION_S:g} s (digloop excite --duration)")
    cap, rod = log.cap, log.rod
    if log.pressure_unit == "V":
        cap = np.stack([machine.cap_cal[i].to_pa(log.cap[:, i]) for i in range(3)], axis=1)
        rod = np.stack([machine.rod_cal[i].to_pa(log.rod[:, i]) for i in range(3)], axis=1)
    return log.time_s, log.lengths_m, cap, rod


def calibrate_log(
    path: str | Path,
    machine: K.Machine,
    *,
    cutoff_hz: float = CUTOFF_HZ,
    window_s: float = WINDOW_S,
    stiction_band_m_s: float = STICTION_BAND_M_S,
    date: str | None = None,
) -> tuple[Calibration, Fit]:
    """Calibrate ``machine`` from the free-motion log at ``path`` (module docstring).

    Parameters
    ----------
    path : str or pathlib.Path
        The log (`read_free_motion_log`).
    machine : kinematics.Machine
        The nominal machine the log was recorded on.
    cutoff_hz, window_s, stiction_band_m_s : float
        The fit's settings (`fit_arrays`).
    date : str, optional
        When it was fitted (ISO 8601); default now (UTC).

    Returns
    -------
    calibration : Calibration
    fit : Fit
        The fit behind it (all 18 parameters and their covariance).

    Raises
    ------
    CalibrationError
        For a log that does not excite what is identified, or does not fit the model (the
        message names the file and what is missing); `digloop.offline.LogError` for a log that
        cannot be read.
    """
    t, L, pc, pr = read_free_motion_log(path, machine)
    fit = fit_arrays(machine, t, L, pc, pr, cutoff_hz=cutoff_hz, window_s=window_s, stiction_band_m_s=stiction_band_m_s,
                     source=str(path))
    return calibration_from_fit(fit, machine, str(path), date), fit


# ---------------------------------------------------------------------------------------------
# The command line: ``digloop excite`` and ``digloop calibrate``


def add_parsers(subparsers) -> None:
    """Register ``excite`` and ``calibrate`` on a CLI's subparsers (``digloop.cli.build_parser``).

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        What ``ArgumentParser.add_subparsers`` returned.
    """
    from ._args import add_out, number

    p = subparsers.add_parser("excite", help="a scripted free-motion run in the simulator, for a calibration",
                              description="Drive the simulated arm through its range in the air (multi-sine ram-length "
                                          "references, the controller's servo loops) and record the run log a "
                                          "calibration is fitted to.")
    p.add_argument("--scenario", default="free_motion",
                   help="scenario with the soil disabled (default: free_motion)")
    p.add_argument("--machine", help="machine TOML file or shipped machine name (default: the scenario's)")
    p.add_argument("--seed", type=_seed_arg, help="replaces the scenario's seed (an integer from 0 to 2³² − 1)")
    p.add_argument("--duration", type=number(EXCITE_MIN_DURATION_S, EXCITE_MAX_DURATION_S, "seconds"),
                   default=EXCITE_DURATION_S,
                   help=f"simulated seconds, {EXCITE_MIN_DURATION_S:g} (the shortest a calibration takes) to "
                        f"{EXCITE_MAX_DURATION_S:g} (default: {EXCITE_DURATION_S:g})")
    add_out(p, "the run log to write (.parquet)", required=True, old="--output")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    p.set_defaults(func=cmd_excite)
    p = subparsers.add_parser("calibrate", help="gravity, inertia and seal friction from a free-motion log",
                              description="Identify the mass × CoG lumps, inertia and cylinder friction (Coulomb + "
                                          "viscous) from a free-motion log by least squares, with their "
                                          "uncertainties, and write them as a calibration file (TOML).")
    p.add_argument("log", help="the free-motion log: a run log of digloop excite, or a .csv/.parquet log of "
                               "strokes and pressures (digloop estimate's columns)")
    p.add_argument("--machine", help="machine TOML file or shipped machine name (default: the log's, else the "
                                     "embedded default)")
    add_out(p, "the calibration file to write (.toml)", required=True, old="--output")
    p.add_argument("--json", action="store_true", help="print the calibration as one JSON object")
    p.set_defaults(func=cmd_calibrate)


def cmd_excite(args: argparse.Namespace) -> int:
    """Run ``digloop excite``: 0 on success; 2 with one line on stderr for a bad scenario,
    machine or output.

    Parameters
    ----------
    args : argparse.Namespace
        ``scenario``, ``machine``, ``seed``, ``duration``, ``out``, ``quiet``, ``json`` (`add_parsers`).
    """
    from tqdm import tqdm

    from sim.scenario import ScenarioError, load_scenario

    from ._args import fail, out_file_error
    from runlog.jsonout import dumps
    from runlog import write_run_log

    out = Path(args.out)
    if (e := out_file_error(args.out)) is not None:
        return fail(e)
    try:
        sc = load_scenario(args.scenario)
        check_free_motion(sc)  # before the progress bar: a bad scenario is one line
        m = None if args.machine is None else K.find_machine(args.machine)
        source = args.machine if args.machine is not None else (sc.machine if isinstance(sc.machine, str) else str(sc.machine))
        with tqdm(total=args.duration, desc="excitation", unit="s", disable=args.quiet or args.json) as bar:
            table, s = run_excitation(sc, m, args.seed, args.duration, machine_source=source, progress=bar.update)
        write_run_log(table, out)
    except (ScenarioError, CalibrationError, K.MachineError) as e:
        return fail(e)
    except OSError as e:
        return fail(ValueError(f"-o/--out: cannot write {str(out)!r} ({e.strerror or e})"))
    if args.json:
        print(dumps({**s._asdict(), "output": str(out)}))
        return 0
    end = "stopped by the supervisor: " + ", ".join(s.stop_reasons) if s.stopped else "done"
    print(f"excite: scenario {s.scenario}, machine {s.machine}, seed {s.seed} — {end} at t = {s.duration_s:.1f} s "
          f"({s.wall_s:.1f} s wall); run log {out}")
    for i, j in enumerate(JOINTS):
        print(f"  {j:<7} range {s.range_frac[i] * 100:5.1f} % of the joint's, fastest {s.speed_max_m_s[i] * 1e3:4.0f} mm/s, "
              f"tracking RMS {s.tracking_rms_m[i] * 1e3:4.1f} mm")
    print(f"next: digloop calibrate {out} -o CALIB.toml")
    return 0


def _log_machine_source(log: str) -> str | None:
    """The shipped name or file of the machine a run log was recorded on, if it says."""
    if Path(log).suffix.lower() != ".parquet" or not Path(log).is_file():
        return None
    import pyarrow as pa
    import pyarrow.parquet as pq

    from runlog import table_meta

    try:
        return table_meta(pq.read_schema(log).empty_table()).get("machine_source")
    except (OSError, pa.ArrowException):  # an unreadable file is read_log's to report
        return None


def cmd_calibrate(args: argparse.Namespace) -> int:
    """Run ``digloop calibrate``: 0 on success; 2 with one line on stderr for a log that cannot
    be read or calibrated from, a bad machine or output.

    Parameters
    ----------
    args : argparse.Namespace
        ``log``, ``machine``, ``out``, ``json`` (`add_parsers`).
    """
    from . import offline
    from ._args import fail, out_file_error
    from runlog.jsonout import dumps

    out = Path(args.out)
    if (e := out_file_error(args.out)) is not None:
        return fail(e)
    t0 = time.perf_counter()
    try:
        m = K.find_machine(args.machine if args.machine is not None else _log_machine_source(args.log))
        cal, _ = calibrate_log(args.log, m)
        cal.save(out)
    except (CalibrationError, offline.LogError, K.MachineError) as e:
        return fail(e)
    except OSError as e:
        return fail(ValueError(f"-o/--out: cannot write {str(out)!r} ({e.strerror or e})"))
    wall = time.perf_counter() - t0
    if args.json:
        print(dumps({**dataclasses.asdict(cal), "output": str(out), "seconds": wall}))
        return 0
    _print_calibration(cal, out, wall)
    return 0


def _print_calibration(cal: Calibration, out: Path, wall: float) -> None:
    print(f"calibrate: {cal.samples} rows of {cal.log} (machine {cal.machine_name}) in {wall:.1f} s, "
          f"condition number {cal.condition_number:.0f}; written to {out}")
    print("  gravity (mass × CoG lumps, kg·m)")
    for k, v, s in zip(GRAVITY_KEYS, cal.gravity_kgm, cal.gravity_sigma_kgm):
        print(f"    {k:<15} {v:10.1f} ± {s:.1f}")
    print("  inertia about the joints (kg·m²)")
    for k, v, s in zip(INERTIA_KEYS, cal.inertia_kgm2, cal.inertia_sigma_kgm2):
        print(f"    {k:<15} {v:10.1f} ± {s:.1f}")
    print("  seal friction: Coulomb (N), viscous (N·s/m); residual RMS (N·m)")
    for i, j in enumerate(JOINTS):
        print(f"    {j:<7} {cal.coulomb_n[i]:8.0f} ± {cal.coulomb_sigma_n[i]:<6.0f} {cal.viscous_n_s_per_m[i]:9.0f} ± "
              f"{cal.viscous_sigma_n_s_per_m[i]:<7.0f} residual {cal.rms_residual_nm[i]:7.0f}")


__all__ = [
    "CUTOFF_HZ", "END_MARGIN_FRAC", "EXCITE_DURATION_S", "EXCITE_FADE_S", "EXCITE_MAX_DURATION_S", "EXCITE_MIN_DURATION_S", "EXCITE_HARMONICS", "EXCITE_SPEED_FRAC",
    "EXCITE_STROKE_BAND", "EXCITE_SWEEP_FRAC", "FILTER_ORDER", "GRAVITY_KEYS", "INERTIA_KEYS", "JOINTS", "MAX_ABS_VALUE", "MAX_CONDITION", "MAX_FILE_BYTES",
    "MIN_FAST_S", "MIN_RANGE_FRAC", "MIN_SPEED_M_S", "OFFSET_PRIOR_FRAC", "SCHEMA", "STICTION_BAND_M_S", "WINDOW_S",
    "Calibration", "CalibrationError", "ExcitationDesign", "ExcitationSummary", "Fit", "add_parsers", "calibrate_log",
    "calibration_from_dict", "calibration_from_fit", "check_free_motion", "cmd_calibrate", "cmd_excite", "excitation_design", "fit_arrays",
    "known_machine", "load_calibration", "read_free_motion_log", "regressor", "rigid_body_parameters", "run_excitation",
]
