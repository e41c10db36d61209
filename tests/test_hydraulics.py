"""Valve-controlled cylinders (sim/hydraulics.py), each driving a 1-DOF mass load.

The load is integrated exactly as `sim.arm` integrates the arm: semi-implicit Euler with the
ram's damping taken implicitly, m v⁺ = m v + Δt (f0 − c v⁺ − F_load).
"""

from __future__ import annotations

import math

import pytest
from conftest import MACHINES, assert_close, examples
from hypothesis import given, settings
from hypothesis import strategies as st

import kinematics as K
from sim.hydraulics import REF_CAP_AREA_M2, HydraulicParams, Hydraulics, chamber_pressures, flow_demand, hydraulic_constants

DT_S = 1e-3
M_LOAD_KG = 4000.0  # mass reflected to the rod


@pytest.fixture(params=MACHINES, scope="module")
def machine(request) -> K.Machine:
    return K.shipped_machine(request.param)


class Rig:
    """Three rams, each pushing its own mass against a load force (N) or a rigid block."""

    def __init__(self, machine, load_n=(0.0, 0.0, 0.0), params=HydraulicParams(), mass_kg=M_LOAD_KG):
        self.h = Hydraulics(machine, params, DT_S, effective_mass_kg=(mass_kg,) * 3)
        self.load = list(load_n)
        self.m = mass_kg
        self.v = [0.0, 0.0, 0.0]
        self.x = [0.0, 0.0, 0.0]
        self.blocked = [False, False, False]
        self.spring = [None, None, None]  # (stiffness N/m, position m) of a damped obstacle, or None
        self.h.reset(load_n)

    def _solve(self, fc):
        v = list(self.v)
        for i in range(3):
            if self.blocked[i]:
                v[i] = 0.0
                continue
            load = self.load[i]
            damp = fc[3 + i]
            if self.spring[i] is not None and self.x[i] > self.spring[i][1]:
                k, x0 = self.spring[i]
                load += k * (self.x[i] - x0)
                damp += 2.0 * 0.3 * math.sqrt(k * self.m)  # the obstacle's own damping, ζ = 0.3
            v[i] = (self.m * self.v[i] + DT_S * (fc[i] - load)) / (self.m + DT_S * damp)
        return v

    def step(self):
        fc = self.h.begin_step(*self.v)
        v = self._solve(fc)
        again = self.h.recheck(*v)
        if again is not None:
            v = self._solve(again)
        self.h.end_step(*v)
        self.v = v
        self.x = [x + DT_S * vi for x, vi in zip(self.x, v)]

    def run(self, seconds):
        out = []
        for _ in range(round(seconds / DT_S)):
            self.step()
            out.append((list(self.v), list(self.h.force_n), list(self.h.v_ref)))
        return out


def test_documented_constants(machine):
    const = hydraulic_constants(machine)
    cap_total = sum(c.cap_area_m2 for c in machine.cylinders)
    # pump flow scales with the total cap area: 2 × 214.5 L/min on the CAT 320's cylinders
    assert_close(const.pump_flow_m3_s * 60e3, 429.0 * cap_total / REF_CAP_AREA_M2, rtol=1e-12, what="pump flow")
    assert const.delay_steps == 60
    if abs(cap_total / REF_CAP_AREA_M2 - 1.0) < 1e-9:  # the 20-t class of the reference
        for c in const.cylinders[:2]:
            assert 1.0 <= c.natural_freq_hz <= 6.0, f"{c.name}: {c.natural_freq_hz:.2f} Hz is not 'a few Hz'"
    for c in const.cylinders:
        assert c.f_max_work_n < c.f_max_hold_n and c.f_min_hold_n < c.f_min_work_n < 0.0


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_velocity_step_response_shows_delay_lag_and_final_speed(machine, direction):
    rig = Rig(machine, load_n=(5e3, 5e3, 5e3))
    rig.h.set_command((direction, direction * 0.0, 0.0))
    out = rig.run(2.0)
    c = rig.h.const.cylinders[0]
    area = c.cap_area_m2 if direction > 0 else c.rod_area_m2
    v_final = direction * c.flow_max_m3_s / area
    n_delay = rig.h.const.delay_steps
    # nothing moves during the transport delay
    assert all(o[2][0] == 0.0 for o in out[:n_delay])
    assert abs(out[n_delay - 1][0][0]) < 1e-9
    # first-order lag: v_ref reaches 1 − e⁻¹ of its final value one τ after the delay
    tau_steps = round(rig.h.const.params.lag_s / DT_S)
    assert_close(out[n_delay + tau_steps - 1][2][0], v_final * (1.0 - math.exp(-1.0)), rtol=0.01, what="v_ref at delay + τ")
    # the load follows, and ends at Q / A
    assert abs(out[n_delay + tau_steps][0][0]) < abs(v_final) * 0.8
    assert_close(out[-1][0][0], v_final, rtol=1e-3, what="final velocity = Q/A")
    # steady motion carries no viscous force: the ram force is back at the load
    assert_close(out[-1][1][0], 5e3, rtol=1e-3, what="steady force")


def test_dead_band(machine):
    rig = Rig(machine, load_n=(1e4, -1e4, 2e4))
    rig.h.set_command((0.1, -0.1, 0.05))
    out = rig.run(1.0)
    assert all(o[2] == [0.0, 0.0, 0.0] for o in out)
    assert_close(out[-1][0], (0.0, 0.0, 0.0), atol=1e-12, what="velocity inside the dead band")
    assert_close(out[-1][1], (1e4, -1e4, 2e4), rtol=1e-12, what="held force")
    # just outside: (|u| − 0.1) / 0.9 of the flow
    const = rig.h.const
    q = flow_demand(const, (0.55, -0.325, 0.0))
    assert_close(q, (0.5 * const.cylinders[0].flow_max_m3_s, -0.25 * const.cylinders[1].flow_max_m3_s, 0.0), rtol=1e-12, what="flow past the dead band")


def test_flow_sharing(machine):
    const = hydraulic_constants(machine)
    pump = const.pump_flow_m3_s
    # one function alone gets its full flow
    assert_close(flow_demand(const, (1.0, 0.0, 0.0)), (const.cylinders[0].flow_max_m3_s, 0.0, 0.0), rtol=1e-12, what="boom alone")
    # all three: the demands (1 + 1 + 0.5 pump) are scaled down together to the pump flow
    q = flow_demand(const, (1.0, -1.0, 1.0))
    assert_close(abs(q[0]) + abs(q[1]) + abs(q[2]), pump, rtol=1e-12, what="shared total")
    assert_close([q[0] / q[2], -q[1] / q[2]], [2.0, 2.0], rtol=1e-12, what="proportions kept")
    # and the cylinders run at the shared speeds
    rig = Rig(machine)
    rig.h.set_command((1.0, -1.0, 1.0))
    out = rig.run(2.0)
    c = const.cylinders
    assert_close(out[-1][0], (q[0] / c[0].cap_area_m2, q[1] / c[1].rod_area_m2, q[2] / c[2].cap_area_m2), rtol=1e-3, what="shared speeds")


def test_blocked_cylinder_stalls_at_relief(machine):
    """Working cylinder against a rigid block: pressure at the main relief, velocity 0."""
    rig = Rig(machine, load_n=(2e4, 2e4, 2e4))
    rig.blocked = [True, True, True]
    rig.h.set_command((1.0, -1.0, 0.0))
    rig.run(3.0)
    pc, pr = rig.h.pressures()
    const = rig.h.const
    assert_close(pc[0], const.p_work_pa, rtol=1e-12, what="boom cap at main relief")
    assert_close(pr[1], const.p_work_pa, rtol=1e-12, what="stick rod at main relief")
    assert rig.h.saturated[:2] == (1, -1)
    assert_close(rig.h.force_n[2], 2e4, rtol=1e-12, what="idle cylinder unchanged")


def test_cylinder_against_a_stiff_obstacle_stalls(machine):
    """Extending into a stiff obstacle (1e8 N/m, ζ = 0.3): it advances until the obstacle takes
    the relief force, then stops with its cap side at the main relief."""
    rig = Rig(machine)
    rig.spring = [(1e8, 0.02), (1e8, 0.02), (1e8, 0.02)]
    rig.h.set_command((1.0, 1.0, 1.0))
    out = rig.run(4.0)
    const = rig.h.const
    pc, _ = rig.h.pressures()
    for i in range(3):
        assert abs(out[-1][0][i]) < 1e-6, "stalled"
        assert_close(pc[i], const.p_work_pa, rtol=1e-9, what=f"{const.cylinders[i].name} cap pressure")
        assert_close(1e8 * (rig.x[i] - 0.02), const.cylinders[i].f_max_work_n, rtol=1e-3, what="obstacle force = relief force")


def test_port_relief_limits_a_closed_valve(machine):
    """Valve closed, an external pull beyond what the rod side can hold: the port relief
    opens at the holding pressure and the cylinder is dragged out."""
    const = hydraulic_constants(machine)
    pull = 1.2 * const.cylinders[2].f_min_hold_n  # more tension than the port relief holds
    rig = Rig(machine, load_n=(0.0, 0.0, pull))
    rig.h.reset((0.0, 0.0, 0.0))
    out = rig.run(1.0)
    _, pr = rig.h.pressures()
    assert_close(pr[2], const.p_hold_pa, rtol=1e-9, what="rod side at port relief")
    assert out[-1][0][2] > 0.0, "dragged out"


@settings(max_examples=examples(200), deadline=None)
@given(frac=st.floats(0.0, 1.0), i=st.integers(0, 2))
def test_pressures_reproduce_the_force(frac, i):
    m = K.shipped_machine(MACHINES[0])
    const = hydraulic_constants(m)
    c = const.cylinders[i]
    f = c.f_min_hold_n + frac * (c.f_max_hold_n - c.f_min_hold_n)
    pc, pr = chamber_pressures(f, c.cap_area_m2, c.rod_area_m2, const.p_back_pa)
    assert_close(pc * c.cap_area_m2 - pr * c.rod_area_m2, f, rtol=1e-12, atol=1e-6, what="f = p_cap A_cap − p_rod A_rod")
    assert_close(min(pc, pr), const.p_back_pa, rtol=1e-12, what="return side at back pressure")
    assert max(pc, pr) <= const.p_hold_pa * (1 + 1e-12)


def test_pressures_continuous_at_the_switch():
    m = K.shipped_machine(MACHINES[0])
    const = hydraulic_constants(m)
    c = const.cylinders[0]
    f0 = const.p_back_pa * (c.cap_area_m2 - c.rod_area_m2)
    below = chamber_pressures(f0 * (1 - 1e-12), c.cap_area_m2, c.rod_area_m2, const.p_back_pa)
    above = chamber_pressures(f0, c.cap_area_m2, c.rod_area_m2, const.p_back_pa)
    assert_close(below, above, rtol=1e-9, what="pressures either side of f₀")


def test_valve_at_rest_holds_the_load(machine):
    # loads of 60 % (boom, pushing), 10 % (stick, pulling) and 20 % (bucket) of what each ram
    # can carry at the working pressure
    c, p = machine.cylinders, machine.working_pressure_pa
    load = (0.6 * p * c[0].cap_area_m2, -0.1 * p * c[1].rod_area_m2, 0.2 * p * c[2].cap_area_m2)
    rig = Rig(machine, load_n=load)
    out = rig.run(2.0)
    assert_close(out[-1][1], load, rtol=0.0, atol=0.0, what="held forces")
    assert out[-1][0] == [0.0, 0.0, 0.0]


def test_damping_ratio_from_the_overshoot(machine):
    """A load step on a held cylinder (mass = m_eff): the overshoot of a spring–damper with
    ζ = 0.5 is e^{−ζπ/√(1−ζ²)} ≈ 16 %; accept ζ in 0.3–0.7 (37 %–5 %)."""
    rig = Rig(machine, load_n=(0.0, 0.0, 0.0))
    rig.load = [1e4, 1e4, 1e4]
    out = rig.run(2.0)
    for i in range(3):
        xs = []
        x = 0.0
        for v, _, _ in out:
            x += DT_S * v[i]
            xs.append(x)
        final = xs[-1]
        overshoot = min(xs) / final - 1.0  # the load pushes the rod in: x goes negative
        assert 0.05 <= overshoot <= 0.37, f"cylinder {i}: overshoot {overshoot:.3f}"


def test_deterministic(machine):
    a = Rig(machine, load_n=(3e4, 1e4, 5e3))
    b = Rig(machine, load_n=(3e4, 1e4, 5e3))
    for rig in (a, b):
        rig.h.set_command((0.7, -0.4, 0.9))
    assert a.run(0.5) == b.run(0.5)
