"""Estimator accuracy in closed-loop digs on a plant that differs from its drawing (seeded).

    python bench/estimator.py [--seeds N] [--loads K]

The plant of the "realistic mismatch" scenarios (``loam_mismatch``, ``stiff_clay_mismatch``:
masses 3–6 % and CoGs 2–8 cm off the machine file, seal friction 2–3.5 kN Coulomb, link IMUs
mounted 0.6–1° off what the controller assumes; `sim.mismatch`, `sim.imu`), the controller
built from the nominal machine file. First the calibration a user would make: the scripted
free-motion excitation on ``free_motion`` (the same plant; seed 1, 40 s) and
`digloop.calibrate.calibrate_log` on its log. Then, per soil (loam, stiff clay), N seeded digs
in each configuration:

* with IMUs, after calibration — the figures the targets are for: ``rms_error_frac_<soil>``
  (≤ 0.01) and ``direction_error_deg`` (≤ 5°, both soils);
* the same without IMUs (``…_no_imu``: the scenario's IMUs removed), and with IMUs but
  without calibration (``…_uncalibrated``), so the gain of each shows; and neither
  (``…_no_imu_uncalibrated``: the estimator of the nominal file on strokes alone);
* ``rms_error_frac_<soil>_imu_1khz``: with the calibration and IMUs sampled at 1 kHz with 1 ms
  latency (the ADIS16470 delivers up to 2 kHz) instead of 200 Hz and 2 ms: the plant's joint
  accelerations have content far above 100 Hz (the oil springs, the soil's stiffness) that a
  sample 2–7 ms old misses, but at the same noise density a faster sample is a noisier one;
* ``truth_above_8hz_frac_<soil>``: the RMS of the part of the true force above 8 Hz
  (zero-phase Butterworth split of the recorded 100 Hz truth), for scale;
* ``rms_error_frac_unplanned_ground``: with IMUs and the calibration, on ground the plan does
  not know (`unplanned_grounds`: the ``loam_mismatch`` plant over ``low_ground``'s terrain, on
  the ground a first dig of another seed left, and with the soil off and a known wrench on the
  bucket as it digs through the air), the RMS over those 3 × N digs; ``…_no_contents`` the
  same with the contents model off (`controller.fill.FillConfig` ``contact_force_n = inf``),
  which it must not lose to.

The error: over the dig phases (penetrate, drag, curl), the RMS of |F̂ − F| (force part; F the
soil wrench plus the contents' weight at the tool point, what a pressure-based estimate can
see; `digloop.experiment`) as a fraction of the machine's rated bucket force
(`kinematics.max_tool_force`); the direction error where |F| > 20 % of that rating.

Payload: the weighed payload at the end of K (default 10) finished loam digs with IMUs and the
calibration, against the plant's: ``payload_error_frac_fs`` = RMS |m̂ − m| over the bucket's
rated payload (heaped capacity × 1800 kg/m³, the loose density a general-purpose bucket is
sized for: payload = heaped volume × loose density, the Caterpillar Performance Handbook's
rule); target ≤ 0.01.

Calibration: ``calibration_gravity_error_frac``, the largest over boom, stick and bucket of
|β̂ − β| / |β| for each body's (mass × CoG) lump (`kinematics.identify`, kg·m), against the true
plant's (`sim.plant.SimMachine.plant_machine`), of the calibration the digs use (excitation
seed 1); target ≤ 0.02. ``calibration_gravity_error_frac_mean3`` is its mean over excitation
seeds 1–3 (each run draws the transducers' zero offsets afresh, which the boom's lumps cannot
be told apart from); the machine file's own error is ``file_gravity_error_frac``.

The last line is one JSON object of the figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

# this file's folder would shadow the project's packages when run as a script
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import numpy as np  # noqa: E402
from scipy.signal import butter, filtfilt  # noqa: E402

import kinematics as K  # noqa: E402
from controller.loop import ControllerConfig  # noqa: E402
from digloop.calibrate import calibrate_log  # noqa: E402
from digloop.excitation import run_excitation  # noqa: E402
from digloop.experiment import _DIG_PHASES, _load_on_bucket, run_dig  # noqa: E402
from kinematics.identify import rigid_body_parameters  # noqa: E402
from runlog import write_run_log  # noqa: E402
from sim.imu import ImuSettings  # noqa: E402
from sim.plant import SimMachine  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402
from sim.scenario_records import Probe, TerrainSpec  # noqa: E402
from controller.loop import Controller  # noqa: E402
from controller.runner import run_simulated  # noqa: E402
from controller.trajectory import sample  # noqa: E402

SPLIT_HZ = 8.0
#: loose density of the bucket's rated payload, kg/m³ (module docstring)
RATED_DENSITY_KG_M3 = 1800.0
SOILS = (("loam", "loam_mismatch"), ("clay", "stiff_clay_mismatch"))


def _rms(values) -> float:
    v = [x for x in values if x == x]
    return math.sqrt(sum(x * x for x in v) / len(v)) if v else math.nan


def _no_imu(sc):
    return dataclasses.replace(sc, sensors=dataclasses.replace(sc.sensors, imu=ImuSettings()))


def _imu_1khz(sc):
    imu = dataclasses.replace(sc.sensors.imu, rate_hz=1000.0, latency_s=0.001)
    return dataclasses.replace(sc, sensors=dataclasses.replace(sc.sensors, imu=imu))


def _gravity_lumps(beta) -> list[np.ndarray]:
    return [np.asarray(beta[0:2]), np.asarray(beta[2:4]), np.asarray(beta[4:6])]


def calibration(m: K.Machine, folder: Path, seed: int = 1) -> tuple[object, float, float, float]:
    """(calibration, its gravity error, the machine file's, wall s) from the excitation."""
    t0 = time.perf_counter()
    table, summary = run_excitation("free_motion", m, seed=seed, machine_source="default")
    log = folder / f"excite_{seed}.parquet"
    write_run_log(table, log)
    cal, _ = calibrate_log(log, m)
    wall = time.perf_counter() - t0
    true = _gravity_lumps(rigid_body_parameters(SimMachine("free_motion", m).plant_machine))
    found = _gravity_lumps(cal.gravity_kgm)
    drawn = _gravity_lumps(rigid_body_parameters(m))
    err = max(float(np.linalg.norm(f - t) / np.linalg.norm(t)) for f, t in zip(found, true))
    file_err = max(float(np.linalg.norm(d - t) / np.linalg.norm(t)) for d, t in zip(drawn, true))
    print(f"calibration from {summary.duration_s:.0f} s of free motion, seed {seed} ({wall:.1f} s wall): gravity lumps within "
          + ", ".join(f"{float(np.linalg.norm(f - t) / np.linalg.norm(t)) * 100:.2f} %" for f, t in zip(found, true))
          + f" of the plant's (machine file {file_err * 100:.2f} % at worst); Coulomb "
          + ", ".join(f"{c:.0f} ± {s:.0f} N" for c, s in zip(cal.coulomb_n, cal.coulomb_sigma_n)))
    return cal, err, file_err, wall


def unplanned_grounds(m: K.Machine, cfg: ControllerConfig, seed: int) -> dict[str, object]:
    """The ``loam_mismatch`` dig of ``seed`` on three grounds the plan does not know (module
    docstring), by name."""
    base = dataclasses.replace(load_scenario("loam_mismatch"), seed=seed)
    low = dataclasses.replace(base, terrain=load_scenario("low_ground").terrain)
    first = SimMachine(dataclasses.replace(base, seed=seed + 100), m, q0=sample(cfg.plan, 0.0).q_rad)
    run_simulated(first, Controller(cfg), base.duration_s)
    t = first.terrain
    dug = dataclasses.replace(base, terrain=TerrainSpec(points=tuple(zip(map(float, t.xs_m), map(float, t.heights_m))),
                                                        cell_m=t.cell_m))
    air = dataclasses.replace(base, soil=dataclasses.replace(base.soil, enabled=False),
                              probes=(Probe("constant", (-20e3, 5e3, 0.0), 1.0, base.duration_s),))
    return {"low_ground": low, "dug": dug, "air_probe": air}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5, help="digs per soil and configuration (seeds 1..N, default 5)")
    ap.add_argument("--loads", type=int, default=10, help="carried loads for the payload figure (default 10)")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    m = K.default_machine()
    rating = K.max_tool_force(m, "bucket").force_n
    rated_payload = m.bucket_capacity_m3 * RATED_DENSITY_KG_M3
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        cal, cal_err, file_err, cal_wall = calibration(m, Path(tmp))
        other = [calibration(m, Path(tmp), seed)[1] for seed in (2, 3)]
    period = load_scenario("loam_mismatch").control_period_s
    calibrated = ControllerConfig.build(m, period, calibration=cal)
    nominal = ControllerConfig.build(m, period)
    dirs: list[float] = []
    payload_err: list[float] = []
    for key, name in SOILS:
        base = load_scenario(name)
        err: dict[str, list[float]] = {"": [], "_no_imu": [], "_uncalibrated": [], "_no_imu_uncalibrated": [], "_imu_1khz": []}
        hf = []
        seeds = range(1, max(args.seeds, args.loads if key == "loam" else 0) + 1)
        for seed in seeds:
            sc = dataclasses.replace(base, seed=seed)
            truth: list[tuple[float, float]] = []
            plant_m = SimMachine(sc, m).plant_machine

            def on_tick(info, plant, truth=truth, plant_m=plant_m):
                if info.mode == "dig" and info.phase in _DIG_PHASES:
                    truth.append(_load_on_bucket(plant_m, plant.ground_truth()))

            s = run_dig(sc, m, config=calibrated, on_tick=on_tick)
            if s.finished and math.isfinite(s.payload_est_kg) and len(payload_err) < args.loads:
                payload_err.append((s.payload_est_kg - s.payload_kg) / rated_payload)
            if seed > args.seeds:
                continue
            err[""].append(s.estimator_rms_error_frac)
            if math.isfinite(s.direction_error_deg):
                dirs.append(s.direction_error_deg)
            runs = {
                "_no_imu": run_dig(_no_imu(sc), m, config=calibrated),
                "_uncalibrated": run_dig(sc, m, config=nominal),
                "_no_imu_uncalibrated": run_dig(_no_imu(sc), m, config=nominal),
                "_imu_1khz": run_dig(_imu_1khz(sc), m, config=calibrated),
            }
            for suffix, r in runs.items():
                err[suffix].append(r.estimator_rms_error_frac)
            f = np.array(truth)
            b, a = butter(2, SPLIT_HZ / (0.5 / sc.control_period_s))
            high = f - filtfilt(b, a, f, axis=0)
            hf.append(float(np.sqrt(np.mean(np.sum(high**2, axis=1)))) / rating)
            print(
                f"{name:<20} seed {seed}: RMS error {s.estimator_rms_error_frac * 100:4.2f} % of rating "
                f"(no IMU {runs['_no_imu'].estimator_rms_error_frac * 100:4.2f} %, uncalibrated "
                f"{runs['_uncalibrated'].estimator_rms_error_frac * 100:4.2f} %, neither "
                f"{runs['_no_imu_uncalibrated'].estimator_rms_error_frac * 100:4.2f} %, 1 kHz IMUs "
                f"{runs['_imu_1khz'].estimator_rms_error_frac * 100:4.2f} %; truth above {SPLIT_HZ:g} Hz "
                f"{hf[-1] * 100:4.2f} %), direction {s.direction_error_deg:4.2f}°, fill {s.fill_frac * 100:5.1f} %, "
                f"payload {s.payload_est_kg:7.1f} kg (true {s.payload_kg:7.1f}), "
                f"{'finished' if s.finished else 'stopped' if s.stopped else 'time out'}",
                flush=True,
            )
        for suffix, values in err.items():
            out[f"rms_error_frac_{key}{suffix}"] = round(_rms(values), 4)
        out[f"truth_above_8hz_frac_{key}"] = round(_rms(hf), 4)
    no_contents = dataclasses.replace(calibrated, fill=dataclasses.replace(calibrated.fill, contact_force_n=math.inf))
    unplanned: dict[str, list[float]] = {"": [], "_no_contents": []}
    for seed in range(1, args.seeds + 1):
        for ground, sc in unplanned_grounds(m, calibrated, seed).items():
            with_c, without = run_dig(sc, m, config=calibrated), run_dig(sc, m, config=no_contents)
            unplanned[""].append(with_c.estimator_rms_error_frac)
            unplanned["_no_contents"].append(without.estimator_rms_error_frac)
            print(f"unplanned ground {ground:<11} seed {seed}: RMS error {with_c.estimator_rms_error_frac * 100:4.2f} % "
                  f"(no contents model {without.estimator_rms_error_frac * 100:4.2f} %), true contents "
                  f"{with_c.payload_kg:6.0f} kg", flush=True)
    for suffix, values in unplanned.items():
        out[f"rms_error_frac_unplanned_ground{suffix}"] = round(_rms(values), 4)
    out["direction_error_deg"] = round(_rms(dirs), 2) if dirs else math.nan
    out["payload_error_frac_fs"] = round(_rms(payload_err), 4) if payload_err else math.nan
    out["payload_loads"] = len(payload_err)
    out["calibration_gravity_error_frac"] = round(cal_err, 4)
    out["calibration_gravity_error_frac_mean3"] = round((cal_err + sum(other)) / 3, 4)
    out["file_gravity_error_frac"] = round(file_err, 4)
    out["calibration_s"] = round(cal_wall, 1)
    out["bench_s"] = round(time.perf_counter() - t_start, 1)
    print(f"payload over {len(payload_err)} carried loads: RMS error {out['payload_error_frac_fs'] * 100:.2f} % of "
          f"the rated {rated_payload:.0f} kg (each: " + ", ".join(f"{e * 100:+.2f}" for e in payload_err) + " %)")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
