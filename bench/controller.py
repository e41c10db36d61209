"""Benchmark: per-tick latency of the controller.

    python bench/controller.py

* The full tick `controller.loop.step` (sensing, estimator, trajectory, servo, safety) on the
  measurements of a recorded closed-loop dig in loam (the simulator records, the tick is timed
  on its own), median and p99 over every tick of the run repeated to ≥ 20 000 ticks;
* sensing + estimator alone on a synthetic 1 kHz stream, both estimator back ends (filterpy's
  procedural predict/update and the plain-float Joseph update);
* beside one filterpy `KalmanFilter.predict()+update()` (dim_x=6, dim_z=3) timed in the same
  run;
* the median of each block of the full tick (``block_*_us``: sensing, trajectory sample and
  advance, estimator, servo, residual, supervisor, and the rest of `step`);
* the full tick with the envelope logic (an envelope of 3 loam digs, deciding every tick but
  never acting, `with_envelope`) and what it adds (``tick_envelope_median_us``,
  ``envelope_logic_added_us``); the logic's step alone inside the band and while backing off
  (``envelope_step_inside_us``, ``envelope_step_backing_us``);
* the full tick on a recorded dig with the three link IMUs fitted (``loam_mismatch``: the
  gyro and accelerometer checks, the joint accelerations from the IMUs and the five-state
  observers; `controller.inertial`, `controller.motion`), interleaved with the plain tick on
  its own recording, and what the IMUs add (``tick_imu_median_us``, ``tick_imu_p99_us``,
  ``imu_added_us``);
* the full tick on the same recorded dig with the joints sensed as link angles (the default
  machine with rocker-mounted angle sensors and a house sensor, `kinematics.AngleSensors`; the
  recorded strokes turned into what those sensors read), interleaved with the plain tick, and
  what the conversion before sensing adds (``tick_angles_median_us``, ``angles_added_us``;
  `controller.link_angles`);
* the CAN adapter's read and write per tick (``can_read_us``, ``can_write_us``; with the can
  extra): `canbus.CanMachine` on a closed-loop ``loam_mismatch`` dig with the simulator behind
  the digloop gateway on python-can's virtual bus, the frames arrived before the read is timed;
* the tick in a real-time loop at 1 kHz (`controller.runner.run_realtime`, warm-up and garbage
  collector out of the loop) for ``--realtime-s`` seconds (default 60) on a replayed 1 kHz
  dig: ``tick_p999_us``, ``tick_max_us`` (and its p99 and overruns).

time.perf_counter_ns throughout; the full tick is timed as the runners run it (garbage
collector frozen and off). Targets for the full tick: ≤ 50 µs median, ≤ 150 µs p99.
The last line is one JSON object of the figures.
"""

from __future__ import annotations

import os
import sys

# this file's folder would shadow the `controller` package when run as a script
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != os.path.dirname(os.path.abspath(__file__))]

import json  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from filterpy.kalman import KalmanFilter  # noqa: E402

import kinematics as K  # noqa: E402
from controller import estimator, sensing  # noqa: E402
from controller.estimator import EstimatorConfig  # noqa: E402
from controller.sensing import SensingConfig  # noqa: E402
from controller.types import Measurement, PressureCalibration  # noqa: E402

N_TICKS = 20_000
DT_S = 0.001


def stream(m: K.Machine, n: int, seed: int = 0) -> list[Measurement]:
    """A slow dig: all three joints sweep part of their range, wrench ≈ 40 kN, noise 0.5 % FS."""
    rng = np.random.default_rng(seed)
    cal = PressureCalibration(40e6)
    t3 = (True, True, True)
    out = []
    for k in range(n):
        u = 0.3 + 0.4 * (0.5 - 0.5 * math.cos(2 * math.pi * k / n))
        q = tuple(lo + u * (hi - lo) for lo, hi in zip(m.q_min, m.q_max))
        f = K.ram_forces_for_wrench(m, q, (40e3 * math.cos(k * 1e-3), -20e3, 0.0))
        cap, rod = [], []
        for fi, c in zip(f, m.cylinders):
            pc, pr = (fi + 1e6 * c.rod_area_m2) / c.cap_area_m2, 1e6
            if pc < 1e6:
                pc, pr = 1e6, (1e6 * c.cap_area_m2 - fi) / c.rod_area_m2
            cap.append(cal.to_v(pc + rng.normal(0, 200e3)))
            rod.append(cal.to_v(pr + rng.normal(0, 200e3)))
        out.append(Measurement(k, k * DT_S, tuple(cap), tuple(rod), K.ram_lengths(m, q), t3, t3, t3))
    return out


def time_ticks(m, ms, backend):
    sc = SensingConfig(m, control_period_s=DT_S)
    ec = EstimatorConfig(m, sample_period_s=DT_S, backend=backend)
    ss, es = sensing.init(sc), estimator.init(ec)
    ns = np.empty(len(ms))
    clock = time.perf_counter_ns
    for k, meas in enumerate(ms):
        t0 = clock()
        s, ss = sensing.step(sc, ss, meas)
        e, es = estimator.step(ec, es, s, s.q_rad, 0.0, False)
        ns[k] = clock() - t0
    return float(np.median(ns)) / 1e3, float(np.percentile(ns, 99)) / 1e3, e


def time_sensing(m, ms):
    sc = SensingConfig(m, control_period_s=DT_S)
    ss = sensing.init(sc)
    ns = np.empty(len(ms))
    clock = time.perf_counter_ns
    for k, meas in enumerate(ms):
        t0 = clock()
        s, ss = sensing.step(sc, ss, meas)
        ns[k] = clock() - t0
    return float(np.median(ns)) / 1e3


def time_kf(n: int = 20_000) -> float:
    kf = KalmanFilter(dim_x=6, dim_z=3)
    kf.F = np.eye(6)
    kf.F[:3, 3:] = np.eye(3) * DT_S
    kf.H = np.hstack([np.eye(3), np.zeros((3, 3))])
    kf.Q *= 1e-3
    z = np.ones(3)
    ns = np.empty(n)
    clock = time.perf_counter_ns
    for k in range(n):
        t0 = clock()
        kf.predict()
        kf.update(z)
        ns[k] = clock() - t0
    return float(np.median(ns)) / 1e3


def recorded_dig(m: K.Machine, scenario: str = "loam"):
    """``(config, measurements)``: 9 s of a closed-loop dig at 100 Hz, recorded once."""
    from controller.loop import Controller, ControllerConfig
    from controller.trajectory import sample
    from sim.plant import SimMachine

    cfg = ControllerConfig.build(m, 0.01)
    plant = SimMachine(scenario, m, q0=sample(cfg.plan, 0.0).q_rad)
    ctl = Controller(cfg)
    meas = []
    for _ in range(round(9.0 / cfg.control_period_s)):
        mm = plant.read()
        meas.append(mm)
        plant.write(ctl.step(mm))
        plant.advance(plant.scenario.control_every_steps)
    return cfg, meas


def with_envelope(cfg):
    """``cfg`` with the envelope logic on an envelope of 3 loam digs (seeds 500–502), its
    margin so wide that it never acts: the replayed measurements are those of a dig without
    it, and a logic that backed off or deepened would move the tick away from them (then the
    difference would be a different dig, not the block). Every tick still looks the band up
    and decides."""
    import dataclasses

    from controller.envelope_logic import EnvelopeLogicConfig
    from digloop.envelopes import learn_from_digs

    env = learn_from_digs("loam", cfg.machine, runs=3, seed=500)
    return dataclasses.replace(cfg, envelope=EnvelopeLogicConfig.for_envelope(env, cfg.plan, cfg.control_period_s, margin_n=1e12))


def time_envelope_step(cfg) -> tuple[float, float]:
    """Median of the envelope logic's `step` alone, inside the band and while backing off."""
    from controller import envelope_logic as L

    logic = cfg.envelope
    inside = L.init(logic)
    backing = inside._replace(side=1, back_to_s=0.0)
    out = []
    for st, speed in ((inside, 1.0), (backing, -1.0)):
        ns = np.empty(20000)
        clock = time.perf_counter_ns
        for k in range(ns.size):
            t0 = clock()
            L.step(logic, st, 0.4, 40e3, True, True, 0.0, speed)
            ns[k] = clock() - t0
        out.append(float(np.median(ns)) / 1e3)
    return out[0], out[1]


def interleaved(cfg, recorded, other_cfg, other_recorded, rounds: int = 3, n: int = 9000) -> tuple[float, float, float]:
    """A variant's tick against the plain one, interleaved so that the host's drift hits both:
    (the variant's median, what it adds to the plain tick's, its p99), each the lowest of
    ``rounds`` runs of ``n`` ticks, µs."""
    from controller.runner import quiet_gc

    plain, other, p99 = [], [], []
    with quiet_gc():  # as the runners run the tick
        for _ in range(rounds):
            plain.append(time_full_tick(cfg, recorded, n)[0])
            med, q = time_full_tick(other_cfg, other_recorded, n)
            other.append(med)
            p99.append(q)
    return min(other), min(other) - min(plain), min(p99)


def time_full_tick(cfg, meas, n_min: int = N_TICKS) -> tuple[float, float]:
    """Median and p99 of `step` on the measurements of a recorded closed-loop dig."""
    from controller.loop import controller_init, step

    clock = time.perf_counter_ns
    ns: list[int] = []
    while len(ns) < n_min:
        state = controller_init(cfg)
        for mm in meas:
            t0 = clock()
            _, state, _ = step(cfg, state, mm)
            ns.append(clock() - t0)
    arr = np.array(ns) / 1e3
    return float(np.median(arr)), float(np.percentile(arr, 99))


def angles_config(cfg, meas):
    """``(config, measurements)``: ``cfg``'s machine with its joints sensed as link angles
    (rocker-mounted sensors, offsets of a degree or so, a house sensor) and ``meas`` as that
    machine sends it (what its sensors read at the strokes' joint angles, no strokes)."""
    import tomllib
    from importlib import resources

    from controller.loop import ControllerConfig

    d = tomllib.loads(resources.files("kinematics").joinpath("machines", "default.toml").read_text())
    d["angle_sensors"] = {"boom": {"offset_rad": 0.021}, "stick": {"offset_rad": -0.013},
                          "bucket": {"body": "rocker", "offset_rad": 0.35}, "house": {"offset_rad": -0.015}}
    m = K.machine_from_dict(d, "default+angles")
    nan3, no, yes = (math.nan,) * 3, (False,) * 3, (True,) * 3
    out = []
    for mm in meas:
        a = K.link_angles(m, K.joint_angles(m, mm.length_m))
        out.append(Measurement(mm.tick, mm.stamp_s, mm.cap_v, mm.rod_v, nan3, mm.cap_valid, mm.rod_valid, no,
                               link_angle_rad=(a.boom_rad, a.stick_rad, a.bucket_rad), link_angle_valid=yes,
                               house_angle_rad=a.house_rad, house_angle_valid=True))
    return ControllerConfig.build(m, cfg.control_period_s, servo=cfg.servo), out


BLOCKS = (
    # (figure name, module, function): the blocks `controller.loop.step` calls, by attribute
    ("sensing", "controller.sensing", "step"),
    ("sample", "controller.path", "sample"),
    ("advance", "controller.path", "advance"),
    ("estimator", "controller.estimator", "step"),
    ("servo", "controller.servo", "step"),
    ("residual", "controller.residuals", "step"),
    ("safety", "controller.safety", "step"),
)


def time_blocks(cfg, meas, n_runs: int = 5) -> dict[str, float]:
    """Median µs of each block of `step` on the recorded dig, timed by wrapping the functions
    the tick calls; ``block_rest_us`` is `step` itself (the pose record, mode logic, records)
    with every block replaced by a replay of its recorded outputs."""
    import importlib

    import controller.loop as loop

    mods = {name: importlib.import_module(mod) for name, mod, _ in BLOCKS}
    saved = {name: getattr(mods[name], fn) for name, _, fn in BLOCKS}
    acc: dict[str, list[int]] = {n: [] for n in saved}
    outputs: dict[str, list] = {n: [] for n in saved}
    clock = time.perf_counter_ns

    def timed(name, f):
        def call(*a, **kw):
            t0 = clock()
            r = f(*a, **kw)
            acc[name].append(clock() - t0)
            outputs[name].append(r)
            return r
        return call

    def replayed(rows):
        it = iter(rows)
        return lambda *a, **kw: next(it)

    def run(n: int) -> list[int]:
        ns = []
        for _ in range(n):
            state = loop.controller_init(cfg)
            for mm in meas:
                t0 = clock()
                _, state, _ = loop.step(cfg, state, mm)
                ns.append(clock() - t0)
        return ns

    try:
        for name, _, fn in BLOCKS:
            setattr(mods[name], fn, timed(name, saved[name]))
        run(n_runs)
        rest = []
        for k in range(n_runs):
            for name, _, fn in BLOCKS:
                # the outputs of run k, in call order
                per_run = len(outputs[name]) // n_runs
                setattr(mods[name], fn, replayed(outputs[name][k * per_run:(k + 1) * per_run]))
            rest += run(1)
    finally:
        for name, _, fn in BLOCKS:
            setattr(mods[name], fn, saved[name])
    out = {f"block_{n}_us": float(np.median(v)) / 1e3 for n, v in acc.items()}
    out["block_rest_us"] = float(np.median(rest)) / 1e3
    return out


def realtime_jitter(m: K.Machine, seconds: float) -> tuple[float, float, float, int]:
    """p99, p99.9 and max µs of the tick in a real-time loop at 1 kHz (`run_realtime`, with its
    warm-up and the garbage collector out of the loop) for ``seconds``, on the measurements of
    a 1 kHz closed-loop loam dig replayed in a cycle (the controller restarts with the
    recording); and the overruns."""
    from controller.loop import Controller, ControllerConfig, controller_init
    from controller.runner import run_realtime
    from controller.trajectory import sample
    from sim.plant import SimMachine

    cfg = ControllerConfig.build(m, DT_S)
    plant = SimMachine("loam", m, q0=sample(cfg.plan, 0.0).q_rad)
    ctl = Controller(cfg)
    rec = []
    steps = round(DT_S / plant.dt_s)
    for _ in range(round(9.0 / DT_S)):
        mm = plant.read()
        rec.append(mm)
        plant.write(ctl.step(mm))
        plant.advance(steps)

    class Replay:
        k = 0

        def read(self):
            mm = rec[self.k % len(rec)]
            self.k += 1
            return mm

        def write(self, command):
            pass

    class Cycling(Controller):
        n = 0

        def step(self, measurement):
            if self.n % len(rec) == 0:
                self.state = controller_init(self.config)
            self.n += 1
            return super().step(measurement)

    st = run_realtime(Replay(), Cycling(cfg), seconds)
    return st.latency_p99_us, st.latency_p999_us, st.latency_max_us, st.overruns


def time_can_adapter(scenario: str = "loam_mismatch") -> dict[str, float]:
    """The CAN adapter's share of a tick: `canbus.CanMachine.read` and ``write`` (medians, µs)
    over a closed-loop dig with the plant behind the digloop gateway on a virtual bus
    (`canbus.gateway.LockstepLink`; ``loam_mismatch``: the IMU frames too). Each sample's frames
    have arrived before ``read`` is timed, so the figure is the adapter's CPU time (decoding runs
    in its receive thread), not the bus's. Empty without the can extra."""
    import importlib.util

    if not all(importlib.util.find_spec(x) for x in ("can", "cantools")):
        return {}
    from canbus.codec import CORE_FRAMES
    from canbus.gateway import LockstepLink
    from digloop.experiment import run_dig

    reads: list[int] = []
    writes: list[int] = []
    opened: list[LockstepLink] = []

    class Timed(LockstepLink):
        def read(self):
            t0 = time.perf_counter_ns()
            out = super().read()
            reads.append(time.perf_counter_ns() - t0)
            return out

        def write(self, command):
            t0 = time.perf_counter_ns()
            super().write(command)
            writes.append(time.perf_counter_ns() - t0)

        def advance(self, n_steps):
            before = [self.machine.received(n) for n in CORE_FRAMES]
            super().advance(n_steps)
            deadline = time.monotonic() + 10.0
            while any(self.machine.received(n) <= b for n, b in zip(CORE_FRAMES, before)):
                if time.monotonic() > deadline:
                    raise RuntimeError("the gateway's frames did not arrive")
                time.sleep(0.0)

    def link(plant):
        opened.append(Timed(plant, f"bench-controller-{os.getpid()}-{len(opened)}"))
        return opened[-1]

    try:
        run_dig(scenario, seed=1, link=link)
    finally:
        for lk in opened:
            lk.close()
    return {"can_read_us": float(np.median(reads)) / 1e3, "can_write_us": float(np.median(writes)) / 1e3}


def main() -> None:
    import argparse

    from controller.runner import quiet_gc

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realtime-s", type=float, default=60.0, help="length of the 1 kHz real-time loop, s (default 60)")
    args = ap.parse_args()
    m = K.default_machine()
    cfg, recorded = recorded_dig(m)
    time_full_tick(cfg, recorded, 2000)  # warm-up
    with quiet_gc():  # as the runners run the tick
        full_med, full_p99 = time_full_tick(cfg, recorded)
    env_cfg = with_envelope(cfg)
    time_full_tick(env_cfg, recorded, 2000)  # warm-up
    env_med, env_added, _ = interleaved(cfg, recorded, env_cfg, recorded)  # the envelope logic's cost
    _, recorded_imu = recorded_dig(m, "loam_mismatch")
    assert all(mm.imu_valid == (True, True, True) for mm in recorded_imu)
    time_full_tick(cfg, recorded_imu, 2000)  # warm-up
    imu_med, imu_added, imu_p99 = interleaved(cfg, recorded, cfg, recorded_imu)  # what the IMUs add
    ang_cfg, recorded_ang = angles_config(cfg, recorded)
    time_full_tick(ang_cfg, recorded_ang, 2000)  # warm-up
    ang_med, ang_added, _ = interleaved(cfg, recorded, ang_cfg, recorded_ang)  # what the angles' conversion adds
    step_inside, step_backing = time_envelope_step(env_cfg)
    blocks = time_blocks(cfg, recorded)
    rt_p99, rt_p999, rt_max, rt_over = realtime_jitter(m, args.realtime_s)
    ms = stream(m, N_TICKS)
    # warm-up so that first-call costs do not land in the figures
    time_ticks(m, ms[:500], "filterpy")
    time_ticks(m, ms[:500], "scalar")
    fp_med, fp_p99, e_fp = time_ticks(m, ms, "filterpy")
    sc_med, sc_p99, e_sc = time_ticks(m, ms, "scalar")
    conv_med = time_sensing(m, ms)
    kf_us = time_kf()
    can_us = time_can_adapter()
    print(f"ticks: {N_TICKS}, machine {m.name}")
    print(f"full controller tick (loam dig replay): median {full_med:7.1f} µs, p99 {full_p99:7.1f} µs  (target 50 / 150)")
    print(f"sensing step alone:                    median {conv_med:7.1f} µs")
    print(f"sensing + estimator (filterpy backend): median {fp_med:7.1f} µs, p99 {fp_p99:7.1f} µs")
    print(f"sensing + estimator (scalar backend):   median {sc_med:7.1f} µs, p99 {sc_p99:7.1f} µs")
    print(f"filterpy KalmanFilter predict+update (dim_x=6, dim_z=3): median {kf_us:.1f} µs")
    print(f"full tick with the envelope logic:     median {env_med:7.1f} µs ({env_added:+.1f} µs); "
          f"its step alone {step_inside:.1f} µs inside the band, {step_backing:.1f} µs backing off")
    print(f"full tick with three link IMUs:        median {imu_med:7.1f} µs ({imu_added:+.1f} µs), p99 {imu_p99:7.1f} µs")
    print(f"full tick with link angles:           median {ang_med:7.1f} µs ({ang_added:+.1f} µs)")
    print(f"real-time loop at 1 kHz for {args.realtime_s:.0f} s: p99 {rt_p99:.1f} µs, p99.9 {rt_p999:.1f} µs, "
          f"max {rt_max:.1f} µs, {rt_over} overruns")
    if can_us:
        print(f"CAN adapter (loam_mismatch over the virtual bus): read {can_us['can_read_us']:.1f} µs, "
              f"write {can_us['can_write_us']:.1f} µs per tick")
    print("blocks of the full tick (median µs): " + ", ".join(f"{k[6:-3]} {v:.1f}" for k, v in blocks.items()))
    print(f"final wrench filterpy {tuple(round(v, 3) for v in e_fp.wrench)} vs scalar {tuple(round(v, 3) for v in e_sc.wrench)}")
    print(json.dumps({
        "tick_median_us": round(full_med, 2),
        "tick_p99_us": round(full_p99, 2),
        "tick_p999_us": round(rt_p999, 2),
        "tick_envelope_median_us": round(env_med, 2),
        "envelope_logic_added_us": round(env_added, 2),
        "envelope_step_inside_us": round(step_inside, 2),
        "envelope_step_backing_us": round(step_backing, 2),
        "tick_imu_median_us": round(imu_med, 2),
        "tick_imu_p99_us": round(imu_p99, 2),
        "imu_added_us": round(imu_added, 2),
        "tick_angles_median_us": round(ang_med, 2),
        "angles_added_us": round(ang_added, 2),
        "tick_max_us": round(rt_max, 2),
        "realtime_p99_us": round(rt_p99, 2),
        "realtime_overruns": rt_over,
        "realtime_s": args.realtime_s,
        "filterpy_kf_us": round(kf_us, 2),
        "sense_est_filterpy_median_us": round(fp_med, 2),
        "sense_est_filterpy_p99_us": round(fp_p99, 2),
        "sense_est_scalar_median_us": round(sc_med, 2),
        "sense_est_scalar_p99_us": round(sc_p99, 2),
        "convert_median_us": round(conv_med, 2),
        **{k: round(v, 2) for k, v in blocks.items()},
        **{k: round(v, 2) for k, v in can_us.items()},
    }))


if __name__ == "__main__":
    main()
