"""Soil classes and the digging-resistance model of the plant simulator.

Three layers:

* :class:`SoilClass` and :data:`SOIL_CLASSES` — the default soil table of
  ``docs/sources.md`` (bulk density, cohesion, friction angles, adhesion,
  swell).
* :func:`fee` / :func:`fee_at_beta` — Reece's Fundamental Earthmoving Equation with McKyes'
  factors (Reece 1964; McKyes 1985, *Soil Cutting and Tillage*), exactly as the reference
  states it. This is the boundary/offline path (numpy over a β grid, then scipy refinement).
* :class:`SoilModel` — one seeded run: per-run parameter draws, a spatially correlated
  strength multiplier, time-correlated shear-failure noise, Poisson-placed (and scripted)
  rocks, optional :class:`SoilZone` boxes of different ground, and the
  per-step :meth:`SoilModel.wrench` the simulator calls every plant step. The hot path is plain
  floats and :mod:`math`; everything that needs numpy (the FEE minimisation over β, the
  random fields) is precomputed in :meth:`SoilRealization.draw`.

Conventions (``docs/architecture.md``): SI units, x forward (towards the bucket), y up, angles
counter-clockwise positive. The wrench ``(Fx, Fy, Mz)`` is what the soil applies **to the
bucket**, at the tool point (cutting edge).
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from kinematics.statics import G_ACC

__all__ = [
    "GRAVITY_M_S2",
    "NOISE_GRID_S",
    "NOISE_TAU_MIN_S",
    "SoilClass",
    "SOIL_CLASSES",
    "soil_class",
    "FeeResult",
    "fee",
    "fee_at_beta",
    "SoilParams",
    "Rock",
    "RockEvent",
    "SoilZone",
    "SoilRealization",
    "WrenchBreakdown",
    "SoilModel",
    "blade_force",
]

#: Gravitational acceleration used by the soil model, m/s²: the project's one value,
#: `kinematics.statics.G_ACC` (standard gravity).
GRAVITY_M_S2 = G_ACC

_DEG = math.pi / 180.0

#: Time grid of the soil's time noise, s. The Ornstein–Uhlenbeck multiplier is drawn at
#: t_k = k · NOISE_GRID_S (one normal per grid point, exact OU steps) and is linear in between,
#: so a run sees the same noise path at any plant step (a step of 2 ms reads every second grid
#: point, one of 0.25 ms interpolates); with the step drawing one normal per step the path was a
#: different draw at each step size. 1 ms ≪ τ (0.2 s): the grid resolves the process.
NOISE_GRID_S = 0.001
#: Shortest correlation time the grid resolves, s (ten grid periods).
NOISE_TAU_MIN_S = 10.0 * NOISE_GRID_S

# β search interval of the reference ("a grid over 5–85°").
_BETA_MIN_RAD = 5.0 * _DEG
_BETA_MAX_RAD = 85.0 * _DEG
# 0.25° grid: the grid minimum is within ~1e-4 relative of the true minimum (F is flat in β
# near its minimum); fee() refines it further with scipy.
_BETA_GRID_RAD = np.linspace(_BETA_MIN_RAD, _BETA_MAX_RAD, 321)


def _require(ok: bool, field: str, what: str, value: object) -> None:
    """Raise ValueError naming ``field`` unless ``ok``."""
    if not ok:
        raise ValueError(f"{field} {what}, got {value!r}")


# ---------------------------------------------------------------------------------------------
# Soil classes
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SoilClass:
    """Bulk soil properties for the cutting model.

    Parameters
    ----------
    name : str
        Identifier (a key of :data:`SOIL_CLASSES` for the defaults).
    density_kg_m3 : float
        Bulk (bank) density γ, kg/m³.
    cohesion_pa : float
        Cohesion c, Pa (undrained shear strength for the clays).
    friction_rad : float
        Internal friction angle φ, rad, in [0, π/2).
    metal_friction_rad : float
        Soil–metal friction angle δ, rad, in [0, π/2).
    adhesion_pa : float
        Soil–metal adhesion c_a, Pa.
    swell : float
        Swell factor, loose volume / bank volume, ≥ 1.
    """

    name: str
    density_kg_m3: float
    cohesion_pa: float
    friction_rad: float
    metal_friction_rad: float
    adhesion_pa: float
    swell: float

    def __post_init__(self) -> None:
        _require(self.density_kg_m3 > 0.0, "density_kg_m3", "must be > 0", self.density_kg_m3)
        _require(self.cohesion_pa >= 0.0, "cohesion_pa", "must be >= 0", self.cohesion_pa)
        _require(
            0.0 <= self.friction_rad < 0.5 * math.pi,
            "friction_rad", "must lie in [0, pi/2)", self.friction_rad,
        )
        _require(
            0.0 <= self.metal_friction_rad < 0.5 * math.pi,
            "metal_friction_rad", "must lie in [0, pi/2)", self.metal_friction_rad,
        )
        _require(self.adhesion_pa >= 0.0, "adhesion_pa", "must be >= 0", self.adhesion_pa)
        _require(self.swell >= 1.0, "swell", "must be >= 1 (loose/bank volume)", self.swell)

    @property
    def loose_density_kg_m3(self) -> float:
        """Density of the loosened (swelled) material, kg/m³: γ / swell."""
        return self.density_kg_m3 / self.swell


def _soil(name: str, rho: float, c_kpa: float, phi_deg: float, delta_deg: float,
          ca_kpa: float, swell: float) -> SoilClass:
    return SoilClass(name, rho, c_kpa * 1e3, phi_deg * _DEG, delta_deg * _DEG, ca_kpa * 1e3,
                     swell)


#: Default soil classes, ``docs/sources.md`` table (bulk density kg/m³,
#: c kPa, φ°, δ°, c_a kPa, swell). Dense sand's cohesion is the middle of the 0–3 kPa range.
SOIL_CLASSES: dict[str, SoilClass] = {
    s.name: s
    for s in (
        #     name            ρ      c    φ   δ   c_a  swell
        _soil("loose_sand",  1600.0,   0.0, 32, 20,  0.0, 1.10),
        _soil("dense_sand",  1900.0,   1.5, 38, 24,  0.0, 1.15),
        _soil("sandy_loam",  1600.0,  10.0, 33, 22,  0.0, 1.20),
        _soil("loam",        1700.0,  20.0, 25, 12,  0.0, 1.25),
        _soil("medium_clay", 1850.0,  50.0,  5,  8, 15.0, 1.30),
        _soil("stiff_clay",  2000.0, 100.0,  5,  8, 25.0, 1.35),
        _soil("gravel",      2000.0,   0.0, 40, 28,  0.0, 1.15),
    )
}


def soil_class(name: str) -> SoilClass:
    """Look up a default soil class by name.

    Parameters
    ----------
    name : str
        A key of :data:`SOIL_CLASSES`; case and spaces/hyphens are normalised
        (``"Stiff clay"`` finds ``stiff_clay``).

    Returns
    -------
    SoilClass

    Raises
    ------
    ValueError
        If the class is unknown; the message names it and lists the valid ones.
    """
    key = str(name).strip().lower().replace(" ", "_").replace("-", "_")
    try:
        return SOIL_CLASSES[key]
    except KeyError:
        valid = ", ".join(SOIL_CLASSES)
        raise ValueError(f"unknown soil class {name!r}; valid classes: {valid}") from None


# ---------------------------------------------------------------------------------------------
# Fundamental Earthmoving Equation
# ---------------------------------------------------------------------------------------------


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


# ---------------------------------------------------------------------------------------------
# Model constants
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class SoilParams:
    """Constants of the non-FEE parts of the resistance model and of its stochastic layers.

    Defaults are chosen for a 20-t class machine (1.2 m wide, ≈ 1.2 m³ bucket). With them,
    and the stochastic layers at their means, a 0.3 m deep horizontal drag at 0.5 m/s with
    ρ = 45° and a half-full bucket meets ≈ 31 kN in loam (Zelenin: 32–64 kN for that cut in
    medium soil) and ≈ 127 kN in stiff clay, ≈ 159 kN at 0.4 m — beyond the ≈ 100–150 kN a
    20-t machine delivers, so such a cut stalls it (``docs/sources.md``).

    Attributes
    ----------
    calibration : float
        Multiplies the whole soil resistance (not the rock spring). 1.4 lifts the bare
        components (FEE + side plates + edge + contents ≈ 22 kN for the loam case above) to
        the lower end of Zelenin's range without pushing 0.3 m of stiff clay past ≈ 130 kN;
        FEE alone is known to be low for a bucket.
    side_plate_length_m : float
        Length of each side plate in contact with the soil (≈ bucket depth), m (Balovnev); 0: none
        (a flat blade, `blade_force`).
    edge_thickness_m : float
        Effective blunt thickness of the cutting edge / teeth, m; the edge area is
        w × min(d, thickness), so the term grows in over the first few cm of depth.
    edge_bearing_factor : float
        Bearing factor of the blunt edge: pressure = factor × (c + γ g d). 9 is Skempton's
        deep-footing N_c.
    content_friction : float
        μ of the contents: the incoming soil must shove the contents (mass × g) along
        (Hemami 1994's "resistance to moving the material in the bucket"); 0.5 ≈ soil-on-soil.
    content_ramp_depth_m : float
        The contents term grows linearly to full over this cut depth, m (continuous touchdown).
    heap_length_m : float
        Length of the spoil heap ahead of the lip along the cut, m; heap height =
        heap_m3 / (w × heap_length_m).
    rake_min_rad, rake_max_rad : float
        Clamp of the rake angle, rad. Below 20° FEE's adhesion term turns negative for the
        clays (an artefact); above 90° the blade would be pushed heel first, which this model
        treats as a vertical blade.
    regularisation_speed_m_s : float
        v0 of the tanh(|v| / v0) regularisation near standstill, m/s.
    cohesion_cov : float
        COV of the per-run lognormal cohesion (and adhesion) draw (Phoon & Kulhawy 1999).
    tan_friction_cov : float
        COV of the per-run normal draw of tan φ, clipped at ±3σ.
    spatial_cov : float
        COV of the lognormal spatial strength multiplier m(x).
    spatial_correlation_m : float
        Exponential correlation length of m(x), m.
    spatial_cell_m : float
        Grid spacing on which m(x) is sampled (then linearly interpolated), m.
    noise_cov : float
        COV of the lognormal time-correlated shear-failure multiplier.
    noise_tau_s : float
        Correlation time τ of that multiplier (Ornstein–Uhlenbeck, sampled on the
        `NOISE_GRID_S` grid), s; at least `NOISE_TAU_MIN_S`.
    rock_density_per_m : float
        Poisson rate of rocks per metre of x, 1/m (depths spread over ``rock_max_depth_m``).
    rock_max_depth_m : float
        Rock centres are uniform between their radius and this depth below ground, m.
    rock_radius_min_m, rock_radius_max_m : float
        Uniform range of rock radii, m.
    rock_break_min_n, rock_break_max_n : float
        Uniform range of the force that dislodges a rock, N. The upper end exceeds a 20-t
        machine's ≈ 140 kN bucket force, so some rocks stall the bucket.
    rock_stiffness_n_m : float
        Contact stiffness of a rock, N/m (150 kN at 15 mm).
    rock_release_m : float
        Tip travel, while in contact, over which a rock that has broken loose stops resisting,
        m: its force, capped at the break force, falls linearly to zero over this travel (the
        ground around it failing as it is shoved aside), and then it is gone. A rock that
        vanished in one plant step would be a force step the bucket never meets.
    """

    calibration: float = 1.4
    side_plate_length_m: float = 1.0
    edge_thickness_m: float = 0.02
    edge_bearing_factor: float = 9.0
    content_friction: float = 0.5
    content_ramp_depth_m: float = 0.05
    heap_length_m: float = 0.5
    rake_min_rad: float = 20.0 * _DEG
    rake_max_rad: float = 90.0 * _DEG
    regularisation_speed_m_s: float = 0.01
    cohesion_cov: float = 0.30
    tan_friction_cov: float = 0.10
    spatial_cov: float = 0.20
    spatial_correlation_m: float = 2.0
    spatial_cell_m: float = 0.05
    noise_cov: float = 0.15
    noise_tau_s: float = 0.2
    rock_density_per_m: float = 0.1
    rock_max_depth_m: float = 1.5
    rock_radius_min_m: float = 0.05
    rock_radius_max_m: float = 0.25
    rock_break_min_n: float = 10e3
    rock_break_max_n: float = 200e3
    rock_stiffness_n_m: float = 1e7
    rock_release_m: float = 0.02

    def __post_init__(self) -> None:
        positive = ("calibration", "edge_thickness_m",
                    "content_ramp_depth_m", "heap_length_m", "regularisation_speed_m_s",
                    "spatial_correlation_m", "spatial_cell_m", "noise_tau_s",
                    "rock_max_depth_m", "rock_radius_min_m", "rock_stiffness_n_m", "rock_release_m",
                    "rock_break_min_n")
        non_negative = ("side_plate_length_m", "edge_bearing_factor", "content_friction", "cohesion_cov",
                        "tan_friction_cov", "spatial_cov", "noise_cov", "rock_density_per_m")
        for f in positive:
            v = getattr(self, f)
            _require(math.isfinite(v) and v > 0.0, f, "must be finite and > 0", v)
        for f in non_negative:
            v = getattr(self, f)
            _require(math.isfinite(v) and v >= 0.0, f, "must be finite and >= 0", v)
        _require(self.noise_tau_s >= NOISE_TAU_MIN_S, "noise_tau_s",
                 f"must be >= {NOISE_TAU_MIN_S} s (ten periods of the noise's grid)", self.noise_tau_s)
        _require(self.tan_friction_cov < 1.0 / 3.0, "tan_friction_cov",
                 "must be < 1/3 (tan phi clipped at 3 sigma must stay > 0)",
                 self.tan_friction_cov)
        _require(0.0 < self.rake_min_rad < self.rake_max_rad < math.pi, "rake_min_rad",
                 "must satisfy 0 < rake_min_rad < rake_max_rad < pi", self.rake_min_rad)
        _require(self.rock_radius_max_m >= self.rock_radius_min_m, "rock_radius_max_m",
                 "must be >= rock_radius_min_m", self.rock_radius_max_m)
        _require(self.rock_break_max_n >= self.rock_break_min_n, "rock_break_max_n",
                 "must be >= rock_break_min_n", self.rock_break_max_n)
        # Otherwise a tip could be pushed through a rock's centre before it breaks free.
        _require(self.rock_stiffness_n_m * self.rock_radius_min_m > self.rock_break_max_n,
                 "rock_stiffness_n_m",
                 "times rock_radius_min_m must exceed rock_break_max_n", self.rock_stiffness_n_m)

    def without_noise(self) -> SoilParams:
        """The same constants with every stochastic layer switched off.

        Nominal soil values, m(x) ≡ 1, no time noise, no rocks — for reference values and
        calibration.
        """
        return dataclasses.replace(self, cohesion_cov=0.0, tan_friction_cov=0.0,
                                   spatial_cov=0.0, noise_cov=0.0, rock_density_per_m=0.0)


# ---------------------------------------------------------------------------------------------
# One seeded run
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Rock:
    """A rock (cobble/boulder) buried in the cut.

    Attributes
    ----------
    x_m, y_m : float
        Centre, m (absolute, same frame as the tool point).
    radius_m : float
        Radius, m.
    break_force_n : float
        Contact force that dislodges it, N.
    """

    x_m: float
    y_m: float
    radius_m: float
    break_force_n: float

    def __post_init__(self) -> None:
        _require(math.isfinite(self.x_m), "x_m", "must be finite", self.x_m)
        _require(math.isfinite(self.y_m), "y_m", "must be finite", self.y_m)
        _require(self.radius_m > 0.0, "radius_m", "must be > 0", self.radius_m)
        _require(self.break_force_n > 0.0, "break_force_n", "must be > 0", self.break_force_n)


@dataclass(frozen=True, slots=True)
class RockEvent:
    """Record of a rock being dislodged.

    Attributes
    ----------
    rock_index : int
        Index into :attr:`SoilRealization.rocks`.
    rock : Rock
        The rock.
    force_n : float
        Contact force that broke it free (> ``rock.break_force_n``), N.
    t_s : float
        Model time (sum of ``dt_s`` of all wrench calls, this one included), s.
    """

    rock_index: int
    rock: Rock
    force_n: float
    t_s: float


@dataclass(frozen=True, slots=True)
class SoilZone:
    """A box of different ground: its soil replaces the main soil while the tool point is inside.

    Inside means ``x_min_m ≤ x ≤ x_max_m`` and ``depth_min_m ≤ depth ≤ depth_max_m`` for the
    tool point, the depth measured below the **original** (uncut) surface at its x. The zone's
    soil then supplies γ, c, φ, δ and c_a of the cutting resistance (FEE, side plates, blunt
    edge); the bucket contents and the heap ahead of the lip stay the main soil's (their loose
    density sets the contents friction and the surcharge). Where zones overlap, the later one
    in :attr:`SoilRealization.zones` wins.

    Attributes
    ----------
    x_min_m, x_max_m : float
        Horizontal extent, m, ``x_min_m < x_max_m``.
    depth_min_m, depth_max_m : float
        Extent below the original surface, m, ``0 ≤ depth_min_m < depth_max_m``.
    soil : SoilClass
        Nominal soil of the zone (the run's per-run draws scale it as they scale the main
        soil).
    """

    x_min_m: float
    x_max_m: float
    depth_min_m: float
    depth_max_m: float
    soil: SoilClass

    def __post_init__(self) -> None:
        _require(math.isfinite(self.x_min_m) and math.isfinite(self.x_max_m)
                 and self.x_min_m < self.x_max_m, "x_max_m", "must be finite and > x_min_m",
                 self.x_max_m)
        _require(math.isfinite(self.depth_min_m) and self.depth_min_m >= 0.0, "depth_min_m",
                 "must be finite and >= 0", self.depth_min_m)
        _require(math.isfinite(self.depth_max_m) and self.depth_max_m > self.depth_min_m,
                 "depth_max_m", "must be finite and > depth_min_m", self.depth_max_m)
        _require(isinstance(self.soil, SoilClass), "soil", "must be a SoilClass", self.soil)


#: Node spacing of the original-surface profile a zone keeps to measure depth, m.
ZONE_GROUND_DX_M = 0.01


def _lognormal_sigma(cov: float) -> float:
    # A lognormal with mean 1 and coefficient of variation COV has log-σ² = ln(1 + COV²).
    return math.sqrt(math.log1p(cov * cov))


@dataclass(frozen=True, slots=True)
class SoilRealization:
    """The frozen draws of one seeded run (built by :meth:`draw`).

    Attributes
    ----------
    nominal : SoilClass
        The soil class as given.
    soil : SoilClass
        The per-run soil: cohesion and adhesion times one lognormal draw (COV
        ``params.cohesion_cov``), tan φ times a clipped normal draw (COV
        ``params.tan_friction_cov``); γ, δ, swell nominal.
    params : SoilParams
        Model constants.
    seed : int
        The seed everything was drawn from.
    width_m : float
        Bucket cutting width, m.
    capacity_m3 : float
        Heaped bucket capacity, m³ (turns ``fill_frac`` into a contents mass).
    x_min_m, x_max_m : float
        Extent of the stochastic fields along x, m (clamped outside).
    spatial_multiplier : tuple of float
        m(x) at ``x_min_m + k · spatial_dx_m``; mean 1, lognormal, exponential correlation.
    spatial_dx_m : float
        Node spacing of ``spatial_multiplier``, m.
    rocks : tuple of Rock
        Rocks sorted by x.
    rake_grid_rad : tuple of float
        Rake nodes of the FEE table, rad (uniform, ``rake_min_rad``…``rake_max_rad``).
    mix_grid : tuple of float
        Nodes of t = P / (P + c + c_a) in [0, 1] (uniform), P = γ g d + 2q.
    fee_table : tuple of float
        min over β of t N_γ + (1 − t) (c N_c + c_a N_a) / (c + c_a) for the per-run soil,
        row-major (t, ρ). Then F = w d (P + c + c_a) · table — an exact rewriting of FEE.
    zones : tuple of SoilZone
        Boxes of different ground, in order (later ones win where they overlap).
    zone_soils : tuple of SoilClass
        The per-run soil of each zone (the same draws as ``soil``: cohesion and adhesion times
        the one lognormal factor, tan φ times the one normal factor).
    zone_fee_tables : tuple of tuple of float
        ``fee_table`` of each zone's per-run soil (same grids).
    zone_ground : tuple of tuple of float
        Original surface height of each zone at ``x_min_m + k · ZONE_GROUND_DX_M`` (the
        last node at ``x_max_m``; spacing ``zone_ground_dx_m``), m.
    zone_ground_dx_m : tuple of float
        That spacing per zone, m (≤ `ZONE_GROUND_DX_M`).

    The time-noise stream is not stored: :class:`SoilModel` re-derives it from ``seed``.
    """

    nominal: SoilClass
    soil: SoilClass
    params: SoilParams
    seed: int
    width_m: float
    capacity_m3: float
    x_min_m: float
    x_max_m: float
    spatial_multiplier: tuple[float, ...]
    spatial_dx_m: float
    rocks: tuple[Rock, ...]
    rake_grid_rad: tuple[float, ...]
    mix_grid: tuple[float, ...]
    fee_table: tuple[float, ...]
    zones: tuple[SoilZone, ...] = ()
    zone_soils: tuple[SoilClass, ...] = ()
    zone_fee_tables: tuple[tuple[float, ...], ...] = ()
    zone_ground: tuple[tuple[float, ...], ...] = ()
    zone_ground_dx_m: tuple[float, ...] = ()

    @classmethod
    def draw(cls, soil: SoilClass | str, params: SoilParams, seed: int, x_min_m: float,
             x_max_m: float, width_m: float, capacity_m3: float,
             ground_y_m: float | Callable[[float], float] = 0.0,
             rocks: tuple[Rock, ...] | list[Rock] | None = None,
             extra_rocks: tuple[Rock, ...] | list[Rock] = (),
             zones: tuple[SoilZone, ...] | list[SoilZone] = ()) -> SoilRealization:
        """Draw one run from ``numpy.random.default_rng(seed)``.

        The generator is split (``Generator.spawn``) into independent streams for the
        parameters, the spatial field, the rocks and the time noise, so changing e.g. the
        field extent does not change the rocks.

        Parameters
        ----------
        soil : SoilClass or str
            Nominal soil (a :data:`SOIL_CLASSES` name is looked up).
        params : SoilParams
            Model constants.
        seed : int
            Non-negative integer seed.
        x_min_m, x_max_m : float
            Extent of the cut along x, m (the field is clamped outside).
        width_m : float
            Bucket cutting width, m.
        capacity_m3 : float
            Heaped bucket capacity, m³.
        ground_y_m : float or callable, optional
            Original ground height, m, or a function x → height (e.g.
            ``Terrain.surface_y``); rock depths are measured below it.
        rocks : sequence of Rock, optional
            Use exactly these rocks instead of the Poisson draw (scripted scenarios/tests).
        extra_rocks : sequence of Rock, optional
            Scripted rocks added to the Poisson draw (or to ``rocks``); the drawn rocks are the
            same as without them.
        zones : sequence of SoilZone, optional
            Boxes of different ground; depths are measured below ``ground_y_m``. No zones: the
            realization and every force are exactly those of a run without this argument.

        Returns
        -------
        SoilRealization

        Raises
        ------
        ValueError
            Naming the bad argument.
        """
        if isinstance(soil, str):
            soil = soil_class(soil)
        _require(isinstance(seed, (int, np.integer)) and not isinstance(seed, bool)
                 and seed >= 0, "seed", "must be a non-negative int", seed)
        _require(math.isfinite(x_min_m) and math.isfinite(x_max_m) and x_max_m > x_min_m,
                 "x_max_m", "must be finite and > x_min_m", x_max_m)
        _require(math.isfinite(width_m) and width_m > 0.0, "width_m", "must be finite and > 0",
                 width_m)
        _require(math.isfinite(capacity_m3) and capacity_m3 > 0.0, "capacity_m3",
                 "must be finite and > 0", capacity_m3)
        ground = ground_y_m if callable(ground_y_m) else (lambda _x, _y=float(ground_y_m): _y)

        rng_params, rng_field, rng_rocks, _ = _streams(int(seed))

        # Per-run draws (Phoon & Kulhawy 1999 COVs): lognormal cohesion with mean = nominal,
        # normal tan φ; both clipped at ±3σ. Adhesion follows cohesion (c_a ≈ α c_u).
        s_c = _lognormal_sigma(params.cohesion_cov)
        z_c, z_phi = np.clip(rng_params.standard_normal(2), -3.0, 3.0)
        c_factor = math.exp(s_c * float(z_c) - 0.5 * s_c * s_c)
        phi_factor = 1.0 + params.tan_friction_cov * float(z_phi)

        def per_run(nominal: SoilClass) -> SoilClass:
            tan_phi = math.tan(nominal.friction_rad) * phi_factor
            return dataclasses.replace(
                nominal, cohesion_pa=nominal.cohesion_pa * c_factor,
                adhesion_pa=nominal.adhesion_pa * c_factor, friction_rad=math.atan(tan_phi))

        run_soil = per_run(soil)

        # Spatial multiplier: exponential covariance exp(−|Δx|/ℓ) sampled exactly by an AR(1)
        # on the grid, z_{k+1} = a z_k + √(1−a²) ε_k with a = exp(−Δx/ℓ); m = exp(s z − s²/2).
        n_nodes = max(2, math.ceil((x_max_m - x_min_m) / params.spatial_cell_m) + 1)
        dx = (x_max_m - x_min_m) / (n_nodes - 1)
        a = math.exp(-dx / params.spatial_correlation_m)
        b = math.sqrt(1.0 - a * a)
        eps = rng_field.standard_normal(n_nodes)
        z = np.empty(n_nodes)
        z[0] = eps[0]
        for k in range(1, n_nodes):
            z[k] = a * z[k - 1] + b * eps[k]
        s_m = _lognormal_sigma(params.spatial_cov)
        field = tuple(np.exp(s_m * z - 0.5 * s_m * s_m).tolist())

        if rocks is None:
            rocks = _draw_rocks(rng_rocks, params, x_min_m, x_max_m, ground)
        extra_rocks = tuple(extra_rocks)
        for i, rk in enumerate(extra_rocks):
            _require(isinstance(rk, Rock), f"extra_rocks[{i}]", "must be a Rock", rk)
        rocks = tuple(sorted(tuple(rocks) + extra_rocks, key=lambda r: r.x_m))

        rake_grid, mix_grid, table = _fee_table(run_soil, params)

        zones = tuple(zones)
        zone_soils, zone_tables, zone_ground, zone_dx = [], [], [], []
        for i, zone in enumerate(zones):
            _require(isinstance(zone, SoilZone), f"zones[{i}]", "must be a SoilZone", zone)
            z_soil = per_run(zone.soil)
            zone_soils.append(z_soil)
            zone_tables.append(_fee_table(z_soil, params)[2])
            n = max(1, math.ceil((zone.x_max_m - zone.x_min_m) / ZONE_GROUND_DX_M))
            zdx = (zone.x_max_m - zone.x_min_m) / n
            zone_ground.append(tuple(float(ground(zone.x_min_m + k * zdx))
                                     for k in range(n + 1)))
            zone_dx.append(zdx)
        return cls(nominal=soil, soil=run_soil, params=params, seed=int(seed),
                   width_m=float(width_m), capacity_m3=float(capacity_m3),
                   x_min_m=float(x_min_m), x_max_m=float(x_max_m),
                   spatial_multiplier=field, spatial_dx_m=dx, rocks=rocks,
                   rake_grid_rad=rake_grid, mix_grid=mix_grid, fee_table=table,
                   zones=zones, zone_soils=tuple(zone_soils),
                   zone_fee_tables=tuple(zone_tables), zone_ground=tuple(zone_ground),
                   zone_ground_dx_m=tuple(zone_dx))

    def zone_at(self, x_m: float, y_m: float) -> int | None:
        """Index of the zone whose box holds the point (x, y), m — the last such zone — or
        None (the main soil). The depth is the original surface height at x minus y."""
        for i in range(len(self.zones) - 1, -1, -1):
            zone = self.zones[i]
            if zone.x_min_m <= x_m <= zone.x_max_m:
                depth = _zone_ground_at(self.zone_ground[i], zone.x_min_m,
                                        self.zone_ground_dx_m[i], x_m) - y_m
                if zone.depth_min_m <= depth <= zone.depth_max_m:
                    return i
        return None

    def spatial_multiplier_at(self, x_m: float) -> float:
        """m(x), linearly interpolated, clamped outside [x_min_m, x_max_m] (dimensionless)."""
        f = (x_m - self.x_min_m) / self.spatial_dx_m
        last = len(self.spatial_multiplier) - 1
        if f <= 0.0:
            return self.spatial_multiplier[0]
        if f >= last:
            return self.spatial_multiplier[last]
        i = int(f)
        m0 = self.spatial_multiplier[i]
        return m0 + (f - i) * (self.spatial_multiplier[i + 1] - m0)


def _zone_ground_at(heights: tuple[float, ...] | list[float], x0_m: float, dx_m: float,
                    x_m: float) -> float:
    """Original surface height at x_m from a zone's profile (linear, clamped), m."""
    f = (x_m - x0_m) / dx_m
    last = len(heights) - 1
    if f <= 0.0:
        return heights[0]
    if f >= last:
        return heights[last]
    i = int(f)
    return heights[i] + (f - i) * (heights[i + 1] - heights[i])


def _streams(seed: int) -> list[np.random.Generator]:
    """The four independent streams of a run: parameters, spatial field, rocks, time noise.

    All from ``numpy.random.default_rng(seed)`` (``Generator.spawn``), never the global RNG.
    """
    return np.random.default_rng(seed).spawn(4)


def _draw_rocks(rng: np.random.Generator, params: SoilParams, x_min_m: float, x_max_m: float,
                ground: Callable[[float], float]) -> tuple[Rock, ...]:
    # Homogeneous Poisson process in x; radius and break force uniform over their ranges;
    # centre depth uniform between the radius (just buried) and rock_max_depth_m.
    n = int(rng.poisson(params.rock_density_per_m * (x_max_m - x_min_m)))
    xs = rng.uniform(x_min_m, x_max_m, n)
    radii = rng.uniform(params.rock_radius_min_m, params.rock_radius_max_m, n)
    u_depth = rng.uniform(0.0, 1.0, n)
    breaks = rng.uniform(params.rock_break_min_n, params.rock_break_max_n, n)
    out = []
    for x, r, u, fb in zip(xs.tolist(), radii.tolist(), u_depth.tolist(), breaks.tolist()):
        depth = r + u * max(0.0, params.rock_max_depth_m - r)
        out.append(Rock(x, float(ground(x)) - depth, r, fb))
    return tuple(out)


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


# ---------------------------------------------------------------------------------------------
# The stateful shell: per-step wrench
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class WrenchBreakdown:
    """Components of the last :meth:`SoilModel.wrench` call (ground truth for logs/tests).

    Soil terms are before the common scale. The returned force is
    −scale · [(fee_horizontal_n + side_n + edge_n + content_n) û + fee_vertical_n n̂] plus the
    rock force (û the direction of travel, n̂ its normal on the blade's side).

    Attributes
    ----------
    depth_m : float
        Cut depth d, m.
    rake_rad : float
        Rake angle ρ used (after clamping), rad.
    surcharge_pa : float
        Surcharge q from the heap, Pa.
    fee_n : float
        FEE force F, N.
    fee_horizontal_n, fee_vertical_n : float
        H and V, N.
    side_n : float
        Side-plate friction, N.
    edge_n : float
        Blunt edge / teeth penetration resistance, N.
    content_n : float
        Contents friction, N.
    scale : float
        calibration × m(x) × noise × tanh(|v| / v0).
    spatial_multiplier, noise_multiplier : float
        m(x) and the time-noise multiplier.
    rock_fx_n, rock_fy_n : float
        Rock contact force on the bucket, N.
    zone : int or None
        Index of the :class:`SoilZone` whose soil acted (into
        :attr:`SoilRealization.zones`), None for the main soil (or no soil force).
    rock_mz_nm : float
        Moment of the rock contact forces about the tool point, N·m (a rock touching the
        bucket's chord behind the tool point).
    """

    depth_m: float
    rake_rad: float
    surcharge_pa: float
    fee_n: float
    fee_horizontal_n: float
    fee_vertical_n: float
    side_n: float
    edge_n: float
    content_n: float
    scale: float
    spatial_multiplier: float
    noise_multiplier: float
    rock_fx_n: float
    rock_fy_n: float
    zone: int | None = None
    rock_mz_nm: float = 0.0


class SoilModel:
    """One seeded run of the soil: frozen draws plus the little state that evolves.

    The evolving state is the Ornstein–Uhlenbeck noise value and its random stream, the set
    of rocks still in place, the dislodge events and the model time. :meth:`reset` restores
    the initial state, so a run can be replayed bit-identically.

    Parameters
    ----------
    realization : SoilRealization
        The draws (see :meth:`realize`).
    chord_m : float
        Length of the bucket's chord, tool point → bucket joint (the machine's ``a3``), m, along
        which rocks touch the bucket; 0: the tool point alone.
    """

    __slots__ = (
        "realization", "_noise_rng", "_normals", "_normal_i", "_xi", "_xi_prev", "_noise_k", "_noise_u",
        "_noise_m", "_t_s", "_noise_a", "_noise_b", "_inv_grid", "_alive", "_held", "_inv_release", "_events", "_rock_x", "_rock_y",
        "_rock_r", "_rock_fb", "_rock_r_max", "_field", "_field_last", "_field_x0",
        "_field_inv_dx", "_table", "_n_rake", "_rake0", "_inv_drake", "_inv_dmix",
        "_rake_min", "_rake_max", "_gamma_g", "_c", "_ca", "_delta", "_tan_delta", "_k0",
        "_side_len2", "_edge_k", "_edge_t", "_content_k", "_content_inv_ramp", "_q_per_m3",
        "_width", "_cal", "_inv_v0", "_noise_s", "_noise_half_s2",
        "_stiffness", "_last", "_last_mix_cell", "_zones", "_zone_x_lo", "_zone_x_hi", "_chord",
    )

    _NORMAL_BLOCK = 4096

    def __init__(self, realization: SoilRealization, chord_m: float = 0.0) -> None:
        if not (math.isfinite(chord_m) and chord_m >= 0.0):
            raise ValueError(f"chord_m: must be finite and >= 0, got {chord_m!r}")
        self.realization = realization
        self._chord = float(chord_m)
        r, p, s = realization, realization.params, realization.soil
        g = GRAVITY_M_S2
        # Hot-path constants as plain floats/lists (attribute + list access beats numpy
        # scalars by ~3x at this size).
        self._field = list(r.spatial_multiplier)
        self._field_last = len(self._field) - 1
        self._field_x0 = r.x_min_m
        self._field_inv_dx = 1.0 / r.spatial_dx_m
        self._table = list(r.fee_table)
        self._n_rake = len(r.rake_grid_rad)
        self._rake0 = r.rake_grid_rad[0]
        self._inv_drake = (self._n_rake - 1) / (r.rake_grid_rad[-1] - r.rake_grid_rad[0])
        self._inv_dmix = float(len(r.mix_grid) - 1)
        self._last_mix_cell = len(r.mix_grid) - 2
        self._rake_min = p.rake_min_rad
        self._rake_max = p.rake_max_rad
        self._gamma_g = s.density_kg_m3 * g
        self._c = s.cohesion_pa
        self._ca = s.adhesion_pa
        self._delta = s.metal_friction_rad
        self._tan_delta = math.tan(s.metal_friction_rad)
        # Jaky: K0 = 1 − sin φ (at-rest earth-pressure coefficient on the side plates)
        self._k0 = 1.0 - math.sin(s.friction_rad)
        self._side_len2 = 2.0 * p.side_plate_length_m
        self._edge_k = p.edge_bearing_factor * r.width_m
        self._edge_t = p.edge_thickness_m
        # contents mass = fill · capacity · γ_loose; friction = μ m g
        self._content_k = p.content_friction * r.capacity_m3 * s.loose_density_kg_m3 * g
        self._content_inv_ramp = 1.0 / p.content_ramp_depth_m
        # q = γ_loose g h_heap, h_heap = heap_m3 / (w L_heap)
        self._q_per_m3 = s.loose_density_kg_m3 * g / (r.width_m * p.heap_length_m)
        self._width = r.width_m
        self._cal = p.calibration
        self._inv_v0 = 1.0 / p.regularisation_speed_m_s
        self._noise_s = _lognormal_sigma(p.noise_cov)
        self._noise_half_s2 = 0.5 * self._noise_s * self._noise_s
        # the noise lives on a fixed time grid (NOISE_GRID_S), whatever the plant's step
        self._inv_grid = 1.0 / NOISE_GRID_S
        self._noise_a = math.exp(-NOISE_GRID_S / p.noise_tau_s)
        self._noise_b = math.sqrt(1.0 - self._noise_a * self._noise_a)
        self._stiffness = p.rock_stiffness_n_m
        self._inv_release = 1.0 / p.rock_release_m
        self._rock_x = [rk.x_m for rk in r.rocks]
        self._rock_y = [rk.y_m for rk in r.rocks]
        self._rock_r = [rk.radius_m for rk in r.rocks]
        self._rock_fb = [rk.break_force_n for rk in r.rocks]
        self._rock_r_max = max(self._rock_r, default=0.0)
        # zones, last first (the later zone wins): box, original-surface profile and the
        # soil constants that replace the main soil's inside the box
        zones = []
        for i, (zone, zs, ztab, zground, zdx) in enumerate(zip(
                r.zones, r.zone_soils, r.zone_fee_tables, r.zone_ground, r.zone_ground_dx_m)):
            consts = (zs.density_kg_m3 * g, zs.cohesion_pa, zs.adhesion_pa, list(ztab),
                      zs.metal_friction_rad, math.tan(zs.metal_friction_rad),
                      1.0 - math.sin(zs.friction_rad))
            zones.append((zone.x_min_m, zone.x_max_m, zone.depth_min_m, zone.depth_max_m,
                          list(zground), 1.0 / zdx, len(zground) - 1, i, consts))
        zones.reverse()
        self._zones = zones
        self._zone_x_lo = min((z[0] for z in zones), default=0.0)
        self._zone_x_hi = max((z[1] for z in zones), default=0.0)
        self.reset()

    @classmethod
    def realize(cls, soil: SoilClass | str, params: SoilParams, seed: int, x_min_m: float,
                x_max_m: float, width_m: float, capacity_m3: float,
                ground_y_m: float | Callable[[float], float] = 0.0,
                rocks: tuple[Rock, ...] | list[Rock] | None = None,
                extra_rocks: tuple[Rock, ...] | list[Rock] = (),
                zones: tuple[SoilZone, ...] | list[SoilZone] = (), chord_m: float = 0.0) -> SoilModel:
        """Draw a :class:`SoilRealization` (same arguments as :meth:`SoilRealization.draw`)
        and wrap it in a fresh model; ``chord_m`` as for the model."""
        return cls(SoilRealization.draw(soil, params, seed, x_min_m, x_max_m, width_m,
                                        capacity_m3, ground_y_m, rocks, extra_rocks, zones), chord_m)

    def reset(self) -> None:
        """Restore the initial state: noise stream from its seed, all rocks back, no events,
        time 0."""
        self._noise_rng = _streams(self.realization.seed)[3]
        self._normals = self._noise_rng.standard_normal(self._NORMAL_BLOCK).tolist()
        # OU started from its stationary distribution N(0, 1).
        self._xi = self._xi_prev = self._normals[0]
        self._normal_i = 1
        self._noise_k = 0  # the grid point ξ_k = _xi, ξ_{k−1} = _xi_prev
        self._noise_u = 0.0  # model time in grid periods
        self._noise_m = math.exp(self._noise_s * self._xi - self._noise_half_s2)
        self._t_s = 0.0
        self._alive = [True] * len(self._rock_x)
        # the share of its break force a rock that has broken loose still resists with (1.0
        # while it holds)
        self._held = [1.0] * len(self._rock_x)
        self._events: list[RockEvent] = []
        self._last = None

    @property
    def events(self) -> tuple[RockEvent, ...]:
        """Rock dislodge events so far, in order."""
        return tuple(self._events)

    @property
    def rocks_in_place(self) -> tuple[Rock, ...]:
        """Rocks still in the ground (one that broke loose stays until it has been shoved
        ``rock_release_m``)."""
        return tuple(rk for rk, a in zip(self.realization.rocks, self._alive) if a)

    @property
    def time_s(self) -> float:
        """Model time, the sum of all ``dt_s`` passed to :meth:`wrench`, s."""
        return self._t_s

    @property
    def noise_multiplier(self) -> float:
        """Current value of the time-correlated shear-failure multiplier (dimensionless)."""
        return self._noise_m

    def breakdown(self) -> WrenchBreakdown:
        """Components of the last :meth:`wrench` call (all zero before the first call)."""
        if self._last is None:
            return WrenchBreakdown(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0,
                                   self._noise_m, 0.0, 0.0)
        return WrenchBreakdown(*self._last)

    def wrench(self, tip_x_m: float, tip_y_m: float, tip_vx_m_s: float, tip_vy_m_s: float,
               bucket_angle_rad: float, surface_y_m: float, fill_frac: float,
               heap_m3: float, dt_s: float) -> tuple[float, float, float]:
        """Soil wrench on the bucket for one simulator step (the plant's hot path).

        Advances the time noise by ``dt_s`` (on its grid, `NOISE_GRID_S`), checks rock contacts
        (may dislodge a rock and record an event), and evaluates the cutting resistance.

        Geometry. e = (cos φ, sin φ) is the direction bucket joint → tool point (φ =
        ``bucket_angle_rad``), û = v / |v| the direction of travel. The blade runs from the
        tool point back along −e; FEE's rake ρ is the angle between that blade and −û (so a
        vertical blade moving horizontally has ρ = 90°, a blade leaning back like a ramp a small
        ρ): cos ρ = (−e)·(−û) = e·û. ρ is clamped to [rake_min_rad, rake_max_rad]. n̂ is the
        unit normal to û on the blade's side (n̂·(−e) ≥ 0) — "up" towards the free surface in
        FEE's picture.

        Forces (all lumped at the tool point):

        * FEE (Reece 1964; McKyes 1985) with depth d = max(0, surface − tip_y) and surcharge
          q = γ_loose g · heap_m3 / (w · heap_length_m); H = F sin(ρ+δ) acts along −û.
          V = F cos(ρ+δ) acts along −n̂: into the soil for ρ+δ < 90° (a raked blade is drawn
          in), out of it for ρ+δ > 90° — the sign the wedge's force balance gives.
        * Side plates (Balovnev): 2 · d · L · [K0 (γ g d / 2 + q) tan δ + c_a], along −û.
        * Blunt edge / teeth: k (c + γ g d) · w · min(d, t_edge), along −û.
        * Contents: μ · fill · capacity · γ_loose · g · min(1, d / ramp), along −û. The
          contents' weight is NOT included (the arm dynamics carries the payload mass).

        Zones: if the tool point lies in a :class:`SoilZone`'s box (x and depth below the
        original surface; the last such zone wins), that zone's per-run γ, c, φ, δ, c_a
        replace the main soil's in FEE, the side plates and the edge; the contents and the
        heap's surcharge keep the main soil's loose density. With no zones this path is not
        entered.

        All soil terms are scaled by calibration · m(x) · noise · tanh(|v| / v0): at zero
        speed the soil force is exactly 0 and it never pushes the bucket along its motion.
        Above ground (d = 0) the soil part is exactly 0.

        Rocks: the bucket meets a rock along its chord, the segment from the tool point back
        to the bucket joint (``chord_m``, the machine's a3; the bucket's bottom and back lie
        just outside it, so the chord is the outline a little short): a rock whose circle
        contains a point of the chord pushes the chord's point nearest its centre out
        radially with stiffness × penetration (opposing motion into the rock; a rock hit on its
        top pushes the bucket up and over it, and the bucket rides it until its heel is past,
        instead of its body passing through). A contact behind the tool point adds its moment
        about the tool point, Mz. When that force exceeds the rock's break force the rock
        breaks loose (an event recorded): from then on its force is capped at the break force
        and falls linearly with the tip's travel in contact, to zero after
        ``rock_release_m``, when the rock is removed. A rock stronger
        than the machine keeps producing the spring force; the hydraulics stall.

        Parameters
        ----------
        tip_x_m, tip_y_m : float
            Tool-point position, m.
        tip_vx_m_s, tip_vy_m_s : float
            Tool-point velocity, m/s.
        bucket_angle_rad : float
            φ, direction of the line bucket joint → tool point from +x, rad (CCW).
        surface_y_m : float
            Height of the uncut ground at the lip, m
            (``Terrain.surface_at_lip_y``).
        fill_frac : float
            Bucket fill, loose volume / heaped capacity (``BucketFill.fill_frac``).
        heap_m3 : float
            Loose volume heaped ahead of the lip, m³ (``BucketFill.heap_m3``).
        dt_s : float
            Time step since the previous call, s (advances the noise; 0 leaves it).

        Returns
        -------
        tuple of float
            (Fx_n, Fy_n, Mz_nm): force on the bucket, N, and moment about the tool point,
            N·m — the soil's terms are lumped at the tool point, so Mz is the rocks' alone.
        """
        # --- time noise: ξ on the grid t_k = k·NOISE_GRID_S (exact OU steps, ξ_k = a ξ_{k−1}
        # + √(1−a²) ε_k, one normal per grid point), linear between grid points: the same path
        # at any plant step
        if dt_s > 0.0:
            u = self._noise_u + dt_s * self._inv_grid
            self._noise_u = u
            k = self._noise_k
            if k < u:
                xi = self._xi
                i = self._normal_i
                while k < u:
                    if i >= self._NORMAL_BLOCK:
                        self._normals = self._noise_rng.standard_normal(self._NORMAL_BLOCK).tolist()
                        i = 0
                    self._xi_prev = xi
                    xi = self._noise_a * xi + self._noise_b * self._normals[i]
                    i += 1
                    k += 1
                self._xi = xi
                self._normal_i = i
                self._noise_k = k
            if u == k:
                xi = self._xi
            else:
                xi = self._xi_prev + (u - (k - 1)) * (self._xi - self._xi_prev)
            self._noise_m = math.exp(self._noise_s * xi - self._noise_half_s2)
            self._t_s += dt_s

        fx = 0.0
        fy = 0.0
        rock_fx = 0.0
        rock_fy = 0.0
        rock_mz = 0.0
        # --- rocks against the bucket's chord, tool point → bucket joint (length chord_m; 0: the
        # tool point alone): only those whose x lies within the largest radius of it
        speed = math.hypot(tip_vx_m_s, tip_vy_m_s)
        if self._rock_x:
            r_max = self._rock_r_max
            chord = self._chord
            ex = math.cos(bucket_angle_rad)
            ey = math.sin(bucket_angle_rad)
            heel_x = tip_x_m - chord * ex
            x_lo, x_hi = (tip_x_m, heel_x) if tip_x_m <= heel_x else (heel_x, tip_x_m)
            j = bisect.bisect_left(self._rock_x, x_lo - r_max)
            j_end = bisect.bisect_right(self._rock_x, x_hi + r_max)
            while j < j_end:
                if self._alive[j]:
                    # the chord's point nearest the rock's centre: tip − t e, t in [0, chord]
                    t = (tip_x_m - self._rock_x[j]) * ex + (tip_y_m - self._rock_y[j]) * ey
                    t = 0.0 if t < 0.0 else (chord if t > chord else t)
                    ddx = tip_x_m - t * ex - self._rock_x[j]
                    ddy = tip_y_m - t * ey - self._rock_y[j]
                    dist = math.hypot(ddx, ddy)
                    pen = self._rock_r[j] - dist
                    if pen > 0.0:
                        f = self._stiffness * pen
                        held = self._held[j]
                        if held == 1.0 and f > self._rock_fb[j]:
                            held = 1.0 - speed * dt_s * self._inv_release
                            self._events.append(RockEvent(j, self.realization.rocks[j], f, self._t_s))
                        elif held < 1.0:
                            held -= speed * dt_s * self._inv_release
                        if held < 1.0:
                            if held <= 0.0:
                                self._alive[j] = False
                                held = 0.0
                            self._held[j] = held
                            fb = self._rock_fb[j]
                            f = held * (f if f < fb else fb)
                        if f > 0.0:
                            if dist > 0.0:
                                gx, gy = f * ddx / dist, f * ddy / dist
                            else:  # the chord through the centre: push straight up
                                gx, gy = 0.0, f
                            rock_fx += gx
                            rock_fy += gy
                            # its moment about the tool point: (−t e) × g
                            rock_mz -= t * (ex * gy - ey * gx)
                j += 1
            fx = rock_fx
            fy = rock_fy

        d = surface_y_m - tip_y_m
        if d <= 0.0 or speed <= 0.0:
            # Above ground nothing but rocks; at standstill the regularised soil force is 0.
            self._last = (max(d, 0.0), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0,
                          self._noise_m, rock_fx, rock_fy, None, rock_mz)
            return (fx, fy, rock_mz)

        # --- soil constants at the tip: the main soil's, or the winning zone's
        gamma_g = self._gamma_g
        coh = self._c
        adh = self._ca
        tab = self._table
        delta = self._delta
        tan_delta = self._tan_delta
        k0 = self._k0
        zone_i = None
        if self._zones and self._zone_x_lo <= tip_x_m <= self._zone_x_hi:
            for x_lo, x_hi, d_lo, d_hi, ground, inv_gdx, g_last, zi, consts in self._zones:
                if x_lo <= tip_x_m <= x_hi:
                    f = (tip_x_m - x_lo) * inv_gdx
                    if f <= 0.0:
                        y0 = ground[0]
                    elif f >= g_last:
                        y0 = ground[g_last]
                    else:
                        i = int(f)
                        y0 = ground[i] + (f - i) * (ground[i + 1] - ground[i])
                    if d_lo <= y0 - tip_y_m <= d_hi:
                        gamma_g, coh, adh, tab, delta, tan_delta, k0 = consts
                        zone_i = zi
                        break

        ux = tip_vx_m_s / speed
        uy = tip_vy_m_s / speed
        ex = math.cos(bucket_angle_rad)
        ey = math.sin(bucket_angle_rad)
        # cos ρ = (−e)·(−û) = e·û
        cos_rho = ex * ux + ey * uy
        if cos_rho > 1.0:
            cos_rho = 1.0
        elif cos_rho < -1.0:
            cos_rho = -1.0
        rho = math.acos(cos_rho)
        if rho < self._rake_min:
            rho = self._rake_min
        elif rho > self._rake_max:
            rho = self._rake_max
        # n̂ = û rotated +90° if that lies on the blade's side (n̂·(−e) ≥ 0), else −90°.
        if ex * uy - ey * ux >= 0.0:
            nx, ny = -uy, ux
        else:
            nx, ny = uy, -ux

        # --- FEE from the table: F = w d S G(ρ, t), S = P + c + c_a, t = P / S
        if heap_m3 > 0.0:
            q = self._q_per_m3 * heap_m3
        else:
            q = 0.0
        gd = gamma_g * d
        p_term = gd + 2.0 * q
        s_term = p_term + coh + adh
        ft = p_term / s_term * self._inv_dmix
        fr = (rho - self._rake0) * self._inv_drake
        it = int(ft)
        ir = int(fr)
        if it > self._last_mix_cell:
            it = self._last_mix_cell
        if ir >= self._n_rake - 1:
            ir = self._n_rake - 2
        wt = ft - it
        wr = fr - ir
        k = it * self._n_rake + ir
        g00 = tab[k]
        g01 = tab[k + 1]
        g10 = tab[k + self._n_rake]
        g11 = tab[k + self._n_rake + 1]
        g_lo = g00 + wr * (g01 - g00)
        g_hi = g10 + wr * (g11 - g10)
        fee_f = self._width * d * s_term * (g_lo + wt * (g_hi - g_lo))
        # Reece 1964; McKyes 1985: H = F sin(ρ+δ), V = F cos(ρ+δ)
        h_fee = fee_f * math.sin(rho + delta)
        v_fee = fee_f * math.cos(rho + delta)
        # Balovnev: two side plates, area d·L each, shear K0 σ_v tan δ + c_a with the mean
        # vertical stress σ_v = γ g d / 2 + q
        side = self._side_len2 * d * (k0 * (0.5 * gd + q) * tan_delta + adh)
        # blunt edge: bearing pressure k (c + γ g d) on area w · min(d, t_edge)
        edge = self._edge_k * (coh + gd) * (d if d < self._edge_t else self._edge_t)
        # contents shoved by the incoming soil: μ m g, ramped in over content_ramp_depth_m
        ramp = d * self._content_inv_ramp
        if ramp > 1.0:
            ramp = 1.0
        if fill_frac > 0.0:
            content = self._content_k * fill_frac * ramp
        else:
            content = 0.0

        # spatial multiplier m(x), linear interpolation, clamped
        f = (tip_x_m - self._field_x0) * self._field_inv_dx
        if f <= 0.0:
            m_x = self._field[0]
        elif f >= self._field_last:
            m_x = self._field[self._field_last]
        else:
            i = int(f)
            m0 = self._field[i]
            m_x = m0 + (f - i) * (self._field[i + 1] - m0)

        scale = self._cal * m_x * self._noise_m * math.tanh(speed * self._inv_v0)
        tang = scale * (h_fee + side + edge + content)
        norm = scale * v_fee
        fx -= tang * ux + norm * nx
        fy -= tang * uy + norm * ny
        self._last = (d, rho, q, fee_f, h_fee, v_fee, side, edge, content, scale, m_x,
                      self._noise_m, rock_fx, rock_fy, zone_i, rock_mz)
        return (fx, fy, rock_mz)


def blade_force(soil: SoilClass | str, width_m: float, depth_m: float, rake_rad: float, travel_m: float,
                speed_mps: float, params: SoilParams | None = None) -> tuple[float, float]:
    """The plant's soil force on a flat blade: what a soil-bin test of the model would measure.

    A blade ``width_m`` wide, raked at ``rake_rad`` from the horizontal (McKyes' α: π/2 is a
    vertical blade), cutting ``depth_m`` deep in level ground at ``speed_mps``, after it has
    pushed ``travel_m`` through the soil: everything it cut, swollen, piles up ahead of it
    (heap_m3 = swell · w · d · travel) and bears on the failure wedge as a surcharge
    (`SoilModel.wrench`). Evaluated by `SoilModel.wrench` itself, on a realization of ``soil``
    with no scatter (every cov 0, the spatial field 1, no time noise, no rocks) and without
    what only a bucket has (side plates, contents): FEE with the surcharge, the blunt edge, the
    calibration factor, the speed regularisation tanh(v / v₀).

    What the model does not have, and so this cannot show: a rate effect above v₀ (soil-bin
    drafts rise with speed and its square; clay's dynamic strength is ≈ 1.5 × its static), and a
    pile that spills sideways or past the blade's top (the surcharge grows without bound).

    Parameters
    ----------
    soil : SoilClass or str
        The soil (a :data:`SOIL_CLASSES` name is looked up).
    width_m, depth_m : float
        Blade width and cutting depth, m, > 0.
    rake_rad : float
        Blade angle from the horizontal, rad, in (0, π); the model clamps it to
        [``rake_min_rad``, ``rake_max_rad``] as the bucket's.
    travel_m : float
        Distance pushed at that depth, m, ≥ 0 (0: no pile yet).
    speed_mps : float
        Blade speed, m/s, > 0.
    params : SoilParams, optional
        Model constants (default `SoilParams()`, the plant's).

    Returns
    -------
    (horizontal_n, vertical_n) : tuple of float
        The draft H against the motion, N (> 0), and the vertical force on the blade, N, + up.

    Raises
    ------
    ValueError
        Naming the bad argument.
    """
    for name, v, lo_ok in (("width_m", width_m, False), ("depth_m", depth_m, False), ("travel_m", travel_m, True),
                           ("speed_mps", speed_mps, False), ("rake_rad", rake_rad, False)):
        ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and (v >= 0.0 if lo_ok else v > 0.0)
        _require(ok, name, "must be a finite number " + ("≥ 0" if lo_ok else "> 0"), v)
    _require(rake_rad < math.pi, "rake_rad", "must be < π", rake_rad)
    base = SoilParams() if params is None else params
    quiet = dataclasses.replace(base, cohesion_cov=0.0, tan_friction_cov=0.0, spatial_cov=0.0, noise_cov=0.0,
                                rock_density_per_m=0.0, side_plate_length_m=0.0, content_friction=0.0)
    real = SoilRealization.draw(soil, quiet, 0, -1.0, 1.0, float(width_m), 1.0, rocks=())
    model = SoilModel(real)
    heap = real.soil.swell * width_m * depth_m * travel_m
    # travelling +x: the blade runs from the edge up and back, −e = (−cos α, sin α), so that
    # cos ρ = e·û = cos α (`SoilModel.wrench`'s geometry)
    fx, fy, _ = model.wrench(0.0, -float(depth_m), float(speed_mps), 0.0, -float(rake_rad), 0.0, 0.0, heap, 0.0)
    return -fx, fy

