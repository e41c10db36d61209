"""The ``digloop`` command line.

    digloop rate [--machine FILE] [--json]     ratings and working range of a machine
    digloop dig [--scenario NAME|FILE] [--machine FILE] [--seed N] [--json]
                                               one closed-loop dig in the simulator

A usage error (an unknown option, a bad value, a scenario or machine file that does not load)
prints one line naming the option, file or field to stderr and exits with 2; anything else
that raises is a bug and keeps its traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import NoReturn, Sequence

import kinematics as K


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors on one line (argparse prints the usage above them)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _fail(e: Exception) -> int:
    print("digloop: " + " ".join(str(e).splitlines()), file=sys.stderr)
    return 2


def _seed(text: str) -> int:
    """``--seed``: an integer ≥ 0 (a scenario's seed), checked here rather than in the run."""
    try:
        seed = int(text)
    except ValueError:
        seed = -1
    if seed < 0:
        raise argparse.ArgumentTypeError(f"must be an integer ≥ 0, got {text!r}")
    return seed


def _load_machine(arg: str | None) -> K.Machine:
    if arg is None:
        return K.default_machine()
    if arg in K.shipped_machine_names():
        return K.shipped_machine(arg)
    return K.load_machine(arg)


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


def cmd_dig(args: argparse.Namespace) -> int:
    from digloop.experiment import run_dig
    from sim.scenario import ScenarioError

    machine = None if args.machine is None else _load_machine(args.machine)
    try:
        s = run_dig(args.scenario, machine, args.seed)
    except ScenarioError as e:
        return _fail(e)
    if args.json:
        print(json.dumps(s.as_dict()))
        return 0
    end = "finished" if s.finished else ("stopped by the supervisor: " + ", ".join(s.stop_reasons) if s.stopped else "time out")
    print(f"dig: scenario {s.scenario}, machine {s.machine}, seed {s.seed} — {end} at t = {s.sim_time_s:.2f} s")
    print(f"  dig time (penetrate + drag + curl)  {s.dig_time_s:7.2f} s")
    print(f"  bucket fill                         {s.fill_frac * 100:7.1f} %   ({s.payload_kg:.0f} kg)")
    print(f"  peak digging force, true / est.     {s.peak_digging_force_n / 1e3:7.1f} / {s.peak_digging_force_est_n / 1e3:.1f} kN")
    print(f"  estimator RMS force error           {s.estimator_rms_error_n / 1e3:7.2f} kN  ({s.estimator_rms_error_frac * 100:.1f} % of rated bucket force)")
    print(f"  direction error (|F| > 20 % rating) {s.direction_error_deg:7.1f} °")
    print(f"  tool-point tracking error RMS / max {s.tracking_rms_m * 1e3:7.0f} / {s.tracking_max_m * 1e3:.0f} mm")
    print(f"  safety interventions                {s.safety_interventions:7d} ticks  {', '.join(s.intervention_reasons)}")
    print(f"  controller tick median / p99        {s.tick_median_us:7.1f} / {s.tick_p99_us:.1f} µs")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="digloop", description="Excavation-automation controller prototype.")
    sub = p.add_subparsers(dest="command", required=True)
    rate = sub.add_parser("rate", help="tool-force ratings and working range of a machine")
    rate.add_argument("--machine", help="machine TOML file or shipped machine name (default: the embedded default)")
    rate.add_argument("--json", action="store_true", help="print the ratings as one JSON object")
    rate.set_defaults(func=cmd_rate)
    dig = sub.add_parser("dig", help="one closed-loop dig in the simulator")
    dig.add_argument("--scenario", default="loam", help="shipped scenario name or scenario TOML file (default: loam)")
    dig.add_argument("--machine", help="machine TOML file or shipped machine name (default: the scenario's)")
    dig.add_argument("--seed", type=_seed, help="override the scenario's seed (an integer ≥ 0)")
    dig.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    dig.set_defaults(func=cmd_dig)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (K.MachineError, K.KinematicsError) as e:
        return _fail(e)
