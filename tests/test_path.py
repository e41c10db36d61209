"""The tick's mode and path block on its own (`controller.path`): the positioning ramp ends at
the plan's start and hands over to the dig; progress waits for a lagging machine; a back-off
runs the path backwards with the bucket stroke held and the bucket left out of the lag limit.
(The composed tick's behaviour, safe stops included, is in tests/test_loop.py.)"""

from __future__ import annotations

import math

import pytest

import kinematics as K
from controller import path
from controller.loop import ControllerConfig


@pytest.fixture(scope="module")
def config() -> path.PathConfig:
    return ControllerConfig.build(K.default_machine(), 0.01).path


def _dig_state(cfg: path.PathConfig, s: float = 0.3) -> path.PathState:
    from controller.trajectory import sample

    return path.PathState(mode="dig", s=s, setpoint=sample(cfg.plan, s))


def test_positioning_ramps_to_the_start_then_digs(config):
    """From rams 0.2 m off the start, the raised-cosine ramp takes travel / speed, ends exactly
    on the start lengths, and the mode turns to dig on the tick the rams are there."""
    start = config.start_lengths_m
    away = (start[0] - 0.2, start[1] + 0.1, start[2])
    state, refs = path.init(), []
    ticks = round(0.2 / config.position_speed_mps / config.control_period_s)
    for _ in range(ticks):
        out, state = path.step(config, state, away, 0.0, 1.0, 0.0)
        refs.append(out.ram_length_m)
        assert out.phase == "position" and out.tangent_rad == 0.0
    assert state.mode == "position" and state.position_from_m == away  # the rams have not moved
    assert refs[-1] == pytest.approx(start, abs=1e-12)
    assert all(abs(b[0] - a[0]) <= config.position_speed_mps * config.control_period_s * math.pi / 2 + 1e-12
               for a, b in zip(refs, refs[1:]))  # the ramp's peak rate: π/2 × the mean
    out, state = path.step(config, state, start, 0.0, 1.0, 0.0)
    assert state.mode == "dig"


def test_progress_waits_for_a_lagging_machine(config):
    """On track the path advances; a ram lag_stop_m behind holds it; half-way between the two
    limits halves the progress."""
    state = _dig_state(config)
    on = state.setpoint.ram_length_m
    _, ahead = path.step(config, state, on, 0.0, 1.0, 0.0)
    assert ahead.s > state.s and ahead.mode == "dig"
    stalled = (on[0], on[1] - config.lag_stop_m - 1e-3, on[2])
    _, held = path.step(config, state, stalled, 0.0, 1.0, 0.0)
    assert held.s == state.s
    half = 0.5 * (config.lag_slow_m + config.lag_stop_m)
    _, slow = path.step(config, state, (on[0] + half, on[1], on[2]), 0.0, 1.0, 0.0)
    assert slow.s - state.s == pytest.approx(0.5 * (ahead.s - state.s), rel=0.02)


def test_a_back_off_runs_back_with_the_bucket_held(config):
    """A negative speed scale: the path runs backwards, the bucket's reference is the stroke it
    had when the back-off began (its rate 0), a bucket far off the path does not hold the path,
    and the hold ends with the back-off."""
    state = _dig_state(config)
    on = state.setpoint.ram_length_m
    bucket = on[2] + 0.2  # far off its path: the lag limit would hold the path for any other ram
    out, back = path.step(config, state, (on[0], on[1], bucket), 0.0, -1.0, 0.0)
    assert back.s < state.s and back.bucket_hold_m == bucket
    assert out.ram_length_m[2] == bucket and out.ram_rate_mps[2] == 0.0
    out, back2 = path.step(config, back, (on[0], on[1], bucket + 0.05), 0.0, -1.0, 0.0)
    assert back2.bucket_hold_m == bucket and out.ram_length_m[2] == bucket  # held from the first tick
    out, fwd = path.step(config, back2, back2.setpoint.ram_length_m, 0.0, 1.0, 0.0)
    assert math.isnan(fwd.bucket_hold_m) and fwd.s > back2.s


def test_the_end_of_the_path_is_done(config):
    """Progress reaching 1 turns the mode to done: the phase is done, the feed-forward zero, and
    a done path stays where it is."""
    state = _dig_state(config, s=1.0 - 1e-9)
    out, end = path.step(config, state, state.setpoint.ram_length_m, 0.0, 1.0, 0.0)
    assert end.mode == "done" and out.phase == "done" and out.ram_rate_mps == (0.0, 0.0, 0.0)
    out, still = path.step(config, end, end.setpoint.ram_length_m, 0.0, 1.0, 0.0)
    assert still.s == end.s and still.mode == "done"


class _Ramp:
    """A reference: ram lengths moving at a constant rate from ``l0``."""

    duration_s = 2.0

    def __init__(self, l0, rate):
        self.l0, self.rate = l0, rate

    def reference(self, t_s):
        return tuple(a + r * t_s for a, r in zip(self.l0, self.rate)), tuple(self.rate)


def test_a_reference_is_followed_from_the_first_tick_instead_of_the_plan(config):
    """With a reference the block neither positions nor digs: each tick's references are the
    reference at the tick's time, mode and phase ``excite``, s the fraction of its duration."""
    import dataclasses

    ramp = _Ramp(config.start_lengths_m, (0.01, -0.02, 0.03))
    cfg = dataclasses.replace(config, reference=ramp)
    state = path.init()
    for k in range(5):
        t = k * cfg.control_period_s
        out, state = path.step(cfg, state, (math.nan,) * 3, 0.0, 1.0, t)
        assert (out.ram_length_m, out.ram_rate_mps) == ramp.reference(t)
        assert out.phase == state.mode == "excite" and state.s == t / ramp.duration_s and out.tangent_rad == 0.0


def test_the_excitation_is_the_tick_with_its_fault_rule():
    """The free-motion excitation drives `controller.loop.step` itself (one composition of the
    tick): an IMU that fails a check there is the tick's non-stopping ``imu_sensor`` fault, where
    a loop of its own once made every reason not about a stroke a pressure-sensor stop."""
    import dataclasses as dc

    import digloop.excitation as EX
    from sim.scenario import load_scenario
    from sim.sensors import Fault

    sc = load_scenario("free_motion")  # link IMUs on boom, stick and rocker
    faulted = dc.replace(sc, faults=(Fault(kind="dropout", start_s=1.0, duration_s=1.0, signal="imu", imu="stick"),))
    table, summary = EX.run_excitation(faulted, K.default_machine(), duration_s=20.0, control_period_s=0.01)
    faults = set(f for row in table.column("faults").to_pylist() for f in row)
    assert "imu_sensor" in faults and "pressure_sensor" not in faults, faults
    assert not summary.stopped and set(table.column("mode").to_pylist()) == {"excite"}
