"""The control tick: ``step(config, state, measurement) -> (command, state, info)``.

One pure function composes the blocks in the order of the data flow (ARCHITECTURE.md):

    measurement → sensing (volts → Pa → ram forces, checks) → one pose record (tool pose,
    Jacobian, moment arms, gravity: `kinematics.fused`) → dig progress and setpoint
    (trajectory) → force estimate (Kalman, with the arm's inertia) → servo (ram-length loops)
    → valve-velocity residual → safety (last word) → envelope logic (next tick's setpoint
    modifiers, when an envelope is loaded)

No clock, no global RNG, no I/O, no exceptions in normal operation (STYLE.md items 1, 2, 8):
time is the tick count × the control period, and everything the next tick needs is in the
returned state. `Controller` is the thin stateful shell over it. States and per-tick records
are NamedTuples (immutable, like optax's states, and much cheaper to build than frozen
dataclasses; configurations stay frozen dataclasses, validated once). Every block has the same
shape, ``init(config) -> state`` and ``step(config, state, ...) -> (output, state)``.

The supervisor's measured joint speeds are the estimator's joint observers (`controller.motion`),
much quieter than a raw difference of stroke-derived angles.

Path progress waits for the machine: when the largest ram-length tracking error exceeds
``lag_slow_m`` the progress rate falls linearly, to zero at ``lag_stop_m`` (the setpoint never
runs away from a bucket stalled in hard soil). A tick whose command the supervisor turns into
a safe stop (latched or not: a fault, the watchdog, invalid inputs such as an unknown ram
length) commits nothing of the plan: mode, progress, positioning time, setpoint and the servo
loops' memory stay as they were, so a machine that stood still resumes where it stopped instead
of chasing a setpoint that ran on without it.

Modes: ``position`` brings the machine from wherever it stands to the start of the dig plan
with a smooth ramp in ram-length space (limited ram speed); ``dig`` advances the path
progress s at the plan's speed; ``done`` holds the end pose.

With an envelope (`controller.envelope_logic`) the dig's depth offset and speed scale are the
logic's, decided in the cutting phases (penetrate, drag). A negative speed scale is a back-off:
the path runs backwards, the bucket holds the stroke it had when the back-off began (turning
it back to the plan's angle against the face would drive the cutting edge into the face), and
the lag limit leaves the bucket out (it is off the path on purpose). The supervisor's safe stop
overrides every mode; a fault's stop is latched, the watchdog's and invalid inputs' are not.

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

from kinematics.machine import CYLINDER_NAMES, Machine

from envelope import Envelope

from . import envelope_logic as _envelope_logic
from . import estimator as _estimator
from . import fill as _fill
from . import residuals as _residuals
from . import safety as _safety
from . import sensing as _sensing
from . import servo as _servo
from .envelope_logic import EnvelopeLogicConfig, EnvelopeLogicState
from .estimator import EstimatorConfig, EstimatorState, ForceEstimate
from .fill import FillConfig, FillState
from .residuals import ResidualConfig, ResidualState
from .safety import SafetyConfig, SafetyState
from .sensing import MAX_PRESSURE_RATE_PA_PER_S, SensingConfig, SensingState
from .servo import ServoGains, ServoState
from .trajectory import DigPlan, Setpoint, advance, progress_at, sample
from .types import IMU_NAMES, Command, Measurement, Reason

# builds a NamedTuple from a tuple without its generated __new__ (half the cost on the tick path)
_new = tuple.__new__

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
    start_lengths_m: Triple = field(init=False)

    def __post_init__(self) -> None:
        first = sample(self.plan, 0.0)
        object.__setattr__(self, "start_lengths_m", first.ram_length_m)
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

        ``max_pressure_rate_pa_per_s`` bounds a plausible chamber-pressure change
        (`controller.sensing.MAX_PRESSURE_RATE_PA_PER_S`).

        ``estimator_dynamics=False`` gives the quasi-static force estimate (no inertia term).
        ``envelope``: a learned force envelope for the envelope logic
        (`controller.envelope_logic`, its defaults, the depth offset bounded by the plan's
        ``raise_max_m`` and ``deepen_max_m``); None digs the nominal plan.

        ``calibration``: an identified machine (`digloop.calibrate.Calibration`, or anything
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
        safety = SafetyConfig.for_machine(m, floor_y_m=floor_y_m)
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
    mode: str  # "position", "dig", "done"
    s: float  # path progress
    position_t_s: float  # time spent positioning
    position_from_m: Triple  # ram lengths where positioning started (NaN before the first tick)
    setpoint: Setpoint | None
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
    bucket_hold_m: float = math.nan  # the bucket stroke held while backing off (NaN: not backing off)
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
    faults: tuple[str, ...]  # fault kinds: PRESSURE_SENSOR, LENGTH_SENSOR, ESTIMATOR_DIVERGED
    residual_mps: Triple = (0.0, 0.0, 0.0)  # the low-passed valve-velocity residual (`controller.residuals`)
    band_n: tuple[float, float] = (math.nan, math.nan)  # the envelope's (lo, hi) at s, N (NaN: none, or the threshold rule)
    envelope_events: tuple[Reason, ...] = ()  # the envelope logic's adjustments and releases
    p_cap_pa: Triple = (math.nan, math.nan, math.nan)  # the sensed chamber pressures, Pa (NaN: invalid)
    p_rod_pa: Triple = (math.nan, math.nan, math.nan)
    depth_offset_m: float = 0.0  # the setpoint modifiers for the next tick (the envelope logic's)
    speed_scale: float = 1.0


_NAN3: Triple = (math.nan, math.nan, math.nan)
_NAN2 = (math.nan, math.nan)


def controller_init(config: ControllerConfig) -> ControllerState:
    return ControllerState(
        tick=0,
        mode="position",
        s=0.0,
        position_t_s=0.0,
        position_from_m=_NAN3,
        setpoint=None,
        sensing=_sensing.init(config.sensing),
        estimator=_estimator.init(config.estimator),
        servo=_servo.init(config.servo),
        safety=_safety.init(config.safety),
        nis_high=0,
        residual=_residuals.init(config.residual),
        valve_prev=(0.0, 0.0, 0.0),
    )


def _smooth(u: float) -> tuple[float, float]:
    """Raised-cosine ramp 0 → 1 over u ∈ [0, 1] and its derivative."""
    if u >= 1.0:
        return 1.0, 0.0
    if u <= 0.0:
        return 0.0, 0.0
    return 0.5 - 0.5 * math.cos(math.pi * u), 0.5 * math.pi * math.sin(math.pi * u)


# fault kinds the tick raises (the supervisor's ``stop_faults`` latch them)
PRESSURE_SENSOR = "pressure_sensor"
LENGTH_SENSOR = "length_sensor"
ESTIMATOR_DIVERGED = "estimator_diverged"
#: a link IMU failed a check: the joint-rate observers fall back to the strokes; not a stop
IMU_SENSOR = "imu_sensor"
_LENGTH_SIGNALS = frozenset(f"{n}.length" for n in CYLINDER_NAMES)
_IMU_SIGNALS = frozenset(f"{n}.imu" for n in IMU_NAMES)


def _faults(reasons: tuple[Reason, ...], nis_high: int, config: ControllerConfig) -> tuple[str, ...]:
    """Sensor and estimator faults of this tick, from the sensing and residual reasons. A
    ``jump`` (a value held back until the next sample shows whether it was a step or a spike)
    is not a fault, nor is a ``load_step`` (a step the other chambers moved with); every other
    reason about one signal is (a ``stale`` sample, about ``all``, is left to the supervisor's
    watchdog): a stroke's is a `LENGTH_SENSOR` fault, a
    transducer's a `PRESSURE_SENSOR` fault, a link IMU's an `IMU_SENSOR` fault (which the
    supervisor does not stop for: the estimate degrades to the strokes' rates)."""
    out: list[str] = []
    for r in reasons:
        if r.kind == "jump" or r.kind == "load_step" or r.where == "all":
            continue
        where = r.where
        fault = LENGTH_SENSOR if where in _LENGTH_SIGNALS else (IMU_SENSOR if where in _IMU_SIGNALS else PRESSURE_SENSOR)
        if fault not in out:
            out.append(fault)
    if nis_high >= config.nis_ticks:
        out.append(ESTIMATOR_DIVERGED)
    return tuple(out)


def _phase(mode: str, sp: Setpoint | None) -> str:
    """The phase a tick reports: the mode, or the plan's phase while digging."""
    if mode == "dig" and sp is not None:
        return sp.phase
    return mode


def step(config: ControllerConfig, state: ControllerState, measurement: Measurement) -> tuple[Command, ControllerState, TickInfo]:
    """One control tick (see the module docstring).

    Parameters
    ----------
    config : ControllerConfig
    state : ControllerState
        From `controller_init` or the previous tick.
    measurement : Measurement
        As `Measurement.checked` leaves it (plain floats and bools; NaN where missing) — the
        simulator's are built that way; a real machine's adapter builds them with ``checked``.

    Returns
    -------
    command : Command
    state : ControllerState
    info : TickInfo

    Nothing is caught here: on such a measurement no block raises, and a bug in a block
    propagates (the tests must see it).
    """
    dt = config.control_period_s
    now = state.tick * dt
    sensed, sensing_state = _sensing.step(config.sensing, state.sensing, measurement)
    q = sensed.q_rad
    lengths = sensed.length_m
    # one pose record for the estimator and the supervisor (tool pose, J, moment arms, gravity)
    q0, q1, q2 = q
    terms = config.estimator.pose_terms(q0, q1, q2) if (q0 - q0 == 0.0 and q1 - q1 == 0.0 and q2 - q2 == 0.0) else None

    # -- where the tool should be
    mode, s, pos_t, pos_from = state.mode, state.s, state.position_t_s, state.position_from_m
    hold = state.bucket_hold_m
    sp = state.setpoint
    if mode == "position":
        if pos_from[0] != pos_from[0]:
            pos_from = lengths
        travel = max(abs(a - b) for a, b in zip(config.start_lengths_m, pos_from)) if all(v == v for v in pos_from) else 0.0
        duration = max(travel / config.position_speed_mps, dt)
        pos_t += dt
        u, du = _smooth(pos_t / duration)
        l_ref = tuple(a + (b - a) * u for a, b in zip(pos_from, config.start_lengths_m))
        ld_ref = tuple((b - a) * du / duration for a, b in zip(pos_from, config.start_lengths_m))
        err = max(abs(r - v) for r, v in zip(config.start_lengths_m, lengths)) if all(v == v for v in lengths) else math.inf
        if u >= 1.0 and err <= config.position_tolerance_m:
            mode = "dig"
        phase = "position"
        tangent = 0.0
    else:
        rate = 0.0  # path speed scale of the progress made this tick
        # backing off (the envelope logic reversed the path): the bucket holds the stroke it had
        # when the back-off began; turning it back to the plan's angle against the face would
        # drive the cutting edge into the face
        backing = mode == "dig" and state.speed_scale < 0.0
        if backing:
            if hold != hold:
                hold = lengths[2]
        else:
            hold = math.nan
        if mode == "dig":
            # the path waits for a machine that lags behind it (stalled in hard soil, flow
            # limited): progress slows linearly between the two ram-error limits (a tick with a
            # ram length unknown is a safe stop, which commits no progress: see below)
            lag = 0.0
            l0, l1, l2 = lengths
            if sp is not None and l0 - l0 == 0.0 and l1 - l1 == 0.0 and l2 - l2 == 0.0:
                r0, r1, r2 = sp.ram_length_m
                e0, e1, e2 = abs(r0 - l0), abs(r1 - l1), abs(r2 - l2)
                if backing:  # the bucket is held off the path on purpose
                    e2 = 0.0
                lag = e0 if e0 >= e1 and e0 >= e2 else (e1 if e1 >= e2 else e2)
            e0, e1 = config.lag_slow_m, config.lag_stop_m
            pace = 1.0 if lag <= e0 else (0.0 if lag >= e1 else (e1 - lag) / (e1 - e0))
            rate = state.speed_scale * pace
            s = advance(config.plan, s, dt, state.depth_offset_m, rate)
            if s >= 1.0:
                mode, rate = "done", 0.0
        # the feed-forward ram rates are those of the progress actually made: a path held back by
        # the lag limit asks for no motion beyond what the feedback closes
        sp = sample(config.plan, s, state.depth_offset_m, rate, last=sp)
        l_ref = sp.ram_length_m
        ld_ref = sp.ram_rate_mps if mode == "dig" else (0.0, 0.0, 0.0)
        if backing and hold == hold:
            l_ref = (l_ref[0], l_ref[1], hold)
            ld_ref = (ld_ref[0], ld_ref[1], 0.0)
        phase = _phase(mode, sp)
        tangent = sp.tangent_rad

    # -- the bucket's contents from the cut so far, then the force estimate
    # (the bucket starts the dig empty: positioning cuts nothing on purpose)
    tool = (terms.x_m, terms.y_m) if terms is not None else _NAN2
    fill_state, contents_kg, bank_m3 = state.fill, math.nan, math.nan
    if mode != "position":
        xe = state.estimator.x  # the last tick's estimate: what the edge felt on its way here
        contents, fill_state = _fill.step(config.fill, state.fill, tool[0], tool[1], (xe[0], xe[1]))
        contents_kg, bank_m3 = contents.payload_kg, contents.bank_m3
    estimate, est_state = _estimator.step(
        config.estimator, state.estimator, sensed, q, tangent, phase in _CARRY_PHASES or mode == "done", terms,
        contents_kg, phase == "approach",
    )
    dof = estimate.nis_dof
    bound = _CHI2_999[dof if dof < 3 else 3] if dof > 0 else math.inf
    nis_high = state.nis_high + 1 if (estimate.nis == estimate.nis and estimate.nis > bound) else 0

    # -- servo, then the supervisor has the last word
    u_servo, servo_state = _servo.step(config.servo, state.servo, l_ref, ld_ref, lengths)
    # measured joint speeds for the supervisor: the estimator's joint observers (controller.motion)
    q_rates = est_state.motion.qd
    # a stroke sensor that disagrees with what the valves did (drift): the residual
    res_reasons, res_state = _residuals.step(
        config.residual, state.residual, state.valve_prev, sensed.stamp_s, lengths, sensed.p_cap_pa, sensed.p_rod_pa
    )
    reasons = sensed.reasons + res_reasons if res_reasons else sensed.reasons
    er = estimate.reason
    if er is not None and er.kind == "implausible":  # an IMU the observers refuse (an IMU fault)
        reasons = reasons + (er,)
    faults = _faults(reasons, nis_high, config) if reasons or nis_high >= config.nis_ticks else ()
    supervised, safety_state = _safety.step(
        config.safety, state.safety, u_servo, q, q_rates, lengths, tool, sensed.stamp_s, now, faults, terms
    )
    valves = supervised.valves
    # -- the envelope logic moves next tick's setpoint when the force leaves the band
    env_state, depth, speed, band, events = state.envelope, state.depth_offset_m, state.speed_scale, _NAN2, ()
    if config.envelope is not None:
        logic = config.envelope
        a, b, c = sensed.p_cap_pa
        p_cap = a if a >= b and a >= c else (b if b >= c else c)  # the highest sensed cap pressure
        # the threshold rule's signal is that pressure itself
        signal = p_cap if logic.on_cap_pressure else estimate.digging_force_n
        # while it backs off: where the bucket is along the path (a block is a stuck path with the bucket ahead)
        bucket_s = progress_at(config.plan, s, depth, tool[0], tool[1]) if state.envelope.side > 0 else math.nan
        decision, env_state = _envelope_logic.step(
            logic, state.envelope, s, signal, mode == "dig", phase in _CUT_PHASES, depth, speed, p_cap, bank_m3, bucket_s
        )
        depth, speed, events = decision.depth_offset_m, decision.speed_scale, decision.events
        band = _NAN2 if logic.on_cap_pressure else (decision.lo_n, decision.hi_n)
        if decision.timed_out:  # the path could not run back: on from where the bucket is, if ahead
            ahead = progress_at(config.plan, s, depth, tool[0], tool[1])
            if ahead > s:
                depth, env_state, why = _envelope_logic.follow(logic, env_state, s, ahead, depth)
                events, s = events + (why,), ahead
    if safety_state.stopped:
        # a safe stop commits nothing of the plan (module docstring)
        mode, s, pos_t, pos_from, sp = state.mode, state.s, state.position_t_s, state.position_from_m, state.setpoint
        servo_state = state.servo
        phase = _phase(mode, sp)
        env_state, depth, speed, hold = state.envelope, state.depth_offset_m, state.speed_scale, state.bucket_hold_m
    cmd = Command(state.tick, valves)
    new_state = _new(ControllerState, (
        state.tick + 1,
        mode,
        s,
        pos_t,
        pos_from,
        sp,
        sensing_state,
        est_state,
        servo_state,
        safety_state,
        nis_high,
        res_state,
        valves,
        depth,
        speed,
        env_state,
        hold,
        fill_state,
    ))
    info = _new(TickInfo, (
        state.tick,
        now,
        mode,
        phase,
        s,
        sp,
        l_ref,  # type: ignore[arg-type]
        lengths,
        q,
        estimate,
        u_servo,
        valves,
        reasons,
        supervised.reasons,
        faults,
        res_state.residual_mps,
        band,
        events,
        sensed.p_cap_pa,
        sensed.p_rod_pa,
        depth,
        speed,
    ))
    return cmd, new_state, info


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
        return self.state.mode == "done"

    @property
    def stopped(self) -> bool:
        return self.state.safety.latched


__all__ = [
    "ESTIMATOR_DIVERGED", "LENGTH_SENSOR", "PRESSURE_SENSOR", "Controller", "ControllerConfig", "ControllerState",
    "TickInfo", "controller_init", "step",
]
