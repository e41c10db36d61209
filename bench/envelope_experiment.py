"""Experiment: what the force envelope buys on ground the fixed plan cannot dig.

    python bench/envelope_experiment.py [--learn N] [--seeds N] [--band-lo STAT] [--band-hi STAT]
                                        [--noise-scale K] [--nominal N] [--nominal-learn A,B,…]

1. Learn an envelope from ``--learn`` (default 20) nominal loam digs, seeds 1000, 1001, …
   (disjoint from the test seeds 1, 2, …).
2. For ``--seeds`` (default 10) paired seeds 1, 2, … per condition — nominal loam, `clay_lens`,
   `boulder`, `low_ground`, and loam with the plan's speed scaled by 0.7 (and the scenario's
   duration by 1 / 0.7) and 1.3 — dig with
   three controllers: the fixed plan; the threshold rule a user would try first (back off and
   raise the cut when any sensed cap pressure exceeds 90 % of relief, no lower edge:
   `EnvelopeLogicConfig.threshold_rule`); the envelope logic. Report per condition and
   controller fill (fraction of heaped capacity and m³), time at relief, dig time, finished
   runs, adjustments, peak cap pressure.
3. Nominal ground and few learning runs: for ``--nominal`` (default 20) nominal loam seeds
   1, 2, … dig with the fixed plan and with the envelope logic on envelopes learned from the
   first 3, 6 and 20 of the learning digs (``--nominal-learn``): the fraction of digs the logic
   adjusted (``nominal_adjusted_frac_n3`` …), the fraction it adjusted although the fixed plan
   finishes the seed at ≥ 0.85 fill, ending more than 0.02 below the fixed plan's fill
   (``nominal_false_adjust_frac_n3`` …), and the mean fill (``nominal_fill_n3`` …, beside the
   fixed plan's ``nominal_fill_fixed``).
4. Learning on the job: an envelope of the first 3 learning digs, refined over the next 20
   seeds (`digloop.campaign.run_refining`, ``--refine-runs``), against the envelope learned in
   a batch from the same runs: ``refine_equals_batch`` (the files equal byte for byte),
   ``refine_added`` (the digs it took in).
5. Progress against sample indexing: the same learning runs give a progress-indexed and a
   sample-indexed (Hemami's) envelope; the fixed plan's digs at 0.7× and 1.3× speed (step 2)
   are the held-out runs for each band's coverage, and for the width of the progress band
   against the width of the sample band, each widened (by a common factor about its
   mid-line) to the same coverage.

``--noise-scale K`` runs everything (learning digs included) with the pressure and stroke
sensors' noise times K: the robustness of the figures to a noisier force estimate
(``estimate_rms_error_frac`` is the fixed plan's estimator RMS error on the nominal loam digs of
step 3, a fraction of the rated force, to show what the noise did to the estimate).

The last line is one JSON object (fractions, not %; "envelope" = the envelope logic's runs,
"rule" = the threshold rule's).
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
from controller.envelope_logic import BAND_HI, BAND_LO, EnvelopeLogicConfig  # noqa: E402
from controller.loop import ControllerConfig  # noqa: E402
from digloop.envelopes import record_dig  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402

# condition: (scenario, the plan's speed scale)
CONDITIONS = {
    "loam": ("loam", 1.0), "clay_lens": ("clay_lens", 1.0), "boulder": ("boulder", 1.0),
    "low_ground": ("low_ground", 1.0), "loam_x0.7": ("loam", 0.7), "loam_x1.3": ("loam", 1.3),
}
CONTROLLERS = ("fixed", "rule", "envelope")
LEARN_SEED = 1000
WIDEN_BINS = 0
NOMINAL_SEEDS = 20
NOMINAL_LEARN = (3, 6, 20)
#: a false adjustment: the fixed plan finishes the seed at ≥ this fill, and the logic's dig ends
#: more than FALSE_FILL_LOSS below the fixed plan's fill
FALSE_FIXED_FILL, FALSE_FILL_LOSS = 0.85, 0.02


def _row(summaries, capacity_m3: float) -> dict:
    fill = np.array([s.fill_frac for s in summaries])
    return {
        "fill_frac": float(fill.mean()), "fill_m3": float(fill.mean() * capacity_m3),
        "relief_s": float(np.mean([s.relief_time_s for s in summaries])),
        "dig_s": float(np.mean([s.dig_time_s for s in summaries])),
        "finished": int(sum(s.finished for s in summaries)),
        "adjustments": float(np.mean([s.adjustments for s in summaries])),
        "peak_cap_mpa": float(np.max([s.peak_cap_pressure_pa for s in summaries]) / 1e6),
        "stops": int(sum(s.stopped for s in summaries)),
    }


def _width_at_coverage(env: E.Envelope, runs, target: float) -> float:
    """Mean width of ``env``'s band scaled about its mid-line until it covers ``target`` of
    ``runs`` (bisection on the scale)."""
    parts = [E.band_along(env, r, "P", "min", "max") for r in runs]
    mid = np.concatenate([(lo + hi) / 2 for lo, hi, _ in parts])
    half = np.concatenate([(hi - lo) / 2 for lo, hi, _ in parts])
    v = np.concatenate([p for _, _, p in parts])

    def covered(f: float) -> float:
        return float(np.mean((v >= mid - half * f) & (v <= mid + half * f)))

    lo_f, hi_f = 0.0, 20.0
    for _ in range(40):
        f = 0.5 * (lo_f + hi_f)
        if covered(f) >= target:
            hi_f = f
        else:
            lo_f = f
    return float(np.mean(2 * half * hi_f))


def noisier(sc, k: float):
    """``sc`` with its pressure and stroke sensors' noise times ``k``."""
    if k == 1.0:
        return sc
    sensors = dataclasses.replace(sc.sensors, noise_frac=sc.sensors.noise_frac * k, length_noise_m=sc.sensors.length_noise_m * k)
    return dataclasses.replace(sc, sensors=sensors)


def nominal_study(m: K.Machine, cfg: ControllerConfig, learned: list, ids: list, seeds: int, sizes, logic,
                  noise: float = 1.0, tol: E.Tolerance = E.DEFAULT_TOLERANCE) -> dict:
    """Step 3 of the module docstring: the figures of ``seeds`` nominal loam digs with the fixed
    plan and with envelopes of the first n of ``learned`` for n in ``sizes``; ``logic(env)`` is
    the envelope logic on an envelope."""
    sc = noisier(load_scenario("loam"), noise)
    fixed = [record_dig(dataclasses.replace(sc, seed=seed), m, None, cfg)[1] for seed in range(1, seeds + 1)]
    out = {"nominal_fill_fixed": float(np.mean([f.fill_frac for f in fixed])),
           "estimate_rms_error_frac": float(np.mean([f.estimator_rms_error_frac for f in fixed]))}
    for n in sizes:
        env = E.learn(learned[:n], tolerance=tol, run_ids=ids[:n], machine=m.name, soil="loam")
        c = dataclasses.replace(cfg, envelope=logic(env))
        digs = [record_dig(dataclasses.replace(sc, seed=seed), m, None, c)[1] for seed in range(1, seeds + 1)]
        adjusted = [d.adjustments > 0 for d in digs]
        false = [a and f.finished and f.fill_frac >= FALSE_FIXED_FILL and d.fill_frac < f.fill_frac - FALSE_FILL_LOSS
                 for a, f, d in zip(adjusted, fixed, digs)]
        out[f"nominal_false_adjust_frac_n{n}"] = float(np.mean(false))
        out[f"nominal_adjusted_frac_n{n}"] = float(np.mean(adjusted))
        out[f"nominal_fill_n{n}"] = float(np.mean([d.fill_frac for d in digs]))
        print(f"nominal loam, envelope of {n:2d} digs: adjusted {sum(adjusted)}/{seeds}, false {sum(false)}/{seeds}, "
              f"fill {out[f'nominal_fill_n{n}']:.3f} (fixed {out['nominal_fill_fixed']:.3f})")
    return out


def refine_study(m: K.Machine, cfg: ControllerConfig, sc, learned: list, ids: list, runs: int) -> dict:
    """Step 4 of the module docstring (the learning digs ``learned`` have seeds ``ids``)."""
    import tempfile
    from pathlib import Path

    from digloop.campaign import run_refining

    seeds = [ids[2] + 1 + k for k in range(runs)]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "refined.json"
        start = E.learn(learned[:3], run_ids=ids[:3], machine=m.name, soil="loam")
        E.save(start, path)
        _, added = run_refining(sc, m, seeds, start, path, Path(tmp) / "runs")
        known = dict(zip(ids, learned))
        batch_runs = [known[i] if i in known else record_dig(dataclasses.replace(sc, seed=i), m, None, cfg)[0]
                      for i in ids[:3] + added]
        batch = E.learn(batch_runs, run_ids=ids[:3] + added, machine=m.name, soil="loam")
        equal = E.store.dumps(batch) == path.read_text()
    print(f"refined from 3 digs over {runs} more: {len(added)} added, equal to the batch: {equal}")
    return {"refine_equals_batch": equal, "refine_added": len(added)}


def _arguments():
    """The options, checked: (args, the reaction fields of --set, the conditions, the step-3 sizes)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--learn", type=int, default=20, help="nominal loam digs to learn from (default 20)")
    ap.add_argument("--seeds", type=int, default=10, help="paired seeds per condition (default 10)")
    ap.add_argument("--band-lo", default=BAND_LO, help=f"the band's lower edge: lower, min or mean (default {BAND_LO})")
    ap.add_argument("--band-hi", default=BAND_HI, help=f"the band's upper edge: upper or max (default {BAND_HI})")
    ap.add_argument("--widen-bins", type=int, default=WIDEN_BINS, help=f"the band's tolerance along the path, bins (default {WIDEN_BINS})")
    ap.add_argument("--conditions", default=",".join(CONDITIONS), help="comma-separated subset of the conditions (empty: none)")
    ap.add_argument("--upper", type=float, default=E.Tolerance().upper, help="the envelopes' upper-edge fraction (envelope.Tolerance)")
    ap.add_argument("--lower", type=float, default=E.Tolerance().lower, help="the envelopes' lower-edge fraction (envelope.Tolerance)")
    ap.add_argument("--refine-runs", type=int, default=20, help="seeds the 3-dig envelope is refined over (default 20; 0: skip)")
    ap.add_argument("--noise-scale", type=float, default=1.0, help="the sensors' noise times K, everywhere (default 1)")
    ap.add_argument("--nominal", type=int, default=NOMINAL_SEEDS, help=f"nominal loam seeds of step 3 (default {NOMINAL_SEEDS}; 0: skip it)")
    ap.add_argument("--nominal-learn", default=",".join(map(str, NOMINAL_LEARN)),
                    help="learning digs of step 3's envelopes, comma-separated, each ≤ --learn (default 3,6,20)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a field of the logic's reaction (EnvelopeLogicConfig, e.g. depth_rate_mps=0.2), for both the rule and the envelope; repeatable")
    args = ap.parse_args()
    fields = {f.name: f.type for f in dataclasses.fields(EnvelopeLogicConfig)}
    reaction: dict[str, float] = {}
    for item in args.set:
        name, _, value = item.partition("=")
        # the band, the period and what for_envelope derives from the plan are not reaction fields
        derived = ("band", "index", "n_ref", "control_period_s", "on_cap_pressure", "raise_max_m", "deepen_max_m",
                   "back_off_ds", "back_min_s", "hold_ds", "clear_ds", "relief_pa")
        if name not in fields or name in derived or name.startswith("_"):
            ap.error(f"--set: {name!r} is not a reaction field of EnvelopeLogicConfig")
        try:
            reaction[name] = int(value) if fields[name] == "int" else float(value)
        except ValueError:
            ap.error(f"--set: {item!r}: {value!r} is not a number")
    conditions = [c for c in args.conditions.split(",") if c]
    try:
        sizes = [int(n) for n in args.nominal_learn.split(",") if n]
    except ValueError:
        ap.error(f"--nominal-learn: {args.nominal_learn!r} is not a list of integers")
    if any(not 1 <= n <= args.learn for n in sizes):
        ap.error(f"--nominal-learn: each must be in 1…{args.learn} (--learn)")
    unknown = [c for c in conditions if c not in CONDITIONS]
    if unknown:
        ap.error(f"--conditions: unknown {', '.join(unknown)} (known: {', '.join(CONDITIONS)})")
    if not args.noise_scale > 0:
        ap.error(f"--noise-scale: must be > 0, got {args.noise_scale!r}")
    if args.refine_runs > 0 and args.learn < 3:
        ap.error("--refine-runs: needs --learn ≥ 3 (the envelope it starts from)")
    return args, reaction, conditions, sizes


def main() -> None:
    args, reaction, conditions, sizes = _arguments()
    t0 = time.perf_counter()
    m = K.default_machine()
    capacity = m.bucket_capacity_m3
    sc_loam = noisier(load_scenario("loam"), args.noise_scale)
    cfg = ControllerConfig.build(m, sc_loam.control_period_s)
    learned, ids = [], []
    for k in range(args.learn):
        run, _ = record_dig(dataclasses.replace(sc_loam, seed=LEARN_SEED + k), m, None, cfg)
        learned.append(run)
        ids.append(LEARN_SEED + k)
    tol = E.Tolerance(args.upper, args.lower, E.Tolerance().confidence, E.Tolerance().pool_bins)
    env = E.learn(learned, tolerance=tol, run_ids=ids, machine=m.name, soil="loam")
    env_sample = E.learn(learned, index="sample", run_ids=ids, machine=m.name, soil="loam")

    def controllers(scale: float) -> dict[str, ControllerConfig]:
        base = cfg if scale == 1.0 else dataclasses.replace(cfg, plan=dataclasses.replace(cfg.plan, speed_mps=cfg.plan.speed_mps * scale))
        return {
            "fixed": base,
            "rule": dataclasses.replace(base, envelope=EnvelopeLogicConfig.threshold_rule(
                base.plan, m.working_pressure_pa, base.control_period_s, **reaction)),
            "envelope": dataclasses.replace(base, envelope=logic(env, base.plan)),
        }

    def logic(e: E.Envelope, plan=cfg.plan) -> EnvelopeLogicConfig:
        return dataclasses.replace(cfg, plan=plan).with_envelope(
            e, lo=args.band_lo, hi=args.band_hi, widen_bins=args.widen_bins, **reaction).envelope

    nominal = nominal_study(m, cfg, learned, ids, args.nominal, sizes, logic, args.noise_scale, tol) if args.nominal > 0 else {}
    if args.refine_runs > 0:
        nominal |= refine_study(m, cfg, sc_loam, learned, ids, args.refine_runs)
    table: dict[str, dict[str, dict]] = {}
    held = []
    for cond in conditions:
        scenario, scale = CONDITIONS[cond]
        sc = noisier(load_scenario(scenario), args.noise_scale)
        if scale < 1.0:  # a slower plan gets the time it needs, as the nominal one has
            sc = dataclasses.replace(sc, duration_s=sc.duration_s / scale)
        runs: dict[str, list] = {c: [] for c in CONTROLLERS}
        for ctl, c in controllers(scale).items():
            for seed in range(1, args.seeds + 1):
                run, summary = record_dig(dataclasses.replace(sc, seed=seed), m, None, c)
                runs[ctl].append(summary)
                if ctl == "fixed" and scale != 1.0:
                    held.append(run)
        table[cond] = {ctl: _row(s, capacity) for ctl, s in runs.items()}
    if held:
        cmp = E.compare(env, env_sample, held)
        width_ratio = _width_at_coverage(env, held, cmp.coverage_a) / _width_at_coverage(env_sample, held, cmp.coverage_a)
    else:
        cmp, width_ratio = None, float("nan")

    print(f"envelope from {args.learn} loam digs (seeds {LEARN_SEED}…), {args.seeds} paired seeds per condition; "
          f"band {args.band_lo}…{args.band_hi}")
    print(f"{'condition':<11} {'controller':<9} {'fill':>5} {'m³':>5} {'relief s':>8} {'dig s':>6} {'finished':>8} {'adjust':>6} "
          f"{'peak MPa':>8} {'stops':>5}")
    for cond, rows in table.items():
        for ctl, r in rows.items():
            print(f"{cond:<11} {ctl:<9} {r['fill_frac']:5.2f} {r['fill_m3']:5.2f} {r['relief_s']:8.2f} {r['dig_s']:6.2f} "
                  f"{r['finished']:>5}/{args.seeds:<2} {r['adjustments']:6.1f} {r['peak_cap_mpa']:8.1f} {r['stops']:>5}")
    if cmp is not None:
        print(f"held-out loam at speed ×0.7 and ×1.3 ({len(held)} digs): coverage progress {cmp.coverage_a:.3f}, "
              f"sample {cmp.coverage_b:.3f}; width at equal coverage, progress / sample {width_ratio:.2f}")

    def get(cond: str, ctl: str, key: str) -> float:
        return table[cond][ctl][key] if cond in table else float("nan")

    def reduction(cond: str, ctl: str = "envelope") -> float:
        f = get(cond, "fixed", "relief_s")
        return 1.0 - get(cond, ctl, "relief_s") / f if f > 0 else float("nan")

    hard = [table[c]["envelope"] for c in ("clay_lens", "boulder") if c in table]
    figures = {
        "lens_relief_reduction": reduction("clay_lens"),
        "boulder_relief_reduction": reduction("boulder"),
        "hard_finished_frac": sum(r["finished"] for r in hard) / (len(hard) * args.seeds) if hard else float("nan"),
        "hard_fill_min": min((r["fill_frac"] for r in hard), default=float("nan")),
        "low_ground_fill": get("low_ground", "envelope", "fill_frac"),
        "low_ground_fill_fixed": get("low_ground", "fixed", "fill_frac"),
        "low_ground_fill_rule": get("low_ground", "rule", "fill_frac"),
        "lens_relief_reduction_rule": reduction("clay_lens", "rule"),
        "boulder_relief_reduction_rule": reduction("boulder", "rule"),
        "nominal_fill": get("loam", "envelope", "fill_frac"),
        "nominal_time_ratio": get("loam", "envelope", "dig_s") / get("loam", "fixed", "dig_s"),
        "nominal_adjustments_per_run": get("loam", "envelope", "adjustments"),
        "progress_coverage_speed": cmp.coverage_a if cmp else float("nan"),
        "sample_coverage_speed": cmp.coverage_b if cmp else float("nan"),
        "progress_vs_sample_width_ratio": width_ratio,
        **nominal,
        "experiment_s": time.perf_counter() - t0,
    }
    # NaN (a condition left out with --conditions) as null: the line stays strict JSON
    print(json.dumps({k: v if isinstance(v, (bool, int)) else (None if v != v else round(v, 1 if k == "experiment_s" else 4))
                      for k, v in figures.items()}))


if __name__ == "__main__":
    main()
