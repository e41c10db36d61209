"""Sensor checks: each fault is flagged with its reason, healthy signals are not; never raises."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import kinematics as K
from controller.sensing import SensedSample, SensingConfig
from controller.sensing import init as sensing_init
from controller.sensing import step as convert
from controller.types import IMU_NAMES, Measurement, PressureCalibration

from conftest import examples, texts

CAL = PressureCalibration(40e6)
T3 = (True, True, True)
DT_S = 0.001
M = K.default_machine()
CFG = SensingConfig(M, control_period_s=DT_S, max_pressure_rate_pa_per_s=200e6)  # the figures below use 200 MPa/s


def stream(n, seed=0, speed_m_per_s=0.1):
    """Healthy 1 kHz measurements: rams moving at ``speed``, pressures ≈ 10/2 MPa ± 0.5 % FS."""
    rng = np.random.default_rng(seed)
    L0 = [c.length_min_m + 0.3 * c.stroke_m for c in M.cylinders]
    out = []
    for k in range(n):
        t = k * DT_S
        n6 = rng.standard_normal(6) * 200e3
        cap = tuple(CAL.to_v(10e6 + 1e6 * math.sin(2 * t) + n6[i]) for i in range(3))
        rod = tuple(CAL.to_v(2e6 + n6[3 + i]) for i in range(3))
        L = tuple(L0[i] + speed_m_per_s * t for i in range(3))
        out.append(Measurement(k, t, cap, rod, L, T3, T3, T3))
    return out


def run(ms, cfg=CFG):
    s, out = sensing_init(cfg), []
    for m in ms:
        x, s = convert(cfg, s, m)
        out.append(x)
    return out


def set_cap(m, i, v):
    cap = list(m.cap_v)
    cap[i] = v
    return replace(m, cap_v=tuple(cap))


def test_healthy_stream_has_no_reasons():
    out = run(stream(2000))
    assert all(o.reasons == () for o in out)
    o = out[-1]
    assert o.force_ok == T3 and o.length_ok == T3 and all(math.isfinite(v) for v in o.ram_force_n + o.q_rad)
    # f = n(p_cap A_cap − p_rod A_rod)
    c = M.cylinders[0]
    assert abs(o.ram_force_n[0] - (o.p_cap_pa[0] * c.cap_area_m2 - o.p_rod_pa[0] * c.rod_area_m2)) < 1e-6


def test_wire_break_and_short():
    ms = stream(20)
    ms[10] = set_cap(ms[10], 2, 0.05)
    ms[12] = set_cap(ms[12], 0, 4.95)
    out = run(ms)
    assert texts(out[10].reasons) == ("bucket.cap: wire_break (0.05 V < 0.20 V)",)
    assert out[10].force_ok == (True, True, False) and math.isnan(out[10].ram_force_n[2])
    assert texts(out[12].reasons) == ("boom.cap: short (4.95 V > 4.80 V)",)
    assert all(o.reasons == () for k, o in enumerate(out) if k not in (10, 12))


def test_spike_held_back_then_confirmed():
    ms = stream(100)
    ms[50] = set_cap(ms[50], 1, ms[50].cap_v[1] + 1.0)  # +10 MPa in 1 ms ≫ 200 MPa/s
    out = run(ms)
    assert len(out[50].reasons) == 1 and str(out[50].reasons[0]).startswith("stick.cap: jump")
    assert not out[50].cap_ok[1]
    # the next sample is back at the old level: a confirmed spike, on a valid value
    assert len(out[51].reasons) == 1 and str(out[51].reasons[0]).startswith("stick.cap: spike")
    assert out[51].cap_ok[1]
    assert all(o.reasons == () for k, o in enumerate(out) if k not in (50, 51))


def test_a_pressure_step_no_hydraulics_can_make_is_a_fault():
    """+10 MPa within 1 ms that stays: held back one sample, then reported as a ``step`` on an
    invalid value (a regression test: it used to be accepted as a genuine change). The
    channel follows the new level afterwards, so the fault is reported once."""
    ms = stream(100)
    ms = ms[:50] + [set_cap(m, 1, m.cap_v[1] + 1.0) for m in ms[50:]]
    out = run(ms)
    flagged = [k for k, o in enumerate(out) if o.reasons]
    assert flagged == [50, 51]
    assert str(out[50].reasons[0]).startswith("stick.cap: jump") and not out[50].cap_ok[1]
    assert out[51].reasons == (out[51].reasons[0],) and str(out[51].reasons[0]).startswith("stick.cap: step")
    assert not out[51].cap_ok[1] and math.isnan(out[51].ram_force_n[1])
    assert all(o.cap_ok[1] for o in out[52:])
    # the same level reached at the hydraulics' own rate (10 MPa over 100 ms ≪ 200 MPa/s) is motion
    ramp = stream(200)
    ramp = ramp[:50] + [set_cap(m, 1, m.cap_v[1] + min(1.0, (k + 1) / 100)) for k, m in enumerate(ramp[50:])]
    assert all(o.reasons == () for o in run(ramp))


#: the controller's 100 Hz at 600 MPa/s: a bound of 8 MPa over one period, 14 MPa over two
CFG_100HZ = SensingConfig(M, control_period_s=0.01, max_pressure_rate_pa_per_s=600e6)


def _stick_at(k, side, p_stick):
    """Sample ``k`` at 100 Hz, the rams still, every chamber at 10 MPa (caps) or 2 MPa (rods)
    but the stick's ``side`` (``"cap"`` or ``"rod"``) at ``p_stick``, Pa."""
    length = tuple(c.length_min_m + 0.3 * c.stroke_m for c in M.cylinders)
    cap = [CAL.to_v(10e6)] * 3
    rod = [CAL.to_v(2e6)] * 3
    (cap if side == "cap" else rod)[1] = CAL.to_v(p_stick)
    return Measurement(k, 0.01 * k, tuple(cap), tuple(rod), length, T3, T3, T3)


def test_a_step_within_twice_the_rate_bound_is_still_a_step():
    """At the controller's 100 Hz and 600 MPa/s the bound is 8 MPa over one period and 14 MPa
    over the two since the last accepted sample: a +10 MPa step that stays is nearer to the
    jumped level than to the old one, so it is a ``step``, not a ``spike`` that "came back"."""
    cfg = CFG_100HZ

    def at(k, p_stick):
        return _stick_at(k, "cap", p_stick)

    out = run([at(k, 5e6 if k < 5 else 15e6) for k in range(10)], cfg)
    assert str(out[5].reasons[0]).startswith("stick.cap: jump")
    assert str(out[6].reasons[0]).startswith("stick.cap: step") and not out[6].cap_ok[1]
    assert all(o.reasons == () for k, o in enumerate(out) if k not in (5, 6))
    # one sample at +10 MPa and back: a spike
    out = run([at(k, 15e6 if k == 5 else 5e6) for k in range(10)], cfg)
    assert str(out[6].reasons[0]).startswith("stick.cap: spike") and out[6].cap_ok[1]


def test_a_ramp_just_over_the_rate_bound_is_motion_and_a_step_holding_its_level_is_not():
    """A stick braked from full speed: its rod pressure falls 14.2 → 5.3 → 1.6 MPa in two
    periods (9 MPa, over the 8 MPa bound, then 3.7 MPa more the same way, 12.6 MPa within the
    two periods' 14 MPa): held back one sample, then accepted, no fault (stiff-clay site seed 9
    stopped on it as a ``step``). The same jump holding its level, or going on by no more than
    the noise allowance (2 MPa), or turning back part of the way, is still a step."""
    def drive(after):
        return run([_stick_at(k, "rod", 14.2e6 if k < 5 else after[min(k - 5, len(after) - 1)]) for k in range(10)],
                   CFG_100HZ)

    out = drive([5.3e6, 1.6e6])
    assert str(out[5].reasons[0]).startswith("stick.rod: jump") and not out[5].rod_ok[1]
    assert out[6].reasons == () and out[6].rod_ok[1]
    assert all(o.reasons == () for k, o in enumerate(out) if k != 5)
    for after in ([5.3e6, 5.3e6], [5.3e6, 3.4e6], [5.3e6, 7.0e6]):
        out = drive(after)
        assert str(out[6].reasons[0]).startswith("stick.rod: step") and not out[6].rod_ok[1], after


def test_a_stroke_step_faster_than_a_ram_can_move_is_a_fault():
    """A +0.1 m offset on the bucket stroke from one sample on (a slipped or re-zeroed sensor:
    no ram moves 0.1 m in 1 ms): ``jump`` then ``step``, both invalid; a regression test — it
    used to be accepted after one sample, and the servo followed the false length."""
    ms = stream(60)
    ms = ms[:30] + [replace(m, length_m=m.length_m[:2] + (m.length_m[2] + 0.1,)) for m in ms[30:]]
    out = run(ms)
    assert str(out[30].reasons[0]).startswith("bucket.length: jump") and not out[30].length_ok[2]
    assert str(out[31].reasons[0]).startswith("bucket.length: step") and not out[31].length_ok[2]
    assert math.isnan(out[31].q_rad[2]) and math.isnan(out[31].length_m[2])
    assert all(o.reasons == () for k, o in enumerate(out) if k not in (30, 31))


def test_stale_after_n_periods():
    ms = stream(20)
    ms = ms[:10] + [replace(ms[9], tick=10 + j) for j in range(6)] + ms[16:]
    out = run(ms)
    for j in range(6):
        o = out[10 + j]
        if j < CFG.stale_periods:
            assert o.reasons == () and not o.stale and o.force_ok == T3
        else:
            assert o.stale and str(o.reasons[0]).startswith("all: stale") and o.force_ok == (False, False, False)
    assert all(o.reasons == () for o in out[16:])


def test_stuck_only_while_ram_moves():
    ms = stream(200)
    held = ms[50].rod_v[0]
    ms = ms[:50] + [replace(m, rod_v=(held,) + m.rod_v[1:]) for m in ms[50:]]
    out = run(ms)
    first = next(k for k, o in enumerate(out) if o.reasons)
    assert str(out[first].reasons[0]).startswith("boom.rod: stuck")
    assert 50 + CFG.stuck_time_s / DT_S <= first <= 50 + CFG.stuck_time_s / DT_S + 2
    assert all(len(o.reasons) == 1 for o in out[first:])
    # the same hold with the rams still: not stuck until stuck_rest_time_s (a live transducer's
    # noise moves it even at rest; a stalled ram's frozen transducer is stuck all the same)
    still = stream(400, speed_m_per_s=0.0)
    still = still[:50] + [replace(m, rod_v=(held,) + m.rod_v[1:]) for m in still[50:]]
    out = run(still)
    first = next(k for k, o in enumerate(out) if o.reasons)
    assert 50 + CFG.stuck_time_s / DT_S < first and (first - 50) * DT_S == pytest.approx(CFG.stuck_rest_time_s, abs=1.5 * DT_S)
    assert texts(out[first].reasons)[0].startswith("boom.rod: stuck (") and "s > 0.200 s)" in texts(out[first].reasons)[0]
    never = SensingConfig(M, control_period_s=DT_S, stuck_rest_time_s=math.inf)
    assert all(o.reasons == () for o in run(still, never))


def test_pressure_a_chamber_cannot_hold_is_out_of_range():
    """Below vacuum or above the highest relief setting (the port relief), each by more than the
    noise allowance: out_of_range (before the signal-range limits: an offset drifting away)."""
    lo, hi = -0.1e6 - CFG.pressure_noise_pa, M.holding_pressure_pa + CFG.pressure_noise_pa
    assert CAL.v_wire_break < CAL.to_v(lo) and CAL.to_v(hi) < CAL.v_short
    wide = SensingConfig(M, control_period_s=DT_S, max_pressure_rate_pa_per_s=1e12)
    for p, ok, word in ((lo + 1e4, True, ""), (lo - 1e4, False, "below vacuum"),
                        (hi - 1e4, True, ""), (hi + 1e4, False, "above the highest relief")):
        ms = quiet(3)
        ms[1] = set_cap(ms[1], 1, CAL.to_v(p))
        ms[2] = set_cap(ms[2], 1, CAL.to_v(p) + 1e-4)
        o = run(ms, wide)[-1]
        assert o.cap_ok[1] is ok
        if not ok:
            assert [(r.where, r.kind) for r in o.reasons] == [("stick.cap", "out_of_range")] and word in o.reasons[0].detail


def test_stroke_range_and_rate():
    ms = stream(40)
    c = M.cylinders[1]
    L = list(ms[10].length_m)
    L[1] = c.length_max_m + 0.05
    ms[10] = replace(ms[10], length_m=tuple(L))
    L = list(ms[20].length_m)
    L[2] += 0.05  # 50 mm in 1 ms
    ms[20] = replace(ms[20], length_m=tuple(L))
    out = run(ms)
    assert texts(out[10].reasons) == (f"stick.length: out_of_range ({c.length_max_m + 0.05:.4f} m > {c.length_max_m + 0.02:.4f} m)",)
    assert math.isnan(out[10].q_rad[1]) and out[10].length_ok == (True, False, True)
    assert len(out[20].reasons) == 1 and str(out[20].reasons[0]).startswith("bucket.length: jump")
    assert str(out[21].reasons[0]).startswith("bucket.length: spike") and out[21].length_ok[2]
    assert all(o.reasons == () for k, o in enumerate(out) if k not in (10, 20, 21))


def test_missing_flag():
    ms = stream(5)
    ms[3] = replace(ms[3], rod_valid=(True, False, True), rod_v=(ms[3].rod_v[0], math.nan, ms[3].rod_v[2]))
    out = run(ms)
    assert texts(out[3].reasons) == ("stick.rod: missing (nan)",) and out[3].force_ok == (True, False, True)


garbage = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.none(), st.text(max_size=3), st.integers(), st.booleans())


@settings(max_examples=examples(300), deadline=None)
@given(st.lists(garbage, min_size=7, max_size=7), st.lists(st.one_of(st.booleans(), garbage), min_size=3, max_size=3))
def test_never_raises_on_garbage(vals, flags):
    m0 = stream(3)
    s = sensing_init(CFG)
    _, s = convert(CFG, s, m0[0])
    raw = Measurement(1, vals[0], tuple(vals[1:4]), (vals[4], vals[5], vals[6]), tuple(vals[4:7]), tuple(flags), T3, tuple(flags))
    bad = Measurement.checked(raw)  # the boundary: what an adapter of a real machine does
    out, s = convert(CFG, s, bad)
    assert isinstance(out, SensedSample)
    for v in out.p_cap_pa + out.p_rod_pa + out.ram_force_n + out.q_rad:
        assert isinstance(v, float)
    real = [isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in vals]
    for i in range(3):  # a value that is not a finite real number is never a valid signal
        assert out.cap_ok[i] <= real[1 + i] and out.rod_ok[i] <= real[4 + i] and out.length_ok[i] <= real[4 + i]
    out, _ = convert(CFG, s, Measurement.checked(object()))  # not even a Measurement
    assert out.force_ok == (False, False, False)


# -- exact texts, boundaries and per-cylinder conversion on a noise-free stream

L0 = tuple(c.length_min_m + 0.3 * c.stroke_m for c in M.cylinders)


def quiet(n, p_cap=(10e6, 11e6, 12e6), p_rod=(2e6, 3e6, 4e6), lengths=L0, dt=DT_S):
    """``n`` noise-free samples at rest (values exact as given), stamps k·dt."""
    cap = tuple(CAL.to_v(p) for p in p_cap)
    rod = tuple(CAL.to_v(p) for p in p_rod)
    return [Measurement(k, k * dt, cap, rod, tuple(lengths), T3, T3, T3) for k in range(n)]


def test_conversion_per_cylinder():
    """p = (v − v0)·p_fs/(v_fs − v0), f = p_cap A_cap − p_rod A_rod with each cylinder's own
    areas, and each joint angle from its own stroke (Hemami eq. 11–25)."""
    from kinematics.geometry import joint_angle_linkage

    o = run(quiet(3))[-1]
    assert o.reasons == () and o.stale is False and o.stamp_s == 2 * DT_S
    for i, c in enumerate(M.cylinders):
        assert o.p_cap_pa[i] == pytest.approx((10e6, 11e6, 12e6)[i], rel=1e-12)
        assert o.p_rod_pa[i] == pytest.approx((2e6, 3e6, 4e6)[i], rel=1e-12)
        assert o.ram_force_n[i] == pytest.approx(o.p_cap_pa[i] * c.cap_area_m2 - o.p_rod_pa[i] * c.rod_area_m2, rel=1e-12)
        assert o.q_rad[i] == joint_angle_linkage(M.linkage, i, L0[i], M.q_ref[i]) and o.length_m[i] == L0[i]
    assert o.cap_ok == o.rod_ok == o.length_ok == o.force_ok == T3


def test_signal_range_limits_are_inclusive():
    """A transducer output exactly at ``v_wire_break`` or ``v_short`` is still in range; a
    stroke exactly at the end of its tolerance band too."""
    for v in (CAL.v_wire_break, CAL.v_short):
        ms = quiet(3)
        ms[2] = set_cap(ms[2], 0, v)
        ms[1] = set_cap(ms[1], 0, v)  # reached at once: no rate check in between
        # (the noise allowance wide enough that −3 MPa and 43 MPa are pressures a chamber can hold)
        wide = SensingConfig(M, control_period_s=DT_S, max_pressure_rate_pa_per_s=1e12, pressure_noise_pa=10e6)
        assert run(ms, wide)[-1].cap_ok[0]
    c = M.cylinders[1]
    for x in (c.length_min_m - CFG.length_margin_m, c.length_max_m + CFG.length_margin_m):
        lengths = list(L0)
        lengths[1] = x
        o = run(quiet(2, lengths=lengths))[-1]
        assert "out_of_range" not in " ".join(o.reasons)


def test_reason_texts():
    """What an operator reads, for every kind (values chosen so that each printed figure
    depends on its scale factor)."""
    c = M.cylinders[0]
    ms = quiet(6)
    ms[1] = set_cap(ms[1], 2, 0.05)
    ms[2] = _with(ms[2], rod_v=(ms[2].rod_v[0], 4.95, ms[2].rod_v[2]))
    ms[3] = _with(ms[3], length_m=(c.length_min_m - 0.1234, L0[1], L0[2]))
    ms[4] = _with(ms[4], length_valid=(True, False, True), length_m=(L0[0], math.nan, L0[2]))
    ms[5] = _with(ms[5], length_m=(c.length_max_m + 0.0567, L0[1], L0[2]))
    out = run(ms)
    assert texts(out[1].reasons) == ("bucket.cap: wire_break (0.05 V < 0.20 V)",)
    assert texts(out[2].reasons) == ("stick.rod: short (4.95 V > 4.80 V)",)
    assert texts(out[3].reasons) == (f"boom.length: out_of_range ({c.length_min_m - 0.1234:.4f} m < {c.length_min_m - 0.02:.4f} m)",)
    assert texts(out[4].reasons) == ("stick.length: missing (nan)",)
    assert texts(out[5].reasons) == (f"boom.length: out_of_range ({c.length_max_m + 0.0567:.4f} m > {c.length_max_m + 0.02:.4f} m)",)
    # jumps, a spike and a step, with their figures
    ms = quiet(8)
    ms[2] = _with(ms[2], length_m=(L0[0], L0[1], L0[2] + 0.25))  # back the next sample: a spike
    ms[5] = set_cap(ms[5], 1, ms[5].cap_v[1] + 0.75)
    ms[6] = set_cap(ms[6], 1, ms[6].cap_v[1] + 0.75)
    ms[7] = set_cap(ms[7], 1, ms[7].cap_v[1] + 0.75)
    out = run(ms)
    assert texts(out[2].reasons) == ("bucket.length: jump (|ΔL| = 250.0 mm > 6.0 mm)",)
    assert texts(out[3].reasons) == (f"bucket.length: spike (returned to {L0[2]:.4f} m after a jump)",)
    assert texts(out[5].reasons) == ("stick.cap: jump (|Δp| = 7.50 MPa > 2.20 MPa)",)
    assert texts(out[6].reasons) == ("stick.cap: step (stays 7.50 MPa from 11.00 MPa > 2.40 MPa)",)
    assert out[7].reasons == ()
    ms = quiet(8, lengths=L0)
    ms = ms[:4] + [_with(m, length_m=(L0[0] + 0.125, L0[1], L0[2])) for m in ms[4:]]
    out = run(ms)
    assert texts(out[5].reasons) == (f"boom.length: step (stays 125.0 mm from {L0[0]:.4f} m > 7.0 mm)",)
    # a pressure spike
    ms = quiet(5)
    ms[2] = set_cap(ms[2], 0, ms[2].cap_v[0] - 0.5)
    out = run(ms)
    assert texts(out[3].reasons) == ("boom.cap: spike (returned to 10.00 MPa after a jump)",)


def _with(m, **kw):
    return replace(m, **kw)


def test_stuck_text_and_boundaries():
    """Bit-identical output for more than ``stuck_time_s`` while the ram moved more than
    ``stuck_motion_m``: not at exactly the limits, past them."""
    n = 120
    ms = []
    for k in range(n):
        lengths = (L0[0] + 0.05 * k * DT_S, L0[1], L0[2])  # boom ram at 50 mm/s
        cap = (CAL.to_v(10e6), CAL.to_v(11e6 + 1e3 * k), CAL.to_v(12e6 + 1e3 * k))
        rod = (CAL.to_v(2e6 + 1e3 * k), CAL.to_v(3e6 + 1e3 * k), CAL.to_v(4e6 + 1e3 * k))
        ms.append(Measurement(k, k * DT_S, cap, rod, lengths, T3, T3, T3))
    out = run(ms)
    first = next(k for k, o in enumerate(out) if o.reasons)
    # identical since t = 0: stuck once t > 50 ms and the boom moved > 2 mm (at 2.5 mm by 50 ms)
    assert first == 51
    assert texts(out[first].reasons) == ("boom.cap: stuck (1.5000 V for 0.051 s > 0.050 s while the ram moved 2.5 mm)",)
    assert not out[first].cap_ok[0]
    # the same with the ram moving only 1.9 mm in all: never stuck
    slow = [replace(m, length_m=(L0[0] + 0.0019 * k / n, L0[1], L0[2])) for k, m in enumerate(ms)]
    assert all(o.reasons == () for o in run(slow))


def test_a_repeated_stamp_holds_the_last_values():
    """A sample whose stamp did not advance carries nothing new: the pressures keep their last
    accepted values (the voltages of the repeat are not taken), the strokes their readings;
    an out-of-range voltage in a repeat is missing."""
    ms = quiet(4)
    rep = replace(set_cap(ms[2], 0, CAL.to_v(15e6)), stamp_s=ms[1].stamp_s)
    out = run([ms[0], ms[1], rep])
    assert out[2].reasons == () and out[2].p_cap_pa[0] == pytest.approx(10e6, rel=1e-12)
    bad = replace(set_cap(ms[2], 0, 0.05), stamp_s=ms[1].stamp_s)
    out = run([ms[0], ms[1], bad])
    assert texts(out[2].reasons) == ("boom.cap: missing (repeated sample)",) and not out[2].cap_ok[0]
    # a stamp that goes back is not fresh either
    back = replace(ms[2], stamp_s=0.5 * DT_S)
    assert run([ms[0], ms[1], back])[2].stale is False
    s = sensing_init(CFG)
    for m in (ms[0], ms[1], back):
        _, s = convert(CFG, s, m)
    assert s.repeats == 1 and s.stamp_s == ms[1].stamp_s


def test_rate_limit_is_inclusive():
    """A change of exactly ṗ_max·Δt + noise is accepted; a little more is a jump."""
    cfg = SensingConfig(M, control_period_s=0.25, max_pressure_rate_pa_per_s=8e6, pressure_noise_pa=2e6)
    limit = 8e6 * 0.25 + 2e6  # 4 MPa, exact in binary
    for dp, jump in ((limit, False), (limit + 0.1e6, True)):
        cap = (CAL.to_v(8e6), CAL.to_v(8e6), CAL.to_v(8e6))
        cap2 = (CAL.to_v(8e6 + dp), CAL.to_v(8e6), CAL.to_v(8e6))
        rod = (CAL.to_v(2e6),) * 3
        ms = [Measurement(0, 0.0, cap, rod, L0, T3, T3, T3), Measurement(1, 0.25, cap2, rod, L0, T3, T3, T3)]
        out = run(ms, cfg)
        assert any("jump" in str(r) for r in out[1].reasons) is jump, (dp, out[1].reasons)


def test_numpy_scalars_are_numbers():
    ms = quiet(3)
    m = ms[2]
    np_m = replace(m, stamp_s=np.float64(m.stamp_s), cap_v=tuple(np.float64(v) for v in m.cap_v), length_m=tuple(np.float64(v) for v in m.length_m))
    o = run([ms[0], ms[1], Measurement.checked(np_m)])[-1]
    assert o.reasons == () and o.force_ok == T3 and all(type(v) is float for v in o.p_cap_pa + o.length_m)


def test_config_validation_names_the_field():
    for name in ("control_period_s", "max_pressure_rate_pa_per_s", "stuck_time_s", "max_length_rate_m_per_s"):
        for bad in (0.0, -1.0, math.inf, math.nan, True, "1"):
            with pytest.raises(ValueError, match=f"^{name}: must be a finite number > 0"):
                SensingConfig(M, **{name: bad})
    for name in ("pressure_noise_pa", "stuck_motion_m", "length_margin_m", "length_noise_m"):
        for bad in (-1.0, math.inf, math.nan, True, "1"):
            with pytest.raises(ValueError, match=f"^{name}: must be a finite number ≥ 0"):
                SensingConfig(M, **{name: bad})
        SensingConfig(M, **{name: 0.0})
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(ValueError, match="^stale_periods: must be an integer ≥ 0"):
            SensingConfig(M, stale_periods=bad)
    SensingConfig(M, stale_periods=0)
    for bad in (0.0, -0.2, math.nan, -math.inf, True, "0.2", None):
        with pytest.raises(ValueError) as e:
            SensingConfig(M, stuck_rest_time_s=bad)
        assert str(e.value) == f"stuck_rest_time_s: must be a number > 0 (inf: never at rest), got {bad!r}"
    SensingConfig(M, stuck_rest_time_s=math.inf)


def test_a_stale_sample_is_wholly_invalid_and_keeps_the_memory():
    """Past ``stale_periods`` repeats every value of the sample is NaN and every flag False, and
    the channels' memory is kept as it was for when fresh samples return."""
    ms = quiet(4)
    s = sensing_init(CFG)
    for m in ms[:2]:
        _, s = convert(CFG, s, m)
    before = s
    for j in range(CFG.stale_periods + 1):
        o, s = convert(CFG, s, replace(ms[1], tick=2 + j))
    f3 = (False,) * 3
    assert o.stale is True and o.stamp_s == ms[1].stamp_s
    for field in ("p_cap_pa", "p_rod_pa", "length_m", "ram_force_n", "q_rad"):
        assert all(math.isnan(v) for v in getattr(o, field)), field
    assert (o.cap_ok, o.rod_ok, o.length_ok, o.force_ok) == (f3, f3, f3, f3)
    assert (s.cap, s.rod, s.length) == (before.cap, before.rod, before.length)
    assert s.repeats == CFG.stale_periods + 1 and s.stamp_s == before.stamp_s


def test_one_signals_fault_does_not_hide_the_next_ones():
    """Defects on the boom's and the bucket's signals in the same sample: each is reported, the
    stick's signals are valid, and a cylinder's force needs both of its pressures."""
    c0, c2 = M.cylinders[0], M.cylinders[2]
    base = quiet(3)
    cases = [
        {"length_valid": (False, True, True), "length_m": (c0.length_min_m - 0.5, L0[1], c2.length_max_m + 0.5)},
        {"length_m": (c0.length_max_m + 0.5, L0[1], c2.length_min_m - 0.5)},
        {"length_m": (L0[0] + 0.2, L0[1], L0[2] + 0.2)},  # jumps on both
    ]
    for kw in cases:
        o = run([base[0], base[1], replace(base[2], **kw)])[-1]
        names = [str(r).split(":", 1)[0] for r in o.reasons]
        assert names == ["boom.length", "bucket.length"], o.reasons
        assert o.length_ok == (False, True, False) and o.q_rad[1] == o.q_rad[1]
    # the step verdict on both, the sample after the jumps
    ms = base[:2] + [replace(m, length_m=(L0[0] + 0.2, L0[1], L0[2] + 0.2)) for m in quiet(4)[2:]]
    o = run(ms)[3]
    assert [str(r).split(": ")[1].split(" ")[0] for r in o.reasons] == ["step", "step"]
    for i in range(3):
        for field in ("cap_valid", "rod_valid"):
            flags = [True, True, True]
            flags[i] = False
            o = run([base[0], base[1], replace(base[2], **{field: tuple(flags)})])[-1]
            assert o.force_ok[i] is False and all(o.force_ok[k] for k in range(3) if k != i)
            assert math.isnan(o.ram_force_n[i])


def test_a_pressure_jump_across_zero_is_still_a_jump():
    """The bound is on |p − p_last|: a reading that jumps from below zero (a transducer's
    offset at an empty chamber) to as far above it is a jump, not a small change."""
    ms = quiet(3, p_cap=(10e6, -1.5e6, 12e6))
    ms[2] = set_cap(ms[2], 1, CAL.to_v(1.5e6))
    out = run(ms)
    assert texts(out[2].reasons) == ("stick.cap: jump (|Δp| = 3.00 MPa > 2.20 MPa)",)


def test_a_stroke_jump_across_zero_is_still_a_jump():
    """The bound is on |L − L_last|, as for pressures: with a range margin wider than the boom's
    closed length (which lets a reading below zero through, a sensor's offset), a reading that
    jumps from −0.3 m to +0.3 m is a jump, not a small change."""
    cfg = SensingConfig(M, control_period_s=DT_S, length_margin_m=M.cylinders[0].length_min_m + 1.0)
    ms = quiet(2)
    ms = [_with(m, length_m=(x, L0[1], L0[2])) for m, x in zip(ms, (-0.3, 0.3))]
    out = run(ms, cfg)
    assert kinds(out[0]) == [("boom.length", "not_assemblable")]
    assert texts(out[1].reasons) == ("boom.length: jump (|ΔL| = 600.0 mm > 6.0 mm)",)


def test_a_stroke_below_its_range_does_not_hide_the_next_cylinders():
    """An out-of-range stroke on the boom invalidates the boom only: the stick and bucket
    strokes of the same sample are still checked, converted and valid."""
    ms = quiet(2)
    low = (M.cylinders[0].length_min_m - 0.05, L0[1], L0[2])
    ms[1] = _with(ms[1], length_m=low)
    out = run(ms)
    assert [r.kind for r in out[1].reasons] == ["out_of_range"] and out[1].reasons[0].where == "boom.length"
    assert out[1].length_ok == (False, True, True) and out[1].length_m[1:] == L0[1:]


# ---------------------------------------------------------------------------------------------
# link IMUs


def with_imus(ms, seed=1, latency_s=0.002):
    """The stream with three healthy IMUs: small noisy rates, gravity-like specific force."""
    rng = np.random.default_rng(seed)
    out = []
    for m in ms:
        n = rng.standard_normal(9)
        t = m.stamp_s - latency_s
        out.append(replace(m, gyro_rad_s=tuple(0.1 + 1e-3 * n[:3]), accel_x_m_s2=tuple(1.0 + 0.01 * n[3:6]),
                           accel_y_m_s2=tuple(9.7 + 0.01 * n[6:]), imu_stamp_s=(t, t, t), imu_valid=T3))
    return out


def imu_reasons(samples):
    return [(r.where, r.kind) for s in samples for r in s.reasons if r.where.endswith(".imu")]


def test_healthy_imus_pass_and_absent_imus_say_nothing():
    ms = stream(200)
    plain = run(ms)
    assert all(not s.imu_ok[0] and s.imu_rate_rad_s[0] != s.imu_rate_rad_s[0] for s in plain)
    assert imu_reasons(plain) == []
    fitted = run(with_imus(ms))
    assert imu_reasons(fitted) == []
    assert all(s.imu_ok == T3 for s in fitted)
    assert fitted[-1].imu_stamp_s[1] == pytest.approx(ms[-1].stamp_s - 0.002)
    # the pressure and stroke checks are untouched by the IMUs
    assert [s.reasons for s in fitted] == [s.reasons for s in plain]


def test_imu_dropout_stale_stuck_and_range_are_named():
    ms = with_imus(stream(400))
    bad = list(ms)
    for k in range(100, 110):  # the stick's IMU drops out
        bad[k] = replace(bad[k], imu_valid=(True, False, True), gyro_rad_s=(bad[k].gyro_rad_s[0], math.nan, bad[k].gyro_rad_s[2]))
    for k in range(150, 400):  # the boom's stamp freezes
        bad[k] = replace(bad[k], imu_stamp_s=(bad[149].imu_stamp_s[0],) + bad[k].imu_stamp_s[1:])
    for k in range(200, 400):  # the rocker's output freezes (stamp still advancing)
        bad[k] = replace(bad[k], gyro_rad_s=bad[k].gyro_rad_s[:2] + (bad[199].gyro_rad_s[2],),
                         accel_x_m_s2=bad[k].accel_x_m_s2[:2] + (bad[199].accel_x_m_s2[2],))
    bad[300] = replace(bad[300], gyro_rad_s=(bad[300].gyro_rad_s[0], 4.0, bad[300].gyro_rad_s[2]))
    out = run(bad)
    kinds = imu_reasons(out)
    assert ("stick.imu", "missing") in kinds and kinds.count(("stick.imu", "missing")) == 10
    assert not out[105].imu_ok[1] and out[111].imu_ok[1]
    # stale after imu_stale_s (30 ms at 1 kHz ticks), stuck after stuck_time_s (50 ms)
    first_stale = next(k for k, s in enumerate(out) if any(r.where == "boom.imu" and r.kind == "stale" for r in s.reasons))
    assert 150 + 29 <= first_stale <= 150 + 31  # 30 ms after the last advance, to rounding
    first_stuck = next(k for k, s in enumerate(out) if any(r.where == "rocker.imu" and r.kind == "stuck" for r in s.reasons))
    assert 200 + 49 <= first_stuck <= 200 + 51
    assert ("stick.imu", "out_of_range") in kinds
    assert not out[300].imu_ok[1]


def test_a_gyro_or_an_accelerometer_freezing_alone_is_stuck():
    """The gyro and the accelerometer are separate elements: either one frozen while the other
    lives is ``stuck`` after ``stuck_time_s``, and named."""
    ms = with_imus(stream(300))
    for j, field, detail in ((0, "gyro_rad_s", "rate output"), (1, "accel_x_m_s2", "specific force output")):
        bad = list(ms)
        for k in range(100, 300):
            held = getattr(bad[99], field)[j]
            vals = list(getattr(bad[k], field))
            vals[j] = held
            bad[k] = replace(bad[k], **{field: tuple(vals)})
        out = run(bad)
        name = ("boom", "stick")[j] + ".imu"
        first = next(k for k, s in enumerate(out) if any(r.where == name for r in s.reasons))
        assert 100 + 49 <= first <= 100 + 51
        r = next(r for r in out[first].reasons if r.where == name)
        assert r.kind == "stuck" and r.detail.startswith(detail)
        assert not out[first].imu_ok[j] and out[first].imu_accel_x_m_s2[j] != out[first].imu_accel_x_m_s2[j]
        assert all(r.where == name for s in out for r in s.reasons)


def test_an_imu_fault_is_not_a_stop_fault():
    from controller.loop import IMU_SENSOR, PRESSURE_SENSOR, ControllerConfig, _faults
    from controller.types import Reason

    cfg = ControllerConfig.build(M)
    assert _faults((Reason("stick.imu", "missing"),), 0, cfg) == (IMU_SENSOR,)
    assert IMU_SENSOR not in cfg.safety.stop_faults
    assert _faults((Reason("stick.imu", "stale"), Reason("boom.cap", "short")), 0, cfg) == (IMU_SENSOR, PRESSURE_SENSOR)


# ---------------------------------------------------------------------------------------------
# load steps: the hydraulics moving with a pressure step


def _at100(k, p_bucket_rod, p_stick_rod=20e6, p_boom_cap=10e6):
    """100 Hz samples at rest: bucket rod pressure and two other chambers as given."""
    L = tuple(c.length_min_m + 0.3 * c.stroke_m for c in M.cylinders)
    cap = (CAL.to_v(p_boom_cap), CAL.to_v(1e6), CAL.to_v(1e6))
    rod = (CAL.to_v(1e6), CAL.to_v(p_stick_rod), CAL.to_v(p_bucket_rod))
    return Measurement(k, 0.01 * k, cap, rod, L, T3, T3, T3)


CFG100 = SensingConfig(M, control_period_s=0.01)


def test_a_step_the_other_chambers_move_with_is_a_load_step():
    """The bucket slips off a rock: its rod pressure falls 15 MPa in one 10 ms sample and stays,
    and the stick's rod pressure moves 3 MPa with it (the wrench on the bucket changed). That is
    a ``load_step``: the value is valid from the confirming sample on, and no fault. The same
    fall with the other chambers within 1 MPa is a transducer ``step`` (a fault)."""
    from controller.loop import ControllerConfig, _faults

    lost = [_at100(k, 18e6 if k < 5 else 3e6, p_stick_rod=20e6 if k < 5 else 17e6) for k in range(10)]
    out = run(lost, CFG100)
    assert str(out[5].reasons[0]).startswith("bucket.rod: jump") and not out[5].rod_ok[2]
    r = out[6].reasons
    assert [x.kind for x in r] == ["load_step"] and "another chamber moved with its jump" in str(r[0])
    assert out[6].rod_ok[2] and out[6].p_rod_pa[2] == pytest.approx(3e6, abs=2e4)
    assert _faults(r, 0, ControllerConfig.build(M)) == ()
    # corroborated in the confirming sample only (the stick's pressure follows a tick late)
    late = [_at100(k, 18e6 if k < 5 else 3e6, p_stick_rod=20e6 if k < 6 else 17e6) for k in range(10)]
    r = run(late, CFG100)[6].reasons
    assert [x.kind for x in r] == ["load_step"] and "another chamber moved 3.00 MPa with it" in str(r[0])
    # alone (the others move 1 MPa at most): a transducer's step, and a fault
    alone = [_at100(k, 18e6 if k < 5 else 3e6, p_stick_rod=20e6 if k < 5 else 19e6) for k in range(10)]
    out = run(alone, CFG100)
    assert [x.kind for x in out[6].reasons] == ["step"] and not out[6].rod_ok[2]


def test_a_step_down_from_relief_is_a_load_step_and_up_to_it_is_not():
    """A stalled bucket at its relief pressure (34 MPa of the 35 MPa working pressure) let go:
    the rod pressure falls 17 MPa and stays, alone — the relief or the load, not the transducer
    (``load_step``). The same step up from 17 MPa, alone, is a ``step``."""
    cfg = SensingConfig(M, control_period_s=0.01)
    assert cfg._relief_near_pa == pytest.approx(0.9 * M.working_pressure_pa)
    down = [_at100(k, 34e6 if k < 5 else 17e6) for k in range(10)]
    r = run(down, cfg)[6].reasons
    assert [x.kind for x in r] == ["load_step"] and "at relief" in str(r[0])
    up = [_at100(k, 17e6 if k < 5 else 34e6) for k in range(10)]
    assert [x.kind for x in run(up, cfg)[6].reasons] == ["step"]
    # 30 MPa is not at relief (90 % of 35 MPa): a lone step down from it is a fault
    below = [_at100(k, 30e6 if k < 5 else 14e6) for k in range(10)]
    assert [x.kind for x in run(below, SensingConfig(M, control_period_s=0.01))[6].reasons] == ["step"]


def test_the_same_step_on_several_transducers_is_a_fault_not_a_load_step():
    """One electrical fault on three transducers (+1.3 V on every rod side: a shared supply or
    ground) would make each corroborate the others; a step the same size in volts on another
    channel in the same sample is therefore a fault however much else moved."""
    def at(k, shift_v, p_boom_cap):
        L = tuple(c.length_min_m + 0.3 * c.stroke_m for c in M.cylinders)
        cap = (CAL.to_v(p_boom_cap), CAL.to_v(1e6), CAL.to_v(1e6))
        rod = tuple(CAL.to_v(p) + shift_v for p in (5e6, 20e6, 18e6))
        return Measurement(k, 0.01 * k, cap, rod, L, T3, T3, T3)

    # the boom cap moving 3 MPa with it, within its rate bound: still the rods' common fault
    ms = [at(k, 1.3 if k >= 5 else 0.0, 10e6 if k < 5 else 13e6) for k in range(10)]
    kinds = [(r.where, r.kind) for r in run(ms, CFG100)[6].reasons]
    assert kinds == [("boom.rod", "step"), ("stick.rod", "step"), ("bucket.rod", "step")]


def test_two_chambers_jumping_differently_are_a_load_step():
    """A rock hit loads the stick and the bucket in the same sample: the stick's rod pressure
    rises 11 MPa and the bucket's falls 17 MPa (both beyond the one-period bound, so each is a
    ``jump``), and both stay. Steps that differ are the load's (the fault campaign's clean seed
    551 on rocky ground stopped on this); steps the same in volts are one electrical fault."""
    def at(k):
        after = k >= 5
        return _at100(k, 14e6 if after else 31e6, p_stick_rod=18e6 if after else 7e6)

    out = run([at(k) for k in range(10)], CFG100)
    assert sorted(r.kind for r in out[5].reasons) == ["jump", "jump"]
    assert sorted((r.where, r.kind) for r in out[6].reasons) == [("bucket.rod", "load_step"), ("stick.rod", "load_step")]
    assert out[6].rod_ok == (True, True, True)


# -- the IMU checks' limits and records, on exact binary stamps (1/1024 s a sample)

T_IMU = 1.0 / 1024.0


def imu_config():
    """The stale and stuck limits as whole numbers of samples, exact in binary (built for each
    run: the limits the checks use are derived when a config is built)."""
    return SensingConfig(M, control_period_s=T_IMU, imu_stale_s=30 * T_IMU, stuck_time_s=50 * T_IMU)


def imu_stream(n, w=(0.1, 0.2, 0.3), fx=(1.0, 2.0, 3.0), fy=(9.0, 8.0, 7.0), valid=T3):
    """``n`` noise-free samples at rest with IMUs whose outputs change every sample by a small
    step (a live sensor's noise), stamps k·T_IMU."""
    out = []
    for k, m in enumerate(quiet(n, dt=T_IMU)):
        d = 1e-4 * k
        out.append(replace(m, imu_stamp_s=(m.stamp_s,) * 3, imu_valid=valid, gyro_rad_s=tuple(v + d for v in w),
                           accel_x_m_s2=tuple(v + d for v in fx), accel_y_m_s2=tuple(v + d for v in fy)))
    return out


def set_imu(m, i, **kw):
    """``m`` with IMU ``i``'s fields given as keywords (``gyro_rad_s=…``, ``imu_valid=…``) replaced."""
    new = {}
    for f, v in kw.items():
        vals = list(getattr(m, f))
        vals[i] = v
        new[f] = tuple(vals)
    return replace(m, **new)


def test_imu_range_limits_are_inclusive_and_either_sign_or_axis_beyond_is_named():
    """|ω| exactly at ``max_link_rate_rad_s`` and |f| exactly at ``max_specific_force_m_s2`` are in
    range, whatever the sign or the axis; beyond is ``out_of_range`` with the figure and the limit,
    the IMU out whole (rate and specific force NaN), the other IMUs untouched."""
    cases = (
        ({"gyro_rad_s": 3.0}, None), ({"gyro_rad_s": -3.0}, None),
        ({"accel_x_m_s2": 49.0, "accel_y_m_s2": 0.0}, None), ({"accel_x_m_s2": 0.0, "accel_y_m_s2": -49.0}, None),
        ({"gyro_rad_s": 3.5}, "stick.imu: out_of_range (|ω| = 3.50 rad/s > 3 rad/s)"),
        ({"gyro_rad_s": -3.25}, "stick.imu: out_of_range (|ω| = 3.25 rad/s > 3 rad/s)"),
        ({"accel_x_m_s2": 50.0, "accel_y_m_s2": 0.0}, "stick.imu: out_of_range (|f| = 50.0 m/s² > 49 m/s²)"),
        ({"accel_x_m_s2": 0.0, "accel_y_m_s2": 50.0}, "stick.imu: out_of_range (|f| = 50.0 m/s² > 49 m/s²)"),
        ({"accel_x_m_s2": -35.0, "accel_y_m_s2": 35.0}, "stick.imu: out_of_range (|f| = 49.5 m/s² > 49 m/s²)"),
    )
    for kw, text in cases:
        ms = imu_stream(4)
        ms[3] = set_imu(ms[3], 1, **kw)
        o = run(ms, imu_config())[-1]
        assert texts(o.reasons) == (() if text is None else (text,)), kw
        assert o.imu_ok == ((True, True, True) if text is None else (True, False, True)), kw
        if text is None:
            assert o.imu_rate_rad_s[1] == ms[3].gyro_rad_s[1] and o.imu_accel_x_m_s2[1] == ms[3].accel_x_m_s2[1]
        else:
            assert math.isnan(o.imu_rate_rad_s[1]) and math.isnan(o.imu_accel_x_m_s2[1]) and math.isnan(o.imu_accel_y_m_s2[1])
        assert o.imu_rate_rad_s[0] == ms[3].gyro_rad_s[0] and o.imu_accel_y_m_s2[2] == ms[3].accel_y_m_s2[2]


def test_a_rate_limit_below_one_rad_s_holds_for_positive_rates():
    """The rate limit is the configured one for small limits too (a slow machine's 0.5 rad/s)."""
    cfg = replace(imu_config(), max_link_rate_rad_s=0.5)
    for w, ok in ((0.5, True), (0.75, False), (-0.75, False)):
        ms = imu_stream(3)
        ms[2] = set_imu(ms[2], 0, gyro_rad_s=w)
        o = run(ms, cfg)[-1]
        assert o.imu_ok[0] is ok, w
        assert [r.kind for r in o.reasons] == ([] if ok else ["out_of_range"]), w


def test_imu_stale_and_stuck_limits_are_inclusive():
    """A stamp unchanged for exactly ``imu_stale_s``, or an output bit-identical for exactly
    ``stuck_time_s``, still passes; one sample more is ``stale`` / ``stuck`` (rate or specific
    force named), the IMU out whole."""
    n = 60
    cases = (
        ("stale", 30, "stamp"), ("stuck", 50, "gyro_rad_s"), ("stuck", 50, "accel_x_m_s2"),
    )
    for kind, limit, what in cases:
        ms = imu_stream(n + 1)
        if what == "stamp":  # frozen from sample 5 on
            ms = [set_imu(m, 2, imu_stamp_s=ms[5].stamp_s) if k > 5 else m for k, m in enumerate(ms)]
        else:
            ms = [set_imu(m, 2, **{what: getattr(ms[5], what)[2]}) if k > 5 else m for k, m in enumerate(ms)]
        out = run(ms, imu_config())
        said = [k for k, o in enumerate(out) if o.reasons]
        assert said and said[0] == 5 + limit + 1, (kind, what, said[:1])
        r = out[said[0]].reasons
        assert [(x.where, x.kind) for x in r] == [("rocker.imu", kind)], r
        detail = {"stamp": f"stamp {ms[5].stamp_s!r} s not advancing for 0.030 s > 0.0292969 s",
                  "gyro_rad_s": "rate output unchanged for 0.050 s > 0.0488281 s",
                  "accel_x_m_s2": "specific force output unchanged for 0.050 s > 0.0488281 s"}[what]
        assert r[0].detail == detail, r[0]
        assert out[said[0]].imu_ok == (True, True, False) and out[said[0] - 1].imu_ok == T3


def test_an_imu_check_exactly_at_its_limit_does_not_take_the_report_from_the_one_beyond():
    """The rate frozen past ``stuck_time_s`` while the stamp has been frozen exactly
    ``imu_stale_s``: stuck (the rate), not stale; the specific force frozen past it while the
    rate has been frozen exactly ``stuck_time_s``: stuck (the specific force)."""
    ms = imu_stream(60)
    g, f = ms[5].gyro_rad_s[2], ms[5].accel_x_m_s2[2]
    stale_at_limit = [set_imu(m, 2, gyro_rad_s=g, imu_stamp_s=ms[26].stamp_s if k > 26 else m.stamp_s) if k > 5 else m
                      for k, m in enumerate(ms)]
    r = run(stale_at_limit, imu_config())[56].reasons
    assert [(x.where, x.kind) for x in r] == [("rocker.imu", "stuck")] and r[0].detail.startswith("rate output"), r
    rate_at_limit = [set_imu(m, 2, accel_x_m_s2=f, gyro_rad_s=ms[6].gyro_rad_s[2] if k > 6 else m.gyro_rad_s[2])
                     if k > 5 else m for k, m in enumerate(ms)]
    r = run(rate_at_limit, imu_config())[56].reasons
    assert [(x.where, x.kind) for x in r] == [("rocker.imu", "stuck")] and r[0].detail.startswith("specific force"), r


def test_the_first_failing_imu_check_is_named_with_a_rate_or_force_at_its_limit():
    """A rate or a specific force exactly at its limit is in range, so a stale or stuck IMU
    reading it is reported as stale / stuck, not out of range."""
    for kw in ({"gyro_rad_s": 3.0}, {"gyro_rad_s": -3.0}, {"accel_x_m_s2": 49.0, "accel_y_m_s2": 0.0}):
        ms = imu_stream(40)
        ms = [set_imu(m, 0, imu_stamp_s=ms[2].stamp_s, **kw) if k > 2 else m for k, m in enumerate(ms)]
        kinds = {(r.where, r.kind) for o in run(ms, imu_config()) for r in o.reasons}
        assert kinds == {("boom.imu", "stale")}, (kw, kinds)


def test_an_imu_sample_with_any_field_missing_is_missing():
    """Flagged invalid with finite values, or flagged valid with the rate, either specific-force
    axis or the stamp not a number: ``missing`` (the rate in the detail), the IMU out whole."""
    for kw, detail in (({"imu_valid": False}, "0.1003 rad/s"), ({"gyro_rad_s": math.nan}, "nan rad/s"),
                       ({"accel_x_m_s2": math.nan}, "0.1003 rad/s"), ({"accel_y_m_s2": math.inf}, "0.1003 rad/s"),
                       ({"imu_stamp_s": math.nan}, "0.1003 rad/s")):
        ms = imu_stream(4)
        ms[3] = set_imu(ms[3], 0, **kw)
        o = run(ms, imu_config())[-1]
        assert texts(o.reasons) == (f"boom.imu: missing ({detail})",), kw
        assert o.imu_ok == (False, True, True) and math.isnan(o.imu_accel_x_m_s2[0]), kw


def test_an_imu_that_was_never_valid_says_nothing_while_the_others_are_checked():
    """Only the boom's IMU fitted (the others never valid, from the first sample): the boom's is
    checked, the stick's and rocker's say nothing and are not ok; once the boom's has been
    valid, its dropping out is ``missing``."""
    ms = imu_stream(10, valid=(True, False, False))
    ms = [set_imu(set_imu(m, 1, gyro_rad_s=math.nan), 2, imu_stamp_s=0.0) for m in ms]
    ms[8] = set_imu(ms[8], 0, imu_valid=False)
    out = run(ms, imu_config())
    assert all(o.reasons == () for o in out[:8])
    assert all(o.imu_ok == (True, False, False) for o in out[:8])
    assert texts(out[8].reasons) == (f"boom.imu: missing ({ms[8].gyro_rad_s[0]!r} rad/s)",)
    # a fitted IMU whose stamp was 0.0 is fitted all the same
    ms = imu_stream(4)
    ms = [set_imu(m, 1, imu_stamp_s=0.0) for m in ms[:2]] + [set_imu(ms[2], 1, imu_valid=False)]
    assert [(r.where, r.kind) for r in run(ms, imu_config())[-1].reasons] == [("stick.imu", "missing")]


# -- the pressure checks' limits and records

def test_pressure_range_limits_are_inclusive():
    """A pressure exactly at the lowest or the highest a chamber can hold (noise allowance
    included) is valid: allowances chosen so that the limit is a pressure the calibration gives
    exactly (−2.5 MPa at 0.25 V, 42.5 MPa at 4.75 V)."""
    for noise, v in ((2.4e6, 0.25), (4.5e6, 4.75)):
        cfg = SensingConfig(M, control_period_s=DT_S, max_pressure_rate_pa_per_s=1e12, pressure_noise_pa=noise)
        p = (v - CAL.v_zero) * CAL.full_scale_pa / (CAL.v_full - CAL.v_zero)
        assert p in cfg._p_range  # the premise: exactly at a limit
        ms = quiet(3)
        ms[2] = set_cap(ms[2], 1, v)
        o = run(ms, cfg)[-1]
        assert o.reasons == () and o.p_cap_pa[1] == p


def test_pressure_out_of_range_texts():
    """The figures of an out_of_range pressure: the reading and the limit it passed, in MPa to
    two decimals (values a part in 10⁶ past a rounding edge, so that each figure depends on its
    scale)."""
    odd = SensingConfig(M, control_period_s=DT_S, max_pressure_rate_pa_per_s=1e12, pressure_noise_pa=2.005001e6)
    cases = (
        (CFG, -2.105001e6, "stick.cap: out_of_range (-2.11 MPa below vacuum (< -2.10 MPa))"),
        (CFG, 40.105001e6, "stick.cap: out_of_range (40.11 MPa above the highest relief (> 40.00 MPa))"),
        (odd, -2.5e6, "stick.cap: out_of_range (-2.50 MPa below vacuum (< -2.11 MPa))"),
        (odd, 41e6, "stick.cap: out_of_range (41.00 MPa above the highest relief (> 40.01 MPa))"),
    )
    for cfg, p, text in cases:
        ms = quiet(3)
        ms[2] = set_cap(ms[2], 1, CAL.to_v(p))
        o = run(ms, cfg)[-1]
        assert texts(o.reasons) == (text,) and not o.cap_ok[1]


def test_a_repeated_stamp_at_the_signal_range_limits_holds_the_last_value():
    """A repeat whose output is exactly at ``v_wire_break`` or ``v_short`` is in the signal
    range: the last value is held, no reason."""
    for v in (CAL.v_wire_break, CAL.v_short):
        ms = quiet(3)
        rep = replace(set_cap(ms[2], 2, v), stamp_s=ms[1].stamp_s)
        o = run([ms[0], ms[1], rep])[-1]
        assert o.reasons == () and o.p_cap_pa[2] == pytest.approx(12e6, rel=1e-12)


# Ties, on pressures exact in binary: volts 0.5 + k/16 are k·0.625 MPa exactly, and with a
# 0.25 s period, ṗ_max 7.5 MPa/s and a 1.25 MPa allowance every bound is a whole number of
# 0.625 MPa steps (U): 5 U over one period, 8 U over two; the same-step allowance in volts is
# 2/16 V (2 U), the load-step threshold 4 U (2.5 MPa). The rams at rest, the rest-stuck check
# off (each output is held for whole periods of 0.25 s).
U = 0.625e6
CFG_EXACT = SensingConfig(M, control_period_s=0.25, max_pressure_rate_pa_per_s=7.5e6, pressure_noise_pa=2 * U,
                          load_step_pa=4 * U, stuck_rest_time_s=math.inf)


def exact(cap_u, rod_u):
    """Samples at 0.25 s from per-sample pressures in units of U: ``cap_u[k]`` = (boom, stick,
    bucket) cap pressures of sample k, ``rod_u[k]`` the rod's."""
    return [Measurement(k, 0.25 * k, tuple(0.5 + c / 16 for c in cu), tuple(0.5 + r / 16 for r in ru), L0, T3, T3, T3)
            for k, (cu, ru) in enumerate(zip(cap_u, rod_u))]


def kinds(o):
    return [(r.where, r.kind) for r in o.reasons]


def test_the_spike_bounds_are_inclusive():
    """After a jump, a sample back exactly at the two-period bound from the level before it is a
    spike, and so is one exactly midway between that level and the jumped value."""
    cap = [(16, 16, 16)] * 2
    for jumped, back in ((48, 24), (32, 24)):  # 8 U back of 32 U away; 8 U back, 8 U from 32
        o = run(exact(cap + [(16, jumped, 16), (16, back, 16)], [(3, 3, 3)] * 4), CFG_EXACT)
        assert kinds(o[2]) == [("stick.cap", "jump")]
        assert kinds(o[3]) == [("stick.cap", "spike")] and o[3].cap_ok[1]


def test_load_step_ties():
    """At the limits: another chamber moving exactly the one-period bound is within it (not a
    jump, so no common fault, and it corroborates); one moving exactly the load-step threshold
    corroborates; two jumps exactly the volts allowance apart are one electrical fault."""
    rest = [(16, 16, 16)] * 2
    rod = [(3, 3, 3)] * 2
    # the bucket's rod +7 U (a jump), the boom's cap +5 U (the bound) with it, 2 U apart
    o = run(exact(rest + [(21, 16, 16)] * 2, rod + [(3, 3, 10)] * 2), CFG_EXACT)
    assert kinds(o[2]) == [("bucket.rod", "jump")] and kinds(o[3]) == [("bucket.rod", "load_step")]
    # the stick's rod moving exactly the threshold (4 U) with the jump
    o = run(exact(rest * 2, rod + [(3, 7, 12)] * 2), CFG_EXACT)
    assert kinds(o[3]) == [("bucket.rod", "load_step")]
    assert o[3].reasons[0].detail.endswith("; another chamber moved with its jump")
    # two jumps, +9 U and +7 U: 2 U apart is the same step in volts: both faults
    o = run(exact(rest + [(23, 16, 16)] * 2, rod + [(3, 3, 12)] * 2), CFG_EXACT)
    assert kinds(o[3]) == [("boom.cap", "step"), ("bucket.rod", "step")]


def test_a_step_down_from_exactly_the_relief_threshold_is_a_load_step():
    """``_relief_near_pa`` (90 % of the working pressure, 31.5 MPa, which 3.65 V gives exactly)
    is at relief: a step down from it, alone, is a load step."""
    cfg = SensingConfig(M, control_period_s=0.01)
    p = (3.65 - CAL.v_zero) * CAL.full_scale_pa / (CAL.v_full - CAL.v_zero)
    assert p == cfg._relief_near_pa  # the premise
    def at(k, v):
        L = tuple(c.length_min_m + 0.3 * c.stroke_m for c in M.cylinders)
        return Measurement(k, 0.01 * k, (CAL.to_v(10e6), CAL.to_v(1e6), CAL.to_v(1e6)),
                           (CAL.to_v(1e6), CAL.to_v(20e6), v), L, T3, T3, T3)
    out = run([at(k, 3.65 if k < 5 else CAL.to_v(15e6)) for k in range(8)], cfg)
    assert kinds(out[6]) == [("bucket.rod", "load_step")] and "31.50 MPa, at relief" in out[6].reasons[0].detail


def _load(k, bucket_rod, boom_cap=10e6, stick_rod=20e6, dt=0.01, boom_cap_v=None):
    L = tuple(c.length_min_m + 0.3 * c.stroke_m for c in M.cylinders)
    cap = (CAL.to_v(boom_cap) if boom_cap_v is None else boom_cap_v, CAL.to_v(1e6), CAL.to_v(1e6))
    return Measurement(k, dt * k, cap, (CAL.to_v(1e6), CAL.to_v(stick_rod), CAL.to_v(bucket_rod)), L, T3, T3, T3)


def test_a_chamber_within_its_rate_bound_corroborates_even_by_the_same_volts():
    """Only a jump (beyond the one-period bound, ṗ_max·Δt + allowance, Δt the stamps' spacing)
    on another transducer can be the same electrical fault: the boom's cap moving 7.5 MPa (within
    the 8 MPa bound at 100 Hz) with the bucket rod's +9 MPa jump is the load moving; at 50 Hz
    samples (14 MPa bound) a 13.5 MPa move with a 15 MPa jump is too. Beyond the bound, the same
    steps are one fault."""
    for dt, jump, move, kind in ((0.01, 9e6, 7.5e6, "load_step"), (0.02, 15e6, 13.5e6, "load_step"),
                                 (0.01, 9.5e6, 8.5e6, "step")):
        ms = [_load(k, 3e6 if k < 5 else 3e6 + jump, boom_cap=10e6 if k < 5 else 10e6 + move, dt=dt) for k in range(8)]
        out = run(ms, CFG100)
        assert ("bucket.rod", "jump") in kinds(out[5]), (dt, kinds(out[5]))
        assert ("bucket.rod", kind) in kinds(out[6]), (dt, kinds(out[6]))


def test_a_transducer_out_of_its_signal_range_or_missing_does_not_move_with_a_step():
    """A chamber whose transducer is out of its signal range, or missing, in the jump's sample
    has no reading to corroborate with: a lone step beside it is a fault; and a missing one does
    not hide a chamber that did move with it (the stick's rod, 3 MPa)."""
    lone = [_load(k, 3e6 if k < 5 else 18e6, boom_cap_v=0.05 if k == 5 else None) for k in range(8)]
    out = run(lone, CFG100)
    assert ("boom.cap", "wire_break") in kinds(out[5]) and kinds(out[6]) == [("bucket.rod", "step")]
    moved = [_load(k, 3e6 if k < 5 else 18e6, stick_rod=20e6 if k < 5 else 17e6, boom_cap_v=math.nan if k >= 5 else None)
             for k in range(8)]
    out = run(moved, CFG100)
    assert ("bucket.rod", "load_step") in kinds(out[6]), kinds(out[6])
    # a missing chamber moved by nothing, even against a threshold of 0.5 Pa (the others exact)
    tiny = replace(CFG_EXACT, load_step_pa=0.5)
    cap = [(16, 16, 16)] * 4
    ms = exact(cap, [(3, 3, 3)] * 2 + [(3, 3, 12)] * 2)
    ms = ms[:2] + [replace(m, cap_valid=(False, True, True), cap_v=(math.nan,) + m.cap_v[1:]) for m in ms[2:]]
    assert ("bucket.rod", "step") in kinds(run(ms, tiny)[3])


def test_a_chamber_at_its_signal_range_limits_moves_with_a_step():
    """The signal range is inclusive here too: a boom cap reaching exactly ``v_short`` (43 MPa)
    or ``v_wire_break`` (−3 MPa) with a 3 MPa move corroborates the bucket rod's jump (an
    allowance wide enough that those are pressures a chamber can hold)."""
    wide = SensingConfig(M, control_period_s=0.01, max_pressure_rate_pa_per_s=1e6, pressure_noise_pa=10e6)
    for before, v in ((40e6, CAL.v_short), (0.0, CAL.v_wire_break)):
        ms = [_load(k, 3e6 if k < 5 else 25e6, boom_cap=before, boom_cap_v=v if k >= 5 else None) for k in range(8)]
        out = run(ms, wide)
        assert kinds(out[5]) == [("bucket.rod", "jump")], kinds(out[5])
        assert kinds(out[6]) == [("bucket.rod", "load_step")], kinds(out[6])


def test_the_same_step_on_every_transducer_or_nearly_the_same_is_one_fault():
    """+1.3 V on all six transducers: six steps (every other channel the same fault, none left
    to corroborate); +1.30 / 1.35 / 1.40 V on the rods (within the 0.2 V allowance of each
    other) are the same fault too."""
    def at(k, shifts_cap, shifts_rod):
        L = tuple(c.length_min_m + 0.3 * c.stroke_m for c in M.cylinders)
        cap = tuple(CAL.to_v(p) + s for p, s in zip((10e6, 5e6, 5e6), shifts_cap))
        rod = tuple(CAL.to_v(p) + s for p, s in zip((5e6, 20e6, 18e6), shifts_rod))
        return Measurement(k, 0.01 * k, cap, rod, L, T3, T3, T3)

    all6 = [at(k, (1.3,) * 3 if k >= 5 else (0.0,) * 3, (1.3,) * 3 if k >= 5 else (0.0,) * 3) for k in range(8)]
    assert [r.kind for r in run(all6, CFG100)[6].reasons] == ["step"] * 6
    near = [at(k, (0.0,) * 3, (1.30, 1.35, 1.40) if k >= 5 else (0.0,) * 3) for k in range(8)]
    assert kinds(run(near, CFG100)[6]) == [("boom.rod", "step"), ("stick.rod", "step"), ("bucket.rod", "step")]


def test_a_jump_in_a_load_steps_confirming_sample_does_not_stop_its_verdict():
    """The bucket rod's jump corroborated (the stick's rod moved 3 MPa with it); in the next
    sample, where it is confirmed a load step, the boom's cap jumps: both verdicts stand."""
    ms = [_load(k, 3e6 if k < 5 else 18e6, stick_rod=20e6 if k < 5 else 17e6, boom_cap=10e6 if k < 6 else 25e6)
          for k in range(9)]
    out = run(ms, CFG100)
    assert kinds(out[6]) == [("boom.cap", "jump"), ("bucket.rod", "load_step")]


def test_a_load_step_on_a_cap_side_sets_the_cap_pressure():
    """A load step on a cap chamber (the stick's cap falling from relief): the new level is the
    cap pressure, valid, and the rod pressure is its own."""
    def at(k):
        L = tuple(c.length_min_m + 0.3 * c.stroke_m for c in M.cylinders)
        cap = (CAL.to_v(10e6), CAL.to_v(34e6 if k < 5 else 17e6), CAL.to_v(1e6))
        return Measurement(k, 0.01 * k, cap, (CAL.to_v(1e6), CAL.to_v(2e6), CAL.to_v(1e6)), L, T3, T3, T3)

    o = run([at(k) for k in range(8)], CFG100)[6]
    assert kinds(o) == [("stick.cap", "load_step")]
    assert o.cap_ok[1] and o.p_cap_pa[1] == pytest.approx(17e6, abs=1.0) and o.p_rod_pa[1] == pytest.approx(2e6, abs=1.0)


def test_load_step_texts():
    """The load step's detail: the step's own figures, then why it is the load — the pressure
    it fell from at relief, or how far another chamber moved with it, or that one moved with the
    jump (figures a part in 10⁶ past a rounding edge, so that each depends on its scale)."""
    down = [_load(k, 34.005001e6 if k < 5 else 17e6) for k in range(8)]
    (r,) = run(down, CFG100)[6].reasons
    assert r.detail == "stays 17.01 MPa from 34.01 MPa > 14.00 MPa; from 34.01 MPa, at relief"
    late = [_load(k, 18e6 if k < 5 else 3e6, stick_rod=20e6 if k < 6 else 16.994999e6) for k in range(8)]
    (r,) = run(late, CFG100)[6].reasons
    assert r.detail == "stays 15.00 MPa from 18.00 MPa > 14.00 MPa; another chamber moved 3.01 MPa with it"
    lost = [_load(k, 18e6 if k < 5 else 3e6, stick_rod=20e6 if k < 5 else 17e6) for k in range(8)]
    (r,) = run(lost, CFG100)[6].reasons
    assert r.detail == "stays 15.00 MPa from 18.00 MPa > 14.00 MPa; another chamber moved with its jump"


def test_the_stuck_checks_motion_and_rest_limits_are_inclusive():
    """Exactly ``stuck_motion_m`` of ram travel does not make a frozen output stuck before the
    rest time; with more travel it is stuck, reported with the travel while it has been frozen
    at most ``stuck_rest_time_s`` (exactly that included), and with the rest time after (lengths
    and limits dyadic, so the travel and the hold time are exact)."""
    cfg = replace(imu_config(), stuck_motion_m=2 / 1024, stuck_rest_time_s=100 * T_IMU)
    x0 = round(L0[0] * 1024) / 1024

    def frozen(travel_at):
        ms = quiet(110, dt=T_IMU)
        return [replace(m, length_m=(x0 + travel_at(k), L0[1], L0[2])) for k, m in enumerate(ms)]

    # to exactly 2/1024 m within 20 samples, then still: stuck only after the rest time
    out = run(frozen(lambda k: min(k, 20) / 10240), cfg)
    first = next(k for k, o in enumerate(out) if o.reasons)
    assert first == 101 and out[first].reasons[0].detail == "1.5000 V for 0.099 s > 0.098 s", out[first].reasons
    # 3/1024 m: stuck after stuck_time_s, the travel reported up to the rest time inclusive
    out = run(frozen(lambda k: min(k, 30) / 10240), cfg)
    said = {k: o.reasons[0].detail for k, o in enumerate(out) if o.reasons and o.reasons[0].where == "boom.cap"}
    assert min(said) == 51
    assert said[100] == "1.5000 V for 0.098 s > 0.049 s while the ram moved 2.9 mm"
    assert said[101] == "1.5000 V for 0.099 s > 0.098 s"


def test_a_stroke_the_linkage_cannot_take_is_not_assemblable_and_alone():
    """A stroke inside the range check (a wide margin) that the boom's linkage cannot assemble
    is ``not_assemblable`` with the stroke, invalid; the stick's and bucket's strokes of the
    same sample are converted all the same."""
    cfg = SensingConfig(M, control_period_s=DT_S, length_margin_m=1.0, max_length_rate_m_per_s=1e6)
    x = M.cylinders[0].length_min_m - 0.5
    ms = quiet(2)
    ms[1] = _with(ms[1], length_m=(x, L0[1], L0[2]))
    o = run(ms, cfg)[-1]
    assert texts(o.reasons) == (f"boom.length: not_assemblable ({x:.4f} m)",)
    assert o.length_ok == (False, True, True) and math.isnan(o.q_rad[0]) and math.isnan(o.length_m[0])
    assert o.length_m[1:] == L0[1:] and all(v == v for v in o.q_rad[1:])


def test_the_stuck_check_takes_the_travel_of_a_stroke_flagged_invalid():
    """The ram's travel for the stuck check comes from the stroke reading even when the stroke
    is flagged invalid (a number all the same): a frozen pressure on a ram moving 50 mm/s is
    stuck after ``stuck_time_s``, not only after the rest time."""
    ms = stream(120)
    held = ms[10].cap_v[0]
    ms = [replace(m, cap_v=(held,) + m.cap_v[1:], length_valid=(False, True, True)) if k >= 10 else m
          for k, m in enumerate(ms)]
    ms = [replace(m, length_m=(L0[0] + 0.05 * k * DT_S,) + m.length_m[1:]) for k, m in enumerate(ms)]
    out = run(ms)
    first = next(k for k, o in enumerate(out) if any(r.kind == "stuck" for r in o.reasons))
    assert first <= 10 + CFG.stuck_time_s / DT_S + 2


def test_a_stale_stretch_keeps_the_imus_memory():
    """Past ``stale_periods`` repeats the IMUs' memory is kept as well: a fitted IMU that drops
    out after the stale stretch is missing (it is still known to be fitted)."""
    ms = imu_stream(10)
    cfg = imu_config()
    s = sensing_init(cfg)
    for m in ms[:3]:
        _, s = convert(cfg, s, m)
    before = s.imu
    for j in range(cfg.stale_periods + 2):
        o, s = convert(cfg, s, replace(ms[2], tick=3 + j))
    assert o.stale and s.imu == before
    o, _ = convert(cfg, s, set_imu(ms[3], 1, imu_valid=False))
    assert [(r.where, r.kind) for r in o.reasons] == [("stick.imu", "missing")]


@pytest.mark.parametrize("i", [0, 1, 2])
def test_each_imu_alone_is_checked_and_a_failed_one_is_out_whole(i):
    """One IMU fitted (the others never valid): it is checked on its own values and, once
    fitted, its dropout is missing; a fault on one of three IMUs (its specific force out of
    range on y, or flagged invalid, or its stamp frozen) takes that one out whole — rate and
    both specific forces NaN — and leaves the others' values as they came."""
    only = tuple(j == i for j in range(3))
    ms = imu_stream(6, valid=only)
    ms[5] = set_imu(ms[5], i, imu_valid=False)
    out = run(ms, imu_config())
    assert all(o.reasons == () and o.imu_ok == only for o in out[:5]), i
    assert out[1].imu_rate_rad_s[i] == ms[1].gyro_rad_s[i]
    assert [(r.where, r.kind) for r in out[5].reasons] == [(f"{IMU_NAMES[i]}.imu", "missing")]
    for fault, kind in (({"accel_y_m_s2": 60.0}, "out_of_range"), ({"imu_valid": False}, "missing")):
        ms = imu_stream(4)
        ms[3] = set_imu(ms[3], i, **fault)
        o = run(ms, imu_config())[-1]
        assert [(r.where, r.kind) for r in o.reasons] == [(f"{IMU_NAMES[i]}.imu", kind)], (i, fault)
        for j in range(3):
            got = (o.imu_rate_rad_s[j], o.imu_accel_x_m_s2[j], o.imu_accel_y_m_s2[j])
            if j == i:
                assert all(math.isnan(v) for v in got) and not o.imu_ok[j]
            else:
                assert got == (ms[3].gyro_rad_s[j], ms[3].accel_x_m_s2[j], ms[3].accel_y_m_s2[j]) and o.imu_ok[j]
    ms = imu_stream(40)
    ms = [set_imu(m, i, imu_stamp_s=ms[2].stamp_s) if k > 2 else m for k, m in enumerate(ms)]
    assert {(r.where, r.kind) for o in run(ms, imu_config()) for r in o.reasons} == {(f"{IMU_NAMES[i]}.imu", "stale")}


def test_stroke_jump_and_step_texts_carry_the_bound():
    """The stroke bound in the jump and step texts: L̇_max·Δt + allowance in mm to one decimal
    (an allowance of 8.949 mm puts the bounds, 9.949 and 10.949 mm, a part in 10³ from a
    rounding edge)."""
    cfg = SensingConfig(M, control_period_s=DT_S, max_pressure_rate_pa_per_s=200e6, length_noise_m=0.008949)
    ms = quiet(6)
    ms = ms[:3] + [_with(m, length_m=(L0[0] + 0.125, L0[1], L0[2])) for m in ms[3:]]
    out = run(ms, cfg)
    assert texts(out[3].reasons) == ("boom.length: jump (|ΔL| = 125.0 mm > 9.9 mm)",)
    assert texts(out[4].reasons) == (f"boom.length: step (stays 125.0 mm from {L0[0]:.4f} m > 10.9 mm)",)


def test_pressure_jump_step_and_spike_texts_carry_their_figures():
    """The pressure jump, step and spike texts: |Δp|, the bound ṗ_max·Δt + allowance and the
    value returned to, in MPa to two decimals (an allowance of 2.005001 MPa, a jump of
    7.505001 MPa and a return to 11.005001 MPa put every figure — the jump, the one-period bound
    2.205001 MPa, the two-period one 2.405001 MPa, the value — a part in 10⁶ past a rounding
    edge, so that each depends on its scale)."""
    cfg = SensingConfig(M, control_period_s=DT_S, max_pressure_rate_pa_per_s=200e6, pressure_noise_pa=2.005001e6)
    ms = quiet(6)
    ms = ms[:3] + [set_cap(m, 1, CAL.to_v(11e6 + 7.505001e6)) for m in ms[3:]]
    out = run(ms, cfg)
    assert texts(out[3].reasons) == ("stick.cap: jump (|Δp| = 7.51 MPa > 2.21 MPa)",)
    assert texts(out[4].reasons) == ("stick.cap: step (stays 7.51 MPa from 11.00 MPa > 2.41 MPa)",)
    ms = quiet(5)
    ms[3] = set_cap(ms[3], 1, CAL.to_v(11e6 + 7.505001e6))
    ms[4] = set_cap(ms[4], 1, CAL.to_v(11.005001e6))
    out = run(ms, cfg)
    assert texts(out[4].reasons) == ("stick.cap: spike (returned to 11.01 MPa after a jump)",) and out[4].cap_ok[1]


def test_the_common_fault_allowance_is_each_channels_own_in_volts():
    """Transducers of different full scales (boom 40 MPa, bucket 25 MPa): the noise allowance
    ``pressure_noise_pa`` (2 MPa) is 0.2 V on the boom's and 0.32 V on the bucket's. One
    electrical fault shifting both rod sides, by 1.30 V and 1.55 V (0.25 V apart: beyond the
    boom's allowance, within the bucket's), is one fault on two channels, not a load step;
    shifts 0.35 V apart (beyond both) are two chambers jumping differently."""
    import dataclasses

    cals = tuple(K.PressureCalibration(fs) for fs in (40e6, 40e6, 25e6))
    m = dataclasses.replace(M, cap_cal=cals, rod_cal=cals)
    cfg = SensingConfig(m, control_period_s=0.01)

    def at(k, shift_boom_v, shift_bucket_v):
        L = tuple(c.length_min_m + 0.3 * c.stroke_m for c in m.cylinders)
        cap = tuple(c.to_v(1e6) for c in cals)
        shifts = (shift_boom_v, 0.0, shift_bucket_v) if k >= 5 else (0.0, 0.0, 0.0)
        rod = tuple(c.to_v(p) + d for c, p, d in zip(cals, (5e6, 20e6, 10e6), shifts))
        return Measurement(k, 0.01 * k, cap, rod, L, T3, T3, T3)

    common = run([at(k, 1.30, 1.55) for k in range(10)], cfg)[6].reasons
    assert sorted((r.where, r.kind) for r in common) == [("boom.rod", "step"), ("bucket.rod", "step")]
    apart = run([at(k, 1.30, 1.65) for k in range(10)], cfg)[6].reasons
    assert sorted((r.where, r.kind) for r in apart) == [("boom.rod", "load_step"), ("bucket.rod", "load_step")]
