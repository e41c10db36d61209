"""Closed-loop digs with link IMUs on the mismatched plant: the IMUs' gain, and an IMU that
fails mid-dig degrading the estimate to the strokes' without stopping the machine (the
weighing of carried loads after a calibration: tests/test_calibrate.py)."""

from __future__ import annotations

import dataclasses
import functools

from digloop.experiment import run_dig
from sim.imu import ImuSettings
from sim.scenario import load_scenario
from sim.sensors import Fault

SEED = 2


@functools.cache
def _clean(name: str = "loam_mismatch"):
    """The clean dig of scenario ``name`` at SEED (several tests compare against it; run once
    per worker): its summary and the ``implausible`` reasons it said."""
    said: list[str] = []
    s = run_dig(dataclasses.replace(load_scenario(name), seed=SEED),
                on_tick=lambda info, plant: said.extend(str(r) for r in info.sensing_reasons if r.kind == "implausible"))
    return s, tuple(said)


def _no_imu(sc):
    return dataclasses.replace(sc, sensors=dataclasses.replace(sc.sensors, imu=ImuSettings()))


def test_an_imu_dropout_mid_dig_degrades_without_a_stop():
    """loam_mismatch: the stick's IMU drops out for 3 s of the drag. The dig finishes, the
    supervisor never stops, the tick records an ``imu_sensor`` fault on the window's 300
    ticks and on no other; the estimate's RMS error lies between the run with IMUs throughout
    and the run without any (measured, seed 2, uncalibrated: 1.96 % of rating with IMUs,
    2.74 % with the dropout, 3.64 % without IMUs)."""
    sc = dataclasses.replace(load_scenario("loam_mismatch"), seed=SEED)
    fault = Fault(kind="dropout", start_s=3.0, duration_s=3.0, signal="imu", imu="stick")
    faulted = dataclasses.replace(sc, faults=(fault,))
    flagged = []

    def on_tick(info, plant):
        if "imu_sensor" in info.faults:
            flagged.append(info.time_s)

    s = run_dig(faulted, on_tick=on_tick)
    assert s.finished and not s.stopped and s.stop_reasons == ()
    # 3 s of 10 ms ticks, from the first read that carries a dropped sample
    assert len(flagged) == 300 and 3.0 <= flagged[0] <= 3.02 and flagged[-1] <= 6.02
    with_imu, _ = _clean()
    without = run_dig(_no_imu(sc))
    assert with_imu.estimator_rms_error_frac < s.estimator_rms_error_frac < without.estimator_rms_error_frac
    assert with_imu.estimator_rms_error_frac < 0.7 * without.estimator_rms_error_frac


def test_a_gyro_spike_within_range_is_refused_and_reported():
    """A +1.7 rad/s spike on the stick's gyro for 0.5 s (within its range: the sensing checks
    pass it) is refused by the observers' innovation gate: the tick reports ``stick.imu:
    implausible`` (an ``imu_sensor`` fault, no stop) and the estimate stays near the run without
    the fault (measured, seed 2: 2.14 % of rating against 1.96 % clean; the fault campaign's
    seed 215, a spike like it, took the error from 2.3 to 35.8 kN before the gate)."""
    sc = dataclasses.replace(load_scenario("loam_mismatch"), seed=SEED)
    spike = Fault(kind="spike", start_s=4.0, duration_s=0.5, signal="gyro", imu="stick", magnitude=1.7)
    seen = set()

    def on_tick(info, plant):
        seen.update(str(r) for r in info.sensing_reasons if r.kind == "implausible")

    s = run_dig(dataclasses.replace(sc, faults=(spike,)), on_tick=on_tick)
    clean, _ = _clean()
    assert s.finished and not s.stopped
    assert any(r.startswith("stick.imu: implausible") for r in seen), seen
    assert s.estimator_rms_error_frac < 1.3 * clean.estimator_rms_error_frac


def _implausible_run(fault):
    """loam_mismatch seed 2 with ``fault``: the summary and the first tick's time and text of
    each ``<body>.imu: implausible`` reason."""
    sc = dataclasses.replace(load_scenario("loam_mismatch"), seed=SEED)
    first: dict[str, tuple[float, str]] = {}

    def on_tick(info, plant):
        for r in info.sensing_reasons:
            if r.kind == "implausible" and r.where not in first:
                first[r.where] = (info.time_s, str(r))

    return run_dig(dataclasses.replace(sc, faults=(fault,)), on_tick=on_tick), first


def test_imu_checks_say_nothing_on_a_clean_dig():
    """No parity or gyro-bias reason on clean digs of the three IMU scenarios (the parity
    residual's low-pass stays below 0.5 m/s², the bias estimates below 0.01 rad/s there)."""
    for name in ("loam_mismatch", "stiff_clay_mismatch"):
        s, said = _clean(name)
        assert not s.stopped and said == (), (name, said[:3])


def test_an_accelerometer_drifting_within_the_gates_fails_the_parity_check():
    """A +4.26 m/s³ drift on the stick IMU's accelerometer from 0.92 s (the fault campaign's
    seed 848: the innovation gates let it through and the offset state took it up; the
    estimate's RMS error went from 2.4 to 17.8 kN). The specific force along the IMU's radius
    leaves the rigid body's by 1.5 m/s² within 0.5 s: ``stick.imu: implausible``, no stop, the
    IMU (and the rocker's accelerations, chained from it) unused: 3.0 % of rating against
    12.6 % unchecked and 2.0 % clean (the stroke-rate floor of those joints)."""
    drift = Fault(kind="drift", start_s=0.924, signal="accel", imu="stick", magnitude=4.259)
    s, first = _implausible_run(drift)
    assert s.finished and not s.stopped
    assert set(first) == {"stick.imu"}, first
    t, text = first["stick.imu"]
    assert 0.924 < t < 0.924 + 0.5 and "along its radius" in text
    clean, _ = _clean()
    assert s.estimator_rms_error_frac < 1.7 * clean.estimator_rms_error_frac


def test_a_frozen_accelerometer_with_a_live_gyro_is_stuck():
    """The boom IMU's accelerometer freezes (seed 636 of the fault campaign) while its gyro
    lives: ``boom.imu: stuck`` from `controller.sensing` 50 ms later, no stop."""
    sc = dataclasses.replace(load_scenario("loam_mismatch"), seed=SEED)
    stuck = Fault(kind="stuck", start_s=3.0, signal="accel", imu="boom")
    said = []
    s = run_dig(dataclasses.replace(sc, faults=(stuck,)),
                on_tick=lambda info, plant: said.extend((info.time_s, str(r)) for r in info.sensing_reasons
                                                        if r.where == "boom.imu"))
    assert s.finished and not s.stopped
    assert said and 3.05 <= said[0][0] <= 3.08 and said[0][1].startswith("boom.imu: stuck (specific force output")


def test_a_slow_gyro_drift_is_refused_by_its_bias_estimate():
    """A −0.091 rad/s² drift on the boom's gyro from 6.0 s (seed 853: slow enough for the
    bias state to follow, so no gate opens; RMS error 3.5 → 7.0 kN): the boom joint's bias
    estimate passes 0.03 rad/s and the boom IMU is refused for the rest of the run
    (``boom.imu: implausible``, no stop)."""
    drift = Fault(kind="drift", start_s=6.0, signal="gyro", imu="boom", magnitude=-0.091)
    s, first = _implausible_run(drift)
    assert s.finished and not s.stopped
    t, text = first["boom.imu"]
    assert 6.0 < t < 7.5 and "gyro bias estimate" in text
