"""kinematics.dynamics: the fused inertial torque equals M q̈ + C q̇, and the kernel fed with the
pose record's cos/sin (the plant's route) equals `mass_matrix` / `bias_torques` (M and C q̇
themselves are checked against body velocities and the Lagrangian in test_arm.py, through
`sim.ArmModel`). Also kinematics.linalg, the small solves of the plant step and the statics."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import kinematics as K
from kinematics.dynamics import Inertia, bias_torques, inertia_kernel, inertia_terms, inertial_torques, mass_matrix
from kinematics.fused import pose_terms
from kinematics.linalg import solve2, solve3

from conftest import MACHINES, assert_close, examples, joint_fractions, pose_at

_RATE = st.floats(-1.5, 1.5, allow_nan=False)


@settings(max_examples=examples(100), deadline=None)
@given(name=st.sampled_from(MACHINES), frac=joint_fractions(), qd=st.tuples(_RATE, _RATE, _RATE),
       qdd=st.tuples(_RATE, _RATE, _RATE), payload=st.floats(0.0, 3000.0))
def test_inertial_torques_equal_mass_matrix_times_qdd_plus_bias(name, frac, qd, qdd, payload):
    m = K.shipped_machine(name)
    c = Inertia.of(m)
    q = pose_at(m, frac)
    want = np.array(mass_matrix(c, q, payload)) @ np.array(qdd) + np.array(bias_torques(c, q, qd, payload))
    got = inertial_torques(c, q[1], q[2], qd, qdd, payload)
    assert_close(got, want, rtol=1e-12, atol=1e-9, what="M q̈ + C q̇")


def test_inertia_does_not_depend_on_the_boom_angle():
    m = K.default_machine()
    c = Inertia.of(m)
    q = np.array(m.q_ref)
    for dq1 in (-0.4, 0.3):
        assert_close(mass_matrix(c, q + (dq1, 0, 0)), mass_matrix(c, q), rtol=1e-13, what="M(q1)")


@settings(max_examples=examples(100), deadline=None)
@given(name=st.sampled_from(MACHINES), frac=joint_fractions(), qd=st.tuples(_RATE, _RATE, _RATE),
       payload=st.floats(0.0, 3000.0))
def test_kernel_on_the_pose_records_cos_sin_matches_mass_matrix_and_bias(name, frac, qd, payload):
    """`sim.arm` feeds `inertia_terms` cos/sin of q2, q3 formed from the absolute angles of
    `kinematics.fused.PoseTerms`; that route gives `mass_matrix` and `bias_torques`."""
    m = K.shipped_machine(name)
    c = Inertia.of(m)
    q = pose_at(m, frac)
    g = pose_terms(m)(*q)
    cq2, sq2 = g.c1 * g.c12 + g.s1 * g.s12, g.c1 * g.s12 - g.s1 * g.c12
    cq3, sq3 = g.c12 * g.c123 + g.s12 * g.s123, g.c12 * g.s123 - g.s12 * g.c123
    cq23, sq23 = g.c1 * g.c123 + g.s1 * g.s123, g.c1 * g.s123 - g.s1 * g.c123
    m11, m12, m13, m22, m23, m33, h1, h2, h3 = inertia_terms(c, cq2, sq2, cq3, sq3, cq23, sq23, *qd, payload)
    M = mass_matrix(c, q, payload)
    assert_close(((m11, m12, m13), (m12, m22, m23), (m13, m23, m33)), M, rtol=1e-12, atol=1e-9, what="M")
    assert_close((h1, h2, h3), bias_torques(c, q, qd, payload), rtol=1e-12, atol=1e-9, what="C q̇")


@settings(max_examples=examples(100), deadline=None)
@given(name=st.sampled_from(MACHINES), frac=joint_fractions(), qd=st.tuples(_RATE, _RATE, _RATE),
       payload=st.floats(0.0, 3000.0))
def test_fused_kernel_is_inertia_terms_bit_for_bit(name, frac, qd, payload):
    """`inertia_kernel` (the plant step's) repeats `inertia_dx` + `inertia_terms` operation by
    operation: the same floats, not merely close ones (a reordered sum would show here)."""
    m = K.shipped_machine(name)
    c = Inertia.of(m)
    q2, q3 = pose_at(m, frac)[1:]
    trig = (math.cos(q2), math.sin(q2), math.cos(q3), math.sin(q3), math.cos(q2 + q3), math.sin(q2 + q3))
    assert inertia_kernel(c)(*trig, *qd, payload) == inertia_terms(c, *trig, *qd, payload)


# ------------------------------------------------------------------------------------ linalg


def test_small_solves_match_numpy():
    rng = np.random.default_rng(17)
    for _ in range(200):
        A = rng.normal(size=(3, 3)) + 3.0 * np.eye(3)
        b = rng.normal(size=3) * 1e3
        assert_close(solve3(*A.ravel(), *b), np.linalg.solve(A, b), rtol=1e-12, atol=1e-9, what="solve3")
        assert_close(solve2(*A[:2, :2].ravel(), *b[:2]), np.linalg.solve(A[:2, :2], b[:2]),
                     rtol=1e-12, atol=1e-9, what="solve2")


def test_singular_small_solves_give_nan():
    """An exactly singular matrix (or a NaN entry) gives NaN, never ZeroDivisionError."""
    nan = float("nan")
    assert np.isnan(solve2(1.0, 2.0, 2.0, 4.0, 1.0, 1.0)).all()
    assert np.isnan(solve2(nan, 0.0, 0.0, 1.0, 1.0, 1.0)).all()
    assert np.isnan(solve3(1.0, 2.0, 3.0, 2.0, 4.0, 6.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0)).all()
    assert np.isnan(solve3(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, nan, 1.0, 1.0, 1.0)).all()
