"""A dig in task space: approach, penetrate, drag, curl, lift (Hemami et al. 1999, §5).

Hemami's automatic dig drags the bucket at constant velocity and constant bucket orientation;
this module builds that path for a machine, validates it once, and samples it every tick.

The path
--------
Every phase is a straight segment in the space (Hx, Hy, a3·φ): H the bucket joint, φ the bucket
angle (bucket joint → cutting edge, from +x), a3 the bucket line length. The tool point (the
cutting edge) is P = H + a3·(cos φ, sin φ) (Hemami eq. 7). Path length is measured in that space,

    dℓ = √(dHx² + dHy² + (a3·dφ)²),

so where φ is constant (penetrate, drag) ℓ is the tool point's arc length in (x, y), and where
only φ changes it is the arc the cutting edge sweeps about the bucket joint (the rotation is
counted through the equivalent length a3·|Δφ|). Progress is s = ℓ / ℓ_total of the nominal plan
(depth offset 0); a depth offset stretches the affected phases but keeps each phase's s-interval,
so s stays comparable between digs (the envelope is indexed by it).

Phases (tool point P, ground at y = g, penetration angle α below horizontal towards the machine):

1. approach: from the start pose to the pre-entry pose P = (x_e + c·cot α, g + c), φ = φ_drag;
2. penetrate: along the line of angle α to P = (x_e − D·cot α, g − D), D = depth + offset;
3. drag: horizontally towards the machine by the drag length, φ = φ_drag, constant speed;
4. curl: φ decreases by the curl angle (bucket curl = q3 decreasing) while H rises by the curl
   lift;
5. lift: H rises vertically until every point within a3 of H (the whole bucket) is the lift
   height above the ground.

Speed profile: the path speed dℓ/dt is v·k(ℓ) with a raised-cosine ramp in time of duration
``accel_time_s`` at both ends (v(t) = v/2·(1 − cos(π t / T_a)), so the acceleration is
continuous and zero at rest); ``speed_scale`` multiplies the speed.
"""

from __future__ import annotations

import math
from bisect import bisect_left
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from kinematics.geometry import fk_jac, ik_linkage, joint_angle_linkage, lengths_and_arms_linkage, ram_length_linkage
from kinematics.linalg import solve3
from kinematics.machine import Linkage, Machine

from .types import finite3, record

PHASES = ("approach", "penetrate", "drag", "curl", "lift")
# Joint angles this far beyond the stroke-limited range still count as reachable (round-off).
_Q_TOL_RAD = 1e-9
# Validation samples the path at least this densely in ℓ, m.
_CHECK_STEP_M = 0.01


class PlanError(ValueError):
    """A dig plan that cannot be built: ``field`` names the parameter (or parameters, joined by
    ``/``) most responsible, ``phase`` the phase of the path that fails (None for a plain range
    check); the message starts with the field, as every configuration error here does."""

    def __init__(self, field: str, problem: str, phase: str | None = None) -> None:
        super().__init__(f"{field}: {problem}")
        self.field = field
        self.phase = phase


class Setpoint(NamedTuple):
    """One sample of the dig path; plain floats.

    Attributes
    ----------
    s : float
        Path progress in [0, 1] (nominal plan).
    phase : str
        One of `PHASES`.
    x_m, y_m, phi_rad : float
        Tool-point pose (φ the bucket angle).
    tangent_rad : float
        Direction of the tool point's path in (x, y), from +x.
    path_speed_mps : float
        dℓ/dt (speed profile × speed_scale).
    xd_mps, yd_mps, phid_radps : float
        Tool-point velocity and bucket angular velocity.
    q_rad, qd_radps : tuple of 3 float
        Joint angles (closed-form IK) and joint rates q̇ = J⁻¹ ẋ.
    ram_length_m, ram_rate_mps : tuple of 3 float
        Ram lengths and dL/dt = dL/dq · q̇ (servo feed-forward).
    ik_ok : bool
        False when IK failed here: the other fields then are the last valid setpoint's.
    """

    s: float
    phase: str
    x_m: float
    y_m: float
    phi_rad: float
    tangent_rad: float
    path_speed_mps: float
    xd_mps: float
    yd_mps: float
    phid_radps: float
    q_rad: tuple[float, float, float]
    qd_radps: tuple[float, float, float]
    ram_length_m: tuple[float, float, float]
    ram_rate_mps: tuple[float, float, float]
    ik_ok: bool = True


@dataclass(frozen=True, slots=True)
class DigPlan:
    """A validated dig path for one machine (see the module docstring for the geometry).

    Build it with `DigPlan.for_machine`; the plain constructor validates too.

    Parameters
    ----------
    linkage, q_ref, q_min, q_max, ground_y_m
        From the `Machine` (linkage constants, IK branch reference, stroke-limited joint range).
    start_x_m, start_y_m, start_phi_rad : float
        Tool pose where the approach starts.
    entry_x_m : float
        Where the penetration line meets the ground, m.
    depth_m : float
        Cut depth of the drag below the ground, m (> 0).
    drag_length_m : float
        Horizontal drag towards the machine, m (> 0).
    drag_phi_rad : float
        Bucket angle held during penetrate and drag, rad.
    penetrate_angle_rad : float
        Angle of the penetration line below horizontal (heading towards the machine), in (0, π/2].
    clearance_m : float
        Height of the pre-entry point above the ground, m (≥ 0).
    curl_rad : float
        Bucket rotation of the curl phase (φ decreases by it), rad (> 0).
    curl_lift_m : float
        Rise of the bucket joint during the curl, m (≥ 0).
    lift_height_m : float
        Final clearance of the whole bucket (the circle of radius a3 about H) above ground, m.
    speed_mps : float
        Nominal path speed dℓ/dt, m/s (> 0).
    accel_time_s : float
        Duration of the raised-cosine speed ramps at the start and the end, s (> 0).
    depth_offset_max_m : float
        The path must stay reachable for depth offsets in ±this, m (≥ 0, < ``depth_m``).
    raise_max_m, deepen_max_m : float or None
        How far an adjustment may raise the cut (a negative depth offset) and deepen it, m; the
        path must stay reachable at both. None: ``depth_offset_max_m``. ``raise_max_m`` <
        ``depth_m``, so the drag stays below the ground.
    phase_speed_frac : tuple of 3 float
        The path speed in the penetrate, drag and curl phases as fractions of ``speed_mps``,
        each in (0, 1] (a site's planner slows the phases that run near the design,
        `controller.passes`); the approach and the lift, which hold the speed ramps, run at
        ``speed_mps``. The speed steps at the phases' ends.

    Raises
    ------
    PlanError
        A ValueError naming the field at fault (``field``, and the failing ``phase`` if a path
        check failed): a non-finite or out-of-range number, or a path (at any depth
        offset in ±``depth_offset_max_m``) that leaves reach or the stroke-limited joint range.
    """

    linkage: Linkage
    q_ref: tuple[float, float, float]
    q_min: tuple[float, float, float]
    q_max: tuple[float, float, float]
    ground_y_m: float
    start_x_m: float
    start_y_m: float
    start_phi_rad: float
    entry_x_m: float
    depth_m: float
    drag_length_m: float
    drag_phi_rad: float
    penetrate_angle_rad: float = math.radians(45.0)
    clearance_m: float = 0.3
    curl_rad: float = 1.0
    curl_lift_m: float = 0.15
    lift_height_m: float = 0.3
    speed_mps: float = 0.8
    accel_time_s: float = 0.4
    depth_offset_max_m: float = 0.1
    raise_max_m: float | None = None
    deepen_max_m: float | None = None
    phase_speed_frac: tuple[float, float, float] = (1.0, 1.0, 1.0)
    # derived (nominal plan): cumulative s at the phase ends and the phase lengths, m
    s_ends: tuple[float, ...] = field(init=False)
    lengths_m: tuple[float, ...] = field(init=False)
    length_m: float = field(init=False)
    # derived constants of `_nodes`: cot α, a3·cos φ_drag, a3·sin φ_drag, the start node
    _node_consts: tuple[float, float, float, Node] = field(init=False, repr=False, compare=False)
    # the nodes of the nominal plan (depth offset 0), which the tick samples most of the time
    _nodes0: tuple[Node, ...] = field(init=False, repr=False, compare=False)
    _phase_k: tuple[float, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = (
            "ground_y_m", "start_x_m", "start_y_m", "start_phi_rad", "entry_x_m", "depth_m",
            "drag_length_m", "drag_phi_rad", "penetrate_angle_rad", "clearance_m", "curl_rad",
            "curl_lift_m", "lift_height_m", "speed_mps", "accel_time_s", "depth_offset_max_m",
        )
        for name in names:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise PlanError(name, f"must be a finite number, got {v!r}")
        for name in ("depth_m", "drag_length_m", "curl_rad", "speed_mps", "accel_time_s"):
            if getattr(self, name) <= 0.0:
                raise PlanError(name, f"must be > 0, got {getattr(self, name)!r}")
        for name in ("clearance_m", "curl_lift_m", "lift_height_m", "depth_offset_max_m"):
            if getattr(self, name) < 0.0:
                raise PlanError(name, f"must be >= 0, got {getattr(self, name)!r}")
        if not 0.0 < self.penetrate_angle_rad <= math.pi / 2:
            raise PlanError("penetrate_angle_rad", f"must be in (0, π/2], got {self.penetrate_angle_rad!r}")
        for name in ("raise_max_m", "deepen_max_m"):
            v = getattr(self, name)
            if v is None:
                object.__setattr__(self, name, self.depth_offset_max_m)
            elif isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0.0):
                raise PlanError(name, f"must be a finite number >= 0, got {v!r}")
        k = self.phase_speed_frac
        if not (isinstance(k, tuple) and len(k) == 3
                and all(not isinstance(v, bool) and isinstance(v, (int, float)) and 0.0 < v <= 1.0 for v in k)):
            raise PlanError("phase_speed_frac", f"must be 3 numbers in (0, 1], got {k!r}")
        # the speed of each phase as a fraction of `speed_mps` (approach, …, lift)
        object.__setattr__(self, "_phase_k", (1.0, float(k[0]), float(k[1]), float(k[2]), 1.0))
        if self.raise_max_m >= self.depth_m:
            raise PlanError(
                "raise_max_m",
                f"must be < depth_m ({self.depth_m!r}) so the drag stays below the ground, got {self.raise_max_m!r}",
            )
        if self.depth_offset_max_m >= self.depth_m:
            raise PlanError(
                "depth_offset_max_m",
                f"must be < depth_m ({self.depth_m!r}) so the drag stays below the ground, got {self.depth_offset_max_m!r}",
            )
        a3 = self.linkage.a3
        object.__setattr__(self, "_node_consts", (
            math.cos(self.penetrate_angle_rad) / math.sin(self.penetrate_angle_rad),
            a3 * math.cos(self.drag_phi_rad),
            a3 * math.sin(self.drag_phi_rad),
            # H = P − a3·e(φ) (Hemami eq. 7)
            (self.start_x_m - a3 * math.cos(self.start_phi_rad), self.start_y_m - a3 * math.sin(self.start_phi_rad),
             self.start_phi_rad),
        ))
        nodes = _nodes(self, self.depth_m)
        object.__setattr__(self, "_nodes0", nodes)
        lengths = tuple(_seg_len(self, nodes[i], nodes[i + 1]) for i in range(5))
        total = sum(lengths)
        if 2.0 * self.speed_mps * self.accel_time_s / 2.0 > total:
            raise PlanError(
                "accel_time_s",
                f"the two speed ramps ({self.speed_mps * self.accel_time_s:.3f} m) are longer than the path ({total:.3f} m)",
            )
        ramp = 0.5 * self.speed_mps * self.accel_time_s
        if self._phase_k != (1.0,) * 5 and (lengths[0] < ramp or lengths[4] < ramp):
            # the ramps are timed at `speed_mps` (`advance`): they must lie in the approach and the lift
            raise PlanError("phase_speed_frac", f"the speed ramps ({ramp:.3f} m) reach beyond the approach "
                            f"({lengths[0]:.3f} m) or the lift ({lengths[4]:.3f} m)")
        ends, acc = [], 0.0
        for ln in lengths:
            acc += ln
            ends.append(acc / total)
        ends[-1] = 1.0
        object.__setattr__(self, "lengths_m", lengths)
        object.__setattr__(self, "length_m", total)
        object.__setattr__(self, "s_ends", tuple(ends))
        # the dig phases at every depth offset first: their failure is the one to report
        offsets = sorted({0.0, self.depth_offset_max_m, -self.depth_offset_max_m, self.deepen_max_m, -self.raise_max_m})
        for phases in ((1, 2, 3), (4, 0)):
            for off in offsets:
                _check_reachable(self, off, phases)

    @classmethod
    def for_machine(
        cls,
        m: Machine,
        *,
        entry_x_m: float | None = None,
        depth_m: float | None = None,
        drag_length_m: float | None = None,
        drag_phi_rad: float | None = None,
        speed_mps: float | None = None,
        curl_rad: float | None = None,
        lift_height_m: float | None = None,
        start: tuple[float, float, float] | None = None,
        working_range: dict[str, float] | None = None,
        raise_max_m: float | None = None,
        deepen_max_m: float | None = None,
        ground_y_m: float | None = None,
        **others: float,
    ) -> DigPlan:
        """A dig for machine ``m`` with defaults scaled to its working range.

        With R the reach at ground (``kinematics.working_range``): entry 0.7·R in front of the
        slew axis, depth 0.03·R, drag 0.2·R, clearance 0.03·R, curl lift 0.015·R, lift height
        0.03·R, speed 0.08·R per second (20-t, R ≈ 10 m: 0.3 m deep, 2 m drag, 0.8 m/s — inside
        the reference ranges 0.2–0.5 m and 0.5–1.5 m/s). The drag bucket angle, unless given, is
        the one (on a 5° grid) that keeps the drag farthest from the joint limits; the curl,
        unless given, is the largest on a 5° grid, at most 100°, that ends with the bucket ram
        twice the supervisor's stroke margin short of its end through the curl and the lift
        (`_curl_end_rad`), or failing that the largest that stays in the stroke. The
        start pose defaults to 0.05·R straight above the pre-entry point, bucket at the drag
        angle (a runner brings the machine there first). ``others`` passes further
        `DigPlan` fields (e.g. ``penetrate_angle_rad``, ``accel_time_s``). The range an
        envelope adjustment may move the cut (``raise_max_m``, ``deepen_max_m``), unless
        given, is `ADJUST_RAISE_FRAC` and `ADJUST_DEEPEN_FRAC` of the depth, or less where the
        path cannot reach that far (the drag angle and the curl are chosen at the plan's
        ±``depth_offset_max_m``, so the nominal path does not depend on it).

        ``working_range`` may pass a precomputed ``kinematics.working_range(m)``.
        ``ground_y_m``: the ground the cut is measured from (default the machine's, under its
        tracks), e.g. the floor an earlier pass left.
        """
        if working_range is None:
            from kinematics import working_range as _wr

            working_range = _wr(m)
        r = working_range["reach_at_ground_m"]
        lk = m.linkage
        ex = m.slew_axis_x_m + 0.7 * r if entry_x_m is None else entry_x_m
        d = 0.03 * r if depth_m is None else depth_m
        dl = 0.2 * r if drag_length_m is None else drag_length_m
        kw: dict[str, float] = {
            "clearance_m": 0.03 * r,
            "curl_lift_m": 0.015 * r,
            "lift_height_m": 0.03 * r if lift_height_m is None else lift_height_m,
            "speed_mps": 0.08 * r if speed_mps is None else speed_mps,
            "depth_offset_max_m": 0.3 * d,
        }
        kw.update(others)
        off = kw["depth_offset_max_m"]
        g = m.ground_y_m if ground_y_m is None else ground_y_m
        cot = 1.0 / math.tan(kw.get("penetrate_angle_rad", math.radians(45.0)))
        c = kw.get("clearance_m", 0.03 * r)
        x2 = ex - d * cot  # drag start
        if drag_phi_rad is None:
            pts = [(ex + c * cot, g + c), (x2, g - d - off), (x2, g - d + off), (x2 - dl, g - d - off), (x2 - dl, g - d + off)]
            if start is None:
                pts.append((ex + c * cot, g + c + 0.05 * r))
            drag_phi_rad = _widest_margin_phi(m, pts)
        if start is None:
            start = (ex + c * cot, g + c + 0.05 * r, drag_phi_rad)
        common = dict(
            linkage=lk, q_ref=m.q_ref, q_min=m.q_min, q_max=m.q_max, ground_y_m=g,
            start_x_m=start[0], start_y_m=start[1], start_phi_rad=start[2],
            entry_x_m=ex, depth_m=d, drag_length_m=dl, drag_phi_rad=drag_phi_rad, **kw,
        )
        if curl_rad is not None:
            return _with_adjustment_range(cls(curl_rad=curl_rad, **common), raise_max_m, deepen_max_m)
        q = ik_linkage(lk, x2 - dl, g - d - off, drag_phi_rad, m.q_ref)
        return _with_adjustment_range(_largest_curl_plan(cls, m, common, q), raise_max_m, deepen_max_m)


# `DigPlan.for_machine`: the range an envelope adjustment may move the cut, as fractions of the
# cut depth — enough to lift the drag over a rock as large as the cut (raise) and to follow
# ground well over half the cut depth lower than assumed (deepen) — tried in steps down to the
# plan's ±depth_offset_max_m where the path cannot reach that far.
ADJUST_RAISE_FRAC = 0.85
ADJUST_DEEPEN_FRAC = 0.7


def _with_adjustment_range(plan: DigPlan, raise_max_m: float | None, deepen_max_m: float | None) -> DigPlan:
    """``plan`` with the largest adjustment range (given, or the `ADJUST_*_FRAC` defaults scaled
    down in tenths) its path can reach; the plan's own ±depth_offset_max_m at least."""
    import dataclasses

    if raise_max_m is not None or deepen_max_m is not None:
        return dataclasses.replace(plan, raise_max_m=raise_max_m, deepen_max_m=deepen_max_m)
    base = plan.depth_offset_max_m
    for k in range(10, 0, -1):
        up = max(base, ADJUST_RAISE_FRAC * plan.depth_m * k / 10)
        down = max(base, ADJUST_DEEPEN_FRAC * plan.depth_m * k / 10)
        try:
            return dataclasses.replace(plan, raise_max_m=up, deepen_max_m=down)
        except PlanError:
            continue
    return plan


def _curl_end_rad(m: Machine) -> float:
    """Bucket angle q3 at which the bucket ram is 2 × `safety.STROKE_MARGIN_FRAC` of its stroke
    short of the stroke end that curling (q3 decreasing) runs into."""
    from .safety import STROKE_MARGIN_FRAC

    lk, c = m.linkage, m.cylinders[2]
    l_end = ram_length_linkage(lk, 2, m.q_min[2])
    clear = 2.0 * STROKE_MARGIN_FRAC * c.stroke_m
    inward = clear if abs(l_end - c.length_min_m) <= abs(l_end - c.length_max_m) else -clear
    q3 = joint_angle_linkage(lk, 2, l_end + inward, m.q_ref[2])
    return q3 if q3 == q3 else m.q_min[2]


def _widest_margin_phi(m: Machine, pts: list[tuple[float, float]]) -> float:
    """The bucket angle φ (5° grid, −180° … 0°) whose IK at the tool points ``pts`` keeps the
    joints farthest (as a fraction of each range) from their limits; the reference pose's φ if
    none reaches them all."""
    lk = m.linkage
    best, drag_phi_rad = -math.inf, m.q_ref[0] + m.q_ref[1] + m.q_ref[2]
    for k in range(-36, 1):
        phi = math.radians(5.0 * k)
        worst = math.inf
        for xx, yy in pts:
            q = ik_linkage(lk, xx, yy, phi, m.q_ref)
            for i in range(3):
                marg = min(q[i] - m.q_min[i], m.q_max[i] - q[i]) / (m.q_max[i] - m.q_min[i])
                worst = min(worst, marg) if marg == marg else -math.inf
        if worst > best:
            best, drag_phi_rad = worst, phi
    return drag_phi_rad


def _largest_curl_plan(cls: type[DigPlan], m: Machine, common: dict, q: tuple[float, float, float]) -> DigPlan:
    """The plan (``cls(curl_rad=…, **common)``) with the largest curl that keeps the bucket ram
    clear of its stroke end, ``q`` the joint angles at the end of the drag."""
    # the largest curl (100° down in 5° steps) whose curl and lift stay in range and keep
    # the bucket ram 2 × STROKE_MARGIN_FRAC of its stroke short of its end: the supervisor's
    # stroke margin stays free, with as much again for the ram's following error (the lift
    # holds φ while the arm rises, so q3 keeps falling after the curl)
    top = min(math.radians(100.0), q[2] - m.q_min[2]) if q[2] == q[2] else math.radians(100.0)
    top = max(top, math.radians(5.0))  # if even that fails, the error names the real culprit
    error: PlanError | None = None
    q3_end = _curl_end_rad(m)
    fallback: DigPlan | None = None
    for k in range(20):
        cr = top - math.radians(5.0) * k
        if cr <= 0.0:
            break
        try:
            plan = cls(curl_rad=cr, **common)
        except PlanError as e:
            if e.phase not in ("curl", "lift"):  # not the curl's fault: the error stands
                raise
            error = e
            continue
        if _keeps_bucket_clear(plan, q3_end):
            return plan
        fallback = fallback or plan
    if fallback is not None:  # no curl keeps the clearance: the largest that fits the stroke
        return fallback
    raise error if error is not None else PlanError("curl_rad", "no curl angle fits the bucket stroke")


def _keeps_bucket_clear(p: DigPlan, q3_end: float) -> bool:
    """``_lowest_bucket_angle(p) >= q3_end``, with the bucket angles of one numpy pass
    (`_poses_clear`) where every sample is surely reachable and the lowest is not within
    `_CLEAR_REL` of ``q3_end``; else the scalar function decides."""
    s0 = p.s_ends[2]
    ss = s0 + (1.0 - s0) * np.arange(101) / 100  # as _lowest_bucket_angle's s0 + (1 − s0)·k/100
    lo = math.inf
    for off in (0.0, p.depth_offset_max_m, -p.depth_offset_max_m):
        q3, clear = _poses_clear(p, ss, off)[2:]
        if not clear.all():
            return _lowest_bucket_angle(p) >= q3_end
        lo = min(lo, float(np.min(q3)))
    if abs(lo - q3_end) <= _CLEAR_REL:
        return _lowest_bucket_angle(p) >= q3_end
    return lo >= q3_end


def _lowest_bucket_angle(p: DigPlan) -> float:
    """The smallest q3 over the curl and lift phases at the depth offsets 0 and ±max."""
    lo = math.inf
    s0 = p.s_ends[2]
    for off in (0.0, p.depth_offset_max_m, -p.depth_offset_max_m):
        for k in range(101):
            lo = min(lo, _raw_sample(p, s0 + (1.0 - s0) * k / 100, off, 1.0).q_rad[2])
    return lo


# ---------------------------------------------------------------------------------------------
# Geometry on plain floats

Node = tuple[float, float, float]  # (Hx, Hy, φ)


def _nodes(p: DigPlan, depth_m: float) -> tuple[Node, Node, Node, Node, Node, Node]:
    """Bucket-joint position and bucket angle at the six phase boundaries for a cut depth
    (H = P − a3·e(φ), Hemami eq. 7)."""
    cot, ec, es, n0 = p._node_consts
    g = p.ground_y_m
    phd = p.drag_phi_rad
    n1 = (p.entry_x_m + p.clearance_m * cot - ec, g + p.clearance_m - es, phd)
    x2 = p.entry_x_m - depth_m * cot
    n2 = (x2 - ec, g - depth_m - es, phd)
    n3 = (x2 - p.drag_length_m - ec, n2[1], phd)
    n4 = (n3[0], n3[1] + p.curl_lift_m, phd - p.curl_rad)
    n5 = (n4[0], max(n4[1], g + p.lift_height_m + p.linkage.a3), n4[2])
    return (n0, n1, n2, n3, n4, n5)


def _seg_len(p: DigPlan, a: Node, b: Node) -> float:
    # dℓ = √(dHx² + dHy² + (a3 dφ)²)
    return math.sqrt((b[0] - a[0]) ** 2 + (b[1] - a[1]) ** 2 + (p.linkage.a3 * (b[2] - a[2])) ** 2)


def _ramp_shape(p: DigPlan, ell_m: float) -> float:
    """Speed fraction k(ℓ) in [0, 1] at nominal arc length ℓ from the nearer end of the path.

    Raised-cosine ramp in time: v(t) = v/2 (1 − cos(π t/T)), ℓ(t) = v (t/2 − T/(2π) sin(π t/T)),
    inverted for t by bisection (monotone; 48 halvings reach machine precision).
    """
    v, ta = p.speed_mps, p.accel_time_s
    ell_ramp = 0.5 * v * ta
    if ell_m >= ell_ramp:
        return 1.0
    if ell_m <= 0.0:
        return 0.0
    t = _ramp_time(v, ta, ell_m)
    return 0.5 * (1.0 - math.cos(math.pi * t / ta))


def _phase_at(p: DigPlan, s: float) -> tuple[int, float]:
    """Phase index and the local fraction u ∈ [0, 1] within it."""
    # the first phase whose end is at or beyond s (the last one for s past the end, or NaN)
    ends = p.s_ends
    i = bisect_left(ends, s) if s == s else 4
    if i > 4:
        i = 4
    s0 = ends[i - 1] if i else 0.0
    s1 = ends[i]
    u = (s - s0) / (s1 - s0) if s1 > s0 else 0.0
    # u clipped to [0, 1] (NaN stays NaN, as with min/max)
    return i, (0.0 if u < 0.0 else (1.0 if u > 1.0 else u))


def _raw_sample(p: DigPlan, s: float, depth_offset_m: float, speed_scale: float) -> Setpoint:
    lk = p.linkage
    a3 = lk.a3
    i, u = _phase_at(p, s)
    nodes = p._nodes0 if depth_offset_m == 0.0 else _nodes(p, p.depth_m + depth_offset_m)
    na, nb = nodes[i], nodes[i + 1]
    dhx, dhy, dphi = nb[0] - na[0], nb[1] - na[1], nb[2] - na[2]
    hx, hy, phi = na[0] + u * dhx, na[1] + u * dhy, na[2] + u * dphi
    c, sn = math.cos(phi), math.sin(phi)
    x, y = hx + a3 * c, hy + a3 * sn
    # dP/du = dH/du + a3·perp(e(φ))·dφ/du
    dxu, dyu = dhx - a3 * sn * dphi, dhy + a3 * c * dphi
    tangent = math.atan2(dyu, dxu) if (dxu != 0.0 or dyu != 0.0) else 0.0
    ell = s * p.length_m
    speed = speed_scale * p.speed_mps * p._phase_k[i] * _ramp_shape(p, min(ell, p.length_m - ell))
    seg = math.sqrt(dhx * dhx + dhy * dhy + (a3 * dphi) ** 2)
    ud = speed / seg if seg > 0.0 else 0.0
    xd, yd, phid = dxu * ud, dyu * ud, dphi * ud
    q = ik_linkage(lk, x, y, phi, p.q_ref)
    q0, q1, q2 = q
    lo, hi = p.q_min, p.q_max
    ok = (lo[0] - _Q_TOL_RAD <= q0 <= hi[0] + _Q_TOL_RAD and lo[1] - _Q_TOL_RAD <= q1 <= hi[1] + _Q_TOL_RAD
          and lo[2] - _Q_TOL_RAD <= q2 <= hi[2] + _Q_TOL_RAD)
    # q̇ = J⁻¹ (ẋ, ẏ, φ̇); J rows (j00 j01 j02), (j10 j11 j12), (1 1 1) (Hemami eq. 8)
    _, _, _, j00, j01, j02, j10, j11, j12 = fk_jac(lk, q0, q1, q2)
    qd = solve3(j00, j01, j02, j10, j11, j12, 1.0, 1.0, 1.0, xd, yd, phid)
    l1, l2, l3, r1, r2, r3 = lengths_and_arms_linkage(lk, q0, q1, q2)
    # dL/dt = dL/dq · q̇ (∂L/∂q is diagonal)
    v1, v2, v3 = r1 * qd[0], r2 * qd[1], r3 * qd[2]
    ok = ok and (l1 + l2 + l3 + v1 + v2 + v3) - (l1 + l2 + l3 + v1 + v2 + v3) == 0.0  # all finite
    return record(Setpoint, (s, PHASES[i], x, y, phi, tangent, speed, xd, yd, phid, q, qd, (l1, l2, l3), (v1, v2, v3), ok))


def sample(
    plan: DigPlan,
    s: float,
    depth_offset_m: float = 0.0,
    speed_scale: float = 1.0,
    last: Setpoint | None = None,
) -> Setpoint:
    """The setpoint at progress ``s``; never raises.

    Parameters
    ----------
    plan : DigPlan
    s : float
        Progress in [0, 1] (clipped).
    depth_offset_m : float
        Moves the penetrate end, the drag and what follows deeper (> 0) or shallower (< 0), m.
    speed_scale : float
        Multiplies the path speed (negative: backwards along the path; NaN or infinite count
        as 0).
    last : Setpoint, optional
        The previous valid setpoint, returned (flagged ``ik_ok=False``) if IK fails here.

    Returns
    -------
    Setpoint
        With ``ik_ok=False`` when the pose is out of reach or range or an input is NaN; it then
        holds ``last`` or, without one, the nominal path's setpoint at ``s`` (offset 0, which was
        validated at construction).
    """
    bad = not (s == s and depth_offset_m == depth_offset_m and math.isfinite(depth_offset_m))
    s = min(max(s, 0.0), 1.0) if s == s else (last.s if last is not None else 0.0)
    if not math.isfinite(speed_scale):
        speed_scale = 0.0
    if not bad:
        sp = _raw_sample(plan, s, depth_offset_m, speed_scale)
        if sp.ik_ok:
            return sp
    if last is not None:
        return _flagged(last)
    return _flagged(_raw_sample(plan, s, 0.0, speed_scale))


def progress_at(plan: DigPlan, s: float, depth_offset_m: float, x_m: float, y_m: float) -> float:
    """The progress of the point nearest ``(x_m, y_m)`` on the path segment that ``s`` lies in,
    if that is at or ahead of ``s``; ``s`` otherwise. Never raises.

    Only for a phase whose tool point runs a straight segment (the bucket angle held: the
    penetrate and the drag), where progress is linear along the segment; elsewhere, and for a
    NaN input, ``s`` itself. Where the bucket has gone on ahead of the path (over an obstacle
    while the path was held back), the path can resume from where the bucket is.
    """
    got = progress_near(plan, s, depth_offset_m, x_m, y_m)
    return got if got > s else s


def progress_near(plan: DigPlan, s: float, depth_offset_m: float, x_m: float, y_m: float) -> float:
    """The progress of the point nearest ``(x_m, y_m)`` on the path segment that ``s`` lies in,
    ahead of ``s`` or behind it (within the segment). Never raises.

    As `progress_at` (``s`` itself off the straight cutting phases and for a NaN input), but
    also behind the path: where a bucket stalled in hard ground stands while the path has run
    on ahead of it by the lag the path block allows.
    """
    seg = _straight_segment(plan, s, depth_offset_m, x_m, y_m)
    if seg is None:
        return s
    i, na, nb = seg
    a3 = plan.linkage.a3  # the tool point's segment: H's shifted by a3·e(φ)
    got = _progress_on(plan, i, na[0] + a3 * math.cos(na[2]), na[1] + a3 * math.sin(na[2]),
                       nb[0] - na[0], nb[1] - na[1], x_m, y_m)
    return got if got == got else s


def joint_on_path(plan: DigPlan, s: float, depth_offset_m: float, x_m: float, y_m: float) -> tuple[float, float]:
    """Where the bucket joint H at ``(x_m, y_m)`` is in the path's terms: the progress and the
    depth offset whose setpoint puts H there, ``(s_h, offset_h)``. Never raises.

    The boom and stick references of that setpoint are their rams' present lengths (H fixes q1
    and q2, Hemami eq. 5–6 less the bucket's term). On the drag (horizontal: a depth offset
    moves it up and down) both are H's own; on the penetration (a depth offset only moves its
    end) the offset stays ``depth_offset_m`` and the progress is that of the nearest point;
    elsewhere, and for a NaN input, ``(s, depth_offset_m)``.
    """
    seg = _straight_segment(plan, s, depth_offset_m, x_m, y_m)
    if seg is None:
        return s, depth_offset_m
    i, na, nb = seg
    offset = depth_offset_m
    if na[1] == nb[1]:  # the drag: H's own depth
        offset = depth_offset_m + (na[1] - y_m)
        nodes = _nodes(plan, plan.depth_m + offset)
        na, nb = nodes[i], nodes[i + 1]
    got = _progress_on(plan, i, na[0], na[1], nb[0] - na[0], nb[1] - na[1], x_m, y_m)
    return (got, offset) if got == got else (s, depth_offset_m)


def _straight_segment(plan: DigPlan, s: float, depth_offset_m: float, x_m: float,
                      y_m: float) -> tuple[int, Node, Node] | None:
    """``(i, na, nb)``: the phase ``s`` lies in and its end nodes (bucket joint and angle) at
    ``depth_offset_m``, where the bucket angle is held over the phase (the penetrate and the
    drag: H and the tool point run straight segments); None there otherwise or for a NaN input."""
    if not (s == s and finite3(x_m, y_m, depth_offset_m)):
        return None
    i, _ = _phase_at(plan, s)
    nodes = plan._nodes0 if depth_offset_m == 0.0 else _nodes(plan, plan.depth_m + depth_offset_m)
    na, nb = nodes[i], nodes[i + 1]
    return None if na[2] != nb[2] else (i, na, nb)


def _progress_on(plan: DigPlan, i: int, x0: float, y0: float, dx: float, dy: float, x_m: float, y_m: float) -> float:
    """The progress of the point nearest ``(x_m, y_m)`` on phase ``i``'s segment from
    ``(x0, y0)`` along ``(dx, dy)``, clamped to the segment; NaN for a segment of no length."""
    ll = dx * dx + dy * dy
    if not ll > 0.0:
        return math.nan
    u = ((x_m - x0) * dx + (y_m - y0) * dy) / ll
    u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
    ends = plan.s_ends
    s0 = ends[i - 1] if i else 0.0
    return s0 + u * (ends[i] - s0)


def _flagged(sp: Setpoint) -> Setpoint:
    return Setpoint(
        sp.s, sp.phase, sp.x_m, sp.y_m, sp.phi_rad, sp.tangent_rad, sp.path_speed_mps, sp.xd_mps,
        sp.yd_mps, sp.phid_radps, sp.q_rad, sp.qd_radps, sp.ram_length_m, sp.ram_rate_mps, False,
    )


def _ramp_time(v: float, ta: float, ell_m: float) -> float:
    """Time into a raised-cosine ramp at which ℓ(t) = v (t/2 − T/(2π) sin(π t/T)) reaches ℓ.

    With x = π t / T this is x − sin x = c, c = 2π ℓ / (v T) ∈ [0, π]: Newton's method from
    x₀ = ∛(6c) (x − sin x ≤ x³/6, so x₀ is at or below the root; the function is increasing and
    convex on [0, π], so after the first step the iterates approach the root from above and
    converge quadratically). At most 12 steps; round-off level after 4–6 in practice.
    """
    if not ell_m > 0.0:
        return 0.0
    c = 2.0 * math.pi * ell_m / (v * ta)
    if c >= math.pi:
        return ta
    x = min((6.0 * c) ** (1.0 / 3.0), math.pi)
    for _ in range(12):
        dx = (x - math.sin(x) - c) / (1.0 - math.cos(x))
        x -= dx
        if x > math.pi:
            x = math.pi
        if abs(dx) <= 1e-15 * x:
            break
    return x * ta / math.pi


def _ramp_dist(v: float, ta: float, t: float) -> float:
    return v * (0.5 * t - ta / (2.0 * math.pi) * math.sin(math.pi * t / ta))


def advance(plan: DigPlan, s: float, dt_s: float, depth_offset_m: float = 0.0, speed_scale: float = 1.0) -> float:
    """Progress after ``dt_s`` at the path speed, never raises.

    ṡ = (dℓ/dt) / (phase length at this depth offset) × (phase's s-interval), integrated by the
    midpoint rule. Inside the start and end ramps the step is taken in ramp time instead, so the
    plan leaves s = 0 and reaches s = 1 (where the speed is zero) in finite time. A negative
    ``speed_scale`` runs the path backwards, between the two ramps only (s stays where it is
    inside them and stops at the start ramp's end).
    """
    if not (s == s and dt_s == dt_s and speed_scale == speed_scale and depth_offset_m == depth_offset_m):
        return s if s == s else 0.0
    s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
    if dt_s <= 0.0 or speed_scale == 0.0 or s >= 1.0:
        return s
    v, ta, total = plan.speed_mps, plan.accel_time_s, plan.length_m
    ell_ramp = 0.5 * v * ta
    ell = s * total
    i0, _ = _phase_at(plan, s)
    k0 = _stretch(plan, i0, depth_offset_m)
    if speed_scale < 0.0:
        # backwards (the envelope logic's back-off): at the full speed profile only, never
        # into the start ramp or out of the end one
        if ell < ell_ramp or total - ell < ell_ramp:
            return s
        s_mid = s + 0.5 * dt_s * _rate(plan, s, k0, speed_scale)
        i1, _ = _phase_at(plan, s_mid)
        s = s + dt_s * _rate(plan, s_mid, k0 if i1 == i0 else _stretch(plan, i1, depth_offset_m), speed_scale)
        return s if s * total >= ell_ramp else ell_ramp / total
    if ell < ell_ramp:
        t = _ramp_time(v, ta, ell) + dt_s * speed_scale * k0
        if t <= ta:
            return min(_ramp_dist(v, ta, t) / total, 1.0)
        # the step leaves the ramp: the rest of it at the full speed (clipping t to the ramp's
        # end would return ℓ_ramp, which can round to just below itself and hold s there)
        return min((ell_ramp + v * (t - ta)) / total, 1.0)
    if total - ell < ell_ramp:
        t = _ramp_time(v, ta, total - ell) - dt_s * speed_scale * k0
        return 1.0 if t <= 0.0 else min(max(1.0 - _ramp_dist(v, ta, t) / total, s), 1.0)

    s_mid = min(s + 0.5 * dt_s * _rate(plan, s, k0, speed_scale), 1.0)
    i1, _ = _phase_at(plan, s_mid)
    return min(s + dt_s * _rate(plan, s_mid, k0 if i1 == i0 else _stretch(plan, i1, depth_offset_m), speed_scale), 1.0)


def _stretch(plan: DigPlan, i: int, depth_offset_m: float) -> float:
    """Nominal over actual length of phase i at a depth offset (the s-interval is kept)."""
    if depth_offset_m == 0.0:
        return 1.0
    return plan.lengths_m[i] / max(_phase_len(plan, i, depth_offset_m), 1e-12)


def _rate(plan: DigPlan, s: float, k: float, speed_scale: float) -> float:
    """ṡ at progress s: the path speed at s over the total length, stretched by k."""
    total = plan.length_m
    e = s * total
    speed = speed_scale * plan.speed_mps * _ramp_shape(plan, min(e, total - e))
    ks = plan._phase_k
    if ks[1] != 1.0 or ks[2] != 1.0 or ks[3] != 1.0:
        speed *= ks[_phase_at(plan, s)[0]]
    return speed * k / total


def _phase_len(p: DigPlan, i: int, depth_offset_m: float) -> float:
    nodes = _nodes(p, p.depth_m + depth_offset_m)
    return _seg_len(p, nodes[i], nodes[i + 1])


def duration_s(plan: DigPlan, dt_s: float = 0.01) -> float:
    """Time to run the nominal plan at speed_scale 1 (integrated with `advance`), s. Offline."""
    s, t = 0.0, 0.0
    while s < 1.0 and t < 1e4:
        s = advance(plan, s, dt_s)
        t += dt_s
    return t


def _check_reachable(p: DigPlan, depth_offset_m: float, phases: tuple[int, ...] = (1, 2, 3, 4, 0)) -> None:
    """Raise `PlanError` naming the field most responsible if the path leaves reach or range in
    one of ``phases`` (indices into `PHASES`)."""
    blame = {
        "approach": "start_x_m/start_y_m/start_phi_rad or entry_x_m",
        "penetrate": "entry_x_m/depth_m/penetrate_angle_rad",
        "drag": "drag_length_m/drag_phi_rad/depth_m",
        "curl": "curl_rad/curl_lift_m",
        "lift": "lift_height_m",
    }
    for i in phases:
        s0, s1 = (p.s_ends[i - 1] if i > 0 else 0.0), p.s_ends[i]
        n = max(2, int(math.ceil(p.lengths_m[i] / _CHECK_STEP_M)) + 1)
        ss = s0 + (s1 - s0) * np.arange(n) / (n - 1)  # as the scalar s0 + (s1 - s0) * k / (n - 1)
        # `sample`'s own verdict decides every sample the vectorised pass cannot vouch for
        for k in np.flatnonzero(~_clearly_reachable(p, ss, depth_offset_m)).tolist():
            s = s0 + (s1 - s0) * k / (n - 1)
            sp = _raw_sample(p, s, depth_offset_m, 1.0)
            if not sp.ik_ok:
                q = ik_linkage(p.linkage, sp.x_m, sp.y_m, sp.phi_rad, p.q_ref)
                why = "out of reach" if q[0] != q[0] else (
                    "joint angles " + ", ".join(f"{v:.3f}" for v in q) + " rad outside the stroke-limited range "
                    + ", ".join(f"[{lo:.3f}, {hi:.3f}]" for lo, hi in zip(p.q_min, p.q_max))
                )
                raise PlanError(
                    blame[PHASES[i]],
                    f"the {PHASES[i]} phase (depth offset {depth_offset_m:+.3f} m) reaches "
                    f"tool pose ({sp.x_m:.3f} m, {sp.y_m:.3f} m, {sp.phi_rad:.3f} rad) at s = {s:.4f}: {why}",
                    PHASES[i],
                )


#: `_clearly_reachable`'s margins: a sample it vouches for is this far inside every limit, so
#: that the few ulps by which numpy's and libm's sin, cos and atan2 may differ cannot change
#: `sample`'s verdict there (relative to each quantity's scale; rad for the joint angles)
_CLEAR_REL = 1e-9


def _clearly_reachable(p: DigPlan, s: np.ndarray, depth_offset_m: float) -> np.ndarray:
    """For each progress in ``s``: True where `_raw_sample` (speed scale 1) is surely ``ik_ok``.

    The same arithmetic as `_raw_sample`, vectorised: the phase and its nodes, the tool pose,
    the IK (`kinematics.geometry.ik_linkage`), the stroke-limited range, the four-bar's closure
    and rates (`lengths_and_arms_linkage`) and the Jacobian's determinant (`solve3`), each
    required to hold by `_CLEAR_REL` of its scale. False means "not sure" (near a limit, or
    outside it): the caller asks `_raw_sample` itself. The plan's reachability check is the
    scalar check's, verdicts and messages alike (tests/test_trajectory.py).
    """
    return _poses_clear(p, s, depth_offset_m)[3]


def _poses_clear(p: DigPlan, s: np.ndarray, depth_offset_m: float) -> tuple[np.ndarray, ...]:
    """``(x, y, q3, clear)``: `_raw_sample`'s tool points and bucket angles at the progresses
    ``s`` (its arithmetic, in its order: with numpy's sin and cos, which are libm's on most
    CPUs) and `_clearly_reachable`'s verdict."""
    lk, a3, eps = p.linkage, p.linkage.a3, _CLEAR_REL
    ends = np.asarray(p.s_ends)
    i = np.minimum(np.searchsorted(ends, s, side="left"), 4)  # `_phase_at`: bisect_left, capped
    s0 = np.where(i > 0, ends[np.maximum(i - 1, 0)], 0.0)
    s1 = ends[i]
    with np.errstate(invalid="ignore", divide="ignore"):
        u = np.clip(np.where(s1 > s0, (s - s0) / (s1 - s0), 0.0), 0.0, 1.0)
        nodes = np.asarray(p._nodes0 if depth_offset_m == 0.0 else _nodes(p, p.depth_m + depth_offset_m))
        na, nb = nodes[i], nodes[i + 1]
        phi = na[:, 2] + u * (nb[:, 2] - na[:, 2])
        x = na[:, 0] + u * (nb[:, 0] - na[:, 0]) + a3 * np.cos(phi)
        y = na[:, 1] + u * (nb[:, 1] - na[:, 1]) + a3 * np.sin(phi)
        q, ok = _ik_clear(lk, x, y, phi, p.q_ref)
        for j in range(3):
            lo, hi = p.q_min[j] - _Q_TOL_RAD, p.q_max[j] + _Q_TOL_RAD
            ok &= (q[j] >= lo + eps) & (q[j] <= hi - eps)
        ok &= _fourbar_clear(lk, q[2])
        # solve3's determinant for J's rows (j00 j01 j02), (j10 j11 j12), (1 1 1) (fk_jac)
        t12 = q[0] + q[1]
        x3, y3 = a3 * np.cos(t12 + q[2]), a3 * np.sin(t12 + q[2])
        x2, y2 = lk.a2 * np.cos(t12) + x3, lk.a2 * np.sin(t12) + y3
        x1, y1 = lk.a1 * np.cos(q[0]) + x2, lk.a1 * np.sin(q[0]) + y2
        det = -y1 * (x2 - x3) - y2 * (x3 - x1) - y3 * (x1 - x2)
        ok &= np.abs(det) > eps * (lk.a1 + lk.a2 + a3) ** 2
    return x, y, q[2], ok


def sample_xy(plan: DigPlan, s: np.ndarray, depth_offset_m: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The tool points `sample` gives at the progresses ``s`` (no ``last``), m, vectorised:
    offline, for a planner that looks at whole paths (`controller.passes`).

    Parameters
    ----------
    plan : DigPlan
    s : array of float
        Progresses in [0, 1].
    depth_offset_m : float
        As `sample`'s.

    Returns
    -------
    tuple of 2 arrays
        x and y, m; where the pose is not surely reachable, `sample`'s own (which falls back to
        the nominal path there).
    """
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    x, y, _, clear = _poses_clear(plan, s, depth_offset_m)
    for k in np.flatnonzero(~clear).tolist():
        sp = sample(plan, float(s[k]), depth_offset_m=depth_offset_m)
        x[k], y[k] = sp.x_m, sp.y_m
    return x, y


def _wrap_clear(a: np.ndarray, centre: float) -> tuple[np.ndarray, np.ndarray]:
    """`kinematics.linkage.wrap_near` vectorised, and where it is surely the same (not within
    `_CLEAR_REL` of the ±π seam, where math.remainder and the floor remainder part)."""
    r = np.remainder(a - centre + math.pi, 2.0 * math.pi) - math.pi
    return centre + r, (np.abs(r) < math.pi - _CLEAR_REL)


def _ik_clear(lk: Linkage, x, y, phi, q_ref) -> tuple[list[np.ndarray], np.ndarray]:
    """`kinematics.geometry.ik_linkage` vectorised, and where it surely has the scalar's branch."""
    a1, a2, a3 = lk.a1, lk.a2, lk.a3
    hx = x - lk.x0 - a3 * np.cos(phi)
    hy = y - lk.y0 - a3 * np.sin(phi)
    h_ = (hx * hx + hy * hy + a1 * a1 - a2 * a2) / (2.0 * a1)
    scale = hx * hx + hy * hy
    disc = scale - h_ * h_
    ok = disc > _CLEAR_REL * scale
    branch = 1.0 if q_ref[1] >= 0.0 else -1.0
    q1, ok1 = _wrap_clear(np.arctan2(h_, branch * np.sqrt(disc)) - np.arctan2(hx, hy), q_ref[0])
    q12 = np.arctan2(hy - a1 * np.sin(q1), hx - a1 * np.cos(q1))
    q2, ok2 = _wrap_clear(q12 - q1, q_ref[1])
    q3, ok3 = _wrap_clear(phi - q1 - q2, q_ref[2])
    return [q1, q2, q3], ok & ok1 & ok2 & ok3


def _fourbar_clear(lk: Linkage, q3: np.ndarray) -> np.ndarray:
    """Where the bucket four-bar surely closes at ``q3`` with finite rates (`fourbar_rates`)."""
    ang = q3 + lk.n_ang
    nx, ny = lk.a2 + lk.n_r * np.cos(ang), lk.n_r * np.sin(ang)
    dx, dy = nx - lk.gx, ny - lk.gy
    d2 = dx * dx + dy * dy
    d = np.sqrt(d2)
    a = (lk.rocker_m * lk.rocker_m - lk.link_m * lk.link_m + d2) / (2.0 * d)
    h2 = lk.rocker_m * lk.rocker_m - a * a
    ok = (h2 > _CLEAR_REL * lk.rocker_m * lk.rocker_m) & (d > _CLEAR_REL * lk.rocker_m)
    h = lk.br_k * np.sqrt(np.maximum(h2, 0.0))
    kx, ky = lk.gx + (a * dx - h * dy) / d, lk.gy + (a * dy + h * dx) / d
    lx, ly = kx - nx, ky - ny
    den = lx * -(ky - lk.gy) + ly * (kx - lk.gx)
    scale = lk.link_m * lk.rocker_m
    ok &= (np.abs(den) > _CLEAR_REL * scale) & (np.hypot(kx - lk.fx, ky - lk.fy) > _CLEAR_REL * lk.rocker_m)
    return ok


__all__ = ["PHASES", "DigPlan", "PlanError", "Setpoint", "advance", "joint_on_path", "duration_s", "progress_at", "progress_near",
           "sample", "sample_xy"]
