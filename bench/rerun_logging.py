"""Benchmark: the cost of a Rerun recording beside the run it records.

    python bench/rerun_logging.py

Figures: ``run_s``, the wall time of one closed-loop loam dig of up to 20 s at 100 Hz control
with a run log recorder (`digloop.experiment.run_dig`, the servo design included), and
``sim_s``/``ticks``, what it simulated (the dig may finish before 20 s); ``rrd_log_s``, the
wall time of `viz.save_rrd` of that finished run (best of 3; the whole file, blueprint and
flush included) and ``rrd_log_per_run_s_ratio`` = rrd_log_s / run_s (target ≤ 0.1);
``rrd_bytes``; ``live_us_per_tick``, the mean cost of `viz.LiveLogger` per tick into a memory
sink during a second run. The last line is one JSON object of the figures.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import tempfile
import time

# this file's folder would shadow the `kinematics` package when run as a script
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import rerun as rr  # noqa: E402

import viz  # noqa: E402
from digloop.experiment import run_dig, scenario_machine  # noqa: E402
from digloop.runlog import RunLogRecorder  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402

DURATION_S = 20.0


def main() -> None:
    sc = dataclasses.replace(load_scenario("loam"), duration_s=DURATION_S)
    m = scenario_machine(sc)
    rec = RunLogRecorder()
    t0 = time.perf_counter()
    s = run_dig(sc, m, on_tick=rec)
    run_s = time.perf_counter() - t0
    meta = {"scenario": s.scenario, "machine": s.machine, "machine_source": "default", "seed": s.seed,
            "control_period_s": sc.control_period_s, "envelope": None, "summary": s.as_dict()}
    table = rec.table(meta)
    ticks = table.num_rows
    sim_s = ticks * sc.control_period_s

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "bench.rrd")
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            viz.save_rrd(path, [(table, meta)], m)
            times.append(time.perf_counter() - t0)
        rrd_log_s = min(times)
        rrd_bytes = os.path.getsize(path)

    stream = rr.RecordingStream("digloop-bench", recording_id="bench-live")
    mem = stream.memory_recording()
    live = viz.LiveLogger(m, "runs/live", spawn=False, recording=stream)
    spent = [0.0, 0]

    def timed(info, plant):
        t = time.perf_counter()
        live(info, plant)
        spent[0] += time.perf_counter() - t
        spent[1] += 1

    run_dig(sc, m, on_tick=timed)
    live.flush()
    mem.drain_as_bytes()
    live_us = spent[0] / max(spent[1], 1) * 1e6

    figures = {
        "run_s": round(run_s, 3),
        "sim_s": round(sim_s, 2),
        "ticks": ticks,
        "rrd_log_s": round(rrd_log_s, 4),
        "rrd_log_per_run_s_ratio": round(rrd_log_s / run_s, 4),
        "rrd_bytes": rrd_bytes,
        "live_us_per_tick": round(live_us, 1),
    }
    print(f"run (loam, ≤ {DURATION_S:g} s)  {run_s:7.3f} s wall for {sim_s:.2f} s simulated ({ticks} ticks)")
    print(f"save_rrd of the run      {rrd_log_s:7.3f} s   (×{rrd_log_s / run_s:.3f} of the run; target ≤ 0.1), "
          f"{rrd_bytes / 1e6:.2f} MB")
    print(f"live logger              {live_us:7.1f} µs per tick (memory sink)")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
