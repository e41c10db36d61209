"""Fixed-rate loops around a `Controller`.

* `run_realtime` drives any `Machine` (read → step → write) at the control period with absolute
  deadlines (tick k is due at start + k·period, so a late tick does not shift the ones after
  it), counting overruns.
* `run_simulated` drives a plant that can be stepped (``advance(n_steps)``, ``dt_s``): between
  ticks the plant runs the control period's worth of steps as fast as the CPU allows, so
  simulated time keeps the control period exactly while wall time does not matter.

Both measure the controller's own latency per tick (`time.perf_counter_ns` around `step`); the
controller itself never reads a clock.

Before the first deadline both warm the tick up (`Controller.warm_up`: ``warmup_ticks`` calls of
the pure `controller.loop.step` on the first measurement, their results thrown away: the interpreter
specialises the tick's bytecode and fills its caches on the first few hundred calls; a simulated
run after the first in a process warms up for `REWARM_TICKS`), and while
they run the cyclic garbage collector is kept out of the loop: everything allocated at start-up
is frozen into the permanent generation (`gc.freeze`) and automatic collection is off. The tick
builds only tuples and floats, which reference counting frees, so nothing accumulates; a
collection pass over a heap of a few hundred thousand objects is what made the first run's
worst ticks several times the typical one. Both are restored when the loop ends.
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Callable, Protocol

from .loop import Controller, TickInfo
from .types import Machine

#: calls of the tick before the first deadline (see the module docstring)
WARMUP_TICKS = 300
#: a simulated run's warm-up once the process has run one: the bytecode is specialised for the
#: process by then, and what a new run adds (its plan's and config's caches) fills on its first
#: ticks
REWARM_TICKS = 20
_warm = False  # a simulated run has warmed the tick up in this process (forked children inherit it)


class SteppablePlant(Machine, Protocol):
    dt_s: float

    def advance(self, n_steps: int) -> None: ...


@dataclass(frozen=True, slots=True)
class RunStats:
    """Per-tick latency of the controller and deadline statistics."""

    ticks: int
    overruns: int
    latency_median_us: float
    latency_p99_us: float
    latency_max_us: float
    #: the 99.9th percentile, µs (left out of comparisons: it joined the record later)
    latency_p999_us: float = field(default=math.nan, compare=False)


def _stats(lat_ns: list[int], overruns: int) -> RunStats:
    if not lat_ns:
        return RunStats(0, overruns, 0.0, 0.0, 0.0)
    s = sorted(lat_ns)
    n = len(s)
    return RunStats(
        n, overruns, s[n // 2] / 1e3, s[min(n - 1, int(0.99 * n))] / 1e3, s[-1] / 1e3, s[min(n - 1, int(0.999 * n))] / 1e3
    )


@contextmanager
def quiet_gc() -> Iterator[None]:
    """The cyclic garbage collector out of a real-time loop: freeze what exists, no automatic
    collection inside; the previous state is restored on exit.

    No collection first: what is garbage now is frozen with the rest and freed by the first
    collection after the loop, while a full collection here would traverse every object of
    the process (a few hundred thousand once the viewer and the servo design are imported),
    which costs as much as a short simulated dig."""
    was_enabled = gc.isenabled()
    gc.freeze()
    gc.disable()
    try:
        yield
    finally:
        gc.unfreeze()
        if was_enabled:
            gc.enable()


def _start(machine: Machine, controller: Controller, duration_s: float, warmup_ticks: int):
    """``(ticks to run, first measurement)``: the first reading (none for a run of no ticks),
    with the controller warmed up on it."""
    n_ticks = max(0, round(duration_s / controller.config.control_period_s))
    if not n_ticks:
        return 0, None
    meas = machine.read()
    if warmup_ticks:
        controller.warm_up(meas, warmup_ticks)
    return n_ticks, meas


def run_simulated(
    plant: SteppablePlant,
    controller: Controller,
    duration_s: float,
    on_tick: Callable[[TickInfo, SteppablePlant], None] | None = None,
    stop_when_done: bool = True,
    warmup_ticks: int | None = None,
) -> RunStats:
    """Run the closed loop in simulated time for ``duration_s`` (or until the dig is done or
    the supervisor has stopped the machine, with ``stop_when_done``), after ``warmup_ticks``
    throw-away ticks, with the garbage collector out of the loop (module docstring).

    ``warmup_ticks`` None: `WARMUP_TICKS` for the process's first simulated run, `REWARM_TICKS`
    for the later ones (a campaign or a test session pays the specialisation once)."""
    global _warm
    if warmup_ticks is None:
        warmup_ticks = REWARM_TICKS if _warm else WARMUP_TICKS
    period = controller.config.control_period_s
    n = round(period / plant.dt_s)
    if n < 1 or abs(n * plant.dt_s - period) > 1e-9:
        raise ValueError(f"control period {period} s is not a whole multiple of the plant step {plant.dt_s} s")
    lat: list[int] = []
    overruns = 0
    period_ns = period * 1e9
    n_ticks, meas = _start(plant, controller, duration_s, warmup_ticks)
    if not n_ticks:
        return _stats(lat, overruns)
    _warm = _warm or warmup_ticks >= WARMUP_TICKS
    clock = time.perf_counter_ns
    with quiet_gc():
        for k in range(n_ticks):
            if k:
                meas = plant.read()
            t0 = clock()
            cmd = controller.step(meas)
            dt_ns = clock() - t0
            lat.append(dt_ns)
            overruns += dt_ns > period_ns
            plant.write(cmd)
            if on_tick is not None and controller.info is not None:
                on_tick(controller.info, plant)
            plant.advance(n)
            if stop_when_done and (controller.done or controller.stopped):
                break
    return _stats(lat, overruns)


def run_realtime(
    machine: Machine,
    controller: Controller,
    duration_s: float,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
    warmup_ticks: int = WARMUP_TICKS,
) -> RunStats:
    """Run against a real (or wall-clock) machine with absolute deadlines, after
    ``warmup_ticks`` throw-away ticks on its first reading, with the garbage collector out of
    the loop (module docstring)."""
    period = controller.config.control_period_s
    lat: list[int] = []
    overruns = 0
    n_ticks, meas = _start(machine, controller, duration_s, warmup_ticks)
    if not n_ticks:
        return _stats(lat, overruns)
    ns = time.perf_counter_ns
    with quiet_gc():
        start = clock()
        for k in range(n_ticks):
            due = start + k * period
            wait = due - clock()
            if wait > 0:
                sleep(wait)
            elif -wait > period:
                overruns += 1  # this tick started more than one period late
            if k:
                meas = machine.read()
            t0 = ns()
            cmd = controller.step(meas)
            lat.append(ns() - t0)
            machine.write(cmd)
    return _stats(lat, overruns)


__all__ = ["REWARM_TICKS", "WARMUP_TICKS", "RunStats", "SteppablePlant", "quiet_gc", "run_realtime", "run_simulated"]
