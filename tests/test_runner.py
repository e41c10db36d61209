"""Fixed-rate loops (controller/runner.py) against a fake clock, machine and controller.

The clock counts integer nanoseconds and moves only when the runner sleeps or the controller
computes, so every deadline, overrun and latency below is exact.
"""

from __future__ import annotations

import types

import pytest

from controller import runner
from controller.runner import RunStats, run_realtime, run_simulated
from controller.types import Command

PERIOD_S = 0.01
PERIOD_NS = 10_000_000
START_NS = 5_000_000_000  # the clock does not start at 0


class FakeTime:
    """Wall clock in integer ns: `sleep` and the controller's compute time advance it."""

    def __init__(self) -> None:
        self.ns = START_NS
        self.sleeps_ns: list[int] = []

    def clock(self) -> float:
        return self.ns / 1e9

    def sleep(self, seconds: float) -> None:
        assert seconds > 0.0
        d = round(seconds * 1e9)
        self.sleeps_ns.append(d)
        self.ns += d

    def perf_counter_ns(self) -> int:
        return self.ns


class FakeMachine:
    """Logs every read and write with the fake time; measurement k is the string 'm<k>'."""

    def __init__(self, clock: FakeTime, log: list) -> None:
        self.clock, self.log, self.reads = clock, log, 0

    def read(self):
        meas = f"m{self.reads}"
        self.log.append(("read", meas, self.clock.ns))
        self.reads += 1
        return meas

    def write(self, command: Command) -> None:
        self.log.append(("write", command, self.clock.ns))


class FakeController:
    """Takes ``compute_ns[k]`` of fake time for tick k and answers measurement 'm<k>' with
    Command(k, (k, 0, 0))."""

    def __init__(self, clock: FakeTime, log: list, compute_ns: list[int]) -> None:
        self.config = types.SimpleNamespace(control_period_s=PERIOD_S)
        self.clock, self.log, self.compute_ns, self.k = clock, log, compute_ns, 0

    def step(self, meas) -> Command:
        self.log.append(("step", meas, self.clock.ns))
        self.clock.ns += self.compute_ns[self.k]
        cmd = Command(self.k, (float(self.k), 0.0, 0.0))
        self.k += 1
        return cmd


def _run(monkeypatch, compute_ns: list[int], duration_s: float):
    clock = FakeTime()
    # the runner times `step` with time.perf_counter_ns: give it the fake clock too
    monkeypatch.setattr(runner, "time", types.SimpleNamespace(perf_counter_ns=clock.perf_counter_ns))
    log: list = []
    # no warm-up: the fake controller is not a tick (`Controller.warm_up` is tested below)
    stats = run_realtime(FakeMachine(clock, log), FakeController(clock, log, compute_ns), duration_s, clock=clock.clock,
                         sleep=clock.sleep, warmup_ticks=0)
    return stats, log, clock


def _expected_starts(compute_ns: list[int]) -> list[int]:
    """Tick k starts at its deadline start + k·period, or when tick k − 1 is done if later."""
    starts, free = [], START_NS
    for k, c in enumerate(compute_ns):
        starts.append(max(START_NS + k * PERIOD_NS, free))
        free = starts[-1] + c
    return starts


# tick 3 takes 3.6 periods: ticks 4 and 5 start 2.6 and 1.7 periods late (overruns), tick 6
# 0.8 periods late (not one), tick 7 on its deadline again
COMPUTE_NS = [1_000_000] * 3 + [36_000_000] + [1_000_000] * 8


def test_realtime_deadlines_are_absolute(monkeypatch):
    stats, log, clock = _run(monkeypatch, COMPUTE_NS, 12 * PERIOD_S)
    starts = [ns for what, _, ns in log if what == "read"]
    assert starts == _expected_starts(COMPUTE_NS)
    late = [s - (START_NS + k * PERIOD_NS) for k, s in enumerate(starts)]
    assert late[:4] == [0, 0, 0, 0]
    assert late[4:7] == [26_000_000, 17_000_000, 8_000_000]
    # the late ticks did not shift the later ones: from tick 7 on every tick starts on its deadline
    assert late[7:] == [0] * 5
    # it slept only when early, exactly up to the deadline (9 ms after a 1 ms tick, 1 ms after
    # the catch-up ended at 6.9 periods), never before tick 0 or a late tick
    assert clock.sleeps_ns == [9_000_000] * 3 + [1_000_000] + [9_000_000] * 4


def test_realtime_counts_ticks_that_start_more_than_a_period_late(monkeypatch):
    stats, _, _ = _run(monkeypatch, COMPUTE_NS, 12 * PERIOD_S)
    assert stats.overruns == 2  # ticks 4 and 5; tick 6, 0.8 periods late, is not one
    on_time, _, _ = _run(monkeypatch, [9_999_999] * 20, 20 * PERIOD_S)  # just inside the period
    assert on_time.overruns == 0


def test_realtime_reads_steps_writes_in_order(monkeypatch):
    _, log, _ = _run(monkeypatch, COMPUTE_NS, 12 * PERIOD_S)
    assert [what for what, _, _ in log] == ["read", "step", "write"] * 12
    for k in range(12):
        (_, meas, t_read), (_, stepped, t_step), (_, cmd, t_write) = log[3 * k : 3 * k + 3]
        assert meas == stepped == f"m{k}"  # the controller gets what was just read
        assert cmd == Command(k, (float(k), 0.0, 0.0))  # the machine gets what it answered
        assert t_read == t_step and t_write == t_step + COMPUTE_NS[k]


@pytest.mark.parametrize("duration_s, ticks", [(12 * PERIOD_S, 12), (0.1, 10), (0.104, 10), (0.106, 11), (0.004, 0)])
def test_realtime_runs_duration_over_period_ticks(monkeypatch, duration_s, ticks):
    stats, log, _ = _run(monkeypatch, [1_000_000] * 20, duration_s)
    assert stats.ticks == ticks == sum(what == "read" for what, _, _ in log)


def test_realtime_run_stats(monkeypatch):
    stats, _, _ = _run(monkeypatch, COMPUTE_NS, 12 * PERIOD_S)
    # latencies (µs): 11 × 1000 and one 36000; median s[n // 2], p99 s[int(0.99 n)] = the max
    assert stats == RunStats(ticks=12, overruns=2, latency_median_us=1000.0, latency_p99_us=36000.0, latency_max_us=36000.0)
    compute = [k * 100_000 for k in range(1, 201)]  # 0.1 … 20 ms
    stats, _, _ = _run(monkeypatch, compute, 200 * PERIOD_S)
    assert (stats.ticks, stats.latency_median_us, stats.latency_p99_us, stats.latency_max_us) == (200, 10100.0, 19900.0, 20000.0)
    empty, _, _ = _run(monkeypatch, [], 0.0)
    assert empty == RunStats(0, 0, 0.0, 0.0, 0.0)


class FakePlant(FakeMachine):
    def __init__(self, dt_s: float) -> None:
        super().__init__(FakeTime(), [])
        self.dt_s = dt_s
        self.advanced: list[int] = []

    def advance(self, n_steps: int) -> None:
        self.advanced.append(n_steps)


@pytest.mark.parametrize("dt_s", [0.003, 0.0015, 0.02, 0.011])
def test_simulated_rejects_a_period_that_is_not_a_whole_number_of_plant_steps(dt_s):
    plant = FakePlant(dt_s)
    ctl = FakeController(plant.clock, plant.log, [0] * 5)
    ctl.done = ctl.stopped = False
    with pytest.raises(ValueError, match=rf"control period 0.01 s is not a whole multiple of the plant step {dt_s} s"):
        run_simulated(plant, ctl, 0.05, warmup_ticks=0)  # the fake controller is not a tick
    assert plant.log == [] and plant.advanced == []  # checked before the first tick


def test_simulated_advances_the_plant_one_period_per_tick():
    plant = FakePlant(0.001)
    ctl = FakeController(plant.clock, plant.log, [0] * 5)
    ctl.done = ctl.stopped = False
    ctl.info = None
    stats = run_simulated(plant, ctl, 0.05, warmup_ticks=0)  # the fake controller is not a tick
    assert stats.ticks == 5 and plant.advanced == [10] * 5
    assert [what for what, _, _ in plant.log] == ["read", "step", "write"] * 5


def test_warm_up_leaves_the_controller_as_it_was_and_the_gc_as_it_was():
    """`Controller.warm_up` runs the tick without committing it; `quiet_gc` turns automatic
    collection off inside and restores it (and thaws what it froze) on exit."""
    import gc

    import kinematics as K
    from controller.loop import Controller, ControllerConfig
    from sim.plant import SimMachine

    m = K.default_machine()
    ctl = Controller(ControllerConfig.build(m, 0.01))
    plant = SimMachine("loam", m)
    before = ctl.state
    ctl.warm_up(plant.read(), 50)
    assert ctl.state is before and ctl.info is None
    assert gc.isenabled()
    with runner.quiet_gc():
        assert not gc.isenabled() and gc.get_freeze_count() > 0
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_a_simulated_run_warms_up_fully_once_per_process(monkeypatch):
    """The process's first simulated run warms the tick up for `WARMUP_TICKS`, every later one
    for `REWARM_TICKS`; an explicit count is always taken as given."""
    monkeypatch.setattr(runner, "_warm", False)
    plant = FakePlant(0.001)
    ctl = FakeController(plant.clock, plant.log, [0] * 50)
    ctl.done = ctl.stopped = False
    ctl.info = None
    warmed: list[int] = []
    ctl.warm_up = lambda meas, ticks: warmed.append(ticks)
    run_simulated(plant, ctl, 0.01, warmup_ticks=7)  # explicit, and below a full warm-up
    run_simulated(plant, ctl, 0.01)
    run_simulated(plant, ctl, 0.01)
    run_simulated(plant, ctl, 0.01, warmup_ticks=runner.WARMUP_TICKS + 1)
    assert warmed == [7, runner.WARMUP_TICKS, runner.REWARM_TICKS, runner.WARMUP_TICKS + 1]
    assert 0 < runner.REWARM_TICKS < runner.WARMUP_TICKS
