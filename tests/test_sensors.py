"""Tests of the sensor models and fault injection (sim/sensors.py)."""

import math

import numpy as np
import pytest

from controller.types import PressureCalibration
from sim.sensors import Fault, SensorModel, SensorSettings

DT_S = 0.001
FS_PA = 40e6
LSB_V = 5.0 / 4096
LSB_PA = LSB_V * FS_PA / 4.0  # one ADC step in pascal with the 0.5–4.5 V calibration
QUIET = SensorSettings(noise_frac=0.0, offset_frac=0.0, length_noise_m=0.0)
LENGTHS_M = (2.1, 1.9, 1.4)


def _pressures(t_s):
    """Slowly varying true pressures, Pa: cap and rod of boom, stick, bucket (all ≥ 2 MPa)."""
    s = math.sin(2.0 * math.pi * t_s)
    return (12e6 + 5e6 * s, 9e6 - 4e6 * s, 20e6 + 6e6 * s), (3e6 + 1e6 * s, 6e6, 4e6 - 2e6 * s)


def _run(model, n, *, dt_s=DT_S, pressures=_pressures, lengths=lambda t: LENGTHS_M):
    out = []
    for tick in range(n):
        t_s = tick * dt_s
        cap, rod = pressures(t_s)
        out.append(model.sample(tick, t_s, cap, rod, lengths(t_s)))
    return out


def _channels(m):
    """The 9 delivered values: cap 0–2, rod 3–5, length 6–8."""
    return m.cap_v + m.rod_v + m.length_m


def _valid(m):
    return m.cap_valid + m.rod_valid + m.length_valid


def _in_window(tick, fault, dt_s=DT_S):
    t_s = tick * dt_s
    return fault.start_s - 1e-9 <= t_s < fault.start_s + max(fault.duration_s, dt_s) - 1e-9


def _faulty_and_reference(fault, n=300, settings=SensorSettings(), seed=11):
    faulty = _run(SensorModel(settings, [fault], seed=seed), n)
    reference = _run(SensorModel(settings, [], seed=seed), n)
    return faulty, reference


def _assert_untouched_outside(fault, faulty, reference):
    for tick, (m, r) in enumerate(zip(faulty, reference)):
        if not _in_window(tick, fault):
            assert m == r, f"tick {tick} changed outside the fault window"


# ------------------------------------------------------------------------------ healthy path


@pytest.mark.parametrize("p_pa", [0.0, 1.234e6, 13.3e6, 35e6, FS_PA])
def test_quiet_reading_reproduces_true_pressure(p_pa):
    model = SensorModel(QUIET, seed=0)
    cap = (p_pa, 0.5 * p_pa, 0.25 * p_pa)
    rod = (0.1 * p_pa, 0.9 * p_pa, p_pa)
    for tick in range(20):
        m = model.sample(tick, tick * DT_S, cap, rod, LENGTHS_M)
    for got, want in zip(m.cap_pa(model.cap_cal) + m.rod_pa(model.rod_cal), cap + rod):
        assert abs(got - want) <= LSB_PA
    for got, want in zip(m.length_m, LENGTHS_M):
        assert abs(got - want) <= 0.1e-3
    assert m.cap_valid == m.rod_valid == m.length_valid == (True, True, True)
    assert m.stamp_s == 19 * DT_S and m.tick == 19


def test_calibrations_follow_the_settings_and_stay_out_of_the_message():
    model = SensorModel(SensorSettings(full_scale_pa=(40e6, 35e6, 25e6)), seed=0)
    a, b = _run(model, 2)
    assert not hasattr(a, "cap_cal") and not hasattr(a, "rod_cal")
    assert [c.full_scale_pa for c in model.cap_cal] == [40e6, 35e6, 25e6]
    assert [c.full_scale_pa for c in model.rod_cal] == [40e6, 35e6, 25e6]


def test_noise_std_matches_setting():
    settings = SensorSettings(offset_frac=0.0, lag_s=0.0)
    model = SensorModel(settings, seed=3)
    cap, rod = (15e6, 20e6, 5e6), (5e6, 10e6, 25e6)
    ms = [model.sample(k, k * DT_S, cap, rod, LENGTHS_M) for k in range(10_000)]
    pa = np.array([m.cap_pa(model.cap_cal) + m.rod_pa(model.rod_cal) for m in ms])
    std_pa = pa.std(axis=0, ddof=1)
    np.testing.assert_allclose(std_pa, 0.005 * FS_PA, rtol=0.10)
    np.testing.assert_allclose(pa.mean(axis=0), cap + rod, atol=4 * 0.005 * FS_PA / 100)
    lengths = np.array([m.length_m for m in ms])
    np.testing.assert_allclose(lengths.std(axis=0, ddof=1), 0.2e-3, rtol=0.10)


def test_offsets_bounded_fixed_and_seeded():
    settings = SensorSettings(noise_frac=0.0, length_noise_m=0.0)
    model = SensorModel(settings, seed=5)
    cap_off, rod_off = model.offsets_pa
    offsets = cap_off + rod_off
    assert all(abs(b) <= 0.005 * FS_PA for b in offsets)
    assert len(set(offsets)) == 6  # independent draws
    cap, rod = (15e6, 20e6, 5e6), (5e6, 10e6, 25e6)
    for k in range(5):
        m = model.sample(k, k * DT_S, cap, rod, LENGTHS_M)
        for got, want, b in zip(m.cap_pa(model.cap_cal) + m.rod_pa(model.rod_cal), cap + rod, offsets):
            assert abs(got - (want + b)) <= LSB_PA
    assert SensorModel(settings, seed=5).offsets_pa == model.offsets_pa
    assert SensorModel(settings, seed=6).offsets_pa != model.offsets_pa


@pytest.mark.parametrize("dt_s", [1e-3, 1e-4])
def test_lag_reaches_63_percent_after_tau(dt_s):
    # The true pressure is 0 up to one sample before t_step and 20 MPa from t_step on; the
    # sensor cannot know when in between it jumped, so τ after t_step the reading lies between
    # the responses to a step at t_step and at t_step − Δt.
    tau_s = QUIET.lag_s
    model = SensorModel(QUIET, seed=0)
    step_pa, t_step_s = 20e6, 0.01
    rises = []
    for tick in range(round(0.03 / dt_s)):
        t_s = tick * dt_s
        p = step_pa if t_s >= t_step_s - 1e-12 else 0.0
        m = model.sample(tick, t_s, (p, 0.0, 0.0), (0.0, 0.0, 0.0), LENGTHS_M)
        if t_s >= t_step_s - 1e-12:
            rises.append((t_s - t_step_s, m.cap_pa(model.cap_cal)[0] / step_pa))
    tol = LSB_PA / step_pa
    first_above = next(t for t, frac in rises if frac >= 1.0 - math.exp(-1.0) - tol)
    assert first_above == pytest.approx(tau_s, abs=dt_s + 1e-12)
    at_tau = min(rises, key=lambda r: abs(r[0] - tau_s))[1]
    assert 1.0 - math.exp(-1.0) - tol <= at_tau <= 1.0 - math.exp(-(tau_s + dt_s) / tau_s) + tol
    assert rises[0][1] < 0.63  # the step is not passed through at once
    assert rises[-1][1] == pytest.approx(1.0, abs=tol)


def test_lag_tracks_a_ramp_with_delay_tau():
    # τ ẏ = p − y with p = r·t: after the transient y = r·(t − τ)
    model = SensorModel(QUIET, seed=0)
    rate_pa_s = 5e8  # reaches 24.5 MPa, inside the full scale
    for tick in range(50):
        t_s = tick * DT_S
        m = model.sample(tick, t_s, (rate_pa_s * t_s, 0.0, 0.0), (0.0,) * 3, LENGTHS_M)
    t_s = 49 * DT_S
    assert m.cap_pa(model.cap_cal)[0] == pytest.approx(rate_pa_s * (t_s - QUIET.lag_s), abs=LSB_PA)


def test_no_lag_when_tau_zero():
    settings = SensorSettings(noise_frac=0.0, offset_frac=0.0, lag_s=0.0)
    model = SensorModel(settings, seed=0)
    model.sample(0, 0.0, (0.0,) * 3, (0.0,) * 3, LENGTHS_M)
    m = model.sample(1, DT_S, (20e6,) * 3, (0.0,) * 3, LENGTHS_M)
    assert m.cap_pa(model.cap_cal)[0] == pytest.approx(20e6, abs=LSB_PA)


def test_quantisation_step_is_5v_over_4096():
    settings = SensorSettings(noise_frac=0.0, offset_frac=0.0, lag_s=0.0, length_noise_m=0.0)
    assert settings.lsb_v == LSB_V
    model = SensorModel(settings, seed=0)
    volts = []
    for k in range(4000):
        p = FS_PA * k / 4000.0 * 0.05  # sweeps about 164 ADC codes
        volts.append(model.sample(k, k * DT_S, (p, 0, 0), (0, 0, 0), LENGTHS_M).cap_v[0])
    codes = np.array(volts) / LSB_V
    np.testing.assert_allclose(codes, np.round(codes), atol=1e-9)
    steps = np.diff(np.unique(np.round(codes)))
    assert steps.min() == 1.0 and steps.max() == 1.0  # every code visited: step is one LSB


def test_length_quantised_to_resolution():
    settings = SensorSettings(noise_frac=0.0, offset_frac=0.0, length_noise_m=0.0)
    model = SensorModel(settings, seed=0)
    m = model.sample(0, 0.0, (0.0,) * 3, (0.0,) * 3, (2.12346, 1.00004, 1.99996))
    assert m.length_m == pytest.approx((2.1235, 1.0, 2.0), abs=1e-12)


def test_volts_clipped_to_supply():
    model = SensorModel(QUIET, seed=0)
    m = model.sample(0, 0.0, (80e6, -20e6, 1e12), (-1e12, 0.0, 40e6), LENGTHS_M)
    assert m.cap_v == (4095 * LSB_V, 0.0, 4095 * LSB_V)
    assert m.rod_v[0] == 0.0
    assert all(0.0 <= v <= 5.0 for v in m.cap_v + m.rod_v)


def test_nan_input_gives_invalid_sample():
    model = SensorModel(QUIET, seed=0)
    m = model.sample(0, 0.0, (math.nan, 1e6, 1e6), (1e6,) * 3, (2.0, math.nan, 2.0))
    assert math.isnan(m.cap_v[0]) and m.cap_valid == (False, True, True)
    assert math.isnan(m.length_m[1]) and m.length_valid == (True, False, True)


def test_same_seed_identical_different_seed_different():
    a = _run(SensorModel(SensorSettings(), seed=42), 500)
    b = _run(SensorModel(SensorSettings(), seed=42), 500)
    c = _run(SensorModel(SensorSettings(), seed=43), 500)
    assert a == b
    assert all(_channels(x) != _channels(y) for x, y in zip(a, c))


def test_noise_continues_across_blocks():
    # 9 draws per sample, 4608 per block: sample 512 starts a fresh block
    ms = _run(SensorModel(SensorSettings(offset_frac=0.0, lag_s=0.0), seed=1), 1100,
              pressures=lambda t: ((10e6,) * 3, (10e6,) * 3))
    values = [m.cap_v for m in ms]
    assert len(set(values)) > 1000  # no block repeated


# ------------------------------------------------------------------------------------ faults


def test_dropout():
    fault = Fault(kind="dropout", signal="cap", cylinder="stick", start_s=0.1, duration_s=0.05)
    faulty, reference = _faulty_and_reference(fault)
    inside = 0
    for tick, (m, r) in enumerate(zip(faulty, reference)):
        if _in_window(tick, fault):
            inside += 1
            assert math.isnan(m.cap_v[1]) and m.cap_valid == (True, False, True)
            others = [x for i, x in enumerate(_channels(m)) if i != 1]
            assert others == [x for i, x in enumerate(_channels(r)) if i != 1]
            assert m.stamp_s == r.stamp_s
    assert inside == 50
    _assert_untouched_outside(fault, faulty, reference)


def test_dropout_all_signals_all_cylinders():
    fault = Fault(kind="dropout", start_s=0.01, duration_s=0.01)
    faulty, reference = _faulty_and_reference(fault, n=40)
    for tick, m in enumerate(faulty):
        if _in_window(tick, fault):
            assert all(math.isnan(x) for x in _channels(m))
            assert not any(_valid(m))
    _assert_untouched_outside(fault, faulty, reference)


def test_stuck_holds_value_at_fault_start():
    fault = Fault(kind="stuck", signal="rod", cylinder="boom", start_s=0.1, duration_s=0.1)
    faulty, reference = _faulty_and_reference(fault)
    first = round(fault.start_s / DT_S)
    held = {m.rod_v[0] for tick, m in enumerate(faulty) if _in_window(tick, fault)}
    assert held == {reference[first].rod_v[0]}
    ref_inside = {r.rod_v[0] for tick, r in enumerate(reference) if _in_window(tick, fault)}
    assert len(ref_inside) > 10  # the healthy signal moves, so "constant" means something
    assert all(m.rod_valid == (True, True, True) for m in faulty)
    _assert_untouched_outside(fault, faulty, reference)


@pytest.mark.parametrize(("signal", "value", "tol"), [("cap", 3.0, LSB_V / 2),
                                                     ("length", 1.75, 0.05e-3)])
def test_stuck_at_given_value(signal, value, tol):
    fault = Fault(kind="stuck", signal=signal, cylinder=2, start_s=0.05, duration_s=0.02,
                  value=value)
    faulty, reference = _faulty_and_reference(fault, n=100)
    for tick, m in enumerate(faulty):
        if _in_window(tick, fault):
            got = m.cap_v[2] if signal == "cap" else m.length_m[2]
            assert got == pytest.approx(value, abs=tol)
    _assert_untouched_outside(fault, faulty, reference)


@pytest.mark.parametrize("kind", ["wire_break", "short"])
def test_wire_break_and_short_leave_signal_range(kind):
    fault = Fault(kind=kind, signal="cap", cylinder="boom", start_s=0.1, duration_s=0.1)
    faulty, reference = _faulty_and_reference(fault)
    cal = PressureCalibration(FS_PA)
    for tick, (m, r) in enumerate(zip(faulty, reference)):
        if _in_window(tick, fault):
            if kind == "wire_break":
                assert m.cap_v[0] < 0.2
            else:
                assert m.cap_v[0] > 4.8
            assert not cal.in_range(m.cap_v[0])
            assert m.cap_valid == (True, True, True)  # the acquisition does not know
            assert _channels(m)[1:] == _channels(r)[1:]
        else:
            assert cal.in_range(m.cap_v[0])
    _assert_untouched_outside(fault, faulty, reference)


def test_wire_break_all_hits_both_pressures_not_length():
    fault = Fault(kind="wire_break", cylinder="bucket", start_s=0.0, duration_s=0.01)
    faulty, reference = _faulty_and_reference(fault, n=20)
    for tick, (m, r) in enumerate(zip(faulty, reference)):
        if _in_window(tick, fault):
            assert m.cap_v[2] < 0.2 and m.rod_v[2] < 0.2
            assert m.length_m == r.length_m
    _assert_untouched_outside(fault, faulty, reference)


def test_spike_adds_magnitude():
    settings = SensorSettings(noise_frac=0.0, offset_frac=0.0)
    fault = Fault(kind="spike", signal="rod", cylinder="stick", start_s=0.1, duration_s=0.005,
                  magnitude=1.2)
    faulty, reference = _faulty_and_reference(fault, settings=settings)
    hits = 0
    for tick, (m, r) in enumerate(zip(faulty, reference)):
        if _in_window(tick, fault):
            hits += 1
            assert m.rod_v[1] - r.rod_v[1] == pytest.approx(1.2, abs=LSB_V)
    assert hits == 5
    _assert_untouched_outside(fault, faulty, reference)


def test_spike_shorter_than_a_sample_hits_exactly_one():
    fault = Fault(kind="spike", signal="cap", cylinder="boom", start_s=0.1, duration_s=1e-5,
                  magnitude=-0.8)
    faulty, reference = _faulty_and_reference(fault)
    changed = [tick for tick, (m, r) in enumerate(zip(faulty, reference)) if m != r]
    assert changed == [100]
    assert faulty[100].cap_v[0] - reference[100].cap_v[0] == pytest.approx(-0.8, abs=LSB_V)


def test_drift_grows_linearly():
    fault = Fault(kind="drift", signal="cap", cylinder="bucket", start_s=0.05, duration_s=0.2,
                  magnitude=5.0)  # V/s
    faulty, reference = _faulty_and_reference(fault)
    t_s, diff_v = [], []
    for tick, (m, r) in enumerate(zip(faulty, reference)):
        if _in_window(tick, fault):
            t_s.append(tick * DT_S)
            diff_v.append(m.cap_v[2] - r.cap_v[2])
    want = 5.0 * (np.array(t_s) - fault.start_s)
    np.testing.assert_allclose(diff_v, want, atol=LSB_V * 1.01)
    slope, _ = np.polyfit(t_s, diff_v, 1)
    assert slope == pytest.approx(5.0, rel=1e-3)
    assert diff_v[-1] > 0.9  # it really grew
    _assert_untouched_outside(fault, faulty, reference)


def test_length_drift():
    fault = Fault(kind="drift", signal="length", cylinder="boom", start_s=0.1, magnitude=-0.05)
    faulty, reference = _faulty_and_reference(fault)
    for tick, (m, r) in enumerate(zip(faulty, reference)):
        want = -0.05 * (tick * DT_S - 0.1) if _in_window(tick, fault) else 0.0
        assert m.length_m[0] - r.length_m[0] == pytest.approx(want, abs=0.1e-3 * 1.01)
        assert m.length_m[1:] == r.length_m[1:]
    _assert_untouched_outside(fault, faulty, reference)


def test_stale_freezes_stamp_and_repeats_previous_sample():
    fault = Fault(kind="stale", start_s=0.1, duration_s=0.03)
    faulty, reference = _faulty_and_reference(fault)
    before = faulty[99]
    assert before == reference[99]
    inside = 0
    for tick, (m, r) in enumerate(zip(faulty, reference)):
        assert m.tick == tick
        if _in_window(tick, fault):
            inside += 1
            assert m.stamp_s == before.stamp_s
            assert _channels(m) == _channels(before) and _valid(m) == _valid(before)
        else:
            assert m.stamp_s == tick * DT_S
    assert inside == 30
    _assert_untouched_outside(fault, faulty, reference)


def test_dropout_wins_over_stuck():
    faults = [Fault(kind="dropout", signal="cap", cylinder=0, start_s=0.02, duration_s=0.01),
              Fault(kind="stuck", signal="cap", cylinder=0, start_s=0.0, duration_s=0.05)]
    ms = _run(SensorModel(SensorSettings(), faults, seed=1), 60)
    assert all(math.isnan(m.cap_v[0]) for m in ms[20:30])
    assert len({m.cap_v[0] for m in ms[:20] + ms[30:50]}) == 1


def test_faults_do_not_change_healthy_noise():
    faults = [Fault(kind="short", signal="rod", cylinder=1, start_s=0.0),
              Fault(kind="wire_break", signal="cap", cylinder=2, start_s=0.0)]
    faulty = _run(SensorModel(SensorSettings(), faults, seed=9), 200)
    reference = _run(SensorModel(SensorSettings(), [], seed=9), 200)
    for m, r in zip(faulty, reference):
        keep = [0, 1, 3, 5, 6, 7, 8]
        assert [_channels(m)[i] for i in keep] == [_channels(r)[i] for i in keep]


# -------------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"kind": "melt", "start_s": 0.0}, "kind"),
        ({"kind": "dropout", "start_s": 0.0, "signal": "flow"}, "signal"),
        ({"kind": "dropout", "start_s": 0.0, "cylinder": "arm"}, "cylinder"),
        ({"kind": "dropout", "start_s": 0.0, "cylinder": 3}, "cylinder"),
        ({"kind": "dropout", "start_s": 0.0, "cylinder": True}, "cylinder"),
        ({"kind": "dropout", "start_s": -1.0}, "start_s"),
        ({"kind": "dropout", "start_s": math.inf}, "start_s"),
        ({"kind": "dropout", "start_s": 0.0, "duration_s": 0.0}, "duration_s"),
        ({"kind": "dropout", "start_s": 0.0, "duration_s": math.nan}, "duration_s"),
        ({"kind": "dropout", "start_s": 0.0, "value": 1.0}, "value"),
        ({"kind": "stuck", "start_s": 0.0, "value": 1.0}, "value"),  # signal "all"
        ({"kind": "stuck", "start_s": 0.0, "signal": "cap", "value": math.nan}, "value"),
        ({"kind": "spike", "start_s": 0.0, "signal": "cap"}, "magnitude"),
        ({"kind": "spike", "start_s": 0.0, "magnitude": 1.0}, "magnitude"),  # signal "all"
        ({"kind": "drift", "start_s": 0.0, "signal": "rod", "magnitude": 0.0}, "magnitude"),
        ({"kind": "short", "start_s": 0.0, "magnitude": 1.0}, "magnitude"),
        ({"kind": "wire_break", "start_s": 0.0, "signal": "length"}, "signal"),
        ({"kind": "stale", "start_s": 0.0, "signal": "cap"}, "signal"),
        ({"kind": "stale", "start_s": 0.0, "cylinder": "boom"}, "cylinder"),
    ],
)
def test_fault_validation_names_field(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        Fault(**kwargs)


def test_fault_cylinder_name_stored_as_index():
    assert Fault(kind="dropout", start_s=0.0, cylinder="bucket").cylinder == 2
    assert Fault(kind="dropout", start_s=0.0, cylinder="bucket").channels() == (2, 5, 8)
    assert Fault(kind="short", start_s=0.0).channels() == (0, 1, 2, 3, 4, 5)
    assert Fault(kind="stale", start_s=0.0).channels() == ()


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"full_scale_pa": (40e6, 40e6)}, "full_scale_pa"),
        ({"full_scale_pa": (40e6, 0.0, 40e6)}, r"full_scale_pa\[1\]"),
        ({"noise_frac": -1.0}, "noise_frac"),
        ({"offset_frac": math.nan}, "offset_frac"),
        ({"adc_bits": 12.0}, "adc_bits"),
        ({"adc_bits": 0}, "adc_bits"),
        ({"supply_v": 0.0}, "supply_v"),
        ({"lag_s": True}, "lag_s"),
        ({"length_noise_m": math.inf}, "length_noise_m"),
        ({"length_resolution_m": -1e-4}, "length_resolution_m"),
        ({"sample_period_s": 0.0}, "sample_period_s"),
    ],
)
def test_settings_validation_names_field(kwargs, field):
    with pytest.raises(ValueError, match=f"^{field}:"):
        SensorSettings(**kwargs)


def test_model_validation():
    settings = SensorSettings()
    with pytest.raises(ValueError, match="^seed:"):
        SensorModel(settings, seed=-1)
    with pytest.raises(ValueError, match=r"^cap_cal\[1\]\.full_scale_pa:"):
        SensorModel(settings, cap_cal=(PressureCalibration(40e6), PressureCalibration(35e6),
                                       PressureCalibration(40e6)))
    with pytest.raises(ValueError, match="^rod_cal:"):
        SensorModel(settings, rod_cal=(PressureCalibration(40e6),))
    with pytest.raises(ValueError, match=r"^faults\[0\]:"):
        SensorModel(settings, faults=["dropout"])


def test_custom_calibration_used_for_volts():
    cal = PressureCalibration(40e6, v_zero=1.0, v_full=4.0, v_wire_break=0.5, v_short=4.5)
    model = SensorModel(QUIET, seed=0, cap_cal=(cal, cal, cal))
    m = model.sample(0, 0.0, (0.0, 20e6, 40e6), (0.0,) * 3, LENGTHS_M)
    assert m.cap_v == pytest.approx((1.0, 2.5, 4.0), abs=LSB_V / 2)
    assert m.cap_pa(model.cap_cal) == pytest.approx((0.0, 20e6, 40e6), abs=LSB_V * 40e6 / 3.0)
