"""Envelopes from closed-loop digs in the simulator: record the force channels of each dig,
learn the band from N digs with seeds S, S + 1, … (`envelope.learn`).

What is recorded is what the controller itself sees — the estimated wrench — at every tick of
the dig mode (positioning and the end hold are left out), indexed by the plan's path progress s
and by the sample number k from the start of the dig:

* ``P``  — the estimated digging force, `ForceEstimate.digging_force_n`;
* ``Pt``, ``Pn`` — its components along and normal to the path, P cos γ and P sin γ with the
  estimate's γ (seed 000 eq. 19–25);
* ``Fx``, ``Fy`` — the estimated wrench's force components (what the soil applies to the
  bucket), N.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np

import kinematics as K
from controller.loop import ControllerConfig, TickInfo
from envelope import CHANNELS, DEFAULT_TOLERANCE, Envelope, EnvelopeLearner, Run, Tolerance, run_from_samples
from sim.scenario import load_scenario
from sim.scenario_records import Scenario

from .experiment import DigSummary, run_dig, scenario_machine
from .design_cache import controller_config


class RunRecorder:
    """Collects the envelope channels of one dig, tick by tick (an ``on_tick`` for `run_dig`)."""

    def __init__(self) -> None:
        self._rows: list[tuple[float, float, float, float, float]] = []

    def __call__(self, info: TickInfo, plant: object = None) -> None:
        if info.mode != "dig":
            return
        est = info.estimate
        self._rows.append((info.s, est.digging_force_n, est.digging_angle_rad, est.wrench[0], est.wrench[1]))

    def run(self) -> Run:
        """The recorded dig as an `envelope.Run` (sample number k from the first dig tick)."""
        s, p, g, fx, fy = np.asarray(self._rows, dtype=float).reshape(-1, 5).T
        return _channels(s, p, g, fx, fy)


def _channels(s: np.ndarray, p: np.ndarray, g: np.ndarray, fx: np.ndarray, fy: np.ndarray) -> Run:
    """The envelope channels of a dig's ticks (progress, P, γ and the wrench's force), the one
    computation the live recorder and the run logs share."""
    # in the order of envelope.CHANNELS: P, Pt, Pn, Fx, Fy
    values = (p, p * np.cos(g), p * np.sin(g), fx, fy)
    return run_from_samples(np.clip(s, 0.0, 1.0), dict(zip(CHANNELS, values)))


def record_dig(
    scenario: str | Path | Scenario, machine: K.Machine | None, seed: int | None, config: ControllerConfig | None = None
) -> tuple[Run, DigSummary]:
    """One dig (`run_dig`) and its recorded envelope channels.

    Parameters
    ----------
    scenario : str, pathlib.Path or Scenario
        A shipped scenario name, a scenario file or a `Scenario`.
    machine : kinematics.Machine or None
        The machine (None: the scenario's).
    seed : int or None
        Overrides the scenario's seed.
    config : ControllerConfig, optional
        A controller built once for the machine and period (saves its servo design per dig).
    """
    rec = RunRecorder()
    summary = run_dig(scenario, machine, seed, on_tick=rec, config=config)
    return rec.run(), summary


def learn_from_digs(
    scenario: str | Path | Scenario = "loam",
    machine: K.Machine | None = None,
    runs: int = 10,
    seed: int | None = None,
    n_bins: int = 50,
    index: str = "progress",
    progress: Callable[[int], object] | None = None,
    tolerance: Tolerance = DEFAULT_TOLERANCE,
) -> Envelope:
    """The envelope of ``runs`` closed-loop digs with seeds ``seed``, ``seed`` + 1, ….

    Parameters
    ----------
    scenario : str, pathlib.Path or Scenario
        A shipped scenario name, a scenario file or a `Scenario`.
    machine : kinematics.Machine or None
        The machine (None: the scenario's).
    runs : int
        Number of digs, ≥ 1.
    seed : int or None
        The first seed (None: the scenario's).
    n_bins : int
        Bins of path progress.
    index : str
        ``"progress"`` or ``"sample"``.
    progress : callable, optional
        Called with 1 after each dig (e.g. a progress bar's ``update``).
    tolerance : envelope.Tolerance
        What the band's edges bound.
    """
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise ValueError(f"runs: must be an integer ≥ 1, got {runs!r}")
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    first = sc.seed if seed is None else seed
    m = machine if machine is not None else scenario_machine(sc)
    config = controller_config(m, sc.control_period_s)  # the servo design once, not per dig
    learner = EnvelopeLearner(n_bins, index, tolerance)
    for k in range(runs):
        run, _ = record_dig(dataclasses.replace(sc, seed=first + k), m, None, config)
        learner.add(run, first + k)
        if progress is not None:
            progress(1)
    plan = config.plan
    label = f"depth {plan.depth_m:.2f} m, drag {plan.drag_length_m:.2f} m, {plan.speed_mps:.2f} m/s"
    return learner.envelope(m.name, label, sc.name)


def run_from_log(table) -> Run:
    """The envelope channels of a recorded run (a `runlog` table): its dig-mode ticks,
    the same values `RunRecorder` takes while the run goes (tested equal).

    Parameters
    ----------
    table : pyarrow.Table
        A run log (`runlog.read_run_log`).
    """
    mode = np.asarray(table.column("mode").to_pylist(), dtype=object)
    dig = mode == "dig"

    def col(name: str) -> np.ndarray:
        return table.column(name).to_numpy()[dig]

    return _channels(col("s"), col("est_p_n"), col("est_gamma_rad"), col("est_fx_n"), col("est_fy_n"))


def learn_from_logs(paths: list[str | Path], n_bins: int = 50, index: str = "progress",
                    tolerance: Tolerance = DEFAULT_TOLERANCE) -> Envelope:
    """The envelope of recorded runs (`runlog` files), one run per file.

    Parameters
    ----------
    paths : list of str or pathlib.Path
        Run logs of digs of one machine and plan (the first one's description labels the
        envelope; a log of another machine or scenario is an error naming it).
    n_bins : int
        Bins of path progress.
    index : str
        ``"progress"`` or ``"sample"``.
    tolerance : envelope.Tolerance
        What the band's edges bound.
    """
    from runlog import RunLogError, read_run_log

    if not paths:
        raise RunLogError("logs: no run logs given")
    learner = EnvelopeLearner(n_bins, index, tolerance)
    first: dict | None = None
    for path in paths:
        table, meta = read_run_log(path)
        if first is None:
            first = meta
        elif (meta.get("machine"), meta.get("scenario")) != (first.get("machine"), first.get("scenario")):
            raise RunLogError(f"{path}: a run of {meta.get('scenario')!r} on {meta.get('machine')!r}, "
                             f"the first log is of {first.get('scenario')!r} on {first.get('machine')!r}")
        seed = meta.get("seed")
        learner.add(run_from_log(table), seed if isinstance(seed, int) else None)
    assert first is not None
    return learner.envelope(str(first.get("machine", "")), f"from {len(paths)} run logs", str(first.get("scenario", "")))


__all__ = ["RunRecorder", "learn_from_digs", "learn_from_logs", "record_dig", "run_from_log"]
