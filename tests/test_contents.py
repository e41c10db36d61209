"""The contents estimate (`controller.fill`) in closed-loop digs on ground the plan does not know.

The cut counts only where the estimated force resists the edge's motion, so soil that is not
there is not put into the bucket (and into the estimator's inertia). Measured over seeds 1–5,
default machine and sensors, the dig phases' RMS of (estimated − true) contents: loam 56 kg
(74 kg when every move counted); `low_ground` 61 kg (767); the ground an earlier dig left
4 kg (1164); soil off 0 kg (1171).
"""

from __future__ import annotations

import dataclasses
import math

from controller.loop import Controller
from controller.runner import run_simulated
from digloop.design_cache import controller_config
from digloop.experiment import _DIG_PHASES, _start_q, scenario_machine
from sim.plant import SimMachine
from sim.scenario import load_scenario
from sim.scenario_records import TerrainSpec


def _dig(sc, no_contents: bool = False):
    """(estimated contents at the end of the dig phases kg, the true ones kg, the ticks' estimates)."""
    m = scenario_machine(sc)
    cfg = controller_config(m, sc.control_period_s)
    if no_contents:
        cfg = dataclasses.replace(cfg, fill=dataclasses.replace(cfg.fill, contact_force_n=math.inf))
    plant = SimMachine(sc, m, q0=_start_q(cfg))
    ctl = Controller(cfg)
    last = {"est": 0.0, "true": 0.0}
    wrenches = []

    def on_tick(info, p):
        wrenches.append(info.estimate.wrench)
        if info.mode == "dig" and info.phase in _DIG_PHASES:
            fill = ctl.state.fill
            last["est"] = cfg.fill.density_kg_m3 * min(fill.bank_m3, cfg.fill.max_bank_m3)
            last["true"] = p.ground_truth().payload_kg

    run_simulated(plant, ctl, sc.duration_s, on_tick)
    return last["est"], last["true"], wrenches


def test_with_the_soil_off_the_bucket_stays_empty_and_the_run_is_the_one_without_contents():
    """The arm digs through the air: the estimate fills nothing (every move counted: 1.55 t),
    and every tick's estimate is bit-identical to the run with no contents model."""
    sc = load_scenario("loam")
    sc = dataclasses.replace(sc, soil=dataclasses.replace(sc.soil, enabled=False))
    est, true, wrenches = _dig(sc)
    assert est == 0.0 and true == 0.0
    assert _dig(sc, no_contents=True)[2] == wrenches


def test_lower_ground_than_the_plan_gives_the_contents_cut():
    """`low_ground` (0.18 m below the plan's ground over the drag): within 35 % of the truth
    (seeds 1–5: +28, −23, +8, +4, +23 % at 1 ms and +28, −24, +8, −1, +23 % at 2 ms); every
    move counted made it 2.9×."""
    est, true, _ = _dig(load_scenario("low_ground"))
    assert true > 400.0
    assert abs(est - true) <= 0.35 * true, (est, true)


def test_on_the_plans_ground_the_contents_are_the_cut():
    """Nominal loam: within 10 % of the truth (seeds 1–5: +4 to +7 %)."""
    est, true, _ = _dig(load_scenario("loam"))
    assert true > 1200.0
    assert abs(est - true) <= 0.1 * true, (est, true)


def test_the_ground_an_earlier_dig_left_is_not_counted_again():
    """The same plan again on the ground a first dig left (its terrain carried over): the edge
    cuts little (the truth: 4–16 kg over seeds 1–5), and so does the estimate (every move
    counted: 1.55 t)."""
    loam = load_scenario("loam")
    m = scenario_machine(loam)
    cfg = controller_config(m, loam.control_period_s)
    first = SimMachine(dataclasses.replace(loam, seed=101), m, q0=_start_q(cfg))
    run_simulated(first, Controller(cfg), loam.duration_s)
    t = first.terrain
    ground = TerrainSpec(points=tuple(zip(map(float, t.xs_m), map(float, t.heights_m))), cell_m=t.cell_m)
    est, true, _ = _dig(dataclasses.replace(loam, terrain=ground))
    assert true < 100.0 and est < 100.0, (est, true)
