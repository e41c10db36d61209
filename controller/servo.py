"""Per-cylinder ram-length position loops: designed offline with python-control, run on floats.

Plant model of one cylinder (a valve-controlled velocity servo, soil-and-hydraulics.md):

    u ─▶ dead band ─▶ v_cmd = v_max·u_eff ─▶ 1/(τ s + 1) ─▶ e^(−T_d s) ─▶ 1/s ─▶ L

with u_eff = sign(u)·(|u| − d)/(1 − d) for |u| > d, else 0 (d = dead band, fraction of spool
travel) and v_max = Q_max / A (cap area extending, annulus retracting).

The controller computes a *velocity* command v = L̇_ref + C(s)·(L_ref − L) in m/s, then divides
by the direction's v_max, so the loop seen by C is P(s) = e^(−T_d s)/(s (τ s + 1)) whatever the
cylinder's area asymmetry. C is a PI + lead compensator,

    C(s) = K_p · (1 + 1/(T_i s)) · (α T s + 1)/(T s + 1),

placed by loop shaping: the lead's peak phase φ_m at the crossover ω_c, T_i = 8/ω_c, K_p so that
|C P(jω_c)| = 1. `design_servo` takes the largest ω_c on a grid whose *discrete* loop (C
discretised by Tustin at the control period, P by ZOH with a Padé delay) still has ≥ 50° phase
margin, ≥ 8 dB gain margin and a sensitivity peak M_s = max|1/(1 + CP)| ≤ 1.6
(`control.stability_margins`: M_s is the inverse of the distance of the Nyquist curve from −1);
the contract is ≥ 45° and ≥ 6 dB.

Why the M_s bound: the soil's force disturbances (chip failures, rocks) enter the position
loop at the load, and around the loop's phase crossover (1–1.5 Hz here) the loop amplifies
them by M_s. The arm then rings, and its inertia — J⁻ᵀ M(q) q̈, invisible to a pressure
measurement — is the largest error of the force estimate. Bounding M_s lowers the crossover
and with it the ringing: the force estimate gains more than the tracking loses, and a PI
without lead, lower still, tracks markedly worse for a small further gain in the estimate
(`bench/estimator.py` measures estimate and tracking on closed-loop digs).

The discrete loop is formed in state space (see `design_loop`), so the design holds at any
control period from 1 to 10 ms.

The tick, `servo_step`: the Tustin difference equations of the lead and the integrator on plain
floats, velocity feed-forward, saturation with anti-windup (the integrator holds while the
output is saturated in the direction it would grow), then the dead-band inverse.
``import control`` happens only inside `design_servo`.
"""

from __future__ import annotations

import math
from math import isfinite
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from kinematics.machine import REF_20T_CAP_AREA_M2, REF_20T_PUMP_FLOW_M3_S

from .types import record

# Below this |u_eff| the dead-band inverse is a linear ramp through 0 (no chatter at rest);
# the price is a residual dead zone of about this fraction of v_max.
_DB_RAMP = 0.005


@dataclass(frozen=True, slots=True)
class CylinderModel:
    """Nominal valve-cylinder model of one function (see the module docstring).

    Parameters
    ----------
    name : str
        boom, stick or bucket.
    v_max_extend_mps, v_max_retract_mps : float
        Ram speed at full valve, m/s: Q_max / A_cap and Q_max / A_annulus (× cylinder count).
    lag_s : float
        First-order lag τ of the valve + flow build-up, s (nominal 0.12).
    delay_s : float
        Transport delay T_d, s (nominal 0.08).
    dead_band : float
        Dead band as a fraction of spool travel (nominal 0.10).
    """

    name: str
    v_max_extend_mps: float
    v_max_retract_mps: float
    lag_s: float = 0.12
    delay_s: float = 0.08
    dead_band: float = 0.10

    def __post_init__(self) -> None:
        for f in ("v_max_extend_mps", "v_max_retract_mps", "lag_s"):
            v = getattr(self, f)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ValueError(f"{f}: must be a finite number > 0, got {v!r}")
        if not (math.isfinite(self.delay_s) and self.delay_s >= 0.0):
            raise ValueError(f"delay_s: must be >= 0, got {self.delay_s!r}")
        if not (0.0 <= self.dead_band < 0.5):
            raise ValueError(f"dead_band: must be in [0, 0.5), got {self.dead_band!r}")

    @classmethod
    def for_cylinder(cls, cylinder, flow_m3ps: float, **kw: float) -> CylinderModel:
        """From a `kinematics.Cylinder` and the pump flow Q_max available to it, m³/s (the
        cylinder's areas already count all ``count`` cylinders)."""
        return cls(cylinder.name, flow_m3ps / cylinder.cap_area_m2, flow_m3ps / cylinder.rod_area_m2, **kw)


# The controller's design flow per pump: the reference pumps' rated flow (kinematics.machine,
# 2 × 214.5 L/min) at a volumetric efficiency of 420/429 ≈ 0.979, i.e. 210 L/min per pump, the
# value the servo loops, the supervisor's valve speeds and the residual's valve model were
# designed with (an axial piston pump delivers 0.93–0.98 of its displacement at working
# pressure). Boom and stick use both pumps (flow combining), the bucket one
# (soil-and-hydraulics.md, "Hydraulics").
PUMP_VOLUMETRIC_EFFICIENCY = 420.0 / 429.0
_PUMP_20T_M3PS = REF_20T_PUMP_FLOW_M3_S / 2.0 * PUMP_VOLUMETRIC_EFFICIENCY
FLOW_20T_M3PS = (2.0 * _PUMP_20T_M3PS, 2.0 * _PUMP_20T_M3PS, _PUMP_20T_M3PS)


def nominal_flows(m) -> tuple[float, float, float]:
    """Pump flow per function, m³/s, for machine ``m``: the 20-t flows scaled by the machine's
    total piston area, so cylinder speeds are alike at any size."""
    scale = sum(c.cap_area_m2 for c in m.cylinders) / REF_20T_CAP_AREA_M2
    return tuple(q * scale for q in FLOW_20T_M3PS)  # type: ignore[return-value]


def cylinder_models(m, flow_m3ps: Sequence[float] | None = None, **kw: float) -> tuple[CylinderModel, ...]:
    """`CylinderModel` of the three cylinders of machine ``m`` (boom, stick, bucket); flows
    default to `nominal_flows`."""
    flows = nominal_flows(m) if flow_m3ps is None else flow_m3ps
    return tuple(CylinderModel.for_cylinder(c, q, **kw) for c, q in zip(m.cylinders, flows))


@dataclass(frozen=True, slots=True)
class LoopGains:
    """Difference-equation coefficients of one cylinder's loop (plain floats) and its design.

    Lead (Tustin): w[k] = b0·e[k] + b1·e[k−1] − a1·w[k−1]; integrator (Tustin):
    I[k] = I[k−1] + ki·(w[k] + w[k−1]); v_fb = kp·(w[k] + I[k]).
    """

    name: str
    kp: float
    b0: float
    b1: float
    a1: float
    ki: float
    v_max_extend_mps: float
    v_max_retract_mps: float
    dead_band: float
    crossover_radps: float
    phase_margin_deg: float
    gain_margin_db: float
    sensitivity_peak: float  # M_s = max |1/(1 + C P)|
    # continuous compensator C(s) = num(s)/den(s), highest power first (for reference and tests)
    num: tuple[float, ...]
    den: tuple[float, ...]
    ti_s: float
    lead_alpha: float
    lead_t_s: float


@dataclass(frozen=True, slots=True)
class ServoGains:
    """Loops of the three cylinders, at ``control_period_s``."""

    control_period_s: float
    loops: tuple[LoopGains, LoopGains, LoopGains]


class ServoState(NamedTuple):
    """State of one cylinder's loop: last error, lead output, integrator, and the last outputs."""

    e1: float = 0.0
    w1: float = 0.0
    integ: float = 0.0
    v_fb: float = 0.0  # last linear feedback output kp·(w + I), m/s
    u_eff: float = 0.0  # last command before the dead-band inverse


def plant_tf(model: CylinderModel, pade_order: int = 3):
    """P(s) = e^(−T_d s)/(s (τ s + 1)) with a Padé delay: velocity command (m/s) → L (m)."""
    import control as ct

    s = ct.tf("s")
    p = 1 / (s * (model.lag_s * s + 1))
    if model.delay_s > 0.0:
        num, den = ct.pade(model.delay_s, pade_order)
        p = p * ct.tf(num, den)
    return p


def compensator_tf(kp: float, ti_s: float, alpha: float, t_s: float):
    """C(s) = kp (1 + 1/(T_i s)) (α T s + 1)/(T s + 1)."""
    import control as ct

    s = ct.tf("s")
    return kp * (1 + 1 / (ti_s * s)) * (alpha * t_s * s + 1) / (t_s * s + 1)


def _shape(model: CylinderModel, wc: float, lead_deg: float, ti_factor: float):
    import numpy as np

    sphi = math.sin(math.radians(lead_deg))
    alpha = (1 + sphi) / (1 - sphi)
    t = 1.0 / (wc * math.sqrt(alpha))
    ti = ti_factor / wc
    c1 = compensator_tf(1.0, ti, alpha, t)
    p = plant_tf(model)
    mag = abs(complex(np.squeeze((c1 * p)(1j * wc))))
    return 1.0 / mag, ti, alpha, t


# How far the screen's margins (`_screen`) may be from python-control's before a candidate is
# decided by the exact margins rather than skipped: 100× the largest difference seen between
# the two over every candidate of six (τ, T_d) pairs at 1, 2, 5, 10 and 20 ms (0.005°, 0.003 dB
# and, near the M_s bound, 0.01 %; tests/test_servo.py holds the design to the exact scan's).
_SCREEN_PM_DEG = 0.5
_SCREEN_GM_DB = 0.3
_SCREEN_MS_FRAC = 0.01


def _screen(model: CylinderModel, pd, omega, crossovers, lead_deg: float, ti_factor: float):
    """Phase margin (°), gain margin (dB) and M_s of every candidate crossover at once, from the
    loop's samples on ``omega``: a vectorised twin of the exact scan's `_margins`, used only to
    skip candidates that fail clearly.

    Returns
    -------
    numpy.ndarray, shape (len(crossovers), 3)
    """
    import control as ct
    import numpy as np

    z = np.exp(1j * omega * pd.dt)
    # P_d(z) = C (zI − A)⁻¹ B + D, every frequency in one batched solve
    eye = np.eye(pd.A.shape[0])
    x = np.linalg.solve(z[:, None, None] * eye - pd.A, np.broadcast_to(pd.B, (z.size, *pd.B.shape)))
    p_z = (pd.C @ x)[:, 0, 0] + pd.D[0, 0]
    wc = np.asarray(crossovers, dtype=float)[:, None]
    sphi = math.sin(math.radians(lead_deg))
    alpha = (1 + sphi) / (1 - sphi)
    t, ti = 1.0 / (wc * math.sqrt(alpha)), ti_factor / wc

    def c1(s):  # C(s) at kp = 1
        return (1 + 1 / (ti * s)) * (alpha * t * s + 1) / (t * s + 1)

    # K_p: |C P(jω_c)| = 1 on the continuous, Padé-delayed plant (as `_shape`)
    sc = 1j * wc
    num, den = ct.pade(model.delay_s, 3) if model.delay_s > 0.0 else ([1.0], [1.0])
    kp = 1.0 / np.abs(c1(sc) * np.polyval(num, sc) / np.polyval(den, sc) / (sc * (model.lag_s * sc + 1)))
    # Tustin: C_d(z) = C((2/ts)(z − 1)/(z + 1))
    loops = kp * c1((2.0 / pd.dt) * (z - 1) / (z + 1)) * p_z
    return np.array([_sampled_margins(loop) for loop in loops])


def _sampled_margins(loop) -> tuple[float, float, float]:
    """(PM °, GM dB, M_s) of a loop's samples: python-control's rules for frequency data
    (`control.stability_margins`), crossings interpolated linearly, M_s at the sampled minima."""
    import numpy as np

    with np.errstate(divide="ignore", invalid="ignore"):
        arg = np.angle(-loop)  # phase crossings of −180° where Re L ≤ 0
        i = np.flatnonzero(np.diff(np.sign(arg)))
        i = i[loop[i].real <= 0]
        f = arg[i] / (arg[i] - arg[i + 1])
        gms = 1.0 / (np.abs(loop[i]) + f * (np.abs(loop[i + 1]) - np.abs(loop[i])))
        gm = gms[np.argmin(np.abs(np.log(gms)))] if i.size else math.inf
        mod = np.abs(loop) - 1.0  # gain crossings
        i = np.flatnonzero(np.diff(np.sign(mod)))
        f = mod[i] / (mod[i] - mod[i + 1])
        pms = np.remainder(np.angle(loop[i] + f * (loop[i + 1] - loop[i]), deg=True), 360.0) - 180.0
        pm = pms[np.argmin(np.abs(pms))] if i.size else math.inf
        d = np.abs(loop + 1.0)  # distance from −1 at its local minima
        i = np.flatnonzero(np.diff(np.sign(np.diff(d))) > 0) + 1
        sm = d[i].min() if i.size else math.inf
    gm_db = 20.0 * math.log10(gm) if math.isfinite(gm) and gm > 0 else math.inf
    return float(pm), gm_db, (1.0 / sm if sm > 0.0 else math.inf)


def _margins(pd, omega, cd) -> tuple[float, float, float, float]:
    """(PM °, GM dB, gain-crossover rad/s, M_s) of the discrete loop C_d P_d, python-control's
    margins of its frequency response on ``omega`` (the figures a design is accepted on)."""
    import control as ct
    import numpy as np

    loop = np.asarray(ct.frequency_response(ct.series(cd, pd), omega).complex).ravel()
    gm, pm, sm, wcg, wcp, _ = (float(v) for v in ct.stability_margins(ct.frd(loop, omega, dt=pd.dt)))
    gm_db = 20.0 * math.log10(gm) if math.isfinite(gm) and gm > 0 else math.inf
    ms = 1.0 / sm if sm > 0.0 else math.inf
    return float(pm), float(gm_db), float(wcp), float(ms)


def design_loop(
    model: CylinderModel,
    control_period_s: float,
    *,
    lead_deg: float = 30.0,
    ti_factor: float = 8.0,
    pm_min_deg: float = 50.0,
    gm_min_db: float = 8.0,
    ms_max: float = 1.6,
) -> LoopGains:
    """Design one loop (see the module docstring); offline. Raises ValueError if none fits.

    The scan tries the candidates largest first and takes the first whose exact margins
    (`_margins`) pass. A vectorised screen (`_screen`) of all of them first skips those that
    fail by more than its tolerance, so the exact margins are computed only near the bounds:
    the same design, without python-control's margins of every candidate.
    """
    import control as ct
    import numpy as np

    ts = control_period_s
    # in state space: the product of the discretised transfer functions loses its precision at
    # short periods (at 1 ms the poles of the Padé-delayed plant crowd z = 1 and the polynomial
    # coefficients cancel), while (zI − A)⁻¹B stays well conditioned
    pd = ct.c2d(ct.ss(plant_tf(model)), ts, "zoh")
    omega = np.geomspace(1e-2, 0.999 * math.pi / ts, 500)
    # largest crossover first: scan down from 3/(τ + T_d)
    grid = np.geomspace(3.0 / (model.lag_s + model.delay_s), 0.2 / (model.lag_s + model.delay_s), 40)
    crossovers = [float(wc) for wc in grid if float(wc) <= 0.2 * math.pi / ts]
    best = None
    for wc, (pm_s, gm_s, ms_s) in zip(crossovers, _screen(model, pd, omega, crossovers, lead_deg, ti_factor)):
        if pm_s < pm_min_deg - _SCREEN_PM_DEG or gm_s < gm_min_db - _SCREEN_GM_DB or ms_s > ms_max * (1 + _SCREEN_MS_FRAC):
            continue  # fails clearly: the exact margins would too
        kp, ti, alpha, t = _shape(model, wc, lead_deg, ti_factor)
        pm, gm_db, wcp, ms = _margins(pd, omega, ct.c2d(ct.ss(compensator_tf(kp, ti, alpha, t)), ts, "tustin"))
        if pm >= pm_min_deg and gm_db >= gm_min_db and ms <= ms_max:
            best = (wc, kp, ti, alpha, t, pm, gm_db, wcp, ms)
            break
    if best is None:
        raise ValueError(f"{model.name}: no crossover meets {pm_min_deg}° / {gm_min_db} dB / M_s ≤ {ms_max}")
    return _loop_gains(model, ts, *best[1:])


def _loop_gains(model: CylinderModel, ts: float, kp: float, ti: float, alpha: float, t: float,
                pm: float, gm_db: float, wcp: float, ms: float) -> LoopGains:
    """The difference equations of the accepted design (`LoopGains`)."""
    import numpy as np

    c = compensator_tf(kp, ti, alpha, t)
    # Tustin of the factors: lead (αTs+1)/(Ts+1), s → (2/ts)(z−1)/(z+1)
    k = 2.0 / ts
    d0 = t * k + 1.0
    b0 = (alpha * t * k + 1.0) / d0
    b1 = (1.0 - alpha * t * k) / d0
    a1 = (1.0 - t * k) / d0
    # integrator 1/(T_i s) → (ts / 2T_i)(z+1)/(z−1)
    ki = ts / (2.0 * ti)
    num = tuple(float(v) for v in np.squeeze(c.num[0][0]))
    den = tuple(float(v) for v in np.squeeze(c.den[0][0]))
    return LoopGains(
        model.name, float(kp), b0, b1, a1, ki, model.v_max_extend_mps, model.v_max_retract_mps,
        model.dead_band, wcp, pm, gm_db, ms, num, den, ti, alpha, t,
    )


#: `design_servo`'s memo: (τ, T_d, control period, design settings) → the loop (frozen), at most
#: `_DESIGNED_MAX`; a loop is a pure function of these (`design_loop`)
_DESIGNED: dict[tuple, LoopGains] = {}
_DESIGNED_MAX = 32


def design_servo(models: Sequence[CylinderModel], control_period_s: float, **kw: float) -> ServoGains:
    """Design the three loops at the control period (offline / start-up; imports python-control).

    Raises
    ------
    ValueError
        If ``control_period_s`` is not > 0, or ``models`` are not three, or no loop fits.
    """
    if not (math.isfinite(control_period_s) and control_period_s > 0.0):
        raise ValueError(f"control_period_s: must be > 0, got {control_period_s!r}")
    if len(models) != 3:
        raise ValueError(f"models: expected 3 (boom, stick, bucket), got {len(models)}")
    import dataclasses
    import warnings

    # the loop shape depends only on τ and T_d (v_max is divided out): design each pair once,
    # and once a process (a test session or a campaign builds many controllers of one machine)
    settings = tuple(sorted(kw.items()))
    loops = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # margin's 'frd' fallback notice
        for mdl in models:
            key = (mdl.lag_s, mdl.delay_s, control_period_s, settings)
            if key not in _DESIGNED:
                if len(_DESIGNED) >= _DESIGNED_MAX:
                    del _DESIGNED[next(iter(_DESIGNED))]  # the oldest out first
                _DESIGNED[key] = design_loop(mdl, control_period_s, **kw)
            loops.append(dataclasses.replace(
                _DESIGNED[key], name=mdl.name, v_max_extend_mps=mdl.v_max_extend_mps,
                v_max_retract_mps=mdl.v_max_retract_mps, dead_band=mdl.dead_band,
            ))
    return ServoGains(control_period_s, tuple(loops))  # type: ignore[arg-type]


def dead_band_inverse(u_eff: float, dead_band: float) -> float:
    """Spool command giving the effective command ``u_eff`` ∈ [−1, 1] through the dead band.

    u = sign(u_eff)·(d + (1 − d)|u_eff|), with a linear ramp for |u_eff| < 0.5 % so that a zero
    command stays zero and small ones do not chatter across the band.
    """
    a = abs(u_eff)
    if a >= _DB_RAMP:
        return math.copysign(dead_band + (1.0 - dead_band) * a, u_eff)
    return u_eff * (dead_band + (1.0 - dead_band) * _DB_RAMP) / _DB_RAMP


def loop_step(g: LoopGains, st: ServoState, l_ref_m: float, ld_ref_mps: float, l_meas_m: float) -> tuple[float, ServoState]:
    """One cylinder: spool command in [−1, 1] and the new state; never raises (NaN → 0, state kept)."""
    e = l_ref_m - l_meas_m
    if not (isfinite(e) and isfinite(ld_ref_mps)):  # NaN or ±inf
        return 0.0, st
    # lead, Tustin: w[k] = b0 e[k] + b1 e[k−1] − a1 w[k−1]
    w = g.b0 * e + g.b1 * st.e1 - g.a1 * st.w1
    # integrator, Tustin: I[k] = I[k−1] + ki (w[k] + w[k−1])
    integ = st.integ + g.ki * (w + st.w1)
    v = ld_ref_mps + g.kp * (w + integ)
    vmax = g.v_max_extend_mps if v >= 0.0 else g.v_max_retract_mps
    u = v / vmax
    if u > 1.0 or u < -1.0:
        # anti-windup: hold the integrator when it would push further into saturation
        if (u > 1.0 and integ > st.integ) or (u < -1.0 and integ < st.integ):
            integ = st.integ
            v = ld_ref_mps + g.kp * (w + integ)
            vmax = g.v_max_extend_mps if v >= 0.0 else g.v_max_retract_mps
            u = v / vmax
        u = 1.0 if u > 1.0 else (-1.0 if u < -1.0 else u)
    return dead_band_inverse(u, g.dead_band), record(ServoState, (e, w, integ, g.kp * (w + integ), u))


def step(
    gains: ServoGains,
    state: tuple[ServoState, ServoState, ServoState],
    l_ref_m: Sequence[float],
    ld_ref_mps: Sequence[float],
    l_meas_m: Sequence[float],
) -> tuple[tuple[float, float, float], tuple[ServoState, ServoState, ServoState]]:
    """The three loops for one tick: valve commands (boom, stick, bucket) and the new state.

    Plain floats; never raises. Feed-forward L̇_ref/v_max, feedback C(z)·(L_ref − L_meas),
    saturation with anti-windup, dead-band compensation.
    """
    u0, s0 = loop_step(gains.loops[0], state[0], l_ref_m[0], ld_ref_mps[0], l_meas_m[0])
    u1, s1 = loop_step(gains.loops[1], state[1], l_ref_m[1], ld_ref_mps[1], l_meas_m[1])
    u2, s2 = loop_step(gains.loops[2], state[2], l_ref_m[2], ld_ref_mps[2], l_meas_m[2])
    return (u0, u1, u2), (s0, s1, s2)


def init(gains: ServoGains) -> tuple[ServoState, ServoState, ServoState]:
    """The three loops at rest (``gains`` for the shape every block shares)."""
    return (ServoState(), ServoState(), ServoState())


__all__ = [
    "FLOW_20T_M3PS", "PUMP_VOLUMETRIC_EFFICIENCY", "CylinderModel", "LoopGains", "ServoGains", "ServoState", "compensator_tf",
    "cylinder_models", "dead_band_inverse", "nominal_flows", "design_loop", "design_servo", "init",
    "loop_step", "plant_tf", "step",
]
