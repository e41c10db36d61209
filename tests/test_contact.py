"""The soil contact in closed-loop digs: no limit cycle at the plant step, and a dig that does
not depend on the step size.

The depth reference is the ground on the side the lip heads to, a play operator of the tip's
x travel (`sim.terrain.lip_heading`, `Terrain.surface_at_lip_y`). With the sign of vx
choosing the side, ``loam`` and ``loam_mismatch`` at seed 5 cycled between 0 and ≈ 70 kN at
250 Hz during the curl (15 % of the soil force's RMS above 50 Hz); `bench/sim.py` measures
every shipped digging scenario × 10 seeds (``soil_force_above_50hz_frac_max``).
"""

from __future__ import annotations

import dataclasses

import pytest

from digloop.experiment import above_frac, run_dig, soil_force_trace
from sim.scenario import load_scenario

#: the issue's bound: RMS of the soil force above 50 Hz over its RMS
HIGH_FRAC_MAX = 0.05


@pytest.mark.parametrize("name", ["loam", "loam_mismatch", "stiff_clay_mismatch"])
def test_the_soil_force_has_no_limit_cycle_at_the_plant_step(name):
    sc = dataclasses.replace(load_scenario(name), seed=5)
    force = soil_force_trace(sc)
    assert force[:, 0].std() > 0.0
    assert above_frac(force, sc.step_s, 50.0) <= HIGH_FRAC_MAX


def test_the_dig_converges_with_the_plant_step():
    """0.25, 0.5 and 1 ms against the default 2 ms, the sensors at 1 kHz and the soil's time
    noise on (one path at any step, `sim.soil.NOISE_GRID_S`): the fill within 0.5 % of the
    heaped capacity, the peak soil force within 6 % and the dig's time within 1 % of the
    0.25 ms run. Measured on loam seed 1: fill 0.8968 / 0.8962 / 0.8954 / 0.8935, peak
    107.8 / 108.2 / 109.5 / 113.7 kN (+0.4, +1.6, +5.5 %), dig 6.78 / 6.76 / 6.77 / 6.81 s at
    0.25 / 0.5 / 1 / 2 ms."""
    sc = dataclasses.replace(load_scenario("loam"), seed=1)
    assert sc.step_s == 0.002
    runs = {step_s: run_dig(sc.at_step(step_s)) for step_s in (0.00025, 0.0005, 0.001, 0.002)}
    ref = runs[0.00025]
    assert ref.finished and ref.fill_frac > 0.5
    for step_s, s in runs.items():
        assert s.finished, step_s
        assert abs(s.fill_frac - ref.fill_frac) <= 0.005, step_s
        assert abs(s.peak_digging_force_n - ref.peak_digging_force_n) <= 0.06 * ref.peak_digging_force_n, step_s
        assert abs(s.dig_time_s - ref.dig_time_s) <= 0.01 * ref.dig_time_s, step_s


@pytest.mark.parametrize("seed", [1, 3])
def test_a_bucket_stalled_on_the_boulder_converges_with_the_plant_step(seed):
    """The fixed plan stalls on the boulder: at 2 ms (the default) against 1 ms, the time at
    relief within 5 % and the fill within 0.02 of the heaped capacity. Measured, seeds 1 / 3:
    relief 9.16 / 8.47 s at 1 ms, 9.15 / 8.36 s at 2 ms; fill 0.309 / 0.369 and 0.310 / 0.377
    (seeds 4–6 agree within 1.3 %). Seed 2 is not a test of convergence: the arm's push sits
    at the boulder's break force, at 0.5 and 1 ms the rock breaks loose (6.99 / 6.98 s at
    relief, fill 0.434 / 0.436) and at 2 ms it holds (9.14 s, 0.310); before a lip backing out
    of the face stopped meeting it (`sim.terrain.lip_contact`) all three steps broke it
    (7.81 / 7.77 / 7.48 s). Before the noise had its own grid and "at relief" was read from the
    force, seed 1 gave 8.78 s at 1 ms and 6.92 s at 2 ms."""
    sc = dataclasses.replace(load_scenario("boulder"), seed=seed)
    fine, coarse = run_dig(sc.at_step(0.001)), run_dig(sc)
    assert fine.relief_time_s > 5.0
    assert abs(coarse.relief_time_s - fine.relief_time_s) <= 0.05 * fine.relief_time_s
    assert abs(coarse.fill_frac - fine.fill_frac) <= 0.02
