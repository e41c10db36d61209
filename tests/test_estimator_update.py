"""The force estimator's measurement rows and bookkeeping, each against its formula in the
module docstring of `controller.estimator` (rows built at a seeded pose and checked term by
term; the filter's prediction and its guards on short runs)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import kinematics as K
from controller import estimator as E
from controller.estimator import EstimatorConfig
from controller.estimator import init as estimator_init
from controller.estimator import step as estimator_step
from controller.sensing import SensingConfig
from controller.sensing import init as sensing_init
from controller.sensing import step as convert
from kinematics.friction import CylinderFriction

from conftest import assert_close
from test_estimator import DT_S, T3, W0, good_poses, measurement

M = K.default_machine()
Q = good_poses(M, W0, 1, seed=4)[0]
SC = SensingConfig(M, control_period_s=DT_S)


def _sensed(k=0, seed=1, q=Q, wrench=W0):
    s, _ = convert(SC, sensing_init(SC), measurement(M, k, q, wrench, np.random.default_rng(seed)))
    return s


def test_the_rows_are_the_torque_balance_less_the_seal_friction():
    """z_i = g_i − (f_i − F_i(L̇_i))·dL_i/dq_i + inertia_i with L̇_i = dL_i/dq_i·q̇_i, each
    cylinder with its own friction law and rate; h_i = (J0i, J1i, 1); r_i = (dL_i/dq_i σ_f,i)²
    + σ_dyn,i². Without gravity, g_i = 0."""
    fr = (CylinderFriction(coulomb_n=3e3, viscous_n_s_per_m=1e4), CylinderFriction(coulomb_n=2e3, viscous_n_s_per_m=3e4),
          CylinderFriction(coulomb_n=1e3, viscous_n_s_per_m=5e4))
    forces, qd, inertial, dyn = (2.1e5, -1.3e5, 4.2e4), (0.05, -0.11, 0.27), (310.0, -120.0, 45.0), (9e6, 2.25e6, 2.5e5)
    for gravity in (True, False):
        cfg = EstimatorConfig(M, sample_period_s=DT_S, friction=fr, gravity=gravity)
        t = cfg.pose_terms(*Q)
        hs, zs, rs, used, pseudo = E._rows(cfg, forces, t, 0.0, inertial, qd, dyn)
        arms = (t.arm1_m, t.arm2_m, t.arm3_m)
        grav = (t.grav1_nm, t.grav2_nm, t.grav3_nm) if gravity else (0.0, 0.0, 0.0)
        want = [grav[i] - (forces[i] - fr[i].force_n(arms[i] * qd[i])) * arms[i] + inertial[i] for i in range(3)]
        assert_close(zs, want, rtol=1e-12, what="z")
        assert hs == [(t.j00, t.j10, 1.0), (t.j01, t.j11, 1.0), (t.j02, t.j12, 1.0)]
        sf = cfg.force_sigma_n()
        assert_close(rs, [(arms[i] * sf[i]) ** 2 + dyn[i] for i in range(3)], rtol=1e-12, what="r")
        assert used == [True, True, True] and pseudo == []


def test_the_pseudo_rows_of_two_and_of_one_cylinder():
    """Two cylinders: Mz = 0 with σ_Mz,pseudo; one: also u × F = −u_y Fx + u_x Fy = 0 with
    σ_⊥,pseudo, u opposite to the digging force at γ from the tangent; without a tangent, no u
    row."""
    cfg = EstimatorConfig(M, sample_period_s=DT_S, digging_angle_rad=0.3, pseudo_moment_sigma_nm=700.0,
                          pseudo_perp_sigma_n=900.0)
    t = cfg.pose_terms(*Q)
    two = E._rows(cfg, (math.nan, 1e5, 2e4), t, 0.4, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), cfg._dyn_sq)
    assert two[3] == [False, True, True] and two[4] == ["Mz=0"]
    assert two[0][2:] == [(0.0, 0.0, 1.0)] and two[1][2:] == [0.0] and two[2][2:] == [700.0**2]
    one = E._rows(cfg, (math.nan, math.nan, 2e4), t, 0.4, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), cfg._dyn_sq)
    a = 0.4 + 0.3 + math.pi
    assert one[3] == [False, False, True] and one[4] == ["Mz=0", "u×F=0"]
    assert one[0][1] == (0.0, 0.0, 1.0)
    assert_close(one[0][2], (-math.sin(a), math.cos(a), 0.0), rtol=1e-12, atol=1e-15, what="u×F row")
    assert one[1][1:] == [0.0, 0.0] and one[2][1:] == [700.0**2, 900.0**2]
    none = E._rows(cfg, (math.nan, math.nan, 2e4), t, math.nan, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), cfg._dyn_sq)
    assert none[4] == ["Mz=0"] and len(none[0]) == 2


def test_a_row_without_a_finite_positive_variance_or_beyond_the_reading_limit_is_left_out():
    """A cylinder whose R_ii is 0 (no moment arm, no model noise), between 0 and 1, or infinite
    (an absurd arm with no force), or whose |b_i| is beyond 10⁹ N·m, is left out, and the others
    are used; |b_i| exactly 10⁹ N·m is a reading."""
    cfg = EstimatorConfig(M, sample_period_s=DT_S, gravity=False)
    t = cfg.pose_terms(*Q)
    zero = (0.0, 0.0, 0.0)
    dyn = (0.0, 1e6, 1e6)
    out = E._rows(cfg, (1e5, 1e5, 1e5), t._replace(arm1_m=0.0), 0.0, zero, zero, dyn)
    assert out[3] == [False, True, True]
    tiny = 0.5 / cfg.force_sigma_n()[0]  # (arm σ_f)² = 0.25
    out = E._rows(cfg, (1e5, 1e5, 1e5), t._replace(arm1_m=tiny), 0.0, zero, zero, dyn)
    assert out[3] == [True, True, True] and out[2][0] == pytest.approx(0.25)
    out = E._rows(cfg, (0.0, 1e5, 1e5), t._replace(arm1_m=1e306), 0.0, zero, zero, dyn)
    assert out[3] == [False, True, True]
    out = E._rows(cfg, (-1e9, 1e5, 1e5), t._replace(arm1_m=1.0), 0.0, zero, zero, dyn)
    assert out[3] == [True, True, True] and out[1][0] == 1e9
    out = E._rows(cfg, (-2e9, 1e5, 1e5), t._replace(arm1_m=1.0), 0.0, zero, zero, dyn)
    assert out[3] == [False, True, True]


@pytest.mark.parametrize("backend", ["scalar", "filterpy"])
def test_the_prediction_adds_q_per_state(backend):
    """Predict only (no valid cylinder): P grows by Q = diag(q_F², q_F², q_M²)·Δt a tick, with
    q_F ≠ q_M, the mean stays."""
    cfg = EstimatorConfig(M, sample_period_s=DT_S, force_rate_noise_n_per_sqrt_s=2e3, moment_rate_noise_nm_per_sqrt_s=7e3,
                          backend=backend)
    s = _sensed()._replace(ram_force_n=(math.nan,) * 3)
    es = estimator_init(cfg)
    e0, es = estimator_step(cfg, es, s, Q, 0.0, False)
    e1, _ = estimator_step(cfg, es, s, Q, 0.0, False)
    grow = np.diag(np.array(e1.covariance) - np.array(e0.covariance))
    assert_close(grow, (2e3**2 * DT_S, 2e3**2 * DT_S, 7e3**2 * DT_S), rtol=1e-9, what="ΔP diagonal")
    assert e1.wrench == e0.wrench == (0.0, 0.0, 0.0) and e1.nis_dof == 0 and math.isnan(e1.nis)


def test_the_scalar_prediction_adds_each_entry_of_q_to_its_own_state():
    """P ← P + diag(q) on a full symmetric P with three different entries of q (the filter's own
    Q has q_F²Δt for both Fx and Fy, which cannot tell their entries apart); the off-diagonal
    entries are kept, P stays symmetric."""
    a = np.random.default_rng(7).normal(size=(3, 3))
    P = a @ a.T
    qd = (1.5, 20.0, 300.0)
    got = E._predict_scalar(tuple(P.ravel().tolist()), qd)
    assert_close(got, (P + np.diag(qd)).ravel(), rtol=1e-15, what="predicted P")
    assert (got[1], got[2], got[5]) == (got[3], got[6], got[7])


@pytest.mark.parametrize("bad", [0, 1, 2])
@pytest.mark.parametrize("model", [True, False])
def test_any_joint_angle_not_a_number_makes_the_step_predict_only(bad, model):
    """With or without the gravity and inertia terms (without them a row's b_i may be a number
    at a pose half known, its Jacobian row is not)."""
    cfg = EstimatorConfig(M, sample_period_s=DT_S, gravity=model, dynamics=model)
    q = tuple(math.nan if i == bad else v for i, v in enumerate(Q))
    e, _ = estimator_step(cfg, estimator_init(cfg), _sensed(), q, 0.0, False)
    assert e.used == (False, False, False) and e.nis_dof == 0 and math.isnan(e.nis) and e.wrench == (0.0, 0.0, 0.0)
    assert e.reason is None  # nothing was computed to be non-finite: predicting is all it did


@pytest.mark.parametrize("bad", [math.inf, -math.inf])
def test_an_infinite_joint_angle_makes_the_step_predict_only(bad):
    """The step never raises on plain floats (its docstring): an angle of ±inf is not finite, so
    the step predicts only and makes no pose record of it (the pose kernel's cos(±inf) raises)."""
    cfg = EstimatorConfig(M, sample_period_s=DT_S)
    for i in range(3):
        q = tuple(bad if k == i else v for k, v in enumerate(Q))
        e, _ = estimator_step(cfg, estimator_init(cfg), _sensed(), q, 0.0, False)
        assert e.used == (False, False, False) and e.nis_dof == 0 and e.wrench == (0.0, 0.0, 0.0), (i, e)


def test_the_tare_is_taken_only_when_the_caller_says_empty():
    """Not passing ``empty`` is not empty: no tare; passing it, the tare counts from
    `TARE_SETTLE_S` on."""
    cfg = EstimatorConfig(M, sample_period_s=DT_S)
    s = _sensed()
    es = estimator_init(cfg)
    tared = es
    n = round(E.TARE_SETTLE_S / DT_S) + 5
    for _ in range(n):
        _, es = estimator_step(cfg, es, s, Q, 0.0, False)
        _, tared = estimator_step(cfg, tared, s, Q, 0.0, False, empty=True)
    assert es.tare_ticks == 0 and es.tare_n == 0.0
    assert tared.tare_ticks == 5


def test_the_filterpy_back_end_predicts_only_without_rows():
    """The filterpy back end with no row: the prediction, NaN NIS, as the scalar one."""
    a = EstimatorConfig(M, sample_period_s=DT_S, backend="filterpy")
    b = EstimatorConfig(M, sample_period_s=DT_S, backend="scalar")
    s = _sensed()._replace(ram_force_n=(math.nan,) * 3)
    ea, _ = estimator_step(a, estimator_init(a), s, Q, 0.0, False)
    eb, _ = estimator_step(b, estimator_init(b), s, Q, 0.0, False)
    assert math.isnan(ea.nis) and ea.nis_dof == 0
    assert_close(ea.covariance, eb.covariance, rtol=1e-12, what="predicted covariance")
    assert ea.wrench == eb.wrench


def test_used_cylinders_and_valid_forces():
    """The cylinders used are those whose ram force is a number (the sensed sample's)."""
    cfg = EstimatorConfig(M, sample_period_s=DT_S)
    for valid in ((True, False, True), (False, True, False), T3):
        s = _sensed()
        s = s._replace(ram_force_n=tuple(f if v else math.nan for f, v in zip(s.ram_force_n, valid)))
        e, _ = estimator_step(cfg, estimator_init(cfg), s, Q, 0.0, False)
        assert e.used == valid


# -- the weighing and the carry check at their limits

def _carry(cfg, payload_kg, n, wrench=(0.0, 0.0, 0.0), seed=14):
    from test_estimator import run as run_digs

    q = good_poses(M, (0.0, 0.0, 0.0), 1, seed=13)[0]
    return run_digs(M, q, lambda k: wrench, n, seed=seed, cfg=cfg, carrying=True, payload_kg=payload_kg)


def test_the_payload_range_is_per_cubic_metre_of_heaped_capacity():
    """2500 and −350 kg per m³ of the bucket's heaped capacity (2975 and −417 kg in the default
    1.19 m³ bucket) are inside −450 … 2700 kg/m³: weighed, nothing said."""
    cfg = EstimatorConfig(M, sample_period_s=DT_S)
    for per_m3 in (2500.0, -350.0):
        ests = _carry(cfg, per_m3 * M.bucket_capacity_m3, 150)
        assert all(e.reason is None for e in ests), (per_m3, next(e.reason for e in ests if e.reason))
        assert abs(ests[-1].payload_kg - per_m3 * M.bucket_capacity_m3) < 100.0


def test_the_carry_check_starts_once_the_weighing_has_settled_at_a_long_period():
    """At a 0.25 s period `WEIGH_SETTLE_S` is one tick: an impossible payload is reported from the
    second carried tick on, not the first."""
    cfg = EstimatorConfig(M, sample_period_s=0.25)
    ests = _carry(cfg, 3500.0 * M.bucket_capacity_m3, 4)
    assert [e.reason is not None for e in ests] == [False, True, True, True]
    assert all(e.reason.where == "pressures" for e in ests[1:])


def test_the_carry_checks_force_limit_is_inclusive():
    """A mean F̂x of exactly ±the limit is inside it (``-limit <= mean <= limit``); a limit one
    step below |mean F̂x| names it. With a weighing memory of one tick the mean is the tick's own
    F̂x, so the limit (``carry_force_limit_frac`` × the bucket cylinder's force at the working
    pressure) is set to exactly |F̂x| on the judging tick (a force found for which some
    fraction gives that product exactly), for a positive and a negative F̂x."""
    def exact_frac(fx_n):
        f = abs(fx_n) / (M.working_pressure_pa * M.cylinders[2].cap_area_m2)
        for step in range(12):  # f, then its neighbours outward
            g = f
            for _ in range(step // 2 + step % 2):
                g = math.nextafter(g, math.inf if step % 2 else -math.inf)
            if EstimatorConfig(M, sample_period_s=DT_S, carry_force_limit_frac=g)._carry_fx_n == abs(fx_n):
                return g
        return None

    base = EstimatorConfig(M, sample_period_s=DT_S, payload_time_constant_s=DT_S)
    k = 2 * base._weighed_ticks - 1  # the first tick the check judges
    for sign in (1.0, -1.0):
        for size in (4e3, 3.5e3, 2.5e3, 2e3, 3e3, 4.5e3):
            fx = _carry(base, 1500.0, k + 1, wrench=(sign * size, 0.0, 0.0))[k].wrench[0]
            frac = exact_frac(fx)
            if frac is not None and fx * sign > 0.0:
                break
        assert frac is not None and fx * sign > 0.0, sign  # the premise: a limit of exactly |F̂x|
        at = EstimatorConfig(M, sample_period_s=DT_S, payload_time_constant_s=DT_S, carry_force_limit_frac=frac)
        e = _carry(at, 1500.0, k + 1, wrench=(sign * size, 0.0, 0.0))[k]
        assert e.wrench[0] == fx and e.reason is None, (sign, e.reason)
        below = EstimatorConfig(M, sample_period_s=DT_S, payload_time_constant_s=DT_S,
                                carry_force_limit_frac=math.nextafter(frac, 0.0))
        assert below._carry_fx_n < abs(fx)
        e = _carry(below, 1500.0, k + 1, wrench=(sign * size, 0.0, 0.0))[k]
        assert e.reason is not None and "mean Fx" in e.reason.detail, (sign, e.reason)


def test_the_carry_checks_text_gives_the_mean_and_the_limit_in_kn():
    """The carry check's detail: the mean F̂x and the limit in kN to one decimal (a mean of
    ≈ 12.0548 kN — with a one-tick weighing memory the judging tick's own F̂x — and a limit of
    6.0503 kN, each a few parts in 10⁴ past a rounding edge, so that each figure depends on its
    scale)."""
    frac = 6050.3 / (M.working_pressure_pa * M.cylinders[2].cap_area_m2)
    cfg = EstimatorConfig(M, sample_period_s=DT_S, payload_time_constant_s=DT_S, carry_force_limit_frac=frac)
    k = 2 * cfg._weighed_ticks - 1  # the first tick the check judges
    e = _carry(cfg, 1500.0, k + 1, wrench=(11340.0, 0.0, 0.0))[k]
    assert 12050.0 < e.wrench[0] < 12060.0, e.wrench  # the premise: the mean just past 12.05 kN
    assert e.reason.detail == ("mean Fx +12.1 kN while carried clear of the soil (> 6.1 kN):"
                               " a transducer's offset or drift"), e.reason


def test_the_payload_range_is_inclusive():
    """A weighed payload of exactly either end of ``payload_range_kg_per_m3`` × the heaped
    capacity is plausible; an end one step inside it names the payload. With a one-tick weighing
    memory the payload is the judging tick's own −F̂y/g, and an end is set to give it exactly (a
    per-m³ figure found whose product with the capacity is that payload)."""
    def exact_per_m3(kg):
        f = kg / M.bucket_capacity_m3
        for step in range(12):  # f, then its neighbours outward
            g = f
            for _ in range(step // 2 + step % 2):
                g = math.nextafter(g, math.inf if step % 2 else -math.inf)
            if g * M.bucket_capacity_m3 == kg:
                return g
        return None

    base = EstimatorConfig(M, sample_period_s=DT_S, payload_time_constant_s=DT_S)
    k = 2 * base._weighed_ticks - 1  # the first tick the check judges
    for load in (1500.0, 1400.0, 1600.0, 1300.0, 1700.0):
        kg = _carry(base, load, k + 1)[k].payload_kg
        per_m3 = exact_per_m3(kg)
        if per_m3 is not None:
            break
    assert per_m3 is not None  # the premise: an end of exactly the weighed payload
    for ends, said in (((per_m3, 2700.0), False), ((-450.0, per_m3), False),
                       ((math.nextafter(per_m3, math.inf), 2700.0), True), ((-450.0, math.nextafter(per_m3, 0.0)), True)):
        cfg = EstimatorConfig(M, sample_period_s=DT_S, payload_time_constant_s=DT_S, payload_range_kg_per_m3=ends)
        e = _carry(cfg, load, k + 1)[k]
        assert e.payload_kg == kg and (e.reason is not None) == said, (ends, e.reason)
        assert not said or "weighed payload" in e.reason.detail, e.reason


def test_a_weighing_memory_of_one_tick_is_the_latest_tick():
    """τ_payload of one period: the weighed payload is each tick's own −F̂y/g (no tare)."""
    cfg = EstimatorConfig(M, sample_period_s=DT_S, payload_time_constant_s=DT_S)
    ests = _carry(cfg, 1500.0, 20)
    assert_close([e.payload_kg for e in ests], [-e.wrench[1] / K.G_ACC for e in ests], rtol=1e-12, what="payload")


# -- the configuration

def test_the_prior_is_zero_with_the_configured_sigmas():
    cfg = EstimatorConfig(M, initial_sigma_n=123e3, initial_sigma_nm=45e3)
    st = estimator_init(cfg)
    assert st.x == (0.0, 0.0, 0.0)
    assert st.P == (123e3**2, 0.0, 0.0, 0.0, 123e3**2, 0.0, 0.0, 0.0, 45e3**2)


def test_config_messages_say_what_was_expected_and_what_came():
    with pytest.raises(ValueError) as e:
        EstimatorConfig("default")
    assert str(e.value) == "machine: expected a kinematics.Machine, got str"
    with pytest.raises(ValueError) as e:
        EstimatorConfig(M, jerk_density=[0.0, 2.0, 2.0])
    assert str(e.value) == "jerk_density: expected 3 finite numbers > 0, got [0.0, 2.0, 2.0]"
    with pytest.raises(ValueError) as e:
        EstimatorConfig(M, rate_jerk_density=[20.0, 0.0, 50.0])
    assert str(e.value) == "rate_jerk_density: expected 3 finite numbers > 0, got [20.0, 0.0, 50.0]"
    with pytest.raises(ValueError) as e:
        EstimatorConfig(M, pressure_noise_pa=0.0, dynamics_torque_nm=(0.0, 1.0, 1.0))
    assert str(e.value) == "pressure_noise_pa, dynamics_torque_nm: R would be singular (all zero)"
    with pytest.raises(ValueError, match="^payload_range_kg_per_m3: "):
        EstimatorConfig(M, payload_range_kg_per_m3=(100.0, 100.0))


def test_config_accepts_what_its_parameters_allow():
    """σ_dyn of the IMU path zero or below one; triples as 1-d arrays; a friction that is zero
    on every cylinder is no friction (None)."""
    assert EstimatorConfig(M, dynamics_torque_imu_nm=(0.0, 0.0, 0.0))._dyn_imu_sq == (0.0, 0.0, 0.0)
    assert EstimatorConfig(M, dynamics_torque_imu_nm=(0.5, 0.5, 0.5))._dyn_imu_sq == (0.25, 0.25, 0.25)
    cfg = EstimatorConfig(M, dynamics_torque_nm=np.array([3000.0, 1500.0, 500.0]), jerk_density=np.array([0.5, 2.0, 2.0]))
    assert cfg._dyn_sq == (9e6, 2.25e6, 2.5e5)
    assert EstimatorConfig(M, friction=(CylinderFriction(),) * 3).friction is None


def test_the_joint_rate_observers_take_the_estimators_period_and_densities():
    cfg = EstimatorConfig(M, sample_period_s=0.005, jerk_density=(1.0, 3.0, 3.0), rate_jerk_density=(30.0, 60.0, 70.0))
    assert cfg.motion.sample_period_s == 0.005
    assert cfg.motion.jerk_density == (1.0, 3.0, 3.0) and cfg.motion.rate_jerk_density == (30.0, 60.0, 70.0)


def test_one_update_is_the_kalman_update_of_the_rows():
    """Without the inertia term (``dynamics=False``) one step from the prior is the textbook
    update of its rows: P⁻ = P₀ + Q, x = P⁻Hᵀ(HP⁻Hᵀ + R)⁻¹ z (x₀ = 0), z_i = g_i − f_i dL_i/dq_i."""
    cfg = EstimatorConfig(M, sample_period_s=DT_S, dynamics=False)
    s = _sensed()
    e, _ = estimator_step(cfg, estimator_init(cfg), s, Q, 0.0, False)
    hs, zs, rs, _, _ = E._rows(cfg, s.ram_force_n, cfg.pose_terms(*Q), 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), cfg._dyn_sq)
    H, z, R = np.array(hs), np.array(zs), np.diag(rs)
    P = np.array(estimator_init(cfg).P).reshape(3, 3) + np.diag(cfg._q_diag)
    x = P @ H.T @ np.linalg.solve(H @ P @ H.T + R, z)
    assert_close(e.wrench, x, rtol=1e-9, atol=1e-6, what="wrench after one update")


def test_the_weighed_payload_replaces_the_cuts_estimate_once_the_weighing_has_settled():
    """The inertia term takes ``contents_kg`` until the bucket has been carried for
    `WEIGH_SETTLE_S` (25 ticks at 100 Hz), the weighed payload from then on: from a state 24
    carried ticks in, the contents change the estimate; from one 25 ticks in, they do not."""
    cfg = EstimatorConfig(M, sample_period_s=DT_S)
    settle = round(E.WEIGH_SETTLE_S / DT_S)
    s = _sensed()
    _, base = estimator_step(cfg, estimator_init(cfg), s, Q, 0.0, False)
    moving = base.motion._replace(qd=(0.1, -0.15, 0.2), qdd=(0.5, -0.7, 0.9))
    for carried, same in ((settle - 1, False), (settle, True)):
        st = base._replace(motion=moving, carried_ticks=carried, payload_kg=800.0)
        a, _ = estimator_step(cfg, st, s, Q, 0.0, True, contents_kg=3000.0)
        b, _ = estimator_step(cfg, st, s, Q, 0.0, True, contents_kg=math.nan)  # the weighed payload throughout
        assert (a.wrench == b.wrench) is same, carried


def test_with_seal_friction_the_rows_take_the_observers_rates():
    """With a friction law the step subtracts F(L̇) at the observers' joint rates: from a moving
    state the estimate differs from the frictionless one (and nothing raises)."""
    fr = (CylinderFriction(coulomb_n=3e3, viscous_n_s_per_m=1e4),) * 3
    s = _sensed()
    plain = EstimatorConfig(M, sample_period_s=DT_S)
    rough = EstimatorConfig(M, sample_period_s=DT_S, friction=fr)
    _, st = estimator_step(plain, estimator_init(plain), s, Q, 0.0, False)
    st = st._replace(motion=st.motion._replace(qd=(0.1, -0.15, 0.2)))
    a, _ = estimator_step(plain, st, s, Q, 0.0, False)
    b, _ = estimator_step(rough, st, s, Q, 0.0, False)
    assert all(math.isfinite(v) for v in b.wrench) and a.wrench != b.wrench


def test_each_back_end_is_the_one_named():
    """``backend="filterpy"`` is filterpy's predict and update on the rows (exactly); the scalar
    back end keeps P exactly symmetric (its six unique entries), with one, two or three rows."""
    from filterpy.kalman import predict, update

    pattern = [T3, (False, True, True), (False, False, True)]
    for backend in ("filterpy", "scalar"):
        cfg = EstimatorConfig(M, sample_period_s=DT_S, backend=backend, dynamics=False)
        es = estimator_init(cfg)
        for k in range(9):
            s = _sensed(k, seed=k)
            valid = pattern[k % 3]
            s = s._replace(ram_force_n=tuple(f if v else math.nan for f, v in zip(s.ram_force_n, valid)))
            e, new = estimator_step(cfg, es, s, Q, 0.4, False)
            P = np.array(e.covariance)
            if backend == "scalar":
                assert (P == P.T).all(), k
            else:
                hs, zs, rs, _, _ = E._rows(cfg, s.ram_force_n, cfg.pose_terms(*Q), 0.4, (0.0, 0.0, 0.0),
                                           es.motion.qd, cfg._dyn_sq)
                x0, P0 = predict(np.array(es.x), np.array(es.P).reshape(3, 3), np.eye(3), np.diag(cfg._q_diag))
                x1, P1 = update(x0, P0, np.array(zs), np.diag(rs), np.array(hs))
                assert e.wrench == tuple(x1.tolist()) and new.P == tuple(P1.ravel().tolist()), k
            es = new


def test_a_non_finite_update_keeps_the_prediction_and_says_so():
    """An update whose result is not finite (a prior of σ = 1e154 N: P H overflows) is dropped:
    the state is the predicted prior, the estimate says ``estimator: non_finite``, no rows, no
    cylinder used, NIS NaN; the next tick starts from that prediction."""
    cfg = EstimatorConfig(M, sample_period_s=DT_S, initial_sigma_n=1e154)
    prior = estimator_init(cfg)
    e, st = estimator_step(cfg, prior, _sensed(), Q, 0.0, False)
    assert (e.reason.where, e.reason.kind) == ("estimator", "non_finite")
    assert e.wrench == (0.0, 0.0, 0.0) and st.x == prior.x
    qf, _, qm = cfg._q_diag
    assert st.P == tuple(p + q for p, q in zip(prior.P, (qf, 0.0, 0.0, 0.0, qf, 0.0, 0.0, 0.0, qm)))
    assert e.used == (False, False, False) and e.nis_dof == 0 and math.isnan(e.nis) and e.pseudo == ()


def test_without_a_path_tangent_the_digging_force_is_taken_along_x():
    """A NaN path tangent (no plan yet, or none known) leaves the wrench estimate as it is and
    resolves the digging force against the +x direction: P and γ are `digging_force` of the
    estimated wrench at tangent 0."""
    from kinematics.statics import digging_force

    cfg = EstimatorConfig(M, sample_period_s=DT_S)
    e, _ = estimator_step(cfg, estimator_init(cfg), _sensed(), Q, math.nan, False)
    assert (e.digging_force_n, e.digging_angle_rad) == digging_force(e.wrench, 0.0)


def test_imu_rates_without_stamps_do_not_raise():
    """A sensed sample built by a caller with finite IMU rates and no IMU stamps (sensing
    itself gives a finite rate only with its stamp): the estimator steps, the motion observer
    taking the samples as of the tick (age 0), and the wrench stays finite."""
    cfg = EstimatorConfig(M, sample_period_s=DT_S)
    s = _sensed()._replace(imu_rate_rad_s=(0.0, 0.0, 0.0))
    assert all(math.isnan(t) for t in s.imu_stamp_s)
    est, _ = estimator_step(cfg, estimator_init(cfg), s, Q, 0.0, False)
    assert all(math.isfinite(v) for v in est.wrench)
