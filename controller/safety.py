"""The safety supervisor: the last block before the valves.

`step` takes the servo's valve commands and returns what may go to the machine, with a
`Reason` for every intervention. Rules, in order:

1. safe stop (all valves 0), in this order of precedence: a fault in ``stop_faults`` (latched
   until `reset`); a stale measurement (stamp unchanged for more than ``watchdog_s``: the
   watchdog); a NaN/inf input. The watchdog is checked before the inputs, so a frozen
   measurement stream stops with the watchdog's reason even where the frozen samples have
   already been invalidated upstream;
2. stroke ends: a valve component driving a cylinder into its end margin, now or within
   ``lookahead_s`` at the commanded or the measured ram speed (see 4. for why the measured one),
   is zeroed; motion out of the margin is allowed;
3. joint speeds: all valves are scaled by one factor (the tool keeps its direction) so that the
   predicted joint speeds |q̇_i| = |u_i|·v_i / |dL_i/dq_i| (v_i the ram speed at full valve in
   the commanded direction) and the measured ones (where the command drives the same way) stay
   under the limits;
4. e-fence: where the tool point is at or beyond the floor (y ≤ floor) or a wall (x ≤ wall_min
   or x ≥ wall_max), or will be within ``lookahead_s`` at the commanded velocity J·q̇_pred or at
   the measured one J·q̇ (whichever gets there first; of each, only the joints' contributions
   J[:, i]·q̇_i that drive through the fence count, since one driving back out may stall), each
   valve whose own contribution drives the tool further through is zeroed; motion back out is
   allowed. The measured velocity counts
   because a closed valve does not stop the ram at once: the flow already on its way passes for
   the valve's transport delay T_d and then decays with its lag τ, so the tool travels
   ∫ v(t) dt = v·(T_d + τ) after the cut — 0.2 m at the drag's 1.1 m/s. `SafetyConfig.for_machine`
   sets ``lookahead_s`` to that T_d + τ.

Plain floats; nothing raises on plain-float inputs.
"""

from __future__ import annotations

import math
from math import isfinite
from dataclasses import dataclass
from typing import NamedTuple

from kinematics.fused import PoseTerms
from kinematics.geometry import fk_jac, moment_arm_linkage
from kinematics.machine import CYLINDER_NAMES, Linkage, Machine

from .servo import cylinder_models
from .types import Reason, record

NAMES = CYLINDER_NAMES
Triple = tuple[float, float, float]

# `SafetyConfig.for_machine`: joint-speed limits as a fraction of the largest joint speed the
# hydraulics can produce, stroke margins as a fraction of the stroke, and the number of poses
# per joint range searched for the shortest moment arm.
JOINT_SPEED_FRAC = 1.0 / 3.0
STROKE_MARGIN_FRAC = 0.015
_JOINT_RANGE_SAMPLES = 181


@dataclass(frozen=True, slots=True)
class SafetyConfig:
    """Supervisor limits (SI). Build with `SafetyConfig.for_machine`.

    Parameters
    ----------
    linkage : Linkage
        The machine's linkage constants (for dL/dq and the Jacobian).
    length_min_m, length_max_m : tuple of 3 float
        Stroke ends of the cylinders, m.
    stroke_margin_m : tuple of 3 float
        No motion further into the last this-many metres of stroke.
    valve_speed_mps : tuple of 3 float
        Ram speed at full valve extending, m/s: for the joint-speed prediction. The plain
        constructor's defaults here and below are round figures for exercising the rules;
        a machine's limits come from `for_machine`, which derives every machine-dependent field.
    joint_speed_max_radps : tuple of 3 float
        Joint-speed limits, rad/s.
    floor_y_m : float
        Virtual floor for the tool point, m (−inf disables).
    wall_x_min_m, wall_x_max_m : float
        Virtual walls for the tool point, m (∓inf disable); the min wall protects the cab.
    lookahead_s : float
        The e-fence acts this long before the predicted crossing, s.
    watchdog_s : float
        Safe stop when the measurement stamp has not changed for longer than this, s.
    stop_faults : tuple of str
        Fault names that force a latched safe stop.
    valve_speed_retract_mps : tuple of 3 float or None
        Ram speed at full valve retracting, m/s; None: ``valve_speed_mps`` both ways.
    """

    linkage: Linkage
    length_min_m: Triple
    length_max_m: Triple
    stroke_margin_m: Triple = (0.02, 0.02, 0.02)
    valve_speed_mps: Triple = (0.3, 0.9, 0.6)
    joint_speed_max_radps: Triple = (0.5, 0.8, 1.5)
    floor_y_m: float = -math.inf
    wall_x_min_m: float = -math.inf
    wall_x_max_m: float = math.inf
    lookahead_s: float = 0.1
    watchdog_s: float = 0.05
    stop_faults: tuple[str, ...] = ("pressure_sensor", "length_sensor", "estimator_diverged", "operator_stop")
    valve_speed_retract_mps: Triple | None = None

    def __post_init__(self) -> None:
        if self.valve_speed_retract_mps is None:
            object.__setattr__(self, "valve_speed_retract_mps", self.valve_speed_mps)
        for f in ("stroke_margin_m", "valve_speed_mps", "valve_speed_retract_mps", "joint_speed_max_radps"):
            v = getattr(self, f)
            if len(v) != 3 or not all(math.isfinite(x) and x >= 0.0 for x in v):
                raise ValueError(f"{f}: expected 3 finite values >= 0, got {v!r}")
        for f in ("lookahead_s", "watchdog_s"):
            v = getattr(self, f)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{f}: must be a finite number >= 0, got {v!r}")
        for f in ("floor_y_m", "wall_x_min_m", "wall_x_max_m"):
            if getattr(self, f) != getattr(self, f):
                raise ValueError(f"{f}: must not be NaN")
        if not self.wall_x_min_m < self.wall_x_max_m:
            raise ValueError(f"wall_x_max_m: must be > wall_x_min_m ({self.wall_x_min_m}), got {self.wall_x_max_m}")

    @classmethod
    def for_machine(
        cls,
        m: Machine,
        *,
        joint_speed_frac: float = JOINT_SPEED_FRAC,
        stroke_margin_frac: float = STROKE_MARGIN_FRAC,
        **kw,
    ) -> SafetyConfig:
        """Limits derived from machine ``m`` (any field given by keyword wins).

        * stroke ends from the cylinders; ``stroke_margin_m`` = ``stroke_margin_frac`` × stroke;
        * ``valve_speed_mps`` / ``valve_speed_retract_mps``: v = Q / A_cap and Q / A_rod with the
          servo's nominal flows Q (`controller.servo.nominal_flows`);
        * ``joint_speed_max_radps``: ``joint_speed_frac`` × the largest joint speed the
          machine's hydraulics can produce, max over the joint range of v / |dL_i/dq_i| (the
          faster direction, at the shortest moment arm);
        * ``lookahead_s``: the valves' stopping time T_d + τ (transport delay plus lag of the
          servo's valve models, the slowest cylinder): the distance a tool still travels after its
          valves close is its speed times that.

        The fractions are chosen so that the 20-t default keeps (within 15–20 %) the limits it
        was tuned with, 20 mm margins and (0.5, 0.8, 1.5) rad/s (`tests/test_safety.py`); a small
        machine, whose joints turn faster for the same ram speeds, gets limits in proportion.
        The valve speeds are per direction: one value per cylinder would mix an extending
        speed with a retracting one.

        Raises
        ------
        ValueError
            If a fraction is not a finite number > 0 (named), or a derived field is invalid.
        """
        for name, v in (("joint_speed_frac", joint_speed_frac), ("stroke_margin_frac", stroke_margin_frac)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name}: must be a finite number > 0, got {v!r}")
        models = cylinder_models(m)
        v_ext = tuple(c.v_max_extend_mps for c in models)
        v_ret = tuple(c.v_max_retract_mps for c in models)
        qd_max = []
        for i in range(3):
            lo, hi = m.q_min[i], m.q_max[i]
            n = _JOINT_RANGE_SAMPLES
            arm = min(abs(moment_arm_linkage(m.linkage, i, lo + (hi - lo) * k / (n - 1))) for k in range(n))
            if not arm > 0.0:
                raise ValueError(f"joint_speed_max_radps: the {NAMES[i]} moment arm vanishes in its joint range; give the limits")
            qd_max.append(max(v_ext[i], v_ret[i]) / arm)
        kw.setdefault("stroke_margin_m", tuple(stroke_margin_frac * c.stroke_m for c in m.cylinders))
        kw.setdefault("valve_speed_mps", v_ext)
        kw.setdefault("valve_speed_retract_mps", v_ret)
        kw.setdefault("joint_speed_max_radps", tuple(joint_speed_frac * x for x in qd_max))
        kw.setdefault("lookahead_s", max(c.delay_s + c.lag_s for c in models))
        return cls(
            m.linkage,
            tuple(c.length_min_m for c in m.cylinders),  # type: ignore[arg-type]
            tuple(c.length_max_m for c in m.cylinders),  # type: ignore[arg-type]
            **kw,
        )


class SafetyState(NamedTuple):
    """Latch, its reasons, the watchdog's last stamp and when it last changed, and whether the
    last supervised command was a safe stop (``stopped``: latched or not; the dig's progress
    waits while it is)."""

    latched: bool = False
    latch_reasons: tuple[str, ...] = ()
    last_stamp_s: float = math.nan
    fresh_at_s: float = math.nan
    stopped: bool = False


def init(config: SafetyConfig) -> SafetyState:
    """Nothing latched, no stamp seen yet (``config`` for the shape every block shares)."""
    return SafetyState()


def reset(state: SafetyState) -> SafetyState:
    """Clear the latch (operator acknowledgement); the watchdog memory is kept."""
    return SafetyState(False, (), state.last_stamp_s, state.fresh_at_s, False)


_STOP: Triple = (0.0, 0.0, 0.0)
_INVALID = Reason("safe stop", "invalid_input", "", "safe stop: NaN or infinite input")
_CLIPPED = Reason("supervisor", "clipped", "", "valve command clipped to [-1, 1]")


class Supervised(NamedTuple):
    """The supervisor's output: the valve commands that may go to the machine, in [−1, 1]
    (boom, stick, bucket), and one `Reason` per intervention (empty when the command passed
    unchanged)."""

    valves: Triple
    reasons: tuple[Reason, ...]


def step(
    config: SafetyConfig,
    state: SafetyState,
    command_valves: Triple,
    q: Triple,
    q_rates: Triple,
    ram_lengths: Triple,
    tool_xy: tuple[float, float],
    stamp_s: float,
    now_s: float,
    faults: tuple[str, ...] = (),
    terms: PoseTerms | None = None,
) -> tuple[Supervised, SafetyState]:
    """Supervise one tick's valve commands (see the module docstring).

    Parameters
    ----------
    config : SafetyConfig
    state : SafetyState
        From `init` or the previous step.
    command_valves : tuple of 3 float
        The servo's valve commands (any real values).
    q : tuple of 3 float
        Measured joint angles, rad.
    q_rates : tuple of 3 float
        Measured joint speeds, rad/s.
    ram_lengths : tuple of 3 float
        Measured ram lengths, m.
    tool_xy : tuple of 2 float
        Tool point, m.
    stamp_s : float
        Stamp of the measurement, s (the watchdog's input).
    now_s : float
        Controller time, s.
    faults : tuple of str
        Fault kinds raised this tick; those in ``stop_faults`` latch a safe stop.
    terms : PoseTerms, optional
        The tick's pose record at ``q`` (moment arms and Jacobian are read from it) if the
        caller has one; computed here otherwise.

    Returns
    -------
    out : Supervised
        Valve commands and the reasons for each intervention.
    state : SafetyState

    Never raises on plain-float inputs: NaN or ±inf anywhere is a safe stop with its reason.
    """
    out, st = _latch_and_watchdog(config, state, stamp_s, now_s, faults)
    if out is not None:
        return out, st
    # --- invalid inputs: the sum is NaN or ±inf if any term is (t − t is then NaN); the inputs
    # are lengths, angles, rates, valve fractions and times, so a finite sum cannot overflow —
    # a term near 1e308 is garbage and counts as not finite, which stops the machine too
    u0, u1, u2 = command_valves
    q0, q1, q2 = q
    w0, w1, w2 = q_rates
    l0, l1, l2 = ram_lengths
    x, y = tool_xy
    t = u0 + u1 + u2 + q0 + q1 + q2 + w0 + w1 + w2 + l0 + l1 + l2 + x + y + stamp_s + now_s
    if not isfinite(t):
        return Supervised(_STOP, (_INVALID,)), SafetyState(st.latched, st.latch_reasons, st.last_stamp_s, st.fresh_at_s, True)
    reasons: list[Reason] = []
    # clipped to [−1, 1] (written out: a third of the cost of min/max calls on the tick path)
    v = [-1.0 if u0 < -1.0 else (1.0 if u0 > 1.0 else u0),
         -1.0 if u1 < -1.0 else (1.0 if u1 > 1.0 else u1),
         -1.0 if u2 < -1.0 else (1.0 if u2 > 1.0 else u2)]
    if v[0] != u0 or v[1] != u1 or v[2] != u2:
        reasons.append(_CLIPPED)
    if terms is None:
        lk = config.linkage
        arms = (moment_arm_linkage(lk, 0, q0), moment_arm_linkage(lk, 1, q1), moment_arm_linkage(lk, 2, q2))
        jac = fk_jac(lk, q0, q1, q2)[3:]
    else:
        arms = (terms.arm1_m, terms.arm2_m, terms.arm3_m)
        jac = (terms.j00, terms.j01, terms.j02, terms.j10, terms.j11, terms.j12)
    _stroke_ends(config, v, arms, q_rates, ram_lengths, reasons)
    v, qd_pred = _joint_speeds(config, v, arms, q_rates, reasons)
    _e_fence(config, v, qd_pred, jac, q_rates, x, y, reasons)
    return record(Supervised, ((v[0], v[1], v[2]), tuple(reasons) if reasons else ())), st


def _latch_and_watchdog(config: SafetyConfig, state: SafetyState, stamp_s: float, now_s: float,
                        faults: tuple[str, ...]) -> tuple[Supervised | None, SafetyState]:
    """The watchdog's memory and the latch: a safe stop (latched fault or stale measurement) and
    its state, or None and the state to carry on with (not stopped)."""
    last, fresh = state.last_stamp_s, state.fresh_at_s
    if stamp_s == stamp_s and stamp_s != last and now_s == now_s:
        last, fresh = stamp_s, now_s
    latched, latch_reasons = state.latched, state.latch_reasons
    if faults:
        new = tuple(f for f in faults if f in config.stop_faults and f not in latch_reasons)
        if new:
            latched = True
            latch_reasons = latch_reasons + new
    if latched:
        which = ", ".join(latch_reasons)
        stop = SafetyState(latched, latch_reasons, last, fresh, True)
        return Supervised(_STOP, (Reason("safe stop (latched)", "fault", which, f"safe stop (latched): fault {which}"),)), stop
    if fresh != fresh or now_s - fresh > config.watchdog_s:
        age = math.inf if fresh != fresh else now_s - fresh
        detail = f"no fresh measurement for {age * 1e3:.1f} ms > {config.watchdog_s * 1e3:.1f} ms"
        return Supervised(_STOP, (Reason("safe stop", "watchdog", detail),)), SafetyState(latched, latch_reasons, last, fresh, True)
    return None, record(SafetyState, (latched, latch_reasons, last, fresh, False))


def _stroke_ends(config: SafetyConfig, v: list[float], arms: Triple, q_rates: Triple, ram_lengths: Triple,
                 reasons: list[Reason]) -> None:
    """Zero in ``v`` each valve whose ram would come within its margin of a stroke end within the
    look-ahead, at the commanded (u·v_max) or the measured (dL/dq·q̇) ram speed, whichever is
    nearer the end; one reason each, appended to ``reasons``."""
    la = config.lookahead_s
    v_ext, v_ret = config.valve_speed_mps, config.valve_speed_retract_mps
    lmin, lmax, margin = config.length_min_m, config.length_max_m, config.stroke_margin_m
    for i in range(3):
        vi = v[i]
        if vi == 0.0:
            continue
        ld = arms[i] * q_rates[i]
        if vi > 0.0:
            hi = lmax[i] - ram_lengths[i]
            cmd = vi * v_ext[i]
            if hi - la * (ld if ld > cmd else cmd) <= margin[i]:
                reasons.append(Reason(NAMES[i], "stroke_end_margin", f"{hi * 1e3:.1f} mm to length_max",
                                      f"{NAMES[i]}: stroke end margin ({hi * 1e3:.1f} mm to length_max)"))
                v[i] = 0.0
        else:
            lo = ram_lengths[i] - lmin[i]
            cmd = vi * v_ret[i]
            if lo + la * (ld if ld < cmd else cmd) <= margin[i]:
                reasons.append(Reason(NAMES[i], "stroke_end_margin", f"{lo * 1e3:.1f} mm to length_min",
                                      f"{NAMES[i]}: stroke end margin ({lo * 1e3:.1f} mm to length_min)"))
                v[i] = 0.0


def _joint_speeds(config: SafetyConfig, v: list[float], arms: Triple, q_rates: Triple,
                  reasons: list[Reason]) -> tuple[list[float], list[float]]:
    """The valves scaled together so that no joint exceeds its speed limit — predicted from the
    command, and measured where the command drives that way — and the predicted joint speeds,
    rad/s; a reason appended if they were scaled."""
    v_ext, v_ret = config.valve_speed_mps, config.valve_speed_retract_mps
    qd_pred = [0.0, 0.0, 0.0]
    factor, worst = 1.0, -1
    qd_lim = config.joint_speed_max_radps
    for i in range(3):
        vi = v[i]
        if vi == 0.0:
            continue  # predicts no speed, and the measured one counts only where a valve drives
        arm = arms[i]
        pred = vi * (v_ext[i] if vi >= 0.0 else v_ret[i]) / arm if arm == arm and arm != 0.0 else 0.0
        qd_pred[i] = pred
        speed = -pred if pred < 0.0 else pred
        wi = q_rates[i]
        if wi * pred > 0.0:
            wa = -wi if wi < 0.0 else wi
            if wa > speed:
                speed = wa
        lim = qd_lim[i]
        if speed > lim:
            f = lim / speed
            if f < factor:
                factor, worst = f, i
    if factor < 1.0:
        lim = qd_lim[worst]
        reasons.append(Reason(
            NAMES[worst], "joint_speed_limit", f"{lim:.3f} rad/s",
            f"{NAMES[worst]}: joint speed limit ({lim:.3f} rad/s), commands scaled by {factor:.3f}",
        ))
        v = [v[0] * factor, v[1] * factor, v[2] * factor]
        qd_pred = [qd_pred[0] * factor, qd_pred[1] * factor, qd_pred[2] * factor]
    return v, qd_pred


def _e_fence(config: SafetyConfig, v: list[float], qd_pred: list[float], jac: tuple[float, ...], q_rates: Triple,
             x: float, y: float, reasons: list[Reason]) -> None:
    """Zero in ``v`` each valve whose joint drives the tool through a fence (floor, walls) within
    the look-ahead; one reason each, appended to ``reasons``. ``jac``: the Jacobian's position
    rows (j00, j01, j02, j10, j11, j12)."""
    la = config.lookahead_s
    j00, j01, j02, j10, j11, j12 = jac
    w0, w1, w2 = q_rates
    # the tool velocity contribution of each joint, J[:, i]·q̇_i (Hemami eq. 8)
    p0, p1, p2 = qd_pred
    xd = (j00 * p0, j01 * p1, j02 * p2)
    yd = (j10 * p0, j11 * p1, j12 * p2)
    # the measured contributions J[:, i]·q̇_i: where the tool goes anyway while the valves close
    xm = (j00 * w0, j01 * w1, j02 * w2)
    ym = (j10 * w0, j11 * w1, j12 * w2)
    # Towards each fence only the contributions that drive through it count: one that drives
    # back out may stop at any moment (a bucket stalling in the soil), and the others then
    # carry the tool on at their own speed.
    x_lo = _through(xd, xm, -1.0)
    x_hi = _through(xd, xm, 1.0)
    floor_hit = y + la * _through(yd, ym, -1.0) <= config.floor_y_m
    wall_min_hit = x + la * x_lo <= config.wall_x_min_m
    wall_max_hit = x + la * x_hi >= config.wall_x_max_m
    if not (floor_hit or wall_min_hit or wall_max_hit):
        return
    # (crossed within the look-ahead, kind, its words, where, velocity components, outward sign)
    fences = (
        (floor_hit, "e_fence_floor", "e-fence floor", f"y = {y:.3f} m, floor {config.floor_y_m:.3f} m", yd, -1.0),
        (wall_min_hit, "e_fence_wall", "e-fence wall", f"x = {x:.3f} m, wall {config.wall_x_min_m:.3f} m", xd, -1.0),
        (wall_max_hit, "e_fence_wall", "e-fence wall", f"x = {x:.3f} m, wall {config.wall_x_max_m:.3f} m", xd, 1.0),
    )
    for hit, kind, words, where, comp, sign in fences:
        if not hit:
            continue
        for i in range(3):
            if v[i] != 0.0 and comp[i] * sign > 0.0:
                reasons.append(Reason(NAMES[i], kind, where, f"{NAMES[i]}: {words} ({where}): motion through it stopped"))
                v[i] = 0.0

def _through(cmd: tuple[float, float, float], meas: tuple[float, float, float], sign: float) -> float:
    """The tool speed towards a fence (``sign`` −1: towards lower x or y, +1: higher) that the
    joints driving that way give, commanded or measured, whichever is faster that way."""
    c = m = 0.0
    for i in range(3):
        if cmd[i] * sign > 0.0:
            c += cmd[i]
        if meas[i] * sign > 0.0:
            m += meas[i]
    return c if c * sign > m * sign else m


__all__ = ["JOINT_SPEED_FRAC", "NAMES", "STROKE_MARGIN_FRAC", "SafetyConfig", "SafetyState", "Supervised", "init", "reset", "step"]
