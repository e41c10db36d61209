"""The tick's mode and path block: where the tool should be this tick.

``step(config, state, lengths, depth_offset_m, speed_scale) -> (PathOutput, PathState)``, in
the shape of the other blocks (`controller.loop` composes them).

Modes: ``position`` brings the machine from wherever it stands to the start of the dig plan
with a smooth ramp in ram-length space (a raised cosine at limited ram speed), and switches to
``dig`` once the ramp has ended and every ram is within ``position_tolerance_m`` of the start;
``dig`` advances the path progress s at the plan's speed times the envelope logic's speed
scale (`controller.trajectory.advance`); ``done`` holds the end pose.

Path progress waits for the machine: when the largest ram-length tracking error exceeds
``lag_slow_m`` the progress rate falls linearly, to zero at ``lag_stop_m``, so the setpoint
never runs away from a bucket stalled in hard soil. The feed-forward ram rates are those of the
progress actually made: a path held back by the lag limit asks for no motion beyond what the
feedback closes.

Backing off (a negative speed scale: the envelope logic runs the path backwards): the bucket
holds the stroke it had when the back-off began, since turning it back to the plan's angle
against the face would drive the cutting edge into the face, and the lag limit leaves the bucket
out (it is off the path on purpose).

With a ``reference`` (a `Reference`: ram lengths and rates against time, the free-motion
excitation of `digloop.excitation`) the block follows it instead of the plan, from the first tick
and without positioning: mode and phase ``excite``, s the fraction of its duration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol

from .trajectory import DigPlan, Setpoint, advance, sample
from .types import finite3, record

Triple = tuple[float, float, float]

_NAN3: Triple = (math.nan, math.nan, math.nan)
_ZERO3: Triple = (0.0, 0.0, 0.0)


class Reference(Protocol):
    """Ram-length references against time, followed instead of a dig plan."""

    duration_s: float

    def reference(self, t_s: float) -> tuple[Triple, Triple]:
        """Ram lengths L, m, and their rates L̇, m/s, at ``t_s``."""


@dataclass(frozen=True, slots=True)
class PathConfig:
    """The path block's part of `controller.loop.ControllerConfig` (built there from its fields).

    Attributes
    ----------
    plan : DigPlan
    control_period_s : float
    start_lengths_m : tuple of float
        Ram lengths at the plan's start (s = 0), m.
    position_speed_mps : float
        Ram speed of the positioning ramp, m/s.
    position_tolerance_m : float
        Ram-length error that ends positioning, m.
    lag_slow_m, lag_stop_m : float
        Ram-length tracking errors at which path progress starts to slow, and waits, m.
    reference : Reference or None
        Followed instead of the plan (module docstring); None digs the plan.
    """

    plan: DigPlan
    control_period_s: float
    start_lengths_m: Triple
    position_speed_mps: float
    position_tolerance_m: float
    lag_slow_m: float
    lag_stop_m: float
    reference: Reference | None = None


class PathState(NamedTuple):
    """What the path block hands to the next tick."""

    mode: str = "position"  # "position", "dig", "done"; "excite" following a reference
    s: float = 0.0  # path progress
    position_t_s: float = 0.0  # time spent positioning
    position_from_m: Triple = _NAN3  # ram lengths where positioning started (NaN before the first tick)
    setpoint: Setpoint | None = None
    bucket_hold_m: float = math.nan  # the bucket stroke held while backing off (NaN: not backing off)


class PathOutput(NamedTuple):
    """The references for this tick."""

    phase: str  # the mode, or the plan's phase while digging
    ram_length_m: Triple  # the servo's reference
    ram_rate_mps: Triple  # its feed-forward rate
    tangent_rad: float  # the path's direction at the setpoint (0 while positioning)


def init() -> PathState:
    return PathState()


def phase_of(mode: str, sp: Setpoint | None) -> str:
    """The phase a tick reports: the mode, or the plan's phase while digging."""
    if mode == "dig" and sp is not None:
        return sp.phase
    return mode


def _smooth(u: float) -> tuple[float, float]:
    """Raised-cosine ramp 0 → 1 over u ∈ [0, 1] and its derivative."""
    if u >= 1.0:
        return 1.0, 0.0
    if u <= 0.0:
        return 0.0, 0.0
    return 0.5 - 0.5 * math.cos(math.pi * u), 0.5 * math.pi * math.sin(math.pi * u)


def step(config: PathConfig, state: PathState, lengths: Triple, depth_offset_m: float,
         speed_scale: float, now_s: float) -> tuple[PathOutput, PathState]:
    """One tick of the mode and path (the module docstring): ``lengths`` are the measured ram
    lengths (NaN where unknown), ``depth_offset_m`` and ``speed_scale`` the envelope logic's
    setpoint modifiers from the last tick, ``now_s`` the tick's time (a reference's clock)."""
    if config.reference is not None:
        return _reference(config.reference, state, now_s)
    if state.mode == "position":
        return _position(config, state, lengths)
    return _follow(config, state, lengths, depth_offset_m, speed_scale)


def _reference(ref: Reference, state: PathState, now_s: float) -> tuple[PathOutput, PathState]:
    """The reference's ram lengths and rates at ``now_s``."""
    l_ref, ld_ref = ref.reference(now_s)
    return record(PathOutput, ("excite", l_ref, ld_ref, 0.0)), state._replace(mode="excite", s=now_s / ref.duration_s)


def _position(config: PathConfig, state: PathState, lengths: Triple) -> tuple[PathOutput, PathState]:
    """The positioning ramp from where the rams stood at its first tick to the plan's start."""
    dt, start = config.control_period_s, config.start_lengths_m
    pos_from = state.position_from_m
    if pos_from[0] != pos_from[0]:
        pos_from = lengths
    travel = max(abs(a - b) for a, b in zip(start, pos_from)) if all(v == v for v in pos_from) else 0.0
    duration = max(travel / config.position_speed_mps, dt)
    pos_t = state.position_t_s + dt
    u, du = _smooth(pos_t / duration)
    l_ref = tuple(a + (b - a) * u for a, b in zip(pos_from, start))
    ld_ref = tuple((b - a) * du / duration for a, b in zip(pos_from, start))
    err = max(abs(r - v) for r, v in zip(start, lengths)) if all(v == v for v in lengths) else math.inf
    mode = "dig" if u >= 1.0 and err <= config.position_tolerance_m else "position"
    out = PathOutput("position", l_ref, ld_ref, 0.0)  # type: ignore[arg-type]
    return out, state._replace(mode=mode, position_t_s=pos_t, position_from_m=pos_from)


def _pace(config: PathConfig, sp: Setpoint | None, lengths: Triple, backing: bool) -> float:
    """The lag limit: 1 on track, falling linearly from ``lag_slow_m`` to 0 at ``lag_stop_m`` of
    the largest ram-length error (the bucket's left out while backing off). A tick with a ram
    length unknown is a safe stop, which commits no progress (`controller.loop`)."""
    lag = 0.0
    l0, l1, l2 = lengths
    if sp is not None and finite3(l0, l1, l2):
        r0, r1, r2 = sp.ram_length_m
        e0, e1, e2 = abs(r0 - l0), abs(r1 - l1), abs(r2 - l2)
        if backing:  # the bucket is held off the path on purpose
            e2 = 0.0
        lag = e0 if e0 >= e1 and e0 >= e2 else (e1 if e1 >= e2 else e2)
    e0, e1 = config.lag_slow_m, config.lag_stop_m
    return 1.0 if lag <= e0 else (0.0 if lag >= e1 else (e1 - lag) / (e1 - e0))


def _follow(config: PathConfig, state: PathState, lengths: Triple, depth: float,
            speed: float) -> tuple[PathOutput, PathState]:
    """Dig (progress at the plan's pace, or backwards while backing off) or hold the end."""
    mode, s, sp, hold = state.mode, state.s, state.setpoint, state.bucket_hold_m
    rate = 0.0  # path speed scale of the progress made this tick
    backing = mode == "dig" and speed < 0.0
    if not backing:
        hold = math.nan
    elif hold != hold:
        hold = lengths[2]
    if mode == "dig":
        rate = speed * _pace(config, sp, lengths, backing)
        s = advance(config.plan, s, config.control_period_s, depth, rate)
        if s >= 1.0:
            mode, rate = "done", 0.0
    sp = sample(config.plan, s, depth, rate, last=sp)
    l_ref = sp.ram_length_m
    ld_ref = sp.ram_rate_mps if mode == "dig" else _ZERO3
    if backing and hold == hold:
        l_ref = (l_ref[0], l_ref[1], hold)
        ld_ref = (ld_ref[0], ld_ref[1], 0.0)
    out = record(PathOutput, (phase_of(mode, sp), l_ref, ld_ref, sp.tangent_rad))
    return out, record(PathState, (
        mode,  # mode
        s,  # s
        state.position_t_s,  # position_t_s
        state.position_from_m,  # position_from_m
        sp,  # setpoint
        hold,  # bucket_hold_m
    ))


__all__ = ["PathConfig", "PathOutput", "PathState", "Reference", "init", "phase_of", "step"]
