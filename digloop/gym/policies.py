"""Baseline policies for the environments (`digloop.gym`): callables ``policy(obs) -> action``
with a ``reset()`` for a new episode.

Per tick (`DigEnv`): `FixedPlanPolicy` (the nominal plan: no offset, full speed — what
`digloop.experiment.run_dig` digs without an envelope) and `EnvelopePolicy` (the envelope logic,
`controller.envelope_logic`, run on the observation). Per pass (`SiteEnv`): `FixedPassPolicy`
(equal layers at the machine's default cut depth, `digloop.site`'s ``fixed`` planner) and
`SitePlannerPolicy` (the site planner, ``adaptive``). `RandomPolicy` samples the action space.
"""

from __future__ import annotations

import math

import numpy as np

from controller import envelope_logic as _logic
from controller.trajectory import PHASES, progress_near

from .dig import DIG_PHASES

__all__ = ["EnvelopePolicy", "FixedPassPolicy", "FixedPlanPolicy", "RandomPolicy", "SitePlannerPolicy"]

_CUT_PHASES = ("penetrate", "drag")


class RandomPolicy:
    """Uniform samples of ``env``'s action space, from its own generator (``seed``)."""

    def __init__(self, env, seed: int = 0) -> None:
        self.space = env.action_space
        self.space.seed(seed)

    def reset(self) -> None:
        pass

    def __call__(self, obs) -> np.ndarray:
        return self.space.sample()


class FixedPlanPolicy:
    """The nominal plan: the depth offset held at zero, the path at full speed."""

    def __init__(self, env=None) -> None:
        pass

    def reset(self) -> None:
        pass

    def __call__(self, obs) -> np.ndarray:
        return np.array([0.0, 1.0])


class EnvelopePolicy:
    """The envelope logic (`controller.envelope_logic.step`) as a policy of `DigEnv`, from the
    observation alone: the band, the estimated digging force, the highest sensed cap
    pressure, the contents estimate and the tool point (for where the bucket is along the path
    while it backs off). Its decision — the next tick's depth offset and speed scale — becomes
    the action (the offset's change over the step as a rate).

    With ``ticks_per_step`` 1 this is the controller's own envelope logic, but for one thing:
    a back-off that timed out with the bucket ahead of the path moves the path on to it in the
    controller (`controller.envelope_logic.follow`); the action has no such jump, so here the
    path runs back on as it is."""

    def __init__(self, env) -> None:
        u = env.unwrapped
        if u.envelope_logic is None:
            raise ValueError("env: has no envelope (give DigEnv an envelope or envelope_runs)")
        self.logic = u.envelope_logic
        self.plan = u.config.plan
        self.dt = u.config.control_period_s * u.ticks_per_step
        self.state = _logic.init(self.logic)

    def reset(self) -> None:
        self.state = _logic.init(self.logic)

    def __call__(self, obs) -> np.ndarray:
        valid = obs["valid"]
        s = float(obs["s"][0])
        phase = DIG_PHASES[int(obs["phase"])]
        depth, speed = float(obs["depth_offset_m"][0]), float(obs["speed_scale"][0])
        p_n = float(obs["digging_force_n"][0]) if valid[1] else math.nan
        p_cap = float(np.max(obs["p_cap_pa"])) if valid[0] else math.nan
        bank = float(obs["bank_m3"][0]) if valid[4] else math.nan
        bucket_s0 = math.nan
        if self.state.side > 0 and valid[3]:
            bucket_s0 = progress_near(self.plan, s, 0.0, float(obs["tool_xy_m"][0]), float(obs["tool_xy_m"][1]))
        # the action cannot move the path's progress: no bucket position to back off from
        decision, self.state = _logic.step(self.logic, self.state, s, p_n, phase in PHASES, phase in _CUT_PHASES,
                                           depth, speed, p_cap, bank, math.nan, math.nan, bucket_s0,
                                           phase == "curl")
        return np.array([(decision.depth_offset_m - depth) / self.dt, decision.speed_scale])


class _SitePolicy:
    """A site planner of `digloop.site` as a policy of `SiteEnv`: it plans from what the
    environment's controller knows (the known ground, the force model, the ground left out),
    none of it the simulator's truth."""

    planner = ""

    def __init__(self, env) -> None:
        self.env = env.unwrapped

    def reset(self) -> None:
        pass

    def __call__(self, obs) -> np.ndarray:
        return self.env.planner_action(self.planner)


class FixedPassPolicy(_SitePolicy):
    """Equal layers at the machine's default cut depth (in ``SiteEnv(envelope=False)``:
    `digloop.site.run_site` with ``planner="fixed"``)."""

    planner = "fixed"


class SitePlannerPolicy(_SitePolicy):
    """The site planner: force-aware layer thickness, finishing passes (`controller.passes`)."""

    planner = "adaptive"
