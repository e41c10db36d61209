"""Tests of the terrain height profile and the bucket fill (sim/terrain.py)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.soil import SOIL_CLASSES, SoilModel, SoilParams
from sim.terrain import (DEFAULT_CELL_M, LIP_REACH_CELLS, LIP_SEPARATION_SPEED_M_S, LIP_TURN_TRAVEL_M, BucketFill, Terrain,
                         lip_contact, lip_heading)
from conftest import assert_close, examples

WIDTH_M = 1.2


# --- construction and queries -----------------------------------------------------------------


def test_flat_grid_and_surface():
    t = Terrain.flat(0.5, -2.0, 12.0)
    assert_close(t.cell_m, DEFAULT_CELL_M, rtol=1e-12)
    assert t.x_min_m == -2.0
    assert_close(t.x_max_m, 12.0, atol=1e-12)
    assert t.xs_m.size == 561
    assert t.surface_y(3.3) == 0.5 and t.surface_y(-50.0) == 0.5 and t.surface_y(50.0) == 0.5


def test_cell_is_adjusted_to_fit_the_extent():
    t = Terrain.flat(0.0, 0.0, 1.0, cell_m=0.3)       # 3.33 cells → 3 cells of 1/3 m
    assert_close(t.cell_m, 1.0 / 3.0)
    assert_close(t.x_max_m, 1.0)


def test_from_points_piecewise_linear_and_clamped():
    t = Terrain.from_points([0.0, 2.0, 4.0], [0.0, 1.0, 0.0], cell_m=0.05)
    assert_close(t.surface_y(1.0), 0.5, atol=1e-12)
    assert_close(t.surface_y(2.0), 1.0, atol=1e-12)
    assert_close(t.surface_y(3.5), 0.25, atol=1e-12)
    # between nodes: linear interpolation of the node values
    assert_close(t.surface_y(1.0123), 0.50615, atol=1e-12)
    assert_close((t.surface_y(-1.0), t.surface_y(9.0)), (0.0, 0.0), atol=1e-12)


def test_heights_are_copies_and_copy_is_independent():
    t = Terrain.flat(0.0, 0.0, 2.0)
    h = t.heights_m
    h[:] = 5.0
    assert t.surface_y(1.0) == 0.0
    c = t.copy()
    c.cut(0.5, 1.5, -0.3, WIDTH_M)
    assert t.surface_y(1.0) == 0.0
    assert_close(c.surface_y(1.0), -0.3)


@pytest.mark.parametrize(
    "call, field",
    [
        (lambda: Terrain.flat(0.0, 1.0, 1.0), "x_max_m"),
        (lambda: Terrain.flat(0.0, 0.0, 1.0, cell_m=0.0), "cell_m"),
        (lambda: Terrain.flat(math.nan, 0.0, 1.0), "height_m"),
        (lambda: Terrain.flat(0.0, math.inf, 1.0), "x_min_m"),
        (lambda: Terrain.from_points([0.0, 1.0, 1.0], [0.0, 0.0, 0.0]), "xs"),
        (lambda: Terrain.from_points([0.0], [0.0]), "xs"),
        (lambda: Terrain.from_points([0.0, 1.0], [0.0]), "ys"),
        (lambda: Terrain.from_points([0.0, 1.0], [0.0, math.nan]), "ys"),
        (lambda: Terrain.flat(0.0, 0.0, 1.0).cut(0.0, 0.5, -0.1, 0.0), "width_m"),
        (lambda: Terrain.flat(0.0, 0.0, 1.0).cut(0.0, math.nan, -0.1, 1.0), "x1_m"),
        (lambda: BucketFill(0.0, 1.2, 1700.0), "capacity_m3"),
        (lambda: BucketFill(1.0, 0.9, 1700.0), "swell"),
        (lambda: BucketFill(1.0, 1.2, -1.0), "density_kg_m3"),
        (lambda: BucketFill(1.0, 1.2, 1700.0).add(-0.1), "bank_volume_m3"),
    ],
)
def test_bad_inputs_name_the_field(call, field):
    with pytest.raises(ValueError, match=field):
        call()


# --- cutting ----------------------------------------------------------------------------------


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_horizontal_pass_volume_is_w_depth_length(direction):
    t = Terrain.flat(0.0, -2.0, 12.0)
    depth, length, step = 0.3, 3.0, 0.0005             # 0.5 m/s at 1 ms
    x0 = 2.0 if direction > 0 else 5.0
    total, x = 0.0, x0
    for _ in range(round(length / step)):
        total += t.cut(x, x + direction * step, -depth, WIDTH_M)
        x += direction * step
    expected = WIDTH_M * depth * length
    assert abs(total - expected) <= WIDTH_M * depth * t.cell_m + 1e-12
    assert total >= expected - 1e-12                   # each crossed cell is cut entirely
    assert_close(t.surface_y(x0 + direction * 1.5), -depth)
    assert t.surface_y(x0 - direction * 0.1) == 0.0    # ground outside the pass is untouched


def test_plunge_at_rest_cuts_its_own_cell():
    t = Terrain.flat(0.0, 0.0, 2.0)
    v = t.cut(1.0, 1.0, -0.2, WIDTH_M)
    assert_close(v, WIDTH_M * 0.2 * t.cell_m)
    assert_close(t.surface_y(1.0), -0.2)
    assert t.cut(1.0, 1.0, -0.2, WIDTH_M) == 0.0       # nothing left above the path


def test_the_lip_reads_uncut_ground_not_the_fresh_floor():
    t = Terrain.flat(0.0, 0.0, 2.0)
    x, depth = 1.5, 0.3
    readings = []
    while x > 0.5:                                       # drag towards −x, 0.5 mm steps
        t.cut(x, x - 0.0005, -depth, WIDTH_M)
        x -= 0.0005
        readings.append((t.surface_y(x), t.surface_at_lip_y(x, 0.0)))
    at_tip = [r[0] for r in readings]
    ahead = [r[1] for r in readings]
    assert_close(min(at_tip), -depth)          # surface_y at the tip saw-tooths
    assert all(a == 0.0 for a in ahead)                  # the lip always sees the ground
    # facing back over the floor: nothing to cut; a quarter turned, a quarter of the way
    assert_close(t.surface_at_lip_y(1.0, 1.0), -depth)
    r = LIP_REACH_CELLS * t.cell_m
    s_lo, s_hi = t.surface_max_y(x - r, x), t.surface_max_y(x, x + r)
    assert s_lo == 0.0 and s_hi < -0.9 * depth
    assert_close(t.surface_at_lip_y(x, 0.25), s_lo + 0.25 * (s_hi - s_lo))
    # a plunge at rest cuts its own cell but still sees the neighbours on either side
    p = Terrain.flat(0.0, 0.0, 2.0)
    p.cut(1.0, 1.0, -0.2, WIDTH_M)
    assert_close(p.surface_y(1.0), -0.2)
    assert p.surface_at_lip_y(1.0, 0.0) == 0.0 and p.surface_at_lip_y(1.0, 1.0) == 0.0


@given(st.floats(-0.5, 2.5), st.floats(0.0, 0.2), st.integers(0, 2**32 - 1))
def test_surface_max_is_the_max_of_the_profile_over_the_interval(x_lo, width, seed):
    """Against a dense sample of `surface_y` over the interval: never below it, and above it by
    no more than the profile's slope (≤ 1 m / 0.25 m between the drawn points) times the
    sample spacing."""
    rng = np.random.default_rng(seed)
    t = Terrain.from_points(np.linspace(0.0, 2.0, 9), rng.uniform(-0.5, 0.5, 9), cell_m=0.025)
    x_hi = x_lo + width
    dense = max(t.surface_y(x) for x in np.linspace(x_lo, x_hi, 2001))
    got = t.surface_max_y(x_lo, x_hi)
    assert dense <= got + 1e-12
    assert got - dense <= 4.0 * width / 2000 + 1e-12


def test_the_lip_heading_is_a_play_operator_of_the_x_travel():
    h = 0.5
    for _ in range(10):                                  # 1 mm a step towards −x
        h = lip_heading(h, -0.001)
    assert h == 0.0
    wobble = [h := lip_heading(h, dx) for dx in (2e-5, -2e-5) * 50]  # 20 µm back and forth
    assert max(wobble) == 2e-5 / LIP_TURN_TRAVEL_M and min(wobble) == 0.0
    for _ in range(4):
        h = lip_heading(h, +0.001)
    assert_close(h, 0.004 / LIP_TURN_TRAVEL_M)           # turning: 4 mm of 5
    assert lip_heading(h, +0.01) == 1.0


def test_the_lip_meets_the_face_it_moves_into_and_not_the_one_it_backs_out_of():
    vc = LIP_SEPARATION_SPEED_M_S
    # into the face the heading names, or straight up or down: as before
    for h, vx, vy in ((0.0, -0.4, 0.0), (0.0, -0.3, -0.2), (1.0, 0.4, 0.1), (0.3, 0.0, 0.5), (0.7, 0.0, -0.5)):
        assert lip_contact(h, vx, vy) == (h, 1.0)
    assert lip_contact(0.4, 0.0, 0.0) == (0.4, 1.0)          # at rest
    # backing straight out of a −x face, and of a +x one: κ = v_c / (|v| + v_c)
    for h, vx in ((0.0, 0.004), (0.0, 0.4), (1.0, -0.4)):
        facing, contact = lip_contact(h, vx, 0.0)
        assert facing == h
        assert_close(contact, vc / (abs(vx) + vc), rtol=1e-12)
    # heading between the faces, backing fast out of the −x one: the +x face is what is left
    facing, contact = lip_contact(0.4, 0.3, 0.0)
    assert_close(facing, 0.4 / contact, rtol=1e-12)
    assert_close(contact, 0.4 + 0.6 * vc / (0.3 + vc), rtol=1e-12)
    # at 60° from the vertical, away from a −x face: the share of the motion that still bears
    v = 0.5
    facing, contact = lip_contact(0.0, v * math.sin(math.pi / 3), v * math.cos(math.pi / 3))
    assert facing == 0.0
    assert_close(contact, 1.0 - v * math.sin(math.pi / 3) / (v + vc), rtol=1e-12)


@settings(max_examples=examples(200), deadline=None)
@given(st.floats(0.0, 1.0), st.floats(-math.pi, math.pi), st.floats(0.0, 1.0), st.floats(-1e-4, 1e-4),
       st.floats(-1e-4, 1e-4))
def test_the_lip_contact_is_a_weight_and_continuous_in_the_velocity(heading, angle, speed, dvx, dvy):
    """κ and the faces' weights w₊ = facing κ, w₋ = (1 − facing) κ are continuous in v, through
    rest too (Lipschitz with 2 / v_c)."""
    vx, vy = speed * math.cos(angle), speed * math.sin(angle)
    facing, contact = lip_contact(heading, vx, vy)
    assert 0.0 < contact <= 1.0 and 0.0 <= facing <= 1.0
    f2, c2 = lip_contact(heading, vx + dvx, vy + dvy)
    bound = 2.0 * math.hypot(dvx, dvy) / LIP_SEPARATION_SPEED_M_S * (1 + 1e-9) + 1e-12
    assert abs(c2 * f2 - contact * facing) <= bound
    assert abs(c2 * (1 - f2) - contact * (1 - facing)) <= bound


def test_a_blade_backing_out_of_the_face_meets_almost_no_soil():
    """A drag 0.3 m deep towards −x, then the tip backs out along +x at 5 cm/s: the face holds
    it back with κ = v_c / (|v| + v_c) = 2 % of what it would resist a cut with (the face
    cannot pull a blade back), the +x face, the cut floor level with the tip, takes over as the
    lip turns within 5 mm, and after that nothing holds the blade."""
    loam = SOIL_CLASSES["loam"]
    terrain = Terrain.flat(0.0, -2.0, 12.0)
    soil = SoilModel.realize(loam, SoilParams().without_noise(), 0, -2.0, 12.0, WIDTH_M, 1.19)
    dt, x, y, h = 0.001, 8.0, -0.3, 0.5
    angle = -135 * math.pi / 180
    cutting = None
    for vx in (-0.3,) * 1000 + (0.05,) * 200:                # 0.3 m forwards, then 1 cm back
        x1 = x + vx * dt
        terrain.cut(x, x1, y, WIDTH_M)
        facing, contact = lip_contact(h, vx, 0.0)
        fx, fy, _ = soil.wrench(x, y, vx, 0.0, angle, terrain.surface_at_lip_y(x, facing), 0.0, 0.0, dt, contact)
        if vx < 0.0:
            assert fx > 1e4                                  # cutting: the face resists
            cutting = fx
        else:
            surface = terrain.surface_at_lip_y(x, facing)
            full = soil.wrench(x, y, vx, 0.0, angle, surface, 0.0, 0.0, 0.0)   # as if it still cut
            # the +x face (the cut floor, level with the tip) as the lip turns, the −x one by v_c / (|v| + v_c)
            assert_close(contact, h + (1.0 - h) * LIP_SEPARATION_SPEED_M_S / (0.05 + LIP_SEPARATION_SPEED_M_S), rtol=1e-12)
            assert_close(fx, contact * full[0], rtol=1e-9)
            # a few % of the cut's force while the lip turns (at most 8.6 %, at h = 0.2, where
            # the depth's blend still holds 2 cm of the face), nothing once it has turned
            assert 0.0 >= fx >= -0.09 * cutting and abs(fy) <= 0.09 * cutting
            if h == 1.0:
                assert fx == 0.0 and fy == 0.0
        h = lip_heading(h, x1 - x)
        x = x1


def test_a_tip_whose_x_velocity_dithers_at_the_face_keeps_its_depth():
    """The limit cycle the sign of vx used to feed: a tip at the face whose x-velocity flips
    sign every step (0.2 mm either way) reads the same ground within 0.2 mm / 5 mm of the face
    height, not the floor one step and the face the next."""
    t = Terrain.flat(0.0, 0.0, 2.0)
    x, depth, h = 1.5, 0.3, 0.5
    while x > 1.0:
        t.cut(x, x - 0.0005, -depth, WIDTH_M)
        h = lip_heading(h, -0.0005)
        x -= 0.0005
    surfaces = []
    for k in range(100):
        dx = 0.0002 if k % 2 == 0 else -0.0002
        t.cut(x, x + dx, -depth, WIDTH_M)
        h = lip_heading(h, dx)
        x += dx
        surfaces.append(t.surface_at_lip_y(x, h))
    assert min(surfaces) >= -depth * 0.0002 / LIP_TURN_TRAVEL_M - 1e-12


def test_cut_outside_the_grid_is_clamped():
    t = Terrain.flat(0.0, 0.0, 1.0)
    assert_close(t.cut(5.0, 6.0, -1.0, WIDTH_M), WIDTH_M * 1.0 * t.cell_m)
    assert_close(t.cut(-3.0, -2.0, -1.0, WIDTH_M), WIDTH_M * 1.0 * t.cell_m)


cuts = st.lists(
    st.tuples(st.floats(-1.0, 6.0), st.floats(-0.6, 0.6), st.floats(-0.8, 0.3)),
    min_size=1, max_size=40,
)


@settings(max_examples=examples(100), deadline=None)
@given(cuts=cuts)
def test_heights_never_rise_and_volume_is_conserved(cuts):
    t = Terrain.from_points([0.0, 2.0, 3.0, 5.0], [0.0, 0.2, -0.1, 0.1], cell_m=0.025)
    area0 = t.area_m2()
    total = 0.0
    for x0, dx, y in cuts:
        before = t.heights_m
        v = t.cut(x0, x0 + dx, y, WIDTH_M)
        after = t.heights_m
        assert v >= 0.0
        assert np.all(after <= before)
        # removed terrain × width = returned bank volume, step by step
        assert_close(v, WIDTH_M * t.cell_m * float(np.sum(before - after)), rtol=1e-9, atol=1e-15)
        # the path was cut down to y wherever it passed
        for xq in (x0, x0 + dx):
            xq = min(max(xq, t.x_min_m), t.x_max_m)
            i = round((xq - t.x_min_m) / t.cell_m)
            assert t.heights_m[i] <= y + 1e-12
        total += v
    assert_close(total, WIDTH_M * (area0 - t.area_m2()), rtol=1e-9, atol=1e-12)


def test_cut_direction_does_not_matter():
    a = Terrain.from_points([0.0, 4.0], [0.0, 0.4])
    b = a.copy()
    va = a.cut(1.0, 3.0, 0.1, WIDTH_M)
    vb = b.cut(3.0, 1.0, 0.1, WIDTH_M)
    assert va == vb and np.array_equal(a.heights_m, b.heights_m)


# --- bucket fill ------------------------------------------------------------------------------


def test_fill_rises_and_saturates_with_overflow_in_heap():
    loam = SOIL_CLASSES["loam"]
    fill = BucketFill.for_soil(1.0, loam)
    fill.add(0.4)                                         # 0.5 m³ loose
    assert_close(fill.fill_frac, 0.5)
    assert_close(fill.payload_kg, 1700.0 * 0.4)
    assert fill.heap_m3 == 0.0
    overflow = fill.add(0.6)                              # 0.75 loose, room for 0.5
    assert_close(overflow, 0.25)
    assert fill.fill_frac == 1.0
    assert_close(fill.heap_m3, 0.25)
    assert_close(fill.payload_kg, 1700.0 * 1.0 / 1.25)
    fill.add(0.2)
    assert fill.fill_frac == 1.0
    assert_close(fill.heap_m3, 0.5)
    assert_close(fill.spill_heap(), 0.5 / 1.25)
    assert fill.heap_m3 == 0.0 and fill.fill_frac == 1.0
    assert_close(fill.dump(), 0.8)
    assert fill.fill_frac == 0.0 and fill.payload_kg == 0.0 and fill.heap_m3 == 0.0


@settings(max_examples=examples(100), deadline=None)
@given(adds=st.lists(st.floats(0.0, 0.3), min_size=1, max_size=30))
def test_fill_is_monotone_and_volume_is_accounted(adds):
    fill = BucketFill(1.19, 1.35, 2000.0)
    prev = 0.0
    for v in adds:
        fill.add(v)
        assert prev <= fill.fill_frac <= 1.0
        prev = fill.fill_frac
    # every bank m³ that went in is either in the bucket or in the heap (both loose)
    assert_close(fill.loose_m3 + fill.heap_m3, 1.35 * sum(adds), rtol=1e-9, atol=1e-15)
    assert fill.heap_m3 == 0.0 or fill.fill_frac == 1.0


# --- terrain + fill + soil together -----------------------------------------------------------


def test_drag_through_terrain_fills_bucket_and_raises_resistance():
    loam = SOIL_CLASSES["loam"]
    terrain = Terrain.flat(0.0, -2.0, 12.0)
    fill = BucketFill.for_soil(1.19, loam)
    soil = SoilModel.realize(loam, SoilParams().without_noise(), 0, -2.0, 12.0, WIDTH_M, 1.19)
    dt, vx, x, y = 0.001, -0.5, 8.0, -0.3
    fx_first = None
    for _ in range(6000):                                  # 3 m at 0.3 m deep
        x1 = x + vx * dt
        fill.add(terrain.cut(x, x1, y, WIDTH_M))
        x = x1
        surface = terrain.surface_at_lip_y(x, 0.0)
        assert surface == 0.0                              # uncut ground ahead, every step
        fx, fy, _ = soil.wrench(x, y, vx, 0.0, -135 * math.pi / 180, surface,
                                fill.fill_frac, fill.heap_m3, dt)
        if fx_first is None:
            fx_first = fx
    # 3 m × 0.3 m × 1.2 m bank = 1.08 m³ → 1.35 m³ loose > 1.19 heaped: full, with a heap
    assert fill.fill_frac == 1.0
    assert_close(fill.heap_m3, 1.25 * WIDTH_M * 0.3 * 3.0 - 1.19, atol=0.02)
    # ground ahead of the tip uncut, floor behind it at the path
    assert terrain.surface_y(x - 0.05) == 0.0 and terrain.surface_y(x + 0.05) == -0.3
    assert fx > fx_first > 0.0                              # contents + surcharge built up
