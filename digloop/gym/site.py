"""The per-pass environment: a site task (`digloop.site`), the policy choosing each pass.

Each step is one pass: the action's parameters become a pass plan (`controller.passes.pass_for`:
penetrate to a level at one x, drag to another at a bucket angle and a fraction of the plan
speed), which the closed loop digs on the site's persistent ground (`digloop.site.SiteRun.dig`:
the same controller, supervisor, e-fence along the design and, with ``envelope``, the force
band learned across the site's passes). The observation is what the controller knows — the
survey lowered along the path its cutting edge traced — and the design; the reward is scored
against the simulator's ground. Spaces and reward: ``docs/gym.md``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np
from gymnasium import spaces

import kinematics as K
from controller.passes import pass_for
from controller.trajectory import PlanError
from sim.plant import scenario_soil
from sim.site import Site, load_site

from ..design_cache import dig_plan
from ..experiment import scenario_machine
from ..site import PLANNERS, SiteRun, _design, _pass_seed, _survey, planner_config, site_summary
from .dig import check_weights

__all__ = ["SiteEnv", "SiteReward"]

#: the action's fields, in order
ACTION_FIELDS = ("end", "level_m", "drag_from_m", "drag_to_m", "speed_frac", "drag_phi_deg")
#: the observed window reaches this far beyond the trench's edges, m
_WINDOW_M = 1.0
# bucket angles a pass may drag at, degrees
_PHI_DEG = (-160.0, -90.0)
_SPEED_FRAC = (0.3, 1.0)


@dataclass(frozen=True)
class SiteReward:
    """The per-pass environment's reward weights; volumes count in bucketfuls (the bucket's
    heaped capacity over the soil's swell, of bank volume).

    reward of a pass = ``volume`` × (the true ground's volume above the design it took away)
    − ``overdig`` × (what it cut below the design's tolerance, added)
    − ``time_per_s`` × (its simulated time and the dump cycle) − ``invalid`` for a pass that
    cannot be built (out of reach; nothing is dug, no time passes) − ``stop`` for a latched safe
    stop (which ends the site); the last step also pays ``left`` × the volume still above the
    design by more than its tolerance."""

    volume: float = 1.0
    overdig: float = 5.0
    time_per_s: float = 0.01
    invalid: float = 0.1
    stop: float = 2.0
    left: float = 1.0

    def __post_init__(self) -> None:
        check_weights(self)


class SiteEnv(gym.Env):
    """A site dug pass by pass (module docstring; ``docs/gym.md`` has the spaces and reward).

    Parameters
    ----------
    site : str, pathlib.Path or sim.site.Site
        A shipped site's name, a site file or a loaded site. Its seed is replaced by the
        episode's (`reset`).
    machine : kinematics.Machine, optional
        Overrides the site's machine.
    envelope : bool
        Dig each pass with the force envelope learned across the site's passes
        (`controller.pass_band`), as `digloop.site.run_site`'s adaptive planner does.
    max_passes : int, optional
        Passes before the episode is truncated (None: the site's ``max_passes``).
    reward : SiteReward
    """

    metadata = {"render_modes": []}

    def __init__(self, site: str | Path | Site = "loam", machine: K.Machine | None = None, envelope: bool = True,
                 max_passes: int | None = None, reward: SiteReward = SiteReward()) -> None:
        st = site if isinstance(site, Site) else load_site(site)
        if max_passes is not None and (isinstance(max_passes, bool) or not isinstance(max_passes, int) or max_passes < 1):
            raise ValueError(f"max_passes: must be an integer ≥ 1, got {max_passes!r}")
        if not isinstance(reward, SiteReward):
            raise ValueError(f"reward: expected a SiteReward, got {type(reward).__name__}")
        self.site = st
        self.machine = machine if machine is not None else scenario_machine(st.scenario)
        self.use_envelope = bool(envelope)
        self.max_passes = st.max_passes if max_passes is None else max_passes
        self.reward_weights = reward
        survey = _survey(st)  # the grid and the design, as every episode's SiteRun has them
        design = _design(st, survey)
        xs = survey.xs_m
        self._foot = design.heights_m < survey.heights_m - 1e-9  # the trench's footprint
        foot = np.nonzero(self._foot)[0]
        x0, x1 = xs[foot[0]], xs[foot[-1]]
        #: the observed nodes: the trench and `_WINDOW_M` either side
        self.window = (xs >= x0 - _WINDOW_M) & (xs <= x1 + _WINDOW_M)
        #: their x, m
        self.grid_x_m = xs[self.window]
        n = int(self.window.sum())
        bottom, top = float(np.min(design.heights_m)), float(np.max(survey.heights_m))
        low = np.array([0.0, bottom - 0.5, x0 - _WINDOW_M, x0 - _WINDOW_M, _SPEED_FRAC[0], _PHI_DEG[0]])
        high = np.array([1.0, top + 0.2, x1 + _WINDOW_M, x1 + _WINDOW_M, _SPEED_FRAC[1], _PHI_DEG[1]])
        self.action_space = spaces.Box(low, high, dtype=np.float64)
        self.observation_space = spaces.Dict({
            "known_m": spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64),
            "design_m": spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64),
            "tolerance_above_m": spaces.Box(0.0, np.inf, shape=(n,), dtype=np.float64),
            "passes": spaces.Box(0.0, np.inf, shape=(1,), dtype=np.float64),
            "time_s": spaces.Box(0.0, np.inf, shape=(1,), dtype=np.float64),
            # the site's drag force line P = a + b·d (N, N/m; 0 until two passes fixed it: `valid`)
            "force_line": spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64),
            "valid": spaces.MultiBinary(1),
        })
        #: a bucketful of bank volume, m³ (the reward's unit)
        self.bucket_bank_m3 = self.machine.bucket_capacity_m3 / scenario_soil(st.scenario)[0].swell
        self._run: SiteRun | None = None
        self.episode_seed: int | None = None

    # ------------------------------------------------------------------ episode

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """A new site. ``seed``: the site's seed for this episode (its soil and the passes'
        sensors, as `digloop.site.run_site` ``(site, seed=seed)`` digs it) and the seed of the
        environment's generator; without one the episode's seed is drawn from it."""
        super().reset(seed=seed)
        self.episode_seed = int(seed) if seed is not None else int(self.np_random.integers(0, 2**31 - 1))
        st = dataclasses.replace(self.site, scenario=dataclasses.replace(self.site.scenario, seed=self.episode_seed))
        self._run = SiteRun(st, self.machine, "adaptive", self.use_envelope)
        self._passes = 0
        self._returned = 0.0
        self._last: dict = {"pass": None, "invalid": ""}
        self._end = ""
        return self._observation(), self._step_info()

    def step(self, action):
        """One pass with the action's parameters (`ACTION_FIELDS`), or, with ``end`` ≥ 0.5,
        the site declared done."""
        if self._run is None:
            raise RuntimeError("step before reset")
        a = np.clip(np.asarray(action, dtype=float), self.action_space.low, self.action_space.high)
        run, w = self._run, self.reward_weights
        self._last = {"pass": None, "invalid": ""}
        if a[0] >= 0.5:
            r = -w.left * self._beyond_m3() / self.bucket_bank_m3
            self._returned += r
            self._end = "ended"
            return self._observation(), r, True, False, self._step_info(end="ended")
        above0, over0 = self._above_m3(), self._overdig_m3()
        reason = "finish" if a[1] < float(np.min(run.design.heights_m)) + run.cfg.rough_clearance_m - 1e-9 else "rough"
        try:
            pp = pass_for(self.machine, run.known, run.design, run.cfg, float(a[1]), float(a[2]), float(a[3]),
                          math.radians(float(a[5])), float(a[4]), reason)
        except PlanError as e:
            pp, self._last["invalid"] = None, str(e)
        self._passes += 1
        if pp is None:
            r = -w.invalid
        else:
            t0 = run.sim_time_s
            ps = run.dig(pp, _pass_seed(run.site.scenario.seed, len(run.passes)), None)
            self._last["pass"] = ps
            r = (w.volume * (above0 - self._above_m3()) - w.overdig * (self._overdig_m3() - over0)) / self.bucket_bank_m3
            r -= w.time_per_s * (run.sim_time_s - t0)
            if ps.dig.stopped:
                r -= w.stop
        stopped = pp is not None and self._last["pass"].dig.stopped
        at_grade = run.design.at_grade(run.known, self.machine.bucket_width_m, run.cfg.min_cut_m3)
        terminated = stopped or at_grade
        truncated = not terminated and self._passes >= self.max_passes
        if terminated or truncated:
            r -= w.left * self._beyond_m3() / self.bucket_bank_m3
        self._returned += r
        end = "stopped" if stopped else ("at_grade" if at_grade else ("max_passes" if truncated else ""))
        self._end = end
        return self._observation(), r, terminated, truncated, self._step_info(end=end)

    def planner_action(self, planner: str) -> np.ndarray:
        """The action `digloop.site`'s planner ``planner`` (one of `PLANNERS`) would take now,
        from what the controller knows (`digloop.gym.policies.SitePlannerPolicy`); ``end`` set
        when it plans nothing (at grade, or nothing left it can reach)."""
        if planner not in PLANNERS:
            raise ValueError(f"planner: expected one of {', '.join(PLANNERS)}, got {planner!r}")
        pp, _ = self._run.next_plan(planner_config(self.machine, planner))
        if pp is None:
            a = (self.action_space.low + self.action_space.high) / 2.0
            a[0] = 1.0
            return a
        phi = pp.plan.drag_phi_rad
        speed = pp.plan.speed_mps / dig_plan(self.machine).speed_mps
        return np.array([0.0, pp.level_m, pp.drag_from_m, pp.drag_to_m, speed, math.degrees(phi)])

    def summary(self):
        """The site's figures so far (`digloop.site.SiteSummary`, scored against the truth); its
        ``end`` is the episode's (``at_grade``, ``stopped``, ``max_passes``, ``ended`` by the
        policy's ``end``), or ``open`` while it goes on."""
        return site_summary(self._run, self._end or "open", "")

    # ------------------------------------------------------------------ internals

    def _cells_m3(self, dh: np.ndarray) -> float:
        return float(np.sum(dh[self._foot])) * self.machine.bucket_width_m * self._run.known.dx_m

    def _above_m3(self) -> float:
        """The true ground's bank volume above the design over the trench, m³."""
        d = self._run.design
        return self._cells_m3(np.maximum(self._run.ground.terrain.heights_m - d.heights_m, 0.0))

    def _beyond_m3(self) -> float:
        """… above it by more than it may stand, m³."""
        d = self._run.design
        return self._cells_m3(np.maximum(self._run.ground.terrain.heights_m - d.heights_m - d.above_m, 0.0))

    def _overdig_m3(self) -> float:
        """… the volume cut below the design's tolerance, m³ (over the whole ground)."""
        d, h = self._run.design, self._run.ground.terrain.heights_m
        return float(np.sum(np.maximum(d.heights_m - d.tolerance_m - h, 0.0))) * self.machine.bucket_width_m * self._run.known.dx_m

    def _observation(self) -> dict:
        run, win = self._run, self.window
        line = run.model.line()
        return {
            "known_m": run.known.heights_m[win].astype(float),
            "design_m": run.design.heights_m[win].astype(float),
            "tolerance_above_m": np.asarray(run.design.above_m, dtype=float)[win],
            "passes": np.array([float(self._passes)]),
            "time_s": np.array([run.sim_time_s]),
            "force_line": np.array(line if line is not None else (0.0, 0.0), dtype=float),
            "valid": np.array([line is not None], dtype=np.int8),
        }

    def _step_info(self, end: str = "") -> dict:
        ps = self._last["pass"]
        return {
            "site_seed": self.episode_seed,
            "passes": self._passes,
            "end": end,
            "invalid": self._last["invalid"],
            "pass": None if ps is None else ps.as_dict(),
            "sim_time_s": self._run.sim_time_s,
            "above_design_m3": self._above_m3(),
            "beyond_tolerance_m3": self._beyond_m3(),
            "overdig_m3": self._overdig_m3(),
            "return": self._returned,
        }
