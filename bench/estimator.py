"""Estimator accuracy in closed-loop digs against the simulator's ground truth (seeded).

    python bench/estimator.py [--seeds N]

For each soil (loam, stiff clay) N seeded closed-loop digs of the default machine; over the
dig phases (penetrate, drag, curl) the RMS of |F̂ − F| (force part; F = soil wrench plus the
contents' weight at the tool point, what a pressure-based estimate can see) as a fraction of
the machine's rated bucket force, and the RMS direction error where |F| > 20 % of that rating.
Targets: ≤ 1 % of rating RMS, ≤ 5°.

Measured in the same run, for scale:

* ``*_quasi_static``: the same digs with the quasi-static filter (no inertia term; the
  estimator does not steer the dig, so the motion is the same);
* ``truth_above_8hz_frac_*``: the RMS of the part of the true F above 8 Hz (zero-phase
  Butterworth split of the recorded 100 Hz truth). An estimator whose bandwidth is set by
  accelerations observed from 0.2 mm stroke readings at 100 Hz cannot follow that part: it
  is a floor for the RMS error at this sensor set and rate.

The last line is one JSON object of the figures.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

# this file's folder would shadow the project's packages when run as a script
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import numpy as np  # noqa: E402
from scipy.signal import butter, filtfilt  # noqa: E402

import kinematics as K  # noqa: E402
from controller.loop import ControllerConfig  # noqa: E402
from digloop.experiment import _DIG_PHASES, _load_on_bucket, run_dig  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402

SPLIT_HZ = 8.0


def _rms(values: list[float]) -> float:
    return math.sqrt(sum(v * v for v in values) / len(values))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="digs per soil (seeds 1..N, default 3)")
    args = ap.parse_args(argv)
    out: dict[str, float] = {}
    dirs: list[float] = []
    for key, scenario in (("loam", "loam"), ("clay", "stiff_clay")):
        sc = load_scenario(scenario)
        m = K.shipped_machine(sc.machine)
        rating = K.max_tool_force(m, "bucket").force_n
        quasi = ControllerConfig.build(m, sc.control_period_s, estimator_dynamics=False)
        err, err_qs, hf = [], [], []
        for seed in range(1, args.seeds + 1):
            truth: list[tuple[float, float]] = []

            def on_tick(info, plant, truth=truth):
                if info.mode == "dig" and info.phase in _DIG_PHASES:
                    truth.append(_load_on_bucket(m, plant.ground_truth()))

            s = run_dig(sc, seed=seed, on_tick=on_tick)
            q = run_dig(sc, seed=seed, config=quasi)
            err.append(s.estimator_rms_error_frac)
            err_qs.append(q.estimator_rms_error_frac)
            f = np.array(truth)
            b, a = butter(2, SPLIT_HZ / (0.5 / sc.control_period_s))
            high = f - filtfilt(b, a, f, axis=0)
            hf.append(float(np.sqrt(np.mean(np.sum(high**2, axis=1)))) / rating)
            if math.isfinite(s.direction_error_deg):
                dirs.append(s.direction_error_deg)
            print(
                f"{scenario:<10} seed {seed}: RMS error {s.estimator_rms_error_n / 1e3:6.2f} kN "
                f"({s.estimator_rms_error_frac * 100:4.1f} % of rating; quasi-static {q.estimator_rms_error_frac * 100:4.1f} %; "
                f"truth above {SPLIT_HZ:g} Hz {hf[-1] * 100:4.1f} %), direction {s.direction_error_deg:5.1f}° "
                f"(quasi-static {q.direction_error_deg:5.1f}°), fill {s.fill_frac * 100:5.1f} %, "
                f"{'finished' if s.finished else 'stopped' if s.stopped else 'time out'}"
            )
        out[f"rms_error_frac_{key}"] = round(_rms(err), 4)
        out[f"rms_error_frac_{key}_quasi_static"] = round(_rms(err_qs), 4)
        out[f"truth_above_8hz_frac_{key}"] = round(_rms(hf), 4)
    out["direction_error_deg"] = round(_rms(dirs), 2) if dirs else math.nan
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
