"""Where the force estimate's error comes from: the same digs with one error source removed at a time.

    python bench/estimator_floor.py [--seeds N]

`bench/estimator.py` measures the estimate as a user would get it: the mismatched plant of
``loam_mismatch`` / ``stiff_clay_mismatch``, the controller from the nominal machine file with
the calibration of a 40 s free-motion excitation, link IMUs. Its target is 1 % of the rated
bucket force. This bench asks what stands between that figure and zero by removing the error
sources of the chain one group at a time, on the same seeds (1..N) and soils:

* ``shipped`` — as `bench/estimator.py` (calibrated, IMUs): the headline figure;
* ``known_plant`` — the plant is its drawing (no mass or CoG deviation, no seal friction, the
  IMUs mounted as the controller assumes) and the controller is built from that drawing without
  a calibration: what is left when the model is exact;
* ``imu_fast`` — as shipped, but the IMUs sampled every plant step (500 Hz) without latency
  (the ADIS16470 delivers up to 2 kHz; the same noise density, so a noisier sample);
* ``ideal_pressures``, ``ideal_imus`` — as shipped, with only the pressure transducers or only
  the IMUs near-perfect (below); ``pressure_noise_free``, ``pressure_offset_free`` — as shipped,
  with only the pressure noise cut (to `IDEAL_NOISE_FACTOR` of it, the ADC at 24 bits) or the
  transducers' zero offsets removed;
* ``ideal_sensors`` — the shipped plant and calibration, every sensor near-perfect: no
  pressure offset, lag or ADC quantisation (24 bits), no stroke resolution, no IMU bias or walk,
  and 1 % of each noise (`IDEAL_NOISE_FACTOR`: a sensor without any noise repeats its value at
  rest, which the stuck-signal checks rightly refuse);
* ``ideal`` — both: the exact model read by perfect sensors. What remains is the estimator's
  own structure: a Kalman filter on the tick (100 Hz) that sees the joint accelerations through
  IMUs sampled at 200 Hz, 2 ms late, while the plant's force has content up to the oil
  springs' and the soil's frequencies;
* ``ideal_imu_fast`` — ``ideal`` with the IMUs sampled every plant step (500 Hz) without latency;
* ``ideal_tick_2ms`` — ``ideal_imu_fast`` with the controller ticking every plant step (2 ms):
  the filter's update rate itself (the servo redesigned at that period).

Each figure is the RMS over the N digs of each dig's RMS error of the force part over the dig
phases, as a fraction of the rated bucket force (`digloop.experiment`, as `bench/estimator.py`):
``rms_error_frac_<soil>_<config>``. Beside them, ``truth_above_<f>hz_frac_<soil>`` for f = 8, 20
and 45 Hz: the RMS of the part of the true force above f (zero-phase Butterworth split of the
tick-rate truth) — a filter that tracks the force only to f cannot do better than that part.

The last line is one JSON object of the figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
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
from digloop.experiment import _DIG_PHASES, _load_on_bucket, run_dig  # noqa: E402
from sim.mismatch import PlantMismatch  # noqa: E402
from sim.plant import SimMachine  # noqa: E402
from sim.scenario import load_scenario  # noqa: E402



def _estimator_bench():
    """bench/estimator.py as a module (its calibration and its figures' RMS)."""
    spec = importlib.util.spec_from_file_location("bench_estimator", Path(__file__).with_name("estimator.py"))
    mod = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    spec.loader.exec_module(mod)  # type: ignore[union-attr]
    return mod


_EST = _estimator_bench()
SOILS, _rms, calibration = _EST.SOILS, _EST._rms, _EST.calibration
SPLITS_HZ = (8.0, 20.0, 45.0)
#: the sensors' noise kept in the ideal configurations, a fraction of the scenario's: a sensor
#: with none at all repeats its value at rest, which the stuck-signal checks rightly refuse
IDEAL_NOISE_FACTOR = 0.01


def known_plant(sc):
    """``sc`` with the plant its drawing and the IMUs mounted as the controller assumes."""
    imu = sc.sensors.imu
    mounts = {name: (None if mount is None else dataclasses.replace(mount, angle_rad=0.0))
              for name, mount in zip(("boom", "stick", "rocker"), imu.mounts)}
    sensors = dataclasses.replace(sc.sensors, imu=dataclasses.replace(imu, **mounts))
    return dataclasses.replace(sc, plant=PlantMismatch(), sensors=sensors)


def ideal_pressures(sc):
    """``sc`` with the pressure transducers near-perfect: no offset, lag or ADC quantisation
    (24 bits), `IDEAL_NOISE_FACTOR` of the noise."""
    sensors = dataclasses.replace(sc.sensors, noise_frac=sc.sensors.noise_frac * IDEAL_NOISE_FACTOR,
                                  offset_frac=0.0, adc_bits=24, lag_s=0.0)
    return dataclasses.replace(sc, sensors=sensors)


def pressure_noise_free(sc):
    """``sc`` with only the pressure noise cut to `IDEAL_NOISE_FACTOR` of it, and the ADC at 24
    bits (12 bits would quantise the quieter signal into repeats, which the stuck-signal checks
    refuse)."""
    sensors = dataclasses.replace(sc.sensors, noise_frac=sc.sensors.noise_frac * IDEAL_NOISE_FACTOR, adc_bits=24)
    return dataclasses.replace(sc, sensors=sensors)


def pressure_offset_free(sc):
    """``sc`` with the pressure transducers' zero offsets removed, nothing else."""
    return dataclasses.replace(sc, sensors=dataclasses.replace(sc.sensors, offset_frac=0.0))


def ideal_imus(sc):
    """``sc`` with the IMUs near-perfect: no bias or walk, `IDEAL_NOISE_FACTOR` of the noise;
    their rate and latency as they were."""
    imu, cut = sc.sensors.imu, IDEAL_NOISE_FACTOR
    imu = dataclasses.replace(imu, gyro_noise_rad_s_rthz=imu.gyro_noise_rad_s_rthz * cut, gyro_bias_rad_s=0.0,
                              gyro_walk_rad_s_rts=0.0, accel_noise_m_s2_rthz=imu.accel_noise_m_s2_rthz * cut,
                              accel_bias_m_s2=0.0, accel_walk_m_s2_rts=0.0)
    return dataclasses.replace(sc, sensors=dataclasses.replace(sc.sensors, imu=imu))


def ideal_sensors(sc):
    """``sc`` with every sensor near-perfect: pressures, IMUs, and strokes without resolution
    and with `IDEAL_NOISE_FACTOR` of their noise."""
    sc = ideal_imus(ideal_pressures(sc))
    sensors = dataclasses.replace(sc.sensors, length_noise_m=sc.sensors.length_noise_m * IDEAL_NOISE_FACTOR,
                                  length_resolution_m=0.0)
    return dataclasses.replace(sc, sensors=sensors)


def fast_imu(sc):
    """``sc`` with its IMUs sampled every plant step, without latency."""
    imu = dataclasses.replace(sc.sensors.imu, rate_hz=1.0 / sc.step_s, latency_s=0.0)
    return dataclasses.replace(sc, sensors=dataclasses.replace(sc.sensors, imu=imu))


def fast_tick(sc):
    """``sc`` with the controller ticking every plant step."""
    return dataclasses.replace(sc, control_period_s=sc.step_s)


#: configuration → (what it does to the scenario, whether the controller has the calibration)
VARIANTS = {
    "shipped": (lambda sc: sc, True),
    "known_plant": (known_plant, False),
    "imu_fast": (fast_imu, True),
    "ideal_pressures": (ideal_pressures, True),
    "pressure_noise_free": (pressure_noise_free, True),
    "pressure_offset_free": (pressure_offset_free, True),
    "ideal_imus": (ideal_imus, True),
    "ideal_sensors": (ideal_sensors, True),
    "ideal": (lambda sc: ideal_sensors(known_plant(sc)), False),
    "ideal_imu_fast": (lambda sc: fast_imu(ideal_sensors(known_plant(sc))), False),
    "ideal_tick_2ms": (lambda sc: fast_tick(fast_imu(ideal_sensors(known_plant(sc)))), False),
}
CONFIGS = tuple(VARIANTS)


def _run(name: str, sc, m: K.Machine, cal) -> float:
    """The estimate's RMS error per rating of configuration ``name`` on ``sc``."""
    change, calibrated = VARIANTS[name]
    sc = change(sc)
    config = ControllerConfig.build(m, sc.control_period_s, calibration=cal if calibrated else None)
    return run_dig(sc, m, config=config).estimator_rms_error_frac


def truth_above(sc, m: K.Machine, config: ControllerConfig, rating_n: float) -> dict[float, float]:
    """The true force's RMS above each of `SPLITS_HZ`, over the dig phases, per rating."""
    truth: list[tuple[float, float]] = []
    plant_m = SimMachine(sc, m).plant_machine

    def on_tick(info, plant):
        if info.mode == "dig" and info.phase in _DIG_PHASES:
            truth.append(_load_on_bucket(plant_m, plant.ground_truth()))

    run_dig(sc, m, config=config, on_tick=on_tick)
    f = np.array(truth)
    out = {}
    for hz in SPLITS_HZ:
        b, a = butter(2, hz / (0.5 / sc.control_period_s))
        high = f - filtfilt(b, a, f, axis=0)
        out[hz] = float(np.sqrt(np.mean(np.sum(high**2, axis=1)))) / rating_n
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5, help="digs per soil and configuration (seeds 1..N, default 5)")
    ap.add_argument("--configs", default=",".join(CONFIGS),
                    help=f"comma-separated configurations to run (default all: {', '.join(CONFIGS)})")
    args = ap.parse_args(argv)
    if args.seeds < 1:
        ap.error("--seeds: must be at least 1")
    configs = tuple(c for c in args.configs.split(",") if c)
    unknown = [c for c in configs if c not in VARIANTS]
    if unknown or not configs:
        ap.error(f"--configs: unknown {', '.join(unknown) or '(none given)'}; choose from {', '.join(CONFIGS)}")
    t_start = time.perf_counter()
    m = K.default_machine()
    rating = K.max_tool_force(m, "bucket").force_n
    with tempfile.TemporaryDirectory() as tmp:
        cal = calibration(m, Path(tmp))[0]
    out: dict[str, object] = {}
    for key, name in SOILS:
        base = load_scenario(name)
        shipped = ControllerConfig.build(m, base.control_period_s, calibration=cal)
        err: dict[str, list[float]] = {c: [] for c in configs}
        above: dict[float, list[float]] = {hz: [] for hz in SPLITS_HZ}
        for seed in range(1, args.seeds + 1):
            sc = dataclasses.replace(base, seed=seed)
            for c in configs:
                err[c].append(_run(c, sc, m, cal))
            for hz, v in truth_above(sc, m, shipped, rating).items():
                above[hz].append(v)
            print(f"{name:<20} seed {seed}: " + ", ".join(f"{c} {err[c][-1] * 100:4.2f} %" for c in configs)
                  + "; truth above " + ", ".join(f"{hz:g} Hz {above[hz][-1] * 100:4.2f} %" for hz in SPLITS_HZ),
                  flush=True)
        for c in configs:
            out[f"rms_error_frac_{key}_{c}"] = round(_rms(err[c]), 4)
        for hz in SPLITS_HZ:
            out[f"truth_above_{hz:g}hz_frac_{key}"] = round(_rms(above[hz]), 4)
    out["seeds"] = args.seeds
    out["bench_s"] = round(time.perf_counter() - t_start, 1)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
