"""Valve-controlled hydraulic cylinders: normalised valve command → ram force.

At digging speeds a valve-controlled cylinder behaves like a velocity servo
(``docs/sources.md``, "Hydraulics"). Per function i, per plant step:

    u ∈ [−1, 1] → dead band:     s = sign(u) (|u| − d) / (1 − d) for |u| > d, else 0   (d = 10 %)
              → flow demand:    Q_i = s_i Q_max,i
              → pump sharing:   Q_i ← Q_i · Q_pump / Σ|Q_j|   when Σ|Q_j| > Q_pump
              → transport delay of n = round(delay / Δt) steps (ring buffer)
              → first-order lag: Q̄ ← Q̄ + (1 − e^{−Δt/τ}) (Q_delayed − Q̄)
              → v_ref = Q̄ / A_cap (extending), Q̄ / A_rod (retracting)

The force follows from the compressibility of the oil, as a spring–damper between the
reference motion and the rod:

    ḟ_s = K_h (v_ref − L̇),    f = f_s + c_h (v_ref − L̇),    K_h = β_e (A_cap²/V_cap + A_rod²/V_rod)

with V the chamber volumes at mid-stroke plus the hose volume. c_h stands for the valve's
flow–pressure coefficient (seal friction proper, on L̇ itself, is the scenario's
``[plant.friction]``, applied by `sim.plant`); it acts on the velocity error, so a cylinder
moving steadily at v_ref carries no viscous force (its pressures are the static ones) and a
valve at rest holds the load without sag. c_h = 2 ζ √(K_h m_eff), m_eff = M_ii / r_i² at the
reference pose (the single-joint mass reflected to the rod). The arm takes the damping
implicitly (`sim.arm`), so the pair integrates stably at 1 and 2 ms (docs/simulator.md).

Relief: the force is limited so that neither chamber exceeds its relief pressure:
``f ∈ [p_back A_cap − p_rod,max A_rod, p_cap,max A_cap − p_back A_rod]``. A chamber fed by
the pump (the lagged flow Q̄ runs into it, beyond `FED_FLOW_FRAC` of the function's largest
flow) is limited by the main relief
(the machine's ``working_pressure_pa``); a chamber shut in by the closed spool, or on the
return side, by the port relief (``holding_pressure_pa``) — as ISO 6015 rates a working
cylinder at working pressure and the holding ones at holding pressure. A blocked cylinder
therefore stalls with its pressure at relief: the relief valve passes the flow, f stays at
the limit and the spring state is held there (no wind-up).

Chamber pressures from f: the return side sits at the back pressure p_back, the loaded side
carries the rest,

    f ≥ f₀ = p_back (A_cap − A_rod):  p_rod = p_back,  p_cap = (f + p_back A_rod) / A_cap
    f <  f₀:                          p_cap = p_back,  p_rod = (p_back A_cap − f) / A_rod

so f = p_cap A_cap − p_rod A_rod exactly (the switch is at f₀ rather than 0 so that the
pressures are continuous). Pump-pressure-dependent flow (orifice law) and engine power
limits are not modelled: up to relief the servo delivers v_ref.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from kinematics import Machine
from kinematics.machine import REF_20T_CAP_AREA_M2 as REF_CAP_AREA_M2
from kinematics.machine import REF_20T_PUMP_FLOW_M3_S as REF_PUMP_FLOW_M3_S


# A chamber counts as fed by the pump while the lagged flow into it exceeds this fraction of the
# function's largest flow (the lag's tail after the spool closes still feeds it).
FED_FLOW_FRAC = 1e-4


#: A ram counts as at relief (`Hydraulics.at_relief`) within this fraction of its force limit:
#: 0.5 % (0.17 MPa at 34.3 MPa), smaller than a relief valve's pressure override (a valve at
#: full flow sits some per cent above its cracking pressure), larger than the round-off-scale
#: jitter of a force held on its limit.
RELIEF_BAND_FRAC = 0.005


class HydraulicsError(ValueError):
    """Invalid hydraulic parameters; the message names the field."""


@dataclass(frozen=True, slots=True)
class HydraulicParams:
    """Constants of the valve + cylinder model (defaults for any machine size).

    Parameters
    ----------
    bulk_modulus_pa : float
        Effective bulk modulus β_e of the oil, Pa (≈ 1 GPa, reference "Hydraulics").
    line_volume_frac : float
        Oil in the hoses and valve passages per chamber, as a fraction of the cylinder's
        cap-side swept volume A_cap·stroke. 0.5 puts the default machine's boom and stick
        modes at ≈ 1.5–5 Hz loaded ("a few Hz") and the light bucket's at ≈ 7–20 Hz.
    back_pressure_pa : float
        Pressure of the return side (return line, filter, cooler), Pa: 0.7 MPa.
    deadband : float
        Dead band of the spool as a fraction of travel (10 %).
    delay_s : float
        Transport delay of the valve response (pilot line and spool), s: 0.06.
    lag_s : float
        Time constant of the first-order flow lag, s: 0.12.
    damping_ratio : float
        ζ of each cylinder–load pair at the reference pose, unloaded bucket: 0.5.
    pump_flow_m3_s : float or None
        Total pump flow, m³/s. None: 2 × 214.5 L/min scaled by the machine's total cap area
        relative to the CAT 320 (same cylinder speeds at any size).
    function_flow_frac : tuple of 3 float
        Largest flow of each function as a fraction of the pump flow: boom and stick combine
        both pumps (1.0), the bucket gets one (0.5).
    """

    bulk_modulus_pa: float = 1.0e9
    line_volume_frac: float = 0.5
    back_pressure_pa: float = 0.7e6
    deadband: float = 0.10
    delay_s: float = 0.06
    lag_s: float = 0.12
    damping_ratio: float = 0.5
    pump_flow_m3_s: float | None = None
    function_flow_frac: tuple[float, float, float] = (1.0, 1.0, 0.5)

    def __post_init__(self) -> None:
        def check(name: str, v: float, lo: float, lo_open: bool, hi: float = math.inf) -> None:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise HydraulicsError(f"{name}: must be a finite number, got {v!r}")
            if (v <= lo if lo_open else v < lo) or v > hi:
                raise HydraulicsError(f"{name}: must be {'>' if lo_open else '≥'} {lo:g}" + (f" and ≤ {hi:g}" if hi < math.inf else "") + f", got {v!r}")

        check("bulk_modulus_pa", self.bulk_modulus_pa, 0.0, True)
        check("line_volume_frac", self.line_volume_frac, 0.0, False)
        check("back_pressure_pa", self.back_pressure_pa, 0.0, False)
        check("deadband", self.deadband, 0.0, False, 0.9)
        check("delay_s", self.delay_s, 0.0, False)
        check("lag_s", self.lag_s, 0.0, False)
        check("damping_ratio", self.damping_ratio, 0.0, False)
        if self.pump_flow_m3_s is not None:
            check("pump_flow_m3_s", self.pump_flow_m3_s, 0.0, True)
        fr = tuple(self.function_flow_frac)
        if len(fr) != 3:
            raise HydraulicsError(f"function_flow_frac: expected 3 values (boom, stick, bucket), got {fr!r}")
        for i, v in enumerate(fr):
            check(f"function_flow_frac[{i}]", v, 0.0, True)
        object.__setattr__(self, "function_flow_frac", fr)


@dataclass(frozen=True, slots=True)
class CylinderConstants:
    """Derived constants of one hydraulic function (all ``count`` cylinders together)."""

    name: str
    cap_area_m2: float
    rod_area_m2: float
    stiffness_n_m: float  # K_h
    damping_n_s_m: float  # c_h
    flow_max_m3_s: float
    f_max_hold_n: float  # cap side at port relief, rod side at back pressure
    f_max_work_n: float  # cap side at main relief
    f_min_hold_n: float  # rod side at port relief, cap side at back pressure
    f_min_work_n: float  # rod side at main relief
    natural_freq_hz: float  # √(K_h / m_eff) / 2π at the reference pose


@dataclass(frozen=True, slots=True)
class HydraulicConstants:
    """Everything derived from a machine and `HydraulicParams` for one step size."""

    params: HydraulicParams
    dt_s: float
    cylinders: tuple[CylinderConstants, CylinderConstants, CylinderConstants]
    pump_flow_m3_s: float
    delay_steps: int
    lag_alpha: float  # 1 − exp(−Δt/τ)
    p_work_pa: float
    p_hold_pa: float
    p_back_pa: float


def hydraulic_constants(
    machine: Machine,
    params: HydraulicParams = HydraulicParams(),
    dt_s: float = 1e-3,
    effective_mass_kg: Sequence[float] | None = None,
) -> HydraulicConstants:
    """Derive the per-cylinder constants (stiffness, damping, flows, force limits).

    Parameters
    ----------
    machine : kinematics.Machine
    params : HydraulicParams
    dt_s : float
        Plant step, s (sets the delay in steps and the lag factor).
    effective_mass_kg : sequence of 3 float, optional
        Mass reflected to each rod, kg, for the damping; default M_ii(q_ref) / r_i(q_ref)² of
        `sim.arm.ArmModel` with an empty bucket.
    """
    if not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and dt_s > 0.0):
        raise HydraulicsError(f"dt_s: must be a finite number > 0, got {dt_s!r}")
    if effective_mass_kg is None:
        from kinematics import moment_arms

        from .arm import ArmModel

        M = ArmModel(machine).mass_matrix(machine.q_ref)
        r = moment_arms(machine, machine.q_ref)
        effective_mass_kg = tuple(M[i][i] / r[i] ** 2 for i in range(3))
    cap_total = sum(c.cap_area_m2 for c in machine.cylinders)
    pump = params.pump_flow_m3_s if params.pump_flow_m3_s is not None else REF_PUMP_FLOW_M3_S * cap_total / REF_CAP_AREA_M2
    p_work, p_hold, p_back = machine.working_pressure_pa, machine.holding_pressure_pa, params.back_pressure_pa
    cyls = []
    for i, c in enumerate(machine.cylinders):
        ac, ar = c.cap_area_m2, c.rod_area_m2
        v_line = params.line_volume_frac * ac * c.stroke_m
        v_cap = ac * c.stroke_m / 2.0 + v_line
        v_rod = ar * c.stroke_m / 2.0 + v_line
        k_h = params.bulk_modulus_pa * (ac * ac / v_cap + ar * ar / v_rod)
        m_eff = float(effective_mass_kg[i])
        cyls.append(
            CylinderConstants(
                name=c.name,
                cap_area_m2=ac,
                rod_area_m2=ar,
                stiffness_n_m=k_h,
                damping_n_s_m=2.0 * params.damping_ratio * math.sqrt(k_h * m_eff),
                flow_max_m3_s=params.function_flow_frac[i] * pump,
                f_max_hold_n=p_hold * ac - p_back * ar,
                f_max_work_n=p_work * ac - p_back * ar,
                f_min_hold_n=p_back * ac - p_hold * ar,
                f_min_work_n=p_back * ac - p_work * ar,
                natural_freq_hz=math.sqrt(k_h / m_eff) / (2.0 * math.pi),
            )
        )
    return HydraulicConstants(
        params=params,
        dt_s=float(dt_s),
        cylinders=tuple(cyls),  # type: ignore[arg-type]
        pump_flow_m3_s=pump,
        delay_steps=round(params.delay_s / dt_s),
        lag_alpha=-math.expm1(-dt_s / params.lag_s) if params.lag_s > 0.0 else 1.0,
        p_work_pa=p_work,
        p_hold_pa=p_hold,
        p_back_pa=p_back,
    )


def flow_demand(const: HydraulicConstants, u: Sequence[float]) -> tuple[float, float, float]:
    """Flow demands, m³/s (signed: + extends), after dead band and pump sharing.

    ``u`` is clipped to [−1, 1]; NaN counts as 0.
    """
    db = const.params.deadband
    out = []
    for i in range(3):
        x = u[i]
        if not x == x:
            x = 0.0
        x = -1.0 if x < -1.0 else (1.0 if x > 1.0 else x)
        a = abs(x)
        s = 0.0 if a <= db else math.copysign((a - db) / (1.0 - db), x)
        out.append(s * const.cylinders[i].flow_max_m3_s)
    total = abs(out[0]) + abs(out[1]) + abs(out[2])
    if total > const.pump_flow_m3_s:
        k = const.pump_flow_m3_s / total
        out = [q * k for q in out]
    return (out[0], out[1], out[2])


def chamber_pressures(
    force_n: float, cap_area_m2: float, rod_area_m2: float, p_back_pa: float, p_max_pa: float = math.inf
) -> tuple[float, float]:
    """(p_cap, p_rod), Pa, carrying ram force ``force_n`` with the return side at p_back.

    See the module docstring; both are clipped to [0, p_max_pa] (never active for forces
    inside the relief limits).
    """
    if force_n >= p_back_pa * (cap_area_m2 - rod_area_m2):
        p_rod = p_back_pa
        p_cap = (force_n + p_back_pa * rod_area_m2) / cap_area_m2
    else:
        p_cap = p_back_pa
        p_rod = (p_back_pa * cap_area_m2 - force_n) / rod_area_m2
    p_cap = 0.0 if p_cap < 0.0 else (p_max_pa if p_cap > p_max_pa else p_cap)
    p_rod = 0.0 if p_rod < 0.0 else (p_max_pa if p_rod > p_max_pa else p_rod)
    return p_cap, p_rod


def _ram_law(s: int, hi: float, lo: float, fs: float, c: float, v_ref: float) -> tuple[float, float]:
    """``(f0, c)`` of one ram's force law f0 − c L̇ in relief state ``s`` (+1 at the upper limit
    ``hi``, −1 at the lower ``lo``, 0 free: the oil spring f_s plus c_h v_ref, damped by c_h)."""
    if s == 1:
        return hi, 0.0
    if s == -1:
        return lo, 0.0
    return fs + c * v_ref, c


class Hydraulics:
    """The three valve-controlled functions of one machine (mutable run state).

    One plant step is `begin_step` (valve and flow dynamics; returns the linear force law
    f_i = f0_i − c_i L̇_i the rams obey during the step), the load's own integration, then
    `end_step` with the ram velocities the load reached (updates the oil spring). `set_command`
    latches new valve commands between steps.

    Parameters
    ----------
    machine : kinematics.Machine
    params : HydraulicParams
    dt_s : float
        Plant step, s.
    effective_mass_kg : sequence of 3 float, optional
        See `hydraulic_constants`.
    """

    def __init__(
        self,
        machine: Machine,
        params: HydraulicParams = HydraulicParams(),
        dt_s: float = 1e-3,
        effective_mass_kg: Sequence[float] | None = None,
    ) -> None:
        self.const = hydraulic_constants(machine, params, dt_s, effective_mass_kg)
        c = self.const.cylinders
        self._ac = [x.cap_area_m2 for x in c]
        self._ar = [x.rod_area_m2 for x in c]
        self._dtk = tuple(dt_s * x.stiffness_n_m for x in c)
        self._c = tuple(x.damping_n_s_m for x in c)
        self._hi_hold = tuple(x.f_max_hold_n for x in c)
        self._lo_hold = tuple(x.f_min_hold_n for x in c)
        self._alpha = self.const.lag_alpha
        self._delay_steps = self.const.delay_steps
        # per ram, what `begin_step` needs: 1/A_cap, 1/A_rod, the upper limit fed (main relief)
        # and shut in (port relief), the lower limit likewise, the fed-flow threshold, c_h
        self._ram_consts = tuple(
            (1.0 / x.cap_area_m2, 1.0 / x.rod_area_m2, x.f_max_work_n, x.f_max_hold_n,
             x.f_min_work_n, x.f_min_hold_n, FED_FLOW_FRAC * x.flow_max_m3_s, x.damping_n_s_m) for x in c)
        self._p_back = self.const.p_back_pa
        self._p_max = max(self.const.p_work_pa, self.const.p_hold_pa)
        self._f_switch = [self._p_back * (x.cap_area_m2 - x.rod_area_m2) for x in c]
        self.reset((0.0, 0.0, 0.0))

    def reset(self, ram_forces_n: Sequence[float]) -> None:
        """Valves closed, no flow in the lines, oil springs holding ``ram_forces_n`` (N)."""
        self.u = (0.0, 0.0, 0.0)
        self._demand = (0.0, 0.0, 0.0)
        n = self._delay_steps
        self._buf = [(0.0, 0.0, 0.0)] * n
        self._idx = 0
        self.spool_flow_m3_s = (0.0, 0.0, 0.0)  # delayed demand
        # the per-ram state is a triple of floats, replaced each step (`begin_step`)
        self._qbar = (0.0, 0.0, 0.0)
        self.v_ref = (0.0, 0.0, 0.0)
        f1, f2, f3 = (float(f) for f in ram_forces_n)
        self._fs = (f1, f2, f3)
        # force delivered over the last step: a list updated in place (`sim.plant` keeps a
        # reference to it for the sensor sample due)
        self.force_n = [f1, f2, f3]
        self._f0 = (f1, f2, f3)
        self._cd = (0.0, 0.0, 0.0)  # damping in effect (0 when at relief)
        self._sat = (0, 0, 0)  # +1 at the upper limit, −1 at the lower, 0 free
        self._hi = self._hi_hold
        self._lo = self._lo_hold

    # ------------------------------------------------------------------ commands

    def set_command(self, u: Sequence[float]) -> None:
        """Latch normalised valve commands (boom, stick, bucket; + extends), from the next step."""
        self.u = (float(u[0]), float(u[1]), float(u[2]))
        self._demand = flow_demand(self.const, u)

    @property
    def flow_demand_m3_s(self) -> tuple[float, float, float]:
        """Demand after dead band and pump sharing, before the delay, m³/s."""
        return self._demand

    @property
    def flow_m3_s(self) -> tuple[float, float, float]:
        """Lagged flow Q̄, m³/s."""
        return self._qbar

    # ------------------------------------------------------------------ one step
    #
    # The three rams are written out one after the other on plain floats, not looped over
    # lists by index: this runs every plant step, and the loop with its list reads and writes
    # cost about twice the instructions (callgrind). Each ram's lines are the same formulas.

    def begin_step(self, ldot1: float, ldot2: float, ldot3: float) -> tuple[float, float, float, float, float, float]:
        """Advance delay and lag; return ``(f01, f02, f03, c1, c2, c3)`` for this step (the fields
        of `sim.arm.RamLaw`, as a plain tuple: it is built every step).

        ``ldot`` are the ram velocities at the start of the step, m/s, used to predict which
        cylinders are at relief (those get f0 = the limit and c = 0).
        """
        n = self._delay_steps
        if n:
            i = self._idx
            qd = self._buf[i]
            self._buf[i] = self._demand
            self._idx = i + 1 if i + 1 < n else 0
        else:
            qd = self._demand
        self.spool_flow_m3_s = qd
        qd1, qd2, qd3 = qd
        qb1, qb2, qb3 = self._qbar
        fs1, fs2, fs3 = self._fs
        alpha = self._alpha
        ((iac1, iar1, hw1, hh1, lw1, lh1, eps1, c1), (iac2, iar2, hw2, hh2, lw2, lh2, eps2, c2),
         (iac3, iar3, hw3, hh3, lw3, lh3, eps3, c3)) = self._ram_consts
        # lag, v_ref, the limits (main relief on a fed chamber), the relief predicted from the
        # force at the starting velocities: at a limit f0 = the limit and c = 0
        q1 = qb1 + alpha * (qd1 - qb1)
        v1 = q1 * iac1 if q1 >= 0.0 else q1 * iar1
        h1 = hw1 if q1 > eps1 else hh1
        l1 = lw1 if q1 < -eps1 else lh1
        fp = fs1 + c1 * (v1 - ldot1)
        if fp >= h1:
            s1, f01, cd1 = 1, h1, 0.0
        elif fp <= l1:
            s1, f01, cd1 = -1, l1, 0.0
        else:
            s1, f01, cd1 = 0, fs1 + c1 * v1, c1
        q2 = qb2 + alpha * (qd2 - qb2)
        v2 = q2 * iac2 if q2 >= 0.0 else q2 * iar2
        h2 = hw2 if q2 > eps2 else hh2
        l2 = lw2 if q2 < -eps2 else lh2
        fp = fs2 + c2 * (v2 - ldot2)
        if fp >= h2:
            s2, f02, cd2 = 1, h2, 0.0
        elif fp <= l2:
            s2, f02, cd2 = -1, l2, 0.0
        else:
            s2, f02, cd2 = 0, fs2 + c2 * v2, c2
        q3 = qb3 + alpha * (qd3 - qb3)
        v3 = q3 * iac3 if q3 >= 0.0 else q3 * iar3
        h3 = hw3 if q3 > eps3 else hh3
        l3 = lw3 if q3 < -eps3 else lh3
        fp = fs3 + c3 * (v3 - ldot3)
        if fp >= h3:
            s3, f03, cd3 = 1, h3, 0.0
        elif fp <= l3:
            s3, f03, cd3 = -1, l3, 0.0
        else:
            s3, f03, cd3 = 0, fs3 + c3 * v3, c3
        self._qbar = (q1, q2, q3)
        self.v_ref = (v1, v2, v3)
        self._hi = (h1, h2, h3)
        self._lo = (l1, l2, l3)
        self._sat = (s1, s2, s3)
        self._f0 = (f01, f02, f03)
        self._cd = (cd1, cd2, cd3)
        return (f01, f02, f03, cd1, cd2, cd3)

    def recheck(self, ldot1: float, ldot2: float, ldot3: float) -> tuple[float, float, float, float, float, float] | None:
        """Whether the relief prediction of `begin_step` holds at the velocities reached.

        Returns None if it does, else the corrected ``(f0, c)`` for a second solve of the load.
        """
        fs1, fs2, fs3 = self._fs
        c1, c2, c3 = self._c
        v1, v2, v3 = self.v_ref
        h1, h2, h3 = self._hi
        l1, l2, l3 = self._lo
        fp = fs1 + c1 * (v1 - ldot1)
        s1 = 1 if fp > h1 else (-1 if fp < l1 else 0)
        fp = fs2 + c2 * (v2 - ldot2)
        s2 = 1 if fp > h2 else (-1 if fp < l2 else 0)
        fp = fs3 + c3 * (v3 - ldot3)
        s3 = 1 if fp > h3 else (-1 if fp < l3 else 0)
        o1, o2, o3 = self._sat
        if s1 == o1 and s2 == o2 and s3 == o3:
            return None
        # the rare path: the changed rams get the law of their new state
        self._sat = (s1, s2, s3)
        f01, f02, f03 = self._f0
        cd1, cd2, cd3 = self._cd
        if s1 != o1:
            f01, cd1 = _ram_law(s1, h1, l1, fs1, c1, v1)
        if s2 != o2:
            f02, cd2 = _ram_law(s2, h2, l2, fs2, c2, v2)
        if s3 != o3:
            f03, cd3 = _ram_law(s3, h3, l3, fs3, c3, v3)
        self._f0 = (f01, f02, f03)
        self._cd = (cd1, cd2, cd3)
        return (f01, f02, f03, cd1, cd2, cd3)

    def end_step(self, ldot1: float, ldot2: float, ldot3: float) -> None:
        """Commit the step: forces delivered at the ram velocities reached, oil springs updated.

        ḟ_s = K_h (v_ref − L̇) over the step, then clamped so that the force stays within the
        relief limits (the relief valve passes the excess flow: no wind-up).
        """
        fs1, fs2, fs3 = self._fs
        c1, c2, c3 = self._c
        v1, v2, v3 = self.v_ref
        h1, h2, h3 = self._hi
        l1, l2, l3 = self._lo
        f01, f02, f03 = self._f0
        cd1, cd2, cd3 = self._cd
        dtk1, dtk2, dtk3 = self._dtk
        force = self.force_n
        f = f01 - cd1 * ldot1
        force[0] = h1 if f > h1 else (l1 if f < l1 else f)
        e = v1 - ldot1
        s = fs1 + dtk1 * e
        damp = c1 * e
        if s + damp > h1:
            s = h1 - damp
        elif s + damp < l1:
            s = l1 - damp
        fs1 = s
        f = f02 - cd2 * ldot2
        force[1] = h2 if f > h2 else (l2 if f < l2 else f)
        e = v2 - ldot2
        s = fs2 + dtk2 * e
        damp = c2 * e
        if s + damp > h2:
            s = h2 - damp
        elif s + damp < l2:
            s = l2 - damp
        fs2 = s
        f = f03 - cd3 * ldot3
        force[2] = h3 if f > h3 else (l3 if f < l3 else f)
        e = v3 - ldot3
        s = fs3 + dtk3 * e
        damp = c3 * e
        if s + damp > h3:
            s = h3 - damp
        elif s + damp < l3:
            s = l3 - damp
        self._fs = (fs1, fs2, s)

    # ------------------------------------------------------------------ outputs

    def pressures(self) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Chamber pressures ``(p_cap, p_rod)``, Pa, of the force delivered over the last step."""
        return self.pressures_for(self.force_n)

    def pressures_for(self, f: tuple[float, float, float]) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """Chamber pressures ``(p_cap, p_rod)``, Pa, that deliver ram forces ``f``
        (`chamber_pressures`, inlined: this runs at every sensor sample)."""
        pb, pm, ac, ar, f0 = self._p_back, self._p_max, self._ac, self._ar, self._f_switch
        out = [0.0] * 6
        for i in range(3):
            fi = f[i]
            if fi >= f0[i]:
                pr = pb
                pc = (fi + pb * ar[i]) / ac[i]
            else:
                pc = pb
                pr = (pb * ac[i] - fi) / ar[i]
            out[i] = 0.0 if pc < 0.0 else (pm if pc > pm else pc)
            out[3 + i] = 0.0 if pr < 0.0 else (pm if pr > pm else pr)
        return (out[0], out[1], out[2]), (out[3], out[4], out[5])

    @property
    def saturated(self) -> tuple[int, int, int]:
        """Per function: +1 at the upper relief limit, −1 at the lower, 0 free (last step)."""
        s = self._sat
        return (s[0], s[1], s[2])

    @property
    def at_relief(self) -> tuple[int, int, int]:
        """Per function: +1 where the delivered force is within `RELIEF_BAND_FRAC` of its upper
        limit, −1 of its lower, else 0 (last step) — the relief valve open.

        Not `saturated`: at a stall the predicted force sits on the limit and the solver's
        flag flips with round-off-sized changes of the ram velocity, so a time counted from it
        is a count of coin flips that moves with the step; the force itself converges.
        """
        f, hi, lo, band = self.force_n, self._hi, self._lo, RELIEF_BAND_FRAC
        return tuple(1 if f[i] >= hi[i] - band * abs(hi[i]) else (-1 if f[i] <= lo[i] + band * abs(lo[i]) else 0)
                     for i in range(3))  # type: ignore[return-value]

    @property
    def limits_n(self) -> tuple[tuple[float, float], ...]:
        """The (lower, upper) force limits in effect over the last step, N."""
        return tuple((self._lo[i], self._hi[i]) for i in range(3))

    @property
    def spring_force_n(self) -> tuple[float, float, float]:
        """f_s, the oil-spring part of each ram force, N."""
        f = self._fs
        return (f[0], f[1], f[2])


__all__ = [
    "CylinderConstants",
    "HydraulicConstants",
    "HydraulicParams",
    "Hydraulics",
    "HydraulicsError",
    "REF_CAP_AREA_M2",
    "RELIEF_BAND_FRAC",
    "REF_PUMP_FLOW_M3_S",
    "chamber_pressures",
    "flow_demand",
    "hydraulic_constants",
]
