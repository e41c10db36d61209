"""The valve-velocity residual: zero on a signal its own model produces, a trip on a stroke drift
within the stated latency, no trip on a ram stalled at relief or at an end stop, no raise."""

from __future__ import annotations

import math

import numpy as np
import pytest

import kinematics as K
from controller.residuals import ResidualConfig, residual_init, residual_step
from conftest import assert_close

DT = 0.01


@pytest.fixture(scope="module")
def m():
    return K.shipped_machine("default")


@pytest.fixture(scope="module")
def cfg(m):
    return ResidualConfig.for_machine(m, DT)


class _Plant:
    """The residual's model written out again as a plant, on its own: dead band, shared pumps,
    a transport delay of whole ticks, the first-order lag integrated exactly over each tick,
    and the stroke short of the valve flow by what the oil spring took (Δf_s / K_h)."""

    def __init__(self, cfg: ResidualConfig, length0):
        self.cfg = cfg
        self.line = [(0.0, 0.0, 0.0)] * cfg.delay_ticks
        self.flow = [0.0, 0.0, 0.0]
        self.travel = list(length0)  # ∫ v dt
        self.fs = [math.nan] * 3

    def step(self, u, force):
        """Command u over the next tick, ram forces at its end; returns the stroke readings."""
        c = self.cfg
        s = []
        for i in range(3):
            d = c.models[i].dead_band
            a = min(abs(u[i]), 1.0)
            s.append(0.0 if a <= d else math.copysign((a - d) / (1 - d), u[i]))
        total = sum(abs(x) * q for x, q in zip(s, c.function_flow_m3ps))
        if total > c.pump_flow_m3ps:
            s = [x * c.pump_flow_m3ps / total for x in s]
        self.line.append(tuple(s))
        x = self.line.pop(0)
        out = []
        for i in range(3):
            mdl = c.models[i]
            tau = mdl.lag_s
            y0 = self.flow[i]
            e = math.exp(-DT / tau)
            y1 = x[i] + (y0 - x[i]) * e
            mean = x[i] + (y0 - x[i]) * (1 - e) * tau / DT
            self.flow[i] = y1
            self.travel[i] += DT * mean * (mdl.v_max_extend_mps if mean >= 0 else mdl.v_max_retract_mps)
            # f = f_s + τ_c ḟ_s: the spring force lags the ram force by τ_c
            fs0 = force[i] if self.fs[i] != self.fs[i] else self.fs[i]
            self.fs[i] = fs0 + c.spring_alpha[i] * (force[i] - fs0)
            out.append(self.travel[i] - self.fs[i] / c.stiffness_n_per_m[i])
        return tuple(out)


def _areas(m):
    return [c.cap_area_m2 for c in m.cylinders], [c.rod_area_m2 for c in m.cylinders]


def _run(cfg, m, n, u_of, f_of=None, drift=None, noise_m=0.0, seed=0, stall=None, p_of=None):
    """Drive the residual with ``n`` ticks of the synthetic plant. Returns (reasons by tick,
    residual history (n, 3))."""
    rng = np.random.default_rng(seed)
    mid = [(c.length_min_m + c.length_max_m) / 2 for c in m.cylinders]
    plant = _Plant(cfg, mid)
    a_cap, a_rod = _areas(m)
    st = residual_init(cfg)
    u_prev = (0.0, 0.0, 0.0)
    f = f_of(0.0) if f_of else (0.0, 0.0, 0.0)
    lengths = plant.step(u_prev, f)
    out, hist = [], []
    for k in range(n):
        t = k * DT
        if p_of is not None:
            pc, pr = p_of(t)
        else:
            # one chamber carries the force, the other sits at 0.7 MPa (as the plant does)
            pc = tuple(max((fi + 0.7e6 * ar) / ac, 0.7e6) for fi, ac, ar in zip(f, a_cap, a_rod))
            pr = tuple((pci * ac - fi) / ar for fi, pci, ac, ar in zip(f, pc, a_cap, a_rod))
        meas = list(lengths)
        if stall is not None:
            meas[stall[0]] = stall[1]
        if drift is not None and t >= drift[1]:
            meas[drift[0]] += drift[2] * (t - drift[1])
        if noise_m:
            meas = [x + noise_m * rng.standard_normal() for x in meas]
        st, reasons = residual_step(cfg, st, u_prev, t, tuple(meas), pc, pr)
        out.append(reasons)
        hist.append(st.residual_mps)
        u_prev = u_of(t)
        f = f_of(t + DT) if f_of else f
        lengths = plant.step(u_prev, f)
    return out, np.array(hist)


def _digging(t):
    """Valve commands with reversals, the dead band, and boom + stick wide open together (the
    pumps shared)."""
    return (
        0.9 * math.sin(3.0 * t) + 0.1,
        0.9 * math.sin(3.4 * t + 1.0) + 0.1,
        0.6 * math.sin(4.1 * t + 0.3) + 0.1,
    )


def _loads(t):
    """Ram forces that build up and let go, N (well inside the relief limits)."""
    return (
        400e3 + 200e3 * math.sin(0.7 * t),
        150e3 * math.sin(1.7 * t + 0.5),
        100e3 + 80e3 * math.sin(3.1 * t),
    )


def test_zero_on_a_signal_the_model_produces(cfg, m):
    """Reversals, the dead band, shared pumps and changing loads: what the valves passed and
    what the strokes plus the oil springs show agree, so the residual is zero to rounding."""
    reasons, r = _run(cfg, m, 800, _digging, _loads)
    assert not any(reasons)
    assert_close(r, np.zeros_like(r), atol=1e-9, what="residual, m/s")


def test_stroke_noise_barely_reaches_the_residual(cfg, m):
    """0.2 mm stroke noise (1σ) every tick: |r̄| ≈ σ_L/τ_r = 0.5 mm/s, measured < 2 mm/s."""
    reasons, r = _run(cfg, m, 800, _digging, _loads, noise_m=0.2e-3, seed=3)
    assert not any(reasons)
    assert np.abs(r).max() < 0.002


@pytest.mark.parametrize("speed", [0.02, -0.02])
def test_trips_on_a_drift_within_the_stated_latency(cfg, m, speed):
    """A 20 mm/s drift on the bucket stroke from 3 s: a trip on the bucket only, within
    τ_r·ln(δ/(δ − r_max)) + persist_s (0.28 + 0.20 s) plus a tick."""
    reasons, _ = _run(cfg, m, 500, _digging, _loads, drift=(2, 3.0, speed))
    first = next(k for k, r in enumerate(reasons) if r)
    latency = first * DT - 3.0
    bound = cfg.filter_tau_s * math.log(abs(speed) / (abs(speed) - cfg.threshold_mps)) + cfg.persist_s + DT
    assert 0.0 < latency <= bound + 1e-9, latency
    (reason,) = reasons[first]
    sign = "+" if speed > 0 else "-"
    assert reason.startswith(f"bucket.length: drift (valve-velocity residual {sign}")
    assert reason.endswith("> 10 mm/s for 0.20 s)")


def _stall(cfg, m, p_cap_frac):
    """The bucket valve open (extending) for 3 s while the bucket ram does not move, its cap
    chamber at ``p_cap_frac`` of the main relief."""
    hold = (m.cylinders[2].length_min_m + m.cylinders[2].length_max_m) / 2

    def pressures(t):
        return (10e6, 10e6, p_cap_frac * m.working_pressure_pa), (0.7e6, 0.7e6, 0.7e6)

    return _run(cfg, m, 300, lambda t: (0.0, 0.0, 0.6), stall=(2, hold), p_of=pressures)[0]


def test_a_ram_stalled_at_relief_is_not_a_drift(cfg, m):
    assert not any(_stall(cfg, m, 0.97))


def test_a_ram_stalled_below_relief_is_implausible(cfg, m):
    """The counter-check: the same stall with the chamber at half the relief pressure trips."""
    assert any("bucket.length: drift" in r for rs in _stall(cfg, m, 0.5) for r in rs)


def test_an_end_stop_is_not_a_drift(cfg, m):
    """The stick valve driving into its stroke end (held 5 mm short of it): gated."""
    end = m.cylinders[1].length_max_m - 0.005
    reasons, _ = _run(cfg, m, 300, lambda t: (0.0, 0.5, 0.0), stall=(1, end))
    assert not any(reasons)


def test_no_decision_during_warm_up(cfg, m):
    """A drift from the first tick is only judged after ``warmup_s``."""
    reasons, _ = _run(cfg, m, 200, _digging, _loads, drift=(0, 0.0, 0.05))
    first = next(k for k, r in enumerate(reasons) if r)
    assert first * DT >= cfg.warmup_s + cfg.persist_s - 1e-9


def test_nan_and_garbage_never_raise(cfg):
    st = residual_init(cfg)
    nan3 = (math.nan,) * 3
    for u, t, length, pc in [
        (nan3, 0.0, nan3, nan3),
        ((math.inf, -math.inf, 2.0), math.nan, (1.0, 1.0, 1.0), (1e6, 1e6, 1e6)),
        ((0.5, 0.5, 0.5), 0.01, (1.0, math.nan, 1.0), (math.nan, 1e6, 1e6)),
        ((0.5, 0.5, 0.5), 0.01, (1.0, 1.0, 1.0), (1e6, 1e6, 1e6)),  # stamp repeated
    ]:
        st, reasons = residual_step(cfg, st, u, t, length, pc, pc)
        assert reasons == ()
    assert st.gated == (cfg.gate_hold_ticks,) * 3


def test_config_derives_from_the_machine_and_names_bad_fields(m):
    """K_h = β_e (A_cap²/V_cap + A_rod²/V_rod) with mid-stroke chambers plus hoses (reference
    value for the stick); τ_c falls from boom to bucket and with machine size."""
    c = ResidualConfig.for_machine(m, DT)
    stick = m.cylinders[1]
    v_line = 0.5 * stick.cap_area_m2 * stick.stroke_m
    k = 1e9 * (stick.cap_area_m2**2 / (stick.cap_area_m2 * stick.stroke_m / 2 + v_line)
               + stick.rod_area_m2**2 / (stick.rod_area_m2 * stick.stroke_m / 2 + v_line))
    assert_close(c.stiffness_n_per_m[1], k, rtol=1e-12, what="K_h stick")
    assert c.delay_ticks == 6 and c.relief_pa == m.working_pressure_pa
    tc = c.spring_time_s
    assert tc[0] > tc[1] > tc[2] > 0.0
    mini = ResidualConfig.for_machine(K.shipped_machine("mini"), DT).spring_time_s
    assert all(a < b for a, b in zip(mini, tc))
    with pytest.raises(ValueError, match="threshold_mps"):
        ResidualConfig.for_machine(m, DT, threshold_mps=0.0)
    with pytest.raises(ValueError, match="valve_delay_s"):
        ResidualConfig.for_machine(m, DT, valve_delay_s=-0.01)
    with pytest.raises(ValueError, match="relief_frac"):
        ResidualConfig.for_machine(m, DT, relief_frac=1.5)
