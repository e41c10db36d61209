"""Real-time factor of the plant simulator, and the soil contact's spectrum in closed-loop digs.

    python bench/sim.py [--repeat N] [--seeds N] [--profile]

Real-time factor: a scripted 10 s dig, open-loop valve commands on the default machine in
loam (the shipped ``loam`` scenario, its plant step, sensor samples computed when read),
derived from the machine by `sim.scripted.open_loop_dig`: from a start pose above the ground,
penetrate at 45°, drag towards the machine 0.4 m deep (default machine), break out, curl,
lift; the bucket fills to its heaped capacity. The same run is repeated with the soil model
switched off (same commands: the arm then swings through the ground unresisted), and on the
mismatched plant of ``loam_mismatch`` (deviated masses, seal friction, link IMUs). The
controller's 100 Hz is emulated by writing the command and reading the measurement every
control period. ``rtf`` and ``rtf_mismatch`` are at the scenarios' step (2 ms; the sensors at
1 kHz); ``rtf_1ms`` and ``rtf_mismatch_1ms`` are the same runs at the 1 ms step the plant had
before, timed in the same run (docs/simulator.md on the step); ``step_speedup`` = rtf / rtf_1ms.

Contact spectrum: for every shipped digging scenario (`DIG_SCENARIOS`) and seeds 1..N
(default 10), a closed-loop dig on the scenario's step, the true soil wrench on the bucket
recorded at every plant step (`digloop.experiment.soil_force_trace`, rocks included),
its part above 50 Hz split off by FFT: ``soil_force_above_50hz_frac_max`` is the largest
RMS(|F_above|) / RMS(|F|) over those digs, ``soil_force_above_50hz_worst`` the dig it comes
from.

Prints a short summary, then as the last line one JSON object of the figures (``rtf…`` in
simulated seconds per wall-clock second).
"""

from __future__ import annotations

import os
import sys

# this file's folder holds controller.py / kinematics.py, which would shadow those packages
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import argparse  # noqa: E402
import cProfile  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import pstats  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import kinematics as K  # noqa: E402
from controller.types import Command  # noqa: E402
from digloop.experiment import above_frac, soil_force_trace  # noqa: E402
from sim.plant import SimMachine  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402
from sim.scripted import open_loop_dig  # noqa: E402

DURATION_S = 10.0
#: the shipped scenarios that dig (soil on): every one but ``free_motion`` and ``probe``
DIG_SCENARIOS = ("loam", "loam_mismatch", "stiff_clay", "stiff_clay_mismatch", "clay_lens", "low_ground",
                 "rocky", "boulder", "faults")
SPLIT_HZ = 50.0


def run(soil: bool, scenario: str = "loam", step_s: float | None = None) -> tuple[float, SimMachine]:
    """One scripted dig; returns (wall-clock seconds, the machine after the run)."""
    sc = load_scenario(scenario)
    if step_s is not None:
        sc = sc.at_step(step_s)
    if not soil:
        sc = dataclasses.replace(sc, soil=dataclasses.replace(sc.soil, enabled=False))
    m = K.shipped_machine(sc.machine)
    q0, script = open_loop_dig(m)
    sm = SimMachine(sc, m, q0=q0)
    every = sc.control_every_steps
    n_steps = round(DURATION_S / sc.step_s)
    script = list(script)
    k = 0
    t0 = time.perf_counter()
    for tick in range(n_steps // every):
        t = tick * every * sc.step_s
        while k < len(script) and t >= script[k][0] - 1e-12:
            sm.write(Command(tick, script[k][1]))
            k += 1
        sm.read()
        sm.advance(every)
    return time.perf_counter() - t0, sm


def best_of(repeat: int, soil: bool, scenario: str = "loam", step_s: float | None = None) -> tuple[float, SimMachine]:
    runs = [run(soil, scenario, step_s) for _ in range(repeat)]
    return min(runs, key=lambda r: r[0])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="best of N runs (default 3)")
    ap.add_argument("--seeds", type=int, default=10, help="closed-loop digs per scenario for the spectrum (default 10)")
    ap.add_argument("--profile", action="store_true", help="print a cProfile of one soil run")
    args = ap.parse_args(argv)

    wall, sm = best_of(args.repeat, True)
    wall_ns, sm_ns = best_of(args.repeat, False)
    wall_mm, sm_mm = best_of(args.repeat, True, "loam_mismatch")
    wall_1, _ = best_of(args.repeat, True, "loam", 0.001)
    wall_mm1, _ = best_of(args.repeat, True, "loam_mismatch", 0.001)
    gt = sm.ground_truth()
    print(f"scripted {DURATION_S:.0f} s dig, default machine, loam, {sm.dt_s * 1e3:.0f} ms step, "
          f"sensors every {sm.scenario.sensors.sample_period_s * 1e3:g} ms, best of {args.repeat}")
    print(f"  with soil:    {wall:6.3f} s wall  → {DURATION_S / wall:6.1f}× real time "
          f"({wall / sm.steps * 1e6:.1f} µs/step); swept {gt.swept_bank_m3:.2f} m³ bank, "
          f"fill {gt.fill_frac:.2f}, payload {gt.payload_kg:.0f} kg")
    print(f"  without soil: {wall_ns:6.3f} s wall  → {DURATION_S / wall_ns:6.1f}× real time "
          f"({wall_ns / sm_ns.steps * 1e6:.1f} µs/step)")
    print(f"  loam_mismatch (masses, seal friction, IMUs): {wall_mm:6.3f} s wall  → {DURATION_S / wall_mm:6.1f}× real "
          f"time ({wall_mm / sm_mm.steps * 1e6:.1f} µs/step)")
    print(f"  at a 1 ms step: loam {DURATION_S / wall_1:6.1f}×, loam_mismatch {DURATION_S / wall_mm1:6.1f}× real time")
    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        run(True)
        prof.disable()
        pstats.Stats(prof, stream=sys.stdout).sort_stats("tottime").print_stats(12)

    worst, worst_at = 0.0, ""
    for name in DIG_SCENARIOS:
        step_s = load_scenario(name).step_s
        fracs = [above_frac(soil_force_trace(name, seed), step_s, SPLIT_HZ) for seed in range(1, args.seeds + 1)]
        k = int(np.argmax(fracs))
        print(f"  {name:<20} soil force above {SPLIT_HZ:g} Hz: {fracs[k] * 100:5.2f} % of its RMS at most "
              f"(seed {k + 1}), median {float(np.median(fracs)) * 100:5.2f} %", flush=True)
        if fracs[k] > worst:
            worst, worst_at = fracs[k], f"{name} seed {k + 1}"
    print(json.dumps({"rtf": round(DURATION_S / wall, 2), "rtf_no_soil": round(DURATION_S / wall_ns, 2),
                      "rtf_mismatch": round(DURATION_S / wall_mm, 2), "rtf_1ms": round(DURATION_S / wall_1, 2),
                      "rtf_mismatch_1ms": round(DURATION_S / wall_mm1, 2), "step_speedup": round(wall_1 / wall, 2),
                      "soil_force_above_50hz_frac_max": round(worst, 4), "soil_force_above_50hz_worst": worst_at}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
