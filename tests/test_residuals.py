"""The valve-velocity residual: zero on a signal its own model produces, a trip on a stroke drift
within the stated latency, no trip on a ram stalled at relief or at an end stop, no raise; every
config field with its bad and boundary values, the derived constants against the docstrings'
formulas, and the step's rules (dead band, shared pumps, gates, hold, persistence, reason text)
at their exact boundaries, per cylinder."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import kinematics as K
from controller.residuals import ResidualConfig, _dead_band
from controller.residuals import init as residual_init
from controller.residuals import step as residual_step
from controller.servo import CylinderModel, cylinder_models, nominal_flows
from kinematics.dynamics import Inertia, mass_matrix
from conftest import MACHINES, assert_close, texts

DT = 0.01
NAMES = ("boom", "stick", "bucket")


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
        reasons, st = residual_step(cfg, st, u_prev, t, tuple(meas), pc, pr)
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
    assert str(reason).startswith(f"bucket.length: drift (valve-velocity residual {sign}")
    assert str(reason).endswith("> 10 mm/s for 0.20 s)")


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
    assert any("bucket.length: drift" in str(r) for rs in _stall(cfg, m, 0.5) for r in rs)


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
        reasons, st = residual_step(cfg, st, u, t, length, pc, pc)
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


# -- config validation: every field, its bad values and its allowed boundary values ----------


def _distinct(**kw):
    """A config whose three cylinders differ in every constant — dead band, lag, speeds, flow,
    areas, oil spring (the bucket's without damping, τ_c = 0), stroke — so that a constant
    read for the wrong cylinder changes what comes out. Demands beyond 7 L/s are shared."""
    delay = kw.pop("delay_s", 0.03)
    fields = dict(
        models=(
            CylinderModel("boom", 0.30, 0.60, lag_s=0.10, delay_s=delay, dead_band=0.05),
            CylinderModel("stick", 0.45, 0.90, lag_s=0.15, delay_s=delay, dead_band=0.15),
            CylinderModel("bucket", 0.25, 0.40, lag_s=0.07, delay_s=delay, dead_band=0.25),
        ),
        function_flow_m3ps=(6.0e-3, 4.0e-3, 2.5e-3),
        pump_flow_m3ps=7.0e-3,
        cap_area_m2=(0.020, 0.012, 0.009),
        rod_area_m2=(0.010, 0.007, 0.005),
        stiffness_n_per_m=(2.4e7, 1.3e7, 0.9e7),
        spring_time_s=(0.05, 0.02, 0.0),
        length_min_m=(1.8, 1.7, 1.4),
        length_max_m=(3.1, 3.3, 2.5),
        relief_pa=30e6,
        control_period_s=DT,
    )
    fields.update(kw)
    return ResidualConfig(**fields)


def _message(**kw) -> str:
    with pytest.raises(ValueError) as e:
        _distinct(**kw)
    return str(e.value)


_BAD_NUMBERS = (math.nan, math.inf, -math.inf, True, "1.0", None)


@pytest.mark.parametrize("name", ["function_flow_m3ps", "cap_area_m2", "rod_area_m2", "stiffness_n_per_m"])
def test_positive_triples_refuse_zero_and_garbage(name):
    """Flows, areas and stiffnesses are > 0 in every entry: zero, negatives, NaN, ±inf, bools,
    strings, a list and a tuple of 2 or 4 are refused with the field's name and the bound; any
    positive value, however small, is taken."""
    good = getattr(_distinct(), name)
    bad = [(good[0], 0.0, good[2]), (-1e-9, good[1], good[2]), list(good), good[:2], good + (1.0,), 3.0]
    bad += [(good[0], good[1], x) for x in _BAD_NUMBERS]
    for v in bad:
        assert _message(**{name: v}) == f"{name}: expected a tuple of 3 finite numbers > 0, got {v!r}"
    assert getattr(_distinct(**{name: (1e-9, 2, 1e-9)}), name) == (1e-9, 2, 1e-9)


def test_spring_times_allow_zero_and_refuse_negatives():
    """τ_c may be 0 (no damping: the spring force is the ram force, α = 1), never below."""
    for v in [(0.05, -1e-9, 0.0), (0.05, 0.02), (0.05, 0.02, 0.0, 0.0), [0.0, 0.0, 0.0]] + [
        (0.0, 0.0, x) for x in _BAD_NUMBERS
    ]:
        assert _message(spring_time_s=v) == f"spring_time_s: expected a tuple of 3 finite numbers >= 0, got {v!r}"
    assert _distinct(spring_time_s=(0.0, 0.0, 0.0)).spring_alpha == (1.0, 1.0, 1.0)


@pytest.mark.parametrize("name", ["length_min_m", "length_max_m"])
def test_stroke_ends_are_finite_and_ordered(name):
    """Stroke ends are any finite numbers (no bound in the message), each end above its
    start: a maximum equal to its minimum is refused, naming length_max_m."""
    good = getattr(_distinct(), name)
    for v in [good[:2], list(good)] + [(good[0], x, good[2]) for x in _BAD_NUMBERS]:
        assert _message(**{name: v}) == f"{name}: expected a tuple of 3 finite numbers, got {v!r}"
    lo = (1.8, 1.7, 1.4)
    for hi in ((1.8, 3.3, 2.5), (3.1, 1.7, 2.5), (3.1, 3.3, 1.4), (3.1, 1.6, 2.5)):
        assert _message(length_max_m=hi) == f"length_max_m: must exceed length_min_m {lo!r}, got {hi!r}"
    c = _distinct(length_min_m=(-1.0, -1.0, -1.0), length_max_m=(-0.5, math.nextafter(-1.0, 0.0), 0.0),
                  end_margin_m=0.0)
    assert c.length_max_m[1] > c.length_min_m[1]


@pytest.mark.parametrize("name", ["pump_flow_m3ps", "relief_pa", "control_period_s", "filter_tau_s", "threshold_mps"])
def test_positive_scalars_refuse_zero_and_garbage(name):
    for v in (0.0, -1.0, *_BAD_NUMBERS):
        assert _message(**{name: v}) == f"{name}: must be a finite number > 0, got {v!r}"
    _distinct(**{name: 1e-6})


@pytest.mark.parametrize("name", ["persist_s", "warmup_s", "end_margin_m", "gate_hold_s"])
def test_times_and_margin_allow_zero(name):
    for v in (-1e-9, *_BAD_NUMBERS):
        assert _message(**{name: v}) == f"{name}: must be a finite number >= 0, got {v!r}"
    assert getattr(_distinct(**{name: 0.0}), name) == 0.0
    assert getattr(_distinct(**{name: 0}), name) == 0  # an int is a number


def test_relief_fraction_is_in_the_half_open_unit_interval():
    """relief_frac ∈ (0, 1]: 1 (gate at the relief pressure itself) is allowed, 0 is not."""
    for v in (0.0, -0.1, math.nextafter(1.0, 2.0), 1.5, math.nan, math.inf, True, False, "0.85", None):
        assert _message(relief_frac=v) == f"relief_frac: must be in (0, 1], got {v!r}"
    assert _distinct(relief_frac=1.0).relief_frac == 1.0
    assert _distinct(relief_frac=1).relief_frac == 1
    assert _distinct(relief_frac=1e-9).relief_frac == 1e-9


def test_models_are_three_with_one_transport_delay():
    ms = _distinct().models
    for v in (list(ms), ms[:2], ms + ms[:1], (ms[0], ms[1], "bucket"), None):
        assert _message(models=v) == f"models: expected 3 CylinderModel (boom, stick, bucket), got {v!r}"
    mixed = (ms[0], dataclasses.replace(ms[1], delay_s=0.05), ms[2])
    assert _message(models=mixed) == "models: one transport delay for all three valves expected, got [0.03, 0.05]"
    assert _distinct(delay_s=0.0).delay_ticks == 0


def test_for_machine_checks_its_own_arguments(m):
    """valve_delay_s, line_volume_frac and damping_ratio may be 0; bulk_modulus_pa may not."""
    for name, strict in (("valve_delay_s", False), ("bulk_modulus_pa", True), ("line_volume_frac", False),
                         ("damping_ratio", False)):
        sign = ">" if strict else ">="
        for v in (-1e-9, math.nan, math.inf, True, "1") + ((0.0,) if strict else ()):
            with pytest.raises(ValueError) as e:
                ResidualConfig.for_machine(m, DT, **{name: v})
            assert str(e.value) == f"{name}: must be a finite number {sign} 0, got {v!r}"
        if not strict:
            ResidualConfig.for_machine(m, DT, **{name: 0.0})
    assert ResidualConfig.for_machine(m, DT, valve_delay_s=0.0).delay_ticks == 0
    assert ResidualConfig.for_machine(m, DT, damping_ratio=0.0).spring_alpha == (1.0, 1.0, 1.0)
    with pytest.raises(ValueError) as e:
        ResidualConfig.for_machine(m, DT, threshold_mps=0.0)
    assert str(e.value) == "threshold_mps: must be a finite number > 0, got 0.0"


# -- derived constants, each against the docstring's formula computed here ------------------


@pytest.mark.parametrize("name", MACHINES)
@pytest.mark.parametrize("args", [{}, {"bulk_modulus_pa": 1.6e9, "line_volume_frac": 0.2, "damping_ratio": 0.35}])
def test_oil_springs_and_reflected_masses_follow_the_docstring(name, args):
    """K_h = β_e (A_cap²/V_cap + A_rod²/V_rod), V = A·stroke/2 + λ A_cap·stroke, and
    τ_c = 2ζ√(m_eff/K_h), m_eff = M_ii(q_ref)/(dL_i/dq_i)² (for_machine's docstring; defaults
    β_e = 1 GPa, λ = 0.5, ζ = 0.5), for each cylinder on its own: areas from bore, rod and count
    here, dL/dq by a central difference of the ram lengths (h = 1e-6 rad: within 5.3e-10 of
    `moment_arm_linkage` on both machines)."""
    m = K.shipped_machine(name)
    c = ResidualConfig.for_machine(m, DT, **args)
    beta = args.get("bulk_modulus_pa", 1.0e9)
    lam = args.get("line_volume_frac", 0.5)
    zeta = args.get("damping_ratio", 0.5)
    M = mass_matrix(Inertia.of(m), m.q_ref)
    h = 1e-6
    for i, cyl in enumerate(m.cylinders):
        a_cap = cyl.count * math.pi / 4.0 * cyl.bore_m**2
        a_rod = cyl.count * math.pi / 4.0 * (cyl.bore_m**2 - cyl.rod_m**2)
        stroke = cyl.length_max_m - cyl.length_min_m
        v_cap = a_cap * stroke / 2 + lam * a_cap * stroke
        v_rod = a_rod * stroke / 2 + lam * a_cap * stroke
        k_h = beta * (a_cap**2 / v_cap + a_rod**2 / v_rod)
        assert_close(c.stiffness_n_per_m[i], k_h, rtol=1e-12, what=f"K_h {cyl.name}")
        qp, qm = list(m.q_ref), list(m.q_ref)
        qp[i] += h
        qm[i] -= h
        arm = (K.ram_lengths(m, qp)[i] - K.ram_lengths(m, qm)[i]) / (2 * h)
        m_eff = M[i][i] / arm**2
        assert_close(c.spring_time_s[i], 2 * zeta * math.sqrt(m_eff / k_h), rtol=1e-8, what=f"tau_c {cyl.name}")
        assert (c.cap_area_m2[i], c.rod_area_m2[i]) == (cyl.cap_area_m2, cyl.rod_area_m2)
        assert (c.length_min_m[i], c.length_max_m[i]) == (cyl.length_min_m, cyl.length_max_m)
    flows = nominal_flows(m)
    assert c.function_flow_m3ps == flows and c.pump_flow_m3ps == max(flows) == flows[0]
    assert c.models == cylinder_models(m, flows, delay_s=0.06)
    assert c.relief_pa == m.working_pressure_pa and c.control_period_s == DT
    # the docstring's defaults of the decision
    assert (c.filter_tau_s, c.threshold_mps, c.persist_s, c.warmup_s, c.relief_frac, c.end_margin_m,
            c.gate_hold_s) == (0.4, 0.010, 0.2, 0.5, 0.85, 0.01, 0.1)


def test_discrete_constants_follow_the_docstring():
    """α = 1 − e^(−Δt/τ) for the lags, the oil springs (τ_c = 0 → 1) and the residual's filter;
    tick counts round(T/Δt), persistence at least one tick; at Δt = 5 ms with times that are
    no whole number of 10-ms ticks."""
    dt = 0.005
    c = _distinct(control_period_s=dt, persist_s=0.35, warmup_s=0.8, gate_hold_s=0.07, filter_tau_s=0.3)
    assert_close(c.lag_alpha, [1 - math.exp(-dt / t) for t in (0.10, 0.15, 0.07)], rtol=1e-12, what="lag alpha")
    assert_close(c.spring_alpha, [1 - math.exp(-dt / 0.05), 1 - math.exp(-dt / 0.02), 1.0], rtol=1e-12,
                 what="spring alpha")
    assert c.spring_alpha[2] == 1.0
    assert_close(c.filter_alpha, 1 - math.exp(-dt / 0.3), rtol=1e-12, what="filter alpha")
    assert (c.delay_ticks, c.persist_ticks, c.warmup_ticks, c.gate_hold_ticks) == (6, 70, 160, 14)
    assert _distinct(persist_s=0.0).persist_ticks == 1
    assert _distinct(persist_s=0.004).persist_ticks == 1
    assert _distinct(persist_s=0.016).persist_ticks == 2
    big = _distinct(spring_time_s=(3.0, 1.5, 1.0))  # τ ≥ 1 s: no cut-off at 1
    assert_close(big.spring_alpha, [1 - math.exp(-DT / t) for t in (3.0, 1.5, 1.0)], rtol=1e-12, what="slow springs")


# -- the step: dead band, pump sharing, gates, persistence, reasons -------------------------


def test_dead_band_edges():
    """s = sign(u)(|u| − d)/(1 − d) beyond d, zero at and inside it, |u| clipped at 1, NaN
    closed."""
    d = 0.1
    assert _dead_band(d, d) == 0.0 and _dead_band(-d, d) == 0.0 and _dead_band(0.05, d) == 0.0
    above = math.nextafter(d, 1.0)
    assert 0.0 < _dead_band(above, d) < 1e-15 and -1e-15 < _dead_band(-above, d) < 0.0
    assert_close(_dead_band(0.55, d), 0.5, rtol=1e-15, what="half open")
    assert_close(_dead_band(-0.325, 0.25), -0.1, rtol=1e-14, what="quarter dead band")
    for u, s in ((1.0, 1.0), (1.5, 1.0), (2.5, 1.0), (-1.7, -1.0), (math.inf, 1.0), (-math.inf, -1.0)):
        assert _dead_band(u, d) == s, u
    assert _dead_band(math.nan, d) == 0.0 and _dead_band(math.nan, 0.0) == 0.0


def _run_plant(cfg, n, u_of, f_of):
    """The residual fed by `_Plant` for ``n`` ticks (cylinders at mid-stroke, each force carried
    by the cap chamber over a 0.7-MPa rod side). Returns (states, reasons) by tick."""
    plant = _Plant(cfg, [(a + b) / 2 for a, b in zip(cfg.length_min_m, cfg.length_max_m)])
    st = residual_init(cfg)
    u, f = (0.0, 0.0, 0.0), f_of(0.0)
    lengths = plant.step(u, f)
    states, reasons = [], []
    for k in range(n):
        t = k * DT
        pr = (0.7e6,) * 3
        pc = tuple((fi + 0.7e6 * ar) / ac for fi, ac, ar in zip(f, cfg.cap_area_m2, cfg.rod_area_m2))
        r, st = residual_step(cfg, st, u, t, lengths, pc, pr)
        states.append(st)
        reasons.append(r)
        u, f = u_of(t), f_of(t + DT)
        lengths = plant.step(u, f)
    return states, reasons


def _hard(t):
    """Commands beyond full travel (clipped), through every dead band and, for a few ticks each,
    exactly on it; boom and stick together well beyond the pumps."""
    k = round(t / DT)
    if k % 37 in (5, 6):
        return (0.05 * (-1) ** k, -0.15, 0.25)
    return (1.3 * math.sin(2.3 * t) + 0.2, 1.2 * math.sin(2.9 * t + 1.0), 1.4 * math.sin(3.7 * t + 0.3) - 0.1)


def _hard_loads(t):
    return (300e3 + 150e3 * math.sin(0.9 * t), 120e3 * math.sin(1.9 * t + 0.5), 60e3 + 50e3 * math.sin(2.7 * t))


@pytest.mark.parametrize("delay_s", [0.03, 0.0])
def test_zero_on_the_model_with_three_different_cylinders(delay_s):
    """With every constant different per cylinder, a delay line or none, and the pumps shared
    among unequal functions, what the valves passed and what the strokes plus oil springs show
    still agree to rounding: each cylinder's own dead band, flow, lag, speeds, areas and
    spring enter its prediction."""
    cfg = _distinct(delay_s=delay_s)
    states, reasons = _run_plant(cfg, 600, _hard, _hard_loads)
    assert not any(reasons)
    r = np.array([s.residual_mps for s in states])
    assert_close(r, np.zeros_like(r), atol=1e-9, what="residual, m/s")
    assert all(s.over == (0, 0, 0) for s in states)
    # the run does what it is meant to exercise (ticks 0 … 598 are the commands that moved rams)
    u = np.array([_hard(k * DT) for k in range(599)])
    s = np.array([[_dead_band(x, mdl.dead_band) for x, mdl in zip(row, cfg.models)] for row in u])
    assert (np.abs(u) > 1.0).any(axis=0).all()
    assert all(((np.abs(u[:, i]) == cfg.models[i].dead_band)).sum() >= 20 for i in range(3))
    shared = (np.abs(s) @ np.array(cfg.function_flow_m3ps) > cfg.pump_flow_m3ps).sum()
    assert 100 < shared < 500, shared
    assert (states[-1].tick, len(states[-1].delay_line)) == (600, round(delay_s / DT))


def test_a_nan_command_is_a_closed_valve(cfg):
    """A NaN valve command enters the delay line and the lag as 0, the others as given."""
    u = (0.7, -0.6, 0.5)
    st = residual_init(cfg)
    for k in range(12):
        _, st = residual_step(cfg, st, u, k * DT, (2.5, 2.6, 2.0), (5e6,) * 3, (1e6,) * 3)
    for i in range(3):
        nan_u = tuple(math.nan if j == i else x for j, x in enumerate(u))
        zero_u = tuple(0.0 if j == i else x for j, x in enumerate(u))
        _, a = residual_step(cfg, st, nan_u, 0.12, (2.5, 2.6, 2.0), (5e6,) * 3, (1e6,) * 3)
        _, b = residual_step(cfg, st, zero_u, 0.12, (2.5, 2.6, 2.0), (5e6,) * 3, (1e6,) * 3)
        assert a.delay_line == b.delay_line and a.delay_line[-1][i] == 0.0
    cfg0 = dataclasses.replace(cfg, models=cylinder_models(K.shipped_machine("default"), delay_s=0.0))
    _, a = residual_step(cfg0, residual_init(cfg0), (math.nan, 1.0, 1.0), 0.0, (2.5,) * 3, (5e6,) * 3, (1e6,) * 3)
    assert a.flow_lagged[0] == 0.0 and a.flow_lagged[1] > 0.0


def _at_rest(cfg, n, drift=None, length=None, p_cap=10e6, p_rod=2e6):
    """``n`` ticks of an arm at rest: valves closed (v_pred = 0 exactly), steady chambers, the
    strokes at mid-length (or ``length``). ``drift = (i, k0, δ)``: cylinder i's reading creeps
    at δ m/s from tick k0, so v_meas − v_pred = δ from tick k0 + 1. A list of
    [u, t, lengths, p_cap, p_rod] by tick, to be edited."""
    base = length or [(a + b) / 2 for a, b in zip(cfg.length_min_m, cfg.length_max_m)]
    dt = cfg.control_period_s
    ticks = []
    for k in range(n):
        lengths = list(base)
        if drift is not None and k > drift[1]:
            lengths[drift[0]] += drift[2] * (k - drift[1]) * dt
        ticks.append([(0.0, 0.0, 0.0), k * dt, lengths, [p_cap] * 3, [p_rod] * 3])
    return ticks


def _feed(cfg, ticks):
    """The residual over the ticks of `_at_rest`: (states, reasons) by tick."""
    st = residual_init(cfg)
    states, reasons = [], []
    for u, t, lengths, pc, pr in ticks:
        r, st = residual_step(cfg, st, tuple(u), t, tuple(lengths), tuple(pc), tuple(pr))
        states.append(st)
        reasons.append(r)
    return states, reasons


def _filtered(cfg, delta, j):
    """r̄ after j ticks of a constant residual δ from r̄ = 0: δ(1 − (1 − α)^j)."""
    return delta * (1.0 - (1.0 - cfg.filter_alpha) ** j)


@pytest.mark.parametrize("i", [0, 1, 2])
def test_each_cylinder_trips_on_its_own_after_exactly_persist_ticks(cfg, i):
    """A 20-mm/s creep on one stroke from tick 100: r̄ follows δ(1 − (1 − α)^j), the counter
    counts every tick above 10 mm/s from the first (j = 28) and the trip comes on the
    persist_ticks-th (j = 47, 0.47 s: the docstring's 0.28 + 0.20 s), not one tick earlier,
    with r̄ and the duration in the reason; the other cylinders stay at zero."""
    k0, delta = 100, 0.02
    states, reasons = _feed(cfg, _at_rest(cfg, 160, drift=(i, k0, delta)))
    j_over = next(j for j in range(1, 100) if _filtered(cfg, delta, j) > cfg.threshold_mps)
    assert j_over == 28 and _filtered(cfg, delta, 27) < cfg.threshold_mps - 1e-4
    trip = k0 + j_over + cfg.persist_ticks - 1
    for k, (st, rs) in enumerate(zip(states, reasons)):
        j = max(0, k - k0)
        assert_close(st.residual_mps[i], _filtered(cfg, delta, j), atol=1e-12, what=f"r tick {k}")
        assert st.over[i] == max(0, j - j_over + 1), k
        assert all(st.residual_mps[o] == 0.0 and st.over[o] == 0 for o in range(3) if o != i)
        w, h = cfg.warmup_ticks, cfg.gate_hold_ticks
        assert st.gated == ((h,) * 3 if k < w else (max(0, w + h - 1 - k),) * 3)
        if k < trip:
            assert rs == (), k
        else:
            r_mm = _filtered(cfg, delta, j) * 1e3
            secs = (j - j_over + 1) * DT
            assert texts(rs) == (f"{NAMES[i]}.length: drift (valve-velocity residual +{r_mm:.0f} mm/s"
                          f" > 10 mm/s for {secs:.2f} s)",), k
    assert texts(reasons[trip]) == (f"{NAMES[i]}.length: drift (valve-velocity residual +14 mm/s > 10 mm/s for 0.20 s)",)
    assert str(reasons[trip + 1][0]).endswith("for 0.21 s)")


def test_several_cylinders_trip_together_each_with_its_counter(cfg):
    """Boom, stick and bucket drifting at different speeds from tick 100 trip at their own
    ticks and are listed together, in cylinder order, each with its own r̄ and duration."""
    ticks = _at_rest(cfg, 180)
    speeds = (0.03, -0.05, 0.02)
    for k, tk in enumerate(ticks):
        for i, v in enumerate(speeds):
            tk[2][i] += v * max(0, k - 100) * DT
    states, reasons = _feed(cfg, ticks)
    first = [next(k for k, rs in enumerate(reasons) if any(str(r).startswith(n) for r in rs)) for n in NAMES]
    assert first[1] < first[0] < first[2] == 147
    assert [str(r).split(".")[0] for r in reasons[first[2]]] == list(NAMES)
    st = states[first[2]]
    for i, r in enumerate(reasons[first[2]]):
        assert f"{st.residual_mps[i] * 1e3:+.0f} mm/s" in str(r) and str(r).endswith(f"for {st.over[i] * DT:.2f} s)")
    assert st.over[2] == cfg.persist_ticks < st.over[0] < st.over[1]
    assert st.residual_mps[1] < 0.0 < st.residual_mps[2] < st.residual_mps[0]


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_reason_text_prints_the_residual_and_threshold_in_whole_mm_per_s(cfg, sign):
    """The reason prints r̄ and r_max in mm/s rounded to the unit: values chosen next to a
    half (r̄ = 14.49 mm/s at the trip of a 17.73-mm/s creep against r_max = 12.49 mm/s) so that
    a scale other than 1000 prints other digits."""
    c = dataclasses.replace(cfg, threshold_mps=0.01249)
    delta = sign * 0.01773
    states, reasons = _feed(c, _at_rest(c, 180, drift=(2, 100, delta)))
    trip = next(k for k, rs in enumerate(reasons) if rs)
    assert trip == 100 + 68
    assert_close(states[trip].residual_mps[2], _filtered(c, delta, 68), atol=1e-12, what="r at trip")
    assert round(abs(states[trip].residual_mps[2]) * 1001) == 15 and round(0.01249 * 1001) == 13  # the test's power
    s = "+" if sign > 0 else "-"
    assert texts(reasons[trip]) == (f"bucket.length: drift (valve-velocity residual {s}14 mm/s > 12 mm/s for 0.20 s)",)


def test_a_residual_exactly_at_the_threshold_does_not_count(cfg):
    """|r̄| > r_max counts, |r̄| = r_max does not: with r_max set to the r̄ a creep reaches at
    its 30th tick (the same run: r̄ does not depend on r_max), the count starts a tick later."""
    ticks = _at_rest(cfg, 170, drift=(1, 100, 0.02))
    states, _ = _feed(cfg, ticks)
    r30 = states[130].residual_mps[1]
    c = dataclasses.replace(cfg, threshold_mps=r30)
    states2, reasons2 = _feed(c, ticks)
    assert states2[130].residual_mps[1] == r30
    assert (states2[129].over[1], states2[130].over[1], states2[131].over[1]) == (0, 0, 1)
    assert next(k for k, rs in enumerate(reasons2) if rs) == 131 + c.persist_ticks - 1


def test_the_count_restarts_when_the_residual_drops_back(cfg):
    """A 50-mm/s creep for 30 ticks that stops: r̄ decays by (1 − α) a tick, the trip lasts
    while r̄ > r_max and the counter is 0 (not 1) from the first tick at or below it; a second
    creep must persist all over again."""
    ticks = _at_rest(cfg, 320)
    for k, tk in enumerate(ticks):
        creep = min(max(0, k - 100), 30) + max(0, k - 230)  # 30 ticks of creep, a pause, then more
        tk[2][0] += 0.05 * creep * DT
    states, reasons = _feed(cfg, ticks)
    r = np.array([s.residual_mps[0] for s in states])
    over = [s.over[0] for s in states]
    for k in range(131, 231):
        assert_close(r[k], r[k - 1] * (1 - cfg.filter_alpha), rtol=1e-12, what=f"decay {k}")
    for k in range(100, 320):
        assert over[k] == (over[k - 1] + 1 if r[k] > cfg.threshold_mps else 0), k
    low = next(k for k in range(131, 231) if r[k] <= cfg.threshold_mps)
    assert over[low - 1] > cfg.persist_ticks and reasons[low - 1]
    assert over[low] == 0 and not any(reasons[low:231])
    again = next(k for k in range(231, 320) if reasons[k])
    first_over = next(k for k in range(231, 320) if over[k] == 1)
    assert again == first_over + cfg.persist_ticks - 1


def test_warm_up_ends_on_its_tick_and_then_the_hold_runs_out(cfg):
    """A creep from tick 0: for ticks 0 … warmup_ticks − 1 the gate is closed and held
    (gate_hold_ticks); from tick warmup_ticks it counts down, and r̄ moves from tick
    warmup_ticks + gate_hold_ticks. Without a hold, r̄ moves at tick warmup_ticks itself."""
    delta = 0.03
    states, _ = _feed(cfg, _at_rest(cfg, 90, drift=(0, 0, delta)))
    w, h = cfg.warmup_ticks, cfg.gate_hold_ticks
    assert [s.gated[0] for s in states[: w + h + 2]] == [h] * w + list(range(h - 1, -1, -1)) + [0, 0]
    assert all(s.residual_mps[0] == 0.0 for s in states[: w + h])
    v = delta  # v_meas − v_pred of every tick from tick 1
    assert_close(states[w + h].residual_mps[0], cfg.filter_alpha * v, rtol=1e-9, what="first open tick")
    c = dataclasses.replace(cfg, gate_hold_s=0.0)
    states, _ = _feed(c, _at_rest(c, 60, drift=(0, 0, delta)))
    assert all(s.residual_mps[0] == 0.0 and s.gated[0] == 0 for s in states[:w])
    assert_close(states[w].residual_mps[0], c.filter_alpha * v, rtol=1e-9, what="first tick after warm-up")


def test_a_gate_holds_decays_and_restarts_the_count(cfg):
    """One tick at the relief limit while a creep has r̄ above r_max: the gate closes on that
    tick and stays closed gate_hold_ticks more (counting down to 0), r̄ decays by (1 − α) on
    each of those 11 ticks and the counter is 0; on the next tick r̄ takes the residual again
    and the count starts from 1, so the trip comes persist_ticks − 1 ticks later."""
    k0, kg, delta = 100, 120, 0.05
    h, a = cfg.gate_hold_ticks, cfg.filter_alpha
    ticks = _at_rest(cfg, 180, drift=(2, k0, delta))
    # cap chamber at the limit, the rod side raised with it so that the ram force (and with it
    # the oil spring) is the same: the gate alone acts
    p_lim = cfg.relief_frac * cfg.relief_pa
    ticks[kg][3][2] = p_lim
    ticks[kg][4][2] = 2e6 + (p_lim - 10e6) * cfg.cap_area_m2[2] / cfg.rod_area_m2[2]
    states, reasons = _feed(cfg, ticks)
    assert_close(states[kg].spring_n[2], states[kg - 1].spring_n[2], rtol=1e-12, what="spring force")
    r_before = states[kg - 1].residual_mps[2]
    assert_close(r_before, _filtered(cfg, delta, kg - 1 - k0), atol=1e-12, what="r before the gate")
    j_over = next(j for j in range(1, 100) if _filtered(cfg, delta, j) > cfg.threshold_mps)
    assert j_over == 9 and states[kg - 1].over[2] == kg - 1 - k0 - j_over + 1 == 11
    assert not any(reasons[: kg + h + 1])
    for n in range(h + 1):
        st = states[kg + n]
        assert st.gated[2] == h - n and st.over[2] == 0 and st.gated[:2] == (0, 0)
        assert_close(st.residual_mps[2], r_before * (1 - a) ** (n + 1), rtol=1e-12, what=f"held tick {n}")
    r_held = states[kg + h].residual_mps[2]
    first = states[kg + h + 1]
    assert first.gated[2] == 0 and first.over[2] == 1
    assert_close(first.residual_mps[2], r_held + a * (delta - r_held), rtol=1e-9, what="first open tick")
    trip = next(k for k, rs in enumerate(reasons) if rs)
    assert trip == kg + h + 1 + cfg.persist_ticks - 1


@pytest.mark.parametrize("chamber", [3, 4])
@pytest.mark.parametrize("i", [0, 1, 2])
def test_the_relief_gate_closes_at_exactly_the_limit(cfg, i, chamber):
    """A chamber held at relief_frac · relief_pa gates its cylinder (at or above); one ulp below
    it does not. The other cylinders are untouched."""
    p_lim = cfg.relief_frac * cfg.relief_pa
    for p, gated in ((p_lim, cfg.gate_hold_ticks), (math.nextafter(p_lim, 0.0), 0)):
        ticks = _at_rest(cfg, 80)
        for tk in ticks:
            tk[chamber][i] = p
        states, _ = _feed(cfg, ticks)
        assert states[-1].gated == tuple(gated if j == i else 0 for j in range(3)), (p, i)


@pytest.mark.parametrize("i", [0, 1, 2])
def test_the_end_gate_closes_at_exactly_the_margin(i):
    """A stroke reading held exactly end_margin_m from either end gates the cylinder; one ulp
    further inside does not (three cylinders with different strokes, a 25-mm margin)."""
    c = _distinct(end_margin_m=0.025)
    mid = [(a + b) / 2 for a, b in zip(c.length_min_m, c.length_max_m)]
    lo = c.length_min_m[i] + c.end_margin_m
    hi = c.length_max_m[i] - c.end_margin_m
    for x, gated in ((lo, c.gate_hold_ticks), (hi, c.gate_hold_ticks), (math.nextafter(lo, 9.0), 0),
                     (math.nextafter(hi, 0.0), 0)):
        lengths = [x if j == i else mid[j] for j in range(3)]
        states, _ = _feed(c, _at_rest(c, 80, length=lengths))
        assert states[-1].gated == tuple(gated if j == i else 0 for j in range(3)), (x, i)


@pytest.mark.parametrize("what", ["length", "pressure", "stamp"])
def test_an_invalid_sample_forgets_the_last_reading_and_the_residual_recovers(cfg, what):
    """A NaN stroke, pressure or stamp: length, spring force and stamp are forgotten (NaN), the
    cylinder is gated; the next valid sample is the new start, and a creep on it is still
    caught (a spring force left NaN would gate it for good)."""
    ticks = _at_rest(cfg, 200, drift=(1, 100, 0.03))
    if what == "length":
        ticks[90][2][1] = math.nan
    elif what == "pressure":
        ticks[90][3][1] = math.nan
    else:
        ticks[90][1] = math.nan
    states, reasons = _feed(cfg, ticks)
    st = states[90]
    assert math.isnan(st.length_m[1]) and math.isnan(st.spring_n[1]) and math.isnan(st.stamp_s[1])
    assert st.gated[1] == cfg.gate_hold_ticks
    nxt = states[91]
    f = 10e6 * cfg.cap_area_m2[1] - 2e6 * cfg.rod_area_m2[1]
    assert (nxt.length_m[1], nxt.spring_n[1], nxt.stamp_s[1]) == (ticks[91][2][1], f, ticks[91][1])
    assert nxt.gated[1] == cfg.gate_hold_ticks
    assert any(str(r).startswith("stick.length") for rs in reasons[100:] for r in rs)


def test_the_first_valid_sample_starts_from_nothing(cfg):
    """Before the first valid sample everything is NaN; a NaN stroke at the first tick keeps it
    so, and the first valid one stores length, ram force and stamp."""
    _, st = residual_step(cfg, residual_init(cfg), (0.0,) * 3, 0.0, (math.nan, 2.5, 2.0), (10e6,) * 3, (2e6,) * 3)
    assert math.isnan(st.length_m[0]) and math.isnan(st.spring_n[0]) and math.isnan(st.stamp_s[0])
    assert st.stamp_s[1:] == (0.0, 0.0)
