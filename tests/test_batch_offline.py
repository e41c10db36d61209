"""The batch twins `digloop.offline` uses, against the scalar functions they mirror.

`kinematics.batch.forward`, `digging_force`, `joint_reactions` and the one-pass
`chain_from_sensors` must give what `geometry.forward`, `statics.digging_force`,
`statics.joint_reactions` and the scalar chain give, sample by sample, on seeded random poses
within the stroke-limited ranges of each shipped machine. Tolerance: 1e-9 relative to the
largest component of the same record (a component near zero carries the round-off of the
record's large ones), and NaN where the linkage cannot be assembled.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import assert_close, seeded_poses

import kinematics as K
from kinematics import batch

N = 400


def _close(actual, expected, what: str) -> None:
    expected = np.asarray(expected, dtype=float)
    assert_close(actual, expected, rtol=1e-9, atol=1e-9 * float(np.max(np.abs(expected))), what=what)


def _loads(m: K.Machine, n: int, seed: int):
    rng = np.random.default_rng(seed)
    q = seeded_poses(m, n, seed)
    p_cap = rng.uniform(0.0, m.working_pressure_pa, (n, 3))
    p_rod = rng.uniform(0.0, m.working_pressure_pa, (n, 3))
    payload = rng.uniform(0.0, 3000.0, n)
    return q, p_cap, p_rod, payload


def test_forward_equals_the_scalar_pose(machine):
    q = seeded_poses(machine, N, 1)
    pose = batch.forward(machine, q)
    for i in range(N):
        _close(pose[i], K.forward(machine, q[i]), f"pose {i}")


def test_digging_force_equals_the_scalar_one():
    rng = np.random.default_rng(2)
    wrench = rng.normal(0.0, 1e5, (N, 3))
    tangent = rng.uniform(-np.pi, np.pi, N)
    p, gamma = batch.digging_force(wrench, tangent)
    for i in range(N):
        p_i, gamma_i = K.digging_force(wrench[i], tangent[i])
        assert_close(p[i], p_i, what=f"P {i}")
        assert_close(gamma[i], gamma_i, atol=1e-12, what=f"gamma {i}")
    # no direction of travel: no angle, but the magnitude stays
    p, gamma = batch.digging_force(wrench[:3], np.full(3, np.nan))
    assert np.isnan(gamma).all() and np.isfinite(p).all()


def test_the_batch_record_has_the_scalar_records_fields():
    assert batch.JointReactionArrays._fields == tuple(f.name for f in dataclasses.fields(K.JointReactions))


@pytest.mark.parametrize("gravity", [True, False])
def test_joint_reactions_equal_the_scalar_ones(machine, gravity):
    q, p_cap, p_rod, payload = _loads(machine, N, 3)
    f = batch.ram_forces(machine, p_cap, p_rod)
    r = batch.joint_reactions(machine, q, f, gravity, payload)
    for i in range(N):
        s = K.joint_reactions(machine, q[i], f[i], gravity, payload[i])
        for name in batch.JointReactionArrays._fields:
            _close(getattr(r, name)[i], getattr(s, name), f"{name} {i}")


def test_the_reactions_wrench_equals_the_virtual_work_wrench(machine):
    """Two independent routes (equilibrium of every body, J⁻ᵀ of the joint torques)."""
    q, p_cap, p_rod, payload = _loads(machine, N, 4)
    f = batch.ram_forces(machine, p_cap, p_rod)
    w = batch.tool_wrench(machine, q, f, True, payload)
    r = batch.joint_reactions(machine, q, f, True, payload)
    for i in range(N):
        _close(r.wrench[i], w[i], f"wrench {i}")


def test_the_chain_from_sensors_equals_the_scalar_chain(machine):
    q, p_cap, p_rod, payload = _loads(machine, N, 5)
    lengths = np.array([K.ram_lengths(machine, v) for v in q])
    c = batch.chain_from_sensors(machine, lengths, p_cap, p_rod, True, payload)
    for i in range(N):
        qi = K.joint_angles(machine, lengths[i])
        _close(c.q[i], qi, f"q {i}")
        _close(c.pose[i], K.forward(machine, qi), f"pose {i}")
        _close(c.wrench[i], K.wrench_from_sensors(machine, lengths[i], p_cap[i], p_rod[i], True, payload[i]), f"wrench {i}")
        s = K.joint_reactions(machine, qi, K.ram_forces(machine, p_cap[i], p_rod[i]), True, payload[i])
        for name in batch.JointReactionArrays._fields:
            _close(getattr(c.reactions, name)[i], getattr(s, name), f"{name} {i}")


def test_rows_that_cannot_be_assembled_are_nan_and_only_they(machine):
    q, p_cap, p_rod, _ = _loads(machine, 6, 6)
    lengths = np.array([K.ram_lengths(machine, v) for v in q])
    bad = lengths.copy()
    bad[1, 0] = 100.0  # no boom triangle
    bad[3, 2] = 1e-3  # the bucket four-bar cannot close
    bad[4, 1] = np.nan  # a missing sample
    good = batch.chain_from_sensors(machine, lengths, p_cap, p_rod)
    c = batch.chain_from_sensors(machine, bad, p_cap, p_rod)
    rows = [1, 3, 4]
    keep = [0, 2, 5]
    # an angle is NaN for its own joint only (as `joint_angles`); everything of the pose for the row
    assert np.array_equal(np.isnan(c.q), np.isnan(bad) | (bad > 10.0) | (bad < 0.01))
    assert np.array_equal(c.q[keep], good.q[keep])
    cylinder_loads = {"boom_cyl_rod", "stick_cyl_base", "stick_cyl_rod", "bucket_cyl_base", "bucket_cyl_rod"}
    for name, got, ref in [("pose", c.pose, good.pose), ("wrench", c.wrench, good.wrench),
                           *zip(("reactions." + f for f in c.reactions._fields), c.reactions, good.reactions)]:
        # a cylinder's load needs only its own end pins: the boom's is known without the bucket
        if name.removeprefix("reactions.") not in cylinder_loads:
            assert np.isnan(got[rows]).all(), name
        assert np.array_equal(got[keep], ref[keep]), name
    # the same from joint angles: an unknown bucket angle
    q_bad = q.copy()
    q_bad[2, 2] = np.nan
    r = batch.joint_reactions(machine, q_bad, batch.ram_forces(machine, p_cap, p_rod))
    for name, a in zip(r._fields, r):
        assert np.isfinite(a[[0, 1, 3, 4, 5]]).all(), name
        assert np.isnan(a[2]).all() or name in {"boom_cyl_rod", "stick_cyl_base", "stick_cyl_rod"}, name


def test_pin_positions_equal_the_scalar_pins(machine):
    """`batch.pin_positions` (the viewer draws every tick with it) against
    `geometry.pin_positions`, field by field; NaN rows where the scalar raises or q is NaN."""
    q = seeded_poses(machine, N, 5)
    pins = batch.pin_positions(machine, q)
    names = [f.name for f in dataclasses.fields(K.PinPositions)]
    assert pins.shape == (N, len(names), 2)
    for i in range(N):
        p = K.pin_positions(machine, q[i])
        _close(pins[i], [getattr(p, n) for n in names], f"pins {i}")
    # a NaN angle, and a bucket angle at which the four-bar cannot close (the scalar raises)
    # (a machine whose four-bar closes at every angle has no such angle: then the NaN row only)
    open_at = [a for a in np.linspace(-np.pi, np.pi, 721) if np.isnan(K.geometry.fourbar_points(machine.linkage, a)[0])]
    bad = [[np.nan, q[0, 1], q[0, 2]]] + [[q[0, 0], q[0, 1], a] for a in open_at[:1]]
    for row in bad[1:]:
        with pytest.raises(K.KinematicsError):
            K.pin_positions(machine, row)
    out = batch.pin_positions(machine, np.array(bad + [list(q[0])]))
    assert np.isnan(out[:-1]).all() and np.isfinite(out[-1]).all()
