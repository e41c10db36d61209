"""The tick reproduces three recorded closed-loop runs (`tests/record_ticks.py` says which and
how to re-record): same commands, servo outputs, progress, modes and phases, setpoints, force
estimates, NIS, residuals, faults and reasons, tick by tick, from the recorded measurements.

What the replay holds, and to what
----------------------------------
The recorded measurements are fixed, so the tick runs open loop and a difference cannot grow
through the plant. What the controller promises is then:

* **discrete outputs exactly** — modes, phases, faults, every reason's text, the estimator's
  used/pseudo rows, tick counters, times, the supervisor's latch and stop flags, and values the
  tick only copies (the measured ram lengths, the positioning ramp's start). A threshold that
  decides differently is a behaviour change.
* **continuous outputs to a floating-point budget**, per quantity, as a fraction of that
  quantity's scale (the largest |value| of its column over the run: the wrench's Fx in N, its Mz
  in N·m, each valve command as a fraction of full opening). Relative to the scale, because a
  value near zero carries the absolute rounding of the larger terms it is the difference of.

Where two machines legitimately differ (measured here with `NPY_DISABLE_CPU_FEATURES`,
`OPENBLAS_CORETYPE` and glibc's `GLIBC_TUNABLES=glibc.cpu.hwcaps=…`; `.ci/run` repeats the
replay so):

* the tick's own arithmetic is on Python floats, IEEE-754 and the same everywhere; its libm
  calls (`math.cos`, `atan2`, `acos`, `exp`) may differ by one ulp between libm builds and their
  FMA dispatch. That ulp is amplified by the pose chain's conditioning (κ ≤ 1e2: ram length →
  angle → tool point, the four-bar) and summed by the servo integrators and observers over at
  most N = 2000 ticks: N·κ·ε = 2000 · 100 · 2.2e-16 ≈ 4.4e-11 → ``SCALAR_REL = 1e-10``;
* the joint observers' gains come from `controller.motion.solve_dare` (numpy's LAPACK solves)
  and the servo's from python-control, both through LAPACK, whose kernels (per CPU and BLAS build) round in other
  orders. The Riccati equation is ill-conditioned enough that the observer gains of two OpenBLAS
  kernels of this very machine differ by 7.6e-11 (3.5e5 ε: `OPENBLAS_CORETYPE=Prescott` against
  the native one), so a design is taken to agree to u = 2e-9 across machines not seen here
  (≈ 25× that). A relative change δ of the Riccati solution (elementwise, seeded) moves the
  force estimate by at most ≈ 5δ of its scale (measured: the digging-force angle's column; the
  wrench ≈ 1.2δ, the NIS ≈ 0.6δ), so
  5 · 2e-9 = 1e-8 → ``ESTIMATE_REL = 1e-8``. The estimate does not feed back into the other
  outputs here (no envelope in these runs; the supervisor reads it only through thresholds,
  which are held exactly).

Measured on one x86-64 machine against the recording (made on another): 1.6e-13 of scale at
most, everything but the estimate bit-identical; with numpy's dispatch narrowed, another
OpenBLAS kernel and glibc's libm without FMA/AVX2: 1.1e-11 (the estimate), 3.6e-15 (the rest).

A genuine change still fails: `test_a_changed_gain_fails` changes one servo gain, and then the
observers' design, by one part in 10⁶ and the replay reports it; `test_design_rounding_passes`
moves the servo gains by 4 ulps and the Riccati solution elementwise by up to 1e-10 (what
another LAPACK kernel does to it), and the replay passes.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import kinematics as K
from controller import motion
from controller.loop import ControllerConfig, controller_init, step
from controller.types import Measurement

from record_ticks import tick_record

DATA = Path(__file__).parent / "data" / "recorded_ticks.npz"
RUNS = ("positioning", "faults", "probe")
EPS = float(np.finfo(float).eps)

SCALAR_REL = 1e-10  # the tick's float path: libm's ulp × conditioning × ticks (module docstring)
ESTIMATE_REL = 1e-8  # the force estimate: LAPACK's designs × q̈'s amplification (module docstring)

#: each numeric field of `record_ticks.tick_record`: None (exact) or its budget, a fraction of its scale
BUDGET: dict[str, float | None] = {
    "cmd_tick": None, "info_tick": None, "time_s": None, "nis_dof": None, "used": None,
    "safety": None,  # latched, stopped, and two stamps copied from the measurements
    "ram_length_m": None,  # the measured lengths, as checked
    "position": None,  # the positioning ramp's start time and lengths, copied
    "valve": SCALAR_REL, "valve_servo": SCALAR_REL, "s": SCALAR_REL, "setpoint": SCALAR_REL,
    "ram_length_ref_m": SCALAR_REL, "q_rad": SCALAR_REL, "residual_mps": SCALAR_REL,
    "depth_speed": SCALAR_REL,
    "wrench": ESTIMATE_REL, "covariance": ESTIMATE_REL, "digging_force": ESTIMATE_REL,
    "nis": ESTIMATE_REL, "payload_kg": ESTIMATE_REL,
    "nis_high": None,  # a count of ticks
}


@pytest.fixture(scope="module")
def recorded() -> dict[str, dict[str, np.ndarray]]:
    with np.load(DATA, allow_pickle=False) as z:
        return {run: {k.split("/", 1)[1]: z[k] for k in z.files if k.startswith(run + "/")} for run in RUNS}


@pytest.fixture(scope="module")
def config() -> ControllerConfig:
    return ControllerConfig.build(K.default_machine(), 0.01)


def _t(a) -> tuple:
    return tuple(a.tolist())


def replay(config: ControllerConfig, r: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], list[str]]:
    """The recorded measurements of one run through the tick: the numeric fields as arrays, and
    the discrete (text) fields that differ from the recording, one line each."""
    state = controller_init(config)
    got: dict[str, list] = {}
    text_diffs: list[str] = []
    for k in range(len(r["tick"])):
        meas = Measurement(
            int(r["tick"][k]), float(r["stamp_s"][k]), _t(r["cap_v"][k]), _t(r["rod_v"][k]), _t(r["length_m"][k]),
            _t(r["cap_valid"][k]), _t(r["rod_valid"][k]), _t(r["length_valid"][k]),
        )
        cmd, state, info = step(config, state, meas)
        for key, value in tick_record(cmd, info, state).items():
            if isinstance(value, str):
                if value != str(r[key][k]):
                    text_diffs.append(f"tick {k}: {key}: {value!r}, recorded {str(r[key][k])!r}")
            else:
                got.setdefault(key, []).append(value)
    return {key: np.asarray(v, dtype=float) for key, v in got.items()}, text_diffs


def differences(got: dict[str, np.ndarray], r: dict[str, np.ndarray]) -> list[str]:
    """Each numeric field beyond its budget (`BUDGET`), one line each: the NaN pattern exactly,
    then |got − recorded| ≤ budget × (the column's largest |recorded|)."""
    out = []
    for key, a in got.items():
        e = r[key].astype(float)
        a2, e2 = a.reshape(len(a), -1), e.reshape(len(e), -1)
        nan_a, nan_e = np.isnan(a2), np.isnan(e2)
        if a2.shape != e2.shape or (nan_a != nan_e).any():
            out.append(f"{key}: NaN pattern or shape differs ({a2.shape} vs {e2.shape})")
            continue
        err = np.abs(np.where(nan_e, 0.0, a2 - e2)).max(axis=0)
        scale = np.where(nan_e, 0.0, np.abs(e2)).max(axis=0)
        rel = BUDGET[key]
        bound = np.zeros_like(scale) if rel is None else rel * scale
        if (err > bound).any():
            j = int(np.argmax(err - bound))
            what = "exact" if rel is None else f"{rel:g} of scale {scale[j]:.6g}"
            out.append(f"{key}[{j}]: max error {err[j]:.3g} beyond {bound[j]:.3g} ({what})")
    return out


@pytest.mark.parametrize("run", RUNS)
def test_the_tick_reproduces_the_recorded_run(recorded, config, run):
    r = recorded[run]
    # the recorded volts were made with the calibrations the controller reads them with
    assert tuple(r["cap_full_scale_pa"].tolist()) == tuple(c.full_scale_pa for c in config.machine.cap_cal)
    assert tuple(r["rod_full_scale_pa"].tolist()) == tuple(c.full_scale_pa for c in config.machine.rod_cal)
    got, text_diffs = replay(config, r)
    assert not text_diffs, f"{run}: {len(text_diffs)} discrete outputs differ, first: " + "\n".join(text_diffs[:5])
    assert set(got) == set(BUDGET), f"tick_record's fields and BUDGET's differ: {set(got) ^ set(BUDGET)}"
    bad = differences(got, r)
    assert not bad, f"{run}: " + "\n".join(bad)


def _perturbed_dare(rel: float, seed: int = 0):
    """`controller.motion.solve_dare` with its solution moved elementwise by a seeded relative
    amount in [−rel, rel] (symmetrically, as a covariance stays)."""
    original = motion.solve_dare
    rng = np.random.default_rng(seed)

    def solve(*args, **kwargs):
        p = original(*args, **kwargs)
        u = rng.uniform(-rel, rel, size=p.shape)
        return p * (1.0 + 0.5 * (u + u.T))

    return solve


def _servo_with_kp(config: ControllerConfig, factor: float) -> ControllerConfig:
    loops = tuple(dataclasses.replace(g, kp=g.kp * factor) for g in config.servo.loops)
    return dataclasses.replace(config, servo=dataclasses.replace(config.servo, loops=loops))


def test_design_rounding_passes(recorded, monkeypatch):
    """The servo gains moved by 4 ε and the Riccati solution by up to 1e-10 elementwise, as
    another LAPACK moves them: every run still replays."""
    monkeypatch.setattr(motion, "solve_dare", _perturbed_dare(1e-10))
    moved = _servo_with_kp(ControllerConfig.build(K.default_machine(), 0.01), 1.0 + 4 * EPS)
    for run in RUNS:
        got, text_diffs = replay(moved, recorded[run])
        assert not text_diffs, (run, text_diffs[:3])
        assert not differences(got, recorded[run]), (run, differences(got, recorded[run]))


def test_a_changed_gain_fails(recorded, config, monkeypatch):
    """One part in 10⁶ of a servo gain, or of the observers' Riccati solution, is reported by
    the replay: the budgets are far below a behaviour change."""
    r = recorded["positioning"]
    got, _ = replay(_servo_with_kp(config, 1.0 + 1e-6), r)
    assert any(line.startswith("valve") for line in differences(got, r))
    monkeypatch.setattr(motion, "solve_dare", _perturbed_dare(1e-6))
    got, _ = replay(ControllerConfig.build(K.default_machine(), 0.01), r)
    assert any(line.startswith("wrench") for line in differences(got, r))


def test_the_recording_covers_what_the_tick_decides(recorded):
    """The runs go through every mode, the dig's phases, a watchdog stop and resumption, a
    latched fault and the positioning ramp, so that a change to any of them shows."""
    modes = {str(x) for run in RUNS for x in recorded[run]["mode"]}
    phases = {str(x) for run in RUNS for x in recorded[run]["phase"]}
    reasons = "\n".join(str(x) for run in RUNS for x in recorded[run]["safety_reasons"])
    assert modes == {"position", "dig", "done"}
    assert {"position", "approach", "penetrate", "drag", "curl", "lift", "done"} <= phases, phases
    assert "safe stop: watchdog" in reasons and "safe stop (latched): fault pressure_sensor" in reasons
