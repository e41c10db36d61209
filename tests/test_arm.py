"""Front-linkage dynamics (sim/arm.py): mass matrix, Coriolis terms, energy, statics at rest."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import MACHINES, assert_close, examples, joint_fractions, pose_at, seeded_poses
from hypothesis import given, settings
from hypothesis import strategies as st

import kinematics as K
from kinematics.fused import PoseTerms
from kinematics.geometry import fourbar_rates
from sim.arm import NO_LOAD, ArmModel, ArmState, RamLaw, ToolLoad

GEOM_FIELDS = PoseTerms._fields

DT_S = 1e-3


@pytest.fixture(params=MACHINES, scope="module")
def arm(request) -> ArmModel:
    return ArmModel(K.shipped_machine(request.param))


def _body_state(m: K.Machine, q):
    """CoG positions of boom, stick, bucket and the absolute body angles, from kinematics'
    pin positions and the MassModel's body-frame CoGs (independent of sim.arm)."""
    P = K.pin_positions(m, q)
    ms = m.mass
    th = (q[0], q[0] + q[1], q[0] + q[1] + q[2])
    out = []
    for origin, (cx, cy), t in (
        (P.boom_joint, (ms.boom_x, ms.boom_y), th[0]),
        (P.stick_joint, (ms.stick_x, ms.stick_y), th[1]),
        (P.bucket_joint, (ms.bucket_x, ms.bucket_y), th[2]),
    ):
        c, s = math.cos(t), math.sin(t)
        out.append((origin[0] + c * cx - s * cy, origin[1] + s * cx + c * cy))
    return out, th


# ------------------------------------------------------------------------------------ geometry


@pytest.mark.parametrize("name", MACHINES)
@settings(max_examples=examples(60), deadline=None)
@given(frac=joint_fractions(), payload=st.floats(0.0, 3000.0))
def test_fused_geometry_matches_kinematics(name, frac, payload):
    m = K.shipped_machine(name)
    arm = ArmModel(m)
    q = pose_at(m, frac)
    g = dict(zip(GEOM_FIELDS, arm.pose_terms(*q)))
    t = K.fk_jac(m.linkage, *q)
    assert_close([g[f] for f in GEOM_FIELDS[:9]], t[:9], rtol=1e-12, atol=1e-12, what="fk_jac")
    assert_close([g["length1_m"], g["length2_m"], g["length3_m"]], K.ram_lengths(m, q), rtol=1e-12, what="ram lengths")
    assert_close([g["arm1_m"], g["arm2_m"], g["arm3_m"]], K.moment_arms(m, q), rtol=1e-10, atol=1e-12, what="moment arms")
    grav = [g[f"grav{i}_nm"] + payload * g[f"payload{i}_nm_per_kg"] for i in (1, 2, 3)]
    assert_close(grav, K.gravity_torques(m, q, payload), rtol=1e-10, atol=1e-6, what="gravity")
    _, _, w_r, _, _, w_l = fourbar_rates(m.linkage, q[2])
    assert_close([g["rocker_rate"], g["link_rate"]], [w_r, w_l], rtol=1e-10, atol=1e-12, what="four-bar rates")


# ------------------------------------------------------------------------------------ mass matrix


@pytest.mark.parametrize("name", MACHINES)
@settings(max_examples=examples(100), deadline=None)
@given(frac=joint_fractions(), payload=st.floats(0.0, 5000.0))
def test_mass_matrix_symmetric_positive_definite(name, frac, payload):
    m = K.shipped_machine(name)
    q = pose_at(m, frac)
    M = np.array(ArmModel(m).mass_matrix(q, payload))
    assert_close(M, M.T, rtol=0.0, atol=0.0, what="symmetry")
    eig = np.linalg.eigvalsh(M)
    assert eig.min() > 0.0, f"M not positive definite at q={q}: eigenvalues {eig}"
    np.linalg.cholesky(M)


def test_kinetic_energy_matches_body_velocities(arm):
    """½ q̇ᵀ M q̇ = Σ ½ m v_cog² + ½ I ω², v_cog by central differences of CoG positions."""
    m = arm.machine
    rng = np.random.default_rng(11)
    payload = 800.0
    masses = (m.mass.boom_kg, m.mass.stick_kg, m.mass.bucket_kg + payload)
    inertia = (arm.inertia_kgm2[0], arm.inertia_kgm2[1], (m.mass.bucket_kg + payload) * arm.length_m[2] ** 2 / 12.0)
    for q in seeded_poses(m, 20, seed=3):
        qd = rng.uniform(-0.5, 0.5, 3)
        h = 1e-6
        p_plus, th = _body_state(m, q + h * qd)
        p_minus, _ = _body_state(m, q - h * qd)
        w = (qd[0], qd[0] + qd[1], qd[0] + qd[1] + qd[2])
        t_bodies = 0.0
        for k in range(3):
            vx = (p_plus[k][0] - p_minus[k][0]) / (2 * h)
            vy = (p_plus[k][1] - p_minus[k][1]) / (2 * h)
            t_bodies += 0.5 * masses[k] * (vx * vx + vy * vy) + 0.5 * inertia[k] * w[k] ** 2
        assert_close(arm.kinetic_energy(tuple(q), tuple(qd), payload), t_bodies, rtol=1e-7, what="kinetic energy")


def test_bias_torques_are_the_lagrangian_velocity_terms(arm):
    """C(q, q̇) q̇ = Ṁ q̇ − ½ ∂(q̇ᵀ M q̇)/∂q, both from finite differences of M."""
    m = arm.machine
    rng = np.random.default_rng(5)
    for q in seeded_poses(m, 15, seed=8):
        qd = rng.uniform(-0.6, 0.6, 3)
        h = 1e-6
        M = lambda x: np.array(arm.mass_matrix(tuple(x), 500.0))  # noqa: E731
        mdot = (M(q + h * qd) - M(q - h * qd)) / (2 * h)
        grad = np.array([(qd @ M(q + h * e) @ qd - qd @ M(q - h * e) @ qd) / (2 * h) for e in np.eye(3)])
        expected = mdot @ qd - 0.5 * grad
        assert_close(arm.bias_torques(tuple(q), tuple(qd), 500.0), expected, rtol=1e-5, atol=1e-3, what="C q̇")


def test_step_uses_the_mass_matrix(arm):
    """From rest under extra ram forces Δf: q̇⁺ = Δt M⁻¹ (∂L/∂q ∘ Δf) (one step, no bias)."""
    m = arm.machine
    for q in seeded_poses(m, 10, seed=2):
        q = tuple(q)
        f0 = K.ram_forces_for_wrench(m, q, (0.0, 0.0, 0.0), payload_kg=300.0)
        df = np.array([2e4, -1e4, 5e3])
        s = arm.step(ArmState(q, (0.0, 0.0, 0.0)), tuple(f0 + df), (0.0, 0.0, 0.0), 300.0, DT_S)
        expected = DT_S * np.linalg.solve(np.array(arm.mass_matrix(q, 300.0)), np.array(K.moment_arms(m, q)) * df)
        assert_close(s.qd, expected, rtol=1e-9, atol=1e-15, what="q̇ after one step")
        assert_close(s.q, np.array(q) + DT_S * expected, rtol=1e-12, atol=1e-15, what="q after one step")


def _reference_step(arm, q, qd, f0, c, w0, Kt, payload, dt):
    """The step the module docstring states, solved with numpy:
    (M + Δt (diag(c r²) + J_xyᵀ K J_xy)) q̇⁺ = M q̇ + Δt (r∘f0 − g + Jᵀ F0 − C q̇)."""
    m = arm.machine
    M = np.array(arm.mass_matrix(q, payload))
    r = np.array(K.moment_arms(m, q))
    J = K.jacobian(m, q)
    A = M + dt * (np.diag(np.asarray(c) * r * r) + J[:2].T @ np.asarray(Kt) @ J[:2])
    tau = r * np.asarray(f0) - np.array(K.gravity_torques(m, q, payload)) + J.T @ np.asarray(w0) - np.array(arm.bias_torques(q, qd, payload))
    v = np.linalg.solve(A, M @ np.asarray(qd) + dt * tau)
    return np.asarray(q) + dt * v, v


def test_advance_is_the_stated_implicit_step(arm):
    """Ram damping, a non-symmetric tool-point damping matrix, velocities and payload: the hot
    path equals a numpy solve of the stated linear system."""
    m = arm.machine
    rng = np.random.default_rng(21)
    for q in seeded_poses(m, 20, seed=9):
        # stay clear of the stops so that no joint is held
        q = tuple(np.clip(q, np.array(m.q_min) + 0.05, np.array(m.q_max) - 0.05))
        qd = tuple(rng.uniform(-0.3, 0.3, 3))
        payload = float(rng.uniform(0.0, 2000.0))
        f0 = tuple(np.array(K.ram_forces_for_wrench(m, q, (0.0, 0.0, 0.0), payload_kg=payload)) + rng.uniform(-2e4, 2e4, 3))
        c = tuple(rng.uniform(0.0, 1e6, 3))
        w0 = tuple(rng.uniform(-2e4, 2e4, 3))
        a, b = rng.uniform(0.0, 2e6), rng.uniform(-1e6, 1e6)
        Kt = ((a, -b), (b, a))
        load = ToolLoad(*w0, kxx=Kt[0][0], kxy=Kt[0][1], kyx=Kt[1][0], kyy=Kt[1][1])
        out = arm.advance(arm.pose_terms(*q), q, qd, RamLaw(*f0, *c), load, payload, DT_S)
        q_ref, v_ref = _reference_step(arm, q, qd, f0, c, w0, Kt, payload, DT_S)
        assert_close(out[3:], v_ref, rtol=1e-9, atol=1e-12, what="q̇⁺")
        assert_close(out[:3], q_ref, rtol=1e-12, atol=1e-14, what="q⁺")


def test_the_step_records_keep_their_field_order():
    """`RamLaw` and `ToolLoad` travel the plant step as plain tuples in their fields' order
    (`sim.hydraulics.Hydraulics.begin_step`, `sim.plant.SimMachine.step`): the force law's f0
    then c, and the wrench then K row by row."""
    import inspect

    from sim.hydraulics import HydraulicParams, Hydraulics
    from sim.plant import SimMachine

    assert RamLaw._fields == ("f01_n", "f02_n", "f03_n", "c1_n_s_per_m", "c2_n_s_per_m", "c3_n_s_per_m")
    assert ToolLoad._fields == ("fx_n", "fy_n", "mz_nm", "kxx", "kxy", "kyx", "kyy")
    assert NO_LOAD == (0.0,) * 7
    m = K.shipped_machine("default")
    h = Hydraulics(m, HydraulicParams(), 0.002)
    h.reset(K.ram_forces_for_wrench(m, m.q_ref, (0.0, 0.0, 0.0)))
    law = RamLaw(*h.begin_step(0.0, 0.0, 0.0))
    assert law == (*h._f0, *h._cd)
    assert "load = (fx, fy, mz, kxx, kxy, kyx, kyy)\n" in inspect.getsource(SimMachine.step)


def test_one_joint_on_its_stop_matches_the_general_path(arm):
    """A joint driven into its stop lands on it at rest, and the step is the constrained solve of
    `_stopped` on the stated linear system (M, g, C q̇ from the kinematics reference functions)."""
    from sim import arm as arm_mod

    m = arm.machine
    rng = np.random.default_rng(4)
    for i in range(3):
        for end in (0, 1):
            q = list(m.q_ref)
            q[i] = m.q_max[i] - 1e-7 if end else m.q_min[i] + 1e-7
            q = tuple(q)
            hold = np.array(K.ram_forces_for_wrench(m, q, (0.0, 0.0, 0.0)))
            push = np.zeros(3)
            r = K.moment_arms(m, q)[i]
            push[i] = 2e5 * (1.0 if (r > 0) == bool(end) else -1.0)  # drive joint i into its stop
            qd = rng.uniform(-0.05, 0.05, 3)
            qd[i] = 0.0
            qd = tuple(qd)
            f0 = tuple(hold + push)
            out = arm.advance(arm.pose_terms(*q), q, qd, RamLaw(*f0, 0.0, 0.0, 0.0), NO_LOAD, 0.0, DT_S)
            stop = m.q_max[i] if end else m.q_min[i]
            assert out[i] == stop and out[3 + i] == 0.0
            # the general path, from the same linear system
            M = np.array(arm.mass_matrix(q))
            tau = np.array(K.moment_arms(m, q)) * np.array(f0) - np.array(K.gravity_torques(m, q)) - np.array(arm.bias_torques(q, qd))
            b = M @ np.array(qd) + DT_S * tau
            ref = arm_mod._stopped(tuple(map(tuple, M)), tuple(b), q, tuple(np.linalg.solve(M, b)), m.q_min, m.q_max, DT_S)
            assert_close(out, ref, rtol=1e-9, atol=1e-12, what=f"joint {i} on its {'upper' if end else 'lower'} stop")


def test_held_joints_prescribe_their_velocity_to_the_free_rows():
    """`_stopped` against numpy: the held joints get the velocity that lands them on the stop,
    the free ones solve their own rows A_ff v_f = b_f − A_fh v_h; held joints end at rest."""
    from sim import arm as arm_mod

    rng = np.random.default_rng(12)
    lo, hi = (-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)
    dt = 0.1
    for held in ((0,), (1,), (2,), (0, 1), (0, 2), (1, 2)):
        for _ in range(5):
            X = rng.normal(size=(3, 3))
            A = X @ X.T + 3.0 * np.eye(3) + 0.3 * rng.normal(size=(3, 3))  # not symmetric
            q = rng.uniform(-0.5, 0.5, 3)
            # unconstrained velocities: the held joints overshoot a stop, the free ones stay inside
            qd = rng.uniform(-1.0, 1.0, 3)
            for i in held:
                qd[i] = rng.choice((-1.0, 1.0)) * rng.uniform(16.0, 20.0)
            b = A @ qd
            free = [i for i in range(3) if i not in held]
            v = np.zeros(3)
            for i in held:
                v[i] = ((hi[i] if qd[i] > 0 else lo[i]) - q[i]) / dt
            v[free] = np.linalg.solve(A[np.ix_(free, free)], b[free] - A[np.ix_(free, held)] @ v[list(held)])
            if np.any(np.abs(q[free] + dt * v[free]) > 1.0):
                continue  # a free joint would reach a stop too: another case
            out = arm_mod._stopped(tuple(map(tuple, A)), tuple(b), tuple(q), tuple(qd), lo, hi, dt)
            want_q = q + dt * v
            want_v = v.copy()
            for i in held:
                want_q[i] = hi[i] if qd[i] > 0 else lo[i]
                want_v[i] = 0.0
            assert_close(out[:3], want_q, rtol=1e-12, atol=1e-12, what=f"q⁺, held {held}")
            assert_close(out[3:], want_v, rtol=1e-9, atol=1e-12, what=f"q̇⁺, held {held}")


# ------------------------------------------------------------------------------------ energy

# Semi-implicit Euler conserves a modified energy; the drift of T + V over 1 s at 1 ms stays
# below this fraction of the peak kinetic energy (measured ≈ 6e-4 on the default machine).
ENERGY_TOL_FRAC = 5e-3


def _swing(arm: ArmModel, q0, qd0, forces, seconds: float, payload: float = 0.0):
    m = arm.machine
    s = ArmState(tuple(q0), tuple(qd0))

    def energy(st: ArmState) -> float:
        work = sum(f * L for f, L in zip(forces, K.ram_lengths(m, st.q)))  # potential of constant ram forces
        return arm.energy(st.q, st.qd, payload) - work

    e0 = energy(s)
    t_peak = arm.kinetic_energy(s.q, s.qd, payload)
    worst = 0.0
    for k in range(round(seconds / DT_S)):
        s = arm.step(s, forces, (0.0, 0.0, 0.0), payload, DT_S)
        if k % 20 == 0:
            K.check_joint_range(m, s.q)  # never at a stop: a free swing
            t_peak = max(t_peak, arm.kinetic_energy(s.q, s.qd, payload))
            worst = max(worst, abs(energy(s) - e0))
    return worst, t_peak


@pytest.mark.parametrize("name", MACHINES)
def test_energy_conserved_swinging_about_the_holding_forces(name):
    """Constant gravity-holding ram forces of q_ref (a conservative load, V_ram = −Σ f L),
    started off equilibrium with a push: T + V_gravity − Σ f L is conserved."""
    m = K.shipped_machine(name)
    arm = ArmModel(m, stops=False)
    payload = 0.3 * m.bucket_capacity_m3 * 1500.0  # a third-full bucket of soil, kg
    f = K.ram_forces_for_wrench(m, m.q_ref, (0.0, 0.0, 0.0), payload_kg=payload)
    qd0 = (0.05, -0.05, 0.15)
    worst, t_peak = _swing(arm, m.q_ref, qd0, f, 1.0, payload=payload)
    assert t_peak >= arm.kinetic_energy(m.q_ref, qd0, payload) > 0.0  # the push set it swinging
    assert worst <= ENERGY_TOL_FRAC * t_peak, f"energy drift {worst:.3g} J vs peak T {t_peak:.3g} J"


@pytest.mark.parametrize("name", MACHINES)
def test_energy_conserved_in_free_fall(name):
    """No ram forces at all: the linkage falls under gravity for 0.3 s; T + V is conserved."""
    m = K.shipped_machine(name)
    arm = ArmModel(m, stops=False)
    worst, t_peak = _swing(arm, m.q_ref, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.3)
    assert t_peak > 100.0
    assert worst <= ENERGY_TOL_FRAC * t_peak, f"energy drift {worst:.3g} J vs peak T {t_peak:.3g} J"


# ------------------------------------------------------------------------------------ statics


@pytest.mark.parametrize("name", MACHINES)
def test_holding_forces_keep_the_arm_at_rest(name):
    """Constant holding forces balance the arm exactly. Such an equilibrium need not be stable
    (constant ram forces have no stiffness), so round-off grows like e^(λt): 0.2 s keeps the
    light mini's drift (λ ≈ 20 /s at some poses) far below the 1e-9 checked."""
    m = K.shipped_machine(name)
    arm = ArmModel(m)
    # a digging load of 20 % of the rated bucket force and a three-quarter-full bucket
    p = 0.2 * K.max_tool_force(m, "bucket").force_n
    loaded = ((-p, p / 3.0, p * 0.05), 0.75 * m.bucket_capacity_m3 * 1500.0)
    for q in seeded_poses(m, 5, seed=4):
        for wrench, payload in (((0.0, 0.0, 0.0), 0.0), loaded):
            f = K.ram_forces_for_wrench(m, tuple(q), wrench, payload_kg=payload)
            s = ArmState(tuple(q), (0.0, 0.0, 0.0))
            for _ in range(200):
                s = arm.step(s, f, wrench, payload, DT_S)
            assert_close(s.q, q, rtol=0.0, atol=1e-9, what="q after 0.2 s at rest")
            assert_close(s.qd, (0.0, 0.0, 0.0), rtol=0.0, atol=1e-9, what="q̇ after 0.2 s at rest")


def test_end_stops_clamp_the_joint(arm):
    """Ram forces far beyond gravity drive every cylinder to its stroke end; it stops there."""
    m = arm.machine
    q = m.q_ref
    hold = K.ram_forces_for_wrench(m, q, (0.0, 0.0, 0.0))
    for sign in (1.0, -1.0):
        f = tuple(h + sign * 3e5 for h in hold)
        s = ArmState(q, (0.0, 0.0, 0.0))
        for _ in range(4000):
            s = arm.step(s, f, (0.0, 0.0, 0.0), 0.0, DT_S)
        lengths = K.ram_lengths(m, s.q)
        for i, c in enumerate(m.cylinders):
            end = c.length_max_m if sign > 0 else c.length_min_m
            assert_close(lengths[i], end, rtol=0.0, atol=1e-9, what=f"{c.name} at its stroke end")
            assert s.qd[i] == 0.0 or math.copysign(1.0, s.qd[i] * K.moment_arms(m, s.q)[i]) != sign


def test_step_is_deterministic(arm):
    m = arm.machine
    f = tuple(x * 1.1 for x in K.ram_forces_for_wrench(m, m.q_ref, (0.0, 0.0, 0.0)))
    runs = []
    for _ in range(2):
        s = ArmState(m.q_ref, (0.0, 0.1, -0.1))
        traj = []
        for _ in range(300):
            s = arm.step(s, f, (1e3, -2e3, 0.0), 100.0, DT_S)
            traj.append(s)
        runs.append(traj)
    assert runs[0] == runs[1]
