"""Tests of the terrain height profile and the bucket fill (sim/terrain.py)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.soil import SOIL_CLASSES, SoilModel, SoilParams
from sim.terrain import DEFAULT_CELL_M, BucketFill, Terrain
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


def test_surface_ahead_reads_uncut_ground_not_the_fresh_floor():
    t = Terrain.flat(0.0, 0.0, 2.0)
    x, depth = 1.5, 0.3
    readings = []
    while x > 0.5:                                       # drag towards −x, 0.5 mm steps
        t.cut(x, x - 0.0005, -depth, WIDTH_M)
        x -= 0.0005
        readings.append((t.surface_y(x), t.surface_ahead_y(x, -0.5)))
    at_tip = [r[0] for r in readings]
    ahead = [r[1] for r in readings]
    assert_close(min(at_tip), -depth)          # surface_y at the tip saw-tooths
    assert all(a == 0.0 for a in ahead)                  # the lip always sees the ground
    # moving back over the floor: nothing ahead to cut
    assert_close(t.surface_ahead_y(1.0, +0.5), -depth)
    # a plunge at rest cuts its own cell but still sees the neighbours
    p = Terrain.flat(0.0, 0.0, 2.0)
    p.cut(1.0, 1.0, -0.2, WIDTH_M)
    assert_close(p.surface_y(1.0), -0.2)
    assert p.surface_ahead_y(1.0, 0.0) == 0.0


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
        surface = terrain.surface_ahead_y(x, vx)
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
