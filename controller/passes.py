"""Passes of a site task: the ground the controller knows, and the next pass planned from it.

A trench is dug to a design surface in passes, each one closed-loop dig (`controller.loop`) on
a plan (`controller.trajectory.DigPlan`) chosen here from what the controller knows — never
from the simulator's ground:

* **the known ground** (`KnownGround`): the site's survey at the start, lowered wherever the
  cutting edge has been since (its path from the sensed ram lengths, `KnownGround.traced`).
  The ground is cut to the edge's path (the plant's rule, `sim.terrain.Terrain.cut`, which the
  contents model `controller.fill` mirrors), so where the edge went the ground is at most that
  high. What the trace cannot see: spoil that falls back off the lip.
* **the design** (`DesignSurface`): the design heights on the known ground's grid and the grade
  tolerance.
* **the force the cut needs** (`ForceModel`): the median estimated digging force of a pass's
  drag against the thickness it cut, P = a + b·d, fitted to the site's own passes.

Planning (`plan_pass`) works in horizontal layers from the top. The layer's floor is the level
y_cut = y_top − d (y_top the highest known ground still above the design by more than the
tolerance), never below the design; the layers left to the bottom are made equal, so the last
is not a sliver. The cut thickness d is the one whose expected median drag force is
``force_frac`` of the machine's rated bucket force (`ForceModel.depth_for`), within
[``depth_min_m``, ``depth_max_m``]; a pass that stalled at relief caps the next one at
``stall_factor`` of its depth. A fixed planner (``fixed_depth_m``) cuts every layer at the
same thickness. At the level, the pass drags from the far end of the ground still to cut
(after penetrating along the far wall) towards the machine, as far as the bucket holds
(``fill_target`` of its heaped capacity at the contents model's swell) or the near wall lets
the curl go without cutting below the design by more than the tolerance (the path is sampled
and checked, `_fits`). The e-fence follows the design minus the tolerance
(`DesignSurface.floor_profile`).

The bucket angle of the drag is one for the whole site (the first pass's, `DigPlan.for_machine`'s
widest-margin choice), so the passes' forces are comparable (`controller.pass_band`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from kinematics.machine import Machine

from .fill import _SWELL
from .trajectory import DigPlan, PlanError, sample_xy

__all__ = ["DesignSurface", "ForceModel", "KnownGround", "PassOutcome", "PassPlan", "PlannerConfig", "measured_lead", "pass_for", "plan_pass"]

# how finely a candidate plan's path is checked against the design, in progress s
_CHECK_STEPS = 400
# `DigPlan.for_machine`'s default path speed, per metre of reach at ground, 1/s
DEFAULT_SPEED_FRAC_OF_REACH = 0.08
# `_level`: a layer starts at the height above which this fraction of the volume left lies
_TOP_FRAC = 0.1
# `_build`: how far along x a penetration's line is followed up to the ground, m
_PENETRATION_RUN_M = 2.0
# `_build`: a drag that starts in air penetrates from this far above its level, m
_AIR_START_M = 0.05
# `_drag_span`: ground to cut that breaks off for longer than this is another pass's, m
_GAP_M = 0.3
# the most an envelope adjustment may raise a pass's cut, m (`DigPlan.raise_max_m`)
_RAISE_MAX_M = 0.15
# `_fitted_at`'s coarse scan of the drag's end, m
_SCAN_STEP_M = 0.2
# the drag end moves this far towards the far wall per try when the curl would cut below the design, m
_END_STEP_M = 0.05


@dataclass(frozen=True)
class KnownGround:
    """The ground as the controller knows it: heights on a uniform grid (frozen; `traced`
    returns a new one).

    Parameters
    ----------
    x0_m : float
        First node, m.
    dx_m : float
        Node spacing, m, > 0.
    heights_m : numpy.ndarray, shape (n,)
        Heights at the nodes, m (copied, read-only), n ≥ 2.
    """

    x0_m: float
    dx_m: float
    heights_m: np.ndarray

    def __post_init__(self) -> None:
        h = np.array(self.heights_m, dtype=float)
        if h.ndim != 1 or h.size < 2 or not np.all(np.isfinite(h)):
            raise ValueError(f"heights_m: expected at least 2 finite heights, got shape {h.shape}")
        if not (math.isfinite(self.dx_m) and self.dx_m > 0.0 and math.isfinite(self.x0_m)):
            raise ValueError(f"dx_m: must be finite and > 0 (x0_m finite), got {self.dx_m!r}, {self.x0_m!r}")
        h.setflags(write=False)
        object.__setattr__(self, "heights_m", h)

    @classmethod
    def from_points(cls, xs, ys, dx_m: float) -> KnownGround:
        """The piecewise-linear survey through the points (xs increasing), on nodes ``dx_m``
        apart from xs[0] (the last node at or just past xs[-1])."""
        x = np.asarray(xs, dtype=float)
        if x.ndim != 1 or x.size < 2 or np.any(np.diff(x) <= 0.0):
            raise ValueError("xs: expected at least 2 strictly increasing abscissae")
        n = max(1, round((x[-1] - x[0]) / dx_m))
        dx = (x[-1] - x[0]) / n
        nodes = x[0] + dx * np.arange(n + 1)
        return cls(float(x[0]), float(dx), np.interp(nodes, x, np.asarray(ys, dtype=float)))

    @property
    def xs_m(self) -> np.ndarray:
        """The nodes, m."""
        return self.x0_m + self.dx_m * np.arange(self.heights_m.size)

    def at(self, x_m: float) -> float:
        """The known height at ``x_m`` (linear between nodes, constant beyond), m."""
        return float(np.interp(x_m, self.xs_m, self.heights_m))

    def traced(self, xs_m, ys_m) -> KnownGround:
        """This ground lowered to a cutting edge's path (points in order, m): between two
        points, every node whose cell [x − dx/2, x + dx/2) overlaps the x-interval stands at
        most at the lower of the two heights — `sim.terrain.Terrain.cut`'s rule; a single
        point lowers its own cell. Non-finite points are skipped."""
        x = np.asarray(xs_m, dtype=float)
        y = np.asarray(ys_m, dtype=float)
        ok = np.isfinite(x) & np.isfinite(y)
        x, y = x[ok], y[ok]
        h = self.heights_m.copy()
        if x.size == 0:
            return self
        if x.size == 1:
            x, y = np.repeat(x, 2), np.repeat(y, 2)
        lo = np.minimum(x[:-1], x[1:])
        hi = np.maximum(x[:-1], x[1:])
        yp = np.minimum(y[:-1], y[1:])
        last = h.size - 1
        i0 = np.clip(np.floor((lo - self.x0_m) / self.dx_m + 0.5).astype(np.int64), 0, last)
        i1 = np.clip(np.floor((hi - self.x0_m) / self.dx_m + 0.5).astype(np.int64), 0, last)
        for j in range(int(np.max(i1 - i0)) + 1):
            sel = i0 + j <= i1
            np.minimum.at(h, i0[sel] + j, yp[sel])
        return replace(self, heights_m=h)


@dataclass(frozen=True)
class DesignSurface:
    """The design the site is dug to, on the known ground's grid.

    Parameters
    ----------
    heights_m : numpy.ndarray, shape (n,)
        Design heights at the known ground's nodes, m (finite; above the ground where nothing is
        to be cut).
    tolerance_m : float
        Grade tolerance, m, > 0: nowhere cut below the design by more.
    above_m : numpy.ndarray, shape (n,), optional
        How far above the design the ground may stand at each node, m (≥ ``tolerance_m``; the
        walls may be held looser than the bottom); default ``tolerance_m`` everywhere.
    """

    heights_m: np.ndarray
    tolerance_m: float
    above_m: np.ndarray | None = None

    def __post_init__(self) -> None:
        h = np.array(self.heights_m, dtype=float)
        if h.ndim != 1 or h.size < 2 or not np.all(np.isfinite(h)):
            raise ValueError("heights_m: expected at least 2 finite design heights")
        if not (math.isfinite(self.tolerance_m) and self.tolerance_m > 0.0):
            raise ValueError(f"tolerance_m: must be finite and > 0, got {self.tolerance_m!r}")
        above = np.full(h.shape, float(self.tolerance_m)) if self.above_m is None else np.array(self.above_m, dtype=float)
        if above.shape != h.shape or not np.all(above >= self.tolerance_m):
            raise ValueError(f"above_m: expected {h.size} values ≥ tolerance_m ({self.tolerance_m})")
        h.setflags(write=False)
        above.setflags(write=False)
        object.__setattr__(self, "heights_m", h)
        object.__setattr__(self, "above_m", above)

    def floored(self, y_m: float) -> DesignSurface:
        """The design nowhere below ``y_m`` (the same tolerances): a bottom raised, the walls
        above it as they are."""
        return replace(self, heights_m=np.maximum(self.heights_m, y_m))

    def left(self, ground: KnownGround) -> np.ndarray:
        """The nodes where ``ground`` stands above the design by more than it may."""
        return self.excess_m(ground) > self.above_m

    def excess_m(self, ground: KnownGround) -> np.ndarray:
        """Ground above the design at each node (negative: below it), m."""
        self._check(ground)
        return ground.heights_m - self.heights_m

    def beyond_m3(self, ground: KnownGround, width_m: float) -> float:
        """The bank volume of ``ground`` above the design by more than it may stand, m³ (the
        rectangle rule on the grid, ``width_m`` wide)."""
        over = np.maximum(self.excess_m(ground) - self.above_m, 0.0)
        return float(np.sum(over)) * ground.dx_m * width_m

    def at_grade(self, ground: KnownGround, width_m: float = 1.0, sliver_m3: float = 0.0) -> bool:
        """Nothing of ``ground`` stands above the design by more than it may but slivers of
        ``sliver_m3`` at most in all (`beyond_m3`, ``width_m`` wide); 0: no node at all."""
        if sliver_m3 <= 0.0:
            return not bool(np.any(self.left(ground)))
        return self.beyond_m3(ground, width_m) <= sliver_m3

    def floor_profile(self, ground: KnownGround, margin_m: float = 0.0):
        """The e-fence floor (`controller.safety.FloorProfile`): the design minus the
        tolerance and ``margin_m``, on the ground's grid."""
        from .safety import FloorProfile

        self._check(ground)
        return FloorProfile(ground.x0_m, ground.dx_m, tuple((self.heights_m - self.tolerance_m - margin_m).tolist()))

    def _check(self, ground: KnownGround) -> None:
        if ground.heights_m.shape != self.heights_m.shape:
            raise ValueError(f"ground: expected {self.heights_m.size} nodes (the design's grid), got {ground.heights_m.size}")


class PassOutcome(NamedTuple):
    """What the controller saw of one pass, for the force model (no ground truth).

    Attributes
    ----------
    depth_m : float
        The thickness the pass's plan cut, m.
    drag_force_median_n : float
        Median estimated digging force over the drag's ticks, N (NaN: no drag).
    relief_s : float
        Dig time with a sensed cap pressure at the relief pressure, s.
    """

    depth_m: float
    drag_force_median_n: float
    relief_s: float


@dataclass(frozen=True)
class ForceModel:
    """Median drag force against cut thickness, P = a + b·d, from the site's passes.

    With passes at two thicknesses at least ``spread_m`` apart, a least-squares line (kept
    only if b > 0); otherwise a line through the origin (b = ΣP·d / Σd², a = 0), which
    overstates the force of a thinner cut and understates none. Passes that stalled at relief
    are left out (their force is the relief's, not the soil's).
    """

    outcomes: tuple[PassOutcome, ...] = ()
    spread_m: float = 0.03
    relief_s_max: float = 0.2
    stall_memory: int = 3

    def with_pass(self, outcome: PassOutcome) -> ForceModel:
        """The model with one more pass."""
        return replace(self, outcomes=self.outcomes + (outcome,))

    def line(self) -> tuple[float, float] | None:
        """(a, b) in N and N/m, or None before any pass that tells."""
        pts = [(o.depth_m, o.drag_force_median_n) for o in self.outcomes
               if o.relief_s <= self.relief_s_max and math.isfinite(o.drag_force_median_n) and o.depth_m > 0.0]
        if not pts:
            return None
        d, p = np.array(pts).T
        if np.ptp(d) >= self.spread_m:
            b, a = np.polyfit(d, p, 1)
            if b > 0.0:
                return float(a), float(b)
        return 0.0, float(np.sum(p * d) / np.sum(d * d))

    def expected_n(self, depth_m: float) -> float:
        """The median drag force a cut ``depth_m`` thick is expected to need, N (the line; a
        model without passes scales with the depth: any positive multiple serves a ratio).
        Never below 1 % of the line's value at 0.1 m, so a ratio stays finite."""
        a, b = self.line() or (0.0, 1.0)
        return max(a + b * depth_m, 0.01 * (a + 0.1 * b), 1e-9)

    def depth_for(self, force_n: float) -> float | None:
        """The thickness whose expected median drag force is ``force_n``, m (None: no model
        yet; inf: any)."""
        ab = self.line()
        if ab is None:
            return None
        a, b = ab
        return (force_n - a) / b if b > 0.0 else math.inf

    def stall_depth(self) -> float:
        """The thinnest cut that stalled at relief among the last ``stall_memory`` passes, m
        (inf: none): a stall caps the passes after it, until passes without one have shown
        the ground takes more."""
        recent = self.outcomes[-self.stall_memory:]
        return min((o.depth_m for o in recent if o.relief_s > self.relief_s_max), default=math.inf)


@dataclass(frozen=True)
class PlannerConfig:
    """How passes are planned (frozen).

    Parameters
    ----------
    bucket_force_n : float
        The machine's rated bucket force, N (`kinematics.max_tool_force`).
    fixed_depth_m : float or None
        Every layer this thick (the fixed plan); None: the force-aware thickness.
    first_depth_m : float
        The first pass's thickness before any force is known, m.
    depth_min_m, depth_max_m : float
        Bounds of the force-aware thickness, m.
    force_frac : float
        The expected median drag force aimed at, as a fraction of ``bucket_force_n``.
    stall_factor : float
        After a pass stalled at relief, the thickness is at most this fraction of its.
    fill_target : float
        The bucket's heaped capacity a pass aims to fill, fraction.
    swell : float
        Loose / bank volume assumed for the capacity (the contents model's, `controller.fill`).
    drag_min_m : float
        A drag shorter than this is lengthened to it where the ground allows, m.
    wall_margin_m : float
        The drag starts this far inside the far wall, m.
    lift_clear_m : float
        The lift ends with the bucket this far above the highest known ground, m.
    rough_clearance_m : float
        Roughing passes keep their path this far above the design's lowest point (the
        bottom), m: the tracking error under load (in the drag the tool point dips up to
        ≈ 0.1 m below its setpoint at the default speed,
        `digloop.experiment.DigSummary.tracking_max_m`). The walls above it are roughed to
        the design.
    min_cut_m3 : float
        A pass is planned only if its nominal path cuts at least this bank volume where the
        ground stands above the design by more than it may, m³ (else its ground is left out,
        ``unreachable``).
    curl_phis_deg : tuple of float
        Steeper drag bucket angles tried where the site's does not let the drag reach the near
        wall, degrees (`_fitted`): the curl starts at ≈ 37° up from −120°, ≈ 47° from −130°,
        ≈ 56° from −140° (the default machine), so the steeper angle follows a 45° wall.
    wall_clear_m : float
        Where the design is held looser above than below (the walls), a pass's path keeps
        this far above it, m: across a wall the tracking error is as large as along the
        bottom, and the overdig limit is the bottom's tolerance.
    lead_m, lead_from_m, lead_full_m : float
        A pass's path is checked against the design this much nearer the machine too, m
        (`lead_at`): along the drag the tool point comes to run ahead of its setpoint towards
        the machine, by ≈ 0.1 m at the end of a 1.8 m drag (loam, 0.35 m/s, none in its first
        metre), and the curl would start that far into the near wall. Drags up to
        ``lead_from_m`` get none of it, from ``lead_full_m`` all of it, linearly in between.
    lead_floor_m : float
        The lead every pass is checked with at least, whatever the drag's length, m (0: the
        ramp alone). In stiff clay the edge runs 0.1–0.3 m ahead at the drag's level on short
        drags too (`measured_lead`, `digloop.site.PassSummary.lead_m`); a floor of the site's
        largest recent lead left the near wall unreachable on the rocky site (a rock's push
        is no lead), so none is set by default.
    finish_speed_frac : float
        The finishing passes (what roughing left, to the design) run at this fraction of the
        plan's speed: the lag, and with it the tracking error, scales with the speed.
    grade_force_frac : float or None
        A pass whose cut is expected to need a median drag force P̂ above this fraction of
        ``bucket_force_n`` runs its phases near the design slower, × grade_force_frac ·
        bucket_force_n / P̂ (`ForceModel.expected_n`), at least ``grade_speed_min_frac`` of
        the speed they would have (`_near_grade`): a pass that cuts to the design (a
        finishing pass, the last roughing layer) its penetration, drag and curl, any other its
        curl up the near wall. The fixed planner keeps its speeds. None (the default): off —
        on the same ground it takes a pass's overdig down, over a site's passes it did not
        (docs/site.md, "Where the overdig comes from").
    grade_speed_min_frac : float
        See ``grade_force_frac``.
    line_start_fracs : tuple of float
        The approach starts up the penetration's line, the first of these fractions of the
        reach from the pre-entry point that the machine reaches (`_line_start`; e.g. (0.05,
        0.035, 0.025)); empty (the default): `DigPlan.for_machine`'s start, straight above it.
    reach_m : float
        The machine's reach at ground, m (`kinematics.working_range`): the default plan speed
        scales with it (`controller.trajectory.DigPlan.for_machine`).
    working_range : dict or None
        The machine's `kinematics.working_range`, kept (a plan built without it computes it:
        most of a plan's cost).
    plan_fields : dict
        Further `DigPlan.for_machine` fields for every pass.
    """

    bucket_force_n: float
    fixed_depth_m: float | None = None
    first_depth_m: float = 0.15
    depth_min_m: float = 0.08
    depth_max_m: float = 0.35
    force_frac: float = 0.45
    stall_factor: float = 0.7
    fill_target: float = 0.9
    swell: float = _SWELL
    drag_min_m: float = 0.6
    wall_margin_m: float = 0.045
    lift_clear_m: float = 0.3
    rough_clearance_m: float = 0.12
    min_cut_m3: float = 0.01
    curl_phis_deg: tuple[float, ...] = (-130.0, -140.0)
    lead_m: float = 0.12
    wall_clear_m: float = 0.04
    lead_from_m: float = 0.6
    lead_full_m: float = 1.8
    lead_floor_m: float = 0.0
    finish_speed_frac: float = 0.45
    grade_force_frac: float | None = None
    grade_speed_min_frac: float = 0.3
    line_start_fracs: tuple[float, ...] = ()
    reach_m: float = 10.0
    working_range: dict | None = field(default=None, compare=False)
    plan_fields: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        for name in ("bucket_force_n", "first_depth_m", "depth_min_m", "depth_max_m", "force_frac",
                     "stall_factor", "fill_target", "swell", "drag_min_m", "finish_speed_frac",
                     "grade_speed_min_frac", "reach_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name}: must be a finite number > 0, got {v!r}")
        if self.fixed_depth_m is not None and not (math.isfinite(self.fixed_depth_m) and self.fixed_depth_m > 0.0):
            raise ValueError(f"fixed_depth_m: must be None or a finite number > 0, got {self.fixed_depth_m!r}")
        if self.grade_force_frac is not None and not (math.isfinite(self.grade_force_frac) and self.grade_force_frac > 0.0):
            raise ValueError(f"grade_force_frac: must be None or a finite number > 0, got {self.grade_force_frac!r}")
        if not all(isinstance(f, (int, float)) and math.isfinite(f) and f > 0.0 for f in self.line_start_fracs):
            raise ValueError(f"line_start_fracs: must be finite numbers > 0, got {self.line_start_fracs!r}")
        if self.depth_min_m > self.depth_max_m:
            raise ValueError(f"depth_max_m: must be ≥ depth_min_m ({self.depth_min_m}), got {self.depth_max_m}")

    def lead_at(self, drag_m: float) -> float:
        """How far ahead of its setpoint the tool point may be at the end of a drag ``drag_m``
        long, m (``lead_m`` …)."""
        k = (drag_m - self.lead_from_m) / (self.lead_full_m - self.lead_from_m)
        return max(self.lead_m * (0.0 if k < 0.0 else (1.0 if k > 1.0 else k)), self.lead_floor_m)

    def thickness(self, model: ForceModel) -> tuple[float, str]:
        """The layer thickness to aim at, m, and why (``fixed``, ``first``, ``force``, ``stall``)."""
        if self.fixed_depth_m is not None:
            return self.fixed_depth_m, "fixed"
        d = model.depth_for(self.force_frac * self.bucket_force_n)
        why = "first" if d is None else "force"
        d = self.first_depth_m if d is None else d
        stall = self.stall_factor * model.stall_depth()
        if stall < d:
            d, why = stall, "stall"
        return min(max(d, self.depth_min_m), self.depth_max_m), why


class PassPlan(NamedTuple):
    """One pass as planned.

    Attributes
    ----------
    plan : DigPlan
        The dig the controller runs.
    level_m : float
        The drag's height, the layer's floor, m.
    thickness_m : float
        The known ground above the level at the drag's start (the layer's thickness), m.
    drag_from_m, drag_to_m : float
        The drag's ends in x (from the far end towards the machine), m.
    bank_m3 : float
        The bank volume the nominal path cuts from the known ground, m³.
    useful_m3 : float
        The part of it where the ground stood above the design by more than it may, m³.
    reason : str
        Why this thickness: ``fixed``, ``first``, ``force``, ``stall``, ``last`` (the roughing
        layer reaches its clearance above the design), or ``finish`` (a finishing pass, to the
        design at the finishing speed).
    unreachable : numpy.ndarray of bool, shape (n,)
        The nodes this planning left out (the ``skip`` given, and the levels no pass fitted):
        for a caller that wants to know; the next planning tries them again, on the ground
        as it then is.
    """

    plan: DigPlan
    level_m: float
    thickness_m: float
    drag_from_m: float
    drag_to_m: float
    bank_m3: float
    useful_m3: float
    reason: str
    unreachable: np.ndarray

    def mean_cut_m(self, width_m: float) -> float:
        """The mean thickness the nominal path cuts: ``bank_m3`` over ``width_m`` (the
        bucket's width) and the drag's length (at least 0.1 m), m (at least 1 cm) — the
        thickness `ForceModel` relates the drag force to."""
        return max(self.bank_m3 / (width_m * max(self.drag_from_m - self.drag_to_m, 0.1)), 0.01)


def _level(ground: KnownGround, design: DesignSurface, d_m: float, skip: np.ndarray) -> tuple[float, bool] | None:
    """The layer's floor for thickness ``d_m`` and whether it is the design's (None: at
    grade): equal layers from the highest ground left (but the nodes in ``skip``) down to the
    lowest design under it."""
    ex = design.excess_m(ground)
    left = design.left(ground) & ~skip
    if not np.any(left):
        return None
    # the top of the bulk left, not of the slivers along the walls: the height above which
    # `_TOP_FRAC` of the volume left lies
    h = ground.heights_m[left]
    order = np.argsort(h)[::-1]
    vol = np.cumsum(ex[left][order])
    top = float(h[order][min(int(np.searchsorted(vol, _TOP_FRAC * vol[-1])), vol.size - 1)])
    bottom = float(np.min(design.heights_m[left]))
    n = max(1, math.ceil((top - bottom) / d_m - 1e-9))
    level = top - (top - bottom) / n
    return level, n == 1


def _drag_span(ground: KnownGround, design: DesignSurface, level_m: float, cfg: PlannerConfig,
               width_m: float, capacity_m3: float, skip: np.ndarray) -> tuple[float, float, float] | None:
    """The drag at ``level_m``: (from, to, the farthest a drag may start), m — from the far
    end of the ground left above the level where the design lies at or below it, towards the
    machine while the bucket holds (None: nothing to cut at this level)."""
    xs, h, dz = ground.xs_m, ground.heights_m, design.heights_m
    cut = design.left(ground) & (h > level_m + 0.25 * design.tolerance_m) & (dz <= level_m + 1e-9) & ~skip
    if not np.any(cut):
        return None
    far = int(np.nonzero(cut)[0][-1])
    # from the far end towards the machine while the design lies at or below the level and
    # the ground to cut does not break off for longer than `_GAP_M` (a drag through air to
    # the next stretch is that stretch's own pass, a short one)
    inside = dz <= level_m + 1e-9
    gap_cells = int(_GAP_M / ground.dx_m)
    near, gap = far, 0
    while near > 0 and inside[near - 1]:
        gap = 0 if cut[near - 1] else gap + 1
        if gap > gap_cells:
            break
        near -= 1
    reach = near  # a short drag may run on through air to here
    while near < far and not cut[near]:
        near += 1
    hold = cfg.fill_target * capacity_m3 / cfg.swell
    cells = np.maximum(h[near:far + 1] - level_m, 0.0) * width_m * ground.dx_m
    vol = np.cumsum(cells[::-1])  # from the far end towards the machine
    k = max(int(np.searchsorted(vol, hold, side="right")) - 1, 0)  # the last cell the bucket still holds
    x_from = float(xs[far]) - cfg.wall_margin_m
    x_to = float(xs[far - k])
    if x_from - x_to < cfg.drag_min_m:
        x_to = max(float(xs[reach]), x_from - cfg.drag_min_m)
    top = far  # a short drag may start back to here, through air, where the design allows
    while top < xs.size - 1 and inside[top + 1]:
        top += 1
    x_top = float(xs[top]) - cfg.wall_margin_m
    if np.any(design.left(ground)[top + 1:] & ~skip[top + 1:]):
        x_from = x_top  # ground left on the far wall above the level: penetrate along the wall
    return x_from, x_to, x_top


def _path(plan: DigPlan, offset_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The plan's tool path at depth offset ``offset_m``, `_CHECK_STEPS` points evenly in s, m."""
    return sample_xy(plan, np.linspace(0.0, 1.0, _CHECK_STEPS), offset_m)


def _fits(path: tuple[np.ndarray, np.ndarray], ground: KnownGround, design: DesignSurface, lead_m: float = 0.0,
          wall_clear_m: float = 0.0) -> bool:
    """Whether a tool path (`_path`) stays on or above the design, and above it ``lead_m``
    nearer the machine too (the tool point runs ahead of its setpoint towards the machine by up
    to that at the drag's end): the tolerance is left to the tracking error."""
    x, y = path
    floor = np.maximum(np.interp(x, ground.xs_m, design.heights_m), np.interp(x - lead_m, ground.xs_m, design.heights_m))
    # where the design is held loosely above (the walls, above the bottom, or above the floor a
    # roughing target is floored at) the path keeps `wall_clear_m` off it:
    # the curl there runs across the tracking error's direction, and the overdig tolerance is the bottom's
    on_wall = (design.above_m > design.tolerance_m) & (design.heights_m > float(np.min(design.heights_m)) + 1e-9)
    loose = np.interp(x, ground.xs_m, on_wall.astype(float)) > 0.0
    return bool(np.all(y >= floor + np.where(loose, wall_clear_m, 0.0) - 1e-9))


def _expected_cut(path: tuple[np.ndarray, np.ndarray], ground: KnownGround, target: DesignSurface,
                  width_m: float) -> tuple[float, float]:
    """The bank volume a plan's nominal path (`_path`) would cut from ``ground``, m³, and the
    part of it where the ground stands above ``target`` by more than it may (what the pass is
    for)."""
    after = ground.traced(*path)
    dh = (ground.heights_m - after.heights_m) * width_m * ground.dx_m
    return float(np.sum(dh)), float(np.sum(dh[target.left(ground)]))


def _deepest_fit(plan: DigPlan, ground: KnownGround, design: DesignSurface, deepen_m: float, lead_m: float,
                 wall_clear_m: float) -> DigPlan:
    """``plan`` with the deepest adjustment, at most ``deepen_m``, whose path still fits the
    design (in tenths of ``deepen_m``; none at all if none fits)."""
    for k in range(10, 0, -1):
        off = deepen_m * k / 10
        if _fits(_path(plan, off), ground, design, lead_m, wall_clear_m):
            return replace(plan, deepen_max_m=off)
    return replace(plan, deepen_max_m=0.0)


def _build(m: Machine, ground: KnownGround, target: DesignSurface, level_m: float, x_from: float, x_to: float,
           cfg: PlannerConfig, deepen_m: float, drag_phi_rad: float | None, speed_frac: float = 1.0) -> DigPlan:
    """The dig plan of a pass: penetrate to ``level_m`` at ``x_from``, drag to ``x_to``; if the
    machine cannot reach it with an envelope's raise, without one."""
    alpha = cfg.plan_fields.get("penetrate_angle_rad", math.radians(45.0))
    cot = 1.0 / math.tan(alpha)
    # the ground the penetration starts from: where its line, up from the drag's start at the
    # penetration angle, leaves the ground still to be cut (above ``target`` by more than it
    # may stand) for the last time; none (a drag that starts in air): just above the level
    t = np.arange(0.0, _PENETRATION_RUN_M, ground.dx_m)
    line = level_m + t * math.tan(alpha)
    xs = x_from + t
    to_cut = np.interp(xs, ground.xs_m, target.left(ground).astype(float)) > 0.0
    in_ground = (line <= np.interp(xs, ground.xs_m, ground.heights_m)) & (to_cut | (t <= ground.dx_m))
    g = level_m + float(t[np.nonzero(in_ground)[0][-1]]) * math.tan(alpha) if np.any(in_ground) else level_m
    g = max(g, level_m + _AIR_START_M)
    depth = g - level_m
    top = float(np.max(ground.heights_m))
    kw = dict(cfg.plan_fields)
    kw.setdefault("lift_height_m", max(0.3, top + cfg.lift_clear_m - g))
    if cfg.working_range is not None:
        kw.setdefault("working_range", cfg.working_range)
    if speed_frac != 1.0:
        kw["speed_mps"] = speed_frac * kw.get("speed_mps", DEFAULT_SPEED_FRAC_OF_REACH * cfg.reach_m)
    common = dict(entry_x_m=x_from + depth * cot, depth_m=depth, drag_length_m=max(x_from - x_to, 0.05),
                  ground_y_m=g, drag_phi_rad=drag_phi_rad, deepen_max_m=deepen_m, **kw)
    raise_m = min(0.85 * depth, _RAISE_MAX_M)
    try:
        # the plan's own offset range (validated over the whole path): the adjustments', not
        # `DigPlan.for_machine`'s 0.3 × a depth that here may run from the top of a wall
        return DigPlan.for_machine(m, raise_max_m=raise_m, depth_offset_max_m=min(0.3 * depth, raise_m), **common)
    except PlanError:  # a raise out of reach (a penetration from high on the far wall): none
        return DigPlan.for_machine(m, raise_max_m=0.0, depth_offset_max_m=0.0, **common)


def plan_pass(m: Machine, ground: KnownGround, design: DesignSurface, model: ForceModel, cfg: PlannerConfig,
              drag_phi_rad: float | None = None, skip: np.ndarray | None = None) -> PassPlan | None:
    """The next pass (None: the ground is at grade, or nothing left can be reached).

    Parameters
    ----------
    m : kinematics.Machine
        The machine (its bucket width and capacity size the drag).
    ground : KnownGround
        What the controller knows of the ground.
    design : DesignSurface
        The design, on ``ground``'s grid.
    model : ForceModel
        The site's passes so far.
    cfg : PlannerConfig
    drag_phi_rad : float, optional
        The drag's bucket angle (the site's); None lets `DigPlan.for_machine` choose.
    skip : numpy.ndarray of bool, shape (n,), optional
        Nodes not to plan for (ground an earlier pass was planned to cut and could not reach).

    Notes
    -----
    A level whose ground no pass fits (the drag shortened at its near end down to nothing) is
    left out (its nodes added to the plan's ``unreachable``) and the next level tried.
    """
    skip = np.zeros(ground.heights_m.shape, dtype=bool) if skip is None else np.array(skip, dtype=bool)
    d, why = cfg.thickness(model)
    # roughing keeps its path `rough_clearance_m` above the design; what it leaves, finishing
    # passes take at the finishing speed
    rough = design.floored(float(np.min(design.heights_m)) + cfg.rough_clearance_m)
    while True:
        lv = _level(ground, rough, d, skip)
        target, speed, kind = rough, 1.0, why
        if lv is None:
            lv = _level(ground, design, d, skip)
            target, speed, kind = design, cfg.finish_speed_frac, "finish"
        if lv is None:
            return None
        level, last = lv
        span = _drag_span(ground, target, level, cfg, m.bucket_width_m, m.bucket_capacity_m3, skip)
        aimed = _aimed(ground, target, level, skip)
        if span is None:  # the level's ground lies beyond the design's reach at that level
            out = aimed & (target.heights_m > level)
        else:
            reason = "last" if last and kind not in ("fixed", "finish") else kind
            if span[0] - span[1] < cfg.drag_min_m and kind != "fixed":
                # a wall's sliver: the curl cuts it, along the wall, at the finishing speed
                speed, reason = cfg.finish_speed_frac, "finish"
            pp = _fitted(m, ground, target, cfg, level, span, d, drag_phi_rad, speed, reason, skip)
            if pp is not None:
                return _near_grade(_line_start(pp, ground, target, cfg), model, cfg, m.bucket_width_m)
            xs = ground.xs_m
            out = aimed & (xs >= span[1] - _GAP_M) & (xs <= span[0] + 0.1)
        # leave out the ground this level aimed at (all of it above the level if that is none:
        # every round leaves out something, so the planning ends)
        skip |= out if np.any(out) else aimed


def _line_start(pp: PassPlan, ground: KnownGround, target: DesignSurface, cfg: PlannerConfig) -> PassPlan:
    """``pp`` with its approach coming down the penetration's own line from
    ``cfg.line_start_fracs`` of the reach above the pre-entry point (`DigPlan.for_machine`'s start is straight above
    it), if that path still fits ``target``.

    The tool point lags its setpoint by ≈ 0.1 m in the approach at full speed; where the
    approach turns into the penetration it cuts the corner towards the inside, and a
    penetration along the far wall has the wall there (0.04 m below the design, loam and
    gravel, before). A straight approach has no corner."""
    if not cfg.line_start_fracs:
        return pp
    p = pp.plan
    a = p.penetrate_angle_rad
    x0, y0 = p.entry_x_m + p.clearance_m / math.tan(a), p.ground_y_m + p.clearance_m
    for frac in cfg.line_start_fracs:  # far out on the line the stick may be at its stroke's end
        run = frac * cfg.reach_m
        try:
            plan = replace(p, start_x_m=x0 + run * math.cos(a), start_y_m=y0 + run * math.sin(a))
        except PlanError:  # out of the machine's reach
            continue
        if _fits(_path(plan), ground, target, cfg.lead_at(pp.drag_from_m - pp.drag_to_m), cfg.wall_clear_m):
            return pp._replace(plan=plan)
    return pp


def _near_grade(pp: PassPlan, model: ForceModel, cfg: PlannerConfig, width_m: float) -> PassPlan:
    """``pp`` with its phases near the design slowed for the force its cut is expected to
    need (`PlannerConfig.grade_force_frac`): a pass that cuts to the design (a finishing
    pass, the last roughing layer) in its penetration, drag and curl, any other pass in its
    curl, which runs up the near wall roughed to the design.

    Under load the tool point dips below its setpoint where the penetration turns into the
    drag, and runs ahead of it and below it into the curl: the servo's error builds while
    the soil holds the bucket up on entry, and overshoots once the soil gives (in stiff clay
    0.05–0.08 m below a finishing drag's level at the finishing speed, 0.1–0.3 m ahead of it
    on the near wall). Both grow with the speed and with the force, so there the speed is cut
    in proportion to the force the site's own passes say the cut will need (`ForceModel`);
    the lighter cuts (loam's) keep their speed, and a roughing pass its drag's."""
    if cfg.grade_force_frac is None or cfg.fixed_depth_m is not None or model.line() is None:
        return pp
    force_n = model.expected_n(pp.mean_cut_m(width_m))
    k = min(1.0, max(cfg.grade_force_frac * cfg.bucket_force_n / force_n, cfg.grade_speed_min_frac))
    if k >= 1.0:
        return pp
    k = float(k)
    fracs = (k, k, k) if pp.reason in ("finish", "last") else (1.0, 1.0, k)
    try:
        return pp._replace(plan=replace(pp.plan, phase_speed_frac=fracs))
    except PlanError:  # speed ramps longer than the approach or the lift: as planned
        return pp


def _deepen_m(ground: KnownGround, target: DesignSurface, level_m: float, x_from_m: float, x_to_m: float,
              thickness_m: float) -> float:
    """How deep the envelope logic may deepen a drag at ``level_m`` from ``x_from_m`` to
    ``x_to_m``, m: down to 2 cm above the tolerance below the lowest design within 0.5 m of the
    drag, and at most 0.7 of the layer's ``thickness_m``."""
    under = (ground.xs_m >= x_to_m - 0.5) & (ground.xs_m <= x_from_m + 0.5)
    room = level_m - float(np.min(target.heights_m[under] if np.any(under) else target.heights_m)) + target.tolerance_m
    return float(min(max(room - 0.02, 0.0), 0.7 * thickness_m))


def pass_for(m: Machine, ground: KnownGround, design: DesignSurface, cfg: PlannerConfig, level_m: float,
             drag_from_m: float, drag_to_m: float, drag_phi_rad: float | None = None, speed_frac: float = 1.0,
             reason: str = "given") -> PassPlan:
    """The pass with these parameters, as `plan_pass` would build it: penetrate to ``level_m``
    at ``drag_from_m``, drag to ``drag_to_m`` at bucket angle ``drag_phi_rad`` (None: the
    machine's choice) and ``speed_frac`` of the plan speed; the envelope logic's deepening
    limited to what still keeps the path on the design (`_deepest_fit`). Unlike `plan_pass` it
    does not check the path against the design: a pass may cut into it (a policy's choice,
    `digloop.gym.SiteEnv`, which scores it).

    Raises
    ------
    controller.trajectory.PlanError
        The pass is out of the machine's reach, or its drag shorter than 5 cm.
    """
    if not drag_from_m - drag_to_m > 0.05:
        raise PlanError("drag_length_m", f"the drag from x = {drag_from_m:.3f} m to {drag_to_m:.3f} m is shorter than 0.05 m",
                        "drag")
    thickness = max(ground.at(drag_from_m) - level_m, 0.0)
    deepen = _deepen_m(ground, design, level_m, drag_from_m, drag_to_m, thickness)
    plan = _build(m, ground, design, level_m, drag_from_m, drag_to_m, cfg, deepen, drag_phi_rad, speed_frac)
    lead = cfg.lead_at(drag_from_m - drag_to_m)
    cut, useful = _expected_cut(_path(plan), ground, design, m.bucket_width_m)
    plan = _deepest_fit(plan, ground, design, deepen, lead, cfg.wall_clear_m)
    return PassPlan(plan, level_m, thickness, drag_from_m, drag_to_m, cut, useful, reason,
                    np.zeros(ground.heights_m.shape, dtype=bool))


def measured_lead(plan: DigPlan, level_m: float, edge_x_m, edge_y_m, band_m: float = 0.05) -> float:
    """How much nearer the machine (smaller x) the cutting edge's sensed path (``edge_x_m``,
    ``edge_y_m``) went within ``band_m`` above the drag's level ``level_m`` than the plan's
    nominal path did, m (NaN: neither went there): the tool point's lead over its setpoint at
    the drag's end and into the curl, as the site's ground makes it (`PlannerConfig.lead_m`,
    ``lead_floor_m``)."""
    px, py = _path(plan)
    ex, ey = np.asarray(edge_x_m, dtype=float), np.asarray(edge_y_m, dtype=float)
    planned, sensed = px[py <= level_m + band_m], ex[ey <= level_m + band_m]
    if planned.size == 0 or sensed.size == 0:
        return math.nan
    return float(np.min(planned) - np.min(sensed))


def _aimed(ground: KnownGround, target: DesignSurface, level_m: float, skip: np.ndarray) -> np.ndarray:
    """The nodes a pass at ``level_m`` aims at: the ground left above the level and the target."""
    return target.left(ground) & (ground.heights_m >= level_m - 1e-9) & ~skip


def _fitted(m: Machine, ground: KnownGround, target: DesignSurface, cfg: PlannerConfig, level: float,
            span: tuple[float, float, float], d: float, drag_phi_rad: float | None, speed: float, reason: str,
            skip: np.ndarray) -> PassPlan | None:
    """The pass at ``level`` over ``span`` that cuts the most of what is left (`_expected_cut`)
    among the site's drag bucket angle and, for a finishing pass or a short one (a wall's
    sliver), the steeper ones of ``cfg.curl_phis_deg`` (their curl starts up a steeper near
    wall), each with its drag shortened at the near end until its path
    fits ``target`` (`_fits`); None: none fits, or none cuts ``cfg.min_cut_m3``."""
    best: PassPlan | None = None
    trim = reason == "finish" or span[0] - span[1] < cfg.drag_min_m  # a finishing pass, or a wall's sliver
    steeper = tuple(math.radians(a) for a in cfg.curl_phis_deg) if trim else ()
    for phi in (drag_phi_rad, *steeper, None):  # None: the machine's widest-margin angle, the last resort
        pp = _fitted_at(m, ground, target, cfg, level, span, d, phi, speed, reason, skip)
        if pp is not None and (best is None or pp.useful_m3 > best.useful_m3):
            best = pp
        if best is not None and (best.drag_to_m - span[1] < _END_STEP_M or phi is None or not steeper):
            break  # the drag reaches as far as the ground asks, or no other angle is to be tried
    return best if best is not None and best.useful_m3 >= cfg.min_cut_m3 else None


def _fitted_at(m: Machine, ground: KnownGround, target: DesignSurface, cfg: PlannerConfig, level: float,
               span: tuple[float, float, float], d: float, drag_phi_rad: float | None, speed: float, reason: str,
               skip: np.ndarray) -> PassPlan | None:
    """`_fitted` at one drag bucket angle (None: the machine's choice): the longest drag from
    ``span``'s start that fits, its end found by bisection (a shorter drag fits where a
    longer one does, to `_END_STEP_M`)."""
    x_from0, x_to0, x_from_max = span
    hold = cfg.fill_target * m.bucket_capacity_m3 / cfg.swell
    deepen = _deepen_m(ground, target, level, x_from0, x_to0, d)

    def attempt(x_to: float):
        x_from = x_from0 if x_from0 - x_to >= cfg.drag_min_m else min(x_to + cfg.drag_min_m, x_from_max)
        if x_from - x_to <= 0.05:
            return None
        try:
            plan = _build(m, ground, target, level, x_from, x_to, cfg, deepen, drag_phi_rad, speed)
        except PlanError:  # out of the machine's reach
            return None
        lead = cfg.lead_at(x_from - x_to)
        path = _path(plan)
        if not _fits(path, ground, target, lead, cfg.wall_clear_m):
            return None
        cut, useful = _expected_cut(path, ground, target, m.bucket_width_m)
        if cut > hold and x_from - x_to > cfg.drag_min_m:  # more than the bucket holds
            return None
        return plan, x_from, x_to, lead, cut, useful

    found = attempt(x_to0)
    if found is None:
        # the first end that fits on a coarse scan towards the start (a short drag slides back,
        # `attempt`), then bisection back towards the failing one
        # the drag must end short of where it starts: a short span's drag starts further out
        # (`attempt`), so its end may move out as far, for the curl to take a wall's sliver
        lo, last = x_to0, max(x_from0, min(x_to0 + cfg.drag_min_m, x_from_max)) - 0.05
        step = min(_SCAN_STEP_M, max((last - x_to0) / 4.0, _END_STEP_M))
        for hi in np.arange(x_to0 + step, last + 1e-9, step):
            found = attempt(float(hi))
            if found is not None:
                break
            lo = float(hi)
        while found is not None and hi - lo > _END_STEP_M:
            mid = 0.5 * (lo + hi)
            better = attempt(mid)
            if better is None:
                lo = mid
            else:
                hi, found = mid, better
    if found is None:
        return None
    plan, x_from, x_to, lead, cut, useful = found
    plan = _deepest_fit(plan, ground, target, deepen, lead, cfg.wall_clear_m)
    return PassPlan(plan, level, ground.at(x_from) - level, x_from, x_to, cut, useful, reason, skip.copy())

