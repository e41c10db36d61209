"""A random policy against a baseline in digloop's Gymnasium environments, their returns plotted.

    python scripts/gym_returns.py [--env dig|site|both] [--seeds N] [--learn N] [--ticks-per-step K] [--out returns.rrd]

``dig``: the per-tick environment on the clay-lens scenario (ground the envelope answers), the
random policy against the envelope logic (`digloop.gym.policies.EnvelopePolicy`, on an
envelope learned from ``--learn`` nominal loam digs). ``site``: the per-pass environment on
the loam site, the random policy against the site planner. Each policy runs ``--seeds``
episodes (seeds 1, 2, …); the returns are printed and written to a Rerun recording with the
episode as its timeline (``rerun returns.rrd`` plots them). A policy is any callable
``policy(obs) -> action``: put your own in its place.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

import digloop.gym  # noqa: F401  (registers digloop/Dig-v0 and digloop/Site-v0)
import gymnasium as gym
from digloop.envelopes import learn_from_digs
from digloop.gym.policies import EnvelopePolicy, RandomPolicy, SitePlannerPolicy
from viz.log import save_atomic

TIMELINE = "episode"


def episode_return(env, policy, seed: int) -> float:
    obs, _ = env.reset(seed=seed)
    policy.reset()
    total = 0.0
    while True:
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        total += float(reward)
        if terminated or truncated:
            return total


def _dig(args) -> tuple[object, dict]:
    envelope = learn_from_digs("loam", runs=args.learn, seed=1000)
    env = gym.make("digloop/Dig-v0", scenario="clay_lens", envelope=envelope, ticks_per_step=args.ticks_per_step)
    return env, {"random": RandomPolicy(env, seed=0), "envelope": EnvelopePolicy(env)}


def _site(args) -> tuple[object, dict]:
    env = gym.make("digloop/Site-v0", site="loam", max_passes=args.max_passes)
    return env, {"random": RandomPolicy(env, seed=0), "planner": SitePlannerPolicy(env)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", choices=("dig", "site", "both"), default="dig")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--learn", type=int, default=10, help="nominal loam digs the envelope is learned from")
    ap.add_argument("--ticks-per-step", type=int, default=1, help="the per-tick environment's ticks per step")
    ap.add_argument("--max-passes", type=int, default=12, help="the per-pass environment's passes per episode")
    ap.add_argument("--out", type=Path, default=Path("returns.rrd"))
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error("--seeds: must be ≥ 1")
    returns: dict[str, list[float]] = {}
    for kind in (("dig", "site") if args.env == "both" else (args.env,)):
        env, policies = (_dig if kind == "dig" else _site)(args)
        for name, policy in policies.items():
            returns[f"{kind}/{name}"] = [episode_return(env, policy, seed) for seed in range(1, args.seeds + 1)]
        env.close()
    for key, values in returns.items():
        print(f"{key:16s} mean return {np.mean(values):8.3f}  (min {np.min(values):.3f}, max {np.max(values):.3f})")

    def fill(rec: rr.RecordingStream) -> None:
        for key, values in returns.items():
            rec.log(f"returns/{key}", rr.SeriesPoints(names=key, marker_sizes=4.0), static=True)
            rec.send_columns(f"returns/{key}", indexes=[rr.TimeColumn(TIMELINE, sequence=np.arange(1, len(values) + 1))],
                             columns=rr.Scalars.columns(scalars=np.asarray(values)))

    views = [rrb.TimeSeriesView(origin=f"returns/{kind}", name=f"returns: {kind}") for kind in sorted({k.split("/")[0] for k in returns})]
    save_atomic(args.out, "digloop-gym", "digloop-gym-returns", rrb.Blueprint(rrb.Vertical(*views)), "returns", fill)
    print(f"wrote {args.out}: rerun {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
