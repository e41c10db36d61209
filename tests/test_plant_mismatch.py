"""The plant differs from its drawing (sim/mismatch.py, the ``[plant]`` section of sim/scenario.py,
the plant step of sim/plant.py): mass and CoG deviations, cylinder seal friction.

No ``[plant]`` is today's plant; the deviated machine's statics are `kinematics`' on it; the
friction reaching the linkage is exactly the ground truth's ``friction_n``, dissipates, and
holds a ram at rest without creep or chatter; parse errors name the dotted key; the shipped
mismatch scenarios load. All runs are seeded.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from importlib import resources

import numpy as np
import pytest
from conftest import assert_close, examples
from hypothesis import given, settings
from hypothesis import strategies as st

import kinematics as K
from controller.types import Command
from kinematics.dynamics import Inertia
from kinematics.friction import CylinderFriction
from kinematics.machine import _derive_mass, machine_from_dict
from sim.mismatch import BODY_NAMES, BodyDeviation, PlantMismatch
from sim.plant import SimMachine
from sim.scenario import ScenarioError, load_scenario, parse_scenario
from sim.scenario_records import Scenario, SoilSpec, TerrainSpec
from sim.scripted import open_loop_dig

LOAM = resources.files("sim").joinpath("scenarios", "loam.toml").read_text(encoding="utf-8")
MISMATCH = ("loam_mismatch", "stiff_clay_mismatch", "free_motion")
ZERO = (0.0, 0.0, 0.0)

DEVIATED = PlantMismatch(
    boom=BodyDeviation(0.05, 0.08, -0.04),
    stick=BodyDeviation(-0.06, -0.05, 0.03),
    bucket=BodyDeviation(0.04, 0.03, -0.06),
    rocker=BodyDeviation(-0.03, 0.02, 0.0),
    link=BodyDeviation(0.05, 0.0, 0.02),
)
FRICTION = (
    CylinderFriction(3500.0, 12000.0, 4550.0),
    CylinderFriction(2500.0, 9000.0, 3250.0),
    CylinderFriction(2000.0, 6000.0, 2600.0),
)


def free(plant: PlantMismatch = PlantMismatch(), **kw) -> Scenario:
    """Soil off, no probes: nothing but gravity and the rams act on the arm."""
    return Scenario(name="free", machine="default", seed=3, duration_s=30.0, soil=SoilSpec("loam", enabled=False),
                    terrain=TerrainSpec.flat(0.0), plant=plant, **kw)


def truths(sm: SimMachine, script, t_end_s: float, every: int = 1):
    """Ground truth after every ``every`` steps while writing ``script`` ((start s, valve))."""
    out, k, tick = [], 0, 0
    while sm.time_s < t_end_s - 1e-12:
        while k < len(script) and sm.time_s >= script[k][0] - 1e-12:
            sm.write(Command(tick, script[k][1]))
            k += 1
        sm.advance(every)
        tick += 1
        out.append(sm.ground_truth())
    return out


# ------------------------------------------------------------------------- no [plant] = today


def test_without_plant_the_plant_is_the_machine_file():
    sm = SimMachine("loam")
    assert sm.scenario.plant == PlantMismatch() and sm.scenario.plant.is_nominal
    assert sm.plant_machine is sm.machine and sm.arm.machine is sm.machine
    assert sm._friction is None  # no friction code runs in the step
    assert sm.ground_truth().friction_n == ZERO


# The state after 2.5 s of `open_loop_dig` in the shipped loam (a command every 10 ms), as the
# plant computed it before ``[plant]`` existed (recorded with that code; the new code was
# bit-equal), re-recorded when the soil's time noise moved to its own time grid
# (`sim.soil.NOISE_GRID_S`): q, q̇, p_cap, p_rod, soil wrench, fill.
BEFORE_PLANT = (
    (0.2852727406559344, -1.3664736407043034, -1.0447502535692907),
    (0.03607902630290322, -0.19492610286837264, 0.08824082114821559),
    (10981596.065161092, 13355857.089751592, 16345938.502702493),
    (700000.0, 700000.0, 700000.0),
    (54965.02252864958, -15615.95332969647, 0.0),
    0.2497916202842216,
)


def test_without_plant_the_run_is_the_one_before_plant_existed():
    q0, script = open_loop_dig(K.default_machine())
    sm = SimMachine("loam", q0=q0)
    gt = truths(sm, script, 2.5, every=round(0.01 / sm.dt_s))[-1]
    assert gt.step == round(2.5 / sm.dt_s)
    got = (gt.q, gt.qd, gt.p_cap_pa, gt.p_rod_pa, gt.soil_wrench, gt.fill_frac)
    for what, a, e in zip(("q", "qd", "p_cap", "p_rod", "soil", "fill"), got, BEFORE_PLANT):
        assert_close(a, e, rtol=1e-12, atol=1e-12, what=what)


def test_an_empty_or_all_zero_plant_section_changes_nothing_bit_for_bit(tmp_path):
    """No ``[plant]``, an empty one and one that spells out zeros give equal ground truth and
    measurements, step for step, through a scripted dig in the soil (relief, recheck, cutting)."""
    zeros = ("\n[plant]\n[plant.boom]\nmass_frac = 0.0\ncog_dx_m = 0\n[plant.friction.stick]\ncoulomb_n = 0.0\n"
             "viscous_n_s_per_m = 0\nstiction_n = 0.0\n")
    runs = []
    for extra in ("", "\n[plant]\n", zeros):
        path = tmp_path / f"loam{len(runs)}.toml"
        path.write_text(LOAM + extra, encoding="utf-8")
        sc = load_scenario(path)
        assert sc.plant.is_nominal
        sm = SimMachine(sc)
        q0, script = open_loop_dig(sm.machine)
        sm = SimMachine(sc, q0=q0)
        runs.append([(gt, sm.read()) for gt in truths(sm, script, 2.5, every=round(0.01 / sm.dt_s))])
    assert len(runs[0]) == 250  # 2.5 s, every 10 ms
    # repr: the shortest round-trip form of every float, so equal text is equal bits (NaN included)
    assert repr(runs[0]) == repr(runs[1]) == repr(runs[2])
    assert max(abs(f) for gt, _ in runs[0] for f in gt.soil_wrench[:2]) > 10e3, "the bucket cut the soil"


# ------------------------------------------------------------------------- masses and CoGs


def _masses(mm) -> list[float]:
    """The numbers of a `MassModel` that a machine file gives (all but ``inertia_kgm2``)."""
    return [getattr(mm, f.name) for f in dataclasses.fields(mm) if f.name != "inertia_kgm2"]


def test_plant_machine_matches_a_machine_file_with_the_deviated_bodies():
    """`PlantMismatch.plant_machine` equals the machine loaded from default.toml with each
    body's mass scaled and its CoG moved (global, reference pose) — the loader's own
    derivation of the mass model — and its bodies re-derive to its mass model."""
    nominal = K.default_machine()
    pm = DEVIATED.plant_machine(nominal)
    text = resources.files("kinematics").joinpath("machines", "default.toml").read_text(encoding="utf-8")
    data = tomllib.loads(text)
    th1 = nominal.q_ref[0]
    th2 = th1 + nominal.q_ref[1]
    p = nominal.pins
    frames = {"boom": th1, "stick": th2, "bucket": th2 + nominal.q_ref[2],
              "rocker": math.atan2(p.linkage_pin[1] - p.rocker_pivot[1], p.linkage_pin[0] - p.rocker_pivot[0]),
              "link": math.atan2(p.link_pin[1] - p.linkage_pin[1], p.link_pin[0] - p.linkage_pin[0])}
    for name in BODY_NAMES:
        d, b = getattr(DEVIATED, name), data["bodies"][name]
        c, s = math.cos(frames[name]), math.sin(frames[name])
        b["mass"] = b["mass"] * (1.0 + d.mass_frac)
        b["cog"] = [b["cog"][0] + c * d.cog_dx_m - s * d.cog_dy_m, b["cog"][1] + s * d.cog_dx_m + c * d.cog_dy_m]
    loaded = machine_from_dict(data, "deviated")
    assert_close(_masses(pm.mass), _masses(loaded.mass), rtol=1e-12, atol=1e-12, what="mass model")
    rederived = _derive_mass(pm.pins, pm.q_ref, list(pm.bodies), list(pm.cylinders))
    assert_close(_masses(rederived), _masses(pm.mass), rtol=1e-12, atol=1e-12, what="bodies ↔ mass")
    assert pm.mass.inertia_kgm2 is None and loaded.mass.inertia_kgm2 is None
    # geometry, cylinders and limits are the drawing's; the inertia follows the masses (m ℓ²/12)
    assert (pm.pins, pm.cylinders, pm.linkage, pm.q_min, pm.q_max) == (nominal.pins, nominal.cylinders, nominal.linkage,
                                                                     nominal.q_min, nominal.q_max)
    i0, i1 = Inertia.of(nominal), Inertia.of(pm)
    assert_close(i1.inertia_kgm2, [i0.inertia_kgm2[k] * (1.0 + getattr(DEVIATED, n).mass_frac)
                                   for k, n in enumerate(("boom", "stick", "bucket"))], rtol=1e-12, what="m ℓ²/12")


def test_an_explicit_inertia_scales_with_the_mass():
    """A machine whose mass model carries a (calibrated) inertia keeps it, scaled by each
    body's mass factor, as the slender-body default is."""
    nominal = K.default_machine()
    explicit = dataclasses.replace(nominal, mass=dataclasses.replace(nominal.mass, inertia_kgm2=(4000.0, 900.0, 300.0)))
    pm = DEVIATED.plant_machine(explicit)
    assert_close(pm.mass.inertia_kgm2, (4000.0 * 1.05, 900.0 * 0.94, 300.0 * 1.04), rtol=1e-15, what="inertia")
    assert_close(Inertia.of(pm).inertia_kgm2, pm.mass.inertia_kgm2, rtol=1e-15, what="Inertia.of")


@settings(max_examples=examples(25))
@given(
    devs=st.lists(st.tuples(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1), st.floats(-0.1, 0.1)), min_size=5, max_size=5),
    frac=st.tuples(st.floats(0.2, 0.8), st.floats(0.2, 0.8), st.floats(0.2, 0.8)),
)
def test_holding_forces_are_the_statics_of_the_deviated_machine(devs, frac):
    """At rest the plant's oil springs hold exactly ``ram_forces_for_wrench`` of the deviated
    machine (not of the drawing), and the held arm does not move: that is its equilibrium."""
    plant = PlantMismatch(**{n: BodyDeviation(*d) for n, d in zip(BODY_NAMES, devs)})
    m = K.default_machine()
    q0 = tuple(lo + u * (hi - lo) for lo, hi, u in zip(m.q_min, m.q_max, frac))
    sm = SimMachine(free(plant), q0=q0)
    expected = K.ram_forces_for_wrench(sm.plant_machine, q0, ZERO)
    assert_close(sm.ground_truth().ram_force_n, expected, rtol=1e-12, atol=1e-6, what="initial holding forces")
    sm.advance(500)
    gt = sm.ground_truth()
    assert_close(gt.q, q0, atol=1e-9, what="held pose")
    assert_close(K.ram_forces(m, gt.p_cap_pa, gt.p_rod_pa), expected, rtol=1e-9, atol=1e-3, what="pressures at rest")


def test_the_deviation_shows_in_the_pressures_and_nowhere_else():
    """The drawing's statics no longer explain the measured holding forces; the controller's
    machine (``SimMachine.machine``) is still the drawing."""
    sm = SimMachine(free(DEVIATED))
    nominal = K.default_machine()
    assert sm.machine == nominal and sm.plant_machine != nominal
    q = sm.ground_truth().q
    f_nom = np.array(K.ram_forces_for_wrench(nominal, q, ZERO))
    f_plant = np.array(sm.ground_truth().ram_force_n)
    assert (np.abs(f_plant - f_nom) > 0.005 * np.abs(f_nom)).all(), (f_plant, f_nom)


def test_a_body_the_machine_does_not_have_cannot_be_deviated():
    data = tomllib.loads(resources.files("kinematics").joinpath("machines", "default.toml").read_text(encoding="utf-8"))
    del data["bodies"]["rocker"]
    m = machine_from_dict(data, "no rocker")
    assert PlantMismatch(link=BodyDeviation(0.1)).plant_machine(m).mass.link_kg > 0.0
    with pytest.raises(ValueError, match=r"^plant\.rocker: .*no rocker mass"):
        PlantMismatch(rocker=BodyDeviation(0.1)).plant_machine(m)


# ------------------------------------------------------------------------- friction


def _balance(sm: SimMachine, prev, gt) -> tuple[np.ndarray, np.ndarray]:
    """The two sides of the step's equation of motion (soil off, no probe, empty bucket):
    M(q)(q̇⁺ − q̇)/Δt + C(q, q̇) q̇ + g(q) and r(q)∘(f_chambers − friction), N·m."""
    arm = sm.arm
    qdd = (np.array(gt.qd) - np.array(prev.qd)) / sm.dt_s
    lhs = np.array(arm.mass_matrix(prev.q)) @ qdd + np.array(arm.bias_torques(prev.q, prev.qd)) + np.array(arm.gravity(prev.q))
    r = np.array(K.moment_arms(sm.plant_machine, prev.q))
    return lhs, r * (np.array(gt.ram_force_n) - np.array(gt.friction_n))


def test_a_ram_at_constant_speed_loses_exactly_its_friction():
    """Driving all three rams at a steady valve opening: every step, what the linkage received
    (the equation of motion, from the ground truth) is the chambers' force less ``friction_n``;
    at the steady speed v that friction is F(v) of the scenario's law; the pressures (what the
    sensors see) are the chambers'. (v is the step's own ram rate r(q) q̇⁺, r at the step's
    start; the ground truth's ``ram_velocity_m_s`` takes r at its end, O(Δt) apart.)"""
    sm = SimMachine(free(PlantMismatch(friction=FRICTION)))
    sm.write(Command(0, (0.3, -0.3, 0.4)))
    prev = sm.ground_truth()
    steady, v_prev = 0, np.zeros(3)
    n, settle = round(2.5 / sm.dt_s), round(1.0 / sm.dt_s)  # 2.5 s; steady after 1 s
    for k in range(n):
        sm.step()
        gt = sm.ground_truth()
        lhs, rhs = _balance(sm, prev, gt)
        assert_close(lhs, rhs, atol=1e-7 * np.abs(sm.arm.gravity(prev.q)).max(), what=f"force balance, step {k}")
        assert_close(K.ram_forces(sm.machine, gt.p_cap_pa, gt.p_rod_pa), gt.ram_force_n, rtol=1e-12, atol=1e-6,
                     what="pressures are the chambers'")
        v = np.array(K.moment_arms(sm.plant_machine, prev.q)) * np.array(gt.qd)
        if k >= settle and (np.abs(v - v_prev) < 1e-4).all():
            steady += 1
            exact = [law.force_n(x) for law, x in zip(FRICTION, v)]
            assert_close(gt.friction_n, exact, rtol=1e-9, atol=1e-6, what=f"F(v) at steady speed, step {k}")
        prev, v_prev = gt, v
    assert steady == n - settle, "the rams moved at a steady speed"
    assert (np.abs(v) > 0.05).all() and (np.sign(v) == (1.0, -1.0, 1.0)).all(), v
    cyls = sm.machine.cylinders
    assert all(c.length_min_m + 0.05 < x < c.length_max_m - 0.05 for c, x in zip(cyls, prev.ram_length_m)), "off the stops"
    # the loss is the Coulomb level plus the viscous part (tanh saturated, Stribeck peak gone)
    assert_close(prev.friction_n, [math.copysign(f.coulomb_n, x) + f.viscous_n_s_per_m * x for f, x in zip(FRICTION, v)],
                 rtol=1e-6, what="F_c sign(v) + b v")


@settings(max_examples=examples(200))
@given(v=st.floats(-2.0, 2.0, allow_nan=False), k=st.integers(0, 2))
def test_the_friction_law_dissipates(v, k):
    """F(v)·v ≥ 0 for the shipped laws: friction never feeds power into the linkage."""
    law = load_scenario("loam_mismatch").plant.friction[k]
    assert law.force_n(v) * v >= 0.0


@settings(max_examples=examples(200))
@given(v=st.floats(-2.0, 2.0, allow_nan=False), k=st.integers(0, 2), peak=st.booleans())
def test_the_linearised_law_is_the_law_and_its_slope(v, k, peak):
    """`CylinderFriction.linearised` (the plant's implicit step) is `force_n` and
    `slope_n_s_per_m` evaluated once: the same operations, so equal to the last bit; with and
    without a Stribeck peak; and so is its closure `CylinderFriction.linearisation`."""
    law = load_scenario("loam_mismatch").plant.friction[k]
    if not peak:
        law = dataclasses.replace(law, stiction_n=law.coulomb_n)
    a, slope = law.linearised(v)
    assert slope == law.slope_n_s_per_m(v)
    assert a == law.force_n(v) - law.slope_n_s_per_m(v) * v
    # the closure the plant's step calls: the same floats (also the signs of zeros)
    a_c, slope_c = law.linearisation()(v)
    assert (math.copysign(1.0, a_c), a_c, math.copysign(1.0, slope_c), slope_c) == \
        (math.copysign(1.0, a), a, math.copysign(1.0, slope), slope)


def test_friction_dissipates_through_a_dig():
    """Through an open-loop dig in stiff clay (seconds at relief, every ram stopping and
    reversing), the friction actually applied each step does no positive work on the linkage:
    friction_n · L̇ ≥ 0 at every step, for every ram — also where a ram's velocity crosses zero
    within one step, which the linearisation about the last step's velocity alone gets wrong."""
    sc = load_scenario("stiff_clay_mismatch")
    q0, script = open_loop_dig(K.shipped_machine("default"))
    sm = SimMachine(sc, q0=q0)
    power, relief, v = [], [], []
    for gt in truths(sm, list(script) + [(4.0, (0.0, 0.0, 0.0)), (5.0, (-0.5, 0.4, -0.6))], 6.5):
        power.append(np.array(gt.friction_n) * np.array(gt.ram_velocity_m_s))
        relief.append(any(gt.at_relief))
        v.append(gt.ram_velocity_m_s)
    power = np.array(power)
    assert sum(relief) > 1000, "the dig stalled at relief"
    assert ((np.diff(np.sign(v), axis=0) != 0).sum(axis=0) >= 2).all(), "every ram reversed"
    assert (power >= -1e-9).all(), f"friction fed power in: min {power.min(axis=0)} W"
    assert (power.max(axis=0) > 50.0).all(), "every ram slid against its friction"


def test_a_ram_held_by_friction_at_rest_neither_creeps_nor_chatters():
    """At its equilibrium the plant with friction does not move. Displaced from it by an
    oil-spring force of half the breakaway level on one ram, that ram creeps one way only (no
    chatter: the velocity never changes sign) while its oil spring takes the load back, by no
    more than that force over the oil stiffness, and comes to rest; without friction the same
    disturbance rings."""
    plant = dataclasses.replace(DEVIATED, friction=FRICTION)
    sm = SimMachine(free(plant))
    gt0 = sm.ground_truth()
    sm.advance(5000)
    gt = sm.ground_truth()
    assert_close(gt.q, gt0.q, atol=1e-12, what="no drift at the equilibrium")
    assert_close(gt.qd, ZERO, atol=1e-15, what="at rest")
    assert_close(gt.friction_n, ZERO, atol=1e-6, what="no friction at rest")

    def disturbed(plant, i):
        sm = SimMachine(free(plant))
        delta = 0.5 * FRICTION[i].stiction_n * (1.0, -1.0, 1.0)[i]
        hold = list(sm.hydraulics.spring_force_n)
        hold[i] += delta
        sm.hydraulics.reset(hold)
        rec = truths(sm, [], 3.0)
        v = np.array([g.ram_velocity_m_s[i] for g in rec])
        moved = rec[-1].ram_length_m[i] - gt0.ram_length_m[i]
        return delta / sm.hydraulics.const.cylinders[i].stiffness_n_m, v, moved

    for i in range(3):
        bound, v, moved = disturbed(plant, i)
        assert (np.sign(v) * math.copysign(1.0, bound) >= 0.0).all(), f"ram {i} reversed (chatter)"
        assert 0.9 * abs(bound) <= abs(moved) <= abs(bound), f"ram {i} crept {moved:.3g} m (spring: {bound:.3g} m)"
        assert abs(v[-1]) < 1e-3 * np.abs(v).max(), f"ram {i} still creeping at {v[-1]:.3g} m/s"
        _, v_free, _ = disturbed(DEVIATED, i)
        assert (np.diff(np.sign(v_free)) != 0).sum() >= 4, f"without friction ram {i} rings"


def test_end_stops_and_relief_with_friction():
    """A ram driven into its end stop with the valve held open stays on the stop at rest, its
    chambers at the relief limit, steady (no chatter against the stop, no friction at rest);
    reversed, it leaves the stop."""
    sm = SimMachine(free(dataclasses.replace(DEVIATED, friction=FRICTION)))
    rec = truths(sm, [(0.0, (0.0, 0.0, 1.0))], 5.0)
    c, limit = sm.machine.cylinders[2], sm.hydraulics.const.cylinders[2].f_max_work_n
    tail = rec[-1000:]
    assert all(abs(g.ram_length_m[2] - c.length_max_m) < 1e-9 and g.qd[2] == 0.0 for g in tail), "at rest on the stop"
    assert all(g.ram_force_n[2] == pytest.approx(limit, rel=1e-12) for g in tail), "at the relief limit"
    assert all(g.friction_n[2] == 0.0 for g in tail), "no friction at rest"
    assert len({g.ram_length_m[2] for g in tail}) == 1, "steady on the stop"
    assert all(math.isfinite(x) for g in rec for x in g.friction_n + g.ram_force_n)
    sm.write(Command(1, (0.0, 0.0, -0.6)))
    sm.run_until(6.5)
    gt = sm.ground_truth()
    assert gt.ram_velocity_m_s[2] < -0.05 and gt.ram_length_m[2] < c.length_max_m - 0.05, "left the stop"


# ------------------------------------------------------------------------- parsing


def _with(extra: str) -> str:
    """The shipped loam scenario with ``extra`` appended (a top-level key goes before [soil])."""
    if not extra.startswith("["):
        return LOAM.replace("[soil]", extra + "\n[soil]", 1)
    return LOAM + "\n" + extra


def test_a_plant_section_parses():
    sc = parse_scenario(_with("[plant.boom]\nmass_frac = 0.04\ncog_dx_m = 0.06\ncog_dy_m = -0.03\n"
                              "[plant.link]\nmass_frac = -0.02\n"
                              "[plant.friction.stick]\ncoulomb_n = 2500\nviscous_n_s_per_m = 9000.0\nstiction_n = 3250.0\n"
                              "stribeck_m_s = 0.02\nsmooth_m_s = 0.002\n"))
    p = sc.plant
    assert p.boom == BodyDeviation(0.04, 0.06, -0.03) and p.link == BodyDeviation(-0.02)
    assert p.stick == p.bucket == p.rocker == BodyDeviation()
    assert p.friction == (CylinderFriction(), CylinderFriction(2500.0, 9000.0, 3250.0, 0.02, 0.002), CylinderFriction())
    assert p.deviates_masses and p.has_friction and not p.is_nominal
    # stiction defaults to the Coulomb level
    assert parse_scenario(_with("[plant.friction.bucket]\ncoulomb_n = 2000.0\n")).plant.friction[2].stiction_n == 2000.0


@pytest.mark.parametrize("extra, key, words", [
    ("[plant.boom]\nmass_frac = -1.0\n", "plant.boom.mass_frac", "must be > -1"),
    ("[plant.stick]\nmass_frac = -1.5\n", "plant.stick.mass_frac", "must stay > 0"),
    ("[plant.bucket]\nmass = 950.0\n", "plant.bucket.mass", "unknown key"),
    ("[plant.rocker]\ncog_dx_m = nan\n", "plant.rocker.cog_dx_m", "finite"),
    ("[plant.link]\ncog_dy_m = true\n", "plant.link.cog_dy_m", "must be a number"),
    ("[plant.bom]\nmass_frac = 0.1\n", "plant.bom", "unknown key"),
    ("[plant]\nboom = 0.1\n", "plant.boom", "must be a table"),
    ("plant = 1\n", "plant", "must be a table"),
    ("[plant.friction.boom]\ncoulomb_n = -5.0\n", "plant.friction.boom.coulomb_n", "≥ 0"),
    ("[plant.friction.stick]\nviscous_n_s_per_m = \"9000\"\n", "plant.friction.stick.viscous_n_s_per_m", "must be a number"),
    ("[plant.friction.bucket]\ncoulomb_n = 2000.0\nstiction_n = 1500.0\n", "plant.friction.bucket.stiction_n", "≥ coulomb_n"),
    ("[plant.friction.boom]\nsmooth_m_s = 0.0\n", "plant.friction.boom.smooth_m_s", "> 0"),
    ("[plant.friction.boom]\nstribeck_m_s = inf\n", "plant.friction.boom.stribeck_m_s", "finite"),
    ("[plant.friction.boom]\nstiction = 10.0\n", "plant.friction.boom.stiction", "unknown key"),
    ("[plant.friction.arm]\ncoulomb_n = 10.0\n", "plant.friction.arm", "unknown key"),
    ("[plant.friction]\nboom = 3\n", "plant.friction.boom", "must be a table"),
])
def test_parse_errors_name_the_dotted_key(extra, key, words):
    with pytest.raises(ScenarioError) as e:
        parse_scenario(_with(extra), source="x.toml")
    assert e.value.key == key, str(e.value)
    assert words in str(e.value) and str(e.value).startswith(f"x.toml: {key}: ")


# ------------------------------------------------------------------------- shipped scenarios


def test_the_shipped_mismatch_scenarios_load():
    loam, clay, fm = (load_scenario(n) for n in MISMATCH)
    plant = loam.plant
    assert clay.plant == fm.plant == plant and plant.deviates_masses and plant.has_friction
    # copies of their nominal scenarios but for the plant and the link IMUs
    for sc, nominal in ((loam, load_scenario("loam")), (clay, load_scenario("stiff_clay"))):
        assert sc.sensors.imu.fitted == (True, True, True)
        plain = dataclasses.replace(sc.sensors, imu=nominal.sensors.imu)
        assert dataclasses.replace(sc, name=nominal.name, description=nominal.description, plant=PlantMismatch(),
                                   sensors=plain) == nominal
    # the calibration stage: nothing but gravity and the rams, for ≈ 40 s
    assert not fm.soil.enabled and fm.probes == () and fm.faults == () and 35.0 <= fm.duration_s <= 45.0
    # the stated figures: masses ±3–6 % of both signs, CoGs 2–8 cm off, stiction ≈ 1.3 × Coulomb,
    # viscous 5–20 kN·s/m, Coulomb a few kN
    main = [getattr(plant, n) for n in ("boom", "stick", "bucket")]
    assert all(0.03 <= abs(d.mass_frac) <= 0.06 for d in main) and {math.copysign(1, d.mass_frac) for d in main} == {-1, 1}
    assert all(0.02 <= math.hypot(d.cog_dx_m, d.cog_dy_m) <= 0.08 for d in main)
    for f in plant.friction:
        assert 1e3 <= f.coulomb_n <= 5e3 and 5e3 <= f.viscous_n_s_per_m <= 20e3
        assert f.stiction_n == pytest.approx(1.3 * f.coulomb_n, rel=0.01)
    # the plant of each is the deviated default machine; its controller's machine is the drawing
    sm = SimMachine(fm)
    assert sm.machine == K.default_machine() and sm.plant_machine == plant.plant_machine(K.default_machine())
