"""One closed-loop dig in the simulator, and the figures a user reads off it.

The plant (`sim.SimMachine`) starts at rest at the dig plan's start pose; the controller
(`controller.loop`) positions, digs, curls and lifts; ground truth is read only here, to score
the run — the controller never sees it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

import kinematics as K
from controller.loop import Controller, ControllerConfig, TickInfo
from envelope import Envelope
from envelope import load as load_envelope
from controller.runner import RunStats, SteppablePlant, run_simulated
from sim.plant import SimMachine
from sim.scenario import load_scenario
from sim.scenario_records import Scenario
from sim.site import SiteGround

from .design_cache import controller_config, machine_figures

_DIG_PHASES = ("penetrate", "drag", "curl")
# what the sensor checks report that is not a fault (controller.loop._faults): a value held back
# one sample, and a load change the other chambers moved with
_NOT_FAULTS = ("jump", "load_step")


@dataclass(frozen=True, slots=True)
class DigSummary:
    """What one closed-loop dig achieved (SI; forces in N)."""

    scenario: str
    machine: str
    seed: int
    finished: bool  # the plan ran to its end
    stopped: bool  # the supervisor stopped the machine
    stop_reasons: tuple[str, ...]
    sim_time_s: float
    dig_time_s: float  # penetrate + drag + curl
    fill_frac: float
    payload_kg: float
    peak_digging_force_n: float  # true, at the tool point
    peak_digging_force_est_n: float
    estimator_rms_error_n: float  # |F̂ − F| over the dig phases (force part; F includes the contents' weight)
    estimator_rms_error_frac: float  # of the machine's rated bucket force
    direction_error_deg: float  # RMS, where |F| > 20 % of rating (NaN if never)
    tracking_rms_m: float  # tool-point position error over the dig phases
    tracking_max_m: float
    safety_interventions: int  # ticks in which the supervisor changed the command
    intervention_reasons: tuple[str, ...]  # distinct reasons, first seen first
    tick_median_us: float
    tick_p99_us: float
    relief_time_s: float = 0.0  # dig phases with any cylinder at its relief pressure (ground truth)
    time_above_band_s: float = 0.0  # dig mode with the estimated P above the envelope's band
    time_below_band_s: float = 0.0  # … and below it
    adjustments: int = 0  # envelope adjustments started (above or below)
    peak_cap_pressure_pa: float = 0.0  # the highest cap-side pressure of any cylinder in the dig phases (ground truth)
    envelope: str | None = None  # the envelope file (or label) the controller dug with, None: the nominal plan
    payload_est_kg: float = math.nan  # the estimator's weighed payload at the end (NaN: never carried)
    payload_sigma_kg: float = math.nan  # its σ
    carried_s: float = 0.0  # how long the bucket was carried (weighed)
    stop_causes: tuple[str, ...] = ()  # the reasons (`controller.types.Reason`, as text) of the faults that latched the stop
    sensor_faults: tuple[tuple[float, str], ...] = ()  # (s, "<where>: <kind>") of each fault the checks reported, first seen first

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def _resolve(scenario: str | Path | Scenario, seed: int | None) -> Scenario:
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    return sc if seed is None else dataclasses.replace(sc, seed=seed)


def scenario_machine(sc: Scenario) -> K.Machine:
    """The machine a scenario names: a shipped one, or a machine file."""
    return K.shipped_machine(sc.machine) if isinstance(sc.machine, str) else K.load_machine(sc.machine)


def run_dig(
    scenario: str | Path | Scenario = "loam",
    machine: K.Machine | None = None,
    seed: int | None = None,
    on_tick=None,
    config: ControllerConfig | None = None,
    envelope: Envelope | str | Path | None = None,
    link: Callable[[SimMachine], SteppablePlant] | None = None,
    ground: SiteGround | None = None,
) -> DigSummary:
    """Run one closed-loop dig and score it against the simulator's ground truth.

    ``on_tick(info, plant)`` is called after every control tick (e.g. to record a run).
    ``config``: the controller (default `ControllerConfig.build` for the machine at the
    scenario's control period, with the servo design of `digloop.design_cache`); its machine
    and period must be the scenario's.
    ``envelope``: a force envelope (or its file) for the envelope logic; it replaces the
    config's (which is rebuilt with it), None keeps the config as it is.
    ``link(plant)``: what the controller reads and writes instead of the plant itself, e.g. the
    plant behind a gateway on a CAN bus (`canbus.gateway.LockstepLink`); the caller closes it.
    The ground truth and ``on_tick`` still see the plant.
    ``ground``: a site's ground (`sim.site.SiteGround`), for one pass of a site: the plant cuts
    its terrain and uses its soil (`sim.plant.SimMachine`, ``ground=``); the contents left in
    the bucket are the caller's to take (``plant.take_contents()``, e.g. from ``on_tick``).
    """
    sc = _resolve(scenario, seed)
    m = machine if machine is not None else scenario_machine(sc)
    env_label = None
    if isinstance(envelope, (str, Path)):
        env_label, envelope = str(envelope), load_envelope(envelope)
    elif envelope is not None:
        env_label = f"{envelope.meta.soil} ({len(envelope.meta.runs)} runs)"
    if envelope is not None:
        base = config if config is not None else controller_config(m, sc.control_period_s)
        cfg = base.with_envelope(envelope)
    else:
        cfg = config if config is not None else controller_config(m, sc.control_period_s)
    if cfg.machine != m or cfg.control_period_s != sc.control_period_s:
        raise ValueError(f"config: built for machine {cfg.machine.name!r} at {cfg.control_period_s} s, "
                         f"the scenario runs {m.name!r} at {sc.control_period_s} s")
    plant = SimMachine(sc, m, q0=_start_q(cfg), ground=ground)
    ctl = Controller(cfg)
    rating = machine_figures(m).bucket_force_n  # K.max_tool_force(m, "bucket"), kept between runs

    # the truth is the plant's: its bucket (with the contents at its CoG) may differ from the drawing
    acc = _Accumulator(plant.plant_machine, rating)

    def record(info: TickInfo, _: SteppablePlant) -> None:
        acc.add(info, plant.ground_truth)
        if on_tick is not None:
            on_tick(info, plant)

    driven = plant if link is None else link(plant)
    stats: RunStats = run_simulated(driven, ctl, sc.duration_s, record)
    gt = plant.ground_truth()
    return DigSummary(
        scenario=sc.name,
        machine=m.name,
        seed=sc.seed,
        finished=ctl.done,
        stopped=ctl.stopped,
        stop_reasons=ctl.state.safety.latch_reasons,
        sim_time_s=plant.time_s,
        dig_time_s=acc.dig_ticks * cfg.control_period_s,
        fill_frac=gt.fill_frac,
        payload_kg=gt.payload_kg,
        peak_digging_force_n=acc.peak_true,
        peak_digging_force_est_n=acc.peak_est,
        estimator_rms_error_n=acc.rms_err(),
        estimator_rms_error_frac=acc.rms_err() / rating,
        direction_error_deg=acc.rms_dir_deg(),
        tracking_rms_m=acc.rms_track(),
        tracking_max_m=acc.max_track,
        safety_interventions=acc.interventions,
        intervention_reasons=tuple(acc.reasons),
        tick_median_us=stats.latency_median_us,
        tick_p99_us=stats.latency_p99_us,
        relief_time_s=acc.relief_ticks * cfg.control_period_s,
        time_above_band_s=acc.above_ticks * cfg.control_period_s,
        time_below_band_s=acc.below_ticks * cfg.control_period_s,
        adjustments=acc.adjustments,
        peak_cap_pressure_pa=acc.peak_cap,
        envelope=env_label,
        payload_est_kg=ctl.state.estimator.payload_kg if ctl.state.estimator.carried_ticks else math.nan,
        payload_sigma_kg=ctl.state.estimator.payload_sigma_kg,
        carried_s=ctl.state.estimator.carried_ticks * cfg.control_period_s,
        stop_causes=tuple(acc.stop_causes),
        sensor_faults=tuple(acc.faults),
    )


def _load_on_bucket(m: K.Machine, gt) -> tuple[float, float]:
    """The force the estimator is scored against: the soil's (and probes') wrench plus the
    weight of the bucket contents, referred to the tool point. A pressure-based estimate
    cannot tell the two apart while digging (both load the bucket), as on a real machine;
    the contents' equivalent wrench is J⁻ᵀ (g(q, 0) − g(q, payload))."""
    q = gt.q
    hold = K.ram_forces_for_wrench(m, q, (0.0, 0.0, 0.0), payload_kg=gt.payload_kg)
    px, py, _ = K.tool_wrench(m, q, hold, payload_kg=0.0)
    return gt.wrench[0] + px, gt.wrench[1] + py


def _start_q(cfg: ControllerConfig) -> tuple[float, float, float]:
    from controller.trajectory import sample

    return sample(cfg.plan, 0.0).q_rad


class _Accumulator:
    """Running sums for the summary (internal)."""

    def __init__(self, m: K.Machine, rating_n: float) -> None:
        self.m = m
        self.rating = rating_n
        self.dig_ticks = 0
        self.n_err = 0
        self.sum_err2 = 0.0
        self.n_dir = 0
        self.sum_dir2 = 0.0
        self.n_track = 0
        self.sum_track2 = 0.0
        self.max_track = 0.0
        self.peak_true = 0.0
        self.peak_est = 0.0
        self.interventions = 0
        self.reasons: list[str] = []
        self.relief_ticks = 0
        self.above_ticks = 0
        self.below_ticks = 0
        self.adjustments = 0
        self.peak_cap = 0.0
        self.faults: list[tuple[float, str]] = []
        self.stop_causes: list[str] = []

    def add(self, info: TickInfo, ground_truth: Callable[[], object]) -> None:
        """Score one tick; ``ground_truth()`` (the plant's truth after it) is read only on the
        ticks the scores use (the cutting phases of the dig)."""
        if info.safety_reasons:
            self.interventions += 1
            for r in info.safety_reasons:
                key = f"{r.where}: {r.kind}"
                if key not in self.reasons:
                    self.reasons.append(key)
        if info.sensing_reasons or info.faults:
            self._faults(info)
        for e in info.envelope_events:
            self.adjustments += e.kind in ("above", "below")
        if info.mode == "dig":
            lo, hi = info.band_n
            p = info.estimate.digging_force_n
            self.above_ticks += p > hi
            self.below_ticks += p < lo
        if info.mode != "dig" or info.phase not in _DIG_PHASES:
            return
        gt = ground_truth()
        self.relief_ticks += any(gt.at_relief)
        self.peak_cap = max(self.peak_cap, *gt.p_cap_pa)
        self.dig_ticks += 1
        fx, fy = _load_on_bucket(self.m, gt)
        ex, ey = info.estimate.wrench[0], info.estimate.wrench[1]
        p_true = math.hypot(fx, fy)
        self.peak_true = max(self.peak_true, p_true)
        self.peak_est = max(self.peak_est, math.hypot(ex, ey))
        self.n_err += 1
        self.sum_err2 += (ex - fx) ** 2 + (ey - fy) ** 2
        if p_true > 0.2 * self.rating:
            d = math.atan2(ey, ex) - math.atan2(fy, fx)
            d = math.remainder(d, 2 * math.pi)
            self.n_dir += 1
            self.sum_dir2 += d * d
        sp = info.setpoint
        if sp is not None:
            e = math.hypot(gt.tool_pose[0] - sp.x_m, gt.tool_pose[1] - sp.y_m)
            self.n_track += 1
            self.sum_track2 += e * e
            self.max_track = max(self.max_track, e)

    def _faults(self, info: TickInfo) -> None:
        """The checks' faults first seen, and in the tick whose stop latched, why."""
        faults = [r for r in info.sensing_reasons if r.kind not in _NOT_FAULTS]
        for r in faults:
            key = f"{r.where}: {r.kind}"
            if all(key != k for _, k in self.faults):
                self.faults.append((round(info.time_s, 6), key))  # the tick's time, without k·Δt's last bits
        if not self.stop_causes and any(r.kind == "fault" for r in info.safety_reasons):
            causes = [str(r) for r in faults if r.where != "all"]
            self.stop_causes = causes or list(info.faults)  # a fault without a signal's reason: estimator_diverged

    def rms_err(self) -> float:
        return math.sqrt(self.sum_err2 / self.n_err) if self.n_err else math.nan

    def rms_dir_deg(self) -> float:
        return math.degrees(math.sqrt(self.sum_dir2 / self.n_dir)) if self.n_dir else math.nan

    def rms_track(self) -> float:
        return math.sqrt(self.sum_track2 / self.n_track) if self.n_track else math.nan


class _SoilTrace(SimMachine):
    """A plant that keeps the soil's force on the bucket at every step (`soil_force_trace`)."""

    def advance(self, n_steps: int) -> None:
        trace = self.trace
        step = self.step
        for _ in range(n_steps):
            step()
            w = self.soil_wrench
            trace.append((w[0], w[1]))


def soil_force_trace(scenario: str | Path | Scenario = "loam", seed: int | None = None) -> np.ndarray:
    """The true soil force (Fx, Fy) on the bucket at every plant step of a closed-loop dig, N,
    shape (steps, 2): `run_dig`'s controller on the scenario's machine (rocks included,
    `SimMachine.soil_wrench`)."""
    sc = _resolve(scenario, seed)
    m = scenario_machine(sc)
    cfg = controller_config(m, sc.control_period_s)
    plant = _SoilTrace(sc, m, q0=_start_q(cfg))
    plant.trace = []
    run_simulated(plant, Controller(cfg), sc.duration_s)
    return np.array(plant.trace, dtype=float).reshape(-1, 2)


def above_frac(force: np.ndarray, step_s: float, split_hz: float) -> float:
    """RMS of the part of ``force`` (rows of vectors, one a step) above ``split_hz`` over the
    RMS of ``force`` (FFT split; 0 for no force at all)."""
    total = float(np.sum(force**2))
    if total == 0.0:
        return 0.0
    spec = np.fft.rfft(force, axis=0)
    spec[np.fft.rfftfreq(len(force), step_s) <= split_hz] = 0.0
    high = np.fft.irfft(spec, n=len(force), axis=0)
    return math.sqrt(float(np.sum(high**2)) / total)


__all__ = ["DigSummary", "run_dig", "soil_force_trace", "above_frac"]
