"""The tick reproduces three recorded closed-loop runs (`tests/record_ticks.py` says which and
how to re-record): same commands, servo outputs, progress, modes and phases, setpoints, force
estimates, NIS, residuals, faults and reasons, tick by tick, from the recorded measurements."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import kinematics as K
from controller.loop import ControllerConfig, controller_init, step
from controller.types import Measurement

from conftest import assert_close
from record_ticks import tick_record

DATA = Path(__file__).parent / "data" / "recorded_ticks.npz"
RUNS = ("positioning", "faults", "probe")


@pytest.fixture(scope="module")
def recorded():
    with np.load(DATA, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


@pytest.fixture(scope="module")
def config() -> ControllerConfig:
    return ControllerConfig.build(K.default_machine(), 0.01)


def _t(a) -> tuple:
    return tuple(a.tolist())


@pytest.mark.parametrize("run", RUNS)
def test_the_tick_reproduces_the_recorded_run(recorded, config, run):
    r = {k.split("/", 1)[1]: v for k, v in recorded.items() if k.startswith(run + "/")}
    # the recorded volts were made with the calibrations the controller reads them with
    assert tuple(r["cap_full_scale_pa"].tolist()) == tuple(c.full_scale_pa for c in config.machine.cap_cal)
    assert tuple(r["rod_full_scale_pa"].tolist()) == tuple(c.full_scale_pa for c in config.machine.rod_cal)
    state = controller_init(config)
    got: dict[str, list] = {}
    for k in range(len(r["tick"])):
        meas = Measurement(
            int(r["tick"][k]), float(r["stamp_s"][k]), _t(r["cap_v"][k]), _t(r["rod_v"][k]), _t(r["length_m"][k]),
            _t(r["cap_valid"][k]), _t(r["rod_valid"][k]), _t(r["length_valid"][k]),
        )
        cmd, state, info = step(config, state, meas)
        for key, value in tick_record(cmd, info, state).items():
            if isinstance(value, str):
                assert value == str(r[key][k]), (run, k, key, value, str(r[key][k]))
            else:
                got.setdefault(key, []).append(value)
    for key, values in got.items():
        a, e = np.asarray(values, dtype=float), r[key].astype(float)
        nan_a, nan_e = np.isnan(a), np.isnan(e)
        assert (nan_a == nan_e).all(), (run, key, np.argwhere(nan_a != nan_e)[:3])
        assert_close(np.where(nan_a, 0.0, a), np.where(nan_e, 0.0, e), rtol=1e-12, atol=1e-12, what=f"{run}: {key}")


def test_the_recording_covers_what_the_tick_decides(recorded):
    """The runs go through every mode, the dig's phases, a watchdog stop and resumption, a
    latched fault and the positioning ramp, so that a change to any of them shows."""
    modes = {str(x) for run in RUNS for x in recorded[f"{run}/mode"]}
    phases = {str(x) for run in RUNS for x in recorded[f"{run}/phase"]}
    reasons = "\n".join(str(x) for run in RUNS for x in recorded[f"{run}/safety_reasons"])
    assert modes == {"position", "dig", "done"}
    assert {"position", "approach", "penetrate", "drag", "curl", "lift", "done"} <= phases, phases
    assert "safe stop: watchdog" in reasons and "safe stop (latched): fault pressure_sensor" in reasons
