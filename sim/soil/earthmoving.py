"""Reece's Fundamental Earthmoving Equation (FEE) with McKyes' factors, and its table.

Reece 1964; McKyes 1985, *Soil Cutting and Tillage*: the force on a blade of width w cutting
depth d at rake ρ is F = w (γ g d² N_γ + c d N_c + q d N_q + c_a d N_a), minimised over the
failure-plane angle β, with H = F sin(ρ+δ) and V = F cos(ρ+δ).

* :func:`fee` / :func:`fee_at_beta` state it exactly as the reference does. This is the
  boundary/offline path (numpy over a β grid, then scipy refinement).
* ``_fee_table`` rewrites it for the hot path: min over β of the normalised equation on a
  (t, ρ) grid, drawn once per run by `sim.soil.realisation` and interpolated by
  `sim.soil.wrench` every plant step.

The module is named for the equation, not ``fee``, so that `sim.soil.fee` stays the function.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .table import _DEG, GRAVITY_M_S2, SoilClass, SoilParams, _require

# β search interval of the reference ("a grid over 5–85°").
_BETA_MIN_RAD = 5.0 * _DEG
_BETA_MAX_RAD = 85.0 * _DEG
# 0.25° grid: the grid minimum is within ~1e-4 relative of the true minimum (F is flat in β
# near its minimum); fee() refines it further with scipy.
_BETA_GRID_RAD = np.linspace(_BETA_MIN_RAD, _BETA_MAX_RAD, 321)


@dataclass(frozen=True, slots=True)
class FeeResult:
    """Result of the Fundamental Earthmoving Equation for one cut.

    Attributes
    ----------
    force_n : float
        F, the soil force on the blade, N (acting at δ to the blade normal).
    horizontal_n : float
        H = F sin(ρ+δ), N, along the direction of travel, resisting it.
    vertical_n : float
        V = F cos(ρ+δ), N; on the blade it points away from the free surface (into the soil)
        when positive, i.e. for ρ+δ < 90°.
    beta_rad : float
        Failure-plane angle β, rad (the minimiser for :func:`fee`, the given one for
        :func:`fee_at_beta`).
    n_gamma, n_c, n_q, n_a : float
        McKyes' factors N_γ, N_c, N_q, N_a at ``beta_rad`` (dimensionless).
    """

    force_n: float
    horizontal_n: float
    vertical_n: float
    beta_rad: float
    n_gamma: float
    n_c: float
    n_q: float
    n_a: float


def _fee_factors(rake_rad, beta_rad, friction_rad, metal_friction_rad):
    """McKyes' factors (D, N_γ, N_c, N_a); scalars or broadcasting numpy arrays.

    N_q = 2 N_γ is left to the caller.
    """
    cot_rho = 1.0 / np.tan(rake_rad)
    cot_beta = 1.0 / np.tan(beta_rad)
    cot_bphi = 1.0 / np.tan(beta_rad + friction_rad)
    # McKyes 1985: D = cos(ρ+δ) + sin(ρ+δ) cot(β+φ)
    d = np.cos(rake_rad + metal_friction_rad) + np.sin(rake_rad + metal_friction_rad) * cot_bphi
    # McKyes 1985: N_γ = (cot ρ + cot β) / (2D)
    n_gamma = (cot_rho + cot_beta) / (2.0 * d)
    # McKyes 1985: N_c = (1 + cot β cot(β+φ)) / D
    n_c = (1.0 + cot_beta * cot_bphi) / d
    # McKyes 1985: N_a = (1 − cot ρ cot(β+φ)) / D
    n_a = (1.0 - cot_rho * cot_bphi) / d
    return d, n_gamma, n_c, n_a


def _validate_cut(width_m: float, depth_m: float, rake_rad: float, surcharge_pa: float) -> None:
    _require(math.isfinite(width_m) and width_m > 0.0, "width_m", "must be finite and > 0",
             width_m)
    _require(math.isfinite(depth_m) and depth_m >= 0.0, "depth_m", "must be finite and >= 0",
             depth_m)
    _require(0.0 < rake_rad < math.pi, "rake_rad", "must lie in (0, pi)", rake_rad)
    _require(math.isfinite(surcharge_pa) and surcharge_pa >= 0.0, "surcharge_pa",
             "must be finite and >= 0", surcharge_pa)


def _fee_result(soil: SoilClass, width_m: float, depth_m: float, rake_rad: float,
                beta_rad: float, surcharge_pa: float) -> FeeResult:
    phi, dlt = soil.friction_rad, soil.metal_friction_rad
    d_fac, n_gamma, n_c, n_a = (float(v) for v in _fee_factors(rake_rad, beta_rad, phi, dlt))
    n_q = 2.0 * n_gamma  # McKyes 1985: N_q = 2 N_γ
    if d_fac <= 0.0:
        raise ValueError(
            f"beta_rad={beta_rad!r}: no admissible failure wedge (D = {d_fac:.3g} <= 0) for "
            f"rake_rad={rake_rad!r} in {soil.name}"
        )
    g = GRAVITY_M_S2
    d = depth_m
    # Reece 1964; McKyes 1985: F = w (γ g d² N_γ + c d N_c + q d N_q + c_a d N_a)
    force = width_m * (soil.density_kg_m3 * g * d * d * n_gamma + soil.cohesion_pa * d * n_c
                       + surcharge_pa * d * n_q + soil.adhesion_pa * d * n_a)
    # A negative F (possible only through FEE's adhesion term at low rake) has no meaning.
    force = max(0.0, force)
    # Reece 1964; McKyes 1985: H = F sin(ρ+δ), V = F cos(ρ+δ)
    return FeeResult(force, force * math.sin(rake_rad + dlt), force * math.cos(rake_rad + dlt),
                     beta_rad, n_gamma, n_c, n_q, n_a)


def fee_at_beta(soil: SoilClass, width_m: float, depth_m: float, rake_rad: float,
                beta_rad: float, surcharge_pa: float = 0.0) -> FeeResult:
    """Reece's FEE for a given failure-plane angle β (no minimisation).

    Parameters
    ----------
    soil : SoilClass
        Soil properties (γ, c, φ, δ, c_a).
    width_m : float
        Blade width w, m, > 0.
    depth_m : float
        Cut depth d, m, ≥ 0.
    rake_rad : float
        Rake angle ρ, rad, in (0, π): the blade's angle to the horizontal, measured from the
        direction opposite to travel (90° = vertical blade).
    beta_rad : float
        Failure-plane angle β, rad, in (0, π/2).
    surcharge_pa : float, optional
        Surcharge q on the free surface ahead of the blade, Pa.

    Returns
    -------
    FeeResult

    Raises
    ------
    ValueError
        If an input is out of range or the wedge is inadmissible (D ≤ 0).
    """
    _validate_cut(width_m, depth_m, rake_rad, surcharge_pa)
    _require(0.0 < beta_rad < 0.5 * math.pi, "beta_rad", "must lie in (0, pi/2)", beta_rad)
    return _fee_result(soil, width_m, depth_m, rake_rad, beta_rad, surcharge_pa)


def _unit_fee_grid(soil: SoilClass, depth_m: float, rake_rad, surcharge_pa: float, beta):
    """F / (w d) on a β grid: (γ g d + 2q) N_γ + c N_c + c_a N_a; +inf where D ≤ 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        d_fac, n_gamma, n_c, n_a = _fee_factors(rake_rad, beta, soil.friction_rad,
                                                soil.metal_friction_rad)
        p = soil.density_kg_m3 * GRAVITY_M_S2 * depth_m + 2.0 * surcharge_pa
        unit = p * n_gamma + soil.cohesion_pa * n_c + soil.adhesion_pa * n_a
    return np.where(d_fac > 0.0, unit, np.inf)


def fee(soil: SoilClass, width_m: float, depth_m: float, rake_rad: float,
        surcharge_pa: float = 0.0) -> FeeResult:
    """Reece's Fundamental Earthmoving Equation at the failure angle that minimises F.

    β is found on a 0.25° grid over 5–85° (the reference's search range), then refined with
    a bounded scalar minimisation in the two grid cells around the grid minimum. The
    minimised quantity is F / (w d), which is defined at d = 0 too, so ``beta_rad`` is
    meaningful for a zero-depth cut (whose force is 0).

    Parameters
    ----------
    soil : SoilClass
        Soil properties.
    width_m : float
        Blade width w, m, > 0.
    depth_m : float
        Cut depth d, m, ≥ 0 (0 gives zero force).
    rake_rad : float
        Rake angle ρ, rad, in (0, π) (see :func:`fee_at_beta`).
    surcharge_pa : float, optional
        Surcharge q ahead of the blade, Pa.

    Returns
    -------
    FeeResult

    Raises
    ------
    ValueError
        If an input is out of range, or no β in 5–85° gives an admissible wedge.
    """
    _validate_cut(width_m, depth_m, rake_rad, surcharge_pa)
    unit = _unit_fee_grid(soil, depth_m, rake_rad, surcharge_pa, _BETA_GRID_RAD)
    i = int(np.argmin(unit))
    if not math.isfinite(float(unit[i])):
        raise ValueError(
            f"rake_rad={rake_rad!r}: no admissible failure wedge for beta in 5-85 deg "
            f"in {soil.name}"
        )
    lo = float(_BETA_GRID_RAD[max(i - 1, 0)])
    hi = float(_BETA_GRID_RAD[min(i + 1, len(_BETA_GRID_RAD) - 1)])
    beta = float(_BETA_GRID_RAD[i])
    from scipy.optimize import minimize_scalar  # ≈ 0.3 s to import; a dig uses the grid table only

    res = minimize_scalar(
        lambda b: float(_unit_fee_grid(soil, depth_m, rake_rad, surcharge_pa, b)),
        bounds=(lo, hi), method="bounded", options={"xatol": 1e-9},
    )
    if res.success and float(res.fun) <= float(unit[i]):
        beta = float(res.x)
    return _fee_result(soil, width_m, depth_m, rake_rad, beta, surcharge_pa)


def _fee_table(soil: SoilClass, params: SoilParams):
    """Tabulate min_β of the normalised FEE over (t, ρ) for the hot path.

    Reece 1964; McKyes 1985: F = w d [P N_γ + c N_c + c_a N_a] with P = γ g d + 2q (N_q = 2N_γ).
    Dividing by S = P + c + c_a and writing t = P / S gives
    F = w d S [t N_γ + (1 − t) M], M = (c N_c + c_a N_a) / (c + c_a), so the minimising β
    depends only on (ρ, t) for a given soil, and the bracket is the min of functions linear
    in t (concave, smooth) — bilinear interpolation on a 1° × 1/40 grid is accurate to
    ≲ 0.1 % (tests compare it with :func:`fee`).
    """
    n_rake = max(2, round((params.rake_max_rad - params.rake_min_rad) / _DEG) + 1)
    rake = np.linspace(params.rake_min_rad, params.rake_max_rad, n_rake)
    mix = np.linspace(0.0, 1.0, 41)
    # D may vanish on the grid; those β are inadmissible and masked to +inf below.
    with np.errstate(divide="ignore", invalid="ignore"):
        d_fac, n_gamma, n_c, n_a = _fee_factors(rake[:, None], _BETA_GRID_RAD[None, :],
                                                soil.friction_rad, soil.metal_friction_rad)
        coh = soil.cohesion_pa + soil.adhesion_pa
        m_fac = (soil.cohesion_pa * n_c + soil.adhesion_pa * n_a) / coh if coh > 0.0 else n_c
        unit = mix[:, None, None] * n_gamma[None] + (1.0 - mix[:, None, None]) * m_fac[None]
    unit = np.where(d_fac[None] > 0.0, unit, np.inf)
    table = unit.min(axis=2)
    if not np.all(np.isfinite(table)):
        raise ValueError(
            f"rake_max_rad={params.rake_max_rad!r}: no admissible failure wedge for "
            f"{soil.name} at the steepest rake")
    table = np.maximum(table, 0.0)  # as in fee(): negative F has no meaning
    return tuple(rake.tolist()), tuple(mix.tolist()), tuple(table.ravel().tolist())
