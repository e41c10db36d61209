"""Envelope logic: adjust the dig when the estimated digging force leaves the learned band.

Hemami, Seward & Quayle (1999, §6): for a given bucket, trajectory and soil each point of the
path has a maximum and a minimum normal excavation force; above the band the bucket is about
to stick (more effort only loads the machine), below it the bucket moves without loading.
Measure the force and readjust the motion whenever it leaves the band. Here, per tick of the
dig mode, with the band of `envelope.Envelope` at the current position (path progress s, or
the sample number for a sample-indexed envelope):

* **above**: P > hi + margin for ``persist_ticks`` ticks in a row — raise the cut (the plan's
  depth offset falls at ``depth_rate_mps``) and slow down (the path speed scale falls at
  ``speed_rate_per_s`` to ``speed_scale_min``), until P is back under hi;
* **below**: P < lo − margin for ``persist_ticks`` ticks — deepen (the offset rises at
  ``depth_rate_mps``) until P is back over lo;
* **inside**: the offset is held where the last adjustment left it (the ground it found is
  still there), and the speed scale recovers towards 1 at ``speed_rate_per_s``.

margin = ``margin_frac`` × the band's width at that point + ``margin_n``; the band edges
themselves are the release thresholds, so an adjustment does not chatter on the edge
(hysteresis). The offset stays within [−``raise_max_m``, ``deepen_max_m``], the range the plan
validated as reachable (`controller.trajectory.DigPlan`). Each entry into
an adjustment is an event, a `Reason` (``where`` = ``"envelope"``, ``kind`` = ``"above"`` /
``"below"``), and so is each release (``"inside"``). The supervisor still has the last word:
the logic only moves the setpoint.

One block of the tick, in the shape of the others: ``init(config) -> state``,
``step(config, state, s, p_n, digging, depth_offset_m, speed_scale) -> (EnvelopeDecision,
state)``; plain floats, O(1). The setpoint modifiers themselves are the tick's state
(`ControllerState.depth_offset_m`, ``speed_scale``): the logic takes them in and hands back the
next ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

from envelope import BandLookup, Envelope

from ._checks import positive
from .types import Reason

_new = tuple.__new__


@dataclass(frozen=True, slots=True)
class EnvelopeLogicConfig:
    """How the dig reacts to the band (frozen; built once). Build with `for_envelope`.

    Parameters
    ----------
    band : envelope.BandLookup
        The band of the digging force P (lower, upper), N.
    index : str
        ``"progress"`` or ``"sample"`` (how ``band`` is indexed).
    n_ref : float
        Samples that map to position 1 for a sample-indexed band.
    control_period_s : float
        Δt between `step` calls, s.
    raise_max_m, deepen_max_m : float
        How far the cut may be raised (a negative depth offset) and deepened, m (the plan's
        ``raise_max_m`` and ``deepen_max_m``).
    margin_frac : float
        Margin beyond a band edge that starts an adjustment, as a fraction of the band's width.
    margin_n : float
        Absolute part of the margin, N (the estimate's noise).
    persist_ticks : int
        Consecutive ticks beyond the margin before an adjustment starts.
    depth_rate_mps : float
        Rate at which the depth offset moves during an adjustment, m/s.
    speed_rate_per_s : float
        Rate at which the speed scale falls (above) or recovers (otherwise), 1/s.
    speed_scale_min : float
        Lowest speed scale, in (0, 1].
    """

    band: BandLookup
    index: str
    n_ref: float
    control_period_s: float
    raise_max_m: float
    deepen_max_m: float
    margin_frac: float = 0.1
    margin_n: float = 5e3
    persist_ticks: int = 5
    depth_rate_mps: float = 0.1
    speed_rate_per_s: float = 0.5
    speed_scale_min: float = 0.5
    # derived once: the per-tick steps
    _depth_step: float = field(init=False, repr=False, compare=False, default=0.0)
    _speed_step: float = field(init=False, repr=False, compare=False, default=0.0)

    def __post_init__(self) -> None:
        if self.index not in ("progress", "sample"):
            raise ValueError(f"index: must be 'progress' or 'sample', got {self.index!r}")
        for name in ("n_ref", "control_period_s", "depth_rate_mps", "speed_rate_per_s"):
            positive(name, getattr(self, name))
        for name in ("raise_max_m", "deepen_max_m", "margin_frac", "margin_n"):
            positive(name, getattr(self, name), strict=False)
        if not 0.0 < self.speed_scale_min <= 1.0:
            raise ValueError(f"speed_scale_min: must be in (0, 1], got {self.speed_scale_min!r}")
        if isinstance(self.persist_ticks, bool) or not isinstance(self.persist_ticks, int) or self.persist_ticks < 1:
            raise ValueError(f"persist_ticks: must be an integer ≥ 1, got {self.persist_ticks!r}")
        object.__setattr__(self, "_depth_step", self.depth_rate_mps * self.control_period_s)
        object.__setattr__(self, "_speed_step", self.speed_rate_per_s * self.control_period_s)

    @classmethod
    def for_envelope(
        cls, env: Envelope, control_period_s: float, raise_max_m: float, deepen_max_m: float,
        lo: str = "min", hi: str = "max", **kw: float,
    ) -> EnvelopeLogicConfig:
        """The logic for envelope ``env``: its P band between statistics ``lo`` and ``hi``.

        Parameters
        ----------
        env : envelope.Envelope
        control_period_s : float
            The tick's period, s.
        raise_max_m, deepen_max_m : float
            The plan's adjustment range, m (`controller.trajectory.DigPlan`).
        lo, hi : str
            The band's edges: Hemami's min and max by default, or quantiles (``"q0.05"`` …,
            `envelope.Envelope.lookup`).
        **kw
            Any other field.
        """
        return cls(env.lookup("P", lo, hi), env.index, env.n_ref, control_period_s, raise_max_m, deepen_max_m, **kw)


class EnvelopeLogicState(NamedTuple):
    """The adjustment in progress (``side``: +1 above, −1 below, 0 none), the ticks the force
    has been beyond the margin on ``pending`` side, and the dig ticks seen (the sample number
    of a sample-indexed band)."""

    side: int = 0
    pending: int = 0
    beyond: int = 0
    ticks: int = 0


class EnvelopeDecision(NamedTuple):
    """What the logic decided this tick: the setpoint modifiers for the next tick, the band at
    the current position (N; NaN outside the dig), and the events (`Reason`)."""

    depth_offset_m: float
    speed_scale: float
    lo_n: float
    hi_n: float
    events: tuple[Reason, ...]


_NONE = EnvelopeLogicState()


def init(config: EnvelopeLogicConfig) -> EnvelopeLogicState:
    """No adjustment, the nominal plan (``config`` for the shape every block shares)."""
    return _NONE


def step(
    config: EnvelopeLogicConfig, state: EnvelopeLogicState, s: float, p_n: float, digging: bool,
    depth_offset_m: float = 0.0, speed_scale: float = 1.0,
) -> tuple[EnvelopeDecision, EnvelopeLogicState]:
    """One tick of the envelope logic (see the module docstring).

    Parameters
    ----------
    config : EnvelopeLogicConfig
    state : EnvelopeLogicState
        From `init` or the previous step.
    s : float
        Path progress of this tick.
    p_n : float
        The estimated digging force P, N (NaN: unknown, no decision).
    digging : bool
        True in the dig mode; otherwise the state is kept and nothing is decided.
    depth_offset_m, speed_scale : float
        The plan's depth offset (m) and speed scale this tick.

    Returns
    -------
    decision : EnvelopeDecision
    state : EnvelopeLogicState
    """
    if not digging:
        return _new(EnvelopeDecision, (depth_offset_m, speed_scale, math.nan, math.nan, ())), state
    ticks = state.ticks + 1
    if config.index == "progress":
        x = s
    else:
        x = state.ticks / config.n_ref
        x = 1.0 if x > 1.0 else x
    lo, hi = config.band.at(x)
    side, pending, beyond = state.side, state.pending, state.beyond
    events: tuple[Reason, ...] = ()
    if p_n == p_n and lo == lo:
        margin = config.margin_frac * (hi - lo) + config.margin_n
        # which side of the band, beyond the margin, this tick is on
        out = 1 if p_n > hi + margin else (-1 if p_n < lo - margin else 0)
        if side != 0 and ((side > 0 and p_n <= hi) or (side < 0 and p_n >= lo)):
            events = (Reason("envelope", "inside", f"P = {p_n / 1e3:.1f} kN back in [{lo / 1e3:.1f}, {hi / 1e3:.1f}] kN at s = {s:.3f}"),)
            side = 0
        if out != 0 and out != side:
            beyond = beyond + 1 if out == pending else 1
            pending = out
            if beyond >= config.persist_ticks:
                side, beyond = out, 0
                edge = hi if out > 0 else lo
                rel = ">" if out > 0 else "<"
                events = events + (Reason(
                    "envelope", "above" if out > 0 else "below",
                    f"P = {p_n / 1e3:.1f} kN {rel} {edge / 1e3:.1f} kN at s = {s:.3f}",
                ),)
        else:
            pending, beyond = 0, 0
    depth, speed = depth_offset_m, speed_scale
    if side > 0:
        depth = depth - config._depth_step
        depth = -config.raise_max_m if depth < -config.raise_max_m else depth
        speed = speed - config._speed_step
        speed = config.speed_scale_min if speed < config.speed_scale_min else speed
    else:
        if side < 0:
            depth = depth + config._depth_step
            depth = config.deepen_max_m if depth > config.deepen_max_m else depth
        if speed < 1.0:
            speed = speed + config._speed_step
            speed = 1.0 if speed > 1.0 else speed
    new = _new(EnvelopeLogicState, (side, pending, beyond, ticks))
    return _new(EnvelopeDecision, (depth, speed, lo, hi, events)), new


__all__ = ["EnvelopeDecision", "EnvelopeLogicConfig", "EnvelopeLogicState", "init", "step"]
