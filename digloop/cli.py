"""The ``digloop`` command line.

    digloop rate [--machine FILE] [--json]     ratings and working range of a machine
    digloop dig [--scenario NAME|FILE] [--machine FILE] [--seed S] [--runs N]
                [--envelope FILE | --learn K [--learn-scenario NAME|FILE]] [--calibration FILE]
                [--jobs J] [--engine process|ray [--address ADDR]] [--out DIR] [--rrd FILE]
                [--spawn] [--quiet] [--json]
                                               closed-loop digs in the simulator (seeds S, S+1, …),
                                               their run logs, summary.json and a recording
    digloop replay LOG… --rrd FILE [--machine FILE]
                                               run logs into a Rerun recording
    digloop estimate LOG [--machine FILE] [--calibration FILE] -o OUT [--json]
                                               the force from a recording of pressures and strokes
    digloop excite [--scenario NAME|FILE] [--machine FILE] [--seed S] [--duration T] -o LOG [--json]
                                               a scripted free-motion run for a calibration
    digloop calibrate LOG [--machine FILE] -o CALIB [--json]
                                               gravity, inertia and seal friction from a
                                               free-motion log (digloop.calibrate)
    digloop envelope learn [--scenario NAME|FILE] [--machine FILE] --runs N [--seed S]
                           [--bins B] [--index progress|sample] -o FILE
                                               learn a force envelope from N digs
    digloop envelope learn RUN_LOG… [--bins B] [--index progress|sample] -o FILE
                                               … or from recorded runs
    digloop envelope show FILE [--json]        what an envelope file holds

A usage error (an unknown option, a bad value, a scenario or machine file that does not load)
prints one line naming the option, file or field to stderr and exits with 2; anything else
that raises is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from typing import NoReturn, Sequence

import kinematics as K
from digloop._args import seed as _seed_arg


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors on one line (argparse prints the usage above them)."""

    def error(self, message: str) -> NoReturn:
        message = " ".join(message.splitlines())  # an argument may hold a newline
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _fail(e: Exception) -> int:
    print("digloop: " + " ".join(str(e).splitlines()), file=sys.stderr)
    return 2


def _load_machine(arg: str | None) -> K.Machine:
    return K.find_machine(arg)


def cmd_rate(args: argparse.Namespace) -> int:
    m = _load_machine(args.machine)
    r = K.machine_ratings(m)
    if args.json:
        print(json.dumps(r.as_dict(), indent=None))
        return 0
    deg = 180.0 / 3.141592653589793
    print(f"machine: {m.name}")
    if m.source:
        print(f"source:  {m.source}")
    print()
    print("ISO 6015 tool forces (maxima over the working range, gravity excluded)")
    print(f"  bucket force    {r.bucket_force_n / 1e3:8.1f} kN   limited by the {r.bucket_force_limiting} cylinder")
    print(f"  stick force     {r.stick_force_n / 1e3:8.1f} kN   limited by the {r.stick_force_limiting} cylinder")
    print()
    print("working range (from the slew axis and the ground)")
    print(f"  reach at ground {r.reach_at_ground_m:8.2f} m")
    print(f"  maximum reach   {r.max_reach_m:8.2f} m")
    print(f"  digging depth   {r.digging_depth_m:8.2f} m")
    print(f"  cutting height  {r.cutting_height_m:8.2f} m")
    print(f"  loading height  {r.loading_height_m:8.2f} m")
    print()
    print("joint ranges implied by the strokes (D-H angles)")
    for c, lo, hi in zip(m.cylinders, m.q_min, m.q_max):
        print(f"  {c.name:<7} {lo * deg:7.1f}° … {hi * deg:6.1f}°   ({c.count} × Ø{c.bore_m * 1e3:.0f} mm, stroke {c.stroke_m:.3f} m)")
    return 0


def _print_summary(s) -> None:
    end = "finished" if s.finished else ("stopped by the supervisor: " + ", ".join(s.stop_reasons) if s.stopped else "time out")
    print(f"dig: scenario {s.scenario}, machine {s.machine}, seed {s.seed} — {end} at t = {s.sim_time_s:.2f} s")
    print(f"  dig time (penetrate + drag + curl)  {s.dig_time_s:7.2f} s")
    print(f"  bucket fill                         {s.fill_frac * 100:7.1f} %   ({s.payload_kg:.0f} kg)")
    if s.payload_est_kg == s.payload_est_kg:
        print(f"  payload weighed while carried       {s.payload_est_kg:7.0f} kg ± {s.payload_sigma_kg:.0f} kg  ({s.carried_s:.1f} s carried)")
    print(f"  peak digging force, true / est.     {s.peak_digging_force_n / 1e3:7.1f} / {s.peak_digging_force_est_n / 1e3:.1f} kN")
    print(f"  estimator RMS force error           {s.estimator_rms_error_n / 1e3:7.2f} kN  ({s.estimator_rms_error_frac * 100:.1f} % of rated bucket force)")
    print(f"  direction error (|F| > 20 % rating) {s.direction_error_deg:7.1f} °")
    print(f"  tool-point tracking error RMS / max {s.tracking_rms_m * 1e3:7.0f} / {s.tracking_max_m * 1e3:.0f} mm")
    print(f"  safety interventions                {s.safety_interventions:7d} ticks  {', '.join(s.intervention_reasons)}")
    print(f"  time at relief (dig phases)         {s.relief_time_s:7.2f} s, peak cap pressure {s.peak_cap_pressure_pa / 1e6:.1f} MPa")
    if s.envelope is not None:
        print(f"  envelope                            {s.envelope}")
        print(f"  time above / below the band         {s.time_above_band_s:7.2f} / {s.time_below_band_s:.2f} s, {s.adjustments} adjustments")
    print(f"  controller tick median / p99        {s.tick_median_us:7.1f} / {s.tick_p99_us:.1f} µs")


def _print_campaign(summaries, machine: K.Machine) -> None:
    cap = machine.bucket_capacity_m3
    print(f"{'seed':>6} {'end':<9} {'fill':>6} {'m³':>5} {'relief s':>8} {'dig s':>6} {'adjust':>6} {'peak kN':>7}")
    for s in summaries:
        end = "finished" if s.finished else ("stopped" if s.stopped else "time out")
        print(f"{s.seed:>6} {end:<9} {s.fill_frac * 100:5.1f}% {s.fill_frac * cap:5.2f} {s.relief_time_s:8.2f} {s.dig_time_s:6.2f} "
              f"{s.adjustments:>6} {s.peak_digging_force_n / 1e3:7.1f}")
    n = len(summaries)
    print(f"{n} digs: {sum(s.finished for s in summaries)} finished, mean fill {sum(s.fill_frac for s in summaries) / n * 100:.1f} %, "
          f"mean time at relief {sum(s.relief_time_s for s in summaries) / n:.2f} s")


def cmd_dig(args: argparse.Namespace) -> int:
    import os
    import tempfile
    from pathlib import Path

    from tqdm import tqdm

    import envelope
    from digloop.calibrate import CalibrationError, load_calibration
    from digloop.campaign import log_name, run_campaign
    from digloop.envelopes import learn_from_logs
    from digloop.experiment import scenario_machine
    from sim.scenario import ScenarioError, load_scenario

    if args.spawn and args.jobs not in (None, 1):
        return _fail(ValueError("--spawn: the live viewer follows one process; use it with --jobs 1"))
    if args.spawn and args.engine == "ray":
        return _fail(ValueError("--spawn: the live viewer follows this process; not with --engine ray"))
    if args.address is not None and args.engine != "ray":
        return _fail(ValueError("--address: a Ray cluster's address needs --engine ray"))
    if args.engine == "ray":
        from digloop.ray_engine import RayUnavailable, _ray

        try:
            _ray()
        except RayUnavailable as e:
            return _fail(ValueError(f"--engine: {e}"))
    if args.envelope is not None and args.learn is not None:
        return _fail(ValueError("--learn: an envelope is learned or given (--envelope), not both"))
    jobs = args.jobs if args.jobs is not None else (1 if args.spawn else (os.cpu_count() or 1))
    out = None if args.out is None else Path(args.out)
    if out is not None and out.exists() and not out.is_dir():
        return _fail(ValueError(f"--out: {str(out)!r} is not a directory"))
    rrd = None if args.rrd is None else Path(args.rrd)
    if rrd is not None and not rrd.parent.is_dir() and (out is None or rrd.parent.resolve() != out.resolve()):
        return _fail(ValueError(f"--rrd: the directory {str(rrd.parent)!r} does not exist"))
    if rrd is not None and rrd.is_dir():
        return _fail(ValueError(f"--rrd: {str(rrd)!r} is a directory, not a recording file"))
    try:
        sc = load_scenario(args.scenario)
        if args.seed is not None:
            sc = dataclasses.replace(sc, seed=args.seed)
        machine = _load_machine(args.machine) if args.machine is not None else scenario_machine(sc)
        source = args.machine if args.machine is not None else (sc.machine if isinstance(sc.machine, str) else str(sc.machine))
        env, label = None, None
        if args.envelope is not None:
            env, label = envelope.load(args.envelope), args.envelope
        cal = None if args.calibration is None else load_calibration(args.calibration, machine)
        quiet = args.quiet or args.json
        seeds = [sc.seed + k for k in range(args.runs)]
        logs = out
        with tempfile.TemporaryDirectory() as tmp:
            if args.learn is not None:
                # the learning digs are a campaign of their own (out/learn/ keeps their logs)
                nominal = load_scenario(args.learn_scenario)
                learn_dir = out / "learn" if out is not None else Path(tmp) / "learn"
                learn_seeds = [LEARN_SEED + k for k in range(args.learn)]
                with tqdm(total=args.learn, desc="learning", unit="dig", disable=quiet) as bar:
                    run_campaign(nominal, machine, learn_seeds, None, learn_dir, jobs, bar.update, None, source,
                                 cal, args.calibration, engine=args.engine, address=args.address)
                env = learn_from_logs([learn_dir / log_name(k) for k in learn_seeds])
                label = f"learned from {args.learn} {nominal.name} digs (seeds {LEARN_SEED}…)"
                if out is not None:
                    envelope.save(env, out / "envelope.json")
                    label = str(out / "envelope.json")
            if logs is None and rrd is not None:
                logs = Path(tmp)  # the recording is made from the run logs
            if args.spawn:
                summaries = _dig_live(sc, machine, seeds, env, label, source, cal)
            else:
                with tqdm(total=len(seeds), desc="digs", unit="dig", disable=quiet or len(seeds) < 3) as bar:
                    summaries = run_campaign(sc, machine, seeds, env, logs, jobs, bar.update, label, source,
                                             cal, args.calibration, engine=args.engine, address=args.address)
            if rrd is not None:
                from viz import ReplayError, replay

                try:
                    replay([logs / log_name(s) for s in seeds], rrd, machine)  # type: ignore[operator]
                except ReplayError as e:  # the recording cannot be written (it names the file)
                    return _fail(e)
    except (ScenarioError, envelope.EnvelopeError, CalibrationError) as e:
        return _fail(e)
    except OSError as e:
        return _fail(ValueError(f"cannot write {e.filename!r} ({e.strerror or e})"))
    if args.json:
        if len(summaries) == 1 and out is None:
            print(json.dumps(summaries[0].as_dict()))
        else:
            from digloop.campaign import summary_dict

            print(json.dumps(summary_dict(summaries, machine, sc.name, label, logs=out is not None,
                                          calibration=args.calibration)))
        return 0
    if len(summaries) == 1:
        _print_summary(summaries[0])
    else:
        _print_campaign(summaries, machine)
    if args.calibration is not None:
        print(f"force estimator calibrated with {args.calibration}")
    if out is not None:
        print(f"run logs and summary.json in {out}/ (Parquet: pandas.read_parquet('{out / log_name(seeds[0])}'))")
    if rrd is not None:
        print(f"recording: {rrd} — open it with: rerun {rrd}")
    return 0


# seeds of the digs an envelope is learned from with --learn (disjoint from the scenarios' own)
LEARN_SEED = 1000


def _dig_live(sc, machine, seeds, env, label, source, calibration=None):
    """The digs one after another in this process, each logged live to a spawned viewer."""
    from digloop.experiment import run_dig
    from digloop.servo_cache import controller_config
    from viz import LiveLogger

    config = controller_config(machine, sc.control_period_s, envelope=env, calibration=calibration)
    out = []
    for seed in seeds:
        live = LiveLogger(machine, f"runs/seed_{seed:04d}", spawn=True)
        s = run_dig(dataclasses.replace(sc, seed=seed), machine, None, on_tick=live, config=config)
        out.append(dataclasses.replace(s, envelope=label))
    return out


def _count(most: int):
    """An ``argparse`` type: an integer from 1 to ``most`` (a count the run must be able to
    hold: 10⁷ digs is a long campaign, 10¹² a list that never fits)."""

    def check(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            n = 0
        if not 1 <= n <= most:
            raise argparse.ArgumentTypeError(f"must be an integer from 1 to {most}, got {text!r}")
        return n

    return check


#: the largest counts the options take: digs of a campaign (and its learning), processes or
#: Ray CPUs, bins of an envelope (each bin holds every statistic of every channel)
MAX_RUNS = 10_000_000
MAX_JOBS = 4096
MAX_BINS = 100_000
_positive = _count(MAX_RUNS)


def cmd_envelope_learn(args: argparse.Namespace) -> int:
    from pathlib import Path

    from tqdm import tqdm

    import envelope
    from digloop.envelopes import learn_from_digs
    from sim.scenario import ScenarioError, load_scenario

    out = Path(args.output)
    if not out.parent.is_dir():
        return _fail(ValueError(f"-o: the directory {str(out.parent)!r} does not exist"))
    if args.logs:
        if args.runs is not None:
            return _fail(ValueError("--runs: learn from run logs or from --runs N new digs, not both"))
        from digloop.envelopes import learn_from_logs
        from digloop.runlog import RunLogError

        try:
            env = learn_from_logs([Path(p) for p in args.logs], args.bins, args.index)
            envelope.save(env, out)
        except (RunLogError, envelope.EnvelopeError) as e:  # a log unreadable, of another run, or too few
            return _fail(e)
        except OSError as e:
            return _fail(ValueError(f"-o: cannot write {str(out)!r} ({e.strerror or e})"))
        print(f"envelope of {len(args.logs)} run logs ({env.meta.soil}) written to {out}")
        return 0
    if args.runs is None:
        return _fail(ValueError("--runs: required unless run logs are given"))
    machine = None if args.machine is None else _load_machine(args.machine)
    try:
        scenario = load_scenario(args.scenario)  # before the progress bar: a bad file is one line
        with tqdm(total=args.runs, desc="digs", unit="dig", disable=args.quiet) as bar:
            env = learn_from_digs(scenario, machine, args.runs, args.seed, args.bins, args.index, bar.update)
        envelope.save(env, out)
    except (ScenarioError, envelope.EnvelopeError) as e:
        return _fail(e)
    except OSError as e:
        return _fail(ValueError(f"-o: cannot write {str(out)!r} ({e.strerror or e})"))
    print(f"envelope of {args.runs} digs ({env.meta.soil}, seeds {env.meta.runs[0]}–{env.meta.runs[-1]}) written to {out}")
    return 0


def cmd_envelope_show(args: argparse.Namespace) -> int:
    import envelope

    try:
        env = envelope.load(args.file)
    except envelope.EnvelopeError as e:
        return _fail(e)
    p_lo, p_hi = env.statistic("P", "min"), env.statistic("P", "max")
    filled = env.count > 0
    summary = {
        "file": args.file, "machine": env.meta.machine, "plan": env.meta.plan, "soil": env.meta.soil,
        "runs": list(env.meta.runs), "index": env.index, "n_bins": env.n_bins, "quantiles": list(env.quantiles),
        "samples": int(env.count.sum()), "empty_bins": int((~filled).sum()),
        "p_max_n": float(p_hi[filled].max()) if filled.any() else None,
        "p_mean_width_n": float((p_hi - p_lo)[filled].mean()) if filled.any() else None,
    }
    if args.json:
        print(json.dumps(summary))
        return 0
    print(f"envelope {args.file}: {env.meta.soil}, machine {env.meta.machine}")
    print(f"  plan      {env.meta.plan}")
    print(f"  learned   from {len(env.meta.runs)} runs (seeds {', '.join(map(str, env.meta.runs))}), {summary['samples']} samples")
    print(f"  bins      {env.n_bins} of {env.index} ({summary['empty_bins']} empty), quantiles {', '.join(f'{q:g}' for q in env.quantiles)}")
    if filled.any():
        print(f"  P         max {summary['p_max_n'] / 1e3:.1f} kN, mean band width {summary['p_mean_width_n'] / 1e3:.1f} kN")
        print("  P band along the path (s: min … max, kN)")
        step = max(1, env.n_bins // 10)
        for k in range(0, env.n_bins, step):
            if env.count[k]:
                print(f"    s = {(k + 0.5) / env.n_bins:4.2f}: {p_lo[k] / 1e3:6.1f} … {p_hi[k] / 1e3:6.1f}")
    return 0


def cmd_estimate(args: argparse.Namespace) -> int:
    """``digloop estimate`` (`digloop.offline`), with the machine of a calibration file if
    ``--calibration`` is given (its gravity lumps; friction needs rates the offline estimate has
    not)."""
    from digloop import offline

    if args.calibration is None:
        return offline.cmd_estimate(args)
    from digloop.calibrate import CalibrationError, load_calibration

    try:
        m = K.find_machine(args.machine)
        cal = load_calibration(args.calibration, m)
        r = offline.estimate_log(args.log, cal.machine(m), args.output)
    except (offline.LogError, K.MachineError, CalibrationError) as e:
        return _fail(e)
    if args.json:
        print(json.dumps({**r, "calibration": args.calibration}))
        return 0
    print(f"estimate: {r['rows']} samples of {r['log']} (machine {r['machine']}, calibrated with {args.calibration}, "
          f"pressures in {r['pressures']}) written to {r['output']}")
    print(f"  rows without an estimate  {r['rows_nan']}")
    print(f"  time                      {r['seconds']:.3f} s")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    from pathlib import Path

    from digloop.runlog import RunLogError
    from viz import ReplayError, replay

    rrd = Path(args.rrd)
    if not rrd.parent.is_dir():
        return _fail(ValueError(f"--rrd: the directory {str(rrd.parent)!r} does not exist"))
    machine = None if args.machine is None else _load_machine(args.machine)
    try:
        replay([Path(p) for p in args.logs], rrd, machine)
    except (ReplayError, RunLogError) as e:  # named errors only: anything else is a bug, with its traceback
        return _fail(e)
    print(f"recording of {len(args.logs)} run(s): {rrd} — open it with: rerun {rrd}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="digloop", description="Excavation-automation controller prototype.")
    sub = p.add_subparsers(dest="command", required=True)
    rate = sub.add_parser("rate", help="tool-force ratings and working range of a machine")
    rate.add_argument("--machine", help="machine TOML file or shipped machine name (default: the embedded default)")
    rate.add_argument("--json", action="store_true", help="print the ratings as one JSON object")
    rate.set_defaults(func=cmd_rate)
    dig = sub.add_parser("dig", help="closed-loop digs in the simulator: one, or a campaign of seeds S, S+1, …")
    dig.add_argument("--scenario", default="loam", help="shipped scenario name or scenario TOML file (default: loam)")
    dig.add_argument("--machine", help="machine TOML file or shipped machine name (default: the scenario's)")
    dig.add_argument("--seed", type=_seed_arg, help="the first seed S (an integer ≥ 0; default: the scenario's)")
    dig.add_argument("--runs", type=_positive, default=1, help="number of digs, seeds S, S+1, … (default: 1)")
    dig.add_argument("--envelope", help="a force envelope file (digloop envelope learn): dig with the envelope logic")
    dig.add_argument("--learn", type=_positive, metavar="K",
                     help=f"learn an envelope from K nominal digs first (seeds {LEARN_SEED}, …), then dig with it")
    dig.add_argument("--learn-scenario", default="loam", help="the nominal scenario --learn digs (default: loam)")
    dig.add_argument("--calibration", help="a calibration file (digloop calibrate): the force estimator uses its "
                                           "gravity, inertia and seal friction")
    dig.add_argument("--jobs", type=_count(MAX_JOBS), help="processes for the digs (default: the machine's cores); with "
                                                    "--engine ray, the CPUs of the local cluster")
    dig.add_argument("--engine", choices=("process", "ray"), default="process",
                     help="where the digs run: a process pool here (default), or Ray tasks (pip install \".[ray]\")")
    dig.add_argument("--address", help="with --engine ray: the Ray cluster to use (e.g. auto, ray://head:10001); "
                                       "default: a local one for the campaign")
    dig.add_argument("--out", help="a folder for the run logs (Parquet), summary.json and a learned envelope")
    dig.add_argument("--rrd", help="write a Rerun recording of the digs to this file")
    dig.add_argument("--spawn", action="store_true", help="show the digs live in Rerun's native viewer")
    dig.add_argument("--quiet", action="store_true", help="no progress bar")
    dig.add_argument("--json", action="store_true", help="print the summary (a campaign's summary.json) as JSON")
    dig.set_defaults(func=cmd_dig)
    replay = sub.add_parser("replay", help="run logs into a Rerun recording")
    replay.add_argument("logs", nargs="+", help="run logs (Parquet, digloop dig --out)")
    replay.add_argument("--rrd", required=True, help="the recording to write")
    replay.add_argument("--machine", help="machine TOML file or shipped machine name (default: the logs')")
    replay.set_defaults(func=cmd_replay)
    from digloop import calibrate, offline

    est = offline.add_parser(sub)
    est.add_argument("--calibration", help="a calibration file (digloop calibrate): estimate with its gravity")
    est.set_defaults(func=cmd_estimate)
    calibrate.add_parsers(sub)
    env = sub.add_parser("envelope", help="learn or show a force envelope")
    env_sub = env.add_subparsers(dest="envelope_command", required=True)
    learn = env_sub.add_parser("learn", help="learn a force envelope from run logs, or from new closed-loop digs in the simulator")
    learn.add_argument("logs", nargs="*", help="run logs (Parquet, digloop dig --out) to learn from, instead of new digs")
    learn.add_argument("--scenario", default="loam", help="shipped scenario name or scenario TOML file (default: loam)")
    learn.add_argument("--machine", help="machine TOML file or shipped machine name (default: the scenario's)")
    learn.add_argument("--runs", type=_positive, help="number of new digs (seeds S, S+1, …), without run logs")
    learn.add_argument("--seed", type=_seed_arg, help="the first seed S (default: the scenario's)")
    learn.add_argument("--bins", type=_count(MAX_BINS), default=50, help="bins of path progress (default: 50)")
    learn.add_argument("--index", choices=("progress", "sample"), default="progress",
                       help="index the band by path progress (default) or by sample number (Hemami's)")
    learn.add_argument("-o", "--output", required=True, help="the envelope file to write (JSON)")
    learn.add_argument("--quiet", action="store_true", help="no progress bar")
    learn.set_defaults(func=cmd_envelope_learn)
    show = env_sub.add_parser("show", help="what an envelope file holds")
    show.add_argument("file", help="an envelope file")
    show.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    show.set_defaults(func=cmd_envelope_show)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (K.MachineError, K.KinematicsError) as e:
        return _fail(e)
