"""Every protection of the controller, in closed loop with the simulator, where it matters.

Each test is built so that it fails when its protection is taken out: the plan or the fault
would carry the machine through the limit without it, and the test checks the reason, the time
and the ground truth (`SimMachine.ground_truth`, which the controller never sees). The unit
tests of the same rules are in `test_safety.py`, `test_sensing.py`, `test_loop.py` and
`test_residuals.py`; the shipped fault scenario's kinds are in `test_closed_loop.py`.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

import kinematics as K
from conftest import texts
from controller.loop import Controller, ControllerConfig
from controller.runner import run_simulated
from controller.trajectory import sample
from sim.plant import SimMachine
from sim.scenario import load_scenario
from sim.sensors import Fault

DT = 0.01
EPS = 1e-9


@pytest.fixture(scope="module")
def m() -> K.Machine:
    return K.default_machine()


@pytest.fixture(scope="module")
def base(m) -> ControllerConfig:
    return ControllerConfig.build(m, DT)


def _safety(cfg: ControllerConfig, **kw) -> ControllerConfig:
    return dataclasses.replace(cfg, safety=dataclasses.replace(cfg.safety, **kw))


def _run(cfg: ControllerConfig, faults=(), q0=None, duration_s=None, seed=None, step_s=None):
    """A loam dig under ``cfg``: ``(ticks, controller)``, each tick ``(info, ground truth)``."""
    sc = load_scenario("loam") if step_s is None else load_scenario("loam").at_step(step_s)
    sc = dataclasses.replace(sc, faults=tuple(faults), seed=sc.seed if seed is None else seed)
    plant = SimMachine(sc, cfg.machine, q0=sample(cfg.plan, 0.0).q_rad if q0 is None else q0)
    ctl = Controller(cfg)
    ticks = []
    run_simulated(plant, ctl, sc.duration_s if duration_s is None else duration_s, lambda i, p: ticks.append((i, p.ground_truth())))
    return ticks, ctl


# -- the watchdog: a frozen measurement stream


def test_a_frozen_stream_is_stopped_by_the_watchdog_and_the_plan_waits(base):
    """Every signal frozen (stamp included) for 1 s from 4 s: the watchdog — not the NaNs of the
    invalidated samples — stops the machine, within its time (``watchdog_s`` plus one period);
    the valves stay closed while the stream is frozen, the path progress holds, and after the
    stream returns the dig resumes and finishes. A regression test: the progress used to run on
    with the valves closed, so the setpoint was 0.54 m ahead of the tool when the signals came
    back and the run ended in a latched ``estimator_diverged`` stop."""
    onset, length = 4.0, 1.0
    wd = base.safety.watchdog_s
    ticks, ctl = _run(base, [Fault(kind="stale", start_s=onset, duration_s=length, signal="all")])
    first = next(i for i, _ in ticks if i.time_s >= onset and i.safety_reasons)
    assert str(first.safety_reasons[0]).startswith("safe stop: watchdog"), first.safety_reasons
    assert onset + wd - DT - EPS <= first.time_s <= onset + wd + DT + EPS, first.time_s
    frozen = [i for i, _ in ticks if first.time_s <= i.time_s < onset + length - EPS]
    assert all(i.valve == (0.0, 0.0, 0.0) for i in frozen)
    assert len({i.s for i in frozen}) == 1 and all(i.mode == "dig" for i in frozen)
    assert ctl.done and not ctl.stopped
    assert ticks[-1][1].fill_frac > 0.6


def test_a_stream_frozen_for_good_never_finishes_the_plan(base):
    """Frozen from 4 s on: the machine stays stopped and the plan does not reach its end
    (it used to report ``finished`` at 8.2 s with the valves closed since 4.03 s)."""
    ticks, ctl = _run(base, [Fault(kind="stale", start_s=4.0, duration_s=math.inf, signal="all")], duration_s=9.0)
    first = next(i for i, _ in ticks if i.time_s >= 4.0 and i.safety_reasons)
    after = [i for i, _ in ticks if i.time_s >= first.time_s]
    assert all(i.valve == (0.0, 0.0, 0.0) and i.s == first.s for i in after)
    assert not ctl.done and first.s < 1.0


# -- sensor values no hydraulics can produce


@pytest.mark.parametrize(
    "signal, cylinder, magnitude, fault",
    [("length", "bucket", 0.1, "length_sensor"), ("length", "boom", 0.1, "length_sensor"), ("cap", "stick", 1.0, "pressure_sensor")],
)
def test_a_step_no_ram_can_make_latches_a_stop(base, signal, cylinder, magnitude, fault):
    """A persistent offset from 2.7 s (+0.1 m on a stroke, +1 V = +10 MPa on a transducer):
    held back one tick as a ``jump``, confirmed a ``step`` the next, latched within 2 ticks.
    Regression: the offset used to be accepted as genuine, and the servo followed a false bucket
    stroke 0.11 m (boom: 0.84 m) deeper than the clean run."""
    onset = 2.7
    ticks, ctl = _run(base, [Fault(kind="spike", start_s=onset, duration_s=math.inf, signal=signal, cylinder=cylinder, magnitude=magnitude)])
    assert ctl.stopped and ctl.state.safety.latch_reasons == (fault,)
    latched = next(i for i, _ in ticks if i.faults)
    assert latched.time_s <= onset + 1 * DT + EPS
    assert any(str(r).startswith(f"{cylinder}.{signal}: step") for r in latched.sensing_reasons), latched.sensing_reasons


# -- the estimator's divergence fault


def _chatter(n: int, start_s: float = 3.0, magnitude_v: float = 0.6):
    """+0.6 V (6 MPa) on the stick's cap transducer on every other control tick, ``n`` times: each
    change is under the rate bound (600 MPa/s · 10 ms + 2 MPa = 8 MPa), in range, never stuck —
    a loose connector that every per-signal check passes."""
    return [
        Fault(kind="spike", start_s=start_s + 2 * DT * k - DT / 2, duration_s=DT, signal="cap", cylinder="stick", magnitude=magnitude_v)
        for k in range(n)
    ]


def test_an_implausible_pressure_sequence_trips_the_divergence_fault(base):
    """The chatter from 3 s: no sensing reason, but the innovation is inconsistent with its
    covariance every tick, and after ``nis_ticks`` consecutive ticks above the 99.9 % χ² bound
    the supervisor latches ``estimator_diverged`` (measured: NIS 28–67 against 16.3)."""
    ticks, ctl = _run(base, _chatter(60), duration_s=5.0)
    assert ctl.stopped and texts(ctl.state.safety.latch_reasons) == ("estimator_diverged",)
    first = next(i for i, _ in ticks if i.faults)
    assert first.time_s == pytest.approx(3.0 + (base.nis_ticks - 1) * DT, abs=EPS)
    assert not any(i.sensing_reasons for i, _ in ticks if i.time_s <= first.time_s)


def test_divergence_needs_nis_ticks_in_a_row(base):
    """The same chatter for two ticks fewer than ``nis_ticks``: no stop."""
    assert base.nis_ticks == 20
    _, ctl = _run(base, _chatter((base.nis_ticks - 2) // 2), duration_s=5.0)
    assert not ctl.stopped


# -- the e-fence, approached from inside


def _fence(ticks, which: str):
    return [(i, gt) for i, gt in ticks if any(f"e-fence {which}" in str(r) for r in i.safety_reasons)]


# One control period of travel at 1.1 m/s (the drag's tool speed): the tolerance of a fence
# checked once a tick.
FENCE_TOL_M = 0.011


def test_floor_is_held_from_inside(base):
    """A floor at y = −0.2 m, above the plan's drag at −0.295 m: the supervisor must act, and
    does before contact (look-ahead); the true tool point never goes below the floor by more
    than one tick's travel (measured: 181 mm clear, 17 mm while the prediction also summed the
    contributions driving back up; with no look-ahead 113 mm through)."""
    floor = -0.2
    ticks, _ = _run(_safety(base, floor_y_m=floor), duration_s=6.0)
    acted = _fence(ticks, "floor")
    assert acted and acted[0][1].tool_pose[1] > floor
    assert min(gt.tool_pose[1] for _, gt in ticks) >= floor - FENCE_TOL_M


def test_near_wall_is_held_from_inside(base):
    """A wall at x = 5.5 m across the drag (which runs to 4.87 m) at 1.1 m/s: the look-ahead by the
    valves' stopping time acts before contact and the tool stays clear of the wall, on the
    seeds that went through it while the prediction summed every joint's contribution (seeds 1
    and 6: 63–74 and 16–17 mm past at 1 and 2 ms; the bucket's outward curl stalled in the soil
    and the stick, freed, carried the tool on). Counting only the contributions that drive
    through the wall, seeds 1–8 stop 57–195 mm short at either step."""
    wall = 5.5
    for seed in (1, 6):
        ticks, _ = _run(_safety(base, wall_x_min_m=wall), duration_s=6.0, seed=seed)
        acted = _fence(ticks, "wall")
        assert acted and acted[0][1].tool_pose[0] > wall
        assert min(gt.tool_pose[0] for _, gt in ticks) >= wall - FENCE_TOL_M, seed


def test_far_wall_is_held_from_inside(base, m):
    """The machine starts curled in (tool at x = 5.8 m) and positioning carries the tool out to
    the plan's start at x = 7.19 m, through a far wall at 6.8 m: the supervisor stops it short
    (measured 137 mm, 52 mm while the prediction also summed the contributions driving back;
    with no look-ahead 42 mm through)."""
    wall = 6.8
    ticks, _ = _run(_safety(base, wall_x_max_m=wall), q0=K.inverse(m, 5.8, 1.5, -1.6), duration_s=6.0)
    acted = _fence(ticks, "wall")
    assert acted and acted[0][1].tool_pose[0] < wall
    assert max(gt.tool_pose[0] for _, gt in ticks) <= wall + FENCE_TOL_M


# -- stroke-end margins and joint-speed limits


def test_stroke_end_margin_is_held_in_the_curl(base, m):
    """The bucket's margin five times the default (83 mm): the plan's curl would take the ram to
    38 mm of its end; the supervisor keeps the true ram outside the margin, to within one tick
    of travel at full valve (measured 84.6 mm), and the dig still finishes."""
    margins = tuple(k * x for k, x in zip((1.0, 1.0, 5.0), base.safety.stroke_margin_m))
    ticks, ctl = _run(_safety(base, stroke_margin_m=margins))
    c = m.cylinders[2]
    closest = min(c.length_max_m - gt.ram_length_m[2] for _, gt in ticks)
    assert any("bucket: stroke end margin" in str(r) for i, _ in ticks for r in i.safety_reasons)
    assert closest >= margins[2] - base.safety.valve_speed_retract_mps[2] * DT, closest
    assert ctl.done


def test_joint_speed_limits_bound_every_command(base):
    """Half the default joint-speed limits: the supervisor scales the valves, and every command
    that reaches the machine drives each joint no faster than its limit at the valve speed the
    supervisor models, |u_i|·v_i/|dL_i/dq_i| ≤ q̇_max,i (the true joint speed can still surge past
    it when the soil lets go of a ram with its valve open: the valve's flow only decays over
    T_d + τ)."""
    lim = tuple(0.5 * x for x in base.safety.joint_speed_max_radps)
    cfg = _safety(base, joint_speed_max_radps=lim)
    ticks, ctl = _run(cfg)
    assert any("joint speed limit" in str(r) for i, _ in ticks for r in i.safety_reasons)
    arms = K.moment_arms
    for info, _ in ticks:
        a = arms(cfg.machine, info.q_rad)
        for i, u in enumerate(info.valve):
            v = cfg.safety.valve_speed_mps[i] if u >= 0.0 else cfg.safety.valve_speed_retract_mps[i]
            assert abs(u) * v / abs(a[i]) <= lim[i] * (1 + 1e-9), (info.time_s, i, u)
    assert ctl.done
