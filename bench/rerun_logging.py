"""Benchmark: the cost of a Rerun recording beside the run it records.

    python bench/rerun_logging.py

Figures: ``run_s``, the wall time of one closed-loop loam dig of up to 20 s at 100 Hz control
with a run log recorder (`digloop.experiment.run_dig`, the servo design included; ``run_only_s``
without it, the configuration built beforehand as a campaign does), and
``sim_s``/``ticks``, what it simulated (the dig may finish before 20 s); ``rrd_log_s``, the
wall time of `viz.save_rrd` of that finished run (best of 3; the whole file, blueprint and
flush included) and ``rrd_log_per_run_s_ratio`` = rrd_log_s / run_s (target ≤ 0.1),
``rrd_log_per_run_only_ratio`` against the run alone;
``rrd_bytes``; ``live_us_per_tick``, the mean cost of `viz.LiveLogger` per tick into a memory
sink during a second run; ``campaign_runs_per_min_per_core``, loam digs per minute of a
campaign in one process with their run logs written (`digloop.campaign.run_campaign`, its
one-off servo design included; target ≥ 100); ``estimate_samples_per_s``, `digloop estimate`
on a 10⁶-sample log end to end (`bench/offline_estimate.py`'s figure, target ≥ 10⁶). The last
line is one JSON object of the figures.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import sys
import tempfile
import time
from pathlib import Path

# this file's folder would shadow the `kinematics` package when run as a script
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import rerun as rr  # noqa: E402

import viz  # noqa: E402
from controller.loop import ControllerConfig  # noqa: E402
from digloop.campaign import run_campaign  # noqa: E402
from digloop.experiment import run_dig, scenario_machine  # noqa: E402
from runlog import RunLogRecorder  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402

DURATION_S = 20.0


def _offline_bench():
    """bench/offline_estimate.py as a module (its `measure` gives ``estimate_samples_per_s``)."""
    spec = importlib.util.spec_from_file_location("offline_estimate", Path(__file__).with_name("offline_estimate.py"))
    mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


def main() -> None:
    sc = dataclasses.replace(load_scenario("loam"), duration_s=DURATION_S)
    m = scenario_machine(sc)
    rec = RunLogRecorder()
    t0 = time.perf_counter()
    s = run_dig(sc, m, on_tick=rec)
    run_s = time.perf_counter() - t0
    # the run alone, its controller configuration (the servo design) built beforehand, as a campaign does
    config = ControllerConfig.build(m, sc.control_period_s)
    t0 = time.perf_counter()
    run_dig(sc, m, on_tick=RunLogRecorder(), config=config)
    run_only_s = time.perf_counter() - t0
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

    with tempfile.TemporaryDirectory() as tmp:
        n_campaign = 8
        t0 = time.perf_counter()
        run_campaign(load_scenario("loam"), m, list(range(1, n_campaign + 1)), out_dir=tmp, jobs=1)
        per_min = n_campaign / (time.perf_counter() - t0) * 60.0

    estimate_figures, _, _ = _offline_bench().measure()

    figures = {
        "run_s": round(run_s, 3),
        "sim_s": round(sim_s, 2),
        "ticks": ticks,
        "rrd_log_s": round(rrd_log_s, 4),
        "rrd_log_per_run_s_ratio": round(rrd_log_s / run_s, 4),
        "run_only_s": round(run_only_s, 3),
        "rrd_log_per_run_only_ratio": round(rrd_log_s / run_only_s, 4),
        "rrd_bytes": rrd_bytes,
        "live_us_per_tick": round(live_us, 1),
        "campaign_runs_per_min_per_core": round(per_min, 1),
        "estimate_samples_per_s": estimate_figures["estimate_samples_per_s"],
    }
    print(f"run (loam, ≤ {DURATION_S:g} s)  {run_s:7.3f} s wall for {sim_s:.2f} s simulated ({ticks} ticks)")
    print(f"the run alone            {run_only_s:7.3f} s wall (servo design built beforehand)")
    print(f"save_rrd of the run      {rrd_log_s:7.3f} s   (×{rrd_log_s / run_s:.3f} of the run, ×{rrd_log_s / run_only_s:.3f} "
          f"of the run alone; target ≤ 0.1), {rrd_bytes / 1e6:.2f} MB")
    print(f"live logger              {live_us:7.1f} µs per tick (memory sink)")
    print(f"campaign (one process)   {per_min:7.1f} loam digs per minute, run logs included (target ≥ 100)")
    print(f"digloop estimate         {figures['estimate_samples_per_s'] / 1e6:7.2f} M samples/s end to end "
          "(bench/offline_estimate.py; target ≥ 1 M/s)")
    print(json.dumps(figures))


if __name__ == "__main__":
    main()
