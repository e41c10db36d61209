"""Kinematics identities: FK∘IK, ram length ↔ angle, Jacobian and moment arms vs. finite
differences, batch twins equal to the scalar functions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings

import kinematics as K
from kinematics import batch
from conftest import assert_close, examples, joint_fractions, pose_at, seeded_poses

FD_STEP = 1e-6


@settings(max_examples=examples(200), deadline=None)
@given(frac=joint_fractions())
def test_fk_ik_identity(machine, frac):
    q = pose_at(machine, frac)
    x, y, phi = K.forward(machine, q)
    assert_close(K.inverse(machine, x, y, phi), q, atol=1e-9, what="IK(FK(q))")


@settings(max_examples=examples(200), deadline=None)
@given(frac=joint_fractions())
def test_ram_length_angle_round_trip(machine, frac):
    q = pose_at(machine, frac)
    lengths = K.ram_lengths(machine, q)
    q_back = K.joint_angles(machine, lengths)
    assert_close(K.ram_lengths(machine, q_back), lengths, atol=1e-9, what="L(q(L))")
    assert_close(q_back, q, atol=1e-8, what="q(L(q))")
    for c, length in zip(machine.cylinders, lengths):
        assert c.length_min_m - 1e-9 <= length <= c.length_max_m + 1e-9


def test_stroke_ends_map_to_range_ends(machine):
    lo = K.joint_angles(machine, [c.length_min_m for c in machine.cylinders])
    hi = K.joint_angles(machine, [c.length_max_m for c in machine.cylinders])
    for i in range(3):
        assert_close(sorted((lo[i], hi[i])), (machine.q_min[i], machine.q_max[i]), atol=1e-12, what="range")


def test_reference_pose_reproduces_the_pins(machine):
    pins = K.pin_positions(machine, machine.q_ref)
    for name in pins.__slots__:
        assert_close(getattr(pins, name), getattr(machine.pins, name), atol=1e-9, what=name)
    assert_close(K.forward(machine, machine.q_ref)[:2], machine.pins.tool_point, atol=1e-9)


@settings(max_examples=examples(100), deadline=None)
@given(frac=joint_fractions())
def test_jacobian_matches_finite_differences(machine, frac):
    q = np.array(pose_at(machine, frac))
    J = K.jacobian(machine, q)
    fd = np.empty((3, 3))
    for i in range(3):
        dq = np.zeros(3)
        dq[i] = FD_STEP
        fd[:, i] = (np.array(K.forward(machine, q + dq)) - np.array(K.forward(machine, q - dq))) / (2 * FD_STEP)
    assert_close(J, fd, atol=1e-6, what="J")


@settings(max_examples=examples(100), deadline=None)
@given(frac=joint_fractions())
def test_moment_arms_match_finite_differences(machine, frac):
    # keep the central difference inside the stroke
    frac = tuple(min(max(u, 1e-3), 1 - 1e-3) for u in frac)
    q = np.array(pose_at(machine, frac))
    arms = K.moment_arms(machine, q)
    for i in range(3):
        dq = np.zeros(3)
        dq[i] = FD_STEP
        fd = (K.ram_lengths(machine, q + dq)[i] - K.ram_lengths(machine, q - dq)[i]) / (2 * FD_STEP)
        assert_close(arms[i], fd, atol=1e-7, what=f"dL{i}/dq{i}")


def test_fused_lengths_and_arms_equal_the_separate_ones(machine):
    from kinematics.geometry import lengths_and_arms_linkage

    for q in seeded_poses(machine, 50, seed=8):
        got = lengths_and_arms_linkage(machine.linkage, *q)
        assert_close(got, (*K.ram_lengths(machine, q), *K.moment_arms(machine, q)), rtol=1e-14, atol=1e-15, what="L, dL/dq")


def test_pin_distances_are_rigid(machine):
    """Every body keeps its pin distances in every pose (seed 000 eq. 7–10, 15)."""
    ref = machine.pins
    pairs = [
        ("boom_joint", "boom_cyl_rod"), ("boom_joint", "stick_cyl_base"), ("boom_cyl_rod", "stick_joint"),
        ("stick_joint", "stick_cyl_rod"), ("stick_joint", "rocker_pivot"), ("bucket_cyl_base", "bucket_joint"),
        ("rocker_pivot", "linkage_pin"), ("linkage_pin", "link_pin"), ("bucket_joint", "link_pin"),
        ("link_pin", "tool_point"),
    ]
    for q in seeded_poses(machine, 50, seed=3):
        p = K.pin_positions(machine, q)
        for a, b in pairs:
            assert_close(math.dist(getattr(p, a), getattr(p, b)), math.dist(getattr(ref, a), getattr(ref, b)), atol=1e-9, what=f"{a}-{b}")


def test_ik_out_of_reach_names_the_limit(machine):
    a1, a2, a3 = machine.a
    with pytest.raises(K.KinematicsError, match="out of reach"):
        K.inverse(machine, machine.linkage.x0 + 2 * (a1 + a2 + a3), 0.0, 0.0)


def test_ik_outside_stroke_names_the_joint(machine):
    q = list(machine.q_ref)
    q[1] = machine.q_min[1] - 0.15  # stick crowded beyond its stroke, same elbow branch
    x, y, phi = K.forward(machine, q)
    with pytest.raises(K.KinematicsError, match="stick joint angle .* stroke-limited range"):
        K.inverse(machine, x, y, phi)


def test_joint_angles_rejects_unassemblable_length(machine):
    lengths = list(K.ram_lengths(machine, machine.q_ref))
    lengths[2] = 100.0
    with pytest.raises(K.KinematicsError, match="bucket cylinder length"):
        K.joint_angles(machine, lengths)


def test_batch_joint_angles_equal_scalar(machine):
    q = seeded_poses(machine, 500, seed=11)
    lengths = np.array([K.ram_lengths(machine, qq) for qq in q])
    assert_close(batch.joint_angles(machine, lengths), q, atol=1e-9, what="batch q")
    bad = lengths.copy()
    bad[0, 2] = 100.0
    assert np.isnan(batch.joint_angles(machine, bad)[0, 2])


def test_circles_about_one_centre_meet_nowhere_without_raising():
    """Regression: `_circle_meet` divided by the centres' distance before testing it for zero,
    so two circles about one centre raised ZeroDivisionError instead of giving NaN (no single
    meeting point), as the four-bar's other failures do: a four-bar closed from a measured link
    angle rather than a stroke can put one circle's centre on the other's."""
    from kinematics.geometry import _circle_meet

    for side in (1.0, -1.0):
        assert all(math.isnan(v) for v in _circle_meet(1.0, 2.0, 0.5, 1.0, 2.0, 0.5, side))
        assert all(math.isnan(v) for v in _circle_meet(1.0, 2.0, 0.5, math.nan, 2.0, 0.5, side))
    assert _circle_meet(0.0, 0.0, 1.0, 1.0, 0.0, 1.0, 1.0) == pytest.approx((0.5, math.sqrt(0.75)))
