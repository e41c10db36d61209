"""The soil's records: the soil classes and their table, the model's constants, rocks and zones.

Every frozen value the other layers of `sim.soil` pass around lives here, with its
validation and nothing that computes a force:

* :class:`SoilClass` and :data:`SOIL_CLASSES` — the default soil table of
  ``docs/sources.md`` (bulk density, cohesion, friction angles, adhesion, swell), and
  :func:`soil_class` to look one up by name.
* :class:`SoilParams` — the constants of the non-FEE parts of the resistance model and of its
  stochastic layers (with the time grid of the noise, :data:`NOISE_GRID_S`).
* :class:`Rock`, :class:`RockEvent` and :class:`SoilZone` — a buried rock, the record of one
  breaking loose, and a box of different ground.

Conventions (``docs/architecture.md``): SI units, x forward (towards the bucket), y up, angles
counter-clockwise positive.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from kinematics.statics import G_ACC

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
# Rocks and zones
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
