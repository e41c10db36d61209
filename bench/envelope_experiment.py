"""Experiment: what the force envelope buys on ground the fixed plan cannot dig.

    python bench/envelope_experiment.py [--learn N] [--seeds N]

1. Learn an envelope from ``--learn`` (default 20) nominal loam digs, seeds 1000, 1001, …
   (disjoint from the test seeds 1, 2, …).
2. For ``--seeds`` (default 10) paired seeds 1, 2, … per condition — nominal loam, `clay_lens`,
   `boulder`, `low_ground` — dig with the fixed plan and with the envelope logic; report per
   condition and controller fill (m³ and fraction of heaped capacity), time at relief, dig
   time, finished runs, adjustments.
3. Progress against sample indexing: the same learning runs give a progress-indexed and a
   sample-indexed (Hemami's) envelope; held-out loam digs with the plan's speed scaled by 0.7
   and 1.3 measure each band's coverage, and the width of the progress band against the width
   of the sample band widened (by a common factor about its mid-line) to the same coverage.

Not yet here: the threshold-rule controller (back off when a cap pressure exceeds 90 % of
relief) the issue compares against.

The last line is one JSON object (fractions, not %).
"""

from __future__ import annotations

import os
import sys

sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import envelope as E  # noqa: E402
import kinematics as K  # noqa: E402
from controller.envelope_logic import EnvelopeLogicConfig  # noqa: E402
from controller.loop import ControllerConfig  # noqa: E402
from digloop.envelopes import record_dig  # noqa: E402
from digloop.experiment import run_dig  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402

CONDITIONS = ("loam", "clay_lens", "boulder", "low_ground")
LEARN_SEED = 1000


def _row(summaries, capacity_m3: float) -> dict:
    fill = np.array([s.fill_frac for s in summaries])
    return {
        "fill_frac": float(fill.mean()), "fill_m3": float(fill.mean() * capacity_m3),
        "relief_s": float(np.mean([s.relief_time_s for s in summaries])),
        "dig_s": float(np.mean([s.dig_time_s for s in summaries])),
        "finished": int(sum(s.finished for s in summaries)),
        "adjustments": float(np.mean([s.adjustments for s in summaries])),
    }


def _width_at_coverage(env: E.Envelope, runs, target: float) -> float:
    """Mean width of ``env``'s band scaled about its mid-line until it covers ``target`` of
    ``runs`` (bisection on the scale)."""
    lo_f, hi_f = 0.0, 20.0
    look = env.lookup("P")
    mid = (np.asarray(look.lo) + np.asarray(look.hi)) / 2
    half = (np.asarray(look.hi) - np.asarray(look.lo)) / 2
    centres = (np.arange(env.n_bins) + 0.5) / env.n_bins

    def cov_width(f: float) -> tuple[float, float]:
        inside, width, n = 0, 0.0, 0
        for r in runs:
            x = r.s if env.index == "progress" else np.clip(r.k / env.n_ref, 0.0, 1.0)
            m = np.interp(x, centres, mid)
            h = np.interp(x, centres, half) * f
            v = r.forces["P"]
            inside += int(np.sum((v >= m - h) & (v <= m + h)))
            width += float(np.sum(2 * h))
            n += v.size
        return inside / n, width / n

    for _ in range(40):
        f = 0.5 * (lo_f + hi_f)
        if cov_width(f)[0] >= target:
            hi_f = f
        else:
            lo_f = f
    return cov_width(hi_f)[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--learn", type=int, default=20, help="nominal loam digs to learn from (default 20)")
    ap.add_argument("--seeds", type=int, default=10, help="paired seeds per condition (default 10)")
    ap.add_argument("--band-lo", default="min", help="the band's lower edge: min (default) or a quantile, e.g. q0.5")
    ap.add_argument("--speed-scale-min", type=float, default=None, help="the logic's lowest speed scale (default: its own)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    m = K.default_machine()
    capacity = m.bucket_capacity_m3
    sc_loam = load_scenario("loam")
    cfg = ControllerConfig.build(m, sc_loam.control_period_s)
    learned, ids = [], []
    for k in range(args.learn):
        run, _ = record_dig(dataclasses.replace(sc_loam, seed=LEARN_SEED + k), m, None, cfg)
        learned.append(run)
        ids.append(LEARN_SEED + k)
    env = E.learn(learned, run_ids=ids, machine=m.name, soil="loam")
    env_sample = E.learn(learned, index="sample", run_ids=ids, machine=m.name, soil="loam")
    extra = {} if args.speed_scale_min is None else {"speed_scale_min": args.speed_scale_min}
    cfg_env = dataclasses.replace(cfg, envelope=EnvelopeLogicConfig.for_envelope(
        env, cfg.control_period_s, cfg.plan.raise_max_m, cfg.plan.deepen_max_m, lo=args.band_lo, **extra))
    table: dict[str, dict[str, dict]] = {}
    for cond in CONDITIONS:
        fixed, adjusted = [], []
        for seed in range(1, args.seeds + 1):
            fixed.append(run_dig(cond, m, seed, config=cfg))
            adjusted.append(run_dig(cond, m, seed, config=cfg_env))
        table[cond] = {"fixed": _row(fixed, capacity), "envelope": _row(adjusted, capacity)}
    # progress vs sample indexing on digs at other speeds
    held = []
    for scale in (0.7, 1.3):
        plan = dataclasses.replace(cfg.plan, speed_mps=cfg.plan.speed_mps * scale)
        cfg_s = dataclasses.replace(cfg, plan=plan)
        for seed in range(1, min(args.seeds, 5) + 1):
            run, _ = record_dig(dataclasses.replace(sc_loam, seed=seed), m, None, cfg_s)
            held.append(run)
    cmp = E.compare(env, env_sample, held)
    width_ratio = _width_at_coverage(env, held, cmp.coverage_a) / _width_at_coverage(env_sample, held, cmp.coverage_a)

    print(f"envelope from {args.learn} loam digs (seeds {LEARN_SEED}…), {args.seeds} paired seeds per condition; "
          f"band {args.band_lo}…max, speed scale min {cfg_env.envelope.speed_scale_min}")
    print(f"{'condition':<11} {'controller':<9} {'fill':>6} {'m³':>6} {'relief s':>9} {'dig s':>7} {'finished':>9} {'adjust':>7}")
    for cond, rows in table.items():
        for ctl, r in rows.items():
            print(f"{cond:<11} {ctl:<9} {r['fill_frac']:6.2f} {r['fill_m3']:6.2f} {r['relief_s']:9.2f} {r['dig_s']:7.2f} "
                  f"{r['finished']:>6}/{args.seeds:<2} {r['adjustments']:7.1f}")
    print(f"held-out loam at speed ×0.7 and ×1.3: coverage progress {cmp.coverage_a:.3f}, sample {cmp.coverage_b:.3f}; "
          f"width at equal coverage, progress / sample {width_ratio:.2f}")

    def reduction(cond: str) -> float:
        f = table[cond]["fixed"]["relief_s"]
        return 1.0 - table[cond]["envelope"]["relief_s"] / f if f > 0 else float("nan")

    hard = [table[c]["envelope"] for c in ("clay_lens", "boulder")]
    print(json.dumps({
        "lens_relief_reduction": round(reduction("clay_lens"), 4),
        "boulder_relief_reduction": round(reduction("boulder"), 4),
        "hard_finished_frac": round(sum(r["finished"] for r in hard) / (2 * args.seeds), 4),
        "hard_fill_min": round(min(r["fill_frac"] for r in hard), 4),
        "low_ground_fill": round(table["low_ground"]["envelope"]["fill_frac"], 4),
        "low_ground_fill_fixed": round(table["low_ground"]["fixed"]["fill_frac"], 4),
        "nominal_fill": round(table["loam"]["envelope"]["fill_frac"], 4),
        "nominal_time_ratio": round(table["loam"]["envelope"]["dig_s"] / table["loam"]["fixed"]["dig_s"], 4),
        "nominal_adjustments_per_run": round(table["loam"]["envelope"]["adjustments"], 4),
        "progress_coverage_speed": round(cmp.coverage_a, 4),
        "sample_coverage_speed": round(cmp.coverage_b, 4),
        "progress_vs_sample_width_ratio": round(width_ratio, 4),
        "experiment_s": round(time.perf_counter() - t0, 1),
    }))


if __name__ == "__main__":
    main()
