"""A site task: a trench dug to its design in passes, on ground that remembers.

`run_site` digs a site (`sim.site.Site`) pass after pass. Each pass is one closed-loop dig
(`digloop.experiment.run_dig`) on the site's persistent ground (`sim.site.SiteGround`: the
terrain, the soil drawn once for the site, the spoil strip), planned by `controller.passes`
from what the controller knows — the survey lowered along the path its cutting edge traced
(from the sensed ram lengths) — never from the simulator's ground. After a pass the bucket's
contents go onto the spoil strip (the swing there and back is not simulated; it costs the
site's ``dump_cycle_s`` of simulated time). The force envelope is learned on the job from the
site's own passes, relative to the cut each pass was planned to make (`controller.pass_band`).
The e-fence follows the design minus its tolerance.

The ground truth is read here only to score the site (`SiteSummary`): the true ground against
the design over the trench's footprint, the bank volume carried to the spoil per hour of
simulated time.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

import kinematics as K
from kinematics.batch import forward
from controller.pass_band import PassBand
from controller.passes import (DesignSurface, ForceModel, KnownGround, PassOutcome, PassPlan, PlannerConfig, measured_lead,
                               plan_pass)
from controller.trajectory import duration_s
from sim.site import Site, SiteGround, load_site

from .design_cache import controller_config, dig_plan, machine_figures
from .envelopes import RunRecorder
from .experiment import DigSummary, run_dig, scenario_machine

__all__ = ["PLANNERS", "PassSummary", "SiteRun", "SiteSummary", "planner_config", "run_site", "site_summary"]

#: `run_site`'s planners: ``adaptive`` (the force-aware thickness and the envelope learned across
#: passes) and ``fixed`` (every layer the machine's default cut depth, no envelope)
PLANNERS = ("adaptive", "fixed")
# a pass may run half as long again as its plan's nominal duration and this much more (positioning,
# slowing in the cut), s
_PASS_SLACK_S = 6.0
#: the e-fence's floor follows the design this far below its tolerance, m — as far as
#: `controller.loop.ControllerConfig.build`'s default floor lies below a plan's deepest cut. The
#: supervisor stops a joint on the prediction of its commanded valve over the look-ahead
#: (`controller.safety`: at full boom valve the tool moves ≈ 3 m/s, 0.3 m in 0.1 s); a floor
#: nearer the path stops the dig itself and holds it (the servo's command grows with the
#: error the stop makes). Within the tolerance the planner keeps the path
#: (`controller.passes`); the fence catches a runaway
FENCE_MARGIN_M = 0.3
# a sensed cap pressure at this fraction of the relief pressure counts as at relief
_RELIEF_FRAC = 0.97
# a pass that cut less than this fraction of its planned volume did not reach it (`SiteRun._mark_unreached`)
_UNREACHED_FRAC = 0.2
# … or less than this bank volume, m³ (a few cells of a sliver)
_UNREACHED_M3 = 0.005
# … and after this many futile passes at it whatever they met
_FUTILE_PASSES = 2


@dataclass(frozen=True)
class PassSummary:
    """One pass of a site (SI)."""

    index: int
    reason: str  # why the planner chose this thickness (`controller.passes.PassPlan.reason`)
    level_m: float
    thickness_m: float
    drag_from_m: float
    drag_to_m: float
    planned_bank_m3: float
    envelope_passes: int  # passes the envelope it dug with was learned from (0: none)
    dig: DigSummary
    dumped_bank_m3: float  # what the bucket carried to the spoil strip (ground truth)
    relief_s: float  # dig time with a sensed cap pressure at relief
    known_excess_max_m: float  # after the pass: the known ground's highest point above the design
    lead_m: float = math.nan  # how far nearer the machine the edge went at the level than planned (NaN: not measured)

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class SiteSummary:
    """What a site achieved (SI; the figures from ``grade_rms_error_m`` on are ground truth)."""

    site: str
    machine: str
    seed: int
    planner: str
    finished: bool  # at grade by what the controller knows (no more than slivers a pass would not take beyond the tolerance)
    end: str  # at_grade, max_passes, stopped (a latched safe stop), no_plan
    end_detail: str
    passes: tuple[PassSummary, ...]
    sim_time_s: float  # the passes' simulated time plus a dump cycle each
    dumped_bank_m3: float
    m3_per_hour: float  # bank volume carried to the spoil per hour of simulated time
    grade_rms_error_m: float  # true ground − design, RMS over the trench's footprint
    grade_max_above_m: float  # the true ground's highest point above the design
    overdig_max_m: float  # the deepest the true ground lies below the design (0: nowhere)
    known_rms_error_m: float  # known − true ground, RMS over the footprint
    spilled_bank_m3: float
    relief_s: float  # the passes' dig time with a sensed cap pressure at relief
    adjustments: int  # envelope adjustments over all passes
    passes_with_adjustment: int
    passes_with_envelope: int

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


class _PassRecorder:
    """What the controller saw of a pass (an ``on_tick``): the sensed joint angles, the
    envelope channels, the drag forces, relief; and the plant, for the dump."""

    def __init__(self, relief_pa: float, then: Callable | None) -> None:
        self.q: list[tuple[float, float, float]] = []
        self.channels = RunRecorder()
        self.drag_p: list[float] = []
        self.relief_ticks = 0
        self.relief_pa = relief_pa
        self.then = then
        self.plant = None

    def __call__(self, info, plant) -> None:
        self.plant = plant
        self.q.append(info.q_rad)
        self.channels(info, plant)
        if info.mode == "dig" and info.phase in ("penetrate", "drag", "curl"):
            if info.phase == "drag":
                self.drag_p.append(info.estimate.digging_force_n)
            self.relief_ticks += max(info.p_cap_pa) >= self.relief_pa  # NaN compares False
        if self.then is not None:
            self.then(info, plant)

    def edge_path(self, m: K.Machine) -> tuple[np.ndarray, np.ndarray]:
        """The cutting edge's path from the sensed joint angles, m."""
        q = np.asarray(self.q, dtype=float).reshape(-1, 3)
        ok = np.all(np.isfinite(q), axis=1)
        pose = forward(m, q[ok])
        return pose[:, 0], pose[:, 1]


def _design(site: Site, known: KnownGround) -> DesignSurface:
    """The site's design on the known ground's grid: the trench, and the surveyed surface
    beyond its edges (nothing to cut there, nothing to cut into)."""
    h = site.design.surface_y_array(known.xs_m)
    return DesignSurface(np.minimum(h, known.heights_m), site.design.tolerance_m, site.design.tolerance_above_m(known.xs_m))


def _survey(site: Site) -> KnownGround:
    """What the controller knows at the start: the site's surveyed surface, on the terrain's grid."""
    pts = site.scenario.terrain.points
    return KnownGround.from_points([p[0] for p in pts], [p[1] for p in pts], site.scenario.terrain.cell_m)


def planner_config(m: K.Machine, planner: str) -> PlannerConfig:
    """The planner ``planner`` (one of `PLANNERS`) for machine ``m``."""
    fig = machine_figures(m)
    reach = fig.working_range["reach_at_ground_m"]
    common = dict(bucket_force_n=fig.bucket_force_n, reach_m=reach, working_range=fig.working_range)
    if planner == "fixed":  # `DigPlan.for_machine`'s default depth
        return PlannerConfig(fixed_depth_m=0.03 * reach, **common)
    return PlannerConfig(**common)


def _pass_seed(seed: int, index: int) -> int:
    """The seed of pass ``index``'s sensors (the soil is the site's)."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


class SiteRun:
    """A site being dug: the state it carries from pass to pass (the true ground, what the
    controller knows, the force model and the bands across passes, the ground left out).
    `run_site` drives it with a planner (`next_plan`, `dig`); `digloop.gym.SiteEnv` with a
    policy.

    Parameters
    ----------
    site : sim.site.Site
    m : kinematics.Machine
    planner : str
        One of `PLANNERS`: how `next_plan` plans.
    use_envelope : bool
        Dig with the envelope learned across passes (only with the ``adaptive`` planner).
    """

    def __init__(self, site: Site, m: K.Machine, planner: str, use_envelope: bool) -> None:
        self.site, self.m, self.planner = site, m, planner
        self.use_envelope = use_envelope and planner == "adaptive"
        self.ground = SiteGround.for_site(site, m)
        self.survey = _survey(site)
        self.known = self.survey
        self.design = _design(site, self.known)
        self.model = ForceModel()
        # finishing passes (slower, thinner) are not roughing passes: a band for each
        self.bands = {"rough": PassBand(), "finish": PassBand()}
        self.cfg = planner_config(m, planner)
        # one drag bucket angle for the site, the machine's default plan's: the passes' forces compare
        self.drag_phi = dig_plan(m).drag_phi_rad
        # ground a pass was planned to cut and did not reach: not planned for again
        self.skip = np.zeros(self.known.heights_m.shape, dtype=bool)
        self.futile = np.zeros(self.known.heights_m.shape, dtype=np.int64)
        self.passes: list[PassSummary] = []
        self.sim_time_s = 0.0

    def dig(self, pp: PassPlan, seed: int, on_tick) -> PassSummary:
        """Run the pass ``pp`` and learn from it."""
        site, m = self.site, self.m
        thick = pp.mean_cut_m(m.bucket_width_m)
        band = self.bands["finish" if pp.reason == "finish" else "rough"]
        env = (band.envelope_for(pp.plan, thick, self.model.expected_n, m.name, site.scenario.soil.class_name)
               if self.use_envelope else None)
        cfg = controller_config(m, site.scenario.control_period_s, plan=pp.plan,
                                floor_y_m=float(np.min(self.design.heights_m)) - self.design.tolerance_m - FENCE_MARGIN_M,
                                floor_profile=self.design.floor_profile(self.known, FENCE_MARGIN_M))
        if env is not None:  # no lower edge in the penetrate phase (`EnvelopeLogicConfig.below_from_s`)
            cfg = cfg.with_envelope(env, below_from_s=pp.plan.s_ends[1])
        nominal = duration_s(pp.plan, site.scenario.control_period_s)
        sc = dataclasses.replace(site.scenario, seed=seed, duration_s=max(site.scenario.duration_s, 1.5 * nominal + _PASS_SLACK_S))
        rec = _PassRecorder(_RELIEF_FRAC * m.working_pressure_pa, on_tick)
        dig = run_dig(sc, m, config=cfg, ground=self.ground, on_tick=rec)
        bank = rec.plant.take_contents() if rec.plant is not None else 0.0
        self.ground.dump(bank, rec.plant.fill.swell if rec.plant is not None else 1.0)
        before = self.known
        edge = rec.edge_path(m)
        self.known = before.traced(*edge)
        # the plan followed to its end: no adjustment moved it, no supervisor held it
        self._mark_unreached(pp, before, dig.finished and dig.adjustments == 0 and dig.safety_interventions == 0)
        relief_s = rec.relief_ticks * site.scenario.control_period_s
        drag_p = float(np.median(rec.drag_p)) if rec.drag_p else math.nan
        self.model = self.model.with_pass(PassOutcome(thick, drag_p, relief_s))
        # the lead of a pass the envelope logic did not move (its path is the plan's)
        lead = measured_lead(pp.plan, pp.level_m, *edge) if dig.adjustments == 0 else math.nan
        if dig.finished and not dig.stopped and relief_s <= self.model.relief_s_max:
            kind = "finish" if pp.reason == "finish" else "rough"
            self.bands[kind] = band.with_pass(rec.channels.run(), pp.plan, thick, len(self.passes))
        self.sim_time_s += dig.sim_time_s + site.dump_cycle_s
        ps = PassSummary(
            index=len(self.passes), reason=pp.reason, level_m=pp.level_m, thickness_m=pp.thickness_m,
            drag_from_m=pp.drag_from_m, drag_to_m=pp.drag_to_m, planned_bank_m3=pp.bank_m3,
            envelope_passes=0 if env is None else len(env.runs), dig=dig, dumped_bank_m3=bank, relief_s=relief_s,
            known_excess_max_m=float(np.max(self.design.excess_m(self.known))), lead_m=lead,
        )
        self.passes.append(ps)
        return ps

    def _mark_unreached(self, pp: PassPlan, before: KnownGround, followed: bool) -> None:
        """A pass that cut less than `_UNREACHED_FRAC` of what it was planned to (or less than
        `_UNREACHED_M3`) was futile: the ground it aimed at is out of this planner's reach
        (a sliver the curl cannot take without cutting into the design, a rock that does not
        give). Ground a pass that followed its plan (no adjustment, no intervention) found
        futile is left out at once; otherwise after `_FUTILE_PASSES` futile passes at it."""
        cut = float(np.sum(np.maximum(before.heights_m - self.known.heights_m, 0.0))) * self.m.bucket_width_m * before.dx_m
        if cut >= _UNREACHED_FRAC * pp.bank_m3 and cut > _UNREACHED_M3:
            return
        xs = self.known.xs_m
        aimed = (xs >= pp.drag_to_m - 0.5) & (xs <= pp.drag_from_m + 0.05) & (self.known.heights_m > pp.level_m)
        self.futile[aimed] += _FUTILE_PASSES if followed else 1
        self.skip |= self.futile >= _FUTILE_PASSES

    def next_plan(self, cfg: PlannerConfig | None = None) -> tuple[PassPlan | None, str]:
        """The next pass, or None and why not; ``cfg``: another planner's (None: the run's)."""
        cfg = self.cfg if cfg is None else cfg
        if self.design.at_grade(self.known, self.m.bucket_width_m, cfg.min_cut_m3):
            return None, "at_grade"
        pp = plan_pass(self.m, self.known, self.design, self.model, cfg, self.drag_phi, self.skip)
        if pp is None:
            left = float(np.max(self.design.excess_m(self.known)))
            return None, f"no_plan: what is left ({left:.3f} m above the design at most) no pass reaches"
        return pp, ""


def run_site(
    site: str | Path | Site = "loam",
    seed: int | None = None,
    planner: str = "adaptive",
    machine: K.Machine | None = None,
    envelope: bool = True,
    on_pass: Callable[[PassSummary, SiteGround, KnownGround], None] | None = None,
    on_tick=None,
) -> SiteSummary:
    """Dig a site to its design in passes and score it against the simulator's ground.

    Parameters
    ----------
    site : str, pathlib.Path or sim.site.Site
        A shipped site name, a site file or a loaded site.
    seed : int, optional
        Overrides the site's seed (its soil and the passes' sensors).
    planner : str
        One of `PLANNERS`.
    machine : kinematics.Machine, optional
        Overrides the site's machine.
    envelope : bool
        The adaptive planner's envelope learned across passes (False: the nominal plans).
    on_pass : callable, optional
        ``on_pass(pass_summary, ground, known)`` after each pass (the ground: the truth).
    on_tick : callable, optional
        ``on_tick(info, plant)`` after every control tick of every pass.
    """
    if planner not in PLANNERS:
        raise ValueError(f"planner: expected one of {', '.join(PLANNERS)}, got {planner!r}")
    st = site if isinstance(site, Site) else load_site(site)
    if seed is not None:
        st = dataclasses.replace(st, scenario=dataclasses.replace(st.scenario, seed=seed))
    m = machine if machine is not None else scenario_machine(st.scenario)
    run = SiteRun(st, m, planner, envelope)
    end, detail = "max_passes", f"{st.max_passes} passes"
    while len(run.passes) < st.max_passes:
        pp, why = run.next_plan()
        if pp is None:
            end, detail = why.split(":")[0], why
            break
        ps = run.dig(pp, _pass_seed(st.scenario.seed, len(run.passes)), on_tick)
        if on_pass is not None:
            on_pass(ps, run.ground, run.known)
        if ps.dig.stopped:
            end, detail = "stopped", ", ".join(ps.dig.stop_reasons)
            break
    return site_summary(run, end, detail)


def site_summary(run: SiteRun, end: str, detail: str) -> SiteSummary:
    """The site's figures, scored against the true ground; ``end`` and ``detail`` say how it ended
    (`SiteSummary`)."""
    st, design = run.site, run.design
    truth = run.ground.terrain.heights_m
    survey = run.survey.heights_m
    foot = design.heights_m < survey - 1e-9
    err = truth - design.heights_m
    adj = [p.dig.adjustments for p in run.passes]
    hours = run.sim_time_s / 3600.0
    return SiteSummary(
        site=st.name, machine=run.m.name, seed=st.scenario.seed, planner=run.planner,
        finished=end == "at_grade", end=end, end_detail=detail, passes=tuple(run.passes),
        sim_time_s=run.sim_time_s, dumped_bank_m3=run.ground.dumped_bank_m3,
        m3_per_hour=run.ground.dumped_bank_m3 / hours if hours > 0 else 0.0,
        grade_rms_error_m=float(np.sqrt(np.mean(err[foot] ** 2))) if np.any(foot) else 0.0,
        grade_max_above_m=float(max(np.max(err[foot]), 0.0)) if np.any(foot) else 0.0,
        overdig_max_m=float(max(-np.min(err), 0.0)),
        known_rms_error_m=float(np.sqrt(np.mean((run.known.heights_m - truth)[foot] ** 2))) if np.any(foot) else 0.0,
        spilled_bank_m3=run.ground.spilled_bank_m3,
        relief_s=sum(p.relief_s for p in run.passes),
        adjustments=sum(adj), passes_with_adjustment=sum(a > 0 for a in adj),
        passes_with_envelope=sum(p.envelope_passes > 0 for p in run.passes),
    )
