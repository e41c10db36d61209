"""A scenario's ``[soil]`` overrides reach the simulated soil of a run (sim/scenario.py →
sim/plant.py → sim/soil/), written as a user would: a scenario file beside the shipped loam."""

from __future__ import annotations

import math
from importlib import resources

import pytest
from conftest import assert_close

from controller.types import Command
from sim.plant import SimMachine
from sim.scenario import load_scenario
from sim.soil import GRAVITY_M_S2, soil_class

LOAM = resources.files("sim").joinpath("scenarios", "loam.toml").read_text(encoding="utf-8")


def _scenario_file(tmp_path, overrides: str, name: str):
    """The shipped loam scenario (same seed, same everything) with ``overrides`` in [soil]."""
    assert "[soil]\nclass = \"loam\"\nenabled = true\n" in LOAM
    path = tmp_path / f"{name}.toml"
    path.write_text(LOAM.replace("enabled = true\n", "enabled = true\n" + overrides, 1), encoding="utf-8")
    return load_scenario(path)


# key, value in the file, SoilClass field, value the plant's soil must hold
OVERRIDES = [
    ("density_kg_m3", 1900.0, "density_kg_m3", 1900.0),
    ("cohesion_pa", 60e3, "cohesion_pa", 60e3),
    ("friction_deg", 30.0, "friction_rad", math.radians(30.0)),
    ("metal_friction_deg", 20.0, "metal_friction_rad", math.radians(20.0)),
    ("adhesion_pa", 5e3, "adhesion_pa", 5e3),
    ("swell", 1.4, "swell", 1.4),
]


@pytest.mark.parametrize("key, value, field, held", OVERRIDES, ids=[o[0] for o in OVERRIDES])
def test_the_plants_soil_holds_the_override(tmp_path, key, value, field, held):
    loam = soil_class("loam")
    assert getattr(loam, field) != held  # an override that changes nothing would prove nothing
    base = SimMachine(_scenario_file(tmp_path, "", "base"))
    sm = SimMachine(_scenario_file(tmp_path, f"{key} = {value!r}\n", "override"))
    nominal, run = sm.soil.realization.nominal, sm.soil.realization.soil
    assert_close(getattr(nominal, field), held, rtol=1e-15, what=field)
    # every other class value is loam's
    for f in ("density_kg_m3", "cohesion_pa", "friction_rad", "metal_friction_rad", "adhesion_pa", "swell"):
        if f != field:
            assert getattr(nominal, f) == getattr(loam, f), f
    # the per-run draws (same seed) scale the overridden value as they scale loam's: cohesion
    # and adhesion by one lognormal factor, tan φ by one normal factor, the rest as given
    b = base.soil.realization.soil
    if field in ("cohesion_pa", "adhesion_pa"):
        c_factor = b.cohesion_pa / loam.cohesion_pa
        assert_close(getattr(run, field), held * c_factor, rtol=1e-12, what=field)
    elif field == "friction_rad":
        assert_close(math.tan(run.friction_rad) / math.tan(held), math.tan(b.friction_rad) / math.tan(loam.friction_rad), rtol=1e-12)
    else:
        assert getattr(run, field) == held
    # the bucket fill swells and weighs the overridden soil
    assert (sm.fill.swell, sm.fill.density_kg_m3) == (run.swell, run.density_kg_m3)


FAST_DIG = ((0.0, (-0.6, 0.0, -0.5)), (1.0, (-0.3, 0.8, 0.0)))  # down into the ground, then drag


def _until_contact(sm: SimMachine, t_end_s: float = 2.0):
    """Run the valve script until the soil first resists: (step, soil breakdown, joint angles
    before that step)."""
    k, q_before = 0, sm.ground_truth().q
    while sm.time_s < t_end_s:
        while k < len(FAST_DIG) and sm.time_s >= FAST_DIG[k][0] - 1e-12:
            sm.write(Command(sm.steps, FAST_DIG[k][1]))
            k += 1
        q_before = sm.ground_truth().q
        sm.advance(1)
        bd = sm.soil.breakdown()
        if bd.fee_n > 0.0:
            return sm.steps, bd, q_before
    raise AssertionError("the bucket never met the soil")


def test_a_cohesion_override_changes_the_soil_force_of_the_same_run(tmp_path):
    """Loam at 60 kPa instead of 20 kPa, same seed, same valve script. Until the bucket meets
    the soil the two runs are one; at first contact (the same state, d = 3 mm) every term that
    carries c scales with it and the others stay: the blunt edge's k (c + γ g d) exactly, FEE's
    w d (γ g d N_γ + c N_c) by ≤ 3 (a minimum over β of terms linear in γ g d and c) and close
    to 3 since γ g d ≪ c; side plates and contents do not carry c in loam (c_a = 0)."""
    base = SimMachine(_scenario_file(tmp_path, "", "base"))
    stiff = SimMachine(_scenario_file(tmp_path, "cohesion_pa = 60e3\n", "override"))
    k_b, bd_b, q_b = _until_contact(base)
    k_s, bd_s, q_s = _until_contact(stiff)
    assert k_b == k_s and q_b == q_s, "the runs differ before the soil acts"
    assert (bd_s.depth_m, bd_s.rake_rad, bd_s.scale) == (bd_b.depth_m, bd_b.rake_rad, bd_b.scale)
    assert 0.0 < bd_b.depth_m < 0.01
    c_b, c_s = base.soil.realization.soil.cohesion_pa, stiff.soil.realization.soil.cohesion_pa
    assert_close(c_s / c_b, 3.0, rtol=1e-12, what="drawn cohesion ratio")
    gd = stiff.soil.realization.soil.density_kg_m3 * GRAVITY_M_S2 * bd_b.depth_m
    assert_close(bd_s.edge_n / bd_b.edge_n, (c_s + gd) / (c_b + gd), rtol=1e-12, what="edge term")
    # ≤ 3 up to the FEE table's linear interpolation
    assert 2.9 < bd_s.fee_n / bd_b.fee_n <= 3.0 * (1 + 1e-3), bd_s.fee_n / bd_b.fee_n
    assert (bd_s.side_n, bd_s.content_n) == (bd_b.side_n, bd_b.content_n)
    # what the plant applies: the whole resistance, nearly three times loam's
    total = lambda bd: bd.scale * math.hypot(bd.fee_horizontal_n + bd.side_n + bd.edge_n + bd.content_n, bd.fee_vertical_n)
    assert 2.9 < total(bd_s) / total(bd_b) <= 3.0 * (1 + 1e-3)
