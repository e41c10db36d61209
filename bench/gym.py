"""Benchmark: the Gymnasium environments (`digloop.gym`) — their speed, and the baselines' returns.

    python bench/gym.py [--seeds N] [--scenarios loam,clay_lens,boulder] [--sites loam] [--learn N] [--jobs J] [--speed-only]

1. Speed per core (one process): the per-tick environment (``digloop/Dig-v0``, one control tick a
   step, the fixed plan's action) over three loam digs, ``env_steps_per_s_tick``, against the
   same digs by `digloop.experiment.run_dig` timed in the same run (``loop_ticks_per_s``;
   ``env_over_loop_tick`` the ratio: what the environment's observation, reward and Python
   step cost on top of the closed loop); the per-pass environment (``digloop/Site-v0``, the
   site planner's actions) over one loam site, ``env_steps_per_s_pass``, against
   `digloop.site.run_site` on the same seed (``env_over_loop_pass``).
2. Vectorised over processes: ``gymnasium.vector.AsyncVectorEnv`` of 2 per-tick environments
   against 1, steps per second of all its environments together (``vector_scaling_2_over_1``;
   2.0 is perfect on 2 idle cores), and the same with 10 ticks a step
   (``vector_scaling_2_over_1_tps10``: the pipes' cost spread over more simulation).
3. The baselines' returns over ``--seeds`` (default 20) seeds 1, 2, …: per tick, the fixed plan
   and the envelope logic (`digloop.gym.policies.EnvelopePolicy`, on an envelope learned from
   ``--learn`` (default 20) nominal loam digs, seeds 1000, …) on each of ``--scenarios``
   (``return_tick_<policy>_<scenario>``, with the mean fill of the heaped capacity, time at
   relief and the fraction of digs a safe stop ended); per pass, the fixed multi-pass plan (no envelope) and the site planner (the
   envelope across passes) on each of ``--sites`` (``return_pass_<policy>_<site>``, with the
   sites finished and the passes).

The last line is one JSON object; ``bench_s`` is the bench's wall time.
"""

from __future__ import annotations

import os
import sys

sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import argparse  # noqa: E402
import json  # noqa: E402
import multiprocessing as mp  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import envelope as E  # noqa: E402
import digloop.gym  # noqa: E402,F401  (registers the environments)
from digloop.envelopes import learn_from_digs  # noqa: E402
from digloop.experiment import run_dig  # noqa: E402
from digloop.gym import DigEnv, SiteEnv  # noqa: E402
from digloop.gym.policies import EnvelopePolicy, FixedPassPolicy, FixedPlanPolicy, SitePlannerPolicy  # noqa: E402
from digloop.site import run_site  # noqa: E402

SPEED_SEEDS = (1, 2, 3)
VECTOR_STEPS = 3000


def _run(env, policy, seed: int) -> tuple[float, int, dict]:
    """(return, steps, last info) of one episode."""
    obs, info = env.reset(seed=seed)
    policy.reset()
    total, n = 0.0, 0
    while True:
        obs, r, term, trunc, info = env.step(policy(obs))
        total += r
        n += 1
        if term or trunc:
            return total, n, info


def _speed_tick() -> dict:
    env = DigEnv("loam")
    pol = FixedPlanPolicy()
    _run(env, pol, 0)  # warm: the design cache, the interpreter
    t0 = time.perf_counter()
    steps = sum(_run(env, pol, s)[1] for s in SPEED_SEEDS)
    env_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    ticks = sum(round(run_dig("loam", seed=s).sim_time_s / env.config.control_period_s) for s in SPEED_SEEDS)
    loop_s = time.perf_counter() - t0
    return {"env_steps_per_s_tick": steps / env_s, "loop_ticks_per_s": ticks / loop_s,
            "env_over_loop_tick": (steps / env_s) / (ticks / loop_s)}


def _speed_pass() -> dict:
    env = SiteEnv("loam")
    pol = SitePlannerPolicy(env)
    t0 = time.perf_counter()
    _, steps, _ = _run(env, pol, 1)
    env_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    passes = len(run_site("loam", seed=1).passes)
    loop_s = time.perf_counter() - t0
    return {"env_steps_per_s_pass": steps / env_s, "loop_passes_per_s": passes / loop_s,
            "env_over_loop_pass": (steps / env_s) / (passes / loop_s)}


def _vector_rate(n_envs: int, ticks_per_step: int) -> float:
    vec = gym.vector.AsyncVectorEnv([lambda: gym.make("digloop/Dig-v0", ticks_per_step=ticks_per_step)] * n_envs)
    try:
        vec.reset(seed=list(range(1, n_envs + 1)))
        act = np.tile([0.0, 1.0], (n_envs, 1))
        for _ in range(50):
            vec.step(act)
        steps = VECTOR_STEPS // ticks_per_step
        t0 = time.perf_counter()
        for _ in range(steps):
            vec.step(act)
        return n_envs * steps / (time.perf_counter() - t0)
    finally:
        vec.close()


def _vector() -> dict:
    out = {}
    for tps, key in ((1, "vector_scaling_2_over_1"), (10, "vector_scaling_2_over_1_tps10")):
        one, two = _vector_rate(1, tps), _vector_rate(2, tps)
        out[key] = two / one
        out[f"vector_env_steps_per_s_1_tps{tps}"] = one
        out[f"vector_env_steps_per_s_2_tps{tps}"] = two
    return out


def _tick_job(job: tuple[str, str, str, int]) -> dict:
    scenario, policy, envelope_path, seed = job
    env = DigEnv(scenario, envelope=envelope_path)
    pol = EnvelopePolicy(env) if policy == "envelope" else FixedPlanPolicy()
    ret, steps, info = _run(env, pol, seed)
    gt = env._plant.ground_truth()
    return {"return": ret, "fill": gt.fill_frac, "relief_s": info["relief_s"], "stopped": info["stopped"]}


def _pass_job(job: tuple[str, str, int]) -> dict:
    site, policy, seed = job
    env = SiteEnv(site, envelope=policy == "planner")
    pol = SitePlannerPolicy(env) if policy == "planner" else FixedPassPolicy(env)
    ret, steps, info = _run(env, pol, seed)
    return {"return": ret, "finished": info["end"] == "at_grade", "passes": info["passes"]}


def _returns(args, envelope_path: str) -> dict:
    seeds = range(1, args.seeds + 1)
    tick_jobs = [(sc, p, envelope_path, s) for sc in args.scenarios for p in ("fixed", "envelope") for s in seeds]
    pass_jobs = [(st, p, s) for st in args.sites for p in ("fixed", "planner") for s in seeds]
    with mp.get_context("spawn").Pool(args.jobs) as pool:
        tick = pool.map(_tick_job, tick_jobs, chunksize=1)
        passes = pool.map(_pass_job, pass_jobs, chunksize=1)
    out: dict = {}
    for sc in args.scenarios:
        for p in ("fixed", "envelope"):
            rows = [r for j, r in zip(tick_jobs, tick) if j[0] == sc and j[1] == p]
            out[f"return_tick_{p}_{sc}"] = float(np.mean([r["return"] for r in rows]))
            out[f"return_tick_{p}_{sc}_std"] = float(np.std([r["return"] for r in rows]))
            out[f"fill_tick_{p}_{sc}"] = float(np.mean([r["fill"] for r in rows]))
            out[f"relief_s_tick_{p}_{sc}"] = float(np.mean([r["relief_s"] for r in rows]))
            out[f"stopped_frac_tick_{p}_{sc}"] = float(np.mean([r["stopped"] for r in rows]))
    for st in args.sites:
        for p in ("fixed", "planner"):
            rows = [r for j, r in zip(pass_jobs, passes) if j[0] == st and j[1] == p]
            out[f"return_pass_{p}_{st}"] = float(np.mean([r["return"] for r in rows]))
            out[f"return_pass_{p}_{st}_std"] = float(np.std([r["return"] for r in rows]))
            out[f"finished_frac_pass_{p}_{st}"] = float(np.mean([r["finished"] for r in rows]))
            out[f"passes_pass_{p}_{st}"] = float(np.mean([r["passes"] for r in rows]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--scenarios", type=lambda s: s.split(","), default=["loam", "clay_lens", "boulder"])
    ap.add_argument("--sites", type=lambda s: s.split(","), default=["loam"])
    ap.add_argument("--learn", type=int, default=20, help="nominal loam digs the envelope is learned from")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="processes for the returns (the speeds: one)")
    ap.add_argument("--speed-only", action="store_true", help="only the speeds (1, 2), not the returns")
    args = ap.parse_args()
    t0 = time.perf_counter()
    out: dict = {}
    out.update(_speed_tick())
    out.update(_speed_pass())
    out.update(_vector())
    if not args.speed_only:
        with tempfile.TemporaryDirectory() as tmp:
            path = str(Path(tmp) / "envelope.json")
            E.save(learn_from_digs("loam", runs=args.learn, seed=1000), path)
            out.update(_returns(args, path))
        out["seeds"] = args.seeds
    out["bench_s"] = time.perf_counter() - t0
    for k, v in out.items():
        print(f"{k:42s} {v:.4g}" if isinstance(v, float) else f"{k:42s} {v}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
