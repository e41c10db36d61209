"""Statics identities: virtual work, wrench ↔ ram forces, partial-sensor estimates, joint
reactions, gravity = ∇V, batch twins."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import kinematics as K
from kinematics import batch
from conftest import assert_close, examples, joint_fractions, pose_at, seeded_poses

forces = st.tuples(*[st.floats(-5e5, 5e5, allow_nan=False)] * 3)
payloads = st.floats(0.0, 3000.0, allow_nan=False)


@settings(max_examples=examples(100), deadline=None)
@given(frac=joint_fractions(), f=forces, payload=payloads, seed=st.integers(0, 2**31))
def test_virtual_work(machine, frac, f, payload, seed):
    """Σ f_i dL_i + Fᵀ dx = dV for the wrench the ram forces imply (power balance)."""
    frac = tuple(min(max(u, 0.01), 0.99) for u in frac)
    q = np.array(pose_at(machine, frac))
    dq = np.random.default_rng(seed).normal(size=3) * 1e-5
    w = K.tool_wrench(machine, q, f, payload_kg=payload)
    qa, qb = q - dq / 2, q + dq / 2
    dL = np.subtract(K.ram_lengths(machine, qb), K.ram_lengths(machine, qa))
    dx = np.subtract(K.forward(machine, qb), K.forward(machine, qa))
    dV = K.potential_energy(machine, qb, payload) - K.potential_energy(machine, qa, payload)
    work = float(np.dot(f, dL) + np.dot(w, dx))
    scale = (np.abs(f) @ np.abs(dL)) + np.abs(w) @ np.abs(dx) + abs(dV) + 1e-9
    assert abs(work - dV) <= 1e-6 * scale, (work, dV)


@settings(max_examples=examples(100), deadline=None)
@given(frac=joint_fractions(), payload=payloads)
def test_gravity_is_gradient_of_potential(machine, frac, payload):
    q = np.array(pose_at(machine, frac))
    g = K.gravity_torques(machine, q, payload)
    h = 1e-6
    fd = [
        (K.potential_energy(machine, q + h * e, payload) - K.potential_energy(machine, q - h * e, payload)) / (2 * h)
        for e in np.eye(3)
    ]
    assert_close(g, fd, rtol=1e-6, atol=1e-3, what="g(q)")


@settings(max_examples=examples(100), deadline=None)
@given(
    frac=joint_fractions(),
    w=st.tuples(st.floats(-2e5, 2e5), st.floats(-2e5, 2e5), st.floats(-5e4, 5e4)),
    payload=payloads,
    gravity=st.booleans(),
)
def test_wrench_ram_forces_round_trip(machine, frac, w, payload, gravity):
    q = pose_at(machine, frac)
    f = K.ram_forces_for_wrench(machine, q, w, gravity=gravity, payload_kg=payload)
    back = K.tool_wrench(machine, q, f, gravity=gravity, payload_kg=payload)
    assert_close(back, w, atol=1e-4, rtol=1e-9, what="wrench round trip")


def test_two_and_one_sensor_estimates_equal_three_when_assumption_holds(machine):
    rng = np.random.default_rng(5)
    for q in seeded_poses(machine, 200, seed=6):
        fx, fy = rng.uniform(-1.5e5, 1.5e5, size=2)
        payload = float(rng.uniform(0, 2000))
        f = K.ram_forces_for_wrench(machine, q, (fx, fy, 0.0), payload_kg=payload)
        three = K.tool_wrench(machine, q, f, payload_kg=payload)
        assert_close(three, (fx, fy, 0.0), atol=1e-4)
        # Hemami: boom + stick; seed 000 case b: stick + bucket; and boom + bucket
        for pair in ((0, 1), (1, 2), (0, 2)):
            drop = ({0, 1, 2} - set(pair)).pop()
            partial = list(f)
            partial[drop] = math.nan
            two = K.tool_force_two(machine, q, partial, cylinders=pair, payload_kg=payload)
            assert_close(two, (fx, fy, 0.0), atol=1e-3, rtol=1e-7, what=f"pair {pair}")
        # seed 000 case a: the bucket cylinder alone with the direction known
        one = K.tool_force_along(machine, q, f[2], 2, math.atan2(fy, fx), payload_kg=payload)
        assert_close(one, (fx, fy, 0.0), atol=1e-3, rtol=1e-7, what="bucket alone")


def test_two_sensor_estimate_biased_when_moment_present(machine):
    """The Mz = 0 assumption is what makes two sensors enough: with a moment it no longer holds."""
    q = machine.q_ref
    f = K.ram_forces_for_wrench(machine, q, (-5e4, 2e4, 2e4))
    two = K.tool_force_two(machine, q, f, cylinders=(0, 1))
    assert math.hypot(two[0] + 5e4, two[1] - 2e4) > 1e3


def test_joint_reactions_agree_with_virtual_work(machine):
    """Free-body equilibrium of every body (seed 000 eq. 26) gives the same wrench as τ = JᵀF."""
    rng = np.random.default_rng(7)
    for q in seeded_poses(machine, 100, seed=8):
        f = rng.uniform(-3e5, 3e5, size=3)
        payload = float(rng.uniform(0, 2000))
        r = K.joint_reactions(machine, q, f, payload_kg=payload)
        w = K.tool_wrench(machine, q, f, payload_kg=payload)
        assert_close(r.wrench, w, rtol=1e-7, atol=1e-3, what="reactions wrench")


def test_joint_reactions_balance_the_whole_front(machine):
    """Chassis reactions (boom joint + boom cylinder) balance the external load and all weights."""
    q = machine.q_ref
    f = (2e5, -1e5, 5e4)
    r = K.joint_reactions(machine, q, f, payload_kg=500.0)
    ms = machine.mass
    weight = K.G_ACC * (
        ms.boom_kg + ms.stick_kg + ms.bucket_kg + 500.0 + ms.rocker_kg + ms.link_kg + ms.stick_cyl_kg + ms.bucket_cyl_kg
    )
    # forces on the front: chassis→boom at the boom joint, cylinder→boom at B (with half the boom
    # cylinder's weight), the wrench and the weights
    sx = r.boom_joint[0] + r.boom_cyl_rod[0] + r.wrench[0]
    sy = r.boom_joint[1] + r.boom_cyl_rod[1] + r.wrench[1] - weight
    assert abs(sx) < 1e-6 * 2e5 and abs(sy) < 1e-6 * 2e5, (sx, sy)


def test_ram_forces_from_pressures(machine):
    c = machine.cylinders
    f = K.ram_forces(machine, (10e6, 20e6, 30e6), (1e6, 2e6, 3e6))
    for i in range(3):
        expected = c[i].count * math.pi / 4 * (c[i].bore_m**2 * [10e6, 20e6, 30e6][i] - (c[i].bore_m**2 - c[i].rod_m**2) * [1e6, 2e6, 3e6][i])
        assert_close(f[i], expected, rtol=1e-12)
    assert_close(K.ram_forces(machine, (1e6, 1e6, 1e6)), [x.cap_area_m2 * 1e6 for x in c], rtol=1e-12)
    nan = K.ram_forces(machine, (1e6, math.nan, 1e6), (0.0, 0.0, 0.0))
    assert math.isnan(nan[1]) and not math.isnan(nan[0])


def test_digging_force_reference_values():
    # soil pushes the bucket straight back while it travels +x: P = |F|, γ = 0
    assert_close(K.digging_force((-1000.0, 0.0, 0.0), 0.0), (1000.0, 0.0), atol=1e-12)
    # travelling at −30°, digging force P = −F = P_t·t + P_n·n with n = perp(t) = (−t_y, t_x),
    # P_t = 2000 N, P_n = −1000 N: P = (2000 t_x + 1000 t_y, 2000 t_y − 1000 t_x)
    t = math.radians(-30)
    tx, ty = math.cos(t), math.sin(t)
    px, py = 2000 * tx + 1000 * ty, 2000 * ty - 1000 * tx
    P, gamma = K.digging_force((-px, -py, 0.0), t)
    assert_close(P, math.hypot(2000, 1000), rtol=1e-12)
    assert_close(gamma, math.atan2(-1000, 2000), atol=1e-12)


def test_batch_chain_equals_scalar(machine):
    rng = np.random.default_rng(9)
    q = seeded_poses(machine, 400, seed=10)
    lengths = np.array([K.ram_lengths(machine, qq) for qq in q])
    p_cap = rng.uniform(0, 35e6, (400, 3))
    p_rod = rng.uniform(0, 35e6, (400, 3))
    payload = rng.uniform(0, 2000, 400)
    scalar = np.array([K.wrench_from_sensors(machine, lengths[i], p_cap[i], p_rod[i], payload_kg=payload[i]) for i in range(400)])
    assert_close(batch.wrench_from_sensors(machine, lengths, p_cap, p_rod, payload_kg=payload), scalar, rtol=1e-8, atol=1e-3)
    f = batch.ram_forces(machine, p_cap, p_rod)
    assert_close(f, [K.ram_forces(machine, p_cap[i], p_rod[i]) for i in range(400)], rtol=1e-12)
    for grav in (True, False):
        sw = [K.tool_wrench(machine, q[i], f[i], gravity=grav, payload_kg=payload[i]) for i in range(400)]
        assert_close(batch.tool_wrench(machine, q, f, gravity=grav, payload_kg=payload), sw, rtol=1e-8, atol=1e-3)
    # an unassemblable length gives a NaN row, not an exception
    bad = lengths.copy()
    bad[3, 2] = 100.0
    out = batch.wrench_from_sensors(machine, bad, p_cap, p_rod)
    assert np.isnan(out[3]).all() and np.isfinite(out[4]).all()


def test_batch_is_the_twin_of_the_tick_kernel(machine):
    """`kinematics.batch.tool_wrench` gives, at seeded poses, ram forces and payloads, the wrench
    the tick's pose record implies: Jᵀ F = g(q) + payload·g_p(q) − (∂L/∂q)ᵀ f solved with the
    kernel's own J, moment arms and gravity (`kinematics.fused.pose_terms`)."""
    from kinematics.fused import pose_terms
    from kinematics.linalg import solve3

    rng = np.random.default_rng(31)
    q = seeded_poses(machine, 300, seed=32)
    f = rng.uniform(-400e3, 400e3, (300, 3))
    payload = rng.uniform(0, 2000, 300)
    pose = pose_terms(machine)
    kernel = []
    for qq, ff, pl in zip(q, f, payload):
        g = pose(*qq)
        b = (g.grav1_nm + pl * g.payload1_nm_per_kg - ff[0] * g.arm1_m,
             g.grav2_nm + pl * g.payload2_nm_per_kg - ff[1] * g.arm2_m,
             g.grav3_nm + pl * g.payload3_nm_per_kg - ff[2] * g.arm3_m)
        # rows of Jᵀ: (∂x/∂q_i, ∂y/∂q_i, 1)
        kernel.append(solve3(g.j00, g.j10, 1.0, g.j01, g.j11, 1.0, g.j02, g.j12, 1.0, *b))
    assert_close(batch.tool_wrench(machine, q, f, payload_kg=payload), np.array(kernel), rtol=1e-8, atol=1e-3, what="batch vs kernel")
