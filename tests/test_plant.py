"""The simulated machine (sim/plant.py): acceptance tests of the plant.

Statics at rest and under a probe, the inertia bound during slow motion, stall at relief,
bucket fill against swept volume, determinism. All runs are seeded.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest
from conftest import MACHINES, assert_close, pose_at

import kinematics as K
from controller.types import Command, Machine, Measurement
from sim.hydraulics import REF_CAP_AREA_M2, flow_demand, hydraulic_constants
from sim.plant import SimMachine
from sim.scenario import load_scenario, shipped_scenarios
from sim.scenario_records import Probe, Scenario, SoilSpec, TerrainSpec
from sim.scripted import open_loop_dig
from sim.sensors import SensorSettings

STATICS_RTOL = 5e-3  # the 0.5 %


def scenario(machine: str = "default", probes=(), soil: bool = False, seed: int = 7, ground_y: float = 0.0, **kw) -> Scenario:
    return Scenario(
        name="test", machine=machine, seed=seed, duration_s=30.0, soil=SoilSpec("loam", enabled=soil),
        terrain=TerrainSpec.flat(ground_y), probes=tuple(probes), **kw,
    )


def run_script(sm: SimMachine, script, t_end_s: float, every: int = 10, record: bool = False):
    """Write the scripted commands at 100 Hz (``script``: (start s, valve triple)) until t_end."""
    out = []
    k = 0
    tick = 0
    while sm.time_s < t_end_s - 1e-12:
        t = sm.time_s
        while k < len(script) and t >= script[k][0] - 1e-12:
            sm.write(Command(tick, script[k][1]))
            k += 1
        sm.advance(every)
        tick += 1
        if record:
            out.append((sm.read(), sm.ground_truth()))
    return out


def ram_forces_from_truth(m, gt):
    return K.ram_forces(m, gt.p_cap_pa, gt.p_rod_pa)


def assert_off_the_stops(m, gt, margin_m=0.01):
    for c, length in zip(m.cylinders, gt.ram_length_m):
        assert c.length_min_m + margin_m < length < c.length_max_m - margin_m, f"{c.name} at a stroke end ({length:.4f} m)"


# ------------------------------------------------------------------------------------ protocol


def test_implements_the_machine_protocol():
    sm = SimMachine(scenario())
    assert isinstance(sm, Machine)
    m = sm.read()
    assert isinstance(m, Measurement) and m.stamp_s == 0.0
    # a written command acts from the next step (through the valve delay)
    sm.write(Command(0, (0.8, 0.0, 0.0)))
    assert sm.ground_truth().v_ref_m_s == (0.0, 0.0, 0.0)
    assert sm.hydraulics.flow_demand_m3_s[0] > 0.0
    sm.advance(sm.hydraulics.const.delay_steps + 1)
    assert sm.ground_truth().v_ref_m_s[0] > 0.0


def test_sensors_faster_than_the_step_give_the_newest_sample_at_each_step():
    """1 kHz sensors on a 2 ms step: each step's sample is the one at its instant, index 2 per
    step (the transducer lag integrated over the 2 ms gap)."""
    sm = SimMachine(scenario(step_s=0.002))
    assert sm.dt_s == 0.002
    ticks, stamps = [], []
    for _ in range(5):
        sm.step()
        m = sm.read()
        ticks.append(m.tick)
        stamps.append(m.stamp_s)
    assert ticks == [2, 4, 6, 8, 10]
    assert_close(stamps, [0.002, 0.004, 0.006, 0.008, 0.010], atol=1e-12, what="stamps")


def test_sensors_sampled_at_their_rate():
    sm = SimMachine(scenario(step_s=0.001, sensors=SensorSettings(sample_period_s=0.002)))
    stamps = []
    for _ in range(10):
        sm.step()
        stamps.append(sm.read().stamp_s)
    assert_close(stamps, [0.0, 0.002, 0.002, 0.004, 0.004, 0.006, 0.006, 0.008, 0.008, 0.010], atol=1e-12, what="stamps")
    # the measured pressures are the true ones through the transducer model (0.5 % FS noise)
    sm.advance(200)
    meas, gt = sm.read(), sm.ground_truth()
    assert_close(meas.cap_pa(sm.machine.cap_cal), gt.p_cap_pa, atol=5 * 0.01 * 40e6, what="cap pressures")
    assert_close(meas.length_m, gt.ram_length_m, atol=2e-3, what="ram lengths")


# ------------------------------------------------------------------------------------ statics


@pytest.mark.parametrize("name", MACHINES)
def test_at_rest_pressures_reproduce_gravity_statics(name):
    """After a motion and 3 s of settling with the valves closed (soil off), the ram forces
    from the true chamber pressures equal ``ram_forces_for_wrench(q, 0)`` within 0.5 %."""
    sm = SimMachine(scenario(name))
    m = sm.machine
    run_script(sm, [(0.0, (0.3, -0.25, -0.25)), (0.5, (0.0, 0.0, 0.0))], 3.5)
    gt = sm.ground_truth()
    assert_off_the_stops(m, gt)
    assert max(abs(v) for v in gt.qd) < 1e-5, "settled"
    assert_close(ram_forces_from_truth(m, gt), K.ram_forces_for_wrench(m, gt.q, (0.0, 0.0, 0.0)), rtol=STATICS_RTOL, what="ram forces")
    assert_close(gt.ram_force_n, ram_forces_from_truth(m, gt), rtol=1e-12, atol=1e-6, what="pressures ↔ forces")


@pytest.mark.parametrize("name", MACHINES)
@pytest.mark.parametrize("wrench", [(-20000.0, 5000.0, 0.0), (-25000.0, -10000.0, 1000.0)])
def test_held_arm_recovers_a_constant_probe(name, wrench):
    """Soil off, valves closed, a constant probe from t = 0: once the oil springs have taken
    the load, `kinematics.tool_wrench` on the true pressures and q recovers it within 0.5 %.
    (Wrenches are for the 20-t default; scaled by the total cap area for other machines.)"""
    size = sum(c.cap_area_m2 for c in K.shipped_machine(name).cylinders) / REF_CAP_AREA_M2
    wrench = tuple(size * w for w in wrench)
    sm = SimMachine(scenario(name, probes=[Probe("constant", wrench)]))
    m = sm.machine
    lim = sm.hydraulics.const.cylinders
    hold = K.ram_forces_for_wrench(m, m.q_ref, wrench)
    assert all(0.8 * c.f_min_hold_n < f < 0.8 * c.f_max_hold_n for c, f in zip(lim, hold)), "holdable without port relief"
    sm.run_until(3.0)
    gt = sm.ground_truth()
    assert gt.probe_wrench == wrench and gt.soil_wrench == (0.0, 0.0, 0.0)
    est = K.tool_wrench(m, gt.q, ram_forces_from_truth(m, gt))
    scale = math.hypot(wrench[0], wrench[1])
    assert_close(est, wrench, atol=STATICS_RTOL * scale, what="estimated wrench")


# Boom raise at u = 0.3 (22 % of its flow: ram 0.070 m/s, tool point ≈ 0.6 m/s on the default
# machine) under the 20 kN probe.
SLOW_COMMAND = (0.3, 0.0, 0.0)
UNEXPLAINED_ATOL_N = 10.0


def lag_inertia_wrench(sm: SimMachine, command) -> np.ndarray:
    """The rigid-arm inertial wrench of the boom's start-up at q_ref, −J⁻ᵀ M e₁ q̈₁, with the
    ram accelerating at the flow lag's initial rate v_ss / τ (q̈₁ = v_ss / (τ r₁))."""
    m, const = sm.machine, sm.hydraulics.const
    v_ss = flow_demand(const, command)[0] / const.cylinders[0].cap_area_m2
    qdd1 = v_ss / const.params.lag_s / K.moment_arms(m, m.q_ref)[0]
    tau = np.array(sm.arm.mass_matrix(m.q_ref))[:, 0] * qdd1
    return -np.linalg.solve(np.array(K.jacobian(m, m.q_ref)).T, tau)


def test_slow_motion_error_is_the_inertia():
    """While the boom rises slowly under a constant probe, the quasi-static estimate errs by
    exactly the inertial wrench: F̂ − F = −J⁻ᵀ (M q̈ + C q̇), q̈ from the true trajectory.

    Measured on the default machine (3 s of motion from rest): the error peaks during the
    start-up (2.2 kN in Fx, 6.4 kN in Fy, 6.7 kN in |F|, 4.1 kN·m in Mz — the valve opening and
    flow lag accelerating the arm; 0.65 and 0.62 of the rigid-arm inertia of the lag's initial
    acceleration, `lag_inertia_wrench`: 10.4 kN, 6.6 kN·m) and stays below ≈ 100 N / 100 N·m
    in steady motion after 1 s (≈ 1 % and 1.5 % of that scale); the inertia term explains it to
    within 1 % + 10 N (≈ 1.4 N measured; the rest is the O(Δt) offset between the pose of the
    step's start and its end).
    """
    wrench = (-20000.0, 5000.0, 0.0)
    sm = SimMachine(scenario(probes=[Probe("constant", wrench)]), q0=K.shipped_machine("default").q_ref)  # the scale is taken at q_ref
    m, arm, dt = sm.machine, sm.arm, sm.dt_s
    sm.run_until(3.0)
    sm.write(Command(0, SLOW_COMMAND))
    prev = sm.ground_truth()
    err, inertia = [], []
    for _ in range(3000):
        sm.step()
        gt = sm.ground_truth()
        f = ram_forces_from_truth(m, gt)
        err.append(np.array(K.tool_wrench(m, gt.q, f)) - np.array(gt.wrench))
        qdd = (np.array(gt.qd) - np.array(prev.qd)) / dt
        tau = np.array(arm.mass_matrix(prev.q)) @ qdd + np.array(arm.bias_torques(prev.q, prev.qd))
        inertia.append(-np.linalg.solve(K.jacobian(m, prev.q).T, tau))
        prev = gt
    err, inertia = np.array(err), np.array(inertia)
    # the arm moved at the commanded boom rate (tool speed |J e₁| v_ss / r₁ at q_ref)
    const = sm.hydraulics.const
    v_ss = flow_demand(const, SLOW_COMMAND)[0] / const.cylinders[0].cap_area_m2
    j = K.jacobian(m, m.q_ref)
    tip_speed = math.hypot(j[0][0], j[1][0]) * v_ss / K.moment_arms(m, m.q_ref)[0]
    assert math.hypot(*sm.ground_truth().tool_velocity_m_s) > 0.5 * tip_speed, "the arm moved"
    peak = np.abs(inertia).max(axis=0)
    assert peak.max() > 100.0 * UNEXPLAINED_ATOL_N, "start-up inertia is visible"
    assert (np.abs(err - inertia) <= 0.01 * peak + UNEXPLAINED_ATOL_N).all(), f"unexplained error {np.abs(err - inertia).max(axis=0)}"
    # the stated bounds, against the rigid-arm inertia of the flow lag's initial acceleration:
    # the start-up peak is that inertia (within the oil-spring dynamics), steady motion a few % of it
    w = lag_inertia_wrench(sm, SLOW_COMMAND)
    scale = np.array([math.hypot(w[0], w[1]), abs(w[2])])
    size = np.column_stack([np.hypot(err[:, 0], err[:, 1]), np.abs(err[:, 2])])  # |F| (N), |Mz| (N·m)
    assert (0.4 * scale <= size.max(axis=0)).all() and (size.max(axis=0) <= 1.25 * scale).all(), f"start-up peak {size.max(axis=0)} vs {scale}"
    assert (size[1000:].max(axis=0) <= 0.03 * scale).all(), f"steady error {size[1000:].max(axis=0)} vs {scale}"


def bucket_stall_case(m, overpower: float = 1.05):
    """Pose and probe for the stall test, from the machine.

    Among the poses of a 7 × 7 × 13 grid over 20–80 % of the boom, stick and bucket joint
    ranges where the bucket cylinder decides the ISO bucket force (`kinematics.tool_force_rating`), the probe along the rated
    direction (perpendicular to the bucket radius, resisting the curl) is sized ``overpower``
    times what the bucket cylinder can push at the main relief, gravity included. Kept are
    the poses where the held arm carries it — the bucket below its port relief, boom and stick
    within 60 % of theirs (the probe is a step: room for the oil springs' overshoot); of those,
    the one where boom and stick are furthest from their port relief.
    """
    lim = hydraulic_constants(m).cylinders
    f_work = lim[2].f_max_work_n
    best = None
    grid = np.linspace(0.2, 0.8, 7)
    for frac in itertools.product(grid, grid, np.linspace(0.2, 0.8, 13)):
        q = pose_at(m, frac)
        rating = K.tool_force_rating(m, q, "bucket")
        if rating.limiting != "bucket":
            continue
        t = K.fk_jac(m.linkage, *q)
        radius = math.hypot(t[5], t[8])
        d = (math.cos(rating.direction_rad), math.sin(rating.direction_rad))
        assert_close(d, (t[5] / radius, t[8] / radius), atol=1e-12, what="rated direction")  # resists the curl (q3 decreasing)
        p_stall = (K.gravity_torques(m, q)[2] - K.moment_arms(m, q)[2] * f_work) / radius
        wrench = (overpower * p_stall * d[0], overpower * p_stall * d[1], 0.0)
        hold = K.ram_forces_for_wrench(m, q, wrench)
        if not f_work < hold[2] < lim[2].f_max_hold_n:
            continue
        use = max(f / c.f_max_hold_n if f > 0.0 else f / c.f_min_hold_n for c, f in zip(lim[:2], hold[:2]))
        if use < 0.6 and (best is None or use < best[0]):
            best = (use, q, wrench)
    assert best is not None, "no pose where the bucket cylinder alone is overpowered"
    return best[1], best[2]


def test_overpowered_bucket_stalls_at_relief():
    """A probe 5 % beyond what the bucket cylinder can push at the main relief opposes a full
    curl command: the bucket is pushed open until the probe's moment balances the relief
    force, and stalls there — cap side at the working pressure, ram velocity 0, within the
    stroke; boom and stick hold below their port relief throughout.

    Pose and probe from `bucket_stall_case` (default machine: 40/80/35 % of the boom, stick and
    bucket joint ranges, probe 107.5 kN; held, boom and stick use 47 % and 49 % of their port
    relief, at most 19.7 MPa during the run). The step load first sags the bucket open on its
    oil spring (7.1°); with the valve open the ram force sits at the relief, and the bucket
    settles 3.5° open of the start pose after a lightly damped oscillation about the balance
    (≈ 1.9 Hz; the relief force does not depend on the ram speed, so the damping comes from the
    oil springs of the rest of the arm): |L̇| < 1e-4 m/s from ≈ 9 s after the valve opens, 2e-7
    m/s at 15 s, where it is checked; the balance holds to 4e-8.
    """
    m = K.shipped_machine("default")
    q, wrench = bucket_stall_case(m)
    sm = SimMachine(scenario(probes=[Probe("constant", wrench)]), q0=q)
    sm.run_until(1.0)
    sm.write(Command(0, (0.0, 0.0, 1.0)))
    p_arm = 0.0
    while sm.time_s < 16.0 - 1e-9:
        sm.step()
        gt = sm.ground_truth()
        p_arm = max(p_arm, *gt.p_cap_pa[:2], *gt.p_rod_pa[:2])
    assert gt.valve[2] == 1.0 and gt.v_ref_m_s[2] > 0.3, "the valve is wide open"
    assert abs(gt.ram_velocity_m_s[2]) < 1e-4, "stalled"
    assert_close(gt.p_cap_pa[2], m.working_pressure_pa, rtol=1e-3, what="bucket cap at main relief")
    assert_off_the_stops(m, gt)
    assert p_arm < m.holding_pressure_pa, "boom and stick below their port relief"
    # pushed open (q3 increasing: the ram retracted), to where the probe's moment balances the relief force
    assert gt.q[2] > q[2] and gt.ram_length_m[2] < K.ram_lengths(m, q)[2]
    f_work = hydraulic_constants(m).cylinders[2].f_max_work_n
    assert_close(K.ram_forces_for_wrench(m, gt.q, wrench)[2], f_work, rtol=1e-4, what="balance at the stall")


def test_cylinder_on_its_end_stop_holds_at_relief():
    """A cylinder driven onto its stroke end stops there with its pressure at the main relief
    (the stop takes the force). The bucket ram runs from q_ref at full flow: it arrives after
    the valve delay + lag + the rest of its stroke at full speed (default machine: 0.55 m at
    0.32 m/s, ≈ 1.94 s); it is checked 0.5 s later."""
    sm = SimMachine(scenario())
    m, const = sm.machine, sm.hydraulics.const
    c = const.cylinders[2]
    travel = (m.cylinders[2].length_max_m - K.ram_lengths(m, m.q_ref)[2]) / (c.flow_max_m3_s / c.cap_area_m2)
    sm.write(Command(0, (0.0, 0.0, 1.0)))
    sm.run_until(const.params.delay_s + const.params.lag_s + travel + 0.5)
    gt = sm.ground_truth()
    assert_close(gt.ram_length_m[2], m.cylinders[2].length_max_m, atol=1e-9, what="at the stop")
    assert gt.ram_velocity_m_s[2] == 0.0
    assert_close(gt.p_cap_pa[2], m.working_pressure_pa, rtol=1e-9, what="cap at relief")


# ------------------------------------------------------------------------------------ cutting

# The scripted dig (`sim.scripted.open_loop_dig`, also bench/sim.py's): open-loop valve commands derived from the
# machine. Task-space waypoints scaled by the chain length a1 + a2 + a3 (≈ 10 m on the 20-t
# default; the figures below are fractions of it): start 0.04 above the ground at 0.68 in front
# of the slew axis, penetrate at 45° to 0.04 deep, drag 0.22 towards the machine at that depth, break out (the bucket joint rises
# 2.5 × the depth while the bucket curls a third of its curl), then curl fully while the bucket
# joint rises 0.1 more. Each leg is cut into short pieces; each piece is one
# constant valve command that moves every ram from its IK length at the piece's start to the
# one at its end in the same time (the inverse of `sim.hydraulics.flow_demand`'s dead band, the
# slowest ram at the leg's fraction of its full speed, the pump never oversubscribed). The
# valve delay and lag only shift the motion; the soil's resistance is left to the hydraulics.
def test_fill_follows_swept_volume_and_saturates():
    """The open-loop dig (`open_loop_dig`) in loam: the terrain loses what the bucket sweeps,
    the fill follows the swept bank volume × swell and saturates at the heaped capacity.

    Measured on the default machine (script 8.9 s): the tip enters the ground at 0.9 s and
    cuts ≈ 0.45 m deep (0.40 planned) from 1.8 s; the bucket is full at 5.5 s; 1.13 bank m³
    swept (× swell = 1.19 × the capacity; up to 0.16 m³ heaped ahead of the lip), the soil
    resists with up to 146 kN; the bucket is out of the ground at 7.5 s, held at 13 s with the tip 1.8 m up, 1618 kg payload
    (boom ram force 1.47 × the empty one). The open-loop script works for depths 0.035–0.04 and
    drags 0.20–0.24 of the scale (not all pairs); at 0.045 the full bucket does not break out.
    """
    m = K.shipped_machine("default")
    q0, script = open_loop_dig(m)
    assert K.forward(m, q0).y > m.ground_y_m, "the dig starts above the ground"
    sm = SimMachine(load_scenario("loam"), q0=q0)
    fill = sm.fill
    area0 = sm.terrain.area_m2()
    rec = [gt for _, gt in run_script(sm, script, 10.0, every=round(0.01 / sm.dt_s), record=True)]
    fills = np.array([g.fill_frac for g in rec])
    swept = np.array([g.swept_bank_m3 for g in rec])
    cap = m.bucket_capacity_m3
    # the terrain lost exactly what was swept
    assert_close(m.bucket_width_m * (area0 - sm.terrain.area_m2()), rec[-1].swept_bank_m3, rtol=1e-9, what="terrain volume")
    assert rec[-1].dumped_bank_m3 == 0.0
    # below capacity: loose volume = swell × bank volume swept
    below = fills < 1.0
    assert below.sum() > 50 and swept[below].max() > 0.5 * cap / fill.swell
    assert_close(fills[below] * cap, fill.swell * swept[below], rtol=1e-9, atol=1e-12, what="fill vs swept")
    # it rises monotonically and saturates at the heaped capacity; the rest heaps ahead
    assert (np.diff(fills) >= 0.0).all()
    assert fills[-1] == 1.0
    assert fill.swell * swept[-1] > 1.05 * cap
    assert max(g.heap_m3 for g in rec) > 0.0
    assert_close(rec[-1].payload_kg, fill.density_kg_m3 * cap / fill.swell, rtol=1e-12, what="payload")
    # the soil resisted the drag
    assert max(math.hypot(g.soil_wrench[0], g.soil_wrench[1]) for g in rec) > 30e3
    # the payload is in the dynamics: held still above the ground, the pressures carry it
    sm.run_until(13.0)
    gt = sm.ground_truth()
    assert_off_the_stops(m, gt, margin_m=1e-3)
    assert gt.soil_wrench == (0.0, 0.0, 0.0) and gt.payload_kg > 1000.0
    f = ram_forces_from_truth(m, gt)
    assert_close(f, K.ram_forces_for_wrench(m, gt.q, (0.0, 0.0, 0.0), payload_kg=gt.payload_kg), rtol=STATICS_RTOL, what="loaded statics")
    assert abs(f[0] / K.ram_forces_for_wrench(m, gt.q, (0.0, 0.0, 0.0))[0] - 1.0) > 0.2


# ------------------------------------------------------------------------------------ determinism

FAST_DIG = ((0.0, (-0.6, 0.0, -0.5)), (1.0, (-0.3, 0.8, 0.0)))


def _record(seed: int):
    sc = dataclasses.replace(load_scenario("loam"), seed=seed)
    return run_script(SimMachine(sc), FAST_DIG, 2.0, every=1, record=True)


def test_same_seed_identical_run_different_seed_different_soil():
    a = _record(11)
    b = _record(11)
    assert len(a) == round(2.0 / SimMachine("loam").dt_s)  # 2 s, every step
    for (ma, ga), (mb, gb) in zip(a, b):
        assert ma == mb
        assert ga == gb
    soil = np.array([g.soil_wrench[:2] for _, g in a])
    assert np.abs(soil).max() > 10e3, "the bucket met the soil within 2 s"
    c = _record(12)
    soil_c = np.array([g.soil_wrench[:2] for _, g in c])
    diff = np.abs(soil - soil_c).max()
    assert diff > 0.05 * np.abs(soil).max(), f"seed 12 gives nearly the same soil forces (max diff {diff:.3g} N)"
    assert any(ma.cap_v != mc.cap_v for (ma, _), (mc, _) in zip(a, c))


@pytest.mark.parametrize("name", shipped_scenarios())
def test_every_shipped_scenario_runs(name):
    sm = SimMachine(name)
    sm.write(Command(0, (-0.45, 0.3, 0.2)))
    sm.run_until(1.5)
    gt = sm.ground_truth()
    assert gt.step == round(1.5 / sm.dt_s) and math.isfinite(sum(gt.q + gt.qd + gt.p_cap_pa + gt.p_rod_pa))
    assert sm.read().stamp_s <= gt.time_s


def test_the_simulator_sends_what_the_boundary_would_make():
    """`SimMachine.read` builds its measurements with the trusted constructor: they must already
    be what `Measurement.checked` makes of them (plain floats and bools), faults included."""
    from controller.types import Measurement

    sm = SimMachine("faults", K.default_machine())
    for _ in range(60):
        m = sm.read()
        assert Measurement.checked(m) == m or any(v != v for v in m.cap_v + m.rod_v + m.length_m)
        assert all(type(v) is float for v in (m.stamp_s, *m.cap_v, *m.rod_v, *m.length_m))
        assert all(type(b) is bool for b in m.cap_valid + m.rod_valid + m.length_valid)
        sm.advance(100)
