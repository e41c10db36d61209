"""kinematics.dynamics: the fused inertial torque equals M q̈ + C q̇ (M and C q̇ themselves are
checked against body velocities and the Lagrangian in test_arm.py, through `sim.ArmModel`)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import kinematics as K
from kinematics.dynamics import Inertia, bias_torques, inertial_torques, mass_matrix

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
