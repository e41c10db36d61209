"""Record the controller's tick on three closed-loop runs: ``tests/data/recorded_ticks.npz``.

    python tests/record_ticks.py

`tests/test_recorded_ticks.py` replays the recorded measurements through `controller.loop.step`
and checks that every command, setpoint, estimate, residual and reason comes out as recorded.
It is the net under a refactoring of the tick (behaviour stays, the code changes): re-record
only for a deliberate change of behaviour, and say so in the commit.

The runs (default machine, 100 Hz, the shipped scenarios' seeds unless named):

* ``positioning``: loam, the machine starting curled in (tool at x = 5.8 m, y = 1.5 m) so that
  positioning ramps all three rams, then the whole dig, and 30 ticks after it is done;
* ``faults``: loam seed 108 — every signal frozen for 1 s from 4 s (the watchdog stops the
  machine, the plan waits, the dig resumes), a one-tick +10 MPa spike on the stick's cap
  transducer at 6.5 s (a latched ``pressure_sensor`` stop), and 30 ticks after the latch;
* ``probe``: the probe scenario (soil off, known wrenches on a machine holding still), 6 s.

Stored as plain arrays, one per field of `measurement_record` and `tick_record` (no pickle; the
reasons as unicode arrays, joined with ``"\\n"``).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np

import kinematics as K
from controller.loop import Controller, ControllerConfig
from controller.trajectory import sample
from sim.plant import SimMachine
from sim.scenario import load_scenario
from sim.sensors import Fault

PERIOD_S = 0.01
AFTER_TICKS = 30
OUT = Path(__file__).parent / "data" / "recorded_ticks.npz"


def _runs(m: K.Machine, cfg: ControllerConfig):
    loam = load_scenario("loam")
    faults = (
        Fault(kind="stale", start_s=4.0, duration_s=1.0, signal="all"),
        Fault(kind="spike", start_s=6.5 - 0.005, duration_s=0.01, signal="cap", cylinder="stick", magnitude=1.0),
    )
    yield "positioning", loam, K.inverse(m, 5.8, 1.5, -1.6), 2000
    yield "faults", dataclasses.replace(loam, seed=108, faults=faults), sample(cfg.plan, 0.0).q_rad, 2000
    yield "probe", load_scenario("probe"), None, 600


_NAN5 = (float("nan"),) * 5


def measurement_record(meas) -> dict:
    """The recorded fields of one `Measurement` (calibrations apart: constant per run)."""
    return {
        "tick": meas.tick, "stamp_s": meas.stamp_s, "cap_v": meas.cap_v, "rod_v": meas.rod_v,
        "length_m": meas.length_m, "cap_valid": meas.cap_valid, "rod_valid": meas.rod_valid,
        "length_valid": meas.length_valid,
    }


def tick_record(cmd, info, state) -> dict:
    """What a tick decided, as plain numbers and strings: the command, the tick's record and the
    parts of the state the next tick starts from (the test compares these)."""
    sp, est = info.setpoint, info.estimate
    return {
        "cmd_tick": cmd.tick, "valve": cmd.valve, "info_tick": info.tick, "time_s": info.time_s,
        "mode": info.mode, "phase": info.phase, "s": info.s,
        "setpoint": _NAN5 if sp is None else (sp.x_m, sp.y_m, sp.phi_rad, sp.tangent_rad, sp.path_speed_mps),
        "ram_length_ref_m": info.ram_length_ref_m, "ram_length_m": info.ram_length_m, "q_rad": info.q_rad,
        "wrench": est.wrench, "covariance": sum(est.covariance, ()), "digging_force": (est.digging_force_n, est.digging_angle_rad),
        "nis": est.nis, "nis_dof": est.nis_dof, "used": est.used, "pseudo": " ".join(est.pseudo), "payload_kg": est.payload_kg,
        "valve_servo": info.valve_servo, "residual_mps": info.residual_mps,
        "faults": "\n".join(info.faults), "safety_reasons": "\n".join(map(str, info.safety_reasons)),
        "sensing_reasons": "\n".join(map(str, info.sensing_reasons)),
        "position": (state.path.position_t_s, *state.path.position_from_m), "nis_high": state.nis_high,
        "safety": (state.safety.latched, state.safety.stopped, state.safety.last_stamp_s, state.safety.fresh_at_s),
        "latch_reasons": "\n".join(state.safety.latch_reasons), "depth_speed": (state.depth_offset_m, state.speed_scale),
    }


def record(m: K.Machine, cfg: ControllerConfig, scenario, q0, max_ticks: int) -> dict[str, np.ndarray]:
    plant = SimMachine(scenario, m, q0=q0)
    steps = round(PERIOD_S / plant.dt_s)
    ctl = Controller(cfg)
    rows: dict[str, list] = {}
    cal = None
    after = None
    for _ in range(max_ticks):
        meas = plant.read()
        this_cal = (tuple(c.full_scale_pa for c in plant.sensors.cap_cal), tuple(c.full_scale_pa for c in plant.sensors.rod_cal))
        cal = cal or this_cal
        assert cal == this_cal, "the calibrations are constant over a run"
        cmd = ctl.step(meas)
        for k, v in {**measurement_record(meas), **tick_record(cmd, ctl.info, ctl.state)}.items():
            rows.setdefault(k, []).append(v)
        plant.write(cmd)
        plant.advance(steps)
        if after is None and (ctl.done or ctl.stopped):
            after = AFTER_TICKS
        elif after is not None:
            after -= 1
            if after == 0:
                break
    out = {k: np.asarray(v) for k, v in rows.items()}
    out["cap_full_scale_pa"], out["rod_full_scale_pa"] = (np.asarray(c) for c in cal)
    return out


def main() -> int:
    m = K.default_machine()
    cfg = ControllerConfig.build(m, PERIOD_S)
    arrays = {}
    for name, sc, q0, n in _runs(m, cfg):
        for k, v in record(m, cfg, sc, q0, n).items():
            arrays[f"{name}/{k}"] = v
        modes = set(arrays[f"{name}/mode"].tolist())
        print(f"{name}: {len(arrays[f'{name}/tick'])} ticks, modes {sorted(modes)}", file=sys.stderr)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    tmp = OUT.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    tmp.replace(OUT)
    print(f"wrote {OUT} ({OUT.stat().st_size / 1e3:.0f} kB)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
