"""Stroke-sensor plausibility from the valves: the valve-velocity residual.

A stroke sensor that drifts slowly passes every range and rate check, and the servo hides it:
the loop follows the *measured* length, so the measured L̇ looks normal while the real ram moves
away at the drift speed. What the loop cannot hide is the disagreement between what the valves
delivered and what the sensor says happened. Per cylinder, per tick::

    u ─▶ dead band ─▶ pump sharing ─▶ delay T_d ─▶ lag τ ─▶ v_pred          valve model
    f_s ← low-pass(f, τ_c),   f = p_cap A_cap − p_rod A_rod                 oil-spring force
    v_meas = (ΔL + Δf_s / K_h) / Δt                                        flow the valve passed
    r̄ ← low-pass(v_meas − v_pred, τ_r)                                     residual, m/s
    trip when |r̄| > r_max for ``persist_s`` without a break

**Valve model.** `controller.servo.CylinderModel` (dead band, v_max extending / retracting,
first-order lag, transport delay) with the servo's nominal flows; the demands together are
shared when they exceed the pumps, Q_i ← Q_i · Q_pump / Σ|Q_j| (boom and stick combine both
pumps, so Q_pump is the boom's flow). The delay is a line of round(T_d / Δt) ticks and the lag
is discretised exactly for a command held over the tick (its mean over the tick is compared
with the mean velocity ΔL/Δt). The residual needs the valve's *actual* timing: the servo's
design value T_d = 0.08 s is deliberately pessimistic for its stability margins, and a 20-ms
error in T_d alone leaves ≈ 20 mm/s of residual at the curl's accelerations — as much as the
drift to be found. ``valve_delay_s`` (0.06 s) is the valve's own transport delay.

**Oil compliance.** While a chamber's pressure changes, part of the valve flow compresses the
oil instead of moving the ram: with the cylinder as an oil spring K_h in series with the valve's
flow–pressure damping c_h, f = f_s + c_h (v − L̇) and ḟ_s = K_h (v − L̇), so

    v = L̇ + ḟ_s / K_h,   f_s = f / (1 + τ_c s),   τ_c = c_h / K_h = 2 ζ / ω_n

(ω_n = √(K_h / m_eff) the cylinder–load natural frequency). Without this term the residual of a
healthy dig reaches 60 mm/s when a load builds up or lets go; without the damping (τ_c = 0) it
still reaches 20 mm/s. K_h = β_e (A_cap²/V_cap + A_rod²/V_rod) with the chambers at mid-stroke
plus the hoses, m_eff the mass reflected to the rod at the reference pose (M_ii / (dL/dq)² of
`kinematics.dynamics`), ζ nominal — see `ResidualConfig.for_machine`.

**Noise.** Low-passing a difference is low-passing the signal itself, so the stroke noise σ_L
reaches r̄ only as ≈ σ_L / τ_r (0.5 mm/s for 0.2 mm noise), and the 0.5 %-FS pressure noise as
≈ σ_f / (K_h τ_r) (< 1 mm/s).

**Decision: a persistence counter rather than a CUSUM.** r̄ is already an average over τ_r, so
the decision only has to reject the short excursions the model is known to make (a load step
ringing on the oil springs, a valve reversal) and a persistence time does that with a latency
that is fixed and easy to state: for a drift of speed δ it is τ_r·ln(δ / (δ − r_max)) +
``persist_s``, 0.28 s + 0.20 s for 20 mm/s against 10 mm/s. A CUSUM on r̄ would integrate twice
and make the latency depend on how long the residual sat below its slack before the fault.

**Gates.** Where the model is known to be wrong the cylinder's residual is gated: zero is fed to
the low-pass instead of the residual (the evidence decays with τ_r) and the counter restarts:

* relief or stall: a chamber pressure at or above ``relief_frac`` of the main relief (the relief
  valve passes the flow the model sends to the ram), or a pressure that is not valid;
* end stops: the measured length within ``end_margin_m`` of a stroke end;
* start-up: the first ``warmup_s`` after the first tick;
* a stroke reading that is missing, or a stamp that did not advance (no velocity to compare).

Each gate is held for ``gate_hold_s`` after its condition clears, while the ram recovers from a
stall. Plain floats; never raises.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

from kinematics.dynamics import Inertia, mass_matrix
from kinematics.geometry import moment_arm_linkage
from kinematics.machine import Machine

from .servo import CylinderModel, cylinder_models, nominal_flows
from ._checks import finite_triple as _finite_triple
from ._checks import positive as _positive
from .types import CYLINDER_NAMES, Reason, record

Triple = tuple[float, float, float]
IntTriple = tuple[int, int, int]


@dataclass(frozen=True, slots=True)
class ResidualConfig:
    """Constants of the valve-velocity residual. Build with `ResidualConfig.for_machine`.

    Parameters
    ----------
    models : tuple of 3 CylinderModel
        Valve–cylinder models (boom, stick, bucket): v_max, lag, transport delay, dead band.
    function_flow_m3ps : tuple of 3 float
        Largest flow of each function, m³/s (`controller.servo.nominal_flows`).
    pump_flow_m3ps : float
        Flow the pumps deliver together, m³/s; demands beyond it are shared.
    cap_area_m2, rod_area_m2 : tuple of 3 float
        Piston and annulus areas (all cylinders of a function), m².
    stiffness_n_per_m : tuple of 3 float
        Oil-spring stiffness K_h of each function, N/m.
    spring_time_s : tuple of 3 float
        τ_c = c_h / K_h, s: the ram force's lead over the oil-spring force (0: none).
    length_min_m, length_max_m : tuple of 3 float
        Stroke ends, m.
    relief_pa : float
        Main relief pressure, Pa (the machine's ``working_pressure_pa``).
    control_period_s : float
        Tick period Δt, s.
    filter_tau_s : float
        Time constant τ_r of the residual's low-pass, s.
    threshold_mps : float
        r_max: |r̄| above this counts towards a trip, m/s.
    persist_s : float
        |r̄| must stay above r_max this long to trip, s.
    warmup_s : float
        No decision in the first this-many seconds, s.
    relief_frac : float
        A chamber pressure at or above this fraction of ``relief_pa`` gates the cylinder.
    end_margin_m : float
        A measured length within this distance of a stroke end gates the cylinder, m.
    gate_hold_s : float
        A gate stays closed this long after its condition clears, s.

    Raises
    ------
    ValueError
        Naming the field, if a value is out of range.
    """

    models: tuple[CylinderModel, CylinderModel, CylinderModel]
    function_flow_m3ps: Triple
    pump_flow_m3ps: float
    cap_area_m2: Triple
    rod_area_m2: Triple
    stiffness_n_per_m: Triple
    spring_time_s: Triple
    length_min_m: Triple
    length_max_m: Triple
    relief_pa: float
    control_period_s: float
    filter_tau_s: float = 0.4
    threshold_mps: float = 0.010
    persist_s: float = 0.2
    warmup_s: float = 0.5
    relief_frac: float = 0.85
    end_margin_m: float = 0.01
    gate_hold_s: float = 0.1
    # derived once (plain floats for the tick)
    delay_ticks: int = field(init=False)
    lag_alpha: Triple = field(init=False)
    spring_alpha: Triple = field(init=False)
    filter_alpha: float = field(init=False)
    persist_ticks: int = field(init=False)
    warmup_ticks: int = field(init=False)
    gate_hold_ticks: int = field(init=False)
    # per cylinder, for the tick: (lag α, τ/Δt, v_max extend, v_max retract, A_cap, A_rod,
    # spring α, 1/K_h, lowest and highest ungated length)
    _joint: tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (isinstance(self.models, tuple) and len(self.models) == 3 and all(isinstance(x, CylinderModel) for x in self.models)):
            raise ValueError(f"models: expected 3 CylinderModel (boom, stick, bucket), got {self.models!r}")
        for f in ("function_flow_m3ps", "cap_area_m2", "rod_area_m2", "stiffness_n_per_m"):
            _finite_triple(f, getattr(self, f), 0.0, strict=True)
        _finite_triple("spring_time_s", self.spring_time_s, 0.0)
        _finite_triple("length_min_m", self.length_min_m)
        _finite_triple("length_max_m", self.length_max_m)
        if not all(a < b for a, b in zip(self.length_min_m, self.length_max_m)):
            raise ValueError(f"length_max_m: must exceed length_min_m {self.length_min_m!r}, got {self.length_max_m!r}")
        for f in ("pump_flow_m3ps", "relief_pa", "control_period_s", "filter_tau_s", "threshold_mps"):
            _positive(f, getattr(self, f))
        for f in ("persist_s", "warmup_s", "end_margin_m", "gate_hold_s"):
            _positive(f, getattr(self, f), strict=False)
        if isinstance(self.relief_frac, bool) or not isinstance(self.relief_frac, (int, float)) or not (0.0 < self.relief_frac <= 1.0):
            raise ValueError(f"relief_frac: must be in (0, 1], got {self.relief_frac!r}")
        delays = {m.delay_s for m in self.models}
        if len(delays) != 1:
            raise ValueError(f"models: one transport delay for all three valves expected, got {sorted(delays)!r}")
        dt = self.control_period_s
        s = object.__setattr__
        s(self, "delay_ticks", round(delays.pop() / dt))
        # exact discretisation of 1/(τ s + 1) for an input held over the tick: α = 1 − e^(−Δt/τ)
        s(self, "lag_alpha", tuple(-math.expm1(-dt / m.lag_s) for m in self.models))
        s(self, "spring_alpha", tuple(-math.expm1(-dt / t) if t > 0.0 else 1.0 for t in self.spring_time_s))
        s(self, "filter_alpha", -math.expm1(-dt / self.filter_tau_s))
        s(self, "persist_ticks", max(1, round(self.persist_s / dt)))
        s(self, "warmup_ticks", round(self.warmup_s / dt))
        s(self, "gate_hold_ticks", round(self.gate_hold_s / dt))
        s(self, "_joint", tuple(
            (self.lag_alpha[i], mdl.lag_s / dt, mdl.v_max_extend_mps, mdl.v_max_retract_mps, self.cap_area_m2[i],
             self.rod_area_m2[i], self.spring_alpha[i], 1.0 / self.stiffness_n_per_m[i],
             self.length_min_m[i] + self.end_margin_m, self.length_max_m[i] - self.end_margin_m)
            for i, mdl in enumerate(self.models)
        ))

    @classmethod
    def for_machine(
        cls,
        m: Machine,
        control_period_s: float,
        *,
        valve_delay_s: float = 0.06,
        bulk_modulus_pa: float = 1.0e9,
        line_volume_frac: float = 0.5,
        damping_ratio: float = 0.5,
        **kw: float,
    ) -> ResidualConfig:
        """The residual for machine ``m`` at the control period.

        Valve models: `controller.servo.cylinder_models` with the servo's nominal flows, lag and
        dead band and the transport delay ``valve_delay_s``. Oil springs::

            K_h = β_e (A_cap²/V_cap + A_rod²/V_rod),   V = A·stroke/2 + ``line_volume_frac``·A_cap·stroke
            τ_c = 2 ζ √(m_eff / K_h),                  m_eff = M_ii(q_ref) / (dL_i/dq_i)²

        chambers at mid-stroke plus the hoses, β_e = ``bulk_modulus_pa`` (oil, hoses and
        entrained air, ≈ 1 GPa), m_eff the joint's inertia (`kinematics.dynamics`, the joints
        beyond held, empty bucket) reflected to the rod at the reference pose,
        ζ = ``damping_ratio``. The delay, β_e, the hose volume and ζ
        are nominal and are what to identify on a machine. Other fields by keyword (defaults
        above).
        """
        _positive("valve_delay_s", valve_delay_s, strict=False)
        _positive("bulk_modulus_pa", bulk_modulus_pa)
        _positive("line_volume_frac", line_volume_frac, strict=False)
        _positive("damping_ratio", damping_ratio, strict=False)
        flows = nominal_flows(m)
        # the mass reflected to each rod: M_ii(q_ref) / (dL_i/dq_i)², empty bucket
        M = mass_matrix(Inertia.of(m), m.q_ref)
        k, tc = [], []
        for i, c in enumerate(m.cylinders):
            v_line = line_volume_frac * c.cap_area_m2 * c.stroke_m
            v_cap = c.cap_area_m2 * c.stroke_m / 2.0 + v_line
            v_rod = c.rod_area_m2 * c.stroke_m / 2.0 + v_line
            k_h = bulk_modulus_pa * (c.cap_area_m2**2 / v_cap + c.rod_area_m2**2 / v_rod)
            arm = moment_arm_linkage(m.linkage, i, m.q_ref[i])
            m_eff = M[i][i] / (arm * arm)
            k.append(k_h)
            tc.append(2.0 * damping_ratio * math.sqrt(m_eff / k_h))
        return cls(
            models=cylinder_models(m, flows, delay_s=valve_delay_s),  # type: ignore[arg-type]
            function_flow_m3ps=flows,
            # boom and stick each combine both pumps: the largest function flow is the pumps'
            pump_flow_m3ps=max(flows),
            cap_area_m2=tuple(c.cap_area_m2 for c in m.cylinders),  # type: ignore[arg-type]
            rod_area_m2=tuple(c.rod_area_m2 for c in m.cylinders),  # type: ignore[arg-type]
            stiffness_n_per_m=(k[0], k[1], k[2]),
            spring_time_s=(tc[0], tc[1], tc[2]),
            length_min_m=tuple(c.length_min_m for c in m.cylinders),  # type: ignore[arg-type]
            length_max_m=tuple(c.length_max_m for c in m.cylinders),  # type: ignore[arg-type]
            relief_pa=m.working_pressure_pa,
            control_period_s=control_period_s,
            **kw,
        )


class ResidualState(NamedTuple):
    """Memory of the residual between ticks (immutable; `init` builds the first).

    Attributes
    ----------
    tick : int
        Ticks seen.
    delay_line : tuple of triples
        The last ``delay_ticks`` flow demands (after dead band and sharing), oldest first, as
        signed fractions of each function's largest flow.
    flow_lagged : tuple of 3 float
        The lag's state, same units.
    length_m, spring_n, stamp_s : tuple of 3 float
        Last valid stroke reading, oil-spring force f_s (N) and their stamp (NaN before the
        first or after an invalid sample).
    residual_mps : tuple of 3 float
        The low-passed residual r̄, m/s.
    over : tuple of 3 int
        Consecutive ticks with |r̄| > r_max.
    gated : tuple of 3 int
        Ticks the gate stays closed (counts down after its condition clears).
    """

    tick: int = 0
    delay_line: tuple[Triple, ...] = ()
    flow_lagged: Triple = (0.0, 0.0, 0.0)
    length_m: Triple = (math.nan, math.nan, math.nan)
    spring_n: Triple = (math.nan, math.nan, math.nan)
    stamp_s: Triple = (math.nan, math.nan, math.nan)
    residual_mps: Triple = (0.0, 0.0, 0.0)
    over: IntTriple = (0, 0, 0)
    gated: IntTriple = (0, 0, 0)


_ZERO3: Triple = (0.0, 0.0, 0.0)


def init(config: ResidualConfig) -> ResidualState:
    """The state before the first tick: valves closed, no flow in the lines."""
    return ResidualState(delay_line=(_ZERO3,) * config.delay_ticks)


def _dead_band(u: float, d: float) -> float:
    """Effective opening s = sign(u)(|u| − d)/(1 − d) beyond the dead band d; u clipped to
    [−1, 1]; NaN counts as closed."""
    if not u == u:
        return 0.0
    a = abs(u)
    if a <= d:
        return 0.0
    if a > 1.0:
        a = 1.0
    return math.copysign((a - d) / (1.0 - d), u)


def step(
    config: ResidualConfig,
    state: ResidualState,
    valve_cmd: Triple,
    stamp_s: float,
    length_m: Triple,
    p_cap_pa: Triple,
    p_rod_pa: Triple,
) -> tuple[tuple[Reason, ...], ResidualState]:
    """One tick of the valve-velocity residual (see the module docstring).

    Parameters
    ----------
    config : ResidualConfig
    state : ResidualState
        From `init` or the previous call.
    valve_cmd : tuple of 3 float
        The valve commands that went to the machine at the previous tick (boom, stick, bucket;
        normalised spool travel in [−1, 1], + extends): they moved the rams since then.
    stamp_s : float
        Stamp of this tick's measurement, s.
    length_m : tuple of 3 float
        Validated stroke readings (pin-to-pin lengths), m; NaN where invalid.
    p_cap_pa, p_rod_pa : tuple of 3 float
        Validated chamber pressures, Pa (gauge); NaN where invalid.

    Returns
    -------
    reasons : tuple of Reason
        One per cylinder whose residual has tripped, e.g. ``Reason("bucket.length", "drift",
        "valve-velocity residual +21 mm/s > 10 mm/s for 0.20 s")``; the residual itself is
        ``state.residual_mps``.
    state : ResidualState

    Never raises: a NaN input gates the cylinders it touches.
    """
    cfg = config
    warm = state.tick >= cfg.warmup_ticks
    # -- flow demand: dead band, then the shared pumps (fractions of each function's flow)
    s0 = _dead_band(valve_cmd[0], cfg.models[0].dead_band)
    s1 = _dead_band(valve_cmd[1], cfg.models[1].dead_band)
    s2 = _dead_band(valve_cmd[2], cfg.models[2].dead_band)
    qf = cfg.function_flow_m3ps
    total = abs(s0) * qf[0] + abs(s1) * qf[1] + abs(s2) * qf[2]
    if total > cfg.pump_flow_m3ps:
        k = cfg.pump_flow_m3ps / total
        s0, s1, s2 = s0 * k, s1 * k, s2 * k
    # -- transport delay: the demand leaving the line this tick
    line = state.delay_line
    if line:
        delayed = line[0]
        line = line[1:] + ((s0, s1, s2),)
    else:
        delayed = (s0, s1, s2)
    jc = cfg._joint
    p_lim = cfg.relief_frac * cfg.relief_pa
    a = _joint_step(cfg, jc[0], state, 0, delayed[0], stamp_s, length_m[0], p_cap_pa[0], p_rod_pa[0], warm, p_lim)
    b = _joint_step(cfg, jc[1], state, 1, delayed[1], stamp_s, length_m[1], p_cap_pa[1], p_rod_pa[1], warm, p_lim)
    c = _joint_step(cfg, jc[2], state, 2, delayed[2], stamp_s, length_m[2], p_cap_pa[2], p_rod_pa[2], warm, p_lim)
    new = record(ResidualState, (
        state.tick + 1,
        line,
        (a[0], b[0], c[0]),
        (a[1], b[1], c[1]),
        (a[2], b[2], c[2]),
        (a[3], b[3], c[3]),
        (a[4], b[4], c[4]),
        (a[5], b[5], c[5]),
        (a[6], b[6], c[6]),
    ))
    if a[5] < cfg.persist_ticks and b[5] < cfg.persist_ticks and c[5] < cfg.persist_ticks:
        return (), new
    dt = cfg.control_period_s
    reasons = tuple(
        Reason(
            f"{CYLINDER_NAMES[i]}.length", "drift",
            f"valve-velocity residual {r[4] * 1e3:+.0f} mm/s > {cfg.threshold_mps * 1e3:.0f} mm/s for {r[5] * dt:.2f} s",
        )
        for i, r in enumerate((a, b, c))
        if r[5] >= cfg.persist_ticks
    )
    return reasons, new


def _joint_step(
    cfg: ResidualConfig, jc: tuple[float, ...], state: ResidualState, i: int, x: float, stamp_s: float,
    length: float, pc: float, pr: float, warm: bool, p_lim: float,
) -> tuple:
    """One cylinder: (lagged flow, length, f_s, stamp, r̄, over, gated) for the next state."""
    lag_a, lag_n, v_ext, v_ret, a_cap, a_rod, spring_a, inv_k, l_lo, l_hi = jc
    # lag, exact for the held input x: y₁ = x + (y₀ − x) e^(−Δt/τ); its mean over the tick
    # is x + (y₀ − x)(1 − e^(−Δt/τ)) τ/Δt
    y0 = state.flow_lagged[i]
    fl = y0 + lag_a * (x - y0)
    y_mean = x + (y0 - x) * lag_a * lag_n
    v_pred = y_mean * (v_ext if y_mean >= 0.0 else v_ret)
    # -- the flow the valve passed, from the stroke and the oil spring: (ΔL + Δf_s/K_h)/Δt
    l0, t0, fs0 = state.length_m[i], state.stamp_s[i], state.spring_n[i]
    f = pc * a_cap - pr * a_rod
    v_meas = math.nan
    ln, fsn, tn = l0, fs0, t0
    if length == length and f == f and stamp_s == stamp_s:
        if l0 == l0 and stamp_s > t0:
            fsn = fs0 + spring_a * (f - fs0)
            v_meas = (length - l0 + (fsn - fs0) * inv_k) / (stamp_s - t0)
            ln, tn = length, stamp_s
        elif l0 != l0:
            ln, fsn, tn = length, f, stamp_s
    else:
        ln, fsn, tn = math.nan, math.nan, math.nan
    r = state.residual_mps[i]
    a_f = cfg.filter_alpha
    # -- gates (v_meas is NaN without two valid readings; NaN pressures fail the compares
    # below, so they gate as well)
    gated = state.gated[i]
    if not (warm and v_meas == v_meas and pc < p_lim and pr < p_lim and l_lo < length < l_hi):
        gated = cfg.gate_hold_ticks + 1
    if gated > 0:
        return (fl, ln, fsn, tn, r - a_f * r, 0, gated - 1)
    r += a_f * (v_meas - v_pred - r)
    over = state.over[i] + 1 if abs(r) > cfg.threshold_mps else 0
    return (fl, ln, fsn, tn, r, over, 0)


__all__ = ["ResidualConfig", "ResidualState", "init", "step"]
