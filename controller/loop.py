"""The control tick: ``step(config, state, measurement) -> (command, state, info)``.

One pure function composes the blocks in the order of the data flow (docs/architecture.md):

    measurement → link angles → ram lengths (only on a machine that senses its joints so:
    `controller.link_angles`) → sensing (volts → Pa → ram forces, checks) → one pose record
    (tool pose, Jacobian, moment arms, gravity: `kinematics.fused`) → mode and path (`controller.path`:
    positioning, progress with its lag limit, setpoint, the bucket held while backing off) →
    contents (`controller.fill`) → force estimate (Kalman, with the arm's inertia) → servo
    (ram-length loops) → valve-velocity residual and sensor faults → safety (last word) →
    envelope logic (next tick's setpoint modifiers, when an envelope is loaded)

No clock, no global RNG, no I/O, no exceptions in normal operation (docs/architecture.md, the shape of a block):
time is the tick count × the control period, and everything the next tick needs is in the
returned state. `Controller` is the thin stateful shell over it. States and per-tick records
are NamedTuples (immutable, like optax's states, and much cheaper to build than frozen
dataclasses; configurations stay frozen dataclasses, validated once), built by name. Every
block has the same shape, ``init(config) -> state`` and ``step(config, state, ...) -> (output,
state)``; `step` reads as that pipeline, each stage one call.

The supervisor's measured joint speeds are the estimator's joint observers (`controller.motion`),
much quieter than a raw difference of stroke-derived angles.

A tick whose command the supervisor turns into a safe stop (latched or not: a fault, the
watchdog, invalid inputs such as an unknown ram length) commits nothing of the plan: the path
block's state (mode, progress, positioning time, setpoint, held bucket stroke), the envelope
logic's and the servo loops' memory stay as they were, so a machine that stood still resumes
where it stopped instead of chasing a setpoint that ran on without it. A fault's stop is
latched, the watchdog's and invalid inputs' are not.

With an envelope (`controller.envelope_logic`) the dig's depth offset and speed scale are the
logic's, decided in the cutting phases (penetrate, drag) and, for a cut it deepened that holds
the machine at its limit, the curl; a negative speed scale is a back-off
(`controller.path`), whose first tick moves the path's progress to where the bucket stands
(`EnvelopeDecision.s_to`).

Sensor faults: any pressure or stroke signal that `sensing` reports (missing, wire break,
short, out of range, stuck, a confirmed spike or step) is a fault that stops the machine
(``pressure_sensor`` / ``length_sensor``); a ``jump`` only drops the signal for that tick; a
link IMU's fault (``imu_sensor``) does not stop it: the force estimate falls back to the joint
rates of the strokes alone (`controller.motion`), with the reason in the tick's record; an
estimator whose normalised innovation squared stays above its 99.9 % χ² bound for
``nis_ticks`` ticks is a fault too (``estimator_diverged``): measurements the filter's model
cannot explain, such as a chattering transducer that passes every per-signal check. It does not
catch a slow pressure drift: with three ram forces for three wrench components the filter
follows any bias, and the estimate drifts with it — until the carry, where the estimator's
carry check (``pressures: implausible``, a ``pressure_sensor`` fault) finds a horizontal force
the contents' weight cannot have (`controller.estimator`). The estimator's ``implausible``
reasons join the tick's sensing reasons (an IMU's is an ``imu_sensor`` fault). A stroke
sensor whose readings disagree with what the valves did (`controller.residuals`: the valve
command of the previous tick through the valve model against the measured ram velocity) is a
``length_sensor`` fault as well: that catches a stroke drift, which the servo would otherwise
follow.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import NamedTuple

from kinematics.fused import PoseTerms
from kinematics.machine import CYLINDER_NAMES, Machine

from envelope import Envelope

from . import envelope_logic as _envelope_logic
from . import estimator as _estimator
from . import fill as _fill
from . import link_angles as _link_angles
from . import path as _path
from . import residuals as _residuals
from . import safety as _safety
from . import sensing as _sensing
from . import servo as _servo
from .envelope_logic import EnvelopeLogicConfig, EnvelopeLogicState
from .estimator import EstimatorConfig, EstimatorState, ForceEstimate
from .fill import FillConfig, FillState
from .path import PathConfig, PathOutput, PathState, Reference
from .residuals import ResidualConfig, ResidualState
from .safety import FloorProfile, SafetyConfig, SafetyState
from .sensing import MAX_PRESSURE_RATE_PA_PER_S, SensedSample, SensingConfig, SensingState
from .servo import ServoGains, ServoState
from .trajectory import DigPlan, Setpoint, joint_on_path, progress_at, progress_near, sample
from .types import IMU_NAMES, Command, Measurement, Reason, finite3, record

Triple = tuple[float, float, float]

# 99.9 % quantiles of χ² with 1, 2, 3 (and more: use 3's) degrees of freedom
_CHI2_999 = (math.inf, 10.83, 13.82, 16.27)
_CARRY_PHASES = ("lift",)
# phases in which the bucket cuts: the envelope logic acts only there
_CUT_PHASES = ("penetrate", "drag")


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    """Everything the tick needs, built once (servo gains designed with python-control here,
    never in the tick). Build it with `ControllerConfig.build`."""

    machine: Machine
    control_period_s: float
    plan: DigPlan
    sensing: SensingConfig
    estimator: EstimatorConfig
    servo: ServoGains
    safety: SafetyConfig
    position_speed_mps: float = 0.08  # ram speed of the positioning ramp
    position_tolerance_m: float = 0.01  # ram-length error that ends positioning
    nis_ticks: int = 20
    lag_slow_m: float = 0.02  # ram-length tracking error at which path progress starts to slow
    lag_stop_m: float = 0.06  # … and at which it waits
    residual: ResidualConfig | None = None  # None: `ResidualConfig.for_machine` at the control period
    envelope: EnvelopeLogicConfig | None = None  # None: no envelope, the nominal plan
    fill: FillConfig | None = None  # None: `FillConfig.for_plan` (the contents while digging)
    reference: Reference | None = None  # followed instead of the plan (`controller.path`; the excitation)
    start_lengths_m: Triple = field(init=False)
    path: PathConfig = field(init=False)  # the mode and path block's part of the fields above

    def __post_init__(self) -> None:
        first = sample(self.plan, 0.0)
        object.__setattr__(self, "start_lengths_m", first.ram_length_m)
        object.__setattr__(self, "path", PathConfig(
            plan=self.plan, control_period_s=self.control_period_s, start_lengths_m=first.ram_length_m,
            position_speed_mps=self.position_speed_mps, position_tolerance_m=self.position_tolerance_m,
            lag_slow_m=self.lag_slow_m, lag_stop_m=self.lag_stop_m, reference=self.reference))
        if self.residual is None:
            object.__setattr__(self, "residual", ResidualConfig.for_machine(self.machine, self.control_period_s))
        if self.fill is None:
            object.__setattr__(self, "fill", FillConfig.for_plan(self.plan, self.machine))

    @classmethod
    def build(
        cls,
        m: Machine,
        control_period_s: float = 0.01,
        plan: DigPlan | None = None,
        *,
        floor_y_m: float | None = None,
        floor_profile: FloorProfile | None = None,
        estimator_backend: str = "scalar",
        estimator_dynamics: bool = True,
        envelope: Envelope | None = None,
        max_pressure_rate_pa_per_s: float = MAX_PRESSURE_RATE_PA_PER_S,
        calibration=None,
        servo: ServoGains | None = None,
        **plan_fields: float,
    ) -> ControllerConfig:
        """Defaults for machine ``m``: the default dig plan (`DigPlan.for_machine`), sensing
        and estimator at the control period, servo loops designed for the machine's cylinders,
        and a supervisor with a virtual floor ``floor_y_m`` (default: 0.3 m below the plan's
        deepest cut, i.e. its depth plus the deepest adjustment `deepen_max_m`).

        ``floor_profile``: a floor that follows a design surface
        (`controller.safety.FloorProfile`, e.g. a trench's design less its grade tolerance): the
        e-fence then keeps the tool point above max(``floor_y_m``, the profile at its x); give
        ``floor_y_m=-math.inf`` for the profile alone. None: the flat floor only.

        ``max_pressure_rate_pa_per_s`` bounds a plausible chamber-pressure change
        (`controller.sensing.MAX_PRESSURE_RATE_PA_PER_S`).

        ``estimator_dynamics=False`` gives the quasi-static force estimate (no inertia term).
        ``envelope``: a learned force envelope for the envelope logic
        (`controller.envelope_logic`, its defaults, the depth offset bounded by the plan's
        ``raise_max_m`` and ``deepen_max_m``); None digs the nominal plan.

        ``calibration``: an identified machine (`controller.calibration.Calibration`, or anything
        with its ``machine(nominal) -> Machine`` and ``friction``, three
        `kinematics.friction.CylinderFriction`): the force estimator then uses the calibrated
        gravity and inertia and compensates the seal friction. Only the estimator: the config's
        ``machine``, sensing, servo, supervisor and residuals stay those of ``m``.

        ``servo``: the servo loops, designed already (`controller.servo.design_servo` of
        ``m``'s cylinders at ``control_period_s``, e.g. kept from an earlier run); None designs
        them here."""
        from .servo import cylinder_models, design_servo

        if servo is not None and servo.control_period_s != control_period_s:
            raise ValueError(f"servo: designed for {servo.control_period_s} s, the controller runs at {control_period_s} s")
        if plan is None:
            plan = _default_plan(m, plan_fields)
        if floor_y_m is None:
            floor_y_m = m.ground_y_m - plan.depth_m - plan.deepen_max_m - 0.3
        safety = SafetyConfig.for_machine(m, floor_y_m=floor_y_m, floor_profile=floor_profile)
        # sensing holds a repeated sample as long as the watchdog allows it and no longer, so a
        # frozen stream is stopped by the watchdog (with its reason), not by the NaNs of
        # invalidated samples a tick earlier
        stale_periods = max(0, round(safety.watchdog_s / control_period_s))
        cfg = cls(
            machine=m,
            control_period_s=control_period_s,
            plan=plan,
            sensing=SensingConfig(
                m, control_period_s=control_period_s, max_pressure_rate_pa_per_s=max_pressure_rate_pa_per_s,
                stale_periods=stale_periods,
            ),
            estimator=EstimatorConfig(
                m if calibration is None else calibration.machine(m), sample_period_s=control_period_s,
                backend=estimator_backend, dynamics=estimator_dynamics,
                friction=None if calibration is None else tuple(calibration.friction),
            ),
            servo=design_servo(cylinder_models(m), control_period_s) if servo is None else servo,
            safety=safety,
        )
        return cfg if envelope is None else cfg.with_envelope(envelope)

    def with_envelope(self, envelope: Envelope, **logic_fields) -> ControllerConfig:
        """This controller with the envelope logic on ``envelope``
        (`controller.envelope_logic.EnvelopeLogicConfig.for_envelope` for this plan and
        period, the machine's relief pressure and this config's contents model, which lets the
        logic win back the volume an obstacle cost); ``logic_fields`` are passed on."""
        logic = EnvelopeLogicConfig.for_envelope(envelope, self.plan, self.control_period_s, **{
            "relief_pa": self.machine.working_pressure_pa, "fill": self.fill, **logic_fields})
        return dataclasses.replace(self, envelope=logic)


#: `_default_plan`'s memo: (machine, plan fields) → plan, at most `_PLANS_MAX`, the oldest out first
_PLANS: dict[tuple, DigPlan] = {}
_PLANS_MAX = 16


def _default_plan(m: Machine, plan_fields: dict) -> DigPlan:
    """`DigPlan.for_machine` ``(m, **plan_fields)``, kept per process: its validation samples the
    path at five depth offsets (most of a dig's set-up), and a campaign or a test session builds
    the same plan for dig after dig. A plan is frozen, so one object serves every config; a
    machine is keyed by its values (a frozen dataclass), a dict field by its items."""
    key = (m, tuple(sorted((k, tuple(sorted(v.items())) if isinstance(v, dict) else v) for k, v in plan_fields.items())))
    try:
        plan = _PLANS.get(key)
    except TypeError:  # a field that cannot be a key: no memo
        return DigPlan.for_machine(m, **plan_fields)
    if plan is None:
        plan = DigPlan.for_machine(m, **plan_fields)
        if len(_PLANS) >= _PLANS_MAX:
            del _PLANS[next(iter(_PLANS))]
        _PLANS[key] = plan
    return plan


class ControllerState(NamedTuple):
    """What one tick hands to the next (immutable)."""

    tick: int
    path: PathState  # mode, progress, positioning, setpoint, the bucket held while backing off
    sensing: SensingState
    estimator: EstimatorState
    servo: tuple[ServoState, ServoState, ServoState]
    safety: SafetyState
    nis_high: int
    residual: ResidualState  # the valve-velocity residual (`controller.residuals`)
    valve_prev: Triple  # the valve command that went to the machine last tick
    depth_offset_m: float = 0.0
    speed_scale: float = 1.0
    envelope: EnvelopeLogicState = EnvelopeLogicState()  # the envelope logic's adjustment
    fill: FillState = FillState()  # the cut so far and the bucket's contents (`controller.fill`)


class TickInfo(NamedTuple):
    """The tick's record: what was measured, estimated, commanded and why."""

    tick: int
    time_s: float
    mode: str
    phase: str
    s: float
    setpoint: Setpoint | None
    ram_length_ref_m: Triple
    ram_length_m: Triple
    q_rad: Triple
    estimate: ForceEstimate
    valve_servo: Triple
    valve: Triple
    sensing_reasons: tuple[Reason, ...]  # the sensor checks' and the residual's
    safety_reasons: tuple[Reason, ...]
    faults: tuple[str, ...]  # fault kinds (controller.types.FAULT_KINDS)
    residual_mps: Triple = (0.0, 0.0, 0.0)  # the low-passed valve-velocity residual (`controller.residuals`)
    band_n: tuple[float, float] = (math.nan, math.nan)  # the envelope's (lo, hi) at s, N (NaN: none, or the threshold rule)
    envelope_events: tuple[Reason, ...] = ()  # the envelope logic's adjustments and releases
    p_cap_pa: Triple = (math.nan, math.nan, math.nan)  # the sensed chamber pressures, Pa (NaN: invalid)
    p_rod_pa: Triple = (math.nan, math.nan, math.nan)
    depth_offset_m: float = 0.0  # the setpoint modifiers for the next tick (the envelope logic's)
    speed_scale: float = 1.0


_NAN2 = (math.nan, math.nan)


def controller_init(config: ControllerConfig) -> ControllerState:
    return ControllerState(
        tick=0,
        path=_path.init(),
        sensing=_sensing.init(config.sensing),
        estimator=_estimator.init(config.estimator),
        servo=_servo.init(config.servo),
        safety=_safety.init(config.safety),
        nis_high=0,
        residual=_residuals.init(config.residual),
        valve_prev=(0.0, 0.0, 0.0),
    )


# the fault kinds the tick raises (`controller.types.FAULT_KINDS`; the supervisor's
# ``stop_faults`` latch all but an IMU's, which is not a stop: the joint-rate observers fall
# back to the strokes)
PRESSURE_SENSOR = "pressure_sensor"
LENGTH_SENSOR = "length_sensor"
ESTIMATOR_DIVERGED = "estimator_diverged"
IMU_SENSOR = "imu_sensor"
OPERATOR_STOP = "operator_stop"
_LENGTH_SIGNALS = frozenset(f"{n}.length" for n in CYLINDER_NAMES)
_IMU_SIGNALS = frozenset(f"{n}.imu" for n in IMU_NAMES)


def _faults(reasons: tuple[Reason, ...], nis_high: int, config: ControllerConfig) -> tuple[str, ...]:
    """Sensor and estimator faults of this tick, from the sensing and residual reasons. A
    ``jump`` (a value held back until the next sample shows whether it was a step or a spike)
    is not a fault, nor is a ``load_step`` (a step the other chambers moved with); every other
    reason about one signal is (a ``stale`` sample, about ``all``, is left to the supervisor's
    watchdog): a stroke's is a `LENGTH_SENSOR` fault, a
    transducer's a `PRESSURE_SENSOR` fault, a link IMU's an `IMU_SENSOR` fault (which the
    supervisor does not stop for: the estimate degrades to the strokes' rates), the machine's
    stop flag an `OPERATOR_STOP` fault."""
    out: list[str] = []
    for r in reasons:
        if r.kind == "jump" or r.kind == "load_step" or r.where == "all":
            continue
        where = r.where
        fault = (OPERATOR_STOP if r.kind == OPERATOR_STOP else LENGTH_SENSOR if where in _LENGTH_SIGNALS
                 else IMU_SENSOR if where in _IMU_SIGNALS else PRESSURE_SENSOR)
        if fault not in out:
            out.append(fault)
    if nis_high >= config.nis_ticks:
        out.append(ESTIMATOR_DIVERGED)
    return tuple(out)


class _Adjustment(NamedTuple):
    """The envelope logic's outcome of a tick: the next tick's setpoint modifiers and what the
    tick reports of it."""

    depth_offset_m: float
    speed_scale: float
    band_n: tuple[float, float]  # (lo, hi) at s, N (NaN: no envelope, or the threshold rule)
    events: tuple[Reason, ...]


def _contents(config: ControllerConfig, state: ControllerState, mode: str,
              tool: tuple[float, float]) -> tuple[float, float, FillState]:
    """``(payload_kg, bank_m3, fill state)``: the bucket's contents from the cut so far (NaN
    while positioning: the bucket starts the dig empty, positioning cuts nothing on purpose;
    and in free motion, following a reference)."""
    if mode == "position" or mode == "excite":
        return math.nan, math.nan, state.fill
    xe = state.estimator.x  # the last tick's estimate: what the edge felt on its way here
    contents, fill_state = _fill.step(config.fill, state.fill, tool[0], tool[1], (xe[0], xe[1]))
    return contents.payload_kg, contents.bank_m3, fill_state


def _nis_high(estimate: ForceEstimate, count: int) -> int:
    """Ticks in a row with the normalised innovation squared above its 99.9 % χ² bound."""
    dof = estimate.nis_dof
    bound = _CHI2_999[dof if dof < 3 else 3] if dof > 0 else math.inf
    return count + 1 if (estimate.nis == estimate.nis and estimate.nis > bound) else 0


def _sensor_faults(config: ControllerConfig, state: ControllerState, sensed: SensedSample, estimate: ForceEstimate,
                   nis_high: int) -> tuple[tuple[Reason, ...], tuple[str, ...], ResidualState]:
    """``(reasons, faults, residual state)``: the sensor checks' reasons, the valve-velocity
    residual's (a stroke sensor that disagrees with what the valves did: drift) and an IMU the
    estimator's observers refuse, and the fault kinds they make (`_faults`)."""
    res_reasons, res_state = _residuals.step(
        config.residual, state.residual, state.valve_prev, sensed.stamp_s, sensed.length_m, sensed.p_cap_pa,
        sensed.p_rod_pa)
    reasons = sensed.reasons + res_reasons if res_reasons else sensed.reasons
    er = estimate.reason
    if er is not None and er.kind == "implausible":  # an IMU the observers refuse (an IMU fault)
        reasons = reasons + (er,)
    faults = _faults(reasons, nis_high, config) if reasons or nis_high >= config.nis_ticks else ()
    return reasons, faults, res_state


def _adjust(config: ControllerConfig, state: ControllerState, path: PathState, phase: str, sensed: SensedSample,
            estimate: ForceEstimate, tool: tuple[float, float], bank_m3: float,
            terms: PoseTerms | None) -> tuple[_Adjustment, EnvelopeLogicState, PathState]:
    """The envelope logic moves the next tick's setpoint when the force leaves the band
    (`controller.envelope_logic`); a back-off that timed out with the bucket ahead of the path
    moves the path on to it (`envelope_logic.follow`). Without an envelope nothing changes."""
    depth, speed = state.depth_offset_m, state.speed_scale
    logic = config.envelope
    if logic is None:
        return record(_Adjustment, (depth, speed, _NAN2, ())), state.envelope, path
    s = path.s
    a, b, c = sensed.p_cap_pa
    p_cap = a if a >= b and a >= c else (b if b >= c else c)  # the highest sensed cap pressure
    # the threshold rule's signal is that pressure itself
    signal = p_cap if logic.on_cap_pressure else estimate.digging_force_n
    # while it backs off: where the bucket is in the path's terms, its joint H = P − a3·e(φ)
    # (Hemami eq. 7: the boom and stick references that put H there are their present lengths),
    # and its tool point's progress on the nominal path (a measure the depth offset does not move)
    if state.envelope.side > 0 and terms is not None:
        a3 = config.plan.linkage.a3
        bucket_s, bucket_depth = joint_on_path(config.plan, s, depth, tool[0] - a3 * terms.c123, tool[1] - a3 * terms.s123)
        bucket_s0 = progress_near(config.plan, s, 0.0, tool[0], tool[1])
    else:
        bucket_s = bucket_depth = bucket_s0 = math.nan
    decision, env_state = _envelope_logic.step(
        logic, state.envelope, s, signal, path.mode == "dig", phase in _CUT_PHASES, depth, speed, p_cap, bank_m3,
        bucket_s, bucket_depth, bucket_s0, phase == "curl")
    depth, events = decision.depth_offset_m, decision.events
    if decision.s_to == decision.s_to:  # a back-off's first tick: the path to where the bucket stands
        path = path._replace(s=decision.s_to)
    band = _NAN2 if logic.on_cap_pressure else (decision.lo_n, decision.hi_n)
    if decision.timed_out:  # the path could not run back: on from where the bucket is, if ahead
        ahead = progress_at(config.plan, s, depth, tool[0], tool[1])
        if ahead > s:
            depth, env_state, why = _envelope_logic.follow(logic, env_state, s, ahead, depth)
            events, path = events + (why,), path._replace(s=ahead)
    return record(_Adjustment, (depth, decision.speed_scale, band, events)), env_state, path


def _tick_info(tick: int, now: float, path: PathState, phase: str, ref: PathOutput, sensed: SensedSample,
               estimate: ForceEstimate, u_servo: Triple, supervised, reasons: tuple[Reason, ...],
               faults: tuple[str, ...], res_state: ResidualState, adjust: _Adjustment) -> TickInfo:
    """The tick's record, from the stages' outputs."""
    return record(TickInfo, (
        tick,  # tick
        now,  # time_s
        path.mode,  # mode
        phase,  # phase
        path.s,  # s
        path.setpoint,  # setpoint
        ref.ram_length_m,  # ram_length_ref_m
        sensed.length_m,  # ram_length_m
        sensed.q_rad,  # q_rad
        estimate,  # estimate
        u_servo,  # valve_servo
        supervised.valves,  # valve
        reasons,  # sensing_reasons
        supervised.reasons,  # safety_reasons
        faults,  # faults
        res_state.residual_mps,  # residual_mps
        adjust.band_n,  # band_n
        adjust.events,  # envelope_events
        sensed.p_cap_pa,  # p_cap_pa
        sensed.p_rod_pa,  # p_rod_pa
        adjust.depth_offset_m,  # depth_offset_m
        adjust.speed_scale,  # speed_scale
    ))


def step(config: ControllerConfig, state: ControllerState, measurement: Measurement) -> tuple[Command, ControllerState, TickInfo]:
    """One control tick: the blocks in the order of the data flow (the module docstring).

    ``measurement`` as `Measurement.checked` leaves it (plain floats and bools; NaN where
    missing), ``state`` from `controller_init` or the previous tick. Returns the command, the
    state for the next tick and the tick's record. Nothing is caught here: on such a measurement
    no block raises, and a bug in a block propagates (the tests must see it).
    """
    now = state.tick * config.control_period_s
    if config.machine.angle_sensors is not None:  # joints sensed as link angles: their ram lengths first
        measurement = _link_angles.to_lengths(config.machine, measurement)
    sensed, sensing_state = _sensing.step(config.sensing, state.sensing, measurement)
    q, lengths = sensed.q_rad, sensed.length_m
    # one pose record for the estimator and the supervisor (tool pose, J, moment arms, gravity)
    terms = config.estimator.pose_terms(*q) if finite3(*q) else None
    tool = (terms.x_m, terms.y_m) if terms is not None else _NAN2
    ref, path = _path.step(config.path, state.path, lengths, state.depth_offset_m, state.speed_scale, now)
    mode, phase = path.mode, ref.phase
    payload_kg, bank_m3, fill_state = _contents(config, state, mode, tool)
    estimate, est_state = _estimator.step(
        config.estimator, state.estimator, sensed, q, ref.tangent_rad, phase in _CARRY_PHASES or mode == "done", terms,
        payload_kg, phase == "approach")
    nis_high = _nis_high(estimate, state.nis_high)
    u_servo, servo_state = _servo.step(config.servo, state.servo, ref.ram_length_m, ref.ram_rate_mps, lengths)
    reasons, faults, res_state = _sensor_faults(config, state, sensed, estimate, nis_high)
    # the supervisor has the last word; its joint speeds are the estimator's joint observers
    supervised, safety_state = _safety.step(
        config.safety, state.safety, u_servo, q, est_state.motion.qd, lengths, tool, sensed.stamp_s, now, faults, terms)
    adjust, env_state, path = _adjust(config, state, path, phase, sensed, estimate, tool, bank_m3, terms)
    if safety_state.stopped:  # a safe stop commits nothing of the plan (module docstring)
        path, servo_state, env_state = state.path, state.servo, state.envelope
        adjust = adjust._replace(depth_offset_m=state.depth_offset_m, speed_scale=state.speed_scale)
        phase = _path.phase_of(path.mode, path.setpoint)
    valves = supervised.valves
    new_state = record(ControllerState, (
        state.tick + 1,  # tick
        path,  # path
        sensing_state,  # sensing
        est_state,  # estimator
        servo_state,  # servo
        safety_state,  # safety
        nis_high,  # nis_high
        res_state,  # residual
        valves,  # valve_prev
        adjust.depth_offset_m,  # depth_offset_m
        adjust.speed_scale,  # speed_scale
        env_state,  # envelope
        fill_state,  # fill
    ))
    info = _tick_info(state.tick, now, path, phase, ref, sensed, estimate, u_servo, supervised, reasons, faults,
                      res_state, adjust)
    return Command(state.tick, valves), new_state, info


class Controller:
    """The thin stateful shell over `step`: holds the config and the state between ticks."""

    def __init__(self, config: ControllerConfig) -> None:
        self.config = config
        self.state = controller_init(config)
        self.info: TickInfo | None = None

    def step(self, measurement: Measurement) -> Command:
        cmd, self.state, self.info = step(self.config, self.state, measurement)
        return cmd

    def warm_up(self, measurement: Measurement, ticks: int) -> None:
        """Run the pure tick ``ticks`` times on ``measurement`` from the current state and throw
        the results away (the state is not touched): the first calls of a tick cost several
        times the later ones (bytecode specialisation, caches), so a real-time loop pays them
        before its first deadline."""
        for _ in range(ticks):
            step(self.config, self.state, measurement)

    @property
    def done(self) -> bool:
        return self.state.path.mode == "done"

    @property
    def stopped(self) -> bool:
        return self.state.safety.latched


__all__ = [
    "ESTIMATOR_DIVERGED", "IMU_SENSOR", "LENGTH_SENSOR", "OPERATOR_STOP", "PRESSURE_SENSOR", "Controller", "ControllerConfig", "ControllerState",
    "TickInfo", "controller_init", "step",
]
