"""Envelope logic: adjust the dig when the estimated digging force leaves the learned band.

Hemami, Seward & Quayle (1999, introduction): for a given bucket, trajectory and soil each
point of the path has a maximum and a minimum excavation force; above the band the bucket is
about to stick (more effort only loads the machine), below it the bucket moves without
loading; "the bucket motion can be readjusted anytime the experienced force is outside of its
expected limits". How to readjust the paper leaves open; here, per tick of the cutting phases
(penetrate and drag), with the band of `envelope.Envelope` at the current position (path
progress s, or the sample number for a sample-indexed envelope):

* **above**: P > hi + margin for ``persist_ticks`` ticks in a row — back off and take a
  shallower bite. The same when the highest sensed cap pressure is above ``relief_frac`` of
  the machine's relief (``relief_pa``) for as long: at its limit the machine cannot push
  harder, and where the learned edge lies above the force it can exert at that pose (the
  tolerance bound of a scattering force may), the band alone cannot see the stall. Hemami
  names this case (the bucket stuck where "an increase in force is useless"), and the back-off
  answers it in four steps:

  1. *unload*: on its first tick the path goes to where the bucket stands, its progress and
     depth offset those of the bucket joint H = P − a3·e(φ) (Hemami eq. 7;
     `controller.trajectory.joint_on_path`): the boom and stick references are then their
     rams' present lengths, and the loops stop pushing into the face (a path the lag limit let
     run ahead of a stalled bucket holds the rams at relief until it has come back). The
     back-off's end is ``back_off_ds`` behind the bucket;
  2. *back out*: the path runs backwards (speed scale −``back_speed_scale``) with the bucket
     holding its stroke (`controller.loop`), the cut at the bucket's depth until the bucket has
     come more than ``clear_ds`` back from where it stuck (measured on the nominal path, which a depth
     offset does not move). Raising the cut in the face would pull the blade up through it (the
     soil resists a blade moved up along the face as it resists one moved on; one backed out
     of it hardly at all, `sim.terrain.lip_contact`), and slowing down alone changes nothing;
  3. *rise in the trench*: then the cut rises at ``lift_rate_mps`` (the bucket is in its own
     trench, which is free) by ``raise_step_m``, or at once to −``raise_max_m`` when the cap
     pressure started the back-off (``relief_raise_max``: at the machine's limit the estimate
     says nothing of how much harder the ground is, and a step too small costs another stall);
     at its end the path waits until the cut is up;
  4. forwards again, the speed scale recovering to 1 at ``speed_rate_per_s``.

  A back-off that cannot reach its end ends after ``back_timeout_s``, or as soon as the bucket
  has slid on: gone forwards along the nominal path by more than ``back_off_ds`` since the
  back-off began. The path then resumes from where the bucket is, if that is ahead
  (`EnvelopeDecision.timed_out`; a bucket that slid over an obstacle as the back-off began
  hangs behind it, and running the path back would only pull it into the obstacle's far
  side; the cap-pressure trigger then waits until that pull has let go, the pressure under
  it). A repeated stall raises the cut a step further, down to −``raise_max_m``. The four
  steps go beyond Hemami, who leaves the readjustment open;
* **below**: P < lo − margin for ``below_persist_ticks`` ticks — deepen (the offset rises at
  ``depth_rate_mps``) until P has been back over lo for ``below_persist_ticks`` ticks. After a
  back-off the bucket is in its own trench until the path is ``hold_ds`` past the point where
  it stuck, and the low force there says nothing: the below side is off until then;
* **inside**: a deepened cut is held (a low ground lasts); a raised cut, once the path is
  ``hold_ds`` past the stall, relaxes back to the plan's depth at ``relax_rate_mps`` (an
  obstacle ends) — or, with a `WinBack`, past it (below);
* **winning the volume back** (`WinBack`; this goes beyond Hemami's band, which only says when
  the force is out of its limits): a raised cut and a back-off cost volume, and returning to
  the plan's depth does not win it back. After a back-off, once the path is ``hold_ds`` past
  the stall, the contents estimate of the cut so far (`controller.fill`, its bank volume V)
  is compared with what the nominal plan has swept by the same progress, V₀(s): the bite has
  lost ΔV = V₀(s) − V (less what the nominal bite would overfill the bucket by). Spread over
  the cut still ahead, of length ℓ and the bucket's width w, a cut deeper by d = ΔV / (w ℓ)
  sweeps it back. The offset moves towards that d (up to the plan's depth at
  ``relax_rate_mps``, deeper at ``depth_rate_mps``), within [0, ``deepen_max_m``]: the plan's
  validated range. As the deeper cut takes the volume back,
  ΔV and with it d fall; a nominal dig (no back-off) never wins anything back.

* **in the curl** (not a cutting phase: the band does not start an adjustment there) a cut the
  logic deepened (offset > 0) whose curl holds the machine at its limit — the highest sensed
  cap pressure above ``relief_frac`` of relief for ``persist_ticks`` ticks — rises at
  ``lift_rate_mps`` while it stays there, to the plan's depth at most (`clay_lens`: the cut
  deepened past the lens's edge, the curl meets the lens again). This goes beyond Hemami too.

margin = ``margin_frac`` × the band's width at that point + ``margin_n`` (by default the
estimate's noise alone: the tolerance edges carry the learning runs' uncertainty, and a margin
in proportion to their width would count it twice); the band edges themselves are the release
thresholds (hysteresis). The offset stays within [−``raise_max_m``, ``deepen_max_m``], the range
the plan validated as reachable (`controller.trajectory.DigPlan`). Each decision is an event, a
`Reason` (``where`` = ``"envelope"``, ``kind`` = ``"above"`` (back off and raise), ``"resume"``
(forwards again), ``"below"`` (deepen), ``"inside"`` (deepening released); and the tick's
``"follow"``, the path moved on to the bucket after a timed-out back-off). The supervisor still
has the last word: the logic only moves the setpoint.

`EnvelopeLogicConfig.threshold_rule` is the same reaction on another trigger, for comparison:
the highest sensed cap pressure above a fraction of relief, with no lower edge.

One block of the tick, in the shape of the others: ``init(config) -> state``,
``step(config, state, s, p_n, digging, cutting, depth_offset_m, speed_scale, p_cap_pa, bank_m3,
bucket_s, bucket_depth_m, bucket_s0, curling) -> (EnvelopeDecision, state)``; plain floats, O(1).
The setpoint modifiers themselves are the tick's state (`ControllerState.depth_offset_m`,
``speed_scale``): the logic takes them in and hands back the next ones.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import NamedTuple

from envelope import BandLookup, Envelope

from . import fill as _fill
from ._checks import positive
from .fill import FillConfig
from .trajectory import PHASES, DigPlan, sample
from .types import Reason, record

# kinds of the logic's events (`Reason.kind`)
ABOVE, RESUME, BELOW, INSIDE = "above", "resume", "below", "inside"
#: the tick's event when a timed-out back-off's path goes on to where the bucket is (`controller.loop`)
FOLLOW = "follow"

#: The band's default edges (`EnvelopeLogicConfig.for_envelope`): the envelope's tolerance
#: bounds (`envelope.band`, "The edges"): above, of the runs' highest force at each point, where
#: Hemami takes the max seen, whose height grows with the number of runs; below, of their mean
#: force there, where Hemami takes the min seen: the tick-to-tick force of a cut scatters widely
#: (the soil's shear failures), so the min of a set of runs lies below the force of a cut much
#: shallower than the plan's, and such a cut stays inside a min band (bench/envelope_experiment.py,
#: low_ground with ``--band-lo min``).
BAND_LO, BAND_HI = "lower", "upper"


@dataclass(frozen=True, slots=True)
class WinBack:
    """What the nominal plan sweeps, to win back the volume an obstacle cost (module docstring,
    "winning the volume back"; frozen, built once with `for_plan`).

    Parameters
    ----------
    bank_m3 : tuple of float
        The bank volume the nominal plan has swept by progress s = i ``ds`` (the contents model
        `controller.fill` along the plan's tool path), m³, from s = 0 to the end of the curl.
    ds : float
        Progress between two entries of ``bank_m3``.
    overfill_m3 : float
        How much more bank volume the whole nominal bite sweeps than the bucket holds, m³ (≥ 0):
        a loss up to this costs no fill.
    width_m : float
        The cut's width (the bucket's), m.
    cut_end_s : float
        Progress at the end of the drag: the cut ahead ends there.
    length_m : float
        The nominal path's length, m (progress × this is metres of path).
    """

    bank_m3: tuple[float, ...]
    ds: float
    overfill_m3: float
    width_m: float
    cut_end_s: float
    length_m: float

    def __post_init__(self) -> None:
        if len(self.bank_m3) < 2 or not all(math.isfinite(v) and v >= 0.0 for v in self.bank_m3):
            raise ValueError(f"bank_m3: must be ≥ 2 finite volumes ≥ 0, got {len(self.bank_m3)}")
        for name in ("ds", "width_m", "cut_end_s", "length_m"):
            positive(name, getattr(self, name))
        positive("overfill_m3", self.overfill_m3, strict=False)

    @classmethod
    def for_plan(cls, plan: DigPlan, fill: FillConfig, n: int = 600) -> WinBack:
        """The nominal sweep of ``plan`` with the contents model ``fill`` (the tick's), sampled
        at ``n`` points of progress up to the end of the curl."""
        curl_end = plan.s_ends[PHASES.index("curl")]
        ds = curl_end / (n - 1)
        state, bank = _fill.init(fill), []
        for i in range(n):
            sp = sample(plan, i * ds)
            got, state = _fill.step(fill, state, sp.x_m, sp.y_m)  # no force: every move cuts
            bank.append(got.bank_m3)
        return cls(tuple(bank), ds, max(0.0, bank[-1] - fill.max_bank_m3), fill.width_m,
                   plan.s_ends[PHASES.index("drag")], plan.length_m)

    def depth_m(self, s: float, bank_m3: float) -> float:
        """The deeper cut, m (≥ 0; not bounded here), that wins back the volume lost by progress
        ``s``, the contents estimate having swept ``bank_m3`` (NaN: unknown, 0)."""
        x = s / self.ds
        i = int(x) if x > 0.0 else 0
        last = len(self.bank_m3) - 1
        if i >= last:
            nominal = self.bank_m3[last]
        else:
            a = self.bank_m3[i]
            nominal = a + (x - i) * (self.bank_m3[i + 1] - a) if x > 0.0 else a
        lost = nominal - bank_m3 - self.overfill_m3
        if not lost > 0.0:  # NaN too
            return 0.0
        ahead = (self.cut_end_s - s) * self.length_m
        return lost / (self.width_m * (ahead if ahead > _AHEAD_MIN_M else _AHEAD_MIN_M))


@functools.lru_cache(maxsize=16)
def _win_back(plan: DigPlan, fill: FillConfig) -> WinBack:
    """`WinBack.for_plan`, kept per process (27 ms on the default plan): a campaign with an
    envelope builds the logic for every dig (`digloop.experiment.run_dig`) on one plan."""
    return WinBack.for_plan(plan, fill)


# the cut ahead is taken as at least this long (m): at the end of the drag the deeper cut the
# loss asks for grows without bound, and the offset's bound and rate take over
_AHEAD_MIN_M = 0.05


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
    back_off_ds : float
        The back-off as path progress (``back_off_m`` over the plan's drag, `for_envelope`).
    back_min_s : float
        Progress a back-off never goes below (the plan's penetrate start).
    hold_ds : float
        After a back-off, the below side stays off until the path is this far (progress) past
        the point where the bucket stuck (``hold_m`` over the plan's drag, `for_envelope`).
    margin_frac : float
        Margin beyond a band edge that starts an adjustment, as a fraction of the band's width.
    margin_n : float
        Absolute part of the margin, N (the estimate's noise).
    persist_ticks : int
        Consecutive ticks beyond the upper margin before a back-off starts.
    below_persist_ticks : int
        Consecutive ticks below the lower margin before deepening starts, and back over the
        lower edge before it is released (longer: a shallow cut is a lasting state, a dip of
        the force below the band's lower edge a brief one).
    raise_step_m : float
        How much each back-off raises the cut, m.
    relief_raise_max : bool
        A back-off the cap pressure started raises the cut to −``raise_max_m`` at once.
    clear_ds : float
        A back-off raises the cut once the bucket has come more than this far (progress) back
        from where it stuck (``clear_m`` over the plan's drag, `for_envelope`; 0: as soon as it
        has moved back at all).
    lift_rate_mps : float
        Rate at which a back-off raises the cut, m/s (in the bucket's own trench).
    back_speed_scale : float
        Path speed while backing off, as a fraction of the plan's, in (0, 1].
    depth_rate_mps : float
        Rate at which the depth offset moves during an adjustment, m/s.
    relax_rate_mps : float
        Rate at which a raised cut returns to the plan's depth once the path is ``hold_ds``
        past the point where the bucket stuck, m/s (0: it stays raised).
    speed_rate_per_s : float
        Rate at which the speed scale recovers to 1 after a back-off, 1/s.
    back_timeout_s : float
        A back-off that has not reached its end in this time ends anyway (the arm could not
        follow the reversed path), s.
    on_cap_pressure : bool
        False: the band is that of the estimated digging force P, N. True: the signal is the
        highest sensed cap-side pressure, Pa, and the band a fixed threshold
        (`threshold_rule`).
    relief_pa : float
        The machine's relief pressure, Pa (inf: the above side answers the band alone).
    relief_frac : float
        The above side also answers the highest sensed cap pressure above this fraction of
        ``relief_pa``, in (0, 1].
    win_back : WinBack or None
        After a back-off, deepen to win back the volume it cost (module docstring); None: a
        raised cut only relaxes back to the plan's depth.
    below_from_s : float
        The below side is off before this progress (0: from the start). A site's pass
        (`digloop.site`) starts its penetration wherever the ground left to cut begins, so its
        force there does not compare with the band's: the penetrate phase has no lower edge.
    """

    band: BandLookup
    index: str
    n_ref: float
    control_period_s: float
    raise_max_m: float
    deepen_max_m: float
    back_off_ds: float
    back_min_s: float
    hold_ds: float = 0.0
    margin_frac: float = 0.0
    margin_n: float = 3e3
    persist_ticks: int = 10
    below_persist_ticks: int = 25
    raise_step_m: float = 0.1
    back_speed_scale: float = 1.0
    depth_rate_mps: float = 0.3
    relax_rate_mps: float = 0.3
    speed_rate_per_s: float = 5.0
    back_timeout_s: float = 3.0
    on_cap_pressure: bool = False
    relief_pa: float = math.inf
    relief_frac: float = 0.9
    win_back: WinBack | None = None
    below_from_s: float = 0.0
    lift_rate_mps: float = 0.8
    relief_raise_max: bool = True
    clear_ds: float = 0.0
    # derived once: the per-tick steps
    _depth_step: float = field(init=False, repr=False, compare=False, default=0.0)
    _relax_step: float = field(init=False, repr=False, compare=False, default=0.0)
    _back_timeout_ticks: int = field(init=False, repr=False, compare=False, default=0)
    _speed_step: float = field(init=False, repr=False, compare=False, default=0.0)
    _lift_step: float = field(init=False, repr=False, compare=False, default=0.0)
    _relief_trigger_pa: float = field(init=False, repr=False, compare=False, default=math.inf)

    def __post_init__(self) -> None:
        if self.index not in ("progress", "sample"):
            raise ValueError(f"index: must be 'progress' or 'sample', got {self.index!r}")
        for name in ("n_ref", "control_period_s", "back_off_ds", "raise_step_m", "depth_rate_mps", "lift_rate_mps", "speed_rate_per_s",
                     "back_timeout_s"):
            positive(name, getattr(self, name))
        for name in ("raise_max_m", "deepen_max_m", "back_min_s", "hold_ds", "margin_frac", "margin_n", "relax_rate_mps",
                     "below_from_s", "clear_ds"):
            positive(name, getattr(self, name), strict=False)
        v = self.relief_pa
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0.0:  # inf: none
            raise ValueError(f"relief_pa: must be a number > 0 (inf: none), got {v!r}")
        if not 0.0 < self.relief_frac <= 1.0:
            raise ValueError(f"relief_frac: must be in (0, 1], got {self.relief_frac!r}")
        if not 0.0 < self.back_speed_scale <= 1.0:
            raise ValueError(f"back_speed_scale: must be in (0, 1], got {self.back_speed_scale!r}")
        for name in ("persist_ticks", "below_persist_ticks"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name}: must be an integer ≥ 1, got {v!r}")
        object.__setattr__(self, "_depth_step", self.depth_rate_mps * self.control_period_s)
        object.__setattr__(self, "_relax_step", self.relax_rate_mps * self.control_period_s)
        object.__setattr__(self, "_back_timeout_ticks", max(1, math.ceil(self.back_timeout_s / self.control_period_s - 1e-9)))
        object.__setattr__(self, "_speed_step", self.speed_rate_per_s * self.control_period_s)
        object.__setattr__(self, "_lift_step", self.lift_rate_mps * self.control_period_s)
        object.__setattr__(self, "_relief_trigger_pa", self.relief_frac * self.relief_pa)

    @classmethod
    def for_envelope(
        cls, env: Envelope, plan: DigPlan, control_period_s: float, lo: str = BAND_LO, hi: str = BAND_HI,
        back_off_m: float = 0.15, hold_m: float = 0.3, widen_bins: int = 0, relief_pa: float = math.inf,
        fill: FillConfig | None = None, clear_m: float = 0.03, **kw: float,
    ) -> EnvelopeLogicConfig:
        """The logic for envelope ``env`` and dig ``plan``: its P band between statistics ``lo``
        and ``hi``.

        Parameters
        ----------
        env : envelope.Envelope
        plan : controller.trajectory.DigPlan
            The dig the envelope was learned on: its adjustment range (``raise_max_m``,
            ``deepen_max_m``) bounds the offset, its drag scales ``back_off_m`` to progress.
        control_period_s : float
            The tick's period, s.
        lo, hi : str
            The band's edges (`BAND_LO`, `BAND_HI` by default): ``"lower"``, ``"upper"``,
            ``"min"``, ``"max"`` or ``"mean"`` (`envelope.Envelope.statistic`).
        back_off_m : float
            How far a back-off runs back along the drag, m (> 0).
        hold_m : float
            How far past the point where the bucket stuck the below side stays off, m (≥ 0).
        clear_m : float
            How far the bucket backs out of the face before a back-off raises the cut, m (≥ 0).
        widen_bins : int
            The upper edge's tolerance along the path, bins (`envelope.Envelope.lookup`): a
            force peak the few learning runs placed a bin away is not a stuck bucket. The
            lower edge is not widened (deepening is slow and the shallow cut it answers lasts).
        relief_pa : float
            The machine's relief pressure, Pa (its ``working_pressure_pa``): the above side
            also answers a cap pressure near it (module docstring). inf: the band alone.
        fill : controller.fill.FillConfig or None
            The tick's contents model: with it the logic wins back the volume a back-off cost
            (`WinBack.for_plan`); None: it does not.
        **kw
            Any other field.
        """
        positive("hold_m", hold_m, strict=False)
        if fill is not None:
            kw = {"win_back": _win_back(plan, fill), **kw}
        band = BandLookup(env.n_bins, env.lookup("P", lo, hi).lo, env.lookup("P", lo, hi, widen_bins).hi)
        positive("clear_m", clear_m, strict=False)
        return cls(
            band, env.index, env.n_ref, control_period_s, plan.raise_max_m, plan.deepen_max_m,
            _back_off_ds(plan, back_off_m), plan.s_ends[0], _drag_ds(plan, hold_m), relief_pa=relief_pa,
            clear_ds=_drag_ds(plan, clear_m), **kw,
        )


    @classmethod
    def threshold_rule(
        cls, plan: DigPlan, relief_pa: float, control_period_s: float, frac: float = 0.9,
        back_off_m: float = 0.15, clear_m: float = 0.03, **kw: float,
    ) -> EnvelopeLogicConfig:
        """The rule a user would try first, for comparison: back off and raise the cut, as the
        envelope logic does, whenever any sensed cap pressure exceeds ``frac`` of the relief
        pressure for ``persist_ticks`` ticks (the machine at its limit: with
        ``relief_raise_max``, to −``raise_max_m`` at once); no lower edge (never deepens).

        Parameters
        ----------
        plan : controller.trajectory.DigPlan
        relief_pa : float
            The main relief pressure, Pa (the machine's ``working_pressure_pa``).
        control_period_s : float
            The tick's period, s.
        frac : float
            The threshold as a fraction of ``relief_pa``, in (0, 1].
        back_off_m : float
            How far a back-off runs back along the drag, m (> 0).
        clear_m : float
            How far the bucket backs out of the face before a back-off raises the cut, m (≥ 0).
        **kw
            Any other field.
        """
        positive("relief_pa", relief_pa)
        if not 0.0 < frac <= 1.0:
            raise ValueError(f"frac: must be in (0, 1], got {frac!r}")
        # a band from "no lower edge" (a finite sentinel, so the margin arithmetic stays finite) to the threshold
        band = BandLookup(1, (-_NO_EDGE,), (frac * relief_pa,))
        positive("clear_m", clear_m, strict=False)
        kw = {"margin_frac": 0.0, "margin_n": 0.0, **kw}
        return cls(band, "progress", 1.0, control_period_s, plan.raise_max_m, plan.deepen_max_m,
                   _back_off_ds(plan, back_off_m), plan.s_ends[0], on_cap_pressure=True, clear_ds=_drag_ds(plan, clear_m), **kw)


# "no lower edge": the threshold rule's band starts here (finite, so 0 × width stays 0)
_NO_EDGE = 1e30


def _back_off_ds(plan: DigPlan, back_off_m: float) -> float:
    """``back_off_m`` (> 0) along the plan's drag as path progress."""
    positive("back_off_m", back_off_m)
    return _drag_ds(plan, back_off_m)


def _drag_ds(plan: DigPlan, length_m: float) -> float:
    """``length_m`` along the plan's drag as path progress (s is the nominal path length over
    its total, `controller.trajectory`, so a metre is the same progress in every phase)."""
    return length_m / plan.length_m


class EnvelopeLogicState(NamedTuple):
    """The adjustment in progress (``side``: +1 backing off, −1 deepening, 0 none), the side
    the force has been heading to for ``beyond`` ticks (``pending``), the dig ticks seen (the
    sample number of a sample-indexed band), the progress a back-off runs back to
    (``back_to_s``) and the depth offset it raises the cut to (``raise_to_m``), the progress
    below which the below side is off (``resume_s``: where the last back-off began, plus the
    hold), the ticks the back-off in progress has taken (``back_ticks``), and whether the dig
    has backed off at all (``backed_off``: from then on the volume may need winning back), and
    whether the cap-pressure trigger is armed (``relief_armed``: off after `follow` until the
    pressure has fallen under it; ``pending`` is 2 in the curl while a deepened cut rises,
    `_curl_rise`), where along the nominal path the bucket was on the
    back-off's first tick (``bucket_from_s``; NaN: not backing off, or not known yet), and
    whether the bucket has come off the face since (``back_clear``)."""

    side: int = 0
    pending: int = 0
    beyond: int = 0
    ticks: int = 0
    back_to_s: float = 0.0
    raise_to_m: float = 0.0
    resume_s: float = 0.0
    back_ticks: int = 0
    backed_off: bool = False
    relief_armed: bool = True
    bucket_from_s: float = math.nan
    back_clear: bool = False


class EnvelopeDecision(NamedTuple):
    """What the logic decided this tick: the setpoint modifiers for the next tick, the band at
    the current position (N; NaN outside the dig), the events (`Reason`), and whether a
    back-off timed out this tick (``timed_out``: the path could not run back, and the tick
    resumes it from where the bucket is, `controller.trajectory.progress_at`), and the progress
    the path goes to (``s_to``: a back-off's first tick, where the bucket stands; NaN: none)."""

    depth_offset_m: float
    speed_scale: float
    lo_n: float
    hi_n: float
    events: tuple[Reason, ...]
    timed_out: bool = False
    s_to: float = math.nan


_NONE = EnvelopeLogicState()


def init(config: EnvelopeLogicConfig) -> EnvelopeLogicState:
    """No adjustment, the nominal plan (``config`` for the shape every block shares)."""
    return _NONE


def step(
    config: EnvelopeLogicConfig, state: EnvelopeLogicState, s: float, p_n: float, digging: bool,
    cutting: bool, depth_offset_m: float, speed_scale: float, p_cap_pa: float = math.nan,
    bank_m3: float = math.nan, bucket_s: float = math.nan, bucket_depth_m: float = math.nan, bucket_s0: float = math.nan,
    curling: bool = False,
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
    cutting, curling : bool
        In the phases that cut (penetrate, drag): only there does the force start an
        adjustment; in the curl: a deepened cut at the machine's limit rises (module docstring).
    depth_offset_m, speed_scale : float
        The plan's depth offset (m) and speed scale this tick.
    p_cap_pa : float
        The highest sensed cap-side pressure, Pa (NaN: unknown; the band alone decides).
    bank_m3 : float
        The contents estimate's bank volume swept so far, m³ (`controller.fill`; NaN: unknown,
        nothing is won back).
    bucket_s, bucket_depth_m, bucket_s0 : float
        During a back-off (NaN: unknown): the progress and depth offset that put the path at
        the bucket (`controller.trajectory.joint_on_path`), and the progress of the nominal
        path's point nearest its tool point (`controller.trajectory.progress_near`).

    Returns
    -------
    decision : EnvelopeDecision
    state : EnvelopeLogicState
    """
    if not digging:
        return record(EnvelopeDecision, (depth_offset_m, speed_scale, math.nan, math.nan, (), False, math.nan)), state
    ticks = state.ticks + 1
    # the band at this position (constant beyond the last bin: `envelope.BandLookup.at`)
    lo, hi = config.band.at(s if config.index == "progress" else state.ticks / config.n_ref)
    side, pending, beyond = state.side, state.pending, state.beyond
    back_to, raise_to, resume = state.back_to_s, state.raise_to_m, state.resume_s
    depth, speed = depth_offset_m, speed_scale
    events: tuple[Reason, ...] = ()
    if side > 0:
        return _backing(config, state, s, lo, hi, depth, speed, ticks, bucket_s, bucket_depth_m, bucket_s0)
    if speed < 1.0:
        speed = speed + config._speed_step
        speed = 1.0 if speed > 1.0 else speed
    # after `follow` the cap-pressure trigger waits for the pressure to fall under it first:
    # one that has not fallen since is the pull of the back-off on the obstacle's far side
    armed = state.relief_armed or not p_cap_pa > config._relief_trigger_pa
    if cutting and p_n == p_n and lo == lo:
        margin = config.margin_frac * (hi - lo) + config.margin_n
        # at the machine's limit (the threshold rule's signal is that pressure itself)
        stall = config.on_cap_pressure or (armed and p_cap_pa > config._relief_trigger_pa)
        if p_n > hi + margin or (stall and not config.on_cap_pressure):
            want = 1
        elif side < 0:
            want = 0 if p_n >= lo else -1
        else:
            want = -1 if (p_n < lo - margin and s >= resume and s >= config.below_from_s) else 0
        if want != side:
            beyond = beyond + 1 if want == pending else 1
            pending = want
            if beyond >= (config.persist_ticks if want > 0 else config.below_persist_ticks):
                pending, beyond = 0, 0
                if want > 0:
                    side = 1
                    back_to = s - config.back_off_ds
                    back_to = config.back_min_s if back_to < config.back_min_s else back_to
                    raise_to = depth - config.raise_step_m
                    raise_to = -config.raise_max_m if stall and config.relief_raise_max else raise_to  # at its limit: all at once
                    raise_to = -config.raise_max_m if raise_to < -config.raise_max_m else raise_to
                    resume = s + config.hold_ds
                    # reversed at once: a path that kept going while the bucket is stuck would
                    # run ahead of it, and the lag limit would then hold the back-off too
                    speed = -config.back_speed_scale
                    events = (Reason("envelope", ABOVE, f"P = {p_n / 1e3:.1f} kN > {hi / 1e3:.1f} kN at s = {s:.3f}: "
                                                        f"backing off, depth offset to {raise_to:+.3f} m"),)
                elif want < 0:
                    side = -1
                    events = (Reason("envelope", BELOW, f"P = {p_n / 1e3:.1f} kN < {lo / 1e3:.1f} kN at s = {s:.3f}"),)
                else:
                    side = 0
                    events = (Reason("envelope", INSIDE, f"P = {p_n / 1e3:.1f} kN back over {lo / 1e3:.1f} kN at s = {s:.3f}"),)
        else:
            pending, beyond = 0, 0
    backed = state.backed_off or side > 0
    if cutting:
        depth = _cut_depth(config, side, s, resume, backed, depth, bank_m3)
    elif curling and depth > 0.0:
        depth, pending, beyond, events = _curl_rise(config, state, s, depth, p_cap_pa, armed)
    new = record(EnvelopeLogicState, (side, pending, beyond, ticks, back_to, raise_to, resume, 0, backed, armed, math.nan, False))
    return record(EnvelopeDecision, (depth, speed, lo, hi, events, False, math.nan)), new


def _curl_rise(config: EnvelopeLogicConfig, state: EnvelopeLogicState, s: float, depth: float, p_cap_pa: float,
               armed: bool) -> tuple[float, int, int, tuple[Reason, ...]]:
    """A tick of the curl with the cut deepened (``depth`` > 0; module docstring, "in the curl"):
    with the highest cap pressure above the relief trigger for ``persist_ticks`` ticks, the
    deepened cut rises at ``lift_rate_mps`` while it stays there, to the plan's depth at most.
    Returns the depth offset, ``pending`` (2 while it rises: the event is the first tick's),
    ``beyond`` (the ticks over the trigger) and the events."""
    if not (armed and p_cap_pa > config._relief_trigger_pa):
        return depth, 0, 0, ()
    beyond = state.beyond + 1
    if beyond < config.persist_ticks:
        return depth, 0, beyond, ()
    depth = depth - config._lift_step
    depth = 0.0 if depth < 0.0 else depth
    events = () if state.pending == 2 else (Reason("envelope", ABOVE, f"cap pressure {p_cap_pa / 1e6:.1f} MPa at "
                                                                      f"s = {s:.3f} in the curl: the deepened cut rises"),)
    return depth, 2, beyond, events


def _backing(config: EnvelopeLogicConfig, state: EnvelopeLogicState, s: float, lo: float, hi: float, depth: float,
             speed: float, ticks: int, bucket_s: float, bucket_depth_m: float,
             bucket_s0: float) -> tuple[EnvelopeDecision, EnvelopeLogicState]:
    """A tick of a back-off (module docstring, "above"). On its first tick with the bucket
    known, the path goes to where the bucket stands (``bucket_s``, ``bucket_depth_m``: the
    decision's ``s_to`` and depth offset) and its end to ``back_off_ds`` behind that. The cut
    rises at ``lift_rate_mps`` once the bucket has come more than ``clear_ds`` back off the face it stuck
    in (``bucket_s0`` against ``bucket_from_s``, on the nominal path; NaN: at once); the path
    waits at its end until the cut is up. It ends there, after the timeout, or as soon as the
    bucket has slid on by more than ``back_off_ds`` (timed out: the tick follows it)."""
    raise_to, back_to = state.raise_to_m, state.back_to_s
    back_ticks = state.back_ticks + 1
    s_to = math.nan
    first = not state.bucket_from_s == state.bucket_from_s
    from_s = bucket_s0 if first else state.bucket_from_s
    cleared = state.back_clear or not bucket_s0 == bucket_s0 or bucket_s0 < from_s - config.clear_ds
    if first and bucket_s == bucket_s and bucket_depth_m == bucket_depth_m:
        # unload: the setpoint where the bucket stands (a stalled position loop asked for more
        # only holds its rams at relief), the back-off's end behind it
        s_to = s = bucket_s
        d = bucket_depth_m
        depth = -config.raise_max_m if d < -config.raise_max_m else (config.deepen_max_m if d > config.deepen_max_m else d)
        b = bucket_s - config.back_off_ds
        back_to = config.back_min_s if b < config.back_min_s else (b if b < back_to else back_to)
    elif cleared:
        depth = depth - config._lift_step
        depth = raise_to if depth < raise_to else depth
    slid = bucket_s0 > from_s + config.back_off_ds
    late = back_ticks >= config._back_timeout_ticks
    side, timed_out, events = 1, False, ()
    if s <= back_to and depth > raise_to and not slid and not late:
        speed = 0.0  # at its end the path waits while the cut rises in the trench
    elif s <= back_to or slid or late:
        side, speed, timed_out = 0, 0.0, s > back_to
        why = ""
        if timed_out:
            why = f" (slid on to s = {bucket_s0:.3f}, short of s = {back_to:.3f})" if slid else f" (timed out short of s = {back_to:.3f})"
        events = (Reason("envelope", RESUME, f"backed off to s = {s:.3f}{why}, depth offset {depth:+.3f} m"),)
    return record(EnvelopeDecision, (depth, speed, lo, hi, events, timed_out, s_to)), record(EnvelopeLogicState, (
        side, 0, 0, ticks, back_to, raise_to, state.resume_s, back_ticks, True, state.relief_armed, from_s, cleared and side > 0))


def _cut_depth(config: EnvelopeLogicConfig, side: int, s: float, resume: float, backed: bool, depth: float,
               bank_m3: float) -> float:
    """The depth offset after a tick of the cut that is not a back-off: deepening (``side`` < 0);
    past the obstacle (``resume``), a raised cut relaxing to the plan's depth, or after a
    back-off (``backed``) moving to the deeper cut that wins back what it cost; else held."""
    if side < 0:
        depth = depth + config._depth_step
        return config.deepen_max_m if depth > config.deepen_max_m else depth
    if not (s >= resume and (depth < 0.0 or (backed and config.win_back is not None))):
        return depth
    to = 0.0 if config.win_back is None else config.win_back.depth_m(s, bank_m3)
    to = config.deepen_max_m if to > config.deepen_max_m else to
    # up to the plan's depth at the relax rate, deeper at the deepening rate
    step = config._relax_step if depth < 0.0 else config._depth_step
    if depth < to:
        depth = depth + step
        return to if depth > to else depth
    if depth > to:
        depth = depth - config._depth_step
        return to if depth < to else depth
    return depth


def follow(config: EnvelopeLogicConfig, state: EnvelopeLogicState, s_from: float, s_to: float,
           depth_offset_m: float) -> tuple[float, EnvelopeLogicState, Reason]:
    """After a timed-out back-off, the bucket found ahead of the path (at ``s_to``, from
    ``s_from``; `controller.trajectory.progress_at`): it slid over the obstacle as the
    back-off began and hangs behind it, or lurched on into it (a weak part of a lens). The
    offset is kept, and the path is past the stall from here (``resume_s``): a raised cut
    relaxes to the plan's depth at ``relax_rate_mps`` (`_cut_depth`), and the below side and
    the winning back start here. (Dropping the raise at once would step the setpoint down by
    up to ``raise_max_m`` in one tick, and drive a bucket that lurched into a lens through it
    at the plan's depth.) Returns the depth offset, the state and the event (``"follow"``).
    ``config`` for the shape every block shares."""
    depth = depth_offset_m
    why = Reason("envelope", FOLLOW, f"the bucket is ahead of the path: on from s = {s_from:.3f} to {s_to:.3f}, "
                                     f"depth offset {depth:+.3f} m")
    return depth, state._replace(resume_s=s_to, backed_off=True, relief_armed=False), why


__all__ = ["ABOVE", "BAND_HI", "BAND_LO", "BELOW", "FOLLOW", "INSIDE", "RESUME", "EnvelopeDecision", "EnvelopeLogicConfig", "EnvelopeLogicState",
           "WinBack", "follow", "init", "step"]
