"""Benchmark: ``digloop estimate`` end to end on a 10⁶-sample log (read, estimate, write).

    python bench/offline_estimate.py

The log is synthetic but valid: 1000 s at 1 kHz of the default machine, each ram moving
smoothly across 90 % of its stroke, pressures recorded in volts (so the calibration runs too),
Parquet in and Parquet out, in a temporary directory. The figure is the best of three runs of
`digloop.offline.estimate_log`, file I/O included. The last line is one JSON object.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile

# this file's folder would shadow the `kinematics` package when run as a script
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402
import pyarrow.parquet as pq  # noqa: E402

import kinematics as K  # noqa: E402
from digloop.offline import estimate_log  # noqa: E402

N = 1_000_000
RATE_HZ = 1000.0
REPEAT = 3


def synthetic_log(m: K.Machine, path: str, n: int = N, seed: int = 0) -> None:
    """Write an ``n``-sample Parquet log of ``m`` to ``path`` (strokes in range, volts)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / RATE_HZ
    cols = {"time_s": t}
    for k, (name, c) in enumerate(zip(K.CYLINDER_NAMES, m.cylinders)):
        mid, amp = (c.length_min_m + c.length_max_m) / 2.0, 0.45 * c.stroke_m
        cols[f"{name}_length_m"] = mid + amp * np.sin(2.0 * np.pi * t / (7.0 + 3.0 * k) + k)
        for side, cal in (("cap", m.cap_cal[k]), ("rod", m.rod_cal[k])):
            p = rng.uniform(0.0, 0.8 * cal.full_scale_pa, n)
            cols[f"{name}_{side}_v"] = cal.to_v(p)
    pq.write_table(pa.table(cols), path)


def measure() -> tuple[dict, dict, float]:
    """The best of `REPEAT` runs: (its figures, its report, the output's size in MB)."""
    m = K.default_machine()
    with tempfile.TemporaryDirectory() as d:
        log, out = os.path.join(d, "log.parquet"), os.path.join(d, "estimate.parquet")
        synthetic_log(m, log)
        runs = [estimate_log(log, m, out) for _ in range(REPEAT)]
        size_mb = os.path.getsize(out) / 1e6
    best = min(runs, key=lambda r: r["seconds"])
    assert best["rows"] == N and best["rows_nan"] == 0, best
    figures = {
        "estimate_samples_per_s": round(N / best["seconds"]),
        "estimate_1m_s": round(best["seconds"] * 1e6 / N, 3),
        "read_s": round(best["read_s"], 3),
        "compute_s": round(best["compute_s"], 3),
        "write_s": round(best["write_s"], 3),
    }
    return figures, best, size_mb


def main() -> None:
    figures, best, size_mb = measure()
    print(f"estimate_log, {N} samples, Parquet (volts) → Parquet ({size_mb:.0f} MB), best of {REPEAT}")
    print(f"  read     {best['read_s']:7.3f} s")
    print(f"  compute  {best['compute_s']:7.3f} s   (compute and write overlap: a group of rows is written")
    print(f"  write    {best['write_s']:7.3f} s    on a helper thread while the next is estimated)")
    print(f"  total    {best['seconds']:7.3f} s   {N / best['seconds'] / 1e6:.2f} M samples/s (target ≥ 1 M/s)")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
