"""The envelope logic's pure step: its reaction to a force above, inside and below the band,
with persistence, hysteresis, rate limits and bounds; and the tick without an envelope is the
nominal plan's."""

from __future__ import annotations

import math

import numpy as np
import pytest

import envelope as E
from controller import envelope_logic as L
from conftest import texts

DT = 0.01


def _band(lo: float = 20e3, hi: float = 60e3, n: int = 10) -> E.Envelope:
    s = np.repeat((np.arange(n) + 0.5) / n, 2)
    lows = np.tile([lo, hi], n)
    return E.learn([E.run_from_samples(s, {c: lows for c in E.CHANNELS})], n)


def _cfg(**kw) -> L.EnvelopeLogicConfig:
    return L.EnvelopeLogicConfig.for_envelope(_band(), DT, 0.25, 0.25, **kw)


def _drive(cfg, forces, s=0.5, digging=True, state=None, start=(0.0, 1.0)):
    """The decisions of ``forces`` tick by tick, each tick's modifiers fed to the next (as the
    tick's state carries them); ``start`` the modifiers before the first."""
    state = L.init(cfg) if state is None else state
    depth, speed = start
    out = []
    for p in forces:
        d, state = L.step(cfg, state, s, p, digging, depth, speed)
        depth, speed = d.depth_offset_m, d.speed_scale
        out.append(d)
    return out, state


def test_inside_the_band_nothing_changes():
    cfg = _cfg()
    out, st = _drive(cfg, [40e3] * 50)
    assert all(d.depth_offset_m == 0.0 and d.speed_scale == 1.0 and d.events == () for d in out)
    assert out[0][2:4] == (20e3, 60e3) and st.side == 0 and st.ticks == 50


def test_above_the_band_raises_the_cut_and_slows_down_at_their_rates():
    cfg = _cfg(margin_frac=0.1, margin_n=5e3, persist_ticks=5, depth_rate_mps=0.1, speed_rate_per_s=0.5)
    above = 60e3 + 0.1 * 40e3 + 5e3 + 1.0  # just beyond the margin
    out, st = _drive(cfg, [above] * 20)
    # four ticks beyond the margin do nothing; the fifth starts the adjustment
    assert all(d.depth_offset_m == 0.0 for d in out[:4]) and out[3].events == ()
    assert [r.kind for r in out[4].events] == ["above"] and out[4].events[0].where == "envelope"
    assert texts(out[4].events) == ("envelope: above (P = 69.0 kN > 60.0 kN at s = 0.500)",)
    assert out[4].depth_offset_m == pytest.approx(-0.1 * DT) and out[4].speed_scale == pytest.approx(1.0 - 0.5 * DT)
    assert out[-1].depth_offset_m == pytest.approx(-0.1 * DT * 16) and st.side == 1
    assert sum(len(d.events) for d in out) == 1  # one event per adjustment


def test_an_adjustment_holds_until_the_force_is_back_inside_the_band():
    """Hysteresis: started beyond the margin, released only at the band's edge itself."""
    cfg = _cfg(persist_ticks=1)
    out, st = _drive(cfg, [80e3, 62e3, 61e3, 59e3, 40e3])
    assert [d.events[0].kind if d.events else "" for d in out] == ["above", "", "", "inside", ""]
    assert out[2].depth_offset_m < out[1].depth_offset_m < 0.0  # still raising at 61 kN (inside the margin)
    assert out[3].depth_offset_m == out[2].depth_offset_m == out[4].depth_offset_m  # held after release
    assert out[4].speed_scale > out[3].speed_scale  # the speed recovers inside the band


def test_below_the_band_deepens():
    cfg = _cfg(persist_ticks=3)
    out, _ = _drive(cfg, [1e3] * 10)
    assert [r.kind for r in out[2].events] == ["below"]
    assert out[-1].depth_offset_m == pytest.approx(0.1 * DT * 8) and out[-1].speed_scale == 1.0


def test_a_short_excursion_or_alternating_sides_do_not_start_an_adjustment():
    cfg = _cfg(persist_ticks=4)
    out, st = _drive(cfg, [90e3, 90e3, 90e3, 40e3, 90e3, 90e3, 90e3, 1e3, 1e3, 1e3, 90e3])
    assert all(d.events == () and d.depth_offset_m == 0.0 for d in out) and st.side == 0


def test_the_offset_is_bounded_either_way():
    cfg = _cfg(persist_ticks=1, depth_rate_mps=10.0)
    out, st = _drive(cfg, [200e3] * 5)
    assert out[-1].depth_offset_m == -0.25
    out, _ = _drive(cfg, [40e3, -5e3, -5e3, -5e3, -5e3, -5e3, -5e3], state=st, start=(out[-1].depth_offset_m, out[-1].speed_scale))
    assert out[-1].depth_offset_m == 0.25
    assert min(d.speed_scale for d in _drive(_cfg(persist_ticks=1, speed_rate_per_s=100.0), [200e3] * 5)[0]) == 0.5


def test_outside_the_dig_and_without_an_estimate_nothing_is_decided():
    cfg = _cfg(persist_ticks=1)
    out, st = _drive(cfg, [200e3] * 3, digging=False)
    assert all(d.events == () and math.isnan(d.lo_n) for d in out) and st == L.init(cfg)
    out, st = _drive(cfg, [math.nan] * 3)
    assert all(d.events == () and d.depth_offset_m == 0.0 for d in out) and st.ticks == 3


def test_a_sample_indexed_band_is_read_at_the_dig_tick():
    rng_s = np.repeat((np.arange(4) + 0.5) / 4, 2)
    ramp = np.repeat([10e3, 20e3, 30e3, 40e3], 2) + np.tile([0.0, 1e3], 4)
    env = E.learn([E.run_from_samples(rng_s, {c: ramp for c in E.CHANNELS}, k=np.arange(8))], 4, "sample")
    cfg = L.EnvelopeLogicConfig.for_envelope(env, DT, 0.1, 0.1)
    out, _ = _drive(cfg, [0.0] * 8, s=0.0)  # the band follows the tick count, not s
    assert out[0].lo_n == 10e3 and out[-1].hi_n == 41e3


@pytest.mark.parametrize(("kw", "field"), [
    ({"margin_frac": -0.1}, "margin_frac"), ({"persist_ticks": 0}, "persist_ticks"),
    ({"speed_scale_min": 0.0}, "speed_scale_min"), ({"depth_rate_mps": math.inf}, "depth_rate_mps"),
])
def test_config_errors_name_the_field(kw, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        _cfg(**kw)


def test_the_tick_with_an_envelope_keeps_the_nominal_plan_inside_the_band():
    """A tick whose envelope band is wide enough never adjusts: the same commands as without."""
    import kinematics as K
    from controller.loop import ControllerConfig, controller_init, step
    from controller.trajectory import sample
    from sim.plant import SimMachine

    m = K.default_machine()
    plain = ControllerConfig.build(m, 0.01)
    wide = ControllerConfig.build(m, 0.01, envelope=_band(-1e9, 1e9))
    plant = SimMachine("loam", m, q0=sample(plain.plan, 0.0).q_rad)
    a, b = controller_init(plain), controller_init(wide)
    for _ in range(300):
        meas = plant.read()
        ca, a, ia = step(plain, a, meas)
        cb, b, ib = step(wide, b, meas)
        assert ca == cb and ib.envelope_events == ()
        plant.write(ca)
        plant.advance(10)
    assert b.mode == "dig" and not math.isnan(ib.band_n[0])


def test_a_boulder_dig_with_an_envelope_finishes():
    """The fixed plan stalls at the boulder (a rock it cannot dislodge, in the drag path) until
    it times out; with an envelope of four loam digs the logic raises the cut over it, and the
    dig finishes with a fraction of the time at relief."""
    from digloop.envelopes import learn_from_digs
    from digloop.experiment import run_dig

    env = learn_from_digs("loam", runs=4, seed=2000)
    fixed = run_dig("boulder", seed=1)
    adjusted = run_dig("boulder", seed=1, envelope=env)
    assert not fixed.finished and fixed.relief_time_s > 3.0, fixed
    assert adjusted.finished and adjusted.adjustments >= 1, adjusted
    assert adjusted.relief_time_s < 0.5 * fixed.relief_time_s, (adjusted.relief_time_s, fixed.relief_time_s)
