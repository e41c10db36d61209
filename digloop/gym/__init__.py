"""Gymnasium environments of digloop (the optional extra: ``pip install ".[gym]"``).

Registers

* ``digloop/Dig-v0`` — `DigEnv`: one closed-loop dig, the policy driving the setpoint
  modifiers the envelope logic drives (depth offset rate, speed scale); the safety supervisor
  keeps the last word.
* ``digloop/Site-v0`` — `SiteEnv`: a site task (`digloop.site`) pass by pass, the policy
  choosing each pass's parameters from the ground the controller knows and the design.

``gymnasium.make("digloop/Dig-v0", scenario="clay_lens", envelope_runs=10)``; the spaces, the
rewards and the baselines' returns are in ``docs/gym.md``; the baselines are in
`digloop.gym.policies`.
"""

from __future__ import annotations

try:
    import gymnasium
except ImportError as e:  # pragma: no cover - the extra's absence
    raise ImportError('digloop.gym needs gymnasium: pip install ".[gym]"') from e

from .dig import DIG_PHASES, DigEnv, DigReward
from .site import SiteEnv, SiteReward

__all__ = ["DIG_PHASES", "DigEnv", "DigReward", "SiteEnv", "SiteReward"]

for _id, _entry in (("digloop/Dig-v0", "digloop.gym.dig:DigEnv"), ("digloop/Site-v0", "digloop.gym.site:SiteEnv")):
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point=_entry)
