"""Tool-force ratings and the working range."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import kinematics as K
from conftest import assert_close, seeded_poses

# Caterpillar 320 (reach boom 5.7 m, R2.9 stick, 1.19 m³ HD bucket), published technical
# specifications, as quoted in docs/sources.md.
CAT_320 = {
    "digging_depth_m": 6.71,
    "reach_at_ground_m": 9.85,
    "cutting_height_m": 9.36,
    "loading_height_m": 6.49,
    "bucket_force_n": 140.5e3,
    "stick_force_n": 106.7e3,
}


# `kinematics.ratings`' tie rule: a working cylinder within this fraction of its limit when a
# holding cylinder decides the force is named instead. It must exceed the search's round-off at
# the maxima (there the holding cylinder sits 1e-7–3e-7 below its limit; 1e-6–1e-5 rad off the
# optimum the working one is 2e-7–2e-5 below), and 1e-4 of 140 kN is 14 N, below the 0.1 kN a
# rating is printed to.
TIE_RTOL = 1e-4


def _tie_poses(m, tool):
    """The maximum's pose and poses 1e-6–1e-4 rad off it, where the working cylinder and a
    holding one reach their limits within `TIE_RTOL` of each other."""
    best = K.max_tool_force(m, tool).q
    out = [best]
    for j in range(3):
        for dq in (-1e-4, -1e-5, -1e-6, 1e-6, 1e-5, 1e-4):
            q = list(best)
            q[j] += dq
            out.append(tuple(q))
    return out


@pytest.mark.parametrize("tool", ["bucket", "stick"])
def test_rating_is_decided_by_one_cylinder_at_its_limit(machine, tool):
    k = 2 if tool == "bucket" else 1
    ties = 0
    for q in list(seeded_poses(machine, 40, seed=21)) + _tie_poses(machine, tool):
        r = K.tool_force_rating(machine, q, tool)
        f = K.ram_forces_for_wrench(machine, q, (r.force_n * math.cos(r.direction_rad), r.force_n * math.sin(r.direction_rad), 0.0), gravity=False)
        use = []  # p / limit of each cylinder
        for i, c in enumerate(machine.cylinders):
            limit = machine.working_pressure_pa if i == k else machine.holding_pressure_pa
            area = c.cap_area_m2 if f[i] >= 0 else c.rod_area_m2
            p = abs(f[i]) / area
            assert_close(p, r.pressures_pa[i], rtol=1e-9, what="pressure")
            assert r.chambers[i] == ("cap" if f[i] >= 0 else "rod")
            use.append(p / limit)
        # the force is the largest no cylinder exceeds: the one that decides it is at its limit
        # to round-off, the others within it
        deciding = int(np.argmax(use))
        assert_close(use[deciding], 1.0, rtol=1e-9, what="deciding cylinder at its limit")
        assert max(use) <= 1.0 + 1e-9
        # the name: the deciding cylinder, or the working one when it ties with it
        named = [c.name for c in machine.cylinders].index(r.limiting)
        working_ties = use[k] * (1.0 + TIE_RTOL) >= 1.0
        assert named == (k if working_ties else deciding), (r.limiting, use)
        ties += named != deciding
    assert ties > 0, "no pose where the tie rule names a cylinder other than the deciding one"


def test_rating_direction_perpendicular_to_radius_and_opposes_work(machine):
    q = machine.q_ref
    pins = K.pin_positions(machine, q)
    for tool, pivot, k in (("bucket", pins.bucket_joint, 2), ("stick", pins.stick_joint, 1)):
        r = K.tool_force_rating(machine, q, tool)
        rx, ry = pins.tool_point[0] - pivot[0], pins.tool_point[1] - pivot[1]
        ux, uy = math.cos(r.direction_rad), math.sin(r.direction_rad)
        assert abs(rx * ux + ry * uy) < 1e-9 * math.hypot(rx, ry)
        # the working motion turns the joint clockwise (curl/crowd): q̇_k < 0 moves the tip along
        # −∂x/∂q_k; the rated force opposes it, i.e. does negative work on that motion
        J = K.jacobian(machine, q)
        assert ux * -J[0, k] + uy * -J[1, k] < 0


def test_rating_excludes_gravity(machine):
    heavy = dataclasses.replace(machine, mass=dataclasses.replace(machine.mass, boom_kg=10 * machine.mass.boom_kg, bucket_kg=0.0))
    for tool in ("bucket", "stick"):
        assert_close(K.tool_force_rating(heavy, machine.q_ref, tool).force_n, K.tool_force_rating(machine, machine.q_ref, tool).force_n, rtol=1e-12)


def test_rating_scales_with_pressure(machine):
    doubled = dataclasses.replace(machine, working_pressure_pa=2 * machine.working_pressure_pa, holding_pressure_pa=2 * machine.holding_pressure_pa)
    assert_close(K.tool_force_rating(doubled, machine.q_ref, "bucket").force_n, 2 * K.tool_force_rating(machine, machine.q_ref, "bucket").force_n, rtol=1e-12)


def test_bad_tool_name(machine):
    with pytest.raises(ValueError, match="tool must be"):
        K.tool_force_rating(machine, machine.q_ref, "boom")


def test_maximum_over_range_is_not_beaten_by_random_poses(machine):
    best = K.max_tool_force(machine, "bucket")
    sampled = max(K.tool_force_rating(machine, q, "bucket").force_n for q in seeded_poses(machine, 300, seed=4))
    assert best.force_n >= sampled * (1 - 1e-9)


def test_working_range_bounds_every_pose(machine):
    wr = K.working_range(machine)
    q = seeded_poses(machine, 2000, seed=12)
    pts = np.array([K.forward(machine, qq)[:2] for qq in q])
    assert pts[:, 0].max() - machine.slew_axis_x_m <= wr["max_reach_m"] + 1e-9
    assert pts[:, 1].max() - machine.ground_y_m <= wr["cutting_height_m"] + 1e-9
    assert machine.ground_y_m - pts[:, 1].min() <= wr["digging_depth_m"] + 1e-9
    assert wr["reach_at_ground_m"] <= wr["max_reach_m"] + 1e-12
    assert wr["loading_height_m"] <= wr["cutting_height_m"]
    # reach at ground is attained by a real pose on the ground, within the joint range
    a1, a2, a3 = machine.a
    assert wr["reach_at_ground_m"] < a1 + a2 + a3 + abs(machine.linkage.x0)


def test_default_matches_caterpillar_320_within_3_percent():
    r = K.machine_ratings(K.default_machine())
    for key, published in CAT_320.items():
        got = getattr(r, key)
        assert abs(got - published) <= 0.03 * published, f"{key}: {got:.4g} vs published {published:.4g}"


@pytest.mark.parametrize("tool", ["bucket", "stick"])
def test_a_tie_at_the_maximum_names_the_working_cylinder(machine, tool):
    """At the shipped machines' maxima the working cylinder and a holding one reach their limits
    together; the label must not depend on round-off: perturbing the pose by 1e-9 rad keeps it."""
    r = K.max_tool_force(machine, tool)
    assert r.limiting == tool
    for dq in (-1e-9, 1e-9):
        q = tuple(v + dq for v in r.q)
        assert K.tool_force_rating(machine, q, tool).limiting == tool
