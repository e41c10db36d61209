"""Tests of the soil classes, the FEE and the per-step soil wrench (sim/soil/)."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.soil import (
    GRAVITY_M_S2,
    NOISE_GRID_S,
    NOISE_TAU_MIN_S,
    SOIL_CLASSES,
    Rock,
    SoilModel,
    SoilParams,
    SoilRealization,
    fee,
    fee_at_beta,
    soil_class,
)
from conftest import assert_close, examples

import sim.soil as S

DEG = math.pi / 180.0
WIDTH_M = 1.2
CAPACITY_M3 = 1.19
DT_S = 0.001
# Reference pose: horizontal drag towards the machine (−x) with the teeth pointing down and
# ahead (joint → tip at −135°), so cos ρ = e·û = cos 45° → ρ = 45°.
ANGLE_45_RAD = -135.0 * DEG
QUIET = SoilParams().without_noise()


def _model(soil="loam", params=QUIET, seed=0, rocks=None):
    return SoilModel.realize(soil, params, seed, -2.0, 12.0, WIDTH_M, CAPACITY_M3,
                             ground_y_m=0.0, rocks=rocks)


def _drag(model, depth_m, speed_m_s=0.5, angle_rad=ANGLE_45_RAD, fill=0.0, heap_m3=0.0,
          x_m=5.0):
    return model.wrench(x_m, -depth_m, -speed_m_s, 0.0, angle_rad, 0.0, fill, heap_m3, DT_S)


# --- soil classes -----------------------------------------------------------------------------


def test_soil_table_matches_reference():
    loam = SOIL_CLASSES["loam"]
    assert (loam.density_kg_m3, loam.cohesion_pa, loam.adhesion_pa, loam.swell) == (
        1700.0, 20e3, 0.0, 1.25)
    assert_close(loam.friction_rad, 25 * DEG)
    assert_close(loam.metal_friction_rad, 12 * DEG)
    stiff = SOIL_CLASSES["stiff_clay"]
    assert (stiff.cohesion_pa, stiff.adhesion_pa, stiff.swell) == (100e3, 25e3, 1.35)
    assert SOIL_CLASSES["dense_sand"].cohesion_pa == 1.5e3
    assert_close(SOIL_CLASSES["gravel"].metal_friction_rad, 28 * DEG)
    assert set(SOIL_CLASSES) == {"loose_sand", "dense_sand", "sandy_loam", "loam",
                                 "medium_clay", "stiff_clay", "gravel"}
    assert soil_class("Stiff clay") is stiff


def test_unknown_soil_class_names_it_and_lists_valid():
    with pytest.raises(ValueError, match=r"'peat'.*loose_sand.*gravel"):
        soil_class("peat")


def test_soil_class_validation_names_field():
    with pytest.raises(ValueError, match="swell"):
        dataclasses.replace(SOIL_CLASSES["loam"], swell=0.9)
    with pytest.raises(ValueError, match="cohesion_pa"):
        dataclasses.replace(SOIL_CLASSES["loam"], cohesion_pa=-1.0)


def test_soil_params_validation_names_field():
    with pytest.raises(ValueError, match="calibration"):
        SoilParams(calibration=0.0)
    with pytest.raises(ValueError, match="noise_tau_s"):
        SoilParams(noise_tau_s=-0.1)
    with pytest.raises(ValueError, match="rock_stiffness_n_m"):
        SoilParams(rock_stiffness_n_m=1e5)  # 1e5 × 0.05 m < 200 kN break force


# --- FEE reference values ---------------------------------------------------------------------


def test_fee_at_beta_loam_by_hand():
    # loam, w = 1.2 m, d = 0.3 m, ρ = 45°, β = 48°, q = 0 (γ 1700, c 20 kPa, φ 25°, δ 12°).
    cot_rho = 1.0                            # cot 45°
    cot_beta = 1.0 / math.tan(48 * DEG)      # 0.900404
    cot_bphi = 1.0 / math.tan(73 * DEG)      # cot(β+φ) = cot 73° = 0.305731
    # D = cos(ρ+δ) + sin(ρ+δ) cot(β+φ) = cos 57° + sin 57° · 0.305731 = 0.801046
    d_fac = math.cos(57 * DEG) + math.sin(57 * DEG) * cot_bphi
    n_gamma = (cot_rho + cot_beta) / (2 * d_fac)          # 1.900404 / 1.602093 = 1.186201
    n_c = (1 + cot_beta * cot_bphi) / d_fac                # 1.275281 / 0.801046 = 1.592019
    # F = w (γ g d² N_γ + c d N_c) = 1.2 (1700·9.80665·0.09·1.186201 + 20000·0.3·1.592019)
    #   = 2135.76 + 11462.54 = 13598.29 N  (g: standard gravity, kinematics.statics.G_ACC)
    force = 1.2 * (1700 * GRAVITY_M_S2 * 0.3**2 * n_gamma + 20e3 * 0.3 * n_c)
    assert_close(d_fac, 0.8010464, rtol=1e-6)
    assert_close(n_gamma, 1.1862010, rtol=1e-6)
    assert_close(n_c, 1.5920191, rtol=1e-6)
    assert_close(force, 13598.29, rtol=1e-6)

    res = fee_at_beta(SOIL_CLASSES["loam"], 1.2, 0.3, 45 * DEG, 48 * DEG)
    assert_close(res.n_gamma, n_gamma, rtol=1e-12)
    assert_close(res.n_c, n_c, rtol=1e-12)
    assert_close(res.n_q, 2 * n_gamma, rtol=1e-12)
    assert_close(res.force_n, force, rtol=1e-12)
    # H = F sin 57° = 11404.49 N, V = F cos 57° = 7406.16 N
    assert_close(res.horizontal_n, 11404.49, rtol=1e-6)
    assert_close(res.vertical_n, 7406.16, rtol=1e-6)


def test_fee_at_beta_clay_with_surcharge_and_adhesion_by_hand():
    # stiff clay, w = 1 m, d = 0.25 m, ρ = 60°, β = 45°, q = 5 kPa (γ 2000, c 100, c_a 25 kPa,
    # φ 5°, δ 8°): all four terms of F.
    cot_rho = 1.0 / math.tan(60 * DEG)       # 0.577350
    cot_beta = 1.0                           # cot 45°
    cot_bphi = 1.0 / math.tan(50 * DEG)      # 0.839100
    d_fac = math.cos(68 * DEG) + math.sin(68 * DEG) * cot_bphi     # 1.152606
    n_gamma = (cot_rho + cot_beta) / (2 * d_fac)                   # 0.684254
    n_c = (1 + cot_beta * cot_bphi) / d_fac                         # 1.595601
    n_a = (1 - cot_rho * cot_bphi) / d_fac                          # 0.447287
    n_q = 2 * n_gamma
    # F = w (γ g d² N_γ + c d N_c + q d N_q + c_a d N_a)
    #   = 838.78 + 39890.02 + 1710.63 + 2795.54 = 45234.98 N  (g = 9.80665 m/s²)
    force = (2000 * GRAVITY_M_S2 * 0.25**2 * n_gamma + 100e3 * 0.25 * n_c + 5e3 * 0.25 * n_q
             + 25e3 * 0.25 * n_a)
    assert_close(force, 45234.98, rtol=1e-6)
    res = fee_at_beta(SOIL_CLASSES["stiff_clay"], 1.0, 0.25, 60 * DEG, 45 * DEG, 5e3)
    assert_close(res.n_a, n_a, rtol=1e-12)
    assert_close(res.force_n, force, rtol=1e-12)
    assert_close(res.horizontal_n, force * math.sin(68 * DEG), rtol=1e-12)
    assert_close(res.vertical_n, force * math.cos(68 * DEG), rtol=1e-12)


def test_fee_loam_reference_cut_is_about_14_kn():
    # Reference: a 0.3 m deep × 1.2 m wide cut in loam ≈ 14 kN from FEE alone. At ρ = 45° we
    # get 13.6 kN (at ρ = 50°, 14.5 kN).
    res = fee(SOIL_CLASSES["loam"], 1.2, 0.3, 45 * DEG)
    assert_close(res.force_n, 14e3, rtol=0.05)
    assert_close(res.force_n, 13598, rtol=1e-3)
    assert 5 * DEG < res.beta_rad < 85 * DEG


@pytest.mark.parametrize("name", sorted(SOIL_CLASSES))
def test_fee_beta_is_the_minimiser(name):
    soil = SOIL_CLASSES[name]
    res = fee(soil, 1.2, 0.3, 50 * DEG, 2e3)
    for db in (-2 * DEG, -0.2 * DEG, 0.2 * DEG, 2 * DEG):
        other = fee_at_beta(soil, 1.2, 0.3, 50 * DEG, res.beta_rad + db, 2e3)
        assert other.force_n >= res.force_n * (1 - 1e-12)
    # and the grid search found the global minimum over 5–85°
    grid = [fee_at_beta(soil, 1.2, 0.3, 50 * DEG, b * DEG, 2e3).force_n
            for b in range(5, 86) if _admissible(soil, 50 * DEG, b * DEG)]
    assert res.force_n <= min(grid) * (1 + 1e-12)


def _admissible(soil, rake_rad, beta_rad):
    return (math.cos(rake_rad + soil.metal_friction_rad)
            + math.sin(rake_rad + soil.metal_friction_rad) / math.tan(beta_rad + soil.friction_rad)
            > 0.0)


def test_fee_zero_depth_is_zero():
    res = fee(SOIL_CLASSES["stiff_clay"], 1.2, 0.0, 45 * DEG)
    assert (res.force_n, res.horizontal_n, res.vertical_n) == (0.0, 0.0, 0.0)
    assert 5 * DEG <= res.beta_rad <= 85 * DEG


def test_fee_bad_inputs_name_the_argument():
    loam = SOIL_CLASSES["loam"]
    with pytest.raises(ValueError, match="width_m"):
        fee(loam, 0.0, 0.3, 45 * DEG)
    with pytest.raises(ValueError, match="depth_m"):
        fee(loam, 1.2, -0.1, 45 * DEG)
    with pytest.raises(ValueError, match="rake_rad"):
        fee(loam, 1.2, 0.3, 0.0)
    with pytest.raises(ValueError, match="surcharge_pa"):
        fee(loam, 1.2, 0.3, 45 * DEG, -1.0)
    with pytest.raises(ValueError, match="beta_rad"):
        fee_at_beta(loam, 1.2, 0.3, 45 * DEG, 95 * DEG)


@settings(max_examples=examples(60), deadline=None)
@given(depth_m=st.floats(0.02, 0.8), extra_m=st.floats(0.01, 0.3),
       rake_deg=st.floats(25.0, 90.0))
def test_fee_grows_with_depth_and_soil_strength(depth_m, extra_m, rake_deg):
    rake = rake_deg * DEG
    for name in SOIL_CLASSES:
        soil = SOIL_CLASSES[name]
        assert fee(soil, 1.2, depth_m + extra_m, rake).force_n > fee(soil, 1.2, depth_m,
                                                                       rake).force_n
    loam, medium, stiff = (fee(SOIL_CLASSES[n], 1.2, depth_m, rake).force_n
                           for n in ("loam", "medium_clay", "stiff_clay"))
    assert loam < medium < stiff


# --- the hot path against the FEE -------------------------------------------------------------


@pytest.mark.parametrize("name", sorted(SOIL_CLASSES))
def test_wrench_fee_table_matches_fee(name):
    model = _model(name)
    soil = model.realization.soil
    for depth in (0.05, 0.2, 0.45):
        for rake_deg in (22.5, 45.0, 63.3, 90.0):
            for heap in (0.0, 0.15):
                angle = -(180.0 - rake_deg) * DEG   # horizontal drag in −x: ρ = 180° + angle
                _drag(model, depth, angle_rad=angle, heap_m3=heap)
                b = model.breakdown()
                assert_close(b.rake_rad, rake_deg * DEG, atol=1e-12)
                ref = fee(soil, WIDTH_M, depth, rake_deg * DEG, b.surcharge_pa)
                assert_close(b.fee_n, ref.force_n, rtol=2e-3)


def test_surcharge_is_loose_heap_weight_over_heap_area():
    model = _model("loam")
    _drag(model, 0.3, heap_m3=0.3)
    soil = SOIL_CLASSES["loam"]
    # q = γ_loose g h, h = 0.3 m³ / (1.2 m × heap_length_m)
    h_m = 0.3 / (WIDTH_M * QUIET.heap_length_m)
    q_pa = soil.density_kg_m3 / soil.swell * GRAVITY_M_S2 * h_m
    assert_close(model.breakdown().surcharge_pa, q_pa, rtol=1e-12)


def test_wrench_components_by_hand_loam():
    # Nominal loam, 0.3 m, ρ = 45°, half-full bucket, no heap, 0.5 m/s (tanh(50) = 1).
    model = _model("loam")
    fx, fy, mz = _drag(model, 0.3, fill=0.5)
    b = model.breakdown()
    soil = SOIL_CLASSES["loam"]
    g, d = GRAVITY_M_S2, 0.3
    k0 = 1 - math.sin(soil.friction_rad)                              # Jaky
    side = 2 * d * QUIET.side_plate_length_m * (k0 * soil.density_kg_m3 * g * d / 2
                                                * math.tan(soil.metal_friction_rad))
    edge = (QUIET.edge_bearing_factor * (soil.cohesion_pa + soil.density_kg_m3 * g * d)
            * WIDTH_M * QUIET.edge_thickness_m)
    content = QUIET.content_friction * 0.5 * CAPACITY_M3 * soil.density_kg_m3 / soil.swell * g
    assert_close(b.side_n, side, rtol=1e-12)
    assert_close(b.edge_n, edge, rtol=1e-12)
    assert_close(b.content_n, content, rtol=1e-12)
    ref = fee(soil, WIDTH_M, d, 45 * DEG)
    cal = QUIET.calibration
    # drag in −x: tangential resistance along +x; V along −n̂ = −y (ρ+δ = 57° < 90°)
    assert_close(fx, cal * (ref.horizontal_n + side + edge + content), rtol=2e-3)
    assert_close(fy, -cal * ref.vertical_n, rtol=2e-3)
    assert mz == 0.0
    # the default calibration lands in Zelenin's 32–64 kN band for this cut (give or take)
    assert 28e3 < math.hypot(fx, fy) < 64e3


def test_stiff_clay_reaches_machine_scale_forces():
    model = _model("stiff_clay")
    f_03 = math.hypot(*_drag(model, 0.3, fill=0.5)[:2])
    f_04 = math.hypot(*_drag(model, 0.4, fill=0.5)[:2])
    assert 100e3 < f_03 < 140e3
    assert f_04 > f_03


@settings(max_examples=examples(40), deadline=None)
@given(depth_m=st.floats(0.01, 0.6), extra_m=st.floats(0.005, 0.2))
def test_wrench_grows_with_depth_and_strength(depth_m, extra_m):
    mags = {}
    for name in ("loam", "medium_clay", "stiff_clay"):
        model = _model(name)
        shallow = math.hypot(*_drag(model, depth_m)[:2])
        deep = math.hypot(*_drag(model, depth_m + extra_m)[:2])
        assert deep > shallow
        mags[name] = shallow
    assert mags["loam"] < mags["medium_clay"] < mags["stiff_clay"]


# --- wrench properties ------------------------------------------------------------------------


def test_wrench_exactly_zero_above_ground():
    model = _model("stiff_clay", params=SoilParams(), seed=3)
    for y in (0.0, 0.01, 1.0):
        assert model.wrench(5.0, y, -0.8, -0.3, ANGLE_45_RAD, 0.0, 0.9, 0.4, DT_S) == (
            0.0, 0.0, 0.0)


@settings(max_examples=examples(200), deadline=None)
@given(vdir=st.floats(-math.pi, math.pi), speed=st.floats(1e-4, 2.0),
       angle=st.floats(-math.pi, math.pi), depth=st.floats(1e-3, 0.6),
       fill=st.floats(0.0, 1.0), heap=st.floats(0.0, 0.5))
def test_wrench_opposes_velocity(vdir, speed, angle, depth, fill, heap):
    model = _model("medium_clay", params=SoilParams(rock_density_per_m=0.0), seed=1)
    vx, vy = speed * math.cos(vdir), speed * math.sin(vdir)
    fx, fy, _ = model.wrench(5.0, -depth, vx, vy, angle, 0.0, fill, heap, DT_S)
    assert fx * vx + fy * vy < 0.0
    # the resistance along the motion is at least the tangential FEE part
    b = model.breakdown()
    assert -(fx * vx + fy * vy) / speed >= b.scale * b.fee_horizontal_n * (1 - 1e-9)


def test_regularisation_at_tiny_speed_and_no_push_at_rest():
    model = _model("loam")
    full = _drag(model, 0.3, speed_m_s=0.5)
    for v in (1e-4, 1e-3, 5e-3, 2e-2):
        fx, fy, _ = _drag(model, 0.3, speed_m_s=v)
        ratio = math.tanh(v / QUIET.regularisation_speed_m_s)
        assert_close(fx, full[0] * ratio, rtol=1e-9)
        assert_close(fy, full[1] * ratio, rtol=1e-9)
        assert fx * (-v) <= 0.0
    assert _drag(model, 0.3, speed_m_s=0.0) == (0.0, 0.0, 0.0)


def test_normal_component_sign_follows_fee():
    model = _model("loam")
    # ρ = 45°, ρ + δ = 57° < 90°: the blade is drawn into the soil (Fy < 0)
    assert _drag(model, 0.3, angle_rad=ANGLE_45_RAD)[1] < 0.0
    # ρ = 90° (vertical blade), ρ + δ = 102° > 90°: pushed out of the soil (Fy > 0)
    assert _drag(model, 0.3, angle_rad=-90 * DEG)[1] > 0.0


def test_contents_and_heap_add_resistance():
    model = _model("loam")
    empty = _drag(model, 0.3)[0]
    half = _drag(model, 0.3, fill=0.5)[0]
    full = _drag(model, 0.3, fill=1.0)[0]
    heaped = _drag(model, 0.3, fill=1.0, heap_m3=0.3)[0]
    assert empty < half < full < heaped


# --- stochastic layers and determinism --------------------------------------------------------


def _scripted_drag(model, seconds=2.0):
    """A 2 s drag: descend to 0.35 m while moving −x at 0.6 m/s, bucket curling."""
    out = []
    x, y = 8.0, 0.05
    for k in range(round(seconds / DT_S)):
        t = k * DT_S
        vx, vy = -0.6, -0.35 if y > -0.35 else 0.0
        angle = -150 * DEG + 40 * DEG * t / seconds
        out.append(model.wrench(x, y, vx, vy, angle, 0.0, min(1.0, t / seconds), 0.0, DT_S))
        x += vx * DT_S
        y += vy * DT_S
    return out


def test_same_seed_identical_different_seed_differs():
    params = SoilParams(rock_density_per_m=2.0)
    a = _scripted_drag(_model("loam", params, seed=11))
    b = _scripted_drag(_model("loam", params, seed=11))
    c = _scripted_drag(_model("loam", params, seed=12))
    assert a == b                                  # bit-identical
    assert a != c
    assert max(abs(p[0] - q[0]) for p, q in zip(a, c)) > 100.0
    assert any(f != (0.0, 0.0, 0.0) for f in a)


def test_reset_replays_bit_identically():
    model = _model("sandy_loam", SoilParams(rock_density_per_m=2.0), seed=5)
    first = _scripted_drag(model)
    events = model.events
    model.reset()
    assert model.time_s == 0.0 and model.events == ()
    assert _scripted_drag(model) == first
    assert model.events == events


def test_per_run_draws_have_the_stated_spread():
    params = SoilParams()
    nominal = SOIL_CLASSES["medium_clay"]
    draws = [SoilRealization.draw(nominal, params, s, 0.0, 1.0, WIDTH_M, CAPACITY_M3).soil
             for s in range(300)]
    c = np.array([d.cohesion_pa for d in draws]) / nominal.cohesion_pa
    tphi = np.array([math.tan(d.friction_rad) for d in draws]) / math.tan(nominal.friction_rad)
    ca = np.array([d.adhesion_pa for d in draws]) / nominal.adhesion_pa
    assert_close(c.mean(), 1.0, atol=0.05)
    assert_close(c.std() / c.mean(), 0.30, atol=0.05)
    assert_close(tphi.mean(), 1.0, atol=0.02)
    assert_close(tphi.std(), 0.10, atol=0.02)
    assert np.allclose(ca, c)                      # adhesion follows cohesion
    assert len({d.cohesion_pa for d in draws}) == 300


def test_spatial_multiplier_statistics():
    # One long realisation: lognormal, mean 1, COV 0.2, exponential correlation 2 m.
    r = SoilRealization.draw("loam", SoilParams(), 7, 0.0, 3000.0, WIDTH_M, CAPACITY_M3)
    m = np.array(r.spatial_multiplier)
    assert_close(m.mean(), 1.0, atol=0.03)
    assert_close(m.std() / m.mean(), 0.2, atol=0.03)
    z = np.log(m) - np.log(m).mean()
    lag = round(2.0 / r.spatial_dx_m)
    rho = float(np.mean(z[:-lag] * z[lag:]) / np.mean(z * z))
    assert_close(rho, math.exp(-1.0), atol=0.06)
    # interpolation hits the nodes and clamps outside
    assert_close(r.spatial_multiplier_at(10 * r.spatial_dx_m), m[10], rtol=1e-12)
    assert r.spatial_multiplier_at(-5.0) == m[0]


@pytest.mark.parametrize("dt_s", [0.001, 0.004])
def test_time_noise_is_ou_with_tau_and_cov(dt_s):
    params = SoilParams()
    model = SoilModel.realize("loam", params, 21, 0.0, 1.0, WIDTH_M, CAPACITY_M3)
    n = round(400.0 / dt_s)          # 400 s = 2000 τ
    xs = np.empty(n)
    for k in range(n):
        model.wrench(0.5, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, dt_s)   # above ground
        xs[k] = model.noise_multiplier
    assert_close(xs.mean(), 1.0, atol=0.03)
    assert_close(xs.std() / xs.mean(), 0.15, atol=0.02)
    z = np.log(xs) - np.log(xs).mean()
    lag = round(params.noise_tau_s / dt_s)
    rho = float(np.mean(z[:-lag] * z[lag:]) / np.mean(z * z))
    assert_close(rho, math.exp(-1.0), atol=0.06)
    assert_close(model.time_s, 400.0, rtol=1e-9)


def _noise_path(dts) -> list[float]:
    """The noise multiplier after each call with the time steps ``dts`` (above ground)."""
    model = SoilModel.realize("loam", SoilParams(), 21, 0.0, 1.0, WIDTH_M, CAPACITY_M3)
    out = []
    for dt in dts:
        model.wrench(0.5, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, dt)
        out.append(model.noise_multiplier)
    return out


def test_time_noise_is_one_path_whatever_the_step():
    """The noise lives on its own grid (`NOISE_GRID_S`): 2 ms steps read every second grid point
    of the 1 ms path bit for bit, 0.5 ms steps read it at the grid points and lie between their
    neighbours in between, and an irregular skip lands on the same path."""
    g = NOISE_GRID_S
    fine = _noise_path([g] * 400)
    assert _noise_path([2 * g] * 200) == fine[1::2]
    half = _noise_path([g / 2] * 800)
    assert half[1::2] == fine
    for k in range(1, 399):
        lo, hi = sorted((fine[k - 1], fine[k]))
        assert lo * (1 - 1e-12) <= half[2 * k] <= hi * (1 + 1e-12)
    skipped = _noise_path([g] * 10 + [37 * g] + [g] * 3)
    assert_close(skipped[10], fine[46], rtol=1e-9)  # 37 ms in one call: grid point 47
    assert_close(skipped[-1], fine[49], rtol=1e-9)


def test_time_noise_tau_must_be_resolved_by_its_grid():
    with pytest.raises(ValueError, match="noise_tau_s"):
        SoilParams(noise_tau_s=0.5 * NOISE_TAU_MIN_S)


def test_zero_dt_leaves_noise_unchanged():
    model = _model("loam", SoilParams(), seed=2)
    before = model.noise_multiplier
    a = _drag(model, 0.3)
    after = model.noise_multiplier
    assert after != before                         # a real step advances the noise
    for _ in range(5):
        model.wrench(5.0, -0.3, -0.5, 0.0, ANGLE_45_RAD, 0.0, 0.0, 0.0, 0.0)
    assert model.noise_multiplier == after         # dt = 0 does not
    assert model.wrench(5.0, -0.3, -0.5, 0.0, ANGLE_45_RAD, 0.0, 0.0, 0.0, 0.0) == a


# --- rocks ------------------------------------------------------------------------------------


def test_rock_force_rise_and_dislodge():
    rock = Rock(x_m=4.0, y_m=-0.3, radius_m=0.1, break_force_n=60e3)
    model = _model("loam", rocks=[rock])
    plain = _model("loam")
    x, forces, plain_forces = 4.3, [], []
    while x > 3.5:
        forces.append(_drag(model, 0.3, x_m=x)[0])
        plain_forces.append(_drag(plain, 0.3, x_m=x)[0])
        x -= 0.5 * DT_S
    forces, plain_forces = np.array(forces), np.array(plain_forces)
    extra = forces - plain_forces
    assert extra.max() > 0.9 * rock.break_force_n       # the spring force built up ...
    assert extra.max() <= rock.break_force_n            # ... until the break force
    (event,) = model.events
    assert event.rock == rock and event.rock_index == 0
    assert event.force_n > rock.break_force_n
    k = int(np.argmax(extra))
    # broken loose, its force falls linearly over rock_release_m of travel (0.5 mm a step)
    steps = round(QUIET.rock_release_m / (0.5 * DT_S))
    assert np.all(np.diff(extra[k:k + steps]) < 0.0)
    assert_close(extra[k + 1] - extra[k + 2], rock.break_force_n / steps, rtol=1e-6)
    assert np.all(extra[k + steps + 1:] == 0.0)         # then the rock is gone
    assert model.rocks_in_place == ()
    # the rise is the contact spring, stiffness × penetration, pushing the tip back (+x):
    # two 0.5 mm steps deeper into the rock add stiffness × 1 mm
    first = int(np.nonzero(extra)[0][0])
    assert_close(extra[first + 2] - extra[first], QUIET.rock_stiffness_n_m * 1e-3, rtol=1e-6)


def test_strong_rock_stalls_and_keeps_pushing():
    rock = Rock(x_m=4.0, y_m=-0.3, radius_m=0.1, break_force_n=1e9)
    model = _model("loam", rocks=[rock])
    # tip stalled 5 mm inside the rock, with and without a commanded velocity
    for v in (0.0, -0.2, 0.0):
        fx, fy, _ = model.wrench(4.095, -0.3, v, 0.0, ANGLE_45_RAD, 0.0, 0.0, 0.0, DT_S)
        rock_fx = model.breakdown().rock_fx_n
        assert_close(rock_fx, QUIET.rock_stiffness_n_m * 0.005, rtol=1e-9)
        assert fx >= rock_fx
    assert model.events == ()


def test_rock_above_the_cut_acts_even_above_ground():
    rock = Rock(x_m=4.0, y_m=0.05, radius_m=0.1, break_force_n=1e9)
    model = _model("loam", rocks=[rock])
    fx, fy, _ = model.wrench(4.0, 0.0, 0.0, -0.1, ANGLE_45_RAD, 0.0, 0.0, 0.0, DT_S)
    assert fx == 0.0
    assert_close(fy, -QUIET.rock_stiffness_n_m * 0.05, rtol=1e-9)  # pushes tip down


def test_a_rock_meets_the_bucket_along_its_chord_with_the_moment_of_where_it_touches():
    """A rock under the chord (tool point → bucket joint) 0.6 m behind the tool point, 10 mm
    into it: with the chord it pushes out along the normal from the chord's nearest point, by
    stiffness × penetration, with the moment (q − tip) × F about the tool point; the tip alone
    (chord 0, the default) does not touch it. Where the tip is the nearest point the chord
    changes nothing, bit for bit."""
    tip_x, tip_y, phi = 4.0, 0.0, 150.0 * DEG  # joint → tip pointing up-left: the chord runs down-right
    e = (math.cos(phi), math.sin(phi))
    q = (tip_x - 0.6 * e[0], tip_y - 0.6 * e[1])  # the chord's point 0.6 m behind the tool point
    n = (e[1], -e[0])  # the chord's normal on the rock's side
    r = 0.1
    rock = Rock(x_m=q[0] - (r - 0.01) * n[0], y_m=q[1] - (r - 0.01) * n[1], radius_m=r, break_force_n=1e9)
    chorded = SoilModel(_model("loam", rocks=[rock]).realization, chord_m=1.47)
    fx, fy, mz = chorded.wrench(tip_x, tip_y, 0.0, 0.0, phi, -1.0, 0.0, 0.0, DT_S)  # surface below: no soil
    f = QUIET.rock_stiffness_n_m * 0.01
    assert_close((fx, fy), (f * n[0], f * n[1]), rtol=1e-6)
    assert_close(mz, (q[0] - tip_x) * fy - (q[1] - tip_y) * fx, rtol=1e-9)
    assert abs(mz) > 0.5 * f * 0.6
    bd = chorded.breakdown()
    assert (bd.rock_fx_n, bd.rock_fy_n, bd.rock_mz_nm) == (fx, fy, mz)
    assert _model("loam", rocks=[rock]).wrench(tip_x, tip_y, 0.0, 0.0, phi, -1.0, 0.0, 0.0, DT_S) == (0.0, 0.0, 0.0)
    # a rock ahead of the tip: the tip is the chord's nearest point
    ahead = Rock(x_m=tip_x + 0.09 * e[0], y_m=tip_y + 0.09 * e[1], radius_m=r, break_force_n=1e9)
    tip_only = _model("loam", rocks=[ahead]).wrench(tip_x, tip_y, 0.0, 0.0, phi, -1.0, 0.0, 0.0, DT_S)
    assert math.hypot(tip_only[0], tip_only[1]) > 0.5 * f
    assert SoilModel(_model("loam", rocks=[ahead]).realization, chord_m=1.47).wrench(
        tip_x, tip_y, 0.0, 0.0, phi, -1.0, 0.0, 0.0, DT_S) == tip_only
    with pytest.raises(ValueError, match="chord_m"):
        SoilModel(chorded.realization, chord_m=-1.0)


def test_poisson_rocks_placement():
    params = SoilParams(rock_density_per_m=2.0)
    counts = []
    for seed in range(20):
        r = SoilRealization.draw("loam", params, seed, 0.0, 50.0, WIDTH_M, CAPACITY_M3,
                                 ground_y_m=lambda x: 0.1 * x)
        counts.append(len(r.rocks))
        xs = [rk.x_m for rk in r.rocks]
        assert xs == sorted(xs)
        for rk in r.rocks:
            assert 0.0 <= rk.x_m <= 50.0
            depth = 0.1 * rk.x_m - rk.y_m
            assert rk.radius_m - 1e-12 <= depth <= params.rock_max_depth_m + 1e-12
            assert params.rock_radius_min_m <= rk.radius_m <= params.rock_radius_max_m
            assert params.rock_break_min_n <= rk.break_force_n <= params.rock_break_max_n
    assert_close(np.mean(counts), 100.0, rtol=0.1)


def test_rocks_stream_independent_of_field_extent():
    params = SoilParams(rock_density_per_m=1.0)
    a = SoilRealization.draw("loam", params, 4, 0.0, 10.0, WIDTH_M, CAPACITY_M3)
    b = SoilRealization.draw("loam", dataclasses.replace(params, spatial_cell_m=0.1), 4, 0.0,
                             10.0, WIDTH_M, CAPACITY_M3)
    assert a.rocks == b.rocks and a.soil == b.soil
    assert a.spatial_multiplier != b.spatial_multiplier


def test_realize_bad_inputs_name_the_argument():
    with pytest.raises(ValueError, match="seed"):
        SoilModel.realize("loam", QUIET, -1, 0.0, 1.0, WIDTH_M, CAPACITY_M3)
    with pytest.raises(ValueError, match="x_max_m"):
        SoilModel.realize("loam", QUIET, 0, 1.0, 1.0, WIDTH_M, CAPACITY_M3)
    with pytest.raises(ValueError, match="width_m"):
        SoilModel.realize("loam", QUIET, 0, 0.0, 1.0, 0.0, CAPACITY_M3)
    with pytest.raises(ValueError, match="capacity_m3"):
        SoilModel.realize("loam", QUIET, 0, 0.0, 1.0, WIDTH_M, -1.0)
    with pytest.raises(ValueError, match="unknown soil class"):
        SoilModel.realize("mud", QUIET, 0, 0.0, 1.0, WIDTH_M, CAPACITY_M3)


# -- blade_force: the model as a soil-bin test would see it


def _blade_parts(soil, w, d, rake, travel):
    """The terms `blade_force` must add up: calibration × (FEE with the pile's surcharge + blunt
    edge), from `fee` (the offline path) and the edge's bearing formula."""
    p = S.SoilParams()
    s = S.soil_class(soil)
    heap = s.swell * w * d * travel
    q = s.density_kg_m3 / s.swell * S.GRAVITY_M_S2 * heap / (w * p.heap_length_m)
    r = S.fee(s, w, d, rake, surcharge_pa=q)
    edge = p.edge_bearing_factor * (s.cohesion_pa + s.density_kg_m3 * S.GRAVITY_M_S2 * d) * w * min(d, p.edge_thickness_m)
    return p.calibration * (r.horizontal_n + edge), -p.calibration * r.vertical_n


@settings(max_examples=examples(40), deadline=None)
@given(st.sampled_from(["loose_sand", "loam", "stiff_clay"]), st.floats(0.2, 2.0), st.floats(0.02, 0.4),
       st.floats(math.radians(25.0), math.radians(88.0)), st.floats(0.0, 3.0))
def test_blade_force_is_fee_with_the_piles_surcharge_and_the_edge(soil, w, d, rake, travel):
    """At a speed far above the regularisation's v₀ the blade's force is the plant's FEE path:
    the offline `fee` (β minimised) with the surcharge of everything cut so far piled ahead, plus
    the blunt edge, times the calibration. The plant reads G(ρ, t) from a table (0.5° × 1/64
    cells, linear): agreement to 1e-3."""
    h, v = S.blade_force(soil, w, d, rake, travel, 1.0)
    h_ref, v_ref = _blade_parts(soil, w, d, rake, travel)
    assert h == pytest.approx(h_ref, rel=1e-3) and v == pytest.approx(v_ref, rel=1e-3, abs=1e-3 * h_ref)


def test_the_pile_ahead_of_the_blade_raises_the_draft_and_speed_only_regularises():
    """The surcharge grows with the travel (the draft rises monotonically: +10 % after 1 m on
    loam 10 cm deep at 45°); the model's speed dependence is tanh(v / v₀) alone — no rate
    effect above a few cm/s, which soil-bin data show (docs/simulator.md)."""
    drafts = [S.blade_force("loam", 1.0, 0.1, math.radians(45.0), t, 0.5)[0] for t in (0.0, 0.5, 1.0, 2.0)]
    assert drafts == sorted(drafts) and drafts[2] > 1.05 * drafts[0]
    v0 = S.SoilParams().regularisation_speed_m_s
    slow = S.blade_force("loam", 1.0, 0.1, math.radians(45.0), 1.0, 0.5 * v0)[0]
    assert slow == pytest.approx(math.tanh(0.5) * drafts[2], rel=1e-12)
    assert S.blade_force("loam", 1.0, 0.1, math.radians(45.0), 1.0, 2.0)[0] == drafts[2]


@pytest.mark.parametrize(("kw", "field"), [({"width_m": 0.0}, "width_m"), ({"depth_m": math.nan}, "depth_m"),
                                           ({"travel_m": -1.0}, "travel_m"), ({"speed_mps": 0.0}, "speed_mps"),
                                           ({"rake_rad": 4.0}, "rake_rad")])
def test_blade_force_names_a_bad_argument(kw, field):
    args = {"width_m": 1.0, "depth_m": 0.1, "rake_rad": 0.8, "travel_m": 0.0, "speed_mps": 0.5} | kw
    with pytest.raises(ValueError, match=f"^{field} "):
        S.blade_force("loam", **args)


# Makange, Ji, Nyalala, Sunusi & Opiyo (2021), "Prediction of precise subsoiling based on
# analytical method, discrete element simulation and experimental data from soil bin", Sci. Rep.
# 11:11082, doi:10.1038/s41598-021-90682-w, Table 4: a 0.26 m rectangular subsoiler blade at 23°
# to the ground in a clay soil bin (1667.7 kg/m³, moisture 10.8–11.2 %). (speed km/h, depth m,
# measured horizontal N, vertical N pulling the tool down.) The numbers as transcribed from the
# open-access text (PMC8155074) in public research notes; not checked against the paper here.
MAKANGE_2021 = (
    (1.0, 0.15, 1235.24, 490.22), (1.0, 0.20, 1905.15, 740.51), (1.0, 0.30, 3381.81, 1390.34),
    (2.0, 0.15, 1296.55, 500.23), (2.0, 0.20, 1934.67, 750.91), (2.0, 0.30, 3389.01, 1401.90),
    (2.5, 0.15, 1312.11, 510.50), (2.5, 0.20, 1941.32, 760.45), (2.5, 0.30, 3417.52, 1410.11),
)


def test_blade_force_against_a_measured_soil_bin():
    """The model against Makange et al. (2021, Table 4; `MAKANGE_2021`), with the soil strength
    the paper's DEM took (c = 10 kPa, friction tan φ = 0.45, soil–steel tan δ = 0.55; the paper
    measured no continuum strength, so these are assumptions), no pile (travel 0): the draft
    within 0.75–1.4× the measured at every depth and speed, the vertical force downward and
    within 0.75–1.4×. What it does not hold (docs/simulator.md): the draft's depth trend is
    flatter than measured (× 1.84 from 0.15 to 0.30 m against × 2.74: the blunt edge's bearing
    term hardly grows with depth), and the measured 1–6 % rise with speed is absent."""
    clay = S.SoilClass("makange_clay", 1667.7, 10e3, math.atan(0.45), math.atan(0.55), 0.0, 1.25)
    for kmh, depth, h_meas, v_meas in MAKANGE_2021:
        h, v = S.blade_force(clay, 0.26, depth, math.radians(23.0), 0.0, kmh / 3.6)
        assert 0.75 <= h / h_meas <= 1.4, (kmh, depth, h, h_meas)
        assert v < 0.0 and 0.75 <= -v / v_meas <= 1.4, (kmh, depth, v, v_meas)


@settings(max_examples=examples(50), deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.05, 0.5), st.floats(-0.8, 0.8))
def test_the_soil_force_scales_with_the_lip_contact(contact, depth, vy):
    """κ (`sim.terrain.lip_contact`) scales every soil term; κ = 1 is the default."""
    a, b = _model(), _model()
    full = a.wrench(5.0, -depth, -0.5, vy, ANGLE_45_RAD, 0.0, 0.4, 0.1, DT_S)
    assert full == b.wrench(5.0, -depth, -0.5, vy, ANGLE_45_RAD, 0.0, 0.4, 0.1, DT_S, 1.0)
    part = _model().wrench(5.0, -depth, -0.5, vy, ANGLE_45_RAD, 0.0, 0.4, 0.1, DT_S, contact)
    assert_close(part[0], contact * full[0], rtol=1e-12, atol=1e-9)
    assert_close(part[1], contact * full[1], rtol=1e-12, atol=1e-9)
