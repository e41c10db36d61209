"""controller.inertial: joint rates and accelerations from the link IMUs, against the
simulator's rigid-body chain (`sim.imu.link_motion`, itself held to finite differences of the
pin positions in tests/test_imu.py)."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

import kinematics as K
from controller.inertial import ImuGeometry, imu_accelerations, joint_rates
from kinematics.fused import pose_terms
from sim.imu import ImuMount, imu_truth, link_motion

from conftest import assert_close

M = K.default_machine()
TERMS = pose_terms(M)
MOUNTS = ((2.1, 0.25, 0.03), (1.2, -0.1, -0.02), (0.3, 0.05, 0.01))
GEOM = ImuGeometry(M, MOUNTS)


def _frac(lo, hi):
    return st.floats(0.05, 0.95).map(lambda u: lo + u * (hi - lo))


@settings(max_examples=60, deadline=None)
@given(st.tuples(*(_frac(M.q_min[i], M.q_max[i]) for i in range(3))),
       st.tuples(*(st.floats(-0.8, 0.8) for _ in range(3))),
       st.tuples(*(st.floats(-3.0, 3.0) for _ in range(3))))
def test_exact_readings_give_the_joint_motion(q, qd, qdd):
    """Noise-free readings of IMUs at arbitrary mounts (angles known), with the true q̈ as the
    prior: the joint rates and accelerations come back to 1e-9, and each IMU's parity residual
    (the specific force along its radius the rigid body does not explain) vanishes."""
    terms = TERMS(*q)
    motion = link_motion(M.linkage, q, qd, qdd)
    reads = [imu_truth(body, ImuMount(*mt)) for body, mt in zip(motion, MOUNTS)]
    w = tuple(r.gyro_rad_s for r in reads)
    fx = tuple(r.accel_x_m_s2 for r in reads)
    fy = tuple(r.accel_y_m_s2 for r in reads)
    assert_close(joint_rates(terms, w), qd, atol=1e-9, what="q̇")
    got, rho = imu_accelerations(GEOM, terms, q[2], w, fx, fy, qd, qdd)
    assert_close(got, qdd, atol=2e-5 * (1 + max(abs(v) for v in qd) ** 2), what="q̈")
    # the parity residual: what the rigid body leaves of the specific force along each radius
    assert_close(rho, (0.0, 0.0, 0.0), atol=2e-5 * (1 + max(abs(v) for v in qd) ** 2), what="ρ")


def test_an_unknown_mounting_angle_is_an_offset_of_g_delta_along_r():
    """A 1° mounting error δ the controller does not know shifts the boom's q̈ at rest by
    −δ (g_b · r) / |r|² (g_b gravity's reading in the body frame): at most g·δ/|r|, 0.08 rad/s²
    at 2.1 m — what the observers' bias state must absorb (exactly: the reading of gravity
    turned by δ, projected)."""
    q, qd, qdd = M.q_ref, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    motion = link_motion(M.linkage, q, qd, qdd)
    off = math.radians(1.0)
    reads = [imu_truth(body, ImuMount(mt[0], mt[1], mt[2] + off)) for body, mt in zip(motion, MOUNTS)]
    got, _ = imu_accelerations(GEOM, TERMS(*q), q[2], tuple(r.gyro_rad_s for r in reads),
                               tuple(r.accel_x_m_s2 for r in reads), tuple(r.accel_y_m_s2 for r in reads), qd, qdd)
    rx, ry = MOUNTS[0][0], MOUNTS[0][1]
    gb = (K.G_ACC * math.sin(q[0]), K.G_ACC * math.cos(q[0]))
    # u = R(−δ) g_b − g_b, α = u · r⊥ / |r|²  (≈ −δ (g_b · r) / |r|² to first order)
    ux = math.cos(off) * gb[0] + math.sin(off) * gb[1] - gb[0]
    uy = -math.sin(off) * gb[0] + math.cos(off) * gb[1] - gb[1]
    expected = (-ry * ux + rx * uy) / (rx * rx + ry * ry)
    assert math.isclose(got[0], expected, rel_tol=1e-6)
    assert abs(got[0]) <= K.G_ACC * off / math.hypot(rx, ry)


def test_mounts_are_validated():
    import pytest

    with pytest.raises(ValueError, match="^imu_mounts: "):
        ImuGeometry(M, ((0.0, 0.0, 0.0),) * 3)
    with pytest.raises(ValueError, match="^imu_mounts: "):
        ImuGeometry(M, ((1.0, 0.0),) * 3)
    with pytest.raises(ValueError, match="^imu_mounts: "):
        ImuGeometry(M, ((1.0, math.nan, 0.0),) * 3)
    assert ImuGeometry(M).imu_mounts[0] == (0.5 * M.linkage.a1, 0.0, 0.0)
