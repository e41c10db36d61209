"""The control tick: function and class agree, replays are deterministic, bad input stops
the machine without raising."""

from __future__ import annotations

import dataclasses
import math

import pytest

import kinematics as K
from conftest import texts
from controller.loop import Controller, ControllerConfig, controller_init, step
from controller.trajectory import sample
from sim.plant import SimMachine


@pytest.fixture(scope="module")
def config() -> ControllerConfig:
    return ControllerConfig.build(K.default_machine(), 0.01)


@pytest.fixture(scope="module")
def recorded(config):
    """Measurements and commands of 4 s of a closed-loop dig in loam."""
    plant = SimMachine("loam", config.machine, q0=sample(config.plan, 0.0).q_rad)
    ctl = Controller(config)
    meas, cmds = [], []
    for _ in range(400):
        m = plant.read()
        c = ctl.step(m)
        meas.append(m)
        cmds.append(c)
        plant.write(c)
        plant.advance(plant.scenario.control_every_steps)
    return meas, cmds


def test_function_and_class_give_identical_commands(config, recorded):
    meas, cmds = recorded
    state = controller_init(config)
    for m, c in zip(meas, cmds):
        cmd, state, _ = step(config, state, m)
        assert cmd == c


def test_replay_is_deterministic(config, recorded):
    meas, cmds = recorded
    ctl = Controller(config)
    assert [ctl.step(m) for m in meas] == cmds
    assert any(any(abs(v) > 0.05 for v in c.valve) for c in cmds), "the recorded run must move the machine"


def test_garbage_measurement_stops_without_raising(config, recorded):
    meas, _ = recorded
    ctl = Controller(config)
    for m in meas[:50]:
        ctl.step(m)
    nan3 = (math.nan,) * 3
    bad = dataclasses.replace(meas[50], length_m=nan3, cap_v=nan3)
    cmd = ctl.step(bad)
    assert cmd.valve == (0.0, 0.0, 0.0)
    assert ctl.stopped
    assert ctl.info is not None and ctl.info.safety_reasons
    # latched: a healthy measurement afterwards does not restart the machine
    assert ctl.step(meas[51]).valve == (0.0, 0.0, 0.0)


def test_stale_measurements_trip_the_watchdog(config, recorded):
    """A stamp frozen after tick 49: the watchdog's own reason, on the first tick whose age
    exceeds ``watchdog_s`` (sensing holds repeated samples for as long, so it is not the NaNs
    of invalidated samples that stop the machine first)."""
    meas, _ = recorded
    ctl = Controller(config)
    for m in meas[:50]:
        ctl.step(m)
    frozen = meas[49]
    stopped_after = None
    for k in range(1, 30):
        cmd = ctl.step(dataclasses.replace(frozen, tick=frozen.tick + k))
        if ctl.info.safety_reasons:
            stopped_after = k
            break
    assert cmd.valve == (0.0, 0.0, 0.0)
    assert str(ctl.info.safety_reasons[0]).startswith("safe stop: watchdog"), ctl.info.safety_reasons
    wd = config.safety.watchdog_s / config.control_period_s
    assert wd <= stopped_after <= wd + 1, stopped_after
    assert not ctl.stopped  # the watchdog does not latch: fresh samples resume


def _set(m, field, i, value):
    v = list(getattr(m, field))
    v[i] = value
    return dataclasses.replace(m, **{field: tuple(v)})


def _shift(m, field, i, delta):
    return _set(m, field, i, getattr(m, field)[i] + delta)


# (defect from tick 60 on or at 60 only, the fault, the tick at which it is raised)
_DEFECTS = {
    "cap wire_break": (lambda m, k: _set(m, "cap_v", 0, 0.05), "pressure_sensor", 60),
    "rod short": (lambda m, k: _set(m, "rod_v", 1, 4.95), "pressure_sensor", 60),
    "cap missing": (lambda m, k: _set(m, "cap_valid", 2, False), "pressure_sensor", 60),
    "rod missing": (lambda m, k: _set(m, "rod_v", 0, math.nan), "pressure_sensor", 60),
    "length out_of_range": (lambda m, k: _shift(m, "length_m", 2, 2.0), "length_sensor", 60),
    "length missing": (lambda m, k: _set(m, "length_valid", 1, False), "length_sensor", 60),
    "length step": (lambda m, k: _shift(m, "length_m", 0, 0.1), "length_sensor", 61),
    "cap step": (lambda m, k: _shift(m, "cap_v", 1, 1.0), "pressure_sensor", 61),
    "cap spike": (lambda m, k: _shift(m, "cap_v", 1, 1.0) if k == 60 else m, "pressure_sensor", 61),
    "length spike": (lambda m, k: _shift(m, "length_m", 2, 0.1) if k == 60 else m, "length_sensor", 61),
}


@pytest.mark.parametrize("defect", list(_DEFECTS))
def test_every_sensing_check_reaches_the_supervisor(config, recorded, defect):
    """Each sensing verdict becomes its fault class on the tick it is decided (a ``jump`` holds a
    value back for one tick and is no fault by itself), and the fault latches a stop."""
    change, fault, tick = _DEFECTS[defect]
    meas, _ = recorded
    state = controller_init(config)
    seen = {}
    for k, m in enumerate(meas[:70]):
        cmd, state, info = step(config, state, change(m, k) if k >= 60 else m)
        if info.faults and not seen:
            seen = {"tick": k, "faults": info.faults, "valve": cmd.valve}
    assert seen == {"tick": tick, "faults": (fault,), "valve": (0.0, 0.0, 0.0)}
    assert state.safety.latched and state.safety.latch_reasons == (fault,)


def test_a_jump_alone_is_no_fault(config, recorded):
    """On the tick a stroke reading jumps, its value is held back (the ram length is unknown: a
    safe stop that does not latch) and it is no fault yet — the next sample decides between a
    spike and a step."""
    meas, _ = recorded
    state = controller_init(config)
    for k, m in enumerate(meas[:61]):
        _, state, info = step(config, state, _shift(m, "length_m", 2, 0.1) if k == 60 else m)
    assert any("jump" in str(r) for r in info.sensing_reasons) and info.faults == ()
    assert info.valve == (0.0, 0.0, 0.0) and not state.safety.latched


def _chatter(m, k, start=100):
    """+0.6 V (6 MPa) on the stick's cap transducer on every other tick from ``start``: each
    change is under the 8 MPa a-tick rate bound, in range, not stuck."""
    return _shift(m, "cap_v", 1, 0.6) if k >= start and (k - start) % 2 == 0 else m


def test_divergence_fault_after_nis_ticks_in_a_row(config, recorded):
    """The chatter passes every per-signal check; the innovation is inconsistent with its
    covariance every tick, and the ``nis_ticks``-th tick in a row latches
    ``estimator_diverged`` — not one tick earlier, and a shorter chatter never does."""
    meas, _ = recorded
    n = config.nis_ticks
    state = controller_init(config)
    trip = None
    for k, m in enumerate(meas[: 100 + n + 5]):
        _, state, info = step(config, state, _chatter(m, k))
        assert not info.sensing_reasons
        if info.faults and trip is None:
            trip = (k, info.faults)
    assert trip == (100 + n - 1, ("estimator_diverged",))
    state = controller_init(config)
    for k, m in enumerate(meas[: 100 + n + 5]):
        _, state, info = step(config, state, _chatter(m, k) if k < 100 + n - 2 else m)
    assert not state.safety.latched and state.nis_high == 0


def test_a_safe_stop_commits_no_progress(config, recorded):
    """While the supervisor stops the machine (the watchdog here: not latched) the plan's mode,
    progress, setpoint and the servo loops' memory stay as they were; fresh samples resume the
    path from there."""
    meas, _ = recorded
    state = controller_init(config)
    for m in meas[:300]:
        _, state, _ = step(config, state, m)
    assert state.path.mode == "dig" and state.path.s > 0.0
    frozen = meas[299]
    held = []
    for k in range(1, 15):
        _, state, info = step(config, state, dataclasses.replace(frozen, tick=frozen.tick + k))
        if info.safety_reasons:
            held.append((state.path, state.servo))
    assert len(held) >= 5 and len(set(held)) == 1
    s_stop = state.path.s
    for m in meas[300:320]:
        _, state, _ = step(config, state, m)
    assert state.path.s > s_stop and not state.safety.stopped


def test_a_latched_stop_holds_the_plan_with_healthy_measurements_after(config, recorded):
    meas, _ = recorded
    state = controller_init(config)
    for m in meas[:300]:
        _, state, _ = step(config, state, m)
    _, state, _ = step(config, state, _set(meas[300], "cap_v", 0, 0.05))
    s_stop, sp_stop = state.path.s, state.path.setpoint
    for m in meas[301:330]:
        cmd, state, _ = step(config, state, m)
        assert cmd.valve == (0.0, 0.0, 0.0)
    assert state.safety.latched and state.path.s == s_stop and state.path.setpoint == sp_stop


def test_a_jump_does_not_hide_another_signals_fault(config, recorded):
    """A jump on one signal and a wire break on another in the same tick: the wire break is a
    fault, whatever order the reasons come in."""
    meas, _ = recorded
    state = controller_init(config)
    for k, m in enumerate(meas[:61]):
        if k == 60:
            m = _set(_shift(m, "length_m", 0, 0.1), "rod_v", 2, 0.05)
        _, state, info = step(config, state, m)
    kinds = [str(r).split(": ", 1)[1].split(" ", 1)[0] for r in info.sensing_reasons]
    assert kinds.index("jump") < kinds.index("wire_break")
    assert info.faults == ("pressure_sensor",)


def test_depth_offset_and_speed_scale_carry_from_tick_to_tick(config, recorded):
    """The plan's adjustments (set by the envelope logic) stay in the state and shape the
    setpoint: a deeper offset moves the drag's setpoint down by it, a slower scale slows the
    progress."""
    meas, _ = recorded
    base = controller_init(config)
    for m in meas[:250]:
        _, base, _ = step(config, base, m)
    assert base.path.mode == "dig"
    deeper = base._replace(depth_offset_m=0.05, speed_scale=0.5)
    _, s1, i1 = step(config, deeper, meas[250])
    _, s0, i0 = step(config, base, meas[250])
    assert (s1.depth_offset_m, s1.speed_scale) == (0.05, 0.5)
    assert s1.path.s - base.path.s == pytest.approx(0.5 * (s0.path.s - base.path.s), rel=0.05)
    assert i0.phase == i1.phase == "drag"
    assert i1.setpoint.y_m == pytest.approx(i0.setpoint.y_m - 0.05, abs=2e-3)


def test_an_unreachable_setpoint_holds_the_last_one(config, recorded):
    """A depth offset that takes the path out of reach: the setpoint is the last valid one,
    flagged, and the servo is not sent chasing an unreachable pose."""
    meas, _ = recorded
    state = controller_init(config)
    for m in meas[:250]:
        _, state, _ = step(config, state, m)
    last = state.path.setpoint
    _, state, info = step(config, state._replace(depth_offset_m=50.0), meas[250])
    assert not info.setpoint.ik_ok
    assert (info.setpoint.x_m, info.setpoint.y_m, info.setpoint.ram_length_m) == (last.x_m, last.y_m, last.ram_length_m)


@pytest.mark.parametrize("joint", [0, 1, 2])
def test_each_rams_lag_holds_the_path(config, recorded, joint):
    """Any one ram lagging its setpoint by ``lag_stop_m`` stops the path's progress; by half-way
    between ``lag_slow_m`` and ``lag_stop_m`` it halves the progress rate."""
    meas, _ = recorded
    state = controller_init(config)
    for m in meas[:250]:
        _, state, _ = step(config, state, m)
    assert state.path.mode == "dig"
    sp = state.path.setpoint
    lengths = list(meas[250].length_m)

    def lagging(by):
        # the last setpoint where the rams are, but one of them ``by`` ahead of it
        ref = list(lengths)
        ref[joint] += by
        return state._replace(path=state.path._replace(setpoint=sp._replace(ram_length_m=tuple(ref))))

    _, on_track, _ = step(config, lagging(0.0), meas[250])
    assert on_track.path.s > state.path.s

    _, held, _ = step(config, lagging(config.lag_stop_m + 1e-3), meas[250])
    assert held.path.s == state.path.s
    half = 0.5 * (config.lag_slow_m + config.lag_stop_m)
    _, slow, _ = step(config, lagging(-half), meas[250])
    assert slow.path.s - state.path.s == pytest.approx(0.5 * (on_track.path.s - state.path.s), rel=0.02)


def test_the_fences_see_the_tool_where_it_is(config, recorded):
    """The supervisor gets the tool point of the tick's pose: with a near wall in front of it the
    e-fence reason names the tool's x."""
    import dataclasses as dc

    from kinematics.geometry import fk_jac

    meas, _ = recorded
    cfg = dc.replace(config, safety=dc.replace(config.safety, wall_x_min_m=20.0, wall_x_max_m=30.0))
    state = controller_init(cfg)
    seen = 0
    for m in meas[:300]:
        _, state, info = step(cfg, state, m)
        walls = [r for r in info.safety_reasons if "e-fence wall" in str(r)]
        if walls:
            x = fk_jac(cfg.machine.linkage, *info.q_rad)[0]
            assert all(f"x = {x:.3f} m, wall 20.000 m" in str(r) for r in walls), (walls, x)
            seen += 1
    assert seen > 10


def test_a_stroke_drift_is_a_length_sensor_fault(config, recorded):
    """The valve-velocity residual's verdict reaches the supervisor: the bucket stroke drifting
    at 30 mm/s from tick 150 (replayed measurements, the controller's own commands) latches a
    ``length_sensor`` stop with the residual's reason."""
    meas, _ = recorded
    state = controller_init(config)
    trip = None
    for k, m in enumerate(meas[:300]):
        if k >= 150:
            m = _shift(m, "length_m", 2, 0.03 * (k - 150) * config.control_period_s)
        _, state, info = step(config, state, m)
        if info.faults and trip is None:
            trip = (k, info.faults, [r for r in info.sensing_reasons if "drift" in str(r)])
    assert trip is not None and trip[1] == ("length_sensor",) and trip[2], trip
    assert texts(state.safety.latch_reasons) == ("length_sensor",)


def test_a_stop_reports_the_phase_it_held(config, recorded):
    """A safe stop while positioning reports the positioning phase, in the dig the dig's phase
    it stopped in, and after the end "done"."""
    meas, _ = recorded
    nan3 = (math.nan,) * 3
    state = controller_init(config)
    _, _, info = step(config, state, dataclasses.replace(meas[0], length_m=nan3))
    assert state.path.mode == "position" and info.safety_reasons and info.phase == "position" and info.mode == "position"
    for m in meas[:250]:
        _, state, info = step(config, state, m)
    _, _, stopped = step(config, state, dataclasses.replace(meas[250], length_m=nan3))
    assert stopped.safety_reasons and stopped.phase == state.path.setpoint.phase == info.phase
    done = state._replace(path=state.path._replace(mode="done", s=1.0))
    _, _, fin = step(config, done, dataclasses.replace(meas[250], length_m=nan3))
    assert fin.safety_reasons and fin.mode == "done" and fin.phase == "done"


@pytest.mark.parametrize("block", ["sensing", "estimator", "servo", "residuals", "safety"])
def test_an_exception_inside_a_block_propagates(config, recorded, block, monkeypatch):
    """Nothing in the tick catches everything: a bug inside any block (here an injected
    RuntimeError) raises out of `step` instead of turning into a quiet degradation."""
    import importlib

    mod = importlib.import_module(f"controller.{block}")

    def broken(*args, **kwargs):
        raise RuntimeError(f"injected into {block}")

    monkeypatch.setattr(mod, "step", broken)
    meas, _ = recorded
    with pytest.raises(RuntimeError, match=f"injected into {block}"):
        step(config, controller_init(config), meas[0])


def test_an_exception_inside_the_kinematics_propagates(config, recorded, monkeypatch):
    """The estimator's measurement rows used to sit in a try that made any error predict-only;
    now an error there (injected into the rows) propagates."""
    import controller.estimator as est

    def broken(*args, **kwargs):
        raise ZeroDivisionError("injected")

    monkeypatch.setattr(est, "_rows", broken)
    meas, _ = recorded
    with pytest.raises(ZeroDivisionError):
        step(config, controller_init(config), meas[0])


def test_the_default_plan_is_kept_per_machine_and_fields():
    """`ControllerConfig.build` keeps the plan it builds: the same machine and plan fields give
    the very plan object, equal to a fresh `DigPlan.for_machine`; another field, another plan."""
    from controller.trajectory import DigPlan

    m = K.default_machine()
    a = ControllerConfig.build(m, 0.01, depth_m=0.25).plan
    b = ControllerConfig.build(K.default_machine(), 0.01, depth_m=0.25).plan
    assert a is b and a == DigPlan.for_machine(m, depth_m=0.25)
    c = ControllerConfig.build(m, 0.01, depth_m=0.2).plan
    assert c.depth_m == 0.2 and c != a
