"""The CAN adapter's refusals in the closed loop: faults on the bus during a dig, what the controller did and how fast.

    pip install ".[can]"
    python bench/can_faults.py [--at S]

Each case runs one dig (``loam`` seed 1; the IMU cases ``loam_mismatch``, which fits link IMUs)
through the gateway emulator and `canbus.CanMachine` in lock-step (`canbus.gateway.LockstepLink`),
with one `canbus.gateway.BusInjection` from ``--at`` seconds (default 2.0 s, in the drag) on:
a message's frames dropped, its counter frozen or jumped, a bit flipped, the frames sent from a
foreign source address, every other frame lost; an error frame on the bus; the gateway's
E-stop. Per case the table gives what the adapter counted, the controller's first reason
after the injection and its delay, the stop and its reasons, and when the controller's valve
command was neutral (the valve frame of that tick), both in milliseconds of plant time after
the injection; the loop runs at the frames' 10 ms.

The last line is one JSON object: per case ``<case>_detect_ms`` and ``<case>_neutral_ms`` (null
where nothing happened), ``<case>_stopped``, and over all cases ``cases``,
``detect_ms_max``, ``neutral_ms_max`` (the stopping cases), ``bench_s``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import uuid

# this file's folder would shadow the project's packages when run as a script
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

from canbus.gateway import BusInjection, LockstepLink  # noqa: E402
from digloop.experiment import run_dig  # noqa: E402

#: case → (scenario, injection kind, message)
CASES = {
    "strokes_drop": ("loam", "drop", "Strokes"),
    "strokes_freeze_counter": ("loam", "freeze_counter", "Strokes"),
    "strokes_counter_jump": ("loam", "counter_jump", "Strokes"),
    "strokes_corrupt": ("loam", "corrupt", "Strokes"),
    "strokes_foreign_source": ("loam", "foreign_source", "Strokes"),
    "strokes_lose_every_other": ("loam", "lose_every_other", "Strokes"),
    "cap_corrupt": ("loam", "corrupt", "CapPressures"),
    "status_drop": ("loam", "drop", "GatewayStatus"),
    "imu_stick_drop": ("loam_mismatch", "drop", "ImuStick"),
    "error_frame": ("loam", "error_frame", "Strokes"),
    "e_stop": ("loam", "e_stop", "Strokes"),
}


def run_case(scenario, kind: str, message: str, at_s: float, seed: int = 1) -> dict[str, object]:
    """One dig of ``scenario`` (a name or a `sim.scenario.Scenario`) with the injection; its row
    of the table (module docstring)."""
    links: list[LockstepLink] = []
    seen: dict[str, float] = {}
    first: list[str] = []

    def link(plant):
        links.append(LockstepLink(plant, f"can-faults-{uuid.uuid4().hex}", injections=(BusInjection(kind, at_s, message),)))
        return links[-1]

    def on_tick(info, plant):
        if info.time_s < at_s:
            return
        dt_ms = round((info.time_s - at_s) * 1e3, 1)
        reasons = info.sensing_reasons + info.safety_reasons
        if reasons and "detect" not in seen:
            seen["detect"] = dt_ms
            first.extend(str(r) for r in reasons[:2])
        if "neutral" not in seen and "detect" in seen and info.valve == (0.0, 0.0, 0.0):
            seen["neutral"] = dt_ms

    try:
        s = run_dig(scenario, seed=seed, link=link, on_tick=on_tick)
    finally:
        for lk in links:
            lk.close()
    c = links[-1].machine.counts
    fault = links[-1].machine.fault
    return {
        "adapter": (f"lost {c.lost_frames}, jumps {c.sequence_jumps}, frozen {c.frozen_counter}, "
                    f"bad CRC {c.bad_checksum}, foreign {c.foreign_source}"
                    + (f"; {fault.kind}" if fault is not None and fault.kind != "closed" else "")),
        "first_reason": "; ".join(first) or "none",
        "detect_ms": seen.get("detect"),
        "neutral_ms": seen.get("neutral"),
        "stopped": s.stopped,
        "adapter_fault": None if fault is None or fault.kind == "closed" else fault.kind,
        "counts": c,
        "stop_reasons": ", ".join(s.stop_reasons) or "-",
        "fill": s.fill_frac,
        "finished": s.finished,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--at", type=float, default=2.0, help="plant time of the injection, s (default 2.0)")
    args = ap.parse_args(argv)
    if not (math.isfinite(args.at) and args.at >= 0.0):
        ap.error("--at: must be a finite number ≥ 0")
    t0 = time.perf_counter()
    out: dict[str, object] = {}
    print(f"{'case':<25} {'adapter':<58} {'first reason (ms after)':<66} {'stop':<46} {'neutral':>8} {'fill':>6}")
    for name, (scenario, kind, message) in CASES.items():
        r = run_case(scenario, kind, message, args.at)
        detect = "-" if r["detect_ms"] is None else f"{r['detect_ms']:.0f}"
        neutral = "-" if r["neutral_ms"] is None else f"{r['neutral_ms']:.0f} ms"
        print(f"{name:<25} {r['adapter']:<58} {(r['first_reason'][:58] + ' (' + detect + ')'):<66} "
              f"{r['stop_reasons']:<46} {neutral:>8} {r['fill']:6.3f}", flush=True)
        out[f"{name}_detect_ms"] = r["detect_ms"]
        out[f"{name}_neutral_ms"] = r["neutral_ms"]
        out[f"{name}_stopped"] = r["stopped"]
    stops = [n for n in CASES if out[f"{n}_stopped"]]
    out["cases"] = len(CASES)
    out["stopped_cases"] = len(stops)
    out["detect_ms_max"] = max((out[f"{n}_detect_ms"] for n in stops), default=None)
    out["neutral_ms_max"] = max((out[f"{n}_neutral_ms"] for n in stops if out[f"{n}_neutral_ms"] is not None), default=None)
    out["bench_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
